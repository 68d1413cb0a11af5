r"""The simulated excavator: rigid body, friction, cylinders, chambers and valves.

State ``x`` (15,): ``q`` (rad, 0:3), ``v`` = q' (rad/s, 3:6), chamber pressures
``p`` (Pa, 6:12: boom cap, boom rod, arm cap, arm rod, bucket cap, bucket rod) and
spool positions ``x_v`` (V, 12:15). Input ``u`` (3,): valve command voltages.

.. math::

    M(q)\dot v + C(q,v) v + G(q) + T_f(v) + T_d(t) = J(q)\,(A_1 P_1 - A_2 P_2 + f_{stop})

with the chamber laws of :mod:`exca_funnel_control.hydraulics`, a first-order spool
:math:`\tau_v \dot x_v = \mathrm{sat}(u) - x_v`, and the cylinder end stops. Each stroke
is monotonic in its own joint and its ends sit at the joint limits, so a stop is a stiff
spring-damper on the joint past its limit (:math:`\tau_{stop}` added to the right-hand
side; damping only while moving into the stop, so a stop pushes and never pulls).

Integration (:meth:`ExcavatorPlant.step`): fixed substeps h (default 1 ms) of

1. the spool, exactly (first-order lag under a held command);
2. each chamber pressure by *linearly implicit* Euler,
   :math:`P^+ = P + h f(P) / (1 - h\,\partial f/\partial P)`, with the piecewise-linear
   relief and anti-cavitation flows solved exactly in the same step
   (:func:`~exca_funnel_control.hydraulics.implicit_pressure_update`); stable for any h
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
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from exca_funnel_control.dynamics import RigidBodyModel
from exca_funnel_control.hydraulics import (
    effective_opening, friction_torque, implicit_pressure_update, relief_flow, valve_flows)
from exca_funnel_control.kinematics import CylinderKinematics
from exca_funnel_control.params import Machine, PlantDeviation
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

    def __post_init__(self) -> None:
        if not (0.0 < self.substep_s <= 2.0e-3):
            raise ValueError(f"substep_s = {self.substep_s!r}: must be in (0, 2e-3] s "
                             "(the stability bound in the module docstring)")
        if not (self.stop_stiffness_Nm_per_rad > 0.0 and self.stop_damping_ratio >= 0.0):
            raise ValueError("stop_stiffness_Nm_per_rad must be > 0 and stop_damping_ratio >= 0")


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
                 settings: PlantSettings | None = None) -> None:
        from exca_funnel_control.params import load_machine
        self.nominal = machine if machine is not None else load_machine()
        self.deviation = deviation or PlantDeviation()
        self.machine = self.deviation.apply(self.nominal)
        self.scenario = scenario or Scenario()
        self.settings = settings or PlantSettings()
        self.rigid = RigidBodyModel(urdf_path, self.deviation.mass_scale, self.deviation.inertia_scale)
        self.kin = CylinderKinematics(self.nominal)
        m, h, c, f = self.machine, self.machine.hydraulics, self.machine.cylinders, self.machine.friction
        self._A1 = c.area_cap_m2
        self._A2 = c.area_rod_m2
        self._V0 = c.dead_volume_m3
        self._g = tuple(h.valve_gain * s for s in self.deviation.valve_gain_scale)
        self._beta, self._ps, self._pr, self._prel = h.beta_e_Pa, h.p_supply_Pa, h.p_tank_Pa, h.p_relief_Pa
        self._CL = h.leakage_m3_per_s_Pa
        self._tau_v, self._db, self._umax = h.spool_tau_s, h.deadband_V, h.u_max_V
        self._fric = [(f.a1_Nm[i], f.a2_Nm[i], f.a3_Nms[i], f.g1_s[i], f.g2_s[i], f.g3_s[i])
                      for i in range(3)]
        self._lmin = tuple(float(v) for v in self.kin.l_retracted_m)
        self._ymax = tuple(float(v) for v in self.kin.stroke_max_m)
        self._len = (self.kin.length_1, self.kin.length_2, self.kin.length_3)
        self._arm = (self.kin.moment_arm_1, self.kin.moment_arm_2, self.kin.moment_arm_3)
        self.t_last = 0.0
        self.last_external_torque = np.zeros(3)
        del m

    # ------------------------------------------------------------------ set-up
    def reset(self) -> None:
        """Clear the scenario's fired payloads and the plant's payload."""
        self.scenario.reset()
        self.rigid.set_payload(0.0)

    def equilibrium(self, q0: FloatArray, p_low_Pa: float = 2.0e6) -> FloatArray:
        """State at rest at pose ``q0`` (rad) with the valves centred.

        Each cylinder's force balances gravity (J f = G(q0)); the lower-loaded chamber
        sits at ``p_low_Pa`` (a typical holding back-pressure), the other carries the load.
        """
        q0 = np.asarray(q0, dtype=float)
        lo, hi = self.kin.q_lower, self.kin.q_upper
        if q0.shape != (3,) or not np.all(np.isfinite(q0)) or np.any(q0 < lo) or np.any(q0 > hi):
            raise ValueError(f"q0 = {q0}: must be 3 finite angles within {lo} .. {hi} rad")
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
            raise ValueError(f"q0 = {q0}: holding it needs more than the relief pressure")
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

    def _update_environment(self, t: float, q: FloatArray) -> FloatArray:
        if self.scenario.payloads:
            tip_x = self.rigid.tip_position(q)[0]
            changed, mass = self.scenario.update_payload(t, float(tip_x))
            if changed:
                self.rigid.set_payload(mass, self.scenario.payload_position())
        self.last_external_torque = self.scenario.external_torque(t)
        return self.last_external_torque

    def cylinder_forces(self, x: FloatArray) -> FloatArray:
        """Hydraulic forces A1 P1 - A2 P2 (N) of the three cylinders."""
        p = x[P]
        return np.array([self._A1[i] * p[2 * i] - self._A2[i] * p[2 * i + 1] for i in range(3)])

    # ------------------------------------------------------------------ model
    def derivatives(self, t: float, x: FloatArray, u: FloatArray) -> FloatArray:
        """Continuous-time state derivative x' = f(t, x, u)."""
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
            q1, q2, _, _ = valve_flows(effective_opening(float(xv[i]), self._db), p1, p2,
                                       self._ps, self._pr, self._g[i])
            ql = self._CL * (p1 - p2)
            r1 = relief_flow(p1, self._pr, self._prel)[0]
            r2 = relief_flow(p2, self._pr, self._prel)[0]
            dx[6 + 2 * i] = self._beta / v1 * (q1 - self._A1[i] * ydot - ql + r1)
            dx[7 + 2 * i] = self._beta / v2 * (self._A2[i] * ydot - q2 + ql + r2)
            force = self._A1[i] * p1 - self._A2[i] * p2
            tau[i] = arm * force - friction_torque(vi, *self._fric[i])
            dx[12 + i] = (u[i] - float(xv[i])) / self._tau_v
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
            raise ValueError(f"dt = {dt!r}: must be finite and > 0")
        u = self.saturate(u)
        n = max(1, math.ceil(dt / self.settings.substep_s - 1e-9))
        h = dt / n
        x = np.array(x, dtype=float)
        decay = math.exp(-h / self._tau_v)
        for k in range(n):
            self._substep(t + k * h, x, u, h, decay)
        self.t_last = t + dt
        return x

    def _substep(self, t: float, x: FloatArray, u: FloatArray, h: float, decay: float) -> None:
        q = x[Q]
        tau_d = self._update_environment(t, q)
        tau = [0.0, 0.0, 0.0]
        beta, ps, pr, prel, cl, floor = (self._beta, self._ps, self._pr, self._prel, self._CL,
                                         self.settings.p_floor_Pa)
        for i in range(3):
            qi, vi = float(x[i]), float(x[3 + i])
            xv = float(u[i]) + (float(x[12 + i]) - float(u[i])) * decay
            x[12 + i] = xv
            arm = self._arm[i](qi)
            y = self._len[i](qi) - self._lmin[i]
            ydot = arm * vi
            v1, v2 = self._volumes(i, y)
            a1, a2 = self._A1[i], self._A2[i]
            p1, p2 = float(x[6 + 2 * i]), float(x[7 + 2 * i])
            q1, q2, dq1, dq2 = valve_flows(effective_opening(xv, self._db), p1, p2, ps, pr, self._g[i])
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
