"""Tests of the offline sun ephemeris (lusee_geom.sun, lusee_geom.kernels).

Measured on the development machine (2026-01 to 2026-03, LuSEE-Night site):

* against skyfield 1.55 (its own timescale, its own reading of de421.bsp and
  of the Moon PCK / frame kernels, its own lunar topocentric frame): largest
  separation of the geometric sun direction 7e-6 arcsec, distance within
  1e-6 km;
* against lunarsky 1.0.1 ``LunarTopo`` (its own PCK reader, PA->ME rotation
  and topocentric matrix; fed de421 through jplephem instead of its de430
  download): largest separation 5e-5 arcsec.

The tolerance (0.01 arcsec) is far below the sun's motion in one second
(0.5 arcsec) and the topocentric parallax of the sun (2.4 arcsec), so a wrong
site vector, frame or time scale fails the test.
"""

from __future__ import annotations

import datetime as dt

import numpy as np
import pandas as pd
import pytest

from lusee_geom import frames, kernels, sun
from lusee_geom.errors import InputError

SITE = sun.DEFAULT_SITE
TOL_ARCSEC = 0.01


def _unit(alt_deg, az_deg):
    return frames.vector_from_az_el(az_deg, alt_deg)


def _sep_arcsec(a, b):
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    cross = np.linalg.norm(np.cross(a, b), axis=-1)
    dot = np.einsum("...i,...i->...", a, b)
    return np.degrees(np.arctan2(cross, dot)) * 3600.0


@pytest.fixture(scope="module")
def grid():
    # Cover day and night, rise and set, two lunations; odd step to avoid
    # aligning on whole hours.
    return sun.time_grid("2026-01-01", "2026-03-01", "433min")


@pytest.fixture(scope="module")
def events_2026():
    return sun.sun_events("2026-01-01", "2026-03-01", SITE)


# ---------------------------------------------------------------------------
# 1. Independent cross-checks
# ---------------------------------------------------------------------------


def test_against_skyfield(grid):
    pytest.importorskip("skyfield")
    from skyfield.api import load
    from skyfield.jpllib import SpiceKernel
    from skyfield.planetarylib import PlanetaryConstants

    kp = kernels.kernel_paths()
    eph = SpiceKernel(str(kp["spk"]))
    pc = PlanetaryConstants()
    pc.read_text(open(kp["fk"], "rb"))  # read_text closes the file
    # The binary PCK is read lazily: keep the file open until the end.
    pck_file = open(kp["pck"], "rb")
    pc.read_binary(pck_file)
    # No text PCK is shipped; skyfield needs the radius for its lat/lon site.
    pc.variables["BODY301_RADII"] = [1737.1, 1737.1, 1737.1]
    frame = pc.build_frame_named("MOON_ME_DE421")
    topos = pc.build_latlon_degrees(frame, SITE.lat_deg, SITE.lon_deg)
    place = eph["moon"] + topos
    ts = load.timescale(builtin=True)
    t = ts.from_datetimes([x.astype("datetime64[us]").item().replace(tzinfo=dt.UTC) for x in grid])

    try:
        geometric = (eph["sun"] - place).at(t)
        alt, az, dist = geometric.altaz()
        ours = sun.sun_position(grid, SITE)
        ref = _unit(alt.degrees, az.degrees)
        sep = _sep_arcsec(ours.enu, ref)
        assert sep.max() < TOL_ARCSEC, sep.max()
        assert np.abs(ours.alt_deg - alt.degrees).max() * 3600 < TOL_ARCSEC
        np.testing.assert_allclose(ours.distance_au, dist.au, rtol=1e-9)

        # The tolerance is meaningful: the Moon-centred direction (no site offset)
        # and the apparent sun differ from the answer by far more than it.
        centre = (eph["sun"] - eph["moon"]).at(t).frame_xyz(frame).au.T
        centre_enu = centre @ SITE.enu_axes_me().T
        assert _sep_arcsec(ours.enu, centre_enu).max() > 100 * TOL_ARCSEC
        app_alt, app_az, _ = place.at(t).observe(eph["sun"]).apparent().altaz()
        aberr = _sep_arcsec(ours.enu, _unit(app_alt.degrees, app_az.degrees))
        assert 15.0 < aberr.min() and aberr.max() < 25.0  # documented ~20 arcsec
    finally:
        pck_file.close()
        eph.close()


def test_against_lunarsky(grid, monkeypatch):
    lunarsky = pytest.importorskip("lunarsky")
    import astropy.units as u
    import lunarsky.spice_utils as su
    from astropy.coordinates import CartesianRepresentation, SkyCoord
    from astropy.time import Time
    from jplephem.spk import SPK

    def no_download(*args, **kwargs):
        raise RuntimeError("lunarsky tried to download a kernel")

    kp = kernels.kernel_paths()
    spk = SPK.open(str(kp["spk"]))
    try:
        # lunarsky reads planetary positions through a module-level jplephem
        # SPK that it would download (de430); hand it the shipped de421.
        monkeypatch.setattr(su, "download_file", no_download)
        monkeypatch.setattr(su, "_SPK", spk)
        t = Time(grid, scale="utc")
        et = (t.tdb - Time("J2000", scale="tt")).sec
        sun_ssb_km = spk[0, 10].compute(2451545.0, et / 86400.0)
        coord = SkyCoord(CartesianRepresentation(sun_ssb_km * u.km), frame="icrs")
        loc = lunarsky.MoonLocation.from_selenodetic(SITE.lon_deg, SITE.lat_deg, 0.0)
        topo = coord.transform_to(lunarsky.LunarTopo(obstime=t, location=loc))
        ref = _unit(topo.alt.deg, topo.az.deg)
        # LunarTopo.cartesian is ordered (N, E, U).
        nen = topo.cartesian.xyz.to_value("km").T
        nen = nen / np.linalg.norm(nen, axis=1, keepdims=True)
    finally:
        spk.close()
    ours = sun.sun_position(grid, SITE)
    assert _sep_arcsec(ours.enu, ref).max() < TOL_ARCSEC
    assert _sep_arcsec(ours.enu, nen[:, [1, 0, 2]]).max() < TOL_ARCSEC


# ---------------------------------------------------------------------------
# 2. Disk fraction
# ---------------------------------------------------------------------------


def _pixel_fraction(d, n=1601):
    """Area of the unit disk above the line y = -d, counted on a pixel grid."""
    x = (np.arange(n) + 0.5) / n * 2 - 1
    xx, yy = np.meshgrid(x, x)
    inside = xx**2 + yy**2 <= 1
    return np.count_nonzero(inside & (yy > -d)) / np.count_nonzero(inside)


def _quad_fraction(d):
    from scipy.integrate import quad

    if d <= -1:
        return 0.0
    if d >= 1:
        return 1.0
    area, _ = quad(lambda y: 2 * np.sqrt(1 - y * y), -d, 1.0, epsabs=1e-13)
    return area / np.pi


@pytest.mark.parametrize("d", [-1.2, -1.0, -0.9, -0.5, -0.1, 0.0, 0.3, 0.77, 1.0, 2.0])
def test_disk_fraction_segment(d):
    r = 0.2666
    f = sun.disk_fraction(d * r + 1.5, r, 1.5)
    assert f == pytest.approx(_quad_fraction(d), abs=1e-10)
    assert f == pytest.approx(_pixel_fraction(d), abs=2e-3)


def test_disk_fraction_limits_and_broadcast():
    assert sun.disk_fraction(0.0, 0.27) == pytest.approx(0.5, abs=1e-15)
    assert sun.disk_fraction(-0.28, 0.27) == 0.0
    assert sun.disk_fraction(0.28, 0.27) == 1.0
    assert sun.disk_fraction(1.0, 0.0) == 1.0
    assert sun.disk_fraction(-1.0, 0.0) == 0.0
    alt = np.linspace(-1, 1, 201)
    f = sun.disk_fraction(alt[:, None], 0.27, np.array([0.0, 0.5]))
    assert f.shape == (201, 2)
    assert np.all(np.diff(f, axis=0) >= 0)
    # symmetry: f(d) + f(-d) == 1
    np.testing.assert_allclose(
        sun.disk_fraction(alt, 0.27) + sun.disk_fraction(-alt, 0.27), 1.0, atol=1e-15
    )
    with pytest.raises(InputError, match="angular_radius_deg"):
        sun.disk_fraction(0.0, -0.1)


# ---------------------------------------------------------------------------
# 3. Events
# ---------------------------------------------------------------------------


def _times(ev, name):
    return ev.loc[ev["event"] == name, "time_utc"].to_numpy()


def _hours(dt64):
    return dt64 / np.timedelta64(1, "s") / 3600.0


def test_events_shape(events_2026):
    ev = events_2026
    assert list(ev.columns) == ["event", "time_utc", "sun_az_deg"]
    assert ev["time_utc"].is_monotonic_increasing
    assert set(ev["event"]) <= set(sun.EVENT_NAMES)
    assert ev["time_utc"].min() >= pd.Timestamp("2026-01-01")
    assert ev["time_utc"].max() <= pd.Timestamp("2026-03-01")
    for name in ("sunrise", "sunset", "first_light", "last_light", "noon"):
        assert len(_times(ev, name)) == 2, name


def test_event_periods_and_lengths(events_2026):
    ev = events_2026
    rise, sset = _times(ev, "sunrise"), _times(ev, "sunset")
    first, last = _times(ev, "first_light"), _times(ev, "last_light")
    noon = _times(ev, "noon")
    synodic_h = 29.530589 * 24
    assert _hours(rise[1] - rise[0]) == pytest.approx(synodic_h, abs=12)
    assert _hours(sset[1] - sset[0]) == pytest.approx(synodic_h, abs=12)
    assert rise[0] < sset[0] < rise[1] < sset[1]
    daylight = _hours(sset - rise)
    night = _hours(rise[1] - sset[0])
    np.testing.assert_allclose(daylight, 354.0, atol=5.0)
    assert night == pytest.approx(354.0, abs=5.0)
    # noon about midway between sunrise and sunset
    mid = rise + (sset - rise) / 2
    assert np.all(np.abs(_hours(noon - mid)) < 1.0)

    # First light precedes sunrise by the time the sun needs to climb one
    # angular radius: r / (d alt / dt), about 35 min here (so the whole disk
    # takes about 70 min from first light to fully risen).
    for r_t, f_t, s_t, l_t in zip(rise, first, sset, last, strict=True):
        p = sun.sun_position(
            np.array([r_t - np.timedelta64(60, "s"), r_t, r_t + np.timedelta64(60, "s")])
        )
        rate = (p.alt_deg[2] - p.alt_deg[0]) / 120.0
        lead_s = (r_t - f_t) / np.timedelta64(1, "s")
        assert lead_s == pytest.approx(p.angular_radius_deg[1] / rate, rel=0.01)
        assert 30 * 60 < lead_s < 40 * 60
        p = sun.sun_position(
            np.array([s_t - np.timedelta64(60, "s"), s_t + np.timedelta64(60, "s")])
        )
        rate = (p.alt_deg[0] - p.alt_deg[1]) / 120.0
        lag_s = (l_t - s_t) / np.timedelta64(1, "s")
        assert lag_s == pytest.approx(p.angular_radius_deg.mean() / rate, rel=0.01)


def test_event_altitudes_on_target(events_2026):
    ev = events_2026
    p = sun.sun_position(ev["time_utc"].to_numpy())
    name = ev["event"].to_numpy()
    centre = np.isin(name, ["sunrise", "sunset"])
    limb = np.isin(name, ["first_light", "last_light"])
    np.testing.assert_allclose(p.alt_deg[centre], 0.0, atol=1e-5)
    np.testing.assert_allclose((p.alt_deg + p.angular_radius_deg)[limb], 0.0, atol=1e-5)
    np.testing.assert_allclose(p.disk_fraction[centre], 0.5, atol=1e-4)
    np.testing.assert_allclose(p.disk_fraction[limb], 0.0, atol=1e-6)
    np.testing.assert_allclose(ev["sun_az_deg"], p.az_deg, atol=1e-6)
    # noon: the altitude maximum (1 min either side is lower) with the sun north
    for t in ev.loc[ev["event"] == "noon", "time_utc"].to_numpy():
        q = sun.sun_position(t + np.array([-60, 0, 60]) * np.timedelta64(1, "s"))
        assert q.alt_deg[1] > q.alt_deg[0] and q.alt_deg[1] > q.alt_deg[2]
        assert min(q.az_deg[1], 360 - q.az_deg[1]) < 1.0


def test_horizon_profile_delays_sunrise(events_2026):
    elev = 2.0
    site = sun.Site(SITE.lat_deg, SITE.lon_deg, horizon=sun.HorizonProfile.constant(elev))
    ev = sun.sun_events("2026-01-01", "2026-03-01", site)
    flat_rise = _times(events_2026, "sunrise")
    flat_set = _times(events_2026, "sunset")
    rise, sset = _times(ev, "sunrise"), _times(ev, "sunset")
    p = sun.sun_position(rise, site)
    np.testing.assert_allclose(p.alt_deg, elev, atol=1e-5)
    np.testing.assert_allclose(p.disk_fraction, 0.5, atol=1e-4)
    for r0, r1 in zip(flat_rise, rise, strict=True):
        ts = r0 + np.array([-60, 60]) * np.timedelta64(1, "s")
        rate = np.diff(sun.sun_position(ts).alt_deg)[0] / 120.0  # [deg/s]
        expected_s = elev / rate  # about 4.3 h
        assert (r1 - r0) / np.timedelta64(1, "s") == pytest.approx(expected_s, rel=0.01)
    assert np.all(sset < flat_set)
    # first light against the raised horizon too
    first = _times(ev, "first_light")
    q = sun.sun_position(first, site)
    np.testing.assert_allclose(q.disk_fraction, 0.0, atol=1e-6)
    np.testing.assert_allclose(q.alt_deg + q.angular_radius_deg, elev, atol=1e-5)


def test_lunar_days_and_nights():
    days = sun.lunar_days("2026-01-01", "2026-03-01")
    nights = sun.lunar_nights("2026-01-01", "2026-03-01")
    assert list(days.columns) == ["sunrise_utc", "noon_utc", "sunset_utc", "daylight_h"]
    assert len(days) == 2 and len(nights) == 1
    assert days["noon_utc"].notna().all()
    np.testing.assert_allclose(days["daylight_h"], 354.0, atol=5.0)
    np.testing.assert_allclose(sun.night_length_h("2026-01-01", "2026-03-01"), 354.0, atol=5.0)


# ---------------------------------------------------------------------------
# 4. Sky geometry and body frame
# ---------------------------------------------------------------------------


def test_sun_in_northern_sky():
    # The sun's declination against the lunar equator stays within about
    # +-1.6 deg, so at latitude -23.8 deg it transits north of the zenith and
    # rises and sets within ~2 deg of East and West. When it is south of the
    # equator it rises slightly south of East (az up to ~91.6 deg) and
    # crosses the prime vertical at altitude asin(sin(dec) / sin(lat)) < 4 deg:
    # "northern half of the sky at all times" holds above a few degrees.
    p = sun.sun_position(sun.time_grid("2026-01-01", "2026-03-01", "15min"))
    up = p.alt_deg > 0
    assert up.sum() > 1000
    off_north = np.minimum(p.az_deg, 360.0 - p.az_deg)
    assert np.all(off_north[p.alt_deg > 4.0] < 90.0)
    assert np.all(off_north[up] < 92.0)
    assert np.all(p.alt_deg < 90.0 - abs(SITE.lat_deg) + 2.0)
    assert np.all((p.az_deg >= 0) & (p.az_deg < 360))
    np.testing.assert_allclose(np.linalg.norm(p.enu, axis=1), 1.0, atol=1e-14)
    np.testing.assert_allclose(np.degrees(np.arcsin(p.enu[:, 2])), p.alt_deg, atol=1e-9)
    np.testing.assert_allclose(p.angular_radius_deg * p.distance_au, 0.2666, rtol=2e-3)
    df = p.to_frame()
    assert list(df.columns) == list(sun.FRAME_COLUMNS)
    assert len(df) == len(p)
    np.testing.assert_array_equal(df["sun_u"].to_numpy(), p.enu[:, 2])


def test_body_frame(grid):
    p = sun.sun_position(grid)
    yaw, pitch, roll = 30.0, 5.0, -3.0
    b = sun.sun_body(grid, SITE, yaw, pitch, roll)
    np.testing.assert_allclose(b, frames.body_from_enu(p.enu, yaw, pitch, roll), atol=1e-15)
    np.testing.assert_allclose(sun.sun_body(p, yaw_deg=yaw, pitch_deg=pitch, roll_deg=roll), b)
    # Yaw turns the lander counterclockwise seen from above (right-hand about
    # +z): body +y points at azimuth -yaw, so the sun appears at az + yaw.
    by = sun.sun_body(p, yaw_deg=yaw)
    az_b, el_b = frames.az_el_from_vector(by)
    np.testing.assert_allclose(el_b, p.alt_deg, atol=1e-9)
    daz = (az_b - (p.az_deg + yaw) + 180.0) % 360.0 - 180.0
    np.testing.assert_allclose(daz, 0.0, atol=1e-9)
    # Level and aligned: body == ENU.
    np.testing.assert_allclose(sun.sun_body(p), p.enu, atol=1e-15)


# ---------------------------------------------------------------------------
# 5. Input errors, grid, site, kernels
# ---------------------------------------------------------------------------


def test_coverage_guard():
    start, stop = kernels.coverage()
    assert start <= np.datetime64("1900-01-01T00:00")
    assert np.datetime64("2050-01-01") < stop < np.datetime64("2051-01-01")
    with pytest.raises(InputError, match="time_utc") as exc:
        sun.sun_position(["2060-01-01T00:00"])
    assert "2050" in str(exc.value) and "1899" in str(exc.value)
    with pytest.raises(InputError, match="start/stop"):
        sun.sun_events("2050-12-01", "2060-02-01")
    with pytest.raises(InputError):
        kernels.check_window(np.array(["1850-01-01"], dtype="datetime64[ns]"), field="t")
    kernels.check_window(np.array(["2026-01-01"], dtype="datetime64[ns]"))


@pytest.mark.parametrize(
    ("text", "field", "what"),
    [
        ("az,elevation_deg\n0,1\n", "azimuth_deg", "missing column"),
        ("azimuth_deg,elev\n0,1\n", "elevation_deg", "missing column"),
        ("azimuth_deg,elevation_deg\n0,1\n90,nan\n", "elevation_deg", "non-finite"),
        ("azimuth_deg,elevation_deg\n0,1\n90,abc\n", "elevation_deg", "not a number"),
        ("azimuth_deg,elevation_deg\n0,1\n400,2\n", "azimuth_deg", "outside"),
        ("azimuth_deg,elevation_deg\n0,1\n-5,2\n", "azimuth_deg", "outside"),
        ("azimuth_deg,elevation_deg\n0,1\n90,95\n", "elevation_deg", "outside"),
        ("azimuth_deg,elevation_deg\n0,1\n90,2\n90,3\n", "azimuth_deg", "duplicate"),
        ("azimuth_deg,elevation_deg\n0,1\n360,2\n", "azimuth_deg", "duplicate"),
    ],
)
def test_bad_horizon_csv(tmp_path, text, field, what):
    path = tmp_path / "horizon_bad.csv"
    path.write_text(text)
    with pytest.raises(InputError, match=what) as exc:
        sun.HorizonProfile.from_csv(path)
    assert exc.value.field == field
    assert "horizon_bad.csv" in str(exc.value)


def test_horizon_csv_roundtrip(tmp_path):
    path = tmp_path / "horizon.csv"
    path.write_text("# terrain mask\nazimuth_deg, elevation_deg\n270,4\n0,1\n90,3\n360,1\n")
    hp = sun.HorizonProfile.from_csv(path)
    assert hp.azimuth_deg == (0.0, 90.0, 270.0)
    np.testing.assert_allclose(
        hp.elevation_at([0, 45, 90, 180, 315, 360, 720 + 45, -45]),
        [1, 2, 3, 3.5, 2.5, 1, 2, 2.5],
    )
    with pytest.raises(InputError, match="cannot read"):
        sun.HorizonProfile.from_csv(tmp_path / "missing.csv")


def test_time_grid():
    g = sun.time_grid("2026-01-01", "2026-01-01T01:00", "15min")
    assert g.dtype == np.dtype("datetime64[ns]")
    assert len(g) == 5 and g[-1] == np.datetime64("2026-01-01T01:00")
    g = sun.time_grid(np.datetime64("2026-01-01"), "2026-01-01T01:10Z", "0.5h")
    assert len(g) == 3
    assert len(sun.time_grid("2026-01-01", "2026-01-03", "1d")) == 3
    assert len(sun.time_grid("2026-01-01", "2026-01-01T00:01", "30s")) == 3
    assert len(sun.time_grid("2026-01-01", "2026-01-01T02:00", dt.timedelta(hours=1))) == 3
    for bad in ("15", "15 parsecs", "-1h", "0min", "1m"):
        with pytest.raises(InputError, match="step"):
            sun.time_grid("2026-01-01", "2026-01-02", bad)
    with pytest.raises(InputError, match="stop"):
        sun.time_grid("2026-01-02", "2026-01-01")
    with pytest.raises(InputError, match="stop"):
        sun.time_grid("2026-01-02", "2026-01-02")
    with pytest.raises(InputError, match="start"):
        sun.time_grid("not a date", "2026-01-02")


def test_site_validation():
    with pytest.raises(InputError, match="lat_deg"):
        sun.Site(100.0, 0.0)
    with pytest.raises(InputError, match="lat_deg"):
        sun.Site(float("nan"), 0.0)
    with pytest.raises(InputError, match="lon_deg"):
        sun.Site(0.0, float("inf"))
    with pytest.raises(InputError, match="height_m"):
        sun.Site(0.0, 0.0, height_m=-2e6)
    with pytest.raises(InputError, match="time_utc"):
        sun.sun_position(["2026-01-01", "NaT"])
    axes = SITE.enu_axes_me()
    np.testing.assert_allclose(axes @ axes.T, np.eye(3), atol=1e-15)
    np.testing.assert_allclose(np.cross(axes[0], axes[1]), axes[2], atol=1e-15)
    np.testing.assert_allclose(
        np.cross([0, 0, 1.0], axes[2]),
        axes[0] * np.linalg.norm(np.cross([0, 0, 1.0], axes[2])),
        atol=1e-15,
    )
    # The pole has a defined frame.
    pole = sun.Site(90.0, 0.0).enu_axes_me()
    np.testing.assert_allclose(pole @ pole.T, np.eye(3), atol=1e-15)
    # The team's default (-23.814, 182.258) shifts rise by about a minute.
    team = sun.Site(-23.814, 182.258)
    ev = sun.sun_events("2026-01-10", "2026-01-11T12:00", team)
    ours = sun.sun_events("2026-01-10", "2026-01-11T12:00", SITE)
    dt_s = (_times(ev, "sunrise")[0] - _times(ours, "sunrise")[0]) / np.timedelta64(1, "s")
    assert 20 < abs(dt_s) < 180


def test_sun_position_over_a_month_in_one_batch():
    # (its speed is measured in bench/conops.py, "sun positions", not here)
    g = sun.time_grid("2026-01-01", "2026-01-31", "15min")
    p = sun.sun_position(g)
    assert len(p) == 2881
    np.testing.assert_allclose(np.linalg.norm(p.enu, axis=1), 1.0, atol=1e-12)
