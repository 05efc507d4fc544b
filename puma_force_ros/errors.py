"""Exceptions raised by puma_force_ros.

Every exception derives from `PumaForceError` and from the built-in exception that fits, so
callers can catch either. Messages are sentences that name the offending values.
"""


class PumaForceError(Exception):
    """Base class of every error raised by puma_force_ros."""


class LogFileError(PumaForceError, ValueError):
    """A log file (MCAP file or rosbag2 directory) is missing, empty, corrupt or not a log."""


class MessageDefinitionError(PumaForceError, LookupError):
    """A ROS message type's definition or type hash cannot be found or is malformed."""
