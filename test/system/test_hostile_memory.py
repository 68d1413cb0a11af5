# SPDX-License-Identifier: Apache-2.0
"""Issue 17, finding 6: oversized messages do not make the controller's memory grow.

It does not grow without bound (docs/faults.md, "Hostile inputs").

The controller runs as its own process (the executable, autostart, no plant); the test
publishes 1,000,000-element /cylinder_pressures messages (8 MB each) at it and reads the
process's resident set from /proc. Fast DDS keeps a reassembly buffer as large as the
largest sample the reader has seen, so the first such message may cost about its size;
every further one must cost nothing more.
"""
from __future__ import annotations

import os
from pathlib import Path
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

rclpy = pytest.importorskip('rclpy')

from rclpy.node import Node  # noqa: E402
from std_msgs.msg import Float64MultiArray  # noqa: E402

from exca_funnel_control.ros.common import RELIABLE_QOS  # noqa: E402

ELEMENTS = 1_000_000
MESSAGE_MB = ELEMENTS * 8 / 2**20


def rss_mb(pid: int) -> float:
    with open(f'/proc/{pid}/status', encoding='ascii') as status:
        for line in status:
            if line.startswith('VmRSS:'):
                return int(line.split()[1]) / 1024.0
    raise AssertionError(f'no VmRSS for process {pid}')


def test_finding6_oversized_pressure_messages_do_not_grow_the_controllers_memory(
        ros_env: dict[str, str], tmp_path: Path) -> None:
    env = {**ros_env, 'ROS_LOG_DIR': str(tmp_path / 'ros_log')}
    log_path = tmp_path / 'controller.log'
    with open(log_path, 'w', encoding='utf-8') as log:
        proc = subprocess.Popen(
            [sys.executable, '-m', 'exca_funnel_control.ros.controller_node', '--ros-args',
             '-p', 'autostart:=true'], env=env, stdout=log, stderr=subprocess.STDOUT)
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=int(env['ROS_DOMAIN_ID']))
    node = Node('hostile_memory', context=context)
    pub = node.create_publisher(Float64MultiArray, '/cylinder_pressures', RELIABLE_QOS)
    big = Float64MultiArray()
    big.data = np.zeros(ELEMENTS).tolist()
    try:
        deadline = time.monotonic() + 30.0
        while pub.get_subscription_count() == 0:
            assert proc.poll() is None, log_path.read_text()
            assert time.monotonic() < deadline, log_path.read_text()
            time.sleep(0.05)
        time.sleep(1.0)

        def send(n: int) -> float:
            for _ in range(n):
                pub.publish(big)
                time.sleep(0.3)
            time.sleep(1.5)
            assert proc.poll() is None, log_path.read_text()
            return rss_mb(proc.pid)

        before = rss_mb(proc.pid)
        after_one = send(1)
        after_eleven = send(10)
        grown = after_eleven - after_one
        # one more message's worth would be per-message growth (8 MB each, 80 MB for 10)
        assert grown < MESSAGE_MB, (before, after_one, after_eleven)
        assert after_eleven - before < 3.0 * MESSAGE_MB, (before, after_one, after_eleven)
    finally:
        node.destroy_node()
        rclpy.try_shutdown(context=context)
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout=15.0)
        except subprocess.TimeoutExpired:
            os.kill(proc.pid, signal.SIGKILL)
            proc.wait()
