# Clock offset: the sender's clock 80 ms ahead of the controller's, for 1 s. The joint
# states' header.stamp then reads 80 ms in the future (the pressures carry no stamp).
# Plain YAML data read by exca_plant_sim.plant_node.load_faults (FaultSchedule.from_dict),
# not a ROS parameter file. Times in s of the plant's simulated time (from 0); omit
# duration_s for "to the end". docs/faults.md: what the controller does about it.
#   ros2 run exca_funnel_control plant_sim --ros-args -p faults_file:=faults/clock_offset.yaml
name: clock_offset
faults:
  - kind: clock_offset
    start_s: 5.0
    duration_s: 1.0
    offset_s: 0.08                 # s, stamp minus sample time (< 0: the clock is behind)
