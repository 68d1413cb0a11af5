# SPDX-License-Identifier: Apache-2.0
"""The plant's pacing on the wall clock (exca_plant_sim.pacing)."""

from __future__ import annotations

import pytest

from exca_plant_sim.pacing import Pacer


def test_the_simulated_time_due_runs_at_the_factor() -> None:
    pacer = Pacer(realtime_factor=4.0, period_s=0.005, max_catch_up_s=0.1, wall_anchor_s=10.0)
    sim = 0.0
    for k in range(1, 201):                      # 1 s of wall time, in 5 ms callbacks
        target, skipped = pacer.due(sim, 10.0 + 0.005 * k)
        assert skipped == 0.0
        sim = target                             # the node runs every period due
    assert sim == pytest.approx(4.0)


def test_behind_by_more_than_the_catch_up_it_runs_one_period_and_reports_the_rest() -> None:
    pacer = Pacer(realtime_factor=1.0, period_s=0.005, max_catch_up_s=0.1)
    assert pacer.due(0.0, 0.05) == (pytest.approx(0.05), 0.0)    # within the catch-up
    target, skipped = pacer.due(0.05, 0.55)                      # a 0.5 s stall
    assert target == pytest.approx(0.055)
    assert skipped == pytest.approx(0.5 - 0.005)
    # re-anchored at the stall: from there on it runs at the factor again
    assert pacer.due(0.055, 0.65) == (pytest.approx(0.15), 0.0)
