# SPDX-License-Identifier: Apache-2.0
"""ROS parameters declared with full descriptors, one by one or from a frozen dataclass.

:func:`declare_parameter` declares one parameter (its description with the unit, its
range, read-only or not) and checks the range of every number it holds, arrays too;
:func:`declare_dataclass_parameters` declares every field of a frozen dataclass (the
field metadata of :func:`exca_funnel_control.model.types.gain_field`) and builds it;
:func:`build_dataclass` builds one from parameter values, its validation errors reworded
to name the parameters. Generic helpers of both nodes: the controller's own parameters
are in :mod:`exca_funnel_control.ros.parameters`.
"""
from __future__ import annotations

import array
from collections.abc import Mapping, Sequence
import dataclasses
import math
import typing
from typing import Any, TypeVar

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.node import Node
from rclpy.parameter import Parameter

from exca_funnel_control.model.params import ParameterError

T = TypeVar('T')


def _range_text(lo: float, hi: float, unit: str) -> str:
    unit = f' {unit}' if unit else ''
    if math.isfinite(lo) and math.isfinite(hi):
        return f'finite and in [{lo:g}, {hi:g}]{unit}'
    if math.isfinite(lo):
        return f'finite and >= {lo:g}{unit}'
    if math.isfinite(hi):
        return f'finite and <= {hi:g}{unit}'
    return 'finite'


def _check_range(name: str, value: Any, lo: float, hi: float, unit: str) -> None:
    """Raise ParameterError unless every number in ``value`` is finite and in [lo, hi]."""
    values = value if isinstance(value, (list, tuple)) else [value]
    for v in values:
        if isinstance(v, (bool, str)) or v is None:
            continue
        if not (math.isfinite(float(v)) and lo <= float(v) <= hi):
            raise ParameterError(f'parameter {name} = {value!r}: every value must be '
                                 f'{_range_text(lo, hi, unit)}')


# min/max: keyword names the callers pass (model.types.gain_field's metadata keys alike).
def declare_parameter(node: Node, name: str, default: Any, description: str, unit: str = '',
                      *, read_only: bool = True, min: float = -math.inf, max: float = math.inf,  # noqa: A002
                      constraints: str = '', param_type: Parameter.Type | None = None) -> Any:
    """Declare one parameter with a full descriptor and return its value.

    The description gets the unit appended (``"... [s]"``); ``min``/``max`` become a
    ``floating_point_range`` (doubles) or ``integer_range`` (integers) when both are
    finite, and are checked here for every number (also in arrays, which ROS does not
    range-check), so ``ros2 param describe`` shows the rule the node enforces.

    Parameters
    ----------
    default
        Default value; its type is the parameter's type (use floats for doubles; tuples
        and lists become arrays). ``None`` declares a typed parameter without a value
        (``param_type`` then gives the type); reading it gives None.
    param_type
        The type, when ``default`` is None.

    Raises
    ------
    ParameterError
        The value (from an override or a parameter file) breaks the range.
    rclpy.exceptions.ParameterException
        ROS rejected it (wrong type, out of a declared range); the message names it.
    """
    text = f'{description} [{unit}]' if unit else description
    rule = constraints or (_range_text(min, max, unit) if (math.isfinite(min)
                                                          or math.isfinite(max)) else '')
    descriptor = ParameterDescriptor(description=text, read_only=read_only,
                                     additional_constraints=rule)
    if isinstance(default, tuple):
        default = list(default)
    if math.isfinite(min) and math.isfinite(max):
        if isinstance(default, float):
            descriptor.floating_point_range = [FloatingPointRange(from_value=float(min),
                                                                  to_value=float(max))]
        elif isinstance(default, int) and not isinstance(default, bool):
            descriptor.integer_range = [IntegerRange(from_value=int(min), to_value=int(max))]
    value = node.declare_parameter(name, param_type if default is None else default,
                                   descriptor).value
    if isinstance(value, array.array):     # rclpy hands some arrays over as array.array
        value = value.tolist()
    if value is not None:
        _check_range(name, value, min, max, unit)
    return value


def _parameter_type(annotation: Any) -> Parameter.Type:
    """Return the ROS type of a dataclass field annotated ``float | None`` (and similar)."""
    args = [a for a in typing.get_args(annotation) if a is not type(None)]
    base = args[0] if args else annotation
    table = {float: Parameter.Type.DOUBLE, int: Parameter.Type.INTEGER,
             bool: Parameter.Type.BOOL, str: Parameter.Type.STRING}
    if base not in table:
        raise TypeError(f'cannot declare a ROS parameter for a field of type {annotation}')
    return table[base]


def _field_default(f: dataclasses.Field) -> Any:
    if f.default is not dataclasses.MISSING:
        return f.default
    if f.default_factory is not dataclasses.MISSING:
        return f.default_factory()
    raise TypeError(f'field {f.name} has no default: cannot declare it as a parameter')


def _ros_value(default: Any) -> Any:
    """Return a dataclass default as a ROS parameter value (tuples of numbers -> double arrays)."""
    if isinstance(default, tuple):
        if all(isinstance(v, bool) for v in default):
            return list(default)
        if all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in default):
            return [float(v) for v in default]
        raise TypeError(f'cannot declare a ROS parameter for the tuple {default!r}')
    if isinstance(default, (bool, int, float, str)) or default is None:
        return default
    raise TypeError(f'cannot declare a ROS parameter for the value {default!r}')


def declare_dataclass_parameters(node: Node, prefix: str, cls: type[T], *,
                                 defaults: T | None = None, fixed: Sequence[str] = (),
                                 descriptions: Mapping[str, str] | None = None,
                                 force_read_only: bool = False) -> T:
    """Declare every field of the frozen dataclass ``cls`` as ``<prefix><field>`` and build it.

    Field ``metadata`` (see :func:`exca_funnel_control.model.types.gain_field`)
    gives ``description``, ``unit``, ``min``, ``max`` and ``read_only``; a field without
    metadata uses ``descriptions[field]`` or its own name. Tuples become double arrays; a
    field whose default is None (``float | None``) becomes a typed parameter without a
    value (reading it gives None).

    Parameters
    ----------
    defaults
        An instance whose values are the parameters' defaults (default: the fields'
        defaults), e.g. a variant's own defaults.
    fixed
        Fields not declared: they keep their value from ``defaults`` (e.g. a field another
        parameter already decides).
    force_read_only
        Declare every parameter read-only (for a node that applies them only at start).

    Returns
    -------
    An instance of ``cls`` built from the parameter values (see :func:`build_dataclass`).

    Raises
    ------
    ParameterError, rclpy.exceptions.ParameterException
        A value breaks its type, its range or the dataclass's own validation; the message
        names the parameter and the rule.
    """
    hints = typing.get_type_hints(cls)
    values: dict[str, Any] = {}
    for f in dataclasses.fields(cls):  # type: ignore[arg-type]
        default = (getattr(defaults, f.name) if defaults is not None else _field_default(f))
        if f.name in fixed:
            values[f.name] = default
            continue
        meta = f.metadata
        default = _ros_value(default)
        values[f.name] = declare_parameter(
            node, prefix + f.name, default,
            meta.get('description') or (descriptions or {}).get(f.name, f.name),
            meta.get('unit', ''), read_only=force_read_only or bool(meta.get('read_only', False)),
            min=meta.get('min', -math.inf), max=meta.get('max', math.inf),
            param_type=_parameter_type(hints[f.name]) if default is None else None)
    return build_dataclass(cls, prefix, values)


def build_dataclass(cls: type[T], prefix: str, values: Mapping[str, Any]) -> T:
    """``cls(**values)`` with lists turned into tuples; errors re-worded to name parameters.

    A ``ValueError`` of the dataclass's validation that names a field (``"Cls.field = ..."``
    or ``"field = ..."``) is raised again as a :class:`ParameterError` naming the
    parameter ``<prefix><field>``.
    """
    kwargs = {k: tuple(v) if isinstance(v, (list, array.array)) else v
              for k, v in values.items()}
    try:
        return cls(**kwargs)
    except ValueError as exc:
        text = str(exc)
        for f in dataclasses.fields(cls):  # type: ignore[arg-type]
            for written in (f'{cls.__name__}.{f.name}', f.name):
                if text.startswith(written + ' ') or text.startswith(written + '['):
                    text = prefix + f.name + text[len(written):]
                    raise ParameterError(f'parameter {text}') from exc
        raise ParameterError(f'parameters {prefix}*: {text}') from exc
