"""On-disk cache of open-loop flutter points (a run's start-up: every node needs the scenario's v*).

A scenario given as ``speed_ratio`` needs its open-loop flutter speed; the root-locus search
(`flutter.find_flutter`, with its scipy.optimize import) costs about 0.7 s in each node that
starts. The result is a pure function of the section parameters, the ROM (its cache settings and
its ARMA coefficients), the search range and the code that computes it, so
`cached_open_loop_flutter` keys a JSON file ``flutter-<hash>.json`` under
``$FLUTTER_CACHE_DIR/flutter`` (or ``<repo>/cache/flutter``, beside the ROM cache) by all of
them. JSON keeps a float's exact value (``repr`` round-trips), and every caller, cold or warm,
uses the result read back from the file, so the offline run and the nodes see the same bits.
"""
import dataclasses
import functools
import hashlib
import json
import os


from . import rom as rom_module
from .cache_files import cache_subdir, key_digest, write_atomically
from .errors import InputError
from .flutter import FlutterResult

#: Version of the artifact layout and key; part of the key.
FLUTTER_CACHE_VERSION = 1

#: Source files (of this package) whose code computes the flutter point (their digest is in the key).
FLUTTER_SOURCES = ("aeroelastic.py", "flutter.py", "rom.py", "structure.py")


def cache_dir():
    """Directory of cached flutter points: ``flutter`` beside the ROM cache directory."""
    return cache_subdir("flutter")


@functools.lru_cache(maxsize=1)
def source_digest():
    """SHA-256 (hex, 20 characters) of the `FLUTTER_SOURCES` files."""
    digest = hashlib.sha256()
    for name in FLUTTER_SOURCES:
        with open(os.path.join(os.path.dirname(os.path.abspath(__file__)), name), "rb") as stream:
            digest.update(stream.read())
    return digest.hexdigest()[:20]


def flutter_key(model, speed_range):
    """The canonical key (JSON-ready dict) of the open-loop flutter point of `model` in `speed_range`.

    Parameters
    ----------
    model : AeroelasticModel
        ``params`` (`structure.SectionParameters`) and ``rom`` (`rom.AeroROM`).
    speed_range : (float, float)
        The v* range searched.
    """
    rom = model.rom
    key = {"format": FLUTTER_CACHE_VERSION, "code": source_digest(), "section": dataclasses.asdict(model.params),
           "rom": rom_module.rom_identity(rom), "speed_range": [float(v) for v in speed_range]}
    return json.loads(json.dumps(key, sort_keys=True))


def cache_path(key, directory=None):
    """Path of the artifact of `key` (it may not exist yet)."""
    return os.path.join(directory or cache_dir(), f"flutter-{key_digest(key)}.json")


def _load(path):
    try:
        with open(path) as stream:
            stored = json.load(stream)
        result = stored["result"]
        if result is None:
            return stored["key"], None
        fields = dict(result, eigenvalue=complex(*result["eigenvalue"]))
        return stored["key"], FlutterResult(**fields)
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise InputError(f"corrupt flutter cache file {path} (not a readable flutter point: "
                         f"{type(exc).__name__}); delete it to search again") from None


def _save(key, result, path):
    text = json.dumps({"key": key, "result": None if result is None else result.as_dict()})
    write_atomically(path, lambda stream: stream.write(text.encode()))


def cached_open_loop_flutter(model, speed_range, search, directory=None):
    """The open-loop flutter point of `model`, from the cache or from ``search()`` (then stored).

    Parameters
    ----------
    model : AeroelasticModel
    speed_range : (float, float)
        The v* range ``search`` covers (part of the key).
    search : callable () -> FlutterResult or None
        The search itself (e.g. `flutter.find_flutter` on the model's state matrix).
    directory : str, optional
        Cache directory (default `cache_dir`).

    Returns
    -------
    FlutterResult or None
        As read back from the file (None: no crossing in the range).

    Raises
    ------
    InputError
        The artifact of this key exists but cannot be read.
    """
    key = flutter_key(model, speed_range)
    path = cache_path(key, directory)
    if os.path.exists(path):
        stored_key, result = _load(path)
        if stored_key == key:
            return result
    _save(key, search(), path)
    return _load(path)[1]
