#!/usr/bin/env python3
# SPDX-License-Identifier: Apache-2.0
"""Cost of each plant effect (exca_plant_sim.effects): plant substep time, effect by effect.

    python scripts/bench_effects.py [--repeats 5]

Runs the plant as scripts/bench_plant.py does (``step(t, x, u, 0.01)`` under its P law,
10 substeps a call) with one effect on at a time, then with all of them, and prints the
median µs per substep and its ratio to the default plant (the cases interleaved). The machine
may be shared: only the medians mean anything. No assertion.
"""
from __future__ import annotations

import argparse
from pathlib import Path
import statistics
import sys
import time

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_plant import command, Q0  # noqa: E402

from exca_plant_sim.effects import PlantEffects  # noqa: E402
from exca_plant_sim.plant import ExcavatorPlant  # noqa: E402

EFFECTS: dict[str, PlantEffects] = {
    'default (no effect)': PlantEffects(),
    'rod_edge_ratio 1.0': PlantEffects(rod_edge_ratio=1.0),
    'spool_tau_s 25 ms': PlantEffects(spool_tau_s=(0.025,) * 3),
    'hose volume': PlantEffects(hose_volume_m3=(3e-4,) * 3),
    'CoM shift': PlantEffects(com_shift_x_m=(0.1,) * 3),
    'coulomb_scale 2 (tanh)': PlantEffects(coulomb_scale=2.0),
    'edge gains': PlantEffects(edge_gain_PA=(1.25,) * 3, edge_gain_AT=(0.75,) * 3),
    'deadband asymmetry': PlantEffects(deadband_asymmetry=(0.5,) * 3),
    'flow_max 30 L/min': PlantEffects(flow_max_lpm=(30.0,) * 3),
    'second-order spool': PlantEffects(spool_model='second_order', spool_wn_hz=10.0),
    'spool rate limit': PlantEffects(spool_rate_V_per_s=400.0),
    'LuGre friction': PlantEffects(friction_law='lugre', coulomb_scale=2.0),
    'air 1 %': PlantEffects(air_fraction=0.01),
    'pump 40 L/min': PlantEffects(pump_flow_lpm=40.0),
}


def time_substeps(effects: PlantEffects, n_steps: int = 300) -> float:
    plant = ExcavatorPlant(effects=effects)
    x = plant.equilibrium(np.array(Q0))
    t0 = time.perf_counter()
    for k in range(n_steps):
        x = plant.step(0.01 * k, x, command(0.01 * k, x), 0.01)
    return 1e6 * (time.perf_counter() - t0) / (10 * n_steps)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--repeats', type=int, default=5)
    args = ap.parse_args()
    all_on = PlantEffects(**{k: v for fx in EFFECTS.values() for k, v in fx.changed().items()})
    cases = {**EFFECTS, 'all of them': all_on}
    times: dict[str, list[float]] = {name: [] for name in cases}
    for _ in range(args.repeats):             # interleaved: a stall hits every case alike
        for name, fx in cases.items():
            times[name].append(time_substeps(fx))
    base = statistics.median(times['default (no effect)'])
    for name, ts in times.items():
        med = statistics.median(ts)
        print(f'{name:<26s} {med:7.2f} µs/substep  x{med / base:4.2f}', flush=True)


if __name__ == '__main__':
    main()
