# Defaults of the plant_sim node (exca_plant_sim/plant_node.py): the simulated excavator
# that stands in for the bench. ROS 2 parameter-file form:
#   ros2 run exca_funnel_control plant_sim --ros-args --params-file config/plant_sim.yaml
# SI units; per-joint arrays are always [boom, arm, bucket]. Write doubles with a decimal
# point (1.0, not 1): ROS 2 does not turn an integer into a double parameter.
# Keyed "/**/plant_sim" (any namespace, node name plant_sim), so the file also applies to
# a namespaced plant (-r __ns:=/bench2, a launch file's namespace); a bare "plant_sim:"
# matches /plant_sim only and is silently ignored under a namespace.
/**/plant_sim:
  ros__parameters:
    # Initial pose (rad), at rest with the valves centred: the start of the leveling pass
    # (tooth tip at x = 2.4 m, z = -0.9 m, bucket angle q1 + q2 + q3 = -120 deg).
    q0: [0.1656, -0.8577, -1.4024]
    seed: 0                       # seed of the sensor noise (integer)
    publish_velocity: false       # true: /joint_states carries the true joint speeds (rad/s); the bench has none
    publish_clock: false          # true: own the time, publish /clock from 0 s (run the controller with use_sim_time: true)
    realtime_factor: 1.0          # simulated s per wall s; only with publish_clock (5.0 = five times faster)
    command_timeout: 0.1          # s: valves go to 0 V when the newest /valve_voltages is older (simulated time)
    machine_file: ""              # machine description YAML; "" = the packaged config/excavator.yaml
    urdf_file: ""                 # URDF of the arm; "" = the packaged config/excavator.urdf
    scenario_file: ""             # disturbances and payloads: a YAML path or a name under config/, e.g. scenarios/step.yaml; "" = none
    faults_file: ""               # faults to inject (docs/faults.md): a YAML path or a name under config/, e.g. faults/freeze.yaml; "" = none
    sensors:
      rate_hz: 200.0              # Hz: sample rate of the stroke and pressure sensors (the bench's 5 ms)
      stroke_noise_m: 0.0005      # m: +- bound (3 sigma) of the cable stroke sensors (NS-WY06)
      pressure_noise_Pa: 70000.0  # Pa: +- bound (3 sigma) of the pressure sensors (RPT8200, 0.07 MPa)
      latency_s: 0.0              # s: delay from sampling to publishing
      noise: true                 # false: noise-free sensors
      stroke_resolution_m: 0.0    # m: quantization step of the strokes (5.0e-5 = the emulator's 0.05 mm); 0.0 = off
      # per transducer [boom cap, boom rod, arm cap, arm rod, bucket cap, bucket rod]
      pressure_offset_Pa: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]   # Pa: zero error
      pressure_gain: [1.0, 1.0, 1.0, 1.0, 1.0, 1.0]        # span factor
    # How the simulated plant differs from the controller's nominal model (1.0 = identical).
    deviation:
      mass_scale: [1.0, 1.0, 1.0]       # factor on each link's mass
      inertia_scale: [1.0, 1.0, 1.0]    # factor on each link's rotational inertia
      friction_scale: 1.0               # factor on the joint friction
      beta_e_scale: 1.0                 # factor on the oil's effective bulk modulus
      valve_gain_scale: [1.0, 1.0, 1.0] # factor on each valve's flow gain
      leakage_scale: 1.0                # factor on the cross-piston leakage
      spool_tau_scale: 1.0              # factor on the spool time constant
      # deadband_V: 0.15                # V: the plant's valve deadband; unset = the nominal 0.1 V
    # A named corner plant of config/plants/corners.yaml (e.g. emulator, symmetric_valve),
    # or FILE:NAME for plant NAME of a file in that format:
    # its deviation, effects, sensors and payload replace deviation.*, effects.* and
    # sensors.* (which must then stay at these defaults). "" = use the parameters.
    plant: ""
    # Structure the controller's model lacks (exca_plant_sim/effects.py); every default is off.
    effects:
      # rod_edge_ratio: 1.0             # rod-side edge ratio of the plant's valves (1.0 symmetric); unset = the machine file's
      edge_gain_PA: [1.0, 1.0, 1.0]     # factor on the P->A edge (u > 0, into the cap side)
      edge_gain_BT: [1.0, 1.0, 1.0]     # factor on the B->T edge (u > 0, out of the rod side)
      edge_gain_AT: [1.0, 1.0, 1.0]     # factor on the A->T edge (u < 0, out of the cap side)
      edge_gain_PB: [1.0, 1.0, 1.0]     # factor on the P->B edge (u < 0, into the rod side)
      deadband_scale: [1.0, 1.0, 1.0]   # factor on each valve's deadband
      deadband_asymmetry: [0.0, 0.0, 0.0]  # a in [-1, 1]: d (1 + a) for u > 0, d (1 - a) for u < 0
      flow_max_lpm: [0.0, 0.0, 0.0]     # L/min: rated flow per edge; 0.0 = no limit
      spool_tau_s: [0.0, 0.0, 0.0]      # s: first-order spool lag per valve; 0.0 = the machine's x spool_tau_scale
      spool_model: first_order          # first_order or second_order
      spool_wn_hz: 20.0                 # Hz: second-order natural frequency
      spool_zeta: 0.7                   # second-order damping ratio
      spool_rate_V_per_s: 0.0           # V/s: spool speed limit; 0.0 = off
      friction_law: tanh                # tanh (the model's, paper Eq. 2) or lugre
      coulomb_scale: 1.0                # factor on the Coulomb and Stribeck levels
      stiction_ratio: 1.5               # LuGre: breakaway / Coulomb level
      stribeck_speed_rad_s: 0.02        # rad/s: LuGre Stribeck speed
      presliding_rad: 0.001             # rad: LuGre bristle deflection at the Coulomb level
      air_fraction: 0.0                 # entrained air volume fraction at 1 atm; 0.0 = off
      polytropic_n: 1.4                 # polytropic exponent of the air (1.0 isothermal .. 1.4 adiabatic)
      hose_volume_m3: [0.0, 0.0, 0.0]   # m^3: added to both chambers' dead volumes
      pump_flow_lpm: 0.0                # L/min: fixed-displacement pump; 0.0 = unlimited supply
      supply_volume_m3: 0.002           # m^3: pump line volume
      com_shift_x_m: [0.0, 0.0, 0.0]    # m: centre-of-mass shift along each link's x
      com_shift_z_m: [0.0, 0.0, 0.0]    # m: centre-of-mass shift along each link's z
