"""Dawn power, side-fraction and tilt trades before and after each PV model change (issue 13).

Run: ``python bench/pv_steps.py [--step 15min] [--trade-step 1h]``. Three models on the
default scenario's first lunar day (2026-01), each a set of ``pv.*`` overrides:

1. before: the efficiency from the data sheet's coefficients alone (linear law in the
   simple model, DeSoto's translation in the single-diode cells, cells taken at -200 C
   at the coldest) and an unlimited converter (measured IAM and the panel energy
   balance already in, as on main before this change);
2. + the efficiency table (built-in: saturating cold gain, 1.25x at -150 C; the
   single-diode cells follow it, inside its range);
3. + the converter's input window (20-33.6 V per string): the default.

Prints one Markdown table per quantity: energy per lunar day per panel, East power 1 h
after sunrise and in the first 24 h, the window's losses, and the side-fraction
(f = 0.2, 0.5, 1) and tilt (from horizontal: 90 = vertical, 0 = flat) trades' energy
per lunar day and mean dawn power over the first 24 h. The output is pasted in
``docs/validation.md``.
"""

from __future__ import annotations

import argparse
import time

STEPS: tuple[tuple[str, dict[str, object]], ...] = (
    ("before (data sheet, no window)", {"pv.efficiency_model": "datasheet",
                                        "pv.converter_window": False}),
    ("+ efficiency table", {"pv.efficiency_model": "table", "pv.converter_window": False}),
    ("+ converter window (default)", {"pv.efficiency_model": "table",
                                      "pv.converter_window": True}),
)  # fmt: skip

FRACTIONS = (0.2, 0.5, 1.0)
TILTS_DEG = (90.0, 0.0)  # side panels from horizontal: vertical (the default), flat


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--step", default="15min", help="time step of the lunar day")
    parser.add_argument("--trade-step", default="1h", help="time step of the trades")
    args = parser.parse_args()

    from lusee_sim.power import dawn_power

    from lusee.chain import ModelChain
    from lusee.executors import SerialExecutor
    from lusee.scenario import default_scenario
    from lusee.trades import side_fraction_trade, tilt_trade

    t0 = time.perf_counter()
    base = default_scenario().with_overrides({"time.step": args.step})
    chain = ModelChain(base)
    rise = chain.lunar_day_energy()["sunrise_utc"].iloc[0]
    rows, trades = [], []
    for name, pv in STEPS:
        c = chain.with_pv(pv, source=name)
        p = c.power
        day = c.lunar_day_energy().iloc[0]
        dawn = dawn_power(p, rise)
        w = p.window_losses()
        rows.append((name, day, dawn, w))
        sc = base.with_overrides(pv, source=name)
        ex = SerialExecutor()
        sf = side_fraction_trade(sc, FRACTIONS, ex, step=args.trade_step).frame
        tl = tilt_trade(sc, TILTS_DEG, ex, step=args.trade_step).frame
        trades.append((name, sf, tl))

    print(f"# PV model steps on the default lunar day from {str(rise)[:16]} UTC ({args.step})\n")
    print("| model | energy per lunar day [Wh] (top / east / west / total) "
          "| East 1 h after sunrise [W] | East, first 24 h [Wh] "
          "| lost to the window [Wh] (h) |")  # fmt: skip
    print("| --- | --- | --- | --- | --- |")
    for name, day, dawn, w in rows:
        e = " / ".join(f"{day[f'energy_{k}_Wh']:.0f}" for k in ("top", "east", "west", "total"))
        lost = "-" if w is None else (
            f"{w['energy_lost_Wh']['total']:.0f} ({w['hours_h']['total']:.1f} h: "
            + ", ".join(f"{k} {v:.0f}" for k, v in w["energy_lost_Wh"].items()
                        if k != "total" and v > 0.5)
            + ")"
        )  # fmt: skip
        print(f"| {name} | {e} | {dawn['east_1h_W']:.1f} | {dawn['east_first24h_Wh']:.0f} "
              f"| {lost} |")  # fmt: skip
    print(f"\n## Trades ({args.trade_step}): energy per lunar day [Wh] / mean dawn power, "
          "first 24 h [W]\n")  # fmt: skip
    head = [f"f = {f:g}" for f in FRACTIONS] + [f"tilt {t:g} deg" for t in TILTS_DEG]
    print("| model | " + " | ".join(head) + " |")
    print("| --- |" + " --- |" * len(head))
    for name, sf, tl in trades:
        cells = [
            f"{r.energy_day_Wh:.0f} / {r.dawn_power_W:.1f}"
            for frame in (sf, tl)
            for r in frame.itertuples()
        ]
        print(f"| {name} | " + " | ".join(cells) + " |")
    print(f"\n({time.perf_counter() - t0:.0f} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
