"""Collision validation: allocate, position every pass, check, and print the confusion matrices.

    python scripts/validate_collisions.py [--field-deg 1.0] [--work DIR] [--no-mujoco]

For DESI Echidna (5 passes) and 4MOST AESOP (3 passes), each on a Poisson and a clustered field
(a Thomas process: clusters of 0.5 mm rms, so close pairs abound): allocate (the paper's
envelopes, e = 0.25), position every pass with the fast model on the whole field by golf, check
it with FCL; then the same passes positioned naively (Figure 1a, straight at the target) and
checked against the same envelopes; an allocation with thin envelopes (e = 0.05) positioned by
both schemes, whose real move errors (~6% of a move) exceed them, which must show the checker
finding the collisions the envelopes missed; and a MuJoCo patch around the closest allocated pair
of pass 1.  Every step is a library call on artifacts in memory (``allocation_of``,
``positioning_of``): nothing is written but the clustered catalogues.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

import numpy as np

from allocator import AllocationConfig, AnnealSettings, run_allocation
from echidna_sim.artifacts import allocation_of
from echidna_sim.collide.check import CheckConfig, check_dict, run_check
from echidna_sim.physics.golf import GolfSettings
from echidna_sim.physics.position import PositionConfig, positioning_of, run_position

MEMORY = "(in memory)"  # what the configs record of the folders their artifacts came from


def allocate(geometry, catalog, field_deg, passes, trials_per_sp, e=None):
    run = run_allocation(AllocationConfig(
        geometry=geometry, catalog=catalog, field_deg=field_deg, passes=passes, seed=3,
        anneal=AnnealSettings(trials_per_sp=trials_per_sp, moves="paper"), move_error_fraction=e,
    ))  # fmt: skip
    return allocation_of(run)


def position(alloc, pass_number, scheme="golf", e=0.25, backend="fast", region=None):
    cfg = PositionConfig(
        MEMORY,
        pass_number=pass_number,
        seed=pass_number,
        backend=backend,
        region=region,
        golf=GolfSettings(scheme=scheme, error_fraction=e),
    )
    return positioning_of(run_position(cfg, allocation=alloc))


FIELDS = {"desi-echidna": 5, "4most-aesop": 3}


def clustered_catalog(path: Path, geometry: str, field_deg: float, passes: int, seed: int):
    """A Thomas-process field with as many targets as fibres x passes, written as FITS."""
    from astropy.table import Table

    from allocator import build_homes, load_positioner

    pos = load_positioner(geometry)
    homes = build_homes(pos, field_deg, passes, np.random.default_rng(seed))
    n = homes.n_spines * passes
    half = 0.5 * homes.field_mm
    rng = np.random.default_rng(seed + 1)
    n_clustered = n // 2
    parents = rng.uniform(-half, half, (max(n_clustered // 6, 1), 2))
    kids = parents[rng.integers(0, len(parents), n_clustered)]
    kids = kids + rng.normal(0.0, 0.5, kids.shape)
    xy = np.concatenate([kids, rng.uniform(-half, half, (n - n_clustered, 2))])
    xy = xy[(np.abs(xy) <= half).all(axis=1)]
    types = np.array([t.name for t in pos.spine_types])
    table = Table(
        {
            "TARGETID": np.arange(1, len(xy) + 1, dtype=np.int64),
            "X_MM": xy[:, 0],
            "Y_MM": xy[:, 1],
            "NUMOBS": np.ones(len(xy), np.int32),
            "PRIORITY": np.ones(len(xy)),
        }
    )
    if len(types) > 1:
        weights = np.array([t.weight for t in pos.spine_types], float)
        table["SPINE_TYPE"] = rng.choice(types, len(xy), p=weights / weights.sum())
    table.write(path, format="fits", overwrite=True)


def check(alloc, pos) -> dict:
    return check_dict(run_check(CheckConfig(MEMORY, MEMORY), pos, alloc))


def closest_pair_region(alloc) -> tuple[float, float, float]:
    a = alloc.allocation
    a = a[a["PASS"] == 1]
    xy = np.stack([np.asarray(a["X_MM"]), np.asarray(a["Y_MM"])], 1)
    home = np.stack([np.asarray(a["HOME_X_MM"]), np.asarray(a["HOME_Y_MM"])], 1)
    from scipy.spatial import cKDTree

    d, j = cKDTree(xy).query(xy, k=2)
    i = int(np.argmin(d[:, 1]))
    mid = 0.5 * (home[i] + home[j[i, 1]])
    return float(mid[0]), float(mid[1]), 12.0


def add(total: dict, report: dict) -> None:
    for key, value in report["confusion"].items():
        total[key] = total.get(key, 0) + value
    total["pair_moves"] = total.get("pair_moves", 0) + report["counts"]["pair_moves"]
    total["pairs"] = total.get("pairs", 0) + report["counts"]["neighbour_pairs"]
    m = report["min_clearance_mm"]["all_pairs"].get("min")
    if m is not None:
        total["min_clearance_mm"] = min(total.get("min_clearance_mm", np.inf), m)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--field-deg", type=float, default=1.0)
    ap.add_argument("--trials-per-sp", type=float, default=1e4)
    ap.add_argument(
        "--work", help="keep the clustered catalogues here (default: a temporary folder)"
    )
    ap.add_argument("--no-mujoco", action="store_true")
    ap.add_argument("--json-out")
    args = ap.parse_args(argv)
    work = Path(args.work or tempfile.mkdtemp(prefix="validate-collisions-"))
    work.mkdir(parents=True, exist_ok=True)
    results = {}
    for geometry, passes in FIELDS.items():
        for catalog in ("poisson", "clustered"):
            name = f"{geometry} {catalog}"
            base = work / f"{geometry}-{catalog}"
            cat_arg = "poisson"
            if catalog == "clustered":
                cat_arg = str(base.with_suffix(".fits"))
                clustered_catalog(Path(cat_arg), geometry, args.field_deg, passes, 11)
            alloc = allocate(geometry, cat_arg, args.field_deg, passes, args.trials_per_sp)
            golf, naive = {}, {}
            for p in range(1, passes + 1):
                for scheme, total in (("golf", golf), ("naive", naive)):
                    add(total, check(alloc, position(alloc, p, scheme)))
            row = {"golf_fast": golf, "naive_fast": naive}
            # thin envelopes (e = 0.05) allow close pairs that a real first move can reach:
            # the physics must find collisions the envelopes missed, for both schemes
            thin = allocate(geometry, cat_arg, args.field_deg, passes, args.trials_per_sp, 0.05)
            for scheme in ("golf", "naive"):
                total = {}
                for p in range(1, passes + 1):
                    add(total, check(thin, position(thin, p, scheme, e=0.05)))
                row[f"{scheme}_fast_e0.05"] = total
            if not args.no_mujoco:
                region = closest_pair_region(alloc)
                mj = {}
                add(mj, check(alloc, position(alloc, 1, backend="mujoco", region=region)))
                row["golf_mujoco_closest_pair"] = mj
            results[name] = row
    print()
    head = f"{'field':<26}{'run':<26}{'pairs':>7}{'pair-moves':>12}{'missed':>8}"
    head += f"{'hit+forbid':>11}{'conservative':>13}{'safe+allowed':>13}{'min clear mm':>13}"
    print(head)
    for name, row in results.items():
        for run, t in row.items():
            print(
                f"{name:<26}{run:<26}{t['pairs']:>7}{t['pair_moves']:>12}"
                f"{t['collided_allowed_missed']:>8}{t['collided_forbidden']:>11}"
                f"{t['safe_forbidden_conservative']:>13}{t['safe_allowed']:>13}"
                f"{t.get('min_clearance_mm', float('nan')):>13.3f}"
            )
    golf_moves = sum(r["golf_fast"]["pair_moves"] for r in results.values())
    golf_missed = sum(r["golf_fast"]["collided_allowed_missed"] for r in results.values())
    naive_hits = sum(
        r[k]["collided_allowed_missed"] + r[k]["collided_forbidden"]
        for r in results.values()
        for k in ("naive_fast", "naive_fast_e0.05")
    )
    thin_hits = sum(r["golf_fast_e0.05"]["collided_allowed_missed"] for r in results.values())
    print(f"golf (e = 0.25): {golf_missed} collisions missed in {golf_moves} pair-moves; naive: "
          f"{naive_hits} collisions found; golf with e = 0.05: {thin_hits} missed")  # fmt: skip
    if args.json_out:
        Path(args.json_out).write_text(json.dumps(results, indent=2, default=float) + "\n")
    print(f"clustered catalogues: {work}")
    ok = golf_missed == 0 and naive_hits + thin_hits > 0
    if golf_missed:
        print("FAILED: the paper's envelopes missed collisions under golf")
    if naive_hits + thin_hits == 0:
        print("FAILED: no run produced a collision: the checker was not shown able to fail")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
