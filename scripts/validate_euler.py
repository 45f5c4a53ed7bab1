#!/usr/bin/env python3
"""Validation runs of the Euler solver (`make validate`): writes docs/validation/.

Sections (run all, or name some): steady, low_mach, harmonic, linearity, training, ct5.
Each section writes CSV (+ PNG) and a Markdown fragment under docs/validation/euler/; the
report docs/validation/euler.md is assembled from the fragments present, so a section can be
re-run alone.
(`make validate VALIDATE="steady"` runs it inside the project environment).
"""
import argparse
import csv
import json
import math
import os
import sys
import time

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
OUT = os.path.join(ROOT, "docs", "validation")
PARTS = os.path.join(OUT, "euler")

# Vassberg & Jameson, J. Aircraft 47(4) 2010: grid-converged FLO82 values.
VJ_CL_M05 = 0.180346     # Mach 0.5, alpha 1.25 deg
VJ_CD_M08 = 0.008342     # Mach 0.8, alpha 0 deg
GRIDS = ("G1", "G2", "G3")
STEADY_ITERATIONS = {"G1": 20000, "G2": 12000, "G3": 3000}


def _write_csv(name, header, rows):
    path = os.path.join(PARTS, name)
    with open(path, "w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(header)
        writer.writerows(rows)
    return path


def _fragment(name, text):
    with open(os.path.join(PARTS, name + ".md"), "w") as handle:
        handle.write(text.rstrip() + "\n")


def richardson(values, ratio=2.0):
    """(extrapolated value, observed order) from three nested-grid values (coarse to fine)."""
    f1, f2, f3 = values
    d12, d23 = f1 - f2, f2 - f3
    order = math.log(d12 / d23) / math.log(ratio) if d12 * d23 > 0 and d23 != 0 else float("nan")
    used = order if np.isfinite(order) and 0.5 <= order <= 4.0 else 2.0
    return f3 + (f3 - f2) / (ratio**used - 1.0), order


STEADY_CASES = ((0.5, 1.25), (0.8, 0.0))
# converged when C_l, C_d, C_m change by less than this over 500 iterations
COEFFICIENT_TOLERANCE = (2e-5, 2e-6, 2e-6)
CT5_CHECKPOINT_STEPS = 20   # physical steps between checkpoints of a CT5 run (G3: about 3 CPU minutes)
STEADY_HEADER = ["mach", "alpha_deg", "grid", "cells", "cl", "cd", "cm_c4", "residual_drop", "iterations", "cpu_s",
                 "iteration"]


def section_steady(args):
    """One row file per (case, grid), so cases can run in parallel processes."""
    from flutter_sim.aero.euler.source import steady_flow
    from flutter_sim.aero.euler import plots
    cases = [c for c in STEADY_CASES if args.mach is None or c[0] == args.mach]
    for mach, alpha in cases:
        for grid in args.grids:
            start = time.process_time()
            coarse = None
            if grid == "G3":  # start from the converged (cached) G2 solution, not a fresh sequence
                coarse, _ = steady_flow("G2", mach, alpha, max_iterations=STEADY_ITERATIONS["G2"], residual_drop=1e-10,
                                        coefficient_tolerance=COEFFICIENT_TOLERANCE)
            flow, history = steady_flow(grid, mach, alpha, max_iterations=STEADY_ITERATIONS[grid], residual_drop=1e-10,
                                        coefficient_tolerance=COEFFICIENT_TOLERANCE, start_from=coarse)
            coefficients = flow.steady_coefficients()
            levels = flow.scheme.multigrid_levels
            row = [mach, alpha, grid, flow.grid.cells, coefficients["cl"], coefficients["cd"], coefficients["cm"],
                   history[-1] / history[0], len(history), time.process_time() - start,
                   f"multigrid, {levels} levels" if levels > 1 else "single grid"]
            print(row, flush=True)
            tag = f"{grid}_M{mach:g}_a{alpha:g}"
            _write_csv(f"steady_{tag}.csv", STEADY_HEADER, [row])
            plots.plot_residual(history, os.path.join(PARTS, f"residual_{tag}.png"), f"{grid}, M {mach:g}, alpha {alpha:g}")
            plots.plot_pressure(flow, os.path.join(PARTS, f"cp_{tag}.png"), f"C_p {grid}, M {mach:g}, alpha {alpha:g}")
            plots.plot_mach_field(flow, os.path.join(PARTS, f"mach_{tag}.png"), f"Mach {grid}, M {mach:g}, alpha {alpha:g}")
            steady_fragment()


def steady_fragment():
    rows = []
    for mach, alpha in STEADY_CASES:
        for grid in GRIDS:
            path = os.path.join(PARTS, f"steady_{grid}_M{mach:g}_a{alpha:g}.csv")
            if os.path.exists(path):
                with open(path) as handle:
                    values = list(csv.reader(handle))[1]
                # rows written before multigrid carry no iteration column: they are single-grid runs
                rows.append([float(values[0]), float(values[1]), values[2], int(values[3])]
                            + [float(v) for v in values[4:8]] + [int(values[8]), float(values[9])]
                            + [values[10] if len(values) > 10 else "single grid"])
    _write_csv("steady.csv", STEADY_HEADER, rows)
    lines = ["## Steady NACA 0012 against Vassberg & Jameson (2010)", "",
             "Command per row: `scripts/flutter cfd steady --mach M --alpha A --grid G --max-iterations N "
             "--json` with N = 20000 / 12000 / 3000 on G1 / G2 / G3 (all rows: `make validate VALIDATE=steady`, "
             "one Mach number: `VALIDATE=\"steady --mach 0.5\"`); "
             "a run stops when C_l, C_d and C_m change by less than 2e-5, 2e-6, 2e-6 over 500 iterations "
             "(the CLI default) or at N iterations. G3 starts from the converged G2 solution (the script does "
             "that; the CLI would start G3 from a fresh grid sequence). Geometry: the NACA 0012 formula extended to its "
             "sharp trailing edge at x = 1.0089304115; coefficients on the formula's unit chord, C_m "
             "about x = 0.25. CPU seconds on one core of this shared machine.", "",
             "| Mach | alpha | grid | cells | iteration | C_l | C_d | C_m(c/4) | residual drop | iterations | CPU [s] |",
             "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for r in rows:
        capped = " (cap: coefficients not yet within tolerance)" if r[8] >= STEADY_ITERATIONS[r[2]] else ""
        lines.append(f"| {r[0]:g} | {r[1]:g} | {r[2]} | {r[3]} | {r[10]} | {r[4]:.6f} | {r[5]:.6f} | {r[6]:.6f} | "
                     f"{r[7]:.1e} | {r[8]}{capped} | {r[9]:.0f} |")
    lines.append("")
    for mach, alpha, column, reference, name, tolerance in ((0.5, 1.25, 4, VJ_CL_M05, "C_l", 1.0),
                                                             (0.8, 0.0, 5, VJ_CD_M08, "C_d", 10.0)):
        case = [r for r in rows if r[0] == mach and r[1] == alpha]
        if not case:
            continue
        values = [r[column] for r in case]
        error = 100.0 * (values[-1] / reference - 1.0)
        verdict = "within" if abs(error) <= tolerance else "NOT within"
        text = (f"- Mach {mach:g}, alpha {alpha:g} deg: {name} on {case[-1][2]} = {values[-1]:.6f}, V&J {reference}: "
                f"{error:+.2f} % ({verdict} the {tolerance:g} % target set for G3)")
        if len(values) == 3:
            extrapolated, order = richardson(values)
            text += (f"; Richardson extrapolation of G1/G2/G3 {extrapolated:.6f} "
                     f"({100.0 * (extrapolated / reference - 1.0):+.2f} %, observed order {order:.2f})")
        lines.append(text + ".")
    _fragment("10_steady", "\n".join(lines))


def _source(a, c, order, mach, grid, motion):
    from flutter_sim.aero.euler.source import EulerSource
    return EulerSource(a, c, order, mach, grid=grid, motion=motion, progress=False)


def section_harmonic(args):
    """Transpiration against ALE for pitch, plunge and flaps; thin-airfoil context beside."""
    from flutter_sim.aero.euler.harmonic import harmonic_response
    from flutter_sim.aero.theodorsen import harmonic_loads
    a, c = -0.4, 0.6
    rows = []
    cases = [(0.5, "pitch", 1), (0.5, "plunge", 1), (0.5, "flap", 1), (0.5, "flap", 2), (0.3, "pitch", 1)]
    for mach, dof, order in cases:
        for k in args.k_values:
            amplitude = 0.002 if dof == "plunge" else 0.002
            results = {}
            for motion in ("transpiration", "ale"):
                source = _source(a, c, order, mach, args.grid, motion)
                start = time.perf_counter()
                results[motion], *_ = harmonic_response(source, k, dof, amplitude, periods=2.0)
                results[motion + "_s"] = time.perf_counter() - start
            j = ("plunge", "pitch", "flap").index(dof)
            pg = harmonic_loads(k, a, c)[:, j] / math.sqrt(1.0 - mach**2) if order == 1 else np.full(3, np.nan)
            for load in range(3):
                t, e = results["transpiration"][load], results["ale"][load]
                rows.append([mach, dof, order, k, ("C_l", "C_m", "C_beta")[load], abs(t), math.degrees(np.angle(t)),
                             abs(e), math.degrees(np.angle(e)), abs(pg[load]), math.degrees(np.angle(pg[load])),
                             results["transpiration_s"], results["ale_s"]])
            print(rows[-3:], flush=True)
    _write_csv("harmonic.csv", ["mach", "dof", "flap_order", "k", "load", "transpiration_mag", "transpiration_phase_deg",
                                "ale_mag", "ale_phase_deg", "theodorsen_pg_mag", "theodorsen_pg_phase_deg",
                                "transpiration_s", "ale_s"], rows)
    lines = ["## Harmonic motion: transpiration against ALE (grid " + args.grid + ")", "",
             "Command per row: `scripts/flutter cfd harmonic --mach M --k K --dof D --flap F --amplitude 0.002 --periods 2 "
             "--motion transpiration|ale --grid " + args.grid + " --json` (a = -0.4, c = 0.6, ds = 0.2, one-period "
             "ramp, first harmonic fitted over the last period). The last columns are incompressible "
             "Theodorsen / NACA 496 scaled by Prandtl-Glauert, shown as context only (not a compressible "
             "reference: the linear compressible `possio` source is built in a parallel branch).", "",
             "| Mach | dof | n | k | load | transp. abs | transp. phase | ALE abs | ALE phase | ALE/transp. | T+PG abs | T+PG phase |",
             "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for r in rows:
        lines.append(f"| {r[0]:g} | {r[1]} | {r[2]} | {r[3]:g} | {r[4]} | {r[5]:.4f} | {r[6]:.1f} | {r[7]:.4f} | "
                     f"{r[8]:.1f} | {r[7] / r[5]:.3f} | {r[9]:.4f} | {r[10]:.1f} |")
    _fragment("20_harmonic", "\n".join(lines))


def section_linearity(args):
    from flutter_sim.aero.euler.harmonic import harmonic_response
    rows = []
    for mach in (0.5, 0.8):
        for dof, order, amplitude in (("pitch", 1, 0.004), ("flap", 1, 0.008)):
            responses = []
            for scale in (1.0, 0.5):
                source = _source(-0.4, 0.6, order, mach, args.grid, "transpiration")
                response, *_ = harmonic_response(source, 0.2, dof, scale * amplitude, periods=2.0)
                responses.append(response)
            change = np.abs(responses[1] - responses[0]) / np.abs(responses[0])
            rows.append([mach, dof, amplitude, *(100 * change)])
            print(rows[-1], flush=True)
    _write_csv("linearity.csv", ["mach", "dof", "amplitude", "dCl_pct", "dCm_pct", "dCbeta_pct"], rows)
    lines = ["## Linearity: halving the amplitude (grid " + args.grid + ", k = 0.2, transpiration)", "",
             "Change of the normalized first harmonic |H(A/2) - H(A)| / |H(A)| in %, amplitude A in rad "
             "(the 3211 training reaches 0.009 rad in pitch and 0.018 rad in flap).", "",
             "| Mach | dof | A | C_l | C_m | C_beta |", "| --- | --- | --- | --- | --- | --- |"]
    lines += [f"| {r[0]:g} | {r[1]} | {r[2]:g} | {r[3]:.3f} | {r[4]:.3f} | {r[5]:.3f} |" for r in rows]
    _fragment("30_linearity", "\n".join(lines))


def section_training(args):
    from flutter_sim.rom import training_motion, validation_motion
    rows = []
    for mach in (0.5,):
        source = _source(-0.4, 0.6, 1, mach, "G1", "transpiration")
        from flutter_sim.aero.euler.source import steady_flow
        steady_flow("G1", mach)  # the cached base flow is not part of the timing
        motion = training_motion(source.ds)
        start, start_cpu = time.perf_counter(), time.process_time()
        loads = source.simulate(motion)
        wall, cpu = time.perf_counter() - start, time.process_time() - start_cpu
        rows.append([mach, "G1", motion.n_samples, motion.s[-1], wall, cpu, float(np.mean(source.last_run.inner_counts)),
                     float(np.max(np.abs(loads[:, 0])))])
        print(rows[-1], flush=True)
    _write_csv("training.csv", ["mach", "grid", "samples", "length_s", "wall_s", "cpu_s", "mean_inner", "max_abs_cl"], rows)
    r = rows[0]
    _fragment("40_training", "\n".join([
        "## One 3211 training run (G1, Mach 0.5, transpiration, ds = 0.2)", "",
        f"{r[2]} samples ({r[3]:.0f} semichords): {r[5]:.0f} s of CPU time on one core (target 300 s; "
        f"{r[4]:.0f} s wall on this shared, overloaded machine), {r[6]:.1f} inner iterations per step "
        "on average. "
        "Command: `make validate VALIDATE=training`."]))


def section_checks(args):
    """Cheap checks on the G0 test grid: discrete GCL, inner-iteration convergence."""
    from flutter_sim.aero.euler.grid import make_grid
    from flutter_sim.aero.euler.motion import SectionKinematics, SEMICHORD
    from flutter_sim.aero.euler.solver import EulerFlow
    from flutter_sim.aero.euler.unsteady import DualTimeSettings, UnsteadyRun
    lines = ["## Free-stream preservation and inner iterations (G0 test grid)", ""]
    rows = []
    for order, label in ((1, "plain flap (rotating flap surface)"), (3, "morph3 (camber added)")):
        flow = EulerFlow(make_grid("G0"), 0.5, 0.0)
        run = UnsteadyRun(flow, SectionKinematics(-0.4, 0.6, order), dt=0.05, mode="ale")
        worst = 0.0
        for n in range(1, 101):
            s = 0.05 * n
            xi = np.array([0.05 * np.sin(0.7 * s), np.radians(5.0) * np.sin(s), np.radians(10.0) * np.sin(1.3 * s)])
            run._set_motion(xi, np.zeros(3))
            spatial = flow.residual()[:, :, 0]
            temporal = (3 * flow.vol * flow.w[:, :, 0] - 4 * run.vol_n * run.w_n[:, :, 0]
                        + run.vol_nm1 * run.w_nm1[:, :, 0]) / (2 * run.dt)
            worst = max(worst, np.abs((spatial + temporal) / flow.vol)[:, 2:-2].max())
            run.w_nm1, run.w_n = run.w_n, flow.w.copy()
            run.vol_nm1, run.vol_n = run.vol_n, flow.vol.copy()
            run.x_prev, run.y_prev, run.swept_prev = run._pending
        rows.append(["gcl", label, worst])
    lines += ["Uniform flow on a grid pitching 5 deg, plunging 0.05 b and deflecting the flap 10 deg "
              "(rigid motion + deformation), 100 BDF2 steps: largest density residual of the interior cells "
              "(test: `make test PYTEST_ARGS=tests/test_euler_unsteady.py`):", ""]
    lines += [f"- {r[1]}: {r[2]:.1e}" for r in rows]
    base = EulerFlow(make_grid("G0"), 0.5, 0.0)
    base.solve_steady(max_iterations=1500)
    k, ds = 0.25, 0.2
    histories, counts = {}, {}
    for drop, cap in ((3e-2, 40), (1e-2, 40), (1e-3, 80)):
        flow = EulerFlow(make_grid("G0"), 0.5, 0.0)
        flow.w = base.w.copy()
        run = UnsteadyRun(flow, SectionKinematics(-0.4, 0.6, 1), dt=ds * SEMICHORD / 0.5, mode="transpiration",
                          settings=DualTimeSettings(inner_drop=drop, max_inner=cap))
        out = []
        for n in range(1, 120):
            t = n * ds
            ramp, ramp_rate = min(t / 10, 1.0), (0.1 if t < 10 else 0.0)
            out.append(run.step([0, 1e-3 * ramp * np.sin(k * t), 0],
                                [0, 1e-3 * (ramp * k * np.cos(k * t) + ramp_rate * np.sin(k * t)), 0]))
        histories[drop], counts[drop] = np.array(out), np.mean(run.inner_counts)
    lines += ["", "Inner-iteration criterion (pitch 0.001 rad at k = 0.25, Mach 0.5, ds = 0.2, 119 steps): "
              "largest load difference against the 1e-3 run, in % of the peak load:", "",
              "| inner drop | mean inner iterations | C_l | C_m | C_beta |", "| --- | --- | --- | --- | --- |"]
    for drop in (3e-2, 1e-2, 1e-3):
        dev = 100 * np.abs(histories[drop] - histories[1e-3]).max(axis=0) / np.abs(histories[1e-3]).max(axis=0)
        lines.append(f"| {drop:g}{' (default)' if drop == 1e-2 else ''} | {counts[drop]:.1f} | {dev[0]:.3f} | "
                     f"{dev[1]:.3f} | {dev[2]:.3f} |")
        rows.append(["inner", drop, counts[drop], *dev])
    _write_csv("checks.csv", ["check", "case", "values..."], rows)
    _fragment("05_checks", "\n".join(lines))


def assemble():
    parts = sorted(name for name in os.listdir(PARTS) if name.endswith(".md"))
    body = ["# Euler solver validation", "",
            "Written by `make validate` (`scripts/validate_euler.py`); each section names the command "
            "that regenerates it. Figures and CSV files are in `docs/validation/euler/`.", ""]
    for name in parts:
        with open(os.path.join(PARTS, name)) as handle:
            body.append(handle.read())
    with open(os.path.join(OUT, "euler.md"), "w") as handle:
        handle.write("\n".join(body))


def _read_csv_rows(name):
    """Rows of a CSV written by `_write_csv` (header dropped), [] if there is none."""
    path = os.path.join(PARTS, name)
    if not os.path.exists(path):
        return []
    with open(path, newline="") as handle:
        return list(csv.reader(handle))[1:]


def section_ct5(args):
    """AGARD CT5: NACA 0012 pitching about the quarter chord, Mach 0.755, alpha = 0.016 + 2.51 sin(k s) deg,
    k = 0.0814 (omega b / U), ALE grid motion; C_l(alpha) and C_m(alpha) loops per grid. Rows and loops of
    grids not in ``--grids`` are kept (``ct5.csv``, ``ct5_loops.csv``), so a fine grid can be added alone;
    a run interrupted goes on from its last checkpoint (``cache/euler/ct5-<grid>-*.npz``) when rerun."""
    from flutter_sim.aero.euler.grid import GRID_LEVELS
    from flutter_sim.aero.euler.harmonic import first_harmonic
    from flutter_sim.aero.euler.motion import SEMICHORD, SectionKinematics
    from flutter_sim.aero.euler.source import steady_flow
    from flutter_sim.aero.euler.unsteady import UnsteadyRun
    from flutter_sim.aero.euler import plots
    from flutter_sim.aero.euler.source import ALE_MESH_VERSION, SOLVER_VERSION, cache_dir as euler_cache_dir
    from flutter_sim.cache_files import key_digest
    from tqdm import tqdm
    mach, alpha0, alpha1, k, ds = 0.755, 0.016, 2.51, 0.0814, 0.2
    rows, loops = {}, {}
    for grid in args.grids:
        flow, _ = steady_flow(grid, mach, alpha0, coefficient_tolerance=COEFFICIENT_TOLERANCE)
        run = UnsteadyRun(flow, SectionKinematics(-0.5, 0.6, 1), dt=ds * SEMICHORD / mach, mode="ale")
        period = 2 * np.pi / k
        s = np.arange(1, int(round(3 * period / ds)) + 1) * ds          # one ramp period, two periods
        ramp = np.clip(s / period, 0, 1)
        window = 0.5 - 0.5 * np.cos(np.pi * ramp)
        window_rate = np.where(s < period, 0.5 * np.pi / period * np.sin(np.pi * ramp), 0.0)
        amplitude = np.radians(alpha1)
        # a G3 run takes about three CPU hours: it keeps a checkpoint, and a rerun goes on from it
        key = json.dumps({"ct5": [grid, mach, alpha0, alpha1, k, ds], "steady": flow.cache_key,
                          "scheme": flow.scheme.as_dict(), "dual_time": run.settings.as_dict(),
                          "version": SOLVER_VERSION, "ale_mesh": ALE_MESH_VERSION}, sort_keys=True)
        checkpoint = os.path.join(euler_cache_dir(), f"ct5-{grid}-{key_digest(key)}.npz")
        saved = run.load_checkpoint(checkpoint, key)
        loads = [] if saved is None else list(saved["loads"])
        cpu = 0.0 if saved is None else float(saved["cpu_s"])
        start = time.process_time()
        for index in tqdm(range(len(loads), len(s)), desc=f"CT5 {grid}", unit="step", initial=len(loads),
                          total=len(s)):
            t, w, wr = s[index], window[index], window_rate[index]
            loads.append(run.step([0, amplitude * w * np.sin(k * t), 0],
                                  [0, amplitude * (wr * np.sin(k * t) + w * k * np.cos(k * t)), 0]) + run.base_loads)
            if (index + 1) % CT5_CHECKPOINT_STEPS == 0 and index + 1 < len(s):
                run.save_checkpoint(checkpoint, key, loads=np.array(loads),
                                    cpu_s=cpu + time.process_time() - start)
        loads = np.array(loads)
        cpu += time.process_time() - start
        if os.path.exists(checkpoint):
            os.unlink(checkpoint)
        last = s >= s[-1] - period
        alpha_deg = alpha0 + alpha1 * np.sin(k * s)
        loops[grid] = np.column_stack([alpha_deg[last], loads[last, 0], loads[last, 1]]).tolist()
        harmonic = first_harmonic(s, loads[:, :2], k, s[-1] - period) / (-1j * amplitude)
        rows[grid] = [grid, *(abs(harmonic)), *np.degrees(np.angle(harmonic)), float(np.mean(run.inner_counts))]
        print(f"CT5 {grid}: |C_l_alpha| {rows[grid][1]:.4f}, |C_m_alpha| {rows[grid][2]:.4f}, CPU {cpu:.0f} s", flush=True)
    # the other grids' rows as they are now: a run of other grids may have finished meanwhile
    for row in _read_csv_rows("ct5.csv"):
        rows.setdefault(row[0], [row[0], *map(float, row[1:])])
    kept_loops = {}
    for grid, alpha_deg, cl, cm in _read_csv_rows("ct5_loops.csv"):
        kept_loops.setdefault(grid, []).append([float(alpha_deg), float(cl), float(cm)])
    loops.update({grid: points for grid, points in kept_loops.items() if grid not in loops})
    order = sorted(rows, key=lambda g: GRID_LEVELS[g], reverse=True)   # coarse to fine
    _write_csv("ct5.csv", ["grid", "cl_alpha_mag", "cm_alpha_mag", "cl_phase_deg", "cm_phase_deg", "mean_inner"],
               [rows[g] for g in order])
    _write_csv("ct5_loops.csv", ["grid", "alpha_deg", "cl", "cm"],
               [[g, *point] for g in order if g in loops for point in loops[g]])
    plt = plots._pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(10, 4))
    for grid in (g for g in order if g in loops):
        points = np.array(loops[grid])
        axes[0].plot(points[:, 0], points[:, 1], label=grid)
        axes[1].plot(points[:, 0], points[:, 2], label=grid)
    for ax, name in zip(axes, ("C_l", "C_m (c/4)")):
        ax.set_xlabel("alpha [deg]")
        ax.set_ylabel(name)
        ax.grid(True, alpha=0.3)
        ax.legend()
    fig.suptitle("AGARD CT5, Mach 0.755, k = 0.0814, ALE")
    fig.tight_layout()
    fig.savefig(os.path.join(PARTS, "ct5_loops.png"), dpi=120)
    plt.close(fig)
    missing_loops = [g for g in order if g not in loops]
    lines = ["## AGARD CT5 (pitch about c/4, Mach 0.755, alpha 0.016 + 2.51 sin deg, k = 0.0814)", "",
             f"Command: `make validate VALIDATE=\"ct5 --grids {' '.join(order)}\"` (a grid alone adds or replaces "
             "its row; the others are kept). ALE (rigid pitch of the grid), ds = 0.2; "
             "loops over the last period in `euler/ct5_loops.png`"
             + (f" (not for {', '.join(missing_loops)}: computed before the loops were stored)" if missing_loops else "")
             + ". No experimental table is readable here, so "
             "only the grid convergence is shown. First harmonic per radian of pitch:", "",
             "| grid | abs C_l_alpha | phase | abs C_m_alpha | phase | mean inner iterations |",
             "| --- | --- | --- | --- | --- | --- |"]
    lines += [f"| {r[0]} | {r[1]:.4f} | {r[3]:.1f} | {r[2]:.4f} | {r[4]:.1f} | {r[5]:.1f} |" for r in (rows[g] for g in order)]
    _fragment("50_ct5", "\n".join(lines))


def section_rom(args):
    """The ROM pipeline on the Euler source: 3211 training, ARMA, held-out multisine error."""
    from flutter_sim.aero.euler import EulerSource
    from flutter_sim.rom import build_rom
    source = EulerSource.for_section(-0.4, 0.6, 1, 0.5, grid=args.grid, progress=False)
    start = time.process_time()
    rom = build_rom(source)
    cpu = time.process_time() - start
    row = [args.grid, 0.5, rom.na, rom.nb, *(100 * rom.validation_nrmse), cpu]
    print(row, flush=True)
    _write_csv(f"rom_{args.grid}.csv", ["grid", "mach", "na", "nb", "nrmse_cl_pct", "nrmse_cm_pct", "nrmse_cbeta_pct",
                                        "cpu_s"], [row])
    _fragment("60_rom", "\n".join([
        f"## Euler-trained ROM (grid {args.grid}, Mach 0.5, plain flap, a = -0.4, c = 0.6)", "",
        f"Command: `make validate VALIDATE=\"rom --grid {args.grid}\"` (`rom.build_rom(EulerSource.for_section(...))`): "
        f"ARMA({rom.na}, {rom.nb}); held-out multisine NRMSE {row[4]:.2f} / {row[5]:.2f} / {row[6]:.2f} % "
        f"(C_l / C_m / C_beta); {cpu:.0f} s CPU for the training and the held-out runs."]))


LOW_MACH_CASES = (0.3, 0.35, 0.4, 0.5, 0.8)
LOW_MACH_ITERATIONS = 1500
LOW_MACH_SCHEMES = (("single grid", "both directions", {"multigrid_levels": 1}),
                    ("single grid", "around the airfoil only", {"multigrid_levels": 1, "normal_smoothing": 0.0}),
                    ("multigrid (default)", "both directions", {}),
                    ("multigrid", "around the airfoil only", {"normal_smoothing": 0.0}))


def section_low_mach(args):
    """Steady convergence from free stream (alpha 0, G0 unless --grid), single grid against the
    multigrid default, with and without the residual smoothing across the grid lines."""
    from flutter_sim.aero.euler.grid import make_grid
    from flutter_sim.aero.euler.solver import EulerFlow, SchemeSettings
    grid = make_grid(args.grid)
    rows = []
    for mach in LOW_MACH_CASES:
        for iteration_label, smoothing_label, options in LOW_MACH_SCHEMES:
            flow = EulerFlow(grid, mach, 0.0, SchemeSettings(**options))
            start = time.process_time()
            try:
                history = flow.solve_steady(max_iterations=LOW_MACH_ITERATIONS, residual_drop=1e-8)
                relative = history / history[0]
                row = [args.grid, mach, iteration_label, smoothing_label, relative[:500].min(), relative[-1], len(history)]
            except Exception as exc:   # a non-finite residual: the divergence being documented
                row = [args.grid, mach, iteration_label, smoothing_label, float("nan"), float("inf"),
                       "diverged at " + str(exc).split("iteration ")[-1]]
            rows.append(row + [time.process_time() - start])
            print(rows[-1], flush=True)
    name = f"low_mach_{args.grid}.csv"
    _write_csv(name, ["grid", "mach", "iteration", "smoothing", "min_drop_first_500", "drop_at_end", "iterations",
                      "cpu_s"], rows)
    diverged = [r for r in rows if r[2].startswith("multigrid") and str(r[6]).startswith("diverged")]
    lines = [f"## Steady convergence, single grid and multigrid, low to transonic Mach ({args.grid})", "",
             f"Command: `make validate VALIDATE=\"low_mach --grid {args.grid}\"`. Alpha 0, from free stream, at most "
             f"{LOW_MACH_ITERATIONS} iterations (multigrid: cycles) or a residual drop of 1e-8; default CFL 4 and "
             "smoothing 0.4; relative RMS density residual. On the single grid the smoothing across the grid lines "
             "(wall to far field) lets an acoustic mode grow below Mach 0.5, so single-grid runs below 0.5 used to "
             "leave it out. Multigrid (`SchemeSettings()`: 4 levels, steady coarse-level correction 0.5, "
             "`multigrid.py`) with the smoothing in both directions damps that mode: the default is one scheme "
             "for all Mach numbers. Multigrid without the normal smoothing: "
             + (f"diverged in {len(diverged)} of {sum(r[2].startswith('multigrid') for r in rows)} runs ("
                + ", ".join(f"Mach {r[1]:g}" for r in diverged) + ")" if diverged else
                "no divergence in any run (with the steady correction at 0.6, before, it diverged within 40 "
                "cycles at every Mach number on G1)") + ".", "",
             "| grid | Mach | iteration | smoothing | lowest residual, first 500 | residual at the end | iterations | CPU [s] |",
             "| --- | --- | --- | --- | --- | --- | --- | --- |"]
    lines += [f"| {r[0]} | {r[1]:g} | {r[2]} | {r[3]} | {r[4]:.1e} | {r[5]:.1e} | {r[6]} | {r[7]:.0f} |" for r in rows]
    _fragment(f"15_low_mach_{args.grid}", "\n".join(lines))


TRANSONIC_MACH = 0.85
TRANSONIC_CYCLES = 12000
TRANSONIC_CORRECTIONS = (0.6, 0.5)


def section_transonic(args):
    """Steady multigrid at Mach 0.85, alpha 0 (G1 unless --grid), against the steady coarse-level
    correction: the residual and |C_l| (zero for the symmetric flow) over the cycles, no stop
    at convergence and no divergence guard, from the prolonged G0 flow."""
    from dataclasses import replace

    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from flutter_sim.aero.euler.grid import make_grid
    from flutter_sim.aero.euler.solver import EulerFlow, SchemeSettings
    milestones = (1000, 2500, 4000, 5500, 7000, 8500, 10000, TRANSONIC_CYCLES)
    rows, curves = [], {}
    for correction in TRANSONIC_CORRECTIONS:
        scheme = replace(SchemeSettings(), steady_correction=correction)
        coarse = EulerFlow(make_grid("G0"), TRANSONIC_MACH, 0.0, scheme)
        coarse.solve_steady(max_iterations=3000, residual_drop=1e-4)
        flow = EulerFlow(make_grid(args.grid), TRANSONIC_MACH, 0.0, scheme)
        flow.prolong_from(coarse)
        start = time.process_time()
        drops, lifts = [], []
        for _ in range(TRANSONIC_CYCLES):
            rms = flow.iterate()
            if not np.isfinite(rms):
                break
            drops.append(rms)
            cl = flow.steady_coefficients()["cl"]
            lifts.append(abs(cl))
            flow.circulation = 0.5 * flow.mach * cl   # as `EulerFlow.solve_steady` does
            flow.update_far_field()
        drops = np.asarray(drops) / drops[0]
        curves[correction] = (drops, np.asarray(lifts))
        rows.append([args.grid, correction, float(drops.min()), int(np.argmin(drops)) + 1]
                    + [f"{drops[n - 1]:.1e} / {lifts[n - 1]:.0e}" if n <= len(drops) else "-" for n in milestones]
                    + [time.process_time() - start])
        print(rows[-1], flush=True)
    _write_csv(f"transonic_{args.grid}.csv", ["grid", "steady_correction", "lowest_drop", "lowest_at"]
               + [f"drop_and_abs_cl_at_{n}" for n in milestones] + ["cpu_s"], rows)
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.8))
    for correction, (drops, lifts) in curves.items():
        axes[0].semilogy(drops, label=f"steady correction {correction:g}")
        axes[1].semilogy(np.maximum(lifts, 1e-18), label=f"steady correction {correction:g}")
    axes[0].set_ylabel("RMS density residual / first")
    axes[1].set_ylabel("|C_l| (0 for the symmetric flow)")
    for ax in axes:
        ax.set_xlabel("multigrid cycle")
        ax.grid(True, alpha=0.3)
        ax.legend()
    fig.suptitle(f"{args.grid}, Mach {TRANSONIC_MACH:g}, alpha 0, 4 multigrid levels")
    fig.tight_layout()
    fig.savefig(os.path.join(PARTS, f"transonic_{args.grid}.png"), dpi=110)
    plt.close(fig)
    lines = [f"## Steady multigrid at transonic Mach: the coarse-level correction ({args.grid})", "",
             f"Command: `make validate VALIDATE=\"transonic --grid {args.grid}\"`. Mach {TRANSONIC_MACH:g}, alpha 0 (a "
             f"shock on each side), {TRANSONIC_CYCLES} cycles from the prolonged G0 flow with no stop at "
             "convergence and no divergence guard; each cell: residual drop / |C_l| at that cycle. The symmetric "
             "flow has C_l = 0, so |C_l| measures the antisymmetric part of the error. Figure: "
             f"`euler/transonic_{args.grid}.png`.", "",
             "| grid | steady correction | lowest drop | at cycle | " + " | ".join(f"cycle {n}" for n in milestones)
             + " | CPU [s] |", "| --- | --- | --- | --- | " + " | ".join("---" for _ in milestones) + " | --- |"]
    lines += [f"| {r[0]} | {r[1]:g} | {r[2]:.1e} | {r[3]} | " + " | ".join(r[4:-1]) + f" | {r[-1]:.0f} |" for r in rows]
    lines += ["", "With 0.6 (the steady correction before) the antisymmetric mode grows from round-off with "
              "alternating sign until the residual rises again, where the divergence guard of `steady_flow` stops "
              "the run and falls back to the single grid; with 0.5 (the default now) it decays with the rest."]
    _fragment(f"17_transonic_{args.grid}", "\n".join(lines))


def section_tables(args):
    """Rebuild the steady table from the row files present (no runs)."""
    steady_fragment()


SECTIONS = {"tables": section_tables, "checks": section_checks, "steady": section_steady, "harmonic": section_harmonic, "linearity": section_linearity,
            "training": section_training, "ct5": section_ct5, "low_mach": section_low_mach, "transonic": section_transonic,
            "rom": section_rom}


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("sections", nargs="*", default=[name for name in SECTIONS if name != "tables"],
                        help=f"any of {', '.join(SECTIONS)}")
    parser.add_argument("--grids", nargs="+", default=list(GRIDS))
    parser.add_argument("--grid", default="G1", help="grid of the unsteady sections")
    parser.add_argument("--k-values", nargs="+", type=float, default=[0.1, 0.3])
    parser.add_argument("--mach", type=float, help="steady: only the case at this Mach number")
    args = parser.parse_args(argv)
    os.makedirs(PARTS, exist_ok=True)
    for name in args.sections:
        if name not in SECTIONS:
            parser.error(f"unknown section {name!r}")
    for name in args.sections:
        try:
            SECTIONS[name](args)
        except KeyboardInterrupt:
            print(f"validate_euler.py: interrupted in section {name}; the sections done are written, and a "
                  "rerun of ct5 goes on from its checkpoint", file=sys.stderr)
            return 130
        assemble()
    return 0


if __name__ == "__main__":
    sys.exit(main())
