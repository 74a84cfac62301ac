"""STEP through cascadio, on real STEP files written by a CAD kernel (gmsh's OpenCASCADE).

The files are generated in ``tmp_path`` by :func:`write_step`; the kernel's own
volumes (``gmsh.model.occ.getMass``) and sizes are the reference.

Tolerances, from the tessellation: cascadio meshes with a linear deflection of
:data:`~lusee_geom.intake.STEP_LINEAR_DEFLECTION_M` (0.01 mm), so every facet is
within that distance of the true surface. Hence

- extents agree within the deflection (plus float32 round-off of the glTF
  intermediate, ~1e-8 m at these sizes);
- volumes within ``deflection x surface area``;
- lit fractions of a cell of area ``A`` within ``deflection x shadow outline
  length / A`` against an exact polygon shadow of the same shape.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable
from contextlib import contextmanager
from pathlib import Path

import gmsh  # the test extra (CI installs .[dev]): no skip
import numpy as np
import pytest
import shapely
import tomli_w
import trimesh
from shapely.geometry import Point, Polygon, box

from lusee_geom.assembly import AssemblyWarning, load_assembly
from lusee_geom.errors import InputError
from lusee_geom.intake import STEP_LINEAR_DEFLECTION_M, part_summary, step_length_unit
from lusee_geom.layout import Layout
from lusee_geom.shading import ShadowScene, compute_shading

DEFL = STEP_LINEAR_DEFLECTION_M
F32 = 1e-7  # float32 round-off of the glTF intermediate at ~1 m [m]

# the bracket [mm]: plate, two through-holes, four rounded vertical corners
PLATE_MM = (100.0, 60.0, 20.0)
HOLES_MM = ((25.0, 30.0), (75.0, 30.0))
HOLE_R_MM = 8.0
FILLET_MM = 5.0


@contextmanager
def _kernel():
    gmsh.initialize(interruptible=False)
    try:
        gmsh.option.setNumber("General.Terminal", 0)
        gmsh.model.add("part")
        yield gmsh.model.occ
    finally:
        gmsh.finalize()


def write_step(path: Path, build: Callable, unit: str = "MM") -> list[float]:
    """Build solids with ``build(occ)`` and write them to a STEP file.

    ``unit`` is gmsh's ``Geometry.OCCTargetUnit``: the numbers given to the
    kernel are in that unit; the file always declares millimetres.

    Returns the kernel's volume of every solid [unit^3], in tag order.
    """
    with _kernel() as occ:
        build(occ)
        occ.synchronize()
        vols = [occ.getMass(3, tag) for _, tag in gmsh.model.getEntities(3)]
        gmsh.option.setString("Geometry.OCCTargetUnit", unit)  # options outlive finalize()
        gmsh.write(str(path))
    return vols


def _bracket(occ) -> None:
    plate = occ.addBox(0, 0, 0, *PLATE_MM)
    holes = [(3, occ.addCylinder(x, y, -1, 0, 0, PLATE_MM[2] + 2, HOLE_R_MM)) for x, y in HOLES_MM]
    (cut,), _ = occ.cut([(3, plate)], holes)
    occ.synchronize()
    corners = []
    for _, e in gmsh.model.getEntities(1):
        x0, y0, _, x1, y1, _ = occ.getBoundingBox(1, e)
        on_x = min(abs(x0), abs(x0 - PLATE_MM[0])) < 1e-6
        on_y = min(abs(y0), abs(y0 - PLATE_MM[1])) < 1e-6
        if abs(x1 - x0) < 1e-6 and abs(y1 - y0) < 1e-6 and on_x and on_y:
            corners.append(e)
    assert len(corners) == 4
    occ.fillet([cut[1]], corners, [FILLET_MM])


def _bracket_outline_m() -> shapely.Polygon:
    """The bracket seen from above, exact to the polygon resolution [m]."""
    w, d, _ = PLATE_MM
    r = FILLET_MM
    outer = box(r, r, w - r, d - r).buffer(r, quad_segs=256)
    for x, y in HOLES_MM:
        outer = outer.difference(Point(x, y).buffer(HOLE_R_MM, quad_segs=256))
    return shapely.affinity.scale(outer, 1e-3, 1e-3, origin=(0, 0))


def _manifest(tmp: Path, parts: list[dict]) -> Path:
    path = tmp / "assembly.toml"
    path.write_text(tomli_w.dumps({"part": parts}), encoding="utf-8")
    return path


def _cell_layout(lo_xy, hi_xy, z: float) -> Layout:
    (x0, y0), (x1, y1) = lo_xy, hi_xy
    return Layout(
        ["c"],
        ["s"],
        ["probe"],
        [[(x0 + x1) / 2, (y0 + y1) / 2, z]],
        [[1.0, 0.0, 0.0]],
        [[0.0, 1.0, 0.0]],
        [x1 - x0],
        [y1 - y0],
    )


# --------------------------------------------------------------------------- bracket


@pytest.fixture(scope="module")
def bracket_step(tmp_path_factory) -> tuple[Path, float]:
    path = tmp_path_factory.mktemp("step") / "bracket.step"
    (vol_mm3,) = write_step(path, _bracket)
    return path, vol_mm3


def test_bracket_with_holes_and_fillets(tmp_path: Path, bracket_step) -> None:
    step, vol_mm3 = bracket_step
    assert step_length_unit(step) == "mm"
    # the kernel's volume is the analytic one: plate - holes - corner fillet waste
    w, d, h = PLATE_MM
    analytic = (w * d - 2 * math.pi * HOLE_R_MM**2 - 4 * (1 - math.pi / 4) * FILLET_MM**2) * h
    assert vol_mm3 == pytest.approx(analytic, rel=1e-9)

    (tmp_path / "bracket.step").write_bytes(step.read_bytes())
    path = _manifest(
        tmp_path,
        [{"name": "bracket", "file": "bracket.step", "group": "fixed", "units": "mm"}],
    )
    asm = load_assembly(path)  # no warning: watertight once merged
    (p,) = asm.parts
    m = p.mesh
    assert p.is_watertight and m.is_winding_consistent
    assert m.euler_number == -2  # genus 2: the two holes go through
    np.testing.assert_allclose(m.bounds, [[0, 0, 0], np.array(PLATE_MM) * 1e-3], atol=DEFL + F32)
    vol_m3 = vol_mm3 * 1e-9
    assert abs(m.volume - vol_m3) <= DEFL * m.area
    (row,) = part_summary(asm)
    assert row["units"] == "mm" and row["units_from"] == "STEP header"
    assert row["holes"] == 0 and not row["convex"] and row["n_triangles"] == len(m.faces)


@pytest.mark.parametrize("sun", [(0.0, 0.0, 1.0), (0.3, -0.2, 0.9), (-0.6, 0.4, 0.7)])
def test_bracket_shadow_matches_exact_outline(tmp_path: Path, bracket_step, sun) -> None:
    """compute_shading on the STEP mesh against the shapely outline swept by the sun."""
    step, _ = bracket_step
    (tmp_path / "b.step").write_bytes(step.read_bytes())
    asm = load_assembly(_manifest(tmp_path, [{"name": "b", "file": "b.step", "group": "fixed"}]))
    s = np.array(sun) / np.linalg.norm(sun)
    z = -0.01  # receiving plane 10 mm under the bracket
    layout = _cell_layout((-0.1, -0.1), (0.2, 0.16), z)
    lit = compute_shading(ShadowScene.from_assembly(asm, layout), s[None]).lit_fraction[0, 0]

    # the prism's shadow, exactly: a point is shaded when the segment from it
    # toward the sun meets the outline swept from the bottom (z = 0) to the top
    # (z = h) projection, i.e. it is in one of the two projections or in the
    # parallelogram one outline edge sweeps between them
    outline = _bracket_outline_m()
    h = PLATE_MM[2] * 1e-3
    d0, d1 = (-(zz - z) * s[:2] / s[2] for zz in (0.0, h))
    pieces = [shapely.affinity.translate(outline, *d) for d in (d0, d1)]
    for ring in [outline.exterior, *outline.interiors]:
        c = np.asarray(ring.coords)
        for a, b in itertools.pairwise(c):
            quad = Polygon([a + d0, b + d0, b + d1, a + d1])
            if quad.area > 0:
                pieces.append(quad)
    shadow = shapely.union_all(pieces)
    cell = box(-0.1, -0.1, 0.2, 0.16)
    want = 1.0 - shadow.intersection(cell).area / cell.area
    # facets within DEFL of the true surface move the outline by at most DEFL
    tol = DEFL * shadow.length / cell.area
    assert lit == pytest.approx(want, abs=tol)


# --------------------------------------------------------------------------- assemblies


def _three_solids(occ) -> None:
    occ.addBox(-500, -500, -700, 1000, 1000, 700)  # enclosure-like box
    occ.addCylinder(0, 0, 0, 0, 0, 60, 150)  # turntable-like disc
    occ.addSphere(300, 300, 100, 40)


def test_assembly_of_solids_is_split_per_solid(tmp_path: Path) -> None:
    vols = write_step(tmp_path / "asm.step", _three_solids)
    path = _manifest(tmp_path, [{"name": "top", "file": "asm.step", "group": "fixed"}])
    # the kernel's UV sphere has two zero-area triangles at its poles
    with pytest.warns(AssemblyWarning, match=r"'top/2': dropped 2 degenerate faces"):
        asm = load_assembly(path)
    assert asm.names == ("top/0", "top/1", "top/2")
    bounds = [
        [[-0.5, -0.5, -0.7], [0.5, 0.5, 0.0]],
        [[-0.15, -0.15, 0.0], [0.15, 0.15, 0.06]],
        [[0.26, 0.26, 0.06], [0.34, 0.34, 0.14]],
    ]
    for p, v_mm3, b in zip(asm.parts, vols, bounds, strict=True):
        assert p.is_watertight and p.intake.piece.startswith("solid")
        np.testing.assert_allclose(p.mesh.bounds, b, atol=DEFL + F32)
        assert abs(p.mesh.volume - v_mm3 * 1e-9) <= DEFL * p.mesh.area
    rows = part_summary(asm)
    # the box and disc are convex; trimesh's is_convex judges the kernel's
    # float32 UV sphere (slivers at the poles) not convex, so it is not asserted
    assert [r["convex"] for r in rows[:2]] == [True, True]

    # sun overhead on a cell on the box top: the disc's and sphere's shadows are
    # their outlines (circles, inscribed polygons within the deflection)
    layout = _cell_layout((-0.45, -0.45), (0.45, 0.45), 1e-5)
    s = np.array([[0.0, 0.0, 1.0]])
    lit = compute_shading(ShadowScene.from_assembly(asm, layout), s).lit_fraction[0, 0]
    shadow = math.pi * 0.15**2 + math.pi * 0.04**2
    want = 1 - shadow / 0.9**2
    tol = DEFL * 2 * math.pi * (0.15 + 0.04) / 0.9**2
    assert lit == pytest.approx(want, abs=tol)
    # an equivalent model of trimesh primitives gives the same
    prim = [
        trimesh.creation.box(bounds=bounds[0]),
        trimesh.creation.cylinder(radius=0.15, segment=[[0, 0, 0], [0, 0, 0.06]], sections=512),
        trimesh.creation.icosphere(subdivisions=6, radius=0.04).apply_translation([0.3, 0.3, 0.1]),
    ]
    lit_prim = compute_shading(ShadowScene(prim, layout), s).lit_fraction[0, 0]
    assert lit == pytest.approx(lit_prim, abs=2 * tol)


def test_assembly_kept_whole(tmp_path: Path) -> None:
    vols = write_step(tmp_path / "asm.step", _three_solids)
    path = _manifest(
        tmp_path, [{"name": "top", "file": "asm.step", "group": "fixed", "split": False}]
    )
    with pytest.warns(AssemblyWarning, match=r"'top': dropped 2 degenerate faces"):
        (whole,) = load_assembly(path).parts
    assert whole.name == "top" and whole.is_watertight
    assert abs(whole.mesh.volume - sum(vols) * 1e-9) <= DEFL * whole.mesh.area


# --------------------------------------------------------------------------- units


def test_step_file_in_mm_and_units_checks(tmp_path: Path) -> None:
    write_step(tmp_path / "b.step", lambda occ: occ.addBox(0, 0, 0, 300, 200, 100))
    entry = {"name": "box", "file": "b.step", "group": "turntable"}
    # units may be omitted (the header's mm is used) or agree with it
    for extra in ({}, {"units": "mm"}):
        (p,) = load_assembly(_manifest(tmp_path, [{**entry, **extra}])).parts
        np.testing.assert_allclose(p.mesh.extents, [0.3, 0.2, 0.1], atol=DEFL + F32)
        assert p.intake.units == "mm" and p.intake.units_from == "STEP header"
    # a disagreeing unit names the field and the header's unit
    path = _manifest(tmp_path, [{**entry, "units": "m"}])
    with pytest.raises(InputError, match="declares its length unit as 'mm'") as info:
        load_assembly(path)
    assert info.value.field == "part[0].units" and info.value.source == str(path)


def test_step_drawn_in_metres_but_declared_mm_is_implausible(tmp_path: Path) -> None:
    """A 300 mm box whose numbers were scaled 1000x by a wrong export unit: 300 m."""
    write_step(tmp_path / "b.step", lambda occ: occ.addBox(0, 0, 0, 300, 200, 100), unit="M")
    path = _manifest(tmp_path, [{"name": "box", "file": "b.step", "group": "fixed"}])
    with pytest.raises(InputError, match=r"measures 300 m.*re-export") as info:
        load_assembly(path)
    assert info.value.field == "part[0].units" and "'box'" in str(info.value)


def test_open_step_surface_reports_holes(tmp_path: Path) -> None:
    """A shell that is not a solid (one face of a box removed) loads with its hole."""

    def build(occ) -> None:
        b = occ.addBox(0, 0, 0, 100, 100, 100)
        occ.synchronize()
        faces = gmsh.model.getBoundary([(3, b)], oriented=False)
        occ.remove([(3, b)])
        occ.remove(faces[:1])  # drop one face; five remain as a surface

    write_step(tmp_path / "open.step", build)
    # cascadio gives each free face as its own body: keep them as one part
    entry = {"name": "shell", "file": "open.step", "group": "fixed"}
    path = _manifest(tmp_path, [{**entry, "split": False}])
    with pytest.warns(AssemblyWarning, match=r"'shell.*1 holes.*boundary length 0.4 m"):
        asm = load_assembly(path)
    (row,) = part_summary(asm)
    assert row["holes"] == 1 and row["boundary_length_m"] == pytest.approx(0.4, abs=4 * DEFL)
    with pytest.warns(AssemblyWarning, match="not watertight"):
        assert load_assembly(_manifest(tmp_path, [entry])).names == tuple(
            f"shell/{i}" for i in range(5)
        )
