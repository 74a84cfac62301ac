"""Rerun playback of the instrument over a time window: shadows, sun and power.

:func:`record_playback` writes one ``.rrd`` recording (rerun-sdk 0.41) of a
shading table on its assembly and layout; :func:`write_playback` adds the PV
power and other series of computed results (the ``lusee playback`` job is
:meth:`lusee.chain.ModelChain.playback`). Open a file with ``rerun RUN.rrd``.

Entity tree (3D, lander body frame B under an ENU root; metres):

``world``
    Site East-North-Up, ``ViewCoordinates.RIGHT_HAND_Z_UP`` (static).
``world/lander``
    ``Transform3D`` ``enu_from_body(yaw, pitch, roll)`` of the table's
    attitude metadata (static): everything below is in the body frame B.
``world/lander/parts/<part>``
    Fixed-group part meshes (``Mesh3D`` with flat-shading normals, static).
``world/lander/turntable``
    ``Transform3D`` rotation about body +z by the turntable angle (static);
    ``world/lander/turntable/parts/<part>`` the turntable-group meshes at
    angle 0 (static).
``world/lander/cells``
    The PV cells as one ``Mesh3D`` (quads lifted 0.5 mm off their plane):
    positions, triangles and normals static, vertex colours per step by lit
    fraction (:func:`lit_colors`); ``world/lander/cells/edges`` cell borders
    (static).
``world/lander/sun``
    ``Arrows3D`` from the body origin toward the sun, per step (grey while the
    disk is below the horizon).
``world/lander/light``
    A bundle of parallel ``Arrows3D`` along the light direction (toward the
    instrument), per step while any of the disk is up.
``world/lander/shadows``
    Exact (point-sun) shadow outlines on every cell plane, clipped to the
    plane's cell bounding box, ``LineStrips3D`` per step (none at night).
``world/lander/masks``
    Ray-traced mask samples (when masks exist), subsampled to at most
    ``max_mask_points`` points: positions static, ``class_ids`` per step
    (0 no sun, 1 lit, 2 shaded; static ``AnnotationContext``).
``legend/lit_fraction``
    The lit-fraction colour bar (static ``Image`` s and labelled points, in a
    2D view of its own): 0 shaded to 1 lit, and the no-sun colour.

Time series (``Scalars`` sent with ``send_columns``):

``shading/lit_fraction/<panel>``, ``shading/disk_fraction``, ``shading/sun_el_deg``
    From the table: area-weighted mean lit fraction of each panel's cells
    that face the sun (NaN when none does), fraction of the solar disk above
    the horizon, sun elevation in the body frame [deg].
``series/<group>/<column>``
    Every numeric or boolean column of ``series`` (booleans as 0/1), grouped
    by name: ``power`` (``*_W``, totals), ``power_parts`` (``power_<x>_W``:
    per panel or component), ``soc``, ``data`` (``*_GB``, ``*_B``,
    ``stored*``), ``temperature`` (``*_C``, ``*_K``), ``voltage`` (``*_V``),
    ``current`` (``*_A``), ``energy`` (``*_Wh``), ``flags`` (booleans),
    ``other``. Text columns (e.g. ``mode``) become ``StateChange`` lanes at
    ``series/state/<column>``, logged at each change (missing or empty text is a
    gap in the lane).

Timelines: ``time`` (UTC timestamps) and ``hours_from_sunrise`` (a duration
from the sunrise, see :func:`record_playback`) for a time-indexed table;
``step`` (a sequence) for a step-indexed (sun-CSV) one.

The default blueprint (:func:`_blueprint`) reads on open: two 3D views
(:data:`EYES_3D`: the East panel and top, the West panel and top) over the
colour bar, beside the time-series plots (power, SOC, data, temperature, mode,
then tabs for the rest), every plot over the whole window (unbounded visible
time ranges and time axis) with its legend kept off the data
(:func:`legend_room`); it plays a lunar day in about a minute. Headless
screenshots and the web viewer: :mod:`lusee_viz.playback_view`; docs/playback.md.
"""

from __future__ import annotations

import datetime as _dt
import math
import os
import shutil
import subprocess
import time
import uuid
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from lusee_geom.errors import InputError
from lusee_geom.times import iso_utc_seconds, utc_scalar, utc_vector

if TYPE_CHECKING:
    import pandas as pd
    import rerun as rr
    import rerun.blueprint as rrb
    from lusee_sim.power import PowerResult

    from lusee_geom.assembly import Assembly
    from lusee_geom.layout import Layout
    from lusee_geom.tables import CellMasks, ShadingTable

__all__ = [
    "APPLICATION_ID",
    "EYES_3D",
    "LEGEND_ENTITY",
    "MAX_MASK_POINTS",
    "PLAYBACK_SPEED",
    "SERIES_GROUPS",
    "default_sunrise",
    "legend_room",
    "lit_colors",
    "record_playback",
    "screenshot_times",
    "series_group",
    "shadow_outlines",
    "viewer_available",
    "write_playback",
]

#: Rerun application id of the recordings (blueprints are kept per id).
APPLICATION_ID: str = "lusee_playback"
#: Default budget of ray-traced mask sample points drawn per step.
MAX_MASK_POINTS: int = 4096
#: Default playback speed of the ``time`` timeline [s of lunar time per s]:
#: six hours a second, a lunar day in about a minute.
PLAYBACK_SPEED: float = 6.0 * 3600.0
#: Series groups, in the order of their plots.
SERIES_GROUPS: tuple[str, ...] = (
    "power",
    "power_parts",
    "soc",
    "data",
    "temperature",
    "state",
    "voltage",
    "current",
    "energy",
    "flags",
    "other",
)

#: Cells are drawn this far above their plane [m] (no z-fighting with the faces
#: they sit on); shadow outlines and mask samples a little higher.
CELL_LIFT_M: float = 5e-4
OUTLINE_LIFT_M: float = 1.0e-3
MASK_LIFT_M: float = 1.5e-3
#: Half-width of the shadow outlines [m].
OUTLINE_RADIUS_M: float = 0.004
#: Sun arrow length [m]; the light bundle starts this far out [m].
SUN_ARROW_M: float = 1.6
LIGHT_DISTANCE_M: float = 2.2

_NIGHT_RGBA = 0x2A2D3AFF
_SUN_UP_RGBA = 0xFFC400FF
_SUN_DOWN_RGBA = 0x7A7A7AFF
_LIGHT_RGBA = 0xFFE08080
_OUTLINE_RGBA = 0x00E5FFFF  # cyan: stands out on violet and on yellow
_EDGE_RGBA = 0x9AA0B4FF
# lit-fraction colormap: shaded (0) dark violet ... fully lit (1) warm yellow
_CMAP_STOPS = np.array([0.0, 0.25, 0.5, 0.75, 1.0])
_CMAP_RGB = np.array(
    [
        [40, 11, 84],
        [101, 21, 110],
        [159, 42, 99],
        [229, 92, 48],
        [252, 225, 56],
    ],
    dtype=float,
)
_FIXED_RGB = [(150, 156, 170), (120, 128, 150), (170, 170, 160)]
_TURNTABLE_RGB = [
    (205, 160, 90),
    (180, 120, 70),
    (220, 200, 140),
    (140, 170, 200),
    (200, 110, 110),
    (110, 160, 120),
]
_SERIES_RGB = [
    0x1F77B4FF,
    0xFF7F0EFF,
    0x2CA02CFF,
    0xD62728FF,
    0x9467BDFF,
    0x8C564BFF,
    0xE377C2FF,
    0x17BECFFF,
]
_STATE_RGB = [0x4CAF50FF, 0x2196F3FF, 0x9C27B0FF, 0xFF9800FF, 0xF44336FF, 0x795548FF]
_GROUP_TITLES = {
    "power": "power [W]",
    "power_parts": "power by panel / component [W]",
    "soc": "battery SOC [-]",
    "data": "data",
    "temperature": "temperature",
    "state": "mode",
    "voltage": "voltage [V]",
    "current": "current [A]",
    "energy": "energy [Wh]",
    "flags": "flags",
    "other": "other",
}
_INDEX_COLUMNS = ("time_utc", "step")


# ============================================================== small helpers
def viewer_available() -> bool:
    """True when a rerun viewer can be started here: a display and the ``rerun`` binary.

    Returns
    -------
    bool
        ``DISPLAY`` or ``WAYLAND_DISPLAY`` is set (non-empty) and ``rerun``
        is on ``PATH``.
    """
    has_display = bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))
    return has_display and shutil.which("rerun") is not None


def _spawn_viewer(path: Path) -> bool:
    """Open ``path`` in a detached rerun viewer when one can start; True if started."""
    if not viewer_available():
        return False
    exe = shutil.which("rerun")
    if exe is None:  # pragma: no cover - checked by viewer_available
        return False
    try:
        subprocess.Popen(
            [exe, str(path)],
            stdin=subprocess.DEVNULL,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
            start_new_session=True,
        )
    except OSError:
        return False
    return True


def lit_colors(
    lit_fraction: ArrayLike, cos_incidence: ArrayLike, disk_fraction: ArrayLike
) -> NDArray[np.uint32]:
    """Cell colours by lit fraction, packed RGBA (``0xRRGGBBAA``).

    Parameters
    ----------
    lit_fraction, cos_incidence : (n_t, n_cells) float [-]
    disk_fraction : (n_t,) float [-]

    Returns
    -------
    (n_t, n_cells) uint32
        A dark-violet (0, shaded) to yellow (1, fully lit) colormap of the lit
        fraction, quantised to 1/255; a dark slate where the sun is behind the
        cell (``cos_incidence == 0``) or entirely below the horizon
        (``disk_fraction == 0``).
    """
    lit = np.clip(np.asarray(lit_fraction, dtype=float), 0.0, 1.0)
    cos = np.asarray(cos_incidence, dtype=float)
    disk = np.asarray(disk_fraction, dtype=float)
    q = np.round(lit * 255.0) / 255.0
    rgb = np.stack([np.interp(q, _CMAP_STOPS, _CMAP_RGB[:, k]) for k in range(3)], axis=-1)
    rgb = np.round(rgb).astype(np.uint32)
    packed = (rgb[..., 0] << 24) | (rgb[..., 1] << 16) | (rgb[..., 2] << 8) | np.uint32(0xFF)
    dark = (cos <= 0.0) | (disk[:, None] <= 0.0)
    return np.where(dark, np.uint32(_NIGHT_RGBA), packed).astype(np.uint32)


def series_group(column: str, dtype: Any = None) -> str:
    """The plot group of a series column (see the module docstring).

    Parameters
    ----------
    column : str
    dtype : numpy or pandas dtype, optional
        Booleans go to ``"flags"``, text to ``"state"``.

    Returns
    -------
    str
        One of :data:`SERIES_GROUPS`.
    """
    if dtype is not None:
        import pandas as pd

        if pd.api.types.is_bool_dtype(dtype):
            return "flags"
        if _is_text_dtype(dtype):
            return "state"
    name = column.lower()
    if name == "mode":
        return "state"
    if name == "soc" or name.startswith("soc_") or name.endswith("_soc"):
        return "soc"
    if name.endswith("_wh"):
        return "energy"
    if name.endswith("_w"):
        totals = ("power_total_w", "total_power_w")
        return "power_parts" if name.startswith("power_") and name not in totals else "power"
    if name.endswith(("_gb", "_mb", "_kb", "_b")) or name.startswith("stored"):
        return "data"
    if name.endswith(("_c", "_k")):
        return "temperature"
    if name.endswith("_v"):
        return "voltage"
    if name.endswith("_a"):
        return "current"
    return "other"


def _is_text_dtype(dtype: Any) -> bool:
    import pandas as pd

    return bool(
        pd.api.types.is_object_dtype(dtype)
        or pd.api.types.is_string_dtype(dtype)
        or isinstance(dtype, pd.CategoricalDtype)
    )


def _float_meta(table: ShadingTable, key: str) -> float | None:
    text = table.metadata.get(key, "")
    if text == "":
        return None
    try:
        value = float(text)
    except ValueError:
        raise InputError(
            f"expected a number, got {text!r}", source="shading table metadata", field=key
        ) from None
    if not math.isfinite(value):
        raise InputError(
            f"expected a finite number, got {text!r}", source="shading table metadata", field=key
        )
    return value


def _step_indexes(
    times: NDArray[Any] | None,
    steps: NDArray[np.int64] | None,
    sunrise: np.datetime64 | None,
    rows: NDArray[np.intp] | None = None,
) -> list[rr.TimeColumn]:
    """Index columns of some rows: ``time`` and ``hours_from_sunrise``, or ``step``."""
    import rerun as rr

    if times is None:
        assert steps is not None
        seq = np.asarray(steps, dtype=np.int64)
        return [rr.TimeColumn("step", sequence=seq if rows is None else seq[rows])]
    t = np.asarray(times, dtype="datetime64[ns]")
    if rows is not None:
        t = t[rows]
    cols = [rr.TimeColumn("time", timestamp=t)]
    if sunrise is not None:
        since = (t - sunrise).astype("timedelta64[ns]")
        cols.append(rr.TimeColumn("hours_from_sunrise", duration=since))
    return cols


def default_sunrise(table: ShadingTable) -> np.datetime64 | None:
    """The sunrise used for ``hours_from_sunrise`` when none is given.

    The first step whose disk fraction becomes > 0 after a step at 0 (the
    first sunrise on the grid); if there is none, the first step with disk
    fraction > 0; if the sun never rises, the first step. None for a
    step-indexed table.

    Returns
    -------
    numpy.datetime64[ns] or None
    """
    if table.index_name != "time_utc":
        return None
    up = table.disk_fraction > 0.0
    rises = np.flatnonzero(up[1:] & ~up[:-1]) + 1
    if rises.size:
        return table.index[int(rises[0])]
    if up.any():
        return table.index[int(np.flatnonzero(up)[0])]
    return table.index[0]


# ============================================================ shadow outlines
def shadow_outlines(
    assembly: Assembly,
    layout: Layout,
    sun_body: ArrayLike,
    *,
    turntable_deg: float = 0.0,
    active: ArrayLike | None = None,
) -> tuple[list[NDArray[np.float32]], NDArray[np.int64]]:
    """Exact point-sun shadow outlines on every cell plane, as 3D polylines per step.

    Reuses the exact method of :mod:`lusee_geom.shading` (its per-plane shadow
    polygons: convex hulls of the clipped, projected convex parts and the
    manifold3d outlines of non-convex ones), read-only. The shadow of each
    step on each plane is the union of those polygons clipped to the bounding
    box of the plane's cells; its exterior and interior rings are returned.

    Parameters
    ----------
    assembly : lusee_geom.assembly.Assembly
    layout : lusee_geom.layout.Layout
    sun_body : (n_t, 3) float
        Sun directions in the body frame (normalised here); rows that are not
        finite or zero give no outline.
    turntable_deg : float [deg]
    active : (n_t,) bool, optional
        Steps to outline (default all), e.g. those with the sun up.

    Returns
    -------
    strips : list of (k_j, 3) float32 [m]
        Closed rings in the body frame, lifted :data:`OUTLINE_LIFT_M` off the
        plane along its normal, step after step.
    counts : (n_t,) int64
        Number of rings of each step (``sum(counts) == len(strips)``).
    """
    import shapely

    from lusee_geom.shading import ShadowScene, shadow_polygons

    s = np.asarray(sun_body, dtype=float).reshape(-1, 3)
    n_t = len(s)
    ok = np.isfinite(s).all(axis=1)
    norm = np.linalg.norm(np.where(ok[:, None], s, 0.0), axis=1)
    ok &= norm > 1e-12
    if active is not None:
        ok &= np.asarray(active, dtype=bool).reshape(n_t)
    counts = np.zeros(n_t, dtype=np.int64)
    if not ok.any():
        return [], counts
    rows = np.flatnonzero(ok)
    unit = s[rows] / norm[rows, None]
    scene = ShadowScene.from_assembly(assembly, layout, turntable_deg)
    per_step: list[list[NDArray[np.float32]]] = [[] for _ in range(n_t)]
    for plane, hulls, hull_step in shadow_polygons(scene, unit):
        if len(hulls) == 0:
            continue
        lo = plane.bbox[:, :2].min(axis=0)
        hi = plane.bbox[:, 2:].max(axis=0)
        clipped = shapely.clip_by_rect(hulls, lo[0], lo[1], hi[0], hi[1])
        order = np.argsort(hull_step, kind="stable")
        steps_sorted = hull_step[order]
        clipped = clipped[order]
        bounds = np.searchsorted(steps_sorted, np.arange(len(rows) + 1))
        lift = plane.origin + OUTLINE_LIFT_M * plane.normal
        axes = np.stack([plane.e1, plane.e2])  # (2, 3)
        for j in np.flatnonzero(np.diff(bounds)):
            geoms = clipped[bounds[j] : bounds[j + 1]]
            geoms = geoms[~shapely.is_empty(geoms)]
            if len(geoms) == 0:
                continue
            shadow = geoms[0] if len(geoms) == 1 else shapely.union_all(geoms)
            for ring in _polygon_rings(shadow):
                per_step[rows[j]].append((lift + ring @ axes).astype(np.float32))
    strips: list[NDArray[np.float32]] = []
    for t, rings in enumerate(per_step):
        counts[t] = len(rings)
        strips.extend(rings)
    return strips, counts


def _polygon_rings(geom: Any) -> list[NDArray[np.float64]]:
    """Exterior and interior rings ((k, 2), closed) of the polygons in ``geom``."""
    import shapely

    if geom is None or geom.is_empty:
        return []
    if isinstance(geom, shapely.Polygon):
        rings = [np.asarray(geom.exterior.coords)]
        rings += [np.asarray(r.coords) for r in geom.interiors]
        return [r for r in rings if len(r) >= 3]
    if hasattr(geom, "geoms"):
        return [r for g in geom.geoms for r in _polygon_rings(g)]
    return []  # lines or points: a shadow of zero area draws nothing


# =============================================================== static geometry
def _flat_mesh(mesh: Any) -> tuple[NDArray[np.float32], NDArray[np.uint32], NDArray[np.float32]]:
    """Unshared vertices (flat shading): positions (3f, 3), triangles (f, 3), normals (3f, 3)."""
    faces = np.asarray(mesh.faces, dtype=np.int64)
    pos = np.asarray(mesh.vertices, dtype=float)[faces].reshape(-1, 3)
    normals = np.repeat(np.asarray(mesh.face_normals, dtype=float), 3, axis=0)
    tri = np.arange(len(pos), dtype=np.uint32).reshape(-1, 3)
    return pos.astype(np.float32), tri, normals.astype(np.float32)


def _part_color(group: str, k: int) -> int:
    palette = _TURNTABLE_RGB if group == "turntable" else _FIXED_RGB
    r, g, b = palette[k % len(palette)]
    return (r << 24) | (g << 16) | (b << 8) | 0xFF


def _entity_part(name: str) -> str:
    import rerun as rr

    return rr.escape_entity_path_part(name)


def _log_parts(rec: rr.RecordingStream, assembly: Assembly, turntable_deg: float) -> list[str]:
    import rerun as rr

    rec.log(
        "world/lander/turntable",
        rr.Transform3D(
            rotation_axis_angle=rr.RotationAxisAngle(axis=[0.0, 0.0, 1.0], degrees=turntable_deg)
        ),
        static=True,
    )
    paths = []
    counters = {"fixed": 0, "turntable": 0}
    for part in assembly.parts:
        pos, tri, nrm = _flat_mesh(part.mesh)
        base = "world/lander/turntable/parts" if part.on_turntable else "world/lander/parts"
        path = f"{base}/{_entity_part(part.name)}"
        color = _part_color(part.group, counters[part.group])
        counters[part.group] += 1
        rec.log(
            path,
            rr.Mesh3D(
                vertex_positions=pos,
                triangle_indices=tri,
                vertex_normals=nrm,
                albedo_factor=color,
            ),
            static=True,
        )
        paths.append(path)
    return paths


def _cell_quads(layout: Layout) -> tuple[NDArray[np.float32], NDArray[np.uint32], NDArray[Any]]:
    corners = np.asarray(layout.corners_m) + CELL_LIFT_M * np.asarray(layout.normal)[:, None, :]
    pos = corners.reshape(-1, 3).astype(np.float32)
    base = 4 * np.arange(layout.n_cells, dtype=np.uint32)[:, None]
    quad = np.array([[0, 1, 2, 0, 2, 3]], dtype=np.uint32)
    tri = (base + quad).reshape(-1, 3)
    normals = np.repeat(np.asarray(layout.normal, dtype=np.float32), 4, axis=0)
    return pos, tri.astype(np.uint32), normals


def _mask_samples(
    layout: Layout, masks: CellMasks, max_points: int
) -> tuple[NDArray[np.int64], NDArray[np.float32], int]:
    """A regular subsample of the mask samples: flat sample indices, 3D positions and
    the stride (every ``stride``-th sample along both cell axes)."""
    from lusee_geom.shading import sample_uv

    total = masks.n_samples
    stride = max(1, math.ceil(math.sqrt(total / max(1, max_points))))
    idx, pts = [], []
    for i in range(masks.n_cells):
        n_v, n_u = (int(x) for x in masks.shapes[i])
        rows = np.arange(min(stride // 2, n_v - 1), n_v, stride)
        cols = np.arange(min(stride // 2, n_u - 1), n_u, stride)
        gu, gv = sample_uv(n_v, n_u)
        rr_, cc = np.meshgrid(rows, cols, indexing="ij")
        idx.append(int(masks.offsets[i]) + (rr_ * n_u + cc).ravel())
        p = (
            layout.center_m[i]
            + gu[rr_, cc].reshape(-1, 1) * layout.width_m[i] * layout.u[i]
            + gv[rr_, cc].reshape(-1, 1) * layout.height_m[i] * layout.v[i]
            + MASK_LIFT_M * layout.normal[i]
        )
        pts.append(p)
    return np.concatenate(idx).astype(np.int64), np.concatenate(pts).astype(np.float32), stride


def _mask_classes(
    masks: CellMasks, idx: NDArray[np.int64], sun_on: NDArray[np.bool_]
) -> NDArray[np.uint16]:
    """(n_t, n_points) class ids: 0 no sun on the cell, 1 lit sample, 2 shaded sample."""
    packed = masks.packed
    bits = (packed[:, idx // 8] >> (idx % 8).astype(np.uint8)) & np.uint8(1)
    out = np.where(bits.astype(bool), np.uint16(1), np.uint16(2))
    return np.where(sun_on, out, np.uint16(0)).astype(np.uint16)


# =============================================================== series
def _as_frame(series: Any) -> pd.DataFrame:
    import pandas as pd

    if hasattr(series, "panels_frame") and not isinstance(series, pd.DataFrame):
        series = series.panels_frame()
    if not isinstance(series, pd.DataFrame):
        raise InputError(
            f"expected a pandas DataFrame, got {type(series).__name__}",
            source="series",
        )
    return series


def _series_rows(
    frame: pd.DataFrame, table: ShadingTable
) -> tuple[NDArray[Any] | None, NDArray[np.int64] | None]:
    """The times (or steps) of the series rows."""
    import pandas as pd

    n = len(frame)
    if "time_utc" in frame.columns:
        times = utc_vector(frame["time_utc"], "time_utc", "series")
    elif isinstance(frame.index, pd.DatetimeIndex):
        times = utc_vector(frame.index, "index", "series")
    elif "step" in frame.columns or frame.index.name == "step":
        raw = frame["step"] if "step" in frame.columns else frame.index.to_series()
        steps = pd.to_numeric(raw, errors="coerce").to_numpy(dtype=float)
        if not np.all(np.isfinite(steps)) or np.any(steps != np.round(steps)):
            raise InputError("expected integer steps", source="series", field="step")
        steps_i = steps.astype(np.int64)
        if table.index_name == "time_utc":
            if np.any((steps_i < 0) | (steps_i >= table.n_steps)):
                raise InputError(
                    f"expected steps in [0, {table.n_steps}) of the shading table",
                    source="series",
                    field="step",
                )
            return table.index[steps_i], None
        return None, steps_i
    else:
        if n != table.n_steps:
            raise InputError(
                f"series has {n} rows and no time_utc column: expected {table.n_steps} rows, "
                "one per shading-table step (or a time_utc column)",
                source="series",
                field="time_utc",
            )
        if table.index_name == "time_utc":
            return np.asarray(table.index), None
        return None, np.asarray(table.index, dtype=np.int64)
    if table.index_name != "time_utc":
        raise InputError(
            "a step-indexed shading table (from a sun CSV) has no times: give the series a "
            "step column or one row per step",
            source="series",
            field="time_utc",
        )
    return times, None


def _series_columns(frame: pd.DataFrame) -> list[tuple[str, str, NDArray[Any]]]:
    """(column, group, values) for every column to log, in frame order."""
    import pandas as pd

    out = []
    for col in frame.columns:
        name = str(col)
        if name in _INDEX_COLUMNS:
            continue
        s = frame[col]
        dtype = s.dtype
        if pd.api.types.is_bool_dtype(dtype):
            out.append((name, "flags", s.to_numpy(dtype=float, na_value=np.nan)))
        elif pd.api.types.is_numeric_dtype(dtype):
            out.append((name, series_group(name), s.to_numpy(dtype=float, na_value=np.nan)))
        elif _is_text_dtype(dtype):
            values = s.astype(object).where(s.notna(), None).to_numpy(dtype=object)
            if all(v is None or isinstance(v, str) for v in values):
                # missing or empty text (e.g. no safe-mode reason): a gap in the lane
                values = np.array([v if v else None for v in values], dtype=object)
                out.append((name, "state", values))
            elif all(v is None or isinstance(v, bool | np.bool_) for v in values):
                vals = np.array([np.nan if v is None else float(v) for v in values])
                out.append((name, "flags", vals))
        # datetimes and other kinds: not a time series to plot
    return out


def _state_changes(values: NDArray[Any]) -> NDArray[np.intp]:
    """Rows where a text series changes (the first row always)."""
    if len(values) == 0:
        return np.zeros(0, dtype=np.intp)
    prev = values[:-1]
    nxt = values[1:]
    change = np.array([a != b for a, b in zip(prev, nxt, strict=True)], dtype=bool)
    return np.concatenate([[0], np.flatnonzero(change) + 1]).astype(np.intp)


# =============================================================== blueprint
#: The two 3D cameras (ENU, metres from the lander's body origin): no single
#: eye sees both side faces of the box, so one looks from the south-east (East
#: panel and top), one from the south-west (West panel and top).
EYES_3D: dict[str, dict[str, tuple[float, float, float]]] = {
    "from the south-east (East panel, top)": {
        "position": (2.0, -1.6, 1.5),
        "look_target": (0.0, 0.0, -0.15),
    },
    "from the south-west (West panel, top)": {
        "position": (-2.0, -1.6, 1.5),
        "look_target": (0.0, 0.0, -0.15),
    },
}
#: Entity of the lit-fraction colour bar (a static image with its labels).
LEGEND_ENTITY: str = "legend/lit_fraction"


def _whole_window(timelines: Iterable[str]) -> list[rrb.VisibleTimeRange]:
    """Visible time ranges from the first to the last logged time on every timeline."""
    import rerun.blueprint as rrb

    every = rrb.TimeRangeBoundary.infinite()
    return [rrb.VisibleTimeRange(tl, start=every, end=every) for tl in timelines]


def _whole_axis() -> rrb.TimeAxis:
    """A time axis spanning the whole recording (not the default minute around the cursor)."""
    import rerun.blueprint as rrb
    from rerun.encodings import TimeRange

    every = rrb.TimeRangeBoundary.infinite()
    return rrb.TimeAxis(view_range=TimeRange(start=every, end=every))


def legend_room(
    values: Sequence[ArrayLike],
) -> tuple[str, tuple[float, float] | None]:
    """Where a plot's legend goes and the y range that keeps it off the data.

    rerun 0.41 draws a plot's legend inside the plot, in a corner. The legend
    goes to the top corner (left or right) over the lower data in that
    sixth of the plot, and the y range gets headroom above the data for it
    (:data:`LEGEND_ROW_FRACTION` of the data span per legend row).

    Parameters
    ----------
    values : sequence of (n,) float
        The plot's series in time order (NaN allowed), one a legend row.

    Returns
    -------
    corner : str
        ``"LeftTop"`` or ``"RightTop"``.
    y_range : (float, float) or None
        ``(low, high)`` in the plot's units; None when no value is finite.
    """
    arrays = [np.asarray(v, dtype=float).reshape(-1) for v in values]
    finite = [a[np.isfinite(a)] for a in arrays]
    if not arrays or not any(f.size for f in finite):
        return "LeftTop", None
    lo = min(float(f.min()) for f in finite if f.size)
    hi = max(float(f.max()) for f in finite if f.size)
    span = hi - lo if hi > lo else max(abs(hi), 1.0)

    def edge_peak(a: NDArray[np.float64], first: bool) -> float:
        n = max(1, len(a) // 6)
        part = a[:n] if first else a[-n:]
        part = part[np.isfinite(part)]
        return float(part.max()) if part.size else -math.inf

    left = max(edge_peak(a, True) for a in arrays)
    right = max(edge_peak(a, False) for a in arrays)
    corner = "RightTop" if right < left else "LeftTop"
    rows = len(arrays)
    room = min(LEGEND_ROW_FRACTION * rows, LEGEND_MAX_FRACTION) * span
    return corner, (lo - 0.04 * span, hi + room)


#: Headroom above a plot's data per legend row, and at most [fraction of the data span].
LEGEND_ROW_FRACTION: float = 0.35
LEGEND_MAX_FRACTION: float = 1.6


def _blueprint(
    plots: dict[str, list[NDArray[np.float64]]],
    *,
    timelines: Sequence[str],
    ground_z_m: float,
) -> rrb.Blueprint:
    """Two 3D views and the colour bar (left) beside the plots (right).

    ``plots`` maps each plot's origin (``series/<group>``, ``shading``,
    ``shading/sun_el_deg``) to its series. Every plot and state lane shows the
    whole recording on every timeline (infinite visible time ranges and time
    axis), its legend in a top corner with room kept free above the data
    (:func:`legend_room`). The blueprint and selection panels start
    collapsed, the time panel open.
    """
    import rerun as rr
    import rerun.blueprint as rrb

    groups = {o.split("/", 1)[1] for o in plots if o.startswith("series/")}
    present = [g for g in SERIES_GROUPS if g in groups]
    main = {"power", "power_parts", "soc", "data", "temperature", "state"}
    ranges = _whole_window(timelines)
    axis = _whole_axis()

    def plot(origin: str, name: str, **kw: Any) -> Any:
        corner, y_range = legend_room(plots.get(origin, []))
        return rrb.TimeSeriesView(
            origin=origin,
            name=name,
            time_ranges=ranges,
            axis_x=axis,
            axis_y=None if y_range is None else rrb.ScalarAxis(range=y_range),
            plot_legend=rrb.PlotLegend(corner=getattr(rrb.components.Corner2D, corner)),
            **kw,
        )

    def view(group: str) -> Any:
        origin = f"series/{group}"
        name = _GROUP_TITLES[group]
        if group == "state":
            return rrb.StateTimelineView(
                origin=origin, name=name, time_ranges=ranges, time_view=axis
            )
        return plot(origin, name)

    shading = plot(
        "shading",
        "lit / disk fraction [-]",
        contents=["+ $origin/lit_fraction/**", "+ $origin/disk_fraction"],
    )
    sun_el = plot("shading/sun_el_deg", "sun elevation [deg]")
    rows = [view(g) for g in present if g in main and not g.startswith("power")]
    power = [view(g) for g in ("power", "power_parts") if g in present]
    if power:
        rows.insert(0, power[0] if len(power) == 1 else rrb.Tabs(*power))
    year = [
        plot(f"year/{g}", f"year by lunation: {_YEAR_TITLES[g]}")
        for g in _YEAR_TITLES
        if f"year/{g}" in plots
    ]
    rows.append(rrb.Tabs(shading, sun_el, *year, *[view(g) for g in present if g not in main]))
    grid = rrb.LineGrid3D(
        visible=True, spacing=0.5, plane=rr.components.Plane3D([0.0, 0.0, 1.0], ground_z_m)
    )
    spatial = [
        rrb.Spatial3DView(
            origin="world",
            name=name,
            eye_controls=rrb.EyeControls3D(eye_up=[0.0, 0.0, 1.0], **eye),
            line_grid=grid,
        )
        for name, eye in EYES_3D.items()
    ]
    colorbar = rrb.Spatial2DView(
        origin=LEGEND_ENTITY,
        name="cell colour: lit fraction [-]",
        visual_bounds=rrb.VisualBounds2D(
            x_range=[-12.0, _COLORBAR_PX[0] * 1.3], y_range=[-2.0, _COLORBAR_PX[1] * 2.2]
        ),
    )
    panel = (
        rrb.TimePanel(timeline="time", playback_speed=PLAYBACK_SPEED, state="collapsed")
        if "time" in timelines
        else rrb.TimePanel(timeline="step", fps=4.0, state="collapsed")
    )
    left = rrb.Vertical(rrb.Horizontal(*spatial), colorbar, row_shares=[6, 1], name="instrument")
    return rrb.Blueprint(
        rrb.Horizontal(left, rrb.Vertical(*rows, name="time series"), column_shares=[1, 1]),
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
        panel,
    )


#: Colour bar image size [px] (width, height).
_COLORBAR_PX: tuple[int, int] = (256, 16)


def _log_colorbar(rec: rr.RecordingStream) -> None:
    """The lit-fraction colour bar (static): 0 shaded ... 1 lit, and the night colour."""
    import rerun as rr

    width, height = _COLORBAR_PX
    lit = np.linspace(0.0, 1.0, width)[None, :]
    packed = lit_colors(lit, np.ones_like(lit), np.ones(1))[0]
    rgb = np.stack([(packed >> s) & 0xFF for s in (24, 16, 8)], axis=-1).astype(np.uint8)
    image = np.repeat(rgb[None, :, :], height, axis=0)
    swatch = width // 8
    night = np.full((height, swatch, 3), [(_NIGHT_RGBA >> s) & 0xFF for s in (24, 16, 8)])
    rec.log(f"{LEGEND_ENTITY}/bar", rr.Image(image), static=True)
    rec.log(
        f"{LEGEND_ENTITY}/night",
        rr.Image(night.astype(np.uint8)),
        rr.Transform3D(translation=[width + swatch, 0.0, 0.0]),
        static=True,
    )
    ticks = [0.0, 0.25, 0.5, 0.75, 1.0]
    rec.log(
        f"{LEGEND_ENTITY}/ticks",
        rr.Points2D(
            [[t * (width - 1), height + 1.0] for t in ticks]
            + [[width + 1.5 * swatch, height + 1.0]],
            radii=0.5,
            labels=["0 shaded", "0.25", "0.5", "0.75", "1 lit", "no sun"],
            show_labels=True,
            colors=0xFFFFFFFF,
        ),
        static=True,
    )


# =============================================================== the recording
def _check_out(out_path: str | os.PathLike[str]) -> Path:
    from lusee_geom.fileio import checked_suffix

    if not isinstance(out_path, str | os.PathLike):
        raise InputError(
            f"expected a file path ending in .rrd, got {type(out_path).__name__}", source="--out"
        )
    path = Path(out_path)
    checked_suffix(path, (".rrd",), "--out")
    if path.is_dir():
        raise InputError(f"{path} is a directory; expected a file ending in .rrd", source="--out")
    return path


def _send_scalars(
    rec: rr.RecordingStream,
    path: str,
    indexes: list[rr.TimeColumn],
    values: NDArray[np.float64],
    *,
    name: str,
    color: int,
) -> None:
    import rerun as rr

    rec.log(path, rr.SeriesLines(names=name, colors=color, widths=1.5), static=True)
    rec.send_columns(path, indexes=indexes, columns=rr.Scalars.columns(scalars=values))


#: Plot titles of the year-by-lunation groups (:func:`year_group`).
_YEAR_TITLES: dict[str, str] = {"data": "data [GB]", "hours": "hours [h]", "other": "other"}


def year_group(column: str) -> str:
    """The year plot of a per-lunation column: ``data`` ([GB]), ``hours`` ([h]) or
    ``other`` (SOC, temperatures, counts)."""
    name = column.lower()
    if name.endswith("_gb"):
        return "data"
    if name.endswith("_h"):
        return "hours"
    return "other"


def _year_columns(year: pd.DataFrame) -> list[tuple[str, str, NDArray[Any], NDArray[Any]]]:
    """(group, column, lunation start times, values) of every numeric column."""
    import pandas as pd

    if "start_utc" not in year.columns:
        raise InputError(
            "expected a start_utc column (one row per lunation)", source="year", field="start_utc"
        )
    times = utc_vector(year["start_utc"], "start_utc", "year")
    out = []
    for col in year.columns:
        name = str(col)
        if name in ("start_utc", "cycle") or not pd.api.types.is_numeric_dtype(year[col]):
            continue
        if pd.api.types.is_bool_dtype(year[col]):
            continue
        values = year[col].to_numpy(dtype=float, na_value=np.nan)
        out.append((year_group(name), name, times, values))
    return out


def _log_year(
    rec: rr.RecordingStream,
    columns: list[tuple[str, str, NDArray[Any], NDArray[Any]]],
    sunrise: np.datetime64 | None,
) -> None:
    """Per-lunation points, one series per column, at each lunation's start."""
    import rerun as rr

    for k, (group, name, times, values) in enumerate(columns):
        path = f"year/{group}/{_entity_part(name)}"
        color = _SERIES_RGB[k % len(_SERIES_RGB)]
        rec.log(path, rr.SeriesPoints(names=name, colors=color, marker_sizes=4.0), static=True)
        _send_scalars(
            rec, path, _step_indexes(times, None, sunrise), values, name=name, color=color
        )


def record_playback(
    out_path: str | os.PathLike[str],
    *,
    assembly: Assembly,
    layout: Layout,
    table: ShadingTable,
    turntable_deg: float = 0.0,
    series: pd.DataFrame | PowerResult | None = None,
    masks: CellMasks | None = None,
    sunrise_utc: str | np.datetime64 | _dt.datetime | None = None,
    outlines: bool = True,
    spawn: bool = False,
    progress: bool = False,
    max_mask_points: int = MAX_MASK_POINTS,
    year: pd.DataFrame | None = None,
) -> Path:
    """Write a rerun recording (``.rrd``) of the instrument over the table's window.

    Static geometry is logged once (``static=True``); per step only what
    changes (cell colours, sun and light arrows, shadow outlines, mask
    classes), all with ``send_columns``. See the module docstring for the
    entity paths and timelines.

    Parameters
    ----------
    out_path : str or path-like
        The recording, ending in ``.rrd``. Written atomically: to a temporary
        file in the same folder, flushed and closed, then renamed over
        ``out_path``.
    assembly : lusee_geom.assembly.Assembly
        The parts (body frame, turntable angle 0).
    layout : lusee_geom.layout.Layout
        The PV cells; the table is matched to them by ``cell_id``.
    table : lusee_geom.tables.ShadingTable
        ``(n_t, n_cells)`` lit fractions and incidence, ``(n_t,)`` disk
        fraction and body-frame sun azimuth/elevation [deg]. Its metadata
        ``yaw_deg``, ``pitch_deg``, ``roll_deg`` [deg] (when present) place
        the lander in the ENU root.
    turntable_deg : float [deg]
        Turntable angle of the geometry; must match the table's
        ``turntable_deg`` metadata when it has one.
    series : pandas.DataFrame or lusee_sim.power.PowerResult, optional
        Time series to plot: a ``time_utc`` column (or a DatetimeIndex, or a
        ``step`` column for a step-indexed table), else exactly one row per
        table step. Numeric and boolean columns become scalar series, text
        columns (``mode``) state lanes; e.g. ``PowerResult.panels_frame()``
        (``power_<panel>_W``, ``power_total_W``) or ConOps columns (``mode``,
        ``load_W``, ``pv_power_W``, ``soc`` [-], ``bus_voltage_V``,
        ``stored_GB``, ``enclosure_temperature_C``, ``in_pass``). Its rows
        need not fall on the table's steps.
    masks : lusee_geom.tables.CellMasks, optional
        Ray-traced sun masks ``(n_t, n_samples)`` in the table's cell order;
        default ``table.masks``. Drawn as up to ``max_mask_points`` sample
        points (a regular subsample of every cell's grid).
    sunrise_utc : str, numpy.datetime64 or datetime, optional
        Zero of the ``hours_from_sunrise`` timeline (UTC); default
        :func:`default_sunrise` (the first step on which the disk rises).
    outlines : bool
        Draw the exact shadow outlines (:func:`shadow_outlines`, about 1 s
        for a lunar day at 15 min).
    spawn : bool
        After writing, open the file in a detached rerun viewer if
        :func:`viewer_available`; otherwise just write it.
    progress : bool
        A progress bar (stages) on stderr.
    max_mask_points : int
        Budget of mask sample points per step (>= 1).
    year : pandas.DataFrame, optional
        One row per lunation (e.g. the ConOps seasonal view, ``OUT.seasons.csv``):
        a ``start_utc`` column and numeric columns, drawn as points per lunation
        under ``year/<group>/<column>`` (:func:`year_group`: data [GB], hours [h],
        other) in their own plots, over the whole year even when the 3D covers
        less. Time-indexed tables only.

    Returns
    -------
    pathlib.Path
        ``out_path``.

    Raises
    ------
    InputError
        ``out_path`` not ending in ``.rrd`` (source ``--out``); table cells
        that do not match the layout; a turntable angle other than the
        table's; masks of another shape; a series without times and of
        another length than the table, or with bad times; a bad sunrise.
    """
    import rerun as rr
    from tqdm.auto import tqdm

    from lusee_geom.fileio import atomic_path

    path = _check_out(out_path)
    if not (isinstance(max_mask_points, int | np.integer) and max_mask_points >= 1):
        raise InputError(
            f"expected an integer >= 1, got {max_mask_points!r}", field="max_mask_points"
        )
    try:
        turntable_deg = float(turntable_deg)
    except (TypeError, ValueError):
        turntable_deg = math.nan
    if not math.isfinite(turntable_deg):
        raise InputError("expected a finite angle [deg]", field="turntable_deg")
    table_tt = _float_meta(table, "turntable_deg")
    if table_tt is not None and abs(table_tt - turntable_deg) > 1e-9:
        raise InputError(
            f"the shading table was computed at turntable {table_tt:g} deg, the geometry is "
            f"posed at {turntable_deg:g} deg: expected the same angle",
            field="turntable_deg",
        )

    # cells in the layout's order; masks follow the table's order
    pos = {c: i for i, c in enumerate(table.cell_id.tolist())}
    given_masks = masks
    table = table.reordered_to(layout, source="shading table")
    if given_masks is not None:
        if given_masks.n_steps != table.n_steps or given_masks.n_cells != table.n_cells:
            raise InputError(
                f"expected masks of {table.n_steps} steps x {table.n_cells} cells, got "
                f"{given_masks.n_steps} x {given_masks.n_cells}",
                field="masks",
            )
        order = np.array([pos[str(c)] for c in layout.cell_id.tolist()], dtype=np.intp)
        masks = given_masks.take(order)
    else:
        masks = table.masks

    has_time = table.index_name == "time_utc"
    if has_time:
        sunrise = (
            utc_scalar(sunrise_utc, "sunrise_utc")
            if sunrise_utc is not None
            else default_sunrise(table)
        )
        times: NDArray[Any] | None = np.asarray(table.index)
        steps: NDArray[np.int64] | None = None
    else:
        sunrise = None
        times, steps = None, np.asarray(table.index, dtype=np.int64)
    indexes = _step_indexes(times, steps, sunrise)

    series_cols: list[tuple[str, str, NDArray[Any]]] = []
    series_rows: tuple[Any, Any, Any] = (None, None, None)
    if series is not None:
        frame = _as_frame(series)
        s_times, s_steps = _series_rows(frame, table)
        series_rows = (s_times, s_steps, sunrise)
        series_cols = _series_columns(frame)

    table_series = _table_series(table, layout)
    year_cols = _year_columns(year) if year is not None and has_time else []
    plots = _plot_values(table_series, series_cols)
    for group, _, _, values in year_cols:
        plots.setdefault(f"year/{group}", []).append(values)
    blueprint = _blueprint(
        plots,
        timelines=[c.timeline_name() for c in indexes],
        ground_z_m=float(assembly.bounds_m[0, 2]),
    )
    stages = 5 + int(outlines) + int(masks is not None)
    quiet = None if progress else True  # tqdm: None = only on a terminal
    bar = tqdm(total=stages, desc="playback", unit="stage", disable=quiet, leave=False)
    # a dedicated stream, never the global one: reentrant, nothing leaks between calls
    rec = rr.RecordingStream(APPLICATION_ID, recording_id=str(uuid.uuid4()))
    try:
        with atomic_path(path) as tmp:
            rec.save(tmp, default_blueprint=blueprint)
            try:
                rec.send_recording_name(
                    f"{table.metadata.get('scenario', 'lusee')}: "
                    f"{table.n_steps} steps x {table.n_cells} cells"
                )
                _log_geometry(rec, assembly, layout, table, turntable_deg)
                _log_colorbar(rec)
                bar.update()
                _log_steps(
                    rec, assembly, layout, table, masks, indexes, turntable_deg,
                    outlines=outlines, max_mask_points=int(max_mask_points), bar=bar,
                )  # fmt: skip
                _log_table_series(rec, table_series, indexes)
                bar.update()
                _log_series(rec, series_cols, series_rows)
                _log_year(rec, year_cols, sunrise)
                bar.update()
                rec.flush()
            finally:
                # closes the file (and writes its footer) before it is renamed or removed
                rec.disconnect()
    finally:
        bar.close()
    if spawn:
        _spawn_viewer(path)
    return path


def _log_geometry(
    rec: rr.RecordingStream,
    assembly: Assembly,
    layout: Layout,
    table: ShadingTable,
    turntable_deg: float,
) -> None:
    """Everything static: frames, part meshes, the cell mesh and edges."""
    import rerun as rr

    from lusee_geom.frames import enu_from_body

    attitude = {k: _float_meta(table, k) or 0.0 for k in ("yaw_deg", "pitch_deg", "roll_deg")}
    rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    rec.log("world/lander", rr.Transform3D(mat3x3=enu_from_body(**attitude)), static=True)
    _log_parts(rec, assembly, turntable_deg)
    pos, tri, nrm = _cell_quads(layout)
    rec.log(
        "world/lander/cells",
        rr.Mesh3D(vertex_positions=pos, triangle_indices=tri, vertex_normals=nrm),
        static=True,
    )
    quads = pos.reshape(-1, 4, 3)
    rings = np.concatenate([quads, quads[:, :1]], axis=1)
    rec.log(
        "world/lander/cells/edges",
        rr.LineStrips3D(list(rings), radii=0.0008, colors=_EDGE_RGBA),
        static=True,
    )


def _log_steps(
    rec: rr.RecordingStream,
    assembly: Assembly,
    layout: Layout,
    table: ShadingTable,
    masks: CellMasks | None,
    indexes: list[rr.TimeColumn],
    turntable_deg: float,
    *,
    outlines: bool,
    max_mask_points: int,
    bar: Any,
) -> None:
    """Everything that changes per step, one ``send_columns`` per entity."""
    import rerun as rr

    from lusee_geom.frames import vector_from_az_el

    n_t, n_c = table.n_steps, table.n_cells
    sun = vector_from_az_el(table.sun_az_deg, table.sun_el_deg)  # NaN where unknown
    known = np.isfinite(sun).all(axis=1)
    sun = np.where(known[:, None], sun, 0.0)  # unknown: a zero-length arrow
    up = (table.disk_fraction > 0.0) & known

    # cell colours by lit fraction (4 vertices a cell)
    colors = lit_colors(table.lit_fraction, table.cos_incidence, table.disk_fraction)
    rec.send_columns(
        "world/lander/cells",
        indexes=indexes,
        columns=rr.Mesh3D.columns(
            vertex_colors=np.repeat(colors, 4, axis=1).reshape(-1)
        ).partition(np.full(n_t, 4 * n_c)),
    )
    bar.update()

    # the sun arrow and the light bundle
    rec.log(
        "world/lander/sun",
        rr.Arrows3D.from_fields(origins=[[0.0, 0.0, 0.0]], radii=0.01, labels="sun"),
        static=True,
    )
    rec.send_columns(
        "world/lander/sun",
        indexes=indexes,
        columns=rr.Arrows3D.columns(
            vectors=(SUN_ARROW_M * sun).astype(np.float32),
            colors=np.where(up, _SUN_UP_RGBA, _SUN_DOWN_RGBA).astype(np.uint32),
        ),
    )
    origins, vectors, counts = _light_bundle(sun, up)
    rec.log(
        "world/lander/light", rr.Arrows3D.from_fields(radii=0.004, colors=_LIGHT_RGBA), static=True
    )
    rec.send_columns(
        "world/lander/light",
        indexes=indexes,
        columns=rr.Arrows3D.columns(origins=origins, vectors=vectors).partition(counts),
    )
    bar.update()

    if outlines:
        strips, counts = shadow_outlines(
            assembly, layout, sun, turntable_deg=turntable_deg, active=up
        )
        rec.log(
            "world/lander/shadows",
            rr.LineStrips3D.from_fields(radii=OUTLINE_RADIUS_M, colors=_OUTLINE_RGBA),
            static=True,
        )
        rec.send_columns(
            "world/lander/shadows",
            indexes=indexes,
            columns=rr.LineStrips3D.columns(strips=strips).partition(counts),
        )
        bar.update()

    if masks is not None:
        idx, pts, stride = _mask_samples(layout, masks, max_mask_points)
        cell_of = np.searchsorted(masks.offsets, idx, side="right") - 1
        sun_on = (table.cos_incidence[:, cell_of] > 0.0) & up[:, None]
        classes = _mask_classes(masks, idx, sun_on)
        rec.log(
            "world/lander/masks",
            rr.AnnotationContext(
                [
                    rr.AnnotationInfo(0, "no sun", (70, 70, 90)),
                    rr.AnnotationInfo(1, "lit", (255, 230, 90)),
                    rr.AnnotationInfo(2, "shaded", (40, 90, 230)),
                ]
            ),
            static=True,
        )
        rec.log(
            "world/lander/masks",
            rr.Points3D(pts, radii=0.3e-3 * stride * masks.resolution_mm),
            static=True,
        )
        rec.send_columns(
            "world/lander/masks",
            indexes=indexes,
            columns=rr.Points3D.columns(class_ids=classes.reshape(-1)).partition(
                np.full(n_t, len(idx))
            ),
        )
        bar.update()


def _light_bundle(
    s: NDArray[np.float64], up: NDArray[np.bool_]
) -> tuple[NDArray[np.float32], NDArray[np.float32], NDArray[np.int64]]:
    """Parallel arrows along the light direction (3 x 3 grid across the beam) per step."""
    n_t = len(s)
    helper = np.where(np.abs(s[:, 2:3]) < 0.9, [[0.0, 0.0, 1.0]], [[1.0, 0.0, 0.0]])
    a = np.cross(s, helper)
    na = np.linalg.norm(a, axis=1, keepdims=True)
    a = np.divide(a, na, out=np.zeros_like(a), where=na > 0)
    b = np.cross(s, a)
    grid = np.array([(i, j) for i in (-1, 0, 1) for j in (-1, 0, 1)], dtype=float) * 0.45
    k = len(grid)
    o = (
        LIGHT_DISTANCE_M * s[:, None, :]
        + grid[None, :, 0, None] * a[:, None, :]
        + grid[None, :, 1, None] * b[:, None, :]
    )
    v = np.broadcast_to(-(LIGHT_DISTANCE_M - SUN_ARROW_M * 0.55) * s[:, None, :], o.shape)
    counts = np.where(up, k, 0).astype(np.int64)
    keep = np.repeat(up, k)
    return (
        o.reshape(-1, 3)[keep].astype(np.float32),
        v.reshape(-1, 3)[keep].astype(np.float32),
        counts if n_t else np.zeros(0, dtype=np.int64),
    )


def _table_series(
    table: ShadingTable, layout: Layout
) -> list[tuple[str, str, int, NDArray[np.float64]]]:
    """(entity, name, colour, values) of the series drawn from the shading table."""
    area = np.asarray(layout.area_m2)
    facing = table.cos_incidence > 0.0
    out = []
    for j, panel in enumerate(layout.panels):
        sel = np.asarray(layout.panel) == panel
        w = area[sel][None, :] * facing[:, sel]
        total = w.sum(axis=1)
        lit = np.divide(
            (w * table.lit_fraction[:, sel]).sum(axis=1),
            total,
            out=np.full(table.n_steps, np.nan),
            where=total > 0,
        )
        out.append(
            (
                f"shading/lit_fraction/{_entity_part(panel)}",
                f"lit fraction {panel}",
                _SERIES_RGB[j % len(_SERIES_RGB)],
                lit,
            )
        )
    out.append(("shading/disk_fraction", "disk fraction", 0x7F7F7FFF, table.disk_fraction))
    out.append(("shading/sun_el_deg", "sun elevation [deg]", 0xBCBD22FF, table.sun_el_deg))
    return [(e, n, c, np.asarray(v, dtype=float)) for e, n, c, v in out]


def _plot_values(
    table_series: list[tuple[str, str, int, NDArray[np.float64]]],
    series_cols: list[tuple[str, str, NDArray[Any]]],
) -> dict[str, list[NDArray[np.float64]]]:
    """Plot origin -> the series it shows (for :func:`legend_room`)."""
    plots: dict[str, list[NDArray[np.float64]]] = {}
    for entity, _, _, values in table_series:
        origin = entity if entity == "shading/sun_el_deg" else "shading"
        plots.setdefault(origin, []).append(values)
    for _, group, values in series_cols:
        plots.setdefault(f"series/{group}", [])
        if group != "state":
            plots[f"series/{group}"].append(np.asarray(values, dtype=float))
    return plots


def _log_table_series(
    rec: rr.RecordingStream,
    series: list[tuple[str, str, int, NDArray[np.float64]]],
    indexes: list[rr.TimeColumn],
) -> None:
    for entity, name, color, values in series:
        _send_scalars(rec, entity, indexes, values, name=name, color=color)


def _log_series(
    rec: rr.RecordingStream,
    columns: list[tuple[str, str, NDArray[Any]]],
    rows_spec: tuple[Any, Any, Any],
) -> None:
    import rerun as rr

    if not columns:
        return
    indexes = _step_indexes(*rows_spec)
    k = 0
    for name, group, values in columns:
        path = f"series/{group}/{_entity_part(name)}"
        if group == "state":
            rows = _state_changes(values)
            labels = sorted({v for v in values if v is not None})
            rec.log(
                path,
                rr.StateConfiguration(
                    values=labels,
                    colors=np.array(
                        [_STATE_RGB[i % len(_STATE_RGB)] for i in range(len(labels))],
                        dtype=np.uint32,
                    ),
                ),
                static=True,
            )
            if rows.size == 0:
                continue
            sub = _step_indexes(*rows_spec, rows=rows)
            states = [values[r] for r in rows]
            known = [str(v) for v in states if v is not None]
            # a missing value is an empty batch: a gap in the state lane
            lengths = np.array([0 if v is None else 1 for v in states], dtype=np.int64)
            rec.send_columns(
                path,
                indexes=sub,
                columns=rr.StateChange.columns(state=known).partition(lengths),
            )
            continue
        _send_scalars(
            rec, path, indexes, values, name=name, color=_SERIES_RGB[k % len(_SERIES_RGB)]
        )
        k += 1


# =============================================================== the scenario job
def write_playback(
    out_path: str | os.PathLike[str],
    *,
    assembly: Assembly,
    layout: Layout,
    table: ShadingTable,
    turntable_deg: float = 0.0,
    power: Any = None,
    series: pd.DataFrame | None = None,
    outlines: bool = True,
    spawn: bool = False,
    progress: bool = True,
    from_cache: bool = False,
    year: pd.DataFrame | None = None,
) -> dict[str, Any]:
    """Write the recording of computed results: the ``lusee playback`` job's last step.

    Parameters
    ----------
    out_path : str or path-like
        ``.rrd`` file.
    assembly, layout, table, turntable_deg
        As in :func:`record_playback`.
    power : lusee_sim.power.PowerResult, optional
        Its per-panel and total power join the series.
    series : pandas.DataFrame, optional
        More series (e.g. ConOps), see :func:`record_playback`.
    outlines, spawn, progress : bool
        As in :func:`record_playback`.
    from_cache : bool
        Whether the shading came from the cache (reported).
    year : pandas.DataFrame, optional
        One row per lunation, see :func:`record_playback`.

    Returns
    -------
    dict
        ``path`` (Path), ``n_steps``, ``n_cells``, ``start_utc``, ``stop_utc``,
        ``method``, ``from_cache`` (shading), ``spawned`` (a viewer was
        started), ``elapsed_s``, ``screenshot_times`` (:func:`screenshot_times`, ISO UTC),
        ``text`` (one printable line).
    """
    import pandas as pd

    t0 = time.perf_counter()
    path = _check_out(out_path)
    frames = []
    if power is not None:
        frames.append(power.panels_frame())
    if series is not None:
        frames.append(_as_frame(series))
    merged = None
    if len(frames) == 1:
        merged = frames[0]
    elif len(frames) == 2:
        merged = _merge_series(frames[0], frames[1], table)
    if merged is not None:
        merged = _within_window(merged, table)
    record_playback(
        path,
        assembly=assembly,
        layout=layout,
        table=table,
        turntable_deg=turntable_deg,
        series=merged,
        masks=table.masks,
        outlines=outlines,
        spawn=False,
        progress=progress,
        year=year,
    )
    spawned = _spawn_viewer(path) if spawn else False
    elapsed = time.perf_counter() - t0
    first = pd.Timestamp(table.index[0]) if table.index_name == "time_utc" else None
    last = pd.Timestamp(table.index[-1]) if table.index_name == "time_utc" else None
    text = (
        f"wrote {path}: {table.n_steps} steps x {table.n_cells} cells"
        + (f" from {first:%Y-%m-%dT%H:%M} to {last:%Y-%m-%dT%H:%M} UTC" if first else "")
        + f" in {elapsed:.1f} s"
        + ("; viewer started" if spawned else "")
        + ("" if spawned or not spawn else "; no display or rerun viewer: open it with "
           f"rerun {path}")
    )  # fmt: skip
    return {
        "path": path,
        "n_steps": table.n_steps,
        "n_cells": table.n_cells,
        "start_utc": None if first is None else first.isoformat(),
        "stop_utc": None if last is None else last.isoformat(),
        "method": table.metadata.get("method", ""),
        "from_cache": from_cache,
        "spawned": spawned,
        "elapsed_s": round(elapsed, 3),
        "screenshot_times": [iso_utc_seconds(t) for t in screenshot_times(table)],
        "text": text,
    }


def _within_window(frame: pd.DataFrame, table: ShadingTable) -> pd.DataFrame:
    """The series rows inside the table's time window (all rows for a step-indexed table)."""
    if table.index_name != "time_utc" or len(frame) == 0:
        return frame
    times, _ = _series_rows(frame, table)
    if times is None:
        return frame
    t = np.asarray(times, dtype="datetime64[ns]")
    keep = (t >= table.index[0]) & (t <= table.index[-1])
    return frame if keep.all() else frame.iloc[np.flatnonzero(keep)]


def screenshot_times(table: ShadingTable, elevation_deg: float = 10.0) -> list[np.datetime64]:
    """Three telling moments of the first lunar day for 3D screenshots.

    The first steps on which the body-frame sun elevation rises above and
    sets below ``elevation_deg`` (long shadows) and the step of highest sun
    between them. Empty for a step-indexed table or a sun that never gets
    that high.

    Parameters
    ----------
    table : lusee_geom.tables.ShadingTable
    elevation_deg : float [deg]

    Returns
    -------
    list of numpy.datetime64[ns]
        UTC, in time order.
    """
    if table.index_name != "time_utc":
        return []
    high = np.nan_to_num(np.asarray(table.sun_el_deg, dtype=float), nan=-90.0) > elevation_deg
    if not high.any():
        return []
    rise = int(np.flatnonzero(high)[0])
    low = np.flatnonzero(~high[rise:])
    end = rise + int(low[0]) - 1 if low.size else table.n_steps - 1
    noon = rise + int(np.argmax(np.asarray(table.sun_el_deg)[rise : end + 1]))
    return [table.index[i] for i in sorted({rise, noon, end})]


def _merge_series(a: pd.DataFrame, b: pd.DataFrame, table: ShadingTable) -> pd.DataFrame:
    """Two series frames on one time column (outer join on time_utc)."""
    import pandas as pd

    def with_time(f: pd.DataFrame) -> pd.DataFrame:
        t, _ = _series_rows(f, table)
        out = f.drop(columns=[c for c in _INDEX_COLUMNS if c in f.columns]).copy()
        out.index = pd.DatetimeIndex(t, name="time_utc")
        return out

    fa, fb = with_time(a), with_time(b)
    dup = sorted(set(fa.columns) & set(fb.columns))
    if dup:
        raise InputError(
            f"series columns {', '.join(dup)} given twice (also computed by the PV model)",
            source="series",
            field=dup[0],
        )
    merged = fa.join(fb, how="outer").sort_index()
    return merged.reset_index()
