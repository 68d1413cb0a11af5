# Latency and jitter: every sensor message 80 ms late, plus up to 20 ms of jitter, for 1 s.
# Plain YAML data read by exca_plant_sim.plant_node.load_faults (FaultSchedule.from_dict),
# not a ROS parameter file. Times in s of the plant's simulated time (from 0); omit
# duration_s for "to the end". docs/faults.md: what the controller does about it.
#   ros2 run exca_funnel_control plant_sim --ros-args -p faults_file:=faults/latency.yaml
name: latency
faults:
  - kind: latency
    start_s: 5.0
    duration_s: 1.0
    channel: all
    latency_s: 0.08                # s, added delay
    jitter_s: 0.02                 # s, plus U(0, jitter_s) per message (messages may overtake)
