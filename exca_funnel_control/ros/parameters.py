# SPDX-License-Identifier: Apache-2.0
"""The parameters of ``funnel_controller``: their declaration, their rules, a gains change.

Each parameter is declared with a descriptor (description, unit, range, read-only where
a change at run time is unsafe) through :func:`~exca_funnel_control.ros.declare.
declare_parameter`; a value that breaks its rule raises :class:`ParameterError` naming the
parameter and the rule. The gains and the input monitor are declared from their
dataclasses (``gains.*``, ``monitor.*``). The list with defaults: docs/ros_interface.md.

Configure loads the files the parameters name (:func:`load_files`) and warms the
controller up on them (:func:`warm_up_controller`); at run time
:func:`set_parameters_callback` judges each change (:func:`parameter_change`).
"""
from __future__ import annotations

from collections.abc import Callable, Sequence
import dataclasses
from typing import Any

import numpy as np
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from rclpy.parameter import Parameter

from exca_funnel_control.control.factory import (
    CONTROLLERS,
    default_gains,
    gains_class,
    MAX_DEADBAND_V,
    with_deadband,
)
from exca_funnel_control.control.kernels import first_warm_up_s, warm_up
from exca_funnel_control.model.dynamics import RigidBodyModel
from exca_funnel_control.model.params import JOINT_NAMES, load_machine, Machine, ParameterError
from exca_funnel_control.model.resources import config_path, urdf_path
from exca_funnel_control.ros.common import PRESSURE_LABELS
from exca_funnel_control.ros.declare import (
    build_dataclass,
    declare_dataclass_parameters,
    declare_parameter,
)
from exca_funnel_control.safety.control_loop import ControlLoop
from exca_funnel_control.safety.monitor import MonitorSettings

GAINS_PREFIX = 'gains.'
MONITOR_PREFIX = 'monitor.'
#: values of the ``trigger`` parameter: what starts a control step
TRIGGERS = ('timer', 'samples')
#: values of the ``stamp_source`` parameter: what a sample's time is
STAMP_SOURCES = ('header', 'receive')
#: gains fields fixed by the ``controller`` parameter, not declared on their own
FIXED_GAINS = ('variant',)


@dataclasses.dataclass(frozen=True)
class ControllerParameters:
    """The declared values (descriptions: :func:`declare_controller_parameters`)."""

    controller: str
    autostart: bool
    hardware_id: str
    rate_hz: float
    trigger: str
    stale_timeout: float            # s
    min_blend_time: float           # s
    publish_signals: bool
    machine_file: str
    urdf_file: str
    measured_deadband_V: float      # V; negative: not measured
    joints: tuple[str, ...]
    pressure_layout: tuple[str, ...]
    valve_sign: tuple[int, ...]
    valve_scale: tuple[float, ...]
    stamp_source: str
    estop_heartbeat_timeout: float  # s; 0: off
    gains: Any                      # the controller's gains dataclass
    monitor: MonitorSettings
    #: the machine file holds each valve's measured deadband (``deadband_valves_V``)
    file_deadbands: bool = False

    @property
    def commissioned(self) -> bool:
        """A measured deadband was given, or the file holds them: commissioned gains."""
        return self.measured_deadband_V >= 0.0 or self.file_deadbands

    @property
    def period(self) -> float:
        """The control period (s)."""
        return 1.0 / self.rate_hz


def _one_of(name: str, value: str, allowed: Sequence[str]) -> str:
    if value not in allowed:
        raise ParameterError(f"parameter {name} = {value!r}: must be one of "
                             f"{', '.join(allowed)}")
    return value


def use_sim_time(node: Node) -> bool:
    """Return whether ``node`` runs on /clock (its ``use_sim_time``, fixed at start)."""
    return bool(node.get_parameter('use_sim_time').value)


def declare_controller_parameters(node: Node) -> ControllerParameters:
    """Declare every parameter of ``node`` and check the rules that need no file.

    Cheap: loading the files is configure's work (:func:`check_mapping` too), except that
    with a ``machine_file`` the gains' defaults come from the gain rule for it
    (:func:`machine_gains`, about 0.1 s).

    Raises
    ------
    ParameterError, rclpy.exceptions.ParameterException
        A value breaks its rule.
    """
    def declare(name: str, default: Any, description: str, unit: str = '', **kw: Any) -> Any:
        return declare_parameter(node, name, default, description, unit, **kw)

    kind = _one_of('controller', declare(
        'controller', 'C1', 'core controller: C1 adaptive funnel backstepping, C2 '
        'constant funnels, C3 adaptive NN backstepping without funnel, PID baseline',
        constraints='one of ' + ', '.join(CONTROLLERS)), CONTROLLERS)
    autostart = declare(
        'autostart', False, 'configure and activate at start (simulation and demos); '
        'false: start unconfigured and wait for the lifecycle transitions, as a real bench '
        'does')
    hardware_id = declare(
        'hardware_id', 'excavator_arm', 'DiagnosticStatus.hardware_id of the statuses (the '
        'machine this controller drives)')
    rate_hz = declare('rate_hz', 100.0, 'control loop rate', 'Hz', min=1.0, max=1000.0)
    trigger = _one_of('trigger', declare(
        'trigger', 'timer', 'what starts a control step: timer = each tick of the rate_hz '
        'timer, with the newest samples; samples = the first /joint_states and '
        '/cylinder_pressures samples that have both arrived after each tick, so the command '
        'follows the samples by the step time alone (the tick still judges the inputs and '
        'the faults)', constraints='timer or samples'), TRIGGERS)
    stale_timeout = declare(
        'stale_timeout', 0.05, 'largest age of /joint_states and /cylinder_pressures (by '
        'receive time) before the controller fails safe; also the longest the control loop '
        'may be late or silent', 's', min=1e-3, max=10.0)
    min_blend = declare(
        'min_blend_time', 0.1, 'shortest blend from the running reference into a new '
        'trajectory whose first point is due sooner', 's', min=1e-3, max=10.0)
    publish_signals = declare(
        'publish_signals', True, "publish the reference and the controller's internals on "
        "~/reference, ~/tracking_error, ~/funnel_bounds, ... (for plots)")
    machine_file = declare(
        'machine_file', '', "machine description YAML ('' = the packaged "
        "config/excavator.yaml)")
    urdf_file = declare(
        'urdf_file', '', "URDF of the arm ('' = the packaged config/excavator.urdf)")
    measured_deadband = declare(
        'measured_deadband_V', -1.0, "valve deadband measured on the machine by 'exca_eval "
        "deadband --ros' (README, 'Before C1 runs a machine'): the controller compensates it "
        "instead of the machine file's deadband_V, and its gains default to those for a "
        "measured deadband (control.factory.COMMISSIONED_GAINS); negative = not measured", 'V',
        min=-1.0, max=MAX_DEADBAND_V)
    # --- the bridge mapping (its rules: check_mapping, at configure)
    joints = declare(
        'joints', list(JOINT_NAMES), "names of the boom, arm and bucket joints on "
        "/joint_states and in trajectories, in that order (as joint_trajectory_controller's "
        "joints)", constraints='3 distinct non-empty names')
    pressure_layout = declare(
        'pressure_layout', list(PRESSURE_LABELS), 'what each of the 6 values of '
        '/cylinder_pressures is, in message order', constraints='an order of '
        + ', '.join(PRESSURE_LABELS))
    valve_sign = declare(
        'valve_sign', [1, 1, 1], "polarity of each valve (boom, arm, bucket): -1 when the "
        "bridge's positive command retracts the cylinder", constraints='each 1 or -1')
    valve_scale = declare(
        'valve_scale', [1.0, 1.0, 1.0], 'what the bridge takes per volt of command (boom, '
        'arm, bucket): /valve_voltages carries valve_sign * valve_scale * u',
        min=1e-3, max=1e3)
    stamp_source = _one_of('stamp_source', declare(
        'stamp_source', 'header', "what a sample's time is: header = header.stamp (needs "
        "the clocks synchronised); receive = its arrival on this node's clock, for a bridge "
        "that leaves header.stamp zero or constant", constraints='header or receive'),
        STAMP_SOURCES)
    heartbeat = declare(
        'estop_heartbeat_timeout', 0.0, 'operator dead-man: with a value > 0, fail safe when '
        'no /emergency_stop message (of either value) has arrived for this long; 0 = off',
        's', min=0.0, max=60.0)
    # the file's per-valve deadbands (exca_eval commission's) commission it too
    machine = given_machine(machine_file)
    file_deadbands = machine is not None and machine.hydraulics.deadband_valves_V is not None
    gains = declare_dataclass_parameters(
        node, GAINS_PREFIX, gains_class(kind),
        defaults=machine_gains(kind, measured_deadband >= 0.0 or file_deadbands, machine,
                               urdf_file),
        fixed=FIXED_GAINS)
    monitor = declare_dataclass_parameters(node, MONITOR_PREFIX, MonitorSettings,
                                           force_read_only=True)
    return ControllerParameters(
        controller=kind, autostart=autostart, hardware_id=hardware_id, rate_hz=rate_hz,
        trigger=trigger, stale_timeout=stale_timeout, min_blend_time=min_blend,
        publish_signals=publish_signals, machine_file=machine_file, urdf_file=urdf_file,
        measured_deadband_V=measured_deadband, joints=tuple(str(n) for n in joints),
        pressure_layout=tuple(str(n) for n in pressure_layout),
        valve_sign=tuple(valve_sign), valve_scale=tuple(valve_scale),
        stamp_source=stamp_source, estop_heartbeat_timeout=heartbeat, gains=gains,
        monitor=monitor, file_deadbands=file_deadbands)


@dataclasses.dataclass(frozen=True)
class BridgeMapping:
    """The bridge mapping in the form the node applies per message.

    Attributes
    ----------
    pressure_index
        The contract's pressure order from the message's, or None when they agree (no
        copy per sample).
    valve_factor
        valve_sign * valve_scale per valve, or None when all are 1.
    """

    pressure_index: np.ndarray | None
    valve_factor: list[float] | None


def check_mapping(p: ControllerParameters) -> BridgeMapping:
    """Check the bridge mapping's rules (configure); raise ParameterError naming the rule."""
    names = list(p.joints)
    if len(names) != 3 or len(set(names)) != 3 or not all(names):
        raise ParameterError(f'parameter joints = {names!r}: must be 3 distinct non-empty '
                             'names (boom, arm, bucket)')
    layout = list(p.pressure_layout)
    if sorted(layout) != sorted(PRESSURE_LABELS):
        raise ParameterError(f"parameter pressure_layout = {layout!r}: must name each of "
                             f"{', '.join(PRESSURE_LABELS)} once")
    signs = list(p.valve_sign)
    if len(signs) != 3 or any(s not in (1, -1) for s in signs):
        raise ParameterError(f'parameter valve_sign = {signs!r}: must be 3 values, each '
                             '1 or -1 (boom, arm, bucket)')
    if len(p.valve_scale) != 3:
        raise ParameterError(f'parameter valve_scale = {list(p.valve_scale)!r}: must be 3 '
                             'values (boom, arm, bucket)')
    index = [layout.index(label) for label in PRESSURE_LABELS]
    factor = [float(s) * float(k) for s, k in zip(signs, p.valve_scale)]
    return BridgeMapping(None if index == list(range(6)) else np.array(index),
                         None if factor == [1.0, 1.0, 1.0] else factor)


@dataclasses.dataclass(frozen=True)
class MachineFiles:
    """What configure loads: the machine, its rigid body and where each came from."""

    machine: Any                   # exca_funnel_control.model.params.Machine
    rigid: RigidBodyModel
    machine_path: str
    urdf_path: str


def given_machine(machine_file: str) -> Machine | None:
    """Return the machine of ``machine_file`` for the declaration's defaults.

    None with no file (the packaged one), and for a file that does not load: configure
    then refuses it, naming the file (:func:`load_files`).
    """
    if not machine_file:
        return None
    try:
        return load_machine(machine_file)
    except (OSError, ValueError):
        return None


def machine_gains(kind: str, commissioned: bool, machine: Machine | None, urdf_file: str
                  ) -> Any:
    """Return the defaults of ``gains.*``: for C1 and C2 the rule's k1, k2 for ``machine``.

    With no machine (:func:`given_machine`), the packaged machine's (the dataclass
    defaults); so too if the URDF does not load (configure then refuses it).
    """
    if machine is None or kind not in ('C1', 'C2'):
        return default_gains(kind, commissioned=commissioned)
    try:
        rigid = RigidBodyModel(urdf_file or None)
    except (OSError, ValueError, RuntimeError):
        return default_gains(kind, commissioned=commissioned)
    return default_gains(kind, commissioned=commissioned, machine=machine, rigid=rigid)


def load_files(p: ControllerParameters) -> MachineFiles:
    """Load the machine file and the URDF (configure); raise ParameterError naming the file.

    With ``measured_deadband_V`` given, it is every valve's deadband (over the file's, and
    over the file's per-valve ones).
    """
    try:
        machine = load_machine(p.machine_file or None)
        machine_path = p.machine_file or str(config_path('excavator.yaml'))
    except (OSError, ValueError) as exc:
        raise ParameterError(f'parameter machine_file = {p.machine_file!r}: {exc}') from exc
    if p.measured_deadband_V >= 0.0:
        machine = with_deadband(machine, p.measured_deadband_V)
    try:
        rigid = RigidBodyModel(p.urdf_file or None)
        urdf = p.urdf_file or str(urdf_path())
    except (OSError, ValueError, RuntimeError) as exc:
        raise ParameterError(f'parameter urdf_file = {p.urdf_file!r}: {exc}') from exc
    return MachineFiles(machine, rigid, machine_path, urdf)


def warm_up_controller(control: ControlLoop, files: MachineFiles, logger: Any) -> None:
    """Do at configure everything the first real step of ``control`` must not pay for.

    The controller kernels (numba) compiled or loaded, before the loop starts and never
    inside a control period (activate is refused until they are); then the first
    Pinocchio calls and one dry step at the machine's home, then reset (caches, lazy
    set-up). ``files`` are those the controller is built on; ``logger`` the node's.
    """
    warm_up()        # compile or load the controller kernels (numba): never in a period
    logger.info(f'controller kernels ready ({first_warm_up_s():.2f} s to '
                'compile or load them in this process)')
    machine = files.machine
    q = np.clip(np.zeros(3), machine.q_lower, machine.q_upper)
    p = np.full(6, 5e6)                          # Pa: any plausible chamber pressure
    files.rigid.mass_matrix(q)
    files.rigid.gravity(q)
    control.warm_up(q, p)


def configured_message(p: ControllerParameters, files: MachineFiles, use_sim_time: bool
                       ) -> str:
    """Return the line configure logs: what runs, on which files and clock."""
    return (f"configured: controller {p.controller}, {p.rate_hz:g} Hz, step on "
            f"{p.trigger}, stale_timeout {p.stale_timeout * 1e3:g} ms, machine "
            f"{files.machine_path}, urdf {files.urdf_path}, "
            f"{'simulated' if use_sim_time else 'system'} clock, {deadband_text(p, files)}, "
            f"joints {list(p.joints)}, stamps from {p.stamp_source}")


def clock_warning(p: ControllerParameters, use_sim_time: bool) -> str | None:
    """Return the warning configure logs for ``trigger`` samples under /clock, else None.

    The samples come with stamps ahead of the /clock the step reads: the step would pair a
    reference with a measurement a sample period newer.
    """
    if p.trigger != 'samples' or not use_sim_time:
        return None
    return ('trigger samples is meant for the system clock; under use_sim_time the step '
            'pairs the reference of the last /clock with newer samples (use trigger timer)')


def deadband_text(p: ControllerParameters, files: MachineFiles) -> str:
    """Return the configure line's words on the deadband the controller compensates."""
    h = files.machine.hydraulics
    if h.deadband_valves_V is not None:
        values = ', '.join(f'{v:g}' for v in h.deadband_valves_V)
        return f'valve deadbands [{values}] V (measured, per valve, from the machine file)'
    return (f"valve deadband {h.deadband_V:g} V "
            f"({'measured' if p.commissioned else 'from the machine file'})")


def parameter_change(parameters: Sequence[Parameter], use_sim_time: bool,
                     current_gains: Any) -> tuple[Any, str | None]:
    """Judge a parameter change at run time: ``(new gains or None, refusal or None)``.

    use_sim_time is fixed at start; a change of ``gains.*`` is validated against the
    gains' rules (the node applies it at its next control step).
    """
    for p in parameters:
        if p.name == 'use_sim_time' and bool(p.value) != use_sim_time:
            return None, ("use_sim_time is fixed at start (like rate_hz): the loop's clock "
                          "cannot change under a running controller; restart the node "
                          "with it")
    changes = {p.name[len(GAINS_PREFIX):]: p.value for p in parameters
               if p.name.startswith(GAINS_PREFIX)}
    if not changes:
        return None, None
    try:
        return build_dataclass(type(current_gains), GAINS_PREFIX,
                               {**dataclasses.asdict(current_gains), **changes}), None
    except ParameterError as exc:
        return None, str(exc)


def set_parameters_callback(node: Node, control: ControlLoop
                            ) -> Callable[[list[Parameter]], SetParametersResult]:
    """Return ``node``'s on-set-parameters callback (:func:`parameter_change` on each change).

    It refuses use_sim_time at run time, and hands a valid change of gains to ``control``:
    the next control step applies it, keeping the learned state where it still means
    something.
    """
    def on_set_parameters(parameters: list[Parameter]) -> SetParametersResult:
        gains, refusal = parameter_change(parameters, use_sim_time(node),
                                          control.pending_gains or control.gains)
        if refusal is not None:
            return SetParametersResult(successful=False, reason=refusal)
        if gains is not None:
            control.request_gains(gains)
        return SetParametersResult(successful=True)
    return on_set_parameters
