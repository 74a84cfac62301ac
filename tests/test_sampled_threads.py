"""The sampled engine's speed-ups keep its answers: the compiled Embree loop against
embreex's own, chunks shaded in threads against one at a time, and the lattice
tables and point positions against the straightforward formulas they replace."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from lusee_geom import frames, raytrace
from lusee_geom import sampled as sm
from lusee_geom.shading import ShadowScene
from tests.test_shading_scale import SUN, _open_deck, _ring_layout


@pytest.fixture(scope="module")
def deck_scene() -> ShadowScene:
    return ShadowScene(_open_deck(), _ring_layout())


@pytest.fixture
def compiled(monkeypatch):
    """The compiled loop for every mesh (the deck is below the size that uses it)
    and no acceleration structure kept from other tests."""
    pytest.importorskip("numba")
    monkeypatch.setattr(raytrace, "COMPILED_MIN_TRIANGLES", 0)
    monkeypatch.setattr(raytrace, "_BUILT", [])


def _grazing_rays(mesh: trimesh.Trimesh, n: int, seed: int = 0):
    """Rays aimed at points on triangle edges and vertices (the hardest cases for
    agreement: hits decided within float32 rounding) and at random points."""
    rng = np.random.default_rng(seed)
    tri = mesh.triangles[rng.integers(0, len(mesh.faces), n)]  # (n, 3, 3)
    w = rng.random((n, 3))
    w[: n // 3, 2] = 0.0  # on an edge
    w[n // 3 : n // 2, 1:] = 0.0  # at a vertex
    w /= w.sum(axis=1, keepdims=True)
    target = np.einsum("nk,nkj->nj", w, tri)
    target[-n // 4 :] += rng.normal(0, 0.05, (n - 3 * n // 4, 3))  # some misses
    d = rng.normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    o = target - 0.5 * d  # 0.5 m before the target, toward it
    return o.astype(np.float32), d.astype(np.float32)


def test_compiled_loop_agrees_with_embreex_run_ray_for_ray(deck_scene):
    pytest.importorskip("numba")
    mesh = deck_scene.ray_mesh
    direct = raytrace._embree_direct(mesh)
    assert direct is not None and direct.releases_gil
    ref = raytrace._embreex_run(mesh)
    o, d = _grazing_rays(mesh, 60_000)
    got, want = direct(o, d), ref(o, d)
    assert 0.2 < want.mean() < 0.95  # both answers occur
    np.testing.assert_array_equal(got, want)
    # one direction for every ray (embreex's broadcast), and an empty call
    np.testing.assert_array_equal(direct(o, d[:1]), ref(o, d[:1]))
    assert direct(o[:0], d[:0]).shape == (0,)


def test_gathered_rays_give_the_answers_of_the_rays_made_in_numpy(deck_scene, compiled):
    # the compiled loop's gather (origins float32(points + offset[row]), directions
    # dirs[drow]) against the same rays built by numpy and traced by embreex's loop
    mesh = deck_scene.ray_mesh
    o32, d32 = _grazing_rays(mesh, 2 * raytrace.CHUNK_RAYS + 5, seed=3)
    rng = np.random.default_rng(4)
    offset = rng.normal(0.0, 1e-3, (7, 3))
    row = rng.integers(0, 7, len(o32))
    points = o32.astype(np.float64) - offset[row] + rng.normal(0.0, 1e-9, (len(o32), 3))
    perm = rng.permutation(len(d32))
    dirs, drow = d32[perm], np.argsort(perm)  # dirs[drow] == d32: each ray keeps its aim
    want = raytrace._embreex_run(mesh)((points + offset[row]).astype(np.float32), d32)
    for threads in (1, 2):
        tracer = raytrace.make_occlusion_tracer(mesh, threads=threads)
        assert tracer.gathers
        got = tracer.at(points, row, offset, dirs, drow)
        assert 0.2 < got.mean() < 0.95
        np.testing.assert_array_equal(got, want)
    assert not raytrace.make_occlusion_tracer(mesh, backend="triangle").gathers


def test_threaded_tracer_calls_give_the_answers_of_one_call(deck_scene, compiled, monkeypatch):
    mesh = deck_scene.ray_mesh
    o, d = _grazing_rays(mesh, 3 * raytrace.CHUNK_RAYS + 17, seed=1)
    two = raytrace.make_occlusion_tracer(mesh, threads=2)
    one = raytrace.make_occlusion_tracer(mesh, threads=1)
    assert two.concurrent and two.threads == 2
    assert not one.concurrent
    np.testing.assert_array_equal(two(o, d), raytrace._embreex_run(mesh)(o, d))
    np.testing.assert_array_equal(one(o, d), two(o, d))
    assert not raytrace.make_occlusion_tracer(mesh, backend="triangle", threads=2).concurrent
    # without the compiled loop (no numba, or a small mesh in a process that has not
    # compiled it) embreex's loop traces, never in parallel
    monkeypatch.setattr(raytrace, "_embree_direct", lambda mesh: None)
    monkeypatch.setattr(raytrace, "_BUILT", [])
    run = raytrace.make_occlusion_tracer(mesh, threads=2)
    assert not run.concurrent
    np.testing.assert_array_equal(run(o, d), two(o, d))


def _day_sun(n: int) -> np.ndarray:
    """n sun vectors sweeping across the sky (every chunk casts shadows)."""
    az = np.linspace(20.0, 340.0, n)
    el = 8.0 + 50.0 * np.sin(np.linspace(0.1, np.pi - 0.1, n))
    return frames.vector_from_az_el(az, el)


def test_chunks_in_threads_match_one_chunk_at_a_time(deck_scene, compiled, monkeypatch):
    s = np.concatenate([_day_sun(10), SUN])
    fn = sm._tracers(deck_scene, [], "auto", 2)[0]
    assert sm._chunk_workers(fn) == 2  # the threaded path runs
    calls: list[int] = []
    threaded = sm.sampled_lit_fraction(
        deck_scene, s, chunk_steps=2, threads=2, progress=calls.append
    )
    assert calls == [2] * 9
    # the sun below every plane: nothing traced, no acceleration structure built
    monkeypatch.setattr(raytrace, "_BUILT", [])
    night = sm.sampled_lit_fraction(deck_scene, -s, chunk_steps=2, threads=2)
    assert night.rays_traced == 0 and not night.lit_fraction.any()
    assert raytrace._BUILT == []
    monkeypatch.setattr(sm, "_chunk_workers", lambda *a: 1)
    serial = sm.sampled_lit_fraction(deck_scene, s, chunk_steps=2, threads=2)
    np.testing.assert_array_equal(threaded.lit_fraction, serial.lit_fraction)
    np.testing.assert_array_equal(threaded.error_bound, serial.error_bound)
    assert threaded.rays_traced == serial.rays_traced > 0
    assert threaded.squares_unresolved == serial.squares_unresolved
    assert serial.lit_fraction.min() < 0.9  # shadows were there to get wrong


def test_lattice_tables_and_positions_match_the_direct_formulas(deck_scene):
    g = sm._Grid(deck_scene, sm.GRID_MM, sm.MAX_DEPTH)
    lay = deck_scene.layout
    # squares: cell by search in the offsets, row and column by division
    fl = np.arange(int(g.offsets[-1]))
    cell = np.searchsorted(g.offsets, fl, side="right") - 1
    local = fl - g.offsets[cell]
    nu0 = g.shapes[cell, 1]
    k, j = local // nu0, local % nu0
    c0 = g.c_offsets[cell] + k * (nu0 + 1) + j
    np.testing.assert_array_equal(g.sq_cell, cell)
    np.testing.assert_array_equal(g.sq_j, j)
    np.testing.assert_array_equal(g.sq_k, k)
    np.testing.assert_array_equal(
        g.sq_corners, np.stack([c0, c0 + 1, c0 + nu0 + 2, c0 + nu0 + 1], axis=1)
    )
    # corners (0, 0) and (n_u, n_v) of each square, in metres, by the cell frame
    scale = g.scale
    far = sm._positions(g, cell, (j + 1) * scale, (k + 1) * scale)
    want = (
        lay.center_m[cell]
        + ((j + 1) / g.shapes[cell, 1] - 0.5)[:, None] * lay.width_m[cell, None] * lay.u[cell]
        + ((k + 1) / g.shapes[cell, 0] - 0.5)[:, None] * lay.height_m[cell, None] * lay.v[cell]
    )
    np.testing.assert_allclose(far, want, rtol=0, atol=1e-12)  # [m]
    # bit for bit the expression of the earlier code, integer and fractional lattice points
    rng = np.random.default_rng(2)
    c = rng.integers(0, lay.n_cells, 5000)
    for J, K in (
        (rng.integers(0, 200, 5000), rng.integers(0, 200, 5000)),
        (rng.random(5000) * 200, rng.random(5000) * 200),
    ):
        ref = g.corner[c] + (J * g.du[c])[:, None] * lay.u[c] + (K * g.dv[c])[:, None] * lay.v[c]
        np.testing.assert_array_equal(sm._positions(g, c, J, K), ref)
        np.testing.assert_array_equal(sm._positions(g, c, J, K, g.frame[c]), ref)


def test_square_codes_match_the_corner_bits():
    # every corner pattern: lit count, crossed edges (corner i differs from i + 1)
    # and the two crossed edges in the order a stable argsort gives them
    bits = np.array([[c >> i & 1 for i in range(4)] for c in range(16)], dtype=bool)
    code = sm._codes(bits)
    np.testing.assert_array_equal(code, np.arange(16))
    np.testing.assert_array_equal(sm._POPCOUNT[code], bits.sum(axis=1))
    change = bits != np.roll(bits, -1, axis=1)
    crossed = sm._CROSSED[code]
    np.testing.assert_array_equal(sm._codes(change), crossed)
    two = sm._POPCOUNT[crossed] == 2
    np.testing.assert_array_equal(two, change.sum(axis=1) == 2)
    want = np.argsort(~change[two], axis=1, kind="stable")[:, :2]
    np.testing.assert_array_equal(sm._TWO_EDGES[crossed[two]], want)


def test_shoelace_matches_the_area_of_the_valid_points():
    # marching-squares polygons: 8 slots, the valid ones in order, at least 3
    rng = np.random.default_rng(4)
    n = 400
    ang = np.sort(rng.random((n, 8)) * 2 * np.pi, axis=1)
    r = 1e-3 * (0.5 + rng.random((n, 8)))  # [m]
    pts = np.stack([r * np.cos(ang), r * np.sin(ang)], axis=-1)  # star-shaped, CCW
    valid = rng.random((n, 8)) < 0.6
    valid[:, [1, 4, 6]] = True
    got = sm._shoelace(pts, valid)
    for i in range(n):
        p = pts[i][valid[i]]
        x, y = p[:, 0], p[:, 1]
        want = 0.5 * abs(float(np.dot(x, np.roll(y, -1)) - np.dot(np.roll(x, -1), y)))
        assert abs(got[i] - want) <= 1e-20  # [m2], areas ~1e-6


def test_layered_tracer_sees_each_layer_by_the_ray_masks(deck_scene, compiled):
    # the assembly (bit 0) and a plate over part of it (bit 1) in one scene: each
    # ray sees what its mask says, as the two meshes traced apart would
    mesh = deck_scene.ray_mesh
    plate = trimesh.creation.box((0.3, 0.3, 0.002))
    plate.apply_translation(mesh.bounds.mean(axis=0) + np.array([0.05, 0.0, 0.3]))
    rng = np.random.default_rng(7)
    n = 2 * raytrace.CHUNK_RAYS + 3
    lo, hi = mesh.bounds
    points = lo + rng.random((n, 3)) * (hi - lo)  # in the assembly's box, looking up
    d = rng.normal(size=(n, 3)) + np.array([0.0, 0.0, 2.0])
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    offset = np.zeros((2, 3))
    row = rng.integers(0, 2, n)
    dirs, drow = d.astype(np.float32), np.arange(n)
    o32 = points.astype(np.float32)
    hits_mesh = raytrace._embreex_run(mesh)(o32, dirs)
    hits_plate = raytrace._embreex_run(plate)(o32, dirs)
    assert 0.05 < (hits_plate & ~hits_mesh).mean() and (hits_mesh & ~hits_plate).mean() > 0.05
    assert raytrace._masks_work()
    for threads in (1, 2):
        tr = raytrace.make_layered_tracer(mesh, (plate,), threads=threads)
        assert tr is not None and tr.gathers and tr.bisects

        def at(m, tr=tr):
            return tr.at(points, row, offset, dirs, drow, np.array(m, dtype=np.uint32))

        np.testing.assert_array_equal(at([1]), hits_mesh)
        np.testing.assert_array_equal(at([2]), hits_plate)
        np.testing.assert_array_equal(at([3]), hits_mesh | hits_plate)
        # by row: even rows see the assembly alone, odd ones the plate too
        np.testing.assert_array_equal(at([1, 3]), hits_mesh | (hits_plate & (row == 1)))
        np.testing.assert_array_equal(tr(o32, dirs), hits_mesh | hits_plate)  # plain call: all
    # built once per (mesh, layers) and kept; other backends have no layers
    assert raytrace.make_layered_tracer(mesh, (plate,))._fn is tr._fn
    assert raytrace.make_layered_tracer(mesh, (plate,), backend="triangle") is None
    assert raytrace.make_layered_tracer(mesh, ()) is None


def test_compiled_crossings_match_the_bisection_in_numpy(deck_scene, compiled):
    # every halving in the compiled loop against sampled._bisect over the tracer's
    # gathered rays: the same fractions, bit for bit, on one thread and on two
    mesh = deck_scene.ray_mesh
    o32, d32 = _grazing_rays(mesh, 2 * raytrace.CHUNK_RAYS + 9, seed=11)
    rng = np.random.default_rng(12)
    offset = rng.normal(0.0, 1e-3, (5, 3))
    row = rng.integers(0, 5, len(o32))
    a = o32.astype(np.float64) - offset[row]
    b = a + 0.8 * d32.astype(np.float64) + rng.normal(0.0, 0.02, a.shape)
    drow = np.arange(len(a))
    one = raytrace.make_occlusion_tracer(mesh, threads=1)
    lit_a = ~one.at(a, row, offset, d32, drow)
    lit_b = ~one.at(b, row, offset, d32, drow)
    cross = np.flatnonzero(lit_a != lit_b)
    assert cross.size > 1000
    a, b, row, drow, lit_a = a[cross], b[cross], row[cross], drow[cross], lit_a[cross]

    def lit_at(m):
        return ~one.at(a + m[:, None] * (b - a), row, offset, d32, drow)

    want = sm._bisect(lit_at, lit_a, 9)
    for threads in (1, 2):
        tr = raytrace.make_occlusion_tracer(mesh, threads=threads)
        got = tr.crossings(a, b, row, offset, d32, drow, lit_a, 9)
        np.testing.assert_array_equal(got, want)
    assert ((want > 0.0) & (want < 1.0)).all()
    assert not raytrace.make_occlusion_tracer(mesh, backend="triangle").bisects


def test_hole_fans_as_layers_give_the_lit_fractions_of_separate_closers(compiled, monkeypatch):
    from tests.test_hole_light import _perforated_plate

    plate, _ = _perforated_plate()
    scene = ShadowScene([plate, *_open_deck(drop=0.1)], _ring_layout())
    s = np.concatenate([_day_sun(6), SUN])
    layered = sm.sampled_lit_fraction(scene, s, threads=1)
    assert any(k[1] == "layered" for k in raytrace._BUILT)
    monkeypatch.setattr(raytrace, "make_layered_tracer", lambda *a, **k: None)
    separate = sm.sampled_lit_fraction(scene, s, threads=1)
    np.testing.assert_allclose(layered.lit_fraction, separate.lit_fraction, rtol=0, atol=1e-12)
    np.testing.assert_allclose(layered.error_bound, separate.error_bound, rtol=0, atol=1e-12)
    assert layered.rays_traced == separate.rays_traced
    assert layered.hole_pieces == separate.hole_pieces > 0


def test_more_planes_with_hole_fans_than_mask_bits_fall_back_to_separate_closers(
    compiled, monkeypatch
):
    # 32 cells at slightly different heights: 32 planes, each with the plate's fans;
    # Embree's 32-bit masks hold 31 layers beside the assembly
    from tests.test_hole_light import _perforated_plate
    from tests.test_shading import X, Y, cells

    plate, _ = _perforated_plate()
    rows = [
        ((-0.04 + 0.01 * (k % 8), -0.02 + 0.01 * (k // 8), 1e-5 * k), X, Y, 0.01, 0.01)
        for k in range(32)
    ]
    scene = ShadowScene([plate], cells(rows))
    sun = frames.vector_from_az_el(np.array([0.0, 40.0]), np.array([80.0, 84.0]))
    layers = tuple(trimesh.creation.box((0.01, 0.01, 0.01)) for _ in range(32))
    assert raytrace.make_layered_tracer(scene.ray_mesh, layers) is None
    assert raytrace.make_layered_tracer(scene.ray_mesh, layers[:31]) is not None
    got = sm.sampled_lit_fraction(scene, sun, threads=1)
    monkeypatch.setattr(raytrace, "make_layered_tracer", lambda *a, **k: None)
    want = sm.sampled_lit_fraction(scene, sun, threads=1)
    np.testing.assert_array_equal(got.lit_fraction, want.lit_fraction)
    assert got.lit_fraction.max() > 0.0 and got.hole_pieces > 0
