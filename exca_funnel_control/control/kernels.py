# SPDX-License-Identifier: Apache-2.0
"""The controllers' compiled kernels, and their compilation before a control loop starts.

The per-step arithmetic of C1, C2, C3 and PID is numba-compiled
(:func:`exca_funnel_control.model.jit.compiled`): the
funnel's laws (:mod:`.funnel`), the paper's three steps and their joint loops
(:func:`~.backstepping.joints12`, :func:`~.backstepping.joints3`), the RBF bank
(:func:`~.rbf.evaluate_bank`, :func:`~.rbf.adapt_bank`), the speed observer
(:func:`~.observer.observer_step`), the nominal model's per-joint terms
(:func:`~.nominal.terms_joints`, :func:`~.nominal.h3_joints`), the tabulated linkage
(:func:`~.nominal.table_joints`) and the PID law (:func:`~.pid.pid_joints`). The three
Pinocchio calls, the matrix forms of H2 and the command's assembly stay Python.

:func:`warm_up` compiles (or loads from numba's cache) every kernel with the argument
types the controllers pass, once per process, so that no compilation happens inside a
control period: the lifecycle node calls it in its ``configure`` transition. With
``NUMBA_DISABLE_JIT=1`` nothing is compiled and the kernels run as plain Python.
"""
from __future__ import annotations

import time

import numpy as np

from exca_funnel_control.control.backstepping import joints3, joints12
from exca_funnel_control.control.funnel import bound1, transform1, widened1
from exca_funnel_control.control.nominal import (
    h3_joints,
    live_weights,
    table_joints,
    terms_joints,
)
from exca_funnel_control.control.observer import observer_step
from exca_funnel_control.control.pid import pid_joints
from exca_funnel_control.control.rbf import adapt_bank, evaluate_bank, GRID, N_NODES

#: the kernels a controller step calls from Python, by name
KERNELS = {'joints12': joints12, 'joints3': joints3, 'evaluate_bank': evaluate_bank,
           'adapt_bank': adapt_bank, 'observer_step': observer_step,
           'pid_joints': pid_joints, 'terms_joints': terms_joints, 'h3_joints': h3_joints,
           'table_joints': table_joints, 'live_weights': live_weights, 'bound1': bound1}

_WARM: list[float] = []


def warm_up() -> float:
    """Compile (or load) every controller kernel, once per process.

    Returns the seconds the first call took (0 afterwards): with a warm cache the
    loading, else numba's compilation.
    """
    if _WARM:
        return 0.0
    t0 = time.perf_counter()
    v3 = (0.1, 0.2, 0.3)
    fp = np.array([[0.1, 0.05, 1.0]] * 3)
    out12, out3 = np.zeros((11, 3)), np.zeros((6, 3))
    N = np.zeros(6)
    for funnel in (True, False):
        joints12(v3, v3, v3, v3, N, fp.copy(), fp.copy(), 0.1, funnel, np.ones((3, 4)),
                 np.ones((3, 4)), funnel, True, 0.3, out12)
        joints3(v3, v3, v3, N, v3, v3, fp.copy(), 0.1, funnel, np.ones((3, 6)), funnel, True,
                0.3, out3)
    W, X, eps = np.zeros((6, N_NODES)), np.zeros((6, N_NODES)), np.zeros(6)
    evaluate_bank(np.zeros((6, 2)), np.zeros((6, 2)), np.ones((6, 2)),
                  np.linspace(-1.0, 1.0, GRID), 1.5, W, eps, X, N)
    adapt_bank(W, eps, X, np.ones(6), 0.01, np.ones(6), np.ones(6), np.ones(6), np.ones(6),
               np.ones(6))
    observer_step(np.zeros(3), np.zeros(3), np.zeros(3), v3, v3, 0.01, 30.0)
    pid_joints(v3, v3, v3, v3, v3, (1e6,) * 6, np.ones((3, 5)), np.zeros(3), 2e7, 1e-8, 0.5,
               1.0, 3.0, (0.5, 0.5, 0.5), 0.05, 10.0, 0.01, np.zeros((4, 3)))
    data = np.ones((3, 11))
    terms_joints(v3, (1e6,) * 6, v3, v3, v3, data, 1e9, 1e5, 1.0, True)
    h3_joints((True, False, True), (1e6,) * 6, v3, v3, data, 2e7, 1e5, 1.0, 0.5, 1.0, 0.05)
    live_weights(True, 1e6, 1e6, 1e5, 0.5)
    table_joints(v3, np.zeros((3, 2, 7)), np.ones((3, 8)))
    bound1(0.1, 0.05, 1.0, 0.2)
    widened1(0.1, 0.05, 1.0, 0.2)
    transform1(0.01, 0.1)
    transform1(0.01, 0.1, 0.02)
    _WARM.append(time.perf_counter() - t0)
    return _WARM[0]


def first_warm_up_s() -> float | None:
    """Give the seconds :func:`warm_up` took in this process (None before it ran)."""
    return _WARM[0] if _WARM else None
