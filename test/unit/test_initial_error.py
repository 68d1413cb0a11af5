# SPDX-License-Identifier: Apache-2.0
"""The funnel's transient: C1 started 2 deg off its reference (scenarios/initial_error.yaml).

The paper's claim for the time-varying funnel: an initial error inside F(0) stays inside
the shrinking F(t) and is driven down with it. The scenario starts the plant 0.035 rad
off the reference's start on every joint; the reference dwells for its first second.
"""

from __future__ import annotations

import numpy as np
import pytest

from exca_funnel_control.evaluation.closed_loop import evaluate
from exca_plant_sim.files import load_scenario
from exca_plant_sim.scenario import Scenario


def test_c1_started_off_its_reference_stays_inside_the_shrinking_funnel() -> None:
    record, trace = evaluate('C1', 'initial_error', seed=0, duration_s=1.5)
    t = trace.array('t')
    e = np.abs(trace.array('q') - trace.array('q_ref'))
    bound = trace.array('F1_C1')
    np.testing.assert_allclose(e[0], 0.035, atol=2e-3)          # starts 2 deg off
    assert record['funnel_breaches'] == 0
    assert np.all(e < bound)                                     # inside F(t) at every step
    assert bound[-1].max() < 0.5 * bound[0].min()                # and F(t) did shrink
    at_1s = e[np.searchsorted(t, 1.0)]
    # the error went down with it: at 1 s (0.08, 0.53, 0.76) deg of the 2 deg start
    assert np.all(at_1s < 0.45 * e[0]), np.degrees(at_1s)


def test_the_initial_offset_is_checked_and_reaches_the_plant() -> None:
    assert load_scenario('scenarios/initial_error.yaml').initial_offset_rad == \
        pytest.approx((0.035, -0.035, 0.035))
    with pytest.raises(ValueError, match='initial_offset_rad'):
        Scenario.from_dict({'initial_offset_rad': [0.5, 0.0, 0.0]})
    with pytest.raises(ValueError, match='initial_offset_rad'):
        Scenario.from_dict({'initial_offset_rad': [0.0, 0.0]})
    _, trace = evaluate('PID', 'nominal', seed=0, duration_s=0.05, noise=False)
    assert np.abs(trace.array('q')[0] - trace.array('q_ref')[0]).max() < 1e-3
