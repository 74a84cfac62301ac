"""Shading tables (time x cell) and per-cell sun masks: the data model.

A :class:`ShadingTable` holds, for every time step and every PV cell, the lit
fraction of the cell and the cosine of the sun's incidence angle on it, plus
per-step sun quantities (fraction of the solar disk above the horizon, sun
azimuth and elevation in the lander body frame, sun distance) and string
metadata (input hashes, method, resolution, ...). Time is the leading axis:
per-cell arrays are ``(n_t, n_cells)``.

Optional :class:`CellMasks` keep the boolean sun mask of every sample of every
cell, bit-packed, for the 3D player and for re-aggregation.

Files (Parquet, CSV, NetCDF, the masks' ``.npz``) are read and written by
:mod:`lusee_geom.table_io`.
"""

from __future__ import annotations

import hashlib
import math
import os
import types
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .errors import InputError

if TYPE_CHECKING:
    import pandas as pd
    import xarray as xr

    from .layout import Layout

__all__ = [
    "INDEX_NAMES",
    "MASKS_SUFFIX",
    "META_SUFFIX",
    "OPTIONAL_DEFAULTS",
    "PARQUET_METADATA_KEY",
    "RESERVED_METADATA_KEYS",
    "TABLE_SUFFIXES",
    "CellMasks",
    "ShadingTable",
    "long_columns",
    "masks_path_for",
    "meta_path_for",
]

#: Allowed names of the index (the leading axis): ephemeris time or sun-CSV row.
INDEX_NAMES: tuple[str, ...] = ("time_utc", "step")
#: File extensions of :func:`~lusee_geom.table_io.write_shading_table` and
#: :func:`~lusee_geom.table_io.read_shading_table`.
TABLE_SUFFIXES: tuple[str, ...] = (".parquet", ".csv", ".nc")
#: Suffix (replacing the table's) of the masks sidecar.
MASKS_SUFFIX: str = ".masks.npz"
#: Suffix (appended to the CSV path) of the CSV metadata sidecar.
META_SUFFIX: str = ".meta.json"
#: Key of the JSON-encoded metadata in the Parquet (Arrow) schema metadata.
PARQUET_METADATA_KEY: bytes = b"lusee"
#: Metadata keys written by :func:`~lusee_geom.table_io.write_shading_table`, removed on read.
RESERVED_METADATA_KEYS: tuple[str, ...] = ("masks_file", "masks_sha256")

_CELL_COLUMNS = ("cell_id", "panel", "string_id")
_CELL_VALUE_COLUMNS = ("lit_fraction", "cos_incidence")
_STEP_COLUMNS = ("disk_fraction", "sun_az_deg", "sun_el_deg", "distance_au")
_REQUIRED_VALUE_COLUMNS = ("cell_id", *_CELL_VALUE_COLUMNS)

#: Defaults of the optional long-form columns when another tool's table lacks them.
OPTIONAL_DEFAULTS: Mapping[str, Any] = types.MappingProxyType(
    {
        "panel": "",
        "string_id": "",
        "disk_fraction": 1.0,
        "sun_az_deg": math.nan,
        "sun_el_deg": math.nan,
        "distance_au": 1.0,
    }
)

_MASKS_FORMAT = "lusee-cell-masks"
_MASKS_VERSION = 1
_MASKS_KEYS = ("format", "version", "shapes", "offsets", "packed", "resolution_mm")

_VAR_ATTRS: dict[str, dict[str, str]] = {
    "lit_fraction": {"units": "1", "long_name": "lit fraction of the cell area"},
    "cos_incidence": {
        "units": "1",
        "long_name": "cosine of the sun incidence angle on the cell (0 when behind)",
    },
    "disk_fraction": {"units": "1", "long_name": "fraction of the solar disk above the horizon"},
    "sun_az_deg": {"units": "degree", "long_name": "sun azimuth in the lander body frame"},
    "sun_el_deg": {"units": "degree", "long_name": "sun elevation in the lander body frame"},
    "distance_au": {"units": "au", "long_name": "sun distance"},
    "beam_fraction": {
        "units": "1",
        "long_name": "direct-beam fraction on the cell: disk_fraction x lit_fraction x "
        "cos_incidence (0 whenever the sun is below the horizon or behind the cell)",
    },
}

#: Attributes of the index coordinate (CF: ``long_name``; the time's units are its encoding).
_INDEX_ATTRS: dict[str, dict[str, str]] = {
    "time_utc": {"long_name": "time (UTC)"},
    "step": {"units": "1", "long_name": "step number (body-frame sun directions given)"},
}
#: Attributes of the per-cell text coordinates.
_CELL_ATTRS: dict[str, dict[str, str]] = {
    "cell_id": {"long_name": "PV cell id", "cf_role": "timeseries_id"},
    "panel": {"long_name": "panel of the cell"},
    "string_id": {"long_name": "series string of the cell"},
}

#: Columns written for other tools and never read back (computed from the others).
_DERIVED_CELL_COLUMNS = ("beam_fraction",)


def long_columns(index_name: str) -> tuple[str, ...]:
    """Columns of the long form, in order, for an index named ``index_name``."""
    return (
        index_name,
        *_CELL_COLUMNS,
        *_CELL_VALUE_COLUMNS,
        *_DERIVED_CELL_COLUMNS,
        *_STEP_COLUMNS,
    )


def masks_path_for(path: str | os.PathLike[str]) -> Path:
    """The masks sidecar of a table file: suffix replaced by ``.masks.npz``."""
    return Path(path).with_suffix(MASKS_SUFFIX)


def meta_path_for(path: str | os.PathLike[str]) -> Path:
    """The metadata sidecar of a CSV table: ``PATH + ".meta.json"``."""
    p = Path(path)
    return p.with_name(p.name + META_SUFFIX)


def _readonly(a: NDArray[Any]) -> NDArray[Any]:
    a.setflags(write=False)
    return a


# =============================================================== cell masks
_POPCOUNT_LUT = np.array([bin(i).count("1") for i in range(256)], dtype=np.uint8)


def _popcount(a: NDArray[np.uint8]) -> NDArray[np.uint8]:
    if hasattr(np, "bitwise_count"):  # numpy >= 2.0
        return np.bitwise_count(a)
    return _POPCOUNT_LUT[a]  # pragma: no cover - numpy 1.26


def _low_bits_popcount(byte: NDArray[np.uint8], nbits: NDArray[np.int64]) -> NDArray[np.int64]:
    """Set bits among the lowest ``nbits`` bits (bitorder little: the first samples)."""
    mask = ((np.int64(1) << nbits) - 1).astype(np.uint8)
    return _popcount(byte & mask).astype(np.int64)


def _int_array(values: Any, name: str) -> NDArray[np.int64]:
    arr = np.asarray(values)
    if arr.size == 0:
        return np.zeros(arr.shape, dtype=np.int64)
    if arr.dtype.kind not in "iu":
        raise ValueError(f"{name}: expected integers, got dtype {arr.dtype}")
    return arr.astype(np.int64)


@dataclass(frozen=True, eq=False)
class CellMasks:
    """Per-cell boolean sun masks (True = sunlit sample), bit-packed.

    Cell ``i`` has a grid of ``shapes[i] = (n_v, n_u)`` samples (rows along the
    cell's ``v`` axis, columns along ``u``), one sample in each of the
    ``n_u x n_v`` equal sub-rectangles of the cell, so each sample stands for
    an equal area and can be drawn as a pixel; the exact position inside its
    sub-rectangle is given by :func:`lusee_geom.shading.sample_uv`. Its samples
    are the slice
    ``offsets[i]:offsets[i + 1]`` of the flat per-step sample vector, in C
    order of ``(n_v, n_u)``.

    Parameters
    ----------
    shapes : (n_cells, 2) int64
        ``(n_v, n_u)`` per cell, each >= 1.
    offsets : (n_cells + 1,) int64
        ``[0, cumsum(n_v * n_u)]``; ``offsets[-1]`` is ``n_samples``.
    packed : (n_t, ceil(n_samples / 8)) uint8
        ``numpy.packbits(flat, axis=1, bitorder="little")`` of the
        ``(n_t, n_samples)`` bool samples; padding bits are 0.
    resolution_mm : float [mm]
        Nominal sample spacing the masks were computed at.

    Notes
    -----
    Arrays are copied and made read-only. Build from booleans with
    :meth:`from_bool`. Invalid arguments raise ``ValueError`` (a programming
    error; files are checked by :func:`~lusee_geom.table_io.read_masks`).
    """

    shapes: NDArray[np.int64]
    offsets: NDArray[np.int64]
    packed: NDArray[np.uint8]
    resolution_mm: float

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        shapes = _int_array(self.shapes, "shapes")
        if shapes.size == 0:
            shapes = shapes.reshape(0, 2)
        if shapes.ndim != 2 or shapes.shape[1] != 2:
            raise ValueError(f"shapes: expected shape (n_cells, 2), got {shapes.shape}")
        if np.any(shapes < 1):
            raise ValueError("shapes: expected at least one sample along each cell axis")
        sizes = shapes[:, 0] * shapes[:, 1]
        expected = np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64)
        offsets = _int_array(self.offsets, "offsets").reshape(-1)
        if not np.array_equal(offsets, expected):
            raise ValueError("offsets: expected [0, cumsum(n_v * n_u)] of shapes")
        n = int(expected[-1])
        n_bytes = -(-n // 8)
        packed = np.asarray(self.packed)
        if packed.dtype != np.uint8:
            raise ValueError(f"packed: expected dtype uint8, got {packed.dtype}")
        if packed.size == 0:
            packed = packed.reshape(-1, n_bytes) if n_bytes else packed.reshape(-1, 0)
        if packed.ndim != 2 or packed.shape[1] != n_bytes:
            raise ValueError(f"packed: expected shape (n_t, {n_bytes}), got {packed.shape}")
        if n % 8 and packed.shape[0] and np.any(packed[:, -1] >> (n % 8)):
            raise ValueError("packed: padding bits after the last sample must be 0")
        res = float(self.resolution_mm)
        if not (math.isfinite(res) and res > 0):
            raise ValueError(f"resolution_mm: expected a positive number, got {res!r}")
        set_(self, "shapes", _readonly(shapes.copy()))
        set_(self, "offsets", _readonly(offsets.copy()))
        set_(self, "packed", _readonly(np.array(packed, dtype=np.uint8, order="C")))
        set_(self, "resolution_mm", res)

    # ---------------------------------------------------------- builders
    @classmethod
    def from_bool(cls, flat: ArrayLike, shapes: ArrayLike, resolution_mm: float) -> CellMasks:
        """Pack boolean samples.

        Parameters
        ----------
        flat : (n_t, n_samples) bool
            True = sunlit sample; cells one after the other (see the class).
        shapes : (n_cells, 2) int
            ``(n_v, n_u)`` per cell.
        resolution_mm : float [mm]

        Returns
        -------
        CellMasks
        """
        flat = np.asarray(flat)
        if flat.dtype != np.bool_:
            raise ValueError(f"flat: expected dtype bool, got {flat.dtype}")
        if flat.ndim != 2:
            raise ValueError(f"flat: expected shape (n_t, n_samples), got {flat.shape}")
        shapes_arr = _int_array(shapes, "shapes").reshape(-1, 2)
        sizes = shapes_arr[:, 0] * shapes_arr[:, 1]
        n = int(sizes.sum())
        if flat.shape[1] != n:
            raise ValueError(
                f"flat: expected {n} samples per step (from shapes), got {flat.shape[1]}"
            )
        offsets = np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64)
        packed = np.packbits(flat, axis=1, bitorder="little")
        return cls(shapes_arr, offsets, packed, resolution_mm)

    # ---------------------------------------------------------- shape
    @property
    def n_steps(self) -> int:
        """Number of time steps ``n_t``."""
        return int(self.packed.shape[0])

    @property
    def n_cells(self) -> int:
        """Number of cells."""
        return int(self.shapes.shape[0])

    @property
    def n_samples(self) -> int:
        """Samples per step, all cells (``offsets[-1]``)."""
        return int(self.offsets[-1])

    @property
    def sizes(self) -> NDArray[np.int64]:
        """(n_cells,) int64: samples per cell (``n_v * n_u``)."""
        return self.shapes[:, 0] * self.shapes[:, 1]

    # ---------------------------------------------------------- access
    def step_flat(self, t: int) -> NDArray[np.bool_]:
        """(n_samples,) bool: all samples of step ``t``."""
        bits = np.unpackbits(self.packed[t], count=self.n_samples, bitorder="little")
        return bits.view(np.bool_)

    def cell_mask(self, t: int, i: int) -> NDArray[np.bool_]:
        """(n_v, n_u) bool: the mask of cell ``i`` at step ``t`` (rows along v)."""
        if not -self.n_cells <= i < self.n_cells:
            raise IndexError(f"cell index {i} out of range for {self.n_cells} cells")
        i %= self.n_cells
        a, b = int(self.offsets[i]), int(self.offsets[i + 1])
        b0, b1 = a // 8, -(-b // 8)
        bits = np.unpackbits(self.packed[t, b0:b1], bitorder="little")[a - 8 * b0 : b - 8 * b0]
        return bits.view(np.bool_).reshape(tuple(self.shapes[i]))

    def lit_fraction(self) -> NDArray[np.float64]:
        """(n_t, n_cells) float: fraction of each cell's samples that are lit.

        Vectorised on byte popcounts (``np.add.reduceat`` over whole bytes,
        corrected for the cells' partial first and last bytes); nothing is
        unpacked.
        """
        n_t, n_c = self.n_steps, self.n_cells
        if n_c == 0 or n_t == 0:
            return np.zeros((n_t, n_c))
        start = self.offsets[:-1]
        stop = self.offsets[1:]
        b0, r0 = start // 8, start % 8
        b1, r1 = stop // 8, stop % 8
        counts = np.add.reduceat(_popcount(self.packed), b0, axis=1, dtype=np.int64)
        # reduceat sums [b0[i], b0[i + 1]) = [b0[i], b1[i]) for i < last, and
        # [b0[-1], n_bytes) for the last cell, which already holds its partial
        # last byte (padding bits are 0). An empty range yields one element: zero it.
        inner = np.ones(n_c, dtype=bool)
        inner[:-1] = b1[:-1] > b0[:-1]
        counts *= inner
        counts -= _low_bits_popcount(self.packed[:, b0], r0)
        if n_c > 1:
            counts[:, :-1] += _low_bits_popcount(self.packed[:, b1[:-1]], r1[:-1])
        return counts / self.sizes

    def take(self, order: ArrayLike) -> CellMasks:
        """Masks of the cells ``order`` (a permutation or subset of cell indices).

        Parameters
        ----------
        order : (k,) int
            Cell indices, in the new order.

        Returns
        -------
        CellMasks
        """
        order = np.asarray(order, dtype=np.intp).reshape(-1)
        if order.size == self.n_cells and np.array_equal(order, np.arange(self.n_cells)):
            return self
        shapes = self.shapes[order]
        sizes = shapes[:, 0] * shapes[:, 1]
        new_off = np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64)
        # flat sample index in the old vector of every sample of the new one
        gather = np.repeat(self.offsets[order] - new_off[:-1], sizes) + np.arange(new_off[-1])
        n_new_bytes = -(-int(new_off[-1]) // 8)
        packed = np.empty((self.n_steps, n_new_bytes), dtype=np.uint8)
        chunk = max(1, 2**25 // max(self.n_samples, 1))
        for t0 in range(0, self.n_steps, chunk):
            bits = np.unpackbits(
                self.packed[t0 : t0 + chunk], axis=1, count=self.n_samples, bitorder="little"
            )
            packed[t0 : t0 + chunk] = np.packbits(bits[:, gather], axis=1, bitorder="little")
        return CellMasks(shapes, new_off, packed, self.resolution_mm)

    def content_hash(self) -> str:
        """SHA-256 (hex) of shapes, offsets, packed bits and resolution."""
        h = hashlib.sha256()
        h.update(f"{_MASKS_FORMAT}:{_MASKS_VERSION}:{self.resolution_mm!r}:".encode())
        h.update(f"{self.shapes.shape}:{self.packed.shape}:".encode())
        for a in (self.shapes, self.offsets, self.packed):
            h.update(np.ascontiguousarray(a).astype(a.dtype.newbyteorder("<")).tobytes())
        return h.hexdigest()

    # ---------------------------------------------------------- equality
    def __eq__(self, other: object) -> bool:
        if not isinstance(other, CellMasks):
            return NotImplemented
        return (
            self.resolution_mm == other.resolution_mm
            and np.array_equal(self.shapes, other.shapes)
            and np.array_equal(self.offsets, other.offsets)
            and np.array_equal(self.packed, other.packed)
        )

    __hash__ = None  # type: ignore[assignment]

    def __repr__(self) -> str:
        return (
            f"CellMasks({self.n_steps} steps, {self.n_cells} cells, {self.n_samples} samples, "
            f"{self.resolution_mm:g} mm)"
        )


def _fmt_index(index_name: str, value: Any) -> str:
    if index_name == "time_utc":
        return f"time_utc {np.datetime_as_string(np.datetime64(value, 'ns'))}Z"
    return f"step {int(value)}"


@dataclass(frozen=True, eq=False)
class ShadingTable:
    """Per-step, per-cell shading of a PV layout: the shading computation's result.

    Parameters
    ----------
    index_name : {"time_utc", "step"}
        ``"time_utc"`` for an ephemeris time grid, ``"step"`` for the 0-based
        row of a ``--sun-csv`` input.
    index : (n_t,) datetime64[ns] (UTC, naive) or int64
        Strictly increasing; steps >= 0.
    cell_id, panel, string_id : (n_cells,) str
        Cell ids (unique, non-empty), panel and string of each cell (``""``
        means unknown, e.g. a table from another tool without those columns).
    lit_fraction : (n_t, n_cells) float64, in [0, 1]
        Lit fraction of each cell's area.
    cos_incidence : (n_t, n_cells) float64, in [0, 1]
        Cosine of the sun's incidence angle on the cell (0 with the sun behind).
    disk_fraction : (n_t,) float64, in [0, 1]
        Fraction of the solar disk above the horizon (1.0 for sun-CSV input).
    sun_az_deg, sun_el_deg : (n_t,) float64 [deg]
        Sun direction in the lander BODY frame (azimuth from +y toward +x,
        elevation above the x-y plane); NaN when unknown.
    distance_au : (n_t,) float64 [au]
        Sun distance, > 0 (1.0 when unknown, e.g. sun-CSV input).
    metadata : mapping of str to str, optional
        E.g. ``geometry_hash``, ``layout_hash``, ``sun_hash``, ``method``,
        ``resolution_mm``, ``sun_disk``, ``lusee_version``, ``scenario``,
        ``turntable_deg``, ``yaw_deg``, ``pitch_deg``, ``roll_deg``. Values
        must be strings; the keys :data:`RESERVED_METADATA_KEYS` are not
        allowed (the writer adds them).
    masks : CellMasks, optional
        Sample masks with ``n_steps`` and ``n_cells`` of this table.

    Notes
    -----
    Arrays are copied and made read-only; ``metadata`` becomes a read-only
    mapping. Inconsistent arguments raise ``ValueError`` (a programming error;
    files are checked by :func:`~lusee_geom.table_io.read_shading_table`). Equality compares all
    arrays (NaN equal to NaN), the metadata and the masks.
    """

    index_name: str
    index: NDArray[Any]
    cell_id: NDArray[np.str_]
    panel: NDArray[np.str_]
    string_id: NDArray[np.str_]
    lit_fraction: NDArray[np.float64]
    cos_incidence: NDArray[np.float64]
    disk_fraction: NDArray[np.float64]
    sun_az_deg: NDArray[np.float64]
    sun_el_deg: NDArray[np.float64]
    distance_au: NDArray[np.float64]
    metadata: Mapping[str, str] = field(default_factory=dict)
    masks: CellMasks | None = None

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        if self.index_name not in INDEX_NAMES:
            raise ValueError(f"index_name: expected one of {INDEX_NAMES}, got {self.index_name!r}")
        index = np.asarray(self.index)
        if index.ndim != 1 or index.shape[0] < 1:
            raise ValueError(f"index: expected shape (n_t,) with n_t >= 1, got {index.shape}")
        if self.index_name == "time_utc":
            if index.dtype.kind != "M":
                raise ValueError(f"index: expected datetime64 for time_utc, got {index.dtype}")
            index = index.astype("datetime64[ns]")
            if np.any(np.isnat(index)):
                raise ValueError("index: NaT in time_utc")
        else:
            if index.dtype.kind not in "iu":
                raise ValueError(f"index: expected integers for step, got {index.dtype}")
            index = index.astype(np.int64)
            if np.any(index < 0):
                raise ValueError("index: steps must be >= 0")
        if index.shape[0] > 1 and not np.all(index[1:] > index[:-1]):
            raise ValueError("index: expected strictly increasing values")
        n_t = index.shape[0]
        set_(self, "index", _readonly(index.copy()))

        ids = {}
        for name in _CELL_COLUMNS:
            arr = np.asarray(getattr(self, name))
            if arr.dtype.kind != "U":
                raise ValueError(f"{name}: expected a numpy str array, got dtype {arr.dtype}")
            if arr.ndim != 1:
                raise ValueError(f"{name}: expected shape (n_cells,), got {arr.shape}")
            ids[name] = arr
        n_c = ids["cell_id"].shape[0]
        if n_c < 1:
            raise ValueError("cell_id: expected at least one cell")
        for name, arr in ids.items():
            if arr.shape[0] != n_c:
                raise ValueError(f"{name}: expected {n_c} values, got {arr.shape[0]}")
            set_(self, name, _readonly(arr.copy()))
        if np.unique(ids["cell_id"]).shape[0] != n_c:
            raise ValueError("cell_id: ids must be unique")
        if np.any(ids["cell_id"] == ""):
            raise ValueError("cell_id: ids must be non-empty")

        def floats(name: str, shape: tuple[int, ...]) -> NDArray[np.float64]:
            arr = np.asarray(getattr(self, name))
            if arr.dtype.kind not in "fiu":
                raise ValueError(f"{name}: expected numbers, got dtype {arr.dtype}")
            arr = np.array(arr, dtype=np.float64)
            if arr.shape != shape:
                raise ValueError(f"{name}: expected shape {shape}, got {arr.shape}")
            set_(self, name, _readonly(arr))
            return arr

        for name in _CELL_VALUE_COLUMNS:
            a = floats(name, (n_t, n_c))
            if not np.all((a >= 0.0) & (a <= 1.0)):  # also rejects NaN
                raise ValueError(f"{name}: expected finite values in [0, 1]")
        a = floats("disk_fraction", (n_t,))
        if not np.all((a >= 0.0) & (a <= 1.0)):
            raise ValueError("disk_fraction: expected finite values in [0, 1]")
        for name in ("sun_az_deg", "sun_el_deg"):
            a = floats(name, (n_t,))
            if np.any(np.isinf(a)):
                raise ValueError(f"{name}: expected finite values or NaN (unknown)")
        a = floats("distance_au", (n_t,))
        if not np.all(np.isfinite(a) & (a > 0.0)):
            raise ValueError("distance_au: expected finite values > 0")

        if not isinstance(self.metadata, Mapping):
            raise ValueError(f"metadata: expected a mapping, got {type(self.metadata).__name__}")
        meta = dict(self.metadata)
        for k, v in meta.items():
            if not isinstance(k, str) or not isinstance(v, str):
                raise ValueError(
                    f"metadata: expected str keys and values, got {k!r}: {v!r} "
                    "(convert numbers with str())"
                )
            if k in RESERVED_METADATA_KEYS:
                raise ValueError(f"metadata: key {k!r} is reserved for the file writer")
        set_(self, "metadata", types.MappingProxyType(meta))

        if self.masks is not None:
            if not isinstance(self.masks, CellMasks):
                raise ValueError(f"masks: expected CellMasks, got {type(self.masks).__name__}")
            if self.masks.n_steps != n_t or self.masks.n_cells != n_c:
                raise ValueError(
                    f"masks: expected {n_t} steps x {n_c} cells, got "
                    f"{self.masks.n_steps} x {self.masks.n_cells}"
                )

    # ------------------------------------------------------------ shape
    @property
    def n_steps(self) -> int:
        """Number of time steps ``n_t``."""
        return int(self.index.shape[0])

    @property
    def n_cells(self) -> int:
        """Number of cells."""
        return int(self.cell_id.shape[0])

    def __repr__(self) -> str:
        masks = f", masks {self.masks.n_samples} samples/step" if self.masks is not None else ""
        return (
            f"ShadingTable({self.n_steps} {self.index_name} x {self.n_cells} cells, "
            f"{len(self.metadata)} metadata keys{masks})"
        )

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, ShadingTable):
            return NotImplemented
        if self.index_name != other.index_name or dict(self.metadata) != dict(other.metadata):
            return False
        for name in ("index", *_CELL_COLUMNS):
            if not np.array_equal(getattr(self, name), getattr(other, name)):
                return False
        for name in (*_CELL_VALUE_COLUMNS, *_STEP_COLUMNS):
            if not np.array_equal(getattr(self, name), getattr(other, name), equal_nan=True):
                return False
        return self.masks == other.masks

    __hash__ = None  # type: ignore[assignment]

    def replace(self, **changes: Any) -> ShadingTable:
        """A copy with some fields replaced (``dataclasses.replace``)."""
        import dataclasses

        return dataclasses.replace(self, **changes)

    # ------------------------------------------------------------ views
    def _long_arrays(self) -> dict[str, NDArray[Any]]:
        n_t, n_c = self.n_steps, self.n_cells
        out: dict[str, NDArray[Any]] = {self.index_name: np.repeat(self.index, n_c)}
        for name in _CELL_COLUMNS:
            out[name] = np.tile(getattr(self, name), n_t)
        for name in (*_CELL_VALUE_COLUMNS, *_DERIVED_CELL_COLUMNS):
            out[name] = getattr(self, name).reshape(-1)
        for name in _STEP_COLUMNS:
            out[name] = np.repeat(getattr(self, name), n_c)
        return out

    def to_long_frame(self) -> pd.DataFrame:
        """The long form: one row per (step, cell), time-major.

        Returns
        -------
        pandas.DataFrame
            Columns :func:`long_columns` ``(index_name)``: ``time_utc``
            (datetime64[ns], UTC, naive) or ``step`` (int64), ``cell_id``,
            ``panel``, ``string_id``, ``lit_fraction``, ``cos_incidence``,
            ``beam_fraction``, ``disk_fraction``, ``sun_az_deg`` [deg], ``sun_el_deg`` [deg],
            ``distance_au`` [au]; ``n_t * n_cells`` rows, row ``t * n_cells + i``
            for step ``t`` and cell ``i``.
        """
        import pandas as pd

        return pd.DataFrame(self._long_arrays())

    @property
    def beam_fraction(self) -> NDArray[np.float64]:
        """(n_t, n_cells) direct-beam fraction on each cell [-]: ``disk_fraction x
        lit_fraction x max(cos_incidence, 0)``, 0 whenever the sun is below the horizon
        or behind the cell, so a model fed from it never gets night power. Written to
        every table file (never read back: it is derived)."""
        cos = np.clip(self.cos_incidence, 0.0, 1.0)
        return np.asarray(self.disk_fraction)[:, None] * self.lit_fraction * cos

    def to_dataset(self) -> xr.Dataset:
        """The table as an xarray Dataset.

        Returns
        -------
        xarray.Dataset
            Dims ``(index_name, "cell")``; coordinate ``index_name`` on the
            first, ``cell_id``, ``panel``, ``string_id`` on ``"cell"``;
            variables ``lit_fraction``, ``cos_incidence`` and ``beam_fraction``
            ``(index_name, "cell")``, ``disk_fraction``, ``sun_az_deg``,
            ``sun_el_deg``, ``distance_au`` ``(index_name,)`` (with ``units``
            and ``long_name`` attributes); the metadata as global attributes.
        """
        import xarray as xr

        idx = self.index_name
        data_vars: dict[str, Any] = {}
        for name in (*_CELL_VALUE_COLUMNS, *_DERIVED_CELL_COLUMNS):
            data_vars[name] = ((idx, "cell"), np.array(getattr(self, name)), _VAR_ATTRS[name])
        for name in _STEP_COLUMNS:
            data_vars[name] = ((idx,), np.array(getattr(self, name)), _VAR_ATTRS[name])
        coords: dict[str, Any] = {idx: ((idx,), np.array(self.index), _INDEX_ATTRS[idx])}
        for name in _CELL_COLUMNS:
            coords[name] = ("cell", np.array(getattr(self, name)), _CELL_ATTRS[name])
        return xr.Dataset(data_vars, coords=coords, attrs=dict(self.metadata))

    # ------------------------------------------------------------ layout
    def check_matches(self, layout: Layout, source: str | os.PathLike[str] | None = None) -> None:
        """Check that the table has the layout's cells (any order), panels and strings.

        A table ``panel`` or ``string_id`` of ``""`` (unknown) matches anything.

        Parameters
        ----------
        layout : lusee_geom.layout.Layout
        source : str or path-like, optional
            Where the table came from, named in the error.

        Raises
        ------
        InputError
            Field ``cell_id``: ids missing from the table or extra in it (both
            listed); field ``panel`` / ``string_id``: a cell on a different
            panel or string than in the layout.
        """
        lay_name = f"layout {layout.source}" if getattr(layout, "source", None) else "the layout"
        t_ids = self.cell_id.tolist()
        l_ids = [str(c) for c in layout.cell_id.tolist()]
        t_set, l_set = set(t_ids), set(l_ids)
        missing = [c for c in l_ids if c not in t_set]
        extra = [c for c in t_ids if c not in l_set]
        if missing or extra:
            parts = []
            if missing:
                parts.append(f"missing {_id_list(missing)} (in {lay_name}, not in the table)")
            if extra:
                parts.append(f"extra {_id_list(extra)} (in the table, not in {lay_name})")
            raise InputError(
                "cell ids differ from the layout: "
                + "; ".join(parts)
                + f"; expected the {len(l_ids)} cells of {lay_name}",
                source=source,
                field="cell_id",
            )
        pos = {c: i for i, c in enumerate(t_ids)}
        order = np.array([pos[c] for c in l_ids], dtype=np.intp)
        for name in ("panel", "string_id"):
            mine = getattr(self, name)[order]
            theirs = np.asarray(getattr(layout, name)).astype(str)
            bad = np.flatnonzero((mine != theirs) & (mine != ""))
            if bad.size:
                desc = ", ".join(
                    f"{l_ids[k]!r}: {mine[k]!r} (layout {theirs[k]!r})" for k in bad[:5]
                )
                more = f" (+{bad.size - 5} more)" if bad.size > 5 else ""
                raise InputError(
                    f"{bad.size} cell(s) with a different {name} than in {lay_name}: "
                    f"{desc}{more}; expected the layout's {name} of every cell",
                    source=source,
                    field=name,
                )

    def reordered_to(
        self, layout: Layout, source: str | os.PathLike[str] | None = None
    ) -> ShadingTable:
        """The table with its cells in the layout's order (masks too).

        Panel and string of every cell are taken from the layout (which fills
        unknown ``""`` values).

        Parameters
        ----------
        layout : lusee_geom.layout.Layout
        source : str or path-like, optional
            Named in the error of :meth:`check_matches`.

        Returns
        -------
        ShadingTable
        """
        self.check_matches(layout, source=source)
        pos = {c: i for i, c in enumerate(self.cell_id.tolist())}
        order = np.array([pos[str(c)] for c in layout.cell_id.tolist()], dtype=np.intp)
        panel = np.asarray(layout.panel).astype(str)
        string_id = np.asarray(layout.string_id).astype(str)
        if (
            np.array_equal(order, np.arange(self.n_cells))
            and np.array_equal(panel, self.panel)
            and np.array_equal(string_id, self.string_id)
        ):
            return self
        return self.replace(
            cell_id=self.cell_id[order],
            panel=panel,
            string_id=string_id,
            lit_fraction=self.lit_fraction[:, order],
            cos_incidence=self.cos_incidence[:, order],
            masks=None if self.masks is None else self.masks.take(order),
        )


def _id_list(ids: list[str], limit: int = 10) -> str:
    shown = ", ".join(repr(c) for c in ids[:limit])
    more = f" (+{len(ids) - limit} more)" if len(ids) > limit else ""
    return f"{len(ids)} cell(s) {shown}{more}"


# ================================================================= writing
