# SPDX-License-Identifier: Apache-2.0
"""The operator's path into ``funnel_controller``: /emergency_stop and ``~/reset``.

Both run on the node's safety callback group, which ``run_node`` spins in a thread of its
own, so an e-stop acts while the main thread is busy. The e-stop publishes 0 V itself and
latches under the command lock; either of its values feeds the heartbeat
(``estop_heartbeat_timeout``). ``~/reset`` only asks the Supervisor: the next tick re-arms
(the control state has one writer, the main thread).
"""
from __future__ import annotations

from collections.abc import Callable
import threading

from rclpy.lifecycle import LifecycleNode
from std_msgs.msg import Bool
from std_srvs.srv import Trigger

from exca_funnel_control.ros.guards import callback
from exca_funnel_control.ros.inputs import ControllerInputs
from exca_funnel_control.ros.loop_driver import LoopDriver
from exca_funnel_control.ros.reporter import format_vector
from exca_funnel_control.safety.supervisor import Supervisor


class OperatorPath:
    """The e-stop's and ``~/reset``'s callbacks (the safety thread's).

    Parameters
    ----------
    node
        The node: its logger.
    now
        The node clock's time (s).
    lifecycle_state
        The node's lifecycle state's label.
    lock
        The node's command lock (the fault latch's order).
    """

    def __init__(self, node: LifecycleNode, *, now: Callable[[], float],
                 lifecycle_state: Callable[[], str], sup: Supervisor, inputs: ControllerInputs,
                 driver: LoopDriver, lock: threading.RLock) -> None:
        self._node = node
        self._now = now
        self._lifecycle_state = lifecycle_state
        self._sup = sup
        self._in = inputs
        self._driver = driver
        self._command_lock = lock

    def internal_error(self, what: str, exc: Exception) -> None:
        """Fail safe on an exception in ``what`` (the loop's fail-safe)."""
        self._driver.internal_error(what, exc)

    @callback('/emergency_stop')
    def on_emergency_stop(self, msg: Bool) -> None:
        """Take an /emergency_stop message on the safety thread.

        True publishes 0 V itself and latches, whatever the main thread is doing; either value
        feeds the heartbeat (estop_heartbeat_timeout).
        """
        self._in.estop_rx_s = self._now()
        pressed = bool(msg.data)
        with self._command_lock:
            outcome = self._sup.emergency_stop(pressed)
            if outcome.publish_zero:
                self._driver.zero_now()
            if outcome.latched:
                self._driver.fault_latched(self._sup.fault or '')

    def on_reset(self, request: Trigger.Request, response: Trigger.Response
                 ) -> Trigger.Response:
        """Answer ``~/reset``: accepted (the next tick re-arms) or refused with the reason."""
        try:
            t = self._now()
            problem = self._in.problem(t)
            # the safety thread only asks: the next tick re-arms (one writer of the
            # control state), unless an e-stop comes first
            with self._command_lock:
                refusal = self._sup.request_reset(
                    self._lifecycle_state(), problem,
                    self._in.reset_wait() if problem is None else None)
            response.success = refusal is None
            if refusal is not None:
                response.message = refusal
            else:
                response.message = (f'reset: holding {format_vector(self._in.q)} rad from the '
                                    'next control tick')
        except Exception as exc:  # noqa: BLE001 - a service callback must not raise
            self.internal_error('~/reset', exc)
            response.success = False
            response.message = f'internal error: {exc}'
        if response.success:
            self._node.get_logger().info(f'~/reset: {response.message}')
        else:
            self._node.get_logger().warn(f'~/reset refused: {response.message}')
        return response
