# SPDX-License-Identifier: Apache-2.0
r"""Joint reference from waypoints: piecewise quintic, twice continuously differentiable.

A trajectory is a list of *knots* :math:`(t_k, q_k, \dot q_k, \ddot q_k)`, absolute times
:math:`t_0 < t_1 < \dots`, each with a 3-vector (boom, arm, bucket) of joint angles (rad),
speeds (rad/s) and accelerations (rad/s^2). Between two knots each joint follows the
unique quintic that matches position, velocity and acceleration at both ends
(:math:`\tau = t - t_k`, :math:`h = t_{k+1} - t_k`, :math:`d = q_{k+1} - q_k`):

.. math::

    q(\tau) = \sum_{i=0}^{5} c_i \tau^i,\quad
    c_0 = q_k,\; c_1 = \dot q_k,\; c_2 = \tfrac12 \ddot q_k,

    c_3 = \frac{20 d - (8 \dot q_{k+1} + 12 \dot q_k) h
                - (3 \ddot q_k - \ddot q_{k+1}) h^2}{2 h^3},

    c_4 = \frac{-30 d + (14 \dot q_{k+1} + 16 \dot q_k) h
                + (3 \ddot q_k - 2 \ddot q_{k+1}) h^2}{2 h^4},

    c_5 = \frac{12 d - 6 (\dot q_{k+1} + \dot q_k) h + (\ddot q_{k+1} - \ddot q_k) h^2}{2 h^5}.

So :math:`q`, :math:`\dot q` and :math:`\ddot q` are continuous everywhere (C2) and the
jerk :math:`\dddot q` exists inside every segment: the backstepping takes
:math:`x_{1d}` and its derivatives up to the third from :meth:`WaypointTrajectory.sample`.

Velocities and accelerations a client leaves out are filled in (the points of
trajectory_msgs/JointTrajectory may carry positions only):

* positions only: at an inner waypoint :math:`k`, the velocity and the acceleration are
  the first and second derivative at :math:`t_k` of the polynomial through the
  waypoints :math:`k-w \dots k+w`, :math:`w = \min(2, k, N-1-k)` (degree 4 inside,
  degree 2 next to the ends). This is local (a waypoint moves the reference only
  between its neighbours' neighbours) and, for a smooth path sampled densely with
  spacing h, reproduces its velocity to :math:`O(h^4)`, its acceleration to
  :math:`O(h^3)` and its jerk to :math:`O(h^2)` (``test_trajectory.py``);
* velocities given, accelerations not: the central difference of the velocities,
  :math:`\ddot q_k = (\dot q_{k+1} - \dot q_{k-1}) / (t_{k+1} - t_{k-1})`;
* at the first and the last waypoint, and for a joint that pauses (the same position
  at two consecutive waypoints, on both of them), zero: the trajectory starts, pauses
  and ends at rest. A pause is therefore exact; a reversal between sparse waypoints
  rounds off past the turning waypoint by a little, as any smooth curve through it
  does (give the velocity 0 there to stop exactly on it).

Outside its knots a trajectory holds still: before the first knot it holds the first
position, after the last knot the last position, both with zero velocity (like
ros2_control's joint_trajectory_controller once it has reached the last point; a last
point given with a non-zero velocity therefore stops there abruptly).

:meth:`WaypointTrajectory.splice` starts a trajectory from the state of the reference
that is running at the moment ``t0`` it takes over, so the reference never jumps (see
the method for the blend it inserts).

Pure core: numpy only, no ROS.
"""
from __future__ import annotations

import bisect
from dataclasses import dataclass
import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from exca_funnel_control.model.types import Reference

FloatArray = NDArray[np.float64]

N_JOINTS = 3

#: Shortest blend (s) from the running reference to a new trajectory; see
#: :meth:`WaypointTrajectory.splice`.
DEFAULT_MIN_BLEND_S = 0.1


class TrajectoryError(ValueError):
    """A trajectory cannot be built or started; the message says why."""


@dataclass(frozen=True)
class TrajectoryLimits:
    """What a trajectory, and every reference sample of it, must keep to.

    Built by :meth:`exca_funnel_control.safety.monitor.MonitorSettings.trajectory_limits` from
    the ``monitor.*`` parameters and the machine's joint limits (reasons there).

    Attributes
    ----------
    q_lower, q_upper
        The joint limits (rad, boom, arm, bucket): the cylinders' end stops. The clamp of
        :meth:`WaypointTrajectory.sample` holds the reference inside them.
    margin_rad
        Every validated reference sample stays this far inside ``q_lower``, ``q_upper``.
    qd_max, qdd_max
        Largest reference speed (rad/s) and acceleration (rad/s^2) per joint.
    max_points
        Most waypoints of one trajectory.
    max_duration_s
        Largest ``time_from_start`` of the last waypoint (s).
    max_start_ahead_s
        Furthest a start stamp may lie ahead of the receiving node's clock (s).
    """

    q_lower: tuple[float, float, float]
    q_upper: tuple[float, float, float]
    margin_rad: float
    qd_max: tuple[float, float, float]
    qdd_max: tuple[float, float, float]
    max_points: int
    max_duration_s: float
    max_start_ahead_s: float

    def check_size(self, n_points: int, last_time_from_start_s: float, start_ahead_s: float
                   ) -> None:
        """Make the checks that cost nothing, before a message is converted.

        Raises
        ------
        TrajectoryError
            More than ``max_points`` points, a last point later than ``max_duration_s``,
            or a start stamp more than ``max_start_ahead_s`` ahead of the node's clock.
        """
        if n_points > self.max_points:
            raise TrajectoryError(f'the trajectory has {n_points} points, more than '
                                  f'trajectory_max_points {self.max_points}')
        if not last_time_from_start_s <= self.max_duration_s:     # also NaN
            raise TrajectoryError(
                f"the last point's time_from_start is {last_time_from_start_s:.6g} s, later "
                f"than trajectory_max_duration {self.max_duration_s:g} s")
        if not start_ahead_s <= self.max_start_ahead_s:
            raise TrajectoryError(
                f"header.stamp lies {start_ahead_s:.6g} s ahead of this node's clock, more "
                f"than trajectory_max_start_ahead {self.max_start_ahead_s:g} s (a wrong "
                "clock?)")

    def check_knots(self, name: str, values: FloatArray, order: int) -> None:
        """Waypoint velocities (``order`` 1) or accelerations (2) within the limits.

        Before any arithmetic on them (a velocity of 1e300 would overflow the quintic).
        """
        bound = np.asarray(self.qd_max if order == 1 else self.qdd_max)
        bad = np.argwhere(~(np.abs(values) <= bound))
        if bad.size:
            i, j = bad[0]
            unit, limit = (('rad/s', 'reference_max_speed') if order == 1
                           else ('rad/s^2', 'reference_max_accel'))
            raise TrajectoryError(f'{name}[{i}][{j}] = {values[i, j]:.6g} {unit}: beyond '
                                  f'{limit} {bound[j]:g} {unit}')


def _as_knot_array(name: str, value: ArrayLike, n_points: int) -> FloatArray:
    arr = np.asarray(value, dtype=float)
    if arr.shape != (n_points, N_JOINTS):
        raise TrajectoryError(f'{name}: expected shape ({n_points}, {N_JOINTS}) '
                              f'(one row per point: boom, arm, bucket), got {arr.shape}')
    bad = np.argwhere(~np.isfinite(arr))
    if bad.size:
        i, j = bad[0]
        raise TrajectoryError(f'{name}[{i}][{j}] = {arr[i, j]}: every value must be finite')
    return arr


def _estimate_derivatives(t: FloatArray, q: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Knot velocities (rad/s) and accelerations (rad/s^2) from positions only.

    Local polynomial fit, see the module docstring. ``t`` (K,), ``q`` (K, 3).
    """
    n = len(t)
    v, a = np.zeros_like(q), np.zeros_like(q)
    for half in (1, 2):
        # knots whose centred window of 2 * half + 1 waypoints is the widest that fits
        ks = np.arange(half, n - half)
        if half == 1:
            ks = ks[(ks < 2) | (ks > n - 3)]
        if ks.size == 0:
            continue
        offsets = np.arange(-half, half + 1)
        window = ks[:, None] + offsets[None, :]                  # (M, 2 half + 1)
        scale = (t[ks + half] - t[ks - half])[:, None]          # s, for conditioning
        x = (t[window] - t[ks][:, None]) / scale                 # (M, n) dimensionless
        vander = x[:, :, None] ** np.arange(2 * half + 1)        # (M, n, n)
        coeff = np.linalg.solve(vander, q[window])               # (M, n, 3)
        v[ks] = coeff[:, 1] / scale
        a[ks] = 2.0 * coeff[:, 2] / scale**2
    _stop_at_pauses(q, v, a)
    return v, a


def _estimate_accelerations(t: FloatArray, v: FloatArray) -> FloatArray:
    """Knot accelerations (rad/s^2) from given knot velocities; see the module docstring."""
    a = np.zeros_like(v)
    if len(t) >= 3:
        a[1:-1] = (v[2:] - v[:-2]) / (t[2:] - t[:-2])[:, None]
    return a


def _stop_at_pauses(q: FloatArray, v: FloatArray, a: FloatArray) -> None:
    """Zero velocity and acceleration of a joint on both waypoints of a pause (in place)."""
    pause = np.diff(q, axis=0) == 0.0                            # (K-1, 3)
    still = np.zeros(q.shape, dtype=bool)
    still[:-1] |= pause
    still[1:] |= pause
    v[still] = 0.0
    a[still] = 0.0


def _quintic_coefficients(h: FloatArray, q: FloatArray, v: FloatArray,
                          a: FloatArray) -> FloatArray:
    """Coefficients c_0..c_5 (segments, 6, joints) of the quintics between the knots."""
    h = h[:, None]
    q0, q1, v0, v1, a0, a1 = q[:-1], q[1:], v[:-1], v[1:], a[:-1], a[1:]
    d = q1 - q0
    c = np.empty((len(h), 6, q.shape[1]))
    c[:, 0] = q0
    c[:, 1] = v0
    c[:, 2] = 0.5 * a0
    c[:, 3] = (20.0 * d - (8.0 * v1 + 12.0 * v0) * h - (3.0 * a0 - a1) * h**2) / (2.0 * h**3)
    c[:, 4] = ((-30.0 * d + (14.0 * v1 + 16.0 * v0) * h + (3.0 * a0 - 2.0 * a1) * h**2)
               / (2.0 * h**4))
    c[:, 5] = (12.0 * d - 6.0 * (v1 + v0) * h + (a1 - a0) * h**2) / (2.0 * h**5)
    return c


#: Bernstein coefficients of a quintic on s in [0, 1] from its power-basis ones a_i:
#: b_k = sum_{i <= k} C(k, i) / C(5, i) a_i. A polynomial stays within the range of its
#: Bernstein coefficients (convex hull property), and its end coefficients are its end
#: values: the basis of a bound that is sure, not sampled.
_TO_BERNSTEIN5 = np.array([[math.comb(k, i) / math.comb(5, i) if i <= k else 0.0
                            for i in range(6)] for k in range(6)])
#: subdivisions of a segment whose hull crosses a limit while its ends do not: each
#: halving shrinks the hull's excess over the curve about fourfold
_SUBDIVISIONS = 20
_LIMIT_TOL = 1e-9        # rad, rad/s, rad/s^2: excess below this counts as on the limit


def _halves(b: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Split m polynomials at s = 1/2 (De Casteljau).

    Returns the Bernstein coefficients (n+1, m) of both halves (coefficient index first: numpy then
    works along long rows).
    """
    left, right = [b[0]], [b[-1]]
    work = b
    for _ in range(b.shape[0] - 1):
        work = 0.5 * (work[:-1] + work[1:])
        left.append(work[0])
        right.append(work[-1])
    return np.stack(left), np.stack(right[::-1])


def _leaves_range(b: FloatArray, lo: FloatArray, hi: FloatArray) -> NDArray[np.bool_]:
    """Return which of m polynomials leave their [lo, hi] somewhere by more than ``_LIMIT_TOL``.

    The polynomials are the columns of Bernstein coefficients ``b`` (n+1, m) on [0, 1], the bounds
    (m,). The hull decides where it can, the ends of the halves (exact values) prove an excess; the
    undecided ones are halved.
    """
    out = np.zeros(b.shape[1], dtype=bool)
    idx = np.arange(b.shape[1])
    low, high = lo - _LIMIT_TOL, hi + _LIMIT_TOL
    for _ in range(_SUBDIVISIONS):
        if idx.size == 0:
            break
        open_ = (b.min(axis=0) < low) | (b.max(axis=0) > high)
        if not open_.any():
            break
        ends = (b[0] < low) | (b[-1] < low) | (b[0] > high) | (b[-1] > high)
        out[idx[ends]] = True
        open_ &= ~ends & ~out[idx]
        b, low, high, idx = b[:, open_], low[open_], high[open_], idx[open_]
        left, right = _halves(b)
        b = np.concatenate((left, right), axis=1)
        low, high, idx = np.tile(low, 2), np.tile(high, 2), np.tile(idx, 2)
    return out


class WaypointTrajectory:
    """A C2 joint reference through waypoints; see the module docstring.

    Parameters
    ----------
    times_from_start
        Shape (N,), s: time of each waypoint after ``start_time``; >= 0 and strictly
        increasing (as ``JointTrajectoryPoint.time_from_start``).
    positions
        Shape (N, 3), rad: joint angles boom, arm, bucket at each waypoint.
    velocities
        Shape (N, 3), rad/s, or None to estimate them (module docstring).
    accelerations
        Shape (N, 3), rad/s^2, or None to estimate them (module docstring).
    start_time
        Absolute time (s, on the caller's clock) that ``times_from_start`` counts from.
    q_lower, q_upper
        Shape (3,), rad: joint limits every waypoint must respect, or None for no check.

    Raises
    ------
    TrajectoryError
        Wrong shapes, no point, non-finite values, negative or non-increasing times, or a
        waypoint outside the joint limits; with ``limits``, a waypoint velocity or
        acceleration beyond them.
        The message names the offending entry.
    limits
        When given, the waypoint velocities and accelerations given are checked against
        it before any arithmetic (the interpolation is checked by :meth:`check_limits`,
        on the trajectory as it will run, after :meth:`splice`; the clamp is
        :meth:`with_clamp`).
    """

    def __init__(self, times_from_start: ArrayLike, positions: ArrayLike,
                 velocities: ArrayLike | None = None, accelerations: ArrayLike | None = None,
                 *, start_time: float = 0.0, q_lower: ArrayLike | None = None,
                 q_upper: ArrayLike | None = None, limits: TrajectoryLimits | None = None
                 ) -> None:
        tfs = np.asarray(times_from_start, dtype=float)
        if tfs.ndim != 1 or tfs.size == 0:
            raise TrajectoryError(f'times_from_start: expected shape (N,) with N >= 1, '
                                  f'got {tfs.shape}')
        if not np.all(np.isfinite(tfs)):
            raise TrajectoryError(f'times_from_start = {tfs.tolist()}: must be finite')
        if tfs[0] < 0.0:
            raise TrajectoryError(f'times_from_start[0] = {tfs[0]} s: must be >= 0')
        steps = np.diff(tfs)
        if np.any(steps <= 0.0):
            k = int(np.argmax(steps <= 0.0))
            raise TrajectoryError(f'times_from_start must increase strictly: point {k + 1} at '
                                  f'{tfs[k + 1]} s is not after point {k} at {tfs[k]} s')
        if not np.isfinite(start_time):
            raise TrajectoryError(f'start_time = {start_time}: must be finite')
        n = tfs.size
        q = _as_knot_array('positions', positions, n)
        if (q_lower is None) != (q_upper is None):
            raise TrajectoryError('give both q_lower and q_upper, or neither')
        if q_lower is not None:
            lo = np.asarray(q_lower, dtype=float).reshape(N_JOINTS)
            hi = np.asarray(q_upper, dtype=float).reshape(N_JOINTS)
            outside = np.argwhere((q < lo) | (q > hi))
            if outside.size:
                i, j = outside[0]
                raise TrajectoryError(f'positions[{i}][{j}] = {q[i, j]:.6g} rad: outside the '
                                      f'joint limits [{lo[j]:.6g}, {hi[j]:.6g}] rad')
        t = float(start_time) + tfs
        v_given = a_given = None
        if velocities is not None:
            v_given = _as_knot_array('velocities', velocities, n)
        if accelerations is not None:
            a_given = _as_knot_array('accelerations', accelerations, n)
        if limits is not None:            # before any arithmetic on the given values
            if v_given is not None:
                limits.check_knots('velocities', v_given, 1)
            if a_given is not None:
                limits.check_knots('accelerations', a_given, 2)
        with np.errstate(over='ignore', invalid='ignore'):
            if v_given is not None:
                v, a_estimate = v_given, _estimate_accelerations(t, v_given)
            else:
                v, a_estimate = _estimate_derivatives(t, q)
            a = a_given if a_given is not None else a_estimate
            self._set_knots(t, q, v, a)

    # ------------------------------------------------------------------ construction
    def _set_knots(self, t: FloatArray, q: FloatArray, v: FloatArray, a: FloatArray) -> None:
        self._t, self._q, self._v, self._a = t, q, v, a
        self._clamp: tuple[list[float], list[float], list[float], list[float]] | None = None
        #: samples that :meth:`sample` had to clamp, and what the last clamp changed
        self.clamps = 0
        self.last_clamp: str | None = None
        # for sample(): knot times and, per segment and joint, the six coefficients as
        # floats (the node samples once a step, on its latency path: on arrays of 3 the
        # numpy version cost 47 µs, 106 µs with cold caches). A segment's floats are
        # made when it is first sampled: making all of them at once cost 6 ms for 1000
        # points, in the callback that receives the trajectory.
        self._t_list = t.tolist()
        self._c = _quintic_coefficients(np.diff(t), q, v, a)      # (S, 6, joints)
        self._c_floats: dict[int, list[tuple[float, ...]]] = {}

    @classmethod
    def _from_knots(cls, t: FloatArray, q: FloatArray, v: FloatArray,
                    a: FloatArray) -> "WaypointTrajectory":
        traj = cls.__new__(cls)
        traj._set_knots(t, q, v, a)
        return traj

    @classmethod
    def hold(cls, q: ArrayLike, t: float = 0.0) -> "WaypointTrajectory":
        """Return a trajectory that holds the joint angles ``q`` (rad, shape (3,)) for ever.

        ``t`` (s) is its one knot's time; it matters only as the start of a splice.
        """
        q = _as_knot_array('q', np.reshape(np.asarray(q, dtype=float), (1, -1)), 1)
        z = np.zeros((1, N_JOINTS))
        return cls._from_knots(np.array([float(t)]), q, z, z.copy())

    def splice(self, current: Reference, t0: float,
               min_blend_s: float = DEFAULT_MIN_BLEND_S) -> "WaypointTrajectory":
        """Return this trajectory, entered at ``t0`` from the running reference ``current``.

        The result starts at ``t0`` in ``current``'s position, velocity and acceleration
        and blends into this trajectory with one quintic segment, like
        joint_trajectory_controller, which interpolates from the state it is in to the
        first point:

        * if the first waypoint lies at least ``min_blend_s`` after ``t0``, the blend
          ends there, at that waypoint's position, velocity and acceleration;
        * otherwise (first ``time_from_start`` zero, or a start stamp in the past) the
          blend ends ``min_blend_s`` after ``t0`` at the state this trajectory has then,
          and the reference follows this trajectory exactly from there on (a quintic
          is determined by its end states, so cutting a segment there changes nothing).

        Parameters
        ----------
        current
            The running reference sampled at ``t0``.
        t0
            Time (s) the new trajectory takes over, on the same clock as ``start_time``.
        min_blend_s
            Shortest blend (s), > 0.

        Returns
        -------
        WaypointTrajectory
            A new trajectory; ``self`` is unchanged.

        Raises
        ------
        TrajectoryError
            If this trajectory ends before ``t0`` (it lies in the past; the
            joint_trajectory_controller rejects it too), or the inputs are not finite.
        """
        if not (np.isfinite(t0) and np.isfinite(min_blend_s) and min_blend_s > 0.0):
            raise TrajectoryError(f'splice at t0 = {t0} s with min_blend_s = {min_blend_s} s: '
                                  't0 must be finite and min_blend_s finite and > 0')
        if self.end_time < t0:
            raise TrajectoryError(f'the trajectory ends at t = {self.end_time:.6f} s, before '
                                  f'now (t = {t0:.6f} s): it lies in the past')
        q0, v0, a0 = (_as_knot_array(name, np.reshape(np.asarray(x, dtype=float), (1, -1)), 1)
                      for name, x in (('current.q', current.q), ('current.qd', current.qd),
                                      ('current.qdd', current.qdd)))
        t_blend = max(self.start_time, t0 + min_blend_s)
        target = self.sample(t_blend)
        later = self._t > t_blend
        t = np.concatenate(([t0, t_blend], self._t[later]))
        q = np.vstack((q0, target.q, self._q[later]))
        v = np.vstack((v0, target.qd, self._v[later]))
        a = np.vstack((a0, target.qdd, self._a[later]))
        return self._from_knots(t, q, v, a)

    # ------------------------------------------------------------------ limits
    def check_limits(self, limits: TrajectoryLimits, names: tuple[str, ...] = (
            'boom_joint', 'arm_joint', 'bucket_joint')) -> None:
        """Every sample of this reference within ``limits``.

        Position at least ``margin_rad`` inside the joint limits, speed and acceleration within
        ``qd_max`` and ``qdd_max``, over every segment and the held ends.

        A sure bound, not a sampling: each quintic is put in Bernstein form, whose
        coefficients bound it; where the bound is not decisive the segment is halved
        (de Casteljau) until it is. The first segment may start where the running
        reference is (a blend, :meth:`splice`, from a state outside the margin, e.g. the
        arm held near a stop): it must not go further out than its start. Cost: linear
        in the points, about 1 µs a point (docs/faults.md, "Hostile inputs").

        Raises
        ------
        TrajectoryError
            Naming the joint, the quantity, the worst value, its time and the limit.
        """
        lo = np.asarray(limits.q_lower) + limits.margin_rad
        hi = np.asarray(limits.q_upper) - limits.margin_rad
        vmax, amax = np.asarray(limits.qd_max), np.asarray(limits.qdd_max)
        q, v, a = self._q, self._v, self._a
        # the knots (the held ends included); the first may be the running state
        for name, x, low, high, unit in (('position', q, lo, hi, 'rad'),
                                          ('speed', v, -vmax, vmax, 'rad/s'),
                                          ('acceleration', a, -amax, amax, 'rad/s^2')):
            bad = np.argwhere(~((x[1:] >= low) & (x[1:] <= high)))
            if bad.size:
                k, j = bad[0]
                raise TrajectoryError(self._limit_text(
                    names[j], name, float(x[k + 1, j]), float(self._t[k + 1]), k + 1,
                    float(low[j]), float(high[j]), unit, limits))
        if len(self._t) < 2:
            return
        h = np.diff(self._t)
        n_seg = len(h)
        with np.errstate(over='ignore', invalid='ignore'):
            powers = np.cumprod(np.vstack((np.ones(n_seg), np.tile(h, (5, 1)))), axis=0)
            # (6, S, 3) -> Bernstein (6, S * 3) on s in [0, 1], column = segment, joint
            scaled = np.moveaxis(self._c, 1, 0) * powers[:, :, None]
            b = (_TO_BERNSTEIN5 @ scaled.reshape(6, -1))
            h3 = np.repeat(h, 3)
            db = 5.0 * np.diff(b, axis=0) / h3
            ddb = 20.0 * np.diff(b, n=2, axis=0) / h3**2
        for name, coeff, low, high, start, unit in (
                ('position', b, lo, hi, q[0], 'rad'),
                ('speed', db, -vmax, vmax, v[0], 'rad/s'),
                ('acceleration', ddb, -amax, amax, a[0], 'rad/s^2')):
            lows = np.tile(low, n_seg)
            highs = np.tile(high, n_seg)
            lows[:3] = np.minimum(lows[:3], start)            # the blend from where it is
            highs[:3] = np.maximum(highs[:3], start)
            finite = np.isfinite(coeff).all(axis=0)
            out = ~finite
            if finite.all():
                out = _leaves_range(coeff, lows, highs)
            else:
                out[finite] = _leaves_range(coeff[:, finite], lows[finite], highs[finite])
            if out.any():
                k, j = divmod(int(np.argmax(out)), 3)
                value, t_at = self._worst(k, j, ('position', 'speed', 'acceleration').index(
                    name), float(lows[3 * k + j]), float(highs[3 * k + j]))
                raise TrajectoryError(self._limit_text(
                    names[j], name, value, t_at, None, float(lows[3 * k + j]),
                    float(highs[3 * k + j]), unit, limits, segment=k))

    def _worst(self, k: int, j: int, order: int, lo: float, hi: float) -> tuple[float, float]:
        """Return the value furthest outside [lo, hi] of derivative ``order`` and its time.

        Of joint ``j`` on segment ``k``, from dense samples of that one segment, for the message.
        """
        t0, t1 = float(self._t[k]), float(self._t[k + 1])
        ts = np.linspace(t0, t1, 257)
        with np.errstate(over='ignore', invalid='ignore'):
            values = np.array([(self.sample_unclamped(float(t)).q,
                                self.sample_unclamped(float(t)).qd,
                                self.sample_unclamped(float(t)).qdd)[order][j] for t in ts])
            excess = np.maximum(values - hi, lo - values)
        excess = np.where(np.isfinite(excess), excess, np.inf)
        i = int(np.argmax(excess))
        return float(values[i]), float(ts[i])

    @staticmethod
    def _limit_text(joint: str, quantity: str, value: float, t: float, knot: int | None,
                    lo: float, hi: float, unit: str, limits: TrajectoryLimits,
                    segment: int | None = None) -> str:
        where = (f'at point {knot}' if knot is not None else
                 'in the blend from the running reference' if segment == 0 else
                 f'between points (segment {segment})')
        rule = {'position': f'the joint limits less reference_limit_margin '
                            f'{limits.margin_rad:g} rad',
                'speed': 'reference_max_speed', 'acceleration': 'reference_max_accel'}
        return (f'the reference leaves {rule[quantity]}: {joint} {quantity} {value:.6g} '
                f'{unit} at t = {t:.3f} s ({where}), allowed [{lo:.6g}, {hi:.6g}] {unit}')

    def with_clamp(self, limits: TrajectoryLimits) -> "WaypointTrajectory":
        """Attach the last line of defence.

        From now on :meth:`sample` holds every joint within the joint limits and its speed and
        acceleration within ``limits``, counts each clamped sample in ``clamps`` and says what it
        changed in ``last_clamp``. A trajectory that passed :meth:`check_limits` is never clamped
        (the node reports a clamp on /diagnostics: it means a check was missed). Returns ``self``.
        """
        self._clamp = (list(limits.q_lower), list(limits.q_upper), list(limits.qd_max),
                       list(limits.qdd_max))
        return self

    # ------------------------------------------------------------------ queries
    @property
    def start_time(self) -> float:
        """Time (s) of the first knot."""
        return float(self._t[0])

    @property
    def end_time(self) -> float:
        """Time (s) of the last knot; the reference holds still after it."""
        return float(self._t[-1])

    @property
    def knot_times(self) -> FloatArray:
        """Absolute knot times (s), shape (K,)."""
        return self._t.copy()

    @property
    def final_position(self) -> FloatArray:
        """The position (rad, shape (3,)) held after the end."""
        return self._q[-1].copy()

    def sample(self, t: float) -> Reference:
        """Return the reference at time ``t`` (s).

        q (rad), qd (rad/s), qdd (rad/s^2), qddd (rad/s^3).

        Before the first knot: the first position, at rest. After the last knot: the last
        position, at rest. With a clamp (:meth:`with_clamp`), a joint outside the joint
        limits is held at the limit at rest, a speed or acceleration beyond its limit is
        cut to it (the higher derivatives then zero), and the clamp is counted.
        """
        ref = self.sample_unclamped(t)
        if self._clamp is None:
            return ref
        lo, hi, vmax, amax = self._clamp
        q, qd, qdd, qddd = (ref.q.tolist(), ref.qd.tolist(), ref.qdd.tolist(),
                            ref.qddd.tolist())
        changed = []
        for j in range(len(q)):
            if not lo[j] <= q[j] <= hi[j]:           # also NaN
                changed.append(f'joint {j} position {q[j]:.6g} rad')
                q[j] = lo[j] if not q[j] > lo[j] else hi[j]
                qd[j] = qdd[j] = qddd[j] = 0.0
            elif not abs(qd[j]) <= vmax[j]:
                changed.append(f'joint {j} speed {qd[j]:.6g} rad/s')
                qd[j] = math.copysign(vmax[j], qd[j]) if qd[j] == qd[j] else 0.0
                qdd[j] = qddd[j] = 0.0
            elif not abs(qdd[j]) <= amax[j]:
                changed.append(f'joint {j} acceleration {qdd[j]:.6g} rad/s^2')
                qdd[j] = math.copysign(amax[j], qdd[j]) if qdd[j] == qdd[j] else 0.0
                qddd[j] = 0.0
        if not changed:
            return ref
        self.clamps += 1
        self.last_clamp = f'at t = {t:.3f} s: ' + ', '.join(changed)
        return Reference(np.array(q), np.array(qd), np.array(qdd), np.array(qddd))

    def sample_unclamped(self, t: float) -> Reference:
        """:meth:`sample` without the clamp."""
        knots = self._t_list
        if not t >= knots[0]:   # also NaN
            return Reference.hold(self._q[0])
        if t >= knots[-1]:
            return Reference.hold(self._q[-1])
        k = bisect.bisect_right(knots, t) - 1
        tau = float(t) - knots[k]
        q, qd, qdd, qddd = [], [], [], []
        coefficients = self._c_floats.get(k)
        if coefficients is None:
            coefficients = self._c_floats[k] = [tuple(c) for c in self._c[k].T.tolist()]
        for c0, c1, c2, c3, c4, c5 in coefficients:         # joint by joint, Horner
            q.append(c0 + tau * (c1 + tau * (c2 + tau * (c3 + tau * (c4 + tau * c5)))))
            qd.append(c1 + tau * (2.0 * c2 + tau * (3.0 * c3 + tau * (4.0 * c4 + tau * 5.0 * c5))))
            qdd.append(2.0 * c2 + tau * (6.0 * c3 + tau * (12.0 * c4 + tau * 20.0 * c5)))
            qddd.append(6.0 * c3 + tau * (24.0 * c4 + tau * 60.0 * c5))
        return Reference(np.array(q), np.array(qd), np.array(qdd), np.array(qddd))
