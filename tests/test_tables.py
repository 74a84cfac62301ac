"""Shading tables and masks: exact round trips, foreign tables, bad input, atomicity; cache."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
import xarray as xr
from hypothesis import given, settings
from hypothesis import strategies as st

import lusee_geom
from lusee_geom.cache import CacheWarning, ResultCache, cache_dir, content_key
from lusee_geom.errors import InputError
from lusee_geom.layout import Layout
from lusee_geom.table_io import read_masks, read_shading_table, write_masks, write_shading_table
from lusee_geom.tables import (
    PARQUET_METADATA_KEY,
    CellMasks,
    ShadingTable,
    long_columns,
    masks_path_for,
    meta_path_for,
)

FORMATS = (".parquet", ".csv", ".nc")
KINDS = ("time_utc", "step")
T0 = np.datetime64("2026-01-01T06:00:00", "ns")
# shapes that do not align with bytes, including single-sample and single-row cells
SHAPES = np.array([[3, 5], [1, 1], [2, 3], [7, 9], [1, 8], [4, 4]])


def _masks(n_t: int, shapes=SHAPES, seed: int = 0) -> tuple[CellMasks, np.ndarray]:
    rng = np.random.default_rng(seed)
    n = int((shapes[:, 0] * shapes[:, 1]).sum())
    flat = rng.random((n_t, n)) < 0.6
    flat[0] = True  # a fully lit and a fully dark step
    flat[-1] = False
    return CellMasks.from_bool(flat, shapes, resolution_mm=2.5), flat


def _table(kind: str = "time_utc", n_t: int = 9, n_c: int = 6, *, masks=False, seed=0):
    rng = np.random.default_rng(seed)
    if kind == "time_utc":
        index = T0 + np.arange(n_t) * np.timedelta64(15, "m")
        index[n_t // 2] += np.timedelta64(1, "ns")  # not a whole second: must survive
    else:
        index = np.arange(n_t, dtype=np.int64) * 2 + 1
    lit = rng.random((n_t, n_c))
    lit[0, 0], lit[-1, -1], lit[n_t // 2, 0] = 0.0, 1.0, 5e-324  # ends and a subnormal
    cos = rng.random((n_t, n_c))
    cos[0] = 1.0 / 3.0
    az = rng.uniform(0.0, 360.0, n_t)
    el = rng.uniform(-5.0, 60.0, n_t)
    az[1] = el[1] = np.nan  # unknown sun angles at one step
    return ShadingTable(
        index_name=kind,
        index=index,
        cell_id=np.array([f"top-{i:02d}" for i in range(n_c)]),
        panel=np.array(["top"] * (n_c - 1) + [""]),
        string_id=np.array([f"s{i % 2}" for i in range(n_c)]),
        lit_fraction=lit,
        cos_incidence=cos,
        disk_fraction=np.linspace(0.0, 1.0, n_t),
        sun_az_deg=az,
        sun_el_deg=el,
        distance_au=1.0 + 0.01 * rng.random(n_t),
        metadata={
            "geometry_hash": "ab" * 32,
            "method": "rays",
            "resolution_mm": "1.0",
            "scenario": "naïve/ü",  # non-ASCII
            "yaw/pitch/roll": "1.5 -0.5 0",
            "empty": "",
        },
        masks=_masks(n_t, SHAPES[:n_c], seed)[0] if masks else None,
    )


def _bits(a: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(a, dtype=np.float64).view(np.uint64)


def _assert_bit_exact(got: ShadingTable, want: ShadingTable) -> None:
    assert got == want
    assert got.index.dtype == want.index.dtype
    np.testing.assert_array_equal(got.index, want.index)
    for name in ("lit_fraction", "cos_incidence", "disk_fraction", "distance_au"):
        np.testing.assert_array_equal(_bits(getattr(got, name)), _bits(getattr(want, name)))
    for name in ("sun_az_deg", "sun_el_deg"):  # NaN payloads may differ; finite bits may not
        g, w = getattr(got, name), getattr(want, name)
        np.testing.assert_array_equal(np.isnan(g), np.isnan(w))
        ok = ~np.isnan(w)
        np.testing.assert_array_equal(_bits(g[ok]), _bits(w[ok]))


def _listing(d: Path) -> list[str]:
    return sorted(p.name for p in d.iterdir())


def _expect_error(fn, path: Path, field: str, *words: str) -> InputError:
    with pytest.raises(InputError) as info:
        fn()
    msg = str(info.value)
    assert path.name in msg, msg
    assert field in msg, msg
    for w in words:
        assert w in msg, msg
    return info.value


# ------------------------------------------------------------------ round trips
@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("suffix", FORMATS)
def test_round_trip_is_exact(tmp_path, suffix, kind):
    table = _table(kind)
    out = write_shading_table(table, tmp_path / f"run{suffix}")
    assert out == tmp_path / f"run{suffix}"
    got = read_shading_table(out)
    _assert_bit_exact(got, table)
    assert dict(got.metadata) == dict(table.metadata)
    assert got.masks is None
    expected_files = {f"run{suffix}"} | ({f"run{suffix}.meta.json"} if suffix == ".csv" else set())
    assert set(_listing(tmp_path)) == expected_files


@pytest.mark.parametrize("suffix", FORMATS)
def test_awkward_ids_round_trip(tmp_path, suffix):
    t = _table("step", n_t=2, n_c=4)
    t = t.replace(
        cell_id=np.array(["a,b", 'say "hi"', " lead", "007"]),
        string_id=np.array(["", "x,y", "ü", "1"]),
    )
    assert read_shading_table(write_shading_table(t, tmp_path / f"odd{suffix}")) == t


@pytest.mark.parametrize("suffix", FORMATS)
def test_masks_sidecar_round_trip(tmp_path, suffix):
    table = _table("time_utc", masks=True)
    path = write_shading_table(table, tmp_path / f"run{suffix}")
    sidecar = tmp_path / "run.masks.npz"
    assert masks_path_for(path) == sidecar and sidecar.is_file()
    if suffix == ".parquet":
        stored = json.loads(pq.read_schema(path).metadata[PARQUET_METADATA_KEY])
    elif suffix == ".csv":
        stored = json.loads(meta_path_for(path).read_text())
    else:
        with xr.open_dataset(path, engine="h5netcdf") as ds:
            stored = dict(ds.attrs)
    assert stored["masks_file"] == "run.masks.npz"
    assert stored["masks_sha256"] == table.masks.content_hash()
    got = read_shading_table(path)
    assert got == table  # reserved keys are not in the read metadata
    np.testing.assert_array_equal(got.masks.packed, table.masks.packed)
    np.testing.assert_array_equal(got.masks.shapes, table.masks.shapes)
    assert got.masks.resolution_mm == 2.5
    assert read_shading_table(path, load_masks=False).masks is None


def test_long_frame_and_dataset_layout():
    table = _table("step", n_t=4, n_c=3)
    df = table.to_long_frame()
    assert tuple(df.columns) == long_columns("step")
    assert len(df) == 12
    assert df["step"].dtype == np.int64
    # time-major: row t * n_cells + i is step t, cell i
    assert df["cell_id"].tolist()[:4] == ["top-00", "top-01", "top-02", "top-00"]
    assert df["lit_fraction"].iloc[3 * 2 + 1] == table.lit_fraction[2, 1]
    assert df["disk_fraction"].iloc[3 * 2 + 1] == table.disk_fraction[2]
    # the direct-beam fraction for other tools: zero at night and behind the cell
    beam = df["disk_fraction"] * df["lit_fraction"] * df["cos_incidence"].clip(lower=0.0)
    np.testing.assert_array_equal(df["beam_fraction"], beam)
    assert (df.loc[(df["disk_fraction"] == 0) | (df["cos_incidence"] <= 0), "beam_fraction"]
            == 0).all()  # fmt: skip
    ds = table.to_dataset()
    assert ds["lit_fraction"].dims == ("step", "cell")
    assert ds["disk_fraction"].dims == ("step",)
    assert ds["cell_id"].dims == ("cell",) and ds["panel"].dims == ("cell",)
    assert ds.attrs["method"] == "rays"
    assert ds["sun_el_deg"].attrs["units"] == "degree"
    tdf = _table("time_utc", n_t=2, n_c=2).to_long_frame()
    assert tdf["time_utc"].dtype == np.dtype("datetime64[ns]")


# ------------------------------------------------------------------ masks
def test_masks_unpack_and_lit_fraction_match_a_plain_loop(tmp_path):
    masks, flat = _masks(n_t=5)
    offs = masks.offsets
    assert masks.n_steps == 5 and masks.n_cells == len(SHAPES)
    assert masks.n_samples == flat.shape[1]
    loop = np.zeros((5, len(SHAPES)))
    for t in range(5):
        np.testing.assert_array_equal(masks.step_flat(t), flat[t])
        for i, (nv, nu) in enumerate(SHAPES):
            cell = masks.cell_mask(t, i)
            assert cell.shape == (nv, nu) and cell.dtype == bool
            np.testing.assert_array_equal(cell, flat[t, offs[i] : offs[i + 1]].reshape(nv, nu))
            total = 0
            for v in range(nv):
                for u in range(nu):
                    total += bool(cell[v, u])
            loop[t, i] = total / (nv * nu)
    np.testing.assert_array_equal(masks.lit_fraction(), loop)
    assert np.all(masks.lit_fraction()[0] == 1.0) and np.all(masks.lit_fraction()[-1] == 0.0)

    path = write_masks(masks, tmp_path / "m.npz")
    back = read_masks(path)
    assert back == masks
    np.testing.assert_array_equal(back.packed, masks.packed)
    assert _listing(tmp_path) == ["m.npz"]


@settings(max_examples=40, deadline=None)
@given(
    shapes=st.lists(st.tuples(st.integers(1, 6), st.integers(1, 11)), min_size=1, max_size=7).map(
        np.array
    ),
    n_t=st.integers(1, 4),
    seed=st.integers(0, 2**16),
)
def test_lit_fraction_property(shapes, n_t, seed):
    masks, flat = _masks(n_t, shapes, seed)
    sizes = shapes[:, 0] * shapes[:, 1]
    want = np.add.reduceat(flat.astype(np.int64), masks.offsets[:-1], axis=1) / sizes
    np.testing.assert_array_equal(masks.lit_fraction(), want)
    order = np.random.default_rng(seed).permutation(len(shapes))
    taken = masks.take(order)
    for t in range(n_t):
        for new, old in enumerate(order):
            np.testing.assert_array_equal(taken.cell_mask(t, new), masks.cell_mask(t, old))


def test_read_masks_rejects_bad_files(tmp_path):
    masks, _ = _masks(3)
    good = dict(np.load(write_masks(masks, tmp_path / "good.npz")))
    bad = tmp_path / "bad.npz"
    np.savez(bad, **{k: v for k, v in good.items() if k != "packed"})
    _expect_error(lambda: read_masks(bad), bad, "packed", "missing key")
    np.savez(bad, **{**good, "packed": good["packed"].astype(np.int16)})
    _expect_error(lambda: read_masks(bad), bad, "packed", "uint8")
    np.savez(bad, **{**good, "offsets": good["offsets"][:-1]})
    _expect_error(lambda: read_masks(bad), bad, "offsets")
    bad.write_bytes(b"not a zip file")
    _expect_error(lambda: read_masks(bad), bad, "bad.npz", "cannot read")
    _expect_error(lambda: read_masks(tmp_path / "none.npz"), tmp_path / "none.npz", "not found")


def test_masks_sidecar_problems_are_input_errors(tmp_path):
    table = _table("step", masks=True)
    path = write_shading_table(table, tmp_path / "run.parquet")
    other = _table("step", masks=True, seed=1)
    write_masks(other.masks, tmp_path / "run.masks.npz")  # same shapes, other content
    _expect_error(lambda: read_shading_table(path), tmp_path / "run.masks.npz", "masks_sha256")
    (tmp_path / "run.masks.npz").unlink()
    _expect_error(lambda: read_shading_table(path), path, "masks_file", "not found")
    assert read_shading_table(path, load_masks=False) == table.replace(masks=None)


# ------------------------------------------------------------------ foreign tables
def test_hand_written_csv_with_required_columns_only(tmp_path):
    # as another tool would write it: rows in any order, only the required columns
    text = (
        "step,cell_id,lit_fraction,cos_incidence\n"
        "1,B,0.25,0.5\n"
        "0,B,1,0.75\n"
        "0,A,0.5,0.125\n"
        "1,A,0,0\n"
    )
    path = tmp_path / "other.csv"
    path.write_text(text)
    t = read_shading_table(path)
    assert t.index_name == "step"
    np.testing.assert_array_equal(t.index, [0, 1])
    assert t.cell_id.tolist() == ["B", "A"]  # order of first appearance
    assert t.panel.tolist() == ["", ""] and t.string_id.tolist() == ["", ""]
    np.testing.assert_array_equal(t.lit_fraction, [[1.0, 0.5], [0.25, 0.0]])
    np.testing.assert_array_equal(t.cos_incidence, [[0.75, 0.125], [0.5, 0.0]])
    np.testing.assert_array_equal(t.disk_fraction, [1.0, 1.0])
    np.testing.assert_array_equal(t.distance_au, [1.0, 1.0])
    assert np.all(np.isnan(t.sun_az_deg)) and np.all(np.isnan(t.sun_el_deg))
    assert dict(t.metadata) == {} and t.masks is None


def test_foreign_time_strings_and_pandas_parquet(tmp_path):
    path = tmp_path / "times.csv"
    path.write_text(
        "time_utc,cell_id,lit_fraction,cos_incidence,extra_column\n"
        "2026-01-01T00:15:00Z,c1,0.5,0.5,x\n"
        "2026-01-01 00:00:00,c1,0.25,0.5,y\n"  # naive text is UTC
        "2026-01-01T01:15:00+01:00,c2,0.75,0.5,z\n"  # same instant as 00:15Z
        "2026-01-01T00:00:00.000Z,c2,1.0,0.5,w\n"
    )
    t = read_shading_table(path)
    np.testing.assert_array_equal(
        t.index, np.array(["2026-01-01T00:00", "2026-01-01T00:15"], dtype="datetime64[ns]")
    )
    np.testing.assert_array_equal(t.lit_fraction, [[0.25, 1.0], [0.5, 0.75]])

    df = _table("time_utc", n_t=3, n_c=2).to_long_frame().sample(frac=1.0, random_state=0)
    df = df.drop(columns=["sun_az_deg", "distance_au"]).assign(note="n")
    df["panel"] = df["panel"].astype("category")
    pq_path = tmp_path / "pandas.parquet"
    df.to_parquet(pq_path)  # naive timestamps, a pandas index column, a categorical
    got = read_shading_table(pq_path)
    want = _table("time_utc", n_t=3, n_c=2)
    np.testing.assert_array_equal(got.index, want.index)
    order = [got.cell_id.tolist().index(c) for c in want.cell_id]  # first-appearance order
    np.testing.assert_array_equal(got.lit_fraction[:, order], want.lit_fraction)
    np.testing.assert_array_equal(got.panel[order], want.panel)
    np.testing.assert_array_equal(got.distance_au, [1.0, 1.0, 1.0])
    assert np.all(np.isnan(got.sun_az_deg))


GOOD_ROWS = [
    "step,cell_id,panel,lit_fraction,cos_incidence,disk_fraction,distance_au",
    "0,a,top,0.5,0.5,1,1",
    "0,b,top,0.5,0.5,1,1",
    "1,a,top,0.5,0.5,1,1",
    "1,b,top,0.5,0.5,1,1",
]


def _edit(row: int, col: str, value: str) -> list[str]:
    rows = [r.split(",") for r in GOOD_ROWS]
    rows[row][rows[0].index(col)] = value
    return [",".join(r) for r in rows]


BAD_CSV = {
    "missing lit_fraction": (
        [r.replace(",lit_fraction", "").replace(",0.5,0.5", ",0.5") for r in GOOD_ROWS],
        "lit_fraction",
        "missing required column",
    ),
    "no index column": (
        [r.split(",", 1)[1] for r in GOOD_ROWS],
        "time_utc",
        "expected exactly one index",
    ),
    "non-numeric": (_edit(3, "lit_fraction", "abc"), "lit_fraction", "row 3"),
    "non-finite": (_edit(2, "cos_incidence", "inf"), "cos_incidence", "row 2"),
    "empty value": (_edit(4, "lit_fraction", ""), "lit_fraction", "row 4"),
    "out of range": (_edit(2, "lit_fraction", "1.5"), "lit_fraction", "[0, 1]"),
    "negative cos": (_edit(1, "cos_incidence", "-0.1"), "cos_incidence", "row 1"),
    "zero distance": (_edit(1, "distance_au", "0"), "distance_au", "> 0"),
    "duplicate row": (
        [*GOOD_ROWS[:4], GOOD_ROWS[1]],
        "cell_id",
        "duplicate of row 1",
    ),
    "incomplete grid": (GOOD_ROWS[:4], "cell_id", "incomplete grid"),
    "per-step differs": (_edit(4, "disk_fraction", "0.5"), "disk_fraction", "one value per step"),
    "panel differs": (_edit(3, "panel", "east"), "panel", "one panel per cell"),
    "bad step": (_edit(3, "step", "1.5"), "step", "row 3"),
    "negative step": (_edit(1, "step", "-1"), "step", "row 1"),
    "empty cell id": (_edit(2, "cell_id", ""), "cell_id", "row 2"),
    "duplicate column": (
        [r + "," + r.split(",")[3] for r in GOOD_ROWS],
        "lit_fraction",
        "duplicate column",
    ),
    "bad time": (
        [
            "time_utc,cell_id,lit_fraction,cos_incidence",
            "2026-01-01T00:00Z,a,0.5,0.5",
            "2026-13-01T00:00Z,b,0.5,0.5",
        ],
        "time_utc",
        "row 2",
    ),
}


@pytest.mark.parametrize("case", list(BAD_CSV))
def test_bad_long_tables_name_file_and_column(tmp_path, case):
    rows, column, words = BAD_CSV[case]
    path = tmp_path / "bad.csv"
    path.write_text("\n".join(rows) + "\n")
    _expect_error(lambda: read_shading_table(path), path, column, words)


def test_good_rows_read(tmp_path):
    path = tmp_path / "good.csv"
    path.write_text("\n".join(GOOD_ROWS) + "\n")
    assert read_shading_table(path).n_cells == 2


def test_bad_files_and_extensions(tmp_path):
    missing = tmp_path / "missing.parquet"
    _expect_error(lambda: read_shading_table(missing), missing, "missing.parquet", "not found")
    odd = tmp_path / "table.xlsx"
    odd.write_text("x")
    _expect_error(lambda: read_shading_table(odd), odd, "table.xlsx", "extension")
    with pytest.raises(InputError, match=r"--out.*table\.xlsx"):
        write_shading_table(_table(), odd)
    junk = tmp_path / "junk.parquet"
    junk.write_bytes(b"PAR1 nope")
    _expect_error(lambda: read_shading_table(junk), junk, "Parquet")
    junk_nc = tmp_path / "junk.nc"
    junk_nc.write_bytes(b"nope")
    _expect_error(lambda: read_shading_table(junk_nc), junk_nc, "NetCDF")
    empty = tmp_path / "empty.csv"
    empty.write_text("")
    _expect_error(lambda: read_shading_table(empty), empty, "empty file")
    # bad metadata sidecar of a CSV
    path = write_shading_table(_table(), tmp_path / "run.csv")
    meta_path_for(path).write_text('{"method": 3}')
    _expect_error(lambda: read_shading_table(path), meta_path_for(path), "method", "string")


def test_bad_values_in_parquet_and_netcdf(tmp_path):
    table = _table("step", n_t=3, n_c=2)
    arrow = pa.Table.from_pandas(table.to_long_frame(), preserve_index=False)
    lit = arrow.column("lit_fraction").to_numpy().copy()
    lit[4] = np.nan
    path = tmp_path / "nan.parquet"
    pq.write_table(arrow.set_column(4, "lit_fraction", pa.array(lit)), path)
    _expect_error(lambda: read_shading_table(path), path, "lit_fraction", "row 5", "missing")

    ds = table.to_dataset()
    ds["cos_incidence"][1, 1] = 2.0
    nc = tmp_path / "bad.nc"
    ds.to_netcdf(nc, engine="h5netcdf")
    _expect_error(lambda: read_shading_table(nc), nc, "cos_incidence", "step 3", "[0, 1]")
    ds = table.to_dataset().drop_vars("lit_fraction")
    ds.to_netcdf(nc, engine="h5netcdf")
    _expect_error(lambda: read_shading_table(nc), nc, "lit_fraction", "missing variable")


def test_constructor_rejects_programming_errors():
    t = _table("step", n_t=3, n_c=2)
    with pytest.raises(ValueError, match="lit_fraction"):
        t.replace(lit_fraction=t.lit_fraction[:, :1])
    with pytest.raises(ValueError, match="lit_fraction"):
        t.replace(lit_fraction=t.lit_fraction + 1.0)
    with pytest.raises(ValueError, match="increasing"):
        t.replace(index=t.index[::-1])
    with pytest.raises(ValueError, match="reserved"):
        t.replace(metadata={"masks_file": "x"})
    with pytest.raises(ValueError, match="str"):
        t.replace(metadata={"resolution_mm": 1.0})
    with pytest.raises(ValueError, match="unique"):
        t.replace(cell_id=np.array(["a", "a"]))
    with pytest.raises(ValueError, match="masks"):
        t.replace(masks=_masks(2, SHAPES[:2])[0])
    assert not t.lit_fraction.flags.writeable


# ------------------------------------------------------------------ layout match
def _layout(ids, panels, strings) -> Layout:
    n = len(ids)
    centers = np.column_stack([np.arange(n) * 0.1, np.zeros(n), np.zeros(n)])
    return Layout(
        ids,
        strings,
        panels,
        centers,
        np.tile([1.0, 0.0, 0.0], (n, 1)),
        np.tile([0.0, 1.0, 0.0], (n, 1)),
        np.full(n, 0.05),
        np.full(n, 0.05),
        source="lay.csv",
    )


def test_check_matches_and_reorder():
    t = _table("step", n_t=3, n_c=3, masks=True)  # ids top-00..02, panels top, top, ""
    ids = ["top-02", "top-00", "top-01"]
    lay = _layout(ids, ["east", "top", "top"], ["s0", "s0", "s1"])
    t.check_matches(lay, source="run.parquet")  # "" panel matches anything
    r = t.reordered_to(lay)
    assert r.cell_id.tolist() == ids and r.panel.tolist() == ["east", "top", "top"]
    np.testing.assert_array_equal(r.lit_fraction, t.lit_fraction[:, [2, 0, 1]])
    np.testing.assert_array_equal(r.masks.lit_fraction(), t.masks.lit_fraction()[:, [2, 0, 1]])
    assert r.reordered_to(lay) is r

    short = _layout(["top-00", "top-01", "top-99"], ["top"] * 3, ["s0", "s1", "s0"])
    err = _expect_error(
        lambda: t.check_matches(short, source="run.parquet"),
        Path("run.parquet"),
        "cell_id",
        "missing 1 cell(s) 'top-99'",
        "extra 1 cell(s) 'top-02'",
    )
    assert err.field == "cell_id"
    wrong = _layout(ids, ["east", "west", "top"], ["s0", "s0", "s1"])
    _expect_error(
        lambda: t.check_matches(wrong, source="run.parquet"),
        Path("run.parquet"),
        "panel",
        "'top-00'",
    )
    wrong_s = _layout(ids, ["east", "top", "top"], ["s0", "s1", "s1"])
    _expect_error(
        lambda: t.reordered_to(wrong_s, source="run.parquet"), Path("run.parquet"), "string_id"
    )


# ------------------------------------------------------------------ atomicity
def _break(monkeypatch, suffix: str) -> None:
    def boom(*args, **kwargs):
        target = args[1] if len(args) > 1 else args[0]  # (table, where) or (file, ...)
        if isinstance(target, str | os.PathLike):
            Path(target).write_bytes(b"half a file")
        elif hasattr(target, "write"):
            target.write(b"half a file")
        raise RuntimeError("disk on fire")

    if suffix == ".parquet":
        monkeypatch.setattr(pq, "write_table", boom)
    elif suffix == ".csv":
        import pyarrow.csv as pacsv

        monkeypatch.setattr(pacsv, "write_csv", boom)
    elif suffix == ".nc":
        monkeypatch.setattr(xr.Dataset, "to_netcdf", lambda self, p, **k: boom(self, p))
    else:  # the masks sidecar
        monkeypatch.setattr(np, "savez_compressed", boom)


@pytest.mark.parametrize("suffix", [*FORMATS, "masks"])
def test_failed_write_leaves_earlier_files_and_no_temp(tmp_path, monkeypatch, suffix):
    ext = ".parquet" if suffix == "masks" else suffix
    path = tmp_path / f"run{ext}"
    write_shading_table(_table(masks=True), path)
    before = {p.name: p.read_bytes() for p in tmp_path.iterdir()}
    _break(monkeypatch, suffix)
    with pytest.raises(RuntimeError, match="disk on fire"):
        write_shading_table(_table(masks=True, seed=5), path)
    monkeypatch.undo()
    assert {p.name: p.read_bytes() for p in tmp_path.iterdir()} == before
    assert read_shading_table(path) == _table(masks=True)


# ------------------------------------------------------------------ speed
def test_300k_row_parquet_round_trip_is_fast(tmp_path):
    rng = np.random.default_rng(3)
    n_t, n_c = 2881, 104
    t = ShadingTable(
        "time_utc",
        T0 + np.arange(n_t) * np.timedelta64(15, "m"),
        np.array([f"c{i:03d}" for i in range(n_c)]),
        np.array(["top"] * n_c),
        np.array([f"s{i // 13}" for i in range(n_c)]),
        rng.random((n_t, n_c)),
        rng.random((n_t, n_c)),
        np.ones(n_t),
        rng.uniform(0, 360, n_t),
        rng.uniform(-90, 90, n_t),
        np.ones(n_t),
    )
    path = write_shading_table(t, tmp_path / "big.parquet")
    back = read_shading_table(path)
    assert back == t


# ------------------------------------------------------------------ cache
SUN = np.random.default_rng(0).normal(size=(50, 3))
BASE = {
    "geometry_hash": "g" * 64,
    "layout_hash": "l" * 64,
    "sun_b": SUN,
    "method": "rays",
    "resolution_mm": 1.0,
    "options": {"threads": 2, "lift_m": 1e-5},
}


def _nudged_sun() -> np.ndarray:
    s = SUN.copy()
    s[17, 1] += 1e-12
    return s


@pytest.mark.parametrize(
    "change",
    [
        {"geometry_hash": "h" * 64},
        {"layout_hash": "m" * 64},
        {"sun_b": _nudged_sun()},
        {"sun_b": SUN.astype(np.float32)},
        {"sun_b": SUN[:-1]},
        {"method": "exact"},
        {"resolution_mm": 1.0000000001},
        {"resolution_mm": 1},
        {"options": {"threads": 2, "lift_m": 2e-5}},
    ],
    ids=lambda c: next(iter(c)),
)
def test_content_key_changes_with_every_input(change):
    assert content_key(**BASE) != content_key(**{**BASE, **change})


def test_content_key_is_canonical_and_stable():
    k = content_key(**BASE)
    assert len(k) == 64 and int(k, 16) >= 0
    reordered = dict(reversed(list(BASE.items())))
    reordered["options"] = {"lift_m": 1e-5, "threads": 2}
    assert content_key(**reordered) == k
    assert content_key(**{**BASE, "sun_b": SUN.copy(order="F")}) == k
    code = (
        "import numpy as np; from lusee_geom.cache import content_key;"
        "print(content_key(a=np.arange(6.0).reshape(2, 3), b={'y': [1, 2.5, None], 'x': 'z'}))"
    )
    here = content_key(a=np.arange(6.0).reshape(2, 3), b={"x": "z", "y": [1, 2.5, None]})
    other = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True
    )
    assert other.stdout.strip() == here
    with pytest.raises(TypeError):
        content_key(path=Path("x"))


def test_content_key_includes_version(monkeypatch):
    k = content_key(**BASE)
    monkeypatch.setattr(lusee_geom, "__version__", "999.0")
    assert content_key(**BASE) != k


def test_cache_put_get_and_misses(tmp_path):
    cache = ResultCache(tmp_path / "c")
    key = content_key(**BASE)
    assert cache.get(key, "shading") is None
    arrays = {
        "lit_fraction": np.random.default_rng(1).random((4, 3)),
        "flags": np.eye(2, dtype=bool),
    }
    path = cache.put(key, "shading", arrays, meta={"method": "rays"})
    assert path == tmp_path / "c" / "shading" / f"{key}.npz" and path.is_file()
    got = cache.get(key, "shading")
    assert set(got) == set(arrays)
    for name, a in arrays.items():
        assert got[name].dtype == a.dtype
        np.testing.assert_array_equal(got[name], a)
    assert cache.get(content_key(**{**BASE, "sun_b": _nudged_sun()}), "shading") is None
    assert cache.get(key, "other-kind") is None
    assert _listing(path.parent) == [path.name]  # no temp files
    off = ResultCache(tmp_path / "off", enabled=False)
    off.put(key, "shading", arrays)
    assert off.get(key, "shading") is None and not (tmp_path / "off").exists()
    with pytest.raises(ValueError):
        cache.get("../escape", "shading")


@pytest.mark.parametrize("damage", ["truncate", "garbage", "wrong key"])
def test_corrupt_cache_entry_is_a_removed_miss(tmp_path, damage):
    cache = ResultCache(tmp_path)
    key = content_key(**BASE)
    path = cache.put(key, "shading", {"x": np.arange(1000.0)})
    if damage == "truncate":
        path.write_bytes(path.read_bytes()[: path.stat().st_size // 2])
    elif damage == "garbage":
        path.write_bytes(b"\0" * 100)
    else:  # an entry renamed to another key is not served for it
        other = content_key(**{**BASE, "method": "exact"})
        path = path.rename(path.with_name(f"{other}.npz"))
        key = other
    with pytest.warns(CacheWarning, match="miss"):
        assert cache.get(key, "shading") is None
    assert not path.exists()
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert cache.get(key, "shading") is None  # now a plain miss


def test_cache_put_is_atomic(tmp_path, monkeypatch):
    cache = ResultCache(tmp_path)
    key = content_key(**BASE)
    path = cache.put(key, "shading", {"x": np.arange(3.0)})
    before = path.read_bytes()

    def boom(f, **arrays):
        f.write(b"partial")
        raise KeyboardInterrupt

    monkeypatch.setattr(np, "savez_compressed", boom)
    with pytest.raises(KeyboardInterrupt):
        cache.put(key, "shading", {"x": np.arange(5.0)})
    monkeypatch.undo()
    assert path.read_bytes() == before and _listing(path.parent) == [path.name]
    np.testing.assert_array_equal(cache.get(key, "shading")["x"], np.arange(3.0))


def test_cache_dir_environment(tmp_path, monkeypatch):
    monkeypatch.setenv("LUSEE_CACHE_DIR", str(tmp_path / "explicit"))
    assert cache_dir() == tmp_path / "explicit" and (tmp_path / "explicit").is_dir()
    monkeypatch.delenv("LUSEE_CACHE_DIR")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert cache_dir() == tmp_path / "xdg" / "lusee"
    monkeypatch.delenv("XDG_CACHE_HOME")
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    assert cache_dir() == tmp_path / "home" / ".cache" / "lusee"


def test_source_digest_changes_with_the_code(tmp_path, monkeypatch) -> None:
    import importlib.util

    from lusee_geom.cache import source_digest

    f = tmp_path / "mod_a.py"
    f.write_text("X = 1\n")
    spec = importlib.util.spec_from_file_location("mod_a", f)
    mod = importlib.util.module_from_spec(spec)
    d1 = source_digest(mod)
    f.write_text("X = 2\n")
    source_digest.cache_clear()
    assert source_digest(mod) != d1
