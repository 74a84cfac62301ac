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
    assert sm._chunk_workers(deck_scene, "auto", 2, 9) == 2  # the threaded path runs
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
