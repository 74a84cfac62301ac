"""The body-frame shading LUT against direct exact shading, and its file format."""

from __future__ import annotations

import numpy as np
import pytest
import xarray as xr
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from lusee_geom import frames
from lusee_geom import lut as lutmod
from lusee_geom.assembly import load_assembly
from lusee_geom.errors import InputError
from lusee_geom.layout_generators import default_layout
from lusee_geom.lut import (
    ShadingLUT,
    build_lut,
    build_lut_for_assembly,
    default_azimuth_grid_deg,
    default_elevation_grid_deg,
    interpolation_error,
)
from lusee_geom.shading import COS_MIN, ShadowScene, compute_shading

COARSE_AZ = np.arange(0.0, 360.0, 30.0)
COARSE_EL = np.array([-20.0, -5.0, 0.0, 2.0, 5.0, 10.0, 20.0, 45.0, 90.0])


@pytest.fixture(scope="module")
def assembly():
    return load_assembly("builtin:lusee_night")


@pytest.fixture(scope="module")
def layout():
    return default_layout()


@pytest.fixture(scope="module")
def scene(assembly, layout):
    return ShadowScene.from_assembly(assembly, layout, 0.0)


@pytest.fixture(scope="module")
def default_lut(assembly, layout):
    """The default grid on the default instrument (all 104 cells; about 7-8 s)."""
    return build_lut_for_assembly(assembly, layout, 0.0)


@pytest.fixture(scope="module")
def coarse_lut(scene):
    return build_lut(scene, COARSE_AZ, COARSE_EL)


def direct(scene, s):
    return compute_shading(scene, s, method="exact").lit_fraction


# --- grids ---------------------------------------------------------------------------


def test_default_grids():
    el = default_elevation_grid_deg()
    assert el[0] == -20.0 and el[-1] == 90.0 and 0.0 in el
    assert np.all(np.diff(el) > 0)
    step = np.diff(el)
    near = (el[:-1] >= 0.0) & (el[:-1] < 2.0)
    assert step[near].max() <= 0.25  # finer near the horizon ...
    assert step[el[:-1] >= 60.0].min() >= 3.0  # ... coarser toward the zenith
    assert default_elevation_grid_deg(-45.0)[0] == -45.0
    assert default_elevation_grid_deg(0.0)[0] == 0.0
    az = default_azimuth_grid_deg()
    assert az.shape == (180,) and az[0] == 0.0 and az[-1] == 358.0
    assert default_azimuth_grid_deg(7.5).shape == (48,)
    for bad in (0.0, -1.0, 7.0, np.nan):
        with pytest.raises(InputError, match="step_deg"):
            default_azimuth_grid_deg(bad)
    for bad in (1.0, -91.0, np.nan):
        with pytest.raises(InputError, match="min_el_deg"):
            default_elevation_grid_deg(bad)


@pytest.mark.parametrize(
    ("az", "el", "field"),
    [
        ([0.0, 360.0], [0.0, 90.0], "az_deg"),
        ([10.0, 5.0], [0.0, 90.0], "az_deg"),
        ([0.0, 10.0], [0.0], "el_deg"),
        ([0.0, 10.0], [10.0, 0.0], "el_deg"),
        ([0.0, 10.0], [0.0, 91.0], "el_deg"),
        ([0.0, np.nan], [0.0, 90.0], "az_deg"),
    ],
)
def test_build_rejects_bad_grids(scene, az, el, field):
    with pytest.raises(InputError, match=field):
        build_lut(scene, az, el)


def test_build_is_one_batched_exact_call(scene, monkeypatch):
    calls = []
    real = lutmod.compute_shading

    def spy(sc, s, **kw):
        calls.append((len(s), kw.get("method")))
        return real(sc, s, **kw)

    monkeypatch.setattr(lutmod, "compute_shading", spy)
    done = []
    lut = build_lut(scene, COARSE_AZ, COARSE_EL, progress=done.append)
    # the zenith row is one direction, copied to every azimuth
    assert calls == [(len(COARSE_AZ) * (len(COARSE_EL) - 1) + 1, "exact")]
    assert sum(done) == calls[0][0]
    assert lut.lit_fraction.shape == (12, 9, 104) and lut.lit_fraction.dtype == np.float64


def test_disk_sun_model(scene):
    lut = build_lut(scene, COARSE_AZ, COARSE_EL, sun_disk="disk", disk_samples=4)
    assert lut.metadata["sun_disk"] == "disk" and lut.metadata["disk_samples"] == "4"
    a, e = np.meshgrid(COARSE_AZ, COARSE_EL[:-1], indexing="ij")
    s = frames.vector_from_az_el(a.ravel(), e.ravel())
    want = compute_shading(scene, s, sun_disk="disk", disk_samples=4).lit_fraction
    np.testing.assert_allclose(lut.lit_fraction_at(s), want, rtol=0, atol=1e-12)
    r = interpolation_error(lut, scene, n_samples=20)  # compares with the disk model
    assert r["n_samples"] == 20 and r["bands"]["-20-0"]["max_abs"] < 1e-12


def test_metadata(default_lut, assembly, layout):
    m = default_lut.metadata
    assert m["assembly_sha256"] == assembly.content_hash()
    assert m["layout_sha256"] == layout.content_hash()
    assert m["turntable_deg"] == "0.0"
    assert m["method"] == "exact"
    assert m["format"] == lutmod.LUT_FORMAT
    assert "lusee_version" in m and "az: 180 nodes" in m["grid"] and "el: 67 nodes" in m["grid"]
    assert all(isinstance(v, str) for v in m.values())
    other = ShadowScene.from_assembly(assembly, layout, 30.0)
    assert lutmod.scene_geometry_hash(other) != m["scene_geometry_sha256"]


# --- exactness at the nodes ----------------------------------------------------------


def test_nodes_equal_direct_computation_coarse(coarse_lut, scene):
    a, e = np.meshgrid(COARSE_AZ, COARSE_EL, indexing="ij")
    s = frames.vector_from_az_el(a.ravel(), e.ravel())
    want = direct(scene, s)
    np.testing.assert_allclose(coarse_lut.lit_fraction.reshape(-1, 104), want, rtol=0, atol=1e-12)
    np.testing.assert_allclose(coarse_lut.lit_fraction_at(s), want, rtol=0, atol=1e-12)


def test_nodes_equal_direct_computation_default_grid(default_lut, scene):
    rng = np.random.default_rng(3)
    i = rng.integers(0, default_lut.az_deg.size, 400)
    j = rng.integers(0, default_lut.el_deg.size, 400)
    s = frames.vector_from_az_el(default_lut.az_deg[i], default_lut.el_deg[j])
    want = direct(scene, s)
    np.testing.assert_allclose(default_lut.lit_fraction[i, j], want, rtol=0, atol=1e-12)
    np.testing.assert_allclose(default_lut.lit_fraction_at(s), want, rtol=0, atol=1e-12)


# --- off-grid accuracy ---------------------------------------------------------------


def test_off_grid_error_default_grid(default_lut, scene):
    r = interpolation_error(default_lut, scene, n_samples=1500, seed=11)
    # Measured (1500 samples, seed 11): max 0.49, RMS 0.0064, max x cos 0.16;
    # bands max/RMS: -20-0 0/0, 0-5 0.49/0.016, 5-15 0.25/0.011, 15-90 0.15/0.0037.
    # The maxima are thin monopole shadows that cross a cell between two nodes.
    assert r["n_samples"] == 1500 and r["n_cells"] == 104
    assert r["rms_abs"] < 0.010
    assert r["max_abs_x_cos"] < 0.25
    b = r["bands"]
    assert set(b) == {"-20-0", "0-5", "5-15", "15-90"}
    assert b["-20-0"]["max_abs"] < 1e-12  # nothing shades the side panels below the plane
    assert b["0-5"]["rms_abs"] < 0.03 and b["0-5"]["max_abs"] <= 1.0
    assert b["5-15"]["rms_abs"] < 0.018 and b["5-15"]["max_abs"] < 0.45
    assert b["15-90"]["rms_abs"] < 0.006 and b["15-90"]["max_abs"] < 0.25
    assert sum(v["n_samples"] for v in b.values()) == 1500


def test_interpolation_error_checks_cells(coarse_lut, assembly, layout):
    sub = ShadowScene.from_assembly(assembly, layout.select(panel="east"), 0.0)
    with pytest.raises(InputError, match="cells"):
        interpolation_error(coarse_lut, sub, n_samples=4)


# --- azimuth wrap, zenith, back faces ------------------------------------------------


@pytest.mark.parametrize("el", [0.6, 3.3, 12.0, 37.0])
def test_periodic_azimuth(default_lut, el):
    lut = default_lut
    v = lut.lit_fraction_at(frames.vector_from_az_el([358.0, 359.9, 360.0 - 1e-9, 0.0, 0.1], el))
    f358, f3599, f_end, f0, f01 = v
    np.testing.assert_allclose(f_end, f0, atol=1e-8)  # continuous across 360 -> 0
    both = (f358 > 0) & (f0 > 0)
    np.testing.assert_allclose(f3599[both], (0.05 * f358 + 0.95 * f0)[both], atol=1e-9)
    # 359.9 and 0.1 are 0.2 deg apart: they differ by at most 0.1 of the adjacent node steps
    f2 = lut.lit_fraction_at(frames.vector_from_az_el(2.0, el))[0]
    bound = 0.05 * (np.abs(f0 - f358) + np.abs(f2 - f0)) + 1e-9
    assert np.all(np.abs(f3599 - f01)[both] <= bound[both])


def test_periodic_azimuth_grid_not_starting_at_zero(scene):
    az = np.arange(15.0, 360.0, 30.0)
    lut = build_lut(scene, az, [0.0, 10.0, 30.0, 90.0])
    top = lut.normal[:, 2] > 0.5  # the top cells face the sun at every node used here
    v = lut.lit_fraction_at(frames.vector_from_az_el([345.0, 5.0, 15.0], 30.0))
    np.testing.assert_allclose(v[1][top], ((v[0] + 2 * v[2]) / 3.0)[top], atol=1e-9)
    a = lut.lit_fraction_at(frames.vector_from_az_el(0.0, 30.0))[0]
    np.testing.assert_allclose(a[top], 0.5 * (v[0] + v[2])[top], atol=1e-9)


def test_zenith_consistency(default_lut, scene):
    lut = default_lut
    assert np.all(lut.lit_fraction[:, -1] == lut.lit_fraction[0, -1])  # one row at el 90
    az = np.linspace(0.0, 360.0, 37)
    up = frames.vector_from_az_el(az, 90.0)
    up = np.concatenate([up, [[0, 0, 1], [1e-13, -1e-13, 1.0], [0, 0, 2.5]]])
    v = lut.lit_fraction_at(up)
    np.testing.assert_allclose(v[:-2], np.broadcast_to(v[0], v[:-2].shape), rtol=0, atol=1e-14)
    np.testing.assert_array_equal(v[-1], v[-3])  # the length does not matter
    # 8e-12 deg off the zenith: a tiny share of the 87 deg row, continuous
    np.testing.assert_allclose(v[-2], v[0], rtol=0, atol=1e-12)
    np.testing.assert_allclose(v[0], direct(scene, [[0.0, 0.0, 1.0]])[0], atol=1e-12)
    # approaching the zenith from any azimuth converges on that value
    # (the lit fraction of the vertical side cells jumps from 0 to lit at their
    # plane, as the direct computation does: compare lit x cos for those)
    s_near = frames.vector_from_az_el(az, 90.0 - 1e-7)
    near = lut.lit_fraction_at(s_near)
    top = lut.normal[:, 2] > 0.5
    np.testing.assert_allclose(
        near[:, top], np.broadcast_to(v[0, top], near[:, top].shape), atol=1e-6
    )
    power = near * np.clip(s_near @ lut.normal.T, 0.0, None)
    np.testing.assert_allclose(power[:, ~top], 0.0, atol=1e-8)


def test_back_faces_are_zero_and_plane_crossing_is_not_ramped(default_lut, scene):
    lut = default_lut
    rng = np.random.default_rng(5)
    s = rng.normal(size=(3000, 3))
    v = lut.lit_fraction_at(s)
    cos = (s / np.linalg.norm(s, axis=1, keepdims=True)) @ lut.normal.T
    assert np.all(v[cos <= COS_MIN] == 0.0)
    assert np.all((v >= 0.0) & (v <= 1.0))
    # Just above the top plane (el 0.1 deg, between the el 0 row, all 0 for top
    # cells, and the 0.25 row) the top cells take the lit-side value, not a ramp
    # from 0: compare with direct shading there.
    top = lut.normal[:, 2] > 0.5
    az = np.arange(1.0, 360.0, 10.0)
    s = frames.vector_from_az_el(az, 0.1)
    got, want = lut.lit_fraction_at(s)[:, top], direct(scene, s)[:, top]
    assert want.mean() > 0.5  # most of the top is lit at el 0.1
    assert np.abs(got - want).mean() < 0.02
    # same for the East panel (normal +x) at az 0.5 deg, just past its plane
    east = lut.normal[:, 0] > 0.5
    s = frames.vector_from_az_el(0.5, np.array([-10.0, 20.0, 50.0]))
    np.testing.assert_allclose(
        lut.lit_fraction_at(s)[:, east], direct(scene, s)[:, east], atol=0.05
    )


def test_out_of_range_policies(scene):
    lut = build_lut(scene, COARSE_AZ, [-10.0, 0.0, 10.0, 40.0])  # stops short of 90
    low = frames.vector_from_az_el([75.0, 75.0], [-35.0, -10.0])
    v = lut.lit_fraction_at(low)
    np.testing.assert_array_equal(v[0], v[1])  # clamp: same azimuth, lowest row
    nan = lut.lit_fraction_at(low, out_of_range="nan")
    cos0 = low[0] @ lut.normal.T
    assert np.all(np.isnan(nan[0][cos0 > COS_MIN])) and np.all(nan[0][cos0 <= COS_MIN] == 0)
    np.testing.assert_array_equal(nan[1], v[1])
    with pytest.raises(InputError, match="outside"):
        lut.lit_fraction_at(low, out_of_range="raise")
    edge = frames.vector_from_az_el(COARSE_AZ, -10.0)  # the lowest row itself is in range
    got = lut.lit_fraction_at(edge, out_of_range="raise")
    np.testing.assert_allclose(got, lut.lit_fraction[:, 0], rtol=0, atol=1e-12)
    high = lut.lit_fraction_at(frames.vector_from_az_el([20.0, 20.0], [60.0, 40.0]))
    np.testing.assert_allclose(high[0], high[1], rtol=0, atol=1e-14)
    with pytest.raises(InputError, match="out_of_range"):
        lut.lit_fraction_at(low, out_of_range="extrapolate")


@pytest.mark.parametrize("bad", [np.zeros((2, 3)), np.ones((2, 2)), [[np.nan, 0.0, 1.0]]])
def test_lookup_rejects_bad_vectors(coarse_lut, bad):
    with pytest.raises(InputError, match="sun_body"):
        coarse_lut.lit_fraction_at(bad)


def test_lookup_is_chunk_invariant(coarse_lut):
    rng = np.random.default_rng(9)
    s = rng.normal(size=(lutmod._CHUNK * 2 + 17, 3))
    whole = coarse_lut.lit_fraction_at(s)
    parts = np.concatenate(
        [coarse_lut.lit_fraction_at(s[k : k + 1000]) for k in range(0, len(s), 1000)]
    )
    np.testing.assert_array_equal(whole, parts)
    np.testing.assert_array_equal(coarse_lut.lit_fraction_at(s[5]), whole[5:6])


@settings(
    max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(
    az=st.floats(0.0, 360.0, allow_nan=False),
    el=st.floats(-90.0, 90.0, allow_nan=False),
)
def test_lookup_in_unit_interval_and_zero_behind(coarse_lut, az, el):
    s = frames.vector_from_az_el(az, el)[None]
    v = coarse_lut.lit_fraction_at(s)[0]
    assert np.all((v >= 0.0) & (v <= 1.0))
    assert np.all(v[(s[0] @ coarse_lut.normal.T) <= COS_MIN] == 0.0)


# --- attitude reuse ------------------------------------------------------------------


@pytest.mark.parametrize(("yaw", "pitch", "roll"), [(8.0, -10.0, 6.0), (-10.0, 10.0, -10.0)])
def test_attitude_reuse(default_lut, scene, assembly, layout, yaw, pitch, roll):
    # A synthetic sun path in site ENU: rising in the east, setting in the west.
    t = np.linspace(0.02, 0.98, 120)
    az_enu = 90.0 + 180.0 * t
    el_enu = 65.0 * np.sin(np.pi * t)
    s_enu = frames.vector_from_az_el(az_enu, el_enu)
    s_body = frames.body_from_enu(s_enu, yaw, pitch, roll)
    want = direct(scene, s_body)
    got = default_lut.lit_fraction_at(s_body)
    err = np.abs(got - want)
    # measured max / RMS / max x cos: 0.45 / 0.0067 / 0.035 for (8, -10, 6),
    # 0.12 / 0.0037 / 0.054 for (-10, 10, -10)
    cos = np.clip(s_body @ layout.normal.T, 0.0, None)
    assert np.sqrt(np.mean(err**2)) < 0.012
    assert (err * cos).max() < 0.15
    assert err.max() < 0.7
    # the lander tilted in ENU, shaded directly, sees the same lit fractions:
    r = frames.enu_from_body(yaw, pitch, roll)
    tilted = ShadowScene(assembly.posed(0.0, yaw, pitch, roll, frame="enu"), layout.transformed(r))
    np.testing.assert_allclose(direct(tilted, s_enu), want, atol=1e-9)
    # body vectors that land on grid nodes are reproduced exactly
    nodes = frames.vector_from_az_el(default_lut.az_deg[::17], default_lut.el_deg[30])
    s_enu_nodes = frames.enu_from_body_vectors(nodes, yaw, pitch, roll)
    back = frames.body_from_enu(s_enu_nodes, yaw, pitch, roll)
    np.testing.assert_allclose(
        default_lut.lit_fraction_at(back), direct(scene, nodes), rtol=0, atol=1e-9
    )


# --- files ---------------------------------------------------------------------------


def test_netcdf_round_trip_exact(default_lut, tmp_path):
    path = default_lut.to_netcdf(tmp_path / "lut.nc")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["lut.nc"]  # no temporary left
    back = ShadingLUT.from_netcdf(path)
    for name in ("az_deg", "el_deg", "normal", "lit_fraction"):
        a, b = getattr(default_lut, name), getattr(back, name)
        assert a.dtype == b.dtype and np.array_equal(a, b), name
    assert list(back.cell_id) == list(default_lut.cell_id)
    assert back.metadata == default_lut.metadata
    s = np.random.default_rng(2).normal(size=(500, 3))
    np.testing.assert_array_equal(back.lit_fraction_at(s), default_lut.lit_fraction_at(s))
    with xr.open_dataset(path, engine="h5netcdf") as ds:
        assert ds["lit_fraction"].dims == ("az", "el", "cell")
        # CF-1.10 (issue 15): typed attributes, coordinate variables with units
        assert ds.attrs["turntable_deg"] == 0.0 and ds.attrs["Conventions"] == "CF-1.10"
        assert ds["az"].attrs["units"] == "degree" and ds["el"].attrs["units"] == "degree"
        np.testing.assert_array_equal(ds["az"].values, default_lut.az_deg)
        assert ds["lit_fraction"].encoding.get("zlib") or ds["lit_fraction"].encoding.get(
            "compression"
        )


def test_bad_files_raise_input_error(coarse_lut, tmp_path):
    missing = tmp_path / "nope.nc"
    with pytest.raises(InputError, match=r"nope\.nc"):
        ShadingLUT.from_netcdf(missing)
    junk = tmp_path / "junk.nc"
    junk.write_text("not a netcdf file\n")
    with pytest.raises(InputError, match=r"junk\.nc"):
        ShadingLUT.from_netcdf(junk)
    ds = coarse_lut.to_dataset()
    cases = {
        "no_lit.nc": (ds.drop_vars("lit_fraction"), "lit_fraction"),
        "no_normal.nc": (ds.drop_vars("normal"), "normal"),
        "no_el.nc": (ds.drop_vars("el_deg"), "el_deg"),
        "dims.nc": (ds.transpose("el", "az", "cell", "xyz"), "lit_fraction"),
        "range.nc": (ds.assign(lit_fraction=ds["lit_fraction"] * 2.0), "lit_fraction"),
        "grid.nc": (ds.assign_coords(el_deg=("el", ds["el_deg"].values[::-1].copy())), "el_deg"),
    }
    for name, (bad, field) in cases.items():
        bad.to_netcdf(tmp_path / name, engine="h5netcdf")
        with pytest.raises(InputError) as info:
            ShadingLUT.from_netcdf(tmp_path / name)
        assert name in str(info.value) and info.value.field == field, name


def test_lut_rejects_inconsistent_shapes(coarse_lut):
    with pytest.raises(InputError, match="lit_fraction"):
        ShadingLUT(
            coarse_lut.az_deg,
            coarse_lut.el_deg,
            coarse_lut.cell_id,
            coarse_lut.normal,
            coarse_lut.lit_fraction[:, :-1],
            {},
        )
    assert not coarse_lut.lit_fraction.flags.writeable


def test_compiled_interpolation_gives_the_numpy_floats(coarse_lut, monkeypatch):
    """The compiled interpolation loop (``lusee_geom.lut._interp_kernel``, used with
    numba) returns the NumPy code's floats bit for bit: random directions over the
    whole sphere (below the table's elevations, the poles, grazing cells), at the
    nodes, and each ``out_of_range`` mode; the loop run by Python gives them too."""
    rng = np.random.default_rng(7)
    v = rng.normal(size=(6000, 3))
    v[:50] = [0.0, 0.0, 1.0]  # the zenith
    nodes = frames.vector_from_az_el(*np.meshgrid(coarse_lut.az_deg, coarse_lut.el_deg))
    v = np.concatenate([v, nodes.reshape(-1, 3)])
    monkeypatch.setenv("LUSEE_SIM_BACKEND", "numpy")
    ref = {mode: coarse_lut.lit_fraction_at(v, out_of_range=mode) for mode in ("clamp", "nan")}
    assert lutmod._interp_kernel() is None
    python_loop = lutmod._build_interp(lambda f: f)
    monkeypatch.setattr(lutmod, "_interp_kernel", lambda: python_loop)
    few = v[::40]
    np.testing.assert_array_equal(coarse_lut.lit_fraction_at(few), ref["clamp"][::40])
    monkeypatch.undo()
    pytest.importorskip("numba", reason="the compiled loop needs numba (the fast extra)")
    monkeypatch.setenv("LUSEE_SIM_BACKEND", "numba")
    compiled = lutmod._interp_kernel()
    assert compiled is not None
    used = []
    monkeypatch.setattr(lutmod, "_interp_kernel", lambda: used.append(1) or compiled)
    for mode, want in ref.items():
        np.testing.assert_array_equal(coarse_lut.lit_fraction_at(v, out_of_range=mode), want)
    assert len(used) >= 2  # the compiled loop gave them (once per chunk)
    # compile_lookup (what a Dask worker runs before its tasks) makes the one
    # signature the lookups use: no compilation inside a task
    assert lutmod.compile_lookup() and len(compiled.signatures) == 1
