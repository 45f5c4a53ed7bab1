"""Aerodynamic reduced-order model (paper Eq. 9-12): 3211 training, MIMO ARMA, state space.

Pipeline (aerodynamic time s = U t / b, sample step ``ds`` of the training source):

1. :func:`training_motion` -- a 3211 multistep on the *rate* of each DOF (so displacements
   are continuous, paper Fig. 4), the three DOFs shifted in time so that their effects are
   distinguishable; small amplitudes.
2. :func:`fit_arma` -- least squares for y(k) = sum_{i=1..na} A_i y(k-i) + sum_{i=0..nb-1} B_i u(k-i)
   with u = xi = [h/b, alpha, beta], y = [C_l, C_m, C_beta] (Eq. 9).
3. :func:`arma_state_space` -- the realization of Eq. 10-12 (state
   [y(k-1) .. y(k-na), u(k-1) .. u(k-nb+1)]).
4. Orders (na, nb) chosen on a small grid by the free-run error on a held-out multisine
   (:func:`validation_motion`, reduced frequencies 0.02 .. 1), which is never used for fitting;
   that error (NRMSE per output) is reported.
5. :func:`bilinear_to_continuous` -- inverse Tustin to continuous time in s. In structural time
   tau = s / (v* sqrt(mu)): A and B scale by v* sqrt(mu) (:meth:`AeroROM.structural_time`).

NRMSE of an output is ||y_rom - y_ref|| / ||y_ref - mean(y_ref)|| (the normalization of
MATLAB's ``goodnessOfFit`` 'NRMSE').

A ROM is an artifact (``.npz`` with a JSON header of its settings and ``ROM_FORMAT_VERSION``)
cached under ``<repo>/cache/rom/`` (or ``$FLUTTER_CACHE_DIR/rom``) keyed by the source's
settings, the training settings and the format version: :func:`get_rom` rebuilds it when any
of them changes. The source is chosen by name (``aero``, `flutter_sim.aero.registry`); this
module knows no particular solver.
"""
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass, field, replace
import fcntl
import hashlib
import itertools
import json
import multiprocessing
import os
import tempfile

import numpy as np

from .aero.registry import DEFAULT_SOURCE, make_source
from .aero.source import Motion
from .cache_files import UNREADABLE_NPZ_ERRORS, cache_subdir, key_digest, savez_atomically
from .errors import InputError

# Bump whenever the identification algorithm changes (the cache key includes it).
ROM_FORMAT_VERSION = 2
N_DOF = 3
OUTPUT_NAMES = ("C_l", "C_m", "C_beta")
# Discrete poles this close to z = -1 have no usable Tustin preimage.
_TUSTIN_MARGIN = 1e-6


@dataclass(frozen=True)
class TrainingSettings:
    """Everything besides the source that determines a ROM.

    Attributes
    ----------
    pulse_length : float
        Unit pulse of the 3211 in aerodynamic time s (the pulses last 3, 2, 1, 1 units).
    rate_amplitudes : tuple of 3 float
        3211 level of d/ds [h/b, alpha, beta] [1/s-unit, rad/s-unit]; peak displacement is
        3 * pulse_length * level.
    dof_shift : float
        Start of DOF j's 3211 is j * dof_shift [s-units].
    tail : float
        Record length after the last pulse, for the wake transient [s-units].
    validation_k : tuple of float
        Reduced frequencies of the held-out multisine (interleaved between the DOFs).
    validation_length : float
        Record length of the multisine [s-units]; the first quarter is a cosine fade-in.
    validation_amplitudes : tuple of 3 float
        Peak displacement per sine component of [h/b, alpha, beta].
    na_grid, nb_grid : tuple of int
        Candidate ARMA orders.
    seed : int
        Phases of the multisine.
    """

    pulse_length: float = 3.0
    rate_amplitudes: tuple = (0.001, 0.001, 0.002)
    dof_shift: float = 24.0
    tail: float = 60.0
    validation_k: tuple = (0.02, 0.05, 0.1, 0.15, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.85, 1.0)
    validation_length: float = 160.0
    validation_amplitudes: tuple = (0.003, 0.003, 0.006)
    na_grid: tuple = (1, 2, 4, 6)
    nb_grid: tuple = (2, 4, 6, 8)
    seed: int = 2021

    def as_dict(self):
        return {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(self).items()}


def training_motion(ds, settings=TrainingSettings()):
    """The 3211 training motion (paper Fig. 4) sampled at step ``ds``.

    The velocity of DOF j is a 3211 (levels +1, -1, +1, -1 for 3, 2, 1, 1 units) starting at
    ``j * dof_shift``, with pulse edges on samples; the displacement is its exact integral
    (piecewise linear, continuous, from rest). The rate handed to the source is the
    third-order backward difference of the displacement samples (:func:`backward_rate`):
    the 3211 level except at the two samples after an edge. Why not the exact step rate:
    the ARMA's inputs are the displacement samples only, so whatever rule links the
    training rate to them is what the ROM assumes for every motion. The exact piecewise-
    constant rate is the first-order backward difference (an O(k ds) half-sample lag on
    smooth motions: 30-40 % held-out error measured with the vortex solver, which interpolates the
    samples by cubic Hermite sub-steps); the third-order rule is exact for smooth motions up
    to O((k ds)^3) (held-out error below 1 %; the second-order rule gives about 2 %).

    Returns
    -------
    Motion
    """
    unit = max(1, int(round(settings.pulse_length / ds)))
    shift = int(round(settings.dof_shift / ds))
    n = 2 * shift + 7 * unit + int(round(settings.tail / ds)) + 1
    velocity = np.zeros((n, N_DOF))
    for j in range(N_DOF):
        edge = j * shift
        for sign, units in zip((1.0, -1.0, 1.0, -1.0), (3, 2, 1, 1)):
            # samples edge+1 .. edge+units*unit close the intervals of this pulse
            velocity[edge + 1:edge + units * unit + 1, j] = sign * settings.rate_amplitudes[j]
            edge += units * unit
    displacement = np.cumsum(velocity, axis=0) * ds
    return Motion(ds=ds, displacement=displacement, rate=backward_rate(displacement, ds))


# Third-order backward difference (BDF3) weights of x_k, x_{k-1}, x_{k-2}, x_{k-3}.
_BDF3 = (11.0 / 6.0, -3.0, 1.5, -1.0 / 3.0)


def backward_rate(displacement, ds):
    """Third-order backward difference of samples (n, m) at step ds, at rest before k = 0."""
    n = len(displacement)
    padded = np.vstack([np.zeros((len(_BDF3) - 1, displacement.shape[1])), displacement])
    lag0 = len(_BDF3) - 1
    return sum(w * padded[lag0 - i:lag0 - i + n] for i, w in enumerate(_BDF3)) / ds


def validation_motion(ds, settings=TrainingSettings()):
    """Held-out multisine motion (never used for fitting), starting from rest.

    DOF j carries the reduced frequencies ``validation_k[j::3]`` with seeded random phases,
    faded in by a raised cosine over the first quarter of the record.

    Returns
    -------
    Motion
    """
    t = np.arange(int(round(settings.validation_length / ds)) + 1) * ds
    ramp_length = 0.25 * settings.validation_length
    phase_ramp = np.clip(t / ramp_length, 0.0, 1.0)
    window = 0.5 - 0.5 * np.cos(np.pi * phase_ramp)
    window_rate = np.where(t < ramp_length, 0.5 * np.pi / ramp_length * np.sin(np.pi * phase_ramp), 0.0)
    rng = np.random.default_rng(settings.seed)
    displacement = np.zeros((len(t), N_DOF))
    rate = np.zeros((len(t), N_DOF))
    for j in range(N_DOF):
        for k in settings.validation_k[j::N_DOF]:
            phase = rng.uniform(0.0, 2.0 * np.pi)
            amp = settings.validation_amplitudes[j]
            sine, cosine = np.sin(k * t + phase), np.cos(k * t + phase)
            displacement[:, j] += amp * window * sine
            rate[:, j] += amp * (window_rate * sine + window * k * cosine)
    return Motion(ds=ds, displacement=displacement, rate=rate)


def fit_arma(u, y, na, nb):
    """Least-squares MIMO ARMA coefficients (Eq. 9).

    Parameters
    ----------
    u : ndarray, (n, m)
        Inputs (generalized displacements).
    y : ndarray, (n, p)
        Outputs (load coefficients).
    na : int
        Number of past outputs, >= 0.
    nb : int
        Number of inputs u(k) .. u(k-nb+1), >= 1.

    Returns
    -------
    arma_a : ndarray, (na, p, p)
    arma_b : ndarray, (nb, p, m)
    """
    u, y = np.asarray(u, float), np.asarray(y, float)
    start = max(na, nb - 1)
    n = len(y)
    columns = [y[start - i:n - i] for i in range(1, na + 1)] + [u[start - i:n - i] for i in range(nb)]
    regressors = np.hstack(columns)
    # Column scaling: displacement and load columns differ by orders of magnitude.
    scale = np.sqrt(np.mean(regressors ** 2, axis=0))
    scale[scale == 0.0] = 1.0
    theta, *_ = np.linalg.lstsq(regressors / scale, y[start:], rcond=None)
    theta = (theta / scale[:, None]).T  # (p, p na + m nb)
    p, m = y.shape[1], u.shape[1]
    arma_a = theta[:, :p * na].reshape(p, na, p).transpose(1, 0, 2)
    arma_b = theta[:, p * na:].reshape(p, nb, m).transpose(1, 0, 2)
    return arma_a, arma_b


def arma_state_space(arma_a, arma_b):
    """Realization of Eq. 10-12: x(k+1) = A x(k) + B u(k), y(k) = C x(k) + D u(k).

    State x(k) = [y(k-1) .. y(k-na), u(k-1) .. u(k-nb+1)] of size p na + m (nb - 1).

    Returns
    -------
    A, B, C, D : ndarray
    """
    na, p = arma_a.shape[0], arma_b.shape[1]
    nb, m = arma_b.shape[0], arma_b.shape[2]
    ny, nu = p * na, m * (nb - 1)
    c = np.hstack([*arma_a, *arma_b[1:]]) if na + nb > 1 else np.zeros((p, 0))
    d = arma_b[0]
    a = np.zeros((ny + nu, ny + nu))
    b = np.zeros((ny + nu, m))
    if na:
        a[:p] = c
        b[:p] = d
        a[p:ny, :ny - p] = np.eye(ny - p)
    if nu:
        b[ny:ny + m] = np.eye(m)
        a[ny + m:, ny:ny + nu - m] = np.eye(nu - m)
    return a, b, c, d


def simulate_discrete(a, b, c, d, u):
    """Free-run response from rest of a discrete state-space system to inputs u (n, m) -> (n, p)."""
    from scipy import signal

    _, y, _ = signal.dlsim((a, b, c, d, 1.0), np.asarray(u, float))
    return y


def bilinear_to_continuous(a, b, c, d, dt):
    """Inverse of the Tustin discretization of ``scipy.signal.cont2discrete(..., 'bilinear')``.

    With E = A_d + I: A = (2/dt)(A_d - I) E^-1, B = (2/dt) E^-1 B_d, C = 2 C_d E^-1,
    D = D_d - C_d E^-1 B_d.

    Raises
    ------
    ValueError
        A discrete pole at (or within 1e-6 of) z = -1 has no continuous preimage.
    """
    n = a.shape[0]
    if n == 0:
        return a, b, c, d
    poles = np.linalg.eigvals(a)
    if np.any(np.abs(poles + 1.0) < _TUSTIN_MARGIN):
        raise ValueError("discrete system has a pole at z = -1; no Tustin preimage")
    e = a + np.eye(n)
    e_inv_b = np.linalg.solve(e, b)
    c_e_inv = np.linalg.solve(e.T, c.T).T
    a_c = (2.0 / dt) * np.linalg.solve(e.T, (a - np.eye(n)).T).T
    return a_c, (2.0 / dt) * e_inv_b, 2.0 * c_e_inv, d - c @ e_inv_b


def nrmse(y_reference, y):
    """Per-output NRMSE ||y - y_ref|| / ||y_ref - mean(y_ref)||, (p,)."""
    y_reference, y = np.asarray(y_reference, float), np.asarray(y, float)
    spread = np.linalg.norm(y_reference - y_reference.mean(axis=0), axis=0)
    return np.linalg.norm(y - y_reference, axis=0) / spread


def frequency_response(a, b, c, d, k):
    """Continuous transfer matrix C (i k I - A)^-1 B + D at reduced frequencies k, (n_k, p, m)."""
    k = np.atleast_1d(np.asarray(k, float))
    eye = np.eye(a.shape[0])
    return np.array([c @ np.linalg.solve(1j * kk * eye - a, b) + d for kk in k])


@dataclass(frozen=True, eq=False)
class AeroROM:
    """Identified aerodynamic ROM of one flap / Mach number.

    Attributes
    ----------
    na, nb : int
        ARMA orders chosen on the held-out input.
    ds : float
        Sample step in aerodynamic time s.
    arma_a : ndarray, (na, 3, 3)
    arma_b : ndarray, (nb, 3, 3)
    validation_nrmse : ndarray, (3,)
        NRMSE of [C_l, C_m, C_beta] on the held-out multisine (free run).
    order_errors : ndarray, (n_candidates, 3)
        Rows [na, nb, max NRMSE] of every grid candidate (inf: rejected, unstable).
    settings : dict
        ``{"format": ROM_FORMAT_VERSION, "source": ..., "training": ...}``.
    records : dict
        ``training_input/_source/_rom`` and ``validation_input/_source/_rom`` arrays (n, 3) for
        the Fig. 5 style validation plot.
    """

    na: int
    nb: int
    ds: float
    arma_a: np.ndarray
    arma_b: np.ndarray
    validation_nrmse: np.ndarray
    order_errors: np.ndarray
    settings: dict
    records: dict = field(default_factory=dict, repr=False)

    def discrete(self):
        """Eq. 10-12 realization (A, B, C, D) with step ``ds``."""
        return arma_state_space(self.arma_a, self.arma_b)

    def continuous(self):
        """Tustin preimage (A, B, C, D) in aerodynamic time s."""
        return bilinear_to_continuous(*self.discrete(), self.ds)

    @property
    def n_states(self):
        return self.discrete()[0].shape[0]

    def structural_time(self, v_star, mu):
        """The ROM in structural time tau at speed v*: d/dtau = v* sqrt(mu) d/ds.

        Returns
        -------
        A_a, B_a, C_a, D_a : ndarray
            A_a = v* sqrt(mu) A(s), B_a = v* sqrt(mu) B(s), C and D unchanged.
        """
        a, b, c, d = self._continuous_cached()
        factor = v_star * np.sqrt(mu)
        return factor * a, factor * b, c, d

    def _continuous_cached(self):
        cached = self.__dict__.get("_continuous")
        if cached is None:
            cached = self.continuous()
            object.__setattr__(self, "_continuous", cached)
        return cached

    def save(self, path):
        """Write the artifact (npz + JSON header), atomically."""
        header = {"format": ROM_FORMAT_VERSION, "na": self.na, "nb": self.nb, "ds": self.ds,
                  "settings": self.settings}
        arrays = {"arma_a": self.arma_a, "arma_b": self.arma_b, "validation_nrmse": self.validation_nrmse,
                  "order_errors": self.order_errors, **{f"record_{k}": v for k, v in self.records.items()}}
        savez_atomically(path, header=np.array(json.dumps(header)), **arrays)
        return path

    @classmethod
    def load(cls, path):
        """Read an artifact written by :meth:`save`."""
        with np.load(path, allow_pickle=False) as data:
            header = json.loads(str(data["header"]))
            records = {k[len("record_"):]: data[k] for k in data.files if k.startswith("record_")}
            return cls(na=header["na"], nb=header["nb"], ds=header["ds"], arma_a=data["arma_a"],
                       arma_b=data["arma_b"], validation_nrmse=data["validation_nrmse"],
                       order_errors=data["order_errors"], settings=header["settings"], records=records)


def _usable(arma_a, arma_b):
    """Stable and Tustin-invertible discrete realization."""
    a = arma_state_space(arma_a, arma_b)[0]
    if a.shape[0] == 0:
        return True
    poles = np.linalg.eigvals(a)
    return bool(np.all(np.abs(poles) < 1.0) and np.all(np.abs(poles + 1.0) > _TUSTIN_MARGIN))


def _simulate(source, motion):
    return source.simulate(motion)


def simulate_records(source, motions, workers=1):
    """The source's loads (n_i, 3) for each motion, ``workers`` records at a time.

    ``workers`` > 1 runs the records in that many worker processes (``spawn``): for an expensive
    source (Euler on a fine grid) the wall time of a ROM's two records halves. Every record
    starts from rest (the same base flow, computed and cached here first so that the workers
    load it instead of each converging it), so the loads are the same bits as in one process.
    """
    if int(workers) != workers or workers < 1:
        raise InputError(f"workers must be a positive integer, got {workers}")
    if workers == 1 or len(motions) <= 1:
        return [source.simulate(motion) for motion in motions]
    if hasattr(source, "base_flow"):
        source.base_flow()
    context = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(max_workers=min(workers, len(motions)), mp_context=context) as pool:
        return list(pool.map(_simulate, [source] * len(motions), motions))


def build_rom(source, settings=TrainingSettings(), record_workers=1):
    """Identify an :class:`AeroROM` from a training source.

    Parameters
    ----------
    source : TrainingSource
        ``ds``, ``simulate(motion) -> (n, 3)``, ``settings() -> dict``.
    settings : TrainingSettings
    record_workers : int
        Processes for the two records (3211 training, held-out multisine), see
        :func:`simulate_records`.

    Returns
    -------
    AeroROM
        The (na, nb) of the grid with the smallest held-out max-over-outputs NRMSE among the
        stable candidates.
    """
    ds = source.ds
    train, held_out = training_motion(ds, settings), validation_motion(ds, settings)
    y_train, y_held = simulate_records(source, (train, held_out), record_workers)
    return _identify(source, settings, train.displacement, y_train, held_out.displacement, y_held,
                     _cache_settings(source, settings))


def gust_training_input(ds, settings=TrainingSettings()):
    """u_g = w_g / U of the gust channel's training: a 3211 on d u_g / ds (like the motion's
    rates: level ``rate_amplitudes[0]``, the plunge rate's, so u_g is piecewise linear and
    continuous), then ``tail``. Shape (n,)."""
    unit = max(1, int(round(settings.pulse_length / ds)))
    n = 7 * unit + int(round(settings.tail / ds)) + 1
    rate = np.zeros(n)
    edge = 0
    for sign, units in zip((1.0, -1.0, 1.0, -1.0), (3, 2, 1, 1)):
        rate[edge + 1:edge + units * unit + 1] = sign * settings.rate_amplitudes[0]
        edge += units * unit
    return np.cumsum(rate) * ds


def gust_validation_input(ds, settings=TrainingSettings()):
    """Held-out multisine of u_g: every ``validation_k`` (amplitude ``validation_amplitudes[0]``,
    seeded phases), faded in like `validation_motion`. Shape (n,)."""
    t = np.arange(int(round(settings.validation_length / ds)) + 1) * ds
    window = 0.5 - 0.5 * np.cos(np.pi * np.clip(t / (0.25 * settings.validation_length), 0.0, 1.0))
    phases = np.random.default_rng(settings.seed + 1).uniform(0.0, 2.0 * np.pi, len(settings.validation_k))
    return settings.validation_amplitudes[0] * window * sum(
        np.sin(k * t + phase) for k, phase in zip(settings.validation_k, phases))


def has_gust_channel(source):
    """Whether a training source takes a gust (``GUST = True``: ``simulate(motion, gust=...)``)."""
    return bool(getattr(source, "GUST", False))


def build_gust_rom(source, settings=TrainingSettings()):
    """Identify the gust channel: an :class:`AeroROM` with one input, u_g = w_g / U at the
    leading edge, and outputs [C_l, C_m, C_beta], trained on its own 3211
    (:func:`gust_training_input`) with the section at rest and validated on the held-out
    :func:`gust_validation_input`. A separate ARMA from the motion ROM, so adding the gust
    leaves the motion channels (and every gust-free run) exactly as they were.

    Raises
    ------
    InputError
        The source has no gust channel.
    """
    if not has_gust_channel(source):
        raise InputError(f"aerodynamic source {getattr(source, 'NAME', type(source).__name__)!r} has no gust "
                         f"input channel; use a source with one (vortex) or turbulence: none")
    ds = source.ds
    u_train, u_held = gust_training_input(ds, settings), gust_validation_input(ds, settings)

    def loads(u):
        rest = np.zeros((len(u), N_DOF))
        return source.simulate(Motion(ds=ds, displacement=rest, rate=rest), gust=u)

    return _identify(source, settings, u_train[:, None], loads(u_train), u_held[:, None], loads(u_held),
                     _cache_settings(source, settings, channel="gust"))


def _identify(source, settings, u_train, y_train, u_held, y_held, cache_settings):
    """ARMA orders on the grid chosen by the held-out free-run error; the :class:`AeroROM`."""
    y_train, y_held = np.asarray(y_train, float), np.asarray(y_held, float)
    best = None
    rows = []
    for na, nb in itertools.product(settings.na_grid, settings.nb_grid):
        arma_a, arma_b = fit_arma(u_train, y_train, na, nb)
        error = np.inf
        if _usable(arma_a, arma_b):
            y_rom = simulate_discrete(*arma_state_space(arma_a, arma_b), u_held)
            per_output = nrmse(y_held, y_rom)
            error = float(per_output.max())
            if best is None or error < best[0]:
                best = (error, na, nb, arma_a, arma_b, per_output, y_rom)
        rows.append((na, nb, error))
    if best is None:
        raise RuntimeError("no stable ARMA model on the order grid")
    _, na, nb, arma_a, arma_b, per_output, y_rom_held = best
    y_rom_train = simulate_discrete(*arma_state_space(arma_a, arma_b), u_train)
    records = {"training_input": u_train, "training_source": y_train, "training_rom": y_rom_train,
               "validation_input": u_held, "validation_source": y_held,
               "validation_rom": y_rom_held}
    return AeroROM(na=na, nb=nb, ds=source.ds, arma_a=arma_a, arma_b=arma_b, validation_nrmse=per_output,
                   order_errors=np.array(rows, float), settings=cache_settings, records=records)


def _cache_settings(source, settings, channel=None):
    key = {"format": ROM_FORMAT_VERSION, "source": source.settings(), "training": settings.as_dict()}
    if channel is not None:  # the motion ROM's key is unchanged (no "channel" entry)
        key["channel"] = channel
    return key


def rom_identity(rom):
    """What identifies a ROM's numbers (a JSON-ready dict): its cache settings and a SHA-256 of its
    ARMA coefficients (the key of artifacts derived from it: designs, flutter points)."""
    coefficients = hashlib.sha256()
    for array in (rom.arma_a, rom.arma_b):
        coefficients.update(np.ascontiguousarray(array, dtype=float).tobytes())
    return {"settings": rom.settings, "coefficients": coefficients.hexdigest()}


def cache_dir():
    """Directory of cached ROM artifacts: ``$FLUTTER_CACHE_DIR/rom`` or ``<repo>/cache/rom``."""
    return cache_subdir("rom")


def cache_path(source, settings=TrainingSettings(), directory=None, channel=None):
    """Path of the ROM artifact of ``source`` and ``settings`` (it may not exist yet) and its key.

    ``channel``: None (the motion ROM) or ``"gust"``. Lets a caller ask whether an expensive ROM (Euler CFD) is cached without building it.

    Returns
    -------
    path : str
    key_settings : dict
        The canonical settings the artifact's header holds.
    """
    # Canonical JSON form: what a saved header reads back as.
    key_settings = json.loads(json.dumps(_cache_settings(source, settings, channel), sort_keys=True, default=float))
    return os.path.join(directory or cache_dir(), f"rom-{key_digest(key_settings)}.npz"), key_settings


def cached_rom(source, settings=TrainingSettings(), directory=None, rebuild=False, channel=None, record_workers=1):
    """The ROM of ``source``: loaded from the cache when its settings match, else built and saved.

    ``channel="gust"``: the gust channel (:func:`build_gust_rom`) instead of the motion ROM.
    ``record_workers``: processes for the motion ROM's two records (:func:`build_rom`).

    Raises
    ------
    InputError
        The artifact of these settings exists but cannot be read (a corrupt file is never
        silently replaced: the message names it, deleting it rebuilds the ROM).
    """
    if channel not in (None, "gust"):
        raise ValueError(f"unknown ROM channel {channel!r}")
    path, key_settings = cache_path(source, settings, directory, channel)
    rom = None if rebuild else _cached_artifact(path, key_settings)
    if rom is not None:
        return rom
    # Processes that need the same missing ROM at once (the plant and the controller node of a
    # run) build it once: the others wait for this lock, then load what the first one saved.
    with open(_build_lock_path(path), "a") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        rom = None if rebuild else _cached_artifact(path, key_settings)
        if rom is None:
            rom = (build_rom(source, settings, record_workers) if channel is None
                   else build_gust_rom(source, settings))
            rom.save(path)
    # What every later run loads: a run that built the ROM must use the same bits (measured: the
    # in-memory fit and its saved copy gave lock-step bags that differ from the offline run).
    return AeroROM.load(path)


def _build_lock_path(path):
    """Lock file of the build of the artifact `path`: in a private directory of this user under
    the temporary directory (the cache directory holds artifacts only)."""
    directory = os.path.join(tempfile.gettempdir(), f"flutter_rom_builds-{os.getuid()}")
    os.makedirs(directory, mode=0o700, exist_ok=True)
    return os.path.join(directory, os.path.basename(path) + ".lock")


def _cached_artifact(path, key_settings):
    """The ROM saved at `path` if it exists and has `key_settings`, else None."""
    if not os.path.exists(path):
        return None
    try:
        rom = AeroROM.load(path)
    except UNREADABLE_NPZ_ERRORS as exc:
        raise InputError(f"corrupt ROM cache file {path} (not a readable ROM artifact: "
                         f"{type(exc).__name__}); delete it to rebuild the ROM") from None
    return rom if rom.settings == key_settings else None


def training_source(params, flap_kind, mach=0.0, aero=DEFAULT_SOURCE, **options):
    """The training source ``aero`` (a `flutter_sim.aero.registry` name) of a section and flap kind.

    Raises
    ------
    InputError
        Unknown source, or a Mach number outside its range.
    """
    from .flaps import flap_order
    return make_source(aero, params.a, params.hinge_c, flap_order(flap_kind), mach, **options)


def default_training_settings(source):
    """`TrainingSettings` for a source: the defaults, with the source's own ARMA order grid.

    A source may declare ``ARMA_ORDERS = (na_grid, nb_grid)``: compressible loads remember the
    motion longer (acoustic waves cross the chord at a (1 -+ M)) than the default grid spans.
    """
    orders = getattr(source, "ARMA_ORDERS", None)
    if orders is None:
        return TrainingSettings()
    na_grid, nb_grid = orders
    return replace(TrainingSettings(), na_grid=tuple(na_grid), nb_grid=tuple(nb_grid))


def get_rom(params, flap_kind, mach=0.0, settings=None, directory=None, rebuild=False,
            aero=DEFAULT_SOURCE, source_options=None):
    """Cached ROM of the section geometry (a, c), flap kind, Mach number and aerodynamic source.

    The aerodynamics depend on the geometry only (not on mu or the frequencies), so sections
    that share (a, a + a_f) share a ROM.

    Parameters
    ----------
    params : SectionParameters
    flap_kind : str
        One of ``flaps.FLAP_KINDS``.
    mach : float
        Inside the source's ``MACH_RANGE``.
    settings : TrainingSettings, optional
        Default: :func:`default_training_settings` of the source.
    directory : str, optional
        Cache directory (default :func:`cache_dir`).
    rebuild : bool
        Ignore an existing artifact.
    aero : str
        Training source name (`flutter_sim.aero.registry.SOURCES`).
    source_options : dict, optional
        Keyword options of the source's ``for_section`` (e.g. ``{"grid": "G0"}`` for euler).

    Returns
    -------
    AeroROM
    """
    source = training_source(params, flap_kind, mach, aero, **(source_options or {}))
    return cached_rom(source, settings or default_training_settings(source), directory, rebuild)


def get_gust_rom(params, flap_kind, mach=0.0, settings=None, directory=None, rebuild=False,
                 aero=DEFAULT_SOURCE):
    """Cached gust channel (:func:`build_gust_rom`) of a section, flap kind, Mach and source;
    arguments as :func:`get_rom`. InputError for a source without a gust channel."""
    source = training_source(params, flap_kind, mach, aero)
    if not has_gust_channel(source):
        build_gust_rom(source)  # raises the one-line error
    return cached_rom(source, settings or default_training_settings(source), directory, rebuild, channel="gust")


def get_roms(params, flap_kinds, mach=0.0, settings=None, directory=None, progress=True,
             aero=DEFAULT_SOURCE):
    """ROMs of several flap kinds, with a progress bar; ``{kind: AeroROM}``."""
    from tqdm import tqdm
    roms = {}
    for kind in tqdm(list(flap_kinds), desc=f"ROMs ({aero}, Mach {mach:g})", unit="rom", disable=not progress):
        roms[kind] = get_rom(params, kind, mach, settings, directory, aero=aero)
    return roms
