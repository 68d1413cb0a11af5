# SPDX-License-Identifier: Apache-2.0
"""Test helpers for nodes that talk to ``funnel_controller``: plain pytest, no launch.

Installed with the package, so a bridge, a relay or a wrapper node can be tested the way
this package tests its own nodes: a private ``rclpy.Context``, the controller in-process
on a simulated clock that the test publishes, hand-built messages, outputs read back from
the topics::

    from exca_funnel_control.testing import ControllerHarness, private_context

    def test_my_bridge():
        with private_context() as context:
            h = ControllerHarness(context, {"joints": ["j1", "j2", "j3"]})
            try:
                h.tick(5)                      # feeds /joint_states, /cylinder_pressures
                assert h.last_status()[1] == "holding position"
            finally:
                h.close()

:class:`ControllerProbe` is the one door into the controller's internals a test may
need (its callbacks driven by hand, its core controller's learned state).
:class:`CommandRecorder` records the valve commands on a thread of its own (for tests
of threads and of processes). :class:`SimClockDriver` is the part that drives any node on
a simulated clock;
:func:`status_source` tells which node and task a /diagnostics status is from.
:class:`ProportionalDouble` stands in for the core controller (a ``controller_factory``
that returns it), so that a test sees the node's rules and not a control law's.
"""
from exca_funnel_control.testing.doubles import ProportionalDouble
from exca_funnel_control.testing.harness import (
    change_state,
    CommandRecorder,
    ControllerHarness,
    ControllerProbe,
    print_past_capture,
    private_context,
    SimClockDriver,
)


def status_source(name: str) -> tuple[str, str]:
    """Split a status name: :func:`exca_funnel_control.ros.reporter.status_source`.

    Imported when called: this package, like its harness, imports rclpy only when it is
    used.
    """
    from exca_funnel_control.ros.reporter import status_source as split
    return split(name)


__all__ = ['CommandRecorder', 'ControllerHarness', 'ControllerProbe', 'ProportionalDouble',
           'SimClockDriver', 'change_state', 'print_past_capture', 'private_context',
           'status_source']
