# SPDX-License-Identifier: Apache-2.0
"""The controller executable in a process of its own: a bad parameter, a SIGSTOP, a flood.

``python -m exca_funnel_control.ros.controller_node`` runs with its own ROS domain and log
folder on the system clock; the test's node, in this process, feeds it and reads its
commands and statuses over DDS. Checked: a bad parameter stops it with the rule and no
traceback; a SIGSTOP of 0.3 s is followed by 0 V, never by a catch-up command (issue 17,
item 5); 1 kHz per topic of valid, malformed and e-stop messages keep it safe and
working.
"""
from __future__ import annotations

from collections.abc import Callable
import math
import os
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
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.node import Node  # noqa: E402
from rclpy.qos import QoSProfile, ReliabilityPolicy  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from std_msgs.msg import Bool, Float64MultiArray  # noqa: E402
from std_srvs.srv import Trigger  # noqa: E402
from trajectory_msgs.msg import JointTrajectory  # noqa: E402

from exca_funnel_control.evaluation.demo import stop_process  # noqa: E402
from exca_funnel_control.model.params import JOINT_NAMES, load_machine  # noqa: E402
from exca_funnel_control.ros.common import (  # noqa: E402
    float_array_msg,
    joint_state_msg,
    joint_trajectory_msg,
    PRESSURE_LABELS,
)
from exca_funnel_control.ros.reporter import Level, status_source  # noqa: E402
from exca_funnel_control.testing import CommandRecorder  # noqa: E402
from exca_funnel_control.testing.harness import Q0  # noqa: E402
from exca_plant_sim.plant import ExcavatorPlant  # noqa: E402

# real-time ROS processes: run apart from the other tests, one at a time (pytest.ini, "serial")
pytestmark = pytest.mark.serial

REPO = Path(__file__).resolve().parents[2]
P0 = ExcavatorPlant().equilibrium(Q0)[6:12]              # Pa, the pressures that hold Q0
U_MAX_V = float(load_machine().hydraulics.u_max_V)       # 10 V
NAN, INF = math.nan, math.inf
FLOOD_RATE_HZ = 1000.0        # per topic
FLOOD_S = 1.0                 # per phase
RECORD_QOS = QoSProfile(depth=10000, reliability=ReliabilityPolicy.RELIABLE)


def test_bad_parameter_stops_the_executable_with_a_message_and_no_traceback(
        ros_env: dict[str, str]) -> None:
    env = {**ros_env, 'ROS_LOG_DIR': os.environ['ROS_LOG_DIR']}
    proc = subprocess.run(
        [sys.executable, '-m', 'exca_funnel_control.ros.controller_node', '--ros-args',
         '-p', 'stale_timeout:=-1.0'], env=env, capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2
    assert 'stale_timeout' in proc.stderr and 'Traceback' not in proc.stderr + proc.stdout


def test_sigstop_for_300_ms_fails_safe_with_no_catch_up_command(ros_env: dict[str, str],
                                                               tmp_path: Path) -> None:
    """Stop the executable for 0.3 s: every command after the resume is 0 V.

    The attack of issue 17 (item 5): the controller (PID, system clock, stale_timeout
    0.2 s, above this VM's scheduling gaps) fed at 200 Hz by the test; SIGSTOP for 0.3 s
    while the samples keep coming, then SIGCONT. The status says why (late or stalled
    loop).
    """
    env = {**ros_env, 'ROS_LOG_DIR': str(tmp_path / 'ros_log'), 'PYTHONUNBUFFERED': '1'}
    log_path = tmp_path / 'controller.log'
    with open(log_path, 'w', encoding='utf-8') as log:
        proc = subprocess.Popen(
            [sys.executable, '-m', 'exca_funnel_control.ros.controller_node', '--ros-args',
             '-p', 'autostart:=true', '-p', 'controller:=PID', '-p', 'stale_timeout:=0.2'],
            env=env, stdout=log, stderr=subprocess.STDOUT)
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=int(env['ROS_DOMAIN_ID']))
    rec = CommandRecorder(context)
    statuses: list[tuple[float, int, str]] = []
    rec.node.create_subscription(DiagnosticArray, '/diagnostics', lambda m: statuses.extend(
        (time.monotonic(), s.level[0], s.message) for s in m.status
        if status_source(s.name) == ('funnel_controller', 'control')), 100)
    pub_joints = rec.node.create_publisher(JointState, '/joint_states', 10)
    pub_pressures = rec.node.create_publisher(Float64MultiArray, '/cylinder_pressures', 10)

    def feed(seconds: float, q: Any) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            assert proc.poll() is None, log_path.read_text()
            pub_joints.publish(joint_state_msg(time.time(), q))
            pub_pressures.publish(float_array_msg(P0, PRESSURE_LABELS))
            time.sleep(0.005)

    try:
        deadline = time.monotonic() + 30.0
        while not any(level == 0 for _, level, _ in statuses):
            assert time.monotonic() < deadline, (statuses[-3:], log_path.read_text())
            feed(0.1, Q0)
        feed(0.3, Q0 + 0.003)                          # the hold now commands
        assert rec.commands[-1][1].any(), rec.commands[-3:]
        assert not any(m.startswith('fault') for _, _, m in statuses), statuses[-3:]
        os.kill(proc.pid, signal.SIGSTOP)
        feed(0.3, Q0 + 0.003)
        t_cont, t_cont_ns = time.monotonic(), time.time_ns()
        os.kill(proc.pid, signal.SIGCONT)
        feed(0.5, Q0 + 0.003)
        # sent after the resume (a command published before the stop may arrive after it)
        after = [u for (_, u), sent in zip(rec.commands, rec.sent_ns) if sent > t_cont_ns]
        assert after and all(not u.any() for u in after), after[:3]
        # the status is published at once, but this process's recorder may still hold it
        deadline = time.monotonic() + 5.0
        while True:
            said = [m for t, level, m in statuses if t > t_cont and level == 2]
            if any('control loop late' in m or 'control loop stalled' in m for m in said):
                break
            assert time.monotonic() < deadline, said
            feed(0.05, Q0 + 0.003)
    finally:
        rec.close()
        rclpy.try_shutdown(context=context)
        if proc.poll() is None:
            os.kill(proc.pid, signal.SIGCONT)
            proc.send_signal(signal.SIGTERM)
        code = proc.wait(timeout=20)
    assert code == 0, log_path.read_text()


# ------------------------------------------------------------------ flood over DDS


def _bad_joint_state(rng: np.random.Generator, t: float) -> JointState:
    k = int(rng.integers(5))
    q = list(Q0)
    if k == 0:
        q[int(rng.integers(3))] = float(rng.choice([NAN, INF, -INF]))
        return joint_state_msg(t, q)
    if k == 1:
        return joint_state_msg(t, [*Q0, 0.0], names=[*JOINT_NAMES, 'arm_joint'])
    if k == 2:
        return joint_state_msg(t, Q0[:2], names=JOINT_NAMES[:2])
    if k == 3:
        return joint_state_msg(t, Q0, velocity=[NAN, 0.0, 0.0])
    msg = joint_state_msg(t, Q0)
    msg.position = list(Q0[:2])
    return msg


def _bad_trajectory(rng: np.random.Generator) -> JointTrajectory:
    k = int(rng.integers(4))
    if k == 0:
        return joint_trajectory_msg([1.0], [[NAN, Q0[1], Q0[2]]])
    if k == 1:
        return joint_trajectory_msg([1.0, 1.0], [Q0, Q0])
    if k == 2:
        return JointTrajectory(joint_names=list(JOINT_NAMES))
    return joint_trajectory_msg([1.0], [Q0 + [0.0, 0.0, 9.0]])


class FloodPeer:
    """The test's node in the subprocess's domain: floods, records, calls ~/reset."""

    def __init__(self, domain_id: int) -> None:
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=domain_id)
        self.node = Node('fuzz_flood_peer', context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        n = self.node
        self.pub_joints = n.create_publisher(JointState, '/joint_states', 10)
        self.pub_pressures = n.create_publisher(Float64MultiArray, '/cylinder_pressures', 10)
        self.pub_trajectory = n.create_publisher(JointTrajectory,
                                                 '/funnel_controller/joint_trajectory', 10)
        self.pub_estop = n.create_publisher(Bool, '/emergency_stop', 10)
        self.commands: list[tuple[int, list[float]]] = []     # (source stamp ns, u)
        self.status: list[tuple[int, int, str]] = []          # (source stamp ns, level, msg)
        n.create_subscription(Float64MultiArray, '/valve_voltages', self._on_command, RECORD_QOS)
        n.create_subscription(DiagnosticArray, '/diagnostics', self._on_status, RECORD_QOS)
        self.reset_client = n.create_client(Trigger, '/funnel_controller/reset')

    def _on_command(self, msg: Float64MultiArray, info: Any) -> None:
        self.commands.append((int(info['source_timestamp']), list(msg.data)))

    def _on_status(self, msg: DiagnosticArray, info: Any) -> None:
        for s in msg.status:
            if status_source(s.name) == ('funnel_controller', 'control'):
                self.status.append((int(info['source_timestamp']), s.level[0], s.message))

    def now(self) -> float:
        return self.node.get_clock().now().nanoseconds * 1e-9

    def valid_inputs(self, rng: np.random.Generator) -> None:
        self.pub_joints.publish(joint_state_msg(self.now(), Q0 + rng.normal(0.0, 1e-4, 3)))
        self.pub_pressures.publish(float_array_msg(P0 + rng.normal(0.0, 2e4, 6),
                                                   PRESSURE_LABELS))

    def spin_until(self, done: Callable[[], bool], timeout_s: float, what: str,
                   feed: Callable[[], None] | None = None) -> None:
        deadline = time.monotonic() + timeout_s
        next_feed = 0.0
        while not done():
            assert time.monotonic() < deadline, f'timed out: {what}; status {self.status[-3:]}'
            if feed is not None and time.monotonic() >= next_feed:
                feed()
                next_feed = time.monotonic() + 0.005
            self.executor.spin_once(timeout_sec=0.001)

    def flood(self, seconds: float, publish: Callable[[int], None]) -> int:
        """Call publish(k) at FLOOD_RATE_HZ for ``seconds``, spinning in between."""
        start = time.monotonic()
        k = 0
        while True:
            now = time.monotonic()
            if now - start >= seconds:
                return k
            while k < (now - start) * FLOOD_RATE_HZ:
                publish(k)
                k += 1
            self.executor.spin_once(timeout_sec=0.0)

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


def test_flood_through_dds_at_1_khz_per_topic(ros_env: dict[str, str], tmp_path: Path,
                                              record_property: Callable[[str, Any], None]
                                              ) -> None:
    """A controller process under 1 kHz per topic on all four topics, through DDS.

    1. valid: inputs, hold trajectories and a released e-stop: it keeps running (no fault)
       and commanding;
    2. adversarial: 30 % of the inputs malformed, every trajectory invalid: it fails safe
       on the bad input (not on the trajectories), and every command after that is 0 V;
    3. recovery: valid inputs and ~/reset bring it back;
    4. e-stop flood (true 10 % of the time): 0 V from the first true on, then recovery.

    Every command of every phase must be 3 finite values within +-10 V. stale_timeout is
    0.5 s: a VM stall must not make the valid phase fail safe (the age check itself is
    tested on simulated time).
    """
    env = {**ros_env, 'ROS_LOG_DIR': str(tmp_path / 'ros_log'), 'PYTHONUNBUFFERED': '1'}
    log = open(tmp_path / 'controller.log', 'w', encoding='utf-8')
    proc = subprocess.Popen(
        [sys.executable, '-m', 'exca_funnel_control.ros.controller_node', '--ros-args',
         '-p', 'stale_timeout:=0.5', '-p', 'autostart:=true'], cwd=REPO, env=env, stdout=log,
        stderr=subprocess.STDOUT)
    peer = FloodPeer(int(env['ROS_DOMAIN_ID']))
    rng = np.random.default_rng(20240611)
    sent = 0
    rates: dict[str, float] = {}
    try:
        def alive() -> bool:
            if proc.poll() is not None:
                raise AssertionError(f'controller exited with {proc.returncode}:\n'
                                     + (tmp_path / 'controller.log').read_text())
            return True

        def release() -> None:
            peer.pub_estop.publish(Bool(data=False))
            peer.valid_inputs(rng)

        def flood(name: str, publish: Callable[[int], None]) -> tuple[int, int]:
            """Flood for FLOOD_S; the window (system clock ns) and the command rate in it."""
            nonlocal sent
            t0 = time.time_ns()
            sent += 4 * peer.flood(FLOOD_S, publish)
            t1 = time.time_ns()
            peer.spin_until(lambda: any(stamp > t1 for stamp, _ in peer.commands), 5.0,
                            f'a command after the {name} flood', release)
            alive()
            rates[name] = sum(t0 <= stamp < t1 for stamp, _ in peer.commands) / FLOOD_S
            return t0, t1

        def errors_since(t0: int) -> list[tuple[int, int, str]]:
            return [s for s in peer.status if s[0] >= t0 and s[1] == Level.ERROR]

        def faults_since(t0: int) -> list[tuple[int, int, str]]:
            # the loop watchdog's ERROR "control loop not running" (a tick gap of a few
            # periods while 4 kHz of messages share the 2 cores) is not latched: not a fault
            return [s for s in errors_since(t0) if 'control loop not running' not in s[2]]

        def commands_since(t0: int) -> list[list[float]]:
            return [u for stamp, u in peer.commands if stamp >= t0]

        def recover(what: str) -> int:
            """Release, valid inputs, ~/reset until RUNNING; returns when (ns) it ran."""
            for _ in range(50):
                release()
                peer.executor.spin_once(timeout_sec=0.002)
            future = peer.reset_client.call_async(Trigger.Request())
            peer.spin_until(future.done, 10.0, f'~/reset answer after {what}', release)
            assert future.result().success, future.result().message
            t_reset = time.time_ns()
            peer.spin_until(lambda: any(stamp > t_reset and level == Level.OK
                                        for stamp, level, _ in peer.status), 10.0,
                            f'running again after {what}', release)
            return t_reset

        peer.spin_until(lambda: alive() and peer.reset_client.service_is_ready() and any(
            level == Level.OK for _, level, _ in peer.status), 30.0, 'controller running',
            release)

        # 1. valid flood
        hold = joint_trajectory_msg([0.5], [Q0])

        def valid(k: int) -> None:
            peer.valid_inputs(rng)
            peer.pub_trajectory.publish(hold)
            peer.pub_estop.publish(Bool(data=False))
        t0, _ = flood('valid', valid)
        latched = faults_since(t0)
        assert not latched, latched
        record_property('loop_not_running_reports_valid_flood', len(errors_since(t0)))

        # 2. adversarial flood: bad inputs and trajectories, e-stop released
        def adversarial(k: int) -> None:
            t = peer.now()
            peer.pub_joints.publish(_bad_joint_state(rng, t) if rng.random() < 0.3
                                    else joint_state_msg(t, Q0))
            data = P0.copy()
            if rng.random() < 0.3:
                data[int(rng.integers(6))] = float(rng.choice([NAN, INF]))
                if rng.random() < 0.5:
                    data = data[:5]
            peer.pub_pressures.publish(float_array_msg(data, ['p']))
            peer.pub_trajectory.publish(_bad_trajectory(rng))
            peer.pub_estop.publish(Bool(data=False))
        t0, _ = flood('adversarial', adversarial)
        # the fault's status may still be queued behind the flood's messages here
        peer.spin_until(lambda: bool(faults_since(t0)), 5.0, 'the fault after the adversarial '
                        'flood')
        faults = faults_since(t0)
        assert faults and 'invalid /' in faults[0][2], faults[:1]
        after = commands_since(faults[0][0])
        assert after and all(u == [0.0, 0.0, 0.0] for u in after)

        # 3. it still works
        recover('the adversarial flood')

        # 4. e-stop flood, inputs valid
        def estop(k: int) -> None:
            peer.valid_inputs(rng)
            peer.pub_estop.publish(Bool(data=bool(rng.random() < 0.1)))
        t0, _ = flood('e-stop', estop)
        peer.spin_until(lambda: bool(faults_since(t0)), 5.0, 'the fault after the e-stop flood')
        faults = faults_since(t0)
        assert faults and 'emergency stop' in faults[0][2], faults[:1]
        after = commands_since(faults[0][0])
        assert after and all(u == [0.0, 0.0, 0.0] for u in after)
        t_reset = recover('the e-stop flood')
        peer.spin_until(lambda: len(commands_since(t_reset)) > 10, 5.0, 'commands', release)
        alive()

        for _, u in peer.commands:
            assert len(u) == 3 and all(math.isfinite(v) and abs(v) <= U_MAX_V for v in u), u
        record_property('flood_messages_sent', sent)
        for name, rate in rates.items():
            record_property(f'commands_per_s_{name}', rate)
        print(f'\nflood: {sent} messages at {FLOOD_RATE_HZ:g} Hz per topic; /valve_voltages '
              'per s during the floods: '
              + ', '.join(f'{name} {rate:.0f}' for name, rate in rates.items()))
    finally:
        peer.close()
        stop_process(proc, env)
        log.close()
    assert proc.returncode == 0, (tmp_path / 'controller.log').read_text()
