"""response_metrics on analytic signals: damped and growing sinusoids, exact peaks."""
import math

import numpy as np
import pytest

from flutter_sim.errors import InputError
from flutter_sim.metrics import growth_rate, response_metrics, settling_time

T = np.linspace(0.0, 2.0, 200001)
SIGMA, OMEGA = 4.0, 2 * math.pi * 8.0


def test_growth_rate_of_exponential_sinusoids():
    assert growth_rate(T, np.exp(-SIGMA * T) * np.sin(OMEGA * T)) == pytest.approx(-SIGMA, rel=1e-4)
    assert growth_rate(T, np.exp(1.5 * T) * np.sin(OMEGA * T + 0.3)) == pytest.approx(1.5, rel=1e-4)
    assert growth_rate(T[:100], np.sin(OMEGA * T[:100])) is None  # fewer than three maxima


def test_settling_time_of_a_damped_sinusoid_is_where_the_envelope_meets_5_percent():
    x = np.exp(-SIGMA * T) * np.sin(OMEGA * T)
    t_peak = math.atan(OMEGA / SIGMA) / OMEGA
    peak = math.exp(-SIGMA * t_peak) * math.sin(OMEGA * t_peak)
    t_envelope = math.log(1.0 / (0.05 * peak)) / SIGMA
    # The last excursion beyond the band is within half a period before the envelope crossing.
    t_s = settling_time(T, x)
    assert t_envelope - math.pi / OMEGA <= t_s <= t_envelope + 1e-5
    assert np.all(np.abs(x[T >= t_s]) <= 0.05 * peak)
    assert settling_time(T, np.exp(0.5 * T) * np.sin(OMEGA * T)) is None
    assert settling_time(T, np.zeros_like(T)) == 0.0


def test_response_metrics_peaks_and_divergence_flag():
    decaying = np.exp(-SIGMA * T) * np.sin(OMEGA * T)
    m = response_metrics(T, 0.5 * decaying, np.radians(2.0) * decaying, np.radians(-3.0) * decaying,
                         np.radians(4.0) * decaying)
    peak = np.abs(decaying).max()
    assert m.max_flap_deg == pytest.approx(3.0 * peak)
    assert m.max_flap_command_deg == pytest.approx(4.0 * peak)
    assert m.peak_pitch_deg == pytest.approx(2.0 * peak)
    assert m.peak_plunge == pytest.approx(0.5 * peak)
    assert m.settling_time_s == pytest.approx(settling_time(T, decaying))
    assert not m.diverging and m.growth_rate_per_s == pytest.approx(-SIGMA, rel=1e-4)

    growing = np.exp(1.0 * T) * np.sin(OMEGA * T)
    g = response_metrics(T, growing, growing, growing, growing)
    assert g.diverging and g.settling_time_s is None
    assert g.growth_rate_per_s == pytest.approx(1.0, rel=1e-3)
    # The latest settling of the three DOF counts: a slower plunge sets it.
    slow = np.exp(-1.0 * T) * np.sin(OMEGA * T)
    s = response_metrics(T, slow, decaying, decaying, decaying)
    assert s.settling_time_s == pytest.approx(settling_time(T, slow))


@pytest.mark.parametrize("args, match", [
    ((np.arange(3.0), np.zeros(3), np.zeros(3), np.zeros(2), np.zeros(3)), "flap has 2"),
    ((np.array([0.0, 1.0, 1.0]),) + (np.zeros(3),) * 4, "increasing"),
    ((np.arange(3.0), np.array([0, np.nan, 0]), np.zeros(3), np.zeros(3), np.zeros(3)), "plunge"),
    ((np.arange(1.0),) + (np.zeros(1),) * 4, "at least 2"),
])
def test_bad_histories_raise_input_error(args, match):
    with pytest.raises(InputError, match=match):
        response_metrics(*args)
