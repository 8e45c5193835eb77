"""Validation of golf positioning on MuJoCo: the figures of docs/validation.md.

    python scripts/validate_positioning.py [--seeds 202 203 204] [--json-out FILE]
        [--realism LEVEL] [--cases golf naive golf2 axes3 zenith60 fmos] [--fast-patches 100]

For a 19-spine AESOP-like patch with the preset's default non-idealities and random targets over
the patrol disc: the share of spines within 10 um, iterations and instrument time to configure
(beside AESOP's 10 um in under a minute), the distribution of move errors as a fraction of the
requested move and the share above e = 0.25 (the allocator's assumption), and overshoots.  The
same patch with the naive scheme (paper Figure 1a), with a three-axis drive at 120 deg, tilted
to 60 deg zenith distance, and an FMOS-like patch; then the fast model against the golf runs,
on ``--fast-patches`` patches of the same size (golf's field time box follows the longest plan of
the field, so a patch's size changes its moves): two-sample KS on the move errors (all, first
and later moves) and the final errors in the metrology's frame (the true error plus the
camera's static distortion: each patch sees its own sample of it), and the shares within 10 um
at 60 s (``patch.at_seconds``).  Medians over seeds where several are given.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys

import numpy as np
from scipy.stats import ks_2samp

from echidna_sim.design import load_spine_preset
from echidna_sim.hardware.realism import LEVELS
from echidna_sim.physics.golf import GolfSettings
from echidna_sim.physics.patch import at_seconds, run_patch

CASES = ("golf", "naive", "golf2", "axes3", "zenith60", "fmos")  # --cases, in order
FAST_SEED0 = 1000  # the fast model's patches: seeds 1000, 1001, ...


def summary(run, e: float, step_um: float) -> dict:
    r = run.result
    fr = run.move_fractions()
    lengths = np.array([v for vs in r.move_length_um for v in vs])
    first = np.array([f[0] for f in r.move_error_fraction if f])
    long = lengths >= 20 * step_um
    err = run.final_error_um
    at60 = at_seconds(r, run.targets_mm, np.ones(len(err), bool), 10.0, 60.0, run.metrology)
    return {
        "within_10um_pct": 100 * float(np.mean(err <= 10.0)),
        "final_error_um_median": float(np.median(err)),
        "final_error_um_max": float(err.max()),
        "iterations_median": float(np.median(r.iterations_used)),
        "iterations_max": int(r.iterations_used.max()),
        "instrument_s": r.instrument_s,
        "wall_s": r.wall_s,
        "real_time_factor": r.sim_s / r.wall_s,
        "moves": int(fr.size),
        "move_error_fraction_median": float(np.median(fr)),
        "move_error_fraction_p90": float(np.percentile(fr, 90)),
        "move_error_fraction_max": float(fr.max()),
        "moves_above_e_pct": 100 * float(np.mean(fr > e)),
        "long_moves_above_e_pct": 100 * float(np.mean(fr[long] > e)) if long.any() else None,
        "first_move_error_fraction_median": float(np.median(first)),
        "first_move_error_fraction_max": float(first.max()),
        "overshoot_over_10um_pct": 100 * float(np.mean(r.overshoot_um > 10.0)),
        **{f"{k}_within_10um_at_60s_pct": v for k, v in at60.items()},
        "faults": sorted({f for fs in r.faults for f in fs}),
        "contact_events": len(r.events),
    }


def _comparable(runs: list) -> dict[str, np.ndarray]:
    """What the fast model is compared on, pooled over patch runs: the move-error fractions
    (all, first, later moves) and the final errors in the metrology's frame (the patches see
    different samples of the camera's distortion)."""
    frac = [f for r in runs for f in r.result.move_error_fraction]
    return {
        "move_error_fraction": np.array([x for f in frac for x in f]),
        "final_error_um": np.concatenate([r.frame_error_um for r in runs]),
        "first_move_error_fraction": np.array([f[0] for f in frac if f]),
        "later_move_error_fraction": np.array([x for f in frac for x in f[1:]]),
    }


def _at60(runs: list) -> dict[str, float]:
    """``patch.at_seconds`` at 60 s and 10 um, the mean over patch runs."""
    rows = [at_seconds(r.result, r.targets_mm, np.ones(len(r.targets_mm), bool), 10.0, 60.0,
                       r.metrology) for r in runs]  # fmt: skip
    return {k: float(np.mean([row[k] for row in rows])) for k in rows[0]}


def median_of(rows: list[dict]) -> dict:
    out = {}
    for key, value in rows[0].items():
        if isinstance(value, int | float) and not isinstance(value, bool):
            vals = [r[key] for r in rows if r[key] is not None]
            out[key] = statistics.median(vals) if vals else None
        else:
            out[key] = sorted({v for r in rows for v in (r[key] or [])})
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[202, 203, 204])
    ap.add_argument("--spines", type=int, default=19)
    ap.add_argument("--fast-patches", type=int, default=100,
                    help="fast-model patches of the same size to compare with")  # fmt: skip
    ap.add_argument("--json-out")
    ap.add_argument(
        "--realism",
        default="ideal",
        choices=LEVELS,
        help="realism level (default ideal: the figures of docs/validation.md's "
        "19-spine patch; scripts/validate_hardware.py has the hardware's)",
    )
    ap.add_argument(
        "--cases",
        nargs="+",
        choices=CASES,
        default=list(CASES),
        help="patches to run (default all; the fast model is compared on golf)",
    )
    args = ap.parse_args(argv)
    if "golf" not in args.cases:
        ap.error("--cases must include golf (the fast model is compared on it)")
    if args.fast_patches < 1 or args.spines < 1:
        ap.error(f"--fast-patches {args.fast_patches} and --spines {args.spines}: at least 1")
    aesop = load_spine_preset("aesop").replace("realism", level=args.realism)
    e = 0.25
    step = aesop.full_drive_um * aesop.geometry.lever_ratio  # as position.py's long moves
    cases = {
        "aesop golf": (aesop, GolfSettings()),
        "aesop naive": (aesop, GolfSettings(scheme="naive")),
        "aesop golf, first 2 moves only": (aesop, GolfSettings(golf_moves=2)),
        "aesop golf, 3 axes at 120 deg": (aesop.replace("drive", axes=3), GolfSettings()),
        "aesop golf, zenith 60 deg": (aesop.replace("nonideal", zenith_deg=60.0), GolfSettings()),
        "fmos golf": (
            load_spine_preset("fmos").replace("realism", level=args.realism),
            GolfSettings(),
        ),
    }
    keep = [key in args.cases for key in CASES]
    cases = {name: case for (name, case), k in zip(cases.items(), keep, strict=True) if k}
    results, runs = {}, {}
    for name, (preset, settings) in cases.items():
        rows = []
        for seed in args.seeds:
            run = run_patch(preset, args.spines, seed, backend="mujoco", settings=settings)
            rows.append(summary(run, e, step))
            runs.setdefault(name, []).append(run)
        results[name] = median_of(rows)
        r = results[name]
        print(
            f"{name:<32} within 10 um {r['within_10um_pct']:5.1f}%  iterations "
            f"{r['iterations_median']:.0f} (max {r['iterations_max']:.0f})  configure "
            f"{r['instrument_s']:5.1f} s  move error median {r['move_error_fraction_median']:.3f}"
            f" p90 {r['move_error_fraction_p90']:.3f}  above e {r['moves_above_e_pct']:.1f}% "
            f"(long moves {r['long_moves_above_e_pct']}%)  first moves median "
            f"{r['first_move_error_fraction_median']:.3f}  overshoot>10um "
            f"{r['overshoot_over_10um_pct']:.1f}%  at 60 s within 10 um: in the frame "
            f"{r['frame_within_10um_at_60s_pct']:.1f}%, converged "
            f"{r['converged_within_10um_at_60s_pct']:.1f}%, as measured "
            f"{r['within_within_10um_at_60s_pct']:.1f}%  RTF {r['real_time_factor']:.3f}  faults "
            f"{r['faults']}",
            flush=True,
        )
    mj = runs["aesop golf"]
    # the fast model on patches of the same size (golf's field time box follows the field's
    # longest plan, so a patch's size changes its moves), seeds apart from MuJoCo's
    fast = [run_patch(aesop, args.spines, FAST_SEED0 + k, backend="fast")
            for k in range(args.fast_patches)]  # fmt: skip
    pooled, fast_stats = _comparable(mj), _comparable(fast)
    ks = {}
    for key in pooled:
        test = ks_2samp(fast_stats[key], pooled[key])
        medians = float(np.median(fast_stats[key])), float(np.median(pooled[key]))
        ks[key] = {"statistic": float(test.statistic), "pvalue": float(test.pvalue),
                   "median_fast_mujoco": medians}  # fmt: skip
        print(f"fast vs MuJoCo, {key}: KS D = {test.statistic:.3f}, p = {test.pvalue:.3f} "
              f"(medians {medians[0]:.3f} and {medians[1]:.3f})")  # fmt: skip
    results["fast_vs_mujoco_ks"] = ks
    results["mujoco_golf_samples"] = {k: v.tolist() for k, v in pooled.items()}
    # AESOP's "10 um in under 60 s" on the same patches, the mean over them
    at60 = [_at60(runs) for runs in (fast, mj)]
    results["within_10um_at_60s_pct_fast_mujoco"] = {k: (at60[0][k], at60[1][k])
                                                      for k in at60[0]}  # fmt: skip
    both = ", ".join(f"{k} {at60[0][k]:.1f}% and {at60[1][k]:.1f}%" for k in at60[0])
    print(f"within 10 um at 60 s, fast and MuJoCo (mean over patches): {both}")
    if args.json_out:
        with open(args.json_out, "w") as fh:
            json.dump(results, fh, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
