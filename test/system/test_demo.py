# SPDX-License-Identifier: Apache-2.0
"""``exca_eval demo``: the two nodes over DDS on a short leveling run, and its outputs.

Short runs (3-4 s of reference, about 15 s wall each): the command line on the system
clock (table printed, metrics.json, figures, the rosbag2/MCAP folder read back with
``rosbags`` and cross-checked against metrics.json), and the step scenario on simulated
time (its event comes 3 s into the trajectory, as in-process).
"""
from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

pytest.importorskip('rclpy')
rosbag2 = pytest.importorskip('rosbags.rosbag2')
typesys = pytest.importorskip('rosbags.typesys')

from exca_funnel_control.control.backstepping import C1_F1  # noqa: E402
from exca_funnel_control.evaluation import cli  # noqa: E402
from exca_funnel_control.evaluation.demo import DemoOptions, select_control_instants  # noqa: E402
from exca_funnel_control.evaluation.metrics import metrics_record  # noqa: E402
from exca_funnel_control.model.params import JOINT_LABELS, JOINT_NAMES  # noqa: E402
from exca_funnel_control.reference.leveling import LevelingPass  # noqa: E402

# real-time ROS processes: run apart from the other tests, one at a time (pytest.ini, "serial")
pytestmark = pytest.mark.serial

#: The controller the demo tests run. These tests are about the two processes and the
#: outputs, not a control law. C1 misses its deadlines when the machine is saturated (the
#: plant's clock keeps real-time pace and does not wait for a starved controller), and
#: then breaches its funnel and stops safely; a test suite on 2 busy cores must not
#: depend on that. PID is indifferent to it.
CONTROLLER = 'PID'
DURATION_S = 4.0         # 1 s dwell and 3 s of the first stroke
#: The demo command's scenario: the step load, 3 s into the trajectory, so that one run
#: shows the outputs and the scenario's events shifted to the trajectory's start
SCENARIO = 'step'
RUN_KEYS = {'controller', 'scenario', 'seed', 'duration_s', 'joints', 'funnel_breaches',
            'valve_travel_V_per_s', 'max_abs_voltage_V', 'wall_s', 'realtime_factor'}
STAT_KEYS = {'max_abs_deg', 'mean_abs_deg', 'std_deg', 'rms_deg'}
SIGNAL_TOPICS = {f'/funnel_controller/{n}' for n in (
    'reference', 'tracking_error', 'funnel_bounds', 'transformed_errors', 'virtual_controls',
    'nn_estimates', 'estimated_state', 'step_compute_time')}
CONTRACT_TOPICS = {'/joint_states', '/cylinder_pressures', '/valve_voltages',
                   '/plant_sim/true_joint_states', '/diagnostics',
                   '/funnel_controller/joint_trajectory'} | SIGNAL_TOPICS


def _read_bag(path: Path) -> tuple[dict[str, int], dict[str, list[tuple[int, Any]]], Any]:
    """Message counts per topic, and every message of some topics deserialized."""
    store = typesys.get_typestore(typesys.Stores.ROS2_JAZZY)
    counts: dict[str, int] = {}
    kept: dict[str, list[tuple[int, Any]]] = {}
    wanted = {'/plant_sim/true_joint_states', '/valve_voltages', '/diagnostics',
              '/funnel_controller/joint_trajectory'}
    with rosbag2.Reader(path) as reader:
        for conn in reader.connections:
            counts[conn.topic] = conn.msgcount
        for conn, t_ns, raw in reader.messages():
            if conn.topic in wanted:
                kept.setdefault(conn.topic, []).append(
                    (t_ns, store.deserialize_cdr(raw, conn.msgtype)))
    return counts, kept, store


def _stamp(msg: Any) -> float:
    return msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9


@pytest.fixture
def own_domain(ros_env: dict[str, str], monkeypatch: pytest.MonkeyPatch) -> int:
    """Return a ROS domain of this test's own for the demo (it reads ROS_DOMAIN_ID)."""
    monkeypatch.setenv('ROS_DOMAIN_ID', ros_env['ROS_DOMAIN_ID'])
    return int(ros_env['ROS_DOMAIN_ID'])


def test_demo_command_prints_the_table_and_writes_metrics_figures_and_a_readable_bag(
        own_domain: int, tmp_path: Path, capsys: pytest.CaptureFixture[str],
        monkeypatch: pytest.MonkeyPatch) -> None:
    """``exca_eval demo --commissioned`` on the step scenario: outputs, step, commissioning.

    The ramp test runs over DDS against a plant_sim of its own, here on the boom only to
    keep the test short. That plant is stopped cleanly, and the run's controller gets the
    estimate as measured_deadband_V and says so on /diagnostics.
    """
    import functools

    from exca_funnel_control.evaluation import deadband_id
    monkeypatch.setattr(deadband_id, 'RampSettings',
                        functools.partial(deadband_id.RampSettings, joints=(0,)))
    out = tmp_path / 'demo'
    rc = cli.main(['demo', '--controller', CONTROLLER, '--scenario', SCENARIO,
                   '--duration', str(DURATION_S), '--commissioned', '--out', str(out)])
    printed = capsys.readouterr()
    assert rc == 0, printed.out + printed.err

    # the Table 2 layout, one row per joint
    assert '| joint | controller | max abs error (deg) | mean abs error (deg) |' in printed.out
    for joint in JOINT_LABELS:
        assert f'| {joint} | {CONTROLLER} | ' in printed.out

    record = json.loads((out / 'metrics.json').read_text())
    assert RUN_KEYS | {'demo'} == set(record)
    assert (record['controller'], record['scenario'], record['seed']) == (CONTROLLER,
                                                                           SCENARIO, 0)
    assert record['duration_s'] == DURATION_S
    assert set(record['joints']) == set(JOINT_LABELS)
    for stats in record['joints'].values():
        assert set(stats) == STAT_KEYS
        assert all(math.isfinite(v) and v >= 0.0 for v in stats.values())
        # no run-away (a fault's 0 V lets the arm sink tens of degrees; "fault" below)
        assert stats['max_abs_deg'] < 15.0
    assert 0.0 < record['max_abs_voltage_V'] <= 10.0
    demo = record['demo']
    assert demo['samples'] == int(DURATION_S * 100)          # every 100 Hz control instant
    assert demo['exit_codes'] == {'funnel_controller': 0, 'plant_sim': 0}
    assert demo['shm_left_behind'] == {'funnel_controller': [], 'plant_sim': []}
    assert demo['fault'] is None
    # the simulated clock at 1x: real time at most (a loaded machine slows the plant down)
    assert 0.0 < record['realtime_factor'] < 1.2
    for name in ('fig4_tracking.png', 'fig5_boom_error.png', 'fig6_arm_error.png',
                 'table.md', 'params/plant_sim.yaml', 'params/funnel_controller.yaml',
                 'logs/plant_sim.log', 'logs/funnel_controller.log'):
        assert (out / name).stat().st_size > 0, name

    # the recording: a rosbag2 folder with its metadata and the MCAP file
    bag = out / 'run'
    meta = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert meta['storage_identifier'] == 'mcap' and meta['version'] == 9
    assert meta['relative_file_paths'] == ['run.mcap'] and (bag / 'run.mcap').is_file()
    counts, msgs, _ = _read_bag(bag)
    assert CONTRACT_TOPICS <= set(counts), sorted(set(counts))
    assert all(counts[t] > 0 for t in CONTRACT_TOPICS), counts
    assert counts['/plant_sim/true_joint_states'] > 200 * DURATION_S

    # the leveling trajectory (the last one; the first brought the plant to its start)
    traj = msgs['/funnel_controller/joint_trajectory'][-1][1]
    pas = LevelingPass()
    t_pts, q_pts, qd_pts, qdd_pts = pas.waypoints(DURATION_S, DemoOptions.waypoint_dt_s)
    assert tuple(traj.joint_names) == JOINT_NAMES
    assert len(traj.points) == len(t_pts)
    # (system time ~1.8e9 s: a double resolves 0.24 us there)
    assert _stamp(traj) == pytest.approx(demo['trajectory_start_s'], abs=1e-6)
    for k in (0, len(t_pts) // 2, len(t_pts) - 1):
        p = traj.points[k]
        assert p.time_from_start.sec + p.time_from_start.nanosec * 1e-9 == pytest.approx(
            t_pts[k], abs=1e-9)
        np.testing.assert_allclose(p.positions, q_pts[k], atol=1e-12)
        np.testing.assert_allclose(p.velocities, qd_pts[k], atol=1e-12)
        np.testing.assert_allclose(p.accelerations, qdd_pts[k], atol=1e-12)
    np.testing.assert_allclose(traj.points[0].positions, pas.q_start, atol=1e-12)
    volts = msgs['/valve_voltages'][-1][1]
    assert len(volts.data) == 3 and np.all(np.abs(volts.data) <= 10.0)
    assert volts.layout.dim[0].label == 'boom,arm,bucket'

    # metrics.json again, from the bag alone: same samples, same reference, same numbers
    true = msgs['/plant_sim/true_joint_states']
    assert all(tuple(m.name) == JOINT_NAMES for _, m in true)
    stamps = np.array([_stamp(m) for _, m in true])
    order = np.argsort(stamps, kind='stable')
    stamps = stamps[order]
    q = np.array([m.position for _, m in true])[order]
    t0 = demo['trajectory_start_s']
    idx = select_control_instants(stamps, t0, DURATION_S)
    tau = stamps[idx] - t0
    err = q[idx] - np.array([pas.sample(float(x)).q for x in tau])
    F1 = np.array([C1_F1.bound(float(x))[0] for x in tau])
    u = np.array([m.data for t, m in msgs['/valve_voltages']
                  if t0 <= t * 1e-9 < t0 + DURATION_S])
    again = metrics_record(CONTROLLER, SCENARIO, 0, DURATION_S, err, F1, u, record['wall_s'])
    for joint in JOINT_LABELS:
        for key in STAT_KEYS:
            assert again['joints'][joint][key] == pytest.approx(
                record['joints'][joint][key], rel=1e-9, abs=1e-12), (joint, key)
    assert again['funnel_breaches'] == record['funnel_breaches']
    assert again['valve_travel_V_per_s'] == pytest.approx(record['valve_travel_V_per_s'])

    # the step load comes 3 s into the trajectory. On the simulated clock the plant's t = 0
    # is the clock's 0: the trajectory starts at plant time T0, and the plant's copy of the
    # scenario moves the step by T0 too
    shift = demo['scenario_shift_s']
    assert shift == pytest.approx(DemoOptions.start_delay_s)        # simulated time at 1x
    assert t0 == pytest.approx(shift, abs=1e-9)
    scenario = yaml.safe_load((out / 'params' / 'scenario_step.yaml').read_text())
    assert scenario['torque_steps'][0]['t_start_s'] == pytest.approx(3.0 + shift)
    # the plant reports the torque it applies: none before, the step's after
    seen = []
    for _, m in msgs['/diagnostics']:
        for st in m.status:
            if st.name == 'plant_sim':
                values = {kv.key: kv.value for kv in st.values}
                seen.append((float(values['sim_time_s']), values['external_torque_Nm']))
    onset = t0 + 3.0
    before = [tq for t, tq in seen if t < onset - 0.01]
    after = [tq for t, tq in seen if t > onset + 0.01]
    assert before and after, seen
    assert set(before) == {'[0.0, 0.0, 0.0]'}, seen
    assert set(after) == {'[1000.0, 400.0, 60.0]'}, seen

    # commissioned: the ramp test's estimate reached the controller, which says so
    comm = demo['commissioning']
    assert list(comm['estimates_V']) == ['boom']
    assert comm['deadband_V'] == pytest.approx(comm['plant_deadband_V'], abs=0.03)
    assert comm['plant_deadband_V'] == 0.15 and comm['shm_left_behind'] == []
    assert f"commissioned: the ramp test measured {comm['deadband_V']:.3f} V" in printed.out
    params = yaml.safe_load((out / 'params/funnel_controller.yaml').read_text())
    measured = params['funnel_controller']['ros__parameters']['measured_deadband_V']
    assert measured == round(comm['deadband_V'], 4)
    plant = yaml.safe_load((out / 'params/plant_sim_commissioning.yaml').read_text())
    assert plant['plant_sim']['ros__parameters']['scenario_file'] == ''
    assert (out / 'logs/plant_sim_commissioning.log').stat().st_size > 0
    values = [{kv.key: kv.value for kv in st.values}
              for _, m in msgs['/diagnostics'] for st in m.status
              if st.name.endswith('excavator_arm') or 'funnel_controller' in st.name]
    # before configure the controller has no machine yet: deadband_V is empty then
    values = [v for v in values if 'deadband_source' in v and v.get('deadband_V')]
    assert values and all(v['deadband_source'] == 'measured' for v in values)
    assert {float(v['deadband_V']) for v in values} == {measured}


def test_demo_trigger_option_reaches_the_controllers_parameter_file(tmp_path: Path) -> None:
    """``exca_eval demo --trigger samples`` sets funnel_controller's ``trigger``.

    It is set in the parameter file the demo starts it with (the default leaves it at timer).
    """
    from exca_funnel_control.evaluation import demo as ros_demo
    from exca_funnel_control.evaluation.cli import build_parser
    parser = build_parser()
    for argv, expected in ((['demo'], 'timer'), (['demo', '--trigger', 'samples'], 'samples')):
        opts = ros_demo.options_from_args(parser.parse_args(argv))
        plan = ros_demo._plan(opts, tmp_path / expected)
        params = yaml.safe_load(plan.controller_params.read_text())
        assert params['funnel_controller']['ros__parameters']['trigger'] == expected
    with pytest.raises(SystemExit):
        parser.parse_args(['demo', '--trigger', 'sample'])


def test_a_stopped_childs_log_tail_is_still_readable(tmp_path: Path) -> None:
    """The demo's error path names the child's last log lines after it was stopped."""
    import sys

    from exca_funnel_control.evaluation.demo import _Child
    child = _Child('echo', [sys.executable, '-c', "print('last words')"], {}, tmp_path / 'c.log')
    assert not child.wait()
    assert child.tail() == 'last words'
