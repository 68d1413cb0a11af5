# SPDX-License-Identifier: Apache-2.0
"""The unit tests are what their folder says: no rclpy, no node, no process of ROS.

test/unit runs without ROS 2 (the core's users may have none): a unit test file imports
nothing of rclpy, the ROS messages, the nodes or the testing harness, and takes no
``ros_context``. (Subprocesses that run the core with rclpy blocked are allowed: they
prove exactly that.)
"""

from __future__ import annotations

import ast
from pathlib import Path

UNIT = Path(__file__).resolve().parent
ROS_MODULES = ('rclpy', 'rosidl', 'sensor_msgs', 'std_msgs', 'trajectory_msgs',
               'diagnostic_msgs', 'rosgraph_msgs', 'builtin_interfaces', 'lifecycle_msgs',
               'exca_funnel_control.ros', 'exca_funnel_control.testing',
               'exca_plant_sim.plant_node')


def ros_imports(path: Path) -> list[str]:
    found = []
    for node in ast.walk(ast.parse(path.read_text(encoding='utf-8'))):
        names = ([a.name for a in node.names] if isinstance(node, ast.Import)
                 else [node.module or ''] if isinstance(node, ast.ImportFrom) and not node.level
                 else [])
        if isinstance(node, ast.ImportFrom) and node.module in ('exca_funnel_control',
                                                                'exca_plant_sim'):
            names = [f'{node.module}.{a.name}' for a in node.names]
        found += [n for n in names if any(n == m or n.startswith(m + '.') for m in ROS_MODULES)]
        if isinstance(node, ast.arg) and node.arg == 'ros_context':
            found.append('the ros_context fixture')
    return found


def test_unit_tests_use_no_ros() -> None:
    bad = {p.name: ros_imports(p) for p in sorted(UNIT.glob('test_*.py')) if ros_imports(p)}
    assert not bad, bad


def test_the_rule_sees_an_import_of_rclpy(tmp_path: Path) -> None:
    probe = tmp_path / 'test_probe.py'
    probe.write_text('import numpy\n\ndef test_x(ros_context):\n'
                     '    from rclpy.node import Node\n'
                     '    from exca_plant_sim.plant_node import DEFAULT_Q0\n')
    assert sorted(ros_imports(probe)) == ['exca_plant_sim.plant_node', 'rclpy.node',
                                          'the ros_context fixture']
