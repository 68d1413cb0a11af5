# SPDX-License-Identifier: Apache-2.0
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

Tabulated fast path. The exact formulas cost a few µs a call (the bucket's circle
intersection most), too much for a 1 kHz simulator in Python, so each
:math:`(l_i, J_i)(q_i)` is also tabulated at ``TABLE_POINTS`` equally spaced angles over
the joint range, extended by ``TABLE_MARGIN_RAD`` past each limit (end-stop
penetration stays in the table), and evaluated by the cubic Hermite interpolant of the
exact :math:`l_i` and :math:`J_i = l_i'` at the knots; its derivative is the returned
moment arm. With knot spacing :math:`h` the errors are bounded by
:math:`h^4 \max|l^{(4)}| / 384` (length) and :math:`\sqrt3 h^3 \max|l^{(4)}| / 216`
(moment arm). On the packaged geometry (h = 0.4, 0.6 and 0.95 mrad for the boom, arm
and bucket) the measured maxima over the range and the margin are 6e-15 m and 2e-11
m/rad (bucket; 1e-12 m/rad boom and arm), the length at its floating-point rounding
level; the stated bounds ``TABLE_LENGTH_ERROR_M`` and ``TABLE_ARM_ERROR_M_PER_RAD``
are checked over the whole range by ``test/unit/test_plant_speed.py``. Past the table the
length is extrapolated linearly (the arm held at its end value).
:meth:`CylinderKinematics.length_and_arm` and the ``*_fast`` vector forms use the tables;
``length_i``, ``moment_arm_i``, :meth:`lengths`, :meth:`moment_arms`,
:meth:`strokes` and :meth:`angles_from_strokes` stay exact. Tables depend only on the
geometry and the joint limits and are shared between instances.
"""
from __future__ import annotations

import bisect
import math
from typing import Callable

import numpy as np
from numpy.typing import NDArray

from exca_funnel_control.model.params import Machine

FloatArray = NDArray[np.float64]
#: a per-joint map q_i (rad) -> (l_i (m), J_i (m/rad))
LengthArmFn = Callable[[float], tuple[float, float]]

#: stated bounds of the tabulated path against the exact formulas over the joint range
#: plus the margin (measured 6e-15 m and 2e-11 m/rad on the packaged geometry; the
#: bounds leave room for other geometries of the same size)
TABLE_LENGTH_ERROR_M = 1.0e-12
TABLE_ARM_ERROR_M_PER_RAD = 1.0e-9
#: bound of the tabulated stroke -> angle inversion against the exact one (rad;
#: measured 8e-14 rad)
TABLE_ANGLE_ERROR_RAD = 1.0e-10


class KinematicsError(ValueError):
    """A pose the linkage cannot take (it does not assemble, or is out of range)."""


def _polar(r: float, a_rad: float) -> tuple[float, float]:
    return r * math.cos(a_rad), r * math.sin(a_rad)


class CylinderKinematics:
    """Lengths, strokes and moment arms of the boom, arm and bucket cylinders.

    Scalar methods (``length_i``, ``moment_arm_i``, :meth:`length_and_arm_exact`) are
    the exact formulas; :meth:`length_and_arm` and :meth:`evaluators` are the tabulated
    fast path (module docstring) that the simulator uses. :meth:`lengths`,
    :meth:`moment_arms` and :meth:`strokes` take and return 3-vectors (exact), and the
    ``*_fast`` forms are the same from the tables.
    """

    #: table knots per joint over the joint range (both limits are knots)
    TABLE_POINTS = 4001
    #: the tables extend this far past each joint limit (rad), where the linkage assembles
    TABLE_MARGIN_RAD = 0.1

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
        self._exact: tuple[LengthArmFn, LengthArmFn, LengthArmFn] = (
            self._length_arm_1, self._length_arm_2, self._length_arm_3)
        # Stroke origin = fully retracted length over the joint range; the end stops
        # sit at the joint limits (docs/model.md).
        key = (g, tuple(self.q_lower.tolist()), tuple(self.q_upper.tolist()),
               self.TABLE_POINTS, self.TABLE_MARGIN_RAD)
        tables = _TABLE_CACHE.get(key)
        if tables is None:
            tables = tuple(_LinkageTable(self._exact[i], float(self.q_lower[i]),
                                         float(self.q_upper[i]), self.TABLE_POINTS,
                                         self.TABLE_MARGIN_RAD, i) for i in range(3))
            if len(_TABLE_CACHE) >= 16:
                _TABLE_CACHE.clear()
            _TABLE_CACHE[key] = tables
        self._table: tuple[_LinkageTable, ...] = tables
        self._fast: tuple[LengthArmFn, LengthArmFn, LengthArmFn] = tuple(  # type: ignore[assignment]
            t.length_and_arm for t in tables)
        self.l_retracted_m = np.array([t.l_min for t in tables])
        self.stroke_max_m = np.array([t.l_max for t in tables]) - self.l_retracted_m

    # ----------------------------------------------------------------- boom
    def _boom_F(self, q1: float) -> tuple[float, float, float, float]:
        a = q1 + self._F_ang
        c, s = math.cos(a), math.sin(a)
        return self._AF * c, self._AF * s, -self._AF * s, self._AF * c   # F and dF/dq1

    def _length_arm_1(self, q1: float) -> tuple[float, float]:
        fx, fy, dfx, dfy = self._boom_F(q1)
        rx, ry = fx - self._E[0], fy - self._E[1]
        r = math.hypot(rx, ry)
        return r, (rx * dfx + ry * dfy) / r

    def length_1(self, q1: float) -> float:
        return self._length_arm_1(q1)[0]

    def moment_arm_1(self, q1: float) -> float:
        return self._length_arm_1(q1)[1]

    # ----------------------------------------------------------------- arm
    def _arm_H(self, q2: float) -> tuple[float, float, float, float]:
        a = q2 + self._H_ang
        c, s = math.cos(a), math.sin(a)
        return self._L1 + self._BH * c, self._BH * s, -self._BH * s, self._BH * c

    def _length_arm_2(self, q2: float) -> tuple[float, float]:
        hx, hy, dhx, dhy = self._arm_H(q2)
        rx, ry = hx - self._G[0], hy - self._G[1]
        r = math.hypot(rx, ry)
        return r, (rx * dhx + ry * dhy) / r

    def length_2(self, q2: float) -> float:
        return self._length_arm_2(q2)[0]

    def moment_arm_2(self, q2: float) -> float:
        return self._length_arm_2(q2)[1]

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
            raise KinematicsError(f'bucket linkage does not assemble at q3 = {q3:.4f} rad')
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
            raise KinematicsError(f'bucket linkage is singular at q3 = {q3:.4f} rad')
        djx = (-a12 * b2) / det
        djy = (a11 * b2) / det
        return jx, jy, djx, djy

    def _length_arm_3(self, q3: float) -> tuple[float, float]:
        jx, jy, djx, djy = self._bucket_J(q3)
        rx, ry = jx - self._I[0], jy - self._I[1]
        r = math.hypot(rx, ry)
        return r, (rx * djx + ry * djy) / r

    def length_3(self, q3: float) -> float:
        return self._length_arm_3(q3)[0]

    def moment_arm_3(self, q3: float) -> float:
        return self._length_arm_3(q3)[1]

    # ----------------------------------------------------------------- scalar pairs
    def length_and_arm_exact(self, i: int, q_i: float) -> tuple[float, float]:
        """Return the exact cylinder length l_i (m) and moment arm J_i (m/rad) of joint ``i``.

        At ``q_i`` (rad), from one evaluation of the linkage.
        """
        return self._exact[i](q_i)

    def length_and_arm(self, i: int, q_i: float) -> tuple[float, float]:
        """Tabulated l_i (m) and J_i (m/rad) of joint ``i`` (0 boom, 1 arm, 2 bucket).

        Within ``TABLE_LENGTH_ERROR_M`` and ``TABLE_ARM_ERROR_M_PER_RAD`` of the exact
        formulas over the joint range plus ``TABLE_MARGIN_RAD``; linear extrapolation
        past that (module docstring).
        """
        return self._fast[i](q_i)

    def table_limits(self, i: int) -> tuple[float, float]:
        """Return the angles (rad) between which joint ``i`` is tabulated.

        The range plus the margin, less where the linkage stops assembling; linear extrapolation
        outside.
        """
        return self._table[i].q_first, self._table[i].q_last

    def hermite_table(self, i: int) -> tuple[FloatArray, FloatArray]:
        """Joint ``i``'s table as arrays, for a compiled evaluator (exca_plant_sim.kernels).

        The cells (n, 7) ``(c0, c1, c2, c3, b1, b2, b3)`` of :class:`_LinkageTable` and ``(q_first,
        1/h, n, l_first, J_first, l_last, J_last, q_last)``, the numbers that :meth:`evaluators`
        uses.
        """
        tab = self._table[i]
        return np.array(tab.cells, dtype=float), np.array(tab.ends, dtype=float)

    def evaluators(self, exact: bool = False) -> tuple[LengthArmFn, LengthArmFn, LengthArmFn]:
        """Return the three per-joint functions q_i -> (l_i, J_i): tabulated, or ``exact``.

        For hot loops: one plain call per joint, no method or index look-up.
        """
        return self._exact if exact else self._fast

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

    def lengths_fast(self, q: FloatArray) -> FloatArray:
        """:meth:`lengths` from the tables (m), shape (3,)."""
        f1, f2, f3 = self._fast
        q1, q2, q3 = q[0:3].tolist() if isinstance(q, np.ndarray) else (float(v) for v in q)
        return np.array([f1(q1)[0], f2(q2)[0], f3(q3)[0]])

    def moment_arms_fast(self, q: FloatArray) -> FloatArray:
        """:meth:`moment_arms` from the tables (m/rad), shape (3,)."""
        f1, f2, f3 = self._fast
        q1, q2, q3 = q[0:3].tolist() if isinstance(q, np.ndarray) else (float(v) for v in q)
        return np.array([f1(q1)[1], f2(q2)[1], f3(q3)[1]])

    def strokes_fast(self, q: FloatArray) -> FloatArray:
        """:meth:`strokes` from the tables (m), shape (3,)."""
        return self.lengths_fast(q) - self.l_retracted_m

    def strokes_and_arms_fast(self, q: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Strokes (m) and moment arms (m/rad) from the tables, each shape (3,)."""
        f1, f2, f3 = self._fast
        q1, q2, q3 = q[0:3].tolist() if isinstance(q, np.ndarray) else (float(v) for v in q)
        (l1, j1), (l2, j2), (l3, j3) = f1(q1), f2(q2), f3(q3)
        return np.array([l1, l2, l3]) - self.l_retracted_m, np.array([j1, j2, j3])

    def angles_from_strokes(self, y: FloatArray) -> FloatArray:
        """Invert the strokes (m) to joint angles (rad).

        Table inversion, then one Newton step on the exact length (the table is already within
        ~1e-13 rad of the root).

        Strokes outside [0, stroke_max] are clipped to it (a cable sensor reading past an
        end stop is noise), so the result always lies in the joint range.
        """
        y = np.asarray(y, dtype=float)
        q = np.empty(3)
        for i in range(3):
            tab = self._table[i]
            target = tab.l_min + min(max(float(y[i]), 0.0), tab.l_max - tab.l_min)
            qi = tab.angle_of_length(target)
            length, arm = self._exact[i](qi)
            qi -= (length - target) / arm
            q[i] = min(max(qi, tab.q_lo), tab.q_hi)
        return q

    def angles_from_strokes_fast(self, y: FloatArray) -> FloatArray:
        """:meth:`angles_from_strokes` from the tables only (rad).

        Within ``TABLE_ANGLE_ERROR_RAD`` of it; same clipping.
        """
        y1, y2, y3 = y[0:3].tolist() if isinstance(y, np.ndarray) else (float(v) for v in y)
        t1, t2, t3 = self._table
        return np.array([t1.angle_of_stroke(y1), t2.angle_of_stroke(y2), t3.angle_of_stroke(y3)])

    def angle_of_stroke_fns(self) -> tuple[Callable[[float], float], ...]:
        """Return per-joint functions stroke y_i (m) -> q_i (rad), tabulated.

        They clip as :meth:`angles_from_strokes_fast` does.
        """
        return tuple(t.angle_of_stroke for t in self._table)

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
            raise ValueError('the law-of-cosines form covers the boom (0) and the arm (1)')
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
        return {'A': A, 'B': B, 'C': C, 'E': self._E, 'F': (fx, fy),
                'G': to_world((self._G[0] - self._L1, self._G[1]), B, q1),
                'H': to_world((hx - self._L1, hy), B, q1),
                'I': to_world(self._I, B, q1 + q2), 'K': to_world(self._K, B, q1 + q2),
                'J': to_world((jx, jy), B, q1 + q2), 'M': to_world(m_arm, B, q1 + q2)}


# ------------------------------------------------------------------ tables
_TABLE_CACHE: dict[tuple, tuple['_LinkageTable', ...]] = {}


class _LinkageTable:
    r"""Cubic Hermite table of one cylinder's (l, J)(q) on equally spaced knots.

    Knots :math:`q_k = q_{lo} + (k - m) h`, :math:`h = (q_{hi} - q_{lo}) / (N - 1)`, m
    knots of margin below ``q_lo`` and above ``q_hi`` (fewer where the linkage does not
    assemble). On a cell, with :math:`t = (q - q_k)/h`,
    :math:`l = c_0 + t(c_1 + t(c_2 + t c_3))` and :math:`J = b_1 + t(b_2 + t b_3)` its
    exact derivative.
    """

    def __init__(self, exact: LengthArmFn, q_lo: float, q_hi: float, n_points: int,
                 margin_rad: float, index: int) -> None:
        self.q_lo, self.q_hi = q_lo, q_hi
        h = (q_hi - q_lo) / (n_points - 1)
        inside = [exact(q_lo + k * h) for k in range(n_points - 1)] + [exact(q_hi)]
        ls_in = [p[0] for p in inside]
        if not (all(b > a for a, b in zip(ls_in, ls_in[1:])) or
                all(b < a for a, b in zip(ls_in, ls_in[1:]))):
            raise KinematicsError(f'cylinder {index}: length is not monotonic over the joint '
                                  'range')
        self.l_min, self.l_max = min(ls_in[0], ls_in[-1]), max(ls_in[0], ls_in[-1])
        n_margin = int(math.ceil(margin_rad / h))
        below: list[tuple[float, float]] = []
        above: list[tuple[float, float]] = []
        for side, sign in ((below, -1), (above, +1)):
            for k in range(1, n_margin + 1):
                qk = (q_lo - k * h) if sign < 0 else (q_lo + (n_points - 1 + k) * h)
                try:
                    side.append(exact(qk))
                except KinematicsError:     # the linkage stops assembling: extrapolate from here
                    break
        knots = below[::-1] + inside + above
        self._m = len(below)                 # index of the knot at q_lo
        self._h, self._inv_h = h, 1.0 / h
        self._q_first = q_lo - self._m * h
        self.q_first, self.q_last = self._q_first, self._q_first + (len(knots) - 1) * h
        ls = [p[0] for p in knots]
        cells = []
        for k in range(len(knots) - 1):
            (l0, j0), (l1, j1) = knots[k], knots[k + 1]
            m0, m1 = j0 * h, j1 * h
            c2 = 3.0 * (l1 - l0) - 2.0 * m0 - m1
            c3 = 2.0 * (l0 - l1) + m0 + m1
            cells.append((l0, m0, c2, c3, j0, 2.0 * c2 / h, 3.0 * c3 / h))
        self._cells = cells
        self._ls = ls
        # inversion within the joint range only: cells m .. m + n_points - 2
        self._sign = 1.0 if ls_in[-1] > ls_in[0] else -1.0
        self._keys = [self._sign * v for v in ls]
        self._k_lo, self._k_hi = self._m, self._m + n_points - 2
        self.length_and_arm = self._make_evaluator(knots)
        #: q (rad) with l(q) = target (m, within [l_min, l_max]) on the table: the cell by
        #: bisection, then one Newton step on its cubic from the chord (the chord is
        #: within ~h^2 |l''| / (8 |J|) ~ 2e-7 rad of the root, one quadratic step takes
        #: that below 1e-13 rad); and q (rad, clipped to the range) for a stroke y (m,
        #: clipped to [0, y_max])
        self.angle_of_length, self.angle_of_stroke = self._make_inverse()

    def _make_evaluator(self, knots: list[tuple[float, float]]) -> LengthArmFn:
        # A closure over locals: the cheapest call Python offers (no attribute look-ups).
        cells, n = self._cells, len(self._cells)
        q_first, inv_h = self._q_first, self._inv_h
        q_last = q_first + n * self._h
        (l_first, j_first), (l_last, j_last) = knots[0], knots[-1]
        #: the cells and end data as plain numbers (CylinderKinematics.hermite_table)
        self.cells = tuple(cells)
        self.ends = (q_first, inv_h, float(n), l_first, j_first, l_last, j_last, q_last)

        def length_and_arm(q: float) -> tuple[float, float]:
            s = (q - q_first) * inv_h
            if 0.0 <= s < n:
                k = int(s)
                t = s - k
                c0, c1, c2, c3, b1, b2, b3 = cells[k]
                return c0 + t * (c1 + t * (c2 + t * c3)), b1 + t * (b2 + t * b3)
            if s >= n:
                return l_last + j_last * (q - q_last), j_last
            return l_first + j_first * (q - q_first), j_first   # below the table (or NaN)

        return length_and_arm

    def _make_inverse(self) -> tuple[Callable[[float], float], Callable[[float], float]]:
        cells, ls, keys, sign = self._cells, self._ls, self._keys, self._sign
        k_lo, k_hi, q_first, h = self._k_lo, self._k_hi, self._q_first, self._h
        q_lo, q_hi, l_min, span = self.q_lo, self.q_hi, self.l_min, self.l_max - self.l_min
        bisect_right = bisect.bisect_right

        def angle_of_length(target: float) -> float:
            k = bisect_right(keys, sign * target) - 1
            if k < k_lo:
                k = k_lo
            elif k > k_hi:
                k = k_hi
            c0, c1, c2, c3, _, _, _ = cells[k]
            t = (target - c0) / (ls[k + 1] - c0)
            t -= ((c0 + t * (c1 + t * (c2 + t * c3)) - target)
                  / (c1 + t * (2.0 * c2 + 3.0 * t * c3)))
            return q_first + (k + t) * h

        def angle_of_stroke(y: float) -> float:
            # angle_of_length inlined (a call costs as much as the clipping)
            target = l_min + (0.0 if y < 0.0 else (span if y > span else y))
            k = bisect_right(keys, sign * target) - 1
            if k < k_lo:
                k = k_lo
            elif k > k_hi:
                k = k_hi
            c0, c1, c2, c3, _, _, _ = cells[k]
            t = (target - c0) / (ls[k + 1] - c0)
            t -= ((c0 + t * (c1 + t * (c2 + t * c3)) - target)
                  / (c1 + t * (2.0 * c2 + 3.0 * t * c3)))
            q = q_first + (k + t) * h
            return q_lo if q < q_lo else (q_hi if q > q_hi else q)

        return angle_of_length, angle_of_stroke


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
        raise KinematicsError(f'tip ({x:.3f}, {z:.3f}) m is out of reach')
    q2 = -math.acos(cos_q2)
    q1 = math.atan2(cz, cx) - math.atan2(L[1] * math.sin(q2), L[0] + L[1] * math.cos(q2))
    return np.array([q1, q2, phi - q1 - q2])
