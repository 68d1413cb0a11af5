# SPDX-License-Identifier: Apache-2.0
"""Adaptive funnel controller for a hydraulic excavator: pure core and ROS 2 node."""
