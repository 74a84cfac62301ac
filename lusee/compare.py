"""Layouts side by side: ``lusee compare LAYOUT...`` and the report's layout section.

Each layout (a built-in name from :mod:`lusee_geom.layout_generators`: a top
pattern such as ``border`` or ``stripes`` with the scenario's side panels, ``none``
for the sides alone, a whole-layout generator such as ``sides``; or a layout CSV)
runs through its own :class:`lusee.chain.ModelChain` on the scenario's window,
assembly and attitude. Per layout and panel: the energy, the electrical loss to
shadow (against the same cells unshaded) and the sunlight blocked, the PV power at
dawn and dusk (:data:`lusee_sim.margins.DAYLIGHT_MARK_H` after sunrise / before sunset)
and the worst cell of each string. A layout without side panels (no panel whose
normal is near horizontal) is flagged: its dawn and dusk power come from the top
alone, so it is not comparable on them.

:meth:`LayoutComparison.write` writes ``compare.csv`` (layout x panel),
``compare_strings.csv`` (layout x string: its worst cell) and ``compare.png`` (the
cells of every layout on one colour scale, the occluders' outlines projected on
each panel plane drawn over them).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from lusee_geom.errors import InputError

__all__ = [
    "SIDE_NORMAL_Z_MAX",
    "LayoutComparison",
    "compare_layouts",
    "layout_overrides",
    "part_footprints",
]

#: A panel whose mean normal has ``|n_z|`` below this is a side panel [-] (normal within
#: 60 deg of horizontal).
SIDE_NORMAL_Z_MAX = 0.5

#: Flag of a layout without side panels.
NO_SIDES_FLAG = "no side panels: dawn and dusk power from the top alone, not comparable on them"


def layout_overrides(scenario: Any, spec: str) -> tuple[str, dict[str, Any]]:
    """The label and scenario overrides of one layout named on the command line.

    Parameters
    ----------
    scenario : lusee.scenario.Scenario
    spec : str
        A top pattern (``border``, ``stripes``, ``none``: the scenario's generator
        parameters with that top), a whole-layout generator (``sides``, ``default``),
        or a layout CSV path.

    Raises
    ------
    InputError
        ``spec`` is neither a built-in name nor an existing ``.csv`` file.
    """
    from lusee_geom.layout_generators import GENERATORS, NO_TOP, TOP_PATTERNS

    params = dict(scenario["layout.params"]) if scenario["layout.generator"] == "default" else {}
    if spec in TOP_PATTERNS or spec == NO_TOP:
        return spec, {
            "layout.file": "",
            "layout.generator": "default",
            "layout.params": {**params, "top": spec},
        }
    if spec in GENERATORS:
        own = spec == scenario["layout.generator"]
        return spec, {
            "layout.file": "",
            "layout.generator": spec,
            "layout.params": dict(scenario["layout.params"]) if own else {},
        }
    path = Path(spec)
    if path.suffix.lower() != ".csv" or not path.is_file():
        names = ", ".join(
            [*TOP_PATTERNS, NO_TOP, *(g for g in GENERATORS if g not in TOP_PATTERNS)]
        )
        raise InputError(
            f"{spec!r} is neither a built-in layout ({names}) nor an existing layout CSV",
            source="LAYOUT",
        )
    return path.stem, {"layout.file": str(path.resolve())}


def _side_panels(layout) -> list[str]:
    return [
        p
        for p in layout.panels
        if abs(float(layout.normal[layout.panel == p, 2].mean())) < SIDE_NORMAL_Z_MAX
    ]


def part_footprints(assembly, layout, turntable_deg: float = 0.0) -> dict[str, list[Any]]:
    """The occluders' outlines projected on each panel plane (body frame).

    For each panel (its mean centre and mean normal) and part: the vertices in front
    of the plane (more than 1 mm along the normal) are projected along the normal onto
    it, and their convex hull is the part's footprint there.

    Returns
    -------
    dict
        Panel -> list of ``(part name, (k, 3) float [m])``: closed outlines in 3D on the
        panel plane.
    """
    from scipy.spatial import ConvexHull, QhullError

    meshes = assembly.posed(turntable_deg=turntable_deg)
    names = [p.name for p in assembly.parts]
    out: dict[str, list[Any]] = {}
    for p in layout.panels:
        sel = layout.panel == p
        n = layout.normal[sel].mean(axis=0)
        n = n / np.linalg.norm(n)
        c = layout.center_m[sel].mean(axis=0)
        a = np.cross(n, [0.0, 0.0, 1.0] if abs(n[2]) < 0.9 else [1.0, 0.0, 0.0])
        a /= np.linalg.norm(a)
        b = np.cross(n, a)
        polys = []
        for name, mesh in zip(names, meshes, strict=True):
            v = np.asarray(mesh.vertices, dtype=float)
            front = v[(v - c) @ n > 1e-3]
            if len(front) < 3:
                continue
            uv = np.stack([(front - c) @ a, (front - c) @ b], axis=1)
            try:
                hull = ConvexHull(uv)
            except QhullError:  # a degenerate (flat, edge-on) footprint
                continue
            ring = uv[hull.vertices]
            polys.append((name, c + ring[:, :1] * a + ring[:, 1:] * b))
        out[str(p)] = polys
    return out


@dataclass
class LayoutComparison:
    """The result of :func:`compare_layouts`.

    Attributes
    ----------
    table : pandas.DataFrame
        One row per layout and panel (and ``all``): ``layout``, ``panel``, ``cells``,
        ``area_m2`` [m2], ``energy_Wh`` [Wh], ``electrical_loss``, ``sunlight_blocked``
        [-], ``dawn_<h>h_W``, ``dusk_<h>h_W`` [W], ``flag``.
    strings : pandas.DataFrame
        One row per layout and string: ``layout``, ``panel``, ``string_id``,
        ``electrical_loss``, ``sunlight_blocked`` [-], ``worst_cell``,
        ``worst_cell_sunlight_lost`` [-], ``worst_cell_lost_Wh`` [Wh].
    cells : dict of str to pandas.DataFrame
        Layout -> :func:`lusee_sim.shadow_loss.sunlight_lost_per_cell`.
    layouts : dict of str to lusee_geom.layout.Layout
    footprints : dict of str to dict
        Layout -> :func:`part_footprints`.
    flags : dict of str to str
        Layout -> why it is not compared on everything.
    window : str
        The window and the model choices, for captions.
    """

    table: pd.DataFrame
    strings: pd.DataFrame
    cells: dict[str, pd.DataFrame]
    layouts: dict[str, Any]
    footprints: dict[str, dict[str, list[Any]]]
    flags: dict[str, str] = field(default_factory=dict)
    window: str = ""

    def figure(self, path: str | Path) -> Path:
        """The comparison figure (:func:`lusee_viz.figures.layout_comparison_figure`)."""
        from lusee_viz.figures import layout_comparison_figure

        return layout_comparison_figure(
            self.layouts, self.cells, path, footprints=self.footprints, flags=self.flags,
            caption=self.window,
        )  # fmt: skip

    def write(self, directory: str | Path, stem: str = "compare") -> list[Path]:
        """Write ``STEM.csv``, ``STEM_strings.csv`` and ``STEM.png`` into ``directory``."""
        from lusee_geom.fileio import write_table

        d = Path(directory)
        d.mkdir(parents=True, exist_ok=True)
        write_table(self.table, d / f"{stem}.csv")
        write_table(self.strings, d / f"{stem}_strings.csv")
        return [d / f"{stem}.csv", d / f"{stem}_strings.csv", self.figure(d / f"{stem}.png")]

    def text(self) -> str:
        """The table as aligned plain text, flags and worst cells below it."""
        cols = [c for c in self.table.columns if c.startswith(("dawn_", "dusk_"))]
        lines = [
            f"{'layout':<12} {'panel':<6} {'cells':>5} {'energy':>10} {'electrical':>10} "
            f"{'sunlight':>9}  " + " ".join(f"{c[:-2]:>9}" for c in cols),
            f"{'':<12} {'':<6} {'':>5} {'[kWh]':>10} {'loss':>10} {'blocked':>9}  "
            + " ".join(f"{'[W]':>9}" for _ in cols),
        ]
        for r in self.table.itertuples(index=False):
            power = " ".join(
                f"{v:9.1f}" if v is not None and np.isfinite(v) else f"{'n/a':>9}"
                for v in (getattr(r, c) for c in cols)
            )
            lines.append(
                f"{r.layout:<12} {r.panel:<6} {r.cells:>5d} {r.energy_Wh / 1e3:>10.2f} "
                f"{r.electrical_loss:>10.2%} {r.sunlight_blocked:>9.2%}  {power}"
            )
        for name, flag in self.flags.items():
            lines.append(f"WARNING {name}: {flag}")
        lines.append("worst cell of each string (sunlight blocked on it):")
        for name, g in self.strings.groupby("layout", sort=False):
            cells = ", ".join(
                f"{r.string_id} {r.worst_cell} ({r.worst_cell_sunlight_lost:.1%})"
                for r in g.itertuples(index=False)
            )
            lines.append(f"  {name}: {cells}")
        return "\n".join(lines)


def _day(chain) -> tuple[Any, Any]:
    """The first sunrise of the window and the sunset after it (a time past the window's
    end when the window stops before it: dusk power is then n/a), or (None, None)."""
    ev = chain.sun_events()
    rises = ev.loc[ev["event"] == "sunrise", "time_utc"]
    if rises.empty:
        return None, None
    rise = rises.iloc[0]
    sets = ev.loc[(ev["event"] == "sunset") & (ev["time_utc"] > rise), "time_utc"]
    stop = np.datetime64(chain.scenario["time.stop"], "ns") + np.timedelta64(60, "D")
    return rise, (sets.iloc[0] if len(sets) else stop)


def compare_layouts(
    scenario: Any,
    specs: Sequence[str],
    *,
    progress: Callable[[str], None] | None = None,
    labels: Sequence[str] | None = None,
    base: Any = None,
) -> LayoutComparison:
    """Run each layout through the model chain and compare them (module docstring).

    Parameters
    ----------
    scenario : lusee.scenario.Scenario
        Window, site, assembly, attitude and PV models shared by every layout.
    specs : sequence of str
        Layouts (:func:`layout_overrides`).
    progress : callable, optional
        Called with each layout's label before it runs.
    labels : sequence of str, optional
        Labels to use instead of the names derived from ``specs``.
    base : lusee.chain.ModelChain, optional
        A chain already run on ``scenario``: a layout that leaves its scenario unchanged
        reuses it (its shading and power) instead of running again.

    Returns
    -------
    LayoutComparison

    Raises
    ------
    InputError
        No layouts, a bad layout name or file, two layouts with the same label.
    """
    from lusee_sim.margins import DAYLIGHT_MARK_H, daylight_margins
    from lusee_sim.shadow_loss import sunlight_lost_per_cell

    from lusee.chain import ModelChain
    from lusee.params import model_choices_caption

    if not specs:
        raise InputError("expected at least one layout", source="LAYOUT")
    resolved = [layout_overrides(scenario, s) for s in specs]
    if labels is not None:
        resolved = [(lab, o) for lab, (_, o) in zip(labels, resolved, strict=True)]
    seen = [lab for lab, _ in resolved]
    dup = sorted({x for x in seen if seen.count(x) > 1})
    if dup:
        raise InputError(f"layout {dup[0]!r} is named twice", source="LAYOUT")
    rows, strings, cells, layouts, feet, flags = [], [], {}, {}, {}, {}
    for label, overrides in resolved:
        if progress is not None:
            progress(label)
        variant = scenario.with_overrides(overrides, source=f"layout {label}")
        same = base is not None and dict(variant.values) == dict(base.scenario.values)
        chain = base if same else ModelChain(variant)
        layout, power = chain.layout, chain.power
        losses = chain.shadow_losses()
        per_cell = sunlight_lost_per_cell(chain.shading, layout)
        rise, sset = _day(chain)
        sides = _side_panels(layout)
        if not sides:
            flags[label] = NO_SIDES_FLAG
        marks: dict[str, dict[str, Any]] = {}
        for j, p in enumerate([*power.panels, "all"]):
            if rise is not None:
                pw = dataclasses.replace(
                    power,
                    total_power_W=power.total_power_W if p == "all" else power.panel_power_W[:, j],
                )
                marks[p] = daylight_margins(pw, rise, sset, 0.0)
        for j, p in enumerate([*power.panels, "all"]):
            sel = np.ones(layout.n_cells, bool) if p == "all" else layout.panel == p
            series = power.total_power_W if p == "all" else power.panel_power_W[:, j]
            key = "all" if p == "all" else p
            row = {
                "layout": label,
                "panel": p,
                "cells": int(sel.sum()),
                "area_m2": float(np.asarray(layout.area_m2)[sel].sum()),
                "energy_Wh": float(series.sum() * power.step_h),
                "electrical_loss": (
                    losses["electrical_loss"]["all"]
                    if p == "all"
                    else losses["electrical_loss"]["panel"][key]
                ),
                "sunlight_blocked": (
                    losses["sunlight_blocked"]["all"]
                    if p == "all"
                    else losses["sunlight_blocked"]["panel"][key]
                ),
            }
            for h in DAYLIGHT_MARK_H:
                m = marks.get(p)
                row[f"dawn_{h:g}h_W"] = m["dawn_power_W"][f"{h:g}"] if m else None
                row[f"dusk_{h:g}h_W"] = m["dusk_power_W"][f"{h:g}"] if m else None
            row["flag"] = flags.get(label, "") if p == "all" else ""
            rows.append(row)
        for sid, g in per_cell.groupby("string_id", sort=False):
            worst = g.loc[g["lost_fraction"].idxmax()]
            strings.append(
                {
                    "layout": label,
                    "panel": str(worst["panel"]),
                    "string_id": str(sid),
                    "electrical_loss": losses["electrical_loss"]["string"][str(sid)],
                    "sunlight_blocked": losses["sunlight_blocked"]["string"][str(sid)],
                    "worst_cell": str(worst["cell_id"]),
                    "worst_cell_sunlight_lost": float(worst["lost_fraction"]),
                    "worst_cell_lost_Wh": float(worst["lost_Wh"]),
                }
            )
        cells[label] = per_cell
        layouts[label] = layout
        feet[label] = part_footprints(
            chain.assembly, layout, float(scenario["assembly.turntable_deg"])
        )
    return LayoutComparison(
        table=pd.DataFrame(rows),
        strings=pd.DataFrame(strings),
        cells=cells,
        layouts=layouts,
        footprints=feet,
        flags=flags,
        window=model_choices_caption(scenario),
    )
