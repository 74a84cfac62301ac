"""Mission planner and the battery's thermal node in the ConOps: a constructed optimum,
balances over a year, the heater at night, per-cycle tables, perturbations."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest
from lusee_sim.battery_thermal import battery_temperature
from lusee_sim.conops import operate_conops
from lusee_sim.conops_table import ConOpsTable, read_conops_table
from lusee_sim.relay import pass_fraction

from lusee.params import (
    battery_parameters,
    battery_thermal,
    conops_limits,
    data_rates,
    enclosure_thermal,
    mode_set,
    planner_settings,
)
from lusee.scenario import load_scenario
from tests.test_conops import _cycles, _pv

NS = 3_600_000_000_000


def _night_passes(lc, cycle: int, starts_h, length_h: float) -> pd.DataFrame:
    """Passes only in one night: ``starts_h`` hours after that cycle's sunset."""
    s = lc.sunset[cycle - 1] + (np.asarray(starts_h) * NS).astype("timedelta64[ns]")
    return pd.DataFrame({"start_utc": s, "end_utc": s + np.timedelta64(int(length_h * NS), "ns")})


def _operate(lc, passes, scenario, **kw):
    sc = scenario
    frac = pass_fraction(lc.times, f"{int(lc.step_h * 60)}min", passes)
    return operate_conops(
        lc,
        _pv(lc),
        lc.is_day,
        frac,
        passes,
        mode_set(sc),
        battery_parameters(sc),
        enclosure_thermal(sc),
        conops_limits(sc),
        data_rates(sc),
        planner_settings(sc),
        soc0=sc["conops.initial_soc"],
        battery_thermal=battery_thermal(sc),
        **kw,
    )


def test_planner_transmits_in_every_night_pass_when_only_nights_have_passes() -> None:
    # 3 cycles; the relay is in view only in the second night, 4 passes of 3 h on the grid,
    # and the battery can afford them: the optimum returns all 12 pass hours of data
    lc = _cycles(3)
    passes = _night_passes(lc, 2, [50.0, 100.0, 150.0, 200.0], 3.0)
    sc = load_scenario(None)
    res = _operate(lc, passes, sc)
    rate_GB_h = sc["data.downlink_kB_s"] * 3600.0 / 1e6
    assert res.summary["data_returned_GB"] == pytest.approx(12.0 * rate_GB_h, abs=1e-9)
    assert res.summary["safe_mode_h"] == 0.0
    target = sc["conops.soc_floor"] + sc["conops.dawn_margin"]
    assert min(res.summary["dawn_soc"]) >= target - 1e-9
    night2 = res.phases[(res.phases["cycle"] == 2) & (res.phases["phase"] == "night")].iloc[0]
    assert night2["tx_h"] == pytest.approx(12.0, abs=1e-9)
    # the least night science is kept beside the TX
    assert night2["science_h"] >= sc["conops.min_night_duty"] * (night2["length_h"] - 12.0) - 1.0
    # the per-cycle planner (day TX only) returns nothing on the same inputs
    cyc = _operate(lc, passes, sc.with_overrides({"conops.planner": "cycle"}))
    assert cyc.summary["data_returned_GB"] == 0.0


def test_planner_transmits_at_night_where_the_ssd_needs_it(tmp_path) -> None:
    # a 10 GB SSD, 2.5 kB/s science and no day passes: without night TX the SSD fills in
    # the third day (the per-cycle planner's safe mode); the mission planner transmits in
    # the second night and never fills it
    lc = _cycles(3)
    passes = pd.concat(
        [_night_passes(lc, c, np.arange(10.0, 340.0, 11.0), 3.0) for c in (1, 2, 3)]
    )
    sc = load_scenario(None).with_overrides(
        {"data.capacity_GB": 10.0, "data.spectrometer_kB_s": 2.5, "conops.min_night_duty": 0.1}
    )
    res = _operate(lc, passes, sc)
    assert res.summary["plan"]["method"] == "mission"
    full = sc["conops.storage_full_fraction"] * 10.0
    assert res.series["stored_GB"].max() < full
    assert res.summary["safe_mode_h"] == 0.0 and res.summary["data_lost_GB"] == 0.0
    nights = res.phases[res.phases["phase"] == "night"]
    assert nights["tx_h"].iloc[1] > 0
    target = sc["conops.soc_floor"] + sc["conops.dawn_margin"]
    assert min(res.summary["dawn_soc"]) >= target - 1e-9
    cyc = _operate(lc, passes, sc.with_overrides({"conops.planner": "cycle"}))
    assert cyc.series["stored_GB"].max() >= full and cyc.summary["safe_mode_h"] > 0
    # the table is per cycle, editable and re-runnable: read back, the same run
    path = res.table.write(tmp_path / "plan.csv")
    again = _operate(lc, passes, sc, table=read_conops_table(path))
    pd.testing.assert_frame_equal(again.series, res.series)


def test_table_rows_for_one_cycle_replace_all_and_first() -> None:
    lc = _cycles(3)
    rows = [
        ("all", "sunrise", 0.0, math.inf, "Maintenance"),
        ("all", "sunset", 0.0, math.inf, "Powersave"),
        ("first", "sunset", 0.0, math.inf, "Science"),
        ("3", "sunset", 0.0, 10.0, "Science"),
        ("3", "sunset", 10.0, math.inf, "Powersave"),
    ]
    table = ConOpsTable.from_frame(
        pd.DataFrame(rows, columns=["cycles", "from", "start_h", "end_h", "mode"])
    )
    code = table.schedule(lc)
    night = ~lc.is_day
    sci = 2  # Science
    assert np.all(code[night & (lc.cycle == 1)] == sci)
    assert not np.any(code[night & (lc.cycle == 2)] == sci)
    assert np.sum(code[night & (lc.cycle == 3)] == sci) == 10


def _seasonal_passes(lc, every_h: float = 6.0, length_h: float = 4.0) -> pd.DataFrame:
    """Passes every ``every_h`` whose share in the day moves into the night and back over
    the cycles, as Lunar Pathfinder's do over a year."""
    total = (lc.times[-1] - lc.times[0]).astype(np.int64) / NS
    start_h = 2.3 + np.arange(int(total // every_h)) * every_h
    t = lc.times[0] + (start_h * NS).astype(np.int64).astype("timedelta64[ns]")
    k = np.searchsorted(lc.times, t, side="right") - 1
    cyc, day = lc.cycle[k], lc.is_day[k]
    w = 0.5 + 0.3 * np.cos(2 * np.pi * (cyc - 1) / lc.n_cycles)  # day share of the passes
    slot = np.arange(t.size) % 20 / 20.0
    keep = np.where(day, slot < w, slot < 1.0 - w)
    t = t[keep]
    return pd.DataFrame({"start_utc": t, "end_utc": t + np.timedelta64(int(length_h * NS), "ns")})


@pytest.fixture(scope="module")
def year():
    # 13 synthetic lunations at 1 h with the relay's passes moving from the day into
    # the night and back
    lc = _cycles(13)
    sc = load_scenario(None)
    return sc, _operate(lc, _seasonal_passes(lc), sc)


def test_year_plan_balances_close(year) -> None:
    sc, res = year
    b = res.summary["energy_balance"]
    scale = b["load_Wh"]
    served = b["load_Wh"] - b["unserved_Wh"]
    assert b["pv_to_bus_Wh"] + b["discharged_Wh"] - served - b["charged_Wh"] - b[
        "spilled_Wh"
    ] == pytest.approx(0.0, abs=1e-9 * scale)
    eta_c, eta_d = sc["battery.charge_efficiency"], sc["battery.discharge_efficiency"]
    stored = eta_c * b["charged_Wh"] - b["discharged_Wh"] / eta_d - b["self_discharge_Wh"]
    assert stored - b["delta_stored_Wh"] == pytest.approx(0.0, abs=1e-9 * scale)
    cap = sc["battery.capacity_Wh"]
    soc_change = (res.series["soc"].iloc[-1] - sc["conops.initial_soc"]) * cap
    assert soc_change - b["delta_stored_Wh"] == pytest.approx(0.0, abs=1e-9 * cap)
    d = res.phases
    change = res.series["stored_GB"].iloc[-1] - sc["data.initial_GB"]
    made = d["data_produced_GB"].sum() - d["data_lost_GB"].sum() - d["data_returned_GB"].sum()
    assert made - change == pytest.approx(0.0, abs=1e-9)
    # the year is sustainable: no safe mode, the SSD never full, every dawn on target
    assert res.summary["safe_mode_h"] == 0.0
    assert (
        res.series["stored_GB"].max() < sc["conops.storage_full_fraction"] * sc["data.capacity_GB"]
    )
    target = sc["conops.soc_floor"] + sc["conops.dawn_margin"]
    assert min(res.summary["dawn_soc"]) >= target - 1e-9
    assert res.summary["plan"]["method"] == "mission"
    # the passes moved into the night: the planner transmits there in those cycles
    seasons = pd.DataFrame(res.summary["seasons"])
    assert (
        seasons.loc[seasons["night_pass_h"] > 2 * seasons["day_pass_h"], "night_tx_h"].gt(0).all()
    )


def test_heater_keeps_the_battery_in_range_at_night(year) -> None:
    sc, res = year
    s = res.series
    night = s["phase"] == "night"
    lo = sc["battery.temperature_min_C"]
    assert s.loc[night, "battery_temperature_C"].min() >= lo
    assert not any(r["reason"] == "below_min" for r in res.summary["battery_out_of_range"])
    assert res.summary["heater_Wh"] >= 0.0


def test_colder_night_needs_the_heater() -> None:
    # nights 8 K colder: an 8 W heater (the node's design value) holds the battery above
    # its minimum at night, the 1 W default holds it at most P / G = 2 K above the
    # enclosure, and without a heater it falls further
    lc = _cycles(2)
    passes = _night_passes(lc, 2, [50.0], 3.0)
    base = load_scenario(None)
    cold = {"thermal.night_temperature_C": [t - 8.0 for t in base["thermal.night_temperature_C"]]}
    warm = _operate(
        lc, passes, base.with_overrides({**cold, "loads.component_power_W": {"heater": 8.0}})
    )
    small = _operate(lc, passes, base.with_overrides(cold))
    bare = _operate(
        lc,
        passes,
        base.with_overrides({**cold, "loads.component_power_W": {"heater": 0.0}}),
    )
    night = warm.series["phase"] == "night"
    lo = base["battery.temperature_min_C"]
    assert warm.series.loc[night, "battery_temperature_C"].min() >= lo
    assert warm.series["heater_W"].sum() > 0
    t_small = small.series.loc[night, "battery_temperature_C"].min()
    t_bare = bare.series.loc[night, "battery_temperature_C"].min()
    assert t_bare < t_small < lo
    assert any(r["reason"] == "below_min" for r in bare.summary["battery_out_of_range"])


def test_node_in_the_conops_is_the_standalone_node() -> None:
    # the ConOps steps the same node as lusee_sim.battery_thermal.battery_temperature
    lc = _cycles(1)
    sc = load_scenario(None)
    res = _operate(lc, _night_passes(lc, 1, [50.0], 3.0), sc)
    s = res.series
    enc = s["enclosure_temperature_C"].to_numpy()  # end of each step = start of the next
    node = battery_thermal(sc)
    enabled = np.isin(s["mode"].to_numpy(), ["Powersave", "SafeSurvival", "SafeContact"])
    ref = battery_temperature(
        enc[:-1],
        lc.step_h * 3600.0,
        node,
        heater_enabled=enabled[1:],
        t0_C=float(s["battery_temperature_C"].iloc[0]),
        heater_on0=bool(s["heater_on"].iloc[0]),
    )
    got = s["battery_temperature_C"].to_numpy()[1:]
    np.testing.assert_allclose(ref.temperature_C[1:], got, rtol=0, atol=1e-9)
    heater_W = s["heater_W"].to_numpy()[1:]
    np.testing.assert_allclose(ref.heater_power_W, heater_W, rtol=0, atol=1e-9)


def test_perturbations_name_the_first_broken_constraint(tmp_path) -> None:
    from lusee_sim.perturb import apply_perturbation, constraint_breaks, parse_perturbation
    from lusee_viz.figures import season_figure

    from lusee_geom.errors import InputError

    lc = _cycles(3)
    passes = _night_passes(lc, 2, [50.0, 100.0, 150.0, 200.0], 3.0)
    sc = load_scenario(None)
    res = _operate(lc, passes, sc)
    target = res.summary["plan"]["target_dawn_soc"]
    full = sc["conops.storage_full_fraction"] * sc["data.capacity_GB"]
    rng = (sc["battery.temperature_min_C"], sc["battery.temperature_max_C"])
    assert constraint_breaks(res, target, full, rng) == []
    frac = pass_fraction(lc.times, "60min", passes)

    def rerun(text):
        p = parse_perturbation(text)
        pv, f, th = apply_perturbation(p, lc, _pv(lc), frac, enclosure_thermal(sc))
        sc_p = sc
        out = operate_conops(
            lc, pv, lc.is_day, f, passes, mode_set(sc_p), battery_parameters(sc_p), th,
            conops_limits(sc_p), data_rates(sc_p), planner_settings(sc_p),
            soc0=sc_p["conops.initial_soc"], battery_thermal=battery_thermal(sc_p),
            table=res.table,
        )  # fmt: skip
        return out, f

    low_pv, _ = rerun("pv=0.6")
    breaks = constraint_breaks(low_pv, target, full, rng)
    assert breaks and breaks[0]["constraint"] in ("dawn SOC", "safe mode")
    dawn = next(b for b in breaks if b["constraint"] == "dawn SOC")
    assert dawn["by"] == pytest.approx(100 * (target - min(low_pv.summary["dawn_soc"])))
    cold, _ = rerun("colder-night=8")
    first = constraint_breaks(cold, target, full, rng)[0]
    assert first["constraint"] == "safe mode" and "temperature below min" in first["detail"]
    missed, f = rerun("missed-week=2")
    week = (lc.times >= lc.sunset[1]) & (lc.times < lc.sunset[1] + np.timedelta64(168, "h"))
    assert f[week].sum() == 0.0 and f[~week].sum() == pytest.approx(frac[~week].sum())
    assert missed.summary["data_returned_GB"] < res.summary["data_returned_GB"]
    for bad in ("pv", "warp=2", "pv=-1", "missed-week=soon"):
        with pytest.raises(InputError, match="--perturb"):
            parse_perturbation(bad)
    # the year figure draws the seasonal view
    png = season_figure(
        pd.DataFrame(res.summary["seasons"]), tmp_path / "year.png", target_dawn_soc=target
    )
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert len(res.summary["seasons"]) == 3
    s3 = res.summary["seasons"][1]
    assert s3["night_pass_h"] == pytest.approx(12.0) and s3["day_pass_h"] == 0.0
