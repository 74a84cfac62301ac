"""The example notebooks: committed clean, reproducible from their generator, and they run.

Each notebook is executed once per session in a fresh ``python3`` kernel (cwd a
temporary directory, ``LUSEE_NOTEBOOK_FAST=1`` for a coarse time step, the
session's private ``LUSEE_CACHE_DIR`` inherited). A probe cell appended to
the executed copy reports the notebook's own variables as JSON, so the tests
can check both what the notebook printed and the values behind it.
"""

from __future__ import annotations

import base64
import json
import os
import re
import shutil
import struct
import subprocess
import sys
from pathlib import Path

import nbformat
import pytest
from nbclient import NotebookClient

REPO = Path(__file__).resolve().parents[1]
NOTEBOOKS = REPO / "notebooks"
GENERATOR = NOTEBOOKS / "make_notebooks.py"
NB01 = "01_shadows_and_layouts.ipynb"
NB02 = "02_power_soc_conops.ipynb"
FAST_STEP = "1h"  # the settings cells' step under LUSEE_NOTEBOOK_FAST
CELL_TIMEOUT_S = 300
PROBE_MARK = "@@probe@@"
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"

_COMMON_PROBE = """
import json as _json
import os as _os

import lusee_geom as _lusee_geom

_probe = {
    "step": STEP,
    "fig_dir": str(FIG_DIR),
    "cwd": _os.getcwd(),
    "cache_dir": _os.environ.get("LUSEE_CACHE_DIR"),
    "package": _lusee_geom.__file__,
}
"""

PROBES = {
    NB01: """
_probe.update(
    loss=loss,
    geometry_valid=geometry["layout"]["valid"],
    n_cells={name: lay.n_cells for name, lay in layouts.items()},
)
""",
    NB02: """
_probe.update(
    day_energy_Wh=[float(x) for x in days["energy_total_Wh"]],
    simple_day_energy_Wh=[float(x) for x in simple_days["energy_total_Wh"]],
    peak_W=float(power.total_power_W.max()),
    constant={k: constant.summary[k] for k in (
        "night_length_h", "battery_draw_W", "runtime_h_to_min_soc",
        "continuous_night_feasible", "usable_energy_Wh")},
    soc_floor=scenario["conops.soc_floor"],
    plan=result.summary["plan"],
    edited_plan=edited_result.summary["plan"],
    dawn_soc=result.summary["dawn_soc"],
    phases=result.phases["phase"].tolist(),
    safe_mode_entries=result.summary["safe_mode_entries"],
    n_switches=len(result.switches),
    science_W={name: row["Science bus load [W]"] for name, row in rows.items()},
    spectrometer_W=[scenario["loads.component_power_W"].get("spectrometer", 9.25),
                    SPECTROMETER_W],
    margin=scenario["loads.margin"],
)
""",
}


def _execute(name: str, tmp_path_factory) -> tuple[nbformat.NotebookNode, dict, Path]:
    assert "LUSEE_CACHE_DIR" in os.environ, "tests/conftest.py sets a private result cache"
    nb = nbformat.read(NOTEBOOKS / name, as_version=4)
    probe = _COMMON_PROBE + PROBES[name] + f'print("{PROBE_MARK}" + _json.dumps(_probe))\n'
    nb.cells.append(nbformat.v4.new_code_cell(probe, id="test-probe"))
    cwd = tmp_path_factory.mktemp(name.split("_", 1)[0])
    client = NotebookClient(
        nb,
        kernel_name="python3",
        timeout=CELL_TIMEOUT_S,
        startup_timeout=120,
        resources={"metadata": {"path": str(cwd)}},
    )
    client.execute(env={**os.environ, "LUSEE_NOTEBOOK_FAST": "1"})  # raises on a failing cell
    out = _stdout(nb.cells[-1])
    assert PROBE_MARK in out, out
    values = json.loads(out.split(PROBE_MARK, 1)[1])
    nb.cells.pop()  # the probe is not part of the notebook's own outputs
    return nb, values, cwd


@pytest.fixture(scope="module")
def nb01(tmp_path_factory):
    nb, values, cwd = _execute(NB01, tmp_path_factory)
    yield nb, values, cwd
    shutil.rmtree(values["fig_dir"], ignore_errors=True)


@pytest.fixture(scope="module")
def nb02(tmp_path_factory):
    nb, values, cwd = _execute(NB02, tmp_path_factory)
    yield nb, values, cwd
    shutil.rmtree(values["fig_dir"], ignore_errors=True)


def _stdout(cell) -> str:
    return "".join(o.get("text", "") for o in cell.get("outputs", []) if o.get("name") == "stdout")


def _all_stdout(nb) -> str:
    return "\n".join(_stdout(c) for c in nb.cells if c.cell_type == "code")


def _pngs(nb) -> list[bytes]:
    return [
        base64.b64decode(o["data"]["image/png"])
        for c in nb.cells
        if c.cell_type == "code"
        for o in c.outputs
        if o.output_type == "display_data" and "image/png" in o.get("data", {})
    ]


def _check_ran_cleanly(nb, values: dict, cwd: Path, n_png: int) -> None:
    """Every code cell ran without an error, in fast mode, in the right place and cache."""
    for i, cell in enumerate(nb.cells):
        if cell.cell_type != "code":
            continue
        assert cell.execution_count is not None, f"cell {i} did not run"
        errors = [o for o in cell.outputs if o.output_type == "error"]
        assert not errors, f"cell {i}: {errors}"
        stderr = "".join(o.get("text", "") for o in cell.outputs if o.get("name") == "stderr")
        assert "Traceback" not in stderr, f"cell {i}: {stderr}"
    assert values["step"] == FAST_STEP  # the settings cell saw LUSEE_NOTEBOOK_FAST
    assert Path(values["cwd"]).resolve() == cwd.resolve()
    assert values["cache_dir"] == os.environ["LUSEE_CACHE_DIR"]  # the kernel inherited it
    assert Path(values["package"]).resolve().is_relative_to(REPO)  # this checkout, not another
    fig_dir = Path(values["fig_dir"]).resolve()
    assert not fig_dir.is_relative_to(REPO) and not fig_dir.is_relative_to(cwd.resolve())
    assert list(cwd.iterdir()) == []  # nothing written to the working directory
    pngs = _pngs(nb)
    assert len(pngs) == n_png
    assert len(list(fig_dir.glob("*.png"))) == n_png
    for png in pngs:
        assert png.startswith(PNG_SIGNATURE)
        width, height = struct.unpack(">II", png[16:24])  # IHDR
        assert width >= 600 and height >= 300, (width, height)


# --- 01: shadows and layouts --------------------------------------------------------------


def test_shadows_notebook_runs_and_shows_figures(nb01):
    nb, values, cwd = nb01
    # the sun track and one shading map per layout
    _check_ran_cleanly(nb, values, cwd, n_png=3)
    text = _all_stdout(nb)
    assert "validation: layout valid" in text and values["geometry_valid"] is True
    assert "sunrise" in text and "sunset" in text
    assert values["n_cells"] == {"border": 104, "stripes": 104}


def test_shadows_notebook_shadow_losses_are_physical(nb01):
    nb, values, _ = nb01
    text = _all_stdout(nb)
    loss = values["loss"]
    assert set(loss) == {"border", "stripes"}
    for layout, per_panel in loss.items():
        assert set(per_panel) == {"top", "east", "west"}
        # the printed line is the value behind it, and the top loss is a few per cent
        printed = re.search(rf"^{layout}\s+top ([0-9.]+)%", text, re.MULTILINE)
        assert printed, text
        assert float(printed.group(1)) == pytest.approx(100 * per_panel["top"], abs=0.006)
        assert 0.0 < per_panel["top"] < 0.20
        for side in ("east", "west"):
            assert 0.0 <= per_panel[side] < 0.20
    # only the top layout changes: the side panels see the same shadows
    for side in ("east", "west"):
        assert loss["border"][side] == pytest.approx(loss["stripes"][side], abs=1e-12)


# --- 02: power, SOC and ConOps ------------------------------------------------------------


def test_power_notebook_runs_and_shows_figures(nb02):
    nb, values, cwd = nb02
    # panel power, constant-load runtime and SOC, ConOps
    _check_ran_cleanly(nb, values, cwd, n_png=4)
    text = _all_stdout(nb)
    assert "continuous night science possible: False" in text
    assert values["phases"] == ["day", "night"]
    assert values["n_switches"] > 0


def test_power_notebook_energy_and_battery_are_physical(nb02):
    nb, values, _ = nb02
    text = _all_stdout(nb)
    (energy_Wh,) = values["day_energy_Wh"]  # the default window holds one lunar day
    printed = re.search(r"lunar day from .*?: ([0-9.]+) kWh", text)
    assert printed, text
    assert float(printed.group(1)) == pytest.approx(energy_Wh / 1e3, abs=0.006)
    assert 20e3 < energy_Wh < 40e3  # 0.63 m2 of PV over a 354 h lunar day
    assert values["simple_day_energy_Wh"][0] > energy_Wh  # no string mismatch in the simple one
    assert 50.0 < values["peak_W"] < 150.0
    c = values["constant"]
    assert 300.0 < c["night_length_h"] < 400.0
    assert 15.0 < c["battery_draw_W"] < 30.0
    assert 0.0 < c["runtime_h_to_min_soc"] < c["night_length_h"]
    assert c["continuous_night_feasible"] is False
    assert c["usable_energy_Wh"] == pytest.approx(0.7 * 7160.0)


def test_power_notebook_planner_reacts_to_an_edited_mode_power(nb02):
    nb, values, _ = nb02
    text = _all_stdout(nb)
    duty = {name: plan["night_duty"] for name, plan in
            (("default", values["plan"]), ("edited", values["edited_plan"]))}  # fmt: skip
    printed = [float(x) / 100 for x in re.findall(r"planner's night duty ([0-9.]+)%", text)]
    assert printed == pytest.approx([duty["default"], duty["edited"]], abs=6e-4)
    for d in duty.values():
        assert 0.0 < d < 1.0
    # a hungrier spectrometer: Science costs (1 + margin) x the extra watts at the bus (the
    # edited key is merged over the defaults), so less of the night is Science
    default_W, edited_W = values["science_W"].values()
    old_W, new_W = values["spectrometer_W"]
    assert new_W > old_W
    assert edited_W - default_W == pytest.approx((1 + values["margin"]) * (new_W - old_W))
    assert duty["edited"] < duty["default"]
    # the run lands the night above the ConOps floor without a safe mode
    assert all(values["soc_floor"] <= soc <= 1.0 for soc in values["dawn_soc"])
    assert values["safe_mode_entries"] == 0


# --- the committed files ----------------------------------------------------------------


def _committed() -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(NOTEBOOKS.glob("*.ipynb"))}


def test_committed_notebooks_are_clean():
    committed = _committed()
    assert set(committed) >= {NB01, NB02}
    for name, raw in committed.items():
        nb = nbformat.reads(raw.decode("utf-8"), as_version=4)
        nbformat.validate(nb)
        assert nb.metadata.kernelspec.name == "python3", name
        code = [c for c in nb.cells if c.cell_type == "code"]
        for cell in code:
            assert cell.outputs == [], f"{name}: a cell has outputs"
            assert cell.execution_count is None, f"{name}: a cell has an execution count"
        assert nb.cells[0].cell_type == "markdown" and nb.cells[0].source.startswith("# ")
        settings = code[0].source
        assert "LUSEE_NOTEBOOK_FAST" in settings and re.search(r"^STEP = ", settings, re.M)
        assert "tempfile" in settings  # figures go to a temporary directory


def test_generator_reproduces_the_committed_notebooks(tmp_path):
    subprocess.run([sys.executable, str(GENERATOR), str(tmp_path)], check=True,
                   capture_output=True, timeout=120)  # fmt: skip
    generated = {p.name: p.read_bytes() for p in sorted(tmp_path.glob("*.ipynb"))}
    committed = _committed()
    assert sorted(generated) == sorted(committed), "notebooks not written by make_notebooks.py"
    for name, raw in generated.items():
        assert committed[name] == raw, (
            f"notebooks/{name} differs from what notebooks/make_notebooks.py writes: "
            "edit the generator and rerun it"
        )
