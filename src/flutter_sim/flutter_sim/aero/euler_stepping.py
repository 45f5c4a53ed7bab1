"""`AeroStepper` adapter of the Euler CFD source (`flutter_sim.aero.euler`).

One loop step of ``ds`` is ``substeps`` BDF2 steps of `UnsteadyRun` (by default the source's
``steps_per_sample`` per source sample of ``source.ds`` in the loop step, rounded, at least
one), the motion in between by the cubic Hermite interpolant of the end points' [xi, d xi/ds]
(`vortex._hermite_substeps`, the rule `EulerSource.simulate` uses). A run starts as
`EulerSource.simulate` does: from the cached steady flow, reaching the first sample (at rest)
in one step's worth of BDF2 steps, so that `step_motion` equals `simulate` on the same motion.

`trial` runs the step from an `UnsteadyRun.snapshot` (everything its `step` changes: the flow
state, its time levels and geometry) and restores it; a `commit` to the end point of the last
trial restores that trial's stepped flow instead of running the step again.

The flow is nonlinear, so there is no exact load Jacobian. In transpiration mode at small
amplitude the step is nearly linear in its end point (within 0.5 % at 1e-3,
tests/test_full_plant_euler.py), so `load_jacobian` estimates it once per stepper by
one-sided finite differences of `trial` at the first sample (``motion_size + 1`` trial steps),
and the full plant's Newton iteration on the coupled step contracts by about 1e-4 per pass
(G0, Mach 0.5). ``coupling_tolerance`` (1e-6 of max(1, |z|), the plant's stopping rule) then
ends it after 2-3 passes, leaving the state within 2e-5 of its size of the fixed point: far
below the loads' own accuracy (each BDF2 step converges its inner iterations by two orders of
the residual only). With ALE or at large amplitude the Jacobian from rest is an approximation
(a slower contraction; the plant stops with an error if a step needs more than 20 passes).
"""
import numpy as np

from flutter_sim.errors import InputError

from .source import Motion, check_motion_step
from .stepping import commit_motion
from .vortex import _hermite_substeps

# Finite-difference step of the load Jacobian in each entry of the end point [xi, d xi/ds]:
# small against the loop's motions (1e-3 rad and below), large against round-off.
JACOBIAN_STEP = 1e-5


class EulerStepper:
    """The Euler source stepped one loop step of ``ds`` at a time (see the module docstring).

    Parameters
    ----------
    source : flutter_sim.aero.euler.source.EulerSource
    ds : float
        Aerodynamic time of one loop step [semichords].
    substeps : int, optional
        BDF2 steps per loop step (default: ``source.steps_per_sample`` times ds / source.ds,
        rounded, at least ``source.steps_per_sample``).
    """

    motion_size = 6
    coupling_tolerance = 1e-6

    @classmethod
    def for_source(cls, source, ds, **options):
        """The stepper of an `EulerSource` (the full-plant registry entry point)."""
        return cls(source, ds, **options)

    def __init__(self, source, ds, substeps=None):
        if not (np.isfinite(ds) and ds > 0):
            raise InputError(f"Euler stepper step ds must be positive, got {ds}")
        if substeps is None:
            substeps = source.steps_per_sample * max(1, int(round(ds / source.ds)))
        if int(substeps) != substeps or substeps < 1:
            raise InputError(f"substeps must be a positive integer, got {substeps}")
        self.source, self.ds, self.substeps = source, float(ds), int(substeps)
        self._jacobian = None
        self.reset()

    def settings(self):
        return {"stepper": "euler", "source": self.source.settings(), "ds": self.ds, "substeps": self.substeps}

    def physical_step(self):
        """Physical time of one BDF2 step [nominal chords / a_inf]."""
        from flutter_sim.aero.euler.motion import SEMICHORD

        return self.ds / self.substeps * SEMICHORD / self.source.mach

    def reset(self):
        """From the steady flow, one loop step's worth of BDF2 steps at rest (the first sample)."""
        from flutter_sim.aero.euler.source import steady_flow
        from flutter_sim.aero.euler.unsteady import UnsteadyRun

        src = self.source
        flow, _ = steady_flow(src.grid, src.mach, 0.0, src.scheme)   # cached on disk
        self.run = UnsteadyRun(flow, src.kinematics, self.physical_step(), src.motion, src.dual_time)
        self._last_trial = None
        rest = np.zeros(3)
        for _ in range(self.substeps):
            self.rest_loads = self.run.step(rest, rest)
        if self._jacobian is None:   # once per stepper: the same flow state after every reset
            self._jacobian = self._finite_difference_jacobian()
            self._last_trial = None

    def _advance(self, start, end):
        ends = Motion(self.ds, np.vstack([start[:3], end[:3]]), np.vstack([start[3:6], end[3:6]]))
        loads = None
        for row in _hermite_substeps(ends, self.substeps)[1:]:
            loads = self.run.step(row[:3], row[3:])
        return loads

    def trial(self, start, end):
        """Loads at the end of the step to ``end``; the flow is restored, and the stepped flow
        kept for a `commit` to the same end point (which then costs no second run)."""
        start, end = np.asarray(start, float), np.asarray(end, float)
        saved = self.run.snapshot()
        try:
            loads = self._advance(start, end)
            self._last_trial = (start.copy(), end.copy(), self.run.snapshot(), loads)
            return loads
        finally:
            self.run.restore(saved)

    def commit(self, start, end):
        start, end = np.asarray(start, float), np.asarray(end, float)
        last, self._last_trial = self._last_trial, None
        if last is not None and np.array_equal(last[0], start) and np.array_equal(last[1], end):
            self.run.restore(last[2])
            return last[3]
        return self._advance(start, end)

    def load_jacobian(self):
        """d loads(end) / d end (3, 6): finite differences of `trial` at the first sample."""
        return self._jacobian.copy()

    def _finite_difference_jacobian(self):
        rest = np.zeros(self.motion_size)
        base = self.trial(rest, rest)
        return np.column_stack([(self.trial(rest, JACOBIAN_STEP * unit) - base) / JACOBIAN_STEP
                                for unit in np.eye(self.motion_size)])

    def step_motion(self, motion):
        """Loads (n, 3) of a sampled motion (`source.Motion` at the source's ds, at rest at its
        first sample), stepped sample by sample: `EulerSource.simulate` one step at a time."""
        check_motion_step(self.source, motion)
        if abs(self.ds - self.source.ds) > 1e-9 * self.source.ds or self.substeps != self.source.steps_per_sample:
            raise InputError("step_motion needs the stepper at the source's ds and steps_per_sample")
        loads = commit_motion(self, motion)
        loads[0] = self.rest_loads   # set by the reset inside
        return loads
