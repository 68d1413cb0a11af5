# SPDX-License-Identifier: Apache-2.0
"""The control loop's own rules: the loop watchdog and the late-tick rule.

:class:`LoopWatch` is the judgement (pure: times come in); :class:`WatchdogThread` the
thread that asks it every period, so a loop that does not run is seen from outside it.

- No tick for :data:`WATCHDOG_PERIODS` periods: ERROR on /diagnostics (never OK while the
  loop does not run); for ``stale_timeout``: a latched fault (0 V, from that thread).
- Under use_sim_time the loop follows /clock, which a paused or slow simulation holds:
  ERROR after :data:`SIM_CLOCK_SILENCE_S` of wall time without a tick, cleared when /clock
  moves again (the plant stands still too: not a latched fault).
- A tick more than ``stale_timeout`` after the previous one (the process was stopped or
  starved): a latched fault, before anything is commanded, so the stall's end gives no
  catch-up command.
"""
from __future__ import annotations

from collections.abc import Callable
import dataclasses
import threading
import time

#: no tick for this many periods is ERROR on /diagnostics
WATCHDOG_PERIODS = 2
#: wall time (s) without a tick under use_sim_time before the ERROR. One second: the
#: status period, so a test or a simulation stepping slower than real time by less than
#: that does not flicker.
SIM_CLOCK_SILENCE_S = 1.0


@dataclasses.dataclass(frozen=True)
class LoopVerdict:
    """``silent``: the ERROR to report now (once per silence).

    ``stalled``: the fault to latch (None: none).
    """

    silent: str | None = None
    stalled: str | None = None


class LoopWatch:
    """The loop's judgement; ``period_s`` and ``stale_timeout_s`` in s."""

    def __init__(self, period_s: float, stale_timeout_s: float, sim_time: bool) -> None:
        self.period_s = period_s
        self.stale_timeout_s = stale_timeout_s
        self.sim_time = sim_time
        #: the watchdog's ERROR is out (the next tick says the state again)
        self.silent = False

    def judge_silence(self, silent_s: float, faulted: bool) -> LoopVerdict:
        """Return the watchdog's verdict after ``silent_s`` of wall time without a tick."""
        if self.sim_time:
            if silent_s > SIM_CLOCK_SILENCE_S and not self.silent:
                self.silent = True
                return LoopVerdict(silent=f'control loop not running: no tick for '
                                   f'{silent_s:.1f} s of wall time (no /clock?)')
            return LoopVerdict()
        silent = stalled = None
        if silent_s > WATCHDOG_PERIODS * self.period_s and not self.silent:
            self.silent = True
            silent = (f'control loop not running: no tick for {silent_s * 1e3:.0f} ms '
                      f'(period {self.period_s * 1e3:g} ms)')
        if silent_s > self.stale_timeout_s and not faulted:
            stalled = (f'control loop stalled: no tick for {silent_s * 1e3:.0f} ms '
                       f'(stale_timeout {self.stale_timeout_s * 1e3:g} ms)')
        return LoopVerdict(silent, stalled)

    def resumed(self) -> bool:
        """Record a tick: True if it ends a silence the watchdog reported."""
        was, self.silent = self.silent, False
        return was

    def late(self, t_last: float | None, t: float) -> str | None:
        """Apply the late-tick rule.

        The fault if the tick at ``t`` (s, node clock) comes more than one period plus
        ``stale_timeout`` after the one at ``t_last``, else None.
        """
        if t_last is None or t - t_last <= self.period_s + self.stale_timeout_s:
            return None
        return (f'control loop late: {(t - t_last) * 1e3:.0f} ms since the last tick '
                f'(period {self.period_s * 1e3:g} ms, stale_timeout '
                f'{self.stale_timeout_s * 1e3:g} ms); no catch-up command')


class WatchdogThread:
    """Calls ``check(time.monotonic())`` every ``period_s`` in a daemon thread.

    An exception goes to ``on_error`` (which returns False to end the thread).
    """

    def __init__(self, period_s: float, check: Callable[[float], None],
                 on_error: Callable[[Exception], bool], name: str) -> None:
        self._period_s = period_s
        self._check = check
        self._on_error = on_error
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True, name=name)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.wait(self._period_s):
            try:
                self._check(time.monotonic())
            except Exception as exc:  # noqa: BLE001 - the watchdog must keep watching
                if not self._on_error(exc):
                    return

    def stop(self) -> None:
        self._stop.set()
        if self._thread.is_alive() and threading.current_thread() is not self._thread:
            self._thread.join(1.0)
