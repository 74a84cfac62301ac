"""Shading exports for other PV tools: PVsyst, SAM (System Advisor Model) and pvlib.

Every export is in the lander BODY frame B (+x the nominal East face, +y
North, +z up): "azimuth" is the sun azimuth in B (from +y toward +x) and
"height" / "altitude" its elevation above the body x-y plane. For a level,
nominally aligned lander B is the site's East-North-Up frame; for a tilted or
yawed lander the tool must be given body-frame sun positions (or the tables
read as body-frame tables). Only near shading is exported (the cells' lit
fraction under the instrument's own structures); the horizon (the fraction of
the solar disk above it) belongs to the irradiance the tool computes.

Weightings, per panel (one PVsyst "orientation", one SAM subarray) or string:

* shaded fraction ``sum(A (1 - lit)) / sum(A)``: area-weighted, ``A`` the
  cell areas [m2];
* beam shading loss ``sum(A cos (1 - lit)) / sum(A cos)``: the fraction of the
  direct beam reaching the cells (``cos`` the cosine of incidence, 0 behind)
  that the shadows take. For a flat panel (one normal) both are the same.
  With the sun behind every cell (``sum(A cos) = 0``) it is undefined:
  PVsyst's table writes ``Behind``, SAM's tables 0 (no beam, nothing lost).

Formats (each checked against the tool's documented or parsed layout; see
``docs/exports.md`` for the sources):

* PVsyst near-shading factor table (:func:`pvsyst_tables`,
  :func:`write_pvsyst_tables`): one file per panel; the "shading factor" of
  PVsyst is the shaded fraction of the beam (0 = no shade, 1 = fully
  shaded); sun heights 90, 80, ..., 10 and 2 deg, azimuths -180 to 180 in 20
  deg steps with PVsyst's convention (northern hemisphere: 0 = South, East
  negative, West positive; southern hemisphere: 0 = North, East negative,
  West positive).
* SAM azimuth-by-altitude beam shading loss (:func:`sam_azal_tables`,
  :func:`write_sam_azal`): the ``shading:azal`` matrix of SAM's simulation
  core, one per subarray (panel): first row the azimuths (0 = North,
  90 = East, 180 = South), first column the altitudes, both increasing, the
  corner ignored, entries beam loss [%].
* SAM time series (:func:`sam_timeseries`, :func:`sam_hourly_8760`,
  :func:`write_sam_timeseries`): beam loss [%] per subarray and percent
  shaded per string, at the table's steps, and resampled to the 8760 hours
  of a year for SAM's hourly import.
* pvlib (:func:`pvlib_string_shading`, :func:`write_pvlib_shading`): per
  string and step the shaded fraction and the number of shaded cells (one
  bypass diode per cell: a cell is a block of
  :func:`pvlib.shading.direct_martinez`).

:func:`cell_geometry_frame` gives each cell's area, normal and centre.
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .errors import InputError
from .fileio import write_table, write_text_atomic
from .frames import vector_from_az_el

if TYPE_CHECKING:
    import pandas as pd

    from .layout import Layout
    from .lut import ShadingLUT
    from .tables import ShadingTable

__all__ = [
    "BEHIND",
    "CELL_GEOMETRY_COLUMNS",
    "PVLIB_COLUMNS",
    "PVSYST_AZIMUTHS_DEG",
    "PVSYST_HEIGHTS_DEG",
    "SAM_ALTITUDES_DEG",
    "SAM_AZIMUTHS_DEG",
    "body_azimuth_from_pvsyst",
    "cell_geometry_frame",
    "direction_shading",
    "pvlib_string_shading",
    "pvsyst_tables",
    "sam_azal_tables",
    "sam_hourly_8760",
    "sam_timeseries",
    "write_cell_geometry",
    "write_pvlib_shading",
    "write_pvsyst_tables",
    "write_sam_azal",
    "write_sam_timeseries",
]

#: PVsyst's table azimuths [deg] (its own convention, see :func:`body_azimuth_from_pvsyst`).
PVSYST_AZIMUTHS_DEG: tuple[float, ...] = tuple(float(a) for a in range(-180, 181, 20))
#: PVsyst's table sun heights [deg], in the order PVsyst prints them (90 first, 2 last).
PVSYST_HEIGHTS_DEG: tuple[float, ...] = (90.0, 80.0, 70.0, 60.0, 50.0, 40.0, 30.0, 20.0, 10.0, 2.0)
#: Default SAM azimuths [deg] from North toward East; 360 repeats 0 (SAM does not wrap).
SAM_AZIMUTHS_DEG: tuple[float, ...] = tuple(float(a) for a in range(0, 361, 10))
#: Default SAM altitudes [deg], finer near the horizon where shadows are long.
SAM_ALTITUDES_DEG: tuple[float, ...] = (
    0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 7.5, 10.0, 12.5, 15.0, 20.0, 25.0, 30.0,
    40.0, 50.0, 60.0, 70.0, 80.0, 90.0,
)  # fmt: skip
#: What PVsyst's table shows where the sun is behind the plane.
BEHIND: str = "Behind"
#: Columns of :func:`cell_geometry_frame`, in order.
CELL_GEOMETRY_COLUMNS: tuple[str, ...] = (
    "cell_id", "panel", "string_id", "area_m2", "normal_x", "normal_y", "normal_z",
    "center_x_m", "center_y_m", "center_z_m",
)  # fmt: skip
#: Columns of :func:`pvlib_string_shading` after the index column, in order.
PVLIB_COLUMNS: tuple[str, ...] = (
    "string_id", "panel", "shaded_fraction", "shaded_cells", "total_cells",
    "shaded_fraction_beam", "cos_incidence", "area_m2",
)  # fmt: skip

_FRAME_NOTE = (
    "lander body frame B (+x nominal East, +y North, +z up); azimuth from +y toward +x, "
    "elevation above the body x-y plane; equal to the site frame only for a level, "
    "aligned lander"
)
_FMT = "{:.6f}"
_CUM_DAYS = np.array([0, 31, 59, 90, 120, 151, 181, 212, 243, 273, 304, 334], dtype=np.int64)


# ============================================================== geometry
def cell_geometry_frame(layout: Layout) -> pd.DataFrame:
    """Area, sun-side normal and centre of every cell, in layout order.

    Parameters
    ----------
    layout : lusee_geom.layout.Layout

    Returns
    -------
    pandas.DataFrame
        ``n_cells`` rows, columns :data:`CELL_GEOMETRY_COLUMNS`: ``cell_id``,
        ``panel``, ``string_id`` (str), ``area_m2`` [m2], ``normal_x``,
        ``normal_y``, ``normal_z`` (unit vector in the body frame),
        ``center_x_m``, ``center_y_m``, ``center_z_m`` [m] (body frame).
    """
    import pandas as pd

    n = np.asarray(layout.normal, dtype=float)
    c = np.asarray(layout.center_m, dtype=float)
    return pd.DataFrame(
        {
            "cell_id": np.asarray(layout.cell_id).astype(str),
            "panel": np.asarray(layout.panel).astype(str),
            "string_id": np.asarray(layout.string_id).astype(str),
            "area_m2": np.asarray(layout.area_m2, dtype=float),
            "normal_x": n[:, 0],
            "normal_y": n[:, 1],
            "normal_z": n[:, 2],
            "center_x_m": c[:, 0],
            "center_y_m": c[:, 1],
            "center_z_m": c[:, 2],
        },
        columns=list(CELL_GEOMETRY_COLUMNS),
    )


# ============================================================== weighting
def _groups(layout: Layout, by: Literal["panel", "string"]) -> dict[str, NDArray[np.intp]]:
    if by == "string":
        return dict(layout.strings)
    panel = np.asarray(layout.panel).astype(str)
    return {p: np.flatnonzero(panel == p) for p in layout.panels}


def _weighted(
    lit: NDArray[np.float64],
    cos: NDArray[np.float64],
    area: NDArray[np.float64],
    groups: Mapping[str, NDArray[np.intp]],
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Per group: area-weighted shaded fraction, beam loss (NaN: no beam), mean cos.

    ``lit``, ``cos`` are ``(n, n_cells)``; the results ``(n, n_groups)``.
    """
    member = np.zeros((area.size, len(groups)))
    for k, ix in enumerate(groups.values()):
        member[ix, k] = 1.0
    a = member * area[:, None]
    a_sum = a.sum(axis=0)
    shaded = ((1.0 - lit) @ a) / a_sum
    beam = cos @ a
    lost = (cos * (1.0 - lit)) @ a
    with np.errstate(invalid="ignore", divide="ignore"):
        loss = np.where(beam > 0.0, lost / np.where(beam > 0.0, beam, 1.0), np.nan)
    return np.clip(shaded, 0.0, 1.0), np.clip(loss, 0.0, 1.0), beam / a_sum


def _lut_order(lut: ShadingLUT, layout: Layout) -> NDArray[np.intp]:
    ids = [str(c) for c in np.asarray(lut.cell_id).tolist()]
    pos = {c: i for i, c in enumerate(ids)}
    want = [str(c) for c in np.asarray(layout.cell_id).tolist()]
    missing = [c for c in want if c not in pos]
    if missing:
        shown = ", ".join(repr(c) for c in missing[:5])
        more = f" (+{len(missing) - 5} more)" if len(missing) > 5 else ""
        raise InputError(
            f"{len(missing)} layout cell(s) not in the lookup table: {shown}{more}; expected a "
            "table built for this layout",
            source=lut.metadata.get("source"),
            field="cell_id",
        )
    return np.array([pos[c] for c in want], dtype=np.intp)


def direction_shading(
    lut: ShadingLUT, layout: Layout, az_deg: ArrayLike, el_deg: ArrayLike
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Lit fraction and cosine of incidence of every cell for body-frame sun directions.

    Parameters
    ----------
    lut : lusee_geom.lut.ShadingLUT
        Built for ``layout`` (cells matched by id, in any order).
    layout : lusee_geom.layout.Layout
    az_deg, el_deg : (n,) float [deg]
        Body-frame sun azimuth (from +y toward +x) and elevation.

    Returns
    -------
    lit : (n, n_cells) float
        :meth:`~lusee_geom.lut.ShadingLUT.lit_fraction_at`, in layout order.
    cos : (n, n_cells) float
        ``n . s``, set to 0 where ``<= COS_MIN`` (sun behind the cell).

    Raises
    ------
    InputError
        A layout cell missing from the lookup table.
    """
    from .shading import COS_MIN

    order = _lut_order(lut, layout)
    s = vector_from_az_el(np.ravel(az_deg), np.ravel(el_deg)).reshape(-1, 3)
    lit = lut.lit_fraction_at(s)[:, order]
    cos = s @ np.asarray(layout.normal, dtype=float).T
    cos = np.where(cos > COS_MIN, np.minimum(cos, 1.0), 0.0)
    return lit, cos


def _table_cos(table: ShadingTable) -> NDArray[np.float64]:
    from .shading import COS_MIN

    cos = np.asarray(table.cos_incidence, dtype=float)
    return np.where(cos > COS_MIN, cos, 0.0)


# ============================================================== PVsyst
def body_azimuth_from_pvsyst(
    pvsyst_az_deg: ArrayLike, convention: Literal["north", "south"] = "north"
) -> NDArray[np.float64]:
    """Body-frame azimuth (from +y toward +x, in [0, 360)) of PVsyst azimuths.

    Parameters
    ----------
    pvsyst_az_deg : (n,) float [deg]
    convention : {"north", "south"}
        PVsyst's northern-hemisphere convention (0 = South, East -90, West
        +90) or its southern-hemisphere one (0 = North, East -90, West +90);
        the body +y axis stands for North.

    Returns
    -------
    (n,) float [deg]
    """
    p = np.asarray(pvsyst_az_deg, dtype=float)
    if convention == "north":
        return (180.0 + p) % 360.0
    if convention == "south":
        return (-p) % 360.0
    raise InputError(f"expected 'north' or 'south', got {convention!r}", field="convention")


def pvsyst_tables(
    lut: ShadingLUT, layout: Layout, *, convention: Literal["north", "south"] = "north"
) -> dict[str, pd.DataFrame]:
    """PVsyst near-shading factor tables (beam component), one per panel.

    Parameters
    ----------
    lut : lusee_geom.lut.ShadingLUT
        Lit fractions over body-frame sun directions, for ``layout``.
    layout : lusee_geom.layout.Layout
    convention : {"north", "south"}
        PVsyst's azimuth convention (see :func:`body_azimuth_from_pvsyst`).

    Returns
    -------
    dict of str to pandas.DataFrame
        Per panel (layout order): index ``height_deg`` (:data:`PVSYST_HEIGHTS_DEG`,
        90 first), columns the PVsyst azimuths :data:`PVSYST_AZIMUTHS_DEG`
        [deg]; values the shading factor in [0, 1] (0 = no shade, 1 = fully
        shaded: the beam loss, cos-weighted over the panel's cells), NaN
        where the sun is behind every cell of the panel.
    """
    import pandas as pd

    az_p = np.array(PVSYST_AZIMUTHS_DEG)
    el = np.array(PVSYST_HEIGHTS_DEG)
    pp, ee = np.meshgrid(az_p, el)  # (n_el, n_az)
    az_b = body_azimuth_from_pvsyst(pp.ravel(), convention)
    lit, cos = direction_shading(lut, layout, az_b, ee.ravel())
    groups = _groups(layout, "panel")
    _, loss, _ = _weighted(lit, cos, np.asarray(layout.area_m2, dtype=float), groups)
    out = {}
    for k, panel in enumerate(groups):
        frame = pd.DataFrame(loss[:, k].reshape(pp.shape), index=el, columns=az_p)
        frame.index.name = "height_deg"
        frame.columns.name = "azimuth_deg"
        out[panel] = frame
    return out


def _panel_orientation(layout: Layout, ix: NDArray[np.intp]) -> tuple[NDArray[Any], float, float]:
    from .frames import az_el_from_vector

    n = np.asarray(layout.normal, dtype=float)[ix]
    a = np.asarray(layout.area_m2, dtype=float)[ix]
    mean = (n * a[:, None]).sum(axis=0)
    mean /= np.linalg.norm(mean) or 1.0
    az, el = az_el_from_vector(mean)
    return mean, float(90.0 - el), float(az)


def _safe_name(name: str) -> str:
    keep = "".join(ch if ch.isalnum() or ch in "-_." else "_" for ch in str(name))
    return keep or "unnamed"


def write_pvsyst_tables(
    lut: ShadingLUT,
    layout: Layout,
    out_dir: str | os.PathLike[str],
    *,
    convention: Literal["north", "south"] = "north",
) -> dict[str, Path]:
    """Write one PVsyst near-shading factor table per panel, ``pvsyst_<panel>.csv``.

    Layout (PVsyst's exported shading factor table, as SAM's PVsyst importer
    parses it): ``#`` comment lines (frame, convention, orientation,
    provenance); the header ``Height;-180;-160;...;180`` (PVsyst azimuths
    [deg]); ten rows, heights 90 to 10 and 2 [deg], each the height then 19
    shading factors (6 decimals, or ``Behind``); the line ``Shading factor for
    diffuse: 0.000000 and for albedo: 0.000000`` (no sky diffuse on the Moon;
    albedo not modelled). Fields separated by ``;``. Read back with
    ``pandas.read_csv(path, sep=";", comment="#", index_col=0, nrows=10)``.

    Parameters
    ----------
    lut : lusee_geom.lut.ShadingLUT
    layout : lusee_geom.layout.Layout
    out_dir : path
        Created if missing; each file is written atomically.
    convention : {"north", "south"}
        PVsyst's azimuth convention (see :func:`body_azimuth_from_pvsyst`).

    Returns
    -------
    dict of str to Path
        The file of each panel.
    """
    out_dir = Path(out_dir)
    tables = pvsyst_tables(lut, layout, convention=convention)
    groups = _groups(layout, "panel")
    zero = (
        "0 = South, East negative, West positive" if convention == "north"
        else "0 = North, East negative, West positive"
    )  # fmt: skip
    paths = {}
    for panel, frame in tables.items():
        normal, tilt, az = _panel_orientation(layout, groups[panel])
        head = [
            f"# LuSEE-Night near-shading factor table for PVsyst, panel {panel!r} "
            f"({groups[panel].size} cells)",
            "# Shading factor table (linear), for the beam component: shaded fraction of the "
            "beam, 0 = no shade, 1 = fully shaded; Behind = sun behind the plane",
            f"# Frame: {_FRAME_NOTE}",
            f"# Azimuth [deg], PVsyst {convention}ern-hemisphere convention: {zero} "
            "(North = body +y)",
            "# Height [deg]: sun elevation above the body x-y plane",
            f"# Orientation: normal ({normal[0]:.6f}, {normal[1]:.6f}, {normal[2]:.6f}), "
            f"tilt {tilt:.3f} deg, azimuth {az:.3f} deg from body +y toward +x",
            "# Weighting: area x cos(incidence) over the panel's cells, from the lit fraction "
            "of the body-frame lookup table",
        ]
        for key in ("lusee_version", "layout_sha256", "scene_geometry_sha256", "assembly"):
            if key in lut.metadata:
                head.append(f"# {key}: {lut.metadata[key]}")
        lines = [*head, "Height;" + ";".join(f"{a:g}" for a in frame.columns)]
        for h, row in zip(frame.index, frame.to_numpy(), strict=True):
            cells = [BEHIND if np.isnan(v) else _FMT.format(v) for v in row]
            lines.append(f"{h:g};" + ";".join(cells))
        lines.append("Shading factor for diffuse: 0.000000 and for albedo: 0.000000")
        path = out_dir / f"pvsyst_{_safe_name(panel)}.csv"
        write_text_atomic(path, "\n".join(lines) + "\n")
        paths[panel] = path
    return paths


# ============================================================== SAM
def _check_axis(values: ArrayLike, name: str, lo: float, hi: float) -> NDArray[np.float64]:
    a = np.asarray(values, dtype=float).reshape(-1)
    if a.size < 2 or not np.all(np.isfinite(a)) or np.any(np.diff(a) <= 0):
        raise InputError("expected at least 2 finite, strictly increasing values", field=name)
    if a[0] < lo or a[-1] > hi:
        raise InputError(f"expected values in [{lo:g}, {hi:g}] deg", field=name)
    return a


def sam_azal_tables(
    lut: ShadingLUT,
    layout: Layout,
    *,
    azimuths_deg: ArrayLike = SAM_AZIMUTHS_DEG,
    altitudes_deg: ArrayLike = SAM_ALTITUDES_DEG,
) -> dict[str, NDArray[np.float64]]:
    """SAM azimuth-by-altitude beam shading loss matrices, one per subarray (panel).

    Parameters
    ----------
    lut : lusee_geom.lut.ShadingLUT
    layout : lusee_geom.layout.Layout
    azimuths_deg : (n_az,) float [deg]
        Increasing, in [0, 360], from North (body +y) toward East (body +x),
        SAM's convention (180 = South). SAM interpolates without wrapping:
        keep both 0 and 360.
    altitudes_deg : (n_alt,) float [deg]
        Increasing, in [0, 90].

    Returns
    -------
    dict of str to (1 + n_alt, 1 + n_az) float ndarray
        SAM's ``shading:azal`` matrix per panel: ``[0, 1:]`` the azimuths,
        ``[1:, 0]`` the altitudes, ``[0, 0] = 0`` (ignored by SAM),
        ``[1 + i, 1 + j]`` the beam shading loss [%] at altitude ``i`` and
        azimuth ``j`` (0 where the sun is behind the panel).
    """
    az = _check_axis(azimuths_deg, "azimuths_deg", 0.0, 360.0)
    alt = _check_axis(altitudes_deg, "altitudes_deg", 0.0, 90.0)
    aa, ee = np.meshgrid(az, alt)  # (n_alt, n_az)
    lit, cos = direction_shading(lut, layout, aa.ravel() % 360.0, ee.ravel())
    groups = _groups(layout, "panel")
    _, loss, _ = _weighted(lit, cos, np.asarray(layout.area_m2, dtype=float), groups)
    out = {}
    for k, panel in enumerate(groups):
        mat = np.zeros((alt.size + 1, az.size + 1))
        mat[0, 1:] = az
        mat[1:, 0] = alt
        mat[1:, 1:] = 100.0 * np.nan_to_num(loss[:, k], nan=0.0).reshape(aa.shape)
        out[panel] = mat
    return out


def _write_manifest(out_dir: Path, name: str, content: Mapping[str, Any]) -> Path:
    path = out_dir / name
    write_text_atomic(path, json.dumps(content, indent=2, sort_keys=False) + "\n")
    return path


def write_sam_azal(
    lut: ShadingLUT,
    layout: Layout,
    out_dir: str | os.PathLike[str],
    *,
    azimuths_deg: ArrayLike = SAM_AZIMUTHS_DEG,
    altitudes_deg: ArrayLike = SAM_ALTITUDES_DEG,
) -> dict[str, Path]:
    """Write SAM's azimuth-by-altitude beam loss matrix per panel, ``sam_azal_<panel>.csv``.

    Each file is the bare numeric matrix of :func:`sam_azal_tables`
    (comma-separated, no header, 6 decimals), as SAM's ``shading:azal`` input
    (PySAM: ``Shading.subarrayN_shading_azal``) takes it. Read back with
    ``pandas.read_csv(path, header=None).to_numpy()``. The conventions go to
    ``sam_azal.json`` beside the files.

    Returns
    -------
    dict of str to Path
        The file of each panel.
    """
    out_dir = Path(out_dir)
    mats = sam_azal_tables(lut, layout, azimuths_deg=azimuths_deg, altitudes_deg=altitudes_deg)
    paths = {}
    for panel, mat in mats.items():
        path = out_dir / f"sam_azal_{_safe_name(panel)}.csv"
        text = "\n".join(",".join(_FMT.format(v) for v in row) for row in mat) + "\n"
        write_text_atomic(path, text)
        paths[panel] = path
    _write_manifest(
        out_dir,
        "sam_azal.json",
        {
            "format": "SAM shading:azal (azimuth by altitude beam shading loss)",
            "files": {p: path.name for p, path in paths.items()},
            "layout": "row 0: azimuths [deg]; column 0: altitudes [deg]; [0][0] ignored; "
            "entries: beam shading loss [%]",
            "azimuth": "0 = North (body +y), 90 = East (body +x), 180 = South",
            "frame": _FRAME_NOTE,
            "behind": "0 (sun behind the panel: no beam to lose)",
            "weighting": "area x cos(incidence) over the panel's cells",
            "metadata": dict(lut.metadata),
        },
    )
    return paths


def sam_timeseries(table: ShadingTable, layout: Layout) -> dict[str, pd.DataFrame]:
    """Beam shading loss [%] per subarray (panel) and percent shaded per string, per step.

    Parameters
    ----------
    table : lusee_geom.tables.ShadingTable
        Checked against and reordered to ``layout``.
    layout : lusee_geom.layout.Layout

    Returns
    -------
    dict of str to pandas.DataFrame
        Per panel: the index column (``time_utc`` or ``step``), ``beam_loss_pct``
        (cos-weighted; 0 with the sun behind the panel), then
        ``<string_id>_shaded_pct`` (area-weighted) for each string of the panel.

    Raises
    ------
    InputError
        The table's cells do not match the layout.
    """
    import pandas as pd

    t = table.reordered_to(layout)
    lit = np.asarray(t.lit_fraction, dtype=float)
    cos = _table_cos(t)
    area = np.asarray(layout.area_m2, dtype=float)
    panels = _groups(layout, "panel")
    strings = _groups(layout, "string")
    _, loss, _ = _weighted(lit, cos, area, panels)
    s_shaded, _, _ = _weighted(lit, cos, area, strings)
    string_panel = {s: str(np.asarray(layout.panel)[ix[0]]) for s, ix in strings.items()}
    out = {}
    for k, panel in enumerate(panels):
        cols: dict[str, Any] = {t.index_name: np.asarray(t.index)}
        cols["beam_loss_pct"] = 100.0 * np.nan_to_num(loss[:, k], nan=0.0)
        for j, s in enumerate(strings):
            if string_panel[s] == panel:
                cols[f"{s}_shaded_pct"] = 100.0 * s_shaded[:, j]
        out[panel] = pd.DataFrame(cols)
    return out


def _noleap_hour_of_year(times: NDArray[np.datetime64]) -> NDArray[np.int64]:
    """Hour of a 365-day year (Jan 1 00:00 -> 0); -1 on Feb 29."""
    import pandas as pd

    idx = pd.DatetimeIndex(times)
    month = idx.month.to_numpy()
    day = idx.day.to_numpy()
    hour = idx.hour.to_numpy()
    out = (_CUM_DAYS[month - 1] + day - 1) * 24 + hour
    return np.where((month == 2) & (day == 29), -1, out).astype(np.int64)


def sam_hourly_8760(
    table: ShadingTable,
    layout: Layout,
    *,
    fill_pct: float = 0.0,
    resolution_s: float = 60.0,
) -> dict[str, pd.DataFrame]:
    """:func:`sam_timeseries` resampled to the 8760 hours of a (365-day) year.

    SAM's time-series shading input needs a multiple of 8760 rows, row ``h``
    applied to the ``h``-th record of the weather file (hour ``h`` of the year
    from Jan 1 00:00, in the weather file's time, which here must be UTC:
    time zone 0). A lunar window covers only part of it: each hour
    overlapping the window gets the time average over the overlap of the
    piecewise-linear series (sampled every ``resolution_s``); every other hour
    gets ``fill_pct``. Hours are placed by calendar date (Feb 29 dropped, as
    SAM does); a window crossing New Year wraps to January.

    Parameters
    ----------
    table : lusee_geom.tables.ShadingTable
        Indexed by ``time_utc``; at most 365 days long.
    layout : lusee_geom.layout.Layout
    fill_pct : float [%]
        Loss of the hours outside the window (default 0: no loss).
    resolution_s : float [s]
        Sampling step of the time average.

    Returns
    -------
    dict of str to pandas.DataFrame
        Per panel, 8760 rows: ``hour_of_year`` (0..8759), ``hours_in_window``
        (fraction of the hour inside the window, 0..1), ``beam_loss_pct``,
        ``<string_id>_shaded_pct``.

    Raises
    ------
    InputError
        A table indexed by ``step`` (no times), or a window longer than 365 days.
    """
    import pandas as pd

    if table.index_name != "time_utc":
        raise InputError(
            "a step-indexed table has no times; expected a table indexed by time_utc for "
            "SAM's 8760-hour series",
            field="time_utc",
        )
    t_ns = np.asarray(table.index, dtype="datetime64[ns]")
    span = (t_ns[-1] - t_ns[0]) / np.timedelta64(1, "D")
    if span > 365.0:
        raise InputError(
            f"the table spans {span:.1f} days; expected at most 365 days for one 8760-hour year",
            field="time_utc",
        )
    if not float(resolution_s) > 0.0:
        raise InputError(
            f"expected a positive step [s], got {resolution_s!r}", field="resolution_s"
        )
    series = sam_timeseries(table, layout)
    step = np.timedelta64(round(float(resolution_s) * 1e9), "ns")
    # left-point samples of [t_0, t_end): the end is the start of the next hour
    grid = np.arange(t_ns[0], t_ns[-1], step) if len(t_ns) > 1 else t_ns.copy()
    hours = _noleap_hour_of_year(grid)
    keep = hours >= 0
    x = (t_ns - t_ns[0]).astype(np.int64).astype(float)
    xg = (grid - t_ns[0]).astype(np.int64).astype(float)
    counts = np.bincount(hours[keep], minlength=8760)[:8760].astype(float)
    per_hour = resolution_s / 3600.0
    out = {}
    for panel, frame in series.items():
        cols: dict[str, Any] = {
            "hour_of_year": np.arange(8760, dtype=np.int64),
            "hours_in_window": np.minimum(counts * per_hour, 1.0) if len(t_ns) > 1 else counts,
        }
        for name in frame.columns[1:]:
            y = np.interp(xg, x, frame[name].to_numpy(dtype=float))
            sums = np.bincount(hours[keep], weights=y[keep], minlength=8760)[:8760]
            with np.errstate(invalid="ignore", divide="ignore"):
                mean = np.where(counts > 0, sums / np.where(counts > 0, counts, 1.0), fill_pct)
            cols[name] = mean.astype(float)
        out[panel] = pd.DataFrame(cols)
    return out


def write_sam_timeseries(
    table: ShadingTable,
    layout: Layout,
    out_dir: str | os.PathLike[str],
    *,
    hourly: bool = True,
    fill_pct: float = 0.0,
) -> dict[str, Path]:
    """Write :func:`sam_timeseries` (and :func:`sam_hourly_8760`) per panel.

    Files: ``sam_timeseries_<panel>.csv`` (at the table's steps; times ISO
    8601 UTC with ``Z``) and, with ``hourly`` and a time-indexed table,
    ``sam_8760_<panel>.csv`` (8760 rows; the column ``beam_loss_pct`` is
    SAM's time-series beam shading loss, the ``*_shaded_pct`` columns its
    per-string percent shaded for the partial-shading model). Conventions in
    ``sam_timeseries.json``.

    Returns
    -------
    dict of str to Path
        Keys ``"<panel>"`` and ``"<panel>:8760"``.
    """
    out_dir = Path(out_dir)
    paths: dict[str, Path] = {}
    for panel, frame in sam_timeseries(table, layout).items():
        paths[panel] = write_table(frame, out_dir / f"sam_timeseries_{_safe_name(panel)}.csv")
    if hourly and table.index_name == "time_utc":
        for panel, frame in sam_hourly_8760(table, layout, fill_pct=fill_pct).items():
            target = out_dir / f"sam_8760_{_safe_name(panel)}.csv"
            paths[f"{panel}:8760"] = write_table(frame, target)
    _write_manifest(
        out_dir,
        "sam_timeseries.json",
        {
            "format": "SAM time-series beam shading loss per subarray (panel)",
            "files": {k: p.name for k, p in paths.items()},
            "beam_loss_pct": "beam shading loss [%], area x cos(incidence) weighted over the "
            "panel's cells; 0 with the sun behind the panel",
            "shaded_pct": "percent of the string's area shaded (area-weighted)",
            "hourly": "8760 rows, row h = hour h of a 365-day year from Jan 1 00:00 UTC "
            "(weather file time zone 0), Feb 29 dropped; hours outside the window hold "
            f"{fill_pct:g} %; hours_in_window is the covered fraction of each hour",
            "horizon": "not included: near shading only",
            "frame": _FRAME_NOTE,
            "metadata": dict(table.metadata),
        },
    )
    return paths


# ============================================================== pvlib
def pvlib_string_shading(
    table: ShadingTable, layout: Layout, *, tol: float = 1e-6
) -> pd.DataFrame:
    """Per string and step: shaded fraction and shaded cells, for pvlib.

    Parameters
    ----------
    table : lusee_geom.tables.ShadingTable
        Checked against and reordered to ``layout``.
    layout : lusee_geom.layout.Layout
    tol : float
        A cell is shaded when its lit fraction is below ``1 - tol``.

    Returns
    -------
    pandas.DataFrame
        Long form, time-major (``n_t * n_strings`` rows): the index column
        (``time_utc`` or ``step``), then :data:`PVLIB_COLUMNS`:
        ``string_id``, ``panel`` (``+``-joined if the string spans panels),
        ``shaded_fraction`` (area-weighted ``1 - lit``, pvlib's
        ``shaded_fraction``), ``shaded_cells`` (int, cells with lit below
        ``1 - tol``: pvlib's ``shaded_blocks`` with one bypass diode per cell;
        a cell facing away from the sun has lit 0 and counts),
        ``total_cells`` (int, pvlib's ``total_blocks``),
        ``shaded_fraction_beam`` (the fraction of the string's direct beam
        lost, area x cos weighted; NaN with the sun behind the string),
        ``cos_incidence`` (area-weighted mean cosine of incidence, 0 behind:
        the unshaded direct beam on the string is ``DNI x cos_incidence``),
        ``area_m2`` [m2].

    Raises
    ------
    InputError
        The table's cells do not match the layout, or ``tol`` outside [0, 1).
    """
    import pandas as pd

    if not 0.0 <= float(tol) < 1.0:
        raise InputError(f"expected 0 <= tol < 1, got {tol!r}", field="tol")
    t = table.reordered_to(layout)
    lit = np.asarray(t.lit_fraction, dtype=float)
    cos = _table_cos(t)
    area = np.asarray(layout.area_m2, dtype=float)
    strings = _groups(layout, "string")
    shaded, loss, mean_cos = _weighted(lit, cos, area, strings)
    dark = lit < 1.0 - float(tol)
    n_t, n_s = lit.shape[0], len(strings)
    counts = np.stack([dark[:, ix].sum(axis=1) for ix in strings.values()], axis=1)
    panel_arr = np.asarray(layout.panel).astype(str)
    panels = ["+".join(dict.fromkeys(panel_arr[ix].tolist())) for ix in strings.values()]
    sizes = np.array([ix.size for ix in strings.values()], dtype=np.int64)
    areas = np.array([area[ix].sum() for ix in strings.values()])
    cols = {
        t.index_name: np.repeat(np.asarray(t.index), n_s),
        "string_id": np.tile(np.array(list(strings), dtype=object), n_t),
        "panel": np.tile(np.array(panels, dtype=object), n_t),
        "shaded_fraction": shaded.reshape(-1),
        "shaded_cells": counts.reshape(-1).astype(np.int64),
        "total_cells": np.tile(sizes, n_t),
        "shaded_fraction_beam": loss.reshape(-1),
        "cos_incidence": mean_cos.reshape(-1),
        "area_m2": np.tile(areas, n_t),
    }
    return pd.DataFrame(cols, columns=[t.index_name, *PVLIB_COLUMNS])


def write_pvlib_shading(
    table: ShadingTable,
    layout: Layout,
    path: str | os.PathLike[str],
    *,
    tol: float = 1e-6,
    field: str = "--out",
) -> Path:
    """Write :func:`pvlib_string_shading` as ``.csv`` or ``.parquet``, atomically.

    CSV times are ISO 8601 UTC with ``Z``; the conventions and the table's
    metadata go to the Parquet schema metadata (key ``lusee``) or, for CSV,
    to ``PATH.meta.json``.

    Returns
    -------
    Path

    Raises
    ------
    InputError
        An extension other than ``.csv`` or ``.parquet`` (naming ``field``).
    """
    from .fileio import checked_suffix

    path = Path(path)
    suffix = checked_suffix(path, (".csv", ".parquet"), field)
    frame = pvlib_string_shading(table, layout, tol=tol)
    meta = {
        "format": "lusee pvlib string shading",
        "columns": list(frame.columns),
        "shaded_cells": f"cells with lit fraction < 1 - {tol:g} (one bypass diode per cell)",
        "frame": _FRAME_NOTE,
        "metadata": dict(table.metadata),
    }
    text = json.dumps(meta, indent=2)
    if suffix == ".csv":
        write_table(frame, path, field=field)
        write_text_atomic(path.with_name(path.name + ".meta.json"), text + "\n")
    else:
        write_table(frame, path, field=field, metadata={"lusee": text})
    return path


def write_cell_geometry(layout: Layout, path: str | os.PathLike[str]) -> Path:
    """Write :func:`cell_geometry_frame` as ``.csv`` or ``.parquet``, atomically."""
    return write_table(cell_geometry_frame(layout), path)
