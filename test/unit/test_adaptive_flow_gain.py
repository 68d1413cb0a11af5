# SPDX-License-Identifier: Apache-2.0
"""The adaptive flow gain of C1/C2 (control.backstepping.adapt_flow_gain): its law and its use.

The law, one step at a time: the gain of the opening's direction rises while a joint runs
ahead of its reference along the reference's speed and falls while it lags; it only leaks
towards 1 while the opening drives the cylinder against the reference, while the valve is
saturated, and in the direction not driven; its rate grows with the opening up to the
adaptive deadband's window, and it stays within [flow_gain_min, flow_gain_max]. The
command is the law's H3 u over the gain. In a closed loop (10 s, nominal scenario) the
bucket's retract gain moves towards the plant's edges: down on `weak_valve` (0.75 x
edges; 0.87 over the second half), up on `strong_valve` (1.25 x; 1.07), and the bucket's
largest error falls (1.74 -> 1.44 and 1.82 -> 1.24 deg).
"""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from exca_funnel_control.control.backstepping import adapt_flow_gain, BacksteppingGains
from exca_funnel_control.control.factory import make_controller
from exca_funnel_control.evaluation.closed_loop import evaluate
from exca_funnel_control.model.types import ControllerInput, Reference

G = BacksteppingGains()
DT = 0.01
FREE = [True, True, True]
#: moment arms (m/rad) of the three joints' signs: the arm's cylinder extends as q falls
J = [0.3, -0.25, 0.1]


def one(f: list[float], z2: float, qd_r: float, v: float, free: list[bool] = FREE,
        g: BacksteppingGains = G) -> list[float]:
    """One step for every joint with the same z2, reference speed and opening v x sign(J)."""
    return adapt_flow_gain(list(f), [z2] * 3, [qd_r] * 3, [v * np.sign(j) for j in J], J,
                           free, DT, g)


def driven(f: list[float], down: bool = False) -> tuple[list[float], list[float]]:
    """Return the gains of the directions the openings of :func:`one` drive, and the others.

    An opening v sign(J) moves joint j up: it extends a cylinder with J > 0 and retracts
    the arm's (J < 0); moving down (``down``), the other way round.
    """
    ext = [(j > 0) != down for j in J]
    return ([f[2 * i + (0 if e else 1)] for i, e in enumerate(ext)],
            [f[2 * i + (1 if e else 0)] for i, e in enumerate(ext)])


def test_a_joint_that_runs_ahead_raises_the_gain_of_its_direction_and_one_that_lags_lowers_it(
        ) -> None:
    ones = [1.0] * 6
    on, other = driven(one(ones, z2=0.2, qd_r=0.5, v=1.0))   # faster than wanted, moving up
    assert on == pytest.approx([1.0 + DT * 5.0 * 0.5 / r * 0.2 for r in G.nn_speed_range],
                               rel=1e-12)
    assert other == [1.0] * 3                             # the other direction only leaks
    assert all(x < 1.0 for x in driven(one(ones, z2=-0.2, qd_r=0.5, v=1.0))[0])
    # moving down with the opening the other way: that direction's gain, the same signs
    on_down, other_down = driven(one(ones, z2=-0.2, qd_r=-0.5, v=-1.0), down=True)
    assert all(x > 1.0 for x in on_down) and other_down == [1.0] * 3
    # the rate grows with the opening up to the deadband's window (0.5 V)
    small = driven(one(ones, z2=0.2, qd_r=0.5, v=0.1))[0]
    assert [s - 1.0 for s in small] == pytest.approx([(x - 1.0) * 0.1 / 0.5 for x in on],
                                                     rel=1e-12)


def test_against_the_reference_saturated_or_undriven_it_only_leaks_towards_one() -> None:
    f = [1.3, 0.8] * 3
    leak = [x - DT * G.flow_adapt_leak * (x - 1.0) for x in f]
    for out in (one(f, z2=0.5, qd_r=-0.5, v=1.0),          # opening against the reference
                one(f, z2=0.5, qd_r=0.0, v=1.0),           # the reference at rest
                one(f, z2=0.5, qd_r=0.5, v=1.0, free=[False] * 3)):   # saturated valves
        assert out == pytest.approx(leak, rel=1e-12)


def test_it_stays_within_its_bounds() -> None:
    g = dataclasses.replace(G, flow_adapt_rate=(1e3, 1e3, 1e3))
    assert driven(one([1.59] * 6, z2=1.0, qd_r=1.0, v=1.0, g=g))[0] == [G.flow_gain_max] * 3
    assert driven(one([0.61] * 6, z2=-1.0, qd_r=1.0, v=1.0, g=g))[0] == [G.flow_gain_min] * 3


def test_the_command_is_divided_by_the_gain_of_its_direction() -> None:
    ref = Reference(q=np.array([0.1, -0.6, -0.8]), qd=np.zeros(3), qdd=np.zeros(3),
                    qddd=np.zeros(3))
    meas = ControllerInput(q=np.array([0.098, -0.598, -0.802]),
                           pressures=np.array([6e6, 3e6, 4e6, 5e6, 3e6, 3e6]))
    raw = []
    for gains in (1.0, 1.25):
        c = make_controller('C1', gains_overrides={'load_tare': False})
        c._flow = [gains] * 6
        raw.append(c.step(0.0, 0.01, meas, ref).signals['u_raw'])
    assert np.all(np.abs(raw[0]) > 1e-3)
    assert raw[1] == pytest.approx(raw[0] / 1.25, rel=1e-9)


@pytest.mark.parametrize('plant, low, high', [('weak_valve', 0.6, 0.97),
                                              ('strong_valve', 1.03, 1.6)])
def test_in_a_closed_loop_it_moves_towards_the_plants_edges(plant: str, low: float,
                                                             high: float) -> None:
    _, on = evaluate('C1', 'nominal', 0, 10.0, plant=plant)
    _, off = evaluate('C1', 'nominal', 0, 10.0, plant=plant,
                      gains_overrides={'flow_adapt_rate': (0.0, 0.0, 0.0)})
    retract = on.array('flow_gain_retract')
    assert np.all(retract[0] == 1.0)
    late = retract[len(retract) // 2:, 2].mean()      # the bucket, second half of the run
    assert low < late < high, late
    assert np.all(off.array('flow_gain_retract') == 1.0)
    err_on, err_off = (np.abs(tr.array('q') - tr.array('q_ref')).max(axis=0) for tr in (on, off))
    assert err_on[2] < 0.9 * err_off[2], (err_on, err_off)
