"""Built-in controllers and make_controller spec resolution."""
import math

import control
import numpy as np
import pytest

from flutter_sim.errors import InputError
from flutter_sim.scenario import Scenario
from flutter_controller import builtin, lqg
from flutter_controller.interface import Controller, ControllerContext
from test_plant import QuasiSteadyModel


class EchoPitch(Controller):
    """A user controller for the dotted-path and entry-point tests: beta_c = gain * alpha."""

    name = "echo"

    def __init__(self, context, gain=1.0):
        self.context, self.gain = context, gain

    def reset(self):
        pass

    def on_measurement(self, step, y):
        return self.gain * y[1]


@pytest.fixture(scope="module")
def context():
    scenario = Scenario(speed=0.4, dt_s=1e-3)
    return ControllerContext(scenario, QuasiSteadyModel(), 0.4)


@pytest.mark.parametrize("options", [{"rate_limit_deg_s": 0}, {"rate_weight": 1.0}])
def test_lqg_controller_runs_the_discrete_compensator_recursion(context, options):
    # the paper's LQG, and the rate-aware one with a fixed rate weight (its command is a state)
    controller = builtin.LQGController(context, **options)
    assert controller.design_speed == 0.4
    rng = np.random.default_rng(0)
    y = 1e-3 * rng.standard_normal((200, 3))
    controller.reset()
    ours = np.array([controller.on_measurement(k, y[k]) for k in range(200)])
    # Reference: python-control's simulation of the compensator as a discrete system.
    response = control.forced_response(controller.compensator.state_space(discrete=True), U=y.T)
    np.testing.assert_allclose(ours, np.ravel(response.outputs), rtol=1e-9, atol=1e-15)
    if "rate_weight" in options:
        assert controller.compensator.n_states == context.model.n_states + 1
        return
    # Without a ROM the paper's coordinates are the model's own: Q = 10 E, R = 1.
    A, B = context.model.state_matrices(0.4)
    np.testing.assert_allclose(controller.compensator.detail.lqr_gain, lqg.lqr_gain(A, B, 10.0, 1.0)[0])


def test_pitch_rate_controller_differentiates_a_ramp(context):
    controller = builtin.PitchRateController(context, gain=0.7, cutoff=20.0)
    slope = 0.01  # d alpha / d tau
    commands = [controller.on_measurement(k, np.array([0.0, slope * k * context.dt_tau, 0.0]))
                for k in range(3000)]
    # The filtered derivative of a ramp settles on its slope (time constant 1/20 tau).
    assert commands[-1] == pytest.approx(0.7 * slope, rel=1e-6)
    controller.reset()
    assert controller.on_measurement(0, np.zeros(3)) == 0.0


def test_none_controller_is_open_loop(context):
    assert builtin.NoController(context).on_measurement(5, np.ones(3)) == 0.0


def test_make_controller_resolves_names_paths_and_entry_points(monkeypatch, context):
    monkeypatch.setattr(ControllerContext, "from_scenario", classmethod(lambda cls, s: context))
    scenario = context.scenario
    assert isinstance(builtin.make_controller("none", scenario), builtin.NoController)
    velocity = builtin.make_controller({"name": "velocity", "gain": 2.0}, scenario)
    assert velocity.gain == 2.0 and velocity.name == "velocity"
    user = builtin.make_controller({"name": "test_builtin:EchoPitch", "gain": 3.0}, scenario)
    assert user.on_measurement(0, np.array([0.0, 0.5, 0.0])) == 1.5

    class FakeEntryPoint:
        def load(self):
            return EchoPitch

    monkeypatch.setattr(builtin, "entry_points",
                        lambda group, name: [FakeEntryPoint()] if (group, name) == (builtin.ENTRY_POINT_GROUP, "echo") else [])
    assert isinstance(builtin.make_controller("echo", scenario), EchoPitch)


@pytest.mark.parametrize("spec, match", [
    ("pid", "unknown controller 'pid'"),
    ("no_such_module_xyz:Thing", "cannot import"),
    ("math:Nothing", "has no 'Nothing'"),
    ("math:sqrt", "not a subclass"),
    ({"name": "velocity", "gian": 1.0}, "bad options"),
    ({"gain": 1.0}, "mapping with a 'name'"),
    ({"name": "lqg", "design_speed": 0.4, "design_speed_ratio": 1.0}, "not both"),
    ({"name": "lqg", "q": -1.0}, "state weight"),
    ({"name": "velocity", "cutoff": 0.0}, "cutoff positive"),
])
def test_bad_specs_raise_input_error(monkeypatch, context, spec, match):
    monkeypatch.setattr(ControllerContext, "from_scenario", classmethod(lambda cls, s: context))
    with pytest.raises(InputError, match=match):
        builtin.make_controller(spec, context.scenario)
