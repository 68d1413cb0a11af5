# SPDX-License-Identifier: Apache-2.0
"""funnel_controller as a managed node, its bridge mapping and its operator safety.

In-process on simulated time (the harness in exca_funnel_control.testing), except where
a test is about threads or the system clock. What each test proves is in its name and
docstring: the lifecycle transitions (nothing commanded unconfigured or inactive, 0 V
once on deactivate, a hold on activate), the bridge mapping (other names, another
pressure order and inverted valves give the same closed loop), the e-stop's QoS and
heartbeat, the e-stop on its own thread while the main thread is busy, the loop watchdog,
the late loop, use_sim_time fixed at start, gains changed at run time keeping the learned
state, the parameter file under a namespace, and the diagnostics' names. The executable
in a process of its own (a SIGSTOP): test/system/test_controller_process.py.
"""
from __future__ import annotations

from collections.abc import Callable, Iterator
from pathlib import Path
import threading
import time
from typing import Any

import numpy as np
import pytest
import yaml

rclpy = pytest.importorskip('rclpy')

from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.lifecycle import TransitionCallbackReturn  # noqa: E402
from rclpy.node import Node  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from rclpy.qos import QoSProfile, ReliabilityPolicy  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from std_msgs.msg import Bool, Float64MultiArray  # noqa: E402

from exca_funnel_control.model.params import JOINT_NAMES  # noqa: E402
from exca_funnel_control.model.resources import config_path  # noqa: E402
from exca_funnel_control.ros.common import (  # noqa: E402
    ESTOP_QOS,
    float_array_msg,
    joint_state_msg,
    joint_trajectory_msg,
    PRESSURE_LABELS,
)
from exca_funnel_control.ros.controller_node import FunnelControllerNode  # noqa: E402
from exca_funnel_control.ros.process import GroupExecutor, SafetyThread  # noqa: E402
from exca_funnel_control.ros.reporter import Level, status_source  # noqa: E402
from exca_funnel_control.testing import (  # noqa: E402
    CommandRecorder,
    ControllerHarness,
    ControllerProbe,
    ProportionalDouble,
)
from exca_funnel_control.testing.harness import DT, Q0  # noqa: E402
from exca_plant_sim.plant import ExcavatorPlant  # noqa: E402

P0 = ExcavatorPlant().equilibrium(Q0)[6:12]      # Pa, the pressures that hold Q0


def make_double(*args: Any, **kwargs: Any) -> ProportionalDouble:
    """Give the core controller's double: u = -10 (q - q_ref) V, never a breach, F1 = 1 rad."""
    return ProportionalDouble(f1=1.0)


@pytest.fixture
def harness(ros_context: Any) -> Iterator[Callable[..., ControllerHarness]]:
    made: list[ControllerHarness] = []

    def make(overrides: dict[str, Any] | None = None, double: bool = True,
             **kwargs: Any) -> ControllerHarness:
        h = ControllerHarness(ros_context, overrides, make_double if double
                              else None, pressures=P0, **kwargs)
        made.append(h)
        return h

    yield make
    for h in made:
        h.close()


def valve_publishers(h: ControllerHarness) -> int:
    h.spin_for(0.05)
    return h.peer.count_publishers('/valve_voltages')


# ------------------------------------------------------------------ lifecycle
def test_lifecycle_commands_nothing_until_active_holds_on_activate_and_gives_0V_once_on_deactivate(
        harness: Callable[..., ControllerHarness]) -> None:
    h = harness({'autostart': False})
    assert h.node.lifecycle_state() == 'unconfigured'
    h.tick(5)                                     # inputs and /clock: nobody listens yet
    assert h.commands == [] and valve_publishers(h) == 0
    level, message, values = h.fresh_status()
    assert level == Level.WARN and message.startswith('unconfigured')
    assert values['state'] == 'UNCONFIGURED'
    assert h.transition('configure') and h.node.lifecycle_state() == 'inactive'
    h.spin_until(lambda: h.pub_joints.get_subscription_count() > 0)
    h.tick(5)
    assert h.commands == [] and valve_publishers(h) == 0        # inactive: silent
    level, message, values = h.fresh_status()
    assert (level, values['state']) == (Level.WARN, 'INACTIVE') and 'inactive' in message
    h.q = Q0 + [0.0, 0.01, 0.0]                   # where the arm is when it is armed
    assert h.transition('activate') and h.node.lifecycle_state() == 'active'
    h.tick(10)
    level, message, _ = h.last_status()
    assert (level, message) == (Level.OK, 'holding position')
    np.testing.assert_allclose(h.references[-1][1], Q0 + [0.0, 0.01, 0.0], atol=1e-12)
    assert all(not u.any() for u in h.commands)   # holds where it found the arm: 0 error
    h.q = Q0 + [0.0, 0.015, 0.0]                  # the arm sags: the hold commands
    h.tick(3)
    assert np.abs(h.commands[-1]).max() > 0.01
    n = len(h.commands)
    assert h.transition('deactivate') and h.node.lifecycle_state() == 'inactive'
    h.tick(10)
    assert len(h.commands) == n + 1 and not h.commands[-1].any()     # 0 V once
    assert valve_publishers(h) == 0
    # activate again: the hold of the position it finds now, not of the old reference
    assert h.transition('activate')
    h.tick(5)
    np.testing.assert_allclose(h.references[-1][1], Q0 + [0.0, 0.015, 0.0], atol=1e-12)
    assert h.transition('deactivate') and h.transition('cleanup')
    assert h.node.lifecycle_state() == 'unconfigured'
    h.spin_for(0.05)
    assert h.pub_joints.get_subscription_count() == 0              # inputs released
    assert h.transition('shutdown') and h.node.lifecycle_state() == 'finalized'


def test_trajectory_and_reset_are_refused_while_not_active(
        harness: Callable[..., ControllerHarness]) -> None:
    h = harness({'autostart': False})
    assert h.transition('configure')
    h.spin_until(lambda: h.pub_trajectory.get_subscription_count() > 0)
    h.tick(3)
    h.send(joint_trajectory_msg([1.0], [Q0]))
    assert any('trajectory rejected: the controller is inactive' in m for m in h.logs)
    response = h.reset()
    assert not response.success and 'not active: activate arms it' in response.message
    assert h.commands == []


def test_activate_is_refused_while_the_emergency_stop_is_pressed(
        harness: Callable[..., ControllerHarness]) -> None:
    h = harness({'autostart': False})
    assert h.transition('configure')
    h.estop(True)
    assert not h.transition('activate') and h.node.lifecycle_state() == 'inactive'
    assert any('activate refused: the emergency stop is active' in m for m in h.logs)
    assert valve_publishers(h) == 0
    h.estop(False)                                # released while inactive: nothing latched
    assert h.transition('activate')
    h.tick(5)
    assert h.last_status()[:2] == (Level.OK, 'holding position')


def test_deactivate_then_activate_rearms_a_latched_fault(
        harness: Callable[..., ControllerHarness]) -> None:
    h = harness()
    h.tick(5)
    h.tick(10, joints=False)                      # stale: latched
    level, message, _ = h.last_status()
    assert level == Level.ERROR and '/joint_states is stale' in message
    h.tick(3)
    assert h.last_status()[0] == Level.ERROR      # still latched with valid inputs
    assert h.transition('deactivate') and h.transition('activate')
    h.tick(5)
    assert h.last_status()[:2] == (Level.OK, 'holding position')


def test_stop_of_an_active_controller_gives_0V(harness: Callable[..., ControllerHarness]
                                               ) -> None:
    """The executable's exit (run_node calls stop()): the shutdown transition, 0 V last."""
    h = harness()
    h.tick(5)
    h.q = Q0 + [0.0, 0.01, 0.0]
    h.tick(2)
    assert h.commands[-1].any()
    n = len(h.commands)
    h.node.stop()
    h.settle()
    assert h.node.lifecycle_state() == 'finalized'
    assert len(h.commands) == n + 1 and not h.commands[-1].any()


def test_autostart_with_a_bad_mapping_stops_with_the_rule(ros_context: Any) -> None:
    cases = {'joints': (['a', 'a', 'b'], 'must be 3 distinct non-empty names'),
             'pressure_layout': (list(PRESSURE_LABELS[:5]) + ['boom_cap'],
                                 'must name each of boom_cap'),
             'valve_sign': ([1, 0, -1], 'each 1 or -1'),
             'valve_scale': ([1.0, 1.0], 'must be 3 values')}
    for name, (value, rule) in cases.items():
        with pytest.raises(Exception) as info:
            FunnelControllerNode(context=ros_context, parameter_overrides=[
                Parameter('autostart', value=True), Parameter(name, value=value)])
        assert f'parameter {name}' in str(info.value) and rule in str(info.value), info.value
    node = FunnelControllerNode(context=ros_context, parameter_overrides=[
        Parameter('joints', value=['a', 'a', 'b'])])     # not autostarted: configure fails
    try:
        assert node.trigger_configure() != TransitionCallbackReturn.SUCCESS
        assert node.lifecycle_state() == 'unconfigured'
        assert 'parameter joints' in (ControllerProbe(node).transition_error or '')
    finally:
        node.destroy_node()


# ------------------------------------------------------------------ bridge mapping
BRIDGE_JOINTS = ['bridge/bucket', 'bridge/boom', 'bridge/arm']   # in the bridge's order
BRIDGE_LAYOUT = ['bucket_rod', 'arm_cap', 'boom_rod', 'bucket_cap', 'boom_cap', 'arm_rod']
VALVE_SIGN = [-1, 1, -1]                          # boom and bucket wired the other way
VALVE_SCALE = [2.0, 0.5, 1.0]                     # and two valves in other units


class MappedBridge(ControllerHarness):
    """The controller on a bridge with other names, pressure order and valve polarity and scale.

    The test's plant sees the contract's values.
    """

    def joint_state(self, t: float, q: Any) -> Any:
        names = [BRIDGE_JOINTS[1], BRIDGE_JOINTS[2], BRIDGE_JOINTS[0]]   # boom, arm, bucket
        msg = joint_state_msg(t, q, names=names)
        order = [2, 0, 1]                                                # the bridge's order
        msg.name = [msg.name[i] for i in order]
        msg.position = [msg.position[i] for i in order]
        return msg

    def pressure_msg(self) -> Any:
        return float_array_msg([self.p0[PRESSURE_LABELS.index(label)] for label in
                                BRIDGE_LAYOUT], BRIDGE_LAYOUT)


def closed_loop(make: Callable[..., ControllerHarness], mapped: bool) -> tuple[Any, Any]:
    """Hold, then a 1 s arm move, with the real C1 against the core plant (no noise)."""
    plant = ExcavatorPlant()
    x = plant.equilibrium(Q0)
    boom_arm_bucket = [BRIDGE_JOINTS[1], BRIDGE_JOINTS[2], BRIDGE_JOINTS[0]]
    overrides = {'controller': 'C1'}
    if mapped:
        overrides.update(joints=boom_arm_bucket, pressure_layout=BRIDGE_LAYOUT,
                         valve_sign=VALVE_SIGN, valve_scale=VALVE_SCALE)
    h = make(overrides, double=False) if not mapped else make(overrides, double=False,
                                                              cls=MappedBridge)
    factor = np.array(VALVE_SIGN) * np.array(VALVE_SCALE) if mapped else np.ones(3)
    qs, us = [], []

    def run(n: int) -> None:
        nonlocal x
        for _ in range(n):
            h.q, h.p0 = x[0:3].copy(), x[6:12].copy()
            h.tick(1)
            u = h.commands[-1] / factor              # the bridge's values back in V
            x = plant.step(h.t, x, u, DT)
            qs.append(x[0:3].copy())
            us.append(u)

    run(20)
    names = boom_arm_bucket if mapped else list(JOINT_NAMES)
    goal = x[0:3] + [0.0, -0.05, 0.0]
    h.send(joint_trajectory_msg([0.0, 1.0], [x[0:3], goal], names=names))
    run(130)
    assert h.last_status()[0] == Level.OK, h.last_status()
    return np.array(qs), np.array(us)


def test_bridge_mapping_gives_the_same_closed_loop(ros_context: Any) -> None:
    """Other joint names (in another order), another pressure order and inverted, scaled valves.

    The same positions and commands to the last bit, and the arm got there.
    """
    made: list[ControllerHarness] = []

    def make(overrides: dict[str, Any], double: bool, cls: type = ControllerHarness
             ) -> ControllerHarness:
        h = cls(ros_context, overrides, None, pressures=P0)
        made.append(h)
        return h

    try:
        q_plain, u_plain = closed_loop(make, mapped=False)
        made.pop().close()
        q_mapped, u_mapped = closed_loop(make, mapped=True)
    finally:
        for h in made:
            h.close()
    np.testing.assert_array_equal(q_mapped, q_plain)
    np.testing.assert_array_equal(u_mapped, u_plain)
    assert np.abs(u_plain).max() > 0.2                      # it drove the valves
    assert abs(q_plain[-1, 1] - (q_plain[19, 1] - 0.05)) < 0.01   # and the arm followed


def test_stamp_source_receive_takes_arrival_times_for_a_bridge_without_stamps(
        harness: Callable[..., ControllerHarness]) -> None:
    """header.stamp zero on every sample.

    With header (the default) the second sample is a frozen repeat; with receive it runs on arrival
    times.
    """
    for source, runs in (('receive', True), ('header', False)):
        h = harness({'stamp_source': source})
        h.joint_state = lambda t, q: joint_state_msg(0.0, q)     # the bridge's zero stamp
        h.tick(20)
        level, message, values = h.last_status()
        assert (level == Level.OK) == runs, (source, message)
        assert values['stamp_source'] == source


# ------------------------------------------------------------------ operator safety
@pytest.mark.parametrize('reliability', [ReliabilityPolicy.BEST_EFFORT,
                                         ReliabilityPolicy.RELIABLE])
def test_emergency_stop_from_a_best_effort_or_reliable_publisher_stops_within_two_periods(
        harness: Callable[..., ControllerHarness], reliability: ReliabilityPolicy) -> None:
    h = harness()
    sub = next(s for s in h.node.subscriptions if s.topic_name == '/emergency_stop')
    assert sub.qos_profile.reliability == ESTOP_QOS.reliability == ReliabilityPolicy.BEST_EFFORT
    pub = h.peer.create_publisher(Bool, '/emergency_stop', QoSProfile(depth=1,
                                                                      reliability=reliability))
    h.spin_until(lambda: pub.get_subscription_count() > 0)       # it matches
    h.tick(5)
    h.q = Q0 + [0.0, 0.01, 0.0]
    h.tick(2)
    assert h.commands[-1].any()
    t_press = h.t
    pub.publish(Bool(data=True))
    for _ in range(2):                                           # two periods at most
        h.tick(1)
        if not h.commands[-1].any():
            break
    assert not h.commands[-1].any(), 'no 0 V within two periods'
    assert h.t - t_press <= 2 * DT + 1e-9
    assert 'emergency stop' in h.last_status()[1]


def test_estop_heartbeat_lost_fails_safe_and_blocks_reset_until_it_is_back(
        harness: Callable[..., ControllerHarness]) -> None:
    """estop_heartbeat_timeout 0.1 s: no message yet keeps it waiting.

    False every period lets it run; silence for more than 0.1 s is a fault (within a period of it),
    and a reset needs the heartbeat back.
    """
    h = harness({'estop_heartbeat_timeout': 0.1})
    h.tick(5)
    level, message, _ = h.last_status()
    assert level == Level.WARN and 'no /emergency_stop heartbeat received yet' in message
    beat = h.pub_estop

    def tick_beating(n: int) -> None:
        for _ in range(n):
            beat.publish(Bool(data=False))
            h.tick(1)

    tick_beating(5)
    assert h.last_status()[:2] == (Level.OK, 'holding position')
    h.q = Q0 + [0.0, 0.01, 0.0]
    tick_beating(2)
    t_last = h.t
    zero = None
    for _ in range(15):
        h.tick(1)
        if not h.commands[-1].any():
            zero = h.t
            break
    # the last beat arrived while /clock read t_last - DT: lost after 0.1 s of node time
    assert zero is not None and 0.1 - 1e-9 <= zero - (t_last - DT) <= 0.1 + DT + 1e-9, zero
    level, message, _ = h.last_status()
    assert level == Level.ERROR and '/emergency_stop heartbeat lost' in message
    response = h.reset()
    assert not response.success and 'heartbeat lost' in response.message
    tick_beating(2)
    assert h.reset().success
    tick_beating(3)
    assert h.last_status()[0] == Level.OK


@pytest.mark.serial          # asserts wall-clock latencies (pytest.ini)
def test_emergency_stop_acts_within_two_periods_while_the_main_thread_is_busy(
        ros_context: Any) -> None:
    """The e-stop's own thread (SafetyThread, as run_node runs it).

    While a callback of the main thread works for 0.8 s (a stand-in for a huge trajectory being
    converted and checked), each e-stop press is answered with 0 V within two periods (20 ms).
    Simulated time, held still: the loop watchdog only reports, so every 0 V is the e-stop's. Five
    presses; the median and the worst latency are asserted.
    """
    node = FunnelControllerNode(
        context=ros_context, controller_factory=make_double,
        parameter_overrides=[Parameter('use_sim_time', value=True),
                             Parameter('autostart', value=True)])
    busy = threading.Event()

    def slow_callback(msg: Any) -> None:
        busy.set()
        end = time.monotonic() + 0.8
        x = 0
        while time.monotonic() < end:              # Python work, as a conversion is
            x += 1
        busy.clear()

    node.create_subscription(Bool, '/busy_work', slow_callback, 10)
    main = GroupExecutor(context=ros_context, exclude=[node.safety_callback_group])
    main.add_node(node)
    safety = SafetyThread(node, node.safety_callback_group).start()
    spinning = True

    def spin_main() -> None:
        while spinning:
            main.spin_once(timeout_sec=0.01)

    main_thread = threading.Thread(target=spin_main, daemon=True)
    main_thread.start()
    rec = CommandRecorder(ros_context)
    latencies: list[float] = []
    try:
        trigger = rec.node.create_publisher(Bool, '/busy_work', 10)
        deadline = time.monotonic() + 10.0
        while not (trigger.get_subscription_count() and rec.pub_estop.get_subscription_count()
                   and rec.node.count_publishers('/valve_voltages')):
            assert time.monotonic() < deadline
            time.sleep(0.01)
        time.sleep(0.2)
        trigger.publish(Bool(data=True))
        assert busy.wait(5.0)
        for _ in range(5):
            n = len(rec.commands)
            t0 = time.monotonic()
            rec.pub_estop.publish(Bool(data=True))
            while len(rec.commands) == n and time.monotonic() < t0 + 1.0:
                time.sleep(0.0005)
            assert len(rec.commands) > n, 'no 0 V within 1 s'
            assert busy.is_set(), 'the busy callback ended before the e-stop was answered'
            latencies.append(rec.commands[n][0] - t0)
            assert not rec.commands[n][1].any()
            time.sleep(0.05)
    finally:
        spinning = False
        main_thread.join(3.0)
        rec.close()
        safety.stop()
        main.shutdown()
        node.destroy_node()
    shown = [f'{v * 1e3:.1f}' for v in latencies]
    print(f'e-stop latency while the main thread is busy: {shown} ms')
    assert float(np.median(latencies)) < 2 * DT, latencies
    assert max(latencies) < 0.1, latencies            # a VM stall at most


@pytest.mark.serial          # asserts wall-clock latencies (pytest.ini)
def test_loop_watchdog_and_late_loop_on_the_system_clock(ros_context: Any) -> None:
    """System clock, real time: a callback that blocks the loop for 1.2 s.

    The watchdog thread says ERROR (no tick for two periods) and fails safe at stale_timeout (0.5 s
    here: above the 0.16-0.3 s gaps seen on this shared 2-core VM under load; 0 V from its own
    thread) while the loop is blocked; when the loop comes back it commands nothing but 0 V (no
    catch-up command) and the fault is latched.
    """
    node = FunnelControllerNode(
        context=ros_context, controller_factory=make_double,
        parameter_overrides=[Parameter('autostart', value=True),
                             Parameter('stale_timeout', value=0.5)])
    blocked_at: list[float] = []

    def blocking(msg: Any) -> None:
        blocked_at.append(time.monotonic())
        time.sleep(1.2)

    node.create_subscription(Bool, '/busy_work', blocking, 10)
    main = GroupExecutor(context=ros_context, exclude=[node.safety_callback_group])
    main.add_node(node)
    safety = SafetyThread(node, node.safety_callback_group).start()
    spinning = True
    rec = CommandRecorder(ros_context)
    statuses: list[tuple[float, int, str]] = []
    rec.node.create_subscription(DiagnosticArray, '/diagnostics', lambda m: statuses.extend(
        (time.monotonic(), s.level[0], s.message) for s in m.status
        if status_source(s.name) == ('funnel_controller', 'control')), 100)
    pub_joints = rec.node.create_publisher(JointState, '/joint_states', 10)
    pub_pressures = rec.node.create_publisher(Float64MultiArray, '/cylinder_pressures', 10)

    def spin_main() -> None:
        while spinning:
            main.spin_once(timeout_sec=0.01)

    main_thread = threading.Thread(target=spin_main, daemon=True)
    main_thread.start()
    try:
        trigger = rec.node.create_publisher(Bool, '/busy_work', 10)
        deadline = time.monotonic() + 10.0

        def feed(seconds: float, q: Any = Q0) -> None:
            end = time.monotonic() + seconds
            while time.monotonic() < end:
                stamp = node.get_clock().now().nanoseconds * 1e-9
                pub_joints.publish(joint_state_msg(stamp, q))
                pub_pressures.publish(float_array_msg(P0, PRESSURE_LABELS))
                time.sleep(0.005)

        while not (trigger.get_subscription_count() and pub_joints.get_subscription_count()):
            assert time.monotonic() < deadline
            time.sleep(0.01)
        feed(0.5)
        assert any(level == 0 for _, level, _ in statuses), statuses
        feed(0.2, Q0 + 0.003)                                # the hold now commands
        fault = node.flat_diagnostic_values()['fault']
        assert fault == '', f'faulted before the block (a VM stall?): {fault}'
        assert rec.commands[-1][1].any()
        trigger.publish(Bool(data=True))
        feed(1.4, Q0 + 0.003)
        assert blocked_at
        t_block = blocked_at[0] + 0.005                      # a tick's command in flight
        after = [(t, u) for t, u in rec.commands if t > t_block]
        errors = [(t - t_block, m) for t, level, m in statuses if t > t_block and level == 2]
        assert any('control loop not running' in m for _, m in errors), errors
        assert any('control loop stalled' in m for _, m in errors), errors
        stalled = next(t for t, m in errors if 'control loop stalled' in m)
        assert stalled < 1.2, errors                         # during the block, not after
        zeros = [t for t, u in after if not u.any()]
        assert zeros and zeros[0] - t_block < 1.2            # 0 V from the watchdog thread
        assert all(not u.any() for _, u in after), [(round(t - t_block, 4), u)
                                                    for t, u in after[:6]]
        assert 'stalled' in node.flat_diagnostic_values()['fault']
    finally:
        spinning = False
        main_thread.join(3.0)
        rec.close()
        safety.stop()
        main.shutdown()
        node.destroy_node()


def test_a_tick_late_by_more_than_stale_timeout_fails_safe_before_commanding(
        harness: Callable[..., ControllerHarness]) -> None:
    """A stall (the process stopped for 0.3 s).

    The first tick after it is 0.3 s late on the node's clock. It fails safe and says so, with no
    catch-up command.
    """
    h = harness()
    h.tick(5)
    h.q = Q0 + [0.0, 0.01, 0.0]
    h.tick(2)
    assert h.commands[-1].any()
    n = len(h.commands)
    h.t = round(h.t + 0.3, 9)                      # the stall: the node's clock moved on
    h.tick(1, joints=False, pressures=False)       # the first tick after it
    assert len(h.commands) == n + 1 and not h.commands[-1].any()
    level, message, values = h.last_status()
    assert level == Level.ERROR and 'control loop late: 310 ms since the last tick' in message
    assert values['late_ticks'] == '1'


def test_no_clock_under_sim_time_is_an_error_not_ok(harness: Callable[..., ControllerHarness]
                                                    ) -> None:
    """use_sim_time and /clock stops.

    After SIM_CLOCK_SILENCE_S of wall time the control and timing statuses say ERROR (never OK
    while the loop is silent); /clock again: OK.
    """
    from exca_funnel_control.safety.loop_watchdog import SIM_CLOCK_SILENCE_S
    h = harness()
    h.tick(5)
    assert h.last_status()[:2] == (Level.OK, 'holding position')
    h.spin_for(SIM_CLOCK_SILENCE_S + 0.3)
    level, message, _ = h.last_status()
    assert level == Level.ERROR and 'control loop not running' in message
    h.tick(2)
    assert h.last_status()[:2] == (Level.OK, 'holding position')


def test_use_sim_time_is_refused_at_run_time(harness: Callable[..., ControllerHarness]) -> None:
    h = harness()
    result = h.node.set_parameters([Parameter('use_sim_time', value=False)])[0]
    assert not result.successful and 'fixed at start' in result.reason
    assert h.node.get_parameter('use_sim_time').value is True
    h.tick(3)
    assert h.last_status()[0] == Level.OK


# ------------------------------------------------------------------ gains at run time
def test_gains_changed_at_run_time_keep_the_learned_state_c1(
        harness: Callable[..., ControllerHarness]) -> None:
    """C1: a new k1 keeps the network weights and the observer.

    A new NN input range resets the weights and the log says so.
    """
    h = harness({'controller': 'C1'}, double=False)
    h.tick(5)
    h.q = Q0 + [0.004, -0.004, 0.004]
    h.tick(30)
    before = h.probe.controller
    weights = before.nn.W.copy()
    observer_q = list(before.observer._q)
    assert np.abs(weights).max() > 0.0               # it learned something
    assert h.node.set_parameters([Parameter('gains.k1', value=[0.5, 0.5, 0.4])])[0].successful
    h.tick(1)
    after = h.probe.controller
    assert after is not before and after.gains.k1 == (0.5, 0.5, 0.4)
    # said in the log and on /diagnostics (the log is asserted by the test's /rosout only
    # when rcl's process-wide rosout publisher for this name is still there)
    assert h.fresh_status()[2]['last_gains_change'] == 'learned state kept'
    # the one step since moved them a little: compare with the step's own learning
    assert np.abs(after.nn.W - weights).max() < 0.1 * np.abs(weights).max()
    np.testing.assert_allclose(after.observer._q, observer_q, atol=1e-3)
    assert h.node.set_parameters([Parameter('gains.nn_speed_range',
                                            value=[0.6, 1.0, 1.0])])[0].successful
    h.tick(1)
    assert h.fresh_status()[2]['last_gains_change'].startswith(
        'learned state kept except: the network weights')
    assert not h.probe.controller.nn.W.any() or np.abs(h.probe.controller.nn.W).max() < \
        0.1 * np.abs(weights).max()                   # reset (one step of learning since)
    assert h.last_status()[0] == Level.OK


def test_gains_changed_at_run_time_keep_the_learned_state_pid(
        harness: Callable[..., ControllerHarness]) -> None:
    """PID: a new kp keeps the integral, a new ki rescales it.

    So that the integral term ki * integral does not jump (control_toolbox's PID integrates ki e).
    """
    p = harness({'controller': 'PID'}, double=False)
    p.tick(5)
    p.q = Q0 + [0.003, -0.003, 0.003]
    p.tick(20)
    integral = list(p.probe.controller._integral)
    assert min(abs(v) for v in integral) > 0.0
    ki = p.probe.controller.gains.ki
    assert p.node.set_parameters([Parameter('gains.kp', value=[12.0, 20.0, 25.0])])[0].successful
    p.tick(1)
    kept = p.probe.controller._integral
    assert p.probe.controller.gains.kp == (12.0, 20.0, 25.0)
    np.testing.assert_allclose(kept, integral, atol=3 * DT * 0.01)   # one more step of e dt
    term = [k * v for k, v in zip(ki, kept)]
    assert p.node.set_parameters([Parameter('gains.ki', value=[30.0, 60.0, 120.0])])[0].successful
    p.probe.apply_pending_gains(p.t)           # the pending gains, without another step
    new = p.probe.controller
    np.testing.assert_allclose([k * v for k, v in zip(new.gains.ki, new._integral)], term,
                               rtol=1e-12)


# ------------------------------------------------------------------ files and names
def test_parameter_file_applies_under_a_namespace(tmp_path: Path) -> None:
    """config/funnel_controller.yaml is keyed /**/funnel_controller.

    A copy with one value changed, loaded with --params-file, reaches a controller under
    /excavator_1.
    """
    shipped = yaml.safe_load(config_path('funnel_controller.yaml').read_text())
    assert list(shipped) == ['/**/funnel_controller']
    shipped['/**/funnel_controller']['ros__parameters']['rate_hz'] = 50.0
    path = tmp_path / 'funnel_controller.yaml'
    path.write_text(yaml.safe_dump(shipped))
    context = rclpy.Context()
    rclpy.init(context=context, args=['--ros-args', '--params-file', str(path)])
    try:
        node = FunnelControllerNode(context=context, namespace='excavator_1')
        try:
            assert node.get_fully_qualified_name() == '/excavator_1/funnel_controller'
            assert node.get_parameter('rate_hz').value == 50.0
        finally:
            node.destroy_node()
    finally:
        rclpy.try_shutdown(context=context)


def test_diagnostics_are_named_by_node_and_task_with_the_hardware_id(ros_context: Any) -> None:
    node = FunnelControllerNode(context=ros_context, namespace='excavator_1',
                                parameter_overrides=[Parameter('hardware_id', value='rig_7')])
    peer = Node('diag_peer', context=ros_context)
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(node)
    executor.add_node(peer)
    seen: dict[str, tuple[int, str]] = {}
    peer.create_subscription(DiagnosticArray, '/diagnostics', lambda m: seen.update(
        {s.name: (s.level[0], s.hardware_id) for s in m.status}), 10)
    try:
        deadline = time.monotonic() + 5.0
        while len(seen) < 3:
            assert time.monotonic() < deadline, seen
            node.publish_diagnostics()
            executor.spin_once(timeout_sec=0.05)
        assert seen == {f'/excavator_1/funnel_controller: {task}': (int(Level.WARN), 'rig_7')
                        for task in ('inputs', 'control', 'timing')}
        assert status_source('/excavator_1/funnel_controller: timing') == (
            'funnel_controller', 'timing')
    finally:
        executor.shutdown()
        peer.destroy_node()
        node.destroy_node()


def test_the_executables_node_freezes_its_heap_at_configure_and_thaws_it_at_cleanup(
        ros_context: Any) -> None:
    """freeze_gc (main's): after configure no object alive then is scanned by a collection."""
    import gc
    assert gc.get_freeze_count() == 0
    node = FunnelControllerNode(context=ros_context, freeze_gc=True)
    try:
        assert gc.get_freeze_count() == 0                  # unconfigured: nothing frozen
        assert node.trigger_configure() == TransitionCallbackReturn.SUCCESS
        frozen = gc.get_freeze_count()
        assert frozen > 10_000                             # the configured process's heap
        # a collection leaves it frozen (a frozen object that dies leaves the count)
        gc.collect()
        assert gc.get_freeze_count() > 0.99 * frozen
        assert node.trigger_cleanup() == TransitionCallbackReturn.SUCCESS
        assert gc.get_freeze_count() == 0
    finally:
        gc.unfreeze()
        node.destroy_node()
    plain = FunnelControllerNode(context=ros_context)     # in-process nodes do not freeze
    try:
        assert plain.trigger_configure() == TransitionCallbackReturn.SUCCESS
        assert gc.get_freeze_count() == 0
    finally:
        plain.destroy_node()
