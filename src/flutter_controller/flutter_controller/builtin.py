"""Built-in controllers and `make_controller`, which resolves a controller spec.

Built-ins: ``lqg`` (the sampled-data LQG compensator of `lqg.DiscreteCompensator`), ``none``
(beta_c = 0, the open loop) and ``velocity`` (pitch-rate feedback through a discrete filtered
derivative). A spec is a name, ``package.module:Class``, an entry point in the group
``flutter_controller.controllers``, or a mapping ``{"name": <one of those>, <option>: value}``
whose options go to the class as keyword arguments.
"""
import importlib
import inspect
from importlib.metadata import entry_points

import numpy as np
import scipy.signal

from flutter_sim.errors import InputError
from flutter_sim.plant import MEASURED_OUTPUTS

from . import lqg
from .interface import Controller, ControllerContext

ENTRY_POINT_GROUP = "flutter_controller.controllers"


class NoController(Controller):
    """Open loop: beta_c = 0 at every step."""

    name = "none"

    def __init__(self, context):
        self.context = context

    def reset(self):
        pass

    def on_measurement(self, step, y):
        return 0.0


class LQGController(Controller):
    """The LQG compensator (paper Eq. 18-22), sampled at the plant rate (filter form).

    Parameters
    ----------
    context : ControllerContext
    q, r : float
        State and control weights, Q = q E, R = r (paper: 10, 1).
    design_speed_ratio : float, optional
        Design at this ratio times the open-loop flutter speed (a fixed design); default: at
        the plant's own speed.
    design_speed : float, optional
        Design at this v* (not with ``design_speed_ratio``).
    process_noise_intensity, measurement_noise_intensity : float
        Kalman-filter W and V (see `lqg.design_lqg`).
    outputs : sequence of str
        Which of the measured [plunge, pitch, flap] the compensator uses (default all three).
    """

    name = "lqg"

    def __init__(self, context, q=lqg.DEFAULT_STATE_WEIGHT, r=lqg.DEFAULT_CONTROL_WEIGHT,
                 design_speed_ratio=None, design_speed=None,
                 process_noise_intensity=lqg.DEFAULT_PROCESS_NOISE_INTENSITY,
                 measurement_noise_intensity=lqg.DEFAULT_MEASUREMENT_NOISE_INTENSITY,
                 outputs=MEASURED_OUTPUTS):
        if design_speed_ratio is not None and design_speed is not None:
            raise InputError("lqg: give design_speed_ratio or design_speed, not both")
        if design_speed_ratio is not None:
            design_speed = float(design_speed_ratio) * context.open_loop_flutter_speed
        self.design_speed = context.v_star if design_speed is None else float(design_speed)
        if not self.design_speed > 0:
            raise InputError(f"lqg: design speed must be positive, got {self.design_speed}")
        outputs = (outputs,) if isinstance(outputs, str) else tuple(outputs)
        unknown = [o for o in outputs if o not in MEASURED_OUTPUTS]
        if unknown or not outputs:
            raise InputError(f"lqg: outputs must be a non-empty subset of {', '.join(MEASURED_OUTPUTS)}, "
                             f"got {list(outputs)}")
        self._selection = np.array([MEASURED_OUTPUTS.index(o) for o in outputs])
        self.design = lqg.design_for_model(context.model, self.design_speed, q, r, outputs,
                                           process_noise_intensity=process_noise_intensity,
                                           measurement_noise_intensity=measurement_noise_intensity)
        self.compensator = lqg.DiscreteCompensator(self.design, context.dt_tau)

    def reset(self):
        self.compensator.reset()

    def on_measurement(self, step, y):
        return self.compensator.update(np.asarray(y)[self._selection])


class PitchRateController(Controller):
    """beta_c = gain * d alpha / d tau, the rate from a filtered derivative of the measured pitch.

    The derivative s w_c / (s + w_c) (tau time) is discretised by Tustin at the sample step, so
    it needs no rate sensor. A trailing-edge-down flap (beta > 0) pitches the section nose down,
    so a positive gain opposes the pitch rate. A minimal alternative to exercise the interface,
    not a tuned design: on karpel1981 at 1.05 v*_f the defaults lower the pitch growth rate from
    about 5.1 to 3.8 1/s but do not stabilise the section.

    Parameters
    ----------
    context : ControllerContext
    gain : float
        Flap command per unit pitch rate [rad per (rad per unit tau)].
    cutoff : float
        w_c, corner of the derivative filter [1/tau] (omega_alpha units).
    """

    name = "velocity"

    def __init__(self, context, gain=0.5, cutoff=10.0):
        self.gain, self.cutoff = float(gain), float(cutoff)
        if not (np.isfinite(self.gain) and np.isfinite(self.cutoff) and self.cutoff > 0):
            raise InputError(f"velocity: gain must be finite and cutoff positive, got {gain}, {cutoff}")
        num, den, _ = scipy.signal.cont2discrete(([self.cutoff, 0.0], [1.0, self.cutoff]),
                                                 context.dt_tau, method="bilinear")
        self._b = np.ravel(num) / den[0]
        self._a1 = den[1] / den[0]
        self.reset()

    def reset(self):
        self._previous_pitch = 0.0
        self._rate = 0.0

    def on_measurement(self, step, y):
        pitch = float(y[1])
        self._rate = self._b[0] * pitch + self._b[1] * self._previous_pitch - self._a1 * self._rate
        self._previous_pitch = pitch
        return self.gain * self._rate


BUILTIN_CONTROLLERS = {cls.name: cls for cls in (LQGController, NoController, PitchRateController)}


def _resolve_class(name):
    if name in BUILTIN_CONTROLLERS:
        return BUILTIN_CONTROLLERS[name]
    if ":" in name:
        module_name, _, attribute = name.partition(":")
        try:
            module = importlib.import_module(module_name)
        except ImportError as exc:
            raise InputError(f"controller {name!r}: cannot import {module_name!r} ({exc})") from None
        try:
            return getattr(module, attribute)
        except AttributeError:
            raise InputError(f"controller {name!r}: module {module_name!r} has no {attribute!r}") from None
    matches = entry_points(group=ENTRY_POINT_GROUP, name=name)
    if matches:
        return next(iter(matches)).load()
    raise InputError(f"unknown controller {name!r}: use one of {', '.join(BUILTIN_CONTROLLERS)}, "
                     f"package.module:Class, or an entry point in {ENTRY_POINT_GROUP}")


def make_controller(spec, scenario):
    """A `Controller` for ``scenario`` from a spec.

    Parameters
    ----------
    spec : str or dict
        ``"lqg"``, ``"none"``, ``"velocity"``, ``"package.module:Class"``, an entry-point name, or
        ``{"name": ..., **options}`` (options are keyword arguments of the class).
    scenario : flutter_sim.scenario.Scenario

    Returns
    -------
    Controller
    """
    if isinstance(spec, str):
        name, options = spec, {}
    elif isinstance(spec, dict) and isinstance(spec.get("name"), str):
        options = {k: v for k, v in spec.items() if k != "name"}
        name = spec["name"]
    else:
        raise InputError(f"controller spec must be a name or a mapping with a 'name', got {spec!r}")
    cls = _resolve_class(name)
    if not (isinstance(cls, type) and issubclass(cls, Controller)):
        raise InputError(f"controller {name!r} is not a subclass of flutter_controller.interface.Controller")
    context = ControllerContext.from_scenario(scenario)
    try:
        inspect.signature(cls).bind(context, **options)
    except TypeError as exc:
        raise InputError(f"controller {name!r}: bad options {sorted(options)} ({exc})") from None
    return cls(context, **options)
