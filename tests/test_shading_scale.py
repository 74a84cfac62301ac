"""The CAD-scale shading paths: proxy-culled masks, the sampled lit fraction
against the exact polygons, the automatic choice, chunking, sliver repair."""

from __future__ import annotations

import manifold3d
import numpy as np
import pytest
import trimesh

from lusee_geom import frames
from lusee_geom.proxies import part_proxies
from lusee_geom.shading import ShadowScene, compute_shading
from tests.test_shading import X, Y, box, cells


def _manifold_mesh(m: manifold3d.Manifold) -> trimesh.Trimesh:
    g = m.to_mesh()
    return trimesh.Trimesh(np.asarray(g.vert_properties[:, :3], float), g.tri_verts, process=False)


def _open_deck(seg: int = 48, drop: float = 0.03) -> list[trimesh.Trimesh]:
    """A few-thousand-triangle non-watertight deck: a bored turntable, a slotted
    deployer and a rod, 3 % of the faces dropped."""
    tt = manifold3d.Manifold.cylinder(0.02, 0.15, 0.15, seg) - manifold3d.Manifold.cylinder(
        0.03, 0.03, 0.03, seg
    ).translate((0, 0, -0.005))
    dep = manifold3d.Manifold.cube((0.12, 0.06, 0.084)).translate((0.08, -0.03, 0.02))
    dep = dep - manifold3d.Manifold.cube((0.11, 0.04, 0.04)).translate((0.1, -0.02, 0.05))
    rod = (
        manifold3d.Manifold.cylinder(1.0, 0.006, 0.006, seg)
        .rotate((90.0, 0.0, 0.0))
        .translate((-0.1, 0.2, 0.07))
    )
    rng = np.random.default_rng(3)
    out = []
    for m in (tt, dep.refine(3), rod):
        t = _manifold_mesh(m)
        keep = rng.random(len(t.faces)) >= drop
        out.append(trimesh.Trimesh(t.vertices, t.faces[keep], process=False))
    return out


def _ring_layout():
    xs, ys = (-0.3, -0.2, 0.2, 0.3), (-0.3, 0.0, 0.3)
    rows = [((x, y, 0.0), X, Y, 0.08, 0.04) for x in xs for y in ys]
    rows += [((x, 0.25, 0.0), X, Y, 0.08, 0.04) for x in (-0.05, 0.05)]
    return cells(rows)


SUN = frames.vector_from_az_el(
    np.array([10.0, 95.0, 170.0, 200.0, 260.0, 300.0, 45.0, 135.0]),
    np.array([8.0, 15.0, 25.0, 40.0, 12.0, 60.0, 5.0, 30.0]),
)


# --- proxies ----------------------------------------------------------------------------


def test_proxies_contain_every_vertex():
    for mesh in _open_deck():
        for px in part_proxies(mesh, 0):
            assert len(px.vertices) == 8 or px.exact
        # every vertex lies in some proxy (convex hull test via barycentric LP-free check:
        # boxes are parallelepipeds, so test in each box's own axes)
        v = np.asarray(mesh.vertices)
        inside = np.zeros(len(v), dtype=bool)
        for px in part_proxies(mesh, 0):
            c = px.vertices
            o, a = c[0], np.stack([c[1] - c[0], c[2] - c[0], c[4] - c[0]])
            coef = np.linalg.solve(a.T, (v - o).T).T
            inside |= np.all((coef >= -1e-9) & (coef <= 1 + 1e-9), axis=1)
        assert inside.all()


def test_proxy_culled_masks_identical_to_brute_force_on_an_open_mesh():
    scene = ShadowScene(_open_deck(), _ring_layout())
    culled = compute_shading(scene, SUN, method="rays", resolution_mm=2.0)
    brute = compute_shading(scene, SUN, method="rays", resolution_mm=2.0, cull=False)
    assert np.array_equal(culled.masks.packed, brute.masks.packed)
    assert culled.rays_traced < 0.5 * brute.rays_traced
    assert brute.masks.lit_fraction().min() < 0.9  # the case casts shadow


def test_proxy_and_exact_culling_agree_on_the_builtin_assembly():
    from lusee_geom.assembly import load_assembly
    from lusee_geom.layout_generators import default_layout

    scene = ShadowScene.from_assembly(load_assembly("builtin:lusee_night"), default_layout())
    s = SUN[:4]
    a = compute_shading(scene, s, method="rays", resolution_mm=4.0)
    b = compute_shading(scene, s, method="rays", resolution_mm=4.0, cull="exact")
    assert np.array_equal(a.masks.packed, b.masks.packed)
    assert a.rays_traced == b.rays_traced  # convex parts: the proxies are the parts


# --- sampled lit fractions against exact --------------------------------------------------


@pytest.mark.parametrize("el_deg", [5.0, 20.0, 45.0])
@pytest.mark.parametrize("az_deg", [180.0, 200.0])
def test_sampled_matches_analytic_wall(el_deg, az_deg):
    H, T, a, L, W = 0.104, 0.002, 0.05, 0.30, 0.2
    wall = box([-2.0, 0.0, 0.0], [2.0, T, H])
    lay = cells([((0.0, a + L / 2, 0.0), X, Y, W, L)])
    s = frames.vector_from_az_el(az_deg, el_deg)[None]
    res = compute_shading(ShadowScene([wall], lay), s, method="sampled")
    reach = T + H * np.cos(np.radians(az_deg - 180.0)) / np.tan(np.radians(el_deg))
    expected = 1.0 - np.clip(reach - a, 0.0, L) / L
    err = abs(res.lit_fraction[0, 0] - expected)
    # straight edge: well inside the stated bound (2 * 1e-6 m * diagonal per square)
    assert err <= res.lit_error_bound[0, 0] + 1e-12
    assert err < 1e-5


def test_sampled_within_bound_of_exact_on_an_open_mesh():
    scene = ShadowScene(_open_deck(), _ring_layout())
    exact = compute_shading(scene, SUN, method="exact").lit_fraction
    res = compute_shading(scene, SUN, method="sampled")
    err = np.abs(res.lit_fraction - exact)
    assert (exact < 0.999).sum() > 5  # shadows to resolve
    # the light through the dropped faces as polygons (through_holes, the default)
    assert res.info["through_holes"] and res.info["hole_pieces"] > 0
    assert (err <= res.lit_error_bound + 1e-9).all()
    assert err.max() < 2e-5  # of a 32 cm2 cell: 0.06 mm2
    # Known limit of rays alone (lusee_geom.sampled): light through holes narrower
    # than the 2 mm grid falls outside the bound; it is rare and small.
    rays = compute_shading(scene, SUN, method="sampled", through_holes=False)
    err = np.abs(rays.lit_fraction - exact)
    within = err <= rays.lit_error_bound + 1e-9
    assert within.mean() >= 0.98
    assert err.max() < 1e-3  # of a 32 cm2 cell: 3.2 mm2


def test_sampled_within_bound_of_exact_on_the_builtin_assembly(lusee):
    scene, s = lusee
    exact = compute_shading(scene, s, method="exact").lit_fraction
    res = compute_shading(scene, s, method="sampled")
    err = np.abs(res.lit_fraction - exact)
    assert np.all(err <= res.lit_error_bound + 1e-9)
    assert err.max() < 2e-4


@pytest.fixture(scope="module")
def lusee():
    from lusee_geom.assembly import load_assembly
    from lusee_geom.layout_generators import default_layout

    scene = ShadowScene.from_assembly(load_assembly("builtin:lusee_night"), default_layout())
    # directions where no sub-grid lit sliver forms (see lusee_geom.sampled: gaps
    # narrower than the 2 mm grid are outside the bound)
    s = frames.vector_from_az_el(
        np.array([30.0, 120.0, 175.0, 250.0, 330.0]), np.array([20.0, 35.0, 12.0, 50.0, 25.0])
    )
    return scene, s


def test_sampled_results_do_not_depend_on_the_chunk_size():
    scene = ShadowScene(_open_deck(), _ring_layout())
    a = compute_shading(scene, SUN, method="sampled", chunk_steps=1)
    b = compute_shading(scene, SUN, method="sampled", chunk_steps=3)
    c = compute_shading(scene, SUN, method="sampled", chunk_steps=64)
    np.testing.assert_array_equal(a.lit_fraction, b.lit_fraction)
    np.testing.assert_array_equal(a.lit_fraction, c.lit_fraction)
    np.testing.assert_array_equal(a.lit_error_bound, c.lit_error_bound)


def test_sampled_bad_parameters_raise():
    from lusee_geom.errors import InputError

    scene = ShadowScene(_open_deck()[:1], _ring_layout())
    for kw in ({"grid_mm": 0.0}, {"edge_tol_mm": -1.0}, {"chunk_steps": 0}, {"max_depth": -1}):
        with pytest.raises(InputError):
            compute_shading(scene, SUN[:1], method="sampled", **kw)


# --- the automatic choice ---------------------------------------------------------------


def test_auto_picks_exact_for_the_builtin_assembly(lusee):
    scene, s = lusee
    res = compute_shading(scene, s)
    assert res.method == "exact" and res.info == res.info | {"requested": "auto", "path": "exact"}
    assert "reason" in res.info
    np.testing.assert_array_equal(
        res.lit_fraction, compute_shading(scene, s, method="exact").lit_fraction
    )


def test_auto_picks_sampled_for_a_big_open_mesh():
    sphere = trimesh.creation.icosphere(subdivisions=6, radius=0.05)  # 81920 triangles
    sphere = trimesh.Trimesh(
        sphere.vertices + np.array([0.0, 0.0, 0.1]),
        sphere.faces[np.arange(len(sphere.faces)) % 40 != 0],
    )
    assert not sphere.is_watertight and len(sphere.faces) > 50000
    lay = cells([((0.0, 0.1, 0.0), X, Y, 0.1, 0.1)])
    res = compute_shading(ShadowScene([sphere], lay), frames.vector_from_az_el(180.0, 45.0)[None])
    assert res.method == "sampled" and res.info["path"] == "sampled"
    assert res.lit_error_bound is not None and res.lit_fraction[0, 0] < 1.0


# --- zero-area slivers -------------------------------------------------------------------


def test_solid_missing_only_sliver_faces_is_projected_as_a_solid():
    solid = box([-0.05, -0.05, 0.02], [0.05, 0.05, 0.1])
    u = manifold3d.Manifold.cube((0.1, 0.1, 0.08)).translate(
        (-0.05, -0.05, 0.02)
    ) - manifold3d.Manifold.cube((0.04, 0.2, 0.2)).translate((-0.02, -0.1, 0.05))
    solid = _manifold_mesh(u)
    v = np.asarray(solid.vertices)
    # add a degenerate (collinear) vertex on an edge and split the two faces: then drop
    # the zero-area face, as an intake does
    f = np.asarray(solid.faces)
    a, b = f[0, 0], f[0, 1]
    mid = len(v)
    v2 = np.vstack([v, 0.5 * (v[a] + v[b])])
    f2 = np.vstack([f[1:], [[a, mid, f[0, 2]], [mid, b, f[0, 2]]]])
    # the neighbour across edge (a, b) is split too, leaving a zero-area sliver hole
    other = next(i for i, t in enumerate(f2[:-2]) if {a, b} <= set(t.tolist()))
    t = f2[other].tolist()
    c = next(x for x in t if x not in (a, b))
    rot = t[t.index(b) :] + t[: t.index(b)]  # (b, a, c)
    assert rot[1] == a
    f2 = np.vstack([np.delete(f2, other, axis=0), [[b, mid, c], [mid, a, c]]])
    closed = trimesh.Trimesh(v2, f2, process=False)
    assert closed.is_watertight
    opened = trimesh.Trimesh(v2, f2[:-1], process=False)  # drop one face: a real hole
    lay = cells([((0.0, 0.2, 0.0), X, Y, 0.2, 0.2)])
    s = frames.vector_from_az_el([180.0, 200.0], [20.0, 35.0])
    ref = compute_shading(ShadowScene([solid], lay), s, method="exact").lit_fraction
    assert ShadowScene([closed], lay).part_kinds == ["solid"]
    assert ShadowScene([opened], lay).part_kinds == ["open"]
    np.testing.assert_allclose(
        compute_shading(ShadowScene([closed], lay), s, method="exact").lit_fraction, ref, atol=1e-7
    )


# --- the silhouette engine (lusee_geom.exact, lusee_geom.silhouette) --------------------


def _soup(mesh: trimesh.Trimesh) -> trimesh.Trimesh:
    """Every triangle with its own vertices: the reference engine's per-triangle
    path (exact in double precision) for any mesh."""
    v = np.asarray(mesh.vertices)[np.asarray(mesh.faces)].reshape(-1, 3)
    return trimesh.Trimesh(v, np.arange(len(v)).reshape(-1, 3), process=False)


def _cylinder(drop: float = 0.0) -> trimesh.Trimesh:
    cyl = trimesh.creation.cylinder(radius=0.05, height=0.2, sections=64)
    cyl.apply_translation([0.0, 0.05, 0.15])
    keep = np.random.default_rng(0).random(len(cyl.faces)) >= drop
    return trimesh.Trimesh(cyl.vertices, cyl.faces[keep], process=False)


def _exact(scene, s, engine):
    return compute_shading(scene, s, method="exact", exact_engine=engine).lit_fraction


@pytest.mark.parametrize("drop", [0.0, 0.04])
def test_silhouette_of_a_convex_cylinder_matches_the_reference(drop):
    lay = _ring_layout()
    scene = ShadowScene([_cylinder(drop)], lay)
    # closed: its hull; faces dropped: shaded as it is (light through the holes)
    assert scene.part_kinds == (["convex"] if drop == 0 else ["open"])
    ref = _exact(ShadowScene([_soup(_cylinder(drop))], lay), SUN, "reference")
    assert (ref < 0.999).sum() >= 5
    np.testing.assert_allclose(_exact(scene, SUN, "silhouette"), ref, atol=1e-9)


def test_a_tube_without_caps_is_not_taken_as_its_hull():
    cyl = trimesh.creation.cylinder(radius=0.05, height=0.2, sections=32)
    side = np.abs(cyl.face_normals[:, 2]) < 0.5
    tube = trimesh.Trimesh(cyl.vertices, cyl.faces[side], process=False)
    assert ShadowScene([tube], _ring_layout()).part_kinds != ["convex"]


def test_silhouette_loops_of_closed_non_convex_parts_match_the_triangle_path():
    lay = _ring_layout()
    parts = _open_deck(drop=0.0)
    scene = ShadowScene(parts, lay)
    assert scene.part_kinds[:2] == ["solid", "solid"]
    ref = _exact(ShadowScene([_soup(m) for m in parts], lay), SUN, "reference")
    np.testing.assert_allclose(_exact(scene, SUN, "silhouette"), ref, atol=1e-9)


def test_multi_body_part_is_split_into_its_bodies():
    lay = _ring_layout()
    a = box([-0.35, -0.05, 0.02], [-0.25, 0.05, 0.08])
    b = _manifold_mesh(
        manifold3d.Manifold.cube((0.1, 0.1, 0.06)).translate((0.2, -0.05, 0.02))
        - manifold3d.Manifold.cube((0.04, 0.2, 0.2)).translate((0.23, -0.1, 0.05))
    )
    both = trimesh.util.concatenate([a, b])
    scene = ShadowScene([both], lay)
    kinds = [kind for kind, _ in scene.part_components(0)]
    assert sorted(kinds) == ["convex", "solid"]
    # the reference's manifold3d projection rounds to 1e-8 m: use its triangle path
    ref = _exact(ShadowScene([a, _soup(b)], lay), SUN, "reference")
    np.testing.assert_allclose(_exact(scene, SUN, "silhouette"), ref, atol=1e-9)


def test_open_route_is_the_shadow_of_the_mesh_as_it_is():
    lay = _ring_layout()
    parts = _open_deck()
    scene = ShadowScene(parts, lay)
    assert scene.part_kinds[:2] == ["open", "open"]
    # the reference: every triangle its own piece (exact in double precision);
    # light through the dropped faces passes in both
    ref = _exact(ShadowScene([_soup(m) for m in parts], lay), SUN, "reference")
    solid = _exact(ShadowScene(_open_deck(drop=0.0), lay), SUN, "silhouette")
    assert np.abs(ref - solid).max() > 1e-4  # the holes matter here
    np.testing.assert_allclose(_exact(scene, SUN, "silhouette"), ref, atol=1e-9)


def test_open_route_takes_any_winding_and_non_manifold_edges():
    lay = _ring_layout()
    parts = _open_deck()
    rng = np.random.default_rng(5)
    messy = []
    for m in parts[:2]:
        f = np.asarray(m.faces).copy()
        flip = rng.random(len(f)) < 0.3  # inconsistent winding
        f[flip] = f[flip][:, [0, 2, 1]]
        # a fin on an existing edge: three faces on one edge
        a, b = f[0, 0], f[0, 1]
        v = np.vstack([m.vertices, 0.5 * (m.vertices[a] + m.vertices[b]) + [0.0, 0.0, 0.03]])
        f = np.vstack([f, [[a, b, len(v) - 1]]])
        messy.append(trimesh.Trimesh(v, f, process=False))
    messy.append(parts[2])
    scene = ShadowScene(messy, lay)
    assert scene.part_kinds[:2] == ["open", "open"]
    ref = _exact(ShadowScene([_soup(m) for m in messy], lay), SUN, "reference")
    np.testing.assert_allclose(_exact(scene, SUN, "silhouette"), ref, atol=1e-9)


def test_open_surface_keeps_only_fold_and_boundary_edges():
    from lusee_geom.silhouette import open_surface

    # a flat 10 x 10 grid sheet: 200 triangles, 320 edges, 40 of them on its boundary
    x, y = np.meshgrid(np.linspace(0, 1, 11), np.linspace(0, 1, 11))
    v = np.stack([x.ravel(), y.ravel(), np.full(121, 0.1)], axis=1)
    i = (np.arange(10)[None, :] + 11 * np.arange(10)[:, None]).ravel()
    f = np.concatenate([np.stack([i, i + 1, i + 11], 1), np.stack([i + 1, i + 12, i + 11], 1)])
    o, n = np.zeros(3), np.array([0.0, 0.0, 1.0])
    surf = open_surface(v, f, o, n, np.array([1.0, 0, 0]), np.array([0, 1.0, 0]))
    assert len(surf.a) == 40 and len(surf.normals) == 1


def test_culled_triangle_route_equals_the_full_per_triangle_path():
    lay = _ring_layout()
    # a wavy open sheet: not convex, holes too big to fill
    x, y = np.meshgrid(np.linspace(-0.35, 0.35, 30), np.linspace(-0.1, 0.1, 10))
    z = 0.06 + 0.02 * np.sin(9 * x) * np.cos(7 * y)
    v = np.stack([x.ravel(), y.ravel(), z.ravel()], axis=1)
    i = np.arange(29)[None, :] + 30 * np.arange(9)[:, None]
    i = i.ravel()
    f = np.concatenate([np.stack([i, i + 1, i + 30], 1), np.stack([i + 1, i + 31, i + 30], 1)])
    sheet = trimesh.Trimesh(v, f, process=False)
    scene = ShadowScene([sheet], lay)
    assert scene.part_kinds == ["open"]
    ref = _exact(scene, SUN, "reference")
    assert (ref < 0.999).sum() >= 3
    np.testing.assert_allclose(_exact(scene, SUN, "silhouette"), ref, atol=1e-9)


def test_exact_engine_does_not_depend_on_the_chunk_size():
    scene = ShadowScene(_open_deck(), _ring_layout())
    a = compute_shading(scene, SUN, method="exact", chunk_steps=1).lit_fraction
    b = compute_shading(scene, SUN, method="exact", chunk_steps=3).lit_fraction
    np.testing.assert_allclose(a, b, atol=1e-12)


def test_auto_choice_follows_the_estimated_cost():
    from lusee_geom.shading import auto_method

    lay = _ring_layout()
    few = ShadowScene(_open_deck(drop=0.0), lay)
    assert auto_method(few, n_steps=1457)[0] == "exact"
    # a big open mesh (120 k triangles): exact is dear, more than 3 x sampled
    n_x, n_y = 350, 175
    x, y = np.meshgrid(np.linspace(-0.35, 0.35, n_x), np.linspace(-0.1, 0.1, n_y))
    z = 0.06 + 0.02 * np.sin(9 * x) * np.cos(7 * y)
    v = np.stack([x.ravel(), y.ravel(), z.ravel()], axis=1)
    i = (np.arange(n_x - 1)[None, :] + n_x * np.arange(n_y - 1)[:, None]).ravel()
    f = np.concatenate(
        [np.stack([i, i + 1, i + n_x], 1), np.stack([i + 1, i + n_x + 1, i + n_x], 1)]
    )
    sheet = ShadowScene([trimesh.Trimesh(v, f, process=False)], lay)
    method, reason = auto_method(sheet, n_steps=1457)
    assert method == "sampled" and "estimated" in reason


def test_grazing_sun_far_shadows_match_the_reference_engine():
    # the sun 1 deg up and 1e-5 deg from North: the side panels' plane is nearly
    # edge-on, the projected loops reach ~1e6 m; clipped to a box round the cells,
    # the fill gives the reference engine's answer (issue 16's suite found this)
    from lusee_geom.assembly import load_assembly
    from lusee_geom.layout_generators import default_layout

    asm, lay = load_assembly("builtin:lusee_night"), default_layout()
    scene = ShadowScene(asm.posed(), lay)
    s = frames.vector_from_az_el(np.array([1e-5, 90.0, 0.5]), np.array([1.0, 1.0, 0.2]))
    fast = compute_shading(scene, s, method="exact", exact_engine="silhouette").lit_fraction
    ref = compute_shading(scene, s, method="exact", exact_engine="reference").lit_fraction
    np.testing.assert_allclose(fast, ref, atol=1e-9)


# --- proxy shadows of many parts at once, the kept BVH (issue 11, round 3) ----------------


def _many_parts_scene():
    """Boxes and convex hulls of different point counts over a ring of cells."""
    rng = np.random.default_rng(7)
    parts = []
    for i in range(12):
        lo = np.array([rng.uniform(-0.35, 0.3), rng.uniform(-0.35, 0.3), rng.uniform(0.005, 0.05)])
        if i % 3 == 0:
            parts.append(box(lo, lo + rng.uniform(0.01, 0.06, 3)))
        else:  # a random convex polytope: its own (exact) proxy, not 8 points
            pts = lo + rng.uniform(0.0, 0.05, (4 + i, 3))
            parts.append(trimesh.convex.convex_hull(pts))
    parts += _open_deck(seg=16)
    return ShadowScene(parts, _ring_layout())


def test_projected_pieces_of_many_parts_match_one_by_one():
    import shapely

    from lusee_geom.shadow_geometry import _project_pieces

    scene = _many_parts_scene()
    s = SUN
    for p, plane in enumerate(scene.planes):
        pieces = scene.proxy_pieces[p]
        assert len({len(pc.d) for pc in pieces}) > 2  # several point counts, grouped
        steps = np.flatnonzero(s @ plane.normal > 1e-9)
        geoms, g_step, g_bbox = _project_pieces(pieces, plane, s, steps)
        got = np.concatenate(geoms) if geoms else np.zeros(0, dtype=object)
        # one piece at a time, the sun step by step, in piece order
        want, want_step = [], []
        lo_c, hi_c = plane.bbox[:, :2].min(axis=0), plane.bbox[:, 2:].max(axis=0)
        for pc in pieces:
            for t in steps:
                c = s[t] @ plane.normal
                k = np.array([s[t] @ plane.e1, s[t] @ plane.e2]) / c
                q = pc.x2d - pc.d[:, None] * k[None, :]
                if np.all(q.min(axis=0) < hi_c) and np.all(q.max(axis=0) > lo_c):
                    want.append(shapely.MultiPoint(q).convex_hull)
                    want_step.append(t)
        assert len(got) == len(want) > 0
        np.testing.assert_array_equal(np.concatenate(g_step), want_step)
        assert all(a.equals_exact(b, 1e-12) for a, b in zip(got, want, strict=True))
        bounds = np.array([g.bounds for g in want])
        np.testing.assert_allclose(np.concatenate(g_bbox), bounds, atol=1e-12)


def test_packed_rings_are_the_rings_one_by_one():
    import shapely

    from lusee_geom.shadow_geometry import _packed_rings, _rings

    geoms = np.array(
        [
            shapely.Polygon([(0, 0), (1, 0), (1, 1)]),
            shapely.LineString([(0, 0), (2, 1)]),
            shapely.Point(3.0, 4.0),
            shapely.Polygon(),
            shapely.MultiPolygon([shapely.box(0, 0, 1, 1), shapely.box(2, 2, 3, 3, ccw=False)]),
            shapely.box(-1, -1, 0, 0, ccw=False),
        ],
        dtype=object,
    )
    pts, ptr, src = _packed_rings(geoms)
    want = [(i, r) for i, g in enumerate(geoms) for r in _rings(g)]
    assert len(ptr) - 1 == len(want) == 6
    for j, (i, r) in enumerate(sorted(want, key=lambda x: x[0])):
        k = [jj for jj in range(len(src)) if src[jj] == i]
        rings_i = [pts[ptr[jj] : ptr[jj + 1]] for jj in k]
        assert any(np.array_equal(x, r) for x in rings_i), (i, j)


def test_proxy_culled_masks_of_many_parts_identical_to_brute_force():
    scene = _many_parts_scene()
    culled = compute_shading(scene, SUN, method="rays", resolution_mm=2.0)
    brute = compute_shading(scene, SUN, method="rays", resolution_mm=2.0, cull=False)
    assert np.array_equal(culled.masks.packed, brute.masks.packed)
    np.testing.assert_array_equal(culled.lit_fraction, brute.lit_fraction)
    assert culled.rays_traced < brute.rays_traced


def test_the_kept_bvh_follows_the_scene_mesh():
    """The ray backend's BVH is kept between calls per mesh object: a second call
    on the same scene reuses it, a scene with other geometry gets its own."""
    from lusee_geom import raytrace

    lay = _ring_layout()
    near = ShadowScene([box([-0.35, -0.35, 0.01], [-0.15, -0.25, 0.05])], lay)
    far = ShadowScene([box([0.15, 0.25, 0.01], [0.35, 0.35, 0.05])], lay)
    s = SUN[:4]
    a1 = compute_shading(near, s, method="rays", resolution_mm=2.0, cull=False)
    fn = raytrace._built(near.ray_mesh, "embreex")
    a2 = compute_shading(near, s, method="rays", resolution_mm=2.0, cull=False)
    assert raytrace._built(near.ray_mesh, "embreex") is fn
    b = compute_shading(far, s, method="rays", resolution_mm=2.0, cull=False)
    assert np.array_equal(a1.masks.packed, a2.masks.packed)
    for scene, res in ((near, a1), (far, b)):  # each against its own exact shadow
        exact = compute_shading(scene, s, method="exact").lit_fraction
        assert np.abs(res.lit_fraction - exact).max() < 0.05  # 2 mm samples on 8 x 4 cm
    assert not np.array_equal(a1.lit_fraction, b.lit_fraction)


def test_auto_keeps_exact_for_one_step_of_the_builtin_assembly(lusee):
    scene, s = lusee
    res = compute_shading(scene, s[:1])
    assert res.info["path"] == "exact"


def test_auto_estimates_many_parts_as_the_same_bodies_in_one_part():
    from lusee_geom.shading import auto_method

    rng = np.random.default_rng(2)
    lo = np.column_stack([rng.uniform(-0.3, 0.3, (40, 2)), np.full(40, 0.01)])
    parts = [box(a, a + 0.01) for a in lo]
    lay = _ring_layout()
    many = auto_method(ShadowScene(parts, lay), n_steps=1457)
    one = auto_method(ShadowScene([trimesh.util.concatenate(parts)], lay), n_steps=1457)
    assert "40 bodies in 40 parts" in many[1] and "40 bodies in 1 parts" in one[1]
    assert many[0] == one[0]
    import re

    est = [[float(x) for x in re.findall(r"(\S+) s\b", r)[:2]] for r in (many[1], one[1])]
    assert len(est[0]) == 2 and est[0] == pytest.approx(est[1], rel=1e-6)


def test_convexity_pretest_never_rejects_a_convex_part_and_catches_pockets():
    from lusee_geom.silhouette import _clearly_not_convex, convex_hull_mesh

    sphere = trimesh.creation.icosphere(subdivisions=4, radius=0.1)
    cyl = trimesh.creation.cylinder(radius=0.006, height=3.0, sections=512)
    flipped = trimesh.Trimesh(cyl.vertices, cyl.faces[:, ::-1], process=False)
    keep = np.arange(len(sphere.faces)) % 25 != 0  # open, as an exporter leaves it
    opened = trimesh.Trimesh(sphere.vertices, sphere.faces[keep], process=False)
    for m in (sphere, cyl, flipped, opened, box([0, 0, 0], [1.0, 0.5, 0.01])):
        v, f = np.asarray(m.vertices), np.asarray(m.faces)
        assert not _clearly_not_convex(v, v[f])
        # a convex part with faces missing is not its hull (light passes its holes)
        assert (convex_hull_mesh(m) is None) == (m is opened)
    pocket = _manifold_mesh(
        manifold3d.Manifold.cube((0.2, 0.2, 0.1))
        - manifold3d.Manifold.cube((0.1, 0.1, 0.08)).translate((0.05, 0.05, -0.01))
    )
    bored = _open_deck(seg=64, drop=0.0)[0]  # the turntable with its bore
    for m in (pocket, bored):
        v, f = np.asarray(m.vertices), np.asarray(m.faces)
        assert _clearly_not_convex(v, v[f])
        assert convex_hull_mesh(m) is None


def test_hole_area_bound_is_below_the_hulls_missing_area_and_spares_slivers():
    """The bound that skips the hull for open parts: never more than what the hull
    really misses (so no convex part is refused for it), zero for zero-area holes."""
    from lusee_geom.silhouette import _hole_area_lower_bound, convex_hull_mesh

    sphere = trimesh.creation.icosphere(subdivisions=3, radius=0.1)
    v, f = np.asarray(sphere.vertices), np.asarray(sphere.faces)
    rng = np.random.default_rng(3)
    for frac in (0.01, 0.05, 0.2):
        keep = rng.uniform(size=len(f)) > frac
        missing = float(sphere.area_faces[~keep].sum())
        bound = _hole_area_lower_bound(v, f[keep])
        assert 0.0 < bound <= missing * (1 + 1e-12)
        # the flat patch over a hole is close to the missing curved triangles
        assert bound > 0.9 * missing
        assert convex_hull_mesh(trimesh.Trimesh(v, f[keep], process=False)) is None
    # a zero-area sliver dropped (CAD noise): no area missing, the part stays convex
    w = np.vstack([v, 0.5 * (v[f[0, 0]] + v[f[0, 1]])])
    mid = len(w) - 1
    a, b, c = f[0]
    # face 0 split at an edge midpoint: a T-junction, closed by a zero-area face ...
    open_sliver = np.vstack([f[1:], [[a, mid, c], [mid, b, c]]])
    sliver = np.vstack([open_sliver, [[a, b, mid]]])
    # ... which CAD intake drops: the boundary a - mid - b - a is a straight chain
    assert _hole_area_lower_bound(w, open_sliver) < 1e-12 * float(sphere.area)
    assert convex_hull_mesh(trimesh.Trimesh(w, sliver, process=False)) is not None
    assert convex_hull_mesh(trimesh.Trimesh(w, open_sliver, process=False)) is not None


def test_merged_runs_are_the_union_of_the_runs_once_each():
    from lusee_geom.shadow_geometry import merge_runs

    rng = np.random.default_rng(5)
    first = rng.integers(0, 500, 300)
    count = rng.integers(1, 30, 300)
    got = merge_runs(first, count)
    want = np.unique(
        np.concatenate([np.arange(a, a + n) for a, n in zip(first, count, strict=True)])
    )
    np.testing.assert_array_equal(got, want)
    np.testing.assert_array_equal(merge_runs(np.array([4, 0]), np.array([2, 4])), np.arange(6))
    assert merge_runs(np.zeros(0, np.int64), np.zeros(0, np.int64)).size == 0


def test_triangles_overlap_matches_shapely():
    import shapely

    from lusee_geom.exact import _triangles_overlap

    rng = np.random.default_rng(11)
    a = rng.uniform(0, 1, (4000, 3, 2))
    b = rng.uniform(0, 1, (4000, 3, 2)) * rng.uniform(0.05, 1, (4000, 1, 1)) + 0.3
    b[:10] = a[:10]  # identical triangles meet
    b[10:20] = a[10:20] + np.array([2.0, 0.0])  # far apart: they do not
    got = _triangles_overlap(a, b)
    want = shapely.intersects(shapely.polygons(a), shapely.polygons(b))
    assert got[:10].all() and not got[10:20].any()
    assert 100 < want.sum() < 3900
    np.testing.assert_array_equal(got, want)


def test_open_cad_deck_matches_the_triangles_where_stretched_fans_meet_small_ones():
    """The bench's 10 k-triangle open deck (bench/cad_meshes.py: manifold3d
    booleans, 3 % of the faces dropped) on steps where a fan stretched across
    many grid cells meets only small fans of the other facing (each such pair
    must be kept: leaving them out lit 0.045 of a cell that is dark)."""
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))
    import cad_meshes

    from lusee_geom.layout_generators import default_layout

    parts = cad_meshes.drop_faces(cad_meshes.assembly(10000))
    lay = default_layout()
    # default scenario's sun (2026, 15 min) at steps 88 ... 1216, body frame
    sun = frames.vector_from_az_el(
        np.array([87.358, 86.941, 86.521, 86.099, 19.428, 283.037, 282.005, 281.006]),
        np.array([8.864, 9.79, 10.715, 11.64, 66.067, 29.215, 27.4, 25.579]),
    )
    scene = ShadowScene(parts, lay)
    assert set(scene.part_kinds) == {"open"}
    got = _exact(scene, sun, "silhouette")
    # the reference: each triangle its own piece, only those that reach the cells
    ref = _exact(ShadowScene([_soup(m) for m in parts], lay), sun, "reference")
    assert ((ref > 1e-3) & (ref < 0.999)).sum() >= 10
    np.testing.assert_allclose(got, ref, atol=1e-9)


def test_open_part_crossing_the_plane_is_cut_there():
    lay = _ring_layout()
    sunk = []
    for m in _open_deck()[:2]:  # the open turntable and deployer, sunk 3 cm into the deck
        sunk.append(trimesh.Trimesh(m.vertices - [0.0, 0.0, 0.03], m.faces, process=False))
    scene = ShadowScene(sunk, lay)
    assert scene.part_kinds == ["open", "open"]
    geo = scene.fast_plane_geometry(0)
    assert not geo.pieces and geo.fans is None  # cut into the open surface, no fans
    ref = _exact(ShadowScene([_soup(m) for m in sunk], lay), SUN, "reference")
    assert ((ref > 1e-3) & (ref < 0.999)).sum() >= 3
    # one (step, cell) differs by 6.8e-8 (2e-10 m2): the winding fill of the cut
    # walls' loops against shapely's union of the same cut triangles (not the cut)
    np.testing.assert_allclose(_exact(scene, SUN, "silhouette"), ref, atol=1e-7)
