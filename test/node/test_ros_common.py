# SPDX-License-Identifier: Apache-2.0
"""Messages, QoS (ros.common), parameter declaration (ros.declare), diagnostics (ros.reporter)."""
from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
import gc
import itertools
import math
import time
from typing import Any

import numpy as np
import pytest

rclpy = pytest.importorskip('rclpy')

from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from rclpy.exceptions import ParameterException  # noqa: E402
from rclpy.node import Node  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from rclpy.qos import ReliabilityPolicy  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from std_msgs.msg import Float64MultiArray  # noqa: E402
from trajectory_msgs.msg import JointTrajectory  # noqa: E402

from exca_funnel_control.model.params import JOINT_NAMES, ParameterError, PlantDeviation  # noqa: E402
from exca_funnel_control.model.types import gain_field, validate_fields  # noqa: E402
from exca_funnel_control.reference.trajectory import TrajectoryError  # noqa: E402
from exca_funnel_control.ros.common import (  # noqa: E402
    float_array_msg,
    joint_state_msg,
    joint_state_to_arrays,
    joint_trajectory_msg,
    MessageError,
    PRESSURE_LABELS,
    pressures_from_msg,
    RELIABLE_QOS,
    seconds_to_duration,
    seconds_to_time,
    SENSOR_QOS,
    time_to_seconds,
    trajectory_from_msg,
    voltages_from_msg,
)
from exca_funnel_control.ros.declare import declare_dataclass_parameters  # noqa: E402
from exca_funnel_control.ros.reporter import DiagnosticsReporter, Level  # noqa: E402

Q = np.array([0.2, -1.0, -1.2])           # rad, boom/arm/bucket
QD = np.array([0.01, -0.02, 0.03])        # rad/s
Q_LOWER = np.array([-0.4, -2.8, -3.2])
Q_UPPER = np.array([1.2, -0.4, 0.6])


def _joint_state(names: list[str], position: list[float], velocity: list[float] = ()
                 ) -> JointState:
    return JointState(name=names, position=list(position), velocity=list(velocity))


# ------------------------------------------------------------------ JointState
@pytest.mark.parametrize('order', list(itertools.permutations(range(3))))
def test_joint_state_is_matched_by_name_in_any_order(order: tuple[int, ...]) -> None:
    msg = _joint_state([JOINT_NAMES[i] for i in order], [Q[i] for i in order],
                       [QD[i] for i in order])
    q, qd = joint_state_to_arrays(msg)
    np.testing.assert_array_equal(q, Q)
    np.testing.assert_array_equal(qd, QD)


def test_joint_state_ignores_other_joints_and_gives_no_speed_when_velocity_is_empty() -> None:
    msg = _joint_state(['track_left', *JOINT_NAMES, 'swing_joint'], [9.0, *Q, math.nan])
    q, qd = joint_state_to_arrays(msg)
    np.testing.assert_array_equal(q, Q)
    assert qd is None


@pytest.mark.parametrize('msg, reason', [
    (_joint_state(list(JOINT_NAMES[:2]), list(Q[:2])), r"missing joint\(s\) \['bucket_joint'\]"),
    (_joint_state([*JOINT_NAMES, 'boom_joint'], [*Q, 0.0]), "'boom_joint' appears twice"),
    (_joint_state(list(JOINT_NAMES), list(Q[:2])), 'position has 2 values for 3 names'),
    (_joint_state(list(JOINT_NAMES), list(Q), [0.0, 0.0]), 'velocity has 2 values for 3 names'),
    (_joint_state(list(JOINT_NAMES), [Q[0], math.nan, Q[2]]), 'position of arm_joint is nan'),
    (_joint_state(list(JOINT_NAMES), list(Q), [0.0, 0.0, -math.inf]),
     'velocity of bucket_joint is -inf'),
    (_joint_state([], []), 'missing joint'),
])
def test_joint_state_is_rejected_with_the_reason(msg: JointState, reason: str) -> None:
    with pytest.raises(MessageError, match=reason):
        joint_state_to_arrays(msg)


def test_joint_state_msg_round_trip() -> None:
    msg = joint_state_msg(12.345678901, Q, QD)
    assert list(msg.name) == list(JOINT_NAMES) and len(msg.effort) == 0
    assert time_to_seconds(msg.header.stamp) == pytest.approx(12.345678901, abs=1e-9)
    q, qd = joint_state_to_arrays(msg)
    np.testing.assert_array_equal(q, Q)
    np.testing.assert_array_equal(qd, QD)


@pytest.mark.parametrize('t', [0.0, 1e-9, 0.5, 1.999999999, 1.7e9 + 0.25])
def test_time_conversions_round_trip(t: float) -> None:
    # as exact as a float of seconds can be (2.4e-7 s resolution at 1.7e9 s)
    assert time_to_seconds(seconds_to_time(t)) == pytest.approx(t, rel=2e-16, abs=1e-9)
    assert time_to_seconds(seconds_to_duration(t)) == pytest.approx(t, rel=2e-16, abs=1e-9)
    assert 0 <= seconds_to_time(t).nanosec < 1_000_000_000


# ------------------------------------------------------------------ Float64MultiArray
def test_pressures_and_voltages_keep_the_contract_order() -> None:
    p = np.arange(1.0, 7.0) * 1e6
    msg = float_array_msg(p, PRESSURE_LABELS)
    assert msg.layout.dim[0].label == 'boom_cap,boom_rod,arm_cap,arm_rod,bucket_cap,bucket_rod'
    assert msg.layout.dim[0].size == 6
    np.testing.assert_array_equal(pressures_from_msg(msg), p)
    bare = Float64MultiArray(data=[1.0, -2.0, 3.0])          # no layout: fine
    np.testing.assert_array_equal(voltages_from_msg(bare), [1.0, -2.0, 3.0])


@pytest.mark.parametrize('data, reason', [
    ([1.0] * 5, 'pressure: expected 6 values .*, got 5'),
    ([1.0] * 7, 'got 7'),
    ([], 'got 0'),
    ([1.0, 1.0, math.nan, 1.0, 1.0, 1.0], 'pressure of arm_cap is nan'),
    ([1.0] * 5 + [math.inf], 'pressure of bucket_rod is inf'),
])
def test_pressures_are_rejected_with_the_reason(data: list[float], reason: str) -> None:
    with pytest.raises(MessageError, match=reason):
        pressures_from_msg(Float64MultiArray(data=data))


# ------------------------------------------------------------------ JointTrajectory
GOAL = np.array([[0.3, -1.1, -1.0], [0.4, -1.3, -0.9]])


@pytest.mark.parametrize('order', [(0, 1, 2), (2, 0, 1), (1, 2, 0)])
def test_trajectory_joint_names_in_any_order(order: tuple[int, ...]) -> None:
    names = [JOINT_NAMES[i] for i in order]
    vel = np.array([[0.1, 0.2, 0.3], [0.0, 0.0, 0.0]])
    acc = np.array([[0.5, -0.5, 0.25], [0.0, 0.0, 0.0]])
    msg = joint_trajectory_msg([1.0, 2.0], GOAL[:, order], vel[:, order], acc[:, order],
                               names=names)
    traj = trajectory_from_msg(msg, 50.0, Q_LOWER, Q_UPPER)
    assert (traj.start_time, traj.end_time) == (51.0, 52.0)   # stamp 0: from now = 50 s
    first = traj.sample(51.0)
    np.testing.assert_allclose(first.q, GOAL[0])
    np.testing.assert_allclose(first.qd, vel[0])               # given speeds are used
    np.testing.assert_allclose(first.qdd, acc[0])
    np.testing.assert_allclose(traj.sample(60.0).q, GOAL[1])


def test_trajectory_stamp_gives_the_start_time() -> None:
    msg = joint_trajectory_msg([0.5, 1.5], GOAL, stamp_s=1234.5)
    traj = trajectory_from_msg(msg, 1200.0, Q_LOWER, Q_UPPER)
    assert (traj.start_time, traj.end_time) == (1235.0, 1236.0)


def _mixed_velocities() -> JointTrajectory:
    msg = joint_trajectory_msg([1.0, 2.0], GOAL, velocities=np.zeros((2, 3)))
    msg.points[0].velocities = []
    return msg


def _short_positions() -> JointTrajectory:
    msg = joint_trajectory_msg([1.0, 2.0], GOAL)
    msg.points[1].positions = [0.3, -1.1]
    return msg


@pytest.mark.parametrize('make, error, reason', [
    (lambda: joint_trajectory_msg([1.0], [[*GOAL[0], 0.0]], names=[*JOINT_NAMES, 'stick']),
     MessageError, r"unknown joint\(s\) \['stick'\]"),
    (lambda: joint_trajectory_msg([1.0], [GOAL[0, :2]], names=JOINT_NAMES[:2]),
     MessageError, r"missing joint\(s\) \['bucket_joint'\]"),
    (lambda: joint_trajectory_msg([1.0], [[*GOAL[0], 0.3]], names=[*JOINT_NAMES, 'boom_joint']),
     MessageError, 'appears twice'),
    (lambda: JointTrajectory(joint_names=list(JOINT_NAMES)), MessageError, 'no points'),
    (_short_positions, MessageError, 'point 1: positions has 2 values for 3 joint names'),
    (_mixed_velocities, MessageError, 'on every point or on none'),
    (lambda: joint_trajectory_msg([1.0, 1.0], GOAL), TrajectoryError, 'increase strictly'),
    (lambda: joint_trajectory_msg([1.0], [[0.3, -0.2, -1.0]]), TrajectoryError,
     'outside the joint limits'),
    (lambda: joint_trajectory_msg([1.0], [[0.3, math.inf, -1.0]]), TrajectoryError,
     'must be finite'),
])
def test_trajectory_is_rejected_with_the_reason(make: Any, error: type, reason: str) -> None:
    with pytest.raises(error, match=reason):
        trajectory_from_msg(make(), 0.0, Q_LOWER, Q_UPPER)


def test_message_and_trajectory_errors_are_value_errors() -> None:
    assert issubclass(MessageError, ValueError) and issubclass(TrajectoryError, ValueError)


# ------------------------------------------------------------------ QoS
def test_qos_profiles_follow_the_contract() -> None:
    assert SENSOR_QOS.reliability == ReliabilityPolicy.BEST_EFFORT and SENSOR_QOS.depth == 1
    assert RELIABLE_QOS.reliability == ReliabilityPolicy.RELIABLE and RELIABLE_QOS.depth == 1


# ------------------------------------------------------------------ parameters
@dataclass(frozen=True)
class ExampleGains:
    """A gains dataclass of the kind the controllers define."""

    mode: str = gain_field('fast', 'operating mode', read_only=True)
    k: tuple[float, float, float] = gain_field((1.0, 2.0, 3.0), 'position gain', '1/s', 0.0, 10.0)
    tau_s: float = gain_field(0.02, 'filter time constant', 's', 1e-4, 1.0)
    limit: float = gain_field(5.0, 'speed limit', 'rad/s', 0.0)
    adapt: bool = gain_field(True, 'run the adaptive laws')

    def __post_init__(self) -> None:
        object.__setattr__(self, 'k', tuple(float(v) for v in self.k))
        if self.mode not in ('fast', 'slow'):
            raise ValueError(f'ExampleGains.mode = {self.mode!r}: must be fast or slow')
        validate_fields(self)


@pytest.fixture
def node(ros_context: Any) -> Iterator[Any]:
    made: list[Node] = []

    def make(**overrides: Any) -> Node:
        made.append(Node('params_test', context=ros_context, parameter_overrides=[
            Parameter(k.replace('__', '.'), value=v) for k, v in overrides.items()]))
        return made[-1]

    yield make
    # a finished executor's generator may still hold the node's handles until it is
    # collected; destroy_node waits (in C, without collecting) until they are free
    gc.collect()
    for n in made:
        n.destroy_node()


def test_dataclass_fields_become_described_parameters(node: Any) -> None:
    n = node()
    gains = declare_dataclass_parameters(n, 'gains.', ExampleGains)
    assert gains == ExampleGains()
    k = n.describe_parameter('gains.k')
    assert k.description == 'position gain [1/s]' and not k.read_only
    assert k.additional_constraints == 'finite and in [0, 10] 1/s'
    tau = n.describe_parameter('gains.tau_s')
    assert (tau.floating_point_range[0].from_value, tau.floating_point_range[0].to_value) == \
        (1e-4, 1.0)
    limit = n.describe_parameter('gains.limit')
    assert not limit.floating_point_range                  # one-sided: no ROS range
    assert limit.additional_constraints == 'finite and >= 0 rad/s'
    assert n.describe_parameter('gains.mode').read_only
    assert n.get_parameter('gains.adapt').value is True


def test_an_optional_field_is_a_typed_parameter_without_a_value(node: Any) -> None:
    """PlantDeviation.deadband_V: float | None; None (unset) keeps the nominal deadband."""
    unset = declare_dataclass_parameters(node(), 'deviation.', PlantDeviation,
                                         descriptions={'deadband_V': 'plant deadband, V'})
    assert unset.deadband_V is None
    n = node(deviation__deadband_V=0.2, deviation__mass_scale=[1.0, 1.1, 1.2])
    dev = declare_dataclass_parameters(n, 'deviation.', PlantDeviation)
    assert dev == PlantDeviation(mass_scale=(1.0, 1.1, 1.2), deadband_V=0.2)
    assert n.describe_parameter('deviation.deadband_V').type == Parameter.Type.DOUBLE.value
    assert n.describe_parameter('deviation.mass_scale').description == 'mass_scale'
    with pytest.raises(ParameterError, match=r'^parameter deviation.friction_scale = -1.0'):
        declare_dataclass_parameters(node(deviation__friction_scale=-1.0), 'deviation.',
                                     PlantDeviation)


def test_dataclass_parameters_take_overrides_defaults_and_fixed_fields(node: Any) -> None:
    n = node(gains__k=[0.5, 0.5, 0.5])
    gains = declare_dataclass_parameters(n, 'gains.', ExampleGains,
                                         defaults=ExampleGains(mode='slow', tau_s=0.1),
                                         fixed=('mode',))
    assert gains == ExampleGains(mode='slow', k=(0.5, 0.5, 0.5), tau_s=0.1)
    assert not n.has_parameter('gains.mode')
    assert n.get_parameter('gains.tau_s').value == 0.1


@pytest.mark.parametrize('overrides, message', [
    ({'gains__k': [1.0, 20.0, 1.0]},
     'parameter gains.k = [1.0, 20.0, 1.0]: every value must be finite and in [0, 10] 1/s'),
    ({'gains__limit': -1.0}, 'parameter gains.limit = -1.0: every value must be finite and >= 0'),
    ({'gains__limit': math.nan}, 'parameter gains.limit = nan'),
    ({'gains__k': [1.0, 2.0]}, None),
    ({'gains__mode': 'medium'}, "parameter gains.mode = 'medium': must be fast or slow"),
])
def test_a_bad_value_is_refused_naming_the_parameter_and_the_rule(
        node: Any, overrides: dict[str, Any], message: str | None) -> None:
    n = node(**overrides)
    if message is None:
        # a 2-element k passes the range check; nothing in ExampleGains forbids it, so the
        # declaration succeeds: the dataclass owns shape rules (BacksteppingGains has one)
        assert declare_dataclass_parameters(n, 'gains.', ExampleGains).k == (1.0, 2.0)
        return
    with pytest.raises(ParameterError) as info:
        declare_dataclass_parameters(n, 'gains.', ExampleGains)
    assert message in str(info.value)


def test_ros_itself_refuses_a_value_out_of_a_declared_range(node: Any) -> None:
    n = node(gains__tau_s=5.0)
    with pytest.raises(ParameterException, match='gains.tau_s'):
        declare_dataclass_parameters(n, 'gains.', ExampleGains)


# ------------------------------------------------------------------ diagnostics
def test_diagnostics_are_published_at_once_on_a_change_only(node: Any) -> None:
    from rclpy.executors import SingleThreadedExecutor
    n = node()
    received: list[DiagnosticArray] = []

    def mine(msg: DiagnosticArray) -> None:          # another node's status is not ours
        if any(s.name == 'params_test' for s in msg.status):
            received.append(msg)

    n.create_subscription(DiagnosticArray, '/diagnostics', mine, 10)
    reporter = DiagnosticsReporter(n, 'hw', lambda: {'answer': '42'}, period_s=100.0)
    executor = SingleThreadedExecutor(context=n.context)
    executor.add_node(n)
    try:                     # shut down even on a failure: it holds the node's handles
        deadline = time.monotonic() + 5.0
        while n.count_subscribers('/diagnostics') == 0 or n.count_publishers('/diagnostics') == 0:
            assert time.monotonic() < deadline
            executor.spin_once(timeout_sec=0.01)
        assert reporter.update(Level.ERROR, 'broken')
        assert not reporter.update(Level.ERROR, 'broken')       # no change: nothing sent
        assert reporter.update(Level.OK, 'fine')
        while len(received) < 2:
            assert time.monotonic() < deadline
            executor.spin_once(timeout_sec=0.01)
        executor.spin_once(timeout_sec=0.05)
    finally:
        executor.shutdown()
    assert len(received) == 2
    status = received[0].status[0]
    assert (status.level, status.name, status.message, status.hardware_id) == \
        (b'\x02', 'params_test', 'broken', 'hw')
    assert [(v.key, v.value) for v in status.values] == [('answer', '42')]
    assert received[1].status[0].level == b'\x00'


def test_the_largest_trajectory_is_taken_and_a_longer_one_refused_before_conversion(
        ) -> None:
    """Finding 2 (its cost half): the largest trajectory is taken, a longer one refused early.

    The largest allowed trajectory (500 points, positions only: the dearest, the derivatives
    are estimated) is converted, spliced and checked (2.5-3.7 ms on a quiet machine,
    docs/faults.md: a figure, not asserted here); one of 200,000 points is refused by its count
    before any conversion, so in a fraction of the time the 500 points take, on whatever load
    the machine has.
    """
    from exca_funnel_control.model.types import Reference
    from exca_funnel_control.reference.leveling import LevelingPass
    from exca_funnel_control.reference.trajectory import TrajectoryLimits
    from exca_funnel_control.ros.common import joint_trajectory_msg, trajectory_from_msg
    from exca_funnel_control.safety.monitor import MonitorSettings
    q_lower, q_upper = np.array([-0.4, -2.8, -3.2]), np.array([1.2, -0.4, 0.6])   # rad
    limits: TrajectoryLimits = MonitorSettings().trajectory_limits(q_lower, q_upper)
    q0 = np.array([0.1656, -0.8577, -1.4024])       # rad, start of the leveling pass
    ts, q, _, _ = LevelingPass().waypoints(19.96, 0.04)
    assert len(ts) == limits.max_points
    msg = joint_trajectory_msg(ts + 0.04, q)
    costs = []
    for _ in range(7):                 # CPU time of this thread: the VM's other load aside
        start = time.thread_time()
        new = trajectory_from_msg(msg, 100.0, q_lower, q_upper, limits=limits)
        new.splice(Reference.hold(q[0]), 100.0).check_limits(limits)
        costs.append(time.thread_time() - start)
    huge = joint_trajectory_msg(np.arange(1, 200_001) * 0.001, np.tile(q0, (200_000, 1)))
    # the million objects of that message make a garbage collection due: collect it now
    # and keep it out of the timed call (a collection is not the check's cost)
    gc.collect()
    gc.disable()
    try:
        start = time.thread_time()
        with pytest.raises(TrajectoryError, match='the trajectory has 200000 points, more than'):
            trajectory_from_msg(huge, 100.0, q_lower, q_upper, limits=limits)
        refused = time.thread_time() - start
    finally:
        gc.enable()
    assert refused < 0.5 * min(costs), (refused, costs)
