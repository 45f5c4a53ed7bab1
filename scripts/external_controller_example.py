#!/usr/bin/env python3
"""An external flap controller that honours the topic contract (docs/topic-contract.md).

It uses nothing of the project but the flutter_msgs interface: rclpy subscribes to
/flutter/measurement and publishes one /flutter/flap_command per measurement, echoing its step.
The law is pitch-rate feedback, beta_c = gain * d alpha / dt, the rate taken as the finite
difference of the measured pitch over the measurements' time stamps. A trailing-edge-down flap
pitches the section nose down, so a positive gain opposes the pitch rate.

Run it in place of the controller node:
    scripts/flutter launch --external-controller "python scripts/external_controller_example.py --gain 0.002"
"""
import argparse
import signal

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from flutter_msgs.msg import AeroelasticMeasurement, FlapCommand

# The contract's loop QoS.
LOOP_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100, reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.VOLATILE)


class PitchRateFeedback(Node):
    def __init__(self, gain_s, command_readers):
        super().__init__("external_controller")
        self.gain_s = gain_s
        self.command_readers = command_readers
        self.previous = None  # (time [s], pitch [rad]) of the last measurement
        self.command = FlapCommand(controller="external_pitch_rate")
        self.publisher = self.create_publisher(FlapCommand, "/flutter/flap_command", LOOP_QOS)
        self.subscribe_timer = self.create_timer(0.01, self.subscribe_when_readers_matched)

    def subscribe_when_readers_matched(self):
        # The plant starts once this subscription exists; creating it only after the command
        # publisher has matched the plant and the recorder means no command misses the bag.
        if self.publisher.get_subscription_count() < self.command_readers:
            return
        self.destroy_timer(self.subscribe_timer)
        self.create_subscription(AeroelasticMeasurement, "/flutter/measurement", self.on_measurement, LOOP_QOS)

    def on_measurement(self, msg):
        time_s = msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec
        rate = 0.0
        if msg.step > 0 and self.previous is not None and time_s > self.previous[0]:
            rate = (msg.pitch - self.previous[1]) / (time_s - self.previous[0])
        self.previous = (time_s, msg.pitch)
        self.command.header.stamp = msg.header.stamp
        self.command.step = msg.step
        self.command.flap_angle = self.gain_s * rate
        self.publisher.publish(self.command)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--gain", type=float, default=0.002,
                        help="flap angle per pitch rate [s] (rad per rad/s; default 0.002)")
    parser.add_argument("--command-readers", type=int, default=2,
                        help="readers of the commands to wait for before subscribing (default 2: the "
                        "plant and the recorder that flutter launch runs)")
    args, ros_args = parser.parse_known_args()

    def stop(signum, frame):
        raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, stop)  # rclpy's own handlers chain to this one
    rclpy.init(args=ros_args)
    node = PitchRateFeedback(args.gain, args.command_readers)
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    main()
