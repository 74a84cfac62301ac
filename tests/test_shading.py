"""The shadow engine against analytic shadows, a second method, and invariants."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from hypothesis import example, given, settings
from hypothesis import strategies as st

from lusee_geom import frames
from lusee_geom.errors import InputError
from lusee_geom.layout import Layout
from lusee_geom.shading import ShadowScene, compute_shading


def box(lo, hi) -> trimesh.Trimesh:
    return trimesh.creation.box(bounds=np.array([lo, hi], dtype=float))


def cells(rows) -> Layout:
    """rows: (center, u, v, width, height)."""
    n = len(rows)
    return Layout(
        cell_id=[f"c{i}" for i in range(n)],
        string_id=["s"] * n,
        panel=["p"] * n,
        center_m=[r[0] for r in rows],
        u=[r[1] for r in rows],
        v=[r[2] for r in rows],
        width_m=[r[3] for r in rows],
        height_m=[r[4] for r in rows],
    )


X, Y, Z = (1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0)


# --- analytic cases ------------------------------------------------------------------


@pytest.mark.parametrize("el_deg", [5.0, 12.5, 30.0, 60.0, 85.0])
@pytest.mark.parametrize("az_deg", [180.0, 160.0, 205.0])
def test_wall_shadow_length_matches_trigonometry(el_deg, az_deg):
    # A wall of height H along x at y in [0, T]; sun from the south-ish casts its
    # shadow north. A cell at y in [a, a + L] loses (T + H cos(az - 180)/tan(el) - a) of L.
    H, T, a, L, W = 0.104, 0.002, 0.05, 0.30, 0.2
    wall = box([-2.0, 0.0, 0.0], [2.0, T, H])
    lay = cells([((0.0, a + L / 2, 0.0), X, Y, W, L)])
    s = frames.vector_from_az_el(az_deg, el_deg)[None]
    lit = compute_shading(ShadowScene([wall], lay), s).lit_fraction[0, 0]
    reach = T + H * np.cos(np.radians(az_deg - 180.0)) / np.tan(np.radians(el_deg))
    expected = 1.0 - np.clip(reach - a, 0.0, L) / L
    assert lit == pytest.approx(expected, abs=1e-9)


@pytest.mark.parametrize("el_deg", [2.0, 10.0, 25.0, 45.0])
def test_overhang_shadow_on_vertical_east_cell(el_deg):
    # A horizontal plate sticking out D beyond an east-facing wall at x = 0.5 with
    # the sun due east at elevation el shades the top D tan(el) of the cell.
    D, h = 0.05, 0.15
    plate = box([0.5, -1.0, 0.0], [0.5 + D, 1.0, 0.001])
    enclosure = box([-0.5, -0.5, -0.7], [0.5, 0.5, 0.0])
    lay = cells([((0.5, 0.0, -h / 2), Y, Z, 0.3, h)])
    s = frames.vector_from_az_el(90.0, el_deg)[None]
    lit = compute_shading(ShadowScene([plate, enclosure], lay), s).lit_fraction[0, 0]
    assert lit == pytest.approx(1.0 - min(h, D * np.tan(np.radians(el_deg))) / h, abs=1e-9)


def test_geometry_behind_the_plane_casts_no_shadow():
    # the enclosure below the top face, a box hanging below a raised cell, and the
    # sun low: nothing in front of the cell plane, so fully lit
    enclosure = box([-0.5, -0.5, -0.7], [0.5, 0.5, 0.0])
    below = box([-0.05, -0.05, 0.2], [0.05, 0.05, 0.29])
    lay = cells([((0.0, 0.0, 0.3), X, Y, 0.1, 0.1), ((0.3, 0.3, 0.0), X, Y, 0.1, 0.1)])
    s = frames.vector_from_az_el([10.0, 100.0, 200.0], [60.0, 3.0, 30.0])
    res = compute_shading(ShadowScene([enclosure, below], lay), s)
    np.testing.assert_allclose(res.lit_fraction[:, 0], 1.0, atol=1e-12)


def test_sun_behind_cell_gives_zero_and_cos_incidence():
    wall = box([2.0, 2.0, 0.0], [2.1, 2.1, 0.1])
    lay = cells([((0.0, 0.0, 0.0), X, Y, 0.1, 0.1)])
    s = frames.vector_from_az_el([0.0, 0.0, 0.0], [-5.0, 0.0, 30.0])
    res = compute_shading(ShadowScene([wall], lay), s)
    np.testing.assert_allclose(res.lit_fraction[:, 0], [0.0, 0.0, 1.0], atol=1e-12)
    np.testing.assert_allclose(res.cos_incidence[:, 0], [0.0, 0.0, 0.5], atol=1e-12)


# --- the three exact paths agree -------------------------------------------------------


def _l_shape() -> tuple[trimesh.Trimesh, list[trimesh.Trimesh]]:
    a = box([-0.1, 0.0, 0.0], [0.1, 0.03, 0.12])
    b = box([-0.1, 0.0, 0.0], [-0.07, 0.2, 0.12])
    import manifold3d

    def man(m):
        return manifold3d.Manifold(
            manifold3d.Mesh(
                vert_properties=np.asarray(m.vertices, np.float32),
                tri_verts=np.asarray(m.faces, np.uint32),
            )
        )

    u = (man(a) + man(b)).to_mesh()
    solid = trimesh.Trimesh(u.vert_properties[:, :3], u.tri_verts)
    return solid, [a, b]


def test_non_convex_solid_matches_its_convex_pieces():
    solid, pieces = _l_shape()
    assert solid.is_watertight and not solid.is_convex
    lay = cells(
        [((x, y, 0.0), X, Y, 0.09, 0.09) for x in (-0.25, -0.1, 0.05, 0.2) for y in (0.25, 0.4)]
        + [((x, -0.15, 0.0), X, Y, 0.09, 0.09) for x in (-0.2, 0.0, 0.2)]
    )
    az = np.linspace(0, 360, 13)[:-1]
    s = frames.vector_from_az_el(az, np.linspace(8, 70, 12))
    one = compute_shading(ShadowScene([solid], lay), s).lit_fraction
    two = compute_shading(ShadowScene(pieces, lay), s).lit_fraction
    np.testing.assert_allclose(one, two, atol=1e-7)  # float32 manifold vertices
    assert one.min() < 0.9  # the case does cast shadow


def test_triangle_soup_matches_analytic_wall():
    # an open (non-watertight) zero-thickness wall: the per-triangle path
    H, a, L = 0.1, 0.02, 0.2
    wall = trimesh.Trimesh(
        vertices=[[-2, 0, 0], [2, 0, 0], [2, 0, H], [-2, 0, H]], faces=[[0, 1, 2], [0, 2, 3]]
    )
    assert not wall.is_watertight
    lay = cells([((0.0, a + L / 2, 0.0), X, Y, 0.2, L)])
    el = np.array([10.0, 20.0, 40.0])
    s = frames.vector_from_az_el(180.0, el)
    lit = compute_shading(ShadowScene([wall], lay), s).lit_fraction[:, 0]
    expected = 1.0 - np.clip(H / np.tan(np.radians(el)) - a, 0, L) / L
    np.testing.assert_allclose(lit, expected, atol=1e-9)


# --- invariants --------------------------------------------------------------------------


SUN = st.tuples(st.floats(0, 360), st.floats(1, 89))


@settings(max_examples=30, deadline=None)
@given(sun=SUN, grow=st.floats(1.0, 2.0))
def test_larger_occluder_never_lights_more(sun, grow):
    small = box([-0.05, -0.05, 0.0], [0.05, 0.05, 0.1])
    big = box([-0.05 * grow, -0.05 * grow, 0.0], [0.05 * grow, 0.05 * grow, 0.1 * grow])
    lay = cells([((x, y, 0.0), X, Y, 0.1, 0.1) for x in (-0.3, 0.0, 0.3) for y in (-0.3, 0.3)])
    s = frames.vector_from_az_el(*sun)[None]
    lit_s = compute_shading(ShadowScene([small], lay), s).lit_fraction
    lit_b = compute_shading(ShadowScene([big], lay), s).lit_fraction
    assert np.all((lit_s >= 0) & (lit_s <= 1))
    assert np.all(lit_b <= lit_s + 1e-12)


@settings(max_examples=20, deadline=None)
@given(yaw=st.floats(-180, 180), pitch=st.floats(-60, 60), roll=st.floats(-60, 60), sun=SUN)
@example(yaw=0.0, pitch=1.192092896e-07, roll=0.0, sun=(0.0, 3.0))  # issue 16's failure
@example(yaw=1e-9, pitch=0.0, roll=-1e-9, sun=(90.0, 1.0))
def test_rotating_everything_together_changes_nothing(yaw, pitch, roll, sun, lusee_scene):
    assembly, layout = lusee_scene
    meshes = assembly.posed()
    s = frames.vector_from_az_el(*sun)[None]
    ref = compute_shading(ShadowScene(meshes, layout), s).lit_fraction
    r = frames.enu_from_body(yaw, pitch, roll)
    # Rotate the vertices themselves: trimesh's ``apply_transform`` returns the
    # mesh unchanged for a matrix within 1e-8 of the identity, which moved the
    # cells but not the parts for a 1e-7 deg pitch (issue 16).
    rot_meshes = [
        trimesh.Trimesh(np.asarray(m.vertices) @ r.T, m.faces, process=False) for m in meshes
    ]
    rot_layout = layout.transformed(r)
    got = compute_shading(ShadowScene(rot_meshes, rot_layout), s @ r.T).lit_fraction
    # float64 rotation error: eps * 3 m (the monopoles' reach) = 7e-16 m, stretched
    # by at most 1/tan(1 deg) = 57 along the shadow, is 4e-14 m of edge shift; over
    # a cell's perimeter / area (0.27 m / 0.006 m2) that is 2e-12 of lit fraction.
    np.testing.assert_allclose(got, ref, atol=1e-9)


def test_exact_path_resolves_a_1e_9_rad_rotation():
    # Moving only the cells by a 1e-7 deg pitch (2e-9 rad) shifts the shadow on them
    # by about 2e-9 rad x 2 m = 4e-9 m, which the exact path must see (the failure
    # of issue 16 was this, from the test rotating the cells but not the parts).
    from lusee_geom.assembly import load_assembly
    from lusee_geom.layout_generators import default_layout

    assembly, layout = load_assembly("builtin:lusee_night"), default_layout()
    meshes = assembly.posed()
    s = frames.vector_from_az_el(0.0, 3.0)[None]
    r = frames.enu_from_body(0.0, 1.192092896e-07, 0.0)
    ref = compute_shading(ShadowScene(meshes, layout), s @ r.T).lit_fraction
    moved = compute_shading(ShadowScene(meshes, layout.transformed(r)), s @ r.T).lit_fraction
    diff = np.abs(moved - ref).max()
    assert 1e-9 < diff < 1e-6


@pytest.fixture(scope="module")
def lusee_scene():
    from lusee_geom.assembly import load_assembly
    from lusee_geom.layout_generators import default_layout

    return load_assembly("builtin:lusee_night"), default_layout()


# --- bad input ---------------------------------------------------------------------------


def test_bad_inputs_raise_clear_errors():
    lay = cells([((0.0, 0.0, 0.0), X, Y, 0.1, 0.1)])
    scene = ShadowScene([box([0, 0, 0], [0.1, 0.1, 0.1])], lay)
    with pytest.raises(InputError, match="not finite"):
        compute_shading(scene, [[0.0, np.nan, 1.0]])
    with pytest.raises(InputError, match="zero"):
        compute_shading(scene, [[0.0, 0.0, 0.0]])
    with pytest.raises(InputError, match="method"):
        compute_shading(scene, [[0.0, 0.0, 1.0]], method="magic")
    with pytest.raises(InputError, match="resolution_mm"):
        compute_shading(scene, [[0.0, 0.0, 1.0]], method="rays", resolution_mm=0.0)
    with pytest.raises(InputError, match="no parts"):
        ShadowScene([], lay)
    with pytest.raises(InputError, match="sun_disk"):
        compute_shading(scene, [[0.0, 0.0, 1.0]], sun_disk="square")


# --- rays against exact, brute force, and each other ------------------------------------


@pytest.fixture(scope="module")
def default_day():
    """The default scenario's lunar cycle, every 3 h, and its scene."""
    from lusee.chain import ModelChain
    from lusee.scenario import default_scenario

    scenario = default_scenario().with_overrides({"time.step": "3h"})
    sun = ModelChain(scenario).sun
    scene = ShadowScene.from_assembly(scenario.assembly(), scenario.layout())
    exact = compute_shading(scene, sun.sun_body)
    return scene, sun.sun_body, exact.lit_fraction


def test_rays_converge_to_exact_on_the_default_day(default_day):
    scene, s, exact = default_day
    err = {}
    for res in (4.0, 2.0, 1.0):
        lit = compute_shading(scene, s, method="rays", resolution_mm=res).lit_fraction
        err[res] = np.abs(lit - exact).max()
    assert err[1.0] <= 0.015  # measured 0.0086 at 15 min steps, 0.006 here
    assert err[1.0] < err[2.0] < err[4.0]
    assert exact.min() == 0.0 and (exact < 1).mean() > 0.01  # there is shadow to resolve


def test_culled_masks_identical_to_brute_force(default_day):
    scene, s, _ = default_day
    culled = compute_shading(scene, s, method="rays", resolution_mm=2.0)
    brute = compute_shading(scene, s, method="rays", resolution_mm=2.0, cull=False)
    assert np.array_equal(culled.masks.packed, brute.masks.packed)
    np.testing.assert_array_equal(culled.lit_fraction, brute.lit_fraction)
    np.testing.assert_allclose(culled.masks.lit_fraction(), culled.lit_fraction, atol=1e-12)
    assert culled.rays_traced < 0.2 * brute.rays_traced


def test_every_available_ray_backend_gives_the_same_masks(default_day):
    from lusee_geom.backends import ray_backends

    scene, s, _ = default_day
    sub = s[::6]
    names = [b.name for b in ray_backends() if b.available]
    assert "embreex" in names
    masks = {
        name: compute_shading(scene, sub, method="rays", resolution_mm=6.0, backend=name).masks
        for name in names
    }
    for name, m in masks.items():
        assert np.array_equal(m.packed, masks["embreex"].packed), name


def test_sun_disk_matches_numerical_integration_of_the_analytic_edge():
    # penumbra: averaging the wall's analytic shadow over the solar disk
    H, T, a, L = 0.104, 0.002, 0.05, 0.30
    wall = box([-2.0, 0.0, 0.0], [2.0, T, H])
    lay = cells([((0.0, a + L / 2, 0.0), X, Y, 0.2, L)])
    el0, radius = 12.0, 0.2666
    s = frames.vector_from_az_el(180.0, el0)[None]
    scene = ShadowScene([wall], lay)
    point = compute_shading(scene, s).lit_fraction[0, 0]
    disk = compute_shading(scene, s, sun_disk="disk", angular_radius_deg=radius, disk_samples=64)
    # reference: uniform disk, the shadow depends on the elevation offset only
    x = np.linspace(-1, 1, 20001)
    weight = np.sqrt(1 - x**2)
    el = np.radians(el0 + radius * x)
    reach = T + H / np.tan(el)
    ref = np.sum(weight * (1 - np.clip(reach - a, 0, L) / L)) / weight.sum()
    assert disk.lit_fraction[0, 0] == pytest.approx(ref, abs=2e-4)
    assert abs(disk.lit_fraction[0, 0] - point) < 2e-3  # the penumbra barely matters


def test_refuses_a_resolution_that_would_not_fit_in_memory(default_day):
    scene, s, _ = default_day
    with pytest.raises(InputError, match="GiB"):
        compute_shading(scene, np.repeat(s, 200, axis=0), method="rays", resolution_mm=0.01)


@pytest.mark.parametrize("lift_m", [2e-9, 1e-7, 5e-6])
def test_a_face_cells_sit_flush_on_does_not_shade_them(lift_m):
    # CAD noise or a tiny rotation can put a face's vertices a hair above the
    # cell plane: it must not cast its whole footprint as shadow
    slab = box([-0.5, -0.5, -0.7], [0.5, 0.5, lift_m])
    lay = cells([((0.2, 0.2, 0.0), X, Y, 0.1, 0.1)])
    s = frames.vector_from_az_el([0.0, 120.0], [1.0, 30.0])
    for method in ("exact", "rays"):
        lit = compute_shading(ShadowScene([slab], lay), s, method=method, resolution_mm=10)
        np.testing.assert_allclose(lit.lit_fraction, 1.0, atol=1e-12)


def test_cells_buried_in_a_solid_are_found_by_area():
    # a box over the east half of a cell: the centre is free, 2 of 5 probe columns
    # (x = +0.01, +0.03 of a 0.1 m cell) are inside, 40 % of the area
    lay = cells([((0.0, 0.0, 0.0), X, Y, 0.1, 0.1), ((0.5, 0.0, 0.0), X, Y, 0.1, 0.1)])
    over = box([0.005, -0.2, -0.01], [0.2, 0.2, 0.05])
    hits = ShadowScene([over], lay, ["bracket"]).buried_cells()
    assert hits == [{"cell_id": "c0", "part": "bracket", "fraction": pytest.approx(0.4)}]
    # a part standing next to the cells buries none
    assert ShadowScene([box([1.0, 1.0, 0.0], [1.1, 1.1, 0.3])], lay).buried_cells() == []


def test_shading_refuses_a_buried_cell():
    from lusee.chain import ModelChain
    from lusee.scenario import load_scenario
    from lusee_geom.assembly import Assembly

    sc = load_scenario(None).with_overrides(
        {"time.start": "2026-01-11T00:00", "time.stop": "2026-01-11T06:00", "time.step": "3h"}
    )
    chain = ModelChain(sc, use_cache=False)
    cell = chain.layout.select(panel="top")
    c = cell.center_m[0]
    lump = box(c - np.array([0.01, 0.01, 0.01]), c + np.array([0.01, 0.01, 0.02]))  # 2 cm
    chain._assembly = Assembly.from_meshes([("lump", "fixed", lump)])
    with pytest.raises(InputError, match="inside a solid part"):
        _ = chain.shading
