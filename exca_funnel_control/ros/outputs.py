# SPDX-License-Identifier: Apache-2.0
"""The controller's outputs: /valve_voltages, and the plot topics under ``~/``.

The valve commands go out through the bridge mapping (``valve_sign * valve_scale``) on a
publisher that exists only while the node is active. The plot topics are the reference,
the controller's internals and its step time.

Each signal topic is a sensor_msgs/JointState whose fields follow the backstepping steps:
position = step 1 (angle), velocity = step 2 (speed), effort = step 3 (cylinder force,
N); a signal the running controller does not give stays empty (docs/ros_interface.md).
"""
from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
from numpy.typing import NDArray
from rclpy.duration import Duration
from rclpy.lifecycle import LifecycleNode
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64, Float64MultiArray

from exca_funnel_control.model.types import Reference
from exca_funnel_control.ros.common import (
    float_array_msg,
    joint_state_msg,
    QUIET_PUBLISHER,
    RELIABLE_QOS,
    VALVE_LABELS,
)

FloatArray = NDArray[np.float64]

#: Plot topics (``~/<name>``, sensor_msgs/JointState): the ControlOutput signal (and its
#: factor to SI) in the position, velocity and effort field.
SIGNAL_TOPICS: dict[str, tuple[tuple[str, float] | None, ...]] = {
    'tracking_error': (('e1', 1.0), ('e2', 1.0), ('e3', 1e3)),
    'funnel_bounds': (('F1', 1.0), ('F2', 1.0), ('F3', 1e3)),
    'transformed_errors': (('z1', 1.0), ('z2', 1.0), ('z3', 1.0)),
    'virtual_controls': (None, ('alpha1', 1.0), ('alpha2', 1e3)),
    'nn_estimates': (None, ('nn2', 1.0), ('nn3', 1e3)),
    'estimated_state': (('q_est', 1.0), ('qd_est', 1.0), ('force_kN', 1e3)),
}


class ValveCommands:
    """/valve_voltages: its publisher while active, the bridge mapping, the last command.

    Not thread-safe: the node calls it under its command lock (the fault latch).

    Attributes
    ----------
    factor
        ``valve_sign * valve_scale`` per valve, or None when all are 1 (configure sets it).
    u
        The last command (V, the contract's sense), for the statuses.
    """

    def __init__(self, node: LifecycleNode) -> None:
        self._node = node
        self._publisher: Any = None
        self.factor: list[float] | None = None
        self.u: FloatArray | list[float] = np.zeros(3)

    def open(self) -> str:
        """Create the publisher (activate); return its topic's full name."""
        self._publisher = self._node.create_publisher(Float64MultiArray, 'valve_voltages',
                                                      RELIABLE_QOS)
        return self._publisher.topic_name

    def publish(self, u: FloatArray | list[float]) -> None:
        """Publish ``u`` (V, the contract's sense) through the mapping; nothing while closed."""
        publisher = self._publisher
        if publisher is None:
            return
        self.u = u
        factor = self.factor
        wire = u if factor is None else [f * float(v) for f, v in zip(factor, u)]
        publisher.publish(float_array_msg(wire, VALVE_LABELS))

    def close(self) -> Any:
        """Publish 0 V once and detach the publisher; return it (None if closed already).

        The caller hands it to :meth:`destroy` outside its lock (the wait for the
        acknowledgements must not hold an e-stop).
        """
        publisher, self._publisher = self._publisher, None
        if publisher is not None:
            self.u = np.zeros(3)
            publisher.publish(float_array_msg(np.zeros(3), VALVE_LABELS))
        return publisher

    def destroy(self, publisher: Any, ack_timeout_s: float) -> None:
        """Wait up to ``ack_timeout_s`` (s) for the subscribers to acknowledge, then destroy."""
        publisher.wait_for_all_acked(Duration(nanoseconds=int(ack_timeout_s * 1e9)))
        self._node.destroy_publisher(publisher)


class PlotPublishers:
    """``~/reference``, the :data:`SIGNAL_TOPICS` and ``~/step_compute_time``.

    As lifecycle publishers of ``node`` (they publish only while it is active).
    """

    def __init__(self, node: LifecycleNode) -> None:
        self._node = node

        def create(kind: Any, name: str) -> Any:
            return node.create_lifecycle_publisher(kind, f'~/{name}', RELIABLE_QOS,
                                                   event_callbacks=QUIET_PUBLISHER)
        self._reference = create(JointState, 'reference')
        self._signals = {name: create(JointState, name) for name in SIGNAL_TOPICS}
        self._compute = create(Float64, 'step_compute_time')

    def publish(self, t: float, reference: Reference, signals: Mapping[str, FloatArray],
                compute_s: float) -> None:
        """One control step's outputs at ``t`` (s); ``compute_s`` its step time (s)."""
        self._reference.publish(joint_state_msg(t, reference.q, reference.qd))
        self._compute.publish(Float64(data=compute_s))
        for name, publisher in self._signals.items():
            fields = [None if spec is None or spec[0] not in signals
                      else np.asarray(signals[spec[0]], dtype=float) * spec[1]
                      for spec in SIGNAL_TOPICS[name]]
            publisher.publish(joint_state_msg(t, *(f if f is not None else () for f in fields)))

    def destroy(self) -> None:
        for pub in [self._reference, self._compute, *self._signals.values()]:
            self._node.destroy_lifecycle_publisher(pub)
