# SPDX-License-Identifier: Apache-2.0
r"""Adaptive funnel backstepping (Li & Qi 2025, section 3) and its two comparisons.

Per joint, with errors :math:`e_1 = x_1 - x_{1d}`, :math:`e_2 = x_2 - \alpha_1`,
:math:`e_3 = x_3 - \bar\alpha_2` and the funnel transform :math:`z_j = e_j/(F_j - |e_j|)`,
:math:`\rho_j = F_j/D_j^2`, :math:`D_j = F_j - |e_j|` (:mod:`exca_funnel_control.control.funnel`):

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
* :math:`x_2` is the observer's estimate (:mod:`exca_funnel_control.control.observer`),
  :math:`x_3` the force from the measured pressures (in kN), :math:`x_1` the observer's
  filtered angle.
* the sample's age :math:`\tau = t - t_{sample}` (``ControllerInput.t_sample``, the joint
  state's ``header.stamp``; at most ``sample_age_max_s``) is predicted over before the
  law uses the state: :math:`x_1 + \tau x_2 + \tfrac{\tau^2}{2}\ddot x_{1d}`,
  :math:`x_2 + \tau\ddot x_{1d}`, and :math:`x_3 + \tau(G_3^{nom} + H_3 u_{k-1})` with
  the previous command: a sample that is a sensor period old costs the arm's force loop
  its margin (test_closed_loop.py measures what the prediction saves).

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
from dataclasses import dataclass
import itertools
import math
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from exca_funnel_control.control.funnel import bound1, Funnel, transform1, widened1
from exca_funnel_control.control.nominal import NominalModel
from exca_funnel_control.control.observer import JointObserver
from exca_funnel_control.control.rbf import RBFNetworks
from exca_funnel_control.model.dynamics import ModelInputError
from exca_funnel_control.model.hydraulics import deadband_inverse
from exca_funnel_control.model.types import (
    ControllerInput,
    ControlOutput,
    FunnelBreach,
    gain_field,
    Reference,
    validate_fields,
)

FloatArray = NDArray[np.float64]
T3 = tuple[float, float, float]

#: C1's funnel on e1 (rad), used for the breach count of every controller
C1_F1 = Funnel(phi0=np.array([0.15, 0.2, 0.2]), phi=np.array([0.06, 0.08, 0.08]),
               a=np.array([3.2, 3.2, 3.2]))


@dataclass(frozen=True)
class BacksteppingGains:
    """Gains of C1/C2/C3 (per joint: boom, arm, bucket). Defaults: docs/model.md, "gains"."""

    variant: str = gain_field("C1", "C1 (exponential funnels), C2 (constant), C3 (none)",
                              read_only=True)
    nn_mode: str = gain_field("residual", "full: NNs learn all of G2, G3 (paper); residual: "
                              "NNs learn what the nominal model leaves", read_only=True)
    # --- funnels (C1 exponential; C2 constant) ----------------------------------------
    # F1 keeps the paper's shape (phi0/phi = 2.5, decay 3.2 1/s) with the final width of the
    # paper's C2 funnel, 0.06 / 0.08 rad, instead of its 0.04 rad: the funnel's gain grows as
    # rho = F / (F - |e|)^2, and on the machines of the envelope the errors reach 0.5-1 deg,
    # 25-40 % of a 0.04 rad funnel, where that growth (1.8-2.8 x) ate the position loop's
    # margin (docs/model.md, "gain rule"). F2 and F3 keep the paper's shape (phi0/phi = 1.375 and 1.9, decay
    # 3.2 and 0.5 1/s) with widths sized to this bench: the paper's 0.16 rad/s and 20 kN
    # are inside the errors that the arm's overrunning load and the deviating plant cause,
    # and a discrete funnel near its edge is a high-gain loop (docs/model.md, "funnels").
    phi0_1: T3 = gain_field((0.15, 0.2, 0.2), "funnel 1 opening phi0", "rad", 0.0, 10.0)
    phi_1: T3 = gain_field((0.06, 0.08, 0.08), "funnel 1 final width phi", "rad", 1e-4, 10.0)
    a_1: T3 = gain_field((3.2, 3.2, 3.2), "funnel 1 decay rate", "1/s", 0.0, 100.0)
    phi0_2: T3 = gain_field((1.375, 2.0625, 4.125), "funnel 2 opening", "rad/s", 0.0, 100.0)
    phi_2: T3 = gain_field((1.0, 1.5, 3.0), "funnel 2 final width", "rad/s", 1e-4, 100.0)
    a_2: T3 = gain_field((3.2, 3.2, 3.2), "funnel 2 decay rate", "1/s", 0.0, 100.0)
    phi0_3: T3 = gain_field((152.0, 152.0, 152.0), "funnel 3 opening", "kN", 0.0, 1e4)
    phi_3: T3 = gain_field((80.0, 80.0, 80.0), "funnel 3 final width", "kN", 1e-3, 1e4)
    a_3: T3 = gain_field((0.5, 0.5, 0.5), "funnel 3 decay rate", "1/s", 0.0, 100.0)
    # --- backstepping gains: k_j = (loop gain in 1/s) x phi_j --------------------------
    # k1 by the gain rule (control/tuning.py): a third of the lowest hydraulic frequency
    # of the envelope (13.0, 8.8 rad/s for boom and arm: soft oil, heavy links, 100 kg, the
    # arm's cap cavitating), loop gains 4.3 and 2.9 1/s; the bucket, whose 50 rad/s allows
    # more, at 2/3 of its speed loop (13.3 1/s). make_controller recomputes k1 for another
    # machine file; test_tuning holds these to the rule. Speed and force loops (7, 14, 20)
    # and (30, 35, 30) 1/s, chosen on the training plants (docs/campaign.md, "margin"): a
    # force loop well above the joint's hydraulic frequency damps it; the boom's at 10 1/s,
    # just below its 13-28 rad/s, drove it into a growing 2 Hz oscillation on soft oil.
    k1: T3 = gain_field((0.26, 0.23, 1.07), "step-1 gain (loop gain k1/F1)", "rad/s", 0.0, 1e3)
    k2: T3 = gain_field((7.0, 21.0, 60.0), "step-2 gain (loop gain k2/F2)", "rad/s^2", 0.0, 1e4)
    k3: T3 = gain_field((2400.0, 2800.0, 2400.0), "step-3 gain (loop gain k3/F3)", "kN/s", 0.0,
                        1e6)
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
    # 30 rad/s: with the drive of the reference acceleration, the estimate lags any motion
    # the reference does not predict as a third-order filter of this bandwidth; at 15 rad/s
    # it lagged the cavitating arm's 2-3 Hz mode by 60-90 deg, which turned the speed loop's
    # damping into a push (docs/model.md, "gain rule").
    observer_bandwidth: float = gain_field(30.0, "speed observer bandwidth", "rad/s", 1.0, 1e3)
    observer_input: str = gain_field("reference", "acceleration the speed observer is driven by: "
                                     "reference (robust to model error) or model (from the "
                                     "measured force)", read_only=True)
    observer_model_weight: T3 = gain_field(
        (0.0, 0.0, 0.0), "per joint, how much of the speed observer's drive is the model's "
        "acceleration for the measured force (1) rather than the reference acceleration (0); "
        "observer_input model sets 1 for every joint", "", 0.0, 1.0)
    # 1: the chamber at tank always counts, so H3 is overestimated under cavitation (the
    # force loop slows there, the safe side); with 0 the weight swung with the 0.07 MPa
    # pressure noise around tank pressure and the valve command with it (docs/model.md).
    cavitation_weight_floor: float = gain_field(
        1.0, "least weight of a chamber that is being filled at tank pressure (cavitating) in "
        "G3 and H3 (NominalModel.live1): 0 drops it out, 1 always counts it in full", "",
        0.0, 1.0, read_only=True)
    deadband_compensation: bool = gain_field(True, "add the nominal valve deadband to the command")
    # 0.05 V for the configured deadband, which a real valve may miss by +-0.05 V or more
    # (README "Before C1 runs a machine"); 0.01 V once the ramp test has measured it
    # (its estimates scatter by about 0.01 V: docs/commissioning.md).
    deadband_smoothing_V: float = gain_field(0.05, "width w of the smooth deadband inverse "
                                             "u = v + d tanh(v / w)", "V", 1e-3, 1.0)
    decentralized: bool = gain_field(True, "feedback per joint through its own inertia; model "
                                     "torques and the reference's inertial coupling exact",
                                     read_only=True)
    adapt: bool = gain_field(True, "run the adaptive laws (false: frozen networks)")
    # 20 ms: four sensor periods, two control periods. A joint state is stale (0 V) at the
    # node's stale_timeout (50 ms) anyway; beyond a few periods the prediction is a guess.
    sample_age_max_s: float = gain_field(0.02, "largest sample age the state is predicted "
                                         "over, from the sample's time to the step's "
                                         "(0 = use samples as they are)", "s", 0.0, 0.1)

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


def _floats(name: str, value: FloatArray, n: int) -> list[float]:
    arr = value if isinstance(value, np.ndarray) and value.dtype == np.float64 else \
        np.asarray(value, dtype=float)
    if arr.shape != (n,):
        raise ModelInputError(f"{name}: expected {n} values, got shape {arr.shape}")
    return arr.tolist()


def check_inputs(q: FloatArray, pressures: FloatArray,
                 reference: Reference) -> tuple[list[float], list[float], list[list[float]]]:
    """The measurement and reference as lists of floats (q, pressures, [q_r, qd_r, qdd_r]).

    Raises ModelInputError unless every one is finite and has its length.
    """
    named = (("q", q, 3), ("pressures", pressures, 6), ("reference.q", reference.q, 3),
             ("reference.qd", reference.qd, 3), ("reference.qdd", reference.qdd, 3))
    lists = [_floats(name, arr, n) for name, arr, n in named]
    if not all(map(math.isfinite, itertools.chain.from_iterable(lists))):
        bad = [nm for (nm, _, _), vals in zip(named, lists) if not all(map(math.isfinite, vals))]
        raise ModelInputError(f"{', '.join(bad)}: not finite")
    return lists[0], lists[1], lists[2:]


class NetworkView(NamedTuple):
    """One law's three networks: weights (3, 36) and offsets (3,)."""

    W: FloatArray
    eps: FloatArray


#: names of the 3-vectors in ControlOutput.signals, in the order the step forms them
SIGNALS = ("e1", "F1", "F1_C1", "e2", "F2", "e3", "F3", "z1", "z2", "z3", "alpha1", "alpha2",
           "nn2", "nn3", "q_est", "qd_est", "force_kN", "u_raw")


class BacksteppingController:
    """C1 / C2 / C3; see the module docstring. Implements model.types.Controller.

    The step is scalar code, joint by joint, on lists of three floats: on 3-vectors numpy
    costs more than it saves (docs/benchmarks.md). The networks stay numpy, one bank of
    six (N2 and N3 of the three joints, 6 x 36 weights).
    """

    def __init__(self, gains: BacksteppingGains, model: NominalModel) -> None:
        self.gains = gains
        self.name = gains.variant
        self.model = model
        g = gains
        self._funnels_nominal = g.funnels()
        # Lyapunov weights c_j = c_{j-1} (phi_j / phi_{j-1})^2 (see the module docstring)
        self._c2 = [(p2 / p1) ** 2 for p1, p2 in zip(g.phi_1, g.phi_2)]
        self._c3 = [c2 * (p3 / p2) ** 2 for c2, p2, p3 in zip(self._c2, g.phi_2, g.phi_3)]
        m = model.machine
        lo, hi = m.q_lower, m.q_upper
        spd = np.array(g.nn_speed_range)
        fr = np.array(g.nn_force_range)
        # one bank of six networks: rows 0-2 N2 (inputs x1, x2), rows 3-5 N3 (x2, x3)
        self.nn = RBFNetworks(np.vstack([np.stack([lo, -spd], 1), np.stack([-spd, -fr], 1)]),
                              np.vstack([np.stack([hi, spd], 1), np.stack([spd, fr], 1)]),
                              np.array(g.gamma_b2 + g.gamma_b3), np.array(g.sigma_b2 + g.sigma_b3),
                              np.array(g.gamma_c2 + g.gamma_c3), np.array(g.sigma_c2 + g.sigma_c3),
                              np.array(g.w_max2 + g.w_max3))
        self.observer = JointObserver(g.observer_bandwidth)
        self._u_max = m.hydraulics.u_max_V
        self._q_lo, self._q_hi = m.q_lower.tolist(), m.q_upper.tolist()
        self._deadband = m.hydraulics.deadband_V if g.deadband_compensation else 0.0
        self._c1_f1 = C1_F1.params()
        self.reset()

    @property
    def nn2(self) -> NetworkView:
        """N2's weights and offsets (rows 0-2 of the bank), read-only view."""
        return NetworkView(self.nn.W[:3], self.nn.eps[:3])

    @property
    def nn3(self) -> NetworkView:
        """N3's weights and offsets (rows 3-5 of the bank), read-only view."""
        return NetworkView(self.nn.W[3:], self.nn.eps[3:])

    # ------------------------------------------------------------------ state
    def reset(self) -> None:
        self.nn.reset()
        self.observer.reset()
        self._alpha2_f: list[float] | None = None
        self._t0 = 0.0
        self._restart_pending = True
        self._alpha2_ref_prev: list[float] | None = None
        self._u_prev: list[float] | None = None
        self._fp = [f.params() for f in self._funnels_nominal]   # per funnel, per joint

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
        q_m, p_m, (q_r, qd_r, qdd_r) = check_inputs(measurement.q, measurement.pressures,
                                                    reference)
        v_m = None if measurement.qd is None else np.asarray(measurement.qd, dtype=float).tolist()
        model = self.model
        # --- state estimate: observer driven by the reference acceleration, or by the
        # model's acceleration for the measured force
        w_obs = (1.0, 1.0, 1.0) if g.observer_input == "model" else g.observer_model_weight
        if any(w_obs):
            a_mod = (model.accel_from_force(self.observer.q, self.observer.v, model.force_kN(p_m))
                     if self.observer.initialized else [0.0, 0.0, 0.0])
            a_obs = [w_obs[j] * a_mod[j] + (1.0 - w_obs[j]) * qdd_r[j] for j in range(3)]
        else:
            a_obs = qdd_r
        x1, x2 = self.observer.update(q_m, a_obs, dt, v_m)
        # the sample's age: predict the state from the sample's time to the step's
        t_s = measurement.t_sample
        age = 0.0 if t_s is None else min(max(t - t_s, 0.0), g.sample_age_max_s)
        if age > 0.0:
            hh = 0.5 * age * age
            x1 = [x1[j] + age * x2[j] + hh * a_obs[j] for j in range(3)]
            x2 = [x2[j] + age * a_obs[j] for j in range(3)]
        x1 = [min(max(x1[j], self._q_lo[j]), self._q_hi[j]) for j in range(3)]
        # Model terms that depend on speed are evaluated at the reference speed (desired
        # compensation, Yao et al. 2000): fed by the estimated speed, the G3 term cancels the
        # oil spring's own feedback with a delayed signal and excites the bucket's hydraulic
        # mode (about 50 Hz, at the Nyquist rate of a 100 Hz loop).
        full = g.nn_mode == "full"
        terms = model.terms(x1, qd_r, p_m, qdd_r)
        x3 = terms.force_kN
        u_prev = self._u_prev
        H3_prev: tuple[list[bool], list[float]] | None = None   # (directions, H3) for reuse
        if age > 0.0 and u_prev is not None:
            ways = [v >= 0.0 for v in u_prev]
            H3_prev = (ways, model.H3(ways, p_m, terms))
            x3 = [x3[j] + age * (terms.G3[j] + H3_prev[1][j] * u_prev[j]) for j in range(3)]
        tf = t - self._t0
        c3 = g.variant == "C3"
        sched = g.schedule_gains
        cap = g.gain_cap
        if self._restart_pending:
            # contract: "if the error at that moment is outside F(0), the funnel opens
            # wider": each funnel opens around its error as the step first forms it
            self._restart_pending = False
            widen = True
            self._fp = [f.params() for f in self._funnels_nominal]
            self._alpha2_f = None
            self._alpha2_ref_prev = None
        else:
            widen = False
        fp1, fp2, fp3 = self._fp
        exp = math.exp
        N = self.nn.evaluate(list(zip(x1 + x2, x2 + x3)))   # rows: (x1, x2) x 3, (x2, x3) x 3
        N2, N3 = N[:3], N[3:]
        breached = [[False] * 3 for _ in range(3)]
        # --- steps 1 and 2, joint by joint
        acc_fb = [0.0, 0.0, 0.0]        # H2 alpha2 - (reference acceleration - G2), rad/s^2
        rz2 = [0.0, 0.0, 0.0]           # rho2 z2: N2's excitation and the step-3 cross term
        out12 = []                      # (e1, F1, e2, F2, z1, z2, alpha1) per joint
        for j in range(3):
            e1 = x1[j] - q_r[j]
            e1dot = x2[j] - qd_r[j]
            if widen:
                fp1[j] = self._opened(fp1[j], e1)
            phi0, phi, a = fp1[j]
            ex = phi0 * exp(-a * tf) if tf > 0.0 else phi0
            # F1 = phi0 e^{-a t} + phi: funnel.bound1, inlined here and for F2, F3 (nine
            # calls a step would cost more than the formula)
            F1, dF1, ddF1 = ex + phi, -a * ex, a * a * ex
            if c3:
                s1 = g.s1[j]
                z1, rho1 = e1, 1.0
                alpha1 = qd_r[j] - s1 * e1
                a1dot_fb = -s1 * e1dot                   # alpha1' - qdd_r
            else:
                z1, rho1, D1, breached[0][j] = transform1(e1, F1, cap)
                r1 = dF1 / F1
                k1 = g.k1[j] * (F1 / g.phi_1[j] if sched else 1.0)
                k1dot = g.k1[j] * dF1 / g.phi_1[j] if sched else 0.0
                alpha1 = min(max(qd_r[j] + r1 * e1 - k1 * z1, -g.speed_limit[j]), g.speed_limit[j])
                z1dot = rho1 * (e1dot - r1 * e1)
                r1dot = (ddF1 * F1 - dF1 * dF1) / (F1 * F1)
                a1dot_fb = r1dot * e1 + r1 * e1dot - k1 * z1dot - k1dot * z1
            e2 = x2[j] - alpha1
            if widen:
                fp2[j] = self._opened(fp2[j], e2)
            phi0, phi, a = fp2[j]
            ex = phi0 * exp(-a * tf) if tf > 0.0 else phi0
            F2, dF2 = ex + phi, -a * ex
            if c3:
                z2, rho2 = e2, 1.0
                fb2 = -g.s2[j] * z2 - z1
            else:
                z2, rho2, D2, breached[1][j] = transform1(e2, F2, cap)
                k2 = g.k2[j] * (F2 / g.phi_2[j] if sched else 1.0)
                fb2 = -k2 * z2 + (dF2 / F2) * e2 - (rho1 * D2 / (self._c2[j] * rho2)) * z1
            acc_fb[j] = fb2 - N2[j] + a1dot_fb
            rz2[j] = rho2 * z2
            out12.append((e1, F1, e2, F2, z1, z2, alpha1))
        # alpha1' = qdd_ref + its feedback part; the model part is coupled exactly
        alpha2 = terms.H2_solve(acc_fb, g.decentralized, full, qdd_r)
        tau_c = g.command_filter_tau_s
        if g.alpha2_dot == "filter":
            # command filter (exact under a zero-order hold) for alpha2 and its derivative
            if self._alpha2_f is None:
                self._alpha2_f = list(alpha2)
            alpha2_f = self._alpha2_f
            alpha2_f_dot = [(alpha2[j] - alpha2_f[j]) / tau_c for j in range(3)]
        else:
            # desired compensation: differentiate alpha2 along the reference (smooth,
            # noise-free); its feedback parts enter e3 but are not differentiated
            a2_ref = model.reference_force_kN(q_r, qd_r, qdd_r, full)
            prev = self._alpha2_ref_prev
            alpha2_f_dot = ([0.0, 0.0, 0.0] if prev is None
                            else [(a2_ref[j] - prev[j]) / dt for j in range(3)])
            self._alpha2_ref_prev = a2_ref
            alpha2_f = alpha2
        cross3 = terms.H2_T(rz2, decoupled=g.decentralized)
        # --- step 3, joint by joint
        num = [0.0, 0.0, 0.0]           # H3 u (kN/s)
        rz3 = [0.0, 0.0, 0.0]
        out3 = []                       # (e3, F3, z3) per joint
        for j in range(3):
            e3 = x3[j] - alpha2_f[j]
            if widen:
                fp3[j] = self._opened(fp3[j], e3)
            phi0, phi, a = fp3[j]
            ex = phi0 * exp(-a * tf) if tf > 0.0 else phi0
            F3, dF3 = ex + phi, -a * ex
            if c3:
                z3, rho3 = e3, 1.0
                fb3 = -g.s3[j] * z3 - cross3[j]
            else:
                z3, rho3, D3, breached[2][j] = transform1(e3, F3, cap)
                k3 = g.k3[j] * (F3 / g.phi_3[j] if sched else 1.0)
                fb3 = (-k3 * z3 + (dF3 / F3) * e3
                       - g.cross_term_3[j] * (self._c2[j] * D3 / (self._c3[j] * rho3)) * cross3[j])
            num[j] = fb3 - N3[j] - (0.0 if full else terms.G3[j]) + alpha2_f_dot[j]
            rz3[j] = rho3 * z3
            out3.append((e3, F3, z3))
        # --- the valve command: u = num / H3, the deadband added, within the valve range
        ways = [v >= 0.0 for v in num]
        # the same directions as the previous command: H3 is the one the prediction used
        H3 = H3_prev[1] if H3_prev is not None and H3_prev[0] == ways else \
            model.H3(ways, p_m, terms)
        u_max, deadband = self._u_max, self._deadband
        u_raw = [num[j] / H3[j] for j in range(3)]
        w = g.deadband_smoothing_V
        u = [min(max(deadband_inverse(v, deadband, w), -u_max), u_max) for v in u_raw]
        free = [abs(v) < u_max for v in u]      # not saturated: the networks may adapt
        # the opening this command asks for past the deadband, as the next step predicts it
        self._u_prev = [min(max(v, -u_max), u_max) for v in u_raw]
        # --- adaptation and filter update (after the command is formed)
        if g.adapt:
            self.nn.adapt(rz2 + rz3, dt, enabled=free + free)
        if g.alpha2_dot == "filter":
            f = 1.0 - math.exp(-dt / tau_c)
            self._alpha2_f = [alpha2_f[j] + f * (alpha2[j] - alpha2_f[j]) for j in range(3)]
        # --- breach of the controller's own funnels (C1/C2); C1's e1 funnel for the stats
        e1s, F1s, e2s, F2s, z1s, z2s, alpha1s = zip(*out12)
        e3s, F3s, z3s = zip(*out3)
        breach = None
        for step_no, flags, err, bound in ((1, breached[0], e1s, F1s), (2, breached[1], e2s, F2s),
                                           (3, breached[2], e3s, F3s)):
            if True in flags:
                j = flags.index(True)
                breach = FunnelBreach(step_no, j, err[j], bound[j])
                break
        F1_c1 = [bound1(p0, p, a, tf)[0] for p0, p, a in self._c1_f1]
        rows = np.array((e1s, F1_c1 if c3 else F1s, F1_c1, e2s, F2s, e3s, F3s, z1s, z2s, z3s,
                         alpha1s, alpha2_f, N2, N3, x1, x2, x3, u_raw))
        return ControlOutput(u=np.array(u), signals=dict(zip(SIGNALS, rows)), breach=breach)

    def _opened(self, fp: tuple[float, float, float], e: float) -> tuple[float, float, float]:
        """One joint's funnel (phi0, phi, a) opened around the error e (a restart)."""
        phi0, phi, a = fp
        phi0, a = widened1(phi0, phi, a, e)
        return phi0, phi, a

    # ------------------------------------------------------------------ run-time gains
    #: gains whose change moves the RBF centres: the weights then belong to other inputs
    NN_LAYOUT_GAINS = ("nn_speed_range", "nn_force_range", "nn_mode")
    #: gains that shape the funnels: the funnels restart (open around the errors) with them
    FUNNEL_GAINS = tuple(f"{name}_{j}" for j in (1, 2, 3) for name in ("phi0", "phi", "a"))

    def with_gains(self, gains: BacksteppingGains, t: float
                   ) -> tuple["BacksteppingController", list[str]]:
        """A controller with ``gains`` that keeps this one's learned state where it still
        means something, as control_toolbox's PID keeps its integrator when its gains
        change (the ROS node calls it on ``ros2 param set``; this one is left as it was).

        Kept: the networks' weights and offsets (learning rates, leaks and norm bounds act
        from the next step), the speed observer's state (its new bandwidth from the next
        step), the command filter, the last command and the funnel clock. Reset, and named
        in the returned list: the weights when :attr:`NN_LAYOUT_GAINS` change (the RBF
        centres move); the funnels, restarted at ``t`` (s) as at a new trajectory, when
        :attr:`FUNNEL_GAINS` change.

        Returns
        -------
        controller, reset
            The new controller, and what of the state was reset (empty: all kept).
        """
        if gains.variant != self.gains.variant:
            raise ValueError(f"with_gains: variant {gains.variant!r} differs from "
                             f"{self.gains.variant!r} (build a new controller instead)")
        new = BacksteppingController(gains, self.model)
        reset: list[str] = []
        if all(getattr(gains, f) == getattr(self.gains, f) for f in self.NN_LAYOUT_GAINS):
            new.nn.W[:] = self.nn.W
            new.nn._eps = list(self.nn._eps)
            new.nn.X[:] = self.nn.X
        else:
            reset.append("the network weights (nn_speed_range / nn_force_range move the "
                         "RBF centres)")
        new.observer = observer_like(self.observer, gains.observer_bandwidth)
        new._alpha2_f = None if self._alpha2_f is None else list(self._alpha2_f)
        new._alpha2_ref_prev = (None if self._alpha2_ref_prev is None
                                else list(self._alpha2_ref_prev))
        new._u_prev = None if self._u_prev is None else list(self._u_prev)
        if all(getattr(gains, f) == getattr(self.gains, f) for f in self.FUNNEL_GAINS):
            new._t0, new._restart_pending = self._t0, self._restart_pending
            new._fp = [list(fp) for fp in self._fp]
        else:
            new.restart_funnel(t)
            reset.append(f"the funnels (restarted at t = {t:.3f} s around the errors)")
        return new, reset


def observer_like(old: JointObserver, bandwidth_rad_s: float) -> JointObserver:
    """A speed observer of ``bandwidth_rad_s`` in ``old``'s state (q, v, d estimates); its
    gains follow from the bandwidth at the next update. For ``with_gains``."""
    new = JointObserver(bandwidth_rad_s)
    new.initialized = old.initialized
    new._q, new._v, new._d = list(old._q), list(old._v), list(old._d)
    return new
