# SPDX-License-Identifier: Apache-2.0
"""The gain rule (control/tuning.py): frequencies, loop delay, and the k1, k2 they set."""
from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from exca_funnel_control.control.backstepping import BacksteppingGains
from exca_funnel_control.control.factory import (
    COMMISSIONED_ENVELOPE,
    default_gains,
    make_controller,
)
from exca_funnel_control.control.tuning import (
    CASCADE_FRACTION,
    Envelope,
    hydraulic_frequencies,
    loop_delay,
    overrun_joints,
    POSITION_LOOP_FRACTION,
    position_loop_gains,
    SPEED_LOOP_DELAY_PHASE,
    speed_loop_gains,
    work_poses,
)
from exca_funnel_control.model.dynamics import RigidBodyModel
from exca_funnel_control.model.kinematics import CylinderKinematics
from exca_funnel_control.model.params import load_machine


@pytest.fixture(scope='module')
def machine():
    return load_machine()


@pytest.fixture(scope='module')
def rigid():
    return RigidBodyModel()


def test_the_frequency_is_the_oil_spring_over_the_joint_inertia(machine, rigid) -> None:
    """At one pose, by hand: w^2 = beta J^2 (A1^2/V1 + A2^2/V2) / M_jj."""
    q = work_poses()[50]
    kin = CylinderKinematics(machine)
    c = machine.cylinders
    y, J = kin.strokes(q), kin.moment_arms(q)
    M = rigid.mass_matrix(q)
    env = Envelope(beta_scale_min=1.0, mass_scale_max=1.0, payload_max_kg=0.0, cavitation=False)
    got = hydraulic_frequencies(machine, rigid, q[None, :], env)
    for j in range(3):
        V1 = c.dead_volume_m3[j] + c.area_cap_m2[j] * y[j]
        V2 = c.dead_volume_m3[j] + c.area_rod_m2[j] * (kin.stroke_max_m[j] - y[j])
        k = machine.hydraulics.beta_e_Pa * (c.area_cap_m2[j] ** 2 / V1
                                            + c.area_rod_m2[j] ** 2 / V2)
        assert got[j] == pytest.approx(math.sqrt(k * J[j] ** 2 / M[j, j]), rel=1e-12)


def test_softer_oil_heavier_links_and_a_payload_lower_it(machine, rigid) -> None:
    poses = work_poses(41)
    base = Envelope(beta_scale_min=1.0, mass_scale_max=1.0, payload_max_kg=0.0, cavitation=False)
    w0 = hydraulic_frequencies(machine, rigid, poses, base)
    soft = hydraulic_frequencies(machine, rigid, poses,
                                 dataclasses.replace(base, beta_scale_min=0.6))
    np.testing.assert_allclose(soft, w0 * math.sqrt(0.6), rtol=1e-12)
    heavy = hydraulic_frequencies(machine, rigid, poses,
                                  dataclasses.replace(base, mass_scale_max=1.2))
    np.testing.assert_allclose(heavy, w0 / math.sqrt(1.2), rtol=1e-12)
    loaded = hydraulic_frequencies(machine, rigid, poses,
                                   dataclasses.replace(base, payload_max_kg=100.0))
    assert np.all(loaded < w0)
    # the payload is put back
    assert rigid.gravity(poses[0]) == pytest.approx(RigidBodyModel().gravity(poses[0]))


def test_only_the_arm_overruns_an_extension_on_the_leveling_pass(machine, rigid) -> None:
    """The arm's weight pulls its rod out as it crowds in; the boom's always opposes it."""
    assert overrun_joints(machine, rigid, work_poses()) == [False, True, False]


def test_cavitation_drops_the_arms_cap_term(machine, rigid) -> None:
    poses = work_poses(41)
    full = hydraulic_frequencies(machine, rigid, poses, Envelope(cavitation=False))
    cav = hydraulic_frequencies(machine, rigid, poses, Envelope(cavitation=True))
    assert cav[0] == full[0] and cav[2] == full[2]
    assert cav[1] < 0.5 * full[1]


def test_the_default_k1_is_the_rule_for_the_packaged_machine(machine, rigid) -> None:
    """One source for k1: BacksteppingGains' default is what the rule gives."""
    g = BacksteppingGains()
    speed = tuple(k / p for k, p in zip(g.k2, g.phi_2))
    assert position_loop_gains(machine, rigid, g.phi_1, speed) == g.k1
    w = hydraulic_frequencies(machine, rigid, work_poses(), Envelope())
    for j in range(3):
        omega1 = min(w[j] * POSITION_LOOP_FRACTION, speed[j] * CASCADE_FRACTION)
        assert g.k1[j] == pytest.approx(omega1 * g.phi_1[j], abs=0.005)


def test_make_controller_applies_the_rule_to_another_machine(machine) -> None:
    """A machine file with softer oil gets a softer position loop; an explicit k1 wins.

    Boom and arm: at 0.3 x the oil their third of the hydraulic frequency falls below their
    speed-loop caps.
    """
    soft = dataclasses.replace(machine, hydraulics=dataclasses.replace(
        machine.hydraulics, beta_e_Pa=0.3 * machine.hydraulics.beta_e_Pa))
    k_soft = make_controller('C1', machine=soft).gains.k1
    k_nom = make_controller('C1', machine=machine).gains.k1
    assert k_soft[0] < k_nom[0] and k_soft[1] < k_nom[1]
    assert make_controller('C1', machine=soft, gains_overrides={'k1': (0.3, 0.3, 0.3)}
                           ).gains.k1 == (0.3, 0.3, 0.3)
    assert make_controller('C3', machine=soft).gains.k1 == BacksteppingGains().k1


def test_commissioned_gains_use_the_narrower_envelope(machine, rigid) -> None:
    g = default_gains('C1', commissioned=True)
    speed = tuple(k / p for k, p in zip(g.k2, g.phi_2))
    assert g.k1 == position_loop_gains(machine, rigid, g.phi_1, speed, COMMISSIONED_ENVELOPE)
    assert all(a >= b for a, b in zip(g.k1, default_gains('C1').k1))


@pytest.mark.parametrize('field, value', [('beta_scale_min', 0.0), ('mass_scale_max', math.nan),
                                          ('payload_max_kg', -1.0)])
def test_an_envelope_out_of_range_is_refused(field: str, value: float) -> None:
    with pytest.raises(ValueError, match=field):
        Envelope(**{field: value})


def test_the_loop_delay_adds_half_a_period_the_bridge_the_latency_and_the_spool() -> None:
    env = Envelope(control_period_s=0.01, bridge_period_s=0.01, latency_max_s=0.02,
                   spool_lag_max_s=0.028)
    assert loop_delay(env) == pytest.approx(0.005 + 0.01 + 0.02 + 0.028, abs=1e-15)
    assert loop_delay(dataclasses.replace(env, bridge_period_s=0.0, latency_max_s=0.0)
                      ) == pytest.approx(0.033, abs=1e-15)
    with pytest.raises(ValueError, match='latency_max_s'):
        Envelope(latency_max_s=-0.001)


def test_the_default_k2_spends_each_joints_phase_budget_on_the_envelopes_delay() -> None:
    """One source for k2: BacksteppingGains' default is the rule's, omega2 T_d = theta."""
    g = BacksteppingGains()
    assert speed_loop_gains(g.phi_2) == g.k2
    t_d = loop_delay(Envelope())
    for j in range(3):
        assert g.k2[j] / g.phi_2[j] * t_d == pytest.approx(SPEED_LOOP_DELAY_PHASE[j], abs=2e-4)


def test_a_longer_delay_slows_the_speed_loops_and_then_the_position_loops(machine, rigid) -> None:
    g = BacksteppingGains()
    slow = Envelope(latency_max_s=0.060)            # 103 ms of loop delay instead of 63
    k2 = speed_loop_gains(g.phi_2, slow)
    for j in range(3):
        assert k2[j] == pytest.approx(g.k2[j] * loop_delay() / loop_delay(slow), abs=0.01)
    k1 = position_loop_gains(machine, rigid, g.phi_1,
                             tuple(k / p for k, p in zip(k2, g.phi_2)), slow)
    assert k1[0] < g.k1[0] and k1[2] < g.k1[2]      # boom and bucket: held by the cascade
    assert k1[1] == g.k1[1]                         # the arm: by its hydraulic frequency


def test_an_explicit_k2_is_kept_and_k1_follows_it(machine) -> None:
    c = make_controller('C1', machine=machine, gains_overrides={'k2': (2.0, 14.76, 41.9)})
    assert c.gains.k2 == (2.0, 14.76, 41.9)
    assert c.gains.k1[0] == pytest.approx(2.0 / 1.0 * CASCADE_FRACTION * 0.06, abs=0.005)
    assert c.gains.k1[1:] == BacksteppingGains().k1[1:]
