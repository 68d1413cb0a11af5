# SPDX-License-Identifier: Apache-2.0
"""Waypoint trajectories: interpolation, smoothness, validation and splicing."""
from __future__ import annotations

import math
import re

from hypothesis import given, settings
from hypothesis import strategies as st
import numpy as np
import pytest

from exca_funnel_control.model.types import Reference
from exca_funnel_control.reference.trajectory import (
    _quintic_coefficients,
    DEFAULT_MIN_BLEND_S,
    TrajectoryError,
    TrajectoryLimits,
    WaypointTrajectory,
)

Q_LOWER = np.array([-0.4, -2.8, -3.2])     # rad, the packaged machine's joint range
Q_UPPER = np.array([1.2, -0.4, 0.6])
TIMES = np.array([0.0, 1.0, 2.5, 3.0])     # s
POSITIONS = np.array([[0.20, -1.00, -1.00],
                      [0.30, -1.20, -0.80],
                      [0.25, -1.50, -0.90],
                      [0.25, -1.40, -1.10]])   # rad
EPS = 1e-9                                  # s, one side of a knot


def _state(ref: Reference) -> np.ndarray:
    return np.concatenate([ref.q, ref.qd, ref.qdd])


def assert_continuous(traj: WaypointTrajectory, t: float) -> None:
    """q, qd and qdd agree on both sides of ``t`` to what the jerk allows over 2 EPS."""
    left, right = traj.sample(t - EPS), traj.sample(t + EPS)
    jerk = max(np.abs(left.qddd).max(), np.abs(right.qddd).max(), 1.0)
    np.testing.assert_allclose(_state(left), _state(right), rtol=0, atol=1e-6 * jerk)


def _random_trajectory(seed: int, given_derivatives: bool) -> WaypointTrajectory:
    rng = np.random.default_rng(seed)
    n = int(rng.integers(2, 7))
    times = np.cumsum(rng.uniform(0.2, 2.0, n)) - 0.2
    positions = rng.uniform(Q_LOWER, Q_UPPER, (n, 3))
    if given_derivatives:
        return WaypointTrajectory(times, positions, rng.normal(0, 0.3, (n, 3)),
                                  rng.normal(0, 0.5, (n, 3)), start_time=10.0)
    return WaypointTrajectory(times, positions, start_time=10.0)


def test_passes_through_every_waypoint_at_its_time() -> None:
    traj = WaypointTrajectory(TIMES, POSITIONS, start_time=5.0)
    for t, q in zip(TIMES, POSITIONS):
        np.testing.assert_allclose(traj.sample(5.0 + t).q, q, atol=1e-12)
    assert (traj.start_time, traj.end_time) == (5.0, 8.0)


def test_uses_given_velocities_and_accelerations_at_the_knots() -> None:
    v = np.full((4, 3), 0.1)
    a = np.full((4, 3), -0.2)
    traj = WaypointTrajectory(TIMES, POSITIONS, v, a)
    for k, t in enumerate(TIMES[:-1]):          # the last knot is followed by the hold
        ref = traj.sample(t)
        np.testing.assert_allclose(ref.qd, v[k], atol=1e-12)
        np.testing.assert_allclose(ref.qdd, a[k], atol=1e-12)
    left = traj.sample(TIMES[-1] - EPS)
    np.testing.assert_allclose(left.qd, v[-1], atol=1e-6)
    np.testing.assert_allclose(left.qdd, a[-1], atol=1e-6)


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**31), given_derivatives=st.booleans())
def test_position_velocity_acceleration_continuous_at_the_knots(seed: int,
                                                                 given_derivatives: bool) -> None:
    traj = _random_trajectory(seed, given_derivatives)
    for t in traj.knot_times[1:-1]:
        assert_continuous(traj, t)


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**31), given_derivatives=st.booleans(), where=st.floats(0.01, 0.99))
def test_derivatives_match_finite_differences(seed: int, given_derivatives: bool,
                                              where: float) -> None:
    traj = _random_trajectory(seed, given_derivatives)
    t = traj.start_time + where * (traj.end_time - traj.start_time)
    h = 1e-5
    lo, mid, hi = traj.sample(t - h), traj.sample(t), traj.sample(t + h)
    scale = 1.0 + np.abs(np.concatenate([mid.qd, mid.qdd, mid.qddd])).max()
    np.testing.assert_allclose((hi.q - lo.q) / (2 * h), mid.qd, atol=1e-5 * scale)
    np.testing.assert_allclose((hi.qd - lo.qd) / (2 * h), mid.qdd, atol=1e-5 * scale)
    np.testing.assert_allclose((hi.qdd - lo.qdd) / (2 * h), mid.qddd, atol=1e-4 * scale)


@pytest.mark.parametrize('seed', [0, 1, 2])
def test_sample_evaluates_the_segment_quintics_exactly(seed: int) -> None:
    """sample() runs joint by joint on floats (the node's latency path).

    It must give the quintic of each segment's coefficient array, evaluated as arrays, bit for bit.
    """
    traj = _random_trajectory(seed, given_derivatives=True)
    knots = traj._t
    coeffs = _quintic_coefficients(np.diff(knots), traj._q, traj._v, traj._a)
    for t in np.linspace(knots[0], knots[-1], 401, endpoint=False):
        k = int(np.searchsorted(knots, t, side='right')) - 1
        c, tau = coeffs[k], t - knots[k]
        q = c[0] + tau * (c[1] + tau * (c[2] + tau * (c[3] + tau * (c[4] + tau * c[5]))))
        qdd = 2.0 * c[2] + tau * (6.0 * c[3] + tau * (12.0 * c[4] + tau * 20.0 * c[5]))
        ref = traj.sample(float(t))
        assert np.array_equal(ref.q, q) and np.array_equal(ref.qdd, qdd), t


def test_holds_at_rest_before_the_start_and_after_the_end() -> None:
    traj = WaypointTrajectory(TIMES, POSITIONS, start_time=2.0)
    for t, q in ((0.0, POSITIONS[0]), (1.999, POSITIONS[0]), (5.0, POSITIONS[-1]),
                 (1e6, POSITIONS[-1])):
        ref = traj.sample(t)
        np.testing.assert_allclose(ref.q, q)
        for derivative in (ref.qd, ref.qdd, ref.qddd):
            np.testing.assert_array_equal(derivative, 0.0)


def test_positions_only_starts_and_ends_at_rest_and_pauses_exactly() -> None:
    times = [0.0, 1.0, 2.0, 3.0, 4.0]
    path = [[0.20, -1.0, -1.0], [0.30, -1.2, -1.0], [0.30, -1.4, -0.9], [0.25, -1.5, -1.0],
            [0.20, -1.4, -1.1]]
    traj = WaypointTrajectory(times, path)
    np.testing.assert_array_equal(traj.sample(0.0).qd, 0.0)
    np.testing.assert_allclose(traj.sample(4.0 - EPS).qd, 0.0, atol=1e-5)
    # the boom pauses at 0.30 rad from t = 1 s to 2 s: it stands still there
    for t in np.linspace(1.0, 2.0, 11):
        ref = traj.sample(t)
        assert abs(ref.q[0] - 0.30) < 1e-12 and ref.qd[0] == 0.0 and ref.qdd[0] == 0.0


def test_a_reversal_between_sparse_waypoints_rounds_off_by_little() -> None:
    traj = WaypointTrajectory(TIMES, POSITIONS)    # boom 0.20 -> 0.30 -> 0.25 -> 0.25
    boom = [traj.sample(t).q[0] for t in np.linspace(0.0, 3.0, 601)]
    assert 0.30 <= max(boom) < 0.31


@pytest.mark.parametrize('spacing_s, tol_v, tol_a, tol_j', [
    (0.10, 5e-5, 3e-3, 0.3),
    (0.05, 5e-6, 4e-4, 0.08),
])
def test_dense_positions_reproduce_a_smooth_path_and_its_derivatives(
        spacing_s: float, tol_v: float, tol_a: float, tol_j: float) -> None:
    """A sine given by positions only.

    The filled-in derivatives are those of the sine (velocity, acceleration and jerk amplitudes
    0.4, 0.8 and 1.6).
    """
    w, amp = 2.0, 0.2       # rad/s, rad
    times = np.arange(0.0, 4.0 + 1e-9, spacing_s)
    path = np.column_stack([0.3 + amp * np.sin(w * times), -1.2 + amp * np.cos(w * times),
                            np.full_like(times, -1.0)])
    traj = WaypointTrajectory(times, path)
    for t in np.linspace(1.0, 3.0, 401):
        ref = traj.sample(t)
        s, c = math.sin(w * t), math.cos(w * t)
        np.testing.assert_allclose(ref.q[:2], [0.3 + amp * s, -1.2 + amp * c], atol=1e-5)
        np.testing.assert_allclose(ref.qd[:2], [amp * w * c, -amp * w * s], atol=tol_v)
        np.testing.assert_allclose(ref.qdd[:2], [-amp * w**2 * s, -amp * w**2 * c], atol=tol_a)
        np.testing.assert_allclose(ref.qddd[:2], [-amp * w**3 * c, amp * w**3 * s], atol=tol_j)
        assert ref.q[2] == -1.0 and ref.qd[2] == 0.0


def test_a_single_point_is_a_hold() -> None:
    traj = WaypointTrajectory([0.0], [[0.2, -1.0, -1.0]])
    for t in (-1.0, 0.0, 3.0):
        ref = traj.sample(t)
        np.testing.assert_allclose(ref.q, [0.2, -1.0, -1.0])
        np.testing.assert_array_equal(ref.qd, 0.0)


@pytest.mark.parametrize('kwargs, reason', [
    ({'times_from_start': [], 'positions': np.zeros((0, 3))}, 'N >= 1'),
    ({'times_from_start': [0.0, 1.0], 'positions': np.zeros((2, 2))}, r'shape \(2, 3\)'),
    ({'times_from_start': [0.0, 1.0], 'positions': np.zeros((3, 3))}, r'shape \(2, 3\)'),
    ({'times_from_start': [[0.0, 1.0]], 'positions': np.zeros((2, 3))}, r'shape \(N,\)'),
    ({'times_from_start': [0.0, 1.0, 1.0], 'positions': POSITIONS[:3]}, 'increase strictly'),
    ({'times_from_start': [0.0, 2.0, 1.0], 'positions': POSITIONS[:3]}, 'point 2 at 1.0 s'),
    ({'times_from_start': [-0.5, 1.0], 'positions': POSITIONS[:2]}, '>= 0'),
    ({'times_from_start': [0.0, math.nan], 'positions': POSITIONS[:2]}, 'finite'),
    ({'times_from_start': [0.0, math.inf], 'positions': POSITIONS[:2]}, 'finite'),
    ({'times_from_start': [0.0, 1.0], 'positions': [[0.2, -1.0, -1.0], [0.2, math.nan, -1.0]]},
     r'positions\[1\]\[1\] = nan'),
    ({'times_from_start': [0.0, 1.0], 'positions': POSITIONS[:2],
          'velocities': [[0.0, 0.0, 0.0], [0.0, 0.0, math.inf]]}, r'velocities\[1\]\[2\]'),
    ({'times_from_start': [0.0, 1.0], 'positions': POSITIONS[:2], 'velocities': np.zeros((1, 3))},
     r'velocities: expected shape \(2, 3\)'),
    ({'times_from_start': [0.0, 1.0], 'positions': POSITIONS[:2],
          'accelerations': np.zeros((2, 4))}, r'accelerations: expected shape \(2, 3\)'),
    ({'times_from_start': [0.0, 1.0], 'positions': [[0.2, -1.0, -1.0], [1.3, -1.0, -1.0]],
          'q_lower': Q_LOWER, 'q_upper': Q_UPPER}, r'positions\[1\]\[0\] = 1.3 rad: outside'),
    ({'times_from_start': [0.0, 1.0], 'positions': [[0.2, -1.0, -1.0], [0.2, -0.3, -1.0]],
          'q_lower': Q_LOWER, 'q_upper': Q_UPPER}, r'\[-2.8, -0.4\]'),
    ({'times_from_start': [0.0], 'positions': [[0.2, -1.0, -1.0]], 'start_time': math.nan},
     'start_time'),
])
def test_rejects_invalid_waypoints_with_the_reason(kwargs: dict, reason: str) -> None:
    with pytest.raises(TrajectoryError, match=reason):
        WaypointTrajectory(**kwargs)


def test_trajectory_error_is_a_value_error() -> None:
    assert issubclass(TrajectoryError, ValueError)


# ------------------------------------------------------------------------ splice
RUNNING = WaypointTrajectory([0.0, 2.0], [[0.2, -1.0, -1.0], [0.5, -1.5, -0.6]])


@pytest.mark.parametrize('first_time', [0.0, 0.03, 0.6])
def test_splice_starts_in_the_running_state_without_a_jump(first_time: float) -> None:
    t0 = 1.0                                   # RUNNING is mid-motion here
    current = RUNNING.sample(t0)
    assert np.abs(current.qd).max() > 0.1      # a real test: the arm is moving
    new = WaypointTrajectory([first_time, first_time + 1.5],
                             [[0.4, -1.2, -0.9], [0.6, -1.0, -1.0]], start_time=t0)
    spliced = new.splice(current, t0)
    np.testing.assert_allclose(_state(spliced.sample(t0)), _state(current), atol=1e-12)
    assert_continuous(spliced, t0 + EPS)
    t_blend = t0 + max(first_time, DEFAULT_MIN_BLEND_S)
    # from the end of the blend on, it is the new trajectory itself
    for t in np.linspace(t_blend, new.end_time + 0.5, 23):
        np.testing.assert_allclose(_state(spliced.sample(t)), _state(new.sample(t)), atol=1e-9)
    # and the blend joins the new trajectory smoothly (no step in q, qd, qdd)
    assert_continuous(spliced, t_blend)


def test_splice_to_a_future_start_blends_to_the_first_point_at_its_time() -> None:
    current = Reference.hold(np.array([0.2, -1.0, -1.0]))
    new = WaypointTrajectory([0.5, 1.5], [[0.3, -1.1, -1.0], [0.35, -1.2, -1.0]],
                             start_time=4.0)         # first point at t = 4.5 s
    spliced = new.splice(current, 3.0)
    np.testing.assert_allclose(spliced.sample(3.0).q, current.q)
    np.testing.assert_allclose(spliced.sample(4.5).q, [0.3, -1.1, -1.0], atol=1e-12)
    assert 0.2 < spliced.sample(3.75).q[0] < 0.3     # on its way, not waiting
    np.testing.assert_allclose(spliced.sample(6.0).q, [0.35, -1.2, -1.0])


def test_splice_of_a_trajectory_that_lies_in_the_past_is_rejected() -> None:
    new = WaypointTrajectory([0.0, 1.0], POSITIONS[:2], start_time=0.0)
    with pytest.raises(TrajectoryError, match='in the past'):
        new.splice(Reference.hold(POSITIONS[0]), 1.5)


def test_splice_after_the_end_goes_to_the_final_point_within_the_blend() -> None:
    """Started late but not over yet: the blend lands on the held final point."""
    new = WaypointTrajectory([0.0, 1.0], POSITIONS[:2], start_time=0.0)
    spliced = new.splice(Reference.hold(POSITIONS[0]), 0.95)
    np.testing.assert_allclose(spliced.sample(0.95 + DEFAULT_MIN_BLEND_S).q, POSITIONS[1])
    np.testing.assert_array_equal(spliced.sample(2.0).qd, 0.0)


def test_splice_leaves_the_original_unchanged() -> None:
    before = RUNNING.knot_times
    RUNNING.splice(Reference.hold(POSITIONS[0]), 0.5)
    np.testing.assert_array_equal(RUNNING.knot_times, before)


@pytest.mark.parametrize('t0, blend', [(math.nan, 0.1), (0.0, 0.0), (0.0, -1.0)])
def test_splice_rejects_bad_arguments(t0: float, blend: float) -> None:
    with pytest.raises(TrajectoryError):
        RUNNING.splice(Reference.hold(POSITIONS[0]), t0, blend)


def test_hold_holds_and_splices() -> None:
    hold = WaypointTrajectory.hold([0.2, -1.0, -1.0], t=1.0)
    np.testing.assert_allclose(hold.sample(100.0).q, [0.2, -1.0, -1.0])
    with pytest.raises(TrajectoryError, match=r'shape \(1, 3\)'):
        WaypointTrajectory.hold([0.2, -1.0])


def test_imports_without_rclpy() -> None:
    """Pure core: the trajectory module needs numpy only."""
    import subprocess
    import sys
    code = ("import sys; sys.modules['rclpy'] = None\n"
            "import exca_funnel_control.reference.trajectory as t\n"
            "t.WaypointTrajectory([0.0, 1.0], [[0.0] * 3, [0.1] * 3]).sample(0.5)\n")
    proc = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                          timeout=60)
    assert proc.returncode == 0, proc.stderr


# ------------------------------------------------------------------ limits (issue 17)
def _limits(**overrides: object) -> TrajectoryLimits:
    """Return the node's limits: MonitorSettings' defaults on the packaged machine's range."""
    from exca_funnel_control.safety.monitor import MonitorSettings
    return MonitorSettings(**overrides).trajectory_limits(Q_LOWER, Q_UPPER)


LIMITS = _limits()
Q0 = np.array([0.1656, -0.8577, -1.4024])       # rad, start of the leveling pass


def _dense_extremes(traj: WaypointTrajectory, n: int = 4001) -> tuple[np.ndarray, ...]:
    ts = np.linspace(traj.start_time, traj.end_time, n)
    refs = [traj.sample_unclamped(float(t)) for t in ts]
    return tuple(np.array([getattr(r, f) for r in refs]) for f in ('q', 'qd', 'qdd'))


def test_a_far_away_point_whose_blend_leaves_the_limits_is_rejected_with_the_reason(
        ) -> None:
    """Finding 3: one point at home, 1e9 s away (or stamped in 2038), entered while the arm moves.

    The blend carries the running speed and acceleration for ever.
    """
    moving = Reference(q=Q0, qd=np.array([0.3, -0.5, 0.2]), qdd=np.array([1.0, 1.0, 0.0]),
                       qddd=np.zeros(3))
    far = WaypointTrajectory([1e9], [Q0], start_time=100.0, q_lower=Q_LOWER,
                             q_upper=Q_UPPER, limits=LIMITS)
    spliced = far.splice(moving, 100.0)
    with pytest.raises(TrajectoryError, match=(
            r'the reference leaves the joint limits less reference_limit_margin 0.02 rad: '
            r'boom_joint position .* \(in the blend from the running reference\), allowed '
            r'\[-0.38, 1.18\] rad')):
        spliced.check_limits(LIMITS)
    # the same blend over 3 s, as the issue saw it: the reference drifts by 0.5 rad;
    # a closer point that the blend reaches inside the limits is taken
    ok = WaypointTrajectory([2.0], [Q0 + [0.05, -0.05, 0.05]], start_time=100.0,
                            limits=LIMITS).splice(moving, 100.0)
    ok.check_limits(LIMITS)


@pytest.mark.parametrize('kwargs, reason', [
    ({'n_points': 501, 'last_s': 1.0, 'ahead_s': 0.0},
     'the trajectory has 501 points, more than trajectory_max_points 500'),
    ({'n_points': 1, 'last_s': 1e9, 'ahead_s': 0.0},
     "the last point's time_from_start is 1e+09 s, later than trajectory_max_duration 600 s"),
    ({'n_points': 1, 'last_s': math.nan, 'ahead_s': 0.0}, 'time_from_start is nan s'),
    ({'n_points': 1, 'last_s': 1.0, 'ahead_s': 3.6e8},
     "header.stamp lies 3.6e+08 s ahead of this node's clock, more than "
     "trajectory_max_start_ahead 10 s"),
])
def test_size_duration_and_start_stamp_are_bounded(kwargs: dict, reason: str) -> None:
    with pytest.raises(TrajectoryError, match=re.escape(reason)):
        LIMITS.check_size(kwargs['n_points'], kwargs['last_s'], kwargs['ahead_s'])
    LIMITS.check_size(500, 600.0, 10.0)              # on the limits: taken


@pytest.mark.filterwarnings('error')                # no overflow warning, no exception
@pytest.mark.parametrize('field, value, reason', [
    ('velocities', 1e300, 'velocities[1][1] = 1e+300 rad/s: beyond reference_max_speed 1.5'),
    ('velocities', -1.6, 'velocities[1][1] = -1.6 rad/s: beyond reference_max_speed'),
    ('accelerations', 1e300, 'accelerations[1][1] = 1e+300 rad/s^2: beyond '
                             'reference_max_accel 20 rad/s^2'),
])
def test_waypoint_speeds_and_accelerations_are_validated_before_any_arithmetic(
        field: str, value: float, reason: str) -> None:
    """Finding 7a: a waypoint velocity of 1e300 is a clean TrajectoryError.

    It used to reach the controller (a ZeroDivisionError in alpha2).
    """
    derivatives = {'velocities': np.zeros((3, 3)), 'accelerations': np.zeros((3, 3))}
    derivatives[field][1, 1] = value
    with pytest.raises(TrajectoryError, match=re.escape(reason)):
        WaypointTrajectory([1.0, 2.0, 3.0], [Q0, Q0, Q0], **derivatives, limits=LIMITS)


@pytest.mark.parametrize('seed', range(40))
def test_check_limits_is_a_sure_bound_and_not_more_conservative_than_the_curve(
        seed: int) -> None:
    """Against dense sampling: a trajectory the check accepts stays within the limits.

    At every one of 4001 samples; one it rejects leaves them at a sample, or within what 4001
    samples can miss (the check is exact up to 1e-9, sampling is not).
    """
    rng = np.random.default_rng(seed)
    n = int(rng.integers(2, 6))
    times = np.cumsum(rng.uniform(0.3, 1.5, n))
    positions = rng.uniform(Q_LOWER + 0.02, Q_UPPER - 0.02, (n, 3))
    positions = Q0 + (positions - Q0) * rng.uniform(0.02, 0.5)     # near and far
    traj = WaypointTrajectory(times, positions, rng.normal(0.0, 0.4, (n, 3)),
                              rng.normal(0.0, 3.0, (n, 3)), start_time=0.0)
    q, qd, qdd = _dense_extremes(traj)
    lo, hi = Q_LOWER + 0.02, Q_UPPER - 0.02
    worst = max(float(np.max(np.maximum(q - hi, lo - q))),
                float(np.max(np.abs(qd) - 1.5)), float(np.max(np.abs(qdd) - 20.0)))
    try:
        traj.check_limits(LIMITS)
    except TrajectoryError as exc:
        # rejected: the dense samples find the excess, or come within the sampling error
        assert worst > -2e-3, (worst, str(exc))
    else:
        assert worst <= 1e-9, worst


def test_check_limits_names_the_quantity_the_time_and_the_limit() -> None:
    fast = WaypointTrajectory([0.2], [Q0 + [0.0, 0.3, 0.0]], start_time=100.0)
    with pytest.raises(TrajectoryError, match=(
            r'the reference leaves reference_max_speed: arm_joint speed 2.8125 rad/s at '
            r't = 100.100 s \(in the blend from the running reference\), allowed '
            r'\[-1.5, 1.5\] rad/s')):
        fast.splice(Reference.hold(Q0), 100.0).check_limits(LIMITS)
    # a waypoint within the margin of a stop
    near = WaypointTrajectory([1.0, 2.0], [Q0, [1.19, Q0[1], Q0[2]]], start_time=100.0)
    with pytest.raises(TrajectoryError, match=r'boom_joint position 1.19 rad at t = 102.000 s '
                                              r'\(at point 2\)'):
        near.splice(Reference.hold(Q0), 100.0).check_limits(LIMITS)
    # a blend from a held position inside the margin, moving away from the stop: taken
    held = np.array([1.195, Q0[1], Q0[2]])
    WaypointTrajectory([1.0], [[1.0, Q0[1], Q0[2]]], start_time=100.0).splice(
        Reference.hold(held), 100.0).check_limits(LIMITS)


def test_the_clamp_holds_a_bad_reference_inside_the_limits_and_counts_it() -> None:
    """The last line: a reference that was never checked is clamped at every sample.

    Here the far-away blend; it is clamped at every sample the node takes, and each clamp is
    counted and described.
    """
    moving = Reference(q=Q0, qd=np.array([0.3, -0.5, 0.2]), qdd=np.array([1.0, 1.0, 0.0]),
                       qddd=np.zeros(3))
    runaway = WaypointTrajectory([1e9], [Q0], start_time=100.0).splice(moving, 100.0)
    runaway.with_clamp(LIMITS)
    refs = [runaway.sample(100.0 + 0.01 * k) for k in range(1000)]          # 10 s
    q = np.array([r.q for r in refs])
    qd = np.array([r.qd for r in refs])
    assert np.all(q >= Q_LOWER) and np.all(q <= Q_UPPER)
    assert np.all(np.abs(qd) <= 1.5) and np.all(np.abs(np.array([r.qdd for r in refs])) <= 20)
    assert runaway.clamps > 500 and runaway.last_clamp.startswith('at t = 109.990 s: joint 0 ')
    assert runaway.sample_unclamped(109.99).q[0] > Q_UPPER[0]        # what it would have been
    # a checked trajectory is never clamped
    from exca_funnel_control.reference.leveling import LevelingPass
    ts, q, qd, qdd = LevelingPass().waypoints(20.0, 0.1)
    pass_ = WaypointTrajectory(ts, q, qd, qdd, start_time=100.0, limits=LIMITS).splice(
        Reference.hold(q[0]), 100.0)
    pass_.check_limits(LIMITS)
    pass_.with_clamp(LIMITS)
    for t in np.arange(100.0, 121.0, 0.01):
        pass_.sample(float(t))
    assert pass_.clamps == 0 and pass_.last_clamp is None
