# SPDX-License-Identifier: Apache-2.0
"""The backstepping step against the law written plainly from the readable pieces.

:class:`ReferenceLaw` is C1/C2/C3 in numpy on 3-vectors, built only from the
definitions: :class:`~exca_funnel_control.control.funnel.Funnel` (``bound``,
``widened_to_contain``), :func:`~exca_funnel_control.control.funnel.transform`,
:func:`~exca_funnel_control.control.rbf.activation` with the adaptive laws as
rbf.py states them, the matrix forms of H2 and H2^T, and the exact zero-order-hold
solution of the command filter. It shares with the controller only what the step does
not implement itself: the nominal model's terms, the speed observer and the deadband
inverse.

The controller runs a closed loop on the evaluation plant (sensor noise, the sandbag
payload) and the reference gets the same samples; every step's command and signals
must agree to 1e-12 of their scale. The cases cover every branch of the gains. This is
the parity a compiled step is held to (issue 16), and what shows that a refactor of the
step kept its numbers.
"""
from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest

from exca_funnel_control.control.backstepping import (
    BacksteppingController,
    BacksteppingGains,
    REST_SPEED,
    SIGNALS,
)
from exca_funnel_control.control.factory import make_controller
from exca_funnel_control.control.funnel import transform
from exca_funnel_control.control.nominal import KN
from exca_funnel_control.control.observer import JointObserver
from exca_funnel_control.control.rbf import activation, GRID, grid_centres
from exca_funnel_control.control.tuning import static_force_range
from exca_funnel_control.evaluation.closed_loop import (
    make_scenario,
    PLANT_DEVIATION,
    run_closed_loop,
    start_state,
)
from exca_funnel_control.model.hydraulics import deadband_inverse
from exca_funnel_control.model.types import ControllerInput, ControlOutput, Reference
from exca_funnel_control.reference.leveling import LevelingPass
from exca_plant_sim.plant import ExcavatorPlant
from exca_plant_sim.sensors import Sensors, SensorSettings

A = np.asarray


class ReferenceLaw:
    """The backstepping law of :mod:`exca_funnel_control.control.backstepping`.

    Written from its equations on 3-vectors (see the module docstring).
    """

    def __init__(self, c: BacksteppingController) -> None:
        self.g = g = c.gains
        self.model = c.model
        self.obs = JointObserver(g.observer_bandwidth)
        self.nominal = g.funnels()
        self.c1_f1 = BacksteppingGains.for_variant('C1').funnels()[0]    # for the statistics
        self.centres, self.width = grid_centres(), 2.0 / (GRID - 1)
        phi1, phi2, phi3 = A(g.phi_1), A(g.phi_2), A(g.phi_3)
        self.c2 = (phi2 / phi1) ** 2
        self.c3 = self.c2 * (phi3 / phi2) ** 2
        m = c.model.machine
        spd, fr = A(g.nn_speed_range), A(g.nn_force_range)
        self.lower = np.vstack([np.stack([m.q_lower, -spd], 1), np.stack([-spd, -fr], 1)])
        self.upper = np.vstack([np.stack([m.q_upper, spd], 1), np.stack([spd, fr], 1)])
        self.W, self.eps = np.zeros((6, GRID * GRID)), np.zeros(6)
        self.gamma_w, self.sigma_w = A(g.gamma_b2 + g.gamma_b3), A(g.sigma_b2 + g.sigma_b3)
        self.gamma_e, self.sigma_e = A(g.gamma_c2 + g.gamma_c3), A(g.sigma_c2 + g.sigma_c3)
        self.w_max = A(g.w_max2 + g.w_max3)
        self.u_max = m.hydraulics.u_max_V
        self.d0 = np.full(3, m.hydraulics.deadband_V if g.deadband_compensation else 0.0)
        self.deadband = self.d0.copy()      # the adaptive deadband's estimate
        self.t0 = 0.0
        self.restart_funnel(0.0)
        self.u_prev: np.ndarray | None = None
        self.tare: np.ndarray | None = None     # the load tare, taken at the first step
        self.flow = np.ones((3, 2))             # the adaptive flow gains (extend, retract)

    def restart_funnel(self, t: float) -> None:
        self.t0, self.funnels, self.a2_f, self.a2_prev = t, None, None, None

    def H3(self, extend: np.ndarray, p: np.ndarray, terms: Any) -> np.ndarray:
        """Return the model's H3 for openings ``extend``, times the adaptive flow gains."""
        return A(self.model.H3(extend, p, terms)) * np.where(extend, self.flow[:, 0],
                                                               self.flow[:, 1])

    def networks(self, inputs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Activations (6, 36) and N = W X + eps (paper Eqs. (15)-(16)) of inputs (6, 2)."""
        xs = np.clip(2.0 * (inputs - self.lower) / (self.upper - self.lower) - 1.0, -1.5, 1.5)
        X = np.array([activation(x, self.centres, self.width) for x in xs])
        return X, np.sum(self.W * X, axis=1) + self.eps

    def adapt(self, rho_z: np.ndarray, X: np.ndarray, h: float) -> None:
        """W+ = (W + h Gamma rho z X) / (1 + h Gamma sigma), likewise eps, then the bounds."""
        self.W = (self.W + (h * self.gamma_w * rho_z)[:, None] * X) / (
            1.0 + h * self.gamma_w * self.sigma_w)[:, None]
        self.eps = np.clip((self.eps + h * self.gamma_e * rho_z)
                           / (1.0 + h * self.gamma_e * self.sigma_e), -self.w_max, self.w_max)
        norm = np.linalg.norm(self.W, axis=1)
        over = norm > self.w_max
        self.W[over] *= (self.w_max[over] / norm[over])[:, None]

    def step(self, t: float, dt: float, meas: ControllerInput, ref: Reference) -> ControlOutput:
        g, model = self.g, self.model
        q_r, qd_r, qdd_r, p = A(ref.q), A(ref.qd), A(ref.qdd), A(meas.pressures)
        # the state: the observer's drive, the observer, the prediction over the age
        w = np.ones(3) if g.observer_input == 'model' else A(g.observer_model_weight)
        a_mod = (A(model.accel_from_force(self.obs.q, self.obs.v, model.force_kN(p)))
                 if self.obs.initialized and w.any() else np.zeros(3))
        acc = w * a_mod + (1.0 - w) * qdd_r
        x1, x2 = map(A, self.obs.update(A(meas.q), acc, dt))
        age = 0.0 if meas.t_sample is None else min(max(t - meas.t_sample, 0.0),
                                                    g.sample_age_max_s)
        x1 = np.clip(x1 + age * x2 + 0.5 * age ** 2 * acc, model.machine.q_lower,
                     model.machine.q_upper)
        x2 = x2 + age * acc
        terms = model.terms(x1, qd_r, p, qdd_r)
        M, J, G3 = A(terms.M), A(terms.J), A(terms.G3)
        x3 = A(terms.force_kN)
        if age > 0.0 and self.u_prev is not None:
            x3 = x3 + age * (G3 + self.H3(self.u_prev >= 0.0, p, terms) * self.u_prev)
        tf, funnel, full, sched = t - self.t0, g.variant != 'C3', g.nn_mode == 'full', \
            g.schedule_gains
        restart = self.funnels is None
        funnels = list(self.nominal) if restart else self.funnels
        X, N = self.networks(np.stack([np.r_[x1, x2], np.r_[x2, x3]], 1))

        def bound(i: int, e: np.ndarray) -> tuple[np.ndarray, ...]:
            if restart:
                funnels[i] = funnels[i].widened_to_contain(e)
            return funnels[i].bound(tf)

        def scheduled(k: tuple, F: np.ndarray, phi: tuple) -> np.ndarray:
            return A(k) * (F / A(phi) if sched else 1.0)

        # step 1: alpha1 (Eq. (26)) and alpha1' - x1d''
        e1, e1dot = x1 - q_r, x2 - qd_r
        F1, dF1, ddF1 = bound(0, e1)
        if funnel:
            f1 = transform(e1, F1, dF1, g.gain_cap)
            z1, rho1, r1 = f1.z, f1.rho, dF1 / F1
            k1 = scheduled(g.k1, F1, g.phi_1)
            k1dot = A(g.k1) * dF1 / A(g.phi_1) if sched else 0.0
            alpha1 = np.clip(qd_r + r1 * e1 - k1 * z1, -A(g.speed_limit), A(g.speed_limit))
            a1dot_fb = ((ddF1 / F1 - r1 ** 2) * e1 + r1 * e1dot
                        - k1 * rho1 * (e1dot - r1 * e1) - k1dot * z1)
        else:
            z1, rho1 = e1, np.ones(3)
            alpha1, a1dot_fb = qd_r - A(g.s1) * e1, -A(g.s1) * e1dot
        # step 2: alpha2 (Eq. (34)): H2 alpha2 = x1d'' - G2 + a2
        e2 = x2 - alpha1
        F2, dF2, _ = bound(1, e2)
        if funnel:
            f2 = transform(e2, F2, dF2, g.gain_cap)
            z2, rho2 = f2.z, f2.rho
            fb2 = (-scheduled(g.k2, F2, g.phi_2) * z2 + dF2 / F2 * e2
                   - rho1 * f2.D / (self.c2 * rho2) * z1)
        else:
            z2, rho2 = e2, np.ones(3)
            fb2 = -A(g.s2) * z2 - z1
        a2 = fb2 - N[:3] + a1dot_fb
        base = M @ qdd_r if full else A(terms.tau_ff)
        alpha2 = (base + (np.diag(M) * a2 if g.decentralized else M @ a2)) / (J * KN)
        if self.tare is None:              # the load tare: at rest, the held load less the model's
            lo, hi = static_force_range(model.machine, model.rigid, x1)
            rest = (np.abs(x2) < REST_SPEED) & (np.abs(qd_r) < REST_SPEED)
            self.tare = np.where(rest & g.load_tare & (not full),
                                 np.clip(x3, lo, hi) - A(terms.tau_ff) / (J * KN), 0.0)
        alpha2 = alpha2 + self.tare
        if g.alpha2_dot == 'filter':       # tau alpha2_f' = alpha2 - alpha2_f, held alpha2
            a2_f = alpha2 if self.a2_f is None else self.a2_f
            alpha2_dot = (alpha2 - a2_f) / g.command_filter_tau_s
            self.a2_f = alpha2 + (a2_f - alpha2) * math.exp(-dt / g.command_filter_tau_s)
            alpha2 = a2_f
        else:                              # the derivative along the reference
            a2_ref = A(model.reference_force_kN(q_r, qd_r, qdd_r, full))
            alpha2_dot = np.zeros(3) if self.a2_prev is None else (a2_ref - self.a2_prev) / dt
            self.a2_prev = a2_ref
        # step 3: u (Eq. (45))
        e3 = x3 - alpha2
        F3, dF3, _ = bound(2, e3)
        rz2 = rho2 * z2
        cross = J * KN * (rz2 / np.diag(M) if g.decentralized else np.linalg.solve(M, rz2))
        if funnel:
            f3 = transform(e3, F3, dF3, g.gain_cap)
            z3, rho3 = f3.z, f3.rho
            fb3 = (-scheduled(g.k3, F3, g.phi_3) * z3 + dF3 / F3 * e3
                   - A(g.cross_term_3) * self.c2 * f3.D / (self.c3 * rho3) * cross)
        else:
            z3, rho3 = e3, np.ones(3)
            fb3 = -A(g.s3) * z3 - cross
        h3u = fb3 - N[3:] - (0.0 if full else G3) + alpha2_dot
        u_raw = h3u / self.H3(h3u >= 0.0, p, terms)
        deadband, flow = self.deadband, self.flow      # this command's
        widths = np.maximum(g.deadband_smoothing_V, np.abs(deadband - self.d0))
        u = np.clip([deadband_inverse(v, d, w) for v, d, w in zip(u_raw, deadband, widths)],
                    -self.u_max, self.u_max)
        self.u_prev = np.clip(u_raw, -self.u_max, self.u_max)
        if g.adapt:
            free = np.tile(np.abs(u) < self.u_max, 2)
            self.adapt(np.where(free, np.r_[rz2, rho3 * z3], 0.0), X, dt)
            if g.deadband_compensation:    # the adaptive deadband, where the valve is free
                window = np.maximum(0.0, 1.0 - np.abs(u_raw) / g.deadband_adapt_window_V)
                grow = np.where(free[:3], A(g.deadband_adapt_rate) * window
                                * np.tanh(qd_r / g.deadband_speed_width) * -z2, 0.0)
                self.deadband = np.clip(
                    deadband + dt * (grow - g.deadband_adapt_leak * (deadband - self.d0)),
                    0.0, g.deadband_adapt_max_V)
            # the adaptive flow gain of the opening's direction, where it drives the cylinder
            # the way the reference moves
            drive = free[:3] & (u_raw * J * qd_r > 0.0)
            grow = np.where(drive, A(g.flow_adapt_rate) * np.minimum(
                1.0, np.abs(u_raw) / g.deadband_adapt_window_V) * qd_r / A(g.nn_speed_range)
                * z2, 0.0)
            extend = u_raw >= 0.0
            grow2 = np.stack([np.where(extend, grow, 0.0), np.where(extend, 0.0, grow)], 1)
            self.flow = np.clip(self.flow + dt * (grow2 - g.flow_adapt_leak * (self.flow - 1.0)),
                                g.flow_gain_min, g.flow_gain_max)
        self.funnels = funnels
        F1_c1 = self.c1_f1.bound(tf)[0]
        rows = {'e1': e1, 'F1': F1 if funnel else F1_c1, 'F1_C1': F1_c1, 'e2': e2, 'F2': F2,
                'e3': e3, 'F3': F3, 'z1': z1, 'z2': z2, 'z3': z3, 'alpha1': alpha1,
                'alpha2': alpha2, 'nn2': N[:3], 'nn3': N[3:], 'q_est': x1, 'qd_est': x2,
                'force_kN': x3, 'u_raw': u_raw, 'deadband_V': deadband,
                'load_tare_kN': self.tare, 'flow_gain_extend': flow[:, 0],
                'flow_gain_retract': flow[:, 1]}
        return ControlOutput(u=u, signals=rows)


class Twin:
    """Steps the controller and the reference on the same samples; keeps both outputs."""

    def __init__(self, c: BacksteppingController) -> None:
        self.c, self.r = c, ReferenceLaw(c)
        self.pairs: list[tuple[ControlOutput, ControlOutput]] = []

    def restart_funnel(self, t: float) -> None:
        self.c.restart_funnel(t)
        self.r.restart_funnel(t)

    def step(self, t: float, dt: float, m: ControllerInput, ref: Reference) -> ControlOutput:
        out = self.c.step(t, dt, m, ref)
        self.pairs.append((out, self.r.step(t, dt, m, ref)))
        return out


#: (variant, gains overrides, sensor latency s): together every branch of the gains
CASES: list[tuple[str, dict[str, Any], float]] = [
    ('C1', {}, 0.0),
    ('C1', {}, 0.005),                                   # the prediction over the age
    ('C2', {'alpha2_dot': 'filter', 'nn_mode': 'full'}, 0.0),
    ('C3', {'observer_input': 'model', 'decentralized': False}, 0.005),
    ('C1', {'schedule_gains': False, 'adapt': False, 'deadband_compensation': False,
            'observer_model_weight': (0.5, 0.0, 1.0), 'cross_term_3': (0.5, 1.0, 0.0)}, 0.0),
]


@pytest.mark.parametrize('variant, overrides, latency_s', CASES,
                         ids=[f"{v}-{'-'.join(o) or 'default'}-{lat:g}s" for v, o, lat in CASES])
def test_the_step_equals_the_law_written_from_the_readable_pieces(
        variant: str, overrides: dict[str, Any], latency_s: float) -> None:
    levels = LevelingPass()
    plant = ExcavatorPlant(deviation=PLANT_DEVIATION, scenario=make_scenario('sandbag'))
    sensors = Sensors(plant.kin, SensorSettings(latency_s=latency_s), np.random.default_rng(3))
    twin = Twin(make_controller(variant, gains_overrides=overrides))
    run_closed_loop(twin, plant, sensors, levels.sample, 1.5, start_state(plant, levels.q_start))
    assert len(twin.pairs) == 150
    for k, (out, ref) in enumerate(twin.pairs):
        for name in ('u',) + SIGNALS:
            got = out.u if name == 'u' else out.signals[name]
            want = ref.u if name == 'u' else ref.signals[name]
            scale = max(np.max(np.abs(want)), 1e-6)
            err = float(np.max(np.abs(got - want))) / scale
            assert err <= 1e-12, f'step {k}, {name}: {got} != {want}'
        assert out.breach is None
    # the tare was taken (the evaluation plant's links are heavier than the model's) or not
    tare = twin.pairs[-1][0].signals['load_tare_kN']
    g = twin.c.gains
    assert (np.max(np.abs(tare)) > 0.1) == (g.load_tare and g.nn_mode == 'residual'), tare
    # the flow gains moved (the law ran; by 1e-4 or so in 1.5 s) unless adapt=False or C3 kept
    # them at exactly 1
    flow = np.array([out.signals['flow_gain_extend'] for out, _ in twin.pairs]
                    + [out.signals['flow_gain_retract'] for out, _ in twin.pairs])
    assert (np.max(np.abs(flow - 1.0)) > 1e-9) == (g.adapt and any(g.flow_adapt_rate)), \
        np.max(np.abs(flow - 1.0))
    # the nets learned (and adapt=False kept them at zero): N is not trivially equal
    nn = np.abs([out.signals['nn3'] for out, _ in twin.pairs])
    assert (np.max(nn) > 1.0) == twin.c.gains.adapt
