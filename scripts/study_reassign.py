"""Yield against number of trials, with and without direct reassignment (paper footnote 2).

    python scripts/study_reassign.py [--field-deg 1.5] [--seeds 3]

One DESI Echidna Poisson field is built once and annealed at several budgets; prints the median
yield of each mode and the smallest reassign budget within 0.2 points of the paper's moves at
10^5 trials per s p.
"""

from __future__ import annotations

import argparse
import statistics
import sys

from _common import poisson_problem

from allocator import AnnealSettings, anneal

BUDGETS = (1e3, 3e3, 1e4, 2e4, 3e4, 1e5)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--preset", default="desi-echidna")
    ap.add_argument("--field-deg", type=float, default=1.5)
    ap.add_argument("--passes", type=int, default=5)
    ap.add_argument("--seeds", type=int, default=3)
    args = ap.parse_args(argv)
    p = poisson_problem(args.preset, args.field_deg, args.passes, 1)
    print(
        f"{args.preset} {args.field_deg} deg x {args.passes} passes: {p.homes.n_spines} spines, "
        f"{p.catalog.n_targets} targets; median over {args.seeds} annealing seeds"
    )
    print(
        f"{'trials/sp':>10}{'paper moves %':>15}{'M trials/s':>12}{'reassign %':>12}"
        f"{'M trials/s':>12}"
    )
    table = {}
    for budget in BUDGETS:
        row = {}
        for reassign in (False, True):
            ys, rates = [], []
            for seed in range(args.seeds):
                r = anneal(
                    p.problem,
                    AnnealSettings(trials_per_sp=budget, reassign=reassign, moves="paper"),
                    seed,
                )
                ys.append(p.target_yield_pct(r.nobs))
                rates.append(r.trials_per_second)
            row[reassign] = (statistics.median(ys), statistics.median(rates))
        table[budget] = row
        print(
            f"{budget:>10.0e}{row[False][0]:>15.2f}{row[False][1] / 1e6:>12.1f}"
            f"{row[True][0]:>12.2f}{row[True][1] / 1e6:>12.1f}",
            flush=True,
        )
    ref = table[1e5][False][0]
    ok = [b for b in BUDGETS if table[b][True][0] >= ref - 0.2]
    if ok:
        wall = (1e5 / table[1e5][False][1]) / (ok[0] / table[ok[0]][True][1])
        print(
            f"reassign reaches the paper moves' 1e5 yield ({ref:.2f}%) within 0.2 at "
            f"{ok[0]:.0e} trials per s p: {1e5 / ok[0]:.0f}x fewer trials, {wall:.0f}x less "
            "annealing time"
        )
    else:
        print("reassign never came within 0.2 of the paper moves at 1e5")
    return 0


if __name__ == "__main__":
    sys.exit(main())
