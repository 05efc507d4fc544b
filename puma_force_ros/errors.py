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


class ConfigurationError(PumaForceError, ValueError):
    """A parameter, parameter file or scenario is invalid; the message names it and the fix."""


class ScenarioNotFoundError(ConfigurationError, LookupError):
    """A scenario name or file does not exist."""


class UnstableGainsError(ConfigurationError):
    """The controller gains violate the Routh stability condition for the stated stiffness."""


class MessageRejectedError(PumaForceError, ValueError):
    """An input message failed validation; ``reason`` names the rejection counter it feeds."""

    def __init__(self, reason: str, message: str) -> None:
        super().__init__(message)
        self.reason = reason


class PlantDivergedError(PumaForceError, ArithmeticError):
    """The plant's integration left the finite numbers; the step was not applied."""


class UnreachablePoseError(PumaForceError, ValueError):
    """A Cartesian target lies outside the arm's workspace (or is not finite)."""


class SingularPoseError(PumaForceError, ValueError):
    """A joint configuration is (too close to) a kinematic singularity for the request."""
