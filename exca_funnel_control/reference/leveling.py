# SPDX-License-Identifier: Apache-2.0
r"""The leveling ("flat ground") reference of the paper's experiments.

The bucket tip moves along a straight line at constant height with a constant bucket
angle (docs/model.md): z = -0.9 m below the boom pivot, q1 + q2 + q3 = -120 deg, x from
2.4 m to 1.5 m and back. The path parameter follows a septic (7th-order) rest-to-rest
time scaling,

.. math:: s(\tau) = 35\tau^4 - 84\tau^5 + 70\tau^6 - 20\tau^7,\quad \tau = (t - t_0)/T,

whose speed, acceleration and jerk vanish at both ends, so the joint reference is smooth
to the third derivative the backstepping chain asks for. Joint angles come from
:func:`~exca_funnel_control.model.kinematics.inverse_kinematics`; their path derivatives by
central differences in s (the IK is analytic, so a step of 1e-3 in s is exact to 1e-9).
"""
from __future__ import annotations

from dataclasses import dataclass
import math

import numpy as np
from numpy.typing import NDArray

from exca_funnel_control.model.kinematics import inverse_kinematics
from exca_funnel_control.model.types import Reference

FloatArray = NDArray[np.float64]

LINK_LENGTHS = (1.806, 1.151, 0.535)


def septic(tau: float) -> tuple[float, float, float, float]:
    """s, ds/dtau, d2s/dtau2, d3s/dtau3 of the rest-to-rest septic on tau in [0, 1]."""
    t = min(max(tau, 0.0), 1.0)
    s = t ** 4 * (35 - 84 * t + 70 * t * t - 20 * t ** 3)
    if tau <= 0.0 or tau >= 1.0:
        return s, 0.0, 0.0, 0.0
    ds = 140 * t ** 3 * (1 - t) ** 3
    dds = 420 * t ** 2 * (1 - t) ** 2 * (1 - 2 * t)
    ddds = 840 * t * (1 - t) * (5 * t * t - 5 * t + 1)
    return s, ds, dds, ddds


@dataclass(frozen=True)
class LevelingPass:
    """Repeated leveling strokes: hold, out (x_start -> x_end), hold, back, ...

    Parameters are SI (m, rad, s). ``stroke_s`` is the duration of one stroke,
    ``dwell_s`` the rest before each stroke.
    """

    x_start_m: float = 2.4
    x_end_m: float = 1.5
    z_m: float = -0.9
    bucket_angle_rad: float = math.radians(-120.0)
    stroke_s: float = 4.0
    dwell_s: float = 1.0
    link_lengths: tuple[float, float, float] = LINK_LENGTHS

    def __post_init__(self) -> None:
        if not (self.stroke_s > 0.0 and self.dwell_s >= 0.0):
            raise ValueError('LevelingPass: stroke_s must be > 0 and dwell_s >= 0')
        for x in (self.x_start_m, self.x_end_m):
            inverse_kinematics(x, self.z_m, self.bucket_angle_rad, self.link_lengths)

    @property
    def q_start(self) -> FloatArray:
        return self._q_of_s(0.0)

    def _x_of_s(self, s: float) -> float:
        return self.x_start_m + (self.x_end_m - self.x_start_m) * s

    def _q_of_s(self, s: float) -> FloatArray:
        return inverse_kinematics(self._x_of_s(s), self.z_m, self.bucket_angle_rad,
                                  self.link_lengths)

    def _path(self, t: float) -> tuple[float, float, float, float]:
        """Path parameter s in [0, 1] (0 = x_start) and its time derivatives."""
        period = 2.0 * (self.dwell_s + self.stroke_s)
        tc = t % period if t >= 0.0 else 0.0
        if tc < self.dwell_s:
            return 0.0, 0.0, 0.0, 0.0
        tc -= self.dwell_s
        if tc < self.stroke_s:
            s, ds, dds, ddds = septic(tc / self.stroke_s)
            T = self.stroke_s
            return s, ds / T, dds / T ** 2, ddds / T ** 3
        tc -= self.stroke_s
        if tc < self.dwell_s:
            return 1.0, 0.0, 0.0, 0.0
        tc -= self.dwell_s
        s, ds, dds, ddds = septic(tc / self.stroke_s)
        T = self.stroke_s
        return 1.0 - s, -ds / T, -dds / T ** 2, -ddds / T ** 3

    def sample(self, t: float) -> Reference:
        """Joint reference at time ``t`` (s) since the pass began."""
        s, sd, sdd, sddd = self._path(t)
        if sd == 0.0 and sdd == 0.0 and sddd == 0.0:        # a dwell: at rest
            return Reference.hold(self._q_of_s(s))
        hs = 1e-3
        m2, m1, p0, p1, p2 = (self._q_of_s(s + k * hs).tolist() for k in (-2, -1, 0, 1, 2))
        q, qd, qdd, qddd = [], [], [], []
        for i in range(3):                                   # per joint, in floats
            q_s = (p1[i] - m1[i]) / (2 * hs)
            q_ss = (p1[i] - 2 * p0[i] + m1[i]) / hs ** 2
            q_sss = (p2[i] - 2 * p1[i] + 2 * m1[i] - m2[i]) / (2 * hs ** 3)
            q.append(p0[i])
            qd.append(q_s * sd)
            qdd.append(q_ss * sd ** 2 + q_s * sdd)
            qddd.append(q_sss * sd ** 3 + 3 * q_ss * sd * sdd + q_s * sddd)
        return Reference(q=np.array(q), qd=np.array(qd), qdd=np.array(qdd), qddd=np.array(qddd))

    def waypoints(self, duration_s: float, dt: float = 0.1
                  ) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        """Return samples (t, q, qd, qdd) every ``dt`` s, for a JointTrajectory message."""
        ts = np.arange(0.0, duration_s + 1e-9, dt)
        refs = [self.sample(float(t)) for t in ts]
        return (ts, np.array([r.q for r in refs]), np.array([r.qd for r in refs]),
                np.array([r.qdd for r in refs]))
