# SPDX-License-Identifier: Apache-2.0
r"""Rigid-body dynamics of the arm from the package URDF, with Pinocchio.

.. math::

    M(q)\ddot q + C(q,\dot q)\dot q + G(q) = \tau

``M`` by CRBA, ``C`` by ``computeCoriolisMatrix`` (so that :math:`\dot M - 2C` is
skew-symmetric), ``G`` by ``computeGeneralizedGravity``. Each instance owns its
``pin.Data``; the plant and the controller each build their own instance, and the
plant may scale link masses and inertias and carry a payload in the bucket.

The ``*_scalars`` methods (and the ``*_function`` closures, the same without a method
call) are the same Pinocchio algorithms called on arrays allocated once, with plain
floats in and lists out, for the simulator's 1 kHz loop (a numpy temporary costs about
as much as the algorithm itself on a 3-joint chain). :meth:`RigidBodyModel.tip_xz` is
the tooth tip by the planar formula, checked against Pinocchio's forward kinematics
when the model is built (Pinocchio is used if the check fails).
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import Callable, Sequence

import numpy as np
from numpy.typing import NDArray
import pinocchio as pin

from exca_funnel_control.model.params import JOINT_NAMES

FloatArray = NDArray[np.float64]

LINK_NAMES = ('boom_link', 'arm_link', 'bucket_link')


class ModelInputError(ValueError):
    """Joint data handed to the model is not finite or has the wrong shape."""


def check_vector(name: str, value: FloatArray, size: int = 3) -> FloatArray:
    """Return ``value`` as a float array of ``size`` after checking it is finite."""
    arr = np.asarray(value, dtype=float)
    if arr.shape != (size,):
        raise ModelInputError(f'{name}: expected shape ({size},), got {arr.shape}')
    if not np.all(np.isfinite(arr)):
        raise ModelInputError(f'{name}: not finite: {arr}')
    return arr


class RigidBodyModel:
    """Pinocchio model of the three-link arm.

    Parameters
    ----------
    urdf_path
        The URDF (default: the packaged ``config/excavator.urdf``).
    mass_scale, inertia_scale
        Per-link factors (boom, arm, bucket) on mass and rotational inertia, for a plant
        that is not the nominal model. The centre of mass stays where it is.
    """

    def __init__(self, urdf_path: str | Path | None = None,
                 mass_scale: tuple[float, float, float] = (1.0, 1.0, 1.0),
                 inertia_scale: tuple[float, float, float] = (1.0, 1.0, 1.0)) -> None:
        if urdf_path is None:
            from exca_funnel_control.model.resources import urdf_path as default_urdf
            urdf_path = default_urdf()
        self.urdf_path = Path(urdf_path)
        self.model = pin.buildModelFromUrdf(str(self.urdf_path))
        names = tuple(self.model.names[1:])
        if names != JOINT_NAMES:
            raise ModelInputError(f'{self.urdf_path}: joints {names}, expected {JOINT_NAMES}')
        for i, jid in enumerate(range(1, 4)):
            inertia = self.model.inertias[jid]
            self.model.inertias[jid] = pin.Inertia(inertia.mass * mass_scale[i],
                                                   inertia.lever.copy(),
                                                   inertia.inertia * inertia_scale[i])
        self._nominal = [pin.Inertia(self.model.inertias[j]) for j in range(1, 4)]
        self.data = self.model.createData()
        self.payload_kg = 0.0
        self.tip_frame = self.model.getFrameId('bucket_tip')
        self._q_buf, self._v_buf, self._tau_buf = np.zeros(3), np.zeros(3), np.zeros(3)
        self._planar = self._planar_chain()

    def _planar_chain(self) -> tuple[float, ...] | None:
        """(x, z) offsets (m) of joint 1, joint 2, joint 3 and the tip, each in its parent's frame.

        If the chain is planar (every axis -y, no rotated placement): checked by comparing the
        planar tip with Pinocchio's at a few poses. None otherwise.
        """
        joints = [self.model.jointPlacements[j].translation for j in range(1, 4)]
        frame = self.model.frames[self.tip_frame]
        if frame.parentJoint != 3:
            return None
        tip = frame.placement.translation
        offsets = tuple(float(v) for p in (*joints, tip) for v in (p[0], p[2]))
        self._planar = offsets
        lo, hi = self.model.lowerPositionLimit, self.model.upperPositionLimit
        for w in (0.0, 0.25, 0.5, 0.8, 1.0):
            q = lo + w * (hi - lo) if np.all(np.isfinite(lo + hi)) else np.full(3, w)
            q = q + np.array([0.0, 0.1 * w, -0.2 * w])
            x, z = self.tip_xz(float(q[0]), float(q[1]), float(q[2]))
            if not np.allclose((x, z), self.tip_position(q), rtol=0.0, atol=1e-12):
                return None
        return offsets

    # --------------------------------------------------------------- payload
    def set_payload(self, mass_kg: float,
                    position_in_bucket: tuple[float, float] = (0.30, 0.05)) -> None:
        """Add a point mass (kg) at (x, z) m in the bucket frame (replaces any earlier one)."""
        if not (math.isfinite(mass_kg) and mass_kg >= 0.0):
            raise ModelInputError(f'payload mass {mass_kg!r} kg must be finite and >= 0')
        base = pin.Inertia(self._nominal[2])
        if mass_kg > 0.0:
            x, z = position_in_bucket
            base = base + pin.Inertia(mass_kg, np.array([x, 0.0, z]), np.zeros((3, 3)))
        self.model.inertias[3] = base
        self.payload_kg = float(mass_kg)

    # --------------------------------------------------------------- terms
    def mass_matrix(self, q: FloatArray) -> FloatArray:
        """M(q), 3x3, kg m^2 (symmetric: CRBA fills the upper triangle only)."""
        M = pin.crba(self.model, self.data, q).copy()
        M[1, 0], M[2, 0], M[2, 1] = M[0, 1], M[0, 2], M[1, 2]
        return M

    def coriolis(self, q: FloatArray, v: FloatArray) -> FloatArray:
        """C(q, v), 3x3, N m s/rad."""
        return pin.computeCoriolisMatrix(self.model, self.data, q, v).copy()

    def gravity(self, q: FloatArray) -> FloatArray:
        """G(q), N m."""
        return pin.computeGeneralizedGravity(self.model, self.data, q).copy()

    def nonlinear_effects(self, q: FloatArray, v: FloatArray) -> FloatArray:
        """C(q, v) v + G(q), N m."""
        return pin.nonLinearEffects(self.model, self.data, q, v).copy()

    def rnea(self, q: FloatArray, v: FloatArray, a: FloatArray) -> FloatArray:
        """Inverse dynamics M a + C v + G, N m."""
        return pin.rnea(self.model, self.data, q, v, a).copy()

    def forward_dynamics(self, q: FloatArray, v: FloatArray, tau: FloatArray) -> FloatArray:
        """Joint accelerations (rad/s^2) for joint torques ``tau`` (ABA)."""
        return pin.aba(self.model, self.data, q, v, tau)

    def tip_position(self, q: FloatArray) -> FloatArray:
        """Tooth tip (x, z) in m."""
        pin.framesForwardKinematics(self.model, self.data, q)
        p = self.data.oMf[self.tip_frame].translation
        return np.array([p[0], p[2]])

    # --------------------------------------------------------------- scalar forms
    def tip_xz(self, q1: float, q2: float, q3: float) -> tuple[float, float]:
        r"""Tooth tip (x, z) in m for joint angles in rad.

        By the planar formula :math:`p = p_1 + R(q_1)\,(p_2 + R(q_2)\,(p_3 + R(q_3)\,p_{tip}))`
        when the model is planar (checked at construction), else by Pinocchio. Equal to
        :meth:`tip_position` to rounding.
        """
        off = self._planar
        if off is None:
            pin.framesForwardKinematics(self.model, self.data, np.array([q1, q2, q3]))
            p = self.data.oMf[self.tip_frame].translation
            return float(p[0]), float(p[2])
        x1, z1, x2, z2, x3, z3, xt, zt = off
        a1 = q1
        a2 = a1 + q2
        a3 = a2 + q3
        c1, s1, c2, s2, c3, s3 = (math.cos(a1), math.sin(a1), math.cos(a2), math.sin(a2),
                                  math.cos(a3), math.sin(a3))
        # axis -y: a positive angle turns +x towards +z
        return (x1 + c1 * x2 - s1 * z2 + c2 * x3 - s2 * z3 + c3 * xt - s3 * zt,
                z1 + s1 * x2 + c1 * z2 + s2 * x3 + c2 * z3 + s3 * xt + c3 * zt)

    def tip_x_function(self) -> Callable[[float, float, float], float]:
        """Return a plain function (q1, q2, q3) (rad) -> tip x (m), the x of :meth:`tip_xz`.

        For a loop that calls it every substep.
        """
        off = self._planar
        if off is None:
            return lambda q1, q2, q3: self.tip_xz(q1, q2, q3)[0]
        x1, z1, x2, z2, x3, z3, xt, zt = off
        cos, sin = math.cos, math.sin

        def tip_x(q1: float, q2: float, q3: float) -> float:
            a2 = q1 + q2
            a3 = a2 + q3
            return (x1 + cos(q1) * x2 - sin(q1) * z2 + cos(a2) * x3 - sin(a2) * z3
                    + cos(a3) * xt - sin(a3) * zt)

        return tip_x

    def forward_dynamics_function(self) -> Callable[..., list[float]]:
        """:meth:`forward_dynamics_scalars` as a plain function of the nine floats."""
        model, data, aba = self.model, self.data, pin.aba
        qb, vb, tb = self._q_buf, self._v_buf, self._tau_buf

        def forward_dynamics(q1: float, q2: float, q3: float, v1: float, v2: float, v3: float,
                             tau1: float, tau2: float, tau3: float) -> list[float]:
            qb[0], qb[1], qb[2] = q1, q2, q3
            vb[0], vb[1], vb[2] = v1, v2, v3
            tb[0], tb[1], tb[2] = tau1, tau2, tau3
            return aba(model, data, qb, vb, tb).tolist()

        return forward_dynamics

    def forward_dynamics_scalars(self, q1: float, q2: float, q3: float, v1: float, v2: float,
                                 v3: float, tau1: float, tau2: float,
                                 tau3: float) -> list[float]:
        """Run :meth:`forward_dynamics` (ABA) with floats in and a list out.

        Floats in (rad, rad/s, N m), the three accelerations (rad/s^2) out as a list.
        """
        qb, vb, tb = self._q_buf, self._v_buf, self._tau_buf
        qb[0], qb[1], qb[2] = q1, q2, q3
        vb[0], vb[1], vb[2] = v1, v2, v3
        tb[0], tb[1], tb[2] = tau1, tau2, tau3
        return pin.aba(self.model, self.data, qb, vb, tb).tolist()

    def mass_matrix_and_bias_scalars(self, q: tuple[float, float, float],
                                     v: tuple[float, float, float]
                                     ) -> tuple[list[list[float]], list[float]]:
        """M(q) (kg m^2, full, as nested lists) and C(q, v) v + G(q) (N m, list)."""
        qb, vb = self._q_buf, self._v_buf
        qb[0], qb[1], qb[2] = q
        vb[0], vb[1], vb[2] = v
        M = pin.crba(self.model, self.data, qb).tolist()
        M[1][0], M[2][0], M[2][1] = M[0][1], M[0][2], M[1][2]  # CRBA fills the upper triangle
        b = pin.nonLinearEffects(self.model, self.data, qb, vb).tolist()
        return M, b

    def mass_matrix_and_rnea_scalars(self, q: Sequence[float], v: Sequence[float],
                                     a: Sequence[float]) -> tuple[list[list[float]], list[float]]:
        """Return M(q) (kg m^2, nested lists) and the inverse dynamics M a + C v + G (N m, list).

        For angles, speeds and accelerations given as three floats each.
        """
        qb, vb, ab = self._q_buf, self._v_buf, self._tau_buf
        qb[0], qb[1], qb[2] = q
        vb[0], vb[1], vb[2] = v
        ab[0], ab[1], ab[2] = a
        M = pin.crba(self.model, self.data, qb).tolist()
        M[1][0], M[2][0], M[2][1] = M[0][1], M[0][2], M[1][2]  # CRBA fills the upper triangle
        return M, pin.rnea(self.model, self.data, qb, vb, ab).tolist()

    def rnea_scalars(self, q: Sequence[float], v: Sequence[float],
                     a: Sequence[float]) -> list[float]:
        """:meth:`rnea` for three floats each of angle, speed and acceleration; a list."""
        qb, vb, ab = self._q_buf, self._v_buf, self._tau_buf
        qb[0], qb[1], qb[2] = q
        vb[0], vb[1], vb[2] = v
        ab[0], ab[1], ab[2] = a
        return pin.rnea(self.model, self.data, qb, vb, ab).tolist()
