"""``flutter design``: a compensator design, closed-loop flutter (fixed and scheduled), margins,
robustness, pitch-rate perturbation.

``--controller lqg|hinf|pd|none`` picks the design from the registry (`designs.DESIGNS`); for
lqg, ``--state-weight paper|structural|balanced`` says which coordinates Q = q E is defined on
(all three are also reported side by side, ``state_weights``). Per flap kind: the open-loop
flutter speed; the closed-loop flutter speed of the compensator
designed once at ``--design-speed-ratio`` times the open-loop flutter speed and held fixed (the
first instability scanning up from the bottom of the scan, as for the open loop), whether that
loop is stable at its design speed and the stable interval around it; the same for one
redesigned at every speed (the upper bound; null when it stays stable over the whole scan,
whose ends are reported); the increases in percent; and the response of the fixed design to an
initial pitch-rate perturbation above the open-loop flutter speed (paper Fig. 15/16), open and
closed loop at the plant rate; the gain and phase margins at the design speed with the loop
broken at the actuator input; the fixed design's flutter speed on a plant whose structural
frequencies are off by +-10 %. ``--design-speed-ratio auto`` scans design speeds
(`closed_loop.choose_design_speed`) and reports the scan.
"""
import json
import math
import os

from tqdm import tqdm

from flutter_sim import flaps
from flutter_sim.cli.analyze import add_aero_argument
from flutter_sim.errors import InputError
from flutter_sim.scenario import DEFAULT_SPEED_RATIO, Scenario

from .. import closed_loop, designs, lqg
from ..study import design_flap

def add_scenario_source_arguments(parser, mach=0.0):
    """--preset / --params / --mach (default `mach`, said in the help) / --aero, shared by design,
    simulate and report."""
    source = parser.add_mutually_exclusive_group()
    source.add_argument("--preset", help="structural preset (default karpel1981)")
    source.add_argument("--params", metavar="FILE", help="structural parameter YAML file")
    parser.add_argument("--mach", type=float, default=mach, help=f"Mach number (default {mach:g})")
    add_aero_argument(parser)


def add_design_arguments(parser):
    """--controller, --state-weight, --q, --r, --design-speed-ratio and the design noise model,
    shared by design and report."""
    parser.add_argument("--controller", default="lqg", choices=tuple(designs.DESIGNS),
                        help="design family (default lqg)")
    parser.add_argument("--state-weight", default=lqg.DEFAULT_STATE_WEIGHT_CONVENTION, choices=lqg.STATE_WEIGHTS,
                        help="lqg: coordinates of Q = q E (default paper: [xi, dxi/dtau, ARMA state of Eq. 10])")
    parser.add_argument("--q", type=float, default=lqg.DEFAULT_STATE_WEIGHT,
                        help=f"lqg/hinf state weight, Q = q E (default {lqg.DEFAULT_STATE_WEIGHT:g})")
    parser.add_argument("--r", type=float, default=lqg.DEFAULT_CONTROL_WEIGHT,
                        help=f"lqg/hinf control weight R (default {lqg.DEFAULT_CONTROL_WEIGHT:g})")
    parser.add_argument("--design-speed-ratio", default=str(lqg.DEFAULT_DESIGN_SPEED_RATIO), metavar="RATIO|auto",
                        help="fixed design at this ratio times the open-loop flutter speed, or auto: the "
                             f"scanned ratio with the highest closed-loop flutter speed (default {lqg.DEFAULT_DESIGN_SPEED_RATIO:g})")
    default_noise = lqg.DEFAULT_DESIGN_NOISE
    parser.add_argument("--design-load-noise", type=float, default=default_noise.load_intensity[0], metavar="S",
                        help="lqg/hinf: intensity of the disturbance load coefficients the design assumes "
                             f"[coefficient^2 s] (default {default_noise.load_intensity[0]:g})")
    parser.add_argument("--design-sensor-noise", type=float, default=default_noise.sensor_std[0], metavar="STD",
                        help="lqg/hinf: sensor standard deviation per sample the design assumes [m, rad] "
                             f"(default {default_noise.sensor_std[0]:g})")


def check_design_arguments(args):
    """One-line errors for bad design options; ``args.design_speed_ratio`` becomes a float or "auto"."""
    for value, option in ((args.q, "--q"), (args.r, "--r"), (args.design_load_noise, "--design-load-noise"),
                          (args.design_sensor_noise, "--design-sensor-noise")):
        _check_positive(value, option)
    if args.design_speed_ratio != "auto":
        try:
            args.design_speed_ratio = float(args.design_speed_ratio)
        except ValueError:
            raise InputError(f"--design-speed-ratio must be a number or auto, got {args.design_speed_ratio!r}") from None
        _check_positive(args.design_speed_ratio, "--design-speed-ratio")
        low, high = closed_loop.SPEED_RANGE_RATIOS
        if not low < args.design_speed_ratio < high:
            raise InputError(f"--design-speed-ratio must lie in ({low}, {high}), got {args.design_speed_ratio}")


def design_options(args, controller=None, state_weight=None):
    """Keyword options of the design ``controller`` (default ``--controller``) from the parsed options."""
    return designs.default_options(controller or args.controller, q=args.q, r=args.r,
                                   state_weight=state_weight or args.state_weight,
                                   load_noise=args.design_load_noise, sensor_noise=args.design_sensor_noise)


def add_arguments(parser):
    add_scenario_source_arguments(parser)
    parser.add_argument("--flap", default="all", help=f"flap kind ({', '.join(flaps.FLAP_KINDS)}) or all (default)")
    add_design_arguments(parser)
    parser.add_argument("--perturbation-speed-ratio", type=float, default=DEFAULT_SPEED_RATIO,
                        help="speed of the pitch-rate perturbation run, ratio to the open-loop flutter speed "
                             f"(default {DEFAULT_SPEED_RATIO:g})")
    parser.add_argument("--pitch-rate", type=float, default=5.0, metavar="DEG_S",
                        help="initial pitch-rate perturbation (default 5 deg/s)")
    parser.add_argument("--duration", type=float, default=3.0, metavar="S", help="perturbation run length (default 3 s)")
    parser.add_argument("--json", action="store_true", help="machine-readable output")
    parser.add_argument("--plot", metavar="DIR", help="write root-locus and response figures (PNG) to DIR")


def _check_positive(value, option):
    if not (math.isfinite(value) and value > 0):
        raise InputError(f"{option} must be a positive number, got {value}")


def _fmt(value, spec=".4f"):
    return "none found" if value is None else format(value, spec)


def describe_fixed_stability(res):
    """One line on where the fixed design is stable, from a `design_flap` summary."""
    if res["fixed_unstable_at_scan_bottom"]:
        text = (f"UNSTABLE already at the scan bottom v* = {res['scan_bottom_speed']:.4f} "
                f"({res['closed_loop_mode_fixed']})")
    else:
        text = (f"stable from the scan bottom v* = {res['scan_bottom_speed']:.4f} up to "
                f"{_fmt(res['closed_loop_flutter_speed_fixed'])}")
    interval = res["fixed_stable_interval"]
    if interval is None:
        return text + f"; UNSTABLE at its design speed {res['design_speed']:.4f}"
    if not res["fixed_stable_from_scan_bottom"]:
        upper = "the scan top" if interval[1] is None else f"{interval[1]:.4f}"
        text += f"; stable again around its design speed, from {interval[0]:.4f} to {upper}"
    return text


def _margins_text(margins):
    if margins is None:
        return "n/a (unstable at the design speed)"
    def db(value):
        return "inf" if value is None else f"{value:+.1f} dB"
    phase = "none" if margins["phase_margin_deg"] is None else f"{margins['phase_margin_deg']:.1f} deg"
    return (f"gain {db(margins['gain_margin_lower_db'])} / {db(margins['gain_margin_upper_db'])}, "
            f"phase {phase}")


def format_table(results):
    """Human-readable lines of `design_flap` results."""
    lines = []
    for res in results:
        p = res["perturbation"]
        if not res["scheduled_computed"]:
            scheduled = "not computed for this design"
        elif res["closed_loop_flutter_speed_scheduled"] is not None:
            scheduled = f"{res['closed_loop_flutter_speed_scheduled']:.4f}"
        else:
            scheduled = f"> {res['scan_top_speed']:.4f} (stable over the scan)"
        label = res["controller"] + ("" if res["state_weight"] is None else f", Q on {res['state_weight']} coordinates")
        lines += [
            f"{res['flap']} ({label}):",
            f"  open_loop_flutter_speed           {res['open_loop_flutter_speed']:.4f} ({res['open_loop_unstable_mode']} mode)",
            f"  design_speed                      {res['design_speed']:.4f} ({res['design_speed_ratio']:.3g} v*_f)",
            f"  closed_loop_flutter_speed_fixed   {_fmt(res['closed_loop_flutter_speed_fixed'])}"
            f"  ({_fmt(res['increase_percent_fixed'], '+.1f')} %, {res['closed_loop_mode_fixed']})",
            f"  fixed design                      {describe_fixed_stability(res)}",
            f"  closed_loop_flutter_speed_scheduled {scheduled}"
            + ("" if res["increase_percent_scheduled"] is None else f"  ({res['increase_percent_scheduled']:+.1f} %)"),
            f"  margins at the design speed       {_margins_text(res['margins_at_design_speed'])}",
            "  structural frequencies x0.9 / x1.1: fixed v*_fc "
            + " / ".join(f"{_fmt(d['closed_loop_flutter_speed_fixed'])} ({_fmt(d['increase_percent_fixed'], '+.1f')} %)"
                         for d in res["detuned_structural_frequencies"].values()),
        ]
        if res["state_weights"]:
            lines.append("  state weights (fixed increase)    " + ", ".join(
                f"{w} {_fmt(row['increase_percent_fixed'], '+.1f')} %"
                + ("" if row["fixed_stable_from_scan_bottom"] else " (not stable from the scan bottom)")
                for w, row in res["state_weights"].items()))
        settle = ("not settled" if p["settling_time_s"] is None
                  else f"{p['settling_time_s']:.3f} s = {p['settling_flutter_cycles']:.1f} flutter cycles")
        lines.append(f"  perturbation at v* {p['speed']:.4f} (fixed design): max |beta| {p['max_flap_deg']:.3f} deg, "
                     f"max |beta_c| {p['max_flap_command_deg']:.3f} deg, settling {settle}, "
                     f"open-loop growth {_fmt(p['open_loop_growth_rate'], '.2f')} 1/s")
    return "\n".join(lines)


def run(args):
    check_design_arguments(args)
    for value, option in ((args.perturbation_speed_ratio, "--perturbation-speed-ratio"), (args.duration, "--duration")):
        _check_positive(value, option)
    kinds = flaps.resolve_flap_kinds(args.flap)
    if args.plot is not None:
        try:
            os.makedirs(args.plot, exist_ok=True)
        except OSError as exc:
            raise InputError(f"--plot: cannot create directory {args.plot}: {exc.strerror}") from None
    options = design_options(args)
    results = []
    for kind in tqdm(kinds, desc="design", unit="flap", disable=None, leave=False):
        base = Scenario.from_mapping({
            "preset": args.preset, "params_file": args.params, "flap": kind, "mach": args.mach,
            "aero": args.aero, "pitch_rate_deg_s": args.pitch_rate, "duration_s": args.duration}, source="options")
        results.append(design_flap(base, args.controller, options, args.design_speed_ratio,
                                   args.perturbation_speed_ratio, args.plot))
    summary = {"mach": args.mach, "aero": args.aero, "controller": args.controller,
               "state_weight": args.state_weight if args.controller == "lqg" else None,
               "q": args.q, "r": args.r, "design_speed_ratio": args.design_speed_ratio,
               "design_load_noise": args.design_load_noise, "design_sensor_noise": args.design_sensor_noise,
               "flaps": {res["flap"]: res for res in results}}
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        print(format_table(results))
    return 0
