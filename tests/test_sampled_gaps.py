"""Sub-grid features of the sampled lit fraction: lit gaps between two shadows
followed past the grid (``sampled._follow_gaps``) and hole-light polygons cut by
one straight shadow edge (``sampled._edge_polygons``), against the exact polygons
and analytic areas."""

from __future__ import annotations

import numpy as np
import pytest
import shapely

import lusee_geom.sampled as SM
from lusee_geom import frames
from lusee_geom.shading import ShadowScene, compute_shading
from tests.test_shading import X, Y, box, cells


def _wedge_scene(offset_m: float) -> ShadowScene:
    """Two bars 30 mm above an 80 x 40 mm cell whose shadows leave a lit wedge
    between them: 0 wide at one end of the cell, 3 mm at the other, so narrower
    than the 2 mm grid over two thirds of its length. ``offset_m``: where the
    lower bar's edge lies (grid rows every 2 mm from 0)."""
    lower = box([-0.06, -0.03, 0.03], [0.06, offset_m, 0.034])
    upper = box([-0.06, 0.0, 0.03], [0.06, 0.02, 0.034])
    # the upper bar turned about its corner at x = -40 mm: its edge rises 3 mm over 80 mm
    angle = np.arctan2(0.003, 0.08)
    c, s = np.cos(angle), np.sin(angle)
    v = np.asarray(upper.vertices) - (-0.04, 0.0, 0.0)
    v = v @ np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]]) + (-0.04, offset_m, 0.0)
    upper = type(upper)(v, upper.faces, process=False)
    return ShadowScene([lower, upper], cells([((0.0, 0.0, 0.0), X, Y, 0.08, 0.04)]))


SUN = frames.vector_from_az_el(np.array([0.0, 0.0]), np.array([89.9, 89.5]))


@pytest.mark.parametrize("offset_m", [0.0003, 0.0011])
def test_a_lit_wedge_narrower_than_the_grid_is_followed_to_its_tip(offset_m, monkeypatch):
    scene = _wedge_scene(offset_m)
    exact = compute_shading(scene, SUN, method="exact").lit_fraction
    # the wedge: 0.5 * 80 mm * 3 mm of the 3200 mm2 cell, less the part under the bars' ends
    assert (exact > 0.03).all() and (exact < 0.045).all()
    got = SM.sampled_lit_fraction(scene, SUN)
    err = np.abs(got.lit_fraction - exact)
    assert (err <= got.error_bound + 1e-12).all()
    assert err.max() < 1e-4  # of the cell: 0.32 mm2
    # with 1 mm finest squares (one halving) it is followed to where it is 1 mm
    # wide: at most the part narrower, 0.5 * 26.7 mm * 1 mm, 4.2e-3 of the cell, is lost
    coarse = SM.sampled_lit_fraction(scene, SUN, max_depth=1)
    assert np.abs(coarse.lit_fraction - exact).max() < 4.5e-3
    # without following, the wedge's narrow end is lost (most of its area)
    monkeypatch.setattr(SM, "_follow_gaps", lambda *a, **k: 0)
    lost = np.abs(SM.sampled_lit_fraction(scene, SUN).lit_fraction - exact)
    assert lost.min() > 3e-3


def test_a_lit_strip_half_a_millimetre_wide_is_followed_from_where_it_opens(monkeypatch):
    # a lit strip 0.4 mm wide between two bars over 70 mm, opening at its left end
    # into a wide lit area, 0.3 mm above a grid row: no corner of its squares sees it
    y0 = 0.0003
    lower = box([-0.06, -0.03, 0.03], [0.06, y0, 0.034])
    upper = box([-0.03, y0 + 0.0004, 0.03], [0.06, 0.03, 0.034])
    scene = ShadowScene([lower, upper], cells([((0.0, 0.0, 0.0), X, Y, 0.08, 0.04)]))
    sun = frames.vector_from_az_el(np.array([0.0]), np.array([89.95]))
    exact = compute_shading(scene, sun, method="exact").lit_fraction
    got = SM.sampled_lit_fraction(scene, sun)
    err = np.abs(got.lit_fraction - exact)
    assert (err <= got.error_bound + 1e-12).all() and err.max() < 1e-4
    monkeypatch.setattr(SM, "_follow_gaps", lambda *a, **k: 0)
    lost = np.abs(SM.sampled_lit_fraction(scene, sun).lit_fraction - exact)
    assert lost.max() > 5e-3  # most of the strip's 28 mm2 (8.8e-3 of the cell)


class _HalfPlane:
    """A tracer whose points are lit where ``n . x > c`` (plane coordinates)."""

    def __init__(self, n, c) -> None:
        self.n, self.c = np.asarray(n, float), c

    def lit_as_is(self, t, cell, pts):
        return pts[:, :2] @ self.n > self.c

    def crossings(self, t, cell, a, b, lit_a, rounds, as_is=False):
        ab = b - a
        return SM._bisect(lambda m: self.lit_as_is(t, cell, a + m[:, None] * ab), lit_a, rounds)


class _Notch(_HalfPlane):
    """Lit where ``n . x > c`` except in a small dark square near the chord."""

    def lit_as_is(self, t, cell, pts):
        x = pts[:, :2]
        notch = (np.abs(x[:, 0] - 0.55e-3) < 0.1e-3) & (np.abs(x[:, 1] - 0.5e-3) < 0.1e-3)
        return super().lit_as_is(t, cell, pts) & ~notch


def _edge_call(tr, poly):
    """``_edge_polygons`` on one convex polygon (k, 2) [m] with its sample states."""
    n = len(poly)
    centre = poly.mean(axis=0)
    inset = poly + SM._CORNER_INSET * (centre - poly)

    def points(xy):
        return np.column_stack([xy, np.zeros(len(xy))])

    state = tr.lit_as_is(None, None, points(inset))
    lit_c = tr.lit_as_is(None, None, points(centre[None]))
    return SM._edge_polygons(
        tr, np.zeros(1, int), np.zeros(1, int), poly[None], np.array([n]), inset[None],
        state[None], centre[None], lit_c, 1e-6, points,
    )  # fmt: skip


def test_a_hole_polygon_cut_by_a_straight_edge_gets_the_area_on_its_lit_side():
    # a 1 mm pentagon cut by the line x + 0.3 y = 0.5 mm: the lit side's area analytically
    poly = np.array([[0.0, 0.0], [1.0, 0.0], [1.2, 0.6], [0.5, 1.1], [-0.1, 0.7]]) * 1e-3
    n = np.array([1.0, 0.3]) / np.hypot(1.0, 0.3)
    c = 0.5e-3 / np.hypot(1.0, 0.3)
    ok, area, centre, bound = _edge_call(_HalfPlane(n, c), poly)
    lit = shapely.Polygon(poly).intersection(
        shapely.Polygon([[0.5e-3 + 0.3, -1.0], [2.0, -1.0], [2.0, 1.0], [0.5e-3 - 0.3, 1.0]])
    )
    assert ok[0]
    assert abs(area[0] - lit.area) <= bound[0]
    assert bound[0] == pytest.approx(2 * 1e-6 * np.hypot(1.3e-3, 1.1e-3))  # 2 tol * box diagonal
    assert centre[0] @ n > c  # the credited point is on the lit side


def test_a_hole_polygon_whose_edge_is_not_straight_is_left_to_refinement():
    poly = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]]) * 1e-3
    n, c = np.array([1.0, 0.0]), 0.45e-3
    assert _edge_call(_HalfPlane(n, c), poly)[0][0]
    # a dark notch beside the chord: its probes disagree, so the polygon is not accepted
    assert not _edge_call(_Notch(n, c), poly)[0][0]
    # two edges (a lit band): four state changes around the corners
    band = _HalfPlane(n, c)
    band.lit_as_is = lambda t, cell, p: np.abs(p[:, 0] - 0.5e-3) < 0.3e-3
    assert not _edge_call(band, poly)[0][0]


def test_polygons_cut_by_a_slab_edge_take_the_straight_edge_path(monkeypatch):
    from tests.test_hole_light import (
        test_polygons_crossed_by_another_shadow_are_refined_to_their_bound as case,
    )

    calls = {"accepted": 0, "left": 0}
    real = SM._edge_polygons

    def spy(*a):
        out = real(*a)
        calls["accepted"] += int(out[0].sum())
        calls["left"] += int((~out[0]).sum())
        return out

    monkeypatch.setattr(SM, "_edge_polygons", spy)
    case()  # within the bound of the exact method, and within 1e-4
    assert calls["accepted"] > 0  # most crossed polygons are cut by the slab's straight edge
    assert calls["accepted"] > calls["left"]


def _every_side_bisected(g, tr, t, cell, a, b, lit_a, pairs, size, rounds):
    frac = np.empty(len(a))
    SM._bisect_sides(g, tr, t, cell, a, b, lit_a, np.arange(len(a)), rounds, frac)
    return frac


@pytest.mark.parametrize("turn_deg", [7.0, 33.0, 58.0])
def test_crossings_predicted_along_straight_edges_are_those_of_the_halvings(turn_deg, monkeypatch):
    # a plate turned in plane casts straight edges across the grid at an angle (and
    # a disc a curved one, where predictions fail and the halvings take over):
    # predicted crossings (two rays each) must land where the halvings put them,
    # within their last bracket, and save rays
    import trimesh

    plate = box([-0.025, -0.012, 0.03], [0.025, 0.012, 0.032])
    c, s = np.cos(np.radians(turn_deg)), np.sin(np.radians(turn_deg))
    v = np.asarray(plate.vertices) @ np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]])
    plate = type(plate)(v + np.array([-0.01, 0.003, 0.0]), plate.faces, process=False)
    disc = trimesh.creation.cylinder(radius=0.009, height=0.002, sections=256)
    disc.apply_translation((0.028, -0.006, 0.025))
    lay = cells([((0.0, 0.0, 0.0), X, Y, 0.08, 0.04)])
    sun = frames.vector_from_az_el(np.array([40.0, 200.0]), np.array([75.0, 82.0]))
    for parts in ([plate], [plate, disc]):
        scene = ShadowScene(parts, lay)
        exact = compute_shading(scene, sun, method="exact").lit_fraction
        with monkeypatch.context() as m:
            m.setattr(SM, "_side_crossings", _every_side_bisected)
            every = SM.sampled_lit_fraction(scene, sun)
        got = SM.sampled_lit_fraction(scene, sun)
        err = np.abs(got.lit_fraction - exact)
        assert (err <= got.error_bound + 1e-12).all() and err.max() < 1e-4
        # the same areas to the halvings' tolerance: 1 um of edge position over at
        # most 0.4 m of edges, 4e-7 m2 (1.3e-4 of the cell) as a bound, far less in fact
        assert np.abs(got.lit_fraction - every.lit_fraction).max() < 1e-5
        assert got.rays_traced < every.rays_traced
    # the plate alone: long straight edges, where most of the saving is (the parity
    # rule predicts every other side along an edge that runs near a grid axis, fewer
    # along one 33 or 58 degrees off, whose crossings alternate irregularly between axes)
    scene = ShadowScene([plate], lay)
    with monkeypatch.context() as m:
        m.setattr(SM, "_side_crossings", _every_side_bisected)
        every = SM.sampled_lit_fraction(scene, sun)
    saved = 1.0 - SM.sampled_lit_fraction(scene, sun).rays_traced / every.rays_traced
    assert saved > (0.1 if turn_deg == 7.0 else 0.02)
