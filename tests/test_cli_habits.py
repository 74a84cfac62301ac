"""Command-line habits (issue 15): short options, -q/-v through logging, listed choices,
the subcommand's usage on errors, ``lusee`` alone, no print in library code, the JSON
Schema of scenarios, the backends' report."""

from __future__ import annotations

import ast
import contextlib
import io
import json
import logging
from pathlib import Path

from lusee import cli, console
from lusee.cli import build_parser, main
from lusee.scenario import SCHEMA, default_scenario, json_schema, scenario_template

ROOT = Path(__file__).resolve().parents[1]


def _run(*argv: str) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            rc = main(list(argv))
        except SystemExit as exc:  # argparse's own exits (usage errors, --help)
            rc = int(exc.code or 0)
    return rc, out.getvalue(), err.getvalue()


def test_lusee_alone_prints_help_and_exits_0() -> None:
    rc, out, err = _run()
    assert rc == 0 and err == ""
    assert "COMMAND" in out and "run" in out and "-q, --quiet" in out


def test_unknown_option_prints_the_subcommands_usage() -> None:
    rc, _, err = _run("sun", "--frobnicate")
    assert rc == 2
    assert err.startswith("usage: lusee sun ")
    assert err.strip().splitlines()[-1].startswith("lusee sun: error: unrecognized arguments")
    rc, _, err = _run("shadows", "--method", "magic")
    assert rc == 2 and err.startswith("usage: lusee shadows ")
    assert "invalid choice: 'magic'" in err


def test_choices_are_listed_and_agree_with_the_scenario_schema() -> None:
    keys = {k.path: k for k in SCHEMA}
    assert set(keys["shading.method"].choices) == set(cli.CHOICES["method"])
    for dest, key in (("method", "shading.method"), ("sun_disk", "shading.sun_disk"),
                      ("backend", "shading.backend"), ("model", "pv.model")):  # fmt: skip
        assert cli.CHOICES[dest] == keys[key].choices, dest
    parser = build_parser()
    sub = cli._subparser(parser, "shadows")
    assert "{auto,exact,sampled,rays}" in sub.format_help()
    assert "{electrical,simple}" in cli._subparser(parser, "power").format_help()


def test_short_options_mean_the_long_ones() -> None:
    parser = build_parser()
    a = parser.parse_args(["run", "-s", "x.toml", "-o", "d", "-m", "rays", "--no-cache", "-q"])
    b = parser.parse_args(["run", "--scenario", "x.toml", "--out", "d", "--method", "rays",
                           "--no-cache", "--quiet"])  # fmt: skip
    assert vars(a) == vars(b)
    assert a.method == "rays" and a.no_cache and a.quiet
    v = parser.parse_args(["-v", "sun", "-v"])
    assert v.verbose == 1  # the subcommand's own -v counts from zero; either place works
    e = parser.parse_args(["export", "pvlib", "-s", "x.toml", "-o", "f.csv"])
    assert e.scenario == "x.toml" and e.out == "f.csv"
    assert parser.parse_args(["trade", "tilt", "-j", "2"]).workers == 2


def test_layout_files_do_not_swallow_the_trade_kind() -> None:
    parser = build_parser()
    a = parser.parse_args(["trade", "--layout-files", "a.csv,b.csv", "layouts"])
    assert a.kind == "layouts" and a.layout_files == ["a.csv,b.csv"]
    a = parser.parse_args(
        ["trade", "layouts", "--layout-files", "a.csv", "--layout-files", "b.csv"]
    )
    assert a.layout_files == ["a.csv", "b.csv"]


def test_quiet_and_verbose_set_the_log_level(tmp_path) -> None:
    argv = ["geometry", "--json", str(tmp_path / "g.json")]
    try:
        rc, out, err = _run("-q", *argv)
        assert rc == 0 and "scenario:" in out and err == ""
        root = logging.getLogger("lusee_geom")
        console.configure_logging(-1)
        assert root.level == logging.WARNING and not console.progress_enabled()
        console.configure_logging(1)
        assert root.level == logging.DEBUG and console.progress_enabled()
        err_stream = io.StringIO()
        console.configure_logging(0, prefix="lusee x", stream=err_stream)
        logging.getLogger("lusee_sim.power").info("hello")
        logging.getLogger("lusee_sim.power").debug("hidden")
        logging.getLogger("lusee_geom.cache").warning("careful")
        assert err_stream.getvalue().splitlines() == [
            "lusee x: hello",
            "lusee x: warning: careful",
        ]
    finally:
        console.reset_logging()
    assert logging.getLogger("lusee").handlers == []  # main() and reset leave nothing behind


def test_piped_progress_is_logged_and_counts_to_the_total(caplog) -> None:
    caplog.set_level(logging.INFO, logger="lusee.progress")
    bar = console.LogProgress(3, "lusee run", unit="stage")
    for name in ("sun", "shading", "report"):
        bar.set_postfix_str(name)
        bar.update(1)
    lines = [r.getMessage() for r in caplog.records]
    assert [ln.split(" done")[0] for ln in lines] == [
        "stage 1/3 sun", "stage 2/3 shading", "stage 3/3 report"]  # fmt: skip
    caplog.clear()
    steps = console.LogProgress(1000, "shadows (exact)", interval_s=3600.0)
    for _ in range(1000):
        steps.update(1)
    msgs = [r.getMessage() for r in caplog.records]
    assert len(msgs) == 1 and msgs[0].startswith("shadows (exact): 1000/1000 steps (100 %)")


def test_no_print_in_library_code() -> None:
    """Library modules log; only the command line (and scripts) print."""
    allowed = {"lusee/cli.py", "lusee/export_cli.py", "lusee_geom/__main__.py",
               "meshes/regenerate.py"}  # fmt: skip
    found = []
    for pkg in ("lusee", "lusee_geom", "sim", "viz", "meshes"):
        for path in sorted((ROOT / pkg).rglob("*.py")):
            rel = path.relative_to(ROOT).as_posix()
            if rel in allowed:
                continue
            for node in ast.walk(ast.parse(path.read_text())):
                if (isinstance(node, ast.Call) and isinstance(node.func, ast.Name)
                        and node.func.id == "print"):  # fmt: skip
                    found.append(f"{rel}:{node.lineno}")
    assert found == []


def test_json_schema_validates_the_default_and_refuses_bad_scenarios(tmp_path) -> None:
    import tomllib

    import jsonschema

    rc, out, _ = _run("scenario", "--json-schema")
    assert rc == 0
    schema = json.loads(out)
    assert schema == json.loads(json.dumps(json_schema()))
    assert schema["$schema"] == "https://json-schema.org/draft/2020-12/schema"
    jsonschema.Draft202012Validator.check_schema(schema)
    validator = jsonschema.Draft202012Validator(schema)
    template = tomllib.loads(scenario_template())
    assert list(validator.iter_errors(template)) == []
    assert default_scenario()["site.lat_deg"] == template["site"]["lat_deg"]
    bad = json.loads(json.dumps(template))
    bad["site"]["lat_deg"] = 120.0
    bad["shading"]["method"] = "magic"
    bad["pv"]["cell"]["frobnicate"] = 1
    bad["report"]["misalignment_deg"] = [1.0, 2.0]
    where = sorted(tuple(e.absolute_path) for e in validator.iter_errors(bad))
    assert where == [("pv", "cell"), ("report", "misalignment_deg"), ("shading", "method"),
                     ("site", "lat_deg")]  # fmt: skip
    # every key of the schema is in the JSON Schema, with its default
    for k in SCHEMA:
        node = schema
        for part in k.section.split("."):
            node = node["properties"][part]
        assert node["properties"][k.name]["default"] == json.loads(json.dumps(k.default))


def test_backend_installed_but_unusable_says_why(monkeypatch) -> None:
    import importlib

    from lusee_geom import backends
    from lusee_geom.__main__ import report

    real = importlib.import_module

    def no_libusb(name, *a, **k):
        if name == "open3d":
            raise OSError("libusb-1.0.so.0: cannot open shared object file: No such file")
        return real(name, *a, **k)

    monkeypatch.setattr(backends.importlib, "import_module", no_libusb)
    monkeypatch.setattr(backends, "_installed", lambda name: True)
    info = {b.name: b for b in backends.ray_backends()}["open3d"]
    assert not info.available and info.installed
    assert info.state == "installed but unusable"
    assert (
        "libusb-1.0.so.0 is missing" in info.detail
        and "apt-get install libusb-1.0-0" in info.detail
    )
    backends_part = report().split("ray backends:", 1)[1]
    line = next(ln for ln in backends_part.splitlines() if ln.strip().startswith("open3d "))
    assert "installed but unusable" in line and "libusb" in line


def test_no_cache_recomputes_every_stage(tmp_path) -> None:
    """``lusee run --no-cache``: StageCache(reuse=False) runs a stage whose key is unchanged."""
    from lusee.study import StageCache

    calls = []

    def compute():
        calls.append(1)
        return {"value": 1.5}

    for reuse, expect in ((True, "ran"), (True, "cached"), (False, "ran")):
        with StageCache(tmp_path / "out", reuse=reuse) as cache:
            assert cache.run("x", "key-1", compute) == {"value": 1.5}
            assert cache.log[-1]["status"] == expect
    assert len(calls) == 2
    args = build_parser().parse_args(["run", "--no-cache"])
    assert args.no_cache and args.func is cli._cmd_run


_IMPORTED = __import__("time").perf_counter()


def test_totals_count_from_the_process_start() -> None:
    """The interpreter's start-up and the imports before this module count (issue 15)."""
    started = console.process_started()
    assert started < _IMPORTED  # the process started before this test module was imported
    assert cli._STARTED <= _IMPORTED
    assert abs(started - cli._STARTED) < 0.05  # one start, to the clock tick
