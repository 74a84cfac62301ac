"""Incidence-angle modifier against pvlib's own functions and the measured table."""

from __future__ import annotations

import numpy as np
import pytest
from lusee_sim.iam import MEASURED_AOI_DEG, MEASURED_IAM, aoi_deg_from_cos, iam, measured_iam

from lusee_geom.errors import InputError

pvlib_iam = pytest.importorskip("pvlib.iam")

AOI = np.array([[0.0, 10.0, 35.0], [55.0, 70.0, 80.0], [85.0, 89.9, 90.0]])


@pytest.mark.parametrize(
    ("model", "params"),
    [
        ("physical", {}),
        ("physical", {"n": 1.3, "K": 2.0, "L": 0.001}),
        ("ashrae", {"b": 0.031}),
        ("martin_ruiz", {"a_r": 0.0839}),
        ("schlick", {}),
        ("interp", {"theta_ref": [0, 70, 80, 85, 90], "iam_ref": [1, 0.956, 0.833, 0.68, 0]}),
    ],
)
def test_pvlib_models_are_pvlib_numbers(model, params):
    got = iam(AOI, model, **params)
    want = np.asarray(getattr(pvlib_iam, model)(AOI, **params), dtype=float)
    assert got.shape == AOI.shape
    # identical below 90 deg; at 90 deg every model is 0 (pvlib gives 0 or ~1e-16)
    np.testing.assert_allclose(got[AOI < 90], want[AOI < 90], rtol=0, atol=1e-12)
    assert np.all(got[AOI >= 90] == 0.0)


def test_measured_table_points_are_exact():
    got = iam(np.array(MEASURED_AOI_DEG))  # default model
    np.testing.assert_allclose(got, MEASURED_IAM, rtol=0, atol=1e-12)
    np.testing.assert_allclose(iam([70.0, 80.0, 85.0]), [0.956, 0.833, 0.68], atol=1e-12)


def test_measured_is_monotone_bounded_and_zero_at_grazing():
    a = np.linspace(0.0, 180.0, 18001)
    m = measured_iam(a)
    assert np.all(np.diff(m) <= 1e-15)
    assert m[0] == 1.0 and np.all((m >= 0.0) & (m <= 1.0))
    assert np.all(m[a >= 90.0] == 0.0)
    # between two nodes the curve stays between their values (no overshoot)
    x, y = np.array(MEASURED_AOI_DEG), np.array(MEASURED_IAM)
    for k in range(x.size - 1):
        seg = m[(a >= x[k]) & (a <= x[k + 1])]
        assert seg.max() <= y[k] + 1e-12 and seg.min() >= y[k + 1] - 1e-12
    # approaching 90 deg it goes to 0 continuously
    assert measured_iam(89.99) < 0.01


def test_cosine_model_and_aoi_helper():
    np.testing.assert_array_equal(iam([0.0, 60.0, 89.0, 90.0, 120.0], "cosine"), [1, 1, 1, 0, 0])
    np.testing.assert_allclose(aoi_deg_from_cos([1.0, 0.5, 0.0, -1.0]), [0, 60, 90, 180])


def test_bad_inputs_name_the_field():
    with pytest.raises(InputError, match="model"):
        iam(10.0, "fresnel")
    with pytest.raises(InputError, match="aoi_deg"):
        iam([np.nan])
    with pytest.raises(InputError, match="aoi_deg"):
        iam([-1.0])
    with pytest.raises(InputError, match="iam_ref"):
        measured_iam(10.0, aoi_ref_deg=[0, 45, 90], iam_ref=[1.0, 1.1, 0.0])
    with pytest.raises(InputError, match="model"):
        iam(10.0, "ashrae", c=1.0)
