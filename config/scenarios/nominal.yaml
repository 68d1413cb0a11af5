# Repeated leveling passes with no disturbance and no payload: the plant's deviation from
# the controller's model (exca_funnel_control/evaluation/closed_loop.py, PLANT_DEVIATION)
# and the sensor noise are all there is. Plain YAML data read by
# exca_plant_sim.files.load_scenario (Scenario.from_dict), not a ROS parameter file.
#   exca_eval run --controller C1 --scenario nominal --json nominal.json
name: nominal
