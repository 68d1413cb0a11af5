# SPDX-License-Identifier: Apache-2.0
r"""The gain rule: C1's position loop from the machine's lowest hydraulic frequency.

Each cylinder holding its joint is a mass on an oil spring (Merritt 1967, ch. 5; Jelali &
Kroll 2003, sec. 3.6). Seen at the joint, with :math:`m_j = M_{jj}(q)` the joint's own
inertia and :math:`J_j` the moment arm (m/rad),

.. math::

    \omega_{h,j}^2(q) = \frac{\beta_e J_j^2}{M_{jj}(q)}
        \Bigl(\frac{A_1^2}{V_1(q)} + \frac{A_2^2}{V_2(q)}\Bigr)

with the chamber volumes :math:`V_1 = V_{01} + A_1 y`, :math:`V_2 = V_{02} + A_2 (y_{max} - y)`.
A chamber that cavitates carries no stiffness: an extension that the load overruns (the
arm and the bucket falling in under their own weight) draws the cap side down to tank
pressure whenever the valve's meter-in edge cannot feed it, which a symmetric spool on a
3.4:1 cylinder never can (docs/model.md, "gain rule"); its term then drops out and
:math:`\omega_h` falls to about a third.

The rule, for an envelope of machines that the controller must hold on without knowing
which one it is on (:class:`Envelope`):

1. :math:`\omega_{h,min,j}` is the lowest :math:`\omega_{h,j}` over the poses of the work,
   the softest oil (:attr:`Envelope.beta_scale_min`), the heaviest links
   (:attr:`Envelope.mass_scale_max`) and payload (:attr:`Envelope.payload_max_kg`), with
   the cap term dropped on the joints whose load can overrun an extension;
2. the position loop (step 1) is held to a third of it (the usual bound of a
   valve-controlled position loop, Jelali & Kroll 2003, sec. 6.2) and to 1/1.5 of the
   joint's speed loop :math:`\omega_{2,j} = k_{2,j}/\varphi_{2,j}` (a cascade needs its
   outer loop below the inner one), :math:`\omega_{1,j} = \min(\omega_{h,min,j}/3,\;
   \omega_{2,j}/1.5)`, so :math:`k_{1,j} = \omega_{1,j}\varphi_{1,j}` (the loop gain near
   zero error is :math:`k_1/\varphi_1`, :mod:`~exca_funnel_control.control.backstepping`).

3. the speed loop (step 2) is held by the loop's delay. A speed loop around the force loop
   is near an integrator at its crossover :math:`\omega_{2,j} = k_{2,j}/\varphi_{2,j}`, and a
   delay :math:`T_d` costs it :math:`\omega_{2,j} T_d` rad of phase there; each joint may
   spend :data:`SPEED_LOOP_DELAY_PHASE` of it, :math:`\omega_{2,j} = \theta_j / T_d`, with

   .. math::

       T_d = \tfrac{1}{2} T_c + T_b + L_{max} + \tau_{v,max}

   (:func:`loop_delay`): half the control period (its zero-order hold), a bridge's period
   (its sample up to one period old, its command held to its next tick), the longest sensor
   latency and the slowest spool (a first-order lag, or :math:`2\zeta/\omega_n` of a
   second-order spool), all from the :class:`Envelope`.

The phase budgets :math:`\theta_j` and the force loops (k3) are not derived: they were
chosen on the training plants of ``exca_eval campaign --set train`` (docs/campaign.md,
"margin"): the boom, whose speed loop moves the largest inertia through the slowest force
path, takes the least. The force loops are the fixed numbers of
:class:`~exca_funnel_control.control.backstepping.BacksteppingGains`; on the training
plants a third faster or slower both left the funnel more often.
"""
from __future__ import annotations

from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
import math

import numpy as np
from numpy.typing import NDArray

from exca_funnel_control.model.dynamics import RigidBodyModel
from exca_funnel_control.model.kinematics import CylinderKinematics
from exca_funnel_control.model.params import Machine

FloatArray = NDArray[np.float64]

#: the position loop is held to this fraction of the lowest hydraulic frequency
POSITION_LOOP_FRACTION = 1.0 / 3.0
#: ... and to this fraction of its own joint's speed loop
CASCADE_FRACTION = 1.0 / 1.5
#: phase (rad) each joint's speed loop may lose to the loop's delay at its crossover (boom,
#: arm, bucket): 15, 36 and 50 deg, chosen on the training plants (module docstring)
SPEED_LOOP_DELAY_PHASE = (0.26, 0.62, 0.88)


@dataclass(frozen=True)
class Envelope:
    """The machines the gains must hold on (factors on the machine file's values).

    The defaults are the uncommissioned envelope of ``exca_eval campaign`` (docs/campaign.md):
    oil down to 0.6 x the machine file's bulk modulus (entrained air), links 20 % heavier,
    up to 100 kg in the bucket, and a valve whose edges may be symmetric (so the cap side
    cavitates under an overrunning extension).
    """

    beta_scale_min: float = 0.6
    #: links lighter than the machine file by up to this factor (the campaign's masses
    #: +-20 %; used by :func:`static_force_range`, not by the gain rule)
    mass_scale_min: float = 0.8
    mass_scale_max: float = 1.2
    payload_max_kg: float = 100.0
    #: drop the cap term where the load can overrun an extension (False: the machine's
    #: valve is known not to let it cavitate, e.g. a measured 2:1 spool)
    cavitation: bool = True
    #: the controller's period (s): the node's 100 Hz
    control_period_s: float = 0.010
    #: a bridge's period (s): a 100 Hz dSPACE/ROS bridge samples and commands on its own
    #: clock (0: the controller reads and writes the machine directly)
    bridge_period_s: float = 0.010
    #: the longest sensor latency (s): the campaign's 0-20 ms
    latency_max_s: float = 0.020
    #: the slowest spool's lag (s): a second-order spool at 8 Hz and zeta 0.7 (2 zeta /
    #: omega_n = 28 ms), the slowest of the campaign; its first-order spools reach 25 ms
    spool_lag_max_s: float = 0.028
    #: Coulomb friction up to this factor of the machine file's (the campaign's 0.5-2 x)
    coulomb_scale_max: float = 2.0

    def __post_init__(self) -> None:
        for name in ('beta_scale_min', 'mass_scale_min', 'mass_scale_max', 'control_period_s'):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0.0):
                raise ValueError(f'Envelope.{name} = {v!r}: must be finite and > 0')
        for name in ('bridge_period_s', 'latency_max_s', 'spool_lag_max_s', 'coulomb_scale_max'):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0.0):
                raise ValueError(f'Envelope.{name} = {v!r}: must be finite and >= 0')
        if self.mass_scale_min > self.mass_scale_max:
            raise ValueError(f'Envelope.mass_scale_min = {self.mass_scale_min!r}: must be <= '
                             f'mass_scale_max = {self.mass_scale_max!r}')
        if not (math.isfinite(self.payload_max_kg) and self.payload_max_kg >= 0.0):
            raise ValueError(f'Envelope.payload_max_kg = {self.payload_max_kg!r}: must be '
                             'finite and >= 0')


def work_poses(n: int = 201) -> FloatArray:
    """Return joint angles (rad), shape (n, 3), along two leveling passes.

    The work the rule is for; a machine with another task passes its own poses to
    :func:`hydraulic_frequencies`.
    """
    # imported here: leveling imports controllers.base, and so this package's __init__
    from exca_funnel_control.reference.leveling import LevelingPass
    ref = LevelingPass()
    return np.array([ref.sample(t).q for t in np.linspace(0.0, 20.0, n)])


def overrun_joints(machine: Machine, rigid: RigidBodyModel, poses: FloatArray) -> list[bool]:
    """Tell per joint whether gravity can drive the cylinder outwards somewhere on ``poses``.

    A positive gravity torque G_j must be held by a positive cylinder force; the load then
    opposes extension. Where G_j J_j < 0 the weight pulls the rod out: an extension there
    is overrun, and the cap side is the one that is filled.
    """
    kin = CylinderKinematics(machine)
    out = [False, False, False]
    for q in poses:
        g = rigid.gravity(q)
        arms = kin.moment_arms(q)
        for j in range(3):
            out[j] = out[j] or g[j] * arms[j] < 0.0
    return out


@contextmanager
def _payload(rigid: RigidBodyModel, mass_kg: float) -> Iterator[RigidBodyModel]:
    """Give ``rigid`` a payload of ``mass_kg`` (kg, at the default point) inside the block.

    The mass it had is put back afterwards, also when the block raises.
    """
    before = rigid.payload_kg
    rigid.set_payload(mass_kg)
    try:
        yield rigid
    finally:
        rigid.set_payload(before)


def hydraulic_frequencies(machine: Machine, rigid: RigidBodyModel, poses: FloatArray,
                          envelope: Envelope = Envelope()) -> FloatArray:
    r"""Return the lowest :math:`\omega_h` (rad/s) of each joint over ``poses`` and the envelope.

    ``rigid`` is the controller's model; its payload is set to the envelope's for the
    computation and put back afterwards (:func:`_payload`).
    """
    kin = CylinderKinematics(machine)
    A1 = np.asarray(machine.cylinders.area_cap_m2)
    A2 = np.asarray(machine.cylinders.area_rod_m2)
    V0 = np.asarray(machine.cylinders.dead_volume_m3)
    beta = machine.hydraulics.beta_e_Pa * envelope.beta_scale_min
    cap_lost = (overrun_joints(machine, rigid, poses) if envelope.cavitation
                else [False, False, False])
    w_min = np.full(3, math.inf)
    with _payload(rigid, envelope.payload_max_kg):
        for q in poses:
            M = rigid.mass_matrix(q) * envelope.mass_scale_max
            arms = kin.moment_arms(q)
            y = kin.strokes(q)
            V1 = V0 + A1 * y
            V2 = V0 + A2 * (kin.stroke_max_m - y)
            stiffness = np.where(cap_lost, 0.0, A1 ** 2 / V1) + A2 ** 2 / V2
            w = np.sqrt(beta * arms ** 2 * stiffness / np.diag(M))
            w_min = np.minimum(w_min, w)
    return w_min


def static_force_range(machine: Machine, rigid: RigidBodyModel, q: Sequence[float],
                       envelope: Envelope = Envelope()) -> tuple[FloatArray, FloatArray]:
    """Return the least and the largest cylinder force (kN) that holds the arm at rest at ``q``.

    Over the machines of ``envelope``: the links' weight from :attr:`Envelope.mass_scale_min`
    to :attr:`~Envelope.mass_scale_max` times the machine file's, up to
    :attr:`~Envelope.payload_max_kg` in the bucket, and static friction, which holds up to
    :attr:`~Envelope.coulomb_scale_max` times the file's Stribeck peak (a1 + a2) either way.
    ``rigid`` is the controller's model (its payload is set for the computation and put
    back afterwards, :func:`_payload`). A measured force outside the range is not a load of the
    envelope: the bucket resting on the ground, a trapped pressure, a bad transducer.
    """
    q = np.asarray(q, dtype=float)
    arms = CylinderKinematics(machine).moment_arms(q) * 1.0e3      # N m per kN
    g_links = rigid.gravity(q)
    with _payload(rigid, envelope.payload_max_kg):
        g_payload = rigid.gravity(q) - g_links
    f = machine.friction
    stick = envelope.coulomb_scale_max * (np.asarray(f.a1_Nm) + np.asarray(f.a2_Nm))
    ends = np.stack([envelope.mass_scale_min * g_links,
                     envelope.mass_scale_max * g_links + g_payload])
    lo, hi = (ends.min(axis=0) - stick) / arms, (ends.max(axis=0) + stick) / arms
    return np.minimum(lo, hi), np.maximum(lo, hi)


def loop_delay(envelope: Envelope = Envelope()) -> float:
    """Return the loop's delay :math:`T_d` (s) of the module docstring's step 3."""
    return (0.5 * envelope.control_period_s + envelope.bridge_period_s
            + envelope.latency_max_s + envelope.spool_lag_max_s)


def speed_loop_gains(phi_2: tuple[float, ...], envelope: Envelope = Envelope()
                     ) -> tuple[float, float, float]:
    r"""k2 (rad/s^2) of C1/C2 by step 3 of the rule, rounded to 0.01 rad/s^2.

    ``phi_2``: the final width of the e2 funnel (rad/s), per joint (the loop gain near zero
    error is :math:`k_2/\varphi_2`).
    """
    t_d = loop_delay(envelope)
    return tuple(round(SPEED_LOOP_DELAY_PHASE[j] / t_d * phi_2[j], 2)
                 for j in range(3))  # type: ignore[return-value]


def position_loop_gains(machine: Machine, rigid: RigidBodyModel, phi_1: tuple[float, ...],
                        speed_loop_1_s: tuple[float, ...], envelope: Envelope = Envelope(),
                        poses: FloatArray | None = None) -> tuple[float, float, float]:
    """k1 (rad/s) of C1/C2 by the rule of the module docstring, rounded to 0.01 rad/s.

    ``phi_1``: the final width of the e1 funnel (rad), per joint; ``speed_loop_1_s``: the
    speed loop's gain k2/phi2 (1/s), per joint.
    """
    w = hydraulic_frequencies(machine, rigid, work_poses() if poses is None else poses,
                              envelope)
    return tuple(round(min(float(w[j]) * POSITION_LOOP_FRACTION,
                           speed_loop_1_s[j] * CASCADE_FRACTION) * phi_1[j], 2)
                 for j in range(3))  # type: ignore[return-value]
