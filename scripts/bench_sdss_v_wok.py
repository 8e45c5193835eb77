"""The SDSS-V wok allocated: robots assigned against the max-flow bound, and the time.

BOSS and APOGEE targets (40% APOGEE) drawn uniformly over the convex hull of the robots, as many
as three per robot, one pass at the paper's 1e5 trials per robot:

    python scripts/bench_sdss_v_wok.py [--targets 1500] [--seed 1]
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from astropy.table import Table

from allocator import AllocationConfig, build_homes, load_positioner, run_allocation


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--targets", type=int, default=1500)
    ap.add_argument("--seed", type=int, default=1)
    args = ap.parse_args()
    pos = load_positioner("sdss-v-wok")
    homes = build_homes(pos, pos.field_deg, 1, np.random.default_rng(0))
    rng = np.random.default_rng(args.seed)
    xy = homes.field.sample(rng, args.targets)
    cls = np.where(rng.uniform(size=args.targets) < 0.4, "APOGEE", "BOSS")
    ids = np.arange(1, args.targets + 1)
    table = Table({"TARGETID": ids, "X_MM": xy[:, 0], "Y_MM": xy[:, 1], "CLASS": cls,
                   "NUMOBS": np.ones(args.targets, int)})  # fmt: skip
    t0 = time.perf_counter()
    run = run_allocation(AllocationConfig(geometry="sdss-v-wok", catalog="<table>",
                                          seed=args.seed), catalog_table=table)  # fmt: skip
    wall = time.perf_counter() - t0
    robots = int(np.count_nonzero(~homes.disabled))
    assigned = int(run.chosen.size)
    bound = run.bounds["max_flow"]["observations"]
    types = np.array(run.homes.type_names)[run.homes.spine_type[run.candidates.spine[run.chosen]]]
    apogee = run.catalog.cls[run.candidates.target[run.chosen]] == "APOGEE"
    print(
        f"sdss-v-wok: {robots} robots, {len(homes.fiducial_xy_mm)} fiducials, "
        f"{run.catalog.n_targets} targets, {run.candidates.n} candidates"
    )
    print(
        f"assigned {assigned} of {robots} robots (max-flow bound {bound}); APOGEE targets on "
        f"{sorted(str(t) for t in set(types[apogee]))} robots only"
    )
    print(
        "seconds: "
        + ", ".join(f"{k} {v:.2f}" for k, v in run.timings_s.items())
        + f"; wall {wall:.1f}"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
