# SPDX-License-Identifier: Apache-2.0
"""ROS 2 node ``funnel_controller``: runs a core controller on the ROS contract.

The node converts messages to arrays and back, owns the timer, the parameters, the QoS
and the logging; the control law is :mod:`exca_funnel_control.control.factory` and the
reference :mod:`exca_funnel_control.reference.trajectory`. Topics, parameters and behaviour are
listed in ``docs/ros_interface.md``.

It is a managed (lifecycle) node, as ros2_control's controllers are::

    unconfigured --configure--> inactive --activate--> active --deactivate--> inactive
    inactive --cleanup--> unconfigured;  any --shutdown--> finalized

``configure`` loads the machine file, the URDF and the gains, checks the bridge mapping
and warms up (the first Pinocchio calls, one dry controller step); unconfigured and
inactive it commands nothing (it has no /valve_voltages publisher then, so it does not
count as a commander). ``activate`` arms it; ``deactivate`` publishes 0 V once, then
stays silent. ``autostart`` configures and activates at start (simulation, demos).

Every state decision (WAITING, RUNNING, FAULT, the e-stop latch, when ``~/reset`` is
accepted) is the Supervisor's (:mod:`exca_funnel_control.safety.supervisor`, its table and
latch rule); the controller, its gains and their change, the reference and each step's
command are the ControlLoop's (:mod:`exca_funnel_control.safety.control_loop`). The node
feeds them events and does what they answer. The parameters are
:mod:`~exca_funnel_control.ros.parameters`, the input rules
:mod:`~exca_funnel_control.ros.inputs` (on :mod:`exca_funnel_control.safety.monitor`,
table: docs/faults.md), the statuses :mod:`~exca_funnel_control.ros.diagnostics`, the plot
topics :mod:`~exca_funnel_control.ros.outputs`.

Threads. The main thread runs the control loop, the inputs, the trajectory, the
parameters and the lifecycle services. The e-stop, ``~/reset`` and the periodic status
are in :attr:`FunnelControllerNode.safety_callback_group`, which ``run_node`` runs in a
thread of its own (:class:`~exca_funnel_control.ros.common.SafetyThread`), so an e-stop
acts while the main thread is busy (a long trajectory). A third thread, the loop
watchdog, says ERROR when the loop has not ticked for two periods and fails safe when it
has not for ``stale_timeout``. ``_command_lock`` orders every valve command against the
fault latch: once an e-stop (or any fault) has published 0 V, no step's command follows
it. ``~/reset`` only asks; the next tick re-arms (the control state has one writer).
"""
from __future__ import annotations

from collections.abc import Callable
import dataclasses
import functools
import gc
import sys
import threading
import time
import traceback
from typing import Any

import numpy as np
from numpy.typing import NDArray
from rcl_interfaces.msg import SetParametersResult
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from std_msgs.msg import Bool, Float64MultiArray
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory

from exca_funnel_control.control.factory import make_controller
from exca_funnel_control.control.kernels import first_warm_up_s, warm_up
from exca_funnel_control.model.params import ParameterError
from exca_funnel_control.model.types import Controller, ControllerInput
from exca_funnel_control.reference.trajectory import TrajectoryError
from exca_funnel_control.ros import joint_trajectory
from exca_funnel_control.ros.common import (
    ESTOP_QOS,
    format_vector,
    Level,
    MessageError,
    now_seconds,
    QUIET_SUBSCRIPTION,
    RELIABLE_QOS,
    run_node,
    SENSOR_QOS,
)
from exca_funnel_control.ros.diagnostics import ControllerStatus, diagnostic_values, LoopCounters
from exca_funnel_control.ros.inputs import ControllerInputs, InputRejected
from exca_funnel_control.ros.outputs import PlotPublishers, SIGNAL_TOPICS, ValveCommands
from exca_funnel_control.ros.parameters import (
    check_mapping,
    configured_message,
    declare_controller_parameters,
    load_files,
    parameter_change,
)
from exca_funnel_control.safety.control_loop import ControlLoop
from exca_funnel_control.safety.loop_watchdog import LoopWatch, WatchdogThread
from exca_funnel_control.safety.monitor import ValveWatchdog
from exca_funnel_control.safety.phase_lock import TickPhaseLock
from exca_funnel_control.safety.supervisor import Command, State, Supervisor

#: SIGNAL_TOPICS: the plot topics' field rule, importable from here as before
__all__ = ['FunnelControllerNode', 'main', 'NODE_NAME', 'SIGNAL_TOPICS']

FloatArray = NDArray[np.float64]
ControllerFactory = Callable[..., Controller]

NODE_NAME = 'funnel_controller'
#: how often (s) the node counts the other publishers of its valve commands: a second
#: commander is a set-up error, found within this (plus DDS discovery) rather than at
#: every tick's cost
COMMANDERS_CHECK_S = 0.1
#: how long (s) deactivate waits for the subscribers to acknowledge its 0 V before the
#: valve publisher is destroyed
DEACTIVATE_ACK_S = 0.2


def _callback(what: str) -> Callable[[Callable[..., None]], Callable[..., None]]:
    """Wrap a subscription or timer callback: an exception goes to the fail-safe, never out."""
    def wrap(method: Callable[..., None]) -> Callable[..., None]:
        @functools.wraps(method)
        def guarded(self: "FunnelControllerNode", *args: Any) -> None:
            try:
                method(self, *args)
            except Exception as exc:  # noqa: BLE001 - a callback must not raise into rclpy
                self._internal_error(what, exc)
        return guarded
    return wrap


def _transition(what: str) -> Callable[[Callable[..., TransitionCallbackReturn]],
                                       Callable[..., TransitionCallbackReturn]]:
    """Wrap a lifecycle transition.

    A ParameterError or any exception is logged with the reason and fails the transition (rclpy
    would turn it into ERROR without a word).
    """
    def wrap(method: Callable[..., TransitionCallbackReturn]
             ) -> Callable[..., TransitionCallbackReturn]:
        @functools.wraps(method)
        def guarded(self: "FunnelControllerNode", state: LifecycleState
                    ) -> TransitionCallbackReturn:
            try:
                result = method(self, state)
            except (ParameterError, ValueError, OSError) as exc:
                self._transition_error = f'{what} failed: {exc}'
                self.get_logger().error(self._transition_error)
                return TransitionCallbackReturn.FAILURE
            except Exception as exc:  # noqa: BLE001 - reported, then the transition fails
                self._transition_error = f'{what} failed: {exc!r}'
                self.get_logger().error(f'{self._transition_error}\n{traceback.format_exc()}')
                return TransitionCallbackReturn.ERROR
            if result == TransitionCallbackReturn.SUCCESS:
                self._transition_error = None
            return result
        return guarded
    return wrap


class FunnelControllerNode(LifecycleNode):
    """The ``funnel_controller`` node; see the module docstring and docs/ros_interface.md.

    Parameters
    ----------
    controller_factory
        Builds the core controller, called like
        :func:`exca_funnel_control.control.factory.make_controller` (the default); tests pass
        a double here.
    **node_kwargs
        Passed to ``rclpy.lifecycle.LifecycleNode`` (``context``, ``parameter_overrides``,
        ...).

    Raises
    ------
    ParameterError, rclpy.exceptions.ParameterException
        A parameter breaks its rule; with ``autostart``, also when configure or activate
        fails (the message says why).
    """

    def __init__(self, *, controller_factory: ControllerFactory | None = None,
                 freeze_gc: bool = False, **node_kwargs: Any) -> None:
        super().__init__(NODE_NAME, **node_kwargs)
        self._factory = controller_factory or make_controller
        # the executable's process only (main): a frozen heap is process-wide
        self._freeze_gc = freeze_gc
        self._transition_error: str | None = None
        try:
            self._declare_parameters()
        except BaseException:
            # a refused parameter: take the half-built node's entities down here, not in a
            # later garbage collection, where rclpy's destroy can wait for ever
            super().destroy_node()
            raise
        self._period = 1.0 / self._params.rate_hz
        # the safety path: e-stop, reset and the periodic status run here, in a thread of
        # their own under run_node (see the module docstring)
        self.safety_callback_group = MutuallyExclusiveCallbackGroup()
        self._command_lock = threading.RLock()
        self._machine: Any = None
        # every state decision: WAITING, RUNNING, FAULT, the e-stop and the reset latch
        self._sup = Supervisor()
        # the controller, its gains, its reference and its step
        self._control = ControlLoop(self._sup, self._params.gains, self._period,
                                    time.perf_counter)
        self._in = ControllerInputs(self._params)
        self._t_last_tick: float | None = None
        self._tick_wall: float | None = None  # time.monotonic() of the last tick
        self._loop = LoopWatch(self._period, self._params.stale_timeout, self._use_sim_time())
        self._step_armed = False             # trigger samples: a tick wants a step
        self._t_armed = 0.0                  # ... armed at this node-clock time
        self._new_joints = self._new_pressures = False   # ... and these came since it
        self._counters = LoopCounters()
        self._timer: Any = None
        self._phase_lock: TickPhaseLock | None = None
        self._valves = ValveCommands(self)
        self._commanders_every = max(1, round(COMMANDERS_CHECK_S * self._params.rate_hz))
        self._commanders_countdown = 0
        self._plots: PlotPublishers | None = None
        self._inputs: list[Any] = []         # what configure creates and cleanup destroys

        self._status = ControllerStatus(self, self._params.hardware_id, self._diagnostic_values,
                                        self.safety_callback_group)
        self._status.lifecycle('unconfigured: call configure, then activate (or start with '
                               'autostart:=true)')
        # the operator's path exists in every state: the e-stop's value decides whether
        # activate may arm, and ~/reset answers why it cannot
        self.create_subscription(Bool, 'emergency_stop', self._on_emergency_stop, ESTOP_QOS,
                                 event_callbacks=QUIET_SUBSCRIPTION,
                                 callback_group=self.safety_callback_group)
        self.create_service(Trigger, '~/reset', self._on_reset,
                            callback_group=self.safety_callback_group)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self._watchdog = WatchdogThread(self._period, self._check_loop, self._watchdog_error,
                                        name=f'{NODE_NAME}_watchdog')
        if self._params.autostart:
            for step in (self.trigger_configure, self.trigger_activate):
                if step() != TransitionCallbackReturn.SUCCESS:
                    self.destroy_node()     # as for a refused parameter above
                    raise ParameterError(self._transition_error or
                                         f'autostart: {step.__name__} failed')

    # ------------------------------------------------------------------ parameters
    def _declare_parameters(self) -> None:
        """Declare every parameter (cheap: loading the files is configure's work)."""
        self._params = declare_controller_parameters(self)

    def _build_controller(self, gains: Any) -> Controller:
        return self._factory(self._params.controller, machine=self._machine, rigid=self._rigid,
                             gains_overrides=dataclasses.asdict(gains))

    def _use_sim_time(self) -> bool:
        return bool(self.get_parameter('use_sim_time').value)

    def _on_set_parameters(self, parameters: list[Parameter]) -> SetParametersResult:
        """Refuse use_sim_time at run time.

        Validate a change of gains (the next control step applies it, keeping the learned state
        where it still means something).
        """
        gains, refusal = parameter_change(parameters, self._use_sim_time(),
                                          self._control.pending_gains or self._control.gains)
        if refusal is not None:
            return SetParametersResult(successful=False, reason=refusal)
        if gains is not None:
            self._control.request_gains(gains)
        return SetParametersResult(successful=True)

    # ------------------------------------------------------------------ lifecycle
    @_transition('configure')
    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Load the machine, the URDF and the gains, check the mapping, create inputs and outputs.

        The inputs and the plot publishers; then warm up (first Pinocchio calls, one dry step).
        """
        mapping = check_mapping(self._params)
        self._valves.factor = mapping.valve_factor
        files = load_files(self._params)
        self._rigid = files.rigid
        self._machine = machine = files.machine
        self._control.configure(self._params.controller, self._build_controller,
                                machine.hydraulics.u_max_V, ValveWatchdog(self._params.monitor))
        if self._factory is make_controller:      # a test's double has nothing to warm
            self._prepare_controller()
        self._in.configure(machine.q_lower, machine.q_upper, mapping.pressure_index)
        if self._params.publish_signals:
            self._plots = PlotPublishers(self)
        self._inputs = [
            self.create_subscription(JointState, 'joint_states', self._on_joint_states,
                                     SENSOR_QOS, event_callbacks=QUIET_SUBSCRIPTION),
            self.create_subscription(Float64MultiArray, 'cylinder_pressures',
                                     self._on_pressures, SENSOR_QOS,
                                     event_callbacks=QUIET_SUBSCRIPTION),
            # raw: _on_trajectory judges the size before the message is converted (a
            # 200,000-point one would hold the interpreter, the e-stop's thread too, for s)
            self.create_subscription(JointTrajectory, '~/joint_trajectory',
                                     self._on_trajectory, RELIABLE_QOS, raw=True)]
        if self._params.trigger == 'samples' and self._use_sim_time():
            # the samples come with stamps ahead of the /clock the step reads: the step
            # would pair a reference with a measurement a sample period newer
            self.get_logger().warn('trigger samples is meant for the system clock; under '
                                   'use_sim_time the step pairs the reference of the last '
                                   '/clock with newer samples (use trigger timer)')
        self._sup.configure()
        self.get_logger().info(configured_message(self._params, files, self._use_sim_time()))
        if self._freeze_gc:
            self._freeze_heap()
        self._status.lifecycle('inactive: configured, not commanding (call activate)')
        return TransitionCallbackReturn.SUCCESS

    def _prepare_controller(self) -> None:
        """Everything the first real step must not pay for, done at configure.

        The controller kernels (numba) compiled or loaded, before the loop starts and
        never inside a control period (activate is refused until they are); then the
        first Pinocchio calls and one dry step at the machine's home, then reset
        (caches, lazy set-up).
        """
        assert self._machine is not None
        warm_up()        # compile or load the controller kernels (numba): never in a period
        self.get_logger().info(f'controller kernels ready ({first_warm_up_s():.2f} s to '
                               'compile or load them in this process)')
        q = np.clip(np.zeros(3), self._machine.q_lower, self._machine.q_upper)
        p = np.full(6, 5e6)                          # Pa: any plausible chamber pressure
        self._rigid.mass_matrix(q)
        self._rigid.gravity(q)
        self._control.warm_up(q, p)

    @_transition('activate')
    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Arm: WAITING until the inputs are valid, then hold the first valid position."""
        with self._command_lock:
            if self._factory is make_controller and first_warm_up_s() is None:
                refusal = 'the controller kernels are not compiled: configure first'
            else:
                refusal = self._sup.activate()
            if refusal is not None:
                self._transition_error = refusal
                self.get_logger().error(refusal)
                return TransitionCallbackReturn.FAILURE
            self._control.activate()
            self._t_last_tick = self._tick_wall = None
            self._loop.silent = False
            self._step_armed = False
            self._in.valve_topic = self._valves.open()
            self._in.other_commanders = 0
            self._commanders_countdown = 0
            self._timer = self.create_timer(self._period, self._on_tick)
            # trigger samples on the system clock: keep the tick between two samples
            locked = self._params.trigger == 'samples' and not self._use_sim_time()
            self._phase_lock = TickPhaseLock(self._period) if locked else None
        result = super().on_activate(state)          # enables the lifecycle publishers
        t = now_seconds(self)
        self._status.control(Level.WARN, self._waiting_message(t))
        self._status.timing(Level.OK, f'loop at {self._params.rate_hz:g} Hz')
        self.get_logger().info('activated: holds the first valid position, then follows '
                               'trajectories')
        return result

    @_transition('deactivate')
    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        """0 V once, then silence (no timer, no valve publisher)."""
        self._disarm('deactivated')
        result = super().on_deactivate(state)
        self._status.lifecycle('inactive: deactivated, not commanding (call activate)')
        return result

    def _disarm(self, why: str) -> None:
        """Stop the loop, publish 0 V once and let the valve publisher go."""
        with self._command_lock:
            self._sup.deactivate()
            if self._timer is not None:
                self.destroy_timer(self._timer)
                self._timer = None
            publisher = self._valves.close()
        if publisher is not None:
            self._valves.destroy(publisher, DEACTIVATE_ACK_S)
            self.get_logger().info(f'{why}: valves at 0 V, no further commands')

    @_transition('cleanup')
    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Release what configure made."""
        self._release()
        self._status.lifecycle('unconfigured: cleaned up (call configure)')
        return TransitionCallbackReturn.SUCCESS

    def _freeze_heap(self) -> None:
        """Collect once and move every object alive now out of the collector's reach.

        The heap after configure (numba, Pinocchio, rclpy: about 130,000 objects) made
        each full collection take about 0.1 s, with the GIL held: eleven control periods,
        and the e-stop's thread waiting too. Frozen (``gc.freeze``), they are never
        scanned again, and a full collection of what is allocated later takes
        microseconds (docs/ros_interface.md, "Threads").
        """
        gc.collect()
        gc.freeze()
        self.get_logger().info(f'garbage collector: {gc.get_freeze_count()} objects frozen '
                               'after configure')

    def _release(self) -> None:
        if self._freeze_gc:
            gc.unfreeze()       # configure freezes again
        for sub in self._inputs:
            self.destroy_subscription(sub)
        self._inputs = []
        if self._plots is not None:
            self._plots.destroy()
            self._plots = None
        self._control.release()
        self._sup.release()

    @_transition('shutdown')
    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        """From any state: 0 V once if active, then release everything."""
        if self._sup.active:
            self._disarm('shutting down')
            super().on_deactivate(state)
        self._release()
        self._status.lifecycle('finalized: shut down')
        return TransitionCallbackReturn.SUCCESS

    def on_error(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Handle a transition that raised: 0 V if armed, release, go back to unconfigured."""
        try:
            if self._sup.active:
                self._disarm('error in a transition')
            self._release()
        except Exception as exc:  # noqa: BLE001 - on_error must answer
            self.get_logger().error(f'on_error: {exc!r}')
        self._status.lifecycle(f'unconfigured after an error: {self._transition_error}')
        return TransitionCallbackReturn.SUCCESS

    def lifecycle_state(self) -> str:
        """Return the current lifecycle state's label (unconfigured, inactive, active, ...)."""
        return self._state_machine.current_state[1]

    def stop(self) -> None:
        """Stop at the executable's exit (run_node).

        The shutdown transition, so an armed controller's last word is 0 V.
        """
        self._watchdog.stop()
        if self.lifecycle_state() not in ('finalized',):
            self.trigger_shutdown()

    def destroy_node(self) -> None:
        self._watchdog.stop()
        super().destroy_node()

    # ------------------------------------------------------------------ status
    # ------------------------------------------------------------------ inputs
    @_callback('/joint_states')
    def _on_joint_states(self, msg: JointState) -> None:
        t = now_seconds(self)
        try:
            fresh = self._in.joint_state(t, msg, self._use_sim_time())
        except InputRejected as exc:
            self._reject_input(exc)
            return
        if fresh:                        # a repeated stamp is the same sample again
            self._new_joints = True
            if self._phase_lock is not None:
                self._phase_lock.on_sample(self._in.t_sample)
            self._step_on_samples(t)

    @_callback('/cylinder_pressures')
    def _on_pressures(self, msg: Float64MultiArray) -> None:
        t = now_seconds(self)
        try:
            self._in.pressure_sample(t, msg, self._use_sim_time())
        except InputRejected as exc:
            self._reject_input(exc)
            return
        self._new_pressures = True
        self._step_on_samples(t)

    def _step_on_samples(self, t: float) -> None:
        """Trigger samples: run the armed step once a joint and a pressure sample have arrived.

        Both since the tick (the bridge's pair, whichever comes second).
        """
        if self._step_armed and self._new_joints and self._new_pressures:
            self._step_armed = False
            if self._sup.running:
                self._step(t)
                if self._phase_lock is not None:
                    self._set_timer_period(self._phase_lock.on_step(self._t_armed, t))

    def _reject_input(self, exc: InputRejected) -> None:
        self._counters.rejected += 1
        self._enter_fault(f'invalid {exc.topic}: {exc}')

    @_callback('/emergency_stop')
    def _on_emergency_stop(self, msg: Bool) -> None:
        """Take an /emergency_stop message on the safety thread.

        True publishes 0 V itself and latches, whatever the main thread is doing; either value
        feeds the heartbeat (estop_heartbeat_timeout).
        """
        self._in.estop_rx_s = now_seconds(self)
        pressed = bool(msg.data)
        with self._command_lock:
            outcome = self._sup.emergency_stop(pressed)
            if outcome.publish_zero:
                self._step_armed = False
                self._publish_command(np.zeros(3))
            if outcome.latched:
                self._fault_latched(self._sup.fault or '')

    def _input_problem(self, t: float, detail: bool = True) -> str | None:
        return self._in.problem(t, detail)

    def _count_commanders(self, now: bool = False) -> None:
        """Count the other publishers of the valve commands (a graph query, about 15 µs).

        Every ``COMMANDERS_CHECK_S``, or at once with ``now``.
        """
        self._commanders_countdown -= 1
        if now or self._commanders_countdown <= 0:
            self._commanders_countdown = self._commanders_every
            self._in.other_commanders = self.count_publishers(self._in.valve_topic) - 1

    def _waiting_message(self, t: float) -> str:
        clock = ' and /clock' if self._use_sim_time() and t == 0.0 else ''
        return f'waiting for valid inputs{clock}: {self._input_problem(t, detail=False)}'

    # ------------------------------------------------------------------ trajectory, reset
    @_callback('~/joint_trajectory')
    def _on_trajectory(self, msg: JointTrajectory) -> None:
        t = now_seconds(self)
        log = self.get_logger()
        refusal = self._sup.trajectory_refusal(self.lifecycle_state())
        if refusal is not None:
            log.warn(f'trajectory rejected: {refusal}')
            return
        # RUNNING has a reference to blend from and to keep on a rejection; WAITING not
        waiting = self._sup.state is State.WAITING
        goes_on = '' if waiting else '; the running one goes on'
        # the size, the duration and the start stamp first: they cost nothing, and a
        # trajectory too large is told so, not that the inputs went stale meanwhile
        m = self._machine
        limits = self._params.monitor.trajectory_limits(m.q_lower, m.q_upper)
        try:
            msg = joint_trajectory.screen(msg, t, limits)
        except TrajectoryError as exc:
            self._counters.rejected += 1
            log.warn(f'trajectory rejected: {exc}{goes_on}')
            return
        problem = self._input_problem(t)
        if problem is not None:
            log.warn(f'trajectory rejected: inputs not valid: {problem}')
            return
        assert self._in.q is not None
        try:
            new, spliced = joint_trajectory.build(
                msg, t, self._in.q, None if waiting else self._control.trajectory, m.q_lower,
                m.q_upper, self._params.joints, limits, self._params.min_blend_time)
        except (MessageError, TrajectoryError) as exc:
            self._counters.rejected += 1
            log.warn(f'trajectory rejected: {exc}{goes_on}')
            return
        with self._command_lock:
            rearm, refusal = self._sup.trajectory_accepted()
        if refusal is not None:
            log.warn(refusal)
            return
        if rearm is not None:
            self._control.rearm(t, self._in.q)
            self._log_running(rearm)
        # the funnel's time starts with the trajectory: at its stamp when that lies ahead
        # (until then the funnel stays at its opening width F(0))
        self._control.follow(spliced, max(t, new.start_time))
        log.info(f'trajectory accepted: {len(msg.points)} points, reaches '
                 f'{format_vector(new.final_position)} rad at t = {spliced.end_time:.3f} s '
                 f'(in {spliced.end_time - t:.3f} s)')

    def _on_reset(self, request: Trigger.Request, response: Trigger.Response
                  ) -> Trigger.Response:
        try:
            t = now_seconds(self)
            problem = self._input_problem(t)
            # the safety thread only asks: the next tick re-arms (one writer of the
            # control state), unless an e-stop comes first
            with self._command_lock:
                refusal = self._sup.request_reset(
                    self.lifecycle_state(), problem,
                    self._in.reset_wait() if problem is None else None)
            response.success = refusal is None
            if refusal is not None:
                response.message = refusal
            else:
                response.message = (f'reset: holding {format_vector(self._in.q)} rad from the '
                                    'next control tick')
        except Exception as exc:  # noqa: BLE001 - a service callback must not raise
            self._internal_error('~/reset', exc)
            response.success = False
            response.message = f'internal error: {exc}'
        if response.success:
            self.get_logger().info(f'~/reset: {response.message}')
        else:
            self.get_logger().warn(f'~/reset refused: {response.message}')
        return response

    def _log_running(self, why: str) -> None:
        self.get_logger().info(f'running ({why}): holding {format_vector(self._in.q)} rad')

    # ------------------------------------------------------------------ control loop
    @_callback('control loop')
    def _on_tick(self) -> None:
        if not self._sup.active:
            return
        t = now_seconds(self)
        self._tick_wall = time.monotonic()
        if self._loop.resumed():
            # the first tick after the watchdog's ERROR: the statuses say the state again
            self._status.timing(Level.OK, f'loop at {self._params.rate_hz:g} Hz')
            if self._sup.fault is not None:
                self._status.control(Level.ERROR, f'fault (0 V): {self._sup.fault}')
        if self._phase_lock is not None:
            self._set_timer_period(self._phase_lock.on_tick())
        if self._t_last_tick is not None and t < self._t_last_tick:
            self._clock_jumped_back(t)
        if self._loop_was_late(t):
            return
        self._tick(t)
        self._count_commanders()        # after the command is out: the next tick judges it

    def _tick(self, t: float) -> None:
        """Run the Supervisor's decision on this tick, then its 0 V, its step or its arming."""
        if self._sup.wants_fresh_inputs:
            self._count_commanders(now=True)    # a fresh count before any re-arm
        with self._command_lock:
            decision = self._control.tick(t, self._in.q, lambda: self._input_problem(t))
        for warning in decision.warnings:
            self.get_logger().warn(warning)
        if decision.rearm is not None:
            self._log_running(decision.rearm)
        if decision.latched is not None:
            with self._command_lock:
                self._step_armed = False
                self._publish_command(np.zeros(3))
            self._fault_latched(decision.latched)
        if decision.command is Command.ZERO:
            if self._sup.state is State.WAITING:
                self._status.inputs(self._input_problem(t, detail=False))
                self._publish_command(np.zeros(3))
                self._status.control(Level.WARN, self._waiting_message(t))
            else:
                self._publish_command(np.zeros(3))
            return
        if decision.command is Command.NOTHING:
            return
        self._status.inputs(None)
        if self._params.trigger == 'timer':
            self._step(t)
        else:
            # the step runs once the next joint and pressure samples are in (within one
            # sample period); a stream that stops is judged stale by a later tick as usual
            self._step_armed = True
            self._t_armed = t
            self._new_joints = self._new_pressures = False

    def _set_timer_period(self, period_s: float | None) -> None:
        """Change the timer's period (the tick phase lock's move and its undo).

        Rcl keeps the next call time, so the change acts from the tick after next.
        """
        if period_s is not None:
            self._timer.timer_period_ns = int(round(period_s * 1e9))

    def _clock_jumped_back(self, t: float) -> None:
        """Forget the old time line: a simulated clock restarted.

        Every time held is from the old time line.
        """
        self._enter_fault(f'the clock jumped back from {self._t_last_tick:.3f} s to '
                          f'{t:.3f} s')
        self._in.clear()
        self._t_last_tick = None
        self._control.forget_last_step()

    def _loop_was_late(self, t: float) -> bool:
        """Return True when this tick comes late (the late-tick rule, loop_watchdog.py).

        A fault said before anything is commanded. The inputs are not judged on this tick, whose
        callbacks are still queued behind it: the reason is the loop's, not the sensors'.
        """
        last, self._t_last_tick = self._t_last_tick, t
        late = self._loop.late(last, t)
        if late is None:
            return False
        self._counters.late_ticks += 1
        self._enter_fault(late)
        return True

    def _watchdog_error(self, exc: Exception) -> bool:
        if not self.context.ok():
            return False
        self.get_logger().error(f'loop watchdog: {exc!r}', throttle_duration_sec=10.0)
        return True

    def _check_loop(self, now: float) -> None:
        """Run the watchdog thread's check (``now``: time.monotonic(), s)."""
        last = self._tick_wall
        if not self._sup.active or last is None:
            return
        verdict = self._loop.judge_silence(now - last, self._sup.faulted)
        if verdict.silent is not None:
            self._status.timing(Level.ERROR, verdict.silent)
            self._status.control(Level.ERROR, verdict.silent)
        if verdict.stalled is not None:
            self._enter_fault(verdict.stalled)

    def _step(self, t: float) -> None:
        """Run the loop's step, then send its command unless a fault or an e-stop came."""
        step_wall = time.monotonic()
        inp = self._in
        assert inp.q is not None and inp.pressures is not None
        if (self._t_last_tick is not None
                and t - self._t_last_tick > self._period + self._params.stale_timeout):
            # trigger samples: a sample queued behind a stall must not step before the
            # tick that judges the stall
            self._enter_fault(f'control loop late: a step {(t - self._t_last_tick) * 1e3:.0f} '
                              'ms after its tick; no catch-up command')
            return
        result = self._control.step(t, ControllerInput(inp.q, inp.pressures, inp.qd,
                                                       inp.t_sample))
        counters = self._counters
        if result.gains_change is not None:
            counters.gains_change = result.gains_change
            self.get_logger().info(f'gains changed: {result.gains_change}; the trajectory '
                                   'goes on')
        if result.compute_s is not None:
            counters.compute_s = result.compute_s
            counters.compute_max_s = max(counters.compute_max_s, result.compute_s)
        if result.fault is not None:
            self._enter_fault(result.fault)
            return
        if result.u is None:
            return
        with self._command_lock:
            if not self._sup.running:
                return              # an e-stop (safety thread) came during the step: 0 V stands
            # a process stopped mid-step (SIGSTOP, a VM stall) must not send the command it
            # computed before the stop: the step's own age, on the steady clock. On the
            # system clock only: under use_sim_time the age that matters is on /clock,
            # which cannot move while this thread is stopped; the late-tick rule judges
            # it at the next tick (and a test that drives /clock by hand must not fault on
            # a garbage collection of the test process)
            held_s = time.monotonic() - step_wall
            if held_s > self._params.stale_timeout and not self._use_sim_time():
                self._enter_fault(f"control loop stalled: the step's command is "
                                  f"{held_s * 1e3:.0f} ms old; not sent")
                return
            self._publish_command(result.u)
        if self._plots is not None:
            self._plots.publish(t, result.reference, result.signals, counters.compute_s)
        clamped, message = self._control.progress(t)
        self._status.control(Level.WARN if clamped else Level.OK, message)

    # ------------------------------------------------------------------ outputs
    def _publish_command(self, u: FloatArray | list[float]) -> None:
        """``u`` (V, the contract's sense) on /valve_voltages.

        Through the bridge mapping (valve_sign * valve_scale); nothing while not active (no
        publisher).
        """
        with self._command_lock:
            self._valves.publish(u)

    def _enter_fault(self, reason: str) -> None:
        """Fail safe: a fault for the Supervisor; latched, 0 V now, ERROR, logged once.

        Already in FAULT, nothing more is published: the last command was 0 V and every
        tick repeats it, so a flood of bad messages does not become a flood of commands.
        Not active: nothing to latch (the input's rejection is on the inputs status). Any
        thread may call it.
        """
        with self._command_lock:
            self._step_armed = False
            outcome = self._sup.fault_detected(reason)
            if outcome.publish_zero:
                self._publish_command(np.zeros(3))
        if outcome.latched:
            self._fault_latched(reason)

    def _fault_latched(self, reason: str) -> None:
        self.get_logger().error(f'fail-safe, valves at 0 V: {reason}. Resumes on ~/reset (or '
                                'deactivate, then activate) once the inputs are valid')
        self._status.control(Level.ERROR, f'fault (0 V): {reason}')

    def _internal_error(self, what: str, exc: Exception) -> None:
        if self._sup.fault is None:
            self.get_logger().error(f'error in {what}:\n{traceback.format_exc()}')
        try:
            self._enter_fault(f'error in {what}: {exc!r}')
        except Exception:  # noqa: BLE001 - e.g. the context is shutting down
            pass

    def _diagnostic_values(self) -> dict[str, dict[str, str]]:
        """Return the key/values of each diagnostic task.

        Called at every publication, from any thread: reads only, except the delay minimum it
        takes.
        """
        tick = self._tick_wall
        return diagnostic_values(
            t=now_seconds(self), params=self._params, sup=self._sup,
            lifecycle=self.lifecycle_state(), inputs=self._in,
            deadband_V=None if self._machine is None else self._machine.hydraulics.deadband_V,
            trajectory=self._control.trajectory, u=self._valves.u, counters=self._counters,
            tick_age_s=None if tick is None else time.monotonic() - tick,
            phase_moves=None if self._phase_lock is None else self._phase_lock.moves)

    def publish_diagnostics(self) -> None:
        """Publish the statuses now, with fresh values (besides the periodic ones)."""
        self._status.publish()

    def flat_diagnostic_values(self) -> dict[str, str]:
        """Every task's key/values in one mapping (for tests and tools)."""
        return {k: v for values in self._diagnostic_values().values() for k, v in values.items()}


def main(args: list[str] | None = None) -> int:
    """Entry point of ``ros2 run exca_funnel_control funnel_controller``."""
    return run_node(lambda context: FunnelControllerNode(context=context, freeze_gc=True),
                    NODE_NAME, args)


if __name__ == '__main__':
    sys.exit(main())
