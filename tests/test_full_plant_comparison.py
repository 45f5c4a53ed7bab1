"""The verdict rules of ``scripts/full_plant_comparison.py euler`` on synthetic pitch histories."""
import importlib.util
import math
import os

import numpy as np
import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


@pytest.fixture(scope="module")
def comparison():
    spec = importlib.util.spec_from_file_location("full_plant_comparison",
                                                  os.path.join(ROOT, "scripts", "full_plant_comparison.py"))
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _verdict(comparison, time_s, alpha_rad):
    state = np.zeros((time_s.size, 6))
    state[:, 1] = alpha_rad
    window = comparison._envelope_window(time_s[-1] + time_s[1])
    metrics = comparison._case_metrics(time_s, state, np.zeros(time_s.size), 0.0, 0.0, window)
    return comparison._classify(metrics, "ok"), metrics


def test_a_steady_modulated_limit_cycle_reads_as_settled_in_a_long_run(comparison):
    """An amplitude swinging 18-30 deg every 0.3 s (as the G0 run at 1.5 v*_f): the long run's
    0.5 s windows see a steady cycle, where 0.12 s windows would see the swing as a rate."""
    time_s = 1e-3 * np.arange(3000)
    alpha = np.radians(24.0 + 6.0 * np.sin(2 * math.pi * time_s / 0.3)) * np.sin(60.0 * time_s)
    verdict, metrics = _verdict(comparison, time_s, alpha)
    assert metrics["window_s"] == comparison.LONG_ENVELOPE_WINDOW_S
    assert verdict.startswith("bounded") and "(settled)" in verdict
    assert metrics["final_envelope_deg"] == pytest.approx(30.0, abs=1.0)
    assert metrics["late_envelope_min_deg"] < 24.0
    short = comparison._case_metrics(time_s, np.column_stack([np.zeros_like(alpha), alpha, np.zeros((alpha.size, 4))]),
                                     np.zeros(time_s.size), 0.0, 0.0, comparison.ENVELOPE_WINDOW_S)
    assert abs(short["late_rate_per_s"]) > comparison.SETTLED_RATE_PER_S


def test_growth_and_decay_are_told_in_short_and_long_runs(comparison):
    for duration_s in (0.5, 3.0):
        time_s = 1e-3 * np.arange(int(round(duration_s / 1e-3)))
        assert _verdict(comparison, time_s, 1e-2 * np.exp(2.0 * time_s) * np.sin(60 * time_s))[0] == "grows"
        assert _verdict(comparison, time_s, 1e-2 * np.exp(-8.0 * time_s) * np.sin(60 * time_s))[0] == "decays"


def test_the_speed_range_runs_up_to_the_first_failure(comparison):
    assert comparison._speed_range({1.1: "decays", 1.3: "decays", 1.4: "bounded, 0.49 deg"}) == "1.1-1.3; fails from 1.4"
    assert comparison._speed_range({1.1: "decays", 1.5: "decays"}) == "1.1-1.5 (all run)"
    assert comparison._speed_range({1.2: "decays"}) == "1.2 (all run)"
    assert comparison._speed_range({1.3: "grows", 1.1: "decays", 1.5: "decays"}) == "1.1; fails from 1.3"
    assert comparison._speed_range({1.3: "stopped at 0.2 s"}) == "none (fails at 1.3)"


def test_the_committed_study_keeps_the_cases_a_generation_does_not_run(comparison, tmp_path, monkeypatch):
    monkeypatch.setattr(comparison, "LARGE_CSV", str(tmp_path / "large.csv"))
    monkeypatch.setattr(comparison, "LARGE_HISTORIES", str(tmp_path / "pitch.npz"))

    def record(flap, ratio, key_tag):
        return {"key": f"large_G1_M0.8_{flap}_{ratio:g}_lqg_full_0.5s{key_tag}", "flap": flap, "speed_ratio": ratio,
                "controller": "lqg", "plant": "full", "grid": "G1", "duration_s": 0.5, "verdict": "decays",
                "final_envelope_deg": 0.04, "late_rate_per_s": float("nan")}

    old = [record("plain", 1.1, "_mg4"), record("morph4", 1.3, "_mg4")]
    time_s = 1e-3 * np.arange(500)
    comparison._write_ledger(old, {old[0]["key"]: (time_s, 0.01 * np.sin(60 * time_s))})
    # this generation recomputes morph4 at 1.3 under another solver tag: only plain is kept
    kept, histories = comparison._kept_records([record("morph4", 1.3, "_s1234abcd")])
    assert [r["key"] for r in kept] == [old[0]["key"]]
    assert kept[0]["speed_ratio"] == 1.1 and kept[0]["final_envelope_deg"] == 0.04
    assert math.isnan(kept[0]["late_rate_per_s"])
    np.testing.assert_allclose(histories[old[0]["key"]][1], 0.01 * np.sin(60 * time_s), atol=1e-8)
    (tmp_path / "large.csv").write_text("key,flap,speed_ratio\nx,plain,fast\n")
    with pytest.raises(comparison.InputError, match="not a large-amplitude case table"):
        comparison._kept_records([])
