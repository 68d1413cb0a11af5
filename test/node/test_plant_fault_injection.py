# SPDX-License-Identifier: Apache-2.0
"""plant_sim's fault injection: faults from its ``~/inject_fault`` topic and its faults file.

The node runs in a private context on its own simulated clock (``publish_clock``, no
sensor noise); a peer node commands it and records its joint states, true states,
diagnostics and log. The faults themselves are :mod:`exca_plant_sim.faults`
(test/unit/test_fault_injection.py); the controller's detection of them is
test_controller_faults.py.
"""
from __future__ import annotations

from collections.abc import Callable
import math
from pathlib import Path
import re
import time
from typing import Any

import numpy as np
import pytest

rclpy = pytest.importorskip('rclpy')

from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from rcl_interfaces.msg import Log  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.node import Node  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from rclpy.qos import QoSProfile, ReliabilityPolicy  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from std_msgs.msg import Float64MultiArray, String  # noqa: E402

from exca_funnel_control.ros.common import float_array_msg, time_to_seconds  # noqa: E402
from exca_plant_sim.plant_node import DEFAULT_Q0, PlantSimNode  # noqa: E402

# plant_sim in real time (0.5-2x) against a peer in this process: run apart from the
# other tests, one at a time (pytest.ini, "serial")
pytestmark = pytest.mark.serial

Q0 = np.array(DEFAULT_Q0)                        # rad, the plant's start state
RECORD_QOS = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)


class PlantPeer:
    """plant_sim (simulated clock, no noise) and a node that commands and records it."""

    def __init__(self, context: Any, overrides: dict[str, Any]) -> None:
        params = {'publish_clock': True, 'sensors.noise': False, **overrides}
        self.node = PlantSimNode(context=context, parameter_overrides=[
            Parameter(k, value=v) for k, v in params.items()])
        self.peer = Node('fault_peer', context=context)
        self.executor = SingleThreadedExecutor(context=context)
        self.executor.add_node(self.node)
        self.executor.add_node(self.peer)
        self.joints: list[tuple[float, np.ndarray]] = []       # (stamp, q)
        self.true: list[tuple[float, np.ndarray]] = []
        self.status: list[dict[str, str]] = []
        self.logs: list[str] = []
        p = self.peer
        p.create_subscription(JointState, '/joint_states', lambda m: self.joints.append(
            (time_to_seconds(m.header.stamp), np.array(m.position))), RECORD_QOS)
        p.create_subscription(JointState, '/plant_sim/true_joint_states',
                              lambda m: self.true.append((time_to_seconds(m.header.stamp),
                                                          np.array(m.position))), RECORD_QOS)
        p.create_subscription(DiagnosticArray, '/diagnostics', lambda m: self.status.extend(
            {kv.key: kv.value for kv in s.values} for s in m.status if s.name == 'plant_sim'),
            RECORD_QOS)
        p.create_subscription(Log, '/rosout', lambda m: self.logs.append(m.msg), RECORD_QOS)
        self.pub_command = p.create_publisher(Float64MultiArray, '/valve_voltages', 10)
        self.pub_inject = p.create_publisher(String, '/plant_sim/inject_fault', 10)
        deadline = time.monotonic() + 5.0
        while not (self.pub_inject.get_subscription_count() and self.true):
            assert time.monotonic() < deadline
            self.executor.spin_once(timeout_sec=0.005)

    def run(self, sim_s: float, command: list[float]) -> None:
        end = self.true[-1][0] + sim_s
        deadline = time.monotonic() + 10.0 + 5.0 * sim_s
        next_command = 0.0
        while self.true[-1][0] < end:
            assert time.monotonic() < deadline, 'plant_sim too slow'
            if self.true[-1][0] >= next_command:
                self.pub_command.publish(float_array_msg(command, ['u'] * 3))
                next_command = self.true[-1][0] + 0.01
            self.executor.spin_once(timeout_sec=0.002)

    def run_until(self, done: Callable[[], bool], sim_s: float, command: list[float]) -> None:
        """Run in 10 ms steps until ``done()``; fail after ``sim_s`` simulated seconds."""
        end = self.true[-1][0] + sim_s
        while not done():
            assert self.true[-1][0] < end, f'not within {sim_s} s of simulated time'
            self.run(0.01, command)

    def inject(self, text: str, kind: str) -> float:
        """Send a fault; spin until plant_sim's log says it took this one (``kind``).

        Returns the simulated time the fault starts at, from that log: the recorded
        topics lag the plant (this process spins both), so the test reads them up to that
        time, not up to what it has received when the log comes.
        """
        n = len(self.logs)
        self.pub_inject.publish(String(data=text))
        deadline = time.monotonic() + 5.0
        while True:
            found = [m for m in self.logs[n:] if f'~/inject_fault: {kind}' in m]
            if found:
                match = re.search(r' from ([0-9.]+) s', found[0])
                assert match, found[0]
                return float(match.group(1))
            assert time.monotonic() < deadline, self.logs[n:]
            self.executor.spin_once(timeout_sec=0.005)

    def wait_log(self, n: int, text: str) -> None:
        """Spin until a log after the first ``n`` holds ``text``."""
        deadline = time.monotonic() + 5.0
        while not any(text in m for m in self.logs[n:]):
            assert time.monotonic() < deadline, self.logs[n:]
            self.executor.spin_once(timeout_sec=0.005)

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()
        self.peer.destroy_node()


def test_plant_sim_injects_faults_from_the_topic(ros_context: Any) -> None:
    # at half real time: this process spins the plant and the recorder, and on a slow
    # machine the recorder falls behind a faster plant, which then runs on under the last
    # command (into the arm's end stop before the stuck valve begins)
    p = PlantPeer(ros_context, {'realtime_factor': 0.5})
    try:
        p.run(0.1, [0.0, 0.0, 0.0])
        # freeze: messages keep coming with one stamp and one value
        start = p.inject('{kind: freeze, duration_s: 0.1}', 'freeze')
        p.run_until(lambda: p.joints[-1][0] > start + 0.12, 5.0, [0.0, 2.0, 0.0])
        during = [(stamp, q) for stamp, q in p.joints if stamp >= start - 0.01]
        runs: list[list[tuple[float, np.ndarray]]] = []
        for stamp, q in during:
            if runs and runs[-1][0][0] == stamp:
                runs[-1].append((stamp, q))
            else:
                runs.append([(stamp, q)])
        frozen = max(runs, key=len)
        assert len(frozen) >= 10                  # 10+ messages, one stamp, one value
        assert all(np.array_equal(q, frozen[0][1]) for _, q in frozen)
        # stuck valve: the arm keeps moving the +2 V way (q2 falls) under a -2 V command.
        # The status is asked for at once, from the node: the recorded topics can lag the
        # plant by a second (this process spins both), longer than a short fault lasts
        start = p.inject('[{kind: stuck_valve, valve: arm, duration_s: 2.0}]', 'stuck_valve')
        n = len(p.status)
        p.node._diagnostics.publish()
        deadline = time.monotonic() + 5.0
        while not any('stuck_valve(valve=arm)' in s['active_faults'] for s in p.status[n:]):
            assert time.monotonic() < deadline, p.status[n:]
            p.executor.spin_once(timeout_sec=0.01)
        p.run_until(lambda: p.true[-1][0] >= start, 5.0, [0.0, 2.0, 0.0])
        before = next(q for t, q in p.true if t >= start)[1]
        p.run_until(lambda: p.true[-1][0] >= start + 0.28, 5.0, [0.0, -2.0, 0.0])
        late = next(q for t, q in p.true if t >= start + 0.28)[1]
        assert late < before - 0.05
        # restart: the true state jumps back to q0; a bad message is refused with a reason
        assert abs(p.true[-1][1][1] - Q0[1]) > 0.1
        n = len(p.true)
        p.inject('faults: [{kind: restart}]', 'restart')
        # exactly the start state, once the plant has applied it (the recorder may lag)
        p.run_until(lambda: any(np.array_equal(q, Q0) for _, q in p.true[n:]), 2.0,
                    [0.0, 0.0, 0.0])
        n = len(p.logs)
        p.pub_inject.publish(String(data='{kind: smoke}'))
        p.wait_log(n, '~/inject_fault rejected')
        assert any('~/inject_fault rejected' in m and "fault kind = 'smoke'" in m
                   for m in p.logs[n:])
    finally:
        p.close()


def test_plant_sim_faults_file_parameter(ros_context: Any, tmp_path: Path) -> None:
    path = tmp_path / 'drop.yaml'
    path.write_text('name: drop\nfaults:\n  - {kind: dropout, start_s: 0.1, duration_s: 0.1}\n'
                    '  - {kind: nan, start_s: 0.25, duration_s: 0.02, target: bucket}\n')
    p = PlantPeer(ros_context, {'faults_file': str(path), 'realtime_factor': 2.0})
    try:
        p.run(0.4, [0.0, 0.0, 0.0])
        stamps = np.array([s for s, _ in p.joints])
        gap = np.diff(stamps).max()
        assert gap == pytest.approx(0.105, abs=1e-6)            # 0.1 s without a message
        nan = [s for s, q in p.joints if math.isnan(q[2])]
        assert nan and min(nan) == pytest.approx(0.25) and len(nan) == 4
        assert all(np.isfinite(q[:2]).all() for _, q in p.joints)
    finally:
        p.close()
    with pytest.raises(Exception, match="parameter faults_file = 'faults/none.yaml'"):
        PlantSimNode(context=ros_context, parameter_overrides=[
            Parameter('faults_file', value='faults/none.yaml')])
