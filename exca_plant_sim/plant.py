# SPDX-License-Identifier: Apache-2.0
r"""The simulated excavator: rigid body, friction, cylinders, chambers and valves.

State ``x`` (15,): ``q`` (rad, 0:3), ``v`` = q' (rad/s, 3:6), chamber pressures
``p`` (Pa, 6:12: boom cap, boom rod, arm cap, arm rod, bucket cap, bucket rod) and
spool positions ``x_v`` (V, 12:15). Input ``u`` (3,): valve command voltages.

.. math::

    M(q)\dot v + C(q,v) v + G(q) + T_f(v) + T_d(t) = J(q)\,(A_1 P_1 - A_2 P_2 + f_{stop})

with the chamber laws of :mod:`exca_funnel_control.model.hydraulics`, a first-order spool
:math:`\tau_v \dot x_v = \mathrm{sat}(u) - x_v`, and the cylinder end stops. Each stroke
is monotonic in its own joint and its ends sit at the joint limits, so a stop is a stiff
spring-damper on the joint past its limit (:math:`\tau_{stop}` added to the right-hand
side; damping only while moving into the stop, so a stop pushes and never pulls).

Integration (:meth:`ExcavatorPlant.step`): fixed substeps h (default 1 ms) of

1. the spool, exactly (first-order lag under a held command);
2. each chamber pressure by *linearly implicit* Euler,
   :math:`P^+ = P + h f(P) / (1 - h\,\partial f/\partial P)`, with the piecewise-linear
   relief and anti-cavitation flows solved exactly in the same step
   (:func:`~exca_funnel_control.model.hydraulics.implicit_pressure_update`); stable for any h
   in the stiff self-modes (orifice near zero drop, relief conductances: eigenvalues
   up to about 1e5 1/s);
3. the mechanics by symplectic Euler (v first, with the new pressures, then q). For
   the oscillatory hydraulic-spring / inertia modes (at most about 600 rad/s for the
   bucket at its smallest volume) symplectic Euler is stable for :math:`\omega h < 2`;
   h = 1 ms gives :math:`\omega h \le 0.6`. A joint on its stop is integrated
   implicitly, :math:`(M + hD + h^2K)\,v^+ = M v + h(\tau - b - K(q - q_{lim}))`, so the
   stop's stiffness does not bound h.

:meth:`derivatives` is the same model in continuous time, for reference integrators and
tests (``test_plant.py`` checks that :meth:`step` converges to an RK4 solution of it).

Plant effects (:class:`~exca_plant_sim.effects.PlantEffects`, all off by default): the
plant's own edge ratio, absolute spool lags, the Coulomb scale of the tanh law, hose
volume and moved centres of mass are parameters of the default substep; the others (edge
gains per direction, asymmetric deadbands, rated flow, second-order or rate-limited
spool, LuGre friction, air in the oil, pump-limited supply) run in
:func:`~exca_plant_sim.kernels.hydraulics_effects`, held to
:meth:`_reference_substep_effects` (``test_plant_effects.py``), at 1.1-1.15x the default
substep's cost (``scripts/bench_effects.py``). Their state outside ``x`` is :attr:`aux`.

Speed (``scripts/bench_plant.py``): :meth:`step` runs each substep's arithmetic (spool,
cylinder kinematics from the tables of
:class:`~exca_funnel_control.model.kinematics.CylinderKinematics`, valve flows, chamber
pressures, friction, integration) in the numba-compiled functions of
:mod:`exca_plant_sim.kernels`, and the rigid body in Pinocchio (ABA in free motion, CRBA
and the bias torques on a stop), called from the substep loop here. The tables are
within 1e-12 m and 1e-9 m/rad of the exact formulas;
``PlantSettings(tabulated_kinematics=False)`` evaluates the exact ones in Python and
passes them in. :meth:`_reference_step` is the same scheme written plainly with the
functions of :mod:`~exca_funnel_control.model.hydraulics` and numpy;
``test_plant_speed.py`` holds the two together, ``test_plant_kernels.py`` the compiled
kernels and their uncompiled source. Within a step, the scenario's external torque is
evaluated once unless a torque step starts or ends inside it (it is piecewise constant in
t), and payload events are checked at every substep with the tip from the planar forward
kinematics (:meth:`~exca_funnel_control.model.dynamics.RigidBodyModel.tip_xz`), so event
timing keeps its 1-substep resolution. Building a plant compiles the kernels, or loads
them from numba's cache, once per process (:func:`~exca_plant_sim.kernels.warm_up`), so
that no compilation happens inside a step.
"""
from __future__ import annotations

from dataclasses import dataclass
import math

import numpy as np
from numpy.typing import NDArray
import pinocchio as pin

from exca_funnel_control.model.dynamics import RigidBodyModel
from exca_funnel_control.model.hydraulics import (
    effective_opening,
    friction_torque,
    implicit_pressure_update,
    relief_flow,
    valve_flows,
)
from exca_funnel_control.model.kinematics import CylinderKinematics
from exca_funnel_control.model.params import Machine, PlantDeviation
from exca_plant_sim import kernels
from exca_plant_sim.effects import (
    BRISTLE_ZETA,
    bulk_modulus,
    LPM,
    lugre_step,
    PlantEffects,
    RELIEF_OVERRIDE_PA,
    second_order_transition,
    spool_step,
    supply_update,
    valve_flows_asym,
)
from exca_plant_sim.scenario import Scenario

FloatArray = NDArray[np.float64]

N_STATE = 15
Q, V, P, XV = slice(0, 3), slice(3, 6), slice(6, 12), slice(12, 15)


@dataclass(frozen=True)
class PlantSettings:
    """Numerical and end-stop settings of the simulator (not machine data)."""

    substep_s: float = 1.0e-3            # integration substep h (1 kHz)
    # Piston on the cylinder head, seen at the joint: 5e6 N m/rad lets the boom (about
    # 4 kN m at its stop) sink 0.05 deg into it. Damping ratio 0.7 of the joint's own
    # inertia: the cushion of a real cylinder end absorbs most of the impact.
    stop_stiffness_Nm_per_rad: float = 5.0e6
    stop_damping_ratio: float = 0.7
    p_floor_Pa: float = 0.0                 # absolute pressure never below vapour (0)
    # cylinder lengths and moment arms from the kinematics tables (fast, within 1e-12 m
    # and 1e-9 m/rad of the exact formulas) or from the exact formulas
    tabulated_kinematics: bool = True

    def __post_init__(self) -> None:
        if not (0.0 < self.substep_s <= 2.0e-3):
            raise ValueError(f'substep_s = {self.substep_s!r}: must be in (0, 2e-3] s '
                             '(the stability bound in the module docstring)')
        if not (self.stop_stiffness_Nm_per_rad > 0.0 and self.stop_damping_ratio >= 0.0):
            raise ValueError('stop_stiffness_Nm_per_rad must be > 0 and stop_damping_ratio >= 0')


def _shift_centres_of_mass(rigid: RigidBodyModel, dx: tuple[float, float, float],
                           dz: tuple[float, float, float]) -> None:
    """Move each link's centre of mass by (dx, dz) m in its own frame.

    In the plant's own Pinocchio model (mass and rotational inertia about the centre of mass kept).
    The payload is added to the shifted bucket (``RigidBodyModel.set_payload`` starts from the link
    inertias it held when built, which this updates too).
    """
    for i, jid in enumerate(range(1, 4)):
        old = rigid.model.inertias[jid]
        lever = old.lever.copy() + np.array([dx[i], 0.0, dz[i]])
        new = pin.Inertia(old.mass, lever, old.inertia.copy())
        rigid.model.inertias[jid] = new
        rigid._nominal[i] = pin.Inertia(new)        # noqa: SLF001 - the payload's base


class ExcavatorPlant:
    """Simulated arm; see the module docstring for the model and the integrator.

    Parameters
    ----------
    machine
        Nominal machine (default: the packaged config/excavator.yaml).
    deviation
        How this plant differs from the nominal machine.
    scenario
        Disturbance and payload events.
    """

    def __init__(self, machine: Machine | None = None, deviation: PlantDeviation | None = None,
                 scenario: Scenario | None = None, urdf_path: str | None = None,
                 settings: PlantSettings | None = None,
                 effects: PlantEffects | None = None) -> None:
        from exca_funnel_control.model.params import load_machine
        self.nominal = machine if machine is not None else load_machine()
        self.deviation = deviation or PlantDeviation()
        self.effects = effects or PlantEffects()
        self.machine = self.deviation.apply(self.nominal)
        self.scenario = scenario or Scenario()
        self.settings = settings or PlantSettings()
        self.rigid = RigidBodyModel(urdf_path, self.deviation.mass_scale,
                                    self.deviation.inertia_scale)
        fx = self.effects
        if any(fx.com_shift_x_m) or any(fx.com_shift_z_m):
            _shift_centres_of_mass(self.rigid, fx.com_shift_x_m, fx.com_shift_z_m)
        self.kin = CylinderKinematics(self.nominal)
        m, h, c, f = (self.machine, self.machine.hydraulics, self.machine.cylinders,
                      self.machine.friction)
        self._A1 = c.area_cap_m2
        self._A2 = c.area_rod_m2
        self._V0 = tuple(v + dv for v, dv in zip(c.dead_volume_m3, fx.hose_volume_m3))
        self._g = tuple(h.valve_gain * s for s in self.deviation.valve_gain_scale)
        # the plant's own valve edges: the machine file's ratio unless the effects set one
        self._rr = h.rod_edge_ratio if fx.rod_edge_ratio is None else fx.rod_edge_ratio
        self._beta, self._ps, self._pr, self._prel = (h.beta_e_Pa, h.p_supply_Pa, h.p_tank_Pa,
                                                      h.p_relief_Pa)
        self._CL = h.leakage_m3_per_s_Pa
        self._tau_v, self._db, self._umax = h.spool_tau_s, h.deadband_V, h.u_max_V
        # per valve: an absolute lag from the effects, else the machine's (times the scale)
        self._tau_vs = tuple(t if t > 0.0 else h.spool_tau_s for t in fx.spool_tau_s)
        cs = fx.coulomb_scale              # x 1.0 is exact: the default plant is unchanged
        self._fric = [(f.a1_Nm[i] * cs, f.a2_Nm[i] * cs, f.a3_Nms[i], f.g1_s[i], f.g2_s[i],
                       f.g3_s[i]) for i in range(3)]
        self._lmin = tuple(float(v) for v in self.kin.l_retracted_m)
        self._ymax = tuple(float(v) for v in self.kin.stroke_max_m)
        self._len_arm = self.kin.evaluators(exact=not self.settings.tabulated_kinematics)
        self._len = tuple((lambda q, f=f: f(q)[0]) for f in self._len_arm)
        self._arm = tuple((lambda q, f=f: f(q)[1]) for f in self._len_arm)
        self._q_lo = tuple(float(v) for v in self.kin.q_lower)
        self._q_hi = tuple(float(v) for v in self.kin.q_upper)
        self._tip_x = self.rigid.tip_x_function()
        self.t_last = 0.0
        self.last_external_torque = np.zeros(3)
        self._fx_loop = fx.needs_effects_loop
        self._setup_kernel_data()
        if self._fx_loop:
            self._setup_effects()
        kernels.warm_up()
        #: state outside the 15-vector (effects only): spool speeds (V/s, 3), LuGre bristle
        #: deflections (rad, 3), supply pressure (Pa)
        self.aux = self._aux_at_rest()
        del m

    def _setup_kernel_data(self) -> None:
        """Set up the arrays of :mod:`exca_plant_sim.kernels` (its layouts).

        Plant-wide data, per joint data, the kinematics tables.
        """
        gp = np.zeros(kernels.N_GP)
        gp[kernels.G_BETA], gp[kernels.G_PS], gp[kernels.G_PR] = self._beta, self._ps, self._pr
        gp[kernels.G_PREL], gp[kernels.G_CL] = self._prel, self._CL
        gp[kernels.G_FLOOR], gp[kernels.G_DB] = self.settings.p_floor_Pa, self._db
        gp[kernels.G_RR] = self._rr
        jp = np.zeros((3, kernels.N_JP))
        for i in range(3):
            jp[i, kernels.J_LMIN], jp[i, kernels.J_YMAX] = self._lmin[i], self._ymax[i]
            jp[i, kernels.J_V0], jp[i, kernels.J_A1] = self._V0[i], self._A1[i]
            jp[i, kernels.J_A2], jp[i, kernels.J_G] = self._A2[i], self._g[i]
            jp[i, kernels.J_FA1:kernels.J_FG3 + 1] = self._fric[i]
            jp[i, kernels.J_QLO], jp[i, kernels.J_QHI] = self._q_lo[i], self._q_hi[i]
        tables = [self.kin.hermite_table(i) for i in range(3)]
        cells = np.zeros((3, max(len(c) for c, _ in tables), 7))
        for i, (c, _) in enumerate(tables):
            cells[i, :len(c)] = c
        self._gp, self._jp, self._cells = gp, jp, cells
        self._tab = np.array([ends for _, ends in tables])
        self._ep = np.zeros((3, kernels.N_EP))
        self._eg = np.zeros(kernels.N_EG)

    def _setup_effects(self) -> None:
        """Per-valve data of the effects loop (exca_plant_sim.effects)."""
        fx, rr = self.effects, self._rr
        # the edge gains, rod-side ones with the edge ratio: (P->A, B->T, A->T, P->B)
        self._edges = tuple((g * fx.edge_gain_PA[i], g * rr * fx.edge_gain_BT[i],
                             g * fx.edge_gain_AT[i], g * rr * fx.edge_gain_PB[i])
                            for i, g in enumerate(self._g))
        self._dbs = tuple((self._db * fx.deadband_scale[i] * (1.0 + fx.deadband_asymmetry[i]),
                           self._db * fx.deadband_scale[i] * (1.0 - fx.deadband_asymmetry[i]))
                          for i in range(3))
        self._qmax = tuple(q * LPM for q in fx.flow_max_lpm)
        self._lugre = None
        if fx.friction_law == 'lugre':
            J = self._smallest_joint_inertias()
            self._lugre = []
            for i in range(3):
                fc, fa3 = self._fric[i][1], self._fric[i][2]   # a2 carries coulomb_scale
                sigma0 = fc / fx.presliding_rad if fc > 0.0 else 0.0
                sigma1 = 2.0 * BRISTLE_ZETA * math.sqrt(sigma0 * J[i])
                self._lugre.append((fc, fx.stiction_ratio * fc, fx.stribeck_speed_rad_s,
                                    sigma0, sigma1, fa3))
                # stick mode sqrt(sigma0 / J) must be resolved by the substep (symplectic
                # Euler: omega h < 2; 0.5 leaves a margin)
                if math.sqrt(sigma0 / J[i]) * self.settings.substep_s > 0.5:
                    raise ValueError(f'presliding_rad = {fx.presliding_rad}: the bristle mode '
                                     f'of joint {i} is too stiff for substep_s = '
                                     f'{self.settings.substep_s} (raise presliding_rad)')
            self._lugre = tuple(self._lugre)
        self._pump = fx.pump_flow_lpm * LPM
        self._vs = fx.supply_volume_m3
        self._p_crack = self._ps - RELIEF_OVERRIDE_PA
        self._k_main = self._pump / RELIEF_OVERRIDE_PA if self._pump > 0.0 else 0.0
        self._air = (fx.air_fraction, fx.polytropic_n)
        self._phi_cache: dict[float, tuple[float, ...]] = {}
        ep, eg, k = self._ep, self._eg, kernels
        for i in range(3):
            ep[i, k.E_GPA:k.E_GPB + 1] = self._edges[i]
            ep[i, k.E_DEXT], ep[i, k.E_DRET] = self._dbs[i]
            ep[i, k.E_QMAX] = self._qmax[i]
            if self._lugre is not None:
                ep[i, k.E_FC:k.E_SIGMA2 + 1] = self._lugre[i]
        eg[k.EG_AIR], eg[k.EG_NPOLY] = self._air
        eg[k.EG_RATE] = fx.spool_rate_V_per_s
        eg[k.EG_SECOND_ORDER] = 1.0 if fx.spool_model == 'second_order' else 0.0
        eg[k.EG_LUGRE] = 1.0 if self._lugre is not None else 0.0
        eg[k.EG_PUMP], eg[k.EG_VS] = self._pump, self._vs
        eg[k.EG_PCRACK], eg[k.EG_KMAIN] = self._p_crack, self._k_main

    def _smallest_joint_inertias(self) -> tuple[float, float, float]:
        """Min over 27 poses of the joint range of each M_ii (kg m^2)."""
        lo, hi = self.kin.q_lower, self.kin.q_upper
        best = [math.inf] * 3
        for a in (0.0, 0.5, 1.0):
            for b in (0.0, 0.5, 1.0):
                for c in (0.0, 0.5, 1.0):
                    q = lo + np.array([a, b, c]) * (hi - lo)
                    d = np.diag(self.rigid.mass_matrix(q))
                    best = [min(best[i], float(d[i])) for i in range(3)]
        return best[0], best[1], best[2]

    def _aux_at_rest(self) -> list[float]:
        return [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, self._ps]

    def _phi(self, h: float) -> tuple[float, ...] | None:
        """Return the second-order spool's transition over ``h`` (None for a first-order spool)."""
        if self.effects.spool_model != 'second_order':
            return None
        phi = self._phi_cache.get(h)
        if phi is None:
            fx = self.effects
            phi = second_order_transition(2.0 * math.pi * fx.spool_wn_hz, fx.spool_zeta, h)
            self._phi_cache[h] = phi
        return phi

    # ------------------------------------------------------------------ set-up
    def reset(self) -> None:
        """Clear the scenario's fired payloads, the plant's payload and :attr:`aux`."""
        self.scenario.reset()
        self.rigid.set_payload(0.0)
        self.aux = self._aux_at_rest()

    def equilibrium(self, q0: FloatArray, p_low_Pa: float = 2.0e6) -> FloatArray:
        """State at rest at pose ``q0`` (rad) with the valves centred.

        Each cylinder's force balances gravity (J f = G(q0)); the lower-loaded chamber
        sits at ``p_low_Pa`` (a typical holding back-pressure), the other carries the load.
        """
        q0 = np.asarray(q0, dtype=float)
        lo, hi = self.kin.q_lower, self.kin.q_upper
        if q0.shape != (3,) or not np.all(np.isfinite(q0)) or np.any(q0 < lo) or np.any(q0 > hi):
            raise ValueError(f'q0 = {q0}: must be 3 finite angles within {lo} .. {hi} rad')
        grav = self.rigid.gravity(q0)
        x = np.zeros(N_STATE)
        x[Q] = q0
        for i in range(3):
            force = grav[i] / self._arm[i](float(q0[i]))
            if force >= 0.0:
                p2 = p_low_Pa
                p1 = (force + self._A2[i] * p2) / self._A1[i]
            else:
                p1 = p_low_Pa
                p2 = (self._A1[i] * p1 - force) / self._A2[i]
            x[6 + 2 * i], x[7 + 2 * i] = p1, p2
        if np.any(x[P] > self._prel):
            raise ValueError(f'q0 = {q0}: holding it needs more than the relief pressure')
        self.aux = self._aux_at_rest()
        return x

    # ------------------------------------------------------------------ helpers
    def saturate(self, u: FloatArray) -> FloatArray:
        """Command as the valve amplifier sees it: limited to +-u_max, non-finite -> 0 V."""
        u = np.asarray(u, dtype=float).reshape(3)
        u = np.where(np.isfinite(u), u, 0.0)
        return np.clip(u, -self._umax, self._umax)

    def _stop_terms(self, q: FloatArray, v: FloatArray,
                    M_diag: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Per joint: penetration past the limit (rad, signed), stiffness and damping."""
        lo, hi = self.kin.q_lower, self.kin.q_upper
        pen = np.where(q < lo, q - lo, np.where(q > hi, q - hi, 0.0))
        k = np.where(pen != 0.0, self.settings.stop_stiffness_Nm_per_rad, 0.0)
        moving_in = pen * v > 0.0
        c = np.where(moving_in, 2.0 * self.settings.stop_damping_ratio * np.sqrt(k * M_diag), 0.0)
        return pen, k, c

    def _volumes(self, i: int, y: float) -> tuple[float, float]:
        ys = min(max(y, 0.0), self._ymax[i])
        return self._V0[i] + self._A1[i] * ys, self._V0[i] + self._A2[i] * (self._ymax[i] - ys)

    def fire_due_events(self, t: float, q: FloatArray) -> None:
        """Fire the scenario's payload events due at ``t`` (s) and load the bucket with them.

        With the arm at ``q`` (rad); for example a payload held from t = 0, before
        :meth:`equilibrium`.
        """
        self._update_environment(t, np.asarray(q, dtype=float))

    def _update_environment(self, t: float, q: FloatArray) -> FloatArray:
        if self.scenario.payloads:
            tip_x = self.rigid.tip_position(q)[0]
            changed, mass = self.scenario.update_payload(t, float(tip_x))
            if changed:
                self.rigid.set_payload(mass, self.scenario.payload_position())
        self.last_external_torque = self.scenario.external_torque(t)
        return self.last_external_torque

    def hydraulic_frequencies(self, x: FloatArray) -> FloatArray:
        r"""Return the one-joint hydraulic natural frequency per joint (rad/s) at ``x``.

        The other joints held (see :meth:`hydraulic_modes` for the coupled arm).

        .. math::

            \omega_h^2 = \frac{J_c^2}{M_{ii}} \Big(\frac{\beta(P_1) A_1^2}{V_1}
                          + \frac{\beta(P_2) A_2^2}{V_2}\Big)

        (the design's robustness notes: the oil springs of both chambers against the joint's own
        inertia :math:`M_{ii}`, with the moment arm :math:`J_c` = dy/dq), with this plant's
        true bulk modulus (air included, at the chamber pressures of ``x``), dead and hose
        volumes, link masses and payload: the reference against which a rule or an
        identification of :math:`\omega_h` can be checked.
        """
        x = np.asarray(x, dtype=float)
        M = self.rigid.mass_matrix(x[Q])
        fx = self.effects
        out = np.zeros(3)
        for i in range(3):
            qi = float(x[i])
            v1, v2 = self._volumes(i, self._len[i](qi) - self._lmin[i])
            b1 = bulk_modulus(float(x[6 + 2 * i]), self._beta, fx.air_fraction, fx.polytropic_n)
            b2 = bulk_modulus(float(x[7 + 2 * i]), self._beta, fx.air_fraction, fx.polytropic_n)
            k = b1 * self._A1[i] ** 2 / v1 + b2 * self._A2[i] ** 2 / v2     # N/m at the rod
            out[i] = math.sqrt(k * self._arm[i](qi) ** 2 / M[i, i])
        return out

    def hydraulic_modes(self, x: FloatArray) -> tuple[FloatArray, FloatArray]:
        r"""Return the arm's coupled hydraulic modes at state ``x``.

        Angular frequencies (rad/s, ascending) and mode shapes (columns, joint-velocity
        directions).

        The eigenvalues of :math:`M(q)^{-1} K` with :math:`K = \mathrm{diag}(k_i J_{c,i}^2)`
        the chambers' oil springs seen at the joints (:meth:`hydraulic_frequencies`; valves
        closed, friction and leakage left out). On a 3-joint arm the arm and bucket modes
        lie well above their one-joint values :math:`\sqrt{K_{ii}/M_{ii}}`; the lowest
        (boom) mode is close to the boom's. A free oscillation of the simulated arm rings
        at these frequencies (test_plant_effects.py).
        """
        x = np.asarray(x, dtype=float)
        M = self.rigid.mass_matrix(x[Q])
        K = np.diag(self.hydraulic_frequencies(x) ** 2 * np.diag(M))
        vals, vecs = np.linalg.eig(np.linalg.solve(M, K))
        order = np.argsort(vals.real)
        return np.sqrt(vals.real[order]), vecs.real[:, order]

    def cylinder_forces(self, x: FloatArray) -> FloatArray:
        """Hydraulic forces A1 P1 - A2 P2 (N) of the three cylinders."""
        p = x[P]
        return np.array([self._A1[i] * p[2 * i] - self._A2[i] * p[2 * i + 1] for i in range(3)])

    # ------------------------------------------------------------------ model
    def derivatives(self, t: float, x: FloatArray, u: FloatArray) -> FloatArray:
        """Continuous-time state derivative x' = f(t, x, u).

        With :class:`PlantEffects` on, the valve, deadband, rated-flow, air and spool-lag
        effects are in it; the effects with a state outside ``x`` (second-order spool,
        LuGre friction, pump-limited supply) and the spool rate limit are not: for those
        it raises NotImplementedError (:meth:`step` is then the model).
        """
        fx = self.effects
        if self._fx_loop and (fx.spool_model != 'first_order' or fx.spool_rate_V_per_s > 0.0
                              or fx.friction_law != 'tanh' or fx.pump_flow_lpm > 0.0):
            raise NotImplementedError('derivatives(): the second-order or rate-limited spool,'
                                      ' LuGre friction and the pump have state outside x')
        x = np.asarray(x, dtype=float)
        u = self.saturate(u)
        q, v, p, xv = x[Q], x[V], x[P], x[XV]
        tau_d = self._update_environment(t, q)
        dx = np.zeros(N_STATE)
        tau = np.zeros(3)
        for i in range(3):
            qi, vi = float(q[i]), float(v[i])
            arm = self._arm[i](qi)
            y = self._len[i](qi) - self._lmin[i]
            ydot = arm * vi
            v1, v2 = self._volumes(i, y)
            p1, p2 = float(p[2 * i]), float(p[2 * i + 1])
            if self._fx_loop:
                q1, q2 = valve_flows_asym(float(xv[i]), p1, p2, self._ps, self._pr,
                                          *self._edges[i], *self._dbs[i], self._qmax[i])[0:2]
                b1 = bulk_modulus(p1, self._beta, fx.air_fraction, fx.polytropic_n)
                b2 = bulk_modulus(p2, self._beta, fx.air_fraction, fx.polytropic_n)
            else:
                q1, q2, _, _ = valve_flows(effective_opening(float(xv[i]), self._db), p1, p2,
                                           self._ps, self._pr, self._g[i], self._rr)
                b1 = b2 = self._beta
            ql = self._CL * (p1 - p2)
            r1 = relief_flow(p1, self._pr, self._prel)[0]
            r2 = relief_flow(p2, self._pr, self._prel)[0]
            dx[6 + 2 * i] = b1 / v1 * (q1 - self._A1[i] * ydot - ql + r1)
            dx[7 + 2 * i] = b2 / v2 * (self._A2[i] * ydot - q2 + ql + r2)
            force = self._A1[i] * p1 - self._A2[i] * p2
            tau[i] = arm * force - friction_torque(vi, *self._fric[i])
            dx[12 + i] = (u[i] - float(xv[i])) / self._tau_vs[i]
        pen, k, c = self._stop_terms(q, v, np.diag(self.rigid.mass_matrix(q)))
        dx[Q] = v
        dx[V] = self.rigid.forward_dynamics(q, v, tau - tau_d - k * pen - c * v)
        return dx

    def step(self, t: float, x: FloatArray, u: FloatArray, dt: float) -> FloatArray:
        """Advance ``x`` from time ``t`` by ``dt`` s under the held command ``u`` (V).

        Runs ``ceil(dt / substep_s)`` equal substeps (see the module docstring).
        Returns the new state; ``x`` is not modified.
        """
        if not (math.isfinite(dt) and dt > 0.0):
            raise ValueError(f'dt = {dt!r}: must be finite and > 0')
        s = np.array(x, dtype=float).reshape(N_STATE)          # a copy
        umax = self._umax
        io = np.zeros((kernels.N_IO, 3))
        io[kernels.IO_U] = [min(max(ui, -umax), umax) if math.isfinite(ui) else 0.0
                            for ui in np.asarray(u, dtype=float).reshape(3).tolist()]
        n = max(1, math.ceil(dt / self.settings.substep_s - 1e-9))
        h = dt / n
        io[kernels.IO_DECAY] = [math.exp(-h / tv) for tv in self._tau_vs]
        if self._fx_loop:
            self._phi_into_eg(h)
        self._run_substeps(t, s, io, h, n)
        self.t_last = t + dt
        self.last_external_torque = io[kernels.IO_TAU_D].copy()
        return s

    def _phi_into_eg(self, h: float) -> None:
        phi = self._phi(h)
        if phi is not None:
            self._eg[kernels.EG_PHI0:kernels.EG_PHI3 + 1] = phi

    def _torque_is_constant(self, t0: float, t1: float) -> bool:
        """Return True if no torque step of the scenario starts or ends in (t0, t1] s."""
        for st in self.scenario.torque_steps:
            if t0 < st.t_start_s <= t1 or t0 < st.t_start_s + st.duration_s <= t1:
                return False
        return True

    def _run_substeps(self, t: float, s: FloatArray, io: FloatArray, h: float, n: int) -> None:
        """Run ``n`` substeps of ``h`` s on the state ``s``, changed in place.

        And on :attr:`aux`, with the effects; ``io`` as :mod:`exca_plant_sim.kernels` lays it out
        (its ``IO_TAU_D`` row ends as the external torque of the last substep).

        Per substep: the scenario's events (here), the hydraulics (compiled kernel), the
        rigid body (Pinocchio), the integration (compiled kernel). The laws and the order of
        operations are those of :meth:`_reference_step`.
        """
        scenario, rigid = self.scenario, self.rigid
        model, data = rigid.model, rigid.data
        aba, crba, nle = pin.aba, pin.crba, pin.nonLinearEffects
        tip_x_of, inf = self._tip_x, math.inf
        gp, jp, cells, tab = self._gp, self._jp, self._cells, self._tab
        tabulated = self.settings.tabulated_kinematics
        len_arm = self._len_arm
        effects = self._fx_loop
        if effects:
            ep, eg = self._ep, self._eg
            aux = np.array(self.aux, dtype=float)
        hydraulics, hydraulics_effects = kernels.hydraulics, kernels.hydraulics_effects
        integrate, stop_step = kernels.integrate, kernels.stop_step
        k_stop = self.settings.stop_stiffness_Nm_per_rad
        zeta = self.settings.stop_damping_ratio
        q, v, tau, tau_d = s[Q], s[V], io[kernels.IO_TAU], io[kernels.IO_TAU_D]
        # external torque: once for the step unless a torque step switches inside it
        t_end = t + (n - 1) * h
        tau_const = self._torque_is_constant(t, t_end)
        if tau_const:
            tau_d[:] = scenario.external_torque(t)
        # payload events: the earliest time trigger, the largest tip-x trigger
        payloads = scenario.payloads
        t_due, x_due = inf, -inf
        for ev in payloads:
            if ev.t_s is not None and ev.t_s < t_due:
                t_due = ev.t_s
            if ev.tip_x_below_m is not None and ev.tip_x_below_m > x_due:
                x_due = ev.tip_x_below_m
        for k in range(n):
            tk = t + k * h
            if not tau_const:
                tau_d[:] = scenario.external_torque(tk)
            if payloads:
                # update_payload fires whatever is due; skip the call when nothing can be
                tip_x = tip_x_of(*q.tolist()) if x_due > -inf else math.nan
                if tk >= t_due or tip_x < x_due:
                    changed, mass = scenario.update_payload(tk, tip_x)
                    if changed:
                        rigid.set_payload(mass, scenario.payload_position())
            if not tabulated:
                for i, qi in enumerate(q.tolist()):
                    io[kernels.IO_LEN, i], io[kernels.IO_ARM, i] = len_arm[i](qi)
            if effects:
                inside = hydraulics_effects(s, aux, io, h, gp, jp, ep, eg, cells, tab,
                                            tabulated)
            else:
                inside = hydraulics(s, io, h, gp, jp, cells, tab, tabulated)
            if inside:
                integrate(s, aba(model, data, q, v, tau), h)
            else:
                stop_step(s, crba(model, data, q), nle(model, data, q, v), io, h, jp,
                          k_stop, zeta)
        if effects:
            self.aux = aux.tolist()

    # ------------------------------------------------------------------ reference
    def _reference_step(self, t: float, x: FloatArray, u: FloatArray, dt: float) -> FloatArray:
        """:meth:`step` written plainly.

        numpy, the hydraulics functions, the kinematics the settings select, Pinocchio FK for the
        tip, the scenario every substep. The specification that the fast loop is tested against;
        not used by the simulator.
        """
        u = self.saturate(u)
        n = max(1, math.ceil(dt / self.settings.substep_s - 1e-9))
        h = dt / n
        x = np.array(x, dtype=float)
        decays = [math.exp(-h / tv) for tv in self._tau_vs]
        for k in range(n):
            if self._fx_loop:
                self._reference_substep_effects(t + k * h, x, u, h, decays)
            else:
                self._reference_substep(t + k * h, x, u, h, decays)
        self.t_last = t + dt
        return x

    def _reference_substep(self, t: float, x: FloatArray, u: FloatArray, h: float,
                           decays: list[float]) -> None:
        q = x[Q]
        tau_d = self._update_environment(t, q)
        tau = [0.0, 0.0, 0.0]
        beta, ps, pr, prel, cl, floor = (self._beta, self._ps, self._pr, self._prel, self._CL,
                                         self.settings.p_floor_Pa)
        for i in range(3):
            qi, vi = float(x[i]), float(x[3 + i])
            xv = float(u[i]) + (float(x[12 + i]) - float(u[i])) * decays[i]
            x[12 + i] = xv
            arm = self._arm[i](qi)
            y = self._len[i](qi) - self._lmin[i]
            ydot = arm * vi
            v1, v2 = self._volumes(i, y)
            a1, a2 = self._A1[i], self._A2[i]
            p1, p2 = float(x[6 + 2 * i]), float(x[7 + 2 * i])
            q1, q2, dq1, dq2 = valve_flows(effective_opening(xv, self._db), p1, p2, ps, pr,
                                           self._g[i], self._rr)
            ql = cl * (p1 - p2)
            c1, c2 = beta / v1, beta / v2
            f1 = c1 * (q1 - a1 * ydot - ql)
            f2 = c2 * (a2 * ydot - q2 + ql)
            j1 = c1 * (dq1 - cl)            # d f1 / d p1 (<= 0)
            j2 = c2 * (-dq2 - cl)           # d f2 / d p2 (<= 0)
            p1 = max(implicit_pressure_update(p1, h, f1, j1, c1, pr, prel), floor)
            p2 = max(implicit_pressure_update(p2, h, f2, j2, c2, pr, prel), floor)
            x[6 + 2 * i], x[7 + 2 * i] = p1, p2
            force = a1 * p1 - a2 * p2
            tau[i] = arm * force - friction_torque(vi, *self._fric[i]) - float(tau_d[i])
        q, v = x[Q], x[V]
        lo, hi = self.kin.q_lower, self.kin.q_upper
        if np.any(q < lo) or np.any(q > hi):
            M = self.rigid.mass_matrix(q)
            pen, k, c = self._stop_terms(q, v, np.diag(M))
            rhs = M @ v + h * (np.array(tau) - self.rigid.nonlinear_effects(q, v) - k * pen)
            x[V] = np.linalg.solve(M + np.diag(h * c + h * h * k), rhs)
        else:
            x[V] += h * self.rigid.forward_dynamics(q, v, np.array(tau))
        x[Q] += h * x[V]

    def _reference_substep_effects(self, t: float, x: FloatArray, u: FloatArray, h: float,
                                   decays: list[float]) -> None:
        """Run :meth:`_reference_substep` with the effects.

        The specification of :func:`~exca_plant_sim.kernels.hydraulics_effects`: numpy state, the
        scenario every substep, the kinematics functions, the laws of
        :mod:`exca_plant_sim.effects`.
        """
        q = x[Q]
        tau_d = self._update_environment(t, q)
        tau = np.zeros(3)
        fx = self.effects
        beta, pr, prel, cl, floor = (self._beta, self._pr, self._prel, self._CL,
                                     self.settings.p_floor_Pa)
        a0, npoly = fx.air_fraction, fx.polytropic_n
        aux = self.aux
        ps = aux[6] if self._pump > 0.0 else self._ps
        q_draw = dq_draw = 0.0
        for i in range(3):
            qi, vi = float(x[i]), float(x[3 + i])
            xv, aux[i] = spool_step(float(x[12 + i]), aux[i], float(u[i]), h, decays[i],
                                    self._phi(h), fx.spool_rate_V_per_s)
            x[12 + i] = xv
            arm = self._arm[i](qi)
            y = self._len[i](qi) - self._lmin[i]
            ydot = arm * vi
            v1, v2 = self._volumes(i, y)
            a1, a2 = self._A1[i], self._A2[i]
            p1, p2 = float(x[6 + 2 * i]), float(x[7 + 2 * i])
            q1, q2, dq1, dq2, qs, dqs = valve_flows_asym(
                xv, p1, p2, ps, pr, *self._edges[i], *self._dbs[i], self._qmax[i])
            q_draw += qs
            dq_draw += dqs
            c1 = bulk_modulus(p1, beta, a0, npoly) / v1
            c2 = bulk_modulus(p2, beta, a0, npoly) / v2
            ql = cl * (p1 - p2)
            f1 = c1 * (q1 - a1 * ydot - ql)
            f2 = c2 * (a2 * ydot - q2 + ql)
            p1 = max(implicit_pressure_update(p1, h, f1, c1 * (dq1 - cl), c1, pr, prel), floor)
            p2 = max(implicit_pressure_update(p2, h, f2, c2 * (-dq2 - cl), c2, pr, prel), floor)
            x[6 + 2 * i], x[7 + 2 * i] = p1, p2
            if self._lugre is not None:
                aux[3 + i], tf = lugre_step(aux[3 + i], vi, h, *self._lugre[i])
            else:
                tf = friction_torque(vi, *self._fric[i])
            tau[i] = arm * (a1 * p1 - a2 * p2) - tf - float(tau_d[i])
        if self._pump > 0.0:
            aux[6] = supply_update(ps, h, self._pump, q_draw, dq_draw,
                                   bulk_modulus(ps, beta, a0, npoly) / self._vs,
                                   self._p_crack, self._k_main)
        q, v = x[Q], x[V]
        lo, hi = self.kin.q_lower, self.kin.q_upper
        if np.any(q < lo) or np.any(q > hi):
            M = self.rigid.mass_matrix(q)
            pen, k, c = self._stop_terms(q, v, np.diag(M))
            rhs = M @ v + h * (tau - self.rigid.nonlinear_effects(q, v) - k * pen)
            x[V] = np.linalg.solve(M + np.diag(h * c + h * h * k), rhs)
        else:
            x[V] += h * self.rigid.forward_dynamics(q, v, tau)
        x[Q] += h * x[V]
