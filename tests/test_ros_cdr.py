"""flutter_sim.ros.cdr: the hot messages' fields read from their CDR bytes equal rclpy's reading,
and the bytes the nodes pack read back (and serialize) as rclpy's own.

The bytes come from rclpy's ``serialize_message`` in a child process (the generated type
support needs the project's ROS environment); frame ids of every length modulo 8 move the
aligned fields, so a wrong alignment rule fails here.
"""
import json
import subprocess
import textwrap

from flutter_sim import ros_runtime
from flutter_sim.ros.cdr import flap_command_fields, measurement_fields

PROBE = textwrap.dedent('''
    import json
    from rclpy.serialization import deserialize_message, serialize_message
    from flutter_msgs.msg import AeroelasticMeasurement, FlapCommand
    from flutter_sim.ros.cdr import flap_command_fields, measurement_fields, pack_flap_command, pack_measurement

    report = {"commands": [], "measurements": []}
    for n, frame_id in enumerate(["", "a", "ab", "abc", "abcd", "abcde", "abcdef", "abcdefg", "abcdefgh", "x" * 13]):
        command = FlapCommand(step=[0, 1, 2**63, 2**64 - 1][n % 4], flap_angle=[0.25, -1e-300, float("nan"), 7.0][n % 4],
                              controller="c" * n)
        command.header.stamp.sec, command.header.stamp.nanosec = [-5, 0, 2**31 - 1, 1766400000][n % 4], 999_999_999 - n
        command.header.frame_id = frame_id
        data = serialize_message(command)
        back = deserialize_message(data, FlapCommand)
        report["commands"].append([repr(flap_command_fields(data)),
                                   repr((back.step, back.flap_angle, back.header.stamp.sec, back.header.stamp.nanosec))])
        measurement = AeroelasticMeasurement(step=3 * n, plunge=0.1 * n, pitch=-2.5 / (n + 1), flap=1e-9 * n)
        measurement.header.stamp.sec, measurement.header.stamp.nanosec = n, 12345 + n
        measurement.header.frame_id = frame_id
        data = serialize_message(measurement)
        back = deserialize_message(data, AeroelasticMeasurement)
        report["measurements"].append([repr(measurement_fields(data)),
                                       repr((back.step, back.plunge, back.pitch, back.flap, back.header.stamp.sec,
                                             back.header.stamp.nanosec))])
    # Packed bytes: rclpy reads the same values; only the 3 padding bytes after the empty
    # frame_id may differ from rclpy's own serialization (Fast-CDR leaves them unset).
    packed = {"measurement": [], "command": []}
    for step, a, b, c, sec, nanosec in ((0, 0.0, -0.0, 1e-300, 0, 0), (2**64 - 1, float("inf"), -2.5, 3.0, -7, 999_999_999)):
        data = pack_measurement(step, a, b, c, sec, nanosec)
        back = deserialize_message(data, AeroelasticMeasurement)
        reference = AeroelasticMeasurement(step=step, plunge=a, pitch=b, flap=c)
        reference.header.stamp.sec, reference.header.stamp.nanosec = sec, nanosec
        expected = serialize_message(reference)
        packed["measurement"].append([repr((back.step, back.plunge, back.pitch, back.flap, back.header.stamp.sec,
                                            back.header.stamp.nanosec, back.header.frame_id)),
                                      repr((step, a, b, c, sec, nanosec, "")),
                                      (data[:17] + data[20:]).hex(), (expected[:17] + expected[20:]).hex()])
        for name in ("lqg", "", "a_longer_name:Cls", "été"):
            data = pack_flap_command(step, a, sec, nanosec, name.encode())
            back = deserialize_message(data, FlapCommand)
            reference = FlapCommand(step=step, flap_angle=a, controller=name)
            reference.header.stamp.sec, reference.header.stamp.nanosec = sec, nanosec
            expected = serialize_message(reference)
            packed["command"].append([repr((back.step, back.flap_angle, back.controller, back.header.stamp.sec,
                                            back.header.stamp.nanosec)), repr((step, a, name, sec, nanosec)),
                                      (data[:17] + data[20:]).hex(), (expected[:17] + expected[20:]).hex()])
    report["packed"] = packed
    data = serialize_message(FlapCommand(step=4, flap_angle=0.5))
    report["big endian"] = repr(flap_command_fields(b"\\x00\\x00" + data[2:]))
    report["cut"] = repr([flap_command_fields(data[:20]), measurement_fields(data[:8])])
    print(json.dumps(report))
''')


def test_fields_read_from_cdr_bytes_equal_rclpys_deserialization():
    with ros_runtime.isolated_domain() as domain_id:
        done = subprocess.run([ros_runtime.project_paths().venv_python, "-c", PROBE],
                              env=ros_runtime.ros_environment(domain_id), capture_output=True, text=True,
                              timeout=120)
    assert done.returncode == 0, done.stderr
    report = json.loads(done.stdout.strip().splitlines()[-1])
    for kind in ("commands", "measurements"):
        for ours, rclpys in report[kind]:
            assert ours == rclpys, kind
    for kind in ("measurement", "command"):
        for read_back, packed_values, ours, rclpys in report["packed"][kind]:
            assert read_back == packed_values and ours == rclpys, kind
    # Anything but plain little-endian CDR of the layout: None (the nodes fall back to rclpy).
    assert report["big endian"] == "None"
    assert report["cut"] == "[None, None]"


def test_bytes_that_are_not_cdr_give_none():
    assert flap_command_fields(b"") is None and measurement_fields(b"\x00\x01\x00") is None
    assert flap_command_fields(b"\x00\x01\x00\x00" + b"\xff" * 12) is None  # frame_id length beyond the data
