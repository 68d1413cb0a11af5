# SPDX-License-Identifier: Apache-2.0
"""The valve ramp test (exca_funnel_control/evaluation/deadband_id.py) and ``exca_eval deadband``.

A hand-made joint first (the breakaway voltage is known exactly), then the simulated
bench (the estimate against the plant's deadband), then the command line.
"""
from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import pytest

from exca_funnel_control.evaluation import deadband_id as di
from exca_funnel_control.evaluation.cli import main as exca_eval
from exca_funnel_control.safety.monitor import DIRECTION

DT = 0.005                    # 200 Hz samples


class ToyValve:
    """Three joints that drift at ``drift`` rad/s and move at ``gain`` rad/s per V.

    Per V of opening past the deadband ``d``, the way the contract's physics says.
    """

    def __init__(self, d: float, gain: float = 0.4,
                 drift: tuple[float, float, float] = (-0.002, -0.002, -0.002)) -> None:
        self.d, self.gain, self.drift = d, gain, drift
        self.q = [0.3, -1.2, -1.0]

    def advance(self, u: list[float]) -> None:
        for j in range(3):
            opening = max(abs(u[j]) - self.d, 0.0) * math.copysign(1.0, u[j])
            self.q[j] += DT * (self.drift[j] + self.gain * opening * DIRECTION[j])


def run_toy(test: di.DeadbandRamp, plant: ToyValve, max_s: float = 200.0,
            record: list | None = None) -> None:
    t = 0.0
    while not test.done and t < max_s:
        u = test.step(t, plant.q)
        if record is not None:
            record.append((t, list(u)))
        plant.advance(u)
        t += DT


def test_breakaway_is_the_deadband_plus_the_opening_that_moves_the_threshold() -> None:
    s = di.RampSettings(window=1, settle_s=0.5, hold_s=1.0, rest_s=0.2)
    test, plant, cmds = di.DeadbandRamp(s), ToyValve(d=0.12), []
    run_toy(test, plant, record=cmds)
    assert test.done and test.aborted is None
    assert [(r.joint, r.sign) for r in test.results] == [(0, 1), (0, -1), (1, 1), (1, -1),
                                                         (2, 1), (2, -1)]
    # past d the joint moves gain * (u - d) with u - d = rate * tau: it has moved
    # threshold when gain * rate * tau^2 / 2 = threshold (the drift is fitted and removed)
    tau = math.sqrt(2.0 * s.threshold_rad / (0.4 * s.rate_V_per_s))
    for r in test.results:
        assert r.u_V == pytest.approx(0.12 + s.rate_V_per_s * tau, abs=2 * s.rate_V_per_s * DT)
        assert r.drift_rad_per_s == pytest.approx(-0.002, rel=1e-6)
    est = test.estimates()
    assert est['arm']['deadband_estimate_V'] == pytest.approx(
        0.12 + s.rate_V_per_s * tau - s.bias_V, abs=0.001)
    # one valve at a time, never beyond the limit, and 0 V at the end
    for _, u in cmds:
        assert sum(v != 0.0 for v in u) <= 1 and max(map(abs, u)) <= s.u_limit_V
    assert test.step(1e3, plant.q) == [0.0, 0.0, 0.0]


def test_no_breakaway_below_the_limit_is_reported_and_the_valve_returns_to_zero() -> None:
    s = di.RampSettings(joints=(2,), u_limit_V=0.1, settle_s=0.2, hold_s=0.5, rest_s=0.1)
    test, plant, cmds = di.DeadbandRamp(s), ToyValve(d=0.3), []
    run_toy(test, plant, record=cmds)
    assert test.aborted is None and [r.u_V for r in test.results] == [None, None]
    assert test.estimates() == {'bucket': {'breakaway_up_V': None, 'breakaway_down_V': None,
                                           'deadband_estimate_V': None}}
    assert max(abs(u[2]) for _, u in cmds) <= 0.1
    assert cmds[-1][1] == [0.0, 0.0, 0.0]


def test_a_joint_moving_too_far_stops_everything_with_zero_volts() -> None:
    s = di.RampSettings(joints=(0,), settle_s=0.2, hold_s=0.5)
    test, plant = di.DeadbandRamp(s), ToyValve(d=0.05, drift=(0.0, 0.1, 0.0))  # the arm sinks
    run_toy(test, plant)
    # while the boom is tested: every joint is watched
    assert test.aborted is not None and test.aborted.startswith('arm moved 3.0')
    assert test.phase == 'aborted' and test.done
    assert test.step(100.0, plant.q) == [0.0, 0.0, 0.0]


@pytest.mark.parametrize('q', [[0.1, math.nan, 0.0], [0.1, 0.2], [0.1, 0.2, math.inf]])
def test_an_invalid_sample_stops_the_test(q: list[float]) -> None:
    test = di.DeadbandRamp(di.RampSettings(settle_s=0.0, hold_s=0.1))
    for k in range(40):
        test.step(k * DT, [0.3, -1.2, -1.0])
    assert test.phase == 'ramp'
    assert test.step(0.2, q) == [0.0, 0.0, 0.0]
    assert test.aborted is not None and 'invalid sample' in test.aborted
    test.abort('later reason')
    assert 'invalid sample' in test.aborted              # the first reason is kept


def test_a_repeated_sample_time_is_ignored_and_one_going_back_stops_the_test() -> None:
    test = di.DeadbandRamp(di.RampSettings(settle_s=0.0, hold_s=0.1, joints=(0,)))
    u = [0.0, 0.0, 0.0]
    for k in range(100):
        u = test.step(k * DT, [0.3, -1.2, -1.0])
    assert u[0] > 0.0
    assert test.step(99 * DT, [0.3, -1.2, -1.0]) == u          # repeated: the same command
    assert test.step(99 * DT, [0.3 + 0.1, -1.2, -1.0]) == [0.0, 0.0, 0.0]   # but watched
    assert test.aborted is not None and 'boom moved' in test.aborted
    test = di.DeadbandRamp(di.RampSettings(settle_s=0.0, hold_s=0.1, joints=(0,)))
    for k in range(100):
        test.step(k * DT, [0.3, -1.2, -1.0])
    assert test.step(50 * DT, [0.3, -1.2, -1.0]) == [0.0, 0.0, 0.0]
    assert test.aborted is not None and 'went back' in test.aborted


def test_abort_from_the_caller_zeroes_the_command_at_once() -> None:
    test = di.DeadbandRamp(di.RampSettings(settle_s=0.0, hold_s=0.1, joints=(1,)))
    u = [0.0, 0.0, 0.0]
    for k in range(200):
        u = test.step(k * DT, [0.3, -1.2, -1.0])
    assert u[1] > 0.0 and test.current == (1, 1)
    test.abort('emergency stop')
    assert test.step(1.0, [0.3, -1.2, -1.0]) == [0.0, 0.0, 0.0] and test.current is None


@pytest.mark.parametrize('kwargs, text', [({'joints': (0, 3)}, 'joints'),
                                          ({'joints': ()}, 'joints'),
                                          ({'joints': (1, 1)}, 'joints'),
                                          ({'rate_V_per_s': 0.0}, 'rate_V_per_s'),
                                          ({'u_limit_V': math.nan}, 'u_limit_V')])
def test_settings_are_validated(kwargs: dict, text: str) -> None:
    with pytest.raises(ValueError, match=text):
        di.RampSettings(**kwargs)


@pytest.mark.parametrize('deadband', [0.08, 0.15, 0.22])
def test_the_simulated_bench_gives_back_its_deadband(deadband: float) -> None:
    from exca_funnel_control.evaluation.closed_loop import PLANT_DEVIATION
    dev = dataclasses.replace(PLANT_DEVIATION, deadband_V=deadband)
    test = di.identify_offline(deviation=dev, seed=1)
    assert test.aborted is None
    for name, e in test.estimates().items():
        assert e['deadband_estimate_V'] == pytest.approx(deadband, abs=0.03), name


def test_the_command_writes_estimates_and_exits_by_the_result(tmp_path: Path, capsys) -> None:
    out = tmp_path / 'db.json'
    assert exca_eval(['deadband', '--joints', 'arm', '--plant-deadband', '0.2',
                      '--json', str(out)]) == 0
    data = json.loads(out.read_text())
    assert data['mode'] == 'offline' and data['aborted'] is None
    assert data['configured_deadband_V'] == 0.1
    assert [(r['joint'], r['sign']) for r in data['ramps']] == [(1, 1), (1, -1)]
    assert data['estimates']['arm']['deadband_estimate_V'] == pytest.approx(0.2, abs=0.03)
    text = capsys.readouterr().out
    assert '| arm |' in text and 'mean estimate' in text
    # a limit below the deadband: no breakaway, exit 1
    assert exca_eval(['deadband', '--joints', 'boom', '--u-limit', '0.1']) == 1
    assert 'no breakaway below --u-limit on boom' in capsys.readouterr().err


@pytest.mark.parametrize('argv, text', [(['--joints', 'stick'], '--joints'),
                                        (['--joints', 'arm,arm'], '--joints'),
                                        (['--rate', '-1'], 'rate_V_per_s'),
                                        (['--ros', '--plant-deadband', '0.2'], '--plant-deadband'),
                                        (['--ros', '--stale-timeout', '0'], '--stale-timeout'),
                                        (['--plant-deadband', 'nan'], '--plant-deadband'),
                                        (['--ros-args', '-r', 'a:=b'], '--ros-args')])
def test_bad_options_exit_2(argv: list[str], text: str, capsys) -> None:
    assert exca_eval(['deadband', *argv]) == 2
    assert text in capsys.readouterr().err
