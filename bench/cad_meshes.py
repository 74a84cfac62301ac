"""CAD-like occluder meshes for bench/cad.py, built with manifold3d booleans.

The LuSEE-Night top deck (``builtin:lusee_night`` dimensions: enclosure,
turntable, four deployers, four 3 m monopoles, S-band mast and patch, four
preamps), each part non-convex (pockets, bores, slots, hubs) and watertight,
tessellated to a target total triangle count (more circle segments, then
``Manifold.refine``), optionally made non-watertight by dropping a few
percent of the faces as CAD exporters do; and an assembly of many small
watertight parts (bolts and brackets) on the deck.

Meshes are cached as ``.npz`` (vertices float64, faces int64; no pickle)
under ``bench/results/meshes/`` so every benchmark subprocess loads the same
geometry.
"""

from __future__ import annotations

import math
from pathlib import Path

import manifold3d as mf
import numpy as np
import trimesh

__all__ = ["CACHE", "assembly", "bolts", "load_or_build"]

CACHE = Path(__file__).resolve().parent / "results" / "meshes"

#: Fraction of faces dropped to make a mesh non-watertight.
DROP_FRACTION = 0.03


def _cyl(r: float, h: float, seg: int, z0: float = 0.0) -> mf.Manifold:
    return mf.Manifold.cylinder(h, r, r, seg).translate((0.0, 0.0, z0))


def _box(lo, hi) -> mf.Manifold:
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    return mf.Manifold.cube(tuple(hi - lo)).translate(tuple(lo))


def _rod_x(r: float, x0: float, x1: float, y: float, z: float, seg: int) -> mf.Manifold:
    return mf.Manifold.cylinder(x1 - x0, r, r, seg).rotate((0.0, 90.0, 0.0)).translate((x0, y, z))


def _parts(seg: int) -> dict[str, mf.Manifold]:
    """Watertight non-convex parts in the body frame [m] with ``seg`` circle segments."""
    parts: dict[str, mf.Manifold] = {}
    parts["enclosure"] = _box([-0.5, -0.5, -0.7], [0.5, 0.5, 0.0]) - _box(
        [-0.4, -0.4, -0.72], [0.4, 0.4, -0.1]
    )  # open-bottom shell (a pocket from below), top face flat at z = 0
    parts["turntable"] = _cyl(0.15, 0.02, seg) - _cyl(0.03, 0.03, seg, -0.005)
    for name, rot in (("px", 0.0), ("py", 90.0), ("mx", 180.0), ("my", 270.0)):
        dep = _box([0.08, -0.03, 0.02], [0.2, 0.03, 0.104]) - _box(
            [0.1, -0.02, 0.05], [0.21, 0.02, 0.09]
        )  # a slot for the stacer
        dep = dep + _rod_x(0.01, 0.2, 0.215, 0.0, 0.07, seg)  # a boss
        parts[f"deployer_{name}"] = dep.rotate((0.0, 0.0, rot))
        rod = _rod_x(0.006, 0.2, 3.2, 0.0, 0.07, seg) + _rod_x(0.009, 0.2, 0.26, 0.0, 0.07, seg)
        parts[f"monopole_{name}"] = rod.rotate((0.0, 0.0, rot))
        pre = _box([0.039, 0.039, 0.02], [0.117, 0.117, 0.05]) - _cyl(
            0.01, 0.04, seg, 0.03
        ).translate((0.078, 0.078, 0.0))
        parts[f"preamp_{name}"] = pre.rotate((0.0, 0.0, rot))
    parts["sband"] = (_cyl(0.025, 0.07, seg, 0.02) - _cyl(0.015, 0.08, seg, 0.025)) + _box(
        [-0.06, -0.06, 0.088], [0.06, 0.06, 0.1]
    )
    return parts


def _trimesh(m: mf.Manifold) -> trimesh.Trimesh:
    g = m.to_mesh()
    return trimesh.Trimesh(np.asarray(g.vert_properties[:, :3], float), g.tri_verts, process=False)


def assembly(target_triangles: int) -> list[trimesh.Trimesh]:
    """The deck parts tessellated to about ``target_triangles`` in total (watertight)."""
    seg = 16
    parts = _parts(seg)
    total = sum(p.num_tri() for p in parts.values())
    # more segments first (curvature), then refine the flat faces too
    seg = max(16, int(16 * math.sqrt(target_triangles / total)))
    parts = _parts(min(seg, 2048))
    total = sum(p.num_tri() for p in parts.values())
    n = max(1, round(math.sqrt(target_triangles / total)))
    return [_trimesh(p.refine(n) if n > 1 else p) for p in parts.values()]


def bolts(n_parts: int = 500, seed: int = 0) -> list[trimesh.Trimesh]:
    """``n_parts`` small watertight parts (bolts, L brackets) on the deck around the
    turntable (|x|, |y| < 0.33 m, outside r = 0.16 m), about 90 triangles each."""
    rng = np.random.default_rng(seed)
    out = []
    while len(out) < n_parts:
        x, y = rng.uniform(-0.33, 0.33, 2)
        if math.hypot(x, y) < 0.16:
            continue
        if len(out) % 2 == 0:  # a bolt: hex head on a shaft
            b = _cyl(0.004, 0.012, 12) + mf.Manifold.cylinder(0.004, 0.007, 0.007, 6).translate(
                (0.0, 0.0, 0.012)
            )
        else:  # an L bracket with a hole
            b = (
                _box([0, 0, 0], [0.02, 0.004, 0.015]) + _box([0, 0, 0], [0.02, 0.012, 0.003])
            ) - _cyl(0.0025, 0.01, 8, -0.001).translate((0.01, 0.008, 0.0))
        b = b.rotate((0.0, 0.0, float(rng.uniform(0, 360)))).translate((x, y, 0.0))
        out.append(_trimesh(b))
    return out


def drop_faces(
    meshes: list[trimesh.Trimesh], fraction: float = DROP_FRACTION, seed: int = 1
) -> list[trimesh.Trimesh]:
    """Non-watertight copies: ``fraction`` of each part's faces removed at random."""
    rng = np.random.default_rng(seed)
    out = []
    for m in meshes:
        keep = rng.random(len(m.faces)) >= fraction
        out.append(trimesh.Trimesh(m.vertices, m.faces[keep], process=False))
    return out


def load_or_build(name: str) -> list[trimesh.Trimesh]:
    """A named case, e.g. ``"wt-1000"``, ``"open-1000000"``, ``"bolts-500"``,
    ``"bolts-one"`` (the 500 parts as one mesh), cached as ``.npz``."""
    path = CACHE / f"{name}.npz"
    if path.is_file():
        with np.load(path, allow_pickle=False) as z:
            n = int(z["n"])
            return [trimesh.Trimesh(z[f"v{i}"], z[f"f{i}"], process=False) for i in range(n)]
    kind, _, size = name.partition("-")
    if kind == "wt":
        meshes = assembly(int(size))
    elif kind == "open":
        meshes = drop_faces(load_or_build(f"wt-{size}"))
    elif kind == "bolts" and size == "one":
        meshes = [trimesh.util.concatenate(load_or_build("bolts-500"))]
    elif kind == "bolts":
        meshes = bolts(int(size))
    else:
        raise ValueError(f"unknown case {name!r}")
    CACHE.mkdir(parents=True, exist_ok=True)
    arrays = {"n": np.array(len(meshes))}
    for i, m in enumerate(meshes):
        arrays[f"v{i}"] = np.asarray(m.vertices, float)
        arrays[f"f{i}"] = np.asarray(m.faces, np.int64)
    np.savez(path, **arrays)
    return meshes
