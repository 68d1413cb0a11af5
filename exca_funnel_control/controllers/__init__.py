"""Joint-space controllers: backstepping funnel variants C1/C2/C3 and the PID baseline.

:func:`make_controller` builds one by name with its nominal model; :func:`gains_class`
gives the frozen gains dataclass a node declares its parameters from.
"""
from __future__ import annotations

from typing import Any, Mapping

from exca_funnel_control.controllers.backstepping import BacksteppingController, BacksteppingGains
from exca_funnel_control.controllers.base import Controller
from exca_funnel_control.controllers.nominal import NominalModel
from exca_funnel_control.controllers.pid import PIDController, PIDGains
from exca_funnel_control.dynamics import RigidBodyModel
from exca_funnel_control.params import Machine, load_machine

CONTROLLERS = ("C1", "C2", "C3", "PID")


def gains_class(kind: str) -> type:
    """The gains dataclass of controller ``kind`` (C1, C2, C3 or PID)."""
    if kind in ("C1", "C2", "C3"):
        return BacksteppingGains
    if kind == "PID":
        return PIDGains
    raise ValueError(f"controller = {kind!r}: must be one of {CONTROLLERS}")


def default_gains(kind: str, **overrides: Any) -> Any:
    """Default gains of ``kind`` with ``overrides`` applied (validated)."""
    if kind in ("C1", "C2", "C3"):
        overrides.pop("variant", None)
        return BacksteppingGains.for_variant(kind, **overrides)
    return gains_class(kind)(**overrides)


def make_controller(kind: str, machine: Machine | None = None, rigid: RigidBodyModel | None = None,
                    gains_overrides: Mapping[str, Any] | None = None) -> Controller:
    """Controller ``kind`` with its nominal model (packaged machine and URDF by default)."""
    machine = machine if machine is not None else load_machine()
    rigid = rigid if rigid is not None else RigidBodyModel()
    gains = default_gains(kind, **dict(gains_overrides or {}))
    model = NominalModel(machine, rigid)
    if kind == "PID":
        return PIDController(gains, model)
    return BacksteppingController(gains, model)


__all__ = ["CONTROLLERS", "Controller", "default_gains", "gains_class", "make_controller"]
