"""Scenario files: the TOML schema, its defaults, and loading with validation.

A scenario names everything a run depends on: the site, the time window, the
assembly manifest, the lander attitude and turntable angle, and the PV layout
(a CSV file or a built-in generator with parameters). The schema below is the
single source of truth: the loader validates against it, ``lusee scenario
--schema`` prints it, and ``lusee scenario --init FILE`` writes a commented
default scenario from it.

Precedence: command-line flags override the scenario file, which overrides
the defaults. Relative paths in a scenario file are relative to that file.
"""

from __future__ import annotations

import dataclasses
import inspect
import itertools
import math
import tomllib
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType
from typing import Any

import numpy as np
from lusee_sim import instrument
from lusee_sim.battery import BatteryParameters
from lusee_sim.battery_thermal import BatteryThermalParameters
from lusee_sim.cell import CellParameters
from lusee_sim.conops import ConOpsLimits, operate_conops
from lusee_sim.iam import IAM_MODELS
from lusee_sim.loads import LOAD_MARGIN
from lusee_sim.panel_thermal import BACK_SIDES
from lusee_sim.planner import PlannerSettings
from lusee_sim.power import EFFICIENCY_MODELS, TEMPERATURE_MODELS, PVConfig
from lusee_sim.relay import relay_passes
from lusee_sim.string import StringOptions
from lusee_sim.thermal import DataRates, EnclosureThermal

from lusee_geom import constants
from lusee_geom.errors import InputError
from lusee_geom.layout_generators import GENERATORS, NO_TOP, TOP_PATTERNS
from lusee_geom.shading import METHODS, compute_shading

__all__ = [
    "JSON_SCHEMA_DIALECT",
    "SCHEMA",
    "Key",
    "Scenario",
    "default_origins",
    "default_scenario",
    "json_schema",
    "load_scenario",
    "scenario_template",
    "schema_default",
    "schema_markdown",
]


#: Where each model default the schema reads comes from, in the order read:
#: ``(value, "module.Model.name")`` (:func:`default_origins`).
_DEFAULT_READS: list[tuple[Any, str]] = []


def _default(model: Any, name: str) -> Any:
    """The default of field or parameter ``name`` of a model (a dataclass or a function):
    each default lives with its model, and the schema reads it from there."""
    value = _default_value(model, name)
    _DEFAULT_READS.append((value, f"{model.__module__}.{model.__qualname__}.{name}"))
    return value


def _default_value(model: Any, name: str) -> Any:
    if dataclasses.is_dataclass(model):
        f = {f.name: f for f in dataclasses.fields(model)}[name]
        if f.default is not dataclasses.MISSING:
            return f.default
        return f.default_factory()  # type: ignore[misc]
    return inspect.signature(model).parameters[name].default


def _finite(x: Any) -> str | None:
    return None if math.isfinite(x) else "a finite number"


def _range(lo: float, hi: float) -> Callable[[Any], str | None]:
    def check(x: Any) -> str | None:
        return None if (math.isfinite(x) and lo <= x <= hi) else f"a number in [{lo}, {hi}]"

    check.bounds = (lo, hi)  # type: ignore[attr-defined]  # read by json_schema()
    return check


def _positive_or_inf(x: Any) -> str | None:
    return None if (x > 0 and not math.isnan(x)) else "a number > 0 (inf for no limit)"


def _fraction_or_table(x: Any) -> str | None:
    values = x.values() if isinstance(x, dict) else [x]
    ok = all(
        isinstance(v, int | float) and not isinstance(v, bool) and 0.0 <= v <= 1.0 for v in values
    )
    return None if ok else "a fraction in [0, 1], or a table of panel = fraction"


def _number(v: Any) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)


def _back_table(x: Any) -> str | None:
    ok = all(isinstance(k, str) and v in BACK_SIDES for k, v in x.items())
    return None if ok else f"a table of panel = one of {', '.join(BACK_SIDES)}"


def _power_table(x: Any) -> str | None:
    ok = all(isinstance(k, str) and _number(v) and v >= 0.0 for k, v in x.items())
    return None if ok else "a table of component = power in W (>= 0)"


def _fraction_table(x: Any) -> str | None:
    ok = all(isinstance(k, str) and _number(v) and 0.0 <= v <= 1.0 for k, v in x.items())
    return None if ok else "a table of component = fraction in [0, 1]"


def _number_list(x: Any) -> str | None:
    return None if x and all(_number(v) for v in x) else "a non-empty list of numbers"


def _attitude_list(x: Any) -> str | None:
    ok = len(x) == 3 and all(_number(v) for v in x)
    return None if ok else "a list of three angles [yaw, pitch, roll] in deg"


def _tops_list(x: Any) -> str | None:
    names = (*TOP_PATTERNS, NO_TOP)
    ok = all(v in names for v in x)
    return None if ok else f"a list of top patterns: {', '.join(names)}"


def _csv_list(x: Any) -> str | None:
    ok = all(isinstance(v, str) and v.lower().endswith(".csv") for v in x)
    return None if ok else "a list of layout CSV paths (ending in .csv)"


def _hours_list(x: Any) -> str | None:
    return None if all(_number(v) and v >= 0.0 for v in x) else "a list of hours >= 0"


def _iso_time(x: Any) -> str | None:
    try:
        t = np.datetime64(str(x), "ns")
    except ValueError:
        return "an ISO 8601 UTC time such as 2026-01-01T00:00"
    return None if not np.isnat(t) else "an ISO 8601 UTC time"


def _step(x: Any) -> str | None:
    from lusee_geom.sun import parse_step

    try:
        parse_step(str(x))
    except InputError:
        return "a positive step such as 15min, 1h, 30s or 1d"
    return None


@dataclass(frozen=True)
class Key:
    """One scenario key: where it lives, its type, unit, default and meaning."""

    path: str
    type: type | tuple[type, ...]
    default: Any
    unit: str
    doc: str
    check: Callable[[Any], str | None] | None = None
    choices: tuple[str, ...] | None = None
    #: A table merged over the default (entries the user does not name keep it).
    merge: bool = False

    @property
    def section(self) -> str:
        return self.path.rsplit(".", 1)[0]

    @property
    def name(self) -> str:
        return self.path.rsplit(".", 1)[1]


#: The scenario schema: every key, its unit, default and meaning.
SCHEMA: tuple[Key, ...] = (
    Key("scenario.name", str, "default", "", "Short name of the scenario, used in reports."),
    Key("scenario.description", str, "", "", "Free text."),
    Key(
        "site.lat_deg",
        (int, float),
        constants.SITE_LAT_DEG,
        "deg",
        "Selenographic latitude of the landing site (mean Earth/polar axis frame).",
        _range(-90.0, 90.0),
    ),
    Key(
        "site.lon_deg",
        (int, float),
        constants.SITE_LON_DEG,
        "deg",
        "East longitude of the landing site.",
        _range(-360.0, 360.0),
    ),
    Key(
        "site.height_m",
        (int, float),
        constants.SITE_HEIGHT_M,
        "m",
        "Height above the mean lunar sphere.",
        _finite,
    ),
    Key(
        "site.horizon_csv",
        str,
        "",
        "",
        "Optional terrain horizon profile, CSV with columns azimuth_deg,elevation_deg; "
        "empty for a flat horizon.",
    ),
    Key(
        "time.start",
        str,
        "2026-01-10T18:00",
        "UTC",
        "Start of the time window (ISO 8601, UTC); the default starts before the "
        "first sunrise of 2026 at the site.",
        _iso_time,
    ),
    Key(
        "time.stop",
        str,
        "2026-02-09T18:00",
        "UTC",
        "End of the time window (ISO 8601, UTC); the default covers the first "
        "lunar day of 2026, the night after it and the next sunrise.",
        _iso_time,
    ),
    Key("time.step", str, "15min", "", "Time step, e.g. 15min, 1h, 30s.", _step),
    Key(
        "assembly.manifest",
        str,
        "builtin:lusee_night",
        "",
        "Assembly manifest: builtin:lusee_night, builtin:crossed_plates, or a path to "
        "a manifest TOML.",
    ),
    Key(
        "assembly.turntable_deg",
        (int, float),
        0.0,
        "deg",
        "Turntable angle, right-hand about body +z.",
        _finite,
    ),
    Key(
        "attitude.yaw_deg",
        (int, float),
        0.0,
        "deg",
        "Lander yaw (right-hand about Up), intrinsic z-y'-x''.",
        _range(-180.0, 180.0),
    ),
    Key(
        "attitude.pitch_deg",
        (int, float),
        0.0,
        "deg",
        "Lander pitch (right-hand about the once-yawed y axis).",
        _range(-90.0, 90.0),
    ),
    Key(
        "attitude.roll_deg",
        (int, float),
        0.0,
        "deg",
        "Lander roll (right-hand about the twice-rotated x axis).",
        _range(-180.0, 180.0),
    ),
    Key(
        "shading.method",
        str,
        _default(compute_shading, "method"),
        "",
        "Shadow method: auto (exact for few or convex parts, sampled for CAD-scale meshes; "
        "the table's metadata says which ran), exact (polygon projection), sampled (adaptive "
        "ray sampling with an error bound) or rays (ray-traced sample grid and masks).",
        None,
        METHODS,
    ),
    Key(
        "shading.through_holes",
        bool,
        _default(compute_shading, "through_holes"),
        "",
        "sampled method: add the light through the holes of open (non-watertight) parts "
        "as exact polygons; false leaves holes narrower than the 2 mm grid to the rays, "
        "which miss most of them (about 4x faster on a million-triangle open assembly).",
    ),
    Key(
        "shading.resolution_mm",
        (int, float),
        _default(compute_shading, "resolution_mm"),
        "mm",
        "Sample spacing on each cell for the rays method.",
        _range(1e-3, 1e3),
    ),
    Key(
        "shading.sun_disk",
        str,
        _default(compute_shading, "sun_disk"),
        "",
        "Sun model: point (disk centre) or disk (average over the solar disk: penumbra).",
        None,
        ("point", "disk"),
    ),
    Key(
        "shading.backend",
        str,
        _default(compute_shading, "backend"),
        "",
        "Ray backend for the rays method.",
        None,
        ("auto", "embreex", "open3d", "triangle"),
    ),
    Key(
        "shading.sun_csv",
        str,
        "",
        "",
        "Optional CSV of body-frame sun directions (columns az_deg,el_deg, one row per "
        "step) used instead of the ephemeris; empty to use the ephemeris.",
    ),
    Key(
        "pv.model",
        str,
        _default(PVConfig, "model"),
        "",
        "PV model: electrical (single-diode cells in series strings with bypass diodes, "
        "maximum power point) or simple (area x efficiency x irradiance, no mismatch).",
        None,
        ("electrical", "simple"),
    ),
    Key(
        "pv.life",
        str,
        _default(PVConfig, "life"),
        "",
        "Efficiency curve: bol (with the paper's 5% dust and 5% radiation derates: the "
        "paper's mission case) or eol (the vendor's end-of-life curve, which already holds "
        "the radiation loss; only the dust derate is applied on top).",
        None,
        ("bol", "eol"),
    ),
    Key(
        "pv.dust_derate",
        (int, float, dict),
        _default(PVConfig, "dust_derate"),
        "",
        "Dust obscuration derate (fraction): one number, or a table per panel, e.g. "
        "{top = 0.05, east = 0.02, west = 0.02}.",
        _fraction_or_table,
    ),
    Key(
        "pv.radiation_derate",
        (int, float, dict),
        _default(PVConfig, "radiation_derate"),
        "",
        "Radiation degradation derate (fraction): one number or a table per panel.",
        _fraction_or_table,
    ),
    Key(
        "pv.mpp",
        str,
        _default(PVConfig, "mpp"),
        "",
        "Where the maximum power point is tracked: per string or per panel.",
        None,
        ("string", "panel"),
    ),
    Key(
        "pv.tracker",
        str,
        _default(PVConfig, "tracker"),
        "",
        "MPP search: global (never trapped) or perturb-observe (can be trapped on the "
        "second peak a bypassed cell makes).",
        None,
        ("global", "perturb-observe"),
    ),
    Key(
        "pv.converter_efficiency",
        (int, float),
        _default(PVConfig, "converter_efficiency"),
        "",
        "Efficiency of the peak power tracker's converter.",
        _range(0.0, 1.0),
    ),
    Key(
        "pv.temperature_csv",
        str,
        _default(PVConfig, "temperature_csv"),
        "",
        "Optional PV temperature table: columns time_utc,temperature_C or "
        "local_hour,temperature_C; empty for the lunar surface temperature model.",
    ),
    Key(
        "pv.efficiency_csv",
        str,
        _default(PVConfig, "efficiency_csv"),
        "",
        "Optional efficiency table: a grid (header temperature_C then irradiances in W/m2, "
        "one row per temperature, optional '# eol_fraction: X' line) or the columns "
        "temperature_C,efficiency_bol,efficiency_eol; empty for the built-in 3G30C-class "
        "table (saturating cold gain: 1.25x at -150 C).",
    ),
    Key(
        "pv.efficiency_model",
        str,
        _default(PVConfig, "efficiency_model"),
        "",
        "Efficiency against temperature and irradiance: table (the efficiency table sets the "
        "simple model's efficiency and the single-diode cells' power, evaluated inside the "
        "table's range) or datasheet (the data sheet's linear coefficients alone, no table).",
        None,
        EFFICIENCY_MODELS,
    ),
    Key(
        "pv.converter_window",
        bool,
        _default(PVConfig, "converter_window"),
        "",
        "Track each string inside its converter channel's input window (min/max input "
        "voltage, max current and power); false for an unlimited converter.",
    ),
    Key(
        "pv.min_input_V",
        (int, float),
        _default(PVConfig, "min_input_V"),
        "V",
        "Converter channel: lowest input voltage it tracks.",
        _range(0.0, 1e4),
    ),
    Key(
        "pv.max_input_V",
        (int, float),
        _default(PVConfig, "max_input_V"),
        "V",
        "Converter channel: highest input voltage it tracks (above pv.min_input_V).",
        _range(0.0, 1e4),
    ),
    Key(
        "pv.max_input_A",
        (int, float),
        _default(PVConfig, "max_input_A"),
        "A",
        "Converter channel: highest input current (inf for no limit).",
        _positive_or_inf,
    ),
    Key(
        "pv.max_input_W",
        (int, float),
        _default(PVConfig, "max_input_W"),
        "W",
        "Converter channel: highest input power (inf for no limit).",
        _positive_or_inf,
    ),
    Key(
        "pv.iam_model",
        str,
        _default(PVConfig, "iam_model"),
        "",
        "Incidence-angle modifier on the direct beam: measured (the team's panels: 0.956 of "
        "the cosine at 70 deg, 0.833 at 80, 0.68 at 85), cosine (none), or a pvlib model.",
        None,
        IAM_MODELS,
    ),
    Key(
        "pv.temperature_model",
        str,
        _default(PVConfig, "temperature_model"),
        "",
        "PV temperature: panel (each panel's transient energy balance: sun, IR to regolith "
        "and space, back side, heat capacity) or regolith (the surface temperature, the "
        "paper's simplification). A pv.temperature_csv replaces both.",
        None,
        TEMPERATURE_MODELS,
    ),
    Key(
        "pv.panel_back",
        dict,
        _default(PVConfig, "panel_back"),
        "",
        "Back side of each panel for the panel temperature model: insulated, radiating or "
        "enclosure (conducting to it); panels not named are insulated.",
        _back_table,
        merge=True,
    ),
    Key(
        "pv.cell.voc_V",
        (int, float),
        _default(CellParameters, "voc_V"),
        "V",
        "Cell open-circuit voltage at reference.",
        _range(0.0, 100.0),
    ),
    Key(
        "pv.cell.isc_A",
        (int, float),
        _default(CellParameters, "isc_A"),
        "A",
        "Cell short-circuit current at reference, for the datasheet cell area.",
        _range(0.0, 100.0),
    ),
    Key(
        "pv.cell.vmp_V",
        (int, float),
        _default(CellParameters, "vmp_V"),
        "V",
        "Cell voltage at maximum power.",
        _range(0.0, 100.0),
    ),
    Key(
        "pv.cell.imp_A",
        (int, float),
        _default(CellParameters, "imp_A"),
        "A",
        "Cell current at maximum power.",
        _range(0.0, 100.0),
    ),
    Key(
        "pv.cell.t_ref_C",
        (int, float),
        _default(CellParameters, "t_ref_C"),
        "C",
        "Reference temperature of the datasheet.",
        _range(-273.15, 200.0),
    ),
    Key(
        "pv.cell.dvoc_dT_V_K",
        (int, float),
        _default(CellParameters, "dvoc_dT_V_K"),
        "V/K",
        "Temperature coefficient of Voc.",
        _range(-1.0, 1.0),
    ),
    Key(
        "pv.cell.disc_dT_A_K",
        (int, float),
        _default(CellParameters, "disc_dT_A_K"),
        "A/K",
        "Temperature coefficient of Isc (10 uA/cm2/K for 30.18 cm2).",
        _range(-1.0, 1.0),
    ),
    Key(
        "pv.cell.area_m2",
        (int, float),
        _default(CellParameters, "area_m2"),
        "m2",
        "Area of the datasheet cell; layout cells scale the currents by their area.",
        _range(1e-6, 10.0),
    ),
    Key(
        "pv.cell.breakdown_voltage_V",
        (int, float),
        _default(CellParameters, "breakdown_voltage_V"),
        "V",
        "Reverse breakdown voltage of a cell (negative).",
        _range(-1000.0, 0.0),
    ),
    Key(
        "pv.string.bypass_diodes",
        str,
        _default(StringOptions, "bypass_diodes"),
        "",
        "Bypass diodes: one per cell, or none.",
        None,
        ("per-cell", "none"),
    ),
    Key(
        "pv.string.bypass_vf_V",
        (int, float),
        _default(StringOptions, "bypass_vf_V"),
        "V",
        "Bypass diode forward drop.",
        _range(0.0, 5.0),
    ),
    Key(
        "layout.file",
        str,
        "",
        "",
        "PV layout CSV (columns cell_id,string_id,panel,cx_m,...,height_m); when set, "
        "the generator is not used.",
    ),
    Key(
        "layout.generator",
        str,
        "default",
        "",
        "Built-in layout generator when no file is given.",
        None,
        tuple(sorted(GENERATORS, key=lambda g: g != "default")),
    ),
    Key(
        "layout.params",
        dict,
        {},
        "",
        'Keyword parameters of the generator, e.g. {top = "stripes", side_fraction = '
        "0.5, side_panel_tilt_deg = 90.0} (side panels' tilt from horizontal, 90 = vertical).",
    ),
    Key(
        "battery.capacity_Wh",
        (int, float),
        _default(BatteryParameters, "capacity_Wh"),
        "Wh",
        "Nameplate battery energy (8 Li-ion cells in series, about 241 Ah x 29.7 V).",
        _range(1e-3, 1e7),
    ),
    Key(
        "battery.charge_efficiency",
        (int, float),
        _default(BatteryParameters, "charge_efficiency"),
        "",
        "Fraction of bus energy stored on charge.",
        _range(1e-6, 1.0),
    ),
    Key(
        "battery.discharge_efficiency",
        (int, float),
        _default(BatteryParameters, "discharge_efficiency"),
        "",
        "Fraction of drawn energy delivered to the bus on discharge.",
        _range(1e-6, 1.0),
    ),
    Key(
        "battery.soc_min",
        (int, float),
        _default(BatteryParameters, "soc_min"),
        "",
        "Hard floor of the state of charge: load beyond it is unserved.",
        _range(0.0, 1.0),
    ),
    Key(
        "battery.soc_max",
        (int, float),
        _default(BatteryParameters, "soc_max"),
        "",
        "Ceiling of the state of charge: surplus PV is spilled.",
        _range(0.0, 1.0),
    ),
    Key(
        "battery.self_discharge_per_day",
        (int, float),
        _default(BatteryParameters, "self_discharge_per_day"),
        "1/day",
        "Fraction of the stored energy lost per day (about 1% per 28 days).",
        _range(0.0, 0.999),
    ),
    Key(
        "battery.temperature_min_C",
        (int, float),
        _default(BatteryParameters, "operating_range_C")[0],
        "C",
        "Battery operating range, low end (the battery sits in the enclosure).",
        _finite,
    ),
    Key(
        "battery.temperature_max_C",
        (int, float),
        _default(BatteryParameters, "operating_range_C")[1],
        "C",
        "Battery operating range, high end (informational: the enclosure runs warmer by "
        "day; the safe-mode limit is conops.temperature_max_C).",
        _finite,
    ),
    Key(
        "battery.charge_min_C",
        (int, float),
        _default(BatteryParameters, "charge_min_C"),
        "C",
        "Charging is blocked below this battery (enclosure) temperature: Li-ion cells must "
        "not be charged cold; default the low end of the operating range.",
        _finite,
    ),
    Key(
        "battery.thermal_node",
        bool,
        True,
        "",
        "ConOps: the battery as its own thermal node (heat capacity, conductance to the "
        "enclosure, the heater under a thermostat); false: the battery at the enclosure "
        "temperature and the heater on whenever its mode is.",
        None,
    ),
    Key(
        "battery.heat_capacity_J_K",
        (int, float),
        _default(BatteryThermalParameters, "heat_capacity_J_K"),
        "J/K",
        "Battery thermal node: heat capacity (50 kg x 1 J g-1 K-1).",
        _range(1.0, 1e9),
    ),
    Key(
        "battery.conductance_W_K",
        (int, float),
        _default(BatteryThermalParameters, "conductance_W_K"),
        "W/K",
        "Battery thermal node: conductance to the enclosure (a placeholder for isolating mounts).",
        _range(1e-6, 1e6),
    ),
    Key(
        "battery.heater_on_C",
        (int, float),
        _default(BatteryThermalParameters, "heater_on_C"),
        "C",
        "Battery heater thermostat: on at or below this battery temperature (in the modes "
        "with the heater; its power is loads.component_power_W.heater).",
        _finite,
    ),
    Key(
        "battery.heater_off_C",
        (int, float),
        _default(BatteryThermalParameters, "heater_off_C"),
        "C",
        "Battery heater thermostat: off at or above this battery temperature.",
        _finite,
    ),
    Key(
        "loads.component_power_W",
        dict,
        {**instrument.COMPONENT_POWER_W, "heater": instrument.BATTERY_HEATER_W},
        "W",
        "Nominal power of each component, merged over the defaults (add a component by "
        "naming it here and in the modes that use it).",
        _power_table,
        merge=True,
    ),
    Key(
        "loads.margin",
        (int, float),
        LOAD_MARGIN,
        "",
        "Uncertainty margin on the total load (bus load = (1 + margin) x sum).",
        _range(0.0, 10.0),
    ),
    *(
        Key(
            f"modes.{name}",
            dict,
            dict(parts),
            "",
            f"{name} mode: component = fraction of its nominal power drawn (1 on, 0 off).",
            _fraction_table,
        )
        for name, parts in instrument.MODE_COMPONENTS.items()
    ),
    Key(
        "conops.cycles",
        int,
        13,
        "",
        "Lunar cycles (sunrise to next sunrise) to simulate and plan, from the first sunrise "
        "at or after time.start (13: a year).",
        _range(1, 1000),
    ),
    Key(
        "conops.table",
        str,
        "",
        "",
        "ConOps table CSV (columns cycles,from,start_h,end_h,mode); empty to use the "
        "planner's table.",
    ),
    Key(
        "conops.initial_soc",
        (int, float),
        _default(operate_conops, "soc0"),
        "",
        "State of charge at the first sunrise (a modelling choice: landing with a part "
        "charged battery).",
        _range(0.0, 1.0),
    ),
    Key(
        "conops.soc_floor",
        (int, float),
        _default(ConOpsLimits, "soc_floor"),
        "",
        "ConOps SOC floor (about 28 V): below it the instrument enters a safe mode.",
        _range(0.0, 1.0),
    ),
    Key(
        "conops.dawn_margin",
        (int, float),
        _default(PlannerSettings, "dawn_margin"),
        "",
        "Planner: the night duty cycle keeps the SOC at dawn at least this far above the floor.",
        _range(0.0, 1.0),
    ),
    Key(
        "conops.tx_min_soc",
        (int, float),
        _default(ConOpsLimits, "tx_min_soc"),
        "",
        "TX waits at dawn until the SOC first reaches this value.",
        _range(0.0, 1.0),
    ),
    Key(
        "conops.safe_recover_soc",
        (int, float),
        _default(ConOpsLimits, "safe_recover_soc"),
        "",
        "A low-SOC safe mode ends by day once the SOC is back above this value.",
        _range(0.0, 1.0),
    ),
    Key(
        "conops.temperature_min_C",
        (int, float),
        _default(ConOpsLimits, "temperature_min_C"),
        "C",
        "Enclosure (and battery) temperature below which the instrument enters a safe mode.",
        _finite,
    ),
    Key(
        "conops.temperature_max_C",
        (int, float),
        _default(ConOpsLimits, "temperature_max_C"),
        "C",
        "Enclosure temperature above which the instrument enters a safe mode "
        "(a modelling choice for the electronics).",
        _finite,
    ),
    Key(
        "conops.temperature_hysteresis_C",
        (int, float),
        _default(ConOpsLimits, "temperature_hysteresis_C"),
        "C",
        "A temperature safe mode ends once back inside the range by this much.",
        _range(0.0, 100.0),
    ),
    Key(
        "conops.storage_full_fraction",
        (int, float),
        _default(ConOpsLimits, "storage_full_fraction"),
        "",
        "SSD fill fraction at which the spectrometer is stopped (a safe mode).",
        _range(0.0, 1.0),
    ),
    Key(
        "conops.storage_resume_fraction",
        (int, float),
        _default(ConOpsLimits, "storage_resume_fraction"),
        "",
        "SSD fill fraction below which a storage-full safe mode ends.",
        _range(0.0, 1.0),
    ),
    Key(
        "conops.night_period_h",
        (int, float),
        _default(PlannerSettings, "night_period_h"),
        "h",
        "Planner: the night duty cycle repeats with this period (science first, then "
        "powersave), so observations spread uniformly through the night.",
        _range(0.25, 1000.0),
    ),
    Key(
        "conops.first_night_duty_factor",
        (int, float),
        _default(PlannerSettings, "first_night_duty_factor"),
        "",
        "Planner: the first night's duty cycle is this fraction of the planned one.",
        _range(0.0, 1.0),
    ),
    Key(
        "conops.checkin_h",
        list,
        list(_default(PlannerSettings, "checkin_h")),
        "h",
        "Planner: first-night check-in contacts, hours after sunset (the first relay pass "
        "at or after each); the mid-night check-in is added by conops.checkin_midnight.",
        _hours_list,
    ),
    Key(
        "conops.checkin_midnight",
        bool,
        _default(PlannerSettings, "checkin_midnight"),
        "",
        "Planner: add a check-in contact half way through the first night.",
    ),
    Key(
        "conops.checkin_duration_h",
        (int, float),
        _default(PlannerSettings, "checkin_duration_h"),
        "h",
        "Planner: length of each check-in contact window.",
        _range(0.0, 100.0),
    ),
    Key(
        "conops.day_science_h",
        (int, float),
        _default(PlannerSettings, "day_science_h"),
        "h",
        "Planner: daytime science (MPPT off, charging paused) per period.",
        _range(0.0, 1000.0),
    ),
    Key(
        "conops.day_science_period_h",
        (int, float),
        _default(PlannerSettings, "day_science_period_h"),
        "h",
        "Planner: period of the daytime science windows (Maintenance first, then Science).",
        _range(0.25, 1000.0),
    ),
    Key(
        "conops.planner",
        str,
        _default(PlannerSettings, "planner"),
        "",
        "Planner without a table: mission (per-cycle duty and night TX chosen over all the "
        "cycles at once for the most data returned) or cycle (one duty for every night, "
        "day TX only).",
        None,
        ("mission", "cycle"),
    ),
    Key(
        "conops.min_night_duty",
        (int, float),
        _default(PlannerSettings, "min_night_duty"),
        "",
        "Mission planner: every night after the first observes at least this share of the "
        "time its TX windows leave.",
        _range(0.0, 1.0),
    ),
    Key(
        "conops.night_tx",
        bool,
        _default(PlannerSettings, "night_tx"),
        "",
        "Mission planner: may transmit in night relay passes where the battery affords it.",
        None,
    ),
    Key(
        "relay.mask_deg",
        (int, float),
        _default(relay_passes, "mask_deg"),
        "deg",
        "Elevation mask for Lunar Pathfinder passes.",
        _range(-90.0, 90.0),
    ),
    Key(
        "relay.pass_file",
        str,
        "",
        "",
        "Relay pass schedule CSV (columns start_utc,end_utc) used instead of the orbit.",
    ),
    Key(
        "relay.rotation",
        str,
        _default(relay_passes, "rotation"),
        "",
        "Moon orientation under the relay orbit: spice (the sun's model) or sidereal "
        "(the team's z-rotation).",
        None,
        ("spice", "sidereal"),
    ),
    Key(
        "relay.scan_step",
        str,
        "5min",
        "",
        "Sampling step of the pass search (pass edges are refined to 1 s).",
        _step,
    ),
    Key(
        "thermal.time_constant_s",
        (int, float),
        _default(EnclosureThermal, "time_constant_s"),
        "s",
        "Enclosure thermal time constant.",
        _range(1.0, 1e9),
    ),
    Key(
        "thermal.day_power_W",
        list,
        list(_default(EnclosureThermal, "day_power_W")),
        "W",
        "Day equilibria (radiator switch closed): internal power points.",
        _number_list,
    ),
    Key(
        "thermal.day_temperature_C",
        list,
        list(_default(EnclosureThermal, "day_temperature_C")),
        "C",
        "Day equilibria: enclosure temperature at each power point.",
        _number_list,
    ),
    Key(
        "thermal.night_power_W",
        list,
        list(_default(EnclosureThermal, "night_power_W")),
        "W",
        "Night equilibria (radiator switch open): internal power points.",
        _number_list,
    ),
    Key(
        "thermal.night_temperature_C",
        list,
        list(_default(EnclosureThermal, "night_temperature_C")),
        "C",
        "Night equilibria: enclosure temperature at each power point.",
        _number_list,
    ),
    Key(
        "data.spectrometer_kB_s",
        (int, float),
        _default(DataRates, "spectrometer_kB_s"),
        "kB/s",
        "Data rate while the spectrometer runs.",
        _range(0.0, 1e6),
    ),
    Key(
        "data.housekeeping_kB_s",
        (int, float),
        _default(DataRates, "housekeeping_kB_s"),
        "kB/s",
        "Housekeeping data rate (always).",
        _range(0.0, 1e6),
    ),
    Key(
        "data.downlink_kB_s",
        (int, float),
        _default(DataRates, "downlink_kB_s"),
        "kB/s",
        "Downlink rate while transmitting in a relay pass.",
        _range(0.0, 1e6),
    ),
    Key(
        "data.capacity_GB",
        (int, float),
        _default(DataRates, "capacity_GB"),
        "GB",
        "SSD capacity (1 GB = 1e9 bytes).",
        _range(1e-6, 1e6),
    ),
    Key(
        "data.initial_GB",
        (int, float),
        _default(DataRates, "initial_GB"),
        "GB",
        "Data on the SSD at the first sunrise.",
        _range(0.0, 1e6),
    ),
    Key(
        "report.misalignment_deg",
        list,
        [10.0, -10.0, 10.0],
        "deg",
        "lusee run: the misaligned attitude (yaw, pitch, roll) drawn beside the aligned "
        "panel power (the paper's +-10 deg corner that costs the most energy).",
        _attitude_list,
    ),
    Key(
        "report.trades",
        bool,
        True,
        "",
        "lusee run: run the side-fraction and tilt trades for the report.",
    ),
    Key(
        "report.side_fractions",
        list,
        [0.2, 0.35, 0.5, 0.75, 1.0],
        "",
        "lusee run: side-panel fractions of the side-fraction trade.",
        _number_list,
    ),
    Key(
        "report.tilts_deg",
        list,
        [0.0, 30.0, 60.0, 90.0],
        "deg",
        "lusee run: side-panel tilts from horizontal (90 = vertical) of the tilt trade.",
        _number_list,
    ),
    Key(
        "report.trade_step",
        str,
        "1h",
        "",
        "lusee run: time step of the trades (coarser than the run's for speed).",
        _step,
    ),
    Key(
        "report.layout_tops",
        list,
        list(TOP_PATTERNS),
        "",
        "lusee run: top-face patterns whose per-cell shading maps and energies are compared "
        "(with the default generator; a layout file gets its own map only).",
        _tops_list,
    ),
    Key(
        "report.layout_files",
        list,
        [],
        "",
        "lusee run: layout CSVs (paths relative to the scenario file) compared beside the "
        "report.layout_tops patterns in the report's layout section.",
        _csv_list,
    ),
    Key(
        "report.playback",
        bool,
        True,
        "",
        "lusee run: write the rerun recording of the window, with headless screenshots.",
    ),
    Key(
        "report.year",
        bool,
        True,
        "",
        "lusee run: study every lunation whose sunrise falls in the year of time.start "
        "(about 13; each on its own lunar-day window at time.step): energy per lunar day "
        "at BOL and EOL, night length, the worst lunation and the spread.",
    ),
)

_BY_PATH: dict[str, Key] = {k.path: k for k in SCHEMA}


def _same_sequence(a: Any, b: Any) -> bool:
    return isinstance(a, list | tuple) and isinstance(b, list | tuple) and list(a) == list(b)


#: Keys whose value is a path to an input file: its content (SHA-256) enters the
#: study's stage keys and the assumptions table.
PATH_KEYS: tuple[str, ...] = (
    "site.horizon_csv",
    "shading.sun_csv",
    "pv.temperature_csv",
    "pv.efficiency_csv",
    "conops.table",
    "relay.pass_file",
    "layout.file",
)

#: Keys whose value is a list of paths to input files (their contents count too).
PATH_LIST_KEYS: tuple[str, ...] = ("report.layout_files",)


def input_file_digest(path: str | Path) -> str:
    """SHA-256 of an input file a scenario names, or ``"missing"`` when it cannot
    be read (the run itself then reports the file)."""
    from lusee_geom.fileio import file_sha256

    try:
        return file_sha256(path)
    except OSError:
        return "missing"


def default_origins() -> dict[str, str]:
    """Key path -> the model field or parameter its default is read from
    (``"lusee_sim.battery.BatteryParameters.capacity_Wh"``); keys whose default is written in
    the schema itself are absent.

    The schema reads each model default once, in key order, as its key's default: the
    reads are matched to the keys in order by identity of the value read.
    """
    out: dict[str, str] = {}
    keys = list(SCHEMA)
    at = 0
    for value, origin in _DEFAULT_READS:
        for j in range(at, len(keys)):
            d = keys[j].default
            if d is value or _same_sequence(d, value):
                out[keys[j].path] = origin
                at = j + 1
                break
            if isinstance(value, tuple) and any(d is v for v in value):  # one element read
                out[keys[j].path] = f"{origin}[{[v is d for v in value].index(True)}]"
                at = j + 1
                break
    return out


_SECTIONS: dict[str, list[Key]] = {}
for _k in SCHEMA:
    _SECTIONS.setdefault(_k.section, []).append(_k)


def _validate_value(key: Key, value: Any, source: str | None) -> Any:
    wrong_bool = isinstance(value, bool) != (key.type is bool)
    if wrong_bool or not isinstance(value, key.type):
        expected = key.type.__name__ if isinstance(key.type, type) else "a number"
        if key.type == (int, float):
            expected = "a number"
        elif key.type == (int, float, dict):
            expected = "a number or a table"
        raise InputError(
            f"expected {expected}, got {type(value).__name__} {value!r}",
            source=source,
            field=key.path,
        )
    floats = key.type if isinstance(key.type, tuple) else (key.type,)
    if key.type == (int, float) or (isinstance(value, int | float) and float in floats):
        value = float(value)
    if key.type is list:
        value = [float(v) if _number(v) else v for v in value]
    if key.merge:
        value = {**key.default, **value}
    if key.choices is not None and value not in key.choices:
        raise InputError(
            f"expected one of {', '.join(key.choices)}, got {value!r}",
            source=source,
            field=key.path,
        )
    if key.check is not None:
        problem = key.check(value)
        if problem:
            raise InputError(f"expected {problem}, got {value!r}", source=source, field=key.path)
    return value


@dataclass(frozen=True)
class Scenario:
    """A validated scenario: the values of every key in :data:`SCHEMA`.

    Attributes
    ----------
    values : dict
        Key path (``"site.lat_deg"``) to value, complete (defaults filled in).
    source : Path or None
        The scenario file, or None for the built-in default.
    """

    values: Mapping[str, Any]
    source: Path | None = None
    overrides: Mapping[str, Any] = field(default_factory=dict)

    def __getitem__(self, path: str) -> Any:
        return self.values[path]

    @property
    def name(self) -> str:
        return str(self.values["scenario.name"])

    @property
    def source_label(self) -> str:
        return str(self.source) if self.source is not None else "built-in default scenario"

    def resolve_path(self, text: str) -> Path:
        """A path from the scenario, relative to the scenario file."""
        p = Path(text).expanduser()
        if not p.is_absolute() and self.source is not None:
            p = self.source.parent / p
        return p

    def with_overrides(
        self, overrides: Mapping[str, Any], source: str = "command line"
    ) -> Scenario:
        """A copy with some keys replaced (validated like the file's values)."""
        values = dict(self.values)
        applied = dict(self.overrides)
        for path, value in overrides.items():
            if value is None:
                continue
            if path not in _BY_PATH:
                raise InputError(f"unknown scenario key {path!r}", source=source, field=path)
            values[path] = _validate_value(_BY_PATH[path], value, source)
            applied[path] = values[path]
        _check_cross_fields(values, source)
        return dataclasses.replace(self, values=values, overrides=applied)

    # -- the objects a scenario describes -------------------------------------------------
    def site(self):  # -> lusee_geom.sun.Site
        """The landing site, with its horizon profile if one is set."""
        from lusee_geom.sun import HorizonProfile, Site

        horizon = None
        if self.values["site.horizon_csv"]:
            horizon = HorizonProfile.from_csv(self.resolve_path(self.values["site.horizon_csv"]))
        return Site(
            lat_deg=self.values["site.lat_deg"],
            lon_deg=self.values["site.lon_deg"],
            height_m=self.values["site.height_m"],
            horizon=horizon,
        )

    def times(self) -> np.ndarray:
        """The time grid, (n_t,) datetime64[ns] UTC."""
        from lusee_geom.sun import time_grid

        return time_grid(
            self.values["time.start"], self.values["time.stop"], self.values["time.step"]
        )

    def attitude(self) -> dict[str, float]:
        """Lander attitude as keyword arguments ``yaw_deg``, ``pitch_deg``, ``roll_deg``."""
        return {
            "yaw_deg": self.values["attitude.yaw_deg"],
            "pitch_deg": self.values["attitude.pitch_deg"],
            "roll_deg": self.values["attitude.roll_deg"],
        }

    def manifest(self) -> str | Path:
        text = self.values["assembly.manifest"]
        return text if text.startswith("builtin:") else self.resolve_path(text)

    def assembly(self):  # -> lusee_geom.assembly.Assembly
        """Load the assembly the scenario names."""
        from lusee_geom.assembly import load_assembly

        return load_assembly(self.manifest())

    def layout(self):  # -> lusee_geom.layout.Layout
        """Load or generate the PV layout the scenario names."""
        from lusee_geom.layout import read_layout
        from lusee_geom.layout_generators import layout_from_generator

        if self.values["layout.file"]:
            path = self.resolve_path(self.values["layout.file"])
            return check_layout_plausible(read_layout(path), str(path))
        source = f"{self.source_label} [layout.params]"
        generator = self.values["layout.generator"]
        return check_layout_plausible(
            layout_from_generator(
                generator,
                generator_params(generator, self.values["layout.params"], source),
                source=source,
            ),
            source,
        )


#: The side panels' tilt in ``layout.params``, in the PV convention: the panel's angle
#: from horizontal [deg], 90 = vertical (the default), 0 = lying flat facing up.
SIDE_TILT_KEY = "side_panel_tilt_deg"


#: The keyword each generator takes for the side panels' normal elevation [deg]
#: (90 - the PV tilt); a scenario giving it directly is refused with a pointer.
NORMAL_ELEVATION_KEYS: Mapping[str, str] = MappingProxyType(
    {"default": "side_tilt_deg", "sides": "tilt_deg"}
)


def generator_params(generator: str, params: Mapping[str, Any], source: str) -> dict[str, Any]:
    """``layout.params`` as the generator's keywords.

    The scenario gives the side panels' tilt as :data:`SIDE_TILT_KEY` (PV
    convention, from horizontal); the ``default`` and ``sides`` generators take
    the elevation of the panel normal (``side_tilt_deg`` / ``tilt_deg`` = 90 -
    tilt, :data:`NORMAL_ELEVATION_KEYS`). The generator's own key (that elevation)
    is refused with a pointer to the new one.
    """
    out = dict(params)
    elevation_key = NORMAL_ELEVATION_KEYS.get(generator)
    if elevation_key is None:
        return out
    if elevation_key in out:
        old = out[elevation_key]
        hint = ""
        if isinstance(old, int | float) and not isinstance(old, bool):
            hint = f" ({elevation_key} = {old:g} is {SIDE_TILT_KEY} = {90.0 - float(old):g})"
        raise InputError(
            f"{elevation_key} (the elevation of the panel normal) is no longer read; give "
            f"{SIDE_TILT_KEY}, the panel's tilt from horizontal as PV engineers read it: "
            f"90 = vertical (the default), 0 = flat{hint}",
            source=source,
            field=elevation_key,
        )
    if SIDE_TILT_KEY in out:
        tilt = out.pop(SIDE_TILT_KEY)
        if (
            isinstance(tilt, bool)
            or not isinstance(tilt, int | float)
            or not (0.0 <= float(tilt) <= 90.0)
        ):
            raise InputError(
                f"expected a tilt from horizontal in [0, 90] deg (90 = vertical), got {tilt!r}",
                source=source,
                field=SIDE_TILT_KEY,
            )
        out[elevation_key] = 90.0 - float(tilt)
    return out


#: Plausible PV of this instrument (a payload on a lander deck, cells of a few cm):
#: total PV area [m2] and the side of one cell [m]. Outside them a layout is refused,
#: most often lengths in mm read as metres (or metres as mm).
PLAUSIBLE_PV: Mapping[str, tuple[float, float]] = MappingProxyType(
    {"total_area_m2": (1e-3, 20.0), "cell_side_m": (1e-3, 2.0)}
)


def check_layout_plausible(layout, source: str):  # -> Layout
    """``layout`` when its sizes fit :data:`PLAUSIBLE_PV`; else an :class:`InputError`
    with a hint about mm and m."""
    total = float(np.sum(layout.area_m2))
    lo, hi = PLAUSIBLE_PV["total_area_m2"]
    if not lo <= total <= hi:
        hint = "lengths in mm read as metres?" if total > hi else "lengths in m read as mm?"
        raise InputError(
            f"total PV area {total:,.6g} m2 is implausible for this instrument (expected "
            f"{lo:g} to {hi:g} m2); {hint} Layout lengths are in metres",
            source=source,
            field="width_m/height_m",
        )
    side_lo, side_hi = PLAUSIBLE_PV["cell_side_m"]
    sides = np.concatenate([layout.width_m, layout.height_m])
    bad = np.flatnonzero((sides < side_lo) | (sides > side_hi))
    if bad.size:
        i = int(bad[0]) % layout.n_cells
        side = float(sides[bad[0]])
        raise InputError(
            f"cell {layout.cell_id[i]!r} has a side of {side:g} m, implausible for a PV cell "
            f"(expected {side_lo:g} to {side_hi:g} m); lengths in mm read as metres? "
            "Layout lengths are in metres",
            source=source,
            field="width_m/height_m",
        )
    return layout


def _check_load_names(values: Mapping[str, Any], source: str | None) -> None:
    """A component in ``[loads]`` must be a known one or be used by a mode (a misspelt name
    would otherwise be silently ignored)."""
    known = {*instrument.COMPONENT_POWER_W, "heater"}
    used = {c for name in instrument.MODE_COMPONENTS for c in dict(values[f"modes.{name}"])}
    for comp in values["loads.component_power_W"]:
        if comp not in known and comp not in used:
            raise InputError(
                f"unknown component {comp!r}; expected one of {', '.join(sorted(known))}, "
                "or a new component that a [modes.*] table also names",
                source=source,
                field="loads.component_power_W",
            )


#: Memory per time step that every command needs at least [bytes]: the time grid, the
#: ephemeris and its intermediates, the sun track and the per-step series of the chain.
BYTES_PER_STEP: int = 1024


def _check_time_grid_size(
    values: Mapping[str, Any], start: np.datetime64, stop: np.datetime64, source: str | None
) -> None:
    """Refuse, before anything is allocated, a window whose time grid cannot fit in memory."""
    from lusee_geom.guards import check_memory
    from lusee_geom.sun import parse_step

    step_ns = parse_step(values["time.step"], "time.step")
    n_steps = int((stop - start).astype(np.int64) // step_ns) + 1
    check_memory(
        float(n_steps) * BYTES_PER_STEP,
        f"a time grid of {n_steps:,} steps ({values['time.start']} to {values['time.stop']} "
        f"at {values['time.step']})",
        "a longer --step (time.step) or a shorter window (--start/--stop)",
        source=source or "command line",
    )


def _check_cross_fields(values: Mapping[str, Any], source: str | None) -> None:
    start = np.datetime64(values["time.start"], "ns")
    stop = np.datetime64(values["time.stop"], "ns")
    if stop <= start:
        raise InputError(
            f"expected a stop time after the start {values['time.start']}, "
            f"got {values['time.stop']}",
            source=source,
            field="time.stop",
        )
    _check_time_grid_size(values, start, stop, source)
    _check_load_names(values, source)

    def need(ok: bool, field: str, message: str) -> None:
        if not ok:
            raise InputError(message, source=source, field=field)

    lo, hi = values["battery.soc_min"], values["battery.soc_max"]
    need(lo < hi, "battery.soc_min", f"expected soc_min below battery.soc_max ({hi}), got {lo}")
    for key in ("conops.soc_floor", "conops.initial_soc", "conops.tx_min_soc"):
        v = values[key]
        need(
            lo <= v <= hi,
            key,
            f"expected a value between battery.soc_min ({lo}) and battery.soc_max ({hi}), got {v}",
        )
    need(
        values["conops.safe_recover_soc"] > values["conops.soc_floor"],
        "conops.safe_recover_soc",
        f"expected a value above conops.soc_floor ({values['conops.soc_floor']}), got "
        f"{values['conops.safe_recover_soc']}",
    )
    need(
        values["battery.heater_on_C"] < values["battery.heater_off_C"],
        "battery.heater_off_C",
        f"expected a value above battery.heater_on_C ({values['battery.heater_on_C']}), got "
        f"{values['battery.heater_off_C']}",
    )
    need(
        values["conops.storage_resume_fraction"] < values["conops.storage_full_fraction"],
        "conops.storage_resume_fraction",
        "expected a value below conops.storage_full_fraction "
        f"({values['conops.storage_full_fraction']}), got "
        f"{values['conops.storage_resume_fraction']}",
    )
    need(
        values["conops.temperature_min_C"] < values["conops.temperature_max_C"],
        "conops.temperature_min_C",
        "expected a value below conops.temperature_max_C",
    )
    need(
        values["pv.max_input_V"] > values["pv.min_input_V"],
        "pv.max_input_V",
        f"expected a value above pv.min_input_V ({values['pv.min_input_V']}), got "
        f"{values['pv.max_input_V']}",
    )
    for phase in ("day", "night"):
        p, t = values[f"thermal.{phase}_power_W"], values[f"thermal.{phase}_temperature_C"]
        need(
            len(p) == len(t) and len(p) >= 2,
            f"thermal.{phase}_temperature_C",
            f"expected as many temperatures as thermal.{phase}_power_W points (>= 2), "
            f"got {len(t)} and {len(p)}",
        )
        need(
            all(b > a for a, b in itertools.pairwise(p)),
            f"thermal.{phase}_power_W",
            f"expected increasing powers, got {p}",
        )


def schema_default(path: str) -> Any:
    """The default of one scenario key (the one place each default lives).

    Lists come back as tuples, so a default can serve a frozen dataclass field.
    """
    value = _BY_PATH[path].default
    return tuple(value) if isinstance(value, list) else value


def default_scenario() -> Scenario:
    """The built-in default scenario (every key at its default)."""
    return Scenario(values={k.path: k.default for k in SCHEMA}, source=None)


def _read_table(table: dict[str, Any], prefix: str, values: dict[str, Any], path: Path) -> None:
    """Validate a (possibly nested) TOML table against the schema into ``values``."""
    for name, value in table.items():
        key = f"{prefix}{name}"
        if key in _BY_PATH:
            values[key] = _validate_value(_BY_PATH[key], value, str(path))
        elif key in _SECTIONS or any(sec.startswith(f"{key}.") for sec in _SECTIONS):
            if not isinstance(value, dict):
                raise InputError(f"expected a table [{key}]", source=path, field=key)
            _read_table(value, f"{key}.", values, path)
        elif prefix and prefix[:-1] in _SECTIONS:
            known = ", ".join(k.name for k in _SECTIONS[prefix[:-1]])
            raise InputError(f"unknown key; expected one of {known}", source=path, field=key)
        else:
            sections = ", ".join(_SECTIONS)
            raise InputError(
                f"unknown section [{key}]; expected one of {sections}", source=path, field=key
            )


def load_scenario(path: str | Path | None) -> Scenario:
    """Read and validate a scenario TOML file; None gives the built-in default.

    Parameters
    ----------
    path : str or Path or None

    Raises
    ------
    InputError
        Missing or unreadable file, TOML syntax error, unknown section or key,
        wrong type, value out of range; the message names the file and key.
    """
    if path is None:
        return default_scenario()
    from lusee_geom.fileio import MAX_TOML_BYTES, check_input_file

    path = Path(path)
    if not path.exists() and not path.is_symlink():
        raise InputError("scenario file not found", source=path)
    check_input_file(path, "scenario", MAX_TOML_BYTES)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise InputError("scenario file not found", source=path) from None
    except UnicodeDecodeError as exc:
        raise InputError(
            f"not UTF-8 text (byte {exc.start}: {exc.reason}); expected a UTF-8 TOML file",
            source=path,
        ) from None
    except OSError as exc:
        raise InputError(f"cannot read scenario file: {exc.strerror}", source=path) from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise InputError(f"not valid TOML: {exc}", source=path) from None
    values = {k.path: k.default for k in SCHEMA}
    _read_table(data, "", values, path)
    _check_cross_fields(values, str(path))
    return Scenario(values=values, source=path.resolve())


def _toml_value(value: Any) -> str:
    """One TOML value on one line (lists and tables inline)."""
    import re

    import tomli_w

    if isinstance(value, list | tuple):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    if isinstance(value, Mapping):
        items = (
            f"{k if re.fullmatch(r'[A-Za-z0-9_-]+', k) else _toml_value(k)} = {_toml_value(v)}"
            for k, v in value.items()
        )
        return "{" + ", ".join(items) + "}"
    return tomli_w.dumps({"x": value}).split("=", 1)[1].strip()


def schema_markdown() -> str:
    """The scenario reference as a Markdown table (generated from :data:`SCHEMA`)."""
    lines = [
        "# Scenario reference",
        "",
        "Generated from `lusee.scenario.SCHEMA` (`lusee scenario --schema`), the",
        "schema the loader validates against. Keys live in TOML tables named by the",
        "part before the last dot: `site.lat_deg` is `lat_deg` under `[site]`.",
        "Command-line flags override the file; relative paths are relative to it.",
        "",
        "| key | type | unit | default | meaning |",
        "| --- | --- | --- | --- | --- |",
    ]
    for k in SCHEMA:
        tname = {(int, float): "number", (int, float, dict): "number or table"}.get(
            k.type, getattr(k.type, "__name__", "?")
        )
        doc = k.doc + (f" One of: {', '.join(k.choices)}." if k.choices else "")
        default = _toml_value(k.default)
        lines.append(f"| `{k.path}` | {tname} | {k.unit} | `{default}` | {doc} |")
    return "\n".join(lines) + "\n"


#: JSON Schema dialect of :func:`json_schema`.
JSON_SCHEMA_DIALECT = "https://json-schema.org/draft/2020-12/schema"


def _json_key(k: Key) -> dict[str, Any]:
    """One key of :data:`SCHEMA` as a JSON Schema (draft 2020-12) fragment."""
    number: dict[str, Any] = {"type": "number"}
    fraction = {"type": "number", "minimum": 0.0, "maximum": 1.0}
    name = getattr(k.check, "__name__", "")
    if k.type == (int, float):
        out: dict[str, Any] = dict(number)
    elif k.type is int:
        out = {"type": "integer"}
    elif k.type is bool:
        out = {"type": "boolean"}
    elif k.type is str:
        out = {"type": "string"}
    elif k.type == (int, float, dict):  # a fraction, or a table of panel = fraction
        out = {"anyOf": [fraction, {"type": "object", "additionalProperties": fraction}]}
    elif k.type is dict:
        values = {
            "_back_table": {"enum": list(BACK_SIDES)},
            "_power_table": {"type": "number", "minimum": 0.0},
            "_fraction_table": fraction,
        }.get(name)
        out = {"type": "object"}
        if values is not None:
            out["additionalProperties"] = values
    elif k.type is list:
        items = {
            "_number_list": number,
            "_attitude_list": number,
            "_hours_list": {"type": "number", "minimum": 0.0},
            "_tops_list": {"enum": [*TOP_PATTERNS, NO_TOP]},
        }.get(name, {})
        out = {"type": "array", "items": items}
        if name == "_number_list":
            out["minItems"] = 1
        if name == "_attitude_list":
            out.update(minItems=3, maxItems=3)
    else:  # pragma: no cover - every type of SCHEMA is above
        raise TypeError(f"{k.path}: no JSON Schema type for {k.type}")
    bounds = getattr(k.check, "bounds", None)
    if bounds is not None:
        out.update(minimum=bounds[0], maximum=bounds[1])
    if k.choices is not None:
        out["enum"] = list(k.choices)
    if name == "_iso_time":
        out["format"] = "date-time"  # an annotation: the loader also takes "2026-01-01T00:00"
    unit = f" [{k.unit}]" if k.unit else ""
    out["description"] = k.doc + unit
    out["default"] = k.default
    return out


def json_schema() -> dict[str, Any]:
    """The scenario schema as a JSON Schema (draft 2020-12), from :data:`SCHEMA`.

    The same keys, types, units (in each ``description``), defaults, ranges and
    choices as :func:`schema_markdown` and the loader; an editor given it (for
    TOML, e.g. Taplo or Even Better TOML) validates and completes scenario files.
    Free-form checks (times, steps, cross-field rules) stay the loader's.

    Returns
    -------
    dict
        The schema, ready for ``json.dumps``.
    """
    root: dict[str, Any] = {
        "$schema": JSON_SCHEMA_DIALECT,
        "title": "LuSEE-Night scenario",
        "description": "A scenario TOML of the LuSEE-Night shadowing and power toolkit "
        "(`lusee scenario --init` writes one; `lusee scenario --schema` documents it).",
        "type": "object",
        "properties": {},
        "additionalProperties": False,
    }
    for k in SCHEMA:
        node = root
        for part in k.section.split("."):
            node = node["properties"].setdefault(
                part, {"type": "object", "properties": {}, "additionalProperties": False}
            )
        node["properties"][k.name] = _json_key(k)
    return root


def scenario_template() -> str:
    """A complete, commented scenario TOML with every key at its default."""
    out = [
        "# LuSEE-Night scenario (generated by `lusee scenario --init`).",
        "# Every key is shown at its default; delete what you do not change.",
        "# Reference: `lusee scenario --schema`.",
    ]
    for section, keys in _SECTIONS.items():
        out.append("")
        out.append(f"[{section}]")
        for k in keys:
            unit = f" [{k.unit}]" if k.unit else ""
            out.append(f"# {k.doc}{unit}")
            out.append(f"{k.name} = {_toml_value(k.default)}")
    return "\n".join(out) + "\n"
