"""Topic contract: names and QoS as issue 5 states them, consistent with rclpy and the docs."""
import os

import pytest

from flutter_sim import topics

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def test_contract_names_and_types_are_the_issue_text():
    assert topics.MEASUREMENT.name == "/flutter/measurement"
    assert topics.FLAP_COMMAND.name == "/flutter/flap_command"
    assert topics.STATE.name == "/flutter/state"
    assert topics.EVENTS.name == "/flutter/events"
    assert topics.CLOCK.name == "/clock"
    assert topics.MEASUREMENT.type_name == "flutter_msgs/msg/AeroelasticMeasurement"
    assert topics.FLAP_COMMAND.type_name == "flutter_msgs/msg/FlapCommand"
    assert topics.STATE.type_name == "flutter_msgs/msg/AeroelasticState"
    assert topics.EVENTS.type_name == "flutter_msgs/msg/ScenarioEvent"
    assert topics.CLOCK.type_name == "rosgraph_msgs/msg/Clock"
    assert len({topic.name for topic in topics.CONTRACT}) == len(topics.CONTRACT)


def test_loop_topics_are_reliable_and_recorded():
    for topic in (topics.MEASUREMENT, topics.FLAP_COMMAND, topics.STATE, topics.EVENTS):
        assert topic.qos.reliability == "reliable"
        assert topic in topics.RECORDED
    assert topics.EVENTS.qos.durability == "transient_local"


def test_topic_by_name():
    assert topics.topic_by_name("/flutter/events") is topics.EVENTS
    with pytest.raises(KeyError):
        topics.topic_by_name("/flutter/nothing")


@pytest.mark.parametrize("topic", topics.CONTRACT, ids=lambda topic: topic.name)
def test_rclpy_profile_matches_spec_and_rosbag2_entry(topic):
    profile = topic.qos.to_rclpy()
    assert profile.reliability.name.lower() == topic.qos.reliability
    assert profile.durability.name.lower() == topic.qos.durability
    assert profile.depth == topic.qos.depth
    # rosbag2 metadata v9 spells policies in lower case; the rclpy profile converts to the
    # same entry except for the durations, which rclpy leaves unspecified (0 -> infinite).
    assert topics.rclpy_qos_to_rosbag2(profile) == topic.qos.to_rosbag2()


def test_rosbag2_duration_of_a_finite_lease():
    from rclpy.duration import Duration

    profile = topics.LOOP_QOS.to_rclpy()
    profile.liveliness_lease_duration = Duration(seconds=1, nanoseconds=5)
    entry = topics.rclpy_qos_to_rosbag2(profile)
    assert entry["liveliness_lease_duration"] == {"sec": 1, "nsec": 5}


@pytest.mark.parametrize("topic", topics.CONTRACT, ids=lambda topic: topic.name)
def test_message_class_is_the_installed_type(topic):
    cls = topic.message_class()
    assert cls.__name__ == topic.type_name.split("/")[-1]


def test_contract_document_names_every_topic_and_event():
    with open(os.path.join(ROOT, "docs", "topic-contract.md"), encoding="utf-8") as file:
        text = file.read()
    for topic in topics.CONTRACT:
        assert f"`{topic.name}`" in text
        assert topic.type_name.split("/")[-1] in text
    for kind in topics.EVENT_KINDS:
        assert f"`{kind}`" in text
