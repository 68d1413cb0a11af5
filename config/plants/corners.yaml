# Corner plants: each factor of the campaign's envelope (exca_funnel_control/evaluation/campaign.py,
# ENVELOPE) at its pessimistic end alone, then the worst combinations together, and two
# plants that mimic an independent bench emulator. Loaded by name:
#   exca_eval run --plant NAME ...,  exca_eval compare --plant NAME ...,
#   exca_funnel_control.evaluation.closed_loop.evaluate(..., plant="NAME"),
#   exca_plant_sim.corners.load_plant("NAME").
# Every plant starts from the nominal machine (config/excavator.yaml, the controller's own
# model) and changes only what it lists. Keys per plant (all optional):
#   deviation:  exca_funnel_control.model.params.PlantDeviation fields (factors on the model)
#   effects:    exca_plant_sim.effects.PlantEffects fields (structure the model lacks)
#   sensors:    exca_plant_sim.sensors.SensorSettings fields over the defaults
#   bridge:     exca_plant_sim.bridge.BridgeSettings fields (a 100 Hz I/O bridge); absent: none
#   payload_kg: kg in the bucket from t = 0 (on top of any payload of the scenario)
# Per-valve lists are [boom, arm, bucket]; pressure lists are [boom cap, boom rod, arm cap,
# arm rod, bucket cap, bucket rod]. Why each value: the envelope table of docs/campaign.md.
plants:
  # ---------------------------------------------------------------- one factor alone
  nominal:
    description: the controller's own model (no deviation, no effect)
  soft_oil:
    description: bulk modulus 0.6 x (the envelope's low end)
    deviation: {beta_e_scale: 0.6}
  entrained_air:
    description: 1 % entrained air, polytropic 1.2 (bulk modulus falls at low pressure)
    effects: {air_fraction: 0.01, polytropic_n: 1.2}
  hoses:
    description: 0.3 L more hose on every chamber (dead volume doubled)
    effects: {hose_volume_m3: [3.0e-4, 3.0e-4, 3.0e-4]}
  strong_valve:
    description: every edge gain 1.25 x (the loop gain's high end)
    effects:
      edge_gain_PA: [1.25, 1.25, 1.25]
      edge_gain_BT: [1.25, 1.25, 1.25]
      edge_gain_AT: [1.25, 1.25, 1.25]
      edge_gain_PB: [1.25, 1.25, 1.25]
  weak_valve:
    description: every edge gain 0.75 x
    effects:
      edge_gain_PA: [0.75, 0.75, 0.75]
      edge_gain_BT: [0.75, 0.75, 0.75]
      edge_gain_AT: [0.75, 0.75, 0.75]
      edge_gain_PB: [0.75, 0.75, 0.75]
  skewed_valve:
    description: extend edges 1.25 x, retract edges 0.75 x, deadband 1.5 x on extend and 0.5 x on retract
    effects:
      edge_gain_PA: [1.25, 1.25, 1.25]
      edge_gain_BT: [1.25, 1.25, 1.25]
      edge_gain_AT: [0.75, 0.75, 0.75]
      edge_gain_PB: [0.75, 0.75, 0.75]
      deadband_asymmetry: [0.5, 0.5, 0.5]
  symmetric_valve:
    description: a symmetric spool (rod edge ratio 1.0, the paper's Eq. 9) under the 2:1 model
    effects: {rod_edge_ratio: 1.0}
  slow_spool:
    description: spool lag 25 ms (the envelope's high end)
    effects: {spool_tau_s: [0.025, 0.025, 0.025]}
  second_order_spool:
    description: a second-order spool, 10 Hz, damping 0.6, speed-limited to 400 V/s
    effects: {spool_model: second_order, spool_wn_hz: 10.0, spool_zeta: 0.6,
              spool_rate_V_per_s: 400.0}
  flow_limited:
    description: 25 L/min rated flow per edge (the envelope's low end)
    effects: {flow_max_lpm: [25.0, 25.0, 25.0]}
  deadband:
    description: 0.3 V deadband, the controller compensating 0.1 V
    deviation: {deadband_V: 0.3}
  sticky:
    description: Coulomb friction 2 x with LuGre stiction (breakaway 1.5 x Coulomb)
    effects: {friction_law: lugre, coulomb_scale: 2.0, stiction_ratio: 1.5}
  heavy:
    description: links 20 % heavier and a 100 kg payload
    deviation: {mass_scale: [1.2, 1.2, 1.2], inertia_scale: [1.2, 1.2, 1.2]}
    payload_kg: 100.0
  moved_mass:
    description: centres of mass moved 10 cm outward and 5 cm down on every link
    effects: {com_shift_x_m: [0.1, 0.1, 0.1], com_shift_z_m: [-0.05, -0.05, -0.05]}
  pump_limited:
    description: a 40 L/min fixed-displacement pump shared by the three valves
    effects: {pump_flow_lpm: 40.0}
  late_sensors:
    description: 20 ms sensor latency
    sensors: {latency_s: 0.02}
  transducers:
    description: pressure transducers +-0.1 MPa off zero and +-2 % off span; strokes 0.05 mm
    sensors:
      pressure_offset_Pa: [1.0e+5, -1.0e+5, -1.0e+5, 1.0e+5, 1.0e+5, -1.0e+5]
      pressure_gain: [1.02, 0.98, 0.98, 1.02, 1.02, 0.98]
      stroke_resolution_m: 5.0e-5
  bridge_100hz:
    description: samples and commands exchanged at 100 Hz through a zero-order hold
    sensors: {rate_hz: 100.0}
    bridge: {rate_hz: 100.0, transport_s: 0.001}
  # ---------------------------------------------------------------- the bench emulator
  emulator:
    description: like a bench emulator written from the paper's model - symmetric valve, 100 Hz I/O,
      0.05 mm strokes, no velocity, softer oil, weaker and slower valve, more friction,
      heavier load
    deviation: {beta_e_scale: 0.8, friction_scale: 1.3, mass_scale: [1.1, 1.1, 1.15],
                inertia_scale: [1.1, 1.1, 1.15], valve_gain_scale: [0.85, 0.85, 0.85]}
    effects: {rod_edge_ratio: 1.0, spool_tau_s: [0.015, 0.015, 0.015]}
    sensors: {rate_hz: 100.0, stroke_resolution_m: 5.0e-5}
    bridge: {rate_hz: 100.0, transport_s: 0.001}
    payload_kg: 30.0
  emulator_hard:
    description: the emulator's harder variant - softer oil, weaker and slower valves, more
      friction, heavier load, an unknown 0.3 V deadband
    deviation: {beta_e_scale: 0.6, friction_scale: 1.0, mass_scale: [1.2, 1.2, 1.2],
                inertia_scale: [1.2, 1.2, 1.2], valve_gain_scale: [0.75, 0.75, 0.75],
                deadband_V: 0.3}
    effects: {rod_edge_ratio: 1.0, spool_tau_s: [0.025, 0.025, 0.025], coulomb_scale: 2.0}
    sensors: {rate_hz: 100.0, stroke_resolution_m: 5.0e-5}
    bridge: {rate_hz: 100.0, transport_s: 0.001}
    payload_kg: 100.0
  # ---------------------------------------------------------------- worst combinations
  worst_stability:
    description: what lowers the hydraulic frequency and adds phase - soft oil with air,
      heavy, strong valve, slow second-order spool, 100 Hz bridge, 20 ms latency
    deviation: {beta_e_scale: 0.6, mass_scale: [1.2, 1.2, 1.2], inertia_scale: [1.2, 1.2, 1.2]}
    effects:
      air_fraction: 0.005
      edge_gain_PA: [1.25, 1.25, 1.25]
      edge_gain_BT: [1.25, 1.25, 1.25]
      edge_gain_AT: [1.25, 1.25, 1.25]
      edge_gain_PB: [1.25, 1.25, 1.25]
      spool_model: second_order
      spool_wn_hz: 10.0
      spool_zeta: 0.6
      rod_edge_ratio: 1.0
    sensors: {rate_hz: 100.0, latency_s: 0.02, stroke_resolution_m: 5.0e-5}
    bridge: {rate_hz: 100.0, transport_s: 0.001}
    payload_kg: 100.0
  worst_tracking:
    description: what the controller must push through - weak valve, 0.3 V deadband,
      sticky LuGre friction 2 x, 40 L/min pump, heavy
    deviation: {deadband_V: 0.3, mass_scale: [1.2, 1.2, 1.2], inertia_scale: [1.2, 1.2, 1.2]}
    effects:
      edge_gain_PA: [0.75, 0.75, 0.75]
      edge_gain_BT: [0.75, 0.75, 0.75]
      edge_gain_AT: [0.75, 0.75, 0.75]
      edge_gain_PB: [0.75, 0.75, 0.75]
      friction_law: lugre
      coulomb_scale: 2.0
      pump_flow_lpm: 40.0
      spool_tau_s: [0.025, 0.025, 0.025]
    payload_kg: 100.0
