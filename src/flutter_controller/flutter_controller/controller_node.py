"""Controller node: runs a :class:`flutter_controller.interface.Controller` on the topic contract.

Each ``/flutter/measurement`` y_k is handed to ``controller.on_measurement(k, y)``; the answer
goes out on ``/flutter/flap_command`` echoing k and naming the controller. The controller is
the one `flutter_controller.builtin.make_controller` resolves from the ``controller``
parameter (``lqg`` default, ``none``, ``velocity``, ``package.module:Class``, or an entry
point), designed for the scenario given by the same scenario parameters as the plant's, so
the node and the offline simulation run the same object. A measurement with step 0 after
others (the plant restarted) resets the controller.

The command's ``header.stamp``: in ``lockstep`` mode the measurement's (simulation) time, so a
run's messages are reproducible bit for bit; in ``realtime`` mode the wall-clock time of the
answer.

ROS parameters: ``controller``, ``controller_options_json`` (JSON object of keyword options
of the controller class), ``mode``, ``command_readers`` (the measurements are subscribed only
once the command publisher has matched this many readers: 1 for the plant, 2 with a recorder),
and the scenario fields (see :mod:`flutter_sim.plant_node`).

Run: ``python -m flutter_controller.controller_node --ros-args --params-file controller.yaml``.
"""
import sys

from flutter_sim.ros_runtime import run_node

# Longest single wait for a measurement [ns]; signals wake it earlier.
WAIT_SLICE_NS = 100_000_000
CONTROLLER_DEFAULTS = {"controller": "lqg", "controller_options_json": "{}", "mode": "lockstep",
                       "command_readers": 1}


def controller_spec(parameters):
    """The `make_controller` spec of the node's ``controller`` and ``controller_options_json``.

    Raises
    ------
    InputError
        If the options are not a JSON object.
    """
    from flutter_sim.errors import parse_json_object

    text = parameters.get("controller_options_json", CONTROLLER_DEFAULTS["controller_options_json"])
    options = parse_json_object(text, "flutter_controller: controller_options_json")
    return dict(options, name=parameters.get("controller", CONTROLLER_DEFAULTS["controller"]))


def make_controller_node(args):
    """Build the controller node (heavy imports here, after ``run_node`` set up signals)."""
    import numpy as np
    from rclpy.node import Node

    from flutter_sim import topics
    from flutter_sim.errors import InputError
    from flutter_sim.plant_node import (
        LOCKSTEP, MODES, SubscriptionWait, lean_node_options, scenario_and_parameters,
    )

    from .builtin import make_controller

    measurement_class = topics.MEASUREMENT.message_class()
    command_class = topics.FLAP_COMMAND.message_class()

    class ControllerNode(Node):
        def __init__(self):
            super().__init__("flutter_controller", automatically_declare_parameters_from_overrides=True,
                             **lean_node_options())
            scenario, options = scenario_and_parameters(self, CONTROLLER_DEFAULTS)
            if options["mode"] not in MODES:
                raise InputError(f"flutter_controller: mode must be one of {', '.join(MODES)}, "
                                 f"got {options['mode']!r}")
            self.sim_time_stamps = options["mode"] == LOCKSTEP
            self.controller = make_controller(controller_spec(options), scenario)
            self.controller.reset()
            self.seen_measurement = False
            self.command = command_class(controller=self.controller.name)
            self.command_readers = int(options["command_readers"])
            self.command_pub = self.create_publisher(
                command_class, topics.FLAP_COMMAND.name, topics.FLAP_COMMAND.qos.to_rclpy())
            self.subscribe_timer = self.create_timer(0.01, self.subscribe_when_readers_matched)

        def subscribe_when_readers_matched(self):
            # DDS matches each writer-reader pair on its own. Subscribing to the measurements
            # only once the command publisher has matched every reader (the plant, the
            # recorder) makes the plant, which waits for this subscription, start no earlier.
            if self.command_pub.get_subscription_count() < self.command_readers:
                return
            self.destroy_timer(self.subscribe_timer)
            subscription = self.create_subscription(measurement_class, topics.MEASUREMENT.name,
                                                    self.on_measurement, topics.MEASUREMENT.qos.to_rclpy())
            self.get_logger().info(f"controller {self.controller.name} ready")
            # From here on the node only answers measurements: it waits for them itself, not
            # through the executor, until a signal ends it.
            with SubscriptionWait(self, subscription) as measurements:
                while True:
                    measurement = measurements.take()
                    if measurement is None:
                        measurements.wait(WAIT_SLICE_NS)
                    else:
                        self.on_measurement(measurement)

        def on_measurement(self, msg):
            if msg.step == 0 and self.seen_measurement:
                self.controller.reset()
            self.seen_measurement = True
            # A fresh array, as the offline simulation hands over: a controller may keep it.
            y = np.array((msg.plunge, msg.pitch, msg.flap))
            command = self.command
            command.step = msg.step
            command.flap_angle = float(self.controller.on_measurement(msg.step, y))
            if self.sim_time_stamps:
                command.header.stamp = msg.header.stamp
            else:
                command.header.stamp = self.get_clock().now().to_msg()
            self.command_pub.publish(command)

    return ControllerNode()


def main():
    sys.exit(run_node(make_controller_node))


if __name__ == "__main__":
    main()
