"""Tests of the pure logic of bench/bench_graph.py (the bench itself measures, it is not run here)."""
import importlib.util
import os

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _bench():
    spec = importlib.util.spec_from_file_location("bench_graph", os.path.join(ROOT, "bench", "bench_graph.py"))
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_a_missed_step_is_the_machines_when_a_sentinel_stall_overlaps_it():
    attribute = _bench().attribute_misses
    ms = 1_000_000
    started = 10_000 * ms
    # Stalls (due, late): one inside step 5, one from step 7 into step 8, one ending exactly
    # where step 20 begins (not overlapping it), one in a step that was not missed.
    stalls = [(started + 5 * ms + 100_000, 300_000), (started + 7 * ms + 900_000, 400_000),
              (started + 19 * ms + 500_000, 500_000), (started + 30 * ms, 600_000)]
    result = attribute([5, 6, 8, 20, 40], started, ms, stalls)
    assert result == {"machine": [5, 8], "ours": [6, 20, 40]}
    assert attribute([], started, ms, stalls) == {"machine": [], "ours": []}
    assert attribute([3], started, ms, []) == {"machine": [], "ours": [3]}


def test_slower_sentinels_see_only_their_own_wakes_of_the_same_run():
    by_rate = _bench().attribute_by_sentinel_rate
    ms = 1_000_000
    started = 10_000 * ms
    # 4 kHz wakes (every 0.25 ms, numbered from the start): a stall seen only by wake 21
    # (step 5), one seen by wake 30 (step 7, a 2 kHz wake), one by wake 40 (step 10, a 1 kHz wake).
    wakes = [(started + number * ms // 4, 300_000, number) for number in (21, 30, 40)]
    result = by_rate([5, 7, 10, 12], started, ms, wakes, 4000)
    assert sorted(result) == [1000, 2000, 4000]
    assert result[4000] == {"machine": [5, 7, 10], "ours": [12]}
    assert result[2000] == {"machine": [7, 10], "ours": [5, 12]}
    assert result[1000] == {"machine": [10], "ours": [5, 7, 12]}
    assert sorted(by_rate([5], started, ms, wakes, 1000)) == [1000]
