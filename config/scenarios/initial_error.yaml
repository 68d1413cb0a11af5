# Start with a tracking error: the arm rests 0.035 rad (2 deg) off the reference's start
# on every joint, so the run begins where C1's funnel F1 binds (its width shrinks from
# 0.15-0.2 rad to 0.06-0.08 rad at 3.2 1/s, control/common.py C1_F1). No disturbance.
# Plain YAML data read by exca_plant_sim.files.load_scenario (Scenario.from_dict).
#   exca_eval run --controller C1 --scenario initial_error --json initial_error.json
#   ros2 run exca_funnel_control plant_sim --ros-args -p scenario_file:=scenarios/initial_error.yaml
name: initial_error
initial_offset_rad: [0.035, -0.035, 0.035]   # rad, boom/arm/bucket: 2 deg each, arm towards the cab
