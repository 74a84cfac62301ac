"""The built-in PV layout generators and their registry.

All sized from :data:`lusee_geom.dimensions.DIMENSIONS`:

* :func:`border_top_layout`: the paper's final top layout, four strings of 13
  CICs in a pinwheel around the border of the top face, with an empty margin
  around the turntable and the pattern offset from the turntable axis.
* :func:`stripes_top_layout`: the two-stripe alternative along the N and S
  edges.
* :func:`side_panels_layout`: East and West panels, vertical or tilted.
* :func:`default_layout`: a top pattern + sides, the team's areas or a side
  fraction of a fixed total area.

Two registries, one place each:

* :data:`TOP_PATTERNS`: the top-face patterns (``border``, ``stripes``), each
  a generator taking ``area_m2`` and the largest area that fits. A new pattern
  is one function and one :func:`register_top_pattern` call: ``default_layout(top=NAME)``,
  the scenario's ``layout.params.top`` and ``report.layout_tops``, the layouts
  trade and ``lusee trade layouts`` all take it from here.
* :data:`GENERATORS`: the named generators a scenario can call
  (:func:`layout_from_generator`): the top patterns, ``sides`` and ``default``.
"""

from __future__ import annotations

import inspect
import math
import os
import types
import typing
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Literal, NamedTuple

import numpy as np

from .dimensions import DIMENSIONS
from .errors import InputError
from .layout import _FIT_RTOL, CELLS_PER_STRING, Layout, validate_layout

__all__ = [
    "GENERATORS",
    "NO_TOP",
    "TOP_PATTERNS",
    "TopPattern",
    "border_top_layout",
    "default_layout",
    "layout_from_generator",
    "max_side_area_m2",
    "max_top_area_m2",
    "register_top_pattern",
    "side_panels_layout",
    "stripes_top_layout",
]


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


@dataclass(frozen=True)
class TopPattern:
    """A top-face PV pattern: how to lay it out and how much of it fits.

    Attributes
    ----------
    generate : callable
        ``generate(area_m2=..., **size_params) -> Layout`` (the cells of the
        ``top`` panel).
    depth_limits : callable
        ``depth_limits(params, n, w, m, k, hx, hy) -> dict`` of the largest cell
        depth [m] each constraint allows, for ``params`` (the generator's size
        keywords), ``n`` cells per string of width ``w`` [m], margin ``m`` [m],
        turntable keep-out ``k`` [m] and face half-sizes ``hx``, ``hy`` [m].
    """

    generate: Callable[..., Layout]
    depth_limits: Callable[..., dict[str, float]]


#: The top patterns by name (:func:`register_top_pattern`).
TOP_PATTERNS: dict[str, TopPattern] = {}

#: ``top`` value of :func:`default_layout` for no top cells (sides only).
NO_TOP = "none"


def register_top_pattern(
    name: str,
    generate: Callable[..., Layout],
    depth_limits: Callable[..., dict[str, float]],
) -> None:
    """Make a top pattern known everywhere: :func:`default_layout` ``top``, the generator
    of the same name (:data:`GENERATORS`), the scenario's ``layout.params.top`` and
    ``report.layout_tops``, and the layouts trade.

    Raises
    ------
    InputError
        ``name`` is taken or reserved.
    """
    if name in TOP_PATTERNS or name in (NO_TOP, "sides", "default"):
        raise InputError(f"top pattern {name!r} exists already", field="name")
    TOP_PATTERNS[name] = TopPattern(generate, depth_limits)
    GENERATORS[name] = generate


def _border_limits(params, n, w, m, k, hx, hy) -> dict[str, float]:
    ox, oy = _pair(params.get("offset_m"), DIMENSIONS.pv_pattern_offset_m, "offset_m")
    return _border_depth_limits(n, w, ox, oy, hx, hy, m, k)


def _stripes_limits(params, n, w, m, k, hx, hy) -> dict[str, float]:
    cx = _finite(params.get("center_x_m", 0.0), "center_x_m")
    return _stripes_depth_limits(n, w, cx, hx, hy, m, k)


def _top_pattern(top: str) -> TopPattern:
    try:
        return TOP_PATTERNS[top]
    except KeyError:
        raise InputError(
            f"{top!r} is not valid; expected one of {', '.join(map(repr, TOP_PATTERNS))}",
            field="top",
        ) from None


def max_top_area_m2(top: str = "border", **params: Any) -> float:
    """Largest top area [m2] that fits, keeping cell count and along-edge width.

    Parameters
    ----------
    top : str
        A top pattern of :data:`TOP_PATTERNS` (``"border"``, ``"stripes"``).
    **params
        Size keywords of its generator (for the built-ins ``cell_width_m``,
        ``offset_m``, ``margin_m``, ``keepout_m``, ``face_x_m``, ``face_y_m``,
        ``cells_per_string``, ``center_x_m``).

    Returns
    -------
    float [m2]
        0 if no positive depth fits.
    """
    pattern = _top_pattern(top)
    d = DIMENSIONS
    n = _count(params.get("cells_per_string"), CELLS_PER_STRING, "cells_per_string")
    w = _num(params.get("cell_width_m"), d.top_cell_width_m, "cell_width_m")
    m = _num(params.get("margin_m"), d.pv_margin_m, "margin_m", positive=False)
    k = _num(params.get("keepout_m"), d.turntable_keepout_m, "keepout_m", positive=False)
    hx = 0.5 * _num(params.get("face_x_m"), d.enclosure_x_m, "face_x_m")
    hy = 0.5 * _num(params.get("face_y_m"), d.enclosure_y_m, "face_y_m")
    limits = pattern.depth_limits(params, n, w, m, k, hx, hy)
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
    top: str = "border",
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
    top : str
        A top pattern of :data:`TOP_PATTERNS` (``"border"``, ``"stripes"``), or
        ``"none"`` for the sides only.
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
    if top != NO_TOP:
        _top_pattern(top)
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
    if top != NO_TOP and a_top > 0.0:
        try:
            parts.append(TOP_PATTERNS[top].generate(area_m2=a_top))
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
GENERATORS: dict[str, Callable[..., Layout]] = {}

register_top_pattern("border", border_top_layout, _border_limits)
register_top_pattern("stripes", stripes_top_layout, _stripes_limits)
GENERATORS.update(sides=side_panels_layout, default=default_layout)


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
