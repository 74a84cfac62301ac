"""PV cell layouts: rectangular cells grouped in series strings, with validation.

A :class:`Layout` is an immutable set of flat rectangular cells in the lander
body frame B (origin at the centre of the enclosure's top face, +x East,
+y North, +z up; metres). Every per-cell array has the cell axis leading.
Each cell is a rectangle with centre ``center_m``, in-plane unit axes ``u``
(along the width) and ``v`` (along the height), and its sun side on
``normal = u x v``. Cells belong to strings; the order in which a string's
cells appear is its series order.

Layouts come from a CSV file (:func:`read_layout`, one row per cell, columns
:data:`COLUMNS`) or from the built-in generators, all sized from
:data:`lusee_geom.dimensions.DIMENSIONS`:

* :func:`border_top_layout`: the paper's final top layout, four strings of 13
  CICs in a pinwheel around the border of the top face, with an empty margin
  around the turntable and the pattern offset from the turntable axis.
* :func:`stripes_top_layout`: the two-stripe alternative along the N and S
  edges.
* :func:`side_panels_layout`: East and West panels, vertical or tilted.
* :func:`default_layout`: top + sides, the team's areas or a side fraction of
  a fixed total area.

:data:`GENERATORS` maps generator names to these functions so a scenario file
can name one and its keyword parameters (:func:`layout_from_generator`).

:func:`validate_layout` checks a layout and raises
:class:`~lusee_geom.errors.InputError` naming the source, the column and the
row for the first kind of problem found.
"""

from __future__ import annotations

import csv
import hashlib
import inspect
import io
import math
import os
import types
import typing
from collections.abc import Callable, Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any, Literal, NamedTuple

import numpy as np
import pandas as pd
import shapely
from numpy.typing import ArrayLike, NDArray

from .dimensions import DIMENSIONS
from .errors import InputError
from .fileio import atomic_path

__all__ = [
    "CELLS_PER_STRING",
    "COLUMNS",
    "GENERATORS",
    "Layout",
    "border_top_layout",
    "default_layout",
    "layout_from_generator",
    "max_side_area_m2",
    "max_top_area_m2",
    "read_layout",
    "side_panels_layout",
    "stripes_top_layout",
    "validate_layout",
]

#: Columns of a layout CSV / :meth:`Layout.to_frame`, in canonical order.
COLUMNS: tuple[str, ...] = (
    "cell_id",
    "string_id",
    "panel",
    "cx_m",
    "cy_m",
    "cz_m",
    "ux",
    "uy",
    "uz",
    "vx",
    "vy",
    "vz",
    "width_m",
    "height_m",
)
_STR_COLUMNS = ("cell_id", "string_id", "panel")
_FLOAT_COLUMNS = COLUMNS[3:]

#: Cells per series string (*paper*: strings of 13 CICs; 13 x Vmp ~ 31 V).
CELLS_PER_STRING: int = 13

#: Tolerance on |u| = 1, |v| = 1 and u.v = 0.
UNIT_TOL: float = 1e-6
#: Two cells are on the same plane when their normals are parallel (|n1 x n2|
#: below this) and their plane offsets differ by less than this [m].
PLANE_TOL: float = 1e-6
#: Intersection area above which two coplanar cells overlap [m2].
OVERLAP_AREA_TOL_M2: float = 1e-9

# Relative slack on fit limits, so a cell exactly touching a limit fits.
_FIT_RTOL = 1e-12


def _readonly(a: NDArray[Any]) -> NDArray[Any]:
    a.setflags(write=False)
    return a


def _str_array(values: Any, name: str, source: Any) -> NDArray[np.str_]:
    items = list(np.asarray(values, dtype=object).reshape(-1)) if values is not None else []
    for i, x in enumerate(items):
        if not isinstance(x, str):
            raise InputError(
                f"row {i + 1}: {x!r} is not a string; expected a text id",
                source=source,
                field=name,
            )
    arr = np.array(items, dtype=str) if items else np.zeros(0, dtype="<U1")
    return _readonly(arr)


def _float_array(values: Any, shape: tuple[int, ...], name: str, source: Any) -> NDArray[Any]:
    try:
        arr = np.array(values, dtype=float)
    except (TypeError, ValueError) as exc:
        raise InputError(
            f"expected numbers of shape {shape}: {exc}", source=source, field=name
        ) from None
    if arr.size == 0 and len(shape) == 2:
        arr = arr.reshape(0, shape[1])
    if arr.shape != shape:
        raise InputError(
            f"expected shape {shape}, got {arr.shape}", source=source, field=name
        ) from None
    return _readonly(arr)


def _row_label(cell_ids: Sequence[str], i: int) -> str:
    cid = cell_ids[i] if i < len(cell_ids) else ""
    return f"row {i + 1} (cell_id {cid!r})"


class Layout:
    """An immutable set of rectangular PV cells grouped in series strings.

    Parameters
    ----------
    cell_id, string_id, panel : (n,) str
        Unique cell id, the series string it belongs to, and the panel name
        (built-in layouts use ``"top"``, ``"east"``, ``"west"``).
    center_m : (n, 3) float [m]
        Cell centres in the body frame.
    u, v : (n, 3) float
        Unit vectors along the cell's width and height; ``u x v`` is the
        sun-side normal.
    width_m, height_m : (n,) float [m]
        Cell size along ``u`` and ``v``.
    string_order : sequence of str, optional
        Explicit order of the strings. Every string of the cells must be
        listed; a listed string with no cell is an error
        (:func:`validate_layout`). Default: order of first appearance.
        Not stored in CSV (the CSV order of appearance defines it there).
    source : str or path-like, optional
        Where the layout came from, used in error messages.

    Notes
    -----
    The constructor coerces types and checks shapes only; call
    :func:`validate_layout` for the geometric checks (:meth:`from_frame`,
    :func:`read_layout`, :meth:`concat` and the generators do). Arrays are
    read-only. Row numbers in messages are 1-based positions on the cell axis
    (the data row of the CSV).
    """

    __slots__ = (
        "_corners",
        "_normal",
        "_strings",
        "area_m2",
        "cell_id",
        "center_m",
        "height_m",
        "panel",
        "source",
        "string_id",
        "string_order",
        "u",
        "v",
        "width_m",
    )

    cell_id: NDArray[np.str_]
    string_id: NDArray[np.str_]
    panel: NDArray[np.str_]
    center_m: NDArray[np.float64]
    u: NDArray[np.float64]
    v: NDArray[np.float64]
    width_m: NDArray[np.float64]
    height_m: NDArray[np.float64]
    area_m2: NDArray[np.float64]
    string_order: tuple[str, ...] | None
    source: str | None

    def __init__(
        self,
        cell_id: ArrayLike,
        string_id: ArrayLike,
        panel: ArrayLike,
        center_m: ArrayLike,
        u: ArrayLike,
        v: ArrayLike,
        width_m: ArrayLike,
        height_m: ArrayLike,
        *,
        string_order: Sequence[str] | None = None,
        source: str | os.PathLike[str] | None = None,
    ) -> None:
        src = None if source is None else str(source)
        cid = _str_array(cell_id, "cell_id", src)
        n = cid.shape[0]
        sid = _str_array(string_id, "string_id", src)
        pan = _str_array(panel, "panel", src)
        for name, arr in (("string_id", sid), ("panel", pan)):
            if arr.shape[0] != n:
                raise InputError(
                    f"expected {n} values, got {arr.shape[0]}", source=src, field=name
                )
        set_ = object.__setattr__
        set_(self, "source", src)
        set_(self, "cell_id", cid)
        set_(self, "string_id", sid)
        set_(self, "panel", pan)
        set_(self, "center_m", _float_array(center_m, (n, 3), "center_m", src))
        set_(self, "u", _float_array(u, (n, 3), "u", src))
        set_(self, "v", _float_array(v, (n, 3), "v", src))
        set_(self, "width_m", _float_array(width_m, (n,), "width_m", src))
        set_(self, "height_m", _float_array(height_m, (n,), "height_m", src))
        set_(self, "area_m2", _readonly(self.width_m * self.height_m))
        order = None if string_order is None else tuple(str(s) for s in string_order)
        set_(self, "string_order", order)

        with np.errstate(invalid="ignore", divide="ignore"):
            nrm = np.cross(self.u, self.v)
            length = np.linalg.norm(nrm, axis=-1, keepdims=True)
            nrm = np.where(length > 0, nrm / np.where(length > 0, length, 1.0), nrm)
        set_(self, "_normal", _readonly(nrm))
        hu = (0.5 * self.width_m)[:, None] * self.u
        hv = (0.5 * self.height_m)[:, None] * self.v
        c = self.center_m
        corners = np.stack([c - hu - hv, c + hu - hv, c + hu + hv, c - hu + hv], axis=1)
        set_(self, "_corners", _readonly(corners))

        strings: dict[str, list[int]] = {}
        for s in order or ():
            strings.setdefault(s, [])
        for i, s in enumerate(sid.tolist()):
            strings.setdefault(s, []).append(i)
        set_(
            self,
            "_strings",
            types.MappingProxyType(
                {k: _readonly(np.array(ix, dtype=np.intp)) for k, ix in strings.items()}
            ),
        )

    def __setattr__(self, name: str, value: object) -> None:
        raise AttributeError(f"Layout is immutable (cannot set {name!r})")

    def __delattr__(self, name: str) -> None:
        raise AttributeError(f"Layout is immutable (cannot delete {name!r})")

    def __reduce__(self):  # pickles by its constructor (the instance is immutable)
        args = (self.cell_id, self.string_id, self.panel, self.center_m, self.u, self.v)
        kwargs = {"string_order": self.string_order, "source": self.source}
        return (_layout_from, ((*args, self.width_m, self.height_m), kwargs))

    def __len__(self) -> int:
        return self.n_cells

    def __repr__(self) -> str:
        areas = ", ".join(f"{k}: {a:.6g} m2" for k, a in self.area_by_panel().items())
        return f"Layout({self.n_cells} cells, {len(self._strings)} strings; {areas})"

    # ------------------------------------------------------------- derived
    @property
    def n_cells(self) -> int:
        """Number of cells."""
        return int(self.cell_id.shape[0])

    @property
    def normal(self) -> NDArray[np.float64]:
        """(n, 3) float: unit sun-side normal ``u x v`` (normalised)."""
        return self._normal

    @property
    def corners_m(self) -> NDArray[np.float64]:
        """(n, 4, 3) float [m]: corners, counter-clockwise seen from the normal side.

        Order ``c - u w/2 - v h/2``, ``c + u w/2 - v h/2``, ``c + u w/2 + v h/2``,
        ``c - u w/2 + v h/2``.
        """
        return self._corners

    @property
    def panels(self) -> tuple[str, ...]:
        """Panel names, unique, in order of first appearance."""
        return tuple(dict.fromkeys(self.panel.tolist()))

    @property
    def strings(self) -> Mapping[str, NDArray[np.intp]]:
        """Read-only mapping: string id -> (k,) cell indices in series order.

        Keys are ordered (``string_order`` if given, else first appearance);
        ``list(layout.strings)`` gives the string ids.
        """
        return self._strings

    def area_by_panel(self) -> dict[str, float]:
        """Total cell area per panel [m2], in :attr:`panels` order."""
        return {p: float(self.area_m2[self.panel == p].sum()) for p in self.panels}

    def area_by_string(self) -> dict[str, float]:
        """Total cell area per string [m2], in :attr:`strings` order."""
        return {s: float(self.area_m2[ix].sum()) for s, ix in self._strings.items()}

    # ------------------------------------------------------------- subsets
    def _take(self, index: NDArray[np.intp], *, source: str | None) -> Layout:
        present = set(self.string_id[index].tolist())
        order = None
        if self.string_order is not None:
            order = [s for s in self.string_order if s in present]
        return Layout(
            self.cell_id[index],
            self.string_id[index],
            self.panel[index],
            self.center_m[index],
            self.u[index],
            self.v[index],
            self.width_m[index],
            self.height_m[index],
            string_order=order,
            source=source,
        )

    def select(
        self, panel: str | Iterable[str] | None = None, string: str | Iterable[str] | None = None
    ) -> Layout:
        """Cells of the given panel(s) and/or string(s), in their original order.

        Parameters
        ----------
        panel : str or iterable of str, optional
        string : str or iterable of str, optional

        Returns
        -------
        Layout

        Raises
        ------
        InputError
            A named panel or string is not in the layout (field ``panel`` or
            ``string``).
        """
        mask = np.ones(self.n_cells, dtype=bool)
        for field, wanted, have, values in (
            ("panel", panel, self.panels, self.panel),
            ("string", string, tuple(self._strings), self.string_id),
        ):
            if wanted is None:
                continue
            names = [wanted] if isinstance(wanted, str) else list(wanted)
            unknown = [x for x in names if x not in have]
            if unknown:
                raise InputError(
                    f"no {field} {', '.join(map(repr, unknown))} in the layout; "
                    f"expected one of {', '.join(map(repr, have)) or '(none)'}",
                    source=self.source,
                    field=field,
                )
            mask &= np.isin(values, names)
        return self._take(np.flatnonzero(mask), source=self.source)

    def transformed(
        self, rotation: ArrayLike, translation_m: ArrayLike = (0.0, 0.0, 0.0)
    ) -> Layout:
        """Rigidly move the layout: ``x -> R x + t`` (centres), ``u -> R u``, ``v -> R v``.

        Parameters
        ----------
        rotation : (3, 3) float
            Proper rotation matrix.
        translation_m : (3,) float [m]

        Returns
        -------
        Layout
        """
        r = np.asarray(rotation, dtype=float).reshape(3, 3)
        t = np.asarray(translation_m, dtype=float).reshape(3)
        return Layout(
            self.cell_id,
            self.string_id,
            self.panel,
            self.center_m @ r.T + t,
            self.u @ r.T,
            self.v @ r.T,
            self.width_m,
            self.height_m,
            string_order=self.string_order,
        )

    @staticmethod
    def empty() -> Layout:
        """A layout with no cells."""
        return Layout([], [], [], np.zeros((0, 3)), np.zeros((0, 3)), np.zeros((0, 3)), [], [])

    @staticmethod
    def concat(*layouts: Layout) -> Layout:
        """Concatenate layouts (cells and strings in argument order), validated.

        Returns
        -------
        Layout

        Raises
        ------
        InputError
            The result is not valid (e.g. duplicate cell ids, overlapping cells).
        """
        if not layouts:
            return Layout.empty()
        order: list[str] | None = None
        if any(lay.string_order is not None for lay in layouts):
            order = []
            for lay in layouts:
                for s in lay.strings:
                    if s not in order:
                        order.append(s)
        out = Layout(
            np.concatenate([lay.cell_id for lay in layouts]),
            np.concatenate([lay.string_id for lay in layouts]),
            np.concatenate([lay.panel for lay in layouts]),
            np.concatenate([lay.center_m for lay in layouts]),
            np.concatenate([lay.u for lay in layouts]),
            np.concatenate([lay.v for lay in layouts]),
            np.concatenate([lay.width_m for lay in layouts]),
            np.concatenate([lay.height_m for lay in layouts]),
            string_order=order,
        )
        validate_layout(out)
        return out

    # ------------------------------------------------------------- I/O
    def to_frame(self) -> pd.DataFrame:
        """One row per cell, columns exactly :data:`COLUMNS`.

        Returns
        -------
        pandas.DataFrame
        """
        data: dict[str, Any] = {
            "cell_id": pd.Series(self.cell_id.tolist(), dtype=object),
            "string_id": pd.Series(self.string_id.tolist(), dtype=object),
            "panel": pd.Series(self.panel.tolist(), dtype=object),
        }
        for k, name in enumerate(("cx_m", "cy_m", "cz_m")):
            data[name] = self.center_m[:, k].copy()
        for k, name in enumerate(("ux", "uy", "uz")):
            data[name] = self.u[:, k].copy()
        for k, name in enumerate(("vx", "vy", "vz")):
            data[name] = self.v[:, k].copy()
        data["width_m"] = self.width_m.copy()
        data["height_m"] = self.height_m.copy()
        return pd.DataFrame(data, columns=list(COLUMNS))

    def csv_text(self) -> str:
        """The canonical CSV text: header, one row per cell, floats as ``repr``, LF endings."""
        buf = io.StringIO()
        writer = csv.writer(buf, lineterminator="\n", quoting=csv.QUOTE_MINIMAL)
        writer.writerow(COLUMNS)
        nums = np.concatenate(
            [self.center_m, self.u, self.v, self.width_m[:, None], self.height_m[:, None]], axis=1
        ).tolist()
        for cid, sid, pan, row in zip(
            self.cell_id.tolist(), self.string_id.tolist(), self.panel.tolist(), nums, strict=True
        ):
            writer.writerow([cid, sid, pan, *(repr(float(x)) for x in row)])
        return buf.getvalue()

    def content_hash(self) -> str:
        """SHA-256 (hex) of :meth:`csv_text` (UTF-8); equal for an exact CSV round trip."""
        return hashlib.sha256(self.csv_text().encode("utf-8")).hexdigest()

    def to_csv(self, path: str | os.PathLike[str]) -> Path:
        """Write :meth:`csv_text` to ``path`` atomically (full float precision).

        Returns
        -------
        pathlib.Path
            The written path.
        """
        with atomic_path(path) as tmp:
            tmp.write_bytes(self.csv_text().encode("utf-8"))
        return Path(path)

    @classmethod
    def from_frame(cls, df: pd.DataFrame, source: str | os.PathLike[str] | None = None) -> Layout:
        """Build and validate a layout from a table with columns :data:`COLUMNS`.

        Parameters
        ----------
        df : pandas.DataFrame
            One row per cell; columns in any order, exactly :data:`COLUMNS`.
            Numeric columns may hold numbers or numeric text.
        source : str or path-like, optional
            Named in error messages.

        Returns
        -------
        Layout

        Raises
        ------
        InputError
            Missing/unknown/duplicate columns, non-numeric or non-finite values,
            or anything :func:`validate_layout` rejects.
        """
        src = None if source is None else str(source)
        names = [str(c).strip() for c in df.columns]
        once = f"expected each of {','.join(COLUMNS)} once"
        exactly = f"expected columns exactly {','.join(COLUMNS)}"
        problems = (
            (sorted({c for c in names if names.count(c) > 1}), "duplicate", once),
            ([c for c in COLUMNS if c not in names], "missing", exactly),
            ([c for c in names if c not in COLUMNS], "unknown", exactly),
        )
        for bad, what, hint in problems:
            if bad:
                raise InputError(
                    f"{what} column(s) {', '.join(map(repr, bad))}; {hint}",
                    source=src,
                    field=bad[0],
                )
        frame = df.set_axis(names, axis=1)
        text: dict[str, list[str]] = {}
        for name in _STR_COLUMNS:
            vals = []
            for x in frame[name].tolist():
                if x is None or (isinstance(x, float) and math.isnan(x)):
                    vals.append("")
                else:
                    vals.append(str(x).strip())
            text[name] = vals
        cell_ids = text["cell_id"]
        nums: dict[str, NDArray[np.float64]] = {}
        for name in _FLOAT_COLUMNS:
            col = frame[name]
            if pd.api.types.is_numeric_dtype(col) and not pd.api.types.is_bool_dtype(col):
                nums[name] = col.to_numpy(dtype=float)
                continue
            out = np.empty(len(col))
            for i, x in enumerate(col.tolist()):
                if isinstance(x, int | float | np.number) and not isinstance(x, bool):
                    out[i] = float(x)
                    continue
                text_x = "" if x is None else str(x).strip()
                try:
                    if isinstance(x, bool):
                        raise ValueError
                    out[i] = float(text_x)
                except ValueError:
                    shown = "an empty value" if text_x == "" else repr(text_x)
                    raise InputError(
                        f"{_row_label(cell_ids, i)}: {shown} is not a number; "
                        "expected a finite float",
                        source=src,
                        field=name,
                    ) from None
            nums[name] = out
        layout = cls(
            cell_ids,
            text["string_id"],
            text["panel"],
            np.column_stack([nums["cx_m"], nums["cy_m"], nums["cz_m"]]),
            np.column_stack([nums["ux"], nums["uy"], nums["uz"]]),
            np.column_stack([nums["vx"], nums["vy"], nums["vz"]]),
            nums["width_m"],
            nums["height_m"],
            source=src,
        )
        validate_layout(layout)
        return layout


def read_layout(path: str | os.PathLike[str]) -> Layout:
    """Read and validate a layout CSV (columns :data:`COLUMNS`, one row per cell).

    Blank lines are skipped; spaces after commas are ignored; row numbers in
    messages count data rows from 1.

    Parameters
    ----------
    path : str or path-like

    Returns
    -------
    Layout

    Raises
    ------
    InputError
        File missing or unreadable, malformed CSV, or an invalid layout.
    """
    p = Path(path)
    if not p.is_file():
        raise InputError("layout file not found", source=p)
    try:
        with p.open(newline="", encoding="utf-8-sig") as fh:
            rows = [r for r in csv.reader(fh, skipinitialspace=True) if r]
    except (OSError, UnicodeDecodeError, csv.Error) as exc:
        raise InputError(f"cannot read layout CSV: {exc}", source=p) from None
    if not rows:
        raise InputError(f"empty file; expected a header {','.join(COLUMNS)}", source=p)
    header = [h.strip() for h in rows[0]]
    body = rows[1:]
    for i, r in enumerate(body):
        if len(r) != len(header):
            raise InputError(
                f"row {i + 1} has {len(r)} fields; expected {len(header)} (one per header column)",
                source=p,
                field=f"row {i + 1}",
            )
    df = pd.DataFrame(body, columns=header, dtype=object)
    return Layout.from_frame(df, source=p)


# ---------------------------------------------------------------- validation
def _overlapping_pairs(layout: Layout) -> list[tuple[int, int, float]]:
    """Pairs (i, j, area) of cells on one plane whose intersection area exceeds the tolerance."""
    n = layout.n_cells
    if n < 2:
        return []
    corners = layout.corners_m
    lo = corners.min(axis=1) - PLANE_TOL
    hi = corners.max(axis=1) + PLANE_TOL
    boxes = shapely.box(lo[:, 0], lo[:, 1], hi[:, 0], hi[:, 1])
    tree = shapely.STRtree(boxes)
    a, b = tree.query(boxes, predicate="intersects")
    keep = a < b
    a, b = a[keep], b[keep]
    keep = (lo[a, 2] <= hi[b, 2]) & (lo[b, 2] <= hi[a, 2])
    a, b = a[keep], b[keep]
    if a.size == 0:
        return []
    na, nb = layout.normal[a], layout.normal[b]
    parallel = np.linalg.norm(np.cross(na, nb), axis=-1) <= PLANE_TOL
    c = layout.center_m
    same_offset = np.abs(np.einsum("ij,ij->i", na, c[b] - c[a])) <= PLANE_TOL
    keep = parallel & same_offset
    a, b = a[keep], b[keep]
    if a.size == 0:
        return []
    # 2D coordinates in cell a's (u, v) plane, origin at a's centre
    rel = corners[b] - c[a][:, None, :]
    ub = np.einsum("kmj,kj->km", rel, layout.u[a])
    vb = np.einsum("kmj,kj->km", rel, layout.v[a])
    hw = 0.5 * layout.width_m[a][:, None]
    hh = 0.5 * layout.height_m[a][:, None]
    sa = np.array([-1.0, 1.0, 1.0, -1.0])
    sb = np.array([-1.0, -1.0, 1.0, 1.0])
    poly_a = shapely.polygons(np.stack([hw * sa, hh * sb], axis=-1))
    poly_b = shapely.polygons(np.stack([ub, vb], axis=-1))
    area = shapely.area(shapely.intersection(poly_a, poly_b))
    hit = area > OVERLAP_AREA_TOL_M2
    return [(int(i), int(j), float(s)) for i, j, s in zip(a[hit], b[hit], area[hit], strict=True)]


def _fail(message: str, source: str | None, field: str, rows: list[str]) -> None:
    shown = "; ".join(rows[:5])
    if len(rows) > 5:
        shown += f"; and {len(rows) - 5} more"
    raise InputError(f"{shown}: {message}", source=source, field=field)


def validate_layout(layout: Layout, source: str | os.PathLike[str] | None = None) -> None:
    """Check a layout; raise :class:`InputError` for the first kind of problem found.

    Checks, in order: empty or whitespace-padded ``cell_id`` / ``string_id`` /
    ``panel``; non-finite numbers; duplicate cell ids; ``|u|``, ``|v|`` not 1
    within :data:`UNIT_TOL`; ``u.v`` not 0 within :data:`UNIT_TOL`; non-positive
    width or height; ``string_order`` with duplicates, missing strings, or
    strings with no cells; cells overlapping on a common plane. Cells may be
    anywhere, facing anywhere.

    Two cells share a plane when their normals are parallel or anti-parallel
    (``|n1 x n2| <= PLANE_TOL``) and their plane offsets agree within
    :data:`PLANE_TOL` [m]; they overlap when the intersection of the two
    rectangles in that plane exceeds :data:`OVERLAP_AREA_TOL_M2` [m2]
    (touching edges are fine). Candidate pairs come from an STRtree of the
    cells' bounding boxes, so the check scales to thousands of cells.

    Parameters
    ----------
    layout : Layout
    source : str or path-like, optional
        Named in messages; default ``layout.source``.

    Raises
    ------
    InputError
        Naming the source, the column/field, the rows (1-based, with cell id)
        and what was expected.
    """
    src = str(source) if source is not None else layout.source
    ids = layout.cell_id.tolist()
    n = layout.n_cells

    for name in _STR_COLUMNS:
        values = getattr(layout, name).tolist()
        empty = [_row_label(ids, i) for i, s in enumerate(values) if s.strip() == ""]
        if empty:
            _fail(f"empty {name}; expected a non-empty text id", src, name, empty)
        padded = [_row_label(ids, i) for i, s in enumerate(values) if s != s.strip()]
        if padded:
            _fail(
                f"{name} starts or ends with whitespace; expected a trimmed id", src, name, padded
            )

    cols = {
        "cx_m": layout.center_m[:, 0],
        "cy_m": layout.center_m[:, 1],
        "cz_m": layout.center_m[:, 2],
        "ux": layout.u[:, 0],
        "uy": layout.u[:, 1],
        "uz": layout.u[:, 2],
        "vx": layout.v[:, 0],
        "vy": layout.v[:, 1],
        "vz": layout.v[:, 2],
        "width_m": layout.width_m,
        "height_m": layout.height_m,
    }
    for name, arr in cols.items():
        bad = np.flatnonzero(~np.isfinite(arr))
        if bad.size:
            rows = [f"{_row_label(ids, i)} = {arr[i]!r}" for i in bad]
            _fail("value is not finite; expected a finite number", src, name, rows)

    seen: dict[str, int] = {}
    dups = []
    for i, c in enumerate(ids):
        if c in seen:
            dups.append(f"rows {seen[c] + 1} and {i + 1} (cell_id {c!r})")
        else:
            seen[c] = i
    if dups:
        _fail("duplicate cell_id; expected unique cell ids", src, "cell_id", dups)

    for name, vec in (("u", layout.u), ("v", layout.v)):
        length = np.linalg.norm(vec, axis=-1)
        bad = np.flatnonzero(np.abs(length - 1.0) > UNIT_TOL)
        if bad.size:
            rows = [f"{_row_label(ids, i)}: |{name}| = {length[i]:.9g}" for i in bad]
            _fail(
                f"{name} is not a unit vector; expected |{name}| = 1 within {UNIT_TOL:g}",
                src,
                f"{name}x,{name}y,{name}z",
                rows,
            )
    dot = np.einsum("ij,ij->i", layout.u, layout.v)
    bad = np.flatnonzero(np.abs(dot) > UNIT_TOL)
    if bad.size:
        rows = [f"{_row_label(ids, i)}: u.v = {dot[i]:.9g}" for i in bad]
        _fail(
            f"u and v are not orthogonal; expected u.v = 0 within {UNIT_TOL:g}",
            src,
            "ux,uy,uz,vx,vy,vz",
            rows,
        )

    for name, arr in (("width_m", layout.width_m), ("height_m", layout.height_m)):
        bad = np.flatnonzero(arr <= 0)
        if bad.size:
            rows = [f"{_row_label(ids, i)} = {arr[i]!r}" for i in bad]
            _fail(f"{name} is not positive; expected a size > 0 [m]", src, name, rows)

    if layout.string_order is not None:
        order = list(layout.string_order)
        dup_s = sorted({s for s in order if order.count(s) > 1})
        if dup_s:
            raise InputError(
                f"string(s) {', '.join(map(repr, dup_s))} listed more than once; "
                "expected each string once",
                source=src,
                field="string_order",
            )
        present = set(layout.string_id.tolist())
        empty_s = [s for s in order if s not in present]
        if empty_s:
            raise InputError(
                f"string(s) {', '.join(map(repr, empty_s))} have no cells; "
                "expected every listed string to have at least one cell",
                source=src,
                field="string_order",
            )
        unlisted = [s for s in dict.fromkeys(layout.string_id.tolist()) if s not in order]
        if unlisted:
            raise InputError(
                f"string(s) {', '.join(map(repr, unlisted))} of the cells are not listed; "
                "expected string_order to list every string",
                source=src,
                field="string_order",
            )

    if n >= 2:
        pairs = _overlapping_pairs(layout)
        if pairs:
            rows = [
                f"rows {i + 1} and {j + 1} (cell_id {ids[i]!r} and {ids[j]!r}, "
                f"intersection {area:.6g} m2)"
                for i, j, area in pairs
            ]
            _fail(
                "cells overlap on a common plane; expected intersection area "
                f"<= {OVERLAP_AREA_TOL_M2:g} m2 (touching edges are fine)",
                src,
                "cx_m,cy_m,cz_m",
                rows,
            )


# ---------------------------------------------------------------- generators
def _num(value: float | None, default: float, name: str, *, positive: bool = True) -> float:
    x = default if value is None else value
    if isinstance(x, bool) or not isinstance(x, int | float | np.floating | np.integer):
        raise InputError(f"{x!r} is not a number; expected a float", field=name)
    x = float(x)
    if not math.isfinite(x) or (positive and x <= 0) or (not positive and x < 0):
        need = "> 0" if positive else ">= 0"
        raise InputError(f"{x!r} is out of range; expected a finite number {need}", field=name)
    return x


def _finite(value: float, name: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float | np.floating | np.integer):
        raise InputError(f"{value!r} is not a number; expected a float", field=name)
    if not math.isfinite(float(value)):
        raise InputError(f"{value!r} is not finite; expected a finite number", field=name)
    return float(value)


def _count(value: int | None, default: int, name: str) -> int:
    x = default if value is None else value
    if isinstance(x, bool) or not isinstance(x, int | np.integer) or x < 1:
        raise InputError(f"{x!r} is not valid; expected an integer >= 1", field=name)
    return int(x)


def _pair(
    value: Sequence[float] | None, default: Sequence[float], name: str
) -> tuple[float, float]:
    x = default if value is None else value
    try:
        a, b = (float(t) for t in x)
    except (TypeError, ValueError):
        raise InputError(
            f"{x!r} is not valid; expected two numbers (x, y) [m]", field=name
        ) from None
    if not (math.isfinite(a) and math.isfinite(b)):
        raise InputError(f"{x!r} is not finite; expected two finite numbers [m]", field=name)
    return a, b


def _top_arrays(
    centers: list[tuple[float, float]],
    sizes: list[tuple[float, float]],
    strings: list[str],
    ids: list[str],
    panel: str,
) -> Layout:
    n = len(ids)
    c = np.zeros((n, 3))
    c[:, :2] = np.asarray(centers, dtype=float).reshape(n, 2)
    size = np.asarray(sizes, dtype=float).reshape(n, 2)
    u = np.tile([1.0, 0.0, 0.0], (n, 1))
    v = np.tile([0.0, 1.0, 0.0], (n, 1))
    return Layout(ids, strings, [panel] * n, c, u, v, size[:, 0], size[:, 1])


def _border_depth_limits(
    n: int, w: float, ox: float, oy: float, hx: float, hy: float, m: float, k: float
) -> dict[str, float]:
    """Largest cell depth [m] allowed by each constraint of the pinwheel border."""
    span = n * w
    return {
        # pinwheel square of side n w + h inside the face minus the margin
        "stay on the face inside the margin": min(
            2.0 * (hx - m - abs(ox)) - span, 2.0 * (hy - m - abs(oy)) - span
        ),
        # inner hole half-side (n w - h)/2 seen from the turntable axis
        "stay outside the turntable keep-out circle": span - 2.0 * (k + max(abs(ox), abs(oy))),
    }


def _stripes_depth_limits(
    n: int, w: float, cx: float, hx: float, hy: float, m: float, k: float
) -> dict[str, float]:
    """Largest cell depth [m] allowed by each constraint of the two stripes."""
    dx = max(abs(cx) - 0.5 * n * w, 0.0)
    y_min = math.sqrt(max(k * k - dx * dx, 0.0))
    return {"stay outside the turntable keep-out circle": 0.5 * (hy - m - y_min)}


def _fit_error(
    what: str, area: float, limits: dict[str, float], area_per_depth: float, field: str
) -> InputError:
    reason, dmax = min(limits.items(), key=lambda kv: kv[1])
    if dmax <= 0:
        return InputError(
            f"the {what} cannot {reason} with these sizes (no positive cell depth fits)",
            field=field,
        )
    return InputError(
        f"{what} area {area:.6g} m2 does not fit: the cells would not {reason}; "
        f"the largest {what} area that fits is {dmax * area_per_depth:.6g} m2 "
        f"(cell depth {dmax:.6g} m)",
        field=field,
    )


def _top_cell_height(
    area_m2: float | None, cell_height_m: float | None, n: int, w: float
) -> tuple[float, float, str]:
    """Cell depth [m], total area [m2] and the field that set them, for a top
    pattern of four rows of ``n`` cells ``w`` wide, from either the area or the
    cell height (default :data:`DIMENSIONS`)."""
    if area_m2 is not None:
        if cell_height_m is not None:
            raise InputError("give either area_m2 or cell_height_m, not both", field="area_m2")
        area = _num(area_m2, 0.0, "area_m2", positive=False)
        return area / (4 * n * w), area, "area_m2"
    h = _num(cell_height_m, DIMENSIONS.top_cell_height_m, "cell_height_m")
    return h, 4 * n * w * h, "cell_height_m"


class _TopFace(NamedTuple):
    """Validated parameters shared by the top-face generators."""

    n: int  # cells per string
    w: float  # cell width [m]
    m: float  # margin inside the face edge [m]
    k: float  # keep-out radius around the turntable axis [m]
    hx: float  # half face size along x [m]
    hy: float  # half face size along y [m]
    h: float  # cell depth [m]
    area: float  # total area [m2]
    field: str  # the parameter that set the area


def _top_face(
    cells_per_string, cell_width_m, margin_m, keepout_m, face_x_m, face_y_m, area_m2, cell_height_m
) -> _TopFace:
    d = DIMENSIONS
    n = _count(cells_per_string, CELLS_PER_STRING, "cells_per_string")
    w = _num(cell_width_m, d.top_cell_width_m, "cell_width_m")
    m = _num(margin_m, d.pv_margin_m, "margin_m", positive=False)
    k = _num(keepout_m, d.turntable_keepout_m, "keepout_m", positive=False)
    hx = 0.5 * _num(face_x_m, d.enclosure_x_m, "face_x_m")
    hy = 0.5 * _num(face_y_m, d.enclosure_y_m, "face_y_m")
    h, area, field = _top_cell_height(area_m2, cell_height_m, n, w)
    return _TopFace(n, w, m, k, hx, hy, h, area, field)


def border_top_layout(
    *,
    area_m2: float | None = None,
    cell_width_m: float | None = None,
    cell_height_m: float | None = None,
    offset_m: tuple[float, float] | None = None,
    margin_m: float | None = None,
    keepout_m: float | None = None,
    face_x_m: float | None = None,
    face_y_m: float | None = None,
    cells_per_string: int | None = None,
    panel: str = "top",
) -> Layout:
    """The paper's final top layout: four strings of 13 CICs around the border.

    The four rows form a pinwheel (each row one string, along one edge,
    touching the next row's end): an outer square of side
    ``L = n w + h`` and an empty inner square of side ``n w - h`` centred at
    ``offset_m`` from the turntable axis (the origin). The pinwheel has
    four-fold symmetry about its centre, so the area centroid of the cells is
    exactly ``offset_m``. Series order runs clockwise seen from above:

    * ``top-N``: along the North edge, West to East,
    * ``top-E``: along the East edge, North to South,
    * ``top-S``: along the South edge, East to West,
    * ``top-W``: along the West edge, South to North.

    Every cell lies in z = 0 with ``u = +x``, ``v = +y`` (normal +z), so
    ``width_m`` is the size along x: ``w`` for N/S cells, ``h`` for E/W cells.
    Cell ids ``top-N-01`` .. ``top-N-13`` etc. in series order.

    Parameters
    ----------
    area_m2 : float, optional [m2]
        Total area; if given, the cell depth ``h`` is ``area / (4 n w)`` (the
        count and along-edge width are kept). Exclusive with ``cell_height_m``.
        0 gives an empty layout.
    cell_width_m : float, optional [m]
        Along-edge cell size ``w``; default ``DIMENSIONS.top_cell_width_m``.
    cell_height_m : float, optional [m]
        Cell depth ``h`` across the row; default ``DIMENSIONS.top_cell_height_m``.
    offset_m : (2,) float, optional [m]
        Pattern centre (x, y) relative to the turntable axis;
        default ``DIMENSIONS.pv_pattern_offset_m``.
    margin_m : float, optional [m]
        Minimum free margin to the face edge; default ``DIMENSIONS.pv_margin_m``.
    keepout_m : float, optional [m]
        Keep-out radius around the turntable axis;
        default ``DIMENSIONS.turntable_keepout_m``.
    face_x_m, face_y_m : float, optional [m]
        Top face size; default the enclosure's.
    cells_per_string : int, optional
        Cells per row/string ``n``; default :data:`CELLS_PER_STRING` (13).
    panel : str
        Panel name.

    Returns
    -------
    Layout
        ``4 n`` cells in strings ``top-N``, ``top-E``, ``top-S``, ``top-W``.

    Raises
    ------
    InputError
        Bad parameter, or the pattern does not fit the face or enters the
        keep-out circle (the message gives the largest area that fits).
    """
    n, w, m, k, hx, hy, h, area, field = _top_face(
        cells_per_string,
        cell_width_m,
        margin_m,
        keepout_m,
        face_x_m,
        face_y_m,
        area_m2,
        cell_height_m,
    )
    ox, oy = _pair(offset_m, DIMENSIONS.pv_pattern_offset_m, "offset_m")
    if area == 0.0:
        return Layout.empty()
    limits = _border_depth_limits(n, w, ox, oy, hx, hy, m, k)
    if h > min(limits.values()) * (1 + _FIT_RTOL):
        raise _fit_error("top", area, limits, 4 * n * w, field)

    half = 0.5 * (n * w + h)
    centers: list[tuple[float, float]] = []
    sizes: list[tuple[float, float]] = []
    strings: list[str] = []
    ids: list[str] = []
    for side in "NESW":
        for j in range(n):
            a = (j + 0.5) * w
            if side == "N":
                centers.append((ox - half + a, oy + half - 0.5 * h))
                sizes.append((w, h))
            elif side == "E":
                centers.append((ox + half - 0.5 * h, oy + half - a))
                sizes.append((h, w))
            elif side == "S":
                centers.append((ox + half - a, oy - half + 0.5 * h))
                sizes.append((w, h))
            else:
                centers.append((ox - half + 0.5 * h, oy - half + a))
                sizes.append((h, w))
            strings.append(f"top-{side}")
            ids.append(f"top-{side}-{j + 1:02d}")
    layout = _top_arrays(centers, sizes, strings, ids, panel)
    validate_layout(layout, source="border_top_layout")
    return layout


def stripes_top_layout(
    *,
    area_m2: float | None = None,
    cell_width_m: float | None = None,
    cell_height_m: float | None = None,
    center_x_m: float = 0.0,
    margin_m: float | None = None,
    keepout_m: float | None = None,
    face_x_m: float | None = None,
    face_y_m: float | None = None,
    cells_per_string: int | None = None,
    panel: str = "top",
) -> Layout:
    """The two-stripe alternative: the same ``4 n`` cells along the N and S edges.

    Each stripe is two rows of ``n`` cells (one string per row), the outer row
    ``margin_m`` inside the face edge, centred at ``x = center_x_m``. Strings
    ``top-N1`` (outer North row), ``top-N2`` (inner North row), ``top-S1``
    (outer South row), ``top-S2`` (inner South row); series order West to East;
    cell ids ``top-N1-01`` etc. All cells in z = 0, ``u = +x``, ``v = +y``;
    ``width_m = w`` (along x), ``height_m = h``. The stripes hug the N and S
    edges, so the top pattern offset does not apply.

    Parameters
    ----------
    area_m2 : float, optional [m2]
        Total area; sets ``h = area / (4 n w)``. Exclusive with
        ``cell_height_m``. 0 gives an empty layout.
    cell_width_m, cell_height_m : float, optional [m]
        Default ``DIMENSIONS.top_cell_width_m`` / ``top_cell_height_m``.
    center_x_m : float [m]
        x of the stripes' centre.
    margin_m, keepout_m, face_x_m, face_y_m : float, optional [m]
        As for :func:`border_top_layout`.
    cells_per_string : int, optional
        Default 13.
    panel : str

    Returns
    -------
    Layout

    Raises
    ------
    InputError
        Bad parameter, rows longer than the face, or cells entering the
        keep-out circle (the message gives the largest area that fits).
    """
    n, w, m, k, hx, hy, h, area, field = _top_face(
        cells_per_string,
        cell_width_m,
        margin_m,
        keepout_m,
        face_x_m,
        face_y_m,
        area_m2,
        cell_height_m,
    )
    cx = _finite(center_x_m, "center_x_m")
    if area == 0.0:
        return Layout.empty()
    if abs(cx) + 0.5 * n * w > (hx - m) * (1 + _FIT_RTOL):
        raise InputError(
            f"rows of {n} cells of {w:.6g} m ({n * w:.6g} m) centred at x = {cx:.6g} m "
            f"leave the face; expected |center_x_m| + n w / 2 <= {hx - m:.6g} m",
            field="cell_width_m",
        )
    limits = _stripes_depth_limits(n, w, cx, hx, hy, m, k)
    if h > min(limits.values()) * (1 + _FIT_RTOL):
        raise _fit_error("top", area, limits, 4 * n * w, field)

    y_outer = hy - m - 0.5 * h
    rows = {"N1": y_outer, "N2": y_outer - h, "S1": -y_outer, "S2": -(y_outer - h)}
    centers, sizes, strings, ids = [], [], [], []
    for name, y in rows.items():
        for j in range(n):
            centers.append((cx - 0.5 * n * w + (j + 0.5) * w, y))
            sizes.append((w, h))
            strings.append(f"top-{name}")
            ids.append(f"top-{name}-{j + 1:02d}")
    layout = _top_arrays(centers, sizes, strings, ids, panel)
    validate_layout(layout, source="stripes_top_layout")
    return layout


def _cos_sin_deg(t: float) -> tuple[float, float]:
    if t == 0.0:
        return 1.0, 0.0
    if t == 90.0:
        return 0.0, 1.0
    r = math.radians(t)
    return math.cos(r), math.sin(r)


def side_panels_layout(
    area_m2_east: float | None = None,
    area_m2_west: float | None = None,
    tilt_deg: float = 0.0,
    *,
    cell_width_m: float | None = None,
    rows: int | None = None,
    cells_per_string: int | None = None,
    margin_m: float | None = None,
    face_x_m: float | None = None,
    face_width_m: float | None = None,
    face_height_m: float | None = None,
) -> Layout:
    """East and West side panels, vertical at tilt 0, hinged at the face's top edge.

    Each panel has ``rows`` rows of ``n`` cells; each row is one string
    (``east-1`` nearest the hinge, ``east-2`` ...; likewise ``west-*``), series
    order along ``u``; cell ids ``east-1-01`` etc. Cells keep the reference
    width ``w`` along the row and their height is scaled so the panel area is
    exactly the requested one: ``h = area / (rows n w)``. The panel is centred
    horizontally on the face (y = 0).

    Mounting geometry: the hinge line is the face's top edge (x = +-X/2,
    z = 0, along y). The panel hangs from the hinge on a bracket of length
    ``margin_m``: its cells occupy distances ``[margin, margin + rows h]``
    from the hinge, measured along the panel. At tilt 0 the panel lies flat on
    the face (cells in x = +-X/2, normal +-x, top edge ``margin_m`` below the
    top face); as the tilt grows the panel swings outward about the hinge, its
    normal rotating from horizontal toward +z about ``u``; at 90 deg it stands
    out horizontally from the top edge, level with the top face (z = 0),
    facing up, its inner edge ``margin_m`` beyond the top edge. Every point of
    every cell has ``|x| >= X/2`` for every tilt, so the cells never enter the
    enclosure. The panel must also fit the face when stowed
    (``margin + rows h <= face height``) at any tilt.

    Axes: East ``u = +y``; West ``u = -y``; ``v = cos(t) z - sin(t) n0`` and
    normal ``cos(t) n0 + sin(t) z`` with ``n0`` the outward face normal, so
    ``u x v`` is the outward normal and its elevation is the tilt.

    Parameters
    ----------
    area_m2_east, area_m2_west : float, optional [m2]
        Panel areas; default ``DIMENSIONS.pv_east_area_m2`` /
        ``pv_west_area_m2``. 0 gives no cells (and no strings) on that panel.
    tilt_deg : float [deg]
        Normal elevation above the horizon, in [0, 90].
    cell_width_m : float, optional [m]
        Cell width along the row; default ``DIMENSIONS.top_cell_width_m``.
    rows : int, optional
        Rows (strings) per panel; default ``DIMENSIONS.side_cell_rows``.
    cells_per_string : int, optional
        Cells per row; default 13.
    margin_m : float, optional [m]
        Bracket length / margin below the top edge and to the side edges;
        default ``DIMENSIONS.pv_margin_m``.
    face_x_m : float, optional [m]
        Distance between the East and West faces; default ``enclosure_x_m``.
    face_width_m, face_height_m : float, optional [m]
        Side face size (along y, along z); default ``enclosure_y_m`` /
        ``enclosure_z_m``.

    Returns
    -------
    Layout
        Panels ``"east"`` then ``"west"``.

    Raises
    ------
    InputError
        Bad parameter, tilt outside [0, 90], or a panel that does not fit the
        face (the message gives the largest area that fits).
    """
    d = DIMENSIONS
    a_e = _num(area_m2_east, d.pv_east_area_m2, "area_m2_east", positive=False)
    a_w = _num(area_m2_west, d.pv_west_area_m2, "area_m2_west", positive=False)
    t = _num(tilt_deg, 0.0, "tilt_deg", positive=False)
    if t > 90.0:
        raise InputError(
            f"{t!r} is out of range; expected a tilt in [0, 90] deg", field="tilt_deg"
        )
    w = _num(cell_width_m, d.top_cell_width_m, "cell_width_m")
    n_rows = _count(rows, d.side_cell_rows, "rows")
    n = _count(cells_per_string, CELLS_PER_STRING, "cells_per_string")
    m = _num(margin_m, d.pv_margin_m, "margin_m", positive=False)
    half_x = 0.5 * _num(face_x_m, d.enclosure_x_m, "face_x_m")
    fw = _num(face_width_m, d.enclosure_y_m, "face_width_m")
    fh = _num(face_height_m, d.enclosure_z_m, "face_height_m")
    if n * w > (fw - 2 * m) * (1 + _FIT_RTOL):
        raise InputError(
            f"{n} cells of {w:.6g} m ({n * w:.6g} m) do not fit the side face width; "
            f"expected n w <= {fw - 2 * m:.6g} m",
            field="cell_width_m",
        )
    c, s = _cos_sin_deg(t)
    z = np.array([0.0, 0.0, 1.0])
    parts = []
    for name, sign, area, field in (
        ("east", 1.0, a_e, "area_m2_east"),
        ("west", -1.0, a_w, "area_m2_west"),
    ):
        if area == 0.0:
            continue
        h = area / (n_rows * n * w)
        h_max = (fh - m) / n_rows
        if h > h_max * (1 + _FIT_RTOL):
            raise _fit_error(
                f"{name} panel",
                area,
                {"fit the side face below its top margin": h_max},
                n_rows * n * w,
                field,
            )
        n0 = np.array([sign, 0.0, 0.0])
        u = np.array([0.0, sign, 0.0])
        v = c * z - s * n0
        hinge = half_x * n0
        centers, ids, strings = [], [], []
        for r in range(n_rows):
            for j in range(n):
                along = -0.5 * n * w + (j + 0.5) * w
                centers.append(hinge + along * u - (m + (r + 0.5) * h) * v)
                ids.append(f"{name}-{r + 1}-{j + 1:02d}")
                strings.append(f"{name}-{r + 1}")
        k = len(ids)
        parts.append(
            Layout(
                ids,
                strings,
                [name] * k,
                np.array(centers),
                np.tile(u, (k, 1)),
                np.tile(v, (k, 1)),
                np.full(k, w),
                np.full(k, h),
            )
        )
    if not parts:
        return Layout.empty()
    layout = Layout.concat(*parts)
    validate_layout(layout, source="side_panels_layout")
    return layout


_TOP_GENERATORS: dict[str, Callable[..., Layout]] = {
    "border": border_top_layout,
    "stripes": stripes_top_layout,
}


def max_top_area_m2(top: Literal["border", "stripes"] = "border", **params: Any) -> float:
    """Largest top area [m2] that fits, keeping cell count and along-edge width.

    Parameters
    ----------
    top : {"border", "stripes"}
    **params
        Size keywords of :func:`border_top_layout` / :func:`stripes_top_layout`
        (``cell_width_m``, ``offset_m``, ``margin_m``, ``keepout_m``,
        ``face_x_m``, ``face_y_m``, ``cells_per_string``, ``center_x_m``).

    Returns
    -------
    float [m2]
        0 if no positive depth fits.
    """
    d = DIMENSIONS
    n = _count(params.get("cells_per_string"), CELLS_PER_STRING, "cells_per_string")
    w = _num(params.get("cell_width_m"), d.top_cell_width_m, "cell_width_m")
    m = _num(params.get("margin_m"), d.pv_margin_m, "margin_m", positive=False)
    k = _num(params.get("keepout_m"), d.turntable_keepout_m, "keepout_m", positive=False)
    hx = 0.5 * _num(params.get("face_x_m"), d.enclosure_x_m, "face_x_m")
    hy = 0.5 * _num(params.get("face_y_m"), d.enclosure_y_m, "face_y_m")
    if top == "border":
        ox, oy = _pair(params.get("offset_m"), d.pv_pattern_offset_m, "offset_m")
        limits = _border_depth_limits(n, w, ox, oy, hx, hy, m, k)
    elif top == "stripes":
        cx = _finite(params.get("center_x_m", 0.0), "center_x_m")
        limits = _stripes_depth_limits(n, w, cx, hx, hy, m, k)
    else:
        raise InputError(f"{top!r} is not valid; expected 'border' or 'stripes'", field="top")
    return max(min(limits.values()), 0.0) * 4 * n * w


def max_side_area_m2(**params: Any) -> float:
    """Largest area [m2] of one side panel that fits its face (stowed).

    Parameters
    ----------
    **params
        ``cell_width_m``, ``rows``, ``cells_per_string``, ``margin_m``,
        ``face_height_m`` as for :func:`side_panels_layout`.

    Returns
    -------
    float [m2]
    """
    d = DIMENSIONS
    w = _num(params.get("cell_width_m"), d.top_cell_width_m, "cell_width_m")
    n = _count(params.get("cells_per_string"), CELLS_PER_STRING, "cells_per_string")
    m = _num(params.get("margin_m"), d.pv_margin_m, "margin_m", positive=False)
    fh = _num(params.get("face_height_m"), d.enclosure_z_m, "face_height_m")
    return max(fh - m, 0.0) * n * w


def default_layout(
    top: Literal["border", "stripes", "none"] = "border",
    side_fraction: float | None = None,
    total_area_m2: float | None = None,
    side_tilt_deg: float = 0.0,
) -> Layout:
    """Top layout plus East and West side panels.

    With ``side_fraction`` None the areas are the team's operations
    configuration (``DIMENSIONS.pv_top_area_m2``, ``pv_east_area_m2``,
    ``pv_west_area_m2``: 0.313, 0.1565, 0.1565 m2), scaled together to
    ``total_area_m2`` if given. With ``side_fraction`` f the total area A
    (default the sum of the three team areas, 0.626 m2) is split: ``f A``
    on the sides, half East, half West, and ``(1 - f) A`` on the top. The top
    cells keep their count and along-edge width, and their depth is scaled so
    the top area is exact; the side cells likewise
    (:func:`side_panels_layout`). f = 1 gives no top cells, f = 0 no side
    cells. With ``top="none"`` the top share is dropped (only the sides).

    Parameters
    ----------
    top : {"border", "stripes", "none"}
    side_fraction : float, optional
        Fraction of the total area on the sides, in [0, 1].
    total_area_m2 : float, optional [m2]
        Total PV area.
    side_tilt_deg : float [deg]
        Side panel tilt, in [0, 90].

    Returns
    -------
    Layout
        Panels ``top`` (if any), ``east``, ``west`` (if any).

    Raises
    ------
    InputError
        Bad parameter, or an area that does not fit (the message gives the
        largest top or side area that fits and the matching side fraction).
    """
    d = DIMENSIONS
    if top not in ("border", "stripes", "none"):
        raise InputError(
            f"{top!r} is not valid; expected one of 'border', 'stripes', 'none'", field="top"
        )
    team = (d.pv_top_area_m2, d.pv_east_area_m2, d.pv_west_area_m2)
    team_total = sum(team)
    if side_fraction is None:
        scale = 1.0
        if total_area_m2 is not None:
            scale = _num(total_area_m2, team_total, "total_area_m2", positive=False) / team_total
        a_top, a_e, a_w = (a * scale for a in team)
        total = team_total * scale
        field = "total_area_m2"
    else:
        f = _num(side_fraction, 0.0, "side_fraction", positive=False)
        if f > 1.0:
            raise InputError(f"{f!r} is out of range; expected [0, 1]", field="side_fraction")
        total = _num(total_area_m2, team_total, "total_area_m2", positive=False)
        a_e = a_w = 0.5 * f * total
        a_top = (1.0 - f) * total
        field = "side_fraction"
    parts = []
    if top != "none" and a_top > 0.0:
        try:
            parts.append(_TOP_GENERATORS[top](area_m2=a_top))
        except InputError as exc:
            a_max = max_top_area_m2(top)
            hint = ""
            if total > 0:
                hint = f" (side_fraction >= {1.0 - a_max / total:.6g} at total {total:.6g} m2)"
            raise InputError(f"{top} layout: {exc.message}{hint}", field=field) from None
    try:
        sides = side_panels_layout(a_e, a_w, side_tilt_deg)
    except InputError as exc:
        if exc.field == "tilt_deg":
            raise InputError(exc.message, field="side_tilt_deg") from None
        a_max = max_side_area_m2()
        hint = f" (side_fraction <= {2 * a_max / total:.6g} at total {total:.6g} m2)"
        raise InputError(f"{exc.message}{hint}", field=field) from None
    if sides.n_cells:
        parts.append(sides)
    return Layout.concat(*parts)


#: Named generators, for scenario files: ``layout_from_generator(name, params)``.
GENERATORS: dict[str, Callable[..., Layout]] = {
    "border": border_top_layout,
    "stripes": stripes_top_layout,
    "sides": side_panels_layout,
    "default": default_layout,
}


def _coerce(value: Any, hint: Any, name: str) -> Any:
    """Check ``value`` against a (simple) type hint; return the coerced value."""
    origin = typing.get_origin(hint)
    if origin in (types.UnionType, typing.Union):
        for arm in typing.get_args(hint):
            try:
                return _coerce(value, arm, name)
            except InputError:
                pass
        raise InputError(f"{value!r} is not valid; expected {_describe(hint)}", field=name)
    if hint is type(None):
        if value is None:
            return None
    elif origin is Literal:
        if value in typing.get_args(hint) and isinstance(value, str):
            return value
    elif hint is float:
        if isinstance(value, int | float) and not isinstance(value, bool):
            return float(value)
    elif hint is int:
        if isinstance(value, int) and not isinstance(value, bool):
            return value
    elif hint is str:
        if isinstance(value, str):
            return value
    elif origin is tuple:
        args = typing.get_args(hint)
        if (
            isinstance(value, list | tuple)
            and len(value) == len(args)
            and all(isinstance(x, int | float) and not isinstance(x, bool) for x in value)
        ):
            return tuple(float(x) for x in value)
    else:  # pragma: no cover - generators only use the hints above
        return value
    raise InputError(f"{value!r} is not valid; expected {_describe(hint)}", field=name)


def _describe(hint: Any) -> str:
    origin = typing.get_origin(hint)
    if origin in (types.UnionType, typing.Union):
        return " or ".join(_describe(a) for a in typing.get_args(hint))
    if hint is type(None):
        return "nothing (omit the key)"
    if origin is Literal:
        return "one of " + ", ".join(repr(a) for a in typing.get_args(hint))
    if hint is float:
        return "a number"
    if hint is int:
        return "an integer"
    if hint is str:
        return "a string"
    if origin is tuple:
        return f"a list of {len(typing.get_args(hint))} numbers"
    return str(hint)


def layout_from_generator(
    name: str,
    params: Mapping[str, Any] | None = None,
    source: str | os.PathLike[str] | None = None,
    *,
    field_prefix: str | None = None,
) -> Layout:
    """Run a named generator of :data:`GENERATORS` with checked keyword parameters.

    Parameters
    ----------
    name : str
        One of ``"border"``, ``"stripes"``, ``"sides"``, ``"default"``.
    params : mapping, optional
        Keyword parameters (e.g. from a TOML table). Numbers may be ints
        where floats are expected; ``offset_m`` may be a list of two numbers.
    source : str or path-like, optional
        Named in error messages (e.g. the scenario file).
    field_prefix : str, optional
        Prefix of the field names in messages: with ``"layout"`` a bad
        parameter is reported as ``layout.side_fraction`` and a bad name as
        ``layout.generator``; without, as ``side_fraction`` / ``generator``.

    Returns
    -------
    Layout

    Raises
    ------
    InputError
        Unknown generator (field ``generator``), unknown or mistyped parameter
        (field = the parameter), or any error of the generator itself.
    """

    def fld(f: str | None) -> str | None:
        if f is None:
            return field_prefix
        return f"{field_prefix}.{f}" if field_prefix else f

    if not isinstance(name, str) or name not in GENERATORS:
        raise InputError(
            f"{name!r} is not a layout generator; expected one of {', '.join(GENERATORS)}",
            source=source,
            field=fld("generator"),
        )
    func = GENERATORS[name]
    params = {} if params is None else params
    if not isinstance(params, Mapping):
        raise InputError(
            f"{params!r} is not valid; expected a table of keyword parameters",
            source=source,
            field=fld("params"),
        )
    sig = inspect.signature(func)
    hints = typing.get_type_hints(func)
    accepted = [p for p in sig.parameters]
    kwargs: dict[str, Any] = {}
    for key, value in params.items():
        if key not in sig.parameters:
            raise InputError(
                f"unknown parameter {key!r} of generator {name!r}; expected one of "
                f"{', '.join(accepted)}",
                source=source,
                field=fld(str(key)),
            )
        try:
            kwargs[key] = _coerce(value, hints[key], key)
        except InputError as exc:
            raise InputError(exc.message, source=source, field=fld(key)) from None
    try:
        return func(**kwargs)
    except InputError as exc:
        raise InputError(exc.message, source=source, field=fld(exc.field)) from None


def _layout_from(args: tuple, kwargs: dict) -> Layout:
    """Rebuild a pickled :class:`Layout`."""
    return Layout(*args, **kwargs)
