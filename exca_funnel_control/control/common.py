# SPDX-License-Identifier: Apache-2.0
"""What every controller of this package shares.

The input check of a step and the funnel the statistics of every controller are measured against.

:func:`check_inputs` is the finiteness and shape check each ``step`` runs before any
arithmetic (ros2_controllers' ``pid_controller`` does the same); :data:`C1_F1` is C1's
funnel on the tracking error e1, which PID and C3, having no funnel of their own, report
(``F1_C1``) so that a breach count means the same for every controller.
"""
from __future__ import annotations

import itertools
import math

import numpy as np
from numpy.typing import NDArray

from exca_funnel_control.control.funnel import Funnel
from exca_funnel_control.model.dynamics import ModelInputError
from exca_funnel_control.model.types import Reference

FloatArray = NDArray[np.float64]

#: C1's funnel on e1 (rad), used for the breach count of every controller: the defaults
#: phi0_1, phi_1, a_1 of ``BacksteppingGains`` (test_controllers.py holds them equal)
C1_F1 = Funnel(phi0=np.array([0.15, 0.2, 0.2]), phi=np.array([0.06, 0.08, 0.08]),
               a=np.array([3.2, 3.2, 3.2]))


def floats(name: str, value: FloatArray, n: int) -> list[float]:
    """``value`` as a list of ``n`` floats.

    ModelInputError naming ``name`` if its shape is not (n,).
    """
    arr = value if isinstance(value, np.ndarray) and value.dtype == np.float64 else \
        np.asarray(value, dtype=float)
    if arr.shape != (n,):
        raise ModelInputError(f'{name}: expected {n} values, got shape {arr.shape}')
    return arr.tolist()


def check_inputs(q: FloatArray, pressures: FloatArray,
                 reference: Reference) -> tuple[list[float], list[float], list[list[float]]]:
    """Return the measurement and reference as lists of floats (q, pressures, [q_r, qd_r, qdd_r]).

    Parameters
    ----------
    q : (3,) joint angles, rad
    pressures : (6,) chamber pressures, Pa
    reference : the desired motion (q, qd, qdd: (3,) each, rad, rad/s, rad/s^2)

    Raises ModelInputError unless every one is finite and has its length.
    """
    named = (('q', q, 3), ('pressures', pressures, 6), ('reference.q', reference.q, 3),
             ('reference.qd', reference.qd, 3), ('reference.qdd', reference.qdd, 3))
    lists = [floats(name, arr, n) for name, arr, n in named]
    if not all(map(math.isfinite, itertools.chain.from_iterable(lists))):
        bad = [nm for (nm, _, _), vals in zip(named, lists) if not all(map(math.isfinite, vals))]
        raise ModelInputError(f"{', '.join(bad)}: not finite")
    return lists[0], lists[1], lists[2:]
