"""Trailing-edge flaps: the plain flap and the n-th order morphing (cambering) flaps.

The flap of order n deforms the camber line aft of the hinge as ((x - x_h)/l)^n, scaled so
that every order gives the same trailing-edge displacement at the same flap angle beta
(physics-notes). Order 1 is the plain flap (a rigid rotation about the hinge, a kink in the
camber line); orders 2..4 are smooth at the hinge and curve more with growing n.

Two coordinate systems are used:

* the aeroelastic one (DESIGN.md): x in semichords from mid-chord, hinge at x = c,
  flap length l = 1 - c, displacement z positive down, z = b phi_n(x) beta with
  phi_n(x) = l ((x - c)/l)^n (the linear flap mode, beta in rad);
* the geometric one of the paper's Fig. 2: x from the leading edge in chords, camber
  y_c positive up, y_c = -l tan(beta) ((x - x_h)/l)^n.
"""
import numpy as np

from flutter_sim.errors import InputError

FLAP_KINDS = ("plain", "morph2", "morph3", "morph4")
_FLAP_ORDERS = {"plain": 1, "morph2": 2, "morph3": 3, "morph4": 4}


def flap_order(kind):
    """Polynomial order n of a flap kind (plain -> 1, morphN -> N)."""
    try:
        return _FLAP_ORDERS[kind]
    except KeyError:
        raise InputError(f"unknown flap kind {kind!r}; expected one of {', '.join(FLAP_KINDS)}") from None


def resolve_flap_kinds(selection):
    """Flap kinds named by a ``--flap`` value: ``"all"`` or one of `FLAP_KINDS`.

    Returns
    -------
    list of str
    """
    if selection == "all":
        return list(FLAP_KINDS)
    flap_order(selection)
    return [selection]


def _check_mode_arguments(c, order):
    if not -1.0 < c < 1.0:
        raise InputError(f"flap hinge position c must lie inside the chord (-1, 1), got {c}")
    if int(order) != order or order < 1:
        raise InputError(f"flap order must be a positive integer, got {order}")


def mode_shape(x, c, order):
    """Flap mode phi_n(x) = l ((x - c)/l)^n aft of the hinge, 0 ahead of it.

    Parameters
    ----------
    x : array_like
        Chord-wise position [semichords from mid-chord].
    c : float
        Hinge position [semichords from mid-chord].
    order : int
        Flap order n (1 plain, 2..4 morphing).

    Returns
    -------
    ndarray
        phi_n(x) [semichords per rad of beta], displacement positive down; phi_n(1) = l.
    """
    _check_mode_arguments(c, order)
    x = np.asarray(x, dtype=float)
    flap_length = 1.0 - c
    aft = np.clip((x - c) / flap_length, 0.0, None)
    return flap_length * aft**order


def mode_slope(x, c, order):
    """Chord-wise slope d phi_n / dx = n ((x - c)/l)^(n-1) aft of the hinge, 0 ahead of it.

    For the plain flap (n = 1) the slope jumps from 0 to 1 at the hinge; x = c is taken on
    the fixed side.

    Parameters
    ----------
    x : array_like
        Chord-wise position [semichords from mid-chord].
    c : float
        Hinge position [semichords from mid-chord].
    order : int
        Flap order n.

    Returns
    -------
    ndarray
        d phi_n / dx [per rad of beta].
    """
    _check_mode_arguments(c, order)
    x = np.asarray(x, dtype=float)
    aft = (x - c) / (1.0 - c)
    return np.where(aft > 0.0, order * np.clip(aft, 0.0, None) ** (order - 1), 0.0)


def camber_line(x_over_chord, beta_rad, hinge_x_over_chord, order):
    """Camber line y_c(x) = -l tan(beta) ((x - x_h)/l)^n of a flap deflected by beta.

    Parameters
    ----------
    x_over_chord : array_like
        Distance from the leading edge [chords], in [0, 1].
    beta_rad : float
        Flap angle [rad], positive trailing edge down.
    hinge_x_over_chord : float
        Hinge position x_h [chords from the leading edge], in (0, 1).
    order : int
        Flap order n.

    Returns
    -------
    ndarray
        y_c [chords], positive up; y_c(1) = -(1 - x_h) tan(beta) for every order.
    """
    # The geometric camber line is the aeroelastic mode with tan(beta) for beta.
    x_semichord = 2.0 * np.asarray(x_over_chord, dtype=float) - 1.0
    c = 2.0 * hinge_x_over_chord - 1.0
    return -0.5 * np.tan(beta_rad) * mode_shape(x_semichord, c, order)


def naca0012_surface(x_over_chord, beta_rad, hinge_x_over_chord, order, thickness=0.12):
    """Upper and lower surface of a NACA 00xx section with the flap's camber line.

    The NACA four-digit half thickness is laid normal to the camber line (physics-notes).

    Parameters
    ----------
    x_over_chord : array_like, shape (n,)
        Stations along the chord [chords from the leading edge].
    beta_rad, hinge_x_over_chord, order
        As in `camber_line`.
    thickness : float
        Maximum thickness [chords] (0.12 for NACA 0012).

    Returns
    -------
    upper, lower : ndarray, shape (2, n)
        (x, y) of the upper and lower surface [chords].
    """
    x = np.asarray(x_over_chord, dtype=float)
    y_c = camber_line(x, beta_rad, hinge_x_over_chord, order)
    c = 2.0 * hinge_x_over_chord - 1.0
    slope = -np.tan(beta_rad) * mode_slope(2.0 * x - 1.0, c, order)
    theta = np.arctan(slope)
    half = 5.0 * thickness * (0.2969 * np.sqrt(x) - 0.1260 * x - 0.3516 * x**2
                              + 0.2843 * x**3 - 0.1015 * x**4)
    upper = np.array([x - half * np.sin(theta), y_c + half * np.cos(theta)])
    lower = np.array([x + half * np.sin(theta), y_c - half * np.cos(theta)])
    return upper, lower


def plot_flap_shapes(path, beta_deg=15.0, hinge_x_over_chord=0.8):
    """Plot the four flap kinds on a NACA 0012 section (the paper's Fig. 2) as a PNG.

    Parameters
    ----------
    path : str or path-like
        Output PNG file.
    beta_deg : float
        Flap angle [deg], positive trailing edge down.
    hinge_x_over_chord : float
        Hinge position [chords from the leading edge] (0.8 is c = 0.6 semichords).
    """
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    x = 0.5 * (1.0 - np.cos(np.linspace(0.0, np.pi, 301)))  # clustered at both edges
    beta = np.radians(beta_deg)
    fig, axes = plt.subplots(len(FLAP_KINDS), 1, figsize=(7.0, 7.5), sharex=True)
    for ax, kind in zip(axes, FLAP_KINDS):
        order = flap_order(kind)
        upper, lower = naca0012_surface(x, beta, hinge_x_over_chord, order)
        ax.plot(*upper, "k-", lw=1.2)
        ax.plot(*lower, "k-", lw=1.2)
        ax.plot(x, camber_line(x, beta, hinge_x_over_chord, order), "b--", lw=0.9, label="camber line")
        ax.plot(x, np.zeros_like(x), ":", color="0.6", lw=0.8)
        ax.axvline(hinge_x_over_chord, color="0.6", lw=0.6)
        ax.set_title("plain flap" if order == 1 else f"order-{order} morphing flap", fontsize=10)
        ax.set_aspect("equal")
        ax.set_ylim(-0.2, 0.1)
    axes[0].legend(loc="lower left", fontsize=8)
    axes[-1].set_xlabel("x / chord")
    fig.suptitle(f"NACA 0012 with flaps, beta = {beta_deg:g} deg, hinge at {hinge_x_over_chord:g} chord")
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)
