"""The model chain: each result computed once, entered mid-way, results that save themselves."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from lusee_sim.power import run_power

from lusee.chain import ModelChain
from lusee.params import pv_config
from lusee.scenario import load_scenario
from lusee_geom.errors import InputError
from lusee_geom.table_io import read_shading_table, write_shading_table

#: Two days around the first 2026 sunrise, 2 h steps: small and quick.
WINDOW = {"time.start": "2026-01-10T12:00", "time.stop": "2026-01-12T12:00", "time.step": "2h"}


@pytest.fixture(scope="module")
def scenario():
    return load_scenario(None).with_overrides(WINDOW)


def test_each_stage_runs_once(scenario, monkeypatch):
    import lusee_geom.shading
    import lusee_geom.sun

    calls = {"shade": 0, "sun": 0}
    shade, sun = lusee_geom.shading.compute_shading, lusee_geom.sun.sun_position

    def counted_shade(*a, **k):
        calls["shade"] += 1
        return shade(*a, **k)

    def counted_sun(*a, **k):
        calls["sun"] += 1
        return sun(*a, **k)

    monkeypatch.setattr(lusee_geom.shading, "compute_shading", counted_shade)
    monkeypatch.setattr(lusee_geom.sun, "sun_position", counted_sun)
    chain = ModelChain(scenario, use_cache=False)
    power = chain.power
    assert chain.power is power and chain.results.power is power
    chain.constant_loads(night_hours=354.0)
    _ = chain.pv_temperature_C, chain.shading, chain.sun
    assert calls == {"shade": 1, "sun": 1}  # the PV temperature reused the ephemeris sun
    assert chain.results.irradiance_W_m2 is power.irradiance_W_m2


def test_entering_at_the_shading_table_gives_the_same_power(scenario, tmp_path):
    whole = ModelChain(scenario)
    path = tmp_path / "t.parquet"
    write_shading_table(whole.shading, path)
    again = ModelChain.from_shading(scenario, read_shading_table(path))
    np.testing.assert_array_equal(again.power.total_power_W, whole.power.total_power_W)
    # ... and the standalone PV model (which runs the ephemeris itself) agrees too
    alone = run_power(whole.shading, whole.layout, pv_config(scenario), site=scenario.site())
    np.testing.assert_array_equal(alone.power_W, whole.power.power_W)


def test_entering_at_the_power(scenario):
    whole = ModelChain(scenario)
    from_power = ModelChain.from_power(scenario, whole.power)
    a = whole.constant_loads(night_hours=354.0)
    b = from_power.constant_loads(night_hours=354.0)
    pd.testing.assert_frame_equal(a.series, b.series)
    assert from_power.results.shading is None  # never shaded: it started at the power
    assert from_power.results.sun is not None  # day and night come from the sun


def test_pv_variants_and_the_unshaded_reference(scenario):
    chain = ModelChain(scenario)
    no_bypass = chain.with_pv({"pv.string.bypass_diodes": "none"})
    assert no_bypass.results.shading is chain.shading  # same sun and shading
    e = chain.power.energy_Wh()["total"]
    assert no_bypass.power.energy_Wh()["total"] < e
    full = chain.unshaded()
    assert np.all(full.shading.lit_fraction == 1.0)
    assert full.power.energy_Wh()["total"] > e
    with pytest.raises(InputError, match="pv"):
        chain.with_pv({"battery.capacity_Wh": 1.0})


def test_results_save_themselves(scenario, tmp_path):
    chain = ModelChain(scenario)
    chain.constant_loads(night_hours=354.0)
    files = chain.results.save(tmp_path, "day")
    names = sorted(p.name for group in files.values() for p in group.values())
    assert names == [
        "day.power.cells.parquet",
        "day.power.panels.parquet",
        "day.power.parquet",
        "day.shading.parquet",
        "day.soc.parquet",
        "day.soc.runtime.parquet",
    ]
    panels = pd.read_parquet(tmp_path / "day.power.panels.parquet")
    np.testing.assert_array_equal(panels["power_total_W"], chain.power.total_power_W)


def test_run_through_and_bad_stage(scenario):
    chain = ModelChain(scenario)
    res = chain.run("power")
    assert res.shading is not None and res.power is not None and res.conops is None
    with pytest.raises(InputError, match="through"):
        chain.run("everything")


def test_temperature_models(scenario):
    panel = ModelChain(scenario)
    regolith = ModelChain(scenario.with_overrides({"pv.temperature_model": "regolith"}))
    t_panel, t_reg = panel.pv_temperature_C, regolith.pv_temperature_C
    assert t_reg.ndim == 1 and t_panel.shape == (panel.shading.n_steps, panel.layout.n_cells)
    day = panel.shading.disk_fraction > 0
    east = np.asarray(panel.layout.panel) == "east"
    # a sun-facing panel in vacuum is far warmer at dawn than the regolith around it
    first = np.flatnonzero(day)[1]
    assert t_panel[first, east].mean() > t_reg[first] + 100.0


def test_shadow_losses_electrical_against_sunlight(scenario):
    chain = ModelChain(scenario)
    losses = chain.shadow_losses()
    e, s = losses["electrical_loss"], losses["sunlight_blocked"]
    # with a bypass diode per cell a partly shaded cell costs its whole share: the
    # electrical loss of the top panel exceeds the sunlight its shadows block
    assert e["panel"]["top"] > s["panel"]["top"] > 0
    # the total is the energy-weighted mean of the strings (one reference energy)
    e0 = chain.unshaded().power
    w = e0.power_W.sum(axis=0)
    by_string = np.array([e["string"][k] for k in np.asarray(e0.string_id)])
    assert e["all"] == pytest.approx(float((by_string * w).sum() / w.sum()), rel=1e-12)
    # no shadow, no loss: the unshaded chain against itself
    full = chain.unshaded()
    from lusee_sim.shadow_loss import electrical_loss_fraction

    assert electrical_loss_fraction(full.power, full.power, "all")["all"] == 0.0


def test_occluder_attribution_invariants(scenario):
    chain = ModelChain(scenario.with_overrides({"pv.temperature_model": "regolith"}))
    f = chain.occluder_attribution().set_index("family")
    total = chain.shadow_losses()
    assert f.loc["all", "electrical_alone"] == pytest.approx(
        total["electrical_loss"]["all"], abs=1e-12
    )
    assert f.loc["all", "sunlight_alone"] == pytest.approx(
        total["sunlight_blocked"]["all"], abs=1e-12
    )
    fams = f.drop(index=["all", "overlap"])
    # sunlight is a union of shadows: a family blocks at least as much alone as it adds
    # to the others, the shares alone cover the total, and the margins fall short of it
    assert (fams["sunlight_marginal"] <= fams["sunlight_alone"] + 1e-12).all()
    assert fams["sunlight_alone"].sum() >= f.loc["all", "sunlight_alone"] - 1e-12
    assert fams["sunlight_marginal"].sum() <= f.loc["all", "sunlight_alone"] + 1e-12
    # the enclosure casts no shadow on the cells that sit on it
    assert fams.loc["enclosure", "sunlight_alone"] == 0.0
    assert fams.loc["enclosure", "electrical_alone"] == pytest.approx(0.0, abs=1e-12)
    # the monopoles, over one top cell of two strings all day, cost the most
    assert fams.index[0] == "monopole"
    assert f.loc["overlap", "electrical_marginal"] == pytest.approx(
        f.loc["all", "electrical_alone"] - fams["electrical_marginal"].sum(), abs=1e-12
    )
