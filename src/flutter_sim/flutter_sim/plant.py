"""Sampled aeroelastic plant: the coupled model at one speed, stepped at the sample rate.

The continuous model x' = A x + B beta_c + G d (tau = omega_alpha t, state x = [x_s; x_a],
x_s = [h/b, alpha, beta, d/dtau of those]) is discretised exactly for a zero-order-hold command
over one sample (matrix exponential of the augmented matrix, Van Loan for the noise)::

    x_{k+1} = A_d x_k + B_d u_k + w_k,     y_k = C x_k + z_k,

with u_k the command after the actuator limits. `NoiseModel` says where the noise enters, in
physical units, and is the one definition the plant and the Kalman filter share:

- process noise d = [dC_l, dC_m, dC_beta]: white disturbance load coefficients (a gust or
  buffeting load, not a modelling error on every state), entering the structural equations
  exactly where the aerodynamic loads do, through `disturbance_input` G = (v*^2/pi) B_s
  diag(-1, 2, 2) (zero on the aerodynamic states). Intensity S [coefficient^2 s] per unit of
  physical time; per unit tau it is S omega_alpha (delta(t) = omega_alpha delta(tau)).
  w_k ~ N(0, W_d) is its integral over one sample (Van Loan).
- measurement noise z_k ~ N(0, diag(sigma^2)) on each sample of the sensors [plunge h (m),
  alpha (rad), beta (rad)]; the measurement vector is [h/b, alpha, beta], so the plunge
  standard deviation is divided by the semichord b. Optionally a constant sensor bias and a
  quantization of each reading to a step (an encoder's count, an ADC's LSB), in the same
  physical units; the Kalman filter sees the quantization as white noise of variance q^2/12
  (`measurement_covariance`), the bias not at all (a calibration error it cannot observe).
  `WIND_TUNNEL_SENSOR_STD` are the default levels (typical wind-tunnel sensors, below).

Gusts (optional, `GustInput`): a vertical gust u_g = w_g / U at the leading edge, held over
each sample like the command, drives the aerodynamic ROM's gust channel (its own ARMA states
appended to x); its loads enter the structural equations where the other aerodynamic loads
do. The gust record comes from its own generator (seeded from the scenario's seed), so the
sensor noise of a run is the same with and without turbulence.

One seeded numpy Generator draws, in this fixed order, z_0 at reset, then per step w_k
followed by z_{k+1}, so a run is reproducible from its seed however often `measure` is called.
"""
from dataclasses import dataclass
from typing import Optional

import numpy as np

from .errors import InputError

# scipy is imported where it is used: the command line imports this module to validate a
# scenario before it starts the nodes, and must not pay scipy's import (0.3-1.7 s) for that.

MEASURED_OUTPUTS = ("plunge", "pitch", "flap")

# Typical wind-tunnel sensors of a pitch-plunge-flap section (typical values, not one rig's data
# sheet; README "Sensors and turbulence"):
# - pitch and flap: an optical incremental encoder of 4096 lines/rev read in x4 quadrature,
#   16384 counts/rev, one count 2 pi / 16384 = 3.83e-4 rad (0.022 deg);
# - plunge: a laser-triangulation (or LVDT) displacement sensor of +-25 mm range, electronic
#   noise about 0.05 % of its 50 mm span rms at 1 kHz bandwidth, 25 um; its 16-bit ADC step
#   is 50 mm / 2^16 = 0.76 um.
ENCODER_COUNT_RAD = 2.0 * np.pi / 16384
DISPLACEMENT_ADC_STEP_M = 50e-3 / 2**16
DISPLACEMENT_SENSOR_STD_M = 25e-6
# Quantization steps of [h (m), alpha, beta (rad)] of those sensors (scenario sensor_quantization).
WIND_TUNNEL_QUANTIZATION = (DISPLACEMENT_ADC_STEP_M, ENCODER_COUNT_RAD, ENCODER_COUNT_RAD)
# Default std per sample of [h (m), alpha, beta (rad)]: the displacement sensor's noise, and for
# the encoders the variance of their count, q^2/12 (an encoder has no other noise).
WIND_TUNNEL_SENSOR_STD = (DISPLACEMENT_SENSOR_STD_M, ENCODER_COUNT_RAD / np.sqrt(12.0),
                          ENCODER_COUNT_RAD / np.sqrt(12.0))
# Position of d alpha / d tau in x_s = [h/b, alpha, beta, h'/b, alpha', beta'].
PITCH_RATE_INDEX = 4


@dataclass(frozen=True)
class PlantConfig:
    """Settings of a :class:`DiscretePlant`.

    Attributes
    ----------
    dt_s : float
        Sample step [s] (1e-3: 1 kHz).
    process_noise_intensity : float or tuple of 3 floats
        Intensity S of the white disturbance load coefficients [C_l, C_m, C_beta],
        [coefficient^2 s] (physical time; 0: none). See `NoiseModel`.
    measurement_noise_std : float or tuple of 3 floats
        Standard deviation of the noise on each sample of [h (m), alpha (rad), beta (rad)].
    seed : int
        Seed of the plant's numpy Generator.
    flap_angle_limit_rad : float, optional
        |beta_c| limit of the actuator (None: unlimited).
    flap_rate_limit_rad_s : float, optional
        Limit of |beta_c(k) - beta_c(k-1)| / dt_s (None: unlimited).
    pitch_rate_perturbation_rad_s : float
        Pitch-rate increment d alpha / dt [rad/s] added to the state at `perturbation_step`.
    perturbation_step : int, optional
        Step k at which the perturbation is applied, before y_k is measured (None: never).
    sensor_bias : float or tuple of 3 floats
        Constant offset of the readings of [h (m), alpha (rad), beta (rad)].
    sensor_quantization : float or tuple of 3 floats
        Step each reading of [h (m), alpha (rad), beta (rad)] is rounded to (0: none).
    """

    dt_s: float = 1e-3
    process_noise_intensity: object = 0.0
    measurement_noise_std: object = 0.0
    seed: int = 0
    flap_angle_limit_rad: Optional[float] = None
    flap_rate_limit_rad_s: Optional[float] = None
    pitch_rate_perturbation_rad_s: float = 0.0
    perturbation_step: Optional[int] = None
    sensor_bias: object = 0.0
    sensor_quantization: object = 0.0

    def __post_init__(self):
        if not (np.isfinite(self.dt_s) and self.dt_s > 0):
            raise InputError(f"dt_s must be a positive number of seconds, got {self.dt_s!r}")
        self.noise  # validates both noise settings
        for name in ("flap_angle_limit_rad", "flap_rate_limit_rad_s"):
            value = getattr(self, name)
            if value is not None and not (np.isfinite(value) and value > 0):
                raise InputError(f"{name} must be positive or absent, got {value!r}")
        if self.perturbation_step is not None and self.perturbation_step < 0:
            raise InputError(f"perturbation step must be >= 0, got {self.perturbation_step!r}")


    @property
    def noise(self):
        """The `NoiseModel` of these settings."""
        return NoiseModel(self.process_noise_intensity, self.measurement_noise_std,
                          self.sensor_bias, self.sensor_quantization)


def _three_numbers(value, name, non_negative=True):
    try:
        values = np.broadcast_to(np.asarray(value, dtype=float), (3,)).copy()
    except (TypeError, ValueError):
        raise InputError(f"{name} must be a number or 3 numbers, got {value!r}") from None
    if not np.all(np.isfinite(values)):
        raise InputError(f"{name} must be finite, got {value!r}")
    if non_negative and not np.all(values >= 0):
        raise InputError(f"{name} must be >= 0, got {value!r}")
    return values


def disturbance_input(model, v_star):
    """G (n, 3): how disturbance load coefficients [C_l, C_m, C_beta] enter the model at v*.

    The same path as the aerodynamic loads (Eq. 8: x_s' = A_s x_s + (v*^2/pi) B_s S C, with
    S = diag(-1, 2, 2)); rows of the aerodynamic states are zero, so G is the same in every
    realization of the ROM that keeps the structural states first.
    """
    from .structure import structural_state_space

    _, b_s = structural_state_space(model.params)
    G = np.zeros((model.n_states, 3))
    G[:6] = (v_star ** 2 / np.pi) * b_s @ np.diag([-1.0, 2.0, 2.0])
    return G


@dataclass(frozen=True)
class NoiseModel:
    """Where the process and measurement noise enter, in physical units (module docstring).

    Attributes
    ----------
    load_intensity : float or 3 floats
        S of the white disturbance load coefficients [C_l, C_m, C_beta] [coefficient^2 s].
    sensor_std : float or 3 floats
        Standard deviation per sample of the sensors [h (m), alpha (rad), beta (rad)].
    sensor_bias : float or 3 floats
        Constant offset of the readings [h (m), alpha (rad), beta (rad)] (not seen by the filter).
    sensor_quantization : float or 3 floats
        Reading step [h (m), alpha (rad), beta (rad)], 0: none; the filter counts it as white
        noise of variance q^2 / 12.

    The plant and the Kalman filter both read `process_intensity` and `measurement_covariance`.
    """

    load_intensity: object = 0.0
    sensor_std: object = 0.0
    sensor_bias: object = 0.0
    sensor_quantization: object = 0.0

    def __post_init__(self):
        object.__setattr__(self, "load_intensity",
                           tuple(_three_numbers(self.load_intensity, "process_noise")))
        object.__setattr__(self, "sensor_std", tuple(_three_numbers(self.sensor_std, "measurement_noise")))
        object.__setattr__(self, "sensor_bias",
                           tuple(_three_numbers(self.sensor_bias, "sensor_bias", non_negative=False)))
        object.__setattr__(self, "sensor_quantization",
                           tuple(_three_numbers(self.sensor_quantization, "sensor_quantization")))

    @property
    def has_process_noise(self):
        return any(value > 0 for value in self.load_intensity)

    @property
    def has_measurement_noise(self):
        return any(value > 0 for value in self.sensor_std)

    def process_intensity(self, model, v_star):
        """W = G diag(S) G' omega_alpha (n, n): the continuous process-noise intensity per unit tau."""
        G = disturbance_input(model, v_star)
        return float(model.params.omega_alpha) * G @ np.diag(self.load_intensity) @ G.T

    @property
    def has_sensor_errors(self):
        """Noise, bias or quantization on any sensor."""
        return self.has_measurement_noise or any(self.sensor_bias) or any(self.sensor_quantization)

    def measurement_std(self, model):
        """(3,) standard deviation of the white noise on [h/b, alpha, beta] per sample."""
        return np.asarray(self.sensor_std) / measurement_scale(model)

    def effective_std(self, model):
        """(3,) std of [h/b, alpha, beta] the filter assumes: noise and quantization, q^2/12."""
        quantization = np.asarray(self.sensor_quantization) / measurement_scale(model)
        return np.sqrt(self.measurement_std(model) ** 2 + quantization ** 2 / 12.0)

    def measurement_covariance(self, model, outputs=None):
        """V_d (m, m): covariance per sample of the measured outputs (default all three)."""
        std = self.effective_std(model)
        rows = range(3) if outputs is None else [MEASURED_OUTPUTS.index(name) for name in outputs]
        return np.diag([std[row] ** 2 for row in rows])


def measurement_scale(model):
    """(3,) physical unit of each entry of y = [h/b, alpha, beta]: [b (m), 1, 1]."""
    return np.array([float(getattr(model.params, "semichord", 1.0)), 1.0, 1.0])


def zoh_discretize(A, B, dt):
    """Exact zero-order-hold discretisation: expm([[A, B], [0, 0]] dt) -> (A_d, B_d)."""
    import scipy.linalg

    n, p = B.shape
    augmented = np.zeros((n + p, n + p))
    augmented[:n, :n], augmented[:n, n:] = A, B
    phi = scipy.linalg.expm(augmented * dt)
    return phi[:n, :n], phi[:n, n:]


def covariance_factor(covariance):
    """F with F F' = covariance, for a covariance that may be numerically semi-definite (fast
    aerodynamic states) where Cholesky fails: eigenvectors scaled by sqrt(clipped eigenvalues)."""
    eigval, eigvec = np.linalg.eigh(covariance)
    return eigvec * np.sqrt(np.clip(eigval, 0.0, None))


def process_noise_covariance(A, intensity, dt):
    """Covariance of integral_0^dt e^{A s} w(s) ds for white w of intensity W.

    Van Loan: expm([[-A, W], [0, A']] dt) = [[., F12], [0, F22]], W_d = F22' F12.

    Parameters
    ----------
    A : (n, n) array
    intensity : float or (n, n) array
        W (a float means W = intensity * I).
    dt : float
    """
    import scipy.linalg

    n = A.shape[0]
    W = intensity * np.eye(n) if np.ndim(intensity) == 0 else np.asarray(intensity, dtype=float)
    block = np.zeros((2 * n, 2 * n))
    block[:n, :n], block[:n, n:], block[n:, n:] = -A, W, A.T
    F = scipy.linalg.expm(block * dt)
    covariance = F[n:, n:].T @ F[:n, n:]
    return 0.5 * (covariance + covariance.T)


class GustInput:
    """The gust channel of a plant: the gust ROM and where u_g = w_g / U comes from.

    Parameters
    ----------
    rom : flutter_sim.rom.AeroROM
        One-input gust channel (`flutter_sim.rom.build_gust_rom`), aerodynamic time s.
    speed_m_s : float
        Free-stream speed U [m/s] (turns w_g into u_g).
    turbulence : flutter_sim.turbulence.GustGenerator, optional
        Turbulent w_g [m/s], one sample per plant step.
    discrete_gust : callable, optional
        ``discrete_gust(time_s) -> w_g`` [m/s] (e.g. the 1-cosine gust), added.
    """

    def __init__(self, rom, speed_m_s, turbulence=None, discrete_gust=None):
        self.rom, self.speed_m_s = rom, float(speed_m_s)
        self.turbulence, self.discrete_gust = turbulence, discrete_gust

    def reset(self):
        if self.turbulence is not None:
            self.turbulence.reset()

    def next(self, time_s):
        """u_g [-] over the sample that starts at ``time_s``."""
        w_g = 0.0 if self.turbulence is None else self.turbulence.next()
        if self.discrete_gust is not None:
            w_g += float(self.discrete_gust(time_s))
        return w_g / self.speed_m_s


def gust_augmented_matrices(model, v_star, A, B, gust_rom):
    """Continuous (A, [B, B_g], C_f) of the model with the gust channel's states appended.

    x = [x_ae; x_g]: x_g' = A_g x_g + B_g u_g, gust loads C_g x_g + D_g u_g entering through
    `disturbance_input` (the path of the aerodynamic loads). Time tau.
    """
    a_g, b_g, c_g, d_g = gust_rom.structural_time(v_star, model.params.mu)
    G = disturbance_input(model, v_star)
    n, n_g = A.shape[0], a_g.shape[0]
    A_aug = np.zeros((n + n_g, n + n_g))
    A_aug[:n, :n], A_aug[:n, n:], A_aug[n:, n:] = A, G @ c_g, a_g
    B_aug = np.zeros((n + n_g, 2))
    B_aug[:n, 0] = B[:, 0]
    B_aug[:n, 1], B_aug[n:, 1] = (G @ d_g)[:, 0], b_g[:, 0]
    return A_aug, B_aug, np.hstack([np.zeros((3, n)), c_g]), d_g[:, 0]


class DiscretePlant:
    """The aeroelastic model at one speed v*, stepped at ``config.dt_s``.

    Parameters
    ----------
    model : AeroelasticModel
        Has ``state_matrices(v_star) -> (A, B)``, ``measurement_matrix(outputs)`` and
        ``force_matrix(v_star)``, time tau; ``params.omega_alpha`` [rad/s].
    v_star : float
        Reduced velocity v* = U / (b omega_alpha sqrt(mu)).
    config : PlantConfig
    gust : GustInput, optional
        The gust channel and its gust (None: no gust states, the plant of a still atmosphere).
    """

    def __init__(self, model, v_star, config=PlantConfig(), gust=None):
        self._configure(model, v_star, config)
        self.gust = gust
        A, B = model.state_matrices(self.v_star)
        A = np.asarray(A, dtype=float)
        B = np.asarray(B, dtype=float).reshape(A.shape[0], 1)
        n_model = A.shape[0]
        force_matrix = np.asarray(model.force_matrix(self.v_star), dtype=float)
        W = None
        if config.noise.has_process_noise:
            W = config.noise.process_intensity(model, self.v_star)
        if gust is None:
            self.A_d, B_d = zoh_discretize(A, B, self.dt_tau)
            self.B_d, self.B_gust_d, self._gust_feedthrough = B_d.ravel(), None, None
        else:
            A, B_both, gust_forces, self._gust_feedthrough = gust_augmented_matrices(model, self.v_star, A, B, gust.rom)
            self.A_d, B_d = zoh_discretize(A, B_both, self.dt_tau)
            self.B_d, self.B_gust_d = B_d[:, 0].copy(), B_d[:, 1].copy()
            force_matrix = np.hstack([force_matrix, np.zeros((3, A.shape[0] - n_model))]) + gust_forces
            if W is not None:
                import scipy.linalg

                W = scipy.linalg.block_diag(W, np.zeros((A.shape[0] - n_model,) * 2))
        self.n_states = A.shape[0]
        self.C = np.hstack([np.asarray(model.measurement_matrix(MEASURED_OUTPUTS), dtype=float),
                            np.zeros((3, self.n_states - n_model))])
        self.force_matrix = force_matrix
        if W is not None:
            self._process_noise_factor = covariance_factor(process_noise_covariance(A, W, self.dt_tau))
        else:
            self._process_noise_factor = None
        self.reset()

    def _configure(self, model, v_star, config):
        """What every sampled plant shares: speed, sample step, sensors' noise, limits, kick."""
        self.model = model
        self.v_star = float(v_star)
        self.config = config
        self.omega_alpha = float(model.params.omega_alpha)
        self.dt_tau = self.omega_alpha * config.dt_s
        self.gust = None
        self._measurement_std = config.noise.measurement_std(model)
        self._measurement_noisy = bool(np.any(self._measurement_std > 0))
        self._sensor_scale = measurement_scale(model)
        self._sensor_bias = np.asarray(config.noise.sensor_bias)
        self._sensor_step = np.asarray(config.noise.sensor_quantization)
        self._sensor_quantized = bool(np.any(self._sensor_step > 0))
        self._rate_step = (None if config.flap_rate_limit_rad_s is None
                           else config.flap_rate_limit_rad_s * config.dt_s)
        self._pitch_rate_kick = config.pitch_rate_perturbation_rad_s / self.omega_alpha

    def reset(self, initial_state=None):
        """Back to step 0: state ``initial_state`` (default zero), fresh generator from the seed.

        Parameters
        ----------
        initial_state : (n_states,) array, optional
        """
        self.step_index = 0
        self._rng = np.random.default_rng(self.config.seed)
        self._x = (np.zeros(self.n_states) if initial_state is None
                   else np.array(initial_state, dtype=float).reshape(self.n_states))
        self.applied_command = 0.0
        self.gust_input = 0.0
        if self.gust is not None:
            self.gust.reset()
        self.limited_commands = 0   # commands the actuator limits changed (clipped), this run
        self._apply_perturbation_if_due()
        self._draw_measurement()

    @property
    def perturbation_step(self):
        """Step at which the pitch-rate perturbation is applied (None: never)."""
        return self.config.perturbation_step

    @property
    def state(self):
        """Copy of the true aeroelastic state x_k, (n_states,)."""
        return self._x.copy()

    def _apply_perturbation_if_due(self):
        if self.step_index == self.config.perturbation_step:
            self._x[PITCH_RATE_INDEX] += self._pitch_rate_kick

    def _draw_measurement(self):
        self._y = self.C @ self._x
        if self._measurement_noisy:
            self._y += self._measurement_std * self._rng.standard_normal(3)
        if self._sensor_quantized or np.any(self._sensor_bias):
            reading = self._y * self._sensor_scale + self._sensor_bias  # physical units
            step = np.where(self._sensor_step > 0, self._sensor_step, 1.0)
            reading = np.where(self._sensor_step > 0, np.round(reading / step) * step, reading)
            self._y = reading / self._sensor_scale

    def measure(self):
        """y_k = C x_k + z_k: [h/b, alpha (rad), beta (rad)], (3,) (a copy)."""
        return self._y.copy()

    def limit(self, flap_command):
        """The command the actuator applies: rate-limited from the last one, then clipped [rad]."""
        u = float(flap_command)
        if not np.isfinite(u):
            raise InputError(f"flap command must be a finite number of radians, got {flap_command!r}")
        if self._rate_step is not None:
            u = min(max(u, self.applied_command - self._rate_step), self.applied_command + self._rate_step)
        limit = self.config.flap_angle_limit_rad
        if limit is not None:
            u = min(max(u, -limit), limit)
        return u

    def step(self, flap_command):
        """Hold ``flap_command`` (rad, through the actuator limits) over [k, k+1]; k += 1.

        Returns
        -------
        float
            The command actually applied [rad].
        """
        u = self.limit(flap_command)
        if u != flap_command:
            self.limited_commands += 1
        self.applied_command = u
        self._x = self._advance(u)
        self.step_index += 1
        self._apply_perturbation_if_due()
        self._draw_measurement()
        return u

    def _advance(self, u):
        """x_{k+1} from x_k under the applied command u (draws w_k)."""
        x = self.A_d @ self._x + self.B_d * u
        if self.gust is not None:
            self.gust_input = self.gust.next(self.step_index * self.config.dt_s)
            x += self.B_gust_d * self.gust_input
        if self._process_noise_factor is not None:
            x += self._process_noise_factor @ self._rng.standard_normal(self.n_states)
        return x

    def truth(self):
        """True state at step k.

        Returns
        -------
        dict
            ``structural_state`` (6,) [h/b, alpha, beta, and their d/dtau], ``aero_state``
            (n_states - 6,, with the gust channel's states last), ``cl``, ``cm``, ``c_beta``
            (floats, reference chord 2b; with the gust loads of the last gust sample
            ``gust_input`` = w_g / U).
        """
        loads = self.force_matrix @ self._x
        if self.gust is not None:
            loads = loads + self._gust_feedthrough * self.gust_input
        cl, cm, c_beta = loads
        return {"structural_state": self._x[:6].copy(), "aero_state": self._x[6:].copy(),
                "cl": float(cl), "cm": float(cm), "c_beta": float(c_beta)}
