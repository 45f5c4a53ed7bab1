"""The compensator cache of the controllers (issue 11): a cold and a warm start give the same
bits as the design itself, a warm start designs nothing, the key holds everything a design
depends on, a corrupt file is one line naming it, and a model it cannot key is designed as before."""
import dataclasses

import numpy as np
import pytest

from flutter_sim.errors import InputError
from flutter_sim.scenario import Scenario, plant_config, scenario_model
from flutter_controller import design_cache, designs
from flutter_controller.builtin import make_controller, plant_sensor_noise
from flutter_controller.interface import ControllerContext
from test_plant import QuasiSteadyModel

SCENARIO = Scenario()


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    """A private cache directory and the compensator a cold start stored there."""
    directory = str(tmp_path_factory.mktemp("compensator"))
    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(design_cache, "cache_dir", lambda: directory)
        cold = make_controller("lqg", SCENARIO).compensator
    return directory, cold


def lqg_options(context):
    """The options `builtin.LQGController` gives the LQG design for the scenario."""
    return {"noise": plant_sensor_noise(context.scenario),
            "rate_limit_deg_s": context.scenario.flap_rate_limit_deg_s,
            "rate_noise": plant_config(context.scenario).noise}


def forms(compensator):
    return [m for form in (compensator.continuous, compensator.discrete) for m in form]


def test_cold_and_warm_starts_give_the_bits_of_the_design_and_a_warm_start_designs_nothing(cache, monkeypatch):
    directory, cold = cache
    monkeypatch.setattr(design_cache, "cache_dir", lambda: directory)
    context = ControllerContext.from_scenario(SCENARIO)
    direct = designs.design("lqg", context.model, context.v_star, context.dt_tau, **lqg_options(context))

    design = designs.design

    def no_design(*args, **kwargs):
        raise AssertionError("a warm start designed")

    monkeypatch.setattr(designs, "design", no_design)
    warm = make_controller("lqg", SCENARIO).compensator
    for a, b, c in zip(forms(direct), forms(cold), forms(warm)):
        assert a.shape == b.shape == c.shape and a.size
        assert a.tobytes() == b.tobytes() == c.tobytes()
    assert (warm.outputs, warm.design_speed, warm.dt) == (direct.outputs, direct.design_speed, direct.dt)
    assert warm.info == cold.info and warm.info["rate_weight"] == pytest.approx(direct.info["rate_weight"])
    monkeypatch.setattr(designs, "design", design)   # the detail, not stored, is designed when asked for
    assert warm.detail.rate_weight == direct.detail.rate_weight


def test_the_key_changes_with_every_input_of_a_design():
    context = ControllerContext.from_scenario(SCENARIO)
    model, options = context.model, lqg_options(context)

    def path(name="lqg", model=model, v_star=context.v_star, dt=context.dt_tau, outputs=("plunge", "pitch", "flap"),
             **changes):
        return design_cache.cache_path(design_cache.design_key(name, model, v_star, dt, outputs, {**options, **changes}))

    other_section = type(model)(dataclasses.replace(model.params, mu=model.params.mu * 1.01), model.rom)
    variants = [path(), path(name="hinf"), path(model=other_section), path(v_star=context.v_star * 1.001),
                path(dt=context.dt_tau * 2), path(outputs=("pitch", "flap")), path(rate_limit_deg_s=100.0),
                path(noise=dataclasses.replace(options["noise"], load_intensity=2.0))]
    assert len(set(variants)) == len(variants)
    assert path() == path()   # and it is a function of the inputs only


def test_a_corrupt_cache_file_is_one_line_naming_it(cache, monkeypatch, tmp_path):
    directory, _ = cache
    monkeypatch.setattr(design_cache, "cache_dir", lambda: str(tmp_path))
    context = ControllerContext.from_scenario(SCENARIO)
    key = design_cache.design_key("lqg", context.model, context.v_star, context.dt_tau,
                                  ("plunge", "pitch", "flap"), lqg_options(context))
    path = design_cache.cache_path(key)
    with open(path, "wb") as stream:
        stream.write(b"not an npz")
    with pytest.raises(InputError) as error:
        make_controller("lqg", SCENARIO)
    assert path in str(error.value) and "\n" not in str(error.value)


def test_a_model_without_a_cacheable_rom_is_designed_without_the_cache(tmp_path):
    model = QuasiSteadyModel()
    assert design_cache.design_key("pd", model, 1.0, 0.01, ("pitch", "flap"), {}) is None
    compensator = design_cache.cached_design("none", model, 1.0, 0.01, directory=str(tmp_path))
    assert compensator.name == "none" and not list(tmp_path.iterdir())
