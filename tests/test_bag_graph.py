"""The bag tools on a bag recorded by the ROS 2 graph (plant, controller, recorder processes).

The payloads are rclpy-serialized; every number is checked against mcap's indexed reader with
mcap_ros2's decoder (an independent reader) and against the launcher's own run summary.
"""
import glob
import os

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from flutter_controller.launcher import run_scenario
from flutter_sim.bag.info import bag_info
from flutter_sim.bag.loop import LOOP_FIELDS
from flutter_sim.bag.metrics import bag_metrics
from flutter_sim.bag.reader import Bag
from flutter_sim.plant import WIND_TUNNEL_SENSOR_STD
from flutter_sim.scenario import Scenario
from flutter_controller.builtin import make_controller
from flutter_controller.simulation import simulate

LOOP_TOPICS = ("/flutter/measurement", "/flutter/flap_command", "/flutter/state", "/flutter/events")


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    """(launcher summary, bag dir, independent read: topic -> [(mcap Message, decoded)], metadata)."""
    bag_dir = str(tmp_path_factory.mktemp("graph") / "open_loop")
    # Open loop ("none"): the bag tools need a recorded run, not a particular controller.
    summary = run_scenario(Scenario(speed_ratio=1.05, duration_s=0.3), bag_dir, controller={"controller": "none"})
    [path] = glob.glob(os.path.join(bag_dir, "*.mcap"))
    by_topic = {}
    with open(path, "rb") as handle:
        reader = make_reader(handle, decoder_factories=[DecoderFactory()])
        metadata = {record.name: dict(record.metadata) for record in reader.iter_metadata()}
        for _, channel, message, decoded in reader.iter_decoded_messages():
            by_topic.setdefault(channel.topic, []).append((message, decoded))
    return summary, bag_dir, by_topic, metadata


def _leaf(decoded, path):
    value = decoded
    for part in path.split("."):
        value = getattr(value, part)
    return tuple(value) if isinstance(value, (list, tuple)) or hasattr(value, "tolist") else value


@pytest.mark.parametrize("fast", [True, False])
def test_every_loop_field_equals_the_independent_reader(recorded, fast):
    _, bag_dir, by_topic, _ = recorded
    probe = Bag(bag_dir)
    for _ in probe.messages():  # one pass declares the channels and their schemas
        pass
    columns = Bag(bag_dir).columns({topic: probe.leaves(topic) for topic in LOOP_TOPICS}, fast=fast)
    for topic in LOOP_TOPICS:
        ours = columns[topic]
        reference = by_topic.get(topic, [])
        assert len(ours) == len(reference), topic
        for name in ours.fields:
            column = ours.column(name)
            expected = [_leaf(decoded, name) for _, decoded in reference]
            if column.ndim == 2:  # NaN-padded arrays
                got = [tuple(row[~np.isnan(row)]) for row in column]
            else:
                got = column.tolist()
            assert got == expected, (topic, name)
        np.testing.assert_array_equal(ours.column("log_time_ns"), [m.log_time for m, _ in reference])
        np.testing.assert_array_equal(ours.column("publish_time_ns"), [m.publish_time for m, _ in reference])


def test_info_matches_the_run(recorded):
    summary, bag_dir, by_topic, metadata = recorded
    info = bag_info(bag_dir)
    topics = {t["topic"]: t for t in info["topics"]}
    assert {name: t["message_count"] for name, t in topics.items()} == {
        topic: len(messages) for topic, messages in by_topic.items()}
    assert topics["/flutter/state"]["message_count"] == summary["steps"]
    assert topics["/flutter/measurement"]["steps"]["missing"] == 0
    assert info["scenario"] == metadata["flutter_scenario"]
    assert info["truncation"] is None and info["profile"] == "ros2"


def test_metrics_match_the_independent_reader(recorded):
    summary, bag_dir, by_topic, _ = recorded
    assert set(LOOP_FIELDS) <= set(by_topic)
    metrics = bag_metrics(bag_dir)
    states = sorted((m.step, tuple(m.structural_state[:3])) for _, m in by_topic["/flutter/state"])
    xi = np.array([x for _, x in states])
    assert metrics["source"] == "/flutter/state" and metrics["samples"] == len(states)
    assert metrics["max_flap_deg"] == pytest.approx(np.degrees(np.abs(xi[:, 2]).max()), rel=1e-12)
    assert metrics["peak_pitch_deg"] == pytest.approx(np.degrees(np.abs(xi[:, 1]).max()), rel=1e-12)
    assert metrics["peak_plunge"] == pytest.approx(np.abs(xi[:, 0]).max(), rel=1e-12)
    commands = [(d.step, d.flap_angle, m.log_time) for m, d in by_topic["/flutter/flap_command"]]
    assert metrics["max_flap_command_deg"] == pytest.approx(np.degrees(max(abs(u) for _, u, _ in commands)), rel=1e-12)
    published = {d.step: m.publish_time for m, d in by_topic["/flutter/measurement"]}
    latency_us = np.array([log - published[step] for step, _, log in commands if step in published]) * 1e-3
    assert metrics["command_delay_p50_us"] == pytest.approx(np.percentile(latency_us, 50))
    assert metrics["command_delay_p99_us"] == pytest.approx(np.percentile(latency_us, 99))
    assert metrics["missed_steps"]["total"] == summary["missed_steps"]


def test_default_run_has_the_documented_sensors_turbulence_and_stored_levels(recorded):
    """The default scenario (wind-tunnel sensors, light Dryden turbulence) on the graph: the
    measurement error in the bag has the documented std, the levels and seed are in the bag's
    scenario metadata, and the lock-step bag equals the offline simulation exactly."""
    _, bag_dir, by_topic, metadata = recorded
    scenario = Scenario(speed_ratio=1.05, duration_s=0.3)
    states = np.array([x for _, x in sorted((m.step, np.r_[m.structural_state, m.aero_state])
                                            for _, m in by_topic["/flutter/state"])])
    measured = np.array([y for _, y in sorted((m.step, (m.plunge, m.pitch, m.flap))
                                              for _, m in by_topic["/flutter/measurement"])])
    semichord = 1.0  # karpel1981
    error_std = np.std(measured - states[:, :3], axis=0) * [semichord, 1.0, 1.0]
    # 300 samples: the std is estimated within about 4 % (1 sigma)
    np.testing.assert_allclose(error_std, WIND_TUNNEL_SENSOR_STD, rtol=0.15)
    stored = metadata["flutter_scenario"]
    for key in ("measurement_noise", "turbulence", "turbulence_sigma_m_s", "turbulence_scale_m", "seed"):
        assert stored[key] == str(getattr(scenario, key)), key
    assert stored["turbulence"] == "dryden"
    offline = simulate(scenario, make_controller("none", scenario))
    assert states.shape == offline.state.shape  # the gust channel's states are in the state messages
    np.testing.assert_array_equal(states, offline.state)
    np.testing.assert_array_equal(measured, offline.measurement)
    metrics = bag_metrics(bag_dir)
    assert metrics["rms_pitch_deg"] == pytest.approx(np.degrees(np.sqrt(np.mean(states[:, 1] ** 2))), rel=1e-12)
