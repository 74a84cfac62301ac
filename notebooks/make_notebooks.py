"""Write the example notebooks of this directory, without outputs.

The notebooks are generated, not edited by hand, so that they stay small,
clean and diff-friendly: change the cells here and rerun

    python notebooks/make_notebooks.py            # rewrites notebooks/*.ipynb
    python notebooks/make_notebooks.py OUT_DIR    # writes them somewhere else

``tests/test_notebooks.py`` checks that the committed notebooks are exactly
what this script writes, and executes them (with ``LUSEE_NOTEBOOK_FAST=1``, a
coarse time step).
"""

from __future__ import annotations

import sys
import textwrap
from pathlib import Path

import nbformat
from nbformat.v4 import new_code_cell, new_markdown_cell, new_notebook

HERE = Path(__file__).resolve().parent

#: The settings cell's switch: the tests set this variable to run at a coarse step.
FAST_ENV = "LUSEE_NOTEBOOK_FAST"

_FAST_LINE = f'FAST = os.environ.get("{FAST_ENV}", "") not in ("", "0")  # set by the tests'


def _md(text: str) -> str:
    return textwrap.dedent(text).strip("\n")


def _code(text: str) -> str:
    return textwrap.dedent(text).strip("\n")


# ---------------------------------------------------------------------------
# 01: shadows and layouts
# ---------------------------------------------------------------------------

NB01 = [
    (
        "md",
        """
        # Shadows on the PV layouts of LuSEE-Night

        This notebook walks through the geometry side of the toolkit on the built-in
        default scenario (the first lunar day of 2026 at the landing site, the night
        after it and the next sunrise):

        1. the scenario and its **geometry summary**: the instrument's parts, the PV
           cells per panel and string, and the layout checks;
        2. the sun's track and events over the window;
        3. the two candidate **top layouts**, `border` (the paper's 4 strings x 13
           cells around the top border) and `stripes` (two North/South stripes), each
           with the team's East and West side panels;
        4. their **shading tables**: the exact shadow of the monopoles, deployers,
           turntable, S-band antenna and preamps on every cell at every step;
        5. the **energy-weighted shadow loss** of each panel;
        6. a **per-cell shading map** of each layout.

        It calls the same functions as the `lusee run` command line
        (`lusee.pipeline`). Shading tables are cached in `$LUSEE_CACHE_DIR`
        (default `~/.cache/lusee`), so a rerun is instant. Figures are written to a
        temporary directory and shown inline. Power and operations are in
        `02_power_soc_conops.ipynb`.
        """,
    ),
    (
        "md",
        """
        ## Settings

        `STEP` is the time step of the sun track and the shadows: `15min` is the
        toolkit's default (the whole default window is shaded in about a second).
        The tests set `LUSEE_NOTEBOOK_FAST=1` to run this notebook at a coarse step.
        """,
    ),
    (
        "code",
        f"""
        import os
        import tempfile
        from pathlib import Path

        {_FAST_LINE}
        STEP = "1h" if FAST else "15min"  # time step of the sun track and the shading tables
        LAYOUTS = ("border", "stripes")  # top layouts to compare, each with the side panels
        FIG_DIR = Path(tempfile.mkdtemp(prefix="lusee-notebook-"))  # figures, outside the repo
        print(f"time step {{STEP}}; figures in {{FIG_DIR}}")
        """,
    ),
    (
        "code",
        """
        import pandas as pd
        from IPython.display import Image, display

        from lusee import pipeline
        from lusee.chain import ModelChain
        from lusee.scenario import load_scenario
        from lusee_sim.shadow_loss import shading_hours_per_cell, sunlight_lost_fraction
        from lusee_viz import figures

        scenario = load_scenario(None).with_overrides({"time.step": STEP}, source="settings")
        print(f"scenario {scenario.name!r}: {scenario.source_label}")
        print(f"window {scenario['time.start']} .. {scenario['time.stop']} UTC, step {STEP}")
        print(f"site {scenario['site.lat_deg']} deg N, {scenario['site.lon_deg']} deg E")
        """,
    ),
    (
        "md",
        """
        ## Geometry summary

        The assembly (`assembly.manifest`, here `builtin:lusee_night`) posed at the
        scenario's turntable angle, and the PV layout of the scenario's generator
        (`layout.generator = "default"`: the `border` top layout plus East and West
        side panels). The validation line says whether every cell is a proper
        rectangle, ids are unique, no cells overlap and no cell is buried in a part.
        """,
    ),
    (
        "code",
        """
        geometry = pipeline.geometry_summary(scenario)
        print(pipeline.format_geometry(geometry))
        """,
    ),
    (
        "md",
        """
        ## The sun over the window

        Sun track from the DE421 ephemeris at the site, and the sunrise, sunset,
        first/last light and noon events (located to better than a second).
        """,
    ),
    (
        "code",
        """
        chain = ModelChain(scenario)
        track = chain.sun_track()
        events = chain.sun_events()
        print(pipeline.format_events(events))
        display(Image(filename=str(figures.sun_track_figure(track, events, FIG_DIR / "sun.png"))))
        """,
    ),
    (
        "md",
        """
        ## Two top layouts

        The `default` generator takes the keyword parameters in `layout.params`
        (see `docs/scenario.md` and `lusee_geom.layout_generators.default_layout`): `top`
        (`"border"`, `"stripes"` or `"none"`), `side_fraction` (share of the total
        area on the East/West faces), `total_area_m2` and `side_panel_tilt_deg`. Here only
        the top layout changes; both keep the team's areas (0.313 m2 on top, 0.1565 m2
        on each side). To shade your own cells, set `layout.file` to a layout CSV
        instead.
        """,
    ),
    (
        "code",
        """
        chains = {
            name: chain.with_overrides({"layout.params": {"top": name}}, source="notebook")
            for name in LAYOUTS
        }
        layouts = {name: c.layout for name, c in chains.items()}
        pd.DataFrame.from_dict(
            {
                name: {
                    "cells": lay.n_cells,
                    "strings": len(lay.strings),
                    **{f"area_{p}_m2": round(a, 4) for p, a in lay.area_by_panel().items()},
                }
                for name, lay in layouts.items()
            },
            orient="index",
        )
        """,
    ),
    (
        "md",
        """
        ## Shading tables

        `ModelChain.shading` shades the scenario's layout under its sun (method
        `shading.method`, `exact` by default): a `ShadingTable`, per step
        and cell the lit fraction, the cosine of incidence and the fraction of the
        solar disk above the horizon. `table.to_frame()` gives the long form, and
        `lusee_geom.table_io.write_shading_table` writes it to Parquet, CSV or NetCDF.
        """,
    ),
    (
        "code",
        """
        tables = {}
        for name, c in chains.items():
            tables[name] = c.shading
            print(f"--- {name}")
            print(pipeline.format_shading(c.shading, c.results.shading_info))
        """,
    ),
    (
        "md",
        """
        ## Shadow loss per panel

        The fraction of each panel's direct-sun energy that is lost to shadow over the
        window (`lusee_sim.shadow_loss.sunlight_lost_fraction`): `sum((1 - lit) cos_i A d / r^2)
        / sum(cos_i A d / r^2)` with `A` the cell areas, `d` the disk fraction above the
        horizon and `r` the sun distance. This is sunlight, before the
        electrical mismatch a shadow causes in a string (see the power notebook).
        """,
    ),
    (
        "code",
        """
        loss = {}
        for name in LAYOUTS:
            loss[name] = sunlight_lost_fraction(tables[name], layouts[name])
            print(f"{name:<8} " + ", ".join(f"{p} {f:.2%}" for p, f in loss[name].items()))
        (100 * pd.DataFrame(loss)).round(2).rename_axis("shadow loss [%]")
        """,
    ),
    (
        "md",
        """
        ## Per-cell shading map

        Each panel drawn in its own plane, seen from its sun side (the top face from
        above with North up). Top row: hours each cell is (partly) shaded while it
        faces the sun; bottom row: sunlight lost to shadow [Wh].
        """,
    ),
    (
        "code",
        """
        for name in LAYOUTS:
            path = figures.layout_shading_map(
                tables[name], layouts[name], FIG_DIR / f"shading_map_{name}.png"
            )
            print(name)
            display(Image(filename=str(path)))
        """,
    ),
    (
        "md",
        "The cells of the `border` layout that spend the most time in shadow:",
    ),
    (
        "code",
        """
        hours = shading_hours_per_cell(tables["border"], layouts["border"])
        hours.sort_values("shaded_h", ascending=False).head(8)
        """,
    ),
    (
        "md",
        """
        ## Next

        Try another case by overriding scenario keys, e.g.
        `scenario.with_overrides({"assembly.turntable_deg": 45.0})`, a lander
        attitude (`attitude.yaw_deg`, `attitude.pitch_deg`, `attitude.roll_deg`),
        `{"shading.method": "rays", "shading.resolution_mm": 2.0}` for ray-traced
        per-cell masks, or your own cells with `{"layout.file": "cells.csv"}`. The
        same cases run from the command line with `lusee shadows` and
        `lusee trade layouts`.
        """,
    ),
]


# ---------------------------------------------------------------------------
# 02: power, state of charge and ConOps
# ---------------------------------------------------------------------------

NB02 = [
    (
        "md",
        """
        # PV power, battery and ConOps for LuSEE-Night

        From the shading table to operations, on the built-in default scenario:

        1. **PV power** of every string and panel (`lusee_sim.power.run_power`: single-diode
           cells in series strings with bypass diodes, each string at its maximum power
           point, derated for dust and radiation, through the converter), and the
           **energy per lunar day**;
        2. the paper's **constant-load analysis** (`lusee_sim.constant_loads`): battery draw
           at night, runtime to the 30 % floor, whether continuous night science fits,
           daytime recharge, and the runtime-against-minimum-SOC figure;
        3. a **ConOps run** (`lusee_sim.conops.run_conops`): modes, the planner's ConOps
           table, relay passes, battery, SSD and enclosure temperature, with the
           four-panel figure, the per-phase table and the switch log;
        4. how to **edit a component's power** in the scenario and see the planner's
           night duty cycle change.

        These are the functions behind `lusee power`, `lusee soc --constant-loads` and
        `lusee conops`. Shadows are cached in `$LUSEE_CACHE_DIR`; figures go to a
        temporary directory and are shown inline.
        """,
    ),
    (
        "md",
        """
        ## Settings

        `STEP` is the time step of the whole run (`15min` is the toolkit's default),
        `CYCLES` the number of lunar cycles (sunrise to sunrise) of the ConOps run, and
        `SPECTROMETER_W` the edited spectrometer power of the last section (the
        default is 9.25 W). The tests set `LUSEE_NOTEBOOK_FAST=1` to run this notebook
        at a coarse step.
        """,
    ),
    (
        "code",
        f"""
        import os
        import tempfile
        from pathlib import Path

        {_FAST_LINE}
        STEP = "1h" if FAST else "15min"  # time step of the shadows, power and ConOps
        CYCLES = 1  # lunar cycles (sunrise to sunrise) of the ConOps run
        SPECTROMETER_W = 12.0  # edited spectrometer power [W] (default 9.25 W)
        FIG_DIR = Path(tempfile.mkdtemp(prefix="lusee-notebook-"))  # figures, outside the repo
        print(f"time step {{STEP}}, {{CYCLES}} ConOps cycle(s); figures in {{FIG_DIR}}")
        """,
    ),
    (
        "code",
        """
        import pandas as pd
        from IPython.display import Image, display

        from lusee import pipeline
        from lusee.chain import ModelChain
        from lusee.params import mode_set
        from lusee.scenario import load_scenario
        from lusee_sim.conops import format_conops
        from lusee_viz import figures

        scenario = load_scenario(None).with_overrides({"time.step": STEP}, source="settings")
        chain = ModelChain(scenario)  # sun -> shading -> irradiance -> temperature -> power
        table = chain.shading
        print(pipeline.format_shading(table, chain.results.shading_info))
        """,
    ),
    (
        "md",
        """
        ## PV power

        `chain.pv_config` holds the `pv.*` keys (model, derates, cell datasheet,
        bypass diodes, MPP tracking); `chain.power` runs the PV model on the chain's
        shading table and PV temperature. The result holds the operating point of every
        string; `power.panels_frame()` is the per-panel and total power against time.
        """,
    ),
    (
        "code",
        """
        config = chain.pv_config
        power = chain.power
        print(
            f"model {config.model}, bypass diodes {config.string['bypass_diodes']}, "
            f"MPP per {config.mpp}; peak {power.total_power_W.max():.1f} W"
        )
        print(
            "energy over the window: "
            + ", ".join(f"{k} {v / 1e3:.2f} kWh" for k, v in power.energy_Wh().items())
        )
        events = chain.sun_events()
        path = figures.panel_power_figure(power, FIG_DIR / "panel_power.png", events=events)
        display(Image(filename=str(path)))
        """,
    ),
    (
        "md",
        """
        ## Energy per lunar day

        From a little before sunrise to a little after sunset, for every lunar day
        whose sunrise and sunset both fall in the window. The paper-level `simple`
        model (area x efficiency(T) x irradiance, no string mismatch) is shown for
        comparison: the difference is what shadows cost electrically on top of the
        lost sunlight.
        """,
    ),
    (
        "code",
        """
        days = chain.lunar_day_energy()
        simple_days = chain.with_pv({"pv.model": "simple"}).lunar_day_energy()
        for row, simple_row in zip(days.itertuples(), simple_days.itertuples(), strict=True):
            print(
                f"lunar day from {row.sunrise_utc:%Y-%m-%d %H:%M} UTC, {row.daylight_h:.1f} h: "
                f"{row.energy_total_Wh / 1e3:.2f} kWh (simple model "
                f"{simple_row.energy_total_Wh / 1e3:.2f} kWh), peak {row.peak_power_W:.1f} W"
            )
        days
        """,
    ),
    (
        "md",
        """
        ## Constant loads: the paper's power balance

        Night and day loads are constant (`lusee_sim.loads.constant_loads`, 10 % margin
        included, from `loads.component_power_W`), the night length comes from the
        ephemeris (pass `night_hours=328` for the paper's figure) and the SOC is
        integrated over the window with the PV power above. `min_soc` is the floor the
        runtime is counted to (0.3 is the ConOps floor, 0.08 the 24 V bus limit).
        """,
    ),
    (
        "code",
        """
        constant = chain.constant_loads(min_soc=0.30)
        s = constant.summary
        print(
            f"night {s['night_length_h']:.1f} h; night load {s['night_load_W']:.2f} W and day "
            f"load {s['day_load_W']:.2f} W at the bus; battery draw {s['battery_draw_W']:.2f} W"
        )
        print(
            f"usable to {s['min_soc']:.0%} SOC: {s['usable_energy_Wh']:.0f} Wh, runtime "
            f"{s['runtime_h_to_min_soc']:.1f} h; continuous night science possible: "
            f"{s['continuous_night_feasible']}"
        )
        if s["recharge_h"] is not None:
            print(f"daytime recharge from {s['min_soc']:.0%} to full: {s['recharge_h']:.1f} h")
        for name, draw in (
            ("runtime", figures.runtime_figure),
            ("soc", figures.constant_load_soc_figure),
        ):
            display(Image(filename=str(draw(constant, FIG_DIR / f"constant_loads_{name}.png"))))
        """,
    ),
    (
        "md",
        "The runtime curve (runtime from a full battery to each minimum SOC):",
    ),
    (
        "code",
        """
        constant.runtime_curve
        """,
    ),
    (
        "md",
        """
        ## ConOps

        `chain.conops` simulates operations from the first sunrise at or after
        `time.start`. Without a ConOps table the planner writes one (daytime
        Maintenance with Science windows; at night Science for a duty cycle of every
        24 h period, then Powersave; a conservative first night with check-in
        contacts) and reruns it, correcting the night duty until the SOC at dawn lands
        on the floor plus the dawn margin (`conops.soc_floor`, `conops.dawn_margin`).

        The plan's `night_duty` is for the standard nights after the first; the first
        night runs at the conservative `first_night_duty`. With `CYCLES = 1` only that
        first night is simulated, so its dawn SOC sits above the target: set `CYCLES`
        to 2 or more to see a standard night land on it.
        """,
    ),
    (
        "code",
        """
        result = chain.conops(cycles=CYCLES)
        print(format_conops(result))
        path = figures.conops_figure(
            result.series,
            FIG_DIR / "conops.png",
            soc_floor=scenario["conops.soc_floor"],
            ssd_capacity_GB=scenario["data.capacity_GB"],
        )
        display(Image(filename=str(path)))
        """,
    ),
    (
        "md",
        "One row per lunar day and night (the `OUT.phases.csv` of `lusee conops`):",
    ),
    (
        "code",
        """
        result.phases
        """,
    ),
    (
        "md",
        """
        Every mode switch with its reason (the ConOps table, a relay pass, a safe mode
        on low SOC, temperature or a full SSD):
        """,
    ),
    (
        "code",
        """
        print(result.switches["reason"].value_counts().to_string())
        result.switches.head(20)
        """,
    ),
    (
        "md",
        """
        The planner's ConOps table (hours from sunrise or sunset). Write it with
        `result.table.write("conops.csv")`, edit it, and run it with
        `chain.conops(table="conops.csv")`.
        """,
    ),
    (
        "code",
        """
        result.table.to_frame()
        """,
    ),
    (
        "md",
        """
        ## Editing a component's power

        `loads.component_power_W` is merged over the defaults: name only the
        components you change. Each mode (`modes.Science`, `modes.Powersave`, ...)
        draws a fraction of every component's power; a hungrier spectrometer makes
        Science more expensive, so the planner shortens the night's Science share to
        keep the dawn SOC above the floor.
        """,
    ),
    (
        "code",
        """
        edited = chain.with_overrides(
            {"loads.component_power_W": {"spectrometer": SPECTROMETER_W}}, source="notebook"
        )
        edited_result = edited.conops(cycles=CYCLES)
        runs = {
            "default": (scenario, result),
            f"spectrometer {SPECTROMETER_W:g} W": (edited.scenario, edited_result),
        }
        rows = {}
        for name, (sc, res) in runs.items():
            modes = mode_set(sc)
            plan = res.summary["plan"]
            rows[name] = {
                "Science bus load [W]": modes.bus_load_W("Science"),
                "Powersave bus load [W]": modes.bus_load_W("Powersave"),
                "night duty": plan["night_duty"],
                "first-night duty": plan["first_night_duty"],
                "science h per night": res.summary["science_h_per_night"][0],
                "dawn SOC": res.summary["dawn_soc"][0],
            }
            print(f"{name}: planner's night duty {plan['night_duty']:.1%}")
        pd.DataFrame(rows).round(3)
        """,
    ),
]


NOTEBOOKS = {
    "01_shadows_and_layouts.ipynb": NB01,
    "02_power_soc_conops.ipynb": NB02,
}


def build(cells: list[tuple[str, str]], stem: str) -> nbformat.NotebookNode:
    """A notebook without outputs, with stable cell ids (``<stem>-NN``)."""
    nb = new_notebook(
        metadata={
            "kernelspec": {
                "display_name": "Python 3 (ipykernel)",
                "language": "python",
                "name": "python3",
            },
            "language_info": {"name": "python"},
        }
    )
    for i, (kind, text) in enumerate(cells):
        cell_id = f"{stem}-{i:02d}"
        if kind == "md":
            nb.cells.append(new_markdown_cell(_md(text), id=cell_id))
        else:
            nb.cells.append(new_code_cell(_code(text), id=cell_id))
    nbformat.validate(nb)
    return nb


def render() -> dict[str, str]:
    """File name to the notebook's exact text (JSON, ending with a newline)."""
    out = {}
    for name, cells in NOTEBOOKS.items():
        stem = name.split("_", 1)[0]
        text = nbformat.writes(build(cells, f"nb{stem}"))
        out[name] = text if text.endswith("\n") else text + "\n"
    return out


def write(out_dir: str | Path = HERE) -> list[Path]:
    """Write every notebook into ``out_dir``; the paths written."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    for name, text in render().items():
        path = out_dir / name
        path.write_text(text, encoding="utf-8", newline="\n")
        paths.append(path)
    return paths


if __name__ == "__main__":
    if len(sys.argv) > 2:
        sys.exit(f"usage: {sys.argv[0]} [OUT_DIR]")
    for p in write(sys.argv[1] if len(sys.argv) == 2 else HERE):
        print(p)
