# SPDX-License-Identifier: Apache-2.0
"""The process that runs a node: stop signals, executors, the safety thread, the frozen heap.

:func:`run_node` is the body of both executables' ``main``: it runs the node until
SIGINT/SIGTERM (:class:`StopSignals`) on a :class:`GroupExecutor`, the node's safety
callback group in a :class:`SafetyThread` of its own, and shuts down cleanly.
:class:`FrozenHeap` moves the controller's heap out of the garbage collector's reach after
configure (docs/ros_interface.md, "Threads").
"""
from __future__ import annotations

from collections.abc import Callable, Sequence
import gc
import signal
import sys
import threading
import types
from typing import Any

import rclpy
from rclpy.context import Context
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

#: Errors that mean "the configuration is wrong": reported in one line, no traceback.
CONFIGURATION_ERRORS: tuple[type[BaseException], ...] = (ValueError, OSError, ParameterException)


class StopSignals:
    """SIGINT and SIGTERM, recorded for the main loop, which polls :attr:`received`.

    rclpy's own handlers are not used: its SIGTERM handler ends the process with the
    signal's status, and a SIGINT that a background shell ignores would not stop it. The
    handler raises nothing: an exception raised from a signal handler lands at whatever
    bytecode the main thread is at, half-way through rclpy's own objects as well (an
    ``rclpy.task.Task`` left without its attributes, whose ``__del__`` then prints a
    traceback at shutdown). :meth:`install` sets the handlers, :meth:`ignore` ignores both
    (a second signal must not interrupt a clean-up), :meth:`restore` puts back what was
    there; ``received`` lists the signals that came.
    """

    SIGNALS = (signal.SIGINT, signal.SIGTERM)

    def __init__(self) -> None:
        self.received: list[int] = []
        self._previous: dict[int, Any] = {}

    def _record(self, signum: int, frame: types.FrameType | None) -> None:
        self.received.append(signum)

    def install(self) -> "StopSignals":
        self._previous = {s: signal.signal(s, self._record) for s in self.SIGNALS}
        return self

    def ignore(self) -> None:
        for s in self.SIGNALS:
            signal.signal(s, signal.SIG_IGN)

    def restore(self) -> None:
        for s, handler in self._previous.items():
            signal.signal(s, handler)

    @property
    def names(self) -> str:
        """The signals received, e.g. "SIGINT" ("" if none)."""
        return ', '.join(signal.Signals(n).name for n in self.received)


class GroupExecutor(SingleThreadedExecutor):
    """A SingleThreadedExecutor that leaves out the callbacks of some callback groups.

    The node's own thread runs everything but its safety group, which
    :class:`SafetyThread` runs (``can_execute`` keeps those entities out of this wait set).
    """

    def __init__(self, *, context: Context | None = None, exclude: Sequence[Any] = ()) -> None:
        super().__init__(context=context)
        self._exclude = tuple(exclude)

    def can_execute(self, entity: Any) -> bool:
        group = entity.callback_group
        return (all(group is not g for g in self._exclude)
                and super().can_execute(entity))


class _OneGroupExecutor(SingleThreadedExecutor):
    """Waits on the entities of one callback group of one node.

    Without owning the node (the node stays added to its main executor, which wakes on new
    entities).
    """

    def __init__(self, node: Node, group: Any) -> None:
        super().__init__(context=node.context)
        self._node, self._group = node, group

    def get_nodes(self) -> list[Node]:
        return [self._node]

    def can_execute(self, entity: Any) -> bool:
        return entity.callback_group is self._group and super().can_execute(entity)


#: s: the interpreter's switch interval in a process with a SafetyThread: a thread that
#: waits for the GIL gets it within about this long of asking (Python's default: 5 ms)
SAFETY_SWITCH_INTERVAL_S = 0.001


class SafetyThread:
    """Runs one callback group of a node (its e-stop, reset and status) in a thread of its own.

    So they act while the node's main thread is busy in a long callback.

    rclpy's executors take whole nodes; this one waits on the group's entities only
    (:class:`_OneGroupExecutor`), and the main executor must leave them out
    (:class:`GroupExecutor` with ``exclude=[group]``). The group's entities must exist
    before :meth:`start` (this wait set is not woken by new entities). Python's GIL is
    shared: a callback here waits for a thread that runs Python code up to the
    interpreter's switch interval, which :meth:`start` sets to
    :data:`SAFETY_SWITCH_INTERVAL_S` for the process (Python's default 5 ms, once per
    runnable thread ahead of it, would eat the two 10 ms periods the e-stop has).
    """

    def __init__(self, node: Node, group: Any) -> None:
        self._node = node
        self._executor = _OneGroupExecutor(node, group)
        self._thread = threading.Thread(target=self._spin, daemon=True,
                                        name=f'{node.get_name()}_safety')

    def start(self) -> 'SafetyThread':
        sys.setswitchinterval(min(sys.getswitchinterval(), SAFETY_SWITCH_INTERVAL_S))
        self._thread.start()
        return self

    def _spin(self) -> None:
        while True:
            try:
                self._executor.spin()
                return
            except (ExternalShutdownException, KeyboardInterrupt):
                return
            except Exception as exc:  # noqa: BLE001 - the safety path must keep running
                if not self._node.context.ok():
                    return
                self._node.get_logger().error(f'safety thread: {exc!r}')

    def stop(self, timeout_s: float = 2.0) -> None:
        """Stop spinning and wait (up to ``timeout_s``) for the thread to end."""
        self._executor.shutdown(timeout_sec=timeout_s)
        self._thread.join(timeout_s)


class FrozenHeap:
    """The process's heap, moved out of the garbage collector's reach after configure.

    The heap after the controller's configure (numba, Pinocchio, rclpy: about 130,000
    objects) makes each full collection take about 0.1 s, with the GIL held: eleven
    control periods, and the e-stop's thread waiting too. Frozen (``gc.freeze``), they are
    never scanned again, and a full collection of what is allocated later takes
    microseconds (docs/ros_interface.md, "Threads"). A frozen heap is the whole process's:
    only the executable's node freezes (``enabled``), not a node a test makes in-process.
    """

    def __init__(self, enabled: bool, logger: Any) -> None:
        self.enabled = enabled
        self._logger = logger

    def freeze(self) -> None:
        """Collect once and freeze every object alive (the end of configure)."""
        if self.enabled:
            gc.collect()
            gc.freeze()
            self._logger.info(f'garbage collector: {gc.get_freeze_count()} objects frozen '
                              'after configure')

    def unfreeze(self) -> None:
        """Give the frozen objects back to the collector (cleanup; configure freezes again)."""
        if self.enabled:
            gc.unfreeze()


#: longest wait (s) of run_node's executor for work before it looks at the signals: the
#: longest a stop waits on a node with nothing due on the main thread (an inactive
#: controller); an active one wakes every control period
SIGNAL_POLL_S = 0.05


def run_node(make_node: Callable[[Context], Node], name: str,
             args: Sequence[str] | None = None) -> int:
    """Run a node until SIGINT/SIGTERM; the body of both executables' ``main``.

    SIGINT and SIGTERM are recorded (:class:`StopSignals`; rclpy's own signal handlers are
    not installed), and the main loop stops after the callback it is in, at most
    :data:`SIGNAL_POLL_S` later; the node is then destroyed and the context shut down,
    which also removes Fast DDS's shared-memory files.

    A node with a ``safety_callback_group`` gets that group run in a
    :class:`SafetyThread` beside the main executor; a node with a ``stop()`` method has it
    called before it is destroyed (the controller's lifecycle shutdown: 0 V once).

    Returns
    -------
    int
        0 after a signal or a normal end; 2 if the node could not start because of its
        configuration (the reason is logged as one FATAL line).
    """
    context = Context()
    rclpy.init(args=list(args) if args is not None else None, context=context,
               signal_handler_options=SignalHandlerOptions.NO)
    signals = StopSignals().install()
    node: Node | None = None
    executor: SingleThreadedExecutor | None = None
    safety: SafetyThread | None = None
    try:
        try:
            node = make_node(context)
        except CONFIGURATION_ERRORS as exc:
            rclpy.logging.get_logger(name).fatal(f'cannot start: {exc}')
            return 2
        group = getattr(node, 'safety_callback_group', None)
        executor = GroupExecutor(context=context, exclude=[group] if group is not None else [])
        executor.add_node(node)
        if group is not None:
            safety = SafetyThread(node, group).start()
        # a bounded wait: Python runs the signal handler only between bytecodes, and a
        # node with no timer of its own on this thread (an inactive controller) would
        # otherwise wait in rcl for ever
        while context.ok() and not signals.received:
            executor.spin_once(timeout_sec=SIGNAL_POLL_S)
    except ExternalShutdownException:
        pass
    finally:
        signals.ignore()                   # a second signal must not interrupt the clean-up
        if safety is not None:
            safety.stop()
        if executor is not None:
            executor.shutdown()
        if node is not None:
            stop = getattr(node, 'stop', None)
            if callable(stop):
                try:
                    stop()
                except Exception as exc:  # noqa: BLE001 - the clean-up goes on
                    rclpy.logging.get_logger(name).error(f'stop: {exc!r}')
            # an executor's wait generator left suspended by the signal can hold the node's
            # handles until it is collected, and destroy_node waits for them in C (a
            # suite run's plant_sim did not exit in 15 s after SIGINT)
            gc.collect()
            node.destroy_node()
        rclpy.try_shutdown(context=context)
        signals.restore()
    return 0
