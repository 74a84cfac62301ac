"""lusee compare: layouts side by side, one colour scale, layouts without sides flagged."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from lusee.chain import ModelChain
from lusee.cli import main
from lusee.compare import NO_SIDES_FLAG, compare_layouts, part_footprints
from lusee.scenario import load_scenario

#: From before the first 2026 sunrise to a day after it, 2 h steps: small and quick.
WINDOW = {"time.start": "2026-01-10T12:00", "time.stop": "2026-01-12T12:00", "time.step": "2h"}


@pytest.fixture(scope="module")
def scenario():
    return load_scenario(None).with_overrides(WINDOW)


@pytest.fixture(scope="module")
def top_only(scenario, tmp_path_factory):
    lay = scenario.layout()
    path = tmp_path_factory.mktemp("compare") / "top_only.csv"
    lay.select(panel="top").to_csv(path)
    return path


@pytest.fixture(scope="module")
def result(scenario, top_only):
    return compare_layouts(scenario, ["border", str(top_only)])


def test_each_layout_is_its_own_chain_and_the_numbers_are_its_losses(scenario, result):
    chain = ModelChain(scenario)  # the default layout is the border top with the sides
    losses = chain.shadow_losses()
    t = result.table.set_index(["layout", "panel"])
    for p, v in losses["electrical_loss"]["panel"].items():
        assert t.loc[("border", p), "electrical_loss"] == pytest.approx(v, abs=1e-12)
        assert t.loc[("border", p), "sunlight_blocked"] == pytest.approx(
            losses["sunlight_blocked"]["panel"][p], abs=1e-12
        )
    energy = float(chain.power.total_power_W.sum() * chain.power.step_h)
    assert t.loc[("border", "all"), "energy_Wh"] == pytest.approx(energy, rel=1e-12)
    panels = t.loc["border"].drop(index="all")
    assert panels["energy_Wh"].sum() == pytest.approx(energy, rel=1e-9)
    # the East panel faces the sunrise: an hour after it it gives far more than the West
    assert t.loc[("border", "east"), "dawn_1h_W"] > 5 * t.loc[("border", "west"), "dawn_1h_W"]
    # the top cells of the top-only layout shade exactly as they do with the sides there
    assert t.loc[("top_only", "top"), "sunlight_blocked"] == pytest.approx(
        t.loc[("border", "top"), "sunlight_blocked"], abs=1e-12
    )


def test_a_layout_without_side_panels_is_flagged(result):
    assert result.flags == {"top_only": NO_SIDES_FLAG}
    whole = result.table[result.table["panel"] == "all"].set_index("layout")
    assert whole.loc["top_only", "flag"] == NO_SIDES_FLAG and whole.loc["border", "flag"] == ""
    assert "WARNING top_only" in result.text()


def test_worst_cell_of_each_string(result):
    for name, cells in result.cells.items():
        strings = result.strings[result.strings["layout"] == name].set_index("string_id")
        assert set(strings.index) == set(cells["string_id"])
        for sid, g in cells.groupby("string_id"):
            worst = strings.loc[sid]
            assert worst["worst_cell_sunlight_lost"] == pytest.approx(g["lost_fraction"].max())
            assert g.set_index("cell_id").loc[worst["worst_cell"], "lost_fraction"] == (
                g["lost_fraction"].max()
            )


def test_footprints_lie_on_the_panel_planes(scenario):
    lay = scenario.layout()
    feet = part_footprints(scenario.assembly(), lay)
    top = dict(feet["top"])
    # the monopoles and deployers stand above the top face; the enclosure is under it
    assert {"monopole_px", "deployer_px"} <= set(top) and "enclosure" not in top
    for p, polys in feet.items():
        n = lay.normal[lay.panel == p].mean(axis=0)
        c = lay.center_m[lay.panel == p].mean(axis=0)
        for _, ring in polys:
            assert np.abs((ring - c) @ (n / np.linalg.norm(n))).max() < 1e-9


def test_cli_compare_writes_table_strings_and_figure(tmp_path, top_only, capsys):
    rc = main(["compare", "border", str(top_only), "--start", WINDOW["time.start"],
               "--stop", WINDOW["time.stop"], "--step", "4h", "--out", str(tmp_path)])  # fmt: skip
    assert rc == 0
    out = capsys.readouterr().out
    assert "WARNING top_only" in out
    table = pd.read_csv(tmp_path / "compare.csv")
    assert set(table["layout"]) == {"border", "top_only"}
    assert (tmp_path / "compare.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert (tmp_path / "compare_strings.csv").is_file()
    rc = main(["compare", "no_such_layout", "--out", str(tmp_path)])
    assert rc == 2
    err = capsys.readouterr().err
    assert "LAYOUT" in err and "no_such_layout" in err and "border" in err
