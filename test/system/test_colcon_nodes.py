# SPDX-License-Identifier: Apache-2.0
"""The "ros2 run" layout: the colcon-installed executables start, talk and stop.

``test_packaging.py`` builds the package with colcon and checks the install tree; here the
two nodes of that install run as ``ros2 run exca_funnel_control <exe>`` would run them
(there is no ros2 CLI in this environment): ``install/exca_funnel_control/lib/
exca_funnel_control/{plant_sim,funnel_controller}`` with ``install/setup.sh`` sourced and
the parameter files of the install's share dir, from a folder outside the checkout. They
must find the URDF, machine file and scenarios in the install's share dir, publish
(/joint_states from the plant, /valve_voltages from the controller, which then holds the
plant), and exit with 0 on SIGINT, leaving no Fast DDS shared memory behind.
"""
from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
import re
import shutil
import signal
import subprocess
import sys
import time

import pytest

rclpy = pytest.importorskip('rclpy')

from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.node import Node  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from std_msgs.msg import Float64MultiArray  # noqa: E402
from test_packaging import _clean_env, _copy_checkout, _in_install, _run, PKG  # noqa: E402

from exca_funnel_control.evaluation.demo import fastdds_shm_clean, left_behind, shm_files  # noqa: E402
from exca_funnel_control.ros.common import SENSOR_QOS  # noqa: E402
from exca_funnel_control.ros.reporter import status_source  # noqa: E402

NODES = ('plant_sim', 'funnel_controller')
#: The controller the test runs (this test is about the install, not a control law;
#: as in test_two_process.py, C1 is still being tuned).
CONTROLLER = 'PID'


@pytest.fixture(scope='module')
def colcon_install(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """``colcon build`` of a copy of the checkout (as test_packaging's colcon_ws)."""
    colcon = Path(sys.executable).with_name('colcon')
    if not colcon.exists():
        colcon = Path(shutil.which('colcon') or 'colcon')
    ws = tmp_path_factory.mktemp('colcon_nodes_ws')
    _copy_checkout(ws / 'src' / PKG)
    env = _clean_env()
    env['COLCON_HOME'] = str(ws / 'colcon_home')
    _run([str(colcon), '--log-base', str(ws / 'log'), 'build', '--base-paths', 'src',
          '--event-handlers', 'console_direct-'], ws, env)
    return ws


@pytest.fixture
def started(colcon_install: Path, ros_env: dict[str, str], tmp_path: Path
            ) -> Iterator[tuple[dict[str, subprocess.Popen], dict[str, Path], Path, int]]:
    """Both installed nodes running from tmp_path; killed (and shm cleaned) if left over."""
    argv_prefix, env = _in_install(colcon_install)
    env.update({k: ros_env[k] for k in ('ROS_DOMAIN_ID', 'ROS_AUTOMATIC_DISCOVERY_RANGE')})
    env.update(ROS_LOG_DIR=str(tmp_path / 'ros_log'), PYTHONUNBUFFERED='1')
    prefix = colcon_install / 'install' / PKG
    share = prefix / 'share' / PKG
    extra = {'plant_sim': ['-p', 'scenario_file:=scenarios/step.yaml'],
             'funnel_controller': ['-p', f'controller:={CONTROLLER}',
                                   '-p', 'stale_timeout:=0.5', '-p', 'autostart:=true']}
    procs: dict[str, subprocess.Popen] = {}
    logs: dict[str, Path] = {}
    for name in NODES:
        exe = prefix / 'lib' / PKG / name
        logs[name] = tmp_path / f'{name}.log'
        with open(logs[name], 'w', encoding='utf-8') as fh:
            procs[name] = subprocess.Popen(
                [*argv_prefix, str(exe), '--ros-args', '--params-file',
                 str(share / 'config' / f'{name}.yaml'), *extra[name]],
                cwd=tmp_path, env=env, stdout=fh, stderr=subprocess.STDOUT)
    yield procs, logs, share, int(env['ROS_DOMAIN_ID'])
    killed = False
    for proc in procs.values():
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=10)
            killed = True
    if killed:
        fastdds_shm_clean(env)


@pytest.mark.slow
def test_installed_nodes_start_publish_and_stop_on_sigint(started) -> None:
    procs, logs, share, domain = started
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=domain)
    node = Node('colcon_nodes_observer', context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    counts = {'/joint_states': 0, '/valve_voltages': 0}
    status: dict[str, str] = {}

    def count(topic: str):
        return lambda msg: counts.__setitem__(topic, counts[topic] + 1)

    node.create_subscription(JointState, '/joint_states', count('/joint_states'), SENSOR_QOS)
    node.create_subscription(Float64MultiArray, '/valve_voltages', count('/valve_voltages'),
                             SENSOR_QOS)
    node.create_subscription(DiagnosticArray, '/diagnostics', lambda m: status.update(
        {status_source(s.name)[0]: s.message for s in m.status
         if status_source(s.name)[1] in ('', 'control')}), 100)
    shm: dict[str, dict[str, int]] = {}
    try:
        deadline = time.monotonic() + 60.0
        while not (min(counts.values()) >= 20
                   and status.get('funnel_controller') == 'holding position'):
            for name, proc in procs.items():
                assert proc.poll() is None, (f'{name} exited with {proc.returncode}:\n'
                                             f'{logs[name].read_text()}')
            assert time.monotonic() < deadline, (counts, status)
            executor.spin_once(timeout_sec=0.05)
        shm = {name: shm_files(p.pid) for name, p in procs.items()}
        assert all(len(files) >= 2 for files in shm.values()), shm
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown(context=context)
        for proc in procs.values():
            if proc.poll() is None:
                proc.send_signal(signal.SIGINT)
        codes = {name: proc.wait(timeout=15) for name, proc in procs.items()}
    text = {name: path.read_text() for name, path in logs.items()}
    assert codes == {'plant_sim': 0, 'funnel_controller': 0}, text
    assert {name: left_behind(files) for name, files in shm.items()} == {
        'plant_sim': [], 'funnel_controller': []}
    # the packaged files came from the install's share dir, not from a checkout
    found = re.search(r'machine (\S+), urdf (\S+),', text['funnel_controller'])
    assert found, text['funnel_controller']
    assert Path(found[1]) == share / 'config' / 'excavator.yaml'
    assert Path(found[2]) == share / 'config' / 'excavator.urdf'
    assert 'scenario step' in text['plant_sim'], text['plant_sim']   # share/.../scenarios
    assert 'Traceback' not in text['plant_sim'] + text['funnel_controller']
