"""The launcher of ``python -m puma_force_ros.bringup``, by job.

- `puma_force_ros.launch.plan`: overrides and configuration into a frozen `RunPlan`;
- `puma_force_ros.launch.supervisor`: child processes, prefixed logs, clean stopping
  (ROS-free);
- `puma_force_ros.launch.monitor`: the rclpy `RunMonitor` (progress, metrics, diagnostics);
- `puma_force_ros.launch.summary`: the printed report and ``--summary-json``;
- `puma_force_ros.launch.run`: the `Launcher` that composes them.

Importing this package imports nothing of it (nor rclpy).
"""
