"""The design registry and the controller-neutral compensator: every design returns a
`LinearCompensator` whose discrete form the built-in controllers run; the PD rule."""
import numpy as np
import pytest

from flutter_controller import builtin, designs, pd
from flutter_controller.compensator import LinearCompensator
from flutter_controller.interface import ControllerContext
from flutter_sim.errors import InputError
from flutter_sim.scenario import Scenario
from test_plant import QuasiSteadyModel

V = 0.45  # above the quasi-steady model's flutter speed (0.43)


@pytest.fixture(scope="module")
def model():
    return QuasiSteadyModel()


@pytest.mark.parametrize("name", ["lqg", "pd", "none"])
def test_every_design_returns_a_compensator_that_the_builtin_controller_runs(model, name):
    dt = designs.default_dt(model)
    compensator = designs.design(name, model, V, dt)
    assert isinstance(compensator, LinearCompensator) and compensator.name == name and compensator.dt == dt
    context = ControllerContext(Scenario(speed=V), model, V)
    controller = builtin.BUILTIN_CONTROLLERS[name](context)
    rng = np.random.default_rng(1)
    y = 1e-3 * rng.standard_normal((50, 3))
    controller.reset()
    ours = [controller.on_measurement(k, y[k]) for k in range(50)]
    # The recursion u_k = C x_k + D y_k, x_{k+1} = A x_k + B y_k on the compensator's outputs.
    A, B, C, D = controller.compensator.discrete
    index = [("plunge", "pitch", "flap").index(o) for o in controller.compensator.outputs]
    x = np.zeros(A.shape[0])
    expected = []
    for k in range(50):
        expected.append((C @ x + D @ y[k, index]).item())
        x = A @ x + B @ y[k, index]
    np.testing.assert_allclose(ours, expected, rtol=1e-12, atol=1e-18)
    if name != "none":
        A_p, B_p = model.state_matrices(V)
        loop = compensator.closed_loop_matrix(A_p, B_p, model.measurement_matrix(compensator.outputs))
        assert np.max(np.linalg.eigvals(loop).real) < 0, f"{name} does not stabilise the plant at its design speed"


def test_pd_rule_finds_the_best_gains_of_its_grid(model):
    dt = designs.default_dt(model)
    compensator = designs.design("pd", model, V, dt)
    gains, rate = compensator.info["gains"], compensator.info["worst_decay_rate"]
    assert rate < 0
    # No grid point of the rule's search decays faster than the tuned gains.
    from flutter_sim.plant import zoh_discretize
    A_d, B_d = zoh_discretize(*pd._plant(model, V), dt)
    C = model.measurement_matrix(pd.PD_OUTPUTS)
    for k_alpha in pd.GAIN_GRIDS["pitch"][::4]:
        for k_beta in pd.GAIN_GRIDS["flap"][::4]:
            other = LinearCompensator.from_continuous("pd", pd.PD_OUTPUTS, V, dt, *pd.rate_feedback([k_alpha, k_beta], pd.DEFAULT_CUTOFF))
            radius = np.max(np.abs(np.linalg.eigvals(other.discrete_closed_loop_matrix(A_d, B_d, C))))
            assert np.log(radius) / dt >= rate - 1e-9
    fixed = designs.design("pd", model, V, dt, gains=gains)
    np.testing.assert_allclose(fixed.continuous[2], compensator.continuous[2])


def test_registry_rejects_unknown_designs_and_options(model):
    with pytest.raises(InputError, match="unknown design 'pid'"):
        designs.design("pid", model, V, 0.1)
    with pytest.raises(InputError, match="bad options"):
        designs.design("pd", model, V, 0.1, q=3.0)
    with pytest.raises(InputError, match="pd: gains must be 2"):
        designs.design("pd", model, V, 0.1, gains=[1.0])


def test_lqg_can_assume_the_scenarios_own_noise(model):
    # noise="scenario": the Kalman filter's W and V are the plant's (same NoiseModel, same units).
    from flutter_sim.scenario import plant_config
    # (no rate limit: with this much noise no rate weight meets the 3-sigma rule at 300 deg/s)
    scenario = Scenario(speed=V, process_noise=1e-5, measurement_noise=2e-3, flap_rate_limit_deg_s=0)
    context = ControllerContext(scenario, model, V)
    controller = builtin.LQGController(context, noise="scenario")
    noise = plant_config(scenario).noise
    design = controller.compensator.detail
    np.testing.assert_allclose(design.process_noise_intensity, noise.process_intensity(model, V))
    np.testing.assert_allclose(design.measurement_noise_intensity, noise.measurement_covariance(model) * context.dt_tau)
