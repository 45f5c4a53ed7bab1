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


def test_a_kernel_trace_names_what_delayed_each_missed_step():
    bench = _bench()

    def switch(cpu, at, prev, prev_prio, nxt, next_pid, next_prio):
        return (f"  {prev}-1  [00{cpu}] d..2. {at}: sched_switch: prev_comm={prev} prev_pid=1 prev_prio={prev_prio} "
                f"prev_state=S ==> next_comm={nxt} next_pid={next_pid} next_prio={next_prio}")

    def waking(at, comm, pid, prio, cpu):
        return f"  python-7  [000] d..2. {at}: sched_waking: comm={comm} pid={pid} prio={prio} target_cpu=00{cpu}"

    lines = [
        # step 0 (0-1 ms): the loop's tick interrupt 0.3 ms late
        "  <idle>-0  [000] d.h1. 10.000300: local_timer_entry: vector=236",
        # step 1: a loop thread (kernel prio 19) woken onto CPU 1 while kdamond runs there, on it 0.4 ms later
        switch(1, "10.000900", "swapper/1", 120, "kdamond.0", 350, 120),
        waking("10.001100", "dds.shm.1", 8, 19, 1),
        switch(1, "10.001500", "kdamond.0", 120, "dds.shm.1", 8, 19),
        # step 2: a loop thread woken onto an idle CPU that runs it only after the deadline
        switch(1, "10.001600", "dds.shm.1", 19, "swapper/1", 0, 120),
        waking("10.002100", "python", 9, 29, 1),
        switch(1, "10.003300", "swapper/1", 120, "python", 9, 29),
        # step 5: a thread of the recorder (prio 120, not the loop's) waits long: not a cause
        switch(1, "10.005000", "python", 29, "python", 4, 19),
        waking("10.005100", "python", 5, 120, 1),
        switch(1, "10.005900", "python", 19, "python", 5, 120),
        # step 6: behind the plant's own thread (prio 19); step 7: behind the recorder in a system call
        switch(1, "10.006000", "python", 120, "python", 4, 19),
        waking("10.006100", "python", 9, 29, 1),
        switch(1, "10.006600", "python", 19, "python", 9, 29),
        switch(1, "10.007000", "python", 29, "python", 3, 120),
        waking("10.007100", "python", 9, 29, 1),
        switch(1, "10.007300", "python", 120, "python", 9, 29),
        # step 8: woken while the plant's thread ran, which then slept; the idle CPU ran it 0.65 ms later
        switch(1, "10.008000", "python", 120, "python", 4, 19),
        waking("10.008100", "python", 9, 29, 1),
        switch(1, "10.008150", "python", 19, "swapper/1", 0, 120),
        switch(1, "10.008800", "swapper/1", 120, "python", 9, 29),
        "not a trace line",
    ]
    events = bench.parse_trace(lines)
    assert len(events) == len(lines) - 1 and events[0] == ("irq", 10_000_300_000, 0)
    assert events[1] == ("switch", 10_000_900_000, 1, "swapper/1", 350, "kdamond.0", 120)
    started, ms = 10_000_000_000, 1_000_000
    causes = bench.attribute_by_trace(events, started, ms, [0, 1, 2, 3, 5, 6, 7, 8], loop_prios={19, 29})
    assert causes == {0: ("timer_interrupt_late", 300), 1: ("kernel:kdamond", 400),
                      2: ("idle_cpu_slow_to_wake", 900), 3: ("after_a_missed_step", 0), 5: ("unexplained", 0),
                      6: ("our_threads", 500), 7: ("kernel:python", 200), 8: ("idle_cpu_slow_to_wake", 700)}
