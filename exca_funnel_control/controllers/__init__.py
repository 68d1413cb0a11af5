"""Joint-space controllers: backstepping funnel variants C1/C2/C3 and the PID baseline.

:func:`make_controller` builds one by name with its nominal model; :func:`gains_class`
gives the frozen gains dataclass a node declares its parameters from.

A controller is *commissioned* when the valve deadband it compensates was measured on the
machine (``exca_eval deadband``, :mod:`exca_funnel_control.deadband_id`) instead of taken
from the machine description: ``make_controller(kind, deadband_V=measured)``. It then
compensates the measured value with the gains of :data:`COMMISSIONED_GAINS`.
"""
from __future__ import annotations

import dataclasses
import math
from types import MappingProxyType
from typing import Any, Mapping

from exca_funnel_control.controllers.backstepping import BacksteppingController, BacksteppingGains
from exca_funnel_control.controllers.base import Controller
from exca_funnel_control.controllers.nominal import NominalModel
from exca_funnel_control.controllers.pid import PIDController, PIDGains
from exca_funnel_control.dynamics import RigidBodyModel
from exca_funnel_control.params import Machine, load_machine

CONTROLLERS = ("C1", "C2", "C3", "PID")

#: Gains that replace the defaults once the deadband is measured (docs/results.md,
#: "Commissioned"; each was measured on 8 seeds x 3 scenarios and on the 200 plants of
#: ``exca_eval campaign --valve-draws --commissioned``, before the sample-age prediction
#: of ``sample_age_max_s`` existed):
#:
#: * ``deadband_smoothing_V`` 0.01 V (default 0.05): the inverse only needs to be smooth
#:   over what is not known of the deadband, and the ramp test's estimates scatter by about
#:   0.01 V (90 % within -0.009..+0.004 V over 200 plants). With the configured 0.1 V on a
#:   0.15 V valve the sharper inverse is worse (docs/results.md).
#: * boom ``k1`` 0.6 rad/s (default 0.48; outer loop gain 15 instead of 12 1/s): with the
#:   valve close to linear the position loop can be stiffer. 0.72 (18 1/s) left the funnel on
#:   7-10 of the 200 plants (all with 5.5-9.3 ms of sensor latency), 0.96 even on the
#:   scenarios.
#: * arm ``k3`` 2000 kN/s (default 2800; force loop 25 instead of 35 1/s): the arm's force
#:   loop sets the margin against latency; 2800 left the funnel on 6 plants. With the
#:   deadband known the arm stays well inside its 0.33 deg bar at the softer loop.
#:
#: C2 and C3 take the same gains (C3 ignores k1..k3). PID keeps its own: with the sharper
#: inverse its boom went from 0.57 to 0.31 deg on ``nominal`` but from 0.61 to 0.83 deg on
#: ``sandbag`` (seed 0), where its arm oscillates (48 V/s of valve travel) either way.
_BACKSTEPPING_COMMISSIONED = MappingProxyType(
    {"deadband_smoothing_V": 0.01, "k1": (0.6, 0.48, 0.4), "k3": (800.0, 2000.0, 2400.0)})
COMMISSIONED_GAINS: Mapping[str, Mapping[str, Any]] = MappingProxyType({
    "C1": _BACKSTEPPING_COMMISSIONED, "C2": _BACKSTEPPING_COMMISSIONED,
    "C3": _BACKSTEPPING_COMMISSIONED, "PID": MappingProxyType({})})

#: largest measured deadband a controller takes (V): the ramp test's default limit
#: (``exca_eval deadband --u-limit``, 1 V = 10 % of the valve's range). A proportional
#: valve with more overlap than that needs its amplifier's deadband compensation set, not
#: a controller compensating it; and a typo (1.5 for 0.15) would put a +-1.5 V step into
#: every command near zero.
MAX_DEADBAND_V = 1.0


def gains_class(kind: str) -> type:
    """The gains dataclass of controller ``kind`` (C1, C2, C3 or PID)."""
    if kind in ("C1", "C2", "C3"):
        return BacksteppingGains
    if kind == "PID":
        return PIDGains
    raise ValueError(f"controller = {kind!r}: must be one of {CONTROLLERS}")


def default_gains(kind: str, commissioned: bool = False, **overrides: Any) -> Any:
    """Default gains of ``kind`` with ``overrides`` applied (validated); ``commissioned``:
    the defaults are those of a measured deadband (:data:`COMMISSIONED_GAINS`)."""
    base = dict(COMMISSIONED_GAINS.get(kind, {})) if commissioned else {}
    overrides = {**base, **overrides}
    if kind in ("C1", "C2", "C3"):
        overrides.pop("variant", None)
        return BacksteppingGains.for_variant(kind, **overrides)
    return gains_class(kind)(**overrides)


def check_deadband(deadband_V: float) -> float:
    """A measured deadband (V) as a float; ValueError unless finite and 0..MAX_DEADBAND_V."""
    v = float(deadband_V)
    if not (math.isfinite(v) and 0.0 <= v <= MAX_DEADBAND_V):
        raise ValueError(f"measured deadband {deadband_V!r} V: must be finite and within "
                         f"0..{MAX_DEADBAND_V:g} V")
    return v


def with_deadband(machine: Machine, deadband_V: float) -> Machine:
    """``machine`` with its valves' deadband replaced by ``deadband_V`` (checked)."""
    return dataclasses.replace(machine, hydraulics=dataclasses.replace(
        machine.hydraulics, deadband_V=check_deadband(deadband_V)))


def make_controller(kind: str, machine: Machine | None = None, rigid: RigidBodyModel | None = None,
                    gains_overrides: Mapping[str, Any] | None = None,
                    deadband_V: float | None = None) -> Controller:
    """Controller ``kind`` with its nominal model (packaged machine and URDF by default).

    ``deadband_V``: the deadband measured on the machine (V). The controller compensates it
    instead of the machine description's, with :data:`COMMISSIONED_GAINS` as its defaults
    (``gains_overrides`` still apply on top). None: not commissioned.
    """
    if kind not in CONTROLLERS:
        raise ValueError(f"controller = {kind!r}: must be one of {CONTROLLERS}")
    machine = machine if machine is not None else load_machine()
    if deadband_V is not None:
        machine = with_deadband(machine, deadband_V)
    rigid = rigid if rigid is not None else RigidBodyModel()
    gains = default_gains(kind, deadband_V is not None, **dict(gains_overrides or {}))
    model = NominalModel(machine, rigid)
    if kind == "PID":
        return PIDController(gains, model)
    return BacksteppingController(gains, model)


__all__ = ["COMMISSIONED_GAINS", "CONTROLLERS", "Controller", "check_deadband", "default_gains",
           "gains_class", "make_controller", "with_deadband"]
