"""LQG flutter-suppression compensator (paper Eq. 16-22), continuous and sampled-data.

The plant is the coupled aeroelastic model in structural time tau = omega_alpha t::

    x' = A x + B beta_c + G d,      Y = C x + z,

d the white disturbance load coefficients and z the sensor noise of a
`flutter_sim.plant.NoiseModel` (physical units; the plant draws its noise from the same model):
W = G S G' omega_alpha per unit tau (zero on the aerodynamic states), and the per-sample sensor
covariance V_d, i.e. the continuous intensity V = V_d dtau. The LQR gain K minimises
J = integral(x' Q x + beta_c R beta_c) (paper: Q = 10 E, R = 1); the Kalman gain L comes from
the dual Riccati equation; the compensator (Eq. 21-22, D_ae = 0) is::

    x_hat' = (A - B K - L C) x_hat + L Y,      beta_c = -K x_hat.

State weight conventions (``state_weight``; Q = q E in each):

- ``paper``: E on the paper's coordinates x_ae = [xi, dxi/dtau, x_a], x_a the ARMA state of
  Eq. 10 (the realization of `flutter_sim.rom.arma_state_space`, continuous by inverse Tustin,
  which keeps the state basis). Carried exactly into the solver's realization by congruence
  (below).
- ``structural``: E on the six structural states only (x_a unweighted): the physical energy-like
  cost, the same in every realization of the ROM.
- ``balanced``: E on [x_s; balanced x_a] of the force-balanced ROM (the project's former
  convention; the weight then depends on the balancing and means no physical quantity).

Realization for the solvers (`control_model`): the identified ARMA realization is non-minimal
and very badly scaled (coefficients up to ~1e5 that cancel; Riccati solutions ~1e17, relative
residual 1e-2..1e-1 in those coordinates), so the Riccati equations are solved on a balanced
realization z of the same ROM, x_a ~= T z, z = T+ x_a, Q' = T_full' Q T_full with
T_full = blockdiag(I_6, T). For ``paper`` and ``structural`` the ROM is balanced with the
output [C_a; I] (forces AND its own state), so that only states that are (numerically)
unreachable from xi are dropped: x_a of the plant (zero initial aerodynamic state, noise on
the structural equations only) stays in range(T) up to the truncation, and the error of the
map xi -> [forces; x_a] is bounded by 2 sum(dropped Hankel singular values)
(`ControlModel.truncation_bound`, relative to the largest). For karpel1981 nothing is dropped
(Hankel singular values 8.9e3 ... 1.1e-5, all above the 1e-10 threshold): the congruence is
exact, with T square and cond(T) ~ 4e11 (the scaling of Eq. 10's coordinates). For
``balanced`` the ROM is balanced on its forces only (today's minimal realization). The truth
plant (`flutter_sim.plant`) keeps the full model; closed loops are always evaluated with it.

`DiscreteCompensator` is the same design for a sampled plant (zero-order-hold input, sample step
dtau): the cost and the process noise are discretised exactly (Van Loan), the measurement
noise is the per-sample V_d, and the Kalman filter runs in filter (current-estimate) form, so
the command answering y_k uses y_k itself. `design` returns both as one
`compensator.LinearCompensator`, which the offline simulation and the ROS controller node run.

Rate-aware LQG (`rate_aware_design`, for an actuator with a rate limit): the plant augmented
with the flap command as an integrator state, beta_c' = u, the LQR on [x; beta_c] with
J = integral(x' Q x + r beta_c^2 + rho u^2), the same Kalman filter, and the compensator's output
the integrated command (smooth by design; rho -> 0 gives back the paper's loop). `design` picks
rho by `rate_weight_for_limit`: the smallest rho whose predicted steady RMS command rate (a
discrete Lyapunov equation of the sampled loop, `sampled_command_rate_std`) is at most the rate
limit / 3.

Riccati equations are solved by python-control (``control.lqr``, ``control.lqe``,
``control.dlqr``) and scipy (``scipy.linalg.solve_discrete_are``).
"""
import dataclasses
from dataclasses import dataclass
import functools

import numpy as np

from flutter_sim.aeroelastic import AeroelasticModel
from flutter_sim.errors import InputError
from flutter_sim.plant import MEASURED_OUTPUTS, NoiseModel, process_noise_covariance
from flutter_sim.rom import bilinear_to_continuous

from .compensator import LinearCompensator

DEFAULT_STATE_WEIGHT = 10.0
DEFAULT_CONTROL_WEIGHT = 1.0
STATE_WEIGHTS = ("paper", "structural", "balanced")
DEFAULT_STATE_WEIGHT_CONVENTION = "paper"
# The design speed and the Kalman filter's noise model are OUR choices (the paper gives
# neither), not tuned toward the paper's numbers. The design noise: disturbance load
# coefficients of intensity 1e-6 s (an rms load coefficient of 0.03 in a 1 kHz band) and
# sensors with 1e-3 m / 1e-3 rad per sample; `closed_loop.choose_design_speed` and
# `flutter report` measure the sensitivity to the design speed.
DEFAULT_DESIGN_SPEED_RATIO = 1.05
DEFAULT_DESIGN_NOISE = NoiseModel(load_intensity=1e-6, sensor_std=1e-3)


# Balancing: drop states below this fraction of the largest Hankel singular value, and sum
# the Krylov factors until the slowest mode has decayed by DECAY.
HANKEL_RTOL = 1e-10
KRYLOV_DECAY = 1e-12


def balancing_transform(a, b, c, rtol=HANKEL_RTOL, decay=KRYLOV_DECAY):
    """Square-root balanced truncation of a stable discrete system (a, b, c).

    The gramian factors come from QR of the Krylov sequences [b, a b, a^2 b, ...] and
    [c; c a; ...] (never forming the gramians, whose squares lose the small directions).

    Parameters
    ----------
    a, b, c : arrays (n, n), (n, m), (p, n)
        Discrete system, spectral radius < 1.
    rtol : float
        Keep states whose Hankel singular value exceeds rtol times the largest.
    decay : float
        Krylov length N from rho(a)^N = decay.

    Returns
    -------
    T : (n, r) array
        x ~= T z (z the balanced state).
    T_inv : (r, n) array
        z = T_inv x; T_inv T = I_r.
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
    return T, T_inv, hsv


class BalancedROM:
    """An aerodynamic ROM in a balanced realization (the same transfer function).

    Parameters
    ----------
    rom : flutter_sim.rom.AeroROM
        Provides ``discrete()`` (Eq. 10-12) and ``ds``.
    keep : {"state", "forces"}
        Balance the map xi -> [forces; x_a] (keeps every reachable direction of the Eq. 10
        state, so the paper's Q can be carried over) or xi -> forces (minimal realization).

    Attributes
    ----------
    n_states : int
    transform : (n_a, n_states) array
        x_a (Eq. 10 coordinates) ~= transform @ z.
    projection : (n_states, n_a) array
        z = projection @ x_a.
    hankel_singular_values : ndarray
        Of the original realization (descending); the first ``n_states`` are kept.
    truncation_bound : float
        2 sum(dropped Hankel singular values) / largest: relative bound on the error of the
        balanced map (H-infinity norm).
    """

    def __init__(self, rom, keep="state"):
        a, b, c, d = rom.discrete()
        output = np.vstack([c, np.eye(a.shape[0])]) if keep == "state" else c
        T, T_inv, hsv = balancing_transform(a, b, output)
        self.transform, self.projection, self.hankel_singular_values = T, T_inv, hsv
        self.n_states = T.shape[1]
        self.truncation_bound = float(2.0 * hsv[self.n_states:].sum() / hsv[0])
        self.ds = rom.ds
        self._continuous = bilinear_to_continuous(T_inv @ a @ T, T_inv @ b, c @ T, d, rom.ds)

    def continuous(self):
        """(A, B, C, D) in aerodynamic time s."""
        return self._continuous

    def structural_time(self, v_star, mu):
        """(A_a, B_a, C_a, D_a) in tau: A and B scaled by v* sqrt(mu), as `AeroROM`."""
        a, b, c, d = self._continuous
        factor = v_star * np.sqrt(mu)
        return factor * a, factor * b, c, d


@dataclass(frozen=True, eq=False)
class ControlModel:
    """The model the Riccati equations are solved on, and how its state maps to the paper's.

    Attributes
    ----------
    model : AeroelasticModel
        Same section, ROM in a balanced realization (or the model itself without a ROM).
    transform : (n_full, n) array
        x_ae (paper coordinates, `AeroelasticModel` of the identified ROM) ~= transform @ x.
    projection : (n, n_full) array
        x = projection @ x_ae.
    truncation_bound : float
        Relative bound of what the truncated realization loses (`BalancedROM`); 0 when exact.
    n_dropped : int
        Aerodynamic states dropped.
    """

    model: object
    transform: np.ndarray
    projection: np.ndarray
    truncation_bound: float = 0.0
    n_dropped: int = 0


@functools.lru_cache(maxsize=64)
def control_model(model, keep="state"):
    """The `ControlModel` of a model: its ROM balanced on [forces; x_a] (``keep="state"``) or
    on the forces only (``keep="forces"``).

    Models without an identified ROM (``model.rom``, e.g. small analytic test models) are used
    unchanged (identity transform).
    """
    import scipy.linalg

    rom = getattr(model, "rom", None)
    if rom is None or not hasattr(rom, "discrete"):
        eye = np.eye(model.n_states)
        return ControlModel(model, eye, eye)
    balanced = BalancedROM(rom, keep)
    n_s = model.n_states - rom.n_states
    transform = scipy.linalg.block_diag(np.eye(n_s), balanced.transform)
    projection = scipy.linalg.block_diag(np.eye(n_s), balanced.projection)
    return ControlModel(AeroelasticModel(model.params, balanced), transform, projection,
                        balanced.truncation_bound, rom.n_states - balanced.n_states)


def _realization_for(state_weight):
    return "forces" if state_weight == "balanced" else "state"


def state_weight_matrix(design_model, state_weight=DEFAULT_STATE_WEIGHT_CONVENTION, q=DEFAULT_STATE_WEIGHT):
    """Q (n, n) on the state of ``design_model`` (a `ControlModel`) for a convention.

    ``paper``: q T' T (the congruence of q E on the paper's coordinates); ``structural``:
    q on the six structural states; ``balanced``: q E on the balanced state.
    """
    q = _positive(q, "state weight q")
    n = design_model.model.n_states
    if state_weight == "paper":
        T = design_model.transform
        Q = q * T.T @ T
        return 0.5 * (Q + Q.T)
    if state_weight == "structural":
        return q * np.diag(np.r_[np.ones(6), np.zeros(n - 6)])
    if state_weight == "balanced":
        return q * np.eye(n)
    raise InputError(f"state weight must be one of {', '.join(STATE_WEIGHTS)}, got {state_weight!r}")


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
    eigenvalues = np.linalg.eigvalsh(matrix)
    if eigenvalues[0] < -1e-10 * max(eigenvalues[-1], 0.0):  # rounding of a PSD congruence
        raise InputError(f"{name} must be positive semi-definite")
    return matrix


def _positive(value, name):
    value = float(value)
    if not np.isfinite(value) or value <= 0:
        raise InputError(f"{name} must be a positive number, got {value}")
    return value


def _weight_matrix(value, size, name):
    """Scalar q (-> q I) or a PSD (size, size) matrix."""
    if np.ndim(value) == 0:
        return _positive(value, name) * np.eye(size)
    return _intensity_matrix(value, size, name)


def lqr_gain(A, B, state_weight=DEFAULT_STATE_WEIGHT, control_weight=DEFAULT_CONTROL_WEIGHT):
    """Continuous LQR gain (paper Eq. 18-20).

    Parameters
    ----------
    A : (n, n) array
        State matrix (per unit tau).
    B : (n,) or (n, 1) array
        Input matrix of beta_c (rad).
    state_weight : float or (n, n) array
        q in Q = q E, or Q itself (symmetric, positive semi-definite).
    control_weight : float
        r in R = r.

    Returns
    -------
    K : (1, n) array
        Feedback gain, beta_c = -K x.
    P : (n, n) array
        Solution of A' P + P A - P B R^-1 B' P + Q = 0.
    """
    import control

    A = np.atleast_2d(np.asarray(A, dtype=float))
    B = np.asarray(B, dtype=float).reshape(A.shape[0], -1)
    Q = _weight_matrix(state_weight, A.shape[0], "state weight q")
    r = _positive(control_weight, "control weight r")
    K, P, _ = control.lqr(A, B, Q, r * np.eye(B.shape[1]))
    return np.asarray(K), np.asarray(P)


def kalman_filter_gain(A, C, process_noise_intensity, measurement_noise_intensity):
    """Continuous Kalman-Bucy gain L = P C' V^-1 (the filter of Eq. 21).

    Parameters
    ----------
    A : (n, n) array
        State matrix (per unit tau).
    C : (m, n) array
        Measurement matrix.
    process_noise_intensity : float, (n,) or (n, n) array
        W, intensity of the process noise on the states (per unit tau).
    measurement_noise_intensity : float, (m,) or (m, m) array
        V, intensity of z (per unit tau).

    Returns
    -------
    L : (n, m) array
    P : (n, n) array
        Steady error covariance, A P + P A' - P C' V^-1 C P + W = 0.
    """
    import control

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
    import scipy.linalg

    P = scipy.linalg.solve_discrete_are(Ad.T, C.T, Wd, Vd)
    P = 0.5 * (P + P.T)
    filter_gain = np.linalg.solve(C @ P @ C.T + Vd, C @ P).T
    return filter_gain, Ad @ filter_gain, P


# Composite Gauss-Legendre rule for the sampled cost: sub-intervals x nodes per sub-interval.
COST_QUADRATURE = (16, 8)


def zoh_cost_and_noise(A, B, Q, R, W, dt, quadrature=COST_QUADRATURE):
    """Sampled-data equivalents for a zero-order-hold input over one step dt.

    With z = [x; u] and u held over the step (z' = A_aug z), Ad, Bd = expm(A_aug dt); the
    discrete cost sum(x_k' Qd x_k + 2 x_k' Nd u_k + u_k' Rd u_k) equal to the continuous cost
    integral is integral_0^dt expm(A_aug t)' blockdiag(Q, R) expm(A_aug t) dt, evaluated by a
    composite Gauss-Legendre rule: a sum of congruences, so positive semi-definite by
    construction. (Van Loan's single exponential loses that for the paper's Q, whose
    eigenvalues spread over 20 decades: it returned a Qd with eigenvalues of both signs.) The
    covariance Wd of the integrated process noise is Van Loan's (`process_noise_covariance`).

    Parameters
    ----------
    A : (n, n), B : (n, p), Q : (n, n), R : (p, p), W : (n, n) arrays
    dt : float
        Sample step in the time unit of A.
    quadrature : (int, int)
        Sub-intervals and Gauss nodes per sub-interval (the fastest aerodynamic modes decay
        within a fraction of a sample).

    Returns
    -------
    Ad, Bd, Qd, Rd, Nd, Wd : arrays
    """
    import scipy.linalg

    n, p = B.shape
    A_aug = np.zeros((n + p, n + p))
    A_aug[:n, :n], A_aug[:n, n:] = A, B
    Q_aug = scipy.linalg.block_diag(Q, R)
    intervals, order = quadrature
    nodes, weights = np.polynomial.legendre.leggauss(order)
    width = dt / intervals
    # expm(A t) at the nodes of the first sub-interval, then shifted by whole sub-intervals.
    at_nodes = [scipy.linalg.expm(A_aug * (0.5 * width * (node + 1.0))) for node in nodes]
    shift, step = np.eye(n + p), scipy.linalg.expm(A_aug * width)
    Q_disc = np.zeros_like(Q_aug)
    for _ in range(intervals):
        for E_node, weight in zip(at_nodes, weights):
            E = shift @ E_node
            Q_disc += (0.5 * width * weight) * E.T @ Q_aug @ E
        shift = step @ shift
    Q_disc = 0.5 * (Q_disc + Q_disc.T)
    Phi = scipy.linalg.expm(A_aug * dt)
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
    state_weight : (n, n) array
        Q.
    control_weight : float
        R.
    process_noise_intensity : (n, n) array
        W per unit tau.
    measurement_noise_intensity : (m, m) array
        V per unit tau.
    outputs : tuple of str or None
        Names of the measured outputs, when designed for a model.
    rate_weight : float or None
        None: beta_c is the regulator's input (the paper's LQG). A number rho: the rate-aware
        LQG (`rate_aware_design`): beta_c is a state integrated from its rate u = d beta_c/dtau,
        J = integral(x' Q x + r beta_c^2 + rho u^2), and ``lqr_gain`` (1, n + 1) acts on
        [x_hat; beta_c].
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    lqr_gain: np.ndarray
    kalman_gain: np.ndarray
    state_weight: np.ndarray
    control_weight: float
    process_noise_intensity: np.ndarray
    measurement_noise_intensity: np.ndarray
    outputs: object = None
    rate_weight: object = None

    def compensator_matrices(self):
        """(A_c, B_c, C_c): x_c' = A_c x_c + B_c Y, beta_c = C_c x_c.

        Paper (Eq. 21-22): x_c = x_hat, beta_c = -K x_hat. Rate-aware: x_c = [x_hat; beta_c],
        x_hat' = (A - L C) x_hat + B beta_c + L Y, beta_c' = -K [x_hat; beta_c], and the output
        is the integrated command beta_c itself.
        """
        K, L = self.lqr_gain, self.kalman_gain
        if self.rate_weight is None:
            return self.A - self.B @ K - L @ self.C, L, -K
        n = self.A.shape[0]
        A_c = np.block([[self.A - L @ self.C, self.B], [-K]])
        B_c = np.vstack([L, np.zeros((1, L.shape[1]))])
        C_c = np.zeros((1, n + 1))
        C_c[0, n] = 1.0
        return A_c, B_c, C_c

    def compensator(self):
        """The compensator Eq. 21-22 as a ``control.StateSpace`` (input Y, output beta_c)."""
        import control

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
               process_noise_intensity=1e-2, measurement_noise_intensity=1.0):
    """LQR (Q, R = r) plus Kalman filter for the plant (A, B, C).

    Parameters
    ----------
    A : (n, n) array
    B : (n,) or (n, 1) array
    C : (m, n) array
    state_weight : float or (n, n) array
        q (Q = q E) or Q.
    control_weight : float
        r (paper: 1).
    process_noise_intensity, measurement_noise_intensity : float or array
        W and V per unit tau (see `kalman_filter_gain`).

    Returns
    -------
    LQGDesign
    """
    A = np.atleast_2d(np.asarray(A, dtype=float))
    B = np.asarray(B, dtype=float).reshape(A.shape[0], 1)
    C = np.atleast_2d(np.asarray(C, dtype=float))
    n, m = A.shape[0], C.shape[0]
    Q = _weight_matrix(state_weight, n, "state weight q")
    W = _intensity_matrix(process_noise_intensity, n, "process noise intensity")
    V = _intensity_matrix(measurement_noise_intensity, m, "measurement noise intensity")
    K, _ = lqr_gain(A, B, Q, control_weight)
    L, _ = kalman_filter_gain(A, C, W, V)
    return LQGDesign(A, B, C, K, L, Q, float(control_weight), W, V)


def command_integrator_plant(A, B):
    """The plant with its flap command as an integrator state: [x; beta_c]' = A_u [x; beta_c] + B_u u.

    Parameters
    ----------
    A : (n, n), B : (n, 1) arrays
        Plant in tau time, input beta_c.

    Returns
    -------
    A_u : (n + 1, n + 1) array
        [[A, B], [0, 0]].
    B_u : (n + 1, 1) array
        [0; 1]: the input is the command rate u = d beta_c / dtau [rad per unit tau].
    """
    n = A.shape[0]
    A_u = np.zeros((n + 1, n + 1))
    A_u[:n, :n], A_u[:n, n:] = A, B
    B_u = np.zeros((n + 1, 1))
    B_u[n, 0] = 1.0
    return A_u, B_u


def rate_aware_design(design, rate_weight):
    """The rate-aware LQG of a paper LQG design: the same plant, Q, r and Kalman filter, the
    regulator on `command_integrator_plant` with J = integral(x' Q x + r beta_c^2 + rho u^2).

    Parameters
    ----------
    design : LQGDesign
        A design with ``rate_weight`` None.
    rate_weight : float
        rho > 0, weight of the command rate u = d beta_c / dtau [per (rad per unit tau)^2].

    Returns
    -------
    LQGDesign
        ``rate_weight`` = rho, ``lqr_gain`` (1, n + 1) on [x_hat; beta_c].
    """
    import scipy.linalg

    rho = _positive(rate_weight, "rate weight")
    A_u, B_u = command_integrator_plant(design.A, design.B)
    Q_u = scipy.linalg.block_diag(design.state_weight, [[design.control_weight]])
    K, _ = lqr_gain(A_u, B_u, Q_u, rho)
    return dataclasses.replace(design, lqr_gain=K, rate_weight=rho)


def _noise_model(noise):
    if noise is None:
        return DEFAULT_DESIGN_NOISE
    if isinstance(noise, NoiseModel):
        return noise
    if isinstance(noise, dict):
        try:
            return NoiseModel(**noise)
        except TypeError as exc:
            raise InputError(f"noise: {exc}") from None
    raise InputError(f"noise must be a NoiseModel or a mapping, got {noise!r}")


def design_for_model(model, v_star, dt, q=DEFAULT_STATE_WEIGHT, r=DEFAULT_CONTROL_WEIGHT,
                     outputs=MEASURED_OUTPUTS, state_weight=DEFAULT_STATE_WEIGHT_CONVENTION, noise=None):
    """LQG design for the coupled model at v*, on its `control_model`.

    Parameters
    ----------
    model : AeroelasticModel
    v_star : float
    dt : float
        Sample step of the sensors [tau]: the per-sample sensor covariance V_d is the
        continuous intensity V_d dt.
    q, r : float
        Q = q E (on the coordinates of ``state_weight``), R = r.
    outputs : sequence of str
        Measured outputs (of ``flutter_sim.plant.MEASURED_OUTPUTS``; default h/b, alpha, beta).
    state_weight : {"paper", "structural", "balanced"}
    noise : flutter_sim.plant.NoiseModel or mapping, optional
        Disturbance and sensor noise the filter assumes (default `DEFAULT_DESIGN_NOISE`).

    Returns
    -------
    LQGDesign
        Its state is [x_s; balanced x_a]; structural states first, like the model's.
    """
    if state_weight not in STATE_WEIGHTS:
        raise InputError(f"state weight must be one of {', '.join(STATE_WEIGHTS)}, got {state_weight!r}")
    noise = _noise_model(noise)
    outputs = tuple(outputs)
    design_model = control_model(model, _realization_for(state_weight))
    reduced = design_model.model
    A, B = reduced.state_matrices(v_star)
    W = noise.process_intensity(reduced, v_star)
    V = noise.measurement_covariance(reduced, outputs) * _positive(dt, "sample step dtau")
    design = design_lqg(A, B, reduced.measurement_matrix(outputs),
                        state_weight_matrix(design_model, state_weight, q), r, W, V)
    return dataclasses.replace(design, outputs=outputs)


class DiscreteCompensator:
    """Sampled-data LQG compensator that runs at the plant's sample rate.

    At sample k it takes y_k, updates the estimate x_hat(k|k) (filter form), answers
    u_k = -K_d x_hat(k|k) and predicts x_hat(k+1|k) = A_d x_hat(k|k) + B_d u_k. As one
    state-space recursion on xp = x_hat(k|k-1)::

        u_k = C_k xp + D_k y_k,     xp <- A_k xp + B_k y_k.

    Rate-aware (``design.rate_weight`` rho): the regulator's state is z_k = [x_k; b_{k-1}]
    (b the command the plant holds) and its input the rate u_k, b_k = b_{k-1} + dt u_k, so
    z_{k+1} = [[A_d, B_d], [0, 1]] z_k + [B_d dt; dt] u_k. The cost per step is the sampled
    cost of the held command, [x_k; b_k]' [[Q_d, N_d], [N_d', R_d]] [x_k; b_k], plus
    rho dt u_k^2 (the rate cost of a ramp from b_{k-1} to b_k); with rho = 0 it is the paper
    LQG's cost, whose gains it then reproduces. The recursion's state is [xp; b_{k-1}] and it
    answers y_k with b_k.

    Parameters
    ----------
    design : LQGDesign
        The continuous design whose plant, weights and noise intensities are sampled.
    dt : float
        Sample step in tau (dtau = omega_alpha * dt_s).

    Attributes
    ----------
    matrices : tuple
        (A_k, B_k, C_k (1, r), D_k (1, m)) of the recursion (r = n, or n + 1 rate-aware).
    lqr_gain : (1, n) or (1, n + 1) array
        K_d.
    Ad, Bd, C, Wd, Vd : arrays
        The sampled design plant and its noise covariances per sample.
    """

    def __init__(self, design, dt):
        self.design = design
        self.dt = _positive(dt, "sample step dtau")
        A, B, C = design.A, design.B, design.C
        R = np.array([[design.control_weight]])
        Ad, Bd, Qd, Rd, Nd, Wd = zoh_cost_and_noise(A, B, design.state_weight, R,
                                                    design.process_noise_intensity, self.dt)
        self.Vd = design.measurement_noise_intensity / self.dt
        self._held_cost = np.block([[Qd, Nd], [Nd.T, Rd]])
        self.Ad, self.Bd, self.C, self.Wd = Ad, Bd, C, Wd
        self.filter_gain, self.predictor_gain, _ = discrete_kalman_gains(Ad, C, Wd, self.Vd)
        self.lqr_gain, self.matrices = self.regulator(design.rate_weight)

    def regulator(self, rate_weight=None):
        """Gain and recursion of this sampled plant and filter with a rate weight.

        Parameters
        ----------
        rate_weight : float or None
            None: the paper's LQG; rho >= 0: the rate-aware LQG (class docstring).

        Returns
        -------
        gain : (1, n) or (1, n + 1) array
        matrices : (A_k, B_k, C_k, D_k)
        """
        import control
        import scipy.linalg

        Ad, Bd, C, M = self.Ad, self.Bd, self.C, self.filter_gain
        n = Ad.shape[0]
        correction = np.eye(n) - M @ C
        if rate_weight is None:
            Qd, Nd, Rd = self._held_cost[:n, :n], self._held_cost[:n, n:], self._held_cost[n:, n:]
            gain = np.asarray(control.dlqr(Ad, Bd, Qd, Rd, Nd)[0])
            regulated = Ad - Bd @ gain
            return gain, (regulated @ correction, regulated @ M, -gain @ correction, -gain @ M)
        rho = float(rate_weight)
        if not (np.isfinite(rho) and rho >= 0):
            raise InputError(f"rate weight must be a non-negative number, got {rate_weight}")
        F = np.block([[Ad, Bd], [np.zeros((1, n)), np.ones((1, 1))]])
        H = np.vstack([Bd * self.dt, [[self.dt]]])
        T = np.zeros((n + 1, 1))
        T[n, 0] = self.dt                                   # [x_k; b_k] = z_k + T u_k
        Q_z, N_z = self._held_cost, self._held_cost @ T
        R_z = T.T @ self._held_cost @ T + rho * self.dt
        gain = np.asarray(control.dlqr(F, H, Q_z, R_z, N_z)[0])
        K_x, K_b = gain[:, :n], gain[:, n:]
        C_k = np.hstack([-self.dt * K_x @ correction, 1.0 - self.dt * K_b])
        D_k = -self.dt * K_x @ M
        hold = np.vstack([Bd, [[1.0]]])                     # xp_{k+1} gets B_d b_k; the state keeps b_k
        A_k = scipy.linalg.block_diag(Ad @ correction, [[0.0]]) + hold @ C_k
        B_k = np.vstack([Ad @ M, np.zeros((1, M.shape[1]))]) + hold @ D_k
        return gain, (A_k, B_k, C_k, D_k)

    def command_rate_std(self, matrices=None, Wd=None, Vd=None):
        """Predicted steady std of the command rate (b_k - b_{k-1}) / dt [rad per unit tau] on
        the design plant (`sampled_command_rate_std`).

        Parameters
        ----------
        matrices : tuple, optional
            A recursion (`regulator`); default this compensator's.
        Wd, Vd : arrays, optional
            Process and sensor noise covariances per sample driving the loop; default the
            design's (what the filter assumes).
        """
        return sampled_command_rate_std(self.Ad, self.Bd, self.C, self.Wd if Wd is None else Wd,
                                        self.Vd if Vd is None else Vd,
                                        self.matrices if matrices is None else matrices, self.dt)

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
        A_k, B_k, C_k, D_k = self.matrices
        return np.block([[Ad + Bd @ D_k @ C, Bd @ C_k], [B_k @ C, A_k]])


def sampled_command_rate_std(Ad, Bd, C, Wd, Vd, matrices, dt):
    """Steady std of the command rate of a sampled plant run by a compensator recursion.

    The loop x_{k+1} = A_d x_k + B_d b_k + w_k, y_k = C x_k + z_k, b_k = C_k s_k + D_k y_k,
    s_{k+1} = A_k s_k + B_k y_k, with white w_k ~ (0, W_d) and z_k ~ (0, V_d), is extended by
    b_{k-1}; the covariance Sigma of X = [x; s; b_{k-1}] solves the discrete Lyapunov equation
    Sigma = F Sigma F' + G blockdiag(W_d, V_d) G', and the rate (b_k - b_{k-1}) / dt =
    (h X + D_k z_k) / dt with h = [D_k C, C_k, -1] has variance (h Sigma h' + D_k V_d D_k') / dt^2.

    Parameters
    ----------
    Ad : (n, n), Bd : (n, 1), C : (m, n), Wd : (n, n), Vd : (m, m) arrays
        The sampled plant (any realization; the loop must be stable) and its noise per sample.
    matrices : (A_k, B_k, C_k, D_k)
        The compensator recursion (shapes (r, r), (r, m), (1, r), (1, m)).
    dt : float
        Sample step [tau].

    Returns
    -------
    float
        [rad per unit tau] (times omega_alpha: rad/s).
    """
    import scipy.linalg

    A_k, B_k, C_k, D_k = matrices
    Bd = np.asarray(Bd, dtype=float).reshape(-1, 1)
    n, r, m = Ad.shape[0], A_k.shape[0], C.shape[0]
    F = np.zeros((n + r + 1, n + r + 1))
    F[:n, :n], F[:n, n:n + r] = Ad + Bd @ D_k @ C, Bd @ C_k
    F[n:n + r, :n], F[n:n + r, n:n + r] = B_k @ C, A_k
    F[n + r, :n], F[n + r, n:n + r] = D_k @ C, C_k
    G = np.zeros((n + r + 1, n + m))
    G[:n, :n], G[:n, n:] = np.eye(n), Bd @ D_k
    G[n:n + r, n:], G[n + r, n:] = B_k, D_k
    radius = np.max(np.abs(np.linalg.eigvals(F)))
    if not radius < 1.0:
        raise ValueError(f"sampled loop not stable (spectral radius {radius:.6g})")
    Sigma = scipy.linalg.solve_discrete_lyapunov(F, G @ scipy.linalg.block_diag(Wd, Vd) @ G.T)
    h = np.hstack([D_k @ C, C_k, -np.ones((1, 1))])
    variance = (h @ Sigma @ h.T + D_k @ Vd @ D_k.T).item()
    return float(np.sqrt(max(variance, 0.0))) / dt


# The rate-aware LQG's rule (`rate_weight_for_limit`): the predicted steady RMS command rate at
# most the actuator's rate limit over RATE_LIMIT_SIGMAS (a 3-sigma rule: a Gaussian rate exceeds
# it in 0.27 % of the samples); the rate weight found to this relative tolerance, the bracket
# searched by factors of 10 from RATE_WEIGHT_START and given up beyond RATE_WEIGHT_MAX.
RATE_LIMIT_SIGMAS = 3.0
RATE_WEIGHT_RTOL = 0.02
RATE_WEIGHT_START = 1.0
RATE_WEIGHT_MIN, RATE_WEIGHT_MAX = 1e-8, 1e8


def rate_weight_for_limit(sampled, rate_limit, Wd, Vd, sigmas=RATE_LIMIT_SIGMAS, rtol=RATE_WEIGHT_RTOL,
                          omega_alpha=1.0):
    """The smallest rate weight whose predicted RMS command rate is at most rate_limit / sigmas.

    The prediction is `sampled_command_rate_std` of the sampled design plant and filter of
    ``sampled`` with the rate-aware regulator of each weight, driven by W_d and V_d. The rate
    falls as the weight grows (every case measured); the weight is bracketed by factors of 10
    and then bisected geometrically.

    Parameters
    ----------
    sampled : DiscreteCompensator
        Of the paper LQG design (its plant, weights and filter; ``regulator`` gives each weight's).
    rate_limit : float
        The actuator's |d beta_c / dtau| limit [rad per unit tau].
    Wd : (n, n) array
        Process noise covariance per sample the prediction is driven by.
    Vd : (m, m) array
        Sensor noise covariance per sample.
    sigmas : float
        Limit over predicted RMS rate.
    rtol : float
        Relative width of the final bracket.
    omega_alpha : float
        [rad/s]: the error message gives rates in deg/s.

    Returns
    -------
    float or None
        rho; None when the paper LQG's own predicted rate already meets the rule.

    Raises
    ------
    InputError
        If no weight up to RATE_WEIGHT_MAX meets it (the unstable plant needs a faster command).
    """
    target = _positive(rate_limit, "rate limit") / sigmas

    def meets(rho):
        return sampled.command_rate_std(sampled.regulator(rho)[1], Wd, Vd) <= target

    if meets(None):
        return None
    low, high = RATE_WEIGHT_START, RATE_WEIGHT_START
    if meets(high):
        while low > RATE_WEIGHT_MIN and meets(low):
            high, low = low, low / 10.0
        if low <= RATE_WEIGHT_MIN:
            return high
    else:
        while not meets(high):
            if high >= RATE_WEIGHT_MAX:
                rate = sampled.command_rate_std(sampled.regulator(high)[1], Wd, Vd)
                to_deg_s = np.degrees(omega_alpha)
                raise InputError(
                    f"lqg: no rate weight up to {RATE_WEIGHT_MAX:g} brings the predicted RMS command rate "
                    f"(still {rate * to_deg_s:.4g} deg/s) to the rate limit / {sigmas:g} "
                    f"({target * to_deg_s:.4g} deg/s); raise the actuator's rate limit, or set rate_weight "
                    f"or rate_limit_deg_s: 0")
            low, high = high, high * 10.0
    while high > (1.0 + rtol) * low:
        middle = np.sqrt(low * high)
        if meets(middle):
            high = middle
        else:
            low = middle
    return float(high)


def design(model, v_star, dt, outputs=MEASURED_OUTPUTS, q=DEFAULT_STATE_WEIGHT, r=DEFAULT_CONTROL_WEIGHT,
           state_weight=DEFAULT_STATE_WEIGHT_CONVENTION, noise=None, rate_limit_deg_s=0.0, rate_weight=None,
           rate_noise=None):
    """The LQG compensator (paper Eq. 18-22) of ``model`` at v*, continuous and sampled at dt;
    rate-aware (`rate_aware_design`) for an actuator with a rate limit.

    Parameters
    ----------
    model : AeroelasticModel
    v_star : float
        Design speed.
    dt : float
        Sample step [tau].
    outputs : sequence of str
    q, r : float
        Q = q E, R = r (paper: 10, 1).
    state_weight : {"paper", "structural", "balanced"}
        Coordinates Q = q E is defined on (module docstring).
    noise : flutter_sim.plant.NoiseModel or mapping, optional
        What the Kalman filter assumes (default `DEFAULT_DESIGN_NOISE`).
    rate_limit_deg_s : float
        The actuator's |d beta_c / dt| limit [deg/s]; 0: none (the paper's LQG). With a limit
        the rate weight is `rate_weight_for_limit`'s (the paper's LQG when it already meets it).
    rate_weight : float, optional
        rho > 0 of the rate-aware LQG, fixed by hand (then ``rate_limit_deg_s`` is not used).
    rate_noise : flutter_sim.plant.NoiseModel or mapping, optional
        The disturbances the predicted command rate of the rule is driven by (default ``noise``;
        the controllers of `builtin` give the plant's own sensors and loads).

    Returns
    -------
    compensator.LinearCompensator
        ``info``: ``state_weight``, ``q``, ``r``, ``truncation_bound``, ``n_dropped``,
        ``rate_weight`` (None: the paper's LQG); with a rate limit also ``rate_limit_deg_s``
        and ``predicted_rate_rms_deg_s``.
    """
    continuous = design_for_model(model, v_star, dt, q, r, outputs, state_weight, noise)
    reduced = control_model(model, _realization_for(state_weight))
    limit = float(rate_limit_deg_s)
    if not (np.isfinite(limit) and limit >= 0):
        raise InputError(f"rate_limit_deg_s must be a non-negative number (0: none), got {rate_limit_deg_s!r}")
    info = {"state_weight": state_weight, "q": float(q), "r": float(r),
            "truncation_bound": reduced.truncation_bound, "n_dropped": reduced.n_dropped}
    # The sampled form is evaluated lazily (speed scans use the continuous one), unless the
    # rule needed it already.
    discrete = lambda: DiscreteCompensator(continuous, dt).matrices  # noqa: E731
    if rate_weight is None and limit > 0:
        sampled = DiscreteCompensator(continuous, dt)
        rate_model = _noise_model(noise if rate_noise is None else rate_noise)
        Wd = process_noise_covariance(continuous.A, rate_model.process_intensity(reduced.model, v_star), dt)
        Vd = rate_model.measurement_covariance(reduced.model, continuous.outputs)
        omega_alpha = float(model.params.omega_alpha)
        rate_weight = rate_weight_for_limit(sampled, np.radians(limit) / omega_alpha, Wd, Vd,
                                            omega_alpha=omega_alpha)
        discrete = sampled.regulator(rate_weight)[1]
        predicted = sampled.command_rate_std(discrete, Wd, Vd)
        info.update(rate_limit_deg_s=limit, predicted_rate_rms_deg_s=float(np.degrees(predicted) * omega_alpha))
    if rate_weight is not None:
        continuous = rate_aware_design(continuous, rate_weight)
    info["rate_weight"] = continuous.rate_weight
    A_c, B_c, C_c = continuous.compensator_matrices()
    return LinearCompensator(
        name="lqg", outputs=continuous.outputs, design_speed=float(v_star), dt=float(dt),
        continuous=(A_c, B_c, C_c, np.zeros((1, B_c.shape[1]))), discrete=discrete, info=info,
        detail=continuous)
