"""Message <-> numpy conversions and input guards for the nodes: a re-export.

The message layer lives in `puma_force_ros.messages` (``common``: constants, stamps and
guards; ``decode``: the validated decoders; ``encode``: the builders); this module keeps the
names the node files import.
"""

from __future__ import annotations

from puma_force_ros.errors import MessageRejectedError
from puma_force_ros.messages.common import (
    BASE_FRAME,
    COMMAND_LABEL,
    CONTROLLER_SIGNALS,
    JOINT_NAMES,
    MAX_ABS,
    REFERENCE_JOINT,
    REJECTION_REASONS,
    TOPICS,
    RejectionCounter,
    StampGuard,
    message_class,
    tick_index,
    tick_ns,
)
from puma_force_ros.messages.decode import (
    clock_ns,
    command_array,
    command_tick_of,
    finite_vector3,
    joint_state_arrays,
    reference_arrays,
    reference_sample,
    stamp_ns,
    stamp_to_ns,
    vector3_array,
    wrench_force,
)
from puma_force_ros.messages.encode import (
    clock_msg,
    command_msg,
    controller_signal_msgs,
    diagnostic_array_msg,
    joint_state_msg,
    ns_to_stamp,
    reference_msgs,
    vector3_msg,
    wrench_msg,
)

__all__ = [
    'BASE_FRAME',
    'COMMAND_LABEL',
    'CONTROLLER_SIGNALS',
    'MAX_ABS',
    'JOINT_NAMES',
    'REFERENCE_JOINT',
    'REJECTION_REASONS',
    'TOPICS',
    'MessageRejectedError',
    'RejectionCounter',
    'StampGuard',
    'clock_msg',
    'clock_ns',
    'command_array',
    'command_msg',
    'command_tick_of',
    'controller_signal_msgs',
    'diagnostic_array_msg',
    'finite_vector3',
    'joint_state_arrays',
    'joint_state_msg',
    'message_class',
    'ns_to_stamp',
    'reference_arrays',
    'reference_msgs',
    'reference_sample',
    'stamp_ns',
    'stamp_to_ns',
    'tick_index',
    'tick_ns',
    'vector3_array',
    'vector3_msg',
    'wrench_force',
    'wrench_msg',
]
