# SPDX-License-Identifier: Apache-2.0
"""The fault matrix over ROS, for the controller node.

For each fault: its detection, 0 V in time, the ERROR that names it, no automatic recovery
(plant_sim's injection of the faults: test_plant_fault_injection.py).

``funnel_controller`` runs in a private context on simulated time that the test publishes
on /clock (as in test_controller_node.py), so ages and deadlines are exact. Its inputs come
from the test's own sensor source passed through the same
:class:`exca_plant_sim.faults.FaultInjector` that plant_sim runs: the node sees exactly
the messages a faulty plant would send. The controller is a double (a constant command,
or a proportional law for the stuck valve, with a toy valve-to-speed plant), so the tests
judge the fail-safe, not a control law. The deadline of each case is computed from the
messages the test delivered (when did the rule's condition become true) and the node must
publish 0 V at most two control periods later.
"""
from __future__ import annotations

from collections.abc import Callable, Iterator
import time
from typing import Any

from node_harness import SimClockDriver
import numpy as np
import pytest

rclpy = pytest.importorskip('rclpy')

from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from rcl_interfaces.msg import Log  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.node import Node  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from rclpy.qos import QoSProfile, ReliabilityPolicy  # noqa: E402
from rosgraph_msgs.msg import Clock  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from std_msgs.msg import Float64MultiArray  # noqa: E402
from std_srvs.srv import Trigger  # noqa: E402
from trajectory_msgs.msg import JointTrajectory  # noqa: E402

from exca_funnel_control.model.types import ControlOutput, Reference  # noqa: E402
from exca_funnel_control.ros.common import (  # noqa: E402
    float_array_msg,
    joint_state_msg,
    joint_trajectory_msg,
    PRESSURE_LABELS,
)
from exca_funnel_control.ros.controller_node import FunnelControllerNode  # noqa: E402
from exca_funnel_control.ros.reporter import Level, status_source  # noqa: E402
from exca_funnel_control.safety.monitor import DIRECTION  # noqa: E402
from exca_plant_sim.faults import FaultInjector, FaultSchedule  # noqa: E402
from exca_plant_sim.plant import ExcavatorPlant  # noqa: E402
from exca_plant_sim.plant_node import DEFAULT_Q0  # noqa: E402
from exca_plant_sim.sensors import Measurement  # noqa: E402

Q0 = np.array(DEFAULT_Q0)                        # rad
P0 = ExcavatorPlant().equilibrium(Q0)[6:12]      # Pa
T_START = 100.0                                  # s, simulated time of the first tick
DT = 0.01                                        # s, control period (100 Hz)
STALE_S = 0.05                                   # s, stale_timeout (default)
T_FAULT = 100.10                                 # s, every fault starts here
RECORD_QOS = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
U_CONST = np.array([1.0, -1.0, 0.5])             # V, the constant double's command


class ConstantDouble:
    """Commands U_CONST whatever it measures (so 0 V is the node's, not the law's)."""

    name = 'constant'

    def __init__(self) -> None:
        self.resets = 0

    def reset(self) -> None:
        self.resets += 1

    def restart_funnel(self, t: float) -> None:
        pass

    def step(self, t: float, dt: float, m: Any, ref: Reference) -> ControlOutput:
        return ControlOutput(u=U_CONST.copy(), signals={'e1': m.q - ref.q})


class DirectionalP(ConstantDouble):
    """u = -kp d (q - q_ref), d the joints' direction for +V."""

    def step(self, t: float, dt: float, m: Any, ref: Reference) -> ControlOutput:
        e1 = m.q - ref.q
        return ControlOutput(u=np.clip(-20.0 * np.asarray(DIRECTION) * e1, -10.0, 10.0),
                             signals={'e1': e1})


class Bench(SimClockDriver):
    """The node under test, fed by a faulty sensor source, on simulated time.

    Every tick: the plant side (toy integrator if ``valve_gain`` is given: q' = d g x_v,
    x_v the command after the injector's valve faults) moves, a sample goes through the
    injector, what arrives is published, then /clock advances and the node ticks.
    """

    def __init__(self, context: Any, faults: list[dict[str, Any]],
                 overrides: dict[str, Any] | None = None, double: Any = None,
                 q_start: Any = Q0, valve_gain: float | None = None) -> None:
        self.double = double or ConstantDouble()
        params = {'use_sim_time': True, 'autostart': True, **(overrides or {})}
        self.node = FunnelControllerNode(
            context=context, parameter_overrides=[Parameter(k, value=v)
                                                  for k, v in params.items()],
            controller_factory=lambda *a, **k: self.double)
        self.peer = Node('fault_bench', context=context)
        self.executor = SingleThreadedExecutor(context=context)
        self.executor.add_node(self.node)
        self.executor.add_node(self.peer)
        x_initial = np.zeros(15)
        x_initial[0:3] = Q0
        self.inj = FaultInjector(FaultSchedule.from_dict({'faults': faults}),
                                 np.random.default_rng(5), x_initial=x_initial)
        self.x = x_initial.copy()
        self.x[0:3] = q_start
        self.valve_gain = valve_gain
        self.noise = np.random.default_rng(2)
        self.t = T_START - DT
        self.commands: list[tuple[float, np.ndarray]] = []    # (sim time, V)
        self.delivered: list[tuple[float, float | None, bool]] = []  # (t, stamp, pressures)
        self.status: list[tuple[int, str]] = []
        self.logs: list[str] = []
        p = self.peer
        self.pub_clock = p.create_publisher(Clock, '/clock', 10)
        self.pub_joints = p.create_publisher(JointState, '/joint_states', 10)
        self.pub_pressures = p.create_publisher(Float64MultiArray, '/cylinder_pressures', 10)
        self.pub_trajectory = p.create_publisher(JointTrajectory,
                                                 '/funnel_controller/joint_trajectory', 10)
        p.create_subscription(Float64MultiArray, '/valve_voltages',
                              lambda m: self.commands.append((self.t, np.array(m.data))),
                              RECORD_QOS)
        p.create_subscription(DiagnosticArray, '/diagnostics', self._on_status, RECORD_QOS)
        p.create_subscription(Log, '/rosout', lambda m: self.logs.append(m.msg), RECORD_QOS)
        self.reset_client = p.create_client(Trigger, '/funnel_controller/reset')
        self.spin_until(lambda: all(pub.get_subscription_count() > 0 for pub in (
            self.pub_clock, self.pub_joints, self.pub_pressures, self.pub_trajectory))
            and self.reset_client.service_is_ready()
            and p.count_publishers('/valve_voltages') > 0)

    def _on_status(self, msg: DiagnosticArray) -> None:
        self.status += [(s.level[0], s.message) for s in msg.status
                        if status_source(s.name) == ('funnel_controller', 'control')]

    def tick(self, n: int = 1) -> None:
        for _ in range(n):
            self.t = t = round(self.t + DT, 9)
            self.x = self.inj.state(t, self.x)
            if self.valve_gain is not None:
                u = self.commands[-1][1] if self.commands else np.zeros(3)
                self.x[12:15] = self.inj.command(t, u, self.x)
                self.x[0:3] += np.asarray(DIRECTION) * self.valve_gain * self.x[12:15] * DT
            m = Measurement(t=t, q=self.x[0:3].copy(), strokes=np.zeros(3),
                            pressures=P0 + self.noise.normal(0.0, 2e4, 6))
            for d in self.inj.sensor(t, m):
                if d.q is not None:
                    self.pub_joints.publish(joint_state_msg(d.stamp, d.q))
                if d.pressures is not None:
                    self.pub_pressures.publish(float_array_msg(d.pressures, PRESSURE_LABELS))
                self.delivered.append((t, d.stamp if d.q is not None else None,
                                       d.pressures is not None))
            self.advance_clock(t)
        self.settle()

    def settle(self, quiet_s: float = 0.02) -> None:
        last, since = (len(self.commands), len(self.status)), time.monotonic()
        while time.monotonic() - since < quiet_s:
            self.executor.spin_once(timeout_sec=0.002)
            if (len(self.commands), len(self.status)) != last:
                last, since = (len(self.commands), len(self.status)), time.monotonic()

    def tick_until(self, t_end: float) -> None:
        self.tick(max(0, int(round((t_end - self.t) / DT))))

    def last_status(self) -> tuple[int, str]:
        self.settle()
        return self.status[-1]

    # ---------------------------------------------------------------- when rules fire
    # A message published before tick t is received while the node's clock still reads
    # t - DT (it gets /clock t afterwards), hence the "- DT" of the receive times.
    def t_stale(self, joints: bool = True) -> float:
        """First tick at which the newest message of the stream is older than stale_timeout."""
        got = [t for t, stamp, p in self.delivered if (stamp is not None if joints else p)]
        return self._first_tick(lambda t: t - (max(s for s in got if s <= t) - DT) > STALE_S)

    def t_frozen(self) -> float:
        """First tick at which the joint stamp has not changed for longer than stale_timeout."""
        changes: list[float] = []
        last = None
        for t, stamp, _ in self.delivered:
            if stamp is not None and stamp != last:
                changes.append(t)
                last = stamp
        return self._first_tick(lambda t: t - (max(c for c in changes if c <= t) - DT) > STALE_S)

    def t_late(self) -> float:
        """First tick at which the newest joint sample (by stamp) is older than stale_timeout."""
        return self._first_tick(lambda t: t - max(s for a, s, _ in self.delivered
                                                  if s is not None and a <= t) > STALE_S)

    def _first_tick(self, condition: Callable[[float], bool]) -> float:
        ticks = sorted({t for t, _ in self.commands if t >= T_FAULT - 1e-9})
        return next(t for t in ticks if condition(t))

    def t_command_at_least(self, volts: float) -> float:
        return next(t for t, u in self.commands if np.abs(u).max() >= volts)


@pytest.fixture
def bench(ros_context: Any) -> Iterator[Callable[..., Bench]]:
    made: list[Bench] = []

    def make(*args: Any, **kwargs: Any) -> Bench:
        made.append(Bench(ros_context, *args, **kwargs))
        return made[-1]

    yield make
    for b in made:
        b.close()


def at(t: float) -> Callable[[Bench], float]:
    return lambda b: t


#: name: (faults from T_FAULT, node overrides, reason in the ERROR, when the rule fires,
#:        end of the fault (s after T_FAULT), reset refused while it lasts, bench kwargs)
MATRIX: dict[str, tuple[Any, ...]] = {
    'freeze joint_states': (
        [{'kind': 'freeze', 'duration_s': 0.3}], {},
        '/joint_states is frozen: messages come but header.stamp has not changed',
        Bench.t_frozen, 0.3, True, {}),
    'freeze cylinder_pressures': (
        [{'kind': 'freeze', 'duration_s': 0.3, 'channel': 'cylinder_pressures'}],
        {'monitor.pressure_freeze_timeout_s': 0.05},
        '/cylinder_pressures is frozen: messages come but none of the 6 values has changed',
        lambda b: T_FAULT - DT + STALE_S, 0.3, True, {}),
    'dropout': (
        [{'kind': 'dropout', 'duration_s': 0.3}], {}, '/joint_states is stale',
        Bench.t_stale, 0.3, True, {}),
    'nan burst joint': (
        [{'kind': 'nan', 'duration_s': 0.05, 'target': 'arm'}], {},
        'invalid /joint_states: position of arm_joint is nan', at(T_FAULT), 0.05, True, {}),
    'nan burst pressure': (
        [{'kind': 'nan', 'duration_s': 0.05, 'channel': 'cylinder_pressures',
          'target': 'arm_rod'}], {},
        'invalid /cylinder_pressures: pressure of arm_rod is nan', at(T_FAULT), 0.05, True, {}),
    'noise burst': (
        [{'kind': 'noise', 'duration_s': 0.2, 'target': 'boom', 'sigma': 0.1}], {},
        'implausible jump: boom_joint moved', None, 0.2, False, {}),
    'latency step': (
        [{'kind': 'latency', 'duration_s': 0.3, 'latency_s': 0.08, 'jitter_s': 0.02}], {},
        '/joint_states is stale', Bench.t_stale, 0.4, True, {}),
    'latency creeping': (
        [{'kind': 'latency', 'duration_s': 0.5, 'latency_s': 0.03},
         {'kind': 'latency', 'start_s': T_FAULT + 0.2, 'duration_s': 0.3, 'latency_s': 0.03,
          'jitter_s': 0.005}], {},
        '/joint_states is late: its newest sample (header.stamp) is', Bench.t_late, 0.6, True,
        {}),
    # the sender's clock 80 ms ahead of the node's, then 80 ms behind: judged on arrival of
    # the first sample stamped so (monitor.JointStateCheck.check)
    'clock ahead': (
        [{'kind': 'clock_offset', 'duration_s': 0.3, 'offset_s': 0.08}], {},
        'invalid /joint_states: implausible stamp: header.stamp', at(T_FAULT), 0.3, True, {}),
    'clock behind': (
        [{'kind': 'clock_offset', 'duration_s': 0.3, 'offset_s': -0.08}], {},
        'invalid /joint_states: implausible stamp: header.stamp', at(T_FAULT), 0.3, True, {}),
    'pressure offset': (
        [{'kind': 'pressure_offset', 'pressure': 'boom_rod', 'offset_Pa': -3e6,
          'duration_s': 0.2}], {},
        'invalid /cylinder_pressures: implausible pressure: boom_rod', at(T_FAULT), 0.2, True,
        {}),
    'plant restart': (
        [{'kind': 'restart'}], {}, 'invalid /joint_states: implausible jump', at(T_FAULT), 0.0,
        False, {'q_start': Q0 + np.array([0.15, 0.2, 0.3])}),
    'stuck valve': (
        [{'kind': 'stuck_valve', 'valve': 'arm'}], {},
        'arm valve not responding (stuck valve?)',
        lambda b: b.t_command_at_least(3.0) + 0.25, 0.6, False,
        {'double': DirectionalP(), 'valve_gain': 0.2}),
}


@pytest.mark.parametrize('name', list(MATRIX))
def test_fault_zero_volts_in_time_error_names_it_and_no_automatic_recovery(
        bench: Callable[..., Bench], name: str) -> None:
    faults, overrides, reason, t_rule_of, length, refuse, kwargs = MATRIX[name]
    faults = [{'start_s': T_FAULT, **f} for f in faults]
    b = bench(faults, overrides, **kwargs)
    b.tick_until(T_FAULT - DT)
    level, message = b.last_status()
    assert level == Level.OK, message
    if name == 'stuck valve':                       # the arm is to move 0.2 rad in 0.5 s
        b.send(joint_trajectory_msg([0.5], [Q0 + [0.0, 0.2, 0.0]]))
    else:
        assert np.abs(b.commands[-1][1]).max() > 0.0
    t_end = T_FAULT + length
    if refuse:                                       # during the fault: reset is refused
        b.tick_until(T_FAULT + 0.5 * length)
        response = b.reset()
        assert not response.success and 'cannot reset' in response.message
    b.tick_until(t_end + 0.2)                        # the fault is over, inputs valid
    zeros = [t for t, u in b.commands if t >= T_FAULT - 1e-9 and not u.any()]
    assert zeros, f'{name}: never 0 V'
    t_zero = zeros[0]
    if t_rule_of is None:                            # random (noise): at a sample that jumps
        assert T_FAULT <= t_zero <= T_FAULT + 5 * DT, t_zero
    else:
        t_rule = t_rule_of(b)
        assert t_rule - DT - 1e-9 <= t_zero <= t_rule + 2 * DT + 1e-9, (t_zero, t_rule)
    # latched: 0 V on every tick since, although the inputs are valid again
    assert all(not u.any() for t, u in b.commands if t >= t_zero)
    level, message = b.last_status()
    assert level == Level.ERROR and message.startswith('fault (0 V): ') and reason in message, \
        message
    assert sum('fail-safe' in m for m in b.logs) == 1            # logged once
    # recovery only by the rule: ~/reset once the inputs are valid; since 0.2 a new
    # trajectory does not re-arm
    resets = b.double.resets
    if name in ('dropout', 'plant restart', 'pressure offset'):
        n = len(b.logs)
        b.send(joint_trajectory_msg([1.0], [b.x[0:3]]))
        assert any('rejected: a fault is latched' in m for m in b.logs[n:])
        b.tick(2)
        assert not b.commands[-1][1].any()
    assert b.reset().success
    b.tick(3)
    assert b.last_status()[0] == Level.OK and b.double.resets == resets + 1
    if name != 'stuck valve':                        # (the P double holds: 0 V is its own)
        assert np.abs(b.commands[-1][1]).max() > 0.0


def test_without_faults_nothing_fires_noise_and_a_moving_arm(bench: Callable[..., Bench]
                                                             ) -> None:
    """No false alarm from the new rules: pressure noise, a move with 3+ V commands."""
    b = bench([], {'monitor.pressure_freeze_timeout_s': 0.05}, double=DirectionalP(),
              valve_gain=0.2)
    b.tick(5)
    b.send(joint_trajectory_msg([0.4], [Q0 + [0.0, 0.3, 0.0]]))
    b.tick(100)
    assert max(np.abs(u).max() for _, u in b.commands) >= 3.0
    first_ok = next(k for k, (level, _) in enumerate(b.status) if level == Level.OK)
    assert all(level == Level.OK for level, _ in b.status[first_ok:]), b.status
    np.testing.assert_allclose(b.x[1], Q0[1] + 0.3, atol=0.03)   # the toy arm got there


def test_monitor_parameters_are_declared_read_only_with_their_rules(
        bench: Callable[..., Bench], ros_context: Any) -> None:
    node = bench([]).node
    d = node.describe_parameter('monitor.valve_watchdog_V')
    assert d.read_only and '[V]' in d.description
    assert d.additional_constraints == 'finite and in [0, 100] V'
    assert tuple(node.get_parameter('monitor.max_joint_speed_rad_s').value) == (5.0, 10.0, 25.0)
    with pytest.raises(Exception, match='monitor.pressure_min_Pa'):
        FunnelControllerNode(context=ros_context, parameter_overrides=[
            Parameter('monitor.pressure_min_Pa', value=3e7)])
