# SPDX-License-Identifier: Apache-2.0
"""Tracking metrics in the layout of the paper's Table 2 (degrees).

Errors are the *true* joint angle minus the reference (never the controller's estimate),
taken from the funnel's start on.
"""
from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from exca_funnel_control.model.params import JOINT_LABELS

FloatArray = NDArray[np.float64]


def joint_error_stats(err_rad: FloatArray) -> dict[str, dict[str, float]]:
    """Per joint: max |e|, mean |e|, std of e and RMS, all in degrees. ``err_rad`` (N, 3)."""
    e = np.degrees(np.asarray(err_rad, dtype=float))
    out = {}
    for j, label in enumerate(JOINT_LABELS):
        col = e[:, j]
        out[label] = {'max_abs_deg': float(np.max(np.abs(col))),
                      'mean_abs_deg': float(np.mean(np.abs(col))),
                      'std_deg': float(np.std(col)),
                      'rms_deg': float(math.sqrt(np.mean(col * col)))}
    return out


def metrics_record(controller: str, scenario: str, seed: int, duration_s: float,
                   err_rad: FloatArray, F1_rad: FloatArray, volts: FloatArray,
                   wall_s: float) -> dict[str, Any]:
    """Return the metrics object of ``exca_eval run`` / ``compare`` (docs/results.md).

    ``funnel_breaches`` counts control steps in which any joint's |e1| >= F1 of C1's funnel
    (or e1 is not finite).
    ``valve_travel_V_per_s`` is the summed absolute command change per second, all valves.
    """
    v = np.asarray(volts, dtype=float)
    travel = float(np.sum(np.abs(np.diff(v, axis=0)))) / duration_s if len(v) > 1 else 0.0
    # "not inside" rather than ">=": a NaN error (a diverged run) counts as a breach
    breaches = int(np.sum(np.any(~(np.abs(err_rad) < F1_rad), axis=1)))
    return {'controller': controller, 'scenario': scenario, 'seed': int(seed),
            'duration_s': float(duration_s), 'joints': joint_error_stats(err_rad),
            'funnel_breaches': breaches, 'valve_travel_V_per_s': travel,
            'max_abs_voltage_V': float(np.max(np.abs(v))) if v.size else 0.0,
            'wall_s': float(wall_s),
            'realtime_factor': float(duration_s / wall_s) if wall_s > 0 else math.inf}


def table_markdown(records: list[dict[str, Any]],
                   joints: tuple[str, ...] = ('boom', 'arm')) -> str:
    """Return the paper's Table 2 layout.

    Per joint and controller, max |e|, mean |e|, std (deg).
    """
    lines = ['| joint | controller | max abs error (deg) | mean abs error (deg) '
             '| std of error (deg) | RMS (deg) | breaches |',
             '|---|---|---|---|---|---|---|']
    for joint in joints:
        for r in records:
            s = r['joints'][joint]
            lines.append(f"| {joint} | {r['controller']} | {s['max_abs_deg']:.4f} | "
                         f"{s['mean_abs_deg']:.4f} | {s['std_deg']:.4f} | {s['rms_deg']:.4f} | "
                         f"{r['funnel_breaches']} |")
    return '\n'.join(lines) + '\n'
