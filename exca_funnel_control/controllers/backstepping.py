r"""Adaptive funnel backstepping (Li & Qi 2025, section 3) and its two comparisons.

Per joint, with errors :math:`e_1 = x_1 - x_{1d}`, :math:`e_2 = x_2 - \alpha_1`,
:math:`e_3 = x_3 - \bar\alpha_2` and the funnel transform :math:`z_j = e_j/(F_j - |e_j|)`,
:math:`\rho_j = F_j/D_j^2`, :math:`D_j = F_j - |e_j|` (:mod:`exca_funnel_control.funnel`):

.. math::

    \alpha_1 &= \dot x_{1d} + \frac{\dot F_1}{F_1} e_1 - k_1 z_1 \\
    H_2\alpha_2 &= -k_2 z_2 - \hat N_2 - G_2^{nom} + \dot\alpha_1 + \frac{\dot F_2}{F_2} e_2
                  - \frac{\rho_1 D_2}{c_2 \rho_2} z_1 \\
    H_3 u &= -k_3 z_3 - \hat N_3 - G_3^{nom} + \dot{\bar\alpha}_2 + \frac{\dot F_3}{F_3} e_3
             - \frac{c_2 D_3}{c_3 \rho_3} \odot H_2^T(\rho_2 \odot z_2)

with :math:`\hat N_j = \hat W_j^T X_j + \hat\varepsilon_j` and the laws
:math:`\dot{\hat W}_j = \Gamma_{bj}(\rho_j z_j X_j - \sigma_{bj}\hat W_j)`,
:math:`\dot{\hat\varepsilon}_j = \Gamma_{cj}(\rho_j z_j - \sigma_{cj}\hat\varepsilon_j)`.
With :math:`V_3 = \sum_j \tfrac{c_j}{2} z_j^2 + \text{NN terms}` (:math:`c_1 = 1`) this
gives :math:`\dot V_3 \le -\sum_j c_j k_j\rho_j z_j^2 - \ldots`: the cross terms
:math:`\rho_1 z_1 e_2` and :math:`c_2\rho_2 z_2^T H_2 e_3` cancel exactly, because
:math:`e_{j+1} = D_{j+1} z_{j+1}` (derivation in docs/model.md). The weights
:math:`c_2 = (\varphi_2/\varphi_1)^2`, :math:`c_3 = c_2(\varphi_3/\varphi_2)^2` (derived from
the funnels, not tuned) make the steps commensurate: with the paper's
:math:`V = \sum z_j^2/2` the step-3 cancellation term is about
:math:`(F_3/F_2)^2 H_2^T e_2`, i.e. 2e4 kN/s per rad/s of speed error, a hidden gain that
saturates the valves on sensor noise alone. The adaptive laws keep the paper's form
(the weights fold into the learning rates).

``nn_mode = "full"`` is the paper's design: the networks learn all of G2 and G3
(:math:`G^{nom} = 0`). ``"residual"`` keeps the Pinocchio model's G2 and the nominal G3 and
lets the networks learn only what is left (friction error, payload, disturbance,
leakage).

* :math:`\dot\alpha_1` is analytic (chain rule, with the observer's speed);
* :math:`\dot{\bar\alpha}_2` comes from a first-order command filter
  :math:`\tau_c\dot{\bar\alpha}_2 = \alpha_2 - \bar\alpha_2` (dynamic surface control),
  exact under a zero-order hold; :math:`e_3` uses the filtered :math:`\bar\alpha_2`;
* :math:`x_2` is the observer's estimate (:mod:`exca_funnel_control.estimation`),
  :math:`x_3` the force from the measured pressures (in kN), :math:`x_1` the observer's
  filtered angle.

Variants: **C1** exponential funnels on all three errors; **C2** constant funnels
(:math:`\dot F = 0`); **C3** no funnel at all (:math:`z_j = e_j`, :math:`\rho_j = D_j = 1`,
gains S1..S3), the paper's direct adaptive NN backstepping.

Units of the gains: with :math:`z \approx e/F` near zero error the loop gains are
:math:`k_j/F_j`. The gains are scheduled with the funnel, :math:`k_j(t) = k_j F_j(t)/\varphi_j`
(positive and bounded, so the Lyapunov argument is unchanged), so the loop gain near zero
error stays :math:`k_j/\varphi_j` while a funnel is still open: with a constant k the
slowly closing F3 (decay 0.5 1/s) halves the force loop's gain through the first stroke. The paper's printed k (20, 8, ...) with F1 in rad would be a 500 1/s
position loop, beyond a 100 Hz controller; the defaults here are
:math:`k_j = k_j^{paper} F_j(\infty)`, so C1's steady-state loop gains are the paper's
numbers in 1/s (docs/model.md, "gains").
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from exca_funnel_control.controllers.base import (
    ControllerInput, ControlOutput, FunnelBreach, Reference, gain_field, validate_fields)
from exca_funnel_control.controllers.nominal import NominalModel
from exca_funnel_control.dynamics import ModelInputError
from exca_funnel_control.estimation import JointObserver
from exca_funnel_control.funnel import Funnel, transform
from exca_funnel_control.rbf import RBFNetworks

FloatArray = NDArray[np.float64]
T3 = tuple[float, float, float]

#: C1's funnel on e1 (rad), used for the breach count of every controller
C1_F1 = Funnel(phi0=np.array([0.1, 0.1, 0.1]), phi=np.array([0.04, 0.04, 0.04]),
               a=np.array([3.2, 3.2, 3.2]))


@dataclass(frozen=True)
class BacksteppingGains:
    """Gains of C1/C2/C3 (per joint: boom, arm, bucket). Defaults: docs/model.md, "gains"."""

    variant: str = gain_field("C1", "C1 (exponential funnels), C2 (constant), C3 (none)",
                              read_only=True)
    nn_mode: str = gain_field("residual", "full: NNs learn all of G2, G3 (paper); residual: "
                              "NNs learn what the nominal model leaves", read_only=True)
    # --- funnels (C1 exponential; C2 constant) ----------------------------------------
    # F1 is the paper's. F2 and F3 keep the paper's shape (phi0/phi = 1.375 and 1.9, decay
    # 3.2 and 0.5 1/s) with widths sized to this bench: the paper's 0.16 rad/s and 20 kN
    # are inside the errors that the arm's overrunning load and the deviating plant cause,
    # and a discrete funnel near its edge is a high-gain loop (docs/model.md, "funnels").
    phi0_1: T3 = gain_field((0.1, 0.1, 0.1), "funnel 1 opening phi0", "rad", 0.0, 10.0)
    phi_1: T3 = gain_field((0.04, 0.04, 0.04), "funnel 1 final width phi", "rad", 1e-4, 10.0)
    a_1: T3 = gain_field((3.2, 3.2, 3.2), "funnel 1 decay rate", "1/s", 0.0, 100.0)
    phi0_2: T3 = gain_field((1.375, 2.0625, 4.125), "funnel 2 opening", "rad/s", 0.0, 100.0)
    phi_2: T3 = gain_field((1.0, 1.5, 3.0), "funnel 2 final width", "rad/s", 1e-4, 100.0)
    a_2: T3 = gain_field((3.2, 3.2, 3.2), "funnel 2 decay rate", "1/s", 0.0, 100.0)
    phi0_3: T3 = gain_field((152.0, 152.0, 152.0), "funnel 3 opening", "kN", 0.0, 1e4)
    phi_3: T3 = gain_field((80.0, 80.0, 80.0), "funnel 3 final width", "kN", 1e-3, 1e4)
    a_3: T3 = gain_field((0.5, 0.5, 0.5), "funnel 3 decay rate", "1/s", 0.0, 100.0)
    # --- backstepping gains: k_j = (loop gain in 1/s) x phi_j --------------------------
    # Loop gains (12, 12, 10), (7, 28, 20), (10, 35, 30) 1/s: the inner ones at most a third
    # of the joint's oil-spring frequency (about 28, 66 and 140 rad/s for boom, arm, bucket
    # on the nominal machine); the boom's sized for its worst case in the campaign's range
    # (soft oil, 60 kg payload: about 20 rad/s), where 10/16 1/s went unstable.
    k1: T3 = gain_field((0.48, 0.48, 0.4), "step-1 gain (loop gain k1/F1)", "rad/s", 0.0, 1e3)
    k2: T3 = gain_field((7.0, 42.0, 60.0), "step-2 gain (loop gain k2/F2)", "rad/s^2", 0.0, 1e4)
    k3: T3 = gain_field((800.0, 2800.0, 2400.0), "step-3 gain (loop gain k3/F3)", "kN/s", 0.0, 1e6)
    # --- RBF networks: Gamma = (integral zero) x (loop gain) x phi^2, sigma = leak / Gamma ---
    # N2: zero at 3 rad/s, N3: at 1 rad/s, both forgetting at 0.2 1/s (docs/model.md, "NN").
    gamma_b2: T3 = gain_field((21.0, 189.0, 540.0), "N2 weight learning rate", "", 0.0, 1e7)
    gamma_c2: T3 = gain_field((21.0, 189.0, 540.0), "N2 offset learning rate", "", 0.0, 1e7)
    sigma_b2: T3 = gain_field((9.524e-3, 1.058e-3, 3.704e-4), "N2 weight sigma-modification", "", 0.0, 1e4)
    sigma_c2: T3 = gain_field((9.524e-3, 1.058e-3, 3.704e-4), "N2 offset sigma-modification", "", 0.0, 1e4)
    gamma_b3: T3 = gain_field((64000.0, 224000.0, 192000.0), "N3 weight learning rate", "", 0.0, 1e7)
    gamma_c3: T3 = gain_field((64000.0, 224000.0, 192000.0), "N3 offset learning rate", "", 0.0, 1e7)
    sigma_b3: T3 = gain_field((3.125e-6, 8.929e-7, 1.042e-6), "N3 weight sigma-modification", "", 0.0, 1e4)
    sigma_c3: T3 = gain_field((3.125e-6, 8.929e-7, 1.042e-6), "N3 offset sigma-modification", "", 0.0, 1e4)
    w_max2: T3 = gain_field((20.0, 20.0, 20.0), "N2 weight norm bound", "rad/s^2", 0.0, 1e6)
    w_max3: T3 = gain_field((1e4, 1e4, 1e4), "N3 weight norm bound", "kN/s", 0.0, 1e8)
    nn_speed_range: T3 = gain_field((0.5, 1.0, 1.0), "NN input range of joint speed (+-)",
                                    "rad/s", 1e-3, 100.0)
    nn_force_range: T3 = gain_field((60.0, 40.0, 40.0), "N3 input range of cylinder force (+-)",
                                    "kN", 1e-3, 1e4)
    # --- C3 (no funnel) gains, the paper's S1..S3 ----------------------------------------
    s1: T3 = gain_field((2.0, 4.0, 4.0), "C3 step-1 gain S1", "1/s", 0.0, 1e3)
    s2: T3 = gain_field((8.0, 28.0, 28.0), "C3 step-2 gain S2", "1/s", 0.0, 1e4)
    s3: T3 = gain_field((10.0, 35.0, 35.0), "C3 step-3 gain S3", "1/s", 0.0, 1e4)
    # --- filters -------------------------------------------------------------------------
    alpha2_dot: str = gain_field("reference", "how alpha2' is obtained: reference (derivative of "
                                 "alpha2 along the reference, desired compensation) or filter "
                                 "(first-order command filter, dynamic surface control)", read_only=True)
    cross_term_3: T3 = gain_field((1.0, 1.0, 1.0), "scale of the step-3 cross term (1 = exact "
                                  "cancellation as in the proof, 0 = bounded by Young's "
                                  "inequality instead)", "", 0.0, 1.0)
    speed_limit: T3 = gain_field((1.0, 1.0, 1.5), "limit of the virtual speed command alpha1",
                                 "rad/s", 0.01, 10.0)
    schedule_gains: bool = gain_field(True, "scale k_j with F_j(t)/phi_j, so the loop gain near "
                                      "zero error stays k_j/phi_j while a funnel is open",
                                      read_only=True)
    gain_cap: float = gain_field(0.3, "smallest distance to the funnel edge used in the "
                                 "transform, as a fraction of F (bounds the gain growth "
                                 "z <= 1/cap; a breach is still flagged at |e| >= F)", "", 1e-3, 0.9)
    command_filter_tau_s: float = gain_field(0.02, "command filter time constant for alpha2",
                                             "s", 1e-4, 1.0)
    observer_bandwidth: float = gain_field(15.0, "speed observer bandwidth", "rad/s", 1.0, 1e3)
    observer_input: str = gain_field("reference", "acceleration the speed observer is driven by: "
                                     "reference (robust to model error) or model (from the "
                                     "measured force)", read_only=True)
    deadband_compensation: bool = gain_field(True, "add the nominal valve deadband to the command")
    decentralized: bool = gain_field(True, "feedback per joint through its own inertia; model "
                                     "torques and the reference's inertial coupling exact",
                                     read_only=True)
    adapt: bool = gain_field(True, "run the adaptive laws (false: frozen networks)")

    def __post_init__(self) -> None:
        if self.variant not in ("C1", "C2", "C3"):
            raise ValueError(f"BacksteppingGains.variant = {self.variant!r}: must be C1, C2 or C3")
        if self.alpha2_dot not in ("reference", "filter"):
            raise ValueError(f"BacksteppingGains.alpha2_dot = {self.alpha2_dot!r}: must be "
                             "reference or filter")
        if self.observer_input not in ("reference", "model"):
            raise ValueError(f"BacksteppingGains.observer_input = {self.observer_input!r}: must be "
                             "reference or model")
        if self.nn_mode not in ("full", "residual"):
            raise ValueError(f"BacksteppingGains.nn_mode = {self.nn_mode!r}: must be full or residual")
        for f in dataclasses.fields(self):
            if isinstance(f.default, tuple):
                object.__setattr__(self, f.name, tuple(float(v) for v in getattr(self, f.name)))
                if len(getattr(self, f.name)) != 3:
                    raise ValueError(f"BacksteppingGains.{f.name} = {getattr(self, f.name)!r}: "
                                     "must have 3 values (boom, arm, bucket)")
        validate_fields(self)

    @staticmethod
    def for_variant(variant: str, **overrides: object) -> "BacksteppingGains":
        """Defaults of a variant.

        C2: the paper's constant funnel F = (0.06, 0.08) rad on e1 (0.08 for the bucket
        too); its e2, e3 funnels are C1's final widths, constant. C3: the paper's S1..S3
        (the arm's for the bucket), with learning rates by the same rule as C1's
        (Gamma = integral zero x S, the zero at 3 and 1 rad/s, leak 0.2 1/s).
        """
        base: dict[str, object] = {"variant": variant}
        if variant == "C2":
            base.update(phi0_1=(0.0, 0.0, 0.0), phi_1=(0.06, 0.08, 0.08), a_1=(0.0, 0.0, 0.0),
                        phi0_2=(0.0, 0.0, 0.0), a_2=(0.0, 0.0, 0.0),
                        phi0_3=(0.0, 0.0, 0.0), a_3=(0.0, 0.0, 0.0))
        if variant == "C3":
            s2, s3 = np.array([8.0, 28.0, 28.0]), np.array([10.0, 35.0, 35.0])
            g2, g3 = tuple(3.0 * s2), tuple(1.0 * s3)
            base.update(gamma_b2=g2, gamma_c2=g2, sigma_b2=tuple(0.2 / np.array(g2)),
                        sigma_c2=tuple(0.2 / np.array(g2)), gamma_b3=g3, gamma_c3=g3,
                        sigma_b3=tuple(0.2 / np.array(g3)), sigma_c3=tuple(0.2 / np.array(g3)))
        base.update(overrides)
        return BacksteppingGains(**base)  # type: ignore[arg-type]

    def funnels(self) -> tuple[Funnel, Funnel, Funnel]:
        return (Funnel(np.array(self.phi0_1), np.array(self.phi_1), np.array(self.a_1)),
                Funnel(np.array(self.phi0_2), np.array(self.phi_2), np.array(self.a_2)),
                Funnel(np.array(self.phi0_3), np.array(self.phi_3), np.array(self.a_3)))


def check_inputs(q: FloatArray, pressures: FloatArray, reference: Reference) -> None:
    """Raise ModelInputError unless the measurement and reference are finite and shaped."""
    for name, arr, n in (("q", q, 3), ("pressures", pressures, 6), ("reference.q", reference.q, 3),
                         ("reference.qd", reference.qd, 3), ("reference.qdd", reference.qdd, 3)):
        if np.shape(arr) != (n,):
            raise ModelInputError(f"{name}: expected {n} values, got shape {np.shape(arr)}")
    if not (np.isfinite(q).all() and np.isfinite(pressures).all() and np.isfinite(reference.q).all()
            and np.isfinite(reference.qd).all() and np.isfinite(reference.qdd).all()):
        bad = [n for n, a in (("q", q), ("pressures", pressures), ("reference.q", reference.q),
                              ("reference.qd", reference.qd), ("reference.qdd", reference.qdd))
               if not np.isfinite(a).all()]
        raise ModelInputError(f"{', '.join(bad)}: not finite")


class BacksteppingController:
    """C1 / C2 / C3; see the module docstring. Implements controllers.base.Controller."""

    def __init__(self, gains: BacksteppingGains, model: NominalModel) -> None:
        self.gains = gains
        self.name = gains.variant
        self.model = model
        g = gains
        self._funnels_nominal = g.funnels()
        self._funnels = self._funnels_nominal
        # Lyapunov weights c_j = c_{j-1} (phi_j / phi_{j-1})^2 (see the module docstring)
        self._c2 = (np.array(g.phi_2) / np.array(g.phi_1)) ** 2
        self._c3 = self._c2 * (np.array(g.phi_3) / np.array(g.phi_2)) ** 2
        self._phi = (np.array(g.phi_1), np.array(g.phi_2), np.array(g.phi_3))
        m = model.machine
        lo, hi = m.q_lower, m.q_upper
        spd = np.array(g.nn_speed_range)
        fr = np.array(g.nn_force_range)
        self.nn2 = RBFNetworks(np.stack([lo, -spd], 1), np.stack([hi, spd], 1),
                               np.array(g.gamma_b2), np.array(g.sigma_b2), np.array(g.gamma_c2),
                               np.array(g.sigma_c2), np.array(g.w_max2))
        self.nn3 = RBFNetworks(np.stack([-spd, -fr], 1), np.stack([spd, fr], 1),
                               np.array(g.gamma_b3), np.array(g.sigma_b3), np.array(g.gamma_c3),
                               np.array(g.sigma_c3), np.array(g.w_max3))
        self.observer = JointObserver(g.observer_bandwidth)
        self._u_max = m.hydraulics.u_max_V
        self._v_max = np.array(g.speed_limit)
        self._q_lo, self._q_hi = m.q_lower, m.q_upper
        self._deadband = m.hydraulics.deadband_V if g.deadband_compensation else 0.0
        self.reset()

    # ------------------------------------------------------------------ state
    def reset(self) -> None:
        self.nn2.reset()
        self.nn3.reset()
        self.observer.reset()
        self._alpha2_f: FloatArray | None = None
        self._t0 = 0.0
        self._funnels = self._funnels_nominal
        self._restart_pending = True
        self._alpha2_ref_prev: FloatArray | None = None
        self._widen = [False, False, False]
        self._u_last = np.zeros(3)

    def restart_funnel(self, t: float) -> None:
        """Restart the funnel clock at ``t``; the next step widens it around its errors."""
        self._t0 = float(t)
        self._restart_pending = True

    # ------------------------------------------------------------------ step
    def step(self, t: float, dt: float, measurement: ControllerInput,
             reference: Reference) -> ControlOutput:
        g = self.gains
        if not (math.isfinite(dt) and dt > 0.0):
            raise ModelInputError(f"dt = {dt!r}: must be finite and > 0")
        q_m = np.asarray(measurement.q, dtype=float)
        p_m = np.asarray(measurement.pressures, dtype=float)
        check_inputs(q_m, p_m, reference)
        v_m = None if measurement.qd is None else np.asarray(measurement.qd, dtype=float)
        model = self.model
        force = model.force_kN(p_m)
        # --- state estimate: observer driven by the model's acceleration for the measured force
        if g.observer_input == "model" and self.observer.initialized:
            a_obs = model.accel_from_force(self.observer.q, self.observer.v, force)
        elif g.observer_input == "model":
            a_obs = np.zeros(3)
        else:
            a_obs = np.asarray(reference.qdd, dtype=float)
        x1, x2 = self.observer.update(q_m, a_obs, dt, v_m)
        x1 = np.minimum(np.maximum(x1, self._q_lo), self._q_hi)
        # Model terms that depend on speed are evaluated at the reference speed (desired
        # compensation, Yao et al. 2000): fed by the estimated speed, the G3 term cancels the
        # oil spring's own feedback with a delayed signal and excites the bucket's hydraulic
        # mode (about 50 Hz, at the Nyquist rate of a 100 Hz loop).
        full = g.nn_mode == "full"
        terms = model.terms(x1, reference.qd, p_m, reference.qdd)
        G3n = np.zeros(3) if full else terms.G3
        x3 = terms.force_kN
        tf = t - self._t0
        c3 = g.variant == "C3"
        # --- step 1
        e1 = x1 - reference.q
        if self._restart_pending:
            self._restart_pending = False
            self._widen = [True, True, True]
            self._funnels = self._funnels_nominal
            self._alpha2_f = None
            self._alpha2_ref_prev = None
        F1, dF1, ddF1 = self._funnel(0, e1).bound(tf)
        if c3:
            s1 = np.array(g.s1)
            z1, rho1, D1 = e1, np.ones(3), np.ones(3)
            alpha1 = reference.qd - s1 * e1
            e1dot = x2 - reference.qd
            alpha1_dot = reference.qdd - s1 * e1dot
            breach1 = np.zeros(3, dtype=bool)
        else:
            fs1 = transform(e1, F1, dF1, g.gain_cap)
            z1, rho1, D1 = fs1.z, fs1.rho, fs1.D
            r1 = dF1 / F1
            k1 = np.array(g.k1) * (F1 / self._phi[0] if g.schedule_gains else 1.0)
            alpha1 = np.minimum(np.maximum(reference.qd + r1 * e1 - k1 * z1, -self._v_max), self._v_max)
            e1dot = x2 - reference.qd
            z1dot = rho1 * (e1dot - r1 * e1)
            r1dot = (ddF1 * F1 - dF1 * dF1) / (F1 * F1)
            k1dot = np.array(g.k1) * dF1 / self._phi[0] if g.schedule_gains else np.zeros(3)
            alpha1_dot = reference.qdd + r1dot * e1 + r1 * e1dot - k1 * z1dot - k1dot * z1
            breach1 = fs1.breached
        # --- step 2
        e2 = x2 - alpha1
        F2, dF2, _ = self._funnel(1, e2).bound(tf)
        if c3:
            z2, rho2, D2 = e2, np.ones(3), np.ones(3)
            fb2 = -np.array(g.s2) * z2 - z1
            breach2 = np.zeros(3, dtype=bool)
        else:
            fs2 = transform(e2, F2, dF2, g.gain_cap)
            z2, rho2, D2 = fs2.z, fs2.rho, fs2.D
            fb2 = -np.array(g.k2) * (F2 / self._phi[1] if g.schedule_gains else 1.0) * z2 + (dF2 / F2) * e2 - (rho1 * D2 / (self._c2 * rho2)) * z1
            breach2 = fs2.breached
        N2 = self.nn2.evaluate(np.stack([x1, x2], 1))
        # alpha1' = qdd_ref + its feedback part; the model part is coupled exactly
        alpha2 = terms.H2_solve(fb2 - N2 + (alpha1_dot - reference.qdd), g.decentralized,
                                full, reference.qdd)
        tau_c = g.command_filter_tau_s
        if g.alpha2_dot == "filter":
            # command filter (exact under a zero-order hold) for alpha2 and its derivative
            if self._alpha2_f is None:
                self._alpha2_f = alpha2.copy()
            alpha2_f_dot = (alpha2 - self._alpha2_f) / tau_c
            alpha2_f = self._alpha2_f
        else:
            # desired compensation: differentiate alpha2 along the reference (smooth,
            # noise-free); its feedback parts enter e3 but are not differentiated
            a2_ref = model.reference_force_kN(reference.q, reference.qd, reference.qdd, full)
            alpha2_f_dot = (np.zeros(3) if self._alpha2_ref_prev is None
                            else (a2_ref - self._alpha2_ref_prev) / dt)
            self._alpha2_ref_prev = a2_ref
            alpha2_f = alpha2
        # --- step 3
        e3 = x3 - alpha2_f
        F3, dF3, _ = self._funnel(2, e3).bound(tf)
        cross3 = terms.H2_T(rho2 * z2, decoupled=g.decentralized)
        if c3:
            z3, rho3 = e3, np.ones(3)
            fb3 = -np.array(g.s3) * z3 - cross3
            breach3 = np.zeros(3, dtype=bool)
        else:
            fs3 = transform(e3, F3, dF3, g.gain_cap)
            z3, rho3, D3 = fs3.z, fs3.rho, fs3.D
            fb3 = -np.array(g.k3) * (F3 / self._phi[2] if g.schedule_gains else 1.0) * z3 + (dF3 / F3) * e3 - np.array(g.cross_term_3) * (self._c2 * D3 / (self._c3 * rho3)) * cross3
            breach3 = fs3.breached
        N3 = self.nn3.evaluate(np.stack([x2, x3], 1))
        num = fb3 - N3 - G3n + alpha2_f_dot
        H3 = model.H3(np.sign(num), p_m, terms)
        u_raw = num / H3
        u = u_raw + self._deadband * np.tanh(u_raw / 0.05)
        u = np.minimum(np.maximum(u, -self._u_max), self._u_max)
        saturated = np.abs(u) >= self._u_max
        # --- adaptation and filter update (after the command is formed)
        if g.adapt:
            self.nn2.adapt(rho2 * z2, dt, enabled=~saturated)
            self.nn3.adapt(rho3 * z3, dt, enabled=~saturated)
        if g.alpha2_dot == "filter":
            self._alpha2_f = alpha2_f + (1.0 - math.exp(-dt / tau_c)) * (alpha2 - alpha2_f)
        self._u_last = u
        # --- breach of the controller's own funnels (C1/C2), and C1's e1 funnel for stats
        breach = None
        for step_no, b, err, bound in ((1, breach1, e1, F1), (2, breach2, e2, F2), (3, breach3, e3, F3)):
            if np.any(b):
                j = int(np.argmax(b))
                breach = FunnelBreach(step_no, j, float(err[j]), float(bound[j]))
                break
        F1_c1 = C1_F1.bound(tf)[0]
        signals = {"e1": e1, "F1": F1 if not c3 else F1_c1, "F1_C1": F1_c1, "e2": e2, "F2": F2,
                   "e3": e3, "F3": F3, "z1": z1, "z2": z2, "z3": z3, "alpha1": alpha1,
                   "alpha2": alpha2_f, "nn2": N2, "nn3": N3, "q_est": x1, "qd_est": x2,
                   "force_kN": x3, "u_raw": u_raw}
        return ControlOutput(u=u, signals=signals, breach=breach)

    def _funnel(self, j: int, e: FloatArray) -> Funnel:
        """Funnel j; at the first step after a restart it is opened around the error e
        (contract: "if the error at that moment is outside F(0), the funnel opens wider")."""
        if self._widen[j]:
            funnels = list(self._funnels)
            funnels[j] = funnels[j].widened_to_contain(e)
            self._funnels = tuple(funnels)  # type: ignore[assignment]
            self._widen[j] = False
        return self._funnels[j]
