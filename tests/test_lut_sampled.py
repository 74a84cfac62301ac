"""Tables with sampled nodes (CAD-scale assemblies): node error against exact shading,
determinism, the node resolution passed to the engine, metadata and cache keys."""

from __future__ import annotations

import numpy as np
import pytest

from lusee_geom import frames
from lusee_geom import lut as lutmod
from lusee_geom.assembly import load_assembly
from lusee_geom.layout_generators import default_layout
from lusee_geom.lut import build_lut
from lusee_geom.shading import ShadowScene, compute_shading

AZ = np.arange(0.0, 360.0, 30.0)
EL = np.array([-5.0, 0.0, 1.0, 3.0, 7.5, 12.0, 20.0, 45.0, 90.0])

#: Node error allowed here [lit fraction] (measured on these 97 directions: max 4.8e-4,
#: RMS 2.0e-5, 99th percentile 9.6e-5); all far below the table's interpolation RMS
#: (0.007). The module docstring's larger maximum (4.5e-3) is at a node not in this grid.
RMS_TOL = 1e-4
P99_TOL = 5e-4
MAX_TOL = 2e-3


@pytest.fixture(scope="module")
def scene():
    return ShadowScene.from_assembly(load_assembly("builtin:lusee_night"), default_layout())


@pytest.fixture(scope="module")
def sampled_lut(scene):
    return build_lut(scene, AZ, EL, method="sampled")


def _nodes(az, el):
    a, e = np.meshgrid(az, el[np.abs(el) < 90.0], indexing="ij")
    return frames.vector_from_az_el(a.ravel(), e.ravel())


def test_sampled_nodes_against_exact(sampled_lut, scene):
    s = _nodes(AZ, EL)
    exact = compute_shading(scene, s, method="exact").lit_fraction
    got = sampled_lut.lit_fraction[:, :-1].reshape(-1, scene.layout.n_cells)
    err = np.abs(got - exact)
    assert np.sqrt(np.mean(err**2)) < RMS_TOL
    assert np.quantile(err, 0.99) < P99_TOL
    assert err.max() < MAX_TOL
    # shadows exist on these nodes (the comparison is not between two all-lit tables)
    front = exact > 0
    assert ((exact[front] < 0.99) & (exact[front] > 0.01)).sum() > 100
    # the zenith row against exact as well
    zen = compute_shading(scene, [[0.0, 0.0, 1.0]], method="exact").lit_fraction[0]
    assert np.abs(sampled_lut.lit_fraction[0, -1] - zen).max() < MAX_TOL


def test_sampled_nodes_are_deterministic(sampled_lut, scene):
    again = build_lut(scene, AZ, EL, method="sampled")
    np.testing.assert_array_equal(again.lit_fraction, sampled_lut.lit_fraction)


def test_sampled_nodes_use_the_table_resolution(scene, monkeypatch):
    calls = []
    real = lutmod.compute_shading

    def spy(sc, s, **kw):
        calls.append(kw)
        return real(sc, s, **kw)

    monkeypatch.setattr(lutmod, "compute_shading", spy)
    build_lut(scene, AZ[::4], EL[-3:], method="sampled")
    build_lut(scene, AZ[::4], EL[-3:])
    assert calls[0]["grid_mm"] == lutmod.LUT_SAMPLED_GRID_MM
    assert calls[0]["edge_tol_mm"] == lutmod.LUT_SAMPLED_EDGE_TOL_MM
    assert "grid_mm" not in calls[1] and "edge_tol_mm" not in calls[1]  # exact: no knobs


def test_sampled_metadata(sampled_lut):
    m = sampled_lut.metadata
    assert m["method"] == "sampled"
    assert float(m["sampled_grid_mm"]) == lutmod.LUT_SAMPLED_GRID_MM
    assert float(m["sampled_edge_tol_mm"]) == lutmod.LUT_SAMPLED_EDGE_TOL_MM
    assert 0.0 < float(m["sampled_error_bound_max"]) < 0.05
    assert m["node_error"] == lutmod.SAMPLED_NODE_ERROR


def test_exact_metadata_has_no_sampled_entries(scene):
    m = build_lut(scene, AZ[::4], EL[-3:]).metadata
    assert m["method"] == "exact"
    assert not any(k.startswith("sampled_") for k in m) and "node_error" not in m


def test_cache_key_separates_node_resolutions(scene, monkeypatch):
    exact = lutmod.lut_cache_key(scene, AZ, EL)
    sampled = lutmod.lut_cache_key(scene, AZ, EL, method="sampled")
    auto = lutmod.lut_cache_key(scene, AZ, EL, method="auto")
    assert len({exact, sampled, auto}) == 3
    monkeypatch.setattr(lutmod, "LUT_SAMPLED_GRID_MM", 2.0)
    assert lutmod.lut_cache_key(scene, AZ, EL, method="sampled") != sampled
    assert lutmod.lut_cache_key(scene, AZ, EL) == exact  # exact tables: unchanged
    monkeypatch.setattr(lutmod, "LUT_SAMPLED_GRID_MM", 4.0)
    monkeypatch.setattr(lutmod, "LUT_SAMPLED_EDGE_TOL_MM", 1e-3)
    assert lutmod.lut_cache_key(scene, AZ, EL, method="sampled") != sampled
