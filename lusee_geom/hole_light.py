"""Light through the holes of open parts, exactly, for the ``sampled`` method.

A part that CAD export left with faces missing lets light through where the
line from a cell point to the sun crosses its surface only through holes.
Such spots are the size of the mesh's triangles (a fraction of a mm2 on a
million-triangle part) and many, so a sampling grid of mm spacing misses most
of them: on the ``open-1000000`` deck of ``bench/cad_meshes.py`` rays alone
were darker than the exact shadow by up to 5.9e-3 of a cell.

So :mod:`lusee_geom.sampled` traces its rays against each open part closed by
its hole fans (:func:`lusee_geom.silhouette.hole_fans`, the triangles that
close each hole: the fans of :attr:`lusee_geom.exact.PlaneGeometry.fans`), and
this module adds the light through the holes as polygons:

1. at each step, the projected fan triangles facing the sun and those facing
   away from it, over the cells' rectangle (:func:`hole_pieces`);
2. the pairs of the same closed body, one of each facing, whose projections
   meet (body by body: a grid over that body's fans near the cells, cell size
   their median projected size, then the triangles themselves);
3. each pair's common polygon (the front triangle clipped by the back one's
   edges), clipped again by each cell it meets (found through a bucket grid
   of the cells; a polygon inside a cell is taken as it is): exact convex
   clipping. Polygons under ``small_m2`` are not listed but summed per step
   and cell (:attr:`HolePieces.small_area`);
4. in :mod:`lusee_geom.sampled`, occlusion rays against the assembly as it is
   (holes open) from the piece's centroid and from points just inside its
   corners: the piece is lit when the centroid's ray passes.

Along the line from a plane point to the sun a closed body is entered through
a face turned away from the sun as often as it is left through one facing it,
so for a part that every such line crosses at most twice (convex along the
sun: a rod, a plate, a box) the pieces of different pairs are disjoint and
their sum is the exact light through the holes. Where the line crosses a part
four times light needs four holes in a row (about 1e-6 of the shadow at a
3 % hole fraction); where another part's shadow edge, or a second pair of
holes, crosses a piece, its rays disagree and the piece's whole area goes
into the error bound.

The pairing runs as one compiled loop (numba, the ``fast`` extra); without
numba, or with ``LUSEE_SIM_BACKEND=numpy``, the same pieces come from the
exact method's vectorised fan pairing (:func:`lusee_geom.exact._fan_pairs`,
about 0.3 s per step on that deck).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from lusee_geom.compiled import compiled_once, writable
from lusee_geom.exact import HoleFans
from lusee_geom.shadow_geometry import COS_MIN, _Plane

__all__ = ["HolePieces", "hole_pieces", "pieces_backend"]

#: A front fan whose projected box covers more grid cells than this is paired
#: with every back fan of its body directly instead of through the grid.
_WIDE_CELLS = 256
#: Grid entries allowed per fan on average (past them, fans count as wide).
_ENTRIES_PER_FAN = 32
#: Pairing grid cell over the median projected fan size [-].
_GRID_PER_SIZE = 1.0
#: Most grid cells of the pairing grid (the cell size grows past it).
_GRID_MAX = 1 << 18
#: Side of the occupancy grid over the cells' rectangle (which of its squares
#: meet a cell): fans and pairs whose boxes meet no cell are skipped.
_OCC_SIDE = 512
#: Steps whose fans near the cells are found together (from their swept boxes).
_WINDOW_STEPS = 16
#: Buckets per axis of the grid that lists the cells near a piece.
_BUCKETS = 32
#: Vertices a piece can have: a triangle clipped by a triangle's three edges
#: (6), then by a cell's four (10); with room to spare.
_MAX_VERTS = 12


@dataclass(frozen=True)
class HolePieces:
    """Polygons of possible light through holes, one per (fan pair, cell).

    Attributes
    ----------
    step : (m,) int
        Index into the ``steps`` given to :func:`hole_pieces`.
    cell : (m,) int
        Index into ``plane.cells``.
    area : (m,) float [m2]
        Polygon area.
    centroid : (m, 2) float [m]
        Polygon centroid, plane coordinates.
    corners : (m, k, 2) float [m]
        Polygon vertices (counter-clockwise), plane coordinates; row ``i`` uses
        the first ``n_corners[i]``.
    n_corners : (m,) int
        Vertices of each polygon.
    front, back : (m,) int
        The pair's triangles: indices into the fans, the one facing the sun and
        the one facing away from it.
    small_area : (n_t, k) float [m2]
        Summed area of the polygons smaller than ``small_m2`` (not listed), per
        step and cell of the plane.
    """

    step: NDArray[np.intp]
    cell: NDArray[np.intp]
    area: NDArray[np.float64]
    centroid: NDArray[np.float64]
    corners: NDArray[np.float64]
    n_corners: NDArray[np.intp]
    front: NDArray[np.intp]
    back: NDArray[np.intp]
    small_area: NDArray[np.float64]


def _build_kernel(jit) -> Any:
    """The pairing loop, compiled by ``jit`` (``numba.njit``) or as plain Python."""

    @jit
    def clip_left(buf, src, n, ax, ay, bx, by, dst):
        """Sutherland-Hodgman: the part of polygon ``buf[src, :n]`` left of a -> b
        into ``buf[dst]``; its vertex count (0, dropping it, should rounding ever
        make more vertices than the buffer holds: at most 10 in exact arithmetic)."""
        ex, ey = bx - ax, by - ay
        m = 0
        for i in range(n):
            if m + 2 > buf.shape[1]:
                return 0
            px, py = buf[src, i, 0], buf[src, i, 1]
            j = i + 1 if i + 1 < n else 0
            qx, qy = buf[src, j, 0], buf[src, j, 1]
            dp = ex * (py - ay) - ey * (px - ax)
            dq = ex * (qy - ay) - ey * (qx - ax)
            if dp >= 0.0:
                buf[dst, m, 0], buf[dst, m, 1] = px, py
                m += 1
            if (dp >= 0.0) != (dq >= 0.0):
                f = dp / (dp - dq)
                buf[dst, m, 0], buf[dst, m, 1] = px + f * (qx - px), py + f * (qy - py)
                m += 1
        return m

    @jit
    def clip_by(buf, src, n, xs, ys, other):
        """Polygon ``buf[src, :n]`` clipped by the edges of the counter-clockwise
        convex polygon ``xs``, ``ys``, slots ``src`` and ``other`` used in turn:
        (the slot holding the result, its vertex count; under 3 when nothing is
        left)."""
        k_n = xs.shape[0]
        s0, s1 = src, other
        for k in range(k_n):
            kk = k + 1 if k + 1 < k_n else 0
            n = clip_left(buf, src, n, xs[k], ys[k], xs[kk], ys[kk], s0 + s1 - src)
            src = s0 + s1 - src
            if n < 3:
                break
        return src, n

    @jit
    def area_centroid(buf, src, n):
        """Signed area (counter-clockwise positive) and centroid of ``buf[src, :n]``."""
        if n < 3:
            return 0.0, 0.0, 0.0
        x0, y0 = buf[src, 0, 0], buf[src, 0, 1]
        a2 = cx = cy = 0.0
        for i in range(n):
            j = i + 1 if i + 1 < n else 0
            ax, ay = buf[src, i, 0] - x0, buf[src, i, 1] - y0
            bx, by = buf[src, j, 0] - x0, buf[src, j, 1] - y0
            cr = ax * by - bx * ay
            a2 += cr
            cx += cr * (ax + bx)
            cy += cr * (ay + by)
        if a2 == 0.0:
            return 0.0, x0, y0
        return 0.5 * a2, x0 + cx / (3.0 * a2), y0 + cy / (3.0 * a2)

    @jit
    def separated(px, py, i, j):
        """Whether an edge of counter-clockwise triangle ``i`` or ``j`` has the other
        on its right, touching it at most (the projections share no area)."""
        for a, b in ((i, j), (j, i)):
            for k in range(3):
                kk = k + 1 if k + 1 < 3 else 0
                ax, ay = px[a, k], py[a, k]
                ex, ey = px[a, kk] - ax, py[a, kk] - ay
                out = True
                for v in range(3):
                    if ex * (py[b, v] - ay) - ey * (px[b, v] - ax) > 0.0:
                        out = False
                        break
                if out:
                    return True
        return False

    @jit
    def buckets(qgeo, side, lo_x, lo_y, hi_x, hi_y):
        """Columns and rows ``x0, y0, x1, y1`` of the cells' bucket grid (``side`` per
        axis over ``qgeo``'s rectangle, ``qgeo``: its low corner and buckets per metre)
        that a box covers, clamped to the grid."""
        x0 = min(max(int((lo_x - qgeo[0]) * qgeo[2]), 0), side - 1)
        x1 = min(max(int((hi_x - qgeo[0]) * qgeo[2]), 0), side - 1)
        y0 = min(max(int((lo_y - qgeo[1]) * qgeo[3]), 0), side - 1)
        y1 = min(max(int((hi_y - qgeo[1]) * qgeo[3]), 0), side - 1)
        return x0, y0, x1, y1

    @jit
    def cell_around(qbox, qstart, qlist, qgeo, side, quads, lo_x, lo_y, hi_x, hi_y):
        """A cell whose quad is its box (axis-aligned) and holds the box ``lo_x ..
        hi_y`` whole (where :func:`cell_piece` would take the polygon as it is,
        in no other cell), or -1."""
        cx, cy = 0.5 * (lo_x + hi_x), 0.5 * (lo_y + hi_y)
        kx, ky, _, _ = buckets(qgeo, side, cx, cy, cx, cy)
        b = ky * side + kx
        for e in range(qstart[b], qstart[b + 1]):
            q = qlist[e]
            x0, y0, x1, y1 = qbox[q, 0], qbox[q, 1], qbox[q, 2], qbox[q, 3]
            if lo_x < x0 or hi_x > x1 or lo_y < y0 or hi_y > y1:
                continue
            for k in range(4):
                x, y = quads[q, k, 0], quads[q, k, 1]
                if (x != x0 and x != x1) or (y != y0 and y != y1):
                    return -1
            return q
        return -1

    @jit
    def cell_piece(q, a, n, t, i, j, quads, buf, small, small_m2, o_t, o_c, o_a, o_x, o_y, o_n,
                   o_p, o_f, o_b, cnt):  # fmt: skip
        """The pair's polygon (``buf[a, :n]``) clipped to cell quad ``q`` into the
        outputs from row ``cnt``, or its area into ``small[q]`` when under
        ``small_m2``; the new count, or -1 - cnt when full. A polygon inside the
        quad is the piece as it is (what clipping would give)."""
        src, m = a, n
        for k in range(4):
            kk = k + 1 if k + 1 < 4 else 0
            ax, ay = quads[q, k, 0], quads[q, k, 1]
            ex, ey = quads[q, kk, 0] - ax, quads[q, kk, 1] - ay
            for v in range(n):
                if ex * (buf[a, v, 1] - ay) - ey * (buf[a, v, 0] - ax) < 0.0:
                    m = -1  # a vertex outside: clip
                    break
            if m < 0:
                break
        if m < 0:
            for k in range(n):
                buf[2, k, 0], buf[2, k, 1] = buf[a, k, 0], buf[a, k, 1]
            src, m = clip_by(buf, 2, n, quads[q, :, 0], quads[q, :, 1], 3)
            if m < 3:
                return cnt
        pa, cx, cy = area_centroid(buf, src, m)
        if pa <= 0.0:
            return cnt
        if pa < small_m2:
            small[q] += pa
            return cnt
        if cnt == o_t.shape[0]:
            return -1 - cnt  # full: the caller grows the buffers
        o_t[cnt], o_c[cnt], o_a[cnt], o_x[cnt], o_y[cnt], o_n[cnt] = t, q, pa, cx, cy, m
        o_f[cnt], o_b[cnt] = i, j
        for k in range(m):
            o_p[cnt, k, 0], o_p[cnt, k, 1] = buf[src, k, 0], buf[src, k, 1]
        cnt += 1
        return cnt

    @jit
    def pair_pieces(i, j, t, px, py, quads, qi, buf, o_t, o_c, o_a, o_x, o_y, o_n, o_p, o_f,
                    o_b, cnt):  # fmt: skip
        """Pieces of fans ``i`` (front) and ``j`` (back) at step ``t`` into the
        outputs ``o_*`` from row ``cnt``; the new count, or -1 - cnt when full."""
        for k in range(3):
            buf[0, k, 0], buf[0, k, 1] = px[i, k], py[i, k]
        a, n = clip_by(buf, 0, 3, px[j], py[j], 1)
        if n < 3:
            return cnt
        area, _, _ = area_centroid(buf, a, n)
        if area <= 0.0:
            return cnt
        lo_x = hi_x = buf[a, 0, 0]
        lo_y = hi_y = buf[a, 0, 1]
        for k in range(1, n):
            lo_x, hi_x = min(lo_x, buf[a, k, 0]), max(hi_x, buf[a, k, 0])
            lo_y, hi_y = min(lo_y, buf[a, k, 1]), max(hi_y, buf[a, k, 1])
        qbox, qstart, qlist, qgeo, small, small_m2 = qi
        side = int(qgeo[4])
        if area < small_m2:  # most pairs: a small polygon inside one cell, summed as it is
            q = cell_around(qbox, qstart, qlist, qgeo, side, quads, lo_x, lo_y, hi_x, hi_y)
            if q >= 0:
                small[q] += area
                return cnt
        bx0, by0, bx1, by1 = buckets(qgeo, side, lo_x, lo_y, hi_x, hi_y)
        for by in range(by0, by1 + 1):
            for bx in range(bx0, bx1 + 1):
                b = by * side + bx
                for e in range(qstart[b], qstart[b + 1]):
                    q = qlist[e]
                    if (
                        lo_x >= qbox[q, 2] or hi_x <= qbox[q, 0] or lo_y >= qbox[q, 3]
                        or hi_y <= qbox[q, 1]
                    ):  # fmt: skip
                        continue
                    # each (piece, cell) once: in the bucket of their boxes' common corner
                    cx, cy = max(lo_x, qbox[q, 0]), max(lo_y, qbox[q, 1])
                    kx, ky, _, _ = buckets(qgeo, side, cx, cy, cx, cy)
                    if kx != bx or ky != by:
                        continue
                    cnt = cell_piece(q, a, n, t, i, j, quads, buf, small, small_m2, o_t, o_c,
                                     o_a, o_x, o_y, o_n, o_p, o_f, o_b, cnt)  # fmt: skip
                    if cnt < 0:
                        return cnt
        return cnt

    @jit
    def meets_cells(occ, rect, lo_x, lo_y, hi_x, hi_y):
        """Whether the box meets a square of the occupancy grid that meets a cell
        (``occ``: its summed-area table, (side + 1, side + 1))."""
        side = occ.shape[0] - 1
        fx, fy = rect[4], rect[5]
        i0 = min(max(int((lo_x - rect[0]) * fx), 0), side - 1)
        i1 = min(max(int((hi_x - rect[0]) * fx), 0), side - 1) + 1
        j0 = min(max(int((lo_y - rect[1]) * fy), 0), side - 1)
        j1 = min(max(int((hi_y - rect[1]) * fy), 0), side - 1) + 1
        return occ[j1, i1] - occ[j0, i1] - occ[j1, i0] + occ[j0, i0] > 0

    @jit
    def pair_on_cells(occ, rect, box, i, j):
        """Whether the common box of fans ``i`` and ``j`` meets a cell's square."""
        return meets_cells(occ, rect, max(box[i, 0], box[j, 0]), max(box[i, 1], box[j, 1]),
                           min(box[i, 2], box[j, 2]), min(box[i, 3], box[j, 3]))  # fmt: skip

    @jit
    def grid_range(box, i, rect, ig, nx, ny):
        """Columns and rows ``gx0, gx1, gy0, gy1`` of the pairing grid (cell size
        ``1 / ig`` over ``rect``) that fan ``i``'s box, clipped to ``rect``, covers."""
        rx0, ry0, rx1, ry1 = rect[0], rect[1], rect[2], rect[3]
        gx0 = min(max(int((max(box[i, 0], rx0) - rx0) * ig), 0), nx - 1)
        gx1 = min(max(int((min(box[i, 2], rx1) - rx0) * ig), 0), nx - 1)
        gy0 = min(max(int((max(box[i, 1], ry0) - ry0) * ig), 0), ny - 1)
        gy1 = min(max(int((min(box[i, 3], ry1) - ry0) * ig), 0), ny - 1)
        return gx0, gx1, gy0, gy1

    @jit
    def may_pair(body, box, i, j):
        """Whether fans ``i`` and ``j`` are of one body and their boxes meet."""
        return (
            body[i] == body[j] and box[i, 0] <= box[j, 2] and box[j, 0] <= box[i, 2]
            and box[i, 1] <= box[j, 3] and box[j, 1] <= box[i, 3]
        )  # fmt: skip

    @jit
    def step_pieces(t, x2d, dh, normal, body, s, k1, k2, rect, quads, qi, occ, work, buf, out,
                    cnt):  # fmt: skip
        """All pieces of step ``t`` (see :func:`hole_pieces`); -1 - cnt when ``out`` is full."""
        px, py, box, front, cand, head, nxt, ent, ebucket, wide, size, near, n_near, sub = work
        sx, sy, sz = s[t, 0], s[t, 1], s[t, 2]
        rx0, ry0, rx1, ry1 = rect[0], rect[1], rect[2], rect[3]
        m = n_front = n_back = 0
        for c in range(n_near[0]):
            i = near[c]
            f = normal[i, 0] * sx + normal[i, 1] * sy + normal[i, 2] * sz
            if f == 0.0:
                continue
            for k in range(3):
                px[i, k] = x2d[i, k, 0] - dh[i, k] * k1[t]
                py[i, k] = x2d[i, k, 1] - dh[i, k] * k2[t]
            cr = (px[i, 1] - px[i, 0]) * (py[i, 2] - py[i, 0]) - (px[i, 2] - px[i, 0]) * (
                py[i, 1] - py[i, 0]
            )
            if cr < 0.0:  # counter-clockwise from here on
                px[i, 1], px[i, 2] = px[i, 2], px[i, 1]
                py[i, 1], py[i, 2] = py[i, 2], py[i, 1]
            lo_x = min(px[i, 0], px[i, 1], px[i, 2])
            hi_x = max(px[i, 0], px[i, 1], px[i, 2])
            lo_y = min(py[i, 0], py[i, 1], py[i, 2])
            hi_y = max(py[i, 0], py[i, 1], py[i, 2])
            if lo_x >= rx1 or hi_x <= rx0 or lo_y >= ry1 or hi_y <= ry0:
                continue
            if not meets_cells(occ, rect, lo_x, lo_y, hi_x, hi_y):
                continue
            box[i, 0], box[i, 1], box[i, 2], box[i, 3] = lo_x, lo_y, hi_x, hi_y
            front[i] = f > 0.0
            cand[m] = i
            m += 1
            if f > 0.0:
                n_front += 1
            else:
                n_back += 1
            size[m - 1] = max(min(hi_x, rx1) - max(lo_x, rx0), min(hi_y, ry1) - max(lo_y, ry0))
        if n_front == 0 or n_back == 0:
            return cnt
        # body by body (the fans are in body order): each body's own grid
        c0 = 0
        while c0 < m and cnt >= 0:
            b = body[cand[c0]]
            c1 = c0
            nf = 0
            lo_x = lo_y = np.inf
            hi_x = hi_y = -np.inf
            while c1 < m and body[cand[c1]] == b:
                i = cand[c1]
                nf += 1 if front[i] else 0
                lo_x, lo_y = min(lo_x, box[i, 0]), min(lo_y, box[i, 1])
                hi_x, hi_y = max(hi_x, box[i, 2]), max(hi_y, box[i, 3])
                c1 += 1
            if 0 < nf < c1 - c0:
                sub[0], sub[1] = max(lo_x, rx0), max(lo_y, ry0)
                sub[2], sub[3] = min(hi_x, rx1), min(hi_y, ry1)
                cnt = body_pieces(t, c0, c1, cand, px, py, box, front, body, size, head, nxt,
                                  ent, ebucket, wide, sub, rect, occ, quads, qi, buf, out,
                                  cnt)  # fmt: skip
            c0 = c1
        return cnt

    @jit
    def body_pieces(t, c0, c1, cand, px, py, box, front, body, size, head, nxt, ent, ebucket,
                    wide, sub, rect, occ, quads, qi, buf, out, cnt):  # fmt: skip
        """The pieces of the fans ``cand[c0:c1]`` of one body, paired through a grid
        over their rectangle ``sub`` (within the cells' ``rect``); -1 - cnt when full."""
        rx0, ry0, rx1, ry1 = sub[0], sub[1], sub[2], sub[3]
        w, h = rx1 - rx0, ry1 - ry0
        g = max(_GRID_PER_SIZE * np.median(size[c0:c1]), 1e-9 * max(w, h), 1e-12)
        while (int(w / g) + 1) * (int(h / g) + 1) > head.shape[0]:
            g *= 1.25
        nx, ny = int(w / g) + 1, int(h / g) + 1
        ig = 1.0 / g
        # the front fans into the grid (wide ones aside), as linked lists per grid cell
        ne = nw = 0
        for c in range(c0, c1):
            i = cand[c]
            if not front[i]:
                continue
            gx0, gx1, gy0, gy1 = grid_range(box, i, sub, ig, nx, ny)
            n_cells = (gx1 - gx0 + 1) * (gy1 - gy0 + 1)
            if n_cells > _WIDE_CELLS or ne + n_cells > ent.shape[0]:
                wide[nw] = i
                nw += 1
                continue
            for gy in range(gy0, gy1 + 1):
                for gx in range(gx0, gx1 + 1):
                    bk = gy * nx + gx
                    ent[ne], nxt[ne], ebucket[ne] = i, head[bk], bk
                    head[bk] = ne
                    ne += 1
        for c in range(c0, c1):
            j = cand[c]
            if front[j]:
                continue
            gx0, gx1, gy0, gy1 = grid_range(box, j, sub, ig, nx, ny)
            if (gx1 - gx0 + 1) * (gy1 - gy0 + 1) > _WIDE_CELLS:
                # a wide back fan: against every front fan of its body
                for c2 in range(c0, c1):
                    i = cand[c2]
                    if not (front[i] and may_pair(body, box, i, j)):
                        continue
                    if pair_on_cells(occ, rect, box, i, j) and not separated(px, py, i, j):
                        cnt = pair_pieces(i, j, t, px, py, quads, qi, buf, *out, cnt)
                    if cnt < 0:
                        break
            else:
                for gy in range(gy0, gy1 + 1):
                    for gx in range(gx0, gx1 + 1):
                        e = head[gy * nx + gx]
                        while e >= 0 and cnt >= 0:
                            i = ent[e]
                            e = nxt[e]
                            if not may_pair(body, box, i, j):
                                continue
                            # each pair once: in the grid cell of its boxes' common corner
                            cx = max(box[i, 0], box[j, 0], rx0)
                            cy = max(box[i, 1], box[j, 1], ry0)
                            if min(int((cx - rx0) * ig), nx - 1) != gx:
                                continue
                            if min(int((cy - ry0) * ig), ny - 1) != gy:
                                continue
                            if pair_on_cells(occ, rect, box, i, j) and not separated(px, py, i, j):
                                cnt = pair_pieces(i, j, t, px, py, quads, qi, buf, *out, cnt)
                for w_ in range(nw):
                    if cnt < 0:
                        break
                    i = wide[w_]
                    if not may_pair(body, box, i, j):
                        continue
                    if pair_on_cells(occ, rect, box, i, j) and not separated(px, py, i, j):
                        cnt = pair_pieces(i, j, t, px, py, quads, qi, buf, *out, cnt)
            if cnt < 0:
                break
        for e in range(ne):
            head[ebucket[e]] = -1
        return cnt

    @jit
    def window_fans(x2d, dh, k1, k2, t0, t1, rect, occ, near):
        """Fans whose projection meets a cell's square at some step of ``t0 .. t1 - 1``
        into ``near``; their count. The projection ``x - d k`` of a vertex at height
        ``d >= 0`` lies between its values at the window's least and greatest ``k``."""
        a1, b1 = k1[t0], k1[t0]
        a2, b2 = k2[t0], k2[t0]
        for t in range(t0 + 1, t1):
            a1, b1 = min(a1, k1[t]), max(b1, k1[t])
            a2, b2 = min(a2, k2[t]), max(b2, k2[t])
        rx0, ry0, rx1, ry1 = rect[0], rect[1], rect[2], rect[3]
        m = 0
        for i in range(x2d.shape[0]):
            lo_x = lo_y = np.inf
            hi_x = hi_y = -np.inf
            for k in range(3):
                d = dh[i, k]
                x, y = x2d[i, k, 0], x2d[i, k, 1]
                lo_x = min(lo_x, x - max(d * a1, d * b1))
                hi_x = max(hi_x, x - min(d * a1, d * b1))
                lo_y = min(lo_y, y - max(d * a2, d * b2))
                hi_y = max(hi_y, y - min(d * a2, d * b2))
            if lo_x >= rx1 or hi_x <= rx0 or lo_y >= ry1 or hi_y <= ry0:
                continue
            if meets_cells(occ, rect, lo_x, lo_y, hi_x, hi_y):
                near[m] = i
                m += 1
        return m

    @jit
    def all_pieces(x2d, dh, normal, body, s, k1, k2, rect, quads, qi, occ, small, t0, cap):
        """Pieces of steps ``t0, ...``: (count, next step, output arrays), the small
        ones' areas into ``small`` (n_t, n_quads); stops before a step whose pieces
        do not fit in ``cap``."""
        n = x2d.shape[0]
        px = np.empty((n, 3))
        py = np.empty((n, 3))
        box = np.empty((n, 4))
        front = np.zeros(n, dtype=np.bool_)
        cand = np.empty(n, dtype=np.int64)
        head = np.full(_GRID_MAX, -1, dtype=np.int64)
        nxt = np.empty(n * _ENTRIES_PER_FAN, dtype=np.int64)
        ent = np.empty(n * _ENTRIES_PER_FAN, dtype=np.int64)
        ebucket = np.empty(n * _ENTRIES_PER_FAN, dtype=np.int64)
        wide = np.empty(n, dtype=np.int64)
        size = np.empty(n)
        near = np.empty(n, dtype=np.int64)
        n_near = np.zeros(1, dtype=np.int64)
        sub = np.empty(4)  # one body's fans' rectangle
        work = (px, py, box, front, cand, head, nxt, ent, ebucket, wide, size, near, n_near, sub)
        buf = np.empty((4, _MAX_VERTS, 2))  # polygons being clipped: two pairs of slots
        out = (
            np.empty(cap, dtype=np.int64), np.empty(cap, dtype=np.int64), np.empty(cap),
            np.empty(cap), np.empty(cap), np.empty(cap, dtype=np.int64),
            np.empty((cap, _MAX_VERTS, 2)), np.empty(cap, dtype=np.int64),
            np.empty(cap, dtype=np.int64),
        )  # fmt: skip
        cnt = 0
        t = t0
        w_end = t0
        while t < s.shape[0]:
            if t >= w_end:
                w_end = min(t + _WINDOW_STEPS, s.shape[0])
                n_near[0] = window_fans(x2d, dh, k1, k2, t, w_end, rect, occ, near)
            got = step_pieces(t, x2d, dh, normal, body, s, k1, k2, rect, quads, qi, occ,
                              work, buf, out, cnt)  # fmt: skip
            step_small = qi[4]  # this step's small pieces, kept once it is complete
            if got < 0:
                for e in range(head.shape[0]):  # left mid-step: clear the grid
                    head[e] = -1
                step_small[:] = 0.0
                break
            small[t, :] += step_small
            step_small[:] = 0.0
            cnt = got
            t += 1
        return cnt, t, out

    return all_pieces


def _kernel() -> Any | None:
    """The compiled pairing loop, or None (numba missing or ``LUSEE_SIM_BACKEND=numpy``)."""
    return compiled_once("lusee_geom.hole_light.pieces", _build_kernel)


def pieces_backend() -> str:
    """Which implementation :func:`hole_pieces` uses: ``"numba"`` or ``"numpy"``."""
    return "numpy" if _kernel() is None else "numba"


def _ccw(poly: NDArray[np.float64]) -> NDArray[np.float64]:
    """Convex polygons (k, m, 2), each counter-clockwise (reversed where not)."""
    poly = np.asarray(poly, dtype=float)
    e1, e2 = poly[:, 1] - poly[:, 0], poly[:, 2] - poly[:, 0]
    cw = e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0] < 0
    return np.where(cw[:, None, None], poly[:, ::-1], poly)


def _ccw_quads(plane: _Plane) -> NDArray[np.float64]:
    """The plane's cell corners (k, 4, 2), counter-clockwise."""
    return _ccw(plane.corners_2d)


def _occupancy(rect: NDArray[np.float64], qbox: NDArray[np.float64]) -> NDArray[np.int64]:
    """Summed-area table (side + 1, side + 1) of the squares of a
    :data:`_OCC_SIDE` grid over ``rect`` that meet a cell's box (conservatively:
    every square a box's corners fall in or between)."""
    side = _OCC_SIDE
    occ = np.zeros((side, side), dtype=np.int64)
    fx = side / (rect[2] - rect[0])
    fy = side / (rect[3] - rect[1])
    for x0, y0, x1, y1 in qbox:
        i0 = min(max(int((x0 - rect[0]) * fx), 0), side - 1)
        i1 = min(max(int((x1 - rect[0]) * fx), 0), side - 1)
        j0 = min(max(int((y0 - rect[1]) * fy), 0), side - 1)
        j1 = min(max(int((y1 - rect[1]) * fy), 0), side - 1)
        occ[j0 : j1 + 1, i0 : i1 + 1] = 1
    out = np.zeros((side + 1, side + 1), dtype=np.int64)
    out[1:, 1:] = occ.cumsum(axis=0).cumsum(axis=1)
    return out


def _cell_buckets(qbox: NDArray[np.float64]) -> tuple[NDArray, ...]:
    """The cells' boxes ``qbox`` (n, 4) and a :data:`_BUCKETS` x :data:`_BUCKETS`
    grid over their rectangle listing the cells each square meets: (qbox,
    start (side**2 + 1,), cells (m,), (x0, y0, buckets per metre along x, y,
    side))."""
    side = _BUCKETS
    lo, hi = qbox[:, :2].min(axis=0), qbox[:, 2:].max(axis=0)
    f = side / np.maximum(hi - lo, 1e-12)
    i0 = np.clip(((qbox[:, :2] - lo) * f).astype(np.int64), 0, side - 1)
    i1 = np.clip(((qbox[:, 2:] - lo) * f).astype(np.int64), 0, side - 1)
    members: list[list[int]] = [[] for _ in range(side * side)]
    for q, ((x0, y0), (x1, y1)) in enumerate(zip(i0, i1, strict=True)):
        for y in range(y0, y1 + 1):
            for x in range(x0, x1 + 1):
                members[y * side + x].append(q)
    start = np.concatenate([[0], np.cumsum([len(m) for m in members])]).astype(np.int64)
    cells = np.array([q for m in members for q in m], dtype=np.int64)
    geo = np.array([lo[0], lo[1], f[0], f[1], side])
    return writable(qbox), start, cells, geo


def _projection(plane: _Plane, s: NDArray[np.float64]) -> tuple[NDArray, NDArray]:
    c = s @ plane.normal
    safe = np.where(c > COS_MIN, c, 1.0)
    return (s @ plane.e1) / safe, (s @ plane.e2) / safe


def hole_pieces(
    fans: HoleFans,
    plane: _Plane,
    s: NDArray[np.float64],
    kernel: Any | None = "auto",
    small_m2: float = 0.0,
) -> HolePieces:
    """Polygons on the cells of ``plane`` where light may pass through holes.

    Parameters
    ----------
    fans : HoleFans
        The plane's hole fans (:attr:`lusee_geom.exact.PlaneGeometry.fans`).
    plane : _Plane
    s : (n_t, 3) float
        Unit sun vectors, body frame, all in front of the plane
        (``s @ plane.normal > COS_MIN``).
    kernel : optional
        ``"auto"``: the compiled loop when numba is available, else the
        vectorised fan pairing; ``None``: the vectorised pairing; or a kernel
        from ``_build_kernel`` (tests run it as plain Python).
    small_m2 : float [m2]
        Polygons smaller than this are not listed; their areas are summed per
        step and cell (``small_area``).

    Returns
    -------
    HolePieces
        One polygon per (pair of opposite fans of one body whose projections
        meet, cell), with positive area.
    """
    if isinstance(kernel, str):
        kernel = _kernel()
    if len(s) == 0:
        return _no_pieces(0, len(plane.cells))
    k1, k2 = _projection(plane, s)
    quads = _ccw_quads(plane)
    qbox = np.asarray(plane.bbox, dtype=float)
    rect = np.array([qbox[:, 0].min(), qbox[:, 1].min(), qbox[:, 2].max(), qbox[:, 3].max()])
    if kernel is None:
        return _without_small(_numpy_pieces(fans, plane, s, k1, k2, quads, qbox), small_m2)
    # the loop pairs body by body and wants the fans in body order
    body = np.asarray(fans.body, dtype=np.int64)
    order = np.argsort(body, kind="stable") if (np.diff(body) < 0).any() else None
    x2d, dh, normal = fans.x2d, fans.d, fans.normal
    if order is not None:
        x2d, dh, normal, body = x2d[order], dh[order], normal[order], body[order]
    # the rectangle, then the occupancy grid's squares per metre along each axis
    rect_occ = np.concatenate([rect, _OCC_SIDE / (rect[2:] - rect[:2])])
    args = (
        writable(x2d), writable(dh), writable(normal),
        np.require(body, dtype=np.int64, requirements=["C", "W"]),
        writable(s), writable(k1), writable(k2), rect_occ, writable(quads),
        (*_cell_buckets(qbox), np.zeros(len(qbox)), float(small_m2)), _occupancy(rect, qbox),
    )  # fmt: skip
    small = np.zeros((len(s), len(qbox)))
    parts = []
    t0, cap = 0, 4096
    while t0 < len(s):
        cnt, t1, out = kernel(*args, small, t0, cap)
        parts.append(tuple(np.array(a[:cnt]) for a in out))
        if t1 < len(s):  # stopped before a step whose pieces did not fit: more room
            cap *= 4
        t0 = t1
    cat = [np.concatenate([p[k] for p in parts]) for k in range(9)]
    width = max(1, int(cat[5].max()) if len(cat[5]) else 1)
    corners = cat[6][:, :width]
    corners[np.arange(width)[None, :] >= cat[5][:, None]] = 0.0  # unused slots
    front, back = cat[7].astype(np.intp), cat[8].astype(np.intp)
    if order is not None:
        front, back = order[front], order[back]
    return HolePieces(
        cat[0].astype(np.intp), cat[1].astype(np.intp), cat[2],
        np.stack([cat[3], cat[4]], axis=1), corners, cat[5].astype(np.intp), front, back, small,
    )  # fmt: skip


def _clip_polygons(pts, n, a, b):
    """Clip polygons ``pts`` (m, k, 2) with ``n`` (m,) vertices to the left of
    the lines ``a -> b`` (m, 2) each (Sutherland-Hodgman, vectorised)."""
    m, k, _ = pts.shape
    if m == 0 or k == 0:
        return pts, n
    idx = np.arange(k)
    valid = idx[None, :] < n[:, None]
    nxt = np.where(idx[None, :] + 1 < n[:, None], idx[None, :] + 1, 0)
    q = np.take_along_axis(pts, nxt[:, :, None], axis=1)
    e = b - a
    rel = pts - a[:, None, :]
    dp = e[:, None, 0] * rel[..., 1] - e[:, None, 1] * rel[..., 0]
    dq = np.take_along_axis(dp, nxt, axis=1)
    ip, iq = dp >= 0.0, dq >= 0.0
    cross = valid & (ip != iq)
    f = np.where(cross, dp / np.where(cross, dp - dq, 1.0), 0.0)
    out = np.empty((m, 2 * k, 2))
    out[:, 0::2] = pts
    out[:, 1::2] = pts + f[:, :, None] * (q - pts)
    keep = np.empty((m, 2 * k), dtype=bool)
    keep[:, 0::2] = valid & ip
    keep[:, 1::2] = cross
    n_out = keep.sum(axis=1)
    width = max(int(n_out.max()), 1)
    order = np.argsort(~keep, axis=1, kind="stable")[:, :width]
    return np.take_along_axis(out, order[:, :, None], axis=1), n_out


def _area_centroid(pts, n):
    """Signed areas (m,) [m2] and centroids (m, 2) of polygons ``pts`` (m, k, 2)."""
    k = pts.shape[1]
    idx = np.arange(k)
    valid = idx[None, :] < n[:, None]
    nxt = np.where(idx[None, :] + 1 < n[:, None], idx[None, :] + 1, 0)
    q = np.take_along_axis(pts, nxt[:, :, None], axis=1)
    p0 = pts[:, :1]
    a, b = pts - p0, q - p0
    cr = np.where(valid & (n[:, None] >= 3), a[..., 0] * b[..., 1] - b[..., 0] * a[..., 1], 0.0)
    a2 = cr.sum(axis=1)
    cx = (cr[:, :, None] * (a + b)).sum(axis=1)
    safe = np.where(a2 != 0.0, a2, 1.0)
    cen = p0[:, 0] + np.where((a2 != 0.0)[:, None], cx / (3.0 * safe[:, None]), 0.0)
    return 0.5 * a2, cen


def _numpy_pieces(fans, plane, s, k1, k2, quads, qbox) -> HolePieces:
    """:func:`hole_pieces` by the exact method's vectorised fan pairing."""
    from lusee_geom.exact import EXACT_CHUNK_ELEMENTS, _fan_pairs

    out: list[tuple] = []
    per = max(1, min(8, EXACT_CHUNK_ELEMENTS // max(1, 12 * len(fans.body))))
    todo = [np.arange(a, min(a + per, len(s))) for a in range(0, len(s), per)]
    while todo:
        chunk = todo.pop()
        fp = _fan_pairs(fans, plane, s, k1, k2, chunk)
        if fp is not None and fp.overflow:  # every pair is needed: fewer steps at a time
            if len(chunk) > 1:
                todo += [chunk[: len(chunk) // 2], chunk[len(chunk) // 2 :]]
                continue
            fp = _fan_pairs(fans, plane, s, k1, k2, chunk, pairs_max=1 << 62)
        if fp is None or len(fp.a) == 0:
            continue
        f = np.where(fp.front[fp.a], fp.a, fp.b)
        b = np.where(fp.front[fp.a], fp.b, fp.a)
        f, b = np.unique(np.stack([f, b]), axis=1)  # a pair met in several grid cells
        qf, qb = _ccw(fp.q[f]), _ccw(fp.q[b])
        spot, ns = qf, np.full(len(f), 3)
        for k in range(3):
            spot, ns = _clip_polygons(spot, ns, qb[:, k], qb[:, (k + 1) % 3])
        a2, _ = _area_centroid(spot, ns)
        ok = a2 > 0.0
        spot, ns, ti, f, b = spot[ok], ns[ok], fp.ti[f[ok]], f[ok], b[ok]
        if len(ti) == 0:
            continue
        valid = np.arange(spot.shape[1])[None, :] < ns[:, None]
        lo = np.where(valid[..., None], spot, np.inf).min(axis=1)
        hi = np.where(valid[..., None], spot, -np.inf).max(axis=1)
        si, ci = np.nonzero(
            (lo[:, None, 0] < qbox[None, :, 2])
            & (hi[:, None, 0] > qbox[None, :, 0])
            & (lo[:, None, 1] < qbox[None, :, 3])
            & (hi[:, None, 1] > qbox[None, :, 1])
        )
        piece, npc = spot[si], ns[si]
        for k in range(4):
            piece, npc = _clip_polygons(piece, npc, quads[ci, k], quads[ci, (k + 1) % 4])
        pa, cen = _area_centroid(piece, npc)
        ok = pa > 0.0
        fs, bs = fp.fi[f[si[ok]]], fp.fi[b[si[ok]]]
        out.append((chunk[ti[si[ok]]], ci[ok], pa[ok], cen[ok], piece[ok], npc[ok], fs, bs))
    if not out:
        return _no_pieces(len(s), len(qbox))
    width = max(p[4].shape[1] for p in out)
    corners = np.concatenate(
        [np.pad(p[4], ((0, 0), (0, width - p[4].shape[1]), (0, 0))) for p in out]
    )
    return HolePieces(
        np.concatenate([p[0] for p in out]).astype(np.intp),
        np.concatenate([p[1] for p in out]).astype(np.intp),
        np.concatenate([p[2] for p in out]),
        np.concatenate([p[3] for p in out]),
        corners,
        np.concatenate([p[5] for p in out]).astype(np.intp),
        np.concatenate([p[6] for p in out]).astype(np.intp),
        np.concatenate([p[7] for p in out]).astype(np.intp),
        np.zeros((len(s), len(qbox))),
    )


def _without_small(pc: HolePieces, small_m2: float) -> HolePieces:
    """``pc`` with its polygons under ``small_m2`` [m2] summed into ``small_area``."""
    small = pc.area < small_m2
    if not small.any():
        return pc
    area = pc.small_area.copy()
    np.add.at(area, (pc.step[small], pc.cell[small]), pc.area[small])
    keep = ~small
    return HolePieces(
        pc.step[keep], pc.cell[keep], pc.area[keep], pc.centroid[keep], pc.corners[keep],
        pc.n_corners[keep], pc.front[keep], pc.back[keep], area,
    )  # fmt: skip


def _no_pieces(n_t: int, n_cells: int) -> HolePieces:
    z = np.zeros(0, dtype=np.intp)
    return HolePieces(
        z, z, np.zeros(0), np.zeros((0, 2)), np.zeros((0, 1, 2)), z, z, z, np.zeros((n_t, n_cells))
    )
