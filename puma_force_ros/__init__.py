"""Force/position control of a simulated PUMA 560 on an unknown elastic surface (ROS 2)."""

__version__ = '0.1.0'
