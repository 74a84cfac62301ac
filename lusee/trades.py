"""Trade studies: side-panel fraction and tilt, lander misalignment, top layouts, turntable.

Each trade is one call, ``xxx_trade(scenario, <grid>, executor=None, ...)``,
returning a :class:`TradeResult` with ``.frame`` (one row per case),
``.plot(path)`` (PNG), ``.summary()`` (dict) and ``.save(out_dir)`` (table,
PNG and summary JSON). Cases run on an executor from :mod:`lusee.executors`
(``None`` runs them serially here; a kind name such as ``"local"`` makes one
and closes it afterwards). A case is a pure function of its scenario, so the
serial, local and Dask executors give bit-identical numbers.

Time step
---------
Trades override the scenario's ``time.step`` with ``step`` (default
:data:`DEFAULT_STEP` = ``"1h"``; pass ``step=None`` to keep the scenario's).
Energies use the rectangle rule ``sum(P) x step``.

Metrics (per case, from the total PV power ``P(t)`` after the whole model
chain of :func:`lusee_sim.power.run_power`)
------------------------------------------------------------------------
The scenario's window is split into lunar days by the ephemeris
(:func:`lusee_geom.sun.lunar_days`, disk centre rise and set); the window
must hold at least one complete day.

* ``energy_day_Wh``: energy of a lunar day, ``sum P dt`` from 12 h before
  sunrise to 12 h after sunset (so the partial disk at the limb counts), the
  mean over the complete days of the window.
* ``dawn_power_W`` / ``dusk_power_W``: the mean of ``P`` over the samples in
  the first 24 h after sunrise, ``[rise, rise + 24 h)``, and in the last 24 h
  before sunset, ``(set - 24 h, set]`` (mean over days). ``dawn_energy_Wh``
  and ``dusk_energy_Wh`` are the same windows' energies.
* ``peak_power_W`` and ``peak_from_noon_h``: the maximum of ``P`` and its
  time from local noon [h] (from the ephemeris; midpoint of rise and set if
  no noon event), refined by a parabola through the three samples around the
  maximum (first day). ``centroid_from_noon_h``: the energy-weighted mean
  time from noon [h], a steadier measure of where the day's power sits.
  Positive means later (toward nightfall).
* ``window_energy_Wh``: energy over the whole window.

The summary's ``preferred_case`` is the case with the most ``energy_day_Wh``
among those whose ``dawn_power_W`` and ``dusk_power_W`` both reach
``preferred_min_power_W`` (the scenario's day load at the bus: the side panels
exist to carry the instrument through dawn and dusk); ``max_energy_case``
ignores dawn and dusk.

* ``shadow_loss``: fraction of the direct-sun energy (``cos_i x A x disk / r^2``)
  lost to shadow, all cells (``shadow_loss_top`` for the top panel); and
  ``power_shadow_loss``: ``1 - E / E_unshaded``, the electrical energy lost
  against the same run with every cell fully lit (bypass-diode effects show
  here).

Misalignment by lookup table
----------------------------
The lit fraction depends only on the body-frame sun direction, so
:func:`misalignment_trade` with ``method="lut"`` builds one
:class:`~lusee_geom.lut.ShadingLUT` for the scenario's layout and turntable
angle (about 8 s) and, for every attitude, turns the ephemeris sun (computed
once) into the body frame, interpolates the lit fraction, takes
``cos_incidence = max(0, n . s)`` exactly from the layout normals and the
disk fraction and distance from the ephemeris. Each attitude then costs the
power model only (about 0.1 s at a 2 h step with the electrical model, 10 ms
with the simple one) instead of exact shadows (about 2 s). Accuracy against
``method="exact"`` on the default scenario, 2 h step (see
``tests/test_trades.py``): energy per lunar day low by 0.01 to 0.052 % at
the aligned case and the 8 corners (+-10, +-10, +-10) deg, decrement within
0.034 percentage points (the tests allow 0.1 % and 0.1 points).

The table is cached across runs (:func:`lusee_geom.lut.cached_lut_for_assembly`)
and sent to each worker once (``Executor.map(..., broadcast=lut)``); the
default ``engine="batched"`` runs blocks of attitudes through the models in
one call each (docs/sweep.md, with measured times; ``bench/sweep.py``). The
string MPP of the electrical model is about 80 % of the cost
(``pv.model = "simple"`` is about 10 times cheaper).
Scripts that use the ``local`` executor must guard their entry point with
``if __name__ == "__main__":`` (spawned workers re-import the main module).

Peak time
---------
With vertical side panels the total power of this instrument has two humps
(East panels in the morning, West in the afternoon, a dip at noon), so the
time of the maximum can jump by about 190 h from one hump to the other for a
few watts of change; ``centroid_shift_h`` is the robust measure of the
shift of the power toward dawn (negative) or nightfall (positive).
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from lusee_sim.power import DAY_MARGIN_H  # a lunar day's energy window, defined once

from lusee_geom.errors import InputError
from lusee_geom.fileio import jsonable

__all__ = [
    "DEFAULT_STEP",
    "TradeResult",
    "day_metrics",
    "layouts_trade",
    "misalignment_trade",
    "side_fraction_trade",
    "tilt_trade",
    "turntable_trade",
]

#: Default time step of the trades (overrides the scenario's ``time.step``).
DEFAULT_STEP = "1h"

#: Length of the dawn and dusk windows [h].
DAWN_DUSK_H = 24.0

_METRIC_COLUMNS = (
    "energy_day_Wh",
    "dawn_power_W",
    "dusk_power_W",
    "dawn_energy_Wh",
    "dusk_energy_Wh",
    "peak_power_W",
    "peak_from_noon_h",
    "centroid_from_noon_h",
    "window_energy_Wh",
)


# --------------------------------------------------------------------------------------
# Result
# --------------------------------------------------------------------------------------


@dataclass
class TradeResult:
    """The result of one trade study.

    Attributes
    ----------
    name : str
        ``side_fraction``, ``tilt``, ``misalignment``, ``layouts`` or ``turntable``.
    frame : pandas.DataFrame
        One row per case: the case parameters, ``label``, ``status``
        (``ok`` or ``skipped``), ``reason`` and the metrics of the module
        docstring (NaN for skipped cases).
    hours_h : (n_t,) float
        Time axis of ``series`` [h since the first sunrise].
    series : dict of str to (n_t,) float
        Total PV power [W] of each case, by label (every case, or for the
        misalignment trade the aligned and the worst).
    info : dict
        Trade-level facts (step, executor, timings, parameters), merged into
        :meth:`summary`.
    """

    name: str
    frame: pd.DataFrame
    hours_h: np.ndarray
    series: dict[str, np.ndarray] = field(default_factory=dict)
    info: dict[str, Any] = field(default_factory=dict)
    x: str | None = None

    def ok(self) -> pd.DataFrame:
        """The rows that ran (``status == "ok"``)."""
        return self.frame[self.frame["status"] == "ok"]

    def summary(self) -> dict[str, Any]:
        """Plain-JSON summary: counts, the trade's headline numbers and ``info``."""
        ok = self.ok()
        out: dict[str, Any] = {
            "trade": self.name,
            "n_cases": len(self.frame),
            "n_skipped": int((self.frame["status"] != "ok").sum()),
        }
        if len(ok):
            best = ok.loc[ok["energy_day_Wh"].idxmax()]
            out["max_energy_day_Wh"] = float(best["energy_day_Wh"])
            out["max_energy_case"] = str(best["label"])
        floor = self.info.get("min_dawn_dusk_power_W")
        if floor is not None and len(ok) and {"dawn_power_W", "dusk_power_W"} <= set(ok):
            fit = ok[(ok["dawn_power_W"] >= floor) & (ok["dusk_power_W"] >= floor)]
            out["preferred_min_power_W"] = float(floor)
            out["preferred_case"] = None
            if len(fit):
                pick = fit.loc[fit["energy_day_Wh"].idxmax()]
                out["preferred_case"] = str(pick["label"])
                out["preferred_energy_day_Wh"] = float(pick["energy_day_Wh"])
        skipped = self.frame[self.frame["status"] != "ok"]
        if len(skipped):
            out["skipped"] = {str(r.label): str(r.reason) for r in skipped.itertuples()}
        out.update(jsonable(self.info))
        return out

    def write_table(self, path: str | Path) -> Path:
        """Write :attr:`frame` as CSV or Parquet (by extension), atomically."""
        from lusee_geom.fileio import write_table

        return write_table(self.frame, path, field="trade table")

    def plot(self, path: str | Path) -> Path:
        """Draw the trade's figure to a PNG (:func:`lusee_viz.figures.trade_figure`)."""
        from lusee_viz.figures import trade_figure

        return trade_figure(self, path)

    def save(self, out_dir: str | Path, table_suffix: str = ".csv") -> dict[str, Path]:
        """Write ``<name>.csv`` (or Parquet), ``<name>.png`` and ``<name>_summary.json``."""
        from lusee_geom.fileio import write_text_atomic

        out_dir = Path(out_dir)
        table = self.write_table(out_dir / f"{self.name}{table_suffix}")
        png = self.plot(out_dir / f"{self.name}.png")
        summary = out_dir / f"{self.name}_summary.json"
        write_text_atomic(summary, json.dumps(self.summary(), indent=2) + "\n")
        return {"table": table, "plot": png, "summary": summary}


# --------------------------------------------------------------------------------------
# Metrics
# --------------------------------------------------------------------------------------


def _hours(t: np.ndarray, t0: np.datetime64) -> np.ndarray:
    return (t.astype("datetime64[ns]") - np.datetime64(t0, "ns")) / np.timedelta64(3600, "s")


def day_metrics(
    index: np.ndarray, total_power_W: np.ndarray, step_h: float, days: pd.DataFrame
) -> dict[str, float]:
    """Per-case metrics of the total power (see the module docstring).

    Parameters
    ----------
    index : (n_t,) datetime64[ns]
    total_power_W : (n_t,) float [W]
    step_h : float [h]
    days : pandas.DataFrame
        :func:`lusee_geom.sun.lunar_days` of the window (at least one row).
    """
    p = np.asarray(total_power_W, dtype=float)
    t = np.asarray(index).astype("datetime64[ns]")
    e_day, dawn_p, dusk_p, dawn_e, dusk_e = [], [], [], [], []
    peak = {}
    for k, day in enumerate(days.itertuples()):
        h_rise = _hours(t, day.sunrise_utc)
        h_set = _hours(t, day.sunset_utc)
        in_day = (h_rise >= -DAY_MARGIN_H) & (h_set <= DAY_MARGIN_H)
        dawn = (h_rise >= 0) & (h_rise < DAWN_DUSK_H)
        dusk = (h_set <= 0) & (h_set > -DAWN_DUSK_H)
        e_day.append(p[in_day].sum() * step_h)
        dawn_p.append(p[dawn].mean() if dawn.any() else math.nan)
        dusk_p.append(p[dusk].mean() if dusk.any() else math.nan)
        dawn_e.append(p[dawn].sum() * step_h)
        dusk_e.append(p[dusk].sum() * step_h)
        if k == 0:
            noon = day.noon_utc
            if pd.isna(noon):
                noon = day.sunrise_utc + (day.sunset_utc - day.sunrise_utc) / 2
            h_noon = _hours(t, np.datetime64(noon, "ns"))
            pd_ = np.where(in_day, p, 0.0)
            i = int(np.argmax(pd_))
            t_peak, p_peak = float(h_noon[i]), float(pd_[i])
            if 0 < i < len(p) - 1:
                y0, y1, y2 = pd_[i - 1], pd_[i], pd_[i + 1]
                den = y0 - 2 * y1 + y2
                if den < 0:
                    d = 0.5 * (y0 - y2) / den
                    t_peak = float(h_noon[i] + d * step_h)
                    p_peak = float(y1 - 0.25 * (y0 - y2) * d)
            w = pd_.sum()
            peak = {
                "peak_power_W": p_peak,
                "peak_from_noon_h": t_peak,
                "centroid_from_noon_h": float((pd_ * h_noon).sum() / w) if w > 0 else math.nan,
            }
    return {
        "energy_day_Wh": float(np.mean(e_day)),
        "dawn_power_W": float(np.mean(dawn_p)),
        "dusk_power_W": float(np.mean(dusk_p)),
        "dawn_energy_Wh": float(np.mean(dawn_e)),
        "dusk_energy_Wh": float(np.mean(dusk_e)),
        **peak,
        "window_energy_Wh": float(p.sum() * step_h),
    }


def _panel_day_energies(
    index: np.ndarray, panels: Sequence[str], panel_power_W: np.ndarray, step_h: float, days
) -> dict[str, float]:
    """``energy_day_<panel>_Wh``: each panel's energy per lunar day (the window and the
    mean over days of :func:`day_metrics`); ``panel_power_W`` is ``(n_t, n_panels)``."""
    t = np.asarray(index).astype("datetime64[ns]")
    p = np.asarray(panel_power_W, dtype=float)
    e = np.zeros(p.shape[1])
    for day in days.itertuples():
        in_day = (_hours(t, day.sunrise_utc) >= -DAY_MARGIN_H) & (
            _hours(t, day.sunset_utc) <= DAY_MARGIN_H
        )
        e += p[in_day].sum(axis=0) * step_h
    e /= len(days)
    return {f"energy_day_{name}_Wh": float(v) for name, v in zip(panels, e, strict=True)}


def _shadow_losses(table, layout) -> dict[str, float]:
    """Sunlight blocked in total and on the top panel (:mod:`lusee_sim.shadow_loss`)."""
    from lusee_sim.shadow_loss import sunlight_lost_fraction

    return {
        "shadow_loss": sunlight_lost_fraction(table, layout, by="all")["all"],
        "shadow_loss_top": sunlight_lost_fraction(table, layout).get("top", 0.0),
    }


# --------------------------------------------------------------------------------------
# Cases (module-level, picklable: they run in worker processes)
# --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class _Case:
    """One exact-shading case: a scenario and the PV variants to run on its table."""

    label: str
    params: dict[str, Any]
    scenario: Any
    days: pd.DataFrame
    variants: tuple[tuple[str, dict[str, Any]], ...] = (("", {}),)
    unshaded: bool = False


def _power_rows(chain, case: _Case) -> list[tuple[dict[str, Any], np.ndarray]]:
    """One row per PV variant of ``case`` on the chain's shading table."""
    losses = _shadow_losses(chain.shading, chain.layout)
    out = []
    for vlabel, pv in case.variants:
        c = chain.with_pv(pv, source="trade variant") if pv else chain
        res = c.power
        row = {**case.params, **day_metrics(res.index, res.total_power_W, res.step_h, case.days)}
        row.update(
            _panel_day_energies(res.index, res.panels, res.panel_power_W, res.step_h, case.days)
        )
        row.update(losses)
        if case.unshaded:
            full = c.unshaded().power
            e_full = float(full.total_power_W.sum())
            e = float(res.total_power_W.sum())
            row["power_shadow_loss"] = 1.0 - e / e_full if e_full > 0 else 0.0
        label = f"{case.label} {vlabel}".strip()
        row["label"] = label
        out.append((row, res.total_power_W))
    return out


def _run_exact_case(case: _Case) -> list[tuple[dict[str, Any], np.ndarray]]:
    """Exact shadows (cached) plus the power model, for every PV variant of a case."""
    from lusee.chain import ModelChain

    return _power_rows(ModelChain(case.scenario), case)


@dataclass(frozen=True)
class _LutChunk:
    """Attitudes evaluated through a body-frame LUT (one task of the misalignment trade)."""

    label: str
    scenario: Any
    days: pd.DataFrame
    lut: Any  # None when the executor sends the table to each worker once
    index: np.ndarray
    sun_enu: np.ndarray
    disk_fraction: np.ndarray
    distance_au: np.ndarray
    temperature_C: np.ndarray | None
    attitudes: tuple[tuple[float, float, float], ...]
    surface_temperature_K: np.ndarray | None = None


def _lut_lit_cos(lut, layout, sun_body: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Lit fraction (interpolated in ``lut``) and exact ``cos_incidence`` for body-frame
    sun directions ``(n, 3)`` (normalised here): ``cos = max(0, n . s)``, 0 at or below
    ``COS_MIN`` as in the exact engine, and no light on a cell the sun is behind."""
    from lusee_geom.shading import COS_MIN

    if not np.array_equal(np.asarray(lut.cell_id), np.asarray(layout.cell_id)):
        raise InputError("the lookup table was built for another layout", field="lut")
    s = sun_body / np.linalg.norm(sun_body, axis=1, keepdims=True)
    lit = lut.lit_fraction_at(s)
    cos = s @ np.asarray(layout.normal).T
    cos = np.where(cos > COS_MIN, np.minimum(cos, 1.0), 0.0)
    return np.where(cos > 0, lit, 0.0), cos


def lut_shading_table(lut, layout, index, sun_enu, disk_fraction, distance_au, attitude):
    """A :class:`~lusee_geom.tables.ShadingTable` for one attitude from a body-frame LUT.

    ``lit_fraction`` is interpolated in ``lut``; ``cos_incidence`` is
    ``max(0, n . s)`` from the layout normals (0 at or below ``COS_MIN``, as
    in the exact engine); ``disk_fraction`` and ``distance_au`` are the
    ephemeris's. ``attitude`` is ``(yaw_deg, pitch_deg, roll_deg)``.
    """
    from lusee_geom.frames import az_el_from_vector, body_from_enu
    from lusee_geom.tables import ShadingTable

    yaw, pitch, roll = attitude
    s = body_from_enu(sun_enu, yaw, pitch, roll)
    s = s / np.linalg.norm(s, axis=1, keepdims=True)
    lit, cos = _lut_lit_cos(lut, layout, s)
    az, el = az_el_from_vector(s)
    return ShadingTable(
        index_name="time_utc",
        index=index,
        cell_id=np.asarray(layout.cell_id),
        panel=np.asarray(layout.panel),
        string_id=np.asarray(layout.string_id),
        lit_fraction=lit,
        cos_incidence=cos,
        disk_fraction=disk_fraction,
        sun_az_deg=az,
        sun_el_deg=el,
        distance_au=distance_au,
        metadata={
            "method": "lut",
            "yaw_deg": f"{yaw:g}",
            "pitch_deg": f"{pitch:g}",
            "roll_deg": f"{roll:g}",
        },
    )


def _worker_stamp(lut) -> list[Any]:
    """Which process ran a task and which copy of the table it used (transfer counting)."""
    import os

    return [os.getpid(), id(lut)]


def _run_lut_chunk(chunk: _LutChunk, lut=None) -> dict[str, Any]:
    """The reference path: one :class:`~lusee.chain.ModelChain` per attitude."""
    from lusee.chain import ModelChain

    lut = chunk.lut if lut is None else lut
    layout = chunk.scenario.layout()
    out = []
    for yaw, pitch, roll in chunk.attitudes:
        table = lut_shading_table(
            lut,
            layout,
            chunk.index,
            chunk.sun_enu,
            chunk.disk_fraction,
            chunk.distance_au,
            (yaw, pitch, roll),
        )
        case = _Case(
            label=_att_label(yaw, pitch, roll),
            params={"yaw_deg": yaw, "pitch_deg": pitch, "roll_deg": roll},
            scenario=chunk.scenario,
            days=chunk.days,
        )
        tilted = chunk.scenario.with_overrides(
            {"attitude.yaw_deg": yaw, "attitude.pitch_deg": pitch, "attitude.roll_deg": roll},
            source="trade attitude",
        )  # the attitude also tilts the panel normals of the panel temperature model
        chain = ModelChain.from_shading(tilted, table, layout=layout)
        chain.results.pv_temperature_C = chunk.temperature_C  # None: per attitude
        out.extend(_power_rows(chain, case))
    return {"rows": out, "worker": _worker_stamp(lut)}


def _stacked_shadow_losses(lit, cos, beam, area_m2, top) -> tuple[np.ndarray, np.ndarray]:
    """:func:`lusee_sim.shadow_loss.sunlight_lost_fraction` (all cells, top cells) of every
    attitude at once: ``lit, cos`` (B, n_day, n_cells), ``beam`` (n_day,) the unshaded
    normal-incidence irradiance ``S (1 au / r)^2 x disk``."""
    e0 = beam[None, :, None] * np.clip(cos, 0.0, 1.0) * area_m2  # (B, n_day, n_cells)
    incident = e0.sum(axis=1)  # (B, n_cells)
    lost = ((1.0 - lit) * e0).sum(axis=1)

    def frac(sel):
        inc, lo = incident[:, sel].sum(axis=1), lost[:, sel].sum(axis=1)
        return np.where(inc > 0, lo / np.where(inc > 0, inc, 1.0), 0.0)

    return frac(slice(None)), frac(top) if top.any() else np.zeros(len(lit))


def _run_lut_batch(chunk: _LutChunk, lut=None) -> dict[str, Any]:
    """Every attitude of ``chunk`` through the model chain's models at once.

    The same models as :func:`_run_lut_chunk` (LUT lit fraction and exact
    incidence, :func:`lusee_sim.power.cell_irradiance_W_m2`, the panel energy balance
    :func:`lusee_sim.panel_thermal.cell_temperature_C`, :func:`lusee_sim.power.run_power`
    with its string MPP), evaluated for all attitudes in one call each: the
    sun-up steps of every attitude are stacked into one step-indexed table, the
    panels of every attitude into one temperature run (panel ``p`` of attitude
    ``k`` is the node ``p#k``; the integrator's substep count is then the
    largest over the batch, a difference of at most a few mK), and night steps
    (no sun above the horizon: no power) are not evaluated.
    """
    from lusee_sim.panel_thermal import cell_temperature_C
    from lusee_sim.power import beam_irradiance_W_m2, cell_irradiance_W_m2, run_power
    from lusee_sim.shadow_loss import step_h_of

    from lusee.params import pv_config
    from lusee_geom.frames import az_el_from_vector, body_from_enu, enu_from_body
    from lusee_geom.tables import ShadingTable

    lut = chunk.lut if lut is None else lut
    level = chunk.scenario
    layout = level.layout()
    config = pv_config(level)
    atts = chunk.attitudes
    n_b, n_t, n_c = len(atts), len(chunk.index), layout.n_cells
    day = np.asarray(chunk.disk_fraction) > 0.0
    n_d = int(day.sum())
    sun_day = np.asarray(chunk.sun_enu)[day]
    s = np.stack([body_from_enu(sun_day, *a) for a in atts])  # (B, n_day, 3)
    s = s / np.linalg.norm(s, axis=2, keepdims=True)
    lit, cos = _lut_lit_cos(lut, layout, s.reshape(-1, 3))
    az, el = az_el_from_vector(s.reshape(-1, 3))
    table = ShadingTable(
        index_name="step",
        index=np.arange(n_b * n_d),
        cell_id=np.asarray(layout.cell_id),
        panel=np.asarray(layout.panel),
        string_id=np.asarray(layout.string_id),
        lit_fraction=lit,
        cos_incidence=cos,
        disk_fraction=np.tile(np.asarray(chunk.disk_fraction)[day], n_b),
        sun_az_deg=az,
        sun_el_deg=el,
        distance_au=np.tile(np.asarray(chunk.distance_au)[day], n_b),
        metadata={"method": "lut"},
    )
    irr = cell_irradiance_W_m2(table, config)  # (B n_day, n_cells)
    if chunk.temperature_C is None:
        # the panel energy balance of every attitude in one run: node p#k
        full = np.zeros((n_t, n_b, n_c))
        full[day] = irr.reshape(n_b, n_d, n_c).transpose(1, 0, 2)
        names = np.asarray(layout.panel).astype(str)
        elev = []
        for a in atts:
            normal_enu = np.asarray(layout.normal) @ enu_from_body(*a).T
            elev.append(np.degrees(np.arcsin(np.clip(normal_enu[:, 2], -1, 1))))
        temp_all = cell_temperature_C(
            chunk.index,
            full.reshape(n_t, n_b * n_c),
            np.concatenate([np.char.add(names, f"#{k}") for k in range(n_b)]),
            np.concatenate(elev),
            chunk.surface_temperature_K,
            area_m2=np.tile(np.asarray(layout.area_m2), n_b),
            back={f"{p}#{k}": v for k in range(n_b) for p, v in config.panel_back.items()},
        )
        temp = temp_all.reshape(n_t, n_b, n_c)[day].transpose(1, 0, 2).reshape(-1, n_c)
    else:
        t0 = np.asarray(chunk.temperature_C, dtype=float)
        t0 = np.broadcast_to(t0[:, None] if t0.ndim == 1 else t0, (n_t, n_c))[day]
        temp = np.tile(t0, (n_b, 1))
    res = run_power(table, layout, config, temperature_C=temp)
    power = np.zeros((n_b, n_t))
    power[:, day] = res.total_power_W.reshape(n_b, n_d)
    panel_power = np.zeros((n_b, n_t, len(res.panels)))
    panel_power[:, day] = res.panel_power_W.reshape(n_b, n_d, -1)
    step_h = step_h_of(chunk.index, "time_utc")
    loss, loss_top = _stacked_shadow_losses(
        lit.reshape(n_b, n_d, n_c),
        cos.reshape(n_b, n_d, n_c),
        beam_irradiance_W_m2(table)[:n_d],
        np.asarray(layout.area_m2),
        np.asarray(layout.panel) == "top",
    )
    out = []
    for k, (yaw, pitch, roll) in enumerate(atts):
        row = {
            "yaw_deg": yaw,
            "pitch_deg": pitch,
            "roll_deg": roll,
            **day_metrics(chunk.index, power[k], step_h, chunk.days),
            **_panel_day_energies(chunk.index, res.panels, panel_power[k], step_h, chunk.days),
            "shadow_loss": float(loss[k]),
            "shadow_loss_top": float(loss_top[k]),
            "label": _att_label(yaw, pitch, roll),
        }
        out.append((row, power[k]))
    return {"rows": out, "worker": _worker_stamp(lut)}


def _att_label(yaw: float, pitch: float, roll: float) -> str:
    return f"y{yaw:+g} p{pitch:+g} r{roll:+g}"


# --------------------------------------------------------------------------------------
# Driver
# --------------------------------------------------------------------------------------


def _base(scenario, step: str | None):
    sc = scenario if step is None else scenario.with_overrides({"time.step": step}, "trade")
    return sc


def _lunar_days(scenario) -> pd.DataFrame:
    from lusee_geom.sun import lunar_days

    days = lunar_days(scenario["time.start"], scenario["time.stop"], scenario.site())
    if days.empty:
        raise InputError(
            f"the window {scenario['time.start']} to {scenario['time.stop']} holds no complete "
            "lunar day (sunrise followed by sunset); a trade needs at least one",
            field="time.stop",
        )
    return days


class _use_executor:
    """``None`` -> serial, a kind name -> a fresh executor (closed after), else as given."""

    def __init__(self, executor: Any) -> None:
        self.given = executor
        self.owned = None

    def __enter__(self):
        from lusee.executors import get_executor

        if self.given is None:
            self.owned = get_executor("serial")
        elif isinstance(self.given, str):
            self.owned = get_executor(self.given)  # type: ignore[arg-type]
        return self.owned or self.given

    def __exit__(self, *exc: object) -> None:
        if self.owned is not None:
            self.owned.close()


def _feasible(scenario, overrides: Mapping[str, Any]) -> tuple[Any | None, str]:
    """The scenario with ``overrides``, or None and the reason its layout cannot be built."""
    try:
        sc = scenario.with_overrides(dict(overrides), source="trade case")
        sc.layout()
    except InputError as exc:
        return None, str(exc)
    return sc, ""


def _run(
    name: str,
    cases: Sequence[tuple[str, dict[str, Any], dict[str, Any]]],
    scenario,
    executor,
    *,
    step: str | None,
    variants: tuple[tuple[str, dict[str, Any]], ...] = (("", {}),),
    unshaded: bool = False,
    x: str | None = None,
    info: Mapping[str, Any] | None = None,
) -> TradeResult:
    """Run exact-shading cases ``(label, params, overrides)`` and assemble the result."""
    t0 = time.perf_counter()
    base = _base(scenario, step)
    days = _lunar_days(base)
    tasks, rows_by_case = [], []
    for label, params, overrides in cases:
        sc, reason = _feasible(base, overrides)
        if sc is None:
            for vlabel, _ in variants:
                rows_by_case.append(
                    [{**params, "label": f"{label} {vlabel}".strip(), "reason": reason}]
                )
            continue
        rows_by_case.append(len(tasks))
        tasks.append(_Case(label, dict(params), sc, days, variants, unshaded))
    with _use_executor(executor) as ex:
        results = ex.map(_run_exact_case, tasks)
        kind = getattr(ex, "kind", type(ex).__name__)
    rows, series = [], {}
    for entry in rows_by_case:
        if isinstance(entry, int):
            for row, power in results[entry]:
                rows.append({**row, "status": "ok", "reason": ""})
                series[row["label"]] = np.asarray(power)
        else:
            rows.extend({**r, "status": "skipped"} for r in entry)
    frame = _frame(rows, cases, variants)
    times = base.times()
    hours = _hours(times, days["sunrise_utc"].iloc[0])
    from lusee_sim.loads import constant_loads

    loads = constant_loads(base["loads.margin"], base["loads.component_power_W"])
    meta = {
        "min_dawn_dusk_power_W": loads["day_load_W"],
        "step": base["time.step"],
        "executor": kind,
        "elapsed_s": round(time.perf_counter() - t0, 3),
        "n_lunar_days": len(days),
        "pv_model": base["pv.model"],
        **(info or {}),
    }
    return TradeResult(name, frame, hours, series, meta, x)


def _frame(rows: list[dict[str, Any]], cases, variants) -> pd.DataFrame:
    param_cols = list(dict.fromkeys(k for _, p, _ in cases for k in p)) if cases else []
    cols = [
        "label",
        *param_cols,
        "status",
        "reason",
        *_METRIC_COLUMNS,
        "shadow_loss",
        "shadow_loss_top",
        "power_shadow_loss",
    ]
    frame = pd.DataFrame(rows)
    for c in cols:
        if c not in frame:
            frame[c] = np.nan
    extra = [c for c in frame.columns if c not in cols]
    frame = frame[cols + extra]
    if frame["power_shadow_loss"].isna().all():
        frame = frame.drop(columns="power_shadow_loss")
    return frame.reset_index(drop=True)


def _layout_params(scenario) -> dict[str, Any]:
    """The scenario's generator parameters when it uses the default generator."""
    if scenario["layout.file"] or scenario["layout.generator"] != "default":
        return {}
    return dict(scenario["layout.params"])


def _generated_layout_params(scenario, trade: str, what: str) -> dict[str, Any]:
    """The scenario's ``default``-generator parameters, or a clear refusal: a trade that
    regenerates the layout cannot vary a layout file or another generator's layout."""
    if scenario["layout.file"]:
        raise InputError(
            f"the {trade} trade varies {what} of the default layout generator, so it cannot "
            f"apply to the layout file {scenario['layout.file']!r} the scenario names; run it "
            'on a scenario without layout.file (layout.generator = "default"), or compare '
            "layout files with the layouts trade",
            source=scenario.source_label,
            field="layout.file",
        )
    if scenario["layout.generator"] != "default":
        raise InputError(
            f"the {trade} trade varies {what} of the default layout generator, not of the "
            f"{scenario['layout.generator']!r} generator the scenario names",
            source=scenario.source_label,
            field="layout.generator",
        )
    return dict(scenario["layout.params"])


def _side_fraction_of(layout) -> float:
    """Share of the PV area on the East and West panels [-]."""
    area = np.asarray(layout.area_m2, dtype=float)
    side = np.isin(np.asarray(layout.panel).astype(str), ("east", "west"))
    return float(area[side].sum() / area.sum())


def _side_tilt_of(layout) -> float:
    """The side panels' tilt from horizontal [deg] (90 = vertical), from their normals."""
    side = np.isin(np.asarray(layout.panel).astype(str), ("east", "west"))
    if not side.any():
        return math.nan
    z = np.clip(np.asarray(layout.normal, dtype=float)[side, 2], -1.0, 1.0)
    return float(90.0 - np.degrees(np.arcsin(z)).mean())


# --------------------------------------------------------------------------------------
# Trades
# --------------------------------------------------------------------------------------


def side_fraction_trade(
    scenario,
    fractions: Iterable[float] = tuple(i / 10 for i in range(11)),  # 0.3, not 0.30000000000000004
    executor=None,
    *,
    step: str | None = DEFAULT_STEP,
    out_dir: str | Path | None = None,
) -> TradeResult:
    """Fraction of a fixed total PV area on the East and West faces (paper Fig. EW area, left).

    Every case is the scenario's layout (the ``default`` generator with the
    scenario's ``layout.params``: ``top``, ``side_panel_tilt_deg``,
    ``total_area_m2``) with ``side_fraction = f``. A scenario with a layout
    file or another generator is refused (:class:`InputError`): this trade
    regenerates the layout. Fractions whose top area does not fit are
    ``skipped`` with the generator's reason (for the border top, f below about
    0.125 at 0.626 m2). The summary's ``baseline_x`` is the scenario's own
    fraction.
    """
    keep = _generated_layout_params(scenario, "side-fraction", "side_fraction")
    keep.pop("side_fraction", None)
    cases = []
    for f in fractions:
        f = float(f)
        params = {**keep, "side_fraction": f}
        cases.append((f"f={f:g}", {"side_fraction": f}, {"layout.params": params}))
    info = {
        "x_label": "share of the PV area on the East and West panels [-]",
        "baseline_x": _side_fraction_of(scenario.layout()),
    }
    res = _run("side_fraction", cases, scenario, executor, step=step, x="side_fraction", info=info)
    return _finish(res, out_dir)


def tilt_trade(
    scenario,
    tilts_deg: Iterable[float] = tuple(np.linspace(0.0, 90.0, 10)),
    executor=None,
    *,
    step: str | None = DEFAULT_STEP,
    out_dir: str | Path | None = None,
) -> TradeResult:
    """Side-panel tilt from horizontal, PV convention: 90 deg vertical, 0 lying flat.

    Every case is the scenario's layout (the ``default`` generator with the
    scenario's other ``layout.params``; team areas when no ``side_fraction``
    is set) with ``side_panel_tilt_deg = t``; the frame's axis is
    ``side_panel_tilt_deg``. A scenario with a layout file or another
    generator is refused (:class:`InputError`). The summary's ``baseline_x``
    is the scenario's own tilt.
    """
    from lusee.scenario import SIDE_TILT_KEY

    keep = _generated_layout_params(scenario, "tilt", SIDE_TILT_KEY)
    keep.pop(SIDE_TILT_KEY, None)
    cases = []
    for t in tilts_deg:
        t = float(t)
        params = {**keep, SIDE_TILT_KEY: t}
        cases.append((f"tilt={t:g}", {SIDE_TILT_KEY: t}, {"layout.params": params}))
    info = {
        "x_label": "side-panel tilt from horizontal [deg] (90 = vertical)",
        "baseline_x": _side_tilt_of(scenario.layout()),
    }
    res = _run("tilt", cases, scenario, executor, step=step, x=SIDE_TILT_KEY, info=info)
    return _finish(res, out_dir)


def turntable_trade(
    scenario,
    angles_deg: Iterable[float] = tuple(np.arange(0, 91, 15)),
    executor=None,
    *,
    step: str | None = DEFAULT_STEP,
    out_dir: str | Path | None = None,
) -> TradeResult:
    """Turntable angle (right-hand about body +z): shadow loss and energy."""
    cases = [
        (f"turntable={a:g}", {"turntable_deg": float(a)}, {"assembly.turntable_deg": float(a)})
        for a in angles_deg
    ]
    info = {
        "x_label": "turntable angle about the body z axis [deg]",
        "baseline_x": float(scenario["assembly.turntable_deg"]),
    }
    res = _run("turntable", cases, scenario, executor, step=step, x="turntable_deg", info=info)
    return _finish(res, out_dir)


#: Bypass-diode variants of :func:`layouts_trade`.
BYPASS_VARIANTS = (
    ("bypass=per-cell", {"pv.string.bypass_diodes": "per-cell"}),
    ("bypass=none", {"pv.string.bypass_diodes": "none"}),
)


def layouts_trade(
    scenario,
    layouts: Mapping[str, Any] | None = None,
    executor=None,
    *,
    step: str | None = DEFAULT_STEP,
    out_dir: str | Path | None = None,
) -> TradeResult:
    """Top-layout candidates, each with a bypass diode per cell and with none.

    Parameters
    ----------
    layouts : mapping of label to spec, optional
        A spec is a top pattern of
        :data:`lusee_geom.layout_generators.TOP_PATTERNS` (``"border"``,
        ``"stripes"``: the default generator with that top and the scenario's
        other generator parameters), a path to a layout CSV (``layout.file``),
        or a mapping of scenario overrides. Default: every top pattern.

    The frame has two rows per layout (``bypass_diodes`` per-cell and none)
    with ``shadow_loss`` (geometric, direct-sun energy lost to shadow) and
    ``power_shadow_loss`` (electrical energy lost against the same layout
    fully lit: this is where bypass diodes matter).
    """
    from lusee_geom.layout_generators import TOP_PATTERNS

    layouts = {name: name for name in TOP_PATTERNS} if layouts is None else layouts
    keep = _layout_params(scenario)
    cases = []
    for label, spec in layouts.items():
        if isinstance(spec, Mapping):
            overrides = dict(spec)
        elif str(spec) in TOP_PATTERNS:
            overrides = {
                "layout.file": "",
                "layout.generator": "default",
                "layout.params": {**keep, "top": str(spec)},
            }
        else:
            overrides = {"layout.file": str(Path(spec).expanduser().resolve())}
        cases.append((str(label), {"layout": str(label)}, overrides))
    res = _run(
        "layouts",
        cases,
        scenario,
        executor,
        step=step,
        variants=BYPASS_VARIANTS,
        unshaded=True,
    )
    f = res.frame
    f.insert(2, "bypass_diodes", f["label"].str.rsplit("=", n=1).str[-1])
    return _finish(res, out_dir)


def _axis(values: Iterable[float] | float, name: str) -> list[float]:
    vals = [float(values)] if np.isscalar(values) else [float(v) for v in values]
    for v in vals:
        if not math.isfinite(v) or abs(v) > 90.0:
            raise InputError(f"expected angles in [-90, 90] deg, got {v!r}", field=name)
    return vals


def misalignment_trade(
    scenario,
    yaw_deg: Iterable[float] = (-10.0, 0.0, 10.0),
    pitch_deg: Iterable[float] = (-10.0, 0.0, 10.0),
    roll_deg: Iterable[float] = (-10.0, 0.0, 10.0),
    executor=None,
    *,
    method: str = "lut",
    lut=None,
    step: str | None = DEFAULT_STEP,
    chunks: int | None = None,
    keep_series: bool = False,
    engine: str = "batched",
    batch_size: int | None = None,
    progress: bool = False,
    out_dir: str | Path | None = None,
) -> TradeResult:
    """Lander misalignment: energy decrement against the aligned lander, over a yaw x pitch x
    roll grid (offsets added to the scenario's attitude, which should be zero).

    Parameters
    ----------
    yaw_deg, pitch_deg, roll_deg : float or sequence of float [deg]
        Grid axes (e.g. ``np.linspace(-10, 10, 21)`` each for the 21^3 sweep).
        The aligned case (0, 0, 0) is always run (added if not on the grid).
    method : {"lut", "exact"}
        ``"lut"``: one body-frame lookup table, interpolated per attitude
        (see the module docstring); ``"exact"``: exact shadows per attitude.
    lut : ShadingLUT, optional
        A prebuilt table for the scenario's layout and turntable angle
        (``method="lut"``); otherwise read from the result cache or built and
        stored there (:func:`lusee_geom.lut.cached_lut_for_assembly`; the
        summary says which, ``lut_cache_hit``).
    engine : {"batched", "per-attitude"}
        ``"batched"`` (default): blocks of ``batch_size`` attitudes (default
        :data:`BATCH_ATTITUDES`) in grid order, each through the chain's
        models in one call per model (see :func:`_run_lut_batch`); the
        numbers do not depend on the executor or its workers, and agree with
        ``"per-attitude"`` (one :class:`~lusee.chain.ModelChain` per attitude,
        the reference) to about 1e-7 in energy (the panel temperature
        integrator's substeps are shared within a block).
    chunks : int, optional
        ``"per-attitude"`` only: tasks the sweep is split into (default about
        4 per worker, at most one per attitude).
    progress : bool
        A progress bar over the tasks on stderr.
    keep_series : bool
        Keep the power series of every case (default: aligned and worst only).

    The frame adds ``decrement`` (``1 - E_day / E_day(aligned)``),
    ``decrement_<panel>`` (the same for each panel's ``energy_day_<panel>_Wh``),
    ``peak_shift_h`` and ``centroid_shift_h`` (against aligned; positive is
    toward nightfall). The summary covers the whole grid: the worst
    orientation in total (``worst_case``), ``grid`` (its axes and the min,
    median, 95th percentile and max decrement over every attitude) and
    ``worst_by_panel`` (for each panel its worst and best attitude and
    decrement, and the median).
    """
    if method not in ("lut", "exact"):
        raise InputError(f"expected one of lut, exact, got {method!r}", field="method")
    att0 = scenario.attitude()
    grid = [
        (y, p, r)
        for y in _axis(yaw_deg, "yaw_deg")
        for p in _axis(pitch_deg, "pitch_deg")
        for r in _axis(roll_deg, "roll_deg")
    ]
    if (0.0, 0.0, 0.0) not in grid:
        grid.insert(0, (0.0, 0.0, 0.0))

    def absolute(a):
        return (
            a[0] + att0["yaw_deg"],
            a[1] + att0["pitch_deg"],
            a[2] + att0["roll_deg"],
        )

    t0 = time.perf_counter()
    if method == "exact":
        cases = [
            (
                _att_label(*a),
                {"yaw_deg": a[0], "pitch_deg": a[1], "roll_deg": a[2]},
                dict(zip(("attitude.yaw_deg", "attitude.pitch_deg", "attitude.roll_deg"),
                         absolute(a), strict=True)),
            )
            for a in grid
        ]  # fmt: skip
        res = _run("misalignment", cases, scenario, executor, step=step)
        res.info["method"] = "exact"
    else:
        res = _misalignment_lut(
            scenario, grid, absolute, executor, lut, step, chunks, engine, progress, batch_size
        )
    res.info["elapsed_s"] = round(time.perf_counter() - t0, 3)
    _add_decrement(res, keep_series)
    return _finish(res, out_dir)


#: Engines of the LUT misalignment sweep (see :func:`misalignment_trade`).
LUT_ENGINES = ("batched", "per-attitude")

#: Attitudes per task of the batched engine (bounds memory: about 10 MB per attitude
#: at a 15 min step).
BATCH_ATTITUDES = 24


def _compile_kernels() -> str:
    """Compile the string kernels, the panel temperature integrator, the photocurrent
    factor and the table lookup in this process (a worker, before its tasks); returns
    :func:`lusee_sim.string.compile_kernels`."""
    from lusee_sim.efficiency import compile_photocurrent
    from lusee_sim.panel_thermal import compile_integrator
    from lusee_sim.string import compile_kernels

    from lusee_geom.lut import compile_lookup

    compile_integrator()
    compile_photocurrent()
    compile_lookup()
    return compile_kernels()


def _misalignment_lut(
    scenario,
    grid,
    absolute,
    executor,
    lut,
    step,
    chunks,
    engine="batched",
    progress=None,
    batch_size=None,
) -> TradeResult:
    from lusee.chain import ModelChain
    from lusee_geom.lut import cached_lut_for_assembly

    if engine not in LUT_ENGINES:
        raise InputError(
            f"expected one of {', '.join(LUT_ENGINES)}, got {engine!r}", field="engine"
        )
    base = _base(scenario, step)
    days = _lunar_days(base)
    if base["shading.sun_csv"]:
        raise InputError(
            "the misalignment trade needs the ephemeris sun, not a sun CSV",
            field="shading.sun_csv",
        )
    # the LUT holds the body-frame lit fraction: build it with the attitude at zero
    level = base.with_overrides(
        {"attitude.yaw_deg": 0.0, "attitude.pitch_deg": 0.0, "attitude.roll_deg": 0.0}, "trade"
    )
    layout = level.layout()
    t_lut, lut_hit = 0.0, None
    if lut is None:
        t = time.perf_counter()
        lut, lut_hit = cached_lut_for_assembly(
            level.assembly(),
            layout,
            level["assembly.turntable_deg"],
            sun_disk=level["shading.sun_disk"],
        )
        t_lut = time.perf_counter() - t
    from lusee_sim.power import temperature_depends_on_irradiance
    from lusee_sim.temperature import surface_temperature_K

    chain = ModelChain(level)
    pos = chain.sun.position
    # one PV temperature for every attitude, unless it follows each attitude's irradiance
    per_attitude_t = temperature_depends_on_irradiance(chain.pv_config)
    temperature_C = None if per_attitude_t else chain.pv_temperature_C
    surface_K = surface_temperature_K(pos, level.site()) if per_attitude_t else None
    run = _run_lut_batch if engine == "batched" else _run_lut_chunk
    with _use_executor(executor) as ex:
        if engine == "batched":
            # fixed blocks in grid order: the numbers do not depend on the executor or
            # the number of workers (the panel temperature integrator's substeps are
            # shared within a block)
            size = max(1, int(batch_size or BATCH_ATTITUDES))
            blocks = [grid[k : k + size] for k in range(0, len(grid), size)]
        else:
            n_workers = getattr(ex, "workers", None) or 1
            n = max(1, min(chunks or 4 * n_workers, len(grid)))
            blocks = [grid[k::n] for k in range(n)]
        parts = [tuple(absolute(a) for a in b) for b in blocks]
        order = [a for b in blocks for a in b]
        n = len(blocks)
        tasks = [
            _LutChunk(
                label=f"attitudes {k} of {n}",
                scenario=level,
                days=days,
                lut=None,
                index=pos.time_utc,
                sun_enu=pos.enu,
                disk_fraction=pos.disk_fraction,
                distance_au=pos.distance_au,
                temperature_C=temperature_C,
                attitudes=part,
                surface_temperature_K=surface_K,
            )
            for k, part in enumerate(parts)
            if part
        ]
        from lusee.chain import progress_bar

        bar = progress_bar(len(tasks), "misalignment") if progress else None
        if getattr(ex, "kind", None) == "dask":
            # compile the kernels on every worker before the tasks: numba's
            # compilation holds a worker's GIL for seconds, which made Dask fetch the
            # broadcast table a second time
            ex.client.run(_compile_kernels)
        t_run = time.perf_counter()
        try:
            results = ex.map(
                run, tasks, broadcast=lut, progress=bar.update if bar is not None else None
            )
        finally:
            if bar is not None:
                bar.close()
        t_run = time.perf_counter() - t_run
        kind = getattr(ex, "kind", type(ex).__name__)
    flat = [rp for chunk in results for rp in chunk["rows"]]
    copies: dict[int, set[int]] = {}
    for chunk in results:
        pid, ident = chunk["worker"]
        copies.setdefault(pid, set()).add(ident)
    # back to grid order, with the offsets (not the absolute angles) as parameters
    by_offset = {}
    for a, (row, power) in zip(order, flat, strict=True):
        row = {
            **row,
            "yaw_deg": a[0],
            "pitch_deg": a[1],
            "roll_deg": a[2],
            "label": _att_label(*a),
            "status": "ok",
            "reason": "",
        }
        by_offset[a] = (row, power)
    rows, series = [], {}
    for a in grid:
        row, power = by_offset[a]
        rows.append(row)
        series[row["label"]] = np.asarray(power)
    cases = [("", {"yaw_deg": 0, "pitch_deg": 0, "roll_deg": 0}, {})]
    frame = _frame(rows, cases, (("", {}),))
    hours = _hours(level.times(), days["sunrise_utc"].iloc[0])
    info = {
        "method": "lut",
        "engine": engine,
        "lut_shape": list(lut.shape),
        "lut_build_s": round(t_lut, 3),
        "lut_cache_hit": lut_hit,
        "sweep_s": round(t_run, 3),
        "step": base["time.step"],
        "executor": kind,
        "n_tasks": len(tasks),
        "n_workers_used": len(copies),
        "lut_copies_per_worker": max(len(v) for v in copies.values()),
        "worker_pids": sorted(copies),
        "n_lunar_days": len(days),
        "pv_model": base["pv.model"],
    }
    return TradeResult("misalignment", frame, hours, series, info)


def _add_decrement(res: TradeResult, keep_series: bool) -> None:
    f = res.frame
    aligned = f[(f["yaw_deg"] == 0) & (f["pitch_deg"] == 0) & (f["roll_deg"] == 0)].iloc[0]
    f["decrement"] = 1.0 - f["energy_day_Wh"] / aligned["energy_day_Wh"]
    f["peak_shift_h"] = f["peak_from_noon_h"] - aligned["peak_from_noon_h"]
    f["centroid_shift_h"] = f["centroid_from_noon_h"] - aligned["centroid_from_noon_h"]
    worst = f.loc[f["decrement"].idxmax()]
    # the whole grid, per panel: each panel's worst attitude and decrement
    per_panel = {}
    for col in [c for c in f.columns if c.startswith("energy_day_") and c != "energy_day_Wh"]:
        panel = col[len("energy_day_") : -len("_Wh")]
        ref = float(aligned[col])
        dec = 1.0 - f[col] / ref if ref > 0 else f[col] * 0.0
        f[f"decrement_{panel}"] = dec
        w = f.loc[dec.idxmax()]
        per_panel[panel] = {
            "aligned_energy_day_Wh": ref,
            "worst_case": str(w["label"]),
            "worst_decrement": float(dec.max()),
            "best_case": str(f.loc[dec.idxmin(), "label"]),
            "best_decrement": float(dec.min()),
            "median_decrement": float(dec.median()),
        }
    d = f["decrement"]
    res.info["grid"] = {
        "n_attitudes": len(f),
        "yaw_deg": sorted({float(v) for v in f["yaw_deg"]}),
        "pitch_deg": sorted({float(v) for v in f["pitch_deg"]}),
        "roll_deg": sorted({float(v) for v in f["roll_deg"]}),
        "decrement_min": float(d.min()),
        "decrement_median": float(d.median()),
        "decrement_p95": float(d.quantile(0.95)),
        "decrement_max": float(d.max()),
        "best_case": str(f.loc[d.idxmin(), "label"]),
    }
    res.info["worst_by_panel"] = per_panel
    res.info.update(
        aligned_energy_day_Wh=float(aligned["energy_day_Wh"]),
        worst_case=str(worst["label"]),
        worst_attitude_deg={
            "yaw_deg": float(worst["yaw_deg"]),
            "pitch_deg": float(worst["pitch_deg"]),
            "roll_deg": float(worst["roll_deg"]),
        },
        worst_decrement=float(worst["decrement"]),
        worst_peak_shift_h=float(worst["peak_shift_h"]),
        worst_centroid_shift_h=float(worst["centroid_shift_h"]),
        max_abs_centroid_shift_h=float(f["centroid_shift_h"].abs().max()),
    )
    if not keep_series:
        keepers = {str(aligned["label"]), str(worst["label"])}
        res.series = {k: v for k, v in res.series.items() if k in keepers}


def _finish(res: TradeResult, out_dir) -> TradeResult:
    if out_dir is not None:
        res.info["files"] = {k: str(v) for k, v in res.save(out_dir).items()}
    return res
