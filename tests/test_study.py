"""lusee run end to end: every stage, the report, stage caching, resume after a failure."""

from __future__ import annotations

import json
import re
import shutil
import subprocess

import numpy as np
import pandas as pd
import pytest

from lusee import study
from lusee.cli import main
from lusee.scenario import load_scenario

SMALL = """
[time]
step = "2h"
[conops]
cycles = 1
[report]
year = false
trade_step = "2h"
side_fractions = [0.3, 1.0]
tilts_deg = [0.0, 90.0]
"""


@pytest.fixture(scope="module")
def first_run(tmp_path_factory):
    d = tmp_path_factory.mktemp("study")
    scenario_file = d / "small.toml"
    scenario_file.write_text(SMALL)
    out = d / "out"
    rc = main(["run", "--scenario", str(scenario_file), "--out", str(out)])
    assert rc == 0
    return scenario_file, out


def test_run_writes_report_summary_figures_and_playback(first_run) -> None:
    _, out = first_run
    for name in ("report.md", "summary.json", "geometry.json", "sun.csv", "events.csv",
                 "shading.parquet", "power.panels.parquet", "soc.parquet", "conops.parquet",
                 "conops.phases.csv", "conops.switches.csv", "conops.conops.csv",
                 "playback.rrd", "trades/side_fraction.csv", "trades/tilt.csv"):  # fmt: skip
        assert (out / name).is_file(), name
    for name in study.FIGURES:
        png = out / "figures" / name
        assert png.is_file() and png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", name
    report = (out / "report.md").read_text()
    links = re.findall(r"\]\((figures/[^)]+)\)", report)
    shots = json.loads((out / "summary.json").read_text())["playback"]["screenshots"]
    assert "files" in shots, shots  # the headless rerun viewer drew the playback
    # and the playback's screenshots
    assert len(links) == len(study.FIGURES) + len(shots["files"])
    assert all((out / link).is_file() for link in links)
    assert not list(out.rglob("*.part*"))
    rerun = shutil.which("rerun")
    done = subprocess.run([rerun, "rrd", "verify", str(out / "playback.rrd")], timeout=120)
    assert done.returncode == 0


def test_summary_agrees_with_the_stage_outputs(first_run) -> None:
    scenario_file, out = first_run
    s = json.loads((out / "summary.json").read_text())
    panels = pd.read_parquet(out / "power.panels.parquet")
    total = panels["total_W"] if "total_W" in panels else panels.filter(like="total").iloc[:, 0]
    assert s["power"]["energy_window_Wh"] == pytest.approx(total.sum() * 2.0, rel=1e-9)
    # the paper's constant loads by hand: (0.1 + 6 + 2 + 9.25 + 0.86) x 1.1
    assert s["constant_loads"]["night_load_W"] == pytest.approx(18.21 * 1.1, abs=1e-9)
    phases = pd.read_csv(out / "conops.phases.csv")
    assert s["conops"]["data_returned_GB"] == pytest.approx(phases["data_returned_GB"].sum())
    assert s["window"]["n_steps"] == len(pd.read_csv(out / "sun.csv"))
    assert -0.2 < s["power"]["misaligned_energy_change"] < 0.0
    # tilt from horizontal (PV convention): side panels lying flat collect the most
    assert s["trades"]["tilt"]["max_energy_case"] == "tilt=0"
    assert {e["stage"] for e in s["stages"]} == set(study.STAGES)
    # the paper's finding: the stripes top loses less to shadow than the border top
    lay = s["layouts"]
    assert (
        lay["stripes"]["shadow_loss_fraction"]["top"]
        < lay["border"]["shadow_loss_fraction"]["top"]
    )
    assert lay["border"]["energy_window_Wh"] == pytest.approx(s["power"]["energy_window_Wh"])
    # the comparison table holds the same numbers, the layout without sides is none here
    table = pd.read_csv(out / "compare.csv")
    whole = table[table["panel"] == "all"].set_index("layout")
    assert whole.loc["border", "energy_Wh"] == pytest.approx(lay["border"]["energy_window_Wh"])
    assert not any(v["flag"] for v in lay.values())
    sc = load_scenario(scenario_file)
    assert s["conops"]["dawn_soc"][0] >= sc["conops.soc_floor"] + sc["conops.dawn_margin"]


def test_rerun_loads_every_stage_and_a_change_redoes_only_what_depends_on_it(first_run) -> None:
    scenario_file, out = first_run
    before = json.loads((out / "summary.json").read_text())
    rc = main(["run", "--scenario", str(scenario_file), "--out", str(out)])
    assert rc == 0
    again = json.loads((out / "summary.json").read_text())
    assert {e["status"] for e in again["stages"]} == {"cached"}
    for k in ("power", "constant_loads", "conops", "trades", "shading"):
        assert again[k] == before[k]
    # a PV change keeps the geometry, sun and shading, and reruns the rest
    changed = scenario_file.with_name("dusty.toml")
    changed.write_text(SMALL + "[pv]\ndust_derate = 0.2\n")
    rc = main(["run", "--scenario", str(changed), "--out", str(out)])
    assert rc == 0
    third = json.loads((out / "summary.json").read_text())
    status = {e["stage"]: e["status"] for e in third["stages"]}
    assert status["sun"] == status["geometry"] == status["shading"] == "cached"
    assert status["power"] == status["conops"] == status["figures"] == "ran"
    ratio = third["power"]["energy_window_Wh"] / before["power"]["energy_window_Wh"]
    # dust 20 % instead of 5 %: the current falls by 0.8 / 0.95, the cell voltage a little too
    assert 0.8 / 0.95 - 0.01 < ratio < 0.8 / 0.95


def test_interrupted_run_resumes_after_its_last_finished_stage(tmp_path, monkeypatch) -> None:
    scenario_file = tmp_path / "small.toml"
    scenario_file.write_text(SMALL)
    sc = load_scenario(scenario_file).with_overrides(
        {"report.trades": False, "report.playback": False}
    )
    out = tmp_path / "out"

    def boom(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(study, "_conops", boom)
    with pytest.raises(KeyboardInterrupt):
        study.run_study(sc, out, progress=False)
    # the finished stages wait in the staging area; nothing visible was written
    assert (out / ".staging" / "shading.parquet").is_file()
    assert not (out / "shading.parquet").exists() and not (out / "report.md").exists()
    monkeypatch.undo()
    res = study.run_study(sc, out, progress=False)
    status = {e["stage"]: e["status"] for e in res["stages"]}
    assert status["shading"] == status["power"] == status["constant_loads"] == "cached"
    assert status["conops"] == "ran"
    assert (out / "report.md").is_file()
    assert "skipped (report.trades = false)" in (out / "report.md").read_text()


def test_stage_key_follows_file_contents(tmp_path) -> None:
    layout_csv = tmp_path / "cells.csv"
    load_scenario(None).layout().to_csv(layout_csv)
    sc = load_scenario(None).with_overrides({"layout.file": str(layout_csv)})
    k1 = study.stage_key(sc, ("layout",))
    frame = pd.read_csv(layout_csv)
    frame.loc[0, "cx_m"] += 1e-4
    frame.to_csv(layout_csv, index=False)
    k2 = study.stage_key(sc, ("layout",))
    assert k1 != k2
    assert study.stage_key(sc, ("pv",)) == study.stage_key(sc, ("pv",))
    assert np.unique([study.stage_key(sc, (s,)) for s in ("pv", "site", "time")]).size == 3


def test_a_deleted_output_is_rewritten(first_run) -> None:
    scenario_file, out = first_run
    assert main(["run", "--scenario", str(scenario_file), "--out", str(out)]) == 0
    for name in ("playback.rrd", "figures/trade_tilt.png", "soc.parquet", "conops.switches.csv"):
        (out / name).unlink()
    rc = main(["run", "--scenario", str(scenario_file), "--out", str(out)])
    assert rc == 0
    s = json.loads((out / "summary.json").read_text())
    status = {e["stage"]: e["status"] for e in s["stages"]}
    for stage in ("playback", "figures", "constant_loads", "conops"):
        assert status[stage] == "ran", stage
    assert status["shading"] == status["power"] == "cached"
    for name in ("playback.rrd", "figures/trade_tilt.png", "soc.parquet", "conops.switches.csv"):
        assert (out / name).is_file()
    report = (out / "report.md").read_text()
    assert "`conops.switches.csv`" in report and "`playback.rrd`" in report


def test_stage_keys_follow_the_source_code(monkeypatch) -> None:
    sc = load_scenario(None)
    k1 = study.stage_key(sc, ("pv",))
    monkeypatch.setattr(study, "source_digest", lambda: "edited")
    assert study.stage_key(sc, ("pv",)) != k1


def _report_row(report: str, start: str) -> str:
    """The value column of the report's summary row whose quantity starts with ``start``."""
    rows = [r for r in report.splitlines() if r.startswith(f"| {start}")]
    assert len(rows) == 1, start
    return rows[0].rsplit(" | ", 1)[1].rstrip(" |")


def _percents(text: str) -> list[float]:
    return [float(x) / 100 for x in re.findall(r"(-?\d+\.\d+)%", text)]


def test_report_numbers_equal_the_tables_they_come_from(first_run) -> None:
    """The headline loss, battery shortfall, top parts and layouts as printed in
    report.md, parsed back and compared with the CSV / JSON files of the run."""
    _, out = first_run
    report = (out / "report.md").read_text()
    s = json.loads((out / "summary.json").read_text())
    losses = json.loads((out / "power.shadow_losses.json").read_text())
    # headline: electrical loss in total and per panel (printed to 0.1 %)
    head = _percents(_report_row(report, "Electrical energy lost to shadow"))
    e = losses["electrical_loss"]
    assert head == pytest.approx([e["all"], *e["panel"].values()], abs=0.0005 + 1e-12)
    per_string = _percents(_report_row(report, "Electrical loss per string"))
    assert per_string == pytest.approx(list(e["string"].values()), abs=0.0005 + 1e-12)
    blocked = _percents(_report_row(report, "Sunlight blocked by shadows"))
    b = losses["sunlight_blocked"]
    assert blocked == pytest.approx([b["all"], *b["panel"].values()], abs=0.00005 + 1e-12)
    # battery shortfall: needed - usable of the constant-load analysis
    text = _report_row(report, "Battery: night energy")
    needed, usable, short = (float(x) for x in re.findall(r"(\d+) Wh", text))
    cl = s["constant_loads"]
    assert needed == pytest.approx(cl["night_energy_needed_Wh"], abs=0.5)
    assert usable == pytest.approx(cl["usable_energy_Wh"], abs=0.5)
    assert short == pytest.approx(cl["night_energy_needed_Wh"] - cl["usable_energy_Wh"], abs=1)
    # the three costliest part families, in the order and with the costs of attribution.csv
    att = pd.read_csv(out / "attribution.csv")
    fams = att[~att["family"].isin(["all", "overlap"])].head(3)
    printed = re.findall(r"^\| Shadow cost of the (\w+) \(.*\) \| (.*) \|$", report, re.M)
    assert [f for f, _ in printed] == fams["family"].tolist()
    for (_, text), row in zip(printed, fams.itertuples(), strict=True):
        alone, marginal, sun = _percents(text)
        assert alone == pytest.approx(row.electrical_alone, abs=0.00005 + 1e-12)
        assert marginal == pytest.approx(row.electrical_marginal, abs=0.00005 + 1e-12)
        assert sun == pytest.approx(row.sunlight_alone, abs=0.00005 + 1e-12)
    # the layouts table against compare.csv
    table = pd.read_csv(out / "compare.csv")
    whole = table[table["panel"] == "all"].set_index("layout")
    rows = re.findall(r"^\| (\w+) \| ([\d.]+) kWh \| ([\d.]+)% \| ([\d.]+)% \|", report, re.M)
    assert {r[0] for r in rows} == set(whole.index)
    for name, kwh, elec, sun in rows:
        assert float(kwh) == pytest.approx(whole.loc[name, "energy_Wh"] / 1e3, abs=0.005)
        assert float(elec) / 100 == pytest.approx(whole.loc[name, "electrical_loss"], abs=5e-4)
        assert float(sun) / 100 == pytest.approx(whole.loc[name, "sunlight_blocked"], abs=5e-5)
    # the assumptions written beside the report hold every scenario key once
    assumed = pd.read_csv(out / "assumptions.csv")
    from lusee.scenario import SCHEMA

    scenario_rows = ~assumed["category"].str.startswith("input:") & (
        assumed["category"] != "constant"
    )
    keys = assumed.loc[scenario_rows, "name"]
    assert sorted(keys) == sorted(k.path for k in SCHEMA)
    assert "## Assumptions" in report and "## Shadow cost by part" in report
