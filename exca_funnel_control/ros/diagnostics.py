# SPDX-License-Identifier: Apache-2.0
"""What ``funnel_controller`` says on /diagnostics: its three tasks and their key/values.

The tasks (``<node>: inputs``, ``<node>: control``, ``<node>: timing``) and each key are
listed in docs/ros_interface.md. The control task's ``state`` is the Supervisor's state
(:mod:`exca_funnel_control.safety.supervisor`). :class:`ControllerStatus` holds each task's
level and message, :class:`StatusValues` reads the key/values off the node's parts at each
publication.
"""
from __future__ import annotations

from collections.abc import Callable, Mapping
import dataclasses
from typing import Any

from rclpy.node import Node

from exca_funnel_control.ros.inputs import ControllerInputs
from exca_funnel_control.ros.outputs import ValveCommands
from exca_funnel_control.ros.parameters import ControllerParameters
from exca_funnel_control.ros.reporter import DiagnosticsReporter, format_vector, Level
from exca_funnel_control.safety.control_loop import ControlLoop
from exca_funnel_control.safety.supervisor import Supervisor

#: the diagnostic tasks, published as ``<fully qualified node name>: <task>``
TASKS = ('inputs', 'control', 'timing')


class ControllerStatus:
    """The three statuses of the controller (any thread may update them)."""

    def __init__(self, node: Node, hardware_id: str,
                 values: Callable[[], Mapping[str, Any]], callback_group: Any) -> None:
        self._reporter = DiagnosticsReporter(node, hardware_id, values, tasks=TASKS,
                                             callback_group=callback_group)

    def control(self, level: Level, message: str) -> None:
        """Set the control task's status (the Supervisor's state and what it does)."""
        self._reporter.update(level, message, 'control')

    def timing(self, level: Level, message: str) -> None:
        self._reporter.update(level, message, 'timing')

    def lifecycle(self, message: str) -> None:
        """Not active: no task is OK (the node commands nothing)."""
        for task in TASKS:
            self._reporter.update(Level.WARN, message, task)

    def inputs(self, problem: str | None) -> None:
        """Set the inputs task's status: OK with no problem, else WARN.

        The node judges them in WAITING and RUNNING; a fault's ERROR is the control task's.
        """
        if problem is None:
            self._reporter.update(Level.OK, 'inputs valid', 'inputs')
        else:
            self._reporter.update(Level.WARN, problem, 'inputs')

    def publish(self) -> None:
        """Publish the statuses now, with fresh values."""
        self._reporter.publish()


@dataclasses.dataclass
class LoopCounters:
    """What the loop counts for the statuses."""

    compute_s: float = 0.0         # the last step's compute time (s)
    compute_max_s: float = 0.0     # the longest so far (s)
    late_ticks: int = 0
    rejected: int = 0              # messages rejected (inputs, trajectories)
    gains_change: str = ''         # what the last run-time gains change kept


def _age(t: float, since: float | None, fmt: str = '.3f') -> str:
    return 'none' if since is None else format(t - since, fmt)


def diagnostic_values(*, t: float, params: ControllerParameters, sup: Supervisor,
                      lifecycle: str, inputs: ControllerInputs, deadband_V: float | None,
                      trajectory: Any,
                      u: Any, counters: LoopCounters, tick_age_s: float | None,
                      phase_moves: int | None,
                      learned: dict[str, Any] | None = None) -> dict[str, dict[str, str]]:
    """Return the key/values of each task at node-clock time ``t`` (s).

    Reads only, except the delay minimum it takes from the joint stream. ``trajectory`` is the
    running reference (or None); ``tick_age_s`` the wall time since the last tick;
    ``phase_moves`` the tick phase lock's moves (None: off); ``learned`` the controller's
    ``learned_state()`` (C1, C2, C3: the adapted deadbands, flow gains and load tare, per
    joint), shown on the control status.
    """
    ages = {f"{inp.topic.strip('/')}_age_s": 'none' if inp.age(t) is None
            else f'{inp.age(t):.3f}' for inp in (inputs.joints, inputs.pressure_stream)}
    delay = inputs.joints.take_delay_min()
    return {
        'inputs': {
            'emergency_stop': str(sup.estop_pressed).lower(),
            'estop_heartbeat_age_s': _age(t, inputs.estop_rx_s),
            'estop_heartbeat_timeout_s': f'{params.estop_heartbeat_timeout:g}',
            **ages, 'joint_states_delay_s': 'none' if delay is None else f'{delay:.4f}',
            'stamp_source': params.stamp_source, 'joints': ','.join(params.joints),
            'rejected_messages': str(counters.rejected)},
        'control': {
            'state': sup.state.value, 'lifecycle': lifecycle,
            'controller': params.controller,
            'deadband_V': '' if deadband_V is None else f'{deadband_V:g}',
            'deadband_source': 'measured' if params.commissioned else 'machine file',
            'fault': sup.fault or '',
            'valve_voltages_V': format_vector(u, 3),
            'trajectory_end_s': '' if trajectory is None else f'{trajectory.end_time:.3f}',
            'reference_clamps': '0' if trajectory is None else str(trajectory.clamps),
            'valve_command_publishers': str(inputs.other_commanders + 1),
            'last_gains_change': counters.gains_change,
            **{key: format_vector(v, 4) for key, v in (learned or {}).items()}},
        'timing': {
            'rate_hz': f'{params.rate_hz:g}', 'trigger': params.trigger,
            'last_tick_age_ms': 'none' if tick_age_s is None else f'{tick_age_s * 1e3:.1f}',
            'step_compute_time_ms': f'{counters.compute_s * 1e3:.3f}',
            'step_compute_time_max_ms': f'{counters.compute_max_s * 1e3:.3f}',
            'late_ticks': str(counters.late_ticks),
            'tick_phase_moves': 'off' if phase_moves is None else str(phase_moves)}}


class StatusValues:
    """The key/values of the three tasks, read off the node's parts at each publication.

    Called from any thread (the periodic status is the safety thread's): reads only, except
    the delay minimum it takes (:func:`diagnostic_values`).

    Parameters
    ----------
    now
        The node clock's time (s).
    lifecycle_state
        The node's lifecycle state's label.

    Attributes
    ----------
    deadband_V
        The deadband (V) of the machine configure loaded (None until configure).
    loop
        The loop driver (``loop_driver.py``: its counters, its tick age, its phase lock).
        The driver reports on the statuses these values go with, so the node sets it once
        the driver exists.
    """

    def __init__(self, *, now: Callable[[], float], lifecycle_state: Callable[[], str],
                 params: ControllerParameters, sup: Supervisor, inputs: ControllerInputs,
                 control: ControlLoop, valves: ValveCommands) -> None:
        self._now = now
        self._lifecycle_state = lifecycle_state
        self._params = params
        self._sup = sup
        self._in = inputs
        self._control = control
        self._valves = valves
        self.deadband_V: float | None = None
        self.loop: Any = None

    def by_task(self) -> dict[str, dict[str, str]]:
        """Return the key/values of each task (the statuses' ``values``)."""
        loop = self.loop
        phase_lock = loop.phase_lock
        return diagnostic_values(
            t=self._now(), params=self._params, sup=self._sup,
            lifecycle=self._lifecycle_state(), inputs=self._in, deadband_V=self.deadband_V,
            trajectory=self._control.trajectory, u=self._valves.u,
            counters=loop.counters, tick_age_s=loop.tick_age_s(),
            phase_moves=None if phase_lock is None else phase_lock.moves,
            learned=self._learned())

    def _learned(self) -> dict[str, Any]:
        """Return the controller's ``learned_state()``, or nothing (PID, before configure)."""
        learned = getattr(self._control.controller, 'learned_state', None)
        return learned() if callable(learned) else {}

    def flat(self) -> dict[str, str]:
        """Return every task's key/values in one mapping (for tests and tools)."""
        return {k: v for values in self.by_task().values() for k, v in values.items()}
