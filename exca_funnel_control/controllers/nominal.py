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
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from exca_funnel_control.dynamics import RigidBodyModel
from exca_funnel_control.hydraulics import DP_LINEAR_PA, friction_torque, orifice_root
from exca_funnel_control.kinematics import CylinderKinematics
from exca_funnel_control.params import Machine

FloatArray = NDArray[np.float64]

KN = 1.0e3   # N per kN
#: joint speed (rad/s) below which the observer's friction model treats a joint as stuck
STICK_SPEED = 0.01
#: a chamber within this much of tank pressure counts as (partly) cavitating, Pa
CAVITATION_RAMP_PA = 0.5e6


@dataclass(frozen=True)
class NominalTerms:
    """The backstepping's model terms at one state (3-vectors unless noted)."""

    M: FloatArray            # 3x3, kg m^2
    J: FloatArray            # moment arms, m/rad
    tau_ff: FloatArray       # torque the model needs for the reference motion, N m
    G3: FloatArray           # kN/s
    Vcap: FloatArray         # chamber volumes, m^3
    Vrod: FloatArray
    force_kN: FloatArray     # measured cylinder force x3

    @property
    def G2(self) -> FloatArray:
        """-M^-1 (C v + G + T_f) at the terms' speed (rad/s^2), for analysis and tests."""
        return -np.linalg.solve(self.M, self.tau_ff - self.M @ self._qdd)

    def H2_solve(self, feedback_acc: FloatArray, decentralized: bool = True,
                 full_mode: bool = False, qdd: FloatArray | None = None) -> FloatArray:
        """x3 (kN) such that H2 x3 = (reference acceleration - G2) + feedback_acc.

        The model part is the inverse dynamics of the reference motion, ``tau_ff`` (or
        ``M qdd`` in the paper's full-NN mode, where the network carries all of G2).
        Decentralized: each joint's feedback acts through its own inertia ``diag(M)``;
        coupled: through ``M``.
        """
        base = self.M @ qdd if full_mode else self.tau_ff
        fb = np.diag(self.M) * feedback_acc if decentralized else self.M @ feedback_acc
        return (base + fb) / (self.J * KN)

    def H2_T(self, w: FloatArray, decoupled: bool = False) -> FloatArray:
        """H2^T w (for the step-3 cross term): diag(J) M^-1 w * 1e3 (diagonal M if decoupled)."""
        if decoupled:
            return self.J * KN * w / np.diag(self.M)
        return self.J * KN * np.linalg.solve(self.M, w)


def _lengths_and_arms(kin: CylinderKinematics, q: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Cylinder lengths (m) and moment arms (m/rad) at ``q``."""
    return kin.lengths(q), kin.moment_arms(q)


def _root(dp: FloatArray) -> FloatArray:
    """Vector form of hydraulics.orifice_root (laminar below DP_LINEAR_PA, 0 below 0)."""
    dp = np.maximum(dp, 0.0)
    return np.where(dp < DP_LINEAR_PA, dp / np.sqrt(DP_LINEAR_PA), np.sqrt(dp))


class NominalModel:
    """Nominal M, C, G, moment arms, friction and hydraulics for the controller."""

    def __init__(self, machine: Machine, rigid: RigidBodyModel) -> None:
        self.machine = machine
        self.rigid = rigid
        self.kin = CylinderKinematics(machine)
        c, h, f = machine.cylinders, machine.hydraulics, machine.friction
        self.A1 = np.asarray(c.area_cap_m2)
        self.A2 = np.asarray(c.area_rod_m2)
        self.V0 = np.asarray(c.dead_volume_m3)
        self.beta = h.beta_e_Pa
        self.ps, self.pr = h.p_supply_Pa, h.p_tank_Pa
        self.g = h.valve_gain
        self.rod_ratio = h.rod_edge_ratio
        self.fric = [(f.a1_Nm[i], f.a2_Nm[i], f.a3_Nms[i], f.g1_s[i], f.g2_s[i], f.g3_s[i])
                     for i in range(3)]

    def reference_force_kN(self, q: FloatArray, qd: FloatArray, qdd: FloatArray,
                           full_mode: bool = False) -> FloatArray:
        """Cylinder forces (kN) the model needs for the motion (q, qd, qdd): alpha2 with
        every error zero (inverse dynamics; ``M qdd`` only in the full-NN mode)."""
        J = _lengths_and_arms(self.kin, q)[1]
        if full_mode:
            tau = self.rigid.mass_matrix(q) @ qdd
        else:
            tau = self.rigid.rnea(q, qd, qdd) + self.friction(qd)
        return tau / (J * KN)

    def force_kN(self, pressures: FloatArray) -> FloatArray:
        p = np.asarray(pressures, dtype=float)
        return (self.A1 * p[0::2] - self.A2 * p[1::2]) / KN

    def friction(self, v: FloatArray) -> FloatArray:
        return np.array([friction_torque(float(v[i]), *self.fric[i]) for i in range(3)])

    def terms(self, q: FloatArray, v: FloatArray, pressures: FloatArray,
              qdd: FloatArray | None = None, with_friction: bool = True) -> NominalTerms:
        """Model terms at angles ``q``, speed ``v`` and acceleration ``qdd`` (default 0).

        ``tau_ff = M qdd + C v + G + T_f(v)`` by RNEA; G3 weights out cavitating chambers
        (judged for the direction of ``v``).
        """
        qdd = np.zeros(3) if qdd is None else np.asarray(qdd, dtype=float)
        M = self.rigid.mass_matrix(q)
        lengths, J = _lengths_and_arms(self.kin, q)
        tau = self.rigid.rnea(q, v, qdd)
        if with_friction:
            tau = tau + self.friction(v)
        y = np.minimum(np.maximum(lengths - self.kin.l_retracted_m, 0.0), self.kin.stroke_max_m)
        Vc = self.V0 + self.A1 * y
        Vr = self.V0 + self.A2 * (self.kin.stroke_max_m - y)
        w_cap, w_rod = self.live_chambers(np.sign(J * v), pressures)
        G3 = -self.beta * (w_cap * self.A1 ** 2 / Vc + w_rod * self.A2 ** 2 / Vr) * (J * v) / KN
        terms = NominalTerms(M=M, J=J, tau_ff=tau, G3=G3, Vcap=Vc, Vrod=Vr,
                             force_kN=self.force_kN(pressures))
        object.__setattr__(terms, "_qdd", qdd)
        return terms

    def accel_from_force(self, q: FloatArray, v: FloatArray, force_kN: FloatArray) -> FloatArray:
        """Joint accelerations the model predicts for the measured cylinder forces.

        Friction is a Karnopp stick-slip model: below ``STICK_SPEED`` a joint is stuck and
        friction cancels the net torque up to the static level (a1 + a2); above it, the
        smooth model of the paper. The smooth model alone, evaluated at an *estimated*
        speed, is a positive feedback in an observer (a phantom speed makes a phantom
        friction torque that sustains it); without any Coulomb part the observer sees the
        bucket move whenever the force changes while stiction holds it.
        """
        J = self.kin.moment_arms(q)
        nle = self.rigid.nonlinear_effects(q, v)
        tau_net = J * force_kN * KN - nle
        fric = np.empty(3)
        for i in range(3):
            a1, a2, a3 = self.fric[i][0], self.fric[i][1], self.fric[i][2]
            if abs(v[i]) < STICK_SPEED:
                fric[i] = min(max(tau_net[i], -(a1 + a2)), a1 + a2) + a3 * v[i]
            else:
                fric[i] = friction_torque(float(v[i]), *self.fric[i])
        M = self.rigid.mass_matrix(q)
        return np.linalg.solve(M, tau_net - fric)

    def live_chambers(self, sign_u: FloatArray, pressures: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Weights (0..1) of the cap and rod chambers in H3 and G3.

        A chamber being *filled* while it sits at tank pressure is cavitating on its make-up
        valve (an overrunning load: the arm falling under its own weight as it crowds).
        Its pressure is pinned, so neither its valve flow nor its compression acts on the
        force; only the metering-out edge of the other chamber does. The paper's model has
        no such case; without it the force gain is overestimated about five-fold on the arm.
        """
        w_cap, w_rod = self._live(sign_u, pressures)
        return np.array(w_cap), np.array(w_rod)

    def _live(self, sign_u: FloatArray, p: FloatArray) -> tuple[list[float], list[float]]:
        pr, ramp = self.pr, CAVITATION_RAMP_PA
        w_cap, w_rod = [1.0, 1.0, 1.0], [1.0, 1.0, 1.0]
        for i in range(3):
            if sign_u[i] >= 0.0:
                w_cap[i] = min(max((float(p[2 * i]) - pr) / ramp, 0.0), 1.0)
            else:
                w_rod[i] = min(max((float(p[2 * i + 1]) - pr) / ramp, 0.0), 1.0)
        return w_cap, w_rod

    def H3(self, sign_u: FloatArray, pressures: FloatArray, terms: NominalTerms,
           floor_fraction: float = 0.05) -> FloatArray:
        """Input gain H3 (kN/s per V) for commands of the given signs (paper Eq. 9).

        Floored at ``floor_fraction`` of its value at 1 MPa per metering edge, so a chamber
        at supply or tank pressure cannot make the inverse explode (the command is then
        limited by the +-10 V range instead). Cavitating chambers drop out
        (:meth:`live_chambers`). Scalar code: three joints are cheaper without numpy.
        """
        p = pressures
        w_cap, w_rod = self._live(sign_u, p)
        ps, pr, beta, g, rr = self.ps, self.pr, self.beta, self.g, self.rod_ratio
        out = np.empty(3)
        for i in range(3):
            p1, p2 = float(p[2 * i]), float(p[2 * i + 1])
            if sign_u[i] >= 0.0:
                r1, r2 = orifice_root(ps - p1)[0], orifice_root(p2 - pr)[0]
            else:
                r1, r2 = orifice_root(p1 - pr)[0], orifice_root(ps - p2)[0]
            a_cap = self.A1[i] / terms.Vcap[i]
            a_rod = rr * self.A2[i] / terms.Vrod[i]
            h3 = beta * (w_cap[i] * a_cap * r1 + w_rod[i] * a_rod * r2) * g
            ref = beta * (a_cap + a_rod) * g * 1.0e3
            out[i] = max(h3, floor_fraction * ref) / KN
        return out
