"""Trade studies (lusee.trades) and their executors (lusee.executors).

Small grids and 2-3 h steps keep the whole file well under 90 s; the body-frame
lookup table (about 10 s) is built once for the module.
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from lusee import trades
from lusee.executors import TaskError, get_executor
from lusee.scenario import default_scenario

STEP = "3h"
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def scenario():
    return default_scenario()


@pytest.fixture(scope="module")
def lut(scenario):
    from lusee_geom.lut import build_lut_for_assembly

    return build_lut_for_assembly(scenario.assembly(), scenario.layout(), 0.0)


@pytest.fixture(scope="module")
def dask_executor():
    with get_executor("dask", workers=2) as ex:
        yield ex


def _row(frame: pd.DataFrame, **where) -> pd.Series:
    sel = np.ones(len(frame), dtype=bool)
    for k, v in where.items():
        sel &= frame[k].to_numpy() == v
    assert sel.sum() == 1, where
    return frame[sel].iloc[0]


def _check_files(res, tmp_path) -> None:
    files = res.save(tmp_path)
    assert files["plot"].read_bytes()[:8] == PNG_MAGIC
    table = pd.read_csv(files["table"])
    assert len(table) == len(res.frame)
    assert "energy_day_Wh" in table
    assert files["summary"].exists()


# --- executors ---------------------------------------------------------------------------


@pytest.mark.parametrize("kind", ["serial", "local", "dask"])
def test_executor_map_order_and_errors(kind, dask_executor):
    ex = dask_executor if kind == "dask" else get_executor(kind, workers=2)
    try:
        assert ex.map(math.sqrt, [16.0, 1.0, 9.0, 4.0]) == [4.0, 1.0, 3.0, 2.0]
        with pytest.raises(TaskError, match=r"task 2 \(-1\.0\).*math domain error") as info:
            ex.map(math.sqrt, [4.0, 1.0, -1.0])
        assert info.value.index == 2
    finally:
        if kind != "dask":
            ex.close()


def test_get_executor_rejects_bad_arguments():
    from lusee_geom.errors import InputError

    with pytest.raises(InputError, match="expected one of"):
        get_executor("threads")  # type: ignore[arg-type]
    with pytest.raises(InputError, match="needs the dask executor"):
        get_executor("local", scheduler="tcp://127.0.0.1:8786")


def test_dask_and_local_give_the_serial_numbers(scenario, lut, dask_executor):
    serial = trades.turntable_trade(scenario, [0.0, 45.0], step=STEP)
    with get_executor("local", workers=2) as local:
        by_local = trades.turntable_trade(scenario, [0.0, 45.0], local, step=STEP)
    by_dask = trades.turntable_trade(scenario, [0.0, 45.0], dask_executor, step=STEP)
    pd.testing.assert_frame_equal(serial.frame, by_local.frame, check_exact=True)
    pd.testing.assert_frame_equal(serial.frame, by_dask.frame, check_exact=True)
    # the LUT sweep, split in a different number of tasks, gives the same floats too
    grid = dict(yaw_deg=(-10.0, 10.0), pitch_deg=(0.0, 10.0), roll_deg=0.0, lut=lut, step=STEP)
    a = trades.misalignment_trade(scenario, **grid, chunks=1)
    b = trades.misalignment_trade(scenario, executor=dask_executor, **grid, chunks=3)
    pd.testing.assert_frame_equal(a.frame, b.frame, check_exact=True)
    assert by_dask.summary()["executor"] == "dask"


# --- side fraction and tilt ----------------------------------------------------------------


def test_side_fraction_trade(scenario, tmp_path):
    # default total 0.626 m2: f = 0 puts 0.626 m2 on top, which does not fit the border top
    res = trades.side_fraction_trade(scenario, [0.0, 0.5], step=STEP)
    skipped = _row(res.frame, side_fraction=0.0)
    assert skipped["status"] == "skipped"
    assert "does not fit" in skipped["reason"]
    assert math.isnan(skipped["energy_day_Wh"])
    assert _row(res.frame, side_fraction=0.5)["status"] == "ok"
    # a smaller total lets f = 0 fit: all on top collects more over the day, the sides
    # give more power at dawn and dusk (the paper's reason for side panels)
    small = scenario.with_overrides({"layout.params": {"total_area_m2": 0.5}})
    res = trades.side_fraction_trade(small, [0.0, 0.5, 1.0], step=STEP)
    assert (res.frame["status"] == "ok").all()
    f0, f5, f1 = (_row(res.frame, side_fraction=f) for f in (0.0, 0.5, 1.0))
    assert f0["energy_day_Wh"] > f5["energy_day_Wh"] > f1["energy_day_Wh"]
    for col in ("dawn_power_W", "dusk_power_W"):
        assert f0[col] < f5[col] < f1[col]
    _check_files(res, tmp_path)
    # the preferred case: the most energy among the cases whose dawn and dusk power
    # reach the day load (the side panels' reason to exist), not the most energy
    summary = res.summary()
    floor = summary["preferred_min_power_W"]
    ok = res.ok()
    fit = ok[(ok["dawn_power_W"] >= floor) & (ok["dusk_power_W"] >= floor)]
    assert floor == pytest.approx(42.911, abs=1e-3)  # the day load at the bus
    if len(fit):
        assert summary["preferred_case"] == fit.loc[fit["energy_day_Wh"].idxmax(), "label"]
    else:
        assert summary["preferred_case"] is None
    assert summary["max_energy_case"] == "f=0"


def test_tilt_trade(scenario, tmp_path):
    # At latitude -23.8 a panel facing up collects about 2 cos(lat) ~ 1.8 units of
    # sun x hours per unit area over a day, a vertical East or West panel about 1 (it
    # sees half the day), so tilting the side panels up raises the daily energy and
    # lowers the dawn and dusk power.
    # Tilt in the PV convention: the panel's angle from horizontal, 90 = vertical.
    res = trades.tilt_trade(scenario, [0.0, 45.0, 90.0], step=STEP)
    flat, t45, vertical = (_row(res.frame, side_panel_tilt_deg=t) for t in (0.0, 45.0, 90.0))
    assert vertical["energy_day_Wh"] < t45["energy_day_Wh"] < flat["energy_day_Wh"]
    assert vertical["dawn_power_W"] > t45["dawn_power_W"] > flat["dawn_power_W"]
    assert vertical["dusk_power_W"] > flat["dusk_power_W"]
    s = res.summary()
    assert s["baseline_x"] == pytest.approx(90.0, abs=1e-9)  # the default: vertical sides
    assert "from horizontal" in s["x_label"] and "[deg]" in s["x_label"]
    _check_files(res, tmp_path)


def test_tilt_key_is_the_pv_convention_and_the_old_key_is_refused(scenario):
    from lusee_geom.errors import InputError

    flat = scenario.with_overrides({"layout.params": {"side_panel_tilt_deg": 0.0}})
    side = np.isin(flat.layout().panel, ("east", "west"))
    np.testing.assert_allclose(flat.layout().normal[side, 2], 1.0, atol=1e-12)  # facing up
    vertical = scenario.with_overrides({"layout.params": {"side_panel_tilt_deg": 90.0}})
    np.testing.assert_allclose(vertical.layout().normal[side, 2], 0.0, atol=1e-12)
    np.testing.assert_allclose(vertical.layout().normal, scenario.layout().normal)
    old = scenario.with_overrides({"layout.params": {"side_tilt_deg": 30.0}})
    with pytest.raises(InputError, match="side_panel_tilt_deg = 60") as info:
        old.layout()
    assert info.value.field == "side_tilt_deg"
    bad = scenario.with_overrides({"layout.params": {"side_panel_tilt_deg": 120.0}})
    with pytest.raises(InputError, match=r"\[0, 90\]"):
        bad.layout()


def test_the_sides_generator_reads_the_same_pv_tilt(scenario):
    from lusee_geom.errors import InputError

    def sides(params):
        return scenario.with_overrides(
            {"layout.generator": "sides", "layout.params": params}
        ).layout()

    for tilt in (0.0, 30.0, 90.0):
        n = sides({"side_panel_tilt_deg": tilt}).normal
        # the panel's tilt from horizontal is the angle between its normal and the zenith
        np.testing.assert_allclose(np.degrees(np.arccos(n[:, 2])), tilt, atol=1e-9)
    with pytest.raises(InputError, match="side_panel_tilt_deg = 70") as info:
        sides({"tilt_deg": 20.0})
    assert info.value.field == "tilt_deg"


def test_generator_trades_use_the_scenario_layout_or_refuse(scenario, tmp_path):
    from lusee_geom.errors import InputError

    csv = tmp_path / "mine.csv"
    scenario.layout().to_csv(csv)
    mine = scenario.with_overrides({"layout.file": str(csv)})
    for trade in (trades.side_fraction_trade, trades.tilt_trade):
        with pytest.raises(InputError, match="cannot apply to the layout file") as info:
            trade(mine, [0.5], step=STEP)
        assert info.value.field == "layout.file"
    # lusee run with a layout file says why its report has no such trades
    from lusee import study
    from lusee.chain import ModelChain

    skipped = study._trades(ModelChain(mine), tmp_path)["skipped"]
    assert "cannot apply to the layout file" in skipped
    # the scenario's generator parameters are what the trade keeps: a stripes top
    stripes = scenario.with_overrides({"layout.params": {"top": "stripes"}})
    res = trades.side_fraction_trade(stripes, [0.5], step="6h")
    row = _row(res.frame, side_fraction=0.5)
    ref = trades.side_fraction_trade(scenario, [0.5], step="6h")
    assert row["energy_day_Wh"] != _row(ref.frame, side_fraction=0.5)["energy_day_Wh"]


# --- misalignment ------------------------------------------------------------------------

#: Relative tolerance of the yaw mirror pair (measured 2.5e-4 at a 2 h step: the top
#: layout is a chiral pinwheel and the sun path is not exactly symmetric).
YAW_MIRROR_RTOL = 3e-3

#: LUT against exact energy per lunar day (measured at most 5.2e-4 at a 2 h step
#: over the aligned case and the 8 corners (+-10, +-10, +-10) deg).
LUT_RTOL = 1e-3

#: LUT against exact decrement [fraction] (measured at most 3.4e-4).
LUT_DECREMENT_ATOL = 1e-3


def test_misalignment_trade_lut(scenario, lut, tmp_path):
    res = trades.misalignment_trade(
        scenario, (-10.0, 0.0, 10.0), 0.0, (0.0, 10.0), lut=lut, step="2h"
    )
    f = res.frame
    aligned = _row(f, yaw_deg=0.0, pitch_deg=0.0, roll_deg=0.0)
    assert aligned["decrement"] == 0.0
    assert aligned["peak_shift_h"] == 0.0 and aligned["centroid_shift_h"] == 0.0
    plus = _row(f, yaw_deg=10.0, pitch_deg=0.0, roll_deg=0.0)["energy_day_Wh"]
    minus = _row(f, yaw_deg=-10.0, pitch_deg=0.0, roll_deg=0.0)["energy_day_Wh"]
    assert plus == pytest.approx(minus, rel=YAW_MIRROR_RTOL)
    # rolling the lander 10 deg toward the east axis (its top tips south, away from
    # the northern noon sun at -23.8 deg latitude) costs energy
    assert _row(f, yaw_deg=0.0, pitch_deg=0.0, roll_deg=10.0)["decrement"] > 0.02
    s = res.summary()
    assert s["method"] == "lut" and s["worst_decrement"] == f["decrement"].max()
    assert set(res.series) == {aligned["label"], s["worst_case"]}
    _check_files(res, tmp_path)


def test_misalignment_lut_matches_exact(scenario, lut):
    corners = (-10.0, 10.0)
    grid = dict(yaw_deg=corners, pitch_deg=corners, roll_deg=corners, step="2h")
    by_lut = trades.misalignment_trade(scenario, **grid, lut=lut)
    # exact for four corners and the aligned case
    exact = trades.misalignment_trade(
        scenario, yaw_deg=10.0, pitch_deg=corners, roll_deg=corners, step="2h", method="exact"
    )
    m = by_lut.frame.merge(exact.frame, on="label", suffixes=("_lut", "_exact"))
    assert len(m) == 5
    np.testing.assert_allclose(m["energy_day_Wh_lut"], m["energy_day_Wh_exact"], rtol=LUT_RTOL)
    np.testing.assert_allclose(m["decrement_lut"], m["decrement_exact"], atol=LUT_DECREMENT_ATOL)


# --- layouts and turntable -----------------------------------------------------------------


def test_layouts_trade_bypass(scenario, tmp_path):
    csv = tmp_path / "mine.csv"
    scenario.layout().to_csv(csv)
    res = trades.layouts_trade(
        scenario, {"border": "border", "stripes": "stripes", "mine": csv}, step=STEP
    )
    f = res.frame
    assert len(f) == 6 and (f["status"] == "ok").all()
    for name in ("border", "stripes"):
        per_cell = _row(f, layout=name, bypass_diodes="per-cell")
        none = _row(f, layout=name, bypass_diodes="none")
        assert none["power_shadow_loss"] > per_cell["power_shadow_loss"] > 0
        assert none["energy_day_Wh"] < per_cell["energy_day_Wh"]
        assert per_cell["shadow_loss"] == none["shadow_loss"] > 0
    # the stripes keep away from the turntable's shadows
    assert (
        _row(f, layout="stripes", bypass_diodes="per-cell")["shadow_loss_top"]
        < _row(f, layout="border", bypass_diodes="per-cell")["shadow_loss_top"]
    )
    # the user CSV of the default layout gives the border numbers
    for bypass in ("per-cell", "none"):
        assert _row(f, layout="mine", bypass_diodes=bypass)["energy_day_Wh"] == pytest.approx(
            _row(f, layout="border", bypass_diodes=bypass)["energy_day_Wh"], rel=1e-12
        )
    _check_files(res, tmp_path)


def test_turntable_trade_files(scenario, tmp_path):
    res = trades.turntable_trade(scenario, [0.0, 45.0], step=STEP, out_dir=tmp_path)
    assert res.frame["turntable_deg"].tolist() == [0.0, 45.0]
    assert (tmp_path / "turntable.png").read_bytes()[:8] == PNG_MAGIC
    assert len(pd.read_csv(tmp_path / "turntable.csv")) == 2
    assert res.summary()["files"]["plot"].endswith("turntable.png")
