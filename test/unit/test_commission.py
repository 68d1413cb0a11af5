# SPDX-License-Identifier: Apache-2.0
"""Commissioning (exca_funnel_control/evaluation/commission.py) and ``exca_eval commission``.

A hand-made joint first (the safety rules, exactly), then the simulated plant with
deviations at the ends of issue 13's envelope (the estimates against the plant's own
values), then the command line. The boom alone, to keep the plant runs to seconds.
"""
from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from exca_funnel_control.evaluation import commission as cm
from exca_funnel_control.evaluation.cli import main as exca_eval
from exca_funnel_control.evaluation.deadband_id import RampSettings
from exca_funnel_control.model.params import load_machine, PlantDeviation

DT = 0.005                    # 200 Hz samples
P_REST = [6.0e6, 2.0e6, 1.0e6, 6.0e6, 2.0e6, 5.0e6]


class ToyJoints:
    """Three joints moving at ``gain`` rad/s per V past a 0.1 V deadband.

    With constant pressures (the state machine's rules do not need physics).
    """

    def __init__(self, gain: float = 0.4, drift: float = 0.0) -> None:
        self.gain, self.drift = gain, drift
        self.q = [0.3, -1.2, -1.0]

    def advance(self, u: list[float]) -> None:
        for j in range(3):
            opening = max(abs(u[j]) - 0.1, 0.0) * math.copysign(1.0, u[j])
            self.q[j] += DT * (self.gain * opening + (self.drift if j == 1 else 0.0))


def run_toy(test: cm.Commissioning, plant: ToyJoints, record: list | None = None,
            max_s: float = 200.0) -> None:
    t = 0.0
    while not test.done and t < max_s:
        u = test.step(t, plant.q, P_REST)
        if record is not None:
            record.append(list(u))
        plant.advance(u)
        t += DT


def test_the_steps_stay_inside_their_limits_and_end_at_zero_volts() -> None:
    s = cm.CommissionSettings(joints=(0, 2), u_limit_V=0.5, pulse_V=2.0)
    test, plant, cmds = cm.Commissioning(load_machine(), s, deadband_V=[0.1, 0.1, 0.1]), \
        ToyJoints(), []
    run_toy(test, plant, cmds)
    assert test.done and test.aborted is None
    # per joint: two levels each way, then a pulse each way; back towards the start
    kinds = [(r.joint, r.kind, round(r.u_V, 3)) for r in test.records]
    assert kinds == [(0, 'step', 0.2), (0, 'step', -0.2), (0, 'step', 0.3), (0, 'step', -0.3),
                     (0, 'pulse', 0.5), (0, 'pulse', -0.5)] + \
        [(2, k, u) for _, k, u in kinds[:6]]
    # one valve at a time, never past the limit (the 2 V pulse is cut to 0.5 V)
    assert all(sum(v != 0.0 for v in u) <= 1 and max(map(abs, u)) <= 0.5 for u in cmds)
    assert cmds[-1] == [0.0, 0.0, 0.0] and test.step(1e3, plant.q, P_REST) == [0.0] * 3
    # a step ends at its travel (3 deg at 0.04-0.08 rad/s), a pulse after 40 ms
    for r in test.records:
        moved = abs(r.q[r.t.index(r.t_stop)] - r.q[r.t.index(r.t_step)])
        if r.kind == 'step':
            assert moved == pytest.approx(s.step_travel_rad, abs=0.4 * DT)
        else:
            assert r.t_stop - r.t_step == pytest.approx(s.pulse_s, abs=1.01 * DT)
    assert max(abs(a - b) for a, b in zip(plant.q, [0.3, -1.2, -1.0])) < math.radians(1.0)


def test_a_joint_moving_too_far_stops_everything_with_zero_volts() -> None:
    test = cm.Commissioning(load_machine(), cm.CommissionSettings(joints=(0,)),
                            deadband_V=[0.1, 0.1, 0.1])
    plant = ToyJoints(drift=0.05)                # the arm sinks while the boom is tested
    run_toy(test, plant)
    assert test.aborted is not None and test.aborted.startswith('arm moved 8.0')
    assert test.phase == 'aborted' and test.step(1e3, plant.q, P_REST) == [0.0] * 3


@pytest.mark.parametrize('q, p', [([0.3, math.nan, -1.0], P_REST),
                                  ([0.3, -1.2, -1.0], P_REST[:5]),
                                  ([0.3, -1.2, -1.0], P_REST[:5] + [math.inf]),
                                  ([0.3, -1.2, -1.0], None)])
def test_an_invalid_sample_stops_it(q: list[float], p: list[float] | None) -> None:
    test = cm.Commissioning(load_machine(), cm.CommissionSettings(joints=(1,)),
                            deadband_V=[0.1, 0.1, 0.1])
    plant = ToyJoints()
    u = [0.0] * 3
    for k in range(100):                       # into the first step
        u = test.step(k * DT, plant.q, P_REST)
        plant.advance(u)
    assert test.phase == 'step' and u[1] != 0.0
    assert test.step(100 * DT, q, p) == [0.0] * 3
    assert test.aborted is not None and 'invalid sample' in test.aborted
    test.abort('emergency stop')
    assert 'invalid sample' in test.aborted    # the first reason is kept


def test_the_ramp_comes_first_and_its_failure_stops_everything() -> None:
    fast = RampSettings(rate_V_per_s=1.0, settle_s=0.0, hold_s=0.2, rest_s=0.0)
    test = cm.Commissioning(load_machine(), cm.CommissionSettings(joints=(0,), ramp=fast))
    assert test.phase == 'deadband'
    t = 0.0
    while test.phase == 'deadband' and t < 10.0:
        test.step(t, [0.3, -1.2, -1.0], P_REST)      # a joint that never moves
        t += DT
    assert t < 10.0 and test.aborted is not None and 'no breakaway' in test.aborted


@pytest.mark.parametrize('kwargs, text', [({'joints': (0, 3)}, 'joints'),
                                          ({'levels_V': ()}, 'levels_V'),
                                          ({'levels_V': (0.1, 0.1)}, 'levels_V'),
                                          ({'u_limit_V': math.nan}, 'u_limit_V'),
                                          ({'ring_start_s': 0.6}, 'ring_start_s'),
                                          ({'io_delay_s': -0.01}, 'io_delay_s')])
def test_settings_are_validated(kwargs: dict, text: str) -> None:
    with pytest.raises(ValueError, match=text):
        cm.CommissionSettings(**kwargs)


#: issue 13's envelope at both ends: soft oil, a strong valve, a slow spool and a wide
#: deadband; stiff oil, a weak valve, a fast spool and no deadband
CORNERS = {'soft_strong_slow_wide': PlantDeviation(beta_e_scale=0.6, valve_gain_scale=(1.25,) * 3,
                                                   spool_tau_scale=2.5, deadband_V=0.3),
           'stiff_weak_fast_none': PlantDeviation(beta_e_scale=1.2, valve_gain_scale=(0.75,) * 3,
                                                  spool_tau_scale=0.5, deadband_V=0.0)}


@pytest.mark.parametrize('name', sorted(CORNERS))
def test_the_simulated_boom_gives_back_its_hydraulics(name: str) -> None:
    machine = load_machine()
    test = cm.commission_offline(cm.CommissionSettings(joints=(0,)), CORNERS[name], seed=2)
    assert test.aborted is None
    summ = cm.summary(test.estimates(), machine)
    truth = cm.plant_truth(CORNERS[name], machine)['boom']
    got = summ['per_joint']['boom']
    for d in ('extend', 'retract'):
        assert got[d]['valve_gain'] == pytest.approx(truth[d]['valve_gain'], rel=0.06), d
        assert got[d]['rod_edge_ratio'] == pytest.approx(truth[d]['rod_edge_ratio'], rel=0.1)
        assert got[d]['deadband_V'] == pytest.approx(truth[d]['deadband_V'], abs=0.03), d
    assert got['spool_tau_s'] == pytest.approx(truth['spool_tau_s'], abs=0.005)
    assert got['beta_e_Pa'] == pytest.approx(truth['beta_e_Pa'], rel=0.1)
    assert got['omega_h_rad_s'] is not None and 10.0 < got['omega_h_rad_s'] < 40.0
    # the machine file carries them and loads
    new = cm.commissioned_machine(machine, summ)
    assert new.hydraulics.beta_e_Pa == summ['beta_e_Pa']['value']
    assert new.geometry == machine.geometry and new.friction == machine.friction


def test_the_command_writes_a_machine_file_the_controller_loads(tmp_path: Path,
                                                                capsys) -> None:
    out, rep = tmp_path / 'machine.yaml', tmp_path / 'report.json'
    assert exca_eval(['commission', '--joints', 'boom', '--out', str(out),
                      '--json', str(rep)]) == 0
    m = load_machine(out)
    # the evaluation plant: valve 0.92 x on the boom, deadband 0.15 V, spool 13 ms,
    # oil 0.85 x (exca_funnel_control.evaluation.closed_loop.PLANT_DEVIATION)
    assert m.hydraulics.valve_gain == pytest.approx(0.92 * 6.7e-8, rel=0.05)
    assert m.hydraulics.deadband_V == pytest.approx(0.15, abs=0.02)
    assert m.hydraulics.spool_tau_s == pytest.approx(0.013, abs=0.005)
    assert m.hydraulics.beta_e_Pa == pytest.approx(0.85 * 7e8, rel=0.1)
    assert m.cylinders == load_machine().cylinders
    data = json.loads(rep.read_text())
    assert data['mode'] == 'offline' and data['aborted'] is None
    assert len(data['raw_steps']) == 6 and len(data['deadband_ramps']) == 2
    assert {r['what'] for r in data['accuracy']} >= {'valve_gain extend', 'spool_tau_s',
                                                     'beta_e_Pa'}
    assert data['written']['valve_gain']['sd'] is not None
    assert '| boom | valve_gain extend |' in capsys.readouterr().out


@pytest.mark.parametrize('argv, text', [(['--ros-args', '-r', 'a:=b'], '--ros-args'),
                                        (['--ros', '--plant', 'nominal'], '--plant'),
                                        (['--ros', '--corners', 'all'], '--corners'),
                                        (['--corners', 'nowhere'], 'nowhere'),
                                        (['--levels', '0.1,x'], '--levels'),
                                        (['--levels', '0.1,0.1'], 'levels_V'),
                                        (['--joints', 'stick'], '--joints'),
                                        (['--plant', 'nowhere'], 'nowhere'),
                                        (['--truth-deviation', '{'], '--truth-deviation')])
def test_bad_options_exit_2(argv: list[str], text: str, capsys) -> None:
    assert exca_eval(['commission', *argv]) == 2
    assert text in capsys.readouterr().err


def test_a_direction_whose_edges_disagree_is_not_written() -> None:
    machine = load_machine()
    stat = {'value': 0.012, 'sd': None, 'n': 1, 'all': [0.012]}

    def joint(ratio_extend: float) -> dict:
        return {'extend': {'valve_gain': 9.0e-8, 'valve_gain_rod': 9.0e-8 * ratio_extend,
                           'rod_edge_ratio': ratio_extend, 'deadband_V': 0.3},
                'retract': {'valve_gain': 6.0e-8, 'valve_gain_rod': 3.0e-8,
                            'rod_edge_ratio': 0.5, 'deadband_V': 0.1},
                'spool_tau_s': stat, 'omega_h_rad_s': {'value': 25.0}, 'zeta': {'value': 0.1},
                'beta_stiffness_Pa': {'value': 6e8, 'sd': 1e7}}

    est = {'joints': {'boom': joint(2.0)}, 'beta_e_Pa': {'value': 6e8, 'sd': 1e7}}
    summ = cm.summary(est, machine)
    # the extend direction (rod edge twice the cap edge: a chamber near tank) is left out
    assert summ['valve_gain']['value'] == pytest.approx(6.0e-8)
    assert summ['rod_edge_ratio']['value'] == pytest.approx(0.5)
    assert summ['deadband_V']['value'] == pytest.approx(0.1)
    assert summ['per_joint']['boom']['extend']['consistent'] is False
    summ = cm.summary({'joints': {'boom': joint(0.5)}, 'beta_e_Pa': est['beta_e_Pa']}, machine)
    assert summ['valve_gain']['value'] == pytest.approx(7.5e-8)
    assert summ['deadband_V']['value'] == pytest.approx(0.2)
    m = cm.commissioned_machine(machine, summ)
    assert m.hydraulics.spool_tau_s == pytest.approx(0.012) and m.hydraulics.beta_e_Pa == 6e8


def test_the_machine_file_keeps_each_valves_deadband(tmp_path: Path) -> None:
    """A ramp that measured all three valves writes their deadbands; the file loads them."""
    machine = load_machine()
    unmeasured = {'value': None, 'measured': False}
    summ = dict.fromkeys(('valve_gain', 'rod_edge_ratio', 'deadband_V', 'spool_tau_s',
                          'beta_e_Pa'), unmeasured)
    summ['deadband_valves_V'] = {'value': [0.05, 0.2, 0.1], 'measured': True}
    written = cm.commissioned_machine(machine, summ)
    assert written.hydraulics.valve_deadbands() == (0.05, 0.2, 0.1)
    path = tmp_path / 'm.yaml'
    path.write_text(cm.machine_yaml(written, 'test'))
    assert load_machine(path).hydraulics.valve_deadbands() == (0.05, 0.2, 0.1)
    summ['deadband_valves_V'] = {'value': None, 'measured': False}   # a valve not measured
    kept = cm.commissioned_machine(machine, summ)
    assert kept.hydraulics.valve_deadbands() == (0.1, 0.1, 0.1)
    path.write_text(cm.machine_yaml(kept, 'test'))
    assert 'deadband_valves_V' not in path.read_text()
