"""Scenario schema, loading, validation errors and overrides."""

from __future__ import annotations

import tomllib

import pytest

from lusee.scenario import (
    SCHEMA,
    default_scenario,
    load_scenario,
    scenario_template,
    schema_markdown,
)
from lusee_geom.errors import InputError


def test_template_is_valid_toml_and_loads_to_the_defaults(tmp_path):
    text = scenario_template()
    tomllib.loads(text)
    path = tmp_path / "s.toml"
    path.write_text(text)
    loaded = load_scenario(path)
    assert dict(loaded.values) == dict(default_scenario().values)


def test_schema_reference_lists_every_key():
    md = schema_markdown()
    for key in SCHEMA:
        assert f"`{key.path}`" in md


@pytest.mark.parametrize(
    ("text", "field", "expected"),
    [
        ("[site]\nlat_deg = 95.0\n", "site.lat_deg", "[-90.0, 90.0]"),
        ("[site]\nlat_deg = 'south'\n", "site.lat_deg", "a number"),
        ("[site]\nlatitude = 1.0\n", "site.latitude", "unknown key"),
        ("[sight]\nlat_deg = 1.0\n", "sight", "unknown section"),
        ("[time]\nstep = '15 parsecs'\n", "time.step", "positive step"),
        ("[time]\nstart = 'yesterday'\n", "time.start", "ISO 8601"),
        (
            "[time]\nstart = '2026-02-01T00:00'\nstop = '2026-01-01T00:00'\n",
            "time.stop",
            "after the start",
        ),
        ("[layout]\ngenerator = 'spiral'\n", "layout.generator", "one of default"),
        ("[attitude]\nyaw_deg = true\n", "attitude.yaw_deg", "a number"),
        ("[pv.cell]\nvocV = 2.7\n", "pv.cell.vocV", "unknown key"),
        ("[pv.string]\nbypass_diodes = 'some'\n", "pv.string.bypass_diodes", "per-cell"),
        ("[pv]\ncell = 3\n", "pv.cell", "expected a table"),
    ],
)
def test_bad_values_name_file_field_and_expectation(tmp_path, text, field, expected):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(InputError) as info:
        load_scenario(path)
    msg = str(info.value)
    assert str(path) in msg
    assert field in msg
    assert expected in msg


def test_missing_and_malformed_files(tmp_path):
    with pytest.raises(InputError, match="not found"):
        load_scenario(tmp_path / "nope.toml")
    bad = tmp_path / "broken.toml"
    bad.write_text("[site\nlat_deg = 1")
    with pytest.raises(InputError, match="not valid TOML"):
        load_scenario(bad)


def test_overrides_take_precedence_and_are_validated(tmp_path):
    path = tmp_path / "s.toml"
    path.write_text("[attitude]\nyaw_deg = 5.0\n[layout]\nfile = 'cells.csv'\n")
    s = load_scenario(path)
    assert s["attitude.yaw_deg"] == 5.0
    assert s.resolve_path(s["layout.file"]) == tmp_path / "cells.csv"
    s2 = s.with_overrides({"attitude.yaw_deg": -3, "attitude.pitch_deg": None})
    assert s2["attitude.yaw_deg"] == -3.0
    assert s2["attitude.pitch_deg"] == 0.0
    with pytest.raises(InputError, match=r"attitude\.roll_deg"):
        s.with_overrides({"attitude.roll_deg": 400.0})


def test_docs_scenario_reference_is_generated_from_the_schema():
    from pathlib import Path

    doc = Path(__file__).resolve().parents[1] / "docs" / "scenario.md"
    assert doc.read_text() == schema_markdown(), (
        "regenerate: lusee scenario --schema > docs/scenario.md"
    )
