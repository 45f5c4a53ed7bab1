#!/usr/bin/env python3
"""ROM plant against full-order plant (vortex, Euler): where the ROM-designed loop holds.

Sections (the first argument):

* ``vortex [OUT_DIR] [--ratios 0.9 1.05 1.15]``: for each speed ratio and controller (none,
  lqg), the same scenario (pitch-rate kick of 5 deg/s, 1 s) on the ROM plant and on the
  full-order vortex plant; prints the pitch growth rate and frequency of each, their gap in
  units of omega_f, the largest pitch difference over the peak, and the ROM's own error against
  the solver at the flutter frequency (the yardstick). Writes ``full_vs_rom.csv`` and one PNG
  of the time histories per case into OUT_DIR.
* ``euler [--grid G1] [--small-grid G0] [--small-mach 0.5] [--mach 0.8] [--ratios ...]
  [--flaps plain morph4]``: writes docs/validation/full_order.md (+ PNGs, CSV) from the
  quality of the ALE mesh deformation (smallest cell area against flap angle, G0 and G1) and
  two studies on the Euler source: (1) small amplitude, transpiration, Mach 0.5, on
  --small-grid: ROM plant against full plant, open loop and LQG, below and above v*_f;
  (2) large amplitude, ALE (the grid moves and deforms with the motion), transonic Mach, on
  --grid: a 100 deg/s pitch-rate kick, open loop (limit cycle or unbounded growth, against
  speed; --long-ratios runs of --long-duration, on --long-grid, for the limit-cycle amplitude) and the LQG
  designed on the (transpiration) ROM at the plant speed with the actuator limits (+-15 deg,
  300 deg/s), per flap: the speed range where the ROM-designed law holds on the full plant
  (from the lowest speed run up to the first where it does not decay).
  Every case is saved under docs/validation/full_order/cases/ when done (with its CPU time
  and the solver settings it ran with), so a rerun resumes (``--redo`` recomputes).

Usage: .venv/bin/python scripts/full_plant_comparison.py vortex [OUT_DIR] [--ratios ...]
       nice -n 5 .venv/bin/python scripts/full_plant_comparison.py euler [options]
"""
import argparse
import csv
import hashlib
import json
import math
import os
import sys
import time

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
for package in ("flutter_sim", "flutter_controller"):
    sys.path.insert(0, os.path.join(ROOT, "src", package))

from flutter_controller.builtin import make_controller  # noqa: E402
from flutter_controller.simulation import plot_responses, simulate  # noqa: E402
from flutter_sim.errors import InputError  # noqa: E402
from flutter_sim.rom import frequency_response, training_source  # noqa: E402
from flutter_sim.scenario import Scenario, open_loop_flutter, plant_config, plant_speed, scenario_model  # noqa: E402

OUT = os.path.join(ROOT, "docs", "validation")
PARTS = os.path.join(OUT, "full_order")
CASES = os.path.join(PARTS, "cases")
# The committed record of the large-amplitude study (CPU hours of full-plant runs): every
# generation keeps the rows and pitch histories of the cases it does not run itself, so a study
# can be extended flap by flap on a machine whose case cache is empty.
LARGE_CSV = os.path.join(PARTS, "large_amplitude.csv")
LARGE_HISTORIES = os.path.join(PARTS, "large_amplitude_pitch.npz")
TEXT_FIELDS = ("key", "flap", "controller", "plant", "motion", "grid", "status", "solver", "commit", "verdict")
LARGE_KICK_DEG_S = 100.0
# Envelope: max |alpha| per window longer than the flutter period (2 pi / omega_f <= 0.113 s
# here); classes by the rate of its change from the first window to the last.
ENVELOPE_WINDOW_S = 0.12
# Runs of LONG_RUN_S and more (the long open-loop runs): windows longer than the amplitude
# modulation of the large-amplitude limit cycle (its envelope repeats about every 0.3 s at
# 1.5 v*_f on G0, Mach 0.8), so that a steady modulated cycle reads as steady.
LONG_RUN_S = 2.0
LONG_ENVELOPE_WINDOW_S = 0.5
STEADY_RATE_PER_S = 0.5
# A limit cycle has settled when its envelope changes by less than this rate (1.2 % per
# 0.12 s window, 5 % per 0.5 s window).
SETTLED_RATE_PER_S = 0.1
MESH_ANGLES_DEG = (10, 20, 25, 30, 35, 40)


def growth_and_frequency(result, after_s=0.1):
    """Rate [1/s] and angular frequency [rad/s] of the pitch peaks after ``after_s``."""
    pitch, t = result.pitch, result.time_s
    peaks = [k for k in range(1, pitch.size - 1)
             if pitch[k] > pitch[k - 1] and pitch[k] >= pitch[k + 1] and t[k] > after_s]
    return np.polyfit(t[peaks], np.log(pitch[peaks]), 1)[0], 2 * math.pi / np.mean(np.diff(t[peaks]))


def vortex_section(argv):
    parser = argparse.ArgumentParser(prog="full_plant_comparison.py vortex")
    parser.add_argument("out_dir", nargs="?", default="full_vs_rom")
    parser.add_argument("--ratios", type=float, nargs="+", default=[0.9, 1.05, 1.15])
    parser.add_argument("--duration", type=float, default=1.0)
    args = parser.parse_args(argv)
    os.makedirs(args.out_dir, exist_ok=True)

    base = Scenario(duration_s=args.duration).quiet()
    model, flutter = scenario_model(base), open_loop_flutter(base)
    a, b, c, d = model.rom.continuous()
    exact = training_source(model.params, base.flap, base.mach, base.aero).frequency_response(flutter.reduced_frequency)
    rom_error = np.linalg.norm(frequency_response(a, b, c, d, flutter.reduced_frequency)[0] - exact, 2) / np.linalg.norm(exact, 2)
    omega_f = flutter.frequency_ratio * model.params.omega_alpha
    print(f"ROM held-out NRMSE [C_l, C_m, C_beta] = {np.round(100 * model.rom.validation_nrmse, 3)} %; "
          f"error at the flutter frequency k_f = {flutter.reduced_frequency:.4f}: {100 * rom_error:.3f} % "
          f"(x omega_f = {omega_f:.1f} rad/s: {rom_error * omega_f:.3f} 1/s)")
    rows = []
    header = ["speed_ratio", "controller", "rate_rom_per_s", "rate_full_per_s", "freq_rom_rad_s",
              "freq_full_rad_s", "rate_gap_over_omega_f", "max_pitch_diff_over_peak"]
    print(" ".join(f"{h:>14}" for h in header))
    for ratio in args.ratios:
        for controller in ("none", "lqg"):
            results = []
            for kind in ("rom", "full"):
                scenario = base.with_changes(speed_ratio=ratio, plant=kind)
                results.append(simulate(scenario, make_controller(controller, scenario)))
            (rate_r, freq_r), (rate_f, freq_f) = (growth_and_frequency(r) for r in results)
            diff = np.max(np.abs(results[0].pitch - results[1].pitch)) / np.max(np.abs(results[0].pitch))
            row = [ratio, controller, rate_r, rate_f, freq_r, freq_f, abs(rate_f - rate_r) / omega_f, diff]
            rows.append(row)
            print(" ".join(f"{v:>14.4g}" if isinstance(v, float) else f"{v:>14}" for v in row))
            plot_responses(results, os.path.join(args.out_dir, f"full_vs_rom_{ratio:g}_{controller}.png"),
                           title=f"v* = {ratio:g} v*_f, {controller}", labels=["ROM plant", "full-order plant"])
    with open(os.path.join(args.out_dir, "full_vs_rom.csv"), "w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(header)
        writer.writerows(rows)


# ---- Euler ---------------------------------------------------------------------------------

class _RecordingPlant:
    """A plant whose steps are recorded, so that a run the full plant cannot finish (the flow
    solver diverges, the coupling does not converge) keeps its history up to there."""

    def __init__(self, plant):
        self.plant, self.states, self.applied = plant, [], []

    def __getattr__(self, name):
        return getattr(self.plant, name)

    def reset(self, *args):
        self.states, self.applied = [], []
        return self.plant.reset(*args)

    def step(self, command):
        self.states.append(self.plant.state.copy())
        applied = self.plant.step(command)
        self.applied.append(applied)
        return applied


def _full_plant(scenario, motion):
    """The full-order Euler plant of ``scenario`` with the source in ``motion`` mode (the ROM and
    the controller's model stay those of the scenario: transpiration)."""
    from flutter_sim.aero.euler_stepping import EulerStepper
    from flutter_sim.full_plant import FullOrderPlant, aerodynamic_step

    model, v_star, config = scenario_model(scenario), plant_speed(scenario), plant_config(scenario)
    source = training_source(model.params, scenario.flap, scenario.mach, "euler", grid=scenario.aero_grid,
                             motion=motion, progress=False)
    return FullOrderPlant(model, v_star, EulerStepper(source, aerodynamic_step(model.params, v_star, config.dt_s)), config)


def _git_commit():
    import subprocess

    try:
        return subprocess.run(["git", "-C", ROOT, "rev-parse", "--short", "HEAD"], capture_output=True, text=True,
                              check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def _envelope_window(duration_s):
    """Envelope window [s] of a run of ``duration_s``: ENVELOPE_WINDOW_S, or for runs of
    LONG_RUN_S and more LONG_ENVELOPE_WINDOW_S."""
    return LONG_ENVELOPE_WINDOW_S if duration_s >= LONG_RUN_S else ENVELOPE_WINDOW_S


def _case_metrics(time_s, state, applied, limit_rad, rate_limit_rad_s, window):
    """Envelope metrics of a run: max |alpha| over windows of ``window`` [s] (longer than the
    flutter period): the first after 0.05 s, the last two; the late rate is
    ln(last / second last) / window [1/s] (the kick's transient has died out); and the smallest
    of the ENVELOPE_WINDOW_S envelopes over the last two windows (the low end of a modulated
    oscillation)."""
    pitch = np.abs(state[:, 1])
    end = time_s[-1]

    def envelope(lo, hi):
        return float(np.max(pitch[(time_s > lo) & (time_s <= hi)]))

    enough = end >= 0.05 + 2 * window
    nan = float("nan")
    first = envelope(0.05, 0.05 + window) if enough else nan
    last = envelope(end - window, end) if enough else nan
    before = envelope(end - 2 * window, end - window) if enough else nan
    short = [envelope(end - (k + 1) * ENVELOPE_WINDOW_S, end - k * ENVELOPE_WINDOW_S)
             for k in range(int(round(2 * window / ENVELOPE_WINDOW_S)))] if enough else [nan]
    return {"window_s": window, "first_envelope_deg": math.degrees(first),
            "max_pitch_deg": math.degrees(float(np.max(pitch))),
            "final_envelope_deg": math.degrees(last), "late_envelope_min_deg": math.degrees(min(short)),
            "late_rate_per_s": float(np.log(last / before) / window) if enough else nan,
            "max_flap_deg": math.degrees(float(np.max(np.abs(state[:, 2])))),
            "saturated_fraction": float(np.mean(np.abs(np.abs(applied) - limit_rad) < 1e-12)) if limit_rad else 0.0,
            "rate_limited_fraction": (float(np.mean(np.abs(np.diff(applied)) >= rate_limit_rad_s * (time_s[1] - time_s[0])
                                                    * (1 - 1e-9))) if rate_limit_rad_s and applied.size > 1 else 0.0),
            "simulated_s": float(time_s[-1] + time_s[1]) if time_s.size > 1 else 0.0}


def _classify(metrics, status):
    """grows (late rate above STEADY_RATE_PER_S), decays (the last envelope below half the
    first), else bounded (neither: a steady or slowly changing amplitude)."""
    if status != "ok":
        return status
    rate = metrics["late_rate_per_s"]
    if not math.isfinite(rate):
        return "too short to tell"
    if rate > STEADY_RATE_PER_S:
        return "grows"
    if metrics["final_envelope_deg"] < 0.5 * metrics["first_envelope_deg"]:
        return "decays"
    settled = ("settled" if abs(rate) < SETTLED_RATE_PER_S else
               f"not settled at {metrics['simulated_s']:.3g} s")
    return f"bounded, {metrics['final_envelope_deg']:.2f} deg ({settled})"


def _run_case(key, scenario, controller_name, plant_kind, motion, redo):
    """Run (or load) one case; returns its saved record (metrics, status, histories)."""
    path = os.path.join(CASES, key + ".npz")
    limit = math.radians(scenario.flap_angle_limit_deg) if scenario.flap_angle_limit_deg else 0.0
    rate_limit = math.radians(scenario.flap_rate_limit_deg_s) if scenario.flap_rate_limit_deg_s else 0.0
    window = _envelope_window(scenario.duration_s)
    if os.path.exists(path) and not redo:
        with np.load(path) as data:
            record, time_s, state, applied = json.loads(str(data["record"])), data["time_s"], data["state"], data["applied"]
        record.update(_case_metrics(time_s, state, applied, limit, rate_limit, window))   # the metrics as defined now
        record["key"] = key
        record["verdict"] = _classify(record, record["status"])
        return record, time_s, state, applied
    controller = make_controller(controller_name, scenario)
    from flutter_sim.scenario import build_plant

    plant = _RecordingPlant(build_plant(scenario) if plant_kind == "rom" else _full_plant(scenario, motion))
    solver = plant.plant.stepper.settings()["source"] if plant_kind == "full" else {}
    status, start = "ok", time.process_time()
    try:
        simulate(scenario, controller, plant=plant, progress=True)
    except InputError as exc:
        status = f"stopped at {len(plant.states) * scenario.dt_s:.3f} s: {exc}"
    cpu = time.process_time() - start
    state = np.array(plant.states)
    applied = np.array(plant.applied)
    time_s = scenario.dt_s * np.arange(len(state))
    record = {"key": key, "flap": scenario.flap, "speed_ratio": scenario.speed_ratio, "controller": controller_name,
              "plant": plant_kind, "motion": motion, "mach": scenario.mach, "grid": scenario.aero_grid,
              "v_star": plant_speed(scenario), "status": status, "cpu_s": cpu,
              "solver": json.dumps({k: solver[k] for k in ("version", "dual_time", "scheme") if k in solver}),
              "commit": _git_commit(),
              **_case_metrics(time_s, state, applied, limit, rate_limit, window)}
    record["verdict"] = _classify(record, status)
    os.makedirs(CASES, exist_ok=True)
    np.savez(path, record=json.dumps(record), time_s=time_s, state=state, applied=applied)
    return record, time_s, state, applied


def _small_amplitude(args, bar):
    """ROM vs full plant at Mach args.small_mach, transpiration, 5 deg/s kick, 0.4 s."""
    base = Scenario(aero="euler", mach=args.small_mach, aero_grid=args.small_grid, duration_s=0.4).quiet()
    model, flutter = scenario_model(base), open_loop_flutter(base)
    omega_f = flutter.frequency_ratio * model.params.omega_alpha
    nrmse = float(np.max(model.rom.validation_nrmse))
    lines = [f"## Small amplitude: ROM plant against full plant (Euler {args.small_grid}, Mach {args.small_mach:g}, "
             "transpiration)", "",
             f"Open-loop v*_f of the {args.small_grid} ROM {flutter.flutter_speed:.4f} (omega_f/omega_alpha "
             f"{flutter.frequency_ratio:.3f}); 5 deg/s pitch-rate kick, 0.4 s, quiet sensors, actuator limits on. "
             f"Yardstick: the ROM's largest held-out NRMSE ({100 * nrmse:.2f} %) x omega_f = {nrmse * omega_f:.3f} 1/s "
             "(a relative load error e moves a root by about e |lambda|).", "",
             "| v* / v*_f | controller | rate ROM [1/s] | rate full [1/s] | gap [1/s] | freq ROM / full [rad/s] "
             "| max pitch difference / peak | full plant CPU [s] |", "| --- | --- | --- | --- | --- | --- | --- | --- |"]
    for ratio in args.small_ratios:
        for controller in ("none", "lqg"):
            scenario = base.with_changes(speed_ratio=ratio)
            runs = {}
            for kind in ("rom", "full"):
                key = f"small_{args.small_grid}_M{args.small_mach:g}_{ratio:g}_{controller}_{kind}"
                runs[kind] = _run_case(key, scenario, controller, kind, "transpiration", args.redo)
                bar.update()
            (rom_record, t, rom_state, _), (full_record, _, full_state, _) = runs["rom"], runs["full"]
            rates = [growth_and_frequency(_Pitch(t, s), after_s=0.05) for s in (rom_state, full_state)]
            peak = np.max(np.abs(rom_state[:, 1]))
            n = min(len(rom_state), len(full_state))
            diff = np.max(np.abs(rom_state[:n, 1] - full_state[:n, 1])) / peak
            lines.append(f"| {ratio:g} | {controller} | {rates[0][0]:+.3f} | {rates[1][0]:+.3f} | "
                         f"{abs(rates[1][0] - rates[0][0]):.3f} | {rates[0][1]:.1f} / {rates[1][1]:.1f} | "
                         f"{100 * diff:.1f} % | {full_record['cpu_s']:.0f} |")
    return lines


def _mesh_quality():
    """Smallest cell area over its rest area against flap angle (both signs), G0 and G1: the
    interior carried by each wall node's displacement (the deformation before the fix, still
    the plain flap's) against `motion.flap_deformed_nodes` (the one the ALE runs use)."""
    from flutter_sim.aero.euler.grid import make_grid
    from flutter_sim.aero.euler.motion import SectionKinematics, flap_blending, flap_deformed_nodes
    from flutter_sim.aero.euler.solver import grid_metrics
    from flutter_sim.scenario import scenario_parameters

    params = scenario_parameters(Scenario())
    lines = ["## ALE mesh deformation: smallest cell area against flap angle", "",
             "Smallest ratio of a cell's area to its rest area over the grid, the worse of +-beta (the flap "
             f"deformation alone; pitch and plunge move the grid rigidly). a = {params.a:g}, c = {params.hinge_c:g}. "
             "*Carried*: every node moved by its wall node's displacement times the raised-cosine weight "
             "(one chord of arc length along its grid line): the deformation before the fix, kept for the plain flap. "
             "*Now*: `motion.flap_deformed_nodes`, for a morphing flap the camber line at the node's own abscissa "
             "(a vertical shear: its Jacobian does not involve the camber's slope, which is "
             "n tan(beta) at the trailing edge, where the O-grid lines leave the wall nearly tangentially). "
             "Below 0: folded cells (the run stops).", "",
             "| grid | flap | deformation | " + " | ".join(f"{a} deg" for a in MESH_ANGLES_DEG) + " |",
             "| --- | --- | --- | " + " | ".join("---" for _ in MESH_ANGLES_DEG) + " |"]
    wall_layer = {}
    for name in ("G0", "G1"):
        grid = make_grid(name)
        rest = grid_metrics(grid.x, grid.y)[4]
        blend = flap_blending(grid.x, grid.y)
        for flap, order in (("plain", 1), ("morph4", 4)):
            kin = SectionKinematics(params.a, params.hinge_c, order)

            def carried(beta):
                xf, yf = kin.displaced(grid.x[:, 0], grid.y[:, 0], (0.0, 0.0, beta))
                return grid.x + blend * (xf - grid.x[:, 0])[:, None], grid.y + blend * (yf - grid.y[:, 0])[:, None]

            def now(beta):
                return flap_deformed_nodes(kin, grid.x, grid.y, blend, beta)

            for label, nodes in (("carried", carried), ("now", now)):
                if flap == "plain" and label == "now":
                    continue   # the same deformation
                ratios = [min(float((grid_metrics(*nodes(sign * math.radians(angle)))[4] / rest).min())
                              for sign in (1.0, -1.0)) for angle in MESH_ANGLES_DEG]
                lines.append(f"| {name} | {flap} | {label if flap != 'plain' else 'carried (= now)'} | "
                             + " | ".join(f"{r:+.3f}" for r in ratios) + " |")
        # the plain flap's wall layer alone (the cells on the airfoil), G1 at 30 and 40 deg
        kin = SectionKinematics(params.a, params.hinge_c, 1)
        wall_layer[name] = [min(float((grid_metrics(*flap_deformed_nodes(kin, grid.x, grid.y, blend, sign * math.radians(a)))[4]
                                       / rest)[:, 0].min()) for sign in (1.0, -1.0)) for a in (30, 40)]
    lines += ["", "The plain flap's smallest area ratio is close to that of its wall cells (the wall layer alone: "
              + "; ".join(f"{name} {w[0]:.3f} at 30 deg, {w[1]:.3f} at 40 deg" for name, w in wall_layer.items())
              + "; on G1 the hinge's cells): there the lower surface aft of the hinge, rotating about the hinge on the chord line, runs into the fixed "
              "surface ahead of it once t sin(beta) exceeds the wall spacing. That is the plain flap's kinematics, "
              "not the interior deformation."]
    return lines


class _Pitch:
    """The two fields of a SimulationResult `growth_and_frequency` reads."""

    def __init__(self, time_s, state):
        self.time_s, self.pitch = time_s, state[:, 1]


def _large_cases(args):
    """The large-amplitude cases the arguments ask for, in run order: (key, grid, flap, speed
    ratio, controller, plant kind, duration [s]). The study's cases (--grid, --duration) first,
    then per open-loop flap the long open-loop runs (--long-grid, --long-duration)."""
    cases = []
    open_loop_ratios = args.ratios if args.open_loop_ratios is None else args.open_loop_ratios
    for flap in args.flaps:
        for ratio in sorted(set(args.ratios) | set(open_loop_ratios)):
            for controller in args.controllers:
                if controller == "none" and (flap not in args.open_loop_flaps or ratio not in open_loop_ratios):
                    continue
                if controller != "none" and ratio not in args.ratios:
                    continue
                cases += [(args.grid, flap, ratio, controller, kind, args.duration) for kind in ("rom", "full")]
        if flap in args.open_loop_flaps:   # long open-loop runs: a limit cycle, or growth without bound?
            cases += [(args.long_grid or args.grid, flap, ratio, "none", kind, args.long_duration)
                      for ratio in args.long_ratios for kind in ("rom", "full")]
    return [(_large_case_key(args, *case), *case) for case in cases]


def _large_case_key(args, grid, flap, ratio, controller, kind, duration):
    """File name (no extension) of a large-amplitude case under CASES."""
    return f"large_{grid}_M{args.mach:g}_{flap}_{ratio:g}_{controller}_{kind}_{duration:g}s{_solver_tag()}"


def _solver_tag():
    """Suffix of the case keys of the large-amplitude study by the solver's settings: "" for the
    single-grid defaults (the keys from before multigrid), else "_s" and a digest of every
    setting (`SchemeSettings.as_dict`, what keys the base-flow and ROM caches), so a case
    computed with other settings (multigrid levels, correction factors, dissipation) is never
    taken for this one."""
    from flutter_sim.aero.euler.solver import SchemeSettings

    settings = SchemeSettings().as_dict()
    if settings == SchemeSettings(multigrid_levels=1).as_dict():
        return ""
    return "_s" + hashlib.sha256(json.dumps(settings, sort_keys=True).encode()).hexdigest()[:8]


def _large_amplitude(args, bar):
    """ALE at transonic Mach: open loop (limit cycle?) and the ROM-designed LQG, per flap.

    Returns the case records and ``{key: (time_s, alpha)}``."""
    records, histories, flutter_speeds = [], {}, {}
    for key, grid, flap, ratio, controller, kind, duration in _large_cases(args):
        # with --cached-only the ROM case runs with its full twin
        full_key = _large_case_key(args, grid, flap, ratio, controller, "full", duration)
        if args.cached_only and not os.path.exists(os.path.join(CASES, full_key + ".npz")):
            bar.update()
            continue
        base = Scenario(aero="euler", mach=args.mach, aero_grid=grid, flap=flap, duration_s=duration,
                        pitch_rate_deg_s=LARGE_KICK_DEG_S).quiet()
        if (grid, flap) not in flutter_speeds:
            flutter_speeds[(grid, flap)] = open_loop_flutter(base).flutter_speed
        record, time_s, state, _ = _run_case(key, base.with_changes(speed_ratio=ratio), controller, kind, "ale",
                                             args.redo)
        record["flutter_speed"], record["duration_s"] = flutter_speeds[(grid, flap)], duration
        records.append(record)
        histories[key] = (time_s, state[:, 1])
        bar.update()
    return records, histories


def _speed_range(verdicts):
    """The speed range of ``{ratio: verdict}`` where the verdict is "decays": every ratio from
    the lowest up to the first that does not decay (text)."""
    ratios = sorted(verdicts)
    failed = next((ratio for ratio in ratios if verdicts[ratio] != "decays"), None)
    held = [ratio for ratio in ratios if failed is None or ratio < failed]
    if not held:
        return f"none (fails at {failed:g})" if failed is not None else "-"
    text = f"{held[0]:g}-{held[-1]:g}" if len(held) > 1 else f"{held[0]:g}"
    return text + (f"; fails from {failed:g}" if failed is not None else " (all run)")


def _flaps(records):
    """The flaps of `records` in `FLAP_KINDS` order."""
    from flutter_sim.flaps import FLAP_KINDS
    return [flap for flap in FLAP_KINDS if any(r["flap"] == flap for r in records)]


def _large_tables(args, records):
    long_grid = args.long_grid or args.grid
    lines = [f"## Large amplitude: ALE, Mach {args.mach:g}, Euler {args.grid} (long open-loop runs on {long_grid})", "",
             f"{LARGE_KICK_DEG_S:g} deg/s pitch-rate kick, {args.duration:g} s on {args.grid} (and the long open-loop runs, "
             f"{args.long_duration:g} s on {long_grid}), quiet sensors; the full plant's source "
             "moves and deforms the grid with the motion (ALE), the ROM and the LQG are those of the transpiration "
             "source on the same grid (the LQG designed at the plant speed, actuator limits +-15 deg, 300 deg/s). "
             f"Envelope: max |alpha| per window of {ENVELOPE_WINDOW_S:g} s (longer than the flutter period; runs "
             f"of {LONG_RUN_S:g} s and more: {LONG_ENVELOPE_WINDOW_S:g} s, longer than the amplitude modulation of "
             "the large limit cycles), the first after 0.05 s and the last; rate: ln(last / the one before) / window. "
             f"Verdict: grows (rate > {STEADY_RATE_PER_S:g} 1/s), decays (last envelope below half the first), "
             "else bounded; the ROM plant is linear (the actuator limits are its only nonlinearity). Largest: "
             "max |alpha| over the run.", "",
             f"A long open-loop run has *settled* when |rate| < {SETTLED_RATE_PER_S:g} 1/s. CPU: process time of the "
             "run itself (the steady flow, the ROM, the LQG design and the Jacobian are set up before it), at nice 19 "
             "on a shared 2-core machine.", "",
             "| grid | flap | v* / v*_f | v* | controller | plant | run [s] | envelope first / last, largest [deg] "
             "| rate [1/s] | max flap [deg] | steps at the angle / rate limit | verdict | CPU [s] |",
             "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for r in records:
        lines.append(f"| {r['grid']} | {r['flap']} | {r['speed_ratio']:g} | {r['v_star']:.4f} | {r['controller']} | "
                     f"{r['plant']} | {r['simulated_s']:.3g} | "
                     f"{r['first_envelope_deg']:.3f} / {r['final_envelope_deg']:.3f}, {r['max_pitch_deg']:.3f} | "
                     f"{r['late_rate_per_s']:+.2f} | "
                     f"{r['max_flap_deg']:.2f} | {100 * r['saturated_fraction']:.0f} / {100 * r['rate_limited_fraction']:.0f} % | "
                     f"{r['verdict']} | {r['cpu_s']:.0f} |")
    settings = {}
    for r in records:
        if r["plant"] == "full":
            settings.setdefault(r.get("solver", "{}"), []).append(r)
    lines += [""] + [f"Full-plant solver settings `{solver}` (commits "
                     f"{', '.join(sorted({x.get('commit', 'unknown') for x in rows}))}): "
                     f"{len(rows)} case(s), {sum(x['cpu_s'] for x in rows) / 60:.1f} CPU min in all."
                     for solver, rows in settings.items()]
    lines += ["", f"### Where the ROM-designed LQG holds on the full plant ({args.grid}, {args.duration:g} s runs)", "",
              "Held: the verdict is *decays*; the range runs from the lowest speed run up to the first that does not "
              "decay (the true limit lies between the last held and the first failed ratio).", "",
              "| flap | speed ratios run | LQG holds on the full Euler plant (ALE) | on the ROM plant "
              "| LQG verdicts, full plant |",
              "| --- | --- | --- | --- | --- |"]
    for flap in _flaps(records):
        closed = {(r["plant"], r["speed_ratio"]): r for r in records
                  if r["flap"] == flap and r["controller"] == "lqg" and r["grid"] == args.grid}
        ratios = sorted({ratio for _, ratio in closed})

        def held(plant):
            return _speed_range({ratio: closed[(plant, ratio)]["verdict"] for ratio in ratios if (plant, ratio) in closed})

        verdicts = "; ".join(f"{ratio:g}: {closed[('full', ratio)]['verdict']}" for ratio in ratios
                             if ("full", ratio) in closed) or "-"
        lines.append(f"| {flap} | {', '.join(f'{x:g}' for x in ratios)} | {held('full')} | {held('rom')} | {verdicts} |")
    lines += ["", "### Open loop: amplitude against speed", "",
              "The pitch envelope over the last window of each open-loop run (window as above), full plant against "
              "ROM plant (a limit cycle when the full plant's run is *bounded* and settled); low: the smallest "
              f"{ENVELOPE_WINDOW_S:g} s envelope over the last two windows (a modulated cycle swings between the two).",
              "", "| flap | grid | run [s] | v* / v*_f | full plant: last envelope (low) [deg], rate [1/s], verdict "
              "| ROM plant: last envelope [deg], verdict |", "| --- | --- | --- | --- | --- | --- |"]
    opened = {(r["flap"], r["grid"], r["duration_s"], r["speed_ratio"], r["plant"]): r
              for r in records if r["controller"] == "none"}
    for flap, grid, run, ratio in sorted({key[:4] for key in opened}):
        full, rom = opened.get((flap, grid, run, ratio, "full")), opened.get((flap, grid, run, ratio, "rom"))
        full_text = (f"{full['final_envelope_deg']:.2f} ({full['late_envelope_min_deg']:.2f}), "
                     f"{full['late_rate_per_s']:+.2f}, {full['verdict']}" if full
                     else "not run")
        rom_text = f"{rom['final_envelope_deg']:.3g}, {rom['verdict']}" if rom else "-"
        lines.append(f"| {flap} | {grid} | {run:g} | {ratio:g} | {full_text} | {rom_text} |")
    return lines


def _case_identity(record):
    """A large-amplitude case without its solver tag: (grid, flap, speed ratio, controller, plant, duration)."""
    return (record["grid"], record["flap"], float(record["speed_ratio"]), record["controller"], record["plant"],
            float(record["duration_s"]))


def _kept_records(computed):
    """Rows of the committed `LARGE_CSV` whose case this generation did not compute (numbers
    parsed back; a file of another layout is an InputError), and the pitch histories of
    `LARGE_HISTORIES` that belong to them ``{key: (time_s, alpha)}``."""
    if not os.path.exists(LARGE_CSV):
        return [], {}
    done = {r["key"] for r in computed} | {_case_identity(r) for r in computed}
    kept = []
    with open(LARGE_CSV, newline="") as handle:
        for row in csv.DictReader(handle):
            try:
                record = {name: value if name in TEXT_FIELDS else float(value) for name, value in row.items()}
                identity = _case_identity(record)
            except (KeyError, TypeError, ValueError) as exc:
                raise InputError(f"{LARGE_CSV}: not a large-amplitude case table ({type(exc).__name__}: {exc})") from None
            if record["key"] not in done and identity not in done:
                kept.append(record)
    histories = {}
    if os.path.exists(LARGE_HISTORIES):
        with np.load(LARGE_HISTORIES) as data:
            for record in kept:
                if f"{record['key']}/time_s" in data.files:
                    histories[record["key"]] = (data[f"{record['key']}/time_s"], data[f"{record['key']}/alpha"])
    return kept, histories


def _write_ledger(records, histories):
    """`LARGE_CSV` and `LARGE_HISTORIES` (pitch in float32: the plot's resolution) of `records`."""
    with open(LARGE_CSV, "w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=list(records[0]))
        writer.writeheader()
        writer.writerows(records)
    arrays = {}
    for key, (time_s, alpha) in histories.items():
        arrays[f"{key}/time_s"] = np.asarray(time_s, np.float32)
        arrays[f"{key}/alpha"] = np.asarray(alpha, np.float32)
    np.savez_compressed(LARGE_HISTORIES, **arrays)


def _plot_large(args, records, histories, path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    long_grid = args.long_grid or args.grid
    fig, axes = plt.subplots(2, 2, figsize=(13, 8))
    axes = axes.ravel()
    for r in records:
        if r["controller"] == "none" and r["plant"] == "full" and r["key"] in histories:
            time_s, alpha = histories[r["key"]]
            axes[3].plot(time_s, np.degrees(alpha), lw=0.6,
                         label=f"{r['flap']}, {r['speed_ratio']:g} v*_f, {r['grid']}, {r['simulated_s']:.3g} s")
    without = sum(r["controller"] == "none" and r["plant"] == "full" and r["key"] not in histories for r in records)
    if without:
        axes[3].text(0.5, 0.5, f"{without} open-loop full-plant run(s) without a kept pitch history\n"
                     "(computed before the study kept them: see this figure's git history)",
                     transform=axes[3].transAxes, ha="center", va="center", fontsize=8)
    axes[3].set_title("open loop, full Euler plant (ALE): alpha(t)")
    axes[3].set_xlabel("t [s]")
    axes[3].set_ylabel("alpha [deg]")
    axes[3].grid(True, alpha=0.3)
    axes[3].legend(fontsize=6)
    panels = ((axes[0], "none", args.grid, args.duration, f"open loop ({args.grid}, {args.duration:g} s)"),
              (axes[1], "lqg", args.grid, args.duration, f"LQG designed on the ROM ({args.grid}, {args.duration:g} s)"),
              (axes[2], "none", long_grid, args.long_duration, f"open loop ({long_grid}, {args.long_duration:g} s)"))
    for axis, controller, grid, duration, title in panels:
        for flap in _flaps(records):
            for plant, style in (("full", "o-"), ("rom", "s--")):
                rows = sorted((r for r in records if r["flap"] == flap and r["controller"] == controller
                               and r["plant"] == plant and r["grid"] == grid
                               and r["duration_s"] == duration), key=lambda r: r["speed_ratio"])
                if rows:
                    axis.semilogy([r["speed_ratio"] for r in rows], [r["final_envelope_deg"] for r in rows], style,
                                  label=f"{flap}, {plant} plant")
        axis.set_title(f"{title}, Mach {args.mach:g}, ALE")
        axis.set_xlabel("v* / v*_f")
        axis.set_ylabel(f"max |alpha| over the last {_envelope_window(duration):g} s [deg]")
        axis.grid(True, which="both", alpha=0.3)
        axis.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def euler_section(argv):
    from tqdm import tqdm

    parser = argparse.ArgumentParser(prog="full_plant_comparison.py euler")
    parser.add_argument("--grid", default="G1", help="grid of the large-amplitude study")
    parser.add_argument("--small-grid", default="G0", help="grid of the small-amplitude study")
    parser.add_argument("--small-mach", type=float, default=0.5)
    parser.add_argument("--small-ratios", type=float, nargs="+", default=[0.9, 1.1])
    parser.add_argument("--mach", type=float, default=0.8)
    parser.add_argument("--ratios", type=float, nargs="*", default=[1.1, 1.5])
    parser.add_argument("--flaps", nargs="+", default=["plain", "morph4"])
    parser.add_argument("--open-loop-flaps", nargs="*", default=["plain", "morph4"])
    parser.add_argument("--open-loop-ratios", type=float, nargs="*",
                        help="speed ratios of the open-loop runs of --duration (default: --ratios)")
    parser.add_argument("--controllers", nargs="+", default=["none", "lqg"], choices=["none", "lqg"])
    parser.add_argument("--long-ratios", type=float, nargs="*", default=[1.2],
                        help="open-loop runs of --long-duration for the open-loop flaps")
    parser.add_argument("--long-duration", type=float, default=2.0)
    parser.add_argument("--long-grid", help="grid of the long open-loop runs (default: --grid)")
    parser.add_argument("--duration", type=float, default=0.5)
    parser.add_argument("--skip-small", action="store_true")
    parser.add_argument("--redo", action="store_true", help="recompute the cases already saved")
    parser.add_argument("--cached-only", action="store_true",
                        help="large amplitude: report only the saved full-plant cases (and run their cheap ROM-plant twins)")
    args = parser.parse_args(argv)
    n_large = len(_large_cases(args))
    n_small = 0 if args.skip_small else 4 * len(args.small_ratios)
    lines = ["# Full-order plant: the ROM-designed loop on the Euler solver itself", "",
             "Generated by `nice -n 5 .venv/bin/python scripts/full_plant_comparison.py euler "
             + " ".join(argv) + "` (cases cached under `docs/validation/full_order/cases/`, not in git: a rerun resumes from them; the rows and pitch histories of cases not run are kept from the committed `full_order/large_amplitude.csv` and `large_amplitude_pitch.npz`).", ""]
    lines += _mesh_quality() + [""]
    with tqdm(total=n_small + n_large, desc="full-order cases", unit="case") as bar:
        if not args.skip_small:
            lines += _small_amplitude(args, bar) + [""]
        else:
            lines += ["## Small amplitude: ROM plant against full plant", "",
                      "Not rerun by this invocation (`--skip-small`): the last run (G0, Mach 0.5, transpiration) is "
                      "quoted in the README's full-order section and is in this file's git history.", ""]
        records, histories = _large_amplitude(args, bar)
    kept, kept_histories = _kept_records(records)
    records, histories = kept + records, {**kept_histories, **histories}
    lines += _large_tables(args, records)
    if kept:
        lines += ["", f"{len(kept)} of these {len(records)} cases were not run by this generation: their rows come "
                  f"from the committed `full_order/{os.path.basename(LARGE_CSV)}`, their pitch histories from "
                  f"`full_order/{os.path.basename(LARGE_HISTORIES)}` where it has them "
                  f"({sum(r['key'] in kept_histories for r in kept)} of {len(kept)})."]
    covered = {_case_identity(r) for r in records}
    missing = [case[0] for case in _large_cases(args) if case[5] == "full"
               and _case_identity(dict(zip(("grid", "flap", "speed_ratio", "controller", "plant", "duration_s"),
                                           case[1:]))) not in covered]
    if missing:
        lines += ["", "Asked for by these arguments but not run in this generation (for CPU, or a ratio the speed "
                  "bisection's other cases made unneeded; with --cached-only nor are their ROM-plant twins): "
                  f"{', '.join(f'`{k}`' for k in missing)}."]
    png = os.path.join(PARTS, "large_amplitude.png")
    _plot_large(args, records, histories, png)
    lines += ["", f"![final pitch envelope against speed](full_order/{os.path.basename(png)})"]
    _write_ledger(records, histories)
    with open(os.path.join(OUT, "full_order.md"), "w") as handle:
        handle.write("\n".join(lines) + "\n")
    print("\n".join(lines))


def main():
    sections = {"vortex": vortex_section, "euler": euler_section}
    if len(sys.argv) < 2 or sys.argv[1] not in sections:
        print(f"usage: full_plant_comparison.py {{{'|'.join(sections)}}} [options] (see the module docstring)",
              file=sys.stderr)
        sys.exit(2)
    try:
        sections[sys.argv[1]](sys.argv[2:])
    except InputError as exc:
        print(f"full_plant_comparison.py: {exc}", file=sys.stderr)
        sys.exit(2)


if __name__ == "__main__":
    main()
