"""`EulerSource`: the unsteady Euler solver as a ROM training source."""
import hashlib
import json
import os
from dataclasses import replace

import numpy as np

from flutter_sim.aero.source import Motion, check_motion_step
from flutter_sim.cache_files import cache_subdir, key_digest, savez_atomically
from flutter_sim.errors import InputError

from .grid import GRID_LEVELS, make_grid
from .motion import MOTION_MODES, SEMICHORD, SectionKinematics
from .solver import EulerFlow, SchemeSettings
from .unsteady import DualTimeSettings, UnsteadyRun

SOLVER_VERSION = 3  # bumped when the output for given settings changes
# Bumped when the ALE mesh motion changes (keys only motion="ale" results; 2: interior nodes of a
# morphing flap follow the camber line at their own abscissa; 3: a flap at rest leaves the grid
# exactly at rest, so a flap-free prefix is shared between flap kinds in ALE too)
ALE_MESH_VERSION = 3
STEADY_DROP = 1e-8
STEADY_MAX_ITERATIONS = 12000
RETRIES = 2


def cache_dir():
    """Directory of converged steady base flows and shared training prefixes:
    ``$FLUTTER_CACHE_DIR/euler`` or ``<repo>/cache/euler``."""
    return cache_subdir("euler")


def check_grid_and_mach(grid, mach, mach_range):
    if grid not in GRID_LEVELS:
        raise InputError(f"unknown grid {grid!r}; expected one of {', '.join(GRID_LEVELS)}")
    lo, hi = mach_range
    if not (np.isfinite(mach) and lo <= mach <= hi):
        raise InputError(f"mach must be in [{lo:g}, {hi:g}] for the Euler source, got {mach}")


def steady_cache_path(grid_name, mach, alpha_deg=0.0, scheme=None, residual_drop=STEADY_DROP,
                      max_iterations=STEADY_MAX_ITERATIONS, coefficient_tolerance=None, start_from=None):
    """Cache key and file of the `steady_flow` of these arguments (the file may not exist yet).

    Returns
    -------
    key : dict
    path : str
    """
    scheme = SchemeSettings() if scheme is None else scheme
    key = {"grid": grid_name, "mach": float(mach), "alpha_deg": float(alpha_deg), "scheme": scheme.as_dict(),
           "drop": residual_drop, "max_iterations": max_iterations, "version": SOLVER_VERSION,
           "coefficient_tolerance": None if coefficient_tolerance is None else list(coefficient_tolerance)}
    if start_from is not None:
        key["start_from"] = start_from.cache_key
    return key, os.path.join(cache_dir(), f"steady-{key_digest(key)}.npz")


def steady_flow(grid_name, mach, alpha_deg=0.0, scheme=None, residual_drop=STEADY_DROP,
                max_iterations=STEADY_MAX_ITERATIONS, progress=None, cache=True, coefficient_tolerance=None,
                start_from=None):
    """Converged steady flow on grid `grid_name`, by grid sequencing from the coarsest grid.

    Each finer nested grid starts from the prolonged solution of the one below (`start_from`:
    a given converged flow on the next coarser grid, with a `cache_key`, instead). The result is
    cached (``cache_dir()``, written atomically) keyed by everything that determines it.
    `scheme` defaults to `SchemeSettings()`.

    Returns
    -------
    flow : EulerFlow
    history : ndarray
        RMS density residual per iteration on the requested grid.
    """
    scheme = SchemeSettings() if scheme is None else scheme
    key, path = steady_cache_path(grid_name, mach, alpha_deg, scheme, residual_drop, max_iterations,
                                  coefficient_tolerance, start_from)
    flow = EulerFlow(make_grid(grid_name), mach, alpha_deg, scheme)
    if cache and os.path.exists(path):
        try:
            with np.load(path) as data:
                if data["w"].shape == flow.w.shape and json.loads(str(data["key"])) == key:
                    flow.w = np.ascontiguousarray(data["w"])
                    flow.circulation = float(data["circulation"])
                    if "scheme_used" in data.files:   # the scheme after a divergence retry
                        flow.scheme = SchemeSettings.from_dict(json.loads(str(data["scheme_used"])))
                    flow.update_far_field()
                    flow.cache_key = key
                    return flow, data["history"].copy()
        except (OSError, ValueError, KeyError):
            pass  # unreadable: recompute and overwrite
    # On divergence (a non-finite residual, or one far above its lowest) the whole sequence restarts
    # from free stream: multigrid falls back to the single grid, the single grid runs with CFL and
    # smoothing reduced by a quarter; twice at most. The scheme that converged is stored with the flow.
    for attempt in range(RETRIES + 1):
        try:
            flow, history = _sequence(grid_name, mach, alpha_deg, scheme, residual_drop, max_iterations, progress,
                                      coefficient_tolerance, start_from)
            break
        except InputError:
            if attempt == RETRIES:
                raise
            scheme = _fallback(scheme)
    if cache:
        savez_atomically(path, w=flow.w, circulation=flow.circulation, history=history,
                         key=json.dumps(key, sort_keys=True), scheme_used=json.dumps(flow.scheme.as_dict()))
    flow.cache_key = key
    return flow, history


def _fallback(scheme):
    """The scheme a diverged steady sequence restarts with (see `steady_flow`)."""
    if scheme.multigrid_levels > 1:
        return replace(scheme, multigrid_levels=1)
    return replace(scheme, cfl=0.75 * scheme.cfl, smoothing=0.75 * scheme.smoothing,
                   normal_smoothing=None if scheme.normal_smoothing is None else 0.75 * scheme.normal_smoothing)


def _sequence(grid_name, mach, alpha_deg, scheme, residual_drop, max_iterations, progress, coefficient_tolerance,
              start_from):
    """Grid sequencing from the coarsest nested grid (or from `start_from`) up to `grid_name`."""
    order = sorted(GRID_LEVELS, key=GRID_LEVELS.get, reverse=True)
    sequence = [name for name in order if GRID_LEVELS[name] >= GRID_LEVELS[grid_name]]
    previous = None
    if start_from is not None:
        sequence, previous = [grid_name], start_from
    for name in sequence:
        level = EulerFlow(make_grid(name), mach, alpha_deg, scheme)
        if previous is not None:
            level.prolong_from(previous)
        final = name == grid_name
        history = level.solve_steady(max_iterations if final else max_iterations // 4,
                                     residual_drop if final else 1e-4, progress=progress if final else None,
                                     coefficient_tolerance=coefficient_tolerance)
        previous = level
    return previous, history


class EulerSource:
    """Unsteady Euler CFD of the NACA 0012 section as a `TrainingSource`.

    Loads are the response to the motion: the load coefficients of the moving section minus
    those of the steady flow at rest (alpha = 0), with the definitions of DESIGN.md
    (reference length 2b, C_m about the elastic axis, C_beta the virtual work of the wall
    pressure on the flap mode).

    Parameters
    ----------
    a, c : float
        Elastic axis and flap hinge [semichords aft of mid-chord].
    flap_order : int
        1 plain, 2..4 morphing.
    mach : float
        In MACH_RANGE.
    grid : str
        Grid name (`grid.GRID_LEVELS`: G0 test grid, G1, G2, G3).
    motion : {"transpiration", "ale"}
    ds : float
        Sample step in s = U t / b [semichords].
    steps_per_sample : int
        Physical BDF2 steps per sample (the motion between samples by cubic Hermite
        interpolation of displacement and rate).
    scheme : SchemeSettings, optional
        Default: `SchemeSettings()`.
    dual_time : DualTimeSettings
    progress : bool or None
        tqdm progress bar over the physical steps (None: only on a terminal).
    """

    NAME = "euler"
    MACH_RANGE = (0.2, 0.9)
    # A CFD source: minutes of CPU per ROM, so reports leave it out unless asked (report.py).
    CFD = True

    def __init__(self, a, c, flap_order, mach, grid="G1", motion="transpiration", ds=0.2,
                 steps_per_sample=1, scheme=None, dual_time=DualTimeSettings(), progress=None):
        check_grid_and_mach(grid, mach, self.MACH_RANGE)
        if motion not in MOTION_MODES:
            raise InputError(f"unknown motion mode {motion!r}; expected one of {', '.join(MOTION_MODES)}")
        if not (np.isfinite(ds) and ds > 0):
            raise InputError(f"Euler source step ds must be positive, got {ds}")
        if int(steps_per_sample) != steps_per_sample or steps_per_sample < 1:
            raise InputError(f"steps_per_sample must be a positive integer, got {steps_per_sample}")
        if not -1.0 <= a <= 1.0 or not -1.0 < c < 1.0:
            raise InputError(f"elastic axis a in [-1, 1] and hinge c in (-1, 1) required, got a={a}, c={c}")
        self.kinematics = SectionKinematics(a, c, flap_order)
        self.a, self.c, self.flap_order = float(a), float(c), int(flap_order)
        self.mach, self.grid, self.motion = float(mach), grid, motion
        self.ds, self.steps_per_sample = float(ds), int(steps_per_sample)
        self.scheme = SchemeSettings() if scheme is None else scheme
        self.dual_time, self.progress = dual_time, progress
        self.last_run = None

    @classmethod
    def for_section(cls, a, c, flap_order, mach, **options):
        """The source for a section (the aero-source registry's constructor)."""
        return cls(a, c, flap_order, mach, **options)

    def settings(self):
        """Everything that determines the output (keys the ROM cache)."""
        ale = {"ale_mesh": ALE_MESH_VERSION} if self.motion == "ale" else {}
        return {**ale, "source": self.NAME, "version": SOLVER_VERSION, "a": self.a, "c": self.c,
                "flap_order": self.flap_order, "mach": self.mach, "grid": self.grid,
                "motion": self.motion, "ds": self.ds, "steps_per_sample": self.steps_per_sample,
                "scheme": self.scheme.as_dict(), "dual_time": self.dual_time.as_dict(),
                "steady": {"residual_drop": STEADY_DROP, "max_iterations": STEADY_MAX_ITERATIONS}}

    def physical_step(self):
        """Physical time step [nominal chords / a_inf] of one BDF2 step."""
        return self.ds / self.steps_per_sample * SEMICHORD / self.mach

    def base_flow(self):
        """The converged steady flow at rest (alpha = 0) the motion starts from (cached, see
        `steady_flow`); a fresh copy each call, as `simulate` advances it in place. The motion
        runs with this source's scheme (its cache key) even where the steady iteration had to
        fall back to another (`steady_flow`'s retries)."""
        flow, _ = steady_flow(self.grid, self.mach, 0.0, self.scheme)
        flow.scheme = self.scheme
        return flow

    def simulate(self, motion: Motion):
        """Load coefficients [C_l, C_m, C_beta] (n, 3) of a sampled motion starting from rest.

        A motion whose flap stays at rest over a leading part of the record (the 3211
        training: plunge and pitch come first) shares that part with every flap kind and hinge,
        in either motion mode: neither the flow nor the grid sees the flap mode there. The
        run's checkpoint at the end of that part (`UnsteadyRun.save_checkpoint`) and its wall
        forces up to there are cached (`shared_prefix_path`), so the next flap's run resumes
        from them; its loads are the same to the last bit as those of the run from rest
        (tests/test_euler_source.py).
        """
        from tqdm import tqdm

        check_motion_step(self, motion)
        run = UnsteadyRun(self.base_flow(), self.kinematics, self.physical_step(), self.motion, self.dual_time)
        inputs, offset = self._step_inputs(motion)

        def sample_of(index):
            sample, remainder = divmod(index - offset, self.steps_per_sample)
            return sample if index >= offset and remainder == 0 else None

        loads = np.empty((motion.n_samples, 3))
        bar = tqdm(total=len(inputs), desc=f"euler {self.grid} M{self.mach:g} {self.motion}", unit="step",
                   disable=(None if self.progress is None else not self.progress), leave=False)
        shared = self._shared_prefix_steps(inputs)
        key, path = self.shared_prefix_path(inputs[:shared]) if shared else (None, None)
        start, prefix_forces = 0, []
        if shared and (saved := run.load_checkpoint(path, key)) is not None:
            for index, forces in enumerate(saved["forces"]):
                if (sample := sample_of(index)) is not None:
                    loads[sample] = run.coefficients(forces, inputs[index, :3]) - run.base_loads
            start = shared
            bar.update(shared)
        for index in range(start, len(inputs)):
            row = inputs[index]
            value = run.step(row[:3], row[3:])
            if (sample := sample_of(index)) is not None:
                loads[sample] = value
            if index < shared:
                prefix_forces.append(run.forces)
                if index + 1 == shared:
                    run.save_checkpoint(path, key, forces=np.array(prefix_forces))
            bar.update()
        bar.close()
        self.last_run = run
        return loads

    def _step_inputs(self, motion):
        """The BDF2 steps' inputs (rows [xi, d xi/ds]) of a sampled motion, and the step index of
        its first sample: the first sample is reached from rest in steps_per_sample steps too."""
        # the vortex solver's sub-step interpolation of a sampled motion (one rule for both sources)
        from flutter_sim.aero.vortex import _hermite_substeps

        sub = _hermite_substeps(motion, self.steps_per_sample)   # ((n-1) m + 1, 6)
        if self.steps_per_sample == 1:
            return sub, 0
        lead = np.linspace(0.0, 1.0, self.steps_per_sample + 1)[1:-1, None] * sub[:1]
        return np.vstack([lead, sub]), len(lead)

    def shared_prefix_file(self, motion):
        """The cache file of `motion`'s flap-free leading part that `simulate` shares between flap
        kinds (it may not exist yet), or None if the motion has no part worth sharing."""
        inputs, _ = self._step_inputs(motion)
        shared = self._shared_prefix_steps(inputs)
        return self.shared_prefix_path(inputs[:shared])[1] if shared else None

    def _shared_prefix_steps(self, inputs):
        """Leading BDF2 steps of `inputs` (rows [xi, d xi/ds]) with the flap exactly at rest, if
        they are worth sharing (at least a tenth of the record); else 0."""
        moving = np.flatnonzero((inputs[:, 2] != 0.0) | (inputs[:, 5] != 0.0))
        steps = int(moving[0]) if moving.size else len(inputs)
        return steps if steps >= max(1, len(inputs) // 10) else 0

    def shared_prefix_path(self, prefix_inputs):
        """Cache key and file of the time levels after the flap-free steps `prefix_inputs`
        (rows [xi, d xi/ds]): the settings without the flap (its order and hinge) and a digest
        of the steps' inputs.

        Returns
        -------
        key : str
            JSON of the key (the checkpoint's).
        path : str
        """
        settings = {name: value for name, value in self.settings().items() if name not in ("flap_order", "c")}
        key = {"shared_prefix": settings,
               "inputs": hashlib.sha256(np.ascontiguousarray(prefix_inputs, dtype=float).tobytes()).hexdigest()}
        return json.dumps(key, sort_keys=True), os.path.join(cache_dir(), f"prefix-{key_digest(key)}.npz")
