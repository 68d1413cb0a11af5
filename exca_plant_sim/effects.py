# SPDX-License-Identifier: Apache-2.0
r"""Plant effects the controller's model leaves out: each switchable, all off by default.

:class:`PlantEffects` is held by :class:`~exca_plant_sim.plant.ExcavatorPlant` beside
:class:`~exca_funnel_control.model.params.PlantDeviation`. The deviation rescales the model's
own parameters; the effects change the *structure* of the plant, so that a closed-loop
study does not run a rescaled copy of the controller's model. With every field at its
default the plant is bit-identical to the plant without effects.

Valve (per valve i, spool at :math:`x_v` V, edges named as in ISO 1219: P supply, T tank,
A cap side, B rod side):

.. math::

    x_e = \begin{cases} x_v - d_{e} & x_v > d_{e} \\ x_v + d_{r} & x_v < -d_{r} \\
          0 & \text{else} \end{cases}

    Q_1 = g\,k_{PA}\,x_e\sqrt{P_s - P_1},\quad Q_2 = r_g\,g\,k_{BT}\,x_e\sqrt{P_2 - P_r}
    \quad (x_e > 0)

    Q_1 = g\,k_{AT}\,x_e\sqrt{P_1 - P_r},\quad Q_2 = r_g\,g\,k_{PB}\,x_e\sqrt{P_s - P_2}
    \quad (x_e < 0)

each edge flow then limited to :math:`|Q| \le Q_{max}` (the valve's rated flow).
:math:`r_g` is ``rod_edge_ratio`` (None: the machine file's), :math:`d_e = d\,s_i (1 +
a_i)`, :math:`d_r = d\,s_i (1 - a_i)` with d the plant's deadband (machine or
``PlantDeviation.deadband_V``), :math:`s_i` = ``deadband_scale``, :math:`a_i` =
``deadband_asymmetry``. The square roots are guarded by
:func:`~exca_funnel_control.model.hydraulics.orifice_root`.

Spool: first order :math:`\tau \dot x_v = u - x_v` (exact under a held command), or
second order :math:`\ddot x_v = \omega_n^2 (u - x_v) - 2\zeta\omega_n \dot x_v` (exact
2x2 transition matrix under a held command); with ``spool_rate_V_per_s`` the spool
speed is limited (a flow-limited pilot stage). ``spool_tau_s`` sets the lag per valve in
seconds (0: the machine's times ``spool_tau_scale``).

Friction, ``friction_law``:

* ``"tanh"``: the model's law (paper Eq. 2) with its Coulomb and Stribeck terms
  (a1, a2) times ``coulomb_scale``;
* ``"lugre"``: the LuGre model (Canudas de Wit, Olsson, Astrom, Lischinsky, "A new model
  for control of systems with friction", IEEE TAC 40(3), 1995):

  .. math::

      \dot z = v - \frac{\sigma_0 |v|}{g(v)} z,\qquad
      g(v) = F_c + (F_s - F_c)\,e^{-(v/v_s)^2},\qquad
      T_f = \sigma_0 z + \sigma_1 e^{-(v/v_s)^2} \dot z + \sigma_2 v

  with :math:`F_c` = ``coulomb_scale`` x the model's a2 (its Coulomb level),
  :math:`F_s = ` ``stiction_ratio`` :math:`F_c` (breakaway), :math:`v_s` =
  ``stribeck_speed_rad_s``, :math:`\sigma_0 = F_c /` ``presliding_rad`` (the bristles
  deflect that far before sliding), :math:`\sigma_1 = \sqrt{\sigma_0 J}` (bristle mode
  damped at zeta 0.5 on the joint's smallest inertia J), :math:`\sigma_2` the model's
  viscous a3. The velocity-dependent :math:`\sigma_1` is the dissipative variant of
  Olsson et al. 1998 ("Friction models and friction compensation", Eur. J. Control 4).
  The bristle state z is updated implicitly (stable for any substep).

Oil, ``air_fraction`` > 0: the effective bulk modulus of oil with entrained air,

.. math::

    \beta(p) = \beta_0\,\frac{1 + r}{1 + r\,\beta_0 / (n\,p)},\qquad
    r = a_0\,(p_0 / p)^{1/n}

(the air-fraction model, e.g. Gholizadeh, Burton & Schoenau, "Fluid bulk modulus: a
literature survey", Int. J. Fluid Power 12(3), 2011, Eq. (22); Merritt 1967, sec. 2.3):
:math:`\beta_0` the air-free value (the machine's beta_e times ``beta_e_scale``),
:math:`a_0` the air volume fraction at :math:`p_0` = 101.325 kPa, n the polytropic
exponent (1 isothermal .. 1.4 adiabatic), p absolute (the plant's pressures are
absolute, floored at ``P_ABS_MIN_PA`` here). ``hose_volume_m3`` adds to both chambers'
dead volumes of each cylinder.

Supply, ``pump_flow_lpm`` > 0: a fixed-displacement pump into a line of
``supply_volume_m3`` with a main relief; the supply pressure is a state,

.. math::

    \dot P_s = \frac{\beta(P_s)}{V_s}\Big(Q_p - \sum_i Q_{P,i} - K_{mr}\,
               \max(P_s - P_{cr}, 0)\Big)

:math:`Q_{P,i}` the flow valve i draws through its P edge (shared between the valves
that move at once), :math:`K_{mr} = Q_p / \Delta P_{ov}` with an override of
``RELIEF_OVERRIDE_PA`` and cracking pressure :math:`P_{cr} = P_{supply} -
\Delta P_{ov}`, so that the idle supply is the machine's p_supply and a demand above
:math:`Q_p` pulls it down. Linearly implicit update, as for the chambers.

Rigid body: ``com_shift_x_m`` / ``com_shift_z_m`` move each link's centre of mass in
its own frame (the plant's own Pinocchio model; the controller's is untouched), the
rotational inertia about the centre of mass kept.

State the model's 15-vector has no room for (the spool speeds, the bristle deflections,
the supply pressure) is held by the plant (``ExcavatorPlant.aux``), reset by
``equilibrium`` and ``reset``.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass
import math
from typing import Any, Mapping

import numpy as np
from numpy.typing import NDArray

from exca_funnel_control.model.hydraulics import orifice_root

FloatArray = NDArray[np.float64]
Vec3 = tuple[float, float, float]

#: atmospheric pressure (Pa), the reference of the air fraction
P_ATM_PA = 101325.0
#: the lowest absolute pressure (Pa) the air law is evaluated at: 1 kPa, about the vapour
#: pressure of mineral oil; below it the law would divide by ~0
P_ABS_MIN_PA = 1.0e3
#: the main relief's override (Pa): full pump flow 0.5 MPa above cracking, a typical
#: direct-acting relief characteristic (e.g. Bosch Rexroth DBD datasheets)
RELIEF_OVERRIDE_PA = 0.5e6
#: damping ratio of the LuGre bristle mode on the joint's smallest inertia
BRISTLE_ZETA = 0.5
LPM = 1.0e-3 / 60.0          # m^3/s per L/min

SPOOL_MODELS = ('first_order', 'second_order')
FRICTION_LAWS = ('tanh', 'lugre')

_ONES: Vec3 = (1.0, 1.0, 1.0)
_ZEROS: Vec3 = (0.0, 0.0, 0.0)


def _vec3(name: str, value: Any) -> Vec3:
    try:
        v = tuple(float(x) for x in value)
    except TypeError as exc:
        raise ValueError(f'{name} = {value!r}: must be 3 numbers (boom, arm, bucket)') from exc
    if len(v) != 3 or not all(math.isfinite(x) for x in v):
        raise ValueError(f'{name} = {value!r}: must be 3 finite numbers (boom, arm, bucket)')
    return v  # type: ignore[return-value]


@dataclass(frozen=True)
class PlantEffects:
    """Structural differences of the plant from the controller's model (module docstring).

    Every default leaves the plant as it was; 0 in a field marked "0: off" switches that
    effect off. Per-valve tuples are boom, arm, bucket.
    """

    # --- valve
    rod_edge_ratio: float | None = None    # rod-side edge ratio r_g; None: the machine file's
    edge_gain_PA: Vec3 = _ONES             # factor on the P->A edge (u > 0, into the cap side)
    edge_gain_BT: Vec3 = _ONES             # factor on the B->T edge (u > 0, out of the rod side)
    edge_gain_AT: Vec3 = _ONES             # factor on the A->T edge (u < 0, out of the cap side)
    edge_gain_PB: Vec3 = _ONES             # factor on the P->B edge (u < 0, into the rod side)
    deadband_scale: Vec3 = _ONES           # factor on the plant's deadband per valve
    deadband_asymmetry: Vec3 = _ZEROS      # a in [-1, 1]: d(1 + a) for u > 0, d(1 - a) for u < 0
    flow_max_lpm: Vec3 = _ZEROS            # L/min: rated flow per edge; 0: off
    # --- spool
    spool_tau_s: Vec3 = _ZEROS             # s: first-order lag per valve; 0: the machine's x scale
    spool_model: str = 'first_order'       # "first_order" or "second_order"
    spool_wn_hz: float = 20.0              # Hz: second-order natural frequency
    spool_zeta: float = 0.7                # second-order damping ratio
    spool_rate_V_per_s: float = 0.0        # V/s: spool speed limit; 0: off
    # --- friction
    friction_law: str = 'tanh'             # "tanh" (the model's) or "lugre"
    coulomb_scale: float = 1.0             # factor on the Coulomb and Stribeck levels
    stiction_ratio: float = 1.5            # LuGre: breakaway / Coulomb level
    stribeck_speed_rad_s: float = 0.02     # LuGre: Stribeck speed v_s
    presliding_rad: float = 1.0e-3         # LuGre: bristle deflection at the Coulomb level
    # --- oil
    air_fraction: float = 0.0              # entrained air volume fraction at 1 atm; 0: off
    polytropic_n: float = 1.4              # polytropic exponent of the air (1 .. 1.4)
    hose_volume_m3: Vec3 = _ZEROS          # m^3: added to both chambers' dead volumes
    # --- supply
    pump_flow_lpm: float = 0.0             # L/min: fixed-displacement pump flow; 0: unlimited
    supply_volume_m3: float = 2.0e-3       # m^3: pump line volume (pump outlet and main hose)
    # --- rigid body
    com_shift_x_m: Vec3 = _ZEROS           # m: CoM shift along each link's x (link frame)
    com_shift_z_m: Vec3 = _ZEROS           # m: CoM shift along each link's z (link frame)

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            if f.type in ('Vec3',) or isinstance(getattr(self, f.name), (list, tuple)):
                object.__setattr__(self, f.name, _vec3(f.name, getattr(self, f.name)))
        if self.rod_edge_ratio is not None:
            r = float(self.rod_edge_ratio)
            _check(0.0 < r <= 1.0, 'rod_edge_ratio', r, 'in (0, 1] or None')
            object.__setattr__(self, 'rod_edge_ratio', r)
        for name in ('edge_gain_PA', 'edge_gain_BT', 'edge_gain_AT', 'edge_gain_PB'):
            _check(all(0.0 < g <= 10.0 for g in getattr(self, name)), name,
                   getattr(self, name), 'in (0, 10] for every valve')
        _check(all(0.0 <= s <= 10.0 for s in self.deadband_scale), 'deadband_scale',
               self.deadband_scale, 'in [0, 10] for every valve')
        _check(all(-1.0 <= a <= 1.0 for a in self.deadband_asymmetry), 'deadband_asymmetry',
               self.deadband_asymmetry, 'in [-1, 1] for every valve')
        for name in ('flow_max_lpm', 'hose_volume_m3'):
            _check(all(v >= 0.0 for v in getattr(self, name)), name, getattr(self, name),
                   '>= 0 for every valve')
        _check(all(t == 0.0 or 1e-4 <= t <= 1.0 for t in self.spool_tau_s), 'spool_tau_s',
               self.spool_tau_s, "0 (the machine's) or in [1e-4, 1] s for every valve")
        _check(self.spool_model in SPOOL_MODELS, 'spool_model', self.spool_model,
               f'one of {SPOOL_MODELS}')
        _check(math.isfinite(self.spool_wn_hz) and 1.0 <= self.spool_wn_hz <= 200.0,
               'spool_wn_hz', self.spool_wn_hz, 'in [1, 200] Hz (the 1 ms substep resolves it)')
        _check(math.isfinite(self.spool_zeta) and 0.05 <= self.spool_zeta <= 5.0, 'spool_zeta',
               self.spool_zeta, 'in [0.05, 5]')
        _check(math.isfinite(self.spool_rate_V_per_s) and self.spool_rate_V_per_s >= 0.0,
               'spool_rate_V_per_s', self.spool_rate_V_per_s, 'finite and >= 0 (0: off)')
        _check(self.friction_law in FRICTION_LAWS, 'friction_law', self.friction_law,
               f'one of {FRICTION_LAWS}')
        _check(math.isfinite(self.coulomb_scale) and 0.0 <= self.coulomb_scale <= 10.0,
               'coulomb_scale', self.coulomb_scale, 'in [0, 10]')
        _check(math.isfinite(self.stiction_ratio) and 1.0 <= self.stiction_ratio <= 5.0,
               'stiction_ratio', self.stiction_ratio, 'in [1, 5]')
        _check(math.isfinite(self.stribeck_speed_rad_s) and self.stribeck_speed_rad_s > 0.0,
               'stribeck_speed_rad_s', self.stribeck_speed_rad_s, 'finite and > 0')
        _check(math.isfinite(self.presliding_rad) and 1e-5 <= self.presliding_rad <= 0.1,
               'presliding_rad', self.presliding_rad, 'in [1e-5, 0.1] rad')
        _check(math.isfinite(self.air_fraction) and 0.0 <= self.air_fraction <= 0.2,
               'air_fraction', self.air_fraction, 'in [0, 0.2]')
        _check(math.isfinite(self.polytropic_n) and 1.0 <= self.polytropic_n <= 1.4,
               'polytropic_n', self.polytropic_n, 'in [1, 1.4]')
        _check(math.isfinite(self.pump_flow_lpm) and self.pump_flow_lpm >= 0.0,
               'pump_flow_lpm', self.pump_flow_lpm, 'finite and >= 0 (0: unlimited)')
        _check(math.isfinite(self.supply_volume_m3) and self.supply_volume_m3 > 0.0,
               'supply_volume_m3', self.supply_volume_m3, 'finite and > 0')
        for name in ('com_shift_x_m', 'com_shift_z_m'):
            _check(all(abs(v) <= 1.0 for v in getattr(self, name)), name, getattr(self, name),
                   'within +-1 m for every link')

    @staticmethod
    def from_dict(data: Mapping[str, Any] | None) -> "PlantEffects":
        data = dict(data or {})
        names = {f.name for f in dataclasses.fields(PlantEffects)}
        unknown = sorted(set(data) - names)
        if unknown:
            raise ValueError(f'plant effects: unknown key(s) {unknown}; known: {sorted(names)}')
        return PlantEffects(**{k: tuple(v) if isinstance(v, list) else v for k, v in data.items()})

    # ---------------------------------------------------------------- which paths
    @property
    def needs_effects_loop(self) -> bool:
        """True if an effect needs :meth:`ExcavatorPlant` 's effects substep loop.

        The others (edge ratio, spool lag, Coulomb scale of the tanh law, hose volume, centres of
        mass) are parameters of the default loop.
        """
        return (any(g != 1.0 for name in ('edge_gain_PA', 'edge_gain_BT', 'edge_gain_AT',
                                          'edge_gain_PB') for g in getattr(self, name))
                or any(a != 0.0 for a in self.deadband_asymmetry)
                or any(s != 1.0 for s in self.deadband_scale)
                or any(q > 0.0 for q in self.flow_max_lpm)
                or self.spool_model != 'first_order' or self.spool_rate_V_per_s > 0.0
                or self.friction_law != 'tanh' or self.air_fraction > 0.0
                or self.pump_flow_lpm > 0.0)

    def changed(self) -> dict[str, Any]:
        """Return the fields that differ from the defaults (for reports)."""
        base = PlantEffects()
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self)
                if getattr(self, f.name) != getattr(base, f.name)}


def _check(ok: bool, name: str, value: Any, rule: str) -> None:
    if not ok:
        raise ValueError(f'{name} = {value!r}: must be {rule}')


# ------------------------------------------------------------------------ laws

def valve_flows_asym(xv: float, p1: float, p2: float, ps: float, pr: float,
                     g_pa: float, g_bt: float, g_at: float, g_pb: float,
                     d_ext: float, d_ret: float, q_max: float
                     ) -> tuple[float, float, float, float, float, float]:
    """Flows of a valve with four edge gains, an asymmetric deadband and a rated flow.

    Parameters
    ----------
    xv
        Spool position (V).
    p1, p2, ps, pr
        Cap, rod, supply and tank pressure (Pa).
    g_pa, g_bt, g_at, g_pb
        Edge flow gains, m^3/(s V Pa^0.5) (the rod-side ones include the edge ratio).
    d_ext, d_ret
        Deadband (V) for positive and negative spool positions.
    q_max
        Rated flow per edge (m^3/s); 0: no limit.

    Returns
    -------
    tuple
        ``(Q1, Q2, dQ1/dP1, dQ2/dP2, Q_P, dQ_P/dPs)``: Q1 into the cap side, Q2 out of
        the rod side (m^3/s, signed as in
        :func:`~exca_funnel_control.model.hydraulics.valve_flows`), their derivatives, the flow
        drawn from the supply through the P edge (>= 0) and its derivative in Ps.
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


def bulk_modulus(p: float, beta0: float, a0: float, n: float) -> float:
    """Return the effective bulk modulus (Pa) at absolute pressure ``p`` (Pa).

    With air fraction ``a0`` at 1 atm and polytropic exponent ``n`` (module docstring); ``beta0``
    for ``a0`` = 0.
    """
    if a0 <= 0.0:
        return beta0
    pa = p if p > P_ABS_MIN_PA else P_ABS_MIN_PA
    r = a0 * (P_ATM_PA / pa) ** (1.0 / n)
    return beta0 * (1.0 + r) / (1.0 + r * beta0 / (n * pa))


def lugre_step(z: float, v: float, h: float, fc: float, fs: float, vs: float,
               sigma0: float, sigma1: float, sigma2: float) -> tuple[float, float]:
    r"""One implicit step of the LuGre bristle state; returns ``(z+, T_f)`` (rad, N m).

    :math:`z^+ = (z + h v) / (1 + h \sigma_0 |v| / g(v))`, the friction torque from
    :math:`z^+` and :math:`\dot z = (z^+ - z)/h` (module docstring). A zero Coulomb level
    leaves the viscous term alone.
    """
    if fc <= 0.0:
        return 0.0, sigma2 * v
    e = math.exp(-(v / vs) ** 2)
    g = fc + (fs - fc) * e
    z_new = (z + h * v) / (1.0 + h * sigma0 * abs(v) / g)
    zdot = (z_new - z) / h
    return z_new, sigma0 * z_new + sigma1 * e * zdot + sigma2 * v


def second_order_transition(wn: float, zeta: float, h: float) -> tuple[float, ...]:
    r"""Return the transition matrix of :math:`\ddot e = -\omega_n^2 e - 2\zeta\omega_n \dot e`.

    Over ``h`` s, row-major ``(a11, a12, a21, a22)``, by scaling and squaring of a 12-term Taylor
    series (exact to rounding for :math:`\omega_n h` < 2).
    """
    A = np.array([[0.0, 1.0], [-wn * wn, -2.0 * zeta * wn]]) * h
    k = max(0, int(math.ceil(math.log2(max(np.abs(A).sum(axis=1).max(), 1e-300)))) + 1)
    As = A / 2.0 ** k
    E, term = np.eye(2), np.eye(2)
    for j in range(1, 13):
        term = term @ As / j
        E = E + term
    for _ in range(k):
        E = E @ E
    return float(E[0, 0]), float(E[0, 1]), float(E[1, 0]), float(E[1, 1])


def spool_step(xv: float, w: float, u: float, h: float, decay: float,
               phi: tuple[float, ...] | None, rate: float) -> tuple[float, float]:
    r"""Return the spool over one substep under the held command ``u`` (V): ``(x_v+, speed+)``.

    First order (``phi`` None): :math:`x_v^+ = u + (x_v - u)\,e^{-h/\tau}` (``decay``);
    second order: the transition ``phi`` on :math:`(x_v - u, \dot x_v)`. With ``rate``
    > 0 the change is limited to ``rate * h`` V (and the speed to ``rate``).
    """
    if phi is None:
        x_new = u + (xv - u) * decay
        w_new = (x_new - xv) / h
    else:
        e = xv - u
        x_new = u + phi[0] * e + phi[1] * w
        w_new = phi[2] * e + phi[3] * w
    if rate > 0.0:
        lim = rate * h
        dx = x_new - xv
        if dx > lim:
            x_new, w_new = xv + lim, min(w_new, rate)
        elif dx < -lim:
            x_new, w_new = xv - lim, max(w_new, -rate)
    return x_new, w_new


def supply_update(ps: float, h: float, q_pump: float, q_draw: float, dq_draw: float,
                  c: float, p_crack: float, k_relief: float) -> float:
    """Take a linearly implicit Euler step of the supply pressure (Pa), main relief exact.

    As :func:`~exca_funnel_control.model.hydraulics.implicit_pressure_update`; ``c`` = beta / V_s,
    ``q_draw`` the summed P-edge flows and ``dq_draw`` their derivative in Ps (>= 0).
    """
    den = 1.0 + h * c * dq_draw
    base = ps * den + h * c * (q_pump - q_draw)
    p_new = base / den
    if p_new > p_crack:
        hck = h * c * k_relief
        p_new = (base + hck * p_crack) / (den + hck)
    return p_new if p_new > 0.0 else 0.0
