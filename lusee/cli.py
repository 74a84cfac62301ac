"""The ``lusee`` command line: parse, then call one pipeline function per subcommand.

The command line is the one place that sees ``lusee_geom``, ``sim`` and
``viz``; it imports the latter two only inside the subcommands that need them.
Bad input of any kind ends in one line on stderr naming the file or flag, the
field and what was expected, and exit status 2, never a traceback.
"""

from __future__ import annotations

import argparse
import errno
import json
import logging
import math
import os
import re
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from lusee.console import process_started
from lusee_geom import __version__
from lusee_geom.errors import InputError

__all__ = ["build_parser", "main"]

#: When this process started (``time.perf_counter()``): printed totals count from here,
#: the interpreter's start-up and every import included [s].
_STARTED = process_started()


# flag dest -> scenario key
_SCENARIO_FLAGS: dict[str, str] = {
    "site_lat_deg": "site.lat_deg",
    "site_lon_deg": "site.lon_deg",
    "horizon_csv": "site.horizon_csv",
    "start": "time.start",
    "stop": "time.stop",
    "step": "time.step",
    "assembly": "assembly.manifest",
    "turntable_deg": "assembly.turntable_deg",
    "yaw_deg": "attitude.yaw_deg",
    "pitch_deg": "attitude.pitch_deg",
    "roll_deg": "attitude.roll_deg",
    "layout": "layout.file",
    "sun_csv": "shading.sun_csv",
    "method": "shading.method",
    "resolution_mm": "shading.resolution_mm",
    "sun_disk": "shading.sun_disk",
    "backend": "shading.backend",
}


def _add_scenario(p: argparse.ArgumentParser, *, geometry: bool, time: bool) -> None:
    g = p.add_argument_group("scenario (flags override the scenario file)")
    g.add_argument("-s", "--scenario", metavar="FILE", help="scenario TOML (default: built-in)")
    if time:
        g.add_argument("--start", metavar="UTC", help="window start, e.g. 2026-01-01T00:00")
        g.add_argument("--stop", metavar="UTC", help="window end")
        g.add_argument("--step", metavar="STEP", help="time step, e.g. 15min, 1h")
        g.add_argument("--site-lat-deg", type=float, metavar="DEG", help="site latitude [deg]")
        g.add_argument(
            "--site-lon-deg", type=float, metavar="DEG", help="site east longitude [deg]"
        )
        g.add_argument(
            "--horizon-csv", metavar="FILE", help="horizon profile azimuth_deg,elevation_deg"
        )
    if geometry:
        g.add_argument(
            "--assembly", metavar="MANIFEST", help="assembly manifest TOML or builtin:NAME"
        )
        g.add_argument("--layout", metavar="CELLS.csv", help="PV layout CSV")
        g.add_argument("--turntable-deg", type=float, metavar="DEG", help="turntable angle [deg]")
        g.add_argument("--yaw-deg", type=float, metavar="DEG", help="lander yaw [deg]")
        g.add_argument("--pitch-deg", type=float, metavar="DEG", help="lander pitch [deg]")
        g.add_argument("--roll-deg", type=float, metavar="DEG", help="lander roll [deg]")


#: Choices of the flags that set a scenario key with choices (the scenario schema's own,
#: ``lusee.scenario.SCHEMA``; repeated here so that building the parser imports nothing
#: heavy; tests/test_cli_habits.py checks they agree).
CHOICES: dict[str, tuple[str, ...]] = {
    "method": ("auto", "exact", "sampled", "rays"),
    "sun_disk": ("point", "disk"),
    "backend": ("auto", "embreex", "open3d", "triangle"),
    "model": ("electrical", "simple"),
}


def _add_shading(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("shading (flags override the scenario file)")
    g.add_argument("--sun-csv", metavar="FILE", help="body-frame sun az_deg,el_deg per step")
    g.add_argument("-m", "--method", choices=CHOICES["method"],
                   help="shadow method (scenario default: auto)")  # fmt: skip
    g.add_argument("--resolution-mm", type=float, metavar="R", help="rays sample spacing [mm]")
    g.add_argument("--sun-disk", choices=CHOICES["sun_disk"],
                   help="point (default) or disk (penumbra)")  # fmt: skip
    g.add_argument("--backend", choices=CHOICES["backend"], help="ray backend (default auto)")
    g.add_argument("--no-cache", action="store_true", help="recompute, ignore the result cache")


def _add_verbosity(p: argparse.ArgumentParser) -> None:
    """``-q``/``-v`` on a parser (before or after the subcommand: the defaults are
    suppressed, so a subcommand's parser never resets what the top level set)."""
    g = p.add_argument_group("output")
    g.add_argument("-q", "--quiet", action="store_true", default=argparse.SUPPRESS,
                   help="warnings and errors only, no progress")  # fmt: skip
    g.add_argument("-v", "--verbose", action="count", default=argparse.SUPPRESS,
                   help="debug log lines too (each with its module)")  # fmt: skip


def _scenario_from_args(args: argparse.Namespace):  # -> Scenario
    from lusee.scenario import load_scenario

    scenario = load_scenario(args.scenario)
    overrides: dict[str, Any] = {}
    for dest, key in _SCENARIO_FLAGS.items():
        value = getattr(args, dest, None)
        if value is None:
            continue
        if key in ("site.horizon_csv", "layout.file", "shading.sun_csv"):
            value = str(Path(value).resolve())
        if key == "assembly.manifest" and not str(value).startswith("builtin:"):
            value = str(Path(value).resolve())
        overrides[key] = value
    return scenario.with_overrides(overrides)


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # this (sub)command's usage, one error line, exit 2
        self.print_usage(sys.stderr)
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``lusee`` (all subcommands)."""
    parser = _Parser(
        prog="lusee",
        description="LuSEE-Night solar shadowing and power toolkit.",
    )
    parser.add_argument("--version", action="version", version=f"lusee {__version__}")
    _add_verbosity(parser)
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)

    p = sub.add_parser(
        "run",
        help="the whole study: sun, shadows, power, SOC, ConOps, trades, figures, playback, "
        "report",
        description="Run every stage on a scenario (the built-in default when none is given) "
        "into a directory: geometry, sun track and events, the shading table, PV power "
        "(aligned and misaligned), the constant-load SOC analysis, the ConOps simulation, "
        "the side-fraction and tilt trades, the figures, the rerun playback, report.md and "
        "summary.json, led by the year: every lunation of the scenario's year (energy per "
        "lunar day at BOL and EOL, night length, the worst lunation). Stages are cached in "
        "the directory: a rerun redoes only the stages whose inputs changed, and an "
        "interrupted run resumes.",
    )
    _add_scenario(p, geometry=True, time=True)
    _add_shading(p)
    p.add_argument("-o", "--out", metavar="DIR", default="lusee-out", help="output directory")
    p.add_argument(
        "--no-year", action="store_true", help="skip the year of lunations (report.year = false)"
    )
    p.set_defaults(func=_cmd_run)

    p = sub.add_parser(
        "sun",
        help="sun track or rise/set events at the site",
        description="Sun position at the site over a time window (offline ephemeris), "
        "or its events: sunrise, sunset, first and last light, noon.",
    )
    _add_scenario(p, geometry=False, time=True)
    p.add_argument("--events", action="store_true", help="list events instead of the track")
    p.add_argument("-o", "--out", metavar="FILE", help=".csv or .parquet (default: print)")
    p.set_defaults(func=_cmd_sun)

    p = sub.add_parser(
        "geometry",
        help="parts, cells, PV areas and validation of a scenario's instrument",
        description="Summarise the assembly and the PV layout of a scenario.",
    )
    _add_scenario(p, geometry=True, time=False)
    p.add_argument("--json", metavar="FILE", help="also write the summary as JSON")
    p.set_defaults(func=_cmd_geometry)

    p = sub.add_parser(
        "shadows",
        help="per-cell lit fractions (and ray-traced masks): the shading table",
        description="Shade every cell at every step of the scenario (or of --sun-csv) and "
        "write the shading table: Parquet or CSV in long form, or NetCDF (time x cell), "
        "chosen by the extension; with --method rays, bit-packed masks beside it.",
    )
    _add_scenario(p, geometry=True, time=True)
    _add_shading(p)
    p.add_argument("-o", "--out", metavar="TABLE", default="shading.parquet",
                   help=".parquet, .csv or .nc (default shading.parquet)")  # fmt: skip
    p.set_defaults(func=_cmd_shadows)

    p = sub.add_parser(
        "power",
        help="PV power per string, panel and in total from the shading table",
        description="Run the PV model (temperature, efficiency, derates, single-diode cells "
        "in strings with bypass diodes, maximum power point) on the scenario's shading "
        "table, or on one given with --shading. Writes the per-string table (long form: "
        "step or time_utc, string_id, panel, current_A, voltage_V, power_W) to --out and "
        "the per-panel and total power to OUT.panels.EXT beside it.",
    )
    _add_scenario(p, geometry=True, time=True)
    _add_shading(p)
    p.add_argument("--shading", metavar="TABLE", help="a shading table written earlier")
    p.add_argument("--model", choices=CHOICES["model"], help="PV model (default electrical)")
    p.add_argument("--irradiance-W-m2", type=float, metavar="X",
                   help="fixed irradiance [W/m2] instead of the ephemeris")  # fmt: skip
    p.add_argument("--temperature-C", type=float, metavar="T",
                   help="fixed PV temperature [C] instead of the surface model")  # fmt: skip
    p.add_argument(
        "-o", "--out", metavar="POWER", default="power.parquet", help=".parquet or .csv"
    )
    p.add_argument("--summary", metavar="JSON", help="also write energy per lunar day as JSON")
    p.set_defaults(func=_cmd_power)

    p = sub.add_parser(
        "trade",
        help="trade studies: side-fraction, tilt, misalignment, layouts, turntable",
        description="Sweep one design parameter on the scenario and write a table, a PNG "
        "figure and a summary JSON into --out. Cases run on a pluggable executor: local "
        "processes by default, Dask distributed with --scheduler ADDRESS (or --executor "
        "dask for an in-process LocalCluster).",
    )
    p.add_argument("kind", choices=_TRADES, help="which trade")
    _add_scenario(p, geometry=True, time=True)
    p.add_argument(
        "--values",
        metavar="LIST",
        help="comma-separated sweep values (side fractions, tilts or turntable "
        "angles [deg]); misalignment: the grid for each of yaw, pitch, roll [deg]",
    )
    p.add_argument(
        "--layout-files",
        metavar="CSV[,CSV...]",
        action="append",
        default=[],
        help="layouts trade: user layout CSVs beside the built-in patterns (comma-separated, "
        "or the flag repeated)",
    )
    p.add_argument(
        "--shade-via",
        choices=("lut", "exact"),
        default="lut",
        help="misalignment: shade via the body-frame lookup table or exactly",
    )
    p.add_argument(
        "--trade-step",
        default="1h",
        metavar="STEP",
        help="time step inside the trade (default 1h)",
    )
    p.add_argument("--executor", choices=("local", "dask", "serial"), default="local")
    p.add_argument("--scheduler", metavar="ADDRESS", help="Dask scheduler address")
    p.add_argument("-j", "--workers", type=int, metavar="N",
                   help="worker processes or threads")  # fmt: skip
    p.add_argument("-o", "--out", metavar="DIR", default="trades", help="output directory")
    p.set_defaults(func=_cmd_trade)  # fmt: skip

    p = sub.add_parser(
        "soc",
        help="battery state of charge: the paper's constant-load analysis",
        description="The paper's constant-load power balance: night and day loads with "
        "the 10%% margin, the night length from the ephemeris (or --night-hours), the PV "
        "power of the power model; battery draw, runtime to --min-soc, whether continuous "
        "night science is possible, daytime recharge hours, and the SOC over the window.",
    )
    _add_scenario(p, geometry=True, time=True)
    p.add_argument(
        "--constant-loads",
        action="store_true",
        required=True,
        help="the constant-load model (the time-varying model is `lusee conops`)",
    )
    p.add_argument(
        "--min-soc",
        type=float,
        metavar="X",
        help="SOC floor as a fraction (0.3 is 30%%; default: the scenario's conops.soc_floor, "
        "0.3)",
    )
    p.add_argument(
        "--night-hours",
        type=float,
        metavar="H",
        help="night length [h] (default: from the ephemeris)",
    )
    p.add_argument("-o", "--out", metavar="SOC", default="soc.parquet", help=".parquet or .csv")
    p.add_argument("--summary", metavar="JSON", help="also write the summary as JSON")
    p.set_defaults(func=_cmd_soc)  # fmt: skip

    p = sub.add_parser(
        "conops",
        help="ConOps simulator over lunar cycles: modes, relay passes, SOC, data, temperature",
        description="Simulate the instrument's operations over N lunar cycles (sunrise to "
        "sunrise, from the first sunrise at or after the scenario's start): the ConOps "
        "table (a file, or the planner's, whose night duty cycle keeps the dawn SOC above "
        "the floor plus margin), relay passes, safe modes, the battery, the SSD and the "
        "enclosure temperature. Writes the time series to --out, the switch log to "
        "OUT.switches.csv, one row per lunar day and night to OUT.phases.csv and the table "
        "used to OUT.conops.csv beside it.",
    )
    _add_scenario(p, geometry=True, time=True)
    p.add_argument("--cycles", type=int, metavar="N", help="lunar cycles (default conops.cycles)")
    p.add_argument("--table", metavar="CONOPS.csv", help="ConOps table (default: the planner's)")
    p.add_argument("--pass-file", metavar="CSV", help="relay passes start_utc,end_utc")
    p.add_argument("-o", "--out", metavar="TIMESERIES", default="conops.parquet",
                   help=".parquet or .csv (default conops.parquet)")  # fmt: skip
    p.add_argument("--summary", metavar="JSON", help="also write the summary as JSON")
    p.add_argument("--perturb", action="append", default=[], metavar="NAME=VALUE",
                   help="rerun the plan's table against a perturbation and report the first "
                   "broken constraint (repeatable): pv=0.9 (10%% less PV), missed-week=N "
                   "(no relay for 7 days from cycle N's sunset, or =YYYY-MM-DD), "
                   "colder-night=K (night enclosure K kelvin colder)")  # fmt: skip
    p.set_defaults(func=_cmd_conops)

    p = sub.add_parser(
        "playback",
        help="3D playback in rerun: shadows moving over the window, power, SOC, modes",
        description="Write a rerun recording (.rrd) of the scenario's window (or the window "
        "given with --start/--stop, or its first lunar days with --days): the part meshes, "
        "the cells coloured by lit fraction, the sun, "
        "the exact shadow outlines, the ray-traced masks (with --method rays), and beside "
        "them PV power per panel and in total and the ConOps run's SOC, mode, data volume "
        "and enclosure temperature (one cycle from the first sunrise; --no-conops leaves "
        "them out). --spawn opens the viewer when a display is available; otherwise the "
        "file is saved. --serve-web serves it to a browser, --screenshots DIR saves what a "
        "headless rerun viewer shows on open (see docs/playback.md).",
    )
    _add_scenario(p, geometry=True, time=True)
    _add_shading(p)
    p.add_argument("--no-conops", action="store_true",
                   help="leave out the ConOps series (SOC, mode, data, temperature)")  # fmt: skip
    p.add_argument("--no-outlines", action="store_true", help="skip the shadow outlines")
    p.add_argument("--days", type=int, metavar="N",
                   help="only the first N lunar days of the window (from 1 h before the first "
                   "sunrise to 1 h after the N-th sunset); default the whole window")  # fmt: skip
    p.add_argument("--spawn", action="store_true", help="open the rerun viewer if possible")
    p.add_argument("--serve-web", action="store_true",
                   help="then serve the recording to a web browser (rerun --serve-web; "
                   "Ctrl-C ends it)")  # fmt: skip
    p.add_argument("--screenshots", metavar="DIR",
                   help="then save PNG screenshots of a headless rerun viewer on the recording "
                   "(needs a Vulkan adapter: mesa-vulkan-drivers without a GPU)")  # fmt: skip
    p.add_argument("-o", "--out", metavar="RUN.rrd", default="playback.rrd", help="recording file")
    p.set_defaults(func=_cmd_playback)

    p = sub.add_parser(
        "lut",
        help="body-frame lookup table of lit fractions over sun azimuth and elevation",
        description="Tabulate every cell's lit fraction over a grid of body-frame sun "
        "directions (finer near the horizon), reusable for any attitude or date, and "
        "report its interpolation error against direct computation.",
    )
    _add_scenario(p, geometry=True, time=False)
    p.add_argument("--az-step-deg", type=float, default=2.0, metavar="DEG",
                   help="azimuth step [deg] (default 2)")  # fmt: skip
    p.add_argument("--min-el-deg", type=float, default=-20.0, metavar="DEG",
                   help="lowest elevation [deg] (default -20)")  # fmt: skip
    p.add_argument("--sun-disk", choices=CHOICES["sun_disk"], help="point (default) or disk")
    p.add_argument("--error-samples", type=int, default=2000, metavar="N",
                   help="random directions for the error report (0: skip)")  # fmt: skip
    p.add_argument("-o", "--out", metavar="LUT.nc", default="lut.nc", help="NetCDF output")
    p.set_defaults(func=_cmd_lut)

    from lusee.export_cli import add_export_parser

    add_export_parser(sub)

    p = sub.add_parser(
        "layout",
        help="write the scenario's PV layout (e.g. a built-in one) as a layout CSV",
        description="Write the cells of the scenario's layout (its file, or the built-in "
        "generator with its parameters) as a layout CSV to start your own from; the cell "
        "areas and normals go to CELLS.geometry.csv beside it.",
    )
    _add_scenario(p, geometry=True, time=False)
    p.add_argument("--export", metavar="CELLS.csv", required=True, help="layout CSV to write")
    p.set_defaults(func=_cmd_layout)

    p = sub.add_parser(
        "compare",
        help="layouts side by side: energy, electrical and sunlight loss, dawn/dusk power",
        description="Run each layout (a built-in name: border, stripes, none, sides, "
        "default; or a layout CSV) on the scenario's window, assembly and attitude and "
        "compare them per panel: energy, electrical loss to shadow against the same cells "
        "unshaded, sunlight blocked, PV power 1, 6 and 24 h after sunrise and before sunset, "
        "and the worst cell of each string. A layout without side panels is flagged. "
        "Writes DIR/compare.csv, DIR/compare_strings.csv and DIR/compare.png (one colour "
        "scale for all layouts, the occluders' outlines over the cells).",
    )
    p.add_argument("layouts", nargs="+", metavar="LAYOUT", help="built-in name or layout CSV")
    _add_scenario(p, geometry=False, time=True)
    p.add_argument("--assembly", metavar="MANIFEST", help="assembly manifest TOML or builtin:NAME")
    p.add_argument("--turntable-deg", type=float, metavar="DEG", help="turntable angle [deg]")
    p.add_argument("-o", "--out", metavar="DIR", default=".",
                   help="output directory (default .)")  # fmt: skip
    p.set_defaults(func=_cmd_compare)

    p = sub.add_parser(
        "wiring",
        help="the string wiring of a panel that maximises its energy",
        description="Search the assignment of a panel's cells to series strings (the drawn "
        "string count and length, a bypass diode per cell) that maximises the electrical "
        "energy over the scenario's window, from its shading and PV temperature; report "
        "the gain over the drawn wiring, an upper bound and the restarts that agree, and "
        "write the wiring as a layout CSV.",
    )
    _add_scenario(p, geometry=True, time=True)
    p.add_argument("--panel", default="top", help="the panel to rewire (default top)")
    p.add_argument("-o", "--out", metavar="CELLS.csv", default="wiring.csv", help="layout CSV")
    p.add_argument("--summary", metavar="JSON", help="also write the summary as JSON")
    p.set_defaults(func=_cmd_wiring)

    p = sub.add_parser(
        "scenario",
        help="scenario reference and template",
        description="Print the scenario schema (Markdown, or JSON Schema for editors), or "
        "write a commented default scenario.",
    )
    g = p.add_mutually_exclusive_group(required=True)
    g.add_argument("--schema", action="store_true", help="print every key, unit and default")
    g.add_argument("--json-schema", action="store_true",
                   help="print the schema as JSON Schema (draft 2020-12) for editors")  # fmt: skip
    g.add_argument("--init", metavar="FILE", help="write a commented default scenario")
    p.set_defaults(func=_cmd_scenario)

    p = sub.add_parser(
        "cache",
        help="the result cache: size and entries, or empty it",
        description="Show the result cache ($LUSEE_CACHE_DIR, else $XDG_CACHE_HOME/lusee, "
        "else ~/.cache/lusee): entries and size per kind against its cap "
        "($LUSEE_CACHE_MAX_GB, default 4 GB; least recently used entries go first), or "
        "remove every entry.",
    )
    p.add_argument("action", choices=("info", "clear"), help="info or clear")
    p.set_defaults(func=_cmd_cache)
    for p in sub.choices.values():
        _add_verbosity(p)
    return parser


# --- subcommands ------------------------------------------------------------------------


def _chain(args: argparse.Namespace, **kwargs: Any):  # -> lusee.chain.ModelChain
    from lusee.chain import ModelChain

    return ModelChain(_scenario_from_args(args), **kwargs)


def _cmd_sun(args: argparse.Namespace) -> int:
    from lusee import pipeline

    chain = _chain(args)
    frame = chain.sun_events() if args.events else chain.sun_track()
    if args.out:
        from lusee_geom.fileio import write_table

        write_table(frame, args.out)
        print(f"wrote {len(frame)} rows to {args.out}")
    elif args.events:
        print(pipeline.format_events(frame))
    else:
        from lusee_geom.fileio import csv_text_times

        csv_text_times(frame).to_csv(sys.stdout, index=False)
    return 0


def _cmd_geometry(args: argparse.Namespace) -> int:
    from lusee import pipeline

    scenario = _scenario_from_args(args)
    summary = pipeline.geometry_summary(scenario)
    print(pipeline.format_geometry(summary))
    if args.json:
        from lusee_geom.fileio import write_text_atomic

        write_text_atomic(args.json, json.dumps(summary, indent=2) + "\n")
    return 0 if summary["layout"]["valid"] else 1


def _cmd_shadows(args: argparse.Namespace) -> int:
    from lusee import pipeline
    from lusee_geom.table_io import write_shading_table

    chain = _chain(args, use_cache=not args.no_cache, progress=True)
    _check_table_suffix(args.out, (".parquet", ".csv", ".nc"))
    table = chain.shading
    written = write_shading_table(table, args.out, layout=chain.layout)
    print(pipeline.format_shading(table, chain.results.shading_info))
    print(f"wrote {written}" + (" and its masks" if table.masks is not None else ""))
    return 0


def _cmd_power(args: argparse.Namespace) -> int:
    from lusee_sim.power import lunar_day_energy

    from lusee import pipeline
    from lusee.chain import ModelChain
    from lusee_geom.table_io import read_shading_table

    _check_table_suffix(args.out, (".parquet", ".csv"))
    scenario = _scenario_from_args(args)
    if args.model:
        scenario = scenario.with_overrides({"pv.model": args.model})
    if args.shading:
        given = read_shading_table(args.shading)
        _check_flags_against_table(args, scenario, given)
        chain = ModelChain.from_shading(scenario, given)
    else:
        chain = ModelChain(scenario, use_cache=not args.no_cache, progress=True)
    table = chain.shading
    if args.irradiance_W_m2 is None and args.temperature_C is None:
        result = chain.power
    else:
        result = chain.run_power(
            irradiance_W_m2=args.irradiance_W_m2, temperature_C=args.temperature_C
        )
    out = Path(args.out)
    paths = result.save(
        out.parent, out.stem, out.suffix, metadata={k: str(v) for k, v in table.metadata.items()}
    )
    energy = result.energy_Wh()
    days = lunar_day_energy(result, scenario.site())
    print(
        f"power ({result.model} model): {len(result.index)} steps x "
        f"{len(result.string_id)} strings; peak total {result.total_power_W.max():.1f} W"
    )
    print("energy over the table [Wh]: " + ", ".join(f"{k} {v:.0f}" for k, v in energy.items()))
    for day in days.itertuples():
        print(
            f"lunar day from {pipeline.iso_utc_seconds(day.sunrise_utc)}: "
            f"{day.energy_total_Wh:.0f} Wh, peak {day.peak_power_W:.1f} W"
        )
    window = result.window_losses()
    if window is not None:
        print(
            f"lost to the converter input window: {window['energy_lost_Wh']['total']:.0f} Wh "
            f"over {window['hours_h']['total']:.1f} h ("
            + ", ".join(
                f"{k} {v:.0f} Wh" for k, v in window["energy_lost_Wh"].items() if k != "total"
            )
            + ")"
        )
    if args.summary:
        from lusee_geom.fileio import jsonable, write_text_atomic

        losses = None
        if result is chain.results.power and table.index_name == "time_utc":
            losses = chain.shadow_losses()
            e = losses["electrical_loss"]
            print(
                f"electrical energy lost to shadow (against the same cells unshaded): "
                f"{e['all']:.1%} ("
                + ", ".join(f"{k} {v:.1%}" for k, v in e["panel"].items())
                + f"); sunlight blocked {losses['sunlight_blocked']['all']:.2%}"
            )
        summary = {
            "shadow_losses": losses,
            "model": result.model,
            "n_steps": len(result.index),
            "energy_Wh": energy,
            "peak_power_W": float(result.total_power_W.max()),
            "lunar_days": jsonable(days.to_dict("records")),
            "converter_window": window,
        }
        write_text_atomic(args.summary, json.dumps(summary, indent=2) + "\n")
    print(f"wrote {paths['strings']}, {paths['panels']} and {paths['cells']}")
    return 0


def _check_flags_against_table(args: argparse.Namespace, scenario, table) -> None:
    """Refuse flags that would describe another shading than the given table's: a
    window, attitude, turntable angle, site, assembly or layout it was not shaded for,
    or a shading option that cannot apply to it."""
    meta = table.metadata
    src = str(args.shading)

    def refuse(flag: str, what: str) -> None:
        raise InputError(
            f"{what}; a table given with --shading keeps the sun and geometry it was "
            "shaded with: shade again (drop --shading) or drop the flag",
            source=src,
            field=flag,
        )

    sun_flags = (
        ("--sun-csv", "sun_csv"),
        ("--method", "method"),
        ("--resolution-mm", "resolution_mm"),
        ("--sun-disk", "sun_disk"),
        ("--backend", "backend"),
        ("--site-lat-deg", "site_lat_deg"),
        ("--site-lon-deg", "site_lon_deg"),
        ("--horizon-csv", "horizon_csv"),
    )
    for flag, dest in sun_flags:
        if getattr(args, dest, None) is not None:
            refuse(flag, f"{flag} changes the sun or the shading")
    for flag, dest, key in (("--yaw-deg", "yaw_deg", "yaw_deg"),
                            ("--pitch-deg", "pitch_deg", "pitch_deg"),
                            ("--roll-deg", "roll_deg", "roll_deg"),
                            ("--turntable-deg", "turntable_deg", "turntable_deg")):  # fmt: skip
        value = getattr(args, dest, None)
        if value is not None and key in meta and abs(float(meta[key]) - value) > 1e-9:
            refuse(flag, f"{flag} {value:g} but the table is at {key} {meta[key]}")
    if table.index_name == "time_utc":
        from lusee_geom.times import iso_utc_seconds, utc_scalar

        span = f"{iso_utc_seconds(table.index[0])} to {iso_utc_seconds(table.index[-1])}"
        for flag, dest, at in (("--start", "start", 0), ("--stop", "stop", -1)):
            value = getattr(args, dest, None)
            if value is not None and utc_scalar(value, flag) != table.index[at]:
                refuse(flag, f"{flag} {value} but the table's steps run from {span}")
    if args.layout is not None and meta.get("layout_hash") not in (
        None,
        scenario.layout().content_hash(),
    ):
        refuse("--layout", "--layout names other cells than the table's")
    if args.assembly is not None and meta.get("geometry_hash") not in (
        None,
        scenario.assembly().content_hash(),
    ):
        refuse("--assembly", "--assembly names other parts than the table was shaded with")


_TRADES = ("side-fraction", "tilt", "misalignment", "layouts", "turntable")


def _float_list(text: str | None, flag: str) -> list[float] | None:
    if text is None:
        return None
    try:
        values = [float(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise InputError(f"expected comma-separated numbers, got {text!r}", source=flag) from None
    if not values:
        raise InputError("expected at least one value", source=flag)
    return values


def _cmd_trade(args: argparse.Namespace) -> int:
    from lusee import trades
    from lusee.executors import get_executor

    scenario = _scenario_from_args(args)
    values = _float_list(args.values, "--values")
    kind = "dask" if args.scheduler else args.executor
    common = {"step": args.trade_step}
    with get_executor(kind, scheduler=args.scheduler, workers=args.workers) as executor:
        if args.kind == "side-fraction":
            result = trades.side_fraction_trade(
                scenario, **({"fractions": values} if values else {}), executor=executor,
                **common,
            )  # fmt: skip
        elif args.kind == "tilt":
            result = trades.tilt_trade(
                scenario, **({"tilts_deg": values} if values else {}), executor=executor,
                **common,
            )  # fmt: skip
        elif args.kind == "turntable":
            result = trades.turntable_trade(
                scenario, **({"angles_deg": values} if values else {}), executor=executor,
                **common,
            )  # fmt: skip
        elif args.kind == "layouts":
            from lusee_geom.layout_generators import TOP_PATTERNS

            layouts: dict[str, Any] = {name: name for name in TOP_PATTERNS}
            for path in (p for item in args.layout_files for p in item.split(",") if p):
                if not Path(path).is_file():
                    raise InputError("layout file not found", source=path)
                layouts[Path(path).stem] = str(Path(path).resolve())
            result = trades.layouts_trade(scenario, layouts, executor=executor, **common)
        else:
            grid = values or [-10.0, 0.0, 10.0]
            result = trades.misalignment_trade(
                scenario, yaw_deg=grid, pitch_deg=grid, roll_deg=grid, executor=executor,
                method=args.shade_via, progress=True, **common,
            )  # fmt: skip
    paths = result.save(Path(args.out))
    summary = result.summary()
    print(f"trade {args.kind}: {summary['n_cases']} cases ({summary['n_skipped']} skipped)")
    for key, value in summary.items():
        if key not in ("trade", "n_cases", "n_skipped") and not isinstance(value, dict):
            print(f"  {key}: {value}")
    print("wrote " + ", ".join(str(p) for p in paths.values()))
    return 0


def _cmd_soc(args: argparse.Namespace) -> int:
    from lusee_geom.fileio import write_text_atomic

    _check_table_suffix(args.out, (".parquet", ".csv"))
    run = _chain(args).constant_loads(min_soc=args.min_soc, night_hours=args.night_hours)
    out = Path(args.out)
    run.save(out.parent, out.stem, out.suffix)
    s = run.summary
    print(
        f"constant loads: night {s['night_load_W']:.3f} W at the bus (battery draw "
        f"{s['battery_draw_W']:.3f} W), day {s['day_load_W']:.3f} W (10% margin included)"
    )
    print(
        f"night {s['night_length_h']:.1f} h ({s['night_length_source']}); usable energy to "
        f"SOC {s['min_soc']:.0%}: {s['usable_energy_Wh']:.0f} Wh, runtime "
        f"{s['runtime_h_to_min_soc']:.1f} h: continuous night science "
        + ("possible" if s["continuous_night_feasible"] else "NOT possible")
    )
    if s.get("recharge_h") is not None:
        print(f"daytime recharge from the dawn SOC to full: {s['recharge_h']:.1f} h")
    if args.summary:
        write_text_atomic(args.summary, json.dumps(s, indent=2) + "\n")
    print(f"wrote {args.out}" + (f" and {args.summary}" if args.summary else ""))
    return 0


def _cmd_conops(args: argparse.Namespace) -> int:
    from lusee_sim.conops import format_conops

    from lusee.chain import ModelChain
    from lusee_geom.fileio import write_text_atomic

    _check_table_suffix(args.out, (".parquet", ".csv"))
    scenario = _scenario_from_args(args)
    if args.pass_file:
        scenario = scenario.with_overrides(
            {"relay.pass_file": str(Path(args.pass_file).resolve())}
        )
    if args.cycles is not None and args.cycles < 1:
        raise InputError(f"expected at least 1 cycle, got {args.cycles}", source="--cycles")
    table = Path(args.table).resolve() if args.table else None
    if args.perturb:
        from lusee_sim.perturb import parse_perturbation

        for p in args.perturb:  # bad names fail before the run
            parse_perturbation(p)
    chain = ModelChain(scenario, progress=True)
    result = chain.conops(cycles=args.cycles, table=table)
    out = Path(args.out)
    result.save(out.parent, out.stem, out.suffix)
    robust = None
    if args.perturb:
        robust = chain.conops_robustness(args.perturb, cycles=result.summary["cycles"])
        result.summary["robustness"] = robust
    if args.summary:
        write_text_atomic(args.summary, json.dumps(result.summary, indent=2) + "\n")
    print(format_conops(result))
    if robust is not None:
        from lusee_sim.perturb import format_robustness

        print(format_robustness(robust))
    print(f"wrote {out} (+ .switches.csv, .phases.csv, .conops.csv)"
          + (f" and {args.summary}" if args.summary else ""))  # fmt: skip
    return 0


def _cmd_playback(args: argparse.Namespace) -> int:
    if args.days is not None and args.days < 1:
        raise InputError(f"expected a whole number of lunar days >= 1, got {args.days}",
                         field="--days")  # fmt: skip
    chain = _chain(args, progress=True)
    series = None
    if not args.no_conops:
        try:
            series = chain.conops(cycles=args.days or 1).series
        except InputError as exc:
            if exc.field != "shading.sun_csv":
                raise
            print(f"lusee playback: no ConOps series: {exc}", file=sys.stderr)
    result = chain.playback(
        args.out,
        days=args.days,
        series=series,
        outlines=not args.no_outlines,
        spawn=args.spawn,
    )
    print(result["text"])
    if args.screenshots:
        from lusee_viz.playback_view import screenshot_playback

        shots = screenshot_playback(
            result["path"], args.screenshots, times_utc=result["screenshot_times"]
        )
        print(
            f"wrote {shots['open']}, {shots['view_3d']} and {len(shots['views_3d'])} more 3D "
            f"views to {args.screenshots} (drawn by rerun on {shots['renderer']})"
        )
    if args.serve_web:
        from lusee_viz.playback_view import serve_web, stop_server, web_url

        server = serve_web(result["path"])
        print(f"serving the recording: open {web_url()} in a browser (Ctrl-C ends it)")
        try:
            server.wait()
        except KeyboardInterrupt:
            pass
        finally:
            stop_server(server)
    return 0


def _cmd_layout(args: argparse.Namespace) -> int:
    from lusee_geom.exports import write_cell_geometry
    from lusee_geom.fileio import checked_suffix

    checked_suffix(args.export, (".csv",), "--export")
    layout = _scenario_from_args(args).layout()
    path = layout.to_csv(args.export)
    out = Path(args.export)
    geometry = write_cell_geometry(layout, out.with_name(f"{out.stem}.geometry.csv"))
    print(f"wrote {path} ({layout.n_cells} cells in {len(layout.strings)} strings) and {geometry}")
    return 0


def _cmd_compare(args: argparse.Namespace) -> int:
    from lusee.compare import compare_layouts

    scenario = _scenario_from_args(args)
    n = len(args.layouts)
    done = iter(range(1, n + 1))

    def note(label: str) -> None:  # a progress line (silenced by -q)
        logging.getLogger("lusee.progress").info("[%d/%d] %s", next(done), n, label)

    res = compare_layouts(scenario, args.layouts, progress=note)
    files = res.write(args.out)
    print(res.window)
    print(res.text())
    print("wrote " + ", ".join(str(f) for f in files))
    return 0


def _cmd_wiring(args: argparse.Namespace) -> int:
    from lusee_geom.fileio import checked_suffix, write_text_atomic

    checked_suffix(args.out, (".csv",), "--out")
    chain = _chain(args, progress=True)
    res = chain.optimise_wiring(panel=args.panel)
    path = res.to_csv(args.out)
    print(
        f"wiring of {args.panel} ({res.shape[0]} strings x {res.shape[1]} cells, a bypass "
        f"diode per cell): {res.energy_Wh:.1f} Wh against {res.energy_drawn_Wh:.1f} Wh drawn "
        f"({res.gain_Wh:+.1f} Wh, {res.gain_percent:+.2f} %); every cell at its own maximum "
        f"power point {res.upper_bound_Wh:.1f} Wh; {res.n_starts_at_best} of "
        f"{len(res.starts)} starts reached it; {res.elapsed_s:.1f} s"
    )
    for sid, cells in res.strings.items():
        print(f"  {sid}: {', '.join(cells)}")
    if args.summary:
        write_text_atomic(args.summary, json.dumps(res.summary(), indent=2) + "\n")
    print(f"wrote {path}" + (f" and {args.summary}" if args.summary else ""))
    return 0


def _cmd_lut(args: argparse.Namespace) -> int:
    from lusee.chain import progress_bar
    from lusee_geom import lut
    from lusee_geom.shading import ShadowScene

    _check_table_suffix(args.out, (".nc",))
    scenario = _scenario_from_args(args)
    sun_disk = args.sun_disk or scenario["shading.sun_disk"]
    assembly, layout = scenario.assembly(), scenario.layout()
    try:
        el = lut.default_elevation_grid_deg(args.min_el_deg)
        step = float(args.az_step_deg)
        if math.isfinite(step) and step > 0:  # refuse a grid too large before making it
            from lusee_geom.guards import check_memory

            n_az = math.ceil(360.0 / step)
            check_memory(
                float(n_az) * len(el) * layout.n_cells * _LUT_BYTES_PER_ENTRY,
                f"a LUT of {n_az:,} azimuths x {len(el)} elevations x {layout.n_cells} cells",
                "a larger --az-step-deg (or a higher --min-el-deg)",
                source="--az-step-deg",
            )
        az = lut.default_azimuth_grid_deg(args.az_step_deg)
    except ValueError as exc:  # InputError included
        if isinstance(exc, InputError) and exc.source == "--az-step-deg":
            raise
        raise InputError(str(exc), source="--az-step-deg/--min-el-deg") from None
    turntable = scenario["assembly.turntable_deg"]
    bar = progress_bar(len(az) * len(el), "lut")
    try:
        table = lut.build_lut_for_assembly(
            assembly, layout, turntable, az, el, progress=bar.update, sun_disk=sun_disk
        )
    finally:
        bar.close()
    table.to_netcdf(args.out)
    print(
        f"lut: {len(az)} azimuths x {len(el)} elevations x {layout.n_cells} cells, "
        f"sun {sun_disk}; wrote {args.out}"
    )
    if args.error_samples > 0:
        scene = ShadowScene.from_assembly(assembly, layout, turntable)
        err = lut.interpolation_error(table, scene, n_samples=args.error_samples)
        print(
            f"interpolation error against direct computation ({err['n_samples']} random "
            f"directions): max {err['max_abs']:.3f}, RMS {err['rms_abs']:.4f} (lit fraction); "
            f"max x cos_incidence {err['max_abs_x_cos']:.3f}"
        )
        for band, e in err["bands"].items():
            print(
                f"  el {band:>8} deg: max {e['max_abs']:.3f}, RMS {e['rms_abs']:.4f}, "
                f"max x cos {e['max_abs_x_cos']:.3f}"
            )
    return 0


#: Memory per LUT entry (azimuth x elevation x cell) while building and writing [bytes].
_LUT_BYTES_PER_ENTRY = 32


def _check_table_suffix(path: str, allowed: tuple[str, ...]) -> None:
    """Refuse an unknown ``--out`` extension before any work is done."""
    from lusee_geom.fileio import checked_suffix

    checked_suffix(path, allowed, "--out")


def _cmd_run(args: argparse.Namespace) -> int:
    from lusee.study import run_study

    scenario = _scenario_from_args(args)
    if args.no_year:
        scenario = scenario.with_overrides({"report.year": False}, source="--no-year")
    result = run_study(
        scenario, Path(args.out), progress=True, started=_STARTED, use_cache=not args.no_cache
    )
    print(result["text"])
    return 0


def _cmd_scenario(args: argparse.Namespace) -> int:
    from lusee import scenario

    if args.schema:
        print(scenario.schema_markdown(), end="")
        return 0
    if args.json_schema:
        print(json.dumps(scenario.json_schema(), indent=2))
        return 0
    from lusee_geom.fileio import write_text_atomic

    target = Path(args.init)
    if target.exists():
        raise InputError("refusing to overwrite an existing file", source="--init")
    write_text_atomic(target, scenario.scenario_template())
    print(f"wrote {target}")
    return 0


def _cmd_cache(args: argparse.Namespace) -> int:
    from lusee_geom import cache

    if args.action == "clear":
        n = cache.clear_cache()
        print(f"removed {n} entries from {cache.cache_dir()}")
        return 0
    info = cache.cache_info()
    print(f"result cache {info['directory']}: {info['entries']} entries, "
          f"{info['bytes'] / 1e6:.1f} MB of {info['max_bytes'] / 1e9:g} GB")  # fmt: skip
    for kind, k in info["kinds"].items():
        print(f"  {kind}: {k['entries']} entries, {k['bytes'] / 1e6:.1f} MB")
    return 0


_NEGATIVE = re.compile(r"^-(\d|\.\d)")


def _join_negative_values(argv: list[str]) -> list[str]:
    """``--values -10,0,10`` as ``--values=-10,0,10`` (argparse would read an option), and
    likewise for any ``--flag`` followed by a token starting with a minus and a digit."""
    out: list[str] = []
    i = 0
    while i < len(argv):
        a = argv[i]
        flag = a.startswith("--") and "=" not in a and a != "--"
        if flag and i + 1 < len(argv) and _NEGATIVE.match(argv[i + 1]):
            out.append(f"{a}={argv[i + 1]}")
            i += 2
            continue
        out.append(argv[i])
        i += 1
    return out


_ERRNO_HINTS: dict[int, str] = {
    errno.EACCES: "permission denied; choose a directory you can write (--out) or fix the "
    "permissions",
    errno.EPERM: "operation not permitted; choose another path",
    errno.EROFS: "read-only file system; choose another --out",
    errno.ENOSPC: "no space left on the device; free some space or choose another --out "
    "(earlier results are intact)",
    errno.EDQUOT: "disk quota exceeded; free some space or choose another --out",
    errno.EISDIR: "is a directory; expected a file",
    errno.ENOTDIR: "a part of the path is a file, not a directory",
    errno.ENOENT: "no such file or directory",
    errno.ENAMETOOLONG: "file name too long",
    errno.ELOOP: "too many levels of symbolic links",
    errno.EMFILE: "too many open files",
}


def _os_error_line(exc: OSError) -> str:
    """One line naming the path(s) and the problem of an OS error."""
    what = _ERRNO_HINTS.get(exc.errno or -1) or (exc.strerror or str(exc) or type(exc).__name__)
    paths = [str(p) for p in (exc.filename, exc.filename2) if p is not None]
    where = " -> ".join(paths)
    return f"{where}: {what}" if where else what


def _silence_stdout() -> None:
    """Point stdout at /dev/null, so the interpreter's final flush of a closed pipe is quiet."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)
    except (OSError, ValueError):
        pass


def _one_line(text: str) -> str:
    return " ".join(str(text).split())


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``lusee``; returns the exit status.

    Bad input (:class:`InputError`) and every OS error (permissions, a full
    disk, paths, a closed pipe, an unreachable scheduler) end as one line on
    stderr naming the path or flag and the problem, with exit status 2. A
    usage error (an unknown option, a value not among the choices) prints the
    subcommand's usage and one error line, exit status 2. ``-q`` and ``-v``
    (before or after the subcommand) set the log level
    (:func:`lusee.console.configure_logging`); ``lusee`` alone prints the help.
    """
    from lusee.console import configure_logging, reset_logging

    parser = build_parser()
    tokens = _join_negative_values(list(sys.argv[1:] if argv is None else argv))
    args, extra = parser.parse_known_args(tokens)
    if not getattr(args, "func", None):
        if extra:
            parser.error(f"unrecognized arguments: {' '.join(extra)}")
        parser.print_help()  # `lusee` alone: what it can do
        return 0
    if extra:  # the subcommand's usage, not the top level's
        _subparser(parser, args.command).error(f"unrecognized arguments: {' '.join(extra)}")
    verbosity = -1 if getattr(args, "quiet", False) else int(getattr(args, "verbose", 0) or 0)
    configure_logging(verbosity, prefix=f"lusee {args.command}")
    try:
        with _tqdm_safe_logging():
            return _dispatch(args)
    finally:
        reset_logging()


def _subparser(parser: argparse.ArgumentParser, command: str) -> argparse.ArgumentParser:
    """The parser of subcommand ``command``."""
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            return action.choices[command]
    raise KeyError(command)  # pragma: no cover


def _tqdm_safe_logging():
    """On a terminal, log lines that do not tear the progress bars."""
    import contextlib

    try:
        interactive = sys.stderr.isatty()
    except (AttributeError, ValueError):
        interactive = False
    if not interactive:
        return contextlib.nullcontext()
    from tqdm.contrib.logging import logging_redirect_tqdm

    from lusee.console import LOGGERS

    return logging_redirect_tqdm([logging.getLogger(n) for n in LOGGERS])


def _dispatch(args: argparse.Namespace) -> int:
    """Run the subcommand; bad input and OS errors as one line on stderr, exit 2."""
    from lusee.executors import TaskError

    prefix = f"lusee {args.command}: error:"
    try:
        return int(args.func(args) or 0)
    except InputError as exc:
        print(f"{prefix} {_one_line(exc)}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"lusee {args.command}: interrupted; earlier results are intact", file=sys.stderr)
        return 130
    except BrokenPipeError:
        _silence_stdout()
        print(f"{prefix} stdout: broken pipe (the reader closed it early)", file=sys.stderr)
        return 2
    except MemoryError:
        print(
            f"{prefix} out of memory; use a smaller problem (a longer --step, a shorter window "
            "or a coarser grid)",
            file=sys.stderr,
        )
        return 2
    except OSError as exc:
        print(f"{prefix} {_one_line(_os_error_line(exc))}", file=sys.stderr)
        return 2
    except TaskError as exc:
        cause = exc.__cause__
        if isinstance(cause, InputError):
            print(f"{prefix} case {exc.label}: {_one_line(cause)}", file=sys.stderr)
            return 2
        if isinstance(cause, OSError):
            line = _one_line(_os_error_line(cause))
            print(f"{prefix} case {exc.label}: {line}", file=sys.stderr)
            return 2
        raise


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
