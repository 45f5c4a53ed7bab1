"""Sensors and gusts of the default scenario: the documented sensor levels, bias and
quantization, the Kalman filter assuming the plant's sensors, turbulence only with a gust
channel, a quiet scenario on exactly the old noise-free path, the gust entering through the
aerodynamics, seeding, and the closed loop's RMS reduction below flutter."""
import math

import numpy as np
import pytest

from flutter_sim import turbulence
from flutter_sim.errors import InputError
from flutter_sim.plant import (ENCODER_COUNT_RAD, WIND_TUNNEL_SENSOR_STD, DiscretePlant, PlantConfig)
from flutter_sim.scenario import (Scenario, build_plant, free_stream_speed, plant_config, plant_speed,
                                  scenario_model)
from flutter_controller.builtin import make_controller
from flutter_controller.simulation import simulate
from test_graph import read_bag, trajectory
from test_plant import QuasiSteadyModel


def rms(x):
    return float(np.sqrt(np.mean(np.square(x))))


def test_default_scenario_has_wind_tunnel_sensors_and_light_turbulence():
    scenario = Scenario()
    assert scenario.measurement_noise == pytest.approx(WIND_TUNNEL_SENSOR_STD)
    assert WIND_TUNNEL_SENSOR_STD == pytest.approx((25e-6, 2 * math.pi / 16384 / math.sqrt(12), 2 * math.pi / 16384 / math.sqrt(12)))
    assert (scenario.turbulence, scenario.turbulence_sigma_m_s, scenario.turbulence_scale_m) == (
        "dryden", pytest.approx(0.1 * 15 * 1852 / 3600), 304.8)
    assert Scenario(measurement_noise=1e-3).measurement_noise == (1e-3, 1e-3, 1e-3)


def test_turbulence_needs_a_gust_channel():
    assert Scenario(aero="possio", mach=0.5).turbulence == "none"
    assert Scenario().with_changes(aero="possio", mach=0.5).turbulence == "none"
    with pytest.raises(InputError, match="no gust input channel"):
        Scenario(aero="possio", mach=0.5, turbulence="dryden")
    with pytest.raises(InputError, match="no gust input channel"):
        Scenario(aero="possio", mach=0.5, gust_amplitude_m_s=3.0)
    with pytest.raises(InputError, match="turbulence"):
        Scenario(turbulence="severe")
    with pytest.raises(InputError, match="sensor_bias"):
        Scenario(sensor_bias=(1.0, 2.0))


def test_sensor_bias_and_quantization():
    model = QuasiSteadyModel()
    step = (1e-4, ENCODER_COUNT_RAD, ENCODER_COUNT_RAD)
    config = PlantConfig(sensor_bias=(2e-3, 1e-3, -1e-3), sensor_quantization=step,
                         pitch_rate_perturbation_rad_s=0.5, perturbation_step=0)
    plant = DiscretePlant(model, 0.3, config)
    exact = DiscretePlant(model, 0.3, PlantConfig(pitch_rate_perturbation_rad_s=0.5, perturbation_step=0))
    b = model.params.semichord
    for _ in range(200):
        y, y_exact = plant.measure(), exact.measure()
        reading = y * [b, 1, 1]
        np.testing.assert_allclose(reading / step, np.round(reading / step), atol=1e-9)  # on the grid
        assert np.all(np.abs(reading - (y_exact * [b, 1, 1] + [2e-3, 1e-3, -1e-3])) <= np.array(step) / 2 + 1e-15)
        plant.step(0.0)
        exact.step(0.0)
    # the filter counts the quantization as white noise of variance q^2 / 12
    np.testing.assert_allclose(np.diag(config.noise.measurement_covariance(model)),
                               (np.array(step) / [b, 1, 1]) ** 2 / 12)


def test_kalman_filter_assumes_the_plant_sensors_unless_told_otherwise():
    scenario = Scenario(speed=0.4, duration_s=0.1)
    model = scenario_model(scenario)
    controller = make_controller("lqg", scenario)
    plant_covariance = plant_config(scenario).noise.measurement_covariance(model)
    dt_tau = model.params.omega_alpha * scenario.dt_s
    np.testing.assert_allclose(_design_v(controller), plant_covariance * dt_tau, rtol=1e-12)
    quiet = make_controller("lqg", scenario.quiet())  # perfect sensors: the design's own level
    assert not np.allclose(_design_v(quiet), plant_covariance * dt_tau)
    told = make_controller({"name": "lqg", "noise": {"load_intensity": 1e-6, "sensor_std": 1e-3}}, scenario)
    np.testing.assert_allclose(_design_v(told), _design_v(quiet))


def _design_v(controller):
    return controller.compensator.detail.measurement_noise_intensity


def test_quiet_scenario_runs_exactly_the_old_noise_free_path():
    scenario = Scenario(speed_ratio=1.05, duration_s=0.4)
    quiet = scenario.quiet()
    plant = build_plant(quiet)
    assert plant.gust is None and plant.n_states == scenario_model(scenario).n_states
    old = DiscretePlant(scenario_model(scenario), plant_speed(scenario), PlantConfig(
        dt_s=1e-3, seed=0, pitch_rate_perturbation_rad_s=math.radians(5.0), perturbation_step=0))
    ours = simulate(quiet, make_controller("lqg", quiet))
    theirs = simulate(quiet, make_controller("lqg", quiet), plant=old)
    np.testing.assert_array_equal(ours.state, theirs.state)
    np.testing.assert_array_equal(ours.measurement, theirs.measurement)
    np.testing.assert_array_equal(ours.flap_command, theirs.flap_command)


def test_one_seed_one_run_and_the_gust_has_its_own_generator():
    scenario = Scenario(speed_ratio=0.9, duration_s=0.3, pitch_rate_deg_s=0.0, seed=7)
    first, second = (simulate(scenario, make_controller("none", scenario)) for _ in range(2))
    np.testing.assert_array_equal(first.state, second.state)
    np.testing.assert_array_equal(first.measurement, second.measurement)
    other = simulate(scenario.with_changes(seed=8), make_controller("none", scenario))
    assert not np.array_equal(first.state, other.state)
    # the sensor noise of a seed is the same with and without turbulence
    still = simulate(scenario.with_changes(turbulence="none"), make_controller("none", scenario))
    np.testing.assert_allclose(first.measurement - first.state[:, :3], still.measurement - still.state[:, :3],
                               atol=1e-15)


def test_discrete_gust_enters_through_the_aerodynamics():
    """A 1-cosine gust on the section at rest: the lift of the plant's gust channel rises with
    the gust and the section responds; nothing happens before the gust arrives."""
    scenario = Scenario(speed_ratio=0.8, duration_s=0.4, pitch_rate_deg_s=0.0, turbulence="none",
                        measurement_noise=0.0, gust_amplitude_m_s=5.0, gust_gradient_m=20.0, gust_start_s=0.1)
    plant = build_plant(scenario)
    speed = free_stream_speed(scenario)
    lift = []
    for _ in range(scenario.n_steps):
        plant.step(0.0)
        lift.append(plant.truth()["cl"])
    lift = np.array(lift)
    t = scenario.dt_s * np.arange(1, scenario.n_steps + 1)
    assert np.all(lift[t < 0.1] == 0.0)
    gust_peak = 0.1 + 20.0 / speed
    # quasi-steady scale of the peak lift: 2 pi U_ds / U, less the Kussner lag and the response
    assert 0.3 < lift.max() / (2 * np.pi * 5.0 / speed) < 1.2
    assert abs(t[np.argmax(lift)] - gust_peak) < 0.1


def test_closed_loop_below_flutter_reduces_the_rms_pitch():
    """Light Dryden turbulence and the wind-tunnel sensors at 0.95 v*_f (plain flap): the same
    gust record open and closed loop. The LQG with the structural state weight lowers the RMS
    pitch by about a third (README: the numbers per flap and state weight)."""
    scenario = Scenario(speed_ratio=0.95, duration_s=8.0, pitch_rate_deg_s=0.0)
    open_loop = simulate(scenario, make_controller("none", scenario))
    closed = simulate(scenario, make_controller({"name": "lqg", "state_weight": "structural"}, scenario))
    assert rms(closed.pitch) < 0.85 * rms(open_loop.pitch)


@pytest.mark.parametrize("flap", ["plain", "morph2", "morph3", "morph4"])
def test_default_lqg_respects_the_actuator_rate_limit_above_flutter(flap):
    """The default scenario (wind-tunnel sensors, light turbulence, 300 deg/s rate limit) at
    1.1 v*_f: the controller's LQG is rate-aware, the actuator clips under 1 % of its commands
    (3-sigma rule: about 0.3 %) and the loop decays (pitch peaks), in still air too; the
    paper's LQG (``rate_limit_deg_s: 0``) on the same plant has over 30 % clipped."""
    scenario = Scenario(flap=flap, speed_ratio=1.1, duration_s=1.0)
    controller = make_controller("lqg", scenario)
    assert controller.compensator.info["rate_weight"] > 0
    for run in (scenario, scenario.with_changes(turbulence="none")):
        plant = build_plant(run)
        metrics = simulate(run, controller, plant=plant).metrics()
        assert plant.limited_commands / run.n_steps < 0.01
        assert metrics.growth_rate_per_s < 0 and metrics.max_flap_deg < 2.0
    plant = build_plant(scenario)
    simulate(scenario, make_controller({"name": "lqg", "rate_limit_deg_s": 0}, scenario), plant=plant)
    assert plant.limited_commands / scenario.n_steps > 0.3


def test_lockstep_graph_with_turbulence_repeats_its_bytes_and_equals_the_offline_simulation(tmp_path):
    """Two one-shot lock-step graph runs of the default scenario (wind-tunnel sensors, light
    Dryden turbulence, actuator limits) with the rate-aware LQG and one seed: the same message
    bytes on every loop topic (but for the controller's GID, run-specific, in the
    controller_pinned event), and the bag equals the offline simulation exactly."""
    from flutter_controller.launcher import run_scenario
    scenario = Scenario(speed_ratio=1.1, duration_s=0.25, seed=5)
    assert scenario.turbulence == "dryden" and scenario.flap_rate_limit_deg_s > 0
    bags = []
    for label in ("first", "second"):
        summary = run_scenario(scenario, str(tmp_path / label), controller={"controller": "lqg"})
        assert summary["steps"] == scenario.n_steps and summary["missed_steps"] == 0
        bags.append(read_bag(summary["bag"]))
    for topic in ("/flutter/measurement", "/flutter/state", "/flutter/flap_command", "/flutter/events"):
        first, second = ([m.data for m, d in bag[topic] if getattr(d, "kind", "") != "controller_pinned"]
                         for bag in bags)
        assert sorted(first) == sorted(second), f"{topic}: message data differ between two runs with one seed"
    states, measurements, commands, steps = trajectory(bags[0])
    offline = simulate(scenario, make_controller("lqg", scenario))
    assert states.shape == offline.state.shape  # the gust channel's states are in the state messages
    np.testing.assert_array_equal(states, offline.state)
    np.testing.assert_array_equal(measurements, offline.measurement)
    assert steps == list(range(scenario.n_steps))
    np.testing.assert_array_equal(commands, offline.flap_command)
    assert np.any(offline.state[:, -1] != 0)  # the gust reached the plant
