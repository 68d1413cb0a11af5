# SPDX-License-Identifier: Apache-2.0
"""The message conventions of the two nodes: labels, QoS, time, messages <-> arrays.

Labels of the vector topics, the QoS profiles, time conversion, JointState,
Float64MultiArray and JointTrajectory messages to and from arrays, and the size limit
of a serialized trajectory. Everything here converts; nothing computes a control law or
a model. Parameter declaration is in :mod:`exca_funnel_control.ros.declare`, the
diagnostics reporter in :mod:`exca_funnel_control.ros.reporter`, the process that runs
a node in :mod:`exca_funnel_control.ros.process`. The message rules
(docs/ros_interface.md):

* joint data is matched **by name** (``boom_joint``, ``arm_joint``, ``bucket_joint``),
  never by position; a message that lacks a required name, repeats a name, has arrays of
  the wrong length or carries NaN/inf is rejected with a :class:`MessageError` saying
  why. JointState may carry other joints too (ignored); a JointTrajectory may not.
* ``std_msgs/Float64MultiArray`` carries fixed-size vectors in the contract's order
  (valve voltages boom, arm, bucket; pressures boom cap, boom rod, arm cap, ...); its
  layout is not required on input and is filled in (one labelled dimension) on output.

QoS (the contract): subscribers to sensor streams use :data:`SENSOR_QOS` (best effort,
keep last 1: they match reliable and best-effort publishers alike), and so does every
subscription that must hear any publisher (the emergency stop, the plant's valve
commands); publishers and the trajectory subscription use :data:`RELIABLE_QOS`
(reliable, keep last 1), so a trajectory is not lost on a lossy link.
"""
from __future__ import annotations

from collections.abc import Sequence
import math

from builtin_interfaces.msg import Duration, Time
import numpy as np
from numpy.typing import ArrayLike, NDArray
from rclpy.event_handler import PublisherEventCallbacks, SubscriptionEventCallbacks
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, MultiArrayDimension
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from exca_funnel_control.model.params import JOINT_NAMES
from exca_funnel_control.reference.trajectory import (
    TrajectoryError,
    TrajectoryLimits,
    WaypointTrajectory,
)

FloatArray = NDArray[np.float64]

#: Order of the 6 chamber pressures on /cylinder_pressures (Pa).
PRESSURE_LABELS = ('boom_cap', 'boom_rod', 'arm_cap', 'arm_rod', 'bucket_cap', 'bucket_rod')
#: Order of the 3 valve voltages on /valve_voltages (V).
VALVE_LABELS = ('boom', 'arm', 'bucket')

SENSOR_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                        reliability=ReliabilityPolicy.BEST_EFFORT,
                        durability=DurabilityPolicy.VOLATILE)
RELIABLE_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                          reliability=ReliabilityPolicy.RELIABLE,
                          durability=DurabilityPolicy.VOLATILE)

#: The one QoS of /emergency_stop in every node and tool that drives valves: best effort,
#: keep last 1. It matches a reliable and a best-effort publisher alike (a reliable
#: subscription never matches a best-effort publisher), and an e-stop source repeats its
#: state (a heartbeat), so a lost sample is replaced by the next.
ESTOP_QOS = SENSOR_QOS

DIAGNOSTICS_TOPIC = '/diagnostics'


#: Event callbacks for publishers and subscriptions that need no QoS event handlers.
#: rclpy gives every publisher and subscription two default handlers (incompatible QoS,
#: incompatible type: a warning each), and its executor visits every handler in Python
#: on every wake-up: with the controller's 30 of them, a wake-up cost 0.27 ms with hot
#: caches and 0.6-1 ms cold, on the sample-to-command path (docs/benchmarks.md). For the
#: plot topics, which nothing depends on, and the best-effort, volatile sensor
#: subscriptions, whose request every offered reliability and durability satisfies. The
#: command, the diagnostics and the trajectory input keep their warnings.
QUIET_PUBLISHER = PublisherEventCallbacks(use_default_callbacks=False)
QUIET_SUBSCRIPTION = SubscriptionEventCallbacks(use_default_callbacks=False)


class MessageError(ValueError):
    """An incoming message breaks the interface contract; the message says how."""


# ---------------------------------------------------------------------------- time
def time_to_seconds(stamp: Time | Duration) -> float:
    """``builtin_interfaces`` Time or Duration as seconds."""
    return stamp.sec + stamp.nanosec * 1e-9


def seconds_to_time(t: float) -> Time:
    """Seconds as a ``builtin_interfaces/Time`` (nanoseconds rounded)."""
    ns = int(round(t * 1e9))
    return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def seconds_to_duration(t: float) -> Duration:
    """Seconds (>= 0) as a ``builtin_interfaces/Duration``."""
    ns = int(round(t * 1e9))
    return Duration(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def now_seconds(node: Node) -> float:
    """Return the node clock's time in seconds (ROS time: follows /clock under use_sim_time)."""
    # Clock.now() wraps the same rcl reading in an rclpy Time, which costs 5x the reading
    # (about 40 µs with cold caches, twice per sample pair on the latency path)
    handle = node.get_clock().handle
    with handle:
        return handle.get_now().nanoseconds * 1e-9


# ---------------------------------------------------------------------------- arrays
def _finite(what: str, values: list[float], labels: Sequence[str]) -> list[float]:
    """``values`` if every one is finite; else MessageError naming the first bad one.

    Lists of floats: the message paths run on the node's latency path, and on 3-6 values
    each numpy call costs more than the check (docs/benchmarks.md).
    """
    if not all(map(math.isfinite, values)):
        i = next(k for k, v in enumerate(values) if not math.isfinite(v))
        raise MessageError(f'{what} of {labels[i]} is {values[i]}: must be finite')
    return values


def _name_index(names: Sequence[str], required: Sequence[str], allow_extra: bool) -> list[int]:
    """Index in ``names`` of every ``required`` name; raises on duplicates or missing ones."""
    seen: dict[str, int] = {}
    for i, name in enumerate(names):
        if name in seen:
            raise MessageError(f'joint name {name!r} appears twice')
        seen[name] = i
    missing = [n for n in required if n not in seen]
    if missing:
        raise MessageError(f'missing joint(s) {missing}; required: {list(required)}')
    extra = [n for n in names if n not in required]
    if extra and not allow_extra:
        raise MessageError(f'unknown joint(s) {extra}; this controller drives {list(required)}')
    return [seen[n] for n in required]


def joint_state_to_arrays(msg: JointState, names: Sequence[str] = JOINT_NAMES
                          ) -> tuple[FloatArray, FloatArray | None]:
    """Positions and velocities of ``names`` from a JointState, matched by name.

    Parameters
    ----------
    msg
        The message; its names may come in any order and include other joints.
    names
        The joints wanted, in the order of the returned arrays.

    Returns
    -------
    q, qd
        Shape (3,): rad and rad/s; ``qd`` is None when the message has no velocities.

    Raises
    ------
    MessageError
        A name is missing or repeated, ``position`` (or a non-empty ``velocity``) does
        not have one value per name, or a value used is not finite.
    """
    index = _name_index(msg.name, names, allow_extra=True)
    n = len(msg.name)
    if len(msg.position) != n:
        raise MessageError(f'position has {len(msg.position)} values for {n} names')
    position = msg.position
    q = _finite('position', [float(position[i]) for i in index], names)
    velocity = msg.velocity
    if len(velocity) == 0:
        return np.array(q), None
    if len(velocity) != n:
        raise MessageError(f'velocity has {len(velocity)} values for {n} names '
                           '(must be one per name, or empty)')
    qd = _finite('velocity', [float(velocity[i]) for i in index], names)
    return np.array(q), np.array(qd)


def joint_state_msg(stamp_s: float, position: ArrayLike, velocity: ArrayLike | None = None,
                    effort: ArrayLike | None = None,
                    names: Sequence[str] = JOINT_NAMES) -> JointState:
    """Return a JointState for ``names``; ``None`` arrays are left empty."""
    msg = JointState()
    msg.header.stamp = seconds_to_time(stamp_s)
    msg.name = list(names)
    msg.position = [float(v) for v in np.asarray(position, dtype=float).reshape(-1)]
    if velocity is not None:
        msg.velocity = [float(v) for v in np.asarray(velocity, dtype=float).reshape(-1)]
    if effort is not None:
        msg.effort = [float(v) for v in np.asarray(effort, dtype=float).reshape(-1)]
    return msg


def float_array_values(msg: Float64MultiArray, labels: Sequence[str], what: str) -> FloatArray:
    """Return the data of a Float64MultiArray that must hold exactly ``len(labels)`` finite values.

    Raises
    ------
    MessageError
        Wrong number of values, or a value is not finite (``what`` and the label of the
        entry are named).
    """
    data = msg.data
    if len(data) != len(labels):
        raise MessageError(f"{what}: expected {len(labels)} values ({', '.join(labels)}), "
                           f"got {len(data)}")
    return np.array(_finite(what, [float(v) for v in data], labels))


def pressures_from_msg(msg: Float64MultiArray) -> FloatArray:
    """Return the 6 chamber pressures (Pa, :data:`PRESSURE_LABELS` order) of a message."""
    return float_array_values(msg, PRESSURE_LABELS, 'pressure')


def voltages_from_msg(msg: Float64MultiArray) -> FloatArray:
    """Return the 3 valve voltages (V, boom, arm, bucket) of /valve_voltages."""
    return float_array_values(msg, VALVE_LABELS, 'voltage')


def float_array_msg(values: ArrayLike, labels: Sequence[str]) -> Float64MultiArray:
    """Return a Float64MultiArray of ``values`` with one dimension labelled ``"a,b,c"``."""
    data = ([float(v) for v in values] if isinstance(values, (list, tuple))
            else np.asarray(values, dtype=float).reshape(-1).tolist())
    msg = Float64MultiArray()
    msg.layout.dim = [MultiArrayDimension(label=','.join(labels), size=len(data),
                                          stride=len(data))]
    msg.data = data
    return msg


# ---------------------------------------------------------------------------- trajectories
def _point_field(points: Sequence[JointTrajectoryPoint], field: str, n: int,
                 required: bool) -> FloatArray | None:
    """Stack one field of every point: (N, n), or None when every point leaves it empty."""
    rows = [getattr(p, field) for p in points]
    sizes = list(map(len, rows))
    if not required and not any(sizes):
        return None
    if sizes.count(n) != len(sizes):
        k = next(i for i, size in enumerate(sizes) if size != n)
        rule = 'one per joint name' if required else \
            'one per joint name, on every point or on none'
        raise MessageError(f'point {k}: {field} has {sizes[k]} values for {n} joint names '
                           f'(must be {rule})')
    try:
        # rclpy keeps float64[] as array('d'): one copy of their bytes, no float objects
        # (a quarter of the cost of numpy reading them as sequences)
        raw = b''.join(rows)
    except TypeError:                    # plain lists (a message built by hand)
        raw = b''
    if len(raw) == 8 * n * len(rows):
        return np.frombuffer(raw, dtype=np.float64).reshape(len(rows), n).copy()
    return np.array([list(r) for r in rows], dtype=float)


def _times_from_start(points: Sequence[JointTrajectoryPoint]) -> FloatArray:
    """Every point's ``time_from_start`` (s), shape (N,)."""
    durations = [p.time_from_start for p in points]
    sec = np.fromiter((d.sec for d in durations), dtype=np.float64, count=len(durations))
    nanosec = np.fromiter((d.nanosec for d in durations), dtype=np.float64,
                          count=len(durations))
    return sec + nanosec * 1e-9


def trajectory_from_msg(msg: JointTrajectory, now_s: float, q_lower: ArrayLike,
                        q_upper: ArrayLike, names: Sequence[str] = JOINT_NAMES,
                        limits: TrajectoryLimits | None = None) -> WaypointTrajectory:
    """Return a JointTrajectory as a :class:`WaypointTrajectory`, like joint_trajectory_controller.

    ``header.stamp`` zero means "start on receipt" (``now_s``), otherwise the stamp is the
    start time on the node clock. ``joint_names`` in any order, all of ``names`` and no
    other; every point needs positions; velocities and accelerations are used when every
    point gives them (a point's effort is ignored).

    With ``limits``, the number of points, the last ``time_from_start`` and the start stamp
    are checked first, before anything is converted (so a 200,000-point message costs a
    length check here), and the waypoints' velocities and accelerations before any
    arithmetic on them. The interpolation is the caller's to check, once spliced
    (:meth:`WaypointTrajectory.check_limits`).

    Raises
    ------
    MessageError
        Joint names or array sizes break the contract.
    exca_funnel_control.reference.trajectory.TrajectoryError
        Times, values, joint limits or ``limits`` are broken (both are ``ValueError``).
    """
    if not msg.points:
        raise MessageError('the trajectory has no points')
    stamp = time_to_seconds(msg.header.stamp)
    if limits is not None:
        limits.check_size(len(msg.points), time_to_seconds(msg.points[-1].time_from_start),
                          0.0 if stamp == 0.0 else stamp - now_s)
    index = _name_index(msg.joint_names, names, allow_extra=False)
    n = len(msg.joint_names)
    positions = _point_field(msg.points, 'positions', n, required=True)
    velocities = _point_field(msg.points, 'velocities', n, required=False)
    accelerations = _point_field(msg.points, 'accelerations', n, required=False)
    return WaypointTrajectory(
        _times_from_start(msg.points),
        positions[:, index],  # type: ignore[index]
        None if velocities is None else velocities[:, index],
        None if accelerations is None else accelerations[:, index],
        start_time=now_s if stamp == 0.0 else stamp, q_lower=q_lower, q_upper=q_upper,
        limits=limits)


#: Upper bound of one JointTrajectoryPoint of 3 joints in CDR (bytes): four float64
#: sequences (length 4, padding 4, 3 x 8) and the Duration (8)
_POINT_CDR_BYTES = 4 * (4 + 4 + 3 * 8) + 8
#: ... and of the rest: header, frame_id and the three joint names, with room
_TRAJECTORY_CDR_SLACK = 4096


def max_trajectory_bytes(max_points: int) -> int:
    """Return the largest serialized JointTrajectory of ``max_points`` points of 3 joints (bytes).

    A larger one is rejected unread (:func:`trajectory_msg_from_serialized`).
    """
    return _TRAJECTORY_CDR_SLACK + _POINT_CDR_BYTES * max_points


def trajectory_msg_from_serialized(data: bytes, max_points: int) -> JointTrajectory:
    """Return a JointTrajectory from the bytes of a raw subscription (``raw=True``).

    It is judged by its size before rclpy builds it: building costs about 10 µs a point in Python
    (a 200,000-point message 2 s, with the GIL held), and that happens before any callback of a
    normal subscription can look at the message.

    Raises
    ------
    exca_funnel_control.reference.trajectory.TrajectoryError
        More bytes than ``max_points`` points can take.
    """
    limit = max_trajectory_bytes(max_points)
    if len(data) > limit:
        raise TrajectoryError(f'the trajectory message has {len(data)} bytes, more than '
                              f'{limit} bytes ({max_points} points, trajectory_max_points)')
    return deserialize_message(data, JointTrajectory)


def joint_trajectory_msg(times_from_start: Sequence[float], positions: ArrayLike,
                         velocities: ArrayLike | None = None,
                         accelerations: ArrayLike | None = None, stamp_s: float = 0.0,
                         names: Sequence[str] = JOINT_NAMES) -> JointTrajectory:
    """Return a JointTrajectory (for clients and tests).

    Rows of ``positions`` (N, 3) in ``names`` order; ``stamp_s`` 0 means "start on receipt".
    """
    msg = JointTrajectory()
    msg.header.stamp = seconds_to_time(stamp_s)
    msg.joint_names = list(names)
    rows = np.asarray(positions, dtype=float)
    vel = None if velocities is None else np.asarray(velocities, dtype=float)
    acc = None if accelerations is None else np.asarray(accelerations, dtype=float)
    for k, t in enumerate(times_from_start):
        point = JointTrajectoryPoint()
        point.time_from_start = seconds_to_duration(float(t))
        point.positions = [float(v) for v in rows[k]]
        if vel is not None:
            point.velocities = [float(v) for v in vel[k]]
        if acc is not None:
            point.accelerations = [float(v) for v in acc[k]]
        msg.points.append(point)
    return msg
