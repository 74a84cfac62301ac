"""The sweep's shortcuts give the same floats as the plain computation: the
incidence-angle modifier evaluated once per distinct incidence column
(:func:`lusee_sim.power._by_distinct_columns`) and the compiled bilinear
photocurrent factor (:func:`lusee_sim.efficiency._build_bilinear`) against the
NumPy ``_bracket`` path."""

from __future__ import annotations

import importlib.util

import numpy as np
import pytest
from lusee_sim import efficiency as E
from lusee_sim.iam import aoi_deg_from_cos, iam
from lusee_sim.power import _by_distinct_columns
from lusee_sim.string import BACKEND_ENV

HAVE_NUMBA = importlib.util.find_spec("numba") is not None


def _panel_cos(n_t: int, seed: int) -> np.ndarray:
    """Incidence cosines (n_t, 30) of three flat panels of ten cells each."""
    rng = np.random.default_rng(seed)
    s = rng.normal(size=(n_t, 3))
    s /= np.linalg.norm(s, axis=1, keepdims=True)
    normals = np.repeat(np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 0.6, 0.8]]), 10, axis=0)
    return np.clip(s @ normals.T, 0.0, 1.0)


def _iam(c: np.ndarray) -> np.ndarray:
    return iam(aoi_deg_from_cos(c), "measured")


def test_iam_by_distinct_columns_is_the_same_floats():
    cos = _panel_cos(500, seed=3)
    calls = []

    def fn(c):
        calls.append(c.shape)
        return _iam(c)

    np.testing.assert_array_equal(_by_distinct_columns(fn, cos), _iam(cos))
    assert calls == [(500, 3)]  # three panels: three columns evaluated
    # a column that differs only on a row the sample skips: found by the full check
    odd = cos.copy()
    odd[7, 4] = 0.5 if odd[7, 4] != 0.5 else 0.25
    calls.clear()
    np.testing.assert_array_equal(_by_distinct_columns(fn, odd), _iam(odd))
    assert calls == [(500, 30)]
    # distinct columns everywhere, one row, one column: the plain call
    rng = np.random.default_rng(1)
    for a in (rng.uniform(0, 1, (40, 30)), cos[:1], cos[:, :1]):
        np.testing.assert_array_equal(_by_distinct_columns(_iam, a), _iam(a))


@pytest.mark.skipif(not HAVE_NUMBA, reason="numba is not installed")
def test_compiled_photocurrent_factor_is_the_numpy_floats(monkeypatch):
    corr = E.SingleDiodeCorrection(
        temperature_C=np.array([-200.0, -150.0, -100.0, 0.0, 28.0, 100.0, 150.0]),
        irradiance_W_m2=np.array([1.0, 100.0, 500.0, 1361.0, 1500.0]),
        factor=np.random.default_rng(2).uniform(0.9, 1.1, (7, 5)),
    )
    rng = np.random.default_rng(4)
    t = rng.uniform(-230.0, 180.0, (300, 26))
    g = rng.uniform(0.0, 1700.0, (300, 26))
    t[:, :13] = 28.0  # runs of equal values (the kernel reuses their index)
    g[:, 20:] = 1361.0
    t[0, :7] = corr.temperature_C  # the nodes themselves, and beyond the grid
    g[1, :5] = corr.irradiance_W_m2
    g[2] = 0.0
    t[3] = -1e4
    g[3] = 1e5
    fast = corr.photocurrent_factor(t, g)
    assert E._bilinear_kernel() is not None
    monkeypatch.setenv(BACKEND_ENV, "numpy")
    assert E._bilinear_kernel() is None
    slow = corr.photocurrent_factor(t, g)
    np.testing.assert_array_equal(fast, slow)
    # and the loop itself, run by Python, on the same inputs
    out = np.empty(t.size)
    E._build_bilinear(lambda f: f)(
        corr.temperature_C, corr.irradiance_W_m2, corr.factor, t.ravel(), g.ravel(), out
    )
    np.testing.assert_array_equal(out.reshape(t.shape), slow)
    # clamped outside the grid, exact at the nodes
    assert slow[3, 0] == corr.factor[0, -1]
    ti, gi = np.meshgrid(np.arange(7), np.arange(5), indexing="ij")
    at_nodes = corr.photocurrent_factor(
        np.repeat(corr.temperature_C[ti.ravel()], 40),
        np.repeat(corr.irradiance_W_m2[gi.ravel()], 40),
    )
    np.testing.assert_allclose(at_nodes, np.repeat(corr.factor.ravel(), 40), rtol=1e-15)


def test_diode_state_with_row_temperatures_equals_the_elementwise_one():
    """A string's cells share their panel's temperature: the temperature terms are
    then computed once per row, and must equal the elementwise computation to
    the bit (rows below the size threshold take the plain path)."""
    from lusee_sim.cell import _ROW_TERMS_MIN_SIZE, diode_parameters_at, fit_single_diode

    sdp = fit_single_diode()

    rng = np.random.default_rng(4)
    rows, n = 600, 13
    assert rows * n >= _ROW_TERMS_MIN_SIZE
    g = rng.uniform(0.0, 1400.0, (rows, n))
    t = np.repeat(rng.uniform(-180.0, 120.0, (rows, 1)), n, axis=1)
    fast = diode_parameters_at(sdp, g, t)
    for r in range(0, rows, 37):
        plain = diode_parameters_at(sdp, g[r : r + 1], t[r : r + 1])
        for name in ("photocurrent_A", "log_saturation_current", "nNsVth_V",
                     "resistance_shunt_ohm", "resistance_series_ohm"):  # fmt: skip
            np.testing.assert_array_equal(getattr(fast, name)[r : r + 1], getattr(plain, name))
    # one cell at another temperature: the general path, the same floats
    t2 = t.copy()
    t2[5, 3] += 1.0
    mixed = diode_parameters_at(sdp, g, t2)
    np.testing.assert_array_equal(mixed.nNsVth_V[:5], fast.nNsVth_V[:5])
    assert mixed.nNsVth_V[5, 3] != fast.nNsVth_V[5, 3]
