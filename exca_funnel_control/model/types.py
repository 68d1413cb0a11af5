# SPDX-License-Identifier: Apache-2.0
"""The interface every controller of this package implements.

A controller step is a pure function of its inputs and its own state::

    out = controller.step(t, dt, measurement, reference)

``t`` (s) is the time on the caller's clock, ``dt`` (s) the period since the last step.
No clock is read and no random number drawn inside. Gains are a frozen dataclass
validated when built; learned state (weights, filters, the last command) lives in a
separate mutable object that ``reset()`` clears.

Gains dataclass fields carry ``metadata`` with ``description``, ``unit``, ``min``,
``max`` and ``read_only`` (see :func:`gain_field`), from which the ROS node declares its
parameters, so the limits are written once.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
import math
from typing import Any, Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


class FunnelBreach(RuntimeError):
    """A tracking error reached its funnel bound: the transform is singular there."""

    def __init__(self, step: int, joint: int, error: float, bound: float) -> None:
        self.step, self.joint, self.error, self.bound = step, joint, error, bound
        super().__init__(f'funnel breach: |e{step}| = {abs(error):.6g} >= F{step} = {bound:.6g} '
                         f'on joint {joint}')


# min/max: keyword names every gains dataclass passes (the ParameterDescriptor's range).
def gain_field(default: Any, description: str, unit: str = '', min: float = -math.inf,  # noqa: A002
               max: float = math.inf, read_only: bool = False) -> Any:  # noqa: A002
    """Return a dataclass field with the metadata the ROS node needs to declare a parameter.

    Tuples (per-joint gains, boom/arm/bucket) use a default factory-free tuple default.
    ``min``/``max`` bound every element.
    """
    return field(default=default, metadata={'description': description, 'unit': unit,
                                            'min': min, 'max': max, 'read_only': read_only})


def validate_fields(obj: Any) -> None:
    """Check every field of a gains dataclass against its metadata range.

    Raises ``ValueError`` naming the field, the value and the rule it breaks.
    """
    for f in dataclasses.fields(obj):
        lo, hi = f.metadata.get('min', -math.inf), f.metadata.get('max', math.inf)
        value = getattr(obj, f.name)
        values = value if isinstance(value, tuple) else (value,)
        for v in values:
            if isinstance(v, bool) or isinstance(v, str):
                continue
            if not (math.isfinite(float(v)) and lo <= float(v) <= hi):
                raise ValueError(f'{type(obj).__name__}.{f.name} = {value!r}: every value must be '
                                 f'finite and in [{lo}, {hi}]'
                                 + (f" {f.metadata['unit']}" if f.metadata.get('unit') else ''))


@dataclass(frozen=True)
class ControllerInput:
    """What the sensors give the controller at one step.

    ``qd`` is None when the joint-state message carried no velocity; the controller then
    estimates it from ``q``. ``t_sample`` is the sample time (s) of ``q``.
    """

    q: FloatArray                   # joint angles (rad), boom/arm/bucket
    pressures: FloatArray           # 6 chamber pressures (Pa): boom cap, boom rod, arm cap, ...
    qd: FloatArray | None = None    # joint speeds (rad/s) or None
    t_sample: float | None = None


@dataclass(frozen=True)
class Reference:
    """Desired joint motion at one instant (rad, rad/s, rad/s^2, rad/s^3)."""

    q: FloatArray
    qd: FloatArray
    qdd: FloatArray
    qddd: FloatArray

    @staticmethod
    def hold(q: FloatArray) -> "Reference":
        z = np.zeros(3)
        return Reference(np.array(q, dtype=float), z, z.copy(), z.copy())


@dataclass(frozen=True)
class ControlOutput:
    """A controller step's command and its internals, for logs and plots.

    ``u`` (V) is always finite and within the valve range. ``signals`` holds named 3-vectors
    (e.g. ``e1``, ``F1``, ``z1``, ``alpha1``, ``nn2``, ``nn3``, ``qd_est``, ``force_est``)
    whose set depends on the controller; every controller gives at least ``e1`` and ``F1``
    (C1's funnel bound, for the breach count, whichever controller runs).
    """

    u: FloatArray
    signals: dict[str, FloatArray] = field(default_factory=dict)
    breach: FunnelBreach | None = None


@runtime_checkable
class Controller(Protocol):
    """What the closed loop and the ROS node call."""

    name: str

    def step(self, t: float, dt: float, measurement: ControllerInput,
             reference: Reference) -> ControlOutput: ...

    def reset(self) -> None:
        """Clear all learned state and filters (weights to their initial values)."""

    def restart_funnel(self, t: float) -> None:
        """Restart the funnel clock at ``t`` (a new trajectory).

        Widen it if the error at that moment lies outside F(0).
        """
