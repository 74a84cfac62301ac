"""Stage results on disk without pickle: JSON, NumPy ``.npz`` and Parquet.

:func:`save_result` writes one stage result into a directory as

* ``result.json``: the structure (dicts, lists, tuples, scalars, the allowed
  result classes by name and their fields), every leaf a JSON value or a
  reference into one of the files below;
* ``arrays.npz``: the NumPy arrays (no object arrays; read with
  ``allow_pickle=False``);
* ``frame_N.parquet``: one Parquet file per :class:`pandas.DataFrame`.

:func:`load_result` reads it back. Nothing in these files can execute code on
load: classes are looked up in :data:`RESULT_CLASSES` (a fixed list of the
toolkit's result types), never imported by a name found in a file, and a file
that does not fit its description raises :class:`StoreError`.
"""

from __future__ import annotations

import dataclasses
import json
import math
import types
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["RESULT_CLASSES", "StoreError", "load_result", "save_result"]


class StoreError(ValueError):
    """A stored result that cannot be read back (damaged, foreign or of an unknown kind)."""


def _classes() -> dict[str, type]:
    from lusee_sim.conops import ConOpsResult, ConOpsTable
    from lusee_sim.constant_loads import ConstantLoadRun
    from lusee_sim.power import PowerResult

    from lusee.trades import TradeResult
    from lusee_geom.layout import Layout
    from lusee_geom.tables import CellMasks, ShadingTable

    return {
        c.__name__: c
        for c in (
            ShadingTable,
            CellMasks,
            PowerResult,
            ConstantLoadRun,
            ConOpsResult,
            ConOpsTable,
            TradeResult,
            Layout,
        )
    }


#: Names of the classes a stored result may contain (filled on first use).
RESULT_CLASSES: dict[str, type] = {}

_LAYOUT_ARGS = ("cell_id", "string_id", "panel", "center_m", "u", "v", "width_m", "height_m")


def _registry() -> dict[str, type]:
    if not RESULT_CLASSES:
        RESULT_CLASSES.update(_classes())
    return RESULT_CLASSES


class _Writer:
    def __init__(self, directory: Path) -> None:
        self.dir = directory
        self.arrays: dict[str, np.ndarray] = {}
        self.frames: list[str] = []

    def enc(self, x: Any) -> Any:
        import pandas as pd

        if x is None or isinstance(x, bool | str):
            return x
        if isinstance(x, int) and not isinstance(x, np.integer):
            return x
        if isinstance(x, float):
            return x if math.isfinite(x) else {"$float": repr(x)}
        if isinstance(x, np.generic):
            return {"$scalar": self.enc(np.asarray(x))}
        if isinstance(x, np.ndarray):
            if x.dtype.kind == "O":
                return {"$objarray": [self.enc(v) for v in x.reshape(-1).tolist()],
                        "shape": list(x.shape)}  # fmt: skip
            name = f"a{len(self.arrays)}"
            self.arrays[name] = x
            return {"$array": name}
        if isinstance(x, pd.Timestamp):
            return {"$timestamp": x.isoformat()}
        if isinstance(x, pd.DataFrame):
            return self._frame(x)
        if isinstance(x, tuple):
            return {"$tuple": [self.enc(v) for v in x]}
        if isinstance(x, list):
            return [self.enc(v) for v in x]
        if isinstance(x, Mapping):
            keys = list(x.keys())
            if not all(isinstance(k, str) for k in keys):
                raise TypeError(f"cannot store a mapping with non-str keys {keys[:3]!r}")
            out = {"$dict": {k: self.enc(v) for k, v in x.items()}}
            if isinstance(x, types.MappingProxyType):
                out["readonly"] = True
            return out
        name = type(x).__name__
        if _registry().get(name) is not type(x):
            raise TypeError(f"cannot store a {type(x).__module__}.{name} (not a result class)")
        if name == "Layout":
            fields = {k: getattr(x, k) for k in _LAYOUT_ARGS}
            fields["string_order"] = x.string_order
            fields["source"] = x.source
        else:
            fields = {f.name: getattr(x, f.name) for f in dataclasses.fields(x)}
        return {"$object": name, "fields": {k: self.enc(v) for k, v in fields.items()}}

    def _frame(self, frame: Any) -> dict[str, Any]:
        import pyarrow as pa
        import pyarrow.parquet as pq

        name = f"frame_{len(self.frames)}.parquet"
        cols = list(frame.columns)
        renamed = frame.copy(deep=False)
        renamed.columns = [f"c{i}" for i in range(len(cols))]
        table = pa.Table.from_pandas(renamed, preserve_index=True)
        pq.write_table(table, self.dir / name)
        self.frames.append(name)
        return {
            "$frame": name,
            "columns": [self.enc(c) for c in cols],
            "attrs": self.enc(dict(frame.attrs)),
        }


def save_result(result: Any, directory: str | Path) -> list[str]:
    """Write ``result`` into ``directory`` (created; earlier contents removed).

    Returns
    -------
    list of str
        The files written (names inside ``directory``).

    Raises
    ------
    TypeError
        A value of a type that cannot be stored (this is a programming error).
    """
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    for old in directory.iterdir():
        if old.is_file():
            old.unlink()
    w = _Writer(directory)
    tree = w.enc(result)
    files = list(w.frames)
    if w.arrays:
        with open(directory / "arrays.npz", "wb") as fh:
            np.savez(fh, **w.arrays)
        files.append("arrays.npz")
    (directory / "result.json").write_text(json.dumps(tree) + "\n", encoding="utf-8")
    files.append("result.json")
    return sorted(files)


class _Reader:
    def __init__(self, directory: Path, arrays: Mapping[str, np.ndarray]) -> None:
        self.dir = directory
        self.arrays = arrays

    def dec(self, x: Any) -> Any:
        if x is None or isinstance(x, bool | int | float | str):
            return x
        if isinstance(x, list):
            return [self.dec(v) for v in x]
        if not isinstance(x, dict) or len(x) < 1:
            raise StoreError(f"unexpected value {str(x)[:60]!r}")
        if "$float" in x:
            v = float(x["$float"])
            if math.isfinite(v):
                raise StoreError("a finite number stored as a special float")
            return v
        if "$scalar" in x:
            return self.dec(x["$scalar"])[()]
        if "$array" in x:
            try:
                return self.arrays[x["$array"]]
            except (KeyError, TypeError):
                raise StoreError(f"array {x['$array']!r} is missing") from None
        if "$objarray" in x:
            a = np.empty(len(x["$objarray"]), dtype=object)
            a[:] = [self.dec(v) for v in x["$objarray"]]
            return a.reshape(tuple(x["shape"]))
        if "$timestamp" in x:
            import pandas as pd

            return pd.Timestamp(x["$timestamp"])
        if "$frame" in x:
            return self._frame(x)
        if "$tuple" in x:
            return tuple(self.dec(v) for v in x["$tuple"])
        if "$dict" in x:
            d = {str(k): self.dec(v) for k, v in x["$dict"].items()}
            return types.MappingProxyType(d) if x.get("readonly") else d
        if "$object" in x:
            return self._object(x)
        raise StoreError(f"unknown entry {sorted(x)[:3]!r}")

    def _frame(self, x: dict[str, Any]) -> Any:
        import pyarrow.parquet as pq

        name = str(x["$frame"])
        if "/" in name or "\\" in name or not name.startswith("frame_"):
            raise StoreError(f"frame file {name!r} is not a stored frame")
        frame = pq.read_table(self.dir / name).to_pandas()
        cols = [self.dec(c) for c in x["columns"]]
        if len(cols) != frame.shape[1]:
            raise StoreError(f"{name}: {frame.shape[1]} columns, expected {len(cols)}")
        frame.columns = cols
        frame.attrs.update(self.dec(x.get("attrs", {"$dict": {}})))
        return frame

    def _object(self, x: dict[str, Any]) -> Any:
        cls = _registry().get(str(x["$object"]))
        if cls is None:
            raise StoreError(f"unknown result class {x['$object']!r}")
        fields = {k: self.dec(v) for k, v in x["fields"].items()}
        if cls.__name__ == "Layout":
            return cls(
                *(fields[k] for k in _LAYOUT_ARGS),
                string_order=fields.get("string_order"),
                source=fields.get("source"),
            )
        known = {f.name: f for f in dataclasses.fields(cls)}
        if set(fields) != set(known):
            raise StoreError(f"{cls.__name__}: fields {sorted(fields)} do not match the class")
        obj = cls(**{k: v for k, v in fields.items() if known[k].init})
        for k, v in fields.items():
            if not known[k].init:
                object.__setattr__(obj, k, v)
        return obj


def load_result(directory: str | Path) -> Any:
    """Read a result written by :func:`save_result`.

    Raises
    ------
    StoreError
        Damaged or foreign files (the caller recomputes the result).
    """
    directory = Path(directory)
    try:
        tree = json.loads((directory / "result.json").read_text(encoding="utf-8"))
        arrays: dict[str, np.ndarray] = {}
        npz = directory / "arrays.npz"
        if npz.exists():
            with open(npz, "rb") as fh, np.load(fh, allow_pickle=False) as z:
                arrays = {k: z[k] for k in z.files}
        return _Reader(directory, arrays).dec(tree)
    except StoreError:
        raise
    except Exception as exc:  # any damage: the caller recomputes
        raise StoreError(f"{type(exc).__name__}: {exc}") from None
