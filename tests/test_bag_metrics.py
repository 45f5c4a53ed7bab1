"""bag metrics against closed-form values of the signals the test bags hold."""
import json

import numpy as np
import pytest
from scipy.optimize import brentq

from flutter_controller.cli.main import main
from flutter_sim.bag.metrics import bag_metrics
from test_bag_writers import decaying_history, write_mcap_ros2, write_rosbag2_like

DT_S = 1e-3
OMEGA = 60.0  # rad/s
AMPLITUDE = 0.02  # rad


def _peak(sigma):
    """max over t >= 0 of A e^{-sigma t} sin(omega t) for a decaying signal (first maximum)."""
    t_star = np.arctan(OMEGA / sigma) / OMEGA
    return AMPLITUDE * np.exp(-sigma * t_star) * np.sin(OMEGA * t_star)


def _last_band_exit(sigma, level, t_end):
    """Latest t with |A e^{-sigma t} sin(omega t)| = level (root of the continuous signal)."""
    f = lambda t: abs(AMPLITUDE * np.exp(-sigma * t) * np.sin(OMEGA * t)) - level
    # The envelope crosses the level at t_env; the last root lies within half a period before it.
    t_env = np.log(AMPLITUDE / level) / sigma
    grid = np.linspace(max(t_env - np.pi / OMEGA, 0.0), min(t_env, t_end), 20001)
    values = np.array([f(t) for t in grid])
    k = np.flatnonzero(np.sign(values[:-1]) != np.sign(values[1:]))[-1]
    return brentq(f, grid[k], grid[k + 1])


@pytest.fixture(scope="module")
def decaying(tmp_path_factory):
    history = decaying_history(n_steps=2000, dt_s=DT_S, omega_rad_s=OMEGA, decay_per_s=8.0,
                               amplitude_rad=AMPLITUDE, drop_steps=(10, 11, 700), unanswered_steps=(20, 900),
                               events=[(20, "missed_step", "step=20"), (40, "missed_step", "late command")])
    root = tmp_path_factory.mktemp("metrics")
    write_rosbag2_like(str(root / "closed"), history)
    return history, str(root / "closed"), write_mcap_ros2(str(root / "closed.mcap"), history)


@pytest.fixture(scope="module")
def diverging(tmp_path_factory):
    # Peak 5.2 deg at the end: inside the linear range (|alpha| <= 10 deg) throughout.
    history = decaying_history(n_steps=1500, dt_s=DT_S, omega_rad_s=OMEGA, decay_per_s=-3.0,
                               amplitude_rad=AMPLITUDE / 20, with_state=False)
    path = str(tmp_path_factory.mktemp("diverging") / "open")
    write_rosbag2_like(path, history)
    return history, path


def test_run_leaving_the_linear_range_is_measured_up_to_there(tmp_path, capsys):
    # |alpha| = A e^{3 t} |sin(omega t)| passes 10 deg within the period after its envelope does.
    history = decaying_history(n_steps=1500, dt_s=DT_S, omega_rad_s=OMEGA, decay_per_s=-3.0,
                               amplitude_rad=AMPLITUDE, with_state=False)
    write_rosbag2_like(str(tmp_path / "open"), history)
    metrics = bag_metrics(str(tmp_path / "open"))
    t_envelope = np.log(np.radians(10.0) / AMPLITUDE) / 3.0
    period = 2 * np.pi / OMEGA
    assert t_envelope <= metrics["linear_range_end_s"] <= t_envelope + period
    # The numbers are those of the part inside: the peak is just under 10 deg, not the record's 103.
    assert 10.0 * np.exp(-3.0 * period) < metrics["peak_pitch_deg"] <= 10.0
    assert np.degrees(np.abs(history.pitch).max()) > 100.0
    assert metrics["growth_rate_per_s"] == pytest.approx(3.0, rel=2e-2) and metrics["diverging"] is True
    assert main(["bag", "metrics", str(tmp_path / "open")]) == 0
    assert f"{metrics['linear_range_end_s']:.4f}" in next(
        line for line in capsys.readouterr().out.splitlines() if line.startswith("left |alpha| <= 10 deg"))


@pytest.mark.parametrize("writer", [1, 2])
@pytest.mark.parametrize("fast", [True, False])
def test_decaying_run(decaying, writer, fast):
    history, *paths = decaying
    metrics = bag_metrics(paths[writer - 1], fast=fast)
    peak = _peak(8.0)
    assert metrics["source"] == "/flutter/state"
    assert metrics["peak_pitch_deg"] == pytest.approx(np.degrees(peak), rel=1e-3)
    assert metrics["max_flap_deg"] == pytest.approx(np.degrees(0.3 * peak), rel=1e-3)
    assert metrics["max_flap_command_deg"] == pytest.approx(np.degrees(2.0 * peak), rel=1e-3)
    assert metrics["peak_plunge"] == pytest.approx(0.5 * peak, rel=1e-3)
    # 5 % settling: first sample after the last exit of the continuous signal from the band.
    t_exit = _last_band_exit(8.0, 0.05 * peak, 2.0)
    assert t_exit <= metrics["settling_time_s"] <= t_exit + 1.5 * DT_S
    assert metrics["growth_rate_per_s"] == pytest.approx(-8.0, rel=1e-2)
    assert metrics["diverging"] is False
    assert metrics["missed_steps"] == {"measurement_gaps": 3, "unanswered": 2, "events": 2, "total": 6}
    assert metrics["commands"] == history.command_steps.size
    latency_us = np.sort(history.latency_ns) * 1e-3  # every command answers a recorded measurement
    assert metrics["command_delay_p50_us"] == pytest.approx(np.median(latency_us))
    assert metrics["command_delay_p99_us"] == pytest.approx(np.percentile(latency_us, 99))
    assert metrics["scenario"] == history.scenario


def test_diverging_run_from_measurements(diverging):
    history, path = diverging
    metrics = bag_metrics(path)
    assert metrics["source"] == "/flutter/measurement"
    assert metrics["settling_time_s"] is None
    assert metrics["diverging"] is True
    assert metrics["growth_rate_per_s"] == pytest.approx(3.0, rel=1e-2)
    t = history.steps * DT_S
    assert metrics["peak_pitch_deg"] == pytest.approx(np.degrees(np.max(np.abs(history.pitch))))
    # Largest |alpha| of the continuous signal: within the last period before the end.
    fine = np.linspace(t[-1] - 2 * np.pi / OMEGA, t[-1], 100001)
    continuous_peak = np.max(np.abs(AMPLITUDE / 20 * np.exp(3.0 * fine) * np.sin(OMEGA * fine)))
    assert metrics["peak_pitch_deg"] == pytest.approx(np.degrees(continuous_peak), rel=1e-3)
    assert metrics["missed_steps"]["total"] == 0


def test_cli_metrics_json(diverging, capsys):
    _, path = diverging
    assert main(["bag", "metrics", "--json", path]) == 0
    parsed = json.loads(capsys.readouterr().out)
    assert parsed["diverging"] is True and parsed["samples"] == 1500


@pytest.fixture(scope="module")
def unanswered(tmp_path_factory):
    """A run whose controller never answered: the command channel is declared, no message on it."""
    history = decaying_history(n_steps=400, dt_s=DT_S, omega_rad_s=OMEGA, decay_per_s=-3.0,
                               amplitude_rad=AMPLITUDE, unanswered_steps=range(400))
    assert history.command_steps.size == 0
    root = tmp_path_factory.mktemp("no_commands")
    write_rosbag2_like(str(root / "silent"), history)
    write_rosbag2_like(str(root / "answered"), decaying_history(n_steps=400, dt_s=DT_S, amplitude_rad=AMPLITUDE))
    return history, str(root / "silent"), str(root / "answered")


def test_bag_without_flap_commands_says_so_and_reports_the_rest(unanswered, tmp_path, capsys):
    history, path, answered = unanswered
    metrics = bag_metrics(path)
    assert metrics["commands"] == 0 and metrics["max_flap_command_deg"] == 0.0
    assert metrics["missed_steps"]["unanswered"] == 400  # every measurement went unanswered
    assert metrics["peak_pitch_deg"] == pytest.approx(np.degrees(np.max(np.abs(history.pitch))))
    assert metrics["command_delay_p50_us"] is None
    assert "no /flutter/flap_command messages" in metrics["warning"]
    for argv in (["metrics", path], ["plot", path, "-o", str(tmp_path / "silent.png")],
                 ["compare", path, answered]):
        assert main(["bag", *argv]) == 0
        captured = capsys.readouterr()
        assert "no /flutter/flap_command messages" in captured.err and "Traceback" not in captured.err
    assert (tmp_path / "silent.png").stat().st_size > 0
