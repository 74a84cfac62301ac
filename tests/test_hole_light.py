"""Light through the holes of open parts (lusee_geom.hole_light) and the
``sampled`` method's ``through_holes`` option, against the exact polygons."""

from __future__ import annotations

import manifold3d
import numpy as np
import pytest
import trimesh

from lusee_geom import frames
from lusee_geom import hole_light as H
from lusee_geom.sampled import sampled_lit_fraction
from lusee_geom.shading import ShadowScene, compute_shading
from lusee_geom.shadow_geometry import COS_MIN
from tests.test_shading import X, Y, cells
from tests.test_shading_scale import SUN, _open_deck, _ring_layout


def _numba_pairing() -> None:
    """Skip unless the compiled pairing runs (numba installed, not turned off by
    ``LUSEE_SIM_BACKEND=numpy``)."""
    pytest.importorskip("numba")
    if H.pieces_backend() != "numba":
        pytest.skip("the compiled pairing is turned off (LUSEE_SIM_BACKEND=numpy)")


def _deck_top():
    """The open test deck's top plane, its hole fans and the sun vectors it faces."""
    scene = ShadowScene(_open_deck(seg=32, drop=0.1), _ring_layout())
    plane = scene.planes[0]
    return plane, scene.plane_hole_fans(0), SUN[SUN @ plane.normal > COS_MIN]


def _areas(p: H.HolePieces, n_t: int, k: int) -> np.ndarray:
    out = np.zeros((n_t, k))
    np.add.at(out, (p.step, p.cell), p.area)
    return out


def test_compiled_python_and_numpy_pairings_give_the_same_pieces():
    _numba_pairing()
    plane, fans, s = _deck_top()
    assert fans is not None and len(fans.body) > 50
    k = len(plane.cells)
    ref = _areas(H.hole_pieces(fans, plane, s, kernel=None), len(s), k)  # vectorised pairing
    assert ref.sum() > 1e-6  # light through holes to find [m2]
    compiled = H.hole_pieces(fans, plane, s)
    assert H.pieces_backend() == "numba"
    python = H.hole_pieces(fans, plane, s[:2], kernel=H._build_kernel(lambda f: f))
    np.testing.assert_allclose(_areas(compiled, len(s), k), ref, rtol=0, atol=1e-15)
    np.testing.assert_allclose(_areas(python, 2, k), ref[:2], rtol=0, atol=1e-15)
    # each polygon's stated centroid and area are those of its corners
    a, c = H._area_centroid(compiled.corners, compiled.n_corners)
    np.testing.assert_allclose(a, compiled.area, rtol=1e-9, atol=1e-18)
    np.testing.assert_allclose(c, compiled.centroid, rtol=0, atol=1e-9)


def test_fans_out_of_body_order_give_the_same_pieces():
    _numba_pairing()
    import dataclasses

    plane, fans, s = _deck_top()
    perm = np.random.default_rng(1).permutation(len(fans.body))
    assert (np.diff(fans.body[perm]) < 0).any()
    shuffled = dataclasses.replace(
        fans, x2d=fans.x2d[perm], d=fans.d[perm], normal=fans.normal[perm], body=fans.body[perm]
    )
    a, b = H.hole_pieces(fans, plane, s), H.hole_pieces(shuffled, plane, s)
    key_a = sorted(zip(a.step, a.cell, a.front, a.back, np.round(a.area, 18), strict=True))
    key_b = sorted(zip(b.step, b.cell, perm[b.front], perm[b.back], np.round(b.area, 18),
                       strict=True))  # fmt: skip
    assert len(key_a) > 10 and key_a == key_b  # the same pairs, named in the caller's order


@pytest.mark.parametrize("kernel", ["auto", None])
def test_small_pieces_are_summed_per_step_and_cell_not_listed(kernel):
    _numba_pairing()
    plane, fans, s = _deck_top()
    k = len(plane.cells)
    every = H.hole_pieces(fans, plane, s, kernel=kernel)
    cut = float(np.median(every.area))  # half of them under it
    got = H.hole_pieces(fans, plane, s, kernel=kernel, small_m2=cut)
    assert len(got.area) == (every.area >= cut).sum() and got.area.min() >= cut
    small = np.zeros((len(s), k))
    under = every.area < cut
    np.add.at(small, (every.step[under], every.cell[under]), every.area[under])
    assert small.sum() > 0
    np.testing.assert_allclose(got.small_area, small, rtol=1e-12, atol=1e-20)
    np.testing.assert_allclose(_areas(got, len(s), k) + got.small_area, _areas(every, len(s), k),
                               rtol=1e-12, atol=1e-20)  # fmt: skip


def test_pieces_grow_their_buffers_without_losing_any():
    _numba_pairing()
    plane, fans, s = _deck_top()
    k = len(plane.cells)
    kernel = H._kernel()
    caps = []

    def spy(*args):
        caps.append(args[-1])
        return kernel(*args[:-1], min(args[-1], 4 ** len(caps)))  # room for about 1 step

    cut = 1e-10
    small = H.hole_pieces(fans, plane, s, kernel=spy, small_m2=cut)
    assert len(caps) > 1  # it did run out of room
    whole = H.hole_pieces(fans, plane, s, small_m2=cut)
    np.testing.assert_array_equal(_areas(small, len(s), k), _areas(whole, len(s), k))
    # a step left mid-way when the room ran out adds its small pieces once
    np.testing.assert_array_equal(small.small_area, whole.small_area)
    assert whole.small_area.sum() > 0


def _perforated_plate() -> tuple[trimesh.Trimesh, int]:
    """A 120 x 80 x 4 mm plate 50 mm above the deck, tessellated to 2 mm, with
    eight top faces over the cell and the bottom faces under them removed: holes smaller than
    the sampling grid that let light through where they overlap along the sun."""
    plate = manifold3d.Manifold.cube((0.12, 0.08, 0.004)).translate((-0.06, -0.04, 0.05))
    g = plate.refine(60).to_mesh()
    v = np.asarray(g.vert_properties[:, :3], float)
    f = np.asarray(g.tri_verts, np.int64)
    c = v[f].mean(axis=1)
    inner = (np.abs(c[:, 0]) < 0.03) & (np.abs(c[:, 1]) < 0.012)  # over the cell
    top = np.flatnonzero((c[:, 2] > 0.0539) & inner)
    bottom = np.flatnonzero(c[:, 2] < 0.0501)
    rng = np.random.default_rng(5)
    drop = []
    for i in rng.choice(top, 8, replace=False):
        drop.append(i)
        drop.append(bottom[np.argmin(np.linalg.norm(c[bottom, :2] - c[i, :2], axis=1))])
    keep = np.setdiff1d(np.arange(len(f)), drop)
    return trimesh.Trimesh(v, f[keep], process=False), len(drop)


def test_through_holes_gives_the_exact_light_of_holes_smaller_than_the_grid():
    plate, _ = _perforated_plate()
    lay = cells([((0.0, 0.0, 0.0), X, Y, 0.08, 0.04)])
    scene = ShadowScene([plate], lay)
    assert scene.part_kinds == ["open"]
    s = frames.vector_from_az_el(np.array([30.0, 120.0, 250.0]), np.array([80.0, 84.0, 82.0]))
    exact = compute_shading(scene, s, method="exact").lit_fraction
    assert (exact > 3e-5).all()  # of the 32 cm2 cell: the light through the holes
    assert (exact < 5e-3).all()  # and nothing else (8 holes of 2.4 mm2 at most)
    holes = sampled_lit_fraction(scene, s, through_holes=True)
    rays = sampled_lit_fraction(scene, s, through_holes=False)
    assert holes.hole_pieces > 0
    err = np.abs(holes.lit_fraction - exact)
    assert err.max() < 1e-9  # polygons: the same area to rounding
    assert (err <= holes.error_bound + 1e-11).all()  # rounding of 1e-14 m2
    # rays alone miss most of it: the holes are narrower than the 2 mm grid
    assert (np.abs(rays.lit_fraction - exact) > 0.5 * exact).any()


def test_through_holes_keeps_the_open_deck_within_its_bound_where_rays_alone_are_not():
    scene = ShadowScene(_open_deck(drop=0.1), _ring_layout())
    exact = compute_shading(scene, SUN, method="exact").lit_fraction
    holes = sampled_lit_fraction(scene, SUN, through_holes=True)
    rays = sampled_lit_fraction(scene, SUN, through_holes=False)
    e_holes = np.abs(holes.lit_fraction - exact)
    e_rays = np.abs(rays.lit_fraction - exact)
    assert e_holes.max() < e_rays.max()
    covered_holes = (e_holes <= holes.error_bound + 1e-9).mean()
    assert covered_holes > (e_rays <= rays.error_bound + 1e-9).mean()


def test_compute_shading_passes_through_holes_and_says_so():
    plate, _ = _perforated_plate()
    scene = ShadowScene([plate], cells([((0.0, 0.0, 0.0), X, Y, 0.08, 0.04)]))
    s = frames.vector_from_az_el(np.array([30.0]), np.array([80.0]))
    on = compute_shading(scene, s, method="sampled")  # the default
    off = compute_shading(scene, s, method="sampled", through_holes=False)
    assert on.info["through_holes"] and on.info["hole_pieces"] > 0
    assert not off.info["through_holes"] and off.info["hole_pieces"] == 0
    direct = sampled_lit_fraction(scene, s, through_holes=True)
    np.testing.assert_array_equal(on.lit_fraction, direct.lit_fraction)
    assert on.lit_fraction[0, 0] > off.lit_fraction[0, 0]


def _holed_cube(near_z: tuple[float, float]) -> trimesh.Trimesh:
    """A 40 mm cube standing half below the deck beside the cell (x 45-85 mm), the
    triangles of its near face (x = 45 mm) with centroids at heights in ``near_z``
    [m] and of its far face between 4 and 12 mm dropped, |y| < 6 mm: holes a low
    sun from +x lines up."""
    box = manifold3d.Manifold.cube((0.04, 0.04, 0.04)).translate((0.045, -0.02, -0.02))
    g = box.refine(20).to_mesh()
    v = np.asarray(g.vert_properties[:, :3], float)
    f = np.asarray(g.tri_verts, np.int64)
    c = v[f].mean(axis=1)
    near = (np.abs(c[:, 0] - 0.045) < 1e-6) & (c[:, 2] > near_z[0]) & (c[:, 2] < near_z[1])
    far = (np.abs(c[:, 0] - 0.085) < 1e-6) & (c[:, 2] > 0.004) & (c[:, 2] < 0.012)
    drop = np.flatnonzero((near | far) & (np.abs(c[:, 1]) < 0.006))
    assert len(drop) >= 4
    return trimesh.Trimesh(v, np.delete(f, drop, axis=0), process=False)


def test_fans_of_a_part_crossing_the_plane_are_those_in_front_of_it():
    part = _holed_cube((0.004, 0.012))  # both holes above the deck
    scene = ShadowScene([part], cells([((0.0, 0.0, 0.0), X, Y, 0.08, 0.04)]))
    assert scene.plane_hole_fans(0) is None  # the exact method shades it triangle by triangle
    fans = scene.plane_hole_fans(0, crossing=True)
    assert fans is not None and (fans.d >= -1e-9).all()
    s = frames.vector_from_az_el(np.array([90.0, 92.0]), np.array([10.0, 14.0]))  # from +x
    exact = compute_shading(scene, s, method="exact").lit_fraction
    holes = sampled_lit_fraction(scene, s, through_holes=True)
    assert holes.hole_pieces > 0
    err = np.abs(holes.lit_fraction - exact)
    assert (err <= holes.error_bound + 1e-9).all() and err.max() < 1e-4


def test_light_through_holes_of_two_parts_in_line_is_counted_once():
    # a second perforated plate 30 mm above the first along the sun: its holes line up
    plate, _ = _perforated_plate()
    s = frames.vector_from_az_el(np.array([30.0, 30.5, 29.0]), np.array([80.0, 80.2, 79.5]))
    upper = trimesh.Trimesh(plate.vertices + 0.03 / s[0, 2] * s[0], plate.faces, process=False)
    scene = ShadowScene([plate, upper], cells([((0.0, 0.0, 0.0), X, Y, 0.08, 0.04)]))
    exact = compute_shading(scene, s, method="exact").lit_fraction
    assert exact[0, 0] > 3e-4  # the holes in line: the lower plate's light passes the upper
    holes = sampled_lit_fraction(scene, s)
    err = np.abs(holes.lit_fraction - exact)
    assert err[0, 0] < 1e-9  # once, not once per plate (2x before the crediting rule)
    # where the upper plate's holes cover part of the lower's: within the bound on the
    # second step; on the third, lower polygons whose rays all meet the upper plate's
    # faces miss the light of the upper holes that cross them (a known limit: 2.8x
    # the bound there)
    assert err[1, 0] <= holes.error_bound[1, 0]
    assert err.max() < 2.5e-5  # of the 32 cm2 cell: 0.08 mm2


def test_a_hole_straddling_the_plane_gives_its_light():
    part = _holed_cube((-0.006, 0.008))  # the near face's hole from 6 mm below the deck
    scene = ShadowScene([part], cells([((0.0, 0.0, 0.0), X, Y, 0.08, 0.04)]))
    s = frames.vector_from_az_el(np.array([90.0, 92.0, 88.0]), np.array([10.0, 14.0, 12.0]))
    exact = compute_shading(scene, s, method="exact").lit_fraction
    holes = sampled_lit_fraction(scene, s)
    err = np.abs(holes.lit_fraction - exact)
    assert (err <= holes.error_bound + 1e-9).all()  # 1.9x the bound with the fans dropped


@pytest.mark.parametrize(
    ("wide", "per_fan", "grid"), [(2, 1, 64), (0, 32, 1 << 18), (256, 0, 1 << 18), (4, 2, 1 << 18)]
)
def test_wide_and_overflowing_fans_pair_once(monkeypatch, wide, per_fan, grid):
    # the pairing's other paths: wide fans tested directly, too many grid entries,
    # a coarse grid (the plain-Python kernel reads these constants as it runs)
    plane, fans, s = _deck_top()
    s = s[:2]
    k = len(plane.cells)
    ref = _areas(H.hole_pieces(fans, plane, s, kernel=None), len(s), k)
    monkeypatch.setattr(H, "_WIDE_CELLS", wide)
    monkeypatch.setattr(H, "_ENTRIES_PER_FAN", per_fan)
    monkeypatch.setattr(H, "_GRID_MAX", grid)
    got = H.hole_pieces(fans, plane, s, kernel=H._build_kernel(lambda f: f))
    np.testing.assert_allclose(_areas(got, len(s), k), ref, rtol=0, atol=1e-15)


def _slab_over_plate():
    """The perforated plate under a closed slab 50 mm above it, and 24 sun vectors
    along which the slab's shadow edge sweeps the plate's holes."""
    plate, _ = _perforated_plate()
    slab = manifold3d.Manifold.cube((0.12, 0.08, 0.004)).translate((-0.06, 0.0, 0.1))
    g = slab.to_mesh()
    slab = trimesh.Trimesh(np.asarray(g.vert_properties[:, :3], float), g.tri_verts)
    scene = ShadowScene([plate, slab], cells([((0.0, 0.0, 0.0), X, Y, 0.08, 0.04)]))
    return scene, frames.vector_from_az_el(np.full(24, 0.0), np.linspace(78.0, 86.0, 24))


def test_polygons_crossed_by_another_shadow_are_refined_to_their_bound():
    # a closed slab 50 mm above the perforated plate: its shadow edge sweeps the holes
    scene, s = _slab_over_plate()
    exact = compute_shading(scene, s, method="exact").lit_fraction
    holes = sampled_lit_fraction(scene, s)
    err = np.abs(holes.lit_fraction - exact)
    assert (err <= holes.error_bound + 1e-11).all()
    assert err.max() < 1e-4


def test_small_polygons_take_their_centroid_ray_and_bound_their_area(monkeypatch):
    import lusee_geom.sampled as SM

    # the slab's shadow edge sweeping the perforated plate's holes: with every polygon
    # counted small, each gets one ray (from its centroid), and a polygon the edge
    # crosses is off by at most its area, which is in the bound
    scene, s = _slab_over_plate()
    exact = compute_shading(scene, s, method="exact").lit_fraction
    full = sampled_lit_fraction(scene, s)
    monkeypatch.setattr(SM, "_SMALL_PIECE_M2", 1.0)
    small = sampled_lit_fraction(scene, s)
    assert small.hole_pieces == full.hole_pieces > 0
    err = np.abs(small.lit_fraction - exact)
    assert (err <= small.error_bound + 1e-11).all()
    # the crossed polygons' light is now an estimate: some pairs move, within the bound
    assert np.abs(small.lit_fraction - full.lit_fraction).max() > 1e-7
    # one ray per polygon instead of its centroid, its corners and their refinement
    assert full.rays_traced - small.rays_traced >= 3 * full.hole_pieces
    # each polygon's area is in the bound, whose sum grows by at least the light
    area = 0.0032  # the cell [m2]
    grown = (small.error_bound - full.error_bound).sum() * area
    assert grown > 0.5 * (exact * area).sum()


def test_the_second_closing_triangle_is_found_past_a_grazing_first():
    from lusee_geom.sampled import _FanOrder

    # two planes 1 mm apart, 0.5 m from the origin (float32 rays: 6e-8 m steps there)
    big = np.array([[-3.0, -3.0], [3.0, -3.0], [0.0, 3.0]])
    v = np.concatenate([np.c_[big, np.full(3, 0.5)], np.c_[big, np.full(3, 0.501)]])
    order = _FanOrder(trimesh.Trimesh(v, [[0, 1, 2], [3, 4, 5]], process=False))
    d = np.array([[1.0, 0.0, 1e-3]]) / np.hypot(1.0, 1e-3)  # 0.06 deg to both planes
    first, second = order.first_two(np.array([[-0.5, 0.0, 0.5 - 5e-4]]), d)
    assert (first[0], second[0]) == (0, 1)
    first, second = order.first_two(np.array([[-0.5, 0.0, 0.5 + 5e-4]]), d)
    assert (first[0], second[0]) == (1, -1)
