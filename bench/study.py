"""Benchmark of ``lusee run`` (lusee.study.run_study) on the built-in default scenario.

Run: ``python bench/study.py [--repeats N]``. Three timings, each the min and
median of the repeats:

* cold: a fresh output directory and a fresh result cache (every stage runs,
  every shading table is traced);
* fresh directory, warm result cache (the shading tables and relay passes
  come from ``$LUSEE_CACHE_DIR``; power, ConOps, trades, figures and playback
  run): what a user sees for a new output directory;
* rerun: the same directory again (every stage is loaded from ``DIR/.stages``).

Prints the per-stage seconds of the cold run and the ratios warm/cold and
rerun/cold. The machine is shared and noisy: read the min.
"""

from __future__ import annotations

import argparse
import os
import statistics
import tempfile
import time
from pathlib import Path


def _timed(fn) -> tuple[float, object]:
    t0 = time.perf_counter()
    out = fn()
    return time.perf_counter() - t0, out


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=2)
    args = parser.parse_args()
    from lusee.scenario import default_scenario
    from lusee.study import run_study

    scenario = default_scenario()
    cold, warm, rerun = [], [], []
    stages = None
    for _ in range(args.repeats):
        with tempfile.TemporaryDirectory() as tmp:
            os.environ["LUSEE_CACHE_DIR"] = str(Path(tmp) / "cache")
            t, res = _timed(lambda tmp=tmp: run_study(scenario, Path(tmp) / "a", progress=False))
            cold.append(t)
            stages = stages or res["stages"]
            t, _ = _timed(lambda tmp=tmp: run_study(scenario, Path(tmp) / "b", progress=False))
            warm.append(t)
            t, res = _timed(lambda tmp=tmp: run_study(scenario, Path(tmp) / "b", progress=False))
            rerun.append(t)
            assert {e["status"] for e in res["stages"]} == {"cached"}

    def row(name: str, xs: list[float]) -> str:
        return (
            f"{name:<32} min {min(xs):7.2f} s  median {statistics.median(xs):7.2f} s  "
            f"/cold {min(xs) / min(cold):5.3f}"
        )

    print(f"lusee run on the default scenario, {os.cpu_count()} cores, load {os.getloadavg()}")
    print(row("cold (nothing cached)", cold))
    print(row("new directory, warm cache", warm))
    print(row("rerun (stages cached)", rerun))
    print("stages of the first cold run:")
    for e in stages:
        print(f"  {e['stage']:<16} {e['seconds']:6.2f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
