# Dropout: no sensor messages at all for 0.5 s (a pulled cable, a dead bridge).
# Plain YAML data read by exca_plant_sim.plant_node.load_faults (FaultSchedule.from_dict),
# not a ROS parameter file. Times in s of the plant's simulated time (from 0); omit
# duration_s for "to the end". docs/faults.md: what the controller does about it.
#   ros2 run exca_funnel_control plant_sim --ros-args -p faults_file:=faults/dropout.yaml
name: dropout
faults:
  - kind: dropout
    start_s: 5.0
    duration_s: 0.5
    channel: all                   # joint_states | cylinder_pressures | all
