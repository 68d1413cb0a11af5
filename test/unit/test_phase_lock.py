# SPDX-License-Identifier: Apache-2.0
"""The tick's phase lock of ``trigger: samples`` (exca_funnel_control.safety.phase_lock).

A model of the node's timer as rcl runs it (the next call time moves by the period in
force when the timer is called) against a sample stream, without ROS: the step runs on
the first sample pair that arrives after each tick.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from exca_funnel_control.safety.phase_lock import TickPhaseLock

PERIOD = 0.01          # s, rate_hz 100
TRANSPORT = 0.4e-3     # s, stamp to the pair's arrival at the node


def run(rate_hz: float, ticks: int = 3000, lock: bool = True, phase: float = 0.0013,
        noise_s: float = 0.0) -> tuple[TickPhaseLock, np.ndarray, np.ndarray]:
    """Delays tick -> step (s) and the steps' times, over ``ticks`` ticks.

    ``noise_s``: the spread of the node's own delays (executor wake-ups) on both times it reads.
    """
    rng = np.random.default_rng(1)
    pl = TickPhaseLock(PERIOD)
    interval = 1.0 / rate_hz
    period, next_call = PERIOD, 0.0
    k_sample = 0
    delays, steps = [], []
    for _ in range(ticks):
        t_tick = next_call
        next_call += period                          # rcl_timer_call, before the callback
        restore = pl.on_tick() if lock else None
        if restore is not None:
            period = restore
        # the samples up to the first one arriving after the tick (their stamps feed the
        # interval estimate as the joint callback does)
        while True:
            stamp = phase + k_sample * interval
            k_sample += 1
            pl.on_sample(stamp)
            if stamp + TRANSPORT > t_tick:
                break
        t_step = stamp + TRANSPORT
        delays.append(t_step - t_tick)
        steps.append(t_step)
        seen_tick, seen_step = t_tick + noise_s * rng.random(), t_step + noise_s * rng.random()
        new = pl.on_step(seen_tick, seen_step) if lock else None
        if new is not None:
            period = new
    return pl, np.array(delays), np.array(steps)


@pytest.mark.parametrize('rate_hz', [199.8, 200.0, 200.3, 300.0, 400.0])
def test_the_tick_stays_between_two_samples_and_the_steps_follow_the_stream(
        rate_hz: float) -> None:
    pl, delays, steps = run(rate_hz)
    interval = 1.0 / rate_hz
    n = round(PERIOD / interval)
    settled = slice(20, None)
    # the tick keeps off the samples: at least a fifth of an interval from each side
    drift_per_tick = abs(PERIOD - n * interval)
    assert delays[settled].min() >= 0.2 * interval
    assert delays[settled].max() <= 0.8 * interval
    # every step n samples after the last: the period is the stream's, no jumps
    np.testing.assert_allclose(np.diff(steps[settled]), n * interval, rtol=0, atol=1e-9)
    expected_moves = len(delays) * drift_per_tick / (interval / 4.0)
    assert pl.moves <= expected_moves + 2


def test_the_node_s_own_delays_do_not_make_the_lock_hunt() -> None:
    """Executor wake-ups of up to 1 ms on the times the node reads.

    The tick still keeps off the samples, and it moves about as often as the drift needs, not at
    every step.
    """
    pl, delays, steps = run(199.8, noise_s=1e-3)
    interval = 1.0 / 199.8
    assert delays[20:].min() >= 0.1 * interval and delays[20:].max() <= 0.9 * interval
    np.testing.assert_allclose(np.diff(steps[20:]), 2 * interval, rtol=0, atol=1e-9)
    assert pl.moves <= 3000 * abs(PERIOD - 2 * interval) / (interval / 4.0) * 2 + 5


def test_without_the_lock_the_sweep_lands_the_tick_on_the_samples() -> None:
    """What the lock is for: unlocked, the delay sweeps through the whole interval.

    And the step period jumps by a sample interval each time it wraps.
    """
    _, delays, steps = run(199.8, lock=False)
    interval = 1.0 / 199.8
    assert delays.min() < 0.05 * interval and delays.max() > 0.95 * interval
    assert np.abs(np.diff(steps) - PERIOD).max() > 0.9 * interval


@pytest.mark.parametrize('rate_hz', [100.0, 150.0, 66.0, 210.0])
def test_no_lock_unless_the_period_is_a_whole_number_of_samples(rate_hz: float) -> None:
    pl, _, _ = run(rate_hz, ticks=500)
    assert not pl.locks() and pl.moves == 0


def test_gaps_and_restarts_do_not_enter_the_interval() -> None:
    pl = TickPhaseLock(PERIOD)
    for k in range(50):
        pl.on_sample(k * 0.005)
    pl.on_sample(10.0)               # a 9.75 s gap
    pl.on_sample(3.0)                # out of order (a restarted sender)
    pl.on_sample(3.005)
    assert pl.interval_s == pytest.approx(0.005, rel=1e-9)
    assert not TickPhaseLock(PERIOD).locks()            # no samples yet: no lock


def test_a_late_pair_is_not_taken_for_a_phase_error() -> None:
    pl = TickPhaseLock(PERIOD)
    for k in range(50):
        pl.on_sample(k * 0.005)
    assert pl.locks()
    assert pl.on_step(1.0, 1.0 + 0.009) is None         # 1.8 intervals late: a stall
    assert pl.on_step(1.0, 1.0 + 0.0045) == pytest.approx(PERIOD + 0.002)
    assert pl.on_tick() == PERIOD                       # the move's period given back
    assert pl.on_step(1.01, 1.01 + 0.0045) is None      # this tick still had the old phase
    assert pl.on_tick() is None
    # judged again, on the running mean: a delay that stays at 4.5 ms moves the tick
    # again after a few steps, not at the first
    moved = []
    for k in range(8):
        moved.append(pl.on_step(1.02 + 0.01 * k, 1.02 + 0.01 * k + 0.0045) is not None)
        pl.on_tick()
    assert not moved[0] and True in moved[:6]


def test_period_must_be_positive() -> None:
    for bad in (0.0, -0.01, math.nan):
        with pytest.raises(ValueError, match='period_s'):
            TickPhaseLock(bad)
