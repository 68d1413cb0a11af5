# SPDX-License-Identifier: Apache-2.0
"""The funnel_controller node against the ROS contract (docs/ros_interface.md).

Every test runs the node in a private context on simulated time that the test itself
publishes on /clock, so ages, timeouts and interpolation are exact and a stalled VM
cannot make a sample look stale. Inputs are hand-built messages; the outputs are read
back from the topics. Most tests use a controller double (a proportional law that
reports a breach beyond a fixed bound), so a fault comes exactly when a test makes one:
with the measured position standing still (no plant here) the real controllers would
breach their funnels as soon as the reference moves. The hold test runs the real C1.
"""
from __future__ import annotations

from collections.abc import Callable, Iterator
import dataclasses
import gc
import math
from typing import Any

import numpy as np
import pytest
import yaml

rclpy = pytest.importorskip('rclpy')

from rclpy.exceptions import InvalidHandle  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from rclpy.qos import QoSProfile, ReliabilityPolicy  # noqa: E402
from rosgraph_msgs.msg import Clock  # noqa: E402
from std_msgs.msg import Float64MultiArray  # noqa: E402
from trajectory_msgs.msg import JointTrajectory  # noqa: E402

from exca_funnel_control.control.factory import COMMISSIONED_GAINS, default_gains  # noqa: E402
from exca_funnel_control.model.params import JOINT_NAMES, load_machine  # noqa: E402
from exca_funnel_control.model.resources import config_path  # noqa: E402
from exca_funnel_control.model.types import Reference  # noqa: E402
from exca_funnel_control.reference.trajectory import WaypointTrajectory  # noqa: E402
from exca_funnel_control.ros.common import (  # noqa: E402
    float_array_msg,
    joint_state_msg,
    joint_trajectory_msg,
    PRESSURE_LABELS,
    seconds_to_time,
)
from exca_funnel_control.ros.controller_node import (  # noqa: E402
    FunnelControllerNode,
    SIGNAL_TOPICS,
)
from exca_funnel_control.ros.parameters import FIXED_GAINS  # noqa: E402
from exca_funnel_control.ros.reporter import format_vector, Level  # noqa: E402
from exca_funnel_control.testing import ControllerHarness, ControllerProbe, ProportionalDouble  # noqa: E402
from exca_funnel_control.testing.harness import DT, Q0, T_START  # noqa: E402
from exca_plant_sim.plant import ExcavatorPlant  # noqa: E402

P0 = ExcavatorPlant().equilibrium(Q0)[6:12]      # Pa, the pressures that hold Q0
RECORD_QOS = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)


class Harness(ControllerHarness):
    """Make the node under test (autostarted, on simulated time) plus a peer node.

    The peer feeds it and records what it says; ``double``: the core controller's double.
    """

    def __init__(self, context: Any, overrides: dict[str, Any] | None = None,
                 double: ProportionalDouble | None = None) -> None:
        self.factory_calls: list[dict[str, Any]] = []

        def factory(kind: str, machine: Any, rigid: Any, gains_overrides: Any) -> Any:
            self.factory_calls.append(dict(gains_overrides))
            return double

        super().__init__(context, overrides, factory if double is not None else None,
                         pressures=P0)


@pytest.fixture
def harness(ros_context: Any) -> Iterator[Callable[..., Harness]]:
    made: list[Harness] = []

    def make(overrides: dict[str, Any] | None = None,
             double: ProportionalDouble | None = None) -> Harness:
        h = Harness(ros_context, overrides, double)
        made.append(h)
        return h

    yield make
    for h in made:
        h.close()


def running(h: Harness, n: int = 5) -> None:
    """Feed valid inputs until the node runs (it starts on the first tick that has them)."""
    h.tick(n)
    level, message, _ = h.last_status()
    assert level == Level.OK, message


# ------------------------------------------------------------------ start-up and hold
def test_waits_with_zero_volts_and_warns_until_inputs_arrive(harness: Callable[..., Harness]
                                                             ) -> None:
    h = harness()
    # no /clock yet: the status still comes, paced by the steady clock
    h.spin_until(lambda: bool(h.diagnostics), timeout_s=3.0)
    level, message, _ = h.diagnostics[-1]
    assert level == Level.WARN and 'waiting for valid inputs and /clock' in message
    h.tick(5, joints=False, pressures=False)
    assert all(np.array_equal(u, np.zeros(3)) for u in h.commands)
    level, message, values = h.last_status()
    assert level == Level.WARN
    assert 'no /joint_states received yet' in message
    assert 'no /cylinder_pressures received yet' in message
    assert values['state'] == 'WAITING'
    h.tick(5, pressures=False)                 # half the inputs are not enough
    assert all(np.array_equal(u, np.zeros(3)) for u in h.commands)
    assert 'no /cylinder_pressures received yet' in h.last_status()[1]


def test_holds_the_first_valid_position_without_a_trajectory(harness: Callable[..., Harness]
                                                             ) -> None:
    h = harness()
    h.tick(3, joints=False, pressures=False)
    first = h.t + DT
    h.tick(50)
    level, message, values = h.last_status()
    assert (level, message, values['state']) == (Level.OK, 'holding position', 'RUNNING')
    stamps = [s for s, _, _ in h.references]
    # the loop runs on the published simulated clock: one step per 10 ms of /clock
    assert stamps[0] >= first - 1e-9 and stamps[-1] == pytest.approx(h.t)
    np.testing.assert_allclose(np.diff(stamps), DT, atol=1e-6)
    for _, q, qd in h.references:
        np.testing.assert_allclose(q, Q0, atol=1e-12)
        np.testing.assert_array_equal(qd, 0.0)
    u = np.array(h.commands[-20:])
    assert np.all(np.isfinite(u)) and np.all(np.abs(u) <= 10.0)


def test_the_control_status_shows_what_c1_adapted_and_pid_shows_none(
        harness: Callable[..., Harness]) -> None:
    h = harness()
    h.tick(30)
    values = h.fresh_status()[2]
    learned = h.node.control_loop.controller.learned_state()
    assert set(learned) == {'adapted_deadband_V', 'flow_gain_extend', 'flow_gain_retract',
                            'load_tare_kN'}
    for key, vector in learned.items():
        assert values[key] == format_vector(vector, 4), key
    # tared at the first step: P0 holds the nominal plant at Q0, the model's own load
    assert 0.0 < np.max(np.abs(learned['load_tare_kN'])) < 0.5, learned['load_tare_kN']
    pid = harness({'controller': 'PID'})
    pid.tick(30)
    assert not set(learned) & set(pid.fresh_status()[2])


def test_trigger_samples_steps_once_per_tick_when_both_samples_are_in(
        harness: Callable[..., Harness]) -> None:
    """trigger: samples. A tick arms the step.

    It runs as soon as a /joint_states and a /cylinder_pressures sample have both arrived after the
    tick, with those samples (so the command follows them by the step time alone). A joint sample
    alone does not step; samples at 200 Hz give one step per 10 ms tick, not two; with no samples
    after a tick there is no step, and a stream that stops is judged stale by the ticks as in timer
    mode.
    """
    double = ProportionalDouble(bound=0.3)
    h = harness({'trigger': 'samples'}, double=double)
    from rosgraph_msgs.msg import Clock

    from exca_funnel_control.ros.common import seconds_to_time

    def period(k: int, samples: int = 2) -> None:
        t = T_START + k * DT
        h.pub_clock.publish(Clock(clock=seconds_to_time(t)))
        h.settle()                                   # the tick at t has run
        for i in range(samples):                     # then pairs at t + 1 ms, t + 6 ms
            steps = len(double.steps)
            h.pub_joints.publish(joint_state_msg(t + 0.001 + 0.005 * i, h.q))
            h.settle()
            assert len(double.steps) == steps        # half a pair: no step
            n = len(h.commands)
            h.pub_pressures.publish(float_array_msg(P0, ['p'] * 6))
            h.settle()
            if i == 0 and k > 0:                     # the pair completes: the step, now
                assert len(double.steps) == steps + 1 and len(h.commands) > n

    h.pub_joints.publish(joint_state_msg(T_START - 0.004, h.q))   # first samples
    h.pub_pressures.publish(float_array_msg(P0, ['p'] * 6))
    h.settle()
    for k in range(12):
        period(k)
    assert h.last_status()[0] == Level.OK
    steps = [(t, s) for (t, _), s in zip(double.steps, double.samples)]
    assert len(steps) >= 10
    ticks = [t for t, _ in steps]
    assert len(set(ticks)) == len(ticks)             # one step per tick
    np.testing.assert_allclose(np.diff(ticks), DT, atol=1e-9)
    for t, sample in steps:                          # ... on the first pair after it
        assert sample == pytest.approx(t + 0.001, abs=1e-9)
    n_steps = len(double.steps)
    period(12, samples=0)                            # a tick without samples: no step
    assert len(double.steps) == n_steps
    for k in range(13, 20):                          # the streams have stopped: stale
        period(k, samples=0)
    level, message, _ = h.last_status()
    assert level == Level.ERROR and '/joint_states' in message
    assert np.array_equal(h.commands[-1], np.zeros(3))


@pytest.mark.parametrize('stamp_offset_s', [0.0, 0.5])
def test_trajectory_is_interpolated_from_the_running_reference(
        harness: Callable[..., Harness], stamp_offset_s: float) -> None:
    """Stamp zero starts on receipt, a later stamp at that time.

    The reference is the quintic through the points, entered from the hold without a jump. (The
    measured position stands still, so the real controllers would breach their funnels: a double
    that never breaches runs here.)
    """
    double = ProportionalDouble(bound=10.0)
    h = harness(double=double)
    running(h)
    goal = Q0 + np.array([0.1, -0.2, 0.1])
    stamp = 0.0 if stamp_offset_s == 0.0 else h.t + stamp_offset_s
    msg = joint_trajectory_msg([0.0, 1.0], [Q0, goal], stamp_s=stamp,
                               names=JOINT_NAMES)
    t0 = h.t                       # received while the simulated clock stands at h.t
    h.send(msg)
    h.tick(int(round((1.6 + stamp_offset_s) / DT)))
    start = t0 if stamp == 0.0 else stamp
    # the funnel's time starts with the trajectory: on receipt, or at a later stamp
    assert double.restarts[-1] == pytest.approx(start, abs=DT)
    expected = WaypointTrajectory([0.0, 1.0], [Q0, goal], start_time=start).splice(
        Reference.hold(Q0), t0, 0.1)
    for t in np.arange(t0 + DT, h.t, 0.1):
        q, qd = h.reference_at(round(t, 9))
        ref = expected.sample(round(t, 9))
        np.testing.assert_allclose(q, ref.q, atol=1e-9)
        np.testing.assert_allclose(qd, ref.qd, atol=1e-9)
    np.testing.assert_allclose(h.references[-1][1], goal, atol=1e-12)
    assert h.last_status()[1] == 'holding position'
    if stamp_offset_s:
        # nothing moves before the stamp: the first point is the current position
        q, _ = h.reference_at(round(t0 + 0.4, 9))
        np.testing.assert_allclose(q, Q0, atol=1e-9)


def test_new_trajectory_replaces_the_running_one_without_a_jump(
        harness: Callable[..., Harness]) -> None:
    double = ProportionalDouble(bound=1.0)
    h = harness(double=double)
    running(h)
    h.send(joint_trajectory_msg([2.0], [Q0 + [0.2, -0.3, 0.2]]))
    h.tick(60)
    goal = Q0 + [-0.1, 0.1, -0.1]
    restarts = len(double.restarts)
    h.send(joint_trajectory_msg([0.0, 1.0], [h.references[-1][1], goal]))
    h.tick(150)
    assert len(double.restarts) == restarts + 1        # the funnel restarts with it
    q = np.array([r[1] for r in h.references])
    qd = np.array([r[2] for r in h.references])
    # no jump: position steps are bounded by the speed, speed steps by the acceleration
    assert np.abs(np.diff(q, axis=0)).max() < 0.01
    assert np.abs(np.diff(qd, axis=0)).max() < 0.1
    assert np.abs(qd[55:70]).max() > 0.05               # it was moving when replaced
    np.testing.assert_allclose(q[-1], goal, atol=1e-12)


def test_invalid_trajectories_are_rejected_and_the_running_one_goes_on(
        harness: Callable[..., Harness]) -> None:
    h = harness(double=ProportionalDouble(bound=10.0))
    running(h)
    goal = Q0 + np.array([0.1, -0.1, 0.1])
    t0 = h.t
    h.send(joint_trajectory_msg([0.0, 2.0], [Q0, goal]))
    expected = WaypointTrajectory([0.0, 2.0], [Q0, goal], start_time=t0).splice(
        Reference.hold(Q0), t0, 0.1)
    far = Q0 + [0.0, 0.0, 5.0]
    unknown = joint_trajectory_msg([1.0], [list(Q0) + [0.0]],
                                   names=list(JOINT_NAMES) + ['stick_joint'])
    missing = joint_trajectory_msg([1.0], [Q0[:2]], names=JOINT_NAMES[:2])
    mixed = joint_trajectory_msg([1.0, 2.0], [Q0, goal], velocities=[[0.0] * 3, [0.0] * 3])
    mixed.points[1].velocities = []
    cases = {
        "unknown joint(s) ['stick_joint']": unknown,
        "missing joint(s) ['bucket_joint']": missing,
        'must increase strictly': joint_trajectory_msg([1.0, 1.0], [Q0, goal]),
        'must be finite': joint_trajectory_msg([1.0], [[Q0[0], math.nan, Q0[2]]]),
        'outside the joint limits': joint_trajectory_msg([1.0], [far]),
        'lies in the past': joint_trajectory_msg([0.5], [goal], stamp_s=h.t - 5.0),
        'on every point or on none': mixed,
        'has no points': JointTrajectory(joint_names=list(JOINT_NAMES)),
    }
    for reason, msg in cases.items():
        n = len(h.logs)
        h.send(msg)
        rejection = [m for m in h.logs[n:] if 'rejected' in m]
        assert rejection and reason in rejection[0], (reason, h.logs[n:])
        assert 'the running one goes on' in rejection[0]
        h.tick(5)
    h.tick(150)
    for t in np.arange(t0 + DT, h.t, 0.25):
        np.testing.assert_allclose(h.reference_at(round(t, 9))[0],
                                   expected.sample(round(t, 9)).q, atol=1e-9)
    level, message, values = h.fresh_status()
    assert level == Level.OK and values['rejected_messages'] == str(len(cases))


# ------------------------------------------------------------------ fail-safe
INVALID_INPUTS = {
    "missing joint(s) ['bucket_joint']":
        lambda t: (joint_state_msg(t, Q0[:2], names=JOINT_NAMES[:2]), None),
    "joint name 'arm_joint' appears twice":
        lambda t: (joint_state_msg(t, [*Q0, 0.0], names=[*JOINT_NAMES, 'arm_joint']), None),
    'position has 2 values for 3 names':
        lambda t: (joint_state_msg(t, Q0[:2]), None),
    'position of arm_joint is nan':
        lambda t: (joint_state_msg(t, [Q0[0], math.nan, Q0[2]]), None),
    'velocity of boom_joint is inf':
        lambda t: (joint_state_msg(t, Q0, [math.inf, 0.0, 0.0]), None),
    'pressure: expected 6 values':
        lambda t: (None, float_array_msg(P0[:5], ['p'] * 5)),
    'pressure of arm_rod is nan':
        lambda t: (None, float_array_msg([*P0[:3], math.nan, *P0[4:]], ['p'] * 6)),
}


@pytest.mark.parametrize('reason', list(INVALID_INPUTS))
def test_invalid_input_fails_safe_at_once_and_latches(harness: Callable[..., Harness],
                                                      reason: str) -> None:
    h = harness(double=ProportionalDouble(bound=0.3))
    running(h)
    h.q = Q0 + 0.05                          # a position error: the double commands != 0
    h.tick(2)
    assert np.abs(h.commands[-1]).min() > 0.1
    joints, pressures = INVALID_INPUTS[reason](h.t)
    n = len(h.commands)
    h.publish_inputs(joints, pressures)
    h.spin_until(lambda: len(h.commands) > n)  # 0 V at once, not at the next tick
    np.testing.assert_array_equal(h.commands[-1], 0.0)
    level, message, values = h.last_status()
    assert level == Level.ERROR and reason in message and values['state'] == 'FAULT'
    h.tick(20)                               # valid again: still latched
    assert all(np.array_equal(u, np.zeros(3)) for u in h.commands[n:])
    assert h.last_status()[0] == Level.ERROR


@pytest.mark.parametrize('silent', ['/joint_states', '/cylinder_pressures'])
def test_stale_input_fails_safe_logs_once_and_resumes_on_reset_not_on_a_trajectory(
        harness: Callable[..., Harness], silent: str) -> None:
    double = ProportionalDouble(bound=0.3)
    h = harness(double=double)
    running(h)
    h.q = Q0 + 0.05
    h.tick(2)
    resets = double.resets
    n = len(h.commands)
    h.tick(10, joints=silent != '/joint_states', pressures=silent != '/cylinder_pressures')
    zeros = [k for k, u in enumerate(h.commands[n:]) if np.array_equal(u, np.zeros(3))]
    # stale after 50 ms: the last sample was received 10 ms before its own tick (it came
    # before that tick's /clock), so the 5th silent tick (index 4) sees it 60 ms old
    assert zeros and zeros[0] in (4, 5), zeros
    level, message, _ = h.last_status()
    assert level == Level.ERROR and f'{silent} is stale' in message
    h.tick(20)                                     # fresh again: still latched
    assert all(np.array_equal(u, np.zeros(3)) for u in h.commands[-20:])
    assert sum('fail-safe' in m for m in h.logs) == 1       # logged once, not every cycle
    h.q = Q0 + 0.02                                # the arm sank while the valves were shut
    h.tick(2)
    n = len(h.logs)
    h.send(joint_trajectory_msg([1.0], [Q0]))      # since 0.2 a trajectory does not re-arm
    assert any('rejected: a fault is latched' in m for m in h.logs[n:]), h.logs[n:]
    h.tick(3)
    assert all(np.array_equal(u, np.zeros(3)) for u in h.commands[-3:])
    assert h.reset().success
    h.tick(10)
    assert h.last_status()[0] == Level.OK
    assert double.resets == resets + 1
    # resumed from the measured position, not from where the old reference was
    np.testing.assert_allclose(h.references[-10][1], Q0 + 0.02, atol=1e-9)
    h.send(joint_trajectory_msg([1.0], [Q0]))      # running again: a trajectory is taken
    h.tick(10)
    assert np.abs(h.commands[-1]).max() > 0.0


def test_funnel_breach_fails_safe_until_reset(harness: Callable[..., Harness]
                                                         ) -> None:
    h = harness(double=ProportionalDouble(bound=0.3))
    running(h)
    for k in range(1, 11):                         # the arm falls at 4 rad/s: |e1| > F1
        h.q = Q0 + [0.0, 0.04 * k, 0.0]            # (a jump in one period is implausible)
        h.tick(1)
    np.testing.assert_array_equal(h.commands[-1], 0.0)
    level, message, _ = h.last_status()
    assert level == Level.ERROR and 'funnel breach' in message and 'joint 1' in message
    h.send(joint_trajectory_msg([1.0], [Q0]))
    h.tick(5)
    assert h.last_status()[0] == Level.ERROR and not h.commands[-1].any()   # still latched
    assert h.reset().success
    h.tick(1)
    h.q = h.q + [0.0, 0.005, 0.0]                  # away from the position it re-armed at
    h.tick(5)
    assert h.last_status()[0] == Level.OK and np.abs(h.commands[-1]).max() > 0.0


def test_a_second_valve_commander_fails_safe_until_it_is_gone(harness: Callable[..., Harness]
                                                              ) -> None:
    """Another publisher on /valve_voltages (a second controller, a test tool).

    0 V and ERROR within COMMANDERS_CHECK_S and a period, reset refused while it is there, then
    recovery by the rule. Before any motion it keeps the node waiting.
    """
    from exca_funnel_control.ros.controller_node import COMMANDERS_CHECK_S
    h = harness(double=ProportionalDouble(bound=0.3))
    early = h.peer.create_publisher(Float64MultiArray, '/valve_voltages', 10)
    h.spin_until(lambda: h.peer.count_publishers('/valve_voltages') == 2)
    h.tick(3)
    level, message, _ = h.last_status()
    assert level == Level.WARN and 'waiting for valid inputs' in message
    assert '1 other publisher(s) on /valve_voltages' in message
    assert all(not u.any() for u in h.commands)
    h.peer.destroy_publisher(early)
    h.spin_until(lambda: h.peer.count_publishers('/valve_voltages') == 1)
    running(h, n=int(round(COMMANDERS_CHECK_S / DT)) + 2)
    h.q = Q0 + 0.05
    h.tick(2)
    assert np.abs(h.commands[-1]).max() > 0.0
    other = h.peer.create_publisher(Float64MultiArray, '/valve_voltages', 10)
    h.spin_until(lambda: h.peer.count_publishers('/valve_voltages') == 2)
    checks = int(round(COMMANDERS_CHECK_S / DT))
    for k in range(checks + 1):
        h.tick(1)
        if not h.commands[-1].any():
            break
    assert k <= checks, 'no fault within COMMANDERS_CHECK_S'
    level, message, values = h.last_status()
    assert level == Level.ERROR and message.startswith('fault (0 V): ')
    assert '1 other publisher(s) on /valve_voltages: only one node may command' in message
    h.tick(5)
    assert all(not u.any() for u in h.commands[-5:])             # latched
    response = h.reset()
    assert not response.success and 'other publisher(s) on /valve_voltages' in response.message
    assert h.fresh_status()[2]['valve_command_publishers'] == '2'
    h.peer.destroy_publisher(other)
    h.spin_until(lambda: h.peer.count_publishers('/valve_voltages') == 1)
    h.tick(checks + 1)
    assert all(not u.any() for u in h.commands[-checks:])        # no recovery on its own
    assert h.reset().success
    h.tick(1)                                      # the tick that re-arms
    h.q = Q0 + 0.06                                # away from the position it holds
    h.tick(2)
    assert h.last_status()[0] == Level.OK and np.abs(h.commands[-1]).max() > 0.0


def test_emergency_stop_latches_until_reset(harness: Callable[..., Harness]) -> None:
    double = ProportionalDouble(bound=0.3)
    h = harness(double=double)
    running(h)
    h.q = Q0 + 0.05
    h.tick(2)
    h.estop(True)
    np.testing.assert_array_equal(h.commands[-1], 0.0)
    assert 'emergency stop' in h.last_status()[1]
    response = h.reset()
    assert not response.success and 'emergency stop still active' in response.message
    h.estop(False)
    h.tick(10)
    assert all(np.array_equal(u, np.zeros(3)) for u in h.commands[-10:])   # still latched
    n = len(h.logs)
    h.send(joint_trajectory_msg([1.0], [Q0]))
    assert any('emergency stop is latched' in m for m in h.logs[n:])
    h.tick(5)
    np.testing.assert_array_equal(h.commands[-1], 0.0)
    resets, steps = double.resets, len(double.steps)
    response = h.reset()
    assert response.success and 'holding' in response.message
    h.tick(5)
    assert double.resets == resets + 1 and len(double.steps) == steps + 5
    level, message, _ = h.last_status()
    assert (level, message) == (Level.OK, 'holding position')
    np.testing.assert_allclose(h.references[-1][1], Q0 + 0.05)   # the position it found


def test_reset_is_refused_while_the_inputs_are_stale(harness: Callable[..., Harness]) -> None:
    h = harness(double=ProportionalDouble(bound=0.3))
    running(h)
    h.tick(10, joints=False)
    response = h.reset()
    assert not response.success and '/joint_states is stale' in response.message
    h.tick(1)
    response = h.reset()
    assert response.success
    h.tick(2)
    assert h.last_status()[0] == Level.OK


def test_a_clock_that_jumps_back_fails_safe_until_reset(harness: Callable[..., Harness]
                                                        ) -> None:
    h = harness(double=ProportionalDouble(bound=0.3))
    running(h)
    h.t = 50.0                                   # the simulation restarted
    h.pub_clock.publish(Clock(clock=seconds_to_time(h.t)))   # rcl re-arms the timer on it
    h.spin_for(0.05)
    h.tick(3)
    np.testing.assert_array_equal(h.commands[-1], 0.0)
    level, message, _ = h.last_status()
    assert level == Level.ERROR and 'the clock jumped back from 100.040 s' in message
    assert h.reset().success
    h.tick(3)
    assert h.last_status()[0] == Level.OK and h.references[-1][0] == pytest.approx(h.t)


# ------------------------------------------------------------------ parameters
@pytest.mark.parametrize('overrides, names', [
    ({'rate_hz': 0.5}, 'rate_hz'),
    ({'stale_timeout': 0.0}, 'stale_timeout'),
    ({'controller': 'C9'}, "parameter controller = 'C9': must be one of C1, C2, C3, PID"),
    ({'trigger': 'sample'}, "parameter trigger = 'sample': must be one of timer, samples"),
    ({'gains.k1': [0.8, -1.0, 0.3]}, 'parameter gains.k1 = [0.8, -1.0, 0.3]: every value '
                                     'must be finite and in [0, 1000] rad/s'),
    ({'gains.k1': [0.8, 0.3]}, 'gains.k1'),
    ({'controller': 'PID', 'gains.kp': [1.0, 2.0, 1e9]}, 'parameter gains.kp'),
    ({'gains.gain_cap': 2.0}, 'gains.gain_cap'),
    ({'machine_file': '/nonexistent/machine.yaml'}, "parameter machine_file = "
                                                    "'/nonexistent/machine.yaml'"),
    ({'rate_hz': 100}, 'rate_hz'),              # an integer where a double is declared
    ({'measured_deadband_V': 1.5}, 'measured_deadband_V'),   # beyond the ramp test's 1 V
])
def test_bad_parameter_is_refused_naming_it(ros_context: Any, overrides: dict[str, Any],
                                            names: str) -> None:
    with pytest.raises(Exception) as info:
        FunnelControllerNode(context=ros_context, parameter_overrides=[
            Parameter(k, value=v) for k, v in {'autostart': True, **overrides}.items()])
    assert names in str(info.value)
    # the refused node's entities are taken down at the refusal, not left to a garbage
    # collection (where rclpy's destroy of a half-built node can wait for ever)
    for node in [o for o in gc.get_objects() if isinstance(o, FunnelControllerNode)]:
        with pytest.raises(InvalidHandle):
            with node.handle:
                pass


def test_a_machine_file_gives_the_gain_rules_k1_and_k2_and_a_set_gain_wins(
        ros_context: Any, tmp_path: Any) -> None:
    """gains.k1 and gains.k2 default to the rule's for the machine file, not the packaged's."""
    text = config_path('excavator.yaml').read_text()
    assert 'beta_e_Pa: 7.0e+8' in text
    soft = tmp_path / 'soft.yaml'
    soft.write_text(text.replace('beta_e_Pa: 7.0e+8', 'beta_e_Pa: 2.1e+8'))   # 0.3 x the oil
    rule = default_gains('C1', machine=load_machine(str(soft)))
    assert rule.k1 != default_gains('C1').k1
    for overrides, k1 in (({}, rule.k1), ({'gains.k1': [0.1, 0.1, 0.1]}, (0.1, 0.1, 0.1))):
        node = FunnelControllerNode(context=ros_context, parameter_overrides=[
            Parameter(k, value=v) for k, v in {'machine_file': str(soft), **overrides}.items()])
        try:
            assert tuple(node.get_parameter('gains.k1').value) == pytest.approx(k1)
            assert tuple(node.get_parameter('gains.k2').value) == pytest.approx(rule.k2)
        finally:
            node.destroy_node()


def test_a_machine_file_with_each_valves_deadband_commissions_the_controller(
        ros_context: Any, tmp_path: Any) -> None:
    """``exca_eval commission``'s file: per-valve deadbands, commissioned gains, no extra flag.

    ``measured_deadband_V`` still overrides the three with one value.
    """
    from rclpy.node import Node

    from exca_funnel_control.evaluation.commission import machine_yaml
    from exca_funnel_control.ros.parameters import (
        deadband_text,
        declare_controller_parameters,
        load_files,
    )
    machine = load_machine()
    path = tmp_path / 'commissioned.yaml'
    path.write_text(machine_yaml(dataclasses.replace(machine, hydraulics=dataclasses.replace(
        machine.hydraulics, deadband_valves_V=(0.05, 0.2, 0.1))), 'test'))
    cases = (({}, (0.05, 0.2, 0.1), 'deadbands [0.05, 0.2, 0.1] V (measured, per valve'),
             ({'measured_deadband_V': 0.15}, (0.15,) * 3, 'deadband 0.15 V (measured)'))
    for extra, valves, text in cases:
        node = Node('params_probe', context=ros_context, parameter_overrides=[
            Parameter(k, value=v) for k, v in {'machine_file': str(path), **extra}.items()])
        try:
            p = declare_controller_parameters(node)
            assert p.commissioned
            assert p.gains.deadband_smoothing_V == COMMISSIONED_GAINS['C1']['deadband_smoothing_V']
            files = load_files(p)
            assert files.machine.hydraulics.valve_deadbands() == pytest.approx(valves)
            assert text in deadband_text(p, files)
        finally:
            node.destroy_node()


def test_trigger_samples_moves_the_tick_off_the_samples_and_back_on_the_system_clock(
        ros_context: Any, monkeypatch: pytest.MonkeyPatch) -> None:
    """The tick phase lock in the node (its logic: test_phase_lock.py).

    On the system clock, driven by hand: the node's clock is the test's, the callbacks are called
    in time order, and the ticks come as rcl times them (the next call moves by the period in force
    when the timer is called). A 200 Hz stream whose samples arrive 0.5 ms after the ticks: the
    node moves the tick once, by one period of 8 ms, gives the period back at the next tick, and
    from then on the samples arrive mid-way between the ticks.
    """
    import exca_funnel_control.ros.controller_node as cn
    clock = {'t': 0.0}
    monkeypatch.setattr(cn, 'now_seconds', lambda node: clock['t'])
    double = ProportionalDouble(bound=10.0)
    node = FunnelControllerNode(context=ros_context, controller_factory=lambda *a, **k: double,
                                parameter_overrides=[Parameter('trigger', value='samples'),
                                                     Parameter('autostart', value=True)])
    probe = ControllerProbe(node)
    try:
        assert node.flat_diagnostic_values()['tick_phase_moves'] == '0'
        pressures = float_array_msg(P0, PRESSURE_LABELS)
        t_tick, m = 1000.0, 0
        gaps = []                            # tick -> the first sample after it, s
        periods = set()
        for _ in range(60):
            clock['t'] = t_tick
            period = probe.timer_period_ns * 1e-9    # in force as rcl calls it
            periods.add(probe.timer_period_ns)
            probe.tick()
            t_next = t_tick + period
            first = None
            while 1000.0005 + 0.005 * m < t_next:          # the samples before the next tick
                clock['t'] = 1000.0005 + 0.005 * m
                first = clock['t'] if first is None else first
                probe.joint_states(joint_state_msg(clock['t'] - 0.0002, Q0))
                probe.cylinder_pressures(pressures)
                m += 1
            gaps.append(first - t_tick)
            periods.add(probe.timer_period_ns)
            t_tick = t_next
        assert (node.flat_diagnostic_values()['state'], node.flat_diagnostic_values()['fault']
                ) == ('RUNNING', '')
        assert periods == {10_000_000, 8_000_000}
        assert probe.timer_period_ns == 10_000_000
        assert node.flat_diagnostic_values()['tick_phase_moves'] == '1'
        np.testing.assert_allclose(gaps[:3], 0.0005, atol=1e-9)     # before the move
        np.testing.assert_allclose(gaps[4:], 0.0025, atol=1e-9)     # after: mid-way
        assert len(double.steps) >= 58                              # one step a tick
    finally:
        node.destroy_node()


def test_trigger_samples_does_not_lock_the_tick_under_sim_time(
        harness: Callable[..., Harness]) -> None:
    h = harness({'trigger': 'samples'})
    assert h.node.flat_diagnostic_values()['tick_phase_moves'] == 'off'


def test_only_the_command_diagnostics_and_trajectory_keep_qos_event_handlers(
        harness: Callable[..., Harness]) -> None:
    """Rclpy's executor visits every QoS event handler in Python on every wake-up.

    Two per publisher and subscription by default: 30 in this node, 0.1-0.3 ms a wake-up on the
    sample-to-command path. The plot topics and the best-effort sensor inputs have none; the
    command, the diagnostics, /parameter_events and the trajectory input keep theirs.
    """
    node = harness().node
    handlers = {e.topic_name: len(e.event_handlers)
                for e in [*node.publishers, *node.subscriptions]}
    quiet = [topic for topic, n in handlers.items() if n == 0]
    assert sorted(quiet) == sorted(['/joint_states', '/cylinder_pressures', '/emergency_stop',
                                    '/funnel_controller/reference',
                                    '/funnel_controller/step_compute_time',
                                    *(f'/funnel_controller/{name}' for name in SIGNAL_TOPICS)])
    for topic in ('/valve_voltages', '/diagnostics', '/funnel_controller/joint_trajectory'):
        assert handlers[topic] == 2, (topic, handlers)


def test_parameters_are_declared_with_descriptors(harness: Callable[..., Harness]) -> None:
    h = harness()
    node = h.node
    rate = node.describe_parameter('rate_hz')
    assert rate.read_only and '[Hz]' in rate.description
    assert (rate.floating_point_range[0].from_value, rate.floating_point_range[0].to_value) == \
        (1.0, 1000.0)
    k1 = node.describe_parameter('gains.k1')
    assert '[rad/s]' in k1.description and not k1.read_only
    assert k1.additional_constraints == 'finite and in [0, 1000] rad/s'
    assert node.describe_parameter('gains.nn_mode').read_only
    assert not node.has_parameter('gains.variant')      # the controller parameter decides
    assert tuple(node.get_parameter('gains.k1').value) == default_gains('C1').k1


def test_gains_change_at_run_time_rebuilds_the_controller_or_is_refused(
        harness: Callable[..., Harness]) -> None:
    h = harness({'controller': 'PID'}, double=ProportionalDouble(bound=0.3))
    running(h)
    bad = h.node.set_parameters([Parameter('gains.kp', value=[1.0, -2.0, 3.0])])[0]
    assert not bad.successful and 'gains.kp' in bad.reason
    ro = h.node.set_parameters([Parameter('rate_hz', value=50.0)])[0]
    assert not ro.successful
    assert len(h.factory_calls) == 1
    ok = h.node.set_parameters([Parameter('gains.kp', value=[1.0, 2.0, 3.0])])[0]
    assert ok.successful
    h.tick(2)
    assert len(h.factory_calls) == 2 and h.factory_calls[-1]['kp'] == (1.0, 2.0, 3.0)
    assert h.last_status()[0] == Level.OK


def _shipped() -> tuple[dict[str, Any], str]:
    path = config_path('funnel_controller.yaml')
    text = path.read_text(encoding='utf-8')
    return yaml.safe_load(text)['/**/funnel_controller']['ros__parameters'], text


def test_diagnostics_show_the_joint_states_delay_as_the_stamps_tell_it(
        harness: Callable[..., Harness]) -> None:
    """``joint_states_delay_s``: the least receive time minus header.stamp since the last status.

    Here each sample, stamped t, arrives while the node's /clock still reads t - 10 ms (the clock
    is published after it): -0.0100. Stamps 30 ms old: +0.0200.
    """
    h = harness()
    for stamp_offset, shown in ((0.0, '-0.0100'), (-0.03, '0.0200')):
        n = len(h.diagnostics)
        for _ in range(5):
            h.t = round(h.t + DT, 9)
            h.publish_inputs(joints=joint_state_msg(h.t + stamp_offset, h.q))
            h.advance_clock(h.t)
        h.settle()
        # the 1 Hz status may have taken the value during the ticks: then it shows it
        seen = [values['joint_states_delay_s'] for _, _, values in h.diagnostics[n:]]
        seen.append(h.node.flat_diagnostic_values()['joint_states_delay_s'])
        assert shown in seen and set(seen) <= {shown, 'none'}, seen
        assert h.node.flat_diagnostic_values()['joint_states_delay_s'] == 'none'   # taken


def test_a_measured_deadband_is_compensated_with_the_commissioned_gains(ros_context: Any) -> None:
    """measured_deadband_V >= 0: the controller compensates it.

    Its gains default to COMMISSIONED_GAINS and a gains.* parameter still overrides them; negative
    (the default): the machine file's deadband and the usual defaults.
    """
    # one node at a time: two nodes of one name in a process share one /rosout publisher,
    # and destroying either leaves the other's logs (and later nodes') unpublished
    plain = FunnelControllerNode(context=ros_context, parameter_overrides=[
        Parameter('autostart', value=True)])
    try:
        c = ControllerProbe(plain).controller
        assert c.model.machine.hydraulics.deadband_V == 0.1
        assert c.gains.deadband_smoothing_V == 0.05 and c.gains.k3 == default_gains('C1').k3
        assert plain.flat_diagnostic_values()['deadband_source'] == 'machine file'
    finally:
        plain.destroy_node()
    measured = FunnelControllerNode(context=ros_context, parameter_overrides=[
        Parameter('autostart', value=True),
        Parameter('measured_deadband_V', value=0.17),
        Parameter('gains.k1', value=[0.5, 0.5, 0.5])])
    try:
        c = ControllerProbe(measured).controller
        assert c.model.machine.hydraulics.deadband_V == 0.17
        assert c.gains.deadband_smoothing_V == COMMISSIONED_GAINS['C1']['deadband_smoothing_V']
        assert c.gains.k1 == (0.5, 0.5, 0.5)
        assert measured.get_parameter('gains.deadband_smoothing_V').value == \
            COMMISSIONED_GAINS['C1']['deadband_smoothing_V']
        values = measured.flat_diagnostic_values()
        assert (values['deadband_V'], values['deadband_source']) == ('0.17', 'measured')
        assert measured.describe_parameter('measured_deadband_V').read_only
    finally:
        measured.destroy_node()


def test_shipped_parameter_file_states_the_commissioned_gains() -> None:
    """The comment under 'Gains' in config/funnel_controller.yaml lists COMMISSIONED_GAINS."""
    _, text = _shipped()
    flat = ' '.join(line.strip().lstrip('#').strip() for line in text.splitlines())
    for name, value in COMMISSIONED_GAINS['C1'].items():
        assert f'{name} {_yaml_value(value)}' in flat, name


def test_shipped_parameter_file_holds_the_node_defaults(ros_context: Any) -> None:
    shipped, _ = _shipped()
    node = FunnelControllerNode(context=ros_context)
    try:
        assert {name: node.get_parameter(name).value for name in shipped} == shipped
    finally:
        node.destroy_node()
    # the file's values load (one node at a time: see the test above)
    loaded = FunnelControllerNode(context=ros_context, parameter_overrides=[
        Parameter(k, value=v) for k, v in shipped.items()])
    loaded.destroy_node()


def _yaml_value(v: Any) -> str:
    if isinstance(v, tuple):
        return '[' + ', '.join(repr(float(x)) for x in v) + ']'
    return str(v).lower() if isinstance(v, bool) else v if isinstance(v, str) else repr(float(v))


def c2_line() -> str:
    """Return the line of config/funnel_controller.yaml that lists C2's own defaults."""
    c1, c2 = default_gains('C1'), default_gains('C2')
    own = [f.name for f in dataclasses.fields(c1)
           if f.name not in FIXED_GAINS and getattr(c1, f.name) != getattr(c2, f.name)]
    return '    # C2 differs from C1 in: ' + ', '.join(
        f'{name} = {_yaml_value(getattr(c2, name))}' for name in own)


def gains_block(kind: str) -> list[str]:
    """Return the commented ``gains:`` block config/funnel_controller.yaml shows for ``kind``.

    One line per declared field, its default, unit and description.
    """
    gains = default_gains(kind)
    rows = []
    for f in dataclasses.fields(gains):
        if f.name in FIXED_GAINS:
            continue
        value = _yaml_value(getattr(gains, f.name))
        meta = f.metadata
        note = (f"{meta['unit']}: " if meta.get('unit') else '') + meta['description'] + (
            ' (read-only)' if meta.get('read_only') else '')
        rows.append((f'    #   {f.name}: {value}', note))
    width = max(len(code) for code, _ in rows) + 2
    return ['    # gains:'] + [code.ljust(width) + '# ' + note for code, note in rows]


@pytest.mark.parametrize('kind', ['C1', 'PID'])
def test_the_gains_documented_in_the_parameter_file_are_the_code_defaults(kind: str) -> None:
    _, text = _shipped()
    lines = text.splitlines()
    head = next(i for i, line in enumerate(lines) if line.startswith(f'    # --- {kind}'))
    end = next(i for i in range(head + 2, len(lines) + 1)
               if i == len(lines) or not lines[i].startswith('    #   '))
    expected = gains_block(kind)
    assert lines[head + 1:end] == expected, (
        f'config/funnel_controller.yaml: replace the {kind} gains block with\n'
        + '\n'.join(expected))
    if kind == 'C1':
        assert lines[end] == c2_line(), f'replace the C2 line with\n{c2_line()}'
