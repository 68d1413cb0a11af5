# SPDX-License-Identifier: Apache-2.0
r"""Valve, chamber and friction laws of the hydraulic drive (paper Eqs. 2, 7-9).

Per cylinder i (1 = cap side, 2 = rod side), with the spool at ``x_v`` (V):

.. math::

    V_1 = V_{01} + A_1 y, \qquad V_2 = V_{02} + A_2 (y_{max} - y)

    \dot P_1 = \frac{\beta_e}{V_1}\,(Q_1 - A_1 \dot y - Q_L),\qquad
    \dot P_2 = \frac{\beta_e}{V_2}\,(A_2 \dot y - Q_2 + Q_L)

    Q_1 = g\,x_v\,R_1,\quad Q_2 = r_g\,g\,x_v\,R_2,\quad Q_L = C_L (P_1 - P_2)

    R_1 = s(x_v)\sqrt{P_s - P_1} + s(-x_v)\sqrt{P_1 - P_r},\qquad
    R_2 = s(x_v)\sqrt{P_2 - P_r} + s(-x_v)\sqrt{P_s - P_2}

:math:`r_g` is the rod-side edge ratio of the spool (1 for the paper's symmetric valve,
0.5 for the 2:1 spool used for differential cylinders, docs/model.md). The paper writes
:math:`V_2 = V_{02} - A_2 y` with V02 the rod-side volume at y = 0;
here V02 is the dead volume at full stroke, the same thing with an explicit origin.
Every square root is guarded (:func:`orifice_root`): a pressure drop below zero gives
no flow through that edge (the check valve of the valve section), and a small linear
zone below ``DP_LINEAR_PA`` keeps the flow's pressure derivative bounded (the laminar
regime of a real orifice near zero drop). A pressure never becomes NaN.

Port relief valves (to tank above ``p_relief``) and anti-cavitation valves (from tank
below ``p_tank``) are linear conductances ``K_RELIEF`` and ``K_MAKEUP``.
"""
from __future__ import annotations

import math

#: pressure drop (Pa) below which an orifice is laminar (linear in the drop)
DP_LINEAR_PA = 2.0e5
_SQRT_DP_LINEAR = math.sqrt(DP_LINEAR_PA)
#: relief and anti-cavitation conductance, m^3/(s Pa): 300 L/min per MPa of override (a
#: pilot-operated port relief is that flat)
K_RELIEF = 5.0e-9
#: anti-cavitation (make-up) check valve conductance, m^3/(s Pa): 3000 L/min per MPa below
#: tank pressure, i.e. 150 L/min at 0.05 MPa (a make-up check valve is sized for the
#: full pump flow at a small opening pressure, so a slammed valve does not cavitate)
K_MAKEUP = 5.0e-8


def orifice_root(dp: float) -> tuple[float, float]:
    r"""Guarded :math:`\sqrt{\Delta p}` and its derivative with respect to :math:`\Delta p`.

    Returns ``(r, dr_ddp)``: 0 for a negative drop, linear below ``DP_LINEAR_PA``,
    the square root above. Continuous, never NaN, with a bounded slope.
    """
    if dp <= 0.0 or not math.isfinite(dp):
        return 0.0, 0.0
    if dp < DP_LINEAR_PA:
        return dp / _SQRT_DP_LINEAR, 1.0 / _SQRT_DP_LINEAR
    r = math.sqrt(dp)
    return r, 0.5 / r


def effective_opening(x_v: float, deadband: float) -> float:
    """Spool opening (V) past the overlap: zero inside the deadband, same gain outside."""
    if x_v > deadband:
        return x_v - deadband
    if x_v < -deadband:
        return x_v + deadband
    return 0.0


def deadband_inverse(v: float, deadband: float, width: float) -> float:
    """Command (V) for a wanted opening ``v`` past a ``deadband``: v + d tanh(v / width).

    The smooth inverse of :func:`effective_opening`: exact for |v| >> ``width``, and
    continuous through zero, so an error in the deadband does not turn into a switching
    command. Inside about ``width`` it still leaves part of the overlap closed; the
    width is set by how well the deadband is known (BacksteppingGains.deadband_smoothing_V).
    """
    return v + deadband * math.tanh(v / width)


def valve_flows(x_v: float, p1: float, p2: float, p_s: float, p_r: float,
                g: float, rod_ratio: float = 1.0) -> tuple[float, float, float, float]:
    """Valve flows Q1 (into the cap side) and Q2 (out of the rod side), m^3/s.

    Returns ``(Q1, Q2, dQ1_dP1, dQ2_dP2)``. ``x_v`` is the effective opening in V,
    ``g`` the flow gain of the cap-side edges in m^3/(s V Pa^0.5); the rod-side edges
    pass ``rod_ratio`` times as much (0.5 for a 2:1 spool).
    """
    gr = g * rod_ratio
    if x_v >= 0.0:
        r1, d1 = orifice_root(p_s - p1)
        r2, d2 = orifice_root(p2 - p_r)
        return g * x_v * r1, gr * x_v * r2, -g * x_v * d1, gr * x_v * d2
    r1, d1 = orifice_root(p1 - p_r)
    r2, d2 = orifice_root(p_s - p2)
    return g * x_v * r1, gr * x_v * r2, g * x_v * d1, -gr * x_v * d2


def valve_coefficients(sign_u: float, p1: float, p2: float, p_s: float,
                       p_r: float) -> tuple[float, float]:
    """R1, R2 of the paper (Eq. 9) for a command of sign ``sign_u``, in Pa^0.5."""
    if sign_u >= 0.0:
        return orifice_root(p_s - p1)[0], orifice_root(p2 - p_r)[0]
    return orifice_root(p1 - p_r)[0], orifice_root(p_s - p2)[0]


def relief_flow(p: float, p_tank: float, p_relief: float) -> tuple[float, float]:
    """Return the net flow (m^3/s) into a chamber through its relief and anti-cavitation valves.

    And its derivative with respect to the chamber pressure.
    """
    if p > p_relief:
        return -K_RELIEF * (p - p_relief), -K_RELIEF
    if p < p_tank:
        return K_MAKEUP * (p_tank - p), -K_MAKEUP
    return 0.0, 0.0


def implicit_pressure_update(p: float, h: float, f: float, dfdp: float, c: float,
                             p_tank: float, p_relief: float) -> float:
    r"""One linearly implicit Euler step of a chamber pressure, relief valves exact.

    Solves :math:`P^+ = P + h\,[f + f_P (P^+ - P) + c\,Q_r(P^+)]` where ``f`` is the
    chamber's pressure rate without the relief and anti-cavitation flows, ``dfdp`` its
    derivative (<= 0) and :math:`Q_r` the piecewise-linear flow of :func:`relief_flow`
    (``c`` = beta_e / V). Each piece is linear, so the region is found and solved in
    closed form: the valve acts in the substep in which it opens, not one later.
    """
    base = p * (1.0 - h * dfdp) + h * f
    den = 1.0 - h * dfdp
    p_new = base / den
    if p_new > p_relief:
        hck = h * c * K_RELIEF
        p_new = (base + hck * p_relief) / (den + hck)
    elif p_new < p_tank:
        hck = h * c * K_MAKEUP
        p_new = (base + hck * p_tank) / (den + hck)
    return p_new


def friction_torque(v: float, a1: float, a2: float, a3: float, g1: float, g2: float,
                    g3: float) -> float:
    """Joint friction (N m) at joint speed ``v`` (rad/s), paper Eq. (2)."""
    return a1 * (math.tanh(g1 * v) - math.tanh(g2 * v)) + a2 * math.tanh(g3 * v) + a3 * v
