"""Cost per time step of the vortex solver versus history length: bounded by the wake.

For histories of growing length the default solver (wake dropped `--wake` semichords behind
the trailing edge) is timed against the same solver keeping the whole wake (wake length =
the history's length of travel). Prints milliseconds per 1000 steps and the ratio to the
baseline measured in the same run (the shortest history with the bounded wake): the bounded
wake stays near 1, the unbounded one grows with the history. Also prints the time of a
3000-step history (the ROM builder's use) and the solver's build time.

Usage: .venv/bin/python bench/bench_vortex.py [--steps 1000 2000 4000 8000 16000] [--wake 300]
"""
import argparse
import os
import sys
import time
import timeit

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.join(ROOT, "src", "flutter_sim"))

from flutter_sim.aero.source import Motion  # noqa: E402
from flutter_sim.aero.vortex import VortexLatticeSolver  # noqa: E402

A, C = -0.4, 0.6


def random_motion(ds, n_steps, seed=0):
    """Smooth random motion of all three DOFs (the cost does not depend on the signal)."""
    rng = np.random.default_rng(seed)
    rate = np.cumsum(rng.standard_normal((n_steps, 3)), axis=0) * 1e-3
    return Motion(ds, np.cumsum(rate, axis=0) * ds, rate)


def best_time(function, repeats=5):
    """Shortest wall time of `repeats` calls [s]."""
    return min(timeit.repeat(function, number=1, repeat=repeats))


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, nargs="+", default=[1000, 2000, 4000, 8000, 16000])
    parser.add_argument("--wake", type=float, default=300.0, help="bounded wake length [semichords]")
    args = parser.parse_args()

    start = time.perf_counter()
    bounded = VortexLatticeSolver(A, C, 1, wake_length=args.wake)
    build = time.perf_counter() - start
    ds = bounded.ds
    print(f"solver: n_panels={bounded.n_panels} (x1, x2, x4), ds={ds}, wake {args.wake:g} semichords; "
          f"build {build:.3f} s")
    three_thousand = best_time(lambda: bounded.simulate(random_motion(ds, 3000)))
    print(f"3000-step history: {three_thousand:.3f} s")

    baseline = None
    print(f"{'steps':>6} {'wake':>9} {'ms/1000 steps':>14} {'ratio':>7}")
    for n_steps in args.steps:
        motion = random_motion(ds, n_steps)
        per_1000 = 1e3 * best_time(lambda: bounded.simulate(motion)) / n_steps * 1000
        baseline = baseline or per_1000
        print(f"{n_steps:>6} {'bounded':>9} {per_1000:>14.1f} {per_1000 / baseline:>7.2f}")
        whole = VortexLatticeSolver(A, C, 1, wake_length=max(2.0, n_steps * ds))
        per_1000 = 1e3 * best_time(lambda: whole.simulate(motion), repeats=1) / n_steps * 1000
        print(f"{n_steps:>6} {'whole':>9} {per_1000:>14.1f} {per_1000 / baseline:>7.2f}")


if __name__ == "__main__":
    main()
