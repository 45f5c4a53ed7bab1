#!/usr/bin/env python3
"""Convergence of the vortex solver against Theodorsen / NACA 496 (plain flap, Mach 0).

Three studies, each printed as a table and written to <out>/convergence.csv and PNGs:

* panels: a single lattice (levels=1) of N panels, whose time step is its panel width
  2/N (so this is also the time-step study), and the solver's Richardson extrapolation
  over the nested N, 2N, 4N lattices (levels=3); error vs N;
* sample step: the solver sampled at ds = 0.05 ... 0.4 (cubic Hermite sub-steps between
  samples), driven by a time history of harmonic pitch and fitted after transients;
* wake length: the error at the lowest reduced frequency vs the wake kept.

Errors are the largest over k = 0.05, 0.1, 0.2, 0.5, 1 of |Q_vortex / Q_theodorsen| - 1 and
of the phase of that ratio [deg], for the pitch/plunge lift and moment (target 1 %, 1 deg)
and for the flap column, lift, moment and hinge moment per beta (target 2 %).

Usage: scripts/vortex_convergence.py [OUT_DIR]   (default out/convergence)
"""
import argparse
import csv
import os
import sys

import numpy as np
from tqdm import tqdm

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.join(ROOT, "src", "flutter_sim"))

from flutter_sim.aero.source import Motion  # noqa: E402
from flutter_sim.aero.theodorsen import harmonic_loads  # noqa: E402
from flutter_sim.aero.vortex import VortexLatticeSolver  # noqa: E402

A, C = -0.4, 0.6
K_CHECK = np.array([0.05, 0.1, 0.2, 0.5, 1.0])


def errors(response, reference):
    """Largest magnitude [%] and phase [deg] errors: pitch/plunge C_l, C_m and flap column."""
    ratio = response / reference
    mag, phase = 100 * np.abs(np.abs(ratio) - 1), np.abs(np.degrees(np.angle(ratio)))
    # k >= 0.2 separates the lattice error from the wake truncation, largest at low k.
    high = slice(2, None) if len(ratio) == len(K_CHECK) else slice(None)
    return {"pitch_plunge_mag_pct": mag[:, :2, :2].max(), "pitch_plunge_phase_deg": phase[:, :2, :2].max(),
            "flap_mag_pct": mag[:, :, 2].max(), "flap_phase_deg": phase[:, :, 2].max(),
            "pitch_plunge_mag_pct_k_ge_0.2": mag[high, :2, :2].max(), "flap_mag_pct_k_ge_0.2": mag[high, :, 2].max()}


def panel_study(reference):
    rows = []
    cases = [(n, 1) for n in (10, 20, 40, 80, 160)] + [(n, 3) for n in (10, 20, 40)]
    for n_panels, levels in tqdm(cases, desc="panels"):
        solver = VortexLatticeSolver(A, C, 1, n_panels=n_panels, ds=2.0 / n_panels, levels=levels)
        rows.append({"study": "panels", "n_panels": n_panels, "levels": levels,
                     "lattice_step": 2.0 / n_panels, "sample_ds": solver.ds, "wake_length": solver.wake_length,
                     **errors(solver.frequency_response(K_CHECK), reference)})
    return rows


def sample_step_study():
    rows = []
    for ds in tqdm((0.05, 0.1, 0.2, 0.4), desc="sample step"):
        solver = VortexLatticeSolver(A, C, 1, n_panels=40 if ds == 0.05 else 20, ds=ds)
        fitted = np.empty((K_CHECK.size, 3, 3), dtype=complex)
        for index, k in enumerate(K_CHECK):
            s = ds * np.arange(int(round(max(250.0, 12 * np.pi / k + 150.0) / ds)) + 1)
            ramp = np.where(s < 30.0, 0.5 * (1 - np.cos(np.pi * s / 30.0)), 1.0)
            ramp_rate = np.where(s < 30.0, 0.5 * np.pi / 30.0 * np.sin(np.pi * s / 30.0), 0.0)
            for dof in range(3):
                displacement, rate = np.zeros((s.size, 3)), np.zeros((s.size, 3))
                displacement[:, dof] = ramp * np.sin(k * s)
                rate[:, dof] = ramp_rate * np.sin(k * s) + ramp * k * np.cos(k * s)
                loads = solver.simulate(Motion(ds, displacement, rate))
                window = s >= s[-1] - 4 * np.pi / k  # the last two periods
                basis = np.column_stack([np.sin(k * s[window]), np.cos(k * s[window])])
                coef = np.linalg.lstsq(basis, loads[window], rcond=None)[0]
                fitted[index, :, dof] = coef[0] + 1j * coef[1]
        rows.append({"study": "sample_step", "n_panels": solver.n_panels, "levels": solver.levels,
                     "lattice_step": 2.0 / solver.n_panels, "sample_ds": ds, "wake_length": solver.wake_length,
                     **errors(fitted, harmonic_loads(K_CHECK, A, C))})
    return rows


def wake_study():
    rows = []
    k = K_CHECK[:1]
    for wake_length in tqdm((25.0, 50.0, 100.0, 200.0, 300.0, 600.0), desc="wake length"):
        solver = VortexLatticeSolver(A, C, 1, wake_length=wake_length)
        rows.append({"study": "wake_length", "n_panels": solver.n_panels, "levels": solver.levels,
                     "lattice_step": 2.0 / solver.n_panels, "sample_ds": solver.ds, "wake_length": wake_length,
                     **errors(solver.frequency_response(k), harmonic_loads(k, A, C))})
    return rows


def plot(rows, out_dir):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(13, 4))
    panels = [r for r in rows if r["study"] == "panels"]
    for levels, style in ((1, "o-"), (3, "s--")):
        subset = [r for r in panels if r["levels"] == levels]
        n = [r["n_panels"] for r in subset]
        label = "single lattice" if levels == 1 else "Richardson N, 2N, 4N"
        axes[0].loglog(n, [r["pitch_plunge_mag_pct"] for r in subset], style, label=f"pitch/plunge, {label}")
        axes[0].loglog(n, [r["flap_mag_pct"] for r in subset], style, alpha=0.6, label=f"flap, {label}")
        axes[0].loglog(n, [r["pitch_plunge_mag_pct_k_ge_0.2"] for r in subset], style, alpha=0.4,
                       label=f"pitch/plunge k >= 0.2, {label}")
    axes[0].axhline(1.0, color="k", lw=0.6)
    axes[0].set(xlabel="panels N (time step 2/N)", ylabel="max magnitude error [%]",
                title="panel count and time step")
    axes[0].legend(fontsize=7)
    for key, ax, xlabel, title in (("sample_ds", axes[1], "sample step ds", "sampled time history"),
                                   ("wake_length", axes[2], "wake length [semichords]", "wake truncation, k = 0.05")):
        study = "sample_step" if key == "sample_ds" else "wake_length"
        subset = [r for r in rows if r["study"] == study]
        x = [r[key] for r in subset]
        ax.plot(x, [r["pitch_plunge_mag_pct"] for r in subset], "o-", label="pitch/plunge |.| [%]")
        ax.plot(x, [r["flap_mag_pct"] for r in subset], "s-", label="flap |.| [%]")
        ax.plot(x, [r["pitch_plunge_phase_deg"] for r in subset], "^:", label="pitch/plunge phase [deg]")
        ax.set(xlabel=xlabel, title=title)
        ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(os.path.join(out_dir, "convergence.png"), dpi=120)
    plt.close(fig)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("out_dir", nargs="?", default=os.path.join(ROOT, "out", "convergence"))
    args = parser.parse_args()
    os.makedirs(args.out_dir, exist_ok=True)
    rows = panel_study(harmonic_loads(K_CHECK, A, C)) + sample_step_study() + wake_study()
    fields = list(rows[0])
    with open(os.path.join(args.out_dir, "convergence.csv"), "w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=fields)
        writer.writeheader()
        writer.writerows(rows)
    print(" ".join(f"{name:>14}" for name in fields))
    for row in rows:
        print(" ".join(f"{value:>14.4g}" if isinstance(value, float) else f"{value:>14}" for value in row.values()))
    plot(rows, args.out_dir)
    print(f"wrote {args.out_dir}/convergence.csv and convergence.png")


if __name__ == "__main__":
    main()
