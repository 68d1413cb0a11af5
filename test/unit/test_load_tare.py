# SPDX-License-Identifier: Apache-2.0
"""The load tare of C1/C2: the held load, measured at rest, added to alpha2.

At the first step after a reset, a joint at rest takes the measured cylinder force less the
model's as its tare, clipped to the static loads of the envelope
(tuning.static_force_range: links 0.8-1.2 x, up to 100 kg in the bucket, static friction
up to 2 x the machine file's). A joint whose reference or estimate moves takes none; C3
(the paper's comparison) and ``load_tare: false`` take none. with_gains keeps it, and says
so when it drops it. In a closed loop on the `heavy` corner plant (links 1.2 x, 100 kg)
the boom no longer sags at the start: its largest error over the first 2 s falls from
2.16 deg to 0.07 deg.
"""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from exca_funnel_control.control.factory import make_controller
from exca_funnel_control.control.tuning import Envelope, static_force_range
from exca_funnel_control.evaluation.closed_loop import evaluate
from exca_funnel_control.model.types import ControllerInput, Reference
from exca_funnel_control.reference.leveling import LevelingPass

Q0 = LevelingPass().q_start
P_ROD = 2.0e6


def model_force(c) -> np.ndarray:
    """Return the force (kN) the controller's model needs to hold the arm at Q0."""
    terms = c.model.terms(list(Q0), [0.0] * 3, [P_ROD] * 6, [0.0] * 3)
    return np.array(terms.tau_ff) / (np.array(terms.J) * 1e3)


def pressures_for(c, force_kN: np.ndarray) -> np.ndarray:
    """Cap and rod pressures (Pa) that give ``force_kN``, with the rod side at P_ROD."""
    A1, A2 = np.array(c.model.A1), np.array(c.model.A2)
    p = np.empty(6)
    p[0::2] = (force_kN * 1e3 + A2 * P_ROD) / A1
    p[1::2] = P_ROD
    return p


def first_step(c, force_kN: np.ndarray, qd_r: np.ndarray = np.zeros(3)):
    meas = ControllerInput(q=Q0.copy(), pressures=pressures_for(c, force_kN))
    ref = Reference(q=Q0.copy(), qd=qd_r, qdd=np.zeros(3), qddd=np.zeros(3))
    return c.step(0.0, 0.01, meas, ref)


def test_the_envelopes_static_loads_bracket_the_models() -> None:
    c = make_controller('C1')
    lo, hi = static_force_range(c.model.machine, c.model.rigid, Q0)
    F = model_force(c)
    assert np.all(lo < F) and np.all(F < hi)
    light = static_force_range(c.model.machine, c.model.rigid, Q0,
                               Envelope(mass_scale_min=1.0, mass_scale_max=1.0,
                                        payload_max_kg=0.0, coulomb_scale_max=0.0))
    assert light[0] == pytest.approx(F, rel=1e-9) and light[1] == pytest.approx(F, rel=1e-9)
    assert c.model.rigid.payload_kg == 0.0            # put back after the computation


def test_a_held_load_within_the_envelope_is_tared_and_alpha2_starts_at_it() -> None:
    c = make_controller('C1')
    F = model_force(c)
    held = 1.3 * F
    out = first_step(c, held)
    assert out.signals['load_tare_kN'] == pytest.approx(held - F, rel=1e-6)
    assert c.load_tare_kN == pytest.approx(tuple(held - F), rel=1e-6)
    assert out.signals['alpha2'] == pytest.approx(held, abs=0.05)
    # it is kept, not taken again, until a reset
    first_step(c, F)
    assert c.load_tare_kN == pytest.approx(tuple(held - F), rel=1e-6)
    c.reset()
    assert c.load_tare_kN == (0.0, 0.0, 0.0)
    first_step(c, F)
    assert c.load_tare_kN == pytest.approx((0.0, 0.0, 0.0), abs=1e-6)


def test_a_load_outside_the_envelope_is_clipped_to_it() -> None:
    # the boom's force gone (its bucket resting on the ground): the tare is the envelope's
    # lightest machine, not minus the whole weight
    c = make_controller('C1')
    F = model_force(c)
    lo, _ = static_force_range(c.model.machine, c.model.rigid, Q0)
    out = first_step(c, np.array([0.0, F[1], F[2]]))
    tare = out.signals['load_tare_kN']
    assert tare[0] == pytest.approx(lo[0] - F[0], rel=1e-6)
    assert -0.4 * F[0] < tare[0] < 0.0


def test_a_moving_joint_c3_and_the_switch_take_none() -> None:
    F = model_force(make_controller('C1'))
    out = first_step(make_controller('C1'), 1.3 * F, qd_r=np.array([0.1, 0.0, 0.0]))
    assert out.signals['load_tare_kN'][0] == 0.0 and out.signals['load_tare_kN'][1] != 0.0
    for kind, overrides in (('C3', {}), ('C1', {'load_tare': False}),
                            ('C1', {'nn_mode': 'full'})):
        out = first_step(make_controller(kind, gains_overrides=overrides), 1.3 * F)
        assert list(out.signals['load_tare_kN']) == [0.0, 0.0, 0.0], (kind, overrides)


def test_a_gains_change_keeps_the_tare_and_says_when_it_drops_it() -> None:
    c = make_controller('C1')
    F = model_force(c)
    first_step(c, 1.3 * F)
    kept, reset = c.with_gains(dataclasses.replace(c.gains, k3=(2000.0, 2000.0, 2000.0)), 1.0)
    assert kept.load_tare_kN == c.load_tare_kN and reset == []
    dropped, reset = c.with_gains(dataclasses.replace(c.gains, load_tare=False), 1.0)
    assert dropped.load_tare_kN == (0.0, 0.0, 0.0)
    assert any('load tare' in r for r in reset)


def test_in_a_closed_loop_the_heavy_boom_does_not_sag_at_the_start() -> None:
    err = {}
    for tare in (True, False):
        _, tr = evaluate('C1', 'nominal', 0, 2.0, plant='heavy',
                         gains_overrides={'load_tare': tare})
        err[tare] = np.degrees(np.abs(tr.array('q') - tr.array('q_ref'))[:, 0].max())
    assert err[True] < 0.3 * err[False], err
