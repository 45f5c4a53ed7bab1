"""Independent ROM trainings (flaps x Mach numbers) in parallel worker processes, resumable.

A sweep trains the ROM of every (flap kind, Mach number) case of one training source (the
Euler CFD source by default; any registered source works, the tests use ``possio``). Every
case is independent: its ROM goes to the ROM cache (`flutter_sim.rom.cached_rom`, written
atomically) as soon as it is finished, so an interrupted sweep keeps its finished ROMs and a
rerun skips them. Cases whose source has a steady base flow (`EulerSource.base_flow`) share it
per Mach number: the base flows are computed first, one task per Mach number, so that two
workers never converge the same steady flow at once. Cases are flap-major, so every flap
after the first finds the flap-free first part of its 3211 record (plunge and pitch) cached by
the first (`EulerSource.simulate`). A failing case (a diverging CFD run, a
corrupt cache file) is reported in its outcome and does not stop the others.

Workers are separate processes (``spawn``: each imports the solver afresh; the numba kernels
load from numba's on-disk cache), so N workers use N cores. A sweep of a single pending case
with two or more workers runs that case's two records (3211 training, held-out) at once instead
(`flutter_sim.rom.simulate_records`): one fine-grid ROM in half the wall time.
"""
import multiprocessing
import os
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field

from flutter_sim.errors import InputError


@dataclass(frozen=True)
class CaseOutcome:
    """What became of one (flap, Mach) case of a sweep.

    Attributes
    ----------
    flap : str
    mach : float
    status : {"cached", "trained", "failed"}
        ``cached``: the ROM was in the cache already (nothing was run).
    cpu_s : float
        CPU seconds the case took in its worker (0 for a cached ROM; the shared base flow not
        included).
    na, nb : int or None
        ARMA orders of the ROM (None if failed).
    heldout_nrmse : tuple of float
        Held-out NRMSE per load (empty if failed).
    error : str or None
        One-line reason of a failure.
    """

    flap: str
    mach: float
    status: str
    cpu_s: float = 0.0
    na: int = None
    nb: int = None
    heldout_nrmse: tuple = field(default_factory=tuple)
    error: str = None


def _source(spec):
    from flutter_sim.rom import training_source
    params, flap, mach, aero, options = spec
    return training_source(params, flap, mach, aero, **options)


def _describe(exc):
    return str(exc) if isinstance(exc, InputError) else f"{type(exc).__name__}: {exc}"


def _outcome(spec, status, rom=None, cpu_s=0.0, error=None):
    _, flap, mach, _, _ = spec
    if rom is None:
        return CaseOutcome(flap, mach, status, cpu_s, error=error)
    return CaseOutcome(flap, mach, status, cpu_s, int(rom.na), int(rom.nb),
                       tuple(float(e) for e in rom.validation_nrmse), error)


def _cpu_seconds():
    """CPU time of this process and of its finished child processes (a case's record workers)."""
    times = os.times()
    return times.user + times.system + times.children_user + times.children_system


def _train_case(spec, directory, record_workers=1):
    """Worker task: the case's ROM, trained and cached (or loaded if another run cached it)."""
    from flutter_sim.rom import cached_rom, default_training_settings
    start = _cpu_seconds()
    try:
        source = _source(spec)
        rom = cached_rom(source, default_training_settings(source), directory, record_workers=record_workers)
    except Exception as exc:   # reported in the outcome: one failing case does not stop a sweep
        return _outcome(spec, "failed", cpu_s=_cpu_seconds() - start, error=_describe(exc))
    return _outcome(spec, "trained", rom, _cpu_seconds() - start)


def _prepare_base_flow(spec):
    """Worker task: the steady base flow of the case's source (cached); the error text or None."""
    try:
        _source(spec).base_flow()
    except Exception as exc:
        return _describe(exc)
    return None


def _run_tasks(function, arguments, workers):
    """Yield (index, result) of function(*arguments[index]) as they finish, on `workers` processes."""
    if workers == 1 or len(arguments) <= 1:
        for index, args in enumerate(arguments):
            yield index, function(*args)
        return
    context = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(max_workers=min(workers, len(arguments)), mp_context=context) as pool:
        futures = {pool.submit(function, *args): index for index, args in enumerate(arguments)}
        for future in as_completed(futures):
            try:
                result = future.result()
            except Exception as exc:   # the worker process itself died (e.g. killed)
                result = exc
            yield futures[future], result


def sweep_roms(params, flaps, machs, aero="euler", source_options=None, workers=1, directory=None,
               progress=True, report=None):
    """Train the ROMs of every (flap, Mach) case, `workers` cases at a time; skip cached ones.

    Parameters
    ----------
    params : SectionParameters
        The section (its geometry a, c keys the aerodynamics).
    flaps : sequence of str
        Flap kinds (`flutter_sim.flaps.FLAP_KINDS`).
    machs : sequence of float
        Mach numbers, each inside the source's range.
    aero : str
        Training source name (`flutter_sim.aero.registry`).
    source_options : dict, optional
        Options of the source (Euler: ``{"grid": "G1", "progress": False}``: per-step bars of
        parallel workers would interleave).
    workers : int
        Parallel worker processes (>= 1; 1 runs in this process).
    directory : str, optional
        ROM cache directory (default `flutter_sim.rom.cache_dir`).
    progress : bool
        A tqdm bar over the cases.
    report : callable, optional
        Called with each `CaseOutcome` as soon as it is known (e.g. to print a line).

    Returns
    -------
    list of CaseOutcome
        In case order (flap-major, then Mach as given).

    Raises
    ------
    InputError
        Bad input (unknown flap kind or grid, a Mach number outside the source's range,
        workers < 1): checked for every case before anything runs.
    """
    from tqdm import tqdm

    from flutter_sim.rom import cache_path, cached_rom, default_training_settings

    if int(workers) != workers or workers < 1:
        raise InputError(f"workers must be a positive integer, got {workers}")
    options = dict(source_options or {})
    specs = [(params, flap, float(mach), aero, options) for flap in flaps for mach in machs]
    if not specs:
        raise InputError("a sweep needs at least one flap kind and one Mach number")
    sources = [_source(spec) for spec in specs]   # validates every case up front
    outcomes = [None] * len(specs)
    bar = tqdm(total=len(specs), desc=f"ROMs ({aero})", unit="rom", disable=not progress)

    def finish(index, outcome):
        outcomes[index] = outcome
        bar.update()
        if report is not None:
            report(outcome)

    pending = []
    for index, (spec, source) in enumerate(zip(specs, sources)):
        settings = default_training_settings(source)
        if os.path.exists(cache_path(source, settings, directory)[0]):
            try:
                finish(index, _outcome(spec, "cached", cached_rom(source, settings, directory)))
            except InputError as exc:   # a corrupt artifact: named, never overwritten
                finish(index, _outcome(spec, "failed", error=str(exc)))
        else:
            pending.append(index)

    # Shared steady base flows first: one task per Mach number among the pending cases.
    by_mach = {}
    for index in pending:
        if hasattr(sources[index], "base_flow"):
            by_mach.setdefault(specs[index][2], index)
    if by_mach:
        bar.set_postfix_str(f"{len(by_mach)} base flow(s)")
        machs_in_order = list(by_mach)
        failed_machs = {}
        for position, result in _run_tasks(_prepare_base_flow, [(specs[by_mach[m]],) for m in machs_in_order],
                                           workers):
            if result is not None:
                failed_machs[machs_in_order[position]] = _describe(result) if isinstance(result, Exception) else result
        bar.set_postfix_str("")
        for index in list(pending):
            if specs[index][2] in failed_machs:
                finish(index, _outcome(specs[index], "failed", error=failed_machs[specs[index][2]]))
                pending.remove(index)

    # Fewer cases than workers (a single fine-grid ROM): the case runs here, its two records at once.
    record_workers = min(2, workers) if len(pending) == 1 else 1
    tasks = [(specs[index], directory, record_workers) for index in pending]
    for position, result in _run_tasks(_train_case, tasks, workers):
        index = pending[position]
        if isinstance(result, Exception):
            result = _outcome(specs[index], "failed", error=_describe(result))
        finish(index, result)
    bar.close()
    return outcomes
