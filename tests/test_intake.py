"""Mesh intake: units, merging, duplicate/degenerate faces, winding, holes, splitting, summary.

Every mesh here is generated (trimesh primitives, manifold3d booleans) and
damaged on purpose the way CAD exporters damage them.
"""

from __future__ import annotations

import math
import warnings
from pathlib import Path

import manifold3d as m3
import numpy as np
import pytest
import tomli_w
import trimesh

from lusee_geom.assembly import AssemblyWarning, load_assembly, load_part, read_manifest
from lusee_geom.errors import InputError
from lusee_geom.intake import (
    MERGE_TOL_REL,
    PLAUSIBLE_EXTENT_M,
    fix_winding,
    open_edges,
    part_summary,
    shadow_error,
    simplify_mesh,
    split_components,
    suggest_units,
)

# trimesh writes PLY in float32: positions, lengths and volumes agree to ~1e-7 relative
VOL_RTOL = 1e-6
LEN_RTOL = 1e-6


def _manifest(tmp: Path, parts: list[dict]) -> Path:
    path = tmp / "assembly.toml"
    path.write_text(tomli_w.dumps({"part": parts}), encoding="utf-8")
    return path


def _one(tmp: Path, mesh: trimesh.Trimesh, **entry) -> Path:
    mesh.export(tmp / "m.ply")
    return _manifest(tmp, [{"name": "p", "file": "m.ply", "group": "fixed", **entry}])


def _bracket() -> trimesh.Trimesh:
    """A 100 x 60 x 20 mm plate with two 16 mm through-holes, by manifold3d [m]."""
    plate = m3.Manifold.cube([0.1, 0.06, 0.02])
    for x in (0.025, 0.075):
        plate = plate - m3.Manifold.cylinder(0.03, 0.008, 0.008, 64).translate([x, 0.03, -0.005])
    m = plate.to_mesh()
    return trimesh.Trimesh(m.vert_properties[:, :3], m.tri_verts, process=False)


def _load_quiet(path: Path):
    with warnings.catch_warnings():
        warnings.simplefilter("error", AssemblyWarning)
        return load_assembly(path)


def _messages(record) -> str:
    return "\n".join(str(w.message) for w in record if issubclass(w.category, AssemblyWarning))


# --------------------------------------------------------------------------- units


def test_bounds_constant_covers_the_instrument() -> None:
    lo, hi = PLAUSIBLE_EXTENT_M
    assert lo <= 3e-3 and hi >= 3.5  # M2/M3 screws ... 3 m monopoles
    assert lo > 1e-3 and hi < 1000.0  # 1 m declared mm, 1 m drawn in mm read as m


@pytest.mark.parametrize(
    ("extents", "declared", "want"),
    [
        ((1.0, 1.0, 0.7), "mm", "m"),  # a 1 m enclosure declared mm -> 1 mm
        ((1000.0, 1000.0, 700.0), None, "mm"),  # mm file read as metres -> 1000 m
        ((1000.0, 1000.0, 700.0), "m", "mm"),
        ((3000.0, 20.0, 20.0), "m", "mm"),  # a monopole in mm
    ],
)
def test_implausible_units_name_manifest_part_field_and_suggestion(
    tmp_path: Path, extents, declared, want
) -> None:
    entry = {} if declared is None else {"units": declared}
    path = _one(tmp_path, trimesh.creation.box(extents=extents), **entry)
    with pytest.raises(InputError) as info:
        load_assembly(path)
    err = info.value
    assert err.source == str(path) and err.field == "part[0].units"
    msg = str(err)
    assert "'p'" in msg and f"set units = {want!r}" in msg
    assert "plausible" in msg and " m (largest bounding-box extent)" in msg
    if declared is None:
        assert "default 'm'" in msg


def test_suggested_unit_loads(tmp_path: Path) -> None:
    path = _one(tmp_path, trimesh.creation.box(extents=(1000.0, 1000.0, 700.0)), units="mm")
    p = _load_quiet(path).parts[0]
    np.testing.assert_allclose(p.mesh.extents, [1.0, 1.0, 0.7])
    assert p.intake.units == "mm" and p.intake.units_from == "manifest"
    assert part_summary(_load_quiet(path))[0]["units"] == "mm"


def test_suggest_units_and_small_parts() -> None:
    assert suggest_units(1.0, "mm") == "m"
    assert suggest_units(40.0, "m") == "mm"  # a 40 mm bracket read as 40 m
    assert suggest_units(0.5, "mm") == "m"
    assert suggest_units(1e9) is None


def test_split_and_simplify_options_are_checked(tmp_path: Path) -> None:
    for key, bad in (("split", "yes"), ("simplify", 1.5), ("simplify", 0)):
        path = _one(tmp_path, trimesh.creation.box(extents=(0.1, 0.1, 0.1)), **{key: bad})
        with pytest.raises(InputError, match=key) as info:
            read_manifest(path)
        assert info.value.field == f"part[0].{key}"


# --------------------------------------------------------------------------- merging


def test_per_face_duplicated_and_jittered_vertices_merge_watertight(tmp_path: Path) -> None:
    """As STEP tessellations arrive: every face with its own vertices, float noise."""
    src = _bracket()
    tri = src.triangles.reshape(-1, 3)
    rng = np.random.default_rng(0)
    tol_m = MERGE_TOL_REL * 0.1  # 0.1 m is the bracket's largest extent
    tri = tri + rng.uniform(-0.2, 0.2, tri.shape) * tol_m  # pairs stay within tol
    soup = trimesh.Trimesh(tri, np.arange(len(tri)).reshape(-1, 3), process=False)
    path = _one(tmp_path, soup)
    with pytest.warns(AssemblyWarning, match=r"'p': merged \d+ vertices closer than 1e-07 m"):
        p = load_assembly(path).parts[0]
    assert p.is_watertight and len(p.mesh.vertices) == len(src.vertices)
    assert p.mesh.volume == pytest.approx(src.volume, rel=1e-5)
    assert p.intake.merge_tol_m == pytest.approx(tol_m)
    assert p.intake.merged_vertices > 0


def test_vertices_farther_than_tolerance_stay_apart(tmp_path: Path) -> None:
    box = trimesh.creation.box(extents=(0.1, 0.1, 0.1))
    tri = box.triangles.reshape(-1, 3).copy()
    tri[0] += 10 * MERGE_TOL_REL * 0.1  # one corner of one face, 10x the tolerance off
    soup = trimesh.Trimesh(tri, np.arange(len(tri)).reshape(-1, 3), process=False)
    with pytest.warns(AssemblyWarning, match="not watertight"):
        p = load_assembly(_one(tmp_path, soup)).parts[0]
    assert not p.is_watertight


# --------------------------------------------------------------------------- faces


def test_duplicate_faces_dropped(tmp_path: Path) -> None:
    src = _bracket()
    dup = np.vstack([src.faces, src.faces[:5], src.faces[5:8, ::-1]])  # same and reversed
    path = _one(tmp_path, trimesh.Trimesh(src.vertices, dup, process=False))
    with pytest.warns(AssemblyWarning, match=r"'p': dropped 8 duplicate faces") as rec:
        p = load_assembly(path).parts[0]
    assert "winding" not in _messages(rec)
    assert p.n_triangles == len(src.faces) and p.is_watertight
    assert p.mesh.volume == pytest.approx(src.volume, rel=VOL_RTOL)
    assert p.intake.duplicate_faces == 8


def test_degenerate_faces_from_collapsed_vertices_dropped(tmp_path: Path) -> None:
    src = _bracket()
    v = np.vstack([src.vertices, src.vertices[:1] + np.array([3e-8, 0, 0])])  # 30 nm off vertex 0
    f = np.vstack([src.faces, [[0, 1, len(v) - 1]], [[2, 3, 3]]])
    path = _one(tmp_path, trimesh.Trimesh(v, f, process=False))
    with pytest.warns(AssemblyWarning) as rec:
        p = load_assembly(path).parts[0]
    assert "merged 1 vertices" in _messages(rec)
    assert "dropped 2 degenerate faces" in _messages(rec)
    assert p.is_watertight and p.n_triangles == len(src.faces)
    assert p.intake.degenerate_faces == 2


@pytest.mark.parametrize("n_flip", [1, 7])
def test_flipped_faces_fixed(tmp_path: Path, n_flip: int) -> None:
    src = _bracket()
    f = src.faces.copy()
    idx = np.random.default_rng(n_flip).choice(len(f), n_flip, replace=False)
    f[idx] = f[idx, ::-1]
    path = _one(tmp_path, trimesh.Trimesh(src.vertices, f, process=False))
    with pytest.warns(AssemblyWarning, match=rf"flipped {n_flip} of {len(f)} faces") as rec:
        p = load_assembly(path).parts[0]
    assert "inverted" not in _messages(rec)
    assert p.is_watertight and p.mesh.is_winding_consistent
    assert p.mesh.volume == pytest.approx(src.volume, rel=VOL_RTOL)
    np.testing.assert_array_equal(p.mesh.faces, src.faces)
    assert p.intake.flipped_faces == n_flip


def test_mostly_flipped_part_is_fixed_then_inverted(tmp_path: Path) -> None:
    src = _bracket()
    f = src.faces[:, ::-1].copy()
    f[:3] = src.faces[:3]  # three faces right, the rest wound inward
    path = _one(tmp_path, trimesh.Trimesh(src.vertices, f, process=False))
    with pytest.warns(AssemblyWarning) as rec:
        p = load_assembly(path).parts[0]
    msgs = _messages(rec)
    assert "flipped 3 of" in msgs and "inverted" in msgs
    assert p.mesh.volume == pytest.approx(src.volume, rel=VOL_RTOL)
    assert p.intake.inverted


def test_fix_winding_on_open_mesh_and_consistent_input_untouched() -> None:
    box = trimesh.creation.box(extents=(1.0, 1.0, 1.0))
    faces, n = fix_winding(box.faces)
    assert n == 0 and faces is not None
    np.testing.assert_array_equal(faces, box.faces)
    open_faces = box.faces[:-2].copy()
    open_faces[0] = open_faces[0, ::-1]
    fixed, n = fix_winding(open_faces)
    assert n == 1
    assert trimesh.Trimesh(box.vertices, fixed, process=False).is_winding_consistent


# --------------------------------------------------------------------------- open parts


@pytest.mark.parametrize(
    ("drop", "holes", "length_m"),
    [
        ("one_side", 1, 4 * 0.2),  # a square lid off: one loop round the 0.2 m side
        ("two_sides", 2, 8 * 0.2),
        ("one_triangle", 1, 0.2 + 0.2 + 0.2 * math.sqrt(2)),
    ],
)
def test_open_part_reports_holes_and_boundary_length(
    tmp_path: Path, drop: str, holes: int, length_m: float
) -> None:
    box = trimesh.creation.box(extents=(0.2, 0.2, 0.2))
    normals = box.face_normals
    if drop == "one_side":
        keep = normals[:, 2] < 0.5
    elif drop == "two_sides":
        keep = np.abs(normals[:, 2]) < 0.5
    else:
        keep = np.arange(len(box.faces)) != 0
    path = _one(tmp_path, trimesh.Trimesh(box.vertices, box.faces[keep], process=False))
    with pytest.warns(AssemblyWarning) as rec:
        asm = load_assembly(path)
    msg = _messages(rec)
    assert f"'p': mesh is not watertight: {holes} holes (boundary loops)" in msg
    assert f"boundary length {length_m:.4g} m" in msg
    row = part_summary(asm)[0]
    assert row["holes"] == holes and not row["watertight"]
    assert row["boundary_length_m"] == pytest.approx(length_m, rel=LEN_RTOL)
    assert row["volume_m3"] is None


def test_open_edges_counts_non_manifold_edges() -> None:
    a = trimesh.creation.box(extents=(1.0, 1.0, 1.0))
    fin = trimesh.Trimesh(
        np.vstack([a.vertices, [[0.5, 0.5, 2.0]]]),
        np.vstack([a.faces, [[0, 1, 8]]]),
        process=False,
    )
    e = open_edges(fin)
    edge01 = np.linalg.norm(a.vertices[0] - a.vertices[1])
    assert e.non_manifold_edges == 1 and e.holes == 1
    lengths = np.linalg.norm(fin.vertices[[0, 1]] - fin.vertices[8], axis=1).sum()
    assert e.boundary_length_m == pytest.approx(lengths)
    assert edge01 > 0


# --------------------------------------------------------------------------- splitting


def _two_bodies() -> tuple[trimesh.Trimesh, trimesh.Trimesh, trimesh.Trimesh]:
    a = trimesh.creation.box(extents=(0.1, 0.1, 0.1))
    b = trimesh.creation.cylinder(radius=0.02, height=0.3, sections=32)
    b.apply_translation([0.5, 0.0, 0.0])
    return a, b, trimesh.util.concatenate([a, b])


def test_two_bodies_in_one_file_split_on_request(tmp_path: Path) -> None:
    a, b, both = _two_bodies()
    path = _one(tmp_path, both, split=True)
    with pytest.warns(AssemblyWarning, match="split into 2 connected components"):
        asm = load_assembly(path)
    assert asm.names == ("p/0", "p/1")
    for part, want in zip(asm.parts, (a, b), strict=True):
        assert part.is_watertight and part.group == "fixed"
        assert part.mesh.volume == pytest.approx(want.volume, rel=VOL_RTOL)
        np.testing.assert_allclose(part.mesh.bounds, want.bounds, atol=1e-7)
    rows = part_summary(asm)
    assert [r["piece"] for r in rows] == ["component 0 of 2", "component 1 of 2"]
    assert rows[0]["convex"] and rows[1]["convex"]
    with pytest.raises(InputError, match="splits into 2 parts"), pytest.warns(AssemblyWarning):
        load_part(read_manifest(path).parts[0], path)


def test_two_bodies_unsplit_by_default_and_name_clash(tmp_path: Path) -> None:
    _, _, both = _two_bodies()
    p = _load_quiet(_one(tmp_path, both)).parts[0]
    assert p.name == "p" and p.is_watertight and p.intake.piece is None
    both.export(tmp_path / "m.ply")
    path = _manifest(
        tmp_path,
        [
            {"name": "p", "file": "m.ply", "group": "fixed", "split": True},
            {"name": "p/1", "file": "m.ply", "group": "fixed", "split": False},
        ],
    )
    with pytest.raises(InputError, match="'p/1'") as info, warnings.catch_warnings():
        warnings.simplefilter("ignore", AssemblyWarning)
        load_assembly(path)
    assert info.value.field == "part[0].name"


def test_split_components_orders_by_first_face() -> None:
    a, b, _ = _two_bodies()
    both = trimesh.util.concatenate([b, a])
    comps = split_components(both.faces)
    assert [len(c) for c in comps] == [len(b.faces), len(a.faces)]
    assert comps[0][0] == 0


# --------------------------------------------------------------------------- booleans


def test_manifold3d_boolean_with_slivers_is_watertight_after_intake(tmp_path: Path) -> None:
    """Two coplanar-touching booleans leave slivers and T-free duplicates; intake closes it."""
    src = _bracket()
    sliver_v = np.vstack([src.vertices, (src.vertices[0] + src.vertices[1]) / 2])
    k = len(sliver_v) - 1
    f = np.vstack([src.faces, [[0, 1, k]], src.faces[:2]])  # a zero-area sliver, duplicates
    path = _one(tmp_path, trimesh.Trimesh(sliver_v, f, process=False))
    with pytest.warns(AssemblyWarning) as rec:
        p = load_assembly(path).parts[0]
    msgs = _messages(rec)
    assert "degenerate" in msgs and "duplicate" in msgs and "not watertight" not in msgs
    assert p.is_watertight and p.mesh.euler_number == src.euler_number == -2  # genus 2
    assert p.mesh.volume == pytest.approx(src.volume, rel=VOL_RTOL)


# --------------------------------------------------------------------------- summary, simplify


def test_part_summary_records(tmp_path: Path) -> None:
    path = _one(tmp_path, _bracket())
    rows = part_summary(_load_quiet(path))
    (r,) = rows
    assert r["name"] == "p" and r["watertight"] and not r["convex"]
    assert r["n_triangles"] == len(_bracket().faces)
    np.testing.assert_allclose(r["extent_m"], [0.1, 0.06, 0.02], atol=1e-7)
    assert r["holes"] == 0 and r["boundary_length_m"] == 0.0
    assert r["units"] == "m" and r["units_from"] == "default"
    assert r["merge_tol_m"] == pytest.approx(1e-7)
    assert not any(r["repairs"].values())
    assert r["simplified_from"] is None and r["shadow_error"] is None
    builtin = part_summary(load_assembly("builtin:crossed_plates"))
    assert [x["convex"] for x in builtin] == [True, True, True]


def test_simplify_for_preview_measures_shadow_error(tmp_path: Path) -> None:
    sphere = trimesh.creation.icosphere(subdivisions=4, radius=0.1)  # 5120 faces
    path = _one(tmp_path, sphere, simplify=0.1)
    with pytest.warns(AssemblyWarning, match=r"simplified for preview: 5120 -> \d+ triangles"):
        p = load_assembly(path).parts[0]
    assert 400 <= p.n_triangles <= 600
    err = p.intake.shadow_error
    assert p.intake.simplified_from == 5120 and err.n_directions == 6
    # a 512-face sphere deviates from the 5120-face one by under 1 % of its radius,
    # so the lit fractions of cells a few radii wide move by a few 1e-3 at most
    assert 0 < err.max_lit_fraction_diff < 0.03
    with pytest.warns(AssemblyWarning, match="simplified"):
        again = load_assembly(path)
    assert part_summary(again)[0]["shadow_error"]["cell_size_m"] > 0.1


def test_shadow_error_is_zero_for_the_same_mesh_and_grows_with_simplification() -> None:
    sphere = trimesh.creation.icosphere(subdivisions=3, radius=0.1)
    assert shadow_error(sphere, sphere.copy()).max_lit_fraction_diff == 0.0
    coarse = shadow_error(sphere, simplify_mesh(sphere, 0.05)).max_lit_fraction_diff
    fine = shadow_error(sphere, simplify_mesh(sphere, 0.5)).max_lit_fraction_diff
    assert fine < coarse


def test_fix_winding_on_a_large_mesh() -> None:
    """82 k faces: face-pair keys exceed int32 (a regression: scipy returns int32 trees)."""
    s = trimesh.creation.icosphere(subdivisions=6)
    f = s.faces.copy()
    idx = np.random.default_rng(0).choice(len(f), len(f) // 100, replace=False)
    f[idx] = f[idx, ::-1]
    fixed, n = fix_winding(f)
    assert n == len(idx)
    np.testing.assert_array_equal(fixed, s.faces)
