"""Helpers shared by the project's nodes (plant, recorder, controller, smoke): the one module
node modules import from (no node module imports another).

- :func:`run_node`: the small ``main()`` of every node (signals, exit statuses), and
  :func:`end_process`, how a node process ends once its node is gone;
- :class:`ShutdownRequested`: a callback ends the node on purpose;
- :func:`lean_node_options`: rclpy Node options without the services the loop does not use;
- :func:`scenario_and_parameters`: a :class:`~flutter_sim.scenario.Scenario` from a node's
  ROS parameters named like its fields;
- :func:`split_scenario_parameters`, :func:`load_world_request`: a run loaded through the
  ``LoadWorld`` service of a graph that stays up;
- the run modes :data:`LOCKSTEP`, :data:`REALTIME`; :func:`parse_event_detail`;
- each node's own ROS parameters and their defaults (:data:`PLANT_DEFAULTS`,
  :data:`CONTROLLER_DEFAULTS`, :data:`RECORDER_DEFAULTS`) and :func:`controller_spec`, so that
  the launcher checks a run's parameters without importing a node module (and rclpy).

rclpy is imported inside the functions, so this module imports without ROS (and without numpy).
"""
import os
import signal
import sys

from flutter_sim.errors import InputError

LOCKSTEP = "lockstep"
REALTIME = "realtime"
MODES = (LOCKSTEP, REALTIME)
# Parameters every rclpy node may carry.
_ROS_PARAMETERS = ("use_sim_time", "start_type_description_service")


#: The plant node's own parameters and their defaults (besides the scenario fields).
PLANT_DEFAULTS = {
    "mode": LOCKSTEP,
    "autostart": True,
    "step_timeout_s": 1.0,
    "discovery_timeout_s": 30.0,
    "wait_for_controller": True,
    "wait_for_recorder": False,
    "wait_for_file": "",
    "start_settle_s": 0.0,
    "summary_file": "",
    "realtime_priority": 80,
    "realtime_cpus": [-1],   # -1: leave the CPU affinity alone (a ROS integer array cannot be empty)
    "realtime_idle_latency_us": -1,  # realtime.request_idle_latency in real time (0: idle CPUs poll); -1: idle states left alone
    "cpu_affinity": "none",  # realtime.loop_cpus ("auto": plant and controller on one CPU, the recorder on the others)
}
#: The controller node's own parameters and their defaults (besides the scenario fields).
CONTROLLER_DEFAULTS = {"controller": "lqg", "controller_options_json": "{}", "mode": LOCKSTEP,
                       "command_readers": 1, "realtime_priority": 70, "cpu_affinity": "none"}
#: The recorder node's parameters with defaults of their own (``chunk_bytes`` None: the writer's).
RECORDER_DEFAULTS = {"chunk_bytes": None, "flush_period_s": 1.0, "take_period_s": 0.005, "end_grace_s": 2.0,
                     "live_port": 0, "cpu_affinity": "none"}


#: Exit status of a controller node whose controller failed (raised, answered None or a
#: non-finite number); the launcher reports the node's last line as the run's error.
CONTROLLER_FAILED_STATUS = 3
#: Exit status of a one-shot plant whose controller left the graph mid-run (lock-step).
CONTROLLER_LOST_STATUS = 4
#: Exit status of a recorder that could not write its bag (disk full, file-system error).
BAG_WRITE_FAILED_STATUS = 5


class ShutdownRequested(Exception):
    """Raised by a node (from any callback) to end :func:`run_node`'s spin on purpose.

    Parameters
    ----------
    exit_status : int, optional
        Process exit status :func:`run_node` returns (default 0).
    reason : str, optional
        Logged at info level.
    """

    def __init__(self, exit_status=0, reason=""):
        super().__init__(reason)
        self.exit_status = int(exit_status)
        self.reason = reason


class _TerminationSignal(BaseException):
    """SIGINT or SIGTERM arrived (a BaseException, so node code's ``except Exception`` lets it by)."""


def run_node(node_factory, argv=None):
    """Run one node until a signal, an external shutdown, or the node itself ends it.

    The ``main()`` of every project node: ``def main(): end_process(run_node(PlantNode))``.

    Parameters
    ----------
    node_factory : callable
        Called as ``node_factory(args)`` after ``rclpy.init``, with `args` the command-line
        arguments left after removing ROS arguments and the program name (list of str); returns
        an ``rclpy.node.Node`` (a node class itself will do). It may build heavy models; signals
        interrupt it too. A node with a ``spin(executor)`` method runs its own loop (it must
        give the executor turns, e.g. ``executor.spin_once(timeout_sec=0)``); any other node is
        spun by the executor.
    argv : list of str, optional
        Full command line, program name first (default ``sys.argv``).

    Returns
    -------
    int
        Exit status: 0 after SIGINT, SIGTERM or an external ``rclpy`` shutdown;
        ``ShutdownRequested.exit_status`` when the node raised it; 2 (message on stderr) when
        the factory or a callback raised :class:`~flutter_sim.errors.InputError`.

    Notes
    -----
    Measured with rclpy 7.1.6 (Jazzy wheels), SingleThreadedExecutor, idle and busy nodes:
    ``rclpy.init`` installs rclpy's own SIGINT and SIGTERM handlers
    (``SignalHandlerOptions.ALL``, the default for the default context). They wake the
    executor's wait and then chain to the Python handler that was installed before them:
    SIGINT raised ``KeyboardInterrupt`` out of ``spin``; SIGTERM shut the context down, so
    ``spin`` raised ``ExternalShutdownException`` or simply returned; the process exited in
    ~0.15 s. Those handlers exist only from ``rclpy.init`` on, and a signal during imports or
    node construction (the plant may build a model for seconds) would kill the process with
    status -15 or a ``KeyboardInterrupt`` traceback. So this function first installs one
    Python handler for both signals that raises :class:`_TerminationSignal`, then calls
    ``rclpy.init`` (whose handlers chain to it); a second signal during clean-up is ignored.
    A node class with an ``on_terminate()`` method (the plant) gets rclpy's SIGINT handler
    only: SIGTERM leaves its context alive, and ``on_terminate`` runs before the node is
    destroyed (the plant lets the recorder catch up there, with its writers still up).
    Node modules therefore import only rclpy at module level and build models in the node's
    constructor, which runs under those handlers.
    """
    stopping = False

    def on_signal(signum, frame):
        if not stopping:
            raise _TerminationSignal(signum)

    previous = {sig: signal.signal(sig, on_signal) for sig in (signal.SIGINT, signal.SIGTERM)}
    node = None
    try:
        import rclpy
        from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
        from rclpy.impl.implementation_singleton import rclpy_implementation
        from rclpy.signals import SignalHandlerOptions
        from rclpy.utilities import remove_ros_args

        RCLError = rclpy_implementation.RCLError
        argv = list(sys.argv if argv is None else argv)
        # A node with ``on_terminate`` keeps its context on SIGTERM (rclpy handles SIGINT only):
        # the signal reaches it as _TerminationSignal at its next wait's end (the loop nodes
        # wait at most 10-100 ms), while its writers still work.
        lingers = hasattr(node_factory, "on_terminate")
        rclpy.init(args=argv, signal_handler_options=SignalHandlerOptions.SIGINT if lingers else None)
        try:
            node = node_factory(remove_ros_args(argv)[1:])
            executor = SingleThreadedExecutor()
            executor.add_node(node)
            if hasattr(node, "spin"):
                node.spin(executor)
            else:
                executor.spin()
            return 0
        except ShutdownRequested as request:
            stopping = True
            if request.reason and node is not None:
                node.get_logger().info(f"shutdown requested: {request.reason}")
            return request.exit_status
        except ExternalShutdownException:
            return 0
        except _TerminationSignal:
            stopping = True
            if lingers and node is not None and node.context.ok():  # SIGINT: rclpy shut it down
                node.on_terminate()
            raise
        except InputError as exc:
            stopping = True
            print(f"{os.path.basename(argv[0]) if argv else 'node'}: error: {exc}", file=sys.stderr)
            return 2
        finally:
            stopping = True
            if node is not None:
                node.destroy_node()
            try:
                rclpy.try_shutdown()
            except RCLError:
                # rclpy's SIGTERM handling shuts the context down from its own thread; seen
                # racing this call (ok() true, then "rcl_shutdown already called").
                pass
    except _TerminationSignal:
        return 0
    finally:
        stopping = True
        for sig, handler in previous.items():
            signal.signal(sig, handler)


def end_process(status):
    """End a node process with `status` once :func:`run_node` has returned (node destroyed,
    rclpy shut down, bag closed): stdio flushed and the ``atexit`` handlers run, as at a normal
    exit, but without the interpreter's teardown of every imported module, which took a node
    with numpy, scipy and python-control loaded 1.0-1.7 s on the shared 2 cores (measured; 20-50
    ms this way) and came after the bag was final, on every run's critical path."""
    import atexit

    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):  # closed or gone: nothing left to say
            pass
    atexit._run_exitfuncs()  # e.g. a coverage tool saving its data
    os._exit(int(status))


def lean_node_options():
    """Keyword arguments of ``rclpy.node.Node`` for the loop's nodes: no parameter services and
    no type-description service, so the executor's wait set holds only what the loop uses."""
    from rclpy.parameter import Parameter

    return {"start_parameter_services": False,
            "parameter_overrides": [Parameter("start_type_description_service", value=False)]}


def controller_spec(parameters):
    """The `flutter_controller.builtin.make_controller` spec of a controller node's
    ``controller`` and ``controller_options_json`` parameters.

    Raises
    ------
    InputError
        If the options are not a JSON object.
    """
    from flutter_sim.errors import parse_json_object

    text = parameters.get("controller_options_json", CONTROLLER_DEFAULTS["controller_options_json"])
    options = parse_json_object(text, "flutter_controller: controller_options_json")
    return dict(options, name=parameters.get("controller", CONTROLLER_DEFAULTS["controller"]))


def check_mode(mode, node_name):
    """`mode` if it is one of :data:`MODES`, else InputError naming `node_name`."""
    if mode not in MODES:
        raise InputError(f"{node_name}: mode must be one of {', '.join(MODES)}, got {mode!r}")
    return mode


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


def split_scenario_parameters(mapping, defaults, node_name):
    """``(Scenario, own)`` from a flat parameter mapping, as :func:`scenario_and_parameters`
    does from ROS parameters (a LoadWorld resource string of a graph that stays up).

    Raises
    ------
    InputError
        For an unknown parameter or an invalid scenario.
    """
    from dataclasses import fields

    from flutter_sim.scenario import Scenario

    scenario_keys = {field.name for field in fields(Scenario)}
    unknown = sorted(set(mapping) - scenario_keys - set(defaults))
    if unknown:
        raise InputError(f"{node_name}: unknown parameter {unknown[0]!r}")
    scenario = Scenario.from_mapping({k: v for k, v in mapping.items() if k in scenario_keys},
                                     source=f"{node_name} load_world")
    return scenario, {k: v for k, v in mapping.items() if k in defaults}


def load_world_request(request, response, node_name):
    """The parameter mapping of a ``LoadWorld`` request, or None after filling `response` with
    the standard's error code (the request names a uri, or no JSON object)."""
    import json

    if request.uri:
        response.result.result = response.UNSUPPORTED_FORMAT
        response.result.error_message = f"{node_name}: loads runs from resource_string (JSON), not uri"
        return None
    if not request.resource_string:
        response.result.result = response.NO_RESOURCE
        response.result.error_message = f"{node_name}: empty resource_string"
        return None
    try:
        mapping = json.loads(request.resource_string)
    except ValueError as exc:
        mapping, error = None, str(exc)
    else:
        error = "" if isinstance(mapping, dict) else "not a JSON object"
    if error:
        response.result.result = response.UNSUPPORTED_FORMAT
        response.result.error_message = f"{node_name}: resource_string: {error}"
        return None
    return mapping


def parse_event_detail(detail):
    """``"steps=3 missed_steps=0"`` -> ``{"steps": "3", "missed_steps": "0"}``."""
    pairs = (item.split("=", 1) for item in detail.split() if "=" in item)
    return {key: value for key, value in pairs}
