"""Benchmark of the shadow engine (lusee_geom.shading / lusee_geom.raytrace).

Run from the repository root::

    python bench/shadows.py              # full run (about 1.5 min on 2 cores)
    python bench/shadows.py --quick      # reduced run, well under a minute
    python bench/shadows.py --full       # brute force on every step (no extrapolation)

Options: ``--repeats N`` (default 3; 1 with ``--quick``), ``--threads T`` (default
all cores). Prints machine facts and one table of timings (min and median of the
repeats, every run listed) and ratios measured in this run, each against its target
with PASS / MISS. Speed targets never change the exit status; correctness does: the
script exits 1 if the toolkit's ray path and raw embreex disagree on any ray, if the
culled 1 mm masks differ from the brute-force masks by a single bit, or if repeated
runs give different masks. Reference backends (trimesh, open3d) are informational; the
toolkit's threaded trimesh path is probed in a child process because it can crash.
See bench/README.md.
"""

from __future__ import annotations

import argparse
import itertools
import math
import os
import platform
import resource
import statistics
import sys
import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from importlib import metadata

import numpy as np

# --------------------------------------------------------------------------------------
# Targets
# --------------------------------------------------------------------------------------

TARGET_RAY_RATIO = 0.9  # toolkit rays/s over raw embreex rays/s, at least
TARGET_EXACT_S = 1.5  # exact, whole lunar cycle at 15 min, at most
TARGET_RAYS_1MM_S = 10.0  # 1 mm culled masks, whole lunar cycle, at most

#: Rays in the throughput set (brute-force 5 mm rays of evenly spaced sun-up steps).
THROUGHPUT_RAYS = {"full": 10_000_000, "quick": 2_000_000}
#: Wall-time ceiling for the brute-force 1 mm subset [s]: k is the smallest stride whose
#: estimate (from a short calibration run, which tends to overestimate) stays below it, so
#: the full run's subset takes roughly 30-60 s on this 2-core machine.
BRUTE_BUDGET_S = {"full": 60.0, "quick": 10.0}
#: Sun-up steps of the throughput set used for the slow reference backends.
SUBSET_STEPS = {"full": 4, "quick": 2}


# --------------------------------------------------------------------------------------
# Small helpers
# --------------------------------------------------------------------------------------


def _version(dist: str, module: str | None = None) -> str:
    try:
        return metadata.version(dist)
    except metadata.PackageNotFoundError:
        pass
    try:
        mod = __import__(module or dist)
        return str(getattr(mod, "__version__", "?"))
    except Exception:
        return "not installed"


def _cpu_model() -> str:
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "?"


def _mem_gib() -> str:
    try:
        with open("/proc/meminfo") as fh:
            kv = {ln.split(":")[0]: ln.split()[1] for ln in fh}
        total, avail = int(kv["MemTotal"]) / 2**20, int(kv["MemAvailable"]) / 2**20
        return f"{total:.1f} GiB total, {avail:.1f} GiB available"
    except (OSError, KeyError):
        return "?"


#: Process CPU time [s] of the last :func:`_timed` call.
_LAST_CPU = [0.0]


def _timed(fn: Callable[[], object]) -> tuple[float, object]:
    """Wall time [s] of ``fn()`` and its result (its CPU time goes to _LAST_CPU)."""
    r0 = resource.getrusage(resource.RUSAGE_SELF)
    t0 = time.perf_counter()
    out = fn()
    wall = time.perf_counter() - t0
    r1 = resource.getrusage(resource.RUSAGE_SELF)
    _LAST_CPU[0] = (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime)
    return wall, out


class _TracerClock:
    """Time spent inside the ray tracer during compute_shading (wraps the toolkit's
    ``make_occlusion_tracer`` for the duration; one perf_counter pair per tracer call)."""

    def __init__(self) -> None:
        self.seconds = 0.0
        self.rays = 0

    def __enter__(self) -> _TracerClock:
        import lusee_geom.raytrace as rt

        self._rt, self._orig = rt, rt.make_occlusion_tracer
        self.seconds, self.rays = 0.0, 0

        def patched(*args, **kwargs):
            tracer = self._orig(*args, **kwargs)

            def timed(o, d):
                t0 = time.perf_counter()
                out = tracer(o, d)
                self.seconds += time.perf_counter() - t0
                self.rays += len(o)
                return out

            return timed

        rt.make_occlusion_tracer = patched
        return self

    def __exit__(self, *exc: object) -> None:
        self._rt.make_occlusion_tracer = self._orig


def _busy(cpu: list[float], wall: list[float]) -> str:
    """Cores this process kept busy on average (its CPU time over wall time)."""
    return f"{sum(cpu) / sum(wall):.2f} cores busy"


def _fmt_s(t: float) -> str:
    return f"{t:.3f} s" if t < 10 else f"{t:.2f} s" if t < 100 else f"{t:.1f} s"


def _fmt_rate(r: float) -> str:
    return f"{r / 1e6:.2f} M/s" if r >= 1e5 else f"{r / 1e3:.1f} k/s"


def _fmt_n(n: int) -> str:
    return f"{n / 1e6:.2f} M" if n >= 1e6 else f"{n / 1e3:.1f} k" if n >= 1e3 else str(n)


def _runs(ts: list[float]) -> str:
    """Every run's wall time, e.g. ``runs [s]: 1.10 1.02 1.05``."""
    ms = max(ts) < 0.1
    shown = " ".join(f"{t * 1e3:.1f}" if ms else f"{t:.2f}" for t in ts[:6])
    return f"runs [{'ms' if ms else 's'}]: " + shown + (" ..." if len(ts) > 6 else "")


def _status(best: float, median: float, target: float, higher_is_better: bool) -> str:
    """PASS if the median meets the target, PASS(min) if only the best run does."""

    def ok(x: float) -> bool:
        return x >= target if higher_is_better else x <= target

    return "PASS" if ok(median) else "PASS(min)" if ok(best) else "MISS"


class Table:
    """Rows of the result table, printed as they come and again at the end."""

    HEAD = ("#", "measurement", "min", "median", "target", "status", "runs / notes")
    WIDTH = (2, 58, 12, 12, 10, 9, 0)

    def __init__(self) -> None:
        self.rows: list[tuple[str, ...]] = []

    @classmethod
    def _line(cls, cells: tuple[str, ...]) -> str:
        return "  ".join(
            c.ljust(w) if w else c for c, w in zip(cells, cls.WIDTH, strict=True)
        ).rstrip()

    def add(self, *cells: str) -> None:
        row = tuple(cells) + ("",) * (len(self.HEAD) - len(cells))
        self.rows.append(row)
        print(self._line(row), flush=True)

    def render(self) -> str:
        rule = "-" * (sum(self.WIDTH) + 2 * (len(self.WIDTH) - 1) + 14)
        return "\n".join([self._line(self.HEAD), rule, *map(self._line, self.rows), rule])


_PROBE = """
import sys, numpy as np
from lusee.scenario import default_scenario
from lusee_geom.shading import ShadowScene
from lusee_geom.raytrace import make_occlusion_tracer
sc = default_scenario()
scene = ShadowScene.from_assembly(sc.assembly(), sc.layout(), sc["assembly.turntable_deg"])
z = np.load(sys.argv[1])
tracer = make_occlusion_tracer(scene.ray_mesh, backend="triangle", threads=int(sys.argv[2]))
for _ in range(3):
    hits = tracer(z["o"], z["d"])
print("AGREE" if np.array_equal(hits, z["h"]) else "DISAGREE", int((hits != z["h"]).sum()))
"""


def _probe_threaded_triangle(mesh, o: np.ndarray, d: np.ndarray, threads: int) -> str:
    """Run the toolkit's threaded ``triangle`` backend in a child process (a crash there
    cannot take the benchmark down); a one-line verdict."""
    import subprocess
    import tempfile

    from lusee_geom.raytrace import make_occlusion_tracer

    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, "rays.npz")
        single = make_occlusion_tracer(mesh, backend="triangle", threads=1)
        np.savez(path, o=o, d=d, h=single(o, d))
        try:
            proc = subprocess.run(
                [sys.executable, "-c", _PROBE, path, str(threads)],
                capture_output=True,
                text=True,
                timeout=300,
            )
        except subprocess.TimeoutExpired:
            return "timed out after 300 s"
    if proc.returncode == 0:
        word, n = proc.stdout.split()[-2:]
        return f"ran; hits vs 1 thread: {word.lower()} ({n} differ)"
    if proc.returncode < 0:
        return f"killed by signal {-proc.returncode} (11 = segfault)"
    last = (proc.stderr.strip().splitlines() or ["?"])[-1]
    return f"exit {proc.returncode}: {last[:110]}"


# --------------------------------------------------------------------------------------
# The benchmark
# --------------------------------------------------------------------------------------


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeats", type=int, default=None, help="repeats per timing (default 3)")
    ap.add_argument("--quick", action="store_true", help="reduced run, about a minute")
    ap.add_argument("--threads", type=int, default=None, help="ray threads (default all cores)")
    ap.add_argument(
        "--full", action="store_true", help="brute force on every step (no extrapolation)"
    )
    args = ap.parse_args(argv)
    mode = "quick" if args.quick else "full"
    repeats = args.repeats if args.repeats is not None else (1 if args.quick else 3)
    if repeats < 1:
        ap.error("--repeats must be at least 1")
    threads = args.threads or os.cpu_count() or 1

    from embreex import rtcore_scene
    from embreex.mesh_construction import TriangleMesh

    from lusee.chain import ModelChain
    from lusee.scenario import default_scenario
    from lusee_geom.raytrace import CHUNK_RAYS, make_occlusion_tracer
    from lusee_geom.shading import (
        COS_MIN,
        RAY_LIFT_M,
        ShadowScene,
        _grid_shapes,
        _sample_points,
        compute_shading,
    )

    t_start = time.perf_counter()
    load0 = os.getloadavg()
    print("LuSEE-Night shadow engine benchmark (bench/shadows.py)")
    print(
        f"  machine : {_cpu_model()}; os.cpu_count()={os.cpu_count()}, "
        f"usable cores={len(os.sched_getaffinity(0))}; {_mem_gib()}"
    )
    print(f"  system  : {platform.platform()}; python {platform.python_version()}")
    print(
        "  versions: "
        + ", ".join(
            f"{d} {_version(d, m)}"
            for d, m in (
                ("numpy", None),
                ("embreex", None),
                ("trimesh", None),
                ("shapely", None),
                ("manifold3d", None),
                ("rtree", None),
                ("open3d", None),
                ("lusee-geom", "lusee_geom"),
            )
        )
    )
    print(
        f"  run     : mode={mode}{' --full' if args.full else ''}, repeats={repeats}, "
        f"threads={threads}, CHUNK_RAYS={CHUNK_RAYS}, load average at start "
        f"{load0[0]:.2f} {load0[1]:.2f} {load0[2]:.2f}"
    )
    print(
        "  NOTE    : the machine is shared and noisy; 'min' is the best of the repeats, "
        "'median' the typical run. PASS = median meets the target, PASS(min) = only "
        "the best run does, MISS = neither."
    )

    # --- the default scenario -----------------------------------------------------------
    scenario = default_scenario()
    t_load, (assembly, layout, sun) = _timed(
        lambda: (scenario.assembly(), scenario.layout(), ModelChain(scenario).sun)
    )
    scene = ShadowScene.from_assembly(assembly, layout, scenario["assembly.turntable_deg"])
    mesh = scene.ray_mesh
    s = sun.sun_body / np.linalg.norm(sun.sun_body, axis=1, keepdims=True)
    n_t = len(s)
    sun_up = np.flatnonzero(sun.disk_fraction > 0)
    normals = np.array([p.normal for p in scene.planes])
    cos_p = s @ normals.T  # (n_t, n_planes)
    print(
        f"  scenario: {scenario['time.start']} .. {scenario['time.stop']} every "
        f"{scenario['time.step']}: {n_t} steps, {sun_up.size} with the sun up "
        f"(disk fraction > 0); {layout.n_cells} cells on {len(scene.planes)} planes; "
        f"{len(mesh.faces)} occluder triangles (loaded in {t_load:.1f} s)"
    )
    print()

    table = Table()
    print(table._line(Table.HEAD))
    failures: list[str] = []

    # ==================================================================================
    # 1. Ray throughput: toolkit ray path vs raw embreex on the same rays
    # ==================================================================================
    pts5, _, off5 = _sample_points(layout, _grid_shapes(layout, 5.0))
    cell_of5 = np.repeat(np.arange(layout.n_cells), np.diff(off5))
    origins5 = (pts5 + RAY_LIFT_M * layout.normal[cell_of5]).astype(np.float32)
    plane_sel5 = [
        np.concatenate([np.arange(off5[i], off5[i + 1]) for i in plane.cells])
        for plane in scene.planes
    ]
    # brute-force rays of each sun-up step, exactly as the rays method makes them
    per_step5 = (cos_p[sun_up] > COS_MIN) @ np.array([len(x) for x in plane_sel5])
    want = THROUGHPUT_RAYS[mode]
    n_steps_tp = min(sun_up.size, max(1, round(want / per_step5.mean())))
    steps_tp = sun_up[np.unique(np.linspace(0, sun_up.size - 1, n_steps_tp).round().astype(int))]
    idx_parts, dir_parts = [], []
    for t in steps_tp:
        sel = np.concatenate([plane_sel5[p] for p in np.flatnonzero(cos_p[t] > COS_MIN)])
        idx_parts.append(sel)
        dir_parts.append(np.repeat(s[t : t + 1].astype(np.float32), sel.size, axis=0))
    ray_o = np.ascontiguousarray(origins5[np.concatenate(idx_parts)])
    ray_d = np.ascontiguousarray(np.concatenate(dir_parts))
    step_bounds = np.concatenate([[0], np.cumsum([len(x) for x in idx_parts])])
    n_rays = len(ray_o)
    del idx_parts, dir_parts

    toolkit = make_occlusion_tracer(mesh, backend="embreex", threads=threads)

    raw_scene = rtcore_scene.EmbreeScene()
    TriangleMesh(
        raw_scene,
        np.ascontiguousarray(mesh.vertices, dtype=np.float32),
        np.ascontiguousarray(mesh.faces, dtype=np.int32),
    )
    raw_pool = ThreadPoolExecutor(max_workers=threads)

    def raw(o: np.ndarray, d: np.ndarray) -> np.ndarray:
        """Raw embreex: same chunks, same thread count, scene.run on float32 slices."""
        n = len(o)
        bounds = [*range(0, n, CHUNK_RAYS), n]
        futs = [
            (a, b, raw_pool.submit(raw_scene.run, o[a:b], d[a:b], query="OCCLUDED"))
            for a, b in itertools.pairwise(bounds)
        ]
        out = np.empty(n, dtype=np.int32)
        for a, b, f in futs:
            out[a:b] = f.result()
        return out

    # warm up both (BVH build, thread start) on a few chunks, untimed
    warm = slice(0, min(n_rays, 4 * CHUNK_RAYS))
    toolkit(ray_o[warm], ray_d[warm])
    raw(ray_o[warm], ray_d[warm])
    t_tk: list[float] = []
    t_raw: list[float] = []
    c_tk: list[float] = []
    c_raw: list[float] = []
    hits_tk = res_raw = None
    # interleaved, order alternating, so both see the same noise; each run is short (0.05
    # to 0.3 s), so at least 7 repeats, which keeps the median clear of a stolen core
    for r in range(max(7, repeats)):
        order = ("tk", "raw") if r % 2 == 0 else ("raw", "tk")
        for which in order:
            if which == "tk":
                dt, hits_tk = _timed(lambda: toolkit(ray_o, ray_d))
                t_tk.append(dt)
                c_tk.append(_LAST_CPU[0])
            else:
                dt, res_raw = _timed(lambda: raw(ray_o, ray_d))
                t_raw.append(dt)
                c_raw.append(_LAST_CPU[0])
    t1_raw, res_1 = _timed(lambda: raw_scene.run(ray_o, ray_d, query="OCCLUDED"))
    assert hits_tk is not None and res_raw is not None
    hits_raw = np.asarray(res_raw) != -1
    hits_1 = np.asarray(res_1) != -1
    values_ok = bool(np.isin(res_raw, (0, -1)).all())
    n_diff = int((hits_tk != hits_raw).sum())
    n_diff1 = int((hits_raw != hits_1).sum())
    same_hits = n_diff == 0 and n_diff1 == 0 and values_ok and hits_tk.dtype == np.bool_

    tk_min, tk_med = min(t_tk), statistics.median(t_tk)
    raw_min, raw_med = min(t_raw), statistics.median(t_raw)
    tp_note = (
        f"{_fmt_n(n_rays)} rays: 5 mm brute-force rays of {len(steps_tp)} sun-up steps, "
        f"{hits_raw.mean():.1%} occluded"
    )
    table.add(
        "1",
        f"toolkit ray path, embreex, {threads} thr  [rays/s]",
        _fmt_rate(n_rays / tk_min),
        _fmt_rate(n_rays / tk_med),
        "",
        "",
        f"{_runs(t_tk)}; {_busy(c_tk, t_tk)}; {tp_note}",
    )
    table.add(
        "",
        f"raw embreex OCCLUDED, same rays, {threads} thr  [rays/s]",
        _fmt_rate(n_rays / raw_min),
        _fmt_rate(n_rays / raw_med),
        "",
        "",
        f"{_runs(t_raw)}; {_busy(c_raw, t_raw)}; own pool, same {CHUNK_RAYS}-ray chunks",
    )
    table.add(
        "",
        "raw embreex, 1 thread, one call  [rays/s]",
        _fmt_rate(n_rays / t1_raw),
        "",
        "",
        "",
        f"1 run: {t1_raw:.2f} s; {threads}-thread speed-up x{t1_raw / raw_min:.2f} (raw, best)",
    )
    ratio_min, ratio_med = raw_min / tk_min, raw_med / tk_med
    table.add(
        "",
        "ratio toolkit / raw  [rays/s]",
        f"{ratio_min:.3f}",
        f"{ratio_med:.3f}",
        f">= {TARGET_RAY_RATIO}",
        _status(ratio_min, ratio_med, TARGET_RAY_RATIO, True),
        "min: best vs best; median: median vs median",
    )
    table.add(
        "",
        "hits identical: toolkit = raw = raw 1-thread",
        "yes" if same_hits else "NO",
        "",
        "",
        "OK" if same_hits else "FAIL",
        f"differing rays: toolkit/raw {n_diff}, raw/1-thread {n_diff1}; "
        f"embreex values in {{0,-1}}: {values_ok}",
    )
    if not same_hits:
        failures.append("ray hits differ between the toolkit path and raw embreex")
    raw_pool.shutdown()
    del res_raw, res_1, hits_raw, hits_1

    # ==================================================================================
    # 2. exact, whole lunar cycle
    # ==================================================================================
    t_exact = []
    res_exact = None
    for _ in range(repeats):
        dt, res_exact = _timed(lambda: compute_shading(scene, sun.sun_body, method="exact"))
        t_exact.append(dt)
    ex_min, ex_med = min(t_exact), statistics.median(t_exact)
    table.add(
        "2",
        f"exact, whole cycle ({n_t} steps at {scenario['time.step']})",
        _fmt_s(ex_min),
        _fmt_s(ex_med),
        f"<= {TARGET_EXACT_S} s",
        _status(ex_min, ex_med, TARGET_EXACT_S, False),
        f"{_runs(t_exact)}",
    )

    # ==================================================================================
    # 3. 1 mm masks, whole lunar cycle: culled vs brute force
    # ==================================================================================
    t_cull: list[float] = []
    c_cull: list[float] = []
    res_cull = None
    first_packed = None
    stable = True
    in_tracer: list[float] = []
    for _ in range(repeats):
        with _TracerClock() as clock:
            dt, res_cull = _timed(
                lambda: compute_shading(
                    scene,
                    sun.sun_body,
                    method="rays",
                    resolution_mm=1.0,
                    backend="embreex",
                    threads=threads,
                    cull=True,
                )
            )
        t_cull.append(dt)
        c_cull.append(_LAST_CPU[0])
        in_tracer.append(clock.seconds)
        if first_packed is None:
            first_packed = res_cull.masks.packed
        elif not np.array_equal(first_packed, res_cull.masks.packed):
            stable = False
    assert res_cull is not None
    del first_packed
    cu_min, cu_med = min(t_cull), statistics.median(t_cull)
    traced, brute_all = res_cull.rays_traced, res_cull.rays_brute_force
    n_s1 = int(res_cull.masks.offsets[-1])
    table.add(
        "3",
        f"rays 1 mm, culled, whole cycle ({n_t} steps)",
        _fmt_s(cu_min),
        _fmt_s(cu_med),
        f"<= {TARGET_RAYS_1MM_S:g} s",
        _status(cu_min, cu_med, TARGET_RAYS_1MM_S, False),
        f"{_runs(t_cull)}; {_busy(c_cull, t_cull)}; {n_s1:,} samples/step",
    )
    table.add(
        "",
        "  rays traced / brute-force rays",
        _fmt_n(traced),
        _fmt_n(brute_all),
        "",
        "",
        f"{traced / brute_all:.2%} of brute force traced",
    )
    outside = [a - b for a, b in zip(t_cull, in_tracer, strict=True)]
    table.add(
        "",
        "  of which inside the ray tracer / outside it",
        _fmt_s(statistics.median(in_tracer)),
        _fmt_s(statistics.median(outside)),
        "",
        "",
        f"medians; culled rays traced at {_fmt_rate(traced / statistics.median(in_tracer))}; "
        "outside = exact shadows, candidate marking, mask bookkeeping",
    )

    # brute force on every k-th sun-up step (or every step with --full)
    pts1_counts = np.diff(res_cull.masks.offsets)
    plane_n1 = np.array([int(pts1_counts[p.cells].sum()) for p in scene.planes])
    brute_per_step = (cos_p > COS_MIN) @ plane_n1
    up_mask = np.zeros(n_t, dtype=bool)
    up_mask[sun_up] = True
    # calibrate on a dozen sun-up steps, then pick k so the subset fits the budget
    cal = sun_up[:: max(1, sun_up.size // 12)]
    t_cal, res_cal = _timed(
        lambda: compute_shading(
            scene,
            sun.sun_body[cal],
            method="rays",
            resolution_mm=1.0,
            backend="embreex",
            threads=threads,
            cull=False,
        )
    )
    brute_rate = res_cal.rays_brute_force / t_cal
    del res_cal
    if args.full:
        k, sub = 1, np.arange(n_t)
    else:
        est = brute_per_step[sun_up].sum() / brute_rate
        k = max(1, math.ceil(est / BRUTE_BUDGET_S[mode]))
        sub = sun_up[::k]
    with _TracerClock() as clock:
        t_brute, res_brute = _timed(
            lambda: compute_shading(
                scene,
                sun.sun_body[sub],
                method="rays",
                resolution_mm=1.0,
                backend="embreex",
                threads=threads,
                cull=False,
            )
        )
    c_brute = _LAST_CPU[0]
    brute_in_tracer = clock.seconds
    brute_sub = res_brute.rays_brute_force
    assert res_brute.rays_traced == brute_sub
    note = (
        f"1 run; {_fmt_n(brute_sub)} rays, {_fmt_rate(brute_sub / t_brute)}, "
        f"{c_brute / t_brute:.2f} cores busy"
    )
    if args.full:
        label = f"  brute force 1 mm, every step ({sub.size} steps)"
    else:
        nth = {2: "2nd", 3: "3rd"}.get(k, f"{k}th")
        every = "every sun-up step" if k == 1 else f"every {nth} sun-up step"
        label = f"  brute force 1 mm, {every} ({sub.size} steps)"
        note += f"; k from a {cal.size}-step calibration"
    table.add("", label, _fmt_s(t_brute), "", "", "", note)
    table.add(
        "",
        "  of which inside the ray tracer / outside it",
        _fmt_s(brute_in_tracer),
        _fmt_s(t_brute - brute_in_tracer),
        "",
        "",
        f"1 run (columns: inside, outside); rays traced at "
        f"{_fmt_rate(brute_sub / brute_in_tracer)} inside the tracer",
    )
    t_brute_full = t_brute * brute_all / brute_sub
    down_share = brute_per_step[~up_mask].sum() / brute_per_step.sum()
    table.add(
        "",
        "  brute force 1 mm, whole cycle"
        + (" (measured)" if args.full and k == 1 else " (EXTRAPOLATED)"),
        _fmt_s(t_brute_full),
        "",
        "",
        "",
        (
            "measured above"
            if args.full
            else f"EXTRAPOLATED from the subset by brute-force ray count "
            f"({_fmt_n(brute_sub)} -> {_fmt_n(brute_all)} rays)"
        )
        + f"; {down_share:.1%} of these rays are at sun-down steps (vertical panels)",
    )
    table.add(
        "",
        "  speed-up culled vs brute force, whole cycle",
        f"x{t_brute_full / cu_min:.1f}",
        f"x{t_brute_full / cu_med:.1f}",
        "",
        "",
        "brute-force time over the culled min / median",
    )
    same_shapes = np.array_equal(res_brute.masks.shapes, res_cull.masks.shapes) and (
        np.array_equal(res_brute.masks.offsets, res_cull.masks.offsets)
    )
    a, b = res_cull.masks.packed[sub], res_brute.masks.packed
    same_masks = same_shapes and a.shape == b.shape and np.array_equal(a, b)
    bad_bits = int(np.unpackbits(a ^ b).sum()) if a.shape == b.shape else -1
    bad_steps = int((a != b).any(axis=1).sum()) if a.shape == b.shape else -1
    lit_diff = float(np.abs(res_cull.lit_fraction[sub] - res_brute.lit_fraction).max())
    table.add(
        "",
        f"  masks culled == brute force, bit for bit ({sub.size} steps)",
        "yes" if same_masks else "NO",
        "",
        "",
        "OK" if same_masks else "FAIL",
        f"{a.size * 8:,} bits compared, {bad_bits} differ in {bad_steps} steps; "
        f"max |lit fraction diff| {lit_diff:.1e}",
    )
    if not same_masks:
        failures.append(f"culled 1 mm masks differ from brute force ({bad_bits} bits)")
    if lit_diff > 1e-12:
        failures.append(f"culled 1 mm lit fractions differ from brute force by {lit_diff:.2e}")
    table.add(
        "",
        f"  masks identical across the {repeats} culled runs",
        "yes" if stable else "NO",
        "",
        "",
        "OK" if stable else "FAIL",
    )
    if not stable:
        failures.append("repeated culled 1 mm runs gave different masks")
    on = res_exact.cos_incidence > 1e-9
    d_ex = np.abs(res_cull.lit_fraction - res_exact.lit_fraction)[on]
    table.add(
        "",
        "  info: |lit fraction 1 mm rays - exact|",
        f"{d_ex.max():.4f}",
        f"{np.median(d_ex):.1e}",
        "",
        "",
        f"max / median over sun-facing (step, cell); mean {d_ex.mean():.1e}",
    )
    del res_brute, res_cull, a, b

    # ==================================================================================
    # 4 and 5. Reference backends on a small subset of the throughput rays
    # ==================================================================================
    n_sub_steps = min(SUBSET_STEPS[mode], len(steps_tp))
    pick = np.linspace(0, len(steps_tp) - 1, n_sub_steps).round().astype(int)
    rows = np.concatenate([np.arange(step_bounds[i], step_bounds[i + 1]) for i in pick])
    sub_o, sub_d = np.ascontiguousarray(ray_o[rows]), np.ascontiguousarray(ray_d[rows])
    n_sub = len(rows)
    sub_note = f"{_fmt_n(n_sub)} rays: 5 mm, {n_sub_steps} sun-up steps of test 1"
    t_e = []
    ref = None
    for _ in range(max(10, repeats)):  # a few ms each: always several repeats
        dt, ref = _timed(lambda: toolkit(sub_o, sub_d))
        t_e.append(dt)
    e_med = statistics.median(t_e)
    table.add(
        "4-5",
        "embreex (toolkit path) on the subset  [rays/s]",
        _fmt_rate(n_sub / min(t_e)),
        _fmt_rate(n_sub / e_med),
        "",
        "",
        f"{_runs(t_e)}; {sub_note}",
    )

    def reference(num: str, backend: str, extra: str, n_threads: int, reps: int) -> None:
        try:
            tracer = make_occlusion_tracer(mesh, backend=backend, threads=n_threads)
        except Exception as exc:  # not installed: report, don't fail
            table.add(num, f"{backend}: unavailable", "", "", "", "skip", str(exc)[:90])
            return
        tracer(sub_o[:1024], sub_d[:1024])  # warm up (scene build)
        ts = []
        got = None
        for _ in range(reps):
            dt, got = _timed(lambda: tracer(sub_o, sub_d))
            ts.append(dt)
        bmin, bmed = min(ts), statistics.median(ts)
        assert got is not None and ref is not None
        table.add(
            num,
            f"{backend} on the subset  [rays/s]",
            _fmt_rate(n_sub / bmin),
            _fmt_rate(n_sub / bmed),
            "",
            "",
            f"{_runs(ts)}; {extra}",
        )
        table.add(
            "",
            f"  ratio {backend} / embreex  [rays/s]",
            f"{min(t_e) / bmin:.4f}" if min(t_e) / bmin < 0.01 else f"{min(t_e) / bmin:.3f}",
            f"{e_med / bmed:.4f}" if e_med / bmed < 0.01 else f"{e_med / bmed:.3f}",
            "",
            "info",
            f"hits differing from embreex: {int((got != ref).sum())} of {n_sub:,}",
        )

    # trimesh's engine queries an rtree index, which is not safe to share between threads:
    # the toolkit's threaded chunks crash it (RTreeError or a segfault), so it is timed on
    # one thread here and the threaded path is probed in a child process below
    reference("4", "triangle", "trimesh ray_triangle + rtree, 1 thread (see probe)", 1, repeats)
    if threads > 1:
        probe_o, probe_d = ray_o[: 4 * CHUNK_RAYS], ray_d[: 4 * CHUNK_RAYS]
        verdict = _probe_threaded_triangle(mesh, probe_o, probe_d, threads)
        ok_probe = verdict.startswith("ran")
        table.add(
            "",
            f"  probe: triangle backend with threads={threads} (child process)",
            "ok" if ok_probe else "CRASH",
            "",
            "",
            "info" if ok_probe else "BUG",
            f"{len(probe_o):,} rays = 4 chunks, 3 calls: {verdict}",
        )
    try:
        import open3d  # noqa: F401

        have_o3d = True
    except Exception:
        have_o3d = False
    if have_o3d:
        o3d_note = "RaycastingScene.test_occlusions, open3d's own threads"
        reference("5", "open3d", o3d_note, threads, max(5, repeats))
        # open3d is fast enough for the whole throughput set too
        o3d = make_occlusion_tracer(mesh, backend="open3d", threads=threads)
        o3d(ray_o, ray_d)  # warm up at full size (its first big call is slow)
        ts = []
        for _ in range(repeats):
            dt, got = _timed(lambda: o3d(ray_o, ray_d))
            ts.append(dt)
        table.add(
            "",
            "  open3d on the test-1 rays  [rays/s]",
            _fmt_rate(n_rays / min(ts)),
            _fmt_rate(n_rays / statistics.median(ts)),
            "",
            "info",
            f"{_runs(ts)}; ratio to toolkit embreex "
            f"{tk_min / min(ts):.3f} (min) {tk_med / statistics.median(ts):.3f} (median); "
            f"hits differing {int((got != hits_tk).sum())}",
        )
    else:
        table.add("5", "open3d: not importable", "", "", "", "skip")

    # --- summary ------------------------------------------------------------------------
    load1 = os.getloadavg()
    print()
    print("=" * 40 + " summary " + "=" * 40)
    print(table.render())
    print(
        f"total wall time {time.perf_counter() - t_start:.0f} s; load average at end "
        f"{load1[0]:.2f} {load1[1]:.2f} {load1[2]:.2f} (shared machine: timings are noisy)"
    )
    if failures:
        print("CORRECTNESS FAILED:")
        for f in failures:
            print(f"  - {f}")
        return 1
    print("correctness: OK (hits identical, masks identical bit for bit)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
