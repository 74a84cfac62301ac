"""Concept of operations: the DCB's rules, safe modes and multi-cycle runs.

The parts it runs live beside it: the modes (:mod:`lusee_sim.modes`), the ConOps
table and the lunar cycles (:mod:`lusee_sim.conops_table`) and the planner
(:mod:`lusee_sim.planner`); :func:`operate_conops` plans (unless given a table),
simulates and verifies.

The instrument's flight computer (DCB) switches between modes by a table
keyed only on the time in the lunar cycle (hours from sunrise by day, hours
from sunset by night), and overrides it by rule:

* **relay passes**: by day, Maintenance becomes Transmission while the relay
  is in view, once the SOC has reached ``conops.tx_min_soc`` since sunrise
  (TX waits at dawn); RF_TX draws its power only for the part of a step
  inside a pass;
* **charging**: the PV array feeds the bus only in modes with the peak power
  tracker (PPT) on; Science by day (daytime observations) pauses charging,
  since the MPPT is not clocked to the PFPS; below ``battery.charge_min_C``
  (the enclosure temperature stands for the battery's) the battery takes no
  charge;
* **safe modes**: SOC below ``conops.soc_floor``, enclosure temperature out
  of ``[temperature_min_C, temperature_max_C]`` or the SSD at
  ``storage_full_fraction`` put the instrument in SafeSurvival (night) or
  SafeContact (day); each condition clears by its own rule (SOC back above
  ``safe_recover_soc`` by day; temperature back inside the range by the
  hysteresis; the SSD below ``storage_resume_fraction``). Every switch is
  logged with its reason.

Each step (length ``dt``) is decided from the state at its start, then the
battery (:func:`lusee_sim.battery.battery_step`), the enclosure temperature (exact
exponential relaxation, :mod:`lusee_sim.thermal`) and the SSD
(:func:`lusee_sim.thermal.storage_step`) advance. Energy is conserved exactly at
the bus and in the store; the run is deterministic for the same input.

The bus load is ``(1 + loads.margin)`` times the sum of the component powers
(the paper's 10 % margin, kept in the energy budget); the enclosure is heated
by the component powers without the margin (the margin is a budget reserve,
not dissipation), all of it dissipated inside (RF radiated power is not
subtracted: a conservative choice for the hot case).
"""

from __future__ import annotations

import math
import time as _time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from lusee_sim.battery import SOC_FLOOR
from lusee_sim.conops_table import ConOpsTable, LunarCycles
from lusee_sim.instrument import MODE_NAMES
from lusee_sim.modes import ModeSet
from lusee_sim.planner import Plan, PlannerSettings, plan_conops
from lusee_sim.thermal import DataRates
from numpy.typing import NDArray

from lusee_geom.fileio import jsonable
from lusee_geom.times import iso_utc_seconds

__all__ = [
    "ConOpsLimits",
    "ConOpsResult",
    "format_conops",
    "operate_conops",
    "seasonal_view",
    "simulate_conops",
]

# ---------------------------------------------------------------------------
# Limits and the simulator
# ---------------------------------------------------------------------------


@dataclass(frozen=True)
class ConOpsLimits:
    """Thresholds of the DCB's rules (the scenario's ``[conops]`` keys take their defaults
    from here)."""

    soc_floor: float = SOC_FLOOR
    safe_recover_soc: float = 0.4
    tx_min_soc: float = 0.5
    temperature_min_C: float = -5.0
    temperature_max_C: float = 55.0
    temperature_hysteresis_C: float = 2.0
    storage_full_fraction: float = 0.98
    storage_resume_fraction: float = 0.9


_REASONS = ("soc below floor", "temperature below min", "temperature above max", "storage full")


@dataclass(frozen=True)
class _Run:
    """Raw per-step arrays of :func:`simulate_conops`."""

    mode: NDArray[np.int_]
    tx_fraction: NDArray[np.float64]
    safe: NDArray[np.int_]  # bit mask of _REASONS
    load_W: NDArray[np.float64]
    load_raw_W: NDArray[np.float64]
    pv_to_bus_W: NDArray[np.float64]
    stored_Wh: NDArray[np.float64]  # (n + 1,)
    flows: dict[str, NDArray[np.float64]]
    temperature_C: NDArray[np.float64]  # (n + 1,)
    stored_GB: NDArray[np.float64]  # (n + 1,)
    downlinked_GB: NDArray[np.float64]
    lost_GB: NDArray[np.float64]
    produced_GB: NDArray[np.float64]
    switches: list[tuple[int, str, str, str]]
    battery_temperature_C: NDArray[np.float64]  # (n + 1,)
    heater_W: NDArray[np.float64]  # mean thermostat heater power per step (no margin)
    heater_enabled: NDArray[np.bool_]
    heater_on: NDArray[np.bool_]  # thermostat state at the end of each step
    out_of_range: list | None  # lusee_sim.battery_thermal.OutOfRange stretches (with the node)


def simulate_conops(
    cycles: LunarCycles,
    scheduled: NDArray[np.int_],
    pv_power_W: NDArray[np.float64],
    pass_fraction: NDArray[np.float64],
    modes: ModeSet,
    *,
    battery=None,
    thermal=None,
    limits: ConOpsLimits | None = None,
    data: DataRates | None = None,
    soc0: float = 0.5,
    temperature0_C: float | None = None,
    battery_thermal=None,
    battery_temperature0_C: float | None = None,
) -> _Run:
    """Step the DCB's rules, the battery, the enclosure and the SSD through the cycles.

    Parameters
    ----------
    cycles : LunarCycles
    scheduled : (n_t,) int
        Mode code per step from the ConOps table.
    pv_power_W : (n_t,) float [W]
        PV power available at the bus with the tracker running.
    pass_fraction : (n_t,) float [-]
        Fraction of each step inside a relay pass.
    modes : ModeSet
    battery : lusee_sim.battery.BatteryParameters, optional
    thermal : lusee_sim.thermal.EnclosureThermal, optional
    limits : ConOpsLimits, optional
    data : DataRates, optional
    soc0 : float [-]
    temperature0_C : float, optional [C]
        Default: the equilibrium of the first step's mode.
    battery_thermal : lusee_sim.battery_thermal.BatteryThermalParameters, optional
        The battery's own thermal node (heat capacity, conductance to the
        enclosure, thermostat): the modes with the ``heater`` component on
        enable the thermostat, which draws that component's power (margin
        included on the bus) only while it calls for heat; charging is blocked
        by the battery's temperature. Default: the battery sits at the
        enclosure temperature and the heater draws its power whenever its mode
        is on.
    battery_temperature0_C : float, optional [C]
        Default: the enclosure's start temperature.
    """
    from lusee_sim.battery import BatteryParameters, battery_step, self_discharge_fraction
    from lusee_sim.thermal import EnclosureThermal, storage_step

    bat = battery or BatteryParameters()
    th = thermal or EnclosureThermal()
    lim = limits or ConOpsLimits()
    rates = data or DataRates()
    n = cycles.times.size
    dt_h = cycles.step_h
    dt_s = dt_h * 3600.0
    cap = float(bat.capacity_Wh)
    e_min, e_max = bat.soc_min * cap, bat.soc_max * cap
    eta_c, eta_d = float(bat.charge_efficiency), float(bat.discharge_efficiency)
    sd_frac = self_discharge_fraction(bat, dt_h)
    charge_min_C = -math.inf if bat.charge_min_C is None else float(bat.charge_min_C)
    decay = math.exp(-dt_s / th.time_constant_s)
    margin = 1.0 + modes.margin
    base_W = modes.base_W.tolist()
    tx_W = modes.tx_W.tolist()
    charging = modes.charging.tolist()
    spectro = modes.spectrometer_on.tolist()
    i_maint, i_tx = modes.index("Maintenance"), modes.index("Transmission")
    i_surv, i_contact = modes.index("SafeSurvival"), modes.index("SafeContact")
    cap_GB = rates.capacity_GB
    full_GB = lim.storage_full_fraction * cap_GB
    resume_GB = lim.storage_resume_fraction * cap_GB
    spec_GB = rates.spectrometer_kB_s * dt_s / 1e6
    hk_GB = rates.housekeeping_kB_s * dt_s / 1e6
    down_GB = rates.downlink_kB_s * dt_s / 1e6

    equilibrium = th.equilibrium_at_C
    node = battery_thermal
    heater_nominal = modes.heater_W.tolist()
    if node is not None:
        from dataclasses import replace

        from lusee_sim.battery_thermal import RangeTracker, battery_thermal_step

        tracker = RangeTracker(node.min_C, node.max_C, node.time_constant_s)
        node_params = [replace(node, heater_power_W=max(w, 0.0)) for w in heater_nominal]
    sched = scheduled.tolist()
    is_day = cycles.is_day.tolist()
    pv = np.asarray(pv_power_W, float).tolist()
    frac = np.asarray(pass_fraction, float).tolist()

    mode = np.empty(n, dtype=np.int64)
    txf = np.zeros(n)
    safe = np.zeros(n, dtype=np.int64)
    load = np.zeros(n)
    load_raw = np.zeros(n)
    pv_bus = np.zeros(n)
    stored = np.empty(n + 1)
    names = ("self_discharge", "energy_in", "energy_out", "losses", "spilled", "unserved", "moved")
    flows = {k: np.zeros(n) for k in names}
    temp = np.empty(n + 1)
    gb = np.empty(n + 1)
    down = np.zeros(n)
    lost = np.zeros(n)
    produced = np.zeros(n)
    switches: list[tuple[int, str, str, str]] = []

    e = float(soc0) * cap
    stored[0] = e
    gb[0] = rates.initial_GB
    first_mode = sched[0] if sched else i_maint
    t = (
        equilibrium(base_W[first_mode], is_day[0] if n else True)
        if temperature0_C is None
        else float(temperature0_C)
    )
    temp[0] = t
    bt = np.empty(n + 1)
    heater = np.zeros(n)
    heater_on_mode = np.zeros(n, dtype=bool)
    heater_state = np.zeros(n, dtype=bool)
    tb = t if battery_temperature0_C is None else float(battery_temperature0_C)
    bt[0] = tb
    heat_on = node is not None and tb <= node.heater_on_C
    flags = 0
    tx_ready = False
    prev_mode = -1
    prev_day = None
    prev_sched = -1
    prev_f = 0.0
    sd, e_in, e_out, loss, spill, unserved, moved = (flows[k] for k in names)
    for k in range(n):
        day = is_day[k]
        soc = e / cap
        s = gb[k]
        new_phase = day != prev_day
        if new_phase:  # the latch resets at each sunrise and sunset
            tx_ready = False
        # -- safe-mode conditions (state at the start of the step) -------------------
        new = flags
        if soc < lim.soc_floor:
            new |= 1
        elif new & 1 and day and soc >= lim.safe_recover_soc:
            new &= ~1
        if t < lim.temperature_min_C:
            new |= 2
        elif new & 2 and t >= lim.temperature_min_C + lim.temperature_hysteresis_C:
            new &= ~2
        if t > lim.temperature_max_C:
            new |= 4
        elif new & 4 and t <= lim.temperature_max_C - lim.temperature_hysteresis_C:
            new &= ~4
        if s >= full_GB:
            new |= 8
        elif new & 8 and s <= resume_GB:
            new &= ~8
        if new & 1:  # a low-SOC safe mode re-arms the dawn rule: TX waits for a safe SOC
            tx_ready = False
        elif day and soc >= lim.tx_min_soc:
            tx_ready = True
        # -- the mode of this step ----------------------------------------------------
        m = sched[k]
        if new:
            m = i_contact if day else i_surv
        # by day TX waits for the safe SOC (a safe contact and night check-ins do not)
        tx_allowed = (
            m == i_contact
            or (m == i_tx and not day)
            or (day and tx_ready and m in (i_maint, i_tx))
        )
        f = frac[k] if tx_allowed else 0.0
        if m == i_maint and f > 0.0:
            m = i_tx
        raw = base_W[m] + tx_W[m] * f
        if node is not None:  # the thermostat decides the heater's share of the step
            enabled = heater_nominal[m] > 0.0
            tb_new, heat_on, on_s, segments = battery_thermal_step(
                tb, heat_on, t, 0.0, enabled, dt_s, node_params[m]
            )
            clock = k * dt_s
            for _h, t_a, t_b, t_eq, seg_s in segments:
                tracker.track(clock, t_a, t_b, t_eq, seg_s, k)
                clock += seg_s
            h_W = heater_nominal[m] * on_s / dt_s
            raw += h_W - heater_nominal[m]
            heater[k], heater_on_mode[k], heater_state[k] = h_W, enabled, heat_on
            t_charge = tb
        else:
            heater[k], heater_on_mode[k] = heater_nominal[m], heater_nominal[m] > 0.0
            t_charge = t
        bus = margin * raw
        p_pv = pv[k] if charging[m] else 0.0
        # -- log: every mode change and every change of the safe conditions, with its cause
        if m != prev_mode or new != flags:
            causes = [
                f"safe: {r}"
                for b, r in enumerate(_REASONS)
                if new & (1 << b) and not flags & (1 << b)
            ]
            causes += [
                f"cleared: {r}"
                for b, r in enumerate(_REASONS)
                if flags & (1 << b) and not new & (1 << b)
            ]
            if not causes:
                if k > 0 and new_phase:
                    causes.append("sunrise" if day else "sunset")
                elif sched[k] != prev_sched and k > 0:
                    causes.append("conops table")
                elif (f > 0.0) != (prev_f > 0.0):
                    causes.append("relay pass" if f > 0.0 else "relay pass ended")
                else:
                    causes.append("start" if k == 0 else "conops table")
            from_name = MODE_NAMES[prev_mode] if prev_mode >= 0 else ""
            switches.append((k, from_name, MODE_NAMES[m], "; ".join(causes)))
        flags = new
        prev_mode = m
        prev_day = day
        prev_sched = sched[k]
        prev_f = f
        # -- advance the state ----------------------------------------------------------
        top = min(e, e_max) if t_charge < charge_min_C else e_max  # no charging while too cold
        e, sd[k], e_in[k], e_out[k], loss[k], spill[k], unserved[k], moved[k] = battery_step(
            e, (p_pv - bus) * dt_h, e_min, top, eta_c, eta_d, sd_frac
        )
        target = equilibrium(raw, day)
        t = target + (t - target) * decay
        made = (spec_GB if spectro[m] else 0.0) + hk_GB
        gb[k + 1], down[k], lost[k] = storage_step(s, made, down_GB * f, cap_GB)
        stored[k + 1] = e
        temp[k + 1] = t
        if node is not None:
            tb = tb_new
        else:
            tb = t
        bt[k + 1] = tb
        mode[k], txf[k], safe[k] = m, f, new
        load[k], load_raw[k], pv_bus[k], produced[k] = bus, raw, p_pv, made
    return _Run(
        mode=mode,
        tx_fraction=txf,
        safe=safe,
        load_W=load,
        load_raw_W=load_raw,
        pv_to_bus_W=pv_bus,
        stored_Wh=stored,
        flows=flows,
        temperature_C=temp,
        stored_GB=gb,
        downlinked_GB=down,
        lost_GB=lost,
        produced_GB=produced,
        switches=switches,
        battery_temperature_C=bt,
        heater_W=heater,
        heater_enabled=heater_on_mode,
        heater_on=heater_state,
        out_of_range=None if node is None else tracker.close(),
    )


# ---------------------------------------------------------------------------
# The whole run
# ---------------------------------------------------------------------------


@dataclass(frozen=True)
class ConOpsResult:
    """Output of :func:`operate_conops`.

    Attributes
    ----------
    series : pandas.DataFrame
        One row per step (see :func:`operate_conops`).
    phases : pandas.DataFrame
        One row per lunar day and night.
    switches : pandas.DataFrame
        ``time_utc``, ``from_mode``, ``to_mode``, ``reason``.
    passes : pandas.DataFrame
        The relay passes used.
    table : ConOpsTable
    summary : dict
        JSON-ready totals, the plan and per-phase rows.
    """

    series: pd.DataFrame
    phases: pd.DataFrame
    switches: pd.DataFrame
    passes: pd.DataFrame
    table: ConOpsTable
    summary: dict[str, Any]

    def save(self, directory: str | Path, stem: str = "conops", suffix: str = ".parquet"):
        """Write ``STEM.SUFFIX`` (the series), ``STEM.switches.csv``, ``STEM.phases.csv``,
        ``STEM.seasons.csv`` (one row per lunation, :func:`seasonal_view`) and
        ``STEM.conops.csv`` (the table used, ready to edit).

        Returns
        -------
        dict
            ``series``, ``switches``, ``phases``, ``table``, ``seasons`` -> Path.
        """
        from lusee_geom.fileio import write_table

        d = Path(directory)
        return {
            "series": write_table(self.series, d / f"{stem}{suffix}"),
            "switches": write_table(self.switches, d / f"{stem}.switches.csv"),
            "phases": write_table(self.phases, d / f"{stem}.phases.csv"),
            "table": self.table.write(d / f"{stem}.conops.csv"),
            "seasons": write_table(
                pd.DataFrame(self.summary["seasons"]), d / f"{stem}.seasons.csv"
            ),
        }


def operate_conops(
    cycles: LunarCycles,
    pv_power_W: NDArray[np.float64],
    sun_up: NDArray[np.bool_],
    pass_fraction: NDArray[np.float64],
    passes: pd.DataFrame,
    modes: ModeSet,
    battery,
    thermal,
    limits: ConOpsLimits | None = None,
    data: DataRates | None = None,
    planner: PlannerSettings | None = None,
    *,
    soc0: float = 0.5,
    table: ConOpsTable | None = None,
    max_iterations: int = 4,
    name: str = "",
    battery_thermal=None,
) -> ConOpsResult:
    """Operate the instrument over ``cycles``: plan (unless ``table`` is given) and simulate.

    Without a table the planner writes one and verifies it: the run is
    repeated with the night duty corrected by the measured dawn-SOC shortfall
    (or surplus) until every dawn after the first night is at or up to 1 %
    of capacity above the target, or ``max_iterations`` runs are spent.

    Parameters
    ----------
    cycles : LunarCycles
        The run's grid (n_t steps).
    pv_power_W : (n_t,) float [W]
        PV power at the bus at the array's maximum power point.
    sun_up : (n_t,) bool
    pass_fraction : (n_t,) float [-]
        Fraction of each step inside a relay pass.
    passes : pandas.DataFrame
        The relay passes (for the planner's check-ins and the summary).
    modes, battery, thermal, limits, data, planner
        The models' parameters (:class:`ModeSet`,
        :class:`lusee_sim.battery.BatteryParameters`,
        :class:`lusee_sim.thermal.EnclosureThermal`, :class:`ConOpsLimits`,
        :class:`lusee_sim.thermal.DataRates`, :class:`PlannerSettings`).
    soc0 : float [-]
        SOC at the start.
    table : ConOpsTable, optional
        The ConOps table; default: the planner's.
    name : str
        The scenario's name, for the summary.
    battery_thermal : lusee_sim.battery_thermal.BatteryThermalParameters, optional
        The battery's thermal node and heater thermostat (see
        :func:`simulate_conops`); default: the battery at the enclosure
        temperature.

    Returns
    -------
    ConOpsResult
        ``series`` columns: ``time_utc``, ``cycle``, ``phase`` (day/night),
        ``hours_from_event`` [h], ``day`` (sun up), ``mode``, ``safe_reason``,
        ``power_<component>_W`` (no margin), ``load_W`` (bus, margin
        included), ``pv_power_W`` (the array at its MPP), ``pv_used_W``
        (taken by the bus: loads and charging), ``pv_spilled_W`` (tracked but
        not taken: battery full), ``battery_bus_W`` (at the bus, > 0
        charging), ``battery_store_W`` (into the store, after the
        efficiencies), ``soc`` (end of step), ``bus_voltage_V``,
        ``stored_GB`` (end of step), ``downlinked_GB``, ``data_lost_GB``,
        ``enclosure_temperature_C`` (end of step), ``battery_out_of_range``
        (the enclosure, standing for the battery, outside
        ``battery.temperature_min_C..max_C`` at the step's start), ``pass_fraction``,
        ``in_pass``, ``tx_fraction``, ``spectrometer_on``, ``unserved_Wh``,
        ``spilled_Wh``.
    """
    t_start = _time.perf_counter()
    lc, bat = cycles, battery
    limits = limits or ConOpsLimits()
    rates = data or DataRates()
    pv, frac = pv_power_W, pass_fraction
    planned = table is None

    def once(tab: ConOpsTable) -> _Run:
        return simulate_conops(
            lc,
            tab.schedule(lc),
            pv,
            frac,
            modes,
            battery=bat,
            thermal=thermal,
            limits=limits,
            data=rates,
            soc0=soc0,
            battery_thermal=battery_thermal,
        )

    plan = None
    mission = None
    fallback_notes: list[str] = []
    if planned and (planner or PlannerSettings()).planner == "mission":
        mission = _plan_mission(
            lc,
            passes,
            modes,
            bat,
            limits,
            rates,
            planner,
            pv,
            frac,
            soc0,
            once,
            max_iterations + 2,
        )
        if mission is None:
            fallback_notes.append(
                "no mission plan keeps the dawn SOC target on these inputs (the LP is "
                "infeasible): the per-cycle plan is used"
            )
    if mission is not None:
        table, plan, run = mission
    elif planned:
        table, plan = plan_conops(lc, passes, modes, bat, limits.soc_floor, planner)
        run = once(table)
        iterations = 1
        target = plan.target_dawn_soc
        p_s, p_p = modes.bus_load_W("Science"), modes.bus_load_W("Powersave")
        for _ in range(max_iterations - 1 if p_s > p_p else 0):
            dawn = _dawn_soc(run, lc, bat.capacity_Wh)
            if dawn.size > 1:  # tune the standard nights to the target
                gap = float(dawn[1:].min()) - target
                if 0.0 <= gap < 0.01 or (gap > 0 and plan.night_duty >= 1.0):
                    break
            else:  # only the conservative first night: it must not end below the target
                gap = float(dawn[0]) - target
                if gap >= 0.0:
                    break
            hours = float(lc.night_hours().max())
            step = (
                (gap - 0.0025) * bat.capacity_Wh * bat.discharge_efficiency / (hours * (p_s - p_p))
            )
            duty = float(np.clip(plan.night_duty + step, 0.0, 1.0))
            if duty == plan.night_duty:
                break
            table, new_plan = plan_conops(
                lc, passes, modes, bat, limits.soc_floor, planner, night_duty=duty
            )
            plan = new_plan
            run = once(table)
            iterations += 1
        notes = fallback_notes + list(plan.notes)
        if p_s <= p_p:
            notes.append("Science draws no more than Powersave: the duty cycle saves nothing")
        dawn = _dawn_soc(run, lc, bat.capacity_Wh)
        if float(np.nanmin(dawn)) < target - 1e-9:
            if plan.night_duty <= 0.0:
                notes.append(
                    f"target dawn SOC {target:.0%} unreachable even with the spectrometer off "
                    f"all night: lowest dawn SOC {float(np.nanmin(dawn)):.1%}"
                )
            else:
                notes.append(
                    f"dawn SOC target {target:.0%} not met after {iterations} run(s): lowest "
                    f"dawn SOC {float(np.nanmin(dawn)):.1%}"
                )
        plan = Plan(**{**plan.__dict__, "iterations": iterations, "notes": notes})
    else:
        run = once(table)

    series = _series(lc, run, modes, pv, sun_up, frac, bat)
    phases = _phases(lc, run, series, bat)
    switches = pd.DataFrame(
        {
            "time_utc": lc.times[[s[0] for s in run.switches]],
            "from_mode": [s[1] for s in run.switches],
            "to_mode": [s[2] for s in run.switches],
            "reason": [s[3] for s in run.switches],
        }
    )
    summary = _summary(name, lc, run, phases, switches, passes, table, plan, bat)
    seasons = seasonal_view(series, phases, lc.step_h)
    summary["seasons"] = jsonable(seasons.to_dict("records"))
    summary["science_h"] = float(phases["science_h"].sum())
    summary["night_science_h"] = float(seasons["night_science_h"].sum())
    worst = seasons.loc[seasons["data_returned_GB"].idxmin()]
    summary["worst_cycle"] = {
        "cycle": int(worst["cycle"]),
        "start_utc": iso_utc_seconds(np.datetime64(worst["start_utc"], "ns")),
        "data_returned_GB": float(worst["data_returned_GB"]),
        "night_science_h": float(worst["night_science_h"]),
        "dawn_soc": float(worst["dawn_soc"]),
        "why": f"{worst['day_pass_h']:.0f} h of relay by day and {worst['night_pass_h']:.0f} h"
        " by night",
    }
    summary["elapsed_s"] = _time.perf_counter() - t_start
    return ConOpsResult(
        series=series,
        phases=phases,
        switches=switches,
        passes=passes,
        table=table,
        summary=summary,
    )


def _plan_mission(lc, passes, modes, bat, limits, rates, planner, pv, frac, soc0, once, tries):
    """Solve the mission plan, simulate it, correct and re-solve until the simulation keeps
    every constraint (dawn SOC, no safe mode, SSD below full) with the dawns close to the
    target; returns the feasible plan that returned the most data (else the last)."""
    from lusee_sim.planner import MissionCorrections, MissionInputs, plan_mission

    n = lc.n_cycles
    cap = float(bat.capacity_Wh)
    inputs = MissionInputs(
        pv_power_W=pv,
        pass_fraction=frac,
        data=rates,
        storage_full_fraction=limits.storage_full_fraction,
        tx_min_soc=limits.tx_min_soc,
        soc0=soc0,
    )
    corr = MissionCorrections(np.zeros(n), np.zeros(n))
    full_GB = limits.storage_full_fraction * rates.capacity_GB
    best = last = None
    history = []
    for it in range(1, tries + 1):
        table, plan = plan_mission(lc, passes, modes, bat, limits.soc_floor, planner, inputs, corr)
        if plan.method != "mission":  # the LP is infeasible
            if best is None and last is None:
                return None
            # the corrections overshot: halve them and solve again
            corr.energy_Wh = corr.energy_Wh / 2.0
            corr.data_GB = corr.data_GB / 2.0
            history.append({"run": it, "lp": "infeasible with the corrections: halved"})
            continue
        run = once(table)
        target = plan.target_dawn_soc
        dawn = _dawn_soc(run, lc, cap)
        safe_h = float((run.safe > 0).sum() * lc.step_h)
        peak = np.array([run.stored_GB[1:][lc.cycle == c].max() for c in range(1, n + 1)])
        returned = float(run.downlinked_GB.sum())
        ok = (
            float(np.nanmin(dawn)) >= target - 1e-9
            and safe_h == 0.0
            and float(peak.max()) < full_GB
            and float(run.lost_GB.sum()) == 0.0
        )
        history.append(
            {
                "run": it,
                "returned_GB": returned,
                "lowest_dawn_soc": float(np.nanmin(dawn)),
                "safe_mode_h": safe_h,
                "ssd_peak_GB": float(peak.max()),
                "feasible": ok,
            }
        )
        last = (table, plan, run)
        if ok and (best is None or returned > best[3]):
            best = (table, plan, run, returned)
        slack = dawn - target
        tight = ok and bool(np.all(slack[1:] < 0.01)) if n > 1 else ok
        if tight or it == tries:
            break
        # the measured misses become the next solve's corrections
        miss = np.where(slack < 0.0, -slack + 0.0025, np.where(slack > 0.01, -(slack - 0.005), 0))
        corr.energy_Wh = corr.energy_Wh + miss * cap
        over = peak - (full_GB - 0.25)
        corr.data_GB = corr.data_GB + np.where(over > 0.0, over + 0.1, 0.0)
        days = [
            float(run.tx_fraction[(lc.cycle == c) & lc.is_day].sum() * lc.step_h)
            for c in range(1, n + 1)
        ]
        corr.day_tx_h = np.array(days)
    table, plan, run = best[:3] if best is not None else last
    notes = list(plan.notes)
    if modes.bus_load_W("Science") <= modes.bus_load_W("Powersave"):
        notes.append("Science draws no more than Powersave: the duty cycle saves nothing")
    if best is None:
        notes.append(
            f"no mission plan kept every constraint in {len(history)} run(s): the last is used"
        )
    plan = Plan(**{**plan.__dict__, "iterations": len(history), "notes": notes, "runs": history})
    return table, plan, run


def _dawn_soc(run: _Run, lc: LunarCycles, capacity_Wh: float) -> NDArray[np.float64]:
    """(n_cycles,) SOC at the end of each night (the last step before sunrise)."""
    out = []
    for c in range(1, lc.n_cycles + 1):
        k = np.flatnonzero((lc.cycle == c) & ~lc.is_day)
        out.append(run.stored_Wh[k[-1] + 1] / capacity_Wh if k.size else np.nan)
    return np.array(out)


def _series(lc, run: _Run, modes: ModeSet, pv, sun_up, frac, bat) -> pd.DataFrame:
    from lusee_sim.battery import loaded_bus_voltage_V

    soc = run.stored_Wh / bat.capacity_Wh
    comp = modes.component_power_W(run.mode, run.tx_fraction)
    reason = np.array(
        ["; ".join(r for b, r in enumerate(_REASONS) if m & (1 << b)) for m in range(16)],
        dtype=object,
    )[run.safe]
    cols: dict[str, Any] = {
        "time_utc": lc.times,
        "cycle": lc.cycle,
        "phase": np.where(lc.is_day, "day", "night"),
        "hours_from_event": lc.hours,
        "day": sun_up,
        "mode": np.array(MODE_NAMES, dtype=object)[run.mode],
        "safe_reason": reason,
    }
    if "heater" in modes.components:  # the thermostat's share of the step
        comp[:, modes.components.index("heater")] = run.heater_W
    for j, c in enumerate(modes.components):
        cols[f"power_{c}_W"] = comp[:, j]
    dt = lc.step_h
    cols.update(
        {
            "load_W": run.load_W,
            "pv_power_W": np.asarray(pv, float),
            "pv_used_W": run.pv_to_bus_W - run.flows["spilled"] / dt,
            "pv_spilled_W": run.flows["spilled"] / dt,
            "battery_bus_W": (run.flows["energy_in"] - run.flows["energy_out"]) / dt,
            "battery_store_W": run.flows["moved"] / dt,
            "soc": soc[1:],
            "bus_voltage_V": loaded_bus_voltage_V(soc[:-1], run.flows["moved"], dt),
            "stored_GB": run.stored_GB[1:],
            "downlinked_GB": run.downlinked_GB,
            "data_lost_GB": run.lost_GB,
            "enclosure_temperature_C": run.temperature_C[1:],
            "battery_temperature_C": run.battery_temperature_C[1:],
            "heater_W": run.heater_W,
            "heater_on": run.heater_on,
            "battery_out_of_range": (run.battery_temperature_C[:-1] < bat.operating_range_C[0])
            | (run.battery_temperature_C[:-1] > bat.operating_range_C[1]),
            "pass_fraction": frac,
            "in_pass": frac > 0.0,
            "tx_fraction": run.tx_fraction,
            "spectrometer_on": modes.spectrometer_on[run.mode],
            "unserved_Wh": run.flows["unserved"],
            "spilled_Wh": run.flows["spilled"],
        }
    )
    return pd.DataFrame(cols)


def _phases(lc: LunarCycles, run: _Run, series: pd.DataFrame, bat) -> pd.DataFrame:
    dt = lc.step_h
    soc_end = series["soc"].to_numpy()
    full = soc_end >= bat.soc_max - 1e-9
    safe_on = run.safe > 0
    entries = np.concatenate([[safe_on[0]], safe_on[1:] & ~safe_on[:-1]])
    spectro = series["spectrometer_on"].to_numpy()
    science = MODE_NAMES.index("Science")
    rows = []
    for c in range(1, lc.n_cycles + 1):
        for day in (True, False):
            k = np.flatnonzero((lc.cycle == c) & (lc.is_day == day))
            if k.size == 0:
                continue
            tx = run.tx_fraction[k]
            first_tx = np.flatnonzero(tx > 0)
            soc_start = run.stored_Wh[k[0]] / bat.capacity_Wh
            rows.append(
                {
                    "cycle": c,
                    "phase": "day" if day else "night",
                    "start_utc": lc.times[k[0]],
                    "length_h": k.size * dt,
                    "science_h": float((run.mode[k] == science).sum() * dt),
                    "spectrometer_h": float(spectro[k].sum() * dt),
                    "spectrometer_duty": float(spectro[k].mean()),
                    "tx_h": float(tx.sum() * dt),
                    "first_tx_h": float(lc.hours[k[first_tx[0]]]) if first_tx.size else None,
                    "data_produced_GB": float(run.produced_GB[k].sum()),
                    "data_returned_GB": float(run.downlinked_GB[k].sum()),
                    "data_lost_GB": float(run.lost_GB[k].sum()),
                    "stored_end_GB": float(run.stored_GB[k[-1] + 1]),
                    "soc_start": float(soc_start),
                    "soc_end": float(soc_end[k[-1]]),
                    "min_soc": float(min(soc_start, soc_end[k].min())),
                    "max_soc": float(max(soc_start, soc_end[k].max())),
                    "full_charge_h": float(full[k].sum() * dt),
                    "safe_mode_entries": int(entries[k].sum()),
                    "safe_mode_h": float(safe_on[k].sum() * dt),
                    "pv_available_Wh": float(series["pv_power_W"].to_numpy()[k].sum() * dt),
                    "pv_used_Wh": float(series["pv_used_W"].to_numpy()[k].sum() * dt),
                    "battery_out_of_range_h": float(
                        series["battery_out_of_range"].to_numpy()[k].sum() * dt
                    ),
                    "load_energy_Wh": float(run.load_W[k].sum() * dt),
                    "unserved_Wh": float(run.flows["unserved"][k].sum()),
                    "min_temperature_C": float(run.temperature_C[k + 1].min()),
                    "max_temperature_C": float(run.temperature_C[k + 1].max()),
                    "min_battery_temperature_C": float(run.battery_temperature_C[k + 1].min()),
                    "max_battery_temperature_C": float(run.battery_temperature_C[k + 1].max()),
                    "heater_Wh": float(run.heater_W[k].sum() * dt),
                }
            )
    return pd.DataFrame(rows)


def _summary(name, lc, run, phases, switches, passes, table, plan, bat) -> dict[str, Any]:
    f = run.flows
    dt = lc.step_h
    fs = math.fsum
    pv_in = fs(run.pv_to_bus_W * dt)
    load = fs(run.load_W * dt)
    balance = {
        "pv_to_bus_Wh": pv_in,
        "load_Wh": load,
        "charged_Wh": fs(f["energy_in"]),
        "discharged_Wh": fs(f["energy_out"]),
        "spilled_Wh": fs(f["spilled"]),
        "unserved_Wh": fs(f["unserved"]),
        "conversion_losses_Wh": fs(f["losses"]),
        "self_discharge_Wh": fs(f["self_discharge"]),
        "delta_stored_Wh": float(run.stored_Wh[-1] - run.stored_Wh[0]),
    }
    nights = phases[phases["phase"] == "night"]
    days = phases[phases["phase"] == "day"]
    changes = (switches["from_mode"] != switches["to_mode"]) & (switches["from_mode"] != "")
    return {
        "scenario": name,
        "cycles": lc.n_cycles,
        "start_utc": iso_utc_seconds(lc.times[0]),
        "stop_utc": iso_utc_seconds(lc.times[-1]),
        "step_h": dt,
        "table_source": table.source,
        "plan": None if plan is None else dict(plan.__dict__),
        "relay_passes": len(passes),
        "night_length_h": [float(x) for x in lc.night_hours()],
        "science_h_per_night": [float(x) for x in nights["science_h"]],
        "dawn_soc": [float(x) for x in nights["soc_end"]],
        "min_soc": float(phases["min_soc"].min()),
        "data_returned_GB": float(phases["data_returned_GB"].sum()),
        "data_produced_GB": float(phases["data_produced_GB"].sum()),
        "data_lost_GB": float(phases["data_lost_GB"].sum()),
        "full_charge_h_per_day": [float(x) for x in days["full_charge_h"]],
        "first_tx_h_per_day": [
            None if x is None or pd.isna(x) else float(x) for x in days["first_tx_h"]
        ],
        "safe_mode_entries": int(phases["safe_mode_entries"].sum()),
        "safe_mode_h": float(phases["safe_mode_h"].sum()),
        "mode_switches": int(changes.sum()),
        "pv_available_Wh": float(phases["pv_available_Wh"].sum()),
        "pv_used_Wh": float(phases["pv_used_Wh"].sum()),
        "battery_out_of_range_h": float(phases["battery_out_of_range_h"].sum()),
        "battery_range_C": list(bat.operating_range_C),
        "min_temperature_C": float(phases["min_temperature_C"].min()),
        "max_temperature_C": float(phases["max_temperature_C"].max()),
        "min_battery_temperature_C": float(phases["min_battery_temperature_C"].min()),
        "max_battery_temperature_C": float(phases["max_battery_temperature_C"].max()),
        "heater_Wh": float(phases["heater_Wh"].sum()),
        "battery_thermal_node": run.out_of_range is not None,
        "battery_out_of_range": _out_of_range_rows(lc, run, bat),
        "energy_balance": balance,
        "phases": jsonable(phases.to_dict("records")),
    }


def seasonal_view(series: pd.DataFrame, phases: pd.DataFrame, step_h: float) -> pd.DataFrame:
    """One row per lunation: the relay's pass hours by day and by night, data produced,
    returned and stored, science hours, dawn SOC, lowest battery temperature.

    Columns: ``cycle``, ``start_utc``, ``day_pass_h``, ``night_pass_h`` [h] (the relay in
    view), ``day_tx_h``, ``night_tx_h`` [h], ``data_produced_GB``, ``data_returned_GB``,
    ``stored_end_GB`` (at the next sunrise) [GB], ``science_h`` (Science mode) and
    ``night_science_h`` [h], ``dawn_soc`` [-], ``min_battery_temperature_C``,
    ``min_night_battery_temperature_C`` [C], ``safe_mode_h`` [h].
    """
    rows = []
    frac = series["pass_fraction"].to_numpy()
    cyc = series["cycle"].to_numpy()
    day = series["phase"].to_numpy() == "day"
    for c, g in phases.groupby("cycle", sort=True):
        d = g[g["phase"] == "day"]
        n = g[g["phase"] == "night"]
        in_c = cyc == c
        night_t = series["battery_temperature_C"].to_numpy()[in_c & ~day]
        rows.append(
            {
                "cycle": int(c),
                "start_utc": g["start_utc"].iloc[0],
                "day_pass_h": float(frac[in_c & day].sum() * step_h),
                "night_pass_h": float(frac[in_c & ~day].sum() * step_h),
                "day_tx_h": float(d["tx_h"].sum()),
                "night_tx_h": float(n["tx_h"].sum()),
                "data_produced_GB": float(g["data_produced_GB"].sum()),
                "data_returned_GB": float(g["data_returned_GB"].sum()),
                "stored_end_GB": float(g["stored_end_GB"].iloc[-1]),
                "science_h": float(g["science_h"].sum()),
                "night_science_h": float(n["science_h"].sum()),
                "dawn_soc": float(n["soc_end"].iloc[0]) if len(n) else float("nan"),
                "min_battery_temperature_C": float(g["min_battery_temperature_C"].min()),
                "min_night_battery_temperature_C": float(night_t.min())
                if night_t.size
                else float("nan"),
                "safe_mode_h": float(g["safe_mode_h"].sum()),
            }
        )
    return pd.DataFrame(rows)


def _out_of_range_rows(lc: LunarCycles, run: _Run, bat) -> list[dict[str, Any]]:
    """The battery's out-of-range stretches: when (exact with the thermal node, else by
    step), how far, and why (the phase, the modes and the enclosure temperature)."""
    dt_s = lc.step_h * 3600.0
    lo, hi = bat.operating_range_C
    if run.out_of_range is not None:
        spans = [
            (o.reason, o.start_s, o.end_s, o.start_step, o.end_step, o.extreme_C)
            for o in run.out_of_range
        ]
    else:  # the enclosure stands for the battery: stretches of whole steps
        tb = run.battery_temperature_C[:-1]
        spans = []
        for reason, out in (("below_min", tb < lo), ("above_max", tb > hi)):
            edges = np.flatnonzero(np.diff(np.concatenate([[0], out.astype(int), [0]])))
            for a, b in zip(edges[::2], edges[1::2], strict=True):
                ext = float(tb[a:b].min() if reason == "below_min" else tb[a:b].max())
                spans.append((reason, a * dt_s, b * dt_s, int(a), int(b - 1), ext))
        spans.sort(key=lambda r: r[1])
    rows = []
    t0 = lc.times[0]
    for reason, s0, s1, k0, k1, ext in spans:
        k = np.arange(k0, k1 + 1)
        day = lc.is_day[k]
        phase = "day" if day.all() else "night" if not day.any() else "day and night"
        names, counts = np.unique(run.mode[k], return_counts=True)
        order = np.argsort(-counts)
        modes_txt = ", ".join(
            f"{MODE_NAMES[names[j]]} {counts[j] / k.size:.0%}" for j in order[:3]
        )
        t_enc = float(run.temperature_C[k].mean())
        heater = float(run.heater_W[k].mean())
        limit = lo if reason == "below_min" else hi
        if reason == "above_max":
            why = (
                f"the enclosure at {t_enc:.1f} C on average ({phase}; {modes_txt}) holds the "
                f"battery above {limit:g} C"
            )
        else:
            why = (
                f"the enclosure at {t_enc:.1f} C on average ({phase}; {modes_txt}); heater "
                f"{heater:.2f} W on average: not enough to hold {limit:g} C"
            )
        rows.append(
            {
                "reason": reason,
                "start_utc": iso_utc_seconds(t0 + np.timedelta64(round(s0 * 1e9), "ns")),
                "end_utc": iso_utc_seconds(t0 + np.timedelta64(round(s1 * 1e9), "ns")),
                "cycle": int(lc.cycle[k0]),
                "phase": phase,
                "hours": (s1 - s0) / 3600.0,
                "extreme_C": float(ext),
                "why": why,
            }
        )
    return rows


def format_conops(result: ConOpsResult) -> str:
    """A short text report of a ConOps run: the plan, then one line per day and night."""
    s = result.summary
    lines = [
        f"ConOps: {s['cycles']} lunar cycle(s) from {s['start_utc']}, step "
        f"{s['step_h'] * 60:g} min, table: {s['table_source']}, {s['relay_passes']} relay passes"
    ]
    plan = s.get("plan")
    if plan:
        lines.append(
            f"plan: night duty {plan['night_duty']:.1%} (first night "
            f"{plan['first_night_duty']:.1%}), dawn SOC target "
            f"{plan['target_dawn_soc']:.0%}, check-ins at "
            + (", ".join(f"{h:.1f} h" for h in plan["checkins_h"]) or "none")
            + f", {plan['iterations']} run(s)"
            + (
                " (mission planner: the median night; per cycle below)"
                if plan.get("method") == "mission"
                else ""
            )
        )
        lines.extend(f"note: {n}" for n in plan["notes"])
    lines.append(
        "cycle phase   length_h science_h  tx_h  returned_GB  min_soc  end_soc  full_h  "
        "safe(h)  T_min..T_max C"
    )
    for r in s["phases"]:
        lines.append(
            f"{r['cycle']:>5} {r['phase']:<6} {r['length_h']:>9.2f} {r['science_h']:>9.2f} "
            f"{r['tx_h']:>5.1f} {r['data_returned_GB']:>12.3f} {r['min_soc']:>8.1%} "
            f"{r['soc_end']:>8.1%} {r['full_charge_h']:>7.1f} {r['safe_mode_entries']:>2d}"
            f"({r['safe_mode_h']:>4.0f})  "
            f"{r['min_temperature_C']:.1f}..{r['max_temperature_C']:.1f}"
        )
    b = s["energy_balance"]
    lines.append(
        f"energy: PV used {s['pv_used_Wh'] / 1e3:.2f} of {s['pv_available_Wh'] / 1e3:.2f} kWh "
        f"available (spilled with the battery full {b['spilled_Wh'] / 1e3:.2f} kWh), load "
        f"{b['load_Wh'] / 1e3:.2f} kWh, unserved {b['unserved_Wh']:.1f} Wh; data "
        f"returned {s['data_returned_GB']:.2f} of {s['data_produced_GB']:.2f} GB, lost "
        f"{s['data_lost_GB']:.2f} GB; safe-mode entries {s['safe_mode_entries']} "
        f"({s['safe_mode_h']:.1f} h); battery outside {s['battery_range_C'][0]:g}.."
        f"{s['battery_range_C'][1]:g} C for {s['battery_out_of_range_h']:.1f} h"
    )
    if s.get("seasons"):
        lines.append(
            "season: cycle start       pass_h day/night  tx_h day/night  made_GB  returned_GB"
            "  stored_GB  science_h (night)  dawn_soc  T_batt_min C"
        )
        for r in s["seasons"]:
            lines.append(
                f"        {r['cycle']:>5} {str(r['start_utc'])[:10]} {r['day_pass_h']:>6.0f} /"
                f"{r['night_pass_h']:>4.0f} {r['day_tx_h']:>9.0f} /{r['night_tx_h']:>4.0f}"
                f" {r['data_produced_GB']:>8.2f} {r['data_returned_GB']:>12.2f}"
                f" {r['stored_end_GB']:>10.2f} {r['science_h']:>10.1f}"
                f" ({r['night_science_h']:.1f})"
                f" {r['dawn_soc']:>9.1%} {r['min_battery_temperature_C']:>9.1f}"
            )
        w = s["worst_cycle"]
        lines.append(
            f"year: {s['science_h']:.0f} science hours ({s['night_science_h']:.0f} at night), "
            f"{s['data_returned_GB']:.2f} GB returned; worst cycle {w['cycle']} (from "
            f"{w['start_utc']}): {w['data_returned_GB']:.2f} GB returned, {w['why']}"
        )
    oor = s.get("battery_out_of_range", [])
    if oor:
        by: dict[tuple[str, str], float] = {}
        for r in oor:
            by[(r["reason"], r["phase"])] = by.get((r["reason"], r["phase"]), 0.0) + r["hours"]
        worst = max(oor, key=lambda r: r["hours"])
        lines.append(
            "battery out of range: "
            + ", ".join(f"{a.replace('_', ' ')} ({b}) {h:.1f} h" for (a, b), h in by.items())
            + f"; longest from {worst['start_utc']} ({worst['hours']:.1f} h, extreme "
            f"{worst['extreme_C']:.1f} C): {worst['why']}"
        )
    if s.get("battery_thermal_node"):
        lines.append(
            f"battery node: {s['min_battery_temperature_C']:.1f}.."
            f"{s['max_battery_temperature_C']:.1f} C, heater {s['heater_Wh']:.0f} Wh"
        )
    return "\n".join(lines)
