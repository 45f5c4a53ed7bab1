"""Streaming reader: counts and values as written, both writers, both decoders, bad input."""
import os
import shutil

import numpy as np
import pytest
from mcap.reader import make_reader

from flutter_controller.cli.main import main
from flutter_sim.bag.reader import Bag
from flutter_sim.errors import InputError
from test_bag_writers import TYPES, _loop_records as _records, decaying_history, write_mcap_ros2, write_rosbag2_like

DROPPED = (10, 11, 500)


@pytest.fixture(scope="module")
def history():
    return decaying_history(n_steps=1500, drop_steps=DROPPED, unanswered_steps=(20,),
                            events=[(0, "start", ""), (20, "missed_step", "step=20")])


@pytest.fixture(scope="module")
def bags(tmp_path_factory, history):
    root = tmp_path_factory.mktemp("reader")
    rosbag2_dir = str(root / "run_a")
    write_rosbag2_like(rosbag2_dir, history)
    return {"rosbag2": rosbag2_dir, "mcap_ros2": write_mcap_ros2(str(root / "run_b.mcap"), history)}


def _written_counts(history):
    n = history.steps.size
    return {"/clock": n, "/flutter/measurement": n, "/flutter/state": n,
            "/flutter/flap_command": history.command_steps.size, "/flutter/events": len(history.events)}


@pytest.mark.parametrize("writer", ["rosbag2", "mcap_ros2"])
@pytest.mark.parametrize("fast", [True, False])
def test_columns_return_the_written_values(bags, history, writer, fast):
    bag = Bag(bags[writer])
    columns = bag.columns({"/flutter/measurement": ["step", "pitch", "header.frame_id"],
                           "/flutter/state": ["structural_state", "aero_state"],
                           "/flutter/flap_command": ["step", "flap_angle", "controller"],
                           "/flutter/events": ["kind", "detail"]}, fast=fast)
    measurement = columns["/flutter/measurement"]
    np.testing.assert_array_equal(measurement.column("step"), history.steps)
    np.testing.assert_array_equal(measurement.column("pitch"), history.pitch)
    assert set(measurement.column("header.frame_id")) == {history.frame_id}
    np.testing.assert_array_equal(measurement.column("publish_time_ns"),
                                  [history.measurement_publish_ns(int(s)) for s in history.steps])
    structural = columns["/flutter/state"].column("structural_state")
    np.testing.assert_array_equal(structural[:, :3], np.column_stack([history.plunge, history.pitch, history.flap]))
    aero = columns["/flutter/state"].column("aero_state")  # lengths step % 3, NaN padded
    np.testing.assert_array_equal(np.sum(~np.isnan(aero), axis=1), history.steps % 3)
    command = columns["/flutter/flap_command"]
    np.testing.assert_array_equal(command.column("step"), history.command_steps)
    np.testing.assert_array_equal(command.column("flap_angle"), history.flap_command)
    assert list(columns["/flutter/events"].column("kind")) == ["start", "missed_step"]
    assert bag.report.messages_read == sum(_written_counts(history).values())
    assert not bag.report.truncated and bag.report.warning() is None
    assert bag.scenario_parameters() == history.scenario
    assert {c.topic: c.type_name for c in bag.channels.values()} == TYPES


def test_absent_topic_gives_empty_columns(bags):
    columns = Bag(bags["rosbag2"]).columns({"/not/recorded": ["step"]})
    assert len(columns["/not/recorded"]) == 0


def _truncate(source_dir, target_dir, keep_bytes):
    shutil.copytree(source_dir, target_dir)
    (mcap_name,) = [n for n in os.listdir(target_dir) if n.endswith(".mcap")]
    path = os.path.join(target_dir, mcap_name)
    with open(path, "r+b") as handle:
        handle.truncate(keep_bytes)
    return path


def test_truncated_mid_chunk_reads_the_intact_chunks(bags, history, tmp_path):
    source = os.path.join(bags["rosbag2"], os.path.basename(bags["rosbag2"]) + "_0.mcap")
    with open(source, "rb") as handle:  # chunk layout from mcap's own indexed reader
        chunks = sorted(make_reader(handle).get_summary().chunk_indexes, key=lambda c: c.chunk_start_offset)
    assert len(chunks) >= 4
    cut_chunk = chunks[len(chunks) // 2]
    cut = cut_chunk.chunk_start_offset + cut_chunk.chunk_length // 2
    _truncate(bags["rosbag2"], str(tmp_path / "cut"), cut)
    bag = Bag(str(tmp_path / "cut"))
    steps = bag.columns({"/flutter/measurement": ["step"]})["/flutter/measurement"].column("step")
    intact = chunks[: len(chunks) // 2]
    # Messages are written in log-time order: the intact ones are those up to the last intact
    # chunk's end, then those recovered from the start of the cut chunk.
    last_time = intact[-1].message_end_time
    in_intact_chunks = sum(1 for *_, log_ns, _, _ in _records(history) if log_ns <= last_time)
    report = bag.report
    assert report.messages_read == in_intact_chunks + report.salvaged_messages
    np.testing.assert_array_equal(steps, history.steps[: steps.size])
    assert steps.size >= sum(1 for s in history.steps if history.measurement_publish_ns(int(s)) + 2000 <= last_time)
    assert report.truncated and not report.data_complete
    assert report.chunks_read == len(intact)
    assert intact[-1].chunk_start_offset + intact[-1].chunk_length <= report.intact_bytes <= cut_chunk.chunk_start_offset
    assert report.lost_bytes == cut - report.intact_bytes
    assert report.broken_record == "chunk"
    total = sum(_written_counts(history).values())
    assert report.lost_messages == total - report.messages_read  # from metadata.yaml's count
    assert f"lost the last {report.lost_bytes} bytes" in report.warning()


def test_truncated_summary_keeps_every_message(bags, history, tmp_path):
    source = os.path.join(bags["rosbag2"], os.path.basename(bags["rosbag2"]) + "_0.mcap")
    path = _truncate(bags["rosbag2"], str(tmp_path / "cut"), os.path.getsize(source) - 30)
    bag = Bag(path)
    for _ in bag.messages():
        pass
    assert bag.report.truncated and bag.report.data_complete
    assert bag.report.messages_read == sum(_written_counts(history).values())
    assert "all" in bag.report.warning()


def _cli(capsys, *argv):
    status = main(["bag", *argv])
    captured = capsys.readouterr()
    return status, captured.out, captured.err


@pytest.mark.parametrize("command", ["info", "metrics"])
def test_cli_truncated_bag_warns_and_exits_0(bags, tmp_path, capsys, command):
    source = os.path.join(bags["rosbag2"], os.path.basename(bags["rosbag2"]) + "_0.mcap")
    _truncate(bags["rosbag2"], str(tmp_path / "cut"), os.path.getsize(source) // 2)
    status, out, err = _cli(capsys, command, str(tmp_path / "cut"))
    assert status == 0 and out
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("flutter bag: warning:") and "truncated" in lines[0]


def test_cli_bad_inputs_are_one_line_errors(tmp_path, capsys):
    not_mcap = tmp_path / "notes.mcap"
    not_mcap.write_text("not an mcap file\n")
    empty_dir = tmp_path / "empty_bag"
    empty_dir.mkdir()
    cases = {
        str(tmp_path / "missing"): "no such bag",
        str(not_mcap): "not an MCAP file",
        str(empty_dir): "no .mcap file",
    }
    for path, expected in cases.items():
        for command in ("info", "metrics", "plot"):
            extra = ["-o", str(tmp_path / "x.png")] if command == "plot" else []
            status, out, err = _cli(capsys, command, path, *extra)
            assert status == 2, (command, path)
            assert len(err.strip().splitlines()) == 1 and expected in err and "Traceback" not in err


def test_cli_bag_without_loop_topics_is_an_error(tmp_path, capsys):
    from mcap_ros2.writer import Writer

    path = str(tmp_path / "other.mcap")
    with open(path, "wb") as handle:
        writer = Writer(handle)
        schema = writer.register_msgdef("std_msgs/msg/String", "string data\n")
        writer.write_message("/chatter", schema, {"data": "hi"}, log_time=1)
        writer.finish()
    status, out, _ = _cli(capsys, "info", path)
    assert status == 0 and "/chatter" in out  # info lists any bag
    for command in ("metrics", "plot", "compare"):
        extra = {"plot": ["-o", str(tmp_path / "x.png")], "compare": [path]}.get(command, [])
        status, out, err = _cli(capsys, command, path, *extra)
        assert status == 2
        assert len(err.strip().splitlines()) == 1 and "not a flutter-loop bag" in err and "/chatter" in err


def test_bag_opening_errors_are_input_errors(tmp_path):
    with pytest.raises(InputError, match="no such bag"):
        Bag(str(tmp_path / "nothing"))
