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

with :math:`r_g` the rod-side edge ratio of the spool (``hydraulics.rod_edge_ratio``, or
the controller's ``h3_rod_edge_ratio``: BacksteppingGains).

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
from exca_funnel_control.model.hydraulics import friction_torque
from exca_funnel_control.model.jit import compiled
from exca_funnel_control.model.jit import friction_torque as friction_c
from exca_funnel_control.model.jit import orifice_root as orifice_root_c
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
    """X with M x = b for a 3x3 M (nested lists) by Cramer's rule.

    M is the mass matrix, symmetric positive definite and well conditioned (its smallest eigenvalue
    is the bucket's inertia), so the cofactor form is as accurate as a factorization here.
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
                 cavitation_weight_floor: float = 0.0, h3_rod_edge_ratio: float = 0.0) -> None:
        self.machine = machine
        #: the least weight (0..1) of a cavitating chamber in G3 and H3 (:meth:`live1`);
        #: 1 = every chamber always counts in full
        self.cavitation_weight_floor = float(cavitation_weight_floor)
        self.rigid = rigid
        self.kin = CylinderKinematics(machine)
        self._length_arm = self.kin.evaluators()
        # the same tables as arrays for table_joints: cells (3, n_max, 7), ends (3, 8)
        tables = [self.kin.hermite_table(i) for i in range(3)]
        self._cells = np.zeros((3, max(len(c) for c, _ in tables), 7))
        for i, (c, _) in enumerate(tables):
            self._cells[i, :len(c)] = c
        self._ends = np.array([e for _, e in tables], dtype=float)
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
        #: the rod-side edge ratio r_g of H3: ``h3_rod_edge_ratio``, or the machine file's if 0
        self.rod_ratio = float(h3_rod_edge_ratio) or h.rod_edge_ratio
        self.fric = [(f.a1_Nm[i], f.a2_Nm[i], f.a3_Nms[i], f.g1_s[i], f.g2_s[i], f.g3_s[i])
                     for i in range(3)]
        # per joint A1, A2, V0, l_min, y_max and the six friction parameters, for the kernels
        self._joint_data = np.array([[self._A1[i], self._A2[i], self._V0[i], self._l_min[i],
                                      self._y_max[i], *self.fric[i]] for i in range(3)],
                                    dtype=float)

    def lengths_and_arms(self, q: Sequence[float]) -> tuple[Vec3, Vec3]:
        """Cylinder lengths (m) and moment arms (m/rad) at angles ``q`` (rad)."""
        lengths, arms = table_joints(tuple([float(x) for x in q]), self._cells, self._ends)
        return list(lengths), list(arms)

    def reference_force_kN(self, q: Sequence[float], qd: Sequence[float],
                           qdd: Sequence[float], full_mode: bool = False) -> Vec3:
        """Cylinder forces (kN) the model needs for the motion (q, qd, qdd).

        alpha2 with every error zero (inverse dynamics; ``M qdd`` only in the full-NN mode).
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
        """Return the model's joint friction (N m) at speeds ``v`` (rad/s), paper Eq. (2)."""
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
        p = tuple([float(x) for x in pressures])
        tau, G3, Vc, Vr, force = terms_joints(
            tuple([float(x) for x in v]), p, tuple(lengths), tuple(J), tuple(tau),
            self._joint_data, self.beta, self.pr, self.cavitation_weight_floor,
            bool(with_friction))
        return NominalTerms(M=M, J=J, tau_ff=list(tau), G3=list(G3), Vcap=list(Vc),
                            Vrod=list(Vr), force_kN=list(force), qdd=qdd)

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
        """Weights (0..1) of one cylinder's cap and rod chambers in H3 and G3.

        For a motion that fills the cap side (``filling_cap``: command or extension >= 0) or the
        rod side.

        A chamber being *filled* while it sits at tank pressure is cavitating on its make-up
        valve (an overrunning load: the arm falling under its own weight as it crowds).
        Its pressure is pinned, so neither its valve flow nor its compression acts on the
        force; only the metering-out edge of the other chamber does. The paper's model has
        no such case; without it the force gain is overestimated about five-fold on the arm.
        A weight never falls below ``cavitation_weight_floor`` (1: both always count).
        """
        return live_weights(bool(filling_cap), float(p_cap), float(p_rod), self.pr,
                            self.cavitation_weight_floor)

    def H3(self, positive: Sequence[bool], pressures: Sequence[float], terms: NominalTerms,
           floor_fraction: float = 0.05) -> Vec3:
        """Return the input gain H3 (kN/s per V) per joint for commands of the given signs.

        ``positive[i]``: u_i >= 0; paper Eq. (9).

        Floored at ``floor_fraction`` of its value at 1 MPa per metering edge, so a chamber
        at supply or tank pressure cannot make the inverse explode (the command is then
        limited by the +-10 V range instead). Cavitating chambers drop out (:meth:`live1`).
        """
        return list(h3_joints(tuple([bool(b) for b in positive]),
                              tuple([float(x) for x in pressures]), tuple(terms.Vcap),
                              tuple(terms.Vrod), self._joint_data, self.ps, self.pr,
                              self.beta * self.g, self.rod_ratio, self.cavitation_weight_floor,
                              float(floor_fraction)))


@compiled
def live_weights(filling_cap: bool, p_cap: float, p_rod: float, p_tank: float,
                 floor: float) -> tuple[float, float]:
    """Give the weights of :meth:`NominalModel.live1` (``floor``: the least weight)."""
    if floor >= 1.0:
        return 1.0, 1.0
    if filling_cap:
        return floor + (1.0 - floor) * min(max((p_cap - p_tank) / CAVITATION_RAMP_PA, 0.0),
                                           1.0), 1.0
    return 1.0, floor + (1.0 - floor) * min(max((p_rod - p_tank) / CAVITATION_RAMP_PA, 0.0),
                                            1.0)


@compiled
def terms_joints(v: tuple, p: tuple, lengths: tuple, J: tuple, tau: tuple,
                 joint_data: FloatArray, beta: float, p_tank: float, floor: float,
                 with_friction: bool) -> tuple[tuple, tuple, tuple, tuple, tuple]:
    """Give the per-joint part of :meth:`NominalModel.terms`.

    From the speeds ``v`` (rad/s), the six pressures ``p`` (Pa), the cylinder lengths
    (m) and moment arms (m/rad) and the RNEA torques ``tau`` (N m): tau_ff (with the
    friction if ``with_friction``), G3 (kN/s), the chamber volumes (m^3) and the
    measured forces (kN). ``joint_data`` (3, 11): per joint A1, A2, V0, l_min, y_max and
    the friction's a1, a2, a3, g1, g2, g3.
    """
    t0, t1, t2 = tau
    tau_out = [t0, t1, t2]
    G3 = [0.0, 0.0, 0.0]
    Vc = [0.0, 0.0, 0.0]
    Vr = [0.0, 0.0, 0.0]
    force = [0.0, 0.0, 0.0]
    for i in range(3):
        A1, A2, V0, l_min, y_max = (joint_data[i, 0], joint_data[i, 1], joint_data[i, 2],
                                    joint_data[i, 3], joint_data[i, 4])
        vi = v[i]
        if with_friction:
            tau_out[i] += friction_c(vi, joint_data[i, 5], joint_data[i, 6], joint_data[i, 7],
                                     joint_data[i, 8], joint_data[i, 9], joint_data[i, 10])
        y = min(max(lengths[i] - l_min, 0.0), y_max)
        vc = V0 + A1 * y
        vr = V0 + A2 * (y_max - y)
        w_cap, w_rod = live_weights(J[i] * vi >= 0.0, p[2 * i], p[2 * i + 1], p_tank, floor)
        G3[i] = -beta * (w_cap * A1 ** 2 / vc + w_rod * A2 ** 2 / vr) * (J[i] * vi) / KN
        Vc[i] = vc
        Vr[i] = vr
        force[i] = (A1 * p[2 * i] - A2 * p[2 * i + 1]) / KN
    return ((tau_out[0], tau_out[1], tau_out[2]), (G3[0], G3[1], G3[2]),
            (Vc[0], Vc[1], Vc[2]), (Vr[0], Vr[1], Vr[2]), (force[0], force[1], force[2]))


@compiled
def h3_joints(positive: tuple, p: tuple, Vcap: tuple, Vrod: tuple, joint_data: FloatArray,
              ps: float, p_tank: float, beta_g: float, rod_ratio: float, floor: float,
              floor_fraction: float) -> tuple[float, float, float]:
    """Give :meth:`NominalModel.H3` (kN/s per V) per joint.

    ``joint_data``: that of :func:`terms_joints`; ``beta_g``: bulk modulus times valve
    gain.
    """
    out = [0.0, 0.0, 0.0]
    for i in range(3):
        p_cap, p_rod = p[2 * i], p[2 * i + 1]
        w_cap, w_rod = live_weights(positive[i], p_cap, p_rod, p_tank, floor)
        if positive[i]:
            r1, r2 = orifice_root_c(ps - p_cap)[0], orifice_root_c(p_rod - p_tank)[0]
        else:
            r1, r2 = orifice_root_c(p_cap - p_tank)[0], orifice_root_c(ps - p_rod)[0]
        a_cap = joint_data[i, 0] / Vcap[i]
        a_rod = rod_ratio * joint_data[i, 1] / Vrod[i]
        h3 = beta_g * (w_cap * a_cap * r1 + w_rod * a_rod * r2)
        out[i] = max(h3, floor_fraction * beta_g * (a_cap + a_rod) * 1.0e3) / KN
    return out[0], out[1], out[2]


@compiled
def table_joints(q: tuple, cells: FloatArray, ends: FloatArray) -> tuple[tuple, tuple]:
    """Give the cylinder lengths (m) and moment arms (m/rad) at angles ``q`` (rad).

    From the three joints' cubic Hermite tables
    (:meth:`~exca_funnel_control.model.kinematics.CylinderKinematics.hermite_table`:
    ``cells`` (3, n, 7), ``ends`` (3, 8)) with the operations of the tables' own
    evaluators; linear past their ends.
    """
    lengths = [0.0, 0.0, 0.0]
    arms = [0.0, 0.0, 0.0]
    for i in range(3):
        e = ends[i]
        qi = q[i]
        s = (qi - e[0]) * e[1]
        if 0.0 <= s < e[2]:
            k = int(s)
            t = s - k
            c = cells[i, k]
            lengths[i] = c[0] + t * (c[1] + t * (c[2] + t * c[3]))
            arms[i] = c[4] + t * (c[5] + t * c[6])
        elif s >= e[2]:
            lengths[i] = e[5] + e[6] * (qi - e[7])
            arms[i] = e[6]
        else:
            lengths[i] = e[3] + e[4] * (qi - e[0])
            arms[i] = e[4]
    return (lengths[0], lengths[1], lengths[2]), (arms[0], arms[1], arms[2])
