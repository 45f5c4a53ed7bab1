"""The struct fast path of flutter_sim.bag.cdr against mcap_ros2's decoder, field by field."""
import random
import struct

import pytest
from mcap.records import Schema
from mcap_ros2._dynamic import serialize_dynamic
from mcap_ros2.decoder import DecoderFactory

from flutter_sim.bag.cdr import compile_decoder_extractor, compile_fast_extractor, message_leaves
from test_bag_writers import SEPARATOR, TYPES, schema_text

# A schema exercising every primitive, bounded/fixed/dynamic arrays, strings and nesting.
KITCHEN_SINK = "test_msgs/msg/Sink"
KITCHEN_SINK_TEXT = f"""# comment line
int32 CONSTANT=7
bool flag
byte raw
char letter
int8 i8
uint8 u8
int16 i16
uint16 u16
int32 i32
uint32 u32
int64 i64
uint64 u64
float32 f32
float64 f64
string name
string<=10 short_name
float64[] values
int16[3] triple
uint8[<=4] few
string[] words
test_msgs/Inner inner
float32 after 1.5
{SEPARATOR}
MSG: test_msgs/Inner
std_msgs/Header header
uint8 odd
float64 x
{SEPARATOR}
MSG: std_msgs/Header
builtin_interfaces/Time stamp
string frame_id
{SEPARATOR}
MSG: builtin_interfaces/Time
int32 sec
uint32 nanosec
"""


def _random_sink(rng):
    return {
        "flag": rng.random() < 0.5, "raw": rng.randrange(256), "letter": rng.randrange(-128, 128),
        "i8": rng.randrange(-128, 128), "u8": rng.randrange(256), "i16": rng.randrange(-2**15, 2**15),
        "u16": rng.randrange(2**16), "i32": rng.randrange(-2**31, 2**31), "u32": rng.randrange(2**32),
        "i64": rng.randrange(-2**63, 2**63), "u64": rng.randrange(2**64), "f32": 0.5 * rng.randrange(-100, 100),
        "f64": rng.uniform(-1e3, 1e3), "name": "n" * rng.randrange(0, 9), "short_name": "ab"[: rng.randrange(3)],
        "values": [rng.uniform(-1, 1) for _ in range(rng.randrange(0, 5))],
        "triple": [rng.randrange(-5, 5) for _ in range(3)], "few": [rng.randrange(256) for _ in range(rng.randrange(5))],
        "words": ["w" * rng.randrange(4) for _ in range(rng.randrange(3))],
        "inner": {"header": {"stamp": {"sec": rng.randrange(2**31), "nanosec": rng.randrange(10**9)},
                             "frame_id": "f" * rng.randrange(0, 7)},
                  "odd": rng.randrange(256), "x": rng.uniform(-1, 1)},
        "after": 1.5,
    }


def _loop_message(type_name, rng):
    stamp = {"sec": rng.randrange(2**31), "nanosec": rng.randrange(10**9)}
    header = {"stamp": stamp, "frame_id": "s" * rng.randrange(0, 11)}
    if type_name.endswith("AeroelasticMeasurement"):
        return {"header": header, "step": rng.randrange(2**40), "plunge": rng.uniform(-1, 1),
                "pitch": rng.uniform(-1, 1), "flap": rng.uniform(-1, 1)}
    if type_name.endswith("FlapCommand"):
        return {"header": header, "step": rng.randrange(2**40), "flap_angle": rng.uniform(-1, 1),
                "controller": "c" * rng.randrange(0, 6)}
    if type_name.endswith("AeroelasticState"):
        return {"header": header, "step": rng.randrange(2**40),
                "structural_state": [rng.uniform(-1, 1) for _ in range(6)],
                "aero_state": [rng.uniform(-1, 1) for _ in range(rng.randrange(0, 9))],
                "cl": rng.uniform(-1, 1), "cm": rng.uniform(-1, 1), "c_beta": rng.uniform(-1, 1),
                "reduced_velocity": rng.uniform(0, 1)}
    if type_name.endswith("ScenarioEvent"):
        return {"header": header, "kind": "k" * rng.randrange(1, 12), "detail": "d" * rng.randrange(0, 5)}
    return {"clock": stamp}


CASES = [(name, schema_text(name)) for name in sorted(set(TYPES.values()))] + [(KITCHEN_SINK, KITCHEN_SINK_TEXT)]


@pytest.mark.parametrize("type_name, text", CASES, ids=[c[0].split("/")[-1] for c in CASES])
def test_fast_path_equals_mcap_ros2_decoder(type_name, text):
    rng = random.Random(7)
    leaves = [leaf.path for leaf in message_leaves(type_name, text)]
    schema = Schema(id=1, name=type_name, encoding="ros2msg", data=text.encode())
    fast = compile_fast_extractor(type_name, text, leaves)
    reference = compile_decoder_extractor(schema, leaves, DecoderFactory())
    assert fast is not None
    encode = serialize_dynamic(type_name, text)[type_name]
    for _ in range(200):
        message = _random_sink(rng) if type_name == KITCHEN_SINK else _loop_message(type_name, rng)
        data = encode(message)
        assert fast(data) == reference(data)


def test_subset_of_fields_in_any_order():
    type_name = TYPES["/flutter/state"]
    text = schema_text(type_name)
    encode = serialize_dynamic(type_name, text)[type_name]
    data = encode({"header": {"stamp": {"sec": 3, "nanosec": 4}, "frame_id": "abc"}, "step": 11,
                   "structural_state": [1.0, 2.0, 3.0, 4.0, 5.0, 6.0], "aero_state": [9.0],
                   "cl": 0.25, "cm": -0.5, "c_beta": 0.125, "reduced_velocity": 0.75})
    extract = compile_fast_extractor(type_name, text, ["reduced_velocity", "step", "structural_state", "header.stamp.sec"])
    assert extract(data) == (0.75, 11, (1.0, 2.0, 3.0, 4.0, 5.0, 6.0), 3)


def test_leaves_follow_the_schema():
    leaves = message_leaves(TYPES["/flutter/measurement"], schema_text(TYPES["/flutter/measurement"]))
    assert [(leaf.path, leaf.type_name) for leaf in leaves] == [
        ("header.stamp.sec", "int32"), ("header.stamp.nanosec", "uint32"), ("header.frame_id", "string"),
        ("step", "uint64"), ("plunge", "float64"), ("pitch", "float64"), ("flap", "float64")]


def test_arrays_of_messages_fall_back_to_the_decoder():
    type_name = "test_msgs/msg/Path"
    text = f"test_msgs/Point[] points\nuint32 n\n{SEPARATOR}\nMSG: test_msgs/Point\nfloat64 x\nfloat64 y\n"
    assert compile_fast_extractor(type_name, text, ["n"]) is None
    schema = Schema(id=2, name=type_name, encoding="ros2msg", data=text.encode())
    data = serialize_dynamic(type_name, text)[type_name]({"points": [{"x": 1.0, "y": 2.0}], "n": 5})
    assert compile_decoder_extractor(schema, ["n"], DecoderFactory())(data) == (5,)


def test_unknown_field_is_rejected():
    with pytest.raises(KeyError):
        compile_fast_extractor(TYPES["/clock"], schema_text(TYPES["/clock"]), ["clock.seconds"])


def test_big_endian_payload_goes_to_the_other_decoder():
    type_name = TYPES["/clock"]
    text = schema_text(type_name)
    schema = Schema(id=3, name=type_name, encoding="ros2msg", data=text.encode())
    decoder = compile_decoder_extractor(schema, ["clock.sec", "clock.nanosec"], DecoderFactory())
    extract = compile_fast_extractor(type_name, text, ["clock.sec", "clock.nanosec"], other_encoding=decoder)
    big_endian = b"\x00\x00\x00\x00" + struct.pack(">iI", 12, 345)  # encapsulation CDR_BE
    little_endian = b"\x00\x01\x00\x00" + struct.pack("<iI", 12, 345)
    assert extract(big_endian) == extract(little_endian) == (12, 345)
    with pytest.raises(ValueError):
        compile_fast_extractor(type_name, text, ["clock.sec"])(big_endian)
