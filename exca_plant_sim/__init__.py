# SPDX-License-Identifier: Apache-2.0
"""Simulated hydraulic excavator plant: model, sensors, scenarios and ROS 2 node."""
