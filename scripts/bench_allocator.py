"""Benchmark of the allocator's move sets, side by side in one run.

    python scripts/bench_allocator.py small      # small fields against the merit MILP optimum
    python scripts/bench_allocator.py full       # the full DESI Echidna 3 x 3 deg, 5-pass field
    python scripts/bench_allocator.py conflicts  # conflict building, 1 worker against 2

``small``: for each field (theta-phi, Echidna, Echidna with (1 - t^2) weights, 4MOST AESOP; three
seeds each) and each move set at its default budget, the merit and its gap to the merit MILP's
proven optimum (HiGHS, ``objective.merit_milp`` with every fibre free), with median and worst.
``full``: every move set through ``run_allocation`` as ``echidna-sim allocate`` runs it (bounds
included), each in its own process so that its peak memory is its own: trials per second,
yield, the certified bound's gap, wall time, peak memory. ``conflicts``: the conflict build with
one and with two workers, and that they are identical.
"""

from __future__ import annotations

import argparse
import json
import resource
import statistics
import subprocess
import sys
import time

import numpy as np

SMALL = [  # (label, design, field_deg, passes, tilt_weight)
    ("theta-phi", "desi-thetaphi", 0.5, 5, "none"),
    ("echidna", "desi-echidna", 0.4, 5, "none"),
    ("echidna (1-t^2)", "desi-echidna", 0.4, 5, "quadratic"),
    ("4most-aesop", "4most-aesop", 0.5, 3, "none"),
]
MOVES = ("paper", "reassign", "chains")


def _config(design, field_deg, passes, seed, moves, tilt="none", trials=None):
    from allocator import AllocationConfig, AnnealSettings, MeritModel

    return AllocationConfig(
        geometry=design, field_deg=field_deg, passes=passes, seed=seed, lp=False,
        anneal=AnnealSettings(moves=moves, trials_per_sp=trials),
        merit=MeritModel(tilt_weight=tilt),
    )  # fmt: skip


def small(args) -> int:
    from allocator import run_allocation
    from allocator.objective import allocation_merit, merit_milp, solve_merit_milp

    heads = "".join(f"{m + ' gap %':>16}" for m in MOVES)
    print(f"{'field':<17}{'seed':>5}{'optimum':>10}  {heads}   MILP s")
    gaps = {m: [] for m in MOVES}
    walls = {m: [] for m in MOVES}
    for label, design, field_deg, passes, tilt in SMALL:
        for seed in args.seeds:
            row, opt = {}, None
            for moves in MOVES:
                t0 = time.perf_counter()
                run = run_allocation(_config(design, field_deg, passes, seed, moves, tilt))
                walls[moves].append(time.perf_counter() - t0)
                c, num = run.candidates, run.catalog.numobs
                reobs = run.config.merit.reobs_table(int(num.max()))
                row[moves] = allocation_merit(c, num, reobs, run.chosen)
                if opt is None:
                    free = ~np.tile(run.homes.disabled, c.n_passes)
                    park = c.n + np.arange(free.size)
                    prob = merit_milp(c, run.conflicts, num, reobs, free, park)
                    t1 = time.perf_counter()
                    sol = solve_merit_milp(prob, args.time_limit_s)
                    opt = (sol["merit"], sol["optimal"], time.perf_counter() - t1)
            best = opt[0]
            line = f"{label:<17}{seed:>5}{best:>10.3f}{'' if opt[1] else '*'} "
            for moves in MOVES:
                gap = 100.0 * (best - row[moves]) / best
                gaps[moves].append(gap)
                line += f"{gap:>16.3f}"
            print(line + f"{opt[2]:>9.1f}", flush=True)
    print("(* the MILP stopped at its time limit: the gap is to its best solution)")
    for moves in MOVES:
        g = gaps[moves]
        print(f"{moves:>9}: gap to the merit optimum median {statistics.median(g):.3f}%, worst "
              f"{max(g):.3f}%; wall median {statistics.median(walls[moves]):.2f} s")  # fmt: skip
    return 0


def one(spec: str) -> int:
    """Run one allocation of ``spec`` (JSON) and print its figures as one JSON line."""
    from allocator import run_allocation

    s = json.loads(spec)
    t0 = time.perf_counter()
    run = run_allocation(_config(s["design"], s["field_deg"], s["passes"], s["seed"], s["moves"],
                                 s["tilt"], s["trials"]), workers=s["workers"])  # fmt: skip
    wall = time.perf_counter() - t0
    b = run.bounds["certified"]
    print(json.dumps({
        "yield_pct": run.yields["total"]["target_yield_pct"],
        "within_pct": b["within_pct"], "bound_pct": b["target_yield_pct"],
        "merit": b["merit"], "merit_within_pct": b["merit_within_pct"],
        "trials_per_s": run.result.trials_per_second, "wall_s": wall,
        "timings": run.timings_s,
        "peak_gb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024**2,
    }))  # fmt: skip
    return 0


def full(args) -> int:
    from allocator import AnnealSettings

    rows = [("chains", None), ("reassign", 1e4), ("paper", 1e4)]
    print(f"DESI Echidna {args.field_deg} deg, {args.passes} passes, seed {args.seed}, "
          f"{args.workers} workers; each row in its own process")  # fmt: skip
    print(f"{'moves':<10}{'trials/sp':>10}{'M trials/s':>11}{'yield %':>9}{'bound %':>9}"
          f"{'within %':>9}{'wall s':>8}{'conf s':>8}{'anneal s':>9}{'after s':>8}"
          f"{'bounds s':>9}{'peak GB':>8}")  # fmt: skip
    for moves, trials in rows:
        spec = {"design": "desi-echidna", "field_deg": args.field_deg, "passes": args.passes,
                "seed": args.seed, "moves": moves, "tilt": "none", "trials": trials,
                "workers": args.workers}  # fmt: skip
        out = subprocess.run([sys.executable, __file__, "one", json.dumps(spec)],
                             capture_output=True, text=True, check=True)  # fmt: skip
        r = json.loads(out.stdout.strip().splitlines()[-1])
        t = r["timings"]
        tps = AnnealSettings(moves=moves, trials_per_sp=trials).trials
        print(f"{moves:<10}{tps:>10.0e}{r['trials_per_s'] / 1e6:>11.2f}{r['yield_pct']:>9.3f}"
              f"{r['bound_pct']:>9.3f}{r['within_pct']:>9.3f}{r['wall_s']:>8.1f}"
              f"{t['conflicts']:>8.1f}{t['anneal']:>9.1f}{t.get('search_after_anneal', 0):>8.1f}"
              f"{t['bounds']:>9.1f}{r['peak_gb']:>8.2f}", flush=True)  # fmt: skip
    return 0


def conflicts(args) -> int:
    from allocator import (
        MeritModel,
        build_candidates,
        build_conflicts,
        build_homes,
        load_positioner,
        poisson_catalog,
    )

    pos = load_positioner("desi-echidna")
    rng = np.random.default_rng(args.seed)
    homes = build_homes(pos, args.field_deg, args.passes, rng)
    cat = poisson_catalog(homes, rng)
    t0 = time.perf_counter()
    cands = build_candidates(pos, homes, cat, MeritModel())
    print(f"candidates: {cands.n} in {time.perf_counter() - t0:.2f} s")
    sep, e = pos.min_separation_mm(), pos.move_error_fraction
    build_conflicts(pos, homes, cat, cands, sep, e, 1)  # compile
    times, ref = {1: [], 2: []}, None
    for _ in range(args.repeats):
        for w in (1, 2):
            t0 = time.perf_counter()
            conf = build_conflicts(pos, homes, cat, cands, sep, e, w)
            times[w].append(time.perf_counter() - t0)
            ref = conf if ref is None else ref
            assert np.array_equal(ref.idx, conf.idx) and np.array_equal(ref.ptr, conf.ptr)
    print(f"conflicts: {conf.a.size} pairs; median {statistics.median(times[1]):.2f} s with one "
          f"worker, {statistics.median(times[2]):.2f} s with two; identical")  # fmt: skip
    return 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="mode", required=True)
    s = sub.add_parser("small")
    s.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3])
    s.add_argument("--time-limit-s", type=float, default=300.0)
    for name in ("full", "conflicts"):
        f = sub.add_parser(name)
        f.add_argument("--field-deg", type=float, default=3.0)
        f.add_argument("--passes", type=int, default=5)
        f.add_argument("--seed", type=int, default=1)
        f.add_argument("--workers", type=int, default=2)
        f.add_argument("--repeats", type=int, default=3)
    o = sub.add_parser("one")
    o.add_argument("spec")
    args = ap.parse_args(argv)
    if args.mode == "one":
        return one(args.spec)
    return {"small": small, "full": full, "conflicts": conflicts}[args.mode](args)


if __name__ == "__main__":
    sys.exit(main())
