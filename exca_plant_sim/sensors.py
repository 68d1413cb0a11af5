"""Bench sensors: cable stroke sensors turned into joint angles, and pressure sensors.

The bench measures cylinder strokes (NS-WY06 cable sensors, +-0.5 mm) and chamber
pressures (RPT8200, +-0.07 MPa) and computes joint angles by inverting y(q) (the paper,
section 5). The datasheet "+-" figures are read as 3-sigma bounds of a Gaussian,
truncated at the bound: sigma = 0.167 mm and 0.023 MPa. Samples are taken at
``rate_hz`` and held; each is delivered ``latency_s`` after it was taken.
All randomness comes from the ``numpy.random.Generator`` handed in.
"""
from __future__ import annotations

import collections
import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from exca_funnel_control.kinematics import CylinderKinematics

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class SensorSettings:
    """Sensor rates and noise; see the module docstring for the sources."""

    rate_hz: float = 200.0
    stroke_noise_m: float = 0.5e-3       # +- bound (3 sigma) of the stroke noise
    pressure_noise_Pa: float = 0.07e6    # +- bound (3 sigma) of the pressure noise
    latency_s: float = 0.0
    noise: bool = True

    def __post_init__(self) -> None:
        if not (math.isfinite(self.rate_hz) and 1.0 <= self.rate_hz <= 10000.0):
            raise ValueError(f"rate_hz = {self.rate_hz!r}: must be in [1, 10000]")
        for name in ("stroke_noise_m", "pressure_noise_Pa", "latency_s"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0.0):
                raise ValueError(f"{name} = {v!r}: must be finite and >= 0")


@dataclass(frozen=True)
class Measurement:
    """One sensor sample: taken at ``t`` (s)."""

    t: float
    q: FloatArray            # joint angles from the strokes, rad
    pressures: FloatArray    # 6 chamber pressures, Pa
    strokes: FloatArray      # measured strokes, m


def _bounded_gauss(rng: np.random.Generator, bound: float, size: int) -> FloatArray:
    if bound <= 0.0:
        return np.zeros(size)
    return np.clip(rng.normal(0.0, bound / 3.0, size), -bound, bound)


class Sensors:
    """Sampling, noise and latency of the bench's sensors."""

    def __init__(self, kin: CylinderKinematics, settings: SensorSettings | None = None,
                 rng: np.random.Generator | None = None) -> None:
        self.kin = kin
        self.settings = settings or SensorSettings()
        self.rng = rng if rng is not None else np.random.default_rng(0)
        self._queue: collections.deque[tuple[float, Measurement]] = collections.deque()
        self._latest: Measurement | None = None

    @property
    def period_s(self) -> float:
        return 1.0 / self.settings.rate_hz

    def sample(self, t: float, x: FloatArray) -> Measurement:
        """Take a sample of the plant state ``x`` at time ``t`` and queue it for delivery."""
        s = self.settings
        y = self.kin.strokes(x[0:3])
        p = np.array(x[6:12], dtype=float)
        if s.noise:
            y = y + _bounded_gauss(self.rng, s.stroke_noise_m, 3)
            p = p + _bounded_gauss(self.rng, s.pressure_noise_Pa, 6)
        m = Measurement(t=t, q=self.kin.angles_from_strokes(y), pressures=p, strokes=y)
        self._queue.append((t + s.latency_s, m))
        return m

    def delivered(self, t: float) -> Measurement | None:
        """The newest sample whose delivery time is not after ``t`` (None before the first)."""
        while self._queue and self._queue[0][0] <= t + 1e-12:
            self._latest = self._queue.popleft()[1]
        return self._latest

    def reset(self) -> None:
        self._queue.clear()
        self._latest = None
