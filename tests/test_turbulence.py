"""Gust records: the Dryden spectrum and RMS of the generated turbulence (Welch PSD of a long
record against the analytic spectrum), the von Karman filter against the exact spectrum,
seeding, and the 1-cosine gust."""
import numpy as np
import pytest
import scipy.linalg
import scipy.signal

from flutter_sim import turbulence
from flutter_sim.errors import InputError

# A short scale length keeps the record short for many correlation times (T = L/U = 0.1 s).
SIGMA, SCALE, SPEED, DT = 0.772, 25.0, 250.0, 1e-3


@pytest.fixture(scope="module")
def dryden_record():
    return turbulence.GustGenerator("dryden", SIGMA, SCALE, SPEED, DT, seed=4).sample(200_000)


def band_ratios(record, psd, bands):
    """Welch PSD over each band of omega [rad/s] / the analytic one-sided PSD, averaged over the band."""
    f, p = scipy.signal.welch(record, fs=1.0 / DT, nperseg=2**13)
    omega, one_sided = 2 * np.pi * f, p / (2 * np.pi)  # per Hz -> per rad/s
    ratios = []
    for low, high in bands:
        inside = (omega >= low) & (omega < high)
        ratios.append(np.mean(one_sided[inside] / psd(omega[inside], SIGMA, SCALE, SPEED)))
    return np.array(ratios)


def test_dryden_record_has_the_dryden_spectrum(dryden_record):
    # From the corner U/L = 10 rad/s over the section's modes (omega_h 50, omega_alpha 100,
    # omega_beta 300 rad/s); higher up the 1 kHz record is aliased (+3 % at 1000 rad/s).
    bands = [(10, 30), (30, 80), (80, 200), (200, 400)]
    ratios = band_ratios(dryden_record, turbulence.dryden_psd, bands)
    assert np.all(np.abs(ratios - 1) < 0.05), ratios


def test_dryden_record_has_the_requested_rms(dryden_record):
    assert np.sqrt(np.mean(dryden_record**2)) == pytest.approx(SIGMA, rel=0.03)
    # and exactly in the filter's stationary variance
    A, B, C = turbulence.shaping_filter("dryden", SIGMA, SCALE, SPEED)
    P = scipy.linalg.solve_continuous_lyapunov(A, -B @ B.T)
    assert (C @ P @ C.T)[0, 0] == pytest.approx(SIGMA**2, rel=1e-10)


def test_spectra_integrate_to_the_variance():
    omega = np.logspace(-4, 6, 200_001) * SPEED / SCALE
    for psd in (turbulence.dryden_psd, turbulence.von_karman_psd):
        assert np.trapezoid(psd(omega, SIGMA, SCALE, SPEED), omega) == pytest.approx(SIGMA**2, rel=2e-3)


def test_von_karman_filter_against_the_exact_spectrum():
    """The third-order rational filter follows the irrational spectrum within 10 % for
    L omega / U <= 5; above it rolls off as omega^-2 instead of omega^-5/3 (measured ratio
    0.47 at L omega / U = 250), which the README states."""
    A, B, C = turbulence.shaping_filter("von_karman", SIGMA, SCALE, SPEED)
    x = np.logspace(-2, np.log10(5.0), 50)
    omega = x * SPEED / SCALE
    response = np.array([(C @ np.linalg.solve(1j * w * np.eye(len(A)) - A, B))[0, 0] for w in omega])
    ratio = np.abs(response) ** 2 / np.pi / turbulence.von_karman_psd(omega, SIGMA, SCALE, SPEED)
    assert np.all(np.abs(ratio - 1) < 0.10), ratio


def test_one_seed_one_record_and_reset():
    first = turbulence.GustGenerator("dryden", SIGMA, SCALE, SPEED, DT, seed=[3, 1])
    record = first.sample(500)
    np.testing.assert_array_equal(record, turbulence.GustGenerator("dryden", SIGMA, SCALE, SPEED, DT, seed=[3, 1]).sample(500))
    first.reset()
    np.testing.assert_array_equal(record, first.sample(500))
    assert not np.array_equal(record, turbulence.GustGenerator("dryden", SIGMA, SCALE, SPEED, DT, seed=[4, 1]).sample(500))


def test_one_minus_cosine_gust():
    t = np.linspace(-0.1, 1.0, 1101)
    w = turbulence.one_minus_cosine(t, 5.0, gradient=30.0, speed=250.0, start_s=0.1)
    assert w.max() == pytest.approx(5.0, rel=1e-6)
    assert t[np.argmax(w)] == pytest.approx(0.1 + 30.0 / 250.0, abs=1e-3)
    assert np.all(w[(t < 0.1) | (t > 0.1 + 60.0 / 250.0)] == 0.0)


def test_bad_turbulence_input():
    with pytest.raises(InputError, match="kind"):
        turbulence.shaping_filter("kolmogorov", SIGMA, SCALE, SPEED)
    with pytest.raises(InputError, match="scale"):
        turbulence.shaping_filter("dryden", SIGMA, 0.0, SPEED)


@pytest.mark.parametrize("numerator, denominator", [
    ((0.7, 1.3), (0.04, 0.4, 1.0)),                    # the Dryden form
    ((2.0, 0.5, -0.1), (3.0, 1.0, 0.2, 0.01)),         # non-monic, third order
    ((5.0,), (1.0, 0.0, 2.0)),                         # numerator shorter than the order
])
def test_controllable_canonical_form_is_scipys_tf2ss_bit_for_bit(numerator, denominator):
    A, B, C = turbulence.controllable_canonical_form(numerator, denominator)
    A_ref, B_ref, C_ref, D_ref = scipy.signal.tf2ss(numerator, denominator)
    assert np.array_equal(A, A_ref) and np.array_equal(B, B_ref) and np.array_equal(C, C_ref)
    assert np.all(D_ref == 0.0)


def test_controllable_canonical_form_refuses_a_proper_transfer_function():
    with pytest.raises(ValueError, match="not strictly proper"):
        turbulence.controllable_canonical_form((1.0, 2.0), (1.0, 3.0))
