"""Bad input of every kind (issue 12): exit status 2, one line on stderr, no traceback,
nothing hangs, and every earlier output stays byte-identical."""

from __future__ import annotations

import errno
import os
import subprocess
import sys
from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import strategies as st

from lusee import cli, executors
from lusee.cli import main
from lusee.scenario import load_scenario
from lusee_geom import fileio
from lusee_geom.errors import InputError
from lusee_geom.sun import parse_step

WINDOW = ["--start", "2026-01-10T18:00", "--stop", "2026-01-12T18:00", "--step", "2h"]


@pytest.fixture(scope="module")
def bad(tmp_path_factory):
    """A directory of bad inputs and earlier good outputs."""
    d = tmp_path_factory.mktemp("bad")
    (d / "fifo").parent.mkdir(exist_ok=True)
    os.mkfifo(d / "fifo")
    (d / "a_dir").mkdir()
    (d / "a_file").write_text("x")
    (d / "latin1.toml").write_bytes(b"# caf\xe9\n[time]\nstep = '1h'\n")
    (d / "garbage.toml").write_bytes(bytes(range(256)))
    (d / "spectromter.toml").write_text("[loads.component_power_W]\nspectromter = 9.0\n")
    layout = load_scenario(None).layout()
    layout.to_csv(d / "cells.csv")
    text = (d / "cells.csv").read_text().splitlines()
    import pandas as pd

    frame = pd.read_csv(d / "cells.csv")
    for c in ("cx_m", "cy_m", "cz_m", "width_m", "height_m"):
        frame[c] = frame[c] * 1000.0
    frame.to_csv(d / "cells_mm.csv", index=False)
    assert text
    prev = d / "prev"
    prev.mkdir()
    assert main(["geometry", "--json", str(prev / "geometry.json")]) == 0
    assert main(["sun", *WINDOW, "--out", str(prev / "sun.csv")]) == 0
    return d


def _snapshot(d: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted((d / "prev").iterdir()) if p.is_file()}


CASES = {
    "scenario /dev/zero": lambda d: ["geometry", "--scenario", "/dev/zero"],
    "scenario FIFO": lambda d: ["geometry", "--scenario", str(d / "fifo")],
    "scenario directory": lambda d: ["sun", *WINDOW, "--scenario", str(d / "a_dir")],
    "scenario not UTF-8": lambda d: ["geometry", "--scenario", str(d / "latin1.toml")],
    "scenario binary": lambda d: ["geometry", "--scenario", str(d / "garbage.toml")],
    "scenario missing": lambda d: ["geometry", "--scenario", str(d / "nope.toml")],
    "misspelt load": lambda d: [
        "soc",
        "--constant-loads",
        "--scenario",
        str(d / "spectromter.toml"),
    ],
    "layout in mm": lambda d: ["geometry", "--layout", str(d / "cells_mm.csv")],
    "layout in mm, power": lambda d: [
        "power",
        *WINDOW,
        "--layout",
        str(d / "cells_mm.csv"),
        "--out",
        str(d / "prev" / "p.parquet"),
    ],
    "layout FIFO": lambda d: ["geometry", "--layout", str(d / "fifo")],
    "layout directory": lambda d: ["geometry", "--layout", str(d / "a_dir")],
    "horizon FIFO": lambda d: ["sun", *WINDOW, "--horizon-csv", str(d / "fifo")],
    "horizon /dev/zero": lambda d: ["sun", *WINDOW, "--horizon-csv", "/dev/zero"],
    "json /dev/null": lambda d: ["geometry", "--json", "/dev/null"],
    "json is a directory": lambda d: ["geometry", "--json", str(d / "prev")],
    "json under a file": lambda d: ["geometry", "--json", str(d / "a_file" / "g.json")],
    "out FIFO": lambda d: ["sun", *WINDOW, "--out", str(d / "fifo")],
    "out under a file": lambda d: ["sun", *WINDOW, "--out", str(d / "a_file" / "s.csv")],
    "run out is a file": lambda d: ["run", *WINDOW, "--out", str(d / "a_file")],
    "run out under a file": lambda d: ["run", *WINDOW, "--out", str(d / "a_file" / "o")],
    "step 1ms over a month": lambda d: [
        "sun",
        "--start",
        "2026-01-01",
        "--stop",
        "2026-02-01",
        "--step",
        "1ms",
    ],
    "run step 1us": lambda d: ["run", "--step", "1us", "--out", str(d / "prev" / "run")],
    "lut 1e-4 deg": lambda d: ["lut", "--az-step-deg", "1e-4", "--out", str(d / "x.nc")],
    "step unreadable": lambda d: ["sun", *WINDOW[:4], "--step", "1 fortnight"],
    "negative step": lambda d: ["sun", *WINDOW[:4], "--step", "-1h"],
}


@pytest.mark.parametrize("name", list(CASES))
def test_bad_input_is_one_clean_line(bad, capsys, name) -> None:
    before = _snapshot(bad)
    capsys.readouterr()
    rc = main(CASES[name](bad))
    _, err = capsys.readouterr()
    lines = err.strip().splitlines()
    assert rc == 2, (name, err)
    assert len(lines) == 1 and lines[0].startswith("lusee "), (name, err)
    assert "Traceback" not in err
    assert _snapshot(bad) == before
    assert not list(bad.rglob("*.part*"))
    assert not (bad / "prev" / "run").exists()


@pytest.mark.parametrize(
    ("err", "word"),
    [(errno.ENOSPC, "no space left"), (errno.EACCES, "permission denied"),
     (errno.EROFS, "read-only")],
)  # fmt: skip
def test_os_errors_while_writing_are_one_line_and_damage_nothing(
    bad, capsys, monkeypatch, err, word
) -> None:
    before = _snapshot(bad)
    target = bad / "prev" / "geometry.json"

    def failing_replace(src, dst):
        raise OSError(err, os.strerror(err), str(dst))

    monkeypatch.setattr(fileio.os, "replace", failing_replace)
    capsys.readouterr()
    rc = main(["geometry", "--json", str(target)])
    monkeypatch.undo()
    lines = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(lines) == 1 and word in lines[0] and str(target) in lines[0]
    assert _snapshot(bad) == before and not list(bad.rglob("*.part*"))


def test_unreachable_scheduler_is_one_line(bad, capsys, monkeypatch) -> None:
    monkeypatch.setattr(executors, "CONNECT_TIMEOUT_S", 1.0)
    rc = main(["trade", "tilt", *WINDOW, "--values", "0,90", "--scheduler",
               "tcp://127.0.0.1:1", "--out", str(bad / "prev" / "tr")])  # fmt: skip
    lines = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(lines) == 1 and "cannot reach the Dask scheduler" in lines[0]
    assert not (bad / "prev" / "tr").exists()


def test_the_in_process_dask_cluster_listens_on_localhost_only() -> None:
    import urllib.error
    import urllib.request

    import psutil

    def listening() -> set[tuple[str, int]]:
        conns = psutil.Process().net_connections(kind="inet")
        return {(c.laddr.ip, c.laddr.port) for c in conns if c.status == psutil.CONN_LISTEN}

    before = listening()
    with executors.get_executor("dask", workers=1) as ex:
        assert ex.map(abs, [-1, 2]) == [1, 2]
        new = listening() - before
        assert new and all(ip == "127.0.0.1" for ip, _ in new), new
        for _, port in new:  # no dashboard behind any of them
            with pytest.raises(urllib.error.HTTPError):
                urllib.request.urlopen(f"http://127.0.0.1:{port}/status", timeout=5)
    assert ex.client is None


def test_broken_pipe_is_one_line_in_a_subprocess(tmp_path) -> None:
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).parents[1])}
    cmd = [sys.executable, "-m", "lusee", "sun", *WINDOW[:4], "--step", "1min"]
    p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env)
    p.stdout.readline()
    p.stdout.close()
    err = p.stderr.read().decode()
    rc = p.wait(timeout=60)
    assert rc == 2 and err.strip().splitlines() == [
        "lusee sun: error: stdout: broken pipe (the reader closed it early)"
    ]


def test_a_fifo_scenario_does_not_hang_in_a_subprocess(bad) -> None:
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).parents[1])}
    done = subprocess.run(
        [sys.executable, "-m", "lusee", "geometry", "--scenario", str(bad / "fifo")],
        capture_output=True, text=True, env=env, timeout=60,
    )  # fmt: skip
    assert done.returncode == 2 and len(done.stderr.strip().splitlines()) == 1
    assert "FIFO" in done.stderr and "Traceback" not in done.stderr


def test_writer_follows_a_symlink(tmp_path) -> None:
    real = tmp_path / "real.json"
    real.write_text("old")
    link = tmp_path / "link.json"
    link.symlink_to(real)
    fileio.write_text_atomic(link, "new")
    assert link.is_symlink() and real.read_text() == "new"


def test_oversized_toml_is_refused_before_reading(tmp_path, monkeypatch) -> None:
    f = tmp_path / "big.toml"
    f.write_text("# " + "x" * 5000 + "\n")
    monkeypatch.setattr(fileio, "MAX_TOML_BYTES", 1000)
    with pytest.raises(InputError, match="larger than"):
        load_scenario(f)


def test_steps_in_ms_us_ns_and_negative_values() -> None:
    assert parse_step("1ms") == 1_000_000 and parse_step("1us") == 1_000
    assert parse_step("5ns") == 5 and parse_step("2hours") == 7_200_000_000_000
    args = cli.build_parser().parse_args(
        cli._join_negative_values(["trade", "tilt", "--values", "-10,0,10"])
    )
    assert cli._float_list(args.values, "--values") == [-10.0, 0.0, 10.0]
    args = cli.build_parser().parse_args(
        cli._join_negative_values(["trade", "misalignment", "--values", "-.5,.5"])
    )
    assert args.values == "-.5,.5"


@given(st.binary(max_size=300))
def test_any_scenario_bytes_give_a_scenario_or_an_input_error(tmp_path_factory, data) -> None:
    f = tmp_path_factory.mktemp("h", numbered=True) / "s.toml"
    f.write_bytes(data)
    try:
        load_scenario(f)
    except InputError:
        pass


@given(st.text(max_size=20))
def test_any_step_text_gives_nanoseconds_or_an_input_error(text) -> None:
    try:
        assert parse_step(text) > 0
    except InputError:
        pass
