"""The ConOps planner: a table whose night duty lands every dawn on the SOC target.

Day: Maintenance with Science windows; night: Science for a duty cycle of
every period, then Powersave; a conservative first night with check-in
contacts in the relay passes. The duty comes from the energy budget of a
battery full at dusk over the longest night (:func:`plan_conops`); the
simulator (:func:`lusee_sim.conops.operate_conops`) verifies it by rerunning.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import pandas as pd
from lusee_sim.battery import SOC_FLOOR
from lusee_sim.conops_table import TABLE_COLUMNS, ConOpsTable, LunarCycles
from lusee_sim.modes import ModeSet

__all__ = [
    "MissionCorrections",
    "MissionInputs",
    "Plan",
    "PlannerSettings",
    "plan_conops",
    "plan_mission",
]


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
    min_night_duty : float [-]
        Mission planner: every night after the first observes (Science) at
        least this share of the time its TX windows leave (night science is
        the mission's purpose: returned data alone would trade it for TX).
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
    min_night_duty: float = 0.25


@dataclass(frozen=True)
class Plan:
    """What the planner chose (all JSON-ready)."""

    night_duty: float
    first_night_duty: float
    checkins_h: list[float]
    iterations: int
    target_dawn_soc: float
    notes: list[str] = field(default_factory=list)
    method: str = "cycle"
    objective_GB: float | None = None
    per_cycle: list[dict] = field(default_factory=list)
    runs: list[dict] = field(default_factory=list)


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
    battery : lusee_sim.battery.BatteryParameters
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


# ---------------------------------------------------------------------------
# The mission planner
# ---------------------------------------------------------------------------


@dataclass(frozen=True)
class MissionInputs:
    """What the mission planner looks ahead at, per step of the run.

    Attributes
    ----------
    pv_power_W : (n_t,) float [W]
        PV power at the bus with the tracker running.
    pass_fraction : (n_t,) float [-]
        Fraction of each step inside a relay pass.
    data : lusee_sim.thermal.DataRates
    storage_full_fraction : float [-]
        The SSD fill at which the DCB enters a safe mode.
    tx_min_soc : float [-]
        By day TX waits for this SOC after sunrise.
    soc0 : float [-]
        SOC at the first sunrise.
    """

    pv_power_W: np.ndarray
    pass_fraction: np.ndarray
    data: object
    storage_full_fraction: float
    tx_min_soc: float
    soc0: float


@dataclass
class MissionCorrections:
    """What the verifying simulation teaches the next solve (per cycle).

    Attributes
    ----------
    energy_Wh : (n_cycles,) float [Wh]
        Extra night energy to budget (the measured dawn shortfall, or a
        negative surplus).
    data_GB : (n_cycles,) float [GB]
        Extra SSD headroom to keep in the night (the measured overshoot).
    day_tx_h : (n_cycles,) float [h], optional
        Measured daytime TX hours (replaces the planner's estimate).
    """

    energy_Wh: np.ndarray
    data_GB: np.ndarray
    day_tx_h: np.ndarray | None = None


#: SSD headroom the mission planner keeps below the safe-mode fill [GB].
SSD_HEADROOM_GB: float = 0.5
#: Cost of an hour of night science short of ``min_night_duty`` in GB returned: the
#: least share is kept unless the battery and the SSD cannot (a soft constraint) [GB/h].
SHORT_SCIENCE_COST: float = 1.0
#: Value of a GB kept on the SSD at the end against one returned (ties broken toward
#: more science) [-].
STORED_VALUE: float = 0.01


def _night_runs(lc: LunarCycles, c: int, frac: np.ndarray) -> list[np.ndarray]:
    """The night's relay passes as runs of consecutive steps with a pass in them."""
    k = np.flatnonzero((lc.cycle == c) & ~lc.is_day)
    inside = k[frac[k] > 0.0]
    if inside.size == 0:
        return []
    cuts = np.flatnonzero(np.diff(inside) > 1) + 1
    return np.split(inside, cuts)


def _chosen_windows(
    lc: LunarCycles, runs: list[np.ndarray], frac: np.ndarray, tx_h: float
) -> list[np.ndarray]:
    """Steps of the night TX windows giving ``tx_h`` pass hours, the earliest passes first
    (the SSD drains early in the night), the last one cut short."""
    dt = lc.step_h
    order = sorted(runs, key=lambda r: int(r[0]))
    out, left = [], tx_h
    for r in order:
        if left <= 1e-9:
            break
        got = float(frac[r].sum() * dt)
        if got <= left:
            out.append(r)
            left -= got
        else:
            n = int(np.searchsorted(np.cumsum(frac[r]) * dt, left - 1e-12) + 1)
            out.append(r[:n])
            left = 0.0
    return sorted(out, key=lambda r: int(r[0]))


def _night_rows(
    lc: LunarCycles, c: int, science_h: float, windows: list[tuple], period_h: float
) -> tuple[list[tuple], float]:
    """Rows of one night on the step grid: Transmission in ``windows``, then Science
    first in every period for ``science_h`` in all (whole steps, spread over the periods
    by their free time), Powersave otherwise; row edges half a step off the grid so the
    table reads back to the same steps. Returns (rows, duty of the free time)."""
    dt = lc.step_h
    h = lc.hours[(lc.cycle == c) & ~lc.is_day]
    mode = np.full(h.size, "Powersave", dtype=object)
    for a, b in windows:
        mode[(h >= a) & (h < b)] = "Transmission"
    free = mode == "Powersave"
    n_sci = min(round(science_h / dt), int(free.sum()))
    j = np.floor(h / period_h).astype(int)
    per = np.bincount(j[free], minlength=j.max() + 1 if j.size else 1).astype(float)
    want = per / max(per.sum(), 1.0) * n_sci
    counts = np.diff(np.round(np.concatenate([[0.0], np.cumsum(want)]))).astype(int)
    for p, m in enumerate(counts):
        k = np.flatnonzero(free & (j == p))[:m]
        mode[k] = "Science"
    rows: list[tuple] = []
    for k in range(h.size):
        if rows and rows[-1][2] == mode[k]:
            continue
        edge = 0.0 if k == 0 else float(h[k]) - dt / 2
        if rows:
            rows[-1] = (rows[-1][0], edge, rows[-1][2])
        rows.append((edge, math.inf, str(mode[k])))
    if not rows:
        rows = [(0.0, math.inf, "Powersave")]
    duty = n_sci / max(int(free.sum()), 1)
    return rows, float(duty)


def plan_mission(
    cycles: LunarCycles,
    passes: pd.DataFrame,
    modes: ModeSet,
    battery,
    soc_floor: float,
    settings: PlannerSettings | None,
    inputs: MissionInputs,
    corrections: MissionCorrections | None = None,
) -> tuple[ConOpsTable, Plan]:
    """A ConOps table for the whole run: each night's Science hours and TX in night
    passes chosen at once (a linear programme) for the most data returned.

    Decision variables per cycle ``c``: night Science hours ``S_c``, night TX
    pass hours ``X_c`` (0 on the first night, which keeps its check-ins) and
    daytime data returned ``Y_c``; state: battery energy at dusk and dawn and
    the SSD at sunrise. Objective: maximise ``sum(Y_c + r_down X_c)`` (GB
    returned) plus :data:`STORED_VALUE` times the data left on the SSD.
    Constraints (see docs/conops.md): dusk energy at most full and at most
    the dawn before plus the day's PV surplus; the night's load (Powersave
    base, Science and TX windows at their bus power, self-discharge) brings
    dusk to at least ``soc_floor + dawn_margin`` at dawn; the SSD stays
    :data:`SSD_HEADROOM_GB` below the safe-mode fill at its peak in each day
    and night; it never goes below zero; daytime TX at most the day's pass
    hours after the SOC reaches ``tx_min_soc``. ``corrections`` carry what
    the verifying simulation measured.

    Returns
    -------
    (ConOpsTable, Plan)
        The table has a night group per cycle (``cycles`` = its number).
    """
    from scipy.optimize import linprog

    cfg = settings or PlannerSettings()
    bat, lc = battery, cycles
    n = lc.n_cycles
    dt = lc.step_h
    cap = float(bat.capacity_Wh)
    e_max = bat.soc_max * cap
    target = soc_floor + cfg.dawn_margin
    eta_c, eta_d = float(bat.charge_efficiency), float(bat.discharge_efficiency)
    rates = inputs.data
    k_s = rates.spectrometer_kB_s * 3600.0 / 1e6  # GB per spectrometer hour
    k_h = rates.housekeeping_kB_s * 3600.0 / 1e6
    k_d = rates.downlink_kB_s * 3600.0 / 1e6
    limit = inputs.storage_full_fraction * rates.capacity_GB - SSD_HEADROOM_GB
    frac = np.asarray(inputs.pass_fraction, float)
    pv = np.asarray(inputs.pv_power_W, float)
    p_s, p_p = modes.bus_load_W("Science"), modes.bus_load_W("Powersave")
    p_w = modes.bus_load_W("Transmission")  # window base (TX keyed only in the pass)
    p_tx = modes.bus_load_W("Transmission", 1.0) - p_w
    corr = corrections or MissionCorrections(np.zeros(n), np.zeros(n))

    # the day is fixed by the table's day rows: its load, PV surplus and data
    base_table, base_plan = plan_conops(lc, passes, modes, bat, soc_floor, cfg, night_duty=0.0)
    sched = base_table.schedule(lc)
    bus = (1.0 + modes.margin) * modes.base_W[sched]
    charging = modes.charging[sched]
    spectro = modes.spectrometer_on[sched]
    night_h = lc.night_hours()
    sd_night = (1.0 - bat.self_discharge_per_day) ** (night_h / 24.0)
    gain, drop, day_prod, day_peak, day_tx, runs_all, w_ratio, x_max = ([] for _ in range(8))
    first_fixed = {"energy": 0.0, "prod": 0.0, "ret": 0.0, "h": 0.0}
    for c in range(1, n + 1):
        kd = np.flatnonzero((lc.cycle == c) & lc.is_day)
        net = np.where(charging[kd], pv[kd], 0.0) - bus[kd]
        cum = np.cumsum(np.where(net > 0, net * eta_c, net / eta_d) * dt)
        gain.append(float(max(cum[-1], 0.0)) if cum.size else 0.0)
        # a battery full at the peak of the day still loses what the evening draws
        drop.append(float(cum.max() - cum[-1]) if cum.size else 0.0)
        # TX by day once the SOC reaches tx_min_soc from the dawn target
        need = (inputs.soc0 if c == 1 else target) * cap
        ready = np.flatnonzero(need + cum >= inputs.tx_min_soc * cap)
        k_ready = ready[0] + 1 if ready.size else kd.size
        tx_mode = np.isin(sched[kd], [modes.index("Maintenance"), modes.index("Transmission")])
        f_day = np.where((np.arange(kd.size) >= k_ready) & tx_mode, frac[kd], 0.0)
        est_tx = float(f_day.sum() * dt)
        if corr.day_tx_h is not None:
            est_tx = float(corr.day_tx_h[c - 1])
        day_tx.append(est_tx)
        made = (np.where(spectro[kd], k_s, 0.0) + k_h) * dt
        day_prod.append(float(made.sum()))
        day_peak.append(float(np.max(np.cumsum(made - k_d * f_day * dt), initial=0.0)))
        runs = _night_runs(lc, c, frac)
        runs_all.append(runs)
        x_tot = float(sum(frac[r].sum() for r in runs) * dt)
        w_tot = float(sum(r.size for r in runs) * dt)
        w_ratio.append(w_tot / x_tot if x_tot > 0 else 1.0)
        x_max.append(x_tot if (cfg.night_tx and c > 1) else 0.0)
    # the first night's check-ins are fixed
    first_sched = base_table.schedule(lc)
    kn1 = np.flatnonzero((lc.cycle == 1) & ~lc.is_day)
    tx1 = kn1[first_sched[kn1] == modes.index("Transmission")]
    first_fixed["h"] = tx1.size * dt
    first_fixed["energy"] = float(((p_w - p_p) * tx1.size + p_tx * frac[tx1].sum()) * dt)
    first_fixed["prod"] = k_s * tx1.size * dt
    first_fixed["ret"] = k_d * float(frac[tx1].sum() * dt)

    # variables: S (n), X (n), Y (n), dusk (n), dawn (n), s (n + 1)
    iS, iX, iY, iU, iW = (np.arange(n) + j * n for j in range(5))
    iD = np.arange(n + 1) + 5 * n
    iL = np.arange(n) + 6 * n + 1  # night science short of the least share [h]
    nv = 7 * n + 1
    A_ub, b_ub, A_eq, b_eq = [], [], [], []

    def row():
        return np.zeros(nv)

    for c in range(n):
        fixed = first_fixed if c == 0 else {"energy": 0.0, "prod": 0.0, "ret": 0.0, "h": 0.0}
        d_x = (p_w - p_p) * w_ratio[c] + p_tx  # bus W per TX pass hour above Powersave
        # dusk <= dawn before + the day's gain
        r = row()
        r[iU[c]] = 1.0
        if c > 0:
            r[iW[c - 1]] = -1.0
            A_ub.append(r)
            b_ub.append(gain[c])
        else:
            A_ub.append(r)
            b_ub.append(inputs.soc0 * cap + gain[c])
        # dawn = dusk keep - night load / eta_d - correction
        r = row()
        r[iW[c]] = 1.0
        r[iU[c]] = -sd_night[c]
        r[iS[c]] = (p_s - p_p) / eta_d
        r[iX[c]] = d_x / eta_d
        A_eq.append(r)
        b_eq.append(-(p_p * night_h[c] + fixed["energy"]) / eta_d - corr.energy_Wh[c])
        # night time
        r = row()
        r[iS[c]] = 1.0
        r[iX[c]] = w_ratio[c]
        A_ub.append(r)
        b_ub.append(night_h[c] - fixed["h"])
        # the least night science
        if c > 0:
            r = row()
            r[iS[c]] = -1.0
            r[iL[c]] = -1.0
            r[iX[c]] = -cfg.min_night_duty * w_ratio[c]
            A_ub.append(r)
            b_ub.append(-cfg.min_night_duty * night_h[c])
        # day return: at most the TX capacity (bound) and the data there is
        r = row()
        r[iY[c]] = 1.0
        r[iD[c]] = -1.0
        A_ub.append(r)
        b_ub.append(day_prod[c])
        # SSD peak by day
        r = row()
        r[iD[c]] = 1.0
        A_ub.append(r)
        b_ub.append(limit - corr.data_GB[c] - day_peak[c])
        # SSD by night: the TX windows come first in the night (earliest passes first), so
        # the peak is at dusk or at dawn; the simulation's overshoot tightens both
        night_hk = k_h * night_h[c]
        r = row()
        r[iD[c]] = 1.0
        r[iY[c]] = -1.0
        A_ub.append(r)
        b_ub.append(limit - corr.data_GB[c] - day_prod[c] - fixed["prod"])
        r = row()
        r[iD[c + 1]] = 1.0
        A_ub.append(r)
        b_ub.append(limit - corr.data_GB[c])
        # SSD balance to the next sunrise
        r = row()
        r[iD[c + 1]] = 1.0
        r[iD[c]] = -1.0
        r[iY[c]] = 1.0
        r[iS[c]] = -k_s
        r[iX[c]] = k_d - k_s * w_ratio[c]
        A_eq.append(r)
        b_eq.append(day_prod[c] + night_hk + fixed["prod"] - fixed["ret"])
    r = row()
    r[iD[0]] = 1.0
    A_eq.append(r)
    b_eq.append(float(rates.initial_GB))
    bounds = [(0.0, None)] * nv
    s_free1 = None
    for c in range(n):
        bounds[iX[c]] = (0.0, x_max[c])
        bounds[iY[c]] = (0.0, k_d * day_tx[c])
        bounds[iU[c]] = (0.0, max(e_max - drop[c], 0.0))
        bounds[iW[c]] = (target * cap, e_max)
    # the conservative first night: at most its share of what a full battery allows
    s_free1 = max(
        0.0,
        (e_max * sd_night[0] - target * cap) * eta_d - p_p * night_h[0] - first_fixed["energy"],
    ) / max(p_s - p_p, 1e-12)
    bounds[iS[0]] = (0.0, cfg.first_night_duty_factor * s_free1)
    cost = np.zeros(nv)
    cost[iY] = -1.0
    cost[iX] = -k_d
    cost[iD[n]] = -STORED_VALUE
    cost[iL] = SHORT_SCIENCE_COST
    res = linprog(
        cost,
        A_ub=np.array(A_ub),
        b_ub=np.array(b_ub),
        A_eq=np.array(A_eq),
        b_eq=np.array(b_eq),
        bounds=bounds,
        method="highs",
    )
    notes = list(base_plan.notes)
    if res.status != 0:  # infeasible: the cycle planner's table, said so
        notes.append(f"mission plan infeasible ({res.message}); the per-cycle plan is used")
        table, plan = plan_conops(lc, passes, modes, bat, soc_floor, cfg)
        return table, Plan(**{**plan.__dict__, "notes": plan.notes + notes})
    x = res.x
    # lay out each night: TX windows in the chosen passes, Science spread over the rest
    period = cfg.night_period_h
    groups: dict[tuple[str, str], list[tuple]] = {
        ("all", "sunrise"): base_table.group(False, "sunrise")[
            ["start_h", "end_h", "mode"]
        ].itertuples(index=False, name=None)
    }
    groups[("all", "sunrise")] = list(groups[("all", "sunrise")])
    first_rows = list(
        base_table.group(True, "sunset")[["start_h", "end_h", "mode"]].itertuples(
            index=False, name=None
        )
    )
    per_cycle = []
    duties = []
    for c in range(1, n):
        short = float(x[iL[c]])
        if short > 0.01:
            notes.append(
                f"cycle {c + 1}: night science {short:.1f} h short of the least share "
                f"({cfg.min_night_duty:.0%}): the battery and the SSD allow no more"
            )
    for c in range(1, n + 1):
        s_h = float(max(x[iS[c - 1]], 0.0))
        x_h = float(max(x[iX[c - 1]], 0.0))
        windows = _chosen_windows(lc, runs_all[c - 1], frac, x_h) if x_h > 1e-6 else []
        # window edges half a step off the grid: the table reads back to the same steps
        spans = [
            (max(float(lc.hours[w[0]]) - dt / 2, 0.0), float(lc.hours[w[-1]]) + dt / 2)
            for w in windows
        ]
        if c == 1:
            spans = [(a, b) for a, b, m in first_rows if m == "Transmission"]
        rows, duty = _night_rows(lc, c, s_h, spans, period)
        groups[(str(c), "sunset")] = rows
        duties.append(duty)
        per_cycle.append(
            {
                "cycle": c,
                "night_duty": duty,
                "night_science_h": s_h,
                "night_tx_pass_h": x_h if c > 1 else float(frac[tx1].sum() * dt),
                "night_tx_windows_h": [(round(a, 4), round(b, 4)) for a, b in spans],
                "day_tx_h_estimate": day_tx[c - 1],
                "dawn_soc_plan": float(x[iW[c - 1]] / cap),
                "ssd_at_sunrise_GB": float(x[iD[c - 1]]),
                "returned_GB_plan": float(x[iY[c - 1]] + k_d * x_h),
            }
        )
    groups[("all", "sunset")] = _alternate(
        period, float(np.median(duties)) * period, "Science", "Powersave"
    )
    recs = [
        {"cycles": cyc, "from": ref, "start_h": a, "end_h": b, "mode": m}
        for (cyc, ref), rows in groups.items()
        for a, b, m in rows
    ]
    table = ConOpsTable.from_frame(
        pd.DataFrame(recs, columns=list(TABLE_COLUMNS)), source="mission planner"
    )
    plan = Plan(
        night_duty=float(np.median(duties)),
        first_night_duty=float(duties[0]),
        checkins_h=base_plan.checkins_h,
        iterations=0,
        target_dawn_soc=float(target),
        notes=notes,
        method="mission",
        objective_GB=float(-res.fun),
        per_cycle=per_cycle,
    )
    return table, plan
