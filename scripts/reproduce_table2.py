"""Reproduce the mock rows of the paper's Table 2 (4MOST high and low latitude, 6 tiles), the
paper's number beside ours, with run times, and maps like its Figures 4 and 5.

    python scripts/reproduce_table2.py                          # 5 x 5 deg, 1e5 trials per sp
    python scripts/reproduce_table2.py --field-deg 2.5 --trials-per-sp 2e4   # quicker

4MOST Echidna (``4most-echidna``: LR:HR 2:1, patrol = pitch = 10.4 mm) with the paper's weaker
(1 - t^2)/2 tilt weighting (``half-quadratic``), on ``allocator.mock_catalogs.fourmost_mock``.
Writes ``table2.json`` and ``table2_map_*.png`` in --out.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path

import numpy as np
from _common import draw_map

from allocator import AnnealSettings, MeritModel, build_homes, load_positioner
from allocator.bounds import group_max_flow_bound
from allocator.candidates import build_candidates
from allocator.mock_catalogs import GRADIENT_EFOLD_DEG, fourmost_mock
from allocator.strategy import run_survey

PAPER = {
    "high": {
        "LR fibre": 52.0,
        "LR target": 85.3,
        "HR fibre": 37.8,
        "HR target": 78.9,
        "AGN": 94.5,
        "BAO": 94.8,
        "Clusters": 46.6,
        "Halo LR": 97.3,
        "Disk LR": 82.0,
        "Halo HR": 86.7,
        "Disk HR": 78.7,
    },
    "low": {
        "LR fibre": 77.6,
        "LR target": 92.9,
        "HR fibre": 38.3,
        "HR target": 71.2,
        "Disk LR": 92.9,
        "Disk HR": 71.2,
    },
}
COLOURS = {
    "AGN": "tab:red",
    "BAO": "tab:blue",
    "Clusters": "magenta",
    "Halo LR": "tab:cyan",
    "Disk LR": "tab:blue",
    "Other LR": "0.5",
    "Halo HR": "palegreen",
    "Disk HR": "orange",
}


def adjust(mock, type_names, types, hr_priority):
    """The mock with only ``types``' targets, and the HR priority overridden (studies)."""
    cat = mock.catalog
    if hr_priority is not None:
        hr = cat.target_type == type_names.index("HR")
        cat = dataclasses.replace(cat, priority=np.where(hr, hr_priority, cat.priority))
    if types:
        keep = np.isin(cat.target_type, [type_names.index(t) for t in types])
        arrays = ("targetid", "x_mm", "y_mm", "priority", "numobs", "cls", "target_type")
        cat = dataclasses.replace(cat, **{k: getattr(cat, k)[keep] for k in arrays})
        mock = dataclasses.replace(
            mock, lya=mock.lya[keep], lya_good=mock.lya_good[keep], desired=mock.desired[keep]
        )
    return dataclasses.replace(mock, catalog=cat)


def type_bounds(pos, homes, mock, tilt_weight) -> dict:
    """Each spine type's target-yield bound, collisions ignored (max-flow over all the tiles):
    what the lattice alone allows."""
    cat = mock.catalog
    cands = build_candidates(pos, homes, cat, MeritModel(tilt_weight=tilt_weight))
    out = {}
    for t, name in enumerate(pos.type_names):
        member = cat.target_type == t
        want = int(mock.desired[member].sum())
        if want:
            flow = group_max_flow_bound(cands, mock.desired.astype(np.int64), member)
            out[f"{name} bound"] = 100.0 * flow / want
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--field-deg", type=float, default=5.0)
    ap.add_argument("--trials-per-sp", type=float, default=1e5)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--tilt-weight", default="half-quadratic")
    ap.add_argument(
        "--type-layout",
        choices=("stripes", "sublattice", "random"),
        help="how LR and HR share the lattice (default: the preset's, stripes)",
    )
    ap.add_argument("--latitudes", nargs="+", default=["high", "low"], choices=["high", "low"])
    ap.add_argument(
        "--types",
        nargs="+",
        choices=("LR", "HR"),
        help="keep only the targets of these spine types (e.g. HR: what the other type costs)",
    )
    ap.add_argument("--hr-priority", type=float, help="override the HR samples' PRIORITY")
    ap.add_argument(
        "--hr-efold-deg", type=float, help="override the Disk HR density gradient's e-fold, deg"
    )
    ap.add_argument("--out", default="out/table2")
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    pos = load_positioner("4most-echidna")
    if args.type_layout:
        pos = dataclasses.replace(pos, type_layout=args.type_layout)
    mm_per_deg = 3600.0 * pos.plate_scale_mm_per_arcsec
    results = {"paper": PAPER, "parameters": vars(args), "runs": {}}
    if args.hr_efold_deg is not None:
        for lat in GRADIENT_EFOLD_DEG:
            GRADIENT_EFOLD_DEG[lat]["Disk HR"] = args.hr_efold_deg
    for lat in args.latitudes:
        homes = build_homes(pos, args.field_deg, 6, np.random.default_rng(args.seed))
        mock = fourmost_mock(homes.field_mm, mm_per_deg, lat, args.seed, pos.type_names)
        mock = adjust(mock, pos.type_names, args.types, args.hr_priority)
        print(f"4MOST {lat} latitude: {mock.catalog.n_targets} targets ...", flush=True)
        t0 = time.perf_counter()
        res = run_survey(
            pos,
            homes,
            mock,
            MeritModel(tilt_weight=args.tilt_weight),
            AnnealSettings(trials_per_sp=args.trials_per_sp, moves="paper"),
            args.seed,
            reveal_after=(),
        )
        y = res.yields
        row = {f"{k} fibre": v["fibre_yield_pct"] for k, v in y["by_spine_type"].items()}
        row |= {f"{k} target": v["target_yield_pct"] for k, v in y["by_spine_type"].items()}
        row |= {k: v["target_yield_pct"] for k, v in y["by_class"].items()}
        row |= type_bounds(pos, homes, mock, args.tilt_weight)
        results["runs"][lat] = {
            "yields": row,
            "targets": int(mock.catalog.n_targets),
            "observations_desired": y["total"]["observations_desired"],
            "seconds": time.perf_counter() - t0,
        }
        draw_map(out / f"table2_map_{lat}.png", mock, res, f"4MOST {lat} latitude", COLOURS)
    (out / "table2.json").write_text(json.dumps(results, indent=2) + "\n")
    for lat, r in results["runs"].items():
        print(f"\n4MOST {lat} latitude ({r['targets']} targets, {r['seconds']:.0f} s)")
        print(f"  {'':<12}{'paper':>8}{'ours':>8}")
        for k, v in r["yields"].items():
            paper = PAPER[lat].get(k)
            print(f"  {k:<12}{'' if paper is None else f'{paper:.1f}':>8}{v:>8.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
