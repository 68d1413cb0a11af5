# SPDX-License-Identifier: Apache-2.0
"""The ROS 2 layer of the controller: messages, QoS, parameters, diagnostics, the node.

The only layer of ``exca_funnel_control`` that imports rclpy (besides
:mod:`..evaluation` and :mod:`..testing`).
"""
