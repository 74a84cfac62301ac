"""The ``method="rays"`` masks against a per-step brute-force reference written
out here (every sample of every sun-facing cell traced on its own, packed with
``numpy.packbits``), with the block, group and run machinery of
:func:`lusee_geom.shading._rays` forced through its splits."""

from __future__ import annotations

import numpy as np
import pytest

from lusee_geom import frames
from lusee_geom import shading as sh
from lusee_geom.raytrace import make_occlusion_tracer
from lusee_geom.shadow_geometry import COS_MIN, RAY_LIFT_M, merge_runs, merged_runs
from tests.test_shading import X, Y, Z, cells
from tests.test_shading_scale import _open_deck

#: Sun directions: low and high, all round, one below the horizon.
SUN = frames.vector_from_az_el(
    np.array([10.0, 95.0, 170.0, 200.0, 260.0, 300.0, 45.0, 135.0, 0.0, 350.0]),
    np.array([8.0, 15.0, 25.0, 40.0, 12.0, 60.0, 5.0, 30.0, -5.0, 3.0]),
)


def _two_plane_layout():
    """Deck cells around the parts, and two wall cells facing -y (a second plane)."""
    xs, ys = (-0.3, -0.2, 0.2, 0.3), (-0.3, 0.0, 0.3)
    rows = [((x, y, 0.0), X, Y, 0.08, 0.04) for x in xs for y in ys]
    rows += [((x, 0.25, 0.0), X, Y, 0.08, 0.04) for x in (-0.05, 0.05)]
    rows += [((x, -0.2, 0.05), X, Z, 0.06, 0.04) for x in (-0.05, 0.05)]
    return cells(rows)


def _reference(scene: sh.ShadowScene, s: np.ndarray, resolution_mm: float):
    """Packed masks and lit fractions, one step and one cell at a time: a sample
    is lit when its cell faces the sun and its ray (origin lifted by RAY_LIFT_M
    along the normal, float32) hits nothing."""
    lay = scene.layout
    shapes = sh._grid_shapes(lay, resolution_mm)
    pts, _, offsets = sh._sample_points(lay, shapes)
    tracer = make_occlusion_tracer(scene.ray_mesh, threads=1)
    lit = np.zeros((len(s), offsets[-1]), dtype=bool)
    frac = np.zeros((len(s), lay.n_cells))
    for t, sun in enumerate(s):
        for i in range(lay.n_cells):
            if float(lay.normal[i] @ sun) <= COS_MIN:
                continue
            o = (pts[offsets[i] : offsets[i + 1]] + RAY_LIFT_M * lay.normal[i]).astype(np.float32)
            d = np.broadcast_to(sun.astype(np.float32), o.shape).copy()
            free = ~tracer(o, d)
            lit[t, offsets[i] : offsets[i + 1]] = free
            frac[t, i] = free.mean()
    return np.packbits(lit, axis=1, bitorder="little"), frac, shapes, offsets


@pytest.fixture(scope="module")
def deck():
    scene = sh.ShadowScene(_open_deck(), _two_plane_layout())
    return scene, _reference(scene, SUN, 2.0)


@pytest.mark.parametrize("cull", [True, False])
def test_masks_equal_a_per_step_brute_force_reference(deck, cull):
    scene, (packed, frac, shapes, offsets) = deck
    assert ((frac > 0.05) & (frac < 0.95)).any()  # some cells partly shadowed
    assert frac[:, -2:].max() > 0.5 and frac[:, :-2].max() > 0.5  # both planes lit
    assert len({tuple(n) for n in np.round(scene.layout.normal, 6)}) == 2
    got = sh.compute_shading(scene, SUN, method="rays", resolution_mm=2.0, cull=cull)
    np.testing.assert_array_equal(got.masks.shapes, shapes)
    np.testing.assert_array_equal(got.masks.offsets, offsets)
    assert np.array_equal(got.masks.packed, packed)
    np.testing.assert_allclose(got.lit_fraction, frac, rtol=0, atol=1e-12)
    facing = (SUN @ scene.layout.normal.T > COS_MIN) * np.diff(offsets)
    assert got.rays_brute_force == facing.sum()
    if cull:
        assert got.rays_traced < 0.5 * got.rays_brute_force


def test_masks_do_not_depend_on_the_block_and_call_sizes(deck, monkeypatch):
    """One step per block and a few hundred rays per tracer call (so a step's
    rays are never split, but every block is cut into one-step groups) give
    the same bits as the defaults."""
    scene, (packed, frac, _, _) = deck
    monkeypatch.setattr(sh, "STEPS_PER_BATCH", 3)
    monkeypatch.setattr(sh, "RAYS_PER_CALL", 300)
    for cull in (True, False):
        got = sh.compute_shading(scene, SUN, method="rays", resolution_mm=2.0, cull=cull)
        assert np.array_equal(got.masks.packed, packed)
        np.testing.assert_allclose(got.lit_fraction, frac, rtol=0, atol=1e-12)


def test_repeat_rows_is_numpy_repeat():
    rng = np.random.default_rng(0)
    rows = rng.random((6, 3)).astype(np.float32)
    tile = sh._REPEAT_TILE
    for counts in (
        [0, 0, 0, 0, 0, 0],
        [1, 0, 2, tile, tile + 1, 3 * tile - 1],
        rng.integers(0, 5 * tile, 6),
    ):
        c = np.asarray(counts, dtype=np.int64)
        assert np.array_equal(sh._repeat_rows(rows, c), np.repeat(rows, c, axis=0))


def test_merged_runs_cover_the_union_and_keep_touching_runs_apart():
    rng = np.random.default_rng(1)
    first = rng.integers(0, 500, 200)
    count = rng.integers(1, 30, 200)
    starts, n = merged_runs(first, count)
    assert np.all(starts[1:] >= starts[:-1] + n[:-1])  # disjoint, increasing
    want = np.unique(
        np.concatenate([np.arange(a, a + k) for a, k in zip(first, count, strict=True)])
    )
    got = np.concatenate([np.arange(a, a + k) for a, k in zip(starts, n, strict=True)])
    np.testing.assert_array_equal(got, want)
    np.testing.assert_array_equal(merge_runs(first, count), want)
    s2, n2 = merged_runs(np.array([10, 0, 4]), np.array([5, 4, 6]))  # 0-4, 4-10, 10-15
    np.testing.assert_array_equal(s2, [0, 4, 10])
    np.testing.assert_array_equal(n2, [4, 6, 5])
