"""H-infinity flutter-suppression compensator (python-control ``hinfsyn``, slycot ``sb10ad``).

The worst-case counterpart of the LQG with the structural weights, on the same plant, noise
model and weights, so the two families differ only in the norm they minimise. Generalized
plant (tau time, the coupled model at the design speed in the force-balanced realization
`lqg.control_model(model, "forces")`)::

    x' = A x + B beta_c + G S_w^1/2 w_d                 (w_d: disturbance loads, scaled)
    z  = [ q^1/2 x_s ; r^1/2 beta_c ]                      (the six structural states, the command)
    y  = C x + V^1/2 w_n                                   (w_n: sensor noise, scaled)

with G the load input of `flutter_sim.plant.disturbance_input`, S_w = S omega_alpha the load
intensity per unit tau and V = V_d dtau the sensor intensity of the design's
`flutter_sim.plant.NoiseModel` (default `lqg.DEFAULT_DESIGN_NOISE`), q = 10, r = 1 (the
paper's numbers). The compensator minimises the H-infinity norm gamma of [w_d; w_n] -> z.
``control.hinfsyn`` finds the optimal gamma_opt (slycot ``sb10ad``'s gamma iteration); slycot
``sb10ad`` (job 4) then returns the central suboptimal compensator at
gamma = ``gamma_relaxation`` * gamma_opt (default 5). Why relax: near the optimum the
compensator is high-gain and, held fixed, destabilises the wing below its design speed.
Measured on karpel1981, Mach 0.5, design at 1.05 v*_f, fixed-design flutter speed increase
(plain / morph4) for a relaxation of 1.1: unstable at the scan bottom / +45 %; 2: -17 % / -80 %;
3: +28 % / -40 %; 5: +29 % / +27 %; 10: +29.5 % / +28 % (stable from the scan bottom for 5 and
10). As gamma grows the central compensator tends to the H2 (LQG) compensator of the same
weights and noise, the ``structural`` LQG (+29.5 % / +28.4 %), so the robust H-infinity
designs here are close to their H2 limit. Its discrete form is
the Tustin map at the sample step.
"""
import numpy as np

from flutter_sim.errors import InputError
from flutter_sim.plant import MEASURED_OUTPUTS, disturbance_input

from . import lqg
from .compensator import LinearCompensator

DEFAULT_GAMMA_RELAXATION = 5.0


def generalized_plant(model, v_star, dt, outputs=MEASURED_OUTPUTS, q=lqg.DEFAULT_STATE_WEIGHT,
                      r=lqg.DEFAULT_CONTROL_WEIGHT, noise=None):
    """The generalized plant P of the module docstring as a ``control.StateSpace``.

    Inputs [w_d (3), w_n (m), beta_c]; outputs [z (7), y (m)].

    Returns
    -------
    P : control.StateSpace
    n_exogenous, n_performance : int
    """
    import control

    noise = lqg._noise_model(noise)
    reduced = lqg.control_model(model, "forces").model
    A, B = reduced.state_matrices(v_star)
    B = np.asarray(B, dtype=float).reshape(-1, 1)
    C = reduced.measurement_matrix(tuple(outputs))
    n, m = A.shape[0], C.shape[0]
    load = disturbance_input(reduced, v_star) * np.sqrt(
        float(reduced.params.omega_alpha) * np.asarray(noise.load_intensity))
    sensor = np.sqrt(noise.measurement_covariance(reduced, tuple(outputs)) * dt)
    if np.min(np.diag(sensor)) <= 0:
        raise InputError("hinf: the design noise needs a positive sensor standard deviation")
    q, r = lqg._positive(q, "hinf q"), lqg._positive(r, "hinf r")
    n_z = 7
    B_all = np.hstack([load, np.zeros((n, m)), B])
    C1 = np.zeros((n_z, n))
    C1[:6, :6] = np.sqrt(q) * np.eye(6)
    C_all = np.vstack([C1, C])
    D = np.zeros((n_z + m, 3 + m + 1))
    D[6, -1] = np.sqrt(r)
    D[n_z:, 3:3 + m] = sensor
    return control.ss(A, B_all, C_all, D), 3 + m, n_z


def design(model, v_star, dt, outputs=MEASURED_OUTPUTS, q=lqg.DEFAULT_STATE_WEIGHT, r=lqg.DEFAULT_CONTROL_WEIGHT,
           noise=None, gamma_relaxation=DEFAULT_GAMMA_RELAXATION):
    """The H-infinity compensator of ``model`` at v*, continuous and sampled at dt.

    Parameters
    ----------
    model : AeroelasticModel
    v_star, dt : float
        Design speed and sample step [tau].
    outputs : sequence of str
    q, r : float
        Weights of the structural states and the command in z.
    noise : flutter_sim.plant.NoiseModel or mapping, optional
        Scales the disturbance and sensor-noise inputs (default `lqg.DEFAULT_DESIGN_NOISE`).
    gamma_relaxation : float
        gamma = gamma_relaxation * gamma_opt (>= 1).

    Returns
    -------
    compensator.LinearCompensator
        ``info``: ``gamma``, ``gamma_opt``, ``q``, ``r``; ``detail``: the generalized plant
        and the closed loop of the synthesis (``P``, ``closed_loop``).
    """
    import control
    from slycot import sb10ad

    relaxation = float(gamma_relaxation)
    if not (np.isfinite(relaxation) and relaxation >= 1.0):
        raise InputError(f"hinf: gamma_relaxation must be >= 1, got {gamma_relaxation}")
    P, n_w, n_z = generalized_plant(model, v_star, dt, outputs, q, r, noise)
    m = len(tuple(outputs))
    n = P.nstates
    try:
        gamma_opt = control.hinfsyn(P, m, 1)[2]
        gamma = relaxation * float(gamma_opt)
        out = sb10ad(n, P.ninputs, P.noutputs, 1, m, gamma, P.A, P.B, P.C, P.D, job=4)
    except Exception as exc:  # slycot reports a failed synthesis as its own exception types
        raise InputError(f"hinf: synthesis failed at v* = {v_star:.4g} ({str(exc).strip().splitlines()[0]})") from None
    A_k, B_k, C_k, D_k = out[1:5]
    closed = control.ss(*out[5:9])
    return LinearCompensator.from_continuous(
        "hinf", tuple(outputs), v_star, dt, A_k, B_k, C_k, D_k,
        info={"gamma": gamma, "gamma_opt": float(gamma_opt), "q": float(q), "r": float(r)},
        detail={"P": P, "closed_loop": closed, "n_exogenous": n_w, "n_performance": n_z})
