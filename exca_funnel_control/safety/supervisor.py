# SPDX-License-Identifier: Apache-2.0
"""The controller's supervisor: its states, the events that move it, and the latch rule.

Pure: no rclpy, no clock, no locks. The node (``funnel_controller``) feeds it events and
does what it answers; the node's caller serialises the events (the node's command lock).

States (the ``state`` value on /diagnostics)::

    UNCONFIGURED --configure--> INACTIVE --activate--> WAITING
    WAITING  --tick, inputs valid--> RUNNING (re-arm: hold the measured position)
    WAITING  --trajectory accepted--> RUNNING (re-arm, then follow it)
    RUNNING  --tick, inputs not valid | fault detected | e-stop pressed--> FAULT
    WAITING  --fault detected | e-stop pressed--> FAULT
    FAULT    --reset requested and carried out at the next tick--> RUNNING (re-arm)
    WAITING, RUNNING, FAULT --deactivate--> INACTIVE;  INACTIVE --cleanup--> UNCONFIGURED

Commands: WAITING and FAULT command 0 V at every tick, RUNNING runs the controller;
UNCONFIGURED and INACTIVE command nothing (the node has no valve publisher then).
RUNNING covers following a trajectory and holding a position (a hold is a trajectory).

The latch rule:

- every fault detected while active latches (FAULT) with its first reason; later faults
  change nothing (the command is already 0 V), except that an e-stop publishes 0 V again;
- not active, a fault is not latched (the node commands nothing then);
- a latched fault clears only by re-arming: ``~/reset`` (then the next tick), or
  ``deactivate`` then ``activate``; never by a trajectory or by the inputs recovering;
- ``~/reset`` is refused, with the reason, while not active, while the e-stop is pressed,
  while the inputs are not valid, and after a rejected input sample until enough valid
  samples in a row have come (the node judges the inputs and that wait);
- an accepted reset only asks: the next tick re-arms if the inputs are still valid, and
  not if an e-stop was pressed after the request;
- ``activate`` is refused while the e-stop is pressed; it clears any fault.

The e-stop is a latched fault (FAULT, with :attr:`Supervisor.estop_latched`), not a
state of its own: the contract names it a latched fault and /diagnostics reports FAULT.
"""
from __future__ import annotations

from collections.abc import Callable
import dataclasses
import enum

#: the fault reason of a pressed e-stop
ESTOP_REASON = 'emergency stop (/emergency_stop true)'


class State(str, enum.Enum):
    """The supervisor's states; the value is the name /diagnostics reports."""

    UNCONFIGURED = 'UNCONFIGURED'
    INACTIVE = 'INACTIVE'
    WAITING = 'WAITING'
    RUNNING = 'RUNNING'
    FAULT = 'FAULT'


#: the states of an active (armed) controller
ACTIVE_STATES = frozenset({State.WAITING, State.RUNNING, State.FAULT})


class Command(enum.Enum):
    """What a control tick sends to the valves."""

    NOTHING = 'nothing'   #: publish nothing this tick
    ZERO = 'zero'         #: 0 V
    RUN = 'run'           #: the controller's command


@dataclasses.dataclass(frozen=True)
class FaultOutcome:
    """The answer to a fault or e-stop event.

    Attributes
    ----------
    latched
        The fault latched now (the node logs it once and reports ERROR).
    publish_zero
        The node publishes 0 V now.
    """

    latched: bool
    publish_zero: bool


@dataclasses.dataclass(frozen=True)
class TickDecision:
    """What a control tick does.

    Attributes
    ----------
    command
        What the valves get this tick.
    rearm
        Why the controller re-arms this tick (hold the measured position with a fresh
        controller state), or None.
    latched
        The fault that latched this tick (the inputs stopped being valid), or None.
    warnings
        What to log as a warning (a reset not carried out, and why).
    """

    command: Command
    rearm: str | None = None
    latched: str | None = None
    warnings: tuple[str, ...] = ()


@dataclasses.dataclass(frozen=True)
class _ResetRequest:
    estop_presses: int     # e-stops pressed when the request was made
    why: str


class Supervisor:
    """The state machine of the module docstring; see there for the rules."""

    def __init__(self) -> None:
        self.state = State.UNCONFIGURED
        #: the latched fault's reason (kept when deactivated, cleared on activate/re-arm)
        self.fault: str | None = None
        #: the last /emergency_stop value
        self.estop_pressed = False
        #: the latched fault is (or began as) an e-stop
        self.estop_latched = False
        #: e-stops pressed so far: a reset asked before one is void
        self.estop_presses = 0
        self._reset_request: _ResetRequest | None = None

    # ------------------------------------------------------------------ reading
    @property
    def active(self) -> bool:
        """Armed: the node has a valve publisher and a loop."""
        return self.state in ACTIVE_STATES

    @property
    def running(self) -> bool:
        """The controller's command goes to the valves."""
        return self.state is State.RUNNING

    @property
    def faulted(self) -> bool:
        return self.state is State.FAULT

    @property
    def reset_pending(self) -> bool:
        return self._reset_request is not None

    @property
    def wants_fresh_inputs(self) -> bool:
        """Let the next tick re-arm.

        The node recounts the valve commanders before it judges the inputs (a second commander must
        be seen before any motion).
        """
        return self._reset_request is not None or self.state is State.WAITING

    # ------------------------------------------------------------------ lifecycle
    def configure(self) -> None:
        self.state = State.INACTIVE

    def release(self) -> None:
        """cleanup, shutdown or an error in a transition."""
        self.state = State.UNCONFIGURED

    def activate(self) -> str | None:
        """Arm (WAITING, any fault cleared).

        The refusal's text instead while the e-stop is pressed.
        """
        if self.estop_pressed:
            return ('activate refused: the emergency stop is active (publish false on '
                    '/emergency_stop first)')
        self.fault = None
        self.estop_latched = False
        self._reset_request = None
        self.state = State.WAITING
        return None

    def deactivate(self) -> None:
        """Disarm (INACTIVE); a latched fault's reason is kept until the next activate."""
        if self.active:
            self.state = State.INACTIVE

    # ------------------------------------------------------------------ faults, e-stop
    def fault_detected(self, reason: str, always_publish: bool = False) -> FaultOutcome:
        """Take a fault (stale or invalid input, breach, late loop, error...).

        Latches while active; already latched, nothing changes (0 V again only if
        ``always_publish``).
        """
        if not self.active:
            return FaultOutcome(latched=False, publish_zero=False)
        if self.state is State.FAULT:
            return FaultOutcome(latched=False, publish_zero=always_publish)
        self.state = State.FAULT
        self.fault = reason
        return FaultOutcome(latched=True, publish_zero=True)

    def emergency_stop(self, pressed: bool) -> FaultOutcome:
        """Take a /emergency_stop message: pressed and active, 0 V and a latched fault."""
        self.estop_pressed = pressed
        if not pressed:
            return FaultOutcome(latched=False, publish_zero=False)
        self.estop_presses += 1
        if not self.active:
            return FaultOutcome(latched=False, publish_zero=False)
        self.estop_latched = True
        return self.fault_detected(ESTOP_REASON, always_publish=True)

    # ------------------------------------------------------------------ operator
    def request_reset(self, lifecycle: str, inputs_problem: str | None,
                      reset_wait: str | None) -> str | None:
        """``~/reset``: None if accepted (the next tick re-arms), else why not.

        Parameters
        ----------
        lifecycle
            The lifecycle state's label (for the refusal while not active).
        inputs_problem
            Why the inputs are not valid now, or None.
        reset_wait
            What the reset still waits for after a rejected sample, or None.
        """
        if not self.active:
            return f'the controller is {lifecycle}, not active: activate arms it'
        if self.estop_pressed:
            return 'emergency stop still active: publish false on /emergency_stop first'
        if inputs_problem is not None:
            return f'cannot reset: {inputs_problem}'
        if reset_wait is not None:
            return f'cannot reset yet: {reset_wait}'
        self._reset_request = _ResetRequest(self.estop_presses, 'reset service')
        return None

    def trajectory_refusal(self, lifecycle: str) -> str | None:
        """Why a trajectory is rejected whatever it holds.

        Or None (then the node judges the trajectory and the inputs).
        """
        if not self.active:
            return f'the controller is {lifecycle}, not active (activate arms it)'
        if self.estop_latched:
            return ('the emergency stop is latched; call ~/reset once /emergency_stop is '
                    'false')
        if self.fault is not None:
            # since 0.2 a trajectory, which any node may publish, never re-arms
            return (f'a fault is latched ({self.fault}); call ~/reset (or deactivate, then '
                    'activate) once the inputs are valid')
        return None

    def trajectory_accepted(self) -> tuple[str | None, str | None]:
        """Take a valid trajectory with valid inputs; return ``(rearm, refusal)``.

        WAITING re-arms first (``rearm`` says why), refused if an e-stop is pressed (``refusal``).
        """
        if self.state is not State.WAITING:
            return None, None
        refusal = self._rearm('first trajectory')
        return (None, refusal) if refusal else ('first trajectory', None)

    # ------------------------------------------------------------------ the loop
    def tick(self, inputs_problem: Callable[[], str | None]) -> TickDecision:
        """Take a control tick.

        ``inputs_problem()`` says why the inputs are not valid now (or None), asked only when the
        decision depends on it.
        """
        warnings: list[str] = []
        rearm = latched = None
        cache: list[str | None] = []

        def problem() -> str | None:
            if not cache:
                cache.append(inputs_problem())
            return cache[0]

        request, self._reset_request = self._reset_request, None
        if request is not None:
            if problem() is not None:
                warnings.append(f'~/reset not carried out: {problem()}')
            else:
                refusal = self._rearm(request.why, request.estop_presses)
                if refusal:
                    warnings.append(refusal)
                else:
                    rearm = request.why
        if self.state is State.WAITING:
            if problem() is not None:
                return TickDecision(Command.ZERO, rearm, None, tuple(warnings))
            refusal = self._rearm('inputs valid')
            if refusal:
                # an e-stop came meanwhile: it has published its 0 V itself
                return TickDecision(Command.NOTHING, rearm, None, (*warnings, refusal))
            rearm = 'inputs valid'
        elif self.state is State.RUNNING:
            reason = problem()
            if reason is not None and self.fault_detected(reason).latched:
                latched = reason
        command = Command.RUN if self.state is State.RUNNING else Command.ZERO
        return TickDecision(command, rearm, latched, tuple(warnings))

    def _rearm(self, why: str, estop_presses: int | None = None) -> str | None:
        """Clear any fault and run (the node holds the measured position).

        Refused while the e-stop is pressed or when one came after the request (``estop_presses``).
        """
        if self.estop_pressed or (estop_presses is not None
                                  and estop_presses != self.estop_presses):
            return f'not re-armed ({why}): an emergency stop came'
        self.fault = None
        self.estop_latched = False
        self.state = State.RUNNING
        return None
