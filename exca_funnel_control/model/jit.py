# SPDX-License-Identifier: Apache-2.0
"""The one compiler of the per-step arithmetic: numba's ``njit``, and the model's compiled laws.

:func:`compiled` is ``numba.njit(cache=True)``; the controllers' kernels
(:mod:`exca_funnel_control.control`) and the plant's (:mod:`exca_plant_sim.kernels`)
are decorated with it. With ``NUMBA_DISABLE_JIT=1`` the same source runs as plain Python,
the readable reference the compiled form is tested against (test/unit/test_control_kernels.py,
test/unit/test_plant_kernels.py). Machine code is kept in numba's cache: ``NUMBA_CACHE_DIR``
if set, else ``__pycache__`` beside the function's source where that is writable, else the
user's cache folder (``~/.cache/numba``); the cache is keyed by the source's content, so an
edit recompiles.

:func:`orifice_root`, :func:`deadband_inverse` and :func:`friction_torque` are the laws of
:mod:`exca_funnel_control.model.hydraulics` themselves, compiled: one source for the plain
model, the controllers and the plant. :mod:`~exca_funnel_control.model.hydraulics` itself
stays free of numba.
"""
from __future__ import annotations

from typing import Any, Callable, TypeVar
import warnings

from numba import njit

from exca_funnel_control.model import hydraulics

F = TypeVar('F', bound=Callable[..., Any])

_NO_CACHE: list[str] = []


def compiled(func: F) -> F:
    """Return ``numba.njit(cache=True)(func)``, or ``numba.njit(func)`` without a cache.

    Without a writable folder for a cache (a read-only package, no writable home, no
    ``NUMBA_CACHE_DIR``) numba refuses to cache; then each process compiles, and a
    warning says so (once per process).
    """
    try:
        return njit(cache=True)(func)
    except RuntimeError as exc:          # numba: "cannot cache function ...: no locator"
        if not _NO_CACHE:
            _NO_CACHE.append(str(exc))
            warnings.warn(f'exca_funnel_control.model.jit: no numba cache ({exc}); every '
                          'process compiles the controller and plant kernels: set '
                          'NUMBA_CACHE_DIR to a writable folder', RuntimeWarning, stacklevel=2)
        return njit(func)


#: guarded sqrt(dp) and its derivative, compiled (model.hydraulics.orifice_root)
orifice_root = compiled(hydraulics.orifice_root)
#: the command for a wanted valve opening, compiled (model.hydraulics.deadband_inverse)
deadband_inverse = compiled(hydraulics.deadband_inverse)
#: the joint friction of the paper's Eq. (2), compiled (model.hydraulics.friction_torque)
friction_torque = compiled(hydraulics.friction_torque)

__all__ = ['compiled', 'deadband_inverse', 'friction_torque', 'orifice_root']
