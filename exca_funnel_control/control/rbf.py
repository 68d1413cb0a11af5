# SPDX-License-Identifier: Apache-2.0
r"""Radial-basis-function networks with sigma-modification (paper Eqs. 15-17, 35, 46).

.. math::

    X_i(x) = \exp\!\Bigl(-\frac{\|x - \mu_i\|^2}{b_i^2}\Bigr), \qquad
    \hat N(x) = \hat W^T X(x) + \hat\varepsilon

    \dot{\hat W} = \Gamma_b\,(\rho z X - \sigma_b \hat W), \qquad
    \dot{\hat\varepsilon} = \Gamma_c\,(\rho z - \sigma_c \hat\varepsilon)

One network per joint and law, each with 36 nodes on a 6 x 6 grid over two normalized inputs (for
N2: the joint's angle and speed; for N3: its speed and cylinder force), so the centres
cover the expected state range deterministically. Widths equal the grid spacing.

Discretization at the control period h: the sigma term is stiff when
:math:`h\Gamma\sigma` is not small (the paper's values give up to 36 at h = 10 ms), so
the law is integrated implicitly in the leak and explicitly in the excitation,

.. math:: \hat W^+ = \frac{\hat W + h\Gamma\rho z X}{1 + h\Gamma\sigma},

which is the exact fixed point of the continuous law for frozen excitation and stable for
every h. A norm bound (projection onto :math:`\|\hat W\| \le W_{max}`) keeps the weights
bounded in a long run, as sigma-modification does only in theory.

:func:`activation` is the definition. :meth:`RBFNetworks.evaluate`, which the controllers
run, is a second form for speed: the Gaussian of a grid node factors into one per input
(12 exponentials a network instead of 36; the bank of six in a third of the time of
:func:`activation` vectorized over it). The parity tests hold the two together
(test_controllers.py, test_backstepping_reference.py).
"""
from __future__ import annotations

import math
from typing import Sequence

import numpy as np
from numpy.typing import NDArray

from exca_funnel_control.model.jit import compiled

FloatArray = NDArray[np.float64]

GRID = 6
N_NODES = GRID * GRID


def grid_centres(n_per_axis: int = GRID) -> FloatArray:
    """Centres on [-1, 1]^2, shape (n^2, 2), row-major (first input slowest)."""
    ax = np.linspace(-1.0, 1.0, n_per_axis)
    return np.array([(a, b) for a in ax for b in ax])


def activation(x: FloatArray, centres: FloatArray, width: float) -> FloatArray:
    """Gaussian activations exp(-||x - mu_i||^2 / b^2) of input ``x`` (2,), shape (n,)."""
    d2 = np.sum((centres - x) ** 2, axis=1)
    return np.exp(-d2 / (width * width))


class RBFNetworks:
    r"""A bank of independent networks (one per row) with their adaptive laws.

    Parameters
    ----------
    lower, upper
        (n, 2) arrays: the expected range of each network's two inputs; inputs are mapped
        to [-1, 1] (and clipped to [-1.5, 1.5] so a far-off state excites the edge nodes).
        The controllers use n = 3 (one network per joint) or a bank of 6 (N2 and N3 of
        the three joints evaluated together: one numpy call serves six networks).
    gamma_w, sigma_w, gamma_e, sigma_e
        Per-network learning rates and sigma-modification gains (n,).
    w_max
        Norm bound of each network's weight vector (projection); also bounds
        :math:`|\hat\varepsilon|`.
    """

    def __init__(self, lower: FloatArray, upper: FloatArray, gamma_w: FloatArray,
                 sigma_w: FloatArray, gamma_e: FloatArray, sigma_e: FloatArray,
                 w_max: FloatArray) -> None:
        self.lower = np.asarray(lower, dtype=float).reshape(-1, 2)
        self.upper = np.asarray(upper, dtype=float).reshape(-1, 2)
        self.n = n = len(self.lower)
        if self.upper.shape != (n, 2) or np.any(self.upper <= self.lower):
            raise ValueError('RBFNetworks: every input range needs upper > lower, (n, 2) each')
        self.centres = grid_centres()
        self.width = 2.0 / (GRID - 1)
        rates = [np.asarray(r, dtype=float).reshape(n) for r in
                 (gamma_w, sigma_w, gamma_e, sigma_e, w_max)]
        self.gamma_w, self.sigma_w, self.gamma_e, self.sigma_e, self.w_max = rates
        self.W = np.zeros((n, N_NODES))
        self._eps = np.zeros(n)
        self.X = np.zeros((n, N_NODES))
        self.N = np.zeros(n)                               # the last estimates N_hat
        self._mid = 0.5 * (self.upper + self.lower)
        self._inv_half = 2.0 / (self.upper - self.lower)
        self._k = 1.0 / self.width                         # normalized units per width b
        self._axis_k = np.linspace(-1.0, 1.0, GRID) * self._k   # the grid per input, in b
        self._scale = self._inv_half * self._k             # per input, normalized units per b

    @property
    def eps(self) -> FloatArray:
        r"""The offsets :math:`\hat\varepsilon` (n,)."""
        return self._eps.copy()

    def reset(self) -> None:
        """Weights and offsets back to W_hat(0) = eps_hat(0) = 0 (the paper's initial state)."""
        self.W[:] = 0.0
        self._eps[:] = 0.0
        self.X[:] = 0.0

    def evaluate(self, inputs: FloatArray) -> list[float]:
        r"""N_hat per network (a list) for inputs (n, 2); stores the activations for :meth:`adapt`.

        The Gaussian of a grid node factors into one per input,
        :math:`X_{(a,b)} = e^{-(x_1 - \mu_a)^2/b^2}\, e^{-(x_2 - \mu_b)^2/b^2}`, so the
        36 activations of a network cost 12 exponentials (equal to :func:`activation`,
        checked in test_controllers.py). The arithmetic is the compiled
        :func:`evaluate_bank`; :attr:`N` keeps the estimates as an array.
        """
        x = np.asarray(inputs, dtype=float).reshape(self.n, 2)
        evaluate_bank(x, self._mid, self._scale, self._axis_k, 1.5 * self._k, self.W,
                      self._eps, self.X, self.N)
        return self.N.tolist()

    def adapt(self, rho_z: Sequence[float], h: float,
              enabled: Sequence[bool] | None = None) -> None:
        """Take one step of the adaptive laws with excitation rho*z (n,) over period h (s).

        Networks whose ``enabled`` is False only leak (the compiled :func:`adapt_bank`).
        """
        rz = np.array([float(r) if (enabled is None or enabled[i]) else 0.0
                       for i, r in enumerate(rho_z)])
        adapt_bank(self.W, self._eps, self.X, rz, float(h), self.gamma_w, self.sigma_w,
                   self.gamma_e, self.sigma_e, self.w_max)


@compiled
def evaluate_bank(x: FloatArray, mid: FloatArray, scale: FloatArray, axis_k: FloatArray,
                  lim: float, W: FloatArray, eps: FloatArray, X: FloatArray,
                  N: FloatArray) -> None:
    """Evaluate a bank of networks at inputs ``x`` (n, 2) (:meth:`RBFNetworks.evaluate`).

    Each input is normalized, ``(x - mid) * scale`` in units of the width b, and clipped
    to +-``lim``; a grid node's Gaussian is the product of one per input,
    ``exp(-(x_a - mu_a)^2 / b^2)`` with ``axis_k`` the grid in b. Writes the activations
    into ``X`` (n, ``N_NODES``) and ``W_i^T X_i + eps_i`` into ``N`` (n,).
    """
    n = x.shape[0]
    k = axis_k.shape[0]
    g0 = np.empty(k)
    g1 = np.empty(k)
    for i in range(n):
        v0 = (x[i, 0] - mid[i, 0]) * scale[i, 0]
        v1 = (x[i, 1] - mid[i, 1]) * scale[i, 1]
        v0 = -lim if v0 < -lim else (lim if v0 > lim else v0)
        v1 = -lim if v1 < -lim else (lim if v1 > lim else v1)
        for a in range(k):
            d = v0 - axis_k[a]
            g0[a] = math.exp(d * -d)
            d = v1 - axis_k[a]
            g1[a] = math.exp(d * -d)
        wx = 0.0
        for a in range(k):
            for b in range(k):
                xi = g0[a] * g1[b]
                X[i, a * k + b] = xi
                wx += W[i, a * k + b] * xi
        N[i] = wx + eps[i]


@compiled
def adapt_bank(W: FloatArray, eps: FloatArray, X: FloatArray, rz: FloatArray, h: float,
               gamma_w: FloatArray, sigma_w: FloatArray, gamma_e: FloatArray,
               sigma_e: FloatArray, w_max: FloatArray) -> None:
    """Take one step of the adaptive laws of a bank (:meth:`RBFNetworks.adapt`).

    Per network i, with excitation ``rz[i]`` = rho z over the period ``h`` (s): the
    weights and the offset implicit in the leak, explicit in the excitation (module
    docstring), the offset within +-``w_max[i]``, the weights projected onto the ball of
    radius ``w_max[i]``. Updates ``W`` and ``eps`` in place.
    """
    n, m = W.shape
    for i in range(n):
        gw = h * gamma_w[i]
        ge = h * gamma_e[i]
        leak_w = 1.0 / (1.0 + gw * sigma_w[i])
        leak_e = 1.0 / (1.0 + ge * sigma_e[i])
        c = gw * rz[i]
        norm2 = 0.0
        for k in range(m):
            w = (W[i, k] + c * X[i, k]) * leak_w
            W[i, k] = w
            norm2 += w * w
        e = (eps[i] + ge * rz[i]) * leak_e
        lim = w_max[i]
        eps[i] = -lim if e < -lim else (lim if e > lim else e)
        if norm2 > lim * lim:
            f = lim / math.sqrt(norm2)
            for k in range(m):
                W[i, k] *= f
