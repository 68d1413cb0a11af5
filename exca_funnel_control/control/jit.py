# SPDX-License-Identifier: Apache-2.0
"""The one compiler of the controllers' per-step arithmetic: numba's ``njit``.

:func:`compiled` is ``numba.njit(cache=True)``. The laws it decorates (the funnel's
``bound1``, ``widened1``, ``transform1``; the backstepping's ``step1`` to ``step3``; the
per-joint loops of :mod:`~exca_funnel_control.control.backstepping`,
:mod:`~exca_funnel_control.control.pid`, :mod:`~exca_funnel_control.control.rbf` and
:mod:`~exca_funnel_control.control.observer`) are plain functions of floats and arrays:
with ``NUMBA_DISABLE_JIT=1`` the same source runs as plain Python, the readable
reference the compiled form is tested against (test/unit/test_control_kernels.py).
Machine code is kept in numba's cache: ``NUMBA_CACHE_DIR`` if set, else ``__pycache__``
beside the source where that is writable, else the user's cache folder
(``~/.cache/numba``); the cache is keyed by the source's content, so an edit recompiles.
:func:`~exca_funnel_control.control.kernels.warm_up` compiles (or loads) every kernel
before a control loop starts.

:func:`orifice_root` and :func:`deadband_inverse` are the laws of
:mod:`exca_funnel_control.model.hydraulics` with the same operations in the same order,
compiled here for the per-joint loops (the model layer stays free of numba).
"""
from __future__ import annotations

import math
from typing import Any, Callable, TypeVar
import warnings

from numba import njit

from exca_funnel_control.model.hydraulics import DP_LINEAR_PA

F = TypeVar('F', bound=Callable[..., Any])

_NO_CACHE: list[str] = []
_SQRT_DP_LINEAR = math.sqrt(DP_LINEAR_PA)


def compiled(func: F) -> F:
    """Return ``numba.njit(cache=True)(func)``, or ``numba.njit(func)`` without a cache.

    Without a writable folder for a cache (a read-only package, no writable home, no
    ``NUMBA_CACHE_DIR``) numba refuses to cache; then each process compiles, and a
    warning says so.
    """
    try:
        return njit(cache=True)(func)
    except RuntimeError as exc:          # numba: "cannot cache function ...: no locator"
        if not _NO_CACHE:
            _NO_CACHE.append(str(exc))
            warnings.warn(f'exca_funnel_control.control: no numba cache ({exc}); every '
                          'process compiles the controller kernels: set NUMBA_CACHE_DIR to '
                          'a writable folder', RuntimeWarning, stacklevel=2)
        return njit(func)


@compiled
def orifice_root(dp: float) -> tuple[float, float]:
    """Guard sqrt(dp) and give its derivative (model.hydraulics.orifice_root)."""
    if dp <= 0.0 or not math.isfinite(dp):
        return 0.0, 0.0
    if dp < DP_LINEAR_PA:
        return dp / _SQRT_DP_LINEAR, 1.0 / _SQRT_DP_LINEAR
    r = math.sqrt(dp)
    return r, 0.5 / r


@compiled
def deadband_inverse(v: float, deadband: float, width: float) -> float:
    """Give the command (V) for an opening ``v`` (model.hydraulics.deadband_inverse)."""
    return v + deadband * math.tanh(v / width)


@compiled
def friction_torque(v: float, a1: float, a2: float, a3: float, g1: float, g2: float,
                    g3: float) -> float:
    """Give the joint friction (N m), paper Eq. (2) (model.hydraulics.friction_torque)."""
    return a1 * (math.tanh(g1 * v) - math.tanh(g2 * v)) + a2 * math.tanh(g3 * v) + a3 * v
