"""``lusee run`` as a transaction over a verified, pickle-free stage cache (issue 12)."""

from __future__ import annotations

import dataclasses
import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from lusee import study
from lusee.cli import main
from lusee.scenario import load_scenario
from lusee.stage_store import StoreError, load_result, save_result

TINY = """
[time]
start = "2026-01-10T18:00"
stop = "2026-01-12T18:00"
step = "2h"
[report]
trades = false
year = false
playback = false
layout_tops = ["border"]
"""


def _visible(out: Path) -> dict[str, bytes]:
    """Every visible result file of a run directory with its bytes."""
    return {
        p.relative_to(out).as_posix(): p.read_bytes()
        for p in sorted(out.rglob("*"))
        if p.is_file() and p.relative_to(out).parts[0] not in (".stages", ".staging", ".lock")
    }


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    d = tmp_path_factory.mktemp("txn")
    sc_file = d / "tiny.toml"
    sc_file.write_text(TINY)
    return load_scenario(sc_file)


@pytest.fixture(scope="module")
def complete(tiny, tmp_path_factory):
    out = tmp_path_factory.mktemp("complete") / "out"
    study.run_study(tiny, out, progress=False)
    return out


@pytest.fixture()
def done(tiny, complete, tmp_path):
    """A copy of one complete run directory."""
    out = tmp_path / "out"
    shutil.copytree(complete, out)
    return tiny, out


def test_no_pickle_in_the_stage_cache(done) -> None:
    _, out = done
    files = [p for p in (out / ".stages").rglob("*") if p.is_file()]
    assert files and not [p for p in files if p.suffix in (".pkl", ".pickle")]
    for p in files:
        assert p.suffix in (".json", ".npz", ".parquet"), p
        assert b"\x80\x04\x95" not in p.read_bytes()[:3]  # no pickle header
    assert not list((out / ".staging").rglob("*"))


def test_a_forged_stage_result_is_recomputed_not_reported(done) -> None:
    sc, out = done
    peak = json.loads((out / "summary.json").read_text())["power"]["peak_W"]
    power, days, losses = load_result(out / ".stages" / "power")
    forged = dataclasses.replace(power, total_power_W=np.full_like(power.total_power_W, 1e6))
    save_result((forged, days, losses), out / ".stages" / "power")  # manifest not updated
    res = study.run_study(sc, out, progress=False)
    s = json.loads((out / "summary.json").read_text())
    assert s["power"]["peak_W"] == pytest.approx(peak) and s["power"]["peak_W"] < 1e4
    log = {e["stage"]: e for e in res["stages"]}
    assert log["power"]["status"] == "ran" and "differs" in log["power"]["note"]
    assert any("stage power recomputed" in n for n in s["notes"])
    assert "recomputed" in (out / "report.md").read_text()


def test_an_edited_or_truncated_visible_output_is_recomputed(done) -> None:
    sc, out = done
    before = (out / "shading.parquet").read_bytes()
    (out / "shading.parquet").write_bytes(before[: len(before) // 2])
    res = study.run_study(sc, out, progress=False)
    log = {e["stage"]: e for e in res["stages"]}
    assert log["shading"]["status"] == "ran" and "shading.parquet" in log["shading"]["note"]
    assert (out / "shading.parquet").read_bytes() == before
    assert log["sun"]["status"] == "cached"


def test_a_stored_result_that_is_not_ours_is_refused(tmp_path) -> None:
    d = tmp_path / "r"
    save_result({"a": 1}, d)
    (d / "result.json").write_text('{"$object": "os.system", "fields": {}}')
    with pytest.raises(StoreError, match="unknown result class"):
        load_result(d)
    (d / "result.json").write_text("not json")
    with pytest.raises(StoreError):
        load_result(d)


def test_a_failed_run_leaves_the_last_complete_run_and_resumes(done, monkeypatch) -> None:
    sc, out = done
    before = _visible(out)
    dusty = sc.with_overrides({"pv.dust_derate": 0.2})

    def boom(*args, **kwargs):
        raise RuntimeError("conops failed")

    monkeypatch.setattr(study, "_conops", boom)
    with pytest.raises(RuntimeError):
        study.run_study(dusty, out, progress=False)
    assert _visible(out) == before  # byte-identical: no mix of new tables and old report
    monkeypatch.undo()
    res = study.run_study(dusty, out, progress=False)
    status = {e["stage"]: e["status"] for e in res["stages"]}
    assert status["power"] == "cached" and status["conops"] == "ran"  # the partial work
    after = _visible(out)
    assert after["power.parquet"] != before["power.parquet"]
    assert set(after) == set(before)


def test_a_killed_commit_is_finished_by_the_next_run(done, monkeypatch) -> None:
    sc, out = done
    calls = {"n": 0}
    real = study.os.replace

    def dying_replace(src, dst):
        if ".staging" in str(src) and ".staging" not in str(dst):  # a move of the commit
            calls["n"] += 1
            if calls["n"] == 3:
                raise KeyboardInterrupt
        return real(src, dst)

    dusty = sc.with_overrides({"pv.dust_derate": 0.2})
    monkeypatch.setattr(study.os, "replace", dying_replace)
    with pytest.raises(KeyboardInterrupt):
        study.run_study(dusty, out, progress=False)
    monkeypatch.undo()
    assert (out / ".stages" / "commit.json").is_file()
    study.StageCache(out).open().close()  # the next run finishes the commit first
    assert not (out / ".stages" / "commit.json").exists()
    s = json.loads((out / "summary.json").read_text())
    power = load_result(out / ".stages" / "power")[0]
    assert s["power"]["peak_W"] == pytest.approx(float(power.total_power_W.max()))


def test_a_second_run_into_the_same_directory_refuses(done, capsys) -> None:
    _, out = done
    with study.StageCache(out):
        rc = main(["run", "--out", str(out)])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1
    assert "another lusee run is writing into" in err[0]


def test_stale_part_files_are_removed(done) -> None:
    sc, out = done
    stale = [out / ".report.md.x1y2.part.md", out / "figures" / ".conops.png.abc.part.png"]
    for p in stale:
        p.write_bytes(b"half")
    study.run_study(sc, out, progress=False)
    assert not any(p.exists() for p in stale)
    assert not list(out.rglob("*.part*"))
