"""The string-wiring optimiser (lusee_sim.wiring): fast evaluator, planted optimum, CSV,
invariance."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from lusee_sim.cell import CellParameters
from lusee_sim.power import PVConfig, run_power
from lusee_sim.string import string_mpp
from lusee_sim.wiring import WiringOptions, fast_string_power_W, optimise_wiring

from lusee_geom.errors import InputError
from lusee_geom.layout import Layout, read_layout
from lusee_geom.tables import ShadingTable

#: The optimiser's energy is each string's MPP (no converter window).
MPP_ONLY = PVConfig(converter_window=False)

CELL = CellParameters().scaled_to_area(0.006)

# 3 groups of 4 cells; group k is shaded (lit 0.3) in steps 4k..4k+3 only, and every
# cell is lit in steps 12..15. The drawn wiring scrambles the groups.
GROUPS = [[0, 1, 2, 3], [4, 5, 6, 7], [8, 9, 10, 11]]
SCRAMBLED = [[0, 4, 8, 1], [5, 9, 2, 6], [10, 3, 7, 11]]
N_T = 16


def grid_layout(strings: list[list[int]], order: np.ndarray | None = None) -> Layout:
    """12 cells of 80 x 75 mm on a plane facing +z; string ``s<k>`` holds ``strings[k]``."""
    n = 12
    sid = np.empty(n, dtype=object)
    for k, members in enumerate(strings):
        sid[members] = f"s{k + 1}"
    centre = np.array([[0.1 * (i % 4), 0.1 * (i // 4), 0.0] for i in range(n)])
    rows = np.arange(n) if order is None else np.asarray(order)
    return Layout(
        [f"c{i:02d}" for i in rows],
        sid[rows].astype(str),
        ["top"] * n,
        centre[rows],
        np.tile([1.0, 0.0, 0.0], (n, 1)),
        np.tile([0.0, 1.0, 0.0], (n, 1)),
        np.full(n, 0.08),
        np.full(n, 0.075),
    )


def planted_table(layout: Layout) -> ShadingTable:
    lit = np.ones((N_T, 12))
    for k, members in enumerate(GROUPS):
        lit[4 * k : 4 * k + 4, members] = 0.3
    pos = [int(c[1:]) for c in layout.cell_id]
    return ShadingTable(
        index_name="step",
        index=np.arange(N_T, dtype=np.int64),
        cell_id=np.asarray(layout.cell_id),
        panel=np.asarray(layout.panel),
        string_id=np.asarray(layout.string_id),
        lit_fraction=lit[:, pos],
        cos_incidence=np.ones((N_T, 12)),
        disk_fraction=np.ones(N_T),
        sun_az_deg=np.zeros(N_T),
        sun_el_deg=np.full(N_T, 90.0),
        distance_au=np.ones(N_T),
    )


def temperature(layout: Layout) -> np.ndarray:
    """(n_t, n_cells) [C], a little different per cell, in the layout's order."""
    pos = np.array([int(c[1:]) for c in layout.cell_id])
    return 20.0 + 0.5 * pos[None, :] + np.arange(N_T)[:, None] * 0.1


OPTIONS = WiringOptions(search_stride=1, n_random_starts=2, n_anneal=1, anneal_moves=300)


def groups_of(result) -> set[frozenset[str]]:
    return {frozenset(v) for v in result.strings.values()}


# --------------------------------------------------------------------------- evaluator


def test_fast_evaluator_matches_string_mpp_random_and_shaded():
    rng = np.random.default_rng(7)
    n_t, n = 40, 13
    g = rng.uniform(50.0, 1361.0, (n_t, n))
    t = rng.uniform(-60.0, 90.0, (n_t, n))
    shaded = np.full((n_t, n), 1300.0)
    for k in range(n_t):  # 0 to 4 cells partly shaded, to 2 to 90 % of the light
        idx = rng.choice(n, k % 5, replace=False)
        shaded[k, idx] *= rng.uniform(0.02, 0.9, idx.size)
    for irr, temp in ((g, t), (shaded, np.full((n_t, n), 40.0))):
        fast = fast_string_power_W(CELL, irr, temp)
        ref = string_mpp(CELL, irr, temp).power_W
        # the grid search never beats the global MPP (beyond round-off) ...
        assert np.all(fast <= ref * (1 + 1e-6) + 1e-9)
        # ... and falls short of it by under 1 % of a step's power, 0.1 % in energy
        assert np.all(fast >= ref * (1 - 1e-2))
        assert fast.sum() >= ref.sum() * (1 - 1e-3)


def test_fast_evaluator_dark_and_bad_input():
    assert np.all(fast_string_power_W(CELL, np.zeros((3, 4)), 20.0) == 0.0)
    with pytest.raises(InputError, match="n_t, n_cells"):
        fast_string_power_W(CELL, np.ones(4), 20.0)
    with pytest.raises(InputError, match="broadcast"):
        fast_string_power_W(CELL, np.ones((3, 4)), np.ones(5))


# --------------------------------------------------------------------------- optimiser


def test_recovers_planted_optimum():
    drawn = grid_layout(SCRAMBLED)
    table = planted_table(drawn)
    res = optimise_wiring(table, drawn, temperature_C=temperature(drawn), options=OPTIONS)
    assert groups_of(res) == {frozenset(f"c{i:02d}" for i in g) for g in GROUPS}
    planted = grid_layout(GROUPS)
    e_planted = run_power(
        planted_table(planted), planted, MPP_ONLY, temperature_C=temperature(planted)
    )
    assert res.energy_Wh == pytest.approx(e_planted.energy_Wh()["total"], rel=1e-9)
    assert res.energy_Wh > res.energy_drawn_Wh * 1.05
    assert res.gain_Wh == pytest.approx(res.energy_Wh - res.energy_drawn_Wh)
    assert res.energy_Wh <= res.upper_bound_Wh
    # every start finds it; without bypass diodes no wiring does better
    assert res.n_starts_at_best == len(res.starts)
    assert res.energy_no_bypass_Wh["optimised"] <= res.energy_Wh
    assert res.energy_no_bypass_Wh["drawn"] <= res.energy_drawn_Wh
    assert abs(res.evaluator_error) < 1e-3
    assert {s["name"] for s in res.starts} >= {"drawn", "by energy", "anneal 1"}
    # the per-step rewiring reference is at least the static optimum here
    assert res.per_step_sorted_Wh >= res.energy_Wh * (1 - 1e-9)


def test_written_csv_reads_back_and_runs_to_the_reported_energy(tmp_path):
    drawn = grid_layout(SCRAMBLED)
    table = planted_table(drawn)
    temp = temperature(drawn)
    res = optimise_wiring(table, drawn, temperature_C=temp, options=OPTIONS)
    path = res.to_csv(tmp_path / "wired.csv")
    back = read_layout(path)
    assert back.cell_id.tolist() == drawn.cell_id.tolist()
    assert dict(back.strings.items()).keys() == res.strings.keys()
    for sid, cells in res.strings.items():
        assert tuple(back.cell_id[back.strings[sid]]) == cells
    power = run_power(res.rewired_table(table), back, MPP_ONLY, temperature_C=temp)
    assert power.energy_Wh()["total"] == pytest.approx(res.energy_Wh, rel=1e-9)
    before = run_power(table, drawn, MPP_ONLY, temperature_C=temp)
    assert before.energy_Wh()["total"] == pytest.approx(res.energy_drawn_Wh, rel=1e-9)


def test_invariant_to_permuting_the_cells():
    drawn = grid_layout(SCRAMBLED)
    res = optimise_wiring(
        planted_table(drawn), drawn, temperature_C=temperature(drawn), options=OPTIONS
    )
    perm = np.random.default_rng(3).permutation(12)
    shuffled = grid_layout(SCRAMBLED, order=perm)
    res2 = optimise_wiring(
        planted_table(shuffled), shuffled, temperature_C=temperature(shuffled), options=OPTIONS
    )
    assert groups_of(res2) == groups_of(res)
    assert res2.energy_Wh == pytest.approx(res.energy_Wh, rel=1e-9)
    assert res2.energy_drawn_Wh == pytest.approx(res.energy_drawn_Wh, rel=1e-9)


def test_choice_of_shapes_and_subset():
    drawn = grid_layout(SCRAMBLED)
    table = planted_table(drawn)
    opts = WiringOptions(search_stride=1, n_random_starts=1, n_anneal=0, shapes=[(3, 4), (2, 6)])
    res = optimise_wiring(table, drawn, temperature_C=temperature(drawn), options=opts)
    assert res.shape == (3, 4)  # the planted groups beat any 2 x 6
    assert {tuple(s["shape"]) for s in res.starts} == {(3, 4), (2, 6)}
    sub = [f"c{i:02d}" for i in SCRAMBLED[0] + SCRAMBLED[1]]
    res_sub = optimise_wiring(
        table, drawn, temperature_C=temperature(drawn), cells=sub, options=OPTIONS
    )
    assert sorted(res_sub.cell_id.tolist()) == sorted(sub)
    assert res_sub.layout.string_id[drawn.strings["s3"]].tolist() == ["s3"] * 4


def test_bad_input():
    drawn = grid_layout(SCRAMBLED)
    table = planted_table(drawn)
    kw = {"temperature_C": temperature(drawn)}
    with pytest.raises(InputError, match="no panel"):
        optimise_wiring(table, drawn, panel="side", **kw)
    with pytest.raises(InputError, match="inside and outside"):
        optimise_wiring(table, drawn, cells=["c00", "c04"], **kw)
    with pytest.raises(InputError, match="does not wire"):
        optimise_wiring(table, drawn, options=WiringOptions(shapes=[(5, 2)]), **kw)
    with pytest.raises(InputError, match="electrical"):
        optimise_wiring(table, drawn, PVConfig(model="simple"), **kw)
    with pytest.raises(InputError, match="search_stride"):
        WiringOptions(search_stride=0)
    with pytest.raises(InputError, match="min_gap"):
        WiringOptions(min_gap=0.07)


def test_lusee_wiring_command_writes_a_layout_that_reproduces_its_energy(tmp_path):
    import json
    import subprocess
    import sys

    from lusee_sim.power import run_power

    from lusee.chain import ModelChain
    from lusee.scenario import load_scenario
    from lusee_geom.layout import read_layout

    window = ["--start", "2026-01-10T18:00", "--stop", "2026-01-12T06:00", "--step", "3h"]
    out, summary = tmp_path / "w.csv", tmp_path / "w.json"
    done = subprocess.run(
        [sys.executable, "-m", "lusee", "wiring", *window, "--out", str(out),
         "--summary", str(summary)],
        capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr[-2000:]
    s = json.loads(summary.read_text())
    assert s["energy_Wh"] >= s["energy_drawn_Wh"] - 1e-9
    assert s["energy_Wh"] <= s["upper_bound_Wh"] + 1e-9
    wired = read_layout(out)
    sc = load_scenario(None).with_overrides(
        {"time.start": "2026-01-10T18:00", "time.stop": "2026-01-12T06:00", "time.step": "3h"}
    )
    chain = ModelChain(sc)
    table = chain.shading.replace(string_id=np.asarray(wired.string_id))
    top = np.asarray(wired.panel) == "top"
    config = dataclasses.replace(chain.pv_config, converter_window=False)  # wiring: MPP energy
    power = run_power(table, wired, config, temperature_C=chain.pv_temperature_C)
    sel = np.isin(power.string_panel, ["top"])
    e_top = float(power.power_W[:, sel].sum() * power.step_h)
    assert top.sum() == 52
    assert e_top == pytest.approx(s["energy_Wh"], rel=1e-7)
