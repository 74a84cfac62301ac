"""``lusee export sam|pvsyst|pvlib``: shading for other PV tools (:mod:`lusee_geom.exports`).

:func:`add_export_parser` adds the subcommand to the ``lusee`` parser (it
imports nothing heavy, so ``lusee --help`` stays instant); :func:`cmd_export`
runs it. The shading table comes from ``--shading TABLE`` or from the
scenario's model chain (:class:`lusee.chain.ModelChain`, cached); the
direction tables of PVsyst and SAM come from ``--lut LUT.nc`` or from a
lookup table built from the scenario's assembly exactly on the export grid.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

__all__ = ["add_export_parser", "cmd_export"]

_TOOLS = ("sam", "pvsyst", "pvlib")


def add_export_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Add the ``export`` subcommand to ``subparsers`` (from ``add_subparsers``).

    Parameters
    ----------
    subparsers : argparse._SubParsersAction
        The ``lusee`` parser's subparsers.

    Returns
    -------
    argparse.ArgumentParser
        The ``export`` parser; its default ``func`` is :func:`cmd_export`.
    """
    p = subparsers.add_parser(
        "export",
        help="shading for SAM, PVsyst or pvlib (body frame)",
        description="Export the scenario's shading (or a table given with --shading, or a "
        "lookup table given with --lut) in another PV tool's format, in the lander body "
        "frame: pvsyst: a near-shading factor table per panel (heights 2 and 10-90 deg, "
        "azimuths -180..180 deg in 20 deg steps, PVsyst's azimuth convention); sam: the "
        "azimuth-by-altitude beam shading loss [%%] per subarray (panel), and the beam loss "
        "time series per panel at the table's steps and resampled to SAM's 8760 hours; "
        "pvlib: per string and step the shaded fraction and the number of shaded cells. "
        "Writes into --out (a directory, with cells.csv: cell areas, normals and centres; "
        "for pvlib a .csv or .parquet file, with OUT_STEM.cells.csv beside it).",
    )
    p.add_argument("tool", choices=_TOOLS, help="target tool: %(choices)s")
    p.add_argument("-s", "--scenario", metavar="FILE", help="scenario TOML (default: built-in)")
    p.add_argument(
        "--shading",
        metavar="TABLE",
        help="a shading table written earlier (default: the scenario's)",
    )
    p.add_argument(
        "--lut",
        metavar="LUT.nc",
        help="pvsyst, sam: a lookup table from `lusee lut` (default: built from the "
        "scenario's assembly on the export grid)",
    )
    p.add_argument(
        "-o",
        "--out",
        metavar="PATH",
        help="output directory (pvlib: a .csv or .parquet file); default "
        "export-TOOL (pvlib: pvlib_strings.csv)",
    )
    p.add_argument(
        "--convention",
        choices=("north", "south"),
        default="north",
        help="pvsyst: azimuth convention of PVsyst's northern hemisphere (0 = South, "
        "default) or southern hemisphere (0 = North); East negative in both",
    )
    p.add_argument(
        "--no-timeseries",
        action="store_true",
        help="sam: only the azimuth-by-altitude tables (no shading run)",
    )
    p.add_argument(
        "--no-hourly",
        action="store_true",
        help="sam: skip the 8760-hour resampling of the time series",
    )
    p.add_argument(
        "--fill-pct",
        type=float,
        default=0.0,
        metavar="X",
        help="sam: loss [%%] of the 8760 hours outside the window (default 0)",
    )
    p.add_argument(
        "--tol",
        type=float,
        default=1e-6,
        metavar="X",
        help="pvlib: a cell counts as shaded below lit fraction 1 - X (default 1e-6)",
    )
    p.add_argument("--no-cache", action="store_true", help="recompute, ignore the cache")
    p.set_defaults(func=cmd_export)
    return p


def _table(args: argparse.Namespace, chain: Any) -> Any:
    """The shading table: ``--shading`` (checked against the layout) or the chain's."""
    if args.shading:
        from lusee_geom.table_io import read_shading_table

        table = read_shading_table(args.shading)
        return table.reordered_to(chain.layout, source=args.shading)
    return chain.shading


def _lut(args: argparse.Namespace, chain: Any, az_deg: Any, el_deg: Any) -> Any:
    """The lookup table: ``--lut``, or built on the export grid from the scenario."""
    import numpy as np

    from lusee_geom import lut as lut_mod

    if args.lut:
        return lut_mod.ShadingLUT.from_netcdf(args.lut)
    az = np.unique(np.mod(np.asarray(az_deg, dtype=float), 360.0))
    el = np.unique(np.asarray(el_deg, dtype=float))
    sc = chain.scenario
    return lut_mod.build_lut_for_assembly(
        chain.assembly,
        chain.layout,
        sc["assembly.turntable_deg"],
        az,
        el,
        sun_disk=sc["shading.sun_disk"],
    )


def cmd_export(args: argparse.Namespace) -> int:
    """Run ``lusee export`` on parsed arguments; returns the exit status (0).

    Parameters
    ----------
    args : argparse.Namespace
        From the parser of :func:`add_export_parser`: ``tool``, ``scenario``,
        ``shading``, ``lut``, ``out``, ``convention``, ``no_timeseries``,
        ``no_hourly``, ``fill_pct``, ``tol``, ``no_cache``.

    Raises
    ------
    InputError
        Bad files or values (the ``lusee`` main turns it into one line and exit 2).
    """
    from lusee.chain import ModelChain
    from lusee_geom import exports
    from lusee_geom.errors import InputError
    from lusee_geom.fileio import checked_suffix

    tool = args.tool
    if tool == "pvlib":
        out = Path(args.out or "pvlib_strings.csv")
        checked_suffix(out, (".csv", ".parquet"), "--out")
    else:
        out = Path(args.out or f"export-{tool}")
        if out.exists() and not out.is_dir():
            raise InputError("expected a directory, got a file", source="--out")
    if not 0.0 <= args.fill_pct <= 100.0:
        raise InputError(f"expected 0 to 100, got {args.fill_pct:g}", source="--fill-pct")
    chain = ModelChain(args.scenario, use_cache=not args.no_cache, progress=True)
    layout = chain.layout
    written: list[Path] = []
    if tool == "pvsyst":
        lut = _lut(
            args,
            chain,
            exports.body_azimuth_from_pvsyst(exports.PVSYST_AZIMUTHS_DEG, args.convention),
            exports.PVSYST_HEIGHTS_DEG,
        )
        paths = exports.write_pvsyst_tables(lut, layout, out, convention=args.convention)
        written += paths.values()
    elif tool == "sam":
        lut = _lut(args, chain, exports.SAM_AZIMUTHS_DEG, exports.SAM_ALTITUDES_DEG)
        written += exports.write_sam_azal(lut, layout, out).values()
        if not args.no_timeseries:
            table = _table(args, chain)
            paths = exports.write_sam_timeseries(
                table, layout, out, hourly=not args.no_hourly, fill_pct=args.fill_pct
            )
            written += paths.values()
    else:
        table = _table(args, chain)
        written.append(exports.write_pvlib_shading(table, layout, out, tol=args.tol))
    cells = out / "cells.csv" if tool != "pvlib" else out.with_name(out.stem + ".cells.csv")
    written.append(exports.write_cell_geometry(layout, cells))
    print(
        f"export {tool}: {layout.n_cells} cells, {len(layout.panels)} panels, "
        f"{len(layout.strings)} strings (lander body frame)"
    )
    for path in written:
        print(f"wrote {path}")
    return 0
