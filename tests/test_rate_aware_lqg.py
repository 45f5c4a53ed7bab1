"""The rate-aware LQG: the flap command as an integrator state with a weight on its rate.

Checked against the paper's LQG (the limit of a vanishing rate weight), the command rate its
Lyapunov equation predicts against a long Monte-Carlo run of the same loop, and the rule that
picks the rate weight from the actuator's rate limit.
"""
import numpy as np
import pytest
from scipy.optimize import linear_sum_assignment

from flutter_controller import lqg
from flutter_controller.builtin import make_controller
from flutter_controller.compensator import LinearCompensator
from flutter_controller.simulation import simulate
from flutter_sim.errors import InputError
from flutter_sim.scenario import Scenario, plant_speed, scenario_model
from test_lqg import flutter_like_plant


def matched_distance(poles, reference):
    """Largest distance between two pole sets matched by a linear assignment, relative to
    max(1, |reference pole|)."""
    cost = np.abs(poles[:, None] - reference[None, :]) / np.maximum(1.0, np.abs(reference))[None, :]
    rows, cols = linear_sum_assignment(cost)
    return cost[rows, cols].max()


def runner(matrices):
    """A `CompensatorRunner` of a discrete recursion (A_k, B_k, C_k, D_k) reading all three outputs."""
    r, m = matrices[0].shape[0], 3
    return LinearCompensator("x", ("plunge", "pitch", "flap"), 1.0, 0.1,
                             (np.zeros((r, r)), np.zeros((r, m)), np.zeros((1, r)), np.zeros((1, m))),
                             matrices).runner()


def without_fastest(poles):
    return np.delete(poles, np.argmin(poles.real))


def test_integrator_plant_and_the_separation_of_the_rate_aware_loop():
    A, B, C = flutter_like_plant()
    A_u, B_u = lqg.command_integrator_plant(A, B)
    np.testing.assert_array_equal(A_u[:6, :6], A)
    np.testing.assert_array_equal(A_u[:6, 6:], B)
    assert np.all(A_u[6] == 0) and B_u.ravel().tolist() == [0.0] * 6 + [1.0]
    design = lqg.rate_aware_design(lqg.design_lqg(A, B, C), 0.1)
    assert design.lqr_gain.shape == (1, 7)
    poles = np.sort_complex(np.linalg.eigvals(design.closed_loop_matrix()))
    expected = np.sort_complex(np.concatenate([np.linalg.eigvals(A_u - B_u @ design.lqr_gain),
                                               np.linalg.eigvals(A - design.kalman_gain @ C)]))
    np.testing.assert_allclose(poles, expected, atol=1e-8)
    assert poles.real.max() < 0
    # the compensator's output is its integrator state, the command itself
    A_c, B_c, C_c = design.compensator_matrices()
    assert C_c.ravel().tolist() == [0.0] * 6 + [1.0] and np.all(B_c[6] == 0)


def test_continuous_rate_aware_poles_tend_to_the_paper_lqr_as_the_rate_weight_vanishes():
    # Cheap control of the rate: n regulator poles go to those of the paper's LQR with beta_c
    # as input, the (n+1)-th runs off to -infinity.
    A, B, C = flutter_like_plant()
    plain = lqg.design_lqg(A, B, C)
    reference = np.linalg.eigvals(A - B @ plain.lqr_gain)
    A_u, B_u = lqg.command_integrator_plant(A, B)
    errors, fastest = [], []
    for rho in (1e-2, 1e-4, 1e-6):
        design = lqg.rate_aware_design(plain, rho)
        poles = np.linalg.eigvals(A_u - B_u @ design.lqr_gain)
        fastest.append(poles.real.min())
        errors.append(matched_distance(without_fastest(poles), reference))
    assert errors[0] > errors[1] > errors[2] and errors[2] < 1e-3, errors
    assert fastest[0] > fastest[1] > fastest[2] and fastest[2] < -300, fastest


def test_sampled_rate_aware_compensator_at_zero_rate_weight_answers_as_the_paper_lqg():
    # With rho = 0 the sampled cost is the paper LQG's, so b_k = its u_k for every y_k; the
    # loop's poles are the paper loop's and one at 0 (the previous command, forgotten at once).
    A, B, C = flutter_like_plant()
    sampled = lqg.DiscreteCompensator(lqg.design_lqg(A, B, C), 0.1)
    _, rate_aware = sampled.regulator(0.0)
    plain_runner, rate_runner = runner(sampled.matrices), runner(rate_aware)
    ys = np.random.default_rng(1).normal(size=(200, 3))
    plain_u = np.array([plain_runner.update(y) for y in ys])
    rate_u = np.array([rate_runner.update(y) for y in ys])
    np.testing.assert_allclose(rate_u, plain_u, rtol=1e-8, atol=1e-10 * np.abs(plain_u).max())
    Ad, Bd = sampled.Ad, sampled.Bd
    loop = np.block([[Ad + Bd @ rate_aware[3] @ C, Bd @ rate_aware[2]], [rate_aware[1] @ C, rate_aware[0]]])
    reference = np.concatenate([np.linalg.eigvals(sampled.closed_loop_matrix()), [0.0]])
    assert matched_distance(np.linalg.eigvals(loop), reference) < 1e-6


def test_rate_weight_rule_finds_the_smallest_weight_meeting_three_sigma():
    A, B, C = flutter_like_plant()
    sampled = lqg.DiscreteCompensator(lqg.design_lqg(A, B, C, measurement_noise_intensity=0.1), 0.1)

    def rate(rho):
        return sampled.command_rate_std(sampled.regulator(rho)[1])

    weights = np.logspace(-4, 2, 7)
    rates = [rate(rho) for rho in weights]
    assert np.all(np.diff(rates) < 0)   # the rule's bisection assumes it
    limit = 3.0 * rate(0.3)
    rho = lqg.rate_weight_for_limit(sampled, limit, sampled.Wd, sampled.Vd)
    assert rate(rho) <= limit / 3.0 < rate(rho / (1.0 + 2 * lqg.RATE_WEIGHT_RTOL))
    assert rho == pytest.approx(0.3, rel=2 * lqg.RATE_WEIGHT_RTOL)
    # a limit the paper LQG meets needs no rate weight
    assert lqg.rate_weight_for_limit(sampled, 3.01 * rate(None), sampled.Wd, sampled.Vd) is None
    # an unstable plant needs some command rate: a limit below it is refused in one line
    with pytest.raises(InputError, match="no rate weight up to"):
        lqg.rate_weight_for_limit(sampled, 1e-3 * rate(lqg.RATE_WEIGHT_MAX), sampled.Wd, sampled.Vd)


@pytest.fixture(scope="module")
def karpel_plain():
    scenario = Scenario(flap="plain", speed_ratio=1.1)
    return scenario_model(scenario), plant_speed(scenario)


def test_karpel_rate_aware_lqg_tends_to_the_paper_lqg(karpel_plain):
    # The closed loops with the full model at 1.1 v*_f: continuous (n + 1 poles more, one of
    # them off to -infinity) and sampled (rho = 0: the paper loop's poles and one at 0).
    model, v = karpel_plain
    A, B = model.state_matrices(v)
    C = model.measurement_matrix()
    plain = lqg.design(model, v, 0.1)
    assert plain.info["rate_weight"] is None
    reference = np.linalg.eigvals(plain.closed_loop_matrix(A, B, C))
    errors = []
    for rho in (1e-4, 1e-6):
        rate_aware = lqg.design(model, v, 0.1, rate_weight=rho)
        assert rate_aware.info["rate_weight"] == rho and rate_aware.n_states == plain.n_states + 1
        errors.append(matched_distance(without_fastest(np.linalg.eigvals(rate_aware.closed_loop_matrix(A, B, C))),
                                       reference))
    assert errors[1] < errors[0] and errors[1] < 1e-2, errors
    # Sampled, rho = 0: the same answers to a noise-like measurement record (the loop's poles
    # are not compared here: the non-minimal ARMA realization has clusters of nearly cancelled
    # aerodynamic poles, near 0.975 and 1e-3, whose eigenvalues move by ~3e-4 under rounding).
    sampled = lqg.DiscreteCompensator(plain.detail, 0.1)
    matrices = sampled.regulator(0.0)[1]
    plain_runner, rate_runner = runner(sampled.matrices), runner(matrices)
    ys = 1e-4 * np.random.default_rng(4).normal(size=(300, 3))
    plain_u = np.array([plain_runner.update(y) for y in ys])
    rate_u = np.array([rate_runner.update(y) for y in ys])
    np.testing.assert_allclose(rate_u, plain_u, rtol=1e-6, atol=1e-8 * np.abs(plain_u).max())


def test_predicted_command_rate_against_a_long_monte_carlo_run_of_the_plant():
    """The rule's Lyapunov prediction (design plant: the balanced ROM) against the RMS command
    rate of 30 s of the loop simulated with the truth plant (the identified ROM) and the
    wind-tunnel sensors, no actuator limits and no turbulence (the prediction has no gust):
    within 3 % (the sampling error of 30,000 correlated samples is about 1 %)."""
    scenario = Scenario(flap="plain", speed_ratio=1.1, duration_s=30.0, turbulence="none",
                        pitch_rate_deg_s=0.0, flap_rate_limit_deg_s=0.0, flap_angle_limit_deg=0.0, seed=3)
    controller = make_controller({"name": "lqg", "rate_limit_deg_s": 300.0}, scenario)
    info = controller.compensator.info
    assert info["rate_weight"] > 0 and info["predicted_rate_rms_deg_s"] == pytest.approx(100.0, rel=0.02)
    result = simulate(scenario, controller)
    settled = result.time_s[1:] > 0.5
    rate = np.diff(result.applied_command)[settled] / scenario.dt_s
    measured = np.degrees(np.sqrt(np.mean(rate ** 2)))
    assert measured == pytest.approx(info["predicted_rate_rms_deg_s"], rel=0.03)


def test_predicted_command_rate_with_white_loads_against_a_monte_carlo_run_of_the_design_plant(karpel_plain):
    """The load path of the prediction: white loads of 1e-8 s and the sensors driving the
    sampled design plant (balanced ROM) and the rate-aware recursion, 20,000 steps drawn here.
    (Not through `flutter_sim.plant.DiscretePlant`: its Van Loan process-noise covariance on the
    identified ROM's coordinates is off by ~6e-5 of its largest entry in the aerodynamic
    states, which the ~1e5 ARMA coefficients turn into ~4 times the rate.)"""
    from flutter_sim.plant import NoiseModel, WIND_TUNNEL_SENSOR_STD, covariance_factor
    model, v = karpel_plain
    noise = NoiseModel(load_intensity=1e-8, sensor_std=WIND_TUNNEL_SENSOR_STD)
    design = lqg.design(model, v, 0.1, noise=noise, rate_limit_deg_s=300.0)
    sampled = lqg.DiscreteCompensator(design.detail, 0.1)
    predicted = np.degrees(sampled.command_rate_std()) * model.params.omega_alpha
    assert predicted == pytest.approx(design.info["predicted_rate_rms_deg_s"], rel=1e-9)
    A_k, B_k, C_k, D_k = design.discrete
    w_factor, z_std = covariance_factor(sampled.Wd), np.sqrt(np.diag(sampled.Vd))
    rng = np.random.default_rng(0)
    x, s, previous, rates = np.zeros(sampled.Ad.shape[0]), np.zeros(A_k.shape[0]), 0.0, []
    for _ in range(20000):
        y = sampled.C @ x + z_std * rng.standard_normal(3)
        b = (C_k @ s + D_k @ y).item()
        s = A_k @ s + B_k @ y
        rates.append(b - previous)
        previous = b
        x = sampled.Ad @ x + sampled.Bd[:, 0] * b + w_factor @ rng.standard_normal(x.size)
    measured = np.degrees(np.sqrt(np.mean(np.square(rates[500:])))) / 1e-3
    assert measured == pytest.approx(predicted, rel=0.03)
