"""ConOps simulator: energy conservation, planner, relay passes, safe modes, tables, CLI."""

from __future__ import annotations

import json
import math
import re
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from lusee_sim.battery import BatteryParameters
from lusee_sim.conops import ConOpsLimits, simulate_conops
from lusee_sim.conops_table import ConOpsTable, LunarCycles, read_conops_table
from lusee_sim.instrument import MODE_NAMES
from lusee_sim.planner import plan_conops
from lusee_sim.relay import pass_fraction
from lusee_sim.thermal import DataRates, EnclosureThermal

from lusee.chain import ModelChain
from lusee.cli import main
from lusee.params import battery_parameters, mode_set
from lusee.scenario import load_scenario
from lusee_geom.errors import InputError

HOURLY = {"time.step": "1h"}
T0 = np.datetime64("2030-01-01T00:00", "ns")


def _cycles(n: int = 2, day_h: float = 354.0, night_h: float = 354.0, step_h: float = 1.0):
    """Synthetic lunar cycles: sunrise at T0, then day_h of day and night_h of night."""
    ns = 3_600_000_000_000
    period = day_h + night_h
    rises = T0 + (np.arange(n + 1) * period * ns).astype("timedelta64[ns]")
    sets = rises[:-1] + np.timedelta64(int(day_h * ns), "ns")
    n_t = round(n * period / step_h)
    times = T0 + (np.arange(n_t) * step_h * ns).astype(np.int64).astype("timedelta64[ns]")
    h = (times - T0).astype(np.int64) / ns
    cyc = (h // period).astype(int) + 1
    phase_h = h - (cyc - 1) * period
    is_day = phase_h < day_h
    hours = np.where(is_day, phase_h, phase_h - day_h)
    return LunarCycles(
        times=times,
        step_h=step_h,
        sunrise=rises,
        sunset=sets,
        cycle=cyc,
        is_day=is_day,
        hours=hours,
    )


def _pv(lc: LunarCycles, peak_W: float = 80.0) -> np.ndarray:
    day_h = float(lc.day_hours()[0])
    return np.where(lc.is_day, peak_W * np.sin(np.pi * lc.hours / day_h) ** 0.5, 0.0)


def _passes(lc: LunarCycles, every_h: float = 11.0, length_h: float = 3.0) -> pd.DataFrame:
    ns = 3_600_000_000_000
    start = lc.times[0] + np.timedelta64(int(2.3 * ns), "ns")
    total = (lc.times[-1] - lc.times[0]).astype(np.int64) / ns
    k = np.arange(int(total // every_h))
    s = start + (k * every_h * ns).astype(np.int64).astype("timedelta64[ns]")
    e = s + np.timedelta64(int(length_h * ns), "ns")
    return pd.DataFrame({"start_utc": s, "end_utc": e})


def _table(day_mode="Maintenance", night=(("Science", 0, 100), ("Powersave", 100, math.inf))):
    rows = [("all", "sunrise", 0.0, math.inf, day_mode)]
    rows += [("all", "sunset", a, b, m) for m, a, b in night]
    frame = pd.DataFrame(rows, columns=["cycles", "from", "start_h", "end_h", "mode"])
    return ConOpsTable.from_frame(frame)


def _run(lc, table, scenario=None, **kw):
    sc = scenario or load_scenario(None)
    modes = mode_set(sc)
    passes = kw.pop("passes", _passes(lc))
    frac = pass_fraction(lc.times, f"{int(lc.step_h * 60)}min", passes)
    pv = kw.pop("pv", _pv(lc))
    return simulate_conops(lc, table.schedule(lc), pv, frac, modes, **kw), modes, frac


# ---------------------------------------------------------------------------
# The whole run on the ephemeris
# ---------------------------------------------------------------------------


@pytest.fixture(scope="module")
def two_cycles():
    sc = load_scenario(None).with_overrides({**HOURLY, "conops.planner": "cycle"})
    return sc, ModelChain(sc).conops(cycles=2)


def test_energy_is_conserved_over_two_cycles(two_cycles) -> None:
    sc, res = two_cycles
    b = res.summary["energy_balance"]
    scale = b["load_Wh"]
    # at the bus: PV in = load served + charged + spilled
    served = b["load_Wh"] - b["unserved_Wh"]
    assert b["pv_to_bus_Wh"] + b["discharged_Wh"] == pytest.approx(
        served + b["charged_Wh"] + b["spilled_Wh"], rel=1e-9
    )
    # in the store: eta_c in - out / eta_d - self-discharge = change in stored energy
    eta = sc["battery.charge_efficiency"]
    stored = eta * b["charged_Wh"] - b["discharged_Wh"] / eta - b["self_discharge_Wh"]
    assert stored == pytest.approx(b["delta_stored_Wh"], abs=1e-9 * scale)
    # and the series agrees with the totals
    s = res.series
    assert (s["load_W"].sum() * 1.0) == pytest.approx(b["load_Wh"], rel=1e-12)
    cap = sc["battery.capacity_Wh"]
    assert (s["soc"].iloc[-1] - sc["conops.initial_soc"]) * cap == pytest.approx(
        b["delta_stored_Wh"], abs=1e-6
    )
    # the SSD: produced - lost - downlinked = change in stored data
    d = res.phases
    produced = d["data_produced_GB"].sum()
    change = s["stored_GB"].iloc[-1] - sc["data.initial_GB"]
    assert produced - d["data_lost_GB"].sum() - d["data_returned_GB"].sum() == pytest.approx(
        change, abs=1e-12
    )


def test_run_is_deterministic(two_cycles) -> None:
    sc, res = two_cycles
    again = ModelChain(sc).conops(cycles=2)
    pd.testing.assert_frame_equal(res.series, again.series)
    pd.testing.assert_frame_equal(res.switches, again.switches)


def test_cycles_run_sunrise_to_sunrise(two_cycles) -> None:
    from lusee_geom.sun import sun_events

    sc, res = two_cycles
    ev = sun_events("2026-01-10", "2026-03-20", sc.site())
    rises = ev.loc[ev["event"] == "sunrise", "time_utc"].to_numpy("datetime64[ns]")
    t = res.series["time_utc"].to_numpy("datetime64[ns]")
    hour = np.timedelta64(1, "h")
    assert rises[0] <= t[0] < rises[0] + hour
    assert rises[2] - hour <= t[-1] < rises[2]
    assert list(res.phases["phase"]) == ["day", "night", "day", "night"]
    night = res.phases.loc[res.phases["phase"] == "night", "length_h"].to_numpy()
    assert night == pytest.approx(res.summary["night_length_h"], abs=1.0)


def test_planner_keeps_dawn_soc_above_floor_plus_margin(two_cycles) -> None:
    sc, res = two_cycles
    target = sc["conops.soc_floor"] + sc["conops.dawn_margin"]
    dawn = np.array(res.summary["dawn_soc"])
    assert dawn.min() >= target
    # not wastefully high after the conservative first night (the duty was not starved)
    assert dawn[1] <= target + 0.01
    plan = res.summary["plan"]
    assert plan["first_night_duty"] == pytest.approx(
        sc["conops.first_night_duty_factor"] * plan["night_duty"]
    )
    assert 0.1 < plan["night_duty"] < 0.9
    nights = res.phases[res.phases["phase"] == "night"]
    assert nights["science_h"].iloc[0] < nights["science_h"].iloc[1]
    assert res.summary["safe_mode_entries"] == 0


def test_night_observations_spread_uniformly(two_cycles) -> None:
    sc, res = two_cycles
    s = res.series
    night2 = s[(s["cycle"] == 2) & (s["phase"] == "night")]
    period = sc["conops.night_period_h"]
    block = np.floor(night2["hours_from_event"] / period)
    full = night2.groupby(block)["mode"].agg(lambda m: (m == "Science").sum())
    complete = full.iloc[:-1]  # the last block is cut by dawn
    assert complete.nunique() == 1  # the same science time in every period
    assert complete.iloc[0] > 0


def test_first_night_checkins_in_relay_passes(two_cycles) -> None:
    sc, res = two_cycles
    s = res.series
    first = s[(s["cycle"] == 1) & (s["phase"] == "night")]
    plan = res.summary["plan"]
    targets = [*sc["conops.checkin_h"], res.summary["night_length_h"][0] / 2]
    assert len(plan["checkins_h"]) == 3
    for target, got in zip(sorted(targets), plan["checkins_h"], strict=True):
        assert got >= target - 1e-9
    tx_night = s[(s["phase"] == "night") & (s["tx_fraction"] > 0)]
    assert set(tx_night["cycle"]) == {1}  # no night contact after the first night
    assert (tx_night["tx_fraction"] <= tx_night["pass_fraction"] + 1e-12).all()
    assert first["tx_fraction"].sum() > 0


def test_tx_only_in_passes_and_after_safe_dawn_soc(two_cycles) -> None:
    _sc, res = two_cycles
    s = res.series
    assert (s["tx_fraction"] <= s["pass_fraction"] + 1e-15).all()
    tx = s["tx_fraction"] > 0
    assert (s.loc[tx, "power_RF_TX_W"] > 0).all()
    assert (s.loc[~tx, "power_RF_TX_W"] == 0).all()


def test_tx_waits_at_dawn_until_safe_soc() -> None:
    lc = _cycles(1)
    run, _, frac = _run(lc, _table(), soc0=0.45)
    assert run.safe.max() == 0
    soc_start = run.stored_Wh[:-1] / BatteryParameters().capacity_Wh
    ready = np.flatnonzero(soc_start >= 0.5)[0]
    assert ready > 5  # a pass comes and goes before the SOC is safe
    assert frac[:ready].sum() > 1 and run.tx_fraction[:ready].sum() == 0
    day = lc.is_day
    after = np.arange(lc.times.size) >= ready
    np.testing.assert_array_equal(run.tx_fraction[day & after], frac[day & after])
    assert np.array(MODE_NAMES)[run.mode[day & after & (frac > 0)]].tolist() == [
        "Transmission"
    ] * int((day & after & (frac > 0)).sum())


def test_daytime_science_pauses_charging(two_cycles) -> None:
    _, res = two_cycles
    s = res.series
    sci_day = s[(s["mode"] == "Science") & (s["phase"] == "day")]
    assert len(sci_day) > 0
    assert (sci_day["pv_used_W"] == 0).all() and (sci_day["pv_spilled_W"] == 0).all()
    assert (sci_day["pv_power_W"] > 0).any()
    assert (sci_day["battery_bus_W"] <= 0).all()


# ---------------------------------------------------------------------------
# Constructed cases: safe modes
# ---------------------------------------------------------------------------


def test_battery_too_small_enters_and_leaves_safe_survival() -> None:
    lc = _cycles(2)
    sc = load_scenario(None)
    bat = BatteryParameters(capacity_Wh=1500.0)
    run, _, _ = _run(lc, _table(), sc, battery=bat, soc0=1.0)
    names = np.array(MODE_NAMES)[run.mode]
    soc_start = run.stored_Wh[:-1] / bat.capacity_Wh
    low = (run.safe & 1) > 0
    assert low.any()
    k = np.flatnonzero(low)[0]
    assert not lc.is_day[k] and names[k] == "SafeSurvival"
    assert soc_start[k] < 0.30 <= soc_start[k - 1]  # entered on the step the floor was crossed
    # stays safe through the night (no recovery at night), recovers by day above 40 %
    exits = np.flatnonzero(low[:-1] & ~low[1:]) + 1
    assert exits.size >= 1
    for j in exits:
        assert lc.is_day[j] and soc_start[j] >= 0.40
    reasons = [r for _, _, _, r in run.switches]
    assert "safe: soc below floor" in reasons and "cleared: soc below floor" in reasons


def test_hot_enclosure_enters_safe_contact_and_recovers() -> None:
    lc = _cycles(1)
    hot = EnclosureThermal(day_temperature_C=(40.0, 50.0, 60.0, 80.0))
    lim = ConOpsLimits(temperature_max_C=60.0, temperature_hysteresis_C=2.0)
    run, _, _ = _run(lc, _table(), thermal=hot, limits=lim, temperature0_C=45.0)
    names = np.array(MODE_NAMES)[run.mode]
    hot_flag = (run.safe & 4) > 0
    assert hot_flag.any()
    assert set(names[hot_flag]) == {"SafeContact"}
    t_start = run.temperature_C[:-1]
    k = np.flatnonzero(hot_flag)
    assert (t_start[k[0]] > 60.0) and (t_start[k[0] - 1] <= 60.0)
    exits = np.flatnonzero(hot_flag[:-1] & ~hot_flag[1:]) + 1
    assert exits.size >= 1 and (t_start[exits] <= 58.0).all()
    # the safe mode keeps it near the limit: above it only by one step's rise
    rise = np.max(np.diff(run.temperature_C))
    assert run.temperature_C.max() <= 60.0 + rise + 1e-9


def test_full_disk_stops_the_spectrometer_until_downlinked() -> None:
    lc = _cycles(2)
    rates = DataRates(capacity_GB=0.5)
    run, modes, _ = _run(lc, _table(), data=rates)
    full = (run.safe & 8) > 0
    assert full.any()
    k = np.flatnonzero(full)[0]
    assert run.stored_GB[k] >= 0.98 * 0.5
    assert not modes.spectrometer_on[run.mode[full]].any()
    exits = np.flatnonzero(full[:-1] & ~full[1:]) + 1
    assert exits.size >= 1 and (run.stored_GB[exits] <= 0.90 * 0.5 + 1e-12).all()
    assert run.stored_GB.max() <= 0.5 + 1e-12
    # the spectrometer stopped in time: only housekeeping is lost, while full at night
    hk_GB = DataRates().housekeeping_kB_s * 3600.0 / 1e6
    assert run.lost_GB.sum() <= hk_GB * full.sum() + 1e-12
    assert not lc.is_day[k] and lc.is_day[exits].all()  # fills at night, drains by day


def test_cold_enclosure_enters_safe_survival() -> None:
    lc = _cycles(1)
    cold = EnclosureThermal(night_temperature_C=(-30.0, -15.0, -10.0, -5.0))
    run, _, _ = _run(lc, _table(), thermal=cold)
    names = np.array(MODE_NAMES)[run.mode]
    cold_flag = (run.safe & 2) > 0
    assert cold_flag.any() and set(names[cold_flag & ~lc.is_day]) == {"SafeSurvival"}
    k = np.flatnonzero(cold_flag)[0]
    assert run.temperature_C[k] < -5.0


# ---------------------------------------------------------------------------
# Relay passes honoured exactly
# ---------------------------------------------------------------------------


def test_pass_fraction_is_exact_against_fine_sampling() -> None:
    rng = np.random.default_rng(3)
    t0 = np.datetime64("2026-01-01T00:00", "ns")
    edges = np.sort(rng.choice(86400 * 3, size=20, replace=False)) * 1_000_000_000
    edges += rng.integers(0, 1_000_000_000, size=20)
    s = t0 + edges[0::2].astype("timedelta64[ns]")
    e = t0 + edges[1::2].astype("timedelta64[ns]")
    passes = pd.DataFrame({"start_utc": s, "end_utc": e})
    steps = t0 + (np.arange(3 * 96) * 900 * 10**9).astype("timedelta64[ns]")
    frac = pass_fraction(steps, "15min", passes)
    covered_ns = float(np.sum((e - s).astype(np.int64)))
    assert frac.sum() * 900e9 == pytest.approx(covered_ns, abs=1.0)
    # brute force on one step: 1-second samples
    k = int(np.argmax((frac > 0) & (frac < 1)))
    fine = steps[k] + (np.arange(900) * 10**9).astype("timedelta64[ns]")
    inside = ((fine[:, None] >= s) & (fine[:, None] < e)).any(axis=1).mean()
    assert frac[k] == pytest.approx(inside, abs=1.0 / 900)


def test_pass_file_is_honoured_exactly(tmp_path: Path) -> None:
    lc = _cycles(1, step_h=0.25)
    text = (
        "start_utc,end_utc\n"
        "2030-01-02T10:07:13.5,2030-01-02T12:00:00\n"
        "2030-01-05T00:00:00,2030-01-05T00:10:00\n"
    )
    path = tmp_path / "passes.csv"
    path.write_text(text)
    from lusee_sim.relay import read_pass_file

    passes = read_pass_file(path)
    run, modes, frac = _run(lc, _table(), passes=passes, soc0=1.0)
    in_s = float(np.sum((passes["end_utc"] - passes["start_utc"]).dt.total_seconds()))
    tx_s = run.tx_fraction.sum() * 900.0
    assert tx_s == pytest.approx(in_s, abs=1e-6)
    rate = DataRates().downlink_kB_s
    assert run.downlinked_GB.sum() <= in_s * rate / 1e6 + 1e-12
    tx_power = modes.nominal_W[modes.components.index("RF_TX")]
    tx_energy = float(np.sum(run.tx_fraction * tx_power * 0.25))
    assert tx_energy == pytest.approx(in_s / 3600.0 * tx_power, rel=1e-12)
    outside = frac == 0
    assert (run.tx_fraction[outside] == 0).all()


# ---------------------------------------------------------------------------
# The planner on constructed cycles
# ---------------------------------------------------------------------------


def test_planner_duty_matches_hand_energy_budget() -> None:
    lc = _cycles(2)
    sc = load_scenario(None).with_overrides({"battery.self_discharge_per_day": 0.0})
    modes = mode_set(sc)
    table, plan = plan_conops(lc, _passes(lc), modes, battery_parameters(sc))
    # by hand: full at dusk, 354 h, 95 % discharge efficiency, target 35 %
    cap = 7160.0
    p_s = 1.1 * (0.1 + 6.0 + 2.0 + 9.25 + 0.86)
    p_p = 1.1 * (0.1 + 2.0 + 2.0 + 0.86 + 1.0)
    mean = (cap - 0.35 * cap) * 0.95 / 354.0
    assert plan.night_duty == pytest.approx((mean - p_p) / (p_s - p_p), rel=1e-12)
    night = table.group(False, "sunset")
    sci = night[night["mode"] == "Science"]
    assert (sci["end_h"] - sci["start_h"]).to_numpy() == pytest.approx(
        plan.night_duty * sc["conops.night_period_h"]
    )


# ---------------------------------------------------------------------------
# Bad input
# ---------------------------------------------------------------------------

GOOD = "cycles,from,start_h,end_h,mode\nall,sunrise,0,end,Maintenance\n"


@pytest.mark.parametrize(
    ("night", "row", "field", "words"),
    [
        ("all,sunset,0,10,Science\nall,sunset,5,end,Powersave\n", 3, "start_h", "overlaps"),
        ("all,sunset,0,10,Science\nall,sunset,12,end,Powersave\n", 3, "start_h", "gap"),
        ("all,sunset,10,20,Science\nall,sunset,0,10,Powersave\n", 2, "start_h", "gap"),
        (
            "all,sunset,0,10,Science\nall,sunset,10,20,Powersave\nall,sunset,5,end,Science\n",
            4,
            "start_h",
            "not sorted",
        ),
        ("all,sunset,0,end,Sleep\n", 2, "mode", "unknown mode"),
        ("every,sunset,0,end,Science\n", 2, "cycles", "expected one of"),
        ("all,sunset,0,soon,Science\n", 2, "end_h", "expected a number"),
        ("all,sunset,10,5,Science\n", 2, "end_h", "before it starts"),
    ],
)
def test_bad_tables_name_file_row_and_field(tmp_path, night, row, field, words) -> None:
    path = tmp_path / "conops.csv"
    path.write_text(GOOD + night)
    with pytest.raises(InputError) as err:
        read_conops_table(path)
    msg = str(err.value)
    assert str(path) in msg and f"row {row} (line {row + 1})" in msg
    assert field in msg and words in msg


def test_table_missing_phase_and_short_table(tmp_path) -> None:
    path = tmp_path / "conops.csv"
    path.write_text(GOOD)
    with pytest.raises(InputError, match="no rows for cycles=all from=sunset"):
        read_conops_table(path)
    path.write_text(GOOD + "all,sunset,0,100,Science\n")
    table = read_conops_table(path)
    with pytest.raises(InputError) as err:
        table.schedule(_cycles(1))
    assert "row 2" in str(err.value) and str(path) in str(err.value)


def test_table_round_trips_through_csv(tmp_path, two_cycles) -> None:
    _, res = two_cycles
    path = res.table.write(tmp_path / "plan.csv")
    again = read_conops_table(path)
    lc = _cycles(2)
    np.testing.assert_array_equal(again.schedule(lc), res.table.schedule(lc))


def test_unknown_component_in_mode(tmp_path) -> None:
    path = tmp_path / "s.toml"
    path.write_text("[modes]\nScience = {spectrometer = 1, laser = 1}\n")
    with pytest.raises(InputError) as err:
        mode_set(load_scenario(path))
    msg = str(err.value)
    assert str(path) in msg and "modes.Science" in msg and "laser" in msg


@pytest.mark.parametrize(
    ("body", "field"),
    [
        ("[conops]\nsoc_floor = 0.95\n[battery]\nsoc_max = 0.9\n", "conops.soc_floor"),
        ("[battery]\nsoc_min = 0.5\nsoc_max = 0.4\n", "battery.soc_min"),
        ("[thermal]\nday_power_W = [0, 10]\n", "thermal.day_temperature_C"),
        ("[conops]\nstorage_resume_fraction = 0.99\n", "conops.storage_resume_fraction"),
    ],
)
def test_bad_scenario_values(tmp_path, body, field) -> None:
    path = tmp_path / "s.toml"
    path.write_text(body)
    with pytest.raises(InputError) as err:
        load_scenario(path)
    assert str(path) in str(err.value) and field in str(err.value)


# ---------------------------------------------------------------------------
# Command line
# ---------------------------------------------------------------------------


def test_cli_conops_writes_series_summary_and_table(tmp_path, capsys) -> None:
    out = tmp_path / "ts.csv"
    summary = tmp_path / "s.json"
    rc = main(
        ["conops", "--cycles", "1", "--step", "1h", "--out", str(out), "--summary", str(summary)]
    )
    assert rc == 0
    text = capsys.readouterr().out
    assert "night" in text and "plan: night duty" in text
    series = pd.read_csv(out)
    for col in ("time_utc", "mode", "load_W", "pv_power_W", "soc", "bus_voltage_V",
                "stored_GB", "enclosure_temperature_C", "power_spectrometer_W"):  # fmt: skip
        assert col in series.columns
    s = json.loads(summary.read_text())
    assert len(s["phases"]) == 2 and s["cycles"] == 1
    table = read_conops_table(tmp_path / "ts.conops.csv")
    assert set(table.rows["mode"]) >= {"Maintenance", "Science", "Powersave", "Transmission"}
    log = pd.read_csv(tmp_path / "ts.switches.csv")
    assert list(log.columns) == ["time_utc", "from_mode", "to_mode", "reason"]
    # the user's table is honoured: a table that never observes at night
    path = tmp_path / "mine.csv"
    path.write_text(GOOD + "all,sunset,0,end,Powersave\n")
    rc = main(["conops", "--cycles", "1", "--step", "1h", "--table", str(path),
               "--out", str(tmp_path / "mine.parquet")])  # fmt: skip
    assert rc == 0
    mine = pd.read_parquet(tmp_path / "mine.parquet")
    assert set(mine.loc[mine["phase"] == "night", "mode"]) == {"Powersave"}


def test_cli_conops_bad_pass_file(tmp_path, capsys) -> None:
    bad = tmp_path / "passes.csv"
    bad.write_text("start_utc,end_utc\n2026-01-12T10:00,2026-01-12T09:00\n")
    rc = main(["conops", "--step", "1h", "--pass-file", str(bad), "--out",
               str(tmp_path / "x.csv")])  # fmt: skip
    assert rc == 2
    err = capsys.readouterr().err
    assert str(bad) in err and "row 1" in err and "end_utc" in err
    assert not (tmp_path / "x.csv").exists()


def test_tx_waits_again_after_a_low_soc_safe_mode() -> None:
    lc = _cycles(2)
    always = pd.DataFrame({"start_utc": [lc.times[0]], "end_utc": [lc.times[-1]]})
    bat = BatteryParameters(capacity_Wh=600.0)
    run, _, _ = _run(lc, _table(), battery=bat, passes=always, soc0=0.6, pv=_pv(lc, 60.0))
    names = np.array(MODE_NAMES)[run.mode]
    soc_start = run.stored_Wh[:-1] / bat.capacity_Wh
    low = (run.safe & 1) > 0
    exits = [j for j in np.flatnonzero(low[:-1] & ~low[1:]) + 1 if lc.is_day[j]]
    assert exits, "the constructed case must leave a low-SOC safe mode by day"
    for j in exits:
        ready = j + int(np.argmax(soc_start[j:] >= 0.5))
        assert soc_start[ready] >= 0.5
        assert "Transmission" not in set(names[j:ready])  # TX waits for the safe SOC again
        assert names[ready] == "Transmission"


def test_planner_says_when_the_target_is_unreachable() -> None:
    sc = load_scenario(None).with_overrides({**HOURLY, "battery.capacity_Wh": 2500.0})
    res = ModelChain(sc).conops(cycles=2)
    plan = res.summary["plan"]
    assert plan["night_duty"] == 0.0
    assert any("unreachable" in n for n in plan["notes"])
    assert res.summary["safe_mode_entries"] == int(res.phases["safe_mode_entries"].sum()) > 0
    assert res.summary["safe_mode_h"] > 0


def test_science_equal_to_powersave_does_not_break_the_planner() -> None:
    base = load_scenario(None)
    sc = base.with_overrides({**HOURLY, "modes.Powersave": dict(base["modes.Science"])})
    res = ModelChain(sc).conops(cycles=2)
    assert any("saves nothing" in n for n in res.summary["plan"]["notes"])


def test_switch_log_names_the_cause(two_cycles) -> None:
    _, res = two_cycles
    log = res.switches
    t = log["time_utc"].to_numpy("datetime64[ns]")
    s = res.series.set_index("time_utc")
    for row, when in zip(log.itertuples(), t, strict=True):
        if row.reason == "relay pass ended":  # the pass really ended at this step
            assert s.loc[when, "tx_fraction"] == 0.0
    assert {"sunset", "sunrise", "conops table", "relay pass"} <= set(log["reason"])
    changes = (log["from_mode"] != log["to_mode"]) & (log["from_mode"] != "")
    assert res.summary["mode_switches"] == int(changes.sum())
    # PV: what the bus took plus what the full battery could not take is what was tracked
    tracked = s["pv_used_W"] + s["pv_spilled_W"]
    assert (tracked <= s["pv_power_W"] + 1e-9).all()
    assert res.summary["pv_used_Wh"] < res.summary["pv_available_Wh"]


def test_docs_mode_table_matches_the_defaults() -> None:
    text = (Path(__file__).parent.parent / "docs" / "conops.md").read_text()
    modes = mode_set(load_scenario(None))
    rows = re.findall(r"^\| (\w+) \| [^|]+ \| ([\d.]+) \| ([\d.]+) \|$", text, flags=re.M)
    assert {r[0] for r in rows} == set(MODE_NAMES)
    for name, raw, bus in rows:
        i = modes.index(name)
        keyed = 1.0 if name == "Transmission" else 0.0  # TX is counted in its own row only
        assert float(raw) == pytest.approx(modes.base_W[i] + keyed * modes.tx_W[i], abs=0.005)
        assert float(bus) == pytest.approx(modes.bus_load_W(name, keyed), abs=0.005)
