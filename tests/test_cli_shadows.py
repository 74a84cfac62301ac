"""``lusee shadows`` end to end: tables, masks, sun files, the cache and bad input."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from lusee.cli import main
from lusee_geom.table_io import read_shading_table

WINDOW = ["--start", "2026-01-10T18:00", "--stop", "2026-01-12T18:00", "--step", "2h"]


def run_cli(capsys, *argv):
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def test_exact_table_long_form(capsys, tmp_path):
    out = tmp_path / "t.parquet"
    code, text, _ = run_cli(capsys, "shadows", *WINDOW, "--out", out)
    assert code == 0 and "method exact" in text
    frame = pd.read_parquet(out)
    assert len(frame) == 25 * 104
    assert {"time_utc", "cell_id", "panel", "string_id", "lit_fraction", "cos_incidence",
            "disk_fraction"} <= set(frame.columns)  # fmt: skip
    table = read_shading_table(out)
    assert table.metadata["method"] == "exact"
    assert len(table.metadata["geometry_hash"]) == 64
    assert np.all((table.lit_fraction >= 0) & (table.lit_fraction <= 1))


def test_rays_netcdf_with_masks(capsys, tmp_path):
    out = tmp_path / "t.nc"
    code, text, _ = run_cli(
        capsys, "shadows", *WINDOW, "--method", "rays", "--resolution-mm", "5", "--out", out
    )
    assert code == 0 and "rays traced" in text
    assert (tmp_path / "t.masks.npz").is_file()
    table = read_shading_table(out)
    assert table.masks is not None and table.masks.resolution_mm == 5.0
    np.testing.assert_allclose(table.masks.lit_fraction(), table.lit_fraction, atol=1e-12)


def test_sun_csv_geometry_only(capsys, tmp_path):
    sun = tmp_path / "sun.csv"
    sun.write_text("az_deg,el_deg\n90,5\n180,30\n270,10\n0,89\n")
    out = tmp_path / "t.csv"
    code, _, _ = run_cli(capsys, "shadows", "--sun-csv", sun, "--out", out)
    assert code == 0
    frame = pd.read_csv(out)
    assert list(frame["step"].unique()) == [0, 1, 2, 3]
    morning = frame[frame.step == 0]
    top = morning[morning.panel == "top"]
    # sun in the east at 5 deg: the west (top-W) string is the one shaded
    west = top[top.string_id == "top-W"].lit_fraction.mean()
    east = top[top.string_id == "top-E"].lit_fraction.mean()
    assert west < east
    assert (frame[frame.panel == "west"].query("step == 0").lit_fraction == 0).all()


def test_rerun_comes_from_cache_and_a_change_is_never_stale(capsys, tmp_path):
    out = tmp_path / "t.parquet"
    _, first, _ = run_cli(capsys, "shadows", *WINDOW, "--turntable-deg", "7", "--out", out)
    _, second, _ = run_cli(capsys, "shadows", *WINDOW, "--turntable-deg", "7", "--out", out)
    assert "computed" in first and "from cache" in second
    lit_cached = read_shading_table(out).lit_fraction
    _, third, _ = run_cli(capsys, "shadows", *WINDOW, "--turntable-deg", "8", "--out", out)
    assert "computed" in third
    assert not np.array_equal(read_shading_table(out).lit_fraction, lit_cached)
    # a layout file edited in place is a new input
    layout = tmp_path / "cells.csv"
    from lusee_geom.layout_generators import default_layout

    default_layout().to_csv(layout)
    run_cli(capsys, "shadows", *WINDOW, "--layout", layout, "--out", out)
    text = layout.read_text().replace("top-N-01,top-N", "top-N-01,top-X", 1)
    layout.write_text(text)
    _, b, _ = run_cli(capsys, "shadows", *WINDOW, "--layout", layout, "--out", out)
    assert "computed" in b
    assert "top-X" in set(read_shading_table(out).string_id)


@pytest.mark.parametrize(
    ("argv", "expect"),
    [
        (["--method", "rays", "--resolution-mm", "0"], ["shading.resolution_mm"]),
        (["--sun-csv", "{tmp}/nosuch.csv"], ["nosuch.csv", "not found"]),
        (["--sun-csv", "{tmp}/cols.csv"], ["cols.csv", "el_deg", "missing column"]),
        (["--sun-csv", "{tmp}/range.csv"], ["range.csv", "el_deg", "row 2"]),
        (["--out", "{tmp}/t.xlsx"], ["--out", ".parquet"]),
        (["--assembly", "{tmp}/empty.toml"], ["empty.toml"]),
    ],
)
def test_bad_input(capsys, tmp_path, argv, expect):
    (tmp_path / "cols.csv").write_text("az_deg,elevation\n1,2\n")
    (tmp_path / "range.csv").write_text("az_deg,el_deg\n1,2\n3,95\n")
    (tmp_path / "empty.toml").write_text("[assembly]\nname = 'nothing'\n")
    argv = [a.replace("{tmp}", str(tmp_path)) for a in argv]
    if "--out" not in argv:
        argv += ["--out", str(tmp_path / "t.parquet")]
    code, _, err = run_cli(capsys, "shadows", *WINDOW, *argv)
    assert code == 2, err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err
    for text in expect:
        assert text in err
    assert not (tmp_path / "t.parquet").exists()


@pytest.mark.parametrize(
    ("argv", "expect"),
    [(["--method", "magic"], ["-m/--method", "'exact'"]),
     (["--sun-disk", "square"], ["--sun-disk", "'point'"])],
)  # fmt: skip
def test_a_value_not_among_the_choices_is_a_usage_error(capsys, tmp_path, argv, expect):
    """Choices listed by the parser (issue 15): the subcommand's usage, one error line."""
    out = tmp_path / "t.parquet"
    with pytest.raises(SystemExit) as exc:
        main(["shadows", *WINDOW, *argv, "--out", str(out)])
    err = capsys.readouterr().err
    assert exc.value.code == 2 and err.startswith("usage: lusee shadows")
    last = err.strip().splitlines()[-1]
    assert last.startswith("lusee shadows: error: argument") and "invalid choice" in last
    for text in expect:
        assert text in last
    assert not out.exists()


def test_lut_command_writes_a_table_and_reports_its_error(capsys, tmp_path):
    from lusee_geom.lut import ShadingLUT

    out = tmp_path / "lut.nc"
    code, text, _ = run_cli(
        capsys, "lut", "--az-step-deg", "30", "--error-samples", "100", "--out", out
    )
    assert code == 0 and "interpolation error" in text and "el      0-5 deg" in text
    table = ShadingLUT.from_netcdf(out)
    assert table.lit_fraction.shape == (12, len(table.el_deg), 104)
    code, _, err = run_cli(capsys, "lut", "--az-step-deg", "7", "--out", out)
    assert code == 2 and "divide 360" in err


def test_trade_command_writes_table_figure_summary(capsys, tmp_path):
    import json

    out = tmp_path / "trades"
    code, text, _ = run_cli(
        capsys, "trade", "turntable", "--values", "0,45", "--trade-step", "4h",
        "--executor", "serial", "--out", out,
    )  # fmt: skip
    assert code == 0 and "2 cases" in text
    frame = pd.read_csv(out / "turntable.csv")
    assert len(frame) == 2 and (frame.energy_day_Wh > 1e4).all()
    assert (out / "turntable.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert json.loads((out / "turntable_summary.json").read_text())["n_cases"] == 2
    code, _, err = run_cli(capsys, "trade", "tilt", "--values", "ten", "--out", out)
    assert code == 2 and "--values" in err


def test_power_from_a_table_refuses_flags_that_describe_another_shading(tmp_path):
    from lusee.cli import main

    table = tmp_path / "t.parquet"
    window = ["--start", "2026-01-11T00:00", "--stop", "2026-01-11T06:00", "--step", "3h"]
    assert main(["shadows", *window, "--out", str(table)]) == 0
    out = str(tmp_path / "p.parquet")
    for flags in (["--pitch-deg", "5"], ["--start", "2026-01-10T00:00"],
                  ["--site-lat-deg", "10"], ["--method", "rays"]):  # fmt: skip
        assert main(["power", "--shading", str(table), *flags, "--out", out]) == 2
    # flags that agree with the table are fine
    assert main(["power", "--shading", str(table), *window[:4], "--out", out]) == 0
