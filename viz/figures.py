"""Static PNG figures that reproduce the LuSEE-Night power paper's figures.

Every figure is a plain function taking the results objects the toolkit
already produces and an output path, and returning the :class:`pathlib.Path`
written. Figures use matplotlib's object API on the Agg canvas
(:class:`matplotlib.figure.Figure` + ``FigureCanvasAgg``; no pyplot global
state) and are written atomically by :func:`write_png`.

=============================  ==================================================  ================
function                       input                                               paper figure
=============================  ==================================================  ================
:func:`sun_track_figure`       ``ModelChain.sun_track`` and                        solar track
                               ``ModelChain.sun_events``
:func:`surface_temperature_    UTC times and a :class:`~lusee_geom.sun.Site`       lunar
                                                                                   temperature,
figure`                                                                            PV efficiency
:func:`panel_power_figure`     :class:`lusee_sim.power.PowerResult` (aligned, and  panel power,
                               optionally misaligned)                              misaligned
                                                                                   lander
:func:`power_consumption_      :func:`lusee_sim.loads.constant_loads`              power
                                                                                   consumption
figure`
:func:`constant_load_soc_      :class:`lusee_sim.constant_loads.ConstantLoadRun`   SOC
figure`
:func:`runtime_figure`         :class:`lusee_sim.constant_loads.ConstantLoadRun`   runtime vs min
                                                                                   SOC
:func:`trade_figure`           :class:`lusee.trades.TradeResult`                   side fraction,
                                                                                   tilt
:func:`conops_figure`          ConOps time series (:data:`CONOPS_COLUMNS`)         ConOps four
                                                                                   panels
:func:`layout_shading_map`     :class:`~lusee_geom.tables.ShadingTable` and        (new) per-cell
                               :class:`~lusee_geom.layout.Layout`                  shading map
=============================  ==================================================  ================

The numbers a figure draws come from pure functions that tests and notebooks
can call on their own: :func:`hours_from_sunrise`,
:func:`surface_temperature_frame`, :func:`panel_energy_table`,
:func:`power_consumption_table`, :func:`check_conops_series`,
:func:`shading_hours_per_cell` and :func:`sunlight_lost_per_cell`.

Time axes: time series are drawn against UTC (concise date ticks), or, where
the paper does, against hours from the first sunrise of the window (disk
centre on the horizon, from the ephemeris events).
"""

from __future__ import annotations

import os
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import pandas as pd
from lusee_sim.conops import ConOpsLimits
from lusee_sim.instrument import MODE_NAMES, SAFE_MODES
from lusee_sim.shadow_loss import (
    shading_hours_per_cell,
    step_h_of,
    sunlight_lost_per_cell,
)
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from numpy.typing import ArrayLike, NDArray

from lusee_geom.errors import InputError
from lusee_geom.fileio import atomic_path
from lusee_geom.times import utc_vector

if TYPE_CHECKING:
    from lusee_sim.constant_loads import ConstantLoadRun
    from lusee_sim.efficiency import EfficiencyTable
    from lusee_sim.power import PowerResult
    from lusee_sim.temperature import TemperatureTable
    from matplotlib.axes import Axes

    from lusee_geom.layout import Layout
    from lusee_geom.sun import Site
    from lusee_geom.tables import ShadingTable

__all__ = [
    "BUS_FLOOR_SOC",
    "BUS_FLOOR_V",
    "CONOPS_COLUMNS",
    "CONOPS_FLOOR_SOC",
    "CONOPS_MODES",
    "DPI",
    "MODE_COLOURS",
    "SEASON_COLUMNS",
    "caption_line",
    "check_conops_series",
    "conops_figure",
    "constant_load_soc_figure",
    "dominant_occluder_map",
    "hours_from_sunrise",
    "layout_comparison_figure",
    "layout_shading_map",
    "legend_outside",
    "new_figure",
    "panel_energy_table",
    "panel_power_figure",
    "power_consumption_figure",
    "power_consumption_table",
    "runtime_figure",
    "season_figure",
    "shading_hours_per_cell",
    "sun_track_figure",
    "sunlight_lost_per_cell",
    "surface_temperature_figure",
    "surface_temperature_frame",
    "trade_figure",
    "write_png",
]

#: Resolution of the PNG files [dots per inch] (the trades' figures use the same).
DPI = 110

#: The paper's minimum safe battery state (24 V bus) [-].
BUS_FLOOR_SOC = 0.08

#: The paper's minimum safe bus voltage [V].
BUS_FLOOR_V = 24.0

#: The ConOps SOC floor (about 28 V) [-] (the scenario's default ``conops.soc_floor``).
CONOPS_FLOOR_SOC = ConOpsLimits().soc_floor

#: Columns of a ConOps time series, the contract of :func:`conops_figure`.
CONOPS_COLUMNS: tuple[str, ...] = (
    "time_utc",
    "mode",
    "load_W",
    "pv_power_W",
    "soc",
    "bus_voltage_V",
    "stored_GB",
    "enclosure_temperature_C",
    "in_pass",
    "day",
)

#: The ConOps modes, in legend order.
CONOPS_MODES: tuple[str, ...] = MODE_NAMES

#: Colour of each ConOps mode band (safe modes in reds).
MODE_COLOURS: Mapping[str, str] = {
    "Maintenance": "#1f77b4",
    "Transmission": "#2ca02c",
    "Science": "#9467bd",
    "Powersave": "#ff7f0e",
    "SafeSurvival": "#d62728",
    "SafeContact": "#ff9896",
}

_SAFE_MODES = SAFE_MODES
_EXTRA_COLOURS = ("#8c564b", "#e377c2", "#7f7f7f", "#bcbd22", "#17becf")
_PANEL_COLOURS = {"east": "tab:orange", "west": "tab:blue", "top": "tab:green"}
_NIGHT_COLOUR = "0.85"


# --------------------------------------------------------------------------------------
# Figure plumbing
# --------------------------------------------------------------------------------------


def new_figure(figsize: tuple[float, float] = (8.0, 5.0)) -> Figure:
    """A matplotlib figure on its own Agg canvas (no pyplot state), constrained layout.

    Parameters
    ----------
    figsize : (float, float) [in]
        Width and height.
    """
    fig = Figure(figsize=figsize, layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def write_png(fig: Figure, path: str | os.PathLike[str], *, dpi: float = DPI) -> Path:
    """Write a figure to a PNG file atomically (temporary file, then rename).

    Parameters
    ----------
    fig : matplotlib.figure.Figure
    path : path-like
        Target file; parent directories are created. An existing file is
        replaced only once the new one is complete.
    dpi : float [dots per inch]

    Returns
    -------
    pathlib.Path
        ``path``.
    """
    path = Path(path)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=dpi)
    return path


def caption_line(fig: Figure, caption: str | None) -> None:
    """Write the figure's caption line at its foot: the window and the model choices that
    shape it (e.g. :func:`lusee.study.figure_caption`); nothing when ``caption`` is empty.

    Constrained layout keeps room for it (``Figure.supxlabel``), so it never covers data.
    """
    if caption:
        fig.supxlabel(caption, fontsize=7, color="0.3", wrap=True)


def _legend_entries(*axes: Axes) -> tuple[list[Any], list[str]]:
    """The labelled artists of ``axes`` (handles, labels), each label once."""
    handles: list[Any] = []
    labels: list[str] = []
    for ax in axes:
        for h, lab in zip(*ax.get_legend_handles_labels(), strict=True):
            if lab not in labels:
                handles.append(h)
                labels.append(lab)
    return handles, labels


def legend_outside(fig: Figure, *axes: Axes, fontsize: float = 8, **kwargs: Any) -> None:
    """One legend for the labelled artists of ``axes``, outside the axes (right of them).

    Repeated labels are shown once. ``kwargs`` go to ``Figure.legend`` (e.g. ``ncol``).
    """
    handles, labels = _legend_entries(*axes)
    if handles:
        kwargs.setdefault("loc", "outside right upper")
        fig.legend(handles, labels, fontsize=fontsize, **kwargs)


def _require_columns(frame: Any, columns: Sequence[str], source: str) -> pd.DataFrame:
    if not isinstance(frame, pd.DataFrame):
        raise InputError(f"expected a pandas DataFrame, got {type(frame).__name__}", source=source)
    for col in columns:
        if col not in frame.columns:
            have = ", ".join(map(str, frame.columns)) or "nothing"
            raise InputError(
                f"missing column {col!r}; the frame has {have}; expected columns "
                f"{', '.join(columns)}",
                source=source,
                field=col,
            )
    return frame


def _runs(mask: ArrayLike) -> list[tuple[int, int]]:
    """``(start, stop)`` index pairs (stop exclusive) of the True runs of ``mask``."""
    m = np.asarray(mask, dtype=bool)
    if m.size == 0:
        return []
    edges = np.flatnonzero(np.diff(np.concatenate([[0], m.astype(np.int8), [0]])))
    return list(zip(edges[0::2].tolist(), edges[1::2].tolist(), strict=True))


def _span_edges(x: NDArray[Any], start: int, stop: int) -> tuple[Any, Any]:
    """The x range of samples ``start..stop-1``, held until the next sample."""
    return x[start], x[min(stop, len(x) - 1)]


def _shade(ax: Axes, x: NDArray[Any], mask: ArrayLike, label: str | None = None,
           **kwargs: Any) -> None:  # fmt: skip
    """Shade the x ranges where ``mask`` is True (full axes height)."""
    kw = {"color": _NIGHT_COLOUR, "alpha": 0.6, "lw": 0, "zorder": 0, **kwargs}
    for k, (i0, i1) in enumerate(_runs(mask)):
        x0, x1 = _span_edges(x, i0, i1)
        ax.axvspan(x0, x1, label=label if k == 0 else None, **kw)


def _date_axis(ax: Axes) -> None:
    import matplotlib.dates as mdates

    locator = mdates.AutoDateLocator(minticks=4, maxticks=9)
    ax.xaxis.set_major_locator(locator)
    ax.xaxis.set_major_formatter(mdates.ConciseDateFormatter(locator))
    ax.set_xlabel("time [UTC]")


# --------------------------------------------------------------------------------------
# Sun
# --------------------------------------------------------------------------------------


def hours_from_sunrise(
    times: ArrayLike, events: pd.DataFrame | None = None
) -> tuple[NDArray[np.float64], np.datetime64, str]:
    """Hours from the first sunrise of ``events`` (or from the first time).

    Parameters
    ----------
    times : (n_t,) datetime64 (UTC)
    events : pandas.DataFrame, optional
        :meth:`lusee.chain.ModelChain.sun_events` (columns ``event``,
        ``time_utc``). Without a ``sunrise`` row the reference is ``times[0]``.

    Returns
    -------
    hours : (n_t,) float [h]
    reference : numpy.datetime64[ns]
        The time of hour 0.
    label : str
        Axis label naming the reference.
    """
    t = utc_vector(np.asarray(times), "time_utc", "times")
    if events is not None and len(events):
        _require_columns(events, ("event", "time_utc"), "sun events")
        rises = events.loc[events["event"] == "sunrise", "time_utc"]
        if len(rises):
            ref = utc_vector(rises, "time_utc", "sun events")[0]
            label = f"hours from sunrise {np.datetime_as_string(ref, unit='m')} UTC [h]"
            return (t - ref) / np.timedelta64(1, "h"), ref, label
    ref = t[0]
    label = f"hours from {np.datetime_as_string(ref, unit='m')} UTC (no sunrise) [h]"
    return (t - ref) / np.timedelta64(1, "h"), ref, label


def _event_lines(ax: Axes, events: pd.DataFrame | None, ref: np.datetime64) -> None:
    if events is None or not len(events):
        return
    styles = {"sunrise": "-", "sunset": "-", "noon": ":", "first_light": "--",
              "last_light": "--"}  # fmt: skip
    t = utc_vector(events["time_utc"], "time_utc", "sun events")
    for name, ti in zip(events["event"].tolist(), t, strict=True):
        h = (ti - ref) / np.timedelta64(1, "h")
        ax.axvline(h, color="0.4", lw=0.8, ls=styles.get(name, "-."), zorder=1)
        if name in ("sunrise", "noon", "sunset"):
            ax.annotate(name, (h, 1.0), xycoords=("data", "axes fraction"), rotation=90,
                        va="top", ha="right", fontsize=7, color="0.3")  # fmt: skip


def sun_track_figure(
    track: pd.DataFrame,
    events: pd.DataFrame,
    path: str | os.PathLike[str],
    *,
    caption: str | None = None,
) -> Path:
    """The sun's track in the sky and its altitude against hours from sunrise.

    Left: polar sky map seen from above (North up, East right; radius the
    zenith distance, horizon at the rim), the sun above the horizon coloured
    by hours from sunrise. Right: altitude [deg] against hours from sunrise,
    with the events as vertical lines.

    Parameters
    ----------
    track : pandas.DataFrame
        :meth:`lusee.chain.ModelChain.sun_track` (columns ``time_utc``,
        ``sun_alt_deg`` [deg], ``sun_az_deg`` [deg]).
    events : pandas.DataFrame
        :meth:`lusee.chain.ModelChain.sun_events` (``event``, ``time_utc``,
        ``sun_az_deg``); may be empty.
    path : path-like
        PNG file.
    caption : str, optional
        The window and model choices (:func:`caption_line`).

    Returns
    -------
    pathlib.Path

    Raises
    ------
    InputError
        A missing column (named as the field).
    """
    _require_columns(track, ("time_utc", "sun_alt_deg", "sun_az_deg"), "sun track")
    hours, ref, xlabel = hours_from_sunrise(track["time_utc"].to_numpy(), events)
    alt = track["sun_alt_deg"].to_numpy(dtype=float)
    az = track["sun_az_deg"].to_numpy(dtype=float)
    up = alt > -0.3  # centre within about a solar radius of the horizon: part of the disk up

    fig = new_figure((12.0, 5.0))
    ax_sky = fig.add_subplot(1, 2, 1, projection="polar")
    ax_alt = fig.add_subplot(1, 2, 2)
    ax_sky.set_theta_zero_location("N")
    ax_sky.set_theta_direction(-1)  # clockwise: East at the right, as seen from above
    if up.any():
        sc = ax_sky.scatter(np.deg2rad(az[up]), 90.0 - np.clip(alt[up], 0.0, 90.0),
                            c=hours[up], s=6, cmap="plasma")  # fmt: skip
        fig.colorbar(sc, ax=ax_sky, label="hours from sunrise [h]", shrink=0.8, pad=0.1)
    ax_sky.set_rlim(0.0, 90.0)
    ax_sky.set_rticks([0.0, 30.0, 60.0, 90.0])
    ax_sky.set_yticklabels(["90°", "60°", "30°", "0°"], fontsize=7)
    ax_sky.set_rlabel_position(135)
    ax_sky.set_xticks(np.deg2rad([0, 90, 180, 270]), ["N", "E", "S", "W"])
    ax_sky.set_title("Sun track (altitude rings, azimuth from N)", fontsize=10)

    ax_alt.plot(hours, alt, color="tab:orange", lw=1.5, label="sun altitude")
    ax_alt.axhline(0.0, color="k", lw=0.7)
    _event_lines(ax_alt, events, ref)
    ax_alt.set_xlabel(xlabel)
    ax_alt.set_ylabel("solar altitude [deg]")
    ax_alt.set_title("Solar altitude", fontsize=10)
    ax_alt.grid(alpha=0.3)
    legend_outside(fig, ax_alt)
    fig.suptitle("LuSEE-Night site: sun over the window")
    caption_line(fig, caption)
    return write_png(fig, path)


# --------------------------------------------------------------------------------------
# Surface temperature and PV efficiency
# --------------------------------------------------------------------------------------


def surface_temperature_frame(
    times: ArrayLike,
    site: Site | None = None,
    *,
    efficiency: EfficiencyTable | None = None,
    life: str = "bol",
    temperature_table: TemperatureTable | None = None,
) -> pd.DataFrame:
    """Lunar surface (= PV) temperature and the PV thermal efficiency factor over time.

    Parameters
    ----------
    times : (n_t,) datetime64 (UTC)
    site : lusee_geom.sun.Site, optional
        Default: the LuSEE-Night site.
    efficiency : lusee_sim.efficiency.EfficiencyTable, optional
        Default :func:`lusee_sim.efficiency.default_efficiency_table`.
    life : {"bol", "eol"}
    temperature_table : lusee_sim.temperature.TemperatureTable, optional
        A user curve instead of the analytic model.

    Returns
    -------
    pandas.DataFrame
        ``time_utc``, ``hours_from_sunrise_h`` [h], ``sun_up`` (disk fraction
        > 0), ``surface_temperature_K`` [K], ``pv_temperature_C`` [C],
        ``thermal_factor`` [-] (efficiency relative to 28 C,
        :meth:`~lusee_sim.efficiency.EfficiencyTable.thermal_factor`). The
        frame's ``attrs["sunrise_utc"]`` is the hour-0 time.
    """
    from lusee_sim.efficiency import default_efficiency_table
    from lusee_sim.temperature import pv_temperature_K

    from lusee_geom.sun import DEFAULT_SITE, sun_events, sun_position

    site = site or DEFAULT_SITE
    t = utc_vector(np.asarray(times), "time_utc", "times")
    pos = sun_position(t, site)
    temp_K = pv_temperature_K(pos, site, table=temperature_table)
    table = efficiency or default_efficiency_table()
    factor = table.thermal_factor(temp_K - 273.15, life=life)  # type: ignore[arg-type]
    events = sun_events(t[0], t[-1], site) if len(t) > 1 else None
    hours, ref, _ = hours_from_sunrise(t, events)
    frame = pd.DataFrame(
        {
            "time_utc": t,
            "hours_from_sunrise_h": hours,
            "sun_up": pos.disk_fraction > 0,
            "surface_temperature_K": temp_K,
            "pv_temperature_C": temp_K - 273.15,
            "thermal_factor": factor,
        }
    )
    frame.attrs["sunrise_utc"] = np.datetime_as_string(ref, unit="m")
    return frame


def surface_temperature_figure(
    times: ArrayLike,
    site: Site | None,
    path: str | os.PathLike[str],
    *,
    efficiency: EfficiencyTable | None = None,
    life: str = "bol",
    temperature_table: TemperatureTable | None = None,
    caption: str | None = None,
) -> Path:
    """Lunar surface temperature [K] and PV thermal efficiency factor vs hours from sunrise.

    The paper's lunar-temperature figure: the surface temperature (solid
    blue, left axis; analytic Hurley et al. / Diviner stand-in of
    :mod:`lusee_sim.temperature`, or ``temperature_table``) and the resulting PV
    thermal efficiency factor (dashed red, right axis; 1 at 28 C). Night is
    shaded. Parameters as :func:`surface_temperature_frame`, plus ``path``
    (PNG file), and ``caption``: the window and model choices (:func:`caption_line`).

    Returns
    -------
    pathlib.Path
    """
    frame = surface_temperature_frame(
        times, site, efficiency=efficiency, life=life, temperature_table=temperature_table
    )
    h = frame["hours_from_sunrise_h"].to_numpy()
    fig = new_figure((9.0, 5.0))
    ax = fig.subplots()
    _shade(ax, h, ~frame["sun_up"].to_numpy(), label="night (sun below horizon)")
    ax.plot(h, frame["surface_temperature_K"], color="tab:blue", lw=1.6,
            label="lunar surface temperature")  # fmt: skip
    ax.set_xlabel("hours from sunrise [h]")
    ax.set_ylabel("surface temperature [K]", color="tab:blue")
    ax.grid(alpha=0.3)
    ax2 = ax.twinx()
    ax2.plot(h, frame["thermal_factor"], color="tab:red", ls="--", lw=1.4,
             label=f"PV thermal efficiency factor ({life.upper()}, 1 at 28 °C)")  # fmt: skip
    ax2.axhline(1.0, color="tab:red", lw=0.5, alpha=0.5)
    ax2.set_ylabel("PV thermal efficiency factor [-]", color="tab:red")
    legend_outside(fig, ax, ax2)
    ax.set_title(f"Surface temperature and PV efficiency (hour 0 = {frame.attrs['sunrise_utc']}"
                 " UTC)", fontsize=10)  # fmt: skip
    caption_line(fig, caption)
    return write_png(fig, path)


# --------------------------------------------------------------------------------------
# PV power per panel
# --------------------------------------------------------------------------------------


def panel_energy_table(power: PowerResult, misaligned: PowerResult | None = None) -> pd.DataFrame:
    """Energy per panel and in total over the run [Wh], aligned and misaligned.

    Returns
    -------
    pandas.DataFrame
        Index ``panel`` (the panels, then ``total``); columns ``energy_Wh``
        and, with ``misaligned``, ``misaligned_energy_Wh`` and ``change``
        (``misaligned / aligned - 1`` [-], NaN where the aligned energy is 0).
    """
    e = power.energy_Wh()
    frame = pd.DataFrame({"energy_Wh": pd.Series(e, dtype=float)})
    frame.index.name = "panel"
    if misaligned is not None:
        m = pd.Series(misaligned.energy_Wh(), dtype=float)
        frame["misaligned_energy_Wh"] = m.reindex(frame.index)
        with np.errstate(divide="ignore", invalid="ignore"):
            ratio = frame["misaligned_energy_Wh"] / frame["energy_Wh"].where(
                frame["energy_Wh"] > 0
            )
        frame["change"] = ratio - 1.0
    return frame


def _power_x(power: PowerResult, events: pd.DataFrame | None) -> tuple[NDArray[Any], str, bool]:
    if power.index_name != "time_utc":
        return np.asarray(power.index, dtype=float), "step [-]", False
    if events is not None:
        h, _, label = hours_from_sunrise(power.index, events)
        return h, label, False
    return np.asarray(power.index, dtype="datetime64[ns]"), "time [UTC]", True


def panel_power_figure(
    power: PowerResult,
    path: str | os.PathLike[str],
    *,
    misaligned: PowerResult | None = None,
    labels: tuple[str, str] = ("aligned", "misaligned"),
    events: pd.DataFrame | None = None,
    caption: str | None = None,
) -> Path:
    """East, West, Top and total PV power [W] against time, optionally misaligned (dashed).

    Parameters
    ----------
    power : lusee_sim.power.PowerResult
        The aligned run (:meth:`~lusee_sim.power.PowerResult.panels_frame`).
    path : path-like
        PNG file.
    misaligned : lusee_sim.power.PowerResult, optional
        E.g. the worst misalignment (10 deg in each axis), overlaid dashed in
        the same colours.
    labels : (str, str)
        Legend names of the two runs.
    events : pandas.DataFrame, optional
        :meth:`lusee.chain.ModelChain.sun_events`: draws the time axis as
        hours from the first sunrise (else UTC dates).
    caption : str, optional
        The window and model choices (:func:`caption_line`).

    Returns
    -------
    pathlib.Path
    """
    energy = panel_energy_table(power, misaligned)
    fig = new_figure((10.0, 5.5))
    ax = fig.subplots()
    runs = [(power, labels[0], "-")]
    if misaligned is not None:
        runs.append((misaligned, labels[1], "--"))
    xlabel, dates = "", False
    for run, name, ls in runs:
        x, xlabel, dates = _power_x(run, events)
        frame = run.panels_frame()
        for p in run.panels:
            colour = _PANEL_COLOURS.get(p)
            ax.plot(x, frame[f"power_{p}_W"], ls=ls, lw=1.3, color=colour,
                    label=f"{p} ({name})")  # fmt: skip
        ax.plot(x, frame["power_total_W"], ls=ls, lw=1.8, color="k", label=f"total ({name})")
    if dates:
        _date_axis(ax)
    else:
        ax.set_xlabel(xlabel)
    ax.set_ylabel("PV power at the bus [W]")
    ax.grid(alpha=0.3)
    legend_outside(fig, ax)
    total = energy.loc["total", "energy_Wh"]
    title = f"PV power per panel ({power.model} model): {labels[0]} {total / 1e3:.2f} kWh"
    if misaligned is not None:
        title += (f", {labels[1]} {energy.loc['total', 'misaligned_energy_Wh'] / 1e3:.2f} kWh "
                  f"({100 * energy.loc['total', 'change']:+.1f} %)")  # fmt: skip
    ax.set_title(title, fontsize=10)
    caption_line(fig, caption)
    return write_png(fig, path)


# --------------------------------------------------------------------------------------
# Loads
# --------------------------------------------------------------------------------------


def power_consumption_table(loads: Mapping[str, float] | None = None) -> pd.DataFrame:
    """Per-component night and day loads, the margin and the totals [W].

    Parameters
    ----------
    loads : mapping, optional
        :func:`lusee_sim.loads.constant_loads` (``night_load_W``, ``day_load_W``,
        margin included); default ``constant_loads()`` (10 % margin).

    Returns
    -------
    pandas.DataFrame
        Index: the components of :data:`lusee_sim.loads.COMPONENT_POWER_W`, then
        ``margin`` and ``total``; columns ``night_W`` and ``day_W`` (0 for a
        component off in that period). ``margin`` is the total less the sum
        of the components.
    """
    from lusee_sim.loads import COMPONENT_POWER_W, DAY_COMPONENTS, NIGHT_COMPONENTS, constant_loads

    loads = dict(loads) if loads is not None else constant_loads()
    for key in ("night_load_W", "day_load_W"):
        if key not in loads:
            raise InputError("missing key; expected constant_loads() output", field=key)
    rows = {
        c: (p if c in NIGHT_COMPONENTS else 0.0, p if c in DAY_COMPONENTS else 0.0)
        for c, p in COMPONENT_POWER_W.items()
    }
    frame = pd.DataFrame.from_dict(rows, orient="index", columns=["night_W", "day_W"])
    raw = frame.sum()
    frame.loc["margin"] = [loads["night_load_W"] - raw["night_W"],
                           loads["day_load_W"] - raw["day_W"]]  # fmt: skip
    frame.loc["total"] = [loads["night_load_W"], loads["day_load_W"]]
    frame.index.name = "component"
    return frame


def power_consumption_figure(
    path: str | os.PathLike[str],
    loads: Mapping[str, float] | None = None,
    *,
    series: pd.DataFrame | None = None,
    caption: str | None = None,
) -> Path:
    """The instrument's power consumption: stacked component loads, night and day.

    Left: stacked bars of the component powers [W] for night and day, the
    uncertainty margin on top (hatched) and the totals written above. Right
    (with ``series``): the load over the window [W] against UTC.

    Parameters
    ----------
    path : path-like
        PNG file.
    loads : mapping, optional
        :func:`lusee_sim.loads.constant_loads` output (default: 10 % margin).
    series : pandas.DataFrame, optional
        With columns ``time_utc`` and ``load_W``, e.g.
        :attr:`lusee_sim.constant_loads.ConstantLoadRun.series`.
    caption : str, optional
        The window and model choices (:func:`caption_line`).

    Returns
    -------
    pathlib.Path
    """
    table = power_consumption_table(loads)
    fig = new_figure((12.0 if series is not None else 7.5, 5.0))
    axes = fig.subplots(1, 2 if series is not None else 1, squeeze=False)[0]
    ax = axes[0]
    parts = table.drop(index="total")
    pos = np.arange(2)
    bottom = np.zeros(2)
    cmap = _qualitative(len(parts) - 1)
    for k, (name, row) in enumerate(parts.iterrows()):
        vals = row[["night_W", "day_W"]].to_numpy(dtype=float)
        if not vals.any():
            continue
        margin = name == "margin"
        ax.bar(pos, vals, bottom=bottom, width=0.55, label=str(name).replace("_", " "),
               color="white" if margin else cmap[k], edgecolor="k", lw=0.5,
               hatch="//" if margin else None)  # fmt: skip
        bottom += vals
    for x, key in zip(pos, ("night_W", "day_W"), strict=True):
        ax.annotate(f"{table.loc['total', key]:.2f} W", (x, table.loc["total", key]),
                    ha="center", va="bottom", fontsize=9, xytext=(0, 2),
                    textcoords="offset points")  # fmt: skip
    ax.set_xticks(pos, ["night", "day"])
    ax.set_ylabel("power at the bus [W]")
    ax.set_ylim(0, 1.15 * table.loc["total"].max())
    share = table.loc["margin", "night_W"] / (table.loc["total", "night_W"]
                                              - table.loc["margin", "night_W"])  # fmt: skip
    ax.set_title(f"Constant loads per component ({100 * share:.0f} % margin)", fontsize=10)
    legend_outside(fig, ax)
    ax.grid(axis="y", alpha=0.3)
    if series is not None:
        _require_columns(series, ("time_utc", "load_W"), "load series")
        t = utc_vector(series["time_utc"], "time_utc", "load series")
        ax2 = axes[1]
        ax2.step(t, series["load_W"], where="post", color="k", lw=1.3, label="total load")
        ax2.axhline(table.loc["total", "night_W"], color="tab:blue", ls=":", lw=1,
                    label="night load")  # fmt: skip
        ax2.axhline(table.loc["total", "day_W"], color="tab:orange", ls=":", lw=1,
                    label="day load")  # fmt: skip
        _date_axis(ax2)
        ax2.set_ylabel("load at the bus [W]")
        ax2.set_ylim(0, 1.15 * max(float(series["load_W"].max()), table.loc["total"].max()))
        ax2.set_title("Load over the window", fontsize=10)
        legend_outside(fig, ax2, loc="outside right lower")
        ax2.grid(alpha=0.3)
    fig.suptitle("LuSEE-Night power consumption")
    caption_line(fig, caption)
    return write_png(fig, path)


def _qualitative(n: int) -> list[Any]:
    from matplotlib import colormaps

    cmap = colormaps["tab10"]
    return [cmap(i % 10) for i in range(max(n, 1))]


# --------------------------------------------------------------------------------------
# Constant-load SOC and runtime
# --------------------------------------------------------------------------------------


def _floor_lines(ax: Axes, bus_floor_soc: float, conops_floor_soc: float,
                 bus_floor_V: float) -> None:  # fmt: skip
    ax.axhline(
        100 * bus_floor_soc,
        color="tab:red",
        ls="--",
        lw=1,
        label=f"{100 * bus_floor_soc:.0f} % SOC ({bus_floor_V:g} V bus minimum)",
    )
    ax.axhline(100 * conops_floor_soc, color="tab:purple", ls="--", lw=1,
               label=f"{100 * conops_floor_soc:.0f} % SOC (ConOps floor)")  # fmt: skip


def constant_load_soc_figure(
    run: ConstantLoadRun,
    path: str | os.PathLike[str],
    *,
    bus_floor_soc: float = BUS_FLOOR_SOC,
    bus_floor_V: float = BUS_FLOOR_V,
    conops_floor_soc: float = CONOPS_FLOOR_SOC,
    caption: str | None = None,
) -> Path:
    """Battery SOC [%] and bus voltage [V] over the window with constant loads.

    Top: SOC (left axis) and bus voltage (right axis) against UTC, the 8 %
    (24 V) and 30 % floors marked, night (night loads) shaded. Bottom: PV
    power and load [W].

    Parameters
    ----------
    run : lusee_sim.constant_loads.ConstantLoadRun
        Uses ``series`` (``time_utc``, ``soc``, ``bus_voltage_V``,
        ``pv_power_W``, ``load_W``) and ``summary`` (``day_load_W``,
        ``runtime_h_to_min_soc``, ``night_length_h``).
    path : path-like
        PNG file.
    bus_floor_soc, bus_floor_V, conops_floor_soc : float
        The floors drawn [-], [V], [-].
    caption : str, optional
        The window and model choices (:func:`caption_line`).

    Returns
    -------
    pathlib.Path
    """
    s = _require_columns(run.series, ("time_utc", "soc", "bus_voltage_V", "pv_power_W",
                                      "load_W"), "constant-load series")  # fmt: skip
    t = utc_vector(s["time_utc"], "time_utc", "constant-load series")
    load = s["load_W"].to_numpy(dtype=float)
    day_load = run.summary.get("day_load_W")
    night = (~np.isclose(load, float(day_load)) if day_load is not None
             else load <= load.min())  # fmt: skip
    fig = new_figure((11.0, 7.0))
    ax, axp = fig.subplots(2, 1, sharex=True, height_ratios=[2, 1])
    _shade(ax, t, night, label="night (night loads)")
    ax.plot(t, 100 * s["soc"], color="tab:blue", lw=1.6, label="state of charge")
    _floor_lines(ax, bus_floor_soc, conops_floor_soc, bus_floor_V)
    ax.set_ylabel("state of charge [%]", color="tab:blue")
    ax.set_ylim(0, 105)
    ax.grid(alpha=0.3)
    axv = ax.twinx()
    axv.plot(t, s["bus_voltage_V"], color="tab:green", lw=1.0, alpha=0.8, label="bus voltage")
    axv.axhline(bus_floor_V, color="tab:green", ls=":", lw=1, label=f"{bus_floor_V:g} V")
    axv.set_ylabel("bus voltage [V]", color="tab:green")
    summ = run.summary
    title = "Battery SOC with constant loads"
    if summ.get("runtime_h_to_min_soc") is not None and summ.get("night_length_h") is not None:
        title += (f": night {summ['night_length_h']:.0f} h, runtime to "
                  f"{100 * summ.get('min_soc', conops_floor_soc):.0f} % SOC "
                  f"{summ['runtime_h_to_min_soc']:.0f} h")  # fmt: skip
    ax.set_title(title, fontsize=10)

    _shade(axp, t, night)
    axp.plot(t, s["pv_power_W"], color="tab:orange", lw=1.2, label="PV power")
    axp.step(t, load, where="post", color="k", lw=1.2, label="load (10 % margin)")
    axp.set_ylabel("power [W]")
    axp.grid(alpha=0.3)
    legend_outside(fig, ax, axv, axp)
    _date_axis(axp)
    caption_line(fig, caption)
    return write_png(fig, path)


def runtime_figure(
    run: ConstantLoadRun,
    path: str | os.PathLike[str],
    *,
    bus_floor_soc: float = BUS_FLOOR_SOC,
    conops_floor_soc: float = CONOPS_FLOOR_SOC,
    caption: str | None = None,
) -> Path:
    """Night runtime [h] against the minimum SOC, and bus voltage [V] against SOC.

    Blue: runtime from a full battery to the floor at the night load; green:
    loaded bus voltage (solid) and open-circuit voltage (dashed) at that SOC.
    The night length (``run.summary["night_length_h"]``) is a horizontal
    line; the 8 % and 30 % floors are vertical lines.

    Parameters
    ----------
    run : lusee_sim.constant_loads.ConstantLoadRun
        Uses ``runtime_curve`` (``min_soc`` [-], ``runtime_h`` [h],
        ``bus_voltage_V``, ``ocv_V`` [V]) and ``summary["night_length_h"]``.
    path : path-like
        PNG file.
    caption : str, optional
        The window and model choices (:func:`caption_line`).

    Returns
    -------
    pathlib.Path
    """
    c = _require_columns(run.runtime_curve, ("min_soc", "runtime_h", "bus_voltage_V", "ocv_V"),
                         "runtime curve")  # fmt: skip
    x = 100 * c["min_soc"].to_numpy(dtype=float)
    fig = new_figure((9.0, 5.0))
    ax = fig.subplots()
    ax.plot(x, c["runtime_h"], "o-", color="tab:blue", lw=1.6, ms=4,
            label="runtime to the minimum SOC")  # fmt: skip
    night = run.summary.get("night_length_h")
    if night is not None:
        ax.axhline(float(night), color="k", ls="--", lw=1,
                   label=f"night length {float(night):.0f} h")  # fmt: skip
    for soc, colour, name in ((bus_floor_soc, "tab:red", "24 V bus minimum"),
                              (conops_floor_soc, "tab:purple", "ConOps floor")):  # fmt: skip
        ax.axvline(100 * soc, color=colour, ls=":", lw=1, label=f"{100 * soc:.0f} % ({name})")
    ax.set_xlabel("minimum state of charge [%]")
    ax.set_ylabel("runtime at night load [h]", color="tab:blue")
    ax.set_ylim(0, 1.1 * max(float(c["runtime_h"].max()), float(night or 0)))
    ax.grid(alpha=0.3)
    ax2 = ax.twinx()
    ax2.plot(x, c["bus_voltage_V"], "s-", color="tab:green", ms=3, lw=1.2,
             label="bus voltage at that SOC (loaded)")  # fmt: skip
    ax2.plot(x, c["ocv_V"], "--", color="tab:green", lw=1, label="open-circuit voltage")
    ax2.set_ylabel("battery bus voltage [V]", color="tab:green")
    legend_outside(fig, ax, ax2)
    ax.set_title("Night runtime against the minimum SOC", fontsize=10)
    caption_line(fig, caption)
    return write_png(fig, path)


# --------------------------------------------------------------------------------------
# Trades
# --------------------------------------------------------------------------------------


def _plot_sweep(res: Any, ax) -> None:
    ok = res.ok()
    xcol = res.x or "label"
    x = ok[xcol].to_numpy()
    ax.plot(x, ok["energy_day_Wh"], "o-", color="k", label="energy per lunar day")
    ax.set_xlabel(res.info.get("x_label", xcol))  # the trade's axis in words, with units
    base = res.info.get("baseline_x")
    if base is not None and np.isfinite(base):
        ax.axvline(base, color="tab:gray", ls=":", lw=1.2, label=f"baseline (scenario): {base:g}")
    ax.set_ylabel("energy per lunar day [Wh]")
    ax2 = ax.twinx()
    ax2.plot(x, ok["dawn_power_W"], "s--", color="tab:orange", label="dawn (first 24 h)")
    ax2.plot(x, ok["dusk_power_W"], "^--", color="tab:purple", label="dusk (last 24 h)")
    ax2.set_ylabel("mean power [W]")
    legend_outside(ax.figure, ax, ax2, loc="outside left upper")
    sk = res.frame[res.frame["status"] != "ok"]
    if len(sk):
        ax.set_title(f"{len(sk)} case(s) skipped (do not fit)", fontsize=9)
    ax.grid(alpha=0.3)


def _plot_layouts(res: Any, ax) -> None:
    ok = res.ok()
    labels = ok["label"].tolist()
    pos = np.arange(len(labels))
    ax.bar(pos, ok["energy_day_Wh"], color="tab:blue")
    ax.set_xticks(pos, labels, rotation=30, ha="right", fontsize=8)
    ax.set_ylabel("energy per lunar day [Wh]")
    ax2 = ax.twinx()
    ax2.plot(
        pos, 100 * ok["power_shadow_loss"], "o", color="tab:red", label="power lost to shadow"
    )
    ax2.plot(pos, 100 * ok["shadow_loss"], "x", color="k", label="direct sun shadowed")
    ax2.set_ylabel("loss [%]")
    legend_outside(ax.figure, ax, ax2, loc="outside left upper")


def _plot_misalignment(res: Any, ax) -> None:
    f = res.ok()
    for col, c in (("yaw_deg", "tab:blue"), ("pitch_deg", "tab:green"), ("roll_deg", "tab:red")):
        g = f.groupby(col)["decrement"]
        ax.plot(g.max().index, 100 * g.max(), "o-", color=c, label=f"{col}: worst")
        ax.plot(g.mean().index, 100 * g.mean(), ".:", color=c, label=f"{col}: mean")
    ax.axhline(0, color="k", lw=0.5)
    ax.set_xlabel("misalignment [deg]")
    ax.set_ylabel("energy decrement vs aligned [%]")
    worst = 100 * res.info.get("worst_decrement", 0.0)
    ax.set_title(f"worst {res.info.get('worst_case', '')}: {worst:.2f} %", fontsize=9)
    legend_outside(ax.figure, ax, fontsize=7, loc="outside left upper")
    ax.grid(alpha=0.3)


_PLOTTERS: dict[str, Callable[[Any, Any], None]] = {
    "layouts": _plot_layouts,
    "misalignment": _plot_misalignment,
}


def _plot_series(res: Any, ax) -> None:
    h = res.hours_h
    on = np.zeros(len(h), dtype=bool)
    for power in res.series.values():
        on |= power > 0
    for label, power in res.series.items():
        ax.plot(h, power, lw=1.2, label=label)
    if on.any():  # the first lunar day (with a margin of a few steps)
        i0 = int(np.argmax(on))
        off = np.flatnonzero(~on[i0:])
        i1 = i0 + int(off[0]) if off.size else len(h) - 1
        ax.set_xlim(h[max(i0 - 3, 0)], h[min(i1 + 3, len(h) - 1)])
    ax.set_xlabel("time since sunrise [h]")
    ax.set_ylabel("total PV power [W]")
    if len(res.series) <= 12:
        legend_outside(ax.figure, ax, fontsize=7)
    ax.grid(alpha=0.3)


def trade_figure(result: Any, path: str | os.PathLike[str], *, caption: str | None = None) -> Path:
    """A trade study's figure: the metric against the swept parameter, and the power.

    Parameters
    ----------
    result : lusee.trades.TradeResult
        Side fraction, tilt, misalignment, layouts or turntable (``name``,
        ``frame``, ``hours_h``, ``series``, ``info``, ``x``).
    path : path-like
        PNG file.
    caption : str, optional
        The window and model choices (:func:`caption_line`).

    Returns
    -------
    pathlib.Path
    """
    fig = Figure(figsize=(12, 4.8), layout="constrained")
    FigureCanvasAgg(fig)
    ax1, ax2 = fig.subplots(1, 2)
    _PLOTTERS.get(result.name, _plot_sweep)(result, ax1)
    _plot_series(result, ax2)
    fig.suptitle(f"LuSEE-Night trade: {result.name.replace('_', ' ')}")
    caption_line(fig, caption)
    path = Path(path)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=110)
    return path


# --------------------------------------------------------------------------------------
# ConOps
# --------------------------------------------------------------------------------------


def check_conops_series(series: pd.DataFrame, source: str = "ConOps series") -> pd.DataFrame:
    """Check a ConOps time series against :data:`CONOPS_COLUMNS`; a clean copy.

    Parameters
    ----------
    series : pandas.DataFrame
        ``time_utc`` (datetime64, UTC, increasing), ``mode`` (str),
        ``load_W``, ``pv_power_W`` [W], ``soc`` [-], ``bus_voltage_V`` [V],
        ``stored_GB`` [GB], ``enclosure_temperature_C`` [C], ``in_pass`` and
        ``day`` (bool). Other columns are kept.
    source : str
        Named in errors.

    Returns
    -------
    pandas.DataFrame
        ``time_utc`` as naive UTC datetime64[ns], ``mode`` as str, numbers as
        float, flags as bool.

    Raises
    ------
    InputError
        A missing column (the field is the column name), no rows, times not
        that are not UTC times or not increasing, non-numeric values, flags that are not
        boolean.
    """
    _require_columns(series, CONOPS_COLUMNS, source)
    if not len(series):
        raise InputError("no rows", source=source, field="time_utc")
    out = series.copy()
    out["time_utc"] = utc_vector(series["time_utc"], "time_utc", source)
    t = out["time_utc"].to_numpy()
    if len(t) > 1 and not np.all(t[1:] > t[:-1]):
        raise InputError("times must be strictly increasing", source=source, field="time_utc")
    out["mode"] = series["mode"].astype(str)
    for col in ("load_W", "pv_power_W", "soc", "bus_voltage_V", "stored_GB",
                "enclosure_temperature_C"):  # fmt: skip
        try:
            out[col] = pd.to_numeric(series[col], errors="raise").astype(float)
        except (TypeError, ValueError) as exc:
            raise InputError(f"expected numbers: {exc}", source=source, field=col) from None
    for col in ("in_pass", "day"):
        values = series[col]
        if not (pd.api.types.is_bool_dtype(values.dtype)
                or set(pd.unique(values)) <= {0, 1}):  # fmt: skip
            raise InputError("expected booleans (True/False)", source=source, field=col)
        out[col] = values.astype(bool)
    return out


def _mode_colours(modes: Sequence[str]) -> dict[str, str]:
    colours = dict(MODE_COLOURS)
    extra = iter(_EXTRA_COLOURS * (1 + len(modes) // len(_EXTRA_COLOURS)))
    for m in modes:
        if m not in colours:
            colours[m] = next(extra)
    return colours


def _mode_ribbon(ax: Axes, t: NDArray[Any], modes: NDArray[np.str_],
                 colours: Mapping[str, str]) -> None:  # fmt: skip
    """A band at the top of the axes coloured by mode (safe modes also as red lines)."""
    for mode in dict.fromkeys(modes.tolist()):
        for i0, i1 in _runs(modes == mode):
            x0, x1 = _span_edges(t, i0, i1)
            ax.axvspan(x0, x1, ymin=0.94, ymax=1.0, color=colours[mode], lw=0, zorder=3)
            if mode in _SAFE_MODES:
                ax.axvline(t[i0], color=colours[mode], lw=0.8, ls="-", zorder=2)


def conops_figure(
    series: pd.DataFrame,
    path: str | os.PathLike[str],
    *,
    soc_floor: float = CONOPS_FLOOR_SOC,
    ssd_capacity_GB: float | None = 32.0,
    caption: str | None = None,
) -> Path:
    """The paper's four ConOps panels: SOC, power draw, data volume, enclosure temperature.

    a) battery SOC [%] (and bus voltage [V], right axis) with the ConOps
    floor; b) instrument power draw and PV power [W]; c) data stored on the
    SSD [GB] with relay passes marked along the bottom; d) enclosure
    temperature [C]. Night (``day`` False) is shaded in all panels; a band
    along the top of each panel is coloured by mode, and entries into the
    safe modes are vertical red lines.

    Parameters
    ----------
    series : pandas.DataFrame
        The ConOps time series (:data:`CONOPS_COLUMNS`, see
        :func:`check_conops_series`).
    path : path-like
        PNG file.
    soc_floor : float [-]
        The SOC floor drawn in panel a.
    ssd_capacity_GB : float or None [GB]
        SSD capacity line in panel c (None: none).
    caption : str, optional
        The window and model choices (:func:`caption_line`).

    Returns
    -------
    pathlib.Path

    Raises
    ------
    InputError
        See :func:`check_conops_series` (names the missing column).
    """
    from matplotlib.patches import Patch

    s = check_conops_series(series)
    t = s["time_utc"].to_numpy()
    night = ~s["day"].to_numpy()
    modes = s["mode"].to_numpy(dtype=str)
    present = list(dict.fromkeys([*(m for m in CONOPS_MODES if m in set(modes)),
                                  *modes.tolist()]))  # fmt: skip
    colours = _mode_colours(present)

    fig = new_figure((13.0, 8.5))
    (ax_soc, ax_pow), (ax_data, ax_temp) = fig.subplots(2, 2, sharex=True)
    for ax in (ax_soc, ax_pow, ax_data, ax_temp):
        _shade(ax, t, night, label="night")

    ax_soc.plot(t, 100 * s["soc"], color="tab:blue", lw=1.4, label="state of charge")
    ax_soc.axhline(100 * soc_floor, color="tab:purple", ls="--", lw=1,
                   label=f"{100 * soc_floor:.0f} % floor")  # fmt: skip
    ax_soc.set_ylim(0, 112)
    ax_soc.set_ylabel("state of charge [%]", color="tab:blue")
    axv = ax_soc.twinx()
    axv.plot(t, s["bus_voltage_V"], color="tab:green", lw=0.9, alpha=0.8, label="bus voltage")
    v = s["bus_voltage_V"].to_numpy(dtype=float)
    if np.isfinite(v).any():
        lo, hi = float(np.nanmin(v)), float(np.nanmax(v))
        axv.set_ylim(lo - 0.05 * max(hi - lo, 1.0), hi + 0.15 * max(hi - lo, 1.0))
    axv.set_ylabel("bus voltage [V]", color="tab:green")
    ax_soc.set_title("a) battery state of charge", fontsize=10)

    ax_pow.step(t, s["load_W"], where="post", color="k", lw=1.1, label="instrument load")
    ax_pow.plot(t, s["pv_power_W"], color="tab:orange", lw=1.0, label="PV power")
    top = max(float(s["load_W"].max()), float(s["pv_power_W"].max()), 1.0)
    ax_pow.set_ylim(0, 1.15 * top)
    ax_pow.set_ylabel("power [W]")
    ax_pow.set_title("b) power draw", fontsize=10)

    ax_data.plot(t, s["stored_GB"], color="tab:brown", lw=1.3, label="stored data")
    if ssd_capacity_GB is not None:
        ax_data.axhline(ssd_capacity_GB, color="tab:brown", ls=":", lw=1,
                        label=f"SSD {ssd_capacity_GB:g} GB")  # fmt: skip
    passes = s["in_pass"].to_numpy()
    for k, (i0, i1) in enumerate(_runs(passes)):
        x0, x1 = _span_edges(t, i0, i1)
        ax_data.axvspan(x0, x1, ymin=0.0, ymax=0.04, color="tab:cyan", lw=0, zorder=3,
                        label="relay pass" if k == 0 else None)  # fmt: skip
    top = max(float(s["stored_GB"].max()), ssd_capacity_GB or 0.0, 1e-3)
    ax_data.set_ylim(-0.05 * top, 1.15 * top)
    ax_data.set_ylabel("data stored [GB]")
    ax_data.set_title("c) data storage volume", fontsize=10)

    temp = s["enclosure_temperature_C"]
    ax_temp.plot(t, temp, color="tab:red", lw=1.3, label="enclosure")
    lo, hi = float(temp.min()), float(temp.max())
    pad = max(hi - lo, 1.0)
    ax_temp.set_ylim(lo - 0.1 * pad, hi + 0.2 * pad)
    ax_temp.set_ylabel("enclosure temperature [°C]")
    legend_outside(fig, ax_soc, axv, ax_pow, ax_data, ax_temp, fontsize=7)
    ax_temp.set_title("d) enclosure internal temperature", fontsize=10)

    for ax in (ax_soc, ax_pow, ax_data, ax_temp):
        _mode_ribbon(ax, t, modes, colours)
        ax.grid(alpha=0.3)
    for ax in (ax_data, ax_temp):
        _date_axis(ax)
    handles = [Patch(color=colours[m], label=m) for m in present]
    handles.append(Patch(color=_NIGHT_COLOUR, label="night"))
    fig.legend(handles=handles, loc="outside right lower", fontsize=8,
               title="mode (band along\nthe top of each panel)", title_fontsize=8)  # fmt: skip
    hours = step_h_of(t, "time_utc", None) * len(t)
    safe = int(np.isin(modes, _SAFE_MODES).sum())
    fig.suptitle(f"LuSEE-Night ConOps over {hours:.0f} h"
                 + (f" ({safe} step(s) in safe modes)" if safe else ""))  # fmt: skip
    caption_line(fig, caption)
    return write_png(fig, path)


# --------------------------------------------------------------------------------------
# Per-cell shading map
# --------------------------------------------------------------------------------------


_AXIS_NAMES = (("x", "East", "West"), ("y", "North", "South"), ("z", "up", "down"))


def _axis_label(vec: NDArray[np.float64]) -> str:
    i = int(np.argmax(np.abs(vec)))
    name, pos, neg = _AXIS_NAMES[i]
    if abs(vec[i]) < 0.99:
        return f"in-plane coordinate (~{'' if vec[i] > 0 else '-'}{name}) [m]"
    return f"{name} (toward {pos}) [m]" if vec[i] > 0 else f"-{name} (toward {neg}) [m]"


def _panel_basis(normals: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """In-plane (right, up) unit vectors of a panel seen from its sun side.

    A face seen from outside with +z up (side panels), or from above with
    North up (a panel facing up).
    """
    n = normals.mean(axis=0)
    n = n / np.linalg.norm(n)
    ref = np.array([0.0, 0.0, 1.0]) if abs(n[2]) < 0.9 else np.array([0.0, 1.0, 0.0])
    right = np.cross(-n, ref)
    right /= np.linalg.norm(right)
    return right, np.cross(n, right)


def _panel_frames(layout: Layout) -> list[tuple[str, Any, Any, Any, Any]]:
    """Per panel, West to East (by the x component of the panel's mean normal): its name,
    cell indices, cell rectangles in its plane ``(k, 4, 2)`` [m] and its (right, up)
    unit vectors (:func:`_panel_basis`)."""
    panels = sorted(layout.panels, key=lambda p: float(layout.normal[layout.panel == p, 0].mean()))
    frames = []
    for p in panels:
        sel = np.flatnonzero(layout.panel == p)
        right, up = _panel_basis(layout.normal[sel])
        corners = layout.corners_m[sel]
        verts = np.stack([corners @ right, corners @ up], axis=-1)  # (k, 4, 2)
        frames.append((str(p), sel, verts, right, up))
    return frames


def _draw_cells(
    ax: Axes,
    verts: Any,
    values: Any,
    cmap: Any,
    norm: Any,
    right: Any,
    up: Any,
    *,
    facecolors: Any = None,
) -> None:
    """The cells of one panel as coloured rectangles on ``ax``, axes in metres:
    ``values`` through ``cmap`` and ``norm``, or fixed ``facecolors`` (then
    ``values``, ``cmap`` and ``norm`` are None)."""
    from matplotlib.collections import PolyCollection

    colours = {"facecolors": facecolors} if facecolors is not None else {
        "array": values, "cmap": cmap, "norm": norm}  # fmt: skip
    ax.add_collection(PolyCollection(verts, edgecolors="k", linewidths=0.4, **colours))
    ax.autoscale_view()
    ax.set_aspect("equal")
    ax.margins(0.04)
    ax.set_xlabel(_axis_label(right), fontsize=8)
    ax.set_ylabel(_axis_label(up), fontsize=8)
    ax.tick_params(labelsize=7)


def layout_shading_map(
    table: ShadingTable,
    layout: Layout,
    path: str | os.PathLike[str],
    *,
    power: PowerResult | None = None,
    step_h: float | None = None,
    lit_tol: float = 0.0,
    caption: str | None = None,
) -> Path:
    """Map of the layout in its panel planes: hours shaded and sunlight lost per cell.

    One column of axes per panel (ordered West to East by the panel normal),
    each panel drawn in its own plane as seen from its sun side (side faces
    from outside with up at the top, the top face from above with North up);
    every cell is drawn as its rectangle. Top row: hours shaded
    (:func:`shading_hours_per_cell`); bottom row: sunlight lost to shadow
    [Wh] (:func:`sunlight_lost_per_cell`). One colour scale per row, shared by
    the panels.

    Parameters
    ----------
    table : lusee_geom.tables.ShadingTable
    layout : lusee_geom.layout.Layout
    path : path-like
        PNG file.
    power : lusee_sim.power.PowerResult, optional
        Passed to :func:`sunlight_lost_per_cell`.
    step_h : float, optional [h]
    lit_tol : float [-]
        Passed to :func:`shading_hours_per_cell`.
    caption : str, optional
        The window and model choices (:func:`caption_line`).

    Returns
    -------
    pathlib.Path
    """
    from matplotlib import colormaps
    from matplotlib.cm import ScalarMappable
    from matplotlib.colors import Normalize

    hours = shading_hours_per_cell(table, layout, step_h=step_h, lit_tol=lit_tol)
    energy = sunlight_lost_per_cell(table, layout, power=power, step_h=step_h)
    frames = _panel_frames(layout)
    widths = [max(float(np.ptp(v[..., 0])), 0.05) for _, _, v, _, _ in frames]
    rows = (
        (hours["shaded_h"].to_numpy(), "hours shaded while facing the sun [h]", "YlOrRd"),
        (energy["lost_Wh"].to_numpy(), "sunlight lost to shadow [Wh]", "PuRd"),
    )
    fig = new_figure((4.0 + 3.6 * sum(widths) / max(widths), 7.5))
    axes = fig.subplots(2, len(frames), squeeze=False, width_ratios=widths)
    for r, (values, label, cmap_name) in enumerate(rows):
        norm = Normalize(0.0, max(float(values.max()), 1e-9))
        cmap = colormaps[cmap_name]
        for c, (p, sel, verts, right, up) in enumerate(frames):
            ax = axes[r, c]
            _draw_cells(ax, verts, values[sel], cmap, norm, right, up)
            total = values[sel].sum() if r == 1 else values[sel].max()
            stat = f"{total:.1f} Wh lost" if r == 1 else f"max {total:.1f} h"
            ax.set_title(f"{p} ({len(sel)} cells): {stat}", fontsize=9)
        fig.colorbar(ScalarMappable(norm=norm, cmap=cmap), ax=list(axes[r]), label=label,
                     shrink=0.9)  # fmt: skip
    step = step_h_of(table.index, table.index_name, step_h)
    fig.suptitle(f"Shading per cell over {table.n_steps} steps of {step:g} h "
                 f"({table.metadata.get('method', '?')} shadows)")  # fmt: skip
    caption_line(fig, caption)
    return write_png(fig, path)


def layout_comparison_figure(
    layouts: Mapping[str, Layout],
    cells: Mapping[str, pd.DataFrame],
    path: str | os.PathLike[str],
    *,
    footprints: Mapping[str, Mapping[str, Sequence[tuple[str, Any]]]] | None = None,
    flags: Mapping[str, str] | None = None,
    caption: str | None = None,
) -> Path:
    """Layouts side by side: the sunlight blocked on every cell, one colour scale for all.

    One row per layout, one column per panel name (West to East); each panel drawn in
    its plane as :func:`layout_shading_map` draws it, cells coloured by the fraction of
    their sunlight that shadows block (``lost_fraction`` of
    :func:`lusee_sim.shadow_loss.sunlight_lost_per_cell`), the occluders' footprints on the
    panel plane (``lusee.compare.part_footprints``) as grey outlines over them.

    Parameters
    ----------
    layouts : mapping of str to lusee_geom.layout.Layout
    cells : mapping of str to pandas.DataFrame
        Layout -> per-cell ``cell_id``, ``lost_fraction`` [-].
    path : path-like
    footprints : mapping, optional
        Layout -> panel -> list of ``(part name, (k, 3) [m])`` outlines on its plane.
    flags : mapping of str to str, optional
        Layout -> a flag shown in its row title.
    caption : str, optional
        :func:`caption_line`.

    Returns
    -------
    pathlib.Path
    """
    from matplotlib import colormaps
    from matplotlib.cm import ScalarMappable
    from matplotlib.colors import Normalize

    frames = {name: {f[0]: f for f in _panel_frames(lay)} for name, lay in layouts.items()}
    order: dict[str, float] = {}
    for lay in layouts.values():
        for p in lay.panels:
            order.setdefault(str(p), float(lay.normal[lay.panel == p, 0].mean()))
    panels = sorted(order, key=order.get)
    values = {
        name: cells[name].set_index("cell_id").loc[np.asarray(lay.cell_id), "lost_fraction"]
        .to_numpy(dtype=float)
        for name, lay in layouts.items()
    }  # fmt: skip
    vmax = max([float(v.max()) for v in values.values() if v.size] + [1e-9])
    norm, cmap = Normalize(0.0, vmax), colormaps["PuRd"]
    fig = new_figure((3.2 * len(panels) + 1.5, 2.9 * len(layouts) + 0.8))
    axes = fig.subplots(len(layouts), len(panels), squeeze=False)
    for r, name in enumerate(layouts):
        for c, p in enumerate(panels):
            ax = axes[r, c]
            if p not in frames[name]:
                ax.set_axis_off()
                ax.set_title(f"{name}: no {p} panel", fontsize=9)
                continue
            _, sel, verts, right, up = frames[name][p]
            _draw_cells(ax, verts, values[name][sel], cmap, norm, right, up)
            x0, x1 = ax.get_xlim()
            y0, y1 = ax.get_ylim()
            for _part, ring in (footprints or {}).get(name, {}).get(p, []):
                xy = np.stack([ring @ right, ring @ up], axis=-1)
                xy = np.vstack([xy, xy[:1]])
                ax.plot(xy[:, 0], xy[:, 1], color="0.35", lw=0.7, ls="--")
            ax.set_xlim(x0, x1)
            ax.set_ylim(y0, y1)
            mean = float(values[name][sel].mean()) if sel.size else 0.0
            flag = " (flagged)" if flags and name in flags and c == 0 else ""
            ax.set_title(f"{name}{flag}: {p}, mean {mean:.1%}", fontsize=9)
    fig.colorbar(ScalarMappable(norm=norm, cmap=cmap), ax=axes.ravel().tolist(),
                 label="sunlight blocked per cell [-] (one scale for all layouts)",
                 shrink=0.8)  # fmt: skip
    fig.suptitle("Layouts compared: sunlight blocked per cell; dashed: occluders projected "
                 "on each panel plane", fontsize=10)  # fmt: skip
    notes = "; ".join(f"{k}: {v}" for k, v in (flags or {}).items())
    caption_line(fig, "; ".join(x for x in (caption, notes) if x))
    return write_png(fig, path)


def dominant_occluder_map(
    layout: Layout,
    shares: pd.DataFrame,
    path: str | os.PathLike[str],
    *,
    caption: str | None = None,
) -> Path:
    """The cells of each panel coloured by the occluder that blocks the most of their
    sunlight (its share, ``lusee.chain.ModelChain.occluder_shares``); unshaded cells grey.

    Parameters
    ----------
    layout : lusee_geom.layout.Layout
    shares : pandas.DataFrame
        Per cell and occluder: ``cell_id``, ``occluder``, ``share_Wh`` [Wh],
        ``incident_Wh`` [Wh].
    path : path-like
    caption : str, optional
        :func:`caption_line`.

    Returns
    -------
    pathlib.Path
    """
    from matplotlib.patches import Patch

    _require_columns(shares, ("cell_id", "occluder", "share_Wh", "incident_Wh"), "shares")
    wide = shares.pivot_table(index="cell_id", columns="occluder", values="share_Wh",
                              aggfunc="sum").reindex(np.asarray(layout.cell_id))  # fmt: skip
    wide = wide.fillna(0.0)
    top = wide.idxmax(axis=1).where(wide.max(axis=1) > 0, "")
    frac = wide.max(axis=1) / (
        shares.groupby("cell_id")["incident_Wh"].first().reindex(wide.index).replace(0, np.inf)
    )
    names = [o for o in wide.columns if (top == o).any()]
    colours = dict(zip(names, _qualitative(len(names))[: len(names)], strict=True))
    frames = _panel_frames(layout)
    widths = [max(float(np.ptp(v[..., 0])), 0.05) for _, _, v, _, _ in frames]
    fig = new_figure((3.0 + 3.6 * sum(widths) / max(widths), 4.2))
    axes = fig.subplots(1, len(frames), squeeze=False, width_ratios=widths)[0]
    for ax, (p, sel, verts, right, up) in zip(axes, frames, strict=True):
        face = [colours.get(top.iloc[i], "0.9") for i in sel]
        _draw_cells(ax, verts, None, None, None, right, up, facecolors=face)
        worst = float(frac.iloc[sel].max()) if sel.size else 0.0
        ax.set_title(f"{p}: largest single share {worst:.1%}", fontsize=9)
    handles = [Patch(facecolor=colours[n], edgecolor="k", label=n) for n in names]
    handles.append(Patch(facecolor="0.9", edgecolor="k", label="not shaded"))
    fig.legend(handles=handles, loc="outside right upper", fontsize=8,
               title="shades it most")  # fmt: skip
    fig.suptitle("The part that blocks the most sunlight on each cell", fontsize=10)
    caption_line(fig, caption)
    return write_png(fig, path)


# --------------------------------------------------------------------------------------
# A year of lunations
# --------------------------------------------------------------------------------------


def year_figure(
    lunations: pd.DataFrame, path: str | os.PathLike[str], *, caption: str | None = None
) -> Path:
    """Energy per lunar day (BOL and EOL) and night length over a year of lunations.

    Parameters
    ----------
    lunations : pandas.DataFrame
        :meth:`lusee.chain.ModelChain.power_year`'s frame (``lunation``,
        ``sunrise_utc``, ``energy_total_Wh``, ``energy_total_eol_Wh``, ``night_h``).
    path : path-like
        PNG file.
    caption : str, optional
        The caption line (:func:`caption_line`).

    Returns
    -------
    pathlib.Path
    """
    cols = ("lunation", "sunrise_utc", "energy_total_Wh", "energy_total_eol_Wh", "night_h")
    f = _require_columns(lunations, cols, "year of lunations")
    if f.empty:
        raise InputError("no lunations to draw", source="year of lunations", field="lunation")
    fig = new_figure((10.0, 5.0))
    ax = fig.subplots()
    x = pd.to_datetime(f["sunrise_utc"]).to_numpy()
    e = f["energy_total_Wh"].to_numpy(dtype=float) / 1e3
    eol = f["energy_total_eol_Wh"].to_numpy(dtype=float) / 1e3
    ax.plot(x, e, "o-", color="tab:blue", label="energy per lunar day, BOL")
    ax.plot(x, eol, "s--", color="tab:purple", label="energy per lunar day, EOL")
    i = int(np.argmin(e))
    ax.annotate(
        f"worst: lunation {int(f['lunation'].iloc[i])}, {e[i]:.2f} kWh",
        (x[i], e[i]),
        xytext=(0, -28),
        textcoords="offset points",
        ha="center",
        arrowprops={"arrowstyle": "->"},
    )
    ax.set_ylabel("PV energy per lunar day [kWh]")
    ax.set_xlabel("sunrise (UTC)")
    ax2 = ax.twinx()
    ax2.plot(x, f["night_h"].to_numpy(dtype=float), "^:", color="tab:gray", label="night length")
    ax2.set_ylabel("night length [h]", color="tab:gray")
    _legend_right(ax, ax2, pad=0.08)
    ax.grid(alpha=0.3)
    ax.set_title("LuSEE-Night: every lunation of the year")
    caption_line(fig, caption)
    return write_png(fig, path)


#: Columns of the seasonal view that :func:`season_figure` draws.
SEASON_COLUMNS: tuple[str, ...] = (
    "cycle",
    "start_utc",
    "day_pass_h",
    "night_pass_h",
    "data_produced_GB",
    "data_returned_GB",
    "stored_end_GB",
    "night_science_h",
    "dawn_soc",
    "min_night_battery_temperature_C",
)


def _legend_right(ax: Axes, *more: Axes, pad: float = 0.01) -> None:
    """One legend for ``ax`` (and its twins ``more``) just right of the axes, never over
    the data; ``pad`` [axes fraction] clears a twin's right-hand labels."""
    handles, labels = _legend_entries(ax, *more)
    if handles:
        ax.legend(
            handles, labels, fontsize=7, loc="upper left", bbox_to_anchor=(1.0 + pad, 1.0),
            borderaxespad=0.0,
        )  # fmt: skip


def season_figure(
    seasons: pd.DataFrame,
    path: str | os.PathLike[str],
    *,
    target_dawn_soc: float | None = None,
    battery_min_C: float | None = None,
    caption: str | None = None,
) -> Path:
    """The year by lunation: relay, data, science and dawn SOC, battery temperature.

    a) relay pass hours by day and by night [h]; b) data produced, returned
    and on the SSD at the next sunrise [GB]; c) night science hours [h] and the
    dawn SOC [%] (right axis) with its target; d) the lowest battery
    temperature at night [C] with its minimum.

    Parameters
    ----------
    seasons : pandas.DataFrame
        :func:`lusee_sim.conops.seasonal_view` (:data:`SEASON_COLUMNS`).
    path : path-like
        PNG file.
    target_dawn_soc : float [-], optional
    battery_min_C : float [C], optional
    caption : str, optional
        The caption line (:func:`caption_line`).
    """
    s = _require_columns(seasons, SEASON_COLUMNS, "seasonal view")
    if len(s) == 0:
        raise InputError("expected at least one lunation", source="seasonal view")
    x = s["cycle"].to_numpy()
    labels = [f"{c}\n{str(t)[:7]}" for c, t in zip(x, s["start_utc"], strict=True)]
    fig = new_figure((10.0, 8.0))
    axes = fig.subplots(4, 1, sharex=True)
    w = 0.4
    a = axes[0]
    a.bar(x - w / 2, s["day_pass_h"], w, label="by day", color="#e6a700")
    a.bar(x + w / 2, s["night_pass_h"], w, label="by night", color="#35478c")
    a.set_ylabel("relay in view [h]")
    a.set_title("a) Lunar Pathfinder pass hours per lunar day and night", fontsize=10)
    _legend_right(a)
    b = axes[1]
    b.bar(x - w / 2, s["data_produced_GB"], w, label="produced", color="#999999")
    b.bar(x + w / 2, s["data_returned_GB"], w, label="returned", color="#2a9d8f")
    b.plot(x, s["stored_end_GB"], "o-", color="#c0392b", label="on the SSD at the next sunrise")
    b.set_ylabel("data [GB]")
    b.set_title("b) data per lunation", fontsize=10)
    _legend_right(b)
    c = axes[2]
    c.bar(x, s["night_science_h"], 0.6, color="#6c5ce7", label="night science")
    c.set_ylabel("night science [h]")
    c2 = c.twinx()
    c2.plot(x, 100 * s["dawn_soc"], "s-", color="#222222", label="dawn SOC")
    if target_dawn_soc is not None:
        c2.axhline(100 * target_dawn_soc, color="#c0392b", ls="--", lw=1, label="target")
    c2.set_ylabel("dawn SOC [%]")
    c.set_title("c) night science hours and the SOC at the next dawn", fontsize=10)
    _legend_right(c, c2, pad=0.09)
    d = axes[3]
    d.plot(x, s["min_night_battery_temperature_C"], "o-", color="#0984e3")
    if battery_min_C is not None:
        d.axhline(battery_min_C, color="#c0392b", ls="--", lw=1, label="battery minimum")
        _legend_right(d)
    d.set_ylabel("battery min at night [°C]")
    d.set_title("d) the lowest battery temperature at night", fontsize=10)
    d.set_xticks(x, labels, fontsize=7)
    d.set_xlabel("lunation (cycle, month of its sunrise)")
    for ax in axes:
        ax.grid(alpha=0.3)
    fig.suptitle("LuSEE-Night: the year by lunation")
    caption_line(fig, caption)
    return write_png(fig, path)
