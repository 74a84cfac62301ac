"""The PV power model chain: shading table -> watts per cell, string, panel and total.

Three layers, as in pvlib: plain functions (:mod:`lusee_sim.irradiance`,
:mod:`lusee_sim.temperature`, :mod:`lusee_sim.efficiency`, :mod:`lusee_sim.cell`,
:mod:`lusee_sim.string`), a configuration object (:class:`PVConfig`, read from the
scenario's ``[pv]``, ``[pv.cell]`` and ``[pv.string]`` tables), and one chain
(:func:`run_power`) that does the whole job:

1. per-cell plane-of-array irradiance: ``S (1 au / r)^2 x disk_fraction x
   lit_fraction x cos_incidence x IAM`` from the shading table;
2. PV temperature: each panel's transient energy balance (or the lunar
   surface temperature, a user table, or a fixed value);
3. the electrical model: single-diode cells (currents scaled to each cell's
   area) that follow the efficiency table (:mod:`lusee_sim.efficiency`) in
   temperature and irradiance, in series strings with a bypass diode per cell
   or none, each string at its global maximum power point inside the
   converter's input window (:mod:`lusee_sim.converter`; or a perturb-and-observe
   tracker), derated for dust and radiation, through the converter's
   efficiency; or the simple model: ``area x efficiency(T, G) x irradiance x
   derates``, no mismatch;
4. per-panel and total power, energy per lunar day, the window's losses, and
   the dawn power and a year's worst case (:func:`dawn_power`,
   :func:`year_summary`).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from lusee_sim.converter import STATUS, ConverterWindow
from numpy.typing import ArrayLike, NDArray

from lusee_geom.errors import InputError

__all__ = [
    "DAY_MARGIN_H",
    "EFFICIENCY_MODELS",
    "PVConfig",
    "PowerResult",
    "converter_window",
    "dawn_power",
    "electrical_inputs",
    "lunar_day_energy",
    "pv_efficiency_table",
    "run_power",
    "year_summary",
]

_WINDOW = ConverterWindow()

#: A lunar day's energy counts from this long before sunrise to this long after
#: sunset [h] (it catches first and last light and tilted panels).
DAY_MARGIN_H = 12.0


@dataclass(frozen=True)
class PVConfig:
    """The PV model's settings (scenario keys ``pv.*``).

    Attributes
    ----------
    model : {"electrical", "simple"}
    life : {"bol", "eol"}
    dust_derate, radiation_derate : float
        Fractions lost [-].
    mpp : {"string", "panel"}
    tracker : {"global", "perturb-observe"}
    converter_efficiency : float
    cell : dict
        ``[pv.cell]`` keys (``voc_V``, ``isc_A``, ``vmp_V``, ``imp_A``, ...).
    string : dict
        ``[pv.string]`` keys (``bypass_diodes``, ``bypass_vf_V``).
    temperature_csv, efficiency_csv : str
        Optional user tables (resolved paths, or empty). A temperature table
        is the PV temperature itself (it replaces ``temperature_model``); an
        efficiency table (either CSV format of :mod:`lusee_sim.efficiency`)
        replaces the built-in one.
    efficiency_model : {"table", "datasheet"}
        ``table``: the efficiency table (built-in: saturating cold gain,
        :func:`lusee_sim.efficiency.default_efficiency_table`, or
        ``efficiency_csv``) sets the simple model's efficiency and, through
        :class:`lusee_sim.efficiency.SingleDiodeCorrection`, the single-diode
        cells' power against temperature and irradiance; the cells are
        evaluated inside the table's temperature range. ``datasheet``: the
        data sheet's coefficients alone (the linear law; DeSoto's
        translation, no correction): the model before the table.
    converter_window : bool
        Track each string inside its converter channel's input window
        (:class:`lusee_sim.converter.ConverterWindow`: ``min_input_V``,
        ``max_input_V``, ``max_input_A``, ``max_input_W``); False for an
        unlimited converter. Applies to the global string tracker
        (``mpp = "string"``, ``tracker = "global"``).
    min_input_V, max_input_V, max_input_A, max_input_W : float [V], [V], [A], [W]
        The window per channel (defaults: the 20-33.6 V bus, current and
        power open).
    iam_model : str
        Incidence-angle modifier (:func:`lusee_sim.iam.iam`): ``"measured"`` (the
        team's panels: 0.956 of the cosine at 70 deg, 0.833 at 80, 0.68 at
        85), ``"cosine"`` (none), or a pvlib model (``"physical"``,
        ``"ashrae"``, ``"martin_ruiz"``, ...).
    temperature_model : {"panel", "regolith"}
        PV temperature from each panel's transient energy balance
        (:func:`lusee_sim.panel_thermal.cell_temperature_C`: absorbed sun, IR to the
        regolith and to space, its back side, its heat capacity), or the
        regolith's surface temperature (the paper's simplification).
    panel_back : dict
        Back-side coupling per panel for the ``panel`` model (``insulated``,
        ``radiating`` or ``enclosure``; a panel not named is ``insulated``).
        Default: the top cells conduct to the enclosure (they sit on its top
        face; 1 W m-2 K-1 to 20 C, :class:`lusee_sim.panel_thermal.PanelThermalParameters`),
        the side panels have an insulated back (mounted over the walls' blankets:
        the hot, conservative bound for power).
    """

    model: str = "electrical"
    life: str = "bol"
    dust_derate: float = 0.05
    radiation_derate: float = 0.05
    mpp: str = "string"
    tracker: str = "global"
    converter_efficiency: float = 0.95
    cell: dict[str, float] = field(default_factory=dict)
    string: dict[str, Any] = field(default_factory=dict)
    temperature_csv: str = ""
    efficiency_csv: str = ""
    iam_model: str = "measured"
    temperature_model: str = "panel"
    panel_back: dict[str, str] = field(default_factory=lambda: {"top": "enclosure"})
    efficiency_model: str = "table"
    converter_window: bool = True
    min_input_V: float = _WINDOW.min_input_V
    max_input_V: float = _WINDOW.max_input_V
    max_input_A: float = _WINDOW.max_input_A
    max_input_W: float = _WINDOW.max_input_W


#: Efficiency models of :attr:`PVConfig.efficiency_model`.
EFFICIENCY_MODELS: tuple[str, ...] = ("table", "datasheet")


#: Coldest cell temperature the electrical model is evaluated at [C] (with the
#: ``datasheet`` efficiency model; the ``table`` model stays inside the table's
#: range, -200 to +150 C for the built-in one): below it (a panel facing the
#: night sky with an insulated back cools toward 3 K, where the single-diode
#: saturation current underflows) the cells are taken at this temperature. It
#: matters only at the first sunlit step of a dawn: by night the cells are dark,
#: and a sunlit panel warms past it within minutes. The low-temperature
#: measurements of this cell class reach -180 C.
ELECTRICAL_MODEL_MIN_C: float = -200.0

#: PV temperature models of :attr:`PVConfig.temperature_model`.
TEMPERATURE_MODELS: tuple[str, ...] = ("panel", "regolith")


def temperature_depends_on_irradiance(config: PVConfig) -> bool:
    """Whether the PV temperature changes with the cells' irradiance (the ``panel``
    model without a user table), so that another attitude, shading or
    incidence model needs its own temperature."""
    return not config.temperature_csv and config.temperature_model == "panel"


def temperature_inputs(config: PVConfig) -> tuple:
    """The settings the PV temperature depends on besides the irradiance: equal
    tuples mean the same temperature for the same shading."""
    return (
        config.temperature_csv,
        config.temperature_model,
        config.iam_model if temperature_depends_on_irradiance(config) else None,
        tuple(sorted(config.panel_back.items())),
    )


def beam_irradiance_W_m2(table, irradiance_W_m2: float | None = None) -> NDArray[np.float64]:
    """(n_t,) direct beam at normal incidence [W m-2]: ``S (1 au / r)^2 x disk``, or the
    given ``irradiance_W_m2`` at every step."""
    from lusee_geom.constants import SOLAR_CONSTANT_W_M2

    if irradiance_W_m2 is not None:
        return np.full(table.n_steps, float(irradiance_W_m2))
    r = np.asarray(table.distance_au, dtype=float)
    return SOLAR_CONSTANT_W_M2 / r**2 * np.asarray(table.disk_fraction, dtype=float)


def cell_irradiance_W_m2(
    table, config: PVConfig | None = None, irradiance_W_m2: float | None = None
) -> NDArray[np.float64]:
    """Plane-of-array direct irradiance on each cell [W m-2], incidence losses included.

    ``S (1 au / r)^2 x disk x lit x max(cos i, 0) x IAM(i)`` (or, with
    ``irradiance_W_m2``, that value in place of ``S (1 au / r)^2 x disk``),
    with the incidence-angle modifier of ``config.iam_model``.

    Parameters
    ----------
    table : lusee_geom.tables.ShadingTable
    config : PVConfig, optional
    irradiance_W_m2 : float, optional [W m-2]

    Returns
    -------
    (n_t, n_cells) float [W m-2]
    """
    from lusee_sim.iam import aoi_deg_from_cos, iam
    from lusee_sim.irradiance import plane_of_array_irradiance

    config = config or PVConfig()
    if irradiance_W_m2 is None:
        irr = plane_of_array_irradiance(
            table.lit_fraction, table.cos_incidence, table.disk_fraction, table.distance_au
        )
    else:
        irr = float(irradiance_W_m2) * table.lit_fraction * np.clip(table.cos_incidence, 0, 1)
    if config.iam_model != "cosine":
        cos = np.clip(table.cos_incidence, 0.0, 1.0)
        irr = irr * _by_distinct_columns(lambda c: iam(aoi_deg_from_cos(c), config.iam_model), cos)
    return irr


def _by_distinct_columns(
    fn: Callable[[NDArray[np.float64]], NDArray[np.float64]], a: NDArray[np.float64]
) -> NDArray[np.float64]:
    """``fn(a)`` for an elementwise ``fn``, evaluated once per distinct column of ``a``.

    The cells of a flat panel share their normal, so their incidence columns
    (n_t, n_cells) are identical: the layouts have a few distinct ones. The
    columns found equal on a sample of rows are checked equal on every row
    (else ``fn(a)`` as it is); the result is ``fn`` of the distinct columns,
    spread back, the same floats.
    """
    if a.ndim != 2 or a.shape[1] < 2 or a.shape[0] < 1:
        return fn(a)
    sample = a[:: max(1, a.shape[0] // 32)]
    _, first, inverse = np.unique(sample.T, axis=0, return_index=True, return_inverse=True)
    if first.size * 2 > a.shape[1]:
        return fn(a)
    spread = first[inverse.ravel()]
    if not np.array_equal(np.take(a, spread, axis=1), a):
        return fn(a)
    return np.take(fn(np.ascontiguousarray(a[:, first])), inverse.ravel(), axis=1)


@dataclass(frozen=True)
class PowerResult:
    """PV power over time.

    Attributes
    ----------
    index_name : str
        ``"time_utc"`` or ``"step"``.
    index : (n_t,) datetime64[ns] or int64
    step_h : float [h]
        Time step, for energies (1 for a step-indexed table).
    cell_id, panel, string_of_cell : (n_cells,) str
    irradiance_W_m2 : (n_t, n_cells) float [W m-2]
    temperature_C : (n_t,) or (n_t, n_cells) float [C]
    string_id, string_panel : (n_strings,) str
    current_A, voltage_V, power_W : (n_t, n_strings) float
        Operating point of every string (power after derates and converter).
    panels : tuple of str
    panel_power_W : (n_t, n_panels) float [W]
    total_power_W : (n_t,) float [W]
    model : str
    beam_W_m2 : (n_t,) float [W m-2]
        The direct beam at normal incidence the run used
        (:func:`beam_irradiance_W_m2`).
    window_lost_W : (n_t, n_strings) float [W], optional
        Power lost to the converter's input window (the string's MPP against
        what the tracker reaches inside the window, after the converter
        efficiency); None when the window is not modelled.
    window_status : (n_t, n_strings) int, optional
        Why (:data:`lusee_sim.converter.STATUS`: 0 ``ok``, 1 ``above_max_voltage``, ...).
    """

    index_name: str
    index: NDArray[Any]
    step_h: float
    cell_id: NDArray[np.str_]
    panel: NDArray[np.str_]
    string_of_cell: NDArray[np.str_]
    irradiance_W_m2: NDArray[np.float64]
    temperature_C: NDArray[np.float64]
    string_id: NDArray[np.str_]
    string_panel: NDArray[np.str_]
    current_A: NDArray[np.float64]
    voltage_V: NDArray[np.float64]
    power_W: NDArray[np.float64]
    panels: tuple[str, ...]
    panel_power_W: NDArray[np.float64]
    total_power_W: NDArray[np.float64]
    model: str
    beam_W_m2: NDArray[np.float64] | None = None
    window_lost_W: NDArray[np.float64] | None = None
    window_status: NDArray[np.int64] | None = None

    def window_losses(self) -> dict[str, Any] | None:
        """Hours and energy lost to the converter's input window, by reason.

        Returns
        -------
        dict or None
            ``energy_lost_Wh`` (total and per reason), ``energy_lost_fraction``
            (of the energy the strings' MPPs would give), ``hours_h`` (hours
            with at least one string outside its window: total and per
            reason), ``string_hours_h`` (summed over strings, per reason) and
            ``per_string_Wh``; None when the window is not modelled.
        """
        if self.window_lost_W is None or self.window_status is None:
            return None
        dt = self.step_h
        lost = self.window_lost_W
        status = self.window_status
        out_of = status > 0
        reasons = [name for code, name in STATUS.items() if code > 0]
        energy = {
            name: float(np.where(status == code, lost, 0.0).sum() * dt)
            for code, name in STATUS.items()
            if code > 0
        }
        hours = {
            name: float(np.any(status == code, axis=1).sum() * dt)
            for code, name in STATUS.items()
            if code > 0
        }
        string_hours = {
            name: float((status == code).sum() * dt) for code, name in STATUS.items() if code > 0
        }
        total = float(lost.sum() * dt)
        mpp = float(self.power_W.sum() * dt) + total
        return {
            "energy_lost_Wh": {"total": total, **{r: energy[r] for r in reasons}},
            "energy_lost_fraction": total / mpp if mpp > 0 else 0.0,
            "hours_h": {"total": float(np.any(out_of, axis=1).sum() * dt), **hours},
            "string_hours_h": string_hours,
            "per_string_Wh": {
                str(s): float(lost[:, j].sum() * dt) for j, s in enumerate(self.string_id)
            },
        }

    def strings_frame(self) -> pd.DataFrame:
        """Long form, one row per step and string: ``index, string_id, panel,
        current_A, voltage_V, power_W`` (and ``window_lost_W``, ``window_status``
        when the converter window is modelled)."""
        n_t, n_s = self.power_W.shape
        data = {
            self.index_name: np.repeat(self.index, n_s),
            "string_id": np.tile(self.string_id, n_t),
            "panel": np.tile(self.string_panel, n_t),
            "current_A": self.current_A.ravel(),
            "voltage_V": self.voltage_V.ravel(),
            "power_W": self.power_W.ravel(),
        }
        if self.window_lost_W is not None and self.window_status is not None:
            names = np.array([STATUS[c] for c in sorted(STATUS)])
            data["window_lost_W"] = self.window_lost_W.ravel()
            data["window_status"] = names[self.window_status.ravel()]
        return pd.DataFrame(data)

    def panels_frame(self) -> pd.DataFrame:
        """Wide form, one row per step: ``power_<panel>_W`` and ``power_total_W``."""
        data: dict[str, Any] = {self.index_name: self.index}
        for j, p in enumerate(self.panels):
            data[f"power_{p}_W"] = self.panel_power_W[:, j]
        data["power_total_W"] = self.total_power_W
        return pd.DataFrame(data)

    def cells_frame(self) -> pd.DataFrame:
        """Long form, one row per step and cell: ``index, cell_id, panel, string_id,
        irradiance_W_m2, temperature_C``."""
        n_t, n_c = self.irradiance_W_m2.shape
        temp = np.broadcast_to(
            self.temperature_C[:, None] if self.temperature_C.ndim == 1 else self.temperature_C,
            (n_t, n_c),
        )
        return pd.DataFrame(
            {
                self.index_name: np.repeat(self.index, n_c),
                "cell_id": np.tile(self.cell_id, n_t),
                "panel": np.tile(self.panel, n_t),
                "string_id": np.tile(self.string_of_cell, n_t),
                "irradiance_W_m2": self.irradiance_W_m2.ravel(),
                "temperature_C": temp.ravel(),
            }
        )

    def save(
        self,
        directory: str | Path,
        stem: str = "power",
        suffix: str = ".parquet",
        metadata: dict[str, str] | None = None,
    ) -> dict[str, Path]:
        """Write ``STEM.SUFFIX`` (per string), ``STEM.panels.SUFFIX`` (per panel and total)
        and ``STEM.cells.SUFFIX`` (per-cell irradiance and temperature).

        Returns
        -------
        dict
            ``strings``, ``panels``, ``cells`` -> Path.
        """
        from lusee_geom.fileio import write_table

        d = Path(directory)
        meta = {"model": self.model, **(metadata or {})}
        return {
            "strings": write_table(self.strings_frame(), d / f"{stem}{suffix}", metadata=meta),
            "panels": write_table(
                self.panels_frame(), d / f"{stem}.panels{suffix}", metadata=meta
            ),
            "cells": write_table(self.cells_frame(), d / f"{stem}.cells{suffix}", metadata=meta),
        }

    def energy_Wh(self) -> dict[str, float]:
        """Energy per panel and in total over the whole table [Wh]."""
        out = {p: float(self.panel_power_W[:, j].sum() * self.step_h) for j, p in
               enumerate(self.panels)}  # fmt: skip
        out["total"] = float(self.total_power_W.sum() * self.step_h)
        return out


def _require_times(table) -> None:
    if table.index_name != "time_utc":
        raise InputError(
            "a step-indexed shading table (from --sun-csv) has no times: give a fixed "
            "temperature (--temperature-C)",
            field="temperature_C",
        )


def _given_temperature_C(table, temperature_C) -> NDArray[np.float64]:
    n_t = table.n_steps
    temp = np.asarray(temperature_C, dtype=float)
    if temp.ndim == 0:
        return np.full(n_t, float(temp))
    if temp.shape not in ((n_t,), (n_t, table.n_cells)) or not np.all(np.isfinite(temp)):
        raise InputError(
            f"expected one finite temperature or {n_t} (or {n_t} x {table.n_cells}), got "
            f"shape {temp.shape}",
            field="temperature_C",
        )
    return temp


def pv_temperature_C(
    times: NDArray[np.datetime64],
    layout,
    irradiance_W_m2: NDArray[np.float64] | None,
    config: PVConfig | None = None,
    site=None,
    *,
    sun=None,
    normal_elevation_deg: ArrayLike | None = None,
) -> NDArray[np.float64]:
    """PV temperature [C] by the configured model.

    ``config.temperature_csv`` if set (the PV temperature itself); else
    ``temperature_model = "panel"``: each panel's transient energy balance
    (:func:`lusee_sim.panel_thermal.cell_temperature_C`) driven by ``irradiance_W_m2``
    and the regolith's surface temperature; ``"regolith"``: the surface
    temperature itself (:func:`lusee_sim.temperature.pv_temperature_K`).

    Parameters
    ----------
    times : (n_t,) datetime64 (UTC)
    layout : lusee_geom.layout.Layout
    irradiance_W_m2 : (n_t, n_cells) float [W m-2] or None
        Plane-of-array irradiance in the layout's cell order
        (:func:`cell_irradiance_W_m2`); needed by the ``panel`` model only.
    config : PVConfig, optional
    site : lusee_geom.sun.Site, optional
    sun : lusee_geom.sun.SunPosition, optional
        The sun on ``times`` (saves running the ephemeris again).
    normal_elevation_deg : (n_cells,) float [deg], optional
        Elevation of each cell normal in the site frame (default: the body
        frame's, a level lander).

    Returns
    -------
    (n_t,) or (n_t, n_cells) float [C]

    Raises
    ------
    InputError
        An unknown model, or the ``panel`` model without irradiance.
    """
    from lusee_sim.temperature import TemperatureTable, pv_temperature_K, surface_temperature_K

    from lusee_geom.sun import DEFAULT_SITE

    config = config or PVConfig()
    site = site or DEFAULT_SITE
    when = sun if sun is not None else times
    if config.temperature_csv:
        user = TemperatureTable.from_csv(config.temperature_csv)
        return pv_temperature_K(when, site, table=user) - 273.15
    if config.temperature_model == "regolith":
        return pv_temperature_K(when, site) - 273.15
    if config.temperature_model != "panel":
        raise InputError(
            f"expected one of {', '.join(TEMPERATURE_MODELS)}, got {config.temperature_model!r}",
            field="pv.temperature_model",
        )
    from lusee_sim.panel_thermal import cell_temperature_C

    if irradiance_W_m2 is None:
        raise InputError("the panel model needs the irradiance", field="irradiance_W_m2")
    if normal_elevation_deg is None:
        normal_elevation_deg = np.degrees(np.arcsin(np.clip(layout.normal[:, 2], -1.0, 1.0)))
    return cell_temperature_C(
        times,
        irradiance_W_m2,
        np.asarray(layout.panel),
        normal_elevation_deg,
        surface_temperature_K(when, site),
        area_m2=layout.area_m2,
        back=config.panel_back,
    )


def run_power(
    table,
    layout,
    config: PVConfig | None = None,
    *,
    site=None,
    irradiance_W_m2: float | None = None,
    temperature_C: float | ArrayLike | None = None,
    normal_elevation_deg: ArrayLike | None = None,
) -> PowerResult:
    """Run the PV model on a shading table.

    Parameters
    ----------
    table : lusee_geom.tables.ShadingTable
        Lit fraction, incidence, disk fraction and distance per step and cell.
    layout : lusee_geom.layout.Layout
        The cells (the table is matched to them by ``cell_id``).
    config : PVConfig, optional
        Defaults to the scenario defaults.
    site : lusee_geom.sun.Site, optional
        For the surface temperature model (default: the LuSEE-Night site).
    irradiance_W_m2 : float, optional [W m-2]
        Replace ``S (1 au / r)^2 x disk_fraction`` by this value (bare
        geometry runs on a sun CSV).
    temperature_C : float or (n_t,) or (n_t, n_cells) float, optional [C]
        The PV temperature (fixed, per step, or per step and cell) instead of
        the model of ``config.temperature_model`` (:func:`pv_temperature_C`).
    normal_elevation_deg : (n_cells,) float [deg], optional
        Cell normals' elevation in the site frame, for the panel temperature
        model (default: a level lander).

    Returns
    -------
    PowerResult

    Raises
    ------
    InputError
        The table's cells do not match the layout; bad tables or parameters.
    """
    from lusee_sim.efficiency import Derates

    config = config or PVConfig()
    table.check_matches(layout)
    table = table.reordered_to(layout)
    irr = cell_irradiance_W_m2(table, config, irradiance_W_m2)
    if temperature_C is not None:
        temp = _given_temperature_C(table, temperature_C)
    else:
        _require_times(table)
        temp = pv_temperature_C(
            table.index, layout, irr, config, site, normal_elevation_deg=normal_elevation_deg
        )
    strings = list(layout.strings.items())
    string_id = np.array([s for s, _ in strings])
    string_panel = np.array([str(layout.panel[idx[0]]) for _, idx in strings])
    n_t = table.n_steps
    lost = status = None
    if config.model == "simple":
        derate = Derates(dust=config.dust_derate, radiation=config.radiation_derate).factor(
            np.asarray(layout.panel), life=config.life
        )
        temp2 = np.broadcast_to(temp[:, None] if temp.ndim == 1 else temp, irr.shape)
        eff = pv_efficiency_table(config).at(temp2, irr, life=config.life)
        cell_power = (
            irr * layout.area_m2[None, :] * eff * derate[None, :] * config.converter_efficiency
        )
        power = np.stack([cell_power[:, idx].sum(axis=1) for _, idx in strings], axis=1)
        current = np.full((n_t, len(strings)), np.nan)
        voltage = np.full((n_t, len(strings)), np.nan)
    else:
        current, voltage, power, lost, status = _electrical(irr, temp, layout, strings, config)
    panels = tuple(dict.fromkeys(str(p) for p in layout.panel))
    panel_power = np.stack(
        [power[:, string_panel == p].sum(axis=1) for p in panels], axis=1
    ) if len(panels) else np.zeros((n_t, 0))  # fmt: skip
    step_h = _step_h(table)
    return PowerResult(
        index_name=table.index_name,
        index=table.index,
        step_h=step_h,
        cell_id=np.asarray(layout.cell_id),
        panel=np.asarray(layout.panel),
        string_of_cell=np.asarray(layout.string_id),
        irradiance_W_m2=irr,
        temperature_C=temp,
        string_id=string_id,
        string_panel=string_panel,
        current_A=current,
        voltage_V=voltage,
        power_W=power,
        panels=panels,
        panel_power_W=panel_power,
        total_power_W=panel_power.sum(axis=1),
        model=config.model,
        beam_W_m2=beam_irradiance_W_m2(table, irradiance_W_m2),
        window_lost_W=lost,
        window_status=status,
    )


def _step_h(table) -> float:
    if table.index_name != "time_utc" or table.n_steps < 2:
        return 1.0
    dt = np.diff(table.index.astype("datetime64[ns]").astype(np.int64))
    return float(np.median(dt)) / 3.6e12


def pv_efficiency_table(config: PVConfig):
    """The efficiency table of a PV configuration (:class:`lusee_sim.efficiency.EfficiencyTable`):
    the user's ``efficiency_csv``, else the built-in saturating table, or the data
    sheet's linear law with ``efficiency_model = "datasheet"``.

    Raises
    ------
    InputError
        An unknown efficiency model, a ``datasheet`` model with an
        ``efficiency_csv``, or a bad CSV (naming the file, line and column).
    """
    from lusee_sim.efficiency import efficiency_table

    if config.efficiency_model not in EFFICIENCY_MODELS:
        raise InputError(
            f"expected one of {', '.join(EFFICIENCY_MODELS)}, got {config.efficiency_model!r}",
            field="pv.efficiency_model",
        )
    if config.efficiency_model == "datasheet":
        if config.efficiency_csv:
            raise InputError(
                f"the datasheet model uses no table, but pv.efficiency_csv names "
                f"{config.efficiency_csv}: expected efficiency_model = 'table' with it",
                field="pv.efficiency_model",
            )
        return efficiency_table("datasheet")
    return efficiency_table(config.efficiency_csv or "builtin")


def converter_window(config: PVConfig) -> ConverterWindow | None:
    """The converter channel's input window of a PV configuration, or None (unlimited)."""
    if not config.converter_window:
        return None
    return ConverterWindow(
        min_input_V=float(config.min_input_V),
        max_input_V=float(config.max_input_V),
        max_input_A=float(config.max_input_A),
        max_input_W=float(config.max_input_W),
    )


@lru_cache(maxsize=16)
def _correction(table, cell_items: tuple):
    from lusee_sim.cell import CellParameters
    from lusee_sim.efficiency import SingleDiodeCorrection

    cell = CellParameters.from_mapping(dict(cell_items), source="[pv.cell]")
    return SingleDiodeCorrection.fit(table, cell)


def electrical_inputs(
    irradiance_W_m2: NDArray[np.float64],
    temperature_C: NDArray[np.float64],
    layout,
    config: PVConfig,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """What the single-diode cells see: effective irradiance and temperature per cell.

    Dust blocks light, so it scales the irradiance a cell converts; the
    radiation derate and the end-of-life loss (the table's EOL fraction) are
    applied the same way, as a loss of photocurrent (the dominant radiation
    effect in III-V cells: an approximation that leaves the voltages at their
    BOL values). With the ``table`` efficiency model the cells are evaluated
    inside the table's temperature range (never extrapolated) and their
    photocurrent is scaled by :class:`lusee_sim.efficiency.SingleDiodeCorrection`
    so that their MPP power follows the table in temperature and irradiance;
    with ``datasheet`` the temperature only stops at
    :data:`ELECTRICAL_MODEL_MIN_C`.

    Parameters
    ----------
    irradiance_W_m2 : (n_t, n_cells) float [W m-2]
        Plane-of-array irradiance (:func:`cell_irradiance_W_m2`).
    temperature_C : (n_t,) or (n_t, n_cells) float [C]
    layout : lusee_geom.layout.Layout
    config : PVConfig

    Returns
    -------
    irradiance_W_m2, temperature_C : (n_t, n_cells) float [W m-2], [C]
    """
    from lusee_sim.efficiency import Derates

    irr = np.asarray(irradiance_W_m2, dtype=float)
    temp = np.asarray(temperature_C, dtype=float)
    temp = np.broadcast_to(temp[:, None] if temp.ndim == 1 else temp, irr.shape)
    table = pv_efficiency_table(config)
    if config.efficiency_model == "table":
        lo, hi = max(ELECTRICAL_MODEL_MIN_C, table.temperature_C[0]), table.temperature_C[-1]
        temp = np.clip(temp, lo, hi)
    else:
        temp = np.maximum(temp, ELECTRICAL_MODEL_MIN_C)
    derate = Derates(dust=config.dust_derate, radiation=config.radiation_derate).factor(
        np.asarray(layout.panel), life=config.life
    )
    g = irr * derate[None, :] * table.life_fraction(temp, config.life)
    if config.efficiency_model == "table":
        corr = _correction(table, tuple(sorted(config.cell.items())))
        g = corr.effective_irradiance_W_m2(g, temp)
    return g, np.array(temp)


def _electrical(irr, temp, layout, strings, config: PVConfig):
    """Operating point of every string: (current, voltage, power, window lost power,
    window status), each (n_t, n_strings) (the last two None without a window).

    Cells see :func:`electrical_inputs`. Cells of one string share one
    single-diode model, scaled to the string's mean cell area; a cell of
    another area sees its irradiance scaled by its area ratio. With the
    converter window (global tracker per string), each string's operating point
    is :func:`lusee_sim.converter.track_string_in_window`'s.
    """
    from lusee_sim.cell import CellParameters
    from lusee_sim.converter import track_string_in_window
    from lusee_sim.string import perturb_and_observe, string_iv_curve, string_mpp

    base = CellParameters.from_mapping(config.cell, source="[pv.cell]")
    n_t = irr.shape[0]
    effective, temp2 = electrical_inputs(irr, temp, layout, config)
    options = {
        "bypass_diodes": config.string.get("bypass_diodes", "per-cell"),
        "bypass_vf_V": config.string.get("bypass_vf_V", 0.4),
    }
    window = converter_window(config)
    if config.mpp != "string" or config.tracker != "global":
        window = None
    n_s = len(strings)
    current = np.zeros((n_t, n_s))
    voltage = np.zeros((n_t, n_s))
    power = np.zeros((n_t, n_s))
    lost = np.zeros((n_t, n_s)) if window is not None else None
    status = np.zeros((n_t, n_s), dtype=np.int64) if window is not None else None
    # strings with the same cell count and cell area are solved together
    groups: dict[tuple[int, float], list[int]] = {}
    for j, (_, idx) in enumerate(strings):
        a_ref = float(layout.area_m2[idx].mean())
        groups.setdefault((len(idx), round(a_ref, 12)), []).append(j)
    curves: dict[int, Any] = {}
    for (_, a_ref), members in groups.items():
        cell = base.scaled_to_area(a_ref)
        cols = np.stack([strings[j][1] for j in members])  # (k, N)
        # np.take: (n_t, k, N) in C order (effective[:, cols] is laid out (k, N, n_t))
        g = np.take(effective, cols, axis=1) * (layout.area_m2[cols] / a_ref)[None]
        t = np.take(temp2, cols, axis=1)
        if config.mpp == "panel":
            curve = string_iv_curve(cell, g, t, **options)
            for m, j in enumerate(members):
                curves[j] = (curve.current_A[:, m], curve.voltage_V[:, m])
            continue
        if window is not None:
            op = track_string_in_window(cell, g, t, window, **options)
            lost[:, members] = op.lost_W  # type: ignore[index]
            status[:, members] = op.status  # type: ignore[index]
        elif config.tracker == "perturb-observe":
            op = perturb_and_observe(cell, g, t, **options)
        else:
            op = string_mpp(cell, g, t, **options)
        current[:, members] = op.current_A
        voltage[:, members] = op.voltage_V
        power[:, members] = op.power_W
    if config.mpp == "panel":
        _panel_mpp(curves, layout, strings, current, voltage, power)
    eta = config.converter_efficiency
    return current, voltage, power * eta, None if lost is None else lost * eta, status


def _panel_mpp(curves, layout, strings, current, voltage, power, n_v: int = 400) -> None:
    """One tracker per panel: strings in parallel share a voltage; find the global
    maximum of the summed current times voltage on a voltage grid."""
    panel_of = [str(layout.panel[idx[0]]) for _, idx in strings]
    for panel in dict.fromkeys(panel_of):
        members = [j for j, p in enumerate(panel_of) if p == panel]
        v_max = max(float(np.nanmax(curves[j][1])) for j in members)
        if v_max <= 0:
            continue
        grid = np.linspace(0.0, v_max, n_v)
        total_i = 0.0
        parts = {}
        for j in members:
            i_c, v_c = curves[j]  # (n_t, n_points), current ascending, voltage descending
            # current as a function of voltage on the grid, 0 beyond the string's Voc
            i_on = np.stack(
                [np.interp(grid, v[::-1], i[::-1], left=np.nan, right=0.0) for i, v in
                 zip(i_c, v_c, strict=True)]
            )  # fmt: skip
            i_on = np.where(np.isnan(i_on), i_c.max(axis=1, keepdims=True), i_on)
            parts[j] = i_on
            total_i = total_i + i_on
        p_grid = total_i * grid[None, :]
        best = np.argmax(p_grid, axis=1)
        rows = np.arange(len(best))
        for j in members:
            current[:, j] = parts[j][rows, best]
            voltage[:, j] = grid[best]
            power[:, j] = current[:, j] * voltage[:, j]


def lunar_day_energy(result: PowerResult, site=None) -> pd.DataFrame:
    """Energy per lunar day in the result's window, per panel and in total.

    A lunar day runs from :data:`DAY_MARGIN_H` before sunrise to
    :data:`DAY_MARGIN_H` after sunset; only days whose sunrise and sunset both
    fall in the window are listed.

    Returns
    -------
    pandas.DataFrame
        ``sunrise_utc``, ``sunset_utc``, ``daylight_h``, ``energy_<panel>_Wh``,
        ``energy_total_Wh``, ``peak_power_W``; no rows (the columns only) for a
        step-indexed result or a window without a whole lunar day.
    """
    from lusee_geom.sun import DEFAULT_SITE, lunar_days

    columns = ["sunrise_utc", "sunset_utc", "daylight_h"]
    columns += [f"energy_{p}_Wh" for p in result.panels] + ["energy_total_Wh", "peak_power_W"]
    if result.index_name != "time_utc" or len(result.index) < 2:
        return pd.DataFrame(columns=columns)  # a header for every reader, no rows
    t = result.index.astype("datetime64[ns]")
    days = lunar_days(t[0], t[-1], site or DEFAULT_SITE)
    margin = np.timedelta64(int(DAY_MARGIN_H * 3600), "s")
    rows = []
    for day in days.itertuples():
        sel = (t >= np.datetime64(day.sunrise_utc, "ns") - margin) & (
            t <= np.datetime64(day.sunset_utc, "ns") + margin
        )
        row = {
            "sunrise_utc": day.sunrise_utc,
            "sunset_utc": day.sunset_utc,
            "daylight_h": day.daylight_h,
        }
        for j, p in enumerate(result.panels):
            row[f"energy_{p}_Wh"] = float(result.panel_power_W[sel, j].sum() * result.step_h)
        row["energy_total_Wh"] = float(result.total_power_W[sel].sum() * result.step_h)
        row["peak_power_W"] = float(result.total_power_W[sel].max()) if sel.any() else 0.0
        rows.append(row)
    return pd.DataFrame(rows, columns=columns)


#: Dawn power is read this long after sunrise [h] (the issue's "1 h after sunrise").
DAWN_OFFSET_H: float = 1.0

#: Dawn energy is summed over this long after sunrise [h].
DAWN_WINDOW_H: float = 24.0


def dawn_power(result: PowerResult, sunrise_utc: Any) -> dict[str, float]:
    """Power per panel :data:`DAWN_OFFSET_H` after a sunrise and energy in the first
    :data:`DAWN_WINDOW_H` (from the sunrise), per panel and in total.

    Parameters
    ----------
    result : PowerResult
        Time-indexed.
    sunrise_utc : datetime64 or str

    Returns
    -------
    dict
        ``<panel>_1h_W`` [W] (linear between steps), ``<panel>_first24h_Wh`` and
        ``total_first24h_Wh`` [Wh].

    Raises
    ------
    InputError
        A step-indexed result (no times).
    """
    if result.index_name != "time_utc":
        raise InputError("a step-indexed result has no sunrise", field="time_utc")
    t = result.index.astype("datetime64[ns]").astype(np.int64) / 3.6e12  # [h]
    from lusee_geom.times import utc_scalar

    rise = utc_scalar(sunrise_utc, "sunrise_utc").astype(np.int64) / 3.6e12
    sel = (t >= rise) & (t < rise + DAWN_WINDOW_H)
    out: dict[str, float] = {}
    for j, p in enumerate(result.panels):
        out[f"{p}_1h_W"] = float(np.interp(rise + DAWN_OFFSET_H, t, result.panel_power_W[:, j]))
        out[f"{p}_first24h_Wh"] = float(result.panel_power_W[sel, j].sum() * result.step_h)
    out["total_first24h_Wh"] = float(result.total_power_W[sel].sum() * result.step_h)
    return out


def year_summary(lunations: pd.DataFrame) -> dict[str, Any]:
    """The worst case and the spread of a year of lunations.

    Parameters
    ----------
    lunations : pandas.DataFrame
        One row per lunation, as :meth:`lusee.chain.ModelChain.power_year` returns
        (``energy_total_Wh``, ``energy_total_eol_Wh``, ``night_h``, ``sunrise_utc``, ...).

    Returns
    -------
    dict
        ``n_lunations``; ``worst`` (the lunation with the least BOL energy: its
        number, sunrise, BOL and EOL energy [Wh], night [h]); ``best``; ``energy_Wh``
        and ``energy_eol_Wh`` (min, mean, max, spread = (max - min) / max);
        ``night_h`` (min, max) and the lunation of the longest night; the window
        losses summed over the year.
    """
    from lusee_geom.times import utc_scalar

    if lunations.empty:
        return {"n_lunations": 0}
    e = lunations["energy_total_Wh"].to_numpy(dtype=float)
    eol = lunations["energy_total_eol_Wh"].to_numpy(dtype=float)
    night = lunations["night_h"].to_numpy(dtype=float)

    def case(i: int) -> dict[str, Any]:
        r = lunations.iloc[i]
        return {
            "lunation": int(r["lunation"]),
            "sunrise_utc": str(utc_scalar(r["sunrise_utc"], "sunrise_utc").astype("M8[s]")) + "Z",
            "energy_Wh": float(r["energy_total_Wh"]),
            "energy_eol_Wh": float(r["energy_total_eol_Wh"]),
            "night_h": float(r["night_h"]),
        }

    def spread(x: NDArray) -> dict[str, float]:
        ok = x[np.isfinite(x)]
        if ok.size == 0:
            return {"min": math.nan, "mean": math.nan, "max": math.nan, "spread": math.nan}
        lo, hi = float(ok.min()), float(ok.max())
        return {"min": lo, "mean": float(ok.mean()), "max": hi, "spread": (hi - lo) / hi}

    i_night = int(np.nanargmax(night)) if np.isfinite(night).any() else 0
    out = {
        "n_lunations": len(lunations),
        "worst": case(int(np.argmin(e))),
        "best": case(int(np.argmax(e))),
        "energy_Wh": spread(e),
        "energy_eol_Wh": spread(eol),
        "night_h": spread(night),
        "longest_night_lunation": int(lunations.iloc[i_night]["lunation"]),
    }
    if "window_lost_Wh" in lunations:
        out["window_lost_Wh"] = float(lunations["window_lost_Wh"].sum())
        out["window_lost_h"] = float(lunations["window_lost_h"].sum())
    return out
