"""Throughput and peak memory of ``bag info`` and ``bag metrics`` on a bag of >= 1e6 messages.

Writes a rosbag2-layout bag (tests/test_bag_writers.py, zstd chunks) of ``--steps`` loop
steps x 4 topics (/clock, measurement, state, command) into a temporary directory, then runs
each case in a fresh child process (so each one's peak RSS is its own) and prints messages
per second, the ratio to the baseline measured in the same run (raw MCAP record iteration with
mcap's StreamReader, no decoding), and peak RSS (VmHWM) with its excess over the baseline child.

Usage: .venv/bin/python bench/bench_bag.py [--steps 250000] [--keep DIR]
"""
import argparse
import json
import os
import subprocess
import sys
import tempfile
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path[:0] = [os.path.join(ROOT, "src", "flutter_sim"), os.path.join(ROOT, "src", "flutter_controller"),
                os.path.join(ROOT, "tests")]

CASES = ("raw_records", "info", "info_mcap_ros2", "metrics", "metrics_mcap_ros2")


def _measure(case: str, path: str) -> dict:
    """Run one case in this process; return elapsed seconds, messages and peak RSS."""
    start = time.perf_counter()
    if case == "raw_records":
        from mcap.records import Message
        from mcap.stream_reader import StreamReader

        (mcap_name,) = [n for n in os.listdir(path) if n.endswith(".mcap")]
        with open(os.path.join(path, mcap_name), "rb") as handle:
            messages = sum(1 for record in StreamReader(handle).records if isinstance(record, Message))
    elif case.startswith("info"):
        from flutter_sim.bag.info import bag_info

        messages = bag_info(path, fast=not case.endswith("mcap_ros2"))["message_count"]
    else:
        from flutter_sim.bag.loop import read_loop
        from flutter_sim.bag.metrics import series_metrics

        series_metrics(read_loop(path, fast=not case.endswith("mcap_ros2")))
        messages = None
    elapsed = time.perf_counter() - start
    return {"case": case, "seconds": elapsed, "messages": messages, "peak_rss_mib": _peak_rss_mib()}


def _peak_rss_mib() -> float:
    """This process's peak resident set (VmHWM, reset at exec; ru_maxrss would carry the
    forking parent's size over)."""
    with open("/proc/self/status") as status:
        for line in status:
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 1024
    raise RuntimeError("no VmHWM in /proc/self/status (Linux only)")


def _write_bag(path: str, steps: int) -> int:
    from tqdm import tqdm

    from test_bag_writers import decaying_history, write_rosbag2_like

    history = decaying_history(n_steps=steps, dt_s=1e-3, decay_per_s=2.0)
    # ~1 MiB chunks like rosbag2's default.
    write_rosbag2_like(path, history, chunk_size=1024 * 1024,
                       wrap_records=lambda records: tqdm(records, total=4 * steps, desc="writing bag",
                                                         unit="msg", file=sys.stderr))
    return 4 * steps


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=250_000, help="loop steps (4 messages each)")
    parser.add_argument("--keep", help="write the bag here instead of a temporary directory")
    parser.add_argument("--measure", choices=CASES, help=argparse.SUPPRESS)
    parser.add_argument("--bag", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.measure:
        print(json.dumps(_measure(args.measure, args.bag)))
        return 0
    with tempfile.TemporaryDirectory() as scratch:
        path = args.keep or os.path.join(scratch, "bench_bag")
        written = _write_bag(path, args.steps)
        size = sum(os.path.getsize(os.path.join(path, name)) for name in os.listdir(path))
        print(f"bag: {written} messages, {size / 2**20:.1f} MiB on disk")
        results = {}
        for case in CASES:
            child = subprocess.run([sys.executable, __file__, "--measure", case, "--bag", path],
                                   check=True, capture_output=True, text=True)
            results[case] = json.loads(child.stdout.strip().splitlines()[-1])
        base = results["raw_records"]
        base_rate = written / base["seconds"]
        print(f"{'case':<20}{'msgs/s':>12}{'vs raw':>9}{'seconds':>10}{'peak RSS MiB':>14}{'excess MiB':>12}")
        for case in CASES:
            result = results[case]
            rate = written / result["seconds"]
            print(f"{case:<20}{rate:>12.0f}{rate / base_rate:>9.2f}{result['seconds']:>10.2f}"
                  f"{result['peak_rss_mib']:>14.1f}{result['peak_rss_mib'] - base['peak_rss_mib']:>12.1f}")
        counted = {case: results[case]["messages"] for case in CASES if results[case]["messages"] is not None}
        if any(count != written for count in counted.values()):
            print(f"message counts differ from the {written} written: {counted}")
            return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
