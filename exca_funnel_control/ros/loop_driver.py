# SPDX-License-Identifier: Apache-2.0
"""The control loop of ``funnel_controller`` on ROS: its ticks, its samples, its fault latch.

Each tick of the node's timer asks the ControlLoop
(:mod:`exca_funnel_control.safety.control_loop`) for the Supervisor's decision on it and does
what it answers: 0 V, a step, or (``trigger`` samples) arming a step that runs once the next
joint and pressure samples are in. The late-tick rule and the loop watchdog's check
(:mod:`exca_funnel_control.safety.loop_watchdog`) are judged here, the tick phase lock
(:mod:`exca_funnel_control.safety.phase_lock`) is fed here, and every fault goes through
:meth:`LoopDriver.enter_fault`.

Every valve command goes out under the node's command lock, which orders it against the
fault latch: once an e-stop (or any fault) has published 0 V, no step's command follows it.
The main thread runs the ticks and the samples; the watchdog thread calls
:meth:`LoopDriver.check_loop`; any thread may call :meth:`LoopDriver.enter_fault`.
"""
from __future__ import annotations

from collections.abc import Callable
import threading
import time
import traceback

import numpy as np
from numpy.typing import NDArray
from rclpy.lifecycle import LifecycleNode
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from exca_funnel_control.model.types import ControllerInput
from exca_funnel_control.ros.diagnostics import ControllerStatus, LoopCounters
from exca_funnel_control.ros.guards import callback
from exca_funnel_control.ros.inputs import ControllerInputs, InputRejected
from exca_funnel_control.ros.outputs import PlotPublishers, ValveCommands
from exca_funnel_control.ros.parameters import ControllerParameters, use_sim_time
from exca_funnel_control.ros.reporter import format_vector, Level
from exca_funnel_control.safety.control_loop import ControlLoop
from exca_funnel_control.safety.loop_watchdog import LoopWatch
from exca_funnel_control.safety.phase_lock import TickPhaseLock
from exca_funnel_control.safety.supervisor import Command, State, Supervisor

FloatArray = NDArray[np.float64]

#: how often (s) the node counts the other publishers of its valve commands: a second
#: commander is a set-up error, found within this (plus DDS discovery) rather than at
#: every tick's cost
COMMANDERS_CHECK_S = 0.1


class LoopDriver:
    """Run ``control`` on the node's ticks and samples; see the module docstring.

    Parameters
    ----------
    node
        The node: its logger, its graph (the commanders' count), ``use_sim_time``.
    now
        The node clock's time (s), read at each callback.
    retime
        Sets the control timer's period (s; None: leave it), for the tick phase lock.
    lock
        The node's command lock (the fault latch's order).

    Attributes
    ----------
    counters
        What the loop counts for the statuses.
    plots
        The plot topics' publishers (configure makes them when ``publish_signals``), or None.
    phase_lock
        The tick phase lock while active with trigger samples on the system clock, or None.
    """

    def __init__(self, node: LifecycleNode, *, now: Callable[[], float],
                 params: ControllerParameters, sup: Supervisor, control: ControlLoop,
                 inputs: ControllerInputs, valves: ValveCommands, status: ControllerStatus,
                 lock: threading.RLock, retime: Callable[[float | None], None]) -> None:
        self._node = node
        self._now = now
        self._params = params
        self._period = 1.0 / params.rate_hz
        self._sup = sup
        self._control = control
        self._in = inputs
        self._valves = valves
        self._status = status
        self._command_lock = lock
        self._retime = retime
        self._t_last_tick: float | None = None
        self._tick_wall: float | None = None  # time.monotonic() of the last tick
        self._loop = LoopWatch(self._period, params.stale_timeout, use_sim_time(node))
        self._step_armed = False             # trigger samples: a tick wants a step
        self._t_armed = 0.0                  # ... armed at this node-clock time
        self._new_joints = self._new_pressures = False   # ... and these came since it
        self.counters = LoopCounters()
        self.plots: PlotPublishers | None = None
        self.phase_lock: TickPhaseLock | None = None
        self._commanders_every = max(1, round(COMMANDERS_CHECK_S * params.rate_hz))
        self._commanders_countdown = 0

    def activate(self) -> None:
        """Arm the loop (the node's activate, under the command lock).

        A fresh control state and time line (no tick yet, no step armed), the valve
        publisher open, the commanders counted at once; with trigger samples on the system
        clock, the tick phase lock that keeps the tick between two samples.
        """
        self._control.activate()
        self._t_last_tick = self._tick_wall = None
        self._loop.silent = False
        self._step_armed = False
        self._commanders_countdown = 0
        self._in.valve_topic = self._valves.open()
        self._in.other_commanders = 0
        locked = self._params.trigger == 'samples' and not use_sim_time(self._node)
        self.phase_lock = TickPhaseLock(self._period) if locked else None

    def tick_age_s(self) -> float | None:
        """Return the wall time (s) since the last tick, or None before the first."""
        tick = self._tick_wall
        return None if tick is None else time.monotonic() - tick

    # ------------------------------------------------------------------ ticks
    @callback('control loop')
    def on_tick(self) -> None:
        """Run one tick of the control timer."""
        if not self._sup.active:
            return
        t = self._now()
        self._tick_wall = time.monotonic()
        if self._loop.resumed():
            # the first tick after the watchdog's ERROR: the statuses say the state again
            self._status.timing(Level.OK, f'loop at {self._params.rate_hz:g} Hz')
            if self._sup.fault is not None:
                self._status.control(Level.ERROR, f'fault (0 V): {self._sup.fault}')
        if self.phase_lock is not None:
            self._retime(self.phase_lock.on_tick())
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
            decision = self._control.tick(t, self._in.q, lambda: self._in.problem(t))
        for warning in decision.warnings:
            self._node.get_logger().warn(warning)
        if decision.rearm is not None:
            self.log_running(decision.rearm)
        if decision.latched is not None:
            self.zero_now()
            self.fault_latched(decision.latched)
        if decision.command is Command.ZERO:
            if self._sup.state is State.WAITING:
                self._status.inputs(self._in.problem(t, detail=False))
                self._publish_command(np.zeros(3))
                self._status.control(Level.WARN, self.waiting_message(t))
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

    def _clock_jumped_back(self, t: float) -> None:
        """Forget the old time line: a simulated clock restarted.

        Every time held is from the old time line.
        """
        self.enter_fault(f'the clock jumped back from {self._t_last_tick:.3f} s to '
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
        self.counters.late_ticks += 1
        self.enter_fault(late)
        return True

    def watchdog_error(self, exc: Exception) -> bool:
        """Log an exception of the watchdog's check; False once the context is shut down."""
        if not self._node.context.ok():
            return False
        self._node.get_logger().error(f'loop watchdog: {exc!r}', throttle_duration_sec=10.0)
        return True

    def check_loop(self, now: float) -> None:
        """Run the watchdog thread's check (``now``: time.monotonic(), s)."""
        last = self._tick_wall
        if not self._sup.active or last is None:
            return
        verdict = self._loop.judge_silence(now - last, self._sup.faulted)
        if verdict.silent is not None:
            self._status.timing(Level.ERROR, verdict.silent)
            self._status.control(Level.ERROR, verdict.silent)
        if verdict.stalled is not None:
            self.enter_fault(verdict.stalled)

    def _step(self, t: float) -> None:
        """Run the loop's step, then send its command unless a fault or an e-stop came."""
        step_wall = time.monotonic()
        inp = self._in
        assert inp.q is not None and inp.pressures is not None
        if (self._t_last_tick is not None
                and t - self._t_last_tick > self._period + self._params.stale_timeout):
            # trigger samples: a sample queued behind a stall must not step before the
            # tick that judges the stall
            self.enter_fault(f'control loop late: a step {(t - self._t_last_tick) * 1e3:.0f} '
                             'ms after its tick; no catch-up command')
            return
        result = self._control.step(t, ControllerInput(inp.q, inp.pressures, inp.qd,
                                                       inp.t_sample))
        counters = self.counters
        if result.gains_change is not None:
            counters.gains_change = result.gains_change
            self._node.get_logger().info(f'gains changed: {result.gains_change}; the '
                                         'trajectory goes on')
        if result.compute_s is not None:
            counters.compute_s = result.compute_s
            counters.compute_max_s = max(counters.compute_max_s, result.compute_s)
        if result.fault is not None:
            self.enter_fault(result.fault)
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
            if held_s > self._params.stale_timeout and not use_sim_time(self._node):
                self.enter_fault(f"control loop stalled: the step's command is "
                                 f"{held_s * 1e3:.0f} ms old; not sent")
                return
            self._publish_command(result.u)
        if self.plots is not None:
            self.plots.publish(t, result.reference, result.signals, counters.compute_s)
        clamped, message = self._control.progress(t)
        self._status.control(Level.WARN if clamped else Level.OK, message)

    # ------------------------------------------------------------------ samples
    @callback('/joint_states')
    def on_joint_states(self, msg: JointState) -> None:
        """Take a /joint_states message."""
        t = self._now()
        try:
            fresh = self._in.joint_state(t, msg, use_sim_time(self._node))
        except InputRejected as exc:
            self._reject_input(exc)
            return
        if fresh:                        # a repeated stamp is the same sample again
            self._new_joints = True
            if self.phase_lock is not None:
                self.phase_lock.on_sample(self._in.t_sample)
            self._step_on_samples(t)

    @callback('/cylinder_pressures')
    def on_pressures(self, msg: Float64MultiArray) -> None:
        """Take a /cylinder_pressures message."""
        t = self._now()
        try:
            self._in.pressure_sample(t, msg, use_sim_time(self._node))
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
                if self.phase_lock is not None:
                    self._retime(self.phase_lock.on_step(self._t_armed, t))

    def _reject_input(self, exc: InputRejected) -> None:
        self.counters.rejected += 1
        self.enter_fault(f'invalid {exc.topic}: {exc}')

    def _count_commanders(self, now: bool = False) -> None:
        """Count the other publishers of the valve commands (a graph query, about 15 µs).

        Every ``COMMANDERS_CHECK_S``, or at once with ``now``.
        """
        self._commanders_countdown -= 1
        if now or self._commanders_countdown <= 0:
            self._commanders_countdown = self._commanders_every
            self._in.other_commanders = self._node.count_publishers(self._in.valve_topic) - 1

    def waiting_message(self, t: float) -> str:
        """Return the control status's text while WAITING at node-clock time ``t`` (s)."""
        clock = ' and /clock' if use_sim_time(self._node) and t == 0.0 else ''
        return f'waiting for valid inputs{clock}: {self._in.problem(t, detail=False)}'

    def log_running(self, why: str) -> None:
        """Log the arming (RUNNING) and the position held."""
        self._node.get_logger().info(f'running ({why}): holding {format_vector(self._in.q)} rad')

    # ------------------------------------------------------------------ commands, faults
    def _publish_command(self, u: FloatArray | list[float]) -> None:
        """``u`` (V, the contract's sense) on /valve_voltages.

        Through the bridge mapping (valve_sign * valve_scale); nothing while not active (no
        publisher).
        """
        with self._command_lock:
            self._valves.publish(u)

    def zero_now(self) -> None:
        """Disarm a step waiting for samples and publish 0 V (a latch's first word)."""
        with self._command_lock:
            self._step_armed = False
            self._publish_command(np.zeros(3))

    def enter_fault(self, reason: str) -> None:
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
            self.fault_latched(reason)

    def fault_latched(self, reason: str) -> None:
        """Say a latched fault: the log's error and the control status's ERROR."""
        self._node.get_logger().error(f'fail-safe, valves at 0 V: {reason}. Resumes on ~/reset '
                                      '(or deactivate, then activate) once the inputs are valid')
        self._status.control(Level.ERROR, f'fault (0 V): {reason}')

    def internal_error(self, what: str, exc: Exception) -> None:
        """Fail safe on an exception of the node's own code in ``what``, logged once."""
        if self._sup.fault is None:
            self._node.get_logger().error(f'error in {what}:\n{traceback.format_exc()}')
        try:
            self.enter_fault(f'error in {what}: {exc!r}')
        except Exception:  # noqa: BLE001 - e.g. the context is shutting down
            pass
