"""The misalignment sweep's machinery: the LUT cache, the batched engine against the
per-attitude chain, and a Dask cluster of separate processes that receives the LUT once.

A coarse LUT (12 x 9 directions, well under a second) and 6 h steps keep the file
short; accuracy of the table itself is tests/test_lut.py's business.
"""

from __future__ import annotations

import subprocess
import sys
import time
import warnings

import numpy as np
import pandas as pd
import pytest

from lusee import trades
from lusee.scenario import default_scenario
from lusee_geom import lut as lutmod
from lusee_geom.cache import CacheWarning, ResultCache
from lusee_geom.errors import InputError
from lusee_geom.shading import ShadowScene

COARSE_AZ = np.arange(0.0, 360.0, 30.0)
COARSE_EL = np.array([-20.0, -5.0, 0.0, 2.0, 5.0, 10.0, 20.0, 45.0, 90.0])
STEP = "6h"


@pytest.fixture(scope="module")
def scenario():
    """The default scenario cut to its one lunar day (sunrise 2026-01-10 20:52 UTC,
    356.5 h of daylight) with the 12 h margins of a day's energy."""
    return default_scenario().with_overrides(
        {"time.start": "2026-01-10T06:00", "time.stop": "2026-01-26T06:00"}, "test"
    )


@pytest.fixture(scope="module")
def scene(scenario):
    return ShadowScene.from_assembly(scenario.assembly(), scenario.layout(), 0.0)


@pytest.fixture(scope="module")
def coarse(scene):
    return lutmod.build_lut(scene, COARSE_AZ, COARSE_EL)


# --- the LUT cache ------------------------------------------------------------------------


def test_cached_lut_hits_with_the_same_inputs_only(scene, coarse, tmp_path):
    cache = ResultCache(tmp_path)
    first, hit = lutmod.cached_lut(scene, COARSE_AZ, COARSE_EL, cache=cache)
    assert not hit
    np.testing.assert_array_equal(first.lit_fraction, coarse.lit_fraction)  # as built
    again, hit = lutmod.cached_lut(scene, COARSE_AZ, COARSE_EL, cache=cache)
    assert hit
    np.testing.assert_array_equal(again.lit_fraction, first.lit_fraction)
    assert again.metadata == first.metadata
    assert list(again.cell_id) == list(first.cell_id)
    # another grid, another turntable angle (other posed geometry), another sun model
    # or method: other keys
    key = lutmod.lut_cache_key(scene, COARSE_AZ, COARSE_EL)
    assert key != lutmod.lut_cache_key(scene, COARSE_AZ[::2], COARSE_EL)
    turned = ShadowScene.from_assembly(
        default_scenario().assembly(), default_scenario().layout(), 30.0
    )
    assert key != lutmod.lut_cache_key(turned, COARSE_AZ, COARSE_EL)
    assert key != lutmod.lut_cache_key(scene, COARSE_AZ, COARSE_EL, sun_disk="disk")
    assert key != lutmod.lut_cache_key(scene, COARSE_AZ, COARSE_EL, method="sampled")
    _, hit = lutmod.cached_lut(turned, COARSE_AZ, COARSE_EL, cache=cache)
    assert not hit


def test_cached_lut_rebuilds_a_damaged_or_foreign_entry(scene, coarse, tmp_path):
    cache = ResultCache(tmp_path)
    lutmod.cached_lut(scene, COARSE_AZ, COARSE_EL, cache=cache)
    key = lutmod.lut_cache_key(scene, COARSE_AZ, COARSE_EL)
    path = cache.path(key, lutmod.LUT_CACHE_KIND)
    raw = bytearray(path.read_bytes())
    raw[len(raw) // 2] ^= 0xFF  # one flipped byte inside the compressed arrays
    path.write_bytes(bytes(raw))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        lut, hit = lutmod.cached_lut(scene, COARSE_AZ, COARSE_EL, cache=cache)
    assert not hit and any(issubclass(w.category, CacheWarning) for w in caught)
    np.testing.assert_array_equal(lut.lit_fraction, coarse.lit_fraction)
    # a well-formed entry under the key that is not this scene's table (other cells'
    # lit fractions): verified on read against the scene's hashes, and rebuilt
    forged = dict(cache.get(key, lutmod.LUT_CACHE_KIND))
    meta = lut.metadata | {"scene_geometry_sha256": "0" * 64}
    import json

    forged["metadata_json"] = np.array(json.dumps(meta))
    forged["lit_fraction"] = np.zeros_like(forged["lit_fraction"])
    cache.put(key, lutmod.LUT_CACHE_KIND, forged)
    lut, hit = lutmod.cached_lut(scene, COARSE_AZ, COARSE_EL, cache=cache)
    assert not hit
    np.testing.assert_array_equal(lut.lit_fraction, coarse.lit_fraction)
    assert lutmod.cached_lut(scene, COARSE_AZ, COARSE_EL, cache=cache)[1]


# --- the batched engine -------------------------------------------------------------------

#: Batched against per-attitude energies [relative]: the only difference is the panel
#: temperature integrator's substep count, shared within a batch (measured 2e-8 at 15 min).
BATCH_RTOL = 1e-6


def test_batched_engine_matches_the_per_attitude_chain(scenario, coarse):
    grid = dict(yaw_deg=(-10.0, 0.0), pitch_deg=(0.0, 8.0), roll_deg=-6.0)
    kw = dict(lut=coarse, step=STEP, keep_series=True)
    ref = trades.misalignment_trade(scenario, **grid, engine="per-attitude", **kw)
    got = trades.misalignment_trade(scenario, **grid, engine="batched", batch_size=2, **kw)
    a, b = ref.frame.set_index("label"), got.frame.set_index("label").loc[ref.frame["label"]]
    for col in ("energy_day_Wh", "window_energy_Wh", "dawn_energy_Wh", "dusk_energy_Wh"):
        np.testing.assert_allclose(b[col], a[col], rtol=BATCH_RTOL, err_msg=col)
    # the sunlight blocked depends on geometry only: the same sums in another order
    for col in ("shadow_loss", "shadow_loss_top"):
        np.testing.assert_allclose(b[col], a[col], rtol=1e-12, atol=1e-15, err_msg=col)
    peak = max(float(p.max()) for p in ref.series.values())
    for label, power in ref.series.items():
        np.testing.assert_allclose(got.series[label], power, rtol=0, atol=1e-6 * peak)
    assert got.summary()["worst_case"] == ref.summary()["worst_case"]
    assert len(ref.frame) == 5  # the aligned case is added to the grid
    assert got.info["engine"] == "batched" and got.info["n_tasks"] == 3


# --- a Dask cluster of separate processes ---------------------------------------------------


@pytest.fixture(scope="module")
def dask_cluster(tmp_path_factory):
    """``dask scheduler`` and two single-threaded ``dask worker`` processes on 127.0.0.1."""
    pytest.importorskip("distributed")
    # the `dask scheduler` / `dask worker` commands of THIS interpreter (a `dask` on
    # PATH may belong to another environment, with another lusee or string backend)
    py = [sys.executable, "-m"]
    scheduler = [*py, "distributed.cli.dask_scheduler"]
    worker = [*py, "distributed.cli.dask_worker"]
    d = tmp_path_factory.mktemp("dask")
    sched_file = d / "scheduler.json"
    common = ["--no-dashboard"]
    where = ["--host", "127.0.0.1"]
    threads = ["--nworkers", "2", "--nthreads", "1"]
    procs = [
        subprocess.Popen(
            [*scheduler, *where, "--port", "0", "--scheduler-file", str(sched_file), *common],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
    ]
    try:
        deadline = time.monotonic() + 60
        while not sched_file.exists() and time.monotonic() < deadline:
            time.sleep(0.2)
        assert sched_file.exists(), "the dask scheduler did not start"
        procs.append(
            subprocess.Popen(
                [*worker, "--scheduler-file", str(sched_file), *where, *threads, *common],
                stdout=subprocess.DEVNULL,
                stderr=subprocess.DEVNULL,
            )
        )
        import json

        address = json.loads(sched_file.read_text())["address"]
        assert address.startswith("tcp://127.0.0.1:")
        yield address
    finally:
        for p in reversed(procs):
            p.terminate()
        for p in reversed(procs):
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()


def test_dask_cluster_sweep_identical_and_lut_sent_once(scenario, coarse, dask_cluster):
    from lusee.executors import get_executor

    grid = dict(yaw_deg=(-10.0, 0.0, 10.0), pitch_deg=0.0, roll_deg=0.0)
    kw = dict(lut=coarse, step=STEP, batch_size=1, keep_series=True)
    serial = trades.misalignment_trade(scenario, **grid, **kw)
    with get_executor("dask", scheduler=dask_cluster) as ex:
        ex.client.wait_for_workers(2, timeout=60)
        pids = set(ex.client.run(lambda: __import__("os").getpid()).values())
        assert len(pids) == 2  # two separate worker processes, neither of them this one
        import os

        assert os.getpid() not in pids
        remote = trades.misalignment_trade(scenario, **grid, executor=ex, **kw)
    pd.testing.assert_frame_equal(serial.frame, remote.frame, check_exact=True)
    for label, power in serial.series.items():
        np.testing.assert_array_equal(remote.series[label], power)
    info = remote.info
    assert info["executor"] == "dask" and info["n_tasks"] == 3
    # every task on a worker used that worker's one copy of the table (one object per
    # process), so the table crossed the wire once per worker, not once per task
    assert info["lut_copies_per_worker"] == 1
    assert info["n_tasks"] > info["n_workers_used"] >= 1
    assert set(info["worker_pids"]) <= pids


def test_misalignment_summary_covers_the_grid_per_panel(scenario, coarse):
    res = trades.misalignment_trade(
        scenario, (-10.0, 10.0), 0.0, (-10.0, 0.0, 10.0), lut=coarse, step=STEP
    )
    f, s = res.frame, res.summary()
    panels = ("top", "east", "west")
    # the panels' energies add up to the total
    total = sum(f[f"energy_day_{p}_Wh"] for p in panels)
    np.testing.assert_allclose(total, f["energy_day_Wh"], rtol=1e-12)
    assert set(s["worst_by_panel"]) == set(panels)
    for p in panels:
        w = s["worst_by_panel"][p]
        dec = f[f"decrement_{p}"]
        assert w["worst_decrement"] == dec.max()
        assert w["worst_case"] == f.loc[dec.idxmax(), "label"]
        assert w["best_decrement"] == dec.min() <= w["median_decrement"] <= dec.max()
    # rolling about the north axis tilts the side panels: one panel gains where the
    # other loses, so the worst attitude differs between East and West
    east, west = s["worst_by_panel"]["east"], s["worst_by_panel"]["west"]
    assert east["worst_case"] != west["worst_case"]
    assert east["best_decrement"] < 0 < east["worst_decrement"]
    g = s["grid"]
    assert g["n_attitudes"] == len(f) == 7  # 2 x 1 x 3 and the aligned case
    assert g["decrement_max"] == s["worst_decrement"] == f["decrement"].max()
    assert g["decrement_min"] <= g["decrement_median"] <= g["decrement_p95"] <= g["decrement_max"]
    assert g["roll_deg"] == [-10.0, 0.0, 10.0]


def test_local_pool_sweep_identical_and_lut_sent_once(scenario, coarse):
    from lusee.executors import get_executor

    grid = dict(yaw_deg=10.0, pitch_deg=0.0, roll_deg=0.0)  # and the aligned case
    kw = dict(lut=coarse, step=STEP, batch_size=1)
    serial = trades.misalignment_trade(scenario, **grid, **kw)
    with get_executor("local", workers=2) as ex:
        local = trades.misalignment_trade(scenario, **grid, executor=ex, **kw)
    pd.testing.assert_frame_equal(serial.frame, local.frame, check_exact=True)
    info = local.info
    assert info["executor"] == "local" and info["n_tasks"] == 2
    assert info["lut_copies_per_worker"] == 1  # given to each worker process at start-up
    import os

    assert os.getpid() not in info["worker_pids"]


def _panel_forcing(n_t: int, n_p: int):
    """A lunar-day-like forcing at 15 min steps: a sine of irradiance (with a short
    eclipse) on panels of different gains and tilts, the regolith following it."""
    rng = np.random.default_rng(3)
    s = np.sin(np.linspace(-0.3, 3.4, n_t))
    e = np.clip(1361.0 * s[:, None] * rng.uniform(0.2, 1.0, (1, n_p)), 0.0, None)
    e[n_t // 3 : n_t // 3 + 4] = 0.0
    return np.arange(n_t) * 900.0, e, 100.0 + 280.0 * np.clip(s, 0.0, None)


@pytest.mark.parametrize("compiled", [False, True])
def test_panel_temperature_kernel_matches_the_numpy_integrator(monkeypatch, compiled):
    """The substep loop as a scalar kernel (run by Python, and compiled when numba is
    installed) against the vectorised loop: the same substeps, so the same temperatures
    to rounding (1e-9 K over a lunar day)."""
    from lusee_sim import panel_thermal as P

    if compiled:
        pytest.importorskip("numba")
        monkeypatch.setenv("LUSEE_SIM_BACKEND", "numba")
    n_t = 1500 if compiled else 300
    t, e, tg = _panel_forcing(n_t, 12)
    kw = {"electrical_power_W_m2": 0.28 * e}
    elev = np.linspace(0.0, 90.0, 12)
    if not compiled:
        monkeypatch.setattr(P, "_integrator", lambda: P._build_integrator(lambda f: f))
    fast = P.panel_temperature_K(t, e, tg, elev, **kw)
    monkeypatch.setenv("LUSEE_SIM_BACKEND", "numpy")
    monkeypatch.setattr(P, "_integrator", lambda: None)
    ref = P.panel_temperature_K(t, e, tg, elev, **kw)
    assert ref.min() < 250.0 and ref.max() > 330.0  # cold and hot panels both covered
    np.testing.assert_allclose(fast, ref, rtol=0, atol=1e-9)
    with pytest.raises(InputError, match="electrical_power_W_m2"):
        P.panel_temperature_K(t, e, tg, elev, electrical_power_W_m2=-e)


_NO_COMPILE_IN_TASKS = r"""
import gc, json, os, sys, tempfile
os.environ["LUSEE_CACHE_DIR"] = tempfile.mkdtemp()
import numba
from lusee import trades
from lusee.scenario import default_scenario
from lusee_geom.lut import build_lut_for_assembly

def signatures():
    return {f"{o.py_func.__qualname__}@{id(o)}": len(o.signatures) for o in gc.get_objects()
            if isinstance(o, numba.core.registry.CPUDispatcher)}

trades._compile_kernels()
before = signatures()
sc = default_scenario().with_overrides(
    {"time.start": "2026-01-10T06:00", "time.stop": "2026-01-26T06:00"}, "test")
lut = build_lut_for_assembly(sc.assembly(), sc.layout(), 0.0, az_deg=range(0, 360, 30),
                             el_deg=range(-20, 91, 10))
trades.misalignment_trade(sc, (-10.0, 0.0, 10.0), 0.0, 0.0, lut=lut, step="6h", batch_size=1)
after = signatures()
print(json.dumps({k: [before.get(k), n] for k, n in after.items() if before.get(k) != n}))
"""


def test_the_workers_compile_every_kernel_before_their_tasks():
    """``trades._compile_kernels`` (what every Dask worker runs before its tasks) makes
    every numba signature a trade's tasks then use: a compilation inside a task holds
    the worker's GIL for seconds, and Dask then fetched the broadcast table twice. Each
    kernel's callers hand it writable C-contiguous arrays (numba's array type includes
    the read-only flag). Run in a fresh process, where nothing was compiled before."""
    pytest.importorskip("numba", reason="the compiled kernels need numba (the fast extra)")
    import json

    out = subprocess.run(
        [sys.executable, "-c", _NO_COMPILE_IN_TASKS],
        capture_output=True,
        text=True,
        timeout=600,
        check=True,
    )
    new = json.loads(out.stdout.strip().splitlines()[-1])
    assert new == {}, f"compiled inside the trade's tasks: {new}"
