"""Per-cell lit fractions and sun masks: the shadow engine.

Two methods behind one call, :func:`compute_shading`, on any assembly and any
layout:

``exact``
    Projects the occluding geometry along the sun direction onto each cell's
    plane and intersects the 2D shadow with the cell rectangle. Geometry
    behind a cell's plane is clipped away first (it cannot cast shadow on the
    sun side), and a part whose front lies entirely within
    :data:`CLIP_HEIGHT_M` (10 um) of the plane is dropped (a face that cells
    sit flush on must not shade them when noise lifts it a hair). A convex
    part is handled by the convex hull of its clipped, projected vertices
    (the fast path, exact for convex parts: the projection of a convex body
    is the hull of its projected vertices); a watertight
    non-convex part by manifold3d (trim by the plane, an affine map that turns
    the oblique projection into an orthographic one, ``project``); a part that
    is neither is split into its triangles, each convex. The result is exact
    up to floating point. That is the *reference* engine
    (``exact_engine="reference"``); the default engine (:mod:`lusee_geom.exact`,
    :mod:`lusee_geom.silhouette`) projects only silhouette loops (of verified
    convex hulls and closed bodies) and, for open bodies shaded as they are
    (light through their holes passes), their fold and boundary edges or the
    fans over their holes, into one positive-winding fill per cell.
``rays``
    Occlusion rays (embree through embreex by default; open3d or trimesh's
    numpy engine as options) from a regular sample grid on every cell toward
    the sun, giving a boolean mask per cell and step; the lit fraction is the
    mask's mean. Rays are traced only where the shadow of some conservative
    proxy of a part (:mod:`lusee_geom.proxies`: the part itself when it is
    convex and small, else a few boxes that contain it; grown by a margin
    that covers the ray-origin lift) can reach: samples outside every proxy
    shadow are lit, so the masks are identical to brute force at a fraction
    of the rays, and the culling costs the same at 700 and at 1 M triangles.

Definitions (geometric only; the fraction of the solar disk above the horizon
comes from :mod:`lusee_geom.sun` and stays a separate column):

* ``lit_fraction``: fraction of the cell's area the sun reaches directly;
  0 when the sun is behind the cell's plane.
* ``cos_incidence``: ``max(0, n . s)`` (0 below ``COS_MIN`` = 1e-9, where the
  lit fraction is 0 too).

Sun model: ``sun_disk="point"`` (default) treats the sun as a point at the
disk centre; ``sun_disk="disk"`` averages over the solar disk (equal-area
sample directions within the angular radius), which models the penumbra. The
point sun is the default because the penumbra redistributes shadow without
changing its total: over the default lunar cycle the energy-weighted shadow
loss of every panel is the same to 1e-4 with either model, and a cell's
``lit_fraction * cos_incidence`` (what its irradiance follows) differs by at
most 0.013 (1.3 % of full sun), at 1/16 of the cost. The per-cell lit
fraction itself can differ much more (up to 0.44) at grazing sun, where the
thin 3 m monopoles are farther from a cell than their umbra reaches (about
1.4 m for a 12.7 mm rod) and their point-sun shadow is a sharp stripe the
real sun blurs into a wide, faint one: use ``"disk"`` when that matters
(per-cell electrical mismatch at dawn and dusk).
"""

from __future__ import annotations

import collections
import functools
import itertools
import math
import os
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import shapely
import trimesh
from numpy.typing import ArrayLike, NDArray

from lusee_geom.constants import SUN_ANGULAR_RADIUS_1AU_DEG
from lusee_geom.errors import InputError
from lusee_geom.shadow_geometry import (
    _PHI,
    COS_MIN,
    RAY_LIFT_M,
    _clip_convex,
    _manifold,
    _mark_candidates,
    _packed_rings,
    _Piece,
    _Plane,
    _project_pieces,
    _rings,
    _trim_solid,
    merged_runs,
    sample_grid,
)

__all__ = [
    "EXACT_ENGINES",
    "METHODS",
    "RAY_LIFT_M",
    "SUN_DISK_MODELS",
    "ShadingResult",
    "ShadowScene",
    "auto_method",
    "compute_shading",
    "disk_directions",
    "engine_source_digest",
    "sample_grid",
    "sample_uv",
    "shadow_polygons",
    "unit_sun_vectors",
]

METHODS = ("auto", "exact", "sampled", "rays")

#: Probes per side of a cell for :meth:`ShadowScene.buried_cells` (5 x 5 = 25 points).
BURIED_SAMPLES = 5

#: Lift of the buried-cell probes off the cell's sun side [m]: above the flush face
#: a cell sits on, below any part that really covers it.
BURIED_LIFT_M = 1e-3


#: ``method="auto"`` compares estimated costs [s] of the fast exact engine and of
#: ``sampled`` (calibrated on bench/cad.py here, 2 cores; see :func:`auto_method`).
#: Exact, per sun-up step: a base, per triangle of closed bodies, per triangle of
#: open bodies (their fold and boundary edges, or their holes' fans, subtracted
#: where fans of both facings meet: 1.5e-7, 2.9e-7 and 3.8e-7 CPU-s per triangle
#: and step on open-100000, open-10000 and open-1000000; a wavy sheet, every fold
#: a silhouette, costs 6.7e-7), per non-convex body.
AUTO_EXACT_S_PER_STEP = 3e-4
#: ``auto`` takes ``exact`` unless its estimate is more than this many times
#: ``sampled``'s: exact is exact, while ``sampled`` misses lit gaps and holes
#: narrower than its grid (bench/cad.py: up to 2e-2 on open-10000, 5.9e-3 on
#: open-1000000, where exact would take 6 s and 300 s for the day).
AUTO_EXACT_PREFERENCE = 3.0
AUTO_EXACT_S_PER_CLOSED_TRIANGLE = 2e-8
AUTO_EXACT_S_PER_OPEN_TRIANGLE = 3e-7
AUTO_EXACT_S_PER_BODY = 4e-5
#: ... and once: route preparation per triangle (hull test, hole fans, silhouette
#: candidates).
AUTO_EXACT_PREP_S_PER_TRIANGLE = 1e-5
#: Sampled, per sun-up step: a base, per body (connected component: each small
#: body adds its own shadow edges to refine), per triangle (BVH depth).
#: Recalibrated after the BVH was kept between calls (issue 11), in CPU seconds
#: per lunar day here: open-1000000 (19 bodies) about 18 s; 500 bolts about
#: 100 s, as one part or as 500 (exact: about 30 s).
AUTO_SAMPLED_S_PER_STEP = 5e-3
AUTO_SAMPLED_S_PER_BODY = 1.4e-4
AUTO_SAMPLED_S_PER_TRIANGLE = 7e-9
#: ... and once: a base and per triangle (the BVH and the proxies' box trees).
AUTO_SAMPLED_PREP_S = 0.05
AUTO_SAMPLED_PREP_S_PER_TRIANGLE = 1.5e-6
SUN_DISK_MODELS = ("point", "disk")
#: Engines of the ``exact`` method (``compute_shading(exact_engine=...)``).
EXACT_ENGINES = ("auto", "silhouette", "reference")


#: Default number of directions sampled over the solar disk for ``sun_disk="disk"``.
DISK_SAMPLES = 16

#: Time steps whose candidate samples are found in one pass (whole-block array
#: operations over the steps of a block).
STEPS_PER_BATCH = 32

#: At most this many rays per tracer call (a block's steps are split into
#: groups below it; one step is never split): bounds the per-ray buffers
#: (about 45 bytes a ray) whatever the grid, brute force included.
RAYS_PER_CALL = 1 << 22

#: Refuse a rays run whose masks would take more than this fraction of memory.
MEMORY_FRACTION_LIMIT = 0.5


# --------------------------------------------------------------------------------------
# Scene preparation
# --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class _SolidShadow:
    """A watertight non-convex part trimmed to the front of one plane (manifold3d)."""

    part: int
    manifold: Any  # manifold3d.Manifold


def _group_planes(layout) -> list[_Plane]:
    normal = layout.normal
    offset = np.einsum("ij,ij->i", normal, layout.center_m)
    remaining = list(range(layout.n_cells))
    planes: list[_Plane] = []
    while remaining:
        i = remaining[0]
        same = [
            j
            for j in remaining
            if np.dot(normal[i], normal[j]) > 1.0 - 1e-12 and abs(offset[j] - offset[i]) < 1e-9
        ]
        remaining = [j for j in remaining if j not in set(same)]
        n = normal[i]
        e1 = layout.u[i] - np.dot(layout.u[i], n) * n
        e1 /= np.linalg.norm(e1)
        e2 = np.cross(n, e1)
        origin = layout.center_m[i]
        idx = np.asarray(same, dtype=np.intp)
        rel = layout.corners_m[idx] - origin  # (k, 4, 3)
        c2 = np.stack([rel @ e1, rel @ e2], axis=-1)
        polys = shapely.polygons(c2)
        bbox = np.concatenate([c2.min(axis=1), c2.max(axis=1)], axis=1)
        planes.append(_Plane(origin, n, e1, e2, idx, c2, polys, bbox))
    return planes


class ShadowScene:
    """An assembly posed at one turntable angle, prepared for a layout.

    Parameters
    ----------
    meshes : sequence of trimesh.Trimesh
        Occluding parts in the lander body frame [m] (e.g.
        ``Assembly.posed(turntable_deg=...)``).
    layout : lusee_geom.layout.Layout
        The receiving cells.
    part_names : sequence of str, optional
        Names for messages.

    Raises
    ------
    InputError
        For an empty assembly or an empty layout.
    """

    def __init__(
        self,
        meshes: Sequence[trimesh.Trimesh],
        layout,
        part_names: Sequence[str] | None = None,
    ) -> None:
        meshes = [m for m in meshes if len(m.faces)]
        if not meshes:
            raise InputError("the assembly has no parts (no geometry to cast shadows)")
        if layout.n_cells == 0:
            raise InputError("the layout has no cells")
        self.meshes = list(meshes)
        self.part_names = (
            list(part_names) if part_names else [f"part{i}" for i in range(len(meshes))]
        )
        self.layout = layout
        self.planes = _group_planes(layout)
        self.convex = [bool(m.is_convex) for m in self.meshes]
        self._exact_parts: tuple[list[list[_Piece]], list[list[_SolidShadow]]] | None = None
        self._proxy_pieces: list[list[_Piece]] | None = None
        self._ray_mesh: trimesh.Trimesh | None = None

    @classmethod
    def from_assembly(cls, assembly, layout, turntable_deg: float = 0.0) -> ShadowScene:
        """Pose ``assembly`` at ``turntable_deg`` [deg] and prepare it for ``layout``."""
        if len(assembly.parts) == 0:
            raise InputError("the assembly has no parts", source=str(assembly.source or ""))
        return cls(
            assembly.posed(turntable_deg=turntable_deg),
            layout,
            [p.name for p in assembly.parts],
        )

    @property
    def n_triangles(self) -> int:
        """Triangles of all parts."""
        return int(sum(len(m.faces) for m in self.meshes))

    @functools.cached_property
    def part_kinds(self) -> list[str]:
        """How the exact method handles each part: ``"convex"`` (verified convex,
        open meshes included: the silhouette of its hull,
        :func:`lusee_geom.silhouette.convex_hull_mesh`), ``"solid"`` (closed and
        oriented: its silhouette loops; includes solids closed again after intake
        dropped zero-area sliver faces, see :func:`_closed_solid`) or ``"open"``
        (anything else, shaded as it is, holes letting light through: the
        silhouette and boundary edges of :func:`lusee_geom.silhouette.open_surface`)."""
        order = ("convex", "solid", "open")
        return [
            max((kind for kind, _ in self.part_components(k)), key=order.index)
            for k in range(len(self.meshes))
        ]

    def part_components(self, k: int) -> list[tuple[str, trimesh.Trimesh]]:
        """The bodies of part ``k`` as the exact method handles them: the part
        itself when it is convex, else each connected component (by shared
        vertices) with its kind (as :attr:`part_kinds`) and the mesh used: its
        hull, itself, itself closed again, or itself (``"open"``)."""
        if k not in self._route_cache:
            from lusee_geom import silhouette

            mesh = self.meshes[k]
            hull = silhouette.convex_hull_mesh(mesh)
            if hull is not None:
                self._route_cache[k] = [("convex", hull)]
            else:
                bodies = silhouette.components(mesh)
                single = len(bodies) == 1
                routes = [_body_route(b, convex_tested=single) for b in bodies]
                self._route_cache[k] = [(kind, body) for kind, body, _ in routes]
                for kind, body, fans in routes:
                    if kind == "open":
                        self._hole_fans[id(body)] = fans
        return self._route_cache[k]

    def hole_fans(self, body: trimesh.Trimesh) -> tuple[trimesh.Trimesh, int] | None:
        """:func:`lusee_geom.silhouette.hole_fans` of an ``"open"`` body of
        :meth:`part_components`, found when its route was chosen."""
        if id(body) not in self._hole_fans:
            from lusee_geom import silhouette

            self._hole_fans[id(body)] = silhouette.hole_fans(body)
        return self._hole_fans[id(body)]

    def hole_triangles(self, body: trimesh.Trimesh):
        """:func:`lusee_geom.silhouette.hole_triangles` of an ``"open"`` body of
        :meth:`part_components` (the triangles that close its holes inside them),
        found once."""
        if id(body) not in self._hole_triangles:
            from lusee_geom import silhouette

            self._hole_triangles[id(body)] = silhouette.hole_triangles(body, self.hole_fans(body))
        return self._hole_triangles[id(body)]

    @functools.cached_property
    def _hole_triangles(self) -> dict[int, Any]:
        return {}  # keyed by id of a body held in _route_cache (alive as long as self)

    @functools.cached_property
    def _route_cache(self) -> dict[int, list[tuple[str, trimesh.Trimesh]]]:
        return {}

    @functools.cached_property
    def _hole_fans(self) -> dict[int, tuple[trimesh.Trimesh, int] | None]:
        return {}  # keyed by id of a body held in _route_cache (alive as long as self)

    def fast_plane_geometry(self, p: int):
        """The fast exact engine's occluders on plane ``p``
        (:func:`lusee_geom.exact.plane_geometry`, built once)."""
        if p not in self._fast_geometry:
            from lusee_geom.exact import plane_geometry

            self._fast_geometry[p] = plane_geometry(self, p)
        return self._fast_geometry[p]

    @functools.cached_property
    def _fast_geometry(self) -> dict[int, Any]:
        return {}

    def plane_hole_fans(self, p: int, crossing: bool = False):
        """The hole fans of the open bodies shaded on plane ``p`` as closed surfaces
        less their fans (:attr:`lusee_geom.exact.PlaneGeometry.fans`), and with
        ``crossing`` those in front of it of open bodies that cross it
        (:func:`lusee_geom.exact.plane_hole_fans`); built once; None when there
        are none."""
        if p in self._fast_geometry and not crossing:
            return self._fast_geometry[p].fans
        if (p, crossing) not in self._plane_fans:
            from lusee_geom.exact import plane_hole_fans

            self._plane_fans[p, crossing] = plane_hole_fans(self, p, crossing)
        return self._plane_fans[p, crossing]

    @functools.cached_property
    def _plane_fans(self) -> dict[int, Any]:
        return {}

    def plane_fan_order(self, p: int):
        """:meth:`plane_hole_fans` of plane ``p`` (``crossing``) as one mesh [m],
        ordered along the rays by :class:`lusee_geom.sampled._FanOrder`; built
        once (so are tracers built on it); None when there are none."""
        if p not in self._fan_orders:
            from lusee_geom.sampled import _FanOrder

            fans = self.plane_hole_fans(p, crossing=True)
            self._fan_orders[p] = None if fans is None else _FanOrder.of(self.planes[p], fans)
        return self._fan_orders[p]

    @functools.cached_property
    def _fan_orders(self) -> dict[int, Any]:
        return {}

    @functools.cached_property
    def reference_kinds(self) -> list[str]:
        """How the reference exact engine handles each part: ``"convex"``
        (trimesh's test; hull of its vertices), ``"solid"`` (manifold3d
        projection) or ``"open"`` (one piece per triangle)."""
        kinds = []
        for k in range(len(self.meshes)):
            if self.convex[k]:
                kinds.append("convex")
            elif self._solid_mesh(k) is not None:
                kinds.append("solid")
            else:
                kinds.append("open")
        return kinds

    def _solid_mesh(self, k: int):
        """The manifold3d solid of part ``k`` (closed first if only slivers are
        missing), or None."""
        if k not in self._solid_cache:
            mesh = self.meshes[k]
            closed = mesh if mesh.is_watertight else _closed_solid(mesh)
            self._solid_cache[k] = None if closed is None else _manifold(closed)
        return self._solid_cache[k]

    @functools.cached_property
    def _solid_cache(self) -> dict[int, Any]:
        return {}

    @property
    def _pieces(self) -> list[list[_Piece]]:
        return self._exact()[0]

    @property
    def _solids(self) -> list[list[_SolidShadow]]:
        return self._exact()[1]

    def _exact(self) -> tuple[list[list[_Piece]], list[list[_SolidShadow]]]:
        """The exact method's geometry per plane (built on first use: an open
        part costs one piece per triangle and plane)."""
        if self._exact_parts is None:
            all_pieces, all_solids = [], []
            kinds = self.reference_kinds
            for plane in self.planes:
                pieces: list[_Piece] = []
                solids: list[_SolidShadow] = []
                for k, mesh in enumerate(self.meshes):
                    v = np.asarray(mesh.vertices, dtype=float)
                    if kinds[k] == "convex":
                        got = _clip_convex(v, np.asarray(mesh.edges_unique), plane)
                        if got is not None:
                            pieces.append(_Piece(k, *got))
                    elif kinds[k] == "solid":
                        solid = _trim_solid(self._solid_mesh(k), plane)
                        if solid is not None:
                            solids.append(_SolidShadow(k, solid))
                    else:
                        tri = v[mesh.faces]  # (f, 3, 3): each triangle is a convex piece
                        edges = np.array([[0, 1], [1, 2], [2, 0]])
                        for t in tri:
                            got = _clip_convex(t, edges, plane)
                            if got is not None:
                                pieces.append(_Piece(k, *got))
                all_pieces.append(pieces)
                all_solids.append(solids)
            self._exact_parts = (all_pieces, all_solids)
        return self._exact_parts

    @property
    def proxy_pieces(self) -> list[list[_Piece]]:
        """Conservative convex proxies (:mod:`lusee_geom.proxies`) clipped to the
        front of each plane: their shadows contain the parts' shadows."""
        if self._proxy_pieces is None:
            from lusee_geom.proxies import part_proxies

            proxies = [p for k, m in enumerate(self.meshes) for p in part_proxies(m, k)]
            self._proxy_pieces = []
            for plane in self.planes:
                pieces = []
                for px in proxies:
                    got = _clip_convex(px.vertices, px.edges, plane)
                    if got is not None:
                        pieces.append(_Piece(px.part, *got))
                self._proxy_pieces.append(pieces)
        return self._proxy_pieces

    @property
    def ray_mesh(self) -> trimesh.Trimesh:
        """All parts as one mesh (for the ray backends)."""
        if self._ray_mesh is None:
            self._ray_mesh = trimesh.util.concatenate(self.meshes)
        return self._ray_mesh

    def buried_cells(self, samples: int = BURIED_SAMPLES) -> list[dict[str, Any]]:
        """Cells that lie inside, or are crossed by, a watertight part, by area.

        Each cell is probed at ``samples x samples`` points of a regular grid over
        its area, lifted :data:`BURIED_LIFT_M` off its sun side; a probe inside a
        watertight part means the part covers that share of the cell (a solid
        cannot sit on a working cell).

        Returns
        -------
        list of dict
            ``cell_id``, ``part``, ``fraction`` (share of the probes inside the
            part, in (0, 1]); empty when no cell is buried.
        """
        lay = self.layout
        g = (np.arange(samples) + 0.5) / samples - 0.5  # (samples,) in (-0.5, 0.5)
        gu, gv = np.meshgrid(g, g, indexing="ij")
        off = gu.reshape(1, -1, 1) * (lay.width_m[:, None, None] * lay.u[:, None, :]) + gv.reshape(
            1, -1, 1
        ) * (lay.height_m[:, None, None] * lay.v[:, None, :])  # (n_cells, samples^2, 3)
        probes = lay.center_m[:, None, :] + off + BURIED_LIFT_M * lay.normal[:, None, :]
        flat = probes.reshape(-1, 3)
        hits: list[dict[str, Any]] = []
        for name, mesh in zip(self.part_names, self.meshes, strict=True):
            if not mesh.is_watertight:
                continue
            lo, hi = mesh.bounds
            near = np.all((flat >= lo) & (flat <= hi), axis=1)
            if not near.any():
                continue
            inside = np.zeros(len(flat), dtype=bool)
            inside[near] = mesh.contains(flat[near])
            frac = inside.reshape(lay.n_cells, -1).mean(axis=1)
            for i in np.flatnonzero(frac > 0):
                hits.append(
                    {"cell_id": str(lay.cell_id[i]), "part": name, "fraction": float(frac[i])}
                )
        return hits


#: A non-watertight part whose holes together span at most this area [m2] is
#: closed again for the exact method (:func:`_closed_solid`): that is what an
#: intake that drops zero-area sliver faces (boolean / CAD output) leaves.
SLIVER_HOLE_AREA_M2 = 1e-12


def _body_route(mesh: trimesh.Trimesh, convex_tested: bool) -> tuple[str, trimesh.Trimesh, Any]:
    """Kind and mesh of one body for the fast exact engine (see
    :meth:`ShadowScene.part_components`), and its hole fans
    (:func:`lusee_geom.silhouette.hole_fans`) when it is open."""
    from lusee_geom import silhouette

    if not convex_tested:
        hull = silhouette.convex_hull_mesh(mesh)
        if hull is not None:
            return "convex", hull, None
    if silhouette.is_closed_oriented(np.asarray(mesh.faces, dtype=np.int64), len(mesh.vertices)):
        return "solid", mesh, None
    got = silhouette.hole_fans(mesh)
    # holes that span no area (zero-area sliver faces dropped by an intake): a solid;
    # any other hole lets light through and the part is shaded as it is
    if got is not None and float(got[0].area) - float(mesh.area) <= SLIVER_HOLE_AREA_M2:
        return "solid", got[0], None
    return "open", mesh, got


def _closed_solid(mesh: trimesh.Trimesh) -> trimesh.Trimesh | None:
    """``mesh`` with its holes closed by fans, when every hole is a sliver.

    A solid from which zero-area faces were dropped is open only along loops
    of (near) collinear edges. Each boundary loop is closed by a fan of
    triangles with the loop's orientation reversed; the result is kept only
    when the fans span at most :data:`SLIVER_HOLE_AREA_M2` in total (so the
    shadow changes by at most that area over the cosine of incidence) and
    the closed mesh is watertight. None otherwise (a really open part).
    """
    faces = np.asarray(mesh.faces, dtype=np.int64)
    if len(faces) < 4:
        return None
    e = faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2)
    key = np.minimum(e[:, 0], e[:, 1]) * (len(mesh.vertices) + 1) + np.maximum(e[:, 0], e[:, 1])
    _, inv, cnt = np.unique(key, return_inverse=True, return_counts=True)
    once = cnt[inv] == 1
    if not once.any() or (cnt > 2).any():
        return None
    nxt = {int(a): int(b) for a, b in e[once]}  # directed boundary edges a -> b
    if len(nxt) != int(once.sum()):
        return None  # a vertex starts two boundary edges: not simple loops
    v = np.asarray(mesh.vertices, dtype=float)
    added, area = [], 0.0
    while nxt:
        start, _ = next(iter(nxt.items()))
        loop = [start]
        while True:
            b = nxt.pop(loop[-1], None)
            if b is None:
                return None
            if b == start:
                break
            loop.append(b)
        if len(loop) < 3:
            return None
        for i in range(1, len(loop) - 1):
            tri = [loop[0], loop[i + 1], loop[i]]  # reversed: the hole's own orientation
            a, b, c = v[tri]
            area += 0.5 * float(np.linalg.norm(np.cross(b - a, c - a)))
            added.append(tri)
        if area > SLIVER_HOLE_AREA_M2:
            return None
    closed = trimesh.Trimesh(v, np.concatenate([faces, np.array(added)]), process=False)
    return closed if closed.is_watertight else None


def _solid_shadow(solid, plane: _Plane, s: NDArray[np.float64]):
    """Shadow of a trimmed manifold on ``plane`` for sun direction ``s`` (unit, n.s > 0),
    as a shapely geometry in plane coordinates."""
    import manifold3d

    n = plane.normal
    c = float(n @ s)
    k1, k2 = float(plane.e1 @ s) / c, float(plane.e2 @ s) / c
    rows = np.array([plane.e1 - k1 * n, plane.e2 - k2 * n, n])
    affine = np.concatenate([rows, -(rows @ plane.origin)[:, None]], axis=1)
    outline = solid.transform(affine.tolist()).project()
    outline = manifold3d.CrossSection(outline.to_polygons(), manifold3d.FillRule.Positive)
    polys = []
    for piece in outline.decompose():
        contours = [np.asarray(c, dtype=float) for c in piece.to_polygons()]
        contours = [c for c in contours if len(c) >= 3]
        if not contours:
            continue
        areas = [shapely.area(shapely.Polygon(c)) for c in contours]
        outer = int(np.argmax(areas))
        holes = [c for i, c in enumerate(contours) if i != outer]
        polys.append(shapely.Polygon(contours[outer], holes))
    if not polys:
        return shapely.Polygon()
    return shapely.union_all(polys)


# --------------------------------------------------------------------------------------
# Sun directions
# --------------------------------------------------------------------------------------


def engine_source_digest(*more: object) -> str:
    """SHA-256 of the shadow engine's sources (frames, ray tracing, this module, the
    shadow geometry, proxies and the sampled, exact, silhouette and hole-light engines), after
    those of ``more`` modules: the ``code`` part of every cached shading result, so
    an edited engine never reuses results that older code computed."""
    from lusee_geom import (
        exact,
        frames,
        hole_light,
        proxies,
        raytrace,
        sampled,
        shadow_geometry,
        silhouette,
    )
    from lusee_geom.cache import source_digest

    here = sys.modules[__name__]
    return source_digest(
        *more, frames, raytrace, here, shadow_geometry, proxies, sampled, exact, silhouette,
        hole_light,
    )  # fmt: skip


def unit_sun_vectors(sun_body: ArrayLike, field: str = "sun_body") -> NDArray[np.float64]:
    """Check and normalise sun direction vectors.

    Parameters
    ----------
    sun_body : (n, 3) or (3,) float
    field : str
        Name used in error messages.

    Returns
    -------
    (n, 3) float
        Unit vectors.

    Raises
    ------
    InputError
        Wrong shape, a non-finite or a zero vector (naming its row).
    """
    s = np.asarray(sun_body, dtype=float)
    if s.ndim == 1:
        s = s[None, :]
    if s.ndim != 2 or s.shape[1] != 3:
        raise InputError(f"expected sun vectors of shape (n, 3), got {s.shape}", field=field)
    if not np.isfinite(s).all():
        bad = int(np.flatnonzero(~np.isfinite(s).all(axis=1))[0])
        raise InputError(f"sun vector at row {bad} is not finite", field=field)
    norm = np.linalg.norm(s, axis=1)
    if (norm < 1e-12).any():
        raise InputError(
            f"sun vector at row {int(np.flatnonzero(norm < 1e-12)[0])} is zero", field=field
        )
    return s / norm[:, None]


def disk_directions(
    sun_body: NDArray[np.float64], angular_radius_deg: ArrayLike, n_samples: int = DISK_SAMPLES
) -> NDArray[np.float64]:
    """Equal-area sample directions over the solar disk (a sunflower pattern).

    Parameters
    ----------
    sun_body : (n_t, 3) float
        Unit vectors to the disk centre.
    angular_radius_deg : float or (n_t,) float [deg]
    n_samples : int

    Returns
    -------
    (n_samples, n_t, 3) float
        Unit vectors; each sample carries the weight ``1 / n_samples``.
    """
    s = np.asarray(sun_body, dtype=float)
    r = np.deg2rad(np.broadcast_to(np.asarray(angular_radius_deg, dtype=float), (len(s),)))
    helper = np.where(np.abs(s[:, 2:3]) < 0.9, [[0.0, 0.0, 1.0]], [[1.0, 0.0, 0.0]])
    a = np.cross(s, helper)
    a /= np.linalg.norm(a, axis=1, keepdims=True)
    b = np.cross(s, a)
    k = np.arange(n_samples)
    rho = np.sqrt((k + 0.5) / n_samples)  # equal-area radii on the unit disk
    phi = k * math.pi * (3.0 - math.sqrt(5.0))  # golden angle
    offs = np.tan(r)[None, :, None] * rho[:, None, None]
    d = s[None] + offs * (
        np.cos(phi)[:, None, None] * a[None] + np.sin(phi)[:, None, None] * b[None]
    )
    return d / np.linalg.norm(d, axis=2, keepdims=True)


# --------------------------------------------------------------------------------------
# Exact shadows
# --------------------------------------------------------------------------------------


@dataclass
class _PlaneShadows:
    """Per-step shadow geometry on one plane (for lit fractions and ray culling)."""

    # for every (step, cell-in-plane) that some shadow touches: hull indices
    hulls: NDArray[Any] = field(default_factory=lambda: np.empty(0, dtype=object))
    hull_step: NDArray[np.intp] = field(default_factory=lambda: np.empty(0, dtype=np.intp))
    solids: dict[int, Any] = field(default_factory=dict)  # step -> shapely geometry


def _plane_exact(
    scene: ShadowScene, p: int, s: NDArray[np.float64]
) -> tuple[NDArray[np.float64], _PlaneShadows]:
    """Shadowed area [m2] per (step, cell of plane p) for unit sun vectors s (n_t, 3)."""
    plane = scene.planes[p]
    n_t, k = len(s), len(plane.cells)
    shadow = np.zeros((n_t, k))
    c = s @ plane.normal
    steps = np.flatnonzero(c > COS_MIN)
    out = _PlaneShadows()
    if steps.size == 0:
        return shadow, out
    # convex pieces: projected points (steps, m, 2), bbox culling against cells
    cells_lo = plane.bbox[:, :2].min(axis=0)
    cells_hi = plane.bbox[:, 2:].max(axis=0)
    geoms, g_step, g_bbox = _project_pieces(scene._pieces[p], plane, s, steps)
    # watertight non-convex parts: one shadow outline per step (manifold3d)
    for solid in scene._solids[p]:
        for t in steps:
            g = _solid_shadow(solid.manifold, plane, s[t])
            if g.is_empty:
                continue
            b = np.asarray(g.bounds)
            if np.all(b[:2] < cells_hi) and np.all(b[2:] > cells_lo):
                geoms.append(np.array([g], dtype=object))
                g_step.append(np.array([t]))
                g_bbox.append(b[None, :])
    if not geoms:
        return shadow, out
    hulls = np.concatenate(geoms)
    h_step = np.concatenate(g_step)
    h_bbox = np.concatenate(g_bbox)
    out.hulls, out.hull_step = hulls, h_step
    # pairs (hull, cell) with overlapping boxes
    overlap = (
        (h_bbox[:, None, 0] < plane.bbox[None, :, 2])
        & (h_bbox[:, None, 2] > plane.bbox[None, :, 0])
        & (h_bbox[:, None, 1] < plane.bbox[None, :, 3])
        & (h_bbox[:, None, 3] > plane.bbox[None, :, 1])
    )
    hi_, ci_ = np.nonzero(overlap)
    if hi_.size == 0:
        return shadow, out
    pair_step = h_step[hi_]
    key = pair_step * k + ci_
    order = np.argsort(key, kind="stable")
    key, hi_, ci_ = key[order], hi_[order], ci_[order]
    uniq, start, count = np.unique(key, return_index=True, return_counts=True)
    single = count == 1
    if single.any():
        sel = start[single]
        area = shapely.area(shapely.intersection(plane.polygons[ci_[sel]], hulls[hi_[sel]]))
        shadow[uniq[single] // k, uniq[single] % k] = area
    for u, st, cnt in zip(uniq[~single], start[~single], count[~single], strict=True):
        cell = plane.polygons[ci_[st]]
        pieces = shapely.intersection(cell, hulls[hi_[st : st + cnt]])
        shadow[u // k, u % k] = shapely.area(shapely.union_all(pieces))
    return shadow, out


def _exact_lit(scene: ShadowScene, s: NDArray[np.float64]) -> tuple[NDArray[np.float64], list]:
    layout = scene.layout
    lit = np.zeros((len(s), layout.n_cells))
    shadows = []
    for p, plane in enumerate(scene.planes):
        area_shadow, sh = _plane_exact(scene, p, s)
        area = layout.area_m2[plane.cells]
        frac = np.clip(1.0 - area_shadow / area[None, :], 0.0, 1.0)
        frac[(s @ plane.normal) <= COS_MIN] = 0.0
        lit[:, plane.cells] = frac
        shadows.append(sh)
    return lit, shadows


def shadow_polygons(scene: ShadowScene, sun_body: NDArray[np.float64]) -> list[tuple]:
    """The exact method's point-sun shadow polygons on every cell plane.

    Parameters
    ----------
    scene : ShadowScene
    sun_body : (n_t, 3) float
        Unit sun directions in the body frame.

    Returns
    -------
    list of (plane, polygons, step)
        One entry per plane of ``scene.planes``: the plane, its shadow
        polygons (shapely, in the plane's (e1, e2) coordinates [m], possibly
        overlapping) and the (k,) int step of each polygon.
    """
    _, shadows = _exact_lit(scene, np.asarray(sun_body, dtype=float).reshape(-1, 3))
    return [
        (plane, np.asarray(sh.hulls, dtype=object), np.asarray(sh.hull_step, dtype=np.int64))
        for plane, sh in zip(scene.planes, shadows, strict=True)
    ]


# --------------------------------------------------------------------------------------
# Rays
# --------------------------------------------------------------------------------------


def sample_uv(n_v: int, n_u: int) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Sample positions of an ``(n_v, n_u)`` cell grid, in units of the cell size.

    One sample sits in each of the ``n_u x n_v`` equal sub-rectangles (so
    every sample stands for the same area), offset inside it by a
    low-discrepancy sequence: the column-``j`` samples sit at height fraction
    ``frac(0.5 + j * phi)`` of their row, the row-``k`` samples at width
    fraction ``frac(0.5 + k * phi)`` of their column (``phi`` the golden-ratio
    conjugate). A plain midpoint grid puts every sample of a row at the same
    height, so a shadow edge parallel to the rows (the monopoles and deployers
    cast exactly those on the axis-aligned cells) is resolved only to half a
    row; the offsets spread the rows' heights and cut that error several-fold
    at the same number of rays.

    Returns
    -------
    u, v : (n_v, n_u) float
        Coordinates from the cell centre along u and v, in [-0.5, 0.5].
    """
    k = np.arange(n_v)[:, None]
    j = np.arange(n_u)[None, :]
    off_u = (0.5 + k * _PHI) % 1.0  # per row
    off_v = (0.5 + j * _PHI) % 1.0  # per column
    u = (j + off_u) / n_u - 0.5
    v = (k + off_v) / n_v - 0.5
    return np.broadcast_to(u, (n_v, n_u)).copy(), np.broadcast_to(v, (n_v, n_u)).copy()


def _grid_shapes(layout, resolution_mm: float) -> NDArray[np.int64]:
    """(n_cells, 2) sample-grid shapes ``(n_v, n_u)``."""
    return np.array(
        [
            sample_grid(w, h, resolution_mm)[::-1]
            for w, h in zip(layout.width_m, layout.height_m, strict=True)
        ],
        dtype=np.int64,
    ).reshape(-1, 2)


def _sample_points(layout, shapes: NDArray[np.int64]):
    counts = shapes[:, 0] * shapes[:, 1]
    offsets = np.concatenate([[0], np.cumsum(counts)])
    pts = np.empty((offsets[-1], 3))
    for i in range(layout.n_cells):
        nv, nu = shapes[i]
        gu, gv = sample_uv(int(nv), int(nu))
        p = (
            layout.center_m[i]
            + gu.reshape(-1, 1) * layout.width_m[i] * layout.u[i]
            + gv.reshape(-1, 1) * layout.height_m[i] * layout.v[i]
        )
        pts[offsets[i] : offsets[i + 1]] = p
    return pts, shapes, offsets


def _available_memory_bytes() -> int:
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")


def _check_memory(n_t: int, n_samples: int, resolution_mm: float) -> None:
    # packed masks, per-sample arrays (points, origins, plane coordinates, indices)
    # and the per-batch boolean work arrays
    need = n_t * n_samples / 8 + 120 * n_samples + 48 * (RAYS_PER_CALL + n_samples)
    have = _available_memory_bytes()
    if need > MEMORY_FRACTION_LIMIT * have:
        raise InputError(
            f"a {resolution_mm:g} mm grid needs {n_samples:,} samples per step and about "
            f"{need / 2**30:.1f} GiB for {n_t} steps; this machine has {have / 2**30:.1f} GiB "
            "available: use a coarser resolution or fewer steps",
            field="resolution_mm",
        )


def _margin_m(c: float) -> float:
    """How far the ray-origin lift moves a shadow edge at incidence cos c [m]."""
    return RAY_LIFT_M * math.sqrt(max(0.0, 1.0 - c * c)) / c + 1e-7


def _margins_m(c: NDArray[np.float64]) -> NDArray[np.float64]:
    """:func:`_margin_m` of many cosines."""
    return RAY_LIFT_M * np.sqrt(np.maximum(0.0, 1.0 - c * c)) / c + 1e-7


@dataclass(frozen=True)
class _RayStats:
    rays_traced: int
    rays_brute_force: int


#: Rows per block copy in :func:`_repeat_rows`.
_REPEAT_TILE = 1024


def _repeat_rows(rows: NDArray[np.float32], counts: NDArray[np.int64]) -> NDArray[np.float32]:
    """``numpy.repeat(rows, counts, axis=0)`` for few rows repeated many times
    (the sun vector of each step, once per ray): each row is copied as blocks of
    :data:`_REPEAT_TILE` copies, not one short copy per output row.

    Parameters
    ----------
    rows : (k, 3) float32
    counts : (k,) int
        Repeats of each row, >= 0.

    Returns
    -------
    (counts.sum(), 3) float32
    """
    out = np.empty((int(counts.sum()), rows.shape[1]), dtype=rows.dtype)
    pos = 0
    for row, n in zip(rows, counts.tolist(), strict=True):
        if n == 0:
            continue
        tile = np.tile(row, (min(n, _REPEAT_TILE), 1))
        seg = out[pos : pos + n]
        full = n // _REPEAT_TILE
        if full:
            seg[: full * _REPEAT_TILE].reshape(full, _REPEAT_TILE, -1)[:] = tile
        seg[full * _REPEAT_TILE :] = tile[: n - full * _REPEAT_TILE]
        pos += n
    return out


def _submit_runs(
    tracer: Callable[[NDArray[np.float32], NDArray[np.float32]], NDArray[np.bool_]],
    origins12: NDArray[np.void],
    dirs: NDArray[np.float32],
    first: NDArray[np.int64],
    count: NDArray[np.int64],
    n_s: int,
) -> tuple[NDArray[np.int64], NDArray[np.int64], Callable[[], NDArray[np.bool_]]]:
    """Start tracing the samples of a group of steps given as runs.

    Parameters
    ----------
    tracer : callable
        ``occluded(origins (n, 3) float32 [m], directions (n, 3) float32) -> (n,) bool``
        (:func:`lusee_geom.raytrace.make_occlusion_tracer`); with a ``submit``
        method it traces in the background while the caller goes on.
    origins12 : (n_s,) void12
        The ray origin of each sample [m], three float32 viewed as one item.
    dirs : (k, 3) float32
        Unit sun vector of each step of the group.
    first, count : (r,) int64
        Disjoint runs of flat indices ``step * n_s + sample``, increasing
        (:func:`~lusee_geom.shadow_geometry.merged_runs`), none crossing a step.
    n_s : int
        Samples per step.

    Returns
    -------
    idx : (n_rays,) int64
        The sample of each ray, step after step.
    ray_ptr : (k + 1,) int64
        The rays of step ``j`` are ``ray_ptr[j] : ray_ptr[j + 1]``.
    result : callable
        Waits for the tracer; returns ``(n_rays,) bool``, True where occluded.
    """
    n_blk = len(dirs)
    row = first // n_s  # the step of each run (sorted)
    before = np.cumsum(count) - count
    n_rays = int(before[-1] + count[-1])
    idx = np.repeat(first - row * n_s - before, count) + np.arange(n_rays)  # sample per ray
    run_ptr = np.searchsorted(row, np.arange(n_blk + 1))
    ray_ptr = np.append(before, n_rays)[run_ptr]
    o = np.take(origins12, idx).view(np.float32).reshape(n_rays, 3)
    d = _repeat_rows(dirs, np.diff(ray_ptr))
    submit = getattr(tracer, "submit", None)
    if submit is None:
        hit = tracer(o, d)
        return idx, ray_ptr, lambda: hit
    return idx, ray_ptr, submit(o, d)  # o and d stay referenced by the tracer's calls


def _finish_runs(
    idx: NDArray[np.int64],
    ray_ptr: NDArray[np.int64],
    occluded: NDArray[np.bool_],
    offsets: NDArray[np.int64],
    block: NDArray[np.uint8],
) -> NDArray[np.int64]:
    """Clear the bits of the occluded samples of a group of steps in its packed
    masks (in place) and count them per cell.

    Parameters
    ----------
    idx, ray_ptr : arrays
        As from :func:`_submit_runs`.
    occluded : (n_rays,) bool
        The tracer's answers.
    offsets : (n_cells + 1,) int
        First sample of each cell.
    block : (k, n_bytes) uint8
        The group's packed masks (little bit order), modified in place.

    Returns
    -------
    (k, n_cells) int64
        Occluded samples per step and cell.
    """
    n_blk, n_bytes = block.shape
    hit = np.flatnonzero(occluded)
    # bit index of each occluded sample in the block (sorted), its byte and bit
    n_bits = n_bytes * 8
    hit_ptr = np.searchsorted(hit, ray_ptr)
    key = np.take(idx, hit) + np.repeat(np.arange(n_blk) * n_bits, np.diff(hit_ptr))
    bounds = (np.arange(n_blk)[:, None] * n_bits + offsets[None, :]).ravel()
    dark = np.diff(np.searchsorted(key, bounds).reshape(n_blk, -1), axis=1)
    if key.size:
        byte = key >> 3
        bit = np.left_shift(np.uint8(1), (key & 7).astype(np.uint8))
        new = np.ones(len(byte), dtype=bool)
        new[1:] = byte[1:] != byte[:-1]
        at = np.flatnonzero(new)
        if not block.flags.c_contiguous:  # never a silent copy: the block is a row range
            raise ValueError("the packed mask rows of a block must be contiguous")
        flat = block.reshape(-1)  # a view of contiguous rows
        flat[byte[at]] &= ~np.bitwise_or.reduceat(bit, at)
    return dark


def _rays(
    scene: ShadowScene,
    s: NDArray[np.float64],
    resolution_mm: float,
    backend: str,
    threads: int | None,
    cull: bool,
    progress: Callable[[int], None] | None,
):
    from lusee_geom.raytrace import make_occlusion_tracer

    layout = scene.layout
    shapes = _grid_shapes(layout, resolution_mm)
    _check_memory(len(s), int(np.prod(shapes, axis=1).sum()), resolution_mm)
    pts, shapes, offsets = _sample_points(layout, shapes)
    n_s = len(pts)
    cell_of = np.repeat(np.arange(layout.n_cells), np.diff(offsets))
    origins = (pts + RAY_LIFT_M * layout.normal[cell_of]).astype(np.float32)
    tracer = make_occlusion_tracer(scene.ray_mesh, backend=backend, threads=threads)
    # samples of each plane (as a mask over all samples) and the exact shadows per step
    plane_mask = np.zeros((len(scene.planes), n_s), dtype=bool)
    for p, plane in enumerate(scene.planes):
        for i in plane.cells:
            plane_mask[p, offsets[i] : offsets[i + 1]] = True
    plane_count = plane_mask.sum(axis=1)
    plane_bits = np.packbits(plane_mask, axis=1, bitorder="little")  # (n_planes, n_bytes)
    centre2d = np.empty((layout.n_cells, 2))
    u2d = np.empty((layout.n_cells, 2))
    v2d = np.empty((layout.n_cells, 2))
    for plane in scene.planes:
        e = np.stack([plane.e1, plane.e2])  # (2, 3)
        centre2d[plane.cells] = (layout.center_m[plane.cells] - plane.origin) @ e.T
        u2d[plane.cells] = layout.u[plane.cells] @ e.T
        v2d[plane.cells] = layout.v[plane.cells] @ e.T
    cell_frames = (centre2d, u2d, v2d, layout.width_m, layout.height_m)
    shadows_by_step = []
    if cull == "exact":
        for sh in _exact_lit(scene, s)[1]:
            order = np.argsort(sh.hull_step, kind="stable")
            bounds = np.searchsorted(sh.hull_step[order], np.arange(len(s) + 1))
            shadows_by_step.append((sh.hulls[order], bounds))
    cos = s @ np.array([plane.normal for plane in scene.planes]).T  # (n_t, n_planes)
    sun_on = cos > COS_MIN
    # every sample of a sun-facing plane is lit until a ray says otherwise: the
    # packed masks start as the union of those planes' samples (one per combination)
    combos, which = np.unique(sun_on, axis=0, return_inverse=True)
    base = np.zeros((len(combos), plane_bits.shape[1]), dtype=np.uint8)
    for c, combo in enumerate(combos):
        if combo.any():
            base[c] = np.bitwise_or.reduce(plane_bits[combo], axis=0)
    packed = np.take(base, which.reshape(-1), axis=0)  # (n_t, n_bytes)
    plane_of_cell = np.full(layout.n_cells, -1)
    for p, plane in enumerate(scene.planes):
        plane_of_cell[plane.cells] = p
    in_plane = plane_of_cell >= 0
    lit_fraction = np.zeros((len(s), layout.n_cells))
    lit_fraction[:, in_plane] = sun_on[:, plane_of_cell[in_plane]]
    traced, brute = 0, int(sun_on.sum(axis=0) @ plane_count)
    per_cell = np.diff(offsets).astype(float)
    s32 = s.astype(np.float32)
    origins12 = origins.view(np.dtype((np.void, 12))).ravel()  # one 12-byte item per sample
    # groups of steps being traced: ((idx, ray_ptr, result), steps, packed rows)
    in_flight: collections.deque = collections.deque()

    def _finish(started, st, blk) -> None:
        idx, ray_ptr, result = started
        lit_fraction[st] -= _finish_runs(idx, ray_ptr, result(), offsets, blk) / per_cell

    # steps go in blocks so that one threaded tracer call sees many rays; every
    # array operation is over the whole block (no per-step or per-sample loop)
    for first in range(0, len(s), STEPS_PER_BATCH):
        steps = np.arange(first, min(first + STEPS_PER_BATCH, len(s)))
        # the samples to trace, as runs (first, count) of flat indices
        # step_in_block * n_s + sample: every sample of the sun-facing planes
        # (brute force) or the candidates inside the culling shadows
        runs: list[tuple[NDArray[np.int64], NDArray[np.int64]]] = []
        block = packed[first : first + len(steps)]  # a view: filled in place
        for p, plane in enumerate(scene.planes):
            on = sun_on[steps, p]
            if not on.any():
                continue
            rows = np.flatnonzero(on)
            if not cull:
                cell_first = (rows[:, None] * n_s + offsets[plane.cells][None, :]).ravel()
                cell_count = np.tile(np.diff(offsets)[plane.cells], len(rows))
                runs.append((cell_first, cell_count))
                continue
            rings, ring_step, ring_margin = [], [], []
            if cull == "exact":
                hulls, bounds = shadows_by_step[p]
                for j in rows:
                    t = steps[j]
                    margin = _margin_m(float(cos[t, p]))
                    for g in hulls[bounds[t] : bounds[t + 1]]:
                        for r in _rings(g):
                            rings.append(r)
                            ring_step.append(j)
                            ring_margin.append(margin)
            else:  # conservative proxies: convex hulls, one ring each
                geoms, g_step, _ = _project_pieces(scene.proxy_pieces[p], plane, s, steps[on])
                if geoms:
                    r_pts, r_ptr, src = _packed_rings(np.concatenate(geoms))
                    ts = np.concatenate(g_step)[src]
                    rings, ring_step = (r_pts, r_ptr), ts - first
                    ring_margin = _margins_m(cos[ts, p])
            _mark_candidates(
                plane, rings, np.asarray(ring_step, dtype=np.intp), np.asarray(ring_margin),
                offsets, cell_frames, shapes, None, runs=runs, n_samples=n_s,
            )  # fmt: skip
        if runs:
            r_first, r_count = merged_runs(
                np.concatenate([a for a, _ in runs]), np.concatenate([n for _, n in runs])
            )
            # groups of whole steps of at most RAYS_PER_CALL rays (one step at least)
            run_row = r_first // n_s
            per_step = np.bincount(run_row, weights=r_count, minlength=len(steps))
            cum = np.concatenate([[0], np.cumsum(per_step)])
            cuts = [0]
            while cuts[-1] < len(steps):
                a = cuts[-1]
                cuts.append(
                    max(a + 1, int(np.searchsorted(cum, cum[a] + RAYS_PER_CALL, "right")) - 1)
                )
            run_at = np.searchsorted(run_row, cuts)
            for (a, b), (ra, rb) in zip(
                itertools.pairwise(cuts), itertools.pairwise(run_at), strict=True
            ):
                if rb == ra:
                    continue
                started = _submit_runs(
                    tracer, origins12, s32[steps[a:b]], r_first[ra:rb] - a * n_s,
                    r_count[ra:rb], n_s,
                )  # fmt: skip
                in_flight.append((started, steps[a:b], block[a:b]))
            traced += int(r_count.sum())
        # the tracer works on this block while the previous one is finished
        # (and the next one's candidates are found)
        while in_flight and in_flight[0][1][0] < first:
            _finish(*in_flight.popleft())
        if progress is not None:
            progress(len(steps))
    while in_flight:
        _finish(*in_flight.popleft())
    return packed, shapes, offsets, lit_fraction, _RayStats(traced, brute)


# --------------------------------------------------------------------------------------
# The one call
# --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class ShadingResult:
    """Lit fractions (and masks) of every cell at every step.

    Attributes
    ----------
    sun_body : (n_t, 3) float
        Unit sun vectors in the body frame.
    lit_fraction : (n_t, n_cells) float
        Fraction of each cell's area in direct sunlight, in [0, 1].
    cos_incidence : (n_t, n_cells) float
        ``max(0, n . s)``.
    method : str
        The method used: ``"exact"``, ``"sampled"`` or ``"rays"`` (never
        ``"auto"``: see ``info``).
    resolution_mm : float or None
        Sample spacing of the rays method [mm].
    sun_disk : str
        ``"point"`` or ``"disk"``.
    masks : lusee_geom.tables.CellMasks or None
        Bit-packed sun masks (rays only; True = sunlit sample).
    rays_traced, rays_brute_force : int
        Rays actually traced and rays a brute-force run would trace.
    lit_error_bound : (n_t, n_cells) float or None
        ``sampled`` only: a-posteriori bound on ``|lit_fraction - exact|``
        (:mod:`lusee_geom.sampled`).
    info : dict
        How the result was computed: ``requested`` (the method asked for),
        ``path`` (the method used, as ``method``), ``reason`` (why ``auto``
        chose it) and method-specific counters.
    """

    sun_body: NDArray[np.float64]
    lit_fraction: NDArray[np.float64]
    cos_incidence: NDArray[np.float64]
    method: str
    resolution_mm: float | None
    sun_disk: str
    masks: Any = None
    rays_traced: int = 0
    rays_brute_force: int = 0
    lit_error_bound: Any = None
    info: dict[str, Any] = field(default_factory=dict)


def compute_shading(
    scene: ShadowScene,
    sun_body: ArrayLike,
    *,
    method: str = "auto",
    resolution_mm: float = 1.0,
    sun_disk: str = "point",
    angular_radius_deg: ArrayLike = SUN_ANGULAR_RADIUS_1AU_DEG,
    disk_samples: int = DISK_SAMPLES,
    backend: str = "auto",
    threads: int | None = None,
    cull: bool | str = True,
    progress: Callable[[int], None] | None = None,
    grid_mm: float | None = None,
    edge_tol_mm: float | None = None,
    max_depth: int | None = None,
    chunk_steps: int | None = None,
    exact_engine: str = "auto",
    through_holes: bool = True,
) -> ShadingResult:
    """Lit fraction of every cell at every sun direction.

    Parameters
    ----------
    scene : ShadowScene
        Occluders and cells (:meth:`ShadowScene.from_assembly`).
    sun_body : (n_t, 3) float
        Sun directions in the lander body frame (normalised here).
    method : {"auto", "exact", "sampled", "rays"}
        ``"exact"``: polygon projection (exact; by default the silhouette
        engine, :mod:`lusee_geom.exact`, whose cost follows the silhouettes
        except for open parts that cannot be closed). ``"sampled"``: adaptive
        ray sampling converged to the exact area within ``lit_error_bound``
        (:mod:`lusee_geom.sampled`; cost set by the shadow edges). ``"rays"``:
        a fixed sample grid with per-sample masks. ``"auto"`` (default): the
        cheaper of ``exact`` and ``sampled`` by estimated cost
        (:func:`auto_method`); the choice and its reason are in ``info``.
    resolution_mm : float [mm]
        Sample spacing for ``rays``.
    sun_disk : {"point", "disk"}
        Point sun at the disk centre, or the average over the solar disk.
    angular_radius_deg : float or (n_t,) float [deg]
        Solar angular radius for ``sun_disk="disk"`` (from the ephemeris
        distance; default its value at 1 au, 0.26656 deg).
    disk_samples : int
        Directions over the disk for ``sun_disk="disk"``.
    backend : {"auto", "embreex", "open3d", "triangle"}
        Ray backend for ``rays``.
    threads : int, optional
        Threads for ray tracing (default: all cores).
    cull : bool or {"proxy", "exact"}
        ``True`` / ``"proxy"`` (default): trace only samples that a
        conservative proxy shadow can reach (identical masks, cost set by the
        shadowed area); ``"exact"``: cull with the exact shadow polygons
        (costly for open or large non-convex parts); ``False``: brute force.
    progress : callable, optional
        Called with a step count as steps complete.
    grid_mm, edge_tol_mm, max_depth, chunk_steps : optional
        ``sampled``: initial grid [mm], edge tolerance [mm], refinement
        levels and steps per chunk (defaults in :mod:`lusee_geom.sampled`);
        ``chunk_steps`` also sets the fast exact engine's chunk
        (:data:`lusee_geom.exact.EXACT_CHUNK_STEPS`).
    through_holes : bool
        ``sampled`` only: add the light through the holes of open parts as
        polygons (:mod:`lusee_geom.hole_light`; the default). ``False`` leaves
        holes narrower than the grid to the rays, which miss most of them: on the
        1 M-triangle open deck of ``bench/cad.py`` 217 of 4678 (step, cell) pairs
        are then more than 1e-4 from the exact area (3 with it), in about half
        the time. Recorded in ``info``.
    exact_engine : {"auto", "silhouette", "reference"}
        ``exact`` only: ``"silhouette"`` is the fast engine
        (:mod:`lusee_geom.exact`: hull silhouettes for convex parts, silhouette
        loops for closed parts, open parts as they are by their fold and
        boundary edges or their hole fans);
        ``"reference"`` the original one (hull of all vertices per convex part,
        a manifold3d projection per solid, one piece per triangle otherwise;
        kept as the reference of the tests); ``"auto"``: the fast engine (also
        the faster on the built-in assembly). The engine used is in ``info``.

    Returns
    -------
    ShadingResult

    Raises
    ------
    InputError
        Unknown method or sun model, non-positive or oversized resolution,
        non-finite or zero sun vectors.
    """
    if method not in METHODS:
        raise InputError(f"expected one of {', '.join(METHODS)}, got {method!r}", field="method")
    if sun_disk not in SUN_DISK_MODELS:
        raise InputError(
            f"expected one of {', '.join(SUN_DISK_MODELS)}, got {sun_disk!r}", field="sun_disk"
        )
    if method == "rays" and not (math.isfinite(resolution_mm) and resolution_mm > 0):
        raise InputError(
            f"expected a positive resolution in mm, got {resolution_mm!r}", field="resolution_mm"
        )
    s = unit_sun_vectors(sun_body)
    layout = scene.layout
    cos_inc = np.clip(s @ layout.normal.T, 0.0, 1.0)
    cos_inc[cos_inc <= COS_MIN] = 0.0  # the same test that zeroes lit_fraction
    dirs = disk_directions(s, angular_radius_deg, disk_samples) if sun_disk == "disk" else s[None]
    masks = None
    traced = brute = 0
    info: dict[str, Any] = {"requested": method}
    bound = None
    if method == "auto":
        up = int(((s @ np.array([p.normal for p in scene.planes]).T) > COS_MIN).any(axis=1).sum())
        method, info["reason"] = auto_method(scene, n_steps=up)
    info["path"] = method
    if method == "sampled":
        from lusee_geom import sampled

        kw = {
            k: v
            for k, v in (
                ("grid_mm", grid_mm), ("edge_tol_mm", edge_tol_mm),
                ("max_depth", max_depth), ("chunk_steps", chunk_steps),
            )
            if v is not None
        }  # fmt: skip
        lit = np.zeros((len(s), layout.n_cells))
        bound = np.zeros((len(s), layout.n_cells))
        unresolved = pieces = 0
        for d in dirs:
            got = sampled.sampled_lit_fraction(
                scene, d, backend=backend, threads=threads, progress=progress,
                through_holes=through_holes, **kw,
            )  # fmt: skip
            lit += got.lit_fraction
            bound += got.error_bound
            traced += got.rays_traced
            unresolved += got.squares_unresolved
            pieces += got.hole_pieces
        lit /= len(dirs)
        bound /= len(dirs)
        info["squares_unresolved"] = unresolved
        info["through_holes"] = bool(through_holes)
        info["hole_pieces"] = pieces
    elif method == "exact":
        if exact_engine not in EXACT_ENGINES:
            raise InputError(
                f"expected one of {', '.join(EXACT_ENGINES)}, got {exact_engine!r}",
                field="exact_engine",
            )
        engine = "silhouette" if exact_engine == "auto" else exact_engine
        info["exact_engine"] = engine
        lit = np.zeros((len(s), layout.n_cells))
        for d in dirs:
            if engine == "reference":
                lit += _exact_lit(scene, d)[0]
            else:
                from lusee_geom.exact import EXACT_CHUNK_STEPS, exact_lit_fraction

                lit += exact_lit_fraction(scene, d, chunk_steps or EXACT_CHUNK_STEPS)
            if progress is not None:
                progress(len(s) // len(dirs))
        lit /= len(dirs)
    else:
        from lusee_geom.tables import CellMasks

        lit = np.zeros((len(s), layout.n_cells))
        for d in dirs:
            packed, shapes, offsets, frac, stats = _rays(
                scene, d, resolution_mm, backend, threads, cull, progress
            )
            traced += stats.rays_traced
            brute += stats.rays_brute_force
            lit += frac
            if sun_disk == "point":  # with the disk model a sample is partly lit: no mask
                masks = CellMasks(
                    shapes=shapes, offsets=offsets, packed=packed, resolution_mm=resolution_mm
                )
        lit /= len(dirs)
    lit[cos_inc <= COS_MIN] = 0.0
    return ShadingResult(
        sun_body=s,
        lit_fraction=lit,
        cos_incidence=cos_inc,
        method=method,
        resolution_mm=resolution_mm if method == "rays" else None,
        sun_disk=sun_disk,
        masks=masks,
        rays_traced=traced,
        rays_brute_force=brute,
        lit_error_bound=bound,
        info=info,
    )


def auto_method(scene: ShadowScene, n_steps: int | None = None) -> tuple[str, str]:
    """The method ``compute_shading(method="auto")`` uses for ``scene``, and why.

    ``exact`` unless it is estimated to cost more than
    :data:`AUTO_EXACT_PREFERENCE` times ``sampled`` (constants ``AUTO_*`` of this
    module, fitted on bench/cad.py): the fast exact engine costs, per sun-up step,
    ``AUTO_EXACT_S_PER_STEP`` plus per triangle of closed bodies, per triangle
    of open bodies and per non-convex body (:attr:`ShadowScene.part_kinds`,
    :meth:`ShadowScene.part_components`), plus a one-off preparation per
    triangle; ``sampled`` a base per step plus per body (all of them: many small
    bodies mean long shadow edges) and per triangle, plus a one-off base and per
    triangle.

    Parameters
    ----------
    scene : ShadowScene
    n_steps : int, optional
        Sun-up steps (default 1457, a lunar day at 15 min); sets the weight of
        the preparation.

    Returns
    -------
    method : {"exact", "sampled"}
    reason : str
        Both estimates and the counts behind them.
    """
    steps = 1457 if n_steps is None else max(1, int(n_steps))
    closed_tri = open_tri = bodies = all_bodies = 0
    for k in range(len(scene.meshes)):
        for kind, body in scene.part_components(k):
            if kind == "open":
                open_tri += len(body.faces)
            elif kind != "convex":
                closed_tri += len(body.faces)
            bodies += kind != "convex"
            all_bodies += 1
    tri = scene.n_triangles
    exact_s = tri * AUTO_EXACT_PREP_S_PER_TRIANGLE + steps * (
        AUTO_EXACT_S_PER_STEP
        + closed_tri * AUTO_EXACT_S_PER_CLOSED_TRIANGLE
        + open_tri * AUTO_EXACT_S_PER_OPEN_TRIANGLE
        + bodies * AUTO_EXACT_S_PER_BODY
    )
    sampled_s = (
        AUTO_SAMPLED_PREP_S
        + tri * AUTO_SAMPLED_PREP_S_PER_TRIANGLE
        + steps
        * (
            AUTO_SAMPLED_S_PER_STEP
            + all_bodies * AUTO_SAMPLED_S_PER_BODY
            + tri * AUTO_SAMPLED_S_PER_TRIANGLE
        )
    )
    counts = (
        f"{closed_tri} triangles in closed bodies, {open_tri} in open ones, {bodies} "
        f"non-convex bodies, {all_bodies} bodies in {len(scene.meshes)} parts, "
        f"{steps} sun-up steps"
    )
    if exact_s <= AUTO_EXACT_PREFERENCE * sampled_s:
        return "exact", (
            f"estimated exact {exact_s:.3g} s <= {AUTO_EXACT_PREFERENCE:g} x sampled "
            f"{sampled_s:.3g} s ({counts}): exact polygon shadows"
        )
    return "sampled", (
        f"estimated exact {exact_s:.3g} s > {AUTO_EXACT_PREFERENCE:g} x sampled "
        f"{sampled_s:.3g} s ({counts}): adaptive sampling (cost set by the shadow "
        "edges, not the triangles; gaps and holes narrower than its grid are missed)"
    )
