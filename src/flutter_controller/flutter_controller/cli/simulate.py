"""``flutter simulate``: one offline closed-loop time simulation (no ROS).

The plant is `flutter_sim.scenario.build_plant` of the scenario given by the options (or a
scenario YAML file that the options override); the controller is a built-in name, a
``package.module:Class`` path or an entry point. Prints the response metrics.
"""
import json
import math

from flutter_sim.cli.analyze import add_plant_argument
from flutter_sim.errors import InputError
from flutter_sim.inputs import load_yaml_file
from flutter_sim.scenario import Scenario
from flutter_sim.turbulence import TURBULENCE_KINDS

from .. import lqg
from ..builtin import BUILTIN_CONTROLLERS, make_controller
from ..simulation import plot_responses, simulate
from .design import add_scenario_source_arguments

# option dest -> scenario key
_OPTION_KEYS = {
    "preset": "preset", "params": "params_file", "flap": "flap", "mach": "mach", "aero": "aero", "plant": "plant", "aero_grid": "aero_grid", "aero_motion": "aero_motion", "speed": "speed",
    "speed_ratio": "speed_ratio", "dt": "dt_s", "duration": "duration_s", "pitch_rate": "pitch_rate_deg_s",
    "perturbation_time": "perturbation_time_s", "process_noise": "process_noise",
    "measurement_noise": "measurement_noise", "seed": "seed", "flap_limit": "flap_angle_limit_deg",
    "flap_rate_limit": "flap_rate_limit_deg_s", "turbulence": "turbulence",
}


def add_arguments(parser):
    parser.add_argument("--scenario", metavar="FILE", help="scenario YAML (keys of flutter_sim.scenario); options override it")
    add_scenario_source_arguments(parser)
    parser.set_defaults(mach=None, aero=None)
    add_plant_argument(parser)
    parser.add_argument("--flap", help="flap kind: plain (default), morph2, morph3, morph4")
    speed = parser.add_mutually_exclusive_group()
    speed.add_argument("--speed-ratio", type=float, help="v* / open-loop flutter v* (default 1.05)")
    speed.add_argument("--speed", type=float, help="v* directly")
    parser.add_argument("--controller", default="lqg",
                        help=f"{' | '.join(BUILTIN_CONTROLLERS)} | package.module:Class | entry point (default lqg)")
    parser.add_argument("--design-speed-ratio", type=float,
                        help="lqg/hinf/pd: fixed design at this ratio times the open-loop flutter speed "
                             "(default: designed at the plant speed; the design CLI's fixed design is at "
                             f"{lqg.DEFAULT_DESIGN_SPEED_RATIO:g})")
    parser.add_argument("--q", type=float, help=f"lqg/hinf: state weight (default {lqg.DEFAULT_STATE_WEIGHT:g})")
    parser.add_argument("--r", type=float, help=f"lqg/hinf: control weight (default {lqg.DEFAULT_CONTROL_WEIGHT:g})")
    parser.add_argument("--state-weight", choices=lqg.STATE_WEIGHTS,
                        help=f"lqg: coordinates of Q = q E (default {lqg.DEFAULT_STATE_WEIGHT_CONVENTION})")
    parser.add_argument("--pitch-rate", type=float, metavar="DEG_S", help="initial pitch-rate perturbation (default 5)")
    parser.add_argument("--perturbation-time", type=float, metavar="S", help="when the perturbation is applied (default 0)")
    parser.add_argument("--duration", type=float, metavar="S", help="simulated time (default 1)")
    parser.add_argument("--dt", type=float, metavar="S", help="sample step (default 0.001)")
    parser.add_argument("--process-noise", type=float, metavar="S",
                        help="intensity of white disturbance load coefficients [coefficient^2 s] (default 0)")
    parser.add_argument("--measurement-noise", type=float, metavar="STD",
                        help="sensor noise std per sample [m, rad] (default: typical wind-tunnel sensors, "
                             "25 um / 1.1e-4 rad)")
    parser.add_argument("--turbulence", choices=TURBULENCE_KINDS,
                        help="vertical gust (default: light dryden where the source has a gust channel)")
    parser.add_argument("--quiet-plant", action="store_true", help="perfect sensors, no turbulence (Scenario.quiet)")
    parser.add_argument("--seed", type=int, help="noise seed (default 0)")
    parser.add_argument("--flap-limit", type=float, metavar="DEG", help="actuator angle limit")
    parser.add_argument("--flap-rate-limit", type=float, metavar="DEG_S", help="actuator rate limit")
    parser.add_argument("--csv", metavar="FILE", help="write the time histories as CSV")
    parser.add_argument("--plot", metavar="FILE", help="write h, alpha, beta, beta_c to a PNG")
    parser.add_argument("--json", action="store_true", help="machine-readable output")


def _load_scenario_file(path):
    document = load_yaml_file(path, "--scenario")
    if document is not None and not isinstance(document, dict):
        raise InputError(f"--scenario {path}: must be a mapping of scenario keys")
    return dict(document or {}), path


def scenario_from_args(args):
    """The Scenario of a parsed command line (file, then options)."""
    mapping, source = _load_scenario_file(args.scenario) if args.scenario else ({}, "options")
    for option, key in _OPTION_KEYS.items():
        value = getattr(args, option)
        if value is not None:
            mapping[key] = value
    if args.speed is not None:
        mapping.pop("speed_ratio", None)
    if args.speed_ratio is not None:
        mapping.pop("speed", None)
    if args.preset is not None:
        mapping.pop("params_file", None)
    if args.params is not None:
        mapping.pop("preset", None)
    scenario = Scenario.from_mapping(mapping, source=source)
    return scenario.quiet() if args.quiet_plant else scenario


# option -> (keyword of the design, controllers that take it)
_DESIGN_OPTIONS = {"design_speed_ratio": ("design_speed_ratio", ("lqg", "hinf", "pd")),
                   "q": ("q", ("lqg", "hinf")), "r": ("r", ("lqg", "hinf")),
                   "state_weight": ("state_weight", ("lqg",))}


def controller_spec(args):
    """Controller spec from --controller and the design options."""
    spec = {"name": args.controller}
    for option, (keyword, controllers) in _DESIGN_OPTIONS.items():
        value = getattr(args, option)
        if value is None:
            continue
        flag = "--" + option.replace("_", "-")
        if args.controller not in controllers:
            raise InputError(f"{flag} applies to --controller {' | '.join(controllers)} only")
        if not isinstance(value, str) and not (math.isfinite(value) and value > 0):
            raise InputError(f"{flag} must be a positive number, got {value}")
        spec[keyword] = value
    return spec


def run(args):
    scenario = scenario_from_args(args)
    controller = make_controller(controller_spec(args), scenario)
    result = simulate(scenario, controller, progress=True)
    metrics = result.metrics()
    if args.csv:
        result.write_csv(args.csv)
    if args.plot:
        plot_responses([result], args.plot,
                       title=f"{scenario.flap} flap, v* = {result.v_star:.4f}, controller {controller.name}")
    summary = {"scenario": scenario.as_dict(), "v_star": result.v_star, "controller": controller.name,
               "metrics": metrics.as_dict()}
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        settle = "not settled" if metrics.settling_time_s is None else f"{metrics.settling_time_s:.3f} s"
        growth = "n/a" if metrics.growth_rate_per_s is None else f"{metrics.growth_rate_per_s:.2f} 1/s"
        print(f"{scenario.flap} flap, v* = {result.v_star:.4f}, {scenario.plant} plant, controller {controller.name}, "
              f"{scenario.n_steps} steps of {scenario.dt_s:g} s")
        print(f"  max |beta| {metrics.max_flap_deg:.3f} deg, max |beta_c| {metrics.max_flap_command_deg:.3f} deg, "
              f"peak |alpha| {metrics.peak_pitch_deg:.3f} deg, peak |h/b| {metrics.peak_plunge:.4g}")
        print(f"  settling {settle}, pitch growth rate {growth}, diverging: {metrics.diverging}")
    return 0
