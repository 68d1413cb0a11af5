#!/usr/bin/env python3
# SPDX-License-Identifier: Apache-2.0
"""Benchmark of the plant side of the closed loop: plant substeps and sensor samples.

    python scripts/bench_plant.py [--repeats 7] [--duration 20]

Runs the plant the way ``closed_loop.run_closed_loop`` does (``step`` every 5 ms, i.e.
5 substeps of 1 ms, and one ``Sensors.sample`` per step). The arm tracks sines of
0.25..0.5 rad about Q0 under a scalar P law at 100 Hz (a stand-in for the controller,
costing well under 1 µs per step), so it moves through the working range without
touching the end stops, as in a leveling run; a torque step and a tip-triggered payload
stay pending all run, so every per-substep check that a scenario costs is paid.
Prints, over ``--repeats`` runs, the median and the spread of

* the cost of one plant substep (µs), from ``step(t, x, u, 0.01)`` repeated;
* the cost of one substep with all three joints pressed into their end stops (µs);
* the cost of one sensor sample (µs);
* the plant realtime factor: simulated seconds per wall second of the plant and the
  sensors together, for a ``--duration`` s run;
* with ``--startup``: the start-up of the compiled kernels (exca_plant_sim/kernels.py) in
  fresh processes with an empty numba cache of their own (``NUMBA_CACHE_DIR``, a temporary
  folder): ``import numba``, the first compile of every kernel, then a second process
  loading them from that cache (the start-up of every later process).

The machine may be shared: only the median means anything. No assertion: speed
targets live here, not in the tests.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import statistics
import subprocess
import sys
import tempfile
import time

import numpy as np

from exca_plant_sim.plant import ExcavatorPlant
from exca_plant_sim.scenario import PayloadEvent, Scenario, TorqueStep
from exca_plant_sim.sensors import Sensors

Q0 = (0.3, -1.2, -1.0)
KP_V_PER_RAD = 8.0
SIGN = (1.0, -1.0, -1.0)      # +V raises the boom, crowds the arm, curls the bucket


def command(t: float, x: np.ndarray) -> np.ndarray:
    """P law (V) towards the reference sines, from the true joint angles."""
    ref = (Q0[0] + 0.25 * math.sin(0.8 * t), Q0[1] + 0.35 * math.sin(0.6 * t + 1.0),
           Q0[2] + 0.5 * math.sin(1.1 * t + 2.0))
    q = x[0:3].tolist()
    return np.array([max(-10.0, min(10.0, KP_V_PER_RAD * SIGN[i] * (ref[i] - q[i])))
                     for i in range(3)])


def make_plant() -> ExcavatorPlant:
    # tip x never goes below -10 m: the payload event stays pending for the whole run,
    # so the tip check is paid on every step (the worst case)
    scenario = Scenario(torque_steps=[TorqueStep(5.0, (1500.0, 300.0, 50.0), 5.0)],
                        payloads=[PayloadEvent(30.0, tip_x_below_m=-10.0)])
    return ExcavatorPlant(scenario=scenario)


def time_substeps(n_steps: int = 500) -> float:
    """µs per substep of ``step(t, x, u, 0.01)`` (10 substeps per call)."""
    plant = make_plant()
    x = plant.equilibrium(np.array(Q0))
    t0 = time.perf_counter()
    for k in range(n_steps):
        x = plant.step(0.01 * k, x, command(0.01 * k, x), 0.01)
    wall = time.perf_counter() - t0
    return 1e6 * wall / (10 * n_steps)


def time_substeps_on_stops(n_steps: int = 200) -> float:
    """µs per substep with every cylinder driven into its retracted end stop (-10 V)."""
    plant = make_plant()
    x = plant.equilibrium(np.array(Q0))
    u = np.full(3, -10.0)
    for k in range(300):                       # 3 s: every joint ends on its stop
        x = plant.step(0.01 * k, x, u, 0.01)
    t0 = time.perf_counter()
    for k in range(n_steps):
        x = plant.step(3.0 + 0.01 * k, x, u, 0.01)
    wall = time.perf_counter() - t0
    return 1e6 * wall / (10 * n_steps)


def time_sensors(n: int = 4000) -> float:
    """µs per ``Sensors.sample`` (with noise)."""
    plant = make_plant()
    sensors = Sensors(plant.kin, rng=np.random.default_rng(0))
    rng = np.random.default_rng(1)
    xs = []
    for _ in range(64):
        x = plant.equilibrium(np.array(Q0))
        x[0:3] = rng.uniform(plant.kin.q_lower, plant.kin.q_upper)
        xs.append(x)
    t0 = time.perf_counter()
    for k in range(n):
        sensors.sample(k * 0.005, xs[k & 63])
        if k & 63 == 63:
            sensors.reset()
    return 1e6 * (time.perf_counter() - t0) / n


def realtime_factor(duration_s: float) -> float:
    """Return simulated s per wall s of plant steps at 5 ms plus a sensor sample per step."""
    plant = make_plant()
    sensors = Sensors(plant.kin, rng=np.random.default_rng(0))
    x = plant.equilibrium(np.array(Q0))
    dt = sensors.period_s
    n = int(round(duration_s / dt))
    u = np.zeros(3)
    t0 = time.perf_counter()
    for k in range(n):
        t = k * dt
        sensors.sample(t, x)
        sensors.delivered(t)
        if k % 2 == 0:                         # the 100 Hz "controller"
            u = command(t, x)
        x = plant.step(t, x, u, dt)
    wall = time.perf_counter() - t0
    if not np.all(np.isfinite(x)):
        raise RuntimeError('the benchmark run diverged')
    return duration_s / wall


STARTUP = """
import json, time
t0 = time.perf_counter()
import numba
t1 = time.perf_counter()
from exca_plant_sim import kernels
print(json.dumps({"import_numba_s": t1 - t0, "warm_up_s": kernels.warm_up()}))
"""


def startup_times() -> tuple[dict, dict]:
    """Return (cold, warm): seconds of ``import numba`` and :func:`kernels.warm_up`.

    Cold in a process with an empty numba cache, warm in one with the cache the first wrote.
    """
    out = []
    with tempfile.TemporaryDirectory() as cache:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache)
        for _ in range(2):
            proc = subprocess.run([sys.executable, '-c', STARTUP], env=env, check=True,
                                  capture_output=True, text=True)
            out.append(json.loads(proc.stdout))
    return out[0], out[1]


def summary(name: str, values: list[float], unit: str) -> str:
    return (f'{name:<28s} median {statistics.median(values):9.2f} {unit}   '
            f'(min {min(values):.2f}, max {max(values):.2f}, n = {len(values)})')


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--repeats', type=int, default=7)
    ap.add_argument('--duration', type=float, default=20.0, help='simulated s per realtime run')
    ap.add_argument('--startup', action='store_true',
                    help="also time the kernels' first compile and cached start-up")
    args = ap.parse_args()
    sub = [time_substeps() for _ in range(args.repeats)]
    stop = [time_substeps_on_stops() for _ in range(args.repeats)]
    sen = [time_sensors() for _ in range(args.repeats)]
    rtf = [realtime_factor(args.duration) for _ in range(args.repeats)]
    print(summary('plant substep', sub, 'µs'))
    print(summary('plant substep on the stops', stop, 'µs'))
    print(summary('sensor sample', sen, 'µs'))
    print(summary(f'plant+sensors RTF ({args.duration:g} s)', rtf, 'x real time'))
    print(f"{'wall for the run':<28s} median {args.duration / statistics.median(rtf):9.3f} s")
    if args.startup:
        cold, warm = startup_times()
        print(f"{'import numba':<28s} {cold['import_numba_s']:9.2f} s (cached: "
              f"{warm['import_numba_s']:.2f} s)")
        print(f"{'kernels: first compile':<28s} {cold['warm_up_s']:9.2f} s")
        print(f"{'kernels: from the cache':<28s} {warm['warm_up_s']:9.2f} s")


if __name__ == '__main__':
    main()
