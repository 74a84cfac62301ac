"""Shadow geometry shared by the shading engines: cell planes, clipped occluder pieces,
their projection along the sun, and the tolerances every engine uses.

:mod:`lusee_geom.shading` (the scene, ``compute_shading`` and the rays path),
:mod:`lusee_geom.exact` (silhouette polygons) and :mod:`lusee_geom.sampled`
(adaptive rays) all build on these; none of them is imported here.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import shapely
import trimesh
from numpy.typing import NDArray

__all__ = ["CLIP_HEIGHT_M", "COS_MIN", "PLANE_TOL_M", "RAY_LIFT_M", "sample_grid"]


#: Ray origins are lifted off the cell surface by this much along the normal
#: [m]: embree has no near distance, and an unlifted ray can hit the surface
#: it starts on.
RAY_LIFT_M = 1e-5


#: Plane-coincidence tolerance for grouping cells [m] and for clipping [m].
PLANE_TOL_M = 1e-9


#: Occluder geometry that rises no higher than this above a cell's plane casts
#: no shadow on it [m], in both methods: it is the ray-origin lift (rays start
#: above it), and it keeps a face that cells sit flush on (the enclosure top, a
#: side wall) from shadowing them when CAD noise or a rotation lifts its
#: vertices a hair above the plane.
CLIP_HEIGHT_M = RAY_LIFT_M


#: Below this n . s the sun is taken as behind (or in) the cell plane.
COS_MIN = 1e-9


@dataclass(frozen=True)
class _Plane:
    """Cells sharing one plane, with 2D coordinates in that plane."""

    origin: NDArray[np.float64]  # (3,) a point of the plane [m]
    normal: NDArray[np.float64]  # (3,) unit, sun side
    e1: NDArray[np.float64]  # (3,) in-plane unit axis
    e2: NDArray[np.float64]  # (3,) in-plane unit axis, e1 x e2 = normal
    cells: NDArray[np.intp]  # (k,) indices into the layout
    corners_2d: NDArray[np.float64]  # (k, 4, 2) [m]
    polygons: NDArray[Any]  # (k,) shapely Polygons
    bbox: NDArray[np.float64]  # (k, 4) xmin, ymin, xmax, ymax [m]


@dataclass(frozen=True)
class _Piece:
    """Convex occluder geometry in front of one plane, ready to project."""

    part: int
    x2d: NDArray[np.float64]  # (m, 2) in-plane coordinates of the clipped points [m]
    d: NDArray[np.float64]  # (m,) height of each point above the plane [m], >= 0


def _clip_convex(
    vertices: NDArray[np.float64], edges: NDArray[np.intp], plane: _Plane
) -> tuple[NDArray[np.float64], NDArray[np.float64]] | None:
    """Points of a convex polytope's part in front of ``plane``: kept vertices and
    the crossings of its edges with the plane, with their heights. None when
    nothing is in front, or when all of it lies within :data:`CLIP_HEIGHT_M` of
    the plane (such a sliver cannot shade the plane: a face the cells sit flush
    on, lifted a hair by CAD noise or a rotation)."""
    d = (vertices - plane.origin) @ plane.normal
    front = d > PLANE_TOL_M
    if not front.any() or d.max() <= CLIP_HEIGHT_M:
        return None
    d0, d1 = d[edges[:, 0]], d[edges[:, 1]]
    cross = (d0 > PLANE_TOL_M) != (d1 > PLANE_TOL_M)
    pts = [vertices[front]]
    ds = [d[front]]
    if cross.any():
        a, b = vertices[edges[cross, 0]], vertices[edges[cross, 1]]
        da, db = d0[cross], d1[cross]
        t = (da / (da - db))[:, None]
        pts.append(a + t * (b - a))
        ds.append(np.zeros(len(a)))
    on = np.abs(d) <= PLANE_TOL_M
    if on.any():
        pts.append(vertices[on])
        ds.append(np.zeros(int(on.sum())))
    p = np.concatenate(pts)
    ds_all = np.concatenate(ds)
    if len(p) == 1:  # a single point: keep two so the projected outline is a line
        p, ds_all = np.repeat(p, 2, axis=0), np.repeat(ds_all, 2)
    rel = p - plane.origin
    return np.stack([rel @ plane.e1, rel @ plane.e2], axis=-1), np.maximum(ds_all, 0.0)


def _manifold(mesh: trimesh.Trimesh):
    """The manifold3d solid of a closed mesh, or None if manifold3d rejects it."""
    import manifold3d

    m = manifold3d.Manifold(
        manifold3d.Mesh(
            vert_properties=np.asarray(mesh.vertices, dtype=np.float32),
            tri_verts=np.asarray(mesh.faces, dtype=np.uint32),
        )
    )
    return m if m.status() == manifold3d.Error.NoError and not m.is_empty() else None


def _trim_solid(solid, plane: _Plane):
    n = plane.normal
    trimmed = solid.trim_by_plane(tuple(n), float(n @ plane.origin) + CLIP_HEIGHT_M)
    return None if trimmed.is_empty() else trimmed


#: Piece x step x point elements projected at once by :func:`_project_pieces`.
_PROJECT_ELEMENTS = 1 << 22


def _project_pieces(
    pieces: Sequence[_Piece], plane: _Plane, s: NDArray[np.float64], steps: NDArray[np.intp]
) -> tuple[list[NDArray[Any]], list[NDArray[np.intp]], list[NDArray[np.float64]]]:
    """Shadows of convex pieces on ``plane`` at the given steps of ``s``.

    Parameters
    ----------
    pieces : sequence of _Piece
        Convex geometry in front of the plane.
    plane : _Plane
    s : (n_t, 3) float
        Unit sun vectors.
    steps : (k,) int
        Steps with the sun in front of the plane.

    Returns
    -------
    geoms, step, bbox : lists of arrays
        Per group of pieces (same point count): the shapely convex hulls of
        their projections at the steps where a projection's bounding box
        reaches the cells' bounding box, their steps, and their (xmin, ymin,
        xmax, ymax) boxes [m].
    """
    geoms: list[NDArray[Any]] = []
    g_step: list[NDArray[np.intp]] = []
    g_bbox: list[NDArray[np.float64]] = []
    if steps.size == 0 or not pieces:
        return geoms, g_step, g_bbox
    c = s[steps] @ plane.normal
    k1 = (s[steps] @ plane.e1) / c
    k2 = (s[steps] @ plane.e2) / c
    cells_lo = plane.bbox[:, :2].min(axis=0)
    cells_hi = plane.bbox[:, 2:].max(axis=0)
    # pieces with the same number of points go through one array operation
    # (many small parts: one Python step per group, not per piece)
    by_size: dict[int, list[int]] = {}
    g_piece: list[NDArray[np.intp]] = []
    for i, piece in enumerate(pieces):
        by_size.setdefault(len(piece.d), []).append(i)
    for m, idx in by_size.items():
        x2d = np.stack([pieces[i].x2d for i in idx])  # (P, m, 2)
        d = np.stack([pieces[i].d for i in idx])  # (P, m)
        per = max(1, _PROJECT_ELEMENTS // (len(steps) * m))
        for a in range(0, len(idx), per):
            px = x2d[a : a + per, None, :, 0] - d[a : a + per, None, :] * k1[None, :, None]
            py = x2d[a : a + per, None, :, 1] - d[a : a + per, None, :] * k2[None, :, None]
            lo = np.stack([px.min(axis=2), py.min(axis=2)], axis=-1)  # (p, T, 2)
            hi = np.stack([px.max(axis=2), py.max(axis=2)], axis=-1)
            hit = np.all(lo < cells_hi, axis=-1) & np.all(hi > cells_lo, axis=-1)
            pi, ti = np.nonzero(hit)  # piece after piece, steps in order
            if pi.size == 0:
                continue
            coords = np.stack([px[pi, ti], py[pi, ti]], axis=-1).reshape(-1, 2)
            mp = shapely.linestrings(coords, indices=np.repeat(np.arange(len(pi)), m))
            geoms.append(shapely.convex_hull(mp))
            g_step.append(steps[ti])
            g_bbox.append(np.concatenate([lo[pi, ti], hi[pi, ti]], axis=1))
            g_piece.append(np.asarray(idx)[a + pi])
    if len(geoms) > 1:  # back in the order of the pieces (the fill's input order)
        order = np.argsort(np.concatenate(g_piece), kind="stable")
        geoms = [np.concatenate(geoms)[order]]
        g_step = [np.concatenate(g_step)[order]]
        g_bbox = [np.concatenate(g_bbox)[order]]
    return geoms, g_step, g_bbox


def sample_grid(width_m: float, height_m: float, resolution_mm: float) -> tuple[int, int]:
    """Grid shape ``(n_u, n_v)`` of a cell's sample points at a resolution.

    Samples sit at the centres of ``n_u x n_v`` equal sub-rectangles,
    ``n_u = ceil(width / resolution)`` (at least 1), likewise ``n_v``; each
    sample stands for an equal area.
    """
    r = resolution_mm * 1e-3
    return max(1, math.ceil(width_m / r - 1e-9)), max(1, math.ceil(height_m / r - 1e-9))


#: Golden-ratio conjugate: the low-discrepancy step of the in-pixel offsets.
_PHI = (math.sqrt(5.0) - 1.0) / 2.0


def _rings(geom) -> list[NDArray[np.float64]]:
    """Exterior rings (closed, (k + 1, 2)) of a shadow geometry; holes are ignored
    (a superset is all the culling needs)."""
    if geom.is_empty:
        return []
    if isinstance(geom, shapely.Polygon):
        return [np.asarray(geom.exterior.coords)]
    if hasattr(geom, "geoms"):
        return [r for g in geom.geoms for r in _rings(g)]
    coords = np.asarray(shapely.get_coordinates(geom))  # a line or a point
    return [np.concatenate([coords, coords[:1]])] if len(coords) else []


def _packed_rings(
    geoms: NDArray[Any],
) -> tuple[NDArray[np.float64], NDArray[np.intp], NDArray[np.intp]]:
    """Exterior rings of many shadow geometries at once, as :func:`_rings` gives
    them one by one (holes ignored; a line or point closed on itself), packed:
    ring ``j`` is ``pts[ptr[j] : ptr[j + 1]]`` (closed), from geometry ``src[j]``.
    Multi-part geometries fall back to :func:`_rings`."""
    geoms = np.asarray(geoms, dtype=object)
    kind = shapely.get_type_id(geoms)
    empty = shapely.is_empty(geoms)
    poly = (kind == 3) & ~empty
    simple = ((kind == 0) | (kind == 1)) & ~empty  # a point or a line
    multi = ~poly & ~simple & ~empty
    parts_pts, parts_len, parts_src = [], [], []
    if poly.any():
        pi = np.flatnonzero(poly)
        c, i = shapely.get_coordinates(shapely.get_exterior_ring(geoms[pi]), return_index=True)
        parts_pts.append(c)
        parts_len.append(np.bincount(i, minlength=len(pi)))
        parts_src.append(pi)
    if simple.any():
        si = np.flatnonzero(simple)
        c, i = shapely.get_coordinates(geoms[si], return_index=True)
        n = np.bincount(i, minlength=len(si))
        first = np.concatenate([[0], np.cumsum(n)[:-1]])
        closed = np.insert(c, np.cumsum(n), c[first], axis=0)  # repeat each first point
        parts_pts.append(closed)
        parts_len.append(n + 1)
        parts_src.append(si)
    for g in np.flatnonzero(multi):
        for r in _rings(geoms[g]):
            parts_pts.append(r)
            parts_len.append(np.array([len(r)]))
            parts_src.append(np.array([g]))
    if not parts_pts:
        return np.zeros((0, 2)), np.zeros(1, dtype=np.intp), np.zeros(0, dtype=np.intp)
    lengths = np.concatenate(parts_len)
    ptr = np.concatenate([[0], np.cumsum(lengths)]).astype(np.intp)
    return np.concatenate(parts_pts), ptr, np.concatenate(parts_src).astype(np.intp)


def _mark_candidates(
    plane: _Plane,
    rings: list[NDArray[np.float64]] | tuple[NDArray[np.float64], NDArray[np.intp]],
    ring_step: NDArray[np.intp],
    ring_margin: NDArray[np.float64],
    offsets: NDArray[np.int64],
    cell_frames: tuple[NDArray[np.float64], ...],
    shapes: NDArray[np.int64],
    keep: NDArray[np.bool_] | None,
    centred: bool = False,
    runs: list[tuple[NDArray[np.int64], NDArray[np.int64]]] | None = None,
    n_samples: int | None = None,
) -> None:
    """Mark in ``keep[step, sample]`` the samples of this plane's cells that a
    shadow polygon (a ring), grown by its margin [m], may cover; every other
    sample of the plane is sunlit. Samples sit where :func:`sample_uv` puts
    them, or at the centres of the grid's rectangles with ``centred``.

    With ``runs`` (a list) and ``n_samples`` (samples per step) instead of
    ``keep``: append the marked samples as runs ``(first, count)`` of flat
    indices ``step * n_samples + sample`` (they may overlap; see
    :func:`merge_runs`).

    Row by row: the u-extent of each polygon within each sample row of a cell
    (from its vertices in the row band and its edges' crossings of the band's
    two edges) gives a run of candidate samples, a superset of those inside.
    Vectorised over all (polygon, cell) pairs of a batch of steps."""
    if isinstance(rings, tuple):  # packed, as from :func:`_packed_rings`
        ring_pts, ring_ptr = rings
    else:
        ring_pts = np.concatenate(rings) if rings else np.zeros((0, 2))
        ring_ptr = np.concatenate([[0], np.cumsum([len(r) for r in rings])]).astype(np.intp)
    if len(ring_ptr) < 2:
        return
    centre2d, u2d, v2d, width, height = cell_frames
    first_pt = ring_ptr[:-1]
    box = np.concatenate(
        [
            np.minimum.reduceat(ring_pts, first_pt, axis=0),
            np.maximum.reduceat(ring_pts, first_pt, axis=0),
        ],
        axis=1,
    )
    box += ring_margin[:, None] * np.array([-1.0, -1.0, 1.0, 1.0])
    cb = plane.bbox
    near = (
        (box[:, None, 0] <= cb[None, :, 2])
        & (box[:, None, 2] >= cb[None, :, 0])
        & (box[:, None, 1] <= cb[None, :, 3])
        & (box[:, None, 3] >= cb[None, :, 1])
    )
    ri, ci = np.nonzero(near)
    if ri.size == 0:
        return
    cell = plane.cells[ci]
    # every edge of every (ring, cell) pair, in normalised cell coordinates
    lengths = np.diff(ring_ptr) - 1
    last = np.zeros(len(ring_pts), dtype=bool)
    last[ring_ptr[1:] - 1] = True
    starts = ring_pts[~last]
    first = np.zeros(len(ring_pts), dtype=bool)
    first[ring_ptr[:-1]] = True
    ends = ring_pts[~first]
    first_edge = np.concatenate([[0], np.cumsum(lengths)[:-1]])
    n_edges = lengths[ri]
    pair = np.repeat(np.arange(ri.size), n_edges)
    edge = np.repeat(first_edge[ri] - np.cumsum(n_edges) + n_edges, n_edges) + np.arange(
        n_edges.sum()
    )
    pc = cell[pair]
    w, h = width[pc], height[pc]
    a0, a1 = starts[edge] - centre2d[pc], ends[edge] - centre2d[pc]
    u0 = np.einsum("ij,ij->i", a0, u2d[pc]) / w
    v0 = np.einsum("ij,ij->i", a0, v2d[pc]) / h
    u1 = np.einsum("ij,ij->i", a1, u2d[pc]) / w
    v1 = np.einsum("ij,ij->i", a1, v2d[pc]) / h
    margin = ring_margin[ri][pair]
    mv, mu = margin / h, margin / w
    nv = shapes[pc, 0]
    # rows each edge passes through (bands grown by the margin)
    v_lo, v_hi = np.minimum(v0, v1), np.maximum(v0, v1)
    k0 = np.maximum(np.floor((v_lo - mv + 0.5) * nv), 0).astype(np.int64)
    k1 = np.minimum(np.floor((v_hi + mv + 0.5) * nv), nv - 1).astype(np.int64)
    rows = np.maximum(k1 - k0 + 1, 0)
    e = np.repeat(np.arange(len(rows)), rows)
    k = np.repeat(k0 - np.cumsum(rows) + rows, rows) + np.arange(rows.sum())
    # u-range of the edge within the row band
    band_lo = k / nv[e] - 0.5 - mv[e]
    band_hi = (k + 1) / nv[e] - 0.5 + mv[e]
    dv = v1[e] - v0[e]
    flat = dv == 0
    safe = np.where(flat, 1.0, dv)
    ta = np.clip((band_lo - v0[e]) / safe, 0.0, 1.0)
    tb = np.clip((band_hi - v0[e]) / safe, 0.0, 1.0)
    ta, tb = np.where(flat, 0.0, ta), np.where(flat, 1.0, tb)
    du = u1[e] - u0[e]
    ua, ub = u0[e] + ta * du, u0[e] + tb * du
    nv_max = int(shapes[cell, 0].max())
    key = pair[e] * nv_max + k
    lo = np.full(ri.size * nv_max, np.inf)
    hi = np.full(ri.size * nv_max, -np.inf)
    np.minimum.at(lo, key, np.minimum(ua, ub) - mu[e])
    np.maximum.at(hi, key, np.maximum(ua, ub) + mu[e])
    lo, hi = lo.reshape(ri.size, nv_max), hi.reshape(ri.size, nv_max)
    n_u = shapes[cell, 1]
    krow = np.arange(nv_max)
    valid = lo <= hi
    off_u = np.full(nv_max, 0.5) if centred else (0.5 + krow * _PHI) % 1.0
    nu = n_u[:, None].astype(float)
    j_lo = np.ceil((np.where(valid, lo, 0.0) + 0.5) * nu - off_u[None, :])
    j_hi = np.floor((np.where(valid, hi, -1.0) + 0.5) * nu - off_u[None, :])
    j_lo = np.maximum(j_lo, 0).astype(np.int64)
    j_hi = np.minimum(j_hi, nu - 1).astype(np.int64)
    count = np.where(valid, np.maximum(j_hi - j_lo + 1, 0), 0).ravel()
    total = int(count.sum())
    if total == 0:
        return
    k = krow
    n_s = keep.shape[1] if keep is not None else int(n_samples)
    first = (
        ring_step[ri][:, None] * n_s + offsets[cell][:, None] + k[None, :] * n_u[:, None] + j_lo
    ).ravel()
    if runs is not None:
        nz = count > 0
        runs.append((first[nz], count[nz]))
        return
    before = np.cumsum(count) - count
    keep.reshape(-1)[np.repeat(first - before, count) + np.arange(total)] = True


def merged_runs(
    first: NDArray[np.int64], count: NDArray[np.int64]
) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """Runs ``[first, first + count)`` merged where they overlap.

    Parameters
    ----------
    first, count : (n,) int
        Run starts and lengths (``count >= 1``), in any order; they may overlap.

    Returns
    -------
    starts, counts : (m,) int64
        Disjoint runs in increasing order covering the same indices. Runs that
        only touch (one ends where the next starts) are kept apart, so a run
        never crosses a boundary that no input run crosses.
    """
    if len(first) == 0:
        return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
    order = np.argsort(first, kind="stable")
    a, e = first[order], first[order] + count[order]
    reach = np.maximum.accumulate(e)
    new = np.ones(len(a), dtype=bool)
    new[1:] = a[1:] >= reach[:-1]  # starts past everything before it
    starts = a[new].astype(np.int64)
    ends = np.maximum.reduceat(e, np.flatnonzero(new))
    return starts, (ends - starts).astype(np.int64)


def merge_runs(first: NDArray[np.int64], count: NDArray[np.int64]) -> NDArray[np.int64]:
    """The sorted distinct indices covered by runs ``[first, first + count)``
    (overlapping runs merged first by :func:`merged_runs`, so no index is
    expanded twice)."""
    starts, n = merged_runs(first, count)
    before = np.cumsum(n) - n
    return np.repeat(starts - before, n) + np.arange(int(n.sum()))
