# Machine description of the reference bench (Li & Qi 2025, Table 1, as resolved in
# docs/model.md). ROS 2 parameter-file form under "/**" so that any node may load it
# with --params-file; the core reads the same file with exca_funnel_control.model.params.
# Per-joint arrays are always [boom, arm, bucket]. SI units unless a name says otherwise.
/**:
  ros__parameters:
    machine:
      # --- Table 1 lengths (m) -------------------------------------------------------
      geometry:
        AE: 0.22        # boom pivot A to boom cylinder base E
        AF: 0.88        # boom pivot A to boom cylinder rod end F
        BG: 0.944       # arm pivot B to arm cylinder base G (on the boom)
        BH: 0.275       # arm pivot B to arm cylinder rod end H (on the arm)
        KC: 0.128       # bucket link pivot K to bucket pivot C
        CM: 0.133       # bucket pivot C to bucket crank pin M
        KJ: 0.222       # link K-J (rocker)
        MJ: 0.206       # link M-J (coupler)
        KI: 0.748       # K to bucket cylinder base I
        L1: 1.806       # boom A-B
        L2: 1.151       # arm B-C
        L3: 0.535       # bucket C-D (tooth tip)
        # --- Table 1 angles (deg) --------------------------------------------------
        EAN_deg: 55.16
        BAF_deg: 18.32
        ABG_deg: 34.33
        HBC_deg: 145.18
        BCK_deg: 3.71
        BKI_deg: 14.94
        MCD_deg: 105.15
      # Masses, centres of mass and inertias live in config/excavator.urdf (one source).
      # Joint range = cylinder end stops (rad); docs/model.md, "reference bench".
      joint_lower_rad: [-0.4, -2.8, -3.2]
      joint_upper_rad: [1.2, -0.4, 0.6]
      # --- Cylinders (Table 1 areas, m^2; index 1 cap, 2 rod) ------------------------
      cylinders:
        area_cap_m2: [3.12e-3, 2.38e-3, 2.38e-3]  # bores 63.0 / 55.0 / 55.0 mm
        area_rod_m2: [7.1e-4, 7.1e-4, 7.1e-4]     # annulus: rods 55.4 / 46.1 / 46.1 mm (docs/model.md)
        dead_volume_m3: [3.0e-4, 3.0e-4, 3.0e-4]  # 0.3 L per chamber incl. hoses (docs/model.md)
      # --- Hydraulics, not given by the paper (sources in docs/model.md) ------------
      hydraulics:
        beta_e_Pa: 7.0e+8          # effective bulk modulus of mineral oil with entrained air and hoses
        p_supply_Pa: 16.0e+6       # pump pressure of the SYDFEE-20 bench
        p_tank_Pa: 0.3e+6          # return line back pressure
        p_relief_Pa: 20.0e+6       # secondary (port) relief, 25 % above supply
        valve_gain: 6.7e-8        # g = kq*ki, m^3/(s V Pa^0.5): 40 L/min at 10 V and 1 MPa per edge
        spool_tau_s: 0.010        # first-order spool lag of a 4WREE-10 class valve
        deadband_V: 0.1           # residual spool overlap after the on-board electronics (1 %)
        u_max_V: 10.0             # command range +-10 V
        leakage_m3_per_s_Pa: 1.0e-13   # cross-piston leakage of a worn cylinder
        # Rod-side edges (P->B, B->T) pass this fraction of the cap-side flow: a 2:1 spool,
        # the variant valve makers offer for differential cylinders. With a symmetric spool
        # the arm (area ratio 3.35) cavitates on its cap side whenever its weight overruns
        # the motion (docs/model.md, "valve").
        rod_edge_ratio: 0.5
      # --- Joint friction T_f = a1 (tanh(g1 v) - tanh(g2 v)) + a2 tanh(g3 v) + a3 v -----
      friction:
        a1_Nm: [50.0, 15.0, 5.0]        # Stribeck bump, half the Coulomb level
        a2_Nm: [100.0, 30.0, 10.0]      # Coulomb, about 3 % of each joint's peak gravity torque
        a3_Nms: [15.0, 15.0, 15.0]      # viscous, Table 1 B_i
        g1_s: [100.0, 100.0, 100.0]     # shape: Stribeck rise (s/rad)
        g2_s: [10.0, 10.0, 10.0]        # shape: Stribeck decay (s/rad)
        g3_s: [100.0, 100.0, 100.0]     # shape: Coulomb smoothing (s/rad)
