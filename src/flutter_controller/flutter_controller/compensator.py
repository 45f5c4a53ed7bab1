"""The controller-neutral result of every design: a linear compensator, continuous and sampled.

A design function (`designs.DESIGNS`: LQG, H-infinity, PD, none) returns a `LinearCompensator`
(Drake style: a design returns a system). Everything downstream consumes only this object:
`closed_loop` couples its continuous form with the full plant at any speed, the margins break
its loop at the actuator input, and `builtin` runs its discrete form (`CompensatorRunner`) in
the offline simulation and in the ROS controller node. Sign convention: the compensator's
output IS the flap command, beta_c = K(s) y (no implied minus sign).

Continuous form, tau time::

    x_c' = A x_c + B y,     beta_c = C x_c + D y

Discrete form, step dt [tau], answering y_k with u_k before advancing::

    u_k = C_d x_k + D_d y_k,     x_{k+1} = A_d x_k + B_d y_k
"""
from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True, eq=False)
class LinearCompensator:
    """A linear flap-command law beta_c = K y.

    Attributes
    ----------
    name : str
        Design family (``lqg``, ``hinf``, ``pd``, ``none``).
    outputs : tuple of str
        Which measurements y it reads, in order (of ``flutter_sim.plant.MEASURED_OUTPUTS``).
    design_speed : float
        v* the design was made for.
    dt : float
        Sample step of the discrete form [tau].
    continuous : (A, B, C, D)
        Arrays (r, r), (r, m), (1, r), (1, m) in tau time.
    discrete : (A_d, B_d, C_d, D_d) or callable
        The recursion run at the plant rate (same shapes as ``continuous``); a design may give
        a zero-argument callable instead, evaluated once when first needed (the sampled-data
        LQG costs more than the continuous design that the speed scans use).
    info : dict
        JSON-ready design details (weights, gamma, gains, ...).
    detail : object or callable
        The design's own result (e.g. `lqg.LQGDesign`), for inspection; a zero-argument
        callable instead is evaluated when first asked (`design_cache` gives one that designs
        again, which a controller never asks for).
    """

    name: str
    outputs: tuple
    design_speed: float
    dt: float
    continuous: tuple
    discrete: tuple
    info: dict = field(default_factory=dict)
    detail: object = None

    def __post_init__(self):
        object.__setattr__(self, "outputs", tuple(self.outputs))
        object.__setattr__(self, "continuous", self._shaped(self.continuous))
        if not callable(object.__getattribute__(self, "discrete")):
            object.__setattr__(self, "discrete", self._shaped(self.discrete))

    def _shaped(self, matrices):
        A, B, C, D = (np.atleast_2d(np.asarray(m, dtype=float)) for m in matrices)
        r, m = (A.shape[0] if A.size else 0), len(self.outputs)
        return (A.reshape(r, r), B.reshape(r, m), C.reshape(1, r), D.reshape(1, m))

    def __getattribute__(self, name):
        value = object.__getattribute__(self, name)
        if name in ("discrete", "detail") and callable(value):
            value = self._shaped(value()) if name == "discrete" else value()
            object.__setattr__(self, name, value)
        return value

    @classmethod
    def from_continuous(cls, name, outputs, design_speed, dt, A, B, C, D, info=None, detail=None):
        """A compensator whose discrete form is the Tustin (bilinear) map of (A, B, C, D)."""
        r, m = np.shape(A)[0] if np.size(A) else 0, len(outputs)
        if r == 0:
            discrete = (np.zeros((0, 0)), np.zeros((0, m)), np.zeros((1, 0)), np.reshape(D, (1, m)))
        else:
            import scipy.signal

            discrete = scipy.signal.cont2discrete((A, B, C, D), dt, method="bilinear")[:4]
        return cls(name, outputs, float(design_speed), float(dt), (A, B, C, D), discrete,
                   info or {}, detail)

    @property
    def n_states(self):
        return self.continuous[0].shape[0]

    def closed_loop_matrix(self, A, B, C):
        """Continuous closed-loop state matrix with a plant x' = A x + B beta_c, y = C x.

        Parameters
        ----------
        A : (n, n), B : (n,) or (n, 1), C : (m, n) arrays
            The plant (any realization with this compensator's outputs), tau time.

        Returns
        -------
        (n + r, n + r) array, state [x; x_c].
        """
        return _loop(np.asarray(A, dtype=float), np.asarray(B, dtype=float).reshape(-1, 1),
                     np.atleast_2d(C), *self.continuous)

    def discrete_closed_loop_matrix(self, A_d, B_d, C):
        """Discrete closed-loop state matrix with a ZOH-sampled plant, state [x_k; x_c,k]."""
        return _loop(np.asarray(A_d, dtype=float), np.asarray(B_d, dtype=float).reshape(-1, 1),
                     np.atleast_2d(C), *self.discrete)

    def state_space(self, discrete=False):
        """``control.StateSpace`` (input y, output beta_c); discrete with ``dt`` if asked."""
        import control

        A, B, C, D = self.discrete if discrete else self.continuous
        return control.ss(A, B, C, D, self.dt) if discrete else control.ss(A, B, C, D)

    def frequency_response(self, omega):
        """K(i omega) (n_omega, 1, m) of the continuous form, omega [1/tau]."""
        A, B, C, D = self.continuous
        eye = np.eye(A.shape[0])
        return np.array([(C @ np.linalg.solve(1j * w * eye - A, B) if A.size else 0.0) + D
                         for w in np.atleast_1d(omega)])

    def runner(self):
        """A fresh `CompensatorRunner` of the discrete form."""
        return CompensatorRunner(self)


def _loop(A, B, C, A_c, B_c, C_c, D_c):
    return np.block([[A + B @ D_c @ C, B @ C_c], [B_c @ C, A_c]])


class CompensatorRunner:
    """The discrete recursion of a `LinearCompensator`, one measurement at a time."""

    def __init__(self, compensator):
        A, B, C, D = compensator.discrete
        self._A, self._B, self._C, self._D = A, B, C.ravel(), D.ravel()
        self._state = np.zeros(A.shape[0])

    def reset(self):
        """Zero the compensator state."""
        self._state[:] = 0.0

    def update(self, y):
        """beta_c [rad] answering y_k (the compensator's outputs, in order); advances the state."""
        u = float(self._C @ self._state + self._D @ y)
        self._state = self._A @ self._state + self._B @ y
        return u


def zero_compensator(outputs, design_speed, dt):
    """beta_c = 0 (the open loop) as a stateless compensator."""
    m = len(outputs)
    empty = (np.zeros((0, 0)), np.zeros((0, m)), np.zeros((1, 0)), np.zeros((1, m)))
    return LinearCompensator("none", outputs, float(design_speed), float(dt), empty, empty)
