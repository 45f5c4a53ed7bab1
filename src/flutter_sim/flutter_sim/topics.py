"""Topic contract of the flutter loop: names, message types and QoS, in one place.

Every node, the recorder, the tests and ``docs/topic-contract.md`` take the topic names and
QoS from here. The QoS is described by plain data (:class:`QosSpec`) so that this module
imports without ROS; :meth:`QosSpec.to_rclpy` builds the rclpy profile when a node needs it.

The loop topics (measurement, flap command, state) are RELIABLE so that a lock-step run
loses nothing; events are RELIABLE and TRANSIENT_LOCAL so that a late subscriber still gets
the scenario's ``start`` event.
"""
from dataclasses import dataclass, replace
import importlib

# rosbag2 writes an infinite QoS duration as this (sec, nsec) pair (RMW_DURATION_INFINITE).
INFINITE_DURATION = {"sec": 9223372036, "nsec": 854775807}


@dataclass(frozen=True)
class QosSpec:
    """QoS of one topic, as the publisher offers it.

    Parameters
    ----------
    reliability : {"reliable", "best_effort"}
    durability : {"volatile", "transient_local"}
    depth : int
        History depth (KEEP_LAST), messages.
    """

    reliability: str
    durability: str
    depth: int

    def with_depth(self, depth):
        """The same QoS with another history depth (e.g. a recorder's deeper queue)."""
        return replace(self, depth=depth)

    def to_rclpy(self):
        """The rclpy ``QoSProfile`` of this spec (imports rclpy)."""
        from rclpy.qos import (
            DurabilityPolicy, HistoryPolicy, LivelinessPolicy, QoSProfile, ReliabilityPolicy,
        )

        return QoSProfile(
            history=HistoryPolicy.KEEP_LAST,
            depth=self.depth,
            reliability=ReliabilityPolicy[self.reliability.upper()],
            durability=DurabilityPolicy[self.durability.upper()],
            liveliness=LivelinessPolicy.AUTOMATIC,
        )

    def to_rosbag2(self):
        """This QoS as one entry of rosbag2's ``offered_qos_profiles`` (metadata version 9)."""
        return {
            "history": "keep_last",
            "depth": self.depth,
            "reliability": self.reliability,
            "durability": self.durability,
            "deadline": dict(INFINITE_DURATION),
            "lifespan": dict(INFINITE_DURATION),
            "liveliness": "automatic",
            "liveliness_lease_duration": dict(INFINITE_DURATION),
            "avoid_ros_namespace_conventions": False,
        }


def rclpy_qos_to_rosbag2(profile):
    """An rclpy ``QoSProfile`` (e.g. from ``get_publishers_info_by_topic``) as a rosbag2 entry.

    Parameters
    ----------
    profile : rclpy.qos.QoSProfile

    Returns
    -------
    dict
        rosbag2 version-9 layout: policies as lower-case names, durations as sec/nsec.
    """

    def duration(value):
        nanoseconds = value.nanoseconds
        if nanoseconds <= 0 or nanoseconds >= 9223372036854775807:
            return dict(INFINITE_DURATION)
        return {"sec": nanoseconds // 1_000_000_000, "nsec": nanoseconds % 1_000_000_000}

    return {
        "history": profile.history.name.lower(),
        "depth": int(profile.depth),
        "reliability": profile.reliability.name.lower(),
        "durability": profile.durability.name.lower(),
        "deadline": duration(profile.deadline),
        "lifespan": duration(profile.lifespan),
        "liveliness": profile.liveliness.name.lower(),
        "liveliness_lease_duration": duration(profile.liveliness_lease_duration),
        "avoid_ros_namespace_conventions": bool(profile.avoid_ros_namespace_conventions),
    }


@dataclass(frozen=True)
class Topic:
    """One topic of the contract.

    Parameters
    ----------
    name : str
        Absolute topic name.
    type_name : str
        ROS 2 type, ``pkg/msg/Type``.
    qos : QosSpec
        QoS the publisher offers and the subscribers request.
    recorded : bool
        Whether the recorder writes it into the bag.
    """

    name: str
    type_name: str
    qos: QosSpec
    recorded: bool = True

    def message_class(self):
        """The generated Python message class (imports the interface package)."""
        package, _, type_ = self.type_name.split("/")
        return getattr(importlib.import_module(f"{package}.msg"), type_)


# Deep enough that a recorder descheduled for a while (two cores, three processes) loses
# nothing of a lock-step run: the writer keeps the last 1000 samples (about 0.5 s of steps).
LOOP_QOS = QosSpec(reliability="reliable", durability="volatile", depth=1000)

MEASUREMENT = Topic("/flutter/measurement", "flutter_msgs/msg/AeroelasticMeasurement", LOOP_QOS)
FLAP_COMMAND = Topic("/flutter/flap_command", "flutter_msgs/msg/FlapCommand", LOOP_QOS)
STATE = Topic("/flutter/state", "flutter_msgs/msg/AeroelasticState", LOOP_QOS)
EVENTS = Topic(
    "/flutter/events",
    "flutter_msgs/msg/ScenarioEvent",
    QosSpec(reliability="reliable", durability="transient_local", depth=1000),
)
# Lock-step only; the step counter in every message already carries the time, so the bag
# does not repeat it.
CLOCK = Topic(
    "/clock",
    "rosgraph_msgs/msg/Clock",
    QosSpec(reliability="reliable", durability="volatile", depth=10),
    recorded=False,
)

# The recorder's progress: how many measurements of the open bag it has written. The plant
# paces a lock-step run by it (at most RECORDER_LAG_STEPS ahead), so a recorder that gets
# less CPU than the loop loses nothing; only the latest value counts.
RECORDER_PROGRESS = Topic(
    "/flutter/recorder_progress",
    "std_msgs/msg/UInt64",
    QosSpec(reliability="reliable", durability="volatile", depth=1),
    recorded=False,
)
#: Steps the lock-step plant may run ahead of the recorder's written measurements: well inside
#: the writers' history (LOOP_QOS depth), so no sample is dropped before the recorder has it.
RECORDER_LAG_STEPS = LOOP_QOS.depth // 2

CONTRACT = (MEASUREMENT, FLAP_COMMAND, STATE, EVENTS, CLOCK, RECORDER_PROGRESS)
RECORDED = tuple(topic for topic in CONTRACT if topic.recorded)

# ScenarioEvent.kind values the plant publishes.
EVENT_START = "start"
EVENT_PERTURBATION = "perturbation"
EVENT_COMMAND_REJECTED = "command_rejected"
EVENT_MISSED_STEP = "missed_step"
EVENT_COMMAND_LIMITED = "command_limited"
EVENT_CONTROLLER_LOST = "controller_lost"
EVENT_CONTROLLER_PINNED = "controller_pinned"
EVENT_END = "end"
EVENT_RESET = "reset"
EVENT_KINDS = (EVENT_START, EVENT_PERTURBATION, EVENT_COMMAND_REJECTED, EVENT_MISSED_STEP, EVENT_COMMAND_LIMITED,
               EVENT_CONTROLLER_LOST, EVENT_CONTROLLER_PINNED, EVENT_END, EVENT_RESET)




@dataclass(frozen=True)
class Service:
    """One simulation service of the plant (ROS 2 ``simulation_interfaces`` names and fields).

    Parameters
    ----------
    name : str
        Absolute service name.
    type_name : str
        ``pkg/srv/Type``.
    """

    name: str
    type_name: str

    def service_class(self):
        """The generated Python service class (imports the interface package)."""
        package, _, type_ = self.type_name.split("/")
        return getattr(importlib.import_module(f"{package}.srv"), type_)


RESET_SIMULATION = Service("/flutter/reset_simulation", "flutter_msgs/srv/ResetSimulation")
STEP_SIMULATION = Service("/flutter/step_simulation", "flutter_msgs/srv/StepSimulation")
GET_SIMULATION_STATE = Service("/flutter/get_simulation_state", "flutter_msgs/srv/GetSimulationState")
SET_SIMULATION_STATE = Service("/flutter/set_simulation_state", "flutter_msgs/srv/SetSimulationState")
GET_SIMULATOR_FEATURES = Service("/flutter/get_simulator_features", "flutter_msgs/srv/GetSimulatorFeatures")
LOAD_WORLD = Service("/flutter/load_world", "flutter_msgs/srv/LoadWorld")
SERVICES = (RESET_SIMULATION, STEP_SIMULATION, GET_SIMULATION_STATE, SET_SIMULATION_STATE, GET_SIMULATOR_FEATURES,
            LOAD_WORLD)
# A graph that stays up between runs loads each run into the controller and the recorder too.
CONTROLLER_LOAD_WORLD = Service("/flutter_controller/load_world", "flutter_msgs/srv/LoadWorld")
RECORDER_LOAD_WORLD = Service("/flutter_recorder/load_world", "flutter_msgs/srv/LoadWorld")
RECORDER_UNLOAD_WORLD = Service("/flutter_recorder/unload_world", "flutter_msgs/srv/UnloadWorld")


def topic_by_name(name):
    """The contract topic called ``name``.

    Raises
    ------
    KeyError
        If ``name`` is not a topic of the contract.
    """
    for topic in CONTRACT:
        if topic.name == name:
            return topic
    raise KeyError(name)
