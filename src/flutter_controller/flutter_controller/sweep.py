"""Parameter sweeps of the flutter-suppression design on Dask: a grid or a Monte Carlo.

A sweep specification (YAML, `load_spec`) names fixed values (``base``) and swept ones
(``grid``: every combination of the listed values; ``monte_carlo``: ``samples`` random draws,
reproducible from ``seed``). A case is one mapping of these keys:

| key | what |
| --- | --- |
| ``preset`` | structural preset (default karpel1981) |
| ``section.NAME`` | one structural parameter of the preset replaced (``section.x_alpha``, ``section.mu``, ...) |
| ``flap``, ``mach``, ``aero`` | flap kind, Mach number, ROM training source |
| ``controller`` | design name (`designs.DESIGNS`) |
| ``controller_options.NAME`` | one design option (``q``, ``r``, ``state_weight`` for lqg, ...) |
| ``design_speed_ratio``, ``perturbation_speed_ratio`` | as in ``flutter design`` |
| ``pitch_rate_deg_s``, ``duration_s`` | the perturbation run |
| ``process_noise``, ``measurement_noise``, ``seed`` | the disturbed run's noise (as in the scenario) and noise seed |

Each case runs the open-loop analysis (`flutter_sim.analysis.analyze`), the design with its
closed-loop flutter speeds and the pitch-rate perturbation simulation
(`flutter_controller.study.design_flap`, which runs `simulation.simulate`), all offline. That
perturbation run is in still air with perfect sensors (paper Fig. 15/16, as ``flutter design``),
so its columns (settling time, peaks, growth rates) do not depend on the noise keys; the
``disturbed_*`` columns come from one more closed-loop run of the same fixed design at the
perturbation speed with the case's noise and seed and the scenario's default light Dryden
turbulence (vortex source; `flutter_sim.scenario`), and they do; they are of the part of that
run inside the linear model's range (|alpha| <= 10 deg), ``disturbed_linear_range_end_s``
says where a run left it (a noisy LQG whose command the actuator's rate limit clips can diverge).
`run_case` never raises: a failing case is a row whose ``error`` says why. `run_sweep` runs
the cases on a Dask cluster (a `distributed.LocalCluster` of processes by default, or the
scheduler at an address), caches every finished case by its key (a JSON file per case, written
by the client, so workers need no shared disk) and skips cached cases on the next run: an
interrupted sweep resumes. Results: ``results.csv`` and ``results.parquet`` (one row per case),
and ``sweep.png`` (flutter-speed increase against each swept parameter, one line per flap).
"""
import hashlib
import itertools
import json
import math
import os
import tempfile
import time
import traceback
from dataclasses import dataclass
from typing import Dict, List, Optional

import numpy as np
import yaml

from flutter_sim import structure
from flutter_sim.errors import InputError
from flutter_sim.inputs import load_yaml_file

CASE_DEFAULTS = {
    "preset": structure.DEFAULT_PRESET,
    "flap": "plain",
    "mach": 0.0,
    "aero": "vortex",
    "controller": "lqg",
    "design_speed_ratio": 1.05,         # lqg.DEFAULT_DESIGN_SPEED_RATIO, as `flutter design`
    "perturbation_speed_ratio": 1.05,   # flutter_sim.scenario.DEFAULT_SPEED_RATIO, as `flutter design`
    "pitch_rate_deg_s": 5.0,
    "duration_s": 1.0,
    "process_noise": 0.0,
    "measurement_noise": 0.0,
    "seed": 0,
}
SECTION_PREFIX = "section."
OPTION_PREFIX = "controller_options."
SPEC_KEYS = {"description", "output", "base", "grid", "monte_carlo", "samples", "seed"}
DISTRIBUTIONS = ("uniform", "normal", "choice", "integers")
# Table columns taken from the design summary (speeds in v* = U / (b omega_alpha)).
RESULT_COLUMNS = (
    "open_loop_flutter_speed", "open_loop_flutter_frequency_hz", "design_speed",
    "closed_loop_flutter_speed_fixed", "increase_percent_fixed", "fixed_stable_at_design_speed",
    "fixed_unstable_at_scan_bottom", "fixed_stable_from_scan_bottom",
    "closed_loop_flutter_speed_scheduled", "increase_percent_scheduled",
)
PERTURBATION_COLUMNS = ("max_flap_deg", "max_flap_command_deg", "settling_time_s", "closed_loop_growth_rate",
                        "open_loop_growth_rate", "closed_loop_peak_pitch_deg")
# The fixed design at the perturbation speed in the case's noise, seed and default turbulence.
DISTURBED_COLUMNS = ("disturbed_rms_pitch_deg", "disturbed_rms_flap_command_deg", "disturbed_max_flap_command_deg",
                     "disturbed_linear_range_end_s")
CACHE_VERSION = 4  # bump when a case's result would change for the same key


@dataclass
class SweepSpec:
    """A parsed sweep: the fixed values, the swept axes and the case list."""

    description: str
    output: Optional[str]
    swept: List[str]
    cases: List[Dict]


def _check_key(key, where):
    if key in CASE_DEFAULTS:
        return
    if key.startswith(SECTION_PREFIX):
        name = key[len(SECTION_PREFIX):]
        known = [f for f in structure.preset(structure.DEFAULT_PRESET).as_dict()]
        if name not in known:
            raise InputError(f"{where}: unknown section parameter {key!r} (known: {', '.join(known)})")
        return
    if key.startswith(OPTION_PREFIX) and len(key) > len(OPTION_PREFIX):
        return
    raise InputError(f"{where}: unknown case key {key!r} (known: {', '.join(CASE_DEFAULTS)}, "
                     f"{SECTION_PREFIX}NAME, {OPTION_PREFIX}NAME)")


def _draw(rng, key, law, where):
    if not (isinstance(law, dict) and len(law) == 1 and next(iter(law)) in DISTRIBUTIONS):
        raise InputError(f"{where}.{key}: expected one of {{{', '.join(d + ': ...' for d in DISTRIBUTIONS)}}}")
    (kind, argument), = law.items()
    if kind == "choice":
        if not isinstance(argument, list) or not argument:
            raise InputError(f"{where}.{key}.choice: expected a non-empty list")
        return argument[int(rng.integers(len(argument)))]
    if not (isinstance(argument, list) and len(argument) == 2
            and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in argument)):
        raise InputError(f"{where}.{key}.{kind}: expected [low, high] (uniform, integers) or [mean, std] (normal)")
    low, high = argument
    if kind == "uniform":
        return float(rng.uniform(low, high))
    if kind == "integers":
        return int(rng.integers(int(low), int(high) + 1))
    return float(rng.normal(low, high))


def parse_spec(document, source="sweep spec") -> SweepSpec:
    """A `SweepSpec` from a mapping (the YAML document; module docstring).

    Raises
    ------
    InputError
        Unknown keys, empty axes, a spec with both or neither of ``grid`` and ``monte_carlo``.
    """
    if not isinstance(document, dict):
        raise InputError(f"{source}: expected a mapping with base and grid or monte_carlo")
    unknown = sorted(set(map(str, document)) - SPEC_KEYS)
    if unknown:
        raise InputError(f"{source}: unknown key {unknown[0]!r} (expected: {', '.join(sorted(SPEC_KEYS))})")
    base = document.get("base") or {}
    if not isinstance(base, dict):
        raise InputError(f"{source}: base must be a mapping of case keys to values")
    for key in base:
        _check_key(str(key), f"{source}: base")
    if ("grid" in document) == ("monte_carlo" in document):
        raise InputError(f"{source}: give exactly one of grid and monte_carlo")
    fixed = dict(CASE_DEFAULTS, **base)
    if "grid" in document:
        grid = document["grid"]
        if not isinstance(grid, dict) or not grid:
            raise InputError(f"{source}: grid must map case keys to non-empty lists of values")
        for key, values in grid.items():
            _check_key(str(key), f"{source}: grid")
            if not isinstance(values, list) or not values:
                raise InputError(f"{source}: grid.{key} must be a non-empty list")
        swept = [str(k) for k in grid]
        cases = [dict(fixed, **dict(zip(swept, combination))) for combination in itertools.product(*grid.values())]
    else:
        laws = document["monte_carlo"]
        if not isinstance(laws, dict) or not laws:
            raise InputError(f"{source}: monte_carlo must map case keys to distributions")
        samples = document.get("samples")
        if isinstance(samples, bool) or not isinstance(samples, int) or samples < 1:
            raise InputError(f"{source}: monte_carlo needs samples: a positive integer, got {samples!r}")
        for key in laws:
            _check_key(str(key), f"{source}: monte_carlo")
        rng = np.random.default_rng(int(document.get("seed", 0)))
        swept = [str(k) for k in laws]
        cases = [dict(fixed, **{key: _draw(rng, key, law, f"{source}: monte_carlo") for key, law in laws.items()})
                 for _ in range(samples)]
    return SweepSpec(description=str(document.get("description", "")), output=document.get("output"),
                     swept=swept, cases=cases)


def load_spec(path) -> SweepSpec:
    """Read and parse a sweep YAML file (InputError naming the file on any problem)."""
    return parse_spec(load_yaml_file(path, "sweep spec"), source=str(path))


def case_key(case) -> str:
    """Stable key of a case (hash of its canonical JSON and the cache version)."""
    text = json.dumps({"version": CACHE_VERSION, "case": case}, sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def _design_options(case):
    from . import designs, lqg

    noise = lqg.DEFAULT_DESIGN_NOISE
    options = designs.default_options(case["controller"], q=lqg.DEFAULT_STATE_WEIGHT, r=lqg.DEFAULT_CONTROL_WEIGHT,
                                      state_weight=lqg.DEFAULT_STATE_WEIGHT_CONVENTION,
                                      load_noise=noise.load_intensity[0], sensor_noise=noise.sensor_std[0])
    options.update({k[len(OPTION_PREFIX):]: v for k, v in case.items() if k.startswith(OPTION_PREFIX)})
    designs.check_options(case["controller"], options)
    return options


def _section_parameters(case):
    params = structure.preset(case["preset"])
    overrides = {k[len(SECTION_PREFIX):]: float(v) for k, v in case.items() if k.startswith(SECTION_PREFIX)}
    if not overrides:
        return params, None
    mapping = dict(params.as_dict(), **overrides)
    params = structure.parameters_from_mapping(mapping, source="case section")
    # Scenario reads a section from a file: one per distinct section, named by its content.
    digest = hashlib.sha256(json.dumps(mapping, sort_keys=True).encode()).hexdigest()[:16]
    path = os.path.join(tempfile.gettempdir(), f"flutter-sweep-section-{digest}.yaml")
    if not os.path.exists(path):
        fd, tmp = tempfile.mkstemp(dir=os.path.dirname(path), suffix=".yaml")
        with os.fdopen(fd, "w") as handle:
            yaml.safe_dump({"description": "sweep case section", "structure": mapping}, handle)
        os.replace(tmp, path)
    return params, path


def run_case(case) -> dict:
    """One case: open-loop analysis, design, closed-loop flutter, perturbation run.

    Returns
    -------
    dict
        The case's keys, ``key``, the `RESULT_COLUMNS`, `PERTURBATION_COLUMNS` and
        `DISTURBED_COLUMNS`, ``rom_nrmse_max``, ``wall_s``, ``error`` (None, or ``Type: message``
        of what failed).
    """
    from flutter_sim.analysis import analyze
    from flutter_sim.metrics import linear_response_metrics
    from flutter_sim.scenario import Scenario

    from .builtin import make_controller
    from .simulation import simulate
    from .study import design_flap

    started = time.perf_counter()
    row = dict(case, key=case_key(case), error=None)
    row.update({name: None for name in RESULT_COLUMNS + PERTURBATION_COLUMNS + DISTURBED_COLUMNS + ("rom_nrmse_max",)})
    try:
        params, params_file = _section_parameters(case)
        (analysis,), _, _ = analyze(params, [case["flap"]], float(case["mach"]), "rom", progress=False,
                                    aero=case["aero"])
        row["rom_nrmse_max"] = max(analysis["rom"]["validation_nrmse"])
        base = Scenario.from_mapping({
            "preset": None if params_file else case["preset"], "params_file": params_file, "flap": case["flap"],
            "mach": float(case["mach"]), "aero": case["aero"], "pitch_rate_deg_s": float(case["pitch_rate_deg_s"]),
            "duration_s": float(case["duration_s"]), "process_noise": float(case["process_noise"]),
            "measurement_noise": float(case["measurement_noise"]), "seed": int(case["seed"])}, source="case")
        options = _design_options(case)
        summary = design_flap(base, case["controller"], options, float(case["design_speed_ratio"]),
                              float(case["perturbation_speed_ratio"]), compare_state_weights=False)
        row.update({name: summary[name] for name in RESULT_COLUMNS})
        row.update({name: summary["perturbation"][name] for name in PERTURBATION_COLUMNS})
        disturbed = base.with_changes(speed_ratio=float(case["perturbation_speed_ratio"]))
        run = simulate(disturbed, make_controller(
            {"name": case["controller"], "design_speed": summary["design_speed"], **options}, disturbed))
        metrics, end_s = linear_response_metrics(run.time_s, run.plunge, run.pitch, run.flap, run.applied_command)
        row.update(disturbed_rms_pitch_deg=metrics.rms_pitch_deg, disturbed_rms_flap_command_deg=metrics.rms_flap_command_deg,
                   disturbed_max_flap_command_deg=metrics.max_flap_command_deg, disturbed_linear_range_end_s=end_s)
    except Exception as exc:  # a failing case is a row of the table, never the end of the sweep
        message = str(exc).strip().splitlines()
        row["error"] = f"{type(exc).__name__}: {message[0] if message else ''}"
        if not isinstance(exc, InputError):
            row["traceback"] = traceback.format_exc(limit=4)
    row["wall_s"] = time.perf_counter() - started
    return row


def _json_ready(value):
    if isinstance(value, (np.floating, np.integer, np.bool_)):
        return value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def _load_cached(path):
    try:
        with open(path) as handle:
            return json.load(handle)
    except (OSError, ValueError):
        return None  # unreadable or half-written: run the case again


def _store(path, row):
    fd, tmp = tempfile.mkstemp(dir=os.path.dirname(path), suffix=".json")
    with os.fdopen(fd, "w") as handle:
        json.dump({k: _json_ready(v) for k, v in row.items()}, handle)
    os.replace(tmp, path)


def start_client(scheduler=None, workers=None):
    """A Dask client: of the scheduler at ``scheduler`` (``tcp://HOST:PORT``), else of a new
    local cluster of ``workers`` single-threaded worker processes (default: the CPU count)."""
    from distributed import Client, LocalCluster

    if scheduler:
        try:
            return Client(scheduler, timeout="10s")
        except (OSError, TimeoutError) as exc:
            raise InputError(f"--scheduler {scheduler}: cannot connect ({exc})") from None
    cluster = LocalCluster(n_workers=workers or os.cpu_count(), threads_per_worker=1, processes=True,
                           dashboard_address=None)
    return Client(cluster)


def run_sweep(spec: SweepSpec, out_dir, scheduler=None, workers=None, progress=True, client=None):
    """Run every case of ``spec`` not yet cached in ``out_dir/cases``; write the table and plot.

    Parameters
    ----------
    spec : SweepSpec
    out_dir : str
        Output directory: ``cases/<key>.json`` (the cache), ``results.csv``,
        ``results.parquet``, ``sweep.png``.
    scheduler : str, optional
        Address of a running Dask scheduler; default a local cluster.
    workers : int, optional
        Worker processes of the local cluster (default the CPU count).
    progress : bool
        tqdm bar over finished cases.
    client : distributed.Client, optional
        Use this client (and leave it open) instead of starting one.

    Returns
    -------
    dict
        ``rows`` (list of dict, in case order), ``ran``, ``cached``, ``failed``, ``paths``.
    """
    from distributed import as_completed
    from tqdm import tqdm

    cache = os.path.join(out_dir, "cases")
    os.makedirs(cache, exist_ok=True)
    keys = [case_key(case) for case in spec.cases]
    rows = {}
    for key in keys:
        cached = _load_cached(os.path.join(cache, f"{key}.json"))
        if cached is not None:
            rows[key] = cached
    pending = {}
    for key, case in zip(keys, spec.cases):
        if key not in rows and key not in pending:
            pending[key] = case
    n_cached = len(rows)
    if pending:
        own_client = client is None
        client = client or start_client(scheduler, workers)
        try:
            futures = {client.submit(run_case, case, key=f"flutter-case-{key}", pure=False): key
                       for key, case in pending.items()}
            with tqdm(total=len(keys), initial=n_cached, desc="sweep", unit="case", disable=None if progress else True,
                      file=None) as bar:
                for future in as_completed(futures):
                    key = futures[future]
                    try:
                        row = future.result()
                    except Exception as exc:  # the worker died or the task was lost
                        row = dict(pending[key], key=key, error=f"{type(exc).__name__}: {exc}")
                    if row.get("error") is None or row["error"].startswith("InputError"):
                        _store(os.path.join(cache, f"{key}.json"), row)  # deterministic: cache it
                    rows[key] = row
                    bar.update(1)
        finally:
            if own_client:
                cluster = client.cluster
                client.close()
                if cluster is not None:
                    cluster.close()
    ordered = [rows[key] for key in keys]
    paths = write_results(ordered, spec.swept, out_dir)
    return {"rows": ordered, "ran": len(pending), "cached": n_cached,
            "failed": sum(1 for row in ordered if row.get("error")), "paths": paths}


def write_results(rows, swept, out_dir):
    """``results.csv``, ``results.parquet`` and ``sweep.png`` in ``out_dir``; returns their paths."""
    import pyarrow as pa
    import pyarrow.csv as pa_csv
    import pyarrow.parquet as pq

    columns = []
    for row in rows:
        columns.extend(name for name in row if name not in columns and name != "traceback")
    table = pa.Table.from_pylist([{name: _json_ready(row.get(name)) for name in columns} for row in rows])
    paths = {"csv": os.path.join(out_dir, "results.csv"), "parquet": os.path.join(out_dir, "results.parquet"),
             "plot": os.path.join(out_dir, "sweep.png")}
    pa_csv.write_csv(table, paths["csv"])
    pq.write_table(table, paths["parquet"])
    plot_sweep(rows, swept, paths["plot"])
    return paths


def plot_sweep(rows, swept, path):
    """Fixed-design flutter-speed increase [%] against each swept parameter, one line per flap."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    axes_keys = [key for key in swept if key != "flap"] or ["flap"]
    fig, axes = plt.subplots(1, len(axes_keys), figsize=(4.2 * len(axes_keys), 3.6), squeeze=False)
    ok = [row for row in rows if not row.get("error") and row.get("increase_percent_fixed") is not None]
    flaps_seen = sorted({row["flap"] for row in ok})
    for ax, key in zip(axes[0], axes_keys):
        values = [row.get(key) for row in ok]
        numeric = all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values)
        categories = sorted({str(v) for v in values})
        for flap in flaps_seen:
            points = [(row[key], row["increase_percent_fixed"]) for row in ok if row["flap"] == flap]
            if not numeric:
                points = [(categories.index(str(x)), y) for x, y in points]
            if not points:
                continue
            x, y = np.array(points, dtype=float).T
            # Several cases share an x (the other axes vary): the mean as a line, every case as a dot.
            xs = np.unique(x)
            ax.plot(xs, [y[x == value].mean() for value in xs], "-o", markersize=3, label=flap)
            ax.scatter(x, y, s=6, alpha=0.3, color=ax.lines[-1].get_color())
        if not numeric:
            ax.set_xticks(range(len(categories)), categories)
        ax.set_xlabel(key)
        ax.set_ylabel("flutter-speed increase, fixed design [%]")
        ax.grid(True, alpha=0.3)
    failed = len(rows) - len(ok)
    fig.suptitle(f"{len(rows)} cases" + (f", {failed} failed or without a closed-loop flutter speed" if failed else ""))
    if flaps_seen:
        axes[0][0].legend(title="flap", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
