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
:math:`e^{-\omega_o h}` (Ackermann's formula on (A, CA)). The lag of the speed estimate
is that of a third-order filter of bandwidth :math:`\omega_o` for the part of the motion
the model does not predict, and none for the part it does.
"""
from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


def observer_gains(h: float, omega: float) -> FloatArray:
    """Gains L (3,) of the current-estimator form for period ``h`` (s), bandwidth ``omega`` (rad/s)."""
    A = np.array([[1.0, h, 0.5 * h * h], [0.0, 1.0, h], [0.0, 0.0, 1.0]])
    C = np.array([[1.0, 0.0, 0.0]])
    p = math.exp(-omega * h)
    # desired characteristic polynomial (z - p)^3 evaluated at A
    I3 = np.eye(3)
    phi = (A - p * I3) @ (A - p * I3) @ (A - p * I3)
    CA = C @ A
    O = np.vstack([CA, CA @ A, CA @ A @ A])
    return (phi @ np.linalg.solve(O, np.array([0.0, 0.0, 1.0]))).ravel()


class JointObserver:
    """The three joints' (q, v, d) observers; see the module docstring."""

    def __init__(self, omega_rad_s: float) -> None:
        if not (math.isfinite(omega_rad_s) and omega_rad_s > 0.0):
            raise ValueError(f"observer bandwidth {omega_rad_s!r} rad/s: must be finite and > 0")
        self.omega = float(omega_rad_s)
        self._h = -1.0
        self._L = np.zeros(3)
        self.q = np.zeros(3)
        self.v = np.zeros(3)
        self.d = np.zeros(3)
        self.initialized = False

    def reset(self, q: FloatArray | None = None) -> None:
        self.initialized = q is not None
        self.q = np.zeros(3) if q is None else np.array(q, dtype=float)
        self.v = np.zeros(3)
        self.d = np.zeros(3)

    def update(self, q_meas: FloatArray, a_model: FloatArray, h: float,
               v_meas: FloatArray | None = None) -> tuple[FloatArray, FloatArray]:
        """Advance by ``h`` s and correct with ``q_meas``; returns (q_hat, v_hat).

        If the sensor also gives speeds (``v_meas``), they replace the speed estimate.
        """
        if not self.initialized:
            self.reset(q_meas)
            if v_meas is not None:
                self.v = np.array(v_meas, dtype=float)
            return self.q.copy(), self.v.copy()
        if h != self._h:
            self._L = observer_gains(h, self.omega)
            self._h = h
        acc = a_model + self.d
        q_pred = self.q + h * self.v + 0.5 * h * h * acc
        v_pred = self.v + h * acc
        r = q_meas - q_pred
        self.q = q_pred + self._L[0] * r
        self.v = v_pred + self._L[1] * r
        self.d = self.d + self._L[2] * r
        if v_meas is not None:
            self.v = np.array(v_meas, dtype=float)
        return self.q.copy(), self.v.copy()
