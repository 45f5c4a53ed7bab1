"""Built-in controllers and `make_controller`, which resolves a controller spec.

Built-ins: one `CompensatorController` per design of the registry `designs.DESIGNS` -- ``lqg``
(the sampled-data LQG of `lqg.design`, rate-aware on a plant whose actuator has a rate limit), ``hinf`` (`hinf.design`), ``pd`` (`pd.design`) and
``none`` (beta_c = 0, the open loop) -- each running the discrete form of the
`compensator.LinearCompensator` its design returns; and ``velocity`` (an untuned pitch-rate
feedback through a discrete filtered derivative, kept as a minimal interface example). A spec is a name, ``package.module:Class``, an entry point in the group
``flutter_controller.controllers``, or a mapping ``{"name": <one of those>, <option>: value}``
whose options go to the class as keyword arguments.
"""
import importlib
import inspect
from importlib.metadata import entry_points

import numpy as np

from flutter_sim.errors import InputError
from flutter_sim.plant import MEASURED_OUTPUTS, NoiseModel
from flutter_sim.scenario import plant_config

from . import design_cache
from .lqg import DEFAULT_DESIGN_NOISE
from .interface import Controller, ControllerContext

ENTRY_POINT_GROUP = "flutter_controller.controllers"


class CompensatorController(Controller):
    """Runs the discrete form of the compensator that the design ``design_name`` returns.

    Parameters
    ----------
    context : ControllerContext
    design_speed_ratio : float, optional
        Design at this ratio times the open-loop flutter speed (a fixed design); default: at
        the plant's own speed.
    design_speed : float, optional
        Design at this v* (not with ``design_speed_ratio``).
    outputs : sequence of str, optional
        Which of the measured [plunge, pitch, flap] the compensator reads (default: the design's).
    **options
        Keyword options of the design (`designs.DESIGNS`); ``noise="scenario"`` gives the
        design the scenario's own `flutter_sim.plant.NoiseModel`. Without ``noise`` a Kalman
        filter (``kalman_filter = True``) assumes the plant's sensors (`plant_sensor_noise`).
        A rate-aware design (``rate_aware = True``) gets the scenario's actuator rate limit
        (``rate_limit_deg_s``; 0 asks for the design without it) and the plant's own sensors
        and loads as ``rate_noise``, unless given them or a fixed ``rate_weight``.
    """

    design_name = None
    kalman_filter = False
    rate_aware = False

    def __init__(self, context, design_speed_ratio=None, design_speed=None, outputs=None, **options):
        self.context = context
        if design_speed_ratio is not None and design_speed is not None:
            raise InputError(f"{self.name}: give design_speed_ratio or design_speed, not both")
        if design_speed_ratio is not None:
            design_speed = float(design_speed_ratio) * context.open_loop_flutter_speed
        self.design_speed = context.v_star if design_speed is None else float(design_speed)
        if not self.design_speed > 0:
            raise InputError(f"{self.name}: design speed must be positive, got {self.design_speed}")
        if outputs is not None:
            outputs = (outputs,) if isinstance(outputs, str) else tuple(outputs)
            unknown = [o for o in outputs if o not in MEASURED_OUTPUTS]
            if unknown or not outputs:
                raise InputError(f"{self.name}: outputs must be a non-empty subset of "
                                 f"{', '.join(MEASURED_OUTPUTS)}, got {list(outputs)}")
            options["outputs"] = outputs
        if options.get("noise") == "scenario":
            options["noise"] = plant_config(context.scenario).noise
        elif "noise" not in options and self.kalman_filter:
            options["noise"] = plant_sensor_noise(context.scenario)
        if self.rate_aware and "rate_weight" not in options:
            options.setdefault("rate_limit_deg_s", context.scenario.flap_rate_limit_deg_s)
            options.setdefault("rate_noise", plant_config(context.scenario).noise)
        self.compensator = design_cache.cached_design(self.design_name, context.model, self.design_speed,
                                                      context.dt_tau, **options)
        self._selection = np.array([MEASURED_OUTPUTS.index(o) for o in self.compensator.outputs], dtype=int)
        self._runner = self.compensator.runner()

    def reset(self):
        self._runner.reset()

    def on_measurement(self, step, y):
        return self._runner.update(np.asarray(y, dtype=float)[self._selection])


def plant_sensor_noise(scenario, design_noise=DEFAULT_DESIGN_NOISE):
    """The noise a filter assumes by default: the plant's sensors, the design's disturbance load.

    The measurement covariance is the plant's (white noise and quantization, q^2/12); a plant
    without sensor errors (a quiet plant) keeps the design's own sensor level, which a Kalman
    filter needs (V > 0). The disturbance-load intensity stays the design's unless the scenario
    has process noise: turbulence enters through the gust channel, which the filter's model
    does not carry, and the design's white load stands for it.
    """
    plant_noise = plant_config(scenario).noise
    sensor = np.sqrt(np.square(plant_noise.sensor_std) + np.square(plant_noise.sensor_quantization) / 12.0)
    if not np.any(sensor > 0):
        sensor = design_noise.sensor_std
    load = plant_noise.load_intensity if plant_noise.has_process_noise else design_noise.load_intensity
    return NoiseModel(load_intensity=load, sensor_std=tuple(sensor))


class LQGController(CompensatorController):
    """The LQG compensator (paper Eq. 18-22; options of `lqg.design`: q, r, state_weight, noise,
    rate_limit_deg_s, rate_weight, rate_noise): rate-aware when the scenario's actuator has a
    rate limit (``rate_limit_deg_s: 0`` runs the paper's LQG on such a plant too)."""

    name = design_name = "lqg"
    kalman_filter = True
    rate_aware = True


class HinfController(CompensatorController):
    """The H-infinity compensator (options of `hinf.design`: q, r, noise, gamma_relaxation)."""

    name = design_name = "hinf"


class PDController(CompensatorController):
    """Pitch-rate / flap-rate feedback (options of `pd.design`: gains, cutoff)."""

    name = design_name = "pd"


class NoController(CompensatorController):
    """Open loop: beta_c = 0 at every step."""

    name = design_name = "none"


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
        import scipy.signal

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


BUILTIN_CONTROLLERS = {cls.name: cls for cls in (LQGController, HinfController, PDController, NoController,
                                                  PitchRateController)}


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
        ``"lqg"``, ``"hinf"``, ``"pd"``, ``"none"``, ``"velocity"``, ``"package.module:Class"``, an entry-point name, or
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
