# Sensor freeze: /joint_states keep coming at 200 Hz, but values and header.stamp stop changing.
# Plain YAML data read by exca_plant_sim.plant_node.load_faults (FaultSchedule.from_dict),
# not a ROS parameter file. Times in s of the plant's simulated time (from 0); omit
# duration_s for "to the end". docs/faults.md: what the controller does about it.
#   ros2 run exca_funnel_control plant_sim --ros-args -p faults_file:=faults/freeze.yaml
name: freeze
faults:
  - kind: freeze
    start_s: 5.0
    duration_s: 1.0
    channel: joint_states          # joint_states | cylinder_pressures | all
