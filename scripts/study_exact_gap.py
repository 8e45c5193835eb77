"""How far the annealing lands from the exact optimum (MILP) on small fields.

    python scripts/study_exact_gap.py [--fields 0.4 0.5] [--seeds 1 2 3] [--preset desi-echidna]

For each field and seed: the exact maximum number of observations (HiGHS MILP), and the annealing
with the paper's moves and with direct reassignment, each at 1e5 trials per s p.
"""

from __future__ import annotations

import argparse
import statistics
import sys

from _common import poisson_problem

from allocator import AnnealSettings, anneal
from allocator.bounds import exact_optimum


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--preset", default="desi-echidna")
    ap.add_argument("--fields", type=float, nargs="+", default=[0.4, 0.5])
    ap.add_argument("--passes", type=int, default=5)
    ap.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3])
    ap.add_argument("--trials-per-sp", type=float, default=1e5)
    ap.add_argument("--time-limit-s", type=float, default=600.0)
    args = ap.parse_args(argv)
    print(
        f"{'field':>6}{'seed':>5}{'targets':>8}{'optimum':>8}{'paper SA':>9}{'gap %':>7}"
        f"{'reassign':>9}{'gap %':>7}  MILP"
    )
    gaps = {False: [], True: []}
    for field in args.fields:
        for seed in args.seeds:
            p = poisson_problem(args.preset, field, args.passes, seed)
            ex = exact_optimum(p.candidates, p.conflicts, p.catalog.numobs, args.time_limit_s)
            best = ex["observations"]
            row = []
            for reassign in (False, True):
                r = anneal(
                    p.problem,
                    AnnealSettings(
                        trials_per_sp=args.trials_per_sp, reassign=reassign, moves="paper"
                    ),
                    seed,
                )
                made = int(r.nobs.sum())
                gap = 100.0 * (best - made) / best
                gaps[reassign].append(gap)
                row += [made, gap]
            state = "optimal" if ex["optimal"] else "time limit"
            print(
                f"{field:>6}{seed:>5}{p.catalog.n_targets:>8}{best:>8}{row[0]:>9}{row[1]:>7.2f}"
                f"{row[2]:>9}{row[3]:>7.2f}  {state} {ex['seconds']:.0f}s",
                flush=True,
            )
    for reassign, name in ((False, "paper moves"), (True, "reassign")):
        g = gaps[reassign]
        print(f"{name}: gap to the optimum median {statistics.median(g):.2f}%, max {max(g):.2f}%")
    return 0


if __name__ == "__main__":
    sys.exit(main())
