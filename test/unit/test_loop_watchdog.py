# SPDX-License-Identifier: Apache-2.0
"""The control loop's rules (safety/loop_watchdog.py, pure).

The watchdog's verdicts and the late-tick rule, as tables; no rclpy (the module imports none).
"""
from __future__ import annotations

import pytest

from exca_funnel_control.safety.loop_watchdog import LoopVerdict, LoopWatch, SIM_CLOCK_SILENCE_S

PERIOD, STALE = 0.01, 0.05          # s: 100 Hz, the shipped stale_timeout


@pytest.mark.parametrize(('silent_s', 'faulted', 'verdict'), [
    (0.015, False, LoopVerdict()),                                 # within two periods
    (0.025, False, LoopVerdict(silent='control loop not running: no tick for 25 ms '
                               '(period 10 ms)')),
    (0.06, False, LoopVerdict(
        silent='control loop not running: no tick for 60 ms (period 10 ms)',
        stalled='control loop stalled: no tick for 60 ms (stale_timeout 50 ms)')),
    (0.06, True, LoopVerdict(silent='control loop not running: no tick for 60 ms '
                             '(period 10 ms)')),                  # latched already
])
def test_the_watchdog_on_the_system_clock(silent_s: float, faulted: bool,
                                          verdict: LoopVerdict) -> None:
    assert LoopWatch(PERIOD, STALE, sim_time=False).judge_silence(silent_s, faulted) == verdict


def test_the_silence_is_reported_once_and_cleared_by_the_next_tick() -> None:
    w = LoopWatch(PERIOD, STALE, sim_time=False)
    assert w.judge_silence(0.03, False).silent is not None
    assert w.judge_silence(0.04, False) == LoopVerdict()
    assert w.resumed() and not w.resumed()
    assert w.judge_silence(0.03, False).silent is not None


def test_under_sim_time_a_silent_clock_is_an_error_and_never_a_fault() -> None:
    w = LoopWatch(PERIOD, STALE, sim_time=True)
    assert w.judge_silence(SIM_CLOCK_SILENCE_S - 0.01, False) == LoopVerdict()
    assert w.judge_silence(SIM_CLOCK_SILENCE_S + 0.2, False) == LoopVerdict(
        silent='control loop not running: no tick for 1.2 s of wall time (no /clock?)')
    assert w.judge_silence(30.0, False) == LoopVerdict()


@pytest.mark.parametrize(('t_last', 't', 'late'), [
    (None, 100.0, None),                        # the first tick
    (100.0, 100.059, None),                     # within one period + stale_timeout
    (100.0, 100.0601, 'control loop late: 60 ms since the last tick (period 10 ms, '
                      'stale_timeout 50 ms); no catch-up command'),
])
def test_the_late_tick_rule(t_last: float | None, t: float, late: str | None) -> None:
    assert LoopWatch(PERIOD, STALE, sim_time=False).late(t_last, t) == late
