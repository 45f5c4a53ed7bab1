"""Summary numbers of a response time history (paper Fig. 15/16): peaks, settling, growth.

One implementation used by the offline simulation and by the bag tools.

Definitions
-----------
- Settling time of a signal: the earliest time after which |signal| stays within 5 % of its peak
  |signal|; None when it leaves that band during the last 10 % of the record (a growing
  oscillation that happens to pass zero at the end is not settled). The
  response's settling time is the latest over plunge, pitch and flap.
- RMS (the measure of a response to turbulence): sqrt(mean(x^2)) over the record, about zero
  (not about the mean: a sensor bias or a static offset counts).
- PSD: one-sided, Welch's method (Hann windows of `PSD_SEGMENT_S` seconds, half overlap),
  per rad/s, so that the variance is the integral over omega >= 0.
- Growth rate [1/s]: least-squares slope of log |pitch| at its local maxima (an exponential
  envelope e^{sigma t}; positive when diverging). Only maxima from the largest one on are used
  when there are at least three, so an initial rise does not bias a decay rate.
- Linear range: the plant is linear (linear structure, ROMs identified from small-amplitude
  motion, attached flow, no stall), so a response is physical only while it stays small. We
  take |alpha| <= `LINEAR_PITCH_LIMIT_DEG` = 10 deg as the range (our choice, below the
  NACA 0012's static stall near 16 deg at Re = 6e6, Abbott & von Doenhoff 1959); a diverging
  open-loop run leaves it within a second. `linear_range_end` finds the first sample outside;
  the bag tools compute their numbers and draw their plots up to it and say where it was.
"""
from dataclasses import asdict, dataclass
from typing import Optional

import numpy as np

from .errors import InputError

SETTLING_FRACTION = 0.05
# Welch segment of the PSDs [s]: 2 s resolve 3 rad/s, far below the section's modes.
PSD_SEGMENT_S = 2.0
# Settled means inside the band at least over this final fraction of the record.
SETTLED_TAIL_FRACTION = 0.1
#: |alpha| [deg] beyond which the linear model is outside its range (module docstring).
LINEAR_PITCH_LIMIT_DEG = 10.0


@dataclass(frozen=True)
class ResponseMetrics:
    """Summary of one response.

    Attributes
    ----------
    max_flap_deg, max_flap_command_deg : float
        max |beta|, max |beta_c| [deg].
    peak_pitch_deg : float
        max |alpha| [deg].
    peak_plunge : float
        max |h/b|.
    settling_time_s : float or None
        Latest 5 % settling time over h, alpha, beta, from the first sample [s]; None if any
        is not settled by the end.
    growth_rate_per_s : float or None
        Exponential growth rate of the |alpha| peaks [1/s] (negative: decaying).
    diverging : bool
        Not settled and the growth rate is positive.
    rms_plunge : float
        RMS of h/b.
    rms_pitch_deg, rms_flap_deg, rms_flap_command_deg : float
        RMS of alpha, beta, beta_c [deg].
    """

    max_flap_deg: float
    max_flap_command_deg: float
    peak_pitch_deg: float
    peak_plunge: float
    settling_time_s: Optional[float]
    growth_rate_per_s: Optional[float]
    diverging: bool
    rms_plunge: float
    rms_pitch_deg: float
    rms_flap_deg: float
    rms_flap_command_deg: float

    def as_dict(self):
        return asdict(self)


def settling_time(time_s, signal, fraction=SETTLING_FRACTION):
    """Earliest time after which |signal| <= fraction * max|signal|.

    None when that time falls in the last ``SETTLED_TAIL_FRACTION`` of the record.

    Parameters
    ----------
    time_s, signal : (n,) arrays
    fraction : float

    Returns
    -------
    float or None
        Seconds from ``time_s[0]``; 0 for an identically zero signal.
    """
    magnitude = np.abs(signal)
    peak = magnitude.max()
    if peak == 0.0:
        return 0.0
    outside = np.nonzero(magnitude > fraction * peak)[0]
    settled_at = time_s[min(outside[-1] + 1, len(signal) - 1)]
    if settled_at > time_s[-1] - SETTLED_TAIL_FRACTION * (time_s[-1] - time_s[0]):
        return None
    return float(settled_at - time_s[0])


def linear_range_end(pitch, limit_deg=LINEAR_PITCH_LIMIT_DEG):
    """Index of the first sample with |alpha| > `limit_deg` (module docstring, "Linear range").

    Parameters
    ----------
    pitch : (n,) array
        alpha [rad].
    limit_deg : float

    Returns
    -------
    int or None
        None when the whole record is inside the range.
    """
    beyond = np.nonzero(np.abs(np.asarray(pitch, dtype=float)) > np.radians(limit_deg))[0]
    return int(beyond[0]) if beyond.size else None


def growth_rate(time_s, signal):
    """Slope of log |signal| over its local maxima of |signal| [1/time unit] (None if < 3).

    Maxima are taken after the largest |signal| when the signal decays, so an initial rise
    does not bias the decay rate.
    """
    magnitude = np.abs(signal)
    interior = (magnitude[1:-1] > magnitude[:-2]) & (magnitude[1:-1] >= magnitude[2:])
    peaks = np.nonzero(interior)[0] + 1
    peaks = peaks[magnitude[peaks] > 0]
    start = int(np.argmax(magnitude))
    after_peak = peaks[peaks >= start]
    if len(after_peak) >= 3:
        peaks = after_peak
    if len(peaks) < 3:
        return None
    slope, _ = np.polyfit(time_s[peaks], np.log(magnitude[peaks]), 1)
    return float(slope)


def response_metrics(time_s, plunge, pitch, flap, flap_command):
    """Peaks, settling time and growth rate of one response.

    Parameters
    ----------
    time_s : (n,) array
        Sample times [s], increasing.
    plunge : (n,) array
        h/b.
    pitch, flap, flap_command : (n,) arrays
        alpha, beta, beta_c [rad].

    Returns
    -------
    ResponseMetrics
    """
    time_s = np.asarray(time_s, dtype=float)
    signals = [np.asarray(s, dtype=float) for s in (plunge, pitch, flap, flap_command)]
    if time_s.ndim != 1 or len(time_s) < 2:
        raise InputError("response metrics need a time history of at least 2 samples")
    for name, s in zip(("plunge", "pitch", "flap", "flap_command"), signals):
        if s.shape != time_s.shape:
            raise InputError(f"{name} has {s.size} samples, time has {time_s.size}")
        if not np.all(np.isfinite(s)):
            raise InputError(f"{name} contains non-finite values")
    if not np.all(np.diff(time_s) > 0):
        raise InputError("time must be strictly increasing")
    plunge, pitch, flap, flap_command = signals
    settling = [settling_time(time_s, s) for s in (plunge, pitch, flap)]
    settled = all(t is not None for t in settling)
    rate = growth_rate(time_s, pitch)
    return ResponseMetrics(
        max_flap_deg=float(np.degrees(np.abs(flap).max())),
        max_flap_command_deg=float(np.degrees(np.abs(flap_command).max())),
        peak_pitch_deg=float(np.degrees(np.abs(pitch).max())),
        peak_plunge=float(np.abs(plunge).max()),
        settling_time_s=max(settling) if settled else None,
        growth_rate_per_s=rate,
        diverging=bool(not settled and rate is not None and rate > 0),
        rms_plunge=rms(plunge),
        rms_pitch_deg=float(np.degrees(rms(pitch))),
        rms_flap_deg=float(np.degrees(rms(flap))),
        rms_flap_command_deg=float(np.degrees(rms(flap_command))),
    )


def linear_response_metrics(time_s, plunge, pitch, flap, flap_command):
    """`response_metrics` of the part of a response inside the linear range, and where it ended.

    Parameters
    ----------
    time_s, plunge, pitch, flap, flap_command : (n,) arrays
        As for `response_metrics`.

    Returns
    -------
    metrics : ResponseMetrics
        Of the samples before `linear_range_end` (at least the first two), else of all.
    end_s : float or None
        Time of the first sample outside the range, from ``time_s[0]`` [s]; None: never.
    """
    end = linear_range_end(pitch)
    inside = slice(0, len(time_s) if end is None else max(end, 2))
    metrics = response_metrics(np.asarray(time_s)[inside], np.asarray(plunge)[inside], np.asarray(pitch)[inside],
                               np.asarray(flap)[inside], np.asarray(flap_command)[inside])
    return metrics, None if end is None else float(time_s[end] - time_s[0])


def rms(signal):
    """sqrt(mean(signal^2)) (about zero)."""
    signal = np.asarray(signal, dtype=float)
    return float(np.sqrt(np.mean(signal**2)))


def response_psd(time_s, signals, segment_s=None):
    """One-sided PSDs of sampled signals by Welch's method, per rad/s.

    Parameters
    ----------
    time_s : (n,) array
        Uniform sample times [s].
    signals : dict of name -> (n,) array
    segment_s : float, optional
        Welch segment length [s] (default `PSD_SEGMENT_S`, at most the record).

    Returns
    -------
    omega : (m,) array
        Circular frequency [rad/s].
    psd : dict of name -> (m,) array
        [unit^2 / (rad/s)]; the variance of a signal is the integral over omega.
    """
    import scipy.signal

    time_s = np.asarray(time_s, dtype=float)
    dt = float(np.median(np.diff(time_s)))
    n_segment = min(len(time_s), int(round((segment_s or PSD_SEGMENT_S) / dt)))
    psd = {}
    for name, signal in signals.items():
        f, p = scipy.signal.welch(np.asarray(signal, dtype=float), fs=1.0 / dt, nperseg=n_segment, detrend=False)
        psd[name] = p / (2 * np.pi)
    return 2 * np.pi * f, psd
