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
    """A bank of independent networks (one per row) with their adaptive laws.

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
        :math:`|\\hat\\varepsilon|`.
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
        self._eps = [0.0] * n
        self.X = np.zeros((n, N_NODES))
        self._mid = 0.5 * (self.upper + self.lower)
        self._inv_half = 2.0 / (self.upper - self.lower)
        self._k = 1.0 / self.width                         # normalized units per width b
        self._axis_k = np.linspace(-1.0, 1.0, GRID) * self._k   # the grid per input, in b
        self._mid_l = self._mid.tolist()
        self._scale_l = (self._inv_half * self._k).tolist()
        self._w_max = self.w_max.tolist()
        self._w_max2 = [w * w for w in self._w_max]
        self._h = -1.0                                     # period the cached rates are for
        self._gamma_w, self._sigma_w = self.gamma_w.tolist(), self.sigma_w.tolist()
        self._gamma_e, self._sigma_e = self.gamma_e.tolist(), self.sigma_e.tolist()
        self._ones = np.ones(N_NODES)

    @property
    def eps(self) -> FloatArray:
        """The offsets :math:`\\hat\\varepsilon` (n,)."""
        return np.array(self._eps)

    def reset(self) -> None:
        """Weights and offsets back to W_hat(0) = eps_hat(0) = 0 (the paper's initial state)."""
        self.W[:] = 0.0
        self._eps = [0.0] * self.n
        self.X[:] = 0.0

    def evaluate(self, inputs: FloatArray) -> list[float]:
        """N_hat per network (a list) for inputs (n, 2); stores the activations for
        :meth:`adapt`.

        The Gaussian of a grid node factors into one per input,
        :math:`X_{(a,b)} = e^{-(x_1 - \\mu_a)^2/b^2}\\, e^{-(x_2 - \\mu_b)^2/b^2}`, so the
        36 activations of a network cost 12 exponentials (equal to :func:`activation`,
        checked in test_controllers.py). Few numpy calls: on arrays this small each costs
        more than its arithmetic, so the inputs are normalized in floats, in units of the
        width b.
        """
        lo, hi, mid, scale = -1.5 * self._k, 1.5 * self._k, self._mid_l, self._scale_l
        xs = [[lo if v < lo else (hi if v > hi else v) for v in
               ((float(x0) - m0) * s0, (float(x1) - m1) * s1)]
              for (x0, x1), (m0, m1), (s0, s1) in zip(inputs, mid, scale)]
        d = np.array(xs)[:, :, None] - self._axis_k               # (x - mu) / b, (n, 2, GRID)
        g = np.exp(np.multiply(d, -d))
        self.X = X = np.multiply(g[:, 0, :, None], g[:, 1, None, :]).reshape(self.n, N_NODES)
        return [wx + e for wx, e in zip(((self.W * X) @ self._ones).tolist(), self._eps)]

    def adapt(self, rho_z: Sequence[float], h: float, enabled: Sequence[bool] | None = None) -> None:
        """One step of the adaptive laws with excitation rho*z (n,) over period h (s);
        networks whose ``enabled`` is False only leak.
        """
        if h != self._h:
            # in floats: the node measures its period, so h changes every step
            self._h = h
            self._gw = [h * g for g in self._gamma_w]
            self._ge = [h * g for g in self._gamma_e]
            leak_w = [1.0 / (1.0 + g * s) for g, s in zip(self._gw, self._sigma_w)]
            self._leak_w = np.array(leak_w)[:, None]
            self._leak_e = [1.0 / (1.0 + g * s) for g, s in zip(self._ge, self._sigma_e)]
        rz = [float(r) if (enabled is None or enabled[i]) else 0.0 for i, r in enumerate(rho_z)]
        W = self.W
        W += np.array([g * r for g, r in zip(self._gw, rz)])[:, None] * self.X
        W *= self._leak_w
        eps, w_max = self._eps, self._w_max
        for i in range(self.n):
            e = (eps[i] + self._ge[i] * rz[i]) * self._leak_e[i]
            eps[i] = -w_max[i] if e < -w_max[i] else (w_max[i] if e > w_max[i] else e)
        for i, norm2 in enumerate(((W * W) @ self._ones).tolist()):
            if norm2 > self._w_max2[i]:
                W[i] *= w_max[i] / math.sqrt(norm2)
