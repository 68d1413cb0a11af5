# SPDX-License-Identifier: Apache-2.0
"""Unit tests of the controller building blocks and of each controller's step."""
from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from exca_funnel_control.control.backstepping import BacksteppingGains
from exca_funnel_control.control.common import C1_F1
from exca_funnel_control.control.factory import CONTROLLERS, default_gains, make_controller
from exca_funnel_control.control.funnel import bound_at, Funnel, transform
from exca_funnel_control.control.observer import observer_gains
from exca_funnel_control.control.pid import PIDGains
from exca_funnel_control.control.rbf import activation, grid_centres, RBFNetworks
from exca_funnel_control.model.types import ControllerInput, Reference
from exca_funnel_control.reference.leveling import LevelingPass

PAPER_F1 = Funnel(np.full(3, 0.1), np.full(3, 0.04), np.full(3, 3.2))


# ------------------------------------------------------------------ funnel
@pytest.mark.parametrize('e0, de', [(0.01, 0.3), (-0.02, 0.1), (0.03, -0.5), (-0.005, -0.2)])
def test_funnel_derivative_matches_finite_difference(e0: float, de: float) -> None:
    """Z' = rho (e' - F'/F e) with rho = F / (F - |e|)^2, for either sign of e."""
    t, h = 0.2, 1e-7

    def z_at(tt: float) -> float:
        F = PAPER_F1.bound(tt)[0]
        return float(transform(np.full(3, e0 + de * (tt - t)), F, np.zeros(3)).z[0])
    F, dF, _ = PAPER_F1.bound(t)
    fs = transform(np.full(3, e0), F, dF)
    analytic = fs.rho[0] * (de - dF[0] / F[0] * e0)
    numeric = (z_at(t + h) - z_at(t - h)) / (2 * h)
    assert analytic == pytest.approx(numeric, rel=1e-6)


def test_funnel_bound_and_rate() -> None:
    F, dF, ddF = PAPER_F1.bound(0.0)
    np.testing.assert_allclose(F, 0.14)
    np.testing.assert_allclose(dF, -0.32)
    np.testing.assert_allclose(ddF, 1.024)
    np.testing.assert_allclose(PAPER_F1.bound(50.0)[0], 0.04, atol=1e-12)


@pytest.mark.parametrize('e', [0.04, 0.0400001, 0.1, 1e6, -1e6, np.inf, -np.inf, np.nan])
def test_funnel_guard_at_and_beyond_the_boundary(e: float) -> None:
    F = np.full(3, 0.04)
    fs = transform(np.array([e, 0.0, 0.01]), F, np.zeros(3), d_min_fraction=0.02)
    assert np.all(np.isfinite(fs.z)) and np.all(np.isfinite(fs.rho)) and np.all(fs.D > 0.0)
    assert fs.breached.tolist() == [True, False, False]
    assert abs(fs.z[0]) <= 1.0 / 0.02 + 1e-9          # bounded by 1 / d_min_fraction
    assert fs.z[2] == pytest.approx(0.01 / 0.03)       # untouched inside the funnel


def test_funnel_widens_to_contain_a_large_initial_error() -> None:
    e0 = np.array([0.3, -0.01, 0.0])
    wide = PAPER_F1.widened_to_contain(e0)
    F0 = wide.bound(0.0)[0]
    assert F0[0] > 1.5 * 0.3 - 1e-12 and F0[1] == pytest.approx(0.14)
    assert wide.bound(10.0)[0][0] == pytest.approx(0.04, abs=1e-9)   # same final width
    const = Funnel(np.zeros(3), np.full(3, 0.06), np.zeros(3)).widened_to_contain(e0)
    assert const.bound(0.0)[0][0] >= 0.45 - 1e-12
    assert const.bound(30.0)[0][0] == pytest.approx(0.06)


def test_bound_at_opens_a_restarted_funnel_as_widened_to_contain() -> None:
    """The step's per-joint funnel (bound_at) is Funnel.bound of the funnel in use.

    That of the funnel opened by widened_to_contain on a restart, and the plain funnel otherwise.
    """
    e = np.array([0.3, -0.01, 0.5])
    for nominal in (PAPER_F1, Funnel(np.zeros(3), np.full(3, 0.06), np.zeros(3))):
        wide = nominal.widened_to_contain(e)
        params = nominal.params()
        for t, restart in ((0.0, True), (0.4, False), (2.0, False)):
            got = [bound_at(params, j, float(e[j]), t, restart) for j in range(3)]
            np.testing.assert_array_equal(np.array(got).T, np.array(wide.bound(t)))
        assert params[0] != nominal.params()[0] and params[1] == nominal.params()[1]


def test_the_statistics_funnel_is_c1s_e1_funnel() -> None:
    """C1_F1, the funnel every controller's breach count uses, is C1's default F1."""
    f1 = BacksteppingGains.for_variant('C1').funnels()[0]
    for name in ('phi0', 'phi', 'a'):
        np.testing.assert_array_equal(getattr(C1_F1, name), getattr(f1, name))


# ------------------------------------------------------------------ RBF
def test_rbf_activation_against_a_hand_value() -> None:
    centres = np.array([[0.0, 0.0], [1.0, -1.0]])
    x = np.array([0.3, -0.2])
    b = 0.4
    expected = [math.exp(-(0.09 + 0.04) / 0.16), math.exp(-(0.49 + 0.64) / 0.16)]
    np.testing.assert_allclose(activation(x, centres, b), expected, rtol=1e-12)
    assert grid_centres().shape == (36, 2)


def test_rbf_bank_activations_are_the_gaussians_of_the_grid() -> None:
    """The bank's separable evaluation (12 exponentials a network) equals activation().

    On the normalized input, row by row, and N = W X + eps.
    """
    lower = np.array([[-1.0, -2.0], [0.0, -1.0], [-3.0, 0.5], [-1.0, -1.0], [0.0, 0.0],
                      [1.0, 2.0]])
    upper = lower + np.array([[2.0, 4.0], [1.0, 2.0], [1.0, 1.0], [2.0, 2.0], [5.0, 3.0],
                              [0.1, 0.2]])
    net = RBFNetworks(lower, upper, *(np.ones(6),) * 4, np.full(6, 1e9))
    rng = np.random.default_rng(7)
    net.W[:] = rng.normal(size=net.W.shape)
    x = lower + rng.uniform(-0.3, 1.3, (6, 2)) * (upper - lower)     # some outside the range
    N = net.evaluate(x)
    xs = np.clip(2.0 * (x - lower) / (upper - lower) - 1.0, -1.5, 1.5)
    for i in range(6):
        X = activation(xs[i], grid_centres(), net.width)
        np.testing.assert_allclose(net.X[i], X, rtol=1e-12, atol=1e-300)
        assert N[i] == pytest.approx(float(net.W[i] @ X), rel=1e-12, abs=1e-12)


def test_nominal_terms_scalar_code_matches_the_matrix_formulas() -> None:
    """H2_solve and H2_T (coupled and decentralized) and solve3 against numpy."""
    from exca_funnel_control.control.nominal import KN, solve3
    c = make_controller('C1')
    q, v, a = [0.4, -1.3, -0.9], [0.2, -0.3, 0.5], [0.5, 1.0, -2.0]
    terms = c.model.terms(q, v, [12e6, 4e6, 6e6, 9e6, 5e6, 2e6], a)
    M, J, tau = np.array(terms.M), np.array(terms.J), np.array(terms.tau_ff)
    np.testing.assert_allclose(M, M.T, rtol=0, atol=0)
    np.testing.assert_allclose(tau, c.model.rigid.rnea(np.array(q), np.array(v), np.array(a))
                               + np.array(c.model.friction(v)), rtol=1e-12)
    fb, w = np.array([1.0, -2.0, 3.0]), np.array([0.3, 0.7, -1.1])
    np.testing.assert_allclose(terms.H2_solve(fb, decentralized=False), (tau + M @ fb) / (J * KN),
                               rtol=1e-12)
    np.testing.assert_allclose(terms.H2_solve(fb, decentralized=True),
                               (tau + np.diag(M) * fb) / (J * KN), rtol=1e-12)
    np.testing.assert_allclose(terms.H2_solve(fb, full_mode=True, decentralized=False),
                               (M @ np.array(a) + M @ fb) / (J * KN), rtol=1e-12)
    np.testing.assert_allclose(terms.H2_T(w), J * KN * np.linalg.solve(M, w), rtol=1e-10)
    np.testing.assert_allclose(terms.H2_T(w, decoupled=True), J * KN * w / np.diag(M), rtol=1e-12)
    np.testing.assert_allclose(solve3(terms.M, w.tolist()), np.linalg.solve(M, w), rtol=1e-10)


def make_net(gamma: float, sigma: float, w_max: float = 1e9) -> RBFNetworks:
    return RBFNetworks(np.array([[-1, -1]] * 3), np.array([[1, 1]] * 3), np.full(3, gamma),
                       np.full(3, sigma), np.full(3, gamma), np.full(3, sigma), np.full(3, w_max))


def test_rbf_sigma_law_discretized_is_stable_at_the_papers_rates() -> None:
    """H Gamma sigma = 0.01 * 600 * 6 = 36.

    The implicit leak converges to the fixed point rho z X / sigma instead of blowing up as
    explicit Euler would.
    """
    net = make_net(600.0, 6.0)
    x = np.array([[0.2, 0.1]] * 3)
    net.evaluate(x)
    for _ in range(200):
        net.adapt(np.full(3, 0.5), 0.01)
    np.testing.assert_allclose(net.W, 0.5 * net.X / 6.0, rtol=1e-9)
    np.testing.assert_allclose(net.eps, 0.5 / 6.0, rtol=1e-9)


def test_rbf_weights_stay_bounded_under_persistent_excitation() -> None:
    rng = np.random.default_rng(4)
    net = make_net(500.0, 1e-4, w_max=20.0)
    norms = []
    for k in range(20000):
        net.evaluate(rng.uniform(-1.2, 1.2, (3, 2)))
        net.adapt(np.sin(0.01 * k) + rng.normal(0.0, 1.0, 3), 0.01)
        norms.append(np.linalg.norm(net.W, axis=1).max())
    assert max(norms) <= 20.0 + 1e-9
    assert norms[-1] > 1.0                      # it does learn
    net.reset()
    assert not net.W.any() and not net.eps.any()


# ------------------------------------------------------------------ observer
@pytest.mark.parametrize('h, omega', [(0.01, 15.0), (0.005, 40.0), (0.0123, 15.0), (0.1, 3.0)])
def test_observer_poles_are_placed(h: float, omega: float) -> None:
    A = np.array([[1.0, h, 0.5 * h * h], [0.0, 1.0, h], [0.0, 0.0, 1.0]])
    C = np.array([[1.0, 0.0, 0.0]])
    L = np.array(observer_gains(h, omega)).reshape(3, 1)
    closed = (np.eye(3) - L @ C) @ A
    p = math.exp(-omega * h)
    # the characteristic polynomial is (z - p)^3 (a triple root: its coefficients are
    # well conditioned, the eigenvalues themselves are not)
    np.testing.assert_allclose(np.poly(closed), np.poly([p, p, p]), rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(np.abs(np.linalg.eigvals(closed)), p, rtol=1e-3)


# ------------------------------------------------------------------ controllers
@pytest.mark.parametrize('kind', CONTROLLERS)
def test_controller_output_is_finite_and_bounded_for_random_states(kind: str) -> None:
    rng = np.random.default_rng(11)
    c = make_controller(kind)
    lo, hi = c.model.machine.q_lower, c.model.machine.q_upper
    for k in range(150):
        if k % 30 == 0:
            c.reset()
            c.restart_funnel(0.01 * k)
        q = rng.uniform(lo, hi)
        p = rng.uniform(0.0, 22e6, 6)
        ref = Reference(q + rng.normal(0, 0.02, 3), rng.normal(0, 0.3, 3), rng.normal(0, 1, 3),
                        rng.normal(0, 5, 3))
        qd = rng.normal(0, 0.5, 3) if k % 2 else None
        out = c.step(0.01 * k, 0.01, ControllerInput(q, p, qd), ref)
        assert out.u.shape == (3,) and np.all(np.isfinite(out.u)) and np.all(np.abs(out.u) <= 10.0)
        for name, value in out.signals.items():
            assert np.all(np.isfinite(value)), name


@pytest.mark.parametrize('kind', CONTROLLERS)
def test_controller_rejects_non_finite_input(kind: str) -> None:
    from exca_funnel_control.model.dynamics import ModelInputError
    c = make_controller(kind)
    ref = Reference.hold(LevelingPass().q_start)
    with pytest.raises(ModelInputError, match='pressures'):
        c.step(0.0, 0.01, ControllerInput(ref.q, np.array([1e6, np.nan, 1e6, 1e6, 1e6, 1e6])), ref)
    with pytest.raises(ModelInputError, match='dt'):
        c.step(0.0, 0.0, ControllerInput(ref.q, np.full(6, 1e6)), ref)


@pytest.mark.parametrize('kind', CONTROLLERS)
def test_controller_is_deterministic(kind: str) -> None:
    ref = LevelingPass()
    outs = []
    for _ in range(2):
        c = make_controller(kind)
        c.restart_funnel(0.0)
        us = [c.step(0.01 * k, 0.01, ControllerInput(ref.q_start + 1e-3 * math.sin(k),
                                                      np.full(6, 5e6)), ref.sample(0.01 * k)).u
              for k in range(50)]
        outs.append(np.array(us))
    np.testing.assert_array_equal(outs[0], outs[1])


def test_holding_at_rest_commands_almost_nothing() -> None:
    """At the reference, at rest, every controller asks for at most the deadband compensation.

    With the pressures that hold the arm.
    """
    from exca_plant_sim.plant import ExcavatorPlant
    plant = ExcavatorPlant()
    q0 = LevelingPass().q_start
    x = plant.equilibrium(q0)
    for kind in CONTROLLERS:
        c = make_controller(kind)
        c.restart_funnel(0.0)
        for k in range(20):
            out = c.step(0.01 * k, 0.01, ControllerInput(q0, x[6:12]), Reference.hold(q0))
        assert np.all(np.abs(out.u) < 0.3), (kind, out.u)


@pytest.mark.parametrize('field, value, rule', [('k1', (-1.0, 0.5, 0.5), 'k1'),
                                                 ('phi_1', (0.0, 0.04, 0.04), 'phi_1'),
                                                 ('variant', 'C4', 'variant'),
                                                 ('nn_mode', 'half', 'nn_mode')])
def test_gains_validation_names_the_field(field: str, value: object, rule: str) -> None:
    with pytest.raises(ValueError, match=rule):
        BacksteppingGains(**{field: value})
    with pytest.raises(ValueError, match='kp'):
        PIDGains(kp=(1.0, float('nan'), 1.0))


def test_variant_defaults_follow_the_paper() -> None:
    """C1's F1 has the paper's shape and C2's final width; C2 and C3 are the paper's.

    The shape: phi0/phi 2.5, decay 3.2 1/s; the width: the named deviation of docs/model.md, "gain
    rule".
    """
    c1, c2, c3 = (default_gains(v) for v in ('C1', 'C2', 'C3'))
    assert c1.phi_1 == c2.phi_1 == (0.06, 0.08, 0.08) and c1.a_1 == (3.2,) * 3
    assert all(p0 == pytest.approx(2.5 * p) for p0, p in zip(c1.phi0_1, c1.phi_1))
    assert c2.phi_1[:2] == (0.06, 0.08) and c2.a_1 == (0.0,) * 3 and c2.phi0_2 == (0.0,) * 3
    assert c3.s1[:2] == (2.0, 4.0) and c3.s2[:2] == (8.0, 28.0) and c3.s3[:2] == (10.0, 35.0)
    for g in (c1, c2, c3):
        assert dataclasses.replace(g) == g            # frozen and hashable-by-value


# ------------------------------------------------------------------ deadband compensation
@pytest.mark.parametrize('v', [0.0, 0.004, -0.02, 0.3, -2.0])
def test_deadband_inverse_opens_the_valve_by_the_wanted_amount_outside_its_width(v: float) -> None:
    """U = v + d tanh(v/w): odd, 0 at 0, and past the overlap the plant's opening for |v| >> w.

    For |v| >> w the plant's opening past the overlap (hydraulics.effective_opening) is v; within w
    part of the overlap stays shut.
    """
    from exca_funnel_control.model.hydraulics import deadband_inverse, effective_opening
    d, w = 0.15, 0.01
    u = deadband_inverse(v, d, w)
    assert u == pytest.approx(-deadband_inverse(-v, d, w))
    assert u == pytest.approx(v + d * math.tanh(v / w))
    if abs(v) >= 10 * w:
        assert effective_opening(u, d) == pytest.approx(v, abs=1e-8)
    elif v != 0.0:
        assert 0.0 <= effective_opening(u, d) / v < 1.0


@pytest.mark.parametrize('kind', CONTROLLERS)
def test_a_measured_deadband_commissions_the_controller(kind: str) -> None:
    """make_controller(kind, deadband_V=...) compensates the measured deadband.

    With COMMISSIONED_GAINS as defaults; gains_overrides still win; without it nothing changes.
    """
    from exca_funnel_control.control.factory import COMMISSIONED_GAINS
    plain = make_controller(kind)
    measured = make_controller(kind, deadband_V=0.18)
    assert plain.model.machine.hydraulics.deadband_V == 0.1
    assert measured.model.machine.hydraulics.deadband_V == 0.18
    assert plain.gains == default_gains(kind)
    assert measured.gains == default_gains(kind, commissioned=True)
    for name, value in COMMISSIONED_GAINS[kind].items():
        assert getattr(measured.gains, name) == value
    over = make_controller(kind, deadband_V=0.18, gains_overrides={'deadband_smoothing_V': 0.03})
    assert over.gains.deadband_smoothing_V == 0.03
    # the compensation follows: at rest with a small wanted opening the command differs
    q0 = LevelingPass().q_start
    from exca_plant_sim.plant import ExcavatorPlant
    x = ExcavatorPlant().equilibrium(q0)
    ref = Reference.hold(q0 + np.array([0.002, -0.002, 0.002]))
    outs = []
    for c in (plain, measured):
        c.restart_funnel(0.0)
        outs.append(c.step(0.0, 0.01, ControllerInput(q0, x[6:12]), ref).u)
    assert not np.allclose(outs[0], outs[1])


@pytest.mark.parametrize('kind', CONTROLLERS)
def test_a_deadband_per_valve_is_compensated_valve_by_valve(kind: str) -> None:
    """Three measured deadbands: each valve's command gets its own, not their mean.

    At rest with the same small wanted opening on every joint, the commands of a controller
    given (0, 0.2, 0.1) V equal, joint by joint, those of controllers given 0, 0.2 and
    0.1 V for every valve.
    """
    per_valve = (0.0, 0.2, 0.1)
    c = make_controller(kind, deadband_V=per_valve)
    h = c.model.machine.hydraulics
    assert h.valve_deadbands() == per_valve
    assert h.deadband_V == pytest.approx(0.1)                 # their mean, for reports
    q0 = LevelingPass().q_start
    from exca_plant_sim.plant import ExcavatorPlant
    x = ExcavatorPlant().equilibrium(q0)
    ref = Reference.hold(q0 + np.array([0.002, -0.002, 0.002]))

    def command(controller):
        controller.restart_funnel(0.0)
        return controller.step(0.0, 0.01, ControllerInput(q0, x[6:12]), ref).u

    u = command(c)
    for j, d in enumerate(per_valve):
        assert u[j] == pytest.approx(command(make_controller(kind, deadband_V=d))[j], abs=1e-12)
    assert not np.allclose(u, command(make_controller(kind, deadband_V=0.1)))
    with pytest.raises(ValueError, match='one per valve'):
        make_controller(kind, deadband_V=(0.1, 0.1))
    with pytest.raises(ValueError, match='measured deadband'):
        make_controller(kind, deadband_V=(0.1, -0.1, 0.1))


@pytest.mark.parametrize('bad', [-0.01, 1.5, float('nan'), float('inf')])
def test_a_measured_deadband_out_of_range_is_refused(bad: float) -> None:
    with pytest.raises(ValueError, match='measured deadband'):
        make_controller('C1', deadband_V=bad)


# ------------------------------------------------------------------ sample age
def _aged_runs(age: float, **overrides: float) -> tuple[list, list]:
    """C1 fed the same measurements twice: stamped at the step time, and ``age`` s older."""
    from exca_plant_sim.plant import ExcavatorPlant
    x = ExcavatorPlant().equilibrium(LevelingPass().q_start)
    ref = LevelingPass()
    outs: tuple[list, list] = ([], [])
    for c, out, lag in ((make_controller('C1', gains_overrides=overrides), outs[0], 0.0),
                        (make_controller('C1', gains_overrides=overrides), outs[1], age)):
        c.restart_funnel(0.0)
        for k in range(40):
            t = 1.0 + 0.01 * k          # mid-stroke: the reference moves
            q = ref.sample(t).q + 0.001 * math.sin(7.0 * t)
            out.append((c.step(t, 0.01, ControllerInput(q, x[6:12], None, t - lag),
                               ref.sample(t)), ref.sample(t)))
    return outs


def test_the_state_is_predicted_over_the_samples_age() -> None:
    """x1 and x2 of a sample `age` old are advanced by age, from the same observer state.

    With the reference acceleration, as the observer is driven.
    """
    age = 0.006
    plain, aged = _aged_runs(age)
    for (p, ref), (a, _) in zip(plain[1:], aged[1:]):
        qd = p.signals['qd_est']
        np.testing.assert_allclose(a.signals['q_est'], p.signals['q_est'] + age * qd
                                   + 0.5 * age * age * ref.qdd, atol=1e-12)
        np.testing.assert_allclose(a.signals['qd_est'], qd + age * ref.qdd, atol=1e-12)
    assert not np.allclose(plain[-1][0].u, aged[-1][0].u)


@pytest.mark.parametrize('age, max_s, same_as', [(0.05, 0.02, 0.02), (-0.01, 0.02, 0.0),
                                                 (0.006, 0.0, 0.0)])
def test_the_sample_age_is_capped_and_never_negative(age: float, max_s: float,
                                                    same_as: float) -> None:
    """An age beyond sample_age_max_s counts as the cap.

    A stamp from the future (negative age), or a cap of 0, leaves the sample as it is.
    """
    got = _aged_runs(age, sample_age_max_s=max_s)[1]
    want = _aged_runs(same_as, sample_age_max_s=max_s)[1]
    for (a, _), (b, _) in zip(got, want):
        np.testing.assert_allclose(a.u, b.u, atol=1e-12)


def _observer_run(**overrides: object) -> np.ndarray:
    """C1's speed estimates over 40 steps of a measured angle that the reference does not predict.

    A 7 rad/s wobble, with the pressures of the resting arm.
    """
    from exca_plant_sim.plant import ExcavatorPlant
    x = ExcavatorPlant().equilibrium(LevelingPass().q_start)
    ref = LevelingPass()
    c = make_controller('C1', gains_overrides=overrides)
    c.restart_funnel(0.0)
    est = []
    for k in range(40):
        t = 1.0 + 0.01 * k
        q = ref.sample(t).q + 0.002 * math.sin(7.0 * t)
        est.append(c.step(t, 0.01, ControllerInput(q, x[6:12]), ref.sample(t)).signals['qd_est'])
    return np.array(est)


def test_the_observer_model_weight_blends_the_two_drives_per_joint() -> None:
    """observer_model_weight 0 is the reference drive, 1 on every joint is observer_input model.

    And a weight on one joint changes that joint's estimate only.
    """
    ref_drive = _observer_run()
    np.testing.assert_array_equal(_observer_run(observer_model_weight=(0.0, 0.0, 0.0)), ref_drive)
    np.testing.assert_array_equal(_observer_run(observer_model_weight=(1.0, 1.0, 1.0)),
                                  _observer_run(observer_input='model'))
    arm_only = _observer_run(observer_model_weight=(0.0, 1.0, 0.0))
    np.testing.assert_array_equal(arm_only[:, [0, 2]], ref_drive[:, [0, 2]])
    assert np.max(np.abs(arm_only[:, 1] - ref_drive[:, 1])) > 1e-4


def test_the_cavitation_weight_floor_keeps_a_chamber_at_tank_in_the_model() -> None:
    """A cap chamber being filled at tank pressure drops out of H3 with a floor of 0.

    And it counts in full with a floor of 1 (the model then overestimates H3 under cavitation).
    """
    c_on = make_controller('C1', gains_overrides={'cavitation_weight_floor': 0.0})
    c_off = make_controller('C1', gains_overrides={'cavitation_weight_floor': 1.0})
    half = make_controller('C1', gains_overrides={'cavitation_weight_floor': 0.5})
    assert half.model.live1(True, c_on.model.pr, 6e6) == (0.5, 1.0)
    assert half.model.live1(False, 6e6, c_on.model.pr) == (1.0, 0.5)
    q = LevelingPass().q_start
    p = np.array([8e6, 3e6, c_on.model.pr, 6e6, 4e6, 2e6])     # arm cap at tank
    gains = []
    for c in (c_on, c_off):
        terms = c.model.terms(q, [0.0, -0.3, 0.0], p)
        gains.append(c.model.H3([True, True, True], p, terms))
    assert c_off.model.live1(True, c_on.model.pr, 6e6) == (1.0, 1.0)
    assert c_on.model.live1(True, c_on.model.pr, 6e6) == (0.0, 1.0)
    assert gains[1][1] > 2.0 * gains[0][1]                     # the arm's
    np.testing.assert_allclose([gains[1][0], gains[1][2]], [gains[0][0], gains[0][2]])


@pytest.mark.parametrize('kind', CONTROLLERS)
def test_with_the_same_gains_a_controller_continues_where_it_was(kind: str) -> None:
    """with_gains(gains) keeps every state the step reads.

    Observer, networks, filters, last command, funnels, integral, adapted deadbands and
    flow gains, the load tare: the copy's steps equal the original's to the bit.
    """
    from exca_plant_sim.plant import ExcavatorPlant
    ref = LevelingPass()
    p = ExcavatorPlant().equilibrium(ref.q_start)[6:12]
    c = make_controller(kind, gains_overrides={'alpha2_dot': 'filter'} if kind == 'C2' else None)
    c.restart_funnel(1.5)

    def sample(k: int) -> tuple[float, ControllerInput, Reference]:
        t = 1.5 + 0.01 * k
        q = ref.sample(t).q + 0.003 * math.sin(9.0 * t)
        return t, ControllerInput(q, p, None, t - 0.004), ref.sample(t)

    for k in range(30):
        t, m, r = sample(k)
        c.step(t, 0.01, m, r)
    new, reset = c.with_gains(c.gains, 1.8)
    assert reset == []
    for k in range(30, 40):
        t, m, r = sample(k)
        a, b = c.step(t, 0.01, m, r), new.step(t, 0.01, m, r)
        np.testing.assert_array_equal(a.u, b.u)
        assert np.max(np.abs(a.u)) > 0.01
    if kind in ('C1', 'C2'):      # the deadbands had moved from the configured 0.1 V
        assert np.max(np.abs(a.signals['deadband_V'] - 0.1)) > 1e-4
        # and the flow gains from 1
        assert max(np.max(np.abs(a.signals[f'flow_gain_{w}'] - 1.0))
                   for w in ('extend', 'retract')) > 1e-6
