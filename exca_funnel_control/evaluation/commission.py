# SPDX-License-Identifier: Apache-2.0
r"""Commissioning that measures the machine: deadband, valve flow gains, spool lag, oil.

``exca_eval commission`` runs this test on a machine (over DDS: :mod:`.identify`) or on
the simulated plant, and writes a machine file (the format of config/excavator.yaml) and a
JSON report. It is a state machine fed with samples, like :mod:`.deadband_id`:
:meth:`Commissioning.step` takes the sample time ``t`` (s), the joint angles ``q`` (rad)
and the six chamber pressures ``p`` (Pa) and returns the valve command (V) to hold until
the next sample. No clock reads.

**1. Deadband** (:class:`~.deadband_id.DeadbandRamp`): the ramp test, unchanged. Its
per-valve estimate :math:`\hat d_j` places the steps of part 2.

**2. Steps**, one joint at a time, the other valves at 0 V. For each opening ``level``
(V past :math:`\hat d_j`) and each direction :math:`s = \pm 1`: ``rest_s`` at 0 V, a
constant command :math:`u = s(\hat d_j + \text{level})` until the joint has moved
``step_travel_rad`` or for ``step_max_s``, then 0 V for ``ring_s``. The direction that
comes first is the one back towards the joint's start, so the joint stays near it.

*Flow gain.* The strokes :math:`y` come from the angles through the machine file's
linkages (:class:`~.kinematics.CylinderKinematics`). The volume the valve has passed into
the cap side since the step, with the chamber's compression, is

.. math:: \mathcal V_1(t) = A_1\,(y - y_0) + \frac{V_1(y)}{\beta}\,(P_1 - P_{1,0})
          = \int_{t_0}^{t} g\,x(s)\,R_1(s)\,ds

(paper Eqs. 7-9; :math:`x` the opening past the deadband, :math:`R_1 = \sqrt{P_s - P_1}`
extending, :math:`\sqrt{P_1 - P_r}` retracting), and on the rod side
:math:`\mathcal V_2 = A_2 (y - y_0) - V_2/\beta\,(P_2 - P_{2,0})` against
:math:`R_2`. Once the spool has settled, :math:`x = |u| - d` is constant, so over the
step's late window :math:`\mathcal V = c\,W(t) + b` with :math:`W = \int R\,ds` (from
the measured pressures): the slope is :math:`c = g\,(|u| - d)`. It holds while the
joint still rings (the compression term carries what the stroke does not), so the
step need not reach a steady speed. Two openings give :math:`g` and the direction's
deadband :math:`d` from the line :math:`c(|u|) = g(|u| - d)`; one opening gives
:math:`g = c / (|u| - \hat d_j)`. The cap edges give ``valve_gain`` per direction, the
rod edges over the cap edges ``rod_edge_ratio``. :math:`P_s`, :math:`P_r` are the
machine file's (no supply pressure is on the contract's topics). An edge whose chamber
came within ``CAVITATION_MARGIN_PA`` of tank pressure in the window (its make-up valve
may feed it) or whose drop fell below ``DP_MIN_PA`` is left out. The cross-piston leak
:math:`C_L` is fitted from the creep at 0 V before each step (median per joint) and its
flow added back; the volume is taken from its level over the rest.

*Spool lag.* The same line crosses :math:`\mathcal V = 0` at the lag :math:`T` of the
valve's flow behind the command. For a first-order spool :math:`\tau` under a step
:math:`u` with a deadband :math:`d`, the area between :math:`|u| - d` and the opening is
:math:`(|u| - d)\,\tau\,(1 - \ln(1 - d/|u|))`, so

.. math:: \hat\tau = \frac{T - T_{io}}{1 - \ln(1 - d/|u|)}

with :math:`T_{io}` the command's delay in the bridge (``io_delay_s``; plant_sim applies
a command from its next sample, one period). Per joint the steps' estimates (two edges,
two openings, two directions) are averaged with weights of the flow squared times the
window (the error goes as the stroke noise over the flow). :math:`T` comes from a line
fit over many samples, so it is not bound to the sample period: its error is the stroke
noise as a volume over the flow (5-25 ms a sample at these openings, averaged over the
window's 100-300 samples at 200 Hz; 1.4x worse at 100 Hz, which halves the samples). The
method reads the flow, not the motion, so the joint's inertia and the oil's spring add
no lag to it.

*Oil.* After each step and pulse the valve is closed (the command is 0 V, the spool
inside its overlap after a few :math:`\tau`) and the joint rings on the oil columns. A
damped sinusoid fitted to the ringing force :math:`F = A_1 P_1 - A_2 P_2`
(:func:`fit_ringing`) gives the hydraulic natural frequency :math:`\omega_h` and the
damping :math:`\zeta` at that pose. The chambers are sealed, so
:math:`dF = -K_h\,dy` with :math:`K_h = \beta (A_1^2/V_1 + A_2^2/V_2)`: the regression of
the stroke on the force (the regressor's noise, 0.02 MPa a chamber, is small beside its
ringing, so the slope is not attenuated) gives :math:`\hat\beta` without the joint's mass.
The pulses ring the joints hardest; an estimate is used when its relative standard deviation
is below ``BETA_REL_SD_MAX`` (the bucket's ringing moves its stroke by less than the sensor's
noise), and ``beta_e_Pa`` is the inverse-variance weighted mean over the joints. The
frequency with the URDF's mass, :math:`\omega_h^2 m_{eff} / (A_1^2/V_1 + A_2^2/V_2)`,
:math:`m_{eff} = M_{jj}(q) / r_j(q)^2`, is reported beside it but not used: a joint's
mode is coupled to the others (the arm's to the softer boom), which the locked-joint
mass does not see.

A step with a gap between samples longer than ``max_gap_s`` (a stalled bridge or
process) is left out of the fits and run again (the other way first when the joint has
no room for it); one with a shorter gap near its start gives no lag (its command may have
gone out late).

Safety (as the ramp test): the voltage never exceeds ``u_limit_V``; a joint that leaves
its position at the start of its step tests by more than ``travel_limit_rad`` (any joint)
stops everything with 0 V; so does a non-finite or malformed sample, time going back, and
:meth:`Commissioning.abort` (the caller's: e-stop, stale input, another commander).
After the end or an abort the command is 0 V for good.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
import math
from typing import Any, Sequence

import numpy as np
from numpy.typing import NDArray

from exca_funnel_control.evaluation.deadband_id import (
    checked_joints,
    DeadbandRamp,
    RampSettings,
    time_went_back,
    travel_exceeded,
)
from exca_funnel_control.model.hydraulics import orifice_root
from exca_funnel_control.model.kinematics import CylinderKinematics
from exca_funnel_control.model.params import Machine
from exca_funnel_control.model.types import gain_field, validate_fields
from exca_funnel_control.safety.monitor import DIRECTION, VALVE_NAMES

FloatArray = NDArray[np.float64]

#: a ringing's stiffness estimate of the bulk modulus is used when its relative standard
#: deviation (from the regression) is below this: 30 %, so that a joint whose ringing
#: barely moves the stroke sensor (the bucket) does not pull the estimate
BETA_REL_SD_MAX = 0.3
#: a chamber within this of tank pressure (Pa) may be fed by its make-up valve: its edge's
#: flow is not the valve's law there (0.5 MPa: 20 sigma of the RPT8200's noise)
CAVITATION_MARGIN_PA = 0.5e6
#: an edge with less pressure drop (Pa) is near the laminar zone of the orifice law
#: (hydraulics.DP_LINEAR_PA = 0.2 MPa), where the square-root law does not hold
DP_MIN_PA = 0.5e6
#: rod edge ratios a direction's estimate must lie in to be written: the spools made for
#: differential cylinders pass 0.5-1 of the cap-side flow on the rod side, with margin
RATIO_RANGE = (0.3, 1.2)
#: the time either side of a step's start in which a sample gap voids its lag (s): the
#: flow starts within about 3 lags of 25 ms
START_WINDOW_S = 0.08
#: the last part of the rest before a step over which the creep at 0 V is fitted (s)
REST_FIT_S = 0.3


@dataclass(frozen=True)
class CommissionSettings:
    """Settings of the step tests (module docstring).

    Why the defaults:

    * ``levels_V`` 0.1 and 0.2 V past the deadband: the boom moves at about 1.5 and 3 deg/s,
      the bucket 4 times faster; two levels separate the gain from the deadband;
    * ``step_travel_rad`` 3 deg, ``step_max_s`` 1.5 s: a window of 0.3-1.3 s after the
      spool has settled, a few hydraulic periods of the boom (about 4 Hz);
    * ``travel_limit_rad`` 8 deg: a step's 3 deg plus its stop and ringing, twice;
    * ``u_limit_V`` 1.0: as the ramp test's (a tenth of the range);
    * ``fit_start_s`` 0.1 s after the step: four spool lags of 25 ms;
    * ``ring_start_s`` 0.05 s after the stop: a 1 V pulse's spool (at most 0.8 V after
      40 ms with a 25 ms lag) is back inside a 0.1 V overlap after 2 lags, and at 1 % of
      its opening after 5 lags of 10 ms without an overlap;
    * ``pulse_V`` 1.0 V for ``pulse_s`` 40 ms: a kick of 0.5 deg or less that rings the
      arm and the bucket (whose stops from a slow step ring within the pressure noise);
    * ``ring_s`` 0.5 s of ringing, ``rest_s`` 0.4 s at 0 V before each step (its last
      0.2 s give the rest pressures);
    * ``io_delay_s`` 0: the command's delay in the bridge, subtracted from the lag
      (one sample period for plant_sim, which applies a command from its next sample);
    * ``max_gap_s`` 80 ms: a gap near the bridge's command watchdog (100 ms for
      plant_sim) may have closed the valve unseen; such a step is run again, at most
      ``retries`` (2) times. A shorter gap only thins the fits, except at the step's
      start, where the command may have gone out late: a step with a gap over 2.5 sample
      periods there (``START_WINDOW_S``) gives no lag.
    """

    levels_V: tuple[float, ...] = (0.1, 0.2)
    u_limit_V: float = gain_field(1.0, 'largest voltage the steps apply', 'V', 0.01, 5.0)
    step_travel_rad: float = gain_field(math.radians(3.0), 'a step ends when its joint has '
                                        'moved this far', 'rad', 1e-3, 0.5)
    step_max_s: float = gain_field(1.5, 'longest step', 's', 0.2, 20.0)
    travel_limit_rad: float = gain_field(math.radians(8.0), "largest departure of any joint "
                                         "from its position at the start of a joint's "
                                         "steps", 'rad', 1e-3, 1.0)
    rest_s: float = gain_field(0.4, '0 V before each step', 's', 0.25, 60.0)
    ring_s: float = gain_field(0.5, '0 V after each step (the ringing)', 's', 0.1, 60.0)
    fit_start_s: float = gain_field(0.1, 'start of the flow fit after the step', 's',
                                    0.0, 5.0)
    ring_start_s: float = gain_field(0.05, 'start of the ringing fit after the stop', 's',
                                     0.0, 5.0)
    io_delay_s: float = gain_field(0.0, 'command delay of the bridge, taken off the lag',
                                   's', 0.0, 0.5)
    pulse_V: float = gain_field(1.0, 'command of the pulses that excite the ringing', 'V',
                                0.01, 5.0)
    pulse_s: float = gain_field(0.04, 'length of a pulse', 's', 0.005, 0.5)
    max_gap_s: float = gain_field(0.08, 'a longer gap between samples spoils the step, '
                                  'which is run again', 's', 0.001, 1.0)
    retries: int = gain_field(2, 'how often one step is run again after a gap', '', 0, 10)
    joints: tuple[int, ...] = (0, 1, 2)
    ramp: RampSettings = field(default_factory=RampSettings)

    def __post_init__(self) -> None:
        object.__setattr__(self, 'joints', checked_joints(self))
        object.__setattr__(self, 'levels_V', tuple(float(v) for v in self.levels_V))
        if not self.levels_V or not all(math.isfinite(v) and 0.01 <= v <= 2.0
                                        for v in self.levels_V) or \
                len(set(self.levels_V)) != len(self.levels_V):
            raise ValueError(f'CommissionSettings.levels_V = {self.levels_V!r}: distinct '
                             'openings in [0.01, 2] V past the deadband')
        if not isinstance(self.ramp, RampSettings):
            raise ValueError(f'CommissionSettings.ramp = {self.ramp!r}: a RampSettings')
        if self.ring_start_s >= self.ring_s:
            raise ValueError(f'CommissionSettings.ring_start_s = {self.ring_start_s!r}: must '
                             f'be < ring_s = {self.ring_s!r}')
        _validate_numbers(self)


def _validate_numbers(obj: Any) -> None:
    """:func:`~.model.types.validate_fields` on the fields that have a range only."""
    numeric = dataclasses.make_dataclass(
        'Fields', [(f.name, Any, f) for f in dataclasses.fields(obj) if 'min' in f.metadata])
    numeric.__name__ = numeric.__qualname__ = type(obj).__name__
    validate_fields(numeric(**{f.name: getattr(obj, f.name) for f in dataclasses.fields(numeric)}))


@dataclass
class StepRecord:
    """Hold one step test's samples.

    The joint, direction, command (V, signed), the times of the step and the stop (s), and the
    samples (t s, q_j rad, stroke m, P1 Pa, P2 Pa) from the rest before it to the end of the
    ringing.
    """

    joint: int
    sign: int
    u_V: float
    level_V: float
    t_rest: float
    kind: str = 'step'                 # "step" (flow, lag, ringing) or "pulse" (ringing)
    gap_s: float = 0.0                 # the longest gap between its samples (s)
    tries: int = 0                     # how often it was run again before
    t_step: float | None = None
    t_stop: float | None = None
    t_end: float | None = None
    q_pose: list[float] = field(default_factory=list)     # all joints at the rest's start
    t: list[float] = field(default_factory=list)
    q: list[float] = field(default_factory=list)
    y: list[float] = field(default_factory=list)
    p1: list[float] = field(default_factory=list)
    p2: list[float] = field(default_factory=list)


class Commissioning:
    """The commissioning test as a state machine fed with samples (module docstring).

    ``deadband_V`` (per valve, boom/arm/bucket) skips the ramp test and uses these.
    """

    def __init__(self, machine: Machine, settings: CommissionSettings | None = None,
                 deadband_V: Sequence[float] | None = None) -> None:
        self.machine = machine
        self.settings = s = settings or CommissionSettings()
        self.kin = CylinderKinematics(machine)
        self.ramp: DeadbandRamp | None = None
        self.deadband_V: list[float] | None = None
        if deadband_V is None:
            self.ramp = DeadbandRamp(dataclasses.replace(s.ramp, joints=s.joints))
        else:
            self.deadband_V = [float(v) for v in deadband_V]
        self.records: list[StepRecord] = []
        self.aborted: str | None = None
        self._joints = list(s.joints)
        self._levels: list[float] = []
        self._signs: list[int] = []
        self._q_start: list[float] | None = None        # all joints, start of the joint's steps
        self._rec: StepRecord | None = None
        self._retry: StepRecord | None = None
        self._retries_left = 0
        self._t_last = -math.inf
        self._u = [0.0, 0.0, 0.0]
        self._lmin = self.kin.l_retracted_m.tolist()

    # ------------------------------------------------------------------ state
    @property
    def done(self) -> bool:
        """True once every step has run or the test stopped (the command is 0 V)."""
        return self.aborted is not None or (
            self.deadband_V is not None and not self._joints and not self._levels
            and self._rec is None and self._retry is None)

    @property
    def phase(self) -> str:
        """Deadband (the ramp test), rest, step, ring, done or aborted."""
        if self.aborted is not None:
            return 'aborted'
        if self.done:
            return 'done'
        if self.deadband_V is None:
            return 'deadband'
        r = self._rec
        if r is None or r.t_step is None:
            return 'rest'
        return 'step' if r.t_stop is None else 'ring'

    @property
    def current(self) -> tuple[int, int] | None:
        """(joint, sign) under test, None between tests."""
        if self.deadband_V is None and self.ramp is not None:
            return self.ramp.current
        return None if self._rec is None else (self._rec.joint, self._rec.sign)

    def abort(self, reason: str) -> None:
        """Stop for good with 0 V (the first reason is kept)."""
        if self.aborted is None:
            self.aborted = reason
        if self.ramp is not None and not self.ramp.done:
            self.ramp.abort(reason)
        self._u = [0.0, 0.0, 0.0]
        self._rec = None
        self._retry = None
        self._joints, self._levels = [], []

    def stroke(self, j: int, q_j: float) -> float:
        """Stroke (m) of cylinder ``j`` at joint angle ``q_j`` (rad)."""
        return self.kin.length_and_arm(j, q_j)[0] - self._lmin[j]

    # ------------------------------------------------------------------ step
    def step(self, t: float, q: Sequence[float], p: Sequence[float] | None) -> list[float]:
        """Feed the joint angles ``q`` (rad) and pressures ``p`` (Pa, 6) sampled at ``t`` (s).

        Returns the command (V).
        """
        if self.done:
            return [0.0, 0.0, 0.0]
        q = [float(v) for v in q]
        pl = [] if p is None else [float(v) for v in p]
        if len(q) != 3 or len(pl) != 6 or not all(map(math.isfinite, q + pl)) or \
                not math.isfinite(t):
            self.abort(f'invalid sample at t = {t!r}: q = {q!r}, p = {p!r}')
            return [0.0, 0.0, 0.0]
        if self.deadband_V is None:
            return self._ramp_step(t, q)
        stop = time_went_back(t, self._t_last)
        if stop is not None:
            self.abort(stop)
            return [0.0, 0.0, 0.0]
        repeated, self._t_last = t == self._t_last, t
        s = self.settings
        if self._rec is None and not self._levels and self._retry is None:
            j = self._joints.pop(0)
            self._q_start = q
            self._levels = [lv for lv in s.levels_V for _ in (0, 1)] + [math.nan, math.nan]
            self._retries_left = s.retries * (len(s.levels_V) + 1)   # per joint, all steps
            self._signs = []
        assert self._q_start is not None
        stop = travel_exceeded(q, self._q_start, s.travel_limit_rad, 'the start of its steps')
        if stop is not None:
            self.abort(stop)
            return [0.0, 0.0, 0.0]
        if repeated:
            return list(self._u)
        if self._rec is None:
            self._rec = self._next_record(t, q)
        r = self._rec
        j = r.joint
        if r.t:
            r.gap_s = max(r.gap_s, t - r.t[-1])
        r.t.append(t)
        r.q.append(q[j])
        r.y.append(self.stroke(j, q[j]))
        r.p1.append(pl[2 * j])
        r.p2.append(pl[2 * j + 1])
        self._u = [0.0, 0.0, 0.0]
        if r.t_step is None:                                   # rest
            if t - r.t_rest >= s.rest_s:
                r.t_step = t
                self._u[j] = r.u_V
        elif r.t_stop is None:                                 # step
            i0 = r.t.index(r.t_step)
            if abs(q[j] - r.q[i0]) >= s.step_travel_rad or t - r.t_step >= (
                    s.pulse_s if r.kind == 'pulse' else s.step_max_s):
                r.t_stop = t
            else:
                self._u[j] = r.u_V
        elif t - r.t_stop >= s.ring_s:                         # ring, then the next
            r.t_end = t
            self.records.append(r)
            self._rec = None
            if r.gap_s > s.max_gap_s and r.tries < s.retries and self._retries_left > 0 \
                    and self._retry is None:
                self._retry = r
                self._retries_left -= 1
        return list(self._u)

    def _ramp_step(self, t: float, q: list[float]) -> list[float]:
        assert self.ramp is not None
        u = self.ramp.step(t, q)
        if self.ramp.aborted is not None:
            self.abort(f'deadband ramp: {self.ramp.aborted}')
            return [0.0, 0.0, 0.0]
        if self.ramp.done:
            est = self.ramp.estimates()
            found = {j: est[VALVE_NAMES[j]]['deadband_estimate_V'] for j in self.settings.joints}
            missing = [VALVE_NAMES[j] for j, v in found.items() if v is None]
            if missing:
                self.abort('deadband ramp: no breakaway below the limit on '
                           + ', '.join(missing))
                return [0.0, 0.0, 0.0]
            self.deadband_V = [float(found.get(j) or 0.0) for j in range(3)]
            self._t_last = t
        return u

    def _next_record(self, t: float, q: list[float]) -> StepRecord:
        """Return the next step: its level, and the direction back towards the joint's start.

        Or the last one again, after a gap.
        """
        assert self._q_start is not None and self.deadband_V is not None
        if self._retry is not None:
            old = self._retry
            j = old.joint
            ahead = (q[j] - self._q_start[j]) * DIRECTION[j] * old.sign
            s = self.settings
            if ahead + 2.0 * s.step_travel_rad > s.travel_limit_rad:
                # the same step again would run the joint out of its room: the other
                # way first (a measurement like any other), then the retry
                return StepRecord(joint=j, sign=-old.sign, u_V=-old.u_V, level_V=old.level_V,
                                  t_rest=t, q_pose=list(q), kind=old.kind)
            self._retry = None
            return StepRecord(joint=j, sign=old.sign, u_V=old.u_V, level_V=old.level_V,
                              t_rest=t, q_pose=list(q), kind=old.kind, tries=old.tries + 1)
        j = len(self.settings.joints) - len(self._joints) - 1
        j = self.settings.joints[j]
        level = self._levels.pop(0)
        if self._signs and len(self._signs) % 2 == 1:      # the second of a level: the other way
            sign = -self._signs[-1]
        else:                                               # back towards the start (+ at it)
            ahead = (q[j] - self._q_start[j]) * DIRECTION[j]
            sign = -1 if ahead > 0.0 else 1
        self._signs.append(sign)
        pulse = math.isnan(level)
        u = min(self.settings.pulse_V if pulse else self.deadband_V[j] + level,
                self.settings.u_limit_V)
        return StepRecord(joint=j, sign=sign, u_V=sign * u, level_V=level, t_rest=t,
                          q_pose=list(q), kind='pulse' if pulse else 'step')

    # ------------------------------------------------------------------ analysis
    def estimates(self, rigid: Any = None) -> dict[str, Any]:
        """Every estimate with its scatter, per joint (:func:`analyse`)."""
        return analyse(self.records, self.machine, self.deadband_V or [0.0, 0.0, 0.0],
                       self.settings, rigid,
                       self.ramp.estimates() if self.ramp is not None else None)


# ---------------------------------------------------------------------------- analysis
def _volumes(m: Machine, kin: CylinderKinematics, j: int, y: FloatArray
             ) -> tuple[FloatArray, FloatArray]:
    c = m.cylinders
    ymax = float(kin.stroke_max_m[j])
    ys = np.clip(y, 0.0, ymax)
    return (c.dead_volume_m3[j] + c.area_cap_m2[j] * ys,
            c.dead_volume_m3[j] + c.area_rod_m2[j] * (ymax - ys))


def _step_volumes(r: StepRecord, m: Machine, kin: CylinderKinematics, beta_Pa: float
                  ) -> tuple[FloatArray, ...] | None:
    """Return samples from ``REST_FIT_S`` before the step to its stop.

    t, y, P1, P2, the volumes through the cap and the rod edges without the leak (m^3, the
    direction's sign), the integral of P1 - P2 (Pa s), and the mask of the rest.
    """
    if r.t_step is None or r.t_stop is None or r.kind != 'step':
        return None
    c = m.cylinders
    j, s = r.joint, r.sign
    t, y = np.array(r.t), np.array(r.y)
    p1, p2 = np.array(r.p1), np.array(r.p2)
    use = (t >= r.t_step - REST_FIT_S) & (t <= r.t_stop)
    t, y, p1, p2 = t[use], y[use], p1[use], p2[use]
    rest = t < r.t_step
    if rest.sum() < 5 or (~rest).sum() < 12:
        return None
    v1, v2 = _volumes(m, kin, j, y)
    # the compression volume, integral of V dP / beta (V changes by a few % over a step)
    comp1 = np.concatenate([[0.0], 0.5 * (v1[1:] + v1[:-1]) * np.diff(p1)]).cumsum()
    comp2 = np.concatenate([[0.0], 0.5 * (v2[1:] + v2[:-1]) * np.diff(p2)]).cumsum()
    vol1 = s * (c.area_cap_m2[j] * (y - y[0]) + comp1 / beta_Pa)
    vol2 = s * (c.area_rod_m2[j] * (y - y[0]) - comp2 / beta_Pa)
    dp = p1 - p2
    idp = np.concatenate([[0.0], 0.5 * (dp[1:] + dp[:-1]) * np.diff(t)]).cumsum()
    return t, y, p1, p2, vol1, vol2, idp, rest


def rest_leak(r: StepRecord, m: Machine, kin: CylinderKinematics, beta_Pa: float
              ) -> float | None:
    """Return the cross-piston leak coefficient C_L (m^3/(s Pa)) from the creep before a step.

    At 0 V both edges are closed, so A1 y' + V1 P1'/beta = A2 y' - V2 P2'/beta = -C_L (P1 - P2).
    None without a rest or with less than 0.5 MPa across the piston.
    """
    out = _step_volumes(r, m, kin, beta_Pa)
    if out is None:
        return None
    t, _, p1, p2, vol1, vol2, _, rest = out
    dp = float(np.mean(p1[rest] - p2[rest]))
    if abs(dp) < 0.5e6:
        return None
    rate = 0.5 * (np.polyfit(t[rest], vol1[rest], 1)[0] + np.polyfit(t[rest], vol2[rest], 1)[0])
    return float(-r.sign * rate / dp)


def analyse_flow(r: StepRecord, m: Machine, kin: CylinderKinematics, beta_Pa: float,
                 fit_start_s: float, leak: float = 0.0) -> dict[str, Any] | None:
    """Return the flow coefficient and lag of both edges of one step (module docstring).

    The flow coefficient is ``c`` = g (|u| - d) (m^3/(s Pa^0.5)), the lag T (s), with the
    cross-piston ``leak`` C_L (m^3/(s Pa)) added back; None if the step's window holds fewer than
    10 samples after ``fit_start_s``.
    """
    vols = _step_volumes(r, m, kin, beta_Pa)
    if vols is None:
        return None
    assert r.t_step is not None and r.t_stop is not None
    h = m.hydraulics
    j, s = r.joint, r.sign
    t_all, y_all, p1_all, p2_all, vol1_all, vol2_all, idp, rest = vols
    # the valve's volume: the chambers' plus what leaked across the piston (Q = A y' +
    # V P'/beta + C_L (P1 - P2) on both sides), from its level over the rest
    vol1_all = vol1_all + s * leak * idp
    vol2_all = vol2_all + s * leak * idp
    vol1_all -= vol1_all[rest].mean()
    vol2_all -= vol2_all[rest].mean()
    k = int(rest.sum())
    ts, ys, p1s, p2s = t_all[k:], y_all[k:], p1_all[k:], p2_all[k:]
    vol1, vol2 = vol1_all[k:], vol2_all[k:]
    if s > 0:
        r1 = [orifice_root(h.p_supply_Pa - p)[0] for p in p1s]
        r2 = [orifice_root(p - h.p_tank_Pa)[0] for p in p2s]
    else:
        r1 = [orifice_root(p - h.p_tank_Pa)[0] for p in p1s]
        r2 = [orifice_root(h.p_supply_Pa - p)[0] for p in p2s]
    out: dict[str, Any] = {'joint': j, 'sign': s, 'u_V': abs(r.u_V),
                           'window_s': float(r.t_stop - r.t_step - fit_start_s)}
    late = ts >= r.t_step + fit_start_s
    if late.sum() < 10:
        return None
    for name, vol, root in (('cap', vol1, np.array(r1)), ('rod', vol2, np.array(r2))):
        w = np.concatenate([[0.0], np.cumsum(0.5 * (root[1:] + root[:-1]) * np.diff(ts))])
        slope, icpt = np.polyfit(w[late], vol[late], 1)
        # where the line reaches V = 0: W(T) = -icpt / slope, W interpolated in time
        w_zero = -icpt / slope if slope > 0.0 else math.nan
        lag = float(np.interp(w_zero, w, ts - r.t_step)) if w_zero >= 0.0 else \
            float(w_zero / max(root[0], 1.0))
        resid = vol[late] - (slope * w[late] + icpt)
        chamber = p1s[late] if name == 'cap' else p2s[late]
        # the edge's law holds while its chamber stays above tank pressure (below it the
        # make-up valve feeds it, unmetered) and its drop is turbulent
        valid = bool(chamber.min() > h.p_tank_Pa + CAVITATION_MARGIN_PA
                     and root[late].min() ** 2 > DP_MIN_PA)
        out[name] = {'c': float(slope), 'lag_s': lag, 'root_mean_Pa05': float(root[late].mean()),
                     'fit_rms_m3': float(np.sqrt(np.mean(resid ** 2))), 'valid': valid,
                     'p_min_Pa': float(chamber.min())}
    speed = np.polyfit(ts[late], ys[late], 1)[0]
    out['speed_m_per_s'] = float(speed)
    # a gap at the step's start may hide a late command: no lag from this step
    near = t_all[(t_all >= r.t_step - START_WINDOW_S) & (t_all <= r.t_step + START_WINDOW_S)]
    period = float(np.median(np.diff(t_all)))
    out['late_start'] = bool(len(near) < 2 or np.diff(near).max() > 2.5 * period)
    return out


def analyse_ring(r: StepRecord, m: Machine, kin: CylinderKinematics, rigid: Any,
                 ring_start_s: float, rate_hz: float) -> dict[str, Any] | None:
    """Return the hydraulic natural frequency, damping and bulk modulus from one step's ringing.

    See the module docstring; None without enough samples.
    """
    if r.t_stop is None:
        return None
    c = m.cylinders
    j = r.joint
    t, y = np.array(r.t), np.array(r.y)
    p1, p2 = np.array(r.p1), np.array(r.p2)
    win = t >= r.t_stop + ring_start_s
    if win.sum() < 20:
        return None
    tw, yw = t[win], y[win]
    a1, a2 = c.area_cap_m2[j], c.area_rod_m2[j]
    f = a1 * p1[win] - a2 * p2[win]
    v1, v2 = _volumes(m, kin, j, np.array([yw.mean()]))
    geo = float(a1 ** 2 / v1[0] + a2 ** 2 / v2[0])            # m^4 / m^3
    # stiffness: y = k0 + b F + k1 t (the leak's slow drift), dy/dF = -1/K_h
    A = np.column_stack([np.ones_like(tw), f - f.mean(), tw - tw.mean()])
    coef, *_ = np.linalg.lstsq(A, yw, rcond=None)
    res = yw - A @ coef
    cov = np.linalg.inv(A.T @ A) * float(res @ res) / max(len(yw) - 3, 1)
    b, sb = float(coef[1]), float(math.sqrt(max(cov[1, 1], 0.0)))
    beta_stiff = -1.0 / (b * geo) if b < 0.0 else math.nan
    fit = fit_ringing(tw - tw[0], f, rate_hz)
    out: dict[str, Any] = {'joint': j, 'sign': r.sign, 'kind': r.kind, 'geometry_m': geo,
                           'beta_stiffness_Pa': beta_stiff,
                           'beta_stiffness_rel_sd': abs(sb / b) if b != 0.0 else math.inf,
                           'q_rad': float(np.mean(np.array(r.q)[win])), **fit}
    return out


def fit_ringing(t: FloatArray, f: FloatArray, rate_hz: float) -> dict[str, Any]:
    r"""Fit :math:`f = e^{-\sigma t}(a\cos\omega_d t + b\sin\omega_d t) + c_0 + c_1 t`.

    :math:`\omega_d` starts at the peak of the zero-padded spectrum, then a grid over
    :math:`\omega_d` and :math:`\sigma` (linear least squares for the rest), refined
    once. Returns ``omega_h_rad_s`` (the undamped :math:`\sqrt{\omega_d^2 + \sigma^2}`),
    ``zeta``, the initial amplitude ``ring_N``, the residual's ``noise_N`` and
    ``resolved``: the amplitude at least 5 residual sigmas, :math:`\omega_h` below 0.4
    of the sample rate (2 pi rad/s per Hz; above it 2.5 samples or fewer a period), at
    least one period in the window and :math:`\zeta` < 0.5.
    """
    t = np.asarray(t, dtype=float)
    f = np.asarray(f, dtype=float)
    w_max = 0.4 * 2.0 * math.pi * rate_hz
    fd = f - np.polyval(np.polyfit(t, f, 1), t)
    n = 8192
    spec = np.abs(np.fft.rfft(fd * np.hanning(len(fd)), n))
    w_grid = 2.0 * math.pi * np.fft.rfftfreq(n, float(np.median(np.diff(t))))
    band = (w_grid > 3.0) & (w_grid < 1.25 * w_max)
    if not band.any():
        return {'resolved': False}
    w0 = float(w_grid[band][np.argmax(spec[band])])

    def residual(w: float, sg: float) -> tuple[float, FloatArray]:
        e = np.exp(-sg * t)
        A = np.column_stack([e * np.cos(w * t), e * np.sin(w * t), np.ones_like(t), t])
        coef, *_ = np.linalg.lstsq(A, f, rcond=None)
        res = f - A @ coef
        return float(res @ res), coef

    best = (math.inf, w0, 0.0)
    for ws, ss in ((np.linspace(0.6, 1.5, 46) * w0, np.linspace(0.0, 0.8, 41) * w0),):
        for w in ws:
            for sg in ss:
                sse = residual(float(w), float(sg))[0]
                if sse < best[0]:
                    best = (sse, float(w), float(sg))
    _, w1, s1 = best
    for w in np.linspace(0.97, 1.03, 13) * w1:
        for sg in np.linspace(max(s1 - 0.02 * w1, 0.0), s1 + 0.02 * w1, 13):
            sse = residual(float(w), float(sg))[0]
            if sse < best[0]:
                best = (sse, float(w), float(sg))
    sse, wd, sg = best
    coef = residual(wd, sg)[1]
    amp = float(math.hypot(coef[0], coef[1]))
    noise = math.sqrt(sse / max(len(t) - 6, 1))
    wn = math.hypot(wd, sg)
    # resolved: 5 noise sigmas, below w_max, a period in the window and zeta < 0.5 (a
    # slower or deader fit is the drift or the friction's stop, not the oil's spring)
    return {'omega_h_rad_s': wn, 'zeta': sg / wn, 'ring_N': amp, 'noise_N': noise,
            'resolved': bool(amp >= 5.0 * noise and wn < w_max and sg / wn < 0.5
                             and wd * float(t[-1] - t[0]) >= 2.0 * math.pi)}


def effective_mass(rigid: Any, kin: CylinderKinematics, j: int, q: Sequence[float]) -> float:
    """Mass (kg) seen at cylinder ``j``'s rod: M_jj(q) / r_j(q)^2 (the other joints held)."""
    M = rigid.mass_matrix(np.asarray(q, dtype=float))
    arm = kin.length_and_arm(j, float(q[j]))[1]
    return float(M[j, j] / arm ** 2)


def _fit_gain(points: list[tuple[float, float]], d_ramp: float) -> tuple[float, float | None]:
    """G and d from c = g (|u| - d) over the openings ``points`` (|u|, c).

    With one opening, g = c / (|u| - d_ramp) and d None.
    """
    if len(points) >= 2 and len({u for u, _ in points}) >= 2:
        u = np.array([p[0] for p in points])
        cc = np.array([p[1] for p in points])
        g, icpt = np.polyfit(u, cc, 1)
        if g > 0.0:
            return float(g), float(-icpt / g)
    u, cval = points[0]
    return float(cval / max(u - d_ramp, 1e-3)), None


def _stat(values: list[float]) -> dict[str, Any]:
    v = [x for x in values if x is not None and math.isfinite(x)]
    if not v:
        return {'value': None, 'sd': None, 'n': 0, 'all': values}
    return {'value': float(np.median(v)), 'sd': float(np.std(v)) if len(v) > 1 else None,
            'n': len(v), 'all': [float(x) for x in values]}


def analyse(records: Sequence[StepRecord], machine: Machine, deadband_V: Sequence[float],
            settings: CommissionSettings, rigid: Any = None,
            ramp_estimates: dict[str, Any] | None = None,
            rate_hz: float | None = None) -> dict[str, Any]:
    """Estimate per joint the flow gains, deadbands, spool lag, ringing and bulk modulus.

    The flow gain per direction and edge, the deadband per direction, the spool lag, the ringing
    (omega_h, zeta) and the bulk modulus, each with its scatter.

    ``rigid``: a :class:`~.dynamics.RigidBodyModel` for the effective mass (default: the
    packaged URDF). ``rate_hz``: the sample rate (default: from the samples).
    """
    if rigid is None:
        from exca_funnel_control.model.dynamics import RigidBodyModel
        rigid = RigidBodyModel()
    kin = CylinderKinematics(machine)
    spoiled = [r for r in records if r.gap_s > settings.max_gap_s]
    records = [r for r in records if r.gap_s <= settings.max_gap_s]
    if rate_hz is None:
        dts = [np.median(np.diff(r.t)) for r in records if len(r.t) > 2]
        rate_hz = 1.0 / float(np.median(dts)) if dts else 200.0
    beta = machine.hydraulics.beta_e_Pa
    out: dict[str, Any] = {'deadband_ramp': ramp_estimates, 'rate_hz': rate_hz, 'joints': {},
                           'spoiled_steps': [{'joint': r.joint, 'u_V': r.u_V, 'kind': r.kind,
                                              'gap_s': r.gap_s} for r in spoiled]}
    rings = [analyse_ring(r, machine, kin, rigid, settings.ring_start_s, rate_hz)
             for r in records]
    # the effective mass at each ringing's pose (the other joints where they were)
    for r, ring in zip(records, rings):
        if ring is not None and 'omega_h_rad_s' in ring:
            q = list(r.q_pose)
            if len(q) == 3:
                q[r.joint] = ring['q_rad']
                m_eff = effective_mass(rigid, kin, r.joint, q)
                ring['m_eff_kg'] = m_eff
                ring['beta_frequency_Pa'] = ring['omega_h_rad_s'] ** 2 * m_eff / \
                    ring['geometry_m']
    # the bulk modulus: per joint, the inverse-variance weighted mean of the stiffness
    # estimates that are resolved (relative sd below BETA_REL_SD_MAX), then over joints
    per_joint: dict[int, tuple[float, float]] = {}
    for j in settings.joints:
        ok = [g for g in rings if g is not None and g['joint'] == j
              and math.isfinite(g['beta_stiffness_Pa'])
              and g['beta_stiffness_rel_sd'] < BETA_REL_SD_MAX]
        if ok:
            w = np.array([1.0 / (g['beta_stiffness_rel_sd'] * g['beta_stiffness_Pa']) ** 2
                          for g in ok])
            vals = np.array([g['beta_stiffness_Pa'] for g in ok])
            per_joint[j] = (float(w @ vals / w.sum()), float(1.0 / math.sqrt(w.sum())))
    if per_joint:
        w = np.array([1.0 / sd ** 2 for _, sd in per_joint.values()])
        vals = np.array([v for v, _ in per_joint.values()])
        beta_used = float(w @ vals / w.sum())
        beta_sd = float(1.0 / math.sqrt(w.sum()))
    else:
        beta_used, beta_sd = beta, None
    leaks: dict[int, float] = {}
    for j in settings.joints:
        found = [v for v in (rest_leak(r, machine, kin, beta_used) for r in records
                             if r.joint == j) if v is not None]
        leaks[j] = max(float(np.median(found)), 0.0) if found else 0.0
    flows = [analyse_flow(r, machine, kin, beta_used, settings.fit_start_s,
                          leaks.get(r.joint, 0.0)) for r in records]
    for j in settings.joints:
        name = VALVE_NAMES[j]
        je: dict[str, Any] = {}
        lags: list[float] = []
        lag_w: list[float] = []
        for sign, dname in ((1, 'extend'), (-1, 'retract')):
            fl = [f for f in flows if f is not None and f['joint'] == j and f['sign'] == sign]
            de: dict[str, Any] = {'steps': fl}
            if not fl:
                je[dname] = de
                continue
            fc = [f for f in fl if f['cap']['valid']]
            fr = [f for f in fl if f['rod']['valid']]
            g_cap, d_cap = _fit_gain([(f['u_V'], f['cap']['c']) for f in fc], deadband_V[j]) \
                if fc else (None, None)
            g_rod, d_rod = _fit_gain([(f['u_V'], f['rod']['c']) for f in fr], deadband_V[j]) \
                if fr else (None, None)
            # an edge with one valid opening takes the direction's deadband from the
            # other edge's two-opening fit, not from the ramp (which over-reads it)
            if fc and d_cap is None and d_rod is not None:
                g_cap, _ = _fit_gain([(f['u_V'], f['cap']['c']) for f in fc], d_rod)
            if fr and d_rod is None and d_cap is not None:
                g_rod, _ = _fit_gain([(f['u_V'], f['rod']['c']) for f in fr], d_cap)
            d_dir = d_cap if d_cap is not None else (d_rod if d_rod is not None
                                                     else deadband_V[j])
            d_dir = min(max(d_dir, 0.0), 0.95 * min(f['u_V'] for f in fl))
            gains_cap = [f['cap']['c'] / max(f['u_V'] - d_dir, 1e-3) for f in fc]
            gains_rod = [f['rod']['c'] / max(f['u_V'] - d_dir, 1e-3) for f in fr]
            for f in fl:
                factor = 1.0 - math.log(1.0 - d_dir / f['u_V'])
                for edge in [e for e in ('cap', 'rod') if f[e]['valid']
                             and not f['late_start']]:
                    f[edge]['tau_s'] = (f[edge]['lag_s'] - settings.io_delay_s) / factor
                    # the lag's error goes as the stroke noise over the flow: weight by
                    # the flow squared and the window's samples
                    flow = f[edge]['c'] * f[edge]['root_mean_Pa05']
                    lags.append(f[edge]['tau_s'])
                    lag_w.append(flow ** 2 * max(f['window_s'], 0.0))
            de.update(valve_gain=g_cap, valve_gain_rod=g_rod,
                      rod_edge_ratio=None if g_cap is None or g_rod is None else g_rod / g_cap,
                      deadband_V=d_dir, deadband_rod_fit_V=d_rod,
                      valve_gain_scatter=float(np.std(gains_cap)) if gains_cap else None,
                      valve_gain_rod_scatter=float(np.std(gains_rod)) if gains_rod else None)
            je[dname] = de
        je['spool_tau_s'] = _stat(lags)
        if lags and sum(lag_w) > 0.0:
            w = np.array(lag_w) / sum(lag_w)
            je['spool_tau_s']['value'] = float(max(w @ np.array(lags), 0.0))
            je['spool_tau_s']['weights'] = w.tolist()
        je['leakage_m3_per_s_Pa'] = leaks[j]
        rj = [g for g in rings if g is not None and g['joint'] == j]
        je['ringing'] = rj
        pulses = [g for g in rj if g.get('resolved') and g['kind'] == 'pulse']
        je['omega_h_rad_s'] = _stat([g['omega_h_rad_s'] for g in pulses])
        je['zeta'] = _stat([g['zeta'] for g in pulses])
        je['beta_frequency_Pa'] = _stat([g.get('beta_frequency_Pa') for g in rj
                                         if g.get('resolved')])
        je['beta_stiffness_Pa'] = {'value': per_joint.get(j, (None, None))[0],
                                   'sd': per_joint.get(j, (None, None))[1],
                                   'all': [g['beta_stiffness_Pa'] for g in rj]}
        out['joints'][name] = je
    out['beta_e_Pa'] = {'value': beta_used if per_joint else None, 'sd': beta_sd,
                        'used_in_flow_Pa': beta_used}
    return out


def commission_offline(settings: CommissionSettings | None = None, deviation: Any = None,
                       seed: int = 0, noise: bool = True, max_s: float = 400.0,
                       machine: Machine | None = None,
                       deadband_V: Sequence[float] | None = None,
                       spec: Any = None) -> Commissioning:
    """Run the commissioning test on the simulated plant, in-process.

    ``spec``: a :class:`~exca_plant_sim.corners.PlantSpec` or the name of a corner plant
    (config/plants/corners.yaml): its deviation, effects, sensors and bridge (commands
    latched on the bridge's ticks); otherwise the plant with ``deviation`` (default the
    evaluation plant's, ``closed_loop.PLANT_DEVIATION``) and the datasheet's sensors at
    200 Hz, the command acting from the sample it answers. ``machine``: the machine file
    the test reads (default the packaged one). The arm starts at rest at the leveling
    pass's start. Returns the finished test.
    """
    from exca_funnel_control.evaluation.closed_loop import make_plant, PLANT_DEVIATION, start_state
    from exca_funnel_control.model.params import load_machine
    from exca_funnel_control.reference.leveling import LevelingPass
    from exca_plant_sim.bridge import bridge_sensor_settings, CommandHold
    from exca_plant_sim.corners import load_plant, PlantSpec
    from exca_plant_sim.sensors import Sensors, SensorSettings

    machine = machine if machine is not None else load_machine()
    if spec is None:
        spec = PlantSpec(name='deviation',
                         deviation=PLANT_DEVIATION if deviation is None else deviation,
                         sensors=SensorSettings(noise=noise))
    elif isinstance(spec, str):
        spec = load_plant(spec)
    plant = make_plant(spec)
    sens = bridge_sensor_settings(spec.sensors, spec.bridge)
    if not noise:
        sens = dataclasses.replace(sens, noise=False)
    sensors = Sensors(plant.kin, sens, np.random.default_rng(seed))
    hold = CommandHold(spec.bridge) if spec.bridge is not None else None
    x = start_state(plant, LevelingPass().q_start)
    test = Commissioning(machine, settings, deadband_V)
    dt = sensors.period_s
    t = 0.0
    while not test.done:
        if t > max_s:
            test.abort(f'not finished after {max_s:g} s')
            break
        m = sensors.sample(t, x)
        got = sensors.delivered(t)
        u = np.array(test.step(got.t, got.q, got.pressures) if got is not None else [0.0] * 3)
        if hold is not None:
            hold.issue(t, u)
            u = hold.held(t)
        del m
        x = plant.step(t, x, u, dt)
        t += dt
    return test


# ---------------------------------------------------------------------------- results
def summary(est: dict[str, Any], machine: Machine) -> dict[str, Any]:
    """Return the values a machine file holds, from :meth:`Commissioning.estimates`.

    The cap-edge ``valve_gain`` (mean over joints and directions), ``rod_edge_ratio`` (mean, at
    most 1), ``deadband_V`` (mean of the directions' fits), ``deadband_valves_V`` (per valve,
    the mean of its directions'; measured only when all three were), ``spool_tau_s``
    (median of the joints' flow-weighted means), ``beta_e_Pa``; each with its scatter (sd over
    what was averaged) and the per-joint, per-direction values beside it. A value that was
    not measured keeps the machine file's (``measured`` False).
    """
    h = machine.hydraulics
    gains, ratios, dbs, taus = [], [], [], []
    valve_dbs: dict[str, list[float]] = {}
    per: dict[str, Any] = {}
    for name, je in est['joints'].items():
        pj: dict[str, Any] = {}
        for dname in ('extend', 'retract'):
            de = je.get(dname, {})
            if 'valve_gain' in de:
                rr = de['rod_edge_ratio']
                # both edges of a spool pass the same opening: a ratio far outside the
                # spools made (2:1 to 1:1) means an edge's law did not hold in the window
                # (a chamber at tank pressure, a supply that sagged): not written
                ok = rr is None or RATIO_RANGE[0] <= rr <= RATIO_RANGE[1]
                if ok:
                    if de['valve_gain'] is not None:
                        gains.append(de['valve_gain'])
                    if rr is not None:
                        ratios.append(rr)
                    dbs.append(de['deadband_V'])
                    valve_dbs.setdefault(name, []).append(de['deadband_V'])
                pj[dname] = {k: de[k] for k in ('valve_gain', 'valve_gain_rod', 'rod_edge_ratio',
                                                'deadband_V')}
                pj[dname]['consistent'] = ok
        pj['spool_tau_s'] = je['spool_tau_s']['value']
        pj['omega_h_rad_s'] = je['omega_h_rad_s']['value']
        pj['zeta'] = je['zeta']['value']
        pj['beta_e_Pa'] = je['beta_stiffness_Pa']['value']
        if je['spool_tau_s']['value'] is not None:
            taus.append(je['spool_tau_s']['value'])
        per[name] = pj

    def entry(values: list[float], default: float, agg: Any = np.mean,
              hi: float = math.inf) -> dict[str, Any]:
        if not values:
            return {'value': default, 'sd': None, 'n': 0, 'measured': False}
        return {'value': float(min(max(agg(values), 0.0), hi)),
                'sd': float(np.std(values)) if len(values) > 1 else None,
                'n': len(values), 'measured': True}

    beta = est['beta_e_Pa']
    names = list(est['joints'])
    per_valve = [float(max(np.mean(valve_dbs[n]), 0.0)) for n in names if n in valve_dbs]
    return {
        # each valve's own (mean of its directions), the one the controllers compensate
        'deadband_valves_V': ({'value': per_valve, 'n': len(per_valve), 'measured': True}
                              if len(names) == 3 and len(per_valve) == 3 else
                              {'value': None, 'n': len(per_valve), 'measured': False}),
        'valve_gain': entry(gains, h.valve_gain),
        'rod_edge_ratio': entry(ratios, h.rod_edge_ratio, hi=1.0),
        'deadband_V': entry(dbs, h.deadband_V),
        'spool_tau_s': entry(taus, h.spool_tau_s, np.median),
        'beta_e_Pa': ({'value': beta['value'], 'sd': beta['sd'], 'n': len(per),
                       'measured': True} if beta['value'] is not None else
                      {'value': h.beta_e_Pa, 'sd': None, 'n': 0, 'measured': False}),
        'per_joint': per,
    }


def commissioned_machine(machine: Machine, summ: dict[str, Any]) -> Machine:
    """``machine`` with the measured hydraulics of :func:`summary`."""
    h = machine.hydraulics
    new = {k: summ[k]['value'] for k in ('valve_gain', 'rod_edge_ratio', 'deadband_V',
                                         'spool_tau_s', 'beta_e_Pa') if summ[k]['measured']}
    if 'spool_tau_s' in new:
        new['spool_tau_s'] = max(new['spool_tau_s'], 1e-4)    # the file's rule: > 0
    valves = summ.get('deadband_valves_V', {})
    if valves.get('measured'):
        new['deadband_valves_V'] = tuple(valves['value'])
    return dataclasses.replace(machine, hydraulics=dataclasses.replace(h, **new))


def machine_yaml(machine: Machine, header: str) -> str:
    """Return the machine file, in config/excavator.yaml's form.

    That is ``/**: ros__parameters: machine:``.
    """
    import yaml

    def plain(v: Any) -> Any:
        return [float(x) for x in v] if isinstance(v, tuple) else v

    data = {'geometry': {k: plain(v) for k, v in dataclasses.asdict(machine.geometry).items()},
            'joint_lower_rad': plain(machine.joint_lower_rad),
            'joint_upper_rad': plain(machine.joint_upper_rad),
            'cylinders': {k: plain(v) for k, v in dataclasses.asdict(machine.cylinders).items()},
            'hydraulics': {k: plain(v) for k, v in dataclasses.asdict(machine.hydraulics).items()
                           if v is not None},
            'friction': {k: plain(v) for k, v in dataclasses.asdict(machine.friction).items()}}
    body = yaml.safe_dump({'/**': {'ros__parameters': {'machine': data}}}, sort_keys=False)
    return ''.join(f'# {line}\n' if line else '#\n' for line in header.splitlines()) + body


def plant_truth(spec: Any, machine: Machine) -> dict[str, Any]:
    """Return what a simulated plant really has, per joint (the accuracy tables' reference).

    Cap-edge gains per direction, rod edge ratio, deadband per direction, spool lag and bulk
    modulus. ``None`` where the plant's structure has no such single number (a second-order spool;
    air in the oil; extra hose volume, which the machine file's volumes do not hold).
    """
    from exca_plant_sim.corners import load_plant, PlantSpec
    if isinstance(spec, str):
        spec = load_plant(spec)
    elif not isinstance(spec, PlantSpec):
        spec = PlantSpec(deviation=spec)
    dev, eff = spec.deviation, spec.effects
    plant_m = dev.apply(machine)
    h = plant_m.hydraulics
    rr = eff.rod_edge_ratio if eff.rod_edge_ratio is not None else h.rod_edge_ratio
    second = getattr(eff, 'spool_model', 'first_order') != 'first_order'
    out: dict[str, Any] = {}
    for j, name in enumerate(VALVE_NAMES):
        g = h.valve_gain * dev.valve_gain_scale[j]
        d = h.deadband_V * eff.deadband_scale[j]
        a = eff.deadband_asymmetry[j]
        tau = eff.spool_tau_s[j] if eff.spool_tau_s[j] > 0.0 else h.spool_tau_s
        out[name] = {
            'extend': {'valve_gain': g * eff.edge_gain_PA[j],
                       'rod_edge_ratio': rr * eff.edge_gain_BT[j] / eff.edge_gain_PA[j],
                       'deadband_V': d * (1.0 + a)},
            'retract': {'valve_gain': g * eff.edge_gain_AT[j],
                        'rod_edge_ratio': rr * eff.edge_gain_PB[j] / eff.edge_gain_AT[j],
                        'deadband_V': d * (1.0 - a)},
            'spool_tau_s': None if second else tau,
            'beta_e_Pa': None if (eff.air_fraction > 0.0 or any(eff.hose_volume_m3))
            else h.beta_e_Pa}
    return out


def accuracy_rows(summ: dict[str, Any], truth: dict[str, Any]) -> list[dict[str, Any]]:
    """Return per joint and quantity the true value, the estimate and the error.

    The error is relative for gains and the bulk modulus, absolute for the deadband V and the lag
    s.
    """
    rows: list[dict[str, Any]] = []
    for name, tj in truth.items():
        pj = summ['per_joint'].get(name)
        if pj is None:
            continue
        for dname in ('extend', 'retract'):
            if dname not in pj:
                continue
            for key in ('valve_gain', 'rod_edge_ratio', 'deadband_V'):
                tv, ev = tj[dname][key], pj[dname][key]
                err = None if ev is None else (ev - tv if key == 'deadband_V' else ev / tv - 1.0)
                rows.append({'joint': name, 'what': f'{key} {dname}', 'true': tv,
                             'estimate': ev, 'error': err,
                             'unit': 'V' if key == 'deadband_V' else 'rel'})
        for key, unit in (('spool_tau_s', 's'), ('beta_e_Pa', 'rel')):
            tv, ev = tj[key], pj[key]
            err = None if tv is None or ev is None else (ev - tv if unit == 's' else ev / tv - 1)
            rows.append({'joint': name, 'what': key, 'true': tv, 'estimate': ev, 'error': err,
                         'unit': unit})
    return rows


def accuracy_markdown(rows: list[dict[str, Any]]) -> str:
    """:func:`accuracy_rows` as a markdown table."""
    def fmt(v: Any, key: str) -> str:
        if v is None:
            return '-'
        if key.startswith('valve_gain'):
            return f'{v:.3e}'
        if key.startswith('beta'):
            return f'{v / 1e6:.0f} MPa'
        if key.startswith('spool'):
            return f'{1e3 * v:.1f} ms'
        return f'{v:.3f}'

    out = ['| joint | quantity | true | estimate | error |', '|---|---|---|---|---|']
    for r in rows:
        e = r['error']
        err = '-' if e is None else (f'{100 * e:+.1f} %' if r['unit'] == 'rel' else
                                     (f'{1e3 * e:+.1f} ms' if r['unit'] == 's' else f'{e:+.3f} V'))
        out.append(f"| {r['joint']} | {r['what']} | {fmt(r['true'], r['what'])} | "
                   f"{fmt(r['estimate'], r['what'])} | {err} |")
    return '\n'.join(out) + '\n'


def report(test: Commissioning, est: dict[str, Any], summ: dict[str, Any],
           truth: dict[str, Any] | None = None) -> dict[str, Any]:
    """Return the JSON report.

    Settings, the deadband ramps, every estimate with its scatter, the values written, the accuracy
    against ``truth`` (a simulated plant's) and the raw samples of every step.
    """
    def clean(v: Any) -> Any:
        if isinstance(v, dict):
            return {str(k): clean(x) for k, x in v.items()}
        if isinstance(v, (list, tuple)):
            return [clean(x) for x in v]
        if isinstance(v, (float, np.floating)):
            return float(v) if math.isfinite(v) else None
        if isinstance(v, (np.integer,)):
            return int(v)
        if isinstance(v, np.bool_):
            return bool(v)
        return v

    return clean({
        'settings': dataclasses.asdict(test.settings), 'aborted': test.aborted,
        'deadband_ramps': [dataclasses.asdict(r) for r in test.ramp.results]
        if test.ramp is not None else None,
        'deadband_per_valve_V': test.deadband_V,
        'written': {k: v for k, v in summ.items() if k != 'per_joint'},
        'per_joint': summ['per_joint'], 'estimates': est,
        'accuracy': accuracy_rows(summ, truth) if truth is not None else None,
        'raw_steps': [dataclasses.asdict(r) for r in test.records]})


def corners_table(names: Sequence[str], seed: int = 0, machine: Machine | None = None,
                  log: Any = None) -> tuple[str, dict[str, Any]]:
    """Commission every named corner plant in-process and tabulate the largest errors per plant.

    ``io_delay_s`` is each plant's bridge tick plus its sensor latency. The errors: the cap-edge
    gain and the rod edge ratio (relative), the deadband (V) over joints and directions, the spool
    lag per joint (ms) and the bulk modulus written (relative). Returns the markdown table and the
    per-plant accuracy rows.
    """
    from exca_funnel_control.model.params import load_machine
    from exca_plant_sim.corners import load_plant
    machine = machine if machine is not None else load_machine()
    lines = ['| plant | valve gain | rod edge ratio | deadband | spool lag (boom, arm, bucket) '
             '| bulk modulus written | omega_h (boom, arm, bucket) |',
             '|---|---|---|---|---|---|---|']
    out: dict[str, Any] = {}

    def worst(rows: list[dict[str, Any]], prefix: str) -> float | None:
        errs = [abs(r['error']) for r in rows if r['what'].startswith(prefix)
                and r['error'] is not None]
        return max(errs) if errs else None

    for name in names:
        spec = load_plant(name)
        io = (1.0 / spec.bridge.rate_hz if spec.bridge is not None else 0.0) + \
            spec.sensors.latency_s
        test = commission_offline(CommissionSettings(io_delay_s=io), seed=seed,
                                  machine=machine, spec=spec)
        if test.aborted is not None:
            out[name] = {'aborted': test.aborted}
            lines.append(f'| {name} | stopped: {test.aborted} | | | | | |')
            continue
        summ = summary(test.estimates(), machine)
        truth = plant_truth(spec, machine)
        rows = accuracy_rows(summ, truth)
        b_true = truth['boom']['beta_e_Pa']
        b_err = None if b_true is None else summ['beta_e_Pa']['value'] / b_true - 1.0
        out[name] = {'rows': rows, 'beta_error': b_err,
                     'beta_e_Pa': summ['beta_e_Pa']['value'],
                     'omega_h': {k: v['omega_h_rad_s'] for k, v in summ['per_joint'].items()}}

        def pct(v: float | None) -> str:
            return '-' if v is None else f'{100 * v:.1f} %'

        taus = []
        for r in rows:
            if r['what'] == 'spool_tau_s':
                taus.append('-' if r['error'] is None else f"{1e3 * r['error']:+.1f}")
        wh = ', '.join('-' if v is None else f'{v:.0f}' for v in out[name]['omega_h'].values())
        db = worst(rows, 'deadband')
        beta = '-' if b_err is None else f'{100 * b_err:+.1f} %'
        if b_err is None:
            beta = f"{summ['beta_e_Pa']['value'] / 1e6:.0f} MPa (no single true value)"
        lines.append(f"| {name} | {pct(worst(rows, 'valve_gain'))} | "
                     f"{pct(worst(rows, 'rod_edge_ratio'))} | "
                     f"{'-' if db is None else f'{db:.3f} V'} | {', '.join(taus)} ms | "
                     f"{beta} | {wh} rad/s |")
        if log is not None:
            log(lines[-1])
    return '\n'.join(lines) + '\n', out
