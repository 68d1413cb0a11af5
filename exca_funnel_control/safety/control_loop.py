# SPDX-License-Identifier: Apache-2.0
"""The controller's loop: the core controller, its reference, the step and the command.

Pure: no rclpy, no locks, no clock of its own (time goes in; the compute time is read on
a clock the caller passes). ``funnel_controller`` feeds it the Supervisor's ticks, the
measurements and the trajectories, and publishes what it answers.

A step at node-clock time ``t`` (s)::

    gains change pending  -> apply it (the learned state kept where it still means something)
    dt = t - t_last_step  (one period for the first step; dt <= 0: no command)
    r = trajectory(t);  out = controller.step(t, dt, measurement, r)
    breach | u not 3 finite values | valve watchdog  -> a fault (the caller latches it)
    else  u = clip(u, -u_max, u_max)                 -> the command

The reference is a trajectory from the moment the Supervisor re-arms: a hold of the
measured position, then the trajectories the node accepts, spliced onto it.
"""
from __future__ import annotations

from collections.abc import Callable
import dataclasses
import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from exca_funnel_control.model.types import Controller, ControllerInput, Reference
from exca_funnel_control.reference.trajectory import WaypointTrajectory
from exca_funnel_control.safety.monitor import ValveWatchdog
from exca_funnel_control.safety.supervisor import Supervisor, TickDecision

FloatArray = NDArray[np.float64]


@dataclasses.dataclass(frozen=True)
class StepResult:
    """What one step answers.

    Attributes
    ----------
    u
        The command to publish (V, 3 values, clamped to the valve range), or None: no
        command this step (a fault, or the clock has not advanced).
    fault
        Why the step failed safe (breach, bad command, unresponsive valves), or None.
    gains_change
        What a gains change applied at this step kept, or None.
    reference
        The reference the step ran on (None when it did not run).
    signals
        The controller's internals of the step (for the plot topics).
    compute_s
        The controller's compute time (s, on the caller's clock), None when it did not run.
    """

    u: list[float] | None = None
    fault: str | None = None
    gains_change: str | None = None
    reference: Reference | None = None
    signals: Any = None
    compute_s: float | None = None


class ControlLoop:
    """The core controller, its gains, its reference and its step.

    Parameters
    ----------
    supervisor
        The controller's state machine (the loop asks it at every tick).
    gains
        The controller's gains dataclass in force.
    period_s
        The control period (s): the first step's ``dt``.
    clock
        Reads the compute time (s), e.g. ``time.perf_counter``.
    """

    def __init__(self, supervisor: Supervisor, gains: Any, period_s: float,
                 clock: Callable[[], float]) -> None:
        self.sup = supervisor
        self.gains = gains
        self.pending_gains: Any = None
        self.period_s = period_s
        self._clock = clock
        self.controller: Controller | None = None
        #: the running reference (None until the first re-arm after activate)
        self.trajectory: WaypointTrajectory | None = None
        self._t_last_step: float | None = None
        self._build: Callable[[Any], Controller] | None = None
        self._name = ''
        self._u_max = 0.0
        self._watchdog: ValveWatchdog | None = None

    # ------------------------------------------------------------------ lifecycle
    def configure(self, name: str, build: Callable[[Any], Controller], u_max_V: float,
                  watchdog: ValveWatchdog) -> None:
        """Build the controller ``name`` from the gains in force (``build(gains)``)."""
        self._name = name
        self._build = build
        self._u_max = float(u_max_V)
        self._watchdog = watchdog
        self.controller = build(self.gains)

    def warm_up(self, q: FloatArray, p: FloatArray) -> None:
        """Run one dry step at ``q`` (rad), ``p`` (Pa), then reset.

        The first real step then does not pay for lazy set-up (caches, compilation).
        """
        assert self.controller is not None
        self.controller.restart_funnel(0.0)
        self.controller.step(self.period_s, self.period_s,
                             ControllerInput(q, p, np.zeros(3)), Reference.hold(q))
        self.controller.reset()

    def release(self) -> None:
        """Let the controller go (cleanup, shutdown or an error)."""
        self.controller = None

    def activate(self) -> None:
        """Arm anew: no reference until the first re-arm, a fresh controller state."""
        assert self.controller is not None and self._watchdog is not None
        self.trajectory = None
        self._t_last_step = None
        self.controller.reset()
        self._watchdog.reset()

    def forget_last_step(self) -> None:
        """Make the next step a first step again (the clock jumped back)."""
        self._t_last_step = None

    # ------------------------------------------------------------------ ticks, references
    def tick(self, t: float, q: FloatArray | None,
             inputs_problem: Callable[[], str | None]) -> TickDecision:
        """Ask the Supervisor at a tick at ``t``; a re-arm holds ``q`` (rad)."""
        decision = self.sup.tick(inputs_problem)
        if decision.rearm is not None:
            self.rearm(t, q)
        return decision

    def rearm(self, t: float, q: FloatArray | None) -> None:
        """Hold the measured position ``q`` (rad) from ``t`` with a fresh controller state."""
        assert q is not None and self.controller is not None and self._watchdog is not None
        self.trajectory = WaypointTrajectory.hold(q, t)
        self.controller.reset()
        self.controller.restart_funnel(t)
        self._watchdog.reset()
        self._t_last_step = None

    def follow(self, spliced: WaypointTrajectory, start_s: float) -> None:
        """Follow the accepted trajectory ``spliced``; the funnel's time starts at ``start_s``."""
        assert self.controller is not None
        self.trajectory = spliced
        self.controller.restart_funnel(start_s)

    # ------------------------------------------------------------------ gains
    def request_gains(self, gains: Any) -> None:
        """Take a validated gains change: the next step applies it."""
        self.pending_gains = gains

    def apply_gains(self, t: float) -> str:
        """Apply the pending gains at ``t``; return what the change kept.

        The controller keeps its learned state (weights, observer, integrators, filters)
        where it still means something (``with_gains``, as control_toolbox's PID keeps its
        integrator); one without ``with_gains`` is rebuilt.
        """
        self.gains, self.pending_gains = self.pending_gains, None
        assert self.controller is not None and self._build is not None
        with_gains = getattr(self.controller, 'with_gains', None)
        if callable(with_gains):
            self.controller, reset = with_gains(self.gains, t)
            return ('learned state kept' if not reset else
                    'learned state kept except: ' + '; '.join(reset))
        self.controller = self._build(self.gains)
        self.controller.restart_funnel(t)
        return 'controller rebuilt: its learned state is reset (it cannot keep it)'

    # ------------------------------------------------------------------ the step
    def step(self, t: float, measurement: ControllerInput) -> StepResult:
        """One control step at ``t`` (s) on ``measurement``; see the module docstring."""
        assert self.trajectory is not None and self.controller is not None
        assert self._watchdog is not None
        kept = self.apply_gains(t) if self.pending_gains is not None else None
        dt = self.period_s if self._t_last_step is None else t - self._t_last_step
        if dt <= 0.0:
            return StepResult(gains_change=kept)   # the clock has not advanced (sim time)
        reference = self.trajectory.sample(t)
        start = self._clock()
        out = self.controller.step(t, dt, measurement, reference)
        compute_s = self._clock() - start
        self._t_last_step = t
        ran = {'gains_change': kept, 'reference': reference, 'signals': out.signals,
               'compute_s': compute_s}
        if out.breach is not None:
            return StepResult(fault=str(out.breach), **ran)
        # from here to the publish is the latency path: floats, not numpy calls on 3 values
        u_arr = np.asarray(out.u, dtype=float)
        u = u_arr.tolist() if u_arr.shape == (3,) else []
        if len(u) != 3 or not all(map(math.isfinite, u)):
            return StepResult(fault=f'controller {self._name} returned the command {u_arr}: '
                              'not 3 finite values', **ran)
        u_max = self._u_max
        u = [min(max(v, -u_max), u_max) for v in u]
        unresponsive = self._watchdog.update(t, measurement.q, u)
        if unresponsive is not None:
            return StepResult(fault=unresponsive, **ran)
        return StepResult(u=u, **ran)

    def progress(self, t: float) -> tuple[bool, str]:
        """Return ``(clamped, message)``: what the loop does at ``t``, for the control status.

        ``clamped``: the trajectory checks clamped the reference (trajectory.py), a warning.
        """
        assert self.trajectory is not None
        traj = self.trajectory
        what = 'holding position' if t >= traj.end_time else 'following trajectory'
        if traj.clamps:
            return True, (f'{what}; reference clamped {traj.clamps} times (last '
                          f'{traj.last_clamp})')
        return False, what
