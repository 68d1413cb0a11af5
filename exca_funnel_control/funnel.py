r"""The exponential funnel and its error transform (paper Eqs. 13-14).

.. math::

    F(t) = \varphi_0 e^{-a t} + \varphi, \qquad z = \frac{e}{F - |e|}

With :math:`D = F - |e| > 0` the derivative is (derived in docs/model.md and checked by
a finite difference in ``test_funnel.py``)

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

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]

#: smallest distance to the boundary used in the transform, as a fraction of F
D_MIN_FRACTION = 0.02


@dataclass(frozen=True)
class Funnel:
    """Per-joint exponential funnel :math:`F = \\varphi_0 e^{-a t} + \\varphi`.

    ``phi0``, ``phi``, ``a`` are 3-vectors (boom, arm, bucket); ``a = 0`` and ``phi0 = 0``
    give a constant funnel (controller C2).
    """

    phi0: FloatArray
    phi: FloatArray
    a: FloatArray

    def __post_init__(self) -> None:
        for name in ("phi0", "phi", "a"):
            arr = np.asarray(getattr(self, name), dtype=float).reshape(3)
            if not np.all(np.isfinite(arr)):
                raise ValueError(f"Funnel.{name} = {arr}: must be finite")
            object.__setattr__(self, name, arr)
        if np.any(self.phi <= 0.0) or np.any(self.phi0 < 0.0) or np.any(self.a < 0.0):
            raise ValueError(f"Funnel: need phi > 0, phi0 >= 0, a >= 0; got phi={self.phi}, "
                             f"phi0={self.phi0}, a={self.a}")

    def bound(self, t: float) -> tuple[FloatArray, FloatArray, FloatArray]:
        """F, F' and F'' at time ``t`` (s) since the funnel started."""
        ex = self.phi0 * np.exp(-self.a * max(t, 0.0))
        return ex + self.phi, -self.a * ex, self.a * self.a * ex

    def widened_to_contain(self, e0: FloatArray, margin: float = 1.5) -> "Funnel":
        """This funnel, opened at t = 0 so that ``|e0| < F(0)/margin`` (contract: "if the
        error at that moment is outside F(0), the funnel opens wider")."""
        need = margin * np.abs(np.asarray(e0, dtype=float)) - self.phi
        phi0 = np.maximum(self.phi0, need)
        a = np.where((phi0 > 0.0) & (self.a == 0.0), 1.0, self.a)   # a constant funnel decays at 1/s
        return Funnel(phi0, self.phi, a)


@dataclass(frozen=True)
class FunnelState:
    """The transform at one instant (all 3-vectors)."""

    z: FloatArray        # transformed error
    rho: FloatArray      # F / D^2
    D: FloatArray        # F - |e| (clamped, > 0)
    F: FloatArray
    dF: FloatArray
    breached: NDArray[np.bool_]


def transform(e: FloatArray, F: FloatArray, dF: FloatArray,
              d_min_fraction: float = D_MIN_FRACTION) -> FunnelState:
    """z, rho and D for errors ``e`` in a funnel of width ``F`` (and rate ``dF``).

    ``D`` is never below ``d_min_fraction * F``: e is clipped to ``F (1 - d_min_fraction)``
    for the transform, so z and rho are bounded (z by ``1/d_min_fraction``, rho by
    ``1/(d_min_fraction^2 F)``). ``breached`` flags ``|e| >= F`` (or a non-finite e).
    """
    e = np.asarray(e, dtype=float)
    finite = np.isfinite(e)
    e_safe = np.where(finite, e, 0.0)
    lim = F * (1.0 - d_min_fraction)
    breached = ~finite | (np.abs(e_safe) >= F)
    e_c = np.minimum(np.maximum(e_safe, -lim), lim)
    D = F - np.abs(e_c)
    return FunnelState(z=e_c / D, rho=F / (D * D), D=D, F=F, dF=dF, breached=breached)
