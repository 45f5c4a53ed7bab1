"""Plant node: the sampled aeroelastic plant of a scenario, stepped over DDS.

A thin adapter around :func:`flutter_sim.scenario.build_plant` and
:class:`flutter_sim.plant.DiscretePlant`, running DESIGN.md's "One step of the loop": at step
k it publishes the measurement y_k (``/flutter/measurement``, noisy), the truth x_k
(``/flutter/state``) and, in lock-step mode, ``/clock`` = k dt; the controller answers with a
``FlapCommand`` echoing k; the plant applies it over [k, k+1] (``DiscretePlant.step``: actuator
limits, process noise). After ``n_steps`` steps it publishes the ``end`` event and exits.

Modes
    ``lockstep`` (default): step k+1 is integrated as soon as the command answering k arrives,
    so the run is deterministic and as fast as the graph allows. If none arrives within
    ``step_timeout_s`` (or no controller is connected at all), the last valid command is held,
    the step is counted as missed and a ``missed_step`` event is published.
    ``realtime``: a wall-clock timer steps the plant every ``dt_s``; the latest valid command
    is applied; a step whose command has not arrived by the next tick is a missed deadline
    (counted, ``missed_step`` event).

A command that is not finite, or answers a step not measured yet, is rejected: the last valid
command is held, the rejection is counted and a ``command_rejected`` event is published. A
non-finite answer to the current step still completes it (in lock-step). An answer to a step
already completed (missed, or answered before) is counted as late; lock-step ignores it,
real-time applies it if it is the newest valid command received.

Before step 0 the plant waits (at most ``discovery_timeout_s``) until the controller
(``wait_for_controller``) and the recorder (``wait_for_recorder``) have matched its topics and
the file ``wait_for_file`` exists (the launcher names the recorder's ``ready_file``, written
once the recorder has matched every publisher, the controller's included), then
``start_settle_s`` more, for the far side of each match.

ROS parameters: every field of :class:`flutter_sim.scenario.Scenario` (``preset``, ``flap``,
``speed_ratio``, ``duration_s``, ...; unset ones take the scenario defaults) and ``mode``,
``step_timeout_s``, ``discovery_timeout_s``, ``wait_for_controller``, ``wait_for_recorder``,
``wait_for_file``, ``start_settle_s``,
``summary_file`` (JSON summary written at the end: steps, missed steps, rejected commands,
wall time, measurement-to-command latency percentiles). A YAML file in the
``ros__parameters`` layout is loaded with ``--ros-args --params-file FILE``.

Run: ``python -m flutter_sim.plant_node --ros-args --params-file plant.yaml``.
"""
import sys

from flutter_sim.ros_runtime import ShutdownRequested, run_node

LOCKSTEP = "lockstep"
REALTIME = "realtime"
MODES = (LOCKSTEP, REALTIME)
PLANT_DEFAULTS = {
    "mode": LOCKSTEP,
    "step_timeout_s": 1.0,
    "discovery_timeout_s": 30.0,
    "wait_for_controller": True,
    "wait_for_recorder": False,
    "wait_for_file": "",
    "start_settle_s": 0.25,
    "summary_file": "",
}
# Parameters every rclpy node may carry.
_ROS_PARAMETERS = ("use_sim_time", "start_type_description_service")


def lean_node_options():
    """Keyword arguments of ``rclpy.node.Node`` for the loop's nodes: no parameter services and
    no type-description service, so the executor's wait set holds only what the loop uses."""
    from rclpy.parameter import Parameter

    return {"start_parameter_services": False,
            "parameter_overrides": [Parameter("start_type_description_service", value=False)]}


class SubscriptionWait:
    """Wait for one subscription's messages outside the executor (the loop nodes' hot path).

    ``SingleThreadedExecutor`` rebuilds, in Python, a wait set of every entity of the node (the
    timers, each publisher's and subscription's event handlers) for every message; on the
    lock-step loop that costs more than the step itself. This wait set is built once and
    holds only the subscription and the signal guard condition, so SIGINT/SIGTERM still wake
    it and the signal handlers of :func:`flutter_sim.ros_runtime.run_node` end the node.
    Use it from inside a callback (the executor is blocked meanwhile), as a context manager.

    Parameters
    ----------
    node : rclpy.node.Node
    subscription : rclpy.subscription.Subscription
        A subscription of `node`.
    """

    def __init__(self, node, subscription):
        from contextlib import ExitStack

        from rclpy.impl.implementation_singleton import rclpy_implementation
        from rclpy.signals import SignalHandlerGuardCondition

        self.subscription = subscription
        self.context = node.context
        self._signal_guard = SignalHandlerGuardCondition(node.context)
        self._handles = ExitStack()
        for handle in (subscription.handle, self._signal_guard.handle, node.context.handle):
            self._handles.enter_context(handle)
        self._wait_set = rclpy_implementation.WaitSet(1, 1, 0, 0, 0, 0, node.context.handle)

    def take(self):
        """The next message of the subscription, or None if none is there."""
        taken = self.subscription.handle.take_message(self.subscription.msg_type, self.subscription.raw)
        return None if taken is None else taken[0]

    def wait(self, timeout_ns):
        """Block until a message is ready, a signal arrives or `timeout_ns` [ns] pass.

        Returns
        -------
        bool
            Whether a message is ready.

        Raises
        ------
        rclpy.executors.ExternalShutdownException
            If the context was shut down meanwhile (as the executor's spin does).
        """
        from rclpy.executors import ExternalShutdownException

        wait_set = self._wait_set
        wait_set.clear_entities()
        wait_set.add_subscription(self.subscription.handle)
        wait_set.add_guard_condition(self._signal_guard.handle)
        wait_set.wait(timeout_ns)
        if not self.context.ok():
            raise ExternalShutdownException()
        return bool(wait_set.get_ready_entities("subscription"))

    def close(self):
        self._handles.close()
        self._signal_guard.destroy()

    def __enter__(self):
        return self

    def __exit__(self, *exc_info):
        self.close()


def scenario_and_parameters(node, defaults):
    """Read a node's scenario and its own parameters.

    The node must be created with ``automatically_declare_parameters_from_overrides=True``.

    Parameters
    ----------
    node : rclpy.node.Node
    defaults : dict
        The node's own parameters and their defaults (declared if not given).

    Returns
    -------
    scenario : flutter_sim.scenario.Scenario
        From the parameters named like its fields.
    own : dict
        Values of the parameters in `defaults`.

    Raises
    ------
    InputError
        For an unknown parameter or an invalid scenario.
    """
    from dataclasses import fields

    from flutter_sim.errors import InputError
    from flutter_sim.scenario import Scenario

    scenario_keys = {field.name for field in fields(Scenario)}
    given = {name: parameter.value for name, parameter in node.get_parameters_by_prefix("").items()}
    unknown = sorted(set(given) - scenario_keys - set(defaults) - set(_ROS_PARAMETERS))
    if unknown:
        raise InputError(f"{node.get_name()}: unknown parameter {unknown[0]!r}; known: "
                         f"{', '.join(sorted(scenario_keys | set(defaults)))}")
    own = {}
    for name, default in defaults.items():
        if name not in given:
            node.declare_parameter(name, default)
        own[name] = node.get_parameter(name).value
    mapping = {name: value for name, value in given.items() if name in scenario_keys}
    return Scenario.from_mapping(mapping, source=f"{node.get_name()} parameters"), own


def _percentiles_us(latencies_ns):
    import numpy as np

    if not latencies_ns:
        return {"p50": None, "p99": None, "max": None}
    values = np.asarray(latencies_ns, dtype=float) / 1e3
    return {"p50": float(np.percentile(values, 50)), "p99": float(np.percentile(values, 99)),
            "max": float(values.max())}


def make_plant_node(args):
    """Build the plant node (heavy imports here, after ``run_node`` set up signals)."""
    import json
    import math
    import os
    import time

    from rclpy.duration import Duration
    from rclpy.node import Node

    from flutter_sim import topics
    from flutter_sim.errors import InputError
    from flutter_sim.scenario import build_plant, plant_speed

    measurement_class = topics.MEASUREMENT.message_class()
    state_class = topics.STATE.message_class()
    command_class = topics.FLAP_COMMAND.message_class()
    event_class = topics.EVENTS.message_class()
    clock_class = topics.CLOCK.message_class()

    class PlantNode(Node):
        def __init__(self):
            super().__init__("flutter_plant", automatically_declare_parameters_from_overrides=True,
                             **lean_node_options())
            self.scenario, options = scenario_and_parameters(self, PLANT_DEFAULTS)
            self.mode = options["mode"]
            if self.mode not in MODES:
                raise InputError(f"flutter_plant: mode must be one of {', '.join(MODES)}, got {self.mode!r}")
            self.step_timeout_ns = int(float(options["step_timeout_s"]) * 1e9)
            self.discovery_timeout_s = float(options["discovery_timeout_s"])
            self.wait_for_controller = bool(options["wait_for_controller"])
            self.wait_for_recorder = bool(options["wait_for_recorder"])
            self.wait_for_file = options["wait_for_file"]
            self.start_settle_s = float(options["start_settle_s"])
            self.peers_ready_since = None
            self.summary_file = options["summary_file"]

            self.plant = build_plant(self.scenario)
            self.v_star = float(plant_speed(self.scenario))
            self.n_steps = self.scenario.n_steps
            self.dt_ns = int(round(self.scenario.dt_s * 1e9))

            self.measurement_pub = self.create_publisher(
                measurement_class, topics.MEASUREMENT.name, topics.MEASUREMENT.qos.to_rclpy())
            self.state_pub = self.create_publisher(state_class, topics.STATE.name, topics.STATE.qos.to_rclpy())
            self.event_pub = self.create_publisher(event_class, topics.EVENTS.name, topics.EVENTS.qos.to_rclpy())
            self.clock_pub = (self.create_publisher(clock_class, topics.CLOCK.name, topics.CLOCK.qos.to_rclpy())
                              if self.mode == LOCKSTEP else None)
            self.command_sub = self.create_subscription(
                command_class, topics.FLAP_COMMAND.name, self.on_command, topics.FLAP_COMMAND.qos.to_rclpy())

            # Preallocated messages: per step only the numbers change.
            self.measurement = measurement_class()
            self.state = state_class()
            self.state.reduced_velocity = self.v_star
            self.clock = clock_class()

            self.k = 0                    # step whose measurement is out, awaiting its command
            self.answered = -1            # last step a command (valid or rejected) answered
            self.command = 0.0            # last valid command [rad] ...
            self.command_step = -1        # ... and the step it answered
            self.missed_steps = 0
            self.rejected_commands = 0
            self.commands_received = 0
            self.late_commands = 0
            self.overruns = 0
            self.sent_ns = [0] * self.n_steps   # wall time each measurement was published
            self.latencies_ns = []
            self.started = False
            self.loop_start = None
            self.discovery_deadline = time.monotonic() + self.discovery_timeout_s
            self.discovery_timer = self.create_timer(0.01, self.wait_for_peers)
            self.step_deadline_ns = None

        # -- start -------------------------------------------------------------------------
        def peers_ready(self):
            measurement_readers = int(self.wait_for_controller) + int(self.wait_for_recorder)
            return (self.measurement_pub.get_subscription_count() >= measurement_readers
                    and (not self.wait_for_controller or self.command_sub.get_publisher_count() >= 1)
                    and (not self.wait_for_recorder
                         or (self.state_pub.get_subscription_count() >= 1
                             and self.event_pub.get_subscription_count() >= 1
                             and self.count_subscribers(topics.FLAP_COMMAND.name) >= 2))
                    and (not self.wait_for_file or os.path.exists(self.wait_for_file)))

        def wait_for_peers(self):
            now = time.monotonic()
            if not self.peers_ready():
                self.peers_ready_since = None
                if now > self.discovery_deadline:
                    raise InputError(
                        f"flutter_plant: peers not discovered within {self.discovery_timeout_s:g} s "
                        f"(measurement readers {self.measurement_pub.get_subscription_count()}, "
                        f"command writers {self.command_sub.get_publisher_count()})")
                return
            # The counts are this side's view of each match; the other side (e.g. the
            # controller's reader of the measurements) completes its half a moment later.
            if self.peers_ready_since is None:
                self.peers_ready_since = now
            if now - self.peers_ready_since < self.start_settle_s:
                return
            self.destroy_timer(self.discovery_timer)
            self.start()

        def start(self):
            self.started = True
            self.publish_event(topics.EVENT_START, 0,
                               f"steps={self.n_steps} mode={self.mode} v_star={self.v_star!r} "
                               f"flap={self.scenario.flap} seed={self.scenario.seed}")
            self.loop_start = time.monotonic()
            self.publish_step()
            if self.mode == LOCKSTEP:
                self.run_lockstep()
            else:
                # The timer only requests the step; the executor handles ready subscriptions
                # before guard conditions, so every command that has arrived by the tick is
                # taken before the step is integrated.
                self.step_guard = self.create_guard_condition(self.realtime_step)
                self.step_requested = False
                self.loop_timer = self.create_timer(self.scenario.dt_s, self.realtime_tick)

        # -- one step ----------------------------------------------------------------------
        def stamp(self, time_msg, k):
            """Set a builtin_interfaces/Time to the simulation time k dt."""
            time_msg.sec, time_msg.nanosec = divmod(k * self.dt_ns, 1_000_000_000)

        def publish_step(self):
            k = self.k
            if k == self.plant.perturbation_step and self.scenario.pitch_rate_deg_s != 0.0:
                self.publish_event(topics.EVENT_PERTURBATION, k,
                                   f"pitch_rate_deg_s={self.scenario.pitch_rate_deg_s!r}")
            if self.clock_pub is not None:
                self.stamp(self.clock.clock, k)
                self.clock_pub.publish(self.clock)
            # The measurement first: it is on the loop's critical path, the truth is not.
            measurement = self.measurement
            if self.mode == LOCKSTEP:
                self.stamp(measurement.header.stamp, k)
            else:  # flutter_msgs: real-time samples carry the wall-clock time
                measurement.header.stamp = self.get_clock().now().to_msg()
            measurement.step = k
            measurement.plunge, measurement.pitch, measurement.flap = self.plant.measure().tolist()
            self.sent_ns[k] = time.monotonic_ns()
            self.measurement_pub.publish(measurement)
            self.step_deadline_ns = self.sent_ns[k] + self.step_timeout_ns
            truth = self.plant.truth()
            state = self.state
            state.header.stamp = measurement.header.stamp
            state.step = k
            state.structural_state = truth["structural_state"].tolist()
            state.aero_state = truth["aero_state"].tolist()
            state.cl, state.cm, state.c_beta = truth["cl"], truth["cm"], truth["c_beta"]
            self.state_pub.publish(state)

        def advance(self):
            """Apply the held command over [k, k+1]; publish step k+1 or end the scenario."""
            self.plant.step(self.command)
            self.k += 1
            if self.k < self.n_steps:
                self.publish_step()
            else:
                self.finish()

        def on_command(self, msg):
            now_ns = time.monotonic_ns()
            if not self.started:
                return
            self.commands_received += 1
            step = msg.step
            if step > self.k:
                self.reject(msg, f"answers step {step} not yet measured (at {self.k})")
                return
            self.latencies_ns.append(now_ns - self.sent_ns[step])
            if step <= self.answered:
                # Late (its step was missed) or repeated. Real time applies the newest command
                # it has; lock-step keeps the run deterministic and ignores it.
                self.late_commands += 1
                if self.mode == REALTIME and step > self.command_step and math.isfinite(msg.flap_angle):
                    self.command, self.command_step = msg.flap_angle, step
                return
            self.answered = step
            if math.isfinite(msg.flap_angle):
                self.command, self.command_step = msg.flap_angle, step
            else:
                self.reject(msg, "not finite")
            if self.mode == LOCKSTEP:
                self.advance()

        def reject(self, msg, reason):
            self.rejected_commands += 1
            self.publish_event(topics.EVENT_COMMAND_REJECTED, self.k,
                               f"step={msg.step} flap_angle={msg.flap_angle!r} reason={reason.replace(' ', '_')}")

        def run_lockstep(self):
            """The lock-step loop, from step 0 until :meth:`finish` ends the node.

            It runs inside the start callback and waits for the commands itself
            (:class:`SubscriptionWait`), not through the executor.
            """
            poll_ns = int(min(0.01, self.step_timeout_ns / 4e9) * 1e9)
            with SubscriptionWait(self, self.command_sub) as commands:
                while True:  # finish() ends it (ShutdownRequested); signals raise out of it
                    command = commands.take()
                    if command is not None:
                        self.on_command(command)
                        continue
                    now_ns = time.monotonic_ns()
                    if now_ns > self.step_deadline_ns:
                        self.miss_step()
                        self.advance()
                        continue
                    if not commands.wait(min(poll_ns, self.step_deadline_ns - now_ns)):
                        # A controller that is gone cannot answer: no need to wait out each step.
                        while self.command_sub.get_publisher_count() == 0:
                            self.miss_step()
                            self.advance()

        def miss_step(self):
            self.missed_steps += 1
            self.answered = self.k  # an answer to this step arriving later is late
            self.publish_event(topics.EVENT_MISSED_STEP, self.k,
                               f"step={self.k} held_flap_angle={self.command!r}")

        def realtime_tick(self):
            if self.step_requested:
                self.overruns += 1  # the previous tick's step has not run yet: behind real time
                return
            self.step_requested = True
            self.step_guard.trigger()

        def realtime_step(self):
            self.step_requested = False
            if self.answered < self.k:
                self.miss_step()
            self.advance()

        # -- events and end ----------------------------------------------------------------
        def publish_event(self, kind, k, detail=""):
            event = event_class(kind=kind, detail=detail)
            self.stamp(event.header.stamp, k)
            self.event_pub.publish(event)

        def finish(self):
            wall_s = time.monotonic() - self.loop_start
            summary = {
                "steps": self.n_steps,
                "missed_steps": self.missed_steps,
                "rejected_commands": self.rejected_commands,
                "commands_received": self.commands_received,
                "late_commands": self.late_commands,
                "overruns": self.overruns,
                "mode": self.mode,
                "loop_wall_s": wall_s,
                "steps_per_s": self.n_steps / wall_s if wall_s > 0 else None,
                "v_star": self.v_star,
                "latency_us": _percentiles_us(self.latencies_ns),
                "scenario": self.scenario.as_dict(),
            }
            # Reliable delivery of the last samples before the end event, and of the end event
            # before the process (and its writers) goes.
            for publisher in (self.measurement_pub, self.state_pub):
                publisher.wait_for_all_acked(Duration(seconds=5))
            self.publish_event(
                topics.EVENT_END, self.n_steps,
                f"steps={self.n_steps} measurements={self.n_steps} states={self.n_steps} "
                f"commands_received={self.commands_received} missed_steps={self.missed_steps} "
                f"rejected_commands={self.rejected_commands}")
            self.event_pub.wait_for_all_acked(Duration(seconds=5))
            if self.summary_file:
                with open(self.summary_file, "w", encoding="utf-8") as file:
                    json.dump(summary, file, indent=1)
            raise ShutdownRequested(0, f"scenario ended after {self.n_steps} steps")

    return PlantNode()


def main():
    sys.exit(run_node(make_plant_node))


if __name__ == "__main__":
    main()
