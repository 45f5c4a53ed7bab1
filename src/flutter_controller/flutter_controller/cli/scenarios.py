"""``flutter scenarios``: the pitch-rate perturbation matrix on the ROS 2 graph.

Every flap kind, open loop (``none``) and closed loop (``lqg``), above each flap's own
open-loop flutter speed (``--speed-ratio``, default 1.05 as for launch, simulate and design): one lock-step run and one bag each,
all on one graph started once (:class:`flutter_controller.launcher.GraphSession`: each run is
loaded into the running nodes through their ``LoadWorld`` services). The table is computed from the bags (read back with `flutter_sim.bag`): max |beta| and
|beta_c|, the 5 % settling time of a decaying response or the growth rate of a diverging one,
and the missed steps, all over the part of the run inside the linear model's range (|alpha| <= 10
deg; column ``linear to``: where a run left it, `flutter_sim.metrics.linear_range_end`). One PNG
per flap kind shows its open- and closed-loop histories, each drawn up to that point.
"""
import json
import os
import sys
import time

from flutter_sim.cli.analyze import add_aero_argument, add_plant_argument

LOOPS = (("open", "none"), ("closed", "lqg"))


def add_arguments(parser):
    parser.add_argument("--config", help="YAML parameter file in the ros__parameters layout (as for launch)")
    parser.add_argument("--flaps", default="all", help="all (default) or one flap kind")
    add_aero_argument(parser, default=None)
    add_plant_argument(parser)
    # flutter_sim.scenario.DEFAULT_SPEED_RATIO (not imported for --help; tests/test_cli_help.py).
    parser.add_argument("--speed-ratio", type=float, default=1.05,
                        help="speed over each flap's open-loop flutter speed (default 1.05, as launch)")
    parser.add_argument("--duration", type=float, default=1.0, help="scenario duration [s] (default 1)")
    parser.add_argument("--seed", type=int, help="noise seed")
    parser.add_argument("--quiet-plant", action="store_true", help="perfect sensors, no turbulence (Scenario.quiet)")
    parser.add_argument("--out", help="directory for the bags (default bags/scenarios_<UTC time>)")
    parser.add_argument("--figures", help="directory for the PNGs (default <out>/figures)")
    parser.add_argument("--json", action="store_true", help="print the table rows as JSON")


def response_cell(metrics):
    """'settles in 0.123 s', 'grows 4.56 /s' or 'decays 1.2 /s' (not settled in the record)."""
    if metrics["settling_time_s"] is not None:
        return f"settles {metrics['settling_time_s']:.3f} s"
    rate = metrics["growth_rate_per_s"]
    if rate is None:
        return "-"
    return f"{'grows' if rate > 0 else 'decays'} {abs(rate):.3g} /s"


def format_table(rows):
    """Text table of the matrix, one line per run."""
    header = ("flap", "loop", "max|beta| deg", "max|beta_c| deg", "response", "linear to", "missed")
    cells = [(r["flap"], r["loop"], f"{r['max_flap_deg']:.3f}", f"{r['max_flap_command_deg']:.3f}",
              response_cell(r), "end" if r["linear_range_end_s"] is None else f"{r['linear_range_end_s']:.3f} s",
              str(r["missed_steps"])) for r in rows]
    widths = [max(len(h), *(len(c[i]) for c in cells)) for i, h in enumerate(header)]
    lines = ["  ".join(h.ljust(w) for h, w in zip(header, widths))]
    lines += ["  ".join(c.ljust(w) for c, w in zip(row, widths)) for row in cells]
    return "\n".join(lines)


def _run_one(graph, scenario, bag, loop, name, series, read_loop, series_metrics):
    """One run of the matrix on the running graph; its table row (series kept for the figures)."""
    summary = graph.run(scenario, bag, controller={"controller": name})
    loop_series = read_loop(summary["bag"])
    series[scenario.flap, loop] = loop_series
    metrics = series_metrics(loop_series)
    return {"flap": scenario.flap, "loop": loop, "controller": name, "bag": summary["bag"],
            "v_star": summary["v_star"], "max_flap_deg": metrics["max_flap_deg"],
            "max_flap_command_deg": metrics["max_flap_command_deg"],
            "settling_time_s": metrics["settling_time_s"], "growth_rate_per_s": metrics["growth_rate_per_s"],
            "diverging": metrics["diverging"], "linear_range_end_s": metrics["linear_range_end_s"],
            "missed_steps": summary["missed_steps"],
            "wall_s": summary["wall_s"]}


def run(args):
    from tqdm import tqdm

    from flutter_sim.bag.loop import read_loop
    from flutter_sim.bag.metrics import series_metrics
    from flutter_sim.bag.plot import plot_histories
    from flutter_sim.flaps import resolve_flap_kinds
    from flutter_sim.ros_runtime import project_paths

    from ..launcher import GraphSession, Interrupted, graph_parameters, load_config

    flap_kinds = resolve_flap_kinds(args.flaps)
    config = load_config(args.config) if args.config else {}
    for section in config.values():
        for key in ("flap", "controller", "speed", "speed_ratio"):  # the matrix sets these
            section.pop(key, None)
    overrides = {"aero": args.aero, "plant": args.plant, "aero_grid": args.aero_grid, "aero_motion": args.aero_motion, "speed_ratio": args.speed_ratio, "duration_s": args.duration, "seed": args.seed,
                 "mode": "lockstep"}
    base, plant, controller, recorder = graph_parameters(config, overrides, source=args.config or "scenarios")
    base = base.quiet() if args.quiet_plant else base
    out = args.out or os.path.join(project_paths().root, "bags",
                                   "scenarios_" + time.strftime("%Y%m%dT%H%M%SZ", time.gmtime()))
    figures = args.figures or os.path.join(out, "figures")
    os.makedirs(out, exist_ok=True)
    rows, series = [], {}
    runs = [(flap, loop, name) for flap in flap_kinds for loop, name in LOOPS]
    try:
        first_flap, _, first_controller = runs[0]
        with GraphSession(base.with_changes(flap=first_flap), plant=plant,
                          controller=dict(controller, controller=first_controller), recorder=recorder) as graph:
            for flap, loop, name in tqdm(runs, desc="scenarios", unit="run", file=sys.stderr):
                rows.append(_run_one(graph, base.with_changes(flap=flap), os.path.join(out, f"{flap}_{loop}"),
                                     loop, name, series, read_loop, series_metrics))
    except Interrupted as exc:
        print(f"flutter scenarios: {exc}; children stopped, bags so far in {out}", file=sys.stderr)
        return 128 + exc.signum
    pngs = []
    for flap in flap_kinds:
        pngs.append(plot_histories([series[flap, loop] for loop, _ in LOOPS],
                                   os.path.join(figures, f"{flap}_open_vs_closed.png"),
                                   labels=[f"{flap} {loop} loop" for loop, _ in LOOPS],
                                   title=f"{flap} flap, {args.speed_ratio:g} x open-loop flutter speed, "
                                         f"{base.pitch_rate_deg_s:g} deg/s pitch-rate perturbation",
                                   side_by_side=True))
    if args.json:
        print(json.dumps({"rows": rows, "bags": out, "figures": pngs}, indent=1))
    else:
        print(format_table(rows))
        print(f"bags: {out}")
        print(f"figures: {figures}")
    return 0
