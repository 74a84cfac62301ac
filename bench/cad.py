"""CAD-scale benchmark of the shadow engine (issue 11).

Run from the repository root::

    python bench/cad.py            # full run (every case, 3 repeats)
    python bench/cad.py --quick    # a reduced run (~1-2 min): small cases, 1 repeat

Options: ``--repeats N``, ``--case NAME`` (repeatable; names below), ``--threads T``,
``--masks-only`` (the 1 mm masks and their raw-embreex baseline alone: no lit
fractions, no exact reference, no 2 mm masks).

Cases (meshes from bench/cad_meshes.py, cached under bench/results/meshes/):
``builtin`` (the 16-part 704-triangle assembly), ``wt-N`` (the deck as watertight
non-convex parts, about N triangles), ``open-N`` (the same with 3 % of the faces
dropped), ``bolts-500`` (500 small watertight parts) and ``bolts-one`` (the same
triangles as one part). Each case runs in its own subprocess (peak memory is
that process's ``ru_maxrss``) over the default scenario's lunar cycle at 15 min
(2881 body-frame sun vectors, ``lusee.chain.ModelChain(default_scenario()).sun``).

Measured per case (min / median of the repeats):

* ``lit``: ``compute_shading(scene, sun)`` with the default ``method="auto"``, and
  the path it chose; its agreement with the exact polygon method (max |lit - exact|
  per cell and step, on every k-th step where exact is affordable; for ``open-N``
  exact shades the open mesh as it is, light passing through its holes).
* ``masks 2 mm`` / ``masks 1 mm``: ``method="rays"`` (proxy-culled); rays traced;
  masks identical to brute force (``cull=False``) on a step subset.
* raw embreex (``embreex.rtcore_scene`` OCCLUDED, float32 contiguous, its own thread
  pool, same chunking): (a) the brute-force rays of every k-th sun-up step,
  extrapolated to the day; (b) the rays the toolkit actually traced (captured from
  its run, up to 60 M, extrapolated by count). Ratios: toolkit / raw, in wall
  seconds and in CPU seconds of the process (all threads), min over the repeats.
  embreex's ``run`` holds the GIL, so (a) and (b) trace on one core whatever the
  thread count; ``rawC(b)`` is the same library through the toolkit's compiled
  loop on every thread (``lusee_geom.raytrace._embree_direct``, with numba; its
  answers must equal embreex's), the toolkit's own overhead.

Prints a table and writes bench/results/cad.json (not in git). Speed never changes
the exit status; a mask that differs from brute force does (exit 1).
"""

from __future__ import annotations

import argparse
import itertools
import json
import os
import resource
import statistics
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
RESULTS = HERE / "results"

#: The cases of the goals first (an interrupted run keeps those).
FULL_CASES = (
    "builtin", "open-1000000", "bolts-500", "bolts-one", "wt-1000", "wt-10000",
    "open-10000", "wt-100000", "wt-1000000",
)  # fmt: skip
QUICK_CASES = ("builtin", "wt-1000", "open-10000", "bolts-500", "bolts-one")

#: Goals of issue 11 (benchmarks only).
GOAL_LIT_S = 10.0
GOAL_LIT_ERR = 1e-4
GOAL_MASK_1MM_S = 10.0
GOAL_MASK_RAW_RATIO = 1.5
GOAL_BUILTIN_S = 1.3
GOAL_PEAK_GB = 2.0

#: Steps between exact-reference steps, per case (exact is linear in triangles).
EXACT_STRIDE = {
    "builtin": 1, "wt-1000": 4, "wt-10000": 16, "wt-100000": 64, "wt-1000000": 256,
    "open-10000": 16, "open-1000000": 32, "bolts-500": 16, "bolts-one": 32,
}  # fmt: skip
#: Rays captured for the raw replay (b), and brute-force rays for (a).
CAPTURE_RAYS = 60_000_000
BRUTE_RAYS = 20_000_000


def _sun(quick: bool) -> np.ndarray:
    from lusee.chain import ModelChain
    from lusee.scenario import default_scenario

    s = ModelChain(default_scenario()).sun.sun_body
    return s[::4] if quick else s


def _scene(case: str):
    from lusee_geom.assembly import load_assembly
    from lusee_geom.layout_generators import default_layout
    from lusee_geom.shading import ShadowScene

    layout = default_layout()
    if case == "builtin":
        return ShadowScene.from_assembly(load_assembly("builtin:lusee_night"), layout)
    sys.path.insert(0, str(HERE))
    import cad_meshes

    return ShadowScene(cad_meshes.load_or_build(case), layout)


class _Capture:
    """Wraps lusee_geom.raytrace.make_occlusion_tracer: counts rays, keeps a copy
    of the first CAPTURE_RAYS, and times the calls."""

    def __init__(self, keep: bool) -> None:
        self.keep, self.rays, self.seconds = keep, 0, 0.0
        self.o: list[np.ndarray] = []
        self.d: list[np.ndarray] = []
        self.kept = 0

    def __enter__(self):
        import lusee_geom.raytrace as rt

        self._rt, self._orig = rt, rt.make_occlusion_tracer

        def patched(*a, **k):
            fn = self._orig(*a, **k)

            def traced(o, d):
                t0 = time.perf_counter()
                out = fn(o, d)
                self.seconds += time.perf_counter() - t0
                self.rays += len(o)
                if self.keep and self.kept < CAPTURE_RAYS:
                    n = min(len(o), CAPTURE_RAYS - self.kept)
                    self.o.append(np.array(o[:n], np.float32))
                    self.d.append(np.array(d[:n], np.float32))
                    self.kept += n
                return out

            return traced

        rt.make_occlusion_tracer = patched
        return self

    def __exit__(self, *exc) -> None:
        self._rt.make_occlusion_tracer = self._orig


def _raw_embreex(mesh, threads: int):
    from embreex import rtcore_scene
    from embreex.mesh_construction import TriangleMesh

    from lusee_geom.raytrace import CHUNK_RAYS

    scene = rtcore_scene.EmbreeScene()
    TriangleMesh(
        scene,
        np.ascontiguousarray(mesh.vertices, dtype=np.float32),
        np.ascontiguousarray(mesh.faces, dtype=np.int32),
    )
    pool = ThreadPoolExecutor(threads)

    def run(o: np.ndarray, d: np.ndarray) -> np.ndarray:
        n = len(o)
        bounds = [*range(0, n, CHUNK_RAYS), n]
        parts = [
            pool.submit(scene.run, o[a:b], d[a:b], query="OCCLUDED")
            for a, b in itertools.pairwise(bounds)
        ]
        return np.concatenate([np.asarray(p.result()) for p in parts]) != -1

    return run


def _raw_compiled(mesh, threads: int):
    """The same Embree library through the toolkit's compiled loop
    (``lusee_geom.raytrace._embree_direct``, no GIL: ``threads`` trace at once),
    chunked as :func:`_raw_embreex`; None without numba. embreex's own ``run``
    holds the GIL, so (a) and (b) above are one core's worth of tracing."""
    from lusee_geom.raytrace import CHUNK_RAYS, _embree_direct

    fn = _embree_direct(mesh)
    if fn is None:
        return None
    pool = ThreadPoolExecutor(threads)

    def run(o: np.ndarray, d: np.ndarray) -> np.ndarray:
        n = len(o)
        bounds = [*range(0, n, CHUNK_RAYS), n]
        parts = [pool.submit(fn, o[a:b], d[a:b]) for a, b in itertools.pairwise(bounds)]
        return np.concatenate([p.result() for p in parts])

    return run


class _Runs(list):
    """Wall seconds per run, with ``cpu`` (CPU seconds of the process, all threads,
    per run: on a shared machine the wall time also counts the waits for a core)
    and ``load`` (the load average after the runs)."""

    cpu: list[float]
    load: float


def _times(fn, repeats: int):
    ts, out = _Runs(), None
    ts.cpu = []
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        out = fn()
        ts.append(time.perf_counter() - t0)
        ts.cpu.append(time.process_time() - c0)
    ts.load = os.getloadavg()[0]
    return ts, out


def _stat(ts: _Runs) -> dict:
    return {
        "min_s": min(ts),
        "median_s": statistics.median(ts),
        "runs_s": list(ts),
        "cpu_s": ts.cpu,
        "load": ts.load,
    }


def _maxrss_gb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20


def worker(case: str, quick: bool, repeats: int, threads: int, masks_only: bool = False) -> dict:
    out: dict = {"case": case}
    s = _sun(quick)
    t0 = time.perf_counter()
    scene = _scene(case)
    out["triangles"] = scene.n_triangles
    out["parts"] = len(scene.meshes)
    out["watertight"] = all(m.is_watertight for m in scene.meshes)
    out["scene_s"] = time.perf_counter() - t0
    out["n_steps"] = len(s)
    if not masks_only:
        _lit(out, case, scene, s, repeats, threads)
    # masks
    res_list = (1.0,) if masks_only else (2.0,) if quick else (2.0, 1.0)
    ok = _masks(out, scene, s, res_list, repeats, threads)
    out["peak_gb"] = _maxrss_gb()
    out["ok"] = ok
    return out


def _lit(out: dict, case: str, scene, s, repeats: int, threads: int) -> None:
    """The lit fractions (auto), their error against exact, and sampled if not chosen."""
    from lusee_geom.shading import compute_shading

    # lit fractions (auto): run once to warm (proxies, BVH), then time
    ts, res = _times(lambda: compute_shading(scene, s, threads=threads), repeats)
    out["lit"] = _stat(ts) | {"path": res.info["path"], "rays": res.rays_traced}
    out["lit"]["hole_pieces"] = int(res.info.get("hole_pieces", 0))
    if res.lit_error_bound is not None:
        out["lit"]["bound_max"] = float(res.lit_error_bound.max())
    out["peak_gb_after_lit"] = _maxrss_gb()
    stride = EXACT_STRIDE.get(case, 64)
    sub = np.arange(0, len(s), stride)
    # the exact method shades open meshes as they are (light through the holes)
    ref = "exact"
    t0 = time.perf_counter()
    exact = compute_shading(scene, s[sub], method="exact").lit_fraction
    out["exact_subset_s"] = time.perf_counter() - t0
    out["exact_day_est_s"] = out["exact_subset_s"] * len(s) / len(sub)
    err = np.abs(res.lit_fraction[sub] - exact)
    out["lit"]["max_err"] = float(err.max())
    out["lit"]["n_over_1e-4"] = int((err > GOAL_LIT_ERR).sum())
    out["lit"]["p999_err"] = float(np.quantile(err, 0.999))
    out["lit"]["ref"] = f"{ref} every {stride} steps"
    if res.info["path"] != "sampled":  # also time the sampled path, for comparison
        ts2, r2 = _times(lambda: compute_shading(scene, s, method="sampled", threads=threads), 1)
        e2 = np.abs(r2.lit_fraction[sub] - exact)
        out["sampled"] = _stat(ts2) | {"max_err": float(e2.max()), "rays": r2.rays_traced}
    if case.startswith("open"):
        # rays alone (through_holes=False: the light through holes left to the grid)
        from lusee_geom.sampled import sampled_lit_fraction

        t0 = time.perf_counter()
        r3 = sampled_lit_fraction(scene, s[sub], through_holes=False, threads=threads)
        e3 = np.abs(r3.lit_fraction - exact)
        out["rays_alone"] = {
            "subset_s": time.perf_counter() - t0, "max_err": float(e3.max()),
            "n_over_1e-4": int((e3 > GOAL_LIT_ERR).sum()),
            "over_bound": int((e3 > r3.error_bound + 1e-9).sum()),
        }  # fmt: skip
        if res.lit_error_bound is not None:
            out["lit"]["over_bound"] = int((err > res.lit_error_bound[sub] + 1e-9).sum())
    del exact


def _masks(out: dict, scene, s, res_list, repeats: int, threads: int) -> bool:
    from lusee_geom.shading import RAY_LIFT_M, _grid_shapes, _sample_points, compute_shading

    layout = scene.layout
    raw = _raw_embreex(scene.ray_mesh, threads)
    raw_c = _raw_compiled(scene.ray_mesh, threads)
    up_steps = np.flatnonzero((s @ layout.normal.T > 1e-9).any(axis=1))
    ok = True
    for r_mm in res_list:
        key = f"masks_{r_mm:g}mm"
        with _Capture(keep=True) as cap:
            compute_shading(scene, s, method="rays", resolution_mm=r_mm, threads=threads)
        ts, m = _times(
            lambda r_mm=r_mm: compute_shading(
                scene, s, method="rays", resolution_mm=r_mm, threads=threads
            ),
            repeats,
        )
        o, d = np.concatenate(cap.o), np.concatenate(cap.d)
        raw_ts, _ = _times(lambda o=o, d=d: raw(o, d), max(1, repeats))
        raw_needed = min(raw_ts) * cap.rays / max(1, len(o))
        raw_needed_cpu = min(raw_ts.cpu) * cap.rays / max(1, len(o))
        compiled = {}
        if raw_c is not None:
            c_ts, c_hits = _times(lambda o=o, d=d: raw_c(o, d), max(1, repeats))
            ok &= bool(np.array_equal(c_hits, raw(o, d)))  # the same answers as embreex
            compiled = {
                "raw_compiled_needed_s": min(c_ts) * cap.rays / max(1, len(o)),
                "raw_compiled_needed_cpu_s": min(c_ts.cpu) * cap.rays / max(1, len(o)),
            }
            compiled["ratio_vs_raw_compiled_needed"] = min(ts) / compiled["raw_compiled_needed_s"]
            compiled["ratio_cpu_vs_raw_compiled_needed"] = (
                min(ts.cpu) / compiled["raw_compiled_needed_cpu_s"]
            )
        n_captured = len(o)
        del o, d
        # (a) brute force: every k-th sun-up step
        shapes = _grid_shapes(layout, r_mm)
        pts, _, offsets = _sample_points(layout, shapes)
        cell_of = np.repeat(np.arange(layout.n_cells), np.diff(offsets))
        origins = (pts + RAY_LIFT_M * layout.normal[cell_of]).astype(np.float32)
        k = max(1, int(len(up_steps) * len(pts) / BRUTE_RAYS))
        steps_b = up_steps[::k]
        bo = np.tile(origins, (len(steps_b), 1))
        bd = np.repeat(s[steps_b].astype(np.float32), len(pts), axis=0)
        brute_ts, _ = _times(lambda bo=bo, bd=bd: raw(bo, bd), 1)
        raw_brute = brute_ts[0] * m.rays_brute_force / len(bo)
        del bo, bd
        # identical to brute force on a subset
        sub_m = up_steps[:: max(1, len(up_steps) // 24)]
        a = compute_shading(scene, s[sub_m], method="rays", resolution_mm=r_mm, threads=threads)
        b = compute_shading(
            scene, s[sub_m], method="rays", resolution_mm=r_mm, threads=threads, cull=False
        )
        same = bool(np.array_equal(a.masks.packed, b.masks.packed))
        ok &= same
        out[key] = (
            _stat(ts)
            | {
                "rays_traced": m.rays_traced,
                "rays_brute_force": m.rays_brute_force,
                "raw_needed_s": raw_needed,
                "raw_needed_cpu_s": raw_needed_cpu,
                "raw_needed_runs_s": list(raw_ts),
                "raw_needed_cpu_runs_s": raw_ts.cpu,
                "raw_captured_rays": n_captured,
                "ratio_cpu_vs_raw_needed": min(ts.cpu) / raw_needed_cpu,
                "raw_brute_s": raw_brute,
                "ratio_vs_raw_needed": min(ts) / raw_needed,
                "ratio_vs_raw_brute": min(ts) / raw_brute,
                "identical_to_brute_force": same,
                "identical_checked_steps": len(sub_m),
            }
            | compiled
        )
    return ok


def _run_case(case: str, args) -> dict:
    cmd = [sys.executable, __file__, "--worker", case, "--repeats", str(args.repeats)]
    cmd += ["--threads", str(args.threads)] + (["--quick"] if args.quick else [])
    cmd += ["--masks-only"] if args.masks_only else []
    t0 = time.perf_counter()
    p = subprocess.run(cmd, capture_output=True, text=True)
    if p.returncode != 0:
        return {"case": case, "error": p.stderr[-2000:], "ok": False}
    got = json.loads(p.stdout.strip().splitlines()[-1])
    got["wall_s"] = time.perf_counter() - t0
    return got


def _fmt(x: float | None, unit: str = "s") -> str:
    if x is None:
        return "-"
    return f"{x:.3g}{unit}" if unit else f"{x:.3g}"


def _table(results: list[dict]) -> str:
    head = (
        "case", "tris", "parts", "lit path", "lit min/med", "lit max err", "exact day(est)",
        "1mm min/med", "1mm CPU-s", "1mm/raw(b)", "CPU/raw(b)", "1mm/rawC(b)", "CPU/rawC(b)",
        "1mm/raw(a)", "2mm min/med",
        "2mm/raw(b)", "masks==bf", "peak GB(lit/all)",
    )  # fmt: skip
    rows = [head]
    for r in results:
        if "error" in r:
            rows.append((r["case"], "ERROR", *[""] * (len(head) - 2)))
            continue
        lit = r.get("lit")
        m1, m2 = r.get("masks_1mm"), r.get("masks_2mm")

        def mm(m):
            return f"{m['min_s']:.2f}/{m['median_s']:.2f}s" if m else "-"

        rows.append((
            r["case"], str(r["triangles"]), str(r["parts"]), lit["path"] if lit else "-",
            f"{lit['min_s']:.2f}/{lit['median_s']:.2f}s" if lit else "-",
            f"{lit['max_err']:.1e}" if lit else "-",
            _fmt(r.get("exact_day_est_s")), mm(m1),
            f"{min(m1['cpu_s']):.2f}" if m1 else "-",
            _fmt(m1["ratio_vs_raw_needed"], "x") if m1 else "-",
            _fmt(m1.get("ratio_cpu_vs_raw_needed"), "x") if m1 else "-",
            _fmt(m1.get("ratio_vs_raw_compiled_needed"), "x") if m1 else "-",
            _fmt(m1.get("ratio_cpu_vs_raw_compiled_needed"), "x") if m1 else "-",
            _fmt(m1["ratio_vs_raw_brute"], "x") if m1 else "-",
            mm(m2), _fmt(m2["ratio_vs_raw_needed"], "x") if m2 else "-",
            "yes" if r["ok"] else "NO",
            f"{r.get('peak_gb_after_lit', float('nan')):.2f}/{r['peak_gb']:.2f}",
        ))  # fmt: skip
    widths = [max(len(row[i]) for row in rows) for i in range(len(head))]
    lines = ["  ".join(c.ljust(w) for c, w in zip(row, widths, strict=True)) for row in rows]
    lines.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(lines)


def _goals(results: list[dict]) -> list[str]:
    by = {r["case"]: r for r in results if "error" not in r}
    out = []

    def line(name, value, goal, ok):
        out.append(f"{'PASS' if ok else 'MISS'}  {name}: {value} (goal {goal})")

    if "builtin" in by and "lit" in by["builtin"]:
        t = by["builtin"]["lit"]["min_s"]
        line("built-in lit fractions", f"{t:.2f} s", f"<= {GOAL_BUILTIN_S} s", t <= GOAL_BUILTIN_S)
    big = by.get("open-1000000")
    if big:
        lit = big.get("lit")
        if lit:
            line("1M open lit fractions", f"{lit['min_s']:.1f} s", f"<= {GOAL_LIT_S} s",
                 lit["min_s"] <= GOAL_LIT_S)  # fmt: skip
            line("1M open lit max error", f"{lit['max_err']:.1e}", f"<= {GOAL_LIT_ERR}",
                 lit["max_err"] <= GOAL_LIT_ERR)  # fmt: skip
        m1 = big.get("masks_1mm")
        if m1:
            line("1M open 1 mm masks", f"{m1['min_s']:.1f} s", f"<= {GOAL_MASK_1MM_S} s",
                 m1["min_s"] <= GOAL_MASK_1MM_S)  # fmt: skip
            for what, r in (("wall", m1["ratio_vs_raw_needed"]),
                            ("CPU", m1["ratio_cpu_vs_raw_needed"])):  # fmt: skip
                line(f"1M open 1 mm masks / raw embreex on needed rays ({what})", f"{r:.2f}x",
                     f"<= {GOAL_MASK_RAW_RATIO}x", r <= GOAL_MASK_RAW_RATIO)  # fmt: skip
            for what, key in (("wall", "ratio_vs_raw_compiled_needed"),
                              ("CPU", "ratio_cpu_vs_raw_compiled_needed")):  # fmt: skip
                if key in m1:  # the same library on all threads: the toolkit's own overhead
                    r = m1[key]
                    name = f"1M open 1 mm masks / raw Embree, compiled loop, same threads ({what})"
                    goal = f"<= {GOAL_MASK_RAW_RATIO}x"
                    line(name, f"{r:.2f}x", goal, r <= GOAL_MASK_RAW_RATIO)
        if "peak_gb_after_lit" in big:  # the day's lit fractions (the rest is the bench's rays)
            gb = big["peak_gb_after_lit"]
            line("1M open peak memory (lit fractions)", f"{gb:.2f} GB (all: {big['peak_gb']:.2f})",
                 f"< {GOAL_PEAK_GB} GB", gb < GOAL_PEAK_GB)  # fmt: skip
    if "lit" in by.get("bolts-500", {}) and "lit" in by.get("bolts-one", {}):
        a, b = by["bolts-500"]["lit"]["min_s"], by["bolts-one"]["lit"]["min_s"]
        line("500 parts vs one part (lit)", f"{a / b:.2f}x", "<= 2x", a / b <= 2.0)
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--repeats", type=int, default=None)
    ap.add_argument("--threads", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--case", action="append")
    ap.add_argument("--masks-only", action="store_true")
    ap.add_argument("--worker", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.repeats is None:
        args.repeats = 1 if args.quick else 3
    if args.worker:
        got = worker(args.worker, args.quick, args.repeats, args.threads, args.masks_only)
        print(json.dumps(got))
        return 0
    cases = args.case or (QUICK_CASES if args.quick else FULL_CASES)
    print(f"bench/cad.py: {len(cases)} cases, {args.repeats} repeats, {args.threads} threads, "
          f"load {os.getloadavg()[0]:.2f}", flush=True)  # fmt: skip
    results = []
    RESULTS.mkdir(exist_ok=True)
    path = RESULTS / ("cad-quick.json" if args.quick else "cad.json")
    if args.masks_only:
        path = path.with_name(path.stem + "-masks.json")
    for case in cases:
        r = _run_case(case, args)
        results.append(r)
        status = "error" if "error" in r else f"{r['wall_s']:.0f} s"
        print(f"  {case}: {status}, load {os.getloadavg()[0]:.2f}", flush=True)
        if "error" in r:
            print(r["error"])
        # written after every case, so that an interrupted run keeps what finished
        tmp = path.with_suffix(".json.tmp")
        tmp.write_text(json.dumps({"quick": args.quick, "results": results}, indent=1))
        os.replace(tmp, path)
        print(_table(results[-1:]), flush=True)
    print()
    print(_table(results))
    print()
    print("\n".join(_goals(results)))
    print(f"\nwrote {path}; load {os.getloadavg()[0]:.2f}")
    return 0 if all(r.get("ok") for r in results) else 1


if __name__ == "__main__":
    sys.exit(main())
