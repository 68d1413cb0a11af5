# SPDX-License-Identifier: Apache-2.0
r"""Valve deadband identification by a slow voltage ramp (a commissioning test).

The controllers compensate the deadband :math:`d` of ``hydraulics.deadband_V``. On
plants whose real deadband is larger, C1 tracks worse and can leave its funnel (the
`deadband`, `emulator_hard` corners, docs/campaign.md), so :math:`d` should be measured on the
machine. This test measures it, one joint and one direction at a time, with the other
valves at 0 V:

1. **settle** for ``settle_s`` at 0 V;
2. **hold** 0 V for ``hold_s`` and fit the joint's drift (leakage, settling),
   :math:`q(t) \approx a + b t`, by least squares;
3. **ramp** the valve voltage from 0 at ``rate_V_per_s`` the way under test. The ramp
   stops (0 V) as soon as the joint's angle, averaged over the last ``window`` samples,
   has left the drift line by ``threshold_rad`` the way the voltage drives it
   (:data:`~exca_funnel_control.safety.monitor.DIRECTION`). The voltage at that moment is the
   breakaway voltage :math:`u_b`;
4. **rest** at 0 V for ``rest_s``; then the next direction (+ first, then -, so the
   joint ends near where it started), then the next joint.

:math:`u_b` over-reads :math:`d`: past the deadband the joint still has to move
``threshold_rad`` (averaged over the window) before the ramp stops, and the seals' static
friction has to break. On the simulated bench (the evaluation plant, 0.05 V/s, 0.15 deg)
that is 0.02-0.04 V, so the estimate is

.. math:: \hat d = \tfrac12\,(u_b^+ + u_b^-) - b

with the bias :math:`b` = ``bias_V`` (0.03 V by default, measured on the simulator for
deadbands of 0.08, 0.15 and 0.22 V; a bench with other valves or other friction may
differ: the two breakaway voltages are reported as well).

Safety: the voltage never exceeds ``u_limit_V`` (a direction without a breakaway below it
is reported as such). A joint that leaves its position at the start of one direction's
test (settle, hold, ramp and rest) by more than ``travel_limit_rad`` aborts the whole test
with 0 V: per direction, because a leaking arm creeps several degrees over the whole
test. So does anything the caller reports through :meth:`DeadbandRamp.abort` (stale or
invalid input, an emergency stop). After the end or an abort the command is 0 V for good.

Time goes in: :meth:`DeadbandRamp.step` takes the sample time ``t`` (s) and the joint
angles, and returns the valve command to hold until the next sample. No clock reads. A
sample with the time of the previous one is checked for travel and otherwise ignored; a
time that goes back stops the test.
"""
from __future__ import annotations

from dataclasses import dataclass, field
import math
from typing import Any, Sequence

import numpy as np
from numpy.typing import NDArray

from exca_funnel_control.model.types import gain_field, validate_fields
from exca_funnel_control.safety.monitor import DIRECTION, VALVE_NAMES

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class RampSettings:
    """Settings of the ramp test (module docstring).

    Why the defaults:

    * ``rate_V_per_s`` 0.05: slow enough that the over-read stays about 0.03 V (it grows
      with the square root of the rate), fast enough for a test of about 15 s per valve;
    * ``u_limit_V`` 1.0: a tenth of the valve's range, several times any plausible
      deadband (0.1 V nominal), and a slow motion if the valve opens that far;
    * ``threshold_rad`` 0.15 deg with ``window`` 20 samples (0.1 s at 200 Hz): the 0.5 mm
      (3 sigma) stroke noise is 0.12-0.25 deg a sample through the linkages at the
      leveling pose, so the mean of 20 has a standard deviation of at most 0.02 deg;
    * ``travel_limit_rad`` 3 deg: far more than a ramp moves (0.15 deg plus its stop),
      and still little for a machine in a pose with room;
    * ``hold_s`` 2 s: enough samples (400) to fit a drift of a few 0.01 deg/s.
    """

    rate_V_per_s: float = gain_field(0.05, 'ramp rate of the valve voltage', 'V/s', 1e-3, 2.0)
    u_limit_V: float = gain_field(1.0, 'largest voltage the test applies', 'V', 0.01, 5.0)
    settle_s: float = gain_field(1.0, '0 V before the drift is measured', 's', 0.0, 60.0)
    hold_s: float = gain_field(2.0, '0 V over which the drift is fitted', 's', 0.1, 60.0)
    rest_s: float = gain_field(1.0, '0 V after each ramp', 's', 0.0, 60.0)
    window: int = gain_field(20, 'samples averaged for the breakaway test', '', 1, 1000)
    threshold_rad: float = gain_field(math.radians(0.15), 'departure from the drift line '
                                      'that counts as breakaway', 'rad', 1e-5, 0.1)
    travel_limit_rad: float = gain_field(math.radians(3.0), "largest departure of any joint "
                                         "from its position at the start of a ramp's test "
                                         "(settle, hold, ramp, rest)", 'rad', 1e-3, 1.0)
    bias_V: float = gain_field(0.03, 'over-read of the breakaway voltage, subtracted from '
                               'the estimate', 'V', 0.0, 1.0)
    joints: tuple[int, ...] = (0, 1, 2)

    def __post_init__(self) -> None:
        object.__setattr__(self, 'joints', checked_joints(self))
        validate_fields(self)


def checked_joints(settings: Any) -> tuple[int, ...]:
    """Return ``settings.joints`` as ints, checked: 0 (boom), 1 (arm), 2 (bucket), each once.

    Raises ``ValueError`` naming the settings' class, the field and the rule.
    """
    joints = tuple(int(j) for j in settings.joints)
    if not joints or any(j not in (0, 1, 2) for j in joints) or len(set(joints)) != len(joints):
        raise ValueError(f'{type(settings).__name__}.joints = {joints!r}: 0 (boom), 1 (arm), '
                         '2 (bucket), each at most once')
    return joints


def time_went_back(t: float, t_last: float) -> str | None:
    """Return why a test stops when the sample time ``t`` (s) is before ``t_last`` (s).

    None when ``t`` is not before ``t_last``.
    """
    if t < t_last:
        return f'sample time went back from {t_last:.6f} to {t:.6f} s'
    return None


def travel_exceeded(q: Sequence[float], q_start: Sequence[float], limit_rad: float,
                    start: str = 'the start') -> str | None:
    """Return why a test stops when a joint has left ``q_start`` by more than ``limit_rad``.

    ``q``, ``q_start``: the joint angles now and at ``start`` (rad). None while every joint
    is within the limit.
    """
    moved = [abs(a - b) for a, b in zip(q, q_start)]
    if max(moved) <= limit_rad:
        return None
    j = moved.index(max(moved))
    return (f'{VALVE_NAMES[j]} moved {math.degrees(moved[j]):.2f} deg from {start} '
            f'(limit {math.degrees(limit_rad):.2f} deg)')


@dataclass
class Breakaway:
    """Hold one ramp's result.

    Joint (0-2), sign (+1 or -1), breakaway voltage (V, magnitude; None if none below
    ``u_limit_V``), when (s, on the caller's clock) and the fitted drift (rad/s).
    """

    joint: int
    sign: int
    u_V: float | None
    t_s: float
    drift_rad_per_s: float


@dataclass
class _Test:
    joint: int
    sign: int
    t_start: float
    q_start: list[float]                        # all joints at the start (travel limit)
    ts: list[float] = field(default_factory=list)
    qs: list[float] = field(default_factory=list)
    fit: tuple[float, float] | None = None      # (slope rad/s, value at t_start rad)
    t_ramp: float = 0.0
    t_rest: float | None = None


class DeadbandRamp:
    """The ramp test as a state machine fed with joint samples (module docstring)."""

    def __init__(self, settings: RampSettings | None = None) -> None:
        self.settings = s = settings or RampSettings()
        self._plan = [(j, sign) for j in s.joints for sign in (1, -1)]
        self.results: list[Breakaway] = []
        self.aborted: str | None = None
        self._test: _Test | None = None
        self._t_last = -math.inf
        self._u = [0.0, 0.0, 0.0]

    @property
    def done(self) -> bool:
        """True once every ramp has run or the test was aborted (the command is 0 V)."""
        return self.aborted is not None or (not self._plan and self._test is None)

    @property
    def phase(self) -> str:
        """What the test is doing: settle, hold, ramp, rest, done or aborted."""
        if self.aborted is not None:
            return 'aborted'
        if self.done:
            return 'done'
        tst = self._test
        if tst is None:
            return 'settle'
        if tst.t_rest is not None:
            return 'rest'
        return 'ramp' if tst.fit is not None else ('hold' if tst.ts else 'settle')

    @property
    def current(self) -> tuple[int, int] | None:
        """(joint, sign) of the direction under test, None between tests and at the end."""
        return None if self._test is None else (self._test.joint, self._test.sign)

    def abort(self, reason: str) -> None:
        """Stop the test for good with 0 V (the first reason is kept)."""
        if self.aborted is None:
            self.aborted = reason
        self._u = [0.0, 0.0, 0.0]
        self._test = None
        self._plan = []

    def step(self, t: float, q: Sequence[float]) -> list[float]:
        """Feed the joint angles ``q`` (rad) sampled at ``t`` (s); returns the command (V)."""
        if self.done:
            return [0.0, 0.0, 0.0]
        q = [float(v) for v in q]
        if len(q) != 3 or not all(map(math.isfinite, q)) or not math.isfinite(t):
            self.abort(f'invalid sample at t = {t!r}: {q!r}')
            return [0.0, 0.0, 0.0]
        stop = time_went_back(t, self._t_last)
        if stop is not None:
            self.abort(stop)
            return [0.0, 0.0, 0.0]
        repeated, self._t_last = t == self._t_last, t
        s = self.settings
        if self._test is None:
            joint, sign = self._plan.pop(0)
            self._test = _Test(joint, sign, t, q)
        tst = self._test
        stop = travel_exceeded(q, tst.q_start, s.travel_limit_rad)
        if stop is not None:
            self.abort(stop)
            return [0.0, 0.0, 0.0]
        if repeated:                # the same sample time again: nothing new to learn
            return list(self._u)
        j, sign = tst.joint, tst.sign
        age = t - tst.t_start
        self._u = [0.0, 0.0, 0.0]
        if tst.t_rest is not None:                         # rest
            if t - tst.t_rest >= s.rest_s:
                self._test = None
        elif tst.fit is None:                              # settle, hold
            if age >= s.settle_s:
                tst.ts.append(t)
                tst.qs.append(q[j])
            if age >= s.settle_s + s.hold_s and len(tst.ts) >= 2:
                slope, at0 = np.polyfit(np.array(tst.ts) - tst.t_start, np.array(tst.qs), 1)
                tst.fit = (float(slope), float(at0))
                tst.t_ramp = t
                tst.ts, tst.qs = [t], [q[j]]
        else:                                              # ramp
            tst.ts.append(t)
            tst.qs.append(q[j])
            u = s.rate_V_per_s * (t - tst.t_ramp)
            slope, at0 = tst.fit
            n = min(s.window, len(tst.ts))
            t_mean = sum(tst.ts[-n:]) / n
            q_mean = sum(tst.qs[-n:]) / n
            departure = (q_mean - (at0 + slope * (t_mean - tst.t_start))) * sign * DIRECTION[j]
            if departure > s.threshold_rad or u > s.u_limit_V:
                self.results.append(Breakaway(j, sign, u if u <= s.u_limit_V else None, t, slope))
                tst.t_rest = t
                if s.rest_s <= 0.0:
                    self._test = None
            else:
                self._u[j] = sign * u
        return list(self._u)

    def estimates(self) -> dict[str, dict[str, Any]]:
        r"""Return per joint tested the breakaway voltages up and down and the deadband estimate.

        All in V; the estimate :math:`\hat d` is None unless both directions broke away.
        """
        out: dict[str, dict[str, Any]] = {}
        for j in self.settings.joints:
            up = next((r.u_V for r in self.results if r.joint == j and r.sign > 0), None)
            down = next((r.u_V for r in self.results if r.joint == j and r.sign < 0), None)
            est = None if up is None or down is None else \
                max(0.0, 0.5 * (up + down) - self.settings.bias_V)
            out[VALVE_NAMES[j]] = {'breakaway_up_V': up, 'breakaway_down_V': down,
                                   'deadband_estimate_V': est}
        return out


def identify_offline(settings: RampSettings | None = None, deviation: Any = None,
                     seed: int = 0, noise: bool = True, max_s: float = 120.0,
                     sensor_settings: Any = None) -> DeadbandRamp:
    """Run the ramp test on the simulated bench (the core plant and its sensors at 200 Hz).

    ``deviation``: the plant's :class:`~exca_funnel_control.model.params.PlantDeviation` (default
    the evaluation plant's, ``closed_loop.PLANT_DEVIATION``, deadband 0.15 V);
    ``sensor_settings``: its :class:`~exca_plant_sim.sensors.SensorSettings` (default the
    datasheet's, with ``noise``). The arm rests at the leveling pass's start. Returns the
    finished test (``aborted`` set if it did not finish within ``max_s`` simulated s).
    """
    from exca_funnel_control.evaluation.closed_loop import PLANT_DEVIATION
    from exca_funnel_control.reference.leveling import LevelingPass
    from exca_plant_sim.plant import ExcavatorPlant
    from exca_plant_sim.sensors import Sensors, SensorSettings

    plant = ExcavatorPlant(deviation=PLANT_DEVIATION if deviation is None else deviation)
    sensors = Sensors(plant.kin, sensor_settings if sensor_settings is not None else
                      SensorSettings(noise=noise), np.random.default_rng(seed))
    x = plant.equilibrium(LevelingPass().q_start)
    test = DeadbandRamp(settings)
    dt = sensors.period_s
    t = 0.0
    while not test.done:
        if t > max_s:
            test.abort(f'not finished after {max_s:g} s')
            break
        m = sensors.sample(t, x)
        u = test.step(t, m.q)
        x = plant.step(t, x, np.array(u), dt)
        t += dt
    return test


def mean_estimate(test: DeadbandRamp) -> float | None:
    """Return the mean of the valves' estimates (V), None if none was estimated."""
    found = [e['deadband_estimate_V'] for e in test.estimates().values()
             if e['deadband_estimate_V'] is not None]
    return sum(found) / len(found) if found else None


def valve_estimates(test: DeadbandRamp) -> tuple[float, float, float] | None:
    """Return each valve's estimate (V), boom, arm, bucket; None if none was estimated.

    A valve without an estimate (not tested, or no breakaway both ways) gets the mean of
    the others'.
    """
    by_valve = {name: e['deadband_estimate_V'] for name, e in test.estimates().items()}
    mean = mean_estimate(test)
    if mean is None:
        return None
    values = [by_valve.get(name) for name in VALVE_NAMES]
    return tuple(mean if v is None else v for v in values)  # type: ignore[return-value]


def measured_deadband(deviation: Any = None, seed: int = 0, noise: bool = True,
                      sensor_settings: Any = None) -> float:
    """Return the deadband (V) a user would configure after the ramp test on a simulated plant.

    :func:`identify_offline` on the plant (empty bucket; arguments as there), the mean of
    the three valves' estimates. Raises RuntimeError if the test stopped or found no
    breakaway.
    """
    test = identify_offline(deviation=deviation, seed=seed, noise=noise,
                            sensor_settings=sensor_settings)
    est = mean_estimate(test)
    if test.aborted is not None or est is None:
        raise RuntimeError(f"ramp test: {test.aborted or 'no breakaway found'}")
    return est


def estimates_markdown(test: DeadbandRamp, configured_V: float | None = None) -> str:
    """Return a table of the breakaway voltages and the estimates (V)."""
    lines = ['| valve | breakaway up (V) | breakaway down (V) | deadband estimate (V) |'
             + (' configured deadband_V (V) |' if configured_V is not None else ''),
             '|---|---|---|---|' + ('---|' if configured_V is not None else '')]

    def fmt(v: float | None) -> str:
        return 'none below the limit' if v is None else f'{v:.3f}'

    for name, e in test.estimates().items():
        lines.append(f"| {name} | {fmt(e['breakaway_up_V'])} | {fmt(e['breakaway_down_V'])} | "
                     f"{'-' if e['deadband_estimate_V'] is None else format(e['deadband_estimate_V'], '.3f')} |"  # noqa: E501 - one f-string cell
                     + (f' {configured_V:.3f} |' if configured_V is not None else ''))
    return '\n'.join(lines) + '\n'
