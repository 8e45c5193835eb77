"""The default allocation against CP-SAT (OR-Tools) given the same wall time, constraints and merit.

    pip install -e '.[cpsat]'          # OR-Tools: a development extra, not a dependency
    python scripts/bench_cpsat.py [--fields 1.0 1.5] [--seeds 1] [--tilt none quadratic]
                                  [--factor 1 10]   # CP-SAT's time, times the default's

For each field: the default `run_allocation` (moves chains, two workers) is timed from the
candidates to the end of its search; CP-SAT then gets that many seconds (and two workers) on a
model of the same candidates and conflicts: one Boolean per candidate, at most one per fibre, no
two conflicting candidates, a candidate that conflicts with a fibre's parked spine needs that
fibre to move, each target at most NUMOBS; maximise the merit (weights scaled by 10^6 to
integers). Both allocations are scored by ``allocator.objective.allocation_merit``. Poisson
targets want one observation each, so the merit is linear.
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np


def cpsat(run, seconds: float, workers: int):
    from ortools.sat.python import cp_model

    c, conf, num = run.candidates, run.conflicts, run.catalog.numobs
    m = cp_model.CpModel()
    x = [m.NewBoolVar(f"x{i}") for i in range(c.n)]
    for f in range(c.n_spines * c.n_passes):
        lo, hi = c.fibre_ptr[f], c.fibre_ptr[f + 1]
        if hi - lo > 1:
            m.AddAtMostOne(x[lo:hi])
    real = conf.b < c.n
    for a, b in zip(conf.a[real], conf.b[real], strict=True):
        m.AddBoolOr([x[a].Not(), x[b].Not()])
    for a, g in zip(conf.a[~real], conf.b[~real] - c.n, strict=True):
        lo, hi = c.fibre_ptr[g], c.fibre_ptr[g + 1]
        if hi == lo:
            m.Add(x[a] == 0)  # a spine that never moves
        else:
            m.AddBoolOr([x[a].Not(), *x[lo:hi]])
    order = np.argsort(c.target, kind="stable")
    ptr = np.concatenate([[0], np.cumsum(np.bincount(c.target, minlength=num.size))])
    for t in range(num.size):
        members = [x[i] for i in order[ptr[t] : ptr[t + 1]]]
        if len(members) > num[t]:
            m.Add(sum(members) <= int(num[t]))
    m.Maximize(sum(int(round(1e6 * w)) * v for w, v in zip(c.weight, x, strict=True)))
    solver = cp_model.CpSolver()
    solver.parameters.max_time_in_seconds = float(seconds)
    solver.parameters.num_search_workers = int(workers)
    status = solver.Solve(m)
    found = status in (cp_model.OPTIMAL, cp_model.FEASIBLE)
    chosen = np.array([i for i in range(c.n) if found and solver.Value(x[i])], np.int64)
    bound = solver.BestObjectiveBound() / 1e6 if found else float("nan")
    return chosen, solver.StatusName(status), bound


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--fields", type=float, nargs="+", default=[1.0, 1.5])
    ap.add_argument("--seeds", type=int, nargs="+", default=[1])
    ap.add_argument("--tilt", nargs="+", default=["none", "quadratic"])
    ap.add_argument("--passes", type=int, default=5)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--factor", type=float, nargs="+", default=[1.0],
                    help="CP-SAT's time as multiples of the default's (default 1)")  # fmt: skip
    args = ap.parse_args(argv)
    from allocator import AllocationConfig, MeritModel, run_allocation
    from allocator.objective import allocation_merit

    print(f"{'field':>6}{'tilt':>10}{'seed':>5}{'default merit':>15}{'obs':>7}{'CP s':>6}"
          f"{'CP-SAT merit':>14}{'obs':>7}{'CP-SAT bound':>14}  status")  # fmt: skip
    for field_deg in args.fields:
        for tilt in args.tilt:
            for seed in args.seeds:
                cfg = AllocationConfig(field_deg=field_deg, passes=args.passes, seed=seed,
                                       lp=False, merit=MeritModel(tilt_weight=tilt))  # fmt: skip
                t0 = time.perf_counter()
                run = run_allocation(cfg, workers=args.workers)
                wall = time.perf_counter() - t0 - run.timings_s["bounds"]
                num = run.catalog.numobs
                reobs = cfg.merit.reobs_table(int(num.max()))
                ours = allocation_merit(run.candidates, num, reobs, run.chosen)
                for factor in args.factor:
                    chosen, status, bound = cpsat(run, factor * wall, args.workers)
                    theirs = allocation_merit(run.candidates, num, reobs, chosen)
                    print(f"{field_deg:>6}{tilt:>10}{seed:>5}{ours:>15.3f}{run.chosen.size:>7}"
                          f"{factor * wall:>6.1f}{theirs:>14.3f}{chosen.size:>7}{bound:>14.3f}"
                          f"  {status}", flush=True)  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
