# SPDX-License-Identifier: Apache-2.0
r"""Industrial baseline: per-joint PID on the joint angle with flow feed-forward.

.. math::

    u = u_{ff} + K_p e + K_i \int e\,dt + K_d \dot e_f, \qquad e = q_d - \hat q

The feed-forward is what a valve-controlled cylinder needs to move at the reference
speed: the flow :math:`A J \dot q_d` through the metering edge at the measured pressure
drop, :math:`u_{ff} = A J \dot q_d / (g\sqrt{\Delta p})` (cap area extending, annulus
retracting). The derivative acts on the observer's speed (the same observer as C1-C3,
:mod:`exca_funnel_control.control.observer`), not on a differentiated noisy angle. The
integrator stops while the command saturates (conditional integration anti-windup), and
the nominal valve deadband is added like in the other controllers. Gains were tuned on
the nominal leveling scenario by a grid search (docs/results.md).
"""
from __future__ import annotations

from dataclasses import dataclass
import math

import numpy as np
from numpy.typing import NDArray

from exca_funnel_control.control.common import C1_F1, check_inputs
from exca_funnel_control.control.funnel import bound1
from exca_funnel_control.control.nominal import NominalModel
from exca_funnel_control.control.observer import JointObserver
from exca_funnel_control.model.dynamics import ModelInputError
from exca_funnel_control.model.jit import compiled, deadband_inverse, orifice_root
from exca_funnel_control.model.types import (
    ControllerInput,
    ControlOutput,
    gain_field,
    Reference,
    validate_fields,
)

FloatArray = NDArray[np.float64]
T3 = tuple[float, float, float]


@dataclass(frozen=True)
class PIDGains:
    """Per-joint PID gains (boom, arm, bucket)."""

    # Grid search on the nominal leveling scenario (docs/results.md): kp in 5..40 and
    # ki in 0..100 per joint; the boom wants the softest loop (its oil spring is lowest).
    kp: T3 = gain_field((10.0, 20.0, 25.0), 'proportional gain', 'V/rad', 0.0, 1e4)
    ki: T3 = gain_field((60.0, 60.0, 60.0), 'integral gain', 'V/(rad s)', 0.0, 1e5)
    kd: T3 = gain_field((0.0, 0.0, 0.0), 'derivative gain', 'V s/rad', 0.0, 1e3)
    feedforward: float = gain_field(1.0, 'scale of the flow feed-forward (0 = off)', '', 0.0, 2.0)
    integral_limit_V: float = gain_field(3.0, 'largest integral contribution', 'V', 0.0, 10.0)
    observer_bandwidth: float = gain_field(15.0, 'speed observer bandwidth', 'rad/s', 1.0, 1e3)
    deadband_compensation: bool = gain_field(True, 'add the nominal valve deadband to the command')
    deadband_smoothing_V: float = gain_field(0.05, 'width w of the smooth deadband inverse '
                                             'u = v + d tanh(v / w) (as in C1)', 'V', 1e-3, 1.0)

    def __post_init__(self) -> None:
        for name in ('kp', 'ki', 'kd'):
            object.__setattr__(self, name, tuple(float(v) for v in getattr(self, name)))
        validate_fields(self)


#: names of the 3-vectors in ControlOutput.signals, in the order the step forms them
SIGNALS = ('e1', 'F1', 'F1_C1', 'q_est', 'qd_est', 'force_kN', 'u_ff', 'u_raw')


class PIDController:
    """See the module docstring. Implements model.types.Controller."""

    name = 'PID'

    def __init__(self, gains: PIDGains, model: NominalModel) -> None:
        self.gains = gains
        self.model = model
        self.observer = JointObserver(gains.observer_bandwidth)
        h = model.machine.hydraulics
        self._u_max, self._g = h.u_max_V, h.valve_gain
        self._deadband = (tuple(h.valve_deadbands()) if gains.deadband_compensation
                          else (0.0, 0.0, 0.0))
        self._q_lo, self._q_hi = model.machine.q_lower.tolist(), model.machine.q_upper.tolist()
        self._cap_area, self._rod_area = model.A1.tolist(), model.A2.tolist()   # m^2
        # per joint kp, ki, kd, cap area, rod area (m^2), for pid_joints
        self._joint_data = np.array([gains.kp, gains.ki, gains.kd, self._cap_area,
                                     self._rod_area], dtype=float).T.copy()
        self._out = np.zeros((4, 3))
        self._c1_f1 = C1_F1.params()
        self.reset()

    def reset(self) -> None:
        self.observer.reset()
        self._integral = np.zeros(3)
        self._t0 = 0.0

    def restart_funnel(self, t: float) -> None:
        self._t0 = float(t)          # only for the C1-funnel statistics

    def step(self, t: float, dt: float, measurement: ControllerInput,
             reference: Reference) -> ControlOutput:
        """One PID step (scalar code per joint, as in C1: numpy does not pay on 3-vectors)."""
        g, model = self.gains, self.model
        if not (math.isfinite(dt) and dt > 0.0):
            raise ModelInputError(f'dt = {dt!r}: must be finite and > 0')
        q_m, p_m, (q_r, qd_r, _) = check_inputs(measurement.q, measurement.pressures, reference)
        v_m = None if measurement.qd is None else np.asarray(measurement.qd, dtype=float).tolist()
        force = model.force_kN(p_m)
        a_model = (model.accel_from_force(self.observer.q, self.observer.v, force)
                   if self.observer.initialized else [0.0, 0.0, 0.0])
        q_hat, v_hat = self.observer.update(q_m, a_model, dt, v_m)
        lo, hi = self._q_lo, self._q_hi
        J = model.lengths_and_arms([min(max(q_hat[i], lo[i]), hi[i]) for i in range(3)])[1]
        out = self._out
        pid_joints(tuple(q_hat), tuple(v_hat), tuple(q_r), tuple(qd_r), tuple(J), tuple(p_m),
                   self._joint_data, self._integral, model.ps, self._g, model.rod_ratio,
                   g.feedforward, g.integral_limit_V, self._deadband, g.deadband_smoothing_V,
                   self._u_max, dt, out)
        e_out, u_ff, u_raw, u = out.tolist()
        F1 = [bound1(p0, p, a, t - self._t0)[0] for p0, p, a in self._c1_f1]
        rows = np.array((e_out, F1, F1, q_hat, v_hat, force, u_ff, u_raw))
        return ControlOutput(u=np.array(u), signals=dict(zip(SIGNALS, rows)))

    def with_gains(self, gains: PIDGains, t: float) -> tuple['PIDController', list[str]]:
        """Return a controller with ``gains`` that keeps this one's state.

        The ROS node calls it on ``ros2 param set``; this one is left as it was.

        As control_toolbox's PID: the integral *term* ki * integral(e) is kept, so a new
        ki gives no bump (the stored integral is rescaled by ki_old / ki_new, then held to
        the new integral_limit_V); the speed observer keeps its state. ``t`` (s) is not
        needed here (the interface of ``BacksteppingController.with_gains``).

        Returns
        -------
        controller, reset
            The new controller, and what of the state was reset: the integral of a joint
            whose ki was 0 or becomes 0 (nothing to carry over).
        """
        new = PIDController(gains, self.model)
        new.observer = self.observer.with_bandwidth(gains.observer_bandwidth)
        new._t0 = self._t0
        reset: list[str] = []
        for i in range(3):
            ki_old, ki_new = self.gains.ki[i], gains.ki[i]
            if ki_old > 0.0 and ki_new > 0.0:
                limit = gains.integral_limit_V / ki_new
                # ki_old / ki_new first: the same ki keeps the integral to the bit
                new._integral[i] = min(max(self._integral[i] * (ki_old / ki_new), -limit), limit)
            elif self._integral[i] != 0.0:
                reset.append(f'the integral of joint {i} (ki {ki_old:g} -> {ki_new:g})')
        return new, reset


@compiled
def pid_joints(q_hat: tuple, v_hat: tuple, q_r: tuple, qd_r: tuple, J: tuple, p_m: tuple,
               joint_data: FloatArray, integral: FloatArray, ps: float, valve_gain: float,
               rod_ratio: float, feedforward: float, integral_limit_V: float,
               deadband_V: tuple, width_V: float, u_max_V: float, dt: float,
               out: FloatArray) -> None:
    """Run the PID law of the module docstring for the three joints.

    ``q_hat``, ``v_hat``: the observer's angles and speeds (rad, rad/s); ``q_r``,
    ``qd_r``: the reference; ``J``: the moment arms (m/rad); ``p_m``: the six chamber
    pressures (Pa); ``joint_data`` (3, 5): per joint kp, ki, kd, cap and rod area (m^2);
    ``integral`` (3,): the integrators (rad s), updated in place; ``deadband_V``: per valve
    (V). Writes ``out`` (4, 3):
    rows e1 = q_hat - q_r (rad), the feed-forward, the law's output and the command (V).
    """
    for i in range(3):
        kp, ki, kd = joint_data[i, 0], joint_data[i, 1], joint_data[i, 2]
        e = q_r[i] - q_hat[i]
        ed = qd_r[i] - v_hat[i]
        # flow feed-forward through the edge that feeds the moving side
        ydot = J[i] * qd_r[i]
        if ydot >= 0.0:
            area, dp, gain = joint_data[i, 3], ps - p_m[2 * i], valve_gain
        else:
            area, dp, gain = joint_data[i, 4], ps - p_m[2 * i + 1], valve_gain * rod_ratio
        root = max(orifice_root(dp)[0], 300.0)   # >= 0.09 MPa equivalent: bounded gain
        u_ff = feedforward * area * ydot / (gain * root)
        # +V extends a cylinder: up for the boom (J > 0), down for the arm and bucket (J < 0)
        sgn = 1.0 if J[i] > 0.0 else (-1.0 if J[i] < 0.0 else 0.0)
        u_raw = u_ff + sgn * (kp * e + kd * ed + ki * integral[i])
        ui = deadband_inverse(u_raw, deadband_V[i], width_V)
        u = min(max(ui, -u_max_V), u_max_V)
        # conditional integration: no winding while saturated in the same direction
        push = (1.0 if e > 0.0 else (-1.0 if e < 0.0 else 0.0)) * sgn
        sat = abs(u) >= u_max_V and (1.0 if u > 0.0 else -1.0) == push
        limit = integral_limit_V / max(ki, 1e-12) if ki > 0.0 else 0.0
        integral[i] = min(max(integral[i] + (0.0 if sat else e * dt), -limit), limit)
        out[0, i], out[1, i], out[2, i], out[3, i] = -e, u_ff, u_raw, u
