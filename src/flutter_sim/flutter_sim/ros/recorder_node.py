"""Recorder node: writes the loop's topics into a rosbag2-layout MCAP bag as they arrive.

It subscribes with ``raw=True`` to every recorded topic of :mod:`flutter_sim.topics` and
hands the CDR bytes, the receive time (log time) and the source timestamp (publish time) of
each message to :class:`flutter_sim.recording.BagWriter`. A channel is added when its first
message arrives, with the QoS its publishers actually offer (from the ROS graph).

The messages are taken in batches: a timer every ``take_period_s`` takes everything the
subscriptions hold and writes it in receive-time order; the executor never wakes per message
(the subscriptions are in a callback group it never runs, :class:`~flutter_sim.ros.rclpy_adapter.NeverExecuted`).
In lock-step the loop sends three messages per step, and one executor wake-up per message
cost the recorder more CPU than the plant or the controller spend on a step, on a machine
where the three processes share two cores. The receive time is the middleware's reception
timestamp, so batching does not change what the bag records.

The bag is finalized when the node is destroyed (SIGINT, SIGTERM) and at the scenario's end:
after the plant's ``end`` event the node checks at every take whether it holds as many
measurements, states and commands as the event's detail says were sent (at most
``end_grace_s``), then exits.

In a graph that stays up between runs the recorder starts without a ``bag``; the
``/flutter_recorder/load_world`` service (``LoadWorld``, resource string ``{"bag": DIR,
"custom_data_json": ...}``) opens each run's bag and ``/flutter_recorder/unload_world``
finalizes it, once it holds what the plant's end event announced (at most ``end_grace_s``).
Messages that arrive while no bag is open are dropped.

Only the loop is recorded as the loop (issue 12): every message is taken with its publisher's
GID (:class:`~flutter_sim.ros.rclpy_adapter.PublisherTake`). Events are recorded and obeyed
only from the plant's event writer, pinned as the writers of node ``flutter_plant`` on
``/flutter/events`` when the first event arrives; an event of any other writer (e.g. a forged
``end``) is dropped and counted (``foreign_events``). Flap commands are recorded only from the controller the
plant pinned (``controller_gid`` of its ``controller_pinned`` event, sent right after ``start``); other commands are dropped and
counted (``foreign_commands``, logged at the end).

ROS parameters: ``bag`` (directory to create; empty: wait for load_world), ``custom_data_json`` (JSON object of
scenario parameters stored in the bag), ``ready_file`` (created once every recorded topic has
a matched publisher, so a plant can wait for it before step 0), ``chunk_bytes``,
``flush_period_s`` (a chunk is closed at least this often, so a kill loses little even on slow
topics), ``take_period_s`` (how often the received messages are taken and written),
``end_grace_s``, ``live_port`` (0: off; else every message written to the bag is also served
on ``ws://127.0.0.1:PORT`` over the Foxglove WebSocket protocol, :mod:`flutter_sim.ros.live_view`).

Run: ``python -m flutter_sim.ros.recorder_node --ros-args -p bag:=bags/run``.
"""
import os
import sys
import time

from rclpy.node import Node
from rclpy.serialization import deserialize_message

from flutter_sim import topics
from flutter_sim.ros.common import (
    BAG_WRITE_FAILED_STATUS, RECORDER_DEFAULTS, ShutdownRequested, end_process, lean_node_options, parse_event_detail,
    run_node,
)
from flutter_sim.ros.rclpy_adapter import NeverExecuted, PublisherTake, endpoint_gid

PLANT_NODE_NAME = "flutter_plant"
UNKNOWN_NODE_NAME = "_NODE_NAME_UNKNOWN_"
#: Longest wait for the graph to name the node of a new event writer [s].
NODE_NAME_WAIT_S = 2.0
# Expected count per topic after the end event, from the event's key=value detail.
END_DETAIL_KEYS = {
    topics.MEASUREMENT.name: "measurements",
    topics.STATE.name: "states",
    topics.FLAP_COMMAND.name: "commands_received",
}


class RecorderNode(Node):
    """Records :data:`flutter_sim.topics.RECORDED` into one bag; see the module docstring."""

    def __init__(self, args=()):
        super().__init__("flutter_recorder", **lean_node_options())
        from flutter_sim.errors import InputError, parse_json_object
        from flutter_sim.recording import DEFAULT_CHUNK_BYTES, BagWriter

        bag_dir = self.declare_parameter("bag", "").value
        custom_json = self.declare_parameter("custom_data_json", "{}").value
        self.chunk_bytes = self.declare_parameter("chunk_bytes", DEFAULT_CHUNK_BYTES).value
        flush_period_s = self.declare_parameter("flush_period_s", RECORDER_DEFAULTS["flush_period_s"]).value
        take_period_s = self.declare_parameter("take_period_s", RECORDER_DEFAULTS["take_period_s"]).value
        self.end_grace_s = self.declare_parameter("end_grace_s", RECORDER_DEFAULTS["end_grace_s"]).value
        self.ready_file = self.declare_parameter("ready_file", "").value
        live_port = self.declare_parameter("live_port", RECORDER_DEFAULTS["live_port"]).value
        self.live = None
        if live_port:
            from flutter_sim.ros.live_view import LiveView

            self.live = LiveView(live_port, topics.RECORDED)
        self.event_class = topics.EVENTS.message_class()
        self.expected = None
        self.end_deadline_ns = None
        self.bag = None
        # Without a bag now, the recorder serves run after run (load_world / unload_world).
        self.session = not bag_dir
        if bag_dir:
            self.open_bag(bag_dir, parse_json_object(custom_json, "recorder: custom_data_json"))
        from flutter_msgs.srv import LoadWorld, UnloadWorld

        self.create_service(LoadWorld, topics.RECORDER_LOAD_WORLD.name, self.on_load_world)
        self.create_service(UnloadWorld, topics.RECORDER_UNLOAD_WORLD.name, self.on_unload_world)
        taken_by_timer = NeverExecuted()
        # The deep queue holds what arrives between two takes, with a wide margin.
        self._recorded = [
            (topic, self.create_subscription(topic.message_class(), topic.name, lambda data: None,
                                             topic.qos.with_depth(10000).to_rclpy(),
                                             callback_group=taken_by_timer, raw=True))
            for topic in topics.RECORDED
        ]
        self._takers = [PublisherTake(subscription) for _, subscription in self._recorded]
        self.plant_gids = None          # the plant's event writer, pinned at its first event
        self._foreign_gids = set()
        self.controller_gids = None     # from the plant's controller_pinned event
        self._commands_before_start = []
        self.foreign_commands = 0
        self.foreign_events = 0
        self.progress = topics.RECORDER_PROGRESS.message_class()()
        self.progress_pub = self.create_publisher(type(self.progress), topics.RECORDER_PROGRESS.name,
                                                  topics.RECORDER_PROGRESS.qos.to_rclpy())
        self.measurements_written = 0
        self.create_timer(take_period_s, lambda: self._guarded(self._take_and_report))
        self.create_timer(flush_period_s, lambda: self.bag is not None and self._guarded(self.bag.flush))
        if self.ready_file:
            self.ready_timer = self.create_timer(0.002, self._check_ready)
        # cpu_affinity "auto" (flutter_sim.ros.realtime.loop_cpus) puts it off the loop's CPU.
        from flutter_sim.ros.realtime import loop_cpus, pin_threads

        pin_threads(loop_cpus(self.declare_parameter("cpu_affinity", RECORDER_DEFAULTS["cpu_affinity"]).value,
                              "recorder"))

    def open_bag(self, bag_dir, custom_data):
        from flutter_sim.recording import BagWriter

        self.bag = BagWriter(bag_dir, custom_data=custom_data, chunk_bytes=self.chunk_bytes)
        self.expected = self.end_deadline_ns = None
        self.controller_gids, self._commands_before_start = None, []
        self.measurements_written = 0
        self.get_logger().info(f"recording into {self.bag.path}")

    def _guarded(self, write):
        """Run a write to the bag; a file-system error (disk full, ...) ends the node with one
        line and :data:`BAG_WRITE_FAILED_STATUS`, leaving the bag cut after its last chunk."""
        try:
            write()
        except OSError as exc:
            bag, self.bag = self.bag, None
            if bag is not None:
                bag.abandon()
            print(f"flutter_recorder: error: bag {bag.path if bag else ''}: {exc.strerror or exc}; the bag is cut "
                  f"after its last complete chunk ('flutter bag repair BAG -o OTHER_DIR' finalizes a copy)",
                  file=sys.stderr, flush=True)
            raise ShutdownRequested(BAG_WRITE_FAILED_STATUS) from None

    def close_bag(self):
        if self.bag is not None:
            self._guarded(self._close_bag)

    def _close_bag(self):
        if self.bag is not None:
            self._take_all_quietly()
            if self.foreign_commands or self.foreign_events:
                self.get_logger().warning(f"not recorded: {self.foreign_commands} commands of publishers other "
                                          f"than the pinned controller, {self.foreign_events} events of "
                                          f"writers other than the plant")
            self.bag.close()
            self.bag = None

    def _check_ready(self):
        # Every recorded topic has a matched publisher: nothing the graph sends is lost.
        if all(sub.get_publisher_count() >= 1 for _, sub in self._recorded):
            self.destroy_timer(self.ready_timer)
            with open(self.ready_file + ".tmp", "w", encoding="utf-8") as file:
                file.write("ready\n")
            os.replace(self.ready_file + ".tmp", self.ready_file)

    def _take_and_report(self):
        """The take timer: write what arrived, then tell the plant how far the bag is (it paces
        a lock-step run by it; not from the clean-up, whose context may be gone)."""
        self._take_all()
        if self.measurements_written != self.progress.data:
            self.progress.data = self.measurements_written
            self.progress_pub.publish(self.progress)

    def _take_all(self):
        """Take every message the subscriptions hold; write them in receive-time order."""
        batch = []
        for (topic, _), taker in zip(self._recorded, self._takers):
            while (taken := taker.take()) is not None:
                data, gid, received_ns, sent_ns = taken
                batch.append((received_ns, sent_ns, topic, data, gid))
        if self.bag is None:
            return  # between the runs of a graph that stays up
        batch.sort(key=lambda message: message[0])
        for message in batch:
            received_ns, sent_ns, topic, data, gid = message
            if topic is topics.FLAP_COMMAND:
                if self.controller_gids is None:
                    self._commands_before_start.append(message)
                    continue
                if gid not in self.controller_gids:
                    self.foreign_commands += 1
                    continue
            if topic is topics.EVENTS and not self._from_plant(gid):
                self.foreign_events += 1   # e.g. a forged end: neither recorded nor obeyed
                continue
            self._write(topic, data, received_ns, sent_ns)
            if topic is topics.EVENTS:
                self._on_event(deserialize_message(data, self.event_class))
        if self.expected is not None:
            self._check_complete()

    def _write(self, topic, data, received_ns, sent_ns):
        if not self.bag.has_topic(topic.name):
            self.bag.add_topic(topic.name, topic.type_name, self._offered_qos(topic))
        self.bag.write(topic.name, data, received_ns, sent_ns)
        if topic is topics.MEASUREMENT:
            self.measurements_written += 1
        if self.live is not None:
            self.live.forward(topic.name, data, received_ns)

    def _offered_qos(self, topic):
        # What rosbag2 records: the QoS of the publishers as the graph reports them.
        offered = [topics.rclpy_qos_to_rosbag2(info.qos_profile)
                   for info in self.get_publishers_info_by_topic(topic.name)]
        return offered or [topic.qos.to_rosbag2()]

    def _from_plant(self, gid):
        """Whether an event's writer is the plant's (pinned by node name when first seen)."""
        if self.plant_gids is None:
            self.plant_gids = set()
        if gid in self.plant_gids:
            return True
        if gid in self._foreign_gids:
            return False
        # The writer's node name comes with the participant's discovery data, which may lag its
        # first sample: the graph cache is filled by the middleware's thread, so poll it a while.
        deadline = time.monotonic() + NODE_NAME_WAIT_S
        while True:
            names = {endpoint_gid(info): info.node_name for info in self.get_publishers_info_by_topic(topics.EVENTS.name)}
            name = names.get(gid, UNKNOWN_NODE_NAME)
            if name != UNKNOWN_NODE_NAME or time.monotonic() > deadline:
                break
            time.sleep(0.001)
        if name == PLANT_NODE_NAME and not self.plant_gids:
            self.plant_gids.add(gid)
            return True
        self._foreign_gids.add(gid)
        return False

    def _on_event(self, event):
        if event.kind == topics.EVENT_CONTROLLER_PINNED:
            self._on_start(parse_event_detail(event.detail))
            return
        if event.kind != topics.EVENT_END:
            return
        detail = parse_event_detail(event.detail)
        self.expected = {name: int(detail.get(key, 0)) for name, key in END_DETAIL_KEYS.items()}
        self.end_deadline_ns = self.get_clock().now().nanoseconds + int(self.end_grace_s * 1e9)

    def _on_start(self, detail):
        # The plant names the controller it pinned; commands that came before are sorted now.
        self.controller_gids = {bytes.fromhex(gid) for gid in detail.get("controller_gid", "").split(",")
                                if gid and gid != "none"} or None
        waiting, self._commands_before_start = self._commands_before_start, []
        for received_ns, sent_ns, topic, data, gid in waiting:
            if self.controller_gids is None or gid in self.controller_gids:
                self._write(topic, data, received_ns, sent_ns)
            else:
                self.foreign_commands += 1

    def _missing(self):
        """``{topic: count}`` the end event announced and the bag does not hold (yet)."""
        counts = {name: self.bag.topic_message_count(name) for name in self.expected}
        return {name: self.expected[name] - counts[name] for name in self.expected if counts[name] < self.expected[name]}

    def _end_reached(self):
        """After the end event: everything it announced is here, or the grace time is over."""
        return self.expected is not None and (
            not self._missing() or self.get_clock().now().nanoseconds > self.end_deadline_ns)

    def _check_complete(self):
        if self.session or not self._end_reached():
            return
        missing = self._missing()
        raise ShutdownRequested(0, "scenario ended" + (f"; missing {missing}" if missing else ""))

    def on_load_world(self, request, response):
        from flutter_msgs.msg import Result

        from flutter_sim.errors import InputError, parse_json_object
        from flutter_sim.ros.common import load_world_request

        mapping = load_world_request(request, response, "flutter_recorder")
        if mapping is None:
            return response
        try:
            if not isinstance(mapping.get("bag"), str) or not mapping["bag"]:
                raise InputError("flutter_recorder: load_world needs 'bag' (bag directory to create)")
            self.close_bag()
            self.open_bag(mapping["bag"], parse_json_object(mapping.get("custom_data_json", "{}"),
                                                            "recorder: custom_data_json"))
        except (InputError, OSError) as exc:
            response.result.result, response.result.error_message = response.RESOURCE_PARSE_ERROR, str(exc)
            return response
        response.world.name = response.world.uri = self.bag.path
        response.result.result = Result.OK
        return response

    def on_unload_world(self, request, response):
        from flutter_msgs.msg import Result

        if self.bag is None:
            response.result.result = response.NO_WORLD_LOADED
            return response
        # Take until the bag holds what the run's end event announced (a run cut short, with
        # no end event, keeps what is there after the grace time).
        give_up_ns = self.get_clock().now().nanoseconds + int(self.end_grace_s * 1e9)
        while not self._end_reached() and self.get_clock().now().nanoseconds < give_up_ns:
            self._take_all()
            time.sleep(0.001)
        missing = self._missing() if self.expected is not None else {}
        self.close_bag()
        response.result.result = Result.OK
        response.result.error_message = f"missing {missing}" if missing else ""
        return response

    def destroy_node(self):
        try:
            self.close_bag()
        except ShutdownRequested:
            pass  # the one line is out; the node is going anyway
        if self.live is not None:
            self.live.close()
        super().destroy_node()

    def _take_all_quietly(self):
        # What arrived since the last take; the end check must not raise during clean-up.
        expected, self.expected = self.expected, None
        self._take_all()
        self.expected = expected


def main():
    end_process(run_node(RecorderNode))


if __name__ == "__main__":
    main()
