"""Theodorsen / NACA 496 aerodynamics against independent references.

References used: published C(k) values (physics-notes), the steady thin-airfoil solution
computed here from Glauert's Fourier series (no Theodorsen constants), Theodorsen's classical
pitch/plunge formulas written out by hand from C(k), the kinematics of moving the reference
axis, and the symmetry of the fluid's apparent-mass matrix (its kinetic energy).
"""
import numpy as np
import pytest

from flutter_sim.aero.theodorsen import harmonic_loads, naca496_T, theodorsen_function
from flutter_sim.errors import InputError

KARPEL_A, KARPEL_C = -0.4, 0.6


def glauert_steady(alpha, beta, a, c, n_terms=20000):
    """Steady thin-airfoil loads [C_l, C_m(a), C_beta] of a flat plate at alpha with a plain
    flap at beta, from Glauert's series (x = -cos theta, camber slope -beta aft of the hinge).
    """
    theta_h = np.arccos(-c)
    n = np.arange(1, n_terms + 1)
    # Camber line y (up) has slope -beta behind the hinge (beta is trailing edge down).
    A0 = alpha + beta * (np.pi - theta_h) / np.pi
    An = 2.0 * beta * np.sin(n * theta_h) / (np.pi * n)

    def cos_integral(m, lo):
        """Integral of cos(m theta) over [lo, pi] for integer m >= 0 (array)."""
        m = np.asarray(m, dtype=float)
        out = np.where(m == 0, np.pi - lo, 0.0)
        nz = m != 0
        out[nz] = -np.sin(m[nz] * lo) / m[nz]
        return out

    def load_integral(weight_const, weight_cos, lo):
        """Integral over theta in [lo, pi] of (gamma/U) dx * (weight_const + weight_cos cos theta);
        (gamma/U) dx = 2 [A0 (1 + cos theta) + sum An sin(n theta) sin theta] d theta."""
        # A0 part: 2 A0 (1 + cos)(w0 + w1 cos) = 2 A0 [w0 + (w0 + w1) cos + w1 cos^2]
        a0_part = 2.0 * A0 * (weight_const * cos_integral(np.array([0]), lo)[0]
                              + (weight_const + weight_cos) * cos_integral(np.array([1]), lo)[0]
                              + weight_cos * 0.5 * (cos_integral(np.array([0]), lo)[0]
                                                    + cos_integral(np.array([2]), lo)[0]))
        # sin(n t) sin t = [cos((n-1)t) - cos((n+1)t)] / 2; sin(n t) sin t cos t = sin(n t) sin(2t) / 2
        #                = [cos((n-2)t) - cos((n+2)t)] / 4
        sin_sin = 0.5 * (cos_integral(n - 1, lo) - cos_integral(n + 1, lo))
        sin_sin_cos = 0.25 * (cos_integral(np.abs(n - 2), lo) - cos_integral(n + 2, lo))
        series = 2.0 * np.sum(An * (weight_const * sin_sin + weight_cos * sin_sin_cos))
        return a0_part + series

    # x = -cos theta, so a - x = a + cos theta and x - c = -cos theta - c.
    lift = load_integral(1.0, 0.0, 0.0)
    moment = 0.5 * load_integral(a, 1.0, 0.0)
    hinge = -0.5 * load_integral(-c, -1.0, theta_h)
    return np.array([lift, moment, hinge])


def test_theodorsen_function_published_values():
    published = {0.1: 0.8319 - 0.1723j, 0.2: 0.7276 - 0.1886j, 0.5: 0.5979 - 0.1507j,
                 1.0: 0.5394 - 0.1003j}
    for k, value in published.items():
        assert abs(theodorsen_function(k) - value) < 1e-4


def test_theodorsen_function_limits_and_jones():
    assert theodorsen_function(0.0) == 1.0
    assert abs(theodorsen_function(1e-6) - 1.0) < 1e-4
    assert abs(theodorsen_function(1e4) - 0.5) < 1e-3
    k = np.linspace(0.01, 2.0, 100)
    jones = 1 - 0.165 * 1j * k / (1j * k + 0.0455) - 0.335 * 1j * k / (1j * k + 0.3)
    # R.T. Jones' two-lag fit is quoted as accurate to a few percent.
    assert np.max(np.abs(jones - theodorsen_function(k)) / np.abs(jones)) < 0.03


def test_bad_input_raises():
    with pytest.raises(InputError):
        theodorsen_function(-0.1)
    with pytest.raises(InputError):
        naca496_T(1.2, 0.0)


@pytest.mark.parametrize("c", [0.2, 0.5, 0.6, 0.8])
def test_T10_is_flap_effectiveness(c):
    theta_h = np.arccos(-c)
    assert 2 * naca496_T(c, 0.0)["T10"] == pytest.approx(2 * (np.pi - theta_h + np.sin(theta_h)), rel=1e-12)


def test_T_values_and_identities():
    T = naca496_T(KARPEL_C, KARPEL_A)
    assert 2 * T["T10"] == pytest.approx(3.455, abs=5e-4)
    # T2 = T4 (T11 + T12) / 4 follows from the definitions; it catches a typo in any of the four.
    assert T["T2"] == pytest.approx(T["T4"] * (T["T11"] + T["T12"]) / 4, rel=1e-12)
    assert T["T6"] == T["T2"]
    assert set(T) == {f"T{i}" for i in range(1, 15)}


@pytest.mark.parametrize("a,c", [(KARPEL_A, KARPEL_C), (0.0, 0.5), (-0.5, 0.3)])
def test_steady_limit_matches_glauert(a, c):
    Q0 = harmonic_loads(0.0, a, c).real
    np.testing.assert_allclose(Q0[:, 0], 0.0, atol=1e-12)  # steady plunge: no load
    np.testing.assert_allclose(Q0[:, 1], glauert_steady(1.0, 0.0, a, c), rtol=1e-3, atol=1e-4)
    np.testing.assert_allclose(Q0[:, 2], glauert_steady(0.0, 1.0, a, c), rtol=1e-3, atol=1e-4)
    assert Q0[0, 1] == pytest.approx(2 * np.pi)


@pytest.mark.parametrize("k", [0.05, 0.2, 0.5, 1.0])
def test_pitch_plunge_by_hand(k):
    """Theodorsen's classical lift and quarter-chord moment, written out from C(k)."""
    a = KARPEL_A
    C = theodorsen_function(k)
    ik = 1j * k
    Q = harmonic_loads(k, a, KARPEL_C)
    # L = pi rho b^2 (h'' + U a' - b a a'') + 2 pi rho U b C [h' + U alpha + b (1/2 - a) alpha']
    lift_h = np.pi * ik**2 + 2 * np.pi * C * ik
    lift_alpha = np.pi * (ik - a * ik**2) + 2 * np.pi * C * (1 + (0.5 - a) * ik)
    assert Q[0, 0] == pytest.approx(lift_h, rel=1e-12)
    assert Q[0, 1] == pytest.approx(lift_alpha, rel=1e-12)
    # About the quarter chord the circulatory moment vanishes; what remains is
    # M_1/4 = -pi rho b^3 [h''/2 + U alpha' + b (1/8 - a/2) alpha''].
    cm_quarter = Q[1] - (a + 0.5) / 2 * Q[0]
    assert cm_quarter[0] == pytest.approx(-np.pi / 4 * ik**2, rel=1e-12)
    assert cm_quarter[1] == pytest.approx(-np.pi / 2 * (ik + (1 / 8 - a / 2) * ik**2), rel=1e-12)


@pytest.mark.parametrize("k", [0.1, 0.7])
def test_reference_axis_kinematics(k):
    """Rotating about a2 = rotating about a1 plus a plunge h/b = -(a2 - a1) alpha."""
    a1, a2, c = -0.4, 0.2, 0.6
    Q1, Q2 = harmonic_loads(k, a1, c), harmonic_loads(k, a2, c)
    shift = np.diag([1.0, 1.0, 1.0]).astype(complex)
    # Moment about a2 from loads about a1: C_m(a2) = C_m(a1) + (a2 - a1)/2 C_l.
    shift[1, 0] = (a2 - a1) / 2
    loads_h, loads_beta = shift @ Q1[:, 0], shift @ Q1[:, 2]
    loads_alpha = shift @ (Q1[:, 1] - (a2 - a1) * Q1[:, 0])
    np.testing.assert_allclose(Q2[:, 0], loads_h, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(Q2[:, 1], loads_alpha, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(Q2[:, 2], loads_beta, rtol=1e-12, atol=1e-12)


def test_apparent_mass_symmetric_positive_definite():
    """At high k the generalized forces [-C_l, 2 C_m, 2 C_beta] tend to k^2 M_a xi with M_a the
    fluid's (symmetric, positive definite) apparent-mass matrix; plunge entry pi."""
    k = 1e5
    generalized = np.diag([-1.0, 2.0, 2.0]) @ harmonic_loads(k, KARPEL_A, KARPEL_C)
    apparent_mass = (generalized / k**2).real
    np.testing.assert_allclose(apparent_mass, apparent_mass.T, atol=1e-4)
    assert apparent_mass[0, 0] == pytest.approx(np.pi, rel=1e-4)
    assert np.all(np.linalg.eigvalsh(0.5 * (apparent_mass + apparent_mass.T)) > 0)


def test_vectorized_shape():
    Q = harmonic_loads(np.array([0.1, 0.2]), KARPEL_A, KARPEL_C)
    assert Q.shape == (2, 3, 3)
    np.testing.assert_allclose(Q[1], harmonic_loads(0.2, KARPEL_A, KARPEL_C))
