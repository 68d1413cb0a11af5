# SPDX-License-Identifier: Apache-2.0
"""Decorators that keep an exception of ``funnel_controller``'s code out of rclpy.

:func:`callback` wraps a subscription or timer callback: an exception goes to the owner's
fail-safe (``internal_error``), never out. :func:`transition` wraps a lifecycle transition:
the reason is logged and kept in the node's ``transition_error``, and the transition fails
(rclpy would turn it into ERROR without a word).
"""
from __future__ import annotations

from collections.abc import Callable
import functools
import traceback
from typing import Any

from rclpy.lifecycle import LifecycleState, TransitionCallbackReturn

from exca_funnel_control.model.params import ParameterError

Transition = Callable[..., TransitionCallbackReturn]


def callback(what: str) -> Callable[[Callable[..., None]], Callable[..., None]]:
    """Wrap a callback method: an exception goes to ``self.internal_error(what, exc)``."""
    def wrap(method: Callable[..., None]) -> Callable[..., None]:
        @functools.wraps(method)
        def guarded(self: Any, *args: Any) -> None:
            try:
                method(self, *args)
            except Exception as exc:  # noqa: BLE001 - a callback must not raise into rclpy
                self.internal_error(what, exc)
        return guarded
    return wrap


def transition(what: str) -> Callable[[Transition], Transition]:
    """Wrap a lifecycle transition of a node with a ``transition_error`` attribute.

    A ParameterError, ValueError or OSError is logged with the reason and fails the transition;
    any other exception is logged with its traceback and answers ERROR.
    """
    def wrap(method: Transition) -> Transition:
        @functools.wraps(method)
        def guarded(self: Any, state: LifecycleState) -> TransitionCallbackReturn:
            try:
                result = method(self, state)
            except (ParameterError, ValueError, OSError) as exc:
                self.transition_error = f'{what} failed: {exc}'
                self.get_logger().error(self.transition_error)
                return TransitionCallbackReturn.FAILURE
            except Exception as exc:  # noqa: BLE001 - reported, then the transition fails
                self.transition_error = f'{what} failed: {exc!r}'
                self.get_logger().error(f'{self.transition_error}\n{traceback.format_exc()}')
                return TransitionCallbackReturn.ERROR
            if result == TransitionCallbackReturn.SUCCESS:
                self.transition_error = None
            return result
        return guarded
    return wrap
