"""The strict priority rule against the MILP, level by level, on small DESI-style fields.

For each seed: a 0.3 x 0.3 deg field of DESI-style targets (PRIORITY 3000/3200/3400, SUBPRIORITY,
NUMOBS_MORE), allocated with ``--priority strict``; per PRIORITY level the observations made are
compared with

* the optimum given the run's own assignments of the levels above (the level-by-level problem
  the annealer faces: each level's assignments are kept while the next is annealed), and
* the unconditional level-by-level optimum (``bounds.lexicographic_optimum``: the levels above
  may take any of their optimal arrangements).

Also weight against strict on a field where they differ most, and their time on a larger field.
Prints one line per seed and a summary.

    python scripts/validate_strict_priority.py [--seeds 6] [--trials 20000] [--numobs-max 1]
"""

from __future__ import annotations

import argparse
import dataclasses
import time

import numpy as np
from astropy.table import Table

from allocator import AllocationConfig, AnnealSettings, run_allocation
from allocator.bounds import level_optimum_given, lexicographic_optimum
from allocator.priority import priority_levels

RA0, DEC0 = 150.0, 2.0


def catalogue(seed: int, n: int, half_deg: float, numobs_max: int) -> Table:
    rng = np.random.default_rng(seed)
    return Table(
        {
            "TARGETID": (39627745724400000 + np.arange(n)).astype(np.int64),
            "RA": RA0 + rng.uniform(-half_deg, half_deg, n) / np.cos(np.radians(DEC0)),
            "DEC": DEC0 + rng.uniform(-half_deg, half_deg, n),
            "PRIORITY": rng.choice([3000, 3200, 3400], n),
            "SUBPRIORITY": rng.uniform(0, 1, n),
            "NUMOBS_MORE": rng.integers(0, numobs_max + 1, n),
        }
    )


def given_above(run, level, k) -> int:
    return level_optimum_given(run.candidates, run.conflicts, run.catalog.numobs, level, k,
                               run.chosen)  # fmt: skip


def config(priority: str, field_deg: float, seed: int, trials: float) -> AllocationConfig:
    return AllocationConfig(geometry="desi-echidna", catalog="<table>", field_deg=field_deg,
                            passes=2, seed=seed,
                            anneal=AnnealSettings(trials_per_sp=trials, moves="paper"),
                            priority=priority, ra_cen_deg=RA0, dec_cen_deg=DEC0,
                            lp=False)  # fmt: skip


def contrast() -> None:
    """weight against strict where they differ most: a 1 deg field, 5 passes, half the targets
    PRIORITY 3000 wanting one observation, half 3400 wanting four."""
    rng = np.random.default_rng(11)
    n = 6000
    priority = rng.choice([3000, 3400], n)
    table = Table(
        {
            "TARGETID": (39627745724400000 + np.arange(n)).astype(np.int64),
            "RA": RA0 + rng.uniform(-0.5, 0.5, n) / np.cos(np.radians(DEC0)),
            "DEC": DEC0 + rng.uniform(-0.5, 0.5, n),
            "PRIORITY": priority,
            "SUBPRIORITY": rng.uniform(0, 1, n),
            "NUMOBS_MORE": np.where(priority == 3400, 4, 1),
        }
    )
    for rule in ("weight", "strict"):
        cfg = dataclasses.replace(config(rule, 1.0, 1, 1e4), passes=5)
        run = run_allocation(cfg, catalog_table=table)
        parts = []
        for key, v in run.yields["by_priority"].items():
            obs = 100.0 * v["observations_made"] / v["observations_desired"]
            done = 100.0 * v["targets_complete"] / v["targets"]
            parts.append(f"PRIORITY {key}: {obs:.1f}% of observations, {done:.1f}% complete")
        print(f"{rule}: " + "; ".join(parts) + f" (anneal {run.timings_s['anneal']:.1f} s)")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=6)
    ap.add_argument("--trials", type=float, default=20000)
    ap.add_argument("--numobs-max", type=int, default=1)
    ap.add_argument("--timing-field-deg", type=float, default=1.5)
    args = ap.parse_args()
    matched = levels = top = 0
    gap, want = 0, 0
    for seed in range(args.seeds):
        table = catalogue(seed, 260, 0.13, args.numobs_max)
        run = run_allocation(config("strict", 0.3, seed, args.trials), catalog_table=table)
        _, level = priority_levels(run.catalog.priority)
        made = np.minimum(run.result.nobs, run.catalog.numobs)
        got = [int(made[level == k].sum()) for k in range(level.max() + 1)]
        cond = [given_above(run, level, k) for k in range(len(got))]
        lex = lexicographic_optimum(run.candidates, run.conflicts, run.catalog.numobs, level)
        best = lex["observations_by_level"]
        print(f"seed {seed}: strict {got}  optimum given the levels above {cond}  "
              f"level-by-level optimum {best}")  # fmt: skip
        matched += sum(g == c for g, c in zip(got, cond, strict=True))
        levels += len(got)
        top += got[0] == best[0]
        gap += sum(best) - sum(got)
        want += sum(best)
    print(f"levels at the optimum given the levels above: {matched} of {levels}")
    print(f"highest PRIORITY at the level-by-level optimum: {top} of {args.seeds}")
    print(
        f"observations below the level-by-level optimum, all levels: {gap} of {want} "
        f"({100.0 * gap / max(want, 1):.1f}%)"
    )
    contrast()
    table = catalogue(99, 40000, args.timing_field_deg / 2, 3)
    for priority in ("weight", "strict", "weight", "strict"):  # the second pair: JIT compiled
        t0 = time.perf_counter()
        run = run_allocation(config(priority, args.timing_field_deg, 1, 1e4), catalog_table=table)
        wall = time.perf_counter() - t0
        by = {k: v["observations_made"] for k, v in run.yields["by_priority"].items()}
        print(
            f"{args.timing_field_deg} deg field, {run.homes.n_spines} spines x 2 passes, "
            f"{run.catalog.n_targets} targets: {priority} {wall:.1f} s, observations {by}"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
