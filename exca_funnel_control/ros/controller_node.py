# SPDX-License-Identifier: Apache-2.0
"""ROS 2 node ``funnel_controller``: runs a core controller on the ROS contract.

The node is wiring: it creates the parts below, owns the ROS entities (subscriptions,
services, timer, publishers) and runs the lifecycle. Topics, parameters and behaviour
are listed in ``docs/ros_interface.md``.

It is a managed (lifecycle) node, as ros2_control's controllers are::

    unconfigured --configure--> inactive --activate--> active --deactivate--> inactive
    inactive --cleanup--> unconfigured;  any --shutdown--> finalized

``configure`` loads the machine file, the URDF and the gains, checks the bridge mapping
and warms up (the first Pinocchio calls, one dry controller step); unconfigured and
inactive it commands nothing (it has no /valve_voltages publisher then, so it does not
count as a commander). ``activate`` arms it; ``deactivate`` publishes 0 V once, then
stays silent. ``autostart`` configures and activates at start (simulation, demos).

Every state decision (WAITING, RUNNING, FAULT, the e-stop latch, when ``~/reset`` is
accepted) is the Supervisor's (:mod:`exca_funnel_control.safety.supervisor`, its table
and latch rule); the controller (:mod:`exca_funnel_control.control.factory`), its gains
and their change, the reference (:mod:`exca_funnel_control.reference.trajectory`) and
each step's command are the ControlLoop's (:mod:`exca_funnel_control.safety.control_loop`).
The node feeds them events and does what they answer. The callbacks live beside their
rules: the ticks, the samples and the fault latch in
:mod:`~exca_funnel_control.ros.loop_driver`, the e-stop and ``~/reset`` in
:mod:`~exca_funnel_control.ros.operator`, the trajectory in
:mod:`~exca_funnel_control.ros.joint_trajectory`, the guards that keep an exception out
of rclpy in :mod:`~exca_funnel_control.ros.guards`. The parameters, their change at run
time, the files configure loads and the warm-up are
:mod:`~exca_funnel_control.ros.parameters`; the input rules
:mod:`~exca_funnel_control.ros.inputs` (on :mod:`exca_funnel_control.safety.monitor`,
table: docs/faults.md), the statuses and their values
:mod:`~exca_funnel_control.ros.diagnostics`, the valve commands and the plot topics
:mod:`~exca_funnel_control.ros.outputs`, the executable's frozen heap
:class:`~exca_funnel_control.ros.process.FrozenHeap`.

Threads. The main thread runs the control loop, the inputs, the trajectory, the
parameters and the lifecycle services. The e-stop, ``~/reset`` and the periodic status
are in :attr:`FunnelControllerNode.safety_callback_group`, which ``run_node`` runs in a
thread of its own (:class:`~exca_funnel_control.ros.process.SafetyThread`), so an e-stop
acts while the main thread is busy (a long trajectory). A third thread, the loop
watchdog, says ERROR when the loop has not ticked for two periods and fails safe when it
has not for ``stale_timeout``. ``_command_lock`` orders every valve command against the
fault latch: once an e-stop (or any fault) has published 0 V, no step's command follows
it. ``~/reset`` only asks; the next tick re-arms (the control state has one writer).
"""
from __future__ import annotations

from collections.abc import Callable
import dataclasses
import sys
import threading
import time
from typing import Any

from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn
from sensor_msgs.msg import JointState
from std_msgs.msg import Bool, Float64MultiArray
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory

from exca_funnel_control.control.factory import make_controller
from exca_funnel_control.control.kernels import first_warm_up_s
from exca_funnel_control.model.params import ParameterError
from exca_funnel_control.model.types import Controller
from exca_funnel_control.ros.common import (
    ESTOP_QOS,
    now_seconds,
    QUIET_SUBSCRIPTION,
    RELIABLE_QOS,
    SENSOR_QOS,
)
from exca_funnel_control.ros.diagnostics import ControllerStatus, StatusValues
from exca_funnel_control.ros.guards import transition
from exca_funnel_control.ros.inputs import ControllerInputs
from exca_funnel_control.ros.joint_trajectory import TrajectoryReceiver
from exca_funnel_control.ros.loop_driver import COMMANDERS_CHECK_S, LoopDriver
from exca_funnel_control.ros.operator import OperatorPath
from exca_funnel_control.ros.outputs import PlotPublishers, SIGNAL_TOPICS, ValveCommands
from exca_funnel_control.ros.parameters import (
    check_mapping,
    clock_warning,
    configured_message,
    declare_controller_parameters,
    load_files,
    set_parameters_callback,
    use_sim_time,
    warm_up_controller,
)
from exca_funnel_control.ros.process import FrozenHeap, run_node
from exca_funnel_control.ros.reporter import Level
from exca_funnel_control.safety.control_loop import ControlLoop
from exca_funnel_control.safety.loop_watchdog import WatchdogThread
from exca_funnel_control.safety.monitor import ValveWatchdog
from exca_funnel_control.safety.supervisor import Supervisor

#: SIGNAL_TOPICS: the plot topics' field rule (outputs.py), and COMMANDERS_CHECK_S
#: (loop_driver.py), importable from here too
__all__ = ['COMMANDERS_CHECK_S', 'FunnelControllerNode', 'main', 'NODE_NAME', 'SIGNAL_TOPICS']

ControllerFactory = Callable[..., Controller]

NODE_NAME = 'funnel_controller'
#: how long (s) deactivate waits for the subscribers to acknowledge its 0 V before the
#: valve publisher is destroyed
DEACTIVATE_ACK_S = 0.2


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
        self._heap = FrozenHeap(freeze_gc, self.get_logger())
        #: why the last lifecycle transition failed (also logged), or None
        self.transition_error: str | None = None
        try:
            # cheap: loading the files is configure's work
            self._params = declare_controller_parameters(self)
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
        self._timer: Any = None
        self._valves = ValveCommands(self)
        self._inputs: list[Any] = []         # what configure creates and cleanup destroys

        now = self._now
        self._values = StatusValues(now=now, lifecycle_state=self.lifecycle_state,
                                    params=self._params, sup=self._sup, inputs=self._in,
                                    control=self._control, valves=self._valves)
        self._status = ControllerStatus(self, self._params.hardware_id, self._values.by_task,
                                        self.safety_callback_group)
        # the callbacks, beside their rules (the module docstring)
        self._driver = self._values.loop = LoopDriver(
            self, now=now, params=self._params, sup=self._sup, control=self._control,
            inputs=self._in, valves=self._valves, status=self._status,
            lock=self._command_lock, retime=self._set_timer_period)
        self._operator = OperatorPath(self, now=now, lifecycle_state=self.lifecycle_state,
                                      sup=self._sup, inputs=self._in, driver=self._driver,
                                      lock=self._command_lock)
        self._trajectories = TrajectoryReceiver(
            self, now=now, lifecycle_state=self.lifecycle_state, params=self._params,
            sup=self._sup, control=self._control, inputs=self._in, driver=self._driver,
            lock=self._command_lock)
        self._status.lifecycle('unconfigured: call configure, then activate (or start with '
                               'autostart:=true)')
        # the operator's path exists in every state: the e-stop's value decides whether
        # activate may arm, and ~/reset answers why it cannot
        self.create_subscription(Bool, 'emergency_stop', self._operator.on_emergency_stop,
                                 ESTOP_QOS, event_callbacks=QUIET_SUBSCRIPTION,
                                 callback_group=self.safety_callback_group)
        self.create_service(Trigger, '~/reset', self._operator.on_reset,
                            callback_group=self.safety_callback_group)
        self.add_on_set_parameters_callback(set_parameters_callback(self, self._control))
        self._watchdog = WatchdogThread(self._period, self._driver.check_loop,
                                        self._driver.watchdog_error,
                                        name=f'{NODE_NAME}_watchdog')
        if self._params.autostart:
            for step in (self.trigger_configure, self.trigger_activate):
                if step() != TransitionCallbackReturn.SUCCESS:
                    self.destroy_node()     # as for a refused parameter above
                    raise ParameterError(self.transition_error or
                                         f'autostart: {step.__name__} failed')

    # ------------------------------------------------------------------ accessors
    @property
    def control_loop(self) -> ControlLoop:
        """The ControlLoop: the core controller, its gains, its reference and its step."""
        return self._control

    @property
    def loop_driver(self) -> LoopDriver:
        """The LoopDriver: the callbacks of the control timer and of the samples."""
        return self._driver

    @property
    def control_timer(self) -> Any:
        """The control timer (an rclpy ``Timer``) while active, else None."""
        return self._timer

    # ------------------------------------------------------------------ parts
    def _build_controller(self, gains: Any) -> Controller:
        return self._factory(self._params.controller, machine=self._machine, rigid=self._rigid,
                             gains_overrides=dataclasses.asdict(gains))

    def _now(self) -> float:
        """Return the node clock's time (s): the one clock of every callback."""
        return now_seconds(self)

    def _set_timer_period(self, period_s: float | None) -> None:
        """Change the timer's period (the tick phase lock's move and its undo).

        Rcl keeps the next call time, so the change acts from the tick after next.
        """
        if period_s is not None:
            self._timer.timer_period_ns = int(round(period_s * 1e9))

    # ------------------------------------------------------------------ lifecycle
    @transition('configure')
    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Load the machine, the URDF and the gains, check the mapping, create inputs and outputs.

        The inputs and the plot publishers; then warm up (first Pinocchio calls, one dry step).
        """
        mapping = check_mapping(self._params)
        self._valves.factor = mapping.valve_factor
        files = load_files(self._params)
        self._rigid = files.rigid
        self._machine = self._trajectories.machine = machine = files.machine
        self._values.deadband_V = machine.hydraulics.deadband_V
        self._control.configure(self._params.controller, self._build_controller,
                                machine.hydraulics.u_max_V, ValveWatchdog(self._params.monitor))
        if self._factory is make_controller:      # a test's double has nothing to warm
            warm_up_controller(self._control, files, self.get_logger())
        self._in.configure(machine.q_lower, machine.q_upper, mapping.pressure_index)
        if self._params.publish_signals:
            self._driver.plots = PlotPublishers(self)
        self._inputs = [
            self.create_subscription(JointState, 'joint_states', self._driver.on_joint_states,
                                     SENSOR_QOS, event_callbacks=QUIET_SUBSCRIPTION),
            self.create_subscription(Float64MultiArray, 'cylinder_pressures',
                                     self._driver.on_pressures, SENSOR_QOS,
                                     event_callbacks=QUIET_SUBSCRIPTION),
            # raw: on_trajectory judges the size before the message is converted (a
            # 200,000-point one would hold the interpreter, the e-stop's thread too, for s)
            self.create_subscription(JointTrajectory, '~/joint_trajectory',
                                     self._trajectories.on_trajectory, RELIABLE_QOS,
                                     raw=True)]
        warning = clock_warning(self._params, use_sim_time(self))
        if warning is not None:
            self.get_logger().warn(warning)
        self._sup.configure()
        self.get_logger().info(configured_message(self._params, files, use_sim_time(self)))
        self._heap.freeze()
        self._status.lifecycle('inactive: configured, not commanding (call activate)')
        return TransitionCallbackReturn.SUCCESS

    @transition('activate')
    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Arm: WAITING until the inputs are valid, then hold the first valid position."""
        with self._command_lock:
            if self._factory is make_controller and first_warm_up_s() is None:
                refusal = 'the controller kernels are not compiled: configure first'
            else:
                refusal = self._sup.activate()
            if refusal is not None:
                self.transition_error = refusal
                self.get_logger().error(refusal)
                return TransitionCallbackReturn.FAILURE
            self._driver.activate()
            self._timer = self.create_timer(self._period, self._driver.on_tick)
        result = super().on_activate(state)          # enables the lifecycle publishers
        t = now_seconds(self)
        self._status.control(Level.WARN, self._driver.waiting_message(t))
        self._status.timing(Level.OK, f'loop at {self._params.rate_hz:g} Hz')
        self.get_logger().info('activated: holds the first valid position, then follows '
                               'trajectories')
        return result

    @transition('deactivate')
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

    @transition('cleanup')
    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Release what configure made."""
        self._release()
        self._status.lifecycle('unconfigured: cleaned up (call configure)')
        return TransitionCallbackReturn.SUCCESS

    def _release(self) -> None:
        self._heap.unfreeze()
        for sub in self._inputs:
            self.destroy_subscription(sub)
        self._inputs = []
        if self._driver.plots is not None:
            self._driver.plots.destroy()
            self._driver.plots = None
        self._control.release()
        self._sup.release()

    @transition('shutdown')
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
        self._status.lifecycle(f'unconfigured after an error: {self.transition_error}')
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

    # ------------------------------------------------------------------ statuses
    def publish_diagnostics(self) -> None:
        """Publish the statuses now, with fresh values (besides the periodic ones)."""
        self._status.publish()

    def flat_diagnostic_values(self) -> dict[str, str]:
        """Every task's key/values in one mapping (for tests and tools)."""
        return self._values.flat()


def main(args: list[str] | None = None) -> int:
    """Entry point of ``ros2 run exca_funnel_control funnel_controller``."""
    return run_node(lambda context: FunnelControllerNode(context=context, freeze_gc=True),
                    NODE_NAME, args)


if __name__ == '__main__':
    sys.exit(main())
