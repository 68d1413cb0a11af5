# Noise burst: 0.1 rad (1 sigma) of noise on the boom angle for 0.3 s (EMI on a cable sensor).
# Plain YAML data read by exca_plant_sim.plant_node.load_faults (FaultSchedule.from_dict),
# not a ROS parameter file. Times in s of the plant's simulated time (from 0); omit
# duration_s for "to the end". docs/faults.md: what the controller does about it.
#   ros2 run exca_funnel_control plant_sim --ros-args -p faults_file:=faults/noise_burst.yaml
name: noise_burst
faults:
  - kind: noise
    start_s: 5.0
    duration_s: 0.3
    channel: joint_states          # sigma in rad on joint_states, in Pa on cylinder_pressures
    target: boom
    sigma: 0.1                     # rad, standard deviation
