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
2. **Implausible joint sample** (:class:`JointStateCheck`): a position outside the joint
   limits by more than ``joint_limit_margin_rad``, or a jump between two consecutive
   samples larger than the arm can move,
   :math:`|q_k - q_{k-1}| > \dot q_{max} |t_k - t_{k-1}| + m` (per joint; ``t`` the
   stamps, :math:`m` = ``jump_margin_rad`` for the sensor noise): a plant restart, a
   noise burst, a bit flip.
3. **Implausible pressure** (:class:`PressureCheck`): a value outside
   [``pressure_min_Pa``, ``pressure_max_Pa``] (below what the make-up valves allow, above
   relief with margin):
   a broken or badly offset transducer.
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
"""
from __future__ import annotations

import collections
import math
from dataclasses import dataclass, field
from typing import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from exca_funnel_control.controllers.base import gain_field, validate_fields
from exca_funnel_control.params import JOINT_NAMES

FloatArray = NDArray[np.float64]

#: sign of the joint motion for a positive valve voltage (the contract's physics)
DIRECTION = (1.0, -1.0, -1.0)
PRESSURE_NAMES = ("boom_cap", "boom_rod", "arm_cap", "arm_rod", "bucket_cap", "bucket_rod")
VALVE_NAMES = ("boom", "arm", "bucket")


class ImplausibleInput(ValueError):
    """A well-formed sample that the machine cannot have produced; the message says why."""


@dataclass(frozen=True)
class MonitorSettings:
    """Thresholds of the plausibility rules and the valve watchdog (see the module docstring).

    Defaults for the packaged machine: the fastest joint speeds the simulated arm reaches
    at 10 V from rest are 3.1, 6.3 and 18 rad/s (boom, arm, bucket); 2 V held 0.25 s moves
    each joint by 0.08 rad or more; chamber pressures stay within 0.2 .. 20.7 MPa even when
    a cylinder is driven into its end stop at 10 V (relief 20 MPa).
    """

    max_joint_speed_rad_s: tuple[float, float, float] = gain_field(
        (5.0, 10.0, 25.0), "largest joint speed the arm can reach (boom, arm, bucket); a "
        "faster jump between two samples is implausible", "rad/s", 1e-3, 1e4)
    jump_margin_rad: float = gain_field(
        0.02, "allowance for sensor noise in the jump check", "rad", 0.0, 10.0)
    joint_limit_margin_rad: float = gain_field(
        0.05, "how far beyond the joint limits (machine_file) a position is still plausible",
        "rad", 0.0, 10.0)
    # The make-up valves hold every chamber above tank pressure (0.3 MPa) less their
    # override (0.05 MPa) and the sensor noise (0.07 MPa): a reading below 50 kPa is a
    # dead or unplugged transducer (all six at 0 Pa would otherwise drive the valves).
    pressure_min_Pa: float = gain_field(
        0.05e6, "lowest plausible chamber pressure", "Pa", -1e8, 1e8)
    pressure_max_Pa: float = gain_field(
        25.0e6, "highest plausible chamber pressure (relief plus margin)", "Pa", -1e8, 1e9)
    pressure_freeze_timeout_s: float = gain_field(
        0.0, "all six pressures bit-identical for longer than this: /cylinder_pressures is "
        "frozen (0 = off: a test bench that replays constant pressures would trip it)", "s",
        0.0, 10.0)
    check_sample_age: bool = gain_field(
        True, "fail safe when the newest /joint_states sample is older than stale_timeout by "
        "its header.stamp, or stamped more than stale_timeout ahead of this node's clock "
        "(needs the sender's clock synchronised)")
    valve_watchdog_V: float = gain_field(
        3.0, "valve watchdog: commands at least this large (V) must move the joint (0 = off)",
        "V", 0.0, 100.0)
    valve_watchdog_window_s: float = gain_field(
        0.25, "valve watchdog: how long such a command may go without progress", "s",
        0.01, 10.0)
    valve_watchdog_progress_rad: float = gain_field(
        0.01, "valve watchdog: the least progress the commanded way within the window",
        "rad", 0.0, 10.0)

    def __post_init__(self) -> None:
        validate_fields(self)
        if len(self.max_joint_speed_rad_s) != 3:
            raise ValueError(f"MonitorSettings.max_joint_speed_rad_s = "
                             f"{self.max_joint_speed_rad_s!r}: must be 3 speeds")
        if not self.pressure_min_Pa < self.pressure_max_Pa:
            raise ValueError(f"MonitorSettings.pressure_min_Pa = {self.pressure_min_Pa!r}: "
                             f"must be < pressure_max_Pa = {self.pressure_max_Pa!r}")


@dataclass
class InputStream:
    """Book-keeping of one input topic: when it last came, changed and was sampled, or why
    it was rejected. ``t`` values are node-clock times (s)."""

    topic: str
    #: what stays the same when it is frozen, for the message
    changes: str = "its values have not changed"
    rx_s: float | None = None          # the last valid message
    fresh_s: float | None = None       # the last valid message whose content changed
    stamp_s: float | None = None       # sample time (header.stamp) of that message
    error: str | None = None           # why the last message was rejected, if it was
    #: smallest receive time minus stamp of the fresh samples since :meth:`take_delay_min`
    delay_min_s: float | None = None

    def accept(self, t: float, fresh: bool = True, stamp_s: float | None = None,
               clock_started: bool = True) -> None:
        """A valid message came at ``t``; ``fresh``: its content differs from the last one.

        ``clock_started`` False: ``t`` is a simulated clock's 0 before its first /clock,
        which says nothing of the link's delay.
        """
        self.rx_s, self.error = t, None
        if fresh or self.fresh_s is None:
            self.fresh_s = t
            self.stamp_s = stamp_s
            if stamp_s is not None and clock_started:
                d = t - stamp_s
                self.delay_min_s = d if self.delay_min_s is None else min(self.delay_min_s, d)

    def take_delay_min(self) -> float | None:
        """The link's delay as the stamps tell it (s): the smallest receive time minus
        ``header.stamp`` since the last call, then forgotten. Transport cannot be faster
        than 0 s, so a negative value is the sender's clock running ahead; a value far above
        the link's known latency, its clock running behind (or a slow link)."""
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
            return f"last {self.topic} was invalid ({self.error})"
        if self.rx_s is None:
            return f"no {self.topic} received yet"
        age = t - self.rx_s
        if age > timeout_s:
            if not detail:
                return f"{self.topic} is stale"
            return (f"{self.topic} is stale: last received {age:.3f} s ago "
                    f"(stale_timeout {timeout_s:.3f} s)")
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
                return f"{self.topic} is frozen"
            old = "" if self.stamp_s is None else f", sample {t - self.stamp_s:.3f} s old"
            limit = freeze_timeout_s if freeze_timeout_s > 0.0 else timeout_s
            return (f"{self.topic} is frozen: messages come but {self.changes} for "
                    f"{unchanged:.3f} s{old} (limit {limit:.3f} s)")
        if late:
            if not detail:
                return f"{self.topic} is late"
            return (f"{self.topic} is late: its newest sample (header.stamp) is "
                    f"{t - self.stamp_s:.3f} s old (stale_timeout {timeout_s:.3f} s)")
        if ahead:
            if not detail:
                return f"{self.topic} is ahead of this node's clock"
            return (f"{self.topic} is ahead of this node's clock: its newest sample "
                    f"(header.stamp) is {self.stamp_s - t:.3f} s in the future (stale_timeout "
                    f"{timeout_s:.3f} s); are the two clocks synchronised?")
        return None


class JointStateCheck:
    """Rule 2: joint positions within the limits, no jump faster than the arm can move.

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
        self._last: tuple[float, list[float]] | None = None

    def reset(self) -> None:
        """Forget the last sample (after a clock jump: the next one starts afresh)."""
        self._last = None

    def check(self, stamp_s: float, q: FloatArray) -> bool:
        """Check a sample (finite positions ``q``, rad, sampled at ``stamp_s``, s).

        Returns
        -------
        bool
            True if it is a new sample, False if it repeats the last one's stamp (a frozen
            or re-sent sample: not fresh).

        Raises
        ------
        ImplausibleInput
            Outside the limits, or jumped from the previous sample. The sample becomes the
            reference for the next one all the same (only a plausible pair is accepted,
            so after a restart the second sample at the new pose is accepted).
        """
        q = q.tolist() if isinstance(q, np.ndarray) else [float(v) for v in q]
        lo, hi = self._lo, self._hi
        outside = [j for j, v in enumerate(q) if v < lo[j] or v > hi[j]]
        if outside:
            j = outside[0]
            m = self.settings.joint_limit_margin_rad
            raise ImplausibleInput(
                f"implausible position: {self._names[j]} = {q[j]:.6g} rad, outside its "
                f"limits [{lo[j] + m:.4f}, {hi[j] - m:.4f}] rad by more than "
                f"joint_limit_margin {m:g} rad")
        last, self._last = self._last, (stamp_s, q)
        if last is None:
            return True
        t0, q0 = last
        if stamp_s == t0:
            self._last = last
            return False
        dt = abs(stamp_s - t0)
        margin = self.settings.jump_margin_rad
        limit = [v * dt + margin for v in self._v_max]
        jump = [abs(a - b) for a, b in zip(q, q0)]
        bad = [j for j in range(len(q)) if jump[j] > limit[j]]
        if bad:
            j = max(bad, key=lambda i: jump[i] / limit[i])
            raise ImplausibleInput(
                f"implausible jump: {self._names[j]} moved {q[j] - q0[j]:+.4f} rad in "
                f"{dt:.4f} s, more than max_joint_speed {self._v_max[j]:g} rad/s x dt + "
                f"jump_margin {self.settings.jump_margin_rad:g} rad = {limit[j]:.4f} rad "
                "(sensor fault or plant restart?)")
        return True


class PressureCheck:
    """Rule 3 and the pressures' freshness: in range, and whether they changed."""

    def __init__(self, settings: MonitorSettings, names: Sequence[str] = PRESSURE_NAMES
                 ) -> None:
        self.settings = settings
        self._names = tuple(names)
        self._last: list[float] | None = None

    def reset(self) -> None:
        self._last = None

    def check(self, p: FloatArray) -> bool:
        """Check 6 finite pressures (Pa); True if they differ from the last valid ones.

        Raises
        ------
        ImplausibleInput
            A value outside [pressure_min_Pa, pressure_max_Pa].
        """
        p = p.tolist() if isinstance(p, np.ndarray) else [float(v) for v in p]
        s = self.settings
        lo, hi = s.pressure_min_Pa, s.pressure_max_Pa
        bad = [i for i, v in enumerate(p) if v < lo or v > hi]
        if bad:
            i = bad[0]
            raise ImplausibleInput(
                f"implausible pressure: {self._names[i]} = {p[i] / 1e6:.4g} MPa, outside "
                f"[{s.pressure_min_Pa / 1e6:g}, {s.pressure_max_Pa / 1e6:g}] MPa "
                "(transducer fault or offset?)")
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
                way = ("extend" if sign > 0 else "retract")
                return (f"{self._valves[j]} valve not responding (stuck valve?): "
                        f"{u[j]:+.2f} V ({way}) for {t - run.since_s:.3f} s, but "
                        f"{self._names[j]} moved only {progress:.4f} rad the commanded way "
                        f"(valve_watchdog: >= {s.valve_watchdog_V:g} V for {window:g} s needs "
                        f"{s.valve_watchdog_progress_rad:g} rad)")
        return None
