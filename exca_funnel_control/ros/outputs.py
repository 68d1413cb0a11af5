# SPDX-License-Identifier: Apache-2.0
"""The controller's plot topics under ``~/``: the reference, its internals, its step time.

Each signal topic is a sensor_msgs/JointState whose fields follow the backstepping steps:
position = step 1 (angle), velocity = step 2 (speed), effort = step 3 (cylinder force,
N); a signal the running controller does not give stays empty (docs/ros_interface.md).
"""
from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
from numpy.typing import NDArray
from rclpy.lifecycle import LifecycleNode
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64

from exca_funnel_control.model.types import Reference
from exca_funnel_control.ros.common import joint_state_msg, QUIET_PUBLISHER, RELIABLE_QOS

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


class PlotPublishers:
    """``~/reference``, the :data:`SIGNAL_TOPICS` and ``~/step_compute_time``, as lifecycle
    publishers of ``node`` (they publish only while it is active).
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
