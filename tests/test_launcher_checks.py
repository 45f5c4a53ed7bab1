"""Checks the launcher makes before any process starts (issue 12): the bag directory; and what
the command line costs before it starts them (issue 11: no scipy, python-control or rclpy)."""
import contextlib
import json
import os
import subprocess
import sys
import textwrap

import pytest

from flutter_controller.launcher import BAG_BYTES_PER_STEP, check_bag_directory
from flutter_sim.errors import InputError


@contextlib.contextmanager
def tmpfs(path, size, read_only=False):
    """A small tmpfs at `path` (needs root and mount(8)); skips the test where it cannot mount."""
    os.makedirs(path)
    options = f"size={size}" + (",ro" if read_only else "")
    if subprocess.run(["mount", "-t", "tmpfs", "-o", options, "tmpfs", str(path)], capture_output=True).returncode:
        pytest.skip("cannot mount a tmpfs here (not root?)")
    try:
        yield path
    finally:
        subprocess.run(["umount", str(path)], check=True)


def test_a_bag_directory_that_can_be_made_with_room_passes(tmp_path):
    check_bag_directory(str(tmp_path / "new" / "bag"), 1000)   # missing parents are created later


@pytest.mark.parametrize("make, message", [
    (lambda root: (root / "bag").mkdir(), "already exists"),
    (lambda root: (root / "file").write_text(""), "is not a directory"),
])
def test_unusable_bag_paths_are_one_line(tmp_path, make, message):
    make(tmp_path)
    target = tmp_path / "bag" if "exists" in message else tmp_path / "file" / "bag"
    with pytest.raises(InputError, match=message) as error:
        check_bag_directory(str(target), 10)
    assert "\n" not in str(error.value)


def test_a_read_only_file_system_is_refused_before_the_run(tmp_path):
    with tmpfs(tmp_path / "ro", "1m", read_only=True) as mount:
        with pytest.raises(InputError, match="is not writable"):
            check_bag_directory(str(mount / "bag"), 10)


def test_too_little_free_space_for_the_planned_steps_is_refused(tmp_path):
    with tmpfs(tmp_path / "small", "64k") as mount:
        fits = 64 * 1024 // (2 * BAG_BYTES_PER_STEP) - 1
        check_bag_directory(str(mount / "bag"), fits)
        with pytest.raises(InputError, match=r"bytes free on .* the run needs about"):
            check_bag_directory(str(mount / "bag"), 10_000)


def test_launch_refuses_a_bag_under_a_file_with_one_line_and_starts_nothing(tmp_path, capsys):
    from flutter_controller.cli.main import main

    (tmp_path / "file").write_text("")
    assert main(["launch", "--duration", "0.1", "--bag", str(tmp_path / "file" / "bag")]) == 2
    stderr = capsys.readouterr().err
    assert stderr.count("\n") == 1 and "is not a directory" in stderr, stderr


def test_a_disk_that_fills_up_mid_run_ends_it_with_one_line_and_repair_recovers_the_written_chunks(tmp_path):
    from mcap.reader import make_reader

    from flutter_controller.launcher import run_graph, run_parameters
    from flutter_sim.bag.repair import repair_bag
    from flutter_sim.errors import RunFailed
    from flutter_sim.scenario import Scenario

    # 2000 steps (about 1 MB before chunk compression) on a 200 kB disk: the first chunks fit.
    scenario = Scenario(speed_ratio=1.15, duration_s=2.0)
    with tmpfs(tmp_path / "small", "200k") as mount:
        bag = str(mount / "bag")
        # run_graph directly: run_scenario's check of the free space would refuse this run.
        plant, controller, recorder, timeout_s = run_parameters(scenario, bag)
        with pytest.raises(RunFailed) as failure:
            run_graph(plant, controller, recorder, timeout_s=timeout_s)
        message = str(failure.value)
        assert "\n" not in message and "No space left on device" in message and "run stopped at step" in message
        assert "Traceback" not in message and " | " not in message
        summary = repair_bag(bag, output=str(tmp_path / "repaired"))
    [path] = [os.path.join(tmp_path / "repaired", name) for name in os.listdir(tmp_path / "repaired")
              if name.endswith(".mcap")]
    with open(path, "rb") as file:
        reader = make_reader(file)
        assert reader.get_summary() is not None
        measurements = sum(1 for _, channel, _ in reader.iter_messages() if channel.topic == "/flutter/measurement")
    assert 0 < measurements < scenario.n_steps, summary


LAUNCH_PATH = textwrap.dedent("""
    import json, sys
    from flutter_controller.cli.main import build_parser
    from flutter_controller.cli.launch import resolve_run
    from flutter_controller.launcher import run_parameters

    args = build_parser("launch").parse_args(["launch", "--duration", "1", "--speed-ratio", "1.1"])
    scenario, plant, controller, recorder, command = resolve_run(args)
    run_parameters(scenario, "/tmp/unused_bag", plant, controller, recorder)
    heavy = sorted(name for name in ("scipy", "control", "matplotlib", "rclpy") if name in sys.modules)
    print(json.dumps(heavy))
""")


def test_the_launch_command_starts_its_processes_without_importing_scipy_control_or_rclpy():
    # Everything `flutter launch` does before it starts the nodes (argument parsing, the
    # scenario's validation, each node's parameters): a cold run's first 0.5-2 s were these imports.
    out = subprocess.run([sys.executable, "-c", LAUNCH_PATH], capture_output=True, text=True, check=True)
    assert json.loads(out.stdout) == []


CACHED_CONTROLLER_PATH = textwrap.dedent("""
    import json, sys
    from flutter_controller import design_cache
    from flutter_controller.builtin import make_controller
    from flutter_sim.scenario import Scenario

    design_cache.cache_dir = lambda: sys.argv[1]
    make_controller("lqg", Scenario())
    heavy = sorted(name for name in ("control", "scipy.signal", "matplotlib", "slycot") if name in sys.modules)
    print(json.dumps(heavy))
""")


def test_the_controller_with_a_cached_design_imports_no_control_scipy_signal_or_matplotlib(tmp_path, monkeypatch):
    # What the controller node does at start with a warm compensator cache: python-control
    # (with matplotlib) and scipy.signal were 1.8 s of a cold start at load 7.
    from flutter_controller import design_cache
    from flutter_controller.builtin import make_controller
    from flutter_sim.scenario import Scenario

    monkeypatch.setattr(design_cache, "cache_dir", lambda: str(tmp_path))
    make_controller("lqg", Scenario())
    assert len(list(tmp_path.iterdir())) == 1
    out = subprocess.run([sys.executable, "-c", CACHED_CONTROLLER_PATH, str(tmp_path)], capture_output=True,
                         text=True, check=True)
    assert json.loads(out.stdout) == []


def test_a_node_that_finds_bad_input_while_it_builds_ends_the_launch_with_its_one_line(tmp_path, monkeypatch, capsys):
    # The launcher builds no model any more: a corrupt ROM cache file is found by the nodes
    # (plant or controller, whichever first), and still reported in one line, without a bag.
    from flutter_controller.cli.main import main
    from flutter_sim import rom
    from flutter_sim.scenario import Scenario, scenario_parameters

    monkeypatch.setenv("FLUTTER_CACHE_DIR", str(tmp_path / "cache"))  # the nodes inherit FLUTTER_*
    scenario = Scenario()
    source = rom.training_source(scenario_parameters(scenario), scenario.flap, scenario.mach, aero=scenario.aero)
    path, _ = rom.cache_path(source, rom.default_training_settings(source))
    os.makedirs(os.path.dirname(path))
    with open(path, "wb") as file:
        file.write(b"truncated")
    bag = tmp_path / "bag"
    assert main(["launch", "--duration", "0.1", "--bag", str(bag)]) == 2
    stderr = capsys.readouterr().err
    assert stderr.count("\n") == 1 and "error: corrupt ROM cache file" in stderr and str(path) in stderr, stderr
    assert not bag.exists()
