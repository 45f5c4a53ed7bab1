"""EulerSource: the TrainingSource contract, settings, bad input; the cfd CLI's errors."""
import json
import os

import numpy as np
import pytest

from flutter_sim.aero.euler import EulerSource as ExportedSource
from flutter_sim.aero.euler.harmonic import first_harmonic, harmonic_motion
from flutter_sim.aero.euler.source import EulerSource
from flutter_sim.aero.source import Motion, TrainingSource
from flutter_sim.errors import InputError
from flutter_controller.cli.main import main


@pytest.fixture(autouse=True)
def _private_cache(tmp_path, monkeypatch):
    monkeypatch.setenv("FLUTTER_CACHE_DIR", str(tmp_path))


def test_contract_and_settings():
    source = EulerSource.for_section(-0.4, 0.6, 2, 0.5, grid="G1", motion="ale")
    assert ExportedSource is EulerSource
    assert isinstance(source, TrainingSource)
    assert EulerSource.NAME == "euler" and EulerSource.MACH_RANGE == (0.2, 0.9)
    settings = source.settings()
    assert settings["source"] == "euler" and settings["grid"] == "G1" and settings["motion"] == "ale"
    assert settings["mach"] == 0.5 and settings["flap_order"] == 2 and settings["ds"] == source.ds
    assert {"scheme", "dual_time", "steady", "version"} <= set(settings)
    json.dumps(settings)
    assert EulerSource(-0.4, 0.6, 2, 0.5, grid="G2").settings() != settings
    # the ALE mesh motion keys ALE results only
    assert settings["ale_mesh"] >= 2
    assert "ale_mesh" not in EulerSource.for_section(-0.4, 0.6, 2, 0.5, grid="G1").settings()


def test_a_cached_flow_comes_back_with_the_scheme_it_converged_with():
    # as_dict() leaves multigrid_levels out when it is 1; the cache must not read that as the default
    from flutter_sim.aero.euler.solver import SchemeSettings
    from flutter_sim.aero.euler.source import steady_flow
    single = SchemeSettings(multigrid_levels=1)
    computed, _ = steady_flow("G0", 0.5, 0.0, single, max_iterations=40)
    cached, _ = steady_flow("G0", 0.5, 0.0, single, max_iterations=40)
    assert computed.scheme == cached.scheme == single
    np.testing.assert_array_equal(cached.w, computed.w)
    # the motion runs with the source's own scheme
    assert EulerSource(-0.4, 0.6, 1, 0.5, grid="G0", scheme=single).base_flow().scheme == single


@pytest.mark.parametrize("kwargs, fragment", [
    ({"mach": 0.95}, "mach must be in [0.2, 0.9]"),
    ({"mach": 0.1}, "mach must be in [0.2, 0.9]"),
    ({"grid": "G4"}, "unknown grid 'G4'"),
    ({"motion": "rigid"}, "unknown motion mode 'rigid'"),
    ({"ds": -1.0}, "ds must be positive"),
])
def test_bad_input(kwargs, fragment):
    arguments = dict(a=-0.4, c=0.6, flap_order=1, mach=0.5)
    arguments.update(kwargs)
    with pytest.raises(InputError) as info:
        EulerSource(**arguments)
    assert fragment in str(info.value) and "\n" not in str(info.value)


def test_wrong_motion_step():
    source = EulerSource(-0.4, 0.6, 1, 0.5, grid="G0")
    motion = Motion(ds=0.1, displacement=np.zeros((3, 3)), rate=np.zeros((3, 3)))
    with pytest.raises(InputError, match="does not match"):
        source.simulate(motion)


def test_simulate_a_short_plunge_from_rest():
    """Rest gives zero loads; a downward plunge velocity (h positive down) gives upward lift."""
    source = EulerSource(-0.4, 0.6, 1, 0.5, grid="G0", progress=False)
    n = 12
    rate = np.zeros((n, 3))
    rate[3:, 0] = 1e-3
    displacement = np.cumsum(rate, axis=0) * source.ds
    loads = source.simulate(Motion(source.ds, displacement, rate))
    assert loads.shape == (n, 3)
    assert np.abs(loads[:3]).max() < 1e-7
    assert loads[-1, 0] > 0.0 and np.all(np.isfinite(loads))


def _pitch_then_flap(ds, n=30, flap_start=20):
    """Pitch pulse first, the flap moving only from sample `flap_start` (as the 3211 record)."""
    rate = np.zeros((n, 3))
    rate[2:8, 1] = 2e-3
    rate[flap_start:flap_start + 6, 2] = 4e-3
    return Motion(ds, np.cumsum(rate, axis=0) * ds, rate)


@pytest.mark.parametrize("motion_mode", ["transpiration", "ale"])
def test_a_flap_free_prefix_is_shared_between_flaps_bit_for_bit(tmp_path, monkeypatch, motion_mode):
    from flutter_sim.aero.euler.unsteady import UnsteadyRun
    steps = []
    original_step = UnsteadyRun.step
    monkeypatch.setattr(UnsteadyRun, "step", lambda run, xi, rate: steps.append(1) or original_step(run, xi, rate))
    plain = EulerSource(-0.4, 0.6, 1, 0.5, grid="G0", motion=motion_mode, progress=False)
    motion = _pitch_then_flap(plain.ds)
    plain_loads = plain.simulate(motion)
    # another flap kind and hinge
    morph = EulerSource(-0.4, 0.5, 3, 0.5, grid="G0", motion=motion_mode, progress=False)
    inputs = np.hstack([motion.displacement, motion.rate])
    path = morph.shared_prefix_file(motion)
    assert morph._shared_prefix_steps(inputs) == 20 and path == morph.shared_prefix_path(inputs[:20])[1]
    assert path == plain.shared_prefix_file(motion) and os.path.exists(path)
    other_mode = {"transpiration": "ale", "ale": "transpiration"}[motion_mode]
    assert EulerSource(-0.4, 0.6, 1, 0.5, grid="G0", motion=other_mode).shared_prefix_file(motion) != path
    steps.clear()
    resumed = morph.simulate(motion)
    assert len(steps) == 10 and len(morph.last_run.inner_counts) == 30
    os.unlink(path)
    steps.clear()
    from_rest = morph.simulate(motion)
    assert len(steps) == 30
    np.testing.assert_array_equal(resumed, from_rest)
    # the flap-free part differs between the flaps in C_beta only; afterwards in all loads
    np.testing.assert_array_equal(resumed[:20, :2], plain_loads[:20, :2])
    assert np.abs(resumed[:20, 2] - plain_loads[:20, 2]).max() > 0
    assert np.abs(resumed[20:] - plain_loads[20:]).min() > 0
    # another elastic axis moves the pitch motion's flow: its own prefix
    assert EulerSource(-0.3, 0.6, 1, 0.5, grid="G0", motion=motion_mode).shared_prefix_path(inputs[:20])[1] != path
    # a damaged prefix file is recomputed (and replaced), not trusted
    with open(path, "r+b") as handle:
        handle.truncate(os.path.getsize(path) // 2)
    steps.clear()
    np.testing.assert_array_equal(morph.simulate(motion), from_rest)
    assert len(steps) == 30


def test_which_motions_share_a_prefix():
    source = EulerSource(-0.4, 0.6, 1, 0.5, grid="G0")
    inputs = np.zeros((100, 6))
    inputs[40:, 2] = 1e-3
    assert source._shared_prefix_steps(inputs) == 40
    inputs[5, 5] = 1e-3   # a flap rate alone counts as motion
    assert source._shared_prefix_steps(inputs) == 0   # 5 steps: under a tenth of the record


def test_first_harmonic_fit():
    motion = harmonic_motion(0.2, 0.3, "pitch", 0.01, periods=2)
    k, s = 0.3, motion.s
    loads = np.column_stack([0.2 + 3.0 * np.cos(k * s + 0.4), np.sin(k * s)])
    h = first_harmonic(s, loads, k, s[-1] - 2 * np.pi / k)
    np.testing.assert_allclose(h, [3.0 * np.exp(0.4j), -1j], atol=1e-12)


@pytest.mark.parametrize("argv, fragment", [
    (["steady", "--mach", "0.5", "--grid", "G9"], "unknown grid 'G9'"),
    (["steady", "--mach", "1.2"], "mach must be in [0.2, 0.9]"),
    (["steady", "--mach", "fast"], "--mach must be a number"),
    (["harmonic", "--mach", "0.5", "--k", "0.1", "--dof", "flap", "--flap", "wing"], "unknown flap kind"),
])
def test_cli_bad_input_exit_2_with_one_line(capsys, argv, fragment):
    assert main(["cfd", *argv]) == 2
    err = capsys.readouterr().err
    assert fragment in err and err.count("\n") == 1


def test_cli_steady_json(capsys):
    assert main(["cfd", "steady", "--mach", "0.5", "--alpha", "1.25", "--grid", "G0", "--max-iterations", "300",
                 "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert {"cl", "cd", "cm", "cells", "residual_drop"} <= set(result)
    assert result["cells"] == 2560 and 0.1 < result["cl"] < 0.25 and result["residual_drop"] < 1.0
