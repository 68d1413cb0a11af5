# SPDX-License-Identifier: Apache-2.0
"""The pure core imports without ROS: every module but the nodes and the ``ros_`` ones.

style.md: the maths lives in modules that import numpy and Pinocchio only, and a test
imports every core module with ``rclpy`` made unimportable. The modules are found by
walking both packages, so a new module is checked without being listed here.
"""
from __future__ import annotations

import pkgutil
import subprocess
import sys

import exca_funnel_control
import exca_plant_sim

#: the modules that may import rclpy: the two nodes and the ROS helpers (message
#: conventions, parameter declaration, the diagnostics reporter, the process runner, the
#: controller node's parameters, inputs, trajectory, diagnostics, plot topics, callback
#: guards, loop driver and operator path), demo, bench and the deadband tool's node
ROS_MODULES = {'exca_funnel_control.ros.controller_node', 'exca_funnel_control.ros.common',
               *(f'exca_funnel_control.ros.{m}' for m in (
                   'declare', 'reporter', 'process',
                   'parameters', 'inputs', 'joint_trajectory', 'diagnostics', 'outputs',
                   'guards', 'loop_driver', 'operator')),
               'exca_funnel_control.evaluation.demo', 'exca_funnel_control.evaluation.bench',
               'exca_funnel_control.evaluation.identify', 'exca_plant_sim.plant_node'}


def _modules() -> list[str]:
    names = []
    for pkg in (exca_funnel_control, exca_plant_sim):
        names.append(pkg.__name__)
        names += [m.name for m in pkgutil.walk_packages(pkg.__path__, pkg.__name__ + '.')]
    return sorted(names)


def test_the_ros_modules_are_the_ones_named_so() -> None:
    found = set(_modules())
    assert ROS_MODULES <= found
    for name in found - ROS_MODULES:
        short = name.rsplit('.', 1)[-1]
        assert not (short.startswith('ros_') or short.endswith('_node')), name


def test_every_core_module_imports_with_rclpy_unimportable() -> None:
    core = [m for m in _modules() if m not in ROS_MODULES]
    assert len(core) >= 25, core
    code = ("import importlib, sys\n"
            "sys.modules['rclpy'] = None\n"
            f"for name in {core!r}:\n"
            "    importlib.import_module(name)\n"
            "bad = sorted(m for m in sys.modules if m.startswith(('rclpy', 'rcl_', 'std_msgs',"
            " 'sensor_msgs')) and sys.modules[m] is not None)\n"
            "assert not bad, bad\n")
    proc = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode == 0, proc.stderr
