"""sweep: spec parsing, cases on a 1-worker local Dask cluster, cache and resume, failing cases."""
import math
import os

import pytest

distributed = pytest.importorskip("distributed")
pq = pytest.importorskip("pyarrow.parquet")
pa_csv = pytest.importorskip("pyarrow.csv")

from flutter_controller.cli.main import main
from flutter_controller.sweep import (DISTURBED_COLUMNS, PERTURBATION_COLUMNS, case_key, load_spec, parse_spec,
                                      run_case, run_sweep)
from flutter_sim.errors import InputError

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
# Karpel (1981) section, exact Theodorsen: U_f / (b omega_alpha) = 3.017 (the preset's reference);
# the sweep reports v* = U / (b omega_alpha sqrt(mu)), mu = 40.
KARPEL_FLUTTER_SPEED = 3.017 / math.sqrt(40.0)
SMALL = {
    "base": {"flap": "plain", "controller": "none", "duration_s": 0.2},
    "grid": {"section.x_alpha": [0.2, 0.25], "mach": [0.0, 5.0]},  # Mach 5: outside the vortex source's range
}


@pytest.fixture(scope="module")
def client():
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        with distributed.Client(cluster) as dask_client:
            yield dask_client


def test_grid_is_every_combination_over_the_base():
    spec = parse_spec(SMALL)
    assert spec.swept == ["section.x_alpha", "mach"]
    assert [(c["section.x_alpha"], c["mach"]) for c in spec.cases] == [(0.2, 0.0), (0.2, 5.0), (0.25, 0.0), (0.25, 5.0)]
    assert all(c["controller"] == "none" and c["aero"] == "vortex" for c in spec.cases)
    assert len({case_key(c) for c in spec.cases}) == 4


def test_monte_carlo_is_reproducible_from_its_seed():
    document = {"monte_carlo": {"mach": {"uniform": [0.0, 0.5]}, "seed": {"integers": [0, 9]},
                                "flap": {"choice": ["plain", "morph2"]}}, "samples": 20, "seed": 3}
    first, second = parse_spec(document), parse_spec(document)
    assert first.cases == second.cases and len(first.cases) == 20
    assert all(0.0 <= c["mach"] <= 0.5 and c["seed"] in range(10) and c["flap"] in ("plain", "morph2")
               for c in first.cases)
    assert parse_spec(dict(document, seed=4)).cases != first.cases


@pytest.mark.parametrize("document, fragment", [
    ({"grid": {"mach": [0.0]}, "monte_carlo": {}}, "exactly one of grid and monte_carlo"),
    ({"grid": {"section.chord": [1.0]}}, "unknown section parameter"),
    ({"grid": {"speed": [1.0]}}, "unknown case key"),
    ({"grid": {"mach": []}}, "non-empty list"),
    ({"monte_carlo": {"mach": {"uniform": [0.0, 0.5]}}}, "samples"),
    ({"monte_carlo": {"mach": {"beta": [1, 2]}}, "samples": 2}, "expected one of"),
])
def test_bad_spec_is_one_input_error(document, fragment):
    with pytest.raises(InputError, match=fragment):
        parse_spec(document)


def test_example_spec_has_at_least_50_cases():
    spec = load_spec(os.path.join(ROOT, "config", "sweep_example.yaml"))
    assert len(spec.cases) >= 50 and len({case_key(c) for c in spec.cases}) == len(spec.cases)


def test_sweep_runs_caches_resumes_and_keeps_failing_cases(client, tmp_path):
    spec = parse_spec(SMALL)
    out = str(tmp_path / "sweep")
    result = run_sweep(spec, out, client=client, progress=False)
    assert (result["ran"], result["cached"], result["failed"]) == (4, 0, 2)
    rows = {(r["section.x_alpha"], r["mach"]): r for r in result["rows"]}
    for x_alpha in (0.2, 0.25):
        assert "Mach" in rows[(x_alpha, 5.0)]["error"] and rows[(x_alpha, 5.0)]["increase_percent_fixed"] is None
    reference = rows[(0.2, 0.0)]
    assert reference["error"] is None
    assert reference["open_loop_flutter_speed"] == pytest.approx(KARPEL_FLUTTER_SPEED, rel=0.02)
    # A zero compensator leaves the loop open: no increase.
    assert abs(reference["increase_percent_fixed"]) < 0.1
    # Centre of gravity further aft (larger x_alpha): lower flutter speed.
    assert rows[(0.25, 0.0)]["open_loop_flutter_speed"] < reference["open_loop_flutter_speed"]

    table = pq.read_table(result["paths"]["parquet"]).to_pylist()
    assert [r["key"] for r in table] == [case_key(c) for c in spec.cases]
    assert table[0]["open_loop_flutter_speed"] == reference["open_loop_flutter_speed"]
    assert pa_csv.read_csv(result["paths"]["csv"]).num_rows == 4
    assert os.path.getsize(result["paths"]["plot"]) > 0

    again = run_sweep(spec, out, client=client, progress=False)
    assert (again["ran"], again["cached"]) == (0, 4) and again["rows"] == result["rows"]
    os.remove(os.path.join(out, "cases", f"{reference['key']}.json"))  # as if interrupted before it finished
    resumed = run_sweep(spec, out, client=client, progress=False)
    assert (resumed["ran"], resumed["cached"]) == (1, 3)
    assert resumed["rows"][0]["open_loop_flutter_speed"] == reference["open_loop_flutter_speed"]


def test_cli_bad_spec_is_one_line_exit_2(tmp_path, capsys):
    spec = tmp_path / "bad.yaml"
    spec.write_text("grid: {speed: [1]}\n")
    assert main(["sweep", str(spec), "-o", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "unknown case key" in err[0]


def test_lqg_case_has_a_settling_time_and_its_noise_seed_moves_only_the_disturbed_columns():
    # The perturbation run is noise-free (as `flutter design`): settled, the same for every seed;
    # the disturbed run uses the case's noise and seed. (The example's perturbation speed: at
    # 1.1 v*_f the response settles in ~0.26 s, inside the first 90 % of the 1 s record.)
    base = {"flap": "plain", "controller": "lqg", "perturbation_speed_ratio": 1.1, "measurement_noise": 1e-3}
    first, again, other = (run_case(dict(parse_spec({"base": base, "grid": {"seed": [seed]}}).cases[0]))
                           for seed in (0, 0, 1))
    assert first["error"] is None, first.get("traceback")
    assert 0 < first["settling_time_s"] < 0.9 and first["closed_loop_growth_rate"] < 0
    assert {name: other[name] for name in PERTURBATION_COLUMNS} == {name: first[name] for name in PERTURBATION_COLUMNS}
    assert first["disturbed_linear_range_end_s"] is None  # these disturbances keep |alpha| <= 10 deg
    measured = [name for name in DISTURBED_COLUMNS if name != "disturbed_linear_range_end_s"]
    assert all(first[name] > 0 for name in measured)
    assert {name: again[name] for name in DISTURBED_COLUMNS} == {name: first[name] for name in DISTURBED_COLUMNS}
    assert all(other[name] != first[name] for name in measured)
    # 1e-3 rad sensor noise into the LQG: the flap command moves by far more than the noise-free one.
    assert first["disturbed_rms_flap_command_deg"] > first["max_flap_command_deg"] / 10
