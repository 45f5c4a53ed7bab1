"""Where cache artifacts live, how they are named and how they are written.

Every cache of the project (ROMs, flutter points, compensators, Euler base flows and shared
training prefixes) sits under one root and is written whole or not at all, so an interrupted
run never leaves a truncated artifact that a later run would read.
"""
import hashlib
import json
import os
import tempfile
import zipfile

import numpy as np

# what reading a damaged or foreign .npz artifact raises (truncated, not a zip, a missing array)
UNREADABLE_NPZ_ERRORS = (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile)


def cache_root():
    """Root of every cache: ``$FLUTTER_CACHE_DIR`` or ``<repo>/cache``."""
    root = os.environ.get("FLUTTER_CACHE_DIR")
    if root is None:
        root = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..", "..", "cache")
    return os.path.normpath(root)


def cache_subdir(name):
    """Directory ``name`` under `cache_root` (it may not exist yet)."""
    return os.path.join(cache_root(), name)


def key_digest(key):
    """SHA-256 (hex, 20 characters) of a JSON-ready key: the file name of its cache artifact."""
    return hashlib.sha256(json.dumps(key, sort_keys=True).encode()).hexdigest()[:20]


def write_atomically(path, write):
    """Create ``path`` whole or not at all: ``write(binary_stream)`` into a temporary file beside
    it, then rename; on any failure the temporary file is removed and ``path`` is untouched."""
    directory = os.path.dirname(os.path.abspath(path))
    os.makedirs(directory, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=directory, suffix=os.path.splitext(path)[1] + ".tmp")
    try:
        with os.fdopen(fd, "wb") as stream:
            write(stream)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def savez_atomically(path, **arrays):
    """``np.savez(path, **arrays)`` through `write_atomically`."""
    write_atomically(path, lambda stream: np.savez(stream, **arrays))
