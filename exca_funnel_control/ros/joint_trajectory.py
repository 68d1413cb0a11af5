# SPDX-License-Identifier: Apache-2.0
"""A JointTrajectory for ``funnel_controller``, judged and made into the reference it follows.

As joint_trajectory_controller executes one; rules: docs/ros_interface.md.

Two stages, so that a trajectory too large is told so before anything costs time:
:func:`screen` (the serialized size, the point count, the duration and the start stamp)
and :func:`build` (names, times, values, limits, and the blend from the running
reference). Both raise :class:`~exca_funnel_control.reference.trajectory.TrajectoryError`
(or ``MessageError``) with the reason.
"""
from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from trajectory_msgs.msg import JointTrajectory

from exca_funnel_control.model.types import Reference
from exca_funnel_control.reference.trajectory import WaypointTrajectory
from exca_funnel_control.ros.common import (
    time_to_seconds,
    trajectory_from_msg,
    trajectory_msg_from_serialized,
)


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
