"""PV cell layouts: rectangular cells grouped in series strings, with validation.

A :class:`Layout` is an immutable set of flat rectangular cells in the lander
body frame B (origin at the centre of the enclosure's top face, +x East,
+y North, +z up; metres). Every per-cell array has the cell axis leading.
Each cell is a rectangle with centre ``center_m``, in-plane unit axes ``u``
(along the width) and ``v`` (along the height), and its sun side on
``normal = u x v``. Cells belong to strings; the order in which a string's
cells appear is its series order.

Layouts come from a CSV file (:func:`read_layout`, one row per cell, columns
:data:`COLUMNS`) or from the built-in generators of
:mod:`lusee_geom.layout_generators`.

:func:`validate_layout` checks a layout and raises
:class:`~lusee_geom.errors.InputError` naming the source, the column and the
row for the first kind of problem found.
"""

from __future__ import annotations

import csv
import hashlib
import io
import math
import os
import types
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import shapely
from numpy.typing import ArrayLike, NDArray

from .errors import InputError
from .fileio import atomic_path

__all__ = [
    "CELLS_PER_STRING",
    "COLUMNS",
    "Layout",
    "read_layout",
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
    from .fileio import check_input_file

    p = Path(path)
    if not p.exists():
        raise InputError("layout file not found", source=p)
    check_input_file(p, "layout")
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


def _layout_from(args: tuple, kwargs: dict) -> Layout:
    """Rebuild a pickled :class:`Layout`."""
    return Layout(*args, **kwargs)
