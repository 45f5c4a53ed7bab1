"""Full-order plant on the Euler CFD source: G0 test grid (2,560 cells), Mach 0.5, transpiration.

References: the source's own whole-record `simulate` (the stepper must reproduce it sample by
sample, exactly), the stepper itself (a trial must not change what follows), the coupled
step's own fixed point (the default tolerance against a tight one), and the ROM plant built
from the same G0 source (open-loop rates within the ROM's held-out error). The ROM of this
source (about 40 s of CPU to train) and its steady flow come from the cache
(``$FLUTTER_CACHE_DIR``) when there. The large-amplitude and transonic runs are in
``scripts/full_plant_comparison.py euler`` (docs/validation/full_order.md).
"""
import math

import numpy as np
import pytest

from flutter_controller.builtin import make_controller
from flutter_controller.launcher import run_scenario
from flutter_controller.simulation import simulate
from flutter_sim.aero.euler_stepping import EulerStepper
from flutter_sim.aero.source import Motion
from flutter_sim.aero.stepping import AeroStepper
from flutter_sim.errors import InputError
from flutter_sim.full_plant import FullOrderPlant, aerodynamic_step
from flutter_sim.rom import training_source
from flutter_sim.scenario import (Scenario, open_loop_flutter, plant_config, plant_speed, scenario_model,
                                  scenario_parameters, source_options)

from test_graph import trajectory, read_bag

EULER_G0 = Scenario(aero="euler", mach=0.5, aero_grid="G0", flap="plain").quiet()


@pytest.fixture(scope="module")
def source():
    return training_source(scenario_parameters(EULER_G0), "plain", 0.5, "euler", grid="G0", progress=False)


def _smooth_motion(n, ds):
    """Pitch, plunge and flap ramps (sin^2 over n ds, from rest), amplitudes 1e-3."""
    s = ds * np.arange(n)
    length = ds * (n - 1)
    phase = math.pi * s / length
    shape = np.sin(phase) ** 2
    slope = math.pi / length * np.sin(2 * phase)
    amplitude = np.array([1e-3, 2e-3, -3e-3])
    return Motion(ds, shape[:, None] * amplitude, slope[:, None] * amplitude)


def test_euler_stepper_reproduces_the_sources_whole_record_simulation(source):
    motion = _smooth_motion(25, source.ds)
    stepper = EulerStepper(source, source.ds)
    assert isinstance(stepper, AeroStepper)
    assert np.array_equal(stepper.step_motion(motion), source.simulate(motion))
    with pytest.raises(InputError, match="at rest at its first sample"):
        stepper.step_motion(Motion(source.ds, motion.displacement[5:], motion.rate[5:]))


def test_trial_leaves_the_flow_alone_and_a_commit_to_its_end_reuses_it(source):
    """The same ends committed with and without trials between: the same loads, bit for bit,
    including a commit to the last trial's end (which restores that trial's flow)."""
    stepper = EulerStepper(source, 0.29)
    rng = np.random.default_rng(4)
    ends = np.vstack([np.zeros(6), 1e-3 * np.cumsum(rng.standard_normal((6, 6)), axis=0)])
    plain = [stepper.commit(a, b) for a, b in zip(ends[:-1], ends[1:])]
    stepper.reset()
    with_trials = []
    for index, (a, b) in enumerate(zip(ends[:-1], ends[1:])):
        for _ in range(2):
            stepper.trial(a, b + 1e-4 * rng.standard_normal(6))
        if index % 2:
            assert np.array_equal(stepper.trial(a, b), plain[index])
        with_trials.append(stepper.commit(a, b))
    assert np.array_equal(np.array(with_trials), np.array(plain))


def test_finite_difference_jacobian_predicts_the_step_at_small_amplitude(source):
    """Transpiration at 1e-3: a trial's loads move with its end point as the Jacobian (taken
    at the first sample) says, 5 steps into a motion, within 0.5 % of the change."""
    stepper = EulerStepper(source, 0.29)
    jacobian = stepper.load_jacobian()
    assert jacobian.shape == (3, 6)
    assert np.all(np.abs(jacobian[:, 0]) < 1e-9 * np.abs(jacobian).max())   # plunge displacement: no load
    rng = np.random.default_rng(5)
    start = np.zeros(6)
    for _ in range(5):
        end = start + 3e-4 * rng.standard_normal(6)
        stepper.commit(start, end)
        start = end
    end = start + 3e-4 * rng.standard_normal(6)
    moved = end + 1e-4 * rng.standard_normal(6)
    change = stepper.trial(start, moved) - stepper.trial(start, end)
    assert np.max(np.abs(change - jacobian @ (moved - end))) <= 5e-3 * np.max(np.abs(change))


def test_coupled_step_converges_in_a_few_passes_to_its_fixed_point():
    """At 1.05 v*_f, 25 loop steps after a pitch-rate kick: two or three passes (trial runs) per
    step with the stepper's tolerance; against a tight tolerance (1e-12: four passes) every state
    entry differs by under 1e-4 of its size (measured 2e-5 at most, in the flap entries; the
    Newton iteration contracts by about 1e-4 per pass), far inside the ROM's 0.66 % error."""
    scenario = EULER_G0.with_changes(plant="full", speed_ratio=1.05, duration_s=0.025)
    model, v_star, config = scenario_model(scenario), plant_speed(scenario), plant_config(scenario)
    source = training_source(model.params, "plain", 0.5, "euler", grid="G0", progress=False)
    stepper = EulerStepper(source, aerodynamic_step(model.params, v_star, config.dt_s))
    runs = {}
    for tolerance in (stepper.coupling_tolerance, 1e-12):
        stepper.coupling_tolerance = tolerance
        plant = FullOrderPlant(model, v_star, stepper, config)
        states, passes = [], []
        for _ in range(scenario.n_steps):
            plant.step(0.0)
            states.append(plant.state.copy())
            passes.append(plant.iterations)
        runs[tolerance] = np.array(states), passes
    (default_states, default_passes), (tight_states, tight_passes) = runs.values()
    assert max(default_passes) <= 3 and max(tight_passes) <= 6, (default_passes, tight_passes)
    size = np.max(np.abs(tight_states), axis=0)
    assert np.all(np.max(np.abs(default_states - tight_states), axis=0) <= 1e-4 * size)


def _rate(result):
    """Growth rate [1/s] of the pitch peaks after 0.05 s."""
    pitch, t = result.pitch, result.time_s
    peaks = [k for k in range(1, pitch.size - 1)
             if pitch[k] > pitch[k - 1] and pitch[k] >= pitch[k + 1] and t[k] > 0.05]
    assert len(peaks) >= 3
    return np.polyfit(t[peaks], np.log(pitch[peaks]), 1)[0]


@pytest.mark.parametrize("speed_ratio", [0.9, 1.05])
def test_full_euler_plant_agrees_with_its_rom_plant_open_loop(speed_ratio):
    """0.4 s after the 5 deg/s pitch-rate kick, open loop, below and above v*_f of the G0 ROM:
    the growth rates differ by less than the ROM's largest held-out NRMSE times omega_f (a
    relative load error e moves the roots by about e |lambda|), and the pitch histories by less
    than that rate gap would give over the record (yardstick x duration x peak). Measured:
    rate gaps 0.30 / 0.11 1/s (0.9 / 1.05 v*_f) against 0.42; pitch differences 0.9 / 6.8 % of
    the peak against 17 %."""
    base = EULER_G0.with_changes(speed_ratio=speed_ratio, duration_s=0.4)
    model, flutter = scenario_model(base), open_loop_flutter(base)
    yardstick = float(np.max(model.rom.validation_nrmse)) * flutter.frequency_ratio * model.params.omega_alpha
    assert 1e-3 < yardstick / (flutter.frequency_ratio * model.params.omega_alpha) < 0.02
    results = {kind: simulate(base.with_changes(plant=kind), make_controller("none", base)) for kind in ("rom", "full")}
    rom_rate, full_rate = _rate(results["rom"]), _rate(results["full"])
    assert (rom_rate > 0) == (full_rate > 0) == (speed_ratio > 1)
    assert abs(full_rate - rom_rate) <= yardstick, (rom_rate, full_rate, yardstick)
    peak = np.max(np.abs(results["rom"].pitch))
    assert np.max(np.abs(results["full"].pitch - results["rom"].pitch)) <= yardstick * base.duration_s * peak


def test_lockstep_bag_of_the_full_euler_plant_equals_the_offline_simulation(tmp_path):
    scenario = EULER_G0.with_changes(plant="full", speed_ratio=1.05, duration_s=0.03)
    summary = run_scenario(scenario, str(tmp_path / "bag"), plant={"mode": "lockstep"},
                           controller={"controller": "lqg"})
    assert summary["steps"] == scenario.n_steps and summary["missed_steps"] == 0
    states, measurements, commands, _ = trajectory(read_bag(summary["bag"]))
    offline = simulate(scenario, make_controller("lqg", scenario))
    assert states.shape == offline.state.shape == (scenario.n_steps, 9)
    assert np.array_equal(states, offline.state)
    assert np.array_equal(measurements, offline.measurement)
    assert np.array_equal(commands, offline.flap_command)


def test_aero_grid_is_for_the_euler_source_only():
    with pytest.raises(InputError, match="aero_grid applies to the euler source only"):
        Scenario(aero_grid="G0")
    with pytest.raises(InputError, match="unknown grid 'G9'"):
        Scenario(aero="euler", mach=0.5, aero_grid="G9")


def test_aero_motion_is_for_the_euler_source_only_and_reaches_the_source():
    with pytest.raises(InputError, match="aero_motion applies to the euler source only"):
        Scenario(aero_motion="ale")
    with pytest.raises(InputError, match="unknown motion mode 'rigid'"):
        Scenario(aero="euler", mach=0.5, aero_motion="rigid")
    scenario = Scenario(aero="euler", mach=0.5, aero_grid="G0", aero_motion="ale")
    assert source_options(scenario) == {"grid": "G0", "motion": "ale"}
    assert source_options(Scenario(aero="euler", mach=0.5)) == {}
    assert Scenario.from_mapping({"aero": "euler", "mach": 0.5, "aero_motion": "ale"}, "test").aero_motion == "ale"
