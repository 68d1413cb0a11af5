"""Simulated hydraulic excavator plant: model, sensors, scenarios and ROS 2 node."""
