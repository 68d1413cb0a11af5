# SPDX-License-Identifier: Apache-2.0
"""The diagnostics reporter both nodes publish their statuses with, and its helpers.

:class:`DiagnosticsReporter` publishes a node's statuses on /diagnostics (one status, or
one per task) at once on a change and periodically; :class:`Level` is a status's level;
:func:`status_source` splits a status name into node and task (for tools and tests);
:func:`format_vector` writes a vector for log lines and diagnostic values. The
controller's own tasks and key/values are in :mod:`exca_funnel_control.ros.diagnostics`.
"""
from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from enum import IntEnum
import threading
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
import numpy as np
from numpy.typing import ArrayLike
from rclpy.clock import Clock, ClockType
from rclpy.node import Node

from exca_funnel_control.ros.common import DIAGNOSTICS_TOPIC, RELIABLE_QOS


class Level(IntEnum):
    """``diagnostic_msgs/DiagnosticStatus`` levels."""

    OK = 0
    WARN = 1
    ERROR = 2


class DiagnosticsReporter:
    """A node's statuses on /diagnostics: at once on a change, and periodically.

    Two forms:

    * one status named after the node (``tasks`` empty), as plant_sim reports;
    * one status per task (``tasks``, e.g. inputs, control, timing), named
      ``<fully qualified node name>: <task>`` as diagnostic_updater names them, so two
      controllers under different namespaces never share a status name.

    The period runs on the steady clock (not the node clock), so the statuses keep coming
    while a simulated clock is paused or has not started. :meth:`update` may be called
    from any thread (the node's safety thread and watchdog report from their own).

    Parameters
    ----------
    node
        The owning node; the statuses are named after it.
    hardware_id
        ``DiagnosticStatus.hardware_id``.
    values
        Called at every publication for the key/values (str -> str): of the one status,
        or, with ``tasks``, a mapping task -> key/values.
    period_s
        Period (s) of the repeated publication (the contract wants at least 1 Hz).
    tasks
        The task names, in the order they are published.
    callback_group
        The group of the periodic timer (the controller puts it on its safety thread, so
        the statuses keep coming while the control thread is busy).
    """

    def __init__(self, node: Node, hardware_id: str, values: Callable[[], Mapping[str, Any]],
                 period_s: float = 1.0, *, tasks: Sequence[str] = (),
                 callback_group: Any = None) -> None:
        self._node = node
        self._hardware_id = hardware_id
        self._values = values
        self._tasks = tuple(tasks)
        self._publisher = node.create_publisher(DiagnosticArray, DIAGNOSTICS_TOPIC, RELIABLE_QOS)
        keys = self._tasks or ('',)
        self._state = dict.fromkeys(keys, (Level.WARN, 'starting'))
        self._lock = threading.RLock()
        self._timer = node.create_timer(period_s, self._on_timer, callback_group=callback_group,
                                        clock=Clock(clock_type=ClockType.STEADY_TIME))
        self._failed = False

    def name(self, task: str = '') -> str:
        """Return the status name of ``task`` ("" in the one-status form)."""
        if not self._tasks:
            return self._node.get_name()
        return f'{self._node.get_fully_qualified_name()}: {task}'

    @property
    def level(self) -> Level:
        """The worst level of all tasks."""
        return max(level for level, _ in self._state.values())

    @property
    def message(self) -> str:
        """The message of the one status, or of the first task at the worst level."""
        worst = self.level
        return next(m for level, m in self._state.values() if level == worst)

    def status(self, task: str = '') -> tuple[Level, str]:
        """Return the level and message of ``task``."""
        return self._state[task]

    def update(self, level: Level, message: str, task: str = '') -> bool:
        """Set a status; publish at once and return True if its level or message changed."""
        with self._lock:
            if (level, message) == self._state[task]:
                return False
            self._state[task] = (level, message)
            self.publish()
            return True

    def _on_timer(self) -> None:
        try:
            self.publish()
        except Exception as exc:  # noqa: BLE001 - a timer callback must not raise into rclpy
            if not self._failed:
                self._node.get_logger().error(f'cannot publish /diagnostics: {exc!r}')
            self._failed = True

    def publish(self) -> None:
        """Publish every status with fresh values."""
        with self._lock:
            values = self._values()
            statuses = []
            for task, (level, message) in self._state.items():
                status = DiagnosticStatus(level=bytes([int(level)]), name=self.name(task),
                                          message=message, hardware_id=self._hardware_id)
                items = values.get(task, {}) if self._tasks else values
                status.values = [KeyValue(key=str(k), value=str(v)) for k, v in items.items()]
                statuses.append(status)
            msg = DiagnosticArray(status=statuses)
            msg.header.stamp = self._node.get_clock().now().to_msg()
            self._publisher.publish(msg)


def status_source(name: str) -> tuple[str, str]:
    """Return the node's base name and the task of a status name.

    ``"/ns/funnel_controller: control"`` -> ``("funnel_controller", "control")``, ``"plant_sim"``
    -> ``("plant_sim", "")`` (for the tools and tests that read /diagnostics).
    """
    node, _, task = name.partition(': ')
    return node.rstrip('/').rsplit('/', 1)[-1], task


def format_vector(values: ArrayLike, digits: int = 4) -> str:
    """Return ``[a, b, c]`` with ``digits`` decimals, for log lines and diagnostic values."""
    return '[' + ', '.join(f'{float(v):.{digits}f}' for v in np.asarray(values).reshape(-1)) + ']'
