"""The result cache: verified on read, no pickle, a least-recently-used size cap (issue 12)."""

from __future__ import annotations

import io
import json
import os
import time
import warnings
import zipfile

import numpy as np
import pytest

from lusee.cli import main
from lusee_geom.cache import CacheWarning, ResultCache, cache_info, clear_cache, prune_cache
from lusee_geom.errors import InputError


def _rewrite_member(path, name, data: bytes) -> None:
    """Replace one member of an ``.npz`` (a zip), keeping the others."""
    with zipfile.ZipFile(path) as z:
        members = {n: z.read(n) for n in z.namelist()}
    members[name] = data
    with zipfile.ZipFile(path, "w") as z:
        for n, b in members.items():
            z.writestr(n, b)


def test_an_edited_entry_is_a_miss(tmp_path) -> None:
    cache = ResultCache(tmp_path)
    path = cache.put("k1", "shading", {"lit": np.linspace(0, 1, 5)})
    assert cache.get("k1", "shading") is not None
    buf = io.BytesIO()
    np.save(buf, np.full(5, 1e6))
    _rewrite_member(path, "lit.npy", buf.getvalue())
    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always")
        assert cache.get("k1", "shading") is None
    assert any(issubclass(x.category, CacheWarning) and "differs" in str(x.message) for x in w)
    assert not path.exists()


def test_an_entry_without_digests_is_a_miss(tmp_path) -> None:
    cache = ResultCache(tmp_path)
    path = cache.path("k2", "shading")
    path.parent.mkdir(parents=True)
    entry = json.dumps({"key": "k2", "kind": "shading", "meta": {}})
    np.savez(path, lit=np.ones(3), __entry__=np.array(entry))
    with pytest.warns(CacheWarning, match="SHA-256"):
        assert cache.get("k2", "shading") is None


def test_size_cap_removes_the_least_recently_used(tmp_path, monkeypatch) -> None:
    cache = ResultCache(tmp_path)
    big = {"x": np.random.default_rng(0).random(20_000)}  # about 160 kB each
    for i in range(3):
        p = cache.put(f"e{i}", "shading", big, compress=False)
        os.utime(p, (time.time() - 100 + i, time.time() - 100 + i))
    assert cache.get("e0", "shading") is not None  # e0 becomes the most recent
    monkeypatch.setenv("LUSEE_CACHE_MAX_GB", str(2.5 * 160_400 / 1e9))
    prune_cache(tmp_path)
    left = sorted(p.stem for p in (tmp_path / "shading").glob("*.npz"))
    assert left == ["e0", "e2"]
    monkeypatch.setenv("LUSEE_CACHE_MAX_GB", "lots")
    with pytest.raises(InputError, match="LUSEE_CACHE_MAX_GB"):
        prune_cache(tmp_path)


def test_cache_info_and_clear(tmp_path, monkeypatch, capsys) -> None:
    monkeypatch.setenv("LUSEE_CACHE_DIR", str(tmp_path))
    ResultCache().put("a", "shading", {"x": np.ones(4)})
    ResultCache().put("b", "lut", {"x": np.ones(4)})
    (tmp_path / "lut" / ".b.npz.zz.part.npz").write_bytes(b"half")
    assert cache_info()["entries"] == 2
    assert main(["cache", "info"]) == 0
    out = capsys.readouterr().out
    assert "2 entries" in out and "shading: 1 entries" in out
    assert main(["cache", "clear"]) == 0
    assert "removed 2 entries" in capsys.readouterr().out
    assert cache_info()["entries"] == 0 and not list(tmp_path.rglob("*.part*"))
    assert clear_cache() == 0
