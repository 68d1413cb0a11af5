# SPDX-License-Identifier: Apache-2.0
"""Both executables as separate processes over DDS: the arm follows a trajectory.

``python -m exca_plant_sim.plant_node`` and ``python -m exca_funnel_control.ros.controller_node``
run with their own ROS domain and log folder, in real time on the system clock. The
controller starts unconfigured (the shipped parameter file): the test arms it through its
``change_state`` service (configure, activate), sends a trajectory for the arm, reads the
plant's noise-free joint states, and disarms it (deactivate: 0 V once, then silence).
Then SIGINT and SIGTERM stop them: they must exit with 0 and leave no Fast DDS
shared-memory files behind.
"""
from __future__ import annotations

from collections.abc import Callable, Iterator
from pathlib import Path
import signal
import subprocess
import sys
import time
from typing import Any

import numpy as np
import pytest

rclpy = pytest.importorskip('rclpy')

from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from lifecycle_msgs.msg import Transition  # noqa: E402
from lifecycle_msgs.srv import ChangeState, GetState  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.node import Node  # noqa: E402
from rclpy.qos import QoSProfile, ReliabilityPolicy  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from std_msgs.msg import Float64MultiArray  # noqa: E402
from trajectory_msgs.msg import JointTrajectory  # noqa: E402

from exca_funnel_control.ros.common import joint_trajectory_msg, time_to_seconds  # noqa: E402
from exca_funnel_control.ros.reporter import status_source  # noqa: E402

REPO = Path(__file__).resolve().parents[2]
CONFIG = REPO / 'config'
ARM_STEP_RAD = -0.15          # arm crowds in by 0.15 rad (8.6 deg)
MOVE_S = 2.0                  # over 2 s
RECORD_QOS = QoSProfile(depth=5000, reliability=ReliabilityPolicy.RELIABLE)
#: The controller the test runs. This test is about the two processes on the system clock,
#: not about a control law: on a loaded 2-core machine the two Python nodes' timers jitter
#: by 15-30 ms now and then, which C1 answers with a funnel breach and a safe stop
#: (docs/demo.md); PID is indifferent to it. C1 over DDS is the README's demo.
CONTROLLER = 'PID'


from exca_funnel_control.evaluation.demo import fastdds_shm_clean  # noqa: E402
from exca_funnel_control.evaluation.demo import left_behind as _left_behind  # noqa: E402
from exca_funnel_control.evaluation.demo import shm_files as _shm_files  # noqa: E402

# real-time ROS processes: run apart from the other tests, one at a time (pytest.ini, "serial")
pytestmark = pytest.mark.serial


class Observer:
    """A node of the test, in the children's domain: sends and records."""

    def __init__(self, domain_id: int) -> None:
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=domain_id)
        self.node = Node('two_process_observer', context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.true: list[tuple[float, np.ndarray]] = []
        self.status: dict[str, tuple[int, str]] = {}
        self.node.create_subscription(JointState, '/plant_sim/true_joint_states',
                                      self._on_true, RECORD_QOS)
        self.node.create_subscription(DiagnosticArray, '/diagnostics', self._on_status, 100)
        self.pub = self.node.create_publisher(JointTrajectory,
                                              '/funnel_controller/joint_trajectory', 10)
        self.commands: list[tuple[float, np.ndarray]] = []     # (monotonic s, V)
        self.node.create_subscription(
            Float64MultiArray, '/valve_voltages',
            lambda m: self.commands.append((time.monotonic(), np.array(m.data))), RECORD_QOS)
        self.change_state = self.node.create_client(ChangeState,
                                                    '/funnel_controller/change_state')
        self.get_state = self.node.create_client(GetState, '/funnel_controller/get_state')

    def call(self, client: Any, request: Any, alive: Callable[[], None]) -> Any:
        self.spin_until(client.service_is_ready, 20.0, f'{client.srv_name}', alive)
        future = client.call_async(request)
        self.spin_until(future.done, 20.0, f'{client.srv_name} answer', alive)
        return future.result()

    def transition(self, transition_id: int, alive: Callable[[], None]) -> bool:
        request = ChangeState.Request(transition=Transition(id=transition_id))
        return self.call(self.change_state, request, alive).success

    def state(self, alive: Callable[[], None]) -> str:
        return self.call(self.get_state, GetState.Request(), alive).current_state.label

    def _on_true(self, msg: JointState) -> None:
        self.true.append((time_to_seconds(msg.header.stamp), np.array(msg.position)))

    def _on_status(self, msg: DiagnosticArray) -> None:
        for s in msg.status:
            node, task = status_source(s.name)
            if task in ('', 'control'):
                self.status[node] = (s.level[0], s.message)

    def spin_until(self, done: Callable[[], bool], timeout_s: float, what: str,
                   alive: Callable[[], None]) -> None:
        deadline = time.monotonic() + timeout_s
        while not done():
            alive()
            assert time.monotonic() < deadline, f'timed out: {what}; status {self.status}'
            self.executor.spin_once(timeout_sec=0.01)

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


@pytest.fixture
def processes(ros_env: dict[str, str], tmp_path: Path) -> Iterator[Any]:
    env = {**ros_env, 'ROS_LOG_DIR': str(tmp_path / 'ros_log'), 'PYTHONUNBUFFERED': '1'}
    started: list[subprocess.Popen] = []

    def start(module: str, *ros_args: str) -> subprocess.Popen:
        log = open(tmp_path / f'{module}.log', 'w', encoding='utf-8')
        proc = subprocess.Popen([sys.executable, '-m', module, '--ros-args', *ros_args],
                                cwd=REPO, env=env, stdout=log, stderr=subprocess.STDOUT)
        started.append(proc)
        return proc

    yield start, int(env['ROS_DOMAIN_ID']), tmp_path
    killed = False
    for proc in started:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=10)
            killed = True
    if killed:   # a SIGKILL leaves shared memory behind: clean it for the next test
        fastdds_shm_clean(env)


def test_plant_and_controller_processes_track_a_trajectory_and_stop_cleanly(processes: Any
                                                                            ) -> None:
    start, domain_id, logs = processes
    # the shipped parameter files, read by rcl's own YAML parser
    plant = start('exca_plant_sim.plant_node', '--params-file', str(CONFIG / 'plant_sim.yaml'))
    # 0.5 s instead of 50 ms (as the bench): another process on this 2-core machine may
    # hold the CPU for longer than 50 ms, which would be a (correct) fail-safe but not what
    # this test is about. With 0.2 s, 2 of 5 full-suite runs failed on one late sample
    # (0.200 s old, 3 s after start; the test alone passed 12 of 12). Since a loop late or
    # silent for stale_timeout is a fault too, 2 s: a controller process stalled 1.15 s
    # with the machine at load 10 on its 2 cores.
    controller = start('exca_funnel_control.ros.controller_node', '--params-file',
                       str(CONFIG / 'funnel_controller.yaml'), '-p', 'stale_timeout:=2.0',
                       '-p', f'controller:={CONTROLLER}')
    children = {'plant_sim': plant, 'funnel_controller': controller}

    def alive() -> None:
        for name, proc in children.items():
            if proc.poll() is not None:
                log = (logs / f'{proc.args[2]}.log').read_text()
                raise AssertionError(f'{name} exited with {proc.returncode}:\n{log}')

    observer = Observer(domain_id)
    try:
        # unconfigured, then inactive: it says so and commands nothing
        assert observer.state(alive) == 'unconfigured'
        observer.spin_until(lambda: observer.status.get('funnel_controller', (None, ''))[1]
                            .startswith('unconfigured'), 10.0, 'unconfigured status', alive)
        assert observer.transition(Transition.TRANSITION_CONFIGURE, alive)
        assert observer.state(alive) == 'inactive'
        observer.spin_until(lambda: observer.status['funnel_controller'][1]
                            .startswith('inactive'), 10.0, 'inactive status', alive)
        observer.executor.spin_once(timeout_sec=0.3)
        assert observer.commands == []
        assert observer.node.count_publishers('/valve_voltages') == 0
        assert observer.transition(Transition.TRANSITION_ACTIVATE, alive)
        observer.spin_until(lambda: observer.status.get('funnel_controller', (None,))[:2]
                            == (0, 'holding position') and bool(observer.true), 25.0,
                            'controller holding the plant', alive)
        theirs = {name: _shm_files(p.pid) for name, p in children.items()}
        # both use Fast DDS's shared-memory transport: their own segment and port at least
        assert all(len(files) >= 2 for files in theirs.values()), theirs
        q_start = observer.true[-1][1]
        goal = q_start + np.array([0.0, ARM_STEP_RAD, 0.0])
        observer.pub.publish(joint_trajectory_msg([0.0, MOVE_S], [q_start, goal]))
        t_sent = observer.true[-1][0]
        observer.spin_until(lambda: observer.true[-1][0] > t_sent + MOVE_S + 1.5, 15.0,
                            'the move', alive)
        # no fault: the status is OK, or back to OK within a second. The loop watchdog's
        # ERROR "control loop not running" (a tick gap of two periods, which a loaded
        # machine makes) clears at the next tick; a latched fault would stay
        observer.spin_until(lambda: observer.status['funnel_controller'][0] == 0, 1.0,
                            'the controller status OK after the move', alive)
        t = np.array([s for s, _ in observer.true])
        q = np.array([p for _, p in observer.true])
        arm = q[:, 1]
        # it followed: half-way in time it is about half-way, at the end it is there
        mid = arm[np.argmin(np.abs(t - (t_sent + MOVE_S / 2)))]
        assert abs((mid - q_start[1]) / ARM_STEP_RAD - 0.5) < 0.25, mid - q_start[1]
        assert abs(arm[-1] - goal[1]) < 0.02
        # disarm: 0 V once, then silence, and no valve publisher left
        assert observer.transition(Transition.TRANSITION_DEACTIVATE, alive)
        t_off = time.monotonic()
        observer.spin_until(lambda: time.monotonic() > t_off + 0.5, 5.0, 'silence', alive)
        assert observer.state(alive) == 'inactive'
        last = observer.commands[-1]
        np.testing.assert_array_equal(last[1], 0.0)
        assert last[0] < t_off + 0.1, "a command came after deactivate's 0 V"
        assert observer.node.count_publishers('/valve_voltages') == 0
    finally:
        observer.close()
        # SIGINT (Ctrl-C, ros2 launch) for one, SIGTERM (kill, systemd) for the other
        for proc, sig in ((plant, signal.SIGINT), (controller, signal.SIGTERM)):
            if proc.poll() is None:
                proc.send_signal(sig)
        codes = {name: proc.wait(timeout=15) for name, proc in children.items()}
    assert codes == {'plant_sim': 0, 'funnel_controller': 0}, [
        (logs / f'{p.args[2]}.log').read_text() for p in children.values()]
    # the observer has closed too, so nothing of theirs may remain in /dev/shm
    left = {name: _left_behind(files) for name, files in theirs.items()}
    assert left == {'plant_sim': [], 'funnel_controller': []}
