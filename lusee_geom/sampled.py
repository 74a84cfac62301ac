"""Lit fractions by adaptive ray sampling, converged to the exact shadow area.

The ``sampled`` method of :func:`lusee_geom.shading.compute_shading`: its cost
follows the length of the shadow edges on the cells, not the triangle count,
so it is the method for CAD-scale (and open) meshes, where projecting every
triangle (the ``exact`` method) is slow.

Algorithm, per chunk of :data:`CHUNK_STEPS` steps (memory is independent of
the number of steps; when the tracer's calls release the GIL, as the compiled
embreex loop of :mod:`lusee_geom.raytrace` does, as many chunks as it has
threads are shaded at once, so that one chunk's bookkeeping runs beside
another's rays; the results do not depend on it):

1. Each cell is tiled by a square-ish grid of ``grid_mm`` spacing (the
   ``n_u x n_v`` sub-rectangles of :func:`~lusee_geom.shading.sample_grid`).
   Squares that no conservative proxy shadow (:mod:`lusee_geom.proxies`) can
   reach are lit without a ray.
2. The corners of the other squares are traced (one occlusion ray each, on
   the line through the point toward the sun, starting :data:`CLIP_HEIGHT_M`
   above the plane: the geometry the exact method keeps). A square whose
   corners agree is taken as wholly lit or wholly shadowed.
3. A square whose corners disagree along exactly two sides (one straight
   shadow edge through it) gets the two edge crossings located by bisection
   to ``edge_tol_mm`` (all halvings of a call in one compiled loop where the
   tracer has one; at level 0, about every other side along an edge gets its
   crossing predicted on the line through its neighbours' instead, checked
   by two rays and one halving: :func:`_side_crossings`, 7 % fewer rays on
   the 1M-triangle open deck, the same crossings to the tolerance); the edge
   is then checked for straightness by two rays
   ``edge_tol_mm`` to either side of the chord's midpoint. If both agree, the
   square's shadowed area is the marching-squares polygon of its shadowed
   corners and the two crossings (exact for a straight edge). Otherwise
   (a shadow corner, two edges, a saddle) the square is split in four and
   each child treated the same way, down to ``max_depth`` halvings; a leaf
   still unresolved there keeps its marching-squares area.
4. Lit gaps narrower than the squares (the narrow end of a gap between two
   parts' shadows, which no corner sees) are followed from where the grid saw
   them (:func:`_follow_gaps`): a square taken as wholly shadowed that has a
   lit traced point inside one of its sides is split after all (its children
   that hold the point on a side are split in turn, down to the finest
   squares), and so on, square by square along the gap, until no such square
   is left.

Error bound (returned per cell and step as ``lit_error_bound``): the shadowed
area is in error by at most ``2 * edge_tol * d`` per accepted edge square
(``d`` its diagonal [m]: the crossings are within ``edge_tol / 2`` and the
edge within ``edge_tol`` of the chord) plus the full area of every
unresolved leaf (``(grid / 2**max_depth)**2`` each, at shadow corners),
divided by the cell area. It assumes that every shadow is at least
``grid_mm`` wide where it crosses the grid, that every lit gap is that wide
somewhere on the cell (or meets a traced point: it is then followed, and
only where it is narrower than the finest squares, ``grid / 2**max_depth``,
is it lost), and that an edge crosses a square side at most once (a narrower
sliver between four lit corners is missed, costing at most its own area). A
lit gap narrower than the grid all over a cell (a gap whose wide part lies
beyond the cell's edge, or a lens between two shadows) is missed, outside the
bound: in a test scene of six bars, a gap at most 0.5 mm wide that enters a
16 cm2 cell across its edge cost 6.7e-4 of it. With the defaults (2 mm grid,
1e-3 mm tolerance, 4 levels: 0.125 mm leaves) a straight shadow edge costs
at most 5.7e-9 m2 per 2 mm of its length and a shadow corner at most
1.6e-8 m2: on a 60 cm2 cell crossed by a monopole's shadow (two 80 mm
edges, four corners) the bound is 1.0e-4 of the cell's area and the error
itself typically 1e-6 (the crossings' errors average out).

Open parts (``through_holes``, the default): the light through the holes of a
non-watertight part is as small as its triangles, far below the grid, and
rays alone miss most of it. With ``through_holes`` the grid's rays see each
open part closed by triangles inside its holes
(:func:`lusee_geom.silhouette.hole_triangles`; with the compiled embreex loop
those triangles are layers of the assembly's own Embree scene, seen by a
ray's mask, so one ray answers for both: :func:`_tracers`) and the light through the
holes is added as polygons (:mod:`lusee_geom.hole_light`: pairs of those
triangles of one body, one facing the sun and one away from it, clipped to
each other and to the cells), each lit as rays from its centroid and corners
find (:func:`_through_holes`); a polygon those rays disagree on is cut by
one straight shadow edge located as the grid's are (:func:`_edge_polygons`),
or else refined, and the unresolved area, and half the area of polygons
under :data:`_TINY_PIECE_M2`, go into the bound; polygons under
:data:`_SMALL_PIECE_M2` take their centroid's ray alone, their area in the
bound. On the 1 M-triangle open
deck of ``bench/cad.py`` (every 32nd step of a lunar day against the exact
method), with the gap following of step 4, no (step, cell) pair is more than
1e-4 off (217 of 4678 with rays alone; largest error 9.9e-6, every pair
within its bound), in 8.8 s a day (min of 3 on 2 threads;
``bench/README.md``; warm: the first call in a process also compiles the
pairing loop).
Known limit: where one open part's holes partly cover another's along the
sun, a polygon whose rays all meet the upper part's faces misses the light of
the upper holes that cross it (about 1e-5 of a cell in
``tests/test_hole_light.py``, outside the bound).
"""

from __future__ import annotations

import contextlib
import math
import threading
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, fields, replace
from typing import TYPE_CHECKING

import numpy as np
import trimesh
from numpy.typing import NDArray

from lusee_geom.errors import InputError
from lusee_geom.shadow_geometry import (
    CLIP_HEIGHT_M,
    COS_MIN,
    _mark_candidates,
    _packed_rings,
    _project_pieces,
    sample_grid,
)

if TYPE_CHECKING:
    from lusee_geom.exact import HoleFans
    from lusee_geom.shading import ShadowScene

__all__ = [
    "CHUNK_STEPS",
    "EDGE_TOL_MM",
    "GRID_MM",
    "MAX_DEPTH",
    "SampledLit",
    "sampled_lit_fraction",
]

#: Initial grid spacing [mm].
GRID_MM = 2.0
#: Bisection and straightness tolerance of a shadow edge [mm].
EDGE_TOL_MM = 1e-3
#: Halvings of an edge square that is not crossed by one straight edge.
MAX_DEPTH = 4
#: Steps shaded together (bounds memory; the tracer sees one batch per round).
CHUNK_STEPS = 64
#: Longest distance a ray origin is moved along the sun from its cell point [m]
#: (to reach CLIP_HEIGHT_M above the plane at grazing sun; float32 origins).
MAX_ORIGIN_SHIFT_M = 1.0
#: Extra margin around proxy shadows [m] (float32 ray origins).
_MARGIN_M = 1e-6


@dataclass(frozen=True)
class SampledLit:
    """Result of :func:`sampled_lit_fraction`.

    Attributes
    ----------
    lit_fraction : (n_t, n_cells) float
        Lit fraction, 0 where the sun is behind the cell.
    error_bound : (n_t, n_cells) float
        A-posteriori bound on ``|lit_fraction - exact|`` (see the module
        docstring for what it assumes).
    rays_traced : int
        Occlusion rays traced.
    squares_unresolved : int
        Leaf squares left unresolved at the deepest level (shadow corners).
    hole_pieces : int
        Polygons of light through holes tested (:mod:`lusee_geom.hole_light`).
    """

    lit_fraction: NDArray[np.float64]
    error_bound: NDArray[np.float64]
    rays_traced: int
    squares_unresolved: int
    hole_pieces: int = 0


class _Grid:
    """Lattice of one chunk: cells tiled by squares of level 0, refined by halvings.

    Points are integer lattice coordinates (J along u, K along v) at the
    finest level, ``2**max_depth`` per level-0 square side."""

    def __init__(self, scene: ShadowScene, grid_mm: float, max_depth: int) -> None:
        lay = scene.layout
        self.layout = lay
        self.shapes = np.array(
            [
                sample_grid(w, h, grid_mm)[::-1]
                for w, h in zip(lay.width_m, lay.height_m, strict=True)
            ],
            dtype=np.int64,
        ).reshape(-1, 2)  # (n_v, n_u)
        self.offsets = np.concatenate([[0], np.cumsum(self.shapes[:, 0] * self.shapes[:, 1])])
        self.scale = 1 << max_depth
        self.nu = self.shapes[:, 1] * self.scale  # lattice units per cell width
        self.nv = self.shapes[:, 0] * self.scale
        self.du = lay.width_m / self.nu  # [m] per lattice unit
        self.dv = lay.height_m / self.nv
        self.corner = (
            lay.center_m - 0.5 * lay.width_m[:, None] * lay.u - 0.5 * lay.height_m[:, None] * lay.v
        )
        # one row per cell for _positions' single gather: corner, u, v, du, dv
        self.frame = np.concatenate(
            [self.corner, lay.u, lay.v, self.du[:, None], self.dv[:, None]], axis=1
        )
        self.ku = int(self.nu.max()) + 1
        self.kv = int(self.nv.max()) + 1
        # level-0 corner lattice: (n_v + 1) x (n_u + 1) points per cell, C order
        c_shapes = self.shapes + 1
        self.c_offsets = np.concatenate([[0], np.cumsum(c_shapes[:, 0] * c_shapes[:, 1])])
        self.c_cell = np.repeat(np.arange(lay.n_cells), np.diff(self.c_offsets))
        local = np.arange(self.c_offsets[-1]) - self.c_offsets[self.c_cell]
        nu1 = c_shapes[self.c_cell, 1]
        self.c_pts = _positions(
            self, self.c_cell, (local % nu1) * self.scale, (local // nu1) * self.scale
        )
        # per level-0 square (C order in its cell): cell, column j, row k, and its
        # four corners (CCW from (j, k)) in the corner lattice
        sq_cell = np.repeat(np.arange(lay.n_cells), np.diff(self.offsets))
        sq_local = np.arange(self.offsets[-1]) - self.offsets[sq_cell]
        nu0 = self.shapes[sq_cell, 1]
        self.sq_cell, self.sq_j, self.sq_k = sq_cell, sq_local % nu0, sq_local // nu0
        c0 = self.c_offsets[sq_cell] + self.sq_k * (nu0 + 1) + self.sq_j
        self.sq_corners = np.stack([c0, c0 + 1, c0 + nu0 + 2, c0 + nu0 + 1], axis=1)


def _positions(g: _Grid, cell, J, K, f: NDArray[np.float64] | None = None) -> NDArray[np.float64]:
    """Points (n, 3) [m] at lattice coordinates ``J``, ``K`` (n,) of cells ``cell``:
    ``corner + (J du) u + (K dv) v``, in that order (the same bits every time);
    ``f`` (n, 11): the rows ``g.frame[cell]`` when already gathered."""
    if f is None:
        f = g.frame[cell]
    out = f[:, 3:6] * (J * f[:, 9])[:, None]
    out += f[:, 0:3]
    out += f[:, 6:9] * (K * f[:, 10])[:, None]
    return out


#: The ray mask of the assembly as it is (no hole fans) in a layered tracer.
_AS_IS = np.array([1], dtype=np.uint32)


class _Tracer:
    """One chunk's rays: the occlusion function ``fn``, the chunk's sun vectors
    ``s`` (n, 3), clamped cosines ``cos_cell`` (n, n_cells) and its own ray count
    (chunks run in threads at once). ``closers``: (cell mask (n_cells,), occlusion
    function) of the hole fans that close open parts for the cells of a plane
    (:mod:`lusee_geom.hole_light`): :meth:`lit` sees those parts closed,
    :meth:`lit_as_is` sees the assembly as it is."""

    def __init__(self, fn, s, cos_cell, closers=(), masks=None) -> None:
        self.fn = fn
        self.s = s
        self.s32 = s.astype(np.float32)
        self.n_cells = cos_cell.shape[1]
        # the origins' offset from their cell points along the sun, per (step, cell)
        shift = np.minimum(CLIP_HEIGHT_M / cos_cell, MAX_ORIGIN_SHIFT_M)
        self.offset = (shift[:, :, None] * s[:, None, :]).reshape(-1, 3)
        self.closers = closers
        # with masks (n_cells,) uint32, fn is layered (raytrace.make_layered_tracer):
        # the rays of lit() see the hole fans of their cells' planes in the same call
        self.masks = masks
        self.rays = 0

    def _rays(self, t, cell, pts):
        o = self.offset[t * self.n_cells + cell] + pts
        self.rays += len(pts)
        return o.astype(np.float32), self.s32[t]

    def _occluded(self, fn, t, cell, pts, masks=_AS_IS):
        """``fn``'s answers for the rays of points ``pts`` (n, 3) of cells ``cell``
        at chunk steps ``t`` (gathered in the compiled loop where it can; ``masks``
        by cell, or one for all, where ``fn`` is layered)."""
        if getattr(fn, "gathers", False):
            self.rays += len(pts)
            return fn.at(pts, t * self.n_cells + cell, self.offset, self.s32, t, masks)
        return fn(*self._rays(t, cell, pts))

    def lit(self, t, cell, pts) -> NDArray[np.bool_]:
        """Lit (True) for points ``pts`` (n, 3) [m] of cells at chunk steps ``t``,
        open parts closed by their hole fans."""
        if len(pts) == 0:
            return np.zeros(0, dtype=bool)
        if self.masks is not None:
            return ~self._occluded(self.fn, t, cell, pts, self.masks)
        out = ~self._occluded(self.fn, t, cell, pts)
        for mask, fan_fn in self.closers:
            at = np.flatnonzero(out & mask[cell])
            if at.size:
                self.rays -= at.size  # the same rays, against the closing triangles
                out[at] = ~self._occluded(fan_fn, t[at], cell[at], pts[at])
        return out

    def crossings(self, t, cell, a, b, lit_a, rounds, as_is=False) -> NDArray[np.float64]:
        """Where the lit state (:meth:`lit`, or :meth:`lit_as_is`) changes on the
        segments ``a -> b`` (n, 3) [m] of cells ``cell`` at chunk steps ``t``
        whose state at ``a`` is ``lit_a``, as fractions (n,) of the way, by
        ``rounds`` halvings (:func:`_bisect`; in one compiled call where the
        tracer has one and no separate closers)."""
        fn = self.fn
        if getattr(fn, "bisects", False) and (as_is or self.masks is not None or not self.closers):
            masks = _AS_IS if as_is or self.masks is None else self.masks
            self.rays += len(a) * int(rounds)
            row = t * self.n_cells + cell
            return fn.crossings(a, b, row, self.offset, self.s32, t, lit_a, rounds, masks)
        lit = self.lit_as_is if as_is else self.lit
        ab = b - a
        return _bisect(lambda m: lit(t, cell, a + m[:, None] * ab), lit_a, rounds)

    def lit_as_is(self, t, cell, pts) -> NDArray[np.bool_]:
        """As :meth:`lit`, against the assembly as it is (light through holes)."""
        if len(pts) == 0:
            return np.zeros(0, dtype=bool)
        return ~self._occluded(self.fn, t, cell, pts)


def _trace_lattice(g: _Grid, tr: _Tracer, t, cell, J, K) -> NDArray[np.bool_]:
    """Lit state of lattice points, each distinct point traced once."""
    key = ((t * g.layout.n_cells + cell) * g.kv + K) * g.ku + J
    _, first, inv = np.unique(key, return_index=True, return_inverse=True)
    lit = tr.lit(t[first], cell[first], _positions(g, cell[first], J[first], K[first]))
    return lit[inv]


def _bisect(lit_at, lit_a, rounds) -> NDArray[np.float64]:
    """Crossings on segments whose ends differ (``lit_a`` (n,): the state at
    their start), as fractions (n,) of the way, by ``rounds`` halvings;
    ``lit_at`` maps fractions (n,) to the lit states (n,) there."""
    lo = np.zeros(len(lit_a))
    hi = np.ones(len(lit_a))
    for _ in range(rounds):
        m = 0.5 * (lo + hi)
        same = lit_at(m) == lit_a
        np.copyto(lo, m, where=same)
        np.copyto(hi, m, where=~same)
    return 0.5 * (lo + hi)


def _rounds(length_m: float, edge_tol_m: float) -> int:
    """Halvings that locate a crossing on a segment of ``length_m`` to ``edge_tol_m``."""
    return max(1, math.ceil(math.log2(max(length_m, edge_tol_m) / edge_tol_m)))


#: Corner offsets (J, K) of a square in counter-clockwise order, in units of its size.
_CORNERS = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], dtype=np.int64)
#: Per 4-bit code of a square (bit i: corner i lit, or edge i crossed): how many
#: bits are set; the edges crossed (edge i: corner i -> i + 1, corners differ)
#: of a corner code; the two lowest set edges of an edge code (rows with fewer
#: than two are not used).
_POPCOUNT = np.array([bin(c).count("1") for c in range(16)], dtype=np.int64)
_CROSSED = np.array([c ^ ((c >> 1) | (c & 1) << 3) for c in range(16)], dtype=np.uint8)
_TWO_EDGES = np.array(
    [([i for i in range(4) if c >> i & 1] + [0, 0])[:2] for c in range(16)], dtype=np.int64
)


def _codes(bits: NDArray[np.bool_]) -> NDArray[np.uint32]:
    """4-bit codes (n,) of (n, 4) corner bits, bit i for corner i: the four bytes
    read as one little-endian word, byte i moved to bit 24 + i by one product
    (the other partial products fall below bit 24 or beyond bit 31)."""
    word = np.ascontiguousarray(bits).view("<u4")[:, 0]
    return (word * np.uint32(0x01020408)) >> np.uint32(24)


def _shoelace(pts: NDArray[np.float64], valid: NDArray[np.bool_]) -> NDArray[np.float64]:
    """Area of polygons given as (n, m, 2) slots of which ``valid`` (n, m) are used,
    in order; invalid slots repeat the previous valid point (zero contribution)."""
    m = valid.shape[1]
    idx = np.where(valid, np.arange(m)[None, :], -1)
    idx = np.maximum.accumulate(idx, axis=1)
    last = idx[:, -1:]
    idx = np.where(idx < 0, last, idx)
    q = pts.reshape(-1, 2)[idx + m * np.arange(len(idx))[:, None]]  # (n, m, 2)
    x, y = q[:, :, 0], q[:, :, 1]
    xn, yn = np.roll(x, -1, axis=1), np.roll(y, -1, axis=1)
    return 0.5 * np.abs(np.sum(x * yn - xn * y, axis=1))


#: Halvings left after a predicted crossing's check (:func:`_side_crossings`): the
#: check brackets ``2**k`` last brackets, so that a prediction a little off (the
#: edge's two located crossings each off by up to half a bracket, more along a
#: side the edge crosses at a slant) still passes.
_PREDICTION_HALVINGS = 1


def _side_crossings(g: _Grid, tr: _Tracer, t, cell, a, b, lit_a, pairs, size, rounds):
    """Where the lit state changes on the squares' sides ``a -> b`` (n, 2) lattice
    coordinates, of cells ``cell`` at chunk steps ``t``, with the state
    ``lit_a`` (n,) at ``a``, located to ``rounds`` halvings: fractions (n,).

    ``pairs`` (m, 2) lists the two crossed sides of each square (indices into
    the n). A side shared by two squares whose other crossed sides are located
    first gets its crossing predicted on the line through those two (a shadow
    edge straight across both squares) and checked by two rays half a last
    bracket to either side: they must differ as ``lit_a`` says, which locates
    it as the halvings would (the last bracket's middle), with two rays instead
    of ``rounds``. Sides are taken first or predicted by the parity of their
    place along the lattice (``size`` lattice units per square), so that along
    an edge about every other one is predicted; a failed check is bisected.
    Only the level-0 squares' sides are predicted: smaller squares are there
    because an edge was not straight across their parent."""
    n = len(a)
    if size < g.scale:  # squares split for not being straight: predictions would fail
        frac = np.empty(n)
        _bisect_sides(g, tr, t, cell, a, b, lit_a, np.arange(n), rounds, frac)
        return frac
    along = np.where(b[:, 1] > a[:, 1], a[:, 0], a[:, 1])  # the side's lattice line
    odd = (along // size) % 2 == 1
    slot_u = pairs.ravel()
    partner = pairs[:, ::-1].ravel()
    order = np.argsort(slot_u, kind="stable")
    count = np.bincount(slot_u, minlength=n)
    start = np.concatenate([[0], np.cumsum(count)[:-1]])
    two = np.flatnonzero(odd & (count == 2))
    p1, p2 = partner[order[start[two]]], partner[order[start[two] + 1]]
    first = ~odd[p1] & ~odd[p2]  # both neighbours located before it
    two, p1, p2 = two[first], p1[first], p2[first]
    later = np.zeros(n, dtype=bool)
    later[two] = True
    frac = np.empty(n)
    now = np.flatnonzero(~later)
    _bisect_sides(g, tr, t, cell, a, b, lit_a, now, rounds, frac)
    if two.size == 0:
        return frac
    q1 = a[p1] + frac[p1, None] * (b[p1] - a[p1])
    q2 = a[p2] + frac[p2, None] * (b[p2] - a[p2])
    e, d = q2 - q1, b[two] - a[two]
    den = d[:, 0] * e[:, 1] - d[:, 1] * e[:, 0]
    w = q1 - a[two]
    f = (w[:, 0] * e[:, 1] - w[:, 1] * e[:, 0]) / np.where(den != 0.0, den, 1.0)
    extra = min(_PREDICTION_HALVINGS, rounds)
    half = 0.5 ** (rounds + 1 - extra)  # the bracket checked, half of it
    ok = (den != 0.0) & (f > half) & (f < 1.0 - half)
    f = np.where(ok, f, 0.5)
    ends = np.concatenate([f - half, f + half])
    u2 = np.concatenate([two, two])
    pts = a[u2] + ends[:, None] * (b[u2] - a[u2])
    lit = tr.lit(t[u2], cell[u2], _positions(g, cell[u2], pts[:, 0], pts[:, 1]))
    m = len(two)
    ok &= (lit[:m] == lit_a[two]) & (lit[m:] != lit_a[two])
    good = two[ok]
    if extra and good.size:  # the checked bracket halved down to the last one's size
        lo, hi = pts[:m][ok], pts[m:][ok]
        sub = np.empty(n)
        _bisect_sides(g, tr, t, cell, lo, hi, lit_a, good, extra, sub, rows=np.arange(good.size))
        frac[good] = (f[ok] - half) + sub[good] * (2.0 * half)
    else:
        frac[good] = f[ok]
    _bisect_sides(g, tr, t, cell, a, b, lit_a, two[~ok], rounds, frac)
    return frac


def _bisect_sides(
    g: _Grid, tr: _Tracer, t, cell, a, b, lit_a, idx, rounds, frac, rows=None
) -> None:
    """:meth:`_Tracer.crossings` of the sides ``idx`` of :func:`_side_crossings`
    into ``frac[idx]`` (segments ``a[rows], b[rows]``, by default ``a[idx]``...)."""
    if idx.size == 0:
        return
    r = idx if rows is None else rows
    ci, fb = cell[idx], g.frame[cell[idx]]
    frac[idx] = tr.crossings(
        t[idx], ci, _positions(g, ci, a[r, 0], a[r, 1], fb),
        _positions(g, ci, b[r, 0], b[r, 1], fb), lit_a[idx], rounds,
    )  # fmt: skip


def _process(
    g: _Grid,
    tr: _Tracer,
    t: NDArray[np.intp],
    cell: NDArray[np.intp],
    J0: NDArray[np.int64],
    K0: NDArray[np.int64],
    size: int,
    edge_tol_m: float,
    dark: NDArray[np.float64],
    bound: NDArray[np.float64],
    unresolved: list[int],
    bits: NDArray[np.bool_] | None = None,
    log: _GapLog | None = None,
) -> None:
    """Shadowed area [m2] of squares of side ``size`` lattice units into ``dark``
    (n_steps * n_cells,) and their error bound into ``bound``; recursive. With
    ``log``, the squares taken wholly shadowed and the lit lattice points traced
    are recorded there (:class:`_GapLog`)."""
    n = len(t)
    if n == 0:
        return
    nc = g.layout.n_cells
    nb = len(dark)
    if bits is None:
        cj = J0[:, None] + size * _CORNERS[None, :, 0]  # (n, 4)
        ck = K0[:, None] + size * _CORNERS[None, :, 1]
        bits = _trace_lattice(
            g, tr, np.repeat(t, 4), np.repeat(cell, 4), cj.ravel(), ck.ravel()
        ).reshape(n, 4)
        if log is not None:
            log.lit(np.repeat(t, 4), np.repeat(cell, 4), cj.ravel(), ck.ravel(), bits.ravel())
    code = _codes(bits)
    full = np.flatnonzero(code == 0)
    if full.size:
        w = g.du[cell[full]] * g.dv[cell[full]] * (size * size)
        dark += np.bincount(t[full] * nc + cell[full], weights=w, minlength=nb)
        if log is not None:
            log.dark(t[full], cell[full], J0[full], K0[full], size)
    sel = np.flatnonzero((code != 0) & (code != 15))
    if sel.size == 0:
        return
    # from here on only the mixed squares
    t, cell, J0, K0, bits, code = t[sel], cell[sel], J0[sel], K0[sel], bits[sel], code[sel]
    sel = np.arange(len(t))
    flat = t * nc + cell
    cj = J0[:, None] + size * _CORNERS[None, :, 0]  # (n, 4)
    ck = K0[:, None] + size * _CORNERS[None, :, 1]
    area_unit = g.du[cell] * g.dv[cell]  # [m2] per lattice unit square
    b = bits
    crossed = _CROSSED[code]
    simple = _POPCOUNT[crossed] == 2
    accepted = np.zeros(len(sel), dtype=bool)
    area = np.zeros(len(sel))
    if simple.any():
        si = sel[simple]
        bs = b[simple]
        # the two crossing edges, from corner i to corner i + 1 (lattice coords)
        ei = _TWO_EDGES[crossed[simple]]  # (m, 2) edge indices, increasing
        pj, pk = cj[si], ck[si]
        rows = np.arange(len(si))[:, None]
        a = np.stack([pj[rows, ei], pk[rows, ei]], axis=-1).astype(float)  # (m, 2, 2)
        e2 = (ei + 1) % 4
        bb = np.stack([pj[rows, e2], pk[rows, e2]], axis=-1).astype(float)
        lit_a = bs[rows, ei]
        # canonical direction (so that a side shared by two squares is bisected once)
        flip = (bb[..., 0] < a[..., 0]) | (bb[..., 1] < a[..., 1])
        lo_pt = np.where(flip[..., None], bb, a)
        hi_pt = np.where(flip[..., None], a, bb)
        lit_lo = np.where(flip, ~lit_a, lit_a)
        ts, cs = np.repeat(t[si], 2), np.repeat(cell[si], 2)
        lo_f, hi_f, lit_f = lo_pt.reshape(-1, 2), hi_pt.reshape(-1, 2), lit_lo.ravel()
        key = (((ts * nc + cs) * g.kv + lo_f[:, 1].astype(np.int64)) * g.ku
               + lo_f[:, 0].astype(np.int64)) * 2 + (hi_f[:, 1] > lo_f[:, 1])  # fmt: skip
        _, first, inv = np.unique(key, return_index=True, return_inverse=True)
        side_m = size * max(float(g.du.max()), float(g.dv.max()))
        a2, b2 = lo_f[first], hi_f[first]
        frac = _side_crossings(
            g, tr, ts[first], cs[first], a2, b2, lit_f[first], inv.reshape(-1, 2), size,
            _rounds(side_m, edge_tol_m),
        )  # fmt: skip
        cross = (a2 + frac[:, None] * (b2 - a2))[inv].reshape(-1, 2, 2)
        # straightness: a ray edge_tol to each side of the chord's midpoint
        scale = np.stack([g.du[cell[si]], g.dv[cell[si]]], axis=1)  # [m] per unit
        pa, pb = cross[:, 0] * scale, cross[:, 1] * scale
        d = pb - pa
        length = np.linalg.norm(d, axis=1)
        nrm = np.stack([-d[:, 1], d[:, 0]], axis=1) / np.maximum(length, 1e-300)[:, None]
        corners_m = np.stack([pj, pk], axis=-1) * scale[:, None, :]  # (m, 4, 2)
        off = np.einsum("mij,mj->mi", corners_m - pa[:, None, :], nrm)
        off_dark = np.where(~bs, np.abs(off), -1.0)
        k_dark = np.argmax(off_dark, axis=1)
        side = np.sign(off[np.arange(len(si)), k_dark])
        mid = 0.5 * (pa + pb)
        probe = np.concatenate(
            [mid + (side * edge_tol_m)[:, None] * nrm, mid - (side * edge_tol_m)[:, None] * nrm]
        ) / np.concatenate([scale, scale])
        two = np.concatenate([si, si])
        lit_p = tr.lit(t[two], cell[two], _positions(g, cell[two], probe[:, 0], probe[:, 1]))
        m = len(si)
        straight = (~lit_p[:m]) & lit_p[m:] & (length > 0)
        # marching squares: shadowed corners and the two crossings, in order
        slots = np.zeros((m, 8, 2))
        valid = np.zeros((m, 8), dtype=bool)
        slots[:, 0::2] = corners_m
        valid[:, 0::2] = ~bs
        slots[rows, 2 * ei + 1] = cross * scale[:, None, :]
        valid[rows, 2 * ei + 1] = True
        area[simple] = _shoelace(slots, valid)
        accepted[simple] = straight
    if accepted.any():
        ai = sel[accepted]
        dark += np.bincount(flat[ai], weights=area[accepted], minlength=nb)
        diag = size * np.hypot(g.du[cell[ai]], g.dv[cell[ai]])
        bound += np.bincount(flat[ai], weights=2.0 * edge_tol_m * diag, minlength=nb)
    rest = sel[~accepted]
    if rest.size == 0:
        return
    if size == 1:  # deepest level: keep the estimate, bound by the whole square
        unresolved[0] += rest.size
        est = np.where(simple[~accepted], area[~accepted], 0.5 * area_unit[rest])
        dark += np.bincount(flat[rest], weights=est, minlength=nb)
        bound += np.bincount(flat[rest], weights=area_unit[rest], minlength=nb)
        return
    tt, cc, j0, k0 = t[rest], cell[rest], J0[rest], K0[rest]
    _split(g, tr, tt, cc, j0, k0, size, bits[rest], edge_tol_m, dark, bound, unresolved, log)


def _split(g, tr, t, cell, j0, k0, size, bits, edge_tol_m, dark, bound, unresolved, log) -> None:
    """The squares of side ``size`` at ``j0``, ``k0`` (corner bits ``bits`` (r, 4))
    processed as their four children: the five new points of the 3 x 3 lattice
    traced, then :func:`_process` at half the size."""
    h = size // 2
    gj = j0[:, None] + h * np.array([0, 1, 2, 0, 1, 2, 0, 1, 2])[None, :]
    gk = k0[:, None] + h * np.array([0, 0, 0, 1, 1, 1, 2, 2, 2])[None, :]
    r = len(t)
    grid_bits = np.zeros((r, 9), dtype=bool)
    for slot, c in ((0, 0), (2, 1), (8, 2), (6, 3)):  # the known corners
        grid_bits[:, slot] = bits[:, c]
    new = np.array([1, 3, 4, 5, 7])
    nt, ncell, nj, nk = np.repeat(t, 5), np.repeat(cell, 5), gj[:, new].ravel(), gk[:, new].ravel()
    lit_new = _trace_lattice(g, tr, nt, ncell, nj, nk)
    grid_bits[:, new] = lit_new.reshape(r, 5)
    if log is not None:
        log.lit(nt, ncell, nj, nk, lit_new)
    child_slots = np.array([[0, 1, 4, 3], [1, 2, 5, 4], [3, 4, 7, 6], [4, 5, 8, 7]])
    cb = grid_bits[:, child_slots].reshape(-1, 4)  # (4r, 4)
    cj0 = gj[:, child_slots[:, 0]].ravel()
    ck0 = gk[:, child_slots[:, 0]].ravel()
    _process(
        g, tr, np.repeat(t, 4), np.repeat(cell, 4), cj0, ck0, h, edge_tol_m, dark, bound,
        unresolved, cb, log,
    )  # fmt: skip


class _GapLog:
    """What one chunk's :func:`_process` found, to follow lit gaps narrower than
    the squares (:func:`_follow_gaps`): the lit lattice points it traced and
    the squares it took as wholly shadowed (those of level 0 in a dense array
    per (step, square), the smaller ones by key ``(((t n_cells + cell) kv + K)
    ku + J) levels + level``)."""

    def __init__(self, g: _Grid, n_steps: int) -> None:
        self.g = g
        self.levels = round(math.log2(g.scale)) + 1
        self.points: list[tuple[NDArray, ...]] = []
        self.squares: list[NDArray[np.int64]] = []
        self.n_sq = int(g.offsets[-1])
        self.full0 = np.zeros(n_steps * self.n_sq, dtype=bool)

    def key(self, t, cell, J, K, level):
        g = self.g
        return (((t * g.layout.n_cells + cell) * g.kv + K) * g.ku + J) * self.levels + level

    def square(self, key):
        """Steps, cells, lattice corners ``J``, ``K`` and sizes of squares by key."""
        g = self.g
        rest, level = np.divmod(key, self.levels)
        rest, J = np.divmod(rest, g.ku)
        rest, K = np.divmod(rest, g.kv)
        t, cell = np.divmod(rest, g.layout.n_cells)
        return t, cell, J, K, g.scale >> level

    def square0(self, t, cell, J0, K0):
        """Flat (step, square) index of the level-0 squares at ``J0``, ``K0``."""
        g = self.g
        j, k = J0 // g.scale, K0 // g.scale
        return t * self.n_sq + g.offsets[cell] + k * g.shapes[cell, 1] + j

    def lit(self, t, cell, J, K, lit) -> None:
        i = np.flatnonzero(lit)
        if i.size:
            self.points.append((t[i], cell[i], J[i], K[i]))

    def dark(self, t, cell, J0, K0, size: int) -> None:
        if size == self.g.scale:
            self.full0[self.square0(t, cell, J0, K0)] = True
        elif size > 1:  # a finest square has no lattice point on its sides
            level = round(math.log2(self.g.scale / size))
            self.squares.append(self.key(t, cell, J0, K0, level))

    def take(self):
        """The lit points and the dark squares' keys recorded since the last call."""
        pts = [np.concatenate(c) for c in zip(*self.points, strict=True)] if self.points else None
        sq = np.concatenate(self.squares) if self.squares else np.zeros(0, dtype=np.int64)
        self.points, self.squares = [], []
        return pts, np.unique(sq)


def _follow_gaps(g, tr, log: _GapLog, edge_tol_m, dark, bound, unresolved) -> None:
    """Squares taken wholly shadowed whose side holds a lit lattice point are
    split after all, repeatedly, so that a lit gap narrower than the squares is
    followed from where it was seen (the narrow end of a gap between two
    shadows, which no corner of its squares sees).

    Each round checks the new lit points against every square still taken
    shadowed, and the earlier lit points against the squares new in the round
    before (the children of a split square can hold an earlier point on a side)."""
    nc = g.layout.n_cells
    dark_keys = _KeySet()  # the small squares still taken shadowed
    old_keys = _KeySet()  # the small squares beside earlier lit points
    while True:
        pts, new_sq = log.take()
        top, keys = _side_squares(g, log, pts)
        top = top[log.full0[top]]  # level-0 squares taken shadowed
        log.full0[top] = False
        dark_keys.add(new_sq)
        hit = np.union1d(keys[dark_keys.has(keys)], new_sq[old_keys.has(new_sq)])
        old_keys.add(keys)
        if hit.size == 0 and top.size == 0:
            return
        dark_keys.drop(hit)
        old_keys.drop(hit)
        st, sc, J, K, size = log.square(hit)
        t0, sq0 = np.divmod(top, log.n_sq)
        c0 = g.sq_cell[sq0]
        st, sc = np.concatenate([st, t0]), np.concatenate([sc, c0])
        J = np.concatenate([J, g.sq_j[sq0] * g.scale])
        K = np.concatenate([K, g.sq_k[sq0] * g.scale])
        ss = np.concatenate([size, np.full(top.size, g.scale)])
        w = g.du[sc] * g.dv[sc] * (ss * ss)
        dark -= np.bincount(st * nc + sc, weights=w, minlength=len(dark))
        for size in np.unique(ss):
            m = ss == size
            _split(g, tr, st[m], sc[m], J[m], K[m], int(size), np.zeros((m.sum(), 4), bool),
                   edge_tol_m, dark, bound, unresolved, log)  # fmt: skip


class _KeySet:
    """A set of int64 keys grown by sorted blocks (one per round of
    :func:`_follow_gaps`, the first large), with removal by mask."""

    def __init__(self) -> None:
        self.blocks: list[tuple[NDArray[np.int64], NDArray[np.bool_]]] = []

    def add(self, keys: NDArray[np.int64]) -> None:
        """Add distinct sorted ``keys`` (the blocks after the first are merged)."""
        if keys.size == 0:
            return
        if len(self.blocks) > 1:
            k, alive = self.blocks.pop()
            keys = np.union1d(k[alive], keys)
        self.blocks.append((keys, np.ones(keys.size, dtype=bool)))

    def _find(self, q: NDArray[np.int64]):
        for keys, alive in self.blocks:
            pos = np.minimum(np.searchsorted(keys, q), keys.size - 1)
            yield alive, pos, (keys[pos] == q) & alive[pos]

    def has(self, q: NDArray[np.int64]) -> NDArray[np.bool_]:
        out = np.zeros(q.size, dtype=bool)
        for _, _, found in self._find(q):
            out |= found
        return out

    def drop(self, q: NDArray[np.int64]) -> None:
        for alive, pos, found in self._find(q):
            alive[pos[found]] = False


def _side_squares(g: _Grid, log: _GapLog, pts) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """The squares, of every level from 2 lattice units up, that lit points
    ``pts`` (t, cell, J, K) lie on a side of (inside it, not at a corner): the
    level-0 ones as flat (step, square) indices, the others as keys
    (:meth:`_GapLog.key`), each distinct."""
    if pts is None:
        return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
    t, cell, J, K = pts
    top, out = [], []
    size, level = g.scale, 0
    while size > 1:
        on_row = (K % size == 0) & (J % size != 0)
        on_col = (J % size == 0) & (K % size != 0)
        for row, back in ((True, 0), (True, size), (False, 0), (False, size)):
            # the squares on either side of the point's side
            i = np.flatnonzero(on_row if row else on_col)
            if row:
                j0, k0 = J[i] - J[i] % size, K[i] - back
            else:
                j0, k0 = J[i] - back, K[i] - K[i] % size
            inside = (
                (j0 >= 0) & (k0 >= 0) & (j0 + size <= g.nu[cell[i]]) & (k0 + size <= g.nv[cell[i]])
            )
            i, j0, k0 = i[inside], j0[inside], k0[inside]
            if level == 0:
                top.append(log.square0(t[i], cell[i], j0, k0))
            else:
                out.append(log.key(t[i], cell[i], j0, k0, level))
        size //= 2
        level += 1

    def distinct(parts):
        return np.unique(np.concatenate(parts)) if parts else np.zeros(0, dtype=np.int64)

    return distinct(top), distinct(out)


def sampled_lit_fraction(
    scene: ShadowScene,
    s: NDArray[np.float64],
    *,
    grid_mm: float = GRID_MM,
    edge_tol_mm: float = EDGE_TOL_MM,
    max_depth: int = MAX_DEPTH,
    chunk_steps: int = CHUNK_STEPS,
    backend: str = "auto",
    threads: int | None = None,
    progress: Callable[[int], None] | None = None,
    through_holes: bool = True,
) -> SampledLit:
    """Lit fractions converged to the exact area by adaptive sampling.

    Parameters
    ----------
    scene : ShadowScene
    s : (n_t, 3) float
        Unit sun vectors, body frame.
    grid_mm : float [mm]
        Initial grid spacing: shadows and lit gaps narrower than this can be
        missed (see the module docstring).
    edge_tol_mm : float [mm]
        Shadow-edge location tolerance.
    max_depth : int
        Halvings of squares with a shadow corner.
    chunk_steps : int
        Steps per chunk (results do not depend on it; memory does).
    backend, threads
        Ray backend and threads (:func:`lusee_geom.raytrace.make_occlusion_tracer`).
    progress : callable, optional
        Called with a step count as chunks complete.
    through_holes : bool
        Add the light through the holes of open parts as polygons
        (:mod:`lusee_geom.hole_light`; the grid's rays then see those parts
        closed). False: rays alone, which miss the light through holes narrower
        than the grid (about 4x faster on a million-triangle open assembly).

    Returns
    -------
    SampledLit

    Raises
    ------
    InputError
        Non-positive grid, tolerance or chunk size, or a negative depth.
    """
    for name, val in (("grid_mm", grid_mm), ("edge_tol_mm", edge_tol_mm)):
        if not (math.isfinite(val) and val > 0):
            raise InputError(f"expected a positive length in mm, got {val!r}", field=name)
    if int(max_depth) < 0 or int(max_depth) > 12:
        raise InputError(f"expected 0 to 12, got {max_depth!r}", field="max_depth")
    if int(chunk_steps) < 1:
        raise InputError(f"expected at least 1, got {chunk_steps!r}", field="chunk_steps")
    lay = scene.layout
    g = _Grid(scene, grid_mm, int(max_depth))
    n_t, nc = len(s), lay.n_cells
    cos_cell = s @ lay.normal.T  # (n_t, n_cells)
    lit = np.zeros((n_t, nc))
    err = np.zeros((n_t, nc))
    half_diag = 0.5 * np.hypot(lay.width_m / g.shapes[:, 1], lay.height_m / g.shapes[:, 0])
    cell_frames = _cell_frames(scene)
    scene.proxy_pieces  # noqa: B018  (built once here, not by the chunk threads)
    tracer: list = []  # the occlusion functions, made by the first chunk that needs rays
    fan_planes = []  # (plane, its hole fans) where light through holes is added
    if through_holes:
        for p, plane in enumerate(scene.planes):
            fans = scene.plane_hole_fans(p, crossing=True)
            if fans is not None:
                fan_planes.append((plane, fans, scene.plane_fan_order(p)))
    lock = threading.Lock()

    def chunk(first: int) -> tuple[int, int, int]:
        """Shade steps ``first, ...`` into ``lit`` and ``err`` (rows of their own):
        (steps, rays traced, squares unresolved)."""
        steps = np.arange(first, min(first + int(chunk_steps), n_t))
        n_sq = int(g.offsets[-1])
        keep = np.zeros((len(steps), n_sq), dtype=bool)
        any_on = False
        for p, plane in enumerate(scene.planes):
            c = s[steps] @ plane.normal
            on = c > COS_MIN
            if not on.any():
                continue
            any_on = True
            lit[np.ix_(steps[on], plane.cells)] = 1.0
            geoms, g_step, _ = _project_pieces(scene.proxy_pieces[p], plane, s, steps[on])
            margin0 = float(half_diag[plane.cells].max()) + _MARGIN_M
            if not geoms:
                continue
            r_pts, r_ptr, src = _packed_rings(np.concatenate(geoms))
            ts = np.concatenate(g_step)[src]
            rings, ring_step = (r_pts, r_ptr), ts - first
            ring_margin = margin0 + _MARGIN_M / (s[ts] @ plane.normal)
            _mark_candidates(
                plane, rings, np.asarray(ring_step, dtype=np.intp), np.asarray(ring_margin),
                g.offsets, cell_frames, g.shapes, keep, centred=True,
            )  # fmt: skip
        if not (any_on and keep.any()):
            return len(steps), 0, 0, 0
        with lock:
            if not tracer:
                tracer.extend(_tracers(scene, fan_planes, backend, threads))
        tr = _Tracer(tracer[0], s[steps], np.maximum(cos_cell[steps], COS_MIN), *tracer[1:])
        tt, fl = np.divmod(np.flatnonzero(keep), n_sq)
        cell, j, k = g.sq_cell[fl], g.sq_j[fl], g.sq_k[fl]
        # level-0 corners: each distinct one traced once (dense per-chunk lattice)
        n_c = int(g.c_offsets[-1])
        ids = g.sq_corners[fl] + (tt * n_c)[:, None]  # (n, 4) CCW, flat in (step, corner)
        state = np.zeros(len(steps) * n_c, dtype=bool)
        state[ids] = True  # needed corners, then their traced lit state
        need = np.flatnonzero(state)
        tn, cn = np.divmod(need, n_c)
        state[need] = tr.lit(tn, g.c_cell[cn], g.c_pts[cn])
        bits = state[ids]
        dark = np.zeros(len(steps) * nc)
        bound = np.zeros(len(steps) * nc)
        unresolved = [0]
        log = _GapLog(g, len(steps))
        _process(
            g, tr, tt, cell, j * g.scale, k * g.scale, g.scale, edge_tol_mm * 1e-3, dark,
            bound, unresolved, bits, log,
        )  # fmt: skip
        _follow_gaps(g, tr, log, edge_tol_mm * 1e-3, dark, bound, unresolved)
        area = lay.area_m2[None, :]
        lit[steps] -= dark.reshape(len(steps), nc) / area
        err[steps] = bound.reshape(len(steps), nc) / area
        n_pieces = 0
        for plane, fans, order in fan_planes:
            light, light_bound, n = _through_holes(
                tr, plane, fans, order, s[steps], edge_tol_mm * 1e-3
            )
            cells_area = lay.area_m2[plane.cells][None, :]
            lit[np.ix_(steps, plane.cells)] += light / cells_area
            err[np.ix_(steps, plane.cells)] += light_bound / cells_area
            n_pieces += n
        return len(steps), tr.rays, unresolved[0], n_pieces

    starts = range(0, n_t, int(chunk_steps))
    up = any(bool((s @ plane.normal > COS_MIN).any()) for plane in scene.planes)
    if up and len(starts) > 1:  # made here, to ask them how many chunks run at once
        tracer.extend(_tracers(scene, fan_planes, backend, threads))
    workers = _chunk_workers(tracer[0] if tracer else None)
    rays = squares_unresolved = pieces = 0
    with contextlib.ExitStack() as stack:
        if workers > 1:  # chunks in flight at once: one's bookkeeping, another's rays
            pool = stack.enter_context(
                ThreadPoolExecutor(max_workers=workers, thread_name_prefix="lusee-sampled")
            )
            done = pool.map(chunk, starts)
        else:
            done = map(chunk, starts)
        for n_steps, n_rays, n_unresolved, n_pieces in done:
            rays += n_rays
            squares_unresolved += n_unresolved
            pieces += n_pieces
            if progress is not None:
                progress(n_steps)
    lit = np.clip(lit, 0.0, 1.0)
    lit[cos_cell <= COS_MIN] = 0.0
    err[cos_cell <= COS_MIN] = 0.0
    return SampledLit(lit, err, rays, squares_unresolved, pieces)


#: Corner rays of a hole-light polygon or triangle start this fraction of the way
#: from each corner to its centroid (inside it, off its edges, the holes' rims).
#: The rays are float32 (about 6e-8 m at the deck's coordinates): at 1 % the
#: corners of the median polygon on the 1M-triangle open deck (3e-10 m2, a sliver
#: some 10 um across) were within that of a rim, and twice as many polygons came
#: out crossed (31.9 k against 15.7 k over the day; the triangles refined for them
#: 3.6e-4 against 0.6e-4 m2), for the same largest error.
_CORNER_INSET = 0.05
#: Hole-light polygons smaller than this [m2] are counted half lit without a ray,
#: the other half in the error bound (on the 1M-triangle open deck: about half of
#: the polygons, at most 2e-5 of a cell per step in all).
_TINY_PIECE_M2 = 1e-10
#: Hole-light polygons smaller than this [m2] (and not tiny) are lit or not as
#: the ray from their centroid finds, their whole area in the error bound (on the
#: 1M-triangle open deck: 84 % of the polygons, 1.1 % of their area; their
#: corner rays found 0.9 % of all polygons crossed by a shadow edge).
_SMALL_PIECE_M2 = 1e-9
#: Halvings of a hole-light polygon's triangles whose rays disagree.
_PIECE_DEPTH = 4


class _FanOrder:
    """The closing triangles of one plane (``mesh``) in the order a ray meets them,
    to credit each point of light through holes to one polygon only.

    A point of light through holes is in the polygon of every pair of closing
    triangles, facing the sun and away from it, of one body that its line to
    the sun crosses: with holes of two parts in line, or a part crossed four
    times, it is in several. It is credited to the pair whose back triangle is
    the first closing triangle the ray from the point meets and whose front
    triangle is the second.
    """

    def __init__(self, mesh: trimesh.Trimesh) -> None:
        self.mesh = mesh
        tri = np.asarray(mesh.vertices)[np.asarray(mesh.faces)]
        self.v0 = tri[:, 0]
        self.normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        self.lock = threading.Lock()  # trimesh's ray queries, one at a time

    @classmethod
    def of(cls, plane, fans: HoleFans) -> _FanOrder:
        """The hole fans of a plane (:class:`lusee_geom.exact.HoleFans`) as a mesh [m]."""
        v = (
            plane.origin
            + fans.x2d[..., :1] * plane.e1
            + fans.x2d[..., 1:] * plane.e2
            + fans.d[..., None] * plane.normal
        ).reshape(-1, 3)
        return cls(trimesh.Trimesh(v, np.arange(len(v)).reshape(-1, 3), process=False))

    def first_two(
        self, o: NDArray[np.float64], d: NDArray[np.float64]
    ) -> tuple[NDArray[np.intp], NDArray[np.intp]]:
        """The first and second triangles (-1: none) rays ``o + t d`` (n, 3) meet."""
        o = np.asarray(o, dtype=float)
        d = np.asarray(d, dtype=float)
        second = np.full(len(o), -1, dtype=np.intp)
        with self.lock:
            first = np.asarray(self.mesh.ray.intersects_first(o, d), dtype=np.intp)
            hit = np.flatnonzero(first >= 0)
            if hit.size:
                n = self.normal[first[hit]]
                dn = np.einsum("ij,ij->i", d[hit], n)
                num = np.einsum("ij,ij->i", self.v0[first[hit]] - o[hit], n)
                dist = np.where(dn != 0.0, num / np.where(dn != 0.0, dn, 1.0), 0.0)
                todo = hit
                for past in _PAST_HIT_M:  # farther where the ray meets the first again
                    beyond = o[todo] + (dist + past)[:, None] * d[todo]
                    second[todo] = self.mesh.ray.intersects_first(beyond, d[todo])
                    again = second[todo] == first[todo]
                    second[todo[again]] = -1
                    todo, dist = todo[again], dist[again]
                    if todo.size == 0:
                        break
        return first, second

    def credited(self, tr: _Tracer, t, cell, pts, front, back) -> NDArray[np.bool_]:
        """Whether the light at points ``pts`` (n, 3) of cells ``cell`` at chunk
        steps ``t`` is credited to the pairs ``front``, ``back`` (n,)."""
        if len(pts) == 0:
            return np.zeros(0, dtype=bool)
        o, d = tr._rays(t, cell, pts)
        first, second = self.first_two(o, d)
        return (first == back) & (second == front)


#: A ray's second closing triangle is looked for from this far past its first [m],
#: then farther where it meets the first again (float32 rays grazing a triangle).
_PAST_HIT_M = (1e-7, 1e-5, 1e-3)


def _tracers(scene: ShadowScene, fan_planes, backend: str, threads: int | None) -> tuple:
    """The occlusion function of the assembly, then (as :class:`_Tracer` takes
    them) the closers and cell masks of the planes ``fan_planes`` (plane, fans,
    :class:`_FanOrder`): one scene with each plane's hole fans as a layer where
    Embree's ray masks serve (one ray where there were two: about 20 % of the
    rays of lit points on the 1M-triangle open deck), else a tracer per plane."""
    from lusee_geom.raytrace import make_layered_tracer, make_occlusion_tracer

    nc = scene.layout.n_cells
    if fan_planes:
        layered = make_layered_tracer(
            scene.ray_mesh, tuple(order.mesh for _, _, order in fan_planes), backend, threads
        )
        if layered is not None:
            masks = np.ones(nc, dtype=np.uint32)  # bit 0: the assembly; bit k + 1: layer k
            for k, (plane, _, _) in enumerate(fan_planes):
                masks[plane.cells] |= np.uint32(2 << k)
            return layered, (), masks
    closers = []
    for plane, _, order in fan_planes:
        mask = np.zeros(nc, dtype=bool)
        mask[plane.cells] = True
        closers.append((mask, make_occlusion_tracer(order.mesh, backend=backend, threads=threads)))
    return make_occlusion_tracer(scene.ray_mesh, backend=backend, threads=threads), closers, None


def _through_holes(
    tr: _Tracer, plane, fans, order: _FanOrder, s_chunk: NDArray[np.float64], edge_tol_m: float
):
    """Light through the holes of ``fans``' parts on the cells of ``plane`` at a
    chunk's steps (sun vectors ``s_chunk`` (n, 3)): area lit and its error bound,
    each (n, k) [m2] for the plane's k cells, and the polygons found.

    Each polygon of :func:`lusee_geom.hole_light.hole_pieces` is lit as the ray
    from its centroid finds (against the assembly as it is) when the rays from
    just inside its corners agree. Otherwise (another part's shadow edge, or a
    second pair of holes, crosses it) it is cut by one straight edge where it
    can be (:func:`_edge_polygons`); else the polygon shrunk to its inset corners
    is cut into the triangles of a fan from its first corner, each treated the
    same way and split in four at its edges' midpoints while its rays disagree,
    down to :data:`_PIECE_DEPTH` halvings, where a triangle still crossed keeps
    its centroid's answer and puts its area in the bound (with the rim band
    between the polygon and its shrunk copy, which is taken lit as that is).
    Light is credited only to the pair whose triangles are the
    first two closing triangles the centroid's ray meets (:class:`_FanOrder`).
    Polygons under :data:`_TINY_PIECE_M2` count half lit, half in the bound;
    those under :data:`_SMALL_PIECE_M2` are lit as their centroid's ray finds
    (not credited), their whole area in the bound.
    """
    from lusee_geom.hole_light import hole_pieces

    k = len(plane.cells)
    light = np.zeros((len(s_chunk), k))
    bound = np.zeros((len(s_chunk), k))
    on = np.flatnonzero(s_chunk @ plane.normal > COS_MIN)
    if on.size == 0:
        return light, bound, 0
    pc = hole_pieces(fans, plane, s_chunk[on], small_m2=_TINY_PIECE_M2)
    light[on] += 0.5 * pc.small_area
    bound[on] += 0.5 * pc.small_area
    n_found = len(pc.area)
    if n_found == 0:
        return light, bound, 0

    def add(into, i, w) -> None:
        """Areas ``w`` of polygons ``i`` into ``into`` (n, k), by step and cell."""
        into += np.bincount(flat[i], weights=w, minlength=into.size).reshape(into.shape)

    def points(xy: NDArray[np.float64]) -> NDArray[np.float64]:
        return plane.origin + xy[:, :1] * plane.e1 + xy[:, 1:] * plane.e2

    # the polygon first: its centroid (all a small one gets), then just inside its corners
    flat = on[pc.step] * k + pc.cell  # (step, cell of the plane), flat
    t, cell = on[pc.step], plane.cells[pc.cell]
    centre = points(pc.centroid)
    lit_c = tr.lit_as_is(t, cell, centre)
    small = pc.area < _SMALL_PIECE_M2
    i = np.flatnonzero(small)
    add(light, i, np.where(lit_c[i], pc.area[i], 0.0))
    add(bound, i, pc.area[i])
    big = np.flatnonzero(~small)
    keep = {f.name: getattr(pc, f.name)[big] for f in fields(pc) if f.name != "small_area"}
    pc = replace(pc, **keep)
    flat, t, cell, centre, lit_c = flat[big], t[big], cell[big], centre[big], lit_c[big]
    m = len(big)
    rows, cols = np.nonzero(np.arange(pc.corners.shape[1])[None, :] < pc.n_corners[:, None])
    q = pc.corners[rows, cols]
    q = q + _CORNER_INSET * (pc.centroid[rows] - q)
    lit_q = tr.lit_as_is(t[rows], cell[rows], points(q))
    q_all = np.zeros(pc.corners.shape)
    q_all[rows, cols] = q
    crossed = np.bincount(rows, weights=lit_q != lit_c[rows], minlength=m) > 0
    whole = np.flatnonzero(~crossed & lit_c)
    whole = whole[order.credited(tr, t[whole], cell[whole], centre[whole], pc.front[whole],
                                 pc.back[whole])]  # fmt: skip
    add(light, whole, pc.area[whole])
    # the polygons crossed by one straight shadow edge, located as the grid's are
    split = np.flatnonzero(crossed)
    state = np.zeros(pc.corners.shape[:2], dtype=bool)
    state[rows, cols] = lit_q
    edge = _edge_polygons(
        tr, t[split], cell[split], pc.corners[split], pc.n_corners[split], q_all[split],
        state[split], pc.centroid[split], lit_c[split], edge_tol_m, points,
    )  # fmt: skip
    ok, lit_part, lit_centre, edge_bound = edge
    if ok.any():
        done = split[ok]
        got = order.credited(tr, t[done], cell[done], points(lit_centre[ok]), pc.front[done],
                             pc.back[done]) & (lit_part[ok] > 0.0)  # fmt: skip
        add(light, done, np.where(got, lit_part[ok], 0.0))
        add(bound, done, edge_bound[ok])
    # the others: the triangles of a fan of the polygon shrunk to its inset corners,
    # refined (so that no ray grazes the polygon's own edges, the holes' rims); the
    # rim's band between the two is taken lit as the shrunk polygon is, and bounded
    split = split[~ok]
    rows, cols = np.nonzero(
        np.arange(1, pc.corners.shape[1] - 1)[None, :] < pc.n_corners[split, None] - 1
    )
    src = split[rows]
    tri = np.stack([q_all[src, 0], q_all[src, cols + 1], q_all[src, cols + 2]], axis=1)
    lit_area, open_area = _lit_triangles(
        tr, plane, t[src], cell[src], tri, order, pc.front[src], pc.back[src]
    )
    grow = 1.0 / (1.0 - _CORNER_INSET) ** 2  # the polygon's area over the shrunk one's
    add(light, src, grow * lit_area)
    add(bound, src, grow * open_area)
    add(bound, split, (1.0 - 1.0 / grow) * pc.area[split])
    return light, bound, n_found


#: Where along the chord of a hole-light polygon's shadow edge its straightness is
#: checked (fractions of the chord from its first crossing).
_CHORD_PROBES = (0.25, 0.5, 0.75)


def _edge_polygons(tr: _Tracer, t, cell, poly, n, inset, state, centre, lit_centre, edge_tol_m,
                   points):  # fmt: skip
    """Light through holes in convex polygons ``poly`` (m, k, 2) [m] (``n`` (m,)
    corners, plane coordinates) of cells ``cell`` at chunk steps ``t`` that one
    straight shadow edge crosses, located as the grid's edge squares are
    (:func:`_process`).

    ``inset`` (m, k, 2): the points just inside the corners whose lit states
    are ``state`` (m, k); ``centre`` (m, 2), ``lit_centre`` (m,): the centroid
    and its state; ``points`` maps plane coordinates (n, 2) to body points.
    A polygon whose inset corners change state on exactly two sides gets the
    two crossings bisected to ``edge_tol_m`` (as for the grid's squares, a side
    crossed twice, by a notch in and out of it, is not seen); it is accepted
    when every corner and the centroid farther than ``edge_tol_m`` from the
    chord lie on the side their states say and the rays ``edge_tol_m`` to
    either side of the chord at :data:`_CHORD_PROBES` agree. Returns, per
    polygon: accepted (m,) bool, the area on the chord's lit side (m,) [m2],
    that part's centroid (m, 2), and the bound
    ``2 edge_tol d`` (``d`` the polygon's box diagonal) (m,) [m2].
    """
    from lusee_geom.hole_light import _area_centroid, _clip_polygons

    m, k = state.shape
    ok = np.zeros(m, dtype=bool)
    lit_area = np.zeros(m)
    lit_cen = np.zeros((m, 2))
    bnd = np.zeros(m)
    idx = np.arange(k)
    valid = idx[None, :] < n[:, None]
    nxt = np.where(idx[None, :] + 1 < n[:, None], idx[None, :] + 1, 0)
    change = valid & (state != np.take_along_axis(state, nxt, axis=1))
    cand = np.flatnonzero(change.sum(axis=1) == 2)
    if cand.size == 0:
        return ok, lit_area, lit_cen, bnd
    sides = np.nonzero(change[cand])[1].reshape(-1, 2)  # the two sides, per polygon
    rr = cand[:, None]
    a, b = inset[rr, sides], inset[rr, nxt[rr, sides]]  # (c, 2, 2)
    lit_a = state[rr, sides]
    tt, cc = np.repeat(t[cand], 2), np.repeat(cell[cand], 2)

    longest = float(np.linalg.norm(b - a, axis=-1).max())
    a, b = a.reshape(-1, 2), b.reshape(-1, 2)
    frac = tr.crossings(
        tt, cc, points(a), points(b), lit_a.ravel(), _rounds(longest, edge_tol_m), as_is=True
    )
    cross = (a + frac[:, None] * (b - a)).reshape(-1, 2, 2)
    p1, p2 = cross[:, 0], cross[:, 1]
    d = p2 - p1
    length = np.linalg.norm(d, axis=1)
    nrm = np.stack([-d[:, 1], d[:, 0]], axis=1) / np.maximum(length, 1e-300)[:, None]
    off = np.einsum("cij,cj->ci", inset[cand] - p1[:, None], nrm)
    st, va = state[cand], valid[cand]
    far = np.argmax(np.where(st & va, np.abs(off), -1.0), axis=1)
    side = np.sign(off[np.arange(len(cand)), far])  # the lit side of the chord
    want = np.where(st, side[:, None], -side[:, None])
    agree = (~va | (np.abs(off) <= edge_tol_m) | (np.sign(off) == want)).all(axis=1)
    off_c = np.einsum("cj,cj->c", centre[cand] - p1, nrm)
    want_c = np.where(lit_centre[cand], side, -side)
    agree &= (np.abs(off_c) <= edge_tol_m) | (np.sign(off_c) == want_c)
    # straightness: rays edge_tol_m to either side of the chord at _CHORD_PROBES
    c = len(cand)
    lit_side = np.ones(c, dtype=bool)
    for f in _CHORD_PROBES:
        at = p1 + f * d
        probe = np.concatenate([at + (side * edge_tol_m)[:, None] * nrm,
                                at - (side * edge_tol_m)[:, None] * nrm])  # fmt: skip
        two = np.concatenate([cand, cand])
        lit_p = tr.lit_as_is(t[two], cell[two], points(probe))
        lit_side &= lit_p[:c] & ~lit_p[c:]
    ok[cand] = agree & lit_side & (length > 0) & (side != 0)
    # the lit part: the polygon to the left of the chord directed with the lit side left
    left = (side > 0)[:, None]
    la, lb = np.where(left, p1, p2), np.where(left, p2, p1)
    clipped, n_clip = _clip_polygons(poly[cand], n[cand], la, lb)
    area, cen = _area_centroid(clipped, n_clip)
    lit_area[cand] = np.maximum(area, 0.0)
    lit_cen[cand] = cen
    pv = poly[cand]
    big_v = np.where(va[..., None], pv, np.nan)
    ext = np.nanmax(big_v, axis=1) - np.nanmin(big_v, axis=1)
    bnd[cand] = 2.0 * edge_tol_m * np.hypot(ext[:, 0], ext[:, 1])
    return ok, lit_area, lit_cen, bnd


def _lit_triangles(
    tr: _Tracer, plane, t, cell, tri, order: _FanOrder, front, back
) -> tuple[NDArray, NDArray]:
    """Lit area and unresolved area [m2] of plane triangles ``tri`` (n, 3, 2) of
    cells ``cell`` at chunk steps ``t``, in the polygons of closing-triangle pairs
    ``front``, ``back`` (n,) (see :func:`_through_holes`)."""
    n = len(tri)
    lit_area = np.zeros(n)
    open_area = np.zeros(n)
    owner = np.arange(n)
    for depth in range(_PIECE_DEPTH + 1):
        if len(tri) == 0:
            break
        e1, e2 = tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]
        area = 0.5 * np.abs(e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0])
        cen = tri.mean(axis=1)
        pts = np.concatenate([cen[:, None], tri + _CORNER_INSET * (cen[:, None] - tri)], axis=1)
        xy = pts.reshape(-1, 2)
        p3 = plane.origin + xy[:, :1] * plane.e1 + xy[:, 1:] * plane.e2
        lit = tr.lit_as_is(np.repeat(t, 4), np.repeat(cell, 4), p3).reshape(-1, 4)
        agree = (lit == lit[:, :1]).all(axis=1)
        last = depth == _PIECE_DEPTH
        done = agree | last
        take = np.flatnonzero(done & lit[:, 0])
        take = take[order.credited(tr, t[take], cell[take], p3[4 * take], front[owner[take]],
                                   back[owner[take]])]  # fmt: skip
        np.add.at(lit_area, owner[take], area[take])
        if last:
            np.add.at(open_area, owner[~agree], area[~agree])
            break
        split = np.flatnonzero(~agree)
        a, b, c = tri[split, 0], tri[split, 1], tri[split, 2]
        ab, bc, ca = 0.5 * (a + b), 0.5 * (b + c), 0.5 * (c + a)
        tri = np.stack(
            [np.stack(q, axis=1) for q in ((a, ab, ca), (ab, b, bc), (ca, bc, c), (ab, bc, ca))],
            axis=1,
        ).reshape(-1, 3, 2)
        owner = np.repeat(owner[split], 4)
        t, cell = np.repeat(t[split], 4), np.repeat(cell[split], 4)
    return lit_area, open_area


def _chunk_workers(fn) -> int:
    """Chunks shaded at once with the tracer ``fn`` the chunks will use: its
    threads when its calls release the GIL
    (:func:`lusee_geom.raytrace.make_occlusion_tracer`, ``concurrent``), else 1
    (also for None: no tracer made ahead, for one chunk or with the sun never up)."""
    return fn.threads if fn is not None and fn.concurrent else 1


def _cell_frames(scene: ShadowScene) -> tuple[NDArray[np.float64], ...]:
    """Per-cell (centre, u, v) in their plane's 2D coordinates, width and height [m]."""
    lay = scene.layout
    centre2d = np.empty((lay.n_cells, 2))
    u2d = np.empty((lay.n_cells, 2))
    v2d = np.empty((lay.n_cells, 2))
    for plane in scene.planes:
        e = np.stack([plane.e1, plane.e2])
        centre2d[plane.cells] = (lay.center_m[plane.cells] - plane.origin) @ e.T
        u2d[plane.cells] = lay.u[plane.cells] @ e.T
        v2d[plane.cells] = lay.v[plane.cells] @ e.T
    return centre2d, u2d, v2d, lay.width_m, lay.height_m
