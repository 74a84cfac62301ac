"""Converter input window: the tracker's operating point on cold, hot and limited strings."""

from __future__ import annotations

import importlib.util

import numpy as np
import pytest
from lusee_sim import string as S
from lusee_sim.cell import diode_parameters_at, fit_single_diode
from lusee_sim.converter import (
    STATUS,
    ConverterWindow,
    _track,
    track_callable_in_window,
    track_in_window,
    track_string_in_window,
    window_losses,
)
from lusee_sim.string import string_iv_curve, string_mpp, string_voltage
from scipy.optimize import brentq

from lusee_geom.errors import InputError

SDP = fit_single_diode()
N = 13
WINDOW = ConverterWindow(min_input_V=20.0, max_input_V=33.6)
HAVE_NUMBA = importlib.util.find_spec("numba") is not None
PY_KERNELS = S._build_kernels(lambda f: f)  # the compiled searches' code, run by Python


def _string(g: float, t: float) -> tuple[np.ndarray, np.ndarray]:
    return np.full((1, N), g), np.full((1, N), t)


def _edge_power(g: float, t: float, v_edge: float) -> float:
    """Independent reference: the string's power where its voltage equals v_edge (brentq)."""
    st = diode_parameters_at(SDP, np.full((1, N), g), np.full((1, N), t))
    il = float(st.photocurrent_A.max())

    def f(i: float) -> float:
        return float(string_voltage(st, np.array([[i]]))[0, 0]) - v_edge

    i = brentq(f, 0.0, il, xtol=1e-14, rtol=1e-14)
    return v_edge * i


def test_cold_dawn_string_is_held_at_the_window_edge():
    g, t = _string(1361.0, -180.0)
    mpp = string_mpp(SDP, g, t)
    assert mpp.voltage_V[0] == pytest.approx(48.6, abs=0.2)  # the brief's cold-dawn Vmp
    res = track_string_in_window(SDP, g, t, WINDOW)
    want = _edge_power(1361.0, -180.0, 33.6)
    assert res.status[0] == 1 and STATUS[1] == "above_max_voltage"
    # the compiled search's Newton edge is within 1e-11 V; 44 halvings of the current
    # (the numpy path) leave 0.52 A / 2**44 = 3e-14 A, and near Isc dV/dI is about
    # -13 Rsh = -5e4 V/A, so the bisected edge voltage is resolved to about 1.5e-9 V
    tol_V = 1e-10 if S.string_backend() == "numba" else 5e-9
    assert res.voltage_V[0] == pytest.approx(33.6, abs=tol_V)
    assert res.power_W[0] == pytest.approx(want, rel=1e-9)
    assert res.mpp_power_W[0] == pytest.approx(mpp.power_W[0], rel=1e-12)
    assert res.lost_W[0] == pytest.approx(mpp.power_W[0] - want, rel=1e-9)
    # the same from the sampled curve of string_iv_curve (linear in current between points)
    curve = string_iv_curve(SDP, g, t, n_points=2000)
    sampled = track_in_window(curve.voltage_V, curve.power_W, WINDOW)
    assert sampled.power_W[0] == pytest.approx(want, rel=1e-3)
    assert sampled.status[0] == 1
    print(
        f"cold dawn: Vmp {mpp.voltage_V[0]:.2f} V, Pmp {mpp.power_W[0]:.3f} W, edge {want:.3f} W"
    )


def _shaded(n_rows: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Strings from cold to hot, a third with 1-3 cells shaded to their own irradiance."""
    rng = np.random.default_rng(seed)
    g = np.repeat(rng.uniform(20.0, 1361.0, (n_rows, 1)), N, axis=1)
    t = np.repeat(rng.uniform(-180.0, 110.0, (n_rows, 1)), N, axis=1)
    for r in range(0, n_rows, 3):
        cells = rng.choice(N, rng.integers(1, 4), replace=False)
        g[r, cells] *= rng.uniform(0.0, 0.9, cells.size)
    return g, t


def test_compiled_window_search_against_bisection_and_brute_force(monkeypatch):
    """Newton edges and the interval-Newton peak cut to the window (the kernels' code run
    by Python) against bisection plus grid and golden section, and a brute force."""
    g, t = _shaded(45, seed=5)
    st = diode_parameters_at(SDP, g, t)
    i_top = st.photocurrent_A.max(axis=1) * 1.001 + 1e-12
    monkeypatch.setenv(S.BACKEND_ENV, "numpy")  # the references: vectorised solver
    mpp = tuple(string_mpp(SDP, g, t))

    def v_of_i(rows, current):
        return string_voltage(st.map(lambda x: x[rows]), current)

    ref = _track(v_of_i, i_top, WINDOW, mpp, 64, 40)
    search = S.CompiledStrings(PY_KERNELS, st, True, 0.4)
    new = _track(v_of_i, i_top, WINDOW, mpp, 64, 40, search)
    np.testing.assert_array_equal(new.status, ref.status)
    win = np.isin(new.status, (1, 2))
    assert np.sum(new.status == 1) >= 5 and np.sum(new.status == 2) >= 2
    # on the curve: an independent solve at the reported current (the vectorised
    # solver, good to about 1e-8 V per cell near short circuit, where dV/dI is steep)
    v_at = v_of_i(np.flatnonzero(win), new.current_A[win, None])[:, 0]
    np.testing.assert_allclose(new.voltage_V[win], v_at, rtol=0, atol=1e-6)
    assert np.all(new.voltage_V[win] <= WINDOW.max_input_V + 1e-10)
    assert np.all(new.voltage_V[win] >= WINDOW.min_input_V - 1e-10)
    # never below the bisection-and-golden-section search by more than 1e-9
    assert np.all(new.power_W[win] >= ref.power_W[win] * (1.0 - 1e-9))
    # nor below a 20 001-point brute force over the currents inside the window
    cur = np.linspace(0.0, 1.0, 20_001)[None, :] * i_top[win, None]
    v = v_of_i(np.flatnonzero(win), cur)
    inside = (v >= WINDOW.min_input_V) & (v <= WINDOW.max_input_V)
    brute = np.max(np.where(inside, cur * v, 0.0), axis=1)
    assert np.all(new.power_W[win] >= brute * (1.0 - 1e-9))
    # an unshaded string held at the upper edge: the Newton edge is within 1e-10 V
    edge = (new.status == 1) & (np.ptp(g, axis=1) == 0) & (new.current_A > mpp[0])
    assert np.any(edge)
    np.testing.assert_allclose(new.voltage_V[edge], WINDOW.max_input_V, rtol=0, atol=1e-10)
    # and the edge current by scipy's brentq on the vectorised solver's V(I)
    for r in np.flatnonzero(edge)[:3]:
        want = brentq(
            lambda i, r=r: v_of_i(np.array([r]), np.array([[i]]))[0, 0] - 33.6,
            mpp[0][r],
            i_top[r],
            xtol=1e-15,
            rtol=1e-15,
        )
        # dV/dI near the edge is up to -5e4 V/A: 1e-6 V of solver error is 2e-11 A
        assert new.current_A[r] == pytest.approx(want, abs=1e-10)


@pytest.mark.skipif(not HAVE_NUMBA, reason="numba not installed")
def test_compiled_and_numpy_backends_agree_on_the_window(monkeypatch):
    g, t = _shaded(600, seed=8)
    monkeypatch.setenv(S.BACKEND_ENV, "numba")
    fast = track_string_in_window(SDP, g, t, WINDOW)
    monkeypatch.setenv(S.BACKEND_ENV, "numpy")
    ref = track_string_in_window(SDP, g, t, WINDOW)
    np.testing.assert_array_equal(fast.status, ref.status)
    on = ref.power_W > 0
    rel = (fast.power_W[on] - ref.power_W[on]) / ref.power_W[on]
    # the compiled MPP and window peak never lose more than 1e-9 to the grid searches,
    # and find up to a few 1e-3 more where those miss a peak of a shaded string
    assert rel.min() >= -1e-9 and rel.max() <= 1e-2
    win = np.isin(ref.status, (1, 2))
    assert win.sum() >= 50
    np.testing.assert_allclose(
        np.median(np.abs(fast.power_W[win] - ref.power_W[win]) / ref.power_W[win]), 0, atol=1e-9
    )


def test_warm_string_inside_the_window_is_its_mpp():
    g = np.array([[1361.0] * N, [400.0] * N])
    t = np.array([[28.0] * N, [60.0] * N])
    g[1, 3] = 100.0  # one shaded cell: two peaks, the global one inside
    res = track_string_in_window(SDP, g, t, WINDOW)
    mpp = string_mpp(SDP, g, t)
    np.testing.assert_array_equal(res.status, [0, 0])
    np.testing.assert_allclose(res.power_W, mpp.power_W, rtol=1e-12)
    assert np.all(res.lost_W == 0.0)


def test_power_and_current_limits_move_along_the_curve():
    g, t = _string(1361.0, 28.0)
    p_mpp = float(string_mpp(SDP, g, t).power_W[0])
    w = ConverterWindow(min_input_V=0.0, max_input_V=60.0, max_input_W=10.0)
    res = track_string_in_window(SDP, g, t, w)
    assert res.status[0] == 4 and res.power_W[0] == pytest.approx(10.0, rel=1e-9)
    # the point is on the curve, on the high-voltage side of the MPP
    st = diode_parameters_at(SDP, g, t)
    v_curve = float(string_voltage(st, res.current_A[:, None])[0, 0])
    assert res.voltage_V[0] == pytest.approx(v_curve, rel=1e-12)
    assert res.voltage_V[0] > string_mpp(SDP, g, t).voltage_V[0]
    assert res.lost_W[0] == pytest.approx(p_mpp - 10.0, rel=1e-9)
    w = ConverterWindow(min_input_V=0.0, max_input_V=60.0, max_input_A=0.3)
    res = track_string_in_window(SDP, g, t, w)
    assert res.status[0] == 3 and res.current_A[0] == pytest.approx(0.3, abs=1e-12)
    assert res.power_W[0] == pytest.approx(0.3 * string_voltage(st, [[0.3]])[0, 0], rel=1e-12)


def test_below_min_voltage_and_no_operating_point():
    g, t = _string(1361.0, 110.0)  # hot: Vmp about 24 V, Voc about 29 V
    w = ConverterWindow(min_input_V=26.0, max_input_V=33.6)
    res = track_string_in_window(SDP, g, t, w)
    assert res.status[0] == 2
    assert res.voltage_V[0] == pytest.approx(26.0, abs=1e-6)
    assert res.power_W[0] == pytest.approx(_edge_power(1361.0, 110.0, 26.0), rel=1e-9)
    res = track_string_in_window(SDP, g, t, ConverterWindow(min_input_V=31.0, max_input_V=40.0))
    assert res.status[0] == 5 and res.power_W[0] == 0.0 and res.lost_W[0] > 10.0


def test_callable_form_and_dark_steps():
    g = np.array([[1361.0] * N, [0.0] * N, [800.0] * N])
    t = np.array([[-180.0] * N, [-180.0] * N, [-100.0] * N])
    st = diode_parameters_at(SDP, g, t)

    def v_of_i(i):
        return string_voltage(st, i)

    res = track_callable_in_window(v_of_i, st.photocurrent_A.max(axis=1) * 1.001, WINDOW)
    ref = track_string_in_window(SDP, g, t, WINDOW)
    np.testing.assert_allclose(res.power_W, ref.power_W, rtol=1e-6)
    assert res.power_W[1] == 0.0 and res.status[1] == 0


def test_window_losses_sum_energy_and_hours_by_reason():
    g = np.stack([np.full((2, N), 1361.0)] * 3)  # (n_t=3, n_strings=2, N)
    t = np.stack([np.full((2, N), -180.0), np.full((2, N), -20.0), np.full((2, N), 28.0)])
    res = track_string_in_window(SDP, g, t, WINDOW)
    assert res.power_W.shape == (3, 2)
    out = window_losses(res, 0.25)
    cold = res.status == 1
    np.testing.assert_allclose(out["hours_h"]["above_max_voltage"], 0.25 * cold.sum(axis=0))
    np.testing.assert_allclose(
        out["energy_lost_Wh"]["above_max_voltage"],
        0.25 * np.where(cold, res.lost_W, 0).sum(axis=0),
    )
    np.testing.assert_allclose(
        out["mpp_Wh"] - out["harvested_Wh"], sum(out["energy_lost_Wh"].values()), rtol=1e-12
    )


def test_bad_windows():
    with pytest.raises(InputError, match="max_input_V"):
        ConverterWindow(min_input_V=30.0, max_input_V=20.0)
    with pytest.raises(InputError, match="max_input_W"):
        ConverterWindow(max_input_W=0.0)
    with pytest.raises(InputError, match="voltage_V"):
        track_in_window(np.zeros((2, 3)), np.zeros((2, 4)))
