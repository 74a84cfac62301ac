"""Mesh intake for real CAD exports: units, merging, repairs, splitting, summaries.

:func:`lusee_geom.assembly.load_assembly` runs every part through
:func:`intake_mesh`. The steps, in order (``docs/cad_intake.md`` has the
details and the reasons):

1. **Units checked.** The part's largest bounding-box extent, in metres after
   the declared ``units``, must lie in :data:`PLAUSIBLE_EXTENT_M`; otherwise an
   :class:`~lusee_geom.errors.InputError` on the manifest field
   ``part[i].units`` names the extent and the unit that would make it
   plausible (:func:`suggest_units`). STEP files carry their own length unit,
   which cascadio converts to metres: ``units`` may be left out, and if given
   must agree with the unit in the STEP header (:func:`step_length_unit`).
2. **Vertices merged**: exactly coincident ones first (trimesh's
   ``merge_vertices``), then any closer than :data:`MERGE_TOL_REL` times the
   part's largest extent (stated in metres in the report).
3. **Degenerate faces** (area at most :data:`DEGENERATE_AREA_M2`) and
   **duplicate faces** (the same three vertices, in any order) dropped.
4. **Splitting** into connected components (manifest ``split = true``); a
   STEP file holding several solids is split into one part per solid unless
   ``split = false``.
5. **Winding** made consistent across manifold edges (the minority of each
   connected component is flipped); a watertight part wound inward is
   inverted.
6. **Open parts** reported with their hole count (boundary loops), total
   boundary length [m] and non-manifold edge count.
7. Optional **simplification** for previews (manifest ``simplify``, the
   fraction of triangles kept) by quadric decimation, with the shadow error it
   introduces measured (:func:`shadow_error`).

Every repair is announced by an :class:`AssemblyWarning` naming the manifest
and the part, and counted in the part's :class:`IntakeReport`;
:func:`part_summary` gives one plain record per part.
"""

from __future__ import annotations

import re
import warnings
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import trimesh
from numpy.typing import ArrayLike, NDArray
from scipy import sparse
from scipy.sparse import csgraph
from scipy.spatial import cKDTree

from lusee_geom.errors import InputError

__all__ = [
    "DEGENERATE_AREA_M2",
    "MERGE_TOL_REL",
    "PLAUSIBLE_EXTENT_M",
    "SHADOW_ERROR_CELLS",
    "SHADOW_ERROR_SAMPLES",
    "SHADOW_ERROR_SUN_DIRECTIONS",
    "STEP_LINEAR_DEFLECTION_M",
    "SUGGESTED_UNITS",
    "UNITS",
    "AssemblyWarning",
    "Body",
    "IntakeReport",
    "OpenEdges",
    "ShadowError",
    "fix_winding",
    "intake_mesh",
    "open_edges",
    "part_summary",
    "shadow_error",
    "simplify_mesh",
    "split_components",
    "step_length_unit",
    "suggest_units",
]

# --------------------------------------------------------------------------- constants

#: Accepted ``units`` and their scale to metres.
UNITS: dict[str, float] = {"m": 1.0, "cm": 1e-2, "mm": 1e-3, "in": 0.0254}
#: Plausible largest bounding-box extent of one part [m]: (min, max). The
#: instrument is about 1 m; its parts run from M2 screws and washers (a few mm)
#: to the 3 m monopoles, and nothing on the lander is 20 m long. A 1 m part
#: declared in mm (1 mm) and a part over 2 cm drawn in mm but read as metres
#: (over 20 m) both fall outside.
PLAUSIBLE_EXTENT_M: tuple[float, float] = (2e-3, 20.0)
#: Units tried, in this order, when a part's size is implausible (the usual
#: mix-up is mm against m).
SUGGESTED_UNITS: tuple[str, ...] = ("mm", "m", "cm", "in")
#: Vertices closer than this times the part's largest extent are merged
#: (1 um on a 1 m part: far above float32 round-off of STL and glTF, about
#: 6e-8 relative, far below any real feature).
MERGE_TOL_REL: float = 1e-6
#: Faces with area at most this [m2] are degenerate and dropped (1 um2).
DEGENERATE_AREA_M2: float = 1e-12
#: cascadio's default linear deflection of the STEP tessellation [m]
#: (``tol_linear = 0.01`` in the file's millimetres): the largest distance
#: between a tessellated facet and the true surface.
STEP_LINEAR_DEFLECTION_M: float = 1e-5
#: Sun directions (elevation, azimuth) [deg] on which :func:`shadow_error`
#: compares a simplified part with the original.
SHADOW_ERROR_SUN_DIRECTIONS: tuple[tuple[float, float], ...] = (
    (15.0, 0.0),
    (15.0, 135.0),
    (30.0, 60.0),
    (30.0, 240.0),
    (60.0, 300.0),
    (85.0, 30.0),
)
#: :func:`shadow_error` tiles the shadow region with this many cells a side ...
SHADOW_ERROR_CELLS: int = 6
#: ... each sampled by this many rays a side (the same rays for both meshes).
SHADOW_ERROR_SAMPLES: int = 40

_STEP_SUFFIXES = ("step", "stp")


class AssemblyWarning(UserWarning):
    """A part loaded, but not cleanly (repaired, open, inverted or simplified)."""


# --------------------------------------------------------------------------- records


@dataclass(frozen=True)
class OpenEdges:
    """Edges of a mesh that do not close it.

    Attributes
    ----------
    holes : int
        Boundary loops (connected chains of edges used by one face only).
    boundary_length_m : float [m]
        Total length of those edges.
    non_manifold_edges : int
        Edges used by more than two faces.
    """

    holes: int
    boundary_length_m: float
    non_manifold_edges: int


@dataclass(frozen=True)
class ShadowError:
    """Lit-fraction change a simplified part causes, from :func:`shadow_error`.

    Attributes
    ----------
    max_lit_fraction_diff : float
        Largest ``|lit_simplified - lit_original|`` over every cell and sun
        direction (the same ray samples for both meshes).
    mean_lit_fraction_diff : float
        Its mean over cells and directions.
    cell_size_m : float [m]
        Side of the square receiving cells.
    resolution_mm : float [mm]
        Ray sample spacing.
    n_directions : int
        Sun directions compared (:data:`SHADOW_ERROR_SUN_DIRECTIONS`).
    """

    max_lit_fraction_diff: float
    mean_lit_fraction_diff: float
    cell_size_m: float
    resolution_mm: float
    n_directions: int


@dataclass(frozen=True)
class IntakeReport:
    """What intake did to one part.

    Attributes
    ----------
    units : str
        Units the file's coordinates were read in.
    units_from : str
        ``"manifest"``, ``"default"`` or ``"STEP header"``.
    extent_m : float [m]
        Largest bounding-box extent of the whole file, in metres.
    merge_tol_m : float [m]
        Vertex merge tolerance used.
    merged_vertices : int
        Vertices removed by merging (beyond exact duplicates).
    degenerate_faces, duplicate_faces : int
        Faces dropped.
    flipped_faces : int
        Faces flipped to make the winding consistent.
    inverted : bool
        The whole (watertight) part was wound inward and inverted.
    open : OpenEdges
        Holes, boundary length and non-manifold edges after repair.
    piece : str or None
        ``"component k of n"`` or ``"solid k of n"`` for a split part.
    simplified_from : int or None
        Triangles before simplification (None if not simplified).
    shadow_error : ShadowError or None
        Shadow error introduced by simplification.
    """

    units: str
    units_from: str
    extent_m: float
    merge_tol_m: float
    merged_vertices: int = 0
    degenerate_faces: int = 0
    duplicate_faces: int = 0
    flipped_faces: int = 0
    inverted: bool = False
    open: OpenEdges = field(default_factory=lambda: OpenEdges(0, 0.0, 0))
    piece: str | None = None
    simplified_from: int | None = None
    shadow_error: ShadowError | None = None


@dataclass(frozen=True)
class Body:
    """One piece of a part after intake.

    Attributes
    ----------
    suffix : str or None
        ``None`` for an unsplit part, else ``"0"``, ``"1"``... (the part is
        then named ``name/suffix``).
    mesh : trimesh.Trimesh
        Placed in the body frame [m].
    watertight : bool
    report : IntakeReport
    """

    suffix: str | None
    mesh: trimesh.Trimesh
    watertight: bool
    report: IntakeReport


# --------------------------------------------------------------------------- units


def suggest_units(extent: float, declared: str | None = None) -> str | None:
    """The unit that makes a part of this size plausible.

    Parameters
    ----------
    extent : float
        Largest bounding-box extent in the file's own numbers.
    declared : str, optional
        The unit declared (never suggested).

    Returns
    -------
    str or None
        The first of :data:`SUGGESTED_UNITS` putting ``extent`` inside
        :data:`PLAUSIBLE_EXTENT_M`; None if none does.
    """
    lo, hi = PLAUSIBLE_EXTENT_M
    for unit in SUGGESTED_UNITS:
        if unit != declared and lo <= extent * UNITS[unit] <= hi:
            return unit
    return None


_STEP_SI = {"$": "m", ".MILLI.": "mm", ".CENTI.": "cm", ".MICRO.": "um", ".KILO.": "km"}
_STEP_NAMED = {
    "INCH": "in",
    "MILLIMETRE": "mm",
    "MILLIMETER": "mm",
    "METRE": "m",
    "METER": "m",
    "CENTIMETRE": "cm",
    "FOOT": "ft",
}


def step_length_unit(path: str | Path) -> str | None:
    """The length unit a STEP file declares.

    Parameters
    ----------
    path : str or path

    Returns
    -------
    str or None
        ``"mm"``, ``"m"``, ``"cm"``, ``"in"``... from the ``LENGTH_UNIT``
        entity; None when there is none or several different ones.
    """
    text = Path(path).read_bytes().decode("latin-1")
    found: set[str] = set()
    for ent in re.finditer(r"=\s*\(([^;]*?LENGTH_UNIT\s*\(\s*\)[^;]*?)\)\s*;", text):
        body = ent.group(1)
        si = re.search(r"SI_UNIT\s*\(\s*(\$|\.\w+\.)\s*,\s*\.METRE\.\s*\)", body)
        if si:
            found.add(_STEP_SI.get(si.group(1), si.group(1).strip(".").lower() + "m"))
            continue
        conv = re.search(r"CONVERSION_BASED_UNIT\s*\(\s*'([^']*)'", body)
        if conv:
            name = conv.group(1).strip().upper()
            found.add(_STEP_NAMED.get(name, name.lower()))
    return found.pop() if len(found) == 1 else None


def _check_units(
    extent_file: float,
    scale: float,
    units: str,
    units_from: str,
    *,
    label: str,
    src: str | Path,
    fld: str,
) -> None:
    lo, hi = PLAUSIBLE_EXTENT_M
    size = extent_file * scale
    if lo <= size <= hi:
        return
    how = {
        "manifest": f"units = {units!r}",
        "default": f"no units given (default {units!r})",
        "STEP header": f"the STEP header's unit {units!r}",
    }[units_from]
    want = f"outside the plausible {lo * 1e3:g} mm to {hi:g} m for one part of this instrument"
    if units_from == "STEP header":
        guess = suggest_units(size, "m")
        hint = (
            f"; the CAD export's unit looks wrong (the numbers look like {guess!r}): "
            "re-export the STEP with the right unit"
            if guess
            else ""
        )
    else:
        guess = suggest_units(extent_file, units)
        hint = f"; the coordinates look like {guess!r}: set units = {guess!r}" if guess else ""
    raise InputError(
        f"{label}: with {how} the part measures {size:.4g} m (largest bounding-box extent), "
        f"{want}{hint}",
        source=src,
        field=fld,
    )


# --------------------------------------------------------------------------- repairs


def _merge_close(mesh: trimesh.Trimesh, tol: float) -> int:
    """Merge vertices closer than ``tol`` (file units) in place; return how many went."""
    if tol <= 0 or len(mesh.vertices) < 2:
        return 0
    pairs = cKDTree(mesh.vertices).query_pairs(tol, output_type="ndarray")
    if len(pairs) == 0:
        return 0
    n = len(mesh.vertices)
    graph = sparse.coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(n, n))
    _, labels = csgraph.connected_components(graph, directed=False)
    # representative of each group: its lowest vertex index
    rep = np.full(labels.max() + 1, n, dtype=np.int64)
    np.minimum.at(rep, labels, np.arange(n))
    faces = rep[labels][mesh.faces]
    mesh.faces = faces
    before = n
    mesh.remove_unreferenced_vertices()
    return before - len(mesh.vertices)


def _edges(faces: NDArray[np.int64]) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """Directed edges ``(3f, 2)`` and, per edge, the inverse index of its unique sorted edge."""
    e = faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2)
    n = int(faces.max()) + 1 if len(faces) else 1
    key = np.minimum(e[:, 0], e[:, 1]) * n + np.maximum(e[:, 0], e[:, 1])  # int64, no overflow
    _, inv = np.unique(key, return_inverse=True)
    return e, inv.reshape(-1)


def open_edges(mesh: trimesh.Trimesh) -> OpenEdges:
    """Holes, boundary length and non-manifold edges of a mesh.

    Parameters
    ----------
    mesh : trimesh.Trimesh
        Vertices ``(n, 3) float [m]``.

    Returns
    -------
    OpenEdges
    """
    faces = np.asarray(mesh.faces, dtype=np.int64)
    if len(faces) == 0:
        return OpenEdges(0, 0.0, 0)
    e, inv = _edges(faces)
    count = np.bincount(inv)
    first = np.full(len(count), -1, dtype=np.int64)
    first[inv[::-1]] = np.arange(len(inv))[::-1]
    boundary = e[first[count == 1]]
    nonman = int((count > 2).sum())
    if len(boundary) == 0:
        return OpenEdges(0, 0.0, nonman)
    v = np.asarray(mesh.vertices, dtype=np.float64)
    length = float(np.linalg.norm(v[boundary[:, 0]] - v[boundary[:, 1]], axis=1).sum())
    nodes, local = np.unique(boundary, return_inverse=True)
    local = local.reshape(-1, 2)
    g = sparse.coo_matrix(
        (np.ones(len(local)), (local[:, 0], local[:, 1])), shape=(len(nodes), len(nodes))
    )
    holes, _ = csgraph.connected_components(g, directed=False)
    return OpenEdges(int(holes), length, nonman)


def _face_graph(faces: NDArray[np.int64]):
    """Adjacency of faces across manifold edges, and whether each pair agrees in winding.

    Returns ``(pairs (k, 2) int, consistent (k,) bool)``.
    """
    e, inv = _edges(faces)
    count = np.bincount(inv)
    order = np.argsort(inv, kind="stable")
    sorted_inv = inv[order]
    manifold = count[sorted_inv] == 2
    idx = order[manifold].reshape(-1, 2)  # the two directed edges of each manifold edge
    f = idx // 3
    # consistent winding: the shared edge runs in opposite directions
    consistent = (e[idx[:, 0], 0] == e[idx[:, 1], 1]) & (e[idx[:, 0], 1] == e[idx[:, 1], 0])
    keep = f[:, 0] != f[:, 1]
    return f[keep], consistent[keep]


def fix_winding(faces: ArrayLike) -> tuple[NDArray[np.int64], int]:
    """Make winding consistent across manifold edges, flipping the minority.

    Faces meeting at a non-manifold edge (used by more than two faces) are not
    linked through it, so no choice is forced there. In each connected
    component, a breadth-first traversal sets each face's orientation from its
    parent; the orientation class holding fewer faces is then flipped.

    Parameters
    ----------
    faces : (m, 3) int

    Returns
    -------
    faces : (m, 3) int
        The same faces, some reversed.
    flipped : int
        Faces reversed.
    """
    faces = np.asarray(faces, dtype=np.int64)
    m = len(faces)
    pairs, consistent = _face_graph(faces)
    if len(pairs) == 0 or consistent.all():
        return faces, 0
    # one graph over every component: a virtual root (node m) linked to the
    # first face of each, so a single breadth-first traversal reaches all faces
    _, labels = csgraph.connected_components(
        sparse.coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(m, m)),
        directed=False,
    )
    n_comp = int(labels.max()) + 1
    starts = np.full(n_comp, m, dtype=np.int64)
    np.minimum.at(starts, labels, np.arange(m))
    a = np.concatenate([pairs[:, 0], np.full(n_comp, m)])
    b = np.concatenate([pairs[:, 1], starts])
    rel = np.concatenate([~consistent, np.zeros(n_comp, dtype=bool)])
    g = sparse.coo_matrix((np.ones(len(a)), (a, b)), shape=(m + 1, m + 1)).tocsr()
    order, pred = csgraph.breadth_first_order(g, m, directed=False)
    order, pred = order.astype(np.int64), pred.astype(np.int64)  # int32 keys would overflow
    # orientation of each face relative to its tree parent
    key = np.minimum(a, b) * (m + 1) + np.maximum(a, b)
    srt = np.argsort(key)
    child = order[1:]
    parent = pred[child]
    ck = np.minimum(child, parent) * (m + 1) + np.maximum(child, parent)
    flip_rel = np.zeros(m + 1, dtype=bool)
    flip_rel[child] = rel[srt[np.searchsorted(key[srt], ck)]]
    # parity to the root by pointer jumping (log2 of the tree depth rounds)
    anc = pred.copy()
    anc[m] = m
    anc[anc < 0] = m
    parity = flip_rel.copy()
    while True:
        nxt = anc[anc]
        if np.array_equal(nxt, anc):
            break
        parity ^= parity[anc] & (anc != m)
        anc = nxt
    flip = parity[:m]
    # flip the minority of each component
    n_flip = np.bincount(labels, weights=flip, minlength=n_comp)
    n_all = np.bincount(labels, minlength=n_comp)
    flip = flip ^ (n_flip > n_all / 2)[labels]
    out = faces.copy()
    out[flip] = out[flip][:, ::-1]
    return out, int(flip.sum())


def split_components(faces: ArrayLike) -> list[NDArray[np.intp]]:
    """Face indices of each connected component (faces sharing a vertex).

    Parameters
    ----------
    faces : (m, 3) int

    Returns
    -------
    list of (m_k,) int
        In order of each component's first face.
    """
    faces = np.asarray(faces, dtype=np.int64)
    m = len(faces)
    n_v = int(faces.max()) + 1 if m else 0
    rows = np.repeat(np.arange(m), 3)
    g = sparse.coo_matrix((np.ones(3 * m), (rows, faces.reshape(-1) + m)), shape=(m + n_v,) * 2)
    _, labels = csgraph.connected_components(g, directed=False)
    face_labels = labels[:m]
    _, first, relabel = np.unique(face_labels, return_index=True, return_inverse=True)
    rank = np.argsort(np.argsort(first))
    comp = rank[relabel.reshape(-1)]
    order = np.argsort(comp, kind="stable")
    bounds = np.searchsorted(comp[order], np.arange(len(first) + 1))
    return [order[bounds[i] : bounds[i + 1]] for i in range(len(first))]


# --------------------------------------------------------------------------- intake


def _warn(src: str | Path, label: str, msg: str) -> None:
    warnings.warn(f"{src}: {label}: {msg}", AssemblyWarning, stacklevel=5)


def _validate(v: NDArray[np.float64], f: NDArray[Any], label: str, src, fld: str):
    if f.size == 0 or len(v) == 0:
        raise InputError(
            f"{label}: no triangles could be read (unreadable or empty mesh)",
            source=src,
            field=fld,
        )
    f = f.reshape(-1, 3).astype(np.int64)
    if not np.isfinite(v).all():
        n_bad = int((~np.isfinite(v)).any(axis=1).sum())
        raise InputError(
            f"{label}: {n_bad} vertices are not finite (NaN or inf)", source=src, field=fld
        )
    if f.min() < 0 or f.max() >= len(v):
        raise InputError(
            f"{label}: face indices out of range [0, {len(v)})", source=src, field=fld
        )
    return f


def intake_mesh(
    bodies: Sequence[tuple[ArrayLike, ArrayLike]],
    *,
    scale: float,
    transform: NDArray[np.float64],
    label: str,
    src: str | Path,
    fld: str,
    units: str = "m",
    units_from: str = "default",
    units_fld: str | None = None,
    check_units: bool = True,
    split: bool | None = None,
    simplify: float | None = None,
) -> list[Body]:
    """Check, merge, repair, split and place the meshes of one manifest part.

    Parameters
    ----------
    bodies : sequence of (vertices, faces)
        The file's solids (one entry for a mesh file; one per solid for a
        STEP file), vertices ``(n, 3) float`` in file units, faces
        ``(m, 3) int``.
    scale : float
        File units to metres.
    transform : (4, 4) float
        Placement of the metre-scaled coordinates in the body frame.
    label, src, fld : str
        Part label, manifest (source) and field for messages.
    units, units_from : str
        The unit used and where it came from (for messages and the report).
    units_fld : str, optional
        Field named by a units error (default ``fld``).
    check_units : bool
        Check the extent against :data:`PLAUSIBLE_EXTENT_M`.
    split : bool or None
        True: one body per connected component. None: one per solid when
        ``bodies`` has several. False: everything as one body.
    simplify : float, optional
        Fraction of triangles kept, in (0, 1), by quadric decimation
        (:func:`simplify_mesh`); the shadow error is measured.

    Returns
    -------
    list of Body

    Raises
    ------
    InputError
        No triangles, non-finite vertices, bad indices, implausible units,
        every face degenerate.
    """
    checked = []
    for bv, bf in bodies:
        v = np.asarray(bv, dtype=np.float64).reshape(-1, 3)
        checked.append((v, _validate(v, np.asarray(bf), label, src, fld)))
    if not checked:
        raise InputError(f"{label}: the file holds no solid", source=src, field=fld)
    used = np.concatenate(
        [v[np.bincount(f.reshape(-1), minlength=len(v)) > 0] for v, f in checked]
    )
    extent_file = float(np.ptp(used, axis=0).max())
    if check_units:
        _check_units(
            extent_file, scale, units, units_from, label=label, src=src, fld=units_fld or fld
        )
    by_solid = split is None and len(checked) > 1
    if not by_solid:
        offs = np.cumsum([0] + [len(v) for v, _ in checked])
        checked = [
            (
                np.concatenate([v for v, _ in checked]),
                np.concatenate([f + o for (_, f), o in zip(checked, offs[:-1], strict=True)]),
            )
        ]
    out: list[Body] = []
    for k, (v, f) in enumerate(checked):
        piece = f"solid {k} of {len(checked)}" if by_solid else None
        solid_label = _sub_label(label, str(k) if by_solid else None)
        mesh, counts = _clean(v, f, scale, extent_file, solid_label, src, fld)
        tol_m = MERGE_TOL_REL * extent_file * scale
        if split:
            comps = split_components(mesh.faces)
            if len(comps) == 1:
                groups = [(None, mesh)]
            else:
                groups = [
                    (str(i), mesh.submesh([c], append=True, repair=False))
                    for i, c in enumerate(comps)
                ]
                _warn(src, label, f"split into {len(comps)} connected components")
        else:
            groups = [(str(k) if by_solid else None, mesh)]
        for suffix, m in groups:
            if split and suffix is not None:
                piece = f"component {suffix} of {len(groups)}"
            sub_label = _sub_label(label, suffix)
            body = _finish(
                m,
                scale,
                transform,
                sub_label,
                src,
                IntakeReport(
                    units=units,
                    units_from=units_from,
                    extent_m=extent_file * scale,
                    merge_tol_m=tol_m,
                    piece=piece,
                    **counts,
                ),
                suffix,
            )
            if simplify is not None:
                body = _simplify_body(body, simplify, sub_label, src)
            out.append(body)
    return out


def _sub_label(label: str, suffix: str | None) -> str:
    """``part 'name'`` -> ``part 'name/0'``."""
    if suffix is None:
        return label
    return f"{label[:-1]}/{suffix}'" if label.endswith("'") else f"{label}/{suffix}"


def _clean(v, f, scale, extent_file, label, src, fld) -> tuple[trimesh.Trimesh, dict[str, int]]:
    """Merge vertices and drop degenerate and duplicate faces (file coordinates)."""
    mesh = trimesh.Trimesh(vertices=v, faces=f, process=False)
    mesh.merge_vertices(merge_tex=True, merge_norm=True)
    merged = _merge_close(mesh, MERGE_TOL_REL * extent_file)
    if merged:
        _warn(
            src,
            label,
            f"merged {merged} vertices closer than {MERGE_TOL_REL * extent_file * scale:.3g} m",
        )
    area_m2 = mesh.area_faces * scale**2
    keep = area_m2 > DEGENERATE_AREA_M2
    n_degen = int((~keep).sum())
    if n_degen:
        if n_degen == len(keep):
            raise InputError(
                f"{label}: every face is degenerate (area <= {DEGENERATE_AREA_M2} m2)",
                source=src,
                field=fld,
            )
        _warn(
            src,
            label,
            f"dropped {n_degen} degenerate faces (area <= {DEGENERATE_AREA_M2} m2) of {len(keep)}",
        )
        mesh.update_faces(keep)
    faces = np.asarray(mesh.faces)
    first = np.sort(trimesh.grouping.unique_rows(np.sort(faces, axis=1))[0])
    n_dup = len(faces) - len(first)
    if n_dup:
        _warn(src, label, f"dropped {n_dup} duplicate faces (same three vertices) of {len(faces)}")
        keep_dup = np.zeros(len(faces), dtype=bool)
        keep_dup[first] = True
        mesh.update_faces(keep_dup)
    if n_degen or n_dup:
        mesh.remove_unreferenced_vertices()
    return mesh, {"merged_vertices": merged, "degenerate_faces": n_degen, "duplicate_faces": n_dup}


def _finish(
    mesh: trimesh.Trimesh,
    scale: float,
    transform: NDArray[np.float64],
    label: str,
    src,
    report: IntakeReport,
    suffix: str | None,
) -> Body:
    """Fix winding, place, invert if inward, and report open edges."""
    faces, flipped = fix_winding(mesh.faces)
    if flipped:
        _warn(
            src,
            label,
            f"inconsistent winding fixed: flipped {flipped} of {len(faces)} faces",
        )
    m = transform[:3, :3] * scale
    placed = np.asarray(mesh.vertices) @ m.T + transform[:3, 3]
    out = trimesh.Trimesh(vertices=placed + 0.0, faces=faces, process=False)
    watertight = bool(out.is_watertight)
    inverted = False
    if watertight and out.is_winding_consistent and out.volume < 0:
        _warn(src, label, "faces wound inward (negative volume); inverted")
        out = trimesh.Trimesh(vertices=out.vertices, faces=out.faces[:, ::-1], process=False)
        inverted = True
    holes = OpenEdges(0, 0.0, 0) if watertight else open_edges(out)
    if not watertight:
        _warn(
            src,
            label,
            f"mesh is not watertight: {holes.holes} holes (boundary loops), boundary length "
            f"{holes.boundary_length_m:.4g} m, {holes.non_manifold_edges} non-manifold edges; "
            "it still casts shadows, but volume and exact projected shadows may be wrong",
        )
    rep = IntakeReport(
        **{
            **{k: getattr(report, k) for k in report.__dataclass_fields__},
            "flipped_faces": flipped,
            "inverted": inverted,
            "open": holes,
        }
    )
    return Body(suffix=suffix, mesh=out, watertight=watertight, report=rep)


# --------------------------------------------------------------------------- simplification


def simplify_mesh(mesh: trimesh.Trimesh, fraction: float) -> trimesh.Trimesh:
    """Quadric decimation keeping about ``fraction`` of the triangles.

    Parameters
    ----------
    mesh : trimesh.Trimesh
    fraction : float
        In (0, 1).

    Returns
    -------
    trimesh.Trimesh
        New mesh (``process=False``); at least 4 faces are asked for.

    Raises
    ------
    ImportError
        Without the ``fast_simplification`` package (the ``simplify`` extra).
    """
    from fast_simplification import simplify

    target = max(4, round(len(mesh.faces) * fraction))
    v, f = simplify(
        np.ascontiguousarray(mesh.vertices, dtype=np.float64),
        np.ascontiguousarray(mesh.faces, dtype=np.int64),
        target_count=target,
    )
    return trimesh.Trimesh(vertices=v, faces=f, process=False)


def _sun_vectors() -> NDArray[np.float64]:
    el, az = np.radians(np.array(SHADOW_ERROR_SUN_DIRECTIONS)).T
    return np.stack([np.cos(el) * np.sin(az), np.cos(el) * np.cos(az), np.sin(el)], axis=1)


def shadow_error(original: trimesh.Trimesh, simplified: trimesh.Trimesh) -> ShadowError:
    """Lit-fraction change on a receiving plane when ``original`` is replaced.

    A horizontal plane just below the original's lowest point is tiled with
    :data:`SHADOW_ERROR_CELLS` squared cells covering every shadow the part
    casts for :data:`SHADOW_ERROR_SUN_DIRECTIONS`; both meshes are shaded with
    :func:`lusee_geom.shading.compute_shading` (``method="rays"``, brute force,
    :data:`SHADOW_ERROR_SAMPLES` samples a cell side, the same samples for
    both), and the lit fractions compared.

    Parameters
    ----------
    original, simplified : trimesh.Trimesh
        Vertices ``(n, 3) float [m]``, same frame.

    Returns
    -------
    ShadowError
    """
    from lusee_geom.layout import Layout
    from lusee_geom.shading import ShadowScene, compute_shading

    s = _sun_vectors()
    lo, hi = np.asarray(original.bounds)
    z0 = lo[2] - 1e-3 * max(float(np.ptp(original.bounds, axis=0).max()), 1e-3)
    corners = np.array(
        [[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])]
    )
    t = (corners[None, :, 2] - z0) / s[:, None, 2]  # (d, 8)
    foot = corners[None, :, :2] - t[..., None] * s[:, None, :2]
    x0, y0 = foot.reshape(-1, 2).min(axis=0)
    x1, y1 = foot.reshape(-1, 2).max(axis=0)
    n = SHADOW_ERROR_CELLS
    size = max(x1 - x0, y1 - y0) / n
    cx = x0 + size * (np.arange(n) + 0.5)
    cy = y0 + size * (np.arange(n) + 0.5)
    gx, gy = np.meshgrid(cx, cy, indexing="ij")
    k = n * n
    layout = Layout(
        [f"c{i}" for i in range(k)],
        ["s"] * k,
        ["probe"] * k,
        np.stack([gx.ravel(), gy.ravel(), np.full(k, z0)], axis=1),
        np.tile([1.0, 0.0, 0.0], (k, 1)),
        np.tile([0.0, 1.0, 0.0], (k, 1)),
        np.full(k, size),
        np.full(k, size),
    )
    res_mm = size / SHADOW_ERROR_SAMPLES * 1e3
    lit = [
        compute_shading(
            ShadowScene([m], layout), s, method="rays", resolution_mm=res_mm, cull=False
        ).lit_fraction
        for m in (original, simplified)
    ]
    d = np.abs(lit[1] - lit[0])
    return ShadowError(
        max_lit_fraction_diff=float(d.max()),
        mean_lit_fraction_diff=float(d.mean()),
        cell_size_m=float(size),
        resolution_mm=float(res_mm),
        n_directions=len(s),
    )


def _simplify_body(body: Body, fraction: float, label: str, src) -> Body:
    simple = simplify_mesh(body.mesh, fraction)
    area = simple.area_faces
    if (area <= DEGENERATE_AREA_M2).any():
        simple.update_faces(area > DEGENERATE_AREA_M2)
        simple.remove_unreferenced_vertices()
    err = shadow_error(body.mesh, simple)
    _warn(
        src,
        label,
        f"simplified for preview: {len(body.mesh.faces)} -> {len(simple.faces)} triangles, "
        f"lit fraction changed by at most {err.max_lit_fraction_diff:.3g} "
        f"({err.n_directions} sun directions, {err.cell_size_m:.3g} m cells)",
    )
    rep = {k: getattr(body.report, k) for k in body.report.__dataclass_fields__}
    rep.update(simplified_from=len(body.mesh.faces), shadow_error=err)
    return Body(
        suffix=body.suffix,
        mesh=simple,
        watertight=bool(simple.is_watertight),
        report=IntakeReport(**rep),
    )


# --------------------------------------------------------------------------- STEP and files


def read_step_bodies(path: Path) -> list[tuple[NDArray[np.float64], NDArray[np.int64]]]:
    """Every solid of a STEP file, in metres, through trimesh and cascadio.

    Parameters
    ----------
    path : path

    Returns
    -------
    list of (vertices (n, 3) float [m], faces (m, 3) int)
        One per scene node holding geometry, node transforms applied, in the
        file's order of solids.
    """
    loaded = trimesh.load(path, process=False)
    if isinstance(loaded, trimesh.Trimesh):
        return [(np.asarray(loaded.vertices), np.asarray(loaded.faces))]
    if not isinstance(loaded, trimesh.Scene):
        return []
    names = list(loaded.geometry)
    nodes = []
    for node in loaded.graph.nodes_geometry:
        tf, gname = loaded.graph[node]
        geom = loaded.geometry[gname]
        if isinstance(geom, trimesh.Trimesh) and len(geom.faces):
            nodes.append((names.index(gname), str(node), tf, geom))
    nodes.sort(key=lambda n: (n[0], n[1]))
    return [
        (trimesh.transform_points(np.asarray(g.vertices), tf), np.asarray(g.faces))
        for _, _, tf, g in nodes
    ]


def is_step(path: str | Path) -> bool:
    """True for a ``.step`` / ``.stp`` file name."""
    return Path(path).suffix.lower().lstrip(".") in _STEP_SUFFIXES


# --------------------------------------------------------------------------- summary


def part_summary(assembly: Any) -> list[dict[str, Any]]:
    """One plain (JSON-ready) record per part of an assembly.

    Parameters
    ----------
    assembly : lusee_geom.assembly.Assembly

    Returns
    -------
    list of dict
        Per part, in order: ``name``, ``group``, ``n_triangles``,
        ``watertight`` (bool), ``convex`` (bool), ``bbox_min_m`` and
        ``bbox_max_m`` (3 floats [m], body frame, turntable 0),
        ``extent_m`` (3 floats [m]), ``volume_m3`` (float [m3], None when
        not watertight), ``holes`` (int, boundary loops),
        ``boundary_length_m`` (float [m]), ``non_manifold_edges`` (int),
        ``units`` and ``units_from`` (str, None for an in-memory part),
        ``merge_tol_m`` (float [m] or None), ``repairs`` (dict of counts:
        ``merged_vertices``, ``degenerate_faces``, ``duplicate_faces``,
        ``flipped_faces``, ``inverted``), ``piece`` (str or None),
        ``simplified_from`` (int or None), ``shadow_error`` (dict or None),
        ``source`` (str or None).
    """
    rows = []
    for p in assembly.parts:
        mesh = p.mesh
        lo, hi = mesh.bounds
        rep: IntakeReport | None = getattr(p, "intake", None)
        holes = rep.open if rep is not None else open_edges(mesh)
        rows.append(
            {
                "name": p.name,
                "group": p.group,
                "n_triangles": len(mesh.faces),
                "watertight": bool(p.is_watertight),
                "convex": bool(mesh.is_convex),
                "bbox_min_m": [float(x) for x in lo],
                "bbox_max_m": [float(x) for x in hi],
                "extent_m": [float(x) for x in hi - lo],
                "volume_m3": float(mesh.volume) if p.is_watertight else None,
                "holes": holes.holes,
                "boundary_length_m": holes.boundary_length_m,
                "non_manifold_edges": holes.non_manifold_edges,
                "units": None if rep is None else rep.units,
                "units_from": None if rep is None else rep.units_from,
                "merge_tol_m": None if rep is None else rep.merge_tol_m,
                "repairs": {
                    k: (getattr(rep, k) if rep is not None else 0)
                    for k in (
                        "merged_vertices",
                        "degenerate_faces",
                        "duplicate_faces",
                        "flipped_faces",
                        "inverted",
                    )
                },
                "piece": None if rep is None else rep.piece,
                "simplified_from": None if rep is None else rep.simplified_from,
                "shadow_error": (
                    None if rep is None or rep.shadow_error is None else asdict(rep.shadow_error)
                ),
                "source": None if p.source is None else str(p.source),
            }
        )
    return rows
