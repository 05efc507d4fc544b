"""Force/position control of a simulated PUMA 560 in contact with an unknown elastic environment."""

__version__ = '0.1.0'
