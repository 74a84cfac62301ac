"""Misalignment-sweep benchmark (issue 11): the LUT (cold and cached) and the sweep.

Run from the repository root::

    python bench/sweep.py             # 3 repeats of a 3 x 3 x 2 sweep at 15 min
    python bench/sweep.py --quick     # 1 repeat of a 2 x 2 x 1 sweep
    python bench/sweep.py --full      # also the 21^3 sweep itself (local executor)
    python bench/sweep.py --cad open-1000000   # also the LUT of a CAD-scale assembly

Options: ``--repeats N``, ``--step 15min``, ``--workers W`` (for ``--full``).

Measured in the same run, on the default scenario (one lunar cycle, 104 cells,
the electrical model and the panel temperature model):

* ``lut cold``: :func:`lusee_geom.lut.cached_lut_for_assembly` on an empty cache
  (a private directory), i.e. the build plus the store; ``lut cached``: the same
  call again (read and verify).
* ``per-attitude``: the previous code path (``engine="per-attitude"``: one
  :class:`lusee.chain.ModelChain` per attitude), serial; ``batched``: the default
  engine, serial, on the same attitudes; their per-attitude times and ratio, and
  the largest relative difference of ``energy_day_Wh`` between the two.
* where the batched time goes (one profiled run): string MPP, panel temperature,
  LUT interpolation, the rest.
* with ``--cad CASE`` (a bench/cad_meshes.py case, e.g. ``open-1000000``): the
  LUT of that assembly (``cached_lut(scene, method=--cad-method)``), cold and cached.
* the 21^3 sweep: extrapolated from the batched per-attitude time (serial, and
  divided by the worker count for the local executor); measured with ``--full``.

Prints a table (min / median of the repeats) and writes bench/results/sweep.json
(not in git). The machine is shared: the load average is printed at the start
and end. Speed never changes the exit status; an energy difference above 1e-6
between the two engines does (exit 1).
"""

from __future__ import annotations

import argparse
import cProfile
import json
import os
import pstats
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
RESULTS = HERE / "results"

#: Goal of issue 11: the 21^3 sweep at 15 min in at most 5 min on this machine.
GOAL_SWEEP_S = 300.0
#: Goal of issue 11 for the LUT of the 1 M-triangle assembly (see bench/cad.py).
GOAL_LUT_S = 120.0
N_FULL = 21**3


def _stat(ts: list[float]) -> dict:
    return {"min_s": min(ts), "median_s": statistics.median(ts), "runs_s": ts}


def _profile_split(fn) -> dict[str, float]:
    pr = cProfile.Profile()
    pr.enable()
    t0 = time.perf_counter()
    fn()
    total = time.perf_counter() - t0
    pr.disable()
    st = pstats.Stats(pr).stats
    cum = {}
    for (file, _, name), (_, _, _, ct, _) in st.items():
        key = f"{Path(file).parent.name}/{Path(file).name}:{name}"
        cum[key] = max(cum.get(key, 0.0), ct)
    parts = {
        "string MPP": cum.get("sim/string.py:string_mpp", 0.0),
        "panel temperature": cum.get("sim/panel_thermal.py:cell_temperature_C", 0.0),
        "LUT interpolation": cum.get("lusee_geom/lut.py:lit_fraction_at", 0.0),
    }
    parts["rest"] = max(0.0, total - sum(parts.values()))
    return {"total_s": total, **{k: v for k, v in parts.items()}}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--full", action="store_true", help="also run the 21^3 sweep")
    ap.add_argument("--repeats", type=int, default=None)
    ap.add_argument("--step", default="15min")
    ap.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--cad", metavar="CASE", help="also the LUT of a bench/cad_meshes.py case")
    ap.add_argument("--cad-method", default="auto", choices=("auto", "sampled", "exact"))
    args = ap.parse_args(argv)
    repeats = args.repeats or (1 if args.quick else 3)

    os.environ["LUSEE_CACHE_DIR"] = tempfile.mkdtemp(prefix="lusee-bench-sweep-")
    from lusee import trades
    from lusee.scenario import default_scenario
    from lusee_geom.cache import ResultCache
    from lusee_geom.lut import cached_lut_for_assembly

    print(f"load average at start: {os.getloadavg()}", flush=True)
    sc = default_scenario()
    out: dict = {"step": args.step, "repeats": repeats, "load_start": os.getloadavg()}

    # --- the LUT: cold (empty cache) and cached
    cold, cached = [], []
    lut = None
    for k in range(repeats):
        cache = ResultCache(Path(os.environ["LUSEE_CACHE_DIR"]) / f"r{k}")
        t0 = time.perf_counter()
        lut, hit = cached_lut_for_assembly(sc.assembly(), sc.layout(), 0.0, cache=cache)
        cold.append(time.perf_counter() - t0)
        assert not hit
        t0 = time.perf_counter()
        again, hit = cached_lut_for_assembly(sc.assembly(), sc.layout(), 0.0, cache=cache)
        cached.append(time.perf_counter() - t0)
        assert hit and np.array_equal(again.lit_fraction, lut.lit_fraction)
    out["lut_cold"], out["lut_cached"] = _stat(cold), _stat(cached)
    print(f"lut cold   {min(cold):7.2f} s (median {statistics.median(cold):.2f})", flush=True)
    print(f"lut cached {min(cached):7.3f} s (median {statistics.median(cached):.3f})", flush=True)

    if args.cad:
        sys.path.insert(0, str(HERE))
        import cad_meshes

        from lusee_geom.layout_generators import default_layout
        from lusee_geom.lut import cached_lut
        from lusee_geom.shading import ShadowScene

        scene = ShadowScene(cad_meshes.load_or_build(args.cad), default_layout())
        cache = ResultCache(Path(os.environ["LUSEE_CACHE_DIR"]) / "cad")
        t0 = time.perf_counter()
        big, hit = cached_lut(scene, cache=cache, method=args.cad_method)
        t_cold = time.perf_counter() - t0
        t0 = time.perf_counter()
        _, hit2 = cached_lut(scene, cache=cache, method=args.cad_method)
        t_hot = time.perf_counter() - t0
        assert not hit and hit2
        out["cad_lut"] = {
            "case": args.cad,
            "triangles": scene.n_triangles,
            "method_used": big.metadata.get("method"),
            "cold_s": t_cold,
            "cached_s": t_hot,
        }
        print(
            f"lut {args.cad} ({scene.n_triangles:,} triangles, {big.metadata.get('method')}): "
            f"cold {t_cold:.1f} s, cached {t_hot:.2f} s (goal {GOAL_LUT_S:.0f} s: "
            f"{'ok' if t_cold <= GOAL_LUT_S else 'MISS'})",
            flush=True,
        )

    # --- the sweep, both engines, same attitudes, serial
    axes = ((-10.0, 0.0), (0.0, 10.0), (0.0,)) if args.quick else (
        (-10.0, 0.0, 10.0), (-10.0, 0.0, 10.0), (0.0, 10.0))  # fmt: skip
    n_att = len(axes[0]) * len(axes[1]) * len(axes[2])
    times: dict[str, list[float]] = {"per-attitude": [], "batched": []}
    frames = {}
    for _ in range(repeats):
        for engine in times:
            t0 = time.perf_counter()
            res = trades.misalignment_trade(sc, *axes, lut=lut, step=args.step, engine=engine)
            times[engine].append((time.perf_counter() - t0) / n_att)
            frames[engine] = res.frame
    a = frames["per-attitude"].set_index("label")["energy_day_Wh"]
    b = frames["batched"].set_index("label")["energy_day_Wh"].loc[a.index]
    diff = float(np.max(np.abs(b - a) / np.abs(a)))
    out["n_attitudes"] = n_att
    out["per_attitude"] = {k: _stat(v) for k, v in times.items()}
    ratio = min(times["per-attitude"]) / min(times["batched"])
    out["speedup_min"] = ratio
    out["energy_max_rel_diff"] = diff
    print(f"\nsweep of {n_att} attitudes at {args.step}, serial, seconds per attitude:")
    for k, v in times.items():
        print(f"  {k:13s} min {min(v):6.3f}  median {statistics.median(v):6.3f}", flush=True)
    print(f"  speed-up (min / min): {ratio:.2f}x; energy max rel. difference {diff:.1e}")

    split = _profile_split(lambda: trades.misalignment_trade(sc, *axes, lut=lut, step=args.step))
    out["batched_profile_s"] = split
    print("  batched, where the time goes (one profiled run):")
    for k, v in split.items():
        if k != "total_s":
            print(f"    {k:18s} {v:6.2f} s  ({v / split['total_s']:.0%})")

    per = min(times["batched"])
    est_serial = per * N_FULL
    est_local = est_serial / max(1, args.workers)
    out["full_estimate_s"] = {"serial": est_serial, f"local_{args.workers}": est_local}
    print(
        f"\n21^3 = {N_FULL} attitudes at {args.step}: about {est_serial / 60:.0f} min serial, "
        f"{est_local / 60:.0f} min on {args.workers} local workers "
        f"(goal {GOAL_SWEEP_S / 60:.0f} min: {'ok' if est_local <= GOAL_SWEEP_S else 'MISS'})"
    )
    if args.full:
        ax = np.linspace(-10.0, 10.0, 21)
        t0 = time.perf_counter()
        res = trades.misalignment_trade(
            sc, ax, ax, ax, "local", lut=lut, step=args.step, progress=True
        )
        out["full_s"] = time.perf_counter() - t0
        print(f"21^3 measured: {out['full_s'] / 60:.1f} min ({len(res.frame)} cases)")
    out["load_end"] = os.getloadavg()
    print(f"load average at end: {os.getloadavg()}")
    RESULTS.mkdir(parents=True, exist_ok=True)
    (RESULTS / "sweep.json").write_text(json.dumps(out, indent=2) + "\n")
    return 1 if diff > 1e-6 else 0


if __name__ == "__main__":
    sys.exit(main())
