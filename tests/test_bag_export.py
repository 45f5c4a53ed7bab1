"""bag export: CSV and npz files hold the written values, one column per field."""
import csv

import numpy as np
import pytest

from flutter_controller.cli.main import main
from flutter_sim.bag.export import export_bag
from flutter_sim.errors import InputError
from test_bag_writers import TYPES, decaying_history, write_mcap_ros2, write_rosbag2_like


@pytest.fixture(scope="module")
def written(tmp_path_factory):
    history = decaying_history(n_steps=400, drop_steps=(7,), events=[(3, "start", "a=1 b=2")])
    root = tmp_path_factory.mktemp("export")
    write_rosbag2_like(str(root / "bag"), history)
    return history, {"rosbag2": str(root / "bag"), "mcap_ros2": write_mcap_ros2(str(root / "bag.mcap"), history)}


@pytest.mark.parametrize("writer", ["rosbag2", "mcap_ros2"])
def test_npz_columns(written, tmp_path, writer):
    history, paths = written
    files = export_bag(paths[writer], str(tmp_path), "npz")
    assert set(files) == {"/clock", "/flutter/measurement", "/flutter/state", "/flutter/flap_command", "/flutter/events"}
    state = np.load(files["/flutter/state"], allow_pickle=True)
    np.testing.assert_array_equal(state["step"], history.steps)
    np.testing.assert_array_equal(state["structural_state"],
                                  np.column_stack([history.plunge, history.pitch, history.flap,
                                                   0.1 * history.plunge, 0.1 * history.pitch, 0.1 * history.flap]))
    np.testing.assert_array_equal(state["reduced_velocity"], np.full(history.steps.size, 0.8))
    clock = np.load(files["/clock"])
    stamps = np.array([history.measurement_publish_ns(int(s)) for s in history.steps])
    np.testing.assert_array_equal(clock["clock.sec"] * 1_000_000_000 + clock["clock.nanosec"], stamps)
    np.testing.assert_array_equal(clock["log_time_ns"], stamps)


def test_csv_columns(written, tmp_path):
    history, paths = written
    files = export_bag(paths["rosbag2"], str(tmp_path), "csv", topics=["/flutter/flap_command", "/flutter/events"])
    assert set(files) == {"/flutter/flap_command", "/flutter/events"}
    with open(files["/flutter/flap_command"]) as handle:
        rows = list(csv.DictReader(handle))
    assert [int(r["step"]) for r in rows] == history.command_steps.tolist()
    assert [float(r["flap_angle"]) for r in rows] == history.flap_command.tolist()  # repr round-trips
    assert {r["controller"] for r in rows} == {history.controller}
    with open(files["/flutter/events"]) as handle:
        (event,) = list(csv.DictReader(handle))
    assert event["kind"] == "start" and event["detail"] == "a=1 b=2"
    with open(files["/flutter/flap_command"]) as handle:
        header = next(csv.reader(handle))
    assert header[:2] == ["log_time_ns", "publish_time_ns"]


def test_csv_array_fields_get_one_column_per_element(written, tmp_path):
    _, paths = written
    files = export_bag(paths["mcap_ros2"], str(tmp_path), "csv", topics=["/flutter/state"])
    with open(files["/flutter/state"]) as handle:
        header = next(csv.reader(handle))
    assert [h for h in header if h.startswith("structural_state")] == [f"structural_state[{k}]" for k in range(6)]
    assert [h for h in header if h.startswith("aero_state")] == ["aero_state[0]", "aero_state[1]"]


def test_unknown_topic_is_an_error(written, tmp_path, capsys):
    _, paths = written
    with pytest.raises(InputError, match="no topic /nope"):
        export_bag(paths["rosbag2"], str(tmp_path), "csv", topics=["/nope"])
    assert main(["bag", "export", paths["rosbag2"], "-o", str(tmp_path), "--topic", "/nope"]) == 2
    assert "no topic /nope" in capsys.readouterr().err


def test_topics_in_other_encodings_are_left_out_unless_asked_for(tmp_path):
    from mcap.writer import Writer

    from test_bag_writers import cdr_clock, schema_text

    path = str(tmp_path / "mixed.mcap")
    with open(path, "wb") as handle:
        writer = Writer(handle)
        writer.start(profile="", library="test")
        json_channel = writer.register_channel("/json", "json", 0)
        schema = writer.register_schema(TYPES["/clock"], "ros2msg", schema_text(TYPES["/clock"]).encode())
        clock_channel = writer.register_channel("/clock", "cdr", schema)
        writer.add_message(json_channel, 1, b'{"a": 1}', 1)
        writer.add_message(clock_channel, 2, cdr_clock(5_000_000_001), 2)
        writer.finish()
    files = export_bag(path, str(tmp_path / "out"), "npz")
    assert list(files) == ["/clock"]
    clock = np.load(files["/clock"])
    assert clock["clock.sec"].tolist() == [5] and clock["clock.nanosec"].tolist() == [1]
    with pytest.raises(InputError, match="/json is not CDR"):
        export_bag(path, str(tmp_path / "out"), "csv", topics=["/json"])


def test_cli_exports_several_bags_into_one_directory_each(written, tmp_path, capsys):
    _, paths = written
    assert main(["bag", "export", paths["rosbag2"], paths["mcap_ros2"], "-o", str(tmp_path), "--topic", "/clock"]) == 0
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bag", "bag.mcap"]
    assert (tmp_path / "bag" / "clock.csv").is_file() and (tmp_path / "bag.mcap" / "clock.csv").is_file()
