"""The ``lusee`` command line end to end: outputs, tables and bad input."""

from __future__ import annotations

import importlib.metadata
import json
import subprocess
import sys

import numpy as np
import pandas as pd
import pytest

from lusee.cli import main
from lusee_geom import __version__

SUN_COLUMNS = [
    "time_utc",
    "sun_alt_deg",
    "sun_az_deg",
    "sun_e",
    "sun_n",
    "sun_u",
    "distance_au",
    "disk_fraction",
]


def run_cli(capsys, *argv):
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def test_version_and_console_script(capsys):
    with pytest.raises(SystemExit) as info:
        main(["--version"])
    assert info.value.code == 0
    assert __version__ in capsys.readouterr().out
    scripts = {e.name: e.value for e in importlib.metadata.entry_points(group="console_scripts")}
    assert scripts.get("lusee") == "lusee.cli:main"


def test_python_m_lusee_geom_reports_backends_and_kernel_span():
    out = subprocess.run(
        [sys.executable, "-m", "lusee_geom"], capture_output=True, text=True, check=True
    ).stdout
    assert "embreex" in out and "available" in out
    assert "coverage (UTC): 1899-12-31" in out and "2050-12-31" in out


@pytest.mark.parametrize("suffix", [".csv", ".parquet"])
def test_sun_track_file(capsys, tmp_path, suffix):
    path = tmp_path / f"sun{suffix}"
    code, _, _ = run_cli(
        capsys, "sun", "--start", "2026-01-01T00:00", "--stop", "2026-01-02T00:00",
        "--step", "1h", "--out", str(path),
    )  # fmt: skip
    assert code == 0
    frame = pd.read_csv(path) if suffix == ".csv" else pd.read_parquet(path)
    assert list(frame.columns) == SUN_COLUMNS
    assert len(frame) == 25
    assert ((frame.disk_fraction >= 0) & (frame.disk_fraction <= 1)).all()


def test_sun_events_printed_for_early_2026(capsys):
    code, out, _ = run_cli(
        capsys, "sun", "--events", "--start", "2026-01-01T00:00", "--stop", "2026-03-01T00:00"
    )
    assert code == 0
    for event in ("sunrise", "sunset", "first_light", "last_light", "noon"):
        assert event in out
    # two lunar days start in Jan-Feb 2026: two sunrises
    assert out.count("sunrise") >= 2


def test_geometry_summary(capsys, tmp_path):
    js = tmp_path / "geom.json"
    code, out, _ = run_cli(capsys, "geometry", "--json", str(js))
    assert code == 0
    assert "enclosure" in out and "validation: layout valid" in out
    summary = json.loads(js.read_text())
    areas = {k: v["area_m2"] for k, v in summary["layout"]["panels"].items()}
    assert areas["top"] == pytest.approx(0.313, rel=5e-3)
    assert areas["east"] == pytest.approx(0.1565, rel=1e-9)
    assert areas["west"] == pytest.approx(0.1565, rel=1e-9)
    assert summary["layout"]["panels"]["top"]["n_cells"] == 52
    assert all(p["watertight"] for p in summary["assembly"]["parts"])


def test_scenario_init_then_use(capsys, tmp_path):
    path = tmp_path / "my.toml"
    code, _, _ = run_cli(capsys, "scenario", "--init", str(path))
    assert code == 0
    code, out, _ = run_cli(capsys, "geometry", "--scenario", str(path), "--turntable-deg", "45")
    assert code == 0 and "turntable 45.00 deg" in out
    code, _, err = run_cli(capsys, "scenario", "--init", str(path))
    assert code == 2 and "overwrite" in err


def test_run_writes_outputs_atomically(capsys, tmp_path):
    out_dir = tmp_path / "out"
    code, _, _ = run_cli(
        capsys, "run", "--start", "2026-01-10T00:00", "--stop", "2026-01-17T00:00",
        "--step", "1h", "--no-year", "--out", str(out_dir),
    )  # fmt: skip
    assert code == 0
    for name in ("geometry.json", "sun.csv", "events.csv", "summary.json"):
        assert (out_dir / name).is_file()
    assert not list(out_dir.glob(".*part*"))
    summary = json.loads((out_dir / "summary.json").read_text())
    assert summary["window"]["n_steps"] == 7 * 24 + 1
    # a failing rerun (window outside the kernels) leaves the earlier results intact
    before = (out_dir / "sun.csv").read_bytes()
    code, _, err = run_cli(
        capsys, "run", "--start", "2060-01-01T00:00", "--stop", "2060-01-02T00:00",
        "--out", str(out_dir),
    )  # fmt: skip
    assert code == 2 and "2050" in err
    assert (out_dir / "sun.csv").read_bytes() == before


BAD_LAYOUT = (
    "cell_id,string_id,panel,cx_m,cy_m,cz_m,ux,uy,uz,vx,vy,vz,width_m\n"
    "c1,s1,top,0,0,0,1,0,0,0,1,0,0.1\n"
)


@pytest.mark.parametrize(
    ("argv", "expect"),
    [
        (["geometry", "--scenario", "{tmp}/missing.toml"], ["missing.toml", "not found"]),
        (["geometry", "--layout", "{tmp}/bad.csv"], ["bad.csv", "height_m"]),
        (["geometry", "--assembly", "{tmp}/missing_manifest.toml"], ["missing_manifest.toml"]),
        (["sun", "--start", "2060-01-01T00:00", "--stop", "2060-01-02T00:00"], ["2050"]),
        (["sun", "--start", "noon-ish"], ["time.start", "ISO 8601"]),
        (["sun", "--out", "{tmp}/sun.xlsx"], ["--out", ".csv or .parquet"]),
        (["sun", "--site-lat-deg", "120"], ["site.lat_deg"]),
        (["sun", "--horizon-csv", "{tmp}/nohorizon.csv"], ["nohorizon.csv"]),
    ],
)
def test_bad_input_one_clear_line_exit_2(capsys, tmp_path, argv, expect):
    (tmp_path / "bad.csv").write_text(BAD_LAYOUT)
    argv = [a.replace("{tmp}", str(tmp_path)) for a in argv]
    code, _, err = run_cli(capsys, *argv)
    assert code == 2
    assert "Traceback" not in err
    assert len(err.strip().splitlines()) == 1, err
    for text in expect:
        assert text in err


def test_unknown_option_and_no_traceback_in_subprocess(tmp_path):
    proc = subprocess.run(
        [sys.executable, "-m", "lusee.cli", "sun", "--frobnicate"],
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 2
    assert "unrecognized arguments: --frobnicate" in proc.stderr
    proc = subprocess.run(
        [sys.executable, "-m", "lusee.cli", "geometry", "--layout", str(tmp_path / "x.csv")],
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr and "x.csv" in proc.stderr


def test_layout_export_round_trips(tmp_path):
    from lusee_geom.layout import read_layout
    from lusee_geom.layout_generators import default_layout

    out = tmp_path / "cells.csv"
    assert main(["layout", "--export", str(out)]) == 0
    back = read_layout(out)
    ref = default_layout()
    assert back.content_hash() == ref.content_hash()
    geom = pd.read_csv(tmp_path / "cells.geometry.csv")
    np.testing.assert_allclose(geom["area_m2"].to_numpy(), ref.area_m2, rtol=1e-15)
    assert main(["layout", "--export", str(tmp_path / "cells.txt")]) == 2
