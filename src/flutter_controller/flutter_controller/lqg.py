"""LQG flutter-suppression compensator (paper Eq. 16-22), continuous and sampled-data.

The plant is the coupled aeroelastic model in structural time tau = omega_alpha t::

    x' = A x + B beta_c + w,      Y = C x + z,

w and z white with intensities W (n, n) and V (m, m). The LQR gain K minimises
J = integral(x' Q x + beta_c R beta_c) with Q = q E, R = r (paper: q = 10, r = 1); the Kalman
gain L comes from the dual Riccati equation; the compensator (Eq. 21-22, D_ae = 0) is::

    x_hat' = (A - B K - L C) x_hat + L Y,      beta_c = -K x_hat.

`DiscreteCompensator` is the same design for a sampled plant (zero-order-hold input, sample step
dtau): the cost and the process noise are discretised exactly (Van Loan), the measurement noise
is averaged over one sample (V_d = V / dtau), and the Kalman filter runs in filter
(current-estimate) form, so the command answering y_k uses y_k itself. It is the object that the
offline simulation and the ROS controller node both execute.

Riccati equations are solved by python-control (``control.lqr``, ``control.lqe``,
``control.dlqr``) and scipy (``scipy.linalg.solve_discrete_are``).

Plant for control (`control_model`): the identified ARMA ROM's realization (Eq. 10-12, then
inverse Tustin) is non-minimal and very badly scaled (ARMA coefficients up to ~1e5 that cancel;
in karpel1981 the Riccati solution of Q = 10 E on those states has norm ~1e17, relative
residual 1e-2..1e-1, and scipy fails at some speeds). Q = q E depends on the realization of
the aerodynamic states anyway, so the design uses the minimal balanced realization of the same
ROM (discrete square-root balancing from Krylov factors, states with Hankel singular values
below 1e-10 of the largest dropped): same transfer function (to ~1e-5), same flutter speed,
well-conditioned Riccati equations. Q = q E and W = w E act on [x_s; balanced x_a]. The truth
plant (`flutter_sim.plant`) keeps the full model; closed loops are always evaluated with it.
"""
import dataclasses
from dataclasses import dataclass
import functools

import control
import numpy as np
import scipy.linalg

from flutter_sim.aeroelastic import AeroelasticModel
from flutter_sim.errors import InputError
from flutter_sim.plant import MEASURED_OUTPUTS, process_noise_covariance
from flutter_sim.rom import bilinear_to_continuous

DEFAULT_STATE_WEIGHT = 10.0
DEFAULT_CONTROL_WEIGHT = 1.0
# Design speed and Kalman noise intensities: robustness choices for OUR model (the paper gives
# neither), not tuned toward the paper's numbers. A compensator designed at one speed and held
# must keep the wing stable from low speed up to above the speed it has to hold, the
# perturbation speed 1.05 v*_f, so it is designed there. The noise intensities (per unit tau;
# W on every state of the design model, V on each of h/b, alpha, beta) set how much the filter
# trusts the model at v*_d: a light W and a heavy V give a slow, model-trusting estimator that
# tolerates the speed mismatch of a fixed design. Measured on karpel1981, Mach 0, closed-loop
# flutter speed of the fixed design (first instability scanning up from 0.2 v*_f, `closed_loop`)
# / v*_f for plain, morph2, morph3, morph4:
#   W = 1, V = 1e-2, design 1.0 (the former defaults): 0.74, 0.73, 0.71, 0.69 (low-speed loss);
#   W = 1e-2, V = 1, design 1.05 (these defaults):     1.087, 1.102, 1.113, 1.121 (stable from 0.2 up);
#   W = 1e-3, V = 1, design 1.05:                      1.074, 1.090, 1.100, 1.106;
#   W = 3e-2, V = 1, design 1.05:                      0.86, 0.83, 0.80, 0.79 (low-speed loss);
#   W = 1e-2, V = 1, design 1.0:                       1.035, 1.040, 1.047, 1.052;
#   W = 1e-2, V = 1, design 1.1:                       1.150, 1.183, 1.209, morph4 unstable at 0.2;
#   W = 1e-2, V = 1, design 1.15:                      1.221, 1.288, morph3/morph4 unstable at 0.2.
# A higher design speed buys more, until the design no longer holds at low speed.
# `flutter report` recomputes this sensitivity table.
DEFAULT_DESIGN_SPEED_RATIO = 1.05
DEFAULT_PROCESS_NOISE_INTENSITY = 1e-2
DEFAULT_MEASUREMENT_NOISE_INTENSITY = 1.0


# Balancing: drop states below this fraction of the largest Hankel singular value, and sum
# the Krylov factors until the slowest mode has decayed by DECAY.
HANKEL_RTOL = 1e-10
KRYLOV_DECAY = 1e-12


def minimal_balanced_realization(a, b, c, d, rtol=HANKEL_RTOL, decay=KRYLOV_DECAY):
    """Minimal balanced realization of a stable discrete system (square-root method).

    The gramian factors come from QR of the Krylov sequences [b, a b, a^2 b, ...] and
    [c; c a; ...] (never forming the gramians, whose squares lose the small directions).

    Parameters
    ----------
    a, b, c, d : arrays (n, n), (n, m), (p, n), (p, m)
        Discrete system, spectral radius < 1.
    rtol : float
        Keep states whose Hankel singular value exceeds rtol times the largest.
    decay : float
        Krylov length N from rho(a)^N = decay.

    Returns
    -------
    a_r, b_r, c_r, d : arrays
        Balanced realization of order r.
    hankel_singular_values : (n,) array
        All of them (descending).
    """
    radius = np.max(np.abs(np.linalg.eigvals(a)))
    if not radius < 1.0:
        raise ValueError(f"system not stable (spectral radius {radius:.6g})")
    length = int(np.ceil(np.log(decay) / np.log(radius))) if radius > 0 else 1

    def krylov(matrix, start):
        blocks = [start]
        for _ in range(length):
            blocks.append(matrix @ blocks[-1])
        return np.linalg.qr(np.hstack(blocks).T, mode="r")

    factor_c, factor_o = krylov(a, b), krylov(a.T, c.T)  # W_c = R_c' R_c, W_o = R_o' R_o
    U, hsv, Vt = np.linalg.svd(factor_o @ factor_c.T)
    r = int(np.sum(hsv > rtol * hsv[0]))
    scale = 1.0 / np.sqrt(hsv[:r])
    T = factor_c.T @ Vt[:r].T * scale
    T_inv = (U[:, :r] * scale).T @ factor_o
    return T_inv @ a @ T, T_inv @ b, c @ T, d, hsv


class BalancedROM:
    """An aerodynamic ROM in its minimal balanced realization (the same transfer function).

    Parameters
    ----------
    rom : flutter_sim.rom.AeroROM
        Provides ``discrete()`` (Eq. 10-12) and ``ds``.

    Attributes
    ----------
    n_states : int
    hankel_singular_values : ndarray
        Of the original realization (descending); the first ``n_states`` are kept.
    """

    def __init__(self, rom):
        a, b, c, d, self.hankel_singular_values = minimal_balanced_realization(*rom.discrete())
        self.n_states = a.shape[0]
        self.ds = rom.ds
        self._continuous = bilinear_to_continuous(a, b, c, d, rom.ds)

    def continuous(self):
        """(A, B, C, D) in aerodynamic time s."""
        return self._continuous

    def structural_time(self, v_star, mu):
        """(A_a, B_a, C_a, D_a) in tau: A and B scaled by v* sqrt(mu), as `AeroROM`."""
        a, b, c, d = self._continuous
        factor = v_star * np.sqrt(mu)
        return factor * a, factor * b, c, d


@functools.lru_cache(maxsize=32)
def control_model(model):
    """The model the LQG is designed on: the same section with the ROM in minimal balanced form.

    Models without an identified ROM (``model.rom``, e.g. small analytic test models) are
    returned unchanged.
    """
    rom = getattr(model, "rom", None)
    if rom is None or not hasattr(rom, "discrete"):
        return model
    return AeroelasticModel(model.params, BalancedROM(rom))


def _intensity_matrix(value, size, name):
    """Scalar (times identity), vector (diagonal) or (size, size) matrix -> symmetric matrix."""
    matrix = np.asarray(value, dtype=float)
    if matrix.ndim == 0:
        matrix = float(matrix) * np.eye(size)
    elif matrix.ndim == 1 and matrix.shape == (size,):
        matrix = np.diag(matrix)
    if matrix.shape != (size, size):
        raise InputError(f"{name} must be a scalar, a length-{size} vector or a {size}x{size} "
                         f"matrix, got shape {matrix.shape}")
    if not np.all(np.isfinite(matrix)) or not np.allclose(matrix, matrix.T):
        raise InputError(f"{name} must be finite and symmetric")
    if np.min(np.linalg.eigvalsh(matrix)) < 0:
        raise InputError(f"{name} must be positive semi-definite")
    return matrix


def _positive(value, name):
    value = float(value)
    if not np.isfinite(value) or value <= 0:
        raise InputError(f"{name} must be a positive number, got {value}")
    return value


def lqr_gain(A, B, state_weight=DEFAULT_STATE_WEIGHT, control_weight=DEFAULT_CONTROL_WEIGHT):
    """Continuous LQR gain for Q = q E, R = r (paper Eq. 18-20).

    Parameters
    ----------
    A : (n, n) array
        State matrix (per unit tau).
    B : (n,) or (n, 1) array
        Input matrix of beta_c (rad).
    state_weight : float
        q in Q = q E.
    control_weight : float
        r in R = r.

    Returns
    -------
    K : (1, n) array
        Feedback gain, beta_c = -K x.
    P : (n, n) array
        Solution of A' P + P A - P B R^-1 B' P + Q = 0.
    """
    A = np.atleast_2d(np.asarray(A, dtype=float))
    B = np.asarray(B, dtype=float).reshape(A.shape[0], -1)
    q = _positive(state_weight, "state weight q")
    r = _positive(control_weight, "control weight r")
    K, P, _ = control.lqr(A, B, q * np.eye(A.shape[0]), r * np.eye(B.shape[1]))
    return np.asarray(K), np.asarray(P)


def kalman_filter_gain(A, C, process_noise_intensity=DEFAULT_PROCESS_NOISE_INTENSITY,
                       measurement_noise_intensity=DEFAULT_MEASUREMENT_NOISE_INTENSITY):
    """Continuous Kalman-Bucy gain L = P C' V^-1 (the filter of Eq. 21).

    Parameters
    ----------
    A : (n, n) array
        State matrix (per unit tau).
    C : (m, n) array
        Measurement matrix.
    process_noise_intensity : float, (n,) or (n, n) array
        W, intensity of w on every state (per unit tau).
    measurement_noise_intensity : float, (m,) or (m, m) array
        V, intensity of z (per unit tau).

    Returns
    -------
    L : (n, m) array
    P : (n, n) array
        Steady error covariance, A P + P A' - P C' V^-1 C P + W = 0.
    """
    A = np.atleast_2d(np.asarray(A, dtype=float))
    C = np.atleast_2d(np.asarray(C, dtype=float))
    n, m = A.shape[0], C.shape[0]
    W = _intensity_matrix(process_noise_intensity, n, "process noise intensity")
    V = _intensity_matrix(measurement_noise_intensity, m, "measurement noise intensity")
    L, P, _ = control.lqe(A, np.eye(n), C, W, V)
    return np.asarray(L), np.asarray(P)


def discrete_kalman_gains(Ad, C, Wd, Vd):
    """Steady discrete Kalman gains in filter and predictor form.

    With P the a-priori covariance (solution of the filter DARE),
    the filter (current-estimate) gain is M = P C' (C P C' + Vd)^-1, used as
    x_hat(k|k) = x_hat(k|k-1) + M (y_k - C x_hat(k|k-1)); the predictor gain returned by
    ``control.dlqe`` is Ad M (python-control issue #1173).

    Parameters
    ----------
    Ad : (n, n) array
    C : (m, n) array
    Wd : (n, n) array
        Covariance of the discrete process noise w_k.
    Vd : (m, m) array
        Covariance of the discrete measurement noise z_k.

    Returns
    -------
    filter_gain : (n, m) array
    predictor_gain : (n, m) array
    P : (n, n) array
        A-priori error covariance.
    """
    P = scipy.linalg.solve_discrete_are(Ad.T, C.T, Wd, Vd)
    P = 0.5 * (P + P.T)
    filter_gain = np.linalg.solve(C @ P @ C.T + Vd, C @ P).T
    return filter_gain, Ad @ filter_gain, P


def zoh_cost_and_noise(A, B, Q, R, W, dt):
    """Exact sampled-data equivalents for a zero-order-hold input over one step dt.

    Van Loan's matrix exponentials give, with z = [x; u] and u held over the step,
    Ad, Bd, the discrete cost sum(x_k' Qd x_k + 2 x_k' Nd u_k + u_k' Rd u_k) equal to the
    continuous cost integral, and the covariance Wd of the integrated process noise.

    Parameters
    ----------
    A : (n, n), B : (n, p), Q : (n, n), R : (p, p), W : (n, n) arrays
    dt : float
        Sample step in the time unit of A.

    Returns
    -------
    Ad, Bd, Qd, Rd, Nd, Wd : arrays
    """
    n, p = B.shape
    A_aug = np.zeros((n + p, n + p))
    A_aug[:n, :n], A_aug[:n, n:] = A, B
    Q_aug = scipy.linalg.block_diag(Q, R)
    size = n + p
    cost = np.zeros((2 * size, 2 * size))
    cost[:size, :size] = -A_aug.T
    cost[:size, size:] = Q_aug
    cost[size:, size:] = A_aug
    E = scipy.linalg.expm(cost * dt)
    Phi = E[size:, size:]
    Q_disc = Phi.T @ E[:size, size:]
    Q_disc = 0.5 * (Q_disc + Q_disc.T)
    Ad, Bd = Phi[:n, :n], Phi[:n, n:]
    Wd = process_noise_covariance(A, W, dt)
    return Ad, Bd, Q_disc[:n, :n], Q_disc[n:, n:], Q_disc[:n, n:], Wd


@dataclass(frozen=True)
class LQGDesign:
    """A continuous LQG design for one plant (A, B, C).

    Attributes
    ----------
    A, B, C : arrays (n, n), (n, 1), (m, n)
        Plant in tau time, input beta_c (rad), outputs e.g. [h/b, alpha, beta].
    lqr_gain : (1, n) array
        K, beta_c = -K x_hat.
    kalman_gain : (n, m) array
        L of Eq. 21.
    state_weight, control_weight : float
        q, r.
    process_noise_intensity : (n, n) array
    measurement_noise_intensity : (m, m) array
    outputs : tuple of str or None
        Names of the measured outputs, when designed for a model.
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    lqr_gain: np.ndarray
    kalman_gain: np.ndarray
    state_weight: float
    control_weight: float
    process_noise_intensity: np.ndarray
    measurement_noise_intensity: np.ndarray
    outputs: object = None

    def compensator_matrices(self):
        """(A_c, B_c, C_c) of Eq. 21-22: x_hat' = A_c x_hat + B_c Y, beta_c = C_c x_hat."""
        K, L = self.lqr_gain, self.kalman_gain
        return self.A - self.B @ K - L @ self.C, L, -K

    def compensator(self):
        """The compensator Eq. 21-22 as a ``control.StateSpace`` (input Y, output beta_c)."""
        A_c, B_c, C_c = self.compensator_matrices()
        return control.ss(A_c, B_c, C_c, np.zeros((1, self.C.shape[0])))

    def closed_loop_matrix(self, A=None, B=None, C=None):
        """State matrix of a plant (A, B, C) with this compensator, state [x; x_hat].

        Parameters
        ----------
        A, B, C : arrays, optional
            The plant the compensator is applied to (it may have another realization and
            order than the design plant, with the same outputs); default the design plant.
            The plant at another speed gives the fixed-design closed loop there.
        """
        A = self.A if A is None else np.asarray(A, dtype=float)
        B = self.B if B is None else np.asarray(B, dtype=float).reshape(-1, 1)
        C = self.C if C is None else np.atleast_2d(np.asarray(C, dtype=float))
        A_c, B_c, C_c = self.compensator_matrices()
        return np.block([[A, B @ C_c], [B_c @ C, A_c]])


def design_lqg(A, B, C, state_weight=DEFAULT_STATE_WEIGHT, control_weight=DEFAULT_CONTROL_WEIGHT,
               process_noise_intensity=DEFAULT_PROCESS_NOISE_INTENSITY,
               measurement_noise_intensity=DEFAULT_MEASUREMENT_NOISE_INTENSITY):
    """LQR (Q = q E, R = r) plus Kalman filter for the plant (A, B, C).

    Parameters
    ----------
    A : (n, n) array
    B : (n,) or (n, 1) array
    C : (m, n) array
    state_weight, control_weight : float
        q and r (paper: 10 and 1).
    process_noise_intensity, measurement_noise_intensity : float or array
        W and V (see `kalman_filter_gain`).

    Returns
    -------
    LQGDesign
    """
    A = np.atleast_2d(np.asarray(A, dtype=float))
    B = np.asarray(B, dtype=float).reshape(A.shape[0], 1)
    C = np.atleast_2d(np.asarray(C, dtype=float))
    n, m = A.shape[0], C.shape[0]
    W = _intensity_matrix(process_noise_intensity, n, "process noise intensity")
    V = _intensity_matrix(measurement_noise_intensity, m, "measurement noise intensity")
    K, _ = lqr_gain(A, B, state_weight, control_weight)
    L, _ = kalman_filter_gain(A, C, W, V)
    return LQGDesign(A, B, C, K, L, float(state_weight), float(control_weight), W, V)


def design_for_model(model, v_star, q=DEFAULT_STATE_WEIGHT, r=DEFAULT_CONTROL_WEIGHT,
                     outputs=MEASURED_OUTPUTS, **noise):
    """LQG design for the coupled model at v*, on its `control_model`.

    Parameters
    ----------
    model : AeroelasticModel
    v_star : float
    q, r : float
        Q = q E, R = r.
    outputs : sequence of str
        Measured outputs (``model.measurement_matrix`` names; default h/b, alpha, beta).
    **noise
        ``process_noise_intensity``, ``measurement_noise_intensity``.

    Returns
    -------
    LQGDesign
        Its state is [x_s; balanced x_a]; structural states first, like the model's.
    """
    design_model = control_model(model)
    A, B = design_model.state_matrices(v_star)
    design = design_lqg(A, B, design_model.measurement_matrix(tuple(outputs)), q, r, **noise)
    return dataclasses.replace(design, outputs=tuple(outputs))


class DiscreteCompensator:
    """Sampled-data LQG compensator that runs at the plant's sample rate.

    At sample k it takes y_k, updates the estimate x_hat(k|k) (filter form), answers
    u_k = -K_d x_hat(k|k) and predicts x_hat(k+1|k) = A_d x_hat(k|k) + B_d u_k. As one
    state-space recursion on xp = x_hat(k|k-1)::

        u_k = C_k xp + D_k y_k,     xp <- A_k xp + B_k y_k.

    Parameters
    ----------
    design : LQGDesign
        The continuous design whose plant, weights and noise intensities are sampled.
    dt : float
        Sample step in tau (dtau = omega_alpha * dt_s).
    """

    def __init__(self, design, dt):
        self.design = design
        self.dt = _positive(dt, "sample step dtau")
        A, B, C = design.A, design.B, design.C
        Q = design.state_weight * np.eye(A.shape[0])
        R = np.array([[design.control_weight]])
        Ad, Bd, Qd, Rd, Nd, Wd = zoh_cost_and_noise(A, B, Q, R, design.process_noise_intensity,
                                                    self.dt)
        Vd = design.measurement_noise_intensity / self.dt
        Kd, _, _ = control.dlqr(Ad, Bd, Qd, Rd, Nd)
        filter_gain, predictor_gain, _ = discrete_kalman_gains(Ad, C, Wd, Vd)
        self.Ad, self.Bd, self.C = Ad, Bd, C
        self.lqr_gain = np.asarray(Kd)
        self.filter_gain = filter_gain
        self.predictor_gain = predictor_gain
        correction = np.eye(A.shape[0]) - filter_gain @ C
        regulated = Ad - Bd @ self.lqr_gain
        self._A = regulated @ correction
        self._B = regulated @ filter_gain
        self._C = (-self.lqr_gain @ correction).ravel()
        self._D = (-self.lqr_gain @ filter_gain).ravel()
        self._state = np.zeros(A.shape[0])

    def reset(self):
        """Zero the estimate (x_hat(0|-1) = 0)."""
        self._state[:] = 0.0

    def update(self, y):
        """Answer one measurement.

        Parameters
        ----------
        y : (m,) array
            Measurement y_k in the design's output units (e.g. [h/b, rad, rad]).

        Returns
        -------
        float
            beta_c (rad) to hold over [k, k+1].
        """
        u = float(self._C @ self._state + self._D @ y)
        self._state = self._A @ self._state + self._B @ y
        return u

    def state_space(self):
        """The recursion as a discrete ``control.StateSpace`` (input y, output beta_c, dt)."""
        return control.ss(self._A, self._B, self._C[None, :], self._D[None, :], self.dt)

    def closed_loop_matrix(self, Ad=None, Bd=None, C=None):
        """Discrete closed-loop state matrix with a ZOH plant, state [x_k; xp_k].

        Parameters
        ----------
        Ad, Bd, C : arrays, optional
            The sampled plant (any realization with the design's outputs); default the design
            plant sampled at dt.
        """
        Ad = self.Ad if Ad is None else Ad
        Bd = self.Bd if Bd is None else np.asarray(Bd).reshape(-1, 1)
        C = self.C if C is None else np.atleast_2d(C)
        C_k, D_k = self._C[None, :], self._D[None, :]
        return np.block([[Ad + Bd @ D_k @ C, Bd @ C_k], [self._B @ C, self._A]])
