# SPDX-License-Identifier: Apache-2.0
"""The pure control loop (safety/control_loop.py): its step, gains change and re-arm.

A recording double stands for the core controller, so each case sets the command, the
breach and ``with_gains`` it needs; the Supervisor is the real one.
"""
from __future__ import annotations

import dataclasses
import itertools
from typing import Any

import numpy as np
import pytest

from exca_funnel_control.model.types import ControllerInput, ControlOutput, FunnelBreach
from exca_funnel_control.reference.trajectory import WaypointTrajectory
from exca_funnel_control.safety.control_loop import ControlLoop
from exca_funnel_control.safety.monitor import MonitorSettings, ValveWatchdog
from exca_funnel_control.safety.supervisor import Command, Supervisor

Q0 = np.array([0.1656, -0.8577, -1.4024])        # rad, a pose inside every joint's range
P0 = np.full(6, 5e6)                             # Pa
DT = 0.01                                        # s, the control period


@dataclasses.dataclass(frozen=True)
class Gains:
    """The double's gains."""

    kp: float = 1.0


class Double:
    """Return ``u`` (or ``breach``) and record every call."""

    def __init__(self, gains: Gains, u: Any = (1.0, -2.0, 3.0), keeps: bool = True) -> None:
        self.gains = gains
        self.u = u
        self.breach: FunnelBreach | None = None
        self.steps: list[tuple[float, float, np.ndarray]] = []   # (t, dt, reference q)
        self.resets = 0
        self.restarts: list[float] = []
        if not keeps:
            self.with_gains = None                 # not callable: the loop rebuilds

    def reset(self) -> None:
        self.resets += 1

    def restart_funnel(self, t: float) -> None:
        self.restarts.append(t)

    def step(self, t: float, dt: float, measurement: ControllerInput, reference: Any
             ) -> ControlOutput:
        self.steps.append((t, dt, reference.q.copy()))
        return ControlOutput(np.array(self.u, dtype=float) * self.gains.kp, {'e1': np.zeros(3)},
                             self.breach)

    def with_gains(self, gains: Gains, t: float) -> tuple[Double, list[str]]:
        self.gains = gains
        return self, ['the observer']


def running_loop(keeps: bool = True, u: Any = (1.0, -2.0, 3.0)) -> tuple[ControlLoop, list]:
    """Arm a loop and re-arm it at t = 1 s on Q0; the list holds every controller built."""
    built: list[Double] = []

    def build(gains: Gains) -> Double:
        built.append(Double(gains, u, keeps))
        return built[-1]

    clock = itertools.count(0.0, 0.5)              # each read 0.5 s after the last
    sup = Supervisor()
    loop = ControlLoop(sup, Gains(), DT, lambda: next(clock))
    loop.configure('double', build, 10.0, ValveWatchdog(MonitorSettings()))
    sup.configure()
    assert sup.activate() is None
    loop.activate()
    decision = loop.tick(1.0, Q0, lambda: None)
    assert decision.command is Command.RUN and decision.rearm == 'inputs valid'
    return loop, built


def measured(q: Any = Q0) -> ControllerInput:
    return ControllerInput(np.asarray(q, dtype=float), P0)


def test_a_rearm_holds_the_measured_position_with_a_fresh_controller() -> None:
    loop, built = running_loop()
    c = built[0]
    assert (c.resets, c.restarts) == (2, [1.0])     # activate, then the re-arm at t = 1 s
    result = loop.step(1.0, measured())
    assert result.u == [1.0, -2.0, 3.0] and result.fault is None
    assert result.compute_s == 0.5                 # on the clock the loop was given
    t, dt, q_ref = c.steps[-1]
    assert (t, dt) == (1.0, DT)                    # the first step's dt is one period
    np.testing.assert_array_equal(q_ref, Q0)
    loop.step(1.03, measured())
    assert c.steps[-1][1] == pytest.approx(0.03)   # then the time since the last step
    assert loop.progress(1.03) == (False, 'holding position')


def test_a_clock_that_has_not_advanced_gives_no_command() -> None:
    loop, built = running_loop()
    loop.step(1.0, measured())
    result = loop.step(1.0, measured())
    assert result.u is None and result.fault is None and len(built[0].steps) == 1
    loop.forget_last_step()                        # the clock jumped back: a first step
    assert loop.step(0.5, measured()).u is not None and built[0].steps[-1][1] == DT


def test_the_command_is_clamped_to_the_valve_range() -> None:
    loop, _ = running_loop(u=(25.0, -11.0, 0.5))
    assert loop.step(1.0, measured()).u == [10.0, -10.0, 0.5]


@pytest.mark.parametrize('u, rule', [
    ((float('nan'), 0.0, 0.0), 'not 3 finite values'),
    ((1.0, 2.0), 'not 3 finite values'),
    ((float('inf'), 0.0, 0.0), 'not 3 finite values'),
])
def test_a_command_that_is_not_3_finite_values_is_a_fault(u: Any, rule: str) -> None:
    loop, _ = running_loop(u=u)
    result = loop.step(1.0, measured())
    assert result.u is None and result.fault.startswith('controller double returned')
    assert rule in result.fault


def test_a_funnel_breach_is_a_fault_with_its_reason() -> None:
    loop, built = running_loop()
    built[0].breach = FunnelBreach(1, 0, 0.25, 0.2)
    result = loop.step(1.0, measured())
    assert result.u is None
    assert result.fault == 'funnel breach: |e1| = 0.25 >= F1 = 0.2 on joint 0'
    assert result.signals == {'e1': pytest.approx(np.zeros(3))}


def test_a_gains_change_keeps_the_controller_or_rebuilds_it_at_the_next_step() -> None:
    loop, built = running_loop()
    loop.request_gains(Gains(kp=2.0))
    assert loop.gains == Gains() and loop.pending_gains == Gains(kp=2.0)
    result = loop.step(1.0, measured())
    assert result.gains_change == 'learned state kept except: the observer'
    assert result.u == [2.0, -4.0, 6.0] and len(built) == 1 and loop.pending_gains is None
    assert loop.step(1.01, measured()).gains_change is None

    loop, built = running_loop(keeps=False)
    loop.request_gains(Gains(kp=0.5))
    result = loop.step(1.0, measured())
    assert result.gains_change == ('controller rebuilt: its learned state is reset (it '
                                   'cannot keep it)')
    assert len(built) == 2 and built[1].gains == Gains(kp=0.5) and built[1].restarts == [1.0]
    assert result.u == [0.5, -1.0, 1.5]


def test_an_accepted_trajectory_restarts_the_funnel_at_its_start() -> None:
    loop, built = running_loop()
    goal = WaypointTrajectory([0.0, 1.0], [Q0, Q0 + 0.1], start_time=1.5)
    loop.follow(goal, 1.5)
    assert built[0].restarts[-1] == 1.5 and loop.trajectory is goal
    loop.step(2.0, measured())
    np.testing.assert_allclose(built[0].steps[-1][2], goal.sample(2.0).q, rtol=0, atol=0)
    assert loop.progress(2.0) == (False, 'following trajectory')
    assert loop.progress(2.5) == (False, 'holding position')
