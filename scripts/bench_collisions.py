"""Benchmark of collision checking: prefilter and FCL pair checks per second, and a whole AESOP
field positioned with the fast model and checked.

    python scripts/bench_collisions.py [--repeats 3] [--field-deg 2.07]

Prefilter: the numba clamped segment-segment distance over 10^6 random pairs, and the capsule
clearance of every neighbour pair and part pair over a field's trajectories.  FCL: distance
queries between two real-shape spines (all close part pairs).  Field: ``echidna-sim allocate``
on 4MOST AESOP (2.07 deg holds about 2436 spines), ``position --backend fast`` of pass 1 and
``check``; the check's wall time is the figure (target: at most 60 s).  Medians over repeats.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time

import numpy as np

from allocator import AllocationConfig, AnnealSettings, run_allocation
from echidna_sim.artifacts import allocation_of
from echidna_sim.collide._segment_kernel import segment_distances
from echidna_sim.collide.shapes import FclSpine, SpineParts, spine_axes
from echidna_sim.design import load_spine_preset
from echidna_sim.physics.spine_model import spine_shape


def prefilter_rate(n: int = 1_000_000) -> float:
    rng = np.random.default_rng(0)
    p0, p1, q0, q1 = (rng.uniform(-5, 5, (n, 3)) for _ in range(4))
    segment_distances(p0[:10], p1[:10], q0[:10], q1[:10])
    t0 = time.perf_counter()
    segment_distances(p0, p1, q0, q1)
    return n / (time.perf_counter() - t0)


def fcl_rate(n: int = 2000) -> float:
    parts = SpineParts.from_shape(spine_shape(load_spine_preset("aesop")))
    pairs = parts.close_pairs(0.05)
    a, b = FclSpine(parts), FclSpine(parts)
    rng = np.random.default_rng(1)
    pa, pb = np.zeros(3), np.array([9.542, 0.0, 0.0])
    t0 = time.perf_counter()
    for _ in range(n):
        ta = pa + [*rng.uniform(-8, 8, 2), 250.0]
        tb = pb + [*rng.uniform(-8, 8, 2), 250.0]
        a.pose(pa, spine_axes(pa, ta))
        b.pose(pb, spine_axes(pb, tb))
        a.distance(b, pairs)
    return n * len(pairs) / (time.perf_counter() - t0)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--field-deg", type=float, default=2.07)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    out = {
        "prefilter_pairs_per_s": statistics.median(prefilter_rate() for _ in range(args.repeats)),
        "fcl_part_pairs_per_s": statistics.median(fcl_rate() for _ in range(args.repeats)),
    }
    print(f"prefilter: {out['prefilter_pairs_per_s'] / 1e6:.1f} M segment pairs/s (one core)")
    print(f"FCL: {out['fcl_part_pairs_per_s'] / 1e3:.1f} k part-pair distance queries/s")
    from echidna_sim.collide.check import CheckConfig, check_dict, run_check
    from echidna_sim.physics.position import PositionConfig, positioning_of, run_position

    alloc = allocation_of(run_allocation(AllocationConfig(
        geometry="4most-aesop", field_deg=args.field_deg, seed=1,
        anneal=AnnealSettings(trials_per_sp=1e4, moves="paper"),
    )))  # fmt: skip
    pos = positioning_of(
        run_position(
            PositionConfig("(in memory)", pass_number=1, backend="fast", seed=1), allocation=alloc
        )
    )
    walls = []
    for _ in range(args.repeats):
        t0 = time.perf_counter()
        chk = run_check(CheckConfig("(in memory)", "(in memory)"), pos, alloc)
        walls.append(time.perf_counter() - t0)
    report = check_dict(chk)
    out["field"] = {
        "spines": report["counts"]["spines"],
        "neighbour_pairs": report["counts"]["neighbour_pairs"],
        "samples": report["counts"]["samples"],
        "check_wall_s_median": statistics.median(walls),
        "collision_check_s": report["seconds"]["collision_check"],
        "pair_samples_per_s": report["rates"]["pair_samples_per_second"],
    }
    f = out["field"]
    print(
        f"AESOP field: {f['spines']} spines, {f['neighbour_pairs']} neighbour pairs x "
        f"{f['samples']} samples checked in {f['check_wall_s_median']:.1f} s (median of "
        f"{args.repeats}; target <= 60 s), {f['pair_samples_per_s'] / 1e6:.2f} M pair-samples/s"
    )
    if args.json:
        print(json.dumps(out, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
