# SPDX-License-Identifier: Apache-2.0
"""The adaptive deadband of C1/C2 (control.backstepping.adapt_deadband): its law and its use.

The law, one step at a time: it rises while a joint lags its reference in the
reference's direction, falls while it runs ahead, only leaks towards the configured
deadband when the reference is at rest, when the law's opening is past the window or
when the valve is saturated, and stays within [0, deadband_adapt_max_V]. In a closed
loop it moves towards the plant's deadband from the machine file's 0.1 V: up on the
`deadband` corner plant (0.3 V; within 10 s it takes up a third to four fifths of the
difference, the leak pulling back between strokes), and it stays near 0.1 V on the
controller's own model.
"""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from exca_funnel_control.control.backstepping import (
    adapt_deadband,
    BacksteppingGains,
    deadband_widths,
)
from exca_funnel_control.evaluation.closed_loop import evaluate

G = BacksteppingGains()
D0 = (0.1, 0.1, 0.1)
DT = 0.01
FREE = [True, True, True]


def one(d: list[float], z2: float, qd_r: float, v: float = 0.1,
        free: list[bool] = FREE, g: BacksteppingGains = G) -> list[float]:
    return adapt_deadband(list(d), D0, [z2] * 3, [qd_r] * 3, [v] * 3, free, DT, g)


def test_a_joint_that_lags_its_reference_raises_the_deadband_and_one_ahead_lowers_it() -> None:
    # moving up (qd_r > 0) and slower than wanted (z2 < 0): more overlap than compensated
    assert all(x > 0.1 for x in one(list(D0), z2=-0.2, qd_r=0.1))
    assert all(x < 0.1 for x in one(list(D0), z2=+0.2, qd_r=0.1))
    # moving down, the signs turn with the reference's direction
    assert all(x > 0.1 for x in one(list(D0), z2=+0.2, qd_r=-0.1))
    # the rate: r w tanh(qd/v_w) (-z2), here 6 x 0.8 x tanh(5) x 0.2 V/s over 10 ms
    want = 0.1 + DT * 6.0 * (1.0 - 0.1 / 0.5) * np.tanh(0.1 / 0.02) * 0.2
    assert one(list(D0), z2=-0.2, qd_r=0.1)[0] == pytest.approx(want, rel=1e-12)


def test_at_rest_past_the_window_or_saturated_it_only_leaks_towards_the_configured() -> None:
    d = [0.3, 0.3, 0.3]
    leak = 0.3 - DT * G.deadband_adapt_leak * (0.3 - 0.1)
    for out in (one(d, z2=-0.5, qd_r=0.0),                  # the reference at rest
                one(d, z2=-0.5, qd_r=0.1, v=0.6),           # the opening past the window
                one(d, z2=-0.5, qd_r=0.1, free=[False] * 3)):   # a saturated valve
        assert out == pytest.approx([leak] * 3, rel=1e-12)


def test_it_stays_a_deadband_of_the_envelope() -> None:
    g = dataclasses.replace(G, deadband_adapt_rate=(1e3, 1e3, 1e3))
    assert one([0.34] * 3, z2=-1.0, qd_r=0.1, g=g) == [G.deadband_adapt_max_V] * 3
    assert one([0.001] * 3, z2=+1.0, qd_r=0.1, g=g) == [0.0] * 3


def test_the_inverse_is_smooth_over_what_the_adaptation_moved() -> None:
    assert deadband_widths([0.1, 0.25, 0.0], D0, 0.05) == pytest.approx([0.05, 0.15, 0.1])


# second-half means: deadband (0.18, 0.15, 0.25) V, nominal (0.11, 0.12, 0.10) V
@pytest.mark.parametrize('plant, low, high', [('deadband', 0.13, 0.35), ('nominal', 0.05, 0.15)])
def test_in_a_closed_loop_it_moves_towards_the_plants_deadband(plant: str, low: float,
                                                                high: float) -> None:
    # `deadband`: 0.3 V on every valve, the controller told 0.1 V; `nominal`: 0.1 V, told so
    _, tr = evaluate('C1', 'nominal', 0, 10.0, plant=plant)
    d = tr.array('deadband_V')
    assert d[0] == pytest.approx([0.1, 0.1, 0.1])
    late = d[len(d) // 2:].mean(axis=0)      # the second half of the run
    assert np.all((late > low) & (late < high)), late
    off = evaluate('C1', 'nominal', 0, 10.0, plant=plant,
                   gains_overrides={'deadband_adapt_rate': (0.0, 0.0, 0.0)})[1]
    assert np.all(off.array('deadband_V') == 0.1)
