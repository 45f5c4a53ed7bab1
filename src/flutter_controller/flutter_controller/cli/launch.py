"""``flutter launch``: one scenario on the ROS 2 graph (plant, controller, recorder processes).

The three nodes run as separate processes on an isolated DDS domain; the plant starts once the
others have matched its topics, runs the scenario and ends it; the bag is finalized; every
child is stopped (also on Ctrl-C / SIGTERM). Prints one line: the bag directory, the steps, the
missed steps and the response read back from the bag (``settles 0.25 s``, ``grows 4.5 /s``, as in
``flutter scenarios``); or with ``--json`` an object with ``bag``, ``steps``, ``missed_steps``,
``rejected_commands``, ``wall_s``, ``steps_per_s``, ``latency_us`` (the plant's own: measurement
sent -> the answering command received by the plant; ``bag metrics``' command delay is received
by the recorder), ``phases_s`` (where the wall time went) and the scenario.
Before it starts the processes this command imports numpy only (no scipy, rclpy or
python-control): the nodes load their models themselves, in parallel.
"""
import json
import os
import shlex
import sys
import time

from flutter_sim.cli.analyze import add_aero_argument, add_plant_argument
from flutter_sim.ros.live_view import DEFAULT_LIVE_PORT


def add_arguments(parser):
    # The defaults said here are flutter_sim.scenario.Scenario's (not imported for --help;
    # tests/test_cli_help.py holds them to it).
    parser.epilog = ("Defaults are the scenario's; a --config file's values replace them, and the options "
                     "given here replace the file's.")
    parser.add_argument("--config", help="YAML parameter file in the ros__parameters layout "
                        "(keys /** or flutter_plant / flutter_controller / flutter_recorder)")
    parser.add_argument("--flap", help="flap kind: plain, morph2, morph3, morph4 (default plain)")
    add_aero_argument(parser, default=None)
    add_plant_argument(parser)
    parser.add_argument("--mach", type=float, help="Mach number (default 0; inside the --aero source's range)")
    parser.add_argument("--controller", help="lqg (default), none, velocity, package.module:Class, "
                        "or an entry point")
    parser.add_argument("--controller-option", action="append", default=[], metavar="KEY=VALUE",
                        help="one keyword option of the controller class, repeatable (VALUE read as YAML: "
                        "10, 0.5, paper, [pitch, flap]); over the --config file's controller_options_json "
                        "(example: config/launch_lqg.yaml)")
    parser.add_argument("--external-controller", metavar="COMMAND",
                        help="command line of a controller process that replaces the controller node "
                        "(it must honour the topic contract, docs/topic-contract.md)")
    parser.add_argument("--speed-ratio", type=float, help="speed as a ratio to the open-loop flutter speed "
                        "(default 1.05)")
    parser.add_argument("--speed", type=float, help="speed as v* (instead of --speed-ratio)")
    parser.add_argument("--duration", type=float, help="scenario duration [s] (default 1)")
    parser.add_argument("--mode", choices=("lockstep", "realtime"), help="lockstep (default) or realtime")
    parser.add_argument("--seed", type=int, help="noise seed (default 0)")
    parser.add_argument("--quiet-plant", action="store_true", help="perfect sensors, no turbulence (Scenario.quiet)")
    parser.add_argument("--step-timeout", type=float,
                        help="lock-step wait for each command before the step counts as missed [s] (default 1)")
    parser.add_argument("--bag", help="bag directory to create (default bags/<time>_<flap>_<controller>)")
    parser.add_argument("--json", action="store_true", help="print the run summary as JSON")
    parser.add_argument("--graph", type=int, metavar="DOMAIN",
                        help="run on the graph a 'launch --serve' keeps up on this ROS domain (no process "
                        "start-up; the served graph's mode)")
    parser.add_argument("--live", type=int, nargs="?", const=DEFAULT_LIVE_PORT, metavar="PORT",
                        help="serve the run as it happens on ws://127.0.0.1:PORT (Foxglove WebSocket "
                        f"protocol, for Foxglove or Lichtblick; PORT default {DEFAULT_LIVE_PORT})")
    parser.add_argument("--serve", action="store_true",
                        help="start the graph and keep it up for your own node: the plant waits for its "
                        "simulation services (step, reset, state; docs/topic-contract.md) instead of playing; "
                        "ends on set_simulation_state QUITTING or Ctrl-C")


def default_bag_path(scenario, controller, stamp=None):
    """``<project>/bags/<UTC time>_<flap>_<controller>``."""
    from flutter_sim.ros_runtime import project_paths

    stamp = stamp or time.strftime("%Y%m%dT%H%M%SZ", time.gmtime())
    safe_controller = "".join(c if c.isalnum() else "-" for c in controller).strip("-") or "controller"
    return os.path.join(project_paths().root, "bags", f"{stamp}_{scenario.flap}_{safe_controller}")


def resolve_run(args):
    """(scenario, plant, controller, recorder, controller_command) from the CLI arguments."""
    from ..launcher import graph_parameters, load_config

    config = load_config(args.config) if args.config else {}
    overrides = {"flap": args.flap, "aero": args.aero, "plant": args.plant, "aero_grid": args.aero_grid, "aero_motion": args.aero_motion, "mach": args.mach, "controller": args.controller, "duration_s": args.duration,
                 "mode": args.mode, "seed": args.seed, "step_timeout_s": args.step_timeout}
    if args.speed is not None or args.speed_ratio is not None:
        overrides.update(speed=args.speed, speed_ratio=args.speed_ratio)
        # A speed given on the command line replaces the file's, whichever form that used.
        for section in config.values():
            section.pop("speed", None)
            section.pop("speed_ratio", None)
    scenario, plant, controller, recorder = graph_parameters(config, overrides, source=args.config or "launch")
    scenario = scenario.quiet() if args.quiet_plant else scenario
    if args.controller_option:
        controller = with_controller_options(controller, args.controller_option)
    command = None
    if args.external_controller is not None:
        from flutter_sim.errors import InputError

        try:
            command = shlex.split(args.external_controller)
        except ValueError as exc:  # e.g. "No closing quotation"
            raise InputError(f"--external-controller {args.external_controller!r}: {exc}") from None
        if not command:
            raise InputError("--external-controller: empty command (leave the option out to run the "
                             "controller node)")
    return scenario, plant, controller, recorder, command


def with_controller_options(controller, items):
    """The controller node's parameters with ``--controller-option KEY=VALUE`` items merged into
    its ``controller_options_json`` (an item wins over the config file's key)."""
    import yaml

    from flutter_sim.errors import InputError, parse_json_object

    options = parse_json_object(controller.get("controller_options_json", "{}"), "controller_options_json")
    for item in items:
        key, equals, text = item.partition("=")
        if not equals or not key.strip().isidentifier():
            raise InputError(f"--controller-option {item!r}: expected KEY=VALUE with KEY a keyword name")
        try:
            options[key.strip()] = yaml.safe_load(text)
        except yaml.YAMLError as exc:
            raise InputError(f"--controller-option {item!r}: VALUE is not YAML ({str(exc).splitlines()[0]})") from None
    return dict(controller, controller_options_json=json.dumps(options))


def serve(scenario, plant, controller, recorder):
    """``--serve``: the graph up until the plant is told to quit (or a signal)."""
    from flutter_sim import topics
    from flutter_sim.ros_runtime import project_paths

    from ..launcher import GraphSession

    with GraphSession(scenario, plant=plant, controller=controller, recorder=recorder,
                      progress=lambda message: print(f"launch: {message}", file=sys.stderr)) as graph:
        # What a user's own process needs to join: the domain and the project's DDS profile
        # (loopback transports, discovery to the domain's first participant ids).
        print(f"launch: serving on ROS domain {graph.domain_id} (join with ROS_DOMAIN_ID={graph.domain_id} "
              f"FASTRTPS_DEFAULT_PROFILES_FILE={project_paths().dds_profile} ROS_AUTOMATIC_DISCOVERY_RANGE=SYSTEM_DEFAULT); "
              f"services: {', '.join(service.name for service in topics.SERVICES)}", file=sys.stderr, flush=True)
        graph.serve()
    return 0


def run_on_graph(args, scenario, plant, controller, recorder, command, bag):
    """``--graph DOMAIN``: one run on a served graph."""
    from flutter_sim.errors import InputError

    from ..launcher import GraphSession, Interrupted

    if command:
        raise InputError("--graph runs the served graph's controller node; drop --external-controller")
    try:
        with GraphSession(scenario, plant=plant, controller=controller, recorder=recorder,
                          attach_domain=args.graph, discovery_timeout_s=5.0) as graph:
            result = graph.run(scenario, bag, controller={key: value for key, value in controller.items()
                                                          if key in ("controller", "controller_options_json")})
    except Interrupted as exc:
        print(f"flutter launch: {exc}", file=sys.stderr)
        return 128 + exc.signum
    print_result(args, result)
    return 0


def summary_line(result):
    """``BAG: 1000 steps, 0 missed, response settles 0.256 s`` (the response from the bag)."""
    from flutter_sim.bag.metrics import bag_metrics

    from .scenarios import response_cell

    # The response needs two samples at least (response_metrics).
    response = response_cell(bag_metrics(result["bag"])) if result["steps"] >= 2 else "-"
    return f"{result['bag']}: {result['steps']} steps, {result['missed_steps']} missed, response {response}"


def print_result(args, result):
    print(json.dumps(result, indent=1) if args.json else summary_line(result))


def with_live_view(args, recorder):
    """``--live PORT``: the recorder's parameters with ``live_port``; the URL is printed once."""
    from flutter_sim.errors import InputError
    from flutter_sim.ros.live_view import check_live_port, live_url

    if args.live is None:
        return recorder
    if args.graph is not None:
        raise InputError("--live serves from the recorder this launch starts; a served graph's recorder "
                         "(--graph) serves only if its 'launch --serve' had --live")
    check_live_port(args.live)
    print(f"launch: live view on {live_url(args.live)} (Foxglove or Lichtblick: Open connection > "
          f"Foxglove WebSocket > {live_url(args.live)})", file=sys.stderr, flush=True)
    return dict(recorder, live_port=args.live)


def run(args):
    from ..launcher import Interrupted, run_scenario

    scenario, plant, controller, recorder, command = resolve_run(args)
    recorder = with_live_view(args, recorder)
    if args.serve:
        if command or args.bag:
            from flutter_sim.errors import InputError

            raise InputError("--serve runs the controller node and records nothing by itself "
                             "(/flutter_recorder/load_world opens a bag); drop --external-controller and --bag")
        try:
            return serve(scenario, plant, controller, recorder)
        except Interrupted as exc:
            print(f"flutter launch: {exc}; children stopped", file=sys.stderr)
            return 128 + exc.signum
    controller_name = "external" if command else controller.get("controller", "lqg")
    bag = args.bag or default_bag_path(scenario, controller_name)
    if args.graph is not None:
        return run_on_graph(args, scenario, plant, controller, recorder, command, bag)
    try:
        result = run_scenario(scenario, bag, plant=plant, controller=controller, recorder=recorder,
                              controller_command=command,
                              progress=lambda message: print(f"launch: {message}", file=sys.stderr))
    except Interrupted as exc:
        print(f"flutter launch: {exc}; children stopped, bag finalized", file=sys.stderr)
        return 128 + exc.signum
    print_result(args, result)
    return 0
