#!/usr/bin/env python3
"""Validation of the Euler source as a ROM training source -> docs/validation/euler_rom*.

Sections (each regenerates its own table, CSV and PNG; run through `make validate-rom`):

* ``roms``: train (or load from the ROM cache) the Euler ROMs of flaps x Mach numbers on a grid;
* ``harmonic``: small-amplitude harmonic motion, Euler against ``possio`` (lift and moment);
* ``linearity``: halving the training amplitude changes the normalized response by < 1 %;
* ``boundary``: the flutter boundary in the paper's Fig. 10 layout, Euler beside vortex and possio;
* ``motion``: the Euler-ROM flutter point trained with transpiration against ALE, and why they part;
* ``grid``: the Euler-ROM flutter speed on G1 vs G2 (vs G3).
"""
import argparse
import csv
import functools
import itertools
import json
import math
import os
import subprocess
import sys
import time

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
OUT = os.path.join(ROOT, "docs", "validation")
PARTS = os.path.join(OUT, "euler_rom")
FIG10_MACHS = (0.5, 0.85, 0.4, 0.6, 0.7, 0.8, 0.9)
# Reduced frequencies of the harmonic check: integer multiples of the lowest, so one period of
# the lowest holds whole periods of all and one multisine run measures them all at once.
HARMONIC_K = (0.05, 0.1, 0.2, 0.3, 0.5)
HARMONIC_AMPLITUDE = 0.001   # per component [rad or h/b]; the sum peaks below 0.004
# (dof, flap order): pitch, plunge, plain flap and the morphing flaps
HARMONIC_MODES = (("pitch", 1), ("plunge", 1), ("flap", 1), ("flap", 2), ("flap", 3), ("flap", 4))
TARGET_MAGNITUDE, TARGET_PHASE_DEG = 0.05, 5.0
ROM_RECORD_STEPS = 646 + 801   # physical steps of the 3211 training and held-out records at ds = 0.2
# Multigrid cycles of a steady base flow to a residual drop of 1e-8, rounded up (measured: G1 from
# free stream 1185 at Mach 0.5, G2 from the G1 flow 740): the cost estimate's steady part.
BASE_FLOW_CYCLES = 1500


def _write_csv(name, header, rows):
    os.makedirs(PARTS, exist_ok=True)
    with open(os.path.join(PARTS, name), "w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(header)
        writer.writerows(rows)


def _read_csv(name):
    path = os.path.join(PARTS, name)
    if not os.path.exists(path):
        return []
    with open(path, newline="") as handle:
        return list(csv.DictReader(handle))


def _fragment(name, text):
    os.makedirs(PARTS, exist_ok=True)
    with open(os.path.join(PARTS, name + ".md"), "w") as handle:
        handle.write(text.rstrip() + "\n")
    _assemble()


def _assemble():
    """docs/validation/euler_rom.md from the fragments present (a section rewrites only its own)."""
    parts = sorted(name for name in os.listdir(PARTS) if name.endswith(".md"))
    text = ["# The Euler source in the ROM pipeline: validation", "",
            "Written by `make validate-rom` (`scripts/validate_euler_rom.py`); each section names the command "
            "that regenerates it. CSV and PNG files are in `docs/validation/euler_rom/`.", ""]
    for name in parts:
        with open(os.path.join(PARTS, name)) as handle:
            text.append(handle.read())
    with open(os.path.join(OUT, "euler_rom.md"), "w") as handle:
        handle.write("\n".join(text))


def multisine_motion(ds, k_values, dof, amplitude, ramp_fraction=0.5, fit_periods=1.0):
    """xi_dof = amplitude w(s) sum_j sin(k_j s + phi_j) (Schroeder phases), ramped by a raised cosine.

    The ramp lasts `ramp_fraction` periods of the lowest k, the fit window `fit_periods` periods.

    Returns
    -------
    motion : Motion
    phases : ndarray (m,)
    fit_start : float
        Start of the fit window [s].
    """
    from flutter_sim.aero.source import Motion
    k = np.asarray(k_values, float)
    phases = -np.pi * np.arange(k.size) * (np.arange(k.size) + 1) / k.size
    period = 2.0 * np.pi / k.min()
    ramp = ramp_fraction * period
    s = np.arange(int(np.ceil((ramp_fraction + fit_periods) * period / ds)) + 1) * ds
    t = np.clip(s / ramp, 0.0, 1.0)
    window = 0.5 - 0.5 * np.cos(np.pi * t)
    window_rate = np.where(s < ramp, 0.5 * np.pi / ramp * np.sin(np.pi * t), 0.0)
    arg = np.outer(s, k) + phases
    signal, signal_rate = np.sin(arg).sum(axis=1), (k * np.cos(arg)).sum(axis=1)
    j = ("plunge", "pitch", "flap").index(dof)
    displacement, rate = np.zeros((s.size, 3)), np.zeros((s.size, 3))
    displacement[:, j] = amplitude * window * signal
    rate[:, j] = amplitude * (window_rate * signal + window * signal_rate)
    return Motion(ds=ds, displacement=displacement, rate=rate), phases, ramp


def multisine_response(s, loads, k_values, phases, amplitude, fit_start):
    """Loads per unit DOF at each k (3, m) complex, layout of `theodorsen.harmonic_loads`'s column.

    Least squares of c0 + sum_j (a_j cos k_j s + b_j sin k_j s) over s >= fit_start; the input
    component amplitude sin(k s + phi) is Re(xi0 e^{iks}) with xi0 = -i amplitude e^{i phi}.
    """
    sel = s >= fit_start
    k = np.asarray(k_values, float)
    basis = np.column_stack([np.ones(sel.sum()), np.cos(np.outer(s[sel], k)), np.sin(np.outer(s[sel], k))])
    coef, *_ = np.linalg.lstsq(basis, loads[sel], rcond=None)
    a, b = coef[1:1 + k.size], coef[1 + k.size:]
    xi0 = -1j * amplitude * np.exp(1j * phases)
    return ((a - 1j * b) / xi0[:, None]).T


LEDGER = os.path.join(PARTS, "rom_ledger.json")


def _cached_euler_rom(params, flap_kind, mach, grid, motion="transpiration"):
    """(the Euler ROM if it is in the ROM cache now, else None; its cache digest; the settings the
    digest is of). Nothing is trained."""
    from flutter_sim.rom import AeroROM, cache_path, default_training_settings, training_source
    source = training_source(params, flap_kind, mach, "euler", grid=grid, motion=motion)
    path, key_settings = cache_path(source, default_training_settings(source))
    digest = os.path.basename(path)[len("rom-"):-len(".npz")]
    return (AeroROM.load(path) if os.path.exists(path) else None), digest, key_settings


def _read_ledger():
    if not os.path.exists(LEDGER):
        return []
    with open(LEDGER) as handle:
        return json.load(handle)


def _preset_name(preset):
    from flutter_sim.structure import DEFAULT_PRESET
    return preset or DEFAULT_PRESET


@functools.cache
def _commit():
    """The checkout's commit when this run started (`main` asks first): a ROM trained for an
    hour is recorded at the code that trained it, not at a commit made meanwhile."""
    try:
        return subprocess.run(["git", "-C", ROOT, "rev-parse", "--short", "HEAD"], capture_output=True,
                              text=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def euler_flutter(params, preset, flap_kind, mach, grid, cpu_s=None, motion="transpiration"):
    """The Euler-ROM flutter point of a flap at a Mach number on a grid, or None when the ROM is
    neither cached nor in the ledger under the current settings.

    A cached ROM is analysed and its entry written to ``rom_ledger.json`` (keyed by the ROM's cache
    digest and the preset, so an entry of other solver or training settings is never used): the
    committed ledger keeps the studies' ROMs across machines whose cache is empty, since a fine-grid
    ROM costs CPU hours. Returns ``(FlutterResult or None, entry)``.
    """
    from flutter_sim.aeroelastic import AeroelasticModel
    from flutter_sim.analysis import lowest_speed
    from flutter_sim.flutter import FlutterResult, find_flutter
    rom, digest, key_settings = _cached_euler_rom(params, flap_kind, mach, grid, motion)
    ledger = _read_ledger()
    entry = next((e for e in ledger if e["rom_digest"] == digest and e["preset"] == preset), None)
    if rom is not None:
        result = find_flutter(AeroelasticModel(params, rom).state_matrix, lowest_speed(params), 2.0, mu=params.mu)
        flutter = result.as_dict() if result else None
        unchanged = entry is not None and entry["flutter"] == flutter   # a rerun leaves the file as it is
        previous = entry
        entry = {"grid": grid, **({} if motion == "transpiration" else {"motion": motion}),
                 "flap": flap_kind, "mach": float(mach), "preset": preset, "rom_digest": digest,
                 "na": int(rom.na), "nb": int(rom.nb), "heldout_nrmse": [float(e) for e in rom.validation_nrmse],
                 "flutter": flutter, "cpu_s": cpu_s if cpu_s is not None else (entry or {}).get("cpu_s"),
                 "commit": entry["commit"] if unchanged else _commit(), "rom_settings": key_settings}
        if entry == previous:   # already recorded as it is: no rewrite
            return result, entry
        ledger = [e for e in ledger if not (e["rom_digest"] == digest and e["preset"] == preset)] + [entry]
        ledger.sort(key=lambda e: (e["preset"], e["grid"], e["flap"], e["mach"]))
        os.makedirs(PARTS, exist_ok=True)
        with open(LEDGER + ".tmp", "w") as handle:
            json.dump(ledger, handle, indent=1)
        os.replace(LEDGER + ".tmp", LEDGER)
        return result, entry
    if entry is None:
        return None, None
    flutter = entry["flutter"]
    if flutter is None:
        return None, entry
    return FlutterResult(**{**flutter, "eigenvalue": complex(*flutter["eigenvalue"])}), entry


def train_roms(args):
    """`flutter_sim.aero.euler.sweep.sweep_roms`: cached ROMs skipped, `--workers` cases at a time."""
    from flutter_sim.aero.euler.sweep import sweep_roms
    from flutter_sim.structure import resolve_parameters

    def report(outcome):
        detail = (f"FAILED: {outcome.error}" if outcome.status == "failed" else
                  f"{outcome.status}, na={outcome.na} nb={outcome.nb} held-out NRMSE "
                  f"{', '.join(f'{e:.4f}' for e in outcome.heldout_nrmse)}; CPU {outcome.cpu_s:.0f} s")
        print(f"{args.grid} {args.motion} {outcome.flap} M{outcome.mach:g}: {detail}", flush=True)
        if outcome.status != "failed":
            euler_flutter(params, _preset_name(args.preset), outcome.flap, outcome.mach, args.grid,
                          cpu_s=outcome.cpu_s if outcome.status == "trained" else None, motion=args.motion)

    params = resolve_parameters(args.preset)
    sweep_roms(params, args.flaps, args.machs, "euler", {"grid": args.grid, "motion": args.motion, "progress": False},
               workers=args.workers, progress=sys.stderr.isatty(), report=report)


HARMONIC_HEADER = ["grid", "motion", "mach", "dof", "flap_order", "k", "load", "euler_mag", "euler_phase_deg",
                   "possio_mag", "possio_phase_deg", "mag_ratio", "phase_diff_deg", "cpu_s"]


def harmonic(args):
    """Euler (transpiration / ALE) against possio: lift and moment per unit DOF, k = HARMONIC_K."""
    from flutter_sim.aero.euler.source import EulerSource
    from flutter_sim.aero.possio import PossioSource
    from flutter_sim.structure import resolve_parameters
    params = resolve_parameters(args.preset)
    a, c = params.a, params.hinge_c
    name = f"harmonic_{args.grid}.csv"   # one file per grid: runs on two grids may go in parallel
    done = {(r["grid"], r["motion"], float(r["mach"]), r["dof"], int(r["flap_order"])): r for r in _read_csv(name)}
    rows = [[r[h] for h in HARMONIC_HEADER] for r in _read_csv(name)]
    for motion_mode in args.motions:
        for mach in args.machs:
            for dof, order in HARMONIC_MODES:
                if _mode_name(dof, order).split()[0] not in args.modes:
                    continue
                if (args.grid, motion_mode, mach, dof, order) in done:
                    continue
                source = EulerSource(a, c, order, mach, grid=args.grid, motion=motion_mode, progress=False)
                motion, phases, fit_start = multisine_motion(source.ds, HARMONIC_K, dof, HARMONIC_AMPLITUDE)
                start = time.process_time()
                loads = source.simulate(motion)
                cpu = time.process_time() - start
                euler = multisine_response(motion.s, loads, HARMONIC_K, phases, HARMONIC_AMPLITUDE, fit_start)
                possio = PossioSource(a, c, order, mach)
                j = ("plunge", "pitch", "flap").index(dof)
                for index, k in enumerate(HARMONIC_K):
                    reference = possio.frequency_response(k)[:, j]
                    for load in (0, 1):   # lift and moment
                        e, p = euler[load, index], reference[load]
                        rows.append([args.grid, motion_mode, mach, dof, order, k, ("C_l", "C_m")[load], abs(e),
                                     math.degrees(np.angle(e)), abs(p), math.degrees(np.angle(p)), abs(e) / abs(p),
                                     (math.degrees(np.angle(e / p)) + 180.0) % 360.0 - 180.0, cpu])
                print(f"{args.grid} {motion_mode} M{mach:g} {dof} n={order}: CPU {cpu:.0f} s", flush=True)
                _write_csv(name, HARMONIC_HEADER, rows)
                _harmonic_report()
    _harmonic_report()


def _mode_name(dof, order):
    return dof if dof != "flap" else ("plain flap" if int(order) == 1 else f"morph{order}")


def _harmonic_report():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    rows = [row for name in sorted(os.listdir(PARTS)) if name.startswith("harmonic_") and name.endswith(".csv")
            for row in _read_csv(name)]
    lines = ["## Small-amplitude harmonic motion: Euler against possio", "",
             "Command: `make validate-rom VALIDATE_ROM=\"harmonic --grid G1 --motions transpiration\"` (resumes: "
             "cases already in `harmonic_<grid>.csv` are kept; `--machs 0.5 --modes pitch plunge` a subset). Section of the default preset (a = -0.4, hinge c = 0.6), "
             f"one multisine run per DOF and Mach: {HARMONIC_AMPLITUDE:g} (rad or h/b) per component at "
             f"k = {', '.join(f'{k:g}' for k in HARMONIC_K)}, Schroeder phases, raised-cosine ramp over half a "
             f"period of k = {min(HARMONIC_K):g}, loads fitted (all frequencies at once, least squares) over the next full period "
             f"of k = {min(HARMONIC_K):g}; Euler ds = 0.2. `possio` = `PossioSource.frequency_response` (flat plate, linear). "
             "Target: |H_euler| / |H_possio| within 5 %, phase within 5 deg. C_m about the elastic axis.", "",
             "| grid | motion | Mach | mode | load | k | abs Euler | abs possio | ratio | phase Euler | phase possio | diff [deg] | within |",
             "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for r in rows:
        ok = abs(float(r["mag_ratio"]) - 1) <= TARGET_MAGNITUDE and abs(float(r["phase_diff_deg"])) <= TARGET_PHASE_DEG
        lines.append(f"| {r['grid']} | {r['motion']} | {float(r['mach']):g} | {_mode_name(r['dof'], r['flap_order'])} | "
                     f"{r['load']} | {float(r['k']):g} | {float(r['euler_mag']):.4f} | {float(r['possio_mag']):.4f} | "
                     f"{float(r['mag_ratio']):.3f} | {float(r['euler_phase_deg']):.1f} | {float(r['possio_phase_deg']):.1f} | "
                     f"{float(r['phase_diff_deg']):+.1f} | {'yes' if ok else 'no'} |")
    inside = sum(abs(float(r["mag_ratio"]) - 1) <= TARGET_MAGNITUDE and abs(float(r["phase_diff_deg"])) <= TARGET_PHASE_DEG
                 for r in rows)
    lines += ["", f"{inside} of {len(rows)} rows within both targets. CPU seconds per multisine run: "
              + ", ".join(sorted({f"{float(r['cpu_s']):.0f}" for r in rows})) + ". Figure: `euler_rom/harmonic.png`."]
    _fragment("20_harmonic", "\n".join(lines))
    cases = sorted({(r["grid"], r["motion"], r["mach"], r["dof"], r["flap_order"]) for r in rows})
    fig, axes = plt.subplots(2, 2, figsize=(11, 7.5), sharex=True)
    for case in cases:
        for load_index, load in enumerate(("C_l", "C_m")):
            sel = [r for r in rows if (r["grid"], r["motion"], r["mach"], r["dof"], r["flap_order"]) == case and r["load"] == load]
            k = [float(r["k"]) for r in sel]
            label = f"{_mode_name(case[3], case[4])} M{float(case[2]):g} {case[0]} {case[1][:5]}"
            line, = axes[0, load_index].plot(k, [float(r["mag_ratio"]) for r in sel], "o-", label=label)
            axes[1, load_index].plot(k, [float(r["phase_diff_deg"]) for r in sel], "o-", color=line.get_color())
            axes[0, load_index].set_title(f"{load}: Euler / possio")
    for col in range(2):
        axes[0, col].axhspan(1 - TARGET_MAGNITUDE, 1 + TARGET_MAGNITUDE, color="0.9")
        axes[1, col].axhspan(-TARGET_PHASE_DEG, TARGET_PHASE_DEG, color="0.9")
        axes[0, col].set_ylabel("magnitude ratio")
        axes[1, col].set_ylabel("phase difference [deg]")
        axes[1, col].set_xlabel("reduced frequency k")
    axes[0, 0].legend(fontsize=7, ncol=2)
    fig.tight_layout()
    fig.savefig(os.path.join(PARTS, "harmonic.png"), dpi=110)
    plt.close(fig)


def linearity(args):
    """Halve the 3211 training motion: the normalized loads against the cached full-amplitude training run."""
    from flutter_sim.aero.source import Motion
    from flutter_sim.rom import training_motion, training_source
    from flutter_sim.structure import resolve_parameters
    params = resolve_parameters(args.preset)
    rows = [[r[h] for h in ("grid", "flap", "mach", "dCl_pct", "dCm_pct", "dCbeta_pct", "cpu_s")]
            for r in _read_csv("linearity.csv")]
    done = {(r[0], r[1], float(r[2])) for r in rows}
    for mach in args.machs:
        rom = None if (args.grid, args.flap, mach) in done else _cached_euler_rom(params, args.flap, mach, args.grid)[0]
        if rom is None:
            continue
        full = rom.records["training_source"]
        source = training_source(params, args.flap, mach, "euler", grid=args.grid, progress=False)
        # the training motion's rate rule (rom.training_motion) is linear in the samples: halve both
        motion = training_motion(source.ds)
        if not np.allclose(motion.displacement, rom.records["training_input"]):
            raise RuntimeError("the cached ROM was trained on another motion")
        start = time.process_time()
        half = source.simulate(Motion(ds=motion.ds, displacement=0.5 * motion.displacement, rate=0.5 * motion.rate))
        cpu = time.process_time() - start
        change = 100 * np.abs(2.0 * half - full).max(axis=0) / np.abs(full).max(axis=0)
        rows.append([args.grid, args.flap, mach, *change, cpu])
        print(rows[-1], flush=True)
        _write_csv("linearity.csv", ["grid", "flap", "mach", "dCl_pct", "dCm_pct", "dCbeta_pct", "cpu_s"], rows)
    lines = ["## Linearity at the training amplitudes", "",
             "Command: `make validate-rom VALIDATE_ROM=\"linearity --grid G1 --machs 0.5\"` (needs the cached ROM). "
             "The 3211 training motion at half amplitude; change of the normalized loads "
             "max|2 C(A/2) - C(A)| / max|C(A)| per load, in % (A: the training's peaks 0.009 in h/b and alpha, "
             "0.018 rad in beta, all three DOFs in one record). Target < 1 %.", "",
             "| grid | flap | Mach | C_l | C_m | C_beta | CPU [s] |", "| --- | --- | --- | --- | --- | --- | --- |"]
    lines += [f"| {r[0]} | {r[1]} | {float(r[2]):g} | {float(r[3]):.3f} | {float(r[4]):.3f} | {float(r[5]):.3f} | "
              f"{float(r[6]):.0f} |" for r in rows]
    _fragment("30_linearity", "\n".join(lines))


MAX_VALID_NRMSE = 0.05   # a ROM whose held-out error exceeds this does not represent its source
BOUNDARY_HEADER = ["source", "flap", "mach", "flutter_speed", "frequency_ratio", "reduced_frequency",
                   "unstable_mode", "rom_na", "rom_nb", "rom_max_heldout_nrmse"]


def boundary(args):
    """Fig. 10 layout: Euler (G1: cached ROMs, else the ledger) beside vortex/Prandtl-Glauert and possio."""
    from flutter_sim.flutter import flutter_boundaries_by_source, plot_flutter_boundaries_by_source
    from flutter_sim.analysis import lowest_speed
    from flutter_sim.rom import get_rom
    from flutter_sim.structure import resolve_parameters
    params = resolve_parameters(args.preset)
    machs = sorted(args.machs)
    v_min = lowest_speed(params)
    by_source = flutter_boundaries_by_source(params, args.flaps, machs, ("vortex", "possio"), v_min=v_min)
    orders = {}   # (source, flap, mach) -> (na, nb, max held-out NRMSE)
    for source, by_flap in by_source.items():
        for kind, points in by_flap.items():
            for mach, _ in points:
                model_rom = get_rom(params, kind, mach, aero=source)
                orders[source, kind, mach] = (model_rom.na, model_rom.nb, float(max(model_rom.validation_nrmse)))
    euler_labels = {motion: EULER_LABELS[motion] for motion in args.motions}
    for motion, label in euler_labels.items():
        by_source[label] = {kind: [] for kind in args.flaps}
        for kind in args.flaps:
            for mach in machs:
                result, entry = euler_flutter(params, _preset_name(args.preset), kind, mach, "G1", motion=motion)
                if entry is not None:
                    by_source[label][kind].append((mach, result))
                    orders[label, kind, mach] = (entry["na"], entry["nb"], max(entry["heldout_nrmse"]))
    rows = []
    for source, by_flap in by_source.items():
        for kind, points in by_flap.items():
            for mach, result in points:
                rows.append([source, kind, mach] + ([result.flutter_speed, result.frequency_ratio,
                                                     result.reduced_frequency, result.unstable_mode]
                                                    if result else [None] * 4) + list(orders[source, kind, mach]))
    _write_csv("boundary.csv", BOUNDARY_HEADER, rows)
    fit_error = {(r[0], r[1], r[2]): r[-1] for r in rows}
    plot_flutter_boundaries_by_source(by_source, os.path.join(PARTS, "fig10_boundary_sources.png"))
    missing = {(label, kind): [m for m in machs if m not in [p for p, _ in by_source[label][kind]]]
               for label in euler_labels.values() for kind in args.flaps}
    lines = ["## Flutter boundary, paper Fig. 10 layout: Euler beside vortex/Prandtl-Glauert and possio", "",
             "Command: `make validate-rom VALIDATE_ROM=\"boundary --flaps plain morph2 morph3 morph4 --motions "
             f"{' '.join(args.motions)}\"` after "
             "`scripts/validate_euler_rom.py roms --grid G1 --flaps ... [--motion ale]` has trained the Euler ROMs (this section "
             "trains none: it uses the cached ROMs and, for those not cached, the entries of "
             "`euler_rom/rom_ledger.json` recorded under the current solver and training settings). Default preset (karpel1981 section, mu = "
             f"{params.mu:g}); Euler: G1, ds = 0.2, the default 3211 training, with the motion as wall transpiration "
             "(`euler`) and on the moving grid (ALE, `euler-ale`, the paper's method). v*_f = U / "
             "(b omega_alpha sqrt(mu)); the unstable structural branch by name. Figure: "
             "`euler_rom/fig10_boundary_sources.png` (colour per flap, line style per source: solid vortex, "
             "dashed possio, dotted euler, dash-dotted euler-ale).", "",
             "| flap | Mach | " + " | ".join(f"{src} v*_f | {src} w_f/w_a | {src} mode" for src in by_source) + " |",
             "| --- | --- | " + " | ".join("--- | --- | ---" for _ in by_source) + " |"]
    for kind in args.flaps:
        for mach in machs:
            cells = []
            for src in by_source:
                result = dict(by_source[src][kind]).get(mach, "n/a")
                if result == "n/a":
                    cells.append("- | - | -")
                elif result is None:
                    cells.append("none | - | -")
                else:
                    error = fit_error[(src, kind, mach)]
                    flag = f" (ROM held-out NRMSE {100 * error:.0f} %: not valid)" if error > MAX_VALID_NRMSE else ""
                    cells.append(f"{result.flutter_speed:.4f}{flag} | {result.frequency_ratio:.3f} | {result.unstable_mode}")
            lines.append(f"| {kind} | {mach:g} | " + " | ".join(cells) + " |")
    lines += ["", "Not run (no Euler ROM on G1 cached or in the ledger): "
              + ("; ".join(f"{label} {k}: {', '.join(f'{m:g}' for m in ms)}" for (label, k), ms in missing.items() if ms)
                 or "none")
              + f". Points marked not valid: the ROM's held-out NRMSE exceeds {100 * MAX_VALID_NRMSE:g} % (e.g. a "
              "base flow that did not converge). vortex stops at Mach 0.7 (its range). CSV: `euler_rom/boundary.csv` (with each ROM's ARMA "
              "orders and held-out NRMSE)."]
    _fragment("40_boundary", "\n".join(lines))


EULER_LABELS = {"transpiration": "euler", "ale": "euler-ale"}   # boundary columns per motion mode

MOTION_HEADER = ["grid", "flap", "mach", "motion", "flutter_speed", "frequency_ratio", "unstable_mode", "na", "nb",
                 "heldout_nrmse_max", "cpu_s"]


def _moving_wall_moment(grid, mach, a, c):
    """d C_m / d(d(h/b)/ds) of the pressure term a fixed-grid (transpiration) wall leaves out: on the
    body moving with velocity V, the body-frame base flow u_0 is seen through -rho V . u_0 (in
    potential theory exactly the difference between the pressure of the moving body and that of
    the fixed wall with V as its normal velocity; zero on a flat plate, where u_0 . e_y = 0 on the
    wall), integrated like the loads, per unit plunge rate. Returns [C_l, C_m, C_beta]."""
    from flutter_sim.aero.euler.source import EulerSource
    from flutter_sim.aero.euler.unsteady import UnsteadyRun
    source = EulerSource(a, c, 1, mach, grid=grid, progress=False)
    run = UnsteadyRun(source.base_flow(), source.kinematics, source.physical_step(), "transpiration", source.dual_time)
    w = run.flow.w[:, 0]
    vx, vy = run.wall_face_velocity([1.0, 0.0, 0.0])             # unit plunge rate
    dp = -(vx * w[:, 1] + vy * w[:, 2])                          # -rho V . u_0 per wall face
    return run.coefficients(run.pressure_forces(dp, np.zeros(3)), np.zeros(3))


def _plunge_moment_gap(grid, mach):
    """From the harmonic CSV of `grid`: per k, the plunge moment of transpiration minus ALE per unit
    plunge rate, (magnitude / k, phase against the displacement [deg]), or {} if a run is missing."""
    rows = [r for r in _read_csv(f"harmonic_{grid}.csv")
            if float(r["mach"]) == mach and r["dof"] == "plunge" and r["load"] == "C_m"]
    by_motion = {}
    for r in rows:
        by_motion.setdefault(r["motion"], {})[float(r["k"])] = (
            float(r["euler_mag"]) * np.exp(1j * math.radians(float(r["euler_phase_deg"]))))
    if not {"transpiration", "ale"} <= set(by_motion):
        return {}
    gap = {}
    for k, value in sorted(by_motion["transpiration"].items()):
        if k in by_motion["ale"]:
            e = value - by_motion["ale"][k]
            gap[k] = (abs(e) / k, math.degrees(np.angle(e)))
    return gap


def motion_study(args):
    """The Euler-ROM flutter point trained with transpiration against ALE (the moving grid), and why
    they part: the plunge moment of transpiration against ALE beside the moving-wall term."""
    from flutter_sim.rom import get_rom
    from flutter_sim.structure import resolve_parameters
    params = resolve_parameters(args.preset)
    preset = _preset_name(args.preset)
    rows, points = [], {}
    for flap, grid, mach, motion in itertools.product(args.flaps, args.grids, args.machs, ("transpiration", "ale")):
        result, entry = euler_flutter(params, preset, flap, mach, grid, motion=motion)
        if entry is None and args.train:   # neither cached nor in the ledger
            start = time.process_time()
            get_rom(params, flap, mach, aero="euler", source_options={"grid": grid, "motion": motion})
            result, entry = euler_flutter(params, preset, flap, mach, grid, cpu_s=time.process_time() - start,
                                          motion=motion)
        if entry is None:
            continue
        points[flap, grid, mach, motion] = result
        rows.append([grid, flap, mach, motion] + ([result.flutter_speed, result.frequency_ratio,
                                                         result.unstable_mode] if result else [None] * 3)
                    + [entry["na"], entry["nb"], max(entry["heldout_nrmse"]), entry.get("cpu_s")])
    _write_csv("motion.csv", MOTION_HEADER, rows)
    lines = ["## Transpiration against ALE: the Euler-ROM flutter point", "",
             f"Command: `make validate-rom VALIDATE_ROM=\"motion --grids {' '.join(args.grids)} --machs "
             f"{' '.join(f'{m:g}' for m in args.machs)} --flaps {' '.join(args.flaps)} --train\"` (`--train` trains the ROMs neither cached nor in the "
             "ledger; without it the section trains none). The same 3211 training and held-out multisine, the ROM trained once on the fixed grid "
             "with the motion as wall transpiration (the default) and once on the grid moved with it (ALE: rigid pitch "
             "and plunge, the flap deformation), default preset.", "",
             "| flap | grid | Mach | v*_f transpiration | v*_f ALE | ALE / transpiration - 1 | w_f/w_a transpiration | w_f/w_a ALE "
             "| mode | held-out NRMSE (max) transpiration / ALE | training CPU [s] ALE |",
             "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    by_key = {(r[1], r[0], r[2], r[3]): r for r in rows}
    for flap, grid, mach in itertools.product(args.flaps, args.grids, args.machs):
        t, ale = points.get((flap, grid, mach, "transpiration")), points.get((flap, grid, mach, "ale"))
        if t is None or ale is None:
            continue
        rt, ra = by_key[flap, grid, mach, "transpiration"], by_key[flap, grid, mach, "ale"]
        modes = t.unstable_mode if t.unstable_mode == ale.unstable_mode else f"{t.unstable_mode} / {ale.unstable_mode}"
        cpu = "-" if ra[10] is None else f"{ra[10]:.0f}"
        lines.append(f"| {flap} | {grid} | {mach:g} | {t.flutter_speed:.4f} | {ale.flutter_speed:.4f} | "
                     f"{100 * (ale.flutter_speed / t.flutter_speed - 1):+.2f} % | {t.frequency_ratio:.3f} | "
                     f"{ale.frequency_ratio:.3f} | {modes} | {100 * rt[9]:.2f} / {100 * ra[9]:.2f} % | {cpu} |")
    lines += ["", "Why they part. The fixed wall with the motion's velocity V as its normal velocity leaves out a "
              "first-order pressure term of the moving body: in potential theory the body's pressure is the fixed "
              "wall's plus rho V . u_0, with u_0 the base flow along the wall (body frame). On a flat plate u_0 is "
              "along the plate and the term is zero for plunge; on the 12 % thick section the flow rises over the "
              "front and falls behind it, so for plunge it is a couple with almost no lift, proportional to the "
              "plunge rate at every k. Measured (harmonic section, transpiration minus ALE, plunge moment about the "
              "elastic axis per unit d(h/b)/ds) beside that term evaluated on the base flow:", "",
              "| grid | Mach | k: gap / k (phase vs displacement) | moving-wall term d C_m / d(d(h/b)/ds) (and d C_l) |",
              "| --- | --- | --- | --- |"]
    for grid in sorted({g for g in args.grids} | {"G0"}):
        for mach in (0.3, 0.5):
            gap = _plunge_moment_gap(grid, mach)
            if not gap:
                continue
            term = _moving_wall_moment(grid, mach, params.a, params.hinge_c)
            cells = ", ".join(f"{k:g}: {g:.4f} ({phase:+.1f} deg)" for k, (g, phase) in gap.items())
            lines.append(f"| {grid} | {mach:g} | {cells} | {term[1]:+.4f} ({term[0]:+.4f}) |")
    lines += ["", "A gap at -90 deg is a moment against the plunge rate (the displacement's phase is 0); the "
              "term's sign is per unit rate, so -0.14 there reads as 0.14 at -90 deg. CSV: `euler_rom/motion.csv`."]
    _fragment("45_motion", "\n".join(lines))


GRID_CELLS = {"G0": 80 * 32, "G1": 160 * 64, "G2": 320 * 128, "G3": 640 * 256}


def step_cost(grid, steps, mach=0.5):
    """CPU seconds per physical step and mean inner iterations of the first `steps` steps of the
    3211 training motion (plain flap, transpiration), from the cached steady flow of `grid` or,
    if it is not cached, from the finest cached coarser one prolonged by injection (not
    re-converged: its steps carry the steady convergence on top, an upper bound of the cost).

    Returns
    -------
    cpu_per_step : float
    mean_inner : float
    start : str
        Which flow the steps started from.
    """
    from flutter_sim.aero.euler.grid import GRID_LEVELS, make_grid
    from flutter_sim.aero.euler.source import EulerSource, steady_cache_path, steady_flow
    from flutter_sim.aero.euler.solver import EulerFlow
    from flutter_sim.aero.euler.unsteady import UnsteadyRun
    from flutter_sim.rom import training_motion
    from flutter_sim.structure import resolve_parameters
    params = resolve_parameters(None)
    source = EulerSource(params.a, params.hinge_c, 1, mach, grid=grid, progress=False)
    candidates = sorted((g for g in GRID_LEVELS if GRID_LEVELS[g] >= GRID_LEVELS[grid]), key=GRID_LEVELS.get)
    start = next((g for g in candidates if os.path.exists(steady_cache_path(g, mach)[1])), None)
    if start is None:
        raise SystemExit(f"no cached steady flow at Mach {mach:g} on {grid} or coarser")
    flow = steady_flow(start, mach)[0]
    while flow.grid.name != grid:
        finer = next(g for g, level in GRID_LEVELS.items() if level == GRID_LEVELS[flow.grid.name] // 2)
        fine = EulerFlow(make_grid(finer), mach)
        fine.prolong_from(flow)
        flow = fine
    run = UnsteadyRun(flow, source.kinematics, source.physical_step(), source.motion, source.dual_time)
    motion = training_motion(source.ds)
    cpu = time.process_time()
    for n in range(steps):
        run.step(motion.displacement[n], motion.rate[n])
    return (time.process_time() - cpu) / steps, float(np.mean(run.inner_counts)), (
        f"{start} steady flow" + ("" if start == grid else f", prolonged to {grid}"))


def grid_study(args):
    """Euler-ROM flutter speed of the plain flap on the grids whose ROMs are cached or in the ledger,
    and the measured cost per training step of every grid (G3's ROM extrapolated from it)."""
    from flutter_sim.structure import resolve_parameters
    params = resolve_parameters(args.preset)
    rows = []
    for mach in args.machs:
        for grid in args.grids:
            result, entry = euler_flutter(params, _preset_name(args.preset), "plain", mach, grid)
            if entry is None:
                continue
            rows.append([mach, grid, GRID_CELLS[grid], result.flutter_speed if result else None,
                         result.frequency_ratio if result else None, result.unstable_mode if result else None,
                         entry["na"], entry["nb"], max(entry["heldout_nrmse"]), entry["cpu_s"], entry["commit"]])
    _write_csv("grid_study.csv", ["mach", "grid", "cells", "flutter_speed", "frequency_ratio", "unstable_mode",
                                  "rom_na", "rom_nb", "rom_max_heldout_nrmse", "rom_cpu_s", "commit"], rows)
    lines = ["## Grid study: the Euler-ROM flutter speed (plain flap)", "",
             f"Command: `make validate-rom VALIDATE_ROM=\"grid --grids {' '.join(args.grids)} --cost-steps "
             f"{args.cost_steps}\"` (trains none: the cached ROMs, else the entries of `euler_rom/rom_ledger.json` "
             "recorded under the current settings; train with `make validate-rom VALIDATE_ROM=\"roms --grid G2 "
             "--machs 0.5 0.85\"`, which records each ROM in the ledger). Change against the finest grid present "
             "at each Mach; the commit that recorded each ROM.", "",
             "| Mach | grid | cells | v*_f | w_f/w_a | mode | na, nb | held-out NRMSE | ROM CPU [min] | recorded at | "
             "change vs finest |", "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for mach in args.machs:
        sel = [r for r in rows if r[0] == mach and r[3] is not None]
        finest = max(sel, key=lambda r: r[2]) if sel else None
        for r in sel:
            cpu = "-" if r[9] is None else f"{r[9] / 60:.0f}"
            lines.append(f"| {r[0]:g} | {r[1]} | {r[2]} | {r[3]:.4f} | {r[4]:.3f} | {r[5]} | {r[6]}, {r[7]} | "
                         f"{r[8]:.4f} | {cpu} | {r[10]} | {100 * (r[3] - finest[3]) / finest[3]:+.2f} % |")
    missing = [f"{g} M{m:g}" for m in args.machs for g in args.grids
               if not any(r[0] == m and r[1] == g for r in rows)]
    lines += ["", "Not run (neither cached nor in the ledger): " + (", ".join(missing) or "none") + "."]
    header = ["grid", "cells", "steps", "cpu_s_per_step", "mean_inner", "start", "load_average"]
    if args.cost_steps:
        costs = []
        for grid in args.cost_grids:
            cpu, inner, start = step_cost(grid, args.cost_steps)
            costs.append([grid, GRID_CELLS[grid], args.cost_steps, cpu, inner, start, os.getloadavg()[0]])
            print(costs[-1], flush=True)
        _write_csv("grid_cost.csv", header, costs)
    costs = [[r.get(h) for h in header] for r in _read_csv("grid_cost.csv")]   # the last measurement
    if costs:
        lines += ["", "Cost per physical step (`--cost-steps N` measures it again): the first N steps of the 3211 "
                  "training motion (plain flap, Mach 0.5, transpiration), CPU seconds of one process on this shared "
                  "2-core machine, with the load average when it was measured. A ROM is the two records "
                  f"(3211 training and held-out multisine, {ROM_RECORD_STEPS} steps) plus the steady base flow "
                  f"(about {BASE_FLOW_CYCLES} multigrid cycles on the grid, each about one inner iteration, plus "
                  "the coarser levels of the sequence): the estimate is records x CPU per step + "
                  f"{BASE_FLOW_CYCLES} x CPU per inner iteration.", "",
                  "| grid | cells | steps | CPU per step [s] | mean inner iterations | started from | load average | "
                  "ROM estimate [CPU min] |", "| --- | --- | --- | --- | --- | --- | --- | --- |"]
        for grid, cells, steps, cpu, inner, start, load in costs:
            cpu, inner = float(cpu), float(inner)
            estimate = ROM_RECORD_STEPS * cpu + BASE_FLOW_CYCLES * cpu / inner
            load = f"{float(load):.1f}" if load else "-"
            lines.append(f"| {grid} | {cells} | {steps} | {cpu:.3f} | {inner:.1f} | {start} | {load} | "
                         f"{estimate / 60:.0f} |")
    _fragment("50_grid", "\n".join(lines))


def main(argv=None):
    from flutter_sim.aero.euler.motion import MOTION_MODES

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="section", required=True)
    roms = sub.add_parser("roms", help="train/cache Euler ROMs")
    roms.add_argument("--grid", default="G1")
    roms.add_argument("--flaps", nargs="+", default=["plain"])
    roms.add_argument("--machs", nargs="+", type=float, default=list(FIG10_MACHS))
    roms.add_argument("--preset", default=None)
    roms.add_argument("--workers", type=int, default=1, help="parallel worker processes (cases at a time)")
    roms.add_argument("--motion", default="transpiration", choices=MOTION_MODES,
                      help="the training motion on the fixed grid (transpiration) or the moving grid (ale)")
    roms.set_defaults(run=train_roms)
    harm = sub.add_parser("harmonic", help="Euler against possio, harmonic motion")
    harm.add_argument("--grid", default="G1")
    harm.add_argument("--motions", nargs="+", default=["transpiration"], choices=MOTION_MODES)
    harm.add_argument("--machs", nargs="+", type=float, default=[0.5, 0.3])
    harm.add_argument("--preset", default=None)
    harm.add_argument("--modes", nargs="+", default=["pitch", "plunge", "plain", "morph2", "morph3", "morph4"])
    harm.set_defaults(run=harmonic)
    lin = sub.add_parser("linearity", help="half-amplitude 3211 against the cached training run")
    lin.add_argument("--grid", default="G1")
    lin.add_argument("--flap", default="plain")
    lin.add_argument("--machs", nargs="+", type=float, default=[0.5])
    lin.add_argument("--preset", default=None)
    lin.set_defaults(run=linearity)
    bound = sub.add_parser("boundary", help="Fig. 10 layout from the cached Euler ROMs, vortex and possio")
    bound.add_argument("--flaps", nargs="+", default=["plain", "morph2", "morph3", "morph4"])
    bound.add_argument("--machs", nargs="+", type=float, default=list(FIG10_MACHS))
    bound.add_argument("--preset", default=None)
    bound.add_argument("--motions", nargs="+", default=["transpiration", "ale"], choices=MOTION_MODES,
                       help="Euler ROMs trained with these motion modes, one column each")
    bound.set_defaults(run=boundary)
    mot = sub.add_parser("motion", help="Euler-ROM flutter point, transpiration against ALE training")
    mot.add_argument("--grids", nargs="+", default=["G0", "G1"])
    mot.add_argument("--machs", nargs="+", type=float, default=[0.5, 0.8, 0.85])
    mot.add_argument("--flaps", nargs="+", default=["plain"])
    mot.add_argument("--preset", default=None)
    mot.add_argument("--train", action="store_true", help="train the ROMs neither cached nor in the ledger")
    mot.set_defaults(run=motion_study)
    grid = sub.add_parser("grid", help="Euler-ROM flutter speed over grids (cached ROMs)")
    grid.add_argument("--grids", nargs="+", default=["G0", "G1", "G2", "G3"])
    grid.add_argument("--machs", nargs="+", type=float, default=[0.5, 0.85])
    grid.add_argument("--preset", default=None)
    grid.add_argument("--cost-steps", type=int, default=0, help="measure the CPU cost of this many training steps")
    grid.add_argument("--cost-grids", nargs="+", default=["G1", "G2", "G3"])
    grid.set_defaults(run=grid_study)
    every = sub.add_parser("all", help="every section in turn (trains the plain-flap G1 ROMs first)")
    every.set_defaults(run=lambda _: [main(section) for section in (
        ["roms"], ["harmonic"], ["linearity"], ["boundary"], ["grid"])])
    args = parser.parse_args(argv)
    _commit()
    args.run(args)
    return 0


if __name__ == "__main__":
    sys.exit(main())
