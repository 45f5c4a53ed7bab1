"""Root-locus flutter search on systems whose crossing is known in closed form."""
import numpy as np
import pytest

from flutter_sim.flutter import find_flutter, root_locus


def _second_order(mass, damping, stiffness):
    n = len(mass)
    m_inv = np.linalg.inv(mass)
    a = np.zeros((2 * n, 2 * n))
    a[:n, n:] = np.eye(n)
    a[n:, :n] = -m_inv @ stiffness
    a[n:, n:] = -m_inv @ damping
    return a


def _with_extra_states(a_struct, v, n_extra=4):
    # Stable "aerodynamic" states driven by the structure (block lower-triangular), so the
    # eigenvalues are the structural ones plus -(1..n_extra) v: they must not confuse tracking.
    n = a_struct.shape[0]
    a = np.zeros((n + n_extra, n + n_extra))
    a[:n, :n] = a_struct
    a[n:, :n] = 0.3
    a[n:, n:] = -np.diag(np.arange(1.0, n_extra + 1.0)) * max(v, 1e-3) - np.eye(n_extra) * 0.05
    return a


def test_damping_crossing_of_a_coupled_three_dof_system():
    # Modal system q_j'' + (c_j - g_j v) q_j' + w_j^2 q_j = 0 seen through a fixed coordinate
    # change xi = T q: mode j crosses at v = c_j / g_j with frequency sqrt(w_j^2 - 0).
    w = np.array([0.5, 1.0, 3.0])
    c = np.array([0.02, 0.05, 0.04])
    g = np.array([0.01, 0.1, 0.02])       # crossings at 2.0, 0.5, 2.0 -> pitch-dominant first
    t = np.array([[1.0, 0.2, 0.05], [0.1, 1.0, -0.2], [0.0, 0.3, 1.0]])  # column j: mode j shape
    t_inv = np.linalg.inv(t)

    def state_matrix(v):
        modal = _second_order(np.eye(3), np.diag(c - g * v), np.diag(w ** 2))
        big_t = np.kron(np.eye(2), t)
        return _with_extra_states(big_t @ modal @ np.kron(np.eye(2), t_inv), v)

    mu = 25.0
    result = find_flutter(state_matrix, 0.01, 1.5, mu=mu)
    assert result.flutter_speed == pytest.approx(0.5, rel=2e-6)
    # Zero damping at the crossing: the eigenvalue is exactly +/- i w_j.
    assert result.frequency_ratio == pytest.approx(1.0, rel=1e-6)
    assert result.unstable_mode == "pitch"
    assert result.flutter_speed_reduced == pytest.approx(0.5 * 5.0, rel=2e-6)
    assert result.reduced_frequency == pytest.approx(1.0 / 2.5, rel=2e-6)
    assert find_flutter(state_matrix, 0.01, 0.45, mu=mu) is None


def test_coalescence_flutter_matches_discriminant_root():
    # 2-DOF section with steady (stiffness-only) aerodynamics K(v) = K0 + v^2 Ka: the modes
    # coalesce where the discriminant of det(K - w^2 M) = 0 in w^2 vanishes (closed form).
    mass = np.array([[1.0, 0.25], [0.25, 0.5]])
    k0 = np.diag([0.3, 0.5])
    ka = np.array([[0.0, 0.8], [0.0, -0.3]])

    def state_matrix(v):
        return _second_order(mass, np.zeros((2, 2)), k0 + v ** 2 * ka)

    # det(K - lam M) = det(M) lam^2 - b lam + det(K); K entries are linear in V = v^2.
    def b_coef(V):
        k = k0 + V * ka
        return k[0, 0] * mass[1, 1] + k[1, 1] * mass[0, 0] - k[0, 1] * mass[1, 0] - k[1, 0] * mass[0, 1]

    det_m = np.linalg.det(mass)
    b0, b1 = b_coef(0.0), b_coef(1.0) - b_coef(0.0)
    d0 = np.linalg.det(k0)
    d1 = (k0[0, 0] * ka[1, 1] + ka[0, 0] * k0[1, 1] - k0[0, 1] * ka[1, 0] - ka[0, 1] * k0[1, 0])
    d2 = np.linalg.det(ka)
    # discriminant (b0 + b1 V)^2 - 4 detM (d0 + d1 V + d2 V^2) = 0
    roots = np.roots([b1 ** 2 - 4 * det_m * d2, 2 * b0 * b1 - 4 * det_m * d1, b0 ** 2 - 4 * det_m * d0])
    v_ref = np.sqrt(min(r.real for r in roots if abs(r.imag) < 1e-12 and r.real > 0))
    omega_ref = np.sqrt((b0 + b1 * v_ref ** 2) / (2 * det_m))

    result = find_flutter(state_matrix, 0.01, 2.0 * v_ref, mu=1.0, n_structural=4)
    assert result.flutter_speed == pytest.approx(v_ref, rel=2e-6)
    assert result.frequency_ratio == pytest.approx(omega_ref, rel=1e-4)


def test_root_locus_follows_branches_through_frequency_crossing():
    # Decoupled modes whose frequencies cross at v = 0.5 (1 + v and 2 - v) with different
    # damping: continuity must keep each branch on its own line.
    def state_matrix(v):
        damping = np.diag([0.05, 0.2])
        stiffness = np.diag([(1.0 + v) ** 2 + 0.05 ** 2 / 4, (2.0 - v) ** 2 + 0.2 ** 2 / 4])
        return _second_order(np.eye(2), damping, stiffness)

    v_grid = np.linspace(0.0, 1.0, 11)
    locus = root_locus(state_matrix, v_grid, n_structural=4)
    np.testing.assert_allclose(locus.eigenvalues[:, 0], -0.025 + 1j * (1.0 + v_grid), atol=1e-9)
    np.testing.assert_allclose(locus.eigenvalues[:, 1], -0.1 + 1j * (2.0 - v_grid), atol=1e-9)
    assert locus.mode_names == ("dof0", "dof1")


def test_flutter_boundary_over_mach_matches_prandtl_glauert_pk():
    # The vortex solver applies Prandtl-Glauert; the p-k reference with the same factor on the
    # exact Theodorsen loads checks the ROM pipeline away from Mach 0.
    from flutter_sim.flutter import flutter_boundary_over_mach
    from flutter_sim.pk import pk_flutter
    from flutter_sim.structure import preset

    params = preset("karpel1981")
    boundary = flutter_boundary_over_mach(params, "plain", [0.0, 0.6])
    for mach, result in boundary:
        reference = pk_flutter(params, mach=mach)
        assert result.flutter_speed == pytest.approx(reference.flutter_speed, rel=0.01)
        assert result.frequency_ratio == pytest.approx(reference.frequency_ratio, rel=0.01)
    assert boundary[1][1].flutter_speed < boundary[0][1].flutter_speed
