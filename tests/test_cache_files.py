"""Tests of flutter_sim.cache_files: one root, digests of keys, artifacts written whole or not at all."""
import os

import numpy as np
import pytest

from flutter_sim import cache_files


def test_cache_root_follows_the_environment(monkeypatch, tmp_path):
    monkeypatch.setenv("FLUTTER_CACHE_DIR", str(tmp_path))
    assert cache_files.cache_subdir("rom") == os.path.join(str(tmp_path), "rom")
    monkeypatch.delenv("FLUTTER_CACHE_DIR")
    repo = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    assert cache_files.cache_root() == os.path.join(repo, "cache")


def test_key_digest_ignores_key_order_only():
    assert cache_files.key_digest({"a": 1, "b": [2.0]}) == cache_files.key_digest({"b": [2.0], "a": 1})
    assert cache_files.key_digest({"a": 1}) != cache_files.key_digest({"a": 1.5})
    assert len(cache_files.key_digest({})) == 20


def test_a_failed_write_leaves_the_old_file_and_no_temporary(tmp_path):
    path = str(tmp_path / "sub" / "artifact.npz")
    cache_files.savez_atomically(path, x=np.arange(3))

    def fail(stream):
        stream.write(b"partial")
        raise RuntimeError("interrupted")

    with pytest.raises(RuntimeError):
        cache_files.write_atomically(path, fail)
    assert os.listdir(os.path.dirname(path)) == ["artifact.npz"]
    with np.load(path) as data:
        np.testing.assert_array_equal(data["x"], np.arange(3))
