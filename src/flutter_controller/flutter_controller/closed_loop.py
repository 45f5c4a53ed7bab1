"""Closed-loop flutter: stability of plant + LQG compensator over speed (paper Fig. 14).

Two closed loops at a plant speed v*:

- fixed: the compensator designed once at a design speed v*_d and held (what a real controller
  does); its closed-loop matrix at v* couples A(v*), B(v*) with the compensator of A(v*_d).
- scheduled: the compensator redesigned at every v* (the upper bound). By the separation
  principle its poles are eig(A - B K) and eig(A - L C), stable wherever (A, B) is stabilisable
  and (A, C) detectable, so in practice it keeps stability over the whole scanned range.

The closed-loop flutter speed is the first speed above v*_d at which any closed-loop root,
structural or compensator, reaches Re = 0 (scan, then bisection). `flutter_sim.flutter.find_flutter`
follows only the structural branches seeded at a low speed, where a fixed design need not be
stable, so the closed loop uses this spectral-abscissa search; for the open loop both agree
(tested). Limitation: an unstable window narrower than one scan step (1/39 of the range) can be
missed.

The compensator is designed on `lqg.control_model` (balanced ROM); every closed-loop matrix here
couples it with the full model, the plant the simulation runs.
"""
from dataclasses import dataclass
from typing import Optional

import numpy as np
from tqdm import tqdm

from flutter_sim.flutter import DOF_NAMES, root_locus

from . import lqg

# The scan covers [LOW, HIGH] times the open-loop flutter speed.
SPEED_RANGE_RATIOS = (0.2, 2.5)
DEFAULT_DESIGN_SPEED_RATIO = 1.0


@dataclass(frozen=True)
class StabilityLimit:
    """Where a closed loop loses stability.

    Attributes
    ----------
    speed : float or None
        v* of the crossing; None when stable up to ``searched_up_to``.
    searched_up_to : float
        Top of the scanned range (v*).
    eigenvalue : complex or None
        The crossing root (tau time).
    mode : str or None
        ``plunge``/``pitch``/``flap`` (dominant displacement of the plant part of the
        eigenvector), ``divergence (<dof>)`` for a real root, or ``compensator`` (eigenvector
        mostly in compensator states).
    """

    speed: Optional[float]
    searched_up_to: float
    eigenvalue: Optional[complex] = None
    mode: Optional[str] = None

    def as_dict(self):
        return {"speed": self.speed, "searched_up_to": self.searched_up_to, "mode": self.mode,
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


def stability_limit(state_matrix, v_start, v_max, n_plant, n_grid=40, rtol=1e-6, progress=False):
    """First speed above ``v_start`` where the spectral abscissa of ``state_matrix(v)`` reaches 0.

    Parameters
    ----------
    state_matrix : callable
        v* -> (N, N) closed-loop matrix, stable at ``v_start``, plant states first.
    v_start, v_max : float
        Scan range (v*).
    n_plant : int
        Number of plant states (the rest are compensator states), for naming the mode.
    n_grid : int
        Scan points, linear in v*.
    rtol : float
        Relative width of the final bracket.
    progress : bool
        tqdm bar over the scan.

    Returns
    -------
    StabilityLimit
    """
    def abscissa(v):
        return np.max(np.linalg.eigvals(state_matrix(v)).real)

    if abscissa(v_start) >= 0:
        raise ValueError(f"the closed loop is not stable at the start speed v* = {v_start:g}")
    lower = v_start
    for v in tqdm(np.linspace(v_start, v_max, n_grid)[1:], desc="closed-loop scan", leave=False,
                  disable=not progress):
        if abscissa(v) >= 0:
            upper = v
            break
        lower = v
    else:
        return StabilityLimit(None, float(v_max))
    while upper - lower > rtol * upper:
        middle = 0.5 * (lower + upper)
        if abscissa(middle) >= 0:
            upper = middle
        else:
            lower = middle
    speed = 0.5 * (lower + upper)
    eigenvalue, vector = _unstable_root(state_matrix(speed))
    return StabilityLimit(float(speed), float(v_max), complex(eigenvalue), _mode_name(eigenvalue, vector, n_plant))


@dataclass(frozen=True)
class ClosedLoopFlutter:
    """Open- and closed-loop flutter of one flap configuration.

    Attributes
    ----------
    open_loop : flutter_sim.flutter.FlutterResult
    design_speed : float
        v*_d of the fixed design.
    fixed, scheduled : StabilityLimit
        Stability limits above v*_d of the fixed and of the scheduled compensator.
    fixed_lower_limit : float or None
        For the fixed design, the highest speed below v*_d at which the closed loop is unstable
        (None: stable over the whole scan below v*_d).
    """

    open_loop: object
    design_speed: float
    fixed: StabilityLimit
    scheduled: StabilityLimit
    fixed_lower_limit: Optional[float]

    @staticmethod
    def _increase(limit, v_open):
        return None if limit.speed is None else 100.0 * (limit.speed / v_open - 1.0)

    @property
    def increase_percent_fixed(self):
        """(v*_fc / v*_f - 1) 100, None if no loss of stability was found."""
        return self._increase(self.fixed, self.open_loop.flutter_speed)

    @property
    def increase_percent_scheduled(self):
        return self._increase(self.scheduled, self.open_loop.flutter_speed)


def closed_loop_flutter(model, open_loop, q=lqg.DEFAULT_STATE_WEIGHT, r=lqg.DEFAULT_CONTROL_WEIGHT,
                        design_speed_ratio=DEFAULT_DESIGN_SPEED_RATIO, speed_range_ratios=SPEED_RANGE_RATIOS,
                        n_grid=40, progress=False, **noise):
    """Closed-loop flutter for a fixed and a scheduled LQG compensator.

    Parameters
    ----------
    model : AeroelasticModel
    open_loop : flutter_sim.flutter.FlutterResult
        Open-loop flutter of ``model``.
    q, r : float
        LQR weights.
    design_speed_ratio : float
        v*_d / v*_f of the fixed design (default 1.0: designed where suppression becomes
        necessary).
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
    v_f = open_loop.flutter_speed
    v_low, v_high = (ratio * v_f for ratio in speed_range_ratios)
    v_design = design_speed_ratio * v_f
    if not v_low < v_design < v_high:
        raise ValueError(f"design speed ratio {design_speed_ratio} outside the scan {speed_range_ratios}")
    design = lqg.design_for_model(model, v_design, q, r, **noise)
    n_plant = model.n_states

    def fixed_matrix(v):
        return fixed_closed_loop_matrix(model, design, v)

    def scheduled_matrix(v):
        return scheduled_closed_loop_matrix(model, v, q, r, **noise)

    fixed = stability_limit(fixed_matrix, v_design, v_high, n_plant, n_grid, progress=progress)
    scheduled = stability_limit(scheduled_matrix, v_design, v_high, n_plant, n_grid, progress=progress)
    # Below the design speed the fixed design need not be stable: scan downwards, by mirroring
    # the speed about v*_d.
    below = stability_limit(lambda u: fixed_matrix(2 * v_design - u), v_design,
                            2 * v_design - v_low, n_plant, n_grid)
    lower = None if below.speed is None else float(2 * v_design - below.speed)
    return ClosedLoopFlutter(open_loop, float(v_design), fixed, scheduled, lower)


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
