"""The assumptions table: every value and model choice with its source, inputs hashed."""

from __future__ import annotations

import dataclasses
import hashlib

import pytest
from lusee_sim.battery import BatteryParameters

from lusee.scenario import load_scenario, schema_default


@pytest.fixture(scope="module")
def scenario():
    return load_scenario(None).with_overrides({"time.step": "2h"})


def test_assumptions_name_every_source(scenario, tmp_path):
    from lusee.assumptions import assumptions_table

    lay = scenario.layout()
    extra = tmp_path / "extra.csv"
    lay.to_csv(extra)
    sc = scenario.with_overrides({"report.layout_files": [str(extra)]})
    t = assumptions_table(sc).set_index("name")
    # a default read from its model, with the model's value
    row = t.loc["battery.capacity_Wh"]
    field = {f.name: f for f in dataclasses.fields(BatteryParameters)}["capacity_Wh"]
    assert row["origin"] == "lusee_sim.battery.BatteryParameters.capacity_Wh"
    assert float(row["value"]) == field.default == schema_default("battery.capacity_Wh")
    assert row["source"] == "default"
    assert t.loc["time.step", "source"] == "override" and t.loc["time.step", "value"] == "2h"
    # inputs with their content hashes, computed a second way
    assert t.loc[str(extra), "value"] == hashlib.sha256(extra.read_bytes()).hexdigest()
    assert t.loc[str(extra), "source"] == "report.layout_files"
    assert (t["category"] == "input:part").sum() == len(sc.assembly().parts)
    assert t.loc["lusee_geom.constants.SOLAR_CONSTANT_W_M2", "description"]
