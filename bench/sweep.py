"""Misalignment-sweep benchmark (issue 11): the LUT (cold and cached) and the sweep.

Run from the repository root::

    python bench/sweep.py             # 3 repeats of a 3 x 3 x 2 sweep at 15 min
    python bench/sweep.py --quick     # 1 repeat of a 2 x 2 x 1 sweep
    python bench/sweep.py --quick --block   # 1 repeat of one 24-attitude block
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
  engine, serial, on the same attitudes; ``batched (numpy)``: the batched engine
  with ``LUSEE_SIM_BACKEND=numpy``, i.e. the grid-and-golden-section string MPP
  (``lusee_sim.string._mpp_rows``) and the vectorised cell solver this work
  replaces when numba is installed. Wall and process CPU seconds per attitude
  (min / median of the repeats), the ratios, and the largest relative difference
  of ``energy_day_Wh`` between the engines.
* the string MPP alone, on the inputs of one batched run (captured): the
  compiled interval-Newton kernel against ``_mpp_rows``, wall and CPU.
* where the batched time goes (one profiled run): string MPP, the converter's
  window search (``lusee_sim.converter._track``, on top of the MPP), panel
  temperature, the efficiency table, LUT interpolation, the rest.
* with ``--cad CASE`` (a bench/cad_meshes.py case, e.g. ``open-1000000``): the
  LUT of that assembly (``cached_lut(scene, method=--cad-method)``), cold and cached.
* one block alone: ``lusee.trades._run_lut_batch`` on the run's largest block
  (24 attitudes with ``--block``), what every block of the 21^3 sweep costs
  without the trade's set-up (the ephemeris; the aligned attitude's own block).
* the 21^3 sweep: extrapolated from the one-block time (serial, and divided by
  the worker count for the local executor); measured with ``--full`` (wall,
  the workers' CPU, and the workers' CPU per attitude against the per-attitude
  and NumPy-backend engines' of the same run).

Prints a table (min / median of the repeats) and writes bench/results/sweep.json
(not in git). The machine is shared: the load average is printed at the start
and end, and CPU seconds are given beside wall seconds (on a loaded machine the
wall time is mostly waiting). Speed never changes the exit status; an energy
difference above 1e-6 between the engines does (exit 1).
"""

from __future__ import annotations

import argparse
import cProfile
import json
import os
import pstats
import resource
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


def _timed(fn):
    """(result, wall seconds, process CPU seconds) of ``fn()``."""
    t0, c0 = time.perf_counter(), time.process_time()
    res = fn()
    return res, time.perf_counter() - t0, time.process_time() - c0


class _Backend:
    """``LUSEE_SIM_BACKEND`` set for the duration of a ``with`` block (None: unset)."""

    def __init__(self, value: str | None) -> None:
        self.value = value

    def __enter__(self):
        from lusee_sim.string import BACKEND_ENV

        self.key, self.old = BACKEND_ENV, os.environ.get(BACKEND_ENV)
        if self.value is None:
            os.environ.pop(self.key, None)
        else:
            os.environ[self.key] = self.value
        return self

    def __exit__(self, *exc) -> None:
        if self.old is None:
            os.environ.pop(self.key, None)
        else:
            os.environ[self.key] = self.old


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
        "string MPP": cum.get("sim/string.py:_mpp_of_rows", 0.0),
        "converter window": cum.get("sim/converter.py:_track", 0.0),
        "panel temperature": cum.get("sim/panel_thermal.py:cell_temperature_C", 0.0),
        "efficiency table": cum.get("sim/efficiency.py:effective_irradiance_W_m2", 0.0),
        "LUT interpolation": cum.get("lusee_geom/lut.py:lit_fraction_at", 0.0),
    }
    parts["rest"] = max(0.0, total - sum(parts.values()))
    return {"total_s": total, **{k: v for k, v in parts.items()}}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--full", action="store_true", help="also run the 21^3 sweep")
    ap.add_argument("--block", action="store_true", help="sweep one block of 24 attitudes")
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

    # --- the sweep, the engines and backends, same attitudes, serial
    from lusee_sim import string as string_mod

    backend = string_mod.string_backend()
    out["backend"] = backend
    _, t_compile, _ = _timed(trades._compile_kernels)
    out["first_string_mpp_s"] = t_compile  # numba compiles every kernel here
    print(f"\nstring backend: {backend} (first call, compiling: {t_compile:.1f} s)", flush=True)
    axes = ((-10.0, 0.0), (0.0, 10.0), (0.0,)) if args.quick else (
        (-10.0, 0.0, 10.0), (-10.0, 0.0, 10.0), (0.0, 10.0))  # fmt: skip
    if args.block:  # one full block of BATCH_ATTITUDES = 24 attitudes (4 x 3 x 2)
        axes = ((-10.0, -3.0, 3.0, 10.0), (-10.0, 0.0, 10.0), (0.0, 10.0))
    n_att = len(axes[0]) * len(axes[1]) * len(axes[2])
    runs = {"per-attitude": ("per-attitude", None), "batched": ("batched", None)}
    if backend == "numba":
        runs["batched (numpy)"] = ("batched", "numpy")
    wall: dict[str, list[float]] = {k: [] for k in runs}
    cpu: dict[str, list[float]] = {k: [] for k in runs}
    frames = {}
    for _ in range(repeats):
        for name, (engine, be) in runs.items():
            with _Backend(be):
                res, w, c = _timed(
                    lambda engine=engine: trades.misalignment_trade(
                        sc, *axes, lut=lut, step=args.step, engine=engine
                    )
                )
            wall[name].append(w / n_att)
            cpu[name].append(c / n_att)
            frames[name] = res.frame
    a = frames["per-attitude"].set_index("label")["energy_day_Wh"]
    diffs = {}
    for name in runs:
        b = frames[name].set_index("label")["energy_day_Wh"].loc[a.index]
        diffs[name] = float(np.max(np.abs(b - a) / np.abs(a)))
    diff = max(diffs.values())
    out["n_attitudes"] = n_att
    out["per_attitude"] = {k: {"wall": _stat(wall[k]), "cpu": _stat(cpu[k])} for k in runs}
    out["energy_max_rel_diff_vs_per_attitude"] = diffs
    print(f"\nsweep of {n_att} attitudes at {args.step}, serial, seconds per attitude:")
    print(f"  {'':16s} {'wall min':>9s} {'median':>8s} {'cpu min':>9s} {'median':>8s}  dE/E")
    for k in runs:
        print(
            f"  {k:16s} {min(wall[k]):9.3f} {statistics.median(wall[k]):8.3f} "
            f"{min(cpu[k]):9.3f} {statistics.median(cpu[k]):8.3f}  {diffs[k]:.1e}",
            flush=True,
        )
    ratios = {}
    for k in runs:
        if k != "batched":
            ratios[k] = {
                "wall": min(wall[k]) / min(wall["batched"]),
                "cpu": min(cpu[k]) / min(cpu["batched"]),
            }
            print(
                f"  batched is {ratios[k]['wall']:.1f}x (wall) / {ratios[k]['cpu']:.1f}x (cpu) "
                f"faster than {k}"
            )
    out["ratios_min"] = ratios

    # --- the string MPP alone, on the inputs of one batched run (the strings the
    # converter's window search gets)
    from lusee_sim import converter as converter_mod

    captured = []
    original = string_mod.string_mpp
    track = converter_mod.track_string_in_window

    def capture(cell, g, t, window, **kw):
        captured.append((cell, np.array(g), np.array(t), kw))
        return track(cell, g, t, window, **kw)

    converter_mod.track_string_in_window = capture
    try:
        trades.misalignment_trade(sc, *axes, lut=lut, step=args.step)
    finally:
        converter_mod.track_string_in_window = track
    cell, g, t, kw = captured[0]
    mpp: dict[str, dict] = {}
    for name, be in (("kernel", None), ("_mpp_rows", "numpy")) if backend == "numba" else (
            ("_mpp_rows", "numpy"),):  # fmt: skip
        ws, cs = [], []
        with _Backend(be):
            for _ in range(max(3, repeats)):
                ref, w, c = _timed(lambda be=be: original(cell, g, t, **kw))
                ws.append(w / n_att)
                cs.append(c / n_att)
        mpp[name] = {"wall": _stat(ws), "cpu": _stat(cs), "power_W": ref.power_W}
    n_rows = int(np.prod(g.shape[:-1]))
    print(f"\nstring MPP alone ({n_rows} strings of {g.shape[-1]} cells), seconds per attitude:")
    for k, v in mpp.items():
        print(
            f"  {k:10s} wall min {v['wall']['min_s']:.4f} median {v['wall']['median_s']:.4f}  "
            f"cpu min {v['cpu']['min_s']:.4f} median {v['cpu']['median_s']:.4f}"
        )
    if "kernel" in mpp:
        p_new, p_old = mpp["kernel"]["power_W"], mpp["_mpp_rows"]["power_W"]
        on = p_old > 0
        rel = (p_new[on] - p_old[on]) / p_old[on]
        r_w = mpp["_mpp_rows"]["wall"]["min_s"] / mpp["kernel"]["wall"]["min_s"]
        r_c = mpp["_mpp_rows"]["cpu"]["min_s"] / mpp["kernel"]["cpu"]["min_s"]
        out["string_mpp_ratio"] = {"wall": r_w, "cpu": r_c}
        out["string_mpp_rel_diff"] = {"min": float(rel.min()), "max": float(rel.max())}
        print(
            f"  kernel {r_w:.1f}x (wall) / {r_c:.1f}x (cpu) faster; power (kernel - old) / old "
            f"from {rel.min():.1e} to {rel.max():.1e}"
        )
    for v in mpp.values():
        v.pop("power_W")
    out["string_mpp_per_attitude"] = mpp

    # --- one block alone (trades._run_lut_batch on the largest block of the run): what
    # every block of the 21^3 sweep costs, without the trade's set-up (the ephemeris,
    # the aligned attitude's own block when it is not in the grid)
    blocks = []
    run_batch = trades._run_lut_batch

    def grab(chunk, lut=None):
        blocks.append(chunk)
        return run_batch(chunk, lut)

    trades._run_lut_batch = grab
    try:
        trades.misalignment_trade(sc, *axes, lut=lut, step=args.step)
    finally:
        trades._run_lut_batch = run_batch
    block = max(blocks, key=lambda b: len(b.attitudes))
    n_blk = len(block.attitudes)
    bw, bc = [], []
    for _ in range(max(3, repeats)):
        _, w, c = _timed(lambda: run_batch(block, lut))
        bw.append(w / n_blk)
        bc.append(c / n_blk)
    out["one_block_per_attitude"] = {"attitudes": n_blk, "wall": _stat(bw), "cpu": _stat(bc)}
    print(
        f"\none block alone ({n_blk} attitudes, _run_lut_batch), seconds per attitude: "
        f"wall min {min(bw):.4f} median {statistics.median(bw):.4f}, "
        f"cpu min {min(bc):.4f} median {statistics.median(bc):.4f}"
    )

    split = _profile_split(lambda: trades.misalignment_trade(sc, *axes, lut=lut, step=args.step))
    out["batched_profile_s"] = split
    print("  batched, where the time goes (one profiled run):")
    for k, v in split.items():
        if k != "total_s":
            print(f"    {k:18s} {v:6.2f} s  ({v / split['total_s']:.0%})")

    per_w, per_c = min(bw), min(bc)  # one block alone: what each block of the sweep costs
    est = {
        "from": "one block alone, min",
        "serial_wall_s": per_w * N_FULL,
        "serial_cpu_s": per_c * N_FULL,
        f"local_{args.workers}_cpu_bound_s": per_c * N_FULL / max(1, args.workers),
    }
    out["full_estimate_s"] = est
    local = est[f"local_{args.workers}_cpu_bound_s"]
    print(
        f"\n21^3 = {N_FULL} attitudes at {args.step}: about {est['serial_wall_s'] / 60:.0f} min "
        f"serial at this load ({est['serial_cpu_s'] / 60:.0f} min of CPU), "
        f"{local / 60:.1f} min on {args.workers} local workers with a core each "
        f"(goal {GOAL_SWEEP_S / 60:.0f} min: {'ok' if local <= GOAL_SWEEP_S else 'MISS'})"
    )
    if args.full:
        ax = np.linspace(-10.0, 10.0, 21)
        c0 = resource.getrusage(resource.RUSAGE_CHILDREN)
        res, w, c = _timed(
            lambda: trades.misalignment_trade(
                sc, ax, ax, ax, "local", lut=lut, step=args.step, progress=True
            )
        )
        c1 = resource.getrusage(resource.RUSAGE_CHILDREN)
        child = (c1.ru_utime + c1.ru_stime) - (c0.ru_utime + c0.ru_stime)
        out["full_s"] = w
        out["full_cpu_s"] = {"parent": c, "workers": child}
        per_att = child / N_FULL
        out["full_worker_cpu_per_attitude_s"] = per_att
        out["full_ratio_cpu_per_attitude"] = {
            k: min(cpu[k]) / per_att for k in runs if k != "batched"
        }
        print(
            f"21^3 measured: {w / 60:.1f} min wall, {child / 60:.1f} min of worker CPU "
            f"({len(res.frame)} cases, load {os.getloadavg()}): {per_att:.4f} s of worker CPU "
            f"per attitude, "
            + ", ".join(
                f"{r:.1f}x less than {k} in this run"
                for k, r in out["full_ratio_cpu_per_attitude"].items()
            )
        )
    out["load_end"] = os.getloadavg()
    print(f"load average at end: {os.getloadavg()}")
    RESULTS.mkdir(parents=True, exist_ok=True)
    (RESULTS / "sweep.json").write_text(json.dumps(out, indent=2) + "\n")
    return 1 if diff > 1e-6 else 0


if __name__ == "__main__":
    sys.exit(main())
