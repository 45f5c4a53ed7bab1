"""Time to build the four ROMs and to run one flutter sweep (issue 3 targets: < 60 s, << 1 s).

Run: ``.venv/bin/python bench/bench_rom.py`` from the repository root. ROMs are built from
scratch into a temporary cache. Each time is also printed as a ratio to a baseline measured
in the same run (the machine's load changes absolute numbers):

* ROM build vs one vortex-solver run of the 3211 training motion (the source's own cost);
* flutter sweep vs one eigenvalue decomposition of the coupled state matrix.
"""
import os
import sys
import tempfile
import time
import timeit

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.join(ROOT, "src", "flutter_sim"))

import numpy as np  # noqa: E402

from flutter_sim import rom  # noqa: E402
from flutter_sim.aeroelastic import AeroelasticModel  # noqa: E402
from flutter_sim.flaps import FLAP_KINDS  # noqa: E402
from flutter_sim.flutter import find_flutter  # noqa: E402
from flutter_sim.structure import preset  # noqa: E402


def best_of(function, repeat):
    """Shortest wall time of `repeat` calls [s]."""
    return min(timeit.repeat(function, number=1, repeat=repeat))


def main():
    params = preset("karpel1981")
    source = rom.training_source(params, "plain")
    motion = rom.training_motion(source.ds)
    solver_run = best_of(lambda: source.simulate(motion), 3)

    with tempfile.TemporaryDirectory() as directory:
        start = time.perf_counter()
        roms = rom.get_roms(params, FLAP_KINDS, 0.0, directory=directory, progress=True)
        build_all = time.perf_counter() - start

    model = AeroelasticModel(params, roms["plain"])
    eig_once = best_of(lambda: np.linalg.eigvals(model.state_matrix(0.4)), 20)
    sweep = best_of(lambda: find_flutter(model.state_matrix, 0.05, 2.0, mu=params.mu), 3)

    print(f"baseline: one vortex-solver run of the 3211 motion ({motion.n_samples} samples): {solver_run:.3f} s")
    print(f"four ROMs from scratch: {build_all:.2f} s (target < 60 s), "
          f"{build_all / solver_run:.1f} x the solver baseline")
    print(f"baseline: one eigen-decomposition of A_ae ({model.n_states} states): {1e3 * eig_once:.3f} ms")
    print(f"one flutter sweep (scan + bisection to 1e-6): {1e3 * sweep:.1f} ms (target well under 1 s), "
          f"{sweep / eig_once:.0f} x the eigen baseline")


if __name__ == "__main__":
    main()
