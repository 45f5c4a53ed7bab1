"""On-disk cache of the compensators that controllers run (issue 11: the controller's start-up).

A design (`designs.design`) is a pure function of its name, the model (section parameters and
ROM), the design speed v*, the sample step and the design options; the rate-aware LQG's rule
alone costs seconds per design. `cached_design` keys a file ``compensator-<hash>.npz`` under
``$FLUTTER_CACHE_DIR/compensator`` (or ``<repo>/cache/compensator``, beside the ROM cache of
`flutter_sim.rom.cache_dir`) by all of them, a format version and a digest of the source of
the modules that compute designs (an edited design never reads a stale file), and stores the
continuous and discrete matrices, outputs, design speed, step and the JSON info (the design's
own ``detail`` is designed again only when asked for, which a controller never does). Every run,
cold or warm, uses the arrays read back from the file (npz is exact), so a run that designed
gives the same bits as one that loaded. A model whose ROM has no ``settings`` and ARMA
coefficients (not a `flutter_sim.rom.AeroROM`) or options that are not JSON-like are designed
without the cache.
"""
import dataclasses
import functools
import hashlib
import json
import os

import numpy as np

from flutter_sim import rom as rom_module
from flutter_sim.cache_files import UNREADABLE_NPZ_ERRORS, cache_subdir, key_digest, savez_atomically
from flutter_sim.errors import InputError
from flutter_sim.plant import MEASURED_OUTPUTS

from . import designs
from .compensator import LinearCompensator

#: Version of the artifact layout and key; part of the key.
COMPENSATOR_FORMAT_VERSION = 1

#: Source files whose code computes a design (their digest is part of the key).
DESIGN_SOURCES = {
    "flutter_controller": ("compensator.py", "designs.py", "hinf.py", "lqg.py", "pd.py"),
    "flutter_sim": ("aeroelastic.py", "flaps.py", "plant.py", "rom.py", "structure.py"),
}

MATRICES = ("A", "B", "C", "D")


def cache_dir():
    """Directory of cached compensators: ``compensator`` beside the ROM cache directory."""
    return cache_subdir("compensator")


@functools.lru_cache(maxsize=1)
def design_source_digest():
    """SHA-256 (hex, 20 characters) of the `DESIGN_SOURCES` files."""
    roots = {"flutter_controller": os.path.dirname(os.path.abspath(__file__)),
             "flutter_sim": os.path.dirname(os.path.abspath(rom_module.__file__))}
    digest = hashlib.sha256()
    for package, names in DESIGN_SOURCES.items():
        for name in names:
            with open(os.path.join(roots[package], name), "rb") as stream:
                digest.update(stream.read())
    return digest.hexdigest()[:20]


def _json_value(value):
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return dataclasses.asdict(value)
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    raise TypeError(f"not a JSON value: {type(value).__name__}")


def design_key(name, model, v_star, dt, outputs, options):
    """The canonical key (a JSON-ready dict) of a design, or None when it cannot be keyed.

    Parameters
    ----------
    name : str
        Design name (`designs.DESIGNS`).
    model : AeroelasticModel
        Section parameters ``params`` and a ROM ``rom`` with ``settings``, ``arma_a``, ``arma_b``
        (else the design cannot be keyed).
    v_star, dt : float
        Design speed and sample step [tau].
    outputs : sequence of str
    options : dict
        Keyword options of the design.
    """
    rom = getattr(model, "rom", None)
    if not all(hasattr(rom, attribute) for attribute in ("settings", "arma_a", "arma_b")):
        return None
    key = {"format": COMPENSATOR_FORMAT_VERSION, "code": design_source_digest(), "design": name,
           "section": dataclasses.asdict(model.params), "rom": rom_module.rom_identity(rom),
           "v_star": float(v_star), "dt": float(dt),
           "outputs": list(outputs), "options": options}
    try:  # canonical: what a saved header reads back as
        return json.loads(json.dumps(key, sort_keys=True, default=_json_value))
    except (TypeError, ValueError):
        return None


def cache_path(key, directory=None):
    """Path of the artifact of `key` (it may not exist yet)."""
    return os.path.join(directory or cache_dir(), f"compensator-{key_digest(key)}.npz")


def save(compensator, key, path):
    """Write `compensator` (its evaluated forms, outputs, speed, step, info) under `key`, atomically."""
    header = {"key": key, "name": compensator.name, "outputs": list(compensator.outputs),
              "design_speed": compensator.design_speed, "dt": compensator.dt, "info": compensator.info}
    arrays = {f"{form}_{m}": matrix for form in ("continuous", "discrete")
              for m, matrix in zip(MATRICES, getattr(compensator, form))}
    savez_atomically(path, header=np.array(json.dumps(header, default=_json_value)), **arrays)


def load(path, detail=None):
    """(key, `LinearCompensator`) of an artifact written by `save`; InputError naming a corrupt file.

    ``detail``: the compensator's ``detail`` (the design's own result is not stored).
    """
    try:
        with np.load(path, allow_pickle=False) as data:
            header = json.loads(str(data["header"]))
            forms = {form: tuple(data[f"{form}_{m}"] for m in MATRICES) for form in ("continuous", "discrete")}
        compensator = LinearCompensator(header["name"], header["outputs"], header["design_speed"], header["dt"],
                                        forms["continuous"], forms["discrete"], header["info"], detail)
        return header["key"], compensator
    except (*UNREADABLE_NPZ_ERRORS, TypeError) as exc:
        raise InputError(f"corrupt compensator cache file {path} (not a readable compensator artifact: "
                         f"{type(exc).__name__}); delete it to design again") from None


def cached_design(name, model, v_star, dt, outputs=MEASURED_OUTPUTS, directory=None, **options):
    """`designs.design` through the cache: the stored compensator, else designed, saved and read back.

    Parameters
    ----------
    name, model, v_star, dt, outputs, **options
        As `designs.design`.
    directory : str, optional
        Cache directory (default `cache_dir`).

    Returns
    -------
    LinearCompensator
        The stored arrays and info; its ``detail``, not stored, is designed again when asked for.

    Raises
    ------
    InputError
        Bad design options, or the artifact of this key exists but cannot be read.
    """
    outputs = tuple(outputs)
    key = design_key(name, model, v_star, dt, outputs, options)
    if key is None:
        return designs.design(name, model, v_star, dt, outputs, **options)
    path = cache_path(key, directory)
    if os.path.exists(path):
        stored_key, compensator = load(path, lambda: designs.design(name, model, v_star, dt, outputs, **options).detail)
        if stored_key == key:
            return compensator
    designed = designs.design(name, model, v_star, dt, outputs, **options)
    save(designed, key, path)
    return load(path, designed.detail)[1]
