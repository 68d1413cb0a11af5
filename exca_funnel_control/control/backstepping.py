# SPDX-License-Identifier: Apache-2.0
r"""Adaptive funnel backstepping (Li & Qi 2025, section 3) and its two comparisons.

Per joint, with errors :math:`e_1 = x_1 - x_{1d}`, :math:`e_2 = x_2 - \alpha_1`,
:math:`e_3 = x_3 - \alpha_2` and the funnel transform :math:`z_j = e_j/(F_j - |e_j|)`,
:math:`\rho_j = F_j/D_j^2`, :math:`D_j = F_j - |e_j|` (:mod:`exca_funnel_control.control.funnel`):

.. math::

    \alpha_1 &= \dot x_{1d} + \frac{\dot F_1}{F_1} e_1 - k_1 z_1 \\
    H_2\alpha_2 &= -k_2 z_2 - \hat N_2 - G_2^{nom} + \dot\alpha_1 + \frac{\dot F_2}{F_2} e_2
                  - \frac{\rho_1 D_2}{c_2 \rho_2} z_1 \\
    H_3 u &= -k_3 z_3 - \hat N_3 - G_3^{nom} + \dot\alpha_2 + \frac{\dot F_3}{F_3} e_3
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
* :math:`\dot\alpha_2` by desired compensation (``alpha2_dot = "reference"``, the default):
  the derivative of :math:`\alpha_2` with every error zero, i.e. of the forces the model
  needs for the reference motion, differenced over the period; :math:`\alpha_2`'s feedback
  parts enter :math:`e_3 = x_3 - \alpha_2` but are not differentiated (differentiated,
  they reach the valve directly and excite the bucket's oil-spring mode: docs/model.md).
  With ``alpha2_dot = "filter"`` a first-order command filter
  :math:`\tau_c\dot{\bar\alpha}_2 = \alpha_2 - \bar\alpha_2` (dynamic surface control,
  :math:`\tau_c` = ``command_filter_tau_s``, exact under a zero-order hold) gives
  :math:`\dot{\bar\alpha}_2`, and :math:`e_3 = x_3 - \bar\alpha_2`;
* :math:`x_2` is the observer's estimate (:mod:`exca_funnel_control.control.observer`),
  :math:`x_3` the force from the measured pressures (in kN), :math:`x_1` the observer's
  filtered angle.
* the sample's age :math:`\tau = t - t_{sample}` (``ControllerInput.t_sample``, the joint
  state's ``header.stamp``; at most ``sample_age_max_s``) is predicted over before the
  law uses the state: :math:`x_1 + \tau x_2 + \tfrac{\tau^2}{2}a`,
  :math:`x_2 + \tau a` with the observer's drive :math:`a` (:math:`\ddot x_{1d}` by
  default), and :math:`x_3 + \tau(G_3^{nom} + H_3 u_{k-1})` with
  the previous command: a sample that is a sensor period old costs the arm's force loop
  its margin (test_closed_loop.py measures what the prediction saves).

The code reads as the paper's three steps: :func:`step1` (:math:`\alpha_1`, Eq. (26)),
:func:`step2` (:math:`\alpha_2`, Eq. (34)) and :func:`step3` (:math:`u`, Eq. (45)) are
plain functions of one joint's floats, each with its equations; ``step`` composes them
with the state estimate, the valve command and the adaptive laws (Eqs. (35), (46),
:mod:`exca_funnel_control.control.rbf`). The funnels are those of
:mod:`exca_funnel_control.control.funnel` (``bound1``, ``transform1``).

Variants: **C1** exponential funnels on all three errors; **C2** constant funnels
(:math:`\dot F = 0`); **C3** no funnel at all (:math:`z_j = e_j`, :math:`\rho_j = D_j = 1`,
gains S1..S3), the paper's direct adaptive NN backstepping.

Units of the gains: with :math:`z \approx e/F` near zero error the loop gains are
:math:`k_j/F_j`. The gains are scheduled with the funnel, :math:`k_j(t) = k_j F_j(t)/\varphi_j`
(positive and bounded, so the Lyapunov argument is unchanged), so the loop gain near zero
error stays :math:`k_j/\varphi_j` while a funnel is still open: with a constant k the
slowly closing F3 (decay 0.5 1/s) halves the force loop's gain through the first stroke.
The paper's printed k (20, 8, ...) with F1 in rad would be a 500 1/s position loop, beyond a
100 Hz controller; the defaults here are
:math:`k_j = k_j^{paper} F_j(\infty)`, so C1's steady-state loop gains are the paper's
numbers in 1/s (docs/model.md, "gains").
"""
from __future__ import annotations

from collections.abc import Sequence
import dataclasses
from dataclasses import dataclass
import math
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from exca_funnel_control.control.common import C1_F1, check_inputs
from exca_funnel_control.control.funnel import bound1, bound_row, Funnel, transform1
from exca_funnel_control.control.nominal import KN, NominalModel, NominalTerms, STICK_SPEED
from exca_funnel_control.control.observer import JointObserver
from exca_funnel_control.control.rbf import RBFNetworks
from exca_funnel_control.control.tuning import static_force_range
from exca_funnel_control.model.dynamics import ModelInputError
from exca_funnel_control.model.hydraulics import deadband_inverse
from exca_funnel_control.model.jit import compiled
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

#: a joint slower than this (rad/s), in its estimate and its reference, is at rest for the
#: load tare: the speed below which the observer's friction model takes a joint as stuck
REST_SPEED = STICK_SPEED


@dataclass(frozen=True)
class BacksteppingGains:
    """Gains of C1/C2/C3 (per joint: boom, arm, bucket). Defaults: docs/model.md, "gains"."""

    variant: str = gain_field('C1', 'C1 (exponential funnels), C2 (constant), C3 (none)',
                              read_only=True)
    nn_mode: str = gain_field('residual', 'full: NNs learn all of G2, G3 (paper); residual: '
                              'NNs learn what the nominal model leaves', read_only=True)
    # --- funnels (C1 exponential; C2 constant) ----------------------------------------
    # F1 keeps the paper's shape (phi0/phi = 2.5, decay 3.2 1/s) with the final width of the
    # paper's C2 funnel, 0.06 / 0.08 rad, instead of its 0.04 rad: the funnel's gain grows as
    # rho = F / (F - |e|)^2, and on the machines of the envelope the errors reach 0.5-1 deg,
    # 25-40 % of a 0.04 rad funnel, where that growth (1.8-2.8 x) ate the position loop's
    # margin (docs/model.md, "gain rule"). F2 and F3 keep the paper's shape (phi0/phi = 1.375
    # and 1.9, decay 3.2 and 0.5 1/s) with widths sized to this bench: the paper's 0.16 rad/s
    # and 20 kN are inside the errors that the arm's overrunning load and the deviating plant
    # cause,
    # and a discrete funnel near its edge is a high-gain loop (docs/model.md, "funnels").
    phi0_1: T3 = gain_field((0.15, 0.2, 0.2), 'funnel 1 opening phi0', 'rad', 0.0, 10.0)
    phi_1: T3 = gain_field((0.06, 0.08, 0.08), 'funnel 1 final width phi', 'rad', 1e-4, 10.0)
    a_1: T3 = gain_field((3.2, 3.2, 3.2), 'funnel 1 decay rate', '1/s', 0.0, 100.0)
    phi0_2: T3 = gain_field((1.375, 2.0625, 4.125), 'funnel 2 opening', 'rad/s', 0.0, 100.0)
    phi_2: T3 = gain_field((1.0, 1.5, 3.0), 'funnel 2 final width', 'rad/s', 1e-4, 100.0)
    a_2: T3 = gain_field((3.2, 3.2, 3.2), 'funnel 2 decay rate', '1/s', 0.0, 100.0)
    phi0_3: T3 = gain_field((152.0, 152.0, 152.0), 'funnel 3 opening', 'kN', 0.0, 1e4)
    phi_3: T3 = gain_field((80.0, 80.0, 80.0), 'funnel 3 final width', 'kN', 1e-3, 1e4)
    a_3: T3 = gain_field((0.5, 0.5, 0.5), 'funnel 3 decay rate', '1/s', 0.0, 100.0)
    # --- backstepping gains: k_j = (loop gain in 1/s) x phi_j --------------------------
    # k2 and k1 by the gain rule (control/tuning.py). k2: each speed loop spends at most
    # (15, 36, 50) deg of phase on the loop's 63 ms of delay in the envelope (half a control
    # period, a 100 Hz bridge, 20 ms of latency, a 28 ms spool), loop gains 4.1, 9.8 and
    # 14.0 1/s. k1: a third of the lowest hydraulic frequency of the envelope (13.0, 8.8,
    # 50.5 rad/s: soft oil, heavy links, 100 kg, the arm's cap cavitating) and at most 2/3
    # of the joint's speed loop: 2.8, 2.9 and 9.3 1/s. make_controller recomputes both for
    # another machine file; test_tuning holds these to the rule. Force loops (30, 35, 30)
    # 1/s, chosen on the training plants (docs/campaign.md, "margin"): a force loop well
    # above the joint's hydraulic frequency damps it; a third faster or slower, the
    # training plants left the funnel more often.
    k1: T3 = gain_field((0.17, 0.23, 0.74), 'step-1 gain (loop gain k1/F1)', 'rad/s', 0.0, 1e3)
    k2: T3 = gain_field((4.13, 14.76, 41.9), 'step-2 gain (loop gain k2/F2)', 'rad/s^2', 0.0,
                        1e4)
    k3: T3 = gain_field((2400.0, 2800.0, 2400.0), 'step-3 gain (loop gain k3/F3)', 'kN/s', 0.0,
                        1e6)
    # --- RBF networks: Gamma = (integral zero) x (loop gain) x phi^2, sigma = leak / Gamma ---
    # N2: zero at 3 rad/s, N3: at 1 rad/s, forgetting at 0.2 1/s (docs/model.md, "NN"), at
    # the loop gains they were set with: speed (7, 28, 20), force (10, 35, 30) 1/s. The loops
    # have moved since (k2, k3 above); the rates were kept. The bucket's N3 forgets at 1 1/s:
    # its cylinder carries about 1 kN, and at 0.2 1/s its N3 integrated the force loop's lag
    # along the passes into a slow swing of 1-2 deg even on the controller's own model
    # (chosen on the training plants: docs/campaign.md, "Training set").
    gamma_b2: T3 = gain_field((21.0, 189.0, 540.0), 'N2 weight learning rate', '', 0.0, 1e7)
    gamma_c2: T3 = gain_field((21.0, 189.0, 540.0), 'N2 offset learning rate', '', 0.0, 1e7)
    sigma_b2: T3 = gain_field((9.524e-3, 1.058e-3, 3.704e-4), 'N2 weight sigma-modification', '',
                            0.0, 1e4)
    sigma_c2: T3 = gain_field((9.524e-3, 1.058e-3, 3.704e-4), 'N2 offset sigma-modification', '',
                            0.0, 1e4)
    gamma_b3: T3 = gain_field((64000.0, 224000.0, 192000.0), 'N3 weight learning rate', '',
                            0.0, 1e7)
    gamma_c3: T3 = gain_field((64000.0, 224000.0, 192000.0), 'N3 offset learning rate', '',
                            0.0, 1e7)
    sigma_b3: T3 = gain_field((3.125e-6, 8.929e-7, 5.208e-6), 'N3 weight sigma-modification', '',
                            0.0, 1e4)
    sigma_c3: T3 = gain_field((3.125e-6, 8.929e-7, 5.208e-6), 'N3 offset sigma-modification', '',
                            0.0, 1e4)
    w_max2: T3 = gain_field((20.0, 20.0, 20.0), 'N2 weight norm bound', 'rad/s^2', 0.0, 1e6)
    w_max3: T3 = gain_field((1e4, 1e4, 1e4), 'N3 weight norm bound', 'kN/s', 0.0, 1e8)
    nn_speed_range: T3 = gain_field((0.5, 1.0, 1.0), 'NN input range of joint speed (+-)',
                                    'rad/s', 1e-3, 100.0)
    nn_force_range: T3 = gain_field((60.0, 40.0, 40.0), 'N3 input range of cylinder force (+-)',
                                    'kN', 1e-3, 1e4)
    # --- C3 (no funnel) gains, the paper's S1..S3 ----------------------------------------
    s1: T3 = gain_field((2.0, 4.0, 4.0), 'C3 step-1 gain S1', '1/s', 0.0, 1e3)
    s2: T3 = gain_field((8.0, 28.0, 28.0), 'C3 step-2 gain S2', '1/s', 0.0, 1e4)
    s3: T3 = gain_field((10.0, 35.0, 35.0), 'C3 step-3 gain S3', '1/s', 0.0, 1e4)
    # --- filters -------------------------------------------------------------------------
    alpha2_dot: str = gain_field('reference', "how alpha2' is obtained: reference (derivative of "
                                 "alpha2 along the reference, desired compensation) or filter "
                                 "(first-order command filter, dynamic surface control)",
                                 read_only=True)
    cross_term_3: T3 = gain_field((1.0, 1.0, 1.0), "scale of the step-3 cross term (1 = exact "
                                  "cancellation as in the proof, 0 = bounded by Young's "
                                  "inequality instead)", '', 0.0, 1.0)
    speed_limit: T3 = gain_field((1.0, 1.0, 1.5), 'limit of the virtual speed command alpha1',
                                 'rad/s', 0.01, 10.0)
    schedule_gains: bool = gain_field(True, 'scale k_j with F_j(t)/phi_j, so the loop gain near '
                                      'zero error stays k_j/phi_j while a funnel is open',
                                      read_only=True)
    gain_cap: float = gain_field(0.3, 'smallest distance to the funnel edge used in the '
                                 'transform, as a fraction of F (bounds the gain growth '
                                 'z <= 1/cap; a breach is still flagged at |e| >= F)', '',
                                 1e-3, 0.9)
    command_filter_tau_s: float = gain_field(0.02, 'command filter time constant for alpha2',
                                             's', 1e-4, 1.0)
    # 30 rad/s: with the drive of the reference acceleration, the estimate lags any motion
    # the reference does not predict as a third-order filter of this bandwidth; at 15 rad/s
    # it lagged the cavitating arm's 2-3 Hz mode by 60-90 deg, which turned the speed loop's
    # damping into a push (docs/model.md, "gain rule").
    observer_bandwidth: float = gain_field(30.0, 'speed observer bandwidth', 'rad/s', 1.0, 1e3)
    observer_input: str = gain_field('reference', 'acceleration the speed observer is driven by: '
                                     'reference (robust to model error) or model (from the '
                                     'measured force)', read_only=True)
    observer_model_weight: T3 = gain_field(
        (0.0, 0.0, 0.0), "per joint, how much of the speed observer's drive is the model's "
        "acceleration for the measured force (1) rather than the reference acceleration (0); "
        "observer_input model sets 1 for every joint", '', 0.0, 1.0)
    # 1: the chamber at tank always counts, so H3 is overestimated under cavitation (the
    # force loop slows there, the safe side); with 0 the weight swung with the 0.07 MPa
    # pressure noise around tank pressure and the valve command with it (docs/model.md).
    cavitation_weight_floor: float = gain_field(
        1.0, 'least weight of a chamber that is being filled at tank pressure (cavitating) in '
        'G3 and H3 (NominalModel.live1): 0 drops it out, 1 always counts it in full', '',
        0.0, 1.0, read_only=True)
    # 0.75: the campaign's valves are 2:1 (the machine file's) or symmetric (the paper's
    # Eq. 9), and a controller that is not told which must hold on both. With the file's 0.5
    # on a symmetric spool the rod edge passes twice the flow the force loop is normalised
    # for, and behind a 100 Hz bridge with a second-order spool that loop ran out of phase;
    # with 1.0 the force loop on a 2:1 spool is slower by the rod term's share, and the
    # arm's error doubled. Between the two, the rod term is off by at most 1.5 x either way
    # (the geometric middle, 0.71, makes it 1.41 x both ways). Chosen among 0.5, 0.75 and
    # 1.0 on the training plants (docs/campaign.md, "Training set"); a machine file whose
    # ratio exca_eval commission measured can be used as it is with 0.
    h3_rod_edge_ratio: float = gain_field(
        0.75, "rod-side edge ratio of the force loop's input gain H3 (between a 2:1 and a "
        "symmetric spool; 0 = the machine file's rod_edge_ratio)", '', 0.0, 1.0,
        read_only=True)
    deadband_compensation: bool = gain_field(True, 'add the nominal valve deadband to the command')
    # 0.05 V for the configured deadband, which a real valve may miss by +-0.05 V or more
    # (README "Before C1 runs a machine"); 0.01 V once the ramp test has measured it
    # (its estimates scatter by about 0.01 V: docs/commissioning.md).
    deadband_smoothing_V: float = gain_field(0.05, 'width w of the smooth deadband inverse '
                                             'u = v + d tanh(v / w)', 'V', 1e-3, 1.0)
    # The adaptive deadband (a deviation from the paper: docs/model.md, "adaptive deadband";
    # adapt_deadband). A valve's deadband is the machine file's guess until the ramp test
    # measures it, and the envelope's valves have 0-0.3 V. 6 V/s: an uncompensated 0.2 V is
    # taken up within a stroke's first half second; window 0.5 V: what the campaign's
    # valves need near a reversal (above it a gain error, not the overlap, dominates the
    # speed error); 0.35 V: the envelope's 0.3 V with its asymmetry. Chosen on the training
    # plants (docs/campaign.md, "Training set").
    deadband_adapt_rate: T3 = gain_field(
        (6.0, 6.0, 6.0), 'adaptive deadband: its rate per unit of speed error z2 against the '
        "reference's direction (0 = the configured deadband only)", 'V/s', 0.0, 1e3)
    deadband_adapt_window_V: float = gain_field(
        0.5, "adaptive deadband: the law's opening |v| below which it adapts, weighted by "
        '1 - |v| / window', 'V', 1e-3, 10.0)
    deadband_adapt_max_V: float = gain_field(
        0.35, 'adaptive deadband: the largest it reaches (projection onto [0, max])', 'V', 0.0,
        1.0)
    deadband_adapt_leak: float = gain_field(
        0.2, 'adaptive deadband: forgetting towards the configured (or measured) deadband',
        '1/s', 0.0, 100.0)
    deadband_speed_width: float = gain_field(
        0.02, 'adaptive deadband: reference speed over which its direction tanh(v / width) '
        'turns', 'rad/s', 1e-4, 10.0)
    # The adaptive flow gain (a deviation from the paper: docs/model.md, "adaptive flow
    # gain"; adapt_flow_gain). The envelope's valve edges pass 0.75-1.25 x the machine file's
    # flow, per edge and direction, and a joint whose valve passes more or less than the
    # force loop's H3 assumes runs ahead of or behind its reference in proportion to its speed.
    # 5 1/s: on the training plants the arm's and the bucket's median errors fell by a sixth;
    # from 30 1/s more plants left the funnel (50 1/s: 10 of 40), and 10 1/s lost
    # worst_stability (docs/campaign.md, "Training set"). Forgetting at 0.05 1/s: a valve's
    # gain is a property of the machine, kept over a pass; [0.6, 1.6]: the envelope's edges
    # (0.75-1.25 x) times H3's rod-edge ratio off by up to 1.5 x (h3_rod_edge_ratio).
    flow_adapt_rate: T3 = gain_field(
        (5.0, 5.0, 5.0), 'adaptive flow gain: its rate per unit of speed error z2 along the '
        "reference's speed (0 = the machine file's flow gain only)", '1/s', 0.0, 1e3)
    flow_adapt_leak: float = gain_field(
        0.05, 'adaptive flow gain: forgetting towards 1 (the machine file)', '1/s', 0.0, 100.0)
    flow_gain_min: float = gain_field(0.6, 'adaptive flow gain: the least it reaches', '',
                                      0.1, 1.0)
    flow_gain_max: float = gain_field(1.6, 'adaptive flow gain: the largest it reaches', '',
                                      1.0, 10.0)
    # The load tare (a deviation from the paper: docs/model.md, "load tare"). At rest, before
    # the controller has moved anything, the measured cylinder forces are the load the machine
    # holds; the difference from the model's is what the networks would otherwise learn while
    # the arm sags (a 20 % heavier arm with 100 kg in the bucket needs twice the boom force of
    # the machine file's). It is taken once, clipped to the loads of the envelope
    # (tuning.static_force_range), and added to alpha2 until the next reset, so the leaks of
    # the networks pull towards the tared model rather than the bare one.
    load_tare: bool = gain_field(True, 'at the first step after a reset, with the arm at rest, '
                                 "add the measured force's difference from the model's "
                                 "(clipped to the envelope's loads) to alpha2 until the next "
                                 "reset (false: the paper's untared start)")
    decentralized: bool = gain_field(True, "feedback per joint through its own inertia; model "
                                     "torques and the reference's inertial coupling exact",
                                     read_only=True)
    adapt: bool = gain_field(True, 'run the adaptive laws (false: frozen networks and deadband)')
    # 20 ms: four sensor periods, two control periods. A joint state is stale (0 V) at the
    # node's stale_timeout (50 ms) anyway; beyond a few periods the prediction is a guess.
    sample_age_max_s: float = gain_field(0.02, "largest sample age the state is predicted "
                                         "over, from the sample's time to the step's "
                                         "(0 = use samples as they are)", 's', 0.0, 0.1)

    def __post_init__(self) -> None:
        if self.variant not in ('C1', 'C2', 'C3'):
            raise ValueError(f'BacksteppingGains.variant = {self.variant!r}: must be C1, C2 or C3')
        if self.alpha2_dot not in ('reference', 'filter'):
            raise ValueError(f'BacksteppingGains.alpha2_dot = {self.alpha2_dot!r}: must be '
                             'reference or filter')
        if self.observer_input not in ('reference', 'model'):
            raise ValueError(f'BacksteppingGains.observer_input = {self.observer_input!r}: '
                             'must be reference or model')
        if self.nn_mode not in ('full', 'residual'):
            raise ValueError(f'BacksteppingGains.nn_mode = {self.nn_mode!r}: must be full or '
                             'residual')
        for f in dataclasses.fields(self):
            if isinstance(f.default, tuple):
                object.__setattr__(self, f.name, tuple(float(v) for v in getattr(self, f.name)))
                if len(getattr(self, f.name)) != 3:
                    raise ValueError(f'BacksteppingGains.{f.name} = {getattr(self, f.name)!r}: '
                                     'must have 3 values (boom, arm, bucket)')
        validate_fields(self)

    @staticmethod
    def for_variant(variant: str, **overrides: object) -> "BacksteppingGains":
        """Defaults of a variant.

        C2: the paper's constant funnel F = (0.06, 0.08) rad on e1 (0.08 for the bucket
        too); its e2, e3 funnels are C1's final widths, constant. C3: the paper's S1..S3
        (the arm's for the bucket), with learning rates by the same rule as C1's
        (Gamma = integral zero x S, the zero at 3 and 1 rad/s, leak 0.2 1/s), the
        configured deadband only and no load tare (the adaptive deadband and the tare are
        C1's and C2's deviations).
        """
        base: dict[str, object] = {'variant': variant}
        if variant == 'C2':
            base.update(phi0_1=(0.0, 0.0, 0.0), phi_1=(0.06, 0.08, 0.08), a_1=(0.0, 0.0, 0.0),
                        phi0_2=(0.0, 0.0, 0.0), a_2=(0.0, 0.0, 0.0),
                        phi0_3=(0.0, 0.0, 0.0), a_3=(0.0, 0.0, 0.0))
        if variant == 'C3':
            base['deadband_adapt_rate'] = (0.0, 0.0, 0.0)
            base['load_tare'] = False
            base['flow_adapt_rate'] = (0.0, 0.0, 0.0)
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


class NetworkView(NamedTuple):
    """One law's three networks: weights (3, 36) and offsets (3,)."""

    W: FloatArray
    eps: FloatArray


#: names of the 3-vectors in ControlOutput.signals, in the order the step forms them
SIGNALS = ('e1', 'F1', 'F1_C1', 'e2', 'F2', 'e3', 'F3', 'z1', 'z2', 'z3', 'alpha1', 'alpha2',
           'nn2', 'nn3', 'q_est', 'qd_est', 'force_kN', 'u_raw', 'deadband_V', 'load_tare_kN',
           'flow_gain_extend', 'flow_gain_retract')


# ------------------------------------------------------------------ the three steps
# One joint each, plain functions of floats. Equation numbers are those of the paper's
# text (section 3.1: alpha1 is Eq. (26), alpha2 Eq. (34), u Eq. (45), the adaptive laws
# Eqs. (35) and (46)); docs/model.md says where this law departs from them and why.

@compiled
def step1(e1: float, e1dot: float, qd_r: float, F1: float, dF1: float, ddF1: float,
          k1: float, phi1: float, speed_limit: float, s1: float,
          funnel: bool, sched: bool, cap: float) -> tuple[float, float, float, float, bool]:
    r"""Step 1 of one joint: the virtual speed :math:`\alpha_1` and its derivative's feedback part.

    Paper Eqs. (21)-(27).

    With a funnel (C1, C2), Eq. (26) with the transform's derivative of
    :mod:`~exca_funnel_control.control.funnel` and the scheduled gain
    :math:`k_1(t) = k_1 F_1/\varphi_1` (:math:`k_1` when ``sched`` is off):

    .. math::

        z_1 = \frac{e_1}{F_1 - |e_1|}, \qquad
        \alpha_1 = \mathrm{sat}\Bigl(\dot x_{1d} + \frac{\dot F_1}{F_1} e_1 - k_1(t)\,z_1\Bigr)

        \dot\alpha_1 - \ddot x_{1d} = \frac{d}{dt}\Bigl(\frac{\dot F_1}{F_1}\Bigr) e_1
            + \frac{\dot F_1}{F_1}\dot e_1 - k_1(t)\,\dot z_1 - \dot k_1(t)\,z_1, \qquad
        \dot z_1 = \rho_1\Bigl(\dot e_1 - \frac{\dot F_1}{F_1} e_1\Bigr)

    (sat: within :math:`\pm` ``speed_limit``; the derivative is that of the unsaturated law).
    Without a funnel (C3, the paper's section 4.1): :math:`\alpha_1 = \dot x_{1d} - S_1 e_1`,
    :math:`\dot\alpha_1 - \ddot x_{1d} = -S_1\dot e_1`, :math:`z_1 = e_1`, :math:`\rho_1 = 1`.

    Parameters
    ----------
    e1, e1dot : tracking error x1 - x1d (rad) and its rate x2 - x1d' (rad/s)
    qd_r : reference speed x1d' (rad/s)
    F1, dF1, ddF1 : the funnel and its derivatives (rad, rad/s, rad/s^2)
    k1, phi1, speed_limit, s1 : the joint's gains (rad/s, rad, rad/s, 1/s)
    funnel, sched, cap : a funnel law (C1, C2) or none (C3); gain scheduling; the
        transform's least distance to the edge as a fraction of F (``gain_cap``)

    Returns
    -------
    alpha1 (rad/s), alpha1' - x1d'' (rad/s^2), z1, rho1 (1/rad), breached (|e1| >= F1)
    """
    if not funnel:
        return qd_r - s1 * e1, -s1 * e1dot, e1, 1.0, False
    z1, rho1, _, breached = transform1(e1, F1, cap)
    r1 = dF1 / F1
    k1_t = k1 * (F1 / phi1 if sched else 1.0)
    k1_dot = k1 * dF1 / phi1 if sched else 0.0
    alpha1 = min(max(qd_r + r1 * e1 - k1_t * z1, -speed_limit), speed_limit)
    z1dot = rho1 * (e1dot - r1 * e1)
    r1dot = (ddF1 * F1 - dF1 * dF1) / (F1 * F1)
    return alpha1, r1dot * e1 + r1 * e1dot - k1_t * z1dot - k1_dot * z1, z1, rho1, breached


@compiled
def funnel_feedback(e: float, F: float, dF: float, k: float, phi: float, sched: bool,
                    cap: float) -> tuple[float, float, float, bool, float]:
    r"""Return the funnel part of steps 2 and 3.

    The transform of ``e`` in ``F`` (:func:`~exca_funnel_control.control.funnel.transform1`: z,
    rho, D, breached) and the feedback :math:`-k(t)\,z + \frac{\dot F}{F} e`, :math:`k(t) = k
    F/\varphi` (k without ``sched``).
    """
    z, rho, D, breached = transform1(e, F, cap)
    k_t = k * (F / phi if sched else 1.0)
    return z, rho, D, breached, -k_t * z + (dF / F) * e


@compiled
def step2(e2: float, F2: float, dF2: float, z1: float, rho1: float, alpha1_dot_fb: float,
          N2: float, k2: float, phi2: float, c2: float, s2: float,
          funnel: bool, sched: bool, cap: float) -> tuple[float, float, float, bool]:
    r"""Step 2 of one joint: the acceleration :math:`a_2` that :math:`\alpha_2` adds.

    It adds it to the reference motion; paper Eqs. (28)-(38).

    :math:`\alpha_2` is then :math:`H_2\alpha_2 = \ddot x_{1d} - G_2^{nom} + a_2`
    (:meth:`~exca_funnel_control.control.nominal.NominalTerms.H2_solve`: the model part as
    the inverse dynamics of the reference motion, :math:`a_2` through the joint's inertia).
    With a funnel (C1, C2), Eq. (34) with the weighted Lyapunov function of the module
    docstring:

    .. math::

        z_2 = \frac{e_2}{F_2 - |e_2|}, \qquad
        a_2 = -k_2(t)\,z_2 + \frac{\dot F_2}{F_2} e_2 - \frac{\rho_1 D_2}{c_2 \rho_2} z_1
              - \hat N_2 + (\dot\alpha_1 - \ddot x_{1d})

    with :math:`D_2 = F_2 - |e_2|` and :math:`k_2(t) = k_2 F_2/\varphi_2`. Without (C3):
    :math:`a_2 = -S_2 z_2 - z_1 - \hat N_2 + (\dot\alpha_1 - \ddot x_{1d})`,
    :math:`z_2 = e_2`, :math:`\rho_2 = 1`. :math:`\rho_2 z_2` excites N2 (Eq. (35)).

    Parameters
    ----------
    e2 : x2 - alpha1 (rad/s); F2, dF2 : its funnel and rate (rad/s, rad/s^2)
    z1, rho1 : step 1's; alpha1_dot_fb : alpha1' - x1d'' (rad/s^2)
    N2 : the network's estimate N2_hat (rad/s^2)
    k2, phi2, c2, s2 : gains (rad/s^2, rad/s, Lyapunov weight, 1/s)
    funnel, sched, cap : as :func:`step1`

    Returns
    -------
    a2 (rad/s^2), z2, rho2 (s/rad), breached (|e2| >= F2)
    """
    if not funnel:
        z2, rho2, breached = e2, 1.0, False
        fb2 = -s2 * z2 - z1
    else:
        z2, rho2, D2, breached, fb2 = funnel_feedback(e2, F2, dF2, k2, phi2, sched, cap)
        fb2 = fb2 - (rho1 * D2 / (c2 * rho2)) * z1
    return fb2 - N2 + alpha1_dot_fb, z2, rho2, breached


@compiled
def step3(e3: float, F3: float, dF3: float, cross: float, N3: float, G3: float,
          alpha2_dot: float, k3: float, phi3: float, c2: float, c3: float, kappa: float,
          s3: float, funnel: bool, sched: bool, cap: float) -> tuple[float, float, float, bool]:
    r"""Step 3 of one joint: :math:`H_3 u`, the force rate the valve command must give.

    Paper Eqs. (39)-(47); u is this over :math:`H_3`.

    With a funnel (C1, C2), Eq. (45) with the weighted Lyapunov function:

    .. math::

        z_3 = \frac{e_3}{F_3 - |e_3|}, \qquad
        H_3 u = -k_3(t)\,z_3 + \frac{\dot F_3}{F_3} e_3
                - \kappa\,\frac{c_2 D_3}{c_3 \rho_3}\,[H_2^T(\rho_2 z_2)]
                - \hat N_3 - G_3^{nom} + \dot\alpha_2

    with :math:`D_3 = F_3 - |e_3|`, :math:`k_3(t) = k_3 F_3/\varphi_3` and
    :math:`\kappa` = ``cross_term_3``. Without (C3):
    :math:`H_3 u = -S_3 z_3 - [H_2^T z_2] - \hat N_3 - G_3^{nom} + \dot\alpha_2`,
    :math:`z_3 = e_3`, :math:`\rho_3 = 1`. :math:`\rho_3 z_3` excites N3 (Eq. (46)).

    Parameters
    ----------
    e3 : x3 - alpha2 (kN); F3, dF3 : its funnel and rate (kN, kN/s)
    cross : this joint's element of H2^T (rho2 z2) (``NominalTerms.H2_T``)
    N3 : the network's estimate N3_hat (kN/s); G3 : the nominal G3 (kN/s), 0 with
        ``nn_mode = "full"``; alpha2_dot : alpha2' (kN/s)
    k3, phi3, c2, c3, kappa, s3 : gains (kN/s, kN, the Lyapunov weights, cross-term scale,
        1/s)
    funnel, sched, cap : as :func:`step1`

    Returns
    -------
    H3 u (kN/s), z3, rho3 (1/kN), breached (|e3| >= F3)
    """
    if not funnel:
        z3, rho3, breached = e3, 1.0, False
        fb3 = -s3 * z3 - cross
    else:
        z3, rho3, D3, breached, fb3 = funnel_feedback(e3, F3, dF3, k3, phi3, sched, cap)
        fb3 = fb3 - kappa * (c2 * D3 / (c3 * rho3)) * cross
    return fb3 - N3 - G3 + alpha2_dot, z3, rho3, breached


# ------------------------------------------------------------------ the joint loops
#: rows of :func:`joints12`'s output (3 joints a row)
(R_E1, R_F1, R_E2, R_F2, R_Z1, R_Z2, R_ALPHA1, R_B1, R_B2, R_A2, R_RZ2) = range(11)
#: rows of :func:`joints3`'s output
(R_E3, R_F3, R_Z3, R_B3, R_H3U, R_RZ3) = range(6)


@compiled
def joints12(x1: tuple, x2: tuple, q_r: tuple, qd_r: tuple, N: FloatArray, fp1: FloatArray,
             fp2: FloatArray, tf: float, restart: bool, gains1: FloatArray,
             gains2: FloatArray, funnel: bool, sched: bool, cap: float,
             out: FloatArray) -> None:
    """Run :func:`step1` and :func:`step2` for the three joints, with their funnels.

    ``x1``, ``x2``, ``q_r``, ``qd_r``: the state and reference (3 floats each); ``N``: the
    bank's estimates (rows 0-2 N2); ``fp1``, ``fp2``: the funnels (3, 3) of
    :func:`~exca_funnel_control.control.funnel.bound_row` (opened in place on a
    ``restart``); ``gains1``, ``gains2``: per joint the gains of :func:`step1` (k1, phi1,
    speed_limit, s1) and :func:`step2` (k2, phi2, c2, s2). Writes ``out`` (11, 3), rows
    ``R_E1`` ... ``R_RZ2`` (the breach flags as 0/1).
    """
    for j in range(3):
        e1 = x1[j] - q_r[j]
        F1, dF1, ddF1 = bound_row(fp1, j, e1, tf, restart)
        g = gains1[j]
        alpha1, a1dot_fb, z1, rho1, b1 = step1(e1, x2[j] - qd_r[j], qd_r[j], F1, dF1, ddF1,
                                               g[0], g[1], g[2], g[3], funnel, sched, cap)
        e2 = x2[j] - alpha1
        F2, dF2, _ = bound_row(fp2, j, e2, tf, restart)
        g = gains2[j]
        a2, z2, rho2, b2 = step2(e2, F2, dF2, z1, rho1, a1dot_fb, N[j], g[0], g[1], g[2],
                                 g[3], funnel, sched, cap)
        out[R_E1, j], out[R_F1, j], out[R_E2, j], out[R_F2, j] = e1, F1, e2, F2
        out[R_Z1, j], out[R_Z2, j], out[R_ALPHA1, j] = z1, z2, alpha1
        out[R_B1, j] = 1.0 if b1 else 0.0
        out[R_B2, j] = 1.0 if b2 else 0.0
        out[R_A2, j], out[R_RZ2, j] = a2, rho2 * z2


@compiled
def joints3(x3: tuple, alpha2: tuple, cross: tuple, N: FloatArray, G3: tuple,
            alpha2_dot: tuple, fp3: FloatArray, tf: float, restart: bool,
            gains3: FloatArray, funnel: bool, sched: bool, cap: float,
            out: FloatArray) -> None:
    """Run :func:`step3` for the three joints, with their funnels.

    ``N``: the bank's estimates (rows 3-5 N3); ``G3``: the nominal G3 (zeros with
    ``nn_mode = "full"``); ``gains3``: per joint k3, phi3, c2, c3, kappa, s3. Writes
    ``out`` (6, 3), rows ``R_E3`` ... ``R_RZ3``.
    """
    for j in range(3):
        e3 = x3[j] - alpha2[j]
        F3, dF3, _ = bound_row(fp3, j, e3, tf, restart)
        g = gains3[j]
        h3u, z3, rho3, b3 = step3(e3, F3, dF3, cross[j], N[3 + j], G3[j], alpha2_dot[j],
                                  g[0], g[1], g[2], g[3], g[4], g[5], funnel, sched, cap)
        out[R_E3, j], out[R_F3, j], out[R_Z3, j] = e3, F3, z3
        out[R_B3, j] = 1.0 if b3 else 0.0
        out[R_H3U, j], out[R_RZ3, j] = h3u, rho3 * z3


# ------------------------------------------------------------------ around the steps
def lyapunov_weights(gains: BacksteppingGains) -> tuple[list[float], list[float]]:
    r"""Return the weights :math:`c_2`, :math:`c_3` of the Lyapunov function per joint.

    :math:`c_2 = (\varphi_2/\varphi_1)^2`, :math:`c_3 = c_2(\varphi_3/\varphi_2)^2` of :math:`V_3 =
    \sum_j \tfrac{c_j}{2} z_j^2 + \ldots` (module docstring).
    """
    c2 = [(p2 / p1) ** 2 for p1, p2 in zip(gains.phi_1, gains.phi_2)]
    return c2, [c * (p3 / p2) ** 2 for c, p2, p3 in zip(c2, gains.phi_2, gains.phi_3)]


def sample_age(t: float, t_sample: float | None, age_max_s: float) -> float:
    """Return the sample's age t - t_sample (s) within [0, age_max_s]; 0 without a sample time."""
    return 0.0 if t_sample is None else min(max(t - t_sample, 0.0), age_max_s)


def predict_motion(x1: list[float], x2: list[float], acc: list[float], age: float,
                   q_lo: list[float], q_hi: list[float]) -> tuple[list[float], list[float]]:
    r"""Advance the angle and speed (rad, rad/s) over the sample's ``age`` (s).

    With the acceleration ``acc`` that drives the observer: :math:`x_1 + \tau x_2 +
    \tfrac{\tau^2}{2}a`, :math:`x_2 + \tau a`; the angle within the joint limits.
    """
    if age > 0.0:
        hh = 0.5 * age * age
        x1 = [x1[j] + age * x2[j] + hh * acc[j] for j in range(3)]
        x2 = [x2[j] + age * acc[j] for j in range(3)]
    return [min(max(x1[j], q_lo[j]), q_hi[j]) for j in range(3)], x2


def predict_force(x3: list[float], G3: list[float], H3: list[float], u_prev: list[float],
                  age: float) -> list[float]:
    r"""Cylinder forces (kN) advanced over the sample's ``age`` (s) with the previous command.

    :math:`x_3 + \tau(G_3 + H_3 u_{k-1})`.
    """
    return [x3[j] + age * (G3[j] + H3[j] * u_prev[j]) for j in range(3)]


def command_filter(alpha2: list[float], alpha2_f: list[float], tau_c: float,
                   dt: float) -> tuple[list[float], list[float]]:
    r"""Step the first-order command filter of dynamic surface control.

    The filter :math:`\tau_c\dot{\bar\alpha}_2 = \alpha_2 - \bar\alpha_2`: its rate now (kN/s) and
    its state after ``dt`` s under a zero-order hold of :math:`\alpha_2` (exact).
    """
    rate = [(alpha2[j] - alpha2_f[j]) / tau_c for j in range(3)]
    f = 1.0 - math.exp(-dt / tau_c)
    return rate, [alpha2_f[j] + f * (alpha2[j] - alpha2_f[j]) for j in range(3)]


def valve_command(h3u: list[float], H3: list[float], deadband_V: Sequence[float],
                  width_V: Sequence[float], u_max_V: float
                  ) -> tuple[list[float], list[float], list[float]]:
    """Return the valve command from step 3's H3 u (kN/s) and H3 (kN/s per V).

    Returns (u, u_raw, u_open), V: u_raw = H3 u / H3, the law's output; u, with the smooth
    deadband inverse (:func:`~exca_funnel_control.model.hydraulics.deadband_inverse`, of
    width ``width_V`` per valve) and within the valve range; u_open, u_raw within the
    range: the opening past the deadband that the next step's force prediction assumes.
    """
    u_raw = [h3u[j] / H3[j] for j in range(3)]
    u = [min(max(deadband_inverse(v, d, w), -u_max_V), u_max_V)
         for v, d, w in zip(u_raw, deadband_V, width_V)]
    return u, u_raw, [min(max(v, -u_max_V), u_max_V) for v in u_raw]


def adapt_deadband(d: list[float], d0: Sequence[float], z2: list[float], qd_r: list[float],
                   v: list[float], free: list[bool], dt: float, g: BacksteppingGains
                   ) -> list[float]:
    r"""One step of the adaptive deadband (V per valve): a deviation from the paper.

    .. math::

        \dot{\hat d}_j = r_j\,w(v_j)\,\tanh\Bigl(\frac{\dot x_{1d,j}}{v_w}\Bigr)(-z_{2,j})
            - \lambda\,(\hat d_j - d_{0,j}), \qquad
        w(v) = \max\Bigl(0,\ 1 - \frac{|v|}{v_{win}}\Bigr), \qquad
        \hat d_j \in [0, d_{max}]

    An overlap the inverse leaves uncompensated makes the joint lag its reference, in
    the direction the reference moves: the speed error :math:`z_2` against that direction
    raises :math:`\hat d`, and a joint that runs ahead lowers it. The regressor is the
    reference's direction, not the command's sign: noise in the command then cannot bias
    the estimate (the desired compensation of Yao, Proc. IEEE CDC 1997). It adapts only while the
    law's opening :math:`v` is small (:math:`w(v)`), where the overlap shows; at large
    openings a valve-gain error dominates the speed error. A saturated valve's only leaks.
    ``d0`` is the configured (or measured) deadband; the leak :math:`\lambda` pulls
    back to it, and the projection keeps :math:`\hat d` a deadband of the envelope.
    """
    out = []
    for j in range(3):
        grow = 0.0
        if free[j]:
            window = max(0.0, 1.0 - abs(v[j]) / g.deadband_adapt_window_V)
            direction = math.tanh(qd_r[j] / g.deadband_speed_width)
            grow = g.deadband_adapt_rate[j] * window * direction * -z2[j]
        rate = grow - g.deadband_adapt_leak * (d[j] - d0[j])
        out.append(min(max(d[j] + dt * rate, 0.0), g.deadband_adapt_max_V))
    return out


def adapt_flow_gain(f: list[float], z2: list[float], qd_r: list[float], v: list[float],
                    J: Sequence[float], free: list[bool], dt: float, g: BacksteppingGains
                    ) -> list[float]:
    r"""One step of the adaptive flow gains (per joint: extend, retract): a deviation.

    .. math::

        \dot{\hat\theta}_{j,s} = \gamma_j\,o(v_j)\,\frac{\dot x_{1d,j}}{\bar v_j}\,z_{2,j}
            - \lambda\,(\hat\theta_{j,s} - 1), \qquad
        o(v) = \min\Bigl(1,\ \frac{|v|}{v_{win}}\Bigr), \qquad
        \hat\theta \in [\theta_{min}, \theta_{max}]

    for the direction :math:`s` of the law's opening :math:`v_j`, while that opening drives
    the cylinder the way the reference moves (:math:`v_j J_j \dot x_{1d,j} > 0`). A valve that
    passes more than H3 assumes makes its joint run ahead of its reference, in proportion
    to the speed: the speed error along the reference's speed raises
    :math:`\hat\theta`, which divides the command. Desired compensation again (the
    reference's speed, not the measured one, is the regressor). It adapts where the
    adaptive deadband does not (:math:`o(v)`, the complement of its window
    :math:`v_{win}`) and only a free valve's; :math:`\bar v` is the networks' speed range
    (``nn_speed_range``).
    """
    leak = g.flow_adapt_leak
    # the direction not driven, and a valve that is not, only leak (towards 1, so within
    # the bounds)
    out = [x + dt * -(leak * (x - 1.0)) for x in f]
    for j in range(3):
        if free[j] and v[j] * J[j] * qd_r[j] > 0.0:
            k = 2 * j + (0 if v[j] >= 0.0 else 1)
            grow = (g.flow_adapt_rate[j] * min(1.0, abs(v[j]) / g.deadband_adapt_window_V)
                    * qd_r[j] / g.nn_speed_range[j] * z2[j])
            out[k] = min(max(f[k] + dt * (grow - leak * (f[k] - 1.0)), g.flow_gain_min),
                         g.flow_gain_max)
    return out


def deadband_widths(d: Sequence[float], d0: Sequence[float], width_V: float) -> list[float]:
    """Return each valve's width of the smooth inverse (V): ``width_V``, or what it adapted.

    The inverse is smooth over what is not known of the deadband: at least the distance
    the adaptation moved it from the configured one, so that its slope at zero,
    1 + d / w, stays near that of the configured deadband.
    """
    return [max(width_V, abs(d[j] - d0[j])) for j in range(3)]


def first_breach(flags: tuple[tuple[bool, ...], ...], errors: tuple[tuple[float, ...], ...],
                 bounds: tuple[tuple[float, ...], ...]) -> FunnelBreach | None:
    """Return the first breached funnel, by step and then joint (None: none).

    Per step j = 1..3 ``flags[j-1]``, ``errors[j-1]`` and ``bounds[j-1]`` hold the three joints'.
    """
    for step_no, (f, e, F) in enumerate(zip(flags, errors, bounds), start=1):
        if True in f:
            j = f.index(True)
            return FunnelBreach(step_no, j, e[j], F[j])
    return None


class BacksteppingController:
    """C1 / C2 / C3; see the module docstring. Implements model.types.Controller.

    :meth:`step` composes :func:`step1`, :func:`step2` and :func:`step3`, joint by joint,
    in the compiled loops :func:`joints12` and :func:`joints3` (model/jit.py's compiler); the
    networks are one bank of six (N2 and N3 of the three joints, 6 x 36 weights).
    """

    def __init__(self, gains: BacksteppingGains, model: NominalModel) -> None:
        self.gains = gains
        self.name = gains.variant
        self.model = model
        g = gains
        self._funnels_nominal = g.funnels()
        self._c2, self._c3 = lyapunov_weights(g)
        # each step's per-joint gains, in the order of its arguments, and the law's switches
        self._gains1 = list(zip(g.k1, g.phi_1, g.speed_limit, g.s1))
        self._gains2 = list(zip(g.k2, g.phi_2, self._c2, g.s2))
        self._gains3 = list(zip(g.k3, g.phi_3, self._c2, self._c3, g.cross_term_3, g.s3))
        self._law = (g.variant != 'C3', bool(g.schedule_gains), float(g.gain_cap))
        self._gains1_a = np.array(self._gains1, dtype=float)     # (3, 4), for joints12
        self._gains2_a = np.array(self._gains2, dtype=float)
        self._gains3_a = np.array(self._gains3, dtype=float)     # (3, 6), for joints3
        self._out12 = np.zeros((11, 3))
        self._out3 = np.zeros((6, 3))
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
        #: the configured (or measured) deadbands, and the compensated ones (adapted)
        self._deadband0 = (tuple(m.hydraulics.valve_deadbands()) if g.deadband_compensation
                           else (0.0, 0.0, 0.0))
        self._adapt_deadband = g.deadband_compensation and any(g.deadband_adapt_rate)
        self._adapt_flow = any(g.flow_adapt_rate)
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
        self._deadband = list(self._deadband0)
        self._tare = [0.0, 0.0, 0.0]
        self._tare_pending = True
        #: the adaptive flow gains, per joint (extend, retract): factors on H3
        self._flow = [1.0] * 6
        # per funnel, an array (3, 3): per joint (phi0, phi, a)
        self._fp = [np.array(f.params(), dtype=float) for f in self._funnels_nominal]

    def restart_funnel(self, t: float) -> None:
        """Restart the funnel clock at ``t``; the next step widens it around its errors."""
        self._t0 = float(t)
        self._restart_pending = True

    # ------------------------------------------------------------------ step
    def step(self, t: float, dt: float, measurement: ControllerInput,
             reference: Reference) -> ControlOutput:
        """One period: the state, :func:`step1` to :func:`step3` per joint, the valve command.

        Then the adaptive laws (Eqs. (35), (46)) with the command formed.
        """
        g, model = self.gains, self.model
        if not (math.isfinite(dt) and dt > 0.0):
            raise ModelInputError(f'dt = {dt!r}: must be finite and > 0')
        q_m, p_m, (q_r, qd_r, qdd_r) = check_inputs(measurement.q, measurement.pressures,
                                                    reference)
        x1, x2, age = self._motion_estimate(t, dt, measurement, q_m, p_m, qdd_r)
        # at the reference speed (desired compensation, Yao et al. 2000): fed by the
        # estimated speed, G3 excites the bucket's hydraulic mode (docs/model.md)
        terms = model.terms(x1, qd_r, p_m, qdd_r)
        x3, H3_prev = self._force_estimate(age, p_m, terms)
        tf, restart, full, law = t - self._t0, self._take_restart(), g.nn_mode == 'full', self._law
        fp1, fp2, fp3 = self._fp
        N = self.nn.evaluate(list(zip(x1 + x2, x2 + x3)))   # rows: (x1, x2) x 3, (x2, x3) x 3
        out12, out3 = self._out12, self._out3
        joints12(tuple(x1), tuple(x2), tuple(q_r), tuple(qd_r), self.nn.N, fp1, fp2, tf,
                 restart, self._gains1_a, self._gains2_a, *law, out12)
        rz2 = out12[R_RZ2].tolist()
        alpha2 = self._tared(terms.H2_solve(out12[R_A2].tolist(), g.decentralized, full, qdd_r),
                             x1, x2, qd_r, x3, terms, full)
        alpha2, alpha2_dot = self._alpha2_and_rate(alpha2, q_r, qd_r, qdd_r, dt, full)
        cross = terms.H2_T(rz2, decoupled=g.decentralized)
        joints3(tuple(x3), tuple(alpha2), tuple(cross), self.nn.N,
                (0.0, 0.0, 0.0) if full else tuple(terms.G3), tuple(alpha2_dot), fp3, tf,
                restart, self._gains3_a, *law, out3)
        u, u_raw = self._valve_command(out3[R_H3U].tolist(), p_m, terms, H3_prev)
        # this command's: adapt_deadband and adapt_flow_gain return new lists
        deadband, flow = self._deadband, self._flow
        if g.adapt:
            free = [abs(v) < self._u_max for v in u]   # a saturated valve's networks only leak
            self.nn.adapt(rz2 + out3[R_RZ3].tolist(), dt, enabled=free + free)
            z2 = out12[R_Z2].tolist()
            if self._adapt_deadband:
                self._deadband = adapt_deadband(self._deadband, self._deadband0, z2, qd_r,
                                                u_raw, free, dt, g)
            if self._adapt_flow:
                self._flow = adapt_flow_gain(self._flow, z2, qd_r, u_raw, terms.J, free, dt, g)
        return self._output(tf, out12, out3, alpha2, N, x1, x2, x3, u, u_raw, deadband, flow)

    def _motion_estimate(self, t: float, dt: float, measurement: ControllerInput,
                         q_m: list[float], p_m: list[float], qdd_r: list[float]
                         ) -> tuple[list[float], list[float], float]:
        """x1, x2 (rad, rad/s) at the step's time, and the sample's age (s).

        The speed observer is driven by the reference acceleration, or per joint by the
        model's acceleration for the measured force (``observer_model_weight``; all of it
        with ``observer_input = "model"``); its estimate is advanced over the age.
        """
        g, model, obs = self.gains, self.model, self.observer
        w = (1.0, 1.0, 1.0) if g.observer_input == 'model' else g.observer_model_weight
        if any(w):
            a_mod = (model.accel_from_force(obs.q, obs.v, model.force_kN(p_m))
                     if obs.initialized else [0.0, 0.0, 0.0])
            acc = [w[j] * a_mod[j] + (1.0 - w[j]) * qdd_r[j] for j in range(3)]
        else:
            acc = qdd_r
        v_m = None if measurement.qd is None else np.asarray(measurement.qd, dtype=float).tolist()
        x1, x2 = obs.update(q_m, acc, dt, v_m)
        age = sample_age(t, measurement.t_sample, g.sample_age_max_s)
        x1, x2 = predict_motion(x1, x2, acc, age, self._q_lo, self._q_hi)
        return x1, x2, age

    def _force_estimate(self, age: float, p_m: list[float], terms: NominalTerms
                        ) -> tuple[list[float], tuple[list[bool], list[float]] | None]:
        """x3 (kN): the measured force, advanced over the sample's age with the previous command.

        And (directions, H3) of that prediction, for the command to reuse.
        """
        u_prev = self._u_prev
        if age > 0.0 and u_prev is not None:
            ways = [v >= 0.0 for v in u_prev]
            H3 = self._H3(ways, p_m, terms)
            return predict_force(terms.force_kN, terms.G3, H3, u_prev, age), (ways, H3)
        return terms.force_kN, None

    def _tared(self, alpha2: list[float], x1: list[float], x2: list[float], qd_r: list[float],
               x3: list[float], terms: NominalTerms, full: bool) -> list[float]:
        """Return alpha2 (kN) with the load tare, taken first at the first step after a reset."""
        if self._tare_pending:
            self._tare_pending = False
            if self.gains.load_tare and not full:
                self._tare = self._load_tare(x1, x2, qd_r, x3, terms)
        tare = self._tare
        return [alpha2[0] + tare[0], alpha2[1] + tare[1], alpha2[2] + tare[2]]

    def _load_tare(self, x1: list[float], x2: list[float], qd_r: list[float],
                   x3: list[float], terms: NominalTerms) -> list[float]:
        """Return the load tare (kN) per joint: the measured force less the model's, at rest.

        A joint that moves (estimate or reference faster than :data:`REST_SPEED`) gets none.
        The measured force is first clipped to the envelope's static loads
        (:func:`~exca_funnel_control.control.tuning.static_force_range`).
        """
        lo, hi = static_force_range(self.model.machine, self.model.rigid, x1)
        tare = [0.0, 0.0, 0.0]
        for j in range(3):
            if abs(x2[j]) < REST_SPEED and abs(qd_r[j]) < REST_SPEED:
                held = min(max(x3[j], float(lo[j])), float(hi[j]))
                tare[j] = held - terms.tau_ff[j] / (terms.J[j] * KN)
        return tare

    def learned_state(self) -> dict[str, tuple[float, ...]]:
        """Return what the controller adapted that a bench engineer reads (per joint).

        The compensated deadbands (V), the flow gains of either direction and the load tare
        (kN); the node shows them on its control status. The networks' weights are not in
        it (216 numbers; the ``nn_estimates`` topic shows their outputs).
        """
        f = self._flow
        return {'adapted_deadband_V': tuple(self._deadband),
                'flow_gain_extend': (f[0], f[2], f[4]),
                'flow_gain_retract': (f[1], f[3], f[5]),
                'load_tare_kN': self.load_tare_kN}

    @property
    def load_tare_kN(self) -> tuple[float, float, float]:
        """The load tare (kN) per joint that alpha2 carries (zero before the first step)."""
        return (self._tare[0], self._tare[1], self._tare[2])

    def _take_restart(self) -> bool:
        """Return True once after :meth:`restart_funnel`.

        The funnels are then the nominal ones, to be opened around this step's errors, and the
        alpha2 filters start over.
        """
        if not self._restart_pending:
            return False
        self._restart_pending = False
        self._fp = [np.array(f.params(), dtype=float) for f in self._funnels_nominal]
        self._alpha2_f = None
        self._alpha2_ref_prev = None
        return True

    def _alpha2_and_rate(self, alpha2: list[float], q_r: list[float], qd_r: list[float],
                         qdd_r: list[float], dt: float, full: bool
                         ) -> tuple[list[float], list[float]]:
        """alpha2 as e3 uses it, and its derivative (kN, kN/s).

        ``alpha2_dot = "reference"`` (desired compensation): alpha2 itself, and the
        derivative of alpha2 with every error zero (the forces of the reference motion,
        :meth:`~exca_funnel_control.control.nominal.NominalModel.reference_force_kN`)
        differenced over the period. ``"filter"``: :func:`command_filter`'s state and rate.
        """
        g = self.gains
        if g.alpha2_dot == 'filter':
            alpha2_f = list(alpha2) if self._alpha2_f is None else self._alpha2_f
            rate, self._alpha2_f = command_filter(alpha2, alpha2_f, g.command_filter_tau_s, dt)
            return alpha2_f, rate
        a2_ref = self.model.reference_force_kN(q_r, qd_r, qdd_r, full)
        prev, self._alpha2_ref_prev = self._alpha2_ref_prev, a2_ref
        return alpha2, ([0.0, 0.0, 0.0] if prev is None
                        else [(a2_ref[j] - prev[j]) / dt for j in range(3)])

    def _H3(self, ways: list[bool], p_m: list[float], terms: NominalTerms) -> list[float]:
        """H3 (kN/s per V) for valve openings ``ways`` (True: extend), times the flow gains."""
        H3 = self.model.H3(ways, p_m, terms)
        if not self._adapt_flow:
            return H3
        f = self._flow
        return [H3[j] * f[2 * j + (0 if ways[j] else 1)] for j in range(3)]

    def _valve_command(self, h3u: list[float], p_m: list[float], terms: NominalTerms,
                       H3_prev: tuple[list[bool], list[float]] | None
                       ) -> tuple[list[float], list[float]]:
        """(u, u_raw), V (:func:`valve_command`); keeps the opening for the next prediction."""
        ways = [v >= 0.0 for v in h3u]
        # the same directions as the previous command: H3 is the one the prediction used
        H3 = (H3_prev[1] if H3_prev is not None and H3_prev[0] == ways
              else self._H3(ways, p_m, terms))
        widths = deadband_widths(self._deadband, self._deadband0, self.gains.deadband_smoothing_V)
        u, u_raw, self._u_prev = valve_command(h3u, H3, self._deadband, widths, self._u_max)
        return u, u_raw

    def _output(self, tf: float, out12: FloatArray, out3: FloatArray, alpha2: list[float],
                N: list[float], x1: list[float], x2: list[float], x3: list[float],
                u: list[float], u_raw: list[float], deadband: list[float],
                flow: list[float]) -> ControlOutput:
        """Return the command, the signals (:data:`SIGNALS`) and the first breach.

        The breach of the step's own funnels (C1, C2); every controller reports C1's e1 funnel for
        the statistics.
        """
        e1, F1, e2, F2, z1, z2, alpha1 = out12[R_E1:R_ALPHA1 + 1].tolist()
        b1, b2 = (tuple(b == 1.0 for b in row) for row in out12[R_B1:R_B2 + 1].tolist())
        e3, F3, z3, b3 = out3[R_E3:R_B3 + 1].tolist()
        b3 = tuple(b == 1.0 for b in b3)
        breach = first_breach((b1, b2, b3), (e1, e2, e3), (F1, F2, F3))
        F1_c1 = [bound1(p0, p, a, tf)[0] for p0, p, a in self._c1_f1]
        rows = np.array((e1, F1 if self._law[0] else F1_c1, F1_c1, e2, F2, e3, F3, z1, z2, z3,
                         alpha1, alpha2, N[:3], N[3:], x1, x2, x3, u_raw, deadband,
                         self._tare, flow[0::2], flow[1::2]))
        return ControlOutput(u=np.array(u), signals=dict(zip(SIGNALS, rows)), breach=breach)

    # ------------------------------------------------------------------ run-time gains
    #: gains whose change moves the RBF centres: the weights then belong to other inputs
    NN_LAYOUT_GAINS = ('nn_speed_range', 'nn_force_range', 'nn_mode')
    #: gains that shape the funnels: the funnels restart (open around the errors) with them
    FUNNEL_GAINS = tuple(f'{name}_{j}' for j in (1, 2, 3) for name in ('phi0', 'phi', 'a'))

    def with_gains(self, gains: BacksteppingGains, t: float
                   ) -> tuple['BacksteppingController', list[str]]:
        """Return a controller with ``gains`` that keeps this one's learned state where it counts.

        As control_toolbox's PID keeps its integrator when its gains change (the ROS node calls it
        on ``ros2 param set``; this one is left as it was).

        Kept: the networks' weights and offsets (learning rates, leaks and norm bounds act
        from the next step), the speed observer's state (its new bandwidth from the next
        step), the command filter, the last command, the adapted deadbands and flow gains
        (unless their adaptation is switched off), the load tare (unless ``load_tare`` is
        switched off; switched on, it is taken at the next reset) and the funnel clock.
        Reset, and named in the returned list: the weights when :attr:`NN_LAYOUT_GAINS`
        change (the RBF centres move); the funnels, restarted at ``t`` (s) as at a new
        trajectory, when :attr:`FUNNEL_GAINS` change; the tare when ``load_tare`` is
        switched off.

        Returns
        -------
        controller, reset
            The new controller, and what of the state was reset (empty: all kept).
        """
        if gains.variant != self.gains.variant:
            raise ValueError(f'with_gains: variant {gains.variant!r} differs from '
                             f'{self.gains.variant!r} (build a new controller instead)')
        new = BacksteppingController(gains, self.model)
        reset: list[str] = []
        if all(getattr(gains, f) == getattr(self.gains, f) for f in self.NN_LAYOUT_GAINS):
            new.nn.W[:] = self.nn.W
            new.nn._eps[:] = self.nn._eps
            new.nn.X[:] = self.nn.X
        else:
            reset.append('the network weights (nn_speed_range / nn_force_range move the '
                         'RBF centres)')
        new.observer = self.observer.with_bandwidth(gains.observer_bandwidth)
        new._alpha2_f = None if self._alpha2_f is None else list(self._alpha2_f)
        new._alpha2_ref_prev = (None if self._alpha2_ref_prev is None
                                else list(self._alpha2_ref_prev))
        new._u_prev = None if self._u_prev is None else list(self._u_prev)
        if new._deadband0 == self._deadband0 and new._adapt_deadband:
            new._deadband = list(self._deadband)
        if new._adapt_flow:
            new._flow = list(self._flow)
        new._tare_pending = self._tare_pending
        if gains.load_tare:
            new._tare = list(self._tare)
        elif any(self._tare):
            reset.append('the load tare (load_tare switched off)')
        if all(getattr(gains, f) == getattr(self.gains, f) for f in self.FUNNEL_GAINS):
            new._t0, new._restart_pending = self._t0, self._restart_pending
            new._fp = [fp.copy() for fp in self._fp]
        else:
            new.restart_funnel(t)
            reset.append(f'the funnels (restarted at t = {t:.3f} s around the errors)')
        return new, reset
