# Two 30 kg sandbags, as on the paper's bench (Table 2). Plain YAML data read by
# exca_plant_sim.files.load_scenario (Scenario.from_dict), not a ROS parameter file.
# exca_eval's "sandbag" scenario is this file (evaluation/closed_loop.py, make_scenario).
#   ros2 run exca_funnel_control plant_sim --ros-args -p scenario_file:=scenarios/sandbag.yaml
#   exca_eval run --controller C1 --scenario sandbag --json sandbag.json
name: sandbag
payloads:
  - mass_kg: 30.0                      # kg, added to what the bucket carries
    tip_x_below_m: 1.9                 # m: picked up when the tooth tip first passes x < 1.9 m
    position_in_bucket_m: [0.30, 0.05] # m, (x, z) in the bucket frame
  - mass_kg: 30.0
    t_s: 13.0                          # s, simulated time
    position_in_bucket_m: [0.30, 0.05]
