"""Exports for PVsyst, SAM and pvlib: layouts, conventions, units and round trips.

The shading is analytic: a wall to the South of the lander (sun azimuth 140 to
220 deg from North toward East in the body frame) shades the South row of the
top panel and the East panel with the sun at or below 25 deg, the North row
at or below 15 deg. Every export must show that shadow at the right azimuth
under each tool's convention.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from lusee_geom import exports
from lusee_geom.errors import InputError
from lusee_geom.frames import vector_from_az_el
from lusee_geom.layout import Layout
from lusee_geom.lut import ShadingLUT
from lusee_geom.tables import ShadingTable

ROOT = Path(__file__).resolve().parents[1]

# cells: N row of the top panel (string T1, 0.01 m2 each), S row (T2, 0.02 m2 each), East face
_IDS = ["n1", "n2", "s1", "s2", "e1", "e2"]
_ROW = {"n1": "N", "n2": "N", "s1": "S", "s2": "S", "e1": "E", "e2": "E"}
_SECTOR = (140.0, 220.0)


@pytest.fixture(scope="module")
def layout() -> Layout:
    top_u, top_v = (1.0, 0.0, 0.0), (0.0, 1.0, 0.0)  # normal +z
    east_u, east_v = (0.0, 1.0, 0.0), (0.0, 0.0, 1.0)  # normal +x
    return Layout(
        cell_id=_IDS,
        string_id=["T1", "T1", "T2", "T2", "E1", "E1"],
        panel=["top", "top", "top", "top", "east", "east"],
        center_m=[
            (-0.1, 0.2, 0.0),
            (0.1, 0.2, 0.0),
            (-0.2, -0.2, 0.0),
            (0.2, -0.2, 0.0),
            (0.5, -0.1, -0.2),
            (0.5, 0.1, -0.2),
        ],
        u=[top_u] * 4 + [east_u] * 2,
        v=[top_v] * 4 + [east_v] * 2,
        width_m=[0.1, 0.1, 0.2, 0.2, 0.1, 0.1],
        height_m=[0.1] * 6,
    )


def _rule(az: np.ndarray, el: np.ndarray, normal: np.ndarray) -> np.ndarray:
    """Analytic lit fraction (n, 6) of the wall to the South; 0 where a cell faces away."""
    az, el = np.asarray(az, float), np.asarray(el, float)
    s = vector_from_az_el(az, el).reshape(-1, 3)
    south = (az >= _SECTOR[0]) & (az <= _SECTOR[1])
    lit = np.ones((az.size, len(_IDS)))
    for k, cid in enumerate(_IDS):
        limit = 15.0 if _ROW[cid] == "N" else 25.0
        lit[south & (el <= limit), k] = 0.0
    lit[(s @ normal.T) <= 1e-9] = 0.0
    return lit


@pytest.fixture(scope="module")
def lut(layout: Layout) -> ShadingLUT:
    az = np.arange(0.0, 360.0, 10.0)
    el = np.unique(np.r_[-10.0, 15.0, 25.0, exports.SAM_ALTITUDES_DEG, exports.PVSYST_HEIGHTS_DEG])
    aa, ee = np.meshgrid(az, el, indexing="ij")
    lit = _rule(aa.ravel(), ee.ravel(), layout.normal).reshape(az.size, el.size, -1)
    return ShadingLUT(az, el, np.array(_IDS), layout.normal, lit, {"lusee_version": "test"})


def _sun_track(n: int = 193) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    times = np.datetime64("2026-01-01T00:00", "ns") + np.arange(n) * np.timedelta64(15, "m")
    frac = np.linspace(0.0, 1.0, n)
    return times, 90.0 + 180.0 * frac, 5.0 + 30.0 * frac


@pytest.fixture(scope="module")
def table(layout: Layout) -> ShadingTable:
    times, az, el = _sun_track()
    s = vector_from_az_el(az, el)
    cos = np.clip(s @ layout.normal.T, 0.0, 1.0)
    cos[cos <= 1e-9] = 0.0
    n = len(times)
    return ShadingTable(
        index_name="time_utc",
        index=times,
        cell_id=np.array(_IDS),
        panel=np.asarray(layout.panel).astype(str),
        string_id=np.asarray(layout.string_id).astype(str),
        lit_fraction=_rule(az, el, layout.normal),
        cos_incidence=cos,
        disk_fraction=np.ones(n),
        sun_az_deg=az,
        sun_el_deg=el,
        distance_au=np.ones(n),
        metadata={"scenario": "analytic wall"},
    )


# ---------------------------------------------------------------- cell geometry
def test_cell_geometry_frame_has_area_normal_centre(layout, tmp_path):
    frame = exports.cell_geometry_frame(layout)
    assert tuple(frame.columns) == exports.CELL_GEOMETRY_COLUMNS
    assert frame["area_m2"].tolist() == pytest.approx([0.01, 0.01, 0.02, 0.02, 0.01, 0.01])
    assert frame.loc[0, ["normal_x", "normal_y", "normal_z"]].tolist() == [0.0, 0.0, 1.0]
    assert frame.loc[4, ["normal_x", "normal_y", "normal_z"]].tolist() == [1.0, 0.0, 0.0]
    assert frame.loc[4, "center_x_m"] == 0.5
    back = pd.read_csv(exports.write_cell_geometry(layout, tmp_path / "cells.csv"))
    pd.testing.assert_frame_equal(back, frame)


# ---------------------------------------------------------------- PVsyst
def test_pvsyst_azimuth_conventions():
    p = np.array([-180.0, -90.0, 0.0, 90.0, 180.0])
    # northern hemisphere: 0 = South, East -90, West +90
    assert exports.body_azimuth_from_pvsyst(p, "north").tolist() == [0.0, 90.0, 180.0, 270.0, 0.0]
    # southern hemisphere: 0 = North, East -90, West +90
    assert exports.body_azimuth_from_pvsyst(p, "south").tolist() == [
        180.0,
        90.0,
        0.0,
        270.0,
        180.0,
    ]
    with pytest.raises(InputError, match="north"):
        exports.body_azimuth_from_pvsyst(p, "east")


def _read_pvsyst(path: Path) -> pd.DataFrame:
    frame = pd.read_csv(path, sep=";", comment="#", index_col=0, nrows=10)
    return frame.apply(pd.to_numeric, errors="coerce")


def test_pvsyst_layout_and_round_trip(lut, layout, tmp_path):
    paths = exports.write_pvsyst_tables(lut, layout, tmp_path)
    assert list(paths) == ["top", "east"]
    lines = paths["top"].read_text().splitlines()
    body = [ln for ln in lines if not ln.startswith("#")]
    # PVsyst's table: "Height" header, 10 rows of height + 19 values, the diffuse line
    assert body[0].split(";") == ["Height"] + [f"{a}" for a in range(-180, 181, 20)]
    assert [float(r.split(";")[0]) for r in body[1:11]] == list(exports.PVSYST_HEIGHTS_DEG)
    assert all(len(r.split(";")) == 20 for r in body[1:11])
    assert body[11].startswith("Shading factor for diffuse:") and len(body) == 12
    assert any("body frame" in ln for ln in lines if ln.startswith("#"))
    top = _read_pvsyst(paths["top"])
    assert list(top.columns.astype(float)) == list(exports.PVSYST_AZIMUTHS_DEG)
    # the wall to the South: PVsyst azimuth 0 = South, sector -40..40 deg
    sector = [f"{a}" for a in (-40, -20, 0, 20, 40)]
    assert (top.loc[[2, 10], sector].to_numpy() == 1.0).all()
    # at 20 deg only the South row (area 0.04 of 0.06 m2) is shaded
    assert top.loc[20, sector].to_numpy() == pytest.approx(2.0 / 3.0, abs=1e-6)
    assert (top.loc[[30, 40, 90]].to_numpy() == 0.0).all()
    assert (top.drop(columns=sector).to_numpy() == 0.0).all()
    # the East panel faces East (PVsyst -90): Behind in the West (positive azimuths)
    east_text = paths["east"].read_text()
    assert "Behind" in east_text
    east = _read_pvsyst(paths["east"])
    assert east.loc[10, "-20"] == 1.0 and east.loc[10, "-40"] == 1.0
    assert east.loc[30, "-20"] == 0.0 and east.loc[10, "-80"] == 0.0
    assert np.isnan(east.loc[10, "20"]) and np.isnan(east.loc[10, "0"])
    low = east.drop(index=90)  # a vertical face has the zenith sun in its plane: Behind
    assert east.loc[90].isna().all()
    assert low[[c for c in east.columns if float(c) > 0]].isna().all().all()
    assert not low[[c for c in east.columns if -180 < float(c) < 0]].isna().any().any()


def test_pvsyst_southern_convention_moves_the_shadow(lut, layout, tmp_path):
    top = _read_pvsyst(
        exports.write_pvsyst_tables(lut, layout, tmp_path, convention="south")["top"]
    )
    # 0 = North now: the South wall is at +-180, +-160, +-140
    for a in ("-180", "-160", "-140", "140", "160", "180"):
        assert top.loc[10, a] == 1.0
    assert (top.loc[10, [f"{a}" for a in range(-120, 121, 20)]] == 0.0).all()
    east = _read_pvsyst(
        exports.write_pvsyst_tables(lut, layout, tmp_path, convention="south")["east"]
    )
    assert east.loc[10, "-160"] == 1.0 and np.isnan(east.loc[10, "160"])


def test_lut_missing_cell_is_an_input_error(lut, layout):
    other = Layout(["x"], ["S"], ["top"], [(0, 0, 0)], [(1, 0, 0)], [(0, 1, 0)], [0.1], [0.1])
    with pytest.raises(InputError, match="not in the lookup table"):
        exports.pvsyst_tables(lut, other)


# ---------------------------------------------------------------- SAM
def test_sam_azal_layout_and_round_trip(lut, layout, tmp_path):
    paths = exports.write_sam_azal(lut, layout, tmp_path)
    mat = pd.read_csv(paths["top"], header=None).to_numpy(dtype=float)
    alt, az = list(exports.SAM_ALTITUDES_DEG), list(exports.SAM_AZIMUTHS_DEG)
    assert mat.shape == (1 + len(alt), 1 + len(az))
    assert mat[0, 0] == 0.0 and list(mat[0, 1:]) == az and list(mat[1:, 0]) == alt
    # SAM: 0 = North, 90 = East, 180 = South; entries in percent
    a = {v: j + 1 for j, v in enumerate(az)}
    h = {v: i + 1 for i, v in enumerate(alt)}
    assert mat[h[10.0], a[180.0]] == 100.0 and mat[h[10.0], a[140.0]] == 100.0
    assert mat[h[20.0], a[180.0]] == pytest.approx(200.0 / 3.0, abs=1e-5)
    assert mat[h[10.0], a[0.0]] == 0.0 and mat[h[10.0], a[90.0]] == 0.0
    assert mat[h[30.0], a[180.0]] == 0.0
    assert mat[h[10.0], a[0.0]] == mat[h[10.0], a[360.0]]
    east = pd.read_csv(paths["east"], header=None).to_numpy(dtype=float)
    assert east[h[10.0], a[160.0]] == 100.0  # East half: in front, shaded
    assert east[h[10.0], a[200.0]] == 0.0  # behind the East face: no beam, 0 %
    meta = json.loads((tmp_path / "sam_azal.json").read_text())
    assert meta["files"] == {"top": "sam_azal_top.csv", "east": "sam_azal_east.csv"}
    assert "North" in meta["azimuth"]


def test_sam_azal_checks_axes(lut, layout):
    with pytest.raises(InputError, match="increasing"):
        exports.sam_azal_tables(lut, layout, azimuths_deg=[0, 180, 90])
    with pytest.raises(InputError, match=r"\[0, 90\]"):
        exports.sam_azal_tables(lut, layout, altitudes_deg=[0, 100])


def _expected_top_loss_pct(table: ShadingTable) -> np.ndarray:
    lit = table.lit_fraction[:, :4]
    area = np.array([0.01, 0.01, 0.02, 0.02])
    return 100.0 * ((1.0 - lit) @ area) / area.sum()


def test_sam_timeseries_and_round_trip(table, layout, tmp_path):
    series = exports.sam_timeseries(table, layout)
    top = series["top"]
    assert list(top.columns) == ["time_utc", "beam_loss_pct", "T1_shaded_pct", "T2_shaded_pct"]
    assert list(series["east"].columns) == ["time_utc", "beam_loss_pct", "E1_shaded_pct"]
    assert top["beam_loss_pct"].to_numpy() == pytest.approx(_expected_top_loss_pct(table))
    assert top["beam_loss_pct"].max() == 100.0 and top["beam_loss_pct"].min() == 0.0
    # the East face is behind once the sun is past South: loss 0 there, by convention
    past = table.sun_az_deg > 180.0
    assert (series["east"]["beam_loss_pct"].to_numpy()[past] == 0.0).all()
    paths = exports.write_sam_timeseries(table, layout, tmp_path)
    back = pd.read_csv(paths["top"])
    assert back["time_utc"].iloc[0] == "2026-01-01T00:00:00Z"
    assert back["beam_loss_pct"].to_numpy() == pytest.approx(top["beam_loss_pct"].to_numpy())
    hourly = pd.read_csv(paths["top:8760"])
    assert len(hourly) == 8760 and hourly["hour_of_year"].tolist() == list(range(8760))


def test_sam_8760_resampling(table, layout):
    hourly = exports.sam_hourly_8760(table, layout, fill_pct=0.0)["top"]
    inside = hourly["hours_in_window"].to_numpy()
    assert (inside[:48] == 1.0).all() and (inside[48:] == 0.0).all()  # Jan 1 and 2
    # hour 0: the time average of the piecewise-linear series over 00:00-01:00
    loss = _expected_top_loss_pct(table)
    minutes = np.arange(60.0)
    x = np.arange(len(loss)) * 15.0
    assert hourly["beam_loss_pct"].iloc[0] == pytest.approx(np.interp(minutes, x, loss).mean())
    assert hourly["beam_loss_pct"].iloc[47] == pytest.approx(
        np.interp(47 * 60 + minutes, x, loss).mean()
    )
    assert (hourly["beam_loss_pct"].to_numpy()[48:] == 0.0).all()
    filled = exports.sam_hourly_8760(table, layout, fill_pct=100.0)["top"]
    assert (filled["beam_loss_pct"].to_numpy()[48:] == 100.0).all()
    # a window in March of a leap year lands on the 365-day calendar (Feb 29 dropped)
    march = table.replace(index=np.asarray(table.index) + np.timedelta64(790, "D"))
    assert str(march.index[0])[:10] == "2028-03-01"
    m = exports.sam_hourly_8760(march, layout)["top"]["hours_in_window"].to_numpy()
    assert (m[59 * 24 : 61 * 24] == 1.0).all() and m[: 59 * 24].sum() == 0.0


def test_sam_8760_needs_times(table, layout):
    steps = table.replace(index_name="step", index=np.arange(table.n_steps))
    with pytest.raises(InputError, match="time_utc"):
        exports.sam_hourly_8760(steps, layout)
    long = table.replace(
        index=np.asarray(table.index) + np.arange(table.n_steps) * np.timedelta64(2, "D")
    )
    with pytest.raises(InputError, match="365 days"):
        exports.sam_hourly_8760(long, layout)


# ---------------------------------------------------------------- pvlib
def test_pvlib_string_shading_layout_and_values(table, layout):
    frame = exports.pvlib_string_shading(table, layout)
    assert tuple(frame.columns) == ("time_utc", *exports.PVLIB_COLUMNS)
    assert len(frame) == table.n_steps * 3
    assert frame["string_id"].tolist()[:3] == ["T1", "T2", "E1"]
    assert frame["panel"].tolist()[:3] == ["top", "top", "east"]
    t2 = frame[frame["string_id"] == "T2"].reset_index(drop=True)
    shaded = table.lit_fraction[:, 2] == 0.0
    assert t2["shaded_fraction"].to_numpy() == pytest.approx(shaded.astype(float))
    assert (t2["shaded_cells"].to_numpy() == 2 * shaded).all()
    assert (t2["total_cells"] == 2).all() and t2["area_m2"].iloc[0] == pytest.approx(0.04)
    assert frame["shaded_cells"].dtype.kind == "i"
    # the top panel's beam weighting is the cosine of incidence: sin(elevation)
    assert t2["cos_incidence"].to_numpy() == pytest.approx(np.sin(np.deg2rad(table.sun_el_deg)))
    e1 = frame[frame["string_id"] == "E1"].reset_index(drop=True)
    past = table.sun_az_deg > 180.0
    assert e1["shaded_fraction_beam"][past].isna().all() and (e1["cos_incidence"][past] == 0).all()
    assert (e1["shaded_cells"][past] == 2).all()  # facing away: lit 0, counted


def test_pvlib_round_trip_csv_and_parquet(table, layout, tmp_path):
    frame = exports.pvlib_string_shading(table, layout)
    csv = exports.write_pvlib_shading(table, layout, tmp_path / "s.csv")
    back = pd.read_csv(csv)
    assert back["time_utc"].iloc[0] == "2026-01-01T00:00:00Z"
    for name in ("shaded_fraction", "shaded_fraction_beam", "cos_incidence"):
        np.testing.assert_allclose(back[name], frame[name], rtol=0, atol=1e-15)
    assert back["shaded_cells"].tolist() == frame["shaded_cells"].tolist()
    assert json.loads((tmp_path / "s.csv.meta.json").read_text())["metadata"] == {
        "scenario": "analytic wall"
    }
    pq = exports.write_pvlib_shading(table, layout, tmp_path / "s.parquet")
    pd.testing.assert_frame_equal(pd.read_parquet(pq), frame)
    with pytest.raises(InputError, match="extension"):
        exports.write_pvlib_shading(table, layout, tmp_path / "s.txt")
    with pytest.raises(InputError, match="tol"):
        exports.pvlib_string_shading(table, layout, tol=1.5)


def test_pvlib_direct_martinez_accepts_the_columns(table, layout):
    shading = pytest.importorskip("pvlib.shading")
    frame = exports.pvlib_string_shading(table, layout)
    row = frame[(frame["string_id"] == "T2") & (frame["shaded_cells"] > 0)].iloc[0]
    loss = shading.direct_martinez(
        1000.0, 1000.0, row["shaded_fraction"], row["shaded_cells"], row["total_cells"]
    )
    assert 0.0 < loss <= 1.0


def test_table_of_another_layout_is_an_input_error(table):
    other = Layout(["x"], ["S"], ["top"], [(0, 0, 0)], [(1, 0, 0)], [(0, 1, 0)], [0.1], [0.1])
    with pytest.raises(InputError, match="cell ids differ"):
        exports.pvlib_string_shading(table, other)


# ---------------------------------------------------------------- command line
def _parse(argv: list[str]) -> argparse.Namespace:
    from lusee.export_cli import add_export_parser

    parser = argparse.ArgumentParser(prog="lusee")
    add_export_parser(parser.add_subparsers(dest="command"))
    return parser.parse_args(argv)


def test_cli_parser_lists_the_tools_and_defaults():
    args = _parse(["export", "pvsyst"])
    assert args.tool == "pvsyst" and args.convention == "north" and args.out is None
    with pytest.raises(SystemExit):
        _parse(["export", "homer"])


def test_cli_exports_from_given_table_and_lut(tmp_path, capsys):
    from lusee.chain import ModelChain
    from lusee.export_cli import cmd_export
    from lusee_geom.table_io import write_shading_table

    lay = ModelChain(None).layout
    n_t, n_c = 4, lay.n_cells
    times = np.datetime64("2026-01-01T00:00", "ns") + np.arange(n_t) * np.timedelta64(1, "h")
    lit = np.ones((n_t, n_c))
    lit[1, :3] = 0.5
    tab = ShadingTable(
        "time_utc", times, np.asarray(lay.cell_id).astype(str), np.asarray(lay.panel).astype(str),
        np.asarray(lay.string_id).astype(str), lit, np.full((n_t, n_c), 0.5), np.ones(n_t),
        np.full(n_t, 90.0), np.full(n_t, 30.0), np.ones(n_t),
    )  # fmt: skip
    write_shading_table(tab, tmp_path / "t.parquet")
    out = tmp_path / "p.csv"
    assert cmd_export(_parse(["export", "pvlib", "--shading", str(tmp_path / "t.parquet"),
                              "-o", str(out)])) == 0  # fmt: skip
    frame = pd.read_csv(out)
    assert len(frame) == n_t * len(lay.strings)
    assert frame["shaded_cells"].sum() == 3
    assert (tmp_path / "p.cells.csv").is_file()
    az, el = np.arange(0.0, 360.0, 20.0), np.array([0.0, 2.0, 10.0, 45.0, 90.0])
    lut_ = ShadingLUT(az, el, lay.cell_id, lay.normal, np.ones((az.size, el.size, n_c)), {})
    lut_.to_netcdf(tmp_path / "l.nc")
    d = tmp_path / "pv"
    assert cmd_export(_parse(["export", "pvsyst", "--lut", str(tmp_path / "l.nc"),
                              "-o", str(d)])) == 0  # fmt: skip
    assert {p.name for p in d.iterdir()} >= {f"pvsyst_{p}.csv" for p in lay.panels}
    d = tmp_path / "sam"
    args = ["export", "sam", "--lut", str(tmp_path / "l.nc"), "--shading",
            str(tmp_path / "t.parquet"), "-o", str(d)]  # fmt: skip
    assert cmd_export(_parse(args)) == 0
    names = {p.name for p in d.iterdir()}
    assert {"sam_azal.json", "sam_timeseries.json", "cells.csv"} <= names
    assert f"sam_8760_{lay.panels[0]}.csv" in names
    assert "lander body frame" in capsys.readouterr().out
    with pytest.raises(InputError, match="extension"):
        cmd_export(_parse(["export", "pvlib", "-o", str(tmp_path / "x.txt")]))


# ---------------------------------------------------------------- the pvlib example
def test_pvlib_example_runs():
    script = ROOT / "docs" / "examples" / "pvlib_from_lusee.py"
    if not script.is_file():
        pytest.skip("example not written yet")
    pytest.importorskip("pvlib")
    env = {"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin"}
    import os

    env = {**os.environ, **env}
    proc = subprocess.run(
        [sys.executable, str(script)], capture_output=True, text=True, env=env, cwd=ROOT
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "direct_martinez" in proc.stdout
