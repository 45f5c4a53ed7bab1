"""Full-order plant: the structure coupled step by step to the aerodynamic source itself.

Where `plant.DiscretePlant` integrates the structure coupled to the source's ROM, this plant
couples it to the source (an `aero.stepping.AeroStepper`), so a controller designed on the ROM
is run against aerodynamics it was not designed on. Same interface as `DiscretePlant`
(``reset``, ``measure``, ``step(beta_c)``, ``truth``, ``state``, ``force_matrix``, limits,
noise, perturbation), so controllers, the plant node and the bag writer need no change.

Coupling (structural time tau = omega_alpha t, x_s = [h/b, alpha, beta, d/dtau of them])::

    x_s' = A_s x_s + (v*^2/pi) B_s S L(t) + B_s K e_beta beta_c

integrated by the trapezoidal rule over each sample (second order, A-stable), the loads L at
the sample's end coming from the stepper advanced over ds = U dt / b = v* sqrt(mu) dt_tau
with the section's motion T x_s = [xi, d xi/ds], T = diag(1, 1, 1, 1/V, 1/V, 1/V),
V = v* sqrt(mu), and for 9-entry steppers also d2 xi/ds2 = (x_s')[3:] / V^2 (the structure's
acceleration, so that the apparent-mass loads stay second order; `aero.stepping`). The end
state is implicit: the loads are linearized about a predicted end, L ~ L(e_p) + J (e - e_p)
with J the stepper's load Jacobian, the 9 x 9 system of [x_{k+1}, L_{k+1}] solved, and the
prediction updated until it stops changing (Newton's method on the coupled step; for the
linear vortex stepper J is exact, the first solve is the answer and the second pass confirms
it: a monolithic, strongly coupled update; for the Euler stepper J is a finite-difference
estimate and the passes contract by about 1e-4 each). The iteration stops when the update
changes by less than the stepper's ``coupling_tolerance`` (default 1e-12) of max(1, |z|); the
step is then committed at the end point of the last trial, the loads moved to the solved end
by J, so that a source which must re-run a step to commit it reuses the trial's run. Without
a Jacobian the update is a fixed-point iteration on the loads. The held command jumps at every sample, and with it the flap
acceleration: the start loads of a step are those after the jump (`_start_loads`).

The exposed state is [x_s (6), C_l, C_m, C_beta] (the loads at x_k): the source's own state
(the wake) is not a short vector. ``force_matrix`` picks the loads, so ``state @ force_matrix.T``
is the load history as for the ROM plant, and ``truth()['aero_state']`` holds the loads.

Process noise: the white disturbance loads of `plant.NoiseModel` integrated over one sample
through the structure alone (Van Loan with A_s; the aerodynamic feedback over one sample is
neglected in the noise statistics only), added inside the implicit step so that the loads
see the disturbed motion.
"""
import importlib

import numpy as np

from .aeroelastic import COEFFICIENT_TO_FORCE, N_STRUCTURAL
from .errors import InputError
from .plant import DiscretePlant, PlantConfig, disturbance_input, process_noise_covariance
from .structure import hinge_input, structural_state_space

# Stepping sources by aerodynamic source name (`aero.registry`): "module:Class" with a
# classmethod ``for_source(source, ds)`` building the stepper of a training source.
STEPPERS = {
    "vortex": "flutter_sim.aero.stepping:VortexStepper",
    "euler": "flutter_sim.aero.euler_stepping:EulerStepper",
}
PLANT_KINDS = ("rom", "full")
DEFAULT_PLANT_KIND = "rom"
_MAX_ITERATIONS = 20
_TOLERANCE = 1e-12


def stepper_class(aero):
    """The stepper class registered for source ``aero`` (InputError if none or not loadable)."""
    if aero not in STEPPERS:
        raise InputError(f"no full-order plant for the aerodynamic source {aero!r}; "
                         f"sources with one: {', '.join(STEPPERS)}")
    module_name, _, class_name = STEPPERS[aero].partition(":")
    try:
        return getattr(importlib.import_module(module_name), class_name)
    except (ImportError, AttributeError) as exc:
        raise InputError(f"full-order stepper of {aero!r} ({STEPPERS[aero]}) cannot be loaded: {exc}") from None


def make_stepper(params, flap_kind, mach, aero, ds, source_options=None, **options):
    """The stepper of source ``aero`` (its ROM-training settings, with ``source_options`` as in
    `rom.get_rom`) for a section, at step ds; ``options`` go to the stepper."""
    from .rom import training_source

    source = training_source(params, flap_kind, mach, aero, **(source_options or {}))
    return stepper_class(aero).for_source(source, ds, **options)


def aerodynamic_step(params, v_star, dt_s):
    """ds = U dt / b = v* sqrt(mu) omega_alpha dt [semichords of travel] of one sample."""
    return float(v_star * np.sqrt(params.mu) * params.omega_alpha * dt_s)


class FullOrderPlant(DiscretePlant):
    """The structure coupled to an `AeroStepper` at one speed v*, stepped at ``config.dt_s``.

    Parameters
    ----------
    model : AeroelasticModel
        For the section parameters and the noise model (its ROM is not used).
    v_star : float
        Reduced velocity.
    stepper : AeroStepper
        Built for ds = `aerodynamic_step(params, v_star, config.dt_s)`.
    config : PlantConfig
    """

    def __init__(self, model, v_star, stepper, config=PlantConfig()):
        self._configure(model, v_star, config)
        params = model.params
        expected = aerodynamic_step(params, self.v_star, config.dt_s)
        if abs(stepper.ds - expected) > 1e-9 * expected:
            raise InputError(f"stepper step ds = {stepper.ds:g} does not match the plant's "
                             f"U dt / b = {expected:g}")
        self.stepper = stepper
        self.n_states = N_STRUCTURAL + 3
        a_s, b_s = structural_state_space(params)
        self._a_s = a_s
        self._load_input = (self.v_star ** 2 / np.pi) * b_s @ COEFFICIENT_TO_FORCE   # (6, 3)
        self._command_input = b_s @ hinge_input(params)                             # (6,)
        speed = self.v_star * np.sqrt(params.mu)
        self._to_motion = np.diag([1.0, 1.0, 1.0, 1.0 / speed, 1.0 / speed, 1.0 / speed])
        self.C = np.hstack([np.eye(3), np.zeros((3, self.n_states - 3))])
        self.force_matrix = np.hstack([np.zeros((3, N_STRUCTURAL)), np.eye(3)])
        # Motion the stepper sees: [xi, d xi/ds] = T x_s, and for 9-entry motions d2 xi/ds2 =
        # (x_s')[3:] / V^2.
        self._motion_size = int(getattr(stepper, "motion_size", 6))
        self._accel_scale = 1.0 / speed ** 2
        jacobian = stepper.load_jacobian()
        jacobian = (np.zeros((3, self._motion_size)) if jacobian is None
                    else np.asarray(jacobian, dtype=float).reshape(3, self._motion_size))
        self._jacobian = jacobian
        self._tolerance = float(getattr(stepper, "coupling_tolerance", _TOLERANCE))
        # Unknowns z = [x_{k+1} (6), L_{k+1} (3)] of the linearized coupled step:
        #   x - h/2 (A_s x + F L)                    = known
        #   L - J_x T x - J_a (A_s x + F L)[3:] / V^2 = L_p - J e_p + J_a (b u)[3:] / V^2
        h = self.dt_tau
        system = np.zeros((9, 9))
        system[:6, :6] = np.eye(6) - 0.5 * h * a_s
        system[:6, 6:] = -0.5 * h * self._load_input
        system[6:, :6] = -jacobian[:, :6] @ self._to_motion
        system[6:, 6:] = np.eye(3)
        if self._motion_size == 9:
            j_a = jacobian[:, 6:] * self._accel_scale
            system[6:, :6] -= j_a @ a_s[3:]
            system[6:, 6:] -= j_a @ self._load_input[3:]
        self._system_inverse = np.linalg.inv(system)
        if self._motion_size == 9:
            # Start loads after the command's jump (next to `_advance`).
            self._jump_inverse = np.linalg.inv(np.eye(3) - j_a @ self._load_input[3:])
        noise = config.noise
        if noise.has_process_noise:
            g = disturbance_input(model, self.v_star)[:N_STRUCTURAL]
            intensity = self.omega_alpha * g @ np.diag(noise.load_intensity) @ g.T
            eigval, eigvec = np.linalg.eigh(process_noise_covariance(a_s, intensity, h))
            self._process_noise_factor = eigvec * np.sqrt(np.clip(eigval, 0.0, None))
        else:
            self._process_noise_factor = None
        self.iterations = 0
        self.reset()

    @classmethod
    def for_section(cls, model, v_star, aero, flap_kind, mach, config=PlantConfig(), source_options=None,
                    **stepper_options):
        """The full-order plant of a section with the stepper of source ``aero`` (`make_stepper`)."""
        ds = aerodynamic_step(model.params, v_star, config.dt_s)
        stepper = make_stepper(model.params, flap_kind, mach, aero, ds, source_options, **stepper_options)
        return cls(model, v_star, stepper, config)

    def reset(self, initial_state=None):
        """Back to step 0 with the aerodynamics at rest; ``initial_state`` (n_states,) sets
        x_s (its loads entries are ignored: at rest they are zero)."""
        self.stepper.reset()
        self._end_accel = np.zeros(3)
        super().reset(initial_state)
        self._x[N_STRUCTURAL:] = 0.0

    def _motion(self, x_s, loads, u):
        """The stepper's motion vector of the state x_s with loads and command u."""
        motion = self._to_motion @ x_s
        if self._motion_size == 6:
            return motion
        rate = self._a_s @ x_s + self._load_input @ loads + self._command_input * u
        return np.concatenate([motion, self._accel_scale * rate[3:]])

    def _start_loads(self, x_s, loads, u):
        """Loads at t_k+ under the new command u.

        A held command jumps at every sample, so the flap acceleration jumps and with it the
        apparent-mass loads; the stepper's loads at t_k saw the acceleration before the jump.
        The loads after it are those with the end acceleration replaced,
        L+ = L + J_a (a+ - a-), with a+ = (A_s x + F L+ + b u)[3:] / V^2 (solved for L+);
        without this the trapezoidal rule takes the left value and the scheme is first order.
        """
        if self._motion_size == 6:
            return loads
        j_a = self._jacobian[:, 6:]
        free_accel = self._accel_scale * (self._a_s @ x_s + self._command_input * u)[3:]
        return self._jump_inverse @ (loads + j_a @ (free_accel - self._end_accel))

    def _advance(self, u):
        x_s = self._x[:N_STRUCTURAL]
        loads = self._start_loads(x_s, self._x[N_STRUCTURAL:], u)
        h = self.dt_tau
        known = x_s + 0.5 * h * (self._a_s @ x_s + self._load_input @ loads + 2.0 * self._command_input * u)
        if self._process_noise_factor is not None:
            known = known + self._process_noise_factor @ self._rng.standard_normal(N_STRUCTURAL)
        start = self._motion(x_s, loads, u)
        command_accel = self._accel_scale * self._command_input[3:] * u
        predicted = np.concatenate([x_s, loads])
        for iteration in range(1, _MAX_ITERATIONS + 1):
            trial_end = self._motion(predicted[:6], predicted[6:], u)
            trial_loads = self.stepper.trial(start, trial_end)
            rhs = np.concatenate([known, trial_loads - self._jacobian @ trial_end])
            if self._motion_size == 9:
                rhs[6:] += self._jacobian[:, 6:] @ command_accel
            new = self._system_inverse @ rhs
            change = np.max(np.abs(new - predicted))
            predicted = new
            if change <= self._tolerance * max(1.0, np.max(np.abs(new))):
                break
        else:
            raise InputError(f"full-order plant: the coupled step {self.step_index} did not converge in "
                             f"{_MAX_ITERATIONS} iterations (last change {change:.3g})")
        self.iterations = iteration
        # Committed at the last trial's end point (within the tolerance of the solved one), so
        # that a source which re-runs a step to commit it (Euler) reuses that trial's run; the
        # loads at the solved end by the Jacobian.
        end = self._motion(predicted[:6], predicted[6:], u)
        loads = self.stepper.commit(start, trial_end) + self._jacobian @ (end - trial_end)
        self._end_accel = end[6:]
        return np.concatenate([predicted[:6], loads])
