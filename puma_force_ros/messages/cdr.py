"""Reading a message's fields straight from its CDR bytes, where building the message object
would cost more than the work done with it (the force/torque sensor's pass-through).

CDR (the DDS wire format): a 4-byte encapsulation header (its second byte odd: little
endian), then the fields in order, each aligned to its own size counted from the end of the
header; a string is a uint32 length (the terminating NUL included), its bytes and the NUL.
"""

from __future__ import annotations

import struct

__all__ = ['wrench_stamped_fields']

_TIME = {True: struct.Struct('<iII'), False: struct.Struct('>iII')}
_DOUBLES6 = {True: struct.Struct('<6d'), False: struct.Struct('>6d')}


def wrench_stamped_fields(
        data: bytes) -> tuple[int, int, str, tuple[float, ...], tuple[float, ...]] | None:
    """(stamp sec, stamp nanosec, frame_id, force (3), torque (3)) of a serialized
    geometry_msgs/WrenchStamped, or None when the bytes are not one (too short, a length that
    overruns them, a frame id that is not UTF-8).

    Nothing is validated beyond the layout: the caller checks the values as it checks a
    deserialized message's.
    """
    if len(data) < 16:
        return None
    little = bool(data[1] & 1)
    sec, nanosec, length = _TIME[little].unpack_from(data, 4)
    start = 16
    end = start + length
    if length < 1 or end > len(data):
        return None
    try:
        frame_id = data[start:end - 1].decode('utf-8')
    except UnicodeDecodeError:
        return None
    offset = end + (-(end - 4) % 8)  # the doubles are 8-aligned after the header
    if offset + 48 > len(data):
        return None
    values = _DOUBLES6[little].unpack_from(data, offset)
    return sec, nanosec, frame_id, values[:3], values[3:]
