# SPDX-License-Identifier: Apache-2.0
r"""The controller's nominal model: what it knows of the machine.

Built from the URDF (Pinocchio) and config/excavator.yaml (linkages, cylinders,
hydraulics, friction); never from the plant's deviations. Units inside the backstepping:
x1 rad, x2 rad/s, x3 = cylinder force in kN (so the paper's F3 = 38 e^{-0.5t} + 20 is a
force-error funnel in kN: 20 kN is about 40 % of the boom cylinder's 50 kN at supply
pressure, wide enough to hold the 0.07 MPa pressure noise, i.e. 0.08 kN, many times over).

.. math::

    G_2 = -M^{-1}(C x_2 + G + T_f), \qquad H_2 = M^{-1} J \cdot 10^3

    G_3 = -\beta_e \Bigl(\frac{A_1^2}{V_1} + \frac{A_2^2}{V_2}\Bigr) J x_2 \cdot 10^{-3},\qquad
    H_3 = \beta_e \Bigl(\frac{A_1 R_1}{V_1} + r_g\frac{A_2 R_2}{V_2}\Bigr) g \cdot 10^{-3}

with :math:`r_g` the rod-side edge ratio of the spool (``hydraulics.rod_edge_ratio``).

Scalar code: every term is a list of three floats (M a nested 3x3 list), computed joint
by joint. On 3-vectors a numpy operation costs about 1 µs of overhead and a float
operation 0.05 µs, and the controller's 100 Hz step has to fit a small part of its
period (docs/benchmarks.md). The lengths and moment arms come from the tabulated
linkage (:meth:`CylinderKinematics.evaluators`, within 1e-9 m/rad of the exact ones).
"""
from __future__ import annotations

from typing import NamedTuple, Sequence

import numpy as np
from numpy.typing import NDArray

from exca_funnel_control.model.dynamics import RigidBodyModel
from exca_funnel_control.model.hydraulics import friction_torque, orifice_root
from exca_funnel_control.model.kinematics import CylinderKinematics
from exca_funnel_control.model.params import Machine

FloatArray = NDArray[np.float64]
Vec3 = list[float]

KN = 1.0e3   # N per kN
#: joint speed (rad/s) below which the observer's friction model treats a joint as stuck
STICK_SPEED = 0.01
#: a chamber being filled within this much of tank pressure counts as (partly)
#: cavitating, Pa: the make-up check valve's drop at full flow (0.05 MPa, K_MAKEUP in
#: hydraulics.py) plus the pressure noise (0.07 MPa, 3 sigma) and a margin. A wider ramp
#: marks healthy low-pressure chambers as cavitating: H3 is then underestimated and the
#: force loop's gain rises whenever a pressure swings towards tank. With 5-10 ms of sensor
#: latency that gain modulation drove growing boom and arm oscillations (0.5 MPa: 19 of
#: the campaign's 200 plants diverged under C1; 0.2 MPa: none; docs/campaign.md).
CAVITATION_RAMP_PA = 0.2e6


def solve3(M: list[list[float]], b: Sequence[float]) -> Vec3:
    """X with M x = b for a 3x3 M (nested lists) by Cramer's rule; M is the mass matrix,
    symmetric positive definite and well conditioned (its smallest eigenvalue is the
    bucket's inertia), so the cofactor form is as accurate as a factorization here.
    """
    (a, b_, c), (d, e, f), (g, h, k) = M
    A, B, C = e * k - f * h, f * g - d * k, d * h - e * g      # cofactors of the first row
    det = a * A + b_ * B + c * C
    x0, x1, x2 = b
    return [(A * x0 + (c * h - b_ * k) * x1 + (b_ * f - c * e) * x2) / det,
            (B * x0 + (a * k - c * g) * x1 + (c * d - a * f) * x2) / det,
            (C * x0 + (b_ * g - a * h) * x1 + (a * e - b_ * d) * x2) / det]


class NominalTerms(NamedTuple):
    """The backstepping's model terms at one state (lists of three floats unless noted)."""

    M: list[list[float]]     # 3x3, kg m^2
    J: Vec3                  # moment arms, m/rad
    tau_ff: Vec3             # torque the model needs for the reference motion, N m
    G3: Vec3                 # kN/s
    Vcap: Vec3               # chamber volumes, m^3
    Vrod: Vec3
    force_kN: Vec3           # measured cylinder force x3
    qdd: Vec3                # the acceleration the terms were evaluated for, rad/s^2

    @property
    def G2(self) -> FloatArray:
        """-M^-1 (C v + G + T_f) at the terms' speed (rad/s^2), for analysis and tests."""
        M = np.array(self.M)
        return -np.linalg.solve(M, np.array(self.tau_ff) - M @ np.array(self.qdd))

    def H2_solve(self, feedback_acc: Sequence[float], decentralized: bool = True,
                 full_mode: bool = False, qdd: Sequence[float] | None = None) -> Vec3:
        """x3 (kN) such that H2 x3 = (reference acceleration - G2) + feedback_acc.

        The model part is the inverse dynamics of the reference motion, ``tau_ff`` (or
        ``M qdd`` in the paper's full-NN mode, where the network carries all of G2).
        Decentralized: each joint's feedback acts through its own inertia ``diag(M)``;
        coupled: through ``M``.
        """
        M = self.M
        a = self.qdd if qdd is None else qdd
        out = []
        for i in range(3):
            Mi = M[i]
            base = (Mi[0] * a[0] + Mi[1] * a[1] + Mi[2] * a[2]) if full_mode else self.tau_ff[i]
            fb = (Mi[i] * feedback_acc[i] if decentralized else
                  Mi[0] * feedback_acc[0] + Mi[1] * feedback_acc[1] + Mi[2] * feedback_acc[2])
            out.append((base + fb) / (self.J[i] * KN))
        return out

    def H2_T(self, w: Sequence[float], decoupled: bool = False) -> Vec3:
        """H2^T w (for the step-3 cross term): diag(J) M^-1 w * 1e3 (diagonal M if decoupled)."""
        if decoupled:
            return [self.J[i] * KN * w[i] / self.M[i][i] for i in range(3)]
        x = solve3(self.M, w)
        return [self.J[i] * KN * x[i] for i in range(3)]


class NominalModel:
    """Nominal M, C, G, moment arms, friction and hydraulics for the controller."""

    def __init__(self, machine: Machine, rigid: RigidBodyModel,
                 cavitation_weight_floor: float = 0.0) -> None:
        self.machine = machine
        #: the least weight (0..1) of a cavitating chamber in G3 and H3 (:meth:`live1`);
        #: 1 = every chamber always counts in full
        self.cavitation_weight_floor = float(cavitation_weight_floor)
        self.rigid = rigid
        self.kin = CylinderKinematics(machine)
        self._length_arm = self.kin.evaluators()
        self._l_min = self.kin.l_retracted_m.tolist()
        self._y_max = self.kin.stroke_max_m.tolist()
        c, h, f = machine.cylinders, machine.hydraulics, machine.friction
        self.A1 = np.asarray(c.area_cap_m2)
        self.A2 = np.asarray(c.area_rod_m2)
        self.V0 = np.asarray(c.dead_volume_m3)
        self._A1, self._A2, self._V0 = self.A1.tolist(), self.A2.tolist(), self.V0.tolist()
        self.beta = h.beta_e_Pa
        self.ps, self.pr = h.p_supply_Pa, h.p_tank_Pa
        self.g = h.valve_gain
        self.rod_ratio = h.rod_edge_ratio
        self.fric = [(f.a1_Nm[i], f.a2_Nm[i], f.a3_Nms[i], f.g1_s[i], f.g2_s[i], f.g3_s[i])
                     for i in range(3)]

    def lengths_and_arms(self, q: Sequence[float]) -> tuple[Vec3, Vec3]:
        """Cylinder lengths (m) and moment arms (m/rad) at angles ``q`` (rad)."""
        pairs = [fn(float(qi)) for fn, qi in zip(self._length_arm, q)]
        return [p[0] for p in pairs], [p[1] for p in pairs]

    def reference_force_kN(self, q: Sequence[float], qd: Sequence[float],
                           qdd: Sequence[float], full_mode: bool = False) -> Vec3:
        """Cylinder forces (kN) the model needs for the motion (q, qd, qdd): alpha2 with
        every error zero (inverse dynamics; ``M qdd`` only in the full-NN mode).
        """
        J = self.lengths_and_arms(q)[1]
        if full_mode:
            M = self.rigid.mass_matrix(np.asarray(q, dtype=float))
            tau = (M @ np.asarray(qdd, dtype=float)).tolist()
        else:
            tau = self.rigid.rnea_scalars(q, qd, qdd)
            tau = [tau[i] + friction_torque(float(qd[i]), *self.fric[i]) for i in range(3)]
        return [tau[i] / (J[i] * KN) for i in range(3)]

    def force_kN(self, pressures: Sequence[float]) -> Vec3:
        """Cylinder forces A1 p_cap - A2 p_rod (kN) from the six chamber pressures (Pa)."""
        A1, A2, p = self._A1, self._A2, pressures
        return [(A1[i] * float(p[2 * i]) - A2[i] * float(p[2 * i + 1])) / KN for i in range(3)]

    def friction(self, v: Sequence[float]) -> Vec3:
        """The model's joint friction (N m) at speeds ``v`` (rad/s), paper Eq. (2)."""
        return [friction_torque(float(v[i]), *self.fric[i]) for i in range(3)]

    def terms(self, q: Sequence[float], v: Sequence[float], pressures: Sequence[float],
              qdd: Sequence[float] | None = None, with_friction: bool = True) -> NominalTerms:
        """Model terms at angles ``q``, speed ``v`` and acceleration ``qdd`` (default 0).

        ``tau_ff = M qdd + C v + G + T_f(v)`` by RNEA; G3 weights out cavitating chambers
        (judged for the direction of ``v``).
        """
        qdd = [0.0, 0.0, 0.0] if qdd is None else [float(x) for x in qdd]
        M, tau = self.rigid.mass_matrix_and_rnea_scalars(q, v, qdd)
        lengths, J = self.lengths_and_arms(q)
        beta, A1, A2, V0 = self.beta, self._A1, self._A2, self._V0
        G3, Vc, Vr = [], [], []
        for i in range(3):
            vi = float(v[i])
            if with_friction:
                tau[i] += friction_torque(vi, *self.fric[i])
            y = min(max(lengths[i] - self._l_min[i], 0.0), self._y_max[i])
            vc = V0[i] + A1[i] * y
            vr = V0[i] + A2[i] * (self._y_max[i] - y)
            w_cap, w_rod = self.live1(J[i] * vi >= 0.0, float(pressures[2 * i]),
                                      float(pressures[2 * i + 1]))
            G3.append(-beta * (w_cap * A1[i] ** 2 / vc + w_rod * A2[i] ** 2 / vr) * (J[i] * vi) / KN)
            Vc.append(vc)
            Vr.append(vr)
        return NominalTerms(M=M, J=J, tau_ff=tau, G3=G3, Vcap=Vc, Vrod=Vr,
                            force_kN=self.force_kN(pressures), qdd=qdd)

    def accel_from_force(self, q: Sequence[float], v: Sequence[float],
                         force_kN: Sequence[float]) -> Vec3:
        """Joint accelerations (rad/s^2) the model predicts for the measured cylinder forces.

        Friction is a Karnopp stick-slip model: below ``STICK_SPEED`` a joint is stuck and
        friction cancels the net torque up to the static level (a1 + a2); above it, the
        smooth model of the paper. The smooth model alone, evaluated at an *estimated*
        speed, is a positive feedback in an observer (a phantom speed makes a phantom
        friction torque that sustains it); without any Coulomb part the observer sees the
        bucket move whenever the force changes while stiction holds it.
        """
        q = [float(x) for x in q]
        v = [float(x) for x in v]
        J = self.lengths_and_arms(q)[1]
        M, nle = self.rigid.mass_matrix_and_bias_scalars(q, v)
        rhs = []
        for i in range(3):
            tau_net = J[i] * float(force_kN[i]) * KN - nle[i]
            a1, a2, a3 = self.fric[i][0], self.fric[i][1], self.fric[i][2]
            if abs(v[i]) < STICK_SPEED:
                fric = min(max(tau_net, -(a1 + a2)), a1 + a2) + a3 * v[i]
            else:
                fric = friction_torque(v[i], *self.fric[i])
            rhs.append(tau_net - fric)
        return solve3(M, rhs)

    def live1(self, filling_cap: bool, p_cap: float, p_rod: float) -> tuple[float, float]:
        """Weights (0..1) of one cylinder's cap and rod chambers in H3 and G3, for a motion
        that fills the cap side (``filling_cap``: command or extension >= 0) or the rod side.

        A chamber being *filled* while it sits at tank pressure is cavitating on its make-up
        valve (an overrunning load: the arm falling under its own weight as it crowds).
        Its pressure is pinned, so neither its valve flow nor its compression acts on the
        force; only the metering-out edge of the other chamber does. The paper's model has
        no such case; without it the force gain is overestimated about five-fold on the arm.
        A weight never falls below ``cavitation_weight_floor`` (1: both always count).
        """
        lo = self.cavitation_weight_floor
        if lo >= 1.0:
            return 1.0, 1.0
        if filling_cap:
            return lo + (1.0 - lo) * min(max((p_cap - self.pr) / CAVITATION_RAMP_PA, 0.0), 1.0), 1.0
        return 1.0, lo + (1.0 - lo) * min(max((p_rod - self.pr) / CAVITATION_RAMP_PA, 0.0), 1.0)

    def H3(self, positive: Sequence[bool], pressures: Sequence[float], terms: NominalTerms,
           floor_fraction: float = 0.05) -> Vec3:
        """Input gain H3 (kN/s per V) per joint for commands of the given signs
        (``positive[i]``: u_i >= 0), paper Eq. (9).

        Floored at ``floor_fraction`` of its value at 1 MPa per metering edge, so a chamber
        at supply or tank pressure cannot make the inverse explode (the command is then
        limited by the +-10 V range instead). Cavitating chambers drop out (:meth:`live1`).
        """
        ps, pr, bg, rr = self.ps, self.pr, self.beta * self.g, self.rod_ratio
        out = []
        for i in range(3):
            p_cap, p_rod = float(pressures[2 * i]), float(pressures[2 * i + 1])
            w_cap, w_rod = self.live1(positive[i], p_cap, p_rod)
            if positive[i]:
                r1, r2 = orifice_root(ps - p_cap)[0], orifice_root(p_rod - pr)[0]
            else:
                r1, r2 = orifice_root(p_cap - pr)[0], orifice_root(ps - p_rod)[0]
            a_cap = self._A1[i] / terms.Vcap[i]
            a_rod = rr * self._A2[i] / terms.Vrod[i]
            h3 = bg * (w_cap * a_cap * r1 + w_rod * a_rod * r2)
            out.append(max(h3, floor_fraction * bg * (a_cap + a_rod) * 1.0e3) / KN)
        return out
