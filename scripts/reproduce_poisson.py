"""Reproduce the Poisson rows of the paper's Table 1 and Table 2, the paper's number beside ours.

    python scripts/reproduce_poisson.py                 # the kept readings, paper field sizes
    python scripts/reproduce_poisson.py --readings      # also the alternative readings
    python scripts/reproduce_poisson.py --scale 0.5 --trials-per-sp 2e4   # a quicker look

Where the paper is ambiguous (exclusion as a separation or a radius, the dither, how LR and HR
share the lattice, the end of the temperature schedule) ``--readings`` runs each alternative on the
same field and seed, so the reading the tables support can be seen, not assumed.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time

from allocator import AllocationConfig, AnnealSettings, run_allocation

# (label, preset, field_deg, passes, {yield key: paper value})
ROWS = [
    ("Table 1: DESI + theta-phi", "desi-thetaphi", 3.0, 5, {"total": 95.19}),
    ("Table 1: DESI + Echidna", "desi-echidna", 3.0, 5, {"total": 97.95}),
    ("Table 1: DESpec + Mohawk", "despec-mohawk", 3.0, 2, {"total": 94.78}),
    ("Table 2: 4MOST Poisson", "4most-echidna", 5.0, 6, {"LR": 96.6, "HR": 71.3}),
]
TOLERANCE = {"total": 0.7, "LR": 0.7, "HR": 1.5}

# Alternative readings per preset: (name, changes to AllocationConfig / AnnealSettings)
READINGS = {
    "desi-thetaphi": [
        ("exclusion as keep-out radius (2 r apart)", {"exclusion_reading": "radius"}),
        ("no dither", {"dither": "none"}),
    ],
    "desi-echidna": [
        ("exclusion as keep-out radius (2 r apart)", {"exclusion_reading": "radius"}),
        ("no dither", {"dither": "none"}),
        ("schedule read literally: 1/T ends at 1/10", {"beta_end": 0.1}),
        ("literal schedule, no final quench", {"beta_end": 0.1, "quench": False}),
    ],
    "despec-mohawk": [
        ("exclusion as keep-out radius (2 r apart)", {"exclusion_reading": "radius"})
    ],
    "4most-echidna": [
        ("pitch 9.4 mm (the figures' label), stripes", {"pitch_mm": 9.4}),
        ("HR on a sub-lattice", {"type_layout": "sublattice"}),
        ("HR spines placed at random", {"type_layout": "random"}),
        ("stripes, r2 dither", {"dither": "r2"}),
        (
            "pitch 9.4 mm, sub-lattice, r2 dither",
            {"pitch_mm": 9.4, "type_layout": "sublattice", "dither": "r2"},
        ),
    ],
}
ANNEAL_KEYS = {"beta_end", "quench", "reassign"}
POSITIONER_KEYS = {"pitch_mm"}  # readings that change the design itself


def _variant_toml(preset, changes):
    """A copy of a preset with some keys changed, as a user's TOML file."""
    import tempfile
    from importlib import resources

    text = (resources.files("allocator") / "presets" / f"{preset}.toml").read_text()
    lines = [ln for ln in text.splitlines() if ln.split("=")[0].strip() not in changes]
    lines = [f"{k} = {v!r}" for k, v in changes.items()] + lines
    folder = tempfile.mkdtemp(prefix="reading-")
    path = f"{folder}/{preset}.toml"
    with open(path, "w") as fh:
        fh.write("\n".join(lines) + "\n")
    return path


def run_row(preset, field_deg, passes, seed, trials, changes):
    anneal_changes = {k: v for k, v in changes.items() if k in ANNEAL_KEYS}
    pos_changes = {k: v for k, v in changes.items() if k in POSITIONER_KEYS}
    cfg_changes = {k: v for k, v in changes.items() if k not in ANNEAL_KEYS | POSITIONER_KEYS}
    if pos_changes:
        geometry = _variant_toml(preset, pos_changes)
        preset = str(geometry)
    cfg = AllocationConfig(
        geometry=preset,
        catalog="poisson",
        field_deg=field_deg,
        passes=passes,
        seed=seed,
        anneal=AnnealSettings(trials_per_sp=trials, **{"moves": "paper", **anneal_changes}),
        lp=False,
    )
    cfg = dataclasses.replace(cfg, **cfg_changes)
    t0 = time.perf_counter()
    run = run_allocation(cfg, progress=sys.stderr.isatty())
    y = run.yields
    ours = {"total": y["total"]["target_yield_pct"]}
    for name, r in y["by_spine_type"].items():
        ours[name] = r["target_yield_pct"]
    return ours, {
        "spines": run.homes.n_spines,
        "targets": run.catalog.n_targets,
        "upper_bound_pct": run.bounds["upper_bound_target_yield_pct"],
        "seconds": time.perf_counter() - t0,
        "trials_per_second": run.result.trials_per_second,
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--readings", action="store_true", help="also run the alternative readings")
    ap.add_argument(
        "--scale",
        type=float,
        default=1.0,
        help="field side as a fraction of the paper's (1 = the paper's sizes)",
    )
    ap.add_argument("--trials-per-sp", type=float, default=1e5)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--only", help="run only rows whose preset contains this text")
    ap.add_argument("--json", help="also write the results to this JSON file")
    args = ap.parse_args(argv)
    results = []
    print(f"{'row':<28}{'reading':<44}{'key':>6}{'paper':>8}{'ours':>8}{'diff':>7}  within")
    for label, preset, field_deg, passes, paper in ROWS:
        if args.only and args.only not in preset:
            continue
        variants = [("kept reading (preset)", {})]
        if args.readings:
            variants += READINGS.get(preset, [])
        for reading, changes in variants:
            ours, info = run_row(
                preset, field_deg * args.scale, passes, args.seed, args.trials_per_sp, changes
            )
            for key, value in paper.items():
                diff = ours[key] - value
                ok = abs(diff) <= TOLERANCE[key]
                print(
                    f"{label:<28}{reading:<44}{key:>6}{value:>8.2f}{ours[key]:>8.2f}"
                    f"{diff:>+7.2f}  {'yes' if ok else 'NO'}",
                    flush=True,
                )
                results.append(
                    {
                        "row": label,
                        "preset": preset,
                        "reading": reading,
                        "changes": changes,
                        "key": key,
                        "paper": value,
                        "ours": ours[key],
                        "diff": diff,
                        "within": ok,
                        "field_deg": field_deg * args.scale,
                        "passes": passes,
                        "trials_per_sp": args.trials_per_sp,
                        "seed": args.seed,
                        **info,
                    }
                )
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(results, fh, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
