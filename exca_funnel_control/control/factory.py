# SPDX-License-Identifier: Apache-2.0
"""Joint-space controllers: backstepping funnel variants C1/C2/C3 and the PID baseline.

:func:`make_controller` builds one by name with its nominal model; :func:`gains_class`
gives the frozen gains dataclass a node declares its parameters from.

A controller is *commissioned* when the valve deadband it compensates was measured on the
machine (``exca_eval deadband``, :mod:`exca_funnel_control.evaluation.deadband_id`) instead of
taken from the machine description: ``make_controller(kind, deadband_V=measured)``. It then
compensates the measured value with the gains of :data:`COMMISSIONED_GAINS`.
"""
from __future__ import annotations

import dataclasses
import math
from types import MappingProxyType
from typing import Any, Mapping, Sequence

from exca_funnel_control.control.backstepping import BacksteppingController, BacksteppingGains
from exca_funnel_control.control.nominal import NominalModel
from exca_funnel_control.control.pid import PIDController, PIDGains
from exca_funnel_control.control.tuning import Envelope, position_loop_gains, speed_loop_gains
from exca_funnel_control.model.dynamics import RigidBodyModel
from exca_funnel_control.model.params import load_machine, Machine
from exca_funnel_control.model.types import Controller

CONTROLLERS = ('C1', 'C2', 'C3', 'PID')

#: Gains that replace the defaults once the deadband is measured:
#:
#: * ``deadband_smoothing_V`` 0.01 V (default 0.05): the inverse only needs to be smooth
#:   over what is not known of the deadband, and the ramp test's estimates scatter by about
#:   0.01 V (docs/commissioning.md). With the configured 0.1 V on another valve the sharper
#:   inverse is worse.
#: * C1 and C2 take k1 from the gain rule over :data:`COMMISSIONED_ENVELOPE` (the machine
#:   file's bulk modulus measured) instead of the uncommissioned envelope.
#:
#: C3 takes the same (it ignores k1..k3). PID keeps its own: with the sharper inverse its
#: arm oscillates on ``sandbag``.
_BACKSTEPPING_COMMISSIONED = MappingProxyType({'deadband_smoothing_V': 0.01})
COMMISSIONED_GAINS: Mapping[str, Mapping[str, Any]] = MappingProxyType({
    'C1': _BACKSTEPPING_COMMISSIONED, 'C2': _BACKSTEPPING_COMMISSIONED,
    'C3': _BACKSTEPPING_COMMISSIONED, 'PID': MappingProxyType({})})

#: largest measured deadband a controller takes (V): the ramp test's default limit
#: (``exca_eval deadband --u-limit``, 1 V = 10 % of the valve's range). A proportional
#: valve with more overlap than that needs its amplifier's deadband compensation set, not
#: a controller compensating it; and a typo (1.5 for 0.15) would put a +-1.5 V step into
#: every command near zero.
MAX_DEADBAND_V = 1.0


def gains_class(kind: str) -> type:
    """Return the gains dataclass of controller ``kind`` (C1, C2, C3 or PID)."""
    if kind in ('C1', 'C2', 'C3'):
        return BacksteppingGains
    if kind == 'PID':
        return PIDGains
    raise ValueError(f'controller = {kind!r}: must be one of {CONTROLLERS}')


#: the machines a commissioned controller must still hold on: its bulk modulus measured,
#: within 15 % of that (oil temperature), links and payload as uncommissioned
COMMISSIONED_ENVELOPE = Envelope(beta_scale_min=0.85)


def default_gains(kind: str, commissioned: bool = False, machine: Machine | None = None,
                  rigid: RigidBodyModel | None = None, **overrides: Any) -> Any:
    """Default gains of ``kind`` with ``overrides`` applied (validated).

    ``commissioned``: the defaults are those of a measured deadband
    (:data:`COMMISSIONED_GAINS`). C1 and C2 take k2 and k1 from the gain rule
    (:mod:`~exca_funnel_control.control.tuning`) for ``machine`` (the packaged one if
    None) over :class:`~exca_funnel_control.control.tuning.Envelope`, or over
    :data:`COMMISSIONED_ENVELOPE` when commissioned, unless ``overrides`` set them (k1
    then follows the k2 given); for the packaged machine uncommissioned that is the
    dataclass default (test_tuning).
    """
    base = dict(COMMISSIONED_GAINS.get(kind, {})) if commissioned else {}
    if kind in ('C1', 'C2') and (commissioned or machine is not None):
        envelope = COMMISSIONED_ENVELOPE if commissioned else Envelope()
        given = {k: v for k, v in {**base, **overrides}.items() if k != 'variant'}
        g = BacksteppingGains.for_variant(kind, **given)
        if 'k2' not in overrides:
            base['k2'] = speed_loop_gains(g.phi_2, envelope)
            g = dataclasses.replace(g, k2=base['k2'])
        if 'k1' not in overrides:
            base['k1'] = position_loop_gains(
                machine if machine is not None else load_machine(),
                rigid if rigid is not None else RigidBodyModel(), g.phi_1,
                tuple(k / p for k, p in zip(g.k2, g.phi_2)), envelope)
    overrides = {**base, **overrides}
    if kind in ('C1', 'C2', 'C3'):
        overrides.pop('variant', None)
        return BacksteppingGains.for_variant(kind, **overrides)
    return gains_class(kind)(**overrides)


def check_deadband(deadband_V: float) -> float:
    """Return a measured deadband (V) as a float.

    ValueError unless finite and 0..MAX_DEADBAND_V.
    """
    v = float(deadband_V)
    if not (math.isfinite(v) and 0.0 <= v <= MAX_DEADBAND_V):
        raise ValueError(f'measured deadband {deadband_V!r} V: must be finite and within '
                         f'0..{MAX_DEADBAND_V:g} V')
    return v


def with_deadband(machine: Machine, deadband_V: float | Sequence[float]) -> Machine:
    """Return ``machine`` with its valves' deadband replaced by the measured (checked) one.

    ``deadband_V``: one value for every valve, or one per valve (boom, arm, bucket), as the
    ramp test measures them; then ``hydraulics.deadband_V`` is their mean (for reports)
    and ``hydraulics.deadband_valves_V`` holds them.
    """
    h = machine.hydraulics
    if isinstance(deadband_V, (int, float)):
        h = dataclasses.replace(h, deadband_V=check_deadband(deadband_V), deadband_valves_V=None)
    else:
        values = tuple(check_deadband(v) for v in deadband_V)
        if len(values) != 3:
            raise ValueError(f'measured deadbands {deadband_V!r} V: one per valve (boom, arm, '
                             'bucket)')
        h = dataclasses.replace(h, deadband_V=sum(values) / 3.0, deadband_valves_V=values)
    return dataclasses.replace(machine, hydraulics=h)


def make_controller(kind: str, machine: Machine | None = None, rigid: RigidBodyModel | None = None,
                    gains_overrides: Mapping[str, Any] | None = None,
                    deadband_V: float | Sequence[float] | None = None) -> Controller:
    """Return a controller ``kind`` with its nominal model (packaged machine and URDF by default).

    ``deadband_V``: the deadband measured on the machine (V), one for every valve or one
    per valve (:func:`with_deadband`). The controller compensates it
    instead of the machine description's, with :data:`COMMISSIONED_GAINS` as its defaults
    (``gains_overrides`` still apply on top). None: not commissioned.
    """
    if kind not in CONTROLLERS:
        raise ValueError(f'controller = {kind!r}: must be one of {CONTROLLERS}')
    machine = machine if machine is not None else load_machine()
    if deadband_V is not None:
        machine = with_deadband(machine, deadband_V)
    rigid = rigid if rigid is not None else RigidBodyModel()
    gains = default_gains(kind, deadband_V is not None, machine, rigid,
                          **dict(gains_overrides or {}))
    model = NominalModel(machine, rigid, getattr(gains, 'cavitation_weight_floor', 0.0),
                         getattr(gains, 'h3_rod_edge_ratio', 0.0))
    if kind == 'PID':
        return PIDController(gains, model)
    return BacksteppingController(gains, model)


__all__ = ['COMMISSIONED_ENVELOPE', 'COMMISSIONED_GAINS', 'CONTROLLERS', 'Controller',
           'check_deadband', 'default_gains', 'gains_class', 'make_controller', 'with_deadband']
