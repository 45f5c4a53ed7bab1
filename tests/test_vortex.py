"""Unsteady vortex solver against independent references.

References: Theodorsen's harmonic loads with NACA 496 flap terms (flutter_sim.aero.theodorsen,
itself checked against published C(k) and thin-airfoil theory), Wagner's function from
R.T. Jones' fit and from the Fourier integral of C(k), steady thin-airfoil theory by
Glauert's series computed here for every flap shape, and the Prandtl-Glauert law.
"""
import numpy as np
import pytest
from scipy.integrate import quad

from flutter_sim.aero.source import Motion, TrainingSource
from flutter_sim.aero.theodorsen import harmonic_loads, naca496_T, theodorsen_function
from flutter_sim.aero.vortex import MAX_MACH, VortexLatticeSolver
from flutter_sim.errors import InputError
from flutter_sim.flaps import mode_shape, mode_slope

A, C = -0.4, 0.6  # Karpel's section: elastic axis and hinge [semichords aft of mid-chord]
K_CHECK = np.array([0.05, 0.1, 0.2, 0.5, 1.0])


@pytest.fixture(scope="session")
def solvers():
    """Default solvers of Karpel's section for every flap order."""
    return {order: VortexLatticeSolver(A, C, order) for order in (1, 2, 3, 4)}


@pytest.fixture(scope="session")
def plain(solvers):
    return solvers[1]


@pytest.fixture(scope="session")
def plain_response(plain):
    return plain.frequency_response(K_CHECK)


def magnitude_phase_error(value, reference):
    """Relative magnitude error and phase error [deg] of value against reference."""
    ratio = value / reference
    return np.abs(ratio) - 1.0, np.degrees(np.angle(ratio))


def harmonic_motion(ds, k, dof, s_end, ramp=30.0):
    """xi_dof = w(s) sin(k s), w a smooth 0 -> 1 ramp over `ramp`; exact rates."""
    s = ds * np.arange(int(round(s_end / ds)) + 1)
    w = np.where(s < ramp, 0.5 * (1 - np.cos(np.pi * s / ramp)), 1.0)
    dw = np.where(s < ramp, 0.5 * np.pi / ramp * np.sin(np.pi * s / ramp), 0.0)
    displacement, rate = np.zeros((s.size, 3)), np.zeros((s.size, 3))
    displacement[:, dof] = w * np.sin(k * s)
    rate[:, dof] = dw * np.sin(k * s) + w * k * np.cos(k * s)
    return Motion(ds, displacement, rate)


def fitted_harmonic(motion, loads, k, s_from):
    """Complex amplitude H of loads = Im(H e^{iks}) fitted over s >= s_from, shape (3,)."""
    window = motion.s >= s_from
    basis = np.column_stack([np.sin(k * motion.s[window]), np.cos(k * motion.s[window])])
    coef = np.linalg.lstsq(basis, loads[window], rcond=None)[0]
    return coef[0] + 1j * coef[1]


def glauert_steady(order, a, c, n_terms=100, n_quad=400):
    """Steady [C_l, C_m(a), C_beta] per unit beta of flap order n from Glauert's series.

    Camber y (up) = -phi_n(x) beta, x = -cos(theta); gamma/U = 2 [A0 (1 + cos)/sin +
    sum An sin(n theta)]; loads integrate (gamma/U) against 1, (a - x)/2, -phi_n/2.
    """
    theta_h = np.arccos(-c)
    nodes, weights = np.polynomial.legendre.leggauss(n_quad)

    def segment(lo, hi):
        return 0.5 * (hi - lo) * nodes + 0.5 * (hi + lo), 0.5 * (hi - lo) * weights

    theta = np.concatenate([segment(0.0, theta_h)[0], segment(theta_h, np.pi)[0]])
    w = np.concatenate([segment(0.0, theta_h)[1], segment(theta_h, np.pi)[1]])
    x = -np.cos(theta)
    slope = -mode_slope(x, c, order)
    n = np.arange(1, n_terms + 1)
    A0 = -np.sum(w * slope) / np.pi
    An = 2.0 / np.pi * (np.cos(np.outer(n, theta)) * slope) @ w
    density = 2.0 * (A0 * (1 + np.cos(theta)) + (An @ np.sin(np.outer(n, theta))) * np.sin(theta))
    return np.array([np.sum(w * density), 0.5 * np.sum(w * density * (a - x)),
                     -0.5 * np.sum(w * density * mode_shape(x, c, order))])


def thin_airfoil_flap_lift(order, k, c, n_quad=400):
    """C_l per unit beta of flap mode phi_n in harmonic motion, from thin-airfoil theory for an
    arbitrary camber motion: with the surface downwash w/U = (i k phi_n + phi_n') beta,
    C_l = 2 i k int w sqrt(1 - x^2) dx + 2 C(k) int w sqrt((1 + x)/(1 - x)) dx
    (apparent mass and circulatory parts; for phi = h, alpha or the plain flap this is
    Theodorsen's lift). x = -cos(theta) turns both weights into smooth ones.
    """
    theta_h = np.arccos(-c)
    nodes, weights = np.polynomial.legendre.leggauss(n_quad)
    theta = 0.5 * (np.pi - theta_h) * nodes + 0.5 * (np.pi + theta_h)
    w = 0.5 * (np.pi - theta_h) * weights
    x = -np.cos(theta)
    downwash = 1j * k * mode_shape(x, c, order) + mode_slope(x, c, order)
    apparent = np.sum(w * downwash * np.sin(theta) ** 2)
    circulatory = np.sum(w * downwash * (1 - np.cos(theta)))
    return 2j * k * apparent + 2 * theodorsen_function(k) * circulatory


def wagner_exact(s):
    """Wagner's function from C(k): phi(s) = 1/2 + (2/pi) int_0^inf (Re C(k) - 1/2) sin(k s)/k dk."""
    def integrand(k):
        return (theodorsen_function(k).real - 0.5) / k if k > 1e-12 else 0.5
    value, _ = quad(integrand, 0.0, np.inf, weight="sin", wvar=s, limlst=200)
    return 0.5 + 2.0 / np.pi * value


def test_is_a_training_source(plain):
    assert isinstance(plain, TrainingSource)
    settings = plain.settings()
    assert settings["ds"] == plain.ds and settings["flap_order"] == 1 and settings["mach"] == 0.0


@pytest.mark.parametrize("dof", [0, 1], ids=["plunge", "pitch"])
def test_pitch_plunge_frequency_response_vs_theodorsen(plain_response, dof):
    reference = harmonic_loads(K_CHECK, A, C)
    for load in (0, 1):  # C_l and C_m
        mag, phase = magnitude_phase_error(plain_response[:, load, dof], reference[:, load, dof])
        assert np.max(np.abs(mag)) < 0.01
        assert np.max(np.abs(phase)) < 1.0


def test_plain_flap_loads_vs_naca496(plain_response):
    reference = harmonic_loads(K_CHECK, A, C)
    mag, phase = magnitude_phase_error(plain_response[:, :, 2], reference[:, :, 2])
    assert np.max(np.abs(mag)) < 0.02
    assert np.max(np.abs(phase)) < 1.0
    # The hinge moment due to pitch and plunge, which the flutter equations also use.
    mag, phase = magnitude_phase_error(plain_response[:, 2, :2], reference[:, 2, :2])
    assert np.max(np.abs(mag)) < 0.02
    assert np.max(np.abs(phase)) < 1.0


@pytest.mark.parametrize("a,c", [(-0.5, 0.9), (0.2, 0.37)])
def test_other_geometries_vs_theodorsen(a, c):
    """A 5 %-chord flap (the lattice is refined to keep panels uniform) and a hinge off the grid."""
    response, reference = VortexLatticeSolver(a, c, 1).frequency_response(K_CHECK), harmonic_loads(K_CHECK, a, c)
    mag, phase = magnitude_phase_error(response, reference)
    assert np.max(np.abs(mag[:, :2, :2])) < 0.01 and np.max(np.abs(phase[:, :2, :2])) < 1.0
    assert np.max(np.abs(mag[:, :, 2])) < 0.02 and np.max(np.abs(mag[:, 2, :])) < 0.02
    assert np.max(np.abs(phase[:, :, 2])) < 1.0 and np.max(np.abs(phase[:, 2, :])) < 1.0


@pytest.mark.parametrize("k,dof", [(0.1, 1), (0.5, 0), (1.0, 1), (0.5, 2)])
def test_time_history_harmonic_vs_theodorsen(plain, k, dof):
    """Drive the solver with a sampled time history and extract the harmonic response."""
    motion = harmonic_motion(plain.ds, k, dof, s_end=250.0)
    loads = plain.simulate(motion)
    response = fitted_harmonic(motion, loads, k, s_from=150.0)
    reference = harmonic_loads(k, A, C)[:, dof]
    mag, phase = magnitude_phase_error(response, reference)
    tolerance = 0.02 if dof == 2 else 0.01
    assert np.max(np.abs(mag[:2])) < tolerance and np.max(np.abs(phase[:2])) < 1.0
    assert abs(mag[2]) < 0.02 and abs(phase[2]) < 1.0


def test_steady_flap_effectiveness_is_2_T10(plain):
    steady = plain.frequency_response(0.0).real
    assert steady[0, 2] == pytest.approx(2 * naca496_T(C, A)["T10"], rel=2e-3)
    assert steady[0, 1] == pytest.approx(2 * np.pi, rel=1e-6)  # flat-plate lift slope


@pytest.mark.parametrize("order", [1, 2, 3, 4])
def test_steady_flap_loads_vs_thin_airfoil_theory(solvers, order):
    steady = solvers[order].frequency_response(0.0).real[:, 2]
    reference = glauert_steady(order, A, C)
    np.testing.assert_allclose(steady, reference, rtol=5e-3)


@pytest.mark.parametrize("order", [1, 2, 3, 4])
def test_flap_lift_vs_thin_airfoil_theory_unsteady(solvers, order):
    solver = solvers[order]
    k = np.array([0.1, 0.5, 1.0])
    reference = np.array([thin_airfoil_flap_lift(order, kk, C) for kk in k])
    mag, phase = magnitude_phase_error(solver.frequency_response(k)[:, 0, 2], reference)
    assert np.max(np.abs(mag)) < 0.01 and np.max(np.abs(phase)) < 1.0


def test_general_lift_reference_is_theodorsen_for_plain_flap():
    """The reference of the test above reproduces NACA 496 for the plain flap."""
    for k in (0.0, 0.3, 1.0):
        assert thin_airfoil_flap_lift(1, k, C) == pytest.approx(harmonic_loads(k, A, C)[0, 2], rel=1e-10)


@pytest.fixture(scope="session")
def wagner_response(plain):
    """Lift after an impulsive start at unit alpha (alpha = 1 from s = 0, zero rate)."""
    n = int(round(40.0 / plain.ds)) + 1
    displacement = np.zeros((n, 3))
    displacement[:, 1] = 1.0
    motion = Motion(plain.ds, displacement, np.zeros((n, 3)))
    return motion.s, plain.simulate(motion)[:, 0] / (2 * np.pi)


def test_wagner_vs_jones(wagner_response):
    s, ratio = wagner_response
    jones = 1 - 0.165 * np.exp(-0.0455 * s) - 0.335 * np.exp(-0.3 * s)
    after = s >= 1.0
    assert np.max(np.abs(ratio[after] / jones[after] - 1)) < 0.015


def test_wagner_vs_fourier_integral_of_theodorsen(wagner_response):
    s, ratio = wagner_response
    for s_check in (0.5, 1.0, 2.0, 5.0, 10.0, 20.0, 40.0):
        index = int(round(s_check / (s[1] - s[0])))
        assert ratio[index] == pytest.approx(wagner_exact(s_check), rel=3e-3)


def test_time_history_matches_own_frequency_response():
    """Sampled simulation and the lattice's harmonic response agree (Hermite sub-steps)."""
    solver = VortexLatticeSolver(A, C, 3, n_panels=20, ds=0.2)
    k = 0.4
    motion = harmonic_motion(solver.ds, k, 2, s_end=300.0)
    response = fitted_harmonic(motion, solver.simulate(motion), k, s_from=200.0)
    np.testing.assert_allclose(response, solver.frequency_response(k)[:, 2], rtol=5e-3)


def test_convergence_with_panels_and_time_step():
    """Without extrapolation the error vs Theodorsen halves as N doubles (dt = panel width);
    Richardson extrapolation of the 10, 20 and 40-panel lattices beats the 40 alone."""
    k = 0.5
    reference = harmonic_loads(k, A, C)
    errors = []
    for n_panels in (10, 20, 40):
        solver = VortexLatticeSolver(A, C, 1, n_panels=n_panels, ds=2.0 / n_panels, levels=1)
        errors.append(np.max(np.abs(solver.frequency_response(k) / reference - 1)))
    assert errors[1] < 0.65 * errors[0] and errors[2] < 0.65 * errors[1]
    extrapolated = VortexLatticeSolver(A, C, 1, n_panels=10, ds=0.2).frequency_response(k)
    assert np.max(np.abs(extrapolated / reference - 1)) < 0.5 * errors[2]


def test_wake_truncation_error_small():
    k = 0.05  # the lowest frequency checked is where the dropped wake matters most
    reference = harmonic_loads(k, A, C)[0, 1]
    errors = [abs(VortexLatticeSolver(A, C, 1, n_panels=20, ds=0.1, wake_length=length)
                  .frequency_response(k)[0, 1] / reference - 1) for length in (30.0, 300.0)]
    # A 30-semichord wake is 3 % off; the default 300 (with its faded tail) 0.07 %.
    assert errors[1] < 0.002 and errors[0] > 10 * errors[1]


def test_prandtl_glauert_lift_slope():
    mach = 0.5
    steady = VortexLatticeSolver(A, C, 2, mach=mach, n_panels=20, ds=0.1).frequency_response(0.0).real
    assert steady[0, 1] == pytest.approx(2 * np.pi / np.sqrt(1 - mach**2), rel=1e-6)


def test_bad_input_raises():
    with pytest.raises(InputError, match="mach"):
        VortexLatticeSolver(A, C, 1, mach=MAX_MACH + 0.05)
    with pytest.raises(InputError, match="mach"):
        VortexLatticeSolver(A, C, 1, mach=-0.1)
    with pytest.raises(InputError, match="multiple"):
        VortexLatticeSolver(A, C, 1, n_panels=40, ds=0.07)
    solver = VortexLatticeSolver(A, C, 1, n_panels=20, ds=0.1)
    with pytest.raises(InputError, match="ds"):
        solver.simulate(Motion(0.05, np.zeros((5, 3)), np.zeros((5, 3))))
    with pytest.raises(InputError, match="shape"):
        Motion(0.1, np.zeros((5, 2)), np.zeros((5, 2)))
    with pytest.raises(InputError, match="non-finite"):
        Motion(0.1, np.full((5, 3), np.nan), np.zeros((5, 3)))
