"""LQR, Kalman filter (filter vs predictor form), sampled-data compensator on synthetic plants."""
import control
import numpy as np
import pytest
import scipy.integrate
import scipy.linalg

from flutter_controller import lqg
from flutter_sim.errors import InputError


def flutter_like_plant(seed=3):
    """A 6-state plant: one unstable oscillation (growth 0.05, frequency 0.7 per tau) as in
    flutter, one damped oscillation, two stable real (aerodynamic lag) poles; random basis."""
    rng = np.random.default_rng(seed)
    blocks = [np.array([[0.05, 0.7], [-0.7, 0.05]]), np.array([[-0.1, 2.0], [-2.0, -0.1]]),
              np.array([[-0.3]]), np.array([[-1.5]])]
    modal = scipy.linalg.block_diag(*blocks)
    basis = rng.normal(size=(6, 6)) + 3 * np.eye(6)
    A = basis @ modal @ np.linalg.inv(basis)
    B = rng.normal(size=(6, 1))
    C = rng.normal(size=(3, 6))
    return A, B, C


def test_lqr_gain_solves_its_riccati_equation_and_stabilises():
    A, B, _ = flutter_like_plant()
    K, P = lqg.lqr_gain(A, B, 10.0, 1.0)
    Q = 10.0 * np.eye(6)
    residual = A.T @ P + P @ A - P @ B @ B.T @ P / 1.0 + Q
    assert np.linalg.norm(residual) < 1e-9 * np.linalg.norm(Q)
    np.testing.assert_allclose(K, B.T @ P / 1.0, rtol=1e-10, atol=1e-12)
    assert np.max(np.linalg.eigvals(A - B @ K).real) < 0
    assert np.max(np.linalg.eigvals(A).real) > 0


def test_scalar_lqr_matches_the_closed_form():
    a, b, q, r = 0.5, 2.0, 10.0, 1.0
    # 2 a p - p^2 b^2 / r + q = 0, positive root.
    p = (a * r + np.sqrt(a * a * r * r + b * b * q * r)) / b ** 2
    K, P = lqg.lqr_gain([[a]], [[b]], q, r)
    assert P[0, 0] == pytest.approx(p, rel=1e-12)
    assert K[0, 0] == pytest.approx(b * p / r, rel=1e-12)


def test_continuous_kalman_gain_matches_scipy_and_closed_form():
    A, _, C = flutter_like_plant()
    W, V = 0.7, np.diag([1e-3, 2e-3, 5e-4])
    L, P = lqg.kalman_filter_gain(A, C, W, V)
    P_ref = scipy.linalg.solve_continuous_are(A.T, C.T, W * np.eye(6), V)
    np.testing.assert_allclose(P, P_ref, rtol=1e-8, atol=1e-10)
    np.testing.assert_allclose(L, P_ref @ C.T @ np.linalg.inv(V), rtol=1e-8, atol=1e-10)
    assert np.max(np.linalg.eigvals(A - L @ C).real) < 0
    # Scalar Kalman-Bucy: 2 a p - p^2 c^2 / v + w = 0.
    a, c, w, v = -0.2, 1.5, 3.0, 0.1
    p = (a * v + np.sqrt(a * a * v * v + c * c * w * v)) / c ** 2
    L1, P1 = lqg.kalman_filter_gain([[a]], [[c]], w, v)
    assert P1[0, 0] == pytest.approx(p, rel=1e-12)
    assert L1[0, 0] == pytest.approx(p * c / v, rel=1e-12)


def test_discrete_gains_filter_and_predictor_form():
    # Scalar: a-priori covariance from the closed-form DARE root, filter gain p c / (c^2 p + v),
    # predictor gain a times that (what control.dlqe returns).
    a, c, w, v = 1.05, 2.0, 0.3, 0.5
    # p = a^2 p v / (c^2 p + v) + w  ->  c^2 p^2 + (v - a^2 v - w c^2) p - w v = 0
    coeffs = [c * c, v - a * a * v - w * c * c, -w * v]
    p = max(np.roots(coeffs).real)
    M, Lp, P = lqg.discrete_kalman_gains(np.array([[a]]), np.array([[c]]), np.array([[w]]),
                                         np.array([[v]]))
    assert P[0, 0] == pytest.approx(p, rel=1e-12)
    assert M[0, 0] == pytest.approx(p * c / (c * c * p + v), rel=1e-12)
    assert Lp[0, 0] == pytest.approx(a * p * c / (c * c * p + v), rel=1e-12)

    # Matrix case: iterate the time-varying covariance recursion to steady state (no Riccati
    # solver) and compare; check the predictor gain against control.dlqe.
    A, _, C = flutter_like_plant()
    Ad = scipy.linalg.expm(0.1 * A)
    Wd, Vd = 0.01 * np.eye(6), 1e-3 * np.eye(3)
    M, Lp, P = lqg.discrete_kalman_gains(Ad, C, Wd, Vd)
    P_iter = np.eye(6)
    for _ in range(5000):
        gain = P_iter @ C.T @ np.linalg.inv(C @ P_iter @ C.T + Vd)
        P_iter = Ad @ (P_iter - gain @ C @ P_iter) @ Ad.T + Wd
    np.testing.assert_allclose(P, P_iter, rtol=1e-7, atol=1e-12)
    np.testing.assert_allclose(M, P_iter @ C.T @ np.linalg.inv(C @ P_iter @ C.T + Vd), rtol=1e-6)
    L_dlqe, _, _ = control.dlqe(Ad, np.eye(6), C, Wd, Vd)
    np.testing.assert_allclose(Lp, L_dlqe, rtol=1e-8, atol=1e-12)
    assert not np.allclose(M, L_dlqe)


def test_van_loan_discretisation_matches_quadrature():
    A, B, _ = flutter_like_plant()
    Q, R, W, dt = 10.0 * np.eye(6), np.array([[1.0]]), 0.5 * np.eye(6), 0.1
    Ad, Bd, Qd, Rd, Nd, Wd = lqg.zoh_cost_and_noise(A, B, Q, R, W, dt)
    np.testing.assert_allclose(Ad, scipy.linalg.expm(A * dt), rtol=1e-12)
    Bd_ref = scipy.integrate.quad_vec(lambda s: scipy.linalg.expm(A * s) @ B, 0, dt)[0]
    np.testing.assert_allclose(Bd, Bd_ref, rtol=1e-9, atol=1e-13)

    def cost_integrand(s):
        # x(s) = Phi x0 + Gamma u for held u; integrand of z' Q_aug z with z = [x0; u].
        Phi = scipy.linalg.expm(A * s)
        Gamma = scipy.integrate.quad_vec(lambda t: scipy.linalg.expm(A * t) @ B, 0, s)[0]
        T = np.block([[Phi, Gamma], [np.zeros((1, 6)), np.eye(1)]])
        return T.T @ scipy.linalg.block_diag(Q, R) @ T

    ref = scipy.integrate.quad_vec(cost_integrand, 0, dt, epsabs=1e-12)[0]
    np.testing.assert_allclose(Qd, ref[:6, :6], rtol=1e-8, atol=1e-12)
    np.testing.assert_allclose(Nd, ref[:6, 6:], rtol=1e-7, atol=1e-12)
    np.testing.assert_allclose(Rd, ref[6:, 6:], rtol=1e-8)
    Wd_ref = scipy.integrate.quad_vec(
        lambda s: scipy.linalg.expm(A * s) @ W @ scipy.linalg.expm(A.T * s), 0, dt)[0]
    np.testing.assert_allclose(Wd, Wd_ref, rtol=1e-9, atol=1e-13)


def test_continuous_compensator_closed_loop_is_the_separation_of_regulator_and_filter():
    A, B, C = flutter_like_plant()
    design = lqg.design_lqg(A, B, C)
    poles = np.sort_complex(np.linalg.eigvals(design.closed_loop_matrix()))
    expected = np.sort_complex(np.concatenate([
        np.linalg.eigvals(A - B @ design.lqr_gain),
        np.linalg.eigvals(A - design.kalman_gain @ C)]))
    np.testing.assert_allclose(poles, expected, atol=1e-8)
    assert poles.real.max() < 0
    sys = design.compensator()
    assert sys.ninputs == 3 and sys.noutputs == 1 and sys.nstates == 6


def discrete_pole_error(design, dt):
    """Max distance of the sampled-data closed-loop poles from exp(lambda dt) of the
    continuous closed-loop poles, matched by a linear assignment."""
    from scipy.optimize import linear_sum_assignment
    compensator = lqg.DiscreteCompensator(design, dt)
    discrete = np.linalg.eigvals(compensator.closed_loop_matrix())
    mapped = np.exp(np.linalg.eigvals(design.closed_loop_matrix()) * dt)
    cost = np.abs(discrete[:, None] - mapped[None, :])
    rows, cols = linear_sum_assignment(cost)
    return cost[rows, cols].max(), discrete


def test_discrete_compensator_poles_converge_to_the_mapped_continuous_poles():
    # The sampled-data optimum differs from the continuous one (the held input and the sampled
    # measurements change the gains), so the discrete closed-loop poles are not exp(lambda dt)
    # exactly; the distance must vanish faster than dt (about dt^2.5 here) as dt halves.
    # Estimator poles kept below the Nyquist rate of the largest step (|lambda| ~ 8 < pi/0.1).
    A, B, C = flutter_like_plant()
    design = lqg.design_lqg(A, B, C, process_noise_intensity=1.0, measurement_noise_intensity=0.1)
    errors = []
    for dt in (0.1, 0.05, 0.025, 0.0125):
        error, discrete = discrete_pole_error(design, dt)
        assert np.abs(discrete).max() < 1
        errors.append(error)
    ratios = np.array(errors[:-1]) / np.array(errors[1:])
    assert np.all(ratios > 3.0), (errors, ratios)
    assert errors[-1] < 2e-4


def test_discrete_compensator_recursion_is_filter_form():
    # The answer to y_0 from a zero prior estimate is -K_d M y_0: the measurement is used at once.
    from flutter_controller.compensator import LinearCompensator
    A, B, C = flutter_like_plant()
    design = lqg.design_lqg(A, B, C)
    sampled = lqg.DiscreteCompensator(design, 0.1)
    A_c, B_c, C_c = design.compensator_matrices()
    compensator = LinearCompensator("lqg", ("plunge", "pitch", "flap"), 1.0, 0.1,
                                    (A_c, B_c, C_c, np.zeros((1, 3))), sampled.matrices).runner()
    y0 = np.array([0.01, -0.02, 0.005])
    u0 = compensator.update(y0)
    assert u0 == pytest.approx((-sampled.lqr_gain @ sampled.filter_gain @ y0).item())
    assert u0 != 0.0
    compensator.reset()
    assert compensator.update(y0) == pytest.approx(u0)


def test_bad_weights_and_intensities_raise_input_error():
    A, B, C = flutter_like_plant()
    with pytest.raises(InputError, match="state weight"):
        lqg.lqr_gain(A, B, -1.0)
    with pytest.raises(InputError, match="measurement noise intensity"):
        lqg.design_lqg(A, B, C, measurement_noise_intensity=np.ones(4))
    with pytest.raises(InputError, match="semi-definite"):
        lqg.design_lqg(A, B, C, process_noise_intensity=-1.0)
    with pytest.raises(InputError, match="state weight must be one of"):
        lqg.design_for_model(SmallROMModel(), 0.3, 0.1, state_weight="physical")


def test_balanced_truncation_drops_hidden_states_and_keeps_the_transfer_function():
    rng = np.random.default_rng(5)
    a = np.diag([0.9, 0.5, -0.3, 0.7])
    b = rng.normal(size=(4, 2))
    c = rng.normal(size=(2, 4))
    b[3] = 0.0  # state 3 is uncontrollable
    d = rng.normal(size=(2, 2))
    T, T_inv, hsv = lqg.balancing_transform(a, b, c)
    np.testing.assert_allclose(T_inv @ T, np.eye(T.shape[1]), atol=1e-10)
    a_r, b_r, c_r, d_r = T_inv @ a @ T, T_inv @ b, c @ T, d
    assert a_r.shape == (3, 3) and hsv[3] < 1e-10 * hsv[0]
    for w in np.linspace(0.0, np.pi, 7):
        z = np.exp(1j * w)
        full = c @ np.linalg.solve(z * np.eye(4) - a, b) + d
        reduced = c_r @ np.linalg.solve(z * np.eye(3) - a_r, b_r) + d_r
        np.testing.assert_allclose(reduced, full, rtol=1e-9, atol=1e-12)
    # Balanced: both gramians equal diag(hsv), computed independently by scipy.
    Wc = scipy.linalg.solve_discrete_lyapunov(a_r, b_r @ b_r.T)
    Wo = scipy.linalg.solve_discrete_lyapunov(a_r.T, c_r.T @ c_r)
    np.testing.assert_allclose(Wc, np.diag(hsv[:3]), atol=1e-9 * hsv[0])
    np.testing.assert_allclose(Wo, np.diag(hsv[:3]), atol=1e-9 * hsv[0])


def small_rom():
    """A small, well-conditioned ARMA ROM (na = 1, nb = 2): a first-order lag per coefficient
    with weak cross-coupling; its Eq. 10 state [y(k-1), u(k-1)] has 6 states."""
    from flutter_sim.rom import AeroROM
    arma_a = np.array([[[0.9, 0.02, 0.0], [0.01, 0.85, 0.0], [0.0, 0.01, 0.8]]])
    lift = np.array([[0.1, 0.6, 0.3], [0.02, 0.1, 0.05], [0.0, 0.02, 0.1]])
    arma_b = np.array([lift, -0.5 * lift])
    return AeroROM(na=1, nb=2, ds=0.1, arma_a=arma_a, arma_b=arma_b, validation_nrmse=np.zeros(3),
                   order_errors=np.zeros((1, 3)), settings={})


def SmallROMModel():
    from flutter_sim import structure
    from flutter_sim.aeroelastic import AeroelasticModel
    return AeroelasticModel(structure.preset("karpel1981"), small_rom())


def test_paper_weight_design_equals_a_direct_riccati_solve_on_a_small_rom():
    # On a well-conditioned ROM the LQR can be solved directly in the paper's coordinates
    # (Q = q E on [xi, dxi/dtau, Eq. 10 state]); the design on the balanced realization with
    # the congruence Q' = T' Q T must give the same feedback law K_paper = K' T+ and P' = T' P T.
    model = SmallROMModel()
    v, q, r = 0.3, 10.0, 1.0
    reduced = lqg.control_model(model, "state")
    assert reduced.n_dropped == 0 and reduced.truncation_bound == 0.0
    design = lqg.design_for_model(model, v, 0.1, q, r, state_weight="paper")
    A, B = model.state_matrices(v)
    K_direct, P_direct = lqg.lqr_gain(A, B, q * np.eye(model.n_states), r)
    np.testing.assert_allclose(design.lqr_gain @ reduced.projection, K_direct, rtol=1e-7,
                               atol=1e-9 * np.abs(K_direct).max())
    _, P = lqg.lqr_gain(design.A, design.B, design.state_weight, r)
    T = reduced.transform
    np.testing.assert_allclose(P, T.T @ P_direct @ T, rtol=1e-7, atol=1e-9 * np.abs(P).max())


def test_lqr_cost_of_a_trajectory_is_the_same_in_both_coordinate_sets():
    # The same closed-loop trajectory, simulated once in the solver's coordinates z and once in
    # the paper's x = T z (each with its own state matrix), has the same cost
    # integral(x' q E x + r u^2) = integral(z' Q' z + r u^2).
    model = SmallROMModel()
    v, q, r = 0.3, 10.0, 1.0
    reduced = lqg.control_model(model, "state")
    design = lqg.design_for_model(model, v, 0.1, q, r, state_weight="paper")
    K = design.lqr_gain
    z0 = np.random.default_rng(2).normal(size=design.A.shape[0])
    A, B = model.state_matrices(v)
    K_paper = K @ reduced.projection
    times = np.linspace(0.0, 200.0, 20001)

    def cost(state_matrix, gain, weight, start):
        step = scipy.linalg.expm(state_matrix * (times[1] - times[0]))
        states = [start]
        for _ in times[1:]:
            states.append(step @ states[-1])
        states = np.array(states)
        integrand = np.einsum("ti,ij,tj->t", states, weight, states) + r * (states @ gain.T)[:, 0] ** 2
        return scipy.integrate.simpson(integrand, x=times)

    reduced_cost = cost(design.A - design.B @ K, K, design.state_weight, z0)
    paper_cost = cost(A - B @ K_paper, K_paper, q * np.eye(model.n_states), reduced.transform @ z0)
    assert abs(paper_cost - reduced_cost) <= 1e-9 * reduced_cost


def test_kalman_filter_uses_the_plant_noise_model():
    # W = G S G' omega_alpha (loads through the structural equations only) and V = V_d dt, with
    # V_d the per-sample sensor covariance the plant draws from.
    from flutter_sim.plant import NoiseModel, disturbance_input
    model = SmallROMModel()
    noise = NoiseModel(load_intensity=(1e-4, 2e-4, 3e-5), sensor_std=(2e-3, 1e-3, 5e-4))
    design = lqg.design_for_model(model, 0.3, 0.1, noise=noise)
    reduced = lqg.control_model(model, "state").model
    G = disturbance_input(reduced, 0.3)
    np.testing.assert_allclose(design.process_noise_intensity,
                               model.params.omega_alpha * G @ np.diag(noise.load_intensity) @ G.T)
    assert np.all(design.process_noise_intensity[6:] == 0.0)
    b = model.params.semichord
    np.testing.assert_allclose(np.diag(design.measurement_noise_intensity),
                               0.1 * np.array([(2e-3 / b) ** 2, 1e-3 ** 2, 5e-4 ** 2]))


@pytest.fixture(scope="module")
def karpel_plain():
    from flutter_sim.scenario import Scenario, open_loop_flutter, scenario_model
    scenario = Scenario(flap="plain")
    return scenario_model(scenario), open_loop_flutter(scenario)


def test_control_model_has_the_rom_transfer_function_and_flutter_speed(karpel_plain):
    from flutter_sim.flutter import find_flutter
    from flutter_sim.rom import frequency_response
    model, open_loop = karpel_plain
    design_model = lqg.control_model(model, "forces").model
    assert design_model.n_states < model.n_states
    k = np.linspace(0.0, 1.0, 21)  # the ROM's validation band
    # Reference: the ROM's own ARMA polynomials at the Tustin points z of k (a 3 x 3 solve each).
    # Not the full Eq. 10 realization: it is non-minimal (Hankel singular values down to 1e-17 of
    # the largest), cond(I - A) is 1e16 and its response at k = 0 is off by 2e-4 of the largest
    # entry on one machine's BLAS (measured), so comparing with it tests the BLAS, not the balancing.
    rom = model.rom
    z = (1 + 0.5j * k * rom.ds) / (1 - 0.5j * k * rom.ds)
    arma = np.array([np.linalg.solve(np.eye(3) - sum(rom.arma_a[i] * zz ** -(i + 1) for i in range(rom.na)),
                                     sum(rom.arma_b[i] * zz ** -i for i in range(rom.nb))) for zz in z])
    balanced = frequency_response(*design_model.rom.continuous(), k)
    assert np.abs(balanced - arma).max() < 1e-4 * np.abs(arma).max()
    reduced = find_flutter(design_model.state_matrix, 0.05, 2.0, mu=model.params.mu)
    assert reduced.flutter_speed == pytest.approx(open_loop.flutter_speed, rel=1e-4)


def test_karpel_keeps_every_eq10_state_for_the_paper_weight(karpel_plain):
    # Balanced on [forces; x_a], nothing of the Eq. 10 state is dropped (bound 0), and the
    # transform is a left-invertible change of coordinates of the aerodynamic states.
    model, _ = karpel_plain
    reduced = lqg.control_model(model, "state")
    assert reduced.n_dropped == 0 and reduced.model.n_states == model.n_states
    assert np.linalg.norm(reduced.projection @ reduced.transform - np.eye(model.n_states)) < 1e-5


@pytest.mark.parametrize("state_weight", lqg.STATE_WEIGHTS)
def test_karpel_design_riccati_residuals_and_stability(karpel_plain, state_weight):
    model, open_loop = karpel_plain
    design = lqg.design_for_model(model, open_loop.flutter_speed, 0.1, state_weight=state_weight)
    A, B, C = design.A, design.B, design.C
    K, P = lqg.lqr_gain(A, B, design.state_weight)
    residual = A.T @ P + P @ A - P @ B @ B.T @ P + design.state_weight
    assert np.linalg.norm(residual) < 1e-7 * np.linalg.norm(P)
    W, V = design.process_noise_intensity, design.measurement_noise_intensity
    P_kf = scipy.linalg.solve_continuous_are(A.T, C.T, W, V)
    np.testing.assert_allclose(design.kalman_gain, P_kf @ C.T @ np.linalg.inv(V), rtol=1e-6,
                               atol=1e-8 * np.abs(design.kalman_gain).max())
    # The design speed is the open-loop flutter speed: marginal open loop, stable closed loop
    # with the full (unreduced) model as plant.
    A_full, B_full = model.state_matrices(open_loop.flutter_speed)
    closed = design.closed_loop_matrix(A_full, B_full, model.measurement_matrix())
    assert np.max(np.linalg.eigvals(closed).real) < -1e-3
    assert np.max(np.linalg.eigvals(A_full).real) > -1e-5


@pytest.mark.parametrize("state_weight", ["structural", "paper"])
def test_karpel_sampled_compensator_poles_against_the_continuous_design(karpel_plain, state_weight):
    # 1 kHz is dtau = 0.1. The sampled-data optimum is not the continuous one, so the discrete
    # closed-loop poles differ from exp(lambda dtau); the difference falls off faster than
    # dtau^1.5 as dtau halves, and at 1 kHz the least-damped (flutter-mode) pole agrees within
    # 1e-3 per unit tau. With the paper's weight the regulator has fast poles (|lambda| ~ 130 per
    # unit tau, beyond the 1 kHz Nyquist rate 31) whose sampled-data optimum is far from
    # exp(lambda dtau), so there only the least-damped pole is compared.
    from scipy.optimize import linear_sum_assignment
    from flutter_sim.plant import zoh_discretize
    model, open_loop = karpel_plain
    v = 1.05 * open_loop.flutter_speed
    design = lqg.design_for_model(model, v, 0.1, state_weight=state_weight)
    A, B = model.state_matrices(v)
    C = model.measurement_matrix()
    continuous = np.linalg.eigvals(design.closed_loop_matrix(A, B, C))
    errors = []
    for dt in (0.1, 0.05, 0.025):
        compensator = lqg.DiscreteCompensator(design, dt)
        discrete = np.linalg.eigvals(compensator.closed_loop_matrix(*zoh_discretize(A, B, dt), C))
        cost = np.abs(discrete[:, None] - np.exp(continuous * dt)[None, :])
        rows, cols = linear_sum_assignment(cost)
        errors.append(cost[rows, cols].max())
        if dt == 0.1:
            least_damped = continuous[np.argmax(continuous.real)]
            rate = np.log(discrete.astype(complex)) / dt
            nearest = rate[np.argmin(np.abs(rate - least_damped))]
            assert abs(nearest - least_damped) < 1e-3
    if state_weight == "structural":
        assert errors[0] / errors[1] > 2 ** 1.5 and errors[1] / errors[2] > 2 ** 1.5, errors
