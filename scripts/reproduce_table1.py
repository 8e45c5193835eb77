"""Reproduce the mock rows of the paper's Table 1 (DESI mock, 5 passes), the paper's number beside
ours, with run times, the close Ly-alpha pairs, and maps like its Figure 2.

    python scripts/reproduce_table1.py                          # 3 x 3 deg, 1e5 trials per sp
    python scripts/reproduce_table1.py --trials-per-sp 2e4      # quicker

Both geometries see the same mock (``allocator.mock_catalogs.desi_mock``, same seed) and the
paper's strategy (``allocator.strategy.run_survey``: all passes annealed, Ly-alpha outcomes
revealed after pass 1, passes 2-5 re-allocated).  Writes ``table1.json`` and ``table1_map_*.png``
in --out.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
from _common import draw_map
from scipy.spatial import cKDTree

from allocator import AnnealSettings, MeritModel, build_homes, load_positioner
from allocator.mock_catalogs import desi_mock
from allocator.strategy import run_survey

PAPER = {
    "desi-thetaphi": {"total": 89.31, "ELG": 89.10, "LRG": 89.12, "LYA": 83.74, "QSO": 95.44},
    "desi-echidna": {"total": 94.42, "ELG": 92.97, "LRG": 94.74, "LYA": 97.22, "QSO": 97.89},
    "despec-mohawk": {"total": 91.44, "ELG": 91.75, "LRG": 87.44, "LYA": 97.86, "QSO": 97.99},
}
PASSES = {"desi-thetaphi": 5, "desi-echidna": 5, "despec-mohawk": 2}  # the paper's rows
CLOSE_PAIR_ARCMIN = 1.0


def close_good_lya_pairs(mock, nobs, mm_per_deg) -> int:
    """Pairs of good Ly-alpha QSOs within ~1 arcmin of each other with both observed."""
    c = mock.catalog
    sel = np.flatnonzero(mock.lya_good & (nobs > 0))
    tree = cKDTree(np.column_stack([c.x_mm[sel], c.y_mm[sel]]))
    return len(tree.query_pairs(CLOSE_PAIR_ARCMIN / 60.0 * mm_per_deg))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--field-deg", type=float, default=3.0)
    ap.add_argument("--trials-per-sp", type=float, default=1e5)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--tilt-weight", default="none", choices=("none", "quadratic"))
    ap.add_argument(
        "--geometries",
        nargs="+",
        default=list(PASSES),
        choices=list(PASSES),
        help="which rows (default: all three mock rows)",
    )
    ap.add_argument("--out", default="out/table1")
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    results = {"paper": PAPER, "parameters": vars(args), "runs": {}}
    for geometry in args.geometries:
        pos = load_positioner(geometry)
        passes = PASSES[geometry]
        homes = build_homes(pos, args.field_deg, passes, np.random.default_rng(args.seed))
        mm_per_deg = 3600.0 * pos.plate_scale_mm_per_arcsec
        mock = desi_mock(homes.field_mm, mm_per_deg, passes, args.seed)
        merit = MeritModel(tilt_weight=args.tilt_weight if pos.is_spine else "none")
        print(f"{geometry}: {mock.catalog.n_targets} targets ...", flush=True)
        t0 = time.perf_counter()
        res = run_survey(
            pos,
            homes,
            mock,
            merit,
            AnnealSettings(trials_per_sp=args.trials_per_sp, moves="paper"),
            args.seed,
        )
        seconds = time.perf_counter() - t0
        y = res.yields
        results["runs"][geometry] = {
            "spines": int(homes.n_spines),
            "yields": {"total": y["total"]["target_yield_pct"]}
            | {k: v["target_yield_pct"] for k, v in y["by_class"].items()},
            "observations_desired": y["total"]["observations_desired"],
            "fibre_yield_pct": y["total"]["fibre_yield_pct"],
            "close_good_lya_pairs_observed": close_good_lya_pairs(mock, res.nobs, mm_per_deg),
            "close_good_lya_pairs_all": close_good_lya_pairs(
                mock, np.ones_like(res.nobs), mm_per_deg
            ),
            "stages": res.stages,
            "seconds": seconds,
        }
        colours = {"ELG": "tab:blue", "LRG": "lightblue", "QSO": "orange", "LYA": "magenta"}
        draw_map(out / f"table1_map_{geometry}.png", mock, res, geometry, colours)
    (out / "table1.json").write_text(json.dumps(results, indent=2) + "\n")
    print(f"\n{'':<16}{'':>8}" + "".join(f"{k:>9}" for k in ("total", "ELG", "LRG", "LYA", "QSO")))
    for g, r in results["runs"].items():
        for label, row in (("paper", PAPER[g]), ("ours", r["yields"])):
            print(
                f"{g:<16}{label:>8}"
                + "".join(f"{row[k]:>9.2f}" for k in ("total", "ELG", "LRG", "LYA", "QSO"))
            )
    for g, r in results["runs"].items():
        print(f"{g}: {r['seconds']:.0f} s, fibre yield {r['fibre_yield_pct']:.2f}%")
    if not {"desi-thetaphi", "desi-echidna"} <= set(results["runs"]):
        return 0
    tp, ec = results["runs"]["desi-thetaphi"], results["runs"]["desi-echidna"]
    for k in ("total", "LYA"):
        paper = PAPER["desi-echidna"][k] - PAPER["desi-thetaphi"][k]
        ours = ec["yields"][k] - tp["yields"][k]
        print(f"Echidna - theta-phi, {k}: paper {paper:+.2f}, ours {ours:+.2f}")
    print(
        f"close (< {CLOSE_PAIR_ARCMIN:g}') good Ly-alpha pairs, both observed: theta-phi "
        f"{tp['close_good_lya_pairs_observed']}, Echidna {ec['close_good_lya_pairs_observed']} "
        f"(of {ec['close_good_lya_pairs_all']}; paper: about twice as many with Echidna)"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
