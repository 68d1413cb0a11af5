# SPDX-License-Identifier: Apache-2.0
"""``exca_eval run`` / ``compare`` / ``seeds`` and the report module.

CLI contract, file formats, and values computed from a hand-built trace or hand-built metrics
objects.

Nothing here judges controller quality (the closed-loop tests do): the runs are short
(--duration 2 or less) and only their bookkeeping is checked.
"""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from exca_funnel_control.evaluation import report
from exca_funnel_control.evaluation.cli import main as exca_eval
from exca_funnel_control.evaluation.cli import MAX_SEEDS, parse_seeds
from exca_funnel_control.evaluation.closed_loop import evaluate, Trace
from exca_funnel_control.evaluation.metrics import metrics_record, table_markdown

RECORD_KEYS = {'controller', 'scenario', 'seed', 'duration_s', 'joints', 'funnel_breaches',
               'valve_travel_V_per_s', 'max_abs_voltage_V', 'wall_s', 'realtime_factor'}
STAT_KEYS = {'max_abs_deg', 'mean_abs_deg', 'std_deg', 'rms_deg'}
TABLE_HEADER = ('| joint | controller | max abs error (deg) | mean abs error (deg) | '
                'std of error (deg) |')
STEP_PNGS = {'fig4_tracking.png', 'fig5_boom_error.png', 'fig6_arm_error.png',
             'fig7_metrics.png', 'fig8_nn.png', 'fig10_boom_error_step.png',
             'fig11_arm_error_step.png'}


# --------------------------------------------------------------------------- synthetic trace

N, DT = 100, 0.01                     # 100 control steps of 10 ms: a 1 s run
Q_REF = np.array([0.3, -1.2, -1.0])   # rad


def _synthetic_trace(with_nn: bool) -> Trace:
    """Return a trace whose statistics are known by hand (degrees).

    boom   e = +1 for k < 50, -1 after       -> max 1, mean 1,    std 1,        RMS 1
    arm    e = +2 for k < 50,  0 after       -> max 2, mean 1,    std 1,        RMS sqrt 2
    bucket e = +3 at k = 80 only             -> max 3, mean 0.03, std sqrt .0891, RMS 0.3
    F1 = 1.5 deg: the arm breaches for k < 50, the bucket at k = 80 -> 51 breaches.
    u: boom 0 -> 1 V at k = 10, arm 0 -> -2 V at k = 99: travel 3 V in 1 s, max |u| 2 V.
    """
    tr = Trace(signals={k: [] for k in ('e1', 'F1_C1', 'nn2', 'nn3')})
    for k in range(N):
        e_deg = np.array([1.0 if k < 50 else -1.0, 2.0 if k < 50 else 0.0,
                          3.0 if k == 80 else 0.0])
        e = np.radians(e_deg)
        tr.t.append(k * DT)
        tr.q_ref.append(Q_REF.copy())
        tr.q.append(Q_REF + e)
        tr.qd.append(np.zeros(3))
        tr.u.append(np.array([1.0 if k >= 10 else 0.0, -2.0 if k == 99 else 0.0, 0.0]))
        tr.pressures.append(np.full(6, 5e6))
        tr.signals['e1'].append(e)
        tr.signals['F1_C1'].append(np.full(3, math.radians(1.5)))
        if with_nn:
            tr.signals['nn2'].append(np.array([0.1, 0.2, 0.3]) * k)
            tr.signals['nn3'].append(np.array([-1.0, 0.5, 2.0]) * math.sin(0.1 * k))
    return tr


def _record(name: str, arrays: dict[str, np.ndarray]) -> dict:
    return metrics_record(name, 'step', 7, N * DT, arrays['err'], arrays['F1_C1'],
                          arrays['u'], wall_s=0.5)


def _table_rows(md: str) -> dict[tuple[str, str], list[str]]:
    rows = {}
    for line in md.splitlines():
        cells = [c.strip() for c in line.strip().strip('|').split('|')]
        if len(cells) == 7 and cells[0] in ('boom', 'arm', 'bucket'):
            rows[(cells[0], cells[1])] = cells[2:]
    return rows


def test_trace_arrays_keeps_complete_signals_only() -> None:
    a = report.trace_arrays(_synthetic_trace(with_nn=False))
    assert {'t', 'q', 'q_ref', 'u', 'err', 'e1', 'F1_C1'} <= set(a)
    assert 'nn2' not in a and 'nn3' not in a            # recorded for no step: left out
    assert a['err'].shape == (N, 3)
    assert np.degrees(a['err'][0]) == pytest.approx([1.0, 2.0, 0.0])


def test_metrics_and_table_of_a_known_trace() -> None:
    a = report.trace_arrays(_synthetic_trace(with_nn=True))
    r = _record('C1', a)
    j = r['joints']
    assert j['boom'] == pytest.approx({'max_abs_deg': 1.0, 'mean_abs_deg': 1.0,
                                       'std_deg': 1.0, 'rms_deg': 1.0})
    assert j['arm'] == pytest.approx({'max_abs_deg': 2.0, 'mean_abs_deg': 1.0,
                                      'std_deg': 1.0, 'rms_deg': math.sqrt(2.0)})
    assert j['bucket'] == pytest.approx({'max_abs_deg': 3.0, 'mean_abs_deg': 0.03,
                                         'std_deg': math.sqrt(0.0891), 'rms_deg': 0.3})
    assert r['funnel_breaches'] == 51
    assert r['valve_travel_V_per_s'] == pytest.approx(3.0)
    assert r['max_abs_voltage_V'] == pytest.approx(2.0)
    assert r['realtime_factor'] == pytest.approx(2.0)

    md = report.comparison_markdown([r, dict(r, controller='PID')], noise=False)
    assert TABLE_HEADER in md and 'seed 7' in md and 'no sensor noise' in md
    # two tables: boom/arm (Table 2) then all joints, so "bucket" rows appear once
    assert md.count('| bucket | C1 |') == 1 and md.count('| boom | C1 |') == 2
    rows = _table_rows(md)
    assert rows[('boom', 'C1')] == ['1.0000', '1.0000', '1.0000', '1.0000', '51']
    assert rows[('arm', 'PID')] == ['2.0000', '1.0000', '1.0000', '1.4142', '51']
    assert rows[('bucket', 'C1')] == ['3.0000', '0.0300', '0.2985', '0.3000', '51']
    assert '| C1 | 51 | 3.000 | 2.000 | 0.50 | 2.00 |' in md      # run summary row
    assert table_markdown([r]).count('\n') == 4                   # header, rule, 2 joints


def test_nonfinite_error_counts_as_breach_and_is_written_as_null() -> None:
    a = report.trace_arrays(_synthetic_trace(with_nn=False))
    err = a['err'].copy()
    err[60:, 0] = np.nan                                 # the run "diverged" at k = 60
    r = metrics_record('C2', 'nominal', 0, 1.0, err, a['F1_C1'], a['u'], wall_s=0.0)
    assert r['funnel_breaches'] == 50 + 40               # arm k < 50, NaN rows k >= 60
    bad = report.nonfinite_fields(r)
    assert 'joints.boom.max_abs_deg' in bad and 'realtime_factor' in bad
    safe = report.json_safe(r)
    text = json.dumps(safe, allow_nan=False)             # strict JSON is possible
    back = json.loads(text)
    assert back['joints']['boom']['max_abs_deg'] is None
    assert back['joints']['arm']['max_abs_deg'] == pytest.approx(2.0)


def test_write_figures_from_synthetic_traces(tmp_path: Path) -> None:
    c1 = report.trace_arrays(_synthetic_trace(with_nn=True))
    pid = report.trace_arrays(_synthetic_trace(with_nn=False))
    records = [_record('C1', c1), _record('PID', pid)]
    written = report.write_figures(tmp_path, {'C1': c1, 'PID': pid}, records, 'step',
                                   step_onset_s=0.3)
    assert {p.name for p in written} == STEP_PNGS
    for p in written:
        assert p.read_bytes()[:8] == b'\x89PNG\r\n\x1a\n' and p.stat().st_size > 5000
    # no controller with network estimates, no step: fig8 and figs 10/11 are skipped
    only_pid = report.write_figures(tmp_path / 'pid', {'PID': pid}, records[1:], 'nominal')
    assert {p.name for p in only_pid} == STEP_PNGS - {'fig8_nn.png',
                                                       'fig10_boom_error_step.png',
                                                       'fig11_arm_error_step.png'}


def test_summary_line_names_controller_and_speed() -> None:
    r = _record('C3', report.trace_arrays(_synthetic_trace(with_nn=False)))
    line = report.summary_line(r)
    assert '\n' not in line and line.startswith('C3 on step')
    assert 'realtime factor 2.00' in line and 'breaches 51' in line


# --------------------------------------------------------------------------- CLI

def test_run_writes_the_documented_metrics_object(tmp_path: Path, capsys) -> None:
    out = tmp_path / 'sub' / 'run.json'
    rc = exca_eval(['run', '--controller', 'PID', '--scenario', 'nominal', '--seed', '3',
                    '--duration', '2', '--json', str(out)])
    assert rc == 0
    text = out.read_text()
    data = json.loads(text)
    assert 'NaN' not in text and 'Infinity' not in text
    assert set(data) == RECORD_KEYS
    assert (data['controller'], data['scenario'], data['seed']) == ('PID', 'nominal', 3)
    assert data['duration_s'] == 2.0
    assert set(data['joints']) == {'boom', 'arm', 'bucket'}
    for stats in data['joints'].values():
        assert set(stats) == STAT_KEYS
        assert all(isinstance(v, float) and math.isfinite(v) and v >= 0.0
                   for v in stats.values())
        assert stats['mean_abs_deg'] <= stats['rms_deg'] <= stats['max_abs_deg']
    assert isinstance(data['funnel_breaches'], int) and 0 <= data['funnel_breaches'] <= 200
    assert 0.0 <= data['max_abs_voltage_V'] <= 10.0
    assert data['wall_s'] > 0.0
    assert data['realtime_factor'] == pytest.approx(2.0 / data['wall_s'])
    stdout = capsys.readouterr().out
    assert 'PID on nominal' in stdout and 'realtime factor' in stdout
    # the same numbers as the library call (the loop is deterministic for a seed)
    record, _ = evaluate('PID', 'nominal', 3, 2.0, True)
    assert data['joints'] == record['joints']
    assert data['funnel_breaches'] == record['funnel_breaches']
    assert data['valve_travel_V_per_s'] == pytest.approx(record['valve_travel_V_per_s'])


def test_compare_writes_metrics_table_and_figures(tmp_path: Path, capsys) -> None:
    out = tmp_path / 'cmp'
    rc = exca_eval(['compare', '--scenario', 'step', '--duration', '1.5', '--seed', '1',
                    '--controllers', 'C3,PID', '--jobs', '2', '--out', str(out)])
    assert rc == 0
    records = json.loads((out / 'metrics.json').read_text())
    assert isinstance(records, list) and len(records) == 2
    assert [r['controller'] for r in records] == ['C3', 'PID']      # --controllers order
    for r in records:
        assert set(r) == RECORD_KEYS
        assert (r['scenario'], r['seed'], r['duration_s']) == ('step', 1, 1.5)
    table = (out / 'table.md').read_text()
    assert TABLE_HEADER in table
    rows = _table_rows(table)
    for r in records:
        for joint in ('boom', 'arm', 'bucket'):
            cells = rows[(joint, r['controller'])]
            assert float(cells[0]) == pytest.approx(r['joints'][joint]['max_abs_deg'], abs=1e-4)
            assert int(cells[4]) == r['funnel_breaches']
    for name in STEP_PNGS:
        assert (out / name).stat().st_size > 5000, name
    stdout = capsys.readouterr().out
    assert TABLE_HEADER in stdout and '| arm | PID |' in stdout


def test_commissioned_runs_the_ramp_test_first_and_says_so(tmp_path: Path) -> None:
    """--commissioned: the metrics object carries the deadband the ramp test measured.

    Measured on the scenario's plant (0.15 V); the run is the library's commissioned run, and the
    table says which deadband the controllers compensated.
    """
    from exca_funnel_control.evaluation.deadband_id import measured_deadband
    out = tmp_path / 'c'
    rc = exca_eval(['compare', '--scenario', 'nominal', '--duration', '1', '--seed', '2',
                    '--controllers', 'C1', '--jobs', '1', '--no-figures', '--commissioned',
                    '--out', str(out)])
    assert rc == 0
    (record,) = json.loads((out / 'metrics.json').read_text())
    assert set(record) == RECORD_KEYS | {'commissioned_deadband_V'}
    deadband = measured_deadband(seed=2)
    assert record['commissioned_deadband_V'] == deadband == pytest.approx(0.15, abs=0.01)
    library, _ = evaluate('C1', 'nominal', 2, 1.0, True, deadband_V=deadband)
    assert record['joints'] == library['joints']
    plain, _ = evaluate('C1', 'nominal', 2, 1.0, True)
    assert record['joints'] != plain['joints']
    assert f'Commissioned: the controllers compensate the deadband the ramp test measured ' \
           f'on the plant ({deadband:.3f} V)' in (out / 'table.md').read_text()


def test_compare_no_figures_in_process(tmp_path: Path) -> None:
    out = tmp_path / 'nf'
    rc = exca_eval(['compare', '--scenario', 'nominal', '--duration', '1', '--no-noise',
                    '--controllers', 'PID', '--jobs', '1', '--no-figures', '--out', str(out)])
    assert rc == 0
    assert sorted(p.name for p in out.iterdir()) == ['metrics.json', 'table.md']
    assert len(json.loads((out / 'metrics.json').read_text())) == 1


@pytest.mark.parametrize('argv, needle', [
    (['run', '--controller', 'PID', '--scenario', 'bogus'], 'bogus'),
    (['run', '--controller', 'C9', '--scenario', 'step'], 'C9'),
    (['run', '--controller', 'PID', '--scenario', 'step', '--duration', '-1'], '--duration'),
    (['compare', '--scenario', 'landslide'], 'landslide'),
    (['compare', '--scenario', 'step', '--controllers', 'C1,XX'], 'XX'),
    (['compare', '--scenario', 'step', '--controllers', 'C1,C1'], 'twice'),
    (['compare', '--scenario', 'step', '--jobs', '0'], '--jobs'),
    (['seeds', '--scenario', 'step', '--seeds', '5-2'], '--seeds'),
    (['seeds', '--scenario', 'step', '--seeds', 'x'], '--seeds'),
    (['seeds', '--scenario', 'dune'], 'dune'),
    (['run', '--controller', 'C1', '--scenario', 'step', '--sensor-latency', 'nan'],
     '--sensor-latency'),
    (['compare', '--scenario', 'step', '--sensor-latency', '2'], '--sensor-latency'),
    (['seeds', '--scenario', 'step', '--faults', 'faults/none_such.yaml'], '--faults'),
    (['run', '--controller', 'C1', '--scenario', 'step', '--faults',
      'scenarios/step.yaml'], '--faults'),
])
def test_bad_input_exits_2_naming_it(tmp_path: Path, capsys, argv: list[str],
                                     needle: str) -> None:
    dest = ['--json', str(tmp_path / 'x.json')] if argv[0] == 'run' else ['--out',
                                                                         str(tmp_path / 'o')]
    assert exca_eval(argv + dest) == 2
    assert needle in capsys.readouterr().err
    assert not (tmp_path / 'x.json').exists() and not (tmp_path / 'o' / 'metrics.json').exists()


@pytest.mark.parametrize('command', ['run', 'compare', 'seeds'])
def test_help_gives_every_option_with_units(command: str, capsys) -> None:
    with pytest.raises(SystemExit) as exc:
        exca_eval([command, '--help'])
    assert exc.value.code == 0
    text = capsys.readouterr().out
    for opt in ('--scenario', '--seed', '--duration', '--no-noise', '--sensor-latency',
                '--faults'):
        assert opt in text          # "--seed" is also a prefix of "--seeds"
    assert '[s]' in text and '[deg]' in text
    if command in ('compare', 'seeds'):
        assert '--jobs' in text and '--no-figures' in text and '--controllers' in text


def test_run_with_latency_and_faults_records_them_and_the_controller_sees_them(
        tmp_path: Path) -> None:
    """--sensor-latency and --faults reach the in-process loop.

    The stamps the controller predicts by (a clock 20 ms behind) change its run; the metrics name
    both.
    """
    faults = tmp_path / 'behind.yaml'
    faults.write_text('name: behind\nfaults:\n  - {kind: clock_offset, offset_s: -0.02}\n')
    runs = {}
    for name, extra in (('plain', []), ('latency', ['--sensor-latency', '0.005']),
                        ('behind', ['--faults', str(faults)])):
        path = tmp_path / f'{name}.json'
        assert exca_eval(['run', '--controller', 'C1', '--scenario', 'nominal', '--duration',
                          '6', '--json', str(path)] + extra) == 0
        runs[name] = json.loads(path.read_text())
    assert 'sensor_latency_s' not in runs['plain'] and 'faults' not in runs['plain']
    assert runs['latency']['sensor_latency_s'] == 0.005
    assert runs['behind']['faults'] == ['clock_offset(offset_s=-0.02) from 0 s']
    arm = {k: r['joints']['arm']['max_abs_deg'] for k, r in runs.items()}
    assert len(set(arm.values())) == 3, arm
    # a stamp 20 ms too old makes the controller predict 20 ms ahead: the arm suffers
    assert arm['behind'] > 1.5 * arm['plain'], arm


def test_report_and_cli_import_without_matplotlib_or_rclpy() -> None:
    import subprocess
    import sys
    code = ("import sys; sys.modules['rclpy'] = None; sys.modules['matplotlib'] = None\n"
            "import exca_funnel_control.evaluation.report, exca_funnel_control.evaluation.cli\n"
            "exca_funnel_control.evaluation.cli.build_parser()\n")
    proc = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                          timeout=60)
    assert proc.returncode == 0, proc.stderr


def test_a_failing_run_is_reported_and_the_others_are_kept(tmp_path: Path, capsys,
                                                            monkeypatch) -> None:
    import exca_funnel_control.evaluation.closed_loop as closed_loop
    from exca_funnel_control.model.types import FunnelBreach
    real = closed_loop.evaluate

    def evaluate_or_fail(controller: str, *args, **kwargs):
        if controller == 'C2':
            raise FunnelBreach(1, 0, 0.2, 0.1)       # does not survive pickling as is
        return real(controller, *args, **kwargs)

    monkeypatch.setattr(closed_loop, 'evaluate', evaluate_or_fail)
    out = tmp_path / 'f'
    rc = exca_eval(['compare', '--scenario', 'nominal', '--duration', '0.5', '--jobs', '1',
                    '--controllers', 'C2,PID', '--no-figures', '--out', str(out)])
    assert rc == 1
    err = capsys.readouterr().err
    assert 'C2 on nominal failed: FunnelBreach' in err
    assert [r['controller'] for r in json.loads((out / 'metrics.json').read_text())] == ['PID']
    assert '| boom | C2 |' not in (out / 'table.md').read_text()
    rc = exca_eval(['run', '--controller', 'C2', '--scenario', 'nominal', '--duration', '0.5',
                    '--json', str(tmp_path / 'c2.json')])
    assert rc == 1 and not (tmp_path / 'c2.json').exists()
    assert 'funnel breach' in capsys.readouterr().err


# --------------------------------------------------------------------------- seeds

@pytest.mark.parametrize('text, seeds', [
    ('0-7', list(range(8))), ('3', [3]), ('1,5,9', [1, 5, 9]), ('0-2, 10,1', [0, 1, 2, 10]),
    ('4-4,4', [4]), (' 2 ,', [2]),
])
def test_parse_seeds(text: str, seeds: list[int]) -> None:
    assert parse_seeds(text) == seeds


@pytest.mark.parametrize('text, needle', [
    ('', 'no seed'), (' , ', 'no seed'), ('7-3', '0 <= N <= M'), ('-1', 'not a seed'),
    ('1.5', 'not a seed'), ('a-b', 'not a seed'), ('1-2-3', 'not a seed'),
    (f'0-{MAX_SEEDS}', f'more than {MAX_SEEDS}'),
])
def test_parse_seeds_rejects_naming_the_option(text: str, needle: str) -> None:
    with pytest.raises(ValueError, match='--seeds') as exc:
        parse_seeds(text)
    assert needle in str(exc.value)


def _seed_record(controller: str, seed: int, boom_max: float, boom_mean: float,
                 arm_max: float, breaches: int = 0) -> dict:
    stats = {'max_abs_deg': 0.0, 'mean_abs_deg': 0.0, 'std_deg': 0.0, 'rms_deg': 0.0}
    joints = {'boom': dict(stats, max_abs_deg=boom_max, mean_abs_deg=boom_mean),
              'arm': dict(stats, max_abs_deg=arm_max, mean_abs_deg=arm_max / 4.0),
              'bucket': dict(stats)}
    return {'controller': controller, 'scenario': 'nominal', 'seed': seed, 'duration_s': 20.0,
            'joints': joints, 'funnel_breaches': breaches}


def _cells(md: str, first: str, second: str) -> list[str]:
    for line in md.splitlines():
        cells = [c.strip() for c in line.strip().strip('|').split('|')]
        if cells[:2] == [first, second]:
            return cells[2:]
        if cells[0] == first and second == '' and len(cells) == 5:
            return cells[1:]
    raise AssertionError(f'no row {first} {second}')


def test_seed_summary_by_hand() -> None:
    # C1: boom max 0.2, 0.5, 0.3 (seeds 0-2); C2: 0.4, 0.4, None (seed 2 diverged)
    records = [_seed_record('C1', 0, 0.2, 0.10, 0.30, 0),
               _seed_record('C1', 1, 0.5, 0.12, 0.28, 3),
               _seed_record('C1', 2, 0.3, 0.11, 0.29, 1),
               _seed_record('C2', 0, 0.4, 0.15, 0.40, 0),
               _seed_record('C2', 1, 0.4, 0.11, 0.20, 0),
               _seed_record('C2', 2, None, None, 0.41, 2000)]    # type: ignore[arg-type]
    md = report.seed_summary_markdown(records, noise=True)
    assert 'over 3 noise seeds: scenario nominal, 20 s, sensor noise on' in md
    assert 'Seeds: 0, 1, 2.' in md
    # runs, best, median, worst (seed), mean median, mean worst, breaches (runs with any)
    assert _cells(md, 'boom', 'C1') == ['3', '0.2000', '0.3000', '0.5000 (1)', '0.1100',
                                        '0.1200', '4 (2)']
    assert _cells(md, 'boom', 'C2') == ['3', '0.4000', '0.4000', 'inf (2)', '0.1500',
                                        'inf', '2000 (1)']
    assert _cells(md, 'arm', 'C1')[1:4] == ['0.2800', '0.2900', '0.3000 (0)']
    # C1 below C2: boom max seeds 0, 2 (not 1); boom mean 0, 2 (0.12 > 0.11 at 1);
    # arm max seeds 0, 2 (0.28 > 0.20 at 1); arm mean = arm max / 4: the same
    assert _cells(md, 'C2', '') == ['2 of 3', '2 of 3', '2 of 3', '2 of 3']
    # without C1 there is nothing to rank against
    assert 'against the others' not in report.seed_summary_markdown(records[3:])
    with pytest.raises(ValueError):
        report.seed_summary_markdown([])


def test_seeds_command_runs_every_pair(tmp_path: Path, capsys) -> None:
    out = tmp_path / 'seeds'
    rc = exca_eval(['seeds', '--scenario', 'nominal', '--seeds', '0-1', '--duration', '0.5',
                    '--controllers', 'PID,C3', '--jobs', '1', '--out', str(out)])
    assert rc == 0
    records = json.loads((out / 'metrics.json').read_text())
    assert [(r['controller'], r['seed']) for r in records] == [('PID', 0), ('PID', 1),
                                                                ('C3', 0), ('C3', 1)]
    for r in records:
        assert set(r) == RECORD_KEYS and r['duration_s'] == 0.5
    # each record is the library's run for its seed, and the seeds differ (noise)
    pid1, _ = evaluate('PID', 'nominal', 1, 0.5, True)
    assert records[1]['joints'] == pid1['joints']
    assert records[0]['joints'] != records[1]['joints']
    table = (out / 'table.md').read_text()
    assert 'over 2 noise seeds' in table and 'against the others' not in table
    best, median, worst = _cells(table, 'arm', 'C3')[1:4]
    arm = sorted(r['joints']['arm']['max_abs_deg'] for r in records if r['controller'] == 'C3')
    assert float(best) == pytest.approx(arm[0], abs=1e-4)
    assert float(median) == pytest.approx(0.5 * (arm[0] + arm[1]), abs=1e-4)
    assert float(worst.split()[0]) == pytest.approx(arm[1], abs=1e-4)
    assert (out / 'fig_seeds.png').stat().st_size > 5000
    stdout = capsys.readouterr().out
    assert '[4/4]' in stdout and '| arm | C3 |' in stdout


# --------------------------------------------------------------------------- the CLI as a table

def _subparsers() -> dict:
    import argparse

    from exca_funnel_control.evaluation.cli import build_parser
    parser = build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return sub.choices


def test_top_help_is_the_command_table_and_short(capsys) -> None:
    from exca_funnel_control.evaluation.cli import COMMANDS
    with pytest.raises(SystemExit) as exc:
        exca_eval(['--help'])
    assert exc.value.code == 0
    lines = capsys.readouterr().out.splitlines()
    assert len(lines) <= 25, '\n'.join(lines)
    assert list(_subparsers()) == [c.name for c in COMMANDS]
    for c in COMMANDS:
        # one line per command: its name, then its summary
        assert any(line.split() == [c.name, *c.summary.split()] for line in lines), c.name


def test_every_subcommand_help_ends_with_an_example_of_itself(capsys) -> None:
    for name, p in _subparsers().items():
        text = p.format_help().rstrip().splitlines()
        start = max(i for i, line in enumerate(text) if line == 'example:')
        examples = [line.strip() for line in text[start + 1:]]
        assert examples and all(e.startswith(f'exca_eval {name} ') for e in examples), name
        # the example parses (a typo in an option would exit 2)
        for e in examples:
            p.parse_args(e.split()[2:])


def test_every_option_is_read_by_some_handler() -> None:
    """A flag that is parsed and never read (a dead flag) fails here."""
    import re

    src = '\n'.join(p.read_text(encoding='utf-8') for p in
                    (Path(__file__).resolve().parents[2] / 'exca_funnel_control' /
                     'evaluation').glob('*.py'))
    for name, p in _subparsers().items():
        for action in p._actions:
            if action.dest in ('help', 'func'):
                continue
            assert re.search(rf'args\.{action.dest}\b|getattr\(args, \"{action.dest}\"', src), \
                f'{name} {action.option_strings}: parsed but never read'
    with pytest.raises(SystemExit) as exc:
        exca_eval(['demo', '--sim-time'])              # removed: it was never read
    assert exc.value.code == 2


def test_shared_options_have_one_text_and_one_default() -> None:
    """--commissioned, --jobs, --controllers.

    Declared once (options.py), so every subcommand that has one says the same, save for where the
    ramp test runs.
    """
    seen: dict[str, dict] = {'--commissioned': {}, '--jobs': {}, '--controllers': {}}
    for name, p in _subparsers().items():
        for action in p._actions:
            for opt in set(action.option_strings) & set(seen):
                seen[opt][name] = (action.default, action.help)
    assert sorted(seen['--commissioned']) == ['campaign', 'compare', 'demo', 'run', 'seeds',
                                              'soak']
    assert sorted(seen['--jobs']) == sorted(seen['--controllers']) == ['campaign', 'compare',
                                                                        'seeds']
    for name, (default, text) in seen['--commissioned'].items():
        assert default is False
        assert text.startswith("commission first, as on a machine: run the ramp test of "
                               "'exca_eval deadband' on "), name
        assert 'and let the controllers compensate the deadband it measured [V], C1/C2/C3 ' \
            'with the gains that go with a measured deadband' in text, name
        assert text.endswith('Default: the configured deadband (0.1 V, config/excavator.yaml)')
    for opt in ('--jobs', '--controllers'):
        assert len({(d, t.split(';')[0]) for d, t in seen[opt].values()}) == 1, opt
    assert _subparsers()['compare'].parse_args(['--scenario', 'step', '--out', 'x']).jobs is None


def test_jobs_default_to_the_usable_cores_and_refuse_zero() -> None:
    from exca_funnel_control.evaluation import options, runner
    assert options.jobs(None) == runner.usable_cores() >= 1
    assert options.jobs(3) == 3
    with pytest.raises(ValueError, match='--jobs = 0'):
        options.jobs(0)


@pytest.mark.parametrize('jobs', [1, 2])
def test_runner_makes_a_failing_run_a_record(jobs: int) -> None:
    from exca_funnel_control.evaluation.options import check_duration
    from exca_funnel_control.evaluation.runner import run_all
    outcomes = sorted(run_all(check_duration, [1.0, -1.0, 2.0], jobs), key=lambda o: o.task)
    assert [(o.task, o.failure) for o in outcomes] == [
        (-1.0, 'ValueError: --duration = -1.0: must be a finite number of seconds > 0'),
        (1.0, None), (2.0, None)]


def test_runner_makes_a_dead_worker_a_record() -> None:
    import os

    from exca_funnel_control.evaluation.runner import run_all
    outcomes = list(run_all(os._exit, [3, 3], jobs=2))      # each worker dies at once
    assert len(outcomes) == 2
    assert all(o.result is None and o.failure.startswith('BrokenProcessPool') for o in outcomes)


def test_run_with_gains_sets_them_over_the_defaults_and_records_them(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out_default, out_full = tmp_path / 'default.json', tmp_path / 'full.json'
    common = ['run', '--controller', 'C1', '--scenario', 'nominal', '--duration', '0.5',
              '--no-noise']
    assert exca_eval([*common, '--json', str(out_default)]) == 0
    assert exca_eval([*common, '--gains', '{"nn_mode": "full"}', '--json', str(out_full)]) == 0
    default, full = (json.loads(p.read_text()) for p in (out_default, out_full))
    assert full['gains_overrides'] == {'nn_mode': 'full'} and 'gains_overrides' not in default
    # the paper's network mode has no model feed-forward: the arm drops further at first
    assert full['joints']['arm']['max_abs_deg'] > default['joints']['arm']['max_abs_deg']
    capsys.readouterr()
    assert exca_eval(['run', '--controller', 'PID', '--scenario', 'nominal', '--gains',
                      '{"nn_mode": "full"}', '--json', str(tmp_path / 'x.json')]) == 2
    assert '--gains: not for PID' in capsys.readouterr().err
    assert exca_eval([*common, '--gains', '[1]', '--json', str(tmp_path / 'y.json')]) == 2
