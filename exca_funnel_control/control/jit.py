# SPDX-License-Identifier: Apache-2.0
"""The controllers' compiled copies of the model's laws, and where their compiler lives.

The controllers' per-step arithmetic (the funnel's ``bound1``, ``widened1``,
``transform1``; the backstepping's ``step1`` to ``step3``; the per-joint loops of
:mod:`~exca_funnel_control.control.backstepping`, :mod:`~exca_funnel_control.control.pid`,
:mod:`~exca_funnel_control.control.rbf` and :mod:`~exca_funnel_control.control.observer`)
is compiled by :func:`exca_funnel_control.model.jit.compiled` (``numba.njit(cache=True)``,
the one compiler of the controllers and the plant): plain functions of floats and arrays
that, with ``NUMBA_DISABLE_JIT=1``, run as plain Python, the readable reference the
compiled form is tested against (test/unit/test_control_kernels.py).
:func:`~exca_funnel_control.control.kernels.warm_up` compiles (or loads from numba's
cache) every kernel before a control loop starts. The compiled guarded root is
:func:`exca_funnel_control.model.jit.orifice_root`.

:func:`deadband_inverse` and :func:`friction_torque` are the laws of
:mod:`exca_funnel_control.model.hydraulics` with the same operations in the same order,
compiled here for the per-joint loops.
"""
from __future__ import annotations

import math

from exca_funnel_control.model.jit import compiled


@compiled
def deadband_inverse(v: float, deadband: float, width: float) -> float:
    """Give the command (V) for an opening ``v`` (model.hydraulics.deadband_inverse)."""
    return v + deadband * math.tanh(v / width)


@compiled
def friction_torque(v: float, a1: float, a2: float, a3: float, g1: float, g2: float,
                    g3: float) -> float:
    """Give the joint friction (N m), paper Eq. (2) (model.hydraulics.friction_torque)."""
    return a1 * (math.tanh(g1 * v) - math.tanh(g2 * v)) + a2 * math.tanh(g3 * v) + a3 * v
