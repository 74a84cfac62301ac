"""Whole-job functions on a scenario: the layer the command line calls.

Each function takes a validated :class:`~lusee_geom.scenario.Scenario` and
returns plain data (DataFrames, dicts) so that notebooks can call the same
thing the command line does.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd

from lusee_geom import __version__

__all__ = [
    "SunInput",
    "format_events",
    "format_geometry",
    "format_shading",
    "geometry_summary",
    "shading_table",
    "shadow_loss_by_panel",
    "sun_events_table",
    "sun_input",
    "sun_track_table",
]


def sun_track_table(scenario) -> pd.DataFrame:
    """Sun track at the scenario's site over its time window.

    Returns
    -------
    pandas.DataFrame
        Columns ``time_utc, sun_alt_deg, sun_az_deg, sun_e, sun_n, sun_u,
        distance_au, disk_fraction``; one row per step.
    """
    from lusee_geom.sun import sun_position

    return sun_position(scenario.times(), scenario.site()).to_frame()


def sun_events_table(scenario) -> pd.DataFrame:
    """Sunrise, sunset, first/last light and noon in the scenario's window.

    Returns
    -------
    pandas.DataFrame
        Columns ``event, time_utc, sun_az_deg``, sorted by time.
    """
    from lusee_geom.sun import sun_events

    return sun_events(scenario["time.start"], scenario["time.stop"], scenario.site())


def iso_utc_seconds(t) -> str:
    """ISO 8601 UTC rounded to the nearest second."""
    ns = np.datetime64(t, "ns") + np.timedelta64(500, "ms")
    return np.datetime_as_string(ns.astype("datetime64[s]"), unit="s")


def format_events(frame: pd.DataFrame) -> str:
    """Events as an aligned text table (times to the second, UTC)."""
    if frame.empty:
        return "no sun events in the window"
    lines = [f"{'event':<12} {'time_utc':<20} {'sun_az_deg':>10}"]
    for row in frame.itertuples(index=False):
        t = iso_utc_seconds(row.time_utc)
        lines.append(f"{row.event:<12} {t:<20} {row.sun_az_deg:>10.3f}")
    return "\n".join(lines)


def _cells_inside_parts(assembly, layout, turntable_deg: float) -> list[dict[str, str]]:
    """Cells whose centre, lifted 1 mm off the sun side, lies inside a watertight part."""
    meshes = assembly.posed(turntable_deg=turntable_deg)
    probes = layout.center_m + 1e-3 * layout.normal
    hits = []
    for part, mesh in zip(assembly.parts, meshes, strict=True):
        if not mesh.is_watertight:
            continue
        inside = mesh.contains(probes)
        for i in np.flatnonzero(inside):
            hits.append({"cell_id": str(layout.cell_id[i]), "part": part.name})
    return hits


def geometry_summary(scenario) -> dict[str, Any]:
    """Parts, cells per panel and string, PV areas and validation results.

    Returns
    -------
    dict
        JSON-serialisable; ``layout.valid`` is False when a check failed.
    """
    assembly = scenario.assembly()
    layout = scenario.layout()
    turntable_deg = scenario["assembly.turntable_deg"]
    parts = assembly.summary()
    panels: dict[str, Any] = {}
    for panel in layout.panels:
        sel = layout.panel == panel
        strings = {}
        for sid in dict.fromkeys(layout.string_id[sel]):
            strings[str(sid)] = int(np.sum(sel & (layout.string_id == sid)))
        panels[str(panel)] = {
            "n_cells": int(sel.sum()),
            "area_m2": float(layout.area_m2[sel].sum()),
            "strings": strings,
        }
    problems = []
    buried = _cells_inside_parts(assembly, layout, turntable_deg)
    if buried:
        names = ", ".join(f"{b['cell_id']} in {b['part']}" for b in buried[:5])
        more = f" (+{len(buried) - 5} more)" if len(buried) > 5 else ""
        problems.append(f"{len(buried)} cells lie inside a part: {names}{more}")
    not_watertight = [p["name"] for p in parts if not p["watertight"]]
    return {
        "scenario": {"name": scenario.name, "source": scenario.source_label},
        "assembly": {
            "name": assembly.name,
            "manifest": str(scenario.manifest()),
            "content_hash": assembly.content_hash(),
            "n_parts": len(parts),
            "n_triangles": int(sum(p["n_triangles"] for p in parts)),
            "parts": parts,
            "not_watertight": not_watertight,
        },
        "attitude": {**scenario.attitude(), "turntable_deg": turntable_deg},
        "layout": {
            "source": scenario["layout.file"] or f"generator:{scenario['layout.generator']}",
            "content_hash": layout.content_hash(),
            "n_cells": int(layout.n_cells),
            "n_strings": len(layout.strings),
            "total_area_m2": float(layout.area_m2.sum()),
            "panels": panels,
            "valid": not problems,
            "problems": problems,
        },
    }


def format_geometry(summary: dict[str, Any]) -> str:
    """The geometry summary as text tables."""
    a, lay = summary["assembly"], summary["layout"]
    att = summary["attitude"]
    out = [
        f"scenario: {summary['scenario']['name']} ({summary['scenario']['source']})",
        f"assembly: {a['name']} ({a['manifest']}), {a['n_parts']} parts, "
        f"{a['n_triangles']} triangles",
        f"attitude: yaw {att['yaw_deg']:+.2f} deg, pitch {att['pitch_deg']:+.2f} deg, "
        f"roll {att['roll_deg']:+.2f} deg; turntable {att['turntable_deg']:.2f} deg",
        "",
        f"{'part':<22} {'group':<10} {'triangles':>9} {'watertight':>10}   bbox min .. max [m]",
    ]
    for p in a["parts"]:
        lo = ", ".join(f"{x:+.3f}" for x in p["bbox_min_m"])
        hi = ", ".join(f"{x:+.3f}" for x in p["bbox_max_m"])
        out.append(
            f"{p['name']:<22} {p['group']:<10} {p['n_triangles']:>9} "
            f"{'yes' if p['watertight'] else 'NO':>10}   ({lo}) .. ({hi})"
        )
    out += ["", f"layout: {lay['source']}, {lay['n_cells']} cells in {lay['n_strings']} strings"]
    out.append(f"{'panel':<10} {'cells':>6} {'area_m2':>9}   strings (cells)")
    for name, p in lay["panels"].items():
        strings = ", ".join(f"{s} ({n})" for s, n in p["strings"].items())
        out.append(f"{name:<10} {p['n_cells']:>6} {p['area_m2']:>9.4f}   {strings}")
    out.append(f"{'total':<10} {lay['n_cells']:>6} {lay['total_area_m2']:>9.4f}")
    out.append("")
    if lay["valid"]:
        out.append(
            "validation: layout valid (unit orthogonal axes, positive sizes, unique ids, "
            "no overlaps, no cell inside a part)"
        )
    else:
        out += [f"validation: PROBLEM: {p}" for p in lay["problems"]]
    if a["not_watertight"]:
        out.append(f"warning: parts not watertight: {', '.join(a['not_watertight'])}")
    return "\n".join(out)


def scenario_step_h(scenario) -> float:
    """The scenario's time step [h]."""
    from lusee_geom.sun import parse_step

    return parse_step(scenario["time.step"]) / 3.6e12


# --- shadows -----------------------------------------------------------------------------


@dataclass(frozen=True)
class SunInput:
    """Sun directions for a shading run, from the ephemeris or from a file.

    Attributes
    ----------
    index_name : str
        ``"time_utc"`` (ephemeris) or ``"step"`` (rows of a sun CSV).
    index : (n_t,) datetime64[ns] or int64
    sun_body : (n_t, 3) float
        Unit vectors to the sun in the lander body frame.
    disk_fraction : (n_t,) float
        Fraction of the solar disk above the horizon (1 for a sun CSV).
    distance_au : (n_t,) float [au]
    angular_radius_deg : (n_t,) float [deg]
    source : str
        ``"ephemeris"`` or the CSV path.
    """

    index_name: str
    index: np.ndarray
    sun_body: np.ndarray
    disk_fraction: np.ndarray
    distance_au: np.ndarray
    angular_radius_deg: np.ndarray
    source: str


def read_sun_csv(path) -> SunInput:
    """Body-frame sun directions from a CSV with columns ``az_deg,el_deg`` (one row per step).

    Raises
    ------
    InputError
        Missing file or column, non-numeric values, azimuth outside
        [-360, 360] or elevation outside [-90, 90] (naming the row).
    """
    from lusee_geom.constants import AU_M, SUN_RADIUS_M
    from lusee_geom.fileio import read_csv_columns
    from lusee_geom.frames import vector_from_az_el

    cols = read_csv_columns(
        path, {"az_deg": (-360.0, 360.0), "el_deg": (-90.0, 90.0)}, what="sun directions"
    )
    n = len(cols["az_deg"])
    radius = np.degrees(np.arcsin(SUN_RADIUS_M / AU_M))
    return SunInput(
        index_name="step",
        index=np.arange(n, dtype=np.int64),
        sun_body=vector_from_az_el(cols["az_deg"], cols["el_deg"]),
        disk_fraction=np.ones(n),
        distance_au=np.ones(n),
        angular_radius_deg=np.full(n, radius),
        source=str(path),
    )


def sun_input(scenario) -> SunInput:
    """The scenario's sun: its ``shading.sun_csv`` if set, else the ephemeris over its
    window, turned into the body frame by its attitude."""
    from lusee_geom.frames import body_from_enu
    from lusee_geom.sun import sun_position

    if scenario["shading.sun_csv"]:
        return read_sun_csv(scenario.resolve_path(scenario["shading.sun_csv"]))
    pos = sun_position(scenario.times(), scenario.site())
    return SunInput(
        index_name="time_utc",
        index=pos.time_utc,
        sun_body=body_from_enu(pos.enu, **scenario.attitude()),
        disk_fraction=pos.disk_fraction,
        distance_au=pos.distance_au,
        angular_radius_deg=pos.angular_radius_deg,
        source="ephemeris",
    )


def progress_bar(total: int, desc: str):
    """A progress bar on stderr (silent when stderr is not a terminal)."""
    from tqdm.auto import tqdm

    return tqdm(total=total, desc=desc, unit="step", disable=None, leave=False)


def shading_table(scenario, *, use_cache: bool = True, progress: bool = True):
    """Shade the scenario's layout under its sun: the shading table (cached).

    With ``use_cache=False`` the cache is not read, but the fresh result is
    stored (a refresh).

    Returns
    -------
    table : lusee_geom.tables.ShadingTable
    info : dict
        ``cache_hit``, ``elapsed_s``, ``rays_traced``, ``rays_brute_force``.
    """
    from lusee_geom import frames as frames_module
    from lusee_geom import raytrace as raytrace_module
    from lusee_geom import shading as shading_module
    from lusee_geom.cache import ResultCache, content_key, source_digest
    from lusee_geom.frames import az_el_from_vector
    from lusee_geom.shading import ShadowScene, compute_shading
    from lusee_geom.tables import CellMasks, ShadingTable

    t0 = time.perf_counter()
    assembly = scenario.assembly()
    layout = scenario.layout()
    sun = sun_input(scenario)
    method = scenario["shading.method"]
    sun_disk = scenario["shading.sun_disk"]
    resolution = scenario["shading.resolution_mm"] if method == "rays" else None
    turntable = scenario["assembly.turntable_deg"]
    geometry_hash = assembly.content_hash()
    layout_hash = layout.content_hash()
    key = content_key(
        kind="shading",
        geometry=geometry_hash,
        layout=layout_hash,
        turntable_deg=turntable,
        sun_body=sun.sun_body,
        angular_radius_deg=sun.angular_radius_deg if sun_disk == "disk" else None,
        method=method,
        resolution_mm=resolution,
        sun_disk=sun_disk,
        backend=scenario["shading.backend"] if method == "rays" else None,
        code=source_digest(frames_module, raytrace_module, shading_module),
    )
    cache = ResultCache()
    hit = cache.get(key, "shading") if use_cache else None
    info = {"cache_hit": hit is not None, "rays_traced": 0, "rays_brute_force": 0}
    if hit is not None:
        lit, cos_inc = hit["lit_fraction"], hit["cos_incidence"]
        masks = None
        if "mask_packed" in hit:
            masks = CellMasks(
                shapes=hit["mask_shapes"],
                offsets=hit["mask_offsets"],
                packed=hit["mask_packed"],
                resolution_mm=float(resolution),
            )
    else:
        scene = ShadowScene.from_assembly(assembly, layout, turntable)
        bar = progress_bar(len(sun.index), f"shadows ({method})") if progress else None
        try:
            result = compute_shading(
                scene,
                sun.sun_body,
                method=method,
                resolution_mm=scenario["shading.resolution_mm"],
                sun_disk=sun_disk,
                angular_radius_deg=sun.angular_radius_deg,
                backend=scenario["shading.backend"],
                progress=bar.update if bar is not None else None,
            )
        finally:
            if bar is not None:
                bar.close()
        lit, cos_inc, masks = result.lit_fraction, result.cos_incidence, result.masks
        info["rays_traced"] = result.rays_traced
        info["rays_brute_force"] = result.rays_brute_force
        arrays = {"lit_fraction": lit, "cos_incidence": cos_inc}
        if masks is not None:
            arrays.update(
                mask_shapes=masks.shapes, mask_offsets=masks.offsets, mask_packed=masks.packed
            )
        cache.put(key, "shading", arrays)
    az, el = az_el_from_vector(sun.sun_body)
    metadata = {
        "lusee_version": __version__,
        "scenario": scenario.name,
        "scenario_source": scenario.source_label,
        "geometry_hash": geometry_hash,
        "layout_hash": layout_hash,
        "sun_hash": content_key(sun_body=sun.sun_body, index=sun.index.astype("int64")),
        "sun_source": sun.source,
        "method": method,
        "resolution_mm": "" if resolution is None else f"{resolution:g}",
        "sun_disk": sun_disk,
        "turntable_deg": f"{turntable:g}",
        **{k: f"{v:g}" for k, v in scenario.attitude().items()},
        "cache_key": key,
    }
    table = ShadingTable(
        index_name=sun.index_name,
        index=sun.index,
        cell_id=np.asarray(layout.cell_id),
        panel=np.asarray(layout.panel),
        string_id=np.asarray(layout.string_id),
        lit_fraction=lit,
        cos_incidence=cos_inc,
        disk_fraction=sun.disk_fraction,
        sun_az_deg=az,
        sun_el_deg=el,
        distance_au=sun.distance_au,
        metadata=metadata,
        masks=masks,
    )
    info["elapsed_s"] = time.perf_counter() - t0
    return table, info


def format_shading(table, info: dict[str, Any]) -> str:
    """A short text summary of a shading table."""
    lines = [
        f"shadows: {table.n_steps} steps x {table.n_cells} cells, method "
        f"{table.metadata['method']}"
        + (f" at {table.metadata['resolution_mm']} mm" if table.metadata["resolution_mm"] else "")
        + f", sun {table.metadata['sun_disk']}, "
        + ("from cache" if info["cache_hit"] else f"computed in {info['elapsed_s']:.2f} s"),
    ]
    if info.get("rays_brute_force"):
        lines.append(
            f"rays traced: {info['rays_traced']:,} of {info['rays_brute_force']:,} "
            f"({info['rays_traced'] / info['rays_brute_force']:.1%}; the rest culled by the "
            "exact shadow bounds)"
        )
    lines.append(f"{'panel':<8} {'mean lit (sunlit steps)':>24} {'min lit':>8}")
    for panel in dict.fromkeys(table.panel):
        sel = table.panel == panel
        lit = table.lit_fraction[:, sel]
        on = table.cos_incidence[:, sel] > 0
        mean = lit[on].mean() if on.any() else float("nan")
        low = lit[on].min() if on.any() else float("nan")
        lines.append(f"{panel:<8} {mean:>24.4f} {low:>8.4f}")
    return "\n".join(lines)


def shadow_loss_by_panel(table, layout) -> dict[str, float]:
    """Fraction of each panel's direct-sun energy lost to shadow over the table.

    ``sum((1 - lit) cos_i A d / r^2) / sum(cos_i A d / r^2)`` per panel, with
    ``d`` the disk fraction above the horizon, ``A`` the cell areas and ``r``
    the sun distance [au] (the irradiance's inverse-square factor).
    """
    table = table.reordered_to(layout)
    weight = table.disk_fraction / np.asarray(table.distance_au, dtype=float) ** 2
    full = table.cos_incidence * layout.area_m2[None, :] * weight[:, None]
    lost = (1.0 - table.lit_fraction) * full
    out = {}
    for panel in layout.panels:
        sel = layout.panel == panel
        total = full[:, sel].sum()
        out[str(panel)] = float(lost[:, sel].sum() / total) if total > 0 else 0.0
    return out
