# Sudden payload: 300 kg (ten sandbags) land in the bucket at 5 s and stay.
# Plain YAML data read by exca_plant_sim.plant_node.load_faults (FaultSchedule.from_dict),
# not a ROS parameter file. Times in s of the plant's simulated time (from 0); omit
# duration_s for "to the end". docs/faults.md: what the controller does about it.
#   ros2 run exca_funnel_control plant_sim --ros-args -p faults_file:=faults/payload.yaml
name: payload
faults:
  - kind: payload
    start_s: 5.0
    mass_kg: 300.0                 # kg, added to what the bucket carries (scenario payloads too)
    position_in_bucket_m: [0.30, 0.05]   # m, (x, z) in the bucket frame
