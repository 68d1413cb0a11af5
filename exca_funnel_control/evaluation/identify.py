# SPDX-License-Identifier: Apache-2.0
"""``exca_eval deadband --ros``: the valve ramp test (:mod:`.deadband_id`) on the bus.

A node of its own (``exca_deadband_ramp``, not one of the package's executables), for a
machine behind a bridge or for ``plant_sim``, on the contract's topics:

* subscribes ``joint_states`` and ``emergency_stop`` (both best effort, keep last 1:
  :data:`~exca_funnel_control.ros.common.SENSOR_QOS`, which matches a reliable and a
  best-effort publisher alike, so an operator's e-stop is heard whatever QoS it is sent with);
* publishes ``valve_voltages`` (reliable, keep last 1) every 10 ms (wall clock): the
  test's command, 0 V once it has ended or stopped.

The names are relative, so in the root namespace they are the contract's
``/joint_states``, ``/emergency_stop`` and ``/valve_voltages``, and ROS arguments
(``--ros-args -r __ns:=/bench -r joint_states:=/bridge/joints``) remap them.

The ramp runs on the samples' own time (``header.stamp``), so a plant on simulated time
is tested alike. It will not start while another node publishes ``/valve_voltages`` (a
running controller would fight the ramp). It stops the test with 0 V, for good, on:
an emergency stop; a joint state that is not valid (names, lengths, NaN: the message
rules of the controller); no valid joint state for ``stale_timeout_s`` (wall clock); a
joint that moves too far (:class:`~.deadband_id.RampSettings`); SIGINT or SIGTERM (0 V is
published before the node goes, and the test ends as stopped). After the end it sends
0 V for another 0.2 s so that a lost message cannot leave a valve open.
"""
from __future__ import annotations

import time
from typing import Any, Callable, Sequence

import rclpy
from rclpy.context import Context
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions
from sensor_msgs.msg import JointState
from std_msgs.msg import Bool, Float64MultiArray

from exca_funnel_control.evaluation.deadband_id import DeadbandRamp, RampSettings
from exca_funnel_control.ros.common import (
    ESTOP_QOS,
    float_array_msg,
    joint_state_to_arrays,
    MessageError,
    pressures_from_msg,
    QUIET_SUBSCRIPTION,
    RELIABLE_QOS,
    SENSOR_QOS,
    time_to_seconds,
    VALVE_LABELS,
)
from exca_funnel_control.ros.process import StopSignals

PERIOD_S = 0.01
ZERO_TAIL_S = 0.2


def ros_init_args(ros_args: Sequence[str] | None) -> list[str]:
    """Return the argument list for ``rclpy.init``.

    A program name, then ``--ros-args`` and the ROS arguments (``ros_args`` with or without its
    leading ``--ros-args``; None: none).
    """
    args = list(ros_args or [])
    if args and args[0] == '--ros-args':
        args = args[1:]
    return ['exca_eval'] + (['--ros-args', *args] if args else [])


class DeadbandRampNode(Node):
    """Runs a :class:`DeadbandRamp` on ``joint_states`` and ``valve_voltages``.

    ``test``: another test with the same interface (``step``, ``abort``, ``done``,
    ``phase``, ``current``, ``aborted``) instead; with ``pressures`` it also takes
    ``cylinder_pressures`` (best effort) and its ``step`` gets them: a test that needs
    them does not start before they come, and stops when they are stale or invalid;
    its command is published on each sample as well as on the timer.
    """

    def __init__(self, context: Context, settings: RampSettings | None, stale_timeout_s: float,
                 start_timeout_s: float, log: Callable[[str], None] = print,
                 test: Any = None, pressures: bool = False, name: str = 'exca_deadband_ramp',
                 label: str = 'deadband') -> None:
        super().__init__(name, context=context)
        self.test = test if test is not None else DeadbandRamp(settings)
        self._label = label
        self._pressures = pressures
        self._p: list[float] | None = None
        self._p_rx: float | None = None            # monotonic time of the last valid pressures
        self._log = log
        self._stale = stale_timeout_s
        self._t_created = time.monotonic()
        self._start_timeout = start_timeout_s
        self._last_rx: float | None = None        # monotonic time of the last valid sample
        self._u = [0.0, 0.0, 0.0]
        self._ended_at: float | None = None
        self._phase = ''
        self._pub = self.create_publisher(Float64MultiArray, 'valve_voltages', RELIABLE_QOS)
        self.create_subscription(JointState, 'joint_states', self._on_joints, SENSOR_QOS,
                                 event_callbacks=QUIET_SUBSCRIPTION)
        if pressures:
            self.create_subscription(Float64MultiArray, 'cylinder_pressures',
                                     self._on_pressures, SENSOR_QOS,
                                     event_callbacks=QUIET_SUBSCRIPTION)
        # best effort, keep last 1: matches any e-stop publisher (docs/ros_interface.md, QoS)
        self.create_subscription(Bool, 'emergency_stop', self._on_estop, ESTOP_QOS,
                                 event_callbacks=QUIET_SUBSCRIPTION)
        self.create_timer(PERIOD_S, self._tick)

    @property
    def finished(self) -> bool:
        """The test has ended (or stopped) and the 0 V tail has been sent."""
        return self._ended_at is not None and time.monotonic() - self._ended_at >= ZERO_TAIL_S

    def stop(self, reason: str) -> None:
        """Stop the test with 0 V (published at once)."""
        if not self.test.done:
            self._log(f'{self._label}: stopped: {reason}')
        self.test.abort(reason)
        self._u = [0.0, 0.0, 0.0]
        self._pub.publish(float_array_msg(self._u, VALVE_LABELS))

    def _on_estop(self, msg: Bool) -> None:
        if msg.data:
            self.stop('emergency stop')

    def _on_pressures(self, msg: Float64MultiArray) -> None:
        if self.test.done:
            return
        try:
            self._p = pressures_from_msg(msg).tolist()
        except MessageError as exc:
            self.stop(f'rejected {self._p_topic}: {exc}')
            return
        self._p_rx = time.monotonic()

    @property
    def _p_topic(self) -> str:
        return self.resolve_topic_name('cylinder_pressures')

    def _on_joints(self, msg: JointState) -> None:
        if self.test.done:
            return
        # nobody else may command the valves: checked at every sample, not only the first,
        # because on a bus that is already up the first sample can come before discovery
        # has seen the other publishers (and one may also start mid-test)
        others = self.count_publishers(self._pub.topic_name) - 1
        if others > 0:
            self.stop(f'{others} other publisher(s) on {self._pub.topic_name}: stop the '
                      'controller (or bridge mode) that commands the valves first')
            return
        try:
            q, _ = joint_state_to_arrays(msg)
        except MessageError as exc:
            self.stop(f'rejected /joint_states: {exc}')
            return
        now = time.monotonic()
        if self._pressures:
            if self._p is None:                 # not started until the pressures come
                return
            assert self._p_rx is not None
            if now - self._p_rx > self._stale:
                self.stop(f'{self._p_topic} stale: none for {now - self._p_rx:.3f} s '
                          f'(limit {self._stale:g} s)')
                return
        self._last_rx = now
        t = time_to_seconds(msg.header.stamp)
        self._u = (self.test.step(t, q.tolist(), self._p) if self._pressures
                   else self.test.step(t, q.tolist()))
        if self._pressures:
            # the commissioning test measures the lag from command to flow: its command
            # goes out on the sample it answers, not on the next timer tick (up to 10 ms
            # later, a delay that would be read as spool lag)
            self._pub.publish(float_array_msg(self._u, VALVE_LABELS))
        cur = self.test.current
        what = '' if cur is None else f" {VALVE_LABELS[cur[0]]} {'+' if cur[1] > 0 else '-'}"
        phase = self.test.phase + what
        if phase != self._phase:           # a new phase, or the same on another valve
            self._phase = phase
            self._log(f'{self._label}: {phase}')

    def _tick(self) -> None:
        now = time.monotonic()
        if not self.test.done:
            if self._last_rx is None:
                if now - self._t_created > self._start_timeout:
                    self.stop(f'no valid /joint_states within {self._start_timeout:g} s')
            elif now - self._last_rx > self._stale:
                self.stop(f'/joint_states stale: none for {now - self._last_rx:.3f} s '
                          f'(limit {self._stale:g} s)')
        if self.test.done:
            self._u = [0.0, 0.0, 0.0]
            if self._ended_at is None:
                self._ended_at = now
        self._pub.publish(float_array_msg(self._u, VALVE_LABELS))


def run_on_bus(settings: RampSettings | None, stale_timeout_s: float = 0.25,
               start_timeout_s: float = 10.0, max_s: float = 600.0,
               log: Callable[[str], None] = print,
               domain_id: int | None = None,
               ros_args: Sequence[str] | None = None, test: Any = None,
               pressures: bool = False, name: str = 'exca_deadband_ramp',
               label: str = 'deadband') -> Any:
    """Run the ramp test over DDS until it ends.

    ``domain_id`` None: this process's ``ROS_DOMAIN_ID``; ``ros_args``: ROS arguments (remappings,
    ``__ns``), with or without the leading ``--ros-args``. ``test``, ``pressures``, ``name``,
    ``label``: as :class:`DeadbandRampNode` (``exca_eval commission`` runs its test so). Returns
    the test.

    SIGINT/SIGTERM stop it with 0 V (``aborted`` "interrupted (SIGINT)"). ``max_s`` (wall
    s) bounds the whole test.
    """
    context = Context()
    rclpy.init(args=ros_init_args(ros_args), context=context, domain_id=domain_id,
               signal_handler_options=SignalHandlerOptions.NO)
    signals = StopSignals().install()
    node = DeadbandRampNode(context, settings, stale_timeout_s, start_timeout_s, log, test,
                            pressures, name, label)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    t0 = time.monotonic()
    try:
        try:
            while not node.finished and not signals.received:
                if time.monotonic() - t0 > max_s:
                    node.stop(f'not finished after {max_s:g} s')
                executor.spin_once(timeout_sec=PERIOD_S)
        except ExternalShutdownException:
            pass
        if not node.finished:                  # a signal, or the context shut down
            signals.ignore()                   # a second signal must not interrupt the 0 V
            node.stop(f'interrupted ({signals.names})' if signals.received else 'interrupted')
            tail_end = time.monotonic() + 2.0 * ZERO_TAIL_S
            while not node.finished and time.monotonic() < tail_end and context.ok():
                executor.spin_once(timeout_sec=PERIOD_S)      # the 0 V tail
    finally:
        signals.ignore()
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown(context=context)
        signals.restore()
    return node.test
