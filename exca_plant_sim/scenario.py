# SPDX-License-Identifier: Apache-2.0
"""Disturbance and load events that a scenario applies to the simulated plant.

A :class:`Scenario` is data: external joint torque steps (the paper's Fig. 9 step
disturbance) and payload events (the paper's 30 kg sandbags), triggered at a time or
when the bucket tip passes a position along the leveling path. It is evaluated by the
plant; its only mutable part is which payload events have fired (:meth:`reset`).
"""
from __future__ import annotations

from dataclasses import dataclass, field
import math
from typing import Any, Mapping, Sequence

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class TorqueStep:
    """External joint torque (N m, boom/arm/bucket) from ``t_start_s`` for ``duration_s``.

    The torque enters the rigid-body equation as T_d (it opposes positive motion when
    positive, as gravity does).
    """

    t_start_s: float
    torque_Nm: tuple[float, float, float]
    duration_s: float = math.inf

    def __post_init__(self) -> None:
        if not math.isfinite(self.t_start_s) or self.t_start_s < 0.0:
            raise ValueError(f'TorqueStep.t_start_s = {self.t_start_s!r}: must be finite and >= 0')
        if len(self.torque_Nm) != 3 or not all(math.isfinite(v) for v in self.torque_Nm):
            raise ValueError(
                f'TorqueStep.torque_Nm = {self.torque_Nm!r}: must be 3 finite numbers')
        if not self.duration_s > 0.0:
            raise ValueError(f'TorqueStep.duration_s = {self.duration_s!r}: must be > 0')

    def torque(self, t: float) -> FloatArray:
        if self.t_start_s <= t < self.t_start_s + self.duration_s:
            return np.asarray(self.torque_Nm, dtype=float)
        return np.zeros(3)


@dataclass(frozen=True)
class PayloadEvent:
    """A mass (kg) added to the bucket at (x, z) m in the bucket frame.

    Fires at ``t_s`` if given, else the first time the tooth tip's x coordinate goes
    below ``tip_x_below_m`` (a sandbag picked up along the leveling pass). ``mass_kg``
    is added to what the bucket already carries.
    """

    mass_kg: float
    t_s: float | None = None
    tip_x_below_m: float | None = None
    position_in_bucket_m: tuple[float, float] = (0.30, 0.05)

    def __post_init__(self) -> None:
        if not (math.isfinite(self.mass_kg) and self.mass_kg >= 0.0):
            raise ValueError(f'PayloadEvent.mass_kg = {self.mass_kg!r}: must be finite and >= 0')
        if (self.t_s is None) == (self.tip_x_below_m is None):
            raise ValueError('PayloadEvent: give exactly one of t_s and tip_x_below_m')


#: rad: the largest initial offset a scenario may ask (about 6 deg): C1's initial funnel
#: width is 0.15-0.2 rad (control.common.C1_F1), and the start must lie inside it
MAX_INITIAL_OFFSET_RAD = 0.1


@dataclass
class Scenario:
    """Events applied to the plant; see the module docstring."""

    torque_steps: Sequence[TorqueStep] = ()
    payloads: Sequence[PayloadEvent] = ()
    name: str = 'custom'
    #: rad (boom, arm, bucket): the plant starts this far from the reference's start, so
    #: the run begins with a tracking error (the funnel's transient; at most
    #: MAX_INITIAL_OFFSET_RAD a joint)
    initial_offset_rad: tuple[float, float, float] = (0.0, 0.0, 0.0)
    _fired: list[bool] = field(default_factory=list, repr=False)

    def __post_init__(self) -> None:
        offset = tuple(self.initial_offset_rad)
        if len(offset) != 3 or not all(math.isfinite(v) and abs(v) <= MAX_INITIAL_OFFSET_RAD
                                       for v in offset):
            raise ValueError(f'scenario initial_offset_rad = {offset!r}: must be 3 numbers '
                             f'of at most {MAX_INITIAL_OFFSET_RAD} rad')
        self.reset()

    def reset(self) -> None:
        self._fired = [False] * len(self.payloads)

    def external_torque(self, t: float) -> FloatArray:
        total = np.zeros(3)
        for step in self.torque_steps:
            total += step.torque(t)
        return total

    def update_payload(self, t: float, tip_x_m: float) -> tuple[bool, float]:
        """Fire due payload events; return (changed, total payload mass in kg)."""
        changed = False
        for k, ev in enumerate(self.payloads):
            if self._fired[k]:
                continue
            due = (ev.t_s is not None and t >= ev.t_s) or (
                ev.tip_x_below_m is not None and tip_x_m < ev.tip_x_below_m)
            if due:
                self._fired[k] = True
                changed = True
        return changed, self.payload_mass()

    def payload_mass(self) -> float:
        return float(sum(ev.mass_kg for ev, fired in zip(self.payloads, self._fired) if fired))

    def payload_position(self) -> tuple[float, float]:
        fired = [ev for ev, f in zip(self.payloads, self._fired) if f]
        return fired[-1].position_in_bucket_m if fired else (0.30, 0.05)

    @staticmethod
    def from_dict(data: Mapping[str, Any] | None, name: str = 'custom') -> "Scenario":
        """Build a scenario from a mapping.

        That is ``{"torque_steps": [{t_start_s, torque_Nm, duration_s}], "payloads": [...]}``.
        """
        data = dict(data or {})
        unknown = set(data) - {'torque_steps', 'payloads', 'name', 'initial_offset_rad'}
        if unknown:
            raise ValueError(f'scenario: unknown key(s) {sorted(unknown)}')
        steps = [TorqueStep(float(s['t_start_s']),
                            tuple(float(v) for v in s['torque_Nm']),  # type: ignore[arg-type]
                            float(s.get('duration_s', math.inf)))
                 for s in data.get('torque_steps', [])]
        loads = []
        for p in data.get('payloads', []):
            pos = tuple(float(v) for v in p.get('position_in_bucket_m', (0.30, 0.05)))
            loads.append(PayloadEvent(float(p['mass_kg']),
                                      None if p.get('t_s') is None else float(p['t_s']),
                                      None if p.get('tip_x_below_m') is None
                                      else float(p['tip_x_below_m']),
                                      pos))  # type: ignore[arg-type]
        offset = tuple(float(v) for v in data.get('initial_offset_rad', (0.0, 0.0, 0.0)))
        return Scenario(steps, loads, name=str(data.get('name', name)),
                        initial_offset_rad=offset)  # type: ignore[arg-type]
