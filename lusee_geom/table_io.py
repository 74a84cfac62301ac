"""Shading tables and cell masks in files: Parquet, CSV, NetCDF and ``.npz``.

The data model is :mod:`lusee_geom.tables`
(:class:`~lusee_geom.tables.ShadingTable`, :class:`~lusee_geom.tables.CellMasks`).
File formats (:func:`write_shading_table` / :func:`read_shading_table`), chosen
by the extension:

``.parquet``
    Long form, one row per (step, cell), time-major, columns
    :func:`long_columns` (``time_utc`` as ``timestamp[ns, tz=UTC]`` or
    ``step`` as int64; ids as strings; values as float64, NaN kept as NaN).
    The metadata is a JSON object (string to string) in the Arrow schema
    metadata under the key ``b"lusee"``.
``.csv``
    The same long form as plain CSV (one header line, no comment lines;
    ``time_utc`` as ISO 8601 text ending in ``Z``; floats in the shortest
    text that reads back bit-exact; NaN as an empty field). The metadata is
    written to the sidecar ``PATH + ".meta.json"`` (e.g. ``run.csv.meta.json``),
    the same JSON object as in Parquet.
``.nc``
    NetCDF-4 written by xarray with ``engine="h5netcdf"``: the dataset of
    :meth:`ShadingTable.to_dataset` (dims ``(index_name, "cell")``), the
    metadata as global attributes.

Masks, when present, go to the sidecar ``PATH`` with its suffix replaced by
``.masks.npz`` (``run.parquet`` -> ``run.masks.npz``; :func:`write_masks`), and
the table's stored metadata records it under ``masks_file`` (the sidecar's
file name) and ``masks_sha256`` (:meth:`CellMasks.content_hash`, checked on
read). These two keys are reserved: they live only in the files and are
removed from :attr:`ShadingTable.metadata` on read.

All files of one write are written to temporary files first and renamed into
place only when all of them were written (:func:`lusee_geom.fileio.atomic_path`).

Reading also accepts long-form CSV and Parquet tables from other tools: see
:func:`read_shading_table` for the required and optional columns and their
defaults. Every problem with a file is an :class:`~lusee_geom.errors.InputError`
naming the file, the column (field) and what was expected; row numbers in
messages are 1-based data rows (the header is not counted).
"""

from __future__ import annotations

import contextlib
import csv
import json
import os
import re
import zipfile
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from .errors import InputError
from .fileio import (
    arrow_floats_as_text,
    atomic_path,
    checked_suffix,
    netcdf_metadata,
    prepare_netcdf,
)
from .tables import (
    _CELL_COLUMNS,
    _CELL_VALUE_COLUMNS,
    _DERIVED_CELL_COLUMNS,
    _MASKS_FORMAT,
    _MASKS_KEYS,
    _MASKS_VERSION,
    _REQUIRED_VALUE_COLUMNS,
    _STEP_COLUMNS,
    INDEX_NAMES,
    OPTIONAL_DEFAULTS,
    PARQUET_METADATA_KEY,
    RESERVED_METADATA_KEYS,
    TABLE_SUFFIXES,
    CellMasks,
    ShadingTable,
    _fmt_index,
    masks_path_for,
    meta_path_for,
)
from .times import iso_utc

if TYPE_CHECKING:
    import pyarrow as pa


__all__ = [
    "CELL_GEOMETRY_COLUMNS",
    "read_masks",
    "read_shading_table",
    "write_masks",
    "write_shading_table",
]


def _save_masks_npz(masks: CellMasks, tmp: Path) -> None:
    with open(tmp, "wb") as f:
        np.savez_compressed(
            f,
            format=np.array(_MASKS_FORMAT),
            version=np.array(_MASKS_VERSION, dtype=np.int64),
            shapes=masks.shapes,
            offsets=masks.offsets,
            packed=masks.packed,
            resolution_mm=np.array(masks.resolution_mm, dtype=np.float64),
        )


def write_masks(masks: CellMasks, path: str | os.PathLike[str]) -> Path:
    """Write masks to a ``.npz`` (``numpy.savez_compressed``) atomically.

    Keys: ``format`` (``"lusee-cell-masks"``), ``version`` (1), ``shapes``
    (n_cells, 2) int64, ``offsets`` (n_cells + 1,) int64, ``packed``
    (n_t, ceil(n_samples / 8)) uint8, ``resolution_mm`` () float64 [mm].

    Parameters
    ----------
    masks : CellMasks
    path : path-like

    Returns
    -------
    pathlib.Path
    """
    path = Path(path)
    with atomic_path(path) as tmp:
        _save_masks_npz(masks, tmp)
    return path


def read_masks(path: str | os.PathLike[str]) -> CellMasks:
    """Read masks written by :func:`write_masks`, checking keys, shapes and dtypes.

    Parameters
    ----------
    path : path-like

    Returns
    -------
    CellMasks

    Raises
    ------
    InputError
        Missing or unreadable file, missing key, or a key of the wrong dtype,
        shape or value (the field names the key).
    """
    path = Path(path)
    if not path.is_file():
        raise InputError("file not found; expected a cell-masks .npz file", source=path)
    try:
        with open(path, "rb") as fh, np.load(fh, allow_pickle=False) as z:
            present = set(z.files)
            for key in _MASKS_KEYS:
                if key not in present:
                    raise InputError(
                        f"missing key {key!r}; expected a cell-masks .npz with keys "
                        f"{', '.join(_MASKS_KEYS)}",
                        source=path,
                        field=key,
                    )
            arrays = {key: z[key] for key in _MASKS_KEYS}
    except InputError:
        raise
    except (OSError, ValueError, EOFError, zipfile.BadZipFile, KeyError) as exc:
        raise InputError(
            f"cannot read ({exc}); expected a cell-masks .npz file", source=path
        ) from None

    def bad(key: str, what: str) -> InputError:
        a = arrays[key]
        return InputError(
            f"expected {what}, got dtype {a.dtype} shape {a.shape}", source=path, field=key
        )

    fmt = arrays["format"]
    if fmt.shape != () or fmt.dtype.kind != "U" or str(fmt) != _MASKS_FORMAT:
        raise InputError(f"expected {_MASKS_FORMAT!r}, got {fmt!r}", source=path, field="format")
    ver = arrays["version"]
    if ver.shape != () or ver.dtype.kind not in "iu" or int(ver) != _MASKS_VERSION:
        raise InputError(
            f"unsupported version {ver!r}; expected {_MASKS_VERSION}", source=path, field="version"
        )
    shapes = arrays["shapes"]
    if shapes.dtype.kind not in "iu" or shapes.ndim != 2 or shapes.shape[1] != 2:
        raise bad("shapes", "(n_cells, 2) integers")
    if np.any(shapes < 1):
        raise InputError(
            "expected at least 1 sample along each axis of every cell", source=path, field="shapes"
        )
    n_c = shapes.shape[0]
    offsets = arrays["offsets"]
    if offsets.dtype.kind not in "iu" or offsets.shape != (n_c + 1,):
        raise bad("offsets", f"({n_c + 1},) integers")
    sizes = shapes[:, 0].astype(np.int64) * shapes[:, 1]
    if not np.array_equal(offsets, np.concatenate([[0], np.cumsum(sizes)])):
        raise InputError("expected [0, cumsum(n_v * n_u)] of shapes", source=path, field="offsets")
    n_bytes = -(-int(sizes.sum()) // 8)
    packed = arrays["packed"]
    if packed.dtype != np.uint8 or packed.ndim != 2 or packed.shape[1] != n_bytes:
        raise bad("packed", f"uint8 of shape (n_t, {n_bytes})")
    n = int(sizes.sum())
    if n % 8 and packed.shape[0] and np.any(packed[:, -1] >> (n % 8)):
        raise InputError(
            "padding bits after the last sample are not 0", source=path, field="packed"
        )
    res = arrays["resolution_mm"]
    if res.shape != () or res.dtype.kind not in "fiu" or not (np.isfinite(res) and res > 0):
        raise InputError(
            f"expected a positive number [mm], got {res!r}", source=path, field="resolution_mm"
        )
    return CellMasks(shapes, offsets, packed, float(res))


# ============================================================ shading table
def _suffix_or_error(path: Path, source: str | os.PathLike[str]) -> str:
    return checked_suffix(path, TABLE_SUFFIXES, source)


#: Per-cell geometry columns written beside a table when its layout is given (for area
#: weighting in other tools; never read back: the layout is the source).
CELL_GEOMETRY_COLUMNS = ("area_m2", "normal_x", "normal_y", "normal_z")

_CELL_GEOMETRY_ATTRS = {
    "area_m2": {"units": "m2", "long_name": "cell area"},
    "normal_x": {"units": "1", "long_name": "cell unit normal, body-frame x (East)"},
    "normal_y": {"units": "1", "long_name": "cell unit normal, body-frame y (North)"},
    "normal_z": {"units": "1", "long_name": "cell unit normal, body-frame z (up)"},
}


def _cell_geometry(table: ShadingTable, layout: Any) -> dict[str, NDArray[np.float64]]:
    """The layout's area and unit normal of each of the table's cells, in table order."""
    table.check_matches(layout)
    pos = {str(c): i for i, c in enumerate(layout.cell_id.tolist())}
    order = np.array([pos[str(c)] for c in table.cell_id.tolist()], dtype=np.intp)
    normal = np.asarray(layout.normal, dtype=np.float64)[order]
    return {
        "area_m2": np.asarray(layout.area_m2, dtype=np.float64)[order],
        "normal_x": normal[:, 0],
        "normal_y": normal[:, 1],
        "normal_z": normal[:, 2],
    }


def _arrow_long_table(
    table: ShadingTable,
    *,
    for_csv: bool,
    geometry: Mapping[str, NDArray[np.float64]] | None = None,
) -> pa.Table:
    import pyarrow as pa

    n_t, n_c = table.n_steps, table.n_cells
    cell_pos = pa.array(np.tile(np.arange(n_c, dtype=np.int32), n_t))
    cols: dict[str, pa.Array] = {}
    if table.index_name == "time_utc":
        if for_csv:
            idx = pa.array(iso_utc(table.index)).take(pa.array(np.repeat(np.arange(n_t), n_c)))
        else:
            idx = pa.array(np.repeat(table.index.view(np.int64), n_c)).cast(
                pa.timestamp("ns", tz="UTC")
            )
    else:
        idx = pa.array(np.repeat(table.index, n_c))
    cols[table.index_name] = idx
    for name in _CELL_COLUMNS:
        cols[name] = pa.array(getattr(table, name).tolist(), type=pa.string()).take(cell_pos)
    for name in (*_CELL_VALUE_COLUMNS, *_DERIVED_CELL_COLUMNS):
        cols[name] = pa.array(getattr(table, name).reshape(-1))
    for name in _STEP_COLUMNS:
        # CSV: NaN (unknown sun angle) as an empty field, which every reader takes for missing
        cols[name] = pa.array(np.repeat(getattr(table, name), n_c), from_pandas=for_csv)
    for name, values in (geometry or {}).items():
        cols[name] = pa.array(np.tile(values, n_t))
    return pa.table(cols)


def _meta_json(meta: Mapping[str, str]) -> str:
    return json.dumps(dict(meta), sort_keys=True, indent=2, ensure_ascii=False) + "\n"


_CSV_SPECIAL = re.compile(r'[,"\r\n]')


def _write_csv(tbl: pa.Table, tmp: Path, table: ShadingTable) -> None:
    import pyarrow.csv as pacsv

    needs_quotes = any(
        _CSV_SPECIAL.search(s) or s != s.strip()
        for name in _CELL_COLUMNS
        for s in getattr(table, name).tolist()
    )
    with open(tmp, "wb") as f:
        f.write((",".join(tbl.column_names) + "\n").encode())
        pacsv.write_csv(
            arrow_floats_as_text(tbl),
            f,
            pacsv.WriteOptions(
                include_header=False, quoting_style="needed" if needs_quotes else "none"
            ),
        )


def write_shading_table(
    table: ShadingTable, path: str | os.PathLike[str], *, layout: Any = None
) -> Path:
    """Write a shading table (and its masks) by the file extension, atomically.

    Parameters
    ----------
    table : ShadingTable
    path : path-like
        ``.parquet``, ``.csv`` or ``.nc`` (see the module docstring for the
        layout of each). Masks, if any, go to :func:`masks_path_for` ``(path)``;
        a CSV's metadata to :func:`meta_path_for` ``(path)``.
    layout : lusee_geom.layout.Layout, optional
        The table's layout: each cell's area ``area_m2`` [m2] and body-frame
        unit normal ``normal_x``, ``normal_y``, ``normal_z`` are written beside
        it (:data:`CELL_GEOMETRY_COLUMNS`; columns of the long form, ``(cell,)``
        variables in NetCDF), so other tools can weight by area. Never read
        back. The table's cells must match it.

    Returns
    -------
    pathlib.Path
        ``path``.

    Raises
    ------
    InputError
        An unknown extension (source ``--out``).

    Notes
    -----
    All files are written to temporary files beside their targets and renamed
    into place only after every one was written, so a failure leaves earlier
    files intact and no temporary files behind.
    """
    path = Path(path)
    suffix = _suffix_or_error(path, "--out")
    geometry = _cell_geometry(table, layout) if layout is not None else None
    meta = dict(table.metadata)
    masks_path = None
    if table.masks is not None:
        masks_path = masks_path_for(path)
        meta["masks_file"] = masks_path.name
        meta["masks_sha256"] = table.masks.content_hash()
    with contextlib.ExitStack() as stack:
        # entered first, renamed last: the table appears only after its sidecars
        tmp = stack.enter_context(atomic_path(path))
        if masks_path is not None and table.masks is not None:
            _save_masks_npz(table.masks, stack.enter_context(atomic_path(masks_path)))
        if suffix == ".parquet":
            import pyarrow.parquet as pq

            tbl = _arrow_long_table(table, for_csv=False, geometry=geometry)
            tbl = tbl.replace_schema_metadata(
                {PARQUET_METADATA_KEY: json.dumps(meta, sort_keys=True).encode("utf-8")}
            )
            pq.write_table(tbl, tmp)
        elif suffix == ".csv":
            meta_tmp = stack.enter_context(atomic_path(meta_path_for(path)))
            meta_tmp.write_text(_meta_json(meta), encoding="utf-8")
            _write_csv(_arrow_long_table(table, for_csv=True, geometry=geometry), tmp, table)
        else:
            ds = table.to_dataset()
            for name, values in (geometry or {}).items():
                ds[name] = ("cell", values, _CELL_GEOMETRY_ATTRS[name])
            ds.attrs = meta
            ds, encoding = prepare_netcdf(ds, title="LuSEE-Night shading table")
            ds.to_netcdf(tmp, engine="h5netcdf", encoding=encoding)
    return path


# ================================================================= reading
def _first(mask: NDArray[np.bool_]) -> int | None:
    hits = np.flatnonzero(mask)
    return int(hits[0]) if hits.size else None


def _check_metadata(obj: Any, src: Path, field_name: str) -> dict[str, str]:
    if not isinstance(obj, dict):
        raise InputError(
            f"expected a JSON object of string values, got {type(obj).__name__}",
            source=src,
            field=field_name,
        )
    for k, v in obj.items():
        if not isinstance(v, str):
            raise InputError(
                f"{v!r} is not a string; expected string metadata values", source=src, field=k
            )
    return dict(obj)


class _LongReader:
    """Turns long-form Arrow columns into a :class:`ShadingTable`, validating as it goes."""

    def __init__(self, src: Path, tbl: pa.Table) -> None:
        self.src = src
        names = [str(c).strip() for c in tbl.column_names]
        dup = sorted({c for c in names if names.count(c) > 1})
        if dup:
            raise InputError(
                f"duplicate column(s) {', '.join(map(repr, dup))}; expected each column once",
                source=src,
                field=dup[0],
            )
        self.cols = {n: tbl.column(i) for i, n in enumerate(names)}
        self.n_rows = tbl.num_rows
        present = [n for n in INDEX_NAMES if n in self.cols]
        if len(present) != 1:
            what = "both time_utc and step" if present else "neither time_utc nor step"
            raise InputError(
                f"{what} found; expected exactly one index column "
                "(time_utc for UTC times or step for sun-CSV rows)",
                source=src,
                field="time_utc" if not present else "step",
            )
        self.index_name = present[0]
        for name in _REQUIRED_VALUE_COLUMNS:
            if name not in self.cols:
                raise InputError(
                    f"missing required column {name!r}; expected columns "
                    f"{self.index_name}, cell_id, lit_fraction, cos_incidence (optional: "
                    "panel, string_id, disk_fraction, sun_az_deg, sun_el_deg, distance_au); "
                    f"found {', '.join(names)}",
                    source=src,
                    field=name,
                )
        if self.n_rows == 0:
            raise InputError(
                "no data rows; expected one row per (step, cell)",
                source=src,
                field=self.index_name,
            )

    # ---------------------------------------------------------- helpers
    def err(self, name: str, row: int, what: str) -> InputError:
        return InputError(f"row {row + 1}: {what}", source=self.src, field=name)

    def _combined(self, name: str) -> pa.Array:
        import pyarrow as pa

        arr = self.cols[name].combine_chunks()
        if pa.types.is_dictionary(arr.type):
            arr = arr.dictionary_decode()
        return arr

    def strings(self, name: str, *, required: bool) -> tuple[NDArray[np.intp], NDArray[np.str_]]:
        """Codes and unique str values of an id column; null/empty -> "" (or error)."""
        import pyarrow as pa

        arr = self._combined(name)
        if not (pa.types.is_string(arr.type) or pa.types.is_large_string(arr.type)):
            arr = arr.cast(pa.string())  # ints from a foreign Parquet etc.
        codes, dictionary = self.codes_of(arr)
        values = ["" if u is None else str(u) for u in dictionary.to_pylist()]
        if required:
            bad_u = {i for i, v in enumerate(values) if v.strip() == ""}
            r = _first((codes < 0) | np.isin(codes, list(bad_u)))
            if r is not None:
                raise self.err(name, r, "empty cell id; expected a non-empty text id")
        uniq = np.array([*values, ""], dtype=str)  # code -1 (null) -> ""
        return np.where(codes < 0, len(values), codes), uniq

    @staticmethod
    def codes_of(arr: pa.Array) -> tuple[NDArray[np.intp], pa.Array]:
        """Dictionary codes (-1 for null) in first-appearance order, and the dictionary."""
        enc = arr.dictionary_encode()
        codes = enc.indices.to_numpy(zero_copy_only=False)
        if arr.null_count:
            codes = np.where(np.isnan(codes), -1, codes)
        return codes.astype(np.intp), enc.dictionary

    def numbers(self, name: str) -> NDArray[np.float64]:
        """A numeric column as float64 (null -> NaN); non-numeric text -> InputError."""
        import pyarrow as pa
        import pyarrow.compute as pc

        arr = self._combined(name)
        t = arr.type
        if pa.types.is_floating(t) or pa.types.is_integer(t) or pa.types.is_decimal(t):
            return np.asarray(arr.cast(pa.float64()).to_numpy(zero_copy_only=False), dtype=float)
        if not (pa.types.is_string(t) or pa.types.is_large_string(t)):
            raise InputError(f"column of type {t}; expected numbers", source=self.src, field=name)
        blank = pc.equal(pc.utf8_trim_whitespace(arr), "")
        nulled = pc.if_else(blank, pa.scalar(None, t), arr)
        try:
            return np.asarray(
                nulled.cast(pa.float64()).to_numpy(zero_copy_only=False), dtype=float
            )
        except (pa.ArrowInvalid, pa.ArrowNotImplementedError):
            pass
        import pandas as pd

        text = pd.Series(arr.to_numpy(zero_copy_only=False), dtype=object)
        values = pd.to_numeric(text.str.strip(), errors="coerce").to_numpy(dtype=float)
        low = text.str.strip().str.lower()
        ok_nan = text.isna() | (low == "") | low.isin(["nan", "-nan", "+nan"])
        r = _first(np.isnan(values) & ~ok_nan.to_numpy(dtype=bool))
        if r is not None:
            raise self.err(name, r, f"{text.iloc[r]!r} is not a number; expected a number")
        return values

    def check_range(
        self,
        name: str,
        values: NDArray[np.float64],
        lo: float | None,
        hi: float | None,
        *,
        allow_nan: bool = False,
        lo_open: bool = False,
    ) -> None:
        expected = {
            (0.0, 1.0): "a number in [0, 1]",
            (0.0, None): "a number > 0",
            (None, None): "a finite number",
        }[(lo, hi)]
        if allow_nan:
            expected += " (or empty for unknown)"
        finite = np.isfinite(values)
        bad = ~finite if not allow_nan else np.isinf(values)
        r = _first(bad)
        if r is not None:
            v = values[r]
            what = "missing value (empty or NaN)" if np.isnan(v) else f"{float(v)!r} is not finite"
            raise self.err(name, r, f"{what}; expected {expected}")
        ok = np.ones(values.shape, dtype=bool)
        with np.errstate(invalid="ignore"):
            if lo is not None:
                ok &= (values > lo) if lo_open else (values >= lo)
            if hi is not None:
                ok &= values <= hi
        ok |= np.isnan(values) if allow_nan else False
        r = _first(~ok)
        if r is not None:
            raise self.err(name, r, f"{float(values[r])!r} is out of range; expected {expected}")

    def index_values(self) -> tuple[NDArray[np.intp], NDArray[Any]]:
        """(n_rows,) step codes into the sorted unique index values, and those values."""
        import pandas as pd
        import pyarrow as pa

        name = self.index_name
        arr = self._combined(name)
        t = arr.type
        if arr.null_count:
            r = _first(np.asarray(arr.is_null().to_numpy(zero_copy_only=False), dtype=bool))
            raise self.err(name, r or 0, f"missing {name}; expected a value in every row")
        codes, dictionary = self.codes_of(arr)
        is_text = pa.types.is_string(t) or pa.types.is_large_string(t)
        if name == "time_utc":
            if pa.types.is_timestamp(t):
                try:
                    ns = dictionary.cast(pa.timestamp("ns", tz=t.tz)).cast(pa.int64())
                except pa.ArrowInvalid as exc:
                    raise InputError(
                        f"{exc}; expected UTC times between 1678 and 2261",
                        source=self.src,
                        field=name,
                    ) from None
                vals = ns.to_numpy().view("datetime64[ns]")
            elif is_text or pa.types.is_date(t):
                text = np.array([str(u) for u in dictionary.to_pylist()], dtype=object)
                parsed = pd.to_datetime(text, format="ISO8601", utc=True, errors="coerce")
                naive = parsed.tz_convert(None)
                unit = np.datetime_data(naive.to_numpy().dtype)[0]
                lo = np.datetime64(pd.Timestamp.min.ceil("s")).astype(f"datetime64[{unit}]")
                hi = np.datetime64(pd.Timestamp.max.floor("s")).astype(f"datetime64[{unit}]")
                raw = naive.to_numpy()
                bad = np.isnat(raw) | (raw < lo) | (raw > hi)
                if bad.any():
                    r = _first(bad[codes]) or 0
                    raise self.err(
                        name,
                        r,
                        f"{text[codes[r]]!r} is not a valid time; expected an ISO 8601 "
                        "UTC time between 1678 and 2261, e.g. 2026-01-01T00:00:00Z",
                    )
                vals = raw.astype("datetime64[ns]")
            else:
                raise InputError(
                    f"column of type {t}; expected ISO 8601 UTC times or timestamps",
                    source=self.src,
                    field=name,
                )
        else:
            uniques = dictionary.to_pylist()
            if pa.types.is_integer(t):
                vals = np.array(uniques, dtype=np.int64)
                bad = vals < 0
            else:
                if pa.types.is_floating(t):
                    f = np.array(uniques, dtype=float)
                elif is_text:
                    f = pd.to_numeric(
                        pd.Series(uniques, dtype=object).str.strip(), errors="coerce"
                    ).to_numpy(dtype=float)
                else:
                    raise InputError(
                        f"column of type {t}; expected integer steps >= 0",
                        source=self.src,
                        field=name,
                    )
                with np.errstate(invalid="ignore"):
                    bad = ~np.isfinite(f) | (f < 0) | (f != np.round(f)) | (f > 2**62)
                vals = np.where(bad, 0, f).astype(np.int64)
            if bad.any():
                r = _first(bad[codes]) or 0
                raise self.err(
                    name,
                    r,
                    f"{uniques[codes[r]]!r} is not a valid step; expected an integer >= 0 "
                    "(the 0-based row of the sun CSV)",
                )
        # distinct texts may name the same instant: merge them
        sorted_vals, inv = np.unique(vals, return_inverse=True)
        return inv.reshape(-1)[codes], sorted_vals

    # ---------------------------------------------------------- main
    def read(self, metadata: dict[str, str]) -> tuple[ShadingTable, dict[str, str]]:
        src, idx = self.src, self.index_name
        step_code, index = self.index_values()
        cell_code, cell_ids = self.strings("cell_id", required=True)
        # cell ids in order of first appearance; drop the unused "" slot
        cell_ids = cell_ids[:-1]
        n_t, n_c, n = index.shape[0], cell_ids.shape[0], self.n_rows

        values: dict[str, NDArray[np.float64]] = {}
        for name in _CELL_VALUE_COLUMNS:
            values[name] = self.numbers(name)
            self.check_range(name, values[name], 0.0, 1.0)
        for name in _STEP_COLUMNS:
            if name in self.cols:
                values[name] = self.numbers(name)
            else:
                values[name] = np.full(n, float(OPTIONAL_DEFAULTS[name]))
        self.check_range("disk_fraction", values["disk_fraction"], 0.0, 1.0)
        self.check_range("distance_au", values["distance_au"], 0.0, None, lo_open=True)
        for name in ("sun_az_deg", "sun_el_deg"):
            self.check_range(name, values[name], None, None, allow_nan=True)

        # ---- the (step, cell) grid
        pos = step_code.astype(np.int64) * n_c + cell_code
        uniq_pos, first_row = np.unique(pos, return_index=True)
        if uniq_pos.shape[0] != n:
            seen = np.zeros(n, dtype=bool)
            seen[first_row] = True
            r = _first(~seen) or 0
            r0 = int(first_row[np.searchsorted(uniq_pos, pos[r])])
            raise self.err(
                "cell_id",
                r,
                f"duplicate of row {r0 + 1} ({_fmt_index(idx, index[step_code[r]])}, cell "
                f"{str(cell_ids[cell_code[r]])!r}); expected one row per ({idx}, cell)",
            )
        if n != n_t * n_c:
            have = np.zeros(n_t * n_c, dtype=bool)
            have[pos] = True
            k = _first(~have) or 0
            raise InputError(
                f"incomplete grid: cell {str(cell_ids[k % n_c])!r} has no row at "
                f"{_fmt_index(idx, index[k // n_c])} ({n} rows for {n_t} steps x {n_c} cells "
                f"= {n_t * n_c}); expected every cell at every step",
                source=src,
                field="cell_id",
            )
        row_of = np.empty(n, dtype=np.int64)
        row_of[pos] = np.arange(n)

        wide = {name: v[row_of].reshape(n_t, n_c) for name, v in values.items()}
        for name in _STEP_COLUMNS:
            w = wide[name]
            same = (w == w[:, :1]) | (np.isnan(w) & np.isnan(w[:, :1]))
            k = _first(~same.reshape(-1))
            if k is not None:
                t, c = divmod(k, n_c)
                r, r0 = int(row_of[k]), int(row_of[t * n_c])
                raise self.err(
                    name,
                    r,
                    f"{float(w[t, c])!r} differs from {float(w[t, 0])!r} at row {r0 + 1} "
                    f"({_fmt_index(idx, index[t])}); expected one value per step for all cells",
                )

        ids: dict[str, NDArray[np.str_]] = {"cell_id": cell_ids}
        for name in ("panel", "string_id"):
            if name not in self.cols:
                ids[name] = np.full(n_c, OPTIONAL_DEFAULTS[name], dtype=str)
                continue
            code, uniq = self.strings(name, required=False)
            w = code[row_of].reshape(n_t, n_c)
            k = _first((w != w[:1]).reshape(-1))
            if k is not None:
                t, c = divmod(k, n_c)
                r, r0 = int(row_of[k]), int(row_of[c])
                raise self.err(
                    name,
                    r,
                    f"cell {str(cell_ids[c])!r} has {name} {str(uniq[w[t, c]])!r} but "
                    f"{str(uniq[w[0, c]])!r} "
                    f"at row {r0 + 1}; expected one {name} per cell",
                )
            ids[name] = uniq[w[0]]

        masks_meta = {k: metadata.pop(k) for k in RESERVED_METADATA_KEYS if k in metadata}
        table = ShadingTable(
            index_name=idx,
            index=index,
            cell_id=ids["cell_id"],
            panel=ids["panel"],
            string_id=ids["string_id"],
            lit_fraction=wide["lit_fraction"],
            cos_incidence=wide["cos_incidence"],
            disk_fraction=wide["disk_fraction"][:, 0],
            sun_az_deg=wide["sun_az_deg"][:, 0],
            sun_el_deg=wide["sun_el_deg"][:, 0],
            distance_au=wide["distance_au"][:, 0],
            metadata=metadata,
        )
        return table, masks_meta


_KNOWN_COLUMNS = frozenset(INDEX_NAMES + _CELL_COLUMNS + _CELL_VALUE_COLUMNS + _STEP_COLUMNS)


def _read_parquet(path: Path) -> tuple[ShadingTable, dict[str, str]]:
    import pyarrow as pa
    import pyarrow.parquet as pq

    try:
        schema = pq.read_schema(path)
        wanted = [n for n in schema.names if str(n).strip() in _KNOWN_COLUMNS]
        tbl = pq.read_table(path, columns=wanted)
    except (pa.ArrowException, OSError, ValueError) as exc:
        raise InputError(f"cannot read ({exc}); expected a Parquet file", source=path) from None
    raw = (schema.metadata or {}).get(PARQUET_METADATA_KEY)
    meta: dict[str, str] = {}
    if raw is not None:
        field_name = PARQUET_METADATA_KEY.decode()
        try:
            obj = json.loads(raw.decode("utf-8"))
        except (UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise InputError(
                f"schema metadata is not JSON ({exc}); expected a JSON object of strings",
                source=path,
                field=field_name,
            ) from None
        meta = _check_metadata(obj, path, field_name)
    return _LongReader(path, tbl).read(meta)


def _read_csv(path: Path) -> tuple[ShadingTable, dict[str, str]]:
    import pyarrow as pa
    import pyarrow.csv as pacsv

    try:
        with open(path, newline="", encoding="utf-8-sig") as f:
            header = next(csv.reader(f), None)
    except (OSError, UnicodeDecodeError, csv.Error) as exc:
        raise InputError(f"cannot read ({exc}); expected a UTF-8 CSV file", source=path) from None
    if not header:
        raise InputError("empty file; expected a header line and data rows", source=path)
    stripped = [h.strip() for h in header]
    dup = sorted({c for c in stripped if stripped.count(c) > 1})
    if dup:
        raise InputError(
            f"duplicate column(s) {', '.join(map(repr, dup))}; expected each column once",
            source=path,
            field=dup[0],
        )
    wanted = [h for h in header if h.strip() in _KNOWN_COLUMNS]
    try:
        tbl = pacsv.read_csv(
            path,
            convert_options=pacsv.ConvertOptions(
                column_types={h: pa.string() for h in wanted},
                include_columns=wanted,
                strings_can_be_null=False,
            ),
        )
    except (pa.ArrowException, OSError) as exc:
        raise InputError(f"cannot parse ({exc}); expected a CSV table", source=path) from None
    meta: dict[str, str] = {}
    meta_path = meta_path_for(path)
    if meta_path.is_file():
        try:
            obj = json.loads(meta_path.read_text(encoding="utf-8"))
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise InputError(
                f"cannot read ({exc}); expected a JSON object of string metadata",
                source=meta_path,
            ) from None
        meta = _check_metadata(obj, meta_path, "metadata")
    return _LongReader(path, tbl).read(meta)


def _read_nc(path: Path) -> tuple[ShadingTable, dict[str, str]]:
    import xarray as xr

    try:
        with xr.open_dataset(path, engine="h5netcdf") as ds0:
            ds = ds0.load()
    except (OSError, ValueError, TypeError, KeyError) as exc:
        raise InputError(
            f"cannot read ({exc}); expected a NetCDF-4 file written by lusee", source=path
        ) from None
    present = [n for n in INDEX_NAMES if n in ds.dims]
    if len(present) != 1 or "cell" not in ds.dims:
        raise InputError(
            f"dimensions {tuple(ds.dims)}; expected (time_utc or step, cell)",
            source=path,
            field="time_utc" if not present else present[0],
        )
    idx = present[0]
    dims2 = (idx, "cell")

    def var(name: str, dims: tuple[str, ...], required: bool) -> NDArray[Any] | None:
        if name not in ds.variables:
            if required:
                raise InputError(
                    f"missing variable {name!r}; expected it on dims {dims}",
                    source=path,
                    field=name,
                )
            return None
        v = ds[name]
        if tuple(v.dims) != dims:
            raise InputError(f"dims {tuple(v.dims)}; expected {dims}", source=path, field=name)
        return v.values

    index = var(idx, (idx,), True)
    assert index is not None
    if idx == "time_utc":
        if index.dtype.kind != "M":
            raise InputError(
                f"dtype {index.dtype}; expected CF-encoded UTC times", source=path, field=idx
            )
        index = index.astype("datetime64[ns]")
        if np.any(np.isnat(index)):
            raise InputError(
                f"missing time at position {int(np.flatnonzero(np.isnat(index))[0]) + 1}",
                source=path,
                field=idx,
            )
    else:
        if index.dtype.kind not in "iu" or np.any(index < 0):
            raise InputError("expected integer steps >= 0", source=path, field=idx)
        index = index.astype(np.int64)
    cells: dict[str, NDArray[np.str_]] = {}
    n_c = ds.sizes["cell"]
    for name in _CELL_COLUMNS:
        v = var(name, ("cell",), name == "cell_id")
        if v is None:
            cells[name] = np.full(n_c, "", dtype=str)
        elif v.dtype.kind not in "UO" or (
            v.dtype.kind == "O" and not all(isinstance(x, str) for x in v.tolist())
        ):
            raise InputError(f"dtype {v.dtype}; expected text", source=path, field=name)
        else:
            cells[name] = np.asarray(v.tolist(), dtype=str).reshape(n_c)
    cid = cells["cell_id"]
    if np.any(np.char.strip(cid) == ""):
        k = int(np.flatnonzero(np.char.strip(cid) == "")[0])
        raise InputError(
            f"cell {k + 1}: empty cell id; expected a non-empty text id",
            source=path,
            field="cell_id",
        )
    uniq, counts = np.unique(cid, return_counts=True)
    if np.any(counts > 1):
        raise InputError(
            f"duplicate cell id(s) {', '.join(map(repr, uniq[counts > 1][:10].tolist()))}; "
            "expected unique ids",
            source=path,
            field="cell_id",
        )
    order = np.argsort(index, kind="stable")
    index = index[order]
    if np.any(index[1:] == index[:-1]):
        k = int(np.flatnonzero(index[1:] == index[:-1])[0])
        raise InputError(
            f"duplicate {_fmt_index(idx, index[k])}; expected unique {idx} values",
            source=path,
            field=idx,
        )

    def where(k: int, shape: tuple[int, ...]) -> str:
        if len(shape) == 1:
            return _fmt_index(idx, index[k])
        t, c = divmod(k, shape[1])
        return f"{_fmt_index(idx, index[t])}, cell {str(cid[c])!r}"

    out: dict[str, NDArray[np.float64]] = {}
    specs = {
        "lit_fraction": (dims2, "in [0, 1]"),
        "cos_incidence": (dims2, "in [0, 1]"),
        "disk_fraction": ((idx,), "in [0, 1]"),
        "sun_az_deg": ((idx,), "finite or NaN"),
        "sun_el_deg": ((idx,), "finite or NaN"),
        "distance_au": ((idx,), "> 0"),
    }
    for name, (dims, rule) in specs.items():
        v = var(name, dims, name in _CELL_VALUE_COLUMNS)
        if v is None:
            a = np.full(index.shape[0], float(OPTIONAL_DEFAULTS[name]))
        else:
            if v.dtype.kind not in "fiu":
                raise InputError(f"dtype {v.dtype}; expected numbers", source=path, field=name)
            a = np.asarray(v, dtype=np.float64)[order]
        with np.errstate(invalid="ignore"):
            if rule == "in [0, 1]":
                ok = (a >= 0.0) & (a <= 1.0)
            elif rule == "> 0":
                ok = np.isfinite(a) & (a > 0.0)
            else:
                ok = ~np.isinf(a)
        k = _first(~ok.reshape(-1))
        if k is not None:
            raise InputError(
                f"{where(k, a.shape)}: {float(a.reshape(-1)[k])!r}; "
                f"expected a finite number {rule}",
                source=path,
                field=name,
            )
        out[name] = a
    meta = netcdf_metadata(ds.attrs)
    masks_meta = {k: meta.pop(k) for k in RESERVED_METADATA_KEYS if k in meta}
    table = ShadingTable(
        index_name=idx,
        index=index,
        cell_id=cid,
        panel=cells["panel"],
        string_id=cells["string_id"],
        metadata=meta,
        **out,
    )
    return table, masks_meta


def _attach_masks(
    table: ShadingTable, masks_meta: dict[str, str], path: Path, load: bool
) -> ShadingTable:
    name = masks_meta.get("masks_file")
    if not load or not name:
        return table
    if Path(name).name != name or name in ("", ".", ".."):
        raise InputError(
            f"{name!r} is not a plain file name; expected the masks sidecar beside the table",
            source=path,
            field="masks_file",
        )
    mpath = path.parent / name
    if not mpath.is_file():
        raise InputError(
            f"masks sidecar {name!r} not found beside the table; expected {mpath} "
            "(or read with load_masks=False)",
            source=path,
            field="masks_file",
        )
    masks = read_masks(mpath)
    want = masks_meta.get("masks_sha256")
    if want is not None and masks.content_hash() != want:
        raise InputError(
            f"content hash differs from the table's masks_sha256 {want[:12]}...; expected the "
            "sidecar written with this table",
            source=mpath,
            field="masks_sha256",
        )
    if masks.n_steps != table.n_steps or masks.n_cells != table.n_cells:
        raise InputError(
            f"{masks.n_steps} steps x {masks.n_cells} cells; expected {table.n_steps} x "
            f"{table.n_cells} as in the table",
            source=mpath,
            field="packed",
        )
    return table.replace(masks=masks)


_READERS: dict[str, Callable[[Path], tuple[ShadingTable, dict[str, str]]]] = {
    ".parquet": _read_parquet,
    ".csv": _read_csv,
    ".nc": _read_nc,
}


def read_shading_table(path: str | os.PathLike[str], *, load_masks: bool = True) -> ShadingTable:
    """Read a shading table by the file extension.

    Reads what :func:`write_shading_table` writes, and long-form CSV or
    Parquet tables from other tools (one row per (step, cell), any row order,
    extra columns ignored):

    * required: ``time_utc`` (ISO 8601 text or timestamps, UTC; naive text
      is taken as UTC) **or** ``step`` (integer >= 0), ``cell_id``,
      ``lit_fraction`` and ``cos_incidence`` (numbers in [0, 1]);
    * optional, with defaults :data:`OPTIONAL_DEFAULTS`: ``panel`` and
      ``string_id`` (``""``, unknown), ``disk_fraction`` (1.0),
      ``distance_au`` (1.0), ``sun_az_deg`` and ``sun_el_deg`` (NaN, unknown;
      an empty field is NaN too). Per-step columns must be equal for all
      cells of a step, and ``panel``/``string_id`` equal for all steps of a cell.

    Steps come out sorted; cells in the order of their first row.

    Parameters
    ----------
    path : path-like
        ``.parquet``, ``.csv`` (metadata from the optional sidecar
        ``PATH + ".meta.json"``) or ``.nc``.
    load_masks : bool
        Load the masks sidecar named by the metadata (``masks_file``), if any.

    Returns
    -------
    ShadingTable
        Without the reserved metadata keys ``masks_file``/``masks_sha256``.

    Raises
    ------
    InputError
        Naming the file and the column/field: missing file, unknown extension,
        unreadable file, missing required columns, non-numeric, non-finite or
        out-of-range values (first bad row), duplicate (step, cell) rows, an
        incomplete grid, per-step values that differ between the cells of a
        step, bad metadata, a missing or mismatched masks sidecar.
    """
    path = Path(path)
    suffix = _suffix_or_error(path, path)
    if not path.is_file():
        raise InputError(f"file not found; expected a shading table ({suffix})", source=path)
    table, masks_meta = _READERS[suffix](path)
    return _attach_masks(table, masks_meta, path, load_masks)
