"""Benchmark of the string-wiring optimiser on the default scenario (issue 14).

Run: ``python bench/wiring.py [--repeats N] [--csv PATH]``. The 52 top cells in
4 strings of 13, one lunar cycle at 15 min (2881 steps). The shading table and
the PV temperature are computed once (or taken from the cache) and not timed.
Prints, per repeat, the wall time of :func:`lusee_sim.wiring.optimise_wiring` with its
default options, then min and median, the target (60 s), and the result: the
drawn and the optimised energy, the gain, the bound, the agreement of the starts
and the new strings. The machine is shared and noisy: read the min.
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import time

from lusee_sim.wiring import WiringOptions, optimise_wiring

from lusee.chain import ModelChain

TARGET_S = 60.0


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--csv", default="", help="write the optimised layout CSV here")
    parser.add_argument("--seed", type=int, default=0, help="seed of the first repeat")
    args = parser.parse_args()
    chain = ModelChain()
    table, layout = chain.shading, chain.layout
    temp = chain.pv_temperature_C
    print(
        f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores; "
        f"{table.n_steps} steps, {layout.n_cells} cells, the 'top' panel"
    )
    times, results = [], []
    for k in range(args.repeats):
        opts = WiringOptions(seed=args.seed + k)
        t0 = time.perf_counter()
        res = optimise_wiring(
            table, layout, chain.pv_config, temperature_C=temp, panel="top", options=opts
        )
        times.append(time.perf_counter() - t0)
        results.append(res)
        print(
            f"repeat {k + 1} (seed {args.seed + k}): {times[-1]:.1f} s, "
            f"{res.energy_Wh:.2f} Wh, {res.n_starts_at_best}/{len(res.starts)} starts at best"
        )
    best = max(results, key=lambda r: r.energy_Wh)
    print(
        f"optimise_wiring: min {min(times):.1f} s, median {statistics.median(times):.1f} s "
        f"(target {TARGET_S:.0f} s: {'met' if min(times) <= TARGET_S else 'MISSED'})"
    )
    print(f"drawn wiring      {best.energy_drawn_Wh:10.2f} Wh")
    print(
        f"optimised wiring  {best.energy_Wh:10.2f} Wh  (gain {best.gain_Wh:.2f} Wh, "
        f"{best.gain_percent:.2f} %)"
    )
    print(f"per-step rewiring {best.per_step_sorted_Wh:10.2f} Wh  (reference, not a bound)")
    print(f"every cell at MPP {best.upper_bound_Wh:10.2f} Wh  (upper bound)")
    print(
        "without bypass diodes: drawn {drawn:.2f} Wh, optimised {optimised:.2f} Wh".format(
            **best.energy_no_bypass_Wh
        )
    )
    print(f"fast evaluator vs full model on the search steps: {best.evaluator_error:+.2e}")
    spread = [r.energy_Wh for r in results]
    print(f"best over repeats: min {min(spread):.2f}, max {max(spread):.2f} Wh")
    for r in results:
        names = ", ".join(f"{s['name']} {s['energy_Wh']:.2f}" for s in r.starts)
        print(f"  starts: {names}")
    for sid, cells in best.strings.items():
        print(f"{sid}: {' '.join(cells)}")
    if args.csv:
        print(f"wrote {best.to_csv(args.csv)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
