# SPDX-License-Identifier: Apache-2.0
"""``exca_eval deadband --ros`` against ``plant_sim`` in its own process, over DDS.

The plant runs in real time on the system clock with its shipped parameters (the
nominal 0.1 V deadband); the ramp test runs in this process. Checked: the estimate, the
refusal to start beside another /valve_voltages publisher, and the emergency stop from a
best-effort and from a reliable publisher (also on a remapped topic).
"""
from __future__ import annotations

from collections.abc import Iterator
import os
from pathlib import Path
import signal
import subprocess
import sys
import threading
import time
from typing import Any

import pytest

rclpy = pytest.importorskip('rclpy')

from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.node import Node  # noqa: E402
from std_msgs.msg import Bool, Float64MultiArray  # noqa: E402

from exca_funnel_control.evaluation.deadband_id import RampSettings  # noqa: E402
from exca_funnel_control.evaluation.demo import fastdds_shm_clean  # noqa: E402
from exca_funnel_control.evaluation.identify import run_on_bus  # noqa: E402
from exca_funnel_control.ros.common import RELIABLE_QOS, SENSOR_QOS  # noqa: E402

# real-time ROS processes: run apart from the other tests, one at a time (pytest.ini, "serial")
pytestmark = pytest.mark.serial

REPO = Path(__file__).resolve().parents[2]
#: short phases: the test is about the bus, not about the estimate's accuracy
QUICK = RampSettings(joints=(0,), settle_s=0.3, hold_s=1.0, rest_s=0.3)
#: what plant_sim logs once it is up (exca_plant_sim/plant_node.py)
STARTED = '[plant_sim]: q0 '


@pytest.fixture
def plant(ros_env: dict[str, str], tmp_path: Path) -> Iterator[int]:
    env = {**ros_env, 'ROS_LOG_DIR': str(tmp_path / 'ros_log'), 'PYTHONUNBUFFERED': '1'}
    log = open(tmp_path / 'plant.log', 'w', encoding='utf-8')
    proc = subprocess.Popen([sys.executable, '-m', 'exca_plant_sim.plant_node', '--ros-args',
                             '--params-file', str(REPO / 'config' / 'plant_sim.yaml')],
                            cwd=REPO, env=env, stdout=log, stderr=subprocess.STDOUT)
    try:
        # up before the test (and its SIGINT) comes: a SIGINT while the node still imports
        # ends it with a KeyboardInterrupt traceback, not the exit status 0 checked below
        deadline = time.monotonic() + 60.0
        while STARTED not in (tmp_path / 'plant.log').read_text(encoding='utf-8'):
            assert proc.poll() is None and time.monotonic() < deadline, \
                (tmp_path / 'plant.log').read_text(encoding='utf-8')
            time.sleep(0.05)
        yield int(env['ROS_DOMAIN_ID'])
    finally:
        proc.send_signal(signal.SIGINT)
        try:
            code = proc.wait(timeout=15)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=10)
            fastdds_shm_clean(env)
            raise
        assert code == 0, (tmp_path / 'plant.log').read_text()


class Peer:
    """A node in the plant's domain, spun in a thread.

    Records /valve_voltages, can publish an emergency stop (on ``estop_topic``, with ``estop_qos``)
    and /valve_voltages itself.
    """

    def __init__(self, domain_id: int, estop_qos: Any = RELIABLE_QOS,
                 estop_topic: str = '/emergency_stop') -> None:
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=domain_id)
        self.node = Node('deadband_test_peer', context=self.context)
        self.commands: list[tuple[float, list[float]]] = []
        self.node.create_subscription(Float64MultiArray, '/valve_voltages',
                                      lambda m: self.commands.append((time.monotonic(),
                                                                      list(m.data))),
                                      RELIABLE_QOS)
        self.estop = self.node.create_publisher(Bool, estop_topic, estop_qos)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self._stop = False
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _spin(self) -> None:
        while not self._stop:
            self.executor.spin_once(timeout_sec=0.01)

    def close(self) -> None:
        self._stop = True
        self._thread.join(timeout=5)
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


def test_the_ramp_runs_over_dds(plant: int) -> None:
    logs: list[str] = []
    test = run_on_bus(QUICK, stale_timeout_s=0.5, start_timeout_s=30.0, log=logs.append,
                      domain_id=plant)
    assert test.aborted is None, logs
    est = test.estimates()['boom']
    # the plant's deadband is the nominal 0.1 V
    assert est['deadband_estimate_V'] == pytest.approx(0.1, abs=0.04), est
    assert 'deadband: ramp boom +' in logs and 'deadband: done' in logs


@pytest.mark.parametrize('reliability, remapped', [('best_effort', False), ('reliable', False),
                                                    ('best_effort', True)])
def test_an_emergency_stop_of_either_qos_stops_the_ramp_within_two_periods(
        plant: int, reliability: str, remapped: bool) -> None:
    """Issue 14: an e-stop publisher of either reliability is heard.

    The tool subscribes best effort, keep last 1; and the tool's relative names take ROS
    remappings.
    """
    qos = SENSOR_QOS if reliability == 'best_effort' else RELIABLE_QOS
    topic = '/operator/estop' if remapped else '/emergency_stop'
    ros_args = ['--ros-args', '-r', f'emergency_stop:={topic}'] if remapped else None
    peer = Peer(plant, qos, topic)
    pressed: list[float] = []
    logs: list[str] = []

    def press_when_the_ramp_runs() -> None:
        # press once the boom has had 20 non-zero commands (0.2 s of ramp)
        while not pressed:
            if sum(u[0] != 0.0 for _, u in peer.commands) >= 20:
                pressed.append(time.monotonic())
                peer.estop.publish(Bool(data=True))
            time.sleep(0.005)

    presser = threading.Thread(target=press_when_the_ramp_runs, daemon=True)
    try:
        presser.start()
        test = run_on_bus(QUICK, stale_timeout_s=0.5, start_timeout_s=30.0, log=logs.append,
                          domain_id=plant, ros_args=ros_args)
        presser.join(timeout=5)
        assert test.aborted == 'emergency stop', logs
        assert 'deadband: stopped: emergency stop' in logs
        time.sleep(0.3)
        after = [u for t, u in peer.commands if t > pressed[0]]
        # within two periods (PERIOD_S) of the press: at most two non-zero commands come
        # after it (counted in messages, not wall time: the VM stalls now and then), then
        # only 0 V (it keeps sending 0 V for 0.2 s)
        nonzero = [k for k, u in enumerate(after) if u != [0.0, 0.0, 0.0]]
        assert not nonzero or max(nonzero) < 2, after
        assert len(after) >= 5 and all(u == [0.0, 0.0, 0.0] for u in after[2:]), after
        assert test.results == []          # it stopped mid-ramp: no breakaway recorded
    finally:
        peer.close()


def test_the_ramp_will_not_start_beside_another_valve_publisher(plant: int) -> None:
    other = Peer(plant)
    pub = other.node.create_publisher(Float64MultiArray, '/valve_voltages', RELIABLE_QOS)
    try:
        time.sleep(1.5)                       # let the graph see the other publisher
        logs: list[str] = []
        test = run_on_bus(QUICK, stale_timeout_s=0.5, start_timeout_s=30.0, log=logs.append,
                          domain_id=plant)
        assert test.aborted is not None and 'other publisher' in test.aborted, logs
        assert test.results == []
    finally:
        other.node.destroy_publisher(pub)
        other.close()


def test_sigint_stops_the_command_line_tool_with_zero_volts(plant: int, tmp_path: Path) -> None:
    env = {**os.environ, 'ROS_DOMAIN_ID': str(plant), 'ROS_LOG_DIR': str(tmp_path / 'log'),
           'PYTHONUNBUFFERED': '1'}
    peer = Peer(plant)
    # this test is about SIGINT: a VM stall (0.33 s seen) must not end the ramp first
    proc = subprocess.Popen([sys.executable, '-m', 'exca_funnel_control.evaluation.cli',
                             'deadband', '--ros', '--joints', 'boom', '--hold', '0.5',
                             '--stale-timeout', '2.0'],
                            cwd=REPO, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        deadline = time.monotonic() + 30.0
        while sum(u[0] != 0.0 for _, u in peer.commands) < 20:
            assert time.monotonic() < deadline and proc.poll() is None, proc.stdout.read()
            time.sleep(0.01)
        t_sig = time.monotonic()
        proc.send_signal(signal.SIGINT)
        out, _ = proc.communicate(timeout=15)
        assert proc.returncode == 1, out
        assert 'stopped: interrupted (SIGINT)' in out
        time.sleep(0.3)
        after = [u for t, u in peer.commands if t > t_sig + 0.05]
        # it keeps sending 0 V for 0.2 s before it goes, and nothing else
        assert len(after) >= 5 and all(u == [0.0, 0.0, 0.0] for u in after), after
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=10)
        peer.close()
