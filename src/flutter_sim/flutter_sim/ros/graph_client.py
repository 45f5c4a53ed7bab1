"""Client of a graph that stays up between runs: loads each run and plays it, through services.

Used by the launcher's :class:`flutter_controller.launcher.GraphSession` (``flutter scenarios``
starts the plant, controller and recorder processes once and runs the whole matrix on them).
Everything goes through the standard simulation services (``LoadWorld``, ``SetSimulationState``,
``GetSimulationState``, ``UnloadWorld``) and the plant's ``/flutter/events``; no fixed waits:
readiness is the plant leaving ``STATE_LOADING_WORLD``, a run's end is its ``end`` event, the
bag is final when the recorder answers ``unload_world``.

The client node runs in its own rclpy context on the run's domain, so it coexists with
anything else in the calling process.
"""
import dataclasses
import json
import time

from flutter_sim import topics
from flutter_sim.errors import InputError


class GraphClient:
    """Service client of one running graph.

    Parameters
    ----------
    domain_id : int
        The graph's ROS domain.
    """

    def __init__(self, domain_id):
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.node import Node
        from rclpy.signals import SignalHandlerOptions

        import flutter_msgs.msg as msg
        import flutter_msgs.srv as srv

        self._msg, self._srv = msg, srv
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=int(domain_id),
                   signal_handler_options=SignalHandlerOptions.NO)
        self.node = Node("flutter_graph_client", context=self.context, start_parameter_services=False)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.clients = {service: self.node.create_client(service.service_class(), service.name)
                        for service in (topics.LOAD_WORLD, topics.SET_SIMULATION_STATE, topics.GET_SIMULATION_STATE,
                                        topics.CONTROLLER_LOAD_WORLD, topics.RECORDER_LOAD_WORLD,
                                        topics.RECORDER_UNLOAD_WORLD)}
        self.end_events = 0
        # Volatile: a client that joins a graph which has run before must not count the earlier
        # runs' end events, which the plant's transient-local writer would replay to it.
        self.events = self.node.create_subscription(
            topics.EVENTS.message_class(), topics.EVENTS.name, self._on_event,
            dataclasses.replace(topics.EVENTS.qos, durability="volatile").to_rclpy())

    def _on_event(self, event):
        if event.kind == topics.EVENT_END:
            self.end_events += 1

    def call(self, service, request, timeout_s=60.0):
        """Call `service` (a :class:`flutter_sim.topics.Service`) and return its response."""
        return self.call_together([(service, request)], timeout_s)[0]

    def call_together(self, calls, timeout_s=60.0):
        """Send every ``(service, request)`` of `calls` at once (the nodes serve them in
        parallel, each in its own process) and return the responses in the same order."""
        deadline = time.monotonic() + timeout_s
        futures = []
        for service, request in calls:
            client = self.clients[service]
            while not client.service_is_ready():
                if time.monotonic() > deadline:
                    raise InputError(f"graph: service {service.name} not available within {timeout_s:g} s")
                self.executor.spin_once(timeout_sec=0.005)
            futures.append(client.call_async(request))
        for (service, _), future in zip(calls, futures):
            self.executor.spin_until_future_complete(future, timeout_sec=max(deadline - time.monotonic(), 0.0))
            if not future.done():
                raise InputError(f"graph: {service.name} did not answer within {timeout_s:g} s")
        return [future.result() for future in futures]

    def _check(self, service, result):
        if result.result != self._msg.Result.OK:
            raise InputError(f"graph: {service.name} failed (result {result.result}): {result.error_message}")

    def wait_ready(self, timeout_s, alive=lambda: True):
        """Block until the plant has its peers (leaves LOADING_WORLD) and this client hears its
        events (so no run's end event can pass unheard); `alive()` False aborts."""
        State = self._msg.SimulationState
        deadline = time.monotonic() + timeout_s
        while True:
            state = self.call(topics.GET_SIMULATION_STATE, self._srv.GetSimulationState.Request(),
                              timeout_s=timeout_s).state.state
            if state != State.STATE_LOADING_WORLD and self.events.get_publisher_count() >= 1:
                return state
            if time.monotonic() > deadline or not alive():
                raise InputError(f"graph: the plant did not find its peers within {timeout_s:g} s")
            self.executor.spin_once(timeout_sec=0.005)

    def load(self, *loads):
        """``LoadWorld`` on each ``(service, parameters)`` of `loads` (`parameters` as the JSON
        resource string), sent together; the first failure, in the given order, raises."""
        requests = [(service, self._srv.LoadWorld.Request(resource_string=json.dumps(parameters)))
                    for service, parameters in loads]
        for (service, _), response in zip(requests, self.call_together(requests)):
            self._check(service, response.result)

    def play(self):
        """Set the plant PLAYING (its run starts: start event, measurement 0)."""
        State = self._msg.SimulationState
        request = self._srv.SetSimulationState.Request(state=State(state=State.STATE_PLAYING))
        self._check(topics.SET_SIMULATION_STATE, self.call(topics.SET_SIMULATION_STATE, request).result)

    def wait_end(self, end_events, timeout_s, alive=lambda: True):
        """Block until the plant's `end_events`-th end event has arrived."""
        deadline = time.monotonic() + timeout_s
        while self.end_events < end_events:
            if time.monotonic() > deadline or not alive():
                raise InputError(f"graph: the run did not end within {timeout_s:g} s")
            self.executor.spin_once(timeout_sec=0.05)

    def unload_recorder(self):
        """Finalize the recorder's bag; returns its note on missing messages ('' if none)."""
        result = self.call(topics.RECORDER_UNLOAD_WORLD, self._srv.UnloadWorld.Request()).result
        self._check(topics.RECORDER_UNLOAD_WORLD, result)
        return result.error_message

    def close(self):
        self.executor.shutdown()
        self.node.destroy_node()
        self.context.try_shutdown()
