"""The geometry summary and the command line's text reports.

:func:`geometry_summary` checks and summarises a scenario's instrument (parts,
cells per panel and string, PV areas, validation); the ``format_*`` functions
turn results into the text the command line prints.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pandas as pd

from lusee_geom.times import iso_utc_seconds

__all__ = [
    "format_events",
    "format_geometry",
    "format_shading",
    "geometry_summary",
    "iso_utc_seconds",
]


def format_events(frame: pd.DataFrame) -> str:
    """Events as an aligned text table (times to the second, UTC)."""
    if frame.empty:
        return "no sun events in the window"
    lines = [f"{'event':<12} {'time_utc':<20} {'sun_az_deg':>10}"]
    for row in frame.itertuples(index=False):
        t = iso_utc_seconds(row.time_utc)
        lines.append(f"{row.event:<12} {t:<20} {row.sun_az_deg:>10.3f}")
    return "\n".join(lines)


def _cells_inside_parts(assembly, layout, turntable_deg: float) -> list[dict[str, Any]]:
    """Cells covered by a watertight part, by area (:meth:`ShadowScene.buried_cells`)."""
    from lusee_geom.shading import ShadowScene

    return ShadowScene.from_assembly(assembly, layout, turntable_deg).buried_cells()


def geometry_summary(scenario) -> dict[str, Any]:
    """Parts, cells per panel and string, PV areas and validation results.

    Returns
    -------
    dict
        JSON-serialisable; ``layout.valid`` is False when a check failed;
        ``layout.cells`` lists every cell's ``cell_id``, ``panel``,
        ``string_id``, ``area_m2`` [m2], body-frame unit ``normal`` and
        ``center_m`` [m].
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
        names = ", ".join(
            f"{b['cell_id']} in {b['part']} ({b['fraction']:.0%} of its area)" for b in buried[:5]
        )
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
            "cells": _cell_records(layout),
        },
    }


def _cell_records(layout) -> list[dict[str, Any]]:
    """Each cell's id, panel, string, area [m2], body-frame unit normal and centre [m]
    (:func:`lusee_geom.exports.cell_geometry_frame`), for area weighting without the API."""
    from lusee_geom.exports import cell_geometry_frame

    frame = cell_geometry_frame(layout)
    return [
        {
            "cell_id": r.cell_id,
            "panel": r.panel,
            "string_id": r.string_id,
            "area_m2": float(r.area_m2),
            "normal": [float(r.normal_x), float(r.normal_y), float(r.normal_z)],
            "center_m": [float(r.center_x_m), float(r.center_y_m), float(r.center_z_m)],
        }
        for r in frame.itertuples(index=False)
    ]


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
        f"{'part':<22} {'group':<10} {'triangles':>9} {'watertight':>10} {'convex':>6} "
        f"{'holes':>5}   bbox min .. max [m]",
    ]
    for p in a["parts"]:
        lo = ", ".join(f"{x:+.3f}" for x in p["bbox_min_m"])
        hi = ", ".join(f"{x:+.3f}" for x in p["bbox_max_m"])
        holes = p.get("holes", 0)
        out.append(
            f"{p['name']:<22} {p['group']:<10} {p['n_triangles']:>9} "
            f"{'yes' if p['watertight'] else 'NO':>10} {'yes' if p.get('convex') else 'no':>6} "
            f"{holes:>5}   ({lo}) .. ({hi})"
            + (f"  open: {p['boundary_length_m']:.3f} m of boundary" if holes else "")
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


def format_shading(table, info: dict[str, Any]) -> str:
    """A short text summary of a shading table."""
    lines = [
        f"shadows: {table.n_steps} steps x {table.n_cells} cells, method "
        f"{table.metadata['method']}"
        + (" (chosen by auto)" if table.metadata.get("method_requested") == "auto" else "")
        + (f" at {table.metadata['resolution_mm']} mm" if table.metadata["resolution_mm"] else "")
        + f", sun {table.metadata['sun_disk']}, "
        + ("from cache" if info["cache_hit"] else f"computed in {info['elapsed_s']:.2f} s"),
    ]
    if info.get("rays_brute_force"):
        lines.append(
            f"rays traced: {info['rays_traced']:,} of {info['rays_brute_force']:,} "
            f"({info['rays_traced'] / info['rays_brute_force']:.1%}; the rest culled by the "
            "parts' bounding proxies)"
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
