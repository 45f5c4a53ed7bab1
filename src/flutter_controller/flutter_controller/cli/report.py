"""``flutter report``: the open-loop report plus a closed-loop section, paper vs ours.

The open-loop part is `flutter_sim.report.write_open_loop_report` (``open_loop.md`` and its
figures); ``report.md`` is that text followed by the closed-loop section, which puts
each claim of the paper's closed-loop results (Sec. 4.3, Fig. 14-16, conclusions 2-3) next to
our number for the same quantity and says whether the claim holds in our model. The verdicts
are computed from our results, never written in advance; the paper's structural parameters are
not known (physics-notes), so absolute speeds are not comparable, trends and signs are.
"""
import os

from tqdm import tqdm

from flutter_sim import flaps
from flutter_sim.errors import InputError
from flutter_sim.report import write_open_loop_report
from flutter_sim.scenario import (DEFAULT_SPEED_RATIO, Scenario, open_loop_flutter, scenario_model,
                                   scenario_parameters)

from .. import closed_loop, lqg, turbulence_response
from ..study import design_flap
from .design import (add_design_arguments, add_scenario_source_arguments, check_design_arguments, describe_fixed_stability,
                     design_options)

# The paper's numbers (physics-notes: plain flap, Ma 0.5, its own structure).
PAPER = {
    "open_loop_plain": 0.5942,
    "closed_loop": {"plain": 0.7206, "morph2": 0.7305, "morph3": 0.7328, "morph4": 0.7362},
    "increase_plain_percent": 21.2,
    "settling_s": 0.1,
    "max_flap_deg": {"plain": 2.8, "morph2": 1.7},
}


def add_arguments(parser):
    # The paper's closed-loop results (Fig. 14-16) are at Mach 0.5.
    add_scenario_source_arguments(parser, mach=0.5)
    parser.add_argument("--output", "-o", default="report", metavar="DIR",
                        help="report directory (default ./report)")
    add_design_arguments(parser)


def _holds(condition):
    return "holds" if condition else "does not hold"


def _speed(value, top):
    return f"stable up to the scan top {top:.4f}" if value is None else f"{value:.4f}"


# Fixed-design sensitivity table (lqg): design speed ratios (at the default design noise) and
# load-noise intensities S of the Kalman filter (at the default design speed ratio).
SENSITIVITY_DESIGN_SPEED_RATIOS = (1.0, 1.05, 1.1, 1.15)
SENSITIVITY_LOAD_NOISE = (1e-8, 1e-6, 1e-4)


def _fixed_summary(stability, v_open):
    """JSON-ready cell of the sensitivity table from a `closed_loop.FixedDesignStability`."""
    speed = stability.flutter.speed
    return {"ratio": None if speed is None else speed / v_open,
            "unstable_at_scan_bottom": stability.flutter.unstable_at_start,
            "stable_at_design": stability.stable_at_design,
            "stable_from_scan_bottom": stability.stable_from_bottom}


def fixed_design_sensitivity(scenarios, options, design_speed_ratio, progress=True):
    """LQG fixed-design closed-loop flutter speed vs design speed ratio and vs load noise S, per flap.

    Parameters
    ----------
    scenarios : dict
        flap kind -> `flutter_sim.scenario.Scenario` (section, flap, Mach).
    options : dict
        `lqg.design` options (``q``, ``r``, ``state_weight``, ``noise`` mapping).
    design_speed_ratio : float
        Design speed ratio of the noise rows.
    progress : bool

    Returns
    -------
    dict
        ``{"design_speed_ratio": {ratio: {flap: cell}}, "load_noise": {S: {flap: cell}}}``,
        cell = ``{"ratio": v*_fc / v*_f or None, "unstable_at_scan_bottom", "stable_at_design",
        "stable_from_scan_bottom"}``.
    """
    default_load = options["noise"]["load_intensity"]
    cases = ([("design_speed_ratio", x, x, default_load) for x in SENSITIVITY_DESIGN_SPEED_RATIOS]
             + [("load_noise", w, design_speed_ratio, w) for w in SENSITIVITY_LOAD_NOISE])
    table = {"design_speed_ratio": {}, "load_noise": {}}
    computed = {}
    with tqdm(total=len(cases) * len(scenarios), desc="fixed-design sensitivity", disable=not progress or None,
              leave=False) as bar:
        for axis, value, ratio, load in cases:
            row = table[axis].setdefault(value, {})
            for kind, scenario in scenarios.items():
                key = (kind, ratio, load)
                if key not in computed:
                    open_loop = open_loop_flutter(scenario)
                    stability = closed_loop.fixed_design_flutter(
                        scenario_model(scenario), open_loop, ratio, "lqg",
                        dict(options, noise=dict(options["noise"], load_intensity=load)))
                    computed[key] = _fixed_summary(stability, open_loop.flutter_speed)
                row[kind] = computed[key]
                bar.update()
    return table


def _cell(cell):
    if cell["ratio"] is None:
        text = "stable over the scan"
    elif cell["unstable_at_scan_bottom"]:
        text = f"{cell['ratio']:.3f} (unstable at the scan bottom)"
    else:
        text = f"{cell['ratio']:.3f}"
    if not cell["stable_at_design"]:
        text += ", unstable at v*_d"
    return text


def _non_decreasing(values):
    """True when no value is None and each is >= the one before."""
    return all(a is not None and b is not None and b >= a for a, b in zip(values, values[1:]))


def _distinct_rows(sensitivity, design_speed_ratio, noise):
    """(design speed ratio, S) -> {flap: cell}; the default setting appears in both tables once."""
    rows = {(ratio, noise["load_intensity"]): row for ratio, row in sensitivity["design_speed_ratio"].items()}
    rows.update({(design_speed_ratio, w): row for w, row in sensitivity["load_noise"].items()})
    return rows


def sensitivity_section(sensitivity, kinds, design_speed_ratio, noise):
    """Markdown tables of `fixed_design_sensitivity` and a computed summary sentence."""
    sensor = noise["sensor_std"]
    lines = [
        "Sensitivity of the fixed LQG design: its closed-loop flutter speed (first instability scanning "
        "up from the scan bottom) in units of each flap's open-loop v*_f. A value below 1 means the "
        "compensator destabilises the wing below its open-loop flutter speed.",
        "",
        f"| design speed ratio (S = {noise['load_intensity']:g}, sensor std {sensor:g}) | "
        + " | ".join(kinds) + " |",
        "| --- |" + " --- |" * len(kinds),
    ]
    for ratio, row in sensitivity["design_speed_ratio"].items():
        lines.append(f"| {ratio:g} | " + " | ".join(_cell(row[k]) for k in kinds) + " |")
    lines += ["", f"| load noise S (design {design_speed_ratio:g} v*_f, sensor std {sensor:g}) | "
              + " | ".join(kinds) + " |", "| --- |" + " --- |" * len(kinds)]
    for w, row in sensitivity["load_noise"].items():
        lines.append(f"| {w:g} | " + " | ".join(_cell(row[k]) for k in kinds) + " |")
    settings = {(kind, ratio, w): cell for (ratio, w), row in _distinct_rows(sensitivity, design_speed_ratio, noise).items()
                for kind, cell in row.items()}
    losses = [key for key, cell in settings.items() if cell["ratio"] is not None and cell["ratio"] <= 1.0]
    lines += ["", f"{len(losses)} of the {len(settings)} settings lose stability at or below the open-loop "
              "flutter speed" + (": " + ", ".join(f"{kind} (design {ratio:g}, S {w:g})" for kind, ratio, w in losses)
                                 if losses else "") + ".", ""]
    return lines


def state_weight_section(results, kinds):
    """Markdown: the LQG's fixed-design flutter speed for each state-weight convention."""
    lines = ["### Where Q = q E is defined (LQG, same design speed and noise)", "",
             "paper: E on [xi, dxi/dtau, x_a] with x_a the ARMA state of Eq. 10, carried into the "
             "solver's balanced realization by the congruence Q' = T' Q T (every state kept: the "
             "truncation bound is " + ", ".join(
                 f"{k} {results[k]['compensator']['info'].get('truncation_bound', 0.0):.1g}" for k in kinds)
             + "); structural: E on the six structural states only; balanced: E on the "
             "force-balanced realization's states (the former convention).", "",
             "| flap | " + " | ".join(lqg.STATE_WEIGHTS) + " |", "| --- |" + " --- |" * len(lqg.STATE_WEIGHTS)]
    for kind in kinds:
        cells = []
        for weight in lqg.STATE_WEIGHTS:
            row = results[kind]["state_weights"][weight]
            text = ("none found" if row["increase_percent_fixed"] is None
                    else f"{row['closed_loop_flutter_speed_fixed']:.4f} ({row['increase_percent_fixed']:+.1f} %)")
            if not row["fixed_stable_from_scan_bottom"]:
                text += ", not stable from the scan bottom"
            cells.append(text)
        lines.append(f"| {kind} | " + " | ".join(cells) + " |")
    increases = {w: [results[k]["state_weights"][w]["increase_percent_fixed"] for k in kinds] for w in lqg.STATE_WEIGHTS}
    plain = results["plain"]["state_weights"]["paper"]["increase_percent_fixed"]
    lines += ["", "With the paper's convention the plain-flap increase is "
              + ("none found" if plain is None else f"{plain:+.1f} %")
              + (" (at least 15 %)." if plain is not None and plain >= 15 else " (below 15 %).")
              + " Increase non-decreasing with flap order: "
              + ", ".join(f"{w} {_holds(_non_decreasing(v))}" for w, v in increases.items()) + ".", ""]
    return lines


def _db(value):
    return "inf" if value is None else f"{value:+.1f}"


def families_section(families, kinds):
    """Markdown: the controller families side by side, per flap."""
    lines = ["### Controller families side by side (fixed design, Mach and design speed as above)", "",
             "lqg: the paper's LQG (Q on the paper's coordinates); hinf: H-infinity with the same "
             "weights and noise model (`flutter_controller.hinf`); pd: pitch-rate / flap-rate feedback "
             "tuned by the root-locus rule of `flutter_controller.pd`. Margins at the design speed with "
             "the loop broken at the actuator input (gain: lower / upper in dB); settling of the "
             "5 deg/s pitch-rate perturbation in seconds and in open-loop flutter cycles; the last "
             "column is the fixed design's flutter speed increase on a plant whose structural "
             "frequencies are 0.9 / 1.1 times the nominal ones.", "",
             "| flap | controller | fixed v*_fc (increase) | stable interval | settling [s] (cycles) | "
             "max abs(beta) / abs(beta_c) [deg] | gain margin [dB] | phase margin [deg] | freq. x0.9 / x1.1 |",
             "| --- |" + " --- |" * 8]
    for kind in kinds:
        for controller, results in families.items():
            res = results[kind]
            p = res["perturbation"]
            fixed = ("none found" if res["increase_percent_fixed"] is None
                     else f"{res['closed_loop_flutter_speed_fixed']:.4f} ({res['increase_percent_fixed']:+.1f} %)")
            interval = res["fixed_stable_interval"]
            interval = ("unstable at v*_d" if interval is None else
                        f"{interval[0]:.3f} - " + ("scan top" if interval[1] is None else f"{interval[1]:.3f}"))
            settle = ("not settled" if p["settling_time_s"] is None
                      else f"{p['settling_time_s']:.3f} ({p['settling_flutter_cycles']:.1f})")
            margins = res["margins_at_design_speed"]
            gain = "n/a" if margins is None else f"{_db(margins['gain_margin_lower_db'])} / {_db(margins['gain_margin_upper_db'])}"
            phase = "n/a" if margins is None or margins["phase_margin_deg"] is None else f"{margins['phase_margin_deg']:.1f}"
            detuned = " / ".join("none" if d["increase_percent_fixed"] is None else f"{d['increase_percent_fixed']:+.1f} %"
                                 for d in res["detuned_structural_frequencies"].values())
            lines.append(f"| {kind} | {controller} | {fixed} | {interval} | {settle} | "
                         f"{p['max_flap_deg']:.3f} / {p['max_flap_command_deg']:.3f} | {gain} | {phase} | {detuned} |")
    lines += ["", "![controller families](controller_families.png)", ""]
    return lines


def plot_families(families, kinds, path):
    """Bar charts per flap and controller: fixed-design increase [%] and settling [flutter cycles]."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    fig, axes = plt.subplots(1, 2, figsize=(10, 4))
    width = 0.8 / len(families)
    x = np.arange(len(kinds))
    for i, (controller, results) in enumerate(families.items()):
        increase = [results[k]["increase_percent_fixed"] or 0.0 for k in kinds]
        cycles = [results[k]["perturbation"]["settling_flutter_cycles"] or np.nan for k in kinds]
        axes[0].bar(x + i * width, increase, width, label=controller)
        axes[1].bar(x + i * width, cycles, width, label=controller)
    for ax, label in zip(axes, ("fixed-design flutter speed increase [%]", "settling [open-loop flutter cycles]")):
        ax.set_xticks(x + 0.4 - width / 2, kinds)
        ax.set_ylabel(label)
        ax.grid(True, axis="y", alpha=0.3)
        ax.axhline(0.0, color="k", lw=0.8)
    axes[0].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def closed_loop_section(results, q, r, design_speed_ratio, mach, noise, sensitivity, families):
    """Markdown of the closed-loop comparison.

    Parameters
    ----------
    results : dict
        flap kind -> `study.design_flap` summary, for every flap kind.
    q, r, design_speed_ratio, mach : float
        The settings the results were computed with.
    noise : dict
        The design noise model of the results (``load_intensity``, ``sensor_std``).
    sensitivity : dict
        `fixed_design_sensitivity` of the same flaps.
    families : dict
        controller name -> {flap kind: `study.design_flap` summary} (the side-by-side table).

    Returns
    -------
    str
    """
    plain = results["plain"]
    kinds = [k for k in flaps.FLAP_KINDS if k in results]
    lines = [
        "## Closed loop: LQG flutter suppression, the paper's claims next to ours",
        "",
        f"LQG with Q = {q:g} E on the paper's coordinates [xi, dxi/dtau, ARMA state of Eq. 10], "
        f"R = {r:g} (the paper's weights), measurements h/b, alpha, beta; the Kalman filter assumes "
        f"white disturbance load coefficients of intensity S = {noise['load_intensity']:g} s entering "
        f"the structural equations and sensors with std {noise['sensor_std']:g} m / rad per sample "
        f"(our choice, see the sensitivity below); Mach {mach:g}. *Fixed*: compensator designed once at "
        f"{design_speed_ratio:g} x the open-loop flutter speed and held; *scheduled*: redesigned at "
        "every speed (upper bound). Closed-loop flutter speed, as for the open loop: the first "
        "instability scanning up from the bottom of the scan "
        f"({closed_loop.SPEED_RANGE_RATIOS[0]:g} v*_f). Perturbation runs: the fixed design, "
        "sampled at 1 kHz. The paper's section has other structural parameters, so compare trends, "
        "not values.",
        "",
        "| flap | open-loop v*_f | fixed v*_fc (increase) | scheduled v*_fc | paper v*_fc | "
        "max abs(beta) at 1.05 v*_f [deg] | settling [s] |",
        "| --- | --- | --- | --- | --- | --- | --- |",
    ]
    for kind in kinds:
        res = results[kind]
        p = res["perturbation"]
        if res["closed_loop_flutter_speed_fixed"] is None:
            fixed = "none found"
        else:
            fixed = f"{res['closed_loop_flutter_speed_fixed']:.4f} ({res['increase_percent_fixed']:+.1f} %)"
            if res["fixed_unstable_at_scan_bottom"]:
                fixed += ", unstable at the scan bottom"
        settle = "not settled" if p["settling_time_s"] is None else f"{p['settling_time_s']:.3f}"
        lines.append(
            f"| {kind} | {res['open_loop_flutter_speed']:.4f} | {fixed} | "
            f"{_speed(res['closed_loop_flutter_speed_scheduled'], res['scan_top_speed'])} | "
            f"{PAPER['closed_loop'][kind]:.4f} | {p['max_flap_deg']:.2f} | {settle} |")
    lines += ["", "Point by point:", ""]

    increases = {k: results[k]["increase_percent_fixed"] for k in kinds}
    all_raised = all(v is not None and v > 0 for v in increases.values())
    lines.append(
        f"1. *The LQG raises the flutter speed* (paper: plain {PAPER['open_loop_plain']} -> "
        f"{PAPER['closed_loop']['plain']}, +{PAPER['increase_plain_percent']} %). Ours, fixed design: "
        + ", ".join(f"{k} {v:+.1f} %" if v is not None else f"{k} none" for k, v in increases.items())
        + f". {_holds(all_raised).capitalize()} in sign"
        + ("" if plain["increase_percent_fixed"] is None else
           f"; in size ours is {plain['increase_percent_fixed']:+.1f} % for the plain flap vs the "
           f"paper's +{PAPER['increase_plain_percent']} % (a different section; our fixed design at "
           f"{design_speed_ratio:g} v*_f holds up to {1 + plain['increase_percent_fixed'] / 100:.3f} v*_f; "
           "other design speeds in the sensitivity table).")
        + " The scheduled design stays stable "
        + ("over the whole scan for every flap (as LQG theory predicts for a redesign at each speed)."
           if all(results[k]["closed_loop_flutter_speed_scheduled"] is None for k in kinds) else
           "only up to the speeds in the table."))
    rows = _distinct_rows(sensitivity, design_speed_ratio, noise)
    unordered = [key for key, row in rows.items() if not _non_decreasing([row[k]["ratio"] for k in kinds])]
    increasing = _non_decreasing([results[k]["closed_loop_flutter_speed_fixed"] for k in kinds])
    morph_above = all(results[k]["increase_percent_fixed"] is not None
                      and plain["increase_percent_fixed"] is not None
                      and results[k]["increase_percent_fixed"] > plain["increase_percent_fixed"]
                      for k in kinds if k != "plain")
    lines.append(
        "2. *Morphing flaps gain more than the plain flap, and more with higher order* (paper: "
        "0.7206 < 0.7305 < 0.7328 < 0.7362). Ours (fixed, increase over each flap's own open-loop "
        f"speed): morphing above plain {_holds(morph_above)}; closed-loop speed non-decreasing with "
        f"order {_holds(increasing)}. Over the {len(rows)} settings of the sensitivity table, "
        f"v*_fc / v*_f is non-decreasing with order in {len(rows) - len(unordered)}"
        + ("" if not unordered else ", not at " + ", ".join(f"(design {ratio:g}, S {w:g})" for ratio, w in unordered))
        + ".")
    growth = {k: results[k]["perturbation"]["open_loop_growth_rate"] for k in kinds}
    lines.append(
        "3. *Above the open-loop flutter speed the open-loop response to a 5 deg/s pitch-rate "
        "perturbation grows* (paper Fig. 15). Ours, pitch growth rate at 1.05 v*_f: "
        + ", ".join(f"{k} {v:+.2f} 1/s" if v is not None else f"{k} n/a" for k, v in growth.items())
        + f". {_holds(all(v is not None and v > 0 for v in growth.values())).capitalize()}.")
    settling = {k: results[k]["perturbation"]["settling_time_s"] for k in kinds}
    within = all(v is not None and v <= PAPER["settling_s"] for v in settling.values())
    decays = all(v is not None for v in settling.values())
    lines.append(
        f"4. *The closed loop suppresses it within {PAPER['settling_s']} s* (paper Fig. 16). Ours, "
        "5 % settling time of the fixed design: "
        + ", ".join(f"{k} {v:.3f} s" if v is not None else f"{k} not settled" for k, v in settling.items())
        + f". Decay {_holds(decays)}; within {PAPER['settling_s']} s {_holds(within)}.")
    flap_deg = {k: results[k]["perturbation"]["max_flap_deg"] for k in kinds}
    smaller = all(flap_deg[k] < flap_deg["plain"] for k in kinds if k != "plain")
    lines.append(
        f"5. *Morphing flaps need a smaller deflection* (paper: plain {PAPER['max_flap_deg']['plain']} deg, "
        f"2nd-order morphing {PAPER['max_flap_deg']['morph2']} deg, 3rd/4th smaller still). Ours, max abs(beta): "
        + ", ".join(f"{k} {v:.2f} deg" for k, v in flap_deg.items())
        + f". Morphing below plain {_holds(smaller)}; "
        f"ratio morph2/plain {flap_deg['morph2'] / flap_deg['plain']:.2f} (paper "
        f"{PAPER['max_flap_deg']['morph2'] / PAPER['max_flap_deg']['plain']:.2f}).")
    compensator = {k: results[k]["compensator_max_real_part"] for k in kinds}
    lines.append(
        "6. *The controller's own roots stay in the left half-plane* (paper Fig. 14). Ours, largest "
        "real part of the fixed compensator's poles (eig(A - B K - L C) at the design speed): "
        + ", ".join(f"{k} {v:.3g}" for k, v in compensator.items())
        + f". {_holds(all(v < 0 for v in compensator.values())).capitalize()}.")
    from_bottom = {k: results[k]["fixed_stable_from_scan_bottom"] for k in kinds}
    lines.append(
        "7. *A fixed controller keeps the wing stable at every speed below its flutter speed* (what "
        "the paper's root loci, Fig. 14, show). Ours: "
        + ", ".join(f"{k} {describe_fixed_stability(results[k])}" for k in kinds)
        + f". {_holds(all(from_bottom.values())).capitalize()} for every flap.")
    poles = {k: (results[k]["regulator_least_damped_pole"], results[k]["regulator_least_damped_pole_r_over_100"])
             for k in kinds}
    insensitive = all(abs(a[0] - b[0]) < 0.1 * abs(a[0]) for a, b in poles.values())
    lines.append(
        "8. Why the settling is slow here: the least-damped pole of the regulator (A - B K) at "
        "1.05 v*_f, for r and for r / 100: "
        + ", ".join(f"{k} {a[0]:.4f}{a[1]:+.4f}i / {b[0]:.4f}{b[1]:+.4f}i" for k, (a, b) in poles.items())
        + (". A 100-fold cheaper control moves it by less than 10 %: the single-input LQR is at its "
           "cheap-control limit, where the finite closed-loop poles are fixed by the zeros of the "
           "beta_c-to-state transfer functions (in this model several lie near the flutter "
           "frequency), so no choice of q/r gives the paper's 0.1 s here." if insensitive else
           ". Cheaper control damps it further: the settling time depends on the weights."))
    lines += ["", "### Design speed and noise intensities of the fixed design (our choice, not the paper's)", ""]
    lines += sensitivity_section(sensitivity, kinds, design_speed_ratio, noise)
    lines += ["Figures: closed-loop root loci (paper Fig. 14) "
              + ", ".join(f"`root_locus_{k}.png`" for k in kinds)
              + "; open-loop perturbation (Fig. 15) "
              + ", ".join(f"`perturbation_open_{k}.png`" for k in kinds)
              + "; closed-loop perturbation (Fig. 16) "
              + ", ".join(f"`perturbation_closed_{k}.png`" for k in kinds) + ".", ""]
    lines += state_weight_section(results, kinds)
    lines += families_section(families, kinds)
    lines += [f"![closed-loop root locus {k}](root_locus_{k}.png)" for k in kinds]
    lines += [f"![closed-loop perturbation {k}](perturbation_closed_{k}.png)" for k in kinds]
    lines.append("")
    return "\n".join(lines)


FAMILIES = ("lqg", "hinf", "pd")


def turbulence_section(scenarios, out_dir):
    """Markdown: RMS open against closed loop under the scenarios' turbulence and sensors below
    flutter, per flap, and `turbulence_psd.png`."""
    if all(s.turbulence == "none" and s.gust_amplitude_m_s == 0 for s in scenarios.values()):
        return "\n## Response to turbulence\n\nThe aerodynamic source has no gust channel: not computed.\n"
    results = turbulence_response.turbulence_response(scenarios)
    turbulence_response.plot_psds(results, os.path.join(out_dir, "turbulence_psd.png"))
    base = next(iter(scenarios.values()))
    lines = ["", "## Response to turbulence below flutter", "",
             f"{base.turbulence} turbulence, sigma_w = {base.turbulence_sigma_m_s:.3f} m/s, "
             f"L = {base.turbulence_scale_m:g} m, sensors with std {base.measurement_noise} (m, rad, rad) per sample, "
             f"at {turbulence_response.DEFAULT_SPEED_RATIO:g} v*_f for "
             f"{turbulence_response.DEFAULT_DURATION_S:g} s; one seed ({base.seed}): the same gust record "
             "and sensor noise open and closed loop. RMS about zero.", ""]
    lines += turbulence_response.rms_table(results)
    lines += ["", "![PSD of the response to turbulence](turbulence_psd.png)", ""]
    return "\n".join(lines) + "\n"


def run(args):
    check_design_arguments(args)
    try:
        os.makedirs(args.output, exist_ok=True)
    except OSError as exc:
        raise InputError(f"--output: cannot create directory {args.output}: {exc.strerror}") from None
    scenarios = {kind: Scenario.from_mapping({"preset": args.preset, "params_file": args.params, "flap": kind,
                                              "mach": args.mach, "aero": args.aero, "duration_s": 3.0},
                                             source="options")
                 for kind in flaps.FLAP_KINDS}
    families = {name: {} for name in FAMILIES}
    with tqdm(total=len(FAMILIES) * len(flaps.FLAP_KINDS), desc="closed loop", unit="design", disable=None,
              leave=False) as bar:
        for name in FAMILIES:
            for kind in flaps.FLAP_KINDS:
                families[name][kind] = design_flap(scenarios[kind], name, design_options(args, name, "paper"),
                                                   args.design_speed_ratio, DEFAULT_SPEED_RATIO, plot_dir=args.output)
                bar.update()
    results = families["lqg"]
    options = design_options(args, "lqg", "paper")
    ratio = results["plain"]["design_speed_ratio"]
    sensitivity = fixed_design_sensitivity(scenarios, options, ratio)
    plot_families(families, list(flaps.FLAP_KINDS), os.path.join(args.output, "controller_families.png"))
    base = Scenario.from_mapping({"preset": args.preset, "params_file": args.params}, source="options")
    markdown, _ = write_open_loop_report(args.output, params=scenario_parameters(base), aero=args.aero)
    noise = {"load_intensity": args.design_load_noise, "sensor_std": args.design_sensor_noise}
    section = closed_loop_section(results, args.q, args.r, ratio, args.mach, noise, sensitivity, families)
    section += turbulence_section(scenarios, args.output)
    path = os.path.join(args.output, "report.md")
    try:
        with open(path, "w") as handle:
            handle.write(markdown.rstrip("\n") + "\n\n" + section)
    except OSError as exc:
        raise InputError(f"cannot write the report {path}: {exc.strerror}") from None
    print(path)
    return 0
