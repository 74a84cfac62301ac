"""From a LuSEE shading table to a pvlib shading loss, compared with the toolkit's own model.

Run:  python docs/examples/pvlib_from_lusee.py [TABLE]

Without TABLE, a 13-cell string (one bypass diode per cell, as on LuSEE-Night)
with one cell shaded progressively is built here. With TABLE (a shading table
of the built-in scenario, e.g. from ``lusee shadows``), the strings of that
table are used and the steps with the most shaded cells are shown.

The shaded fraction and the shaded cells (pvlib's "blocks") come from
``lusee_geom.exports.pvlib_string_shading`` (what ``lusee export pvlib``
writes); pvlib's ``shading.direct_martinez`` turns them into a loss of DC
power. On the Moon there is no sky diffuse light: the plane-of-array global
irradiance is the direct beam, so ``poa_global == poa_direct``.
"""

from __future__ import annotations

import sys

import numpy as np
import pandas as pd
import pvlib
from lusee_sim.string import string_mpp

from lusee_geom.exports import pvlib_string_shading
from lusee_geom.layout import Layout
from lusee_geom.tables import ShadingTable

SOLAR_W_M2 = 1361.0  # AM0 at 1 au
CELL_T_C = 28.0


def demo_table() -> tuple[ShadingTable, Layout]:
    """One string of 13 cells; cell 0 goes from lit to fully shaded, then cell 1 too."""
    n = 13
    layout = Layout(
        cell_id=[f"c{i:02d}" for i in range(n)],
        string_id=["S1"] * n,
        panel=["top"] * n,
        center_m=[(0.09 * i, 0.0, 0.0) for i in range(n)],
        u=[(1.0, 0.0, 0.0)] * n,
        v=[(0.0, 1.0, 0.0)] * n,
        width_m=[0.08] * n,
        height_m=[0.04] * n,
    )
    lit_c0 = np.array([1.0, 0.9, 0.75, 0.5, 0.25, 0.0, 0.0, 0.0])
    lit_c1 = np.array([1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 0.5, 0.0])
    lit = np.ones((lit_c0.size, n))
    lit[:, 0], lit[:, 1] = lit_c0, lit_c1
    t = np.datetime64("2026-01-01T12:00", "ns") + np.arange(lit_c0.size) * np.timedelta64(15, "m")
    k = lit_c0.size
    table = ShadingTable(
        "time_utc", t, np.asarray(layout.cell_id), np.asarray(layout.panel),
        np.asarray(layout.string_id), lit, np.ones((k, n)), np.ones(k), np.full(k, 180.0),
        np.full(k, 90.0), np.ones(k),
    )  # fmt: skip
    return table, layout


def compare(table: ShadingTable, layout: Layout, rows: pd.DataFrame) -> pd.DataFrame:
    """pvlib's direct_martinez loss against the toolkit's string MPP (bypass per cell)."""
    t = table.reordered_to(layout)
    pos = {v: i for i, v in enumerate(np.asarray(t.index))}
    out = []
    for r in rows.itertuples(index=False):
        ix = layout.strings[r.string_id]
        step = pos[np.datetime64(r.time_utc, "ns")]
        beam = SOLAR_W_M2 * t.cos_incidence[step, ix]  # unshaded direct beam on each cell
        g = beam * t.lit_fraction[step, ix]
        p_shaded = float(string_mpp(None, g, CELL_T_C).power_W)
        p_full = float(string_mpp(None, beam, CELL_T_C).power_W)
        poa = SOLAR_W_M2 * r.cos_incidence
        martinez = pvlib.shading.direct_martinez(
            poa, poa, r.shaded_fraction, r.shaded_cells, r.total_cells
        )
        out.append(
            {
                "time_utc": r.time_utc,
                "string_id": r.string_id,
                "shaded_fraction": r.shaded_fraction,
                "shaded_cells": r.shaded_cells,
                "loss_direct_martinez": float(martinez),
                "loss_lusee_mpp": 1.0 - p_shaded / p_full if p_full > 0 else np.nan,
                "loss_linear": r.shaded_fraction,
            }
        )
    return pd.DataFrame(out)


def main(argv: list[str]) -> int:
    if argv:
        from lusee.chain import ModelChain
        from lusee_geom.table_io import read_shading_table

        layout = ModelChain(None).layout
        table = read_shading_table(argv[0])
        frame = pvlib_string_shading(table, layout)
        frame = frame[frame["cos_incidence"] > 0.1]
        rows = frame.sort_values("shaded_cells", ascending=False).head(8)
    else:
        table, layout = demo_table()
        rows = pvlib_string_shading(table, layout)
    result = compare(table, layout, rows)
    print(f"pvlib {pvlib.__version__}: shading.direct_martinez against the LuSEE string MPP")
    with pd.option_context("display.width", 120, "display.float_format", "{:.3f}".format):
        print(result.to_string(index=False))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
