"""Tests of the relay orbit and pass model (:mod:`lusee_sim.relay`)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from lusee_sim.relay import (
    RelayOrbit,
    _me_from_inertial,
    in_pass,
    read_pass_file,
    relay_elevation_deg,
    relay_passes,
    relay_position_me_m,
)

from lusee_geom import kernels
from lusee_geom.errors import InputError
from lusee_geom.sun import DEFAULT_SITE, time_grid

SYNODIC_MONTH_D = 29.530589
START = pd.Timestamp("2026-01-10")
STOP = START + pd.Timedelta(days=SYNODIC_MONTH_D)


@pytest.fixture(scope="module")
def month_spice() -> pd.DataFrame:
    return relay_passes(START, STOP, DEFAULT_SITE, RelayOrbit(), mask_deg=10.0)


@pytest.fixture(scope="module")
def month_sidereal() -> pd.DataFrame:
    return relay_passes(START, STOP, DEFAULT_SITE, RelayOrbit(), 10.0, rotation="sidereal")


def test_period_from_kepler() -> None:
    orbit = RelayOrbit()
    gm = 6.67430e-11 * 7.34767309e22
    expected = 2 * math.pi * math.sqrt(5_738_000.0**3 / gm)
    assert orbit.period_s == pytest.approx(expected, rel=1e-12)
    # 10.8328 h
    assert orbit.period_s / 3600 == pytest.approx(10.83, abs=0.01)


def test_periapsis_and_apoapsis_radii() -> None:
    orbit = RelayOrbit()
    a, e = orbit.a_m, orbit.e
    # Inertial propagation over one period at 10 s.
    r = np.linalg.norm(orbit.position_inertial_m(np.arange(0.0, orbit.period_s, 10.0)), axis=1)
    assert r[0] == pytest.approx(a * (1 - e), rel=1e-12)  # periapsis at t_ref (M0 = 0)
    assert r.min() == pytest.approx(a * (1 - e), rel=1e-9)
    assert r.max() == pytest.approx(a * (1 + e), rel=1e-6)
    # Moon-fixed positions: the rotation keeps the radius.
    t = time_grid("2026-01-10T00:00", "2026-01-10T11:00", "10s")
    r_me = np.linalg.norm(relay_position_me_m(t, orbit), axis=1)
    assert r_me.min() == pytest.approx(a * (1 - e), rel=1e-5)
    assert r_me.max() == pytest.approx(a * (1 + e), rel=1e-5)
    assert r_me.min() > 1_737_100.0  # above the surface


def test_orientation_geometry() -> None:
    orbit = RelayOrbit()
    rot = orbit.orientation()
    np.testing.assert_allclose(rot @ rot.T, np.eye(3), atol=1e-14)
    # Orbit normal inclined by i to z; periapsis latitude asin(sin i sin argp) ~ +53 deg.
    assert math.degrees(math.acos(rot[2, 2])) == pytest.approx(orbit.inc_deg, abs=1e-9)
    lat_peri = math.degrees(math.asin(rot[2, 0]))
    expected = math.degrees(
        math.asin(math.sin(math.radians(57.097)) * math.sin(math.radians(72.625)))
    )
    assert lat_peri == pytest.approx(expected, abs=1e-9)


def test_sidereal_rotation_sign_matches_spice() -> None:
    # Near the reference time the two rotation models agree (sign and rate of
    # the Moon's spin); by 2026 they differ by < 1 deg (measured 0.86 deg in
    # 2026-01), mostly the spin-axis precession and non-uniform rotation.
    orbit = RelayOrbit()
    et = orbit.ref_et + np.array([0.0, 86400.0, 5 * 86400.0])
    a = _me_from_inertial(et, orbit, "spice")
    b = _me_from_inertial(et, orbit, "sidereal")
    ang = np.degrees(np.arccos(np.clip((np.einsum("nij,nij->n", a, b) - 1) / 2, -1, 1)))
    assert ang[0] < 1e-6
    assert np.all(ang < 0.05)
    et26 = kernels.et_from_utc(np.array(["2026-01-20"], dtype="datetime64[ns]"))
    a = _me_from_inertial(et26, orbit, "spice")[0]
    b = _me_from_inertial(et26, orbit, "sidereal")[0]
    assert math.degrees(math.acos((np.trace(a @ b.T) - 1) / 2)) < 1.5


def test_pass_statistics_one_synodic_month(month_spice: pd.DataFrame) -> None:
    # Measured (site -23.815, 182.25; 2026-01-10 + 29.53 d, "spice"):
    #   mask 10 deg: 47 passes (first 2026-01-15 06:45, last 2026-02-05 09:51),
    #   0.31 h to 7.61 h long, 246 h in total, max elevation 87.4 deg;
    #   no pass for the first 5.3 days and the last 3.1 days of the window.
    #   mask 0 deg: 50 passes. Other synodic months of 2026 (from 03-10,
    #   06-10, 09-10): 51, 52, 51 at 10 deg and 55, 56, 56 at 0 deg: the
    #   visibility season repeats every *sidereal* month (the orbit is
    #   inertially fixed), so a synodic window catches 1 or 2 seasons' worth.
    #   DESIGN's "about 50-55" matches a 0 deg mask; 10 deg gives ~3 fewer.
    p = month_spice
    assert list(p.columns) == ["start_utc", "end_utc", "duration_h", "max_elevation_deg"]
    assert 44 <= len(p) <= 56
    assert (p["end_utc"] > p["start_utc"]).all()
    assert (p["start_utc"].iloc[1:].to_numpy() > p["end_utc"].iloc[:-1].to_numpy()).all()
    assert p["start_utc"].iloc[0] >= START and p["end_utc"].iloc[-1] <= STOP
    # Passes of several hours.
    assert 6.0 < p["duration_h"].max() < 9.0
    assert p["duration_h"].median() > 4.0
    assert (p["max_elevation_deg"] > 10.0).all() and (p["max_elevation_deg"] <= 90.0).all()
    # Stretches of days with no pass (window edges included).
    edges = np.concatenate([[START.to_datetime64()], p["end_utc"].to_numpy()])
    nexts = np.concatenate([p["start_utc"].to_numpy(), [STOP.to_datetime64()]])
    gap_d = (nexts - edges) / np.timedelta64(1, "D")
    assert gap_d.max() > 3.0
    # One relay revolution apart during the season.
    spacing_h = np.diff(p["start_utc"].to_numpy()) / np.timedelta64(1, "h")
    assert np.median(spacing_h) == pytest.approx(RelayOrbit().period_s / 3600, abs=0.3)


def test_mask_zero_gives_more_passes(month_spice: pd.DataFrame) -> None:
    p0 = relay_passes(START, STOP, mask_deg=0.0, step="2min")
    # Measured 50.
    assert len(month_spice) <= len(p0) <= len(month_spice) + 6
    assert p0["duration_h"].sum() > month_spice["duration_h"].sum()


def test_spice_vs_sidereal_similar(
    month_spice: pd.DataFrame, month_sidereal: pd.DataFrame
) -> None:
    # Measured: 47 and 47 passes; total 245.9 h vs 246.5 h; the pass times
    # shift by up to a few minutes.
    assert abs(len(month_spice) - len(month_sidereal)) <= 2
    tot_a, tot_b = month_spice["duration_h"].sum(), month_sidereal["duration_h"].sum()
    assert tot_a == pytest.approx(tot_b, rel=0.03)


def test_pass_boundaries_refined(month_spice: pd.DataFrame) -> None:
    p = month_spice.iloc[[3, 20]]
    one_s = np.timedelta64(1, "s")
    for col, sign in (("start_utc", 1), ("end_utc", -1)):
        t = p[col].to_numpy()
        inside = relay_elevation_deg(t + sign * 2 * one_s)
        outside = relay_elevation_deg(t - sign * 2 * one_s)
        assert np.all(inside > 10.0) and np.all(outside < 10.0)
        assert np.all(np.abs(relay_elevation_deg(t) - 10.0) < 0.01)


def test_passes_clipped_to_window(month_spice: pd.DataFrame) -> None:
    row = month_spice.iloc[10]
    mid = row["start_utc"] + (row["end_utc"] - row["start_utc"]) / 2
    stop = mid + pd.Timedelta(hours=12)
    p = relay_passes(mid, stop, step="2min")
    assert p["start_utc"].iloc[0] == mid
    assert abs(p["end_utc"].iloc[0] - row["end_utc"]) < pd.Timedelta(seconds=2)
    assert p["end_utc"].iloc[-1] <= stop


def test_in_pass_matches_elevation(month_spice: pd.DataFrame) -> None:
    t = time_grid("2026-01-20", "2026-01-22", "7min")
    mask = in_pass(t, month_spice)
    el = relay_elevation_deg(t)
    assert mask.any() and not mask.all()
    np.testing.assert_array_equal(mask, el > 10.0)


def test_in_pass_honours_pass_file_exactly(tmp_path: Path) -> None:
    path = tmp_path / "passes.csv"
    path.write_text(
        "# relay schedule\n"
        "start_utc,end_utc\n"
        "2026-01-15T06:00:00,2026-01-15T08:30:00\n"
        "2026-01-15T08:30:00,2026-01-15T09:00:00\n"
        "\n"
        "2026-01-16T00:00:00Z,2026-01-16T01:00:00+00:00\n"
    )
    p = read_pass_file(path)
    assert len(p) == 3
    np.testing.assert_allclose(p["duration_h"], [2.5, 0.5, 1.0])
    ns = np.timedelta64(1, "ns")
    s0 = np.datetime64("2026-01-15T06:00:00", "ns")
    e1 = np.datetime64("2026-01-15T09:00:00", "ns")
    s2 = np.datetime64("2026-01-16T00:00:00", "ns")
    e2 = np.datetime64("2026-01-16T01:00:00", "ns")
    times = np.array([s0 - ns, s0, s0 + 150 * 60 * 10**9 * ns, e1 - ns, e1, s2 - ns, s2,
                      e2 - ns, e2])  # fmt: skip
    expected = [False, True, True, True, False, False, True, True, False]
    np.testing.assert_array_equal(in_pass(times, p), expected)
    # Grid steps: a step is in a pass when its time lies in [start, end).
    grid = time_grid("2026-01-15T05:00", "2026-01-15T10:00", "30min")
    np.testing.assert_array_equal(
        in_pass(grid, p), [False, False, True, True, True, True, True, True, False, False, False]
    )
    empty = p.iloc[:0]
    assert not in_pass(grid, empty).any()


@pytest.mark.parametrize(
    ("body", "row", "field", "words"),
    [
        ("2026-01-15T06:00,2026-01-15T08:00\n2026-01-16T06:00,2026-01-16T05:00\n",
         2, "end_utc", "before it starts"),
        ("2026-01-15T06:00,2026-01-15T08:00\n2026-01-15T07:00,2026-01-15T09:00\n",
         2, "start_utc", "overlaps"),
        ("2026-01-15T06:00,2026-01-15T08:00\n2026-01-17T06:00,2026-01-17T08:00\n"
         "2026-01-16T06:00,2026-01-16T08:00\n", 3, "start_utc", "not sorted"),
        ("2026-01-15T06:00,2026-01-15T08:00\n2026-01-16T06:00,tomorrow\n",
         2, "end_utc", "not a readable UTC time"),
        ("2026-01-15T06:00,\n", 1, "end_utc", "not a readable UTC time"),
    ],
)  # fmt: skip
def test_bad_pass_files(tmp_path: Path, body: str, row: int, field: str, words: str) -> None:
    path = tmp_path / "bad.csv"
    path.write_text("start_utc,end_utc\n" + body)
    with pytest.raises(InputError) as info:
        read_pass_file(path)
    err = info.value
    assert err.source == str(path)
    assert err.field == field
    assert f"row {row}:" in err.message and words in err.message
    assert str(path) in str(err)


def test_pass_file_missing_column_and_file(tmp_path: Path) -> None:
    path = tmp_path / "cols.csv"
    path.write_text("start,end_utc\n2026-01-15T06:00,2026-01-15T08:00\n")
    with pytest.raises(InputError, match="start_utc") as info:
        read_pass_file(path)
    assert info.value.source == str(path)
    with pytest.raises(InputError, match="not found"):
        read_pass_file(tmp_path / "nope.csv")


def test_bad_arguments() -> None:
    with pytest.raises(InputError, match="rotation"):
        relay_elevation_deg(["2026-01-10"], rotation="wobble")  # type: ignore[arg-type]
    with pytest.raises(InputError, match="mask"):
        relay_passes("2026-01-10", "2026-01-11", mask_deg=95.0)
    with pytest.raises(InputError, match="eccentricity"):
        RelayOrbit(e=1.2)
    with pytest.raises(InputError):
        relay_passes("2026-01-10", "2026-01-09")
    with pytest.raises(InputError, match="outside the span"):
        relay_elevation_deg(["2051-06-01"])
