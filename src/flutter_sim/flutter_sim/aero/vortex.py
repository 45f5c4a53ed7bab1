"""Linear 2D unsteady discrete-vortex (lumped-vortex) solver: the ROM's training source.

Model (non-dimensional: lengths in b, velocities in U, time s = U t / b, circulation in U b):

* Bound vortices on the chord line, one per panel at its quarter point, collocation at its
  three-quarter point; panels uniform on [-1, c] and on [c, 1], so the hinge is a panel edge
  (the plain flap's kink sits between panels).
* Normal-wash condition at the collocation points from the camber-line motion
  z / b = h/b + (x - a) alpha + phi_n(x) beta (DESIGN.md, z positive down): the induced
  upwash equals -(dz/ds + dz/dx).
* Kelvin's theorem: every time step sheds at the trailing edge a vortex equal to minus the
  change of the total bound circulation. The linear flat wake convects at U, so in the
  section's frame the vortex shed j steps ago sits at x = 1 + (j + 1/4) step (the sheet shed
  during one step lumped at its quarter point, the lattice rule of the bound panels; the time
  step equals the panel width so the wake continues the lattice). The wake is kept for
  `wake_length` semichords behind the trailing edge, which bounds the cost per step; the
  influence of its vortices fades out by a raised cosine over the last half of that
  length (a hard cut leaves an error of order 1/wake_length from the dropped vorticity,
  0.25 % at 300 semichords; the window brings it to 0.015 % for k >= 0.05, 0.15 % at
  k = 0.02). Kelvin's theorem is untouched: only the induced velocity is windowed.
* Gust input (optional): a vertical gust w_g frozen in the flow and convecting with it, given
  as u_g = w_g / U at the leading edge; the point x of the chord sees u_g(s - (x + 1)) (the
  normal-wash of a gust is that of a plunge rate of the same size, delayed by the convection
  from the leading edge). The samples of u_g are interpolated linearly to the lattice steps.
  Referred to the leading edge the response is causal (Sears' function is referred to the
  mid-chord: S_LE(k) = S(k) e^{-i k}).
* Loads from the linearized unsteady Bernoulli equation, Delta p / (rho U^2) =
  gamma + d/ds Gamma(x), with Gamma(x) the bound circulation ahead of x (each panel's
  circulation counted from the panel mid-point); C_m about x = a; C_beta by virtual work of
  the pressure on phi_n. d/ds by second-order backward differences.
* Discretization error: with the time step tied to the panel width a lattice converges as
  e1/N + e2/N^2 (measured: unsteady loads and the plain flap's kink give e1; the steady loads
  of the smooth morphing flaps only e2). The solver runs three nested lattices, N, 2N and
  4N panels (each finer panel half a coarser one), and returns their Richardson
  extrapolation (F_N - 6 F_2N + 8 F_4N) / 3, which removes both terms.
* Sampling: each lattice steps at its panel width (2/N, 1/N, 1/(2N) semichords); the
  sampled motion is brought to those steps by cubic Hermite interpolation of displacement
  and rate, and the loads are returned at the samples. `ds` must be a multiple of 2/N.
* Compressibility: Prandtl-Glauert, every load divided by sqrt(1 - M^2). That is the
  steady (and low-frequency) compressible correction of thin-airfoil theory; it does not
  model the frequency dependence of compressible unsteady flow (finite sound speed,
  Possio's kernel), so it is meant for low reduced frequency and M <= MAX_MACH = 0.7, not
  for transonic flow.

The problem is linear and time-invariant, so each lattice is assembled once as a linear
recursion. Eliminating the bound circulation leaves a scalar recursion for the total bound
circulation (an IIR filter whose order is the number of wake vortices, run by
scipy.signal.lfilter), and the loads are FIR filters of the shed circulation (FFT
convolution): a whole history is computed without a Python loop, at a cost per step of
O(wake vortices) whatever its length.
"""
import numpy as np

from flutter_sim.aero.source import Motion, check_motion_step
from flutter_sim.errors import InputError
from flutter_sim.flaps import mode_shape, mode_slope

MAX_MACH = 0.7
SOLVER_VERSION = 3  # bumped when the output for given settings changes
# The vortex of the sheet shed during one step sits at the sheet's quarter point.
_WAKE_OFFSET = 0.25
# Fraction of the kept wake over which its influence fades out (raised cosine).
_WAKE_TAPER = 0.5


# Richardson weights for nested lattices N, 2N, 4N with errors e1/N + e2/N^2 + ...:
# one level is the plain lattice, two remove e1, three remove e1 and e2.
_RICHARDSON_WEIGHTS = {1: (1.0,), 2: (-1.0, 2.0), 3: (1.0 / 3.0, -2.0, 8.0 / 3.0)}


class VortexLatticeSolver:
    """Unsteady lumped-vortex solver of a thin section with a plain or morphing flap.

    Implements `flutter_sim.aero.source.TrainingSource`.

    Parameters
    ----------
    a : float
        Elastic axis [semichords aft of mid-chord]: pitch axis and C_m reference.
    c : float
        Flap hinge [semichords aft of mid-chord], -1 < c < 1.
    flap_order : int
        Flap mode order n (1 plain, 2..4 morphing; see `flutter_sim.flaps`).
    mach : float
        Free-stream Mach number, 0 <= mach <= MAX_MACH (Prandtl-Glauert scaling).
    n_panels : int
        Panels N of the coarsest lattice (>= 8); the others have 2N and 4N. N is raised to
        the smallest multiple of `n_panels` whose panels on both sides of the hinge are
        within 10 % of the width 2/N with at least two flap panels (the extrapolation
        needs a nearly uniform lattice; e.g. c = 0.75 or 0.9 with n_panels = 20 use 40).
    ds : float
        Sample step in s = U t / b [semichords of travel]; a multiple of 2 / n_panels.
    wake_length : float
        Wake kept behind the trailing edge [semichords].
    levels : int
        Nested lattices combined by Richardson extrapolation: 3 (default) removes the 1/N and
        1/N^2 error terms, 2 the 1/N term, 1 runs the N-panel lattice alone.
    """

    NAME = "vortex"
    MACH_RANGE = (0.0, MAX_MACH)
    GUST = True  # simulate(motion, gust=...) and gust_frequency_response

    @classmethod
    def for_section(cls, a, c, flap_order, mach, **options):
        """The solver of a section (registry entry point; `options` are the keyword arguments)."""
        return cls(a, c, flap_order, mach=mach, **options)

    def __init__(self, a, c, flap_order, mach=0.0, n_panels=20, ds=0.1, wake_length=300.0,
                 levels=3):
        if not -1.0 <= a <= 1.0:
            raise InputError(f"elastic axis a must lie on the chord [-1, 1], got {a}")
        if not -1.0 < c < 1.0:
            raise InputError(f"flap hinge c must lie inside the chord (-1, 1), got {c}")
        if int(flap_order) != flap_order or flap_order < 1:
            raise InputError(f"flap order must be a positive integer, got {flap_order}")
        if not 0.0 <= mach <= MAX_MACH:
            raise InputError(f"mach must be in [0, {MAX_MACH}] for the Prandtl-Glauert vortex "
                             f"solver (subsonic, not transonic), got {mach}")
        if int(n_panels) != n_panels or n_panels < 8:
            raise InputError(f"n_panels must be an integer >= 8, got {n_panels}")
        if not (np.isfinite(ds) and ds > 0):
            raise InputError(f"vortex solver step ds must be positive, got {ds}")
        substeps = ds * n_panels / 2.0
        if round(substeps) < 1 or abs(substeps - round(substeps)) > 1e-9 * substeps:
            raise InputError(f"ds = {ds:g} must be a multiple of the panel width 2/n_panels = "
                             f"{2.0 / n_panels:g}")
        if not wake_length >= 2.0:
            raise InputError(f"wake_length must be at least one chord (2 semichords), got {wake_length}")
        if levels not in _RICHARDSON_WEIGHTS:
            raise InputError(f"levels must be one of {sorted(_RICHARDSON_WEIGHTS)}, got {levels}")
        self.a, self.c, self.flap_order = float(a), float(c), int(flap_order)
        self.mach, self.n_panels, self.ds = float(mach), int(n_panels), float(ds)
        self.wake_length, self.levels = float(wake_length), int(levels)
        self._weights = _RICHARDSON_WEIGHTS[self.levels]
        self.lattice_panels = _coarse_panel_count(self.c, self.n_panels)
        # Lattice `level` has N 2^level panels and steps ds / substeps at its panel width.
        base_substeps = int(round(substeps)) * self.lattice_panels // self.n_panels
        self._substeps = [base_substeps * 2**level for level in range(self.levels)]
        self._lattices = []
        edges = _panel_edges(self.c, self.lattice_panels)
        for level, lattice_substeps in enumerate(self._substeps):
            if level:  # nested: every panel of the coarser lattice split in two
                edges = np.sort(np.concatenate([edges, 0.5 * (edges[:-1] + edges[1:])]))
            self._lattices.append(_Lattice(edges, self.ds / lattice_substeps, self.wake_length, a, c, flap_order))
        self._compressibility = 1.0 / np.sqrt(1.0 - self.mach**2)

    def settings(self):
        """Everything that determines the output (keys the ROM cache)."""
        return {"source": "vortex_lattice", "version": SOLVER_VERSION, "a": self.a, "c": self.c,
                "flap_order": self.flap_order, "mach": self.mach, "n_panels": self.n_panels,
                "ds": self.ds, "wake_length": self.wake_length, "levels": self.levels}

    def simulate(self, motion: Motion, gust=None):
        """Load coefficients for a sampled motion (and gust) starting from rest.

        Parameters
        ----------
        motion : Motion
            Its ``ds`` must equal this solver's ``ds``.
        gust : ndarray, shape (n,), optional
            u_g = w_g / U at the leading edge at the samples of `motion` (w_g upward, so a
            positive gust lifts like a downward plunge rate), zero before the first sample.

        Returns
        -------
        ndarray, shape (n, 3)
            [C_l, C_m (about x = a, nose up), C_beta (generalized force of the flap mode)].
        """
        check_motion_step(self, motion)
        if gust is not None:
            gust = np.asarray(gust, dtype=float)
            if gust.shape != (motion.n_samples,) or not np.all(np.isfinite(gust)):
                raise InputError(f"gust must be {motion.n_samples} finite samples, got shape {gust.shape}")
        loads = sum(weight * lattice.loads(_hermite_substeps(motion, substeps),
                                           None if gust is None else (motion.s, gust))[::substeps]
                    for weight, lattice, substeps in zip(self._weights, self._lattices, self._substeps))
        return self._compressibility * loads

    def gust_frequency_response(self, k):
        """Loads per unit harmonic gust u_g = e^{i k s} at the leading edge.

        Parameters
        ----------
        k : float or array_like
            Reduced frequency [-].

        Returns
        -------
        ndarray of complex, shape (3,), or (n, 3)
            [C_l, C_m, C_beta].
        """
        k_arr = np.asarray(k, dtype=float)
        response = np.array([
            sum(weight * lattice.gust_frequency_response(kk) for weight, lattice in zip(self._weights, self._lattices))
            for kk in np.atleast_1d(k_arr)]) * self._compressibility
        return response[0] if k_arr.ndim == 0 else response

    def frequency_response(self, k):
        """Harmonic response of the lattices (exact for harmonic input at every lattice step).

        `simulate` sees the same response up to the interpolation of the samples: the
        cubic Hermite sub-steps imply a piecewise-linear acceleration, an error of order
        (k ds)^2 / 12 in the apparent-mass loads (measured against Theodorsen over
        0.05 <= k <= 1, fitted from time histories: 0.04 % at ds = 0.05, 0.15 % at ds = 0.1,
        0.3 % at ds = 0.2, 1.1 % at ds = 0.4; scripts/vortex_convergence.py).

        Parameters
        ----------
        k : float or array_like
            Reduced frequency omega b / U [-].

        Returns
        -------
        ndarray of complex, shape (3, 3), or (n, 3, 3) for `k` of shape (n,)
            Column j: [C_l, C_m, C_beta] per unit amplitude of xi_j in xi = xi0 e^{i k s}
            (as `flutter_sim.aero.theodorsen.harmonic_loads`).
        """
        k_arr = np.asarray(k, dtype=float)
        response = np.array([
            sum(weight * lattice.frequency_response(kk) for weight, lattice in zip(self._weights, self._lattices))
            for kk in np.atleast_1d(k_arr)])
        response *= self._compressibility
        return response[0] if k_arr.ndim == 0 else response


def _panel_width_mismatch(c, n_panels):
    """Largest relative deviation of the front and flap panel widths from 2 / n_panels."""
    edges = _panel_edges(c, n_panels)
    return np.max(np.abs(np.diff(edges) * n_panels / 2.0 - 1.0))


def _coarse_panel_count(c, n_panels, max_factor=8, tolerance=0.1):
    """Smallest multiple of n_panels with a nearly uniform lattice and >= 2 flap panels."""
    candidates = [n_panels * m for m in range(1, max_factor + 1)]
    for count in candidates:
        if round(count * (1.0 - c) / 2.0) >= 2 and _panel_width_mismatch(c, count) <= tolerance:
            return count
    return min(candidates, key=lambda count: _panel_width_mismatch(c, count))


def _panel_edges(c, n_panels):
    """Panel edges [semichords]: uniform on [-1, c] and on [c, 1], hinge on an edge."""
    n_flap = min(max(2, round(n_panels * (1.0 - c) / 2.0)), n_panels - 2)
    n_front = n_panels - n_flap
    return np.concatenate([np.linspace(-1.0, c, n_front + 1), np.linspace(c, 1.0, n_flap + 1)[1:]])


def _hermite_substeps(motion, substeps):
    """Inputs [xi, d xi/ds] at `substeps` steps per sample, shape ((n-1) substeps + 1, 6).

    Cubic Hermite interpolation of the displacement from its samples and rates; the rate is
    the interpolant's derivative (equal to the given rate at the samples).
    """
    x, v, ds = motion.displacement, motion.rate, motion.ds
    n = x.shape[0]
    if substeps == 1 or n == 1:
        return np.hstack([x, v])
    tau = np.arange(substeps) / substeps
    h00, h10 = 2 * tau**3 - 3 * tau**2 + 1, tau**3 - 2 * tau**2 + tau
    h01, h11 = -2 * tau**3 + 3 * tau**2, tau**3 - tau**2
    d00, d10 = 6 * tau**2 - 6 * tau, 3 * tau**2 - 4 * tau + 1
    d01, d11 = -6 * tau**2 + 6 * tau, 3 * tau**2 - 2 * tau
    x0, v0, x1, v1 = x[:-1, None], v[:-1, None], x[1:, None], v[1:, None]  # (n-1, 1, 3)
    t = (slice(None), None)  # broadcast the (substeps,) weights over the 3 DOFs
    disp = h00[t] * x0 + h10[t] * ds * v0 + h01[t] * x1 + h11[t] * ds * v1
    rate = (d00[t] * x0 + d01[t] * x1) / ds + d10[t] * v0 + d11[t] * v1
    disp = np.vstack([disp.reshape(-1, 3), x[-1:]])
    rate = np.vstack([rate.reshape(-1, 3), v[-1:]])
    return np.hstack([disp, rate])


class _Lattice:
    """One lumped-vortex lattice with its wake, stepping at `step` in s."""

    def __init__(self, edges, step, wake_length, a, c, order):
        self.step = step
        n_wake = max(2, int(np.ceil(wake_length / step)))
        width = np.diff(edges)
        x_vortex = edges[:-1] + 0.25 * width
        x_colloc = edges[:-1] + 0.75 * width
        x_jump = edges[:-1] + 0.5 * width
        x_wake = 1.0 + (np.arange(n_wake) + _WAKE_OFFSET) * step

        # Upwash at x_i of a unit clockwise (lift-positive) vortex at x_j.
        bound = -1.0 / (2.0 * np.pi * (x_colloc[:, None] - x_vortex[None, :]))
        wake = -1.0 / (2.0 * np.pi * (x_colloc[:, None] - x_wake[None, :]))
        fade = np.clip((x_wake - 1.0 - (1.0 - _WAKE_TAPER) * wake_length) / (_WAKE_TAPER * wake_length), 0.0, 1.0)
        wake *= (0.5 + 0.5 * np.cos(np.pi * fade))[None, :]
        # Required upwash -(dz/ds + dz/dx) per unit [h/b, alpha, beta, rates].
        upwash = np.zeros((x_colloc.size, 6))
        upwash[:, 1] = -1.0
        upwash[:, 2] = -mode_slope(x_colloc, c, order)
        upwash[:, 3] = -1.0
        upwash[:, 4] = -(x_colloc - a)
        upwash[:, 5] = -mode_shape(x_colloc, c, order)

        # Load functionals of the bound circulation: rows 0-2 act on Gamma (the U gamma term),
        # rows 3-5 on d Gamma / ds (the time derivative of the running circulation).
        length = 1.0 - c
        phi_tail = length**2 / (order + 1) * (1.0 - np.clip((x_jump - c) / length, 0.0, None) ** (order + 1))
        functionals = np.vstack([
            np.ones(x_vortex.size),
            0.5 * (a - x_vortex),
            -0.5 * mode_shape(x_vortex, c, order),
            1.0 - x_jump,
            0.5 * (a * (1.0 - x_jump) - 0.5 * (1.0 - x_jump**2)),
            -0.5 * phi_tail,                                      # -1/2 int_{x_jump}^1 phi_n dx
        ])

        # With the newest shed vortex = -(sigma^n - sigma^{n-1}), sigma = total bound circulation:
        # K Gamma^n = upwash u^n - wake_0 sigma^{n-1} - sum_{j>=1} wake_j shed^{n-j},
        # K = bound - wake_0 1^T. Only sigma = 1^T Gamma and the six functionals of Gamma are
        # needed, so K is solved from the left for those seven rows (cost N^2 + N M, not N^2 M).
        import scipy.linalg  # here: the registry imports this module to check a scenario (numpy only)

        lu = scipy.linalg.lu_factor(bound - np.outer(wake[:, 0], np.ones(x_colloc.size)))
        rows = scipy.linalg.lu_solve(lu, np.vstack([np.ones(x_vortex.size), functionals]).T, trans=1).T
        sigma_row, load_rows = rows[0], rows[1:]                   # (N,), (6, N)
        self.sigma_input = sigma_row @ upwash                      # (6,)
        sigma_wake = sigma_row @ wake[:, 1:]                       # (M-1,)
        # sigma^n + g sigma^{n-1} + sum_{j>=1} beta_j (sigma^{n-j-1} - sigma^{n-j}) = F^n
        self.sigma_denominator = np.concatenate(
            [[1.0, sigma_row @ wake[:, 0] - sigma_wake[0]], -np.diff(sigma_wake), sigma_wake[-1:]])
        self.load_input = load_rows @ upwash                       # (6, 6)
        # Gust: point x_i sees u_g delayed by x_i + 1; its required upwash is -u_g there.
        self.gust_delay = x_colloc + 1.0
        self.gust_rows = -np.vstack([sigma_row, load_rows])        # (7, N)
        self.load_sigma = load_rows @ wake[:, 0]                   # (6,)
        # Kernel of sum_{j>=1} load_wake_j shed^{n-j}, delayed one step.
        self.load_wake = np.hstack([np.zeros((6, 1)), load_rows @ wake[:, 1:]])

    def loads(self, inputs, gust=None):
        """Loads [C_l, C_m, C_beta], shape (n, 3), for inputs [xi, rate] (n, 6) from rest.

        ``gust``: optional (sample times s, u_g at the leading edge), interpolated linearly.
        """
        import scipy.signal

        n = inputs.shape[0]
        sigma_forcing = inputs @ self.sigma_input
        load_forcing = inputs @ self.load_input.T
        if gust is not None:
            sample_s, u_g = gust
            s = np.arange(n) * self.step
            forcing = np.zeros((n, 7))
            for delay, row in zip(self.gust_delay, self.gust_rows.T):
                forcing += np.outer(np.interp(s - delay, sample_s, u_g, left=0.0), row)
            sigma_forcing = sigma_forcing + forcing[:, 0]
            load_forcing = load_forcing + forcing[:, 1:]
        sigma = scipy.signal.lfilter([1.0], self.sigma_denominator, sigma_forcing)
        sigma_prev = np.concatenate([[0.0], sigma[:-1]])
        shed = sigma_prev - sigma
        projected = (load_forcing - np.outer(sigma_prev, self.load_sigma)
                     - scipy.signal.oaconvolve(shed[None, :], self.load_wake, axes=1)[:, :n].T)
        padded = np.vstack([np.zeros((2, 3)), projected[:, 3:]])
        rate = (3.0 * padded[2:] - 4.0 * padded[1:-1] + padded[:-2]) / (2.0 * self.step)
        return projected[:, :3] + rate

    def frequency_response(self, k):
        """(3, 3) complex response to xi = e^{i k s} sampled at every lattice step."""
        unit = np.vstack([np.eye(3), 1j * k * np.eye(3)])        # (6, 3): [xi; rate]
        return self._harmonic_response(k, self.sigma_input @ unit, self.load_input @ unit)

    def gust_frequency_response(self, k):
        """(3,) complex response to a gust u_g = e^{i k s} at the leading edge."""
        forcing = self.gust_rows @ np.exp(-1j * k * self.gust_delay)
        return self._harmonic_response(k, forcing[:1], forcing[1:, None])[:, 0]

    def _harmonic_response(self, k, sigma_forcing, load_forcing):
        """Loads (3, m) of harmonic forcings of sigma (m,) and of the load functionals (6, m)."""
        z_inv = np.exp(-1j * k * self.step)
        powers = z_inv ** np.arange(self.sigma_denominator.size)
        sigma = sigma_forcing / (self.sigma_denominator @ powers)
        shed = (z_inv - 1.0) * sigma
        wake = self.load_wake @ powers[:self.load_wake.shape[1]]
        projected = load_forcing - np.outer(self.load_sigma, z_inv * sigma) - np.outer(wake, shed)
        rate = (3.0 - 4.0 * z_inv + z_inv**2) / (2.0 * self.step)
        return projected[:3] + rate * projected[3:]
