# SPDX-License-Identifier: Apache-2.0
"""ROS 2 node ``plant_sim``: paces the simulated excavator and publishes its sensors.

The model is :class:`exca_plant_sim.plant.ExcavatorPlant` (which integrates with its own
substeps) and the sensors :class:`exca_plant_sim.sensors.Sensors`; this node only runs
them in time, converts arrays to messages and back, and reports. Every sensor period
``1/sensors.rate_hz`` of simulated time it

1. (with ``publish_clock``) publishes the simulated time on /clock;
2. samples the sensors and publishes /joint_states (noisy angles from the strokes),
   /cylinder_pressures (noisy) and ~/true_joint_states (noise-free angles and speeds);
3. advances the plant by one period under the valve command it holds.

Time: by default the simulation follows the steady (wall) clock and stamps its messages
with the system time; with ``publish_clock: true`` it owns the time, starting at 0 s, and
runs ``realtime_factor`` times faster than real time (nodes then run with
``use_sim_time: true``). When it cannot keep up it slows down rather than skip
integration; /diagnostics shows the factor reached.

Valve commands older than ``command_timeout`` (simulated time) and malformed ones (not 3
finite values) are replaced by 0 V, as a valve amplifier with a watchdog would: a dead
controller must not leave a valve open.

Plants that are not the model: ``effects.*`` parameters are the fields of
:class:`~exca_plant_sim.effects.PlantEffects` (valve edges, deadbands, spool, friction
law, air, hoses, pump, centres of mass; all off by default), and ``plant`` names a corner
plant of ``config/plants/corners.yaml`` whose deviation, effects, sensors and payload
replace the ``deviation.*``, ``effects.*`` and ``sensors.*`` parameters (given beside it,
those are refused). Commands are held from one sensor period to the next, so with
``sensors.rate_hz: 100.0`` the node is a 100 Hz bridge with a zero-order hold, as the
bench emulator is.

Fault injection (:mod:`exca_plant_sim.faults`, docs/faults.md): the faults of
``faults_file`` and those sent on ``~/inject_fault`` (std_msgs/String holding the same
YAML; a fault without ``start_s`` starts at once) change the samples before they are
published, the command the valves get (after the watchdog: a stuck valve ignores 0 V
too) and the plant state (a restart, a payload) before each sensor period.
"""
from __future__ import annotations

import dataclasses
import sys
import time
import traceback
from typing import Any

import numpy as np
from numpy.typing import NDArray
from rclpy.clock import Clock as RclpyClock
from rclpy.clock import ClockType
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, String
import yaml

from exca_funnel_control.model.params import load_machine, ParameterError, PlantDeviation
from exca_funnel_control.reference.leveling import LevelingPass
from exca_funnel_control.ros.common import (
    float_array_msg,
    joint_state_msg,
    MessageError,
    now_seconds,
    PRESSURE_LABELS,
    QUIET_PUBLISHER,
    QUIET_SUBSCRIPTION,
    RELIABLE_QOS,
    seconds_to_time,
    SENSOR_QOS,
    voltages_from_msg,
)
from exca_funnel_control.ros.declare import declare_dataclass_parameters, declare_parameter
from exca_funnel_control.ros.process import run_node
from exca_funnel_control.ros.reporter import DiagnosticsReporter, format_vector, Level
from exca_plant_sim.corners import load_plant
from exca_plant_sim.effects import PlantEffects
from exca_plant_sim.faults import Delivery, FaultInjector, FaultSchedule
from exca_plant_sim.files import load_faults, load_scenario  # noqa: F401 - public here too
from exca_plant_sim.pacing import Pacer
from exca_plant_sim.plant import ExcavatorPlant
from exca_plant_sim.scenario import PayloadEvent
from exca_plant_sim.sensors import Measurement, Sensors, SensorSettings

FloatArray = NDArray[np.float64]

NODE_NAME = 'plant_sim'
#: Default initial pose (rad): the start of the leveling pass (tip at x = 2.4 m,
#: z = -0.9 m, bucket angle -120 deg), rounded as in config/plant_sim.yaml.
DEFAULT_Q0 = tuple(float(v) for v in np.round(LevelingPass().q_start, 4))
#: Longest stretch of simulated time (s) one timer callback catches up on the system
#: clock; beyond it the simulation slows down instead (see the module docstring). A
#: callback that catches up reads no command meanwhile, so this stays below the default
#: command_timeout (0.1 s): a 50 ms stall must not read as a dead controller.
MAX_CATCH_UP_S = 0.05
#: The same under ``publish_clock``: two control periods of the 100 Hz controller. The
#: plant owns the time there, so a callback later than that slows the simulation down
#: instead of making /clock jump: a controller on /clock then misses at most one tick and
#: never sees a jump that its late-tick rule (one period + stale_timeout, 60 ms) would
#: take for a stall of its own.
MAX_CATCH_UP_CLOCK_S = 0.02
#: ~/true_joint_states: reliable, 200 deep (1 s at the default 200 Hz). It is the ground
#: truth an evaluation records (the demo, the parity test), so a recorder must get every
#: sample; with keep last 1 a recorder that falls behind for a moment on a loaded machine
#: loses samples the plant has already overwritten.
TRUE_STATE_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=200,
                            reliability=ReliabilityPolicy.RELIABLE,
                            durability=DurabilityPolicy.VOLATILE)
#: ~/inject_fault: reliable, and 10 deep so that faults sent in a quick row all arrive
#: (each message is a command, not a stream where only the newest counts)
INJECT_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                        reliability=ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.VOLATILE)

DEVIATION_DESCRIPTIONS = {
    'mass_scale': "factor on each link's mass (boom, arm, bucket)",
    'inertia_scale': "factor on each link's rotational inertia (boom, arm, bucket)",
    'friction_scale': 'factor on the joint friction',
    'beta_e_scale': "factor on the oil's effective bulk modulus",
    'valve_gain_scale': "factor on each valve's flow gain (boom, arm, bucket)",
    'leakage_scale': 'factor on the cross-piston leakage',
    'spool_tau_scale': 'factor on the spool time constant',
    'deadband_V': 'valve deadband of the plant, V (unset: the nominal deadband)',
}
SENSOR_DESCRIPTIONS = {
    'rate_hz': 'sample rate of the stroke and pressure sensors, Hz',
    'stroke_noise_m': 'bound (3 sigma) of the stroke sensor noise, m',
    'pressure_noise_Pa': 'bound (3 sigma) of the pressure sensor noise, Pa',
    'latency_s': 'delay from sampling to publishing, s',
    'noise': 'add sensor noise',
    'stroke_resolution_m': 'quantization step of the measured strokes, m (0: off)',
    'pressure_offset_Pa': 'zero error of each pressure transducer, Pa (boom cap, boom rod, '
                          'arm cap, arm rod, bucket cap, bucket rod)',
    'pressure_gain': 'span factor of each pressure transducer (same order)',
}
EFFECTS_DESCRIPTIONS = {
    'rod_edge_ratio': "rod-side edge ratio of the plant's valves (unset: the machine file's)",
    'edge_gain_PA': "factor on each valve's P->A edge (u > 0)",
    'edge_gain_BT': "factor on each valve's B->T edge (u > 0)",
    'edge_gain_AT': "factor on each valve's A->T edge (u < 0)",
    'edge_gain_PB': "factor on each valve's P->B edge (u < 0)",
    'deadband_scale': "factor on each valve's deadband",
    'deadband_asymmetry': 'a in [-1, 1]: deadband d(1 + a) for u > 0, d(1 - a) for u < 0',
    'flow_max_lpm': 'rated flow per edge, L/min (0: no limit)',
    'spool_tau_s': "first-order spool lag per valve, s (0: the machine's times spool_tau_scale)",
    'spool_model': 'first_order or second_order',
    'spool_wn_hz': 'second-order spool natural frequency, Hz',
    'spool_zeta': 'second-order spool damping ratio',
    'spool_rate_V_per_s': 'spool speed limit, V/s (0: off)',
    'friction_law': "tanh (the model's) or lugre",
    'coulomb_scale': 'factor on the Coulomb and Stribeck friction levels',
    'stiction_ratio': 'LuGre breakaway over Coulomb level',
    'stribeck_speed_rad_s': 'LuGre Stribeck speed, rad/s',
    'presliding_rad': 'LuGre bristle deflection at the Coulomb level, rad',
    'air_fraction': 'entrained air volume fraction at 1 atm (0: off)',
    'polytropic_n': 'polytropic exponent of the air',
    'hose_volume_m3': 'hose volume added to both chambers of each cylinder, m^3',
    'pump_flow_lpm': 'fixed-displacement pump flow, L/min (0: unlimited supply)',
    'supply_volume_m3': 'pump line volume, m^3',
    'com_shift_x_m': "centre-of-mass shift along each link's x, m",
    'com_shift_z_m': "centre-of-mass shift along each link's z, m",
}


def faults_from_text(text: str, now_s: float) -> FaultSchedule:
    """Faults sent on ~/inject_fault.

    YAML of a schedule (``faults: [...]``), of a list of faults or of one fault; a fault without
    ``start_s`` starts at ``now_s``.
    """
    data = yaml.safe_load(text)
    if isinstance(data, dict) and 'faults' in data:
        items = data['faults']
    elif isinstance(data, dict):
        items = [data]
    else:
        items = data
    if not isinstance(items, list) or not all(isinstance(i, dict) for i in items):
        raise ValueError('expected YAML of a fault mapping, a list of them, or '
                         '{faults: [...]}')
    items = [{'start_s': now_s, **item} for item in items]
    return FaultSchedule.from_dict({'faults': items}, name='injected')


class PlantSimNode(Node):
    """The ``plant_sim`` node; see the module docstring and docs/ros_interface.md.

    Parameters
    ----------
    **node_kwargs
        Passed to ``rclpy.node.Node`` (``context``, ``parameter_overrides``, ...).
    """

    def __init__(self, **node_kwargs: Any) -> None:
        super().__init__(NODE_NAME, **node_kwargs)
        try:
            self._build()
        except BaseException:
            # a refused parameter or file: take the half-built node's entities down here,
            # not in a later garbage collection, where rclpy's destroy can wait for ever
            self.destroy_node()
            raise

    def _build(self) -> None:
        """Everything of ``__init__`` after the base node: parameters, plant, topics, timer."""
        self._declare_parameters()
        self._period = self._sensors.period_s
        self._k = 0                                     # sensor periods simulated
        self._t = 0.0                                   # simulated time (s) = k period
        self._origin = 0.0 if self._publish_clock else now_seconds(self)
        self._u_cmd = np.zeros(3)                        # last valid command (V)
        self._t_cmd: float | None = None                 # simulated time it arrived
        self._command_error: str | None = None
        self._u = np.zeros(3)                            # what the valves get
        self._rejected = 0
        self._failed: str | None = None
        self._last_sample_t: float | None = None
        self._active_faults: list[str] = []
        self._rejected_faults = 0
        self._velocities: dict[float, FloatArray] = {}   # true speeds of queued samples
        self._steady = RclpyClock(clock_type=ClockType.STEADY_TIME)
        self._wall_t0 = time.monotonic()                 # for the factor reached
        self._pacer = Pacer(self._realtime_factor, self._period,
                            MAX_CATCH_UP_CLOCK_S if self._publish_clock else MAX_CATCH_UP_S,
                            wall_anchor_s=self._wall_t0)

        self._pub_clock = (self.create_publisher(Clock, '/clock', RELIABLE_QOS)
                           if self._publish_clock else None)
        self._pub_joints = self.create_publisher(JointState, 'joint_states', RELIABLE_QOS)
        self._pub_pressures = self.create_publisher(Float64MultiArray, 'cylinder_pressures',
                                                    RELIABLE_QOS)
        self._pub_true = self.create_publisher(JointState, '~/true_joint_states', TRUE_STATE_QOS,
                                               event_callbacks=QUIET_PUBLISHER)
        # Best effort, keep last 1: a stream where only the newest command counts; it
        # matches reliable and best-effort controllers alike, and the command timeout
        # covers lost samples.
        self.create_subscription(Float64MultiArray, 'valve_voltages', self._on_command,
                                 SENSOR_QOS, event_callbacks=QUIET_SUBSCRIPTION)
        self.create_subscription(String, '~/inject_fault', self._on_inject_fault, INJECT_QOS)
        self._diagnostics = DiagnosticsReporter(self, 'excavator_plant_sim',
                                                self._diagnostic_values)
        self._diagnostics.update(Level.WARN, 'no /valve_voltages yet: valves at 0 V')
        period_wall = max(self._period / self._realtime_factor, 1e-3)
        self._timer = self.create_timer(period_wall, self._on_timer, clock=self._steady)
        self.get_logger().info(
            f"q0 {format_vector(self._x[0:3])} rad, sensors {self._sensors.settings.rate_hz:g} Hz"
            f" (noise {'on' if self._sensors.settings.noise else 'off'}, latency "
            f"{self._sensors.settings.latency_s * 1e3:g} ms), command_timeout "
            f"{self._command_timeout * 1e3:g} ms, scenario {self._plant.scenario.name}, "
            f"faults {self._faults.schedule.name} ({len(self._faults.schedule.faults)}), "
            f"plant {self._plant_name or 'from the parameters'} (effects: "
            f"{', '.join(sorted(self._plant.effects.changed())) or 'none'}), "
            + (f'publishes /clock at {self._realtime_factor:g}x real time' if self._publish_clock
               else 'real time on the system clock'))

    # ------------------------------------------------------------------ parameters
    def _declare_parameters(self) -> None:
        q0 = declare_parameter(self, 'q0', DEFAULT_Q0, 'initial joint angles (boom, arm, '
                               'bucket), at rest with the valves centred', 'rad')
        seed = declare_parameter(self, 'seed', 0, 'seed of the sensor noise', min=0,
                                 max=2**31 - 1)
        self._publish_velocity: bool = declare_parameter(
            self, 'publish_velocity', False, 'fill JointState.velocity on /joint_states with '
            'the true joint speeds (the bench measures none)')
        self._publish_clock: bool = declare_parameter(
            self, 'publish_clock', False, 'own the time: publish /clock (others then run with '
            'use_sim_time: true)')
        self._realtime_factor: float = declare_parameter(
            self, 'realtime_factor', 1.0, 'simulated seconds per wall second (publish_clock '
            'only)', min=0.01, max=100.0)
        self._command_timeout: float = declare_parameter(
            self, 'command_timeout', 0.1, 'valves go to 0 V when the last /valve_voltages '
            'is older than this (simulated time)', 's', min=1e-3, max=10.0)
        machine_file = declare_parameter(self, 'machine_file', '', "machine description YAML "
                                         "('' = the packaged config/excavator.yaml)")
        urdf_file = declare_parameter(self, 'urdf_file', '', "URDF of the arm ('' = the "
                                      "packaged config/excavator.urdf)")
        scenario_file = declare_parameter(
            self, 'scenario_file', '', "disturbance and payload events: a YAML file, or a name "
            "under the package's config/ such as scenarios/step.yaml ('' = none)")
        faults_file = declare_parameter(
            self, 'faults_file', '', "faults to inject (sensor freeze, dropout, NaN and noise "
            "bursts, latency, stuck valve, pressure offset, clock offset, payload, restart): a "
            "YAML file, or "
            "a name under the package's config/ such as faults/freeze.yaml ('' = none)")
        deviation = declare_dataclass_parameters(self, 'deviation.', PlantDeviation,
                                                 descriptions=DEVIATION_DESCRIPTIONS,
                                                 force_read_only=True)
        sensor_settings = declare_dataclass_parameters(self, 'sensors.', SensorSettings,
                                                       descriptions=SENSOR_DESCRIPTIONS,
                                                       force_read_only=True)
        effects = declare_dataclass_parameters(self, 'effects.', PlantEffects,
                                               descriptions=EFFECTS_DESCRIPTIONS,
                                               force_read_only=True)
        plant_name = declare_parameter(
            self, 'plant', '', "a corner plant of config/plants/corners.yaml (e.g. emulator) "
            "or FILE:NAME of a file of that format: "
            "its deviation, effects, sensors and payload replace deviation.*, effects.* and "
            "sensors.* ('' = those parameters)")
        payload_kg = 0.0
        self._plant_name: str = plant_name
        if plant_name:
            if (deviation != PlantDeviation() or effects != PlantEffects()
                    or sensor_settings != SensorSettings()):
                raise ParameterError(f'parameter plant = {plant_name!r}: not with deviation.*, '
                                     'effects.* or sensors.* parameters (the plant sets them)')
            try:
                spec = load_plant(plant_name)
            except (OSError, ValueError) as exc:
                raise ParameterError(f'parameter plant = {plant_name!r}: {exc}') from exc
            deviation, effects, sensor_settings = spec.deviation, spec.effects, spec.sensors
            payload_kg = spec.payload_kg
        if self.get_parameter('use_sim_time').value:
            raise ParameterError('parameter use_sim_time = true: plant_sim owns its time '
                                 '(set publish_clock: true to publish /clock instead)')
        if self._realtime_factor != 1.0 and not self._publish_clock:
            raise ParameterError(f'parameter realtime_factor = {self._realtime_factor:g}: '
                                 'must be 1.0 unless publish_clock is true')
        try:
            machine = load_machine(machine_file or None)
        except (OSError, ValueError) as exc:
            raise ParameterError(f'parameter machine_file = {machine_file!r}: {exc}') from exc
        try:
            scenario = load_scenario(scenario_file)
        except (OSError, ValueError, KeyError, TypeError, yaml.YAMLError) as exc:
            raise ParameterError(f'parameter scenario_file = {scenario_file!r}: {exc}') from exc
        if payload_kg > 0.0:
            # the corner plant's payload sits in the bucket from t = 0
            scenario = dataclasses.replace(
                scenario, payloads=[PayloadEvent(payload_kg, t_s=0.0), *scenario.payloads])
        try:
            self._plant = ExcavatorPlant(machine, deviation, scenario, urdf_file or None,
                                         effects=effects)
        except (OSError, RuntimeError) as exc:
            raise ParameterError(f'parameter urdf_file = {urdf_file!r}: {exc}') from exc
        except ValueError as exc:
            raise ParameterError(
                f'parameters urdf_file = {urdf_file!r} / effects.*: {exc}') from exc
        # a scenario's initial offset: the arm starts that far from q0 (rad)
        q0 = np.asarray(q0, dtype=float) + np.asarray(scenario.initial_offset_rad)
        try:
            if payload_kg > 0.0:
                self._plant.fire_due_events(0.0, q0)
            self._x = self._plant.equilibrium(q0)
        except ValueError as exc:
            raise ParameterError(f'parameter {exc}') from exc
        self._sensors = Sensors(self._plant.kin, sensor_settings, np.random.default_rng(seed))
        try:
            schedule = load_faults(faults_file)
        except (OSError, ValueError, TypeError, yaml.YAMLError) as exc:
            raise ParameterError(f'parameter faults_file = {faults_file!r}: {exc}') from exc
        # its own stream of random numbers: injecting a fault leaves the sensor noise as it was
        self._faults = FaultInjector(schedule, np.random.default_rng([seed, 1]),
                                     x_initial=self._x.copy())

    # ------------------------------------------------------------------ commands
    def _on_command(self, msg: Float64MultiArray) -> None:
        try:
            u = voltages_from_msg(msg)
        except MessageError as exc:
            self._rejected += 1
            self._command_error = str(exc)
            self._u_cmd = np.zeros(3)
            self._t_cmd = self._t
            return
        except Exception as exc:  # noqa: BLE001 - a callback must not raise into rclpy
            self._report_failure('/valve_voltages', exc)
            return
        self._u_cmd, self._t_cmd, self._command_error = u, self._t, None

    def _on_inject_fault(self, msg: String) -> None:
        try:
            added = faults_from_text(msg.data, self._t)
        except (ValueError, TypeError, yaml.YAMLError) as exc:
            self._rejected_faults += 1
            self.get_logger().warn(f'~/inject_fault rejected: {exc}')
            return
        except Exception as exc:  # noqa: BLE001 - a callback must not raise into rclpy
            self._report_failure('~/inject_fault', exc)
            return
        self._faults.schedule = self._faults.schedule + added
        self.get_logger().info('~/inject_fault: ' + '; '.join(
            f'{f.describe()} from {f.start_s:.3f} s for {f.duration_s:g} s'
            for f in added.faults))

    def _valves(self) -> tuple[FloatArray, Level, str]:
        """Return the command the valves get now (V), and the status that goes with it."""
        if self._command_error is not None:
            return np.zeros(3), Level.WARN, (f'rejected /valve_voltages ({self._command_error})'
                                             ': valves at 0 V')
        if self._t_cmd is None:
            return np.zeros(3), Level.WARN, 'no /valve_voltages yet: valves at 0 V'
        if self._t - self._t_cmd > self._command_timeout:
            return np.zeros(3), Level.WARN, (f'/valve_voltages stopped (none for more than '
                                             f'command_timeout {self._command_timeout:g} s): '
                                             'valves at 0 V')
        return self._plant.saturate(self._u_cmd), Level.OK, 'simulating'

    # ------------------------------------------------------------------ simulation
    def _on_timer(self) -> None:
        try:
            if self._failed is None:
                self._advance()
        except Exception as exc:  # noqa: BLE001 - a callback must not raise into rclpy
            self._report_failure('the simulation', exc)

    def _advance(self) -> None:
        """Run every sensor period that is due on the wall clock (at the real-time factor)."""
        target, skipped = self._pacer.due(self._t, time.monotonic())
        if skipped and not self._publish_clock:
            # behind: stamps stay on the system clock (the controller checks their age),
            # so the simulated time not run becomes a gap in the stamps
            self._origin += skipped
        while self._t + self._period <= target + 1e-9:
            self._report_faults()
            self._x = self._faults.state(self._t, self._x, self._plant)
            self._sample_and_publish()
            u, level, message = self._valves()
            u = self._faults.command(self._t, u, self._x)
            self._u = u
            if self._diagnostics.update(level, message):
                if level == Level.OK:
                    self.get_logger().info('receiving /valve_voltages')
                else:
                    self.get_logger().warn(message)
            self._x = self._plant.step(self._t, self._x, u, self._period)
            self._k += 1
            self._t = self._k * self._period           # no round-off creeping in

    def _sample_and_publish(self) -> None:
        t = self._t
        if self._pub_clock is not None:
            self._pub_clock.publish(Clock(clock=seconds_to_time(self._origin + t)))
        self._sensors.sample(t, self._x)
        if self._publish_velocity:
            self._velocities[t] = self._x[3:6].copy()
        m = self._sensors.delivered(t)
        new: Measurement | None = None
        if m is not None and m.t != self._last_sample_t:
            self._last_sample_t = m.t
            new = m
        for d in self._faults.sensor(t, new):
            self._publish_delivery(d)
        self._pub_true.publish(joint_state_msg(self._origin + t, self._x[0:3], self._x[3:6]))

    def _publish_delivery(self, d: Delivery) -> None:
        """Publish what arrives now (a fault may have dropped, frozen or delayed it)."""
        if d.q is not None:
            velocity = None
            if self._publish_velocity:
                velocity = self._velocities.get(d.t)
                for old in [k for k in self._velocities if k < d.t]:
                    del self._velocities[old]
            self._pub_joints.publish(joint_state_msg(self._origin + d.stamp, d.q, velocity))
        if d.pressures is not None:
            self._pub_pressures.publish(float_array_msg(d.pressures, PRESSURE_LABELS))

    def _report_faults(self) -> None:
        """Log each injected fault once when it starts and when it ends."""
        active = [f.describe() for f in self._faults.active(self._t)]
        if active == self._active_faults:
            return
        for name in active:
            if name not in self._active_faults:
                self.get_logger().warn(f'fault injected at {self._t:.3f} s: {name}')
        for name in self._active_faults:
            if name not in active:
                self.get_logger().info(f'fault ended at {self._t:.3f} s: {name}')
        self._active_faults = active

    def _report_failure(self, what: str, exc: Exception) -> None:
        if self._failed is None:
            self._failed = f'error in {what}: {exc!r}'
            self.get_logger().error(f'{self._failed}; the simulation stops\n'
                                    f'{traceback.format_exc()}')
        self._diagnostics.update(Level.ERROR, self._failed)

    def _diagnostic_values(self) -> dict[str, str]:
        wall = time.monotonic() - self._wall_t0
        achieved = self._t / wall if wall > 0.0 else 0.0
        return {'sim_time_s': f'{self._t:.3f}', 'realtime_factor': f'{achieved:.2f}',
                'q_true_rad': format_vector(self._x[0:3]),
                'valve_voltages_V': format_vector(self._u, 3),
                'command_age_s': 'none' if self._t_cmd is None else f'{self._t - self._t_cmd:.3f}',
                'rejected_commands': str(self._rejected),
                'payload_kg': f'{self._plant.rigid.payload_kg:g}',
                'external_torque_Nm': format_vector(self._plant.last_external_torque, 1),
                'scenario': self._plant.scenario.name,
                'faults': self._faults.schedule.name,
                'active_faults': '; '.join(self._active_faults) or 'none',
                'rejected_faults': str(self._rejected_faults)}


def main(args: list[str] | None = None) -> int:
    """Entry point of ``ros2 run exca_funnel_control plant_sim``."""
    return run_node(lambda context: PlantSimNode(context=context), NODE_NAME, args)


if __name__ == '__main__':
    sys.exit(main())
