"""Closed-loop flutter: stability of plant + LQG compensator over speed (paper Fig. 14).

Two closed loops at a plant speed v*:

- fixed: the compensator designed once at a design speed v*_d and held (what a real controller
  does); its closed-loop matrix at v* couples A(v*), B(v*) with the compensator of A(v*_d).
- scheduled: the compensator redesigned at every v* (the upper bound). By the separation
  principle its poles are eig(A - B K) and eig(A - L C), stable wherever (A, B) is stabilisable
  and (A, C) detectable, so in practice it keeps stability over the whole scanned range.

The closed-loop flutter speed follows the open loop's convention: scanning up from the bottom
of the scan range (``SPEED_RANGE_RATIOS[0]`` times v*_f), the first speed at which any
closed-loop root, structural or compensator, reaches Re = 0 (grid, then bisection to 1e-6).
A fixed design can destabilise the wing below its design speed, so that is where its flutter
speed then lies; a loop unstable already at the bottom has the bottom as its flutter speed
(mode named). For the fixed design `FixedDesignStability` also tells whether the loop is stable
at v*_d and the stable interval that contains v*_d. `flutter_sim.flutter.find_flutter` follows
only the structural branches, so the closed loop uses this spectral-abscissa search; for the
open loop both agree (tested). Limitation: an unstable window narrower than one scan step
(1/(N_GRID - 1) of the range) can be missed.

The compensator is designed on `lqg.control_model` (balanced ROM); every closed-loop matrix here
couples it with the full model, the plant the simulation runs.
"""
from dataclasses import dataclass
from typing import Optional

import numpy as np
from tqdm import tqdm

from flutter_sim.flutter import DOF_NAMES, root_locus

from . import lqg

# The scan covers [LOW, HIGH] times the open-loop flutter speed, on N_GRID speeds.
SPEED_RANGE_RATIOS = (0.2, 2.5)
N_GRID = 60
BISECTION_RTOL = 1e-6


@dataclass(frozen=True)
class StabilityLimit:
    """Where a closed loop loses stability along a scan of speeds.

    Attributes
    ----------
    speed : float or None
        First v* along the scan at which a root reaches Re = 0; ``scan_start`` when the loop is
        unstable there already; None when stable over the whole scan.
    scan_start, scan_end : float
        The scan (v*), in scan order (a downward scan has ``scan_end < scan_start``).
    eigenvalue : complex or None
        The crossing root (tau time), or the least stable one at ``scan_start``.
    mode : str or None
        ``plunge``/``pitch``/``flap`` (dominant displacement of the plant part of the
        eigenvector), ``divergence (<dof>)`` for a real root, or ``compensator`` (eigenvector
        mostly in compensator states).
    """

    speed: Optional[float]
    scan_start: float
    scan_end: float
    eigenvalue: Optional[complex] = None
    mode: Optional[str] = None

    @property
    def unstable_at_start(self):
        """True when the loop is unstable at the first speed of the scan."""
        return self.speed is not None and self.speed == self.scan_start

    def as_dict(self):
        return {"speed": self.speed, "scan_start": self.scan_start, "scan_end": self.scan_end,
                "unstable_at_start": self.unstable_at_start, "mode": self.mode,
                "eigenvalue": None if self.eigenvalue is None else [self.eigenvalue.real, self.eigenvalue.imag]}


def fixed_closed_loop_matrix(model, design, v_star):
    """Closed-loop state matrix of the full model at v* with a compensator designed elsewhere
    (`lqg.design_for_model`), state [x; x_hat]."""
    A, B = model.state_matrices(v_star)
    return design.closed_loop_matrix(A, B, model.measurement_matrix(design.outputs))


def scheduled_closed_loop_matrix(model, v_star, q=lqg.DEFAULT_STATE_WEIGHT,
                                 r=lqg.DEFAULT_CONTROL_WEIGHT, **noise):
    """Closed-loop state matrix of the full model at v* with the compensator designed at v*."""
    return fixed_closed_loop_matrix(model, lqg.design_for_model(model, v_star, q, r, **noise), v_star)


def spectral_abscissa(matrix):
    """Largest real part of the eigenvalues of ``matrix``."""
    return float(np.max(np.linalg.eigvals(matrix).real))


def _unstable_root(matrix):
    """Eigenvalue and eigenvector of largest real part."""
    eigenvalues, vectors = np.linalg.eig(matrix)
    i = int(np.argmax(eigenvalues.real))
    return eigenvalues[i], vectors[:, i]


def _mode_name(eigenvalue, vector, n_plant):
    plant, compensator = vector[:n_plant], vector[n_plant:]
    if np.linalg.norm(compensator) > 0 and np.linalg.norm(plant) < 1e-3 * np.linalg.norm(compensator):
        return "compensator"
    dof = DOF_NAMES[int(np.argmax(np.abs(plant[:3])))]
    # A real root through zero is a static (divergence-type) loss of stability.
    return f"divergence ({dof})" if abs(eigenvalue.imag) < 1e-6 else dof


def stability_limit(state_matrix, v_start, v_end, n_plant, n_grid=N_GRID, rtol=BISECTION_RTOL,
                    progress=False):
    """First speed from ``v_start`` towards ``v_end`` where the spectral abscissa reaches 0.

    Parameters
    ----------
    state_matrix : callable
        v* -> (N, N) closed-loop matrix, plant states first.
    v_start, v_end : float
        Scan range (v*); ``v_end < v_start`` scans downwards.
    n_plant : int
        Number of plant states (the rest are compensator states), for naming the mode.
    n_grid : int
        Scan points including both ends, linear in v*.
    rtol : float
        Relative width of the final bracket.
    progress : bool
        tqdm bar over the scan.

    Returns
    -------
    StabilityLimit
        ``speed = v_start`` (with the least stable root) when unstable at ``v_start``.
    """
    def limit_at(speed):
        eigenvalue, vector = _unstable_root(state_matrix(speed))
        return StabilityLimit(float(speed), float(v_start), float(v_end), complex(eigenvalue),
                              _mode_name(eigenvalue, vector, n_plant))

    speeds = np.linspace(v_start, v_end, n_grid)
    stable = None
    for v in tqdm(speeds, desc="closed-loop scan", leave=False, disable=not progress):
        if spectral_abscissa(state_matrix(v)) >= 0:
            if stable is None:
                return limit_at(v_start)
            unstable = v
            break
        stable = v
    else:
        return StabilityLimit(None, float(v_start), float(v_end))
    while abs(unstable - stable) > rtol * abs(unstable):
        middle = 0.5 * (stable + unstable)
        if spectral_abscissa(state_matrix(middle)) >= 0:
            unstable = middle
        else:
            stable = middle
    return limit_at(0.5 * (stable + unstable))


@dataclass(frozen=True)
class StableInterval:
    """The speed interval of a stable closed loop around a given speed.

    Attributes
    ----------
    lower : float
        v* where stability is lost going down, or the bottom of the scan when stable down to it.
    upper : float or None
        v* where stability is lost going up; None when stable up to the top of the scan.
    lower_mode, upper_mode : str or None
        The modes that cross there (None at the scan's ends).
    """

    lower: float
    upper: Optional[float]
    lower_mode: Optional[str] = None
    upper_mode: Optional[str] = None


@dataclass(frozen=True)
class FixedDesignStability:
    """Stability over speed of the loop with a compensator designed at v*_d and held fixed.

    Attributes
    ----------
    design_speed : float
        v*_d.
    flutter : StabilityLimit
        First instability scanning up from the bottom of the scan: the closed-loop flutter speed.
    stable_at_design : bool
        The closed loop is stable at v*_d.
    stable_interval : StableInterval or None
        The stable interval containing v*_d (None when unstable at v*_d).
    design : lqg.LQGDesign
        The compensator.
    """

    design_speed: float
    flutter: StabilityLimit
    stable_at_design: bool
    stable_interval: Optional[StableInterval]
    design: object = None

    @property
    def stable_from_bottom(self):
        """True when the loop is stable from the bottom of the scan up to v*_d and beyond."""
        return self.stable_interval is not None and self.stable_interval.lower == self.flutter.scan_start

    def as_dict(self):
        interval = self.stable_interval
        return {"design_speed": self.design_speed, "flutter": self.flutter.as_dict(),
                "stable_at_design": self.stable_at_design, "stable_from_bottom": self.stable_from_bottom,
                "stable_interval": None if interval is None else
                [interval.lower, interval.upper, interval.lower_mode, interval.upper_mode]}


def _speed_range(open_loop, speed_range_ratios):
    return tuple(ratio * open_loop.flutter_speed for ratio in speed_range_ratios)


def fixed_design_stability(model, design, v_design, v_low, v_high, n_grid=N_GRID, progress=False):
    """Closed-loop flutter speed and stable interval of a fixed compensator.

    Parameters
    ----------
    model : AeroelasticModel
        The plant (full model).
    design : lqg.LQGDesign
        Compensator designed at ``v_design``.
    v_design, v_low, v_high : float
        Design speed and scan range (v*), ``v_low < v_design < v_high``.
    n_grid : int
        Scan points per search.
    progress : bool

    Returns
    -------
    FixedDesignStability
    """
    n_plant = model.n_states

    def matrix(v):
        return fixed_closed_loop_matrix(model, design, v)

    flutter = stability_limit(matrix, v_low, v_high, n_plant, n_grid, progress=progress)
    stable_at_design = spectral_abscissa(matrix(v_design)) < 0
    if not stable_at_design:
        interval = None
    elif flutter.speed is None or flutter.speed > v_design:
        interval = StableInterval(float(v_low), flutter.speed, None, flutter.mode)
    else:
        # Unstable somewhere below v*_d: the interval's ends are the first crossings going down
        # and going up from v*_d.
        below = stability_limit(matrix, v_design, v_low, n_plant, n_grid)
        above = stability_limit(matrix, v_design, v_high, n_plant, n_grid)
        interval = StableInterval(float(v_low) if below.speed is None else below.speed, above.speed,
                                  below.mode, above.mode)
    return FixedDesignStability(float(v_design), flutter, bool(stable_at_design), interval, design)


def fixed_design_flutter(model, open_loop, design_speed_ratio=lqg.DEFAULT_DESIGN_SPEED_RATIO,
                         q=lqg.DEFAULT_STATE_WEIGHT, r=lqg.DEFAULT_CONTROL_WEIGHT,
                         speed_range_ratios=SPEED_RANGE_RATIOS, n_grid=N_GRID, progress=False, **noise):
    """`fixed_design_stability` of the LQG designed at ``design_speed_ratio`` times v*_f.

    Parameters
    ----------
    model : AeroelasticModel
    open_loop : flutter_sim.flutter.FlutterResult
        Open-loop flutter of ``model``.
    design_speed_ratio : float
        v*_d / v*_f, inside ``speed_range_ratios``.
    q, r : float
        LQR weights.
    speed_range_ratios : (float, float)
        Scanned range in units of v*_f.
    n_grid : int
    progress : bool
    **noise
        ``process_noise_intensity``, ``measurement_noise_intensity`` of the Kalman filter.

    Returns
    -------
    FixedDesignStability
    """
    v_low, v_high = _speed_range(open_loop, speed_range_ratios)
    v_design = design_speed_ratio * open_loop.flutter_speed
    if not v_low < v_design < v_high:
        raise ValueError(f"design speed ratio {design_speed_ratio} outside the scan {speed_range_ratios}")
    design = lqg.design_for_model(model, v_design, q, r, **noise)
    return fixed_design_stability(model, design, v_design, v_low, v_high, n_grid, progress)


@dataclass(frozen=True)
class ClosedLoopFlutter:
    """Open- and closed-loop flutter of one flap configuration.

    Attributes
    ----------
    open_loop : flutter_sim.flutter.FlutterResult
    fixed_design : FixedDesignStability
        The compensator designed once at v*_d and held.
    scheduled : StabilityLimit
        First instability, scanning up from the bottom, of the compensator redesigned at every
        speed.
    """

    open_loop: object
    fixed_design: FixedDesignStability
    scheduled: StabilityLimit

    @property
    def design_speed(self):
        """v*_d of the fixed design."""
        return self.fixed_design.design_speed

    @property
    def fixed(self):
        """`StabilityLimit` of the fixed design (its closed-loop flutter speed)."""
        return self.fixed_design.flutter

    @staticmethod
    def _increase(limit, v_open):
        return None if limit.speed is None else 100.0 * (limit.speed / v_open - 1.0)

    @property
    def increase_percent_fixed(self):
        """(v*_fc / v*_f - 1) 100, None if no loss of stability was found (negative when the
        fixed design destabilises the wing below the open-loop flutter speed)."""
        return self._increase(self.fixed, self.open_loop.flutter_speed)

    @property
    def increase_percent_scheduled(self):
        return self._increase(self.scheduled, self.open_loop.flutter_speed)


def closed_loop_flutter(model, open_loop, q=lqg.DEFAULT_STATE_WEIGHT, r=lqg.DEFAULT_CONTROL_WEIGHT,
                        design_speed_ratio=lqg.DEFAULT_DESIGN_SPEED_RATIO, speed_range_ratios=SPEED_RANGE_RATIOS,
                        n_grid=N_GRID, progress=False, **noise):
    """Closed-loop flutter for a fixed and a scheduled LQG compensator.

    Parameters
    ----------
    model : AeroelasticModel
    open_loop : flutter_sim.flutter.FlutterResult
        Open-loop flutter of ``model``.
    q, r : float
        LQR weights.
    design_speed_ratio : float
        v*_d / v*_f of the fixed design (default `lqg.DEFAULT_DESIGN_SPEED_RATIO`).
    speed_range_ratios : (float, float)
        Scanned range in units of v*_f.
    n_grid : int
        Scan points per search.
    progress : bool
    **noise
        ``process_noise_intensity``, ``measurement_noise_intensity`` of the Kalman filter.

    Returns
    -------
    ClosedLoopFlutter
    """
    fixed = fixed_design_flutter(model, open_loop, design_speed_ratio, q, r, speed_range_ratios, n_grid,
                                 progress, **noise)
    v_low, v_high = _speed_range(open_loop, speed_range_ratios)

    def scheduled_matrix(v):
        return scheduled_closed_loop_matrix(model, v, q, r, **noise)

    scheduled = stability_limit(scheduled_matrix, v_low, v_high, model.n_states, n_grid, progress=progress)
    return ClosedLoopFlutter(open_loop, fixed, scheduled)


def closed_loop_roots(model, design, v_grid):
    """All closed-loop eigenvalues of the fixed design at each speed, (n_v, N) complex."""
    return np.array([np.linalg.eigvals(fixed_closed_loop_matrix(model, design, v)) for v in v_grid])


def plot_closed_loop_root_locus(model, design, v_grid, path, title="", result=None):
    """Paper Fig. 14: open-loop structural branches and all closed-loop roots over v*.

    Parameters
    ----------
    model : AeroelasticModel
    design : lqg.LQGDesign
        The fixed compensator.
    v_grid : (n_v,) array
        Increasing speeds, starting low enough for the open-loop branches to be stable.
    path : str
        PNG file.
    title : str
    result : ClosedLoopFlutter, optional
        Marks the open- and closed-loop crossings.
    """
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    locus = root_locus(lambda v: model.state_matrices(v)[0], v_grid)
    roots = closed_loop_roots(model, design, v_grid)
    fig, ax = plt.subplots(figsize=(7, 5.5))
    for j, name in enumerate(locus.mode_names):
        lam = locus.eigenvalues[:, j]
        ax.plot(lam.real, lam.imag, "-", lw=1, color="0.5")
    ax.plot([], [], "-", color="0.5", label="open loop, structural branches")
    speeds = np.repeat(v_grid, roots.shape[1])
    points = ax.scatter(roots.real.ravel(), roots.imag.ravel(), c=speeds, s=4, cmap="viridis",
                        label="closed loop, all roots (plant + compensator)")
    fig.colorbar(points, ax=ax, label="v*")
    if result is not None:
        ax.plot(result.open_loop.eigenvalue.real, result.open_loop.eigenvalue.imag, "k*", ms=10,
                label=f"open-loop flutter v* = {result.open_loop.flutter_speed:.4f}")
        if result.fixed.eigenvalue is not None:
            ax.plot(result.fixed.eigenvalue.real, result.fixed.eigenvalue.imag, "r*", ms=10,
                    label=f"closed-loop flutter v* = {result.fixed.speed:.4f}")
    top = 1.3 * max(np.abs(locus.eigenvalues.imag).max(), 1.0)
    ax.set_ylim(-0.05 * top, top)
    left = min(locus.eigenvalues.real.min(), -0.5) * 3.0
    ax.set_xlim(left, 0.3 * abs(left))
    ax.axvline(0.0, color="k", lw=0.8)
    ax.set_xlabel("Re(lambda) (tau = omega_alpha t)")
    ax.set_ylabel("Im(lambda) = omega / omega_alpha")
    ax.set_title(title)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7, loc="upper left")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path
