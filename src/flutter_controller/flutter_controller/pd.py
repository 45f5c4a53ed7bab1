"""Classical pitch-rate / flap-rate feedback (PD on the rates), tuned by a stated rule.

beta_c = k_alpha d alpha/dtau + k_beta d beta/dtau, each rate from a filtered derivative
s w_c / (s + w_c) of the measured angle (tau time, w_c = 10: 14 times the flutter frequency,
well below the 1 kHz sample rate's Nyquist 31 / tau). A trailing-edge-down flap pitches the
section nose down, so k_alpha > 0 opposes the pitch rate; k_beta damps the flap.

Tuning rule (root locus, no time simulation): the gains minimise the decay rate
ln(spectral radius) / dt of the sampled closed loop (the full model sampled with a zero-order
hold at the design's step and the Tustin compensator: the loop that actually runs) at the
design speed, i.e. the slowest mode at v*_d decays as fast as possible. (Also requiring
stability at 0.4 and 0.7 v*_d leaves no stabilizing gains for the plain flap of karpel1981 at
Mach 0.5, measured.) The pitch-rate gain is bounded by 40 rad per rad/tau (with
omega_alpha = 100 rad/s: at most 2 deg of command per 5 deg/s of pitch rate, the paper's
perturbation) and the flap-rate gain by 8. Search: a grid over ``GAIN_GRIDS``, then bounded
Nelder-Mead from the best grid point.
"""
import numpy as np

from flutter_sim.errors import InputError
from flutter_sim.plant import MEASURED_OUTPUTS, zoh_discretize

from .compensator import LinearCompensator

DEFAULT_CUTOFF = 10.0
TUNING_SPEED_FRACTIONS = (1.0,)
# Search grid and bound of each rate gain [rad per rad/tau], by measured angle.
GAIN_GRIDS = {"plunge": np.linspace(-40.0, 40.0, 17), "pitch": np.linspace(-40.0, 40.0, 17),
              "flap": np.linspace(-8.0, 8.0, 17)}
PD_OUTPUTS = ("pitch", "flap")


def rate_feedback(gains, cutoff):
    """(A, B, C, D) of beta_c = sum_i gains_i * filtered d y_i / dtau."""
    gains = np.asarray(gains, dtype=float)
    m = gains.size
    return (-cutoff * np.eye(m), cutoff * np.eye(m), -cutoff * gains[None, :], cutoff * gains[None, :])


def tune(model, v_star, dt, outputs=PD_OUTPUTS, cutoff=DEFAULT_CUTOFF):
    """Gains (k per output) by the module's rule; returns (gains, worst decay rate [1/tau])."""
    import scipy.optimize

    C = model.measurement_matrix(outputs)
    sampled = [zoh_discretize(*_plant(model, fraction * v_star), dt) for fraction in TUNING_SPEED_FRACTIONS]

    def objective(gains):
        compensator = LinearCompensator.from_continuous("pd", outputs, v_star, dt, *rate_feedback(gains, cutoff))
        radius = max(np.max(np.abs(np.linalg.eigvals(compensator.discrete_closed_loop_matrix(A_d, B_d, C))))
                     for A_d, B_d in sampled)
        return float(np.log(radius) / dt)

    grids = np.meshgrid(*[GAIN_GRIDS[o] for o in outputs], indexing="ij")
    candidates = np.column_stack([g.ravel() for g in grids])
    values = [objective(g) for g in candidates]
    start = candidates[int(np.argmin(values))]
    bounds = [(GAIN_GRIDS[o][0], GAIN_GRIDS[o][-1]) for o in outputs]
    result = scipy.optimize.minimize(objective, start, method="Nelder-Mead", bounds=bounds,
                                     options={"xatol": 1e-4, "fatol": 1e-7, "maxiter": 400})
    best = result.x if result.fun < min(values) else start
    return np.asarray(best, dtype=float), float(min(result.fun, min(values)))


def _plant(model, v_star):
    A, B = model.state_matrices(v_star)
    return np.asarray(A, dtype=float), np.asarray(B, dtype=float).reshape(-1, 1)


def design(model, v_star, dt, outputs=PD_OUTPUTS, gains=None, cutoff=DEFAULT_CUTOFF):
    """The PD rate feedback at v*, continuous and sampled (Tustin) at dt.

    Parameters
    ----------
    model : AeroelasticModel
    v_star, dt : float
        Design speed and sample step [tau].
    outputs : sequence of str
        Angles whose rates are fed back (default pitch and flap; any of plunge, pitch, flap).
    gains : sequence of float, optional
        k per output [rad per (rad / tau)]; default: tuned by the module's rule.
    cutoff : float
        w_c of the derivative filters [1/tau].

    Returns
    -------
    compensator.LinearCompensator
        ``info``: ``gains``, ``cutoff``, ``tuned``, ``worst_decay_rate`` (of the rule [1/tau], None
        with given gains).
    """
    outputs = tuple(outputs)
    if outputs == tuple(MEASURED_OUTPUTS):
        outputs = PD_OUTPUTS  # the rule feeds back rates of the angles; plunge unused by default
    unknown = [o for o in outputs if o not in MEASURED_OUTPUTS]
    if unknown or not outputs:
        raise InputError(f"pd: outputs must be a non-empty subset of {', '.join(MEASURED_OUTPUTS)}, got {list(outputs)}")
    cutoff = float(cutoff)
    if not (np.isfinite(cutoff) and cutoff > 0):
        raise InputError(f"pd: cutoff must be positive, got {cutoff}")
    worst = None
    if gains is None:
        gains, worst = tune(model, v_star, dt, outputs, cutoff)
    gains = np.atleast_1d(np.asarray(gains, dtype=float))
    if gains.shape != (len(outputs),) or not np.all(np.isfinite(gains)):
        raise InputError(f"pd: gains must be {len(outputs)} finite numbers (one per output), got {gains.tolist()}")
    return LinearCompensator.from_continuous(
        "pd", outputs, v_star, dt, *rate_feedback(gains, cutoff),
        info={"gains": gains.tolist(), "cutoff": cutoff, "tuned": worst is not None, "worst_decay_rate": worst})
