"""The part of the node-test harnesses that drives funnel_controller on a simulated clock.

``test_controller_node.Harness`` and ``test_faults.Bench`` differ in what they feed the
node each period and what they record; both subclass :class:`SimClockDriver`, which owns
how a test waits for the node, advances ``/clock``, sends a trajectory, calls
``~/reset`` and cleans up. A subclass sets ``node``, ``peer``, ``executor``,
``pub_clock``, ``pub_trajectory``, ``reset_client``, ``commands`` and ``logs``.
"""
from __future__ import annotations

import time
from typing import Any, Callable


class SimClockDriver:
    node: Any
    peer: Any
    executor: Any
    pub_clock: Any
    pub_trajectory: Any
    reset_client: Any
    commands: list
    logs: list

    def spin_until(self, done: Callable[[], bool], timeout_s: float = 5.0) -> None:
        deadline = time.monotonic() + timeout_s
        while not done():
            assert time.monotonic() < deadline, "timed out waiting for the node"
            self.executor.spin_once(timeout_sec=0.005)

    def advance_clock(self, t: float) -> None:
        """Let the inputs published for ``t`` arrive, publish /clock ``t`` and wait for the
        command of that control tick."""
        from rosgraph_msgs.msg import Clock

        from exca_funnel_control.ros_common import seconds_to_time
        for _ in range(3):
            self.executor.spin_once(timeout_sec=0.0)
        count = len(self.commands)
        self.pub_clock.publish(Clock(clock=seconds_to_time(t)))
        self.spin_until(lambda: len(self.commands) > count)

    def send(self, msg: Any) -> None:
        """Publish a trajectory and wait until the node has logged its verdict on it."""
        n = len(self.logs)
        self.pub_trajectory.publish(msg)
        self.spin_until(lambda: any("trajectory" in m for m in self.logs[n:]))

    def reset(self) -> Any:
        from std_srvs.srv import Trigger
        future = self.reset_client.call_async(Trigger.Request())
        self.spin_until(future.done)
        return future.result()

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()
        self.peer.destroy_node()
