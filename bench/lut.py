"""Shading-LUT benchmark (issue 11): cold and cached tables, built-in and CAD-scale.

Run from the repository root::

    python bench/lut.py                       # 3 repeats; CAD case open-1000000
    python bench/lut.py --quick               # 1 repeat
    python bench/lut.py --cad wt-100000       # another bench/cad_meshes.py case

Options: ``--repeats N``, ``--cad CASE`` (``none`` to skip), ``--baseline-stride K``
(``0`` to skip the baseline).

Measured in the same run, wall and process CPU seconds (``time.process_time``:
all threads of this process), min / median of the repeats:

* ``builtin cold``: :func:`lusee_geom.lut.cached_lut_for_assembly` of the default
  scenario's assembly (``builtin:lusee_night``, ``method="exact"``) on an empty
  cache (a private directory): the build plus the store; ``builtin cached``: the
  same call again (read and verify).
* ``CASE cold`` / ``CASE cached``: :func:`lusee_geom.lut.cached_lut` of the CAD
  case with ``method="sampled"`` (the table's node resolution,
  :data:`lusee_geom.lut.LUT_SAMPLED_GRID_MM` and
  :data:`~lusee_geom.lut.LUT_SAMPLED_EDGE_TOL_MM`).
* baseline: on every ``K``-th azimuth of the default grid (all elevations), the
  previous node method (``compute_shading(method="sampled")`` at the engine's
  defaults, 2 mm grid, 1e-3 mm edge tolerance) against the table's node method on
  the same directions: times, ratio, rays, and the node difference (max, RMS) in
  lit-fraction units.

Prints a table and writes bench/results/lut.json (not in git). The machine is
shared: the load average is printed at the start and end. Speed never changes
the exit status.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
RESULTS = HERE / "results"

#: Goal of issue 11 for the cold LUT of the 1 M-triangle assembly [s].
GOAL_LUT_S = 120.0


def _timed(fn):
    """``(result, wall [s], cpu [s])`` of ``fn()``."""
    w0, c0 = time.perf_counter(), time.process_time()
    out = fn()
    return out, time.perf_counter() - w0, time.process_time() - c0


def _stat(wall: list[float], cpu: list[float]) -> dict:
    return {
        "wall_min_s": min(wall),
        "wall_median_s": statistics.median(wall),
        "cpu_min_s": min(cpu),
        "cpu_median_s": statistics.median(cpu),
        "wall_s": wall,
        "cpu_s": cpu,
    }


def _line(name: str, st: dict) -> str:
    return (
        f"{name:28s} wall {st['wall_min_s']:8.2f} s (median {st['wall_median_s']:8.2f})"
        f"   cpu {st['cpu_min_s']:8.2f} s (median {st['cpu_median_s']:8.2f})"
    )


def _cold_cached(build, repeats: int, root: Path, tag: str) -> tuple[dict, dict, object]:
    """Cold (empty cache) and cached timings of ``build(cache) -> (lut, hit)``."""
    from lusee_geom.cache import ResultCache

    cw, cc, hw, hc = [], [], [], []
    lut = None
    for k in range(repeats):
        cache = ResultCache(root / f"{tag}-{k}")
        (lut, hit), w, c = _timed(lambda cache=cache: build(cache))
        assert not hit
        cw.append(w)
        cc.append(c)
        (again, hit), w, c = _timed(lambda cache=cache: build(cache))
        assert hit and np.array_equal(again.lit_fraction, lut.lit_fraction)
        hw.append(w)
        hc.append(c)
    return _stat(cw, cc), _stat(hw, hc), lut


def _baseline(scene, stride: int, repeats: int) -> dict:
    """The previous node method against the table's on every ``stride``-th azimuth."""
    from lusee_geom.frames import vector_from_az_el
    from lusee_geom.lut import (
        _node_kwargs,
        default_azimuth_grid_deg,
        default_elevation_grid_deg,
    )
    from lusee_geom.shading import compute_shading

    az = default_azimuth_grid_deg()[::stride]
    a, e = np.meshgrid(az, default_elevation_grid_deg(), indexing="ij")
    s = vector_from_az_el(a, e).reshape(-1, 3)
    runs = {}
    for name, kw in (("previous", {}), ("lut nodes", _node_kwargs("sampled"))):
        wall, cpu = [], []
        for _ in range(repeats):
            got, w, c = _timed(lambda kw=kw: compute_shading(scene, s, method="sampled", **kw))
            wall.append(w)
            cpu.append(c)
        runs[name] = (got, _stat(wall, cpu))
    old, new = runs["previous"][0].lit_fraction, runs["lut nodes"][0].lit_fraction
    d = np.abs(new - old)
    return {
        "n_directions": len(s),
        "stride": stride,
        "previous": runs["previous"][1],
        "lut_nodes": runs["lut nodes"][1],
        "rays_previous": int(runs["previous"][0].rays_traced),
        "rays_lut_nodes": int(runs["lut nodes"][0].rays_traced),
        "ratio_wall": runs["previous"][1]["wall_min_s"] / runs["lut nodes"][1]["wall_min_s"],
        "ratio_cpu": runs["previous"][1]["cpu_min_s"] / runs["lut nodes"][1]["cpu_min_s"],
        "node_diff_max": float(d.max()),
        "node_diff_rms": float(np.sqrt(np.mean(d**2))),
        "node_diff_over_1e-3": int((d > 1e-3).sum()),
        "n_nodes": int(d.size),
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="1 repeat")
    ap.add_argument("--repeats", type=int, default=None, help="repeats (default 3, quick 1)")
    ap.add_argument("--cad", default="open-1000000", help="bench/cad_meshes.py case or none")
    ap.add_argument(
        "--baseline-stride", type=int, default=10, help="every K-th azimuth (0: no baseline)"
    )
    args = ap.parse_args(argv)
    repeats = args.repeats or (1 if args.quick else 3)
    root = Path(tempfile.mkdtemp(prefix="lusee-bench-lut-"))
    os.environ["LUSEE_CACHE_DIR"] = str(root)

    from lusee.scenario import default_scenario
    from lusee_geom.lut import (
        LUT_SAMPLED_EDGE_TOL_MM,
        LUT_SAMPLED_GRID_MM,
        cached_lut,
        cached_lut_for_assembly,
    )

    out: dict = {"repeats": repeats, "load_start": os.getloadavg(), "cpus": os.cpu_count()}
    print(f"load average at start: {out['load_start']} ({os.cpu_count()} cpus)", flush=True)
    sc = default_scenario()
    assembly, layout = sc.assembly(), sc.layout()
    cold, hot, _ = _cold_cached(
        lambda cache: cached_lut_for_assembly(assembly, layout, 0.0, cache=cache),
        repeats,
        root,
        "builtin",
    )
    out["builtin_cold"], out["builtin_cached"] = cold, hot
    print(_line("builtin cold (exact)", cold), flush=True)
    print(_line("builtin cached", hot), flush=True)

    if args.cad != "none":
        sys.path.insert(0, str(HERE))
        import cad_meshes

        from lusee_geom.layout_generators import default_layout
        from lusee_geom.shading import ShadowScene

        scene = ShadowScene(cad_meshes.load_or_build(args.cad), default_layout())
        # one direction first: the BVH and the proxies are built once per scene
        from lusee_geom.shading import compute_shading

        _, w, c = _timed(lambda: compute_shading(scene, [[0.0, 0.6, 0.8]], method="sampled"))
        out["cad_warmup"] = {"wall_s": w, "cpu_s": c}
        print(f"{args.cad}: {scene.n_triangles:,} triangles; warm-up {w:.2f} s", flush=True)
        cold, hot, big = _cold_cached(
            lambda cache: cached_lut(scene, cache=cache, method="sampled"),
            repeats,
            root,
            "cad",
        )
        out["cad"] = {
            "case": args.cad,
            "triangles": scene.n_triangles,
            "grid_mm": LUT_SAMPLED_GRID_MM,
            "edge_tol_mm": LUT_SAMPLED_EDGE_TOL_MM,
            "cold": cold,
            "cached": hot,
            "error_bound_max": big.metadata.get("sampled_error_bound_max"),
        }
        ok = "ok" if cold["wall_min_s"] <= GOAL_LUT_S else "MISS"
        print(_line(f"{args.cad} cold (sampled)", cold) + f"  goal {GOAL_LUT_S:.0f} s: {ok}")
        print(_line(f"{args.cad} cached", hot), flush=True)
        if args.baseline_stride > 0:
            b = _baseline(scene, args.baseline_stride, repeats)
            out["baseline"] = b
            print(f"baseline on every {b['stride']}th azimuth ({b['n_directions']} directions):")
            print(_line("  previous (2 mm, 1e-3 mm)", b["previous"]))
            print(_line("  lut nodes", b["lut_nodes"]))
            print(
                f"  ratio previous / lut nodes: wall {b['ratio_wall']:.2f}, cpu "
                f"{b['ratio_cpu']:.2f}; rays {b['rays_previous']:,} vs {b['rays_lut_nodes']:,}; "
                f"node difference max {b['node_diff_max']:.2e}, RMS {b['node_diff_rms']:.2e}, "
                f"{b['node_diff_over_1e-3']} of {b['n_nodes']} nodes above 1e-3",
                flush=True,
            )
    out["load_end"] = os.getloadavg()
    print(f"load average at end: {out['load_end']}")
    RESULTS.mkdir(exist_ok=True)
    (RESULTS / "lut.json").write_text(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
