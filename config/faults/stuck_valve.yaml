# Stuck valve: the arm valve ignores its command from 5 s on; the spool stays where it was.
# Plain YAML data read by exca_plant_sim.plant_node.load_faults (FaultSchedule.from_dict),
# not a ROS parameter file. Times in s of the plant's simulated time (from 0); omit
# duration_s for "to the end". docs/faults.md: what the controller does about it.
#   ros2 run exca_funnel_control plant_sim --ros-args -p faults_file:=faults/stuck_valve.yaml
name: stuck_valve
faults:
  - kind: stuck_valve
    start_s: 5.0
    valve: arm                     # boom, arm, bucket
