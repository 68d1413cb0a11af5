# SPDX-License-Identifier: Apache-2.0
r"""State estimation from the bench's sensors: joint speed from noisy stroke angles.

The bench measures strokes (+-0.5 mm: up to 0.1 deg of angle noise on the boom) and
chamber pressures. Differentiating the angles is useless at that noise level, so each
joint has a model-based observer with states (q, v, d): angle, speed and an
acceleration residual, driven by the acceleration the nominal model predicts from the
*measured* cylinder force,

.. math::

    a_{model} = M^{-1}(q)\,\bigl(J(q) f_{meas} - C(q,\hat v)\hat v - G(q) - T_f(\hat v)\bigr)

Per control period h (predict, then correct with the innovation r = q_meas - q^-):

.. math::

    q^- = q + h v + \tfrac{h^2}{2}(a + d),\quad v^- = v + h (a + d),\quad d^- = d;\qquad
    [q, v, d] = [q^-, v^-, d^-] + L\,r

L places the three poles of the error dynamics :math:`(I - LC)A` at
:math:`e^{-\omega_o h}` (Ackermann's formula on (A, CA), in closed form). The lag of the
speed estimate is that of a third-order filter of bandwidth :math:`\omega_o` for the part
of the motion the model does not predict, and none for the part it does.
"""
from __future__ import annotations

import math
from typing import Sequence

import numpy as np
from numpy.typing import NDArray

from exca_funnel_control.model.jit import compiled

FloatArray = NDArray[np.float64]


@compiled
def observer_gains(h: float, omega: float) -> tuple[float, float, float]:
    r"""Gains L of the current-estimator form for period ``h`` (s), bandwidth ``omega`` (rad/s).

    Closed form of Ackermann's formula for this A and C: with :math:`p = e^{-\omega h}`,
    :math:`\det(zI - (I - LC)A) = (z - p)^3` gives

    .. math:: L = \Bigl(1 - p^3,\; \tfrac{3}{2}(1 - p)^2(1 + p)/h,\; (1 - p)^3/h^2\Bigr)

    (the coefficients of z^0, z^2 and z^1 give one gain each; test_controllers.py checks
    the polynomial). A floating-point formula, because the node's period is measured:
    ``h`` changes every step, and a matrix solve per step cost 0.1 ms.
    """
    p = math.exp(-omega * h)
    q = 1.0 - p
    return 1.0 - p * p * p, 1.5 * q * q * (1.0 + p) / h, q * q * q / (h * h)


class JointObserver:
    """The three joints' (q, v, d) observers; see the module docstring.

    The state is three arrays (3,), advanced by the compiled :func:`observer_step`;
    :attr:`q`, :attr:`v` and :attr:`d` read copies of them.
    """

    def __init__(self, omega_rad_s: float) -> None:
        if not (math.isfinite(omega_rad_s) and omega_rad_s > 0.0):
            raise ValueError(f'observer bandwidth {omega_rad_s!r} rad/s: must be finite and > 0')
        self.omega = float(omega_rad_s)
        self.reset()

    @property
    def q(self) -> FloatArray:
        return self._q.copy()

    @property
    def v(self) -> FloatArray:
        return self._v.copy()

    @property
    def d(self) -> FloatArray:
        return self._d.copy()

    def with_bandwidth(self, omega_rad_s: float) -> "JointObserver":
        """Return an observer of bandwidth ``omega_rad_s`` in this one's state (q, v, d).

        Its gains follow from the bandwidth at the next update. For a controller's ``with_gains``.
        """
        new = JointObserver(omega_rad_s)
        new.initialized = self.initialized
        new._q, new._v, new._d = self._q.copy(), self._v.copy(), self._d.copy()
        return new

    def reset(self, q: Sequence[float] | None = None) -> None:
        self.initialized = q is not None
        self._q = np.zeros(3) if q is None else np.array([float(x) for x in q])
        self._v = np.zeros(3)
        self._d = np.zeros(3)

    def update(self, q_meas: Sequence[float], a_model: Sequence[float], h: float,
               v_meas: Sequence[float] | None = None) -> tuple[list[float], list[float]]:
        """Advance by ``h`` s and correct with ``q_meas``; returns (q_hat, v_hat) as lists.

        If the sensor also gives speeds (``v_meas``), they replace the speed estimate.
        """
        if not self.initialized:
            self.reset(q_meas)
            if v_meas is not None:
                self._v = np.array([float(x) for x in v_meas])
            return self._q.tolist(), self._v.tolist()
        observer_step(self._q, self._v, self._d, tuple([float(x) for x in q_meas]),
                      tuple([float(x) for x in a_model]), float(h), self.omega)
        if v_meas is not None:
            self._v = np.array([float(x) for x in v_meas])
        return self._q.tolist(), self._v.tolist()


@compiled
def observer_step(q: FloatArray, v: FloatArray, d: FloatArray, q_meas: tuple,
                  a_model: tuple, h: float, omega: float) -> None:
    """Advance the three observers by ``h`` s and correct them with ``q_meas`` (rad).

    Predict with the acceleration ``a_model`` (rad/s^2) plus the residual ``d``, then
    correct with the gains of :func:`observer_gains` (module docstring); updates ``q``,
    ``v`` and ``d`` in place.
    """
    l0, l1, l2 = observer_gains(h, omega)
    hh = 0.5 * h * h
    for i in range(3):
        acc = a_model[i] + d[i]
        q_pred = q[i] + h * v[i] + hh * acc
        r = q_meas[i] - q_pred
        q[i] = q_pred + l0 * r
        v[i] = v[i] + h * acc + l1 * r
        d[i] = d[i] + l2 * r
