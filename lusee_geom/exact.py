"""The ``exact`` method's fast engine: per-part routes, loops, one winding fill per cell.

Each part takes the cheapest route that is exact for it (chosen once per
scene, :attr:`lusee_geom.shading.ShadowScene.part_kinds`):

``convex``
    Verified convex (:func:`lusee_geom.silhouette.convex_hull_mesh`, open
    meshes included): its hull's silhouette loop.
``solid``
    Closed and oriented (watertight, or closed again where only zero-area
    sliver faces are missing: :func:`lusee_geom.shading._closed_solid`):
    silhouette loops of the closed surface; multi-body parts need no split
    (the loops of every body add).
``open``
    Anything else (faces missing, non-manifold or inconsistently wound), shaded
    as it is: light through a hole passes. Its candidate edges
    (:func:`lusee_geom.silhouette.open_surface`: fold and boundary edges, not
    the edges inside flat regions) enter the loops as often as the faces
    projected over them say, so the loops' winding number is the number of
    triangles over a point. The cost is set by the silhouette and the
    boundary, as for a solid, not by the triangle count.

A part that crosses a cell plane is trimmed there first: manifold3d for
closed ones, the convex clip of :func:`lusee_geom.shadow_geometry._clip_convex`
for convex ones (as the reference engine does), and :func:`_trim_triangles` for
open ones (each crossing triangle cut along the plane, the cut points shared
between neighbours).

Per chunk of steps (:data:`EXACT_CHUNK_STEPS`, fewer when the silhouette
candidates are many: :data:`EXACT_CHUNK_ELEMENTS`), every route yields
oriented loops in the plane (positive winding inside); per (step, cell) the
loops whose bounding box meets the cell are filled with
``FillRule.Positive`` and intersected with the cell (manifold3d
``CrossSection``). Memory per chunk is bounded; no per-triangle geometry is
kept for the day.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import shapely
from numpy.typing import NDArray

from lusee_geom.shadow_geometry import (
    CLIP_HEIGHT_M,
    COS_MIN,
    PLANE_TOL_M,
    _clip_convex,
    _manifold,
    _Piece,
    _Plane,
    _project_pieces,
    _trim_solid,
)
from lusee_geom.silhouette import (
    ClosedSurface,
    chain_loops,
    closed_surface,
    is_closed_oriented,
    open_surface,
    silhouette_edges,
)

if TYPE_CHECKING:
    from lusee_geom.shading import ShadowScene

__all__ = ["EXACT_CHUNK_ELEMENTS", "EXACT_CHUNK_STEPS", "PlaneGeometry", "exact_lit_fraction"]

#: Steps shaded together by the fast exact engine.
EXACT_CHUNK_STEPS = 64
#: ... and at most this many (candidate edge or triangle) x step elements per chunk
#: (bounds the chunk's memory to a few hundred MB).
EXACT_CHUNK_ELEMENTS = 1 << 24


@dataclass
class PlaneGeometry:
    """The occluders of one plane, by route.

    Attributes
    ----------
    surface : ClosedSurface or None
        All surfaces in front of the plane (convex hulls, solids, trimmed
        solids and open parts' triangles), merged.
    pieces : list of _Piece
        Convex pieces clipped by the plane (convex parts that cross it).
    fans : HoleFans or None
        The fans that closed open parts for :attr:`surface`, to subtract.
    """

    surface: ClosedSurface | None
    pieces: list[_Piece]
    fans: HoleFans | None = None


@dataclass
class HoleFans:
    """The triangles that close the holes of open parts, in one plane's coordinates.

    An open part wholly in front of the plane whose holes close by fans
    (:func:`lusee_geom.silhouette.hole_fans`) is shaded as the closed surface
    (its silhouette loops twice, in :attr:`PlaneGeometry.surface`: winding
    number the number of its faces over a point) less its fans: each projected
    fan triangle, clockwise, takes one off the winding number, which is then
    the number of the part's own triangles over a point. Along
    the line from a point of the plane to the sun the closed surface is entered
    (through a face turned away from the sun) as often as it is left (through
    one facing it), so light passes only where every crossing is a fan, with
    fans of both facings over the point: a fan triangle is subtracted at a step
    only where its projected bounding box meets one of a fan of the same body
    facing the other way (:func:`_fan_loops`). Elsewhere the winding stays
    positive with or without it.

    Attributes
    ----------
    x2d : (n, 3, 2) float [m]
        In-plane coordinates of the fan triangles' vertices.
    d : (n, 3) float [m]
        Their heights above the plane.
    normal : (n, 3) float
        Unit normals as the closed surface orients them.
    body : (n,) int
        The closed body of each.
    """

    x2d: NDArray[np.float64]
    d: NDArray[np.float64]
    normal: NDArray[np.float64]
    body: NDArray[np.int64]


def plane_geometry(scene: ShadowScene, p: int) -> PlaneGeometry:
    """Build the routes of every part for plane ``p`` of ``scene``."""
    plane = scene.planes[p]
    surfaces: list[ClosedSurface] = []
    pieces: list[_Piece] = []
    args = (plane.origin, plane.normal, plane.e1, plane.e2)

    def triangles(k: int, v: NDArray[np.float64], f: NDArray[np.int64]) -> None:
        d = (v - plane.origin) @ plane.normal
        f = f[d[f].max(axis=1) > CLIP_HEIGHT_M]  # rising above the lift: they can cast
        v2, f2 = _trim_triangles(v, f, d)  # standing on the plane casts from the foot
        if len(f2):
            surfaces.append(open_surface(v2, f2, *args))

    fans: list[tuple[NDArray[np.float64], NDArray[np.float64]]] = []
    for k in range(len(scene.meshes)):
        for kind, body in scene.part_components(k):
            v = np.asarray(body.vertices, dtype=float)
            f = np.asarray(body.faces, dtype=np.int64)
            d = (v - plane.origin) @ plane.normal
            if d.max() <= CLIP_HEIGHT_M:
                continue
            if kind == "open":
                closed = _closing_fans(scene, body, d)
                if closed is None:
                    triangles(k, v, f)
                else:
                    cv = np.asarray(closed[0].vertices, dtype=float)
                    cf = np.asarray(closed[0].faces, dtype=np.int64)
                    surfaces.append(closed_surface(cv, cf, *args, layers=2))
                    fans.append((cv, cf[closed[1] :]))
                continue
            if d.min() > CLIP_HEIGHT_M:
                surfaces.append(closed_surface(v, f, *args))
            elif kind == "convex":
                got = _clip_convex(v, np.asarray(body.edges_unique), plane)
                if got is not None:
                    pieces.append(_Piece(k, *got))
            else:
                solid = _manifold(body)
                trimmed = None if solid is None else _trim_solid(solid, plane)
                if trimmed is not None:
                    g = trimmed.to_mesh()
                    tv = np.asarray(g.vert_properties[:, :3], dtype=float)
                    tf = np.asarray(g.tri_verts, dtype=np.int64)
                    if is_closed_oriented(tf, len(tv)):
                        surfaces.append(closed_surface(tv, tf, *args))
                        continue
                if solid is None or trimmed is not None:
                    triangles(k, v, f)  # manifold3d refused it: shaded as open
    return PlaneGeometry(ClosedSurface.concatenate(surfaces), pieces, _hole_fans(fans, plane))


def _closing_fans(scene: ShadowScene, body, d: NDArray[np.float64]):
    """The hole fans (:meth:`ShadowScene.hole_fans`) of an open body whose vertices
    are at heights ``d`` [m] above a plane, when it is shaded as its closed
    surface less its fans there (wholly in front of the plane); else None."""
    return scene.hole_fans(body) if d.min() >= -PLANE_TOL_M else None


def plane_hole_fans(scene: ShadowScene, p: int, crossing: bool = False) -> HoleFans | None:
    """The hole fans of :func:`plane_geometry` (``.fans``) alone, without the
    silhouettes and pieces: the fans of the open bodies that cast on plane ``p``
    and are shaded there as closed surfaces less their fans.

    ``crossing``: instead, for the ``sampled`` method's light through holes
    (:mod:`lusee_geom.hole_light`), the triangles that close each open body's
    holes inside them (:meth:`ShadowScene.hole_triangles`), also of bodies that
    cross the plane (which :func:`plane_geometry` shades triangle by triangle),
    clipped to the front of the plane.
    """
    plane = scene.planes[p]
    fans: list[tuple[NDArray[np.float64], NDArray[np.int64]]] = []
    for k in range(len(scene.meshes)):
        for kind, body in scene.part_components(k):
            if kind != "open":
                continue
            d = (np.asarray(body.vertices, dtype=float) - plane.origin) @ plane.normal
            if d.max() <= CLIP_HEIGHT_M:
                continue
            if crossing:  # triangles inside the holes, their parts in front of the plane
                tris = scene.hole_triangles(body)
                if tris is not None:
                    fans.append(_front_triangles(tris[0][tris[1]], plane))
                continue
            closed = _closing_fans(scene, body, d)
            if closed is not None:
                cf = np.asarray(closed[0].faces, dtype=np.int64)[closed[1] :]
                fans.append((np.asarray(closed[0].vertices, dtype=float), cf))
    return _hole_fans(fans, plane)


def _front_triangles(tri: NDArray[np.float64], plane) -> tuple[NDArray, NDArray]:
    """The parts of triangles ``tri`` (n, 3, 3) [m] in front of ``plane`` (height
    ``>= 0``), as a triangle soup (vertices, faces), each triangle's orientation
    kept: a triangle wholly in front as it is, one crossing the plane clipped to a
    triangle or a quadrilateral (two triangles)."""
    d = (tri - plane.origin) @ plane.normal  # (n, 3)
    front = d >= -PLANE_TOL_M
    whole = tri[front.all(axis=1)]
    out = [whole]
    for k in np.flatnonzero(front.any(axis=1) & ~front.all(axis=1)):
        poly = []
        for i in range(3):
            j = (i + 1) % 3
            a, b, da, db = tri[k, i], tri[k, j], d[k, i], d[k, j]
            if da >= -PLANE_TOL_M:
                poly.append(a)
            if (da >= -PLANE_TOL_M) != (db >= -PLANE_TOL_M):
                poly.append(a + (b - a) * (da / (da - db)))
        out += [np.array([poly[0], poly[m], poly[m + 1]])[None] for m in range(1, len(poly) - 1)]
    soup = np.concatenate(out).reshape(-1, 3, 3)
    return soup.reshape(-1, 3), np.arange(3 * len(soup), dtype=np.int64).reshape(-1, 3)


def _trim_triangles(
    v: NDArray[np.float64], f: NDArray[np.int64], d: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    """The triangles' part in front of a plane (vertex heights ``d`` [m]).

    Triangles with no vertex below the plane (``d >= -PLANE_TOL_M``) are kept,
    those with none above it dropped, and the others cut along the plane into
    one or two triangles (in their own orientation). The crossing point of an
    edge is computed once per edge, from its lower-numbered vertex, and shared
    by the triangles on either side, so the cut surface keeps its connectivity.

    Returns
    -------
    vertices : (V', 3) float [m]
        ``v`` followed by the crossing points.
    faces : (F', 3) int
    """
    below = d < -PLANE_TOL_M
    above = d > PLANE_TOL_M
    fb = below[f]
    keep = ~fb.any(axis=1)
    cut = np.flatnonzero(fb.any(axis=1) & above[f].any(axis=1))
    if cut.size == 0:
        return v, f[keep]
    new_v: list[NDArray[np.float64]] = []
    at: dict[tuple[int, int], int] = {}

    def crossing(a: int, b: int) -> int:
        lo, hi = (a, b) if a < b else (b, a)
        if (lo, hi) not in at:
            t = d[lo] / (d[lo] - d[hi])
            at[(lo, hi)] = len(v) + len(new_v)
            new_v.append(v[lo] + t * (v[hi] - v[lo]))
        return at[(lo, hi)]

    out = []
    for tri in f[cut].tolist():
        ring = []
        for j in range(3):
            a, b = tri[j], tri[(j + 1) % 3]
            if not below[a]:
                ring.append(a)
            if (above[a] and below[b]) or (below[a] and above[b]):
                ring.append(crossing(a, b))
        out.extend([ring[0], ring[i], ring[i + 1]] for i in range(1, len(ring) - 1))
    v2 = np.concatenate([v, np.asarray(new_v).reshape(-1, 3)])
    return v2, np.concatenate([f[keep], np.asarray(out, dtype=np.int64).reshape(-1, 3)])


def _hole_fans(fans, plane: _Plane) -> HoleFans | None:
    tris = [(v[f], j) for j, (v, f) in enumerate(fans) if len(f)]
    if not tris:
        return None
    t = np.concatenate([x for x, _ in tris])  # (n, 3, 3)
    rel = t - plane.origin
    normal = np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0])
    norm = np.linalg.norm(normal, axis=1)
    normal = normal / np.where(norm > 0, norm, 1.0)[:, None]
    return HoleFans(
        np.stack([rel @ plane.e1, rel @ plane.e2], axis=-1),
        rel @ plane.normal,
        normal,
        np.concatenate([np.full(len(x), j) for x, j in tris]),
    )


#: A fan triangle whose projected bounding box covers more than this many cells
#: of the overlap grid of :func:`_fan_loops` is subtracted without the test.
_FAN_GRID_MAX_CELLS = 16
#: The overlap grid's cell is this quantile of the fans' projected box sizes
#: (0.9: 2.7x less CPU than the median on open-1000000's every 90th step, fewer
#: fans left to pair with their whole body; the same lit fractions).
_FAN_GRID_QUANTILE = 0.9
#: At most this many (front, back) fan pairs are tested per chunk; past it every
#: fan of a shared grid cell is subtracted (the same shadow, more loops).
_FAN_PAIRS_MAX = 1 << 24


def _ranges(start: NDArray[np.intp], length: NDArray[np.intp]) -> NDArray[np.intp]:
    """``start[i] .. start[i] + length[i] - 1`` for every i, concatenated."""
    length = np.asarray(length, dtype=np.int64)
    return np.repeat(np.asarray(start, dtype=np.int64) - np.cumsum(length) + length, length) + (
        np.arange(int(length.sum()))
    )


def _triangles_overlap(a: NDArray[np.float64], b: NDArray[np.float64]) -> NDArray[np.bool_]:
    """Whether triangles ``a[i]`` and ``b[i]`` (each (n, 3, 2)) meet, touching
    included: their bounding boxes meet and no edge normal of either separates
    them (separating axes). Degenerate triangles count as meeting whenever no
    axis of the other separates them (conservative)."""
    out = (
        (a[:, :, 0].min(axis=1) <= b[:, :, 0].max(axis=1))
        & (b[:, :, 0].min(axis=1) <= a[:, :, 0].max(axis=1))
        & (a[:, :, 1].min(axis=1) <= b[:, :, 1].max(axis=1))
        & (b[:, :, 1].min(axis=1) <= a[:, :, 1].max(axis=1))
    )
    idx = np.flatnonzero(out)
    a, b = a[idx], b[idx]
    for which in (0, 1):
        for k in range(3):
            tri = a if which == 0 else b
            e = tri[:, (k + 1) % 3] - tri[:, k]
            nx, ny = -e[:, 1:2], e[:, 0:1]
            pa = a[:, :, 0] * nx + a[:, :, 1] * ny  # (m, 3)
            pb = b[:, :, 0] * nx + b[:, :, 1] * ny
            keep = (pa.max(axis=1) >= pb.min(axis=1)) & (pb.max(axis=1) >= pa.min(axis=1))
            idx, a, b = idx[keep], a[keep], b[keep]
    out[:] = False
    out[idx] = True
    return out


@dataclass
class _FanPairs:
    """Projected fans of one chunk that can let light through, and the pairs that do.

    Attributes
    ----------
    fi, ti : (m,) int
        Fan index and chunk step index of each candidate (facing the sun or
        away from it, over the cells' rectangle, in a body with fans of both
        facings there).
    front : (m,) bool
        Whether the candidate faces the sun.
    q : (m, 3, 2) float [m]
        Its projected triangle.
    a, b : (p,) int
        Candidate pairs of opposite facing in the same body whose projected
        triangles meet (indices into the candidates; a pair may repeat).
    forced : (m,) bool
        Candidates kept without a pair test (wide ones, and any past
        ``pairs_max``).
    overflow : bool
        Whether some pairs were past ``pairs_max`` (not all pairs are in ``a``, ``b``).
    """

    fi: NDArray[np.intp]
    ti: NDArray[np.intp]
    front: NDArray[np.bool_]
    q: NDArray[np.float64]
    a: NDArray[np.intp]
    b: NDArray[np.intp]
    forced: NDArray[np.bool_]
    overflow: bool = False


def _fan_pairs(
    fans: HoleFans,
    plane: _Plane,
    s,
    k1,
    k2,
    steps: NDArray[np.intp],
    pairs_max: int = _FAN_PAIRS_MAX,
) -> _FanPairs | None:
    """The fans of ``steps`` that can matter (see :class:`HoleFans`) and the pairs
    of them that meet: candidates by a grid over their bounding boxes, then the
    triangles themselves (:func:`_triangles_overlap`)."""
    lo_c = plane.bbox[:, :2].min(axis=0)
    hi_c = plane.bbox[:, 2:].max(axis=0)
    facing = fans.normal @ s[steps].T  # (n, T)
    px = fans.x2d[:, None, :, 0] - fans.d[:, None, :] * k1[steps][None, :, None]  # (n, T, 3)
    py = fans.x2d[:, None, :, 1] - fans.d[:, None, :] * k2[steps][None, :, None]
    lo_x, hi_x = px.min(axis=2), px.max(axis=2)
    lo_y, hi_y = py.min(axis=2), py.max(axis=2)
    cand = (
        (facing != 0.0) & (lo_x < hi_c[0]) & (hi_x > lo_c[0]) & (lo_y < hi_c[1]) & (hi_y > lo_c[1])
    )
    fi, ti = np.nonzero(cand)
    if fi.size == 0:
        return None
    front = facing[fi, ti] > 0.0
    group = ti.astype(np.int64) * (int(fans.body.max()) + 1) + fans.body[fi]
    # only groups with fans of both facings can let light through
    both = np.zeros(int(group.max()) + 1, dtype=np.int8)
    np.bitwise_or.at(both, group, np.where(front, 1, 2).astype(np.int8))
    keep = both[group] == 3
    fi, ti, front, group = fi[keep], ti[keep], front[keep], group[keep]
    if fi.size == 0:
        return None
    box = np.stack([lo_x[fi, ti], hi_x[fi, ti], lo_y[fi, ti], hi_y[fi, ti]])  # (4, m)
    q = np.stack([px[fi, ti], py[fi, ti]], axis=-1)  # (m, 3, 2)
    del px, py

    def meet(a: NDArray[np.intp], b: NDArray[np.intp]) -> NDArray[np.bool_]:
        """Whether entries ``a[i]`` and ``b[i]`` meet: boxes first, then triangles."""
        out = (
            (box[0, a] <= box[1, b])
            & (box[0, b] <= box[1, a])
            & (box[2, a] <= box[3, b])
            & (box[2, b] <= box[3, a])
        )
        at = np.flatnonzero(out)
        out[at] = _triangles_overlap(q[a[at]], q[b[at]])
        return out

    pa: list[NDArray[np.intp]] = []
    pb: list[NDArray[np.intp]] = []
    # the grid: cells about the 90th percentile box size, boxes clipped to the cells' rectangle
    x0 = np.clip(box[0], lo_c[0], hi_c[0]) - lo_c[0]
    x1 = np.clip(box[1], lo_c[0], hi_c[0]) - lo_c[0]
    y0 = np.clip(box[2], lo_c[1], hi_c[1]) - lo_c[1]
    y1 = np.clip(box[3], lo_c[1], hi_c[1]) - lo_c[1]
    size = np.maximum(x1 - x0, y1 - y0)
    g = max(float(np.quantile(size, _FAN_GRID_QUANTILE)), 1e-9 * float(np.max(hi_c - lo_c)), 1e-12)
    n_x = int(np.ceil(float(hi_c[0] - lo_c[0]) / g)) + 1
    n_y = int(np.ceil(float(hi_c[1] - lo_c[1]) / g)) + 1
    gx0, gx1 = (x0 // g).astype(np.int64), (x1 // g).astype(np.int64)
    gy0, gy1 = (y0 // g).astype(np.int64), (y1 // g).astype(np.int64)
    wx = gx1 - gx0 + 1
    n_cells = wx * (gy1 - gy0 + 1)
    wide = n_cells > _FAN_GRID_MAX_CELLS
    forced = wide.copy()
    overflow = False
    narrow = np.flatnonzero(~wide)
    if narrow.size:
        cnt = n_cells[narrow]
        rep = np.repeat(narrow, cnt)
        j = np.arange(int(cnt.sum())) - np.repeat(np.cumsum(cnt) - cnt, cnt)
        cx = gx0[rep] + j % wx[rep]
        cy = gy0[rep] + j // wx[rep]
        key = (group[rep] * n_y + cy) * n_x + cx
        # every (front, back) pair sharing a grid cell, tested exactly
        o = np.lexsort((~front[rep], key))  # by grid cell, its front fans first
        key_s, ent = key[o], rep[o]
        _, start, count = np.unique(key_s, return_index=True, return_counts=True)
        n_front = np.add.reduceat(front[ent].astype(np.int64), start)
        n_back = count - n_front
        kk = np.flatnonzero((n_front > 0) & (n_back > 0))
        n_pairs = n_front[kk] * n_back[kk]
        if int(n_pairs.sum()) > pairs_max:  # too many to test: take them all
            forced[ent[_ranges(start[kk], count[kk])]] = True
            overflow = True
        elif kk.size:
            nf, nb = n_front[kk], n_back[kk]
            a_pos = np.repeat(_ranges(start[kk], nf), np.repeat(nb, nf))
            b_pos = _ranges(np.repeat(start[kk] + nf, nf), np.repeat(nb, nf))
            a, b = ent[a_pos], ent[b_pos]
            hit = meet(a, b)
            pa.append(a[hit])
            pb.append(b[hit])
    wide_at = np.flatnonzero(wide)
    if wide_at.size:  # a wide fan against every fan of its group facing the other way
        og = np.argsort(group, kind="stable")
        gs = group[og]
        lo = np.searchsorted(gs, group[wide_at], "left")
        n = np.searchsorted(gs, group[wide_at], "right") - lo
        if int(n.sum()) > pairs_max:
            forced |= np.isin(group, group[wide_at])
            overflow = True
        else:
            a, b = np.repeat(wide_at, n), og[_ranges(lo, n)]
            opp = front[a] != front[b]
            a, b = a[opp], b[opp]
            hit = meet(a, b)
            pa.append(a[hit])
            pb.append(b[hit])
    empty = np.zeros(0, dtype=np.intp)
    return _FanPairs(
        fi, ti, front, q,
        np.concatenate(pa) if pa else empty, np.concatenate(pb) if pb else empty, forced, overflow,
    )  # fmt: skip


def _fan_loops(
    fans: HoleFans, plane: _Plane, s, k1, k2, steps: NDArray[np.intp], out: _Loops
) -> None:
    """Clockwise projected fan triangles at ``steps``, those that can matter (see
    :class:`HoleFans`): facing the sun or away from it, over the cells'
    bounding rectangle, and meeting a fan triangle of the same body facing the
    other way (:func:`_fan_pairs`)."""
    fp = _fan_pairs(fans, plane, s, k1, k2, steps)
    if fp is None:
        return
    take = fp.forced.copy()
    take[fp.a] = True
    take[fp.b] = True
    q, ti = fp.q[take], fp.ti[take]
    if len(q) == 0:
        return
    e1, e2 = q[:, 1] - q[:, 0], q[:, 2] - q[:, 0]
    ccw = e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0] > 0
    q = np.where(ccw[:, None, None], q[:, [0, 2, 1]], q)  # clockwise: winding -1
    out.add(q.reshape(-1, 2), np.arange(0, 3 * len(q) + 1, 3), steps[ti])


@dataclass
class _Loops:
    """Oriented loops of one chunk: loop ``j`` is ``pts[ptr[j]:ptr[j + 1]]`` at ``step[j]``."""

    pts: list[NDArray[np.float64]]
    ptr: list[NDArray[np.intp]]
    step: list[NDArray[np.intp]]

    def add(self, pts: NDArray[np.float64], ptr: NDArray[np.intp], step: NDArray[np.intp]):
        if len(step):
            off = sum(len(x) for x in self.pts)
            self.pts.append(pts)
            self.ptr.append(ptr[:-1] + off)
            self.step.append(step)


def _surface_loops(surf: ClosedSurface, s, k1, k2, steps: NDArray[np.intp], out: _Loops) -> None:
    """Projected silhouette loops of ``surf`` at ``steps``."""
    t, a, b = silhouette_edges(surf, s[steps])
    if len(t) == 0:
        return
    nv = surf.n_vertices
    seq, ptr = chain_loops(t * nv + a, t * nv + b)
    v, ts = a[seq], t[seq]
    lengths = np.diff(ptr)
    loop_t = ts[ptr[:-1]]
    ok = lengths >= 3  # shorter loops enclose no area
    if not ok.all():
        keep = np.repeat(ok, lengths)
        v, ts, lengths, loop_t = v[keep], ts[keep], lengths[ok], loop_t[ok]
    ptr = np.concatenate([[0], np.cumsum(lengths)])
    g = steps[ts]
    pts = surf.x2d[v] - surf.d[v, None] * np.stack([k1[g], k2[g]], axis=1)
    out.add(pts, ptr, steps[loop_t])


def _piece_loops(pieces, plane: _Plane, s, steps: NDArray[np.intp], out: _Loops) -> None:
    """Counter-clockwise hull loops of convex pieces at ``steps``."""
    geoms, g_step, _ = _project_pieces(pieces, plane, s, steps)
    if not geoms:
        return
    g = np.concatenate(geoms)
    st = np.concatenate(g_step)
    ok = (shapely.get_type_id(g) == 3) & (shapely.area(g) > 0)
    g, st = g[ok], st[ok]
    if len(g) == 0:
        return
    coords, idx = shapely.get_coordinates(shapely.get_exterior_ring(g), return_index=True)
    count = np.bincount(idx, minlength=len(g))
    keep = np.ones(len(coords), dtype=bool)
    keep[np.cumsum(count) - 1] = False  # each ring's closing point
    coords, idx = coords[keep], idx[keep]
    n = count - 1
    ptr = np.concatenate([[0], np.cumsum(n)])
    start = np.repeat(ptr[:-1], n)
    pos = np.arange(len(coords)) - start
    nxt = start + (pos + 1) % np.repeat(n, n)
    x, y = coords[:, 0], coords[:, 1]
    signed = np.bincount(idx, weights=x * y[nxt] - x[nxt] * y, minlength=len(g))
    cw = np.repeat(signed < 0, n)
    src = np.where(cw, start + np.repeat(n, n) - 1 - pos, np.arange(len(coords)))
    out.add(coords[src], ptr, st)


#: Plane coordinates are scaled by this before the winding fill [-]: manifold3d's
#: CrossSection rounds to 1e-8 units, which becomes 1e-12 m.
_FILL_SCALE = 1e4

#: Shadow loops reaching farther than this from the cells [m] (the sun grazing the
#: plane stretches a shadow by 1 / cos_incidence, up to 1e9) are clipped to a box
#: this far around the cells first: the fill's integer coordinates overflow past
#: about 1e10 m at :data:`_FILL_SCALE`. Clipping a loop to a convex box keeps its
#: winding number at every point inside the box, so the shadow on the cells is
#: unchanged.
_FAR_M = 10.0


def _clip_to_box(loop: NDArray[np.float64], lo: NDArray, hi: NDArray) -> NDArray[np.float64]:
    """Sutherland-Hodgman clip of one closed loop (n, 2) to the box [lo, hi]."""
    out = loop
    for axis, bound, keep_below in ((0, lo[0], False), (0, hi[0], True),
                                    (1, lo[1], False), (1, hi[1], True)):  # fmt: skip
        if len(out) == 0:
            break
        nxt = np.roll(out, -1, axis=0)
        a, b = out[:, axis] - bound, nxt[:, axis] - bound
        if keep_below:
            a, b = -a, -b
        inside_a, inside_b = a >= 0, b >= 0
        pieces = []
        for p, q, pa, pb, ia, ib in zip(out, nxt, a, b, inside_a, inside_b, strict=True):
            if ia:
                pieces.append(p)
            if ia != ib:
                pieces.append(p + (q - p) * (pa / (pa - pb)))
        out = np.array(pieces).reshape(-1, 2)
    return out


def _cell_sections(plane: _Plane) -> list:
    import manifold3d

    out = []
    for c in plane.corners_2d * _FILL_SCALE:
        e1, e2 = c[1] - c[0], c[2] - c[0]
        if e1[0] * e2[1] - e1[1] * e2[0] < 0:
            c = c[::-1]
        out.append(manifold3d.CrossSection([c], manifold3d.FillRule.Positive))
    return out


def _fill_areas(loops: _Loops, plane: _Plane, cell_cs: list, first: int, shadow) -> None:
    """Shadowed area [m2] per (step, cell of the plane) into ``shadow`` (rows are
    steps from ``first``)."""
    import manifold3d

    if not loops.step:
        return
    pts = np.concatenate(loops.pts)
    start = np.concatenate(loops.ptr)
    step = np.concatenate(loops.step)
    order = np.argsort(start, kind="stable")
    start, step = start[order], step[order]
    ptr = np.concatenate([start, [len(pts)]])
    lo_x = np.minimum.reduceat(pts[:, 0], start)
    lo_y = np.minimum.reduceat(pts[:, 1], start)
    hi_x = np.maximum.reduceat(pts[:, 0], start)
    hi_y = np.maximum.reduceat(pts[:, 1], start)
    cb = plane.bbox
    near = (
        (lo_x[:, None] < cb[None, :, 2])
        & (hi_x[:, None] > cb[None, :, 0])
        & (lo_y[:, None] < cb[None, :, 3])
        & (hi_y[:, None] > cb[None, :, 1])
    )
    li, ci = np.nonzero(near)
    if li.size == 0:
        return
    scaled = pts * _FILL_SCALE
    inv_area = 1.0 / _FILL_SCALE**2
    box_lo = cb[:, :2].min(axis=0) - _FAR_M
    box_hi = cb[:, 2:].max(axis=0) + _FAR_M
    far = (lo_x < box_lo[0]) | (lo_y < box_lo[1]) | (hi_x > box_hi[0]) | (hi_y > box_hi[1])

    def path(j: int) -> NDArray[np.float64]:
        if not far[j]:
            return scaled[ptr[j] : ptr[j + 1]]
        return _clip_to_box(pts[ptr[j] : ptr[j + 1]], box_lo, box_hi) * _FILL_SCALE

    # one fill per step over the loops that meet any cell, then its area in each
    # cell those loops meet (loops are in step order: li ascends with the step)
    o = np.argsort(step[li], kind="stable")
    li, ci = li[o], ci[o]
    st = step[li]
    bounds = np.flatnonzero(np.diff(st)) + 1
    for grp in np.split(np.arange(len(li)), bounds):
        paths = [q for q in (path(j) for j in np.unique(li[grp])) if len(q) >= 3]
        if not paths:
            continue
        fill = manifold3d.CrossSection(paths, manifold3d.FillRule.Positive)
        row = int(st[grp[0]]) - first
        for c in np.unique(ci[grp]).tolist():
            shadow[row, c] = (fill ^ cell_cs[c]).area() * inv_area


def exact_lit_fraction(
    scene: ShadowScene, s: NDArray[np.float64], chunk_steps: int = EXACT_CHUNK_STEPS
) -> NDArray[np.float64]:
    """Exact lit fractions by the fast engine (see the module docstring).

    Parameters
    ----------
    scene : ShadowScene
    s : (n_t, 3) float
        Unit sun vectors, body frame.
    chunk_steps : int
        Steps per chunk (the result does not depend on it; memory does).

    Returns
    -------
    (n_t, n_cells) float
        Lit fractions, 0 where the sun is behind a cell.
    """
    layout = scene.layout
    lit = np.zeros((len(s), layout.n_cells))
    for p, plane in enumerate(scene.planes):
        c = s @ plane.normal
        on = np.flatnonzero(c > COS_MIN)
        area = layout.area_m2[plane.cells]
        shadow = np.zeros((len(s), len(plane.cells)))
        if on.size:
            geo = scene.fast_plane_geometry(p)
            cell_cs = _cell_sections(plane)
            n_cand = 0 if geo.surface is None else len(geo.surface.a) + len(geo.surface.normals)
            if geo.fans is not None:  # each fan: projected corners, boxes, facing a step
                n_cand += 12 * len(geo.fans.body)
            chunk = int(max(1, min(chunk_steps, EXACT_CHUNK_ELEMENTS // max(1, n_cand))))
            k1 = (s @ plane.e1) / np.where(c > COS_MIN, c, 1.0)
            k2 = (s @ plane.e2) / np.where(c > COS_MIN, c, 1.0)
            for a in range(0, len(on), chunk):
                steps = on[a : a + chunk]
                loops = _Loops([], [], [])
                if geo.surface is not None:
                    _surface_loops(geo.surface, s, k1, k2, steps, loops)
                if geo.pieces:
                    _piece_loops(geo.pieces, plane, s, steps, loops)
                if geo.fans is not None:
                    _fan_loops(geo.fans, plane, s, k1, k2, steps, loops)
                _fill_areas(loops, plane, cell_cs, 0, shadow)
        frac = np.clip(1.0 - shadow / area[None, :], 0.0, 1.0)
        frac[c <= COS_MIN] = 0.0
        lit[:, plane.cells] = frac
    return lit
