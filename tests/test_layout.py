"""PV layouts: generators, CSV round trip, validation errors, rigid-motion property."""

from __future__ import annotations

import math

import numpy as np
import pytest
import shapely
from hypothesis import given, settings
from hypothesis import strategies as st

from lusee_geom.dimensions import DIMENSIONS
from lusee_geom.errors import InputError
from lusee_geom.frames import az_el_from_vector
from lusee_geom.layout import COLUMNS, Layout, read_layout, validate_layout
from lusee_geom.layout_generators import (
    GENERATORS,
    TOP_PATTERNS,
    border_top_layout,
    default_layout,
    layout_from_generator,
    max_top_area_m2,
    register_top_pattern,
    side_panels_layout,
    stripes_top_layout,
)

D = DIMENSIONS
HALF_X = 0.5 * D.enclosure_x_m
HALF_Y = 0.5 * D.enclosure_y_m


def _xy_polygons(layout: Layout):
    return shapely.polygons(layout.corners_m[:, :, :2])


def _assert_on_top_face(layout: Layout) -> None:
    assert np.all(layout.center_m[:, 2] == 0.0)
    assert np.all(layout.u == [1.0, 0.0, 0.0])
    assert np.all(layout.v == [0.0, 1.0, 0.0])
    assert np.all(layout.normal == [0.0, 0.0, 1.0])
    xy = layout.corners_m[:, :, :2]
    assert np.all(np.abs(xy[..., 0]) <= HALF_X - D.pv_margin_m + 1e-12)
    assert np.all(np.abs(xy[..., 1]) <= HALF_Y - D.pv_margin_m + 1e-12)
    dist = shapely.distance(shapely.Point(0.0, 0.0), _xy_polygons(layout))
    assert dist.min() >= D.turntable_keepout_m - 1e-12


# ---------------------------------------------------------------- top layouts
def test_border_layout_counts_area_and_placement():
    lay = border_top_layout()
    assert lay.n_cells == 52
    assert list(lay.strings) == ["top-N", "top-E", "top-S", "top-W"]
    for name, ix in lay.strings.items():
        assert len(ix) == 13
        assert [lay.cell_id[i] for i in ix] == [f"{name}-{k:02d}" for k in range(1, 14)]
    assert lay.panels == ("top",)
    assert lay.area_by_panel()["top"] == pytest.approx(0.313, rel=5e-3)
    _assert_on_top_face(lay)
    validate_layout(lay)
    # the rows touch end to end and never overlap: union area == sum of areas
    union = shapely.union_all(_xy_polygons(lay))
    assert union.area == pytest.approx(lay.area_m2.sum(), abs=1e-12)


@pytest.mark.parametrize("offset", [D.pv_pattern_offset_m, (0.0, 0.0), (0.031, -0.017)])
def test_border_pattern_centroid_is_the_offset(offset):
    lay = border_top_layout(offset_m=offset)
    centroid = (lay.center_m * lay.area_m2[:, None]).sum(axis=0) / lay.area_m2.sum()
    # turntable axis at the origin of the body frame
    assert centroid[0] == pytest.approx(offset[0], abs=1e-9)
    assert centroid[1] == pytest.approx(offset[1], abs=1e-9)
    assert centroid[2] == 0.0


def test_border_geometry_numbers():
    lay = border_top_layout()
    w, h = D.top_cell_width_m, D.top_cell_height_m
    north = lay.select(string="top-N")
    assert np.allclose(north.width_m, w) and np.allclose(north.height_m, h)
    east = lay.select(string="top-E")
    assert np.allclose(east.width_m, h) and np.allclose(east.height_m, w)
    # inner hole half-side (13 w - h) / 2, seen from the axis through the offset
    inner = (13 * w - h) / 2
    dist = shapely.distance(shapely.Point(0.0, 0.0), _xy_polygons(lay)).min()
    assert dist == pytest.approx(inner - max(map(abs, D.pv_pattern_offset_m)), abs=1e-12)


def test_stripes_layout_bands_and_area():
    lay = stripes_top_layout()
    border = border_top_layout()
    assert lay.n_cells == 52
    assert list(lay.strings) == ["top-N1", "top-N2", "top-S1", "top-S2"]
    assert all(len(ix) == 13 for ix in lay.strings.values())
    assert lay.area_m2.sum() == pytest.approx(border.area_m2.sum(), abs=1e-12)
    _assert_on_top_face(lay)
    band = HALF_Y - D.pv_margin_m - 2 * D.top_cell_height_m
    y = lay.corners_m[:, :, 1]
    in_north = np.all(y >= band - 1e-12, axis=1)
    in_south = np.all(y <= -band + 1e-12, axis=1)
    assert np.all(in_north | in_south)
    assert in_north.sum() == 26 and in_south.sum() == 26


# ---------------------------------------------------------------- side panels
@pytest.mark.parametrize("tilt", [0.0, 10.0, 37.5, 45.0, 60.0, 89.0, 90.0])
@pytest.mark.parametrize(("east", "west"), [(0.1565, 0.1565), (0.05, 0.3), (0.2, 0.0)])
def test_side_panels_area_normals_and_outside(tilt, east, west):
    lay = side_panels_layout(area_m2_east=east, area_m2_west=west, tilt_deg=tilt)
    validate_layout(lay)
    areas = lay.area_by_panel()
    assert abs(areas["east"] - east) <= 1e-12
    if west == 0.0:
        assert "west" not in areas
        assert not any(s.startswith("west") for s in lay.strings)
    else:
        assert abs(areas["west"] - west) <= 1e-12
    for panel, sign in (("east", 1.0), ("west", -1.0)):
        if panel not in areas:
            continue
        sub = lay.select(panel=panel)
        assert sub.n_cells == D.side_cell_rows * 13
        assert list(sub.strings) == [f"{panel}-{r}" for r in range(1, D.side_cell_rows + 1)]
        assert all(len(ix) == 13 for ix in sub.strings.values())
        n = sub.normal
        assert np.allclose(n, np.cross(sub.u, sub.v))
        _, el = az_el_from_vector(n)
        assert np.all(np.abs(el - tilt) <= 1e-12)
        if tilt < 90.0:
            assert np.all(sign * n[:, 0] > 0)  # outward
        # every corner is on the outer side of the face plane: outside the box
        assert np.all(sign * sub.corners_m[..., 0] >= HALF_X - 1e-12)
        assert np.all(sub.corners_m[..., 2] <= 1e-12)


def test_side_panels_tilt_extremes():
    flat = side_panels_layout(tilt_deg=0.0)
    east = flat.select(panel="east")
    assert np.all(east.normal == [1.0, 0.0, 0.0])
    assert np.all(flat.select(panel="west").normal == [-1.0, 0.0, 0.0])
    assert np.all(flat.normal[:, 2] == 0.0)
    assert np.all(east.u == [0.0, 1.0, 0.0]) and np.all(east.v == [0.0, 0.0, 1.0])
    # high on the face: top edge one margin below the top face, centred in y
    assert east.corners_m[..., 2].max() == pytest.approx(-D.pv_margin_m, abs=1e-12)
    assert east.corners_m[..., 1].mean() == pytest.approx(0.0, abs=1e-12)
    assert east.corners_m[..., 2].min() > -D.enclosure_z_m
    up = side_panels_layout(tilt_deg=90.0)
    assert np.allclose(up.normal, [0.0, 0.0, 1.0], atol=0, rtol=0)
    # standing out from the top edge, level with the top face
    assert np.all(up.corners_m[..., 2] == 0.0)
    assert np.abs(up.corners_m[..., 0]).min() == pytest.approx(HALF_X + D.pv_margin_m)


def test_side_panels_reject_bad_tilt_and_too_large_area():
    with pytest.raises(InputError, match="tilt_deg"):
        side_panels_layout(tilt_deg=91.0)
    with pytest.raises(InputError, match="largest east panel area that fits"):
        side_panels_layout(area_m2_east=2.0)


# ---------------------------------------------------------------- default layout
def test_default_layout_is_the_team_configuration():
    lay = default_layout()
    areas = lay.area_by_panel()
    assert list(areas) == ["top", "east", "west"]
    assert areas["top"] == pytest.approx(0.313, abs=1e-12)
    assert areas["east"] == pytest.approx(0.1565, abs=1e-12)
    assert areas["west"] == pytest.approx(0.1565, abs=1e-12)
    assert lay.n_cells == 104
    assert len(lay.strings) == 8


@pytest.mark.parametrize("top", ["border", "stripes"])
def test_default_layout_side_fraction_sweep_keeps_total(top):
    total = 0.626
    f_min = 1.0 - max_top_area_m2(top) / total
    for f in np.linspace(max(f_min, 0.0) + 1e-9, 1.0, 9):
        lay = default_layout(top=top, side_fraction=float(f))
        areas = lay.area_by_panel()
        assert sum(areas.values()) == pytest.approx(total, abs=1e-12)
        assert areas.get("east", 0.0) == pytest.approx(0.5 * f * total, abs=1e-12)
        assert areas.get("west", 0.0) == pytest.approx(0.5 * f * total, abs=1e-12)
        if f < 1.0:
            assert lay.select(panel="top").n_cells == 52
            _assert_on_top_face(lay.select(panel="top"))
    assert "top" not in default_layout(top=top, side_fraction=1.0).panels


def test_default_layout_top_too_large_names_largest_area():
    a_max = max_top_area_m2("border")
    assert a_max == pytest.approx(52 * D.top_cell_width_m * 0.188, rel=1e-12)
    with pytest.raises(InputError) as info:
        default_layout(side_fraction=0.0)
    msg = str(info.value)
    assert "side_fraction" in msg and "largest top area that fits" in msg
    assert f"{a_max:.6g}" in msg
    # just inside the limit works, and the cells touch the keep-out circle
    lay = default_layout(side_fraction=1.0 - a_max / 0.626 * (1 - 1e-9))
    dist = shapely.distance(shapely.Point(0, 0), _xy_polygons(lay.select(panel="top")))
    assert dist.min() == pytest.approx(D.turntable_keepout_m, abs=1e-6)


def test_default_layout_top_none_and_scaled_total():
    lay = default_layout(top="none")
    assert lay.panels == ("east", "west")
    lay = default_layout(total_area_m2=1.0)
    assert sum(lay.area_by_panel().values()) == pytest.approx(1.0, abs=1e-12)


# ---------------------------------------------------------------- generators registry
def test_generator_registry_and_parameter_checks():
    assert set(GENERATORS) == {"border", "stripes", "sides", "default"}
    lay = layout_from_generator("default", {"side_fraction": 0.5, "side_tilt_deg": 20})
    assert lay.n_cells == 104
    lay = layout_from_generator("border", {"offset_m": [0, 0.01]})
    assert lay.n_cells == 52
    cases = [
        ("spiral", {}, "layout.generator"),
        ("default", {"side_fractoin": 0.5}, "layout.side_fractoin"),
        ("default", {"side_fraction": "half"}, "layout.side_fraction"),
        ("default", {"top": "ring"}, "layout.top"),
        ("border", {"offset_m": [0.0]}, "layout.offset_m"),
        ("sides", {"tilt_deg": True}, "layout.tilt_deg"),
        ("sides", {"tilt_deg": 120}, "layout.tilt_deg"),
        ("default", {"side_fraction": 0.0}, "layout.side_fraction"),
    ]
    for name, params, field in cases:
        with pytest.raises(InputError) as info:
            layout_from_generator(name, params, source="scen.toml", field_prefix="layout")
        assert "scen.toml" in str(info.value) and field in str(info.value), str(info.value)


# ---------------------------------------------------------------- CSV
def test_csv_round_trip_is_exact(tmp_path):
    lay = default_layout(side_tilt_deg=33.3)
    path = lay.to_csv(tmp_path / "cells.csv")
    assert not list(tmp_path.glob(".*part*"))
    back = read_layout(path)
    assert back.content_hash() == lay.content_hash()
    assert path.read_text() == lay.csv_text()
    for name in ("center_m", "u", "v", "width_m", "height_m"):
        assert np.array_equal(getattr(back, name), getattr(lay, name))
    assert list(back.strings) == list(lay.strings)
    assert list(lay.to_frame().columns) == list(COLUMNS)
    assert back.source == str(path)


HAND_CSV = """\
cell_id, string_id, panel, cx_m, cy_m, cz_m, ux, uy, uz, vx, vy, vz, width_m, height_m
a1, s1, mast, 2.0, -1.0, 0.5, 0.6, 0.8, 0.0, 0.0, 0.0, 1.0, 0.1, 0.05
a2, s1, mast, 2.06, -0.92, 0.5, 0.6, 0.8, 0.0, 0.0, 0.0, 1.0, 0.1, 0.05

b1, s2, tilted, -3, 4, 1, 0.36, 0.48, -0.8, 0.8, -0.6, 0, 0.2, 0.1
c1, s2, below, 0, 0, -2, 1, 0, 0, 0, -1, 0, 0.04, 0.08
"""


def test_hand_written_csv_loads(tmp_path):
    path = tmp_path / "hand.csv"
    path.write_text(HAND_CSV)
    lay = read_layout(path)
    assert lay.n_cells == 4
    assert lay.panels == ("mast", "tilted", "below")
    assert list(lay.strings) == ["s1", "s2"]
    assert list(lay.strings["s2"]) == [2, 3]
    assert np.allclose(lay.normal[3], [0, 0, -1])  # facing down is fine
    assert np.allclose(np.linalg.norm(lay.normal, axis=1), 1.0)
    assert lay.area_m2 == pytest.approx([0.005, 0.005, 0.02, 0.0032])
    # a1 and a2 touch edge to edge on one vertical plane: allowed
    validate_layout(lay)
    corners = lay.corners_m[2]
    normal = lay.normal[2]
    edges = np.roll(corners, -1, axis=0) - corners
    # counter-clockwise seen from the normal side
    assert np.all(np.cross(edges, np.roll(edges, -1, axis=0)) @ normal > 0)


HEADER = ",".join(COLUMNS)
GOOD = "c1,s1,top,0,0,0,1,0,0,0,1,0,0.1,0.1"
GOOD2 = "c2,s1,top,0.1,0,0,1,0,0,0,1,0,0.1,0.1"  # touches c1


@pytest.mark.parametrize(
    ("text", "expect"),
    [
        (HEADER.replace(",height_m", "") + "\n" + GOOD[: GOOD.rindex(",")] + "\n", ["height_m"]),
        (HEADER + ",colour\n" + GOOD + ",red\n", ["colour", "unknown column"]),
        (HEADER + "\n" + GOOD + "\n" + GOOD2.replace(",0.1,0,0,", ",abc,0,0,") + "\n",
         ["cx_m", "row 2", "c2", "not a number"]),
        (HEADER + "\n" + GOOD.replace(",0,0,0,1,0,0,", ",0,0,0,nan,0,0,") + "\n",
         ["ux", "row 1", "not finite"]),
        (HEADER + "\n" + GOOD + "\n" + GOOD2.replace(",1,0,0,0,1,0,", ",1.1,0,0,0,1,0,") + "\n",
         ["ux", "row 2", "c2", "unit vector"]),
        (HEADER + "\n" + GOOD2.replace(",1,0,0,0,1,0,", ",1,0,0,0.6,0.8,0,") + "\n",
         ["vx", "row 1", "orthogonal"]),
        (HEADER + "\n" + GOOD + "\n" + GOOD2.replace(",0.1,0.1", ",0,0.1") + "\n",
         ["width_m", "row 2", "c2", "positive"]),
        (HEADER + "\n" + GOOD + "\n" + GOOD.replace(",0,0,0,", ",5,0,0,") + "\n",
         ["cell_id", "rows 1 and 2", "c1", "duplicate"]),
        (HEADER + "\n" + GOOD + "\n" + GOOD2.replace(",0.1,0,0,", ",0.05,0.02,0,") + "\n",
         ["overlap", "rows 1 and 2", "c1", "c2"]),
        (HEADER + "\n" + GOOD.replace("c1,", ",") + "\n", ["cell_id", "row 1", "empty"]),
        (HEADER + "\n" + GOOD.replace(",s1,", ",,") + "\n", ["string_id", "row 1", "empty"]),
        (HEADER + "\n" + GOOD + ",9\n", ["row 1", "fields"]),
        ("", ["empty file"]),
    ],
)  # fmt: skip
def test_validation_errors_name_file_field_and_row(tmp_path, text, expect):
    path = tmp_path / "bad_cells.csv"
    path.write_text(text)
    with pytest.raises(InputError) as info:
        read_layout(path)
    msg = str(info.value)
    assert str(path) in msg
    for piece in expect:
        assert piece in msg, msg


def test_missing_file_is_an_input_error(tmp_path):
    with pytest.raises(InputError, match="not found"):
        read_layout(tmp_path / "nope.csv")


def test_same_position_on_parallel_planes_and_antiparallel_overlap(tmp_path):
    lifted = GOOD2.replace("c2,s1,top,0.1,0,0,", "c2,s1,top,0,0,0.001,")
    path = tmp_path / "stack.csv"
    path.write_text(HEADER + "\n" + GOOD + "\n" + lifted + "\n")
    assert read_layout(path).n_cells == 2  # parallel planes 1 mm apart: allowed
    # the same place, facing the other way, is the same plane: an overlap
    flipped = GOOD2.replace("c2,s1,top,0.1,0,0,1,0,0,", "c2,s1,top,0,0,0,-1,0,0,")
    path.write_text(HEADER + "\n" + GOOD + "\n" + flipped + "\n")
    with pytest.raises(InputError, match="overlap"):
        read_layout(path)


def test_empty_string_via_string_order():
    base = border_top_layout()
    lay = Layout(
        base.cell_id,
        base.string_id,
        base.panel,
        base.center_m,
        base.u,
        base.v,
        base.width_m,
        base.height_m,
        string_order=["top-W", "top-N", "top-spare", "top-E", "top-S"],
        source="my_layout.csv",
    )
    assert list(lay.strings)[:3] == ["top-W", "top-N", "top-spare"]
    assert len(lay.strings["top-spare"]) == 0
    with pytest.raises(InputError) as info:
        validate_layout(lay)
    msg = str(info.value)
    assert "my_layout.csv" in msg and "string_order" in msg and "top-spare" in msg
    ok = Layout(
        base.cell_id, base.string_id, base.panel, base.center_m, base.u, base.v,
        base.width_m, base.height_m, string_order=["top-W", "top-N", "top-E", "top-S"],
    )  # fmt: skip
    validate_layout(ok)
    assert list(ok.strings) == ["top-W", "top-N", "top-E", "top-S"]


def test_layout_is_immutable_and_select():
    lay = default_layout()
    with pytest.raises(AttributeError):
        lay.width_m = lay.width_m * 2
    with pytest.raises(ValueError):
        lay.center_m[0, 0] = 1.0
    top = lay.select(panel="top")
    assert top.n_cells == 52 and top.panels == ("top",)
    assert lay.select(panel=["east", "west"]).n_cells == 52
    with pytest.raises(InputError, match="panel"):
        lay.select(panel="north")


def test_many_cells_validate_quickly():
    # 40 x 40 touching cells on a tilted plane, plus one overlap detected
    n = 40
    i, j = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
    u = np.array([1.0, 0.0, 1.0]) / math.sqrt(2)
    v = np.array([0.0, 1.0, 0.0])
    c = (i.ravel()[:, None] * 0.1) * u + (j.ravel()[:, None] * 0.05) * v
    k = n * n
    ids = [f"c{x}" for x in range(k)]
    lay = Layout(ids, ["s"] * k, ["p"] * k, c, [u] * k, [v] * k, [0.1] * k, [0.05] * k)
    validate_layout(lay)
    c2 = c.copy()
    c2[-1] -= 0.01 * u  # into its neighbour at i = n - 2
    bad = Layout(ids, ["s"] * k, ["p"] * k, c2, [u] * k, [v] * k, [0.1] * k, [0.05] * k)
    with pytest.raises(InputError, match="overlap"):
        validate_layout(bad, source="grid")


def test_concat_rejects_duplicates():
    top = border_top_layout()
    with pytest.raises(InputError, match="duplicate"):
        Layout.concat(top, top.transformed(np.eye(3), (0, 0, 1)))


# ---------------------------------------------------------------- property
def _rotation(q):
    w, x, y, z = np.asarray(q) / np.linalg.norm(q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


_BASE = default_layout(side_tilt_deg=30.0)
_unit = st.floats(-1.0, 1.0, allow_nan=False)


@settings(max_examples=40, deadline=None)
@given(
    q=st.tuples(_unit, _unit, _unit, _unit).filter(lambda q: np.linalg.norm(q) > 0.1),
    t=st.tuples(*[st.floats(-10.0, 10.0, allow_nan=False)] * 3),
)
def test_rigid_motion_keeps_layout_valid_and_areas(q, t):
    r = _rotation(q)
    moved = _BASE.transformed(r, t)
    validate_layout(moved)
    assert np.array_equal(moved.area_m2, _BASE.area_m2)
    assert np.allclose(moved.normal, _BASE.normal @ r.T, atol=1e-12)
    assert np.allclose(moved.corners_m, _BASE.corners_m @ r.T + np.asarray(t), atol=1e-12)
    assert moved.area_by_panel() == _BASE.area_by_panel()


def test_layout_pickles_round_trip() -> None:
    import pickle

    from lusee_geom.layout_generators import default_layout

    a = default_layout(top="stripes")
    b = pickle.loads(pickle.dumps(a))
    assert b.content_hash() == a.content_hash()
    assert list(b.strings) == list(a.strings)
    np.testing.assert_array_equal(b.normal, a.normal)


def test_a_registered_top_pattern_is_known_everywhere():
    # one function and one registration: default_layout, the generator table, the
    # scenario's layout.params.top and report.layout_tops all take it
    from lusee.scenario import load_scenario

    def wide_border(area_m2=None, **kw):
        return border_top_layout(area_m2=area_m2, **kw)

    limits = TOP_PATTERNS["border"].depth_limits
    register_top_pattern("wide", wide_border, limits)
    try:
        with pytest.raises(InputError, match="exists already"):
            register_top_pattern("wide", wide_border, limits)
        a = default_layout(top="wide")
        b = default_layout(top="border")
        np.testing.assert_array_equal(a.center_m, b.center_m)
        assert max_top_area_m2("wide") == max_top_area_m2("border")
        assert GENERATORS["wide"] is wide_border
        sc = load_scenario(None).with_overrides(
            {"layout.params": {"top": "wide"}, "report.layout_tops": ["wide", "border"]}
        )
        assert sc.layout().n_cells == b.n_cells
        with pytest.raises(InputError, match="top patterns"):
            load_scenario(None).with_overrides({"report.layout_tops": ["ring"]})
    finally:
        TOP_PATTERNS.pop("wide", None)
        GENERATORS.pop("wide", None)
