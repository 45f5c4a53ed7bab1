"""Vertical gusts: Dryden and von Karman turbulence as shaping filters, and the discrete 1-cosine gust.

Spectra (one-sided, in circular frequency omega [rad/s] of physical time, so that
sigma^2 = int_0^inf Phi d omega), with scale length L [m], intensity sigma [m/s] and the
free-stream speed U [m/s] (Taylor's frozen turbulence: omega = U Omega)::

    Dryden      Phi(omega) = sigma^2 L/(pi U) (1 + 3 (L omega/U)^2) / (1 + (L omega/U)^2)^2
    von Karman  Phi(omega) = sigma^2 L/(pi U) (1 + 8/3 (1.339 L omega/U)^2) / (1 + (1.339 L omega/U)^2)^(11/6)

A shaping filter H(s) driven by white noise of unit intensity (E n(t) n(t') = delta(t - t'))
has one-sided PSD |H(i omega)|^2 / pi, so the Dryden filter is exactly
H(s) = sigma sqrt(L/U) (1 + sqrt(3) T s) / (1 + T s)^2, T = L/U; the von Karman spectrum is
irrational and is approximated by the usual third-order rational filter (MIL-HDBK-1797's
form, numerator 1 + 2.7478 T s + 0.3398 (T s)^2, denominator
1 + 2.9958 T s + 1.9754 (T s)^2 + 0.1539 (T s)^3).

Default levels (typical, from the military turbulence model MIL-F-8785C, low altitude):
"light" turbulence sigma_w = 0.1 W_20 with W_20 = 15 kt (the wind at 20 ft), 0.772 m/s, and the
low-altitude scale length L_w = h at h = 1000 ft, 304.8 m (the top of its low-altitude band).

Discrete gust (CS-25.341 form): w_g = (U_ds / 2) (1 - cos(pi x / H)) for 0 <= x <= 2 H, x the
distance the gust front has travelled past the leading edge, H the gust gradient [m].
"""
import math

import numpy as np

from .errors import InputError

# scipy is imported where it is used: the command line imports this module to validate a
# scenario before it starts the nodes, and must not pay scipy's import (0.3-1.7 s) for that.

TURBULENCE_KINDS = ("none", "dryden", "von_karman")
KNOT_M_S = 1852.0 / 3600.0
# MIL-F-8785C low altitude: sigma_w = 0.1 W_20, light turbulence W_20 = 15 kt.
LIGHT_TURBULENCE_SIGMA_M_S = 0.1 * 15.0 * KNOT_M_S
# MIL-F-8785C low altitude: L_w = h (ft) below 1000 ft; 1000 ft.
LOW_ALTITUDE_SCALE_M = 304.8
_VON_KARMAN_FACTOR = 1.339
_VON_KARMAN_NUMERATOR = (0.3398, 2.7478, 1.0)              # in powers of T s, highest first
_VON_KARMAN_DENOMINATOR = (0.1539, 1.9754, 2.9958, 1.0)


def dryden_psd(omega, sigma, scale, speed):
    """One-sided Dryden PSD of w_g [(m/s)^2 / (rad/s)] at omega [rad/s]."""
    x = scale * np.asarray(omega, dtype=float) / speed
    return sigma**2 * scale / (math.pi * speed) * (1 + 3 * x**2) / (1 + x**2) ** 2


def von_karman_psd(omega, sigma, scale, speed):
    """One-sided von Karman PSD of w_g [(m/s)^2 / (rad/s)] at omega [rad/s] (exact, irrational)."""
    x = _VON_KARMAN_FACTOR * scale * np.asarray(omega, dtype=float) / speed
    return sigma**2 * scale / (math.pi * speed) * (1 + 8.0 / 3.0 * x**2) / (1 + x**2) ** (11.0 / 6.0)


def shaping_filter(kind, sigma, scale, speed):
    """State space (A, B, C) [1/s] of w_g [m/s] driven by unit-intensity white noise.

    Parameters
    ----------
    kind : {"dryden", "von_karman"}
    sigma : float
        RMS of w_g [m/s].
    scale : float
        Scale length L [m].
    speed : float
        Free-stream speed U [m/s].

    Returns
    -------
    A (n, n), B (n, 1), C (1, n)
        x' = A x + B n(t), w_g = C x (strictly proper: no direct white term).
    """
    if kind not in TURBULENCE_KINDS[1:]:
        raise InputError(f"turbulence kind must be one of {', '.join(TURBULENCE_KINDS[1:])}, got {kind!r}")
    for name, value in (("sigma", sigma), ("scale", scale), ("speed", speed)):
        if not (np.isfinite(value) and value > 0):
            raise InputError(f"turbulence {name} must be positive, got {value!r}")
    T = scale / speed
    gain = sigma * math.sqrt(T)
    if kind == "dryden":
        numerator, denominator = (math.sqrt(3.0) * T, 1.0), (T**2, 2 * T, 1.0)
    else:
        n = len(_VON_KARMAN_DENOMINATOR) - 1
        numerator = [c * T ** (len(_VON_KARMAN_NUMERATOR) - 1 - i) for i, c in enumerate(_VON_KARMAN_NUMERATOR)]
        denominator = [c * T ** (n - i) for i, c in enumerate(_VON_KARMAN_DENOMINATOR)]
    return controllable_canonical_form(gain * np.asarray(numerator), denominator)


def controllable_canonical_form(numerator, denominator):
    """(A, B, C) of a strictly proper SISO transfer function num(s) / den(s), coefficients in
    descending powers of s: the controller canonical form ``scipy.signal.tf2ss`` returns (same
    arithmetic, so the same bits; written out so that a plant with turbulence does not import
    scipy.signal, which costs its process 0.7-1.7 s of start-up on the project's machine).

    Parameters
    ----------
    numerator : (m,) array_like, m < n + 1
    denominator : (n + 1,) array_like, leading coefficient non-zero

    Returns
    -------
    A (n, n), B (n, 1), C (1, n)
    """
    den = np.asarray(denominator, dtype=float)
    num = np.asarray(numerator, dtype=float) / den[0]
    den = den / den[0]
    n = den.size - 1
    if num.size > n:
        raise ValueError(f"transfer function not strictly proper ({num.size} numerator, {den.size} "
                         f"denominator coefficients)")
    A = np.vstack([-den[None, 1:], np.eye(n - 1, n)])
    B = np.eye(n, 1)
    C = np.hstack([np.zeros(n - num.size), num])[None, :]
    return A, B, C


def one_minus_cosine(time_s, amplitude, gradient, speed, start_s=0.0):
    """Discrete gust w_g [m/s] at the leading edge at times ``time_s`` [s] (module docstring).

    Parameters
    ----------
    time_s : array_like
    amplitude : float
        Peak U_ds [m/s].
    gradient : float
        Gust gradient H [m] (half the gust length).
    speed : float
        U [m/s].
    start_s : float
        Time the gust front reaches the leading edge [s].
    """
    x = speed * (np.asarray(time_s, dtype=float) - start_s)
    inside = (x >= 0) & (x <= 2 * gradient)
    return np.where(inside, 0.5 * amplitude * (1 - np.cos(np.pi * x / gradient)), 0.0)


class GustGenerator:
    """Seeded samples of a turbulent w_g [m/s] at a fixed step, stationary from the first one.

    The shaping filter is discretized exactly (Van Loan for the driving noise); its state
    starts drawn from the stationary covariance, so the record has the spectrum from sample 0.

    Parameters
    ----------
    kind, sigma, scale, speed
        As `shaping_filter`.
    dt_s : float
        Sample step [s].
    seed : int or sequence of int
        Seed of the generator's own numpy Generator.
    """

    def __init__(self, kind, sigma, scale, speed, dt_s, seed=0):
        import scipy.linalg

        from .plant import covariance_factor, process_noise_covariance

        A, B, self._C = shaping_filter(kind, sigma, scale, speed)
        self._A_d = scipy.linalg.expm(A * dt_s)
        self._noise_factor = covariance_factor(process_noise_covariance(A, B @ B.T, dt_s))
        self._stationary_factor = covariance_factor(scipy.linalg.solve_continuous_lyapunov(A, -B @ B.T))
        self._seed = seed
        self.reset()

    def reset(self):
        """Back to the first sample of the seed's record."""
        self._rng = np.random.default_rng(self._seed)
        self._x = self._stationary_factor @ self._rng.standard_normal(len(self._A_d))

    def next(self):
        """The next sample w_g [m/s]."""
        value = float(self._C[0] @ self._x)
        self._x = self._A_d @ self._x + self._noise_factor @ self._rng.standard_normal(len(self._A_d))
        return value

    def sample(self, n_samples):
        """The next ``n_samples`` samples, shape (n,)."""
        return np.array([self.next() for _ in range(n_samples)])
