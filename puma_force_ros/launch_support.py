"""Process management for the launcher: moved to `puma_force_ros.launch.supervisor`."""

from puma_force_ros.launch.supervisor import Child, LogSink, describe_status, stop_children

__all__ = ['Child', 'LogSink', 'describe_status', 'stop_children']
