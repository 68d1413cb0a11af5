# Step disturbance (the paper's Fig. 9): external joint torques from t = 3 s on, for ever.
# Plain YAML data read by exca_plant_sim.files.load_scenario (Scenario.from_dict), not a
# ROS parameter file: ROS parameters cannot hold a list of events. exca_eval's "step"
# scenario is this file (exca_funnel_control/evaluation/closed_loop.py, make_scenario).
#   ros2 run exca_funnel_control plant_sim --ros-args -p scenario_file:=scenarios/step.yaml
#   exca_eval run --controller C1 --scenario step --json step.json
name: step
torque_steps:
  - t_start_s: 3.0                     # s, simulated time
    torque_Nm: [1000.0, 400.0, 60.0]   # N m, boom/arm/bucket; about 35 % of the boom's and 45 % of the arm's gravity torque
    # duration_s: 2.0                  # s; leave out for a step that stays
