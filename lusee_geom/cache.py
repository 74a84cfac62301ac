"""Content-addressed on-disk cache of computed arrays (e.g. shading results).

A result is stored under a key that is a hash of *everything* it was computed
from (:func:`content_key`: geometry and layout hashes, sun vectors, method,
resolution, ..., plus the package version), so a rerun with the same inputs
is a cache hit and an entry computed from other inputs can never be returned:
a changed input gives a different key, and a stale entry is simply never
looked up again.

Entries are ``.npz`` files ``<cache_dir>/<kind>/<key>.npz`` written atomically
(temporary file beside the target, then rename), so concurrent writers and
interrupted runs never leave a half entry under the final name. Nothing in an
entry can execute on load (NumPy arrays only, read with ``allow_pickle=False``),
and every array is checked against the SHA-256 recorded when the entry was
written. A corrupt, truncated, edited or foreign entry is treated as a miss,
removed, and warned about.

The cache is capped (least recently used entries go first) at
``$LUSEE_CACHE_MAX_GB`` gigabytes (default :data:`DEFAULT_MAX_GB`); ``lusee
cache info`` and ``lusee cache clear`` show and empty it.

The cache directory is ``$LUSEE_CACHE_DIR`` if set, else
``$XDG_CACHE_HOME/lusee``, else ``~/.cache/lusee`` (:func:`cache_dir`).
"""

from __future__ import annotations

import contextlib
import functools
import hashlib
import json
import math
import os
import re
import time
import warnings
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from .fileio import atomic_path

__all__ = [
    "DEFAULT_MAX_GB",
    "KEY_VERSION",
    "CacheWarning",
    "ResultCache",
    "cache_dir",
    "cache_info",
    "clear_cache",
    "content_key",
    "max_cache_bytes",
    "prune_cache",
    "source_digest",
]

#: Default size cap of the result cache [GB] (``$LUSEE_CACHE_MAX_GB`` changes it).
DEFAULT_MAX_GB: float = 4.0

#: Version of the key derivation; bump it to invalidate every existing entry.
KEY_VERSION: int = 1

_ENTRY = "__entry__"
_NAME_RE = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]{0,127}")


class CacheWarning(RuntimeWarning):
    """A cache entry was unreadable (treated as a miss) or could not be written."""


def cache_dir() -> Path:
    """The cache directory, created on demand.

    Returns
    -------
    pathlib.Path
        ``$LUSEE_CACHE_DIR`` if set and non-empty, else ``$XDG_CACHE_HOME/lusee``
        (if set and non-empty), else ``~/.cache/lusee``.
    """
    env = os.environ.get("LUSEE_CACHE_DIR")
    if env:
        d = Path(env).expanduser()
    else:
        xdg = os.environ.get("XDG_CACHE_HOME")
        base = Path(xdg).expanduser() if xdg else Path.home() / ".cache"
        d = base / "lusee"
    d.mkdir(parents=True, exist_ok=True)
    return d


def max_cache_bytes() -> int:
    """The cache's size cap [bytes]: ``$LUSEE_CACHE_MAX_GB`` (GB, may be fractional) or
    :data:`DEFAULT_MAX_GB`.

    Raises
    ------
    lusee_geom.errors.InputError
        ``$LUSEE_CACHE_MAX_GB`` is not a non-negative number.
    """
    from .errors import InputError

    text = os.environ.get("LUSEE_CACHE_MAX_GB", "").strip()
    if not text:
        return int(DEFAULT_MAX_GB * 1e9)
    try:
        gb = float(text)
    except ValueError:
        gb = -1.0
    if not math.isfinite(gb) or gb < 0:
        raise InputError(f"expected a size in GB >= 0, got {text!r}", source="$LUSEE_CACHE_MAX_GB")
    return int(gb * 1e9)


def _entries(directory: Path) -> list[tuple[float, int, Path]]:
    """(last use, size, path) of every entry below ``directory``."""
    out = []
    for p in directory.glob("*/*.npz"):
        if p.name.startswith("."):  # a writer's temporary file
            continue
        with contextlib.suppress(OSError):
            st = p.stat()
            out.append((st.st_mtime, st.st_size, p))
    return out


def _stale_parts(directory: Path, age_s: float = 3600.0) -> list[Path]:
    """Temporary files of writers killed more than ``age_s`` ago."""
    now = time.time()
    out = []
    for p in directory.glob("*/.*.part*"):
        with contextlib.suppress(OSError):
            if now - p.stat().st_mtime > age_s:
                out.append(p)
    return out


def prune_cache(directory: str | os.PathLike[str] | None = None, max_bytes: int | None = None):
    """Remove least recently used entries until the cache is at most ``max_bytes``.

    Also removes temporary files of killed writers (older than an hour).

    Returns
    -------
    int
        Entries removed.
    """
    d = Path(directory) if directory is not None else cache_dir()
    cap = max_cache_bytes() if max_bytes is None else int(max_bytes)
    for p in _stale_parts(d):
        with contextlib.suppress(OSError):
            p.unlink()
    entries = sorted(_entries(d), key=lambda e: e[0])
    total = sum(size for _, size, _ in entries)
    removed = 0
    for _, size, path in entries:
        if total <= cap:
            break
        with contextlib.suppress(OSError):
            path.unlink()
            removed += 1
        total -= size
    return removed


def cache_info(directory: str | os.PathLike[str] | None = None) -> dict[str, Any]:
    """Directory, cap, and entries and bytes in total and per kind."""
    d = Path(directory) if directory is not None else cache_dir()
    kinds: dict[str, dict[str, int]] = {}
    for _, size, path in _entries(d):
        k = kinds.setdefault(path.parent.name, {"entries": 0, "bytes": 0})
        k["entries"] += 1
        k["bytes"] += size
    return {
        "directory": str(d),
        "max_bytes": max_cache_bytes(),
        "entries": sum(k["entries"] for k in kinds.values()),
        "bytes": sum(k["bytes"] for k in kinds.values()),
        "kinds": dict(sorted(kinds.items())),
    }


def clear_cache(directory: str | os.PathLike[str] | None = None) -> int:
    """Remove every entry (and temporary file) of the cache; returns the entries removed."""
    d = Path(directory) if directory is not None else cache_dir()
    removed = 0
    for _, _, path in _entries(d):
        with contextlib.suppress(OSError):
            path.unlink()
            removed += 1
    for p in _stale_parts(d, age_s=0.0):
        with contextlib.suppress(OSError):
            p.unlink()
    return removed


def _array_digest(a: np.ndarray) -> list[Any]:
    if a.dtype.kind in "US":
        text = json.dumps(a.reshape(-1).tolist(), ensure_ascii=True)
        digest = hashlib.sha256(text.encode("ascii")).hexdigest()
        return ["a", a.dtype.kind, list(a.shape), digest]
    if a.dtype.kind not in "biufcmM":
        raise TypeError(
            f"content_key: cannot hash an array of dtype {a.dtype}; expected numbers, "
            "bools, datetimes or text"
        )
    a = np.ascontiguousarray(a)
    if not a.dtype.isnative:
        a = a.astype(a.dtype.newbyteorder("="))
    digest = hashlib.sha256(a.tobytes()).hexdigest()
    return ["a", a.dtype.str, list(a.shape), digest]


def _canon(x: Any, where: str) -> Any:
    """A JSON-able, type-tagged, order-independent (for dicts) form of ``x``."""
    if x is None:
        return ["n"]
    if isinstance(x, bool | np.bool_):
        return ["b", bool(x)]
    if isinstance(x, int | np.integer):
        return ["i", str(int(x))]
    if isinstance(x, float | np.floating):
        f = float(x)
        return ["f", f.hex() if math.isfinite(f) else repr(f)]
    if isinstance(x, str):
        return ["s", x]
    if isinstance(x, np.ndarray):
        return _array_digest(x)
    if isinstance(x, list | tuple):
        return ["l", [_canon(v, f"{where}[{i}]") for i, v in enumerate(x)]]
    if isinstance(x, Mapping):
        out = {}
        for k, v in x.items():
            if not isinstance(k, str):
                raise TypeError(f"content_key: {where} has a non-str key {k!r}")
            out[k] = _canon(v, f"{where}.{k}")
        return ["d", out]
    raise TypeError(
        f"content_key: {where} is a {type(x).__name__}; expected str, int, float, bool, None, "
        "list, dict or numpy array (hash file contents or objects yourself, e.g. with "
        "Layout.content_hash())"
    )


@functools.cache
def source_digest(*modules: Any) -> str:
    """SHA-256 (hex) of the Python sources of modules or whole packages.

    Part of a cache key, so results computed by older code are never reused
    by an edited (for instance editable-installed) toolkit.

    Parameters
    ----------
    *modules : module
        Modules (their file) or packages (every ``.py`` below them).
    """
    h = hashlib.sha256()
    for mod in modules:
        root = Path(mod.__file__)
        files = sorted(root.parent.rglob("*.py")) if hasattr(mod, "__path__") else [root]
        for f in files:
            h.update(f"{mod.__name__}:{f.name}".encode())
            h.update(f.read_bytes())
    return h.hexdigest()


def content_key(**parts: Any) -> str:
    """SHA-256 (hex) of the canonical form of ``parts`` and the package version.

    Parameters
    ----------
    **parts
        str, int, float, bool, None, lists/tuples, dicts (str keys) and numpy
        arrays, nested freely. Dicts are order-independent; values are typed
        (``1``, ``1.0`` and ``True`` differ; a list equals the tuple of the
        same items). Floats are hashed exactly (``float.hex``), arrays by
        dtype, shape and bytes (text arrays by their values), so a change in
        any bit of any input changes the key.

    Returns
    -------
    str
        64 hex digits; stable across processes and platforms of the same
        byte order (Python's hash randomisation plays no part).

    Raises
    ------
    TypeError
        A part of another type (e.g. a Path: hash the file's content instead).
    """
    from lusee_geom import __version__

    doc = ["lusee_geom.cache", KEY_VERSION, __version__, _canon(dict(parts), "parts")]
    text = json.dumps(doc, sort_keys=True, separators=(",", ":"), ensure_ascii=True)
    return hashlib.sha256(text.encode("ascii")).hexdigest()


def _check_name(value: str, what: str) -> str:
    if not isinstance(value, str) or not _NAME_RE.fullmatch(value):
        raise ValueError(
            f"cache {what} {value!r}: expected 1-128 characters of [A-Za-z0-9_.-], "
            "starting with a letter or digit"
        )
    return value


class ResultCache:
    """A directory of ``.npz`` entries addressed by (kind, key).

    Parameters
    ----------
    directory : path-like, optional
        Default :func:`cache_dir` (resolved, and created, on first use).
    enabled : bool
        When False, :meth:`get` always misses and :meth:`put` writes nothing.

    Examples
    --------
    >>> cache = ResultCache()
    >>> key = content_key(geometry=geom_hash, layout=lay_hash, sun=sun_b, method="rays")
    >>> hit = cache.get(key, "shading")
    >>> if hit is None:
    ...     hit = {"lit_fraction": compute()}
    ...     cache.put(key, "shading", hit, meta={"method": "rays"})
    """

    def __init__(
        self, directory: str | os.PathLike[str] | None = None, enabled: bool = True
    ) -> None:
        self._directory = None if directory is None else Path(directory)
        self.enabled = bool(enabled)

    @property
    def directory(self) -> Path:
        """The cache directory (created on demand)."""
        if self._directory is None:
            self._directory = cache_dir()
        return self._directory

    def __repr__(self) -> str:
        where = self._directory if self._directory is not None else "<cache_dir()>"
        return f"ResultCache({str(where)!r}, enabled={self.enabled})"

    def path(self, key: str, kind: str) -> Path:
        """The file of entry (kind, key): ``<directory>/<kind>/<key>.npz``."""
        return self.directory / _check_name(kind, "kind") / f"{_check_name(key, 'key')}.npz"

    def get(self, key: str, kind: str) -> dict[str, np.ndarray] | None:
        """The arrays of entry (kind, key), or None on a miss.

        A corrupt, truncated or mismatched entry is a miss: it is removed and a
        :class:`CacheWarning` is issued. Never raises for the entry's content
        (``ValueError`` only for a malformed ``key``/``kind``).

        Returns
        -------
        dict of str to numpy.ndarray, or None
        """
        if not self.enabled:
            return None
        path = self.path(key, kind)
        try:
            # open the file ourselves: np.load leaks its handle on a broken zip
            with open(path, "rb") as fh, np.load(fh, allow_pickle=False) as z:
                arrays = {name: z[name] for name in z.files}
            entry = json.loads(str(arrays.pop(_ENTRY)))
            if entry.get("key") != key or entry.get("kind") != kind:
                raise ValueError(f"entry is for ({entry.get('kind')}, {entry.get('key')})")
            digests = entry.get("sha256")
            if not isinstance(digests, dict) or set(digests) != set(arrays):
                raise ValueError("the entry records no SHA-256 for its arrays")
            for name, a in arrays.items():
                if _array_digest(a) != digests[name]:
                    raise ValueError(f"array {name!r} differs from what was written")
        except FileNotFoundError:
            return None
        except Exception as exc:  # any damage is a miss, never an error
            warnings.warn(
                f"cache entry {path} is unreadable ({type(exc).__name__}: {exc}); "
                "treated as a miss and removed",
                CacheWarning,
                stacklevel=2,
            )
            with contextlib.suppress(OSError):
                path.unlink()
            return None
        with contextlib.suppress(OSError):  # last use, for the size cap
            os.utime(path)
        return arrays

    def put(
        self,
        key: str,
        kind: str,
        arrays: Mapping[str, np.ndarray],
        meta: Mapping[str, Any] | None = None,
        *,
        compress: bool = True,
    ) -> Path:
        """Store ``arrays`` as entry (kind, key), atomically (temp file, then rename).

        Parameters
        ----------
        key : str
            Usually :func:`content_key` of the inputs.
        kind : str
            Result family (a sub-directory), e.g. ``"shading"``.
        arrays : mapping of str to array
            Names must not start with ``"__"``; no object arrays.
        meta : mapping, optional
            JSON-able description kept in the entry (not returned by :meth:`get`).
        compress : bool
            ``numpy.savez_compressed`` (default) or ``numpy.savez``.

        Returns
        -------
        pathlib.Path
            The entry's file (not written when the cache is disabled).
        """
        path = self.path(key, kind)
        data: dict[str, np.ndarray] = {}
        for name, value in arrays.items():
            if not isinstance(name, str) or not name or name.startswith("__"):
                raise ValueError(f"cache array name {name!r}: expected a str not starting '__'")
            a = np.asarray(value)
            if a.dtype.kind == "O":
                raise ValueError(f"cache array {name!r}: object arrays cannot be stored")
            data[name] = a
        if not self.enabled:
            return path
        entry = {
            "key": key,
            "kind": kind,
            "key_version": KEY_VERSION,
            "meta": dict(meta or {}),
            "sha256": {name: _array_digest(a) for name, a in data.items()},
        }
        data[_ENTRY] = np.array(json.dumps(entry, sort_keys=True, default=str))
        save = np.savez_compressed if compress else np.savez
        with atomic_path(path) as tmp, open(tmp, "wb") as f:
            save(f, **data)
        try:
            prune_cache(self.directory)
        except Exception as exc:  # a cap that cannot be applied never loses the result
            warnings.warn(f"cache not pruned: {exc}", CacheWarning, stacklevel=2)
        return path
