# SPDX-License-Identifier: Apache-2.0
"""Every non-default branch of ``BacksteppingGains`` runs in a closed loop and tracks.

C1 on the default evaluation plant (``sandbag``, seed 0, 4 s: the first stroke and the
payload), one gain switched at a time. Each run must stay in C1's funnel with its
tracking error bounded, and its commands must differ from the default's (the branch was
taken). The bounds are about 1.5 times what the run gives (its figure in the comment),
so a branch that stops tracking fails while rounding does not.
"""
from __future__ import annotations

from functools import cache
from typing import Any

import numpy as np
import pytest

from exca_funnel_control.evaluation.closed_loop import evaluate, Trace

DURATION_S = 4.0


@cache
def run(overrides: tuple[tuple[str, Any], ...] = ()) -> Trace:
    return evaluate('C1', 'sandbag', 0, DURATION_S, gains_overrides=dict(overrides) or None)[1]


#: (gain, value, largest |q - q_ref| of any joint in deg, largest |e1| / F1)
BRANCHES = [
    # the paper's design: the networks learn all of G2 and G3 (run: 2.35 deg, 0.51)
    ('nn_mode', 'full', 3.9, 0.85),
    # command filter for alpha2' (run: 0.74 deg, 0.18)
    ('alpha2_dot', 'filter', 1.15, 0.27),
    # the observer driven by the model's acceleration (run: 0.84 deg, 0.20)
    ('observer_input', 'model', 1.25, 0.29),
    # coupled feedback through M (run: 0.79 deg, 0.19)
    ('decentralized', False, 1.4, 0.33),
    # constant k_j (run: 0.81 deg, 0.20)
    ('schedule_gains', False, 1.3, 0.3),
    # frozen networks and deadband (run: 2.01 deg, 0.59)
    ('adapt', False, 3.5, 0.95),
    # no deadband in the command (run: 1.54 deg, 0.35)
    ('deadband_compensation', False, 2.25, 0.5),
    # the configured deadband only, not adapted (run: 1.10 deg, 0.26)
    ('deadband_adapt_rate', (0.0, 0.0, 0.0), 1.55, 0.37),
    # H3 with the machine file's rod edge ratio 0.5 (run: 0.51 deg, 0.13)
    ('h3_rod_edge_ratio', 0.0, 0.8, 0.21),
    # the machine file's flow gain, not adapted (run: 0.80 deg, 0.19)
    ('flow_adapt_rate', (0.0, 0.0, 0.0), 1.2, 0.29),
    # no load tare: the paper's untared start (run: 0.68 deg, 0.17)
    ('load_tare', False, 1.0, 0.26),
]


@pytest.mark.parametrize('gain, value, err_max_deg, e_over_F_max', BRANCHES,
                         ids=[f'{g}={v}' for g, v, _, _ in BRANCHES])
def test_a_non_default_gain_branch_tracks_in_its_funnel(gain: str, value: object,
                                                        err_max_deg: float,
                                                        e_over_F_max: float) -> None:
    tr = run(((gain, value),))
    err_deg = np.degrees(np.abs(tr.array('q') - tr.array('q_ref')))
    e_over_F = np.abs(tr.array('e1')) / tr.array('F1_C1')
    u = tr.array('u')
    assert tr.breaches == 0, tr.first_breach
    assert np.all(np.isfinite(u)) and np.max(np.abs(u)) < 3.0      # V, of +-10
    assert np.max(err_deg) < err_max_deg
    assert np.max(e_over_F) < e_over_F_max
    # the branch was taken: its commands are not the default's
    assert np.max(np.abs(u - run().array('u'))) > 0.02
