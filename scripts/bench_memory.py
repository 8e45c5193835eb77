"""The allocation's memory estimate (``allocator.resources``) against its measured peak RSS.

Each case runs in a fresh interpreter (``run_allocation`` at a small annealing budget: memory
does not depend on the trials), which prints its own peak RSS (``getrusage``) beside the
estimate made before anything was built.  The guard is useful when the estimate is within 2x of
the peak; the table prints the ratio.

    python scripts/bench_memory.py                      # the default cases (about 2 minutes)
    python scripts/bench_memory.py --cases desi-echidna:0.5:1 desi-echidna:3:1

A case is GEOMETRY:FIELD_DEG:DENSITY, DENSITY the targets per fibre (1: a Poisson field of the
preset's own density; above 1: a uniform catalogue that many times denser, written to a
temporary FITS file).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

CASES = [
    "desi-echidna:0.5:1",
    "desi-echidna:1.5:1",
    "desi-echidna:3:1",
    "desi-echidna:0.3:10",
    "desi-echidna:0.3:40",
    "desi-thetaphi:3:1",
    "4most-aesop:1:1",
]

CHILD = r"""
import json, resource, sys
import numpy as np
from allocator import AllocationConfig, AnnealSettings, build_homes, load_positioner
from allocator.pipeline import estimate_resources, run_allocation
geometry, work = sys.argv[1], sys.argv[5]
field, density, passes = float(sys.argv[2]), float(sys.argv[3]), int(sys.argv[4])
catalog = "poisson"
if density != 1:
    from astropy.table import Table
    pos = load_positioner(geometry)
    homes = build_homes(pos, field, 1, np.random.default_rng(0))
    n = int(homes.n_spines * density * passes)
    half = 0.5 * homes.field_mm
    rng = np.random.default_rng(1)
    t = Table({"TARGETID": np.arange(1, n + 1), "X_MM": rng.uniform(-half, half, n),
               "Y_MM": rng.uniform(-half, half, n), "PRIORITY": np.ones(n),
               "NUMOBS": np.ones(n, int)})
    catalog = f"{work}/cat.fits"
    t.write(catalog, overwrite=True)
cfg = AllocationConfig(geometry=geometry, catalog=catalog, field_deg=field, passes=passes, seed=1,
                       anneal=AnnealSettings(trials_per_sp=1e3, moves="paper"))
run = run_allocation(cfg)
est = run.resources
print(json.dumps({"spines": run.homes.n_spines, "targets": run.catalog.n_targets,
                  "candidates": run.candidates.n, "pairs": int(run.conflicts.a.size),
                  "est_candidates": est.candidates, "est_pairs": est.conflict_pairs,
                  "est_gb": est.memory_gb,
                  "peak_gb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024 / 2**30}))
"""


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", nargs="+", default=CASES, help="GEOMETRY:FIELD_DEG:DENSITY ...")
    ap.add_argument("--passes", type=int, default=3)
    args = ap.parse_args(argv)
    print(f"{'case':<24}{'spines':>7}{'targets':>8}{'cands':>9}{'est':>9}{'pairs':>10}{'est':>10}"
          f"{'peak GiB':>10}{'est GiB':>9}{'est/peak':>9}")  # fmt: skip
    ratios = []
    for case in args.cases:
        geometry, field, density = case.split(":")
        with tempfile.TemporaryDirectory() as work:
            out = subprocess.run(
                [sys.executable, "-c", CHILD, geometry, field, density, str(args.passes), work],
                capture_output=True, text=True, check=True, cwd=Path(__file__).parent.parent,
            )  # fmt: skip
        r = json.loads(out.stdout.strip().splitlines()[-1])
        ratio = r["est_gb"] / r["peak_gb"]
        ratios.append(ratio)
        print(f"{case:<24}{r['spines']:>7}{r['targets']:>8}{r['candidates']:>9}"
              f"{r['est_candidates']:>9.3g}{r['pairs']:>10}{r['est_pairs']:>10.3g}"
              f"{r['peak_gb']:>10.3f}{r['est_gb']:>9.3f}{ratio:>9.2f}")  # fmt: skip
    inside = sum(0.5 <= q <= 2.0 for q in ratios)
    print(
        f"estimate within 2x of the measured peak in {inside} of {len(ratios)} cases "
        f"(ratios {min(ratios):.2f} to {max(ratios):.2f})"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
