r"""Rigid-body dynamics of the arm from the package URDF, with Pinocchio.

.. math::

    M(q)\ddot q + C(q,\dot q)\dot q + G(q) = \tau

``M`` by CRBA, ``C`` by ``computeCoriolisMatrix`` (so that :math:`\dot M - 2C` is
skew-symmetric), ``G`` by ``computeGeneralizedGravity``. Each instance owns its
``pin.Data``; the plant and the controller each build their own instance, and the
plant may scale link masses and inertias and carry a payload in the bucket.
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

from exca_funnel_control.params import JOINT_NAMES

FloatArray = NDArray[np.float64]

LINK_NAMES = ("boom_link", "arm_link", "bucket_link")


class ModelInputError(ValueError):
    """Joint data handed to the model is not finite or has the wrong shape."""


def check_vector(name: str, value: FloatArray, size: int = 3) -> FloatArray:
    """Return ``value`` as a float array of ``size`` after checking it is finite."""
    arr = np.asarray(value, dtype=float)
    if arr.shape != (size,):
        raise ModelInputError(f"{name}: expected shape ({size},), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ModelInputError(f"{name}: not finite: {arr}")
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
            from exca_funnel_control.resources import urdf_path as default_urdf
            urdf_path = default_urdf()
        self.urdf_path = Path(urdf_path)
        self.model = pin.buildModelFromUrdf(str(self.urdf_path))
        names = tuple(self.model.names[1:])
        if names != JOINT_NAMES:
            raise ModelInputError(f"{self.urdf_path}: joints {names}, expected {JOINT_NAMES}")
        for i, jid in enumerate(range(1, 4)):
            inertia = self.model.inertias[jid]
            self.model.inertias[jid] = pin.Inertia(inertia.mass * mass_scale[i], inertia.lever.copy(),
                                                   inertia.inertia * inertia_scale[i])
        self._nominal = [pin.Inertia(self.model.inertias[j]) for j in range(1, 4)]
        self.data = self.model.createData()
        self.payload_kg = 0.0
        self.tip_frame = self.model.getFrameId("bucket_tip")

    # --------------------------------------------------------------- payload
    def set_payload(self, mass_kg: float, position_in_bucket: tuple[float, float] = (0.30, 0.05)) -> None:
        """Add a point mass (kg) at (x, z) m in the bucket frame (replaces any earlier one)."""
        if not (math.isfinite(mass_kg) and mass_kg >= 0.0):
            raise ModelInputError(f"payload mass {mass_kg!r} kg must be finite and >= 0")
        base = pin.Inertia(self._nominal[2])
        if mass_kg > 0.0:
            x, z = position_in_bucket
            base = base + pin.Inertia(mass_kg, np.array([x, 0.0, z]), np.zeros((3, 3)))
        self.model.inertias[3] = base
        self.payload_kg = float(mass_kg)

    # --------------------------------------------------------------- terms
    def mass_matrix(self, q: FloatArray) -> FloatArray:
        """M(q), 3x3, kg m^2 (symmetric: CRBA fills the upper triangle only)."""
        M = pin.crba(self.model, self.data, q)
        return np.triu(M) + np.triu(M, 1).T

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
