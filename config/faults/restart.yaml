# Plant restart: at 5 s the simulated arm jumps back to its initial pose q0 (state reset).
# Plain YAML data read by exca_plant_sim.plant_node.load_faults (FaultSchedule.from_dict),
# not a ROS parameter file. Times in s of the plant's simulated time (from 0); omit
# duration_s for "to the end". docs/faults.md: what the controller does about it.
#   ros2 run exca_funnel_control plant_sim --ros-args -p faults_file:=faults/restart.yaml
name: restart
faults:
  - kind: restart
    start_s: 5.0
