r"""Planar kinematics of the excavator arm and its three cylinder linkages.

Frames (docs/model.md, "reference bench"): x forward, z up (written (x, y) in this
planar code), boom pivot A at the origin. The boom line A->B is at angle q1, the arm
line B->C at q1 + q2, the bucket line C->D at q1 + q2 + q3 (counter-clockwise
positive). ``polar(r, a) = r (cos a, sin a)``.

Cylinder lengths, each a function of its own joint only:

.. math::

    l_1(q_1) = |F - E|,\quad l_2(q_2) = |H - G|,\quad l_3(q_3) = |J - I|

with E fixed to the base, F to the boom; G to the boom, H to the arm; I, K to the arm,
M to the bucket and J the joint of the rocker K-J and the coupler M-J (the bucket
cylinder's rod end). The stroke is :math:`y_i = l_i - l_{i,min}` and the moment arm
:math:`J_i = \partial l_i / \partial q_i` (m/rad), so that a cylinder force
:math:`f_i = A_{i1} P_{i1} - A_{i2} P_{i2}` gives the joint torque
:math:`\tau_i = J_i f_i` (virtual work) and :math:`\dot y_i = J_i \dot q_i`.

:math:`J_i` is computed from the velocity of the moving hinge (exact), and the paper's
law-of-cosines form (Eq. 6) is kept as :meth:`CylinderKinematics.paper_moment_arm`
for the boom and the arm so the two can be checked against each other.
"""
from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from exca_funnel_control.params import Machine

FloatArray = NDArray[np.float64]


class KinematicsError(ValueError):
    """A pose the linkage cannot take (it does not assemble, or is out of range)."""


def _polar(r: float, a_rad: float) -> tuple[float, float]:
    return r * math.cos(a_rad), r * math.sin(a_rad)


class CylinderKinematics:
    """Lengths, strokes and moment arms of the boom, arm and bucket cylinders.

    Scalar methods (``length_i``, ``moment_arm_i``) take plain floats and are the hot
    path of the simulator; :meth:`lengths` and :meth:`moment_arms` take and return
    3-vectors.
    """

    #: number of table points per joint used to invert stroke -> angle
    TABLE_POINTS = 2001

    def __init__(self, machine: Machine) -> None:
        g = machine.geometry
        d = math.radians
        self._E = _polar(g.AE, -d(g.EAN_deg))                          # base frame
        self._AF, self._F_ang = g.AF, -d(g.BAF_deg)                       # boom frame
        self._G = (g.L1 + g.BG * math.cos(math.pi - d(g.ABG_deg)),        # boom frame
                   g.BG * math.sin(math.pi - d(g.ABG_deg)))
        self._L1 = g.L1
        self._BH, self._H_ang = g.BH, d(g.HBC_deg)                        # arm frame about B
        kx, ky = _polar(g.KC, math.pi - d(g.BCK_deg))
        self._K = (g.L2 + kx, ky)                                         # arm frame
        ix, iy = _polar(g.KI, math.pi - d(g.BKI_deg))
        self._I = (self._K[0] + ix, self._K[1] + iy)                      # arm frame
        self._C = (g.L2, 0.0)
        self._CM, self._M_ang = g.CM, d(g.MCD_deg)                        # bucket frame
        self._KJ, self._MJ = g.KJ, g.MJ
        self.geometry = g
        self.q_lower = machine.q_lower.copy()
        self.q_upper = machine.q_upper.copy()
        # Side of the four-bar: the one on which the cylinder extends as the bucket
        # curls (q3 falls), as the interface contract says.
        self._side = 1.0
        q_mid = 0.5 * (self.q_lower[2] + self.q_upper[2])
        if self.moment_arm_3(q_mid) > 0.0:
            self._side = -1.0
        # Stroke origin = fully retracted length over the joint range; the end stops
        # sit at the joint limits (docs/model.md).
        self._tables: list[tuple[FloatArray, FloatArray]] = []
        l_min, l_max = [], []
        for i, fn in enumerate((self.length_1, self.length_2, self.length_3)):
            qs = np.linspace(self.q_lower[i], self.q_upper[i], self.TABLE_POINTS)
            ls = np.array([fn(float(q)) for q in qs])
            dl = np.diff(ls)
            if not (np.all(dl > 0.0) or np.all(dl < 0.0)):
                raise KinematicsError(f"cylinder {i}: length is not monotonic over the joint range")
            l_min.append(float(ls.min()))
            l_max.append(float(ls.max()))
            order = np.argsort(ls)
            self._tables.append((ls[order], qs[order]))
        self.l_retracted_m = np.array(l_min)
        self.stroke_max_m = np.array(l_max) - self.l_retracted_m

    # ----------------------------------------------------------------- boom
    def _boom_F(self, q1: float) -> tuple[float, float, float, float]:
        a = q1 + self._F_ang
        c, s = math.cos(a), math.sin(a)
        return self._AF * c, self._AF * s, -self._AF * s, self._AF * c   # F and dF/dq1

    def length_1(self, q1: float) -> float:
        fx, fy, _, _ = self._boom_F(q1)
        return math.hypot(fx - self._E[0], fy - self._E[1])

    def moment_arm_1(self, q1: float) -> float:
        fx, fy, dfx, dfy = self._boom_F(q1)
        rx, ry = fx - self._E[0], fy - self._E[1]
        return (rx * dfx + ry * dfy) / math.hypot(rx, ry)

    # ----------------------------------------------------------------- arm
    def _arm_H(self, q2: float) -> tuple[float, float, float, float]:
        a = q2 + self._H_ang
        c, s = math.cos(a), math.sin(a)
        return self._L1 + self._BH * c, self._BH * s, -self._BH * s, self._BH * c

    def length_2(self, q2: float) -> float:
        hx, hy, _, _ = self._arm_H(q2)
        return math.hypot(hx - self._G[0], hy - self._G[1])

    def moment_arm_2(self, q2: float) -> float:
        hx, hy, dhx, dhy = self._arm_H(q2)
        rx, ry = hx - self._G[0], hy - self._G[1]
        return (rx * dhx + ry * dhy) / math.hypot(rx, ry)

    # ----------------------------------------------------------------- bucket
    def _bucket_J(self, q3: float) -> tuple[float, float, float, float]:
        """Coupler joint J and dJ/dq3 in the arm frame."""
        a = q3 + self._M_ang
        c, s = math.cos(a), math.sin(a)
        mx, my = self._C[0] + self._CM * c, self._C[1] + self._CM * s
        dmx, dmy = -self._CM * s, self._CM * c
        kx, ky = self._K
        ux, uy = mx - kx, my - ky
        dist = math.hypot(ux, uy)
        if dist <= abs(self._KJ - self._MJ) or dist >= self._KJ + self._MJ:
            raise KinematicsError(f"bucket linkage does not assemble at q3 = {q3:.4f} rad")
        along = (self._KJ ** 2 - self._MJ ** 2 + dist ** 2) / (2.0 * dist)
        h = math.sqrt(max(self._KJ ** 2 - along ** 2, 0.0))
        ux, uy = ux / dist, uy / dist
        jx = kx + along * ux - self._side * h * uy
        jy = ky + along * uy + self._side * h * ux
        # Velocity: (J-K).J' = 0 and (J-M).(J'-M') = 0.
        a11, a12 = jx - kx, jy - ky
        a21, a22 = jx - mx, jy - my
        b2 = a21 * dmx + a22 * dmy
        det = a11 * a22 - a12 * a21
        if abs(det) < 1e-12:
            raise KinematicsError(f"bucket linkage is singular at q3 = {q3:.4f} rad")
        djx = (-a12 * b2) / det
        djy = (a11 * b2) / det
        return jx, jy, djx, djy

    def length_3(self, q3: float) -> float:
        jx, jy, _, _ = self._bucket_J(q3)
        return math.hypot(jx - self._I[0], jy - self._I[1])

    def moment_arm_3(self, q3: float) -> float:
        jx, jy, djx, djy = self._bucket_J(q3)
        rx, ry = jx - self._I[0], jy - self._I[1]
        return (rx * djx + ry * djy) / math.hypot(rx, ry)

    # ----------------------------------------------------------------- vector forms
    def lengths(self, q: FloatArray) -> FloatArray:
        """Cylinder lengths (m) at joint angles ``q`` (rad), shape (3,)."""
        return np.array([self.length_1(float(q[0])), self.length_2(float(q[1])),
                         self.length_3(float(q[2]))])

    def moment_arms(self, q: FloatArray) -> FloatArray:
        """Moment arms J_i = dl_i/dq_i (m/rad), shape (3,)."""
        return np.array([self.moment_arm_1(float(q[0])), self.moment_arm_2(float(q[1])),
                         self.moment_arm_3(float(q[2]))])

    def strokes(self, q: FloatArray) -> FloatArray:
        """Piston strokes y_i = l_i - l_i,min (m), shape (3,)."""
        return self.lengths(q) - self.l_retracted_m

    def angles_from_strokes(self, y: FloatArray) -> FloatArray:
        """Invert the strokes (m) to joint angles (rad): table look-up, then Newton.

        Strokes outside [0, stroke_max] are clipped to it (a cable sensor reading past an
        end stop is noise), so the result always lies in the joint range.
        """
        y = np.asarray(y, dtype=float)
        q = np.empty(3)
        fns = ((self.length_1, self.moment_arm_1), (self.length_2, self.moment_arm_2),
               (self.length_3, self.moment_arm_3))
        for i in range(3):
            target = self.l_retracted_m[i] + min(max(float(y[i]), 0.0), float(self.stroke_max_m[i]))
            ls, qs = self._tables[i]
            qi = float(np.interp(target, ls, qs))
            length, arm = fns[i]
            for _ in range(2):
                qi -= (length(qi) - target) / arm(qi)
            q[i] = min(max(qi, self.q_lower[i]), self.q_upper[i])
        return q

    def paper_moment_arm(self, i: int, q_i: float) -> float:
        """|J_i| by the paper's Eq. (6) law-of-cosines form (boom i=0 and arm i=1 only).

        J1 = AF sin(arccos((AF^2 + l1^2 - AE^2) / (2 AF l1))), the distance from the pivot
        to the cylinder line; likewise J2 with BG, BH. Used as a cross-check.
        """
        g = self.geometry
        if i == 0:
            r, other, length = g.AF, g.AE, self.length_1(q_i)
        elif i == 1:
            r, other, length = g.BH, g.BG, self.length_2(q_i)
        else:
            raise ValueError("the law-of-cosines form covers the boom (0) and the arm (1)")
        cos_a = (r ** 2 + length ** 2 - other ** 2) / (2.0 * r * length)
        return r * math.sin(math.acos(max(-1.0, min(1.0, cos_a))))

    def hinge_points(self, q: FloatArray) -> dict[str, tuple[float, float]]:
        """World (x, z) of every hinge, for drawing and checks."""
        q1, q2, q3 = (float(v) for v in q)
        def to_world(p: tuple[float, float], origin: tuple[float, float], ang: float):
            c, s = math.cos(ang), math.sin(ang)
            return origin[0] + c * p[0] - s * p[1], origin[1] + s * p[0] + c * p[1]
        A = (0.0, 0.0)
        B = to_world((self._L1, 0.0), A, q1)
        C = to_world(self._C, B, q1 + q2)
        fx, fy, _, _ = self._boom_F(q1)
        hx, hy, _, _ = self._arm_H(q2)
        jx, jy, _, _ = self._bucket_J(q3)
        a3 = q3 + self._M_ang
        m_arm = (self._C[0] + self._CM * math.cos(a3), self._C[1] + self._CM * math.sin(a3))
        return {"A": A, "B": B, "C": C, "E": self._E, "F": (fx, fy),
                "G": to_world((self._G[0] - self._L1, self._G[1]), B, q1),
                "H": to_world((hx - self._L1, hy), B, q1),
                "I": to_world(self._I, B, q1 + q2), "K": to_world(self._K, B, q1 + q2),
                "J": to_world((jx, jy), B, q1 + q2), "M": to_world(m_arm, B, q1 + q2)}


# ------------------------------------------------------------------ arm FK / IK
def tip_position(q: FloatArray, L: tuple[float, float, float]) -> FloatArray:
    """Bucket tooth tip D (x, z) in m for joint angles q (rad)."""
    a1 = q[0]
    a2 = a1 + q[1]
    a3 = a2 + q[2]
    return np.array([L[0] * math.cos(a1) + L[1] * math.cos(a2) + L[2] * math.cos(a3),
                     L[0] * math.sin(a1) + L[1] * math.sin(a2) + L[2] * math.sin(a3)])


def inverse_kinematics(x: float, z: float, phi: float,
                       L: tuple[float, float, float]) -> FloatArray:
    """Joint angles (rad) putting the tip at (x, z) m with bucket angle q1+q2+q3 = phi.

    The elbow solution is the excavator's one: the arm below the boom (q2 < 0).
    """
    cx = x - L[2] * math.cos(phi)
    cz = z - L[2] * math.sin(phi)
    r2 = cx * cx + cz * cz
    cos_q2 = (r2 - L[0] ** 2 - L[1] ** 2) / (2.0 * L[0] * L[1])
    if not -1.0 <= cos_q2 <= 1.0:
        raise KinematicsError(f"tip ({x:.3f}, {z:.3f}) m is out of reach")
    q2 = -math.acos(cos_q2)
    q1 = math.atan2(cz, cx) - math.atan2(L[1] * math.sin(q2), L[0] + L[1] * math.cos(q2))
    return np.array([q1, q2, phi - q1 - q2])
