"""ROS 2 node ``funnel_controller``: runs a core controller on the ROS contract.

The node converts messages to arrays and back, owns the timer, the parameters, the QoS
and the logging; the control law is :mod:`exca_funnel_control.controllers` and the
reference :mod:`exca_funnel_control.trajectory`. Topics, parameters and behaviour are
listed in ``docs/ros_interface.md``.

States::

    WAITING --(fresh, valid /joint_states and /cylinder_pressures)--> RUNNING
    RUNNING --(stale or invalid input, funnel breach, /emergency_stop, error)--> FAULT
    FAULT   --(a valid new trajectory while the inputs are valid, no e-stop)--> RUNNING
    FAULT   --(~/reset while the inputs are valid and the e-stop is released)--> RUNNING

RUNNING follows the current trajectory, which at first and after every reset or fault is
a hold of the measured position (no jump at start-up). In WAITING and FAULT the valves get
0 V; a fault is logged once, reported as ERROR on /diagnostics and latched. The input
plausibility rules (frozen or late streams, impossible jumps and values) and the valve
watchdog are :mod:`exca_funnel_control.monitor` (table: docs/faults.md).
"""
from __future__ import annotations

import dataclasses
import functools
import math
import sys
import time
import traceback
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np
from numpy.typing import NDArray
from rcl_interfaces.msg import SetParametersResult
from rclpy.parameter import Parameter
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Bool, Float64, Float64MultiArray
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory

from exca_funnel_control.controllers import (CONTROLLERS, MAX_DEADBAND_V, default_gains,
                                             gains_class, make_controller, with_deadband)
from exca_funnel_control.controllers.base import Controller, ControllerInput, Reference
from exca_funnel_control.dynamics import RigidBodyModel
from exca_funnel_control.monitor import (
    ImplausibleInput, InputStream, JointStateCheck, MonitorSettings, PressureCheck,
    ValveWatchdog)
from exca_funnel_control.params import ParameterError, load_machine
from exca_funnel_control.phase_lock import TickPhaseLock
from exca_funnel_control.resources import config_path, urdf_path
from exca_funnel_control.ros_common import (
    QUIET_PUBLISHER, QUIET_SUBSCRIPTION, RELIABLE_QOS, SENSOR_QOS, VALVE_LABELS,
    DiagnosticsReporter, Level, MessageError,
    build_dataclass, declare_dataclass_parameters, declare_parameter, float_array_msg,
    format_vector, joint_state_msg, joint_state_to_arrays, now_seconds, pressures_from_msg,
    run_node, time_to_seconds, trajectory_from_msg)
from exca_funnel_control.trajectory import TrajectoryError, WaypointTrajectory

FloatArray = NDArray[np.float64]
ControllerFactory = Callable[..., Controller]

NODE_NAME = "funnel_controller"
GAINS_PREFIX = "gains."
MONITOR_PREFIX = "monitor."
#: values of the ``trigger`` parameter: what starts a control step
TRIGGERS = ("timer", "samples")
#: how often (s) the node counts the other publishers of its valve commands: a second
#: commander is a set-up error, found within this (plus DDS discovery) rather than at
#: every tick's cost
COMMANDERS_CHECK_S = 0.1
#: gains fields fixed by the ``controller`` parameter, not declared on their own
FIXED_GAINS = ("variant",)

#: Plot topics (``~/<name>``, sensor_msgs/JointState): the ControlOutput signal (and its
#: factor to SI) in the position, velocity and effort field. The fields follow the
#: backstepping steps: position = step 1 (angle), velocity = step 2 (speed), effort =
#: step 3 (cylinder force, N). A signal the running controller does not give stays empty.
SIGNAL_TOPICS: dict[str, tuple[tuple[str, float] | None, ...]] = {
    "tracking_error": (("e1", 1.0), ("e2", 1.0), ("e3", 1e3)),
    "funnel_bounds": (("F1", 1.0), ("F2", 1.0), ("F3", 1e3)),
    "transformed_errors": (("z1", 1.0), ("z2", 1.0), ("z3", 1.0)),
    "virtual_controls": (None, ("alpha1", 1.0), ("alpha2", 1e3)),
    "nn_estimates": (None, ("nn2", 1.0), ("nn3", 1e3)),
    "estimated_state": (("q_est", 1.0), ("qd_est", 1.0), ("force_kN", 1e3)),
}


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


class FunnelControllerNode(Node):
    """The ``funnel_controller`` node; see the module docstring and docs/ros_interface.md.

    Parameters
    ----------
    controller_factory
        Builds the core controller, called like
        :func:`exca_funnel_control.controllers.make_controller` (the default); tests pass
        a double here.
    **node_kwargs
        Passed to ``rclpy.node.Node`` (``context``, ``parameter_overrides``, ...).
    """

    def __init__(self, *, controller_factory: ControllerFactory | None = None,
                 **node_kwargs: Any) -> None:
        super().__init__(NODE_NAME, **node_kwargs)
        self._factory = controller_factory or make_controller
        self._declare_parameters()
        self._controller = self._build_controller(self._gains)
        self._u_max = float(self._machine.hydraulics.u_max_V)
        self._period = 1.0 / self._rate_hz

        # inputs
        self._joints = InputStream("/joint_states", changes="header.stamp has not changed")
        self._pressure_input = InputStream("/cylinder_pressures",
                                           changes="none of the 6 values has changed")
        self._joint_check = JointStateCheck(self._monitor, self._machine.q_lower,
                                            self._machine.q_upper)
        self._pressure_check = PressureCheck(self._monitor)
        self._valve_watchdog = ValveWatchdog(self._monitor)
        self._q: FloatArray | None = None
        self._qd: FloatArray | None = None
        self._t_sample: float | None = None
        self._pressures: FloatArray | None = None
        self._estop_pressed = False          # the last /emergency_stop value
        # state
        self._trajectory: WaypointTrajectory | None = None   # None: WAITING
        self._fault: str | None = None
        self._estop_latched = False
        self._pending_gains: Any = None
        self._t_last_step: float | None = None
        self._t_last_tick: float | None = None
        self._skipped_tick = False
        self._step_armed = False             # trigger samples: a tick wants a step
        self._t_armed = 0.0                  # ... armed at this node-clock time
        self._new_joints = self._new_pressures = False   # ... and these came since it
        self._u = np.zeros(3)
        self._compute_s = 0.0
        self._compute_max_s = 0.0
        self._late_ticks = 0
        self._rejected = 0

        self._pub_valves = self.create_publisher(Float64MultiArray, "valve_voltages", RELIABLE_QOS)
        # another node publishing the valve commands (a second controller, a ramp test,
        # a teleop left running): counted every COMMANDERS_CHECK_S while running, and on
        # every tick while waiting to start (_tick)
        self._valve_topic = self._pub_valves.topic_name
        self._other_commanders = 0
        self._commanders_every = max(1, round(COMMANDERS_CHECK_S * self._rate_hz))
        self._commanders_countdown = 0
        self._pub_reference = self._pub_compute = None
        self._pub_signals = {}
        if self._publish_signals:
            self._pub_reference = self.create_publisher(JointState, "~/reference", RELIABLE_QOS,
                                                        event_callbacks=QUIET_PUBLISHER)
            self._pub_signals = {name: self.create_publisher(JointState, f"~/{name}",
                                                             RELIABLE_QOS,
                                                             event_callbacks=QUIET_PUBLISHER)
                                 for name in SIGNAL_TOPICS}
            self._pub_compute = self.create_publisher(Float64, "~/step_compute_time",
                                                      RELIABLE_QOS,
                                                      event_callbacks=QUIET_PUBLISHER)
        self._diagnostics = DiagnosticsReporter(self, "excavator_arm", self._diagnostic_values)
        self.create_subscription(JointState, "joint_states", self._on_joint_states, SENSOR_QOS,
                                 event_callbacks=QUIET_SUBSCRIPTION)
        self.create_subscription(Float64MultiArray, "cylinder_pressures", self._on_pressures,
                                 SENSOR_QOS, event_callbacks=QUIET_SUBSCRIPTION)
        self.create_subscription(JointTrajectory, "~/joint_trajectory", self._on_trajectory,
                                 RELIABLE_QOS)
        # best effort: an e-stop must reach us from any publisher (a reliable subscription
        # would silently not match a best-effort bridge); e-stop sources repeat their state
        self.create_subscription(Bool, "emergency_stop", self._on_emergency_stop, SENSOR_QOS,
                                 event_callbacks=QUIET_SUBSCRIPTION)
        self.create_service(Trigger, "~/reset", self._on_reset)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self._timer = self.create_timer(self._period, self._on_tick)
        # trigger samples on the system clock: keep the tick between two samples
        locked = self._trigger == "samples" and not self._use_sim_time()
        self._phase_lock = TickPhaseLock(self._period) if locked else None
        self._diagnostics.update(Level.WARN, self._waiting_message(now_seconds(self)))
        if self._trigger == "samples" and self._use_sim_time():
            # the samples come with stamps ahead of the /clock the step reads: the step
            # would pair a reference with a measurement a sample period newer
            self.get_logger().warn("trigger samples is meant for the system clock; under "
                                   "use_sim_time the step pairs the reference of the last "
                                   "/clock with newer samples (use trigger timer)")
        self.get_logger().info(
            f"controller {self._kind}, {self._rate_hz:g} Hz, step on {self._trigger}, stale_timeout "
            f"{self._stale_timeout * 1e3:g} ms, machine {self._machine_path}, urdf "
            f"{self._urdf_path}, {'simulated' if self._use_sim_time() else 'system'} clock, "
            f"valve deadband {self._machine.hydraulics.deadband_V:g} V "
            f"({'measured' if self._commissioned else 'from the machine file'})")

    # ------------------------------------------------------------------ parameters
    def _declare_parameters(self) -> None:
        kind = declare_parameter(
            self, "controller", "C1", "core controller: C1 adaptive funnel backstepping, C2 "
            "constant funnels, C3 adaptive NN backstepping without funnel, PID baseline",
            constraints="one of " + ", ".join(CONTROLLERS))
        if kind not in CONTROLLERS:
            raise ParameterError(f"parameter controller = {kind!r}: must be one of "
                                 f"{', '.join(CONTROLLERS)}")
        self._kind: str = kind
        self._rate_hz: float = declare_parameter(self, "rate_hz", 100.0, "control loop rate",
                                                 "Hz", min=1.0, max=1000.0)
        self._trigger: str = declare_parameter(
            self, "trigger", "timer", "what starts a control step: timer = each tick of the "
            "rate_hz timer, with the newest samples; samples = the first /joint_states and "
            "/cylinder_pressures samples that have both arrived after each tick, so the "
            "command follows the samples by the step time alone (the tick still judges the "
            "inputs and the faults)",
            constraints="timer or samples")
        if self._trigger not in TRIGGERS:
            raise ParameterError(f"parameter trigger = {self._trigger!r}: must be one of "
                                 f"{', '.join(TRIGGERS)}")
        self._stale_timeout: float = declare_parameter(
            self, "stale_timeout", 0.05, "largest age of /joint_states and /cylinder_pressures "
            "(by receive time) before the controller fails safe", "s", min=1e-3, max=10.0)
        self._min_blend: float = declare_parameter(
            self, "min_blend_time", 0.1, "shortest blend from the running reference into a "
            "new trajectory whose first point is due sooner", "s", min=1e-3, max=10.0)
        self._publish_signals: bool = declare_parameter(
            self, "publish_signals", True, "publish the reference and the controller's "
            "internals on ~/reference, ~/tracking_error, ~/funnel_bounds, ... (for plots)")
        machine_file = declare_parameter(self, "machine_file", "", "machine description YAML "
                                         "('' = the packaged config/excavator.yaml)")
        urdf_file = declare_parameter(self, "urdf_file", "", "URDF of the arm ('' = the "
                                      "packaged config/excavator.urdf)")
        try:
            self._machine = load_machine(machine_file or None)
            self._machine_path = machine_file or str(config_path("excavator.yaml"))
        except (OSError, ValueError) as exc:
            raise ParameterError(f"parameter machine_file = {machine_file!r}: {exc}") from exc
        measured = declare_parameter(
            self, "measured_deadband_V", -1.0, "valve deadband measured on the machine by "
            "'exca_eval deadband --ros' (README, 'Before C1 runs a machine'): the controller "
            "compensates it instead of the machine file's deadband_V, and its gains default to "
            "those for a measured deadband (controllers.COMMISSIONED_GAINS); negative = not "
            "measured", "V", min=-1.0, max=MAX_DEADBAND_V)
        self._commissioned = measured >= 0.0
        if self._commissioned:
            self._machine = with_deadband(self._machine, measured)
        try:
            self._rigid = RigidBodyModel(urdf_file or None)
            self._urdf_path = urdf_file or str(urdf_path())
        except (OSError, ValueError, RuntimeError) as exc:
            raise ParameterError(f"parameter urdf_file = {urdf_file!r}: {exc}") from exc
        self._gains = declare_dataclass_parameters(
            self, GAINS_PREFIX, gains_class(kind),
            defaults=default_gains(kind, commissioned=self._commissioned), fixed=FIXED_GAINS)
        self._monitor: MonitorSettings = declare_dataclass_parameters(
            self, MONITOR_PREFIX, MonitorSettings, force_read_only=True)

    def _build_controller(self, gains: Any) -> Controller:
        return self._factory(self._kind, machine=self._machine, rigid=self._rigid,
                             gains_overrides=dataclasses.asdict(gains))

    def _use_sim_time(self) -> bool:
        return bool(self.get_parameter("use_sim_time").value)

    def _on_set_parameters(self, parameters: list[Parameter]) -> SetParametersResult:
        """Validate a run-time change of gains; the next control step applies it."""
        changes = {p.name[len(GAINS_PREFIX):]: p.value for p in parameters
                   if p.name.startswith(GAINS_PREFIX)}
        if not changes:
            return SetParametersResult(successful=True)
        current = self._pending_gains or self._gains
        try:
            gains = build_dataclass(type(current), GAINS_PREFIX,
                                    {**dataclasses.asdict(current), **changes})
        except ParameterError as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        self._pending_gains = gains
        return SetParametersResult(successful=True)

    # ------------------------------------------------------------------ inputs
    @_callback("/joint_states")
    def _on_joint_states(self, msg: JointState) -> None:
        t = now_seconds(self)
        try:
            q, qd = joint_state_to_arrays(msg)
        except MessageError as exc:
            self._reject_input(self._joints, str(exc))
            return
        stamp = time_to_seconds(msg.header.stamp)
        try:
            fresh = self._joint_check.check(stamp, q)
        except ImplausibleInput as exc:
            self._reject_input(self._joints, str(exc))
            return
        self._joints.accept(t, fresh, stamp, clock_started=t != 0.0 or not self._use_sim_time())
        if fresh:                        # a repeated stamp is the same sample again
            self._q, self._qd, self._t_sample = q, qd, stamp
            self._new_joints = True
            if self._phase_lock is not None:
                self._phase_lock.on_sample(stamp)
            self._step_on_samples(t)

    @_callback("/cylinder_pressures")
    def _on_pressures(self, msg: Float64MultiArray) -> None:
        t = now_seconds(self)
        try:
            p = pressures_from_msg(msg)
        except MessageError as exc:
            self._reject_input(self._pressure_input, str(exc))
            return
        try:
            changed = self._pressure_check.check(p)
        except ImplausibleInput as exc:
            self._reject_input(self._pressure_input, str(exc))
            return
        self._pressures = p
        self._pressure_input.accept(t, changed)
        self._new_pressures = True
        self._step_on_samples(t)

    def _step_on_samples(self, t: float) -> None:
        """Trigger samples: the armed step runs once a joint and a pressure sample have
        both arrived since the tick (the bridge's pair, whichever comes second)."""
        if self._step_armed and self._new_joints and self._new_pressures:
            self._step_armed = False
            if self._fault is None and self._trajectory is not None:
                self._step(t)
                if self._phase_lock is not None:
                    self._set_timer_period(self._phase_lock.on_step(self._t_armed, t))

    def _reject_input(self, source: InputStream, reason: str) -> None:
        self._rejected += 1
        source.error = reason
        self._enter_fault(f"invalid {source.topic}: {reason}")

    @_callback("/emergency_stop")
    def _on_emergency_stop(self, msg: Bool) -> None:
        self._estop_pressed = bool(msg.data)
        if self._estop_pressed:
            self._estop_latched = True
            self._enter_fault("emergency stop (/emergency_stop true)", always_publish=True)

    def _input_problem(self, t: float, detail: bool = True) -> str | None:
        """Why the inputs are not usable at ``t`` (missing, invalid, stale, frozen, late or
        ahead), or the valves cannot be commanded (another node publishes them)."""
        m = self._monitor
        problems = [p for p in (
            self._commanders_problem(),
            self._joints.problem(t, self._stale_timeout, freeze_timeout_s=self._stale_timeout,
                                 check_age=m.check_sample_age, detail=detail),
            self._pressure_input.problem(t, self._stale_timeout,
                                         freeze_timeout_s=m.pressure_freeze_timeout_s,
                                         detail=detail)) if p]
        return "; ".join(problems) if problems else None

    def _commanders_problem(self) -> str | None:
        """Another publisher on the valve command topic: two nodes would drive the valves
        in turn. Counted by :meth:`_count_commanders`."""
        if self._other_commanders <= 0:
            return None
        return (f"{self._other_commanders} other publisher(s) on {self._valve_topic}: only "
                "one node may command the valves (a second controller or a test tool running?)")

    def _count_commanders(self, now: bool = False) -> None:
        """Count the other publishers of the valve commands (a graph query, about 15 µs),
        every ``COMMANDERS_CHECK_S`` or ``now``."""
        self._commanders_countdown -= 1
        if now or self._commanders_countdown <= 0:
            self._commanders_countdown = self._commanders_every
            self._other_commanders = self.count_publishers(self._valve_topic) - 1

    def _waiting_message(self, t: float) -> str:
        clock = " and /clock" if self._use_sim_time() and t == 0.0 else ""
        return f"waiting for valid inputs{clock}: {self._input_problem(t, detail=False)}"

    # ------------------------------------------------------------------ trajectory, reset
    @_callback("~/joint_trajectory")
    def _on_trajectory(self, msg: JointTrajectory) -> None:
        t = now_seconds(self)
        log = self.get_logger()
        if self._estop_latched:
            log.warn("trajectory rejected: the emergency stop is latched; call "
                     "~/reset once /emergency_stop is false")
            return
        problem = self._input_problem(t)
        if problem is not None:
            log.warn(f"trajectory rejected: inputs not valid: {problem}")
            return
        restart = self._fault is not None or self._trajectory is None
        assert self._q is not None
        try:
            new = trajectory_from_msg(msg, t, self._machine.q_lower, self._machine.q_upper)
            current = Reference.hold(self._q) if restart else self._trajectory.sample(t)
            spliced = new.splice(current, t, self._min_blend)
        except (MessageError, TrajectoryError) as exc:
            self._rejected += 1
            log.warn(f"trajectory rejected: {exc}" + ("" if restart else
                                                      "; the running one goes on"))
            return
        if restart:
            self._restart(t, f"new trajectory after: {self._fault}" if self._fault else
                          "first trajectory")
        self._trajectory = spliced
        # the funnel's time starts with the trajectory: at its stamp when that lies ahead
        # (until then the funnel stays at its opening width F(0))
        self._controller.restart_funnel(max(t, new.start_time))
        log.info(f"trajectory accepted: {len(msg.points)} points, reaches "
                 f"{format_vector(new.final_position)} rad at t = {spliced.end_time:.3f} s "
                 f"(in {spliced.end_time - t:.3f} s)")

    def _on_reset(self, request: Trigger.Request, response: Trigger.Response
                  ) -> Trigger.Response:
        try:
            t = now_seconds(self)
            problem = self._input_problem(t)
            if self._estop_pressed:
                response.success = False
                response.message = ("emergency stop still active: publish false on "
                                    "/emergency_stop first")
            elif problem is not None:
                response.success = False
                response.message = f"cannot reset: {problem}"
            else:
                self._restart(t, "reset service")
                response.success = True
                response.message = f"reset: holding {format_vector(self._q)} rad"
        except Exception as exc:  # noqa: BLE001 - a service callback must not raise
            self._internal_error("~/reset", exc)
            response.success = False
            response.message = f"internal error: {exc}"
        if response.success:
            self.get_logger().info(f"~/reset: {response.message}")
        else:
            self.get_logger().warn(f"~/reset refused: {response.message}")
        return response

    def _restart(self, t: float, why: str) -> None:
        """Clear any fault and hold the measured position with a fresh controller state."""
        assert self._q is not None
        self._fault = None
        self._estop_latched = False
        self._trajectory = WaypointTrajectory.hold(self._q, t)
        self._controller.reset()
        self._controller.restart_funnel(t)
        self._valve_watchdog.reset()
        self._t_last_step = None
        self.get_logger().info(f"running ({why}): holding {format_vector(self._q)} rad")

    # ------------------------------------------------------------------ control loop
    @_callback("control loop")
    def _on_tick(self) -> None:
        t = now_seconds(self)
        if self._phase_lock is not None:
            self._set_timer_period(self._phase_lock.on_tick())
        if self._t_last_tick is not None and t < self._t_last_tick:
            self._clock_jumped_back(t)
        if self._loop_was_late(t):
            return
        self._tick(t)
        self._count_commanders()        # after the command is out: the next tick judges it

    def _tick(self, t: float) -> None:
        """The tick's judgement of the inputs, then its 0 V, its step or its arming."""
        if self._fault is None:
            if self._trajectory is None:
                self._count_commanders(now=True)    # a fresh count before any motion
            problem = self._input_problem(t)
            if self._trajectory is None:
                if problem is not None:
                    self._publish_command(np.zeros(3))
                    self._diagnostics.update(Level.WARN, self._waiting_message(t))
                    return
                self._restart(t, "inputs valid")
            elif problem is not None:
                self._enter_fault(problem)
        if self._fault is not None:
            self._publish_command(np.zeros(3))
            return
        if self._trigger == "timer":
            self._step(t)
        else:
            # the step runs once the next joint and pressure samples are in (within one
            # sample period); a stream that stops is judged stale by a later tick as usual
            self._step_armed = True
            self._t_armed = t
            self._new_joints = self._new_pressures = False

    def _set_timer_period(self, period_s: float | None) -> None:
        """Change the timer's period (the tick phase lock's move and its undo); rcl keeps
        the next call time, so the change acts from the tick after next."""
        if period_s is not None:
            self._timer.timer_period_ns = int(round(period_s * 1e9))

    def _clock_jumped_back(self, t: float) -> None:
        """A simulated clock restarted: every time held is from the old time line."""
        self._enter_fault(f"the clock jumped back from {self._t_last_tick:.3f} s to "
                          f"{t:.3f} s")
        self._joints.clear()
        self._pressure_input.clear()
        self._joint_check.reset()
        self._pressure_check.reset()
        self._t_last_tick = self._t_last_step = None

    def _loop_was_late(self, t: float) -> bool:
        """True (once) when this tick comes more than stale_timeout late.

        The executor was then stalled itself and the input callbacks waiting behind this
        timer have not run yet: judging the inputs' age now would blame the sensors. The
        next tick judges them; a loop that is late every time is judged every other tick.
        """
        late = (self._t_last_tick is not None and not self._skipped_tick
                and t - self._t_last_tick > self._period + self._stale_timeout)
        self._t_last_tick = t
        self._skipped_tick = late
        if late:
            self._late_ticks += 1
        return late

    def _step(self, t: float) -> None:
        assert self._trajectory is not None and self._q is not None
        assert self._pressures is not None
        if self._pending_gains is not None:
            self._apply_gains(t)
        dt = self._period if self._t_last_step is None else t - self._t_last_step
        if dt <= 0.0:
            return                      # the clock has not advanced (simulated time)
        reference = self._trajectory.sample(t)
        measurement = ControllerInput(self._q, self._pressures, self._qd, self._t_sample)
        start = time.perf_counter()
        out = self._controller.step(t, dt, measurement, reference)
        self._compute_s = time.perf_counter() - start
        self._compute_max_s = max(self._compute_max_s, self._compute_s)
        self._t_last_step = t
        if out.breach is not None:
            self._enter_fault(str(out.breach))
            return
        # from here to the publish is the latency path: floats, not numpy calls on 3 values
        u_arr = np.asarray(out.u, dtype=float)
        u = u_arr.tolist() if u_arr.shape == (3,) else []
        if len(u) != 3 or not all(map(math.isfinite, u)):
            self._enter_fault(f"controller {self._kind} returned the command {u_arr}: not 3 "
                              "finite values")
            return
        u_max = self._u_max
        u = [min(max(v, -u_max), u_max) for v in u]
        unresponsive = self._valve_watchdog.update(t, self._q, u)
        if unresponsive is not None:
            self._enter_fault(unresponsive)
            return
        self._publish_command(u)
        if self._publish_signals:
            self._publish_outputs(t, reference, out.signals)
        finished = t >= self._trajectory.end_time
        self._diagnostics.update(Level.OK, "holding position" if finished else
                                 "following trajectory")

    def _apply_gains(self, t: float) -> None:
        self._gains, self._pending_gains = self._pending_gains, None
        self._controller = self._build_controller(self._gains)
        self._controller.restart_funnel(t)
        self.get_logger().info("gains changed: controller rebuilt (learned state and funnel "
                               "restart); the trajectory goes on")

    # ------------------------------------------------------------------ outputs
    def _publish_command(self, u: FloatArray | list[float]) -> None:
        self._u = u
        self._pub_valves.publish(float_array_msg(u, VALVE_LABELS))

    def _publish_outputs(self, t: float, reference: Reference,
                         signals: Mapping[str, FloatArray]) -> None:
        """The ~/ plot topics (docs/ros_interface.md; the field rule at SIGNAL_TOPICS)."""
        assert self._pub_reference is not None and self._pub_compute is not None
        self._pub_reference.publish(joint_state_msg(t, reference.q, reference.qd))
        self._pub_compute.publish(Float64(data=self._compute_s))
        for name, publisher in self._pub_signals.items():
            fields = [None if spec is None or spec[0] not in signals
                      else np.asarray(signals[spec[0]], dtype=float) * spec[1]
                      for spec in SIGNAL_TOPICS[name]]
            publisher.publish(joint_state_msg(t, *(f if f is not None else () for f in fields)))

    def _enter_fault(self, reason: str, always_publish: bool = False) -> None:
        """Fail safe: 0 V now, ERROR on /diagnostics, log once; latched until cleared.

        Already in FAULT, nothing more is published unless ``always_publish`` (an
        emergency stop): the last command was 0 V and every tick repeats it, so a flood of
        bad messages does not become a flood of commands.
        """
        self._step_armed = False
        if self._fault is not None:
            if always_publish:
                self._publish_command(np.zeros(3))
            return
        self._publish_command(np.zeros(3))
        self._fault = reason
        self.get_logger().error(f"fail-safe, valves at 0 V: {reason}. Resumes on a new "
                                "trajectory or ~/reset once the inputs are valid")
        self._diagnostics.update(Level.ERROR, f"fault (0 V): {reason}")

    def _internal_error(self, what: str, exc: Exception) -> None:
        if self._fault is None:
            self.get_logger().error(f"error in {what}:\n{traceback.format_exc()}")
        try:
            self._enter_fault(f"error in {what}: {exc!r}")
        except Exception:  # noqa: BLE001 - e.g. the context is shutting down
            pass

    def _diagnostic_values(self) -> dict[str, str]:
        t = now_seconds(self)
        ages = {f"{inp.topic.strip('/')}_age_s": "none" if inp.age(t) is None
                else f"{inp.age(t):.3f}" for inp in (self._joints, self._pressure_input)}
        delay = self._joints.take_delay_min()
        state = ("FAULT" if self._fault is not None else
                 "WAITING" if self._trajectory is None else "RUNNING")
        return {"state": state, "controller": self._kind, "rate_hz": f"{self._rate_hz:g}",
                "trigger": self._trigger,
                "deadband_V": f"{self._machine.hydraulics.deadband_V:g}",
                "deadband_source": "measured" if self._commissioned else "machine file",
                "fault": self._fault or "", "emergency_stop": str(self._estop_pressed).lower(),
                **ages, "joint_states_delay_s": "none" if delay is None else f"{delay:.4f}",
                "valve_voltages_V": format_vector(self._u, 3),
                "trajectory_end_s": "" if self._trajectory is None
                else f"{self._trajectory.end_time:.3f}",
                "step_compute_time_ms": f"{self._compute_s * 1e3:.3f}",
                "step_compute_time_max_ms": f"{self._compute_max_s * 1e3:.3f}",
                "late_ticks": str(self._late_ticks), "rejected_messages": str(self._rejected),
                "valve_command_publishers": str(self._other_commanders + 1),
                "tick_phase_moves": "off" if self._phase_lock is None
                else str(self._phase_lock.moves)}


def main(args: list[str] | None = None) -> int:
    """Entry point of ``ros2 run exca_funnel_control funnel_controller``."""
    return run_node(lambda context: FunnelControllerNode(context=context), NODE_NAME, args)


if __name__ == "__main__":
    sys.exit(main())
