r"""Radial-basis-function networks with sigma-modification (paper Eqs. 15-17, 35, 46).

.. math::

    X_i(x) = \exp\!\Bigl(-\frac{\|x - \mu_i\|^2}{b_i^2}\Bigr), \qquad
    \hat N(x) = \hat W^T X(x) + \hat\varepsilon

    \dot{\hat W} = \Gamma_b\,(\rho z X - \sigma_b \hat W), \qquad
    \dot{\hat\varepsilon} = \Gamma_c\,(\rho z - \sigma_c \hat\varepsilon)

One network per joint, each with 36 nodes on a 6 x 6 grid over two normalized inputs (for
N2: the joint's angle and speed; for N3: its speed and cylinder force), so the centres
cover the expected state range deterministically. Widths equal the grid spacing.

Discretization at the control period h: the sigma term is stiff when
:math:`h\Gamma\sigma` is not small (the paper's values give up to 36 at h = 10 ms), so
the law is integrated implicitly in the leak and explicitly in the excitation,

.. math:: \hat W^+ = \frac{\hat W + h\Gamma\rho z X}{1 + h\Gamma\sigma},

which is the exact fixed point of the continuous law for frozen excitation and stable for
every h. A norm bound (projection onto :math:`\|\hat W\| \le W_{max}`) keeps the weights
bounded in a long run, as sigma-modification does only in theory.
"""
from __future__ import annotations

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
    """Three independent per-joint networks with their adaptive laws.

    Parameters
    ----------
    lower, upper
        (3, 2) arrays: the expected range of each joint's two inputs; inputs are mapped
        to [-1, 1] (and clipped to [-1.5, 1.5] so a far-off state excites the edge nodes).
    gamma_w, sigma_w, gamma_e, sigma_e
        Per-joint learning rates and sigma-modification gains (3,).
    w_max
        Norm bound of each joint's weight vector (projection).
    """

    def __init__(self, lower: FloatArray, upper: FloatArray, gamma_w: FloatArray,
                 sigma_w: FloatArray, gamma_e: FloatArray, sigma_e: FloatArray,
                 w_max: FloatArray) -> None:
        self.lower = np.asarray(lower, dtype=float).reshape(3, 2)
        self.upper = np.asarray(upper, dtype=float).reshape(3, 2)
        if np.any(self.upper <= self.lower):
            raise ValueError("RBFNetworks: every input range needs upper > lower")
        self.centres = grid_centres()
        self.width = 2.0 / (GRID - 1)
        self.gamma_w = np.asarray(gamma_w, dtype=float)
        self.sigma_w = np.asarray(sigma_w, dtype=float)
        self.gamma_e = np.asarray(gamma_e, dtype=float)
        self.sigma_e = np.asarray(sigma_e, dtype=float)
        self.w_max = np.asarray(w_max, dtype=float)
        self.W = np.zeros((3, N_NODES))
        self.eps = np.zeros(3)
        self.X = np.zeros((3, N_NODES))
        self._mid = 0.5 * (self.upper + self.lower)
        self._inv_half = 2.0 / (self.upper - self.lower)
        self._inv_b2 = 1.0 / (self.width * self.width)

    def reset(self) -> None:
        """Weights and offsets back to W_hat(0) = eps_hat(0) = 0 (the paper's initial state)."""
        self.W[:] = 0.0
        self.eps[:] = 0.0
        self.X[:] = 0.0

    def normalize(self, inputs: FloatArray) -> FloatArray:
        """Inputs (3, 2) mapped to [-1, 1] over their range, clipped to [-1.5, 1.5]."""
        xs = (np.asarray(inputs, dtype=float).reshape(3, 2) - self._mid) * self._inv_half
        return np.minimum(np.maximum(xs, -1.5), 1.5)

    def evaluate(self, inputs: FloatArray) -> FloatArray:
        """N_hat per joint for inputs (3, 2); stores the activations for :meth:`adapt`.

        All three joints at once: X[j, i] = exp(-||x_j - mu_i||^2 / b^2).
        """
        d = self.normalize(inputs)[:, None, :] - self.centres[None, :, :]
        self.X = np.exp(-(d[..., 0] * d[..., 0] + d[..., 1] * d[..., 1]) * self._inv_b2)
        return (self.W * self.X).sum(axis=1) + self.eps

    def adapt(self, rho_z: FloatArray, h: float, enabled: NDArray[np.bool_] | None = None) -> None:
        """One step of the adaptive laws with excitation rho*z (3,) over period h (s)."""
        rz = np.asarray(rho_z, dtype=float)
        if enabled is not None:
            rz = np.where(enabled, rz, 0.0)
        gw, ge = h * self.gamma_w, h * self.gamma_e
        self.W = (self.W + (gw * rz)[:, None] * self.X) / (1.0 + gw * self.sigma_w)[:, None]
        self.eps = (self.eps + ge * rz) / (1.0 + ge * self.sigma_e)
        norms = np.sqrt((self.W * self.W).sum(axis=1))
        over = norms > self.w_max
        if over.any():
            self.W[over] *= (self.w_max[over] / norms[over])[:, None]
        self.eps = np.minimum(np.maximum(self.eps, -self.w_max), self.w_max)
