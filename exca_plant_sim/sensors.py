# SPDX-License-Identifier: Apache-2.0
r"""Bench sensors: cable stroke sensors turned into joint angles, and pressure sensors.

The bench measures cylinder strokes (NS-WY06 cable sensors, +-0.5 mm) and chamber
pressures (RPT8200, +-0.07 MPa) and computes joint angles by inverting y(q) (the paper,
section 5). The datasheet "+-" figures are read as 3-sigma bounds of a Gaussian,
truncated at the bound: sigma = 0.167 mm and 0.023 MPa. Samples are taken at
``rate_hz`` and held; each is delivered ``latency_s`` after it was taken.

Installation errors, all off by default: a stroke sensor's resolution
``stroke_resolution_m`` (the measured stroke, noise included, is rounded to a multiple
of it, as a counter or an ADC does: 0.05 mm for the bench emulator's), and each pressure
transducer's gain error and offset, :math:`p_m = k\,p + p_{off} + n` (a 4-20 mA
transducer's datasheet gives its zero and span errors separately, e.g. +-0.5 % FS each).
All randomness comes from the ``numpy.random.Generator`` handed in.

The true strokes and their inversion to angles use the kinematics tables
(:meth:`~exca_funnel_control.model.kinematics.CylinderKinematics.length_and_arm`): within
1e-12 m and 1e-10 rad of the exact formulas, far below the sensor noise. The noise is
drawn as one standard-normal vector per sample (strokes first, then pressures), the
same numbers ``Generator.normal`` would give.
"""
from __future__ import annotations

import collections
from dataclasses import dataclass
import math

import numpy as np
from numpy.typing import NDArray

from exca_funnel_control.model.kinematics import CylinderKinematics

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class SensorSettings:
    """Sensor rates and noise; see the module docstring for the sources."""

    rate_hz: float = 200.0
    stroke_noise_m: float = 0.5e-3       # +- bound (3 sigma) of the stroke noise
    pressure_noise_Pa: float = 0.07e6    # +- bound (3 sigma) of the pressure noise
    latency_s: float = 0.0
    noise: bool = True
    stroke_resolution_m: float = 0.0     # m: quantization step of the strokes; 0: off
    # per chamber (boom cap, boom rod, arm cap, arm rod, bucket cap, bucket rod)
    pressure_offset_Pa: tuple[float, ...] = (0.0,) * 6   # Pa: transducer zero error
    pressure_gain: tuple[float, ...] = (1.0,) * 6        # transducer span factor

    def __post_init__(self) -> None:
        if not (math.isfinite(self.rate_hz) and 1.0 <= self.rate_hz <= 10000.0):
            raise ValueError(f'rate_hz = {self.rate_hz!r}: must be in [1, 10000]')
        for name in ('stroke_noise_m', 'pressure_noise_Pa', 'latency_s', 'stroke_resolution_m'):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0.0):
                raise ValueError(f'{name} = {v!r}: must be finite and >= 0')
        for name, lo, hi in (('pressure_offset_Pa', -5.0e6, 5.0e6), ('pressure_gain', 0.5, 1.5)):
            try:
                v = tuple(float(x) for x in getattr(self, name))
            except TypeError as exc:
                raise ValueError(f'{name} = {getattr(self, name)!r}: must be 6 numbers') from exc
            if len(v) != 6 or not all(math.isfinite(x) and lo <= x <= hi for x in v):
                raise ValueError(f'{name} = {v!r}: must be 6 numbers in [{lo:g}, {hi:g}]')
            object.__setattr__(self, name, v)


@dataclass(frozen=True)
class Measurement:
    """One sensor sample: taken at ``t`` (s)."""

    t: float
    q: FloatArray            # joint angles from the strokes, rad
    pressures: FloatArray    # 6 chamber pressures, Pa
    strokes: FloatArray      # measured strokes, m


class Sensors:
    """Sampling, noise and latency of the bench's sensors."""

    def __init__(self, kin: CylinderKinematics, settings: SensorSettings | None = None,
                 rng: np.random.Generator | None = None) -> None:
        self.kin = kin
        self.settings = settings or SensorSettings()
        self.rng = rng if rng is not None else np.random.default_rng(0)
        self._queue: collections.deque[tuple[float, Measurement]] = collections.deque()
        self._latest: Measurement | None = None
        self._len_arm = kin.evaluators()
        self._angle_of_stroke = kin.angle_of_stroke_fns()
        self._l_min = tuple(kin.l_retracted_m.tolist())
        self._transducer = (any(o != 0.0 for o in self.settings.pressure_offset_Pa)
                            or any(k != 1.0 for k in self.settings.pressure_gain))

    @property
    def period_s(self) -> float:
        return 1.0 / self.settings.rate_hz

    def sample(self, t: float, x: FloatArray) -> Measurement:
        """Take a sample of the plant state ``x`` at time ``t`` and queue it for delivery."""
        s = self.settings
        xs = np.asarray(x, dtype=float)[0:12].tolist()
        f1, f2, f3 = self._len_arm
        l1, l2, l3 = self._l_min
        y = [f1(xs[0])[0] - l1, f2(xs[1])[0] - l2, f3(xs[2])[0] - l3]
        p = xs[6:12]
        if self._transducer:
            p = [k * pi + o for pi, k, o in zip(p, s.pressure_gain, s.pressure_offset_Pa)]
        if s.noise and (s.stroke_noise_m > 0.0 or s.pressure_noise_Pa > 0.0):
            # clip(rng.normal(0, bound / 3, n), -bound, bound) for the strokes (n = 3), then
            # the pressures (n = 6), none drawn for a zero bound: one draw, same numbers
            by, bp = s.stroke_noise_m, s.pressure_noise_Pa
            ny = 3 if by > 0.0 else 0
            z = self.rng.standard_normal(ny + (6 if bp > 0.0 else 0)).tolist()
            if ny:
                sy = by / 3.0
                y = [yi + min(max(sy * zi, -by), by) for yi, zi in zip(y, z[:3])]
            if bp > 0.0:
                sp = bp / 3.0
                p = [pi + min(max(sp * zi, -bp), bp) for pi, zi in zip(p, z[ny:])]
        res = s.stroke_resolution_m
        if res > 0.0:
            y = [res * round(yi / res) for yi in y]
        a1, a2, a3 = self._angle_of_stroke
        m = Measurement(t=t, q=np.array([a1(y[0]), a2(y[1]), a3(y[2])]), pressures=np.array(p),
                        strokes=np.array(y))
        self._queue.append((t + s.latency_s, m))
        return m

    def delivered(self, t: float) -> Measurement | None:
        """Return the newest sample delivered by ``t`` (None before the first)."""
        while self._queue and self._queue[0][0] <= t + 1e-12:
            self._latest = self._queue.popleft()[1]
        return self._latest

    def reset(self) -> None:
        self._queue.clear()
        self._latest = None
