# SPDX-License-Identifier: Apache-2.0
"""Parity: the same run in-process and over DDS gives the same metrics, within what DDS adds.

The in-process run is ``closed_loop.evaluate`` (controller, scenario, seed, duration); the
DDS run is the demo's machinery (``exca_funnel_control.evaluation.demo.run_demo``):
``plant_sim`` and ``funnel_controller`` as two processes on the simulated clock at realtime
factor 1 (the controller ticks on /clock, so a loaded machine slows the run rather than skews
the loop), same plant deviation, scenario, seed and reference (the trajectory starts on a control
instant; errors are taken at the true states nearest each control instant).

What cannot be the same, and the tolerance that follows
--------------------------------------------------------
* **Delay.** In-process the controller reads the sample taken at its step and the plant
  gets the command at once. Over DDS the newest sample may be up to one sensor period
  (5 ms) old and the plant applies a command at its next period (<= 5 ms later): up to one
  control period (10 ms) of loop delay, more when a process is late on a busy machine.
* **Noise draws.** The plant node uses the same seed, but it draws noise from its own
  start, while the nodes connect and the controller holds; the run's draws are therefore
  a different realization of the same noise.
* The DDS run starts from a settled hold at the start pose, the in-process one at rest
  there; the reference is the quintic through the waypoints (every 50 ms, with velocities
  and accelerations), in-process the analytic leveling pass.

The first two are measured, not guessed: the in-process run is repeated with the command
applied 0, 1 and 2 control periods late (a wrapper around the controller ``evaluate``
builds) and with seeds 0, 1 and 2, and every statistic of the DDS run must lie within the
envelope of those nine runs, widened by ``REL`` (relative) and ``ABS_DEG`` for the third
point. The envelope follows the controller under test: it is wide for a controller that
is sensitive to delay (the PID baseline's boom, in a limit cycle, goes from 6.8 to 13 deg
max |e| with two periods of delay) and narrow for one that is not.
"""
from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import numpy as np
import pytest

pytest.importorskip('rclpy')

from exca_funnel_control.control.factory import make_controller  # noqa: E402
from exca_funnel_control.evaluation import closed_loop  # noqa: E402
from exca_funnel_control.evaluation.demo import DemoOptions, run_demo  # noqa: E402
from exca_funnel_control.model.params import JOINT_LABELS  # noqa: E402

# real-time ROS processes: run apart from the other tests, one at a time (pytest.ini, "serial")
pytestmark = pytest.mark.serial

#: The controller compared. The default C1 is still being tuned (it may breach its
#: funnel, which latches 0 V over DDS and ends the comparison); switch to C1 once it
#: tracks, as in test_two_process.py.
CONTROLLER = 'PID'
SCENARIO = 'nominal'
SEED = 0
DURATION_S = 10.0            # one leveling pass, out and back
DELAYS = (0, 1, 2)           # control periods of command delay in the in-process envelope
SEEDS = (0, 1, 2)
REL = 0.2                    # relative widening of the envelope
ABS_DEG = 0.02               # absolute widening (deg): the quantisation of a noisy max
STATS = ('max_abs_deg', 'mean_abs_deg', 'rms_deg')
#: The node's valve watchdog (a fail-safe the in-process loop does not have) is off: it
#: has tripped on the PID's saturated boom command over DDS ("+10 V for 0.265 s but
#: moved only 0.0001 rad") where the in-process run, checked with the same rule, passes.
CONTROLLER_PARAMS = {'monitor.valve_watchdog_V': 0.0}


class _CommandLate:
    """A controller whose command reaches the plant ``periods`` control steps late."""

    def __init__(self, inner: Any, periods: int) -> None:
        self._inner = inner
        self._queue = [np.zeros(3)] * periods

    def __getattr__(self, name: str) -> Any:
        return getattr(self._inner, name)

    def reset(self) -> None:
        self._inner.reset()
        self._queue = [np.zeros(3)] * len(self._queue)

    def step(self, *args: Any) -> Any:
        out = self._inner.step(*args)
        if not self._queue:
            return out
        self._queue.append(np.asarray(out.u, dtype=float))
        return dataclasses.replace(out, u=self._queue.pop(0))


def _in_process(monkeypatch: pytest.MonkeyPatch, delay: int, seed: int) -> dict[str, Any]:
    with monkeypatch.context() as m:
        if delay:
            m.setattr(closed_loop, 'make_controller',
                      lambda *a, **k: _CommandLate(make_controller(*a, **k), delay))
        record, _ = closed_loop.evaluate(CONTROLLER, SCENARIO, seed, DURATION_S)
    return record


def test_dds_run_matches_the_in_process_run(ros_env: dict[str, str], tmp_path: Path,
                                            monkeypatch: pytest.MonkeyPatch) -> None:
    envelope = {(d, s): _in_process(monkeypatch, d, s) for d in DELAYS for s in SEEDS}
    result = run_demo(DemoOptions(
        controller=CONTROLLER, scenario=SCENARIO, seed=SEED, duration_s=DURATION_S,
        sim_time=True, out=tmp_path / 'demo', record=False, figures=False,
        domain_id=int(ros_env['ROS_DOMAIN_ID']), quiet=True,
        controller_params=CONTROLLER_PARAMS))
    assert result.ok, (result.exit_codes, result.fault, result.left_behind)
    dds = result.record
    assert dds['demo']['samples'] == int(DURATION_S * 100)

    rows, bad = [], []
    for joint in JOINT_LABELS:
        for stat in STATS:
            values = [r['joints'][joint][stat] for r in envelope.values()]
            lo, hi = min(values), max(values)
            got = dds['joints'][joint][stat]
            ok = lo / (1.0 + REL) - ABS_DEG <= got <= hi * (1.0 + REL) + ABS_DEG
            same = envelope[(0, SEED)]['joints'][joint][stat]
            rows.append(f"{joint:6s} {stat:12s} in-process {same:8.4f}  envelope "
                        f"[{lo:8.4f}, {hi:8.4f}]  DDS {got:8.4f}  "
                        f"({got - same:+.4f}){'' if ok else '  OUTSIDE'}")
            bad += [] if ok else [(joint, stat)]
    table = '\n'.join(rows)
    print(f'\n{CONTROLLER} on {SCENARIO}, seed {SEED}, {DURATION_S:g} s:\n{table}')
    assert not bad, f'outside the envelope widened by {REL:.0%} + {ABS_DEG} deg:\n{table}'
