"""Exact polygon shadows from silhouette loops: cost set by the silhouette, not the triangles.

The ``exact`` method of :func:`lusee_geom.shading.compute_shading` for CAD-scale
parts. Facts it rests on:

* For a closed, consistently oriented triangle surface (every directed edge
  ``a -> b`` matched by exactly one ``b -> a``), a line crossing the surface
  crosses it as often front-facing (``n . s > 0``) as back-facing, so a point
  of a cell plane is shadowed iff its ray toward the sun crosses a
  front-facing triangle. The *silhouette* (the edges between a front-facing
  and a back-facing face, oriented as the boundary of the front faces) is a
  set of closed loops; projected along the sun onto the plane (plane normal
  ``n`` with ``n . s > 0``) the front faces keep their orientation, so the
  winding number of the projected loops at a point equals the number of
  front faces over it. The shadow is where that winding number is positive
  (manifold3d's ``CrossSection`` with ``FillRule.Positive``). Winding numbers
  of several parts add, and every one is >= 0, so one fill over the loops of
  all parts is the union of their shadows. Loops whose bounding box misses a
  cell have winding 0 on it and are left out of that cell's fill.
* Faces in one plane (adjacent, normals within :data:`FLAT_COS_TOL`) share a
  front/back state, so edges inside a flat region are never silhouette and
  are dropped once, up front: on a tessellated CAD part most edges are.
* Convex parts (:func:`convex_hull_mesh`, a verified test: every face on the
  hull, and the faces covering it) are replaced by their convex hull
  (:func:`scipy.spatial.ConvexHull`): its silhouette is one loop.
* Any other triangle set, open (faces missing), non-manifold or
  inconsistently wound (:func:`open_surface`): each projected triangle
  oriented counter-clockwise, the winding number at a point is the number of
  triangles over it. Edges between two faces cancel unless the projection
  folds there, so the loops are the fold (silhouette) edges, twice, and the
  boundary edges, once: the cost is set by the silhouette and the holes, not
  the triangle count, and light through a hole passes, as between the
  triangles themselves. Where the part can be closed by fans over its holes
  (:func:`hole_fans`), its shadow is that of the closed surface (its
  silhouette) less the fans: a fan's triangle is subtracted only where it
  could matter, over a fan facing the other way (see
  :mod:`lusee_geom.exact`).
* Parts that cross a cell plane are trimmed there by manifold3d first
  (:func:`lusee_geom.shading._trim_solid`).

Loop chaining is vectorised over a chunk of steps: successors by sorting edge
ends against edge starts, cycles by :func:`scipy.sparse.csgraph` (connected
components, then one depth-first traversal of a single path that runs
through every cycle in turn, which lists each cycle in order).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
import trimesh
from numpy.typing import NDArray
from scipy.sparse import csgraph

__all__ = [
    "CONVEX_REL_TOL",
    "FLAT_COS_TOL",
    "OPEN_CONVEX_MAX_MISSING",
    "ClosedSurface",
    "chain_loops",
    "closed_surface",
    "components",
    "convex_hull_mesh",
    "hole_fans",
    "is_closed_oriented",
    "open_surface",
    "silhouette_edges",
]

#: A part is convex when every vertex and every face centroid lies within this
#: fraction of its bounding-box diagonal of its convex hull's boundary [-]
#: (1e-7: 0.1 um on a 1 m part; float32 vertex rounding is 6e-8 relative). The
#: shadow of the hull then differs from the part's by at most this distance
#: times the shadow's perimeter.
CONVEX_REL_TOL = 1e-7

#: A mesh that passes the convexity test is taken as its hull only when its faces
#: cover the hull's area to within this fraction [-] (rounding): a convex part with
#: faces missing lets light through its holes and is shaded as it is (an open
#: part, :func:`open_surface`), not as its hull; a tube without caps is not its hull.
OPEN_CONVEX_MAX_MISSING = 1e-9

#: Adjacent faces whose unit normals satisfy ``1 - n0 . n1 <= FLAT_COS_TOL`` are one
#: flat region (one front/back state) [-]: angle <= 1.4e-6 rad. A face within
#: that angle of grazing the sun can be classed with its region instead of by
#: its own normal, which moves the shadow by at most 1.4e-6 of its area.
FLAT_COS_TOL = 1e-12

#: Point x hull-facet distances evaluated at once by the convexity test ...
_TEST_ELEMENTS = 1 << 22
#: ... and at most in all (a few seconds here); a bigger part is not tested.
_CONVEX_TEST_MAX_ELEMENTS = 1 << 30


# --------------------------------------------------------------------------------------
# Part tests and repairs
# --------------------------------------------------------------------------------------


def _hull(points: NDArray[np.float64]):
    from scipy.spatial import ConvexHull, QhullError

    try:
        return ConvexHull(points)
    except (QhullError, ValueError):
        return None


#: The convexity pre-test looks at the planes of about this many faces (the
#: largest and a random choice, among faces not much smaller than the part) ...
_PRETEST_FACES = 32
#: ... and calls a part non-convex when vertices lie on both sides of one of them,
#: farther than this times the bounding-box diagonal (a pocket, a bore, a slot:
#: far above any tolerance of the full test, :data:`CONVEX_REL_TOL`).
_PRETEST_REL_DEPTH = 1e-3


def _clearly_not_convex(points: NDArray[np.float64], tri: NDArray[np.float64]) -> bool:
    """True when some large face's plane has ``points`` well on both sides: no
    convex body has that, whatever the faces' winding (every face plane of a
    convex body supports it). Lets most CAD parts skip the hull (seconds at a
    million triangles)."""
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    area2 = np.linalg.norm(n, axis=1)  # twice the area [m2]
    diag = float(np.linalg.norm(points.max(axis=0) - points.min(axis=0)))
    # faces at least 1e-3 diagonals across: their planes tilt from the hull's by at
    # most 2 * CONVEX_REL_TOL / 1e-3, so a convex part never fails the test
    big = np.flatnonzero(area2 >= 2.0 * (1e-3 * diag) ** 2)
    if big.size == 0:
        return False
    rng = np.random.default_rng(0)
    largest = big[np.argsort(area2[big])[::-1][: _PRETEST_FACES // 2]]
    top = np.unique(np.concatenate([largest, rng.choice(big, min(len(big), _PRETEST_FACES))]))
    unit = n[top] / area2[top, None]
    depth = _PRETEST_REL_DEPTH * diag
    per = max(1, _TEST_ELEMENTS // len(top))
    above = np.zeros(len(top), dtype=bool)
    below = np.zeros(len(top), dtype=bool)
    offset = np.einsum("ij,ij->i", unit, tri[top, 0])
    for a in range(0, len(points), per):
        h = points[a : a + per] @ unit.T - offset  # (m, faces) heights over the planes
        above |= (h > depth).any(axis=0)
        below |= (h < -depth).any(axis=0)
        if (above & below).any():
            return True
    return False


def _hole_area_lower_bound(v: NDArray[np.float64], f: NDArray[np.int64]) -> float:
    """Sum over the boundary loops of ``f`` of their vector areas' norms [m2].

    Any surface spanning a closed loop has at least the loop's vector area
    (``|1/2 sum p_i x p_{i+1}|``, its largest projected area), so a convex part
    with these holes misses at least this much of its hull (the hull's patch
    over each hole spans it). Boundary edges are taken as their faces direct
    them and summed per connected chain of them; where windings disagree the
    sum may cancel, which only makes the bound smaller (the hull test then
    decides)."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    he = _halfedges(f)
    key = np.sort(he, axis=1)
    _, inv, count = np.unique(
        key[:, 0] * np.int64(len(v)) + key[:, 1], return_inverse=True, return_counts=True
    )
    b = he[count[inv.ravel()] == 1]
    if len(b) == 0:
        return 0.0
    n = len(v)
    graph = coo_matrix((np.ones(len(b)), (b[:, 0], b[:, 1])), shape=(n, n))
    _, label = connected_components(graph, directed=False)
    comp = label[b[:, 0]]
    ref = np.zeros((int(comp.max()) + 1, 3))
    ref[comp] = v[b[:, 0]]  # a point of each chain: small loops far from the origin
    p, q = v[b[:, 0]] - ref[comp], v[b[:, 1]] - ref[comp]
    area = np.zeros_like(ref)
    np.add.at(area, comp, 0.5 * np.cross(p, q))
    return float(np.linalg.norm(area, axis=1).sum())


def convex_hull_mesh(mesh: trimesh.Trimesh) -> trimesh.Trimesh | None:
    """The convex hull of ``mesh`` as a closed outward mesh, when ``mesh`` is convex.

    Convex means: every vertex and every face centroid is within
    :data:`CONVEX_REL_TOL` times the bounding-box diagonal of the hull's
    boundary (so every face lies on the hull), and the faces cover at least
    ``1 - OPEN_CONVEX_MAX_MISSING`` of the hull's area (all of it, to rounding:
    a convex mesh with faces missing is not its hull).

    Parameters
    ----------
    mesh : trimesh.Trimesh
        A part [m], watertight or not.

    Returns
    -------
    trimesh.Trimesh or None
        The hull (float64, faces oriented outward), or None when the test fails
        (or the vertices are flat: no 3D hull).
    """
    v = np.asarray(mesh.vertices, dtype=float)
    f = np.asarray(mesh.faces, dtype=np.int64)
    if len(v) < 4 or len(f) == 0:
        return None
    used = v[np.unique(f)]
    if _clearly_not_convex(used, v[f]):
        return None
    # holes that no convex part could have (before the hull: seconds at 1 M points)
    area_mesh = float(mesh.area)
    missing = _hole_area_lower_bound(v, f)
    if area_mesh + missing <= 0 or missing > OPEN_CONVEX_MAX_MISSING * (area_mesh + missing):
        return None
    hull = _hull(used)
    if hull is None:
        return None
    diag = float(np.linalg.norm(used.max(axis=0) - used.min(axis=0)))
    tol = CONVEX_REL_TOL * diag
    eq = hull.equations  # (h, 4): unit outward normal, offset; inside: n.x + c <= 0
    tri = used[hull.simplices]
    normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    simp = hull.simplices.copy()
    flip = np.einsum("ij,ij->i", normal, eq[:, :3]) < 0
    simp[flip] = simp[flip][:, [0, 2, 1]]
    out = trimesh.Trimesh(used, simp, process=False)
    # the faces must cover the hull (cheap, first: open meshes fail here) ...
    area_hull = float(out.area)
    if area_hull <= 0 or area_mesh < (1.0 - OPEN_CONVEX_MAX_MISSING) * area_hull:
        return None
    # ... and lie on it; the test costs points x hull facets: past a budget the part
    # is not taken as convex (the other routes are exact too, only dearer per step)
    centroids = v[f].mean(axis=1)
    if (len(used) + len(centroids)) * len(eq) > _CONVEX_TEST_MAX_ELEMENTS:
        return None
    rng = np.random.default_rng(0)  # a random sample first: most non-convex parts fail it
    sample = [centroids[rng.integers(0, len(centroids), min(len(centroids), 256))]]
    per = max(1, _TEST_ELEMENTS // len(eq))
    for pts in (*sample, used, centroids):
        for a in range(0, len(pts), per):
            dist = pts[a : a + per] @ eq[:, :3].T + eq[:, 3]
            m = dist.max(axis=1)
            if (m < -tol).any() or (m > tol).any():
                return None
    return out


def components(mesh: trimesh.Trimesh) -> list[trimesh.Trimesh]:
    """Connected components of ``mesh`` (faces sharing a vertex), each with its
    own compact vertex array; ``[mesh]`` when there is one."""
    f = np.asarray(mesh.faces, dtype=np.int64)
    nv = len(mesh.vertices)
    e = f[:, [0, 1, 1, 2]].reshape(-1, 2)
    g = sp.csr_matrix((np.ones(len(e), dtype=np.int8), (e[:, 0], e[:, 1])), shape=(nv, nv))
    _, label = csgraph.connected_components(g, directed=False)
    face_label = label[f[:, 0]]
    if len(np.unique(face_label)) <= 1:
        return [mesh]
    v = np.asarray(mesh.vertices, dtype=float)
    order = np.argsort(face_label, kind="stable")
    bounds = np.flatnonzero(np.diff(face_label[order])) + 1
    out = []
    for idx in np.split(order, bounds):
        used, inv = np.unique(f[idx], return_inverse=True)
        out.append(trimesh.Trimesh(v[used], inv.reshape(-1, 3), process=False))
    return out


def _halfedges(faces: NDArray[np.int64]) -> NDArray[np.int64]:
    """(3f, 2) directed edges of the faces, face ``i`` giving rows 3i .. 3i + 2."""
    return faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2)


def is_closed_oriented(faces: NDArray[np.int64], n_vertices: int) -> bool:
    """True when every directed edge appears once and its reverse once (closed,
    consistently oriented, edge-manifold)."""
    he = _halfedges(np.asarray(faces, dtype=np.int64))
    key = he[:, 0] * n_vertices + he[:, 1]
    ks = np.sort(key)
    if len(ks) == 0 or (ks[1:] == ks[:-1]).any():
        return False
    twin = he[:, 1] * n_vertices + he[:, 0]
    pos = np.searchsorted(ks, twin)
    pos = np.minimum(pos, len(ks) - 1)
    return bool((ks[pos] == twin).all())


def hole_fans(mesh: trimesh.Trimesh) -> tuple[trimesh.Trimesh, int] | None:
    """``mesh`` closed by a fan over every boundary loop, whatever the holes' size.

    Boundary edges (directed edges without a reverse) are chained into loops
    (:func:`chain_loops`; at a vertex where two holes touch, any pairing gives
    closed loops, then split at repeated vertices into simple loops); a
    triangular hole gets its reversed triangle, a longer loop ``l0 .. lk`` a
    fan ``(c, l[i+1], l[i])`` around a new vertex ``c`` at its centroid (these
    contain the reverses of its edges and add no chord that could repeat an
    existing edge).

    Returns
    -------
    (trimesh.Trimesh, int) or None
        The closed, oriented mesh (:func:`is_closed_oriented`; ``mesh`` itself
        when already closed), its faces being ``mesh``'s followed by the fans,
        and the number of ``mesh``'s faces; None when the mesh cannot be closed
        so (a directed edge twice, or the fans do not close it).
    """
    v = np.asarray(mesh.vertices, dtype=float)
    f = np.asarray(mesh.faces, dtype=np.int64)
    nv = len(v)
    if len(f) < 4:
        return None
    he = _halfedges(f)
    key = he[:, 0] * nv + he[:, 1]
    order = np.argsort(key)
    ks = key[order]
    if (ks[1:] == ks[:-1]).any():
        return None  # a directed edge twice: not orientable as given
    twin = he[:, 1] * nv + he[:, 0]
    pos = np.minimum(np.searchsorted(ks, twin), len(ks) - 1)
    open_ = ks[pos] != twin
    if not open_.any():
        return mesh, len(f)
    a, b = he[open_, 0], he[open_, 1]
    if not np.array_equal(np.sort(a), np.sort(b)):
        return None
    seq, ptr = chain_loops(a, b)
    loops = [s for i in range(len(ptr) - 1) for s in _simple_loops(a[seq[ptr[i] : ptr[i + 1]]])]
    tri_holes = [lp for lp in loops if len(lp) == 3]
    big = [lp for lp in loops if len(lp) > 3]
    added = [np.array(tri_holes, dtype=np.int64).reshape(-1, 3)[:, [0, 2, 1]]]
    centres = np.array([v[lp].mean(axis=0) for lp in big]).reshape(-1, 3)
    for j, lp in enumerate(big):  # a fan around the loop's centroid: no new chords
        added.append(np.stack([np.full(len(lp), nv + j), np.roll(lp, -1), lp], axis=1))
    closed_f = np.concatenate([f, *added])
    v2 = np.concatenate([v, centres])
    if not is_closed_oriented(closed_f, len(v2)):
        return None
    return trimesh.Trimesh(v2, closed_f, process=False), len(f)


def hole_triangles(
    mesh: trimesh.Trimesh, fans: tuple[trimesh.Trimesh, int] | str | None = "find"
) -> tuple[NDArray[np.float64], NDArray[np.int64]] | None:
    """Triangles that close every hole of ``mesh`` inside the hole itself.

    The boundary loops of :func:`hole_fans`, each triangulated by ear clipping in
    the plane that fits it best (Newell's normal), oriented as :func:`hole_fans`
    orients its fans (the loop reversed). Unlike a fan around the loop's
    centroid, whose triangles leave a hole that is not star-shaped about it
    (a long sliver hole along a rod), these cover the hole once: a triangle's
    shadow is shadow of the hole. A loop that does not clip (its projection
    crosses itself) keeps the centroid fan.

    Parameters
    ----------
    mesh : trimesh.Trimesh
    fans : optional
        :func:`hole_fans` of ``mesh`` when already found.

    Returns
    -------
    (vertices (m, 3) float [m], faces (k, 3) int) or None
        The triangles alone (a soup over ``mesh``'s vertices and the centroids of
        the loops that kept a fan); None when :func:`hole_fans` cannot close the
        mesh. No triangles for a closed mesh.
    """
    got = hole_fans(mesh) if isinstance(fans, str) else fans
    if got is None:
        return None
    closed, n_faces = got
    v = np.asarray(closed.vertices, dtype=float)
    fans = np.asarray(closed.faces, dtype=np.int64)[n_faces:]
    if len(fans) == 0:
        return v, fans
    nv = len(mesh.vertices)
    out = [fans[fans.max(axis=1) < nv]]  # the triangular holes
    centre = fans[:, 0] >= nv
    for c in np.unique(fans[centre, 0]):
        fan = fans[fans[:, 0] == c]  # (c, l[i+1], l[i]): the reversed loop is fan[:, 1]
        loop = _loop_from_fan(fan)
        tris = None if loop is None else _ear_clip(v, loop)
        out.append(fan if tris is None else tris)
    return v, np.concatenate(out)


def _loop_from_fan(fan: NDArray[np.int64]) -> NDArray[np.int64] | None:
    """The loop a centroid fan ``(c, a, b)`` closes, in the fans' orientation (each
    fan's ``b`` follows its ``a``: the hole's boundary reversed)."""
    nxt = {int(a): int(b) for _, a, b in fan}
    start = int(fan[0, 1])
    loop = [start]
    while len(loop) <= len(fan):
        k = nxt.get(loop[-1])
        if k is None:
            return None
        if k == start:
            break
        loop.append(k)
    return np.array(loop, dtype=np.int64) if len(loop) == len(fan) else None


def _ear_clip(v: NDArray[np.float64], loop: NDArray[np.int64]) -> NDArray[np.int64] | None:
    """Ear-clipping triangulation of the 3D loop ``v[loop]`` in its best-fit plane,
    the triangles' orientation that of the loop; None when it does not clip."""
    p = v[loop]
    q = np.roll(p, -1, axis=0)
    normal = np.array(
        [
            np.sum((p[:, 1] - q[:, 1]) * (p[:, 2] + q[:, 2])),
            np.sum((p[:, 2] - q[:, 2]) * (p[:, 0] + q[:, 0])),
            np.sum((p[:, 0] - q[:, 0]) * (p[:, 1] + q[:, 1])),
        ]
    )  # Newell: the loop turns counter-clockwise about it
    norm = np.linalg.norm(normal)
    if norm == 0.0:
        return None
    normal /= norm
    e1 = p[1] - p[0] - np.dot(p[1] - p[0], normal) * normal
    if np.linalg.norm(e1) == 0.0:
        return None
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(normal, e1)
    xy = np.stack([(p - p[0]) @ e1, (p - p[0]) @ e2], axis=1)
    idx = list(range(len(loop)))
    tris = []

    def cross(o, a, b) -> float:
        return float((a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0]))

    guard = 0
    while len(idx) > 3 and guard < 4 * len(loop) ** 2:
        guard += 1
        clipped = False
        for k in range(len(idx)):
            i0, i1, i2 = idx[k - 1], idx[k], idx[(k + 1) % len(idx)]
            a, b, c = xy[i0], xy[i1], xy[i2]
            if cross(a, b, c) <= 0.0:
                continue  # reflex or flat: not an ear
            inside = False
            for j in idx:
                if j in (i0, i1, i2):
                    continue
                pt = xy[j]
                if cross(a, b, pt) >= 0.0 and cross(b, c, pt) >= 0.0 and cross(c, a, pt) >= 0.0:
                    inside = True
                    break
            if inside:
                continue
            tris.append((loop[i0], loop[i1], loop[i2]))
            del idx[k]
            clipped = True
            break
        if not clipped:
            return None
    if len(idx) != 3 or cross(xy[idx[0]], xy[idx[1]], xy[idx[2]]) <= 0.0:
        return None
    tris.append((loop[idx[0]], loop[idx[1]], loop[idx[2]]))
    return np.array(tris, dtype=np.int64)


def _simple_loops(loop: NDArray[np.int64]) -> list[NDArray[np.int64]]:
    """Split a closed vertex sequence at repeated vertices into simple loops of at
    least 3 vertices (shorter pieces, back-and-forth edges, are dropped: they
    bound no area)."""
    if len(np.unique(loop)) == len(loop):
        return [loop] if len(loop) >= 3 else []
    out, stack, where = [], [], {}
    for x in loop.tolist():
        if x in where:
            k = where[x]
            piece = stack[k:]
            for y in piece[1:]:
                del where[y]
            del stack[k + 1 :]
            if len(piece) >= 3:
                out.append(np.array(piece, dtype=np.int64))
        else:
            where[x] = len(stack)
            stack.append(x)
    if len(stack) >= 3:
        out.append(np.array(stack, dtype=np.int64))
    return out


# --------------------------------------------------------------------------------------
# Loops
# --------------------------------------------------------------------------------------


def chain_loops(
    start: NDArray[np.int64], end: NDArray[np.int64]
) -> tuple[NDArray[np.intp], NDArray[np.intp]]:
    """Order directed edges ``start[i] -> end[i]`` into closed loops.

    The edges must be balanced (every node starts as many edges as it ends;
    where a node has several, any pairing is used).

    Parameters
    ----------
    start, end : (n,) int
        Node keys.

    Returns
    -------
    seq : (n,) int
        Edge indices, loop after loop, each loop in order.
    ptr : (n_loops + 1,) int
        Loop ``j`` is ``seq[ptr[j] : ptr[j + 1]]``.

    Raises
    ------
    ValueError
        Unbalanced edges.
    """
    n = len(start)
    if n == 0:
        return np.zeros(0, dtype=np.intp), np.zeros(1, dtype=np.intp)
    order_s = np.argsort(start, kind="stable")
    order_e = np.argsort(end, kind="stable")
    if not np.array_equal(start[order_s], end[order_e]):
        raise ValueError("edges do not form closed loops")
    nxt = np.empty(n, dtype=np.intp)
    nxt[order_e] = order_s
    g = sp.csr_matrix((np.ones(n, dtype=np.int8), (np.arange(n), nxt)), shape=(n, n))
    _, label = csgraph.connected_components(g, directed=True, connection="weak")
    _, head = np.unique(label, return_index=True)
    # one path through every loop: the last edge of loop i leads to the head of loop
    # i + 1 instead of its own head, and a root (node n) leads to the first head;
    # a depth-first traversal from the root then walks the loops in order
    prev = np.empty(n, dtype=np.intp)
    prev[nxt] = np.arange(n)
    succ = nxt.copy()
    succ[prev[head[:-1]]] = head[1:]
    src = np.concatenate([np.delete(np.arange(n), prev[head[-1]]), [n]])
    dst = np.concatenate([np.delete(succ, prev[head[-1]]), [head[0]]])
    tree = sp.csr_matrix((np.ones(len(src), dtype=np.int8), (src, dst)), shape=(n + 1, n + 1))
    seq = csgraph.depth_first_order(tree, n, directed=True, return_predecessors=False)[1:]
    lab = label[seq]
    ptr = np.concatenate([[0], np.flatnonzero(lab[1:] != lab[:-1]) + 1, [n]])
    return seq.astype(np.intp), ptr.astype(np.intp)


@dataclass(frozen=True)
class ClosedSurface:
    """A triangle surface (possibly several parts) reduced to its candidate
    silhouette edges, in one plane's coordinates.

    Closed oriented parts (:func:`closed_surface`) and open ones
    (:func:`open_surface`) share this form. Each candidate edge joins vertices
    ``a`` and ``b`` and sits between flat regions ``g0`` and ``g1``; at a sun
    vector where ``f0``, ``f1`` say whether those regions face the sun (1) or
    not (0), the edge enters the shadow loops ``m = c0 * f0 + c1 * f1 + c2``
    times, as ``a -> b`` when ``m > 0`` and as ``b -> a`` when ``m < 0``.

    Attributes
    ----------
    x2d : (V, 2) float [m]
        In-plane coordinates of the vertices.
    d : (V,) float [m]
        Height of each vertex above the plane.
    normals : (G, 3) float
        Unit normal of each flat region (body frame).
    a, b : (E,) int
        Candidate edges.
    g0, g1 : (E,) int
        The regions on either side (``g1 = g0`` for an edge of one face only).
    c0, c1, c2 : (E,) int8
        The edge's multiplicity rule. A closed surface (``a -> b`` an edge of a
        face of ``g0``, ``b -> a`` of ``g1``) has ``(1, -1, 0)``: its
        silhouette, oriented as the boundary of the front faces.
    """

    x2d: NDArray[np.float64]
    d: NDArray[np.float64]
    normals: NDArray[np.float64]
    a: NDArray[np.int64]
    b: NDArray[np.int64]
    g0: NDArray[np.int64]
    g1: NDArray[np.int64]
    c0: NDArray[np.int8]
    c1: NDArray[np.int8]
    c2: NDArray[np.int8]

    @property
    def n_vertices(self) -> int:
        return len(self.x2d)

    @staticmethod
    def concatenate(items: list[ClosedSurface]) -> ClosedSurface | None:
        """One surface holding all of ``items`` (vertex and region ids offset)."""
        if not items:
            return None
        if len(items) == 1:
            return items[0]
        voff = np.cumsum([0] + [it.n_vertices for it in items])
        goff = np.cumsum([0] + [len(it.normals) for it in items])

        def cat(name: str, off=None):
            if off is None:
                return np.concatenate([getattr(it, name) for it in items])
            return np.concatenate(
                [getattr(it, name) + o for it, o in zip(items, off, strict=False)]
            )

        return ClosedSurface(
            cat("x2d"), cat("d"), cat("normals"), cat("a", voff), cat("b", voff),
            cat("g0", goff), cat("g1", goff), cat("c0"), cat("c1"), cat("c2"),
        )  # fmt: skip


def closed_surface(
    vertices: NDArray[np.float64],
    faces: NDArray[np.int64],
    origin: NDArray[np.float64],
    normal: NDArray[np.float64],
    e1: NDArray[np.float64],
    e2: NDArray[np.float64],
    layers: int = 1,
) -> ClosedSurface:
    """Prepare a closed oriented mesh (:func:`is_closed_oriented`) for one plane.

    Parameters
    ----------
    vertices : (V, 3) float [m]
    faces : (F, 3) int
    origin, normal, e1, e2 : (3,) float
        The plane: a point [m], its unit normal (sun side) and in-plane axes.

    layers : {1, 2}
        1: the loops' winding number is the number of front faces over a
        point; 2: the number of all faces (front and back, each silhouette
        edge twice), to subtract faces from (:class:`lusee_geom.exact.HoleFans`).

    Returns
    -------
    ClosedSurface
    """
    v = np.asarray(vertices, dtype=float)
    f = np.asarray(faces, dtype=np.int64)
    nv = len(v)
    fn = _unit_face_normals(v, f)
    he = _halfedges(f)
    face_of = np.repeat(np.arange(len(f)), 3)
    key = he[:, 0] * nv + he[:, 1]
    order = np.argsort(key)
    twin_key = he[:, 1] * nv + he[:, 0]
    twin = order[np.searchsorted(key[order], twin_key)]
    one = np.flatnonzero(he[:, 0] < he[:, 1])  # one half-edge per undirected edge
    f0, f1 = face_of[one], face_of[twin[one]]
    flat = np.einsum("ij,ij->i", fn[f0], fn[f1]) >= 1.0 - FLAT_COS_TOL
    group, rep = _flat_regions(len(f), f0[flat], f1[flat])
    g0, g1 = group[f0], group[f1]
    keep = g0 != g1
    n_e = int(keep.sum())
    x2d, d = _plane_coordinates(v, origin, normal, e1, e2)
    return ClosedSurface(
        x2d,
        d,
        fn[rep],
        he[one[keep], 0],
        he[one[keep], 1],
        g0[keep],
        g1[keep],
        np.full(n_e, layers, dtype=np.int8),
        np.full(n_e, -layers, dtype=np.int8),
        np.zeros(n_e, dtype=np.int8),
    )


def _plane_coordinates(v, origin, normal, e1, e2) -> tuple[NDArray, NDArray]:
    rel = v - origin
    return np.stack([rel @ e1, rel @ e2], axis=1), rel @ normal


def _flat_regions(
    n_faces: int, f0: NDArray[np.int64], f1: NDArray[np.int64]
) -> tuple[NDArray[np.intp], NDArray[np.intp]]:
    """Flat regions: faces joined through the flat edges ``f0[i] -- f1[i]``.

    Returns ``group`` (F,), the region of each face, and ``rep`` (G,), a face of
    each region (whose normal is the region's)."""
    g = sp.csr_matrix((np.ones(len(f0), dtype=np.int8), (f0, f1)), shape=(n_faces, n_faces))
    _, group = csgraph.connected_components(g, directed=False)
    _, rep = np.unique(group, return_index=True)
    return group, rep


def _unit_face_normals(v: NDArray[np.float64], f: NDArray[np.int64]) -> NDArray[np.float64]:
    """(F, 3) unit normals by the right-hand rule, 0 for a zero-area face."""
    tri = v[f]
    fn = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    norm = np.linalg.norm(fn, axis=1)
    return np.where(norm[:, None] > 0, fn / np.where(norm > 0, norm, 1.0)[:, None], 0.0)


def open_surface(
    vertices: NDArray[np.float64],
    faces: NDArray[np.int64],
    origin: NDArray[np.float64],
    normal: NDArray[np.float64],
    e1: NDArray[np.float64],
    e2: NDArray[np.float64],
) -> ClosedSurface:
    """Prepare any triangle set (open, non-manifold, inconsistently wound) for one plane.

    The shadow of a set of triangles is where at least one of them lies
    between the point and the sun. Orient every projected triangle
    counter-clockwise (a face keeps its vertex order when it faces the sun,
    ``sigma = +1``, and is reversed when it does not, ``sigma = -1``): the
    winding number of all their boundaries at a point is then the number of
    triangles over it, >= 0, and the shadow is where it is positive. Edges
    shared by two faces cancel unless the faces' projections fold over the
    edge, so only these are kept, with the multiplicity the faces give them:
    an undirected edge ``lo -> hi`` taken in direction ``w = +-1`` by each
    face it bounds enters ``sum(w * sigma)`` times (silhouette edges twice,
    edges of one face once, never for a flat interior edge). Coplanar faces
    that meet with consistent winding are one flat region (one state, as in
    :func:`closed_surface`); every other edge of two faces, and every edge of
    one or of three or more faces, is a candidate. Nothing is filled or
    repaired: light through a hole passes, exactly as it would between the
    triangles of the mesh as given.

    Parameters
    ----------
    vertices : (V, 3) float [m]
    faces : (F, 3) int
    origin, normal, e1, e2 : (3,) float
        The plane: a point [m], its unit normal (sun side) and in-plane axes.

    Returns
    -------
    ClosedSurface
        With each edge's rule ``m = c0 f0 + c1 f1 + c2`` (``sigma = 2 f - 1``).
    """
    v = np.asarray(vertices, dtype=float)
    f = np.asarray(faces, dtype=np.int64)
    nv = len(v)
    fn = _unit_face_normals(v, f)
    he = _halfedges(f)
    face_of = np.repeat(np.arange(len(f)), 3)
    lo, hi = np.minimum(he[:, 0], he[:, 1]), np.maximum(he[:, 0], he[:, 1])
    w = np.where(he[:, 0] < he[:, 1], 1, -1).astype(np.int8)
    key = lo * nv + hi
    order = np.argsort(key, kind="stable")
    ks = key[order]
    first = np.concatenate([[True], ks[1:] != ks[:-1]])
    start = np.flatnonzero(first)
    count = np.diff(np.concatenate([start, [len(ks)]]))
    pair = start[count == 2]
    h0, h1 = order[pair], order[pair + 1]
    f0, f1 = face_of[h0], face_of[h1]
    flat = (w[h0] != w[h1]) & (np.einsum("ij,ij->i", fn[f0], fn[f1]) >= 1.0 - FLAT_COS_TOL)
    group, rep = _flat_regions(len(f), f0[flat], f1[flat])
    # edges of two faces in different regions (or folded within one): the pair rule
    g0, g1 = group[f0], group[f1]
    w0, w1 = w[h0], w[h1]
    keep = (g0 != g1) | (w0 == w1)
    single = order[np.repeat(count != 2, count)]  # edges of one face, or of 3 or more
    ws = w[single]
    gs = group[face_of[single]]
    x2d, d = _plane_coordinates(v, origin, normal, e1, e2)
    return ClosedSurface(
        x2d,
        d,
        fn[rep],
        np.concatenate([lo[h0[keep]], lo[single]]),
        np.concatenate([hi[h0[keep]], hi[single]]),
        np.concatenate([g0[keep], gs]),
        np.concatenate([g1[keep], gs]),
        np.concatenate([2 * w0[keep], 2 * ws]).astype(np.int8),
        np.concatenate([2 * w1[keep], np.zeros(len(ws), dtype=np.int8)]).astype(np.int8),
        np.concatenate([-(w0[keep] + w1[keep]), -ws]).astype(np.int8),
    )


def silhouette_edges(
    surf: ClosedSurface, s: NDArray[np.float64]
) -> tuple[NDArray[np.intp], NDArray[np.int64], NDArray[np.int64]]:
    """Oriented shadow-boundary edges of ``surf`` for each sun vector of ``s`` (T, 3).

    Returns
    -------
    step, start, end : (n,) int
        The step (row of ``s``) of each edge and its start and end vertices,
        each edge repeated as often as its rule says (:class:`ClosedSurface`):
        for a closed surface, the silhouette oriented as the boundary of the
        front-facing faces.
    """
    front = ((surf.normals @ s.T) > 0.0).view(np.int8)  # (G, T)
    m = surf.c0[:, None] * front[surf.g0] + surf.c1[:, None] * front[surf.g1]
    m += surf.c2[:, None]
    e, t = np.nonzero(m)
    mult = m[e, t]
    rep = np.abs(mult)
    if (rep > 1).any():
        e, t, mult = np.repeat(e, rep), np.repeat(t, rep), np.repeat(mult, rep)
    fwd = mult > 0
    a, b = surf.a[e], surf.b[e]
    return t, np.where(fwd, a, b), np.where(fwd, b, a)
