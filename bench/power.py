"""Benchmark of the PV power chain on the default scenario (one lunar cycle, 15 min).

Run: ``python bench/power.py [--repeats N]``. The shading table is computed
once (or taken from the cache) and is not timed. Prints min and median of the
repeats for the electrical model (strings at the global MPP, bypass per cell
and none) and for the simple model measured in the same run, the ratio
electrical / simple, and the target (a lunar cycle for all strings in at most
2 s). The machine is shared and noisy: read the min.
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import time

from lusee_sim.power import PVConfig, run_power

from lusee.chain import ModelChain
from lusee.scenario import default_scenario

TARGET_S = 2.0


def _time(fn, repeats: int) -> list[float]:
    out = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t0)
    return out


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    scenario = default_scenario()
    chain = ModelChain(scenario)
    table, layout, site = chain.shading, chain.layout, scenario.site()
    print(
        f"python {platform.python_version()}, {os.cpu_count()} cores; "
        f"{table.n_steps} steps x {table.n_cells} cells, {len(layout.strings)} strings"
    )
    cases = {
        "simple (baseline)": PVConfig(model="simple"),
        "electrical, bypass per cell": PVConfig(),
        "electrical, no bypass": PVConfig(string={"bypass_diodes": "none", "bypass_vf_V": 0.4}),
        "electrical, per-panel MPP": PVConfig(mpp="panel"),
        "electrical, P&O tracker": PVConfig(tracker="perturb-observe"),
    }
    times = {}
    energy = {}
    for name, config in cases.items():
        run_power(table, layout, config, site=site)  # warm (fit cache, imports)
        times[name] = _time(lambda c=config: run_power(table, layout, c, site=site), args.repeats)
        energy[name] = run_power(table, layout, config, site=site).energy_Wh()["total"]
    base = min(times["simple (baseline)"])
    print(f"{'case':<30} {'min s':>8} {'median s':>9} {'x simple':>9} {'energy Wh':>10}  target")
    for name, t in times.items():
        status = "" if name.startswith("simple") else (
            "PASS" if min(t) <= TARGET_S else "MISS") + f" (<= {TARGET_S} s)"  # fmt: skip
        print(f"{name:<30} {min(t):>8.3f} {statistics.median(t):>9.3f} {min(t) / base:>9.1f} "
              f"{energy[name]:>10.0f}  {status}")  # fmt: skip
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
