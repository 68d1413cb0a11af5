r"""Industrial baseline: per-joint PID on the joint angle with flow feed-forward.

.. math::

    u = u_{ff} + K_p e + K_i \int e\,dt + K_d \dot e_f, \qquad e = q_d - \hat q

The feed-forward is what a valve-controlled cylinder needs to move at the reference
speed: the flow :math:`A J \dot q_d` through the metering edge at the measured pressure
drop, :math:`u_{ff} = A J \dot q_d / (g\sqrt{\Delta p})` (cap area extending, annulus
retracting). The derivative acts on the observer's speed (the same observer as C1-C3,
:mod:`exca_funnel_control.estimation`), not on a differentiated noisy angle. The
integrator stops while the command saturates (conditional integration anti-windup), and
the nominal valve deadband is added like in the other controllers. Gains were tuned on
the nominal leveling scenario by a grid search (docs/results.md).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from exca_funnel_control.controllers.base import (
    ControllerInput, ControlOutput, Reference, gain_field, validate_fields)
from exca_funnel_control.controllers.backstepping import C1_F1
from exca_funnel_control.controllers.nominal import NominalModel
from exca_funnel_control.dynamics import ModelInputError
from exca_funnel_control.estimation import JointObserver
from exca_funnel_control.hydraulics import orifice_root

FloatArray = NDArray[np.float64]
T3 = tuple[float, float, float]


@dataclass(frozen=True)
class PIDGains:
    """Per-joint PID gains (boom, arm, bucket)."""

    # Grid search on the nominal leveling scenario (docs/results.md): kp in 5..40 and
    # ki in 0..100 per joint; the boom wants the softest loop (its oil spring is lowest).
    kp: T3 = gain_field((10.0, 20.0, 25.0), "proportional gain", "V/rad", 0.0, 1e4)
    ki: T3 = gain_field((60.0, 60.0, 60.0), "integral gain", "V/(rad s)", 0.0, 1e5)
    kd: T3 = gain_field((0.0, 0.0, 0.0), "derivative gain", "V s/rad", 0.0, 1e3)
    feedforward: float = gain_field(1.0, "scale of the flow feed-forward (0 = off)", "", 0.0, 2.0)
    integral_limit_V: float = gain_field(3.0, "largest integral contribution", "V", 0.0, 10.0)
    observer_bandwidth: float = gain_field(15.0, "speed observer bandwidth", "rad/s", 1.0, 1e3)
    deadband_compensation: bool = gain_field(True, "add the nominal valve deadband to the command")

    def __post_init__(self) -> None:
        for name in ("kp", "ki", "kd"):
            object.__setattr__(self, name, tuple(float(v) for v in getattr(self, name)))
        validate_fields(self)


class PIDController:
    """See the module docstring. Implements controllers.base.Controller."""

    name = "PID"

    def __init__(self, gains: PIDGains, model: NominalModel) -> None:
        self.gains = gains
        self.model = model
        self.observer = JointObserver(gains.observer_bandwidth)
        h = model.machine.hydraulics
        self._u_max, self._g = h.u_max_V, h.valve_gain
        self._deadband = h.deadband_V if gains.deadband_compensation else 0.0
        self.reset()

    def reset(self) -> None:
        self.observer.reset()
        self._integral = np.zeros(3)
        self._t0 = 0.0

    def restart_funnel(self, t: float) -> None:
        self._t0 = float(t)          # only for the C1-funnel statistics

    def step(self, t: float, dt: float, measurement: ControllerInput,
             reference: Reference) -> ControlOutput:
        g, model = self.gains, self.model
        q_m = np.asarray(measurement.q, dtype=float)
        p_m = np.asarray(measurement.pressures, dtype=float)
        if not (math.isfinite(dt) and dt > 0.0):
            raise ModelInputError(f"dt = {dt!r}: must be finite and > 0")
        for name, arr, n in (("q", q_m, 3), ("pressures", p_m, 6), ("reference.q", reference.q, 3),
                             ("reference.qd", reference.qd, 3)):
            if np.shape(arr) != (n,) or not np.all(np.isfinite(arr)):
                raise ModelInputError(f"{name}: expected {n} finite values, got {arr}")
        v_m = None if measurement.qd is None else np.asarray(measurement.qd, dtype=float)
        force = model.force_kN(p_m)
        a_model = (model.accel_from_force(self.observer.q, self.observer.v, force)
                   if self.observer.initialized else np.zeros(3))
        q_hat, v_hat = self.observer.update(q_m, a_model, dt, v_m)
        e = reference.q - q_hat
        ed = reference.qd - v_hat
        # flow feed-forward through the edge that feeds the moving side
        J = model.kin.moment_arms(np.clip(q_hat, model.machine.q_lower, model.machine.q_upper))
        ydot = J * reference.qd
        u_ff = np.zeros(3)
        for i in range(3):
            p1, p2 = float(p_m[2 * i]), float(p_m[2 * i + 1])
            if ydot[i] >= 0.0:
                area, dp, gain = model.A1[i], model.ps - p1, self._g
            else:
                area, dp, gain = model.A2[i], model.ps - p2, self._g * model.rod_ratio
            root = max(orifice_root(dp)[0], 300.0)   # >= 0.09 MPa equivalent: bounded gain
            u_ff[i] = g.feedforward * area * ydot[i] / (gain * root)
        # +V extends a cylinder: up for the boom (J > 0), down for the arm and bucket (J < 0)
        sgn = np.sign(J)
        u_pd = sgn * (np.array(g.kp) * e + np.array(g.kd) * ed)
        u_raw = u_ff + u_pd + sgn * np.array(g.ki) * self._integral
        u = u_raw + self._deadband * np.tanh(u_raw / 0.05)
        u = np.clip(u, -self._u_max, self._u_max)
        # conditional integration: no winding while saturated in the same direction
        push = np.sign(e) * sgn
        sat = (np.abs(u) >= self._u_max) & (np.sign(u) == push)
        ki = np.array(g.ki)
        new_int = self._integral + np.where(sat, 0.0, e * dt)
        limit = np.where(ki > 0.0, g.integral_limit_V / np.maximum(ki, 1e-12), 0.0)
        self._integral = np.clip(new_int, -limit, limit)
        F1 = C1_F1.bound(t - self._t0)[0]
        return ControlOutput(u=u, signals={"e1": -e, "F1": F1, "F1_C1": F1, "q_est": q_hat,
                                           "qd_est": v_hat, "force_kN": force, "u_ff": u_ff,
                                           "u_raw": u_raw})
