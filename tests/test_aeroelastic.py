"""Coupled model (Eq. 13): algebra against frequency-domain identities, flutter against p-k."""
from types import SimpleNamespace

import numpy as np
import pytest
import scipy.linalg

from flutter_sim.aeroelastic import COEFFICIENT_TO_FORCE, AeroelasticModel, build_model
from flutter_sim.flutter import find_flutter, root_locus
from flutter_sim.pk import pk_flutter
from flutter_sim.structure import SectionParameters, mass_matrix, preset, stiffness_matrix


@pytest.fixture(scope="module")
def karpel():
    return preset("karpel1981")


@pytest.fixture(scope="module")
def plain_model(karpel):
    return build_model(karpel, "plain")


def _transfer(model, s_tau, v_star):
    """ROM loads per unit xi at Laplace variable s_tau (tau time): G(s) with s = s_tau / (v* sqrt(mu))."""
    a, b, c, d = model.rom.continuous()
    s = s_tau / (v_star * np.sqrt(model.params.mu))
    return c @ np.linalg.solve(s * np.eye(a.shape[0]) - a, b) + d


def test_quasi_steady_rom_gives_the_second_order_eigenproblem(karpel):
    # A ROM without states (loads = D xi): the eigenvalues of Eq. 13 must solve
    # det(p^2 M + K - q S D) = 0, computed here as a generalized eigenproblem.
    d = np.array([[0.0, 6.0, 3.0], [0.0, 0.6, -0.5], [0.0, -0.02, -0.03]])
    rom = SimpleNamespace(n_states=0, structural_time=lambda v, mu: (
        np.zeros((0, 0)), np.zeros((0, 3)), np.zeros((3, 0)), d))
    model = AeroelasticModel(karpel, rom)
    v_star = 0.3
    q = v_star ** 2 / np.pi
    m, k = mass_matrix(karpel), stiffness_matrix(karpel)
    lhs = np.block([[np.zeros((3, 3)), np.eye(3)], [-(k - q * COEFFICIENT_TO_FORCE @ d), np.zeros((3, 3))]])
    rhs = np.block([[np.eye(3), np.zeros((3, 3))], [np.zeros((3, 3)), m]])
    by_frequency = lambda lam: lam[np.argsort(lam.imag)]
    expected = by_frequency(scipy.linalg.eigvals(lhs, rhs))
    got = by_frequency(np.linalg.eigvals(model.state_matrix(v_star)))
    np.testing.assert_allclose(got, expected, rtol=1e-10, atol=1e-12)


def test_eigenvalues_solve_the_frequency_domain_flutter_determinant(plain_model):
    # Schur complement of Eq. 13: an eigenvalue p makes p^2 M + K - q S G(p) singular.
    p_ = plain_model.params
    v_star = 0.45
    q = v_star ** 2 / np.pi
    m, k = mass_matrix(p_), stiffness_matrix(p_)
    structural = root_locus(plain_model.state_matrix, np.linspace(0.02, v_star, 30)).eigenvalues[-1]
    for p in structural:
        matrix = p ** 2 * m + k - q * COEFFICIENT_TO_FORCE @ _transfer(plain_model, p, v_star)
        singular = np.linalg.svd(matrix, compute_uv=False)
        # The Eq. 10-12 coordinates are badly scaled (cond(A_a) ~ 1e16), hence not 1e-12.
        assert singular[-1] < 1e-4 * singular[0]


def test_flap_command_through_the_hinge_spring(plain_model):
    # Static equilibrium under beta_c: (K - q S G(0)) xi = K [0, 0, 1] beta_c.
    p_ = plain_model.params
    v_star = 0.3
    a, b = plain_model.state_matrices(v_star)
    x = -np.linalg.solve(a, b[:, 0])
    q = v_star ** 2 / np.pi
    k = stiffness_matrix(p_)
    xi = np.linalg.solve(k - q * COEFFICIENT_TO_FORCE @ _transfer(plain_model, 0.0, v_star), k[:, 2])
    c = plain_model.measurement_matrix()
    # Solving with the badly scaled ROM realization costs digits: 1e-4, not 1e-12.
    np.testing.assert_allclose(c @ x, xi, rtol=1e-4)
    np.testing.assert_allclose(plain_model.force_matrix(v_star) @ x, _transfer(plain_model, 0.0, v_star) @ xi,
                               rtol=1e-4, atol=1e-8)
    rates = plain_model.measurement_matrix(("pitch_rate",))
    assert rates.shape == (1, plain_model.n_states) and rates[0, 4] == 1.0
    with pytest.raises(ValueError, match="unknown measurement"):
        plain_model.measurement_matrix(("yaw",))


def test_rom_flutter_of_karpel_within_one_percent_of_pk(karpel, plain_model):
    reference = pk_flutter(karpel)
    result = find_flutter(plain_model.state_matrix, 0.02, 2.0, mu=karpel.mu)
    assert result.flutter_speed_reduced == pytest.approx(reference.flutter_speed_reduced, rel=0.01)
    assert result.frequency_ratio == pytest.approx(reference.frequency_ratio, rel=0.01)


def _random_sections(seed, geometry=None, count=3):
    rng = np.random.default_rng(seed)
    sections = []
    while len(sections) < count:
        a, a_f = geometry if geometry else (rng.uniform(-0.5, 0.0), rng.uniform(0.6, 1.0))
        try:
            p = SectionParameters(
                mu=rng.uniform(15.0, 80.0), a=a, a_f=a_f, x_alpha=rng.uniform(0.05, 0.3),
                x_beta=rng.uniform(-0.03, 0.02), r_alpha2=rng.uniform(0.15, 0.4),
                r_beta2=rng.uniform(0.003, 0.01), omega_h_over_alpha=rng.uniform(0.3, 0.8),
                omega_beta_over_alpha=rng.uniform(2.0, 4.0), omega_alpha=100.0, semichord=1.0)
        except Exception:  # physically invalid draw (e.g. mass matrix not positive definite)
            continue
        reference = pk_flutter(p)
        if reference is not None:
            sections.append((p, reference))
    return sections


@pytest.mark.parametrize("seed,geometry", [(11, (-0.4, 1.0)), (12, None)])
def test_rom_and_pk_agree_on_random_sections(seed, geometry):
    for section, reference in _random_sections(seed, geometry, count=3 if geometry else 2):
        model = build_model(section, "plain")
        assert np.all(model.rom.validation_nrmse < 0.01), (section, model.rom.validation_nrmse)
        result = find_flutter(model.state_matrix, 0.02, 2.0, mu=section.mu)
        assert result is not None, section
        assert result.flutter_speed == pytest.approx(reference.flutter_speed, rel=0.01), section
        assert result.frequency_ratio == pytest.approx(reference.frequency_ratio, rel=0.01), section
