# SPDX-License-Identifier: Apache-2.0
r"""A machine bridge that exchanges samples and commands at its own rate.

A real machine (or a bench emulator) is reached through a bridge: a fieldbus or a
driver loop that, every period :math:`T_b`, reads the sensors, publishes them and writes
to the valve amplifiers the newest command it has *received*. Commands are therefore
held (zero-order hold) on the bridge's ticks :math:`t_k = k T_b`, and a command issued
at :math:`t_c` reaches the valves at the first tick at or after
:math:`t_c + T_{tr}` (``transport_s``, the time it takes to get to the bridge). With
sensors sampled on the same ticks and a controller that answers each sample at once, a
transport of any length in :math:`(0, T_b]` makes every command act one bridge period
late, which is what a loop closed over DDS through a 100 Hz bridge sees.

The sensors' own rate (:class:`~exca_plant_sim.sensors.SensorSettings` ``rate_hz``) is
the bridge's sample rate: :func:`bridge_sensor_settings` sets it.
"""
from __future__ import annotations

import collections
import dataclasses
from dataclasses import dataclass
import math

import numpy as np
from numpy.typing import NDArray

from exca_plant_sim.sensors import SensorSettings

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class BridgeSettings:
    """Rate and command transport of the bridge (module docstring)."""

    rate_hz: float = 100.0          # Hz: samples out and commands in (the emulator's 100 Hz)
    transport_s: float = 0.001      # s: controller -> bridge; > 0 makes a command one tick late

    def __post_init__(self) -> None:
        if not (math.isfinite(self.rate_hz) and 1.0 <= self.rate_hz <= 1000.0):
            raise ValueError(f'rate_hz = {self.rate_hz!r}: must be in [1, 1000] Hz')
        if not (math.isfinite(self.transport_s) and 0.0 <= self.transport_s <= 1.0):
            raise ValueError(f'transport_s = {self.transport_s!r}: must be in [0, 1] s')

    @property
    def period_s(self) -> float:
        return 1.0 / self.rate_hz


def bridge_sensor_settings(sensors: SensorSettings,
                           bridge: BridgeSettings | None) -> SensorSettings:
    """``sensors`` sampled at the bridge's rate (unchanged without a bridge)."""
    if bridge is None:
        return sensors
    return dataclasses.replace(sensors, rate_hz=bridge.rate_hz)


class CommandHold:
    """The command the valves hold: latched on the bridge's ticks (module docstring)."""

    def __init__(self, settings: BridgeSettings) -> None:
        self.settings = settings
        self._pending: collections.deque[tuple[float, FloatArray]] = collections.deque()
        self._held = np.zeros(3)
        self._next_tick = 0.0
        self._k = 0

    def issue(self, t: float, u: FloatArray) -> None:
        """Take the command ``u`` (V) the controller sent at ``t`` (s)."""
        self._pending.append((t + self.settings.transport_s, np.array(u, dtype=float)))

    def held(self, t: float) -> FloatArray:
        """Return the command the valves get at ``t`` (s).

        The newest one that had arrived at the last tick at or before ``t``.
        """
        period = self.settings.period_s
        while self._next_tick <= t + 1e-9:
            tick = self._next_tick
            while self._pending and self._pending[0][0] <= tick + 1e-9:
                self._held = self._pending.popleft()[1]
            self._k += 1
            self._next_tick = self._k * period
        return self._held
