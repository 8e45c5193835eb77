"""Benchmark of the allocator on the DESI Echidna 3 x 3 degree, 5-pass Poisson field.

    python scripts/bench_allocator.py            # build times, trials per second, peak memory
    python scripts/bench_allocator.py --full     # also one run at the paper's 10^5 s p budget

Prints medians over repeats; numba kernels run on one core. The first build of each kernel is
compiled (and cached) before timing.
"""

from __future__ import annotations

import argparse
import resource
import statistics
import sys
import time

from _common import poisson_problem

from allocator import AnnealSettings, anneal


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--preset", default="desi-echidna")
    ap.add_argument("--field-deg", type=float, default=3.0)
    ap.add_argument("--passes", type=int, default=5)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument(
        "--trials-per-sp",
        type=float,
        default=1e4,
        help="trials per fibre of each timed schedule (default 1e4)",
    )
    ap.add_argument("--full", action="store_true", help="also one run at 1e5 trials per s p")
    args = ap.parse_args(argv)

    poisson_problem(args.preset, 0.3, args.passes, 0)  # compile the kernels once
    builds = [
        poisson_problem(args.preset, args.field_deg, args.passes, seed)
        for seed in range(1, args.repeats + 1)
    ]
    p = builds[0]
    print(
        f"field: {args.preset}, {args.field_deg} deg, {args.passes} passes: "
        f"{p.homes.n_spines} spines, {p.catalog.n_targets} targets, {p.candidates.n} candidates, "
        f"{p.conflicts.a.size} conflict pairs"
    )
    cand_s = statistics.median(b.seconds_candidates for b in builds)
    conf_s = statistics.median(b.seconds_conflicts for b in builds)
    print(
        f"candidates build: median {cand_s:.2f} s; conflicts build: median {conf_s:.2f} s; "
        f"together {cand_s + conf_s:.2f} s (target <= 30 s)"
    )
    for reassign in (False, True):
        rates, yields = [], []
        for seed in range(args.repeats):
            r = anneal(
                p.problem, AnnealSettings(trials_per_sp=args.trials_per_sp, reassign=reassign), seed
            )
            rates.append(r.trials_per_second)
            yields.append(p.target_yield_pct(r.nobs))
        print(
            f"annealing{' --reassign' if reassign else ''}: "
            f"{args.trials_per_sp:.0e} trials per s p over the whole schedule: median "
            f"{statistics.median(rates) / 1e6:.1f} M trials/s (min {min(rates) / 1e6:.1f}, max "
            f"{max(rates) / 1e6:.1f}); yield median {statistics.median(yields):.2f}%"
        )
    if args.full:
        t0 = time.perf_counter()
        r = anneal(p.problem, AnnealSettings(trials_per_sp=1e5), 0)
        wall = time.perf_counter() - t0
        print(
            f"paper budget: {r.n_trials:.3g} trials in {wall:.0f} s "
            f"({r.trials_per_second / 1e6:.1f} M trials/s), yield "
            f"{p.target_yield_pct(r.nobs):.2f}% (target <= 1200 s)"
        )
    peak_gb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024**2
    print(f"peak memory (max RSS): {peak_gb:.2f} GB (target <= 4 GB)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
