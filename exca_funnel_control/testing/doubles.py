# SPDX-License-Identifier: Apache-2.0
"""A stand-in for the core controller, for tests of the node around it.

Given to ``funnel_controller`` as its ``controller_factory`` (or to
:class:`~exca_funnel_control.testing.ControllerHarness`), :class:`ProportionalDouble`
makes the command a plain function of what the node hands the controller, so that a
test sees what the node does (its rules, its 0 V, its faults) and not what a funnel law
would make of a machine that is not there. Pure: imports numpy and the model's types.
"""
from __future__ import annotations

import math

import numpy as np

from exca_funnel_control.model.types import (
    ControllerInput,
    ControlOutput,
    FunnelBreach,
    Reference,
)


class ProportionalDouble:
    r"""u = -kp (q - q_ref) (V), clipped to +-10 V; a funnel breach once \|e1\| >= ``bound``.

    Implements :class:`~exca_funnel_control.model.types.Controller`. Parameters: ``kp``
    (V/rad); ``bound`` (rad): the stage-1 funnel it reports a breach of (``math.inf``: it
    never does); ``f1`` (rad): the funnel reported in the signals (None: ``bound``);
    ``signals``: False reports no signals at all (the node's plot topics stay empty).

    It records every call: ``resets`` (a count), ``restarts`` (each ``t``, s), ``steps``
    (each ``(t, dt)``, s), ``samples`` (each measurement's ``t_sample``) and
    ``references`` (each :class:`~exca_funnel_control.model.types.Reference`).
    """

    name = 'double'

    def __init__(self, kp: float = 10.0, bound: float = math.inf, f1: float | None = None,
                 signals: bool = True) -> None:
        self.kp, self.bound = kp, bound
        self.f1 = bound if f1 is None else f1
        self.signals = signals
        self.resets = 0
        self.restarts: list[float] = []
        self.steps: list[tuple[float, float]] = []
        self.samples: list[float | None] = []
        self.references: list[Reference] = []

    def reset(self) -> None:
        self.resets += 1

    def restart_funnel(self, t: float) -> None:
        self.restarts.append(t)

    def step(self, t: float, dt: float, measurement: ControllerInput,
             reference: Reference) -> ControlOutput:
        self.steps.append((t, dt))
        self.samples.append(measurement.t_sample)
        self.references.append(reference)
        e1 = measurement.q - reference.q
        breach = None
        if np.any(np.abs(e1) >= self.bound):
            j = int(np.argmax(np.abs(e1)))
            breach = FunnelBreach(1, j, float(e1[j]), self.bound)
        signals = {'e1': e1, 'F1': np.full(3, self.f1)} if self.signals else {}
        return ControlOutput(u=np.clip(-self.kp * e1, -10.0, 10.0), signals=signals,
                             breach=breach)


__all__ = ['ProportionalDouble']
