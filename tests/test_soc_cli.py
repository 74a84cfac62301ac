"""``lusee soc --constant-loads``: the paper's constant-load answers, end to end."""

from __future__ import annotations

import json

import pandas as pd
import pytest

from lusee.cli import main


def test_constant_load_summary_matches_hand_arithmetic(capsys, tmp_path):
    out, summary = tmp_path / "soc.csv", tmp_path / "soc.json"
    code = main(["soc", "--constant-loads", "--step", "1h", "--out", str(out),
                 "--summary", str(summary)])  # fmt: skip
    assert code == 0
    s = json.loads(summary.read_text())
    night = 1.1 * (0.1 + 6 + 2 + 9.25 + 0.86)  # PDU, PFPS, DCB, spectrometer, preamps
    assert s["night_load_W"] == pytest.approx(night, rel=1e-12)
    assert s["battery_draw_W"] == pytest.approx(night / 0.95, rel=1e-12)
    assert s["usable_energy_Wh"] == pytest.approx(7160 * 0.7, rel=1e-12)
    assert s["runtime_h_to_min_soc"] == pytest.approx(7160 * 0.7 / (night / 0.95), rel=1e-12)
    assert 350 < s["night_length_h"] < 359 and s["night_length_source"] == "ephemeris"
    assert s["continuous_night_feasible"] is False
    assert 0 < s["recharge_h"] < 354
    series = pd.read_csv(out)
    assert {"time_utc", "soc", "pv_power_W", "load_W", "bus_voltage_V"} <= set(series.columns)
    assert series.soc.between(0, 1).all()
    curve = pd.read_csv(tmp_path / "soc.runtime.csv")
    assert curve.runtime_h.is_monotonic_decreasing
    text = capsys.readouterr().out
    assert "NOT possible" in text


def test_paper_night_override_and_bad_floor(capsys, tmp_path):
    out = tmp_path / "soc.csv"
    code = main(["soc", "--constant-loads", "--step", "2h", "--night-hours", "328",
                 "--min-soc", "0.08", "--out", str(out)])  # fmt: skip
    text = capsys.readouterr().out
    assert code == 0 and "328.0 h (given)" in text and "312.4 h" in text
    code = main(["soc", "--constant-loads", "--min-soc", "1.5", "--out", str(out)])
    assert code == 2 and "min_soc" in capsys.readouterr().err
