# SPDX-License-Identifier: Apache-2.0
"""``exca_eval bench --quick`` and a one-pass ``exca_eval soak``: the commands work.

A benchmark is not a timed test: these check the JSON's shape and that every figure is
a finite positive number, never how large it is (the machine is shared and stalls).
The figures themselves are in docs/benchmarks.md.
"""
from __future__ import annotations

import json
import math
from pathlib import Path
import subprocess
import sys
from typing import Any

import pytest

REPO = Path(__file__).resolve().parents[2]
CONTROLLERS = ('C1', 'C2', 'C3', 'PID')


def _exca_eval(args: list[str], env: dict[str, str] | None = None,
               timeout: float = 180.0) -> subprocess.CompletedProcess:
    proc = subprocess.run([sys.executable, '-m', 'exca_funnel_control.evaluation.cli', *args],
                          cwd=REPO, env=env, capture_output=True, text=True, timeout=timeout)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    return proc


def _positive(value: Any, where: str) -> None:
    assert isinstance(value, (int, float)) and not isinstance(value, bool), (where, value)
    assert math.isfinite(value) and value > 0.0, (where, value)


@pytest.mark.serial          # a real-time controller process over DDS (pytest.ini)
def test_bench_quick_writes_every_figure(ros_env: dict[str, str], tmp_path: Path) -> None:
    pytest.importorskip('rclpy')
    out = tmp_path / 'bench.json'
    _exca_eval(['bench', '--quick', '--json', str(out),
                '--domain-id', ros_env['ROS_DOMAIN_ID']], env=ros_env)
    data = json.loads(out.read_text(encoding='utf-8'))

    for name in ('controller_step_us', 'controller_step_us_back_to_back'):
        assert set(data[name]) == set(CONTROLLERS)
        for kind, stats in data[name].items():
            for key in ('p50', 'p99', 'max'):
                _positive(stats[key], f'{name}.{kind}.{key}')
            assert stats['p50'] <= stats['p99'] <= stats['max']
            assert stats['n'] > 100
    for key in ('p50', 'p99'):
        _positive(data['dds_latency_ms'][key], f'dds_latency_ms.{key}')
        # a deviation from 10 ms: 0 is possible in principle (an interval of exactly
        # 10 000 000 ns), so only its sign is checked
        jitter = data['period_jitter_ms'][key]
        assert math.isfinite(jitter) and jitter >= 0.0, jitter
    assert data['dds']['ticks_paired'] > 50 and data['dds']['controller_exit_code'] == 0
    # the node's own step times, one a tick (2 s at 100 Hz)
    assert data['dds']['node_step_compute_us']['n'] > 100
    _positive(data['dds']['node_step_compute_us']['p99'], 'dds.node_step_compute_us.p99')
    event = data['dds_trigger_samples']           # the same, stepping on the sample
    assert event['trigger'] == 'samples' and event['controller_exit_code'] == 0
    assert event['ticks_paired'] > 50
    for key in ('p50', 'p99'):
        _positive(event['dds_latency_ms'][key], f'dds_trigger_samples.dds_latency_ms.{key}')
    _positive(data['plant_realtime_factor'], 'plant_realtime_factor')
    _positive(data['closed_loop_realtime_factor'], 'closed_loop_realtime_factor')
    fraction = data['period_fraction']
    assert set(fraction['controller_step_p99']) == set(CONTROLLERS)
    for key in ('plant_wall_per_period', 'closed_loop_wall_per_period', 'dds_latency_p99'):
        _positive(fraction[key], f'period_fraction.{key}')
    machine = data['machine']
    for key in ('cpu_model', 'python', 'numpy', 'pinocchio'):
        assert isinstance(machine[key], str) and machine[key], key
    _positive(machine['cores_logical'], 'machine.cores_logical')
    assert len(machine['load_average']) == 3


def test_soak_one_pass_writes_summary_and_figure(tmp_path: Path) -> None:
    out = tmp_path / 'soak.json'
    png = tmp_path / 'soak.png'
    # 0.002 h = 7.2 s: rounded up to one 10 s pass
    _exca_eval(['soak', '--hours', '0.002', '--json', str(out), '--png', str(png)])
    data = json.loads(out.read_text(encoding='utf-8'))
    assert data['complete'] and data['passes_done'] == 1 and len(data['passes']) == 1
    record = data['passes'][0]
    for j in range(3):
        _positive(record['max_abs_error_deg'][j], 'max_abs_error_deg')
        assert len(record['nn2_W_norm']) == 3 and len(record['observer_d']) == 3
    _positive(record['rss_MB'], 'rss_MB')
    _positive(data['realtime_factor'], 'realtime_factor')
    assert data['state_finite'] is True
    assert png.read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'
    assert data['commissioned_deadband_V'] is None


def test_soak_commissioned_measures_the_deadband_first(tmp_path: Path) -> None:
    """--commissioned: the summary names the estimate.

    Which is the ramp test's on the soak's plant (seed 0), and the pass differs from the
    uncommissioned one.
    """
    from exca_funnel_control.evaluation.deadband_id import measured_deadband
    out = tmp_path / 'soak.json'
    _exca_eval(['soak', '--hours', '0.002', '--commissioned', '--json', str(out)])
    data = json.loads(out.read_text(encoding='utf-8'))
    assert data['commissioned_deadband_V'] == measured_deadband(seed=0)
    plain = tmp_path / 'plain.json'
    _exca_eval(['soak', '--hours', '0.002', '--json', str(plain)])
    assert (data['passes'][0]['max_abs_error_deg']
            != json.loads(plain.read_text(encoding='utf-8'))['passes'][0]['max_abs_error_deg'])


def test_soak_refuses_a_bad_duration(tmp_path: Path) -> None:
    proc = subprocess.run([sys.executable, '-m', 'exca_funnel_control.evaluation.cli', 'soak',
                           '--hours', '-1', '--json', str(tmp_path / 'x.json')], cwd=REPO,
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2 and '--hours' in proc.stderr


def test_step_floor_script_times_every_piece(tmp_path: Path) -> None:
    """scripts/step_floor.py (the floor under the step bar) runs and writes its table."""
    out = tmp_path / 'floor.json'
    proc = subprocess.run([sys.executable, 'scripts/step_floor.py', '--steps', '20',
                           '--sleep-ms', '1', '--json', str(out)], cwd=REPO,
                          capture_output=True, text=True, timeout=120.0)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    rows = json.loads(out.read_text(encoding='utf-8'))['rows']
    expected = {'empty call', 'np.array(3 floats)', 'float loop', 'pin.crba',
                'pin.crba + 2 pin.rnea', 'PID step', 'C1 step'}
    assert expected <= set(rows)
    for name, row in rows.items():
        for how in ('paced', 'back_to_back'):
            stats = row[how]
            for key in ('p50', 'p99', 'max'):
                _positive(stats[key], f'{name}.{how}.{key}')
            assert stats['p50'] <= stats['p99'] <= stats['max']
        assert name in proc.stdout


def test_campaign_scale_script_times_a_local_and_a_dask_campaign(tmp_path: Path) -> None:
    """scripts/campaign_scale.py runs a campaign per cell, on the pool and on its own Dask cluster.

    Every cell's figures are there and positive, and the Dask cluster it started is gone.
    """
    pytest.importorskip('distributed')
    for extra, where in (([], 'local pool'), (['--dask-workers', '1'], 'Dask, 1 workers')):
        out = tmp_path / f'scale{len(extra)}.json'
        proc = subprocess.run([sys.executable, 'scripts/campaign_scale.py', '--plants', '2',
                               '--durations', '0.5', '--jobs', '2', *extra, '--json', str(out)],
                              cwd=REPO, capture_output=True, text=True, timeout=180.0)
        assert proc.returncode == 0, proc.stdout + proc.stderr
        (cell,) = json.loads(out.read_text(encoding='utf-8'))['cells']
        assert cell['where'].startswith(where) and where in proc.stdout
        assert (cell['plants'], cell['duration_s'], cell['runs']) == (2, 0.5, 2)
        assert cell['failed_runs'] == 0
        for key in ('wall_s', 'plants_per_min', 'run_wall_s_mean'):
            _positive(cell[key], key)
    left = subprocess.run(['pgrep', '-f', 'dask (scheduler|worker)'], capture_output=True)
    assert left.returncode == 1, left.stdout     # no dask process left behind
