"""Conservative occluder proxies: few-vertex convex bodies that contain a part.

The shadow of a body is contained in the shadow of any body that contains it,
so a small set of convex proxies per part (boxes, or the part's own hull when
it is convex and small) gives, at every sun direction, a region of the cell
planes outside which nothing can be shadowed. The ray-traced masks and the
sampled lit fractions of :mod:`lusee_geom.shading` trace rays only inside
that region, so their cost follows the shadowed area, not the triangle count.

Construction (once per part, independent of the sun and of the cells): a
*box tree*. The part's triangles are bounded by a box, the tighter of the
axis-aligned one and the one along the principal axes of the vertices (both
contain every vertex, hence every triangle); a box is split in two by the
median triangle centroid along its longest axis when the two child boxes
(each bounding all vertices of its triangles) together hold at most
:data:`SPLIT_GAIN` of the parent's volume, down to :data:`MAX_DEPTH` levels.
Every triangle lies in (at least) one leaf box, so the union of leaf boxes
contains the part. A convex part with at most :data:`MAX_HULL_VERTICES`
vertices is its own proxy (exact). Boxes are grown by :data:`PAD_M`, which
covers float32 rounding of the ray tracer's copy of the vertices.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import trimesh
from numpy.typing import NDArray

__all__ = ["MAX_DEPTH", "MAX_HULL_VERTICES", "PAD_M", "SPLIT_GAIN", "Proxy", "part_proxies"]

#: A convex part with at most this many vertices is its own (exact) proxy.
MAX_HULL_VERTICES = 64

#: Levels of the box tree (at most 2**MAX_DEPTH boxes per part).
MAX_DEPTH = 5

#: Split a box when its two children hold at most this fraction of its volume.
SPLIT_GAIN = 0.7

#: Boxes stop splitting below this many triangles.
MIN_SPLIT_TRIANGLES = 32

#: Proxy boxes are grown by this much on every side [m] (float32 vertex rounding
#: of the tracer's copy: 2.4e-7 m at 4 m from the origin).
PAD_M = 2e-6

#: Box volumes are compared on boxes grown by this much [m], so that flat boxes
#: (a planar face) still compare by their area.
_VOLUME_PAD_M = 1e-3

#: The 12 edges of a box given as 8 corners indexed by 3 bits (x, y, z).
BOX_EDGES = np.array(
    [[a, a | (1 << k)] for k in range(3) for a in range(8) if not a & (1 << k)], dtype=np.intp
)


@dataclass(frozen=True)
class Proxy:
    """One convex proxy of a part.

    Attributes
    ----------
    part : int
        Index of the part it bounds.
    vertices : (m, 3) float [m]
        Vertices of the convex body (body frame).
    edges : (e, 2) int
        Its edges (indices into ``vertices``), for clipping by a plane.
    exact : bool
        True when the proxy is the part itself (a convex part).
    """

    part: int
    vertices: NDArray[np.float64]
    edges: NDArray[np.intp]
    exact: bool


def _box(points: NDArray[np.float64]) -> tuple[NDArray[np.float64], float]:
    """Corners (8, 3) [m] of the tighter of the axis-aligned and principal-axis
    boxes of ``points`` (n, 3), grown by :data:`PAD_M`, and its padded volume [m3]."""
    best = None
    axes_list = [np.eye(3)]
    if len(points) >= 4:
        c = points - points.mean(axis=0)
        _, vecs = np.linalg.eigh(c.T @ c)
        axes_list.append(vecs.T)
    for axes in axes_list:
        q = points @ axes.T
        lo, hi = q.min(axis=0) - PAD_M, q.max(axis=0) + PAD_M
        vol = float(np.prod(hi - lo + 2 * _VOLUME_PAD_M))
        if best is None or vol < best[2] * (1 - 1e-9):
            best = (axes, (lo, hi), vol)
    assert best is not None
    axes, (lo, hi), vol = best
    bits = (np.arange(8)[:, None] >> np.arange(3)[None, :]) & 1
    corners = np.where(bits == 1, hi[None, :], lo[None, :]) @ axes
    return corners, vol


def part_proxies(mesh: trimesh.Trimesh, part: int) -> list[Proxy]:
    """Conservative convex proxies of one part (see the module docstring).

    Parameters
    ----------
    mesh : trimesh.Trimesh
        The part, body frame [m]; need not be watertight.
    part : int
        Its index, stored in each proxy.

    Returns
    -------
    list of Proxy
        Their union contains every triangle of ``mesh``.
    """
    v = np.asarray(mesh.vertices, dtype=float)
    f = np.asarray(mesh.faces, dtype=np.intp)
    if len(v) <= MAX_HULL_VERTICES and bool(mesh.is_convex):
        return [Proxy(part, v.copy(), np.asarray(mesh.edges_unique, dtype=np.intp), True)]
    centroids = v[f].mean(axis=1)
    out: list[Proxy] = []
    stack = [(np.arange(len(f)), 0)]
    while stack:
        tris, depth = stack.pop()
        pts = v[np.unique(f[tris])]
        corners, vol = _box(pts)
        if depth < MAX_DEPTH and len(tris) >= MIN_SPLIT_TRIANGLES:
            ext = corners.max(axis=0) - corners.min(axis=0)
            axis = int(np.argmax(ext))
            key = centroids[tris, axis]
            order = np.argsort(key, kind="stable")
            half = len(tris) // 2
            a, b = tris[order[:half]], tris[order[half:]]
            _, va = _box(v[np.unique(f[a])])
            _, vb = _box(v[np.unique(f[b])])
            if va + vb <= SPLIT_GAIN * vol:
                stack.append((a, depth + 1))
                stack.append((b, depth + 1))
                continue
        out.append(Proxy(part, corners, BOX_EDGES, False))
    return out
