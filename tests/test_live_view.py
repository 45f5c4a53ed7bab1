"""``launch --live``: the running loop served over the Foxglove WebSocket protocol (issue 13).

The client is the test's own (RFC 6455 framing on a plain socket, subprotocol
``foxglove.sdk.v1``: foxglove-sdk 0.30 answers 400 to the older name ``foxglove.websocket.v1``,
whose messages are the same), not the SDK that serves: it reads the ``advertise`` op, checks the
schemas are the bag's, subscribes to the measurements, decodes their CDR with the advertised
schema text (:func:`flutter_sim.bag.cdr.compile_fast_extractor`) and compares every received
sample with the plant's, as the bag of the same run holds them.
"""
import base64
import hashlib
import json
import os
import socket
import struct
import subprocess
import time

import pytest

from flutter_controller.cli.main import main
from flutter_sim import ros_runtime, topics
from flutter_sim.bag.cdr import compile_fast_extractor
from flutter_sim.bag.reader import Bag
from flutter_sim.recording import message_definition

WEBSOCKET_GUID = "258EAFA5-E914-47DA-95CA-C5AB0DC85B11"
MEASUREMENT_FIELDS = ("step", "plunge", "pitch", "flap")
# Foxglove WebSocket v1 binary op from the server: message data.
OP_MESSAGE_DATA = 0x01


class MiniWebSocket:
    """Just enough of an RFC 6455 client for the Foxglove protocol: text out, text/binary in."""

    def __init__(self, port, subprotocol, timeout_s):
        self.sock = socket.create_connection(("127.0.0.1", port), timeout=timeout_s)
        key = base64.b64encode(os.urandom(16)).decode()
        self.sock.sendall((f"GET / HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\nUpgrade: websocket\r\n"
                           f"Connection: Upgrade\r\nSec-WebSocket-Key: {key}\r\nSec-WebSocket-Version: 13\r\n"
                           f"Sec-WebSocket-Protocol: {subprotocol}\r\n\r\n").encode())
        self.buffer = b""
        while b"\r\n\r\n" not in self.buffer:
            chunk = self.sock.recv(4096)
            assert chunk, "server closed during the handshake"
            self.buffer += chunk
        head, self.buffer = self.buffer.split(b"\r\n\r\n", 1)
        lines = head.decode().split("\r\n")
        assert lines[0].split()[1] == "101", lines[0]
        headers = {name.strip().lower(): value.strip() for name, value in (line.split(":", 1) for line in lines[1:])}
        accept = base64.b64encode(hashlib.sha1((key + WEBSOCKET_GUID).encode()).digest()).decode()
        assert headers["sec-websocket-accept"] == accept
        assert headers["sec-websocket-protocol"] == subprotocol

    def _exact(self, count):
        while len(self.buffer) < count:
            chunk = self.sock.recv(65536)
            if not chunk:
                raise ConnectionError("server closed the connection")
            self.buffer += chunk
        data, self.buffer = self.buffer[:count], self.buffer[count:]
        return data

    def _send(self, opcode, payload):
        mask = os.urandom(4)
        length = len(payload)
        header = bytes([0x80 | opcode])
        if length < 126:
            header += bytes([0x80 | length])
        elif length < 1 << 16:
            header += bytes([0x80 | 126]) + struct.pack(">H", length)
        else:
            header += bytes([0x80 | 127]) + struct.pack(">Q", length)
        self.sock.sendall(header + mask + bytes(b ^ mask[i % 4] for i, b in enumerate(payload)))

    def send_json(self, message):
        self._send(0x1, json.dumps(message).encode())

    def receive(self):
        """Next data message: ``("text", str)`` or ``("binary", bytes)`` (pings answered)."""
        message, kind = b"", None
        while True:
            first, second = self._exact(2)
            opcode, length = first & 0x0F, second & 0x7F
            assert not second & 0x80, "server frames are not masked"
            if length == 126:
                length = struct.unpack(">H", self._exact(2))[0]
            elif length == 127:
                length = struct.unpack(">Q", self._exact(8))[0]
            payload = self._exact(length)
            if opcode == 0x9:
                self._send(0xA, payload)
                continue
            if opcode == 0x8:
                raise ConnectionError(f"server closed the connection: {payload[2:].decode(errors='replace')}")
            if opcode in (0x1, 0x2):
                kind = "text" if opcode == 0x1 else "binary"
            if opcode in (0x0, 0x1, 0x2):
                message += payload
                if first & 0x80:
                    return kind, message.decode() if kind == "text" else message

    def close(self):
        self.sock.close()


def free_port():
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


def connect(port, launcher, deadline):
    while True:
        try:
            return MiniWebSocket(port, "foxglove.sdk.v1", timeout_s=30)
        except (ConnectionRefusedError, ConnectionResetError):
            assert launcher.poll() is None, launcher.communicate()[1][-2000:]
            assert time.monotonic() < deadline, "the live view never came up"
            time.sleep(0.05)


def test_live_view_serves_the_bag_schemas_and_the_plant_measurements_during_a_lockstep_run(tmp_path):
    port, bag_dir = free_port(), tmp_path / "live"
    launcher = subprocess.Popen(
        [os.path.join(ros_runtime.project_paths().root, "scripts", "flutter"), "launch", "--live", str(port),
         "--duration", "4", "--speed-ratio", "1.15", "--bag", str(bag_dir), "--json"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    received = {}
    try:
        client = connect(port, launcher, time.monotonic() + 120)
        advertised = {}
        while not advertised:
            kind, text = client.receive()
            if kind == "text" and json.loads(text)["op"] == "advertise":
                advertised = {channel["topic"]: channel for channel in json.loads(text)["channels"]}
        assert set(advertised) == {topic.name for topic in topics.RECORDED}
        for topic in topics.RECORDED:
            channel = advertised[topic.name]
            assert (channel["encoding"], channel["schemaName"], channel["schemaEncoding"]) == (
                "cdr", topic.type_name, "ros2msg")
            assert channel["schema"] == message_definition(topic.type_name)
        measurement = advertised[topics.MEASUREMENT.name]
        extract = compile_fast_extractor(measurement["schemaName"], measurement["schema"], MEASUREMENT_FIELDS)
        client.send_json({"op": "subscribe", "subscriptions": [{"id": 7, "channelId": measurement["id"]}]})
        try:
            while len(received) < 200:
                kind, data = client.receive()
                if kind != "binary":
                    continue
                assert data[0] == OP_MESSAGE_DATA
                subscription, _log_time_ns = struct.unpack_from("<IQ", data, 1)
                assert subscription == 7
                step, *values = extract(data[13:])
                received[step] = tuple(values)
        finally:
            client.close()
        stdout, stderr = launcher.communicate(timeout=120)
    finally:
        if launcher.poll() is None:
            launcher.kill()
            launcher.communicate()
    assert launcher.returncode == 0, stderr[-2000:]
    assert stderr.count(f"ws://127.0.0.1:{port}") == 2  # once, in the one line that also says how to open it
    summary = json.loads(stdout)
    assert len(received) == 200 and max(received) < summary["steps"]
    columns = Bag(str(bag_dir)).columns({topics.MEASUREMENT.name: MEASUREMENT_FIELDS})[topics.MEASUREMENT.name]
    in_bag = {int(step): (plunge, pitch, flap) for step, plunge, pitch, flap
              in zip(*(columns.column(name).tolist() for name in MEASUREMENT_FIELDS))}
    assert {step: in_bag[step] for step in received} == received
    assert any(abs(pitch) > 0 for _, pitch, _ in received.values())


@pytest.mark.parametrize("port, message", [("70000", "not a TCP port"), ("0", "not a TCP port"),
                                           ("x", "invalid int value")])
def test_bad_live_port_is_a_one_line_error(port, message, capsys):
    try:
        status = main(["launch", "--live", port, "--duration", "0.1"])
    except SystemExit as exc:  # argparse's own (one-line) error
        status = exc.code
    assert status == 2
    err = capsys.readouterr().err
    assert message in err and len(err.strip().splitlines()) == 1


def test_live_port_in_use_is_a_one_line_error(capsys):
    with socket.socket() as holder:
        holder.bind(("127.0.0.1", 0))
        holder.listen()
        assert main(["launch", "--live", str(holder.getsockname()[1]), "--duration", "0.1"]) == 2
    err = capsys.readouterr().err
    assert "in use" in err and len(err.strip().splitlines()) == 1
