# SPDX-License-Identifier: Apache-2.0
"""The plant_sim node: what it publishes, its command watchdog, its parameters.

The node paces itself on the wall clock, so these tests read its output over short wall
intervals and judge rates and times loosely (the VM may stall for 100 ms); the exact
numbers come from the simulated time stamped on every message.
"""
from __future__ import annotations

from collections.abc import Callable, Iterator
import gc
import math
import time
from typing import Any

import numpy as np
import pytest
import yaml

rclpy = pytest.importorskip('rclpy')

from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from rclpy.exceptions import InvalidHandle, ParameterUninitializedException  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.node import Node  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from rclpy.qos import QoSProfile, ReliabilityPolicy  # noqa: E402
from rosgraph_msgs.msg import Clock  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from std_msgs.msg import Float64MultiArray  # noqa: E402

from exca_funnel_control.model.params import JOINT_NAMES, PlantDeviation  # noqa: E402
from exca_funnel_control.model.resources import config_path  # noqa: E402
from exca_funnel_control.ros.common import float_array_msg, time_to_seconds  # noqa: E402
from exca_funnel_control.ros.reporter import Level  # noqa: E402
from exca_plant_sim.plant_node import DEFAULT_Q0, PlantSimNode  # noqa: E402

# plant_sim in real time (1-2x) against a peer in this process: run apart from the other
# tests, one at a time (pytest.ini, "serial")
pytestmark = pytest.mark.serial

RECORD_QOS = QoSProfile(depth=2000, reliability=ReliabilityPolicy.RELIABLE)


class Peer:
    """A node beside the plant: sends valve commands, records the plant's topics."""

    def __init__(self, context: Any, overrides: dict[str, Any] | None = None,
                 record_sensors: bool = True) -> None:
        self.node = PlantSimNode(context=context, parameter_overrides=[
            Parameter(k, value=v) for k, v in (overrides or {}).items()])
        self.peer = Node('test_peer', context=context)
        self.executor = SingleThreadedExecutor(context=context)
        self.executor.add_node(self.node)
        self.executor.add_node(self.peer)
        self.joints: list[JointState] = []
        self.pressures: list[np.ndarray] = []
        self.true: list[JointState] = []
        self.clock: list[float] = []
        self.status: list[tuple[int, str, dict[str, str]]] = []
        p = self.peer
        if record_sensors:
            p.create_subscription(JointState, '/joint_states', self.joints.append, RECORD_QOS)
            p.create_subscription(Float64MultiArray, '/cylinder_pressures',
                                  lambda m: self.pressures.append(np.array(m.data)), RECORD_QOS)
        p.create_subscription(JointState, '/plant_sim/true_joint_states', self.true.append,
                              RECORD_QOS)
        p.create_subscription(Clock, '/clock',
                              lambda m: self.clock.append(time_to_seconds(m.clock)), RECORD_QOS)
        p.create_subscription(DiagnosticArray, '/diagnostics', self._on_diagnostics, RECORD_QOS)
        self.pub_command = p.create_publisher(Float64MultiArray, '/valve_voltages', 10)
        self.spin_until(lambda: self.pub_command.get_subscription_count() > 0 and bool(self.true))

    def _on_diagnostics(self, msg: DiagnosticArray) -> None:
        for s in msg.status:
            if s.name == 'plant_sim':
                self.status.append((s.level[0], s.message, {v.key: v.value for v in s.values}))

    def spin_until(self, done: Callable[[], bool], timeout_s: float = 5.0) -> None:
        deadline = time.monotonic() + timeout_s
        while not done():
            assert time.monotonic() < deadline, 'timed out waiting for plant_sim'
            self.executor.spin_once(timeout_sec=0.005)

    def drain(self, quiet_s: float = 0.1) -> None:
        """Spin until nothing has arrived for ``quiet_s``."""
        def sizes() -> tuple[int, int]:
            return len(self.joints), len(self.true)
        last, since = sizes(), time.monotonic()
        while time.monotonic() - since < quiet_s:
            self.executor.spin_once(timeout_sec=0.01)
            if sizes() != last:
                last, since = sizes(), time.monotonic()

    def sim_time(self) -> float:
        return time_to_seconds(self.true[-1].header.stamp) - time_to_seconds(
            self.true[0].header.stamp)

    def run(self, sim_s: float, command: list[float] | None = None,
            command_every_s: float = 0.01) -> None:
        """Spin for ``sim_s`` of simulated time, sending ``command`` every 10 ms of it."""
        end = self.sim_time() + sim_s
        next_command = self.sim_time()

        def step() -> bool:
            nonlocal next_command
            if command is not None and self.sim_time() >= next_command:
                self.pub_command.publish(float_array_msg(command, ['u'] * len(command)))
                next_command += command_every_s
            return self.sim_time() >= end
        self.spin_until(step, timeout_s=10.0 + 5.0 * sim_s)

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()
        self.peer.destroy_node()


@pytest.fixture
def plant(ros_context: Any) -> Iterator[Callable[..., Peer]]:
    made: list[Peer] = []

    def make(overrides: dict[str, Any] | None = None, record_sensors: bool = True) -> Peer:
        made.append(Peer(ros_context, overrides, record_sensors))
        return made[-1]

    yield make
    for p in made:
        p.close()


def test_publishes_joint_states_by_name_stamped_at_the_sample_time(
        plant: Callable[..., Peer]) -> None:
    p = plant()
    p.run(0.3)
    assert len(p.joints) >= 40 and len(p.pressures) >= 40
    for msg in p.joints:
        assert list(msg.name) == list(JOINT_NAMES)
        assert len(msg.velocity) == 0 and len(msg.effort) == 0     # the bench has no speeds
        # noisy strokes (0.5 mm) make the angles wobble by about a milliradian
        np.testing.assert_allclose(msg.position, DEFAULT_Q0, atol=0.01)
    stamps = np.array([time_to_seconds(m.header.stamp) for m in p.joints])
    np.testing.assert_allclose(np.diff(stamps), 0.005, atol=1e-6)   # one per 5 ms sample
    assert abs(stamps[-1] - time.time()) < 1.0                      # system time
    positions = np.array([m.position for m in p.joints])
    assert positions.std(axis=0).max() > 1e-5                        # noise is on
    assert all(v.shape == (6,) and np.all(v > 0.0) for v in p.pressures)
    true = p.true[-1]
    assert list(true.name) == list(JOINT_NAMES) and len(true.velocity) == 3
    np.testing.assert_allclose(true.position, DEFAULT_Q0, atol=5e-3)
    p.spin_until(lambda: bool(p.status))                # 1 Hz, on the steady clock
    level, message, values = p.status[-1]
    assert level == Level.WARN and 'no /valve_voltages yet' in message


def test_commands_move_the_arm_and_a_silent_controller_gets_zero_volts(
        plant: Callable[..., Peer]) -> None:
    p = plant({'publish_clock': True, 'sensors.noise': False})
    p.run(0.4, command=[1.5, 0.0, 0.0])                # +V raises the boom
    assert p.status[-1][:2] == (Level.OK, 'simulating')
    assert p.true[-1].velocity[0] > 0.05
    t_stop = p.sim_time()
    p.run(1.0)                                          # the controller died
    level, message, values = p.status[-1]
    assert level == Level.WARN and '/valve_voltages stopped' in message
    assert values['valve_voltages_V'] == '[0.000, 0.000, 0.000]'
    # the valves closed within the 0.1 s timeout: the boom stopped. It rings on the oil
    # spring (about 4 Hz, +-0.1 rad/s), so judge the mean speed over two periods
    t0 = time_to_seconds(p.true[0].header.stamp)
    boom = [(time_to_seconds(m.header.stamp) - t0, m.velocity[0]) for m in p.true]
    moving = [v for t, v in boom if t_stop - 0.2 <= t <= t_stop]
    settled = [v for t, v in boom if t >= t_stop + 0.5]
    assert min(moving) > 0.2                            # rad/s while commanded
    assert len(settled) > 50 and abs(float(np.mean(settled))) < 0.03
    # /clock is the simulated time, from 0 s, and the stamps follow it
    assert p.clock[0] == 0.0 and p.clock[-1] == pytest.approx(p.sim_time(), abs=0.02)


@pytest.mark.parametrize('command, reason', [
    ([1.0, 2.0], 'voltage: expected 3 values (boom, arm, bucket), got 2'),
    ([1.0, math.nan, 0.0], 'voltage of arm is nan'),
    ([math.inf, 0.0, 0.0], 'voltage of boom is inf'),
])
def test_a_malformed_command_is_rejected_with_zero_volts(plant: Callable[..., Peer],
                                                         command: list[float],
                                                         reason: str) -> None:
    p = plant({'publish_clock': True, 'sensors.noise': False})
    p.run(0.2, command=[4.0, 0.0, 0.0])
    p.run(0.2, command=command)
    level, message, values = p.status[-1]
    assert level == Level.WARN and 'rejected /valve_voltages' in message and reason in message
    assert values['valve_voltages_V'] == '[0.000, 0.000, 0.000]'
    assert int(values['rejected_commands']) >= 1
    p.run(0.1, command=[0.5, 0.0, 0.0])                 # and it goes on with a good one
    assert p.status[-1][:2] == (Level.OK, 'simulating')


def test_publish_velocity_with_latency(plant: Callable[..., Peer]) -> None:
    p = plant({'publish_clock': True, 'publish_velocity': True, 'sensors.latency_s': 0.01})
    p.run(0.3, command=[1.0, -1.0, 1.0])
    p.executor.remove_node(p.node)                      # stop the plant, receive the rest
    p.drain()
    true = {round(time_to_seconds(m.header.stamp), 6): np.array(m.velocity) for m in p.true}
    stamps = [round(time_to_seconds(m.header.stamp), 6) for m in p.joints]
    # latency: every sample is published 10 ms (two sensor periods) after it was taken
    assert max(true) - max(stamps) == pytest.approx(0.01, abs=1e-6)
    # the speed on /joint_states is the true speed at the sample time, not at publication
    for msg, stamp in zip(p.joints[-20:], stamps[-20:]):
        np.testing.assert_allclose(msg.velocity, true[stamp], atol=1e-12)
    assert abs(p.joints[-1].velocity[0]) > 0.01


def test_shipped_parameter_file_holds_the_node_defaults(plant: Callable[..., Peer]) -> None:
    with open(config_path('plant_sim.yaml'), encoding='utf-8') as fh:
        doc = yaml.safe_load(fh)
    shipped = (doc.get('/**/plant_sim') or doc['plant_sim'])['ros__parameters']

    def flat(d: dict[str, Any], prefix: str = '') -> dict[str, Any]:
        out: dict[str, Any] = {}
        for k, v in d.items():
            out.update(flat(v, f'{prefix}{k}.') if isinstance(v, dict) else {prefix + k: v})
        return out

    p = plant()
    declared = {name: p.node.get_parameter(name).value for name in flat(shipped)}
    assert {k: list(v) if isinstance(v, (list, tuple)) or hasattr(v, 'tolist') else v
            for k, v in declared.items()} == flat(shipped)
    names = set(p.node._parameters) - {'use_sim_time', 'start_type_description_service'}
    # unset, commented out
    assert names - set(flat(shipped)) == {'deviation.deadband_V', 'effects.rod_edge_ratio'}
    for name in ('deviation.deadband_V', 'effects.rod_edge_ratio'):
        with pytest.raises(ParameterUninitializedException):
            p.node.get_parameter(name)


@pytest.mark.parametrize('overrides, names', [
    ({'q0': [0.2, -0.1, -1.0]}, 'parameter q0 = [ 0.2 -0.1 -1. ]: must be 3 finite angles'),
    ({'realtime_factor': 2.0}, 'realtime_factor = 2: must be 1.0 unless publish_clock'),
    ({'use_sim_time': True}, 'parameter use_sim_time = true'),
    ({'deviation.mass_scale': [0.0, 1.0, 1.0]}, 'parameter deviation.mass_scale'),
    ({'deviation.deadband_V': -0.1}, 'parameter deviation.deadband_V'),
    ({'sensors.rate_hz': 0.5}, 'parameter sensors.rate_hz'),
    ({'scenario_file': 'scenarios/none.yaml'}, "parameter scenario_file = 'scenarios/none.yaml'"),
    ({'command_timeout': 0.0}, 'command_timeout'),
    ({'effects.rod_edge_ratio': 1.5}, 'parameter effects.rod_edge_ratio'),
    ({'effects.spool_model': 'third'}, 'parameter effects.spool_model'),
    ({'sensors.pressure_gain': [1.0] * 5}, 'parameter sensors.pressure_gain'),
    ({'plant': 'no_such_plant'}, "parameter plant = 'no_such_plant'"),
    ({'plant': 'emulator', 'effects.air_fraction': 0.01}, 'not with deviation.*, effects.*'),
])
def test_bad_parameter_is_refused_naming_it(ros_context: Any, overrides: dict[str, Any],
                                            names: str) -> None:
    with pytest.raises(Exception) as info:
        PlantSimNode(context=ros_context, parameter_overrides=[
            Parameter(k, value=v) for k, v in overrides.items()])
    assert names in str(info.value)
    # the refused node's entities are taken down at the refusal, not left to a garbage
    # collection (where rclpy's destroy of a half-built node can wait for ever)
    for node in [o for o in gc.get_objects() if isinstance(o, PlantSimNode)]:
        with pytest.raises(InvalidHandle):
            with node.handle:
                pass


def test_deviation_parameters_reach_the_plant(ros_context: Any) -> None:
    node = PlantSimNode(context=ros_context, parameter_overrides=[
        Parameter('deviation.mass_scale', value=[1.1, 1.2, 1.3]),
        Parameter('deviation.deadband_V', value=0.15)])
    try:
        assert node._plant.deviation == PlantDeviation(mass_scale=(1.1, 1.2, 1.3),
                                                       deadband_V=0.15)
    finally:
        node.destroy_node()


def test_effects_parameters_and_a_corner_plant_reach_the_plant(ros_context: Any) -> None:
    from exca_plant_sim.corners import load_plant
    from exca_plant_sim.effects import PlantEffects
    node = PlantSimNode(context=ros_context, parameter_overrides=[
        Parameter('effects.rod_edge_ratio', value=1.0),
        Parameter('effects.edge_gain_PA', value=[0.8, 0.9, 1.1]),
        Parameter('effects.friction_law', value='lugre'),
        Parameter('sensors.stroke_resolution_m', value=5e-5)])
    try:
        assert node._plant.effects == PlantEffects(rod_edge_ratio=1.0,
                                                   edge_gain_PA=(0.8, 0.9, 1.1),
                                                   friction_law='lugre')
        assert node._plant._rr == 1.0 and node._sensors.settings.stroke_resolution_m == 5e-5
    finally:
        node.destroy_node()
    emu = load_plant('emulator')
    node = PlantSimNode(context=ros_context, parameter_overrides=[
        Parameter('plant', value='emulator')])
    try:
        assert node._plant.effects == emu.effects and node._plant.deviation == emu.deviation
        assert node._sensors.settings.rate_hz == 100.0 and node._period == pytest.approx(0.01)
        assert node._plant.rigid.payload_kg == emu.payload_kg > 0.0   # held from t = 0
        # and at rest: the start state holds the payload (no sag in the first 0.2 s)
        x = node._x
        for k in range(20):
            x = node._plant.step(0.01 * k, x, np.zeros(3), 0.01)
        assert np.max(np.abs(x[0:3] - node._x[0:3])) < 2e-3
    finally:
        node.destroy_node()


def test_a_corner_plant_over_dds_is_a_100_hz_bridge(plant: Callable[..., Peer]) -> None:
    """plant: emulator publishes every 10 ms (its 100 Hz bridge), no velocity.

    And a command moves its arm.
    """
    p = plant({'plant': 'emulator'})
    p.run(0.3)
    stamps = np.array([time_to_seconds(m.header.stamp) for m in p.joints])
    np.testing.assert_allclose(np.diff(stamps), 0.01, atol=1e-6)
    assert all(len(m.velocity) == 0 for m in p.joints)
    start = np.array(p.true[-1].position)
    p.run(0.5, command=[3.0, 0.0, 0.0])
    assert p.true[-1].position[0] - start[0] > 0.005          # +V raises the boom
