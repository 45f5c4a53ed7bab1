"""The loop's two hot messages read straight from their CDR bytes (no ROS imports).

``rclpy.serialization.deserialize_message`` builds a full Python message from the bytes: about
35 us for a ``FlapCommand`` on this 2-core VM (``rcl_take_serialized_message`` itself: 8 us;
rclpy's ``take_message`` into a message object: 29 us). On the lock-step loop that is on the
critical path of every step, twice (the plant reads the command, the controller the
measurement), so the loop nodes read the few fields they need with ``struct`` instead (1-2 us).

The publishing side packs them the same way (:func:`pack_measurement`, :func:`pack_flap_command`).

The layout is the ROS 2 default, XCDR1 (plain CDR) with a 4-byte encapsulation header;
alignment counts from the end of that header. Only little-endian CDR (``00 01``, what Fast
DDS writes on x86 and ARM) is read here; any other encapsulation, or bytes that do not fit the
layout, give None and the caller falls back to ``deserialize_message``.
``tests/test_ros_cdr.py`` checks every field against rclpy's own deserialization.

    std_msgs/Header header     int32 sec, uint32 nanosec, string frame_id (uint32 length with NUL, bytes)
    uint64 step                aligned to 8
    FlapCommand:               float64 flap_angle, string controller
    AeroelasticMeasurement:    float64 plunge, pitch, flap
"""
import struct

_CDR_LE = b"\x00\x01"
_HEADER = struct.Struct("<iII")          # stamp.sec, stamp.nanosec, frame_id length
_COMMAND_BODY = struct.Struct("<Qd")     # step, flap_angle
_MEASUREMENT_BODY = struct.Struct("<Qddd")  # step, plunge, pitch, flap


# Whole messages with an empty frame_id: encapsulation, stamp.sec, stamp.nanosec, frame_id ""
# (length 1, NUL, 3 padding bytes), then the body.
_MEASUREMENT = struct.Struct("<4siII4sQddd")
_COMMAND_HEAD = struct.Struct("<4siII4sQdI")


def pack_measurement(step, plunge, pitch, flap, stamp_sec, stamp_nanosec):
    """CDR bytes of a ``flutter_msgs/AeroelasticMeasurement`` with an empty frame_id (what the
    plant publishes; ``Publisher.publish(bytes)`` sends them as they are: about 4 us against
    13-18 us for a message object, whose conversion rclpy does in Python's thread)."""
    return _MEASUREMENT.pack(_CDR_LE + b"\x00\x00", stamp_sec, stamp_nanosec, 1, bytes(4), step, plunge, pitch, flap)


def pack_flap_command(step, flap_angle, stamp_sec, stamp_nanosec, controller):
    """CDR bytes of a ``flutter_msgs/FlapCommand`` with an empty frame_id; `controller` is the
    name as bytes (UTF-8, no NUL)."""
    return (_COMMAND_HEAD.pack(_CDR_LE + b"\x00\x00", stamp_sec, stamp_nanosec, 1, bytes(4), step, flap_angle,
                               len(controller) + 1) + controller + b"\x00")


def _body_offset(data):
    """(stamp.sec, stamp.nanosec, offset of ``step`` in `data`) or None."""
    if data[:2] != _CDR_LE or len(data) < 4 + _HEADER.size:
        return None
    sec, nanosec, frame_id_length = _HEADER.unpack_from(data, 4)
    position = _HEADER.size + frame_id_length          # relative to the end of the encapsulation
    position = (position + 7) & ~7                     # uint64 step: 8-byte alignment
    return sec, nanosec, 4 + position


def flap_command_fields(data):
    """``(step, flap_angle, stamp_sec, stamp_nanosec)`` of a serialized ``flutter_msgs/FlapCommand``,
    or None if `data` is not little-endian CDR of that layout."""
    head = _body_offset(data)
    if head is None or len(data) < head[2] + _COMMAND_BODY.size:
        return None
    step, flap_angle = _COMMAND_BODY.unpack_from(data, head[2])
    return step, flap_angle, head[0], head[1]


def measurement_fields(data):
    """``(step, plunge, pitch, flap, stamp_sec, stamp_nanosec)`` of a serialized
    ``flutter_msgs/AeroelasticMeasurement``, or None if `data` is not little-endian CDR of that layout."""
    head = _body_offset(data)
    if head is None or len(data) < head[2] + _MEASUREMENT_BODY.size:
        return None
    step, plunge, pitch, flap = _MEASUREMENT_BODY.unpack_from(data, head[2])
    return step, plunge, pitch, flap, head[0], head[1]
