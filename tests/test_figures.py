"""PNG figures (lusee_viz.figures): valid, non-blank files, and the numbers they draw."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from lusee_sim.power import PVConfig, run_power
from lusee_sim.shadow_loss import (
    shading_hours_per_cell,
    sunlight_lost_fraction,
    sunlight_lost_per_cell,
)
from lusee_viz import figures

from lusee.chain import ModelChain
from lusee.scenario import load_scenario
from lusee_geom.constants import SOLAR_CONSTANT_W_M2
from lusee_geom.errors import InputError

STEP = "2h"
STEP_H = 2.0
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def assert_png(path) -> np.ndarray:
    """The file is a PNG with visible content; returns its pixels."""
    from matplotlib.image import imread

    assert path.is_file() and path.stat().st_size > 0
    assert path.read_bytes()[:8] == PNG_MAGIC
    pixels = imread(path)
    assert pixels.ndim == 3 and pixels.shape[0] > 100 and pixels.shape[1] > 100
    assert float(pixels[..., :3].std()) > 0.01  # not blank
    leftovers = [p.name for p in path.parent.iterdir() if ".part" in p.name]
    assert leftovers == []
    return pixels


@pytest.fixture(scope="module")
def scenario():
    # the default window: the first lunar day of 2026, its night and the next sunrise
    return load_scenario(None).with_overrides({"time.step": STEP})


@pytest.fixture(scope="module")
def table(scenario):
    return ModelChain(scenario).shading


@pytest.fixture(scope="module")
def power(scenario, table):
    return ModelChain.from_shading(scenario, table).power


@pytest.fixture(scope="module")
def misaligned(scenario):
    s = scenario.with_overrides(
        {"attitude.yaw_deg": 10.0, "attitude.pitch_deg": 10.0, "attitude.roll_deg": 10.0}
    )
    return ModelChain(s).power


@pytest.fixture(scope="module")
def constant_run(scenario, table):
    return ModelChain.from_shading(scenario, table).constant_loads(min_soc=0.30)


# --------------------------------------------------------------------------------------
# plumbing
# --------------------------------------------------------------------------------------


def test_write_png_is_atomic(tmp_path):
    fig = figures.new_figure((4, 3))
    fig.subplots().plot([0, 1, 2], [0, 1, 0])
    out = figures.write_png(fig, tmp_path / "sub" / "a.png")
    assert out == tmp_path / "sub" / "a.png"
    assert_png(out)
    before = out.read_bytes()

    def broken(*args, **kwargs):
        raise RuntimeError("disk full")

    fig.savefig = broken
    with pytest.raises(RuntimeError):
        figures.write_png(fig, out)
    assert out.read_bytes() == before  # the old file is untouched, no temporary left
    assert [p.name for p in out.parent.iterdir()] == ["a.png"]


# --------------------------------------------------------------------------------------
# sun, temperature
# --------------------------------------------------------------------------------------


def test_sun_track_figure_and_hours_from_sunrise(scenario, tmp_path):
    track = ModelChain(scenario).sun_track()
    events = ModelChain(scenario).sun_events()
    out = figures.sun_track_figure(track, events, tmp_path / "sun.png")
    assert_png(out)
    hours, ref, label = figures.hours_from_sunrise(track["time_utc"].to_numpy(), events)
    rise = events.loc[events.event == "sunrise", "time_utc"].to_numpy()[0]
    assert ref == rise and "sunrise" in label
    # the sun centre is on the (flat) horizon at hour 0 and about 0.46 deg/h higher later
    alt = track["sun_alt_deg"].to_numpy()
    assert abs(np.interp(0.0, hours, alt)) < 0.02
    assert 0.4 < np.interp(10.0, hours, alt) / 10.0 < 0.55
    # without a sunrise, hour 0 is the first time
    h2, _, label2 = figures.hours_from_sunrise(track["time_utc"].to_numpy(), events[:0])
    assert h2[0] == 0.0 and "no sunrise" in label2
    with pytest.raises(InputError) as err:
        figures.sun_track_figure(track.drop(columns="sun_alt_deg"), events, tmp_path / "x.png")
    assert err.value.field == "sun_alt_deg"
    assert not (tmp_path / "x.png").exists()


def test_surface_temperature_figure(scenario, tmp_path):
    from lusee_sim.efficiency import POWER_TEMPERATURE_COEFFICIENT_PER_K, REFERENCE_TEMPERATURE_C

    times = scenario.times()
    out = figures.surface_temperature_figure(times, scenario.site(), tmp_path / "temp.png")
    assert_png(out)
    frame = figures.surface_temperature_frame(times, scenario.site())
    t_K = frame["surface_temperature_K"].to_numpy()
    assert 375 < t_K.max() < 385 and 88 < t_K.min() < 95  # Diviner: ~382 K noon, ~91 K dawn
    # the default table: -0.23 %/K around 28 C, saturating cold (1.25 at -150 C)
    t_C = t_K - 273.15
    warm = t_C >= 10.0
    expected = 1 + POWER_TEMPERATURE_COEFFICIENT_PER_K * (t_C - REFERENCE_TEMPERATURE_C)
    np.testing.assert_allclose(frame["thermal_factor"][warm], expected[warm], rtol=1e-12)
    cold = frame["thermal_factor"][t_C < -170.0]
    assert cold.size and np.all(np.abs(cold - 1.2526) < 1e-3)
    # noon is hottest, about 178 h after sunrise
    assert 170 < frame["hours_from_sunrise_h"].iloc[int(np.argmax(t_K))] < 186
    assert frame["sun_up"].sum() == int((ModelChain(scenario).sun_track().disk_fraction > 0)
                                        .sum())  # fmt: skip


# --------------------------------------------------------------------------------------
# power, loads, SOC
# --------------------------------------------------------------------------------------


def test_panel_power_figure_aligned_and_misaligned(scenario, power, misaligned, tmp_path):
    events = ModelChain(scenario).sun_events()
    out = figures.panel_power_figure(
        power,
        tmp_path / "p.png",
        misaligned=misaligned,
        labels=("aligned", "10/10/10 deg"),
        events=events,
    )
    assert_png(out)
    assert_png(figures.panel_power_figure(power, tmp_path / "p_utc.png"))
    energy = figures.panel_energy_table(power, misaligned)
    assert list(energy.index) == ["top", "east", "west", "total"]
    for j, p in enumerate(power.panels):
        assert energy.loc[p, "energy_Wh"] == pytest.approx(
            power.panel_power_W[:, j].sum() * STEP_H, rel=1e-12
        )
    total = energy.loc["total"]
    assert total["energy_Wh"] == pytest.approx(energy.loc[["top", "east", "west"],
                                                          "energy_Wh"].sum())  # fmt: skip
    # misalignment costs energy (the paper: up to about 10 % at 10 deg in each axis)
    assert -0.15 < total["change"] < 0
    assert total["misaligned_energy_Wh"] == pytest.approx(
        misaligned.total_power_W.sum() * STEP_H, rel=1e-12
    )


def test_power_consumption_figure_and_table(constant_run, tmp_path):
    from lusee_sim.loads import constant_loads

    table = figures.power_consumption_table()
    night_raw = 0.1 + 6 + 2 + 9.25 + 0.86  # PDU, PFPS, DCB, spectrometer, preamps
    day_raw = night_raw + 1.8 + 5.3 + 13.7  # + PPT, RF RX, RF TX
    parts = table.drop(index=["margin", "total"])
    assert parts["night_W"].sum() == pytest.approx(night_raw, rel=1e-12)
    assert parts["day_W"].sum() == pytest.approx(day_raw, rel=1e-12)
    assert parts.loc["RF_TX", "night_W"] == 0 and parts.loc["RF_TX", "day_W"] == 13.7
    assert table.loc["margin", "night_W"] == pytest.approx(0.1 * night_raw, rel=1e-12)
    assert table.loc["total", "day_W"] == pytest.approx(1.1 * day_raw, rel=1e-12)
    # a different margin goes through
    t20 = figures.power_consumption_table(constant_loads(0.2))
    assert t20.loc["total", "night_W"] == pytest.approx(1.2 * night_raw, rel=1e-12)
    assert_png(figures.power_consumption_figure(tmp_path / "loads.png"))
    assert_png(figures.power_consumption_figure(tmp_path / "loads2.png",
                                                series=constant_run.series))  # fmt: skip
    with pytest.raises(InputError) as err:
        figures.power_consumption_table({"night_load_W": 20.0})
    assert err.value.field == "day_load_W"


def test_soc_and_runtime_figures(constant_run, tmp_path):
    import dataclasses

    assert_png(figures.constant_load_soc_figure(constant_run, tmp_path / "soc.png"))
    assert_png(figures.runtime_figure(constant_run, tmp_path / "runtime.png"))
    broken = dataclasses.replace(constant_run, series=constant_run.series.drop(columns="soc"))
    with pytest.raises(InputError) as err:
        figures.constant_load_soc_figure(broken, tmp_path / "bad.png")
    assert err.value.field == "soc"
    curve = constant_run.runtime_curve.drop(columns="ocv_V")
    with pytest.raises(InputError) as err:
        figures.runtime_figure(dataclasses.replace(constant_run, runtime_curve=curve),
                               tmp_path / "bad.png")  # fmt: skip
    assert err.value.field == "ocv_V"
    assert not (tmp_path / "bad.png").exists()


def test_trade_figure_delegates_to_trade_result_plot(tmp_path):
    from lusee.trades import TradeResult

    hours = np.arange(0.0, 400.0, 2.0)
    frame = pd.DataFrame(
        {
            "side_fraction": [0.25, 0.5, 0.75],
            "label": ["f=0.25", "f=0.5", "f=0.75"],
            "status": ["ok"] * 3,
            "reason": [""] * 3,
            "energy_day_Wh": [31000.0, 30000.0, 28000.0],
            "dawn_power_W": [40.0, 60.0, 75.0],
            "dusk_power_W": [41.0, 61.0, 76.0],
        }
    )
    series = {lab: 80 * np.clip(np.sin(np.pi * hours / 355), 0, None) * k
              for lab, k in zip(frame.label, (1.0, 0.95, 0.9), strict=True)}  # fmt: skip
    res = TradeResult("side_fraction", frame, hours, series, x="side_fraction")
    out = figures.trade_figure(res, tmp_path / "trade.png")
    assert out == tmp_path / "trade.png"
    assert_png(out)
    assert out.read_bytes() == res.plot(tmp_path / "direct.png").read_bytes()


# --------------------------------------------------------------------------------------
# ConOps
# --------------------------------------------------------------------------------------


def conops_series(n: int = 240, step_h: float = 3.0) -> pd.DataFrame:
    """A synthetic ConOps run: a lunar day then night, passes every 10 steps."""
    t = np.datetime64("2026-01-10T21:00", "ns") + np.arange(n) * np.timedelta64(
        int(step_h * 3600), "s"
    )
    k = np.arange(n)
    day = k < n // 2
    in_pass = (k % 10) < 3
    mode = np.where(day, "Maintenance", "Science").astype(object)
    mode[day & in_pass] = "Transmission"
    mode[(~day) & (k > 0.8 * n)] = "Powersave"
    mode[int(0.9 * n) : int(0.9 * n) + 3] = "SafeSurvival"
    mode[int(0.9 * n) + 3 : int(0.9 * n) + 5] = "SafeContact"
    soc = np.where(day, 1.0, np.clip(1.0 - 0.01 * (k - n // 2), 0.3, 1.0))
    return pd.DataFrame(
        {
            "time_utc": t,
            "mode": mode,
            "load_W": np.where(day, 25.0, 19.0) + 13.7 * in_pass * day,
            "pv_power_W": np.where(day, 90 * np.sin(np.pi * k / (n // 2)), 0.0),
            "soc": soc,
            "bus_voltage_V": 20 + 13.6 * soc,
            "stored_GB": np.cumsum(np.where(in_pass, -0.5, 0.2)).clip(0),
            "enclosure_temperature_C": np.where(day, 30.0, 8.0),
            "in_pass": in_pass,
            "day": day,
        }
    )


def test_conops_figure_accepts_the_column_contract(tmp_path):
    series = conops_series()
    assert_png(figures.conops_figure(series, tmp_path / "conops.png"))
    # tz-aware UTC times and extra columns are fine; the checked frame is clean
    aware = series.assign(time_utc=pd.to_datetime(series.time_utc).dt.tz_localize("UTC"),
                          note="x")  # fmt: skip
    checked = figures.check_conops_series(aware)
    assert checked["time_utc"].dtype == np.dtype("datetime64[ns]")
    assert checked["in_pass"].dtype == bool and "note" in checked
    assert_png(figures.conops_figure(aware, tmp_path / "conops_tz.png"))
    # a mode the figure does not know gets a colour of its own
    odd = series.assign(mode=series["mode"].where(series.index != 5, "Calibration"))
    assert_png(figures.conops_figure(odd, tmp_path / "conops_odd.png"))


@pytest.mark.parametrize("column", figures.CONOPS_COLUMNS)
def test_conops_figure_names_a_missing_column(column, tmp_path):
    with pytest.raises(InputError) as err:
        figures.conops_figure(conops_series(40).drop(columns=column), tmp_path / "c.png")
    assert err.value.field == column
    assert repr(column) in str(err.value) and err.value.source == "ConOps series"
    assert not (tmp_path / "c.png").exists()


def test_conops_figure_rejects_bad_values(tmp_path):
    s = conops_series(40)
    cases = {
        "time_utc": s.assign(time_utc="yesterday"),
        "in_pass": s.assign(in_pass="yes"),
        "soc": s.assign(soc="full"),
    }
    for field, frame in cases.items():
        with pytest.raises(InputError) as err:
            figures.conops_figure(frame, tmp_path / "c.png")
        assert err.value.field == field
    with pytest.raises(InputError, match="increasing"):
        figures.check_conops_series(s.iloc[::-1])
    with pytest.raises(InputError, match="no rows"):
        figures.check_conops_series(s.iloc[:0])


# --------------------------------------------------------------------------------------
# per-cell shading map
# --------------------------------------------------------------------------------------


def test_shading_hours_per_cell_counts_the_table(scenario, table):
    layout = scenario.layout()
    hours = shading_hours_per_cell(table, layout)
    assert list(hours.cell_id) == list(layout.cell_id)
    col = {c: i for i, c in enumerate(table.cell_id.tolist())}
    for cid in hours.cell_id[hours.shaded_h.argsort().to_numpy()[[0, 50, -1]]]:
        j = col[cid]
        n_shaded = n_facing = 0
        for t in range(table.n_steps):
            if table.disk_fraction[t] > 0 and table.cos_incidence[t, j] > 0:
                n_facing += 1
                n_shaded += table.lit_fraction[t, j] < 1
        row = hours.set_index("cell_id").loc[cid]
        assert row.shaded_h == n_shaded * STEP_H
        assert row.sun_facing_h == n_facing * STEP_H
    assert hours.shaded_h.max() > 0 and (hours.shaded_h <= hours.sun_facing_h).all()
    # a top cell faces the sun all day (~356 h), a side cell about half of it
    top = hours.set_index("panel").loc["top", "sun_facing_h"]
    east = hours.set_index("panel").loc["east", "sun_facing_h"]
    assert 350 < top.max() <= 366 and 170 < east.max() < 190


def test_sunlight_lost_per_cell_is_an_independent_sum(scenario, table, power):
    layout = scenario.layout()
    lost = sunlight_lost_per_cell(table, layout)
    col = {c: i for i, c in enumerate(table.cell_id.tolist())}
    area = dict(zip(layout.cell_id.tolist(), layout.area_m2.tolist(), strict=True))
    for cid in lost.cell_id.tolist()[::13]:
        j = col[cid]
        beam = SOLAR_CONSTANT_W_M2 / table.distance_au**2 * table.disk_fraction
        e0 = beam * np.maximum(table.cos_incidence[:, j], 0.0)
        want = float(np.sum((1 - table.lit_fraction[:, j]) * e0) * area[cid] * STEP_H)
        row = lost.set_index("cell_id").loc[cid]
        assert row.lost_Wh == pytest.approx(want, rel=1e-12, abs=1e-12)
        assert row.incident_Wh == pytest.approx(float(e0.sum() * area[cid] * STEP_H), rel=1e-12)
    assert lost.lost_Wh.sum() > 0 and (lost.lost_Wh <= lost.incident_Wh + 1e-9).all()
    # the panel fractions equal the energy-weighted sums written out by hand
    w = table.disk_fraction / table.distance_au**2
    full = np.maximum(table.cos_incidence, 0) * layout.area_m2[None, :] * w[:, None]
    for p, frac in sunlight_lost_fraction(table, layout).items():
        sel = np.asarray(layout.panel) == p
        want = ((1 - table.lit_fraction) * full)[:, sel].sum() / full[:, sel].sum()
        assert frac == pytest.approx(want, rel=1e-9)
    # the power run's irradiance gives the same beam
    via_power = sunlight_lost_per_cell(table, layout, power=power)
    np.testing.assert_allclose(via_power.lost_Wh, lost.lost_Wh, rtol=1e-9, atol=1e-9)
    # ... and a run at a fixed irradiance uses that irradiance
    fixed = run_power(table, layout, PVConfig(model="simple"), irradiance_W_m2=1000.0,
                      temperature_C=20.0)  # fmt: skip
    got = sunlight_lost_per_cell(table, layout, power=fixed).set_index("cell_id")
    for cid in (lost.cell_id[lost.lost_Wh.idxmax()], "east-1-01", "west-2-13"):
        j = col[cid]
        want = float(
            np.sum(
                (1 - table.lit_fraction[:, j]) * 1000.0 * np.maximum(table.cos_incidence[:, j], 0)
            )
            * area[cid]
            * STEP_H
        )
        assert got.loc[cid, "lost_Wh"] == pytest.approx(want, rel=1e-9)  # fmt: skip


def test_per_cell_results_follow_the_layout_not_the_table_order(scenario, table):
    layout = scenario.layout()
    rev = table.replace(
        cell_id=table.cell_id[::-1],
        panel=table.panel[::-1],
        string_id=table.string_id[::-1],
        lit_fraction=table.lit_fraction[:, ::-1],
        cos_incidence=table.cos_incidence[:, ::-1],
        masks=None,
    )
    pd.testing.assert_frame_equal(shading_hours_per_cell(rev, layout),
                                  shading_hours_per_cell(table, layout))  # fmt: skip
    pd.testing.assert_frame_equal(sunlight_lost_per_cell(rev, layout),
                                  sunlight_lost_per_cell(table, layout))  # fmt: skip
    with pytest.raises(InputError):
        shading_hours_per_cell(table, layout.select(panel="top"))


def test_layout_shading_map(scenario, table, power, tmp_path):
    layout = scenario.layout()
    out = figures.layout_shading_map(table, layout, tmp_path / "map.png", power=power)
    assert out == tmp_path / "map.png"
    assert_png(out)
    top_only = layout.select(panel="top")
    sub = table.replace(
        cell_id=table.cell_id[table.panel == "top"],
        panel=table.panel[table.panel == "top"],
        string_id=table.string_id[table.panel == "top"],
        lit_fraction=table.lit_fraction[:, table.panel == "top"],
        cos_incidence=table.cos_incidence[:, table.panel == "top"],
        masks=None,
    )
    assert_png(figures.layout_shading_map(sub, top_only, tmp_path / "top.png"))


def _drawn(monkeypatch) -> list:
    """Capture every figure :func:`figures.write_png` writes."""
    seen = []
    real = figures.write_png

    def keep(fig, path, **kw):
        seen.append(fig)
        return real(fig, path, **kw)

    monkeypatch.setattr(figures, "write_png", keep)
    return seen


def _overlaps(a, b) -> bool:
    return a.x0 < b.x1 - 1 and b.x0 < a.x1 - 1 and a.y0 < b.y1 - 1 and b.y0 < a.y1 - 1


def test_figures_state_their_caption_and_keep_legends_off_the_data(
    scenario, power, misaligned, constant_run, monkeypatch, tmp_path
):
    seen = _drawn(monkeypatch)
    cap = "window A to B at 2h; exact shadows"
    track = pd.DataFrame(
        {
            "time_utc": pd.date_range("2026-01-10", periods=48, freq="1h"),
            "sun_az_deg": np.linspace(80, 100, 48),
            "sun_alt_deg": np.linspace(-5, 20, 48),
        }
    )
    figures.sun_track_figure(track, pd.DataFrame(columns=["event", "time_utc",
                             "sun_az_deg"]), tmp_path / "a.png", caption=cap)  # fmt: skip
    figures.panel_power_figure(power, tmp_path / "b.png", misaligned=misaligned, caption=cap)
    figures.constant_load_soc_figure(constant_run, tmp_path / "c.png", caption=cap)
    figures.runtime_figure(constant_run, tmp_path / "d.png", caption=cap)
    figures.conops_figure(conops_series(), tmp_path / "e.png", caption=cap)
    figures.power_consumption_figure(tmp_path / "f.png", caption=cap)
    n = 13
    seasons = pd.DataFrame(
        {
            "cycle": np.arange(1, n + 1),
            "start_utc": pd.date_range("2026-01-10", periods=n, freq="708h"),
            **{c: np.linspace(1.0, 9.0, n) for c in figures.SEASON_COLUMNS
               if c not in ("cycle", "start_utc")},
        }
    )  # fmt: skip
    seasons["dawn_soc"] = np.linspace(0.35, 0.53, n)
    figures.season_figure(
        seasons, tmp_path / "g.png", target_dawn_soc=0.35, battery_min_C=-5.0, caption=cap
    )
    year = pd.DataFrame(
        {
            "lunation": np.arange(1, n + 1),
            "sunrise_utc": pd.date_range("2026-01-10", periods=n, freq="708h"),
            "energy_total_Wh": np.linspace(28600.0, 26200.0, n),
            "energy_total_eol_Wh": np.linspace(26400.0, 24200.0, n),
            "night_h": np.linspace(352.9, 356.9, n),
        }
    )
    figures.year_figure(year, tmp_path / "h.png", caption=cap)
    assert len(seen) == 8
    for fig in seen:
        assert fig._supxlabel is not None and fig._supxlabel.get_text() == cap
        renderer = fig.canvas.get_renderer()
        fig.draw_without_rendering()
        boxes = [ax.get_window_extent(renderer) for ax in fig.axes]
        # every legend (the figure's, or an axes' placed beside it) clear of every axes
        legends = [*fig.legends, *(ax.get_legend() for ax in fig.axes if ax.get_legend())]
        for leg in legends:
            box = leg.get_window_extent(renderer)
            assert not any(_overlaps(box, b) for b in boxes), fig.axes[0].get_title()
