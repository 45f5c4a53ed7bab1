"""Scenarios of the closed loop and the plant they build.

A scenario says which section (preset or parameter file), flap, Mach number and aerodynamic
training source, at which speed
(v*, or a ratio to the open-loop flutter speed), sampled how (dt_s), with which noise, actuator
limits and pitch-rate perturbation, for how long. It is independent of the controller.
`build_plant(scenario)` is the one place the plant is built: the offline simulation and the ROS
plant node both call it, so they run the same code.

Mapping form (YAML or CLI), all keys optional::

    preset: karpel1981        # or params_file: path.yaml (not both)
    flap: plain               # plain | morph2 | morph3 | morph4
    mach: 0.0                 # inside the aerodynamic source's Mach range
    aero: vortex              # training source of the ROM (flutter_sim.aero.registry): vortex | possio
    plant: rom                # rom: structure + the source's ROM; full: structure + the source itself
    aero_grid: null           # CFD grid of the euler source (G0 test grid .. G3; null: its default, G1)
    aero_motion: null         # euler only: transpiration (null: the default; the motion as wall velocity
                              # on the fixed grid) or ale (the grid moves with the motion, as in the paper)
    speed_ratio: 1.05         # v* / v*_f(open loop); or speed: 0.5 (v*), not both
    dt_s: 0.001
    process_noise: 0.0        # intensity of white disturbance load coefficients [C_l, C_m, C_beta]
                              # entering the structural equations [coefficient^2 s] (plant.NoiseModel)
    measurement_noise: null   # std of each sensor sample [h (m), alpha (rad), beta (rad)], 3 numbers;
                              # null: typical wind-tunnel sensors (plant.WIND_TUNNEL_SENSOR_STD:
                              # 25 um, 1.1e-4 rad, 1.1e-4 rad); one number: that std on all three
    sensor_bias: null         # [h (m), alpha, beta (rad)] constant offsets of the readings
    sensor_quantization: null # [h (m), alpha, beta (rad)] reading steps (e.g. the encoder count
                              # and ADC step of plant.WIND_TUNNEL_QUANTIZATION)
    turbulence: null          # none | dryden | von_karman; null: light Dryden turbulence when the
                              # source has a gust channel (vortex), none otherwise (possio)
    turbulence_sigma_m_s: null  # rms of w_g [m/s]; null: light, 0.772 (MIL-F-8785C, 0.1 x 15 kt)
    turbulence_scale_m: null  # scale length L [m]; null: 304.8 (MIL-F-8785C low altitude, 1000 ft)
    gust_amplitude_m_s: 0.0   # peak U_ds of a 1-cosine gust [m/s] (0: none)
    gust_gradient_m: 30.0     # its gust gradient H [m] (half its length)
    gust_start_s: 0.0         # when its front reaches the leading edge [s]
    seed: 0                   # sensor noise; the turbulence draws from its own generator, seed [seed, 1]
    pitch_rate_deg_s: 5.0     # initial pitch-rate perturbation (paper Fig. 15/16)
    perturbation_time_s: 0.0
    duration_s: 1.0
    flap_angle_limit_deg: 15.0   # |beta_c| limit of the actuator; null or 0: none
    flap_rate_limit_deg_s: 300.0 # |d beta_c / dt| limit of the actuator; null or 0: none

The actuator limits are on by default (issue 12: a 1e300 rad command must not reach the
state). The values are of the order of a small wind-tunnel model's flap drive, not of one
particular rig: a +-15 deg flap range, and a rate of 300 deg/s, the speed class of a standard
servo (0.2 s per 60 deg). A command beyond them is clipped (rate first, then angle) and
counted (`DiscretePlant.limited_commands`; the plant node publishes a ``command_limited``
event per clipped command).
"""
from dataclasses import asdict, dataclass, fields, replace
import functools
import importlib
import math
from typing import Optional

from . import flaps, structure, turbulence as gusts
from .aero import registry
from .aero.registry import DEFAULT_SOURCE
from .aeroelastic import build_model
from .errors import InputError
from .flutter import find_flutter
from .flutter_cache import cached_open_loop_flutter
from .full_plant import DEFAULT_PLANT_KIND, PLANT_KINDS, FullOrderPlant, stepper_class
from .plant import WIND_TUNNEL_SENSOR_STD, DiscretePlant, GustInput, PlantConfig
from .rom import get_gust_rom

# Open-loop flutter is searched over this v* range (karpel1981: v*_f ~ 0.48; the paper: 0.59).
OPEN_LOOP_SPEED_RANGE = (0.05, 2.0)
DEFAULT_SPEED_RATIO = 1.05
#: Default actuator limits (see the module docstring for where the values come from).
DEFAULT_FLAP_ANGLE_LIMIT_DEG = 15.0
DEFAULT_FLAP_RATE_LIMIT_DEG_S = 300.0


@dataclass(frozen=True)
class Scenario:
    """One closed-loop (or open-loop) run; see the module docstring for the fields.

    Exactly one of ``speed`` (v*) and ``speed_ratio`` (to the open-loop flutter speed) is set;
    the constructor defaults to ``speed_ratio = 1.05``.
    """

    preset: Optional[str] = None
    params_file: Optional[str] = None
    flap: str = "plain"
    mach: float = 0.0
    aero: str = DEFAULT_SOURCE
    plant: str = DEFAULT_PLANT_KIND
    aero_grid: Optional[str] = None
    aero_motion: Optional[str] = None
    speed: Optional[float] = None
    speed_ratio: Optional[float] = None
    dt_s: float = 1e-3
    process_noise: float = 0.0
    measurement_noise: Optional[tuple] = None
    sensor_bias: Optional[tuple] = None
    sensor_quantization: Optional[tuple] = None
    turbulence: Optional[str] = None
    turbulence_sigma_m_s: Optional[float] = None
    turbulence_scale_m: Optional[float] = None
    gust_amplitude_m_s: float = 0.0
    gust_gradient_m: float = 30.0
    gust_start_s: float = 0.0
    seed: int = 0
    pitch_rate_deg_s: float = 5.0
    perturbation_time_s: float = 0.0
    duration_s: float = 1.0
    flap_angle_limit_deg: Optional[float] = DEFAULT_FLAP_ANGLE_LIMIT_DEG
    flap_rate_limit_deg_s: Optional[float] = DEFAULT_FLAP_RATE_LIMIT_DEG_S

    def __post_init__(self):
        if self.preset is not None and self.params_file is not None:
            raise InputError("scenario: give either preset or params_file, not both")
        if self.preset is not None and self.preset not in structure.PRESET_NAMES:
            raise InputError(f"scenario.preset: unknown preset {self.preset!r}; "
                             f"known: {', '.join(structure.PRESET_NAMES)}")
        if self.flap not in flaps.FLAP_KINDS:
            raise InputError(f"scenario.flap: unknown flap kind {self.flap!r}; "
                             f"known: {', '.join(flaps.FLAP_KINDS)}")
        if self.speed is not None and self.speed_ratio is not None:
            raise InputError("scenario: give either speed or speed_ratio, not both")
        if self.speed is None and self.speed_ratio is None:
            object.__setattr__(self, "speed_ratio", DEFAULT_SPEED_RATIO)
        _check_number(self, "mach", minimum=0.0, below=1.0)
        if not isinstance(self.aero, str):
            raise InputError(f"scenario.aero must be a source name, got {self.aero!r}")
        try:
            registry.check_mach(self.aero, self.mach)
        except InputError as exc:
            raise InputError(f"scenario.aero/mach: {exc}") from None
        for name, what, module, known_name in (("aero_grid", "grid", "grid", "GRID_LEVELS"),
                                               ("aero_motion", "motion mode", "motion", "MOTION_MODES")):
            value = getattr(self, name)
            if value is None:
                continue
            if self.aero != "euler":
                raise InputError(f"scenario.{name} applies to the euler source only (aero is {self.aero!r})")
            # imported only here: the euler package loads the numba kernels
            known = getattr(importlib.import_module(f"flutter_sim.aero.euler.{module}"), known_name)
            if value not in known:
                raise InputError(f"scenario.{name}: unknown {what} {value!r}; known: {', '.join(known)}")
        if self.plant not in PLANT_KINDS:
            raise InputError(f"scenario.plant must be one of {', '.join(PLANT_KINDS)}, got {self.plant!r}")
        if self.plant == "full":
            try:
                stepper_class(self.aero)
            except InputError as exc:
                raise InputError(f"scenario.plant/aero: {exc}") from None
        for name in ("speed", "speed_ratio", "dt_s", "duration_s"):
            if getattr(self, name) is not None:
                _check_number(self, name, minimum=0.0, strict=True)
        for name in ("flap_angle_limit_deg", "flap_rate_limit_deg_s"):
            # null and 0 both mean "no limit"; stored as 0.0, which ROS parameters can carry.
            if getattr(self, name) is None:
                object.__setattr__(self, name, 0.0)
            _check_number(self, name, minimum=0.0)
        for name in ("process_noise", "perturbation_time_s"):
            _check_number(self, name, minimum=0.0)
        if self.measurement_noise is None:
            object.__setattr__(self, "measurement_noise", tuple(WIND_TUNNEL_SENSOR_STD))
        elif isinstance(self.measurement_noise, (int, float)) and not isinstance(self.measurement_noise, bool):
            _check_number(self, "measurement_noise", minimum=0.0)
            object.__setattr__(self, "measurement_noise", (self.measurement_noise,) * 3)
        _check_triple(self, "measurement_noise", minimum=0.0)
        for name in ("sensor_bias", "sensor_quantization"):
            _check_triple(self, name, minimum=None if name == "sensor_bias" else 0.0)
        self._check_gusts()
        _check_number(self, "pitch_rate_deg_s")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise InputError(f"scenario.seed must be a non-negative integer, got {self.seed!r}")
        if self.duration_s < self.dt_s:
            raise InputError(f"scenario.duration_s ({self.duration_s}) is shorter than dt_s ({self.dt_s})")
        if self.perturbation_time_s >= self.duration_s:
            raise InputError(f"scenario.perturbation_time_s ({self.perturbation_time_s}) is not "
                             f"inside the run (duration_s = {self.duration_s})")

    def _check_gusts(self):
        if self.turbulence is None:
            object.__setattr__(self, "turbulence", _default_turbulence(self.aero, self.plant))
        if self.turbulence not in gusts.TURBULENCE_KINDS:
            raise InputError(f"scenario.turbulence: unknown kind {self.turbulence!r}; known: "
                             f"{', '.join(gusts.TURBULENCE_KINDS)}")
        for name, default in (("turbulence_sigma_m_s", gusts.LIGHT_TURBULENCE_SIGMA_M_S),
                              ("turbulence_scale_m", gusts.LOW_ALTITUDE_SCALE_M)):
            if getattr(self, name) is None:
                object.__setattr__(self, name, default)
            _check_number(self, name, minimum=0.0, strict=name == "turbulence_scale_m")
        _check_number(self, "gust_amplitude_m_s")
        _check_number(self, "gust_gradient_m", minimum=0.0, strict=True)
        _check_number(self, "gust_start_s", minimum=0.0)
        asked = (self.turbulence != "none" and self.turbulence_sigma_m_s != 0.0) or self.gust_amplitude_m_s
        if asked and not source_has_gust(self.aero):
            raise InputError(f"scenario: the aerodynamic source {self.aero!r} has no gust input channel; "
                             f"set turbulence: none and gust_amplitude_m_s: 0 (or use aero: vortex)")
        if asked and self.plant == "full":
            raise InputError("scenario: the full-order plant (plant: full) has no gust input; "
                             "set turbulence: none and gust_amplitude_m_s: 0 (or use plant: rom)")

    def quiet(self):
        """The same run in a still atmosphere with perfect sensors (no noise, bias,
        quantization, turbulence or gust): today's noise-free runs."""
        return self.with_changes(process_noise=0.0, measurement_noise=0.0, sensor_bias=None,
                                 sensor_quantization=None, turbulence="none", gust_amplitude_m_s=0.0)

    @classmethod
    def from_mapping(cls, mapping, source="scenario"):
        """Scenario from a mapping (parsed YAML, CLI options); unknown keys are errors.

        Parameters
        ----------
        mapping : dict
        source : str
            Named in error messages (e.g. the file name).
        """
        if mapping is None:
            mapping = {}
        if not isinstance(mapping, dict):
            raise InputError(f"{source}: a scenario must be a mapping, got {type(mapping).__name__}")
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(mapping) - known)
        if unknown:
            raise InputError(f"{source}: unknown scenario key {unknown[0]!r}; known: {', '.join(sorted(known))}")
        try:
            return cls(**mapping)
        except InputError as exc:
            raise InputError(f"{source}: {exc}") from None

    def as_dict(self):
        return asdict(self)

    def with_changes(self, **changes):
        """A copy with some fields replaced (validated again).

        A new ``aero`` or ``plant`` without a new ``turbulence`` takes the new default turbulence
        if the scenario had the old one's."""
        if (("aero" in changes or "plant" in changes) and "turbulence" not in changes
                and self.turbulence == _default_turbulence(self.aero, self.plant)):
            changes["turbulence"] = None
        if "speed" in changes and changes["speed"] is not None:
            changes.setdefault("speed_ratio", None)
        if "speed_ratio" in changes and changes["speed_ratio"] is not None:
            changes.setdefault("speed", None)
        return replace(self, **changes)

    @property
    def n_steps(self):
        """Number of plant steps, round(duration_s / dt_s)."""
        return int(round(self.duration_s / self.dt_s))

    @property
    def perturbation_step(self):
        """Plant step at which the pitch-rate perturbation is applied."""
        return int(round(self.perturbation_time_s / self.dt_s))


def _check_number(scenario, name, minimum=None, strict=False, below=None):
    value = getattr(scenario, name)
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise InputError(f"scenario.{name} must be a finite number, got {value!r}")
    if minimum is not None and (value < minimum or (strict and value == minimum)):
        relation = ">" if strict else ">="
        raise InputError(f"scenario.{name} must be {relation} {minimum:g}, got {value!r}")
    if below is not None and value >= below:
        raise InputError(f"scenario.{name} must be < {below:g}, got {value!r}")
    object.__setattr__(scenario, name, float(value))


def _default_turbulence(aero, plant=DEFAULT_PLANT_KIND):
    """Light Dryden turbulence where the plant has a gust channel (the ROM plant of a source
    with one), none otherwise."""
    return "dryden" if plant == "rom" and source_has_gust(aero) else "none"


def source_has_gust(name):
    """Whether the registered aerodynamic source ``name`` has a gust input channel (``GUST``)."""
    return bool(getattr(registry.source_class(name), "GUST", False))


def _check_triple(scenario, name, minimum=None):
    """None, or 3 finite numbers [h (m), alpha (rad), beta (rad)] (stored as a tuple)."""
    value = getattr(scenario, name)
    if value is None:
        return
    try:
        values = tuple(float(v) for v in value)
    except (TypeError, ValueError):
        values = ()
    if (len(values) != 3 or not all(math.isfinite(v) for v in values)
            or (minimum is not None and min(values) < minimum)):
        bound = "" if minimum is None else f" >= {minimum:g}"
        raise InputError(f"scenario.{name} must be 3 finite numbers{bound} [h (m), alpha (rad), "
                         f"beta (rad)], got {value!r}")
    object.__setattr__(scenario, name, values)


def scenario_parameters(scenario):
    """The scenario's `structure.SectionParameters` (preset, parameter file or default preset)."""
    return structure.resolve_parameters(preset=scenario.preset, params_file=scenario.params_file)


def _source_options(grid, motion):
    options = {"grid": grid, "motion": motion}
    return {name: value for name, value in options.items() if value is not None}


def source_options(scenario):
    """Options of the scenario's aerodynamic source (``for_section`` keywords): its CFD grid and
    motion mode, where given."""
    return _source_options(scenario.aero_grid, scenario.aero_motion)


@functools.lru_cache(maxsize=16)
def _model(params, flap, mach, aero, grid=None, motion=None):
    return build_model(params, flap, mach, aero, source_options=_source_options(grid, motion) or None)


def scenario_model(scenario):
    """The coupled aeroelastic model of the scenario's section, flap, Mach and source (cached)."""
    return _model(scenario_parameters(scenario), scenario.flap, scenario.mach, scenario.aero, scenario.aero_grid,
                  scenario.aero_motion)


@functools.lru_cache(maxsize=16)
def _open_loop_flutter(params, flap, mach, aero, grid=None, motion=None):
    model = _model(params, flap, mach, aero, grid, motion)
    try:
        result = cached_open_loop_flutter(
            model, OPEN_LOOP_SPEED_RANGE,
            lambda: find_flutter(lambda v: model.state_matrices(v)[0], *OPEN_LOOP_SPEED_RANGE, mu=params.mu))
    except ValueError as exc:  # e.g. a section already unstable at the lowest speed
        raise InputError(f"open-loop flutter search of the {flap} flap at Mach {mach:g} ({aero}) "
                         f"failed: {exc}") from None
    if result is None:
        raise InputError(f"no open-loop flutter of the {flap} flap at Mach {mach:g} ({aero}) for v* in "
                         f"{OPEN_LOOP_SPEED_RANGE}; give the speed as v* (speed) instead")
    return result


def open_loop_flutter(scenario):
    """Open-loop `flutter.FlutterResult` of the scenario's model (cached per section/flap/Mach)."""
    return _open_loop_flutter(scenario_parameters(scenario), scenario.flap, scenario.mach, scenario.aero,
                              scenario.aero_grid, scenario.aero_motion)


def plant_speed(scenario):
    """The scenario's v*: ``speed``, or ``speed_ratio`` times the open-loop flutter speed."""
    if scenario.speed is not None:
        return scenario.speed
    return scenario.speed_ratio * open_loop_flutter(scenario).flutter_speed


def plant_config(scenario):
    """The `PlantConfig` of the scenario (noise, seed, limits, perturbation)."""
    return PlantConfig(
        dt_s=scenario.dt_s, process_noise_intensity=scenario.process_noise,
        measurement_noise_std=scenario.measurement_noise, seed=scenario.seed,
        sensor_bias=scenario.sensor_bias or 0.0, sensor_quantization=scenario.sensor_quantization or 0.0,
        flap_angle_limit_rad=math.radians(scenario.flap_angle_limit_deg) or None,
        flap_rate_limit_rad_s=math.radians(scenario.flap_rate_limit_deg_s) or None,
        pitch_rate_perturbation_rad_s=math.radians(scenario.pitch_rate_deg_s),
        perturbation_step=scenario.perturbation_step)


def free_stream_speed(scenario):
    """U [m/s] of the scenario: v* b omega_alpha sqrt(mu)."""
    params = scenario_parameters(scenario)
    return plant_speed(scenario) * params.semichord * params.omega_alpha * math.sqrt(params.mu)


def gust_input(scenario):
    """The plant's `GustInput` (turbulence and/or 1-cosine gust), None in a still atmosphere."""
    kind, sigma, scale = scenario.turbulence, scenario.turbulence_sigma_m_s, scenario.turbulence_scale_m
    turbulent = kind != "none" and sigma > 0
    if not turbulent and scenario.gust_amplitude_m_s == 0:
        return None
    speed = free_stream_speed(scenario)
    turbulence = (gusts.GustGenerator(kind, sigma, scale, speed, scenario.dt_s, seed=[scenario.seed, 1])
                  if turbulent else None)
    discrete = None
    if scenario.gust_amplitude_m_s:
        discrete = functools.partial(gusts.one_minus_cosine, amplitude=scenario.gust_amplitude_m_s,
                                     gradient=scenario.gust_gradient_m, speed=speed, start_s=scenario.gust_start_s)
    rom = get_gust_rom(scenario_parameters(scenario), scenario.flap, scenario.mach, aero=scenario.aero)
    return GustInput(rom, speed, turbulence, discrete)


def build_plant(scenario):
    """The scenario's plant, reset to step 0: a `DiscretePlant` (``plant: rom``; with the gust
    channel when the scenario has turbulence or a gust) or a `full_plant.FullOrderPlant` coupled
    to the source ``aero`` itself (``plant: full``, still air: checked by `Scenario`)."""
    model, v_star, config = scenario_model(scenario), plant_speed(scenario), plant_config(scenario)
    if scenario.plant == "full":
        return FullOrderPlant.for_section(model, v_star, scenario.aero, scenario.flap, scenario.mach, config,
                                          source_options=source_options(scenario))
    return DiscretePlant(model, v_star, config, gust=gust_input(scenario))
