# SPDX-License-Identifier: Apache-2.0
r"""Input plausibility and the valve watchdog of ``funnel_controller``: pure rules.

The node turns every rule that fires into its fail-safe (0 V, ERROR on /diagnostics with
the reason, latched; docs/ros_interface.md). Arrays in, verdicts out: no ROS, no clock
reads (the caller passes the node-clock time ``t`` in s). The rules (docs/faults.md has
the table of which fault each one catches, and how fast):

1. **Stale, frozen, late, ahead** (:class:`InputStream`). With :math:`T` = ``stale_timeout``:
   stale when the last valid message was received more than :math:`T` ago; *frozen* when
   messages keep coming but their content has not changed for more than :math:`T`
   (``header.stamp`` for joint states; for pressures, which carry no stamp, all six
   values bit-identical, only with ``pressure_freeze_timeout_s`` > 0), or when the newest
   message repeats a stamp that is older than :math:`T`; *late* when the newest joint
   sample is older than :math:`T` by its stamp, :math:`t - t_{stamp} > T` (added latency
   and jitter; this needs the sender's clock synchronised with the node's, as any use of
   ``header.stamp`` does); *ahead* when it is stamped more than :math:`T` in the future,
   :math:`t_{stamp} - t > T`: the sender's clock runs ahead of the node's, which would
   hide a real latency of up to the offset from the late rule.
2. **Implausible joint sample** (:class:`JointStateCheck`), judged on *every* sample as
   it arrives: a position outside the joint limits by more than ``joint_limit_margin_rad``;
   a velocity faster than ``max_joint_speed_rad_s``; a stamp further than the age limit
   from the receive time (ahead, behind, or zero); or a jump from the last *accepted*
   sample larger than the arm can move,
   :math:`|q_k - q_{acc}| > \dot q_{max} \Delta t + m` (per joint; :math:`\Delta t` the
   stamps' interval, bounded by the receive times; :math:`m` = ``jump_margin_rad`` for
   the sensor noise): a plant restart, a noise burst, a bit flip, a bogus stamp. A
   rejected sample is never the reference of the next check; a new pose is confirmed by
   ``pose_confirm_samples`` samples that agree with each other.
3. **Implausible pressure** (:class:`PressureCheck`): a value outside
   [``pressure_min_Pa``, ``pressure_max_Pa``] (vacuum less the transducer's offset and
   noise; relief with its overshoot), a dead or badly offset transducer; or, with
   ``pressure_stuck_timeout_s`` > 0, one value bit-identical for longer than that (a
   stuck transducer).
4. **Valve not responding** (:class:`ValveWatchdog`): valve :math:`j` commanded with
   :math:`|u_j| \ge` ``valve_watchdog_V`` and one sign for ``valve_watchdog_window_s``,
   yet joint :math:`j` made less than ``valve_watchdog_progress_rad`` of progress the
   commanded way, progress being the largest rise of :math:`d_j q_j` above its running
   minimum over the window (:math:`d_j` = sign(u_j) times the joint's direction for a
   positive voltage, +1 boom, -1 arm, -1 bucket: extending a cylinder raises the boom,
   crowds the arm and curls the bucket). Braking (moving back before the command takes
   hold) is not counted against the valve: progress is measured from the turning point.
   A stuck valve, a closed supply or a load the cylinder cannot lift.

A rule that fires raises :class:`ImplausibleInput` (2, 3) or returns the reason (1, 4).
After a rejected sample, ``~/reset`` waits for ``reset_valid_samples`` valid samples in a
row of that stream (:meth:`InputStream.reset_problem`).
"""
from __future__ import annotations

import collections
from dataclasses import dataclass, field
import math
from typing import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from exca_funnel_control.model.params import JOINT_NAMES
from exca_funnel_control.model.types import gain_field, validate_fields
from exca_funnel_control.reference.trajectory import TrajectoryLimits

FloatArray = NDArray[np.float64]

#: sign of the joint motion for a positive valve voltage (the contract's physics)
DIRECTION = (1.0, -1.0, -1.0)
PRESSURE_NAMES = ('boom_cap', 'boom_rod', 'arm_cap', 'arm_rod', 'bucket_cap', 'bucket_rod')
VALVE_NAMES = ('boom', 'arm', 'bucket')


class ImplausibleInput(ValueError):
    """A well-formed sample that the machine cannot have produced; the message says why."""


@dataclass(frozen=True)
class MonitorSettings:
    """Thresholds of the plausibility, reset and trajectory rules and the valve watchdog.

    See the module docstring. Each default carries its reason where it is set; docs/faults.md has
    the same table (``test_monitor.py`` holds the two together).
    """

    max_joint_speed_rad_s: tuple[float, float, float] = gain_field(
        (5.0, 10.0, 25.0), 'largest joint speed the arm can reach (boom, arm, bucket); a '
        'faster jump between two samples is implausible', 'rad/s', 1e-3, 1e4)
    jump_margin_rad: float = gain_field(
        0.02, 'allowance for sensor noise in the jump check', 'rad', 0.0, 10.0)
    joint_limit_margin_rad: float = gain_field(
        0.05, 'how far beyond the joint limits (machine_file) a position is still plausible',
        'rad', 0.0, 10.0)
    # Pressure range, from physics and the transducer's data, not from the simulator: a
    # gauge pressure cannot fall below vacuum, -0.1 MPa (a cavitating chamber, the load
    # overrunning the flow, reads 0 .. -0.1 MPa: normal operation, docs/faults.md); to it
    # add the transducer's offset, 0.5 % of a 40 MPa span = 0.2 MPa, and its noise, the
    # paper's bench +-0.07 MPa taken as 1 sigma, with 5.7 sigma = 0.4 MPa of margin (a
    # chamber at vacuum then reads below -0.7 MPa less than once in 1e8 samples).
    # -0.1 - 0.2 - 0.4 = -0.7 MPa. A dead 4-20 mA loop (0 mA) reads -25 % of the span,
    # -6.25 MPa (25 MPa span) or -10 MPa (40 MPa): far below. The top: relief 20 MPa,
    # its pressure overshoot when it opens (about 15 %, 23 MPa), offset and noise: 25 MPa;
    # a 4-20 mA high alarm (>= 21 mA, 106 % of a 25 MPa span: 26.6 MPa) is above it.
    pressure_min_Pa: float = gain_field(
        -0.7e6, "lowest plausible chamber pressure (gauge): vacuum (-0.1 MPa) less the "
        "transducer's offset (0.2 MPa) and noise (0.4 MPa)", 'Pa', -1e8, 1e8)
    pressure_max_Pa: float = gain_field(
        25.0e6, 'highest plausible chamber pressure (relief 20 MPa, its overshoot, offset '
        'and noise)', 'Pa', -1e8, 1e9)
    # A transducer that sticks (a frozen ADC channel, a bridge that holds a dead channel's
    # last value or clamps it to 0 Pa) repeats one value bit for bit. A live transducer
    # with noise well above one ADC step never does for more than a few samples; a quiet
    # one (noise below one step, e.g. a 12-bit ADC on a chamber held still) can, so the
    # time is the bench's to set from its own noise: 0.2 s suits the paper's bench (0.07
    # MPa of noise). Off by default: a bench that replays constant pressures (the node
    # tests) would trip it.
    pressure_stuck_timeout_s: float = gain_field(
        0.0, 'one pressure bit-identical for longer than this: its transducer is stuck '
        '(0 = off; set it on a bench whose pressure noise is above one ADC step)', 's',
        0.0, 10.0)
    pressure_freeze_timeout_s: float = gain_field(
        0.0, 'all six pressures bit-identical for longer than this: /cylinder_pressures is '
        'frozen (0 = off: a test bench that replays constant pressures would trip it)', 's',
        0.0, 10.0)
    check_sample_age: bool = gain_field(
        True, "fail safe when the newest /joint_states sample is older than stale_timeout by "
        "its header.stamp, or stamped more than stale_timeout ahead of this node's clock "
        "(needs the sender's clock synchronised)")
    valve_watchdog_V: float = gain_field(
        3.0, 'valve watchdog: commands at least this large (V) must move the joint (0 = off)',
        'V', 0.0, 100.0)
    valve_watchdog_window_s: float = gain_field(
        0.25, 'valve watchdog: how long such a command may go without progress', 's',
        0.01, 10.0)
    valve_watchdog_progress_rad: float = gain_field(
        0.01, 'valve watchdog: the least progress the commanded way within the window',
        'rad', 0.0, 10.0)

    # ~/reset and a re-based pose: a rejected sample makes its stream invalid until this
    # many valid samples have come in a row (3 samples = 15 ms at plant_sim's 200 Hz, 30 ms
    # at a 100 Hz bridge): a reset needs the inputs valid for a short while, not one good
    # sample between bad ones.
    reset_valid_samples: int = gain_field(
        3, 'after a rejected /joint_states or /cylinder_pressures sample, ~/reset needs this '
        'many valid samples of that stream in a row', '', 1, 1000)
    pose_confirm_samples: int = gain_field(
        3, "a position jump is taken as the arm's new pose (after a plant restart) once this "
        "many consecutive samples agree with each other; the fault stays latched until "
        "~/reset", '', 2, 1000)
    # Trajectory limits (exca_funnel_control.reference.trajectory.TrajectoryLimits). Points: a
    # leveling pass of 20 s with a waypoint every 0.1 s (exca_eval's) is 201 points, every
    # 40 ms 500. The limit bounds the callback's conversion and validation: 500 points
    # cost 2.5 ms (positions, velocities, accelerations) to 3.7 ms (positions only) on the
    # 2-core VM, 10 points 1.2 ms (docs/faults.md, "Hostile inputs").
    trajectory_max_points: int = gain_field(
        500, 'most points a JointTrajectory may have (more: rejected before any work)', '',
        1, 100000)
    trajectory_max_duration_s: float = gain_field(
        600.0, "largest time_from_start of a trajectory's last point (a pass lasts tens of "
        "seconds; 1e9 s is a bad client)", 's', 1e-3, 1e6)
    trajectory_max_start_ahead_s: float = gain_field(
        10.0, "furthest a trajectory's header.stamp may lie ahead of this node's clock (a "
        "planned start allows for transport; a stamp years ahead is a wrong clock)", 's',
        0.0, 1e6)
    # the packaged URDF's <limit velocity="1.5"> of every joint, as joint_limits reads it
    reference_max_speed_rad_s: tuple[float, float, float] = gain_field(
        (1.5, 1.5, 1.5), "fastest reference speed (boom, arm, bucket): the URDF's velocity "
        "limits; a trajectory or blend that asks more is rejected", 'rad/s', 1e-3, 100.0)
    # the speed limit reached in 75 ms, three spool time constants of 25 ms (the slowest
    # spool of the robustness envelope): a hydraulic joint cannot change its flow faster.
    # The fastest test move, 0.3 rad in a 0.4 s quintic, needs 10.8 rad/s^2.
    reference_max_accel_rad_s2: tuple[float, float, float] = gain_field(
        (20.0, 20.0, 20.0), 'largest reference acceleration (boom, arm, bucket)', 'rad/s^2',
        1e-3, 1e4)
    # the joint limits are the cylinders' end stops: the reference keeps 0.02 rad (1.1 deg)
    # from them, several times the tracking error asked of C1 (the paper's bench: 0.17 deg
    # boom, 0.33 deg arm), so a tracking error does not run the cylinder into its stop
    reference_limit_margin_rad: float = gain_field(
        0.02, 'how far inside the joint limits (machine_file) every reference sample stays',
        'rad', 0.0, 1.0)

    def __post_init__(self) -> None:
        validate_fields(self)
        if len(self.max_joint_speed_rad_s) != 3:
            raise ValueError(f'MonitorSettings.max_joint_speed_rad_s = '
                             f'{self.max_joint_speed_rad_s!r}: must be 3 speeds')
        if not self.pressure_min_Pa < self.pressure_max_Pa:
            raise ValueError(f'MonitorSettings.pressure_min_Pa = {self.pressure_min_Pa!r}: '
                             f'must be < pressure_max_Pa = {self.pressure_max_Pa!r}')
        for name in ('reference_max_speed_rad_s', 'reference_max_accel_rad_s2'):
            if len(getattr(self, name)) != 3:
                raise ValueError(f'MonitorSettings.{name} = {getattr(self, name)!r}: must be '
                                 '3 values')

    def trajectory_limits(self, q_lower: ArrayLike, q_upper: ArrayLike) -> TrajectoryLimits:
        """Return the limits every trajectory and every reference sample keeps.

        For the joint limits ``q_lower``, ``q_upper`` (rad, shape (3,), the machine file's).
        """
        return TrajectoryLimits(
            q_lower=tuple(float(v) for v in np.reshape(q_lower, 3)),
            q_upper=tuple(float(v) for v in np.reshape(q_upper, 3)),
            margin_rad=self.reference_limit_margin_rad,
            qd_max=tuple(float(v) for v in self.reference_max_speed_rad_s),
            qdd_max=tuple(float(v) for v in self.reference_max_accel_rad_s2),
            max_points=int(self.trajectory_max_points),
            max_duration_s=self.trajectory_max_duration_s,
            max_start_ahead_s=self.trajectory_max_start_ahead_s)


@dataclass
class InputStream:
    """Book-keeping of one input topic.

    When it last came, changed and was sampled, or why it was rejected. ``t`` values are node-clock
    times (s).
    """

    topic: str
    #: what stays the same when it is frozen, for the message
    changes: str = 'its values have not changed'
    rx_s: float | None = None          # the last valid message
    fresh_s: float | None = None       # the last valid message whose content changed
    stamp_s: float | None = None       # sample time (header.stamp) of that message
    error: str | None = None           # why the last message was rejected, if it was
    #: smallest receive time minus stamp of the fresh samples since :meth:`take_delay_min`
    delay_min_s: float | None = None
    #: valid fresh samples in a row since the last rejected one (None: none rejected since
    #: the last :meth:`clear_rejection`); the reset rule, :meth:`reset_problem`
    valid_run: int | None = None

    def accept(self, t: float, fresh: bool = True, stamp_s: float | None = None,
               clock_started: bool = True) -> None:
        """Record a valid message at ``t``; ``fresh``: its content differs from the last one.

        ``clock_started`` False: ``t`` is a simulated clock's 0 before its first /clock,
        which says nothing of the link's delay.
        """
        self.rx_s, self.error = t, None
        # a valid sample for the reset rule: a new one (a stamped stream's repeat is the
        # same sample again; an unstamped stream's every valid message counts)
        if self.valid_run is not None and (fresh or stamp_s is None):
            self.valid_run += 1
        if fresh or self.fresh_s is None:
            self.fresh_s = t
            self.stamp_s = stamp_s
            if stamp_s is not None and clock_started:
                d = t - stamp_s
                self.delay_min_s = d if self.delay_min_s is None else min(self.delay_min_s, d)

    def reject(self, reason: str) -> None:
        """Record a rejected message (malformed or implausible).

        The stream is invalid until the next valid one, and a reset needs a run of valid ones
        (:meth:`reset_problem`).
        """
        self.error = reason
        self.valid_run = 0

    def reset_problem(self, samples: int) -> str | None:
        """Why ``~/reset`` must wait for this stream, or None.

        After a rejected message, ``samples`` valid fresh ones in a row
        (``monitor.reset_valid_samples``), so that a good sample between bad ones does not re-arm
        the controller.
        """
        if self.valid_run is None or self.valid_run >= samples:
            return None
        return (f'{self.topic}: {self.valid_run} valid sample(s) since the last invalid one, '
                f'a reset needs {samples} in a row (monitor.reset_valid_samples)')

    def clear_rejection(self) -> None:
        """Record a reset: the run of valid samples is no longer needed."""
        self.valid_run = None

    def take_delay_min(self) -> float | None:
        """Return the link's delay as the stamps tell it (s).

        The smallest receive time minus ``header.stamp`` since the last call, then forgotten.
        Transport cannot be faster than 0 s, so a negative value is the sender's clock running
        ahead; a value far above the link's known latency, its clock running behind (or a slow
        link).
        """
        d, self.delay_min_s = self.delay_min_s, None
        return d

    def clear(self) -> None:
        """Forget every time (the clock jumped back: they are from another time line)."""
        self.rx_s = self.fresh_s = self.stamp_s = self.delay_min_s = None

    def age(self, t: float) -> float | None:
        return None if self.rx_s is None else t - self.rx_s

    def problem(self, t: float, timeout_s: float, freeze_timeout_s: float = 0.0,
                check_age: bool = False, detail: bool = True) -> str | None:
        """Why this input is not usable at ``t``, or None.

        Parameters
        ----------
        timeout_s
            ``stale_timeout`` (s): largest receive age and, with ``check_age``, sample age.
        freeze_timeout_s
            Longest time (s) the content may stay unchanged; 0 = not checked.
        detail
            False leaves out the numbers, for a status text that must not change while the
            state does not.
        """
        if self.error is not None:
            return f'last {self.topic} was invalid ({self.error})'
        if self.rx_s is None:
            return f'no {self.topic} received yet'
        age = t - self.rx_s
        if age > timeout_s:
            if not detail:
                return f'{self.topic} is stale'
            return (f'{self.topic} is stale: last received {age:.3f} s ago '
                    f'(stale_timeout {timeout_s:.3f} s)')
        assert self.fresh_s is not None
        unchanged = t - self.fresh_s
        late = check_age and self.stamp_s is not None and t - self.stamp_s > timeout_s
        # a stamp further ahead than a sample can be old hides the sample's real age (the
        # rule above): the sender's clock is not this node's
        ahead = check_age and self.stamp_s is not None and self.stamp_s - t > timeout_s
        # A repeated stamp makes the sample late (by its stamp) a little before it is frozen
        # (by receive time): when the newest message is a repeat, it is the freeze.
        repeating = self.rx_s > self.fresh_s
        if (freeze_timeout_s > 0.0 and unchanged > freeze_timeout_s) or (late and repeating):
            if not detail:
                return f'{self.topic} is frozen'
            old = '' if self.stamp_s is None else f', sample {t - self.stamp_s:.3f} s old'
            limit = freeze_timeout_s if freeze_timeout_s > 0.0 else timeout_s
            return (f'{self.topic} is frozen: messages come but {self.changes} for '
                    f'{unchanged:.3f} s{old} (limit {limit:.3f} s)')
        if late:
            if not detail:
                return f'{self.topic} is late'
            return (f'{self.topic} is late: its newest sample (header.stamp) is '
                    f'{t - self.stamp_s:.3f} s old (stale_timeout {timeout_s:.3f} s)')
        if ahead:
            if not detail:
                return f"{self.topic} is ahead of this node's clock"
            return (f"{self.topic} is ahead of this node's clock: its newest sample "
                    f"(header.stamp) is {self.stamp_s - t:.3f} s in the future (stale_timeout "
                    f"{timeout_s:.3f} s); are the two clocks synchronised?")
        return None


class JointStateCheck:
    r"""Rule 2: every joint sample judged on arrival, against the last *accepted* one.

    A sample is rejected (:class:`ImplausibleInput`) when

    * a position lies outside the joint limits by more than ``joint_limit_margin_rad``;
    * a velocity (``JointState.velocity``, when given) is faster than
      ``max_joint_speed_rad_s``: 50 rad/s or 1e308 rad/s are finite but impossible;
    * with ``age_limit_s`` (the node's ``stale_timeout``, when ``check_sample_age``): its
      stamp lies more than that ahead of the receive time, or behind it (a zero stamp is
      the far past). Judged on every sample, not only on the one a control tick uses;
    * it jumped from the last accepted sample by more than the arm can move,
      :math:`|q - q_{acc}| > \dot q_{max}\,\Delta t + m`, with
      :math:`\Delta t = \min(|t_{stamp} - t_{stamp,acc}|,\; t_{rx} - t_{rx,acc} + T)`:
      the stamps' interval, but never more than the receive times allow (plus ``T`` =
      ``age_limit_s`` of delivery jitter), so a bogus stamp cannot widen the allowance.

    A rejected sample never becomes the reference of the next jump check (a far-future
    stamp cannot launder the jump that follows it). A real new pose (a plant restart)
    would then be rejected for ever; so a jump is taken as the new pose once
    ``pose_confirm_samples`` consecutive rejected samples agree with each other (each a
    plausible step from the one before, none rejected for another reason). The node has
    latched its fault at the first rejected sample; the re-based stream only lets
    ``~/reset`` through, after its own run of valid samples (``reset_valid_samples``).

    Parameters
    ----------
    settings
        The thresholds.
    q_lower, q_upper
        Joint limits (rad), shape (3,).
    """

    def __init__(self, settings: MonitorSettings, q_lower: ArrayLike, q_upper: ArrayLike,
                 names: Sequence[str] = JOINT_NAMES) -> None:
        self.settings = settings
        margin = settings.joint_limit_margin_rad
        # lists of floats: the check runs on every sample, on the node's latency path
        self._lo = (np.asarray(q_lower, dtype=float) - margin).tolist()
        self._hi = (np.asarray(q_upper, dtype=float) + margin).tolist()
        self._v_max = np.asarray(settings.max_joint_speed_rad_s, dtype=float).tolist()
        self._names = tuple(names)
        #: (stamp, receive time or None, q) of the last accepted sample
        self._last: tuple[float, float | None, list[float]] | None = None
        #: rejected samples in a row that agree with each other: a new pose, if enough
        self._candidate: list[tuple[float, float | None, list[float]]] = []

    def reset(self) -> None:
        """Forget the last sample (after a clock jump: the next one starts afresh)."""
        self._last = None
        self._candidate = []

    def _jump(self, ref: tuple[float, float | None, list[float]], stamp_s: float,
              rx_s: float | None, q: list[float], age_limit_s: float | None
              ) -> str | None:
        """Why ``q`` cannot follow ``ref``, or None."""
        t0, rx0, q0 = ref
        dt = abs(stamp_s - t0)
        if rx_s is not None and rx0 is not None:
            dt = min(dt, abs(rx_s - rx0) + (age_limit_s or 0.0))
        margin = self.settings.jump_margin_rad
        limit = [v * dt + margin for v in self._v_max]
        jump = [abs(a - b) for a, b in zip(q, q0)]
        bad = [j for j in range(len(q)) if jump[j] > limit[j]]
        if not bad:
            return None
        j = max(bad, key=lambda i: jump[i] / limit[i])
        return (f'implausible jump: {self._names[j]} moved {q[j] - q0[j]:+.4f} rad in '
                f'{dt:.4f} s, more than max_joint_speed {self._v_max[j]:g} rad/s x dt + '
                f'jump_margin {margin:g} rad = {limit[j]:.4f} rad from the last accepted '
                'sample (sensor fault or plant restart?)')

    def check(self, stamp_s: float, q: FloatArray | Sequence[float],
              qd: FloatArray | Sequence[float] | None = None, rx_s: float | None = None,
              age_limit_s: float | None = None) -> bool:
        """Check a sample on arrival.

        Parameters
        ----------
        stamp_s
            Its ``header.stamp`` (s).
        q, qd
            Finite positions (rad) and velocities (rad/s, or None when not sent), (3,).
        rx_s
            Receive time on the node's clock (s), or None (a simulated clock that has not
            started): bounds the jump allowance.
        age_limit_s
            Largest |receive time - stamp| (s), or None not to judge the stamp.

        Returns
        -------
        bool
            True if it is a new sample, False if it repeats the last accepted one's stamp
            (a frozen or re-sent sample: not fresh).

        Raises
        ------
        ImplausibleInput
            The rules of the class docstring; the sample is then not the reference.
        """
        q = q.tolist() if isinstance(q, np.ndarray) else [float(v) for v in q]
        lo, hi = self._lo, self._hi
        outside = [j for j, v in enumerate(q) if v < lo[j] or v > hi[j]]
        if outside:
            self._candidate = []
            j = outside[0]
            m = self.settings.joint_limit_margin_rad
            raise ImplausibleInput(
                f'implausible position: {self._names[j]} = {q[j]:.6g} rad, outside its '
                f'limits [{lo[j] + m:.4f}, {hi[j] - m:.4f}] rad by more than '
                f'joint_limit_margin {m:g} rad')
        if qd is not None:
            qd = qd.tolist() if isinstance(qd, np.ndarray) else [float(v) for v in qd]
            fast = [j for j, v in enumerate(qd) if abs(v) > self._v_max[j]]
            if fast:
                self._candidate = []
                j = fast[0]
                raise ImplausibleInput(
                    f'implausible velocity: {self._names[j]} = {qd[j]:.6g} rad/s, faster '
                    f'than max_joint_speed {self._v_max[j]:g} rad/s')
        if rx_s is not None and age_limit_s is not None:
            age = rx_s - stamp_s
            if age > age_limit_s or -age > age_limit_s:
                self._candidate = []
                what = ('zero (the sender does not stamp its samples)' if stamp_s == 0.0
                        else f'{age:.3f} s old' if age > 0.0
                        else f"{-age:.3f} s ahead of this node's clock")
                raise ImplausibleInput(
                    f'implausible stamp: header.stamp {stamp_s:.6f} s is {what} on arrival '
                    f'(limit +-{age_limit_s:.3f} s, stale_timeout; are the clocks '
                    'synchronised?)')
        sample = (stamp_s, rx_s, q)
        last = self._last
        if last is None:
            self._last, self._candidate = sample, []
            return True
        if stamp_s == last[0]:
            return False
        jump = self._jump(last, stamp_s, rx_s, q, age_limit_s)
        if jump is None:
            self._last, self._candidate = sample, []
            return True
        if self._candidate and self._jump(self._candidate[-1], stamp_s, rx_s, q,
                                          age_limit_s) is None:
            self._candidate.append(sample)
        else:
            self._candidate = [sample]
        if len(self._candidate) >= self.settings.pose_confirm_samples:
            self._last, self._candidate = sample, []     # a new pose, confirmed
            return True
        raise ImplausibleInput(jump)


class PressureCheck:
    """Rule 3 and the pressures' freshness: in range, not stuck, and whether they changed."""

    def __init__(self, settings: MonitorSettings, names: Sequence[str] = PRESSURE_NAMES
                 ) -> None:
        self.settings = settings
        self._names = tuple(names)
        self._last: list[float] | None = None
        #: per value: (the value, since when, node-clock s) for the stuck rule
        self._held: list[tuple[float, float]] | None = None

    def reset(self) -> None:
        self._last = None
        self._held = None

    def check(self, p: FloatArray | Sequence[float], t: float | None = None) -> bool:
        """Check 6 finite pressures (Pa) received at ``t`` (s).

        ``t`` None: the stuck rule is not applied. True if they differ from the last valid ones.

        Raises
        ------
        ImplausibleInput
            A value outside [pressure_min_Pa, pressure_max_Pa], or (with
            ``pressure_stuck_timeout_s`` > 0) one value bit-identical for longer than that.
        """
        p = p.tolist() if isinstance(p, np.ndarray) else [float(v) for v in p]
        s = self.settings
        lo, hi = s.pressure_min_Pa, s.pressure_max_Pa
        bad = [i for i, v in enumerate(p) if v < lo or v > hi]
        if bad:
            i = bad[0]
            raise ImplausibleInput(
                f'implausible pressure: {self._names[i]} = {p[i] / 1e6:.4g} MPa, outside '
                f'[{s.pressure_min_Pa / 1e6:g}, {s.pressure_max_Pa / 1e6:g}] MPa '
                '(dead transducer, broken wire or offset?)')
        timeout = s.pressure_stuck_timeout_s
        if timeout > 0.0 and t is not None:
            held = self._held
            if held is None or len(held) != len(p):
                held = [(v, t) for v in p]
            else:
                held = [h if h[0] == v else (v, t) for h, v in zip(held, p)]
            self._held = held
            stuck = [i for i, (_, since) in enumerate(held) if t - since > timeout]
            if stuck:
                i = stuck[0]
                raise ImplausibleInput(
                    f'pressure {self._names[i]} stuck at {p[i] / 1e6:.6g} MPa: bit-identical '
                    f'for {t - held[i][1]:.3f} s (pressure_stuck_timeout {timeout:g} s; a '
                    'frozen or dead transducer)')
        changed = self._last is None or p != self._last
        self._last = p
        return changed


@dataclass
class _Run:
    sign: float = 0.0
    since_s: float = 0.0
    samples: collections.deque[tuple[float, float]] = field(default_factory=collections.deque)


class ValveWatchdog:
    """Rule 4: a large command that does not move its joint the commanded way."""

    def __init__(self, settings: MonitorSettings, names: Sequence[str] = JOINT_NAMES,
                 valves: Sequence[str] = VALVE_NAMES) -> None:
        self.settings = settings
        self._names, self._valves = tuple(names), tuple(valves)
        self._runs = [_Run() for _ in range(3)]

    def reset(self) -> None:
        """Forget the command history (after a fault, a reset or a restart)."""
        self._runs = [_Run() for _ in range(3)]

    def update(self, t: float, q: FloatArray, u: FloatArray) -> str | None:
        """Record the command ``u`` (V) sent at ``t`` (s) with the measured ``q`` (rad).

        Returns
        -------
        str or None
            Why a valve does not respond, if one does not.
        """
        s = self.settings
        if s.valve_watchdog_V <= 0.0:
            return None
        window = s.valve_watchdog_window_s
        for j, run in enumerate(self._runs):
            uj = float(u[j])
            sign = (1.0 if uj > 0.0 else -1.0) if abs(uj) >= s.valve_watchdog_V else 0.0
            if sign != run.sign:
                self._runs[j] = run = _Run(sign, t)
            if sign == 0.0:
                continue
            run.samples.append((t, float(q[j])))
            while run.samples and run.samples[0][0] < t - window - 1e-9:
                run.samples.popleft()
            if t - run.since_s < window - 1e-9:
                continue
            d = sign * DIRECTION[j]
            progress, lowest = 0.0, math.inf
            for _, qj in run.samples:
                lowest = min(lowest, d * qj)
                progress = max(progress, d * qj - lowest)
            if progress < s.valve_watchdog_progress_rad:
                way = ('extend' if sign > 0 else 'retract')
                return (f'{self._valves[j]} valve not responding (stuck valve?): '
                        f'{u[j]:+.2f} V ({way}) for {t - run.since_s:.3f} s, but '
                        f'{self._names[j]} moved only {progress:.4f} rad the commanded way '
                        f'(valve_watchdog: >= {s.valve_watchdog_V:g} V for {window:g} s needs '
                        f'{s.valve_watchdog_progress_rad:g} rad)')
        return None
