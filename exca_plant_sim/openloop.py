# SPDX-License-Identifier: Apache-2.0
"""Open-loop runs of the plant alone (``exca_eval open-loop``)."""
from __future__ import annotations

import math
from typing import Any

import numpy as np

from exca_plant_sim.plant import ExcavatorPlant
from exca_plant_sim.sensors import Sensors, SensorSettings


def run_open_loop(q0: np.ndarray, volts: np.ndarray, duration_s: float, seed: int = 0,
                  noise: bool = True, plant: ExcavatorPlant | None = None,
                  sensor_settings: SensorSettings | None = None) -> dict[str, Any]:
    """Start at rest at ``q0`` (rad), hold ``volts`` (V) from t = 0 for ``duration_s``.

    Returns lists sampled at the sensor rate: ``t`` (s), true ``q`` (rad), ``qd``
    (rad/s), ``q_measured`` (rad, from the noisy strokes), true ``pressures_Pa`` and
    the ``volts`` the valves received (after the +-10 V limit).
    """
    if not (math.isfinite(duration_s) and duration_s > 0.0):
        raise ValueError(f'duration = {duration_s!r}: must be finite and > 0 s')
    plant = plant or ExcavatorPlant()
    settings = sensor_settings or SensorSettings(noise=noise)
    if settings.noise != noise:
        settings = SensorSettings(**{**settings.__dict__, 'noise': noise})
    sensors = Sensors(plant.kin, settings, np.random.default_rng(seed))
    x = plant.equilibrium(np.asarray(q0, dtype=float))
    u = plant.saturate(np.asarray(volts, dtype=float))
    dt = sensors.period_s
    n = int(round(duration_s / dt))
    out: dict[str, list] = {'t': [], 'q': [], 'qd': [], 'q_measured': [], 'pressures_Pa': [],
                            'volts': []}
    t = 0.0
    for k in range(n + 1):
        t = k * dt
        m = sensors.sample(t, x)
        out['t'].append(t)
        out['q'].append(x[0:3].tolist())
        out['qd'].append(x[3:6].tolist())
        out['q_measured'].append(m.q.tolist())
        out['pressures_Pa'].append(x[6:12].tolist())
        out['volts'].append(u.tolist())
        if k < n:
            x = plant.step(t, x, u, dt)
    return out
