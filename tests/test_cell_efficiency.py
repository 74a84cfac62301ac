"""Efficiency against temperature and irradiance: the table, its CSV, the cold saturation."""

from __future__ import annotations

import numpy as np
import pytest
from lusee_sim.cell import fit_single_diode
from lusee_sim.efficiency import (
    INTENSITY_FACTOR,
    INTENSITY_IRRADIANCE_W_M2,
    EfficiencyTable,
    SingleDiodeCorrection,
    cold_saturating_temperature_factor,
    default_efficiency_table,
)
from lusee_sim.string import cell_mpp

from lusee_geom.errors import InputError

TAB = default_efficiency_table()


def test_cold_gain_is_1_25_at_minus_150_and_flat_below_minus_170():
    rel = TAB.relative
    assert rel(-150.0) == pytest.approx(1.25, abs=1e-12)
    flat = rel([-170.0, -180.0, -200.0, -260.0])
    np.testing.assert_allclose(flat, flat[0], rtol=0, atol=1e-12)
    # the linear coefficient would give 1.41 at -150 C
    assert 1 + 0.0023 * 178 == pytest.approx(1.4094)
    f = cold_saturating_temperature_factor
    slope = (f(-170.0 + 1e-4) - f(-170.0)) / 1e-4
    assert abs(slope) < 1e-6


def test_follows_the_datasheet_coefficient_near_28C():
    f = cold_saturating_temperature_factor
    t = np.array([10.0, 28.0, 40.0, 80.0, 150.0])
    np.testing.assert_allclose(f(t), 1 - 0.0023 * (t - 28.0), rtol=0, atol=1e-12)
    # slope continuous through the knee (+6.34 C)
    d = 1e-5
    for t0 in (6.3403, 6.3404, -50.0, -100.0):
        left, right = (f(t0) - f(t0 - d)) / d, (f(t0 + d) - f(t0)) / d
        assert left == pytest.approx(right, abs=1e-6)
    assert TAB.at(28.0) == pytest.approx(0.2950, abs=1e-12)


def test_exact_at_nodes_bilinear_between_and_clamped_outside():
    t, g, eff = TAB.temperature_C, TAB.irradiance_W_m2, TAB.efficiency
    tt, gg = np.meshgrid(t, g, indexing="ij")
    np.testing.assert_allclose(TAB.at(tt, gg), eff, rtol=0, atol=1e-15)
    # centre of a cell = mean of its corners
    tm, gm = 0.5 * (t[3] + t[4]), 0.5 * (g[2] + g[3])
    assert TAB.at(tm, gm) == pytest.approx(eff[3:5, 2:4].mean(), abs=1e-15)
    # clamped, not extrapolated
    assert TAB.at(-273.0, 1361.0) == TAB.at(t[0], 1361.0)
    assert TAB.at(190.0, 1361.0) == TAB.at(t[-1], 1361.0)
    assert TAB.at(28.0, 1.0) == TAB.at(28.0, g[0])
    assert TAB.at(28.0, 5000.0) == TAB.at(28.0, g[-1])
    assert TAB.at(np.zeros((4, 3)), np.full((4, 3), 500.0)).shape == (4, 3)


def test_monotone_in_temperature_and_irradiance():
    t = np.linspace(-260, 190, 901)
    for g in (13.61, 100.0, 1361.0, 1500.0):
        assert np.all(np.diff(TAB.at(t, g)) <= 1e-15)
    g = np.linspace(0, 1600, 801)
    for temp in (-180.0, 28.0, 120.0):
        assert np.all(np.diff(TAB.at(temp, g)) >= -1e-15)


def test_intensity_factor_is_the_single_diode_models():
    sdp = fit_single_diode()
    g = np.array(INTENSITY_IRRADIANCE_W_M2)
    p = cell_mpp(sdp, g, 28.0)[2]
    rel = (p / g) / (p[g == 1361.0] / 1361.0)
    np.testing.assert_allclose(INTENSITY_FACTOR, rel, rtol=0, atol=2e-5)
    assert 0.92 < TAB.relative(28.0, 136.1) < 0.95  # modest loss at 0.1 sun


def test_csv_round_trip(tmp_path):
    path = TAB.to_csv(tmp_path / "eff.csv")
    back = EfficiencyTable.from_csv(path)
    np.testing.assert_array_equal(back.temperature_C, TAB.temperature_C)
    np.testing.assert_array_equal(back.irradiance_W_m2, TAB.irradiance_W_m2)
    np.testing.assert_array_equal(back.efficiency, TAB.efficiency)
    assert back.eol_fraction == TAB.eol_fraction == 0.88
    assert back.source == str(path)


def test_relative_csv_and_single_column(tmp_path):
    p = tmp_path / "rel.csv"
    p.write_text("# vendor relative data\n\ntemperature_C,1361\n-150,1.25\n28,1.0\n100,0.83\n")
    tab = EfficiencyTable.from_csv(p, quantity="relative", reference_efficiency=0.3)
    np.testing.assert_allclose(tab.efficiency[:, 0], [0.375, 0.3, 0.249])
    assert tab.relative(-150.0, 10.0) == pytest.approx(1.25)
    assert tab.thermal_factor(-150.0) == pytest.approx(1.25)
    assert TAB.thermal_factor(-150.0) == pytest.approx(1.25)
    assert TAB.thermal_factor(-150.0, "eol") == pytest.approx(1.25)
    assert TAB.at(-150.0, 1361.0, "eol") == pytest.approx(0.88 * TAB.at(-150.0, 1361.0))


@pytest.mark.parametrize(
    ("text", "where", "expected"),
    [
        ("temp,1361\n0,0.3\n28,0.29\n", "line 1, column 1", "temperature_C"),
        ("temperature_C,1361,abc\n0,0.3,0.3\n28,0.29,0.29\n", "line 1, column 3", "irradiance"),
        ("temperature_C,1361,100\n0,0.3,0.3\n28,0.29,0.29\n", "line 1, column 3", "above"),
        ("temperature_C,100,1361\n0,0.3,0.3\n28,0.29\n", "line 3", "expected 3"),
        ("temperature_C,100,1361\n28,0.3,0.3\n0,0.29,0.29\n", "line 3, column 1", "above"),
        ("temperature_C,100,1361\n0,0.3,1.3\n28,0.29,0.29\n", "line 2, column 3", "(0, 1)"),
        ("temperature_C,100,1361\n0,0.3,x\n28,0.29,0.29\n", "line 2, column 3", "efficiency"),
        ("temperature_C,100,1361\n0,0.3,0.3\n", "", "at least 2"),
        ("# only a comment\n", "", "header"),
    ],
)
def test_bad_csv_names_file_row_column_and_expectation(tmp_path, text, where, expected):
    p = tmp_path / "vendor.csv"
    p.write_text(text)
    with pytest.raises(InputError) as err:
        EfficiencyTable.from_csv(p)
    msg = str(err.value)
    assert str(p) in msg and where in msg and expected in msg


def test_missing_file_and_bad_arrays(tmp_path):
    with pytest.raises(InputError, match="not found"):
        EfficiencyTable.from_csv(tmp_path / "none.csv")
    with pytest.raises(InputError, match="temperature_C"):
        EfficiencyTable([0.0, 0.0], [1361.0], [[0.3], [0.3]])
    with pytest.raises(InputError, match="efficiency"):
        EfficiencyTable([0.0, 1.0], [1361.0], [[0.3], [1.3]])
    with pytest.raises(InputError, match="gain"):
        cold_saturating_temperature_factor(0.0, gain=1.6)


def test_single_diode_correction_follows_the_table_and_keeps_voltages():
    sdp = fit_single_diode()
    corr = SingleDiodeCorrection.fit(TAB, sdp)
    p_ref = cell_mpp(sdp, 1361.0, 28.0)[2]
    t = np.array([-200.0, -180.0, -150.0, -100.0, 0.0, 28.0, 60.0, 120.0])
    _, v, p = cell_mpp(sdp, corr.effective_irradiance_W_m2(1361.0, t), t)
    np.testing.assert_allclose(p / p_ref, TAB.relative(t), rtol=1e-6)
    assert p[2] / p_ref == pytest.approx(1.25, rel=1e-6)
    # uncorrected DeSoto gives about 1.35 at -150 C; the voltages barely move
    _, v_raw, p_raw = cell_mpp(sdp, 1361.0, t)
    assert p_raw[2] / p_ref > 1.33
    assert np.max(np.abs(13 * (v - v_raw))) < 0.5  # V on a 13-cell string
    assert 13 * v[1] == pytest.approx(48.6, abs=0.3)  # the brief's cold-dawn Vmp
    assert 0.85 < corr.photocurrent_factor(-150.0) < 1.0
