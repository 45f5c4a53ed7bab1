"""Throughput of the Euler solver's kernels against a memory-bandwidth baseline.

For each grid: the spatial residual kernel (convective fluxes, boundary conditions, JST
dissipation), one single-grid five-stage pseudo-time iteration and one multigrid cycle (the
default iteration), in cell-updates per second on one core (CPU time of this process, best of
several repeats), and their time relative to a numpy copy of the same arrays (the state plus
the geometry the kernel reads: a pure memory-bandwidth baseline measured in the same run).

``--multigrid GRID``: multigrid against the single grid on one grid, in the same run: CPU to a
steady residual drop of 1e-5 from free stream (Mach 0.5, alpha 1.25 deg; the single grid is
capped at 6000 iterations), and 20 physical steps of a small pitch-plunge-flap motion at the
default inner tolerance (CPU per step, inner iterations or cycles per step, and the largest load
error against the same steps converged to a 1e-5 drop).
Optionally (``--training``) one 3211 training run on G1 at Mach 0.5, timed in CPU seconds
(the target is 300 s on one core): from rest, then for a second flap kind resuming from the
shared flap-free first part (`EulerSource.simulate`), with their ratio.

``--sweep``: the whole Fig. 10 sweep (4 flaps x Mach 0.4-0.9 on G1, ``--sweep-machs``) with
``--workers`` processes (default 2; ``--sweep-grid G0`` for a quick check) from an empty cache (its own temporary
``FLUTTER_CACHE_DIR``: base flows, shared prefixes and ROMs all computed), in wall time against
the 60-minute target; then the same sweep again, all cached, and how many of its ROMs are
equal bit for bit to same-key ROMs of the project's cache (``cache/rom``), where there are.

``--motion ale`` runs both on the moving grid instead of with transpiration.

Usage: .venv/bin/python bench/bench_euler.py [--grids G0 G1 G2] [--multigrid G1] [--training]
       [--sweep [--sweep-machs 0.4 0.5 ...] [--workers 2]] [--motion transpiration|ale]
"""
import argparse
import os
import sys
import time
import timeit

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.join(ROOT, "src", "flutter_sim"))

from flutter_sim.aero.euler import kernels  # noqa: E402
from flutter_sim.aero.euler.grid import make_grid  # noqa: E402
from flutter_sim.aero.euler.motion import MOTION_MODES  # noqa: E402
from flutter_sim.aero.euler.solver import EulerFlow, SchemeSettings  # noqa: E402


def best_time(function, repeats=7, number=5):
    """Best CPU time of one call [s] (process time: robust on a shared, loaded machine)."""
    return min(timeit.repeat(function, number=number, repeat=repeats, timer=time.process_time)) / number


def bench_grid(name):
    flow = EulerFlow(make_grid(name), 0.5, 1.25)
    flow.solve_steady(max_iterations=50)  # a non-uniform state
    s = flow.scheme
    res = np.empty_like(flow.w)
    arrays = (flow.w, flow.sxi, flow.syi, flow.sxj, flow.syj, flow.vol)

    def residual():
        kernels.residual(flow.w, s.k2, s.k4, flow.sxi, flow.syi, flow.sxj, flow.syj, flow.gi, flow.gj,
                         flow.wall_flux, flow.dsx, flow.dsy, flow.far, res)

    saved = flow.w.copy()
    single = EulerFlow(flow.grid, 0.5, 1.25, SchemeSettings(multigrid_levels=1))
    single.w = saved.copy()

    def iteration():
        single.iterate()

    def cycle():
        flow.iterate()

    def copy():
        for array in arrays:
            array.copy()

    residual()
    iteration()
    t_residual, t_copy = best_time(residual), best_time(copy)
    t_iteration = best_time(iteration, repeats=3, number=3)
    cycle()
    t_cycle = best_time(cycle, repeats=3, number=3)
    flow.w = saved
    cells = flow.grid.cells
    megabytes = sum(array.nbytes for array in arrays) / 1e6
    print(f"{name}: {cells} cells; residual {t_residual * 1e3:.3f} ms = {cells / t_residual / 1e6:.2f} M cell-updates/s; "
          f"copy of the same {megabytes:.2f} MB {t_copy * 1e3:.3f} ms ({megabytes / 1e3 / t_copy:.1f} GB/s); "
          f"residual / copy = {t_residual / t_copy:.1f}; one 5-stage iteration {t_iteration * 1e3:.2f} ms "
          f"= {cells / t_iteration / 1e6:.3f} M cell-iterations/s ({t_iteration / t_copy:.0f} x copy); one multigrid "
          f"cycle ({len(flow._multigrid.shapes)} levels) {t_cycle * 1e3:.2f} ms = {t_cycle / t_iteration:.2f} iterations")


def bench_multigrid(name):
    from flutter_sim.aero.euler.motion import SEMICHORD, SectionKinematics
    from flutter_sim.aero.euler.unsteady import DualTimeSettings, UnsteadyRun
    grid = make_grid(name)
    results = {}
    for label, levels, cap in (("single grid", 1, 6000), ("multigrid", SchemeSettings().multigrid_levels, 6000)):
        flow = EulerFlow(grid, 0.5, 1.25, SchemeSettings(multigrid_levels=levels))
        start = time.process_time()
        history = flow.solve_steady(max_iterations=cap, residual_drop=1e-5)
        results[label] = time.process_time() - start
        print(f"{name} steady, Mach 0.5, alpha 1.25: {label}: {len(history)} iterations, drop {history[-1] / history[0]:.1e}, "
              f"{results[label]:.1f} s CPU, C_l {flow.steady_coefficients()['cl']:.6f}", flush=True)
    print(f"{name} steady: single grid / multigrid CPU = {results['single grid'] / results['multigrid']:.1f} "
          f"(the single grid capped at 6000 iterations if it did not reach 1e-5)")
    base = EulerFlow(grid, 0.5, 0.0)
    base.solve_steady(max_iterations=3000, residual_drop=1e-8)
    kinematics = SectionKinematics(-0.4, 0.6, 1)
    dt = 0.2 * SEMICHORD / 0.5
    s = 0.2 * np.arange(1, 21)
    phases = np.array([0.0, 1.0, 2.0])
    frequencies = np.array([0.5, 0.4, 0.3])
    displacement = 0.005 * np.sin(np.outer(s, frequencies) + phases)
    rate = 0.005 * frequencies * np.cos(np.outer(s, frequencies) + phases)

    def steps(levels, drop):
        flow = EulerFlow(grid, 0.5, 0.0, SchemeSettings(multigrid_levels=levels))
        flow.w = base.w.copy()
        run = UnsteadyRun(flow, kinematics, dt, "transpiration", DualTimeSettings(inner_drop=drop, max_inner=400))
        start = time.process_time()
        loads = np.array([run.step(x, r) for x, r in zip(displacement, rate)])
        return loads, (time.process_time() - start) / len(s), np.mean(run.inner_counts)

    reference, _, _ = steps(SchemeSettings().multigrid_levels, 1e-5)
    scale = np.abs(reference).max(axis=0)
    default_drop = DualTimeSettings().inner_drop
    cost = {}
    for label, levels in (("single grid", 1), ("multigrid", SchemeSettings().multigrid_levels)):
        loads, cost[label], inner = steps(levels, default_drop)
        error = 100 * (np.abs(loads - reference).max(axis=0) / scale)
        print(f"{name} 20 physical steps at inner drop {default_drop:g}: {label}: {cost[label]:.3f} s CPU per step, "
              f"{inner:.1f} inner iterations per step, largest load error vs converged steps "
              f"C_l {error[0]:.3f} %, C_m {error[1]:.3f} %, C_beta {error[2]:.3f} %", flush=True)
    print(f"{name} unsteady: single grid / multigrid CPU per step = {cost['single grid'] / cost['multigrid']:.2f}")


def bench_training(motion_mode):
    from flutter_sim.aero.euler.source import EulerSource, steady_flow
    from flutter_sim.rom import training_motion
    steady_flow("G1", 0.5)  # cached base flow, not timed
    cpu = {}
    for label, flap_order in (("from rest", 1), ("resumed", 2)):
        source = EulerSource(-0.4, 0.6, flap_order, 0.5, grid="G1", motion=motion_mode, progress=True)
        motion = training_motion(source.ds)
        prefix = source.shared_prefix_file(motion)
        if label == "from rest" and os.path.exists(prefix):   # the first flap computes the shared part itself
            os.unlink(prefix)
        wall, start = time.perf_counter(), time.process_time()
        source.simulate(motion)
        wall, cpu[label] = time.perf_counter() - wall, time.process_time() - start
        print(f"3211 training, G1, Mach 0.5, {motion_mode}, flap order {flap_order} ({label}): {motion.n_samples} samples, "
              f"{cpu[label]:.0f} s CPU ({wall:.0f} s wall), {np.mean(source.last_run.inner_counts):.1f} inner "
              f"iterations per step; target 300 s: ratio {cpu[label] / 300.0:.2f}", flush=True)
    print(f"3211 training ({motion_mode}): resumed / from rest CPU = {cpu['resumed'] / cpu['from rest']:.2f}")


def bench_sweep(machs, workers, grid="G1", motion_mode="transpiration"):
    import tempfile

    from flutter_sim.aero.euler.sweep import sweep_roms
    from flutter_sim.flaps import FLAP_KINDS
    from flutter_sim.structure import resolve_parameters
    from flutter_sim.rom import cache_dir as rom_cache_dir

    project_roms = rom_cache_dir()
    with tempfile.TemporaryDirectory(prefix="bench_sweep_") as root:
        os.environ["FLUTTER_CACHE_DIR"] = root   # the workers (spawned) inherit it
        params = resolve_parameters()
        times = []
        for label in ("empty cache", "all cached"):
            wall = time.perf_counter()
            outcomes = sweep_roms(params, list(FLAP_KINDS), machs, "euler",
                                  {"grid": grid, "motion": motion_mode, "progress": False}, workers=workers, progress=True)
            times.append(time.perf_counter() - wall)
            failed = [f"{o.flap} M{o.mach:g}: {o.error}" for o in outcomes if o.status == "failed"]
            cpu = sum(o.cpu_s for o in outcomes)
            print(f"Fig. 10 sweep, {len(outcomes)} {grid} {motion_mode} ROMs, {workers} workers, {label}: {times[-1]:.0f} s wall "
                  f"({times[-1] / 60:.1f} min), {cpu:.0f} CPU s in the cases (base flows apart), "
                  f"{len(failed)} failed{': ' + '; '.join(failed) if failed else ''}", flush=True)
        print(f"Fig. 10 sweep from an empty cache / 60-minute target = {times[0] / 3600.0:.2f}")
        equal = compared = 0
        for name in sorted(os.listdir(os.path.join(root, "rom"))):
            reference = os.path.join(project_roms, name)
            if name.endswith(".npz") and os.path.exists(reference):
                compared += 1
                with np.load(os.path.join(root, "rom", name)) as new, np.load(reference) as old:
                    equal += set(new.files) == set(old.files) and all(np.array_equal(new[k], old[k]) for k in new.files)
        print(f"ROMs equal bit for bit to the project cache's ROM of the same key: {equal} of {compared} "
              f"(the others had no cached counterpart)")


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--grids", nargs="*", default=["G0", "G1", "G2"], help="kernel throughput on these grids (none: --grids alone)")
    parser.add_argument("--multigrid", metavar="GRID")
    parser.add_argument("--training", action="store_true")
    parser.add_argument("--sweep", action="store_true")
    parser.add_argument("--sweep-machs", nargs="+", type=float, default=[0.4, 0.5, 0.6, 0.7, 0.8, 0.9])
    parser.add_argument("--sweep-grid", default="G1", help="grid of the sweep (G0: a quick check of the bench)")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--motion", default="transpiration", choices=MOTION_MODES,
                        help="motion mode of --training and --sweep")
    args = parser.parse_args(argv)
    for name in args.grids:
        bench_grid(name)
    if args.multigrid:
        bench_multigrid(args.multigrid)
    if args.training:
        bench_training(args.motion)
    if args.sweep:
        bench_sweep(args.sweep_machs, args.workers, args.sweep_grid, args.motion)
    return 0


if __name__ == "__main__":
    sys.exit(main())
