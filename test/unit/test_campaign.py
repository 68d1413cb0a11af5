# SPDX-License-Identifier: Apache-2.0
"""``exca_eval campaign``: plant draws, the results file, resume, the summary, Dask.

The campaigns here are tiny (2-3 plants, C3 and PID, 1 s or less): they check the
bookkeeping and that a run gives the same numbers wherever it runs, not controller quality.
"""
from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from exca_funnel_control.evaluation import campaign
from exca_funnel_control.evaluation.cli import main as exca_eval

LINE_KEYS = {'campaign_seed', 'plant', 'controller', 'duration_s', 'params', 'deviation',
             'sensors', 'metrics', 'error', 'wall_s'}
PARAM_KEYS = {r.name for r in campaign.RANGES} | {'noise_seed'}
METRIC_KEYS = {'controller', 'scenario', 'seed', 'duration_s', 'joints', 'funnel_breaches',
               'valve_travel_V_per_s', 'max_abs_voltage_V', 'wall_s', 'realtime_factor'}
PNG_MAGIC = b'\x89PNG\r\n\x1a\n'
TINY = ['campaign', '--plants', '3', '--controllers', 'C3,PID', '--duration', '1.0',
        '--seed', '11', '--envelope', 'legacy']
WIDE_LINE_KEYS = {'campaign_seed', 'plant', 'controller', 'duration_s', 'envelope', 'set',
                  'params', 'plant_spec', 'metrics', 'error', 'wall_s'}


def _lines(path: Path) -> list[dict[str, Any]]:
    return [json.loads(line) for line in path.read_text(encoding='utf-8').splitlines()]


def _same_run(a: dict[str, Any], b: dict[str, Any]) -> bool:
    """Two records of one run agree in everything but the wall-clock numbers."""
    def strip(r: dict[str, Any]) -> dict[str, Any]:
        r = {k: v for k, v in r.items() if k != 'wall_s'}
        if r['metrics'] is not None:
            r['metrics'] = {k: v for k, v in r['metrics'].items()
                            if k not in ('wall_s', 'realtime_factor')}
        return r
    return strip(a) == strip(b)


# --------------------------------------------------------------------------- draws

def test_a_plant_depends_on_seed_and_index_only() -> None:
    a, b = campaign.draw_plant(5, 2), campaign.draw_plant(5, 2)
    assert a == b
    # the i-th child of SeedSequence(seed).spawn(), built without the others
    child = np.random.SeedSequence(5).spawn(3)[2]
    assert np.array_equal(campaign.plant_seed_sequence(5, 2).generate_state(4),
                          child.generate_state(4))
    assert campaign.draw_plant(5, 3) != a and campaign.draw_plant(6, 2) != a
    assert campaign.draw_plant(5, 2).noise_seed != campaign.draw_plant(5, 3).noise_seed


def test_draws_stay_in_their_ranges_and_fill_them() -> None:
    draws = [campaign.draw_plant(0, i) for i in range(300)]
    for r in campaign.RANGES:
        vals = np.array([getattr(d, r.name) for d in draws], dtype=float).reshape(len(draws), -1)
        assert vals.shape[1] == r.size
        assert np.all(vals >= r.low) and np.all(vals <= r.high), r.name
        span = r.high - r.low
        assert vals.min() < r.low + 0.05 * span and vals.max() > r.high - 0.05 * span, r.name
    # log-uniform leakage: median near the geometric mean sqrt(0.5 * 3) = 1.22, not 1.75
    assert abs(np.median([d.leakage_scale for d in draws]) - math.sqrt(1.5)) < 0.15


def test_a_draw_becomes_the_plant_and_sensors_it_names() -> None:
    d = campaign.draw_plant(1, 0)
    dev, s = d.deviation(), d.sensor_settings()
    assert dev.mass_scale == d.mass_scale == dev.inertia_scale
    assert dev.valve_gain_scale == d.valve_gain_scale
    assert (dev.friction_scale, dev.beta_e_scale, dev.leakage_scale) == (
        d.friction_scale, d.beta_e_scale, d.leakage_scale)
    assert (dev.spool_tau_scale, dev.deadband_V) == (1.3, 0.15)
    assert s.stroke_noise_m == pytest.approx(0.5e-3 * d.noise_scale, rel=1e-12)
    assert s.pressure_noise_Pa == pytest.approx(0.07e6 * d.noise_scale, rel=1e-12)
    assert s.latency_s == d.latency_s
    sc = campaign.payload_scenario(40.0)
    assert [(p.mass_kg, p.tip_x_below_m, p.t_s) for p in sc.payloads] == [
        (20.0, 1.9, None), (20.0, None, 13.0)]
    assert campaign.payload_scenario(0.0).payloads == ()


def test_valve_draws_come_after_the_others_and_reach_the_plant() -> None:
    plain, valve = campaign.draw_plant(4, 7), campaign.draw_plant(4, 7, valve=True)
    # every other draw of the plant is unchanged: the valve draws come last
    for r in campaign.RANGES:
        assert getattr(valve, r.name) == getattr(plain, r.name), r.name
    assert valve.noise_seed == plain.noise_seed
    assert (plain.deadband_V, plain.spool_tau_scale) == (None, None)
    assert 'deadband_V' not in plain.params() and 'spool_tau_scale' not in plain.params()
    assert valve.params()['deadband_V'] == valve.deadband_V
    dev = valve.deviation()
    assert (dev.deadband_V, dev.spool_tau_scale) == (valve.deadband_V, valve.spool_tau_scale)
    draws = [campaign.draw_plant(0, i, valve=True) for i in range(300)]
    for r in campaign.VALVE_RANGES:
        vals = np.array([getattr(d, r.name) for d in draws])
        span = r.high - r.low
        assert np.all(vals >= r.low) and np.all(vals <= r.high), r.name
        assert vals.min() < r.low + 0.05 * span and vals.max() > r.high - 0.05 * span, r.name
    # both sides of the 0.1 V the controllers compensate occur
    db = np.array([d.deadband_V for d in draws])
    assert np.mean(db < 0.1) > 0.15 and np.mean(db > 0.15) > 0.4


def test_primed_sensors_deliver_at_t0_a_sample_as_old_as_the_latency_rounded_up() -> None:
    from exca_plant_sim.plant import ExcavatorPlant
    from exca_plant_sim.sensors import Sensors, SensorSettings
    plant = ExcavatorPlant()
    x0 = plant.equilibrium(np.array([0.3, -1.2, -1.0]))
    s = Sensors(plant.kin, SensorSettings(latency_s=0.007), np.random.default_rng(0))
    assert s.delivered(0.0) is None
    assert campaign.prime_sensors(s, x0) == 2        # samples at -10 and -5 ms
    assert s.delivered(0.0).t == pytest.approx(-0.010)
    assert s.delivered(0.003).t == pytest.approx(-0.005)
    s0 = Sensors(plant.kin, SensorSettings(), np.random.default_rng(0))
    assert campaign.prime_sensors(s0, x0) == 0 and s0.delivered(0.0) is None


def test_evaluate_plant_on_the_evaluation_plant_is_evaluate() -> None:
    from exca_funnel_control.evaluation.closed_loop import evaluate, PLANT_DEVIATION
    from exca_plant_sim.sensors import SensorSettings
    ref, _ = evaluate('PID', 'nominal', seed=3, duration_s=0.5)
    got = campaign.evaluate_plant('PID', PLANT_DEVIATION, 0.0, SensorSettings(), 3, 0.5)
    assert got['scenario'] == 'campaign'
    assert got['joints'] == ref['joints']
    assert got['funnel_breaches'] == ref['funnel_breaches']
    assert got['valve_travel_V_per_s'] == ref['valve_travel_V_per_s']


def test_percentile_is_numpys_and_sorts_a_diverged_run_last() -> None:
    x = list(np.random.default_rng(2).uniform(size=11))
    for p in (0.0, 37.0, 50.0, 90.0, 100.0):
        assert campaign.percentile(x, p) == pytest.approx(np.percentile(x, p), abs=1e-15)
    assert campaign.percentile([1.0, 2.0, math.inf], 50.0) == 2.0
    assert campaign.percentile([1.0, 2.0, math.inf], 90.0) == math.inf


# --------------------------------------------------------------------------- the command

def test_tiny_campaign_on_the_local_pool_writes_everything_and_resumes(tmp_path: Path,
                                                                       capsys) -> None:
    out = tmp_path / 'c'
    assert exca_eval([*TINY, '--jobs', '2', '--out', str(out)]) == 0
    cap = capsys.readouterr()
    assert '6/6' in cap.err                                # the tqdm bar, on stderr
    results = out / 'results.jsonl'
    lines = _lines(results)
    assert len(lines) == 6
    assert {(r['plant'], r['controller']) for r in lines} == {
        (i, c) for i in range(3) for c in ('C3', 'PID')}
    for r in lines:
        assert set(r) == LINE_KEYS and set(r['params']) == PARAM_KEYS
        assert r['error'] is None and set(r['metrics']) == METRIC_KEYS
        assert (r['campaign_seed'], r['duration_s']) == (11, 1.0)
        draw = campaign.draw_plant(11, r['plant'])
        assert r['params'] == draw.params()
        assert r['deviation']['mass_scale'] == list(draw.mass_scale)
        assert r['sensors']['latency_s'] == draw.latency_s
        assert r['metrics']['seed'] == draw.noise_seed
        assert r['metrics']['controller'] == r['controller']

    table = (out / 'summary.md').read_text(encoding='utf-8')
    assert table in cap.out
    rows = {line.split('|')[1].strip(): line for line in table.splitlines()
            if line.startswith('| C3 ') or line.startswith('| PID ')}
    for c in ('C3', 'PID'):
        mine = [r for r in lines if r['controller'] == c]
        rate = sum(r['metrics']['funnel_breaches'] > 0 for r in mine) / 3
        boom = sorted(r['metrics']['joints']['boom']['max_abs_deg'] for r in mine)
        cells = [x.strip() for x in rows[c].split('|')[1:-1]]
        assert cells[:4] == [c, '3', '0', f'{rate:.3f}']
        assert cells[4] == f'{boom[1]:.3f} / {np.percentile(boom, 90):.3f} / {boom[2]:.3f}'
    png = (out / 'summary.png').read_bytes()
    assert png.startswith(PNG_MAGIC) and len(png) > 10_000

    # again: everything is in the file already, nothing runs, nothing is appended
    before = results.read_bytes()
    assert exca_eval([*TINY, '--jobs', '2', '--out', str(out)]) == 0
    assert '6 already in' in capsys.readouterr().out and results.read_bytes() == before

    # two runs lost (and a line cut off mid-write): only they run again, in-process this
    # time, with the numbers the pool gave
    kept = before.decode().splitlines(keepends=True)
    results.write_text(''.join(kept[:4]) + kept[4][:50], encoding='utf-8')
    assert exca_eval([*TINY, '--jobs', '1', '--out', str(out)]) == 0
    cap = capsys.readouterr()
    assert '4 already in' in cap.out and '2 run on this process' in cap.out
    assert 'dropped 1 unreadable line' in cap.err
    again = {(r['plant'], r['controller']): r for r in _lines(results)}
    assert len(again) == 6 and len(_lines(results)) == 6
    for r in lines:
        assert _same_run(again[(r['plant'], r['controller'])], r)


def test_a_failing_run_is_a_record_and_another_campaign_is_refused(tmp_path: Path, capsys,
                                                                   monkeypatch) -> None:
    real = campaign.evaluate_plant

    def fail_pid(controller: str, *args: Any) -> dict[str, Any]:
        if controller == 'PID':
            raise RuntimeError('valve stuck')
        return real(controller, *args)

    monkeypatch.setattr(campaign, 'evaluate_plant', fail_pid)
    out = tmp_path / 'f'
    args = ['campaign', '--no-figures', '--plants', '2', '--controllers', 'C3,PID',
            '--duration', '0.3',
            '--jobs', '1', '--no-progress', '--envelope', 'legacy', '--out', str(out)]
    assert exca_eval(args) == 1
    cap = capsys.readouterr()
    lines = _lines(out / 'results.jsonl')
    assert len(lines) == 4
    for r in lines:
        if r['controller'] == 'PID':
            assert r['error'] == 'RuntimeError: valve stuck' and r['metrics'] is None
            assert r['params'] == campaign.draw_plant(0, r['plant']).params()
        else:
            assert r['error'] is None and r['metrics']['duration_s'] == 0.3
    assert 'plant 0 PID failed: RuntimeError: valve stuck' in cap.err
    assert '| PID | 2 | 2 | - | - / - / - | - / - / - |' in cap.out

    for other in (['--seed', '1'], ['--duration', '0.4']):
        assert exca_eval([*args, *other]) == 2
        assert 'give the same options to resume' in capsys.readouterr().err
    assert len(_lines(out / 'results.jsonl')) == 4


def test_valve_draws_run_and_do_not_mix_with_a_default_campaign(tmp_path: Path,
                                                                  capsys) -> None:
    out = tmp_path / 'v'
    args = ['campaign', '--no-figures', '--plants', '2', '--controllers', 'PID',
            '--duration', '0.3',
            '--jobs', '1', '--no-progress', '--envelope', 'legacy', '--out', str(out)]
    assert exca_eval([*args, '--valve-draws']) == 0
    lines = _lines(out / 'results.jsonl')
    assert len(lines) == 2
    for r in lines:
        d = campaign.draw_plant(0, r['plant'], valve=True)
        assert r['params'] == d.params()
        assert (r['deviation']['deadband_V'], r['deviation']['spool_tau_scale']) == (
            d.deadband_V, d.spool_tau_scale)
    assert '--valve-draws' in capsys.readouterr().out          # the summary says so
    assert exca_eval(args) == 2                                # not resumed without it
    assert '--valve-draws given to one and not the other' in capsys.readouterr().err
    assert exca_eval([*args, '--valve-draws']) == 0            # resumed with it
    assert '2 already in' in capsys.readouterr().out
    assert len(_lines(out / 'results.jsonl')) == 2


def test_a_commissioned_campaign_compensates_the_measured_deadband(tmp_path: Path,
                                                                    capsys) -> None:
    from exca_funnel_control.evaluation.closed_loop import PLANT_DEVIATION
    # the estimate of a drawn plant is near its drawn deadband
    d = campaign.draw_plant(0, 0, valve=True)
    assert campaign.commissioned_deadband(d) == pytest.approx(d.deadband_V, abs=0.03)
    # the controller compensates what it is given: 0.15 V on the 0.15 V evaluation plant
    # is not the run with the configured 0.1 V
    from exca_plant_sim.sensors import SensorSettings
    given = campaign.evaluate_plant('PID', PLANT_DEVIATION, 0.0, SensorSettings(), 3, 0.5, 0.15)
    default = campaign.evaluate_plant('PID', PLANT_DEVIATION, 0.0, SensorSettings(), 3, 0.5)
    assert given['joints'] != default['joints']
    out = tmp_path / 'c'
    args = ['campaign', '--no-figures', '--plants', '1', '--controllers', 'PID',
            '--duration', '0.3',
            '--jobs', '1', '--no-progress', '--valve-draws', '--envelope', 'legacy',
            '--out', str(out)]
    assert exca_eval([*args, '--commissioned']) == 0
    (line,) = _lines(out / 'results.jsonl')
    assert line['commissioned'] is True
    assert line['controller_deadband_V'] == pytest.approx(campaign.commissioned_deadband(d))
    assert line['commissioned_gains'] == {}       # PID keeps its gains
    assert '--commissioned' in capsys.readouterr().out
    assert exca_eval(args) == 2                   # not resumed without the flag
    assert '--commissioned' in capsys.readouterr().err
    # nor a file whose commissioned runs do not record their gains (none: another version's)
    del line['commissioned_gains']
    (out / 'results.jsonl').write_text(json.dumps(line) + '\n', encoding='utf-8')
    assert exca_eval([*args, '--commissioned']) == 2
    assert 'other gains' in capsys.readouterr().err


def test_gains_reach_the_controller_are_recorded_and_bind_the_campaign(tmp_path: Path,
                                                                       capsys) -> None:
    """--gains: every run's controller takes them (its errors change).

    Each record and the summary name them, and the campaign resumes only with the same ones.
    """
    args = ['campaign', '--no-figures', '--plants', '2', '--controllers', 'C1',
            '--duration', '0.5', '--jobs', '1', '--no-progress']
    stiff = '{"k1": [1.2, 0.96, 0.8]}'              # twice the default position loops
    assert exca_eval([*args, '--out', str(tmp_path / 'plain')]) == 0
    assert exca_eval([*args, '--out', str(tmp_path / 'stiff'), '--gains', stiff]) == 0
    assert '"k1": [1.2, 0.96, 0.8]' in capsys.readouterr().out      # the summary says so
    plain = _lines(tmp_path / 'plain' / 'results.jsonl')
    stiffer = _lines(tmp_path / 'stiff' / 'results.jsonl')
    assert all('gains_overrides' not in r for r in plain)
    assert all(r['gains_overrides'] == {'k1': [1.2, 0.96, 0.8]} for r in stiffer)
    assert all(r['error'] is None for r in plain + stiffer)
    for a, b in zip(sorted(plain, key=lambda r: r['plant']),
                    sorted(stiffer, key=lambda r: r['plant'])):
        assert a['params'] == b['params']                         # the same plant...
        # ...another controller (its commands: in 0.5 s they may stay inside the deadband)
        assert a['metrics']['max_abs_voltage_V'] != b['metrics']['max_abs_voltage_V']
    # the same gains resume it; other gains, or none, do not
    assert exca_eval([*args, '--out', str(tmp_path / 'stiff'), '--gains', stiff]) == 0
    assert '2 already in' in capsys.readouterr().out
    for other in ([], ['--gains', '{"k1": [0.6, 0.48, 0.4]}']):
        assert exca_eval([*args, '--out', str(tmp_path / 'stiff'), *other]) == 2
        assert 'holds runs with --gains' in capsys.readouterr().err


@pytest.mark.parametrize('gains, text', [
    ('{"k1": [0.6, 0.48, 0.4]}', 'not for PID'),          # PID has no k1
    ('{"k1": [-1, 0.48, 0.4]}', 'BacksteppingGains.k1'),   # out of its range
    ('{"k1": ', 'not JSON'),
    ('[0.6]', 'JSON object'),
])
def test_bad_gains_are_refused_at_start_naming_the_option(tmp_path: Path, capsys, gains: str,
                                                          text: str) -> None:
    assert exca_eval(['campaign', '--no-figures', '--plants', '1', '--controllers', 'C1,PID',
                      '--gains', gains, '--out', str(tmp_path / 'g'), '--no-progress']) == 2
    err = capsys.readouterr().err
    assert '--gains' in err and text in err
    assert not (tmp_path / 'g' / 'results.jsonl').exists()


def test_commissioned_records_name_the_gains_c1_took() -> None:
    """A commissioned C1 run records COMMISSIONED_GAINS (lists for tuples, as in JSON)."""
    from exca_funnel_control.control.factory import COMMISSIONED_GAINS
    gains = campaign._commissioned_gains('C1')
    assert json.loads(json.dumps(gains)) == gains
    assert gains == {k: list(v) if isinstance(v, tuple) else v
                     for k, v in COMMISSIONED_GAINS['C1'].items()}


@pytest.mark.parametrize('bad, text', [(['--plants', '0'], '--plants'),
                                       (['--jobs', '0'], '--jobs'),
                                       (['--seed', '-1'], '--seed'),
                                       (['--duration', 'nan'], '--duration'),
                                       (['--controllers', 'C1,C9'], 'C9')])
def test_bad_options_exit_2_naming_the_option(tmp_path: Path, capsys, bad: list[str],
                                              text: str) -> None:
    assert exca_eval(['campaign', '--out', str(tmp_path / 'x'), *bad]) == 2
    assert text in capsys.readouterr().err
    assert not (tmp_path / 'x' / 'results.jsonl').exists()


def test_help_states_the_options_and_the_legacy_ranges(capsys) -> None:
    with pytest.raises(SystemExit):
        exca_eval(['campaign', '--help'])
    text = ' '.join(capsys.readouterr().out.split())
    for opt in ('--plants', '--seed', '--duration', '--controllers', '--out', '--jobs', '--gains',
                '--scheduler', '--valve-draws', '--commissioned', 'results.jsonl', 'summary.md',
                'summary.png'):
        assert opt in text
    # generated from the code: the help cannot drift from the draws
    assert 'mass_scale 0.85-1.15 x, per link' in text
    assert 'latency_s 0-0.01 s' in text
    assert 'deadband_V 0.05-0.25 V; spool_tau_scale 0.8-1.6 x' in text


# --------------------------------------------------------------------------- wide envelope

def test_wide_envelope_covers_the_issue_13_minimum() -> None:
    """The envelope covers at least the ranges below.

    Bulk modulus 0.6-1.2 x, valve gain 0.75-1.25 x per edge and direction, spool lag 5-25 ms,
    deadband 0-0.3 V, Coulomb 0.5-2 x, masses +-20 %, payload 0-100 kg, latency 0-20 ms, either
    edge ratio.
    """
    r = {x.name: x for x in campaign.ENVELOPE}
    need = {'beta_e_scale': (0.6, 1.2), 'spool_tau_s': (0.005, 0.025),
            'deadband_V': (0.0, 0.3), 'coulomb_scale': (0.5, 2.0), 'mass_scale': (0.8, 1.2),
            'payload_kg': (0.0, 100.0), 'latency_s': (0.0, 0.020),
            **{f'edge_gain_{e}': (0.75, 1.25) for e in ('PA', 'BT', 'AT', 'PB')}}
    for name, (lo, hi) in need.items():
        assert r[name].low <= lo and r[name].high >= hi, name
    assert set(r['rod_edge_ratio'].choices) == {0.5, 1.0}
    assert all(x.why and x.unit for x in campaign.ENVELOPE)


def test_train_and_test_sets_are_disjoint_reproducible_and_fill_the_envelope() -> None:
    train = [campaign.draw_envelope(0, i, 'train') for i in range(200)]
    test = [campaign.draw_envelope(0, i, 'test') for i in range(200)]
    assert campaign.draw_envelope(0, 5, 'train') == train[5]            # reproducible
    # no plant (nor noise seed) of one set is in the other
    assert not {d.noise_seed for d in train} & {d.noise_seed for d in test}
    assert {d['beta_e_scale'] for d in train}.isdisjoint(d['beta_e_scale'] for d in test)
    # nor in the legacy stream
    legacy = {campaign.draw_plant(0, i).noise_seed for i in range(200)}
    assert not legacy & {d.noise_seed for d in train + test}
    for r in campaign.ENVELOPE:
        vals = [d[r.name] for d in train]
        if r.choices:
            assert set(vals) == set(r.choices), r.name                  # both occur
            continue
        flat = np.array([v for x in vals for v in (x if isinstance(x, tuple) else (x,))])
        assert flat.min() >= r.low and flat.max() <= r.high, r.name
        span = r.high - r.low
        assert flat.min() < r.low + 0.1 * span and flat.max() > r.high - 0.1 * span, r.name
    with pytest.raises(ValueError, match='--set'):
        campaign.draw_envelope(0, 0, 'validation')


def test_a_wide_draw_becomes_the_plant_it_names() -> None:
    d = campaign.draw_envelope(3, 1, 'train')
    spec = d.spec()
    assert spec.deviation.beta_e_scale == d['beta_e_scale']
    assert spec.deviation.mass_scale == d['mass_scale'] == spec.deviation.inertia_scale
    assert spec.effects.edge_gain_PB == d['edge_gain_PB']
    assert spec.effects.rod_edge_ratio == d['rod_edge_ratio']
    dead = [spec.deviation.deadband_V * s for s in spec.effects.deadband_scale]
    np.testing.assert_allclose(dead, d['deadband_V'], rtol=1e-12)
    assert spec.sensors.latency_s == d['latency_s']
    assert (spec.bridge is not None) == (d['bridge'] == '100hz')
    if spec.bridge is not None:
        assert spec.sensors.rate_hz == 100.0
    from exca_plant_sim.plant import ExcavatorPlant
    plant = ExcavatorPlant(deviation=spec.deviation, effects=spec.effects)
    assert plant._rr == d['rod_edge_ratio'] and plant._fx_loop


def test_a_wide_campaign_says_its_set_and_keeps_the_sets_apart(tmp_path: Path,
                                                               capsys) -> None:
    out = tmp_path / 'w'
    args = ['campaign', '--no-figures', '--plants', '2', '--controllers', 'PID',
            '--duration', '0.3',
            '--jobs', '1', '--no-progress', '--set', 'train', '--out', str(out)]
    assert exca_eval(args) == 0
    text = capsys.readouterr().out
    assert 'TRAINING set of the wide envelope' in text
    assert 'TRAINING set' in (out / 'summary.md').read_text(encoding='utf-8')
    lines = _lines(out / 'results.jsonl')
    assert len(lines) == 2
    for r in lines:
        assert set(r) == WIDE_LINE_KEYS and r['error'] is None
        assert (r['envelope'], r['set']) == ('wide', 'train')
        d = campaign.draw_envelope(0, r['plant'], 'train')
        assert r['params'] == json.loads(campaign._dumps(d.params()))
        assert r['metrics']['seed'] == d.noise_seed
    assert exca_eval(args) == 0 and '2 already in' in capsys.readouterr().out
    for other in (['--set', 'test'], ['--envelope', 'legacy']):
        assert exca_eval([*args, *other]) == 2
        assert 'use another --out' in capsys.readouterr().err
    # the test set by default; --valve-draws only with legacy
    assert exca_eval(['campaign', '--no-figures', '--plants', '1', '--controllers', 'PID',
                      '--duration',
                      '0.2', '--jobs', '1', '--no-progress', '--out', str(tmp_path / 't')]) == 0
    assert 'TEST set of the wide envelope' in capsys.readouterr().out
    assert exca_eval(['campaign', '--out', str(tmp_path / 'x'), '--valve-draws']) == 2
    assert '--valve-draws' in capsys.readouterr().err


def test_a_commissioned_wide_campaign_measures_each_plants_deadband(tmp_path: Path,
                                                                   capsys) -> None:
    """The ramp test runs on the drawn plant itself (its effects, sensors, bridge).

    Each valve's estimate is near its own drawn deadband.
    """
    out = tmp_path / 'cw'
    assert exca_eval(['campaign', '--no-figures', '--plants', '1', '--controllers', 'PID',
                      '--duration', '0.2',
                      '--jobs', '1', '--no-progress', '--set', 'train', '--commissioned',
                      '--out', str(out)]) == 0
    (line,) = _lines(out / 'results.jsonl')
    d = campaign.draw_envelope(0, 0, 'train')
    assert line['commissioned'] is True and line['error'] is None
    assert line['controller_deadband_V'] == pytest.approx(d['deadband_V'], abs=0.03)


def test_the_corner_plants_run_as_a_campaign(tmp_path: Path, capsys) -> None:
    from exca_plant_sim.corners import plant_names
    names = plant_names()
    out = tmp_path / 'k'
    assert exca_eval(['campaign', '--no-figures', '--corners', '--controllers', 'PID',
                      '--duration', '0.1', '--jobs', '1', '--no-progress', '--out', str(out)]) == 0
    assert 'corner plants' in capsys.readouterr().out
    lines = sorted(_lines(out / 'results.jsonl'), key=lambda r: r['plant'])
    assert [r['params']['name'] for r in lines] == names
    assert all(r['error'] is None and r['set'] == 'corners' for r in lines)
    emu = lines[names.index('emulator')]
    assert emu['plant_spec']['effects']['rod_edge_ratio'] == 1.0
    assert emu['plant_spec']['bridge']['rate_hz'] == 100.0


def test_docs_campaign_tables_are_the_codes() -> None:
    """docs/campaign.md's tables of ranges and plants are generated from the code.

    The wide envelope, the legacy envelope and its valve draws, and the corner plants.
    """
    from exca_plant_sim.corners import corners_markdown
    doc = (Path(__file__).resolve().parents[2] / 'docs' / 'campaign.md').read_text(
        encoding='utf-8')
    tables = {'wide': campaign.envelope_markdown(),
              'legacy': campaign.envelope_markdown(campaign.RANGES),
              'valve': campaign.envelope_markdown(campaign.VALVE_RANGES),
              'corners': corners_markdown()}
    for name, table in tables.items():
        assert table in doc, name
    # and no other table lists a drawn parameter: every row of a parameter table is one
    # of these
    rows = {line for t in tables.values() for line in t.splitlines()}
    names = {r.name for r in campaign.ENVELOPE + campaign.RANGES + campaign.VALVE_RANGES}
    for line in doc.splitlines():
        cells = [c.strip() for c in line.strip('|').split('|')] if line.startswith('|') else []
        if cells and cells[0].strip('`') in names:
            assert line in rows, line
    assert campaign.envelope_markdown() == campaign.envelope_markdown(campaign.ENVELOPE)


# --------------------------------------------------------------------------- Dask

def test_a_campaign_runs_on_a_dask_scheduler(tmp_path: Path, capsys) -> None:
    distributed = pytest.importorskip('distributed')
    try:
        cluster = distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=False,
                                           protocol='tcp', host='127.0.0.1',
                                           dashboard_address=None, silence_logs=40)
    except Exception as exc:  # noqa: BLE001 - no sockets in this sandbox, say so
        pytest.skip(f'dask.distributed LocalCluster cannot start here: {exc}')
    try:
        address = cluster.scheduler_address
        assert address.startswith('tcp://')
        out = tmp_path / 'd'
        rc = exca_eval(['campaign', '--no-figures', '--plants', '2', '--controllers', 'PID',
                        '--duration',
                        '0.5', '--seed', '4', '--scheduler', address, '--out', str(out)])
    finally:
        cluster.close()
    assert rc == 0
    assert f'run on Dask scheduler {address}' in capsys.readouterr().out
    lines = sorted(_lines(out / 'results.jsonl'), key=lambda r: r['plant'])
    assert [r['plant'] for r in lines] == [0, 1]
    for r in lines:
        local = json.loads(campaign._dumps(campaign.run_one(campaign.RunTask(4, r['plant'],
                                                                             'PID', 0.5))))
        assert _same_run(r, local)
    assert not (out / 'summary.png').exists()                        # --no-figures
