# SPDX-License-Identifier: Apache-2.0
"""Adversarial tests of ``funnel_controller``: the attacks of issue 17, through its topics.

Each finding of the issue (a safety review's attack on the node) has a test named after
it. The node runs in-process on simulated time (exca_funnel_control.testing.harness: a
peer node publishes the inputs, the attack and /clock, and records /valve_voltages,
/diagnostics and /rosout), with a proportional double of the core controller
(exca_funnel_control.testing.doubles), so a fault comes only where the attack makes one
(the hold would otherwise breach a funnel with no plant behind it); finding 7a runs the
real C1.

Derandomized and counted, in the style of test_fuzz_subscriptions.py: every test draws its variants
(stamps, jump sizes, bad samples, pressures) from ``numpy.random.default_rng`` with a
fixed seed; ``EXCA_ADVERSARIAL_SCALE=4`` (an environment variable) multiplies the number
of variants for a longer local run. The variants tried per test are printed at the end
of the module. docs/faults.md, "Hostile inputs", lists each attack with its test.
"""
from __future__ import annotations

import collections
from collections.abc import Callable, Iterator
import math
import os
from typing import Any

import numpy as np
import pytest

rclpy = pytest.importorskip('rclpy')

from exca_funnel_control.ros.common import (  # noqa: E402
    float_array_msg,
    joint_state_msg,
    joint_trajectory_msg,
)
from exca_funnel_control.ros.reporter import Level  # noqa: E402
from exca_funnel_control.testing import ProportionalDouble  # noqa: E402
from exca_funnel_control.testing.harness import (  # noqa: E402
    ControllerHarness,
    print_past_capture,
    private_context,
    Q0,
)

SCALE = max(1, int(os.environ.get('EXCA_ADVERSARIAL_SCALE', '1')))
#: variants tried per test, printed at the end of the module
VARIANTS: collections.Counter[str] = collections.Counter()
Q_LOWER, Q_UPPER = np.array([-0.4, -2.8, -3.2]), np.array([1.2, -0.4, 0.6])   # rad


@pytest.fixture(scope='module')
def context() -> Iterator[Any]:
    with private_context() as ctx:
        yield ctx


@pytest.fixture(scope='module', autouse=True)
def variant_report(request: pytest.FixtureRequest) -> Iterator[None]:
    yield
    lines = [f'  {name}: {n} variants' for name, n in sorted(VARIANTS.items())]
    text = '\ntest_controller_adversarial: variants tried per test\n' + '\n'.join(lines)
    print_past_capture(request, text)


@pytest.fixture
def node(context: Any, request: pytest.FixtureRequest,
         record_property: Callable[[str, Any], None]) -> Iterator[Callable[..., 'Bench']]:
    made: list[Bench] = []
    name = request.node.name

    def make(overrides: dict[str, Any] | None = None, real: bool = False) -> Bench:
        while made:
            made.pop().close()
        VARIANTS[name] += 1
        b = Bench(context, overrides,
                  None if real else ProportionalDouble(bound=10.0, signals=False))
        made.append(b)
        return b
    yield make
    for b in made:
        b.close()
    record_property('variants', VARIANTS[name])


class Bench(ControllerHarness):
    """The harness plus the attacks' own messages and the verdicts the tests read."""

    def __init__(self, context: Any, overrides: dict[str, Any] | None,
                 double: ProportionalDouble | None) -> None:
        self.double = double
        super().__init__(context, overrides,
                         controller_factory=None if double is None else self._factory)

    def _factory(self, kind: str, machine: Any, rigid: Any, gains_overrides: Any) -> Any:
        return self.double

    def run(self) -> None:
        """Send valid inputs until RUNNING (holding Q0)."""
        self.tick(5)
        level, message, _ = self.last_status()
        assert level == Level.OK, message

    def inject(self, joints: Any = None, pressures: Any = None, answer: bool = True) -> int:
        """Publish attack messages inside the current period and wait for the node's answer.

        Inside the period: before the next tick. ``answer``: a command comes, the fail-safe's 0 V,
        or the node stays silent until the next tick. Returns the number of commands before them.
        """
        n, logs = len(self.commands), len(self.logs)
        if joints is not None:
            self.pub_joints.publish(joints)
        if pressures is not None:
            self.pub_pressures.publish(pressures)
        if answer:
            self.spin_until(lambda: len(self.commands) > n and len(self.logs) > logs)
        self.settle()
        return n

    def status(self) -> tuple[int, str]:
        level, message, _ = self.last_status()
        return level, message

    def in_fault(self, text: str) -> bool:
        level, message = self.status()
        return level == Level.ERROR and text in message

    def rejected(self) -> int:
        return int(self.fresh_status()[2]['rejected_messages'])


def _rng(name: str) -> np.random.Generator:
    return np.random.default_rng(sum(map(ord, name)))


# ----------------------------------------------------------------------- finding 1
@pytest.mark.parametrize('stamp_kind', ['far future', 'zero', 'far past'])
def test_finding1_future_stamp_does_not_launder_a_jump(
        node: Callable[..., Bench], stamp_kind: str) -> None:
    """One sample with a bogus stamp, then a real-time sample whose boom jumps 0.06-0.1 rad.

    Before: the jump was judged against the bogus sample (|dt| huge) and passed, and the bogus
    stamp was seen only if a tick landed on it. Now: the bogus sample is rejected on arrival (0 V
    at once), the jump is judged against the last accepted sample and rejected too, and ~/reset
    waits until the inputs are valid again.
    """
    rng = _rng(stamp_kind)
    for _ in range(2 * SCALE):
        b = node()
        b.run()
        jump = float(rng.uniform(0.06, 0.1))
        t = b.t + 0.005                        # between two ticks
        stamp = {'far future': t + float(rng.uniform(10.0, 1e6)), 'zero': 0.0,
                 'far past': t - float(rng.uniform(1.0, 99.0))}[stamp_kind]
        n = b.inject(joints=joint_state_msg(stamp, b.q))
        assert [u.tolist() for u in b.commands[n:]] == [[0.0, 0.0, 0.0]]   # at once
        assert b.in_fault('invalid /joint_states: implausible stamp')
        jumped = b.q + [jump, 0.0, 0.0]
        b.inject(joints=joint_state_msg(t + 0.001, jumped), answer=False)
        response = b.reset()
        assert not response.success
        assert 'implausible jump: boom_joint moved' in response.message, response.message
        assert 'from the last accepted sample' in response.message
        # the arm is where it was: valid samples again, then (after a run of them) reset
        b.tick(4)
        assert all(not u.any() for u in b.commands[n:])                    # latched
        assert b.reset().success


@pytest.mark.parametrize('stamp_kind', ['far future', 'zero', 'far past'])
def test_finding1_every_sample_is_judged_not_only_the_one_a_tick_uses(
        node: Callable[..., Bench], stamp_kind: str) -> None:
    """A bogus stamp followed by a good sample within the same period.

    Before, the tick saw only the good one (24 of 60 caught); now every sample is judged on
    arrival.
    """
    rng = _rng('every ' + stamp_kind)
    for _ in range(2 * SCALE):
        b = node()
        b.run()
        t = b.t + 0.002
        stamp = {'far future': t + float(rng.uniform(1.0, 1e6)), 'zero': 0.0,
                 'far past': t - float(rng.uniform(1.0, 99.0))}[stamp_kind]
        # each taken by the node before the next comes (a keep-last-1 reader would
        # otherwise drop the first, which then is never used either)
        b.inject(joints=joint_state_msg(stamp, b.q), answer=False)
        b.inject(joints=joint_state_msg(t + 0.003, b.q), answer=False)
        b.tick(1)
        assert b.in_fault('implausible stamp'), b.status()
        assert not b.commands[-1].any()


# ----------------------------------------------------------------------- finding 2
def test_finding2_a_trajectory_beyond_the_point_limit_is_rejected_with_its_reason(
        node: Callable[..., Bench]) -> None:
    """The point limit (monitor.trajectory_max_points, 500) is checked before any conversion.

    And its reason is the size (before: "/joint_states is stale", the callback having blocked the
    loop for 2 s). 5,000 points here (rclpy's own deserialization, before the callback, costs about
    10 µs a point: docs/faults.md).
    """
    b = node()
    b.run()
    for n_points in (501, 5_000):
        before = b.rejected()
        times = np.arange(1, n_points + 1) * 0.01
        # the node's subscription is raw: a message larger than 500 points can be is
        # rejected by its byte count, before rclpy builds it; one of 501 points, by count
        reason = (f'the trajectory has {n_points} points, more than trajectory_max_points 500'
                  if n_points == 501 else 'bytes (500 points, trajectory_max_points)')
        n_logs = len(b.logs)
        b.pub_trajectory.publish(joint_trajectory_msg(times, np.tile(Q0, (n_points, 1))))
        b.spin_until(lambda: any(reason in m for m in b.logs[n_logs:]), timeout_s=30.0)
        assert b.rejected() == before + 1
        b.tick(2)
        assert b.status()[0] == Level.OK                  # the running one goes on
    assert not any('stale' in m for m in b.logs)


# ----------------------------------------------------------------------- finding 3
def test_finding3_a_far_away_point_cannot_drive_the_arm_into_its_end_stops(
        node: Callable[..., Bench]) -> None:
    """While the arm moves, one point at home with time_from_start 1e9 s, a stamp in 2036.

    Or 500 s away (within the duration limit, but its blend carries the running speed and
    acceleration out of the joint limits): rejected with the reason, the running trajectory goes
    on, and no reference sample leaves the limits.
    """
    rng = _rng('finding3')
    attacks = [('time_from_start 1e9 s', 'later than trajectory_max_duration 600 s'),
               ('stamp in 2036', 'more than trajectory_max_start_ahead 10 s'),
               ('500 s away', 'in the blend from the running reference')]
    for _ in range(SCALE):
        for attack, reason in attacks:
            b = node()
            b.run()
            goal = Q0 + rng.uniform([0.1, -0.3, 0.1], [0.2, -0.2, 0.3])
            b.send(joint_trajectory_msg([0.0, 2.0], [Q0, goal]))
            b.tick(50)                                          # mid-motion
            if attack == 'time_from_start 1e9 s':
                msg = joint_trajectory_msg([1e9], [Q0])
            elif attack == 'stamp in 2036':
                msg = joint_trajectory_msg([1.0], [Q0], stamp_s=2.1e9)     # 2036
            else:
                msg = joint_trajectory_msg([500.0], [Q0])
            before = b.rejected()
            q_before = b.double.references[-1].q
            b.send(msg)
            assert b.rejected() == before + 1, attack
            assert any('trajectory rejected' in m and reason in m for m in b.logs), attack
            b.tick(30)
            assert b.status()[0] == Level.OK
            q = np.array([r.q for r in b.double.references])
            qd = np.array([r.qd for r in b.double.references])
            assert np.all(q >= Q_LOWER + 0.02) and np.all(q <= Q_UPPER - 0.02), attack
            assert np.all(np.abs(qd) <= 1.5)
            # the running trajectory went on: still on its way from Q0 to the goal
            share_before, share = ((x - Q0) / (goal - Q0) for x in (q_before, q[-1]))
            assert np.all((share_before < share) & (share < 1.0)), (attack, share)


# ----------------------------------------------------------------------- finding 7
@pytest.mark.filterwarnings('ignore:overflow encountered:RuntimeWarning')
def test_finding7a_a_huge_waypoint_velocity_is_rejected_not_a_crash_of_c1(
        node: Callable[..., Bench]) -> None:
    """Waypoint velocities and accelerations of 1e300 no longer reach C1.

    They used to (a ZeroDivisionError in alpha2 faulted the node); now the trajectory is rejected
    with the reason and the real C1 keeps holding.
    """
    b = node(real=True)
    b.run()
    for field in ('velocities', 'accelerations'):
        values = np.zeros((2, 3))
        values[1, 0] = 1e300
        msg = joint_trajectory_msg([1.0, 2.0], [Q0, Q0 + 0.01], **{field: values})
        before = b.rejected()
        b.send(msg)
        assert b.rejected() == before + 1
        assert any(f'{field}[1][0] = 1e+300' in m for m in b.logs), field
    b.tick(5)
    level, message = b.status()
    assert level == Level.OK and 'error in' not in message, message
    assert all(np.all(np.isfinite(u)) for u in b.commands)


@pytest.mark.parametrize('velocity', [50.0, 1e308])
def test_finding7b_an_impossible_joint_velocity_is_rejected(
        node: Callable[..., Bench], velocity: float) -> None:
    """A finite but impossible JointState.velocity (the arm's limit is 10 rad/s) was used as is.

    Now the sample is rejected (0 V, ERROR naming it).
    """
    b = node()
    b.run()
    msg = joint_state_msg(b.t + 0.005, b.q, velocity=[0.0, velocity, 0.0])
    n = b.inject(joints=msg)
    assert [u.tolist() for u in b.commands[n:]] == [[0.0, 0.0, 0.0]]
    assert b.in_fault(f'implausible velocity: arm_joint = {velocity:.6g} rad/s, faster than '
                      'max_joint_speed 10 rad/s')


def test_finding7c_reset_spam_between_bad_and_good_samples_never_rearms(
        node: Callable[..., Bench]) -> None:
    """~/reset called after every good sample of an alternating stream does not re-arm.

    The stream alternates bad and good samples (before: re-armed 151-224 times in 300 calls). Now a
    reset needs 3 valid samples in a row of each stream that had a rejected one.
    """
    rng = _rng('finding7c')
    b = node()
    b.run()
    bad_joints = [lambda t: joint_state_msg(t, [math.nan, Q0[1], Q0[2]]),
                  lambda t: joint_state_msg(t, Q0 + [0.5, 0.0, 0.0]),
                  lambda t: joint_state_msg(0.0, Q0)]
    bad_pressures = [float_array_msg([math.nan] * 6, ['p'] * 6),
                     float_array_msg([-6.25e6] * 6, ['p'] * 6)]
    successes = 0
    for k in range(30 * SCALE):
        t = b.t + 0.001 * (k % 9 + 1)
        if rng.random() < 0.5:
            b.inject(joints=bad_joints[int(rng.integers(len(bad_joints)))](t), answer=False)
        else:
            b.inject(pressures=bad_pressures[int(rng.integers(len(bad_pressures)))], answer=False)
        b.tick(1)                                   # one good sample of each
        successes += b.reset().success
    assert successes == 0
    b.tick(1)                                       # 2 valid samples in a row
    response = b.reset()
    assert not response.success and 'a reset needs 3 in a row' in response.message
    b.tick(1)                                       # 3
    assert b.reset().success


# ----------------------------------------------------------------------- issue 13 item 4
def test_issue13_a_cavitating_chamber_does_not_stop_the_machine(
        node: Callable[..., Bench]) -> None:
    """Normal low pressures are accepted; a dead 4-20 mA loop is not.

    The normal ones: the reading that stopped an independent bench (arm_cap = 0.0215 MPa) and a
    chamber at vacuum with the transducer's noise.
    """
    b = node()
    b.run()
    rng = _rng('cavitation')
    for _ in range(20 * SCALE):
        p = b.p0.copy()
        p[2] = float(rng.choice([0.0215e6, -0.1e6, 0.3e6])) + float(rng.normal(0, 0.07e6))
        b.pressure_msg = lambda p=p: float_array_msg(p, ['p'] * 6)       # type: ignore
        b.tick(1)
    assert b.status()[0] == Level.OK
    dead = b.p0.copy()
    dead[2] = -6.25e6                                # 0 mA on a 0-25 MPa 4-20 mA loop
    b.inject(pressures=float_array_msg(dead, ['p'] * 6))
    assert b.in_fault('implausible pressure: arm_cap = -6.25 MPa, outside [-0.7, 25] MPa')


def test_issue13_a_stuck_transducer_stops_the_machine_when_the_rule_is_on(
        node: Callable[..., Bench]) -> None:
    b = node({'monitor.pressure_stuck_timeout_s': 0.05})
    rng = _rng('stuck')

    def noisy() -> Any:
        p = b.p0 + rng.normal(0.0, 0.07e6, 6)
        p[4] = 0.0                                    # bucket_cap held at 0 Pa
        return float_array_msg(p, ['p'] * 6)
    b.pressure_msg = noisy                            # type: ignore[method-assign]
    b.tick(3)
    assert b.status()[0] == Level.OK
    for _ in range(10):
        b.tick(1)
        if b.status()[0] == Level.ERROR:
            break
    # first held at the first sample on the running clock: stuck 0.05 s later
    assert b.in_fault('invalid /cylinder_pressures: pressure bucket_cap stuck at 0 MPa: '
                      'bit-identical for 0.050 s (pressure_stuck_timeout 0.05 s')
    assert b.t == pytest.approx(100.06)
