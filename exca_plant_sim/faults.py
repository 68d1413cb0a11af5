# SPDX-License-Identifier: Apache-2.0
r"""Fault injection: a schedule of sensor, link, valve and plant faults.

And how each one changes a sensor sample, a valve command or the plant state.

Pure core (numpy only, no ROS): the ``plant_sim`` node and the in-process loop
(:func:`exca_funnel_control.evaluation.closed_loop.run_closed_loop`, argument ``faults``) run
the same :class:`FaultInjector`, so a fault looks the same to the controller either way. All
randomness (noise bursts, jitter) comes from the ``numpy.random.Generator`` handed in.

Every fault has a window :math:`[t_{start}, t_{start} + T)` on the plant's time (s; the
simulated time of ``plant_sim``, from 0). The kinds, applied in this order:

===================  ==================================================================
sample faults        change the sample at its sample time
``nan``              the chosen values (one joint or pressure channel, or all) are NaN
``noise``            Gaussian noise of ``sigma`` (rad or Pa) added to the chosen values
``pressure_offset``  ``offset_Pa`` added to one pressure channel (a drifted transducer)
``clock_offset``     the joint states' ``header.stamp`` reads ``offset_s`` more than the
                     sample time (s): the sender's clock is ahead (> 0) or behind (< 0)
``freeze``           the stream repeats the sample taken at the start: values *and*
                     ``header.stamp`` stop changing while messages keep coming
link faults          change what is delivered, and when
``dropout``          no message on the channel(s)
``latency``          each message arrives ``latency_s + U(0, jitter_s)`` later (s); with
                     jitter, messages can overtake each other, as on a real link
valve and plant      change the plant
``stuck_valve``      one valve ignores its command: the spool stays where it was at the
                     start (the plant gets the spool position as its command, so the
                     first-order spool :math:`x_v^+ = u + (x_v - u) e^{-h/\tau}` stays put)
``payload``          ``mass_kg`` more in the bucket from the start (released at the end)
``restart``          once, at the start: the plant state jumps back to its initial state
===================  ==================================================================

Channels: ``joint_states`` (the three angles and the stamp), ``cylinder_pressures`` (the
six pressures) or ``all``. Faults are data (frozen dataclasses, :class:`FaultSchedule`
from plain YAML-like dicts); the injector's only state is what the faults hold on to (the
frozen sample, the stuck spool, the messages in flight, which restarts have fired).
"""
from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, fields
import heapq
import math
from typing import Any, ClassVar

import numpy as np
from numpy.typing import NDArray

from exca_plant_sim.sensors import Measurement

FloatArray = NDArray[np.float64]

JOINTS = ('boom', 'arm', 'bucket')
PRESSURES = ('boom_cap', 'boom_rod', 'arm_cap', 'arm_rod', 'bucket_cap', 'bucket_rod')
CHANNELS = ('joint_states', 'cylinder_pressures', 'all')
XV0 = 12            # index of the first spool position in the plant state (V)


def _index(what: str, value: Any, names: Sequence[str]) -> int:
    """Return the index into ``names`` of a name (``arm``, ``arm_joint``, ``arm_rod``) or index."""
    if isinstance(value, str):
        key = value[:-len('_joint')] if value.endswith('_joint') else value
        if key in names:
            return names.index(key)
    elif isinstance(value, int) and not isinstance(value, bool) and 0 <= value < len(names):
        return value
    raise ValueError(f"{what} = {value!r}: must be one of {', '.join(names)} "
                     f"(or 0..{len(names) - 1})")


def _finite(what: str, value: float, minimum: float = -math.inf) -> float:
    v = float(value)
    if not (math.isfinite(v) and v >= minimum):
        raise ValueError(f'{what} = {value!r}: must be finite' + (
            f' and >= {minimum:g}' if math.isfinite(minimum) else ''))
    return v


@dataclass(frozen=True, kw_only=True)
class Fault:
    """A fault's window: from ``start_s`` for ``duration_s`` (s, plant time; inf = to the end)."""

    kind: ClassVar[str] = ''
    start_s: float = 0.0
    duration_s: float = math.inf

    def __post_init__(self) -> None:
        _finite(f'{self.kind}.start_s', self.start_s, 0.0)
        if not (self.duration_s > 0.0):             # inf allowed, NaN not
            raise ValueError(f'{self.kind}.duration_s = {self.duration_s!r}: must be > 0')

    def active(self, t: float) -> bool:
        return self.start_s <= t < self.start_s + self.duration_s

    def describe(self) -> str:
        """One line for logs and /diagnostics: ``freeze(joint_states)``."""
        def shown(name: str, value: Any) -> Any:
            if name == 'valve':
                return JOINTS[value]
            if name == 'pressure':
                return PRESSURES[value]
            if name == 'target' and value is not None:
                return (PRESSURES if getattr(self, 'channel', '') == 'cylinder_pressures'
                        else JOINTS)[value]
            return value
        extra = ', '.join(f'{f.name}={shown(f.name, getattr(self, f.name))}'
                          for f in fields(self) if f.name not in ('start_s', 'duration_s'))
        return f'{self.kind}({extra})'


@dataclass(frozen=True, kw_only=True)
class _ChannelFault(Fault):
    channel: str = 'joint_states'

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.channel not in CHANNELS:
            raise ValueError(f"{self.kind}.channel = {self.channel!r}: must be one of "
                             f"{', '.join(CHANNELS)}")

    @property
    def joints(self) -> bool:
        return self.channel in ('joint_states', 'all')

    @property
    def pressures(self) -> bool:
        return self.channel in ('cylinder_pressures', 'all')


@dataclass(frozen=True, kw_only=True)
class _ValueFault(_ChannelFault):
    """A fault on some values of a channel.

    ``target`` a joint (``arm``) on joint_states, a pressure (``arm_rod``) on cylinder_pressures,
    None = every value of the channel(s).
    """

    target: int | None = None

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.target is not None and self.channel == 'all':
            raise ValueError(f'{self.kind}.target needs channel joint_states or '
                             'cylinder_pressures, not all')

    def mask(self, n: int) -> slice | int:
        return slice(0, n) if self.target is None else self.target


@dataclass(frozen=True, kw_only=True)
class SensorFreeze(_ChannelFault):
    """The stream repeats the sample taken at ``start_s`` (values and header.stamp)."""

    kind: ClassVar[str] = 'freeze'


@dataclass(frozen=True, kw_only=True)
class Dropout(_ChannelFault):
    """No messages on the channel(s)."""

    kind: ClassVar[str] = 'dropout'
    channel: str = 'all'


@dataclass(frozen=True, kw_only=True)
class NanBurst(_ValueFault):
    """The target values are NaN."""

    kind: ClassVar[str] = 'nan'


@dataclass(frozen=True, kw_only=True)
class NoiseBurst(_ValueFault):
    """Gaussian noise of standard deviation ``sigma`` (rad on joints, Pa on pressures)."""

    kind: ClassVar[str] = 'noise'
    sigma: float = 0.0

    def __post_init__(self) -> None:
        super().__post_init__()
        _finite('noise.sigma', self.sigma, 0.0)
        if self.channel == 'all':
            raise ValueError("noise.channel = 'all': sigma has one unit; give joint_states "
                             "(rad) or cylinder_pressures (Pa)")


@dataclass(frozen=True, kw_only=True)
class Latency(_ChannelFault):
    """Messages arrive ``latency_s + U(0, jitter_s)`` s after they were due."""

    kind: ClassVar[str] = 'latency'
    channel: str = 'all'
    latency_s: float = 0.0
    jitter_s: float = 0.0

    def __post_init__(self) -> None:
        super().__post_init__()
        _finite('latency.latency_s', self.latency_s, 0.0)
        _finite('latency.jitter_s', self.jitter_s, 0.0)


@dataclass(frozen=True, kw_only=True)
class StuckValve(Fault):
    """Valve ``valve`` (0 boom, 1 arm, 2 bucket) ignores its command: spool held."""

    kind: ClassVar[str] = 'stuck_valve'
    valve: int = 0

    def __post_init__(self) -> None:
        super().__post_init__()
        _index('stuck_valve.valve', self.valve, JOINTS)


@dataclass(frozen=True, kw_only=True)
class PressureOffset(Fault):
    """``offset_Pa`` added to pressure channel ``pressure`` (0..5, order of PRESSURES)."""

    kind: ClassVar[str] = 'pressure_offset'
    pressure: int = 0
    offset_Pa: float = 0.0

    def __post_init__(self) -> None:
        super().__post_init__()
        _index('pressure_offset.pressure', self.pressure, PRESSURES)
        _finite('pressure_offset.offset_Pa', self.offset_Pa)


@dataclass(frozen=True, kw_only=True)
class ClockOffset(Fault):
    """The sender's clock is off by ``offset_s`` (s).

    /joint_states stamps read the sample time plus ``offset_s`` (> 0: ahead, stamps from the
    future; < 0: behind). The pressures carry no stamp.
    """

    kind: ClassVar[str] = 'clock_offset'
    offset_s: float = 0.0

    def __post_init__(self) -> None:
        super().__post_init__()
        _finite('clock_offset.offset_s', self.offset_s)


@dataclass(frozen=True, kw_only=True)
class SuddenPayload(Fault):
    """``mass_kg`` added to the bucket at (x, z) ``position_in_bucket_m`` (m, bucket frame)."""

    kind: ClassVar[str] = 'payload'
    mass_kg: float = 0.0
    position_in_bucket_m: tuple[float, float] = (0.30, 0.05)

    def __post_init__(self) -> None:
        super().__post_init__()
        _finite('payload.mass_kg', self.mass_kg, 0.0)
        if len(self.position_in_bucket_m) != 2:
            raise ValueError(f'payload.position_in_bucket_m = {self.position_in_bucket_m!r}: '
                             'must be (x, z) in m')


@dataclass(frozen=True, kw_only=True)
class PlantRestart(Fault):
    """At ``start_s`` the plant state jumps back to its initial state (once)."""

    kind: ClassVar[str] = 'restart'


KINDS: dict[str, type[Fault]] = {cls.kind: cls for cls in (
    SensorFreeze, Dropout, NanBurst, NoiseBurst, Latency, StuckValve, PressureOffset,
    ClockOffset, SuddenPayload, PlantRestart)}


def fault_from_dict(data: Mapping[str, Any]) -> Fault:
    """One fault from ``{kind: freeze, start_s: 2.0, duration_s: 0.5, channel: ...}``.

    Names are accepted for ``target`` (a joint on joint_states, a pressure on
    cylinder_pressures), ``valve`` (boom, arm, bucket) and ``pressure`` (boom_cap, ...).

    Raises
    ------
    ValueError
        Unknown kind or key, or a value that breaks its rule (the message names it).
    """
    data = dict(data)
    kind = data.pop('kind', None)
    if kind not in KINDS:
        raise ValueError(f"fault kind = {kind!r}: must be one of {', '.join(KINDS)}")
    cls = KINDS[kind]
    allowed = {f.name for f in fields(cls)}
    unknown = set(data) - allowed
    if unknown:
        raise ValueError(f'{kind}: unknown key(s) {sorted(unknown)}; allowed: {sorted(allowed)}')
    if 'valve' in data:
        data['valve'] = _index(f'{kind}.valve', data['valve'], JOINTS)
    if 'pressure' in data:
        data['pressure'] = _index(f'{kind}.pressure', data['pressure'], PRESSURES)
    if data.get('target') is not None:
        channel = data.get('channel', 'joint_states')
        names = PRESSURES if channel == 'cylinder_pressures' else JOINTS
        data['target'] = _index(f'{kind}.target', data['target'], names)
    if 'position_in_bucket_m' in data:
        data['position_in_bucket_m'] = tuple(float(v) for v in data['position_in_bucket_m'])
    for key in ('start_s', 'duration_s', 'sigma', 'latency_s', 'jitter_s', 'offset_Pa',
                'offset_s', 'mass_kg'):
        if key in data:
            data[key] = float(data[key])
    return cls(**data)


@dataclass(frozen=True)
class FaultSchedule:
    """The faults of one run, in the order they are applied within a kind."""

    faults: tuple[Fault, ...] = ()
    name: str = 'none'

    @staticmethod
    def from_dict(data: Mapping[str, Any] | None, name: str = 'custom') -> "FaultSchedule":
        """``{name: ..., faults: [{kind: ..., ...}, ...]}`` (the format of config/faults/)."""
        data = dict(data or {})
        unknown = set(data) - {'name', 'faults'}
        if unknown:
            raise ValueError(f'fault schedule: unknown key(s) {sorted(unknown)}')
        items = data.get('faults') or []
        if not isinstance(items, list):
            raise ValueError("fault schedule: 'faults' must be a list")
        faults = []
        for k, item in enumerate(items):
            if not isinstance(item, Mapping):
                raise ValueError(f'faults[{k}]: expected a mapping with a kind')
            try:
                faults.append(fault_from_dict(item))
            except (ValueError, TypeError) as exc:
                raise ValueError(f'faults[{k}]: {exc}') from exc
        return FaultSchedule(tuple(faults), str(data.get('name', name)))

    def __add__(self, other: "FaultSchedule") -> "FaultSchedule":
        return FaultSchedule(self.faults + other.faults, self.name)


@dataclass(frozen=True)
class Delivery:
    """What arrives at the controller at one instant.

    A joint-state message (sample time ``t`` in s, positions ``q`` in rad) and/or a pressure
    message (6 values, Pa). ``None``: that message is not sent. The joint state's ``header.stamp``
    is :attr:`stamp`, the sample time plus the sender's clock offset (``clock_offset`` fault; 0 s
    otherwise).
    """

    t: float
    q: FloatArray | None
    pressures: FloatArray | None
    clock_offset_s: float = 0.0

    @property
    def stamp(self) -> float:
        """The joint state's header.stamp (s): sample time on the sender's clock."""
        return self.t + self.clock_offset_s


@dataclass
class FaultInjector:
    """Applies a :class:`FaultSchedule` to samples, commands and the plant state.

    Parameters
    ----------
    schedule
        The faults.
    rng
        Random numbers of the noise bursts and the jitter.
    x_initial
        Plant state (15,) a ``restart`` jumps back to (the node's start state); required
        when the schedule has a restart.
    """

    schedule: FaultSchedule
    rng: np.random.Generator
    x_initial: FloatArray | None = None
    _frozen: dict[int, Delivery] = field(default_factory=dict, repr=False)
    _stuck: dict[int, float] = field(default_factory=dict, repr=False)
    _fired: set[int] = field(default_factory=set, repr=False)
    _in_flight: list[tuple[float, int, Delivery]] = field(default_factory=list, repr=False)
    _seq: int = 0
    _seen: Delivery | None = field(default=None, repr=False)
    _last_sample_t: float | None = None

    def __post_init__(self) -> None:
        if self.x_initial is None and any(isinstance(f, PlantRestart)
                                          for f in self.schedule.faults):
            raise ValueError("a restart fault needs x_initial (the plant's initial state)")

    def active(self, t: float) -> list[Fault]:
        """Return the faults active at ``t`` (a restart: only at the instant it fires)."""
        return [f for k, f in enumerate(self.schedule.faults) if f.active(t)
                and not (isinstance(f, PlantRestart) and k in self._fired)]

    def _of(self, kind: type[Fault], t: float) -> list[tuple[int, Any]]:
        return [(k, f) for k, f in enumerate(self.schedule.faults)
                if isinstance(f, kind) and f.active(t)]

    # ------------------------------------------------------------------ sensors
    def sensor(self, t: float, m: Measurement | None) -> list[Delivery]:
        """Return the messages that arrive at ``t``, oldest first, given the new sample ``m``.

        Parameters
        ----------
        t
            Plant time (s) now.
        m
            The sample the sensors deliver now, or None when there is no new one (messages
            delayed by a latency fault may still arrive).
        """
        if m is not None:
            self._send(t, self._transform(m))
        out = []
        while self._in_flight and self._in_flight[0][0] <= t + 1e-12:
            out.append(heapq.heappop(self._in_flight)[2])
        return out

    def _transform(self, m: Measurement) -> Delivery:
        """Sample faults and the freeze, at the sample's own time ``m.t``."""
        t, q, p = m.t, np.array(m.q, dtype=float), np.array(m.pressures, dtype=float)
        for _, f in self._of(NanBurst, t):
            if f.joints:
                q[f.mask(3)] = math.nan
            if f.pressures:
                p[f.mask(6)] = math.nan
        for _, f in self._of(NoiseBurst, t):
            if f.joints:
                q[f.mask(3)] += self.rng.normal(0.0, f.sigma, np.shape(q[f.mask(3)]))
            else:
                p[f.mask(6)] += self.rng.normal(0.0, f.sigma, np.shape(p[f.mask(6)]))
        for _, f in self._of(PressureOffset, t):
            p[f.pressure] += f.offset_Pa
        offset = math.fsum(f.offset_s for _, f in self._of(ClockOffset, t))
        d = Delivery(t, q, p, offset)
        for k in list(self._frozen):
            if not self.schedule.faults[k].active(t):
                del self._frozen[k]
        for k, f in self._of(SensorFreeze, t):
            held = self._frozen.setdefault(k, d)
            if f.joints:
                d = Delivery(held.t, held.q, held.pressures if f.pressures else d.pressures,
                             held.clock_offset_s)
            else:
                d = Delivery(d.t, d.q, held.pressures, d.clock_offset_s)
        return d

    def _send(self, t: float, d: Delivery) -> None:
        """Link faults: drop or delay the two messages of ``d``."""
        q, p = d.q, d.pressures
        for _, f in self._of(Dropout, t):
            q = None if f.joints else q
            p = None if f.pressures else p
        delay_q = delay_p = 0.0
        for _, f in self._of(Latency, t):
            delay = f.latency_s + (self.rng.uniform(0.0, f.jitter_s) if f.jitter_s else 0.0)
            delay_q += delay if f.joints else 0.0
            delay_p += delay if f.pressures else 0.0
        if q is not None and p is not None and delay_q == delay_p:
            self._push(t + delay_q, Delivery(d.t, q, p, d.clock_offset_s))
            return
        if q is not None:
            self._push(t + delay_q, Delivery(d.t, q, None, d.clock_offset_s))
        if p is not None:
            self._push(t + delay_p, Delivery(d.t, None, p))

    def _push(self, due: float, d: Delivery) -> None:
        self._seq += 1
        heapq.heappush(self._in_flight, (due, self._seq, d))

    def measurement(self, t: float, m: Measurement) -> Measurement | None:
        """Return what a controller reading the newest message of each stream sees at ``t``.

        The in-process loop's hook
        (:func:`~exca_funnel_control.evaluation.closed_loop.run_closed_loop`):
        ``m`` is the newest sensor sample (passed again unchanged when there is no new
        one). Returns None when nothing has arrived yet, else the newest joint positions
        and stamp and the newest pressures that have arrived (NaN included: checking them
        is the controller's job).
        """
        new = None if m.t == self._last_sample_t else m
        self._last_sample_t = m.t
        for d in self.sensor(t, new):
            prev = self._seen
            joints = d if d.q is not None or prev is None else prev
            self._seen = Delivery(joints.t, joints.q,
                                  d.pressures if d.pressures is not None
                                  else (prev.pressures if prev else None),
                                  joints.clock_offset_s)
        s = self._seen
        if s is None or s.q is None or s.pressures is None:
            return None
        return Measurement(t=s.stamp, q=s.q, pressures=s.pressures, strokes=m.strokes)

    # ------------------------------------------------------------------ valves, plant
    def command(self, t: float, u: FloatArray, x: FloatArray) -> FloatArray:
        """Return the valve command (V) the plant gets at ``t`` instead of ``u``.

        In state ``x``.
        """
        u = np.array(u, dtype=float)
        for k in list(self._stuck):
            if not self.schedule.faults[k].active(t):
                del self._stuck[k]
        for k, f in self._of(StuckValve, t):
            spool = self._stuck.setdefault(k, float(np.asarray(x)[XV0 + f.valve]))
            u[f.valve] = spool
        return u

    def state(self, t: float, x: FloatArray, plant: Any = None) -> FloatArray:
        """Return the plant state at ``t`` after a due ``restart``.

        Applies ``payload`` faults to ``plant`` (an :class:`~exca_plant_sim.plant.ExcavatorPlant`)
        if given.

        A payload adds to the scenario's payload (``plant.scenario.payload_mass()``) and is
        set on ``plant.rigid`` whenever the sum differs from what it carries. Called once
        per sensor period: a scenario payload that fires inside a period replaces it for the
        rest of that period (at most one period, 5 ms).
        """
        for k, f in enumerate(self.schedule.faults):
            if isinstance(f, PlantRestart) and k not in self._fired and t >= f.start_s:
                self._fired.add(k)
                assert self.x_initial is not None
                x = np.array(self.x_initial, dtype=float)
        if plant is not None:
            loads = [f for _, f in self._of(SuddenPayload, t)]
            extra = sum(f.mass_kg for f in loads)
            scenario_kg = float(plant.scenario.payload_mass())
            want = scenario_kg + extra
            if abs(float(plant.rigid.payload_kg) - want) > 1e-9:
                position = (loads[0].position_in_bucket_m if loads and scenario_kg == 0.0
                            else plant.scenario.payload_position())
                plant.rigid.set_payload(want, tuple(position))
        return x

    def payload_kg(self, t: float) -> float:
        """Mass (kg) the payload faults add at ``t``."""
        return float(sum(f.mass_kg for _, f in self._of(SuddenPayload, t)))
