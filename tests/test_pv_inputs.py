"""Tests of the PV model inputs: irradiance, temperature, efficiency and derates.

The surface temperature is checked over the first full lunar cycle of 2026 at
the LuSEE-Night site (lunar day 2026-01-10 to 2026-01-25, night to
2026-02-09) against the Diviner values of the design brief: about 382 K near
noon, 113 K one lunar hour (29.5 h) after sunset, 91 K before dawn.
"""

from __future__ import annotations

import numpy as np
import pytest
from lusee_sim import efficiency, irradiance, temperature

from lusee_geom import sun
from lusee_geom.errors import InputError

SITE = sun.DEFAULT_SITE
HOUR = np.timedelta64(3600, "s")
LUNAR_HOUR = np.timedelta64(round(temperature.LUNAR_HOUR_H * 3600), "s")


# ---------------------------------------------------------------------------
# Irradiance
# ---------------------------------------------------------------------------


def test_irradiance_hand_arithmetic():
    # 0.983**2 = 0.966289; 1361 / 0.966289 = 1408.481; x 0.5 disk x 0.7 lit x 0.5 cos
    # = 1408.481 x 0.175 = 246.484 W m-2
    expected = 1361.0 / (0.983 * 0.983) * 0.5 * 0.7 * 0.5
    assert expected == pytest.approx(246.484, abs=1e-3)
    e = irradiance.plane_of_array_irradiance(
        np.full((1, 2), 0.7), np.full((1, 2), 0.5), [0.5], [0.983]
    )
    assert e.shape == (1, 2)
    np.testing.assert_allclose(e, expected, rtol=1e-12)


def test_irradiance_shapes_back_side_and_albedo():
    lit = np.ones((3, 2))
    cosi = np.array([[1.0, -0.3], [0.5, 0.0], [0.2, 1.0]])
    e = irradiance.plane_of_array_irradiance(lit, cosi, np.ones(3), np.ones(3))
    np.testing.assert_allclose(e, 1361.0 * np.clip(cosi, 0, None))
    # Ground term: vertical panel (view factor 0.5), sun at 30 deg altitude.
    fg = irradiance.ground_view_factor([0.0, 90.0])
    np.testing.assert_allclose(fg, [0.0, 0.5], atol=1e-15)
    e2 = irradiance.plane_of_array_irradiance(
        lit, cosi, np.ones(3), np.ones(3), albedo=0.1, ground_view_factor=fg, sun_cos_zenith=0.5
    )
    np.testing.assert_allclose(e2 - e, [[0.0, 0.1 * 1361 * 0.5 * 0.5]] * 3)
    with pytest.raises(InputError, match="albedo"):
        irradiance.plane_of_array_irradiance(lit, cosi, np.ones(3), np.ones(3), albedo=0.1)
    with pytest.raises(InputError) as err:
        irradiance.plane_of_array_irradiance(lit, cosi, np.ones(2), np.ones(3))
    assert err.value.field == "disk_fraction"
    with pytest.raises(InputError) as err:
        irradiance.plane_of_array_irradiance(lit * 1.5, cosi, np.ones(3), np.ones(3))
    assert err.value.field == "lit_fraction"


def test_simple_power():
    e = np.array([[1000.0, 500.0], [0.0, 100.0]])
    p = irradiance.simple_power_W(e, [0.01, 0.02], 0.3, derate=[1.0, 0.9])
    np.testing.assert_allclose(p, [[3.0, 2.7], [0.0, 0.54]])
    with pytest.raises(InputError) as err:
        irradiance.simple_power_W(e, [0.01, 0.02], 1.3)
    assert err.value.field == "efficiency"


# ---------------------------------------------------------------------------
# Surface temperature over a real 2026 lunar cycle
# ---------------------------------------------------------------------------


@pytest.fixture(scope="module")
def cycle():
    day = sun.lunar_days("2026-01-01", "2026-03-01", SITE).iloc[0]
    night = sun.lunar_nights("2026-01-01", "2026-03-01", SITE).iloc[0]
    assert night.sunset_utc == day.sunset_utc
    return day, night


def _t(x):
    return np.asarray([x], dtype="datetime64[ns]")


def test_hour_angle_from_ephemeris(cycle):
    day, night = cycle
    h = temperature.solar_hour_angle_deg(
        np.array([day.noon_utc, day.sunset_utc, night.sunrise_utc], dtype="datetime64[ns]")
    )
    assert abs(h[0]) < 0.1  # transit: the sun on the site's meridian
    # The terminator (h = +-90) sits within a degree (about 2 h) of the ephemeris events.
    assert abs(h[1] - 90.0) < 1.0
    assert abs(h[2] + 90.0) < 1.0
    # Afternoon: positive hour angle, sun in the west.
    pos = sun.sun_position(_t(day.noon_utc + 48 * HOUR), SITE)
    assert temperature.solar_hour_angle_deg(pos)[0] > 0.0
    assert pos.az_deg[0] > 180.0


def test_surface_temperature_diviner_points(cycle):
    day, night = cycle
    noon = temperature.surface_temperature_K(_t(day.noon_utc), SITE)[0]
    dusk1 = temperature.surface_temperature_K(_t(night.sunset_utc + LUNAR_HOUR), SITE)[0]
    predawn = temperature.surface_temperature_K(_t(night.sunrise_utc - HOUR), SITE)[0]
    assert noon == pytest.approx(382.0, abs=10.0)
    assert noon == pytest.approx(262 * np.sqrt(np.cos(np.deg2rad(23.815))) + 130, abs=0.01)
    assert dusk1 == pytest.approx(113.0, abs=5.0)
    assert predawn == pytest.approx(91.0, abs=5.0)


def test_surface_temperature_night_cools_monotonically(cycle):
    _, night = cycle
    grid = sun.time_grid(night.sunset_utc, night.sunrise_utc, "15min")
    temp = temperature.surface_temperature_K(grid, SITE)
    # The model's night runs from h = +90 to -90, which may start or end a
    # little before or after the ephemeris events: trim 3 h each end.
    inner = temp[12:-12]
    assert np.all(np.diff(inner) < 0.0)
    assert 85.0 < temp.min() and temp.max() < 125.0


def test_surface_temperature_over_cycle(cycle):
    day, night = cycle
    grid = sun.time_grid(day.sunrise_utc - 12 * HOUR, night.sunrise_utc + 12 * HOUR, "15min")
    pos = sun.sun_position(grid, SITE)
    temp = temperature.surface_temperature_K(pos)
    assert temp.max() == pytest.approx(380.6, abs=0.5)
    assert temp.min() == pytest.approx(91.23, abs=0.05)
    i_max = int(np.argmax(temp))
    assert abs(grid[i_max] - np.datetime64(day.noon_utc, "ns")) < HOUR
    # PV temperature defaults to the surface temperature.
    np.testing.assert_array_equal(temperature.pv_temperature_K(pos), temp)


def test_terminator_continuity_and_raw_steps():
    lat = -23.815
    eps = 1e-9
    h = np.array([90 - eps, 90 + eps, -90 - eps, -90 + eps])
    blended = temperature.lunar_surface_temperature_K(h, lat)
    # The day term 262 sqrt(cos h cos lat) is ~1e-3 K at 1e-9 deg from the terminator.
    assert abs(blended[0] - blended[1]) < 0.01  # dusk
    assert abs(blended[2] - blended[3]) < 0.01  # dawn
    assert blended[1] == pytest.approx(121.9)
    assert blended[2] == pytest.approx(121.9 * 13**-0.113)
    raw = temperature.lunar_surface_temperature_K(h, lat, blend_deg=0.0)
    assert raw[0] - raw[1] == pytest.approx(130.0 - 121.9, abs=0.01)
    assert raw[3] - raw[2] == pytest.approx(130.0 - 121.9 * 13**-0.113, abs=0.01)
    # Away from the terminator the blend changes nothing.
    far = np.array([-80.0, -30.0, 0.0, 45.0, 85.0, 120.0, 200.0])
    np.testing.assert_array_equal(
        temperature.lunar_surface_temperature_K(far, lat),
        temperature.lunar_surface_temperature_K(far, lat, blend_deg=0.0),
    )
    # Local-time helpers.
    np.testing.assert_allclose(
        temperature.local_hour_from_hour_angle_deg([0, 90, -90]), [12, 18, 6]
    )
    np.testing.assert_allclose(
        temperature.hour_angle_deg_from_local_hour([12, 18, 6, 0]), [0, 90, -90, -180]
    )


def test_panel_energy_balance_hand_cases():
    sigma = 5.670374419e-8
    # Sky only (F = 1), open circuit: T = (0.9 * 1361 / (1.7 sigma))**0.25
    # = (1224.9 / 9.63964e-8)**0.25 = (1.270689e10)**0.25 = 335.745 K.
    t1 = temperature.panel_energy_balance_temperature_K(1361.0, view_factor_sky=1.0)
    assert float(t1) == pytest.approx(335.745, abs=1e-3)
    # Half sky, regolith at 380 K, 30 % efficient, 1000 W m-2:
    # T**4 = (0.6 * 1000 / sigma + 1.7 * 0.5 * 380**4) / 1.7.
    t2 = temperature.panel_energy_balance_temperature_K(
        1000.0, efficiency=0.3, surface_temperature_K=380.0
    )
    expected = ((0.6 * 1000 / sigma + 0.85 * 380**4) / 1.7) ** 0.25
    assert float(t2) == pytest.approx(expected, rel=1e-12)
    assert float(t2) == pytest.approx(359.214, abs=1e-3)
    # Dark: T = T_s * 0.5**0.25; vectorised over (n_t, n_cells) with (n_t,) regolith.
    t3 = temperature.panel_energy_balance_temperature_K(
        np.zeros((2, 3)), surface_temperature_K=np.array([380.0, 100.0])
    )
    np.testing.assert_allclose(t3, np.array([[380.0] * 3, [100.0] * 3]) * 0.5**0.25)


# ---------------------------------------------------------------------------
# Temperature CSV
# ---------------------------------------------------------------------------


def _write(path, text):
    path.write_text(text, encoding="utf-8")
    return path


def test_temperature_table_time_round_trip(tmp_path):
    p = _write(
        tmp_path / "temp.csv",
        "# surface temperature\ntime_utc,temperature_C\n"
        "2026-01-18T00:00:00,100\n2026-01-18T02:00:00,110\n2026-01-18T06:00:00,90\n",
    )
    table = temperature.TemperatureTable.from_csv(p)
    assert table.kind == "time"
    got = table.temperature_C_at(["2026-01-18T01:00", "2026-01-18T04:00"])
    np.testing.assert_allclose(got, [105.0, 100.0])
    np.testing.assert_allclose(table.temperature_K(["2026-01-18T06:00"]), [363.15])
    back = temperature.TemperatureTable.from_csv(table.to_csv(tmp_path / "back.csv"))
    np.testing.assert_array_equal(back.x, table.x)
    np.testing.assert_array_equal(back.temperature_C, table.temperature_C)
    with pytest.raises(InputError) as err:
        table.temperature_C_at(["2026-01-19T00:00"])
    assert err.value.field == "time_utc" and str(p) in str(err.value)


def test_temperature_table_local_hour_periodic(tmp_path, cycle):
    day, _ = cycle
    p = _write(
        tmp_path / "lh.csv",
        "local_hour,temperature_C\n0,-180\n6,-170\n12,110\n18,-150\n24,-180\n",
    )
    table = temperature.TemperatureTable.from_csv(p)
    assert table.kind == "local_hour"
    np.testing.assert_allclose(
        table.at_local_hour([3, 12, 21, 27, -3]), [-175, 110, -165, -175, -165]
    )
    # Driven by the ephemeris: local noon is 12 h (the altitude maximum is
    # 0.04 deg of hour angle before transit, 0.1 K on this steep curve).
    assert table.temperature_C_at(_t(day.noon_utc), SITE)[0] == pytest.approx(110.0, abs=0.5)
    back = temperature.TemperatureTable.from_csv(table.to_csv(tmp_path / "back.csv"))
    np.testing.assert_array_equal(back.x, table.x)
    assert temperature.pv_temperature_K(_t(day.noon_utc), SITE, table=table)[0] == pytest.approx(
        383.15, abs=0.5
    )


@pytest.mark.parametrize(
    ("text", "field"),
    [
        ("time,temperature_C\n2026-01-01,1\n2026-01-02,2\n", "time_utc/local_hour"),
        ("time_utc,temp\n2026-01-01,1\n2026-01-02,2\n", "temperature_C"),
        ("local_hour,temp\n1,1\n2,2\n", "temperature_C"),
        ("time_utc,temperature_C\n2026-01-02,1\n2026-01-01,2\n", "time_utc"),
        ("time_utc,temperature_C\n2026-01-01,1\nyesterday,2\n", "time_utc"),
        ("local_hour,temperature_C\n1,1\n5,2\n3,3\n", "local_hour"),
        ("local_hour,temperature_C\n1,1\n25,2\n", "local_hour"),
        ("local_hour,temperature_C\n0,1\n12,2\n24,3\n", "temperature_C"),
        ("time_utc,temperature_C\n2026-01-01,-300\n2026-01-02,2\n", "temperature_C"),
        ("local_hour,temperature_C\n1,1\n2,250\n", "temperature_C"),
        ("local_hour,temperature_C\n1,1\n", "temperature_C"),
        ("time_utc,temperature_C\n2026-01-01,1\n", "temperature_C"),
        ("time_utc,local_hour,temperature_C\n2026-01-01,1,1\n2026-01-02,2,2\n", "local_hour"),
    ],
)
def test_temperature_table_bad_input(tmp_path, text, field):
    p = _write(tmp_path / "bad.csv", text)
    with pytest.raises(InputError) as err:
        temperature.TemperatureTable.from_csv(p)
    assert err.value.source == str(p)
    assert err.value.field == field
    assert str(p) in str(err.value) and field in str(err.value)


# ---------------------------------------------------------------------------
# Efficiency table and derates
# ---------------------------------------------------------------------------


def test_datasheet_efficiency_table_is_the_linear_law():
    table = efficiency.default_efficiency_table(gain=None)
    assert table.temperature_C[0] == -200.0 and table.temperature_C[-1] == 150.0
    eta28 = float(table.at(28.0))
    assert 0.295 <= eta28 <= 0.30
    # -0.23 %/K relative to the 28 C value, at BOL and EOL.
    for life in ("bol", "eol"):
        e = table.at([18.0, 28.0, 78.0], life)
        slope = (e[2] - e[0]) / 60.0 / e[1]
        assert slope == pytest.approx(-0.0023, rel=1e-9)
    np.testing.assert_allclose(table.efficiency_eol / table.efficiency_bol, 0.88)
    assert float(table.thermal_factor(28.0)) == pytest.approx(1.0)
    assert float(table.thermal_factor(-72.0, "eol")) == pytest.approx(1.23)
    # Clamped at the ends.
    assert float(table.at(-250.0)) == float(table.at(-200.0))
    assert float(table.at(180.0, "eol")) == float(table.at(150.0, "eol"))
    # Covers the analytic surface model's range (about 91-381 K).
    assert table.temperature_C[0] < 91 - 273.15 and table.temperature_C[-1] > 381 - 273.15
    with pytest.raises(InputError) as err:
        table.at(28.0, "mol")
    assert err.value.field == "life"
    # the built-in default saturates instead: 1.25 at -150 C, not 1.41
    builtin = efficiency.default_efficiency_table()
    assert float(builtin.thermal_factor(-150.0)) == pytest.approx(1.25, abs=1e-9)
    assert float(table.thermal_factor(-150.0)) == pytest.approx(1 + 0.0023 * 178)


def test_efficiency_table_round_trip(tmp_path):
    p = _write(
        tmp_path / "eff.csv",
        "temperature_C,efficiency_bol,efficiency_eol,note\n-100,0.36,0.32,cold\n28,0.30,0.27,\n"
        "100,0.25,0.22,hot\n",
    )
    table = efficiency.EfficiencyTable.from_csv(p)
    assert float(table.at(64.0)) == pytest.approx(0.275)
    assert float(table.at(-36.0, "eol")) == pytest.approx(0.295)
    back = efficiency.EfficiencyTable.from_csv(table.to_csv(tmp_path / "back.csv"))
    for c in ("temperature_C", "efficiency_bol", "efficiency_eol"):
        np.testing.assert_allclose(getattr(back, c), getattr(table, c), rtol=1e-15)


@pytest.mark.parametrize(
    ("rows", "field", "row"),
    [
        ("28,0.3,0.27\n10,0.31,0.28\n", "temperature_C", 2),
        ("10,0.31,0.28\n10,0.3,0.27\n", "temperature_C", 2),
        ("10,0.31,0.28\n28,1.2,0.27\n", "efficiency_bol", 2),
        ("10,0.31,0\n28,0.3,0.27\n", "efficiency_eol", 1),
        ("10,0.31,0.28\n28,0.3,0.31\n", "efficiency_eol", 2),
        ("10,0.31,0.28\n28,abc,0.27\n", "efficiency_bol", 2),
        ("28,0.3,0.27\n", "temperature_C", None),
    ],
)
def test_efficiency_table_bad_input(tmp_path, rows, field, row):
    p = _write(tmp_path / "bad.csv", "temperature_C,efficiency_bol,efficiency_eol\n" + rows)
    with pytest.raises(InputError) as err:
        efficiency.EfficiencyTable.from_csv(p)
    assert err.value.source == str(p) and err.value.field == field
    if row is not None:
        assert f"row {row}" in str(err.value)


def test_efficiency_table_missing_column(tmp_path):
    p = _write(tmp_path / "bad.csv", "temperature_C,efficiency_bol\n10,0.3\n20,0.29\n")
    with pytest.raises(InputError) as err:
        efficiency.EfficiencyTable.from_csv(p)
    assert err.value.field == "efficiency_eol" and str(p) in str(err.value)


def test_derates():
    panels = np.array(["top", "top", "east", "west"])
    d = efficiency.Derates()
    np.testing.assert_allclose(d.factor(panels), 0.95 * 0.95)
    # EOL curve already holds the radiation loss: dust only, unless stacked.
    np.testing.assert_allclose(d.factor(panels, "eol"), 0.95)
    np.testing.assert_allclose(
        efficiency.Derates(radiation_with_eol=True).factor(panels, "eol"), 0.95 * 0.95
    )
    per_panel = efficiency.Derates(dust={"top": 0.1, "east": 0.0, "west": 0.02}, radiation=0.0)
    np.testing.assert_allclose(per_panel.factor(panels), [0.9, 0.9, 1.0, 0.98])
    per_cell = efficiency.Derates(dust=[0.0, 0.1, 0.2, 0.3], radiation=0.5)
    np.testing.assert_allclose(per_cell.factor(panels), [0.5, 0.45, 0.4, 0.35])
    with pytest.raises(InputError) as err:
        efficiency.Derates(dust={"top": 0.1}).factor(panels)
    assert err.value.field == "dust" and "east" in str(err.value)
    with pytest.raises(InputError) as err:
        per_cell.factor(panels[:3])
    assert err.value.field == "dust"
    with pytest.raises(InputError) as err:
        efficiency.Derates(radiation=1.0)
    assert err.value.field == "radiation"
    with pytest.raises(InputError):
        efficiency.Derates(dust=-0.1)
