"""Issue 13 wired into the chain: the efficiency table in the single-diode cells, the
converter's input window (a cold dawn), and a year of lunations in ``lusee run``."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest
from lusee_sim.cell import CellParameters, cell_iv, fit_single_diode
from lusee_sim.converter import STATUS
from lusee_sim.efficiency import SingleDiodeCorrection, default_efficiency_table
from lusee_sim.power import PVConfig, run_power, year_summary

from lusee import study
from lusee.chain import ModelChain
from lusee.scenario import default_scenario
from lusee_geom.errors import InputError

TABLE = default_efficiency_table()


@pytest.fixture(scope="module")
def lit_chain():
    """The default lander on a two-step window, every cell fully lit at normal incidence
    (a uniform string: its power has closed forms)."""
    sc = default_scenario().with_overrides(
        {"time.start": "2026-01-12T00:00", "time.stop": "2026-01-12T01:00", "time.step": "1h"}
    )
    chain = ModelChain(sc)
    t = chain.shading
    ones = np.ones_like(t.lit_fraction)
    table = t.replace(lit_fraction=ones, cos_incidence=ones)
    return chain, table


def _run(lit_chain, temperature_C, irradiance_W_m2=1361.0, **config):
    chain, table = lit_chain
    cfg = PVConfig(**{"cell": {}, **config})
    return run_power(
        table, chain.layout, cfg, irradiance_W_m2=irradiance_W_m2, temperature_C=temperature_C
    )


def _uniform_13(result, layout):
    """Strings of 13 cells of one area: (indices into the strings, cell area [m2])."""
    idx = [
        j
        for j, s in enumerate(result.string_id)
        if (layout.string_id == s).sum() == 13
        and np.ptp(layout.area_m2[layout.string_id == s]) < 1e-12
    ]
    assert idx, "the default layout has uniform 13-cell strings"
    return idx


def test_cold_dawn_string_is_held_at_the_window_edge_in_the_chain(lit_chain):
    """-180 C at full sun: the 13-cell MPP (about 48.6 V) is above the 33.6 V window, so
    the tracker sits at the edge with the power the cells give there."""
    chain, _ = lit_chain
    layout = chain.layout
    res = _run(lit_chain, -180.0)
    free = _run(lit_chain, -180.0, converter_window=False)
    strings = _uniform_13(res, layout)
    assert np.all(res.window_status[:, strings] == 1)  # above_max_voltage
    np.testing.assert_allclose(res.voltage_V[:, strings], 33.6, rtol=0, atol=1e-6)
    assert np.all(free.voltage_V[:, strings] > 45.0)  # the unconstrained MPP is far above
    # independent reference: every cell at 33.6 / 13 V, current from I(V) of the cell model
    # at the table-corrected irradiance (dust and radiation derates 0.95 x 0.95)
    j = strings[0]
    area = float(layout.area_m2[layout.string_id == res.string_id[j]][0])
    sdp = fit_single_diode(CellParameters().scaled_to_area(area))
    corr = SingleDiodeCorrection.fit(TABLE, CellParameters())
    g = 1361.0 * 0.95 * 0.95
    i_edge = float(cell_iv(sdp, 33.6 / 13, corr.effective_irradiance_W_m2(g, -180.0), -180.0))
    assert res.power_W[0, j] == pytest.approx(0.95 * 33.6 * i_edge, rel=1e-6)
    lost = free.power_W[:, strings] - res.power_W[:, strings]
    assert np.all(lost > 0.2 * free.power_W[:, strings])  # a cold dawn costs a lot
    np.testing.assert_allclose(res.window_lost_W[:, strings], lost, rtol=1e-6)
    w = res.window_losses()
    assert w["hours_h"]["above_max_voltage"] == pytest.approx(2.0)  # both 1 h steps
    assert w["energy_lost_Wh"]["total"] == pytest.approx(res.window_lost_W.sum())
    # warm cells sit inside the window: nothing lost
    warm = _run(lit_chain, 28.0)
    assert np.all(warm.window_status[:, strings] == 0)
    assert float(warm.window_lost_W.sum()) == 0.0
    assert set(res.strings_frame().window_status) <= set(STATUS.values())


def test_single_diode_power_follows_the_table_and_stays_inside_it(lit_chain):
    chain, _ = lit_chain
    off = {"converter_window": False}
    ref = _run(lit_chain, 28.0, **off)
    strings = _uniform_13(ref, chain.layout)
    node = 1361.0 / 0.95**2  # the cells see 1361 W/m2 after the dust and radiation derates
    ref_node = _run(lit_chain, 28.0, node, **off)
    g = 1361.0 * 0.95 * 0.95
    for t in (-190.0, -150.0, -60.0, 80.0):
        # on the table's irradiance nodes: its relative efficiency, to the fit's 1e-5 ...
        p = _run(lit_chain, t, node, **off)
        ratio = p.power_W[:, strings] / ref_node.power_W[:, strings]
        np.testing.assert_allclose(ratio, TABLE.relative(t, 1361.0), rtol=2e-5)
        # ... and between them to the bilinear interpolation's 1e-3
        p = _run(lit_chain, t, **off)
        ratio = p.power_W[:, strings] / ref.power_W[:, strings]
        want = TABLE.relative(t, g) / TABLE.relative(28.0, g)
        np.testing.assert_allclose(ratio, want, rtol=1e-3)
    # 1.25x at -150 C with the table, about 1.35x with the data sheet's coefficients alone
    cold = _run(lit_chain, -150.0, **off).power_W[0, strings[0]] / ref.power_W[0, strings[0]]
    old = _run(lit_chain, -150.0, efficiency_model="datasheet", **off)
    old_ref = _run(lit_chain, 28.0, efficiency_model="datasheet", **off)
    assert cold == pytest.approx(1.25, abs=0.01)
    assert old.power_W[0, strings[0]] / old_ref.power_W[0, strings[0]] > 1.33
    # never extrapolated: colder than the table's first row is its first row
    np.testing.assert_array_equal(_run(lit_chain, -260.0).power_W, _run(lit_chain, -200.0).power_W)
    # EOL: the data sheet's 0.88 of the BOL power, radiation derate dropped (no double count)
    eol = _run(lit_chain, 28.0, life="eol", **off)
    share = eol.power_W[:, strings] / ref.power_W[:, strings]
    assert np.all((share > 0.88 / 0.95 - 0.01) & (share < 0.88 / 0.95 + 0.01))


def test_scenario_efficiency_csv_and_window_keys(tmp_path, lit_chain):
    chain, table = lit_chain
    csv = tmp_path / "vendor.csv"
    csv.write_text("# eol_fraction: 0.9\ntemperature_C,1361\n-100,0.36\n28,0.30\n100,0.25\n")
    sc = chain.scenario.with_overrides({"pv.efficiency_csv": str(csv), "pv.model": "simple"})
    p = ModelChain.from_shading(sc, table).run_power(irradiance_W_m2=1361.0, temperature_C=64.0)
    area = chain.layout.area_m2
    want = 1361.0 * area.sum() * 0.275 * 0.95 * 0.95 * 0.95  # derates and converter
    assert p.total_power_W[0] == pytest.approx(want, rel=1e-12)
    bad = tmp_path / "bad.csv"
    bad.write_text("temperature_C,1361\n-100,0.36\n28,1.30\n")
    sc_bad = chain.scenario.with_overrides({"pv.efficiency_csv": str(bad)})
    with pytest.raises(InputError) as err:
        ModelChain.from_shading(sc_bad, table).run_power(temperature_C=20.0)
    assert str(bad) in str(err.value) and "line 3, column 2" in str(err.value)
    assert err.value.field == "efficiency"
    with pytest.raises(InputError) as err:
        both = PVConfig(efficiency_model="datasheet", efficiency_csv=str(csv))
        run_power(table, chain.layout, both, temperature_C=20.0)
    assert err.value.field == "pv.efficiency_model"
    with pytest.raises(InputError) as err:
        chain.scenario.with_overrides({"pv.min_input_V": 40.0})
    assert err.value.field == "pv.max_input_V"
    limited = chain.scenario.with_overrides({"pv.max_input_W": 10.0, "pv.converter_window": True})
    p = ModelChain.from_shading(limited, table).run_power(temperature_C=28.0)
    assert p.power_W.max() <= 10.0 * 0.95 + 1e-9
    assert p.window_losses()["energy_lost_Wh"]["power_limit"] > 0


#: A year at 6 h steps with the other report stages as small as they go.
YEAR = {
    "time.step": "6h",
    "report.trades": False,
    "report.playback": False,
    "report.layout_tops": [],
    "report.trade_step": "6h",
    "conops.cycles": 1,
}


@pytest.fixture(scope="module")
def year_run(tmp_path_factory):
    """``lusee run`` (run_study) on the default scenario, once: its year of lunations."""
    sc = default_scenario().with_overrides(YEAR)
    out = tmp_path_factory.mktemp("year") / "run"
    res = study.run_study(sc, out, progress=False)
    frame = pd.read_csv(out / "year.csv", parse_dates=["sunrise_utc", "sunset_utc"])
    return sc, out, res, frame


def test_a_year_of_lunations(year_run):
    sc, _, _, frame = year_run
    chain = ModelChain(sc)
    assert len(frame) == 13  # sunrises in 2026
    assert str(frame.sunrise_utc.iloc[0])[:10] == "2026-01-10"
    # nights 352.9 to 356.9 h in 2026 (design brief)
    assert frame.night_h.min() == pytest.approx(352.9, abs=0.1)
    assert frame.night_h.max() == pytest.approx(356.9, abs=0.1)
    # the season is the sun's distance: energy ~ 1 / r^2 (within the temperature effects)
    e = frame.energy_total_Wh.to_numpy()
    r = frame.distance_au.to_numpy()
    inv = 1.0 / r**2
    assert np.corrcoef(e, inv)[0, 1] > 0.95
    assert e.max() / e.min() == pytest.approx(inv.max() / inv.min(), rel=0.03)
    assert r[int(np.argmin(e))] > 1.01  # the worst lunation is near aphelion (June-July)
    share = frame.energy_total_eol_Wh / frame.energy_total_Wh
    assert np.all((share > 0.88 / 0.95 - 0.01) & (share < 0.88 / 0.95 + 0.01))
    # one lunation against the chain run on its own window
    lun = frame.iloc[5]
    alone = chain.lunation_chain(lun.sunrise_utc, lun.sunset_utc).lunar_day_energy()
    assert lun.energy_total_Wh == pytest.approx(alone.energy_total_Wh.iloc[0], rel=1e-9)
    s = year_summary(frame)
    assert s["worst"]["lunation"] == int(frame.lunation[np.argmin(e)])
    assert s["energy_Wh"]["spread"] == pytest.approx((e.max() - e.min()) / e.max())
    assert s["window_lost_Wh"] == pytest.approx(frame.window_lost_Wh.sum())


def test_lusee_run_leads_with_the_worst_lunation_and_reruns_warm(year_run):
    sc, out, res, _ = year_run
    report = (out / "report.md").read_text()
    assert report.index("## The year: worst case first") < report.index("## Summary")
    y = json.loads((out / "year_summary.json").read_text())
    assert f"number {y['worst']['lunation']}" in report
    assert (out / "figures" / "year.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "year.csv" in res["summary"]["files"]
    assert res["summary"]["year"]["n_lunations"] == 13
    assert "Lost to the converter input window" in report
    assert f"worst lunar day {y['worst']['sunrise_utc'][:10]}" in res["text"]
    again = study.run_study(sc, out, progress=False)
    assert {e["stage"]: e["status"] for e in again["stages"]}["year"] == "cached"
    assert again["summary"]["year"] == res["summary"]["year"]


def test_lusee_power_reports_the_window(tmp_path, capsys):
    from lusee.cli import main

    out, summary = tmp_path / "p.parquet", tmp_path / "p.json"
    window = ["--start", "2026-01-10T18:00", "--stop", "2026-01-11T12:00", "--step", "1h"]
    assert main(["power", *window, "--out", str(out), "--summary", str(summary)]) == 0
    assert "lost to the converter input window" in capsys.readouterr().out
    w = json.loads(summary.read_text())["converter_window"]
    strings = pd.read_parquet(out)
    assert w["energy_lost_Wh"]["total"] == pytest.approx(strings.window_lost_W.sum(), abs=1e-9)
    above = strings.window_status == "above_max_voltage"
    assert w["string_hours_h"]["above_max_voltage"] == pytest.approx(above.sum())
    assert w["energy_lost_Wh"]["above_max_voltage"] > 0  # the first sunlit hour is cold
