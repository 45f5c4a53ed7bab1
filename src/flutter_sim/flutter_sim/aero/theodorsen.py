"""Exact incompressible thin-airfoil aerodynamics of a section with a plain flap.

Theodorsen (1935, NACA Report 496): harmonic loads of a flat plate in plunge, pitch and
plain trailing-edge flap rotation, with the circulatory part weighted by the Theodorsen
function C(k). This is the independent reference the vortex solver and the ROM pipeline are
checked against (p-k flutter at Mach 0).

Conventions (DESIGN.md): x in semichords from mid-chord, elastic axis at x = a, hinge at
x = c; xi = [h/b, alpha, beta] with h positive down, alpha nose up, beta trailing edge down;
C_l positive up, C_m about the elastic axis positive nose up, C_beta the hinge moment positive
trailing edge down; reference length 2b, dynamic pressure 1/2 rho U^2; reduced time
s = U t / b and reduced frequency k = omega b / U.
"""
import numpy as np
from scipy.special import hankel2

from flutter_sim.errors import InputError

# Below this reduced frequency C(k) is taken as its limit 1 (H1(2)/H0(2) diverge at k = 0).
_K_STEADY = 1e-12


def theodorsen_function(k):
    """Theodorsen's function C(k) = H1(2)(k) / (H1(2)(k) + i H0(2)(k)).

    Parameters
    ----------
    k : float or array_like
        Reduced frequency omega b / U, >= 0 [-].

    Returns
    -------
    complex or ndarray of complex
        C(k), same shape as `k`; C(0) = 1.
    """
    k_arr = np.asarray(k, dtype=float)
    if not np.all(np.isfinite(k_arr)) or np.any(k_arr < 0.0):
        raise InputError(f"reduced frequency k must be finite and >= 0, got {k}")
    k_safe = np.where(k_arr > _K_STEADY, k_arr, 1.0)
    h1 = hankel2(1, k_safe)
    h0 = hankel2(0, k_safe)
    value = np.where(k_arr > _K_STEADY, h1 / (h1 + 1j * h0), 1.0 + 0.0j)
    return value[()] if value.ndim == 0 else value


def naca496_T(c, a):
    """Theodorsen's flap functions T1..T14 (NACA Report 496).

    Parameters
    ----------
    c : float
        Hinge position in semichords aft of mid-chord, -1 < c < 1.
    a : float
        Elastic-axis position in semichords aft of mid-chord (T9, T13 and T14 depend on it).

    Returns
    -------
    dict
        ``"T1"`` .. ``"T14"`` -> float.
    """
    if not -1.0 < c < 1.0:
        raise InputError(f"flap hinge position c must lie inside the chord (-1, 1), got {c}")
    if not -1.0 <= a <= 1.0:
        raise InputError(f"elastic axis position a must lie on the chord [-1, 1], got {a}")
    root = np.sqrt(1.0 - c * c)
    acos = np.arccos(c)
    T = {}
    T["T1"] = -root * (2.0 + c * c) / 3.0 + c * acos
    T["T2"] = c * (1.0 - c * c) - root * (1.0 + c * c) * acos + c * acos**2
    T["T3"] = (-(0.125 + c * c) * acos**2 + 0.25 * c * root * acos * (7.0 + 2.0 * c * c)
               - 0.125 * (1.0 - c * c) * (5.0 * c * c + 4.0))
    T["T4"] = -acos + c * root
    T["T5"] = -(1.0 - c * c) - acos**2 + 2.0 * c * root * acos
    T["T6"] = T["T2"]
    T["T7"] = -(0.125 + c * c) * acos + 0.125 * c * root * (7.0 + 2.0 * c * c)
    T["T8"] = -root * (2.0 * c * c + 1.0) / 3.0 + c * acos
    T["T9"] = 0.5 * (root**3 / 3.0 + a * T["T4"])
    T["T10"] = root + acos
    T["T11"] = acos * (1.0 - 2.0 * c) + root * (2.0 - c)
    T["T12"] = root * (2.0 + c) - acos * (2.0 * c + 1.0)
    T["T13"] = -0.5 * (T["T7"] + (c - a) * T["T1"])
    T["T14"] = 1.0 / 16.0 + 0.5 * a * c
    return {name: float(value) for name, value in T.items()}


def harmonic_loads(k, a, c):
    """Aerodynamic transfer matrix of the plain-flap section in harmonic motion.

    For xi = xi0 e^{i k s} the loads are [C_l, C_m, C_beta] = Q(k) xi0 (Theodorsen 1935,
    noncirculatory plus circulatory parts, incompressible).

    Parameters
    ----------
    k : float or array_like
        Reduced frequency omega b / U, >= 0 [-].
    a : float
        Elastic-axis position [semichords aft of mid-chord].
    c : float
        Flap hinge position [semichords aft of mid-chord].

    Returns
    -------
    ndarray of complex, shape (3, 3), or (n, 3, 3) for `k` of shape (n,)
        Column j: [C_l, C_m (about x = a, nose up), C_beta (hinge moment, TE down)] per unit
        amplitude of xi_j, xi = [h/b, alpha, beta].
    """
    k_arr = np.asarray(k, dtype=float)
    C = np.asarray(theodorsen_function(k_arr))
    T = naca496_T(c, a)
    pi = np.pi
    ik = 1j * k_arr
    s1, s2 = ik, -k_arr**2  # d/ds and d2/ds2 of e^{i k s}

    # Downwash at the three-quarter chord (per unit amplitude), which the circulation sees:
    # Q/U = alpha + h' + (1/2 - a) alpha' + T10/pi beta + T11/(2 pi) beta'.
    q_h = s1
    q_alpha = 1.0 + (0.5 - a) * s1
    q_beta = T["T10"] / pi + T["T11"] / (2.0 * pi) * s1

    lift_nc = [pi * s2, pi * (s1 - a * s2), -T["T4"] * s1 - T["T1"] * s2]
    moment_nc = [
        0.5 * pi * a * s2,
        -0.5 * (pi * (0.5 - a) * s1 + pi * (0.125 + a * a) * s2),
        -0.5 * ((T["T4"] + T["T10"])
                + (T["T1"] - T["T8"] - (c - a) * T["T4"] + 0.5 * T["T11"]) * s1
                - (T["T7"] + (c - a) * T["T1"]) * s2),
    ]
    hinge_nc = [
        0.5 * T["T1"] * s2,
        -0.5 * ((-2.0 * T["T9"] - T["T1"] + T["T4"] * (a - 0.5)) * s1 + 2.0 * T["T13"] * s2),
        -0.5 * ((T["T5"] - T["T4"] * T["T10"]) / pi
                - T["T4"] * T["T11"] / (2.0 * pi) * s1 - T["T3"] / pi * s2),
    ]
    downwash = [q_h, q_alpha, q_beta]
    Q = np.empty(k_arr.shape + (3, 3), dtype=complex)
    for j in range(3):
        Q[..., 0, j] = lift_nc[j] + 2.0 * pi * C * downwash[j]
        Q[..., 1, j] = moment_nc[j] + pi * (a + 0.5) * C * downwash[j]
        Q[..., 2, j] = hinge_nc[j] - 0.5 * T["T12"] * C * downwash[j]
    return Q
