#!/usr/bin/env python3
# SPDX-License-Identifier: Apache-2.0
"""What a controller step costs on this machine at the least: the floor under the 0.2 ms bar.

    python scripts/step_floor.py [--steps 400] [--json PATH]

The bench's headline step time (``exca_eval bench``, ``controller_step_us``) paces the
steps as the node runs them: one step per 10 ms period, asleep in between. On this VM the
step then takes 3-4x its back-to-back time (docs/benchmarks.md, "The step as the node
runs it"). This script times the smallest pieces any Python step is made of, the same two
ways, so the figure a step cannot go below is measured rather than argued:

* ``empty call``: a Python function that does nothing;
* ``np.array(3 floats)``: one numpy call on three values;
* ``float loop``: 60 iterations of scalar float arithmetic with ``math.exp``;
* ``pin.crba`` and ``pin.crba + 2 pin.rnea``: Pinocchio's mass matrix and inverse
  dynamics of the packaged URDF, the calls C1's model terms make;
* ``PID step`` and ``C1 step``: the real controllers, on the inputs of a recorded
  closed-loop run (``evaluation.bench.record_closed_loop``), as the bench times them.

The controllers' per-joint arithmetic is numba-compiled
(exca_funnel_control/control/kernels.py; with ``NUMBA_DISABLE_JIT=1`` the same rows time
the plain-Python reference); what is left of a step is the Python around the kernels.
Two more rows show the floor of a step that is one compiled call:

* ``compiled kernel``: a numba function with the arithmetic of C1's step that is not
  Pinocchio's: six 36-node RBF networks (evaluation, adaptation and norm projection) and
  about 300 scalar operations with exponentials and tanh. It is *not* C1: it stands for
  its amount of work, done in a single kernel call;
* ``compiled kernel + pin + output``: the kernel, the three Pinocchio calls and one
  numpy array out, as a step fused into one compiled call would run.

Paced: ``--sleep-ms`` (default 9) asleep before each timed call; back to back: none.
Percentiles over ``--steps`` calls after 5 warm-up calls. No assertion: a benchmark,
not a test. The machine may be shared: judge by p50 and p99, not max.
"""
from __future__ import annotations

import argparse
import json
import math
from pathlib import Path
import platform
import sys
import time
from typing import Callable

import numpy as np
import pinocchio as pin

from exca_funnel_control.evaluation.bench import (
    machine_info,
    percentiles,
    record_closed_loop,
    time_controller,
    WARMUP_STEPS,
)
from exca_funnel_control.model.resources import urdf_path


def time_call(fn: Callable[[], object], steps: int, sleep_s: float) -> dict[str, float]:
    """p50 / p99 / max (µs) of ``fn()``, with ``sleep_s`` asleep before each call."""
    clock = time.perf_counter_ns
    times = []
    for _ in range(steps + WARMUP_STEPS):
        if sleep_s > 0.0:
            time.sleep(sleep_s)
        t0 = clock()
        fn()
        times.append(clock() - t0)
    return percentiles(np.asarray(times[WARMUP_STEPS:], dtype=float) * 1e-3)


def _pieces() -> dict[str, Callable[[], object]]:
    model = pin.buildModelFromUrdf(str(urdf_path()))
    data = model.createData()
    q, v, a = np.array([0.3, -1.2, -1.0]), np.zeros(3), np.zeros(3)
    values = [0.1, 0.2, 0.3]

    def float_loop() -> float:
        s = 0.0
        for k in range(60):
            s += math.exp(-0.01 * k) * 1.0001
        return s

    def pin_three() -> None:
        pin.crba(model, data, q)
        pin.rnea(model, data, q, v, a)
        pin.rnea(model, data, q, v, a)

    pieces: dict[str, Callable[[], object]] = {
        'empty call': lambda: None,
        'np.array(3 floats)': lambda: np.array(values),
        'float loop': float_loop,
        'pin.crba': lambda: pin.crba(model, data, q),
        'pin.crba + 2 pin.rnea': pin_three,
    }
    kernel = _compiled_kernel()
    if kernel is not None:
        pieces['compiled kernel'] = kernel

        def compiled_step() -> np.ndarray:
            pin_three()
            kernel()
            return np.array(values)
        pieces['compiled kernel + pin + output'] = compiled_step
    return pieces


def _compiled_kernel() -> Callable[[], object] | None:
    """Return a numba stand-in for the non-Pinocchio arithmetic of C1's step, or None."""
    try:
        from numba import njit
    except ImportError:
        return None

    @njit(cache=False)
    def kernel(x, W, eps, X, rz, gw, leak, w_max, axis, out):    # pragma: no cover
        n = W.shape[0]
        g0, g1 = np.empty(6), np.empty(6)
        for i in range(n):                      # evaluate: 12 exponentials per network
            for k in range(6):
                d0, d1 = x[i, 0] - axis[k], x[i, 1] - axis[k]
                g0[k], g1[k] = math.exp(-d0 * d0), math.exp(-d1 * d1)
            s = 0.0
            for k in range(36):
                X[i, k] = g0[k // 6] * g1[k % 6]
                s += W[i, k] * X[i, k]
            out[i] = s + eps[i]
        acc = 0.0                               # the backstepping's scalar work
        for j in range(3):
            for k in range(20):
                acc += (math.tanh(0.01 * k + x[j, 0]) * 1.0001
                        + math.exp(-0.1 * k) / (1.0 + x[j, 1] ** 2))
        for i in range(n):                      # adapt, then project onto ||W|| <= w_max
            norm2 = 0.0
            for k in range(36):
                W[i, k] = (W[i, k] + gw[i] * rz[i] * X[i, k]) * leak[i]
                norm2 += W[i, k] * W[i, k]
            if norm2 > w_max[i] ** 2:
                f = w_max[i] / math.sqrt(norm2)
                for k in range(36):
                    W[i, k] *= f
        return acc

    rng = np.random.default_rng(0)
    n = 6
    args = (rng.random((n, 2)), np.zeros((n, 36)), np.zeros(n), np.zeros((n, 36)),
            rng.random(n), np.full(n, 0.01), np.full(n, 0.99), np.full(n, 20.0),
            np.linspace(-2.5, 2.5, 6), np.zeros(n))
    kernel(*args)                               # compile now, not in the timing
    return lambda: kernel(*args)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--steps', type=int, default=400, help='timed calls per row')
    parser.add_argument('--sleep-ms', type=float, default=9.0,
                        help='asleep before each paced call (ms)')
    parser.add_argument('--json', type=Path, help='also write the table here')
    args = parser.parse_args(argv)
    sleep_s = args.sleep_ms * 1e-3
    rows: dict[str, dict[str, dict[str, float]]] = {}
    for name, fn in _pieces().items():
        rows[name] = {'paced': time_call(fn, args.steps, sleep_s),
                      'back_to_back': time_call(fn, 10 * args.steps, 0.0)}
    recording = record_closed_loop(args.steps * 0.01 + 0.1)
    for kind in ('PID', 'C1'):
        rows[f'{kind} step'] = {'paced': time_controller(kind, recording, paced=True),
                                'back_to_back': time_controller(kind, recording, paced=False)}
    width = max(map(len, rows))
    print(f"{'piece':{width}}  paced p50 / p99 (µs)   back to back p50 / p99 (µs)")
    for name, r in rows.items():
        p, h = r['paced'], r['back_to_back']
        print(f"{name:{width}}  {p['p50']:8.1f} / {p['p99']:7.1f}     "
              f"{h['p50']:8.1f} / {h['p99']:7.1f}")
    if args.json:
        machine = machine_info()
        machine['python_implementation'] = platform.python_implementation()
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps({'rows': rows, 'sleep_ms': args.sleep_ms,
                                         'machine': machine}, indent=2) + '\n')
    return 0


if __name__ == '__main__':
    sys.exit(main())
