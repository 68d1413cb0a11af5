# SPDX-License-Identifier: Apache-2.0
"""Drive ``funnel_controller`` (or a node beside it) on a simulated clock, in-process.

:class:`SimClockDriver` owns how a test waits for a node, advances ``/clock``, sends a
trajectory, calls ``~/reset`` and cleans up; :class:`ControllerHarness` adds the
controller itself (started with ``autostart``, or driven through its lifecycle), a peer
node that feeds it joint states and pressures and records the commands, the reference,
the control status and the log. Simulated time makes ages, timeouts and interpolation
exact, so a stalled machine cannot make a sample look stale.

rclpy, the messages and the nodes are imported inside the functions that use them: the
package imports without ROS 2 (the package docstring's promise).
"""
from __future__ import annotations

from collections.abc import Callable, Iterator, Mapping
import contextlib
import gc
import threading
import time
from typing import Any

import numpy as np

#: the simulated time of the first tick (s) and one control period at 100 Hz (s)
T_START = 100.0
DT = 0.01
#: the start of the leveling pass (rad), a pose inside every joint's range
Q0 = np.array([0.1656, -0.8577, -1.4024])


@contextlib.contextmanager
def private_context() -> Iterator[Any]:
    """Yield an initialised ``rclpy.Context`` of the test's own, shut down afterwards."""
    import rclpy
    context = rclpy.Context()
    rclpy.init(context=context)
    try:
        yield context
    finally:
        rclpy.try_shutdown(context=context)


def print_past_capture(request: Any, text: str) -> None:
    """Print ``text`` to the terminal past pytest's output capture (a module's end report).

    ``request``: the fixture's ``pytest.FixtureRequest``.
    """
    capture = request.config.pluginmanager.get_plugin('capturemanager')
    if capture is not None:
        with capture.global_and_fixture_disabled():
            print(text, flush=True)
    else:
        print(text)


def change_state(node: Any, transition: str) -> bool:
    """Run a lifecycle ``transition`` of an in-process managed node; True if it succeeded.

    The transitions: configure, activate, deactivate, cleanup, shutdown.
    """
    from rclpy.lifecycle import TransitionCallbackReturn
    return getattr(node, f'trigger_{transition}')() == TransitionCallbackReturn.SUCCESS


class ControllerProbe:
    """The one door into an in-process ``funnel_controller``'s internals, for tests.

    For what no topic, service or /diagnostics value shows: driving the node's callbacks
    by hand without an executor (a test that patches the node's clock), the timer period
    the tick phase lock set, the core controller's learned state, and the reason of a
    failed transition. Everything else goes through the ROS interface. It reads the node's
    public accessors only (``control_loop``, ``loop_driver``, ``control_timer``).
    """

    def __init__(self, node: Any) -> None:
        self.node = node

    @property
    def controller(self) -> Any:
        """The core controller running now (None when unconfigured)."""
        return self.node.control_loop.controller

    @property
    def timer_period_ns(self) -> int:
        """The control timer's period in force (ns)."""
        return self.node.control_timer.timer_period_ns

    @property
    def transition_error(self) -> str | None:
        """Why the last lifecycle transition failed (also logged), or None."""
        return self.node.transition_error

    def tick(self) -> None:
        """Run the control timer's callback now."""
        self.node.loop_driver.on_tick()

    def joint_states(self, msg: Any) -> None:
        """Deliver a /joint_states message now."""
        self.node.loop_driver.on_joint_states(msg)

    def cylinder_pressures(self, msg: Any) -> None:
        """Deliver a /cylinder_pressures message now."""
        self.node.loop_driver.on_pressures(msg)

    def apply_pending_gains(self, t: float) -> None:
        """Apply a gains change at ``t`` (s) as the next step would, without the step."""
        self.node.control_loop.apply_gains(t)


class CommandRecorder:
    """A node of the test on its own thread: records /valve_voltages with arrival times.

    Attributes
    ----------
    commands
        (time.monotonic() at arrival, the command as an array) of every message.
    sent_ns
        The source timestamp (system clock, ns) of each message in ``commands``.
    pub_estop
        A publisher on /emergency_stop.
    """

    def __init__(self, context: Any) -> None:
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.node import Node
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        from std_msgs.msg import Bool, Float64MultiArray

        self.node = Node('estop_recorder', context=context)
        self.commands: list[tuple[float, np.ndarray]] = []
        self.sent_ns: list[int] = []
        qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)

        def on_command(msg: Any, info: Any) -> None:
            self.commands.append((time.monotonic(), np.array(msg.data)))
            self.sent_ns.append(int(info['source_timestamp']))

        self.node.create_subscription(Float64MultiArray, '/valve_voltages', on_command, qos)
        self.pub_estop = self.node.create_publisher(Bool, '/emergency_stop', 10)
        self.executor = SingleThreadedExecutor(context=context)
        self.executor.add_node(self.node)
        self.thread = threading.Thread(target=self._spin, daemon=True)
        self.running = True
        self.thread.start()

    def _spin(self) -> None:
        while self.running:
            self.executor.spin_once(timeout_sec=0.002)

    def close(self) -> None:
        """Stop the thread and destroy the node."""
        self.running = False
        self.thread.join(2.0)
        self.executor.shutdown()
        self.node.destroy_node()


class SimClockDriver:
    """Waiting, /clock, trajectories and ``~/reset`` for a node under test.

    A subclass sets ``node``, ``peer``, ``executor``, ``pub_clock``, ``pub_trajectory``,
    ``reset_client``, ``commands`` and ``logs``.
    """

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
            assert time.monotonic() < deadline, 'timed out waiting for the node'
            self.executor.spin_once(timeout_sec=0.005)

    def advance_clock(self, t: float) -> None:
        """Let the inputs published for ``t`` arrive and publish /clock ``t``.

        Then wait for the command of that control tick.
        """
        from rosgraph_msgs.msg import Clock

        from exca_funnel_control.ros.common import seconds_to_time
        for _ in range(3):
            self.executor.spin_once(timeout_sec=0.0)
        count = len(self.commands)
        self.pub_clock.publish(Clock(clock=seconds_to_time(t)))
        self.spin_until(lambda: len(self.commands) > count)

    def send(self, msg: Any) -> None:
        """Publish a trajectory and wait until the node has logged its verdict on it."""
        n = len(self.logs)
        self.pub_trajectory.publish(msg)
        self.spin_until(lambda: any('trajectory' in m for m in self.logs[n:]))

    def reset(self) -> Any:
        from std_srvs.srv import Trigger
        future = self.reset_client.call_async(Trigger.Request())
        self.spin_until(future.done)
        return future.result()

    def close(self) -> None:
        # out of the executor first: a node it still holds is destroyed only when rclpy
        # next finds it unused, and until then its /rosout publisher stays registered,
        # so the logs of the next node of the same name would be lost
        for node in (self.node, self.peer):
            self.executor.remove_node(node)
        self.executor.shutdown()
        self.node.destroy_node()
        self.peer.destroy_node()
        # entities still referencing the destroyed nodes (in cycles) keep their rcl handles
        # and that publisher registration alive until collected
        gc.collect()


class ControllerHarness(SimClockDriver):
    """``funnel_controller`` in-process plus a peer node that feeds and records it.

    Parameters
    ----------
    context
        A private, initialised ``rclpy.Context`` (:func:`private_context`).
    overrides
        Parameters of the controller (name -> value) over ``use_sim_time`` and
        ``autostart`` (both true here).
    controller_factory
        Passed to the node (a double of the core controller), or None for the real one.
    pressures
        The 6 chamber pressures (Pa, the contract's order) the peer publishes; default
        those that hold :data:`Q0` on the simulated plant.

    Attributes
    ----------
    commands
        Every /valve_voltages message received, as arrays (V as published).
    references
        (stamp s, q, qd) of every ``~/reference`` message.
    diagnostics
        (level, message, values) of every control status; values merge all the node's
        tasks of that message.
    logs
        Every /rosout message text.
    """

    def __init__(self, context: Any, overrides: Mapping[str, Any] | None = None,
                 controller_factory: Callable[..., Any] | None = None,
                 pressures: Any = None, q0: Any = Q0) -> None:
        from diagnostic_msgs.msg import DiagnosticArray
        from rcl_interfaces.msg import Log
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.node import Node
        from rclpy.parameter import Parameter
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        from rosgraph_msgs.msg import Clock
        from sensor_msgs.msg import JointState
        from std_msgs.msg import Bool, Float64MultiArray
        from std_srvs.srv import Trigger
        from trajectory_msgs.msg import JointTrajectory

        from exca_funnel_control.ros.controller_node import FunnelControllerNode
        record = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
        params = {'use_sim_time': True, 'autostart': True, **(overrides or {})}
        self.node = FunnelControllerNode(
            context=context, controller_factory=controller_factory,
            parameter_overrides=[Parameter(k, value=v) for k, v in params.items()])
        self.peer = Node('test_peer', context=context)
        self.executor = SingleThreadedExecutor(context=context)
        self.executor.add_node(self.node)
        self.executor.add_node(self.peer)
        if pressures is None:
            from exca_plant_sim.plant import ExcavatorPlant
            pressures = ExcavatorPlant().equilibrium(np.asarray(q0, dtype=float))[6:12]
        self.p0 = np.asarray(pressures, dtype=float)
        self.commands: list[np.ndarray] = []
        self.references: list[tuple[float, np.ndarray, np.ndarray]] = []
        self.diagnostics: list[tuple[int, str, dict[str, str]]] = []
        self.logs: list[str] = []
        self.t = T_START - DT
        self.q = np.array(q0, dtype=float)
        p = self.peer
        self.pub_clock = p.create_publisher(Clock, '/clock', 10)
        self.pub_joints = p.create_publisher(JointState, '/joint_states', 10)
        self.pub_pressures = p.create_publisher(Float64MultiArray, '/cylinder_pressures', 10)
        self.pub_trajectory = p.create_publisher(JointTrajectory,
                                                 '/funnel_controller/joint_trajectory', 10)
        self.pub_estop = p.create_publisher(Bool, '/emergency_stop', 10)
        p.create_subscription(Float64MultiArray, '/valve_voltages',
                              lambda m: self.commands.append(np.array(m.data)), record)
        p.create_subscription(JointState, '/funnel_controller/reference', self._on_reference,
                              record)
        p.create_subscription(DiagnosticArray, '/diagnostics', self._on_diagnostics, record)
        p.create_subscription(Log, '/rosout', lambda m: self.logs.append(m.msg), record)
        self.reset_client = p.create_client(Trigger, '/funnel_controller/reset')
        self.spin_until(lambda: all(pub.get_subscription_count() > 0 for pub in (
            self.pub_clock, self.pub_estop)) and self.reset_client.service_is_ready())
        if self.node.lifecycle_state() == 'active':
            self.wait_for_inputs()

    def wait_for_inputs(self) -> None:
        """Wait until the controller's input and output topics are matched.

        It creates them at configure and activate.
        """
        p = self.peer
        self.spin_until(lambda: all(pub.get_subscription_count() > 0 for pub in (
            self.pub_joints, self.pub_pressures, self.pub_trajectory))
            and p.count_publishers('/valve_voltages') > 0
            and (not self.node.get_parameter('publish_signals').value
                 or p.count_publishers('/funnel_controller/reference') > 0))

    def _on_reference(self, msg: Any) -> None:
        stamp = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9
        self.references.append((stamp, np.array(msg.position), np.array(msg.velocity)))

    def _on_diagnostics(self, msg: Any) -> None:
        from exca_funnel_control.ros.reporter import status_source
        mine = [s for s in msg.status if status_source(s.name)[0] == 'funnel_controller']
        values = {kv.key: kv.value for s in mine for kv in s.values}
        for s in mine:
            if status_source(s.name)[1] == 'control':
                self.diagnostics.append((s.level[0], s.message, values))

    @property
    def probe(self) -> ControllerProbe:
        """:class:`ControllerProbe` of the controller under test."""
        return ControllerProbe(self.node)

    # ---------------------------------------------------------------- driving
    def transition(self, name: str) -> bool:
        """Run a lifecycle transition of the controller, then wait for its topics."""
        ok = change_state(self.node, name)
        if ok and name == 'activate':
            self.wait_for_inputs()
        self.settle()
        return ok

    def spin_for(self, wall_s: float) -> None:
        deadline = time.monotonic() + wall_s
        while time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=0.005)

    def joint_state(self, t: float, q: Any) -> Any:
        """Return the /joint_states message the peer publishes for ``q`` at ``t``."""
        from exca_funnel_control.ros.common import joint_state_msg
        return joint_state_msg(t, q)

    def pressure_msg(self) -> Any:
        from exca_funnel_control.ros.common import float_array_msg
        return float_array_msg(self.p0, ['p'] * 6)

    def publish_inputs(self, joints: Any = None, pressures: Any = None) -> None:
        self.pub_joints.publish(joints or self.joint_state(self.t, self.q))
        self.pub_pressures.publish(pressures or self.pressure_msg())

    def tick(self, n: int = 1, joints: bool = True, pressures: bool = True) -> None:
        """Advance simulated time by n control periods, feeding inputs each period."""
        for _ in range(n):
            self.t = round(self.t + DT, 9)
            if joints:
                self.pub_joints.publish(self.joint_state(self.t, self.q))
            if pressures:
                self.pub_pressures.publish(self.pressure_msg())
            self.advance_clock(self.t)
        self.settle()

    def advance_clock(self, t: float) -> None:
        """As :meth:`SimClockDriver.advance_clock`.

        A controller that is not active gives no command, so then only the tick is waited for (by
        the time it needs).
        """
        if self.node.lifecycle_state() == 'active':
            super().advance_clock(t)
            return
        from rosgraph_msgs.msg import Clock

        from exca_funnel_control.ros.common import seconds_to_time
        self.pub_clock.publish(Clock(clock=seconds_to_time(t)))
        self.spin_for(0.01)

    def settle(self, quiet_s: float = 0.02) -> None:
        """Spin until nothing has arrived for ``quiet_s`` (the outputs of the last tick)."""
        def sizes() -> tuple[int, ...]:
            return len(self.commands), len(self.references), len(self.diagnostics), len(self.logs)
        last, since = sizes(), time.monotonic()
        while time.monotonic() - since < quiet_s:
            self.executor.spin_once(timeout_sec=0.002)
            if sizes() != last:
                last, since = sizes(), time.monotonic()

    def estop(self, pressed: bool) -> None:
        from std_msgs.msg import Bool
        n = len(self.commands)
        self.pub_estop.publish(Bool(data=pressed))
        if pressed and self.node.lifecycle_state() == 'active':
            self.spin_until(lambda: len(self.commands) > n)
        self.settle()

    # ---------------------------------------------------------------- reading
    def last_status(self) -> tuple[int, str, dict[str, str]]:
        """Return the newest control status (published at once on a change of level or message)."""
        self.settle()
        self.spin_until(lambda: bool(self.diagnostics))
        return self.diagnostics[-1]

    def fresh_status(self) -> tuple[int, str, dict[str, str]]:
        """Return a status published now (its values are current)."""
        n = len(self.diagnostics)
        self.node.publish_diagnostics()
        self.spin_until(lambda: len(self.diagnostics) > n, timeout_s=3.0)
        return self.diagnostics[-1]

    def reference_at(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        for stamp, q, qd in self.references:
            if abs(stamp - t) < 1e-6:
                return q, qd
        raise AssertionError(f'no reference published for t = {t}')
