"""Benchmark of the ConOps simulator and the mission planner: 13 lunar cycles (a year) at
15 min, shading already cached.

Run: ``python bench/conops.py [--cycles N] [--repeats N]``. A first, untimed run
fills the result cache (shading table and relay passes over the run's window);
the timed repeats then run the whole ``ModelChain.conops`` (sun, PV power model,
planner with its verification runs, the DCB rules, battery, SSD, thermal,
summaries). Prints min and median of the repeats, the stage breakdown of one
run, the ratio to the target (the cycles in at most 20 s); then the planning
alone (:func:`lusee_sim.conops.operate_conops` on the chain's inputs: the mission
planner's LP solves and verifying simulations) against the per-cycle planner
on the same inputs (a baseline measured in the same run) and against the goal
of 60 s for 13 cycles; and, as a baseline
measured in the same run, the plain energy-counting SOC integrator
(:func:`lusee_sim.battery.integrate_soc`) over the same grid: the ratio says how much
the DCB's per-step rules cost over bare battery bookkeeping. The machine is
shared and noisy: read the min.
"""

from __future__ import annotations

import argparse
import cProfile
import os
import platform
import pstats
import statistics
import time

import numpy as np

from lusee.scenario import default_scenario

TARGET_S = 20.0
PLANNER_GOAL_S = 60.0


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cycles", type=int, default=13)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    from lusee_sim.battery import integrate_soc

    from lusee.chain import ModelChain

    scenario = default_scenario()
    print(f"python {platform.python_version()}, {os.cpu_count()} cores, load {os.getloadavg()}")
    t0 = time.perf_counter()
    res = ModelChain(scenario).conops(cycles=args.cycles)
    print(f"warm-up run (fills the cache): {time.perf_counter() - t0:.2f} s")
    n = len(res.series)
    times = []
    for _ in range(args.repeats):
        t0 = time.perf_counter()
        again = ModelChain(scenario).conops(cycles=args.cycles)
        times.append(time.perf_counter() - t0)
    same = again.series.equals(res.series)
    net = (res.series["pv_used_W"] + res.series["pv_spilled_W"] - res.series["load_W"]).to_numpy()
    base = []
    for _ in range(max(args.repeats, 5)):
        t0 = time.perf_counter()
        integrate_soc(net, 0.25)
        base.append(time.perf_counter() - t0)
    prof = cProfile.Profile()
    prof.enable()
    ModelChain(scenario).conops(cycles=args.cycles)
    prof.disable()
    stats = pstats.Stats(prof)
    stage = {
        "PV power model (run_power)": "run_power",
        "sun positions": "sun_position",
        "shading table (cache read)": "_shade",
        "relay passes (cache read)": "relay_passes",
        "DCB rules + battery + SSD + thermal": "simulate_conops",
        "sun events (cycle bounds)": "sun_events",
    }
    cum = {}
    for (_, _, fn), row in stats.stats.items():
        for label, name in stage.items():
            if fn == name:
                cum[label] = cum.get(label, 0.0) + row[3]
    print(f"{args.cycles} lunar cycles at 15 min: {n} steps, {res.summary['relay_passes']} passes")
    print(
        f"ModelChain.conops: min {min(times):.2f} s, median {statistics.median(times):.2f} s "
        f"({', '.join(f'{t:.2f}' for t in times)}); target {TARGET_S:.0f} s: "
        + ("OK" if min(times) <= TARGET_S else "MISS")
        + f" (min / target = {min(times) / TARGET_S:.2f})"
    )
    iterations = res.summary["plan"]["iterations"]
    print(f"planner verification runs: {iterations}")
    for label, t in cum.items():
        print(f"  {label:<40} {t:6.2f} s (profiled run)")
    loop = cum.get("DCB rules + battery + SSD + thermal", np.nan) / iterations
    print(
        f"baseline integrate_soc over the same {n} steps: min {min(base) * 1e3:.1f} ms; "
        f"DCB loop per run / baseline = {loop / min(base):.1f}"
    )
    print(f"repeat runs identical: {same}")
    s = res.summary
    print(
        f"night duty {s['plan']['night_duty']:.1%}, dawn SOC min {min(s['dawn_soc']):.3f}, "
        f"science {np.mean(s['science_h_per_night'][1:]):.1f} h per night, data returned "
        f"{s['data_returned_GB']:.1f} GB, safe-mode entries {s['safe_mode_entries']}"
    )
    _planner(scenario, args)
    return 0 if same else 1


def _planner(scenario, args) -> None:
    """Planning alone: the mission planner against the per-cycle planner."""
    import dataclasses

    from lusee_sim.conops import operate_conops

    from lusee.chain import ModelChain

    chain = ModelChain(scenario)
    inputs = chain._conops_inputs(args.cycles)
    cycle = {**inputs, "planner": dataclasses.replace(inputs["planner"], planner="cycle")}
    out = {}
    for name, kw in (("mission", inputs), ("per-cycle", cycle)):
        times = []
        for _ in range(args.repeats):
            t0 = time.perf_counter()
            res = operate_conops(**kw)
            times.append(time.perf_counter() - t0)
        out[name] = (times, res)
    (tm, rm), (tc, _) = out["mission"], out["per-cycle"]
    print(
        f"planning {args.cycles} cycles: mission planner min {min(tm):.2f} s, median "
        f"{statistics.median(tm):.2f} s ({rm.summary['plan']['iterations']} verifying runs); "
        f"per-cycle planner min {min(tc):.2f} s; mission / per-cycle = {min(tm) / min(tc):.2f}; "
        f"goal {PLANNER_GOAL_S:.0f} s: "
        + ("OK" if min(tm) <= PLANNER_GOAL_S else "MISS")
        + f" (min / goal = {min(tm) / PLANNER_GOAL_S:.3f})"
    )
    for name, (_, r) in out.items():
        s = r.summary
        print(
            f"  {name:<10} returned {s['data_returned_GB']:.2f} of {s['data_produced_GB']:.2f} "
            f"GB, safe mode {s['safe_mode_h']:.1f} h, SSD peak "
            f"{r.series['stored_GB'].max():.2f} GB, lowest dawn SOC {min(s['dawn_soc']):.3f}, "
            f"science {s['science_h']:.0f} h"
        )


if __name__ == "__main__":
    raise SystemExit(main())
