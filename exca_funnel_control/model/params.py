# SPDX-License-Identifier: Apache-2.0
"""Machine parameters of the excavator arm, as frozen dataclasses.

Every number has a home in ``config/excavator.yaml`` (ROS 2 parameter-file form,
under ``/**: ros__parameters: machine:``); this module only gives it a type, checks
it and derives what follows from it. Per-joint tuples are ordered boom, arm, bucket.

The plant simulator may deviate from these nominal values (:class:`PlantDeviation`),
so that the controller's model is not the plant.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
import math
from pathlib import Path
from typing import Any, Mapping

import numpy as np
import yaml

JOINT_NAMES: tuple[str, str, str] = ('boom_joint', 'arm_joint', 'bucket_joint')
JOINT_LABELS: tuple[str, str, str] = ('boom', 'arm', 'bucket')
N_JOINTS = 3

Vec3 = tuple[float, float, float]


class ParameterError(ValueError):
    """A parameter value breaks the rule it must satisfy (the message names both)."""


def _require(ok: bool, name: str, value: Any, rule: str) -> None:
    if not ok:
        raise ParameterError(f'{name} = {value!r}: must be {rule}')


def _vec3(name: str, value: Any, rule: str = 'finite', positive: bool = False,
          nonneg: bool = False) -> Vec3:
    try:
        arr = tuple(float(v) for v in value)
    except TypeError as exc:
        raise ParameterError(f'{name} = {value!r}: must be a list of 3 numbers') from exc
    _require(len(arr) == N_JOINTS, name, value, 'a list of 3 numbers (boom, arm, bucket)')
    _require(all(math.isfinite(v) for v in arr), name, value, 'finite')
    if positive:
        _require(all(v > 0.0 for v in arr), name, value, '> 0 for every joint')
    if nonneg:
        _require(all(v >= 0.0 for v in arr), name, value, '>= 0 for every joint')
    return arr  # type: ignore[return-value]


def _float(name: str, value: Any) -> float:
    try:
        return float(value)
    except (TypeError, ValueError) as exc:
        raise ParameterError(f'{name} = {value!r}: must be a number') from exc


def _positive(name: str, value: Any) -> float:
    value = _float(name, value)
    _require(math.isfinite(value) and value > 0.0, name, value, 'finite and > 0')
    return value


@dataclass(frozen=True)
class Geometry:
    """Table 1 lengths (m) and angles (deg) of the linkages; see docs/model.md."""

    AE: float = 0.22
    AF: float = 0.88
    BG: float = 0.944
    BH: float = 0.275
    KC: float = 0.128
    CM: float = 0.133
    KJ: float = 0.222
    MJ: float = 0.206
    KI: float = 0.748
    L1: float = 1.806
    L2: float = 1.151
    L3: float = 0.535
    EAN_deg: float = 55.16
    BAF_deg: float = 18.32
    ABG_deg: float = 34.33
    HBC_deg: float = 145.18
    BCK_deg: float = 3.71
    BKI_deg: float = 14.94
    MCD_deg: float = 105.15

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            value = _float(f'geometry.{f.name}', getattr(self, f.name))
            object.__setattr__(self, f.name, value)
            if f.name.endswith('_deg'):
                _require(math.isfinite(value) and -360.0 <= value <= 360.0,
                         f'geometry.{f.name}', value, 'an angle in [-360, 360] deg')
            else:
                _positive(f'geometry.{f.name}', value)


@dataclass(frozen=True)
class Cylinders:
    """Piston areas (m^2; 1 = cap side, 2 = rod side) and dead volumes (m^3)."""

    area_cap_m2: Vec3 = (3.12e-3, 2.38e-3, 2.38e-3)
    area_rod_m2: Vec3 = (7.1e-4, 7.1e-4, 7.1e-4)
    dead_volume_m3: Vec3 = (3.0e-4, 3.0e-4, 3.0e-4)

    def __post_init__(self) -> None:
        cap = _vec3('cylinders.area_cap_m2', self.area_cap_m2, positive=True)
        rod = _vec3('cylinders.area_rod_m2', self.area_rod_m2, positive=True)
        for i in range(N_JOINTS):
            _require(rod[i] < cap[i], f'cylinders.area_rod_m2[{i}]', rod[i],
                     f'< area_cap_m2[{i}] = {cap[i]} (annulus smaller than the bore)')
        object.__setattr__(self, 'area_cap_m2', cap)
        object.__setattr__(self, 'area_rod_m2', rod)
        object.__setattr__(self, 'dead_volume_m3',
                           _vec3('cylinders.dead_volume_m3', self.dead_volume_m3, positive=True))


@dataclass(frozen=True)
class Hydraulics:
    """Supply, oil and valve data (not in the paper; sources in docs/model.md)."""

    beta_e_Pa: float = 7.0e8
    p_supply_Pa: float = 16.0e6
    p_tank_Pa: float = 0.3e6
    p_relief_Pa: float = 20.0e6
    valve_gain: float = 6.7e-8
    spool_tau_s: float = 0.010
    deadband_V: float = 0.1
    u_max_V: float = 10.0
    leakage_m3_per_s_Pa: float = 1.0e-13
    rod_edge_ratio: float = 0.5
    #: per valve (boom, arm, bucket), as the ramp test measures them (``exca_eval
    #: commission``); None: ``deadband_V`` for every valve. The controllers compensate these.
    deadband_valves_V: tuple[float, float, float] | None = None

    def __post_init__(self) -> None:
        for name in ('beta_e_Pa', 'p_supply_Pa', 'p_tank_Pa', 'p_relief_Pa', 'valve_gain',
                     'spool_tau_s', 'u_max_V', 'rod_edge_ratio'):
            object.__setattr__(self, name, _positive(f'hydraulics.{name}', getattr(self, name)))
        for name in ('deadband_V', 'leakage_m3_per_s_Pa'):
            object.__setattr__(self, name, _float(f'hydraulics.{name}', getattr(self, name)))
        _require(self.p_tank_Pa < self.p_supply_Pa <= self.p_relief_Pa, 'hydraulics.p_supply_Pa',
                 self.p_supply_Pa,
                 f'in (p_tank_Pa, p_relief_Pa] = ({self.p_tank_Pa}, {self.p_relief_Pa}]')
        _require(0.0 <= self.deadband_V < self.u_max_V, 'hydraulics.deadband_V', self.deadband_V,
                 f'in [0, u_max_V = {self.u_max_V})')
        _require(math.isfinite(self.leakage_m3_per_s_Pa) and self.leakage_m3_per_s_Pa >= 0.0,
                 'hydraulics.leakage_m3_per_s_Pa', self.leakage_m3_per_s_Pa, 'finite and >= 0')
        _require(self.rod_edge_ratio <= 1.0, 'hydraulics.rod_edge_ratio', self.rod_edge_ratio,
                 'in (0, 1]')
        if self.deadband_valves_V is not None:
            db = _vec3('hydraulics.deadband_valves_V', self.deadband_valves_V, nonneg=True)
            _require(all(v < self.u_max_V for v in db), 'hydraulics.deadband_valves_V', db,
                     f'each in [0, u_max_V = {self.u_max_V})')
            object.__setattr__(self, 'deadband_valves_V', db)

    def valve_deadbands(self) -> tuple[float, float, float]:
        """Return the deadband of each valve (V): the measured ones, else ``deadband_V``."""
        if self.deadband_valves_V is not None:
            return self.deadband_valves_V
        return (self.deadband_V, self.deadband_V, self.deadband_V)

    def edge_gains(self) -> tuple[float, float]:
        """Flow gains (m^3/(s V Pa^0.5)) of the cap-side and the rod-side edges.

        Cap side: P->A, A->T; rod side: P->B, B->T.
        """
        return self.valve_gain, self.valve_gain * self.rod_edge_ratio


@dataclass(frozen=True)
class Friction:
    """Joint friction T_f = a1 (tanh(g1 v) - tanh(g2 v)) + a2 tanh(g3 v) + a3 v (paper Eq. 2)."""

    a1_Nm: Vec3 = (50.0, 15.0, 5.0)
    a2_Nm: Vec3 = (100.0, 30.0, 10.0)
    a3_Nms: Vec3 = (15.0, 15.0, 15.0)
    g1_s: Vec3 = (100.0, 100.0, 100.0)
    g2_s: Vec3 = (10.0, 10.0, 10.0)
    g3_s: Vec3 = (100.0, 100.0, 100.0)

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            object.__setattr__(self, f.name, _vec3(f'friction.{f.name}', getattr(self, f.name),
                                                   nonneg=True))

    def scaled(self, factor: float) -> "Friction":
        return Friction(a1_Nm=tuple(factor * a for a in self.a1_Nm),  # type: ignore[arg-type]
                        a2_Nm=tuple(factor * a for a in self.a2_Nm),  # type: ignore[arg-type]
                        a3_Nms=tuple(factor * a for a in self.a3_Nms),  # type: ignore[arg-type]
                        g1_s=self.g1_s, g2_s=self.g2_s, g3_s=self.g3_s)


@dataclass(frozen=True)
class Machine:
    """The whole machine description: what config/excavator.yaml holds."""

    geometry: Geometry = field(default_factory=Geometry)
    cylinders: Cylinders = field(default_factory=Cylinders)
    hydraulics: Hydraulics = field(default_factory=Hydraulics)
    friction: Friction = field(default_factory=Friction)
    joint_lower_rad: Vec3 = (-0.4, -2.8, -3.2)
    joint_upper_rad: Vec3 = (1.2, -0.4, 0.6)

    def __post_init__(self) -> None:
        lo = _vec3('joint_lower_rad', self.joint_lower_rad)
        hi = _vec3('joint_upper_rad', self.joint_upper_rad)
        for i in range(N_JOINTS):
            _require(lo[i] < hi[i], f'joint_lower_rad[{i}]', lo[i],
                     f'< joint_upper_rad[{i}] = {hi[i]}')
        object.__setattr__(self, 'joint_lower_rad', lo)
        object.__setattr__(self, 'joint_upper_rad', hi)

    @property
    def q_lower(self) -> np.ndarray:
        return np.asarray(self.joint_lower_rad, dtype=float)

    @property
    def q_upper(self) -> np.ndarray:
        return np.asarray(self.joint_upper_rad, dtype=float)


def _build(cls: type, data: Mapping[str, Any] | None, where: str) -> Any:
    data = dict(data or {})
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(data) - names)
    if unknown:
        raise ParameterError(f'{where}: unknown key(s) {unknown}; known: {sorted(names)}')
    return cls(**data)


def machine_from_dict(data: Mapping[str, Any]) -> Machine:
    """Build a :class:`Machine` from the ``machine:`` mapping of the YAML file."""
    data = dict(data)
    parts = {
        'geometry': _build(Geometry, data.pop('geometry', None), 'machine.geometry'),
        'cylinders': _build(Cylinders, data.pop('cylinders', None), 'machine.cylinders'),
        'hydraulics': _build(Hydraulics, data.pop('hydraulics', None), 'machine.hydraulics'),
        'friction': _build(Friction, data.pop('friction', None), 'machine.friction'),
    }
    return _build(Machine, {**data, **parts}, 'machine')


def load_machine(path: str | Path | None = None) -> Machine:
    """Load the machine description (default: the packaged ``config/excavator.yaml``)."""
    if path is None or str(path) == '':
        from exca_funnel_control.model.resources import config_path
        path = config_path('excavator.yaml')
    with open(path, encoding='utf-8') as fh:
        doc = yaml.safe_load(fh)
    try:
        data = doc['/**']['ros__parameters']['machine']
    except (KeyError, TypeError) as exc:
        raise ParameterError(f"{path}: expected '/**: ros__parameters: machine: ...'") from exc
    return machine_from_dict(data)


@dataclass(frozen=True)
class PlantDeviation:
    """How the simulated plant differs from the nominal machine (1.0 = identical).

    The controller always uses the nominal :class:`Machine`; the plant applies these
    factors, so that a closed-loop study does not run the model against itself.
    """

    mass_scale: Vec3 = (1.0, 1.0, 1.0)
    inertia_scale: Vec3 = (1.0, 1.0, 1.0)
    friction_scale: float = 1.0
    beta_e_scale: float = 1.0
    valve_gain_scale: Vec3 = (1.0, 1.0, 1.0)
    leakage_scale: float = 1.0
    spool_tau_scale: float = 1.0
    deadband_V: float | None = None   # None: keep the nominal deadband

    def __post_init__(self) -> None:
        object.__setattr__(self, 'mass_scale', _vec3('mass_scale', self.mass_scale, positive=True))
        object.__setattr__(self, 'inertia_scale',
                           _vec3('inertia_scale', self.inertia_scale, positive=True))
        object.__setattr__(self, 'valve_gain_scale',
                           _vec3('valve_gain_scale', self.valve_gain_scale, positive=True))
        for name in ('friction_scale', 'leakage_scale'):
            v = float(getattr(self, name))
            _require(math.isfinite(v) and v >= 0.0, name, v, 'finite and >= 0')
        for name in ('beta_e_scale', 'spool_tau_scale'):
            _positive(name, getattr(self, name))
        if self.deadband_V is not None:
            _require(math.isfinite(self.deadband_V) and self.deadband_V >= 0.0, 'deadband_V',
                     self.deadband_V, 'finite and >= 0, or None')

    @staticmethod
    def from_dict(data: Mapping[str, Any] | None) -> "PlantDeviation":
        return _build(PlantDeviation, data, 'plant deviation')

    def apply(self, m: Machine) -> Machine:
        """Return the hydraulics and friction the plant simulates.

        ``m`` with these factors applied.

        Mass and inertia factors act on the plant's own Pinocchio model
        (:class:`exca_funnel_control.model.dynamics.RigidBodyModel`), valve gain factors on the
        plant's valves; neither is part of :class:`Machine`.
        """
        h = m.hydraulics
        hyd = dataclasses.replace(
            h, beta_e_Pa=h.beta_e_Pa * self.beta_e_scale,
            leakage_m3_per_s_Pa=h.leakage_m3_per_s_Pa * self.leakage_scale,
            spool_tau_s=h.spool_tau_s * self.spool_tau_scale,
            deadband_V=h.deadband_V if self.deadband_V is None else min(self.deadband_V,
                                                                         0.5 * h.u_max_V))
        return dataclasses.replace(m, hydraulics=hyd,
                                   friction=m.friction.scaled(self.friction_scale))
