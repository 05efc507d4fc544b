"""Log input and output: rosbag2-compatible MCAP writing and reading.

Importing this package does not import rclpy; `qos_yaml` imports it only when handed an
rclpy ``QoSProfile``.
"""

from puma_force_ros.io.mcap_log import McapLogReader, McapLogWriter, RawMessage
from puma_force_ros.io.msgdefs import message_definition, type_hash
from puma_force_ros.io.qos import qos_yaml

__all__ = [
    'McapLogReader',
    'McapLogWriter',
    'RawMessage',
    'message_definition',
    'qos_yaml',
    'type_hash',
]
