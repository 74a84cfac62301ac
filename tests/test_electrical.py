"""PV electrical model: single-diode fit of the 3G30C, strings with bypass diodes, MPP.

References are computed here with pvlib itself (``pvlib.singlediode.bishop88``
explicit points, ``bishop88_mpp``, ``pvlib.pvsystem.calcparams_desoto``), never
with the functions under test.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pvlib
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from lusee_sim.cell import (
    CellParameters,
    cell_iv,
    cell_voltage_from_current,
    diode_parameters_at,
    fit_single_diode,
)
from lusee_sim.string import (
    StringOptions,
    cell_mpp,
    perturb_and_observe,
    string_iv_curve,
    string_mpp,
    string_voltage,
)

from lusee_geom.errors import InputError

G_REF = 1361.0
T_REF = 28.0
N_CELLS = 13


@pytest.fixture(scope="module")
def sdp():
    return fit_single_diode(CellParameters())


def _pvlib_kwargs(sdp, g, t):
    """pvlib bishop88 keyword arguments of one cell (scalars)."""
    kw = diode_parameters_at(sdp, g, t).pvlib_kwargs()
    return {k: (float(v) if np.ndim(v) == 0 else v) for k, v in kw.items()}


def _pvlib_cell_curve(kw, n=6000):
    """Explicit bishop88 points from just above breakdown to beyond Voc: (I, V) ascending I."""
    vbr = kw["breakdown_voltage"]
    v_rev = vbr * (1.0 - np.logspace(-9, 0, n))  # dense toward the breakdown asymptote
    v_fwd = np.linspace(0.0, 3.2, n)
    vd = np.unique(np.concatenate([v_rev, v_fwd]))
    i, v, _ = pvlib.singlediode.bishop88(vd, **kw)
    order = np.argsort(i)
    return i[order], v[order]


def _pvlib_string_mpp(cells, vf=None, n_i=400_001):
    """Reference string maximum power from pvlib bishop88 curves.

    ``cells`` is a list of (pvlib kwargs, count). For a fine grid of string
    currents every cell's voltage is interpolated on its own bishop88 curve
    (forward and reverse bias), clamped at ``-vf`` with a bypass diode, and summed.
    """
    il_max = max(kw["photocurrent"] for kw, _ in cells)
    cur = np.linspace(0.0, il_max, n_i)
    volt = np.zeros_like(cur)
    for kw, count in cells:
        i_c, v_c = _pvlib_cell_curve(kw)
        v = np.interp(cur, i_c, v_c)
        if vf is not None:
            v = np.maximum(v, -vf)
        volt += count * v
    p = cur * volt
    k = int(np.argmax(p))
    return cur[k], volt[k], p[k]


# --------------------------------------------------------------------------- the cell fit


def test_fit_reproduces_3g30c_datasheet(sdp):
    cell = CellParameters()
    kw = _pvlib_kwargs(sdp, G_REF, T_REF)
    voc = pvlib.singlediode.bishop88_v_from_i(0.0, **kw)
    isc = pvlib.singlediode.bishop88_i_from_v(0.0, **kw)
    imp, vmp, pmp = pvlib.singlediode.bishop88_mpp(**kw)
    assert voc == pytest.approx(cell.voc_V, rel=1e-3)
    assert isc == pytest.approx(cell.isc_A, rel=1e-3)
    assert vmp == pytest.approx(cell.vmp_V, rel=1e-3)
    assert imp == pytest.approx(cell.imp_A, rel=1e-3)
    assert pmp == pytest.approx(cell.vmp_V * cell.imp_A, rel=1e-3)
    # dP/dV = 0 at the datasheet MPP (pvlib's gradients are right in forward bias)
    vd_mp = cell.vmp_V + cell.imp_A * sdp.resistance_series_ohm
    grads = pvlib.singlediode.bishop88(vd_mp, **kw, gradients=True)
    assert abs(grads[6]) < 1e-3 * cell.imp_A
    # the same through this module's own solvers
    assert float(cell_iv(sdp, 0.0)) == pytest.approx(cell.isc_A, rel=1e-3)
    assert float(cell_iv(sdp, cell.voc_V)) == pytest.approx(0.0, abs=1e-3 * cell.isc_A)
    i_m, v_m, p_m = cell_mpp(sdp)
    assert float(v_m) == pytest.approx(cell.vmp_V, rel=1e-3)
    assert float(i_m) == pytest.approx(cell.imp_A, rel=1e-3)
    assert float(p_m) == pytest.approx(pmp, rel=1e-6)
    # physical parameter ranges: one equivalent diode of three junctions
    assert 0.0 < sdp.resistance_series_ohm < 0.2
    assert sdp.resistance_shunt_ohm > 500.0
    assert sdp.nNsVth_V == pytest.approx(3 * 8.617333262e-5 * (T_REF + 273.15))
    assert 1.0 < sdp.eg_ref_eV < 1.6  # about the mean of GaInP, GaAs, Ge gaps


def test_temperature_coefficients(sdp):
    cell = CellParameters()
    dt = 5.0
    vals = {}
    for t in (T_REF - dt, T_REF + dt):
        kw = _pvlib_kwargs(sdp, G_REF, t)
        vals[t] = (
            pvlib.singlediode.bishop88_v_from_i(0.0, **kw),
            pvlib.singlediode.bishop88_i_from_v(0.0, **kw),
        )
    dvoc = (vals[T_REF + dt][0] - vals[T_REF - dt][0]) / (2 * dt)
    disc = (vals[T_REF + dt][1] - vals[T_REF - dt][1]) / (2 * dt)
    assert dvoc == pytest.approx(cell.dvoc_dT_V_K, rel=0.10)
    assert disc == pytest.approx(cell.disc_dT_A_K, rel=0.10)
    # over a lunar-day range Voc stays monotone and Pmp falls about 0.2-0.3 %/K
    t = np.array([-40.0, 28.0, 100.0])
    _, _, p = cell_mpp(sdp, G_REF, t)
    slope = np.diff(p) / np.diff(t) / p[1]
    assert np.all((slope < -0.0015) & (slope > -0.0035))


def test_translation_matches_pvlib_desoto(sdp):
    g = np.array([50.0, 400.0, 1361.0, 1361.0, 1000.0])
    t = np.array([28.0, -60.0, 28.0, 110.0, 60.0])
    st_ = diode_parameters_at(sdp, g, t)
    il, i0, rs, rsh, a = pvlib.pvsystem.calcparams_desoto(
        g,
        t,
        alpha_sc=sdp.alpha_sc_A_K,
        a_ref=sdp.nNsVth_V,
        I_L_ref=sdp.photocurrent_A,
        I_o_ref=sdp.saturation_current_A,
        R_sh_ref=sdp.resistance_shunt_ohm,
        R_s=sdp.resistance_series_ohm,
        EgRef=sdp.eg_ref_eV,
        dEgdT=sdp.eg_rel_tempco_per_K,
        irrad_ref=sdp.irradiance_ref_W_m2,
        temp_ref=sdp.t_ref_C,
    )
    np.testing.assert_allclose(st_.photocurrent_A, il, rtol=1e-12)
    np.testing.assert_allclose(st_.saturation_current_A, i0, rtol=1e-4)  # pvlib's k differs
    np.testing.assert_allclose(st_.resistance_shunt_ohm, rsh, rtol=1e-12)
    np.testing.assert_allclose(st_.nNsVth_V, a, rtol=1e-12)
    np.testing.assert_allclose(st_.resistance_series_ohm, rs, rtol=1e-12)
    # In the dark the shunt stays finite (DeSoto's would be infinite).
    dark = diode_parameters_at(sdp, 0.0, 28.0)
    assert float(dark.photocurrent_A) == 0.0
    assert np.isfinite(float(dark.resistance_shunt_ohm))


def test_cell_iv_matches_bishop88_forward_and_reverse(sdp):
    g = np.array([1361.0, 680.5, 100.0])
    t = np.array([28.0, 80.0, -50.0])
    st_ = diode_parameters_at(sdp, g, t)
    kw = st_.pvlib_kwargs()
    kw = {k: (v[:, None] if np.ndim(v) else v) for k, v in kw.items()}
    vbr = sdp.breakdown_voltage_V
    vd = np.concatenate([vbr * (1 - np.logspace(-2.5, 0, 40)), np.linspace(0, 3.0, 60)])
    vd = vd[None, :]
    i_ref, v_ref, _ = pvlib.singlediode.bishop88(vd, **kw)
    i = cell_iv(sdp, v_ref, g[:, None], t[:, None])
    assert i.shape == v_ref.shape
    np.testing.assert_allclose(i, i_ref, rtol=1e-8, atol=1e-10)
    # and the inverse: voltage at the bishop88 currents
    v = cell_voltage_from_current(st_.map(lambda x: x[:, None]), i_ref)
    np.testing.assert_allclose(v, v_ref, rtol=1e-8, atol=1e-6)  # dI = 1e-12 A x Rsh
    # reverse-biased cells never go below breakdown minus the series drop
    assert np.all(v > vbr - i_ref * sdp.resistance_series_ohm - 1e-9)


@settings(max_examples=40, deadline=None)
@given(
    g=st.floats(0.0, 1500.0),
    t=st.floats(-150.0, 130.0),
    frac=st.floats(0.0, 3.0),
)
def test_inverse_is_consistent(sdp, g, t, frac):
    st_ = diode_parameters_at(sdp, g, t)
    cur = frac * max(float(st_.photocurrent_A), 1e-3)
    v = cell_voltage_from_current(st_, cur)
    assert np.isfinite(v)
    i_back = cell_iv(sdp, v, g, t)
    assert float(i_back) == pytest.approx(cur, rel=1e-6, abs=1e-9)


def test_scaled_to_area(sdp):
    big = CellParameters().scaled_to_area(60.36e-4)
    assert big.isc_A == pytest.approx(2 * 0.520)
    assert big.imp_A == pytest.approx(2 * 0.503)
    assert big.disc_dT_A_K == pytest.approx(2 * 10e-6 * 30.18)
    assert big.voc_V == CellParameters().voc_V
    fit = fit_single_diode(big)
    assert fit.photocurrent_A == pytest.approx(2 * sdp.photocurrent_A, rel=1e-9)
    assert fit.resistance_series_ohm == pytest.approx(sdp.resistance_series_ohm / 2, rel=1e-6)
    assert float(cell_mpp(fit)[2]) == pytest.approx(2 * float(cell_mpp(sdp)[2]), rel=1e-6)


# --------------------------------------------------------------------------- strings


def _half_shaded(shaded=5):
    g = np.full((1, N_CELLS), G_REF)
    g[0, shaded] = G_REF / 2
    return g, np.full((1, N_CELLS), T_REF)


def test_unshaded_string_is_13_cells(sdp):
    kw = _pvlib_kwargs(sdp, G_REF, T_REF)
    _, v1, p1 = pvlib.singlediode.bishop88_mpp(**kw)
    g = np.full((1, N_CELLS), G_REF)
    t = np.full((1, N_CELLS), T_REF)
    for bypass in ("per-cell", "none"):
        op = string_mpp(sdp, g, t, bypass_diodes=bypass)
        assert op.power_W[0] == pytest.approx(N_CELLS * p1, rel=1e-3)
        assert op.voltage_V[0] == pytest.approx(N_CELLS * v1, rel=1e-3)
    # the general (mismatched-string) path gives the same for nearly equal cells
    g2 = g.copy()
    g2[0, 3] *= 1.0 + 1e-9
    op2 = string_mpp(sdp, g2, t)
    assert op2.power_W[0] == pytest.approx(N_CELLS * p1, rel=1e-3)
    assert 13 * 2.3 < op2.voltage_V[0] < 13 * 2.5  # about 31 V on the 20-33.6 V bus


def test_half_shaded_cell_with_bypass_against_pvlib(sdp):
    g, t = _half_shaded()
    vf = 0.4
    op = string_mpp(sdp, g, t, bypass_diodes="per-cell", bypass_vf_V=vf)
    cells = [(_pvlib_kwargs(sdp, G_REF, T_REF), 12), (_pvlib_kwargs(sdp, G_REF / 2, T_REF), 1)]
    i_ref, v_ref, p_ref = _pvlib_string_mpp(cells, vf=vf)
    assert op.power_W[0] == pytest.approx(p_ref, rel=0.01)
    assert op.power_W[0] == pytest.approx(p_ref, rel=1e-4)  # in fact much closer
    assert op.current_A[0] == pytest.approx(i_ref, rel=1e-3)
    assert op.voltage_V[0] == pytest.approx(v_ref, rel=1e-3)
    # physics: the bypassed cell costs about one cell's power plus the diode drop
    p_full = N_CELLS * float(cell_mpp(sdp)[2])
    loss = p_full - op.power_W[0]
    expected = float(cell_mpp(sdp)[2]) + vf * op.current_A[0]
    assert loss == pytest.approx(expected, rel=0.05)
    assert op.current_A[0] > 0.9 * 0.503  # the string keeps the full current


def test_half_shaded_cell_without_bypass_against_pvlib(sdp):
    g, t = _half_shaded()
    op = string_mpp(sdp, g, t, bypass_diodes="none")
    cells = [(_pvlib_kwargs(sdp, G_REF, T_REF), 12), (_pvlib_kwargs(sdp, G_REF / 2, T_REF), 1)]
    _, _, p_ref = _pvlib_string_mpp(cells, vf=None)
    assert op.power_W[0] == pytest.approx(p_ref, rel=0.01)
    assert op.power_W[0] == pytest.approx(p_ref, rel=1e-4)
    p_full = N_CELLS * float(cell_mpp(sdp)[2])
    # With the default soft breakdown (-5 V) the best point drives the shaded cell
    # into breakdown: the string keeps its current, loses the cell plus ~5 V, and
    # the shaded cell dissipates watts (hot spot).
    st_shaded = diode_parameters_at(sdp, G_REF / 2, T_REF)
    v_shaded = float(cell_voltage_from_current(st_shaded, op.current_A[0]))
    assert v_shaded < 0.9 * sdp.breakdown_voltage_V
    assert -v_shaded * op.current_A[0] > 2.0  # W dissipated in the shaded cell
    assert 0.15 < 1.0 - op.power_W[0] / p_full < 0.35
    # A cell that holds off -30 V cannot be driven through: the string current is
    # limited to what the half-lit cell carries and it costs close to half.
    hard = dataclasses.replace(sdp, breakdown_voltage_V=-30.0)
    op_hard = string_mpp(hard, g, t, bypass_diodes="none")
    cells_hard = [
        (_pvlib_kwargs(hard, G_REF, T_REF), 12),
        (_pvlib_kwargs(hard, G_REF / 2, T_REF), 1),
    ]
    _, _, p_ref_hard = _pvlib_string_mpp(cells_hard, vf=None)
    assert op_hard.power_W[0] == pytest.approx(p_ref_hard, rel=0.01)
    loss_hard = 1.0 - op_hard.power_W[0] / p_full
    assert 0.40 < loss_hard < 0.55
    assert op_hard.current_A[0] < 0.52 * 0.52  # below the half-lit cell's Isc


def test_global_mpp_and_trapped_perturb_and_observe(sdp):
    g, t = _half_shaded()
    curve = string_iv_curve(sdp, g, t, n_points=2000)
    p, v = curve.power_W[0], curve.voltage_V[0]
    peaks = np.nonzero((p[1:-1] >= p[:-2]) & (p[1:-1] > p[2:]) & (p[1:-1] > 0))[0] + 1
    assert len(peaks) == 2  # the bypassed cell makes a second peak
    low_v, high_v = sorted(peaks, key=lambda k: v[k])
    assert p[low_v] > p[high_v]  # global peak at low voltage, full current
    op = string_mpp(sdp, g, t)
    assert op.power_W[0] >= p.max() - 1e-9
    assert op.power_W[0] == pytest.approx(p.max(), rel=1e-3)
    assert op.voltage_V[0] == pytest.approx(v[low_v], abs=0.2)
    # P&O started on the wrong (high-voltage) side climbs the local peak and stays
    trapped = perturb_and_observe(sdp, g, t, start_fraction_voc=0.97)
    assert trapped.power_W[0] == pytest.approx(p[high_v], rel=0.01)
    assert trapped.power_W[0] < 0.7 * op.power_W[0]
    assert trapped.voltage_V[0] == pytest.approx(v[high_v], abs=0.3)
    # started at low voltage it finds the global peak (within its step)
    good = perturb_and_observe(sdp, g, t, v_start_V=20.0)
    assert good.power_W[0] == pytest.approx(op.power_W[0], rel=0.005)
    # a time series: tracking the unshaded MPP, then a cell is half shaded. The
    # tracker starts from the previous voltage (about 31 V), on the high side of
    # the valley, and is trapped; the global search is not.
    gs = np.full((4, N_CELLS), G_REF)
    gs[2:, 5] = G_REF / 2
    ts = np.full((4, N_CELLS), T_REF)
    po = perturb_and_observe(sdp, gs, ts)
    gl = string_mpp(sdp, gs, ts)
    np.testing.assert_allclose(po.power_W[:2], gl.power_W[:2], rtol=0.005)
    assert np.all(po.power_W[2:] < 0.7 * gl.power_W[2:])


def test_night_and_dark_cells_give_no_nan(sdp):
    n_t, n_str = 6, 3
    g = np.zeros((n_t, n_str, N_CELLS))
    g[1] = G_REF  # one lit step
    g[2, :, 0] = G_REF  # only one cell lit
    g[3, 0, :4] = 0.0
    g[3, 0, 4:] = G_REF  # dark cells in a lit string
    t = np.full(g.shape, -170.0)
    t[1:4] = 60.0
    for bypass in ("per-cell", "none"):
        op = string_mpp(sdp, g, t, bypass_diodes=bypass)
        assert op.power_W.shape == (n_t, n_str)
        for arr in op:
            assert np.all(np.isfinite(arr))
        assert np.all(op.power_W[[0, 4, 5]] == 0.0)
        assert np.all(op.current_A[[0, 4, 5]] == 0.0)
        assert np.all(op.power_W >= 0.0)
        po = perturb_and_observe(sdp, g, t, bypass_diodes=bypass)
        assert np.all(np.isfinite(po.power_W)) and np.all(po.power_W[[0, 4, 5]] == 0.0)
        curve = string_iv_curve(sdp, g, t, bypass_diodes=bypass, n_points=50)
        assert curve.voltage_V.shape == (n_t, n_str, 50)
        assert np.all(np.isfinite(curve.voltage_V))
        assert np.all(curve.power_W[0] == 0.0)
    # one lit cell: with bypass diodes the 12 dark ones cost 12 x vf, and the
    # string cannot deliver power (12 x 0.4 V > one cell's voltage) but for a peak
    # of P = V^2 / (4 * 12 Rsh) < 1 uW at microamps, before the dark cells' bypass
    # diodes conduct (their shunts carry the current)
    op = string_mpp(sdp, g[2:3, :1], t[2:3, :1])
    assert 0.0 <= op.power_W[0, 0] < 1e-6
    # dark cells with bypass: 9 lit cells deliver about 9 cells minus 4 diode drops
    op = string_mpp(sdp, g[3:4, :1], t[3:4, :1])
    p1 = float(cell_mpp(sdp, G_REF, 60.0)[2])
    assert op.power_W[0, 0] == pytest.approx(9 * p1 - 4 * 0.4 * op.current_A[0, 0], rel=0.02)


def test_string_voltage_and_curve_are_consistent(sdp):
    rng = np.random.default_rng(3)
    g = G_REF * rng.uniform(0.2, 1.0, (5, N_CELLS))
    t = rng.uniform(-50, 100, (5, N_CELLS))
    curve = string_iv_curve(sdp, g, t, n_points=64)
    st_ = diode_parameters_at(sdp, g, t)
    v = string_voltage(st_, curve.current_A)
    np.testing.assert_allclose(v, curve.voltage_V, rtol=1e-12)
    assert np.all(np.diff(curve.voltage_V, axis=-1) <= 1e-12)  # V falls as I rises
    op = string_mpp(sdp, g, t)
    assert np.all(op.power_W >= curve.power_W.max(axis=-1) - 1e-9)
    # explicit common grid
    cur = np.linspace(0.0, 0.5, 11)
    c2 = string_iv_curve(sdp, g, t, current_A=cur)
    assert c2.current_A.shape == (5, 11)
    np.testing.assert_allclose(c2.current_A[2], cur)


def test_lunar_cycle_timing(sdp):
    """2881 steps (15 min), 8 strings x 13 cells, with partial shading."""
    rng = np.random.default_rng(7)
    n_t = 2881
    sun = np.zeros(n_t)
    sun[:1440] = np.sin(np.linspace(0.01, np.pi - 0.01, 1440))
    g = np.broadcast_to(G_REF * sun[:, None, None], (n_t, 8, N_CELLS)).copy()
    t = np.broadcast_to(np.where(sun > 0, -20 + 120 * sun, -170)[:, None, None], g.shape).copy()
    # a shadow moving over the top strings: 1-3 partially lit cells in 20 % of
    # the lit string-steps
    hit = np.nonzero((rng.uniform(size=(n_t, 8)) < 0.2) & (sun[:, None] > 0))
    for step, string in zip(*hit, strict=True):
        cells = rng.choice(N_CELLS, rng.integers(1, 4), replace=False)
        g[step, string, cells] *= rng.uniform(0.0, 1.0, cells.size)
    op = string_mpp(sdp, g, t)  # timed in bench/power.py
    assert op.power_W.shape == (n_t, 8)
    assert np.all(np.isfinite(op.power_W))
    assert np.all(op.power_W[1440:] == 0.0)


# --------------------------------------------------------------------------- bad input


@pytest.mark.parametrize(
    ("changes", "field"),
    [
        ({"vmp_V": 2.8}, "vmp_V"),
        ({"imp_A": 0.6}, "imp_A"),
        ({"isc_A": -0.5}, "isc_A"),
        ({"voc_V": 0.0}, "voc_V"),
        ({"vmp_V": 0.5, "imp_A": 0.2}, "vmp_V"),  # fill factor below 0.25
        ({"vmp_V": 2.6, "imp_A": 0.515}, "vmp_V"),  # above the ideal-diode limit
        ({"ideality_factor": 1.5}, "ideality_factor"),  # no positive Rsh
        ({"dvoc_dT_V_K": 0.002}, "dvoc_dT_V_K"),
        ({"breakdown_voltage_V": 5.0}, "breakdown_voltage_V"),
        ({"breakdown_factor": -1.0}, "breakdown_factor"),
        ({"area_m2": float("nan")}, "area_m2"),
        ({"n_junctions": 0}, "n_junctions"),
        ({"t_ref_C": "hot"}, "t_ref_C"),
    ],
)
def test_bad_cell_parameters_name_the_field(changes, field):
    with pytest.raises(InputError) as err:
        fit_single_diode(CellParameters(**changes))
    assert err.value.field == field
    assert field in str(err.value)


def test_bad_inputs_name_the_field(sdp):
    with pytest.raises(InputError) as err:
        CellParameters.from_mapping({"voc": 2.7}, source="scenario.toml")
    assert err.value.field == "voc" and err.value.source == "scenario.toml"
    with pytest.raises(InputError) as err:
        CellParameters().scaled_to_area(-1.0)
    assert err.value.field == "area_m2"
    with pytest.raises(InputError) as err:
        StringOptions(bypass_diodes="some")
    assert err.value.field == "bypass_diodes"
    with pytest.raises(InputError) as err:
        StringOptions.from_mapping({"bypass_vf_V": -0.1})
    assert err.value.field == "bypass_vf_V"
    g, t = _half_shaded()
    with pytest.raises(InputError) as err:
        string_mpp(sdp, -g, t)
    assert err.value.field == "irradiance_W_m2"
    with pytest.raises(InputError) as err:
        string_mpp(sdp, g, np.full_like(t, np.nan))
    assert err.value.field == "temperature_C"
    with pytest.raises(InputError) as err:
        string_mpp(sdp, g, t, bypass_diodes="per-string")
    assert err.value.field == "bypass_diodes"
    with pytest.raises(InputError) as err:
        perturb_and_observe(sdp, g, t, step_V=0.0)
    assert err.value.field == "step_V"
    opts = StringOptions.from_mapping({"bypass_diodes": "none", "bypass_vf_V": 0.3})
    assert opts.as_kwargs() == {"bypass_diodes": "none", "bypass_vf_V": 0.3}
    assert CellParameters.from_mapping({"voc_V": 2.7, "breakdown_voltage_V": -10.0}) == (
        CellParameters(breakdown_voltage_V=-10.0)
    )
