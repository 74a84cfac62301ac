"""The PV power chain: simple against electrical, symmetry, energy, bad input, CLI."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from lusee_sim.converter import STATUS
from lusee_sim.power import PVConfig, run_power

from lusee.cli import main
from lusee.scenario import default_scenario
from lusee_geom import frames, sun
from lusee_geom.errors import InputError
from lusee_geom.layout_generators import default_layout
from lusee_geom.shading import ShadowScene, compute_shading
from lusee_geom.tables import ShadingTable


def step_table(layout, s_body, assembly="builtin:crossed_plates") -> ShadingTable:
    from lusee_geom.assembly import load_assembly

    scene = ShadowScene.from_assembly(load_assembly(assembly), layout)
    res = compute_shading(scene, s_body)
    az, el = frames.az_el_from_vector(res.sun_body)
    n = len(s_body)
    return ShadingTable(
        index_name="step",
        index=np.arange(n, dtype=np.int64),
        cell_id=np.asarray(layout.cell_id),
        panel=np.asarray(layout.panel),
        string_id=np.asarray(layout.string_id),
        lit_fraction=res.lit_fraction,
        cos_incidence=res.cos_incidence,
        disk_fraction=np.ones(n),
        sun_az_deg=az,
        sun_el_deg=el,
        distance_au=np.ones(n),
    )


def test_simple_and_electrical_agree_without_shade_at_reference_temperature():
    layout = default_layout()
    # high suns from four sides: no shadow reaches any cell of the crossed plates
    s = frames.vector_from_az_el([0.0, 90.0, 180.0, 270.0, 45.0], [80.0, 60.0, 70.0, 60.0, 88.0])
    table = step_table(layout, s)
    assert table.lit_fraction[table.cos_incidence > 0].min() == 1.0
    kw = {"irradiance_W_m2": 1361.0, "temperature_C": 28.0}
    clean = {"dust_derate": 0.0, "radiation_derate": 0.0}
    simple = run_power(table, layout, PVConfig(model="simple", **clean), **kw)
    electrical = run_power(table, layout, PVConfig(model="electrical", **clean), **kw)
    top_s = simple.panel_power_W[:, simple.panels.index("top")]
    top_e = electrical.panel_power_W[:, electrical.panels.index("top")]
    # documented mismatch: the single-diode efficiency falls slightly in weaker light
    np.testing.assert_allclose(top_e, top_s, rtol=0.03)
    assert abs(top_e[4] / top_s[4] - 1) < 1e-3  # near normal incidence: same efficiency
    # with derates the diode model sees less light and its efficiency dips a little
    derated = run_power(table, layout, PVConfig(model="electrical"), **kw)
    ratio = derated.panel_power_W[4, 0] / electrical.panel_power_W[4, 0]
    assert 0.9025 * 0.99 < ratio < 0.9025


def test_mirror_symmetry_yaw_plus_minus():
    times = sun.time_grid("2026-01-10T20:00", "2026-01-26T00:00", "6h")
    s_enu = sun.sun_position(times).enu
    mirror = np.array([-1.0, 1.0, 1.0])
    layout = default_layout()
    plus = step_table(layout, frames.body_from_enu(s_enu, yaw_deg=5.0), "builtin:lusee_night")
    minus = step_table(
        layout, frames.body_from_enu(s_enu * mirror, yaw_deg=-5.0), "builtin:lusee_night"
    )
    kw = {"irradiance_W_m2": 1361.0, "temperature_C": 20.0}
    p = run_power(plus, layout, PVConfig(), **kw)
    m = run_power(minus, layout, PVConfig(), **kw)
    east, west = p.panels.index("east"), p.panels.index("west")
    assert p.panel_power_W[:, east].max() > 10
    np.testing.assert_allclose(p.panel_power_W[:, east], m.panel_power_W[:, west], atol=1e-6)
    np.testing.assert_allclose(p.panel_power_W[:, west], m.panel_power_W[:, east], atol=1e-6)


def test_ephemeris_run_energy_adds_up():
    from lusee.chain import ModelChain
    from lusee.params import pv_config

    scenario = default_scenario().with_overrides({"time.step": "2h"})
    chain = ModelChain(scenario)
    table, result = chain.shading, chain.power
    # the chain reuses its ephemeris sun for the PV temperature: the same numbers as
    # the standalone model, which runs the ephemeris again from the table's times
    alone = run_power(table, scenario.layout(), pv_config(scenario), site=scenario.site())
    np.testing.assert_array_equal(result.temperature_C, alone.temperature_C)
    np.testing.assert_array_equal(result.power_W, alone.power_W)
    energy = result.energy_Wh()
    assert energy["total"] == pytest.approx(sum(v for k, v in energy.items() if k != "total"))
    night = table.disk_fraction == 0
    assert np.all(result.total_power_W[night] == 0)
    assert 50 < result.total_power_W.max() < 200  # W, 0.63 m2 of 30 % cells
    frame = result.strings_frame()
    assert list(frame.columns) == ["time_utc", "string_id", "panel", "current_A", "voltage_V",
                                   "power_W", "window_lost_W", "window_status"]  # fmt: skip
    assert set(frame.window_status) <= set(STATUS.values())
    np.testing.assert_allclose(frame.power_W, frame.current_A * frame.voltage_V * 0.95,
                               rtol=1e-9, atol=1e-12)  # fmt: skip


def test_mismatched_table_and_step_table_without_temperature():
    layout = default_layout()
    table = step_table(layout, frames.vector_from_az_el([90.0], [30.0]))
    with pytest.raises(InputError, match="temperature"):
        run_power(table, layout)
    with pytest.raises(InputError):
        run_power(table, layout.select(panel="top"), temperature_C=20.0)


def test_power_cli_on_bare_geometry(capsys, tmp_path):
    sun_csv = tmp_path / "sun.csv"
    sun_csv.write_text("az_deg,el_deg\n90,10\n0,60\n270,10\n")
    out = tmp_path / "p.csv"
    code = main(["power", "--sun-csv", str(sun_csv), "--irradiance-W-m2", "1361",
                 "--temperature-C", "25", "--out", str(out)])  # fmt: skip
    text = capsys.readouterr().out
    assert code == 0 and "electrical" in text
    strings = pd.read_csv(out)
    panels = pd.read_csv(tmp_path / "p.panels.csv")
    assert len(strings) == 3 * 8 and list(panels.columns)[-1] == "power_total_W"
    assert panels.power_east_W[0] > panels.power_west_W[0]
    code = main(["power", "--sun-csv", str(sun_csv), "--out", str(out)])
    assert code == 2 and "temperature" in capsys.readouterr().err


def test_per_panel_derates_and_cli_outputs(capsys, tmp_path):
    import json

    scen = tmp_path / "s.toml"
    scen.write_text(
        "[time]\nstart = '2026-01-10T18:00'\nstop = '2026-01-26T06:00'\nstep = '3h'\n"
        "[pv]\nmodel = 'simple'\ndust_derate = {top = 0.10, east = 0.0, west = 0.0}\n"
    )
    out = tmp_path / "p.parquet"
    summary = tmp_path / "s.json"
    code = main(["power", "--scenario", str(scen), "--out", str(out), "--summary",
                 str(summary)])  # fmt: skip
    assert code == 0
    got = json.loads(summary.read_text())
    base = tmp_path / "b.toml"
    base.write_text(scen.read_text().replace("dust_derate = {top = 0.10, east = 0.0, west = 0.0}",
                                             "dust_derate = 0.05"))  # fmt: skip
    code = main(["power", "--scenario", str(base), "--out", str(tmp_path / "b.parquet"),
                 "--summary", str(tmp_path / "b.json")])  # fmt: skip
    ref = json.loads((tmp_path / "b.json").read_text())
    assert got["energy_Wh"]["top"] == pytest.approx(ref["energy_Wh"]["top"] * 0.90 / 0.95)
    assert got["energy_Wh"]["east"] == pytest.approx(ref["energy_Wh"]["east"] / 0.95)
    assert len(got["lunar_days"]) == 1 and got["lunar_days"][0]["energy_total_Wh"] > 1e4
    cells = pd.read_parquet(tmp_path / "p.cells.parquet")
    assert {"cell_id", "irradiance_W_m2", "temperature_C"} <= set(cells.columns)
    assert cells.irradiance_W_m2.max() <= 1361 / 0.98**2
    capsys.readouterr()
