"""Every output of a small ``lusee run`` (and of ``shadows``, ``lut`` and the exports)
read by pandas, polars, DuckDB and xarray with their default settings (issue 15)."""

from __future__ import annotations

import contextlib
import io
import json
import math
import shutil
from pathlib import Path

import duckdb
import numpy as np
import pandas as pd
import polars as pl
import pytest
import xarray as xr

from lusee.cli import main

#: Files whose layout is another tool's (PVsyst's ``;`` table under ``#`` comments,
#: SAM's header-less azimuth-by-altitude matrix): read with that layout below.
TOOL_LAYOUT = ("pvsyst_", "sam_azal_")


def _cli(*argv: str) -> str:
    """Run ``lusee ARGV`` in-process; its stderr (log lines) as text."""
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        rc = main(list(argv))
    assert rc == 0, err.getvalue()
    return err.getvalue()


@pytest.fixture(scope="module")
def outputs(tiny_study, tmp_path_factory) -> dict[str, object]:
    """conftest's one ``lusee run`` (piped), then shadows, lut and the exports beside it."""
    d = tmp_path_factory.mktemp("interop")
    sc = tiny_study["scenario"]
    shutil.copytree(tiny_study["run"], d / "run", ignore=shutil.ignore_patterns(".*"))
    for ext in ("csv", "nc", "parquet"):
        _cli("shadows", "-s", str(sc), "-o", str(d / "shadows" / f"shading.{ext}"), "-q")
    lut = d / "lut.nc"
    _cli("lut", "-s", str(sc), "--az-step-deg", "30", "--error-samples", "0", "-o", str(lut))
    table = str(d / "shadows" / "shading.nc")
    _cli("export", "pvsyst", "-s", str(sc), "--lut", str(lut), "-o", str(d / "pvsyst"))
    _cli("export", "sam", "-s", str(sc), "--lut", str(lut), "--shading", table,
         "-o", str(d / "sam"))  # fmt: skip
    _cli("export", "pvlib", "-s", str(sc), "--shading", table, "-o", str(d / "pvlib.csv"))
    files = sorted(
        p for p in d.rglob("*") if p.is_file() and not {".stages", ".staging"} & set(p.parts)
    )
    return {"dir": d, "files": files, "run_log": tiny_study["stderr"]}


def _of(outputs, *suffixes: str) -> list[Path]:
    return [p for p in outputs["files"] if p.suffix in suffixes]


def test_the_outputs_cover_every_format(outputs) -> None:
    kinds = {p.suffix for p in outputs["files"]}
    assert {".csv", ".parquet", ".nc", ".json"} <= kinds
    names = {p.name for p in outputs["files"]}
    assert {"shading.parquet", "power.parquet", "conops.parquet", "sun.csv", "lut.nc",
            "pvlib.csv", "cells.csv", "geometry.json"} <= names  # fmt: skip


def _tool_layout(path: Path) -> bool:
    return path.name.startswith(TOOL_LAYOUT)


def test_csv_read_by_pandas_polars_duckdb_with_defaults(outputs) -> None:
    checked = 0
    for path in _of(outputs, ".csv"):
        if _tool_layout(path):
            continue
        pdf = pd.read_csv(path)
        plf = pl.read_csv(path)  # polars infers from the first 100 rows: 0.0 must look float
        ddf = duckdb.sql(f"SELECT * FROM read_csv('{path}')").df()
        assert pdf.shape == plf.shape == ddf.shape, path.name
        assert list(pdf.columns) == plf.columns == list(ddf.columns), path.name
        for col in pdf.columns:
            # a float column (an all-empty one has no type in a CSV: any reader's guess)
            if pd.api.types.is_float_dtype(pdf[col]) and pdf[col].notna().any():
                assert plf[col].dtype.is_float(), f"{path.name}:{col} read as {plf[col].dtype}"
                assert pd.api.types.is_float_dtype(ddf[col]), f"{path.name}:{col} in DuckDB"
                np.testing.assert_array_equal(plf[col].to_numpy(), pdf[col].to_numpy())
            if col.endswith("_utc") or col == "time_utc":  # one timestamp format: ISO 8601 Z
                text = pd.read_csv(path, dtype=str)[col].dropna()
                assert text.str.fullmatch(r"\d{4}-\d\d-\d\dT\d\d:\d\d:\d\d(\.\d+)?Z").all()
        checked += 1
    assert checked >= 10


def test_tool_layout_files_read_with_the_tools_layout(outputs) -> None:
    for path in _of(outputs, ".csv"):
        if path.name.startswith("pvsyst_"):
            frame = pd.read_csv(path, sep=";", comment="#")
            assert frame.columns[0] == "Height"
            assert [int(c) for c in frame.columns[1:]] == list(range(-180, 181, 20))
            plf = pl.read_csv(path, separator=";", comment_prefix="#")
            assert plf.shape == frame.shape
        elif path.name.startswith("sam_azal_"):
            m = pl.read_csv(path, has_header=False)
            assert all(dt.is_float() for dt in m.dtypes), path.name
            assert m.shape == pd.read_csv(path, header=None).shape


def test_parquet_read_by_pandas_polars_duckdb(outputs) -> None:
    paths = _of(outputs, ".parquet")
    assert len(paths) >= 8
    for path in paths:
        pdf = pd.read_parquet(path)
        plf = pl.read_parquet(path)
        n = duckdb.sql(f"SELECT count(*) FROM read_parquet('{path}')").fetchall()[0][0]
        assert pdf.shape == plf.shape and n == len(pdf), path.name


def test_netcdf_read_by_xarray_cf(outputs) -> None:
    paths = _of(outputs, ".nc")
    assert {p.name for p in paths} >= {"lut.nc", "shading.nc"}
    for path in paths:
        with xr.open_dataset(path) as ds:  # default engine and CF decoding
            assert ds.attrs["Conventions"] == "CF-1.10" and ds.attrs["title"]
            for name, var in ds.data_vars.items():
                assert "units" in var.attrs and "long_name" in var.attrs, (path.name, name)
                if var.dtype.kind == "f" and var.ndim >= 1:
                    enc = var.encoding
                    assert enc.get("zlib") or enc.get("compression"), (path.name, name)
            for dim in ds.dims:  # every dimension with values has a coordinate variable
                if dim not in ("cell",):
                    assert dim in ds.coords, (path.name, dim)
            typed = [v for v in ds.attrs.values() if not isinstance(v, str)]
            assert typed, f"{path.name}: no numeric attribute"
    with xr.open_dataset(outputs["dir"] / "shadows" / "shading.nc") as ds:
        t = ds["time_utc"]
        assert t.dtype.kind == "M" and t.encoding["calendar"] == "standard"
        assert t.encoding["units"].startswith("seconds since 1970-01-01T00:00:00")
        parquet = pd.read_parquet(outputs["dir"] / "shadows" / "shading.parquet")
        lit = ds["lit_fraction"].values.reshape(-1)
        np.testing.assert_array_equal(lit, parquet["lit_fraction"].to_numpy())
    with xr.open_dataset(outputs["dir"] / "lut.nc") as ds:
        assert ds["az"].attrs["units"] == "degree" and ds["el"].attrs["units"] == "degree"
        assert float(ds["lit_fraction"].sel(az=0.0, el=90.0).min()) >= 0.0


def test_json_outputs_are_standard_json(outputs) -> None:
    for path in _of(outputs, ".json"):
        text = path.read_text()
        for bad in ("NaN", "Infinity"):  # not JSON: DuckDB, jq and browsers refuse them
            assert bad not in text.replace('"NaN"', ""), path.name
        json.loads(text)
        duckdb.sql(f"SELECT * FROM read_json('{path}')").fetchall()


def test_geometry_json_has_cell_areas_and_normals(outputs) -> None:
    g = json.loads((outputs["dir"] / "run" / "geometry.json").read_text())
    cells = g["layout"]["cells"]
    assert len(cells) == g["layout"]["n_cells"]
    total = sum(c["area_m2"] for c in cells)
    assert total == pytest.approx(g["layout"]["total_area_m2"], rel=1e-12)
    for c in cells:
        assert math.isclose(math.hypot(*c["normal"]), 1.0, rel_tol=1e-9)
        assert len(c["center_m"]) == 3
    top = [c for c in cells if c["panel"] == "top"]
    assert top and all(c["normal"][2] == pytest.approx(1.0) for c in top)


def test_shading_tables_carry_cell_areas_and_normals(outputs) -> None:
    g = json.loads((outputs["dir"] / "run" / "geometry.json").read_text())
    want = {c["cell_id"]: (c["area_m2"], *c["normal"]) for c in g["layout"]["cells"]}
    d = outputs["dir"]
    frames = {
        "run parquet": pd.read_parquet(d / "run" / "shading.parquet"),
        "csv": pd.read_csv(d / "shadows" / "shading.csv"),
        "parquet": pd.read_parquet(d / "shadows" / "shading.parquet"),
    }
    with xr.open_dataset(d / "shadows" / "shading.nc") as ds:
        assert ds["area_m2"].dims == ("cell",) and ds["area_m2"].attrs["units"] == "m2"
        frames["nc"] = ds[["area_m2", "normal_x", "normal_y", "normal_z"]].to_dataframe()
        frames["nc"]["cell_id"] = ds["cell_id"].values
    for name, f in frames.items():
        cols = ["area_m2", "normal_x", "normal_y", "normal_z"]
        got = f.drop_duplicates("cell_id").set_index("cell_id")[cols]
        assert len(got) == len(want), name
        for cid, row in got.iterrows():
            assert tuple(row) == pytest.approx(want[cid], abs=1e-15), (name, cid)
    # area weighting outside the API: the shaded area at one step
    f = frames["parquet"]
    step = f[f["time_utc"] == f["time_utc"].iloc[len(f) // 2]]
    shaded = float(((1.0 - step["lit_fraction"]) * step["area_m2"]).sum())
    assert 0.0 <= shaded <= g["layout"]["total_area_m2"]


def test_piped_run_logs_every_stage_once(outputs) -> None:
    lines = [ln for ln in outputs["run_log"].splitlines() if " stage " in ln]
    assert lines, outputs["run_log"]
    counts = [ln.split(" stage ", 1)[1].split()[0] for ln in lines]
    total = int(counts[-1].split("/")[1])
    assert counts == [f"{i}/{total}" for i in range(1, total + 1)]
    from lusee.study import STAGES

    assert total == len(STAGES)
