"""Flow solver on one O-grid: steady (local time steps) and dual-time unsteady iterations.

Non-dimensional variables: free-stream density 1 and speed of sound 1 (p_inf = 1/gamma), the
free-stream velocity M (cos alpha, sin alpha), lengths in nominal chords, time t a_inf / (1
nominal chord); aerodynamic time s = U t / b is then s = M t / b with b the semichord in
nominal chords (`motion.SEMICHORD`).

Stability note (measured): the five-stage scheme with residual smoothing runs at CFL 4 with
smoothing 0.4 on these O-grids; CFL 6 with smoothing 0.75 (stable on a circular cylinder's
polar grid) diverges in the cells along the grid line leaving the sharp trailing edge.

Low Mach (measured on G0, alpha 0, from free stream, single grid): the smoothing across the
grid lines (j, wall to far field) lets a global acoustic mode grow in pseudo time (pressure, not
entropy; radially standing, over the whole domain), the faster the lower the Mach number: x4.5
per 250 iterations at Mach 0.3, x2.8 at 0.35, x1.6 at 0.4, decaying at 0.5; without the normal
smoothing the single grid converged slowly (Mach 0.3: 4e-5 in 1500 iterations) and the G1 base
flow at Mach 0.4 not at all (a ROM's held-out NRMSE of 42 %). Multigrid (the default) damps that
mode: with smoothing in both directions it converges to 1e-8 at Mach 0.3 (G0: 399 cycles; G1:
475) and 0.4 (G1: 721), and diverges without the normal smoothing (G1, Mach 0.3-0.8, within 40
cycles), so one scheme serves every Mach number.
"""
import ctypes
import functools
from dataclasses import dataclass, asdict

import numpy as np

from flutter_sim.errors import InputError

from . import kernels
from .grid import make_grid, GRID_LEVELS

GAMMA = kernels.GAMMA
# A steady iteration whose residual rises this far above its lowest value has diverged (measured:
# multigrid on G1 at Mach 0.85 reached 2.4e-8 of its first residual, then rose to 0.13 of it by
# iteration 12,000; converging or stalling iterations stay far below the factor).
LOST_CONVERGENCE_FACTOR = 1e4
# The point-vortex far-field correction is centred at the quarter chord.
VORTEX_CENTRE = (0.25, 0.0)


#: glibc ``mallopt`` parameter numbers (malloc.h) and the values :func:`retain_freed_memory` sets.
_M_TRIM_THRESHOLD, _M_MMAP_THRESHOLD = -1, -3
#: Arrays above this many bytes come from ``mmap`` (glibc's largest default).
MMAP_THRESHOLD_BYTES = 32 << 20
#: Free memory at the top of the heap beyond this is handed back to the kernel.
TRIM_THRESHOLD_BYTES = 1 << 30


@functools.cache
def retain_freed_memory():
    """Ask the C allocator to keep the memory the solver frees, for the process's lifetime.

    The iterations allocate and free temporaries of the grid's size every cycle (5 MB per
    state-sized array on G3). glibc's default handed them back to the kernel (heap trimming, a
    fresh ``mmap`` per large array) and the kernel zeroed and faulted them in again each time:
    measured per multigrid cycle, 19,000 page faults and 39 ms of system time on G3 (18 % of the
    cycle's CPU), 1,300 faults and 6 % on G2, none on G1. With the heap kept, 60 faults on G3 and
    no system time; the arithmetic is the same. Process-wide, once; a no-op without glibc.

    Returns
    -------
    bool
        Whether both settings were taken.
    """
    try:
        mallopt = ctypes.CDLL(None).mallopt
    except (OSError, AttributeError):
        return False
    mmap_set = mallopt(_M_MMAP_THRESHOLD, MMAP_THRESHOLD_BYTES)
    trim_set = mallopt(_M_TRIM_THRESHOLD, TRIM_THRESHOLD_BYTES)
    return bool(mmap_set and trim_set)


@dataclass(frozen=True)
class SchemeSettings:
    """Numerical settings of the JST scheme and its pseudo-time iteration.

    Attributes
    ----------
    k2, k4 : float
        JST second- and fourth-difference dissipation coefficients.
    cfl : float
        Pseudo-time CFL number of the five-stage scheme with residual smoothing.
    smoothing : float
        Implicit residual smoothing coefficient around the airfoil (i), and across the grid
        lines (j) unless `normal_smoothing` is given.
    normal_smoothing : float or None
        Smoothing coefficient across the grid lines (None: `smoothing`).
    multigrid_levels : int
        Grids of the FAS multigrid hierarchy at most (1: the single grid).
    steady_correction, dual_time_correction : float
        Fraction of each coarse-level correction added to the finer level in steady and in dual
        time iterations (`multigrid` module note: why under-relaxed, and why differently).
    """

    k2: float = 0.5
    k4: float = 1.0 / 32.0
    cfl: float = 4.0
    smoothing: float = 0.4
    normal_smoothing: float = None
    multigrid_levels: int = 4
    steady_correction: float = 0.5
    dual_time_correction: float = 0.6

    @property
    def normal(self):
        """The smoothing coefficient across the grid lines (j)."""
        return self.smoothing if self.normal_smoothing is None else self.normal_smoothing

    def as_dict(self):
        """The settings (keys of the caches); ``normal_smoothing`` only when set and the
        multigrid settings only with more than one level, so the keys of the settings without
        them are those from before they existed."""
        settings = asdict(self)
        if self.normal_smoothing is None:
            del settings["normal_smoothing"]
        if self.multigrid_levels == 1:
            for name in ("multigrid_levels", "steady_correction", "dual_time_correction"):
                del settings[name]
        return settings

    @classmethod
    def from_dict(cls, settings):
        """The settings whose `as_dict` is `settings` (keys left out there take the values
        `as_dict` leaves them out at, not the defaults)."""
        return cls(**{"multigrid_levels": 1, **settings})


def grid_metrics(x, y):
    """Face area vectors and cell areas of an O-grid's nodes (ni, nj + 1).

    Returns
    -------
    sxi, syi : (ni, nj); sxj, syj : (ni, nj + 1); vol : (ni, nj)
    """
    xp = np.vstack([x, x[:1]])
    yp = np.vstack([y, y[:1]])
    dxi, dyi = np.diff(x, axis=1), np.diff(y, axis=1)     # node (i,j) -> (i,j+1)
    sxi, syi = dyi, -dxi
    dxj, dyj = np.diff(xp, axis=0), np.diff(yp, axis=0)   # node (i,j) -> (i+1,j)
    sxj, syj = -dyj, dxj
    vol = 0.5 * ((xp[1:, 1:] - xp[:-1, :-1]) * (yp[:-1, 1:] - yp[1:, :-1])
                 - (xp[:-1, 1:] - xp[1:, :-1]) * (yp[1:, 1:] - yp[:-1, :-1]))
    return (np.ascontiguousarray(sxi), np.ascontiguousarray(syi), np.ascontiguousarray(sxj),
            np.ascontiguousarray(syj), np.ascontiguousarray(vol))


def free_stream(mach, alpha_rad):
    """Free-stream primitive state [rho, u, v, p]."""
    return np.array([1.0, mach * np.cos(alpha_rad), mach * np.sin(alpha_rad), 1.0 / GAMMA])


def conserved(rho, u, v, p):
    return np.stack([rho, rho * u, rho * v, p / (GAMMA - 1.0) + 0.5 * rho * (u * u + v * v)], axis=-1)


class EulerFlow:
    """The discrete flow on one grid: state, geometry, boundary data and the iterations.

    Parameters
    ----------
    grid : Grid
    mach : float
        Free-stream Mach number.
    alpha_deg : float
        Free-stream angle of attack [deg].
    scheme : SchemeSettings, optional
        Default: `SchemeSettings()`.
    """

    def __init__(self, grid, mach, alpha_deg=0.0, scheme=None):
        retain_freed_memory()
        self.grid, self.mach = grid, float(mach)
        self.scheme = SchemeSettings() if scheme is None else scheme
        self.alpha = np.radians(alpha_deg)
        ni, nj = grid.shape
        self.set_geometry(grid.x, grid.y)
        self.gi = np.zeros((ni, nj))
        self.gj = np.zeros((ni, nj + 1))
        self.wall_flux = np.zeros(ni)
        self.dsx = np.zeros(ni)
        self.dsy = np.zeros(ni)
        state = free_stream(self.mach, self.alpha)
        self.w = np.ascontiguousarray(np.broadcast_to(conserved(*state), (ni, nj, 4)).copy())
        self.circulation = 0.0
        self.vortex_correction = True
        self._multigrid = None
        self._no_forcing = np.zeros((ni, nj, 4))   # the single grid's forcing term
        self.update_far_field()

    def set_geometry(self, x, y):
        """Nodes (ni, nj + 1) of the current grid; face vectors and areas follow."""
        self.x, self.y = np.asarray(x, float), np.asarray(y, float)
        self.sxi, self.syi, self.sxj, self.syj, self.vol = grid_metrics(self.x, self.y)
        if np.any(self.vol <= 0):
            raise InputError(f"grid {self.grid.name}: {np.sum(self.vol <= 0)} cells with non-positive area")
        # wall face mid-points
        xp, yp = np.append(self.x[:, 0], self.x[0, 0]), np.append(self.y[:, 0], self.y[0, 0])
        self.wall_mid = (0.5 * (xp[1:] + xp[:-1]), 0.5 * (yp[1:] + yp[:-1]))

    # ---- far field --------------------------------------------------------------------
    def update_far_field(self):
        """Free-stream state per far-field face, with the compressible point-vortex correction."""
        rho, u, v, p = free_stream(self.mach, self.alpha)
        ni = self.grid.shape[0]
        xp, yp = np.append(self.x[:, -1], self.x[0, -1]), np.append(self.y[:, -1], self.y[0, -1])
        dx = 0.5 * (xp[1:] + xp[:-1]) - VORTEX_CENTRE[0]
        dy = 0.5 * (yp[1:] + yp[:-1]) - VORTEX_CENTRE[1]
        far = np.empty((ni, 4))
        if self.vortex_correction and self.circulation != 0.0:
            r, theta = np.hypot(dx, dy), np.arctan2(dy, dx)
            beta = np.sqrt(1.0 - self.mach**2)
            factor = self.circulation * beta / (2.0 * np.pi * r * (1.0 - (self.mach * np.sin(theta - self.alpha))**2))
            uf, vf = u + factor * np.sin(theta), v - factor * np.cos(theta)
            c2 = 1.0 + 0.5 * (GAMMA - 1.0) * (self.mach**2 - uf**2 - vf**2)
            rhof = c2 ** (1.0 / (GAMMA - 1.0))
            far[:] = np.column_stack([rhof, uf, vf, rhof * c2 / GAMMA])
        else:
            far[:] = [rho, u, v, p]
        self.far = far

    # ---- loads ------------------------------------------------------------------------
    def wall_pressure(self):
        """Wall pressure per wall face (ni,) [p / (rho_inf a_inf^2)]."""
        p = np.empty(self.w.shape[:2])
        kernels.pressure(self.w, p)
        pw = np.empty(p.shape[0])
        kernels.wall_pressure(p, pw)
        return pw

    def wall_forces(self):
        """Force per wall face on the body (ni, 2), from p - p_inf."""
        dp = self.wall_pressure() - 1.0 / GAMMA
        return -np.column_stack([dp * self.sxj[:, 0], dp * self.syj[:, 0]])

    def pressure_coefficient(self):
        """(x, C_p) at the wall face mid-points."""
        q = 0.5 * self.mach**2
        return self.wall_mid[0], (self.wall_pressure() - 1.0 / GAMMA) / q

    def steady_coefficients(self, moment_x=0.25, chord=1.0):
        """C_l, C_d (wind axes) and C_m about (moment_x, 0) nose up, on reference `chord`."""
        force = self.wall_forces()
        fx, fy = force.sum(axis=0)
        ca, sa = np.cos(self.alpha), np.sin(self.alpha)
        q = 0.5 * self.mach**2
        xm, ym = self.wall_mid
        moment = -np.sum((xm - moment_x) * force[:, 1] - ym * force[:, 0])
        return {"cl": (fy * ca - fx * sa) / (q * chord), "cd": (fx * ca + fy * sa) / (q * chord),
                "cm": moment / (q * chord**2)}

    # ---- iterations -------------------------------------------------------------------
    def iterate(self, w_n=None, w_nm1=None, vol_n=None, vol_nm1=None, dt=0.0):
        """One pseudo-time iteration (steady if dt == 0); returns the RMS density residual."""
        s = self.scheme
        if s.multigrid_levels > 1:
            if self._multigrid is None or self._multigrid.levels != s.multigrid_levels:
                from .multigrid import Multigrid
                self._multigrid = Multigrid(self, s.multigrid_levels)
            return self._multigrid.cycle(w_n, w_nm1, vol_n, vol_nm1, dt)
        if dt <= 0.0:
            w_n = w_nm1 = self.w
            vol_n = vol_nm1 = self.vol
        return kernels.pseudo_iteration(
            self.w, w_n, w_nm1, self.vol, vol_n, vol_nm1, float(dt), s.cfl, s.smoothing, s.normal, s.k2, s.k4,
            self.sxi, self.syi, self.sxj, self.syj, self.gi, self.gj, self.wall_flux, self.dsx,
            self.dsy, self.far, self._no_forcing)

    def residual(self):
        res = np.empty_like(self.w)
        s = self.scheme
        kernels.residual(self.w, s.k2, s.k4, self.sxi, self.syi, self.sxj, self.syj, self.gi,
                         self.gj, self.wall_flux, self.dsx, self.dsy, self.far, res)
        return res

    def solve_steady(self, max_iterations=20000, residual_drop=1e-10, progress=None, check_every=50,
                     coefficient_tolerance=None, window=500):
        """Iterate to a steady state: until the density residual has dropped by `residual_drop`,
        or (if `coefficient_tolerance` = (cl, cd, cm) is given) until C_l, C_d and C_m each
        changed by less than their tolerance over the last `window` iterations.

        Returns
        -------
        history : ndarray
            RMS density residual per iteration.
        """
        history = []
        first = None
        previous = None
        lowest = np.inf
        for iteration in range(max_iterations):
            rms = self.iterate()
            if not np.isfinite(rms):
                raise InputError(f"Euler solver diverged (non-finite residual) at Mach {self.mach:g}, "
                                 f"grid {self.grid.name}, steady iteration {iteration}")
            lowest = min(lowest, rms)
            if rms > LOST_CONVERGENCE_FACTOR * lowest:
                raise InputError(f"Euler solver diverged (the residual rose to {rms / lowest:.1e} x its lowest) at "
                                 f"Mach {self.mach:g}, grid {self.grid.name}, steady iteration {iteration}")
            history.append(rms)
            if first is None:
                first = max(rms, 1e-300)
            # the far-field vortex follows the lift every iteration (a jump every few
            # iterations would kick the residual)
            self.circulation = 0.5 * self.mach * self.steady_coefficients()["cl"]
            self.update_far_field()
            if progress is not None and iteration % check_every == 0:
                progress(iteration, rms / first)
            if rms <= residual_drop * first:
                break
            if coefficient_tolerance is not None and (iteration + 1) % window == 0:
                current = self.steady_coefficients()
                current = np.array([current["cl"], current["cd"], current["cm"]])
                if previous is not None and np.all(np.abs(current - previous) < coefficient_tolerance):
                    break
                previous = current
        return np.asarray(history)

    def prolong_from(self, coarse):
        """Initialize from the solution of the nested grid twice as coarse (injection)."""
        self.w = np.ascontiguousarray(np.repeat(np.repeat(coarse.w, 2, axis=0), 2, axis=1))
        self.circulation = coarse.circulation
        self.update_far_field()
