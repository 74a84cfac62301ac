"""The ConOps planner: a table whose night duty lands every dawn on the SOC target.

Day: Maintenance with Science windows; night: Science for a duty cycle of
every period, then Powersave; a conservative first night with check-in
contacts in the relay passes. The duty comes from the energy budget of a
battery full at dusk over the longest night (:func:`plan_conops`); the
simulator (:func:`sim.conops.operate_conops`) verifies it by rerunning.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from sim.battery import SOC_FLOOR
from sim.conops_table import TABLE_COLUMNS, ConOpsTable, LunarCycles
from sim.modes import ModeSet

__all__ = ["Plan", "PlannerSettings", "plan_conops"]


# ---------------------------------------------------------------------------
# Planner
# ---------------------------------------------------------------------------


def _alternate(period_h: float, first_h: float, first: str, second: str) -> list[tuple]:
    """Rows ``first`` for ``first_h`` then ``second`` for the rest, every ``period_h``."""
    if first_h <= 0.0:
        return [(0.0, math.inf, second)]
    if first_h >= period_h:
        return [(0.0, math.inf, first)]
    rows: list[tuple] = []
    t0 = 0.0
    for _ in range(math.ceil(400.0 / period_h)):  # longer than any lunar day or night
        rows.append((t0, t0 + first_h, first))
        rows.append((t0 + first_h, t0 + period_h, second))
        t0 += period_h
    rows[-1] = (rows[-1][0], math.inf, rows[-1][2])
    return rows


def _paint(rows: list[tuple], start: float, end: float, mode: str) -> list[tuple]:
    """Overwrite ``[start, end)`` of a contiguous row list with ``mode``."""
    out: list[tuple] = []
    for a, b, m in rows:
        if b <= start or a >= end:
            out.append((a, b, m))
            continue
        if a < start:
            out.append((a, start, m))
        if b > end:
            out.append((end, b, m))
    out.append((start, end, mode))
    out.sort(key=lambda r: r[0])
    merged: list[tuple] = []
    for r in out:
        if merged and merged[-1][2] == r[2] and merged[-1][1] == r[0]:
            merged[-1] = (merged[-1][0], r[1], r[2])
        else:
            merged.append(r)
    return merged


def _table(groups: dict[tuple[str, str], list[tuple]]) -> ConOpsTable:
    recs = [
        {"cycles": c, "from": ref, "start_h": a, "end_h": b, "mode": m}
        for (c, ref), rows in groups.items()
        for a, b, m in rows
    ]
    frame = pd.DataFrame(recs, columns=list(TABLE_COLUMNS))
    return ConOpsTable.from_frame(frame, source="planner")


@dataclass(frozen=True)
class PlannerSettings:
    """How the planner lays out a ConOps table (the scenario's ``conops.*`` planner keys).

    Attributes
    ----------
    dawn_margin : float [-]
        SOC above ``ConOpsLimits.soc_floor`` to reach at every dawn.
    night_period_h : float [h]
        Science then Powersave repeat with this period at night.
    first_night_duty_factor : float [-]
        The first night's duty is this times the standard nights' (conservative).
    checkin_h : tuple of float [h]
        First-night check-in contacts, hours after sunset (in the next relay pass).
    checkin_midnight : bool
        Also check in at mid-night.
    checkin_duration_h : float [h]
    day_science_h, day_science_period_h : float [h]
        Daytime Science windows of this length every period.
    planner : {"mission", "cycle"}
        ``mission``: :func:`plan_mission` (per-cycle duty and night TX for the
        most data returned over the run); ``cycle``: :func:`plan_conops` (one
        duty for every night, day TX only).
    night_tx : bool
        The mission planner may transmit in night relay passes.
    """

    dawn_margin: float = 0.05
    night_period_h: float = 24.0
    first_night_duty_factor: float = 0.5
    checkin_h: tuple[float, ...] = (6.0, 24.0)
    checkin_midnight: bool = True
    checkin_duration_h: float = 1.0
    day_science_h: float = 2.0
    day_science_period_h: float = 12.0
    planner: str = "mission"
    night_tx: bool = True


@dataclass(frozen=True)
class Plan:
    """What the planner chose (all JSON-ready)."""

    night_duty: float
    first_night_duty: float
    checkins_h: list[float]
    iterations: int
    target_dawn_soc: float
    notes: list[str] = field(default_factory=list)


def _night_duty(
    modes: ModeSet, battery, night_h: float, e_dusk_Wh: float, target_soc: float
) -> float:
    """Duty cycle of Science against Powersave that lands the night at ``target_soc``."""
    p_s = modes.bus_load_W("Science")
    p_p = modes.bus_load_W("Powersave")
    sd = e_dusk_Wh * (1.0 - (1.0 - battery.self_discharge_per_day) ** (night_h / 24.0))
    usable = e_dusk_Wh - sd - target_soc * battery.capacity_Wh
    mean_W = usable * battery.discharge_efficiency / night_h
    if p_s <= p_p:
        return 1.0
    return float(np.clip((mean_W - p_p) / (p_s - p_p), 0.0, 1.0))


def plan_conops(
    cycles: LunarCycles,
    passes: pd.DataFrame,
    modes: ModeSet,
    battery,
    soc_floor: float = SOC_FLOOR,
    settings: PlannerSettings | None = None,
    *,
    night_duty: float | None = None,
) -> tuple[ConOpsTable, Plan]:
    """The planner's ConOps table (before verification).

    Day: Maintenance with Science windows of ``day_science_h`` every
    ``day_science_period_h``. Night: Science for ``duty x period`` then
    Powersave, every ``night_period_h``, the duty chosen so a battery full at
    dusk reaches dawn at ``soc_floor + dawn_margin`` over the longest night of
    the run (or ``night_duty`` if given). First night: the duty times
    ``first_night_duty_factor`` and Transmission windows for the check-ins at
    the first relay pass at or after each check-in hour.

    Parameters
    ----------
    cycles : LunarCycles
    passes : pandas.DataFrame
        Relay passes (``start_utc``, ``end_utc``).
    modes : ModeSet
    battery : sim.battery.BatteryParameters
    soc_floor : float [-]
        The ConOps SOC floor (``ConOpsLimits.soc_floor``).
    settings : PlannerSettings, optional
    night_duty : float, optional [-]
    """
    cfg = settings or PlannerSettings()
    bat = battery
    target = soc_floor + cfg.dawn_margin
    night_h = float(cycles.night_hours().max())
    if night_duty is None:
        night_duty = _night_duty(modes, bat, night_h, bat.soc_max * bat.capacity_Wh, target)
    factor = cfg.first_night_duty_factor
    period = cfg.night_period_h
    day_rows = _alternate(
        cfg.day_science_period_h,
        cfg.day_science_period_h - cfg.day_science_h,
        "Maintenance",
        "Science",
    )
    night_rows = _alternate(period, night_duty * period, "Science", "Powersave")
    first_rows = _alternate(period, factor * night_duty * period, "Science", "Powersave")
    notes: list[str] = []
    checkins: list[float] = []
    first_night = float(cycles.night_hours()[0])
    targets = list(cfg.checkin_h)
    if cfg.checkin_midnight:
        targets.append(first_night / 2.0)
    dur = cfg.checkin_duration_h
    sunset = cycles.sunset[0]
    starts = passes["start_utc"].to_numpy("datetime64[ns]")
    ends = passes["end_utc"].to_numpy("datetime64[ns]")
    for h in sorted(targets):
        at = sunset + np.timedelta64(round(h * 3.6e12), "ns")
        k = np.flatnonzero(ends > at)
        if k.size == 0 or starts[k[0]] >= cycles.sunrise[1]:
            notes.append(f"no relay pass after hour {h:g} of the first night: check-in dropped")
            continue
        begin = max(float((starts[k[0]] - sunset).astype(np.int64) / 3.6e12), h)
        if dur > 0 and begin < first_night:
            first_rows = _paint(first_rows, begin, begin + dur, "Transmission")
            checkins.append(round(begin, 6))
    table = _table(
        {
            ("all", "sunrise"): day_rows,
            ("all", "sunset"): night_rows,
            ("first", "sunset"): first_rows,
        }
    )
    plan = Plan(
        night_duty=float(night_duty),
        first_night_duty=float(factor * night_duty),
        checkins_h=checkins,
        iterations=0,
        target_dawn_soc=float(target),
        notes=notes,
    )
    return table, plan
