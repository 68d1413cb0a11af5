# SPDX-License-Identifier: Apache-2.0
"""ROS 2 glue shared by the two nodes: messages <-> arrays, QoS, the process runner.

Everything here converts or runs; nothing computes a control law or a model. Parameter
declaration is in :mod:`exca_funnel_control.ros.declare`, the diagnostics reporter in
:mod:`exca_funnel_control.ros.reporter`. The message rules (docs/ros_interface.md):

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

from collections.abc import Callable, Sequence
import gc
import math
import signal
import sys
import threading
import types
from typing import Any

from builtin_interfaces.msg import Duration, Time
import numpy as np
from numpy.typing import ArrayLike, NDArray
import rclpy
from rclpy.context import Context
from rclpy.event_handler import PublisherEventCallbacks, SubscriptionEventCallbacks
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message
from rclpy.signals import SignalHandlerOptions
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


# ---------------------------------------------------------------------------- main
#: Errors that mean "the configuration is wrong": reported in one line, no traceback.
CONFIGURATION_ERRORS: tuple[type[BaseException], ...] = (ValueError, OSError, ParameterException)


class StopSignals:
    """SIGINT and SIGTERM raised as ``KeyboardInterrupt`` in the main thread.

    rclpy's own handlers are not used: its SIGTERM handler ends the process with the
    signal's status, and a SIGINT that a background shell ignores would not stop it.
    :meth:`install` sets the handlers, :meth:`ignore` ignores both (a second signal must
    not interrupt a clean-up), :meth:`restore` puts back what was there; ``received``
    lists the signals that came.
    """

    SIGNALS = (signal.SIGINT, signal.SIGTERM)

    def __init__(self) -> None:
        self.received: list[int] = []
        self._previous: dict[int, Any] = {}

    def _interrupt(self, signum: int, frame: types.FrameType | None) -> None:
        self.received.append(signum)
        raise KeyboardInterrupt(signal.Signals(signum).name)

    def install(self) -> "StopSignals":
        self._previous = {s: signal.signal(s, self._interrupt) for s in self.SIGNALS}
        return self

    def ignore(self) -> None:
        for s in self.SIGNALS:
            signal.signal(s, signal.SIG_IGN)

    def restore(self) -> None:
        for s, handler in self._previous.items():
            signal.signal(s, handler)

    @property
    def names(self) -> str:
        """The signals received, e.g. "SIGINT" ("" if none)."""
        return ', '.join(signal.Signals(n).name for n in self.received)


class GroupExecutor(SingleThreadedExecutor):
    """A SingleThreadedExecutor that leaves out the callbacks of some callback groups.

    The node's own thread runs everything but its safety group, which
    :class:`SafetyThread` runs (``can_execute`` keeps those entities out of this wait set).
    """

    def __init__(self, *, context: Context | None = None, exclude: Sequence[Any] = ()) -> None:
        super().__init__(context=context)
        self._exclude = tuple(exclude)

    def can_execute(self, entity: Any) -> bool:
        group = entity.callback_group
        return (all(group is not g for g in self._exclude)
                and super().can_execute(entity))


class _OneGroupExecutor(SingleThreadedExecutor):
    """Waits on the entities of one callback group of one node.

    Without owning the node (the node stays added to its main executor, which wakes on new
    entities).
    """

    def __init__(self, node: Node, group: Any) -> None:
        super().__init__(context=node.context)
        self._node, self._group = node, group

    def get_nodes(self) -> list[Node]:
        return [self._node]

    def can_execute(self, entity: Any) -> bool:
        return entity.callback_group is self._group and super().can_execute(entity)


#: s: the interpreter's switch interval in a process with a SafetyThread: a thread that
#: waits for the GIL gets it within about this long of asking (Python's default: 5 ms)
SAFETY_SWITCH_INTERVAL_S = 0.001


class SafetyThread:
    """Runs one callback group of a node (its e-stop, reset and status) in a thread of its own.

    So they act while the node's main thread is busy in a long callback.

    rclpy's executors take whole nodes; this one waits on the group's entities only
    (:class:`_OneGroupExecutor`), and the main executor must leave them out
    (:class:`GroupExecutor` with ``exclude=[group]``). The group's entities must exist
    before :meth:`start` (this wait set is not woken by new entities). Python's GIL is
    shared: a callback here waits for a thread that runs Python code up to the
    interpreter's switch interval, which :meth:`start` sets to
    :data:`SAFETY_SWITCH_INTERVAL_S` for the process (Python's default 5 ms, once per
    runnable thread ahead of it, would eat the two 10 ms periods the e-stop has).
    """

    def __init__(self, node: Node, group: Any) -> None:
        self._node = node
        self._executor = _OneGroupExecutor(node, group)
        self._thread = threading.Thread(target=self._spin, daemon=True,
                                        name=f'{node.get_name()}_safety')

    def start(self) -> 'SafetyThread':
        sys.setswitchinterval(min(sys.getswitchinterval(), SAFETY_SWITCH_INTERVAL_S))
        self._thread.start()
        return self

    def _spin(self) -> None:
        while True:
            try:
                self._executor.spin()
                return
            except (ExternalShutdownException, KeyboardInterrupt):
                return
            except Exception as exc:  # noqa: BLE001 - the safety path must keep running
                if not self._node.context.ok():
                    return
                self._node.get_logger().error(f'safety thread: {exc!r}')

    def stop(self, timeout_s: float = 2.0) -> None:
        """Stop spinning and wait (up to ``timeout_s``) for the thread to end."""
        self._executor.shutdown(timeout_sec=timeout_s)
        self._thread.join(timeout_s)


class FrozenHeap:
    """The process's heap, moved out of the garbage collector's reach after configure.

    The heap after the controller's configure (numba, Pinocchio, rclpy: about 130,000
    objects) makes each full collection take about 0.1 s, with the GIL held: eleven
    control periods, and the e-stop's thread waiting too. Frozen (``gc.freeze``), they are
    never scanned again, and a full collection of what is allocated later takes
    microseconds (docs/ros_interface.md, "Threads"). A frozen heap is the whole process's:
    only the executable's node freezes (``enabled``), not a node a test makes in-process.
    """

    def __init__(self, enabled: bool, logger: Any) -> None:
        self.enabled = enabled
        self._logger = logger

    def freeze(self) -> None:
        """Collect once and freeze every object alive (the end of configure)."""
        if self.enabled:
            gc.collect()
            gc.freeze()
            self._logger.info(f'garbage collector: {gc.get_freeze_count()} objects frozen '
                              'after configure')

    def unfreeze(self) -> None:
        """Give the frozen objects back to the collector (cleanup; configure freezes again)."""
        if self.enabled:
            gc.unfreeze()


#: longest wait (s) of run_node's executor for work before it looks at the signals
SIGNAL_POLL_S = 0.2


def run_node(make_node: Callable[[Context], Node], name: str,
             args: Sequence[str] | None = None) -> int:
    """Run a node until SIGINT/SIGTERM; the body of both executables' ``main``.

    SIGINT and SIGTERM raise ``KeyboardInterrupt`` in the main thread (rclpy's own signal
    handlers are not installed: rclpy's SIGTERM handler ends the process with the
    signal's status, and a SIGINT a background shell ignores would not stop it). The
    interrupt leaves the executor between two callbacks' bytecodes, never half-way
    through a publish of a shut-down context; the node is then destroyed and the
    context shut down, which also removes Fast DDS's shared-memory files.

    A node with a ``safety_callback_group`` gets that group run in a
    :class:`SafetyThread` beside the main executor; a node with a ``stop()`` method has it
    called before it is destroyed (the controller's lifecycle shutdown: 0 V once).

    Returns
    -------
    int
        0 after a signal or a normal end; 2 if the node could not start because of its
        configuration (the reason is logged as one FATAL line).
    """
    context = Context()
    rclpy.init(args=list(args) if args is not None else None, context=context,
               signal_handler_options=SignalHandlerOptions.NO)
    signals = StopSignals().install()
    node: Node | None = None
    executor: SingleThreadedExecutor | None = None
    safety: SafetyThread | None = None
    try:
        try:
            node = make_node(context)
        except CONFIGURATION_ERRORS as exc:
            rclpy.logging.get_logger(name).fatal(f'cannot start: {exc}')
            return 2
        group = getattr(node, 'safety_callback_group', None)
        executor = GroupExecutor(context=context, exclude=[group] if group is not None else [])
        executor.add_node(node)
        if group is not None:
            safety = SafetyThread(node, group).start()
        # a bounded wait: Python runs the signal handler only between bytecodes, and a
        # node with no timer of its own on this thread (an inactive controller) would
        # otherwise wait in rcl for ever
        while context.ok():
            executor.spin_once(timeout_sec=SIGNAL_POLL_S)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except RuntimeError:
        # A signal that lands while rclpy converts a message in C++ surfaces as a
        # RuntimeError ("Unable to convert call argument") instead of KeyboardInterrupt:
        # after a signal, it is the same clean stop.
        if not signals.received:
            raise
    finally:
        signals.ignore()                   # a second signal must not interrupt the clean-up
        if safety is not None:
            safety.stop()
        if executor is not None:
            executor.shutdown()
        if node is not None:
            stop = getattr(node, 'stop', None)
            if callable(stop):
                try:
                    stop()
                except Exception as exc:  # noqa: BLE001 - the clean-up goes on
                    rclpy.logging.get_logger(name).error(f'stop: {exc!r}')
            # an executor's wait generator left suspended by the signal can hold the node's
            # handles until it is collected, and destroy_node waits for them in C (a
            # suite run's plant_sim did not exit in 15 s after SIGINT)
            gc.collect()
            node.destroy_node()
        rclpy.try_shutdown(context=context)
        signals.restore()
    return 0
