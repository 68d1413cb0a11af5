# SPDX-License-Identifier: Apache-2.0
r"""The plant's substep arithmetic as numba-compiled functions of floats and arrays.

One substep of :class:`~exca_plant_sim.plant.ExcavatorPlant` is

1. :func:`hydraulics` (or :func:`hydraulics_effects` with the plant effects): the spool,
   the cylinder kinematics, the valve flows, both chamber pressures (linearly implicit,
   relief and make-up valves exact), the friction and the joint torques ``tau``;
2. the rigid body, by Pinocchio in Python: ABA for the accelerations in free motion, or
   CRBA and the bias torques when a joint is past its limit;
3. :func:`integrate` (symplectic Euler) or :func:`stop_step` (the implicit end-stop
   step).

The scheme, the laws and the order of operations are those of the plant's module
docstring and of :meth:`~exca_plant_sim.plant.ExcavatorPlant._reference_step`; the laws
are written out here as small functions, the ones of
:mod:`exca_funnel_control.model.hydraulics` and :mod:`exca_plant_sim.effects` with the
same operations in the same order, so that the compiled plant gives the numbers of the
plain one. The guarded root is the model's own
(:func:`exca_funnel_control.model.jit.orifice_root`, ``model.hydraulics.orifice_root``
compiled).

Every function is ``numba.njit(cache=True)``
(:func:`exca_funnel_control.model.jit.compiled`): compiled on first use,
the machine code kept in numba's cache: ``NUMBA_CACHE_DIR`` if set, else ``__pycache__``
beside this file where that is writable, else the user's cache folder
(``~/.cache/numba``); the cache is keyed by the source's content, so an edit recompiles. With
``NUMBA_DISABLE_JIT=1`` the same source runs as plain Python: that is the readable
reference the compiled form is tested against (``test/unit/test_plant_kernels.py``).
:func:`warm_up` compiles (or loads) every kernel with the argument types the plant
uses, so that no compilation happens inside a simulation step.

Array layouts (all float64, C-contiguous):

* ``s`` (15,): the plant state (q, v, chamber pressures, spools);
* ``io`` (6, 3): per joint, rows ``IO_U`` command (V), ``IO_DECAY`` spool decay over
  the substep, ``IO_TAU_D`` external torque (N m), ``IO_TAU`` the joint torque out (N m),
  ``IO_LEN``/``IO_ARM`` the cylinder length (m) and moment arm (m/rad), in when the
  kinematics is exact, out when it is tabulated;
* ``gp`` (``N_GP``,): the plant-wide hydraulic data (``G_*`` indices);
* ``jp`` (3, ``N_JP``): per joint (``J_*`` indices);
* ``cells`` (3, n_cells, 7) and ``tab`` (3, ``N_TAB``): the cubic Hermite tables of
  :meth:`~exca_funnel_control.model.kinematics.CylinderKinematics.hermite_table`
  (``T_*`` indices);
* ``ep`` (3, ``N_EP``) and ``eg`` (``N_EG``,): the effects' per-valve and plant-wide
  data (``E_*`` and ``EG_*`` indices); ``aux`` (7,): the effects' state outside ``s``
  (spool speeds, bristle deflections, supply pressure), as ``ExcavatorPlant.aux``.
"""
from __future__ import annotations

import math
import time

import numpy as np

from exca_funnel_control.model.hydraulics import K_MAKEUP, K_RELIEF
from exca_funnel_control.model.jit import compiled, orifice_root

# ------------------------------------------------------------------ layouts
IO_U, IO_DECAY, IO_TAU_D, IO_TAU, IO_LEN, IO_ARM = range(6)
N_IO = 6
G_BETA, G_PS, G_PR, G_PREL, G_CL, G_FLOOR, G_DB, G_RR = range(8)
N_GP = 8
(J_LMIN, J_YMAX, J_V0, J_A1, J_A2, J_G, J_FA1, J_FA2, J_FA3, J_FG1, J_FG2, J_FG3,
 J_QLO, J_QHI) = range(14)
N_JP = 14
T_QFIRST, T_INVH, T_NCELLS, T_LFIRST, T_JFIRST, T_LLAST, T_JLAST, T_QLAST = range(8)
N_TAB = 8
(E_GPA, E_GBT, E_GAT, E_GPB, E_DEXT, E_DRET, E_QMAX, E_FC, E_FS, E_VS, E_SIGMA0,
 E_SIGMA1, E_SIGMA2) = range(13)
N_EP = 13
(EG_AIR, EG_NPOLY, EG_RATE, EG_PHI0, EG_PHI1, EG_PHI2, EG_PHI3, EG_SECOND_ORDER,
 EG_LUGRE, EG_PUMP, EG_VS, EG_PCRACK, EG_KMAIN) = range(13)
N_EG = 13

#: atmospheric pressure and the lowest absolute pressure of the air law (Pa): the values
#: of exca_plant_sim.effects (P_ATM_PA, P_ABS_MIN_PA), where their sources are given
P_ATM_PA = 101325.0
P_ABS_MIN_PA = 1.0e3


# ------------------------------------------------------------------ laws
@compiled
def pressure_update(p: float, h: float, f: float, dfdp: float, c: float, p_tank: float,
                    p_relief: float, floor: float) -> float:
    """Take a linearly implicit Euler step of a chamber pressure.

    Relief and make-up exact, floored (model.hydraulics.implicit_pressure_update).
    """
    den = 1.0 - h * dfdp
    base = p * den + h * f
    p_new = base / den
    if p_new > p_relief:
        hck = h * c * K_RELIEF
        p_new = (base + hck * p_relief) / (den + hck)
    elif p_new < p_tank:
        hck = h * c * K_MAKEUP
        p_new = (base + hck * p_tank) / (den + hck)
    return p_new if p_new > floor else floor


@compiled
def valve_flows(xv: float, p1: float, p2: float, ps: float, pr: float, g: float,
                db: float, rr: float) -> tuple[float, float, float, float]:
    """Return (Q1, Q2, dQ1/dP1, dQ2/dP2) of the model's valve at spool ``xv`` (V).

    With deadband ``db`` (model.hydraulics.effective_opening and valve_flows).
    """
    if not (xv > db or xv < -db):
        return 0.0, 0.0, 0.0, 0.0
    if xv > 0.0:
        gx = g * (xv - db)
        ra, da = orifice_root(ps - p1)
        rb, dbb = orifice_root(p2 - pr)
    else:
        gx = g * (xv + db)
        ra, da = orifice_root(p1 - pr)
        rb, dbb = orifice_root(ps - p2)
    gr = gx * rr
    if xv > 0.0:
        return gx * ra, gr * rb, -gx * da, gr * dbb
    return gx * ra, gr * rb, gx * da, -gr * dbb


@compiled
def friction_torque(v: float, a1: float, a2: float, a3: float, g1: float, g2: float,
                    g3: float) -> float:
    """Joint friction (N m), paper Eq. (2) (model.hydraulics.friction_torque)."""
    return a1 * (math.tanh(g1 * v) - math.tanh(g2 * v)) + a2 * math.tanh(g3 * v) + a3 * v


@compiled
def table_length_and_arm(q: float, cells: np.ndarray, tab: np.ndarray) -> tuple[float, float]:
    """Return the cylinder length (m) and moment arm (m/rad) at ``q`` (rad).

    From one joint's Hermite table (``cells`` (n, 7), ``tab`` (``N_TAB``,)); linear past its ends.
    """
    n = tab[T_NCELLS]
    s = (q - tab[T_QFIRST]) * tab[T_INVH]
    if 0.0 <= s < n:
        k = int(s)
        t = s - k
        c = cells[k]
        return c[0] + t * (c[1] + t * (c[2] + t * c[3])), c[4] + t * (c[5] + t * c[6])
    if s >= n:
        return tab[T_LLAST] + tab[T_JLAST] * (q - tab[T_QLAST]), tab[T_JLAST]
    return tab[T_LFIRST] + tab[T_JFIRST] * (q - tab[T_QFIRST]), tab[T_JFIRST]


@compiled
def chamber_volumes(y: float, ymax: float, v0: float, a1: float,
                    a2: float) -> tuple[float, float]:
    """Cap and rod chamber volumes (m^3) at stroke ``y`` (m, clipped to [0, ymax])."""
    ys = 0.0 if y < 0.0 else (ymax if y > ymax else y)
    return v0 + a1 * ys, v0 + a2 * (ymax - ys)


@compiled
def inside_limits(s: np.ndarray, jp: np.ndarray) -> bool:
    """Return True if every joint angle of ``s`` is within its limits (no end stop acts)."""
    for i in range(3):
        if not (jp[i, J_QLO] <= s[i] <= jp[i, J_QHI]):
            return False
    return True


# ------------------------------------------------------------------ substep
@compiled
def hydraulics(s: np.ndarray, io: np.ndarray, h: float, gp: np.ndarray, jp: np.ndarray,
               cells: np.ndarray, tab: np.ndarray, tabulated: bool) -> bool:
    """Return the spools, chambers and joint torques of one substep of ``h`` s (default plant).

    Updates the spools and pressures of ``s``, writes the joint torques (N m) into
    ``io[IO_TAU]`` (and, ``tabulated``, the kinematics into ``io[IO_LEN]``,
    ``io[IO_ARM]``); returns :func:`inside_limits` of ``s``.
    """
    beta, ps, pr, prel = gp[G_BETA], gp[G_PS], gp[G_PR], gp[G_PREL]
    cl, floor, db, rr = gp[G_CL], gp[G_FLOOR], gp[G_DB], gp[G_RR]
    for i in range(3):
        qi, vi, ui = s[i], s[3 + i], io[IO_U, i]
        xv = ui + (s[12 + i] - ui) * io[IO_DECAY, i]
        s[12 + i] = xv
        if tabulated:
            length, arm = table_length_and_arm(qi, cells[i], tab[i])
            io[IO_LEN, i], io[IO_ARM, i] = length, arm
        else:
            length, arm = io[IO_LEN, i], io[IO_ARM, i]
        a1, a2 = jp[i, J_A1], jp[i, J_A2]
        ydot = arm * vi
        v1, v2 = chamber_volumes(length - jp[i, J_LMIN], jp[i, J_YMAX], jp[i, J_V0], a1, a2)
        p1, p2 = s[6 + 2 * i], s[7 + 2 * i]
        q1, q2, dq1, dq2 = valve_flows(xv, p1, p2, ps, pr, jp[i, J_G], db, rr)
        ql = cl * (p1 - p2)
        c1, c2 = beta / v1, beta / v2
        f1 = c1 * (q1 - a1 * ydot - ql)
        f2 = c2 * (a2 * ydot - q2 + ql)
        # d f / d p = c (dQ/dP - C_L) <= 0
        p1 = pressure_update(p1, h, f1, c1 * (dq1 - cl), c1, pr, prel, floor)
        p2 = pressure_update(p2, h, f2, c2 * (-dq2 - cl), c2, pr, prel, floor)
        s[6 + 2 * i], s[7 + 2 * i] = p1, p2
        tf = friction_torque(vi, jp[i, J_FA1], jp[i, J_FA2], jp[i, J_FA3], jp[i, J_FG1],
                             jp[i, J_FG2], jp[i, J_FG3])
        io[IO_TAU, i] = arm * (a1 * p1 - a2 * p2) - tf - io[IO_TAU_D, i]
    return inside_limits(s, jp)


@compiled
def integrate(s: np.ndarray, a: np.ndarray, h: float) -> None:
    """Symplectic Euler of the mechanics: v += h a (rad/s^2), then q += h v."""
    for i in range(3):
        s[3 + i] = s[3 + i] + h * a[i]
    for i in range(3):
        s[i] = s[i] + h * s[3 + i]


@compiled
def stop_step(s: np.ndarray, m_upper: np.ndarray, b: np.ndarray, io: np.ndarray, h: float,
              jp: np.ndarray, k_stop: float, zeta: float) -> None:
    """Take the implicit step with a joint past its limit (plant module docstring).

    (M + h D + h^2 K) v+ = M v + h (tau - b - K pen), by Gaussian elimination (M symmetric positive
    definite: no pivoting), then q += h v+.

    ``m_upper``: M(q) (kg m^2) as CRBA gives it (upper triangle); ``b``: C(q, v) v +
    G(q) (N m); ``zeta``: the stops' damping ratio.
    """
    M = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            M[i, j] = m_upper[i, j] if j >= i else m_upper[j, i]
    A = M.copy()
    r = np.zeros(3)
    zeta2 = 2.0 * zeta
    for i in range(3):
        qi, vi = s[i], s[3 + i]
        lo, hi = jp[i, J_QLO], jp[i, J_QHI]
        pen = qi - lo if qi < lo else (qi - hi if qi > hi else 0.0)
        k = k_stop if pen != 0.0 else 0.0
        c = zeta2 * math.sqrt(k * M[i, i]) if pen * vi > 0.0 else 0.0
        A[i, i] += h * c + h * h * k
        r[i] = (M[i, 0] * s[3] + M[i, 1] * s[4] + M[i, 2] * s[5]
                + h * (io[IO_TAU, i] - b[i] - k * pen))
    for j in range(3):
        for i in range(j + 1, 3):
            f = A[i, j] / A[j, j]
            for c_ in range(j, 3):
                A[i, c_] -= f * A[j, c_]
            r[i] -= f * r[j]
    v3 = r[2] / A[2, 2]
    v2 = (r[1] - A[1, 2] * v3) / A[1, 1]
    v1 = (r[0] - A[0, 1] * v2 - A[0, 2] * v3) / A[0, 0]
    s[3], s[4], s[5] = v1, v2, v3
    for i in range(3):
        s[i] = s[i] + h * s[3 + i]


# ------------------------------------------------------------------ effects
@compiled
def valve_flows_asym(xv: float, p1: float, p2: float, ps: float, pr: float, g_pa: float,
                     g_bt: float, g_at: float, g_pb: float, d_ext: float, d_ret: float,
                     q_max: float) -> tuple[float, float, float, float, float, float]:
    """Return (Q1, Q2, dQ1/dP1, dQ2/dP2, Q_P, dQ_P/dPs) of a valve with four edge gains.

    The valve has an asymmetric deadband and a rated flow (effects.valve_flows_asym).
    """
    if xv > d_ext:
        xe = xv - d_ext
        ra, da = orifice_root(ps - p1)
        rb, db = orifice_root(p2 - pr)
        q1, dq1, dqs = g_pa * xe * ra, -g_pa * xe * da, g_pa * xe * da
        q2, dq2 = g_bt * xe * rb, g_bt * xe * db
        if q_max > 0.0:
            if q1 > q_max:
                q1, dq1, dqs = q_max, 0.0, 0.0
            if q2 > q_max:
                q2, dq2 = q_max, 0.0
        return q1, q2, dq1, dq2, q1, dqs
    if xv < -d_ret:
        xe = xv + d_ret
        ra, da = orifice_root(p1 - pr)
        rb, db = orifice_root(ps - p2)
        q1, dq1 = g_at * xe * ra, g_at * xe * da
        q2, dq2, dqs = g_pb * xe * rb, -g_pb * xe * db, -g_pb * xe * db
        if q_max > 0.0:
            if q1 < -q_max:
                q1, dq1 = -q_max, 0.0
            if q2 < -q_max:
                q2, dq2, dqs = -q_max, 0.0, 0.0
        return q1, q2, dq1, dq2, -q2, dqs
    return 0.0, 0.0, 0.0, 0.0, 0.0, 0.0


@compiled
def bulk_modulus(p: float, beta0: float, a0: float, n: float) -> float:
    """Effective bulk modulus (Pa) with entrained air (effects.bulk_modulus)."""
    if a0 <= 0.0:
        return beta0
    pa = p if p > P_ABS_MIN_PA else P_ABS_MIN_PA
    r = a0 * (P_ATM_PA / pa) ** (1.0 / n)
    return beta0 * (1.0 + r) / (1.0 + r * beta0 / (n * pa))


@compiled
def lugre_step(z: float, v: float, h: float, fc: float, fs: float, vs: float,
               sigma0: float, sigma1: float, sigma2: float) -> tuple[float, float]:
    """(z+, T_f): one implicit step of the LuGre bristle state (effects.lugre_step)."""
    if fc <= 0.0:
        return 0.0, sigma2 * v
    e = math.exp(-(v / vs) ** 2)
    g = fc + (fs - fc) * e
    z_new = (z + h * v) / (1.0 + h * sigma0 * abs(v) / g)
    zdot = (z_new - z) / h
    return z_new, sigma0 * z_new + sigma1 * e * zdot + sigma2 * v


@compiled
def spool_step(xv: float, w: float, u: float, h: float, decay: float, eg: np.ndarray
               ) -> tuple[float, float]:
    """Return (x_v+, speed+) of the first- or second-order spool.

    Rate-limited if ``eg[EG_RATE]`` > 0 (effects.spool_step; the transition matrix in
    ``eg[EG_PHI0:EG_PHI3 + 1]``).
    """
    if eg[EG_SECOND_ORDER] == 0.0:
        x_new = u + (xv - u) * decay
        w_new = (x_new - xv) / h
    else:
        e = xv - u
        x_new = u + eg[EG_PHI0] * e + eg[EG_PHI1] * w
        w_new = eg[EG_PHI2] * e + eg[EG_PHI3] * w
    rate = eg[EG_RATE]
    if rate > 0.0:
        lim = rate * h
        dx = x_new - xv
        if dx > lim:
            x_new, w_new = xv + lim, min(w_new, rate)
        elif dx < -lim:
            x_new, w_new = xv - lim, max(w_new, -rate)
    return x_new, w_new


@compiled
def supply_update(ps: float, h: float, q_pump: float, q_draw: float, dq_draw: float,
                  c: float, p_crack: float, k_relief: float) -> float:
    """Take a linearly implicit step of the supply pressure (Pa).

    Main relief exact (effects.supply_update).
    """
    den = 1.0 + h * c * dq_draw
    base = ps * den + h * c * (q_pump - q_draw)
    p_new = base / den
    if p_new > p_crack:
        hck = h * c * k_relief
        p_new = (base + hck * p_crack) / (den + hck)
    return p_new if p_new > 0.0 else 0.0


@compiled
def hydraulics_effects(s: np.ndarray, aux: np.ndarray, io: np.ndarray, h: float,
                       gp: np.ndarray, jp: np.ndarray, ep: np.ndarray, eg: np.ndarray,
                       cells: np.ndarray, tab: np.ndarray, tabulated: bool) -> bool:
    """:func:`hydraulics` with the plant effects (effects module docstring).

    Asymmetric edges and deadband, rated flow, second-order or rate-limited spool, LuGre friction,
    air in the oil, pump-limited supply; updates ``s`` and ``aux``.
    """
    beta, pr, prel = gp[G_BETA], gp[G_PR], gp[G_PREL]
    cl, floor = gp[G_CL], gp[G_FLOOR]
    a0, npoly, pump = eg[EG_AIR], eg[EG_NPOLY], eg[EG_PUMP]
    first_order = eg[EG_SECOND_ORDER] == 0.0 and eg[EG_RATE] <= 0.0
    ps = aux[6] if pump > 0.0 else gp[G_PS]
    q_draw = 0.0
    dq_draw = 0.0
    for i in range(3):
        qi, vi, ui = s[i], s[3 + i], io[IO_U, i]
        if first_order:
            xv0 = s[12 + i]
            xv = ui + (xv0 - ui) * io[IO_DECAY, i]
            aux[i] = (xv - xv0) / h
        else:
            xv, aux[i] = spool_step(s[12 + i], aux[i], ui, h, io[IO_DECAY, i], eg)
        s[12 + i] = xv
        if tabulated:
            length, arm = table_length_and_arm(qi, cells[i], tab[i])
            io[IO_LEN, i], io[IO_ARM, i] = length, arm
        else:
            length, arm = io[IO_LEN, i], io[IO_ARM, i]
        a1, a2 = jp[i, J_A1], jp[i, J_A2]
        ydot = arm * vi
        v1, v2 = chamber_volumes(length - jp[i, J_LMIN], jp[i, J_YMAX], jp[i, J_V0], a1, a2)
        p1, p2 = s[6 + 2 * i], s[7 + 2 * i]
        q1, q2, dq1, dq2, qs, dqs = valve_flows_asym(
            xv, p1, p2, ps, pr, ep[i, E_GPA], ep[i, E_GBT], ep[i, E_GAT], ep[i, E_GPB],
            ep[i, E_DEXT], ep[i, E_DRET], ep[i, E_QMAX])
        q_draw += qs
        dq_draw += dqs
        ql = cl * (p1 - p2)
        if a0 > 0.0:
            c1 = bulk_modulus(p1, beta, a0, npoly) / v1
            c2 = bulk_modulus(p2, beta, a0, npoly) / v2
        else:
            c1, c2 = beta / v1, beta / v2
        f1 = c1 * (q1 - a1 * ydot - ql)
        f2 = c2 * (a2 * ydot - q2 + ql)
        p1 = pressure_update(p1, h, f1, c1 * (dq1 - cl), c1, pr, prel, floor)
        p2 = pressure_update(p2, h, f2, c2 * (-dq2 - cl), c2, pr, prel, floor)
        s[6 + 2 * i], s[7 + 2 * i] = p1, p2
        if eg[EG_LUGRE] != 0.0:
            aux[3 + i], tf = lugre_step(aux[3 + i], vi, h, ep[i, E_FC], ep[i, E_FS],
                                        ep[i, E_VS], ep[i, E_SIGMA0], ep[i, E_SIGMA1],
                                        ep[i, E_SIGMA2])
        else:
            tf = friction_torque(vi, jp[i, J_FA1], jp[i, J_FA2], jp[i, J_FA3], jp[i, J_FG1],
                                 jp[i, J_FG2], jp[i, J_FG3])
        io[IO_TAU, i] = arm * (a1 * p1 - a2 * p2) - tf - io[IO_TAU_D, i]
    if pump > 0.0:
        aux[6] = supply_update(ps, h, pump, q_draw, dq_draw,
                               bulk_modulus(ps, beta, a0, npoly) / eg[EG_VS],
                               eg[EG_PCRACK], eg[EG_KMAIN])
    return inside_limits(s, jp)


# ------------------------------------------------------------------ compilation
_WARM: list[float] = []


def warm_up() -> float:
    """Compile (or load from numba's cache) every kernel with the plant's argument types.

    Once per process; returns the seconds the first call took (0 afterwards).
    """
    if _WARM:
        return 0.0
    t0 = time.perf_counter()
    s = np.zeros(15)
    s[6:12] = 1.0e6
    aux = np.zeros(7)
    io = np.zeros((N_IO, 3))
    io[IO_LEN] = 1.0
    io[IO_ARM] = 0.1
    gp = np.ones(N_GP)
    jp = np.ones((3, N_JP))
    jp[:, J_QLO], jp[:, J_QHI] = -1.0, 1.0
    ep = np.ones((3, N_EP))
    eg = np.zeros(N_EG)
    cells = np.zeros((3, 2, 7))
    tab = np.ones((3, N_TAB))
    a = np.zeros(3)
    m = np.eye(3)
    for tabulated in (True, False):
        hydraulics(s, io, 1e-3, gp, jp, cells, tab, tabulated)
        hydraulics_effects(s, aux, io, 1e-3, gp, jp, ep, eg, cells, tab, tabulated)
    integrate(s, a, 1e-3)
    stop_step(s, m, a, io, 1e-3, jp, 1.0, 0.5)
    _WARM.append(time.perf_counter() - t0)
    return _WARM[0]


def first_warm_up_s() -> float | None:
    """Seconds :func:`warm_up` took in this process (None before it ran)."""
    return _WARM[0] if _WARM else None
