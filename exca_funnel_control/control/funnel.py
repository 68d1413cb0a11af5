# SPDX-License-Identifier: Apache-2.0
r"""The exponential funnel and its error transform (paper Eqs. 13-14).

.. math::

    F(t) = \varphi_0 e^{-a t} + \varphi, \qquad z = \frac{e}{F - |e|}

With :math:`D = F - |e| > 0` the derivative is (derived in docs/model.md and checked by
a finite difference in ``test/unit/test_controllers.py``)

.. math::

    \dot z = \frac{F \dot e - \dot F e}{D^2} = \rho\,\Bigl(\dot e - \frac{\dot F}{F} e\Bigr),
    \qquad \rho = \frac{F}{D^2} > 0 .

(The paper's form, with its own :math:`\rho = 1/D` and a term :math:`(\dot F - \dot e) z`,
equals this only for e > 0; this one holds for either sign.)

At and beyond the boundary the transform is singular. :func:`transform` never divides by
zero: it clamps D at ``D_MIN_FRACTION * F`` and reports the breach, so the caller can latch a
fault while the output stays finite and bounded.
"""
from __future__ import annotations

from dataclasses import dataclass
import math

import numpy as np
from numpy.typing import NDArray

from exca_funnel_control.model.jit import compiled

FloatArray = NDArray[np.float64]

#: smallest distance to the boundary used in the transform, as a fraction of F
D_MIN_FRACTION = 0.02
#: a funnel restarted around an error e opens to at least this many times |e|
WIDEN_MARGIN = 1.5


@dataclass(frozen=True)
class Funnel:
    r"""Per-joint exponential funnel :math:`F = \varphi_0 e^{-a t} + \varphi`.

    ``phi0``, ``phi``, ``a`` are 3-vectors (boom, arm, bucket); ``a = 0`` and ``phi0 = 0``
    give a constant funnel (controller C2).
    """

    phi0: FloatArray
    phi: FloatArray
    a: FloatArray

    def __post_init__(self) -> None:
        for name in ('phi0', 'phi', 'a'):
            arr = np.asarray(getattr(self, name), dtype=float).reshape(3)
            if not np.all(np.isfinite(arr)):
                raise ValueError(f'Funnel.{name} = {arr}: must be finite')
            object.__setattr__(self, name, arr)
        if np.any(self.phi <= 0.0) or np.any(self.phi0 < 0.0) or np.any(self.a < 0.0):
            raise ValueError(f'Funnel: need phi > 0, phi0 >= 0, a >= 0; got phi={self.phi}, '
                             f'phi0={self.phi0}, a={self.a}')

    def bound(self, t: float) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Return F, F' and F'' (3-vectors) ``t`` s after the funnel started (:func:`bound1`)."""
        cols = [bound1(p0, p, a, t) for p0, p, a in self.params()]
        return (np.array([c[0] for c in cols]), np.array([c[1] for c in cols]),
                np.array([c[2] for c in cols]))

    def widened_to_contain(self, e0: FloatArray, margin: float = WIDEN_MARGIN) -> "Funnel":
        """Return this funnel, opened at t = 0 so that ``|e0| < F(0)/margin``.

        Contract: "if the error at that moment is outside F(0), the funnel opens wider"; per joint
        :func:`widened1`.
        """
        cols = [widened1(p0, p, a, e, margin) for p0, p, a, e in
                zip(self.phi0.tolist(), self.phi.tolist(), self.a.tolist(),
                    np.asarray(e0, dtype=float).reshape(3).tolist())]
        return Funnel(np.array([c[0] for c in cols]), self.phi, np.array([c[1] for c in cols]))

    def params(self) -> list[tuple[float, float, float]]:
        """(phi0, phi, a) per joint, as floats."""
        return list(zip(self.phi0.tolist(), self.phi.tolist(), self.a.tolist()))


@compiled
def bound1(phi0: float, phi: float, a: float, t: float) -> tuple[float, float, float]:
    r"""Return F, F' and F'' of one funnel :math:`\varphi_0 e^{-a t} + \varphi`.

    At ``t`` s after its start (held at F(0) before it).
    """
    ex = phi0 * math.exp(-a * (t if t > 0.0 else 0.0))
    return ex + phi, -a * ex, a * a * ex


@compiled
def widened1(phi0: float, phi: float, a: float, e0: float,
             margin: float = WIDEN_MARGIN) -> tuple[float, float]:
    """(phi0, a) of one joint's funnel opened so that ``|e0| < F(0)/margin``.

    A constant funnel that had to open decays at 1/s.
    """
    phi0 = max(phi0, margin * abs(e0) - phi)
    return phi0, (1.0 if phi0 > 0.0 and a == 0.0 else a)


def bound_at(params: list[tuple[float, float, float]], j: int, e: float, t: float,
             restart: bool) -> tuple[float, float, float]:
    """Return F, F' and F'' (:func:`bound1`) of joint ``j``'s funnel ``params[j]``.

    The funnel is (phi0, phi, a), at ``t`` s after its start. On a ``restart`` the funnel first
    opens around the error ``e`` (:func:`widened1`; contract: "if the error at that moment is
    outside F(0), the funnel opens wider"), and ``params[j]`` keeps the opened funnel.
    """
    phi0, phi, a = params[j]
    if restart:
        phi0, a = widened1(phi0, phi, a, e)
        params[j] = (phi0, phi, a)
    return bound1(phi0, phi, a, t)


@compiled
def bound_row(params: FloatArray, j: int, e: float, t: float,
              restart: bool) -> tuple[float, float, float]:
    """Give :func:`bound_at` for ``params`` as an array (3, 3) of rows (phi0, phi, a).

    The form the compiled per-joint loops use; on a ``restart`` ``params[j]`` keeps the
    opened funnel.
    """
    phi0, phi, a = params[j, 0], params[j, 1], params[j, 2]
    if restart:
        phi0, a = widened1(phi0, phi, a, e, WIDEN_MARGIN)
        params[j, 0] = phi0
        params[j, 2] = a
    return bound1(phi0, phi, a, t)


@dataclass(frozen=True)
class FunnelState:
    """The transform at one instant (all 3-vectors)."""

    z: FloatArray        # transformed error
    rho: FloatArray      # F / D^2
    D: FloatArray        # F - |e| (clamped, > 0)
    F: FloatArray
    dF: FloatArray
    breached: NDArray[np.bool_]


@compiled
def transform1(e: float, F: float,
               d_min_fraction: float = D_MIN_FRACTION) -> tuple[float, float, float, bool]:
    """z, rho, D and the breach flag of one error ``e`` in a funnel of width ``F > 0``.

    The definition; :func:`transform` applies it element-wise. ``D`` is never below
    ``d_min_fraction * F``: e is clipped to ``F (1 - d_min_fraction)`` for the transform,
    so z and rho are bounded (z by ``1/d_min_fraction``, rho by
    ``1/(d_min_fraction^2 F)``). The breach flag is ``|e| >= F`` or a non-finite e (which
    is then taken as 0).
    """
    if not math.isfinite(e):
        return 0.0, 1.0 / F, F, True
    lim = F * (1.0 - d_min_fraction)
    e_c = -lim if e < -lim else (lim if e > lim else e)
    D = F - abs(e_c)
    return e_c / D, F / (D * D), D, abs(e) >= F


def transform(e: FloatArray, F: FloatArray, dF: FloatArray,
              d_min_fraction: float = D_MIN_FRACTION) -> FunnelState:
    """:func:`transform1` on 3-vectors: errors ``e`` in funnels of width ``F`` (rate ``dF``)."""
    cols = [transform1(float(ej), float(Fj), d_min_fraction)
            for ej, Fj in zip(np.asarray(e, dtype=float).ravel(),
                              np.asarray(F, dtype=float).ravel())]
    z, rho, D, breached = (np.array(c) for c in zip(*cols))
    return FunnelState(z=z, rho=rho, D=D, F=np.asarray(F, dtype=float),
                       dF=np.asarray(dF, dtype=float), breached=breached.astype(bool))
