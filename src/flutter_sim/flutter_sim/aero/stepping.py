"""Aerodynamic sources stepped one sample at a time, for coupling to the structure.

`AeroStepper` is the small protocol the full-order plant (`flutter_sim.full_plant`) couples
to: the loads at the end of the next step for a given end state of the section motion, without
and with advancing the source. `VortexStepper` implements it with the lattices of
`flutter_sim.aero.vortex` (their linear recursion run sample by sample instead of over a whole
record).

Motion vectors are [xi, d xi/ds] (6,) or [xi, d xi/ds, d2 xi/ds2] (9,): xi = [h/b, alpha,
beta] and their derivatives in aerodynamic time s = U t / b; loads are [C_l, C_m, C_beta]
(conventions in DESIGN.md). Why the accelerations: with a trapezoidal structural update,
x_1 - x_0 = dt (v_0 + v_1) / 2, the cubic Hermite interpolant of the end points has the
constant acceleration (v_1 - v_0) / dt, a first-order value at the end; the apparent-mass
loads, which follow the acceleration, then make the coupled scheme first order in time. The
quintic interpolant with the structure's end accelerations keeps it second order.
"""
from typing import Optional, Protocol, runtime_checkable

import numpy as np

from flutter_sim.errors import InputError

from . import vortex


@runtime_checkable
class AeroStepper(Protocol):
    """An aerodynamic source advanced one step of ``ds`` at a time.

    Attributes
    ----------
    ds : float
        Aerodynamic time of one step [semichords of travel].
    motion_size : int
        6: the end points are [xi, d xi/ds]; 9: [xi, d xi/ds, d2 xi/ds2].
    """

    ds: float
    motion_size: int

    def reset(self):
        """Back to rest (no motion, no wake)."""
        ...

    def trial(self, start, end):
        """Loads (3,) at the end of the next step if the motion goes from ``start`` (6,) to
        ``end`` (6,); the source's state is not changed (may be called many times per step)."""
        ...

    def commit(self, start, end):
        """Take the step from ``start`` to ``end`` for real; loads (3,) at its end."""
        ...

    def load_jacobian(self) -> Optional[np.ndarray]:
        """d loads(end) / d end, (3, motion_size), for the coupling's implicit update (None: unknown)."""
        ...


# Hermite bases on [0, 1] (coefficients of t^0 .. t^5) of the end values at t = 0 and t = 1:
# displacement, derivative (times the step), and for the quintic the second derivative (times
# the step squared).
_CUBIC_BASIS = ((np.array([1, 0, -3, 2, 0, 0]), np.array([0, 1, -2, 1, 0, 0])),
                (np.array([0, 0, 3, -2, 0, 0]), np.array([0, 0, -1, 1, 0, 0])))
_QUINTIC_BASIS = ((np.array([1, 0, 0, -10, 15, -6]), np.array([0, 1, 0, -6, 8, -3]),
                   np.array([0, 0, 0.5, -1.5, 1.5, -0.5])),
                  (np.array([0, 0, 0, 10, -15, 6]), np.array([0, 0, 0, -4, 7, -3]),
                   np.array([0, 0, 0, 0.5, -1.0, 0.5])))
INTERPOLATIONS = ("cubic", "quintic")


def _hermite_weights(substeps, ds, interpolation="cubic"):
    """Weights of the sub-step inputs [xi, rate] on the step's start and end, each (m, 6, n).

    The end points are [xi, d xi/ds] (n = 6, cubic Hermite interpolation of the
    displacement, as `vortex._hermite_substeps`) or [xi, d xi/ds, d2 xi/ds2] (n = 9, quintic);
    the rate is the interpolant's derivative; sub-steps at j / m, j = 1..m (the last one is
    the end point).
    """
    basis = _CUBIC_BASIS if interpolation == "cubic" else _QUINTIC_BASIS
    tau = np.arange(1, substeps + 1) / substeps
    powers = tau[:, None] ** np.arange(6)[None, :]                      # (m, 6)
    slopes = np.hstack([np.zeros((substeps, 1)), powers[:, :5] * np.arange(1, 6)])
    eye = np.eye(3)
    weights = []
    for end_basis in basis:
        w = np.zeros((substeps, 6, 3 * len(end_basis)))
        for order, coefficients in enumerate(end_basis):
            scale = ds ** order
            w[:, :3, 3 * order:3 * order + 3] = (scale * powers @ coefficients)[:, None, None] * eye
            w[:, 3:, 3 * order:3 * order + 3] = (scale / ds * slopes @ coefficients)[:, None, None] * eye
        weights.append(w)
    return tuple(weights)


class LatticeStepper:
    """One `vortex._Lattice` advanced sample by sample, from rest.

    The lattice's recursion (see `vortex._Lattice.loads`) in terms of the history
    h = [sigma^{n-1}, ..., sigma^{n-M}] of the total bound circulation::

        sigma^n = sigma_input . u^n - den[1:] . h
        p^n     = load_input u^n - K h,      K_j = load_sigma delta_{j1} + lw_{j-1} - lw_j
        loads^n = p^n[:3] + (3 p^n[3:] - 4 p^{n-1}[3:] + p^{n-2}[3:]) / (2 step)

    so one sample costs one (7, M) matrix-vector product. The history lives in a buffer
    written forward (compacted when full), so a sample never copies it.

    Parameters
    ----------
    lattice : vortex._Lattice
    """

    _SPARE = 4096  # samples written before the buffer is compacted

    def __init__(self, lattice):
        self.step = lattice.step
        denominator = lattice.sigma_denominator
        self.memory = denominator.size - 1
        load_wake = np.hstack([lattice.load_wake, np.zeros((6, 1))])
        kernel = load_wake[:, :-1] - load_wake[:, 1:]
        kernel[:, 0] += lattice.load_sigma
        # Rows: sigma, then the six load functionals; columns in chronological order.
        self._history_rows = np.ascontiguousarray(np.vstack([denominator[1:], kernel])[:, ::-1])
        self._input_rows = np.vstack([lattice.sigma_input, lattice.load_input])   # (7, 6)
        self._buffer = np.zeros(self.memory + self._SPARE)
        self.reset()

    def reset(self):
        self._buffer[:] = 0.0
        self._next = self.memory
        self._rate_history = np.zeros((2, 3))   # p^{n-1}[3:], p^{n-2}[3:]

    def ensure_room(self, samples):
        """Compact the buffer so that ``samples`` more can be written without moving it."""
        if self._next + samples > self._buffer.size:
            if samples > self._SPARE:
                raise ValueError(f"a step of {samples} lattice samples exceeds the buffer")
            self._buffer[:self.memory] = self._buffer[self._next - self.memory:self._next]
            self._next = self.memory

    def advance(self, inputs):
        """Run the samples ``inputs`` (m, 6) after the committed history, without committing.

        The circulations are written after the committed history (`commit` keeps them).

        Returns
        -------
        sigma : (m,) array
        rate_history : (2, 3) array
            [p^{n}[3:], p^{n-1}[3:]] after the last sample.
        loads : (3,) array
            At the last sample.
        """
        self.ensure_room(len(inputs))
        buffer, start = self._buffer, self._next
        p1, p2 = self._rate_history
        projected = None
        for j, u in enumerate(inputs):
            at = start + j
            values = self._input_rows @ u - self._history_rows @ buffer[at - self.memory:at]
            buffer[at] = values[0]
            projected = values[1:]
            p1, p2, last = projected[3:], p1, p2
        loads = projected[:3] + (3.0 * p1 - 4.0 * p2 + last) / (2.0 * self.step)
        return buffer[start:start + len(inputs)].copy(), np.array([p1, p2]), loads

    def commit(self, sigma, rate_history):
        """Keep ``sigma`` (m,) as the next history samples and the new ``rate_history``."""
        self._buffer[self._next:self._next + len(sigma)] = sigma
        self._next += len(sigma)
        self._rate_history = rate_history


def _nested_edges(solver):
    """Panel edges of each of the solver's lattices (each finer one halves every panel)."""
    edges = vortex._panel_edges(solver.c, solver.lattice_panels)
    levels = [edges]
    for _ in range(1, solver.levels):
        edges = np.sort(np.concatenate([edges, 0.5 * (edges[:-1] + edges[1:])]))
        levels.append(edges)
    return levels


class VortexStepper:
    """`AeroStepper` of the vortex-lattice solver at a loop step ``ds``.

    The solver's lattices (same panels, wake length, Richardson levels and Prandtl-Glauert
    factor) step at sub-steps of ``ds``: the coarsest lattice takes ``substeps`` per step
    (default: ``ds`` over its panel width, rounded, at least 1), each finer one twice as many
    as the one before, so every lattice samples the step's end and the Richardson combination
    is taken there. With ``ds`` a multiple of the panel width the lattices are the solver's
    own (the time step equals the panel width, `simulate` is reproduced to round-off);
    otherwise the time step is the panel width times a fixed ratio on every level, which keeps
    the error form e1/N + e2/N^2 that the extrapolation removes. The motion between the
    step's ends is the cubic Hermite interpolant of their displacement and rate, as in
    `VortexLatticeSolver.simulate`.

    The problem is linear, so the loads and the new history are an affine function of the
    end point: ``trial`` runs the step once with the end at rest (cached until `commit`) and
    adds the precomputed response to the end point, and `commit` costs no second run.

    Parameters
    ----------
    solver : vortex.VortexLatticeSolver
    ds : float
        Aerodynamic time of one step [semichords], > 0.
    substeps : int, optional
        Coarsest lattice's samples per step.
    """

    def __init__(self, solver, ds, substeps=None, interpolation="quintic"):
        if not (np.isfinite(ds) and ds > 0):
            raise InputError(f"vortex stepper step ds must be positive, got {ds}")
        width = 2.0 / solver.lattice_panels
        if substeps is None:
            substeps = max(1, int(round(ds / width)))
        if int(substeps) != substeps or substeps < 1:
            raise InputError(f"substeps must be a positive integer, got {substeps}")
        if interpolation not in INTERPOLATIONS:
            raise InputError(f"interpolation must be one of {', '.join(INTERPOLATIONS)}, got {interpolation!r}")
        self.solver, self.ds, self.substeps = solver, float(ds), int(substeps)
        self.interpolation = interpolation
        self.motion_size = 6 if interpolation == "cubic" else 9
        self.step_to_panel_ratio = ds / substeps / width
        self._weights = solver._weights
        self._scale = solver._compressibility
        self._lattices = []
        self._hermite = []
        for level, edges in enumerate(_nested_edges(solver)):
            count = self.substeps * 2**level
            lattice = vortex._Lattice(edges, self.ds / count, solver.wake_length, solver.a, solver.c,
                                      solver.flap_order)
            self._lattices.append(LatticeStepper(lattice))
            self._hermite.append(_hermite_weights(count, self.ds, interpolation))
        self._end_response = self._unit_end_response()
        self._jacobian = np.column_stack([self._combine([run[2] for run in response])
                                          for response in self._end_response])
        self.reset()

    @classmethod
    def for_source(cls, source, ds, **options):
        """The stepper of a `vortex.VortexLatticeSolver` (the full-plant registry entry point)."""
        return cls(source, ds, **options)

    def settings(self):
        return {"stepper": "vortex", "solver": self.solver.settings(), "ds": self.ds,
                "substeps": self.substeps, "interpolation": self.interpolation}

    def reset(self):
        for lattice in self._lattices:
            lattice.reset()
        self._free = None

    def _run(self, start, end):
        """Per lattice (sigma, rate_history, loads) of the step, not committed."""
        return [lattice.advance(w_start @ start + w_end @ end)
                for lattice, (w_start, w_end) in zip(self._lattices, self._hermite)]

    def _combine(self, loads):
        return self._scale * sum(weight * value for weight, value in zip(self._weights, loads))

    def _unit_end_response(self):
        """Response of every lattice from rest to a unit end point, per component of the end."""
        zero = np.zeros(self.motion_size)
        responses = []
        for column in np.eye(self.motion_size):
            responses.append(self._run(zero, column))
            for lattice in self._lattices:
                lattice.reset()
        return responses

    def load_jacobian(self):
        """d loads(end) / d end (3, motion_size): the loads' response to the end point (exact)."""
        return self._jacobian.copy()

    def _free_run(self, start):
        if self._free is None or not np.array_equal(self._free[0], start):
            self._free = (start.copy(), self._run(start, np.zeros(self.motion_size)))
        return self._free[1]

    def trial(self, start, end):
        start, end = np.asarray(start, dtype=float), np.asarray(end, dtype=float)
        free = self._free_run(start)
        return self._combine([run[2] for run in free]) + self._jacobian @ end

    def commit(self, start, end):
        start, end = np.asarray(start, dtype=float), np.asarray(end, dtype=float)
        free = self._free_run(start)
        loads = []
        for level, (lattice, (sigma, rate_history, level_loads)) in enumerate(zip(self._lattices, free)):
            sigma = sigma + sum(e * r[level][0] for e, r in zip(end, self._end_response) if e != 0.0)
            rate_history = rate_history + sum(e * r[level][1] for e, r in zip(end, self._end_response) if e != 0.0)
            lattice.commit(sigma, rate_history)
            loads.append(level_loads)
        self._free = None
        return self._combine(loads) + self._jacobian @ end

    def step_motion(self, motion):
        """Loads (n, 3) of a sampled motion (`source.Motion`, its ds = this ``ds``, at rest at its
        first sample), stepped sample by sample: with cubic interpolation, the solver's
        `simulate` one step at a time (the quintic one would need the accelerations)."""
        if self.interpolation != "cubic":
            raise InputError("step_motion needs the cubic interpolation (a Motion has no accelerations)")
        return commit_motion(self, motion)


def commit_motion(stepper, motion):
    """Loads (n, 3) of `motion` (at rest at its first sample, whose row is left 0) from
    ``stepper.commit`` sample by sample after ``stepper.reset()``: what a stepper's
    ``step_motion`` runs once it has checked the motion fits it."""
    states = np.hstack([motion.displacement, motion.rate])
    if np.any(states[0] != 0.0):
        raise InputError("step_motion needs a motion at rest at its first sample")
    stepper.reset()
    loads = np.zeros((motion.n_samples, 3))
    for n in range(1, motion.n_samples):
        loads[n] = stepper.commit(states[n - 1], states[n])
    return loads
