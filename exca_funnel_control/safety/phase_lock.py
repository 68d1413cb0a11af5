# SPDX-License-Identifier: Apache-2.0
r"""Keeping the control tick between two sensor samples (``trigger: samples``).

With ``trigger: samples`` each tick of the node's timer arms one step, which runs as soon
as the next joint and pressure samples are in. When a tick lands on a sample's arrival,
the sample waits behind the tick's executor wake-up (about 1 ms more latency, measured:
docs/benchmarks.md); and a bridge that is not synchronised with the node sweeps the
sample phase through the tick, so which sample a tick uses, and with it the control
period, jumps by a sample interval now and then.

:class:`TickPhaseLock` watches the delay :math:`d` from the arming tick to the sample
pair the step ran on, and the sample interval :math:`I` (from the samples' stamps). It
aims :math:`d` at :math:`I/2`, the middle between two samples: when the running mean
:math:`\bar d` leaves :math:`[I/4, 3I/4]`, the tick is moved by
:math:`\delta = \bar d - I/2`. A timer's phase can only be moved through its period
(rcl keeps the next call time when the period changes), so the move is one period of
:math:`P + \delta` and then :math:`P` again. The step runs on the same sample as without
the move (the tick stays before it), so steps follow the sample stream every
:math:`n = P/I` samples; a drifting stream is re-locked every :math:`I/4` of drift
(about every 1.25 s for a 199.8 Hz bridge at 100 Hz).

It locks only when there are at least two samples per period and the period is within
5 % of a sample interval of a whole number of them (:data:`RATIO_TOLERANCE`); otherwise
the tick grid stays as it is. Pure logic, no ROS: the node passes its clock's times.
"""
from __future__ import annotations

import math

#: how far (in sample intervals) the control period may be from a whole number of
#: sample intervals for the lock to engage
RATIO_TOLERANCE = 0.05
#: weight of the newest sample interval in its running mean
INTERVAL_SMOOTHING = 0.05
#: weight of the newest tick-to-step delay in its running mean (the node reads both
#: times after an executor wake-up of its own, 0.2-1 ms: judged one by one, that spread
#: alone would move the tick every few seconds)
DELAY_SMOOTHING = 0.2


class TickPhaseLock:
    """See the module docstring. ``period_s`` is the timer's nominal period."""

    def __init__(self, period_s: float) -> None:
        if not (math.isfinite(period_s) and period_s > 0.0):
            raise ValueError(f'period_s = {period_s!r}: must be finite and > 0')
        self.period_s = float(period_s)
        self.moves = 0                  # how often the tick was moved
        self._restore = False           # a move is in progress: undo it at the next tick
        self._hold = 0                  # ticks until a move shows in the steps' delay
        self.interval_s: float | None = None     # running mean of the sample interval
        self._last_stamp: float | None = None
        self._delay_s: float | None = None       # running mean of tick -> step

    def on_sample(self, stamp_s: float) -> None:
        """Take a fresh joint sample with this ``header.stamp`` (s) and update the interval."""
        last, self._last_stamp = self._last_stamp, stamp_s
        if last is None:
            return
        gap = stamp_s - last
        if not (0.0 < gap <= self.period_s):      # a gap, a restart or out of order
            return
        self.interval_s = (gap if self.interval_s is None else
                           self.interval_s + INTERVAL_SMOOTHING * (gap - self.interval_s))

    def locks(self) -> bool:
        """Whether the stream allows a lock (see the module docstring)."""
        i = self.interval_s
        if i is None:
            return False
        n = round(self.period_s / i)
        return n >= 2 and abs(self.period_s - n * i) <= RATIO_TOLERANCE * i

    def on_step(self, t_tick: float, t_step: float) -> float | None:
        """Record that a step armed by the tick at ``t_tick`` ran at ``t_step`` (s, node clock).

        Returns the timer period (s) to set now, or None to leave it: ``period + delta``
        (for one period; :meth:`on_tick` then gives the period back) when the delay from
        the tick to the pair has left [I/4, 3I/4].
        """
        if self._hold > 0 or not self.locks():
            return None
        i = self.interval_s
        assert i is not None
        d = t_step - t_tick
        # a delay of more than an interval means the pair came late, not the phase
        if not 0.0 <= d <= i:
            return None
        mean = (d if self._delay_s is None
                else self._delay_s + DELAY_SMOOTHING * (d - self._delay_s))
        self._delay_s = mean
        if i / 4.0 <= mean <= 3.0 * i / 4.0:
            return None
        delta = mean - i / 2.0
        self._delay_s = i / 2.0
        # the next tick still comes at the old phase (its call time is set); the one
        # after comes at the new one: the step of the next one is not judged
        self._restore = True
        self._hold = 2
        self.moves += 1
        return self.period_s + delta

    def on_tick(self) -> float | None:
        """At each tick: the period to set back after a move (once), else None."""
        self._hold = max(self._hold - 1, 0)
        if self._restore:
            self._restore = False
            return self.period_s
        return None
