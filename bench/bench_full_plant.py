"""Cost per loop step of the full-order plants (vortex, Euler) against the ROM plant and real time.

Vortex, in one run: the ROM plant's step (the baseline), the full-order plant's step (the
structure coupled to the vortex lattices), the vortex stepper alone (one step of its three
Richardson lattices), and the solver's whole-record `simulate` per sample at its own ds (the
batch path the ROM builder uses). Prints microseconds per step, the ratio to the baseline,
and the fraction of the 1 kHz loop period (1000 us) each one takes: a fraction above 1
cannot run in real time at 1 kHz on this machine.

Euler (`--euler-grids`, Mach 0.5, plain flap, transpiration, open loop after the 5 deg/s
pitch-rate kick): per grid, the CPU time of the plant's set-up (steady flow from the cache,
the finite-difference Jacobian: 7 trial steps) and of `--euler-steps` loop steps, as CPU
seconds per simulated second (the factor slower than real time), with the coupling passes
per step and the inner pseudo-time iterations per BDF2 step. Needs the Euler ROM of each grid
(cached in $FLUTTER_CACHE_DIR/rom, else trained first: minutes of CPU).

Usage: .venv/bin/python bench/bench_full_plant.py [--speed-ratio 1.05] [--steps 300]
           [--euler-grids G0 [G1]] [--euler-steps 40]
"""
import argparse
import os
import sys
import time
import timeit

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
for package in ("flutter_sim", "flutter_controller"):
    sys.path.insert(0, os.path.join(ROOT, "src", package))

from flutter_sim.aero.source import Motion  # noqa: E402
from flutter_sim.scenario import Scenario, build_plant, scenario_model  # noqa: E402


def per_step_us(run_steps, n_steps, repeats=3):
    """Shortest wall time per step of `run_steps(n_steps)` over `repeats` calls [us]."""
    return 1e6 * min(timeit.repeat(lambda: run_steps(n_steps), number=1, repeat=repeats)) / n_steps


def plant_stepper(plant):
    def run(n_steps):
        plant.reset()
        for k in range(n_steps):
            plant.step(1e-3 * np.sin(0.05 * k))
    return run


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--speed-ratio", type=float, default=1.05)
    parser.add_argument("--steps", type=int, default=300)
    parser.add_argument("--euler-grids", nargs="*", default=["G0"], metavar="GRID",
                        help="Euler grids to time (default G0; G1 needs its ROM cached, else 5 CPU minutes)")
    parser.add_argument("--euler-steps", type=int, default=40)
    args = parser.parse_args()
    vortex_costs(args)
    for grid in args.euler_grids:
        euler_cost(grid, args.speed_ratio, args.euler_steps)


def euler_cost(grid, speed_ratio, n_steps):
    """Print the CPU cost of the full-order Euler plant on ``grid`` (see the module docstring)."""
    scenario = Scenario(aero="euler", mach=0.5, aero_grid=grid, speed_ratio=speed_ratio).quiet()
    scenario_model(scenario)   # the ROM (for v*_f), from the cache
    start = time.process_time()
    plant = build_plant(scenario.with_changes(plant="full"))
    setup = time.process_time() - start
    passes = []
    start = time.process_time()
    for _ in range(n_steps):
        plant.step(0.0)
        passes.append(plant.iterations)
    per_step = (time.process_time() - start) / n_steps
    inner = plant.stepper.run.inner_counts[plant.stepper.substeps:]
    print(f"euler {grid} ({plant.stepper.run.flow.w.shape[0] * plant.stepper.run.flow.w.shape[1]} cells), "
          f"v* {plant.v_star:.4f}, ds {plant.stepper.ds:.4f}, {plant.stepper.substeps} BDF2 step(s) per loop step: "
          f"set-up {setup:.1f} CPU s; {1e3 * per_step:.1f} CPU ms per loop step over {n_steps} steps = "
          f"{per_step / scenario.dt_s:.0f} CPU s per simulated s; coupling passes per step "
          f"{np.mean(passes):.2f} (max {max(passes)}); inner iterations per BDF2 step {np.mean(inner):.1f}")


def vortex_costs(args):

    scenario = Scenario(speed_ratio=args.speed_ratio)
    rom_plant = build_plant(scenario)
    full_plant = build_plant(scenario.with_changes(plant="full"))
    stepper = full_plant.stepper
    solver = stepper.solver
    rng = np.random.default_rng(0)
    ends = 1e-3 * rng.standard_normal((args.steps + 1, stepper.motion_size))

    def stepper_alone(n_steps):
        stepper.reset()
        for k in range(n_steps):
            stepper.trial(ends[k], ends[k + 1])
            stepper.commit(ends[k], ends[k + 1])

    record = 3000
    rate = np.cumsum(rng.standard_normal((record, 3)), axis=0) * 1e-3
    motion = Motion(solver.ds, np.cumsum(rate, axis=0) * solver.ds, rate)

    rows = [("ROM plant step (baseline)", per_step_us(plant_stepper(rom_plant), args.steps)),
            ("full-order plant step", per_step_us(plant_stepper(full_plant), args.steps)),
            ("vortex stepper step", per_step_us(stepper_alone, args.steps)),
            (f"solver simulate per sample (ds {solver.ds:g}, {record} samples)",
             1e6 * min(timeit.repeat(lambda: solver.simulate(motion), number=1, repeat=3)) / record)]
    print(f"v* ratio {args.speed_ratio:g}: loop ds = {stepper.ds:.4f} semichords, {stepper.substeps} coarse "
          f"lattice steps per loop step (x1, x2, x4), wake {solver.wake_length:g} semichords")
    baseline = rows[0][1]
    print(f"{'':58} {'us/step':>9} {'ratio':>8} {'of 1 ms':>8}")
    for name, value in rows:
        print(f"{name:58} {value:9.1f} {value / baseline:8.1f} {value / 1000.0:8.2f}")


if __name__ == "__main__":
    main()
