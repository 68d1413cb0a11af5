# Defaults of the funnel_controller node (exca_funnel_control/ros/controller_node.py).
# ROS 2 parameter-file form:
#   ros2 run exca_funnel_control funnel_controller --ros-args --params-file config/funnel_controller.yaml
# SI units unless a name says otherwise; per-joint arrays are always [boom, arm, bucket].
# Write doubles with a decimal point (100.0, not 100): ROS 2 does not turn an integer
# into a double parameter. Every parameter is described, with its unit and range, by
#   ros2 param describe /funnel_controller <name>
# Keyed /**/funnel_controller (any namespace): a plain "funnel_controller:" key is ignored
# silently when the node runs under a namespace.
/**/funnel_controller:
  ros__parameters:
    autostart: false            # configure and activate at start (simulation, demos); false: start unconfigured, arm with `ros2 lifecycle set /funnel_controller configure` then `activate` (read-only)
    hardware_id: excavator_arm  # DiagnosticStatus.hardware_id of the /diagnostics statuses (read-only)
    controller: C1              # C1 adaptive funnel backstepping, C2 constant funnels, C3 NN backstepping without funnel, PID baseline (read-only)
    rate_hz: 100.0              # Hz: control loop rate, on the node clock (follows /clock with use_sim_time: true)
    trigger: timer              # what starts a step: timer (each tick, newest samples) or samples (the first /joint_states and /cylinder_pressures samples after each tick: lowest sample-to-command latency) (read-only)
    stale_timeout: 0.05         # s: /joint_states or /cylinder_pressures older than this (by receive time; joint states also by header.stamp, and frozen stamps) -> 0 V, ERROR, latched
    min_blend_time: 0.1         # s: shortest blend from the running reference into a new trajectory whose first point is due sooner
    publish_signals: true       # publish ~/tracking_error, ~/funnel_bounds, ~/nn_estimates, ... for plots
    machine_file: ""            # machine description YAML; "" = the packaged config/excavator.yaml
    urdf_file: ""               # URDF of the arm; "" = the packaged config/excavator.urdf
    measured_deadband_V: -1.0   # V: valve deadband measured by `exca_eval deadband --ros`; >= 0: compensated instead of the machine file's deadband_V, with the gains for a measured deadband as defaults (control.factory.COMMISSIONED_GAINS; docs/running.md, "Before C1 runs a machine"); negative = not measured
    # use_sim_time: false       # true: run on /clock (e.g. from plant_sim with publish_clock: true); fixed at start
    # --- the bridge mapping (checked at configure) ---
    joints: [boom_joint, arm_joint, bucket_joint]   # names on /joint_states and in trajectories, boom, arm, bucket order (as joint_trajectory_controller's joints) (read-only)
    pressure_layout: [boom_cap, boom_rod, arm_cap, arm_rod, bucket_cap, bucket_rod]   # what each of the 6 /cylinder_pressures values is, in message order (read-only)
    valve_sign: [1, 1, 1]       # per valve: -1 when the bridge's positive command retracts the cylinder (read-only)
    valve_scale: [1.0, 1.0, 1.0]  # per valve: what the bridge takes per volt; /valve_voltages carries valve_sign * valve_scale * u (read-only)
    stamp_source: header        # header: sample time = header.stamp (clocks synchronised); receive: its arrival on this node's clock, for a bridge that leaves header.stamp zero or constant (read-only)
    estop_heartbeat_timeout: 0.0  # s: > 0: fail safe when no /emergency_stop message (true or false) came for this long (an operator's dead-man); 0 = off (read-only)

    # Gains: one parameter gains.<field> per field of the controller's gains dataclass
    # (BacksteppingGains for C1/C2/C3, PIDGains for PID). Their defaults depend on the
    # controller (C2 has constant funnels of its own), so they are not set here: the lines
    # below show the defaults; uncomment the ones to change. With measured_deadband_V >= 0
    # C1/C2/C3 default to deadband_smoothing_V 0.01 instead, and C1/C2 take k1 from the gain
    # rule over the commissioned envelope (control/tuning.py). Those not marked read-only
    # may also be changed at run time (ros2 param set): the controller keeps its learned
    # state (weights, observer, integrators), except what the change makes meaningless
    # (said in the log). Kept equal to the code by
    # test/node/test_controller_node.py.
    # --- C1, C3 (C3 uses s1..s3 instead of the funnels and k1..k3) ---
    # gains:
    #   nn_mode: residual                            # full: NNs learn all of G2, G3 (paper); residual: NNs learn what the nominal model leaves (read-only)
    #   phi0_1: [0.15, 0.2, 0.2]                     # rad: funnel 1 opening phi0
    #   phi_1: [0.06, 0.08, 0.08]                    # rad: funnel 1 final width phi
    #   a_1: [3.2, 3.2, 3.2]                         # 1/s: funnel 1 decay rate
    #   phi0_2: [1.375, 2.0625, 4.125]               # rad/s: funnel 2 opening
    #   phi_2: [1.0, 1.5, 3.0]                       # rad/s: funnel 2 final width
    #   a_2: [3.2, 3.2, 3.2]                         # 1/s: funnel 2 decay rate
    #   phi0_3: [152.0, 152.0, 152.0]                # kN: funnel 3 opening
    #   phi_3: [80.0, 80.0, 80.0]                    # kN: funnel 3 final width
    #   a_3: [0.5, 0.5, 0.5]                         # 1/s: funnel 3 decay rate
    #   k1: [0.17, 0.23, 0.74]                       # rad/s: step-1 gain (loop gain k1/F1)
    #   k2: [4.13, 14.76, 41.9]                      # rad/s^2: step-2 gain (loop gain k2/F2)
    #   k3: [2400.0, 2800.0, 2400.0]                 # kN/s: step-3 gain (loop gain k3/F3)
    #   gamma_b2: [21.0, 189.0, 540.0]               # N2 weight learning rate
    #   gamma_c2: [21.0, 189.0, 540.0]               # N2 offset learning rate
    #   sigma_b2: [0.009524, 0.001058, 0.0003704]    # N2 weight sigma-modification
    #   sigma_c2: [0.009524, 0.001058, 0.0003704]    # N2 offset sigma-modification
    #   gamma_b3: [64000.0, 224000.0, 192000.0]      # N3 weight learning rate
    #   gamma_c3: [64000.0, 224000.0, 192000.0]      # N3 offset learning rate
    #   sigma_b3: [3.125e-06, 8.929e-07, 5.208e-06]  # N3 weight sigma-modification
    #   sigma_c3: [3.125e-06, 8.929e-07, 5.208e-06]  # N3 offset sigma-modification
    #   w_max2: [20.0, 20.0, 20.0]                   # rad/s^2: N2 weight norm bound
    #   w_max3: [10000.0, 10000.0, 10000.0]          # kN/s: N3 weight norm bound
    #   nn_speed_range: [0.5, 1.0, 1.0]              # rad/s: NN input range of joint speed (+-)
    #   nn_force_range: [60.0, 40.0, 40.0]           # kN: N3 input range of cylinder force (+-)
    #   s1: [2.0, 4.0, 4.0]                          # 1/s: C3 step-1 gain S1
    #   s2: [8.0, 28.0, 28.0]                        # 1/s: C3 step-2 gain S2
    #   s3: [10.0, 35.0, 35.0]                       # 1/s: C3 step-3 gain S3
    #   alpha2_dot: reference                        # how alpha2' is obtained: reference (derivative of alpha2 along the reference, desired compensation) or filter (first-order command filter, dynamic surface control) (read-only)
    #   cross_term_3: [1.0, 1.0, 1.0]                # scale of the step-3 cross term (1 = exact cancellation as in the proof, 0 = bounded by Young's inequality instead)
    #   speed_limit: [1.0, 1.0, 1.5]                 # rad/s: limit of the virtual speed command alpha1
    #   schedule_gains: true                         # scale k_j with F_j(t)/phi_j, so the loop gain near zero error stays k_j/phi_j while a funnel is open (read-only)
    #   gain_cap: 0.3                                # smallest distance to the funnel edge used in the transform, as a fraction of F (bounds the gain growth z <= 1/cap; a breach is still flagged at |e| >= F)
    #   command_filter_tau_s: 0.02                   # s: command filter time constant for alpha2
    #   observer_bandwidth: 30.0                     # rad/s: speed observer bandwidth
    #   observer_input: reference                    # acceleration the speed observer is driven by: reference (robust to model error) or model (from the measured force) (read-only)
    #   observer_model_weight: [0.0, 0.0, 0.0]       # per joint, how much of the speed observer's drive is the model's acceleration for the measured force (1) rather than the reference acceleration (0); observer_input model sets 1 for every joint
    #   cavitation_weight_floor: 1.0                 # least weight of a chamber that is being filled at tank pressure (cavitating) in G3 and H3 (NominalModel.live1): 0 drops it out, 1 always counts it in full (read-only)
    #   h3_rod_edge_ratio: 0.75                      # rod-side edge ratio of the force loop's input gain H3 (between a 2:1 and a symmetric spool; 0 = the machine file's rod_edge_ratio) (read-only)
    #   deadband_compensation: true                  # add the nominal valve deadband to the command
    #   deadband_smoothing_V: 0.05                   # V: width w of the smooth deadband inverse u = v + d tanh(v / w)
    #   deadband_adapt_rate: [6.0, 6.0, 6.0]         # V/s: adaptive deadband: its rate per unit of speed error z2 against the reference's direction (0 = the configured deadband only)
    #   deadband_adapt_window_V: 0.5                 # V: adaptive deadband: the law's opening |v| below which it adapts, weighted by 1 - |v| / window
    #   deadband_adapt_max_V: 0.35                   # V: adaptive deadband: the largest it reaches (projection onto [0, max])
    #   deadband_adapt_leak: 0.2                     # 1/s: adaptive deadband: forgetting towards the configured (or measured) deadband
    #   deadband_speed_width: 0.02                   # rad/s: adaptive deadband: reference speed over which its direction tanh(v / width) turns
    #   flow_adapt_rate: [5.0, 5.0, 5.0]             # 1/s: adaptive flow gain: its rate per unit of speed error z2 along the reference's speed (0 = the machine file's flow gain only)
    #   flow_adapt_leak: 0.05                        # 1/s: adaptive flow gain: forgetting towards 1 (the machine file)
    #   flow_gain_min: 0.6                           # adaptive flow gain: the least it reaches
    #   flow_gain_max: 1.6                           # adaptive flow gain: the largest it reaches
    #   load_tare: true                              # at the first step after a reset, with the arm at rest, add the measured force's difference from the model's (clipped to the envelope's loads) to alpha2 until the next reset (false: the paper's untared start)
    #   decentralized: true                          # feedback per joint through its own inertia; model torques and the reference's inertial coupling exact (read-only)
    #   adapt: true                                  # run the adaptive laws (false: frozen networks and deadband)
    #   sample_age_max_s: 0.02                       # s: largest sample age the state is predicted over, from the sample's time to the step's (0 = use samples as they are)
    # C2 differs from C1 in: phi0_1 = [0.0, 0.0, 0.0], a_1 = [0.0, 0.0, 0.0], phi0_2 = [0.0, 0.0, 0.0], a_2 = [0.0, 0.0, 0.0], phi0_3 = [0.0, 0.0, 0.0], a_3 = [0.0, 0.0, 0.0]
    # --- PID ---
    # gains:
    #   kp: [10.0, 20.0, 25.0]       # V/rad: proportional gain
    #   ki: [60.0, 60.0, 60.0]       # V/(rad s): integral gain
    #   kd: [0.0, 0.0, 0.0]          # V s/rad: derivative gain
    #   feedforward: 1.0             # scale of the flow feed-forward (0 = off)
    #   integral_limit_V: 3.0        # V: largest integral contribution
    #   observer_bandwidth: 15.0     # rad/s: speed observer bandwidth
    #   deadband_compensation: true  # add the nominal valve deadband to the command
    #   deadband_smoothing_V: 0.05   # V: width w of the smooth deadband inverse u = v + d tanh(v / w) (as in C1)

    # Input plausibility and valve watchdog (exca_funnel_control/safety/monitor.py, read-only;
    # docs/faults.md: which fault each rule catches, and how fast). Flat dotted names, so
    # that the file stays one level deep (rcl reads them like a nested monitor: block).
    monitor.max_joint_speed_rad_s: [5.0, 10.0, 25.0]  # rad/s: fastest joint motion possible; a faster jump between two /joint_states samples -> fault
    monitor.jump_margin_rad: 0.02                     # rad: sensor-noise allowance of the jump check
    monitor.joint_limit_margin_rad: 0.05              # rad: a position further beyond the joint limits (machine_file) -> fault
    monitor.pressure_min_Pa: -700000.0                # Pa: lowest plausible chamber pressure (gauge): vacuum -0.1 MPa less offset 0.2 and noise 0.4 MPa; cavitation is normal, a dead 4-20 mA loop reads -6 MPa or lower
    monitor.pressure_max_Pa: 25000000.0               # Pa: highest plausible chamber pressure (relief 20 MPa plus margin)
    monitor.pressure_stuck_timeout_s: 0.0             # s: one pressure bit-identical this long -> stuck transducer; 0 = off (set 0.2 on a bench with noise above one ADC step)
    monitor.pressure_freeze_timeout_s: 0.0            # s: all six pressures bit-identical this long -> frozen; 0 = off (a bench replaying constant pressures would trip it)
    monitor.check_sample_age: true                    # /joint_states header.stamp older than stale_timeout -> late (needs the sender's clock synchronised)
    monitor.valve_watchdog_V: 3.0                     # V: a command this large (one sign) must move its joint; 0 = off
    monitor.valve_watchdog_window_s: 0.25             # s: ... within this time
    monitor.valve_watchdog_progress_rad: 0.01         # rad: ... by at least this much the commanded way
    monitor.reset_valid_samples: 3                    # after a rejected sample, ~/reset needs this many valid samples of that stream in a row
    monitor.pose_confirm_samples: 3                   # a position jump becomes the new pose once this many consecutive samples agree (fault stays latched)
    monitor.trajectory_max_points: 500                # most points of one trajectory; more -> rejected before any conversion
    monitor.trajectory_max_duration_s: 600.0          # s: largest time_from_start of the last point
    monitor.trajectory_max_start_ahead_s: 10.0        # s: furthest header.stamp may lie ahead of this node's clock
    monitor.reference_max_speed_rad_s: [1.5, 1.5, 1.5]     # rad/s: fastest reference speed (the URDF's velocity limits), blends included
    monitor.reference_max_accel_rad_s2: [20.0, 20.0, 20.0] # rad/s^2: largest reference acceleration (1.5 rad/s within 3 x 25 ms spool lag)
    monitor.reference_limit_margin_rad: 0.02          # rad: every reference sample stays this far inside the joint limits
