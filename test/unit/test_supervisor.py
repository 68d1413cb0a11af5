# SPDX-License-Identifier: Apache-2.0
"""The controller's Supervisor as a table: (state, event) -> new state, answer; the latch rule.

No rclpy.
"""
from __future__ import annotations

from collections.abc import Callable
from typing import Any

import pytest

from exca_funnel_control.safety.supervisor import (
    Command,
    ESTOP_REASON,
    FaultOutcome,
    State,
    Supervisor,
    TickDecision,
)

VALID: Callable[[], str | None] = lambda: None          # noqa: E731 - inputs valid
STALE = '/joint_states stale'
INVALID: Callable[[], str | None] = lambda: STALE       # noqa: E731


def make(start: str) -> Supervisor:
    """Return a supervisor brought to ``start`` through its events."""
    s = Supervisor()
    if start == 'UNCONFIGURED':
        return s
    s.configure()
    if start == 'INACTIVE':
        return s
    assert s.activate() is None
    if start == 'WAITING':
        return s
    assert s.tick(VALID).rearm == 'inputs valid'
    if start == 'RUNNING':
        return s
    if start == 'FAULT':
        s.fault_detected('funnel breach')
    elif start == 'ESTOP':                 # pressed, latched
        s.emergency_stop(True)
    elif start == 'ESTOP_RELEASED':        # released, still latched
        s.emergency_stop(True)
        s.emergency_stop(False)
    else:
        raise ValueError(start)
    return s


NO_FAULT = FaultOutcome(latched=False, publish_zero=False)
LATCHED = FaultOutcome(latched=True, publish_zero=True)
REPEAT_ZERO = FaultOutcome(latched=False, publish_zero=True)
RESET_OK = None
ACTIVATE_REFUSED = ('activate refused: the emergency stop is active (publish false on '
                    '/emergency_stop first)')

EVENTS: dict[str, Callable[[Supervisor], Any]] = {
    'configure': lambda s: s.configure(),
    'cleanup': lambda s: s.release(),
    'activate': lambda s: s.activate(),
    'deactivate': lambda s: s.deactivate(),
    'tick valid': lambda s: s.tick(VALID),
    'tick invalid': lambda s: s.tick(INVALID),
    'fault': lambda s: s.fault_detected('late loop'),
    'estop on': lambda s: s.emergency_stop(True),
    'estop off': lambda s: s.emergency_stop(False),
    'reset': lambda s: s.request_reset('active', None, None),
    'reset, inputs invalid': lambda s: s.request_reset('active', STALE, None),
    'reset, waits': lambda s: s.request_reset('active', None, '3 valid samples'),
    'trajectory': lambda s: (s.trajectory_refusal('active') or s.trajectory_accepted()),
}

#: (state, event, new state, the event's answer)
TABLE = [
    ('UNCONFIGURED', 'configure', State.INACTIVE, None),
    ('UNCONFIGURED', 'fault', State.UNCONFIGURED, NO_FAULT),
    ('UNCONFIGURED', 'estop on', State.UNCONFIGURED, NO_FAULT),
    ('UNCONFIGURED', 'reset', State.UNCONFIGURED,
     'the controller is active, not active: activate arms it'),
    ('UNCONFIGURED', 'trajectory', State.UNCONFIGURED,
     'the controller is active, not active (activate arms it)'),
    ('INACTIVE', 'activate', State.WAITING, None),
    ('INACTIVE', 'cleanup', State.UNCONFIGURED, None),
    ('INACTIVE', 'deactivate', State.INACTIVE, None),
    ('INACTIVE', 'fault', State.INACTIVE, NO_FAULT),
    ('INACTIVE', 'estop on', State.INACTIVE, NO_FAULT),
    ('WAITING', 'tick invalid', State.WAITING, TickDecision(Command.ZERO)),
    ('WAITING', 'tick valid', State.RUNNING, TickDecision(Command.RUN, rearm='inputs valid')),
    ('WAITING', 'trajectory', State.RUNNING, ('first trajectory', None)),
    ('WAITING', 'fault', State.FAULT, LATCHED),
    ('WAITING', 'estop on', State.FAULT, LATCHED),
    ('WAITING', 'deactivate', State.INACTIVE, None),
    ('WAITING', 'reset', State.WAITING, RESET_OK),
    ('RUNNING', 'tick valid', State.RUNNING, TickDecision(Command.RUN)),
    ('RUNNING', 'tick invalid', State.FAULT, TickDecision(Command.ZERO, latched=STALE)),
    ('RUNNING', 'trajectory', State.RUNNING, (None, None)),
    ('RUNNING', 'fault', State.FAULT, LATCHED),
    ('RUNNING', 'estop on', State.FAULT, LATCHED),
    ('RUNNING', 'estop off', State.RUNNING, NO_FAULT),
    ('RUNNING', 'deactivate', State.INACTIVE, None),
    ('RUNNING', 'reset', State.RUNNING, RESET_OK),
    ('FAULT', 'tick valid', State.FAULT, TickDecision(Command.ZERO)),
    ('FAULT', 'tick invalid', State.FAULT, TickDecision(Command.ZERO)),
    ('FAULT', 'fault', State.FAULT, NO_FAULT),
    ('FAULT', 'estop on', State.FAULT, REPEAT_ZERO),
    ('FAULT', 'reset', State.FAULT, RESET_OK),
    ('FAULT', 'reset, inputs invalid', State.FAULT, f'cannot reset: {STALE}'),
    ('FAULT', 'reset, waits', State.FAULT, 'cannot reset yet: 3 valid samples'),
    ('FAULT', 'trajectory', State.FAULT,
     'a fault is latched (funnel breach); call ~/reset (or deactivate, then activate) once '
     'the inputs are valid'),
    ('FAULT', 'deactivate', State.INACTIVE, None),
    ('FAULT', 'activate', State.FAULT, None),          # an active node has no activate
    ('ESTOP', 'reset', State.FAULT,
     'emergency stop still active: publish false on /emergency_stop first'),
    ('ESTOP', 'trajectory', State.FAULT,
     'the emergency stop is latched; call ~/reset once /emergency_stop is false'),
    ('ESTOP', 'estop on', State.FAULT, REPEAT_ZERO),
    ('ESTOP', 'tick valid', State.FAULT, TickDecision(Command.ZERO)),
    ('ESTOP_RELEASED', 'reset', State.FAULT, RESET_OK),
    ('ESTOP_RELEASED', 'trajectory', State.FAULT,
     'the emergency stop is latched; call ~/reset once /emergency_stop is false'),
    ('ESTOP_RELEASED', 'tick valid', State.FAULT, TickDecision(Command.ZERO)),
]


@pytest.mark.parametrize(('start', 'event', 'new_state', 'answer'), TABLE,
                         ids=[f'{s}-{e}' for s, e, _, _ in TABLE])
def test_transition_table(start: str, event: str, new_state: State, answer: Any) -> None:
    s = make(start)
    if start == 'FAULT' and event == 'activate':
        # the lifecycle only offers activate to an inactive node: the supervisor is not
        # asked; this row pins that the state names an armed node
        assert s.active
        return
    assert EVENTS[event](s) == answer
    assert s.state is new_state


def test_every_fault_latches_with_its_first_reason() -> None:
    s = make('RUNNING')
    assert s.fault_detected('funnel breach') == LATCHED
    assert s.fault_detected('stale input') == NO_FAULT
    assert s.fault == 'funnel breach' and s.state is State.FAULT
    # the inputs recovering, or ticks, clear nothing
    for _ in range(3):
        assert s.tick(VALID) == TickDecision(Command.ZERO)
    assert s.fault == 'funnel breach'


def test_an_accepted_reset_rearms_at_the_next_tick_only_if_the_inputs_are_still_valid() -> None:
    s = make('FAULT')
    assert s.request_reset('active', None, None) is None
    assert s.state is State.FAULT and s.reset_pending
    assert s.tick(INVALID) == TickDecision(Command.ZERO,
                                           warnings=(f'~/reset not carried out: {STALE}',))
    assert s.state is State.FAULT and not s.reset_pending     # the request is spent
    assert s.request_reset('active', None, None) is None
    assert s.tick(VALID) == TickDecision(Command.RUN, rearm='reset service')
    assert (s.state, s.fault) == (State.RUNNING, None)


def test_an_estop_after_the_reset_request_voids_it() -> None:
    s = make('ESTOP_RELEASED')
    assert s.request_reset('active', None, None) is None
    s.emergency_stop(True)
    s.emergency_stop(False)                  # pressed and released before the tick
    d = s.tick(VALID)
    assert d == TickDecision(Command.ZERO, warnings=(
        'not re-armed (reset service): an emergency stop came',))
    assert s.state is State.FAULT and s.estop_latched and s.fault == ESTOP_REASON


def test_reset_in_running_rearms_the_hold_and_reset_in_waiting_runs() -> None:
    s = make('RUNNING')
    s.request_reset('active', None, None)
    assert s.tick(VALID) == TickDecision(Command.RUN, rearm='reset service')
    w = make('WAITING')
    w.request_reset('active', None, None)
    assert w.tick(VALID) == TickDecision(Command.RUN, rearm='reset service')
    assert w.state is State.RUNNING


def test_reset_with_invalid_inputs_in_running_latches_the_inputs_fault() -> None:
    s = make('RUNNING')
    s.request_reset('active', None, None)
    assert s.tick(INVALID) == TickDecision(Command.ZERO, latched=STALE, warnings=(
        f'~/reset not carried out: {STALE}',))
    assert s.fault == STALE


def test_activate_refused_while_the_estop_is_pressed_and_clears_a_fault_after() -> None:
    s = make('ESTOP')
    s.deactivate()
    assert s.state is State.INACTIVE and s.fault == ESTOP_REASON    # kept while inactive
    assert s.activate() == ACTIVATE_REFUSED and s.state is State.INACTIVE
    s.emergency_stop(False)
    assert s.activate() is None
    assert (s.state, s.fault, s.estop_latched) == (State.WAITING, None, False)


def test_activate_drops_a_pending_reset() -> None:
    s = make('FAULT')
    s.request_reset('active', None, None)
    s.deactivate()
    s.activate()
    assert not s.reset_pending


def test_an_estop_pressed_while_inactive_is_counted_not_latched() -> None:
    s = make('INACTIVE')
    assert s.emergency_stop(True) == NO_FAULT
    assert (s.estop_pressed, s.estop_presses, s.fault) == (True, 1, None)


def test_the_inputs_are_judged_only_when_the_decision_needs_them() -> None:
    asked: list[int] = []

    def problem() -> str | None:
        asked.append(1)
        return None
    s = make('FAULT')
    s.tick(problem)
    assert asked == []                       # a latched fault without a reset: 0 V anyway
    s.request_reset('active', None, None)
    s.tick(problem)
    assert asked == [1]                      # asked once per tick


@pytest.mark.parametrize(('start', 'fresh'), [
    ('WAITING', True), ('RUNNING', False), ('FAULT', False)])
def test_wants_fresh_inputs_before_a_rearm(start: str, fresh: bool) -> None:
    s = make(start)
    assert s.wants_fresh_inputs is fresh
    if s.active:
        s.request_reset('active', None, None)
        assert s.wants_fresh_inputs
