"""Dask scaling of ``flutter sweep``: the same sweep on a local cluster of 2 worker processes
against 1 worker (the baseline, measured in the same run). Target: >= 1.8x.

The sweep: ``--cases`` LQG cases (plain flap, CG offsets x_alpha spread over 0.15..0.3, Mach 0,
1 s perturbation run), each run from an empty case cache (fresh output directories). Default
24 cases: at the end one worker may idle while the other finishes its last case, at most one
case time, 1/12 of the 2-worker sweep at 24 cases (1/6 at 12). The
ROMs are built once before timing, and every worker runs one warm-up case before the clock
starts (imports, numba compilation, in-process caches): what is timed is the sweep itself,
cluster start and stop excluded (they are printed apart). The load average
is printed before and after: on a machine shared with other jobs, 2 workers cannot get 2 free
cores and the ratio says more about the load than about Dask.

Usage: .venv/bin/python bench/bench_sweep.py [--cases 24] [--controller lqg]
"""
import argparse
import os
import sys
import tempfile
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path[:0] = [os.path.join(ROOT, "src", "flutter_sim"), os.path.join(ROOT, "src", "flutter_controller")]

from flutter_controller.sweep import parse_spec, run_case, run_sweep, start_client  # noqa: E402


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cases", type=int, default=24, help="cases in the sweep (default 24)")
    parser.add_argument("--controller", default="lqg", help="design of every case (default lqg)")
    args = parser.parse_args()
    x_alpha = [round(0.15 + 0.15 * k / max(args.cases - 1, 1), 4) for k in range(args.cases)]
    spec = parse_spec({"base": {"flap": "plain", "controller": args.controller, "duration_s": 1.0},
                       "grid": {"section.x_alpha": x_alpha}})
    # A case outside the timed set with the same ROM: into the disk cache before anything is timed.
    warm_case = dict(spec.cases[0], **{"section.x_alpha": 0.1})
    warm = run_case(warm_case)
    if warm["error"]:
        raise SystemExit(f"bench_sweep: warm-up case failed: {warm['error']}")
    print(f"load average before: {' '.join(f'{v:.2f}' for v in os.getloadavg())} ({os.cpu_count()} CPUs)")
    seconds = {}
    for workers in (1, 2):
        start = time.perf_counter()
        client = start_client(workers=workers)
        client.wait_for_workers(workers)
        client.run(run_case, warm_case)  # on every worker, untimed
        started_s = time.perf_counter() - start
        with tempfile.TemporaryDirectory() as out:
            start = time.perf_counter()
            result = run_sweep(spec, out, progress=False, client=client)
            seconds[workers] = time.perf_counter() - start
        cluster = client.cluster
        client.close()
        cluster.close()
        assert result["ran"] == args.cases and result["failed"] == 0, result["rows"]
        case_s = sum(row["wall_s"] for row in result["rows"]) / args.cases
        print(f"{workers} worker(s): {args.cases} cases in {seconds[workers]:.1f} s "
              f"(mean case wall time {case_s:.2f} s; cluster start + warm-up {started_s:.1f} s, not counted)")
    print(f"load average after: {' '.join(f'{v:.2f}' for v in os.getloadavg())}")
    print(f"speed-up 2 workers / 1 worker: {seconds[1] / seconds[2]:.2f}x (target >= 1.8x)")


if __name__ == "__main__":
    main()
