"""The ``sampled`` lit-fraction engine against its own earlier version (issue 11).

Run from the repository root::

    python bench/sampled.py                  # open-1000000, the whole lunar day, 3 repeats
    python bench/sampled.py --repeats 5 --case open-10000 --steps 720

Times ``lusee_geom.sampled.sampled_lit_fraction`` on a cached CAD mesh of
bench/cad_meshes.py (``--case``, default ``open-1000000``: 1 M triangles, 3 % of
the faces dropped) over the default scenario's lunar cycle at 15 min (2881
body-frame sun vectors, as bench/cad.py), and in the same run the baseline: the
module as it was at ``--baseline`` (a git revision, loaded from ``git show``) with
embreex's own ray loop (``EmbreeScene.run``, which holds the GIL), as the
baseline traced. Both are warmed once on 64 steps (BVH, compilation); the
repeats alternate baseline and new, so that both see the same machine load.

Prints, per version, wall and CPU seconds (CPU of the whole process, all
threads: on a shared machine the wall time also counts waits for a core) as
min / median over the repeats, the rays traced, the ratios new / baseline, the
load average before and after, and whether the results are the same: max
|lit_fraction| and |error_bound| differences (expected 0), rays and unresolved
squares equal. Writes bench/results/sampled.json (not in git). Exit status 1 when
the results differ by more than 1e-12; a missed time goal only prints MISS.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import statistics
import subprocess
import sys
import time
import types
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
RESULTS = HERE / "results"

#: The commit before the speed-up of the sampled engine (the in-run baseline).
BASELINE_REV = "a2c64d4"
#: Goal of issue 11 for the whole day on open-1000000 [s wall].
GOAL_S = 10.0
#: Largest allowed difference from the baseline [lit fraction].
SAME_TOL = 1e-12


def _baseline_module(rev: str) -> types.ModuleType:
    """lusee_geom/sampled.py at ``rev``, as a module of its own."""
    src = subprocess.run(
        ["git", "show", f"{rev}:lusee_geom/sampled.py"],
        cwd=ROOT, capture_output=True, text=True, check=True,
    ).stdout  # fmt: skip
    mod = types.ModuleType("sampled_baseline")
    mod.__file__ = f"<{rev}:lusee_geom/sampled.py>"
    sys.modules[mod.__name__] = mod  # dataclasses look their module up
    exec(compile(src, mod.__file__, "exec"), mod.__dict__)
    return mod


@contextlib.contextmanager
def _embreex_loop():
    """Trace with embreex's EmbreeScene.run (the baseline's tracer): no compiled
    loop, and no acceleration structure kept from (or for) the other version."""
    import lusee_geom.raytrace as rt

    saved = rt._embree_direct
    rt._embree_direct = lambda mesh: None
    rt._BUILT.clear()
    try:
        yield
    finally:
        rt._embree_direct = saved
        rt._BUILT.clear()


def _run(fn, scene, s, threads, baseline: bool):
    ctx = _embreex_loop() if baseline else contextlib.nullcontext()
    with ctx:
        fn(scene, s[:64], threads=threads)  # warm: BVH, compilation
        t0, c0 = time.perf_counter(), time.process_time()
        got = fn(scene, s, threads=threads)
        return time.perf_counter() - t0, time.process_time() - c0, got


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--case", default="open-1000000")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--steps", type=int, default=None, help="first N steps only")
    ap.add_argument("--threads", type=int, default=None)
    ap.add_argument("--baseline", default=BASELINE_REV, help="git revision of the baseline")
    args = ap.parse_args(argv)

    sys.path.insert(0, str(HERE))
    import cad

    from lusee_geom.sampled import sampled_lit_fraction

    old = _baseline_module(args.baseline).sampled_lit_fraction
    s = cad._sun(False)[: args.steps]
    scene = cad._scene(args.case)
    load0 = os.getloadavg()
    runs: dict[str, list[tuple[float, float]]] = {"baseline": [], "new": []}
    res = {}
    for _ in range(args.repeats):
        for name, fn in (("baseline", old), ("new", sampled_lit_fraction)):
            wall, cpu, res[name] = _run(fn, scene, s, args.threads, name == "baseline")
            runs[name].append((wall, cpu))
            print(f"  {name:8s} wall {wall:6.2f} s  cpu {cpu:6.2f} s", flush=True)
    load1 = os.getloadavg()
    a, b = res["baseline"], res["new"]
    d_lit = float(np.abs(a.lit_fraction - b.lit_fraction).max())
    d_err = float(np.abs(a.error_bound - b.error_bound).max())
    same = (
        d_lit <= SAME_TOL
        and d_err <= SAME_TOL
        and a.rays_traced == b.rays_traced
        and a.squares_unresolved == b.squares_unresolved
    )
    out: dict = {"case": args.case, "n_steps": len(s), "load": [load0, load1]}
    print(
        f"\nsampled lit fractions, {args.case}, {len(s)} steps, {args.repeats} repeats, "
        f"load average {load0[0]:.2f} -> {load1[0]:.2f}"
    )
    print(f"{'':10s}{'wall min':>10s}{'median':>9s}{'cpu min':>10s}{'median':>9s}{'rays':>12s}")
    for name, r in runs.items():
        w, c = [x[0] for x in r], [x[1] for x in r]
        out[name] = {"wall_s": w, "cpu_s": c, "rays": res[name].rays_traced}
        print(
            f"{name:10s}{min(w):10.2f}{statistics.median(w):9.2f}{min(c):10.2f}"
            f"{statistics.median(c):9.2f}{res[name].rays_traced:12d}"
        )
    wo, wn = [x[0] for x in runs["baseline"]], [x[0] for x in runs["new"]]
    co, cn = [x[1] for x in runs["baseline"]], [x[1] for x in runs["new"]]
    out["ratio"] = {
        "wall_min": min(wn) / min(wo),
        "wall_median": statistics.median(wn) / statistics.median(wo),
        "cpu_min": min(cn) / min(co),
        "cpu_median": statistics.median(cn) / statistics.median(co),
    }
    print(
        "new / baseline: wall {wall_min:.2f} (min) {wall_median:.2f} (median), "
        "cpu {cpu_min:.2f} (min) {cpu_median:.2f} (median)".format(**out["ratio"])
    )
    out["same"] = {"max_dlit": d_lit, "max_dbound": d_err, "ok": same}
    print(
        f"results: max |d lit| {d_lit:.3g}, max |d bound| {d_err:.3g}, rays "
        f"{'equal' if a.rays_traced == b.rays_traced else 'DIFFER'}, unresolved "
        f"{'equal' if a.squares_unresolved == b.squares_unresolved else 'DIFFER'}: "
        f"{'same' if same else 'DIFFERENT'}"
    )
    if args.case == "open-1000000" and args.steps is None:
        ok = min(wn) <= GOAL_S
        print(f"goal: whole day <= {GOAL_S:g} s wall: {min(wn):.2f} s {'ok' if ok else 'MISS'}")
    RESULTS.mkdir(exist_ok=True)
    (RESULTS / "sampled.json").write_text(json.dumps(out, indent=1))
    return 0 if same else 1


if __name__ == "__main__":
    sys.exit(main())
