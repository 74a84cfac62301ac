"""Occluder attribution: geometric shares add up to the sunlight blocked, overlaps shared
by the stated rule, electrical cost per panel and string."""

from __future__ import annotations

import numpy as np
import pytest
from lusee_sim.shadow_loss import sunlight_lost_per_cell, sunlight_lost_shares

from lusee.chain import ModelChain
from lusee.scenario import load_scenario

#: Two days around the first 2026 sunrise, 2 h steps: small and quick.
WINDOW = {"time.start": "2026-01-10T12:00", "time.stop": "2026-01-12T12:00", "time.step": "2h"}


@pytest.fixture(scope="module")
def chain():
    return ModelChain(load_scenario(None).with_overrides(WINDOW))


def _weights(table, layout):
    """Unshaded sunlight per step and cell [Wh] (second route: the per-cell loss of a
    fully dark table is the incident energy)."""
    dark = table.replace(lit_fraction=np.zeros_like(table.lit_fraction))
    return sunlight_lost_per_cell(dark, layout)["incident_Wh"].to_numpy()


def test_disjoint_shadows_add_up_and_overlaps_are_shared_in_proportion(chain):
    table, layout = chain.shading, chain.layout
    n_t, n_c = table.lit_fraction.shape
    rng = np.random.default_rng(3)
    # two occluders whose shadows never overlap: each shades its own part of each cell
    a1 = rng.uniform(0.0, 0.5, (n_t, n_c))
    a2 = rng.uniform(0.0, 0.5, (n_t, n_c))
    one, two = table.replace(lit_fraction=1 - a1), table.replace(lit_fraction=1 - a2)
    both = table.replace(lit_fraction=1 - a1 - a2)
    cells = sunlight_lost_shares({"one": one, "two": two}, both, layout)
    by = cells.pivot(index="cell_id", columns="occluder", values="share_Wh")
    alone = cells.pivot(index="cell_id", columns="occluder", values="alone_Wh")
    ref = sunlight_lost_per_cell(both, layout).set_index("cell_id")["lost_Wh"]
    assert float(ref.sum()) > 1.0  # something is blocked
    assert np.allclose(by.sum(axis=1), ref.loc[by.index], rtol=0, atol=1e-9)
    assert np.allclose(by, alone, rtol=0, atol=1e-9)  # no overlap: share = alone
    # nested shadows: the second lies inside the first, so together they block a1
    nested = table.replace(lit_fraction=1 - a1)
    inner = table.replace(lit_fraction=1 - 0.5 * a1)
    cells = sunlight_lost_shares({"outer": nested, "inner": inner}, nested, layout)
    s = cells.pivot(index="cell_id", columns="occluder", values="share_Wh")
    lost = sunlight_lost_per_cell(nested, layout).set_index("cell_id")["lost_Wh"]
    assert np.allclose(s.sum(axis=1), lost.loc[s.index], rtol=0, atol=1e-9)
    # in proportion to what each blocks alone: 1 : 0.5 on every cell and step
    lit = lost.loc[s.index] > 0
    assert np.allclose(s["inner"][lit] / s["outer"][lit], 0.5, rtol=1e-12)


def test_attribution_of_the_real_parts(chain):
    cells = chain.occluder_shares()
    assert (cells["turntable_deg"] == chain.scenario["assembly.turntable_deg"]).all()
    per_cell = cells.groupby("cell_id")[["share_Wh", "combined_Wh", "alone_Wh"]].agg(
        {"share_Wh": "sum", "combined_Wh": "first", "alone_Wh": "sum"}
    )
    blocked = sunlight_lost_per_cell(chain.shading, chain.layout).set_index("cell_id")
    # the shares of all families add up to the sunlight blocked on each cell
    assert np.allclose(per_cell["share_Wh"], blocked.loc[per_cell.index, "lost_Wh"], atol=1e-9)
    # a union: the families alone block at least the whole, each share at most its own
    assert (per_cell["alone_Wh"] >= per_cell["combined_Wh"] - 1e-9).all()
    assert (cells["share_Wh"] <= cells["alone_Wh"] + 1e-9).all()
    # cells only one family shades: the geometry's union is that family's shadow
    shading = cells[cells["alone_Wh"] > 1e-9]
    single = shading.groupby("cell_id").filter(lambda g: len(g) == 1)
    assert len(single) > 0
    assert np.allclose(single["share_Wh"], single["alone_Wh"], rtol=0, atol=1e-9)
    assert np.allclose(single["combined_Wh"], single["alone_Wh"], rtol=0, atol=1e-9)


def test_attribution_by_group_matches_the_shadow_losses(chain):
    g = chain.occluder_attribution_by_group()
    losses = chain.shadow_losses()
    for level in ("panel", "string"):
        sub = g[g["level"] == level]
        sums = sub.groupby("group")["sunlight_share"].sum()
        for grp, blocked in losses["sunlight_blocked"][level].items():
            assert sums[grp] == pytest.approx(blocked, abs=1e-9)
        for grp, loss in losses["electrical_loss"][level].items():
            assert np.allclose(sub[sub["group"] == grp]["electrical_loss"], loss, atol=1e-12)
    whole = g[g["level"] == "all"].set_index("family")
    assert whole["sunlight_share"].sum() == pytest.approx(
        losses["sunlight_blocked"]["all"], abs=1e-9
    )
    # an east string only the monopole shades: the monopole alone costs all of its loss
    east = g[(g["level"] == "panel") & (g["group"] == "east")].set_index("family")
    assert east.loc["monopole", "sunlight_share"] == pytest.approx(
        losses["sunlight_blocked"]["panel"]["east"], abs=1e-12
    )
    assert east.loc["monopole", "electrical_alone"] == pytest.approx(
        losses["electrical_loss"]["panel"]["east"], abs=1e-9
    )
