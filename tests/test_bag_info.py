"""bag info: counts, rates, duration, step gaps, events and parameters as written."""
import json

import numpy as np
import pytest

from flutter_controller.cli.main import main
from flutter_sim.bag.info import bag_info, step_gaps
from test_bag_writers import decaying_history, write_mcap_ros2, write_rosbag2_like

N_STEPS = 1500
DT_S = 1e-3


@pytest.fixture(scope="module")
def history():
    return decaying_history(n_steps=N_STEPS, dt_s=DT_S, drop_steps=(10, 11, 500), unanswered_steps=(20,),
                            events=[(0, "start", ""), (20, "missed_step", "step=20"), (30, "missed_step", "")])


@pytest.fixture(scope="module", params=["rosbag2", "mcap_ros2"])
def bag_path(request, tmp_path_factory, history):
    root = tmp_path_factory.mktemp(request.param)
    if request.param == "rosbag2":
        write_rosbag2_like(str(root / "bag"), history)
        return str(root / "bag")
    return write_mcap_ros2(str(root / "bag.mcap"), history)


def test_info_matches_what_was_written(bag_path, history):
    info = bag_info(bag_path)
    topics = {t["topic"]: t for t in info["topics"]}
    n = N_STEPS - 3
    assert {name: t["message_count"] for name, t in topics.items()} == {
        "/clock": n, "/flutter/measurement": n, "/flutter/state": n, "/flutter/flap_command": n - 1,
        "/flutter/events": 3}
    assert info["message_count"] == 4 * n - 1 + 3
    # Measurement logTime = stamp + 2 us; steps 0..1499 at 1 ms.
    assert topics["/flutter/measurement"]["rate_hz"] == pytest.approx((n - 1) / ((N_STEPS - 1) * DT_S), rel=1e-12)
    last_latency_ns = int(history.latency_ns[-1])
    assert info["duration_s"] == pytest.approx((N_STEPS - 1) * DT_S + last_latency_ns * 1e-9, abs=1e-12)
    assert topics["/flutter/measurement"]["steps"] == {
        "first": 0, "last": N_STEPS - 1, "missing": 3, "duplicates": 0, "out_of_order": 0, "gaps": [[10, 11], [500, 500]]}
    assert topics["/flutter/flap_command"]["steps"]["gaps"] == [[10, 11], [20, 20], [500, 500]]
    assert "steps" not in topics["/clock"] and "steps" not in topics["/flutter/events"]
    assert info["missed_step_events"] == 2
    assert info["scenario"] == history.scenario
    assert info["profile"] == "ros2"
    assert info["truncation"] is None


def test_qos_metadata_reported_per_writer(bag_path):
    offered = {t["topic"]: t["offered_qos_profiles"] for t in bag_info(bag_path)["topics"]}
    # The rosbag2-like writer stores offered_qos_profiles; mcap_ros2's writer does not.
    assert set(offered.values()) == {not bag_path.endswith(".mcap")}


def test_step_gaps_counts_repeats_and_reordering():
    gaps = step_gaps(np.array([0, 1, 3, 2, 2, 7]))
    assert gaps == {"first": 0, "last": 7, "missing": 3, "duplicates": 1, "out_of_order": 1, "gaps": [[4, 6]]}


def test_cli_info_json(bag_path, capsys):
    assert main(["bag", "info", "--json", bag_path]) == 0
    parsed = json.loads(capsys.readouterr().out)
    assert parsed["message_count"] == 4 * (N_STEPS - 3) - 1 + 3
