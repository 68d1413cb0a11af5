# SPDX-License-Identifier: Apache-2.0
"""The controller's inputs and their judgement.

/joint_states, /cylinder_pressures, the e-stop heartbeat, and whether another node commands the
valves.

Each sample is converted, judged on arrival by the plausibility rules of
:mod:`exca_funnel_control.safety.monitor` and kept if valid; :meth:`ControllerInputs.problem`
says at a given time why the inputs are not usable (missing, invalid, stale, frozen, late,
ahead, heartbeat lost, a second commander). No clock read: time comes in.
"""
from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from exca_funnel_control.ros.common import (
    joint_state_to_arrays,
    MessageError,
    pressures_from_msg,
    time_to_seconds,
)
from exca_funnel_control.ros.parameters import ControllerParameters
from exca_funnel_control.safety.monitor import (
    ImplausibleInput,
    InputStream,
    JointStateCheck,
    PressureCheck,
)

FloatArray = NDArray[np.float64]


class InputRejected(ValueError):
    """A sample broke a rule; ``topic`` names its stream (its rejection is recorded)."""

    def __init__(self, topic: str, reason: str) -> None:
        super().__init__(reason)
        self.topic = topic


class ControllerInputs:
    """The newest valid samples and the state the rules judge them by.

    Attributes
    ----------
    q, qd, t_sample
        The newest valid joint sample: positions (rad), velocities (rad/s, or None: the
        controller estimates them) and its time (s).
    pressures
        The newest valid 6 chamber pressures (Pa, the contract's order).
    estop_rx_s
        Node-clock time (s) of the last /emergency_stop message (either value).
    other_commanders
        Other publishers of the valve command topic, as last counted.
    """

    def __init__(self, params: ControllerParameters) -> None:
        self._p = params
        self.joints = InputStream('/joint_states', changes='header.stamp has not changed')
        self.pressure_stream = InputStream('/cylinder_pressures',
                                           changes='none of the 6 values has changed')
        self.q: FloatArray | None = None
        self.qd: FloatArray | None = None
        self.t_sample: float | None = None
        self.pressures: FloatArray | None = None
        self.estop_rx_s: float | None = None
        self.other_commanders = 0
        self.valve_topic = '/valve_voltages'
        self._joint_check: JointStateCheck | None = None
        self._pressure_check: PressureCheck | None = None
        self._pressure_index: Any = None

    def configure(self, q_lower: Any, q_upper: Any, pressure_index: Any) -> None:
        """Set the rules for the machine's joint range and the pressure layout's order."""
        self._joint_check = JointStateCheck(self._p.monitor, q_lower, q_upper)
        self._pressure_check = PressureCheck(self._p.monitor)
        self._pressure_index = pressure_index

    # ------------------------------------------------------------------ samples
    def joint_state(self, t: float, msg: JointState, sim_time: bool) -> bool:
        """Take a /joint_states message received at ``t`` (s).

        True if it is a new valid sample (a repeated stamp is the same sample again); raises
        :class:`InputRejected`.
        """
        assert self._joint_check is not None
        try:
            q, qd = joint_state_to_arrays(msg, self._p.joints)
            # stamp_source receive: the arrival is the sample time (a bridge without stamps)
            stamp = (t if self._p.stamp_source == 'receive'
                     else time_to_seconds(msg.header.stamp))
            # every sample judged on arrival, against the last accepted one (monitor.py):
            # its stamp (ahead, behind, zero) unless the clock has not started, its
            # velocity, its jump
            clock_started = t != 0.0 or not sim_time
            age_limit = self._p.stale_timeout if self._p.monitor.check_sample_age else None
            fresh = self._joint_check.check(stamp, q, qd, rx_s=t if clock_started else None,
                                            age_limit_s=age_limit)
        except (MessageError, ImplausibleInput) as exc:
            raise self._rejected(self.joints, str(exc)) from exc
        self.joints.accept(t, fresh, stamp, clock_started=clock_started)
        if fresh:
            self.q, self.qd, self.t_sample = q, qd, stamp
        return fresh

    def pressure_sample(self, t: float, msg: Float64MultiArray, sim_time: bool) -> None:
        """Take a /cylinder_pressures message received at ``t`` (s) or raise InputRejected."""
        assert self._pressure_check is not None
        try:
            p = pressures_from_msg(msg)
            if self._pressure_index is not None:   # pressure_layout: the contract's order
                p = p[self._pressure_index]
            # the stuck rule times on the node's clock, once it runs (a simulated clock
            # reads 0 before its first /clock)
            changed = self._pressure_check.check(p, t if t != 0.0 or not sim_time else None)
        except (MessageError, ImplausibleInput) as exc:
            raise self._rejected(self.pressure_stream, str(exc)) from exc
        self.pressures = p
        self.pressure_stream.accept(t, changed)

    def _rejected(self, stream: InputStream, reason: str) -> InputRejected:
        stream.reject(reason)          # invalid, and ~/reset waits for a run of valid ones
        return InputRejected(stream.topic, reason)

    def clear(self) -> None:
        """Forget every time held: the clock jumped back, they are from the old time line."""
        self.joints.clear()
        self.pressure_stream.clear()
        if self._joint_check is not None and self._pressure_check is not None:
            self._joint_check.reset()
            self._pressure_check.reset()

    # ------------------------------------------------------------------ judgement
    def problem(self, t: float, detail: bool = True) -> str | None:
        """Why the inputs are not usable at ``t`` (missing, invalid, stale, frozen, late or ahead).

        Or the valves cannot be commanded (another node publishes them).
        """
        m, timeout = self._p.monitor, self._p.stale_timeout
        problems = [p for p in (
            self.commanders_problem(),
            self.heartbeat_problem(t, detail),
            self.joints.problem(t, timeout, freeze_timeout_s=timeout,
                                check_age=m.check_sample_age, detail=detail),
            self.pressure_stream.problem(t, timeout,
                                         freeze_timeout_s=m.pressure_freeze_timeout_s,
                                         detail=detail)) if p]
        return '; '.join(problems) if problems else None

    def heartbeat_problem(self, t: float, detail: bool = True) -> str | None:
        """Check the operator's dead-man (estop_heartbeat_timeout > 0).

        No /emergency_stop message of either value for longer than the timeout.
        """
        timeout = self._p.estop_heartbeat_timeout
        if timeout <= 0.0:
            return None
        if self.estop_rx_s is None:
            return (f'no /emergency_stop heartbeat received yet (estop_heartbeat_timeout '
                    f'{timeout:g} s)')
        age = t - self.estop_rx_s
        if age > timeout:
            if not detail:
                return '/emergency_stop heartbeat lost'
            return (f'/emergency_stop heartbeat lost: last message {age:.3f} s ago '
                    f'(estop_heartbeat_timeout {timeout:g} s)')
        return None

    def commanders_problem(self) -> str | None:
        """Another publisher on the valve command topic.

        Two nodes would drive the valves in turn.
        """
        if self.other_commanders <= 0:
            return None
        return (f'{self.other_commanders} other publisher(s) on {self.valve_topic}: only one '
                'node may command the valves (a second controller or a test tool running?)')

    def reset_wait(self) -> str | None:
        """Say why ~/reset waits, or None.

        After a rejected input sample, ~/reset waits for monitor.reset_valid_samples valid samples
        in a row of that stream (issue 17, 7c).
        """
        n = self._p.monitor.reset_valid_samples
        waits = [w for w in (self.joints.reset_problem(n),
                             self.pressure_stream.reset_problem(n)) if w]
        return '; '.join(waits) if waits else None
