"""Enclosure thermal model and data volume against closed forms."""

from __future__ import annotations

import numpy as np
import pytest
from lusee_sim.thermal import EnclosureThermal, data_volume, enclosure_temperature_C

from lusee_geom.errors import InputError


def test_equilibria_are_the_design_points():
    m = EnclosureThermal()
    np.testing.assert_allclose(m.equilibrium_C([0, 10, 20, 40], True), [10, 20, 30, 50])
    np.testing.assert_allclose(m.equilibrium_C([0, 10, 20, 30], False), [-10, 5, 10, 15])
    assert m.equilibrium_C(15.0, False) == pytest.approx(7.5)
    assert m.equilibrium_C(40.0, False) == pytest.approx(20.0)  # extrapolated


@pytest.mark.parametrize("step_s", [60.0, 900.0, 3600.0])
def test_relaxation_is_the_exact_exponential_for_any_step(step_s):
    # constant 20 W at night from 30 C: T(t) = 10 + 20 exp(-t / 5000)
    n = int(10 * 3600 / step_s)
    t = enclosure_temperature_C(np.full(n, 20.0), np.zeros(n, bool), step_s, t0_C=30.0)
    times = np.arange(n + 1) * step_s
    np.testing.assert_allclose(t, 10 + 20 * np.exp(-times / 5000.0), atol=1e-9)


def test_bad_thermal_tables():
    with pytest.raises(InputError, match="increasing"):
        EnclosureThermal(day_power_W=(0.0, 0.0, 20.0, 40.0))
    with pytest.raises(InputError, match="time_constant_s"):
        EnclosureThermal(time_constant_s=0.0)


def test_data_volume_bookkeeping_and_capacity():
    step = 900.0
    on = np.array([True] * 8 + [False] * 4)
    passes = np.array([False] * 10 + [True] * 2)
    r = data_volume(on, passes, step)
    produced = (on * 5.0 + 0.1) * step / 1e6
    np.testing.assert_allclose(r.stored_GB[-1] - r.stored_GB[0],
                               produced.sum() - r.lost_GB.sum() - r.downlinked_GB.sum(),
                               rtol=0, atol=1e-15)  # fmt: skip
    assert r.lost_GB.sum() == 0
    np.testing.assert_allclose(r.downlinked_GB[-2:], 20.0 * step / 1e6)
    # a full disk loses what does not fit
    full = data_volume(np.ones(4, bool), np.zeros(4, bool), step, capacity_GB=1e-3,
                       stored0_GB=1e-3)  # fmt: skip
    np.testing.assert_allclose(full.lost_GB, 5.1 * step / 1e6)
    assert full.stored_GB.max() == pytest.approx(1e-3)


def test_scalar_equilibrium_matches_the_vector_one() -> None:
    m = EnclosureThermal()
    p = np.array([0.0, 5.0, 19.9, 40.0, 55.0, 80.0])
    for day in (True, False):
        got = [m.equilibrium_at_C(float(x), day) for x in p]
        np.testing.assert_allclose(got, m.equilibrium_C(p, day), rtol=0, atol=1e-12)
