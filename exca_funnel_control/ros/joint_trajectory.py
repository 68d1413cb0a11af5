# SPDX-License-Identifier: Apache-2.0
"""A JointTrajectory for ``funnel_controller``, judged and made into the reference it follows.

As joint_trajectory_controller executes one; rules: docs/ros_interface.md.

Two stages, so that a trajectory too large is told so before anything costs time:
:func:`screen` (the serialized size, the point count, the duration and the start stamp)
and :func:`build` (names, times, values, limits, and the blend from the running
reference). Both raise :class:`~exca_funnel_control.reference.trajectory.TrajectoryError`
(or ``MessageError``) with the reason. :class:`TrajectoryReceiver` is the node's
``~/joint_trajectory`` callback on them: the Supervisor says whether a trajectory may come
now, the ControlLoop follows the one accepted.
"""
from __future__ import annotations

from collections.abc import Callable, Sequence
import threading
from typing import Any

from rclpy.lifecycle import LifecycleNode
from trajectory_msgs.msg import JointTrajectory

from exca_funnel_control.model.types import Reference
from exca_funnel_control.reference.trajectory import TrajectoryError, WaypointTrajectory
from exca_funnel_control.ros.common import (
    MessageError,
    time_to_seconds,
    trajectory_from_msg,
    trajectory_msg_from_serialized,
)
from exca_funnel_control.ros.guards import callback
from exca_funnel_control.ros.inputs import ControllerInputs
from exca_funnel_control.ros.loop_driver import LoopDriver
from exca_funnel_control.ros.parameters import ControllerParameters
from exca_funnel_control.ros.reporter import format_vector
from exca_funnel_control.safety.control_loop import ControlLoop
from exca_funnel_control.safety.supervisor import State, Supervisor


def screen(msg: JointTrajectory | bytes, t: float, limits: Any) -> JointTrajectory:
    """Make the cheap checks at node-clock time ``t`` (s).

    ``msg`` raw (bytes: judged by its size before rclpy builds the message) or built. Returns the
    message.
    """
    if isinstance(msg, bytes):
        msg = trajectory_msg_from_serialized(msg, limits.max_points)
    if msg.points:
        stamp = time_to_seconds(msg.header.stamp)
        limits.check_size(len(msg.points), time_to_seconds(msg.points[-1].time_from_start),
                          0.0 if stamp == 0.0 else stamp - t)
    return msg


def build(msg: JointTrajectory, t: float, q: Any, running: WaypointTrajectory | None,
          q_lower: Any, q_upper: Any, joints: Sequence[str], limits: Any, min_blend_s: float
          ) -> tuple[WaypointTrajectory, WaypointTrajectory]:
    """Return ``(new, spliced)``: the trajectory of ``msg`` and the reference to follow.

    ``msg`` is received at ``t`` (s). ``new`` is blended (over at least ``min_blend_s``) from the
    running reference at ``t``, or from a hold of the measured ``q`` (rad) when none runs; every
    sample within the limits, clamped as the last line (counted in its clamps).
    """
    new = trajectory_from_msg(msg, t, q_lower, q_upper, names=joints, limits=limits)
    current = Reference.hold(q) if running is None else running.sample(t)
    spliced = new.splice(current, t, min_blend_s)
    spliced.check_limits(limits, tuple(joints))
    spliced.with_clamp(limits)
    return new, spliced


class TrajectoryReceiver:
    """The node's ``~/joint_trajectory`` callback (the main thread's).

    Parameters
    ----------
    node
        The node: its logger.
    now
        The node clock's time (s).
    lifecycle_state
        The node's lifecycle state's label.
    lock
        The node's command lock (the fault latch's order).

    Attributes
    ----------
    machine
        The machine configure loaded (its joint limits), or None before.
    """

    def __init__(self, node: LifecycleNode, *, now: Callable[[], float],
                 lifecycle_state: Callable[[], str], params: ControllerParameters,
                 sup: Supervisor, control: ControlLoop, inputs: ControllerInputs,
                 driver: LoopDriver, lock: threading.RLock) -> None:
        self._node = node
        self._now = now
        self._lifecycle_state = lifecycle_state
        self._params = params
        self._sup = sup
        self._control = control
        self._in = inputs
        self._driver = driver
        self._command_lock = lock
        self.machine: Any = None

    def internal_error(self, what: str, exc: Exception) -> None:
        """Fail safe on an exception in ``what`` (the loop's fail-safe)."""
        self._driver.internal_error(what, exc)

    @callback('~/joint_trajectory')
    def on_trajectory(self, msg: JointTrajectory | bytes) -> None:
        """Judge a trajectory; follow it when accepted, else log why and keep the running one."""
        t = self._now()
        log = self._node.get_logger()
        refusal = self._sup.trajectory_refusal(self._lifecycle_state())
        if refusal is not None:
            log.warn(f'trajectory rejected: {refusal}')
            return
        # RUNNING has a reference to blend from and to keep on a rejection; WAITING not
        waiting = self._sup.state is State.WAITING
        goes_on = '' if waiting else '; the running one goes on'
        # the size, the duration and the start stamp first: they cost nothing, and a
        # trajectory too large is told so, not that the inputs went stale meanwhile
        m = self.machine
        limits = self._params.monitor.trajectory_limits(m.q_lower, m.q_upper)
        counters = self._driver.counters
        try:
            msg = screen(msg, t, limits)
        except TrajectoryError as exc:
            counters.rejected += 1
            log.warn(f'trajectory rejected: {exc}{goes_on}')
            return
        problem = self._in.problem(t)
        if problem is not None:
            log.warn(f'trajectory rejected: inputs not valid: {problem}')
            return
        assert self._in.q is not None
        try:
            new, spliced = build(
                msg, t, self._in.q, None if waiting else self._control.trajectory, m.q_lower,
                m.q_upper, self._params.joints, limits, self._params.min_blend_time)
        except (MessageError, TrajectoryError) as exc:
            counters.rejected += 1
            log.warn(f'trajectory rejected: {exc}{goes_on}')
            return
        with self._command_lock:
            rearm, refusal = self._sup.trajectory_accepted()
        if refusal is not None:
            log.warn(refusal)
            return
        if rearm is not None:
            self._control.rearm(t, self._in.q)
            self._driver.log_running(rearm)
        # the funnel's time starts with the trajectory: at its stamp when that lies ahead
        # (until then the funnel stays at its opening width F(0))
        self._control.follow(spliced, max(t, new.start_time))
        log.info(f'trajectory accepted: {len(msg.points)} points, reaches '
                 f'{format_vector(new.final_position)} rad at t = {spliced.end_time:.3f} s '
                 f'(in {spliced.end_time - t:.3f} s)')
