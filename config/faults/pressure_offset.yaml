# Pressure sensor offset: the boom rod-side transducer reads 3 MPa low (out of range at rest).
# Plain YAML data read by exca_plant_sim.plant_node.load_faults (FaultSchedule.from_dict),
# not a ROS parameter file. Times in s of the plant's simulated time (from 0); omit
# duration_s for "to the end". docs/faults.md: what the controller does about it.
#   ros2 run exca_funnel_control plant_sim --ros-args -p faults_file:=faults/pressure_offset.yaml
name: pressure_offset
faults:
  - kind: pressure_offset
    start_s: 5.0
    pressure: boom_rod             # boom_cap, boom_rod, arm_cap, arm_rod, bucket_cap, bucket_rod
    offset_Pa: -3.0e6              # Pa, added to the reading
