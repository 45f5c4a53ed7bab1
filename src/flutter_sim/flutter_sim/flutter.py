"""Flutter by the root-locus method (paper Sec. 3.1): eigenvalues over v*, tracked mode by mode.

The structural modes of a state matrix ``A(v*)`` (time tau = omega_alpha t, first
``n_structural`` states = [xi, d xi / d tau]) are followed from low speed by eigenvalue
continuity (steps are halved until every branch has one unambiguous successor). The first
crossing of Re(lambda) = 0 on a grid of speeds is refined by bisection. The same tracking and
bisection serve any state matrix (open loop, or closed loop with controller states appended)
and the p-k method (:mod:`flutter_sim.pk`), which supplies its own branch update.

Limitations: a mode that goes unstable and stable again between two grid speeds is missed;
only oscillatory structural branches are followed (a static divergence shows up only if a
tracked branch reaches the real axis and crosses zero). The bisection brackets v*_f to
``rtol``; how well the eigenvalues themselves are resolved depends on the conditioning of the
state matrix (for the ROM-based model of Eq. 13 a change of state coordinates moves v*_f by
about 1e-5 relative). Mode names come from the start of each branch; where two branches veer
past each other close to an exceptional point, which of them goes unstable can depend on small
model differences.
"""
from dataclasses import asdict, dataclass
from typing import Callable, Optional

import numpy as np

from .aero.registry import DEFAULT_SOURCE

DOF_NAMES = ("plunge", "pitch", "flap")
# Successive branch points must be this much closer to their predecessor than any rival.
_AMBIGUITY_RATIO = 0.5
_MAX_HALVINGS = 14
# Re(lambda) above this fraction of |lambda| counts as unstable: round-off of an undamped
# eigenvalue (Re = 0 exactly) must not.
_GROWTH_TOL = 1e-9


def _unstable(branches):
    lam = branches.eigenvalues
    return bool(np.any(lam.real > _GROWTH_TOL * np.maximum(1.0, np.abs(lam))))


@dataclass(frozen=True)
class FlutterResult:
    """Flutter point of one configuration.

    Attributes
    ----------
    flutter_speed : float
        v*_f = U_f / (b omega_alpha sqrt(mu)).
    flutter_speed_reduced : float
        U_f / (b omega_alpha) = v*_f sqrt(mu).
    frequency_ratio : float
        omega_f / omega_alpha = Im(lambda) at the crossing (tau time).
    reduced_frequency : float
        k_f = omega_f b / U_f.
    unstable_mode : str
        Dominant structural DOF of the branch that crosses (``plunge``, ``pitch``, ``flap``).
    mu : float
        Mass ratio used to convert v* to U / (b omega_alpha).
    eigenvalue : complex
        The crossing eigenvalue (Re ~ 0).
    """

    flutter_speed: float
    flutter_speed_reduced: float
    frequency_ratio: float
    reduced_frequency: float
    unstable_mode: str
    mu: float
    eigenvalue: complex

    def as_dict(self):
        """JSON-friendly dict (eigenvalue as [re, im])."""
        out = asdict(self)
        out["eigenvalue"] = [self.eigenvalue.real, self.eigenvalue.imag]
        return out


@dataclass(frozen=True)
class Branches:
    """Tracked structural branches at one speed: ``eigenvalues`` (n_modes,) complex."""

    v_star: float
    eigenvalues: np.ndarray


@dataclass(frozen=True)
class RootLocus:
    """Tracked structural eigenvalues over speed.

    Attributes
    ----------
    v_star : ndarray, (n_v,)
    eigenvalues : ndarray of complex, (n_v, n_modes)
        Column j follows branch ``mode_names[j]`` (tau time).
    mode_names : tuple of str
    """

    v_star: np.ndarray
    eigenvalues: np.ndarray
    mode_names: tuple


def _dominant_dof_names(shapes, labels=None):
    """Unique DOF name per mode from |displacement part| of its eigenvector, (n_modes, n_dof).

    ``labels`` name the DOFs (default: plunge, pitch, flap for three, ``dof<i>`` otherwise).
    """
    from scipy.optimize import linear_sum_assignment  # here: importing this module stays numpy-only

    weights = np.abs(shapes) / np.linalg.norm(shapes, axis=1, keepdims=True)
    rows, cols = linear_sum_assignment(-weights)
    names = [None] * len(shapes)
    if labels is None:
        labels = DOF_NAMES if shapes.shape[1] == len(DOF_NAMES) else [f"dof{i}" for i in range(shapes.shape[1])]
    for r, c in zip(rows, cols):
        names[r] = labels[c]
    return tuple(names)


def match_branches(previous, candidates):
    """Assign each previous eigenvalue its nearest candidate (one-to-one).

    Returns
    -------
    matched : ndarray of complex, (n_modes,)
    unambiguous : bool
        True when every match is closer than ``_AMBIGUITY_RATIO`` times the distance from the
        previous eigenvalue to any other candidate.
    """
    from scipy.optimize import linear_sum_assignment

    distance = np.abs(candidates[None, :] - previous[:, None])
    rows, cols = linear_sum_assignment(distance)
    matched = candidates[cols]
    best = distance[rows, cols]
    others = distance.copy()
    others[rows, cols] = np.inf
    rival = others.min(axis=1) if len(candidates) > 1 else np.full(len(previous), np.inf)
    unambiguous = bool(np.all(best <= _AMBIGUITY_RATIO * rival))
    return matched, unambiguous


class StateMatrixTracker:
    """Branch update for a state-matrix callable: eigenvalues of A(v*) by continuity.

    Parameters
    ----------
    state_matrix : callable
        ``state_matrix(v_star) -> (n, n) ndarray`` in tau time.
    n_structural : int
        Number of leading structural states [xi, d xi / d tau] (6 for the 3-DOF section).
    """

    def __init__(self, state_matrix, n_structural=6):
        self.state_matrix = state_matrix
        self.n_structural = n_structural

    def _candidates(self, v_star):
        lam = np.linalg.eigvals(self.state_matrix(v_star))
        scale = max(1.0, float(np.max(np.abs(lam))))
        # Upper half plane: one member per complex pair (real eigenvalues included).
        return lam[lam.imag >= -1e-12 * scale]

    def start(self, v_star):
        """Oscillatory structural branches at ``v_star`` and their names.

        The structural block A[:n_s, :n_s] at low speed is the structural system plus small
        aerodynamic terms; its oscillatory eigenvalues seed the branches in the full matrix.
        """
        a = np.asarray(self.state_matrix(v_star))
        ns = self.n_structural
        lam_s, vec_s = np.linalg.eig(a[:ns, :ns])
        upper = np.argsort(lam_s.imag)[-(ns // 2):]
        upper = upper[np.argsort(lam_s[upper].imag)]
        seeds = lam_s[upper]
        matched, _ = match_branches(seeds, self._candidates(v_star))
        names = _dominant_dof_names(vec_s[: ns // 2, upper].T)
        return Branches(v_star, matched), names

    def advance(self, branches, v_star, depth=0):
        """Branches at ``v_star`` continued from ``branches`` (halving the step if ambiguous)."""
        matched, unambiguous = match_branches(branches.eigenvalues, self._candidates(v_star))
        if unambiguous or depth >= _MAX_HALVINGS:
            return Branches(v_star, matched)
        middle = self.advance(branches, 0.5 * (branches.v_star + v_star), depth + 1)
        return self.advance(middle, v_star, depth + 1)


def track(tracker, v_grid):
    """Tracked branches at every speed of ``v_grid`` (increasing), as a :class:`RootLocus`."""
    v_grid = np.asarray(v_grid, dtype=float)
    branches, names = tracker.start(v_grid[0])
    rows = [branches.eigenvalues]
    for v in v_grid[1:]:
        branches = tracker.advance(branches, v)
        rows.append(branches.eigenvalues)
    return RootLocus(v_grid, np.array(rows), names)


def first_crossing(tracker, v_min, v_max, *, mu, n_grid=40, rtol=1e-6):
    """First crossing of Re(lambda) = 0 by a tracked branch, refined by bisection.

    Parameters
    ----------
    tracker : object
        Has ``start(v) -> (Branches, names)`` and ``advance(Branches, v) -> Branches``.
    v_min, v_max : float
        Speed range in v*; all branches must be stable at ``v_min``.
    mu : float
        Mass ratio (for ``flutter_speed_reduced``).
    n_grid : int
        Number of speeds of the scan (linear in v*).
    rtol : float
        Relative width of the final bracket on v*.

    Returns
    -------
    FlutterResult or None
        None when no branch crosses in [v_min, v_max].
    """
    if not 0.0 < v_min < v_max:
        raise ValueError(f"need 0 < v_min < v_max, got {v_min}, {v_max}")
    branches, names = tracker.start(v_min)
    if _unstable(branches):
        raise ValueError(f"a structural branch is already unstable at v_min = {v_min}")
    for v in np.linspace(v_min, v_max, n_grid)[1:]:
        upper = tracker.advance(branches, v)
        if _unstable(upper):
            break
        branches = upper
    else:
        return None
    # The first branch to cross inside the bracket (several may cross in one grid step).
    lower = branches
    while upper.v_star - lower.v_star > rtol * upper.v_star:
        middle = tracker.advance(lower, 0.5 * (lower.v_star + upper.v_star))
        if _unstable(middle):
            upper = middle
        else:
            lower = middle
    mode = int(np.argmax(upper.eigenvalues.real))
    v_f = 0.5 * (lower.v_star + upper.v_star)
    # The unstable side: at a coalescence the stable side's frequencies differ from omega_f
    # by O(sqrt(bracket)), the unstable pair's by O(bracket).
    eigenvalue = complex(upper.eigenvalues[mode])
    frequency = abs(eigenvalue.imag)
    u_reduced = v_f * np.sqrt(mu)
    return FlutterResult(
        flutter_speed=float(v_f), flutter_speed_reduced=float(u_reduced),
        frequency_ratio=float(frequency), reduced_frequency=float(frequency / u_reduced),
        unstable_mode=names[mode], mu=float(mu), eigenvalue=eigenvalue)


def find_flutter(state_matrix: Callable[[float], np.ndarray], v_min, v_max, *, mu, n_structural=6,
                 n_grid=40, rtol=1e-6) -> Optional[FlutterResult]:
    """Flutter speed, frequency and mode of any state matrix A(v*) (open or closed loop).

    Parameters
    ----------
    state_matrix : callable
        ``state_matrix(v_star) -> (n, n)`` in tau time whose first ``n_structural`` states
        are [xi, d xi / d tau].
    v_min, v_max : float
        Scanned speed range in v* (v_min > 0, small: branches are seeded there).
    mu : float
        Mass ratio (converts v* to U / (b omega_alpha)).
    n_structural : int
    n_grid : int
        Scan points; the crossing is then bisected to ``rtol`` relative.
    rtol : float

    Returns
    -------
    FlutterResult or None
        None when no structural branch crosses Re = 0 in the range.
    """
    return first_crossing(StateMatrixTracker(state_matrix, n_structural), v_min, v_max, mu=mu,
                          n_grid=n_grid, rtol=rtol)


def root_locus(state_matrix, v_grid, n_structural=6):
    """Structural branches of ``state_matrix`` over the increasing speeds ``v_grid`` (RootLocus)."""
    return track(StateMatrixTracker(state_matrix, n_structural), v_grid)


def plot_root_locus(loci, path, titles=None, flutter_results=None):
    """Root-locus figure (paper Fig. 6 / 12): one panel per locus, branches coloured by mode.

    Parameters
    ----------
    loci : sequence of RootLocus
    path : str or path-like
        PNG file to write.
    titles : sequence of str, optional
    flutter_results : sequence of (FlutterResult or None), optional
        Marks the crossing eigenvalue of each panel.
    """
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = len(loci)
    cols = min(n, 2)
    rows = (n + cols - 1) // cols
    fig, axes = plt.subplots(rows, cols, figsize=(5.5 * cols, 4.2 * rows), squeeze=False)
    colours = {"plunge": "tab:blue", "pitch": "tab:red", "flap": "tab:green"}
    for i, locus in enumerate(loci):
        ax = axes.flat[i]
        for j, name in enumerate(locus.mode_names):
            lam = locus.eigenvalues[:, j]
            ax.plot(lam.real, lam.imag, ".-", ms=3, lw=1, color=colours.get(name), label=f"{name} mode")
            ax.plot(lam.real[0], lam.imag[0], "o", mfc="none", color=colours.get(name))
        if flutter_results is not None and flutter_results[i] is not None:
            f = flutter_results[i]
            ax.plot(f.eigenvalue.real, f.eigenvalue.imag, "k*", ms=10,
                    label=f"flutter v* = {f.flutter_speed:.4f}")
        ax.axvline(0.0, color="k", lw=0.8)
        ax.set_xlabel("Re(lambda) (tau = omega_alpha t)")
        ax.set_ylabel("Im(lambda) = omega / omega_alpha")
        ax.set_title(titles[i] if titles else "")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8)
    for ax in list(axes.flat)[n:]:
        ax.axis("off")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def flutter_boundary_over_mach(params, flap_kind, machs, v_min=0.02, v_max=2.0, progress=False,
                               aero=DEFAULT_SOURCE):
    """Open-loop flutter boundary v*_f over Mach (paper Fig. 10) from the cached ROMs.

    Parameters
    ----------
    params : SectionParameters
    flap_kind : str
    machs : sequence of float
        Mach numbers inside the training source's range.
    aero : str
        Training source name (`flutter_sim.aero.registry`).
    v_min, v_max : float
        Scanned v* range.
    progress : bool
        Show a progress bar (ROM builds can take seconds each).

    Returns
    -------
    list of (float, FlutterResult or None)
    """
    from tqdm import tqdm

    from .aeroelastic import build_model

    boundary = []
    for mach in tqdm(list(machs), desc=f"flutter boundary ({flap_kind}, {aero})", unit="Mach",
                     disable=not progress):
        model = build_model(params, flap_kind, mach, aero)
        boundary.append((float(mach), find_flutter(model.state_matrix, v_min, v_max, mu=params.mu)))
    return boundary


def plot_flutter_boundary(boundaries, path, references=None):
    """Flutter boundary figure (paper Fig. 10): v*_f over Mach, one line per flap kind.

    Parameters
    ----------
    boundaries : dict
        ``{flap_kind: [(mach, FlutterResult or None), ...]}``.
    path : str or path-like
        PNG file.
    references : dict, optional
        ``{label: [(mach, v_star), ...]}`` drawn as markers for comparison.
    """
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4.2))
    for kind, boundary in boundaries.items():
        points = [(m, r.flutter_speed) for m, r in boundary if r is not None]
        if points:
            ax.plot(*zip(*points), "o-", label=kind)
    for (label, points), marker in zip((references or {}).items(), ("k*", "rx", "g+")):
        ax.plot(*zip(*points), marker, ms=9, label=label)
    ax.set_xlabel("Mach number")
    ax.set_ylabel("flutter speed v*_f")
    ax.grid(True, alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def flutter_boundaries_by_source(params, flap_kinds, machs, sources, v_min=0.02, v_max=2.0, progress=False):
    """Fig. 10 boundaries of several flaps and aerodynamic sources.

    Parameters
    ----------
    params : SectionParameters
    flap_kinds : sequence of str
    machs : sequence of float
        Requested Mach numbers; each source runs those inside its ``MACH_RANGE``.
    sources : sequence of str
        Registry names (`flutter_sim.aero.registry`), e.g. ``("vortex", "possio")``.

    Returns
    -------
    dict
        ``{source: {flap_kind: [(mach, FlutterResult or None), ...]}}``.
    """
    from .aero.registry import mach_range

    boundaries = {}
    for source in sources:
        low, high = mach_range(source)
        inside = [m for m in machs if low <= m <= high]
        boundaries[source] = {kind: flutter_boundary_over_mach(params, kind, inside, v_min, v_max, progress, source)
                              for kind in flap_kinds}
    return boundaries


def plot_flutter_boundaries_by_source(boundaries, path):
    """Paper Fig. 10 layout: v*_f (left) and omega_f / omega_alpha (right) over Mach.

    One colour per flap kind, one line style per source; the marker says which structural
    branch goes unstable (o plunge, s pitch, ^ flap).

    Parameters
    ----------
    boundaries : dict
        As returned by :func:`flutter_boundaries_by_source`.
    path : str or path-like
        PNG file.
    """
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.lines import Line2D

    colours = dict(zip(("plain", "morph2", "morph3", "morph4"), ("tab:blue", "tab:orange", "tab:green", "tab:red")))
    styles = ["-", "--", ":", "-."]
    markers = {"plunge": "o", "pitch": "s", "flap": "^"}
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.6))
    for (source, by_flap), style in zip(boundaries.items(), styles):
        for kind, boundary in by_flap.items():
            points = [(m, r) for m, r in boundary if r is not None]
            if not points:
                continue
            machs = [m for m, _ in points]
            for ax, value in zip(axes, (lambda r: r.flutter_speed, lambda r: r.frequency_ratio)):
                ax.plot(machs, [value(r) for _, r in points], style, color=colours.get(kind), lw=1.2)
                for m, r in points:
                    ax.plot(m, value(r), markers.get(r.unstable_mode, "x"), color=colours.get(kind), ms=6,
                            mfc="none" if style != "-" else colours.get(kind))
    axes[0].set_ylabel("flutter speed v*_f")
    axes[1].set_ylabel("flutter frequency omega_f / omega_alpha")
    for ax in axes:
        ax.set_xlabel("Mach number")
        ax.grid(True, alpha=0.3)
    handles = ([Line2D([], [], color=c, label=k) for k, c in colours.items()]
               + [Line2D([], [], color="k", ls=s, label=src) for src, s in zip(boundaries, styles)]
               + [Line2D([], [], color="k", ls="", marker=m, mfc="none", label=f"{b} branch unstable")
                  for b, m in markers.items()])
    axes[1].legend(handles=handles, fontsize=8, loc="best")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path
