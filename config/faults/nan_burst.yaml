# NaN burst: the arm angle is NaN for 50 ms (a failed stroke-to-angle inversion).
# Plain YAML data read by exca_plant_sim.plant_node.load_faults (FaultSchedule.from_dict),
# not a ROS parameter file. Times in s of the plant's simulated time (from 0); omit
# duration_s for "to the end". docs/faults.md: what the controller does about it.
#   ros2 run exca_funnel_control plant_sim --ros-args -p faults_file:=faults/nan_burst.yaml
name: nan_burst
faults:
  - kind: nan
    start_s: 5.0
    duration_s: 0.05
    channel: joint_states
    target: arm                    # a joint (boom, arm, bucket) or a pressure (boom_cap, ...); omit: all
