"""Benchmark of the one-year study (``lusee run``'s ``year`` stage, issue 13).

Run: ``python bench/year.py [--repeats N] [--step 15min]``. On the default scenario
with the other report stages turned off (no trades, playback or extra layouts;
``conops.cycles = 1``), each repeat in a fresh output directory and a fresh result
cache:

* cold: every lunation of 2026 (13) shaded, its PV temperature and power at BOL and EOL;
* warm: the same directory again: every stage loaded from ``DIR/.stages``;
* baseline, measured in the same run: the first lunar day alone
  (:meth:`lusee.chain.ModelChain.lunation_chain` of lunation 1, BOL and EOL, cold
  cache), i.e. what one lunation of the year costs.

Prints min and median of the repeats for the year stage (from the stage log) and the
whole ``run_study`` call, with the ratios year / one lunation. Goals (issue 13): cold
under 180 s, warm under 1 s on the 2-core machine. The machine is shared: read the min.
"""

from __future__ import annotations

import argparse
import os
import statistics
import tempfile
import time
from pathlib import Path


def _stage_s(res: dict, name: str) -> float:
    return next(e["seconds"] for e in res["stages"] if e["stage"] == name)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--step", default="15min")
    args = parser.parse_args()
    from lusee.chain import ModelChain
    from lusee.scenario import default_scenario
    from lusee.study import run_study

    sc = default_scenario().with_overrides(
        {
            "time.step": args.step,
            "report.trades": False,
            "report.playback": False,
            "report.layout_tops": ["border"],
            "conops.cycles": 1,
        }
    )
    base, cold, warm, cold_total, warm_total = [], [], [], [], []
    n_lunations = 0
    stages: list = []
    for _ in range(args.repeats):
        with tempfile.TemporaryDirectory() as tmp:
            os.environ["LUSEE_CACHE_DIR"] = str(Path(tmp) / "base-cache")
            t0 = time.perf_counter()
            chain = ModelChain(sc)
            first = chain.lunations().iloc[0]
            one = chain.lunation_chain(first.sunrise_utc, first.sunset_utc)
            _ = one.power, one.with_pv({"pv.life": "eol"}).power
            base.append(time.perf_counter() - t0)

            os.environ["LUSEE_CACHE_DIR"] = str(Path(tmp) / "cache")
            t0 = time.perf_counter()
            res = run_study(sc, Path(tmp) / "out", progress=False)
            cold_total.append(time.perf_counter() - t0)
            cold.append(_stage_s(res, "year"))
            stages = stages or res["stages"]
            n_lunations = res["summary"]["year"]["n_lunations"]
            t0 = time.perf_counter()
            again = run_study(sc, Path(tmp) / "out", progress=False)
            warm_total.append(time.perf_counter() - t0)
            warm.append(_stage_s(again, "year"))
            assert {e["status"] for e in again["stages"]} == {"cached"}
            assert again["summary"]["year"] == res["summary"]["year"]

    def row(name: str, xs: list[float]) -> str:
        return (
            f"{name:<44} min {min(xs):8.3f} s  median {statistics.median(xs):8.3f} s  "
            f"/one lunation {min(xs) / min(base):7.3f}"
        )

    print(f"one-year study, {n_lunations} lunations at {args.step}, {args.repeats} repeats")
    print(row("baseline: one lunation, BOL + EOL (cold)", base))
    print(row("year stage, cold (goal < 180 s)", cold))
    print(row("year stage, warm (goal < 1 s)", warm))
    print(row("run_study total, cold", cold_total))
    print(row("run_study total, warm (every stage cached)", warm_total))
    print(f"{os.cpu_count()} cores, load {os.getloadavg()}; stages of the first cold run:")
    for e in stages:
        print(f"  {e['stage']:<16} {e['seconds']:7.2f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
