"""Writers of test bags with known contents, and checks that what they write is valid MCAP.

Two writers that share no code with flutter_sim.bag:

- :func:`write_rosbag2_like`: a rosbag2-layout directory (metadata.yaml + one .mcap) written
  with plain ``mcap.writer.Writer``, profile ros2, ros2msg schemas with dependency text,
  channel metadata ``offered_qos_profiles``, zstd chunks. Payloads are packed here by hand
  with ``struct`` following the CDR rules (an encoder independent of mcap_ros2).
- :func:`write_mcap_ros2`: a single .mcap file written by ``mcap_ros2.writer.Writer`` (no QoS
  metadata, no metadata.yaml): "another ROS 2 MCAP writer".

Both write a :class:`LoopHistory` whose values the tests know in closed form.
"""
import io
import os
import struct
from dataclasses import dataclass, field
from typing import Dict, List, Optional

import numpy as np
import yaml
from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
MSG_DIR = os.path.join(ROOT, "src", "flutter_msgs", "msg")
SEPARATOR = "=" * 80
# Definitions of the ROS 2 standard dependencies (comments dropped).
STANDARD_DEFINITIONS = {
    "std_msgs/Header": "builtin_interfaces/Time stamp\nstring frame_id\n",
    "builtin_interfaces/Time": "int32 sec\nuint32 nanosec\n",
}
CLOCK_DEFINITION = "builtin_interfaces/Time clock\n"
TYPES = {
    "/flutter/measurement": "flutter_msgs/msg/AeroelasticMeasurement",
    "/flutter/flap_command": "flutter_msgs/msg/FlapCommand",
    "/flutter/state": "flutter_msgs/msg/AeroelasticState",
    "/flutter/events": "flutter_msgs/msg/ScenarioEvent",
    "/clock": "rosgraph_msgs/msg/Clock",
}
QOS_YAML = yaml.safe_dump([{"history": 1, "depth": 100, "reliability": 1, "durability": 2,
                            "deadline": {"sec": 9223372036, "nsec": 854775807},
                            "lifespan": {"sec": 9223372036, "nsec": 854775807},
                            "liveliness": 1,
                            "liveliness_lease_duration": {"sec": 9223372036, "nsec": 854775807},
                            "avoid_ros_namespace_conventions": False}])
ENCAPSULATION_LE = b"\x00\x01\x00\x00"


def schema_text(type_name: str) -> str:
    """ros2msg schema text of a loop type: its .msg text, then its dependencies."""
    if type_name == "rosgraph_msgs/msg/Clock":
        main = CLOCK_DEFINITION
        deps = ["builtin_interfaces/Time"]
    else:
        with open(os.path.join(MSG_DIR, type_name.split("/")[-1] + ".msg")) as handle:
            main = handle.read()
        deps = ["std_msgs/Header", "builtin_interfaces/Time"]
    parts = [main]
    for dep in deps:
        parts.append(f"{SEPARATOR}\nMSG: {dep}\n{STANDARD_DEFINITIONS[dep]}")
    return "\n".join(parts)


@dataclass
class LoopHistory:
    """Known contents of a loop bag, one entry per plant step.

    ``steps`` are the measurement step counters written (gaps = dropped measurements);
    ``command_steps`` those answered by a command; ``latency_ns[k]`` is command logTime minus
    the measurement publishTime for ``command_steps[k]``.
    """

    dt_s: float
    steps: np.ndarray
    plunge: np.ndarray
    pitch: np.ndarray
    flap: np.ndarray
    command_steps: np.ndarray
    flap_command: np.ndarray
    latency_ns: np.ndarray
    events: List[tuple] = field(default_factory=list)  # (step, kind, detail)
    scenario: Dict[str, str] = field(default_factory=dict)
    start_ns: int = 1_700_000_000_000_000_000
    frame_id: str = "section"
    controller: str = "lqg"
    with_state: bool = True

    def measurement_publish_ns(self, step: int) -> int:
        return self.start_ns + int(round(step * self.dt_s * 1e9))


def _time(ns: int) -> bytes:
    return struct.pack("<iI", ns // 1_000_000_000, ns % 1_000_000_000)


class _Cdr:
    """Little-endian CDR packer (XCDR1 alignment relative to the payload start)."""

    def __init__(self):
        self.body = bytearray()

    def align(self, size: int):
        self.body += b"\x00" * (-len(self.body) % size)

    def put(self, code: str, value):
        size = struct.calcsize(code)
        self.align(size)
        self.body += struct.pack("<" + code, value)

    def string(self, text: str):
        raw = text.encode() + b"\x00"
        self.put("I", len(raw))
        self.body += raw

    def doubles(self, values):
        self.put("I", len(values))
        if len(values):
            self.align(8)
        self.body += struct.pack(f"<{len(values)}d", *values)

    def header(self, stamp_ns: int, frame_id: str):
        self.put("i", stamp_ns // 1_000_000_000)
        self.put("I", stamp_ns % 1_000_000_000)
        self.string(frame_id)

    def bytes(self) -> bytes:
        return ENCAPSULATION_LE + bytes(self.body)


def cdr_measurement(stamp_ns, frame_id, step, plunge, pitch, flap) -> bytes:
    cdr = _Cdr()
    cdr.header(stamp_ns, frame_id)
    cdr.put("Q", step)
    for value in (plunge, pitch, flap):
        cdr.put("d", value)
    return cdr.bytes()


def cdr_command(stamp_ns, frame_id, step, flap_angle, controller) -> bytes:
    cdr = _Cdr()
    cdr.header(stamp_ns, frame_id)
    cdr.put("Q", step)
    cdr.put("d", flap_angle)
    cdr.string(controller)
    return cdr.bytes()


def cdr_state(stamp_ns, frame_id, step, structural_state, aero_state, cl, cm, c_beta, v_star) -> bytes:
    cdr = _Cdr()
    cdr.header(stamp_ns, frame_id)
    cdr.put("Q", step)
    cdr.doubles(structural_state)
    cdr.doubles(aero_state)
    for value in (cl, cm, c_beta, v_star):
        cdr.put("d", value)
    return cdr.bytes()


def cdr_event(stamp_ns, frame_id, kind, detail) -> bytes:
    cdr = _Cdr()
    cdr.header(stamp_ns, frame_id)
    cdr.string(kind)
    cdr.string(detail)
    return cdr.bytes()


def cdr_clock(stamp_ns) -> bytes:
    return ENCAPSULATION_LE + _time(stamp_ns)


def _loop_records(history: LoopHistory):
    """(topic, payload, log_time_ns, publish_time_ns, plain message dict) in time order."""
    command_of = {int(s): k for k, s in enumerate(history.command_steps)}
    events_at: Dict[int, list] = {}
    for step, kind, detail in history.events:
        events_at.setdefault(int(step), []).append((kind, detail))
    for index, step in enumerate(history.steps):
        step = int(step)
        stamp = history.measurement_publish_ns(step)
        h, a, b = float(history.plunge[index]), float(history.pitch[index]), float(history.flap[index])
        yield ("/clock", cdr_clock(stamp), stamp, stamp, {"clock": _stamp_dict(stamp)})
        for kind, detail in events_at.get(step, ()):
            yield ("/flutter/events", cdr_event(stamp, history.frame_id, kind, detail), stamp + 1000, stamp,
                   {"header": _header_dict(stamp, history.frame_id), "kind": kind, "detail": detail})
        yield ("/flutter/measurement", cdr_measurement(stamp, history.frame_id, step, h, a, b), stamp + 2000, stamp,
               {"header": _header_dict(stamp, history.frame_id), "step": step, "plunge": h, "pitch": a, "flap": b})
        if history.with_state:
            structural = [h, a, b, 0.1 * h, 0.1 * a, 0.1 * b]
            aero = [float(step % 7)] * (step % 3)  # varying length, including empty
            yield ("/flutter/state",
                   cdr_state(stamp, history.frame_id, step, structural, aero, 0.5 * a, -0.1 * a, 0.01 * b, 0.8),
                   stamp + 3000, stamp,
                   {"header": _header_dict(stamp, history.frame_id), "step": step, "structural_state": structural,
                    "aero_state": aero, "cl": 0.5 * a, "cm": -0.1 * a, "c_beta": 0.01 * b, "reduced_velocity": 0.8})
        k = command_of.get(step)
        if k is not None:
            received = stamp + int(history.latency_ns[k])
            command = float(history.flap_command[k])
            yield ("/flutter/flap_command", cdr_command(received - 500, history.frame_id, step, command, history.controller),
                   received, received - 500,
                   {"header": _header_dict(received - 500, history.frame_id), "step": step, "flap_angle": command,
                    "controller": history.controller})


def _stamp_dict(ns: int) -> dict:
    return {"sec": ns // 1_000_000_000, "nanosec": ns % 1_000_000_000}


def _header_dict(ns: int, frame_id: str) -> dict:
    return {"stamp": _stamp_dict(ns), "frame_id": frame_id}


def write_rosbag2_like(bag_dir: str, history: LoopHistory, chunk_size: int = 64 * 1024,
                       compression: CompressionType = CompressionType.ZSTD, wrap_records=None) -> str:
    """Write ``history`` as a rosbag2-layout bag directory; return the .mcap path.

    ``wrap_records`` (optional) wraps the record iterator, e.g. in a progress bar.
    """
    os.makedirs(bag_dir, exist_ok=True)
    mcap_path = os.path.join(bag_dir, os.path.basename(bag_dir) + "_0.mcap")
    counts = {topic: 0 for topic in TYPES}
    with open(mcap_path, "wb") as handle:
        writer = Writer(handle, chunk_size=chunk_size, compression=compression)
        writer.start(profile="ros2", library="test-rosbag2-like")
        channels = {}
        for topic, type_name in TYPES.items():
            schema_id = writer.register_schema(type_name, "ros2msg", schema_text(type_name).encode())
            channels[topic] = writer.register_channel(topic, "cdr", schema_id,
                                                      metadata={"offered_qos_profiles": QOS_YAML})
        writer.add_metadata("scenario", history.scenario)
        sequence = 0
        records = _loop_records(history)
        for topic, payload, log_ns, publish_ns, _ in (wrap_records(records) if wrap_records else records):
            writer.add_message(channels[topic], log_ns, payload, publish_ns, sequence)
            counts[topic] += 1
            sequence += 1
        writer.finish()
    info = {
        "version": 9, "storage_identifier": "mcap",
        "relative_file_paths": [os.path.basename(mcap_path)],
        "message_count": sum(counts.values()),
        "topics_with_message_count": [
            {"topic_metadata": {"name": topic, "type": TYPES[topic], "serialization_format": "cdr",
                                "offered_qos_profiles": QOS_YAML}, "message_count": count}
            for topic, count in counts.items()],
        "custom_data": dict(history.scenario),
    }
    with open(os.path.join(bag_dir, "metadata.yaml"), "w") as handle:
        yaml.safe_dump({"rosbag2_bagfile_information": info}, handle)
    return mcap_path


def write_mcap_ros2(path: str, history: LoopHistory) -> str:
    """Write ``history`` to one .mcap with mcap_ros2's own writer (its own CDR encoder)."""
    from mcap_ros2.writer import Writer as Ros2Writer

    with open(path, "wb") as handle:
        writer = Ros2Writer(handle)
        schemas = {topic: writer.register_msgdef(type_name, schema_text(type_name))
                   for topic, type_name in TYPES.items()}
        writer.add_metadata("scenario", history.scenario)
        for topic, _, log_ns, publish_ns, message in _loop_records(history):
            writer.write_message(topic, schemas[topic], message, log_time=log_ns, publish_time=publish_ns)
        writer.finish()
    return path


def decaying_history(n_steps=2000, dt_s=1e-3, omega_rad_s=60.0, decay_per_s=8.0, amplitude_rad=0.02,
                     drop_steps=(), unanswered_steps=(), scenario=None, **kwargs) -> LoopHistory:
    """pitch = A e^{-sigma t} sin(omega t), plunge and flap proportional, command = -2 pitch."""
    all_steps = np.arange(n_steps)
    steps = np.setdiff1d(all_steps, np.asarray(drop_steps, dtype=int))
    t = steps * dt_s
    pitch = amplitude_rad * np.exp(-decay_per_s * t) * np.sin(omega_rad_s * t)
    command_steps = np.setdiff1d(steps, np.asarray(unanswered_steps, dtype=int))
    t_c = command_steps * dt_s
    command = -2.0 * amplitude_rad * np.exp(-decay_per_s * t_c) * np.sin(omega_rad_s * t_c)
    # Latencies 100..199 us in a fixed cycle: p50/p99 known from the cycle.
    latency = 100_000 + (np.arange(command_steps.size) % 100) * 1000
    return LoopHistory(dt_s=dt_s, steps=steps, plunge=0.5 * pitch, pitch=pitch, flap=0.3 * pitch,
                       command_steps=command_steps, flap_command=command, latency_ns=latency,
                       scenario=dict(scenario or {"preset": "karpel1981", "flap": "plain", "speed_ratio": "1.1"}),
                       **kwargs)


# ---- checks of the writers themselves (independent MCAP reader: mcap's indexed reader) ----

def test_rosbag2_like_writer_is_valid_indexed_mcap(tmp_path):
    history = decaying_history(n_steps=300, drop_steps=[10, 11])
    mcap_path = write_rosbag2_like(str(tmp_path / "bag"), history)
    with open(mcap_path, "rb") as handle:
        reader = make_reader(handle)
        summary = reader.get_summary()
        counts = {summary.channels[cid].topic: n for cid, n in summary.statistics.channel_message_counts.items()}
        assert reader.get_header().profile == "ros2"
        assert all(ch.metadata["offered_qos_profiles"] for ch in summary.channels.values())
    assert counts["/flutter/measurement"] == 298
    assert counts["/clock"] == 298


def test_hand_packed_cdr_matches_mcap_ros2_encoder():
    from mcap_ros2._dynamic import serialize_dynamic

    type_name = TYPES["/flutter/state"]
    encode = serialize_dynamic(type_name, schema_text(type_name))[type_name]
    message = {"header": _header_dict(1_234_567_891, "abc"), "step": 5, "structural_state": [1.0, 2.0],
               "aero_state": [], "cl": 0.1, "cm": 0.2, "c_beta": 0.3, "reduced_velocity": 0.4}
    assert encode(message) == cdr_state(1_234_567_891, "abc", 5, [1.0, 2.0], [], 0.1, 0.2, 0.3, 0.4)
