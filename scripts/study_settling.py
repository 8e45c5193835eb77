"""The measurements behind docs/model.md's "A settled move goes further than its cycles".

    python scripts/study_settling.py [--spines 12] [--seed 11] [--patches 202 203 204 205]
        [--fast-patches 100]

On MuJoCo AESOP spines at ``hardware`` (seed ``--seed``, not the fit's 7):

* one cycle after a rest of 1, 5, 50 and 300 ms, over the step of a 20-cycle burst, for the
  first two directions: how far the ball goes on once the drive stops, and how soon;
* moves of 1 : 1 to 15 : 45 cycles interleaved on the two axes, resolved on the steps of a long
  run (from 40- and 10-cycle bursts, so that the settled extra cancels): each direction's extra
  beyond its cycles, in steps;

then, with ``--patches``, golf on 19-spine MuJoCo patches of those seeds against
``--fast-patches`` fast patches of the same size (seeds 1000, 1001, ...): the later moves
binned by their cycles, the median overshoot along the move and the median error fraction.
Every rest is golf's (``fast_rough.SETTLE_S``) unless it is the one varied.  About 6 minutes
without ``--patches``, 4 more per MuJoCo patch.
"""

from __future__ import annotations

import argparse
import sys

import numpy as np

from echidna_sim.design import load_spine_preset
from echidna_sim.physics.fast_rough import SETTLE_S
from echidna_sim.physics.field import FieldSim
from echidna_sim.physics.nonideal import sample_spine_params
from echidna_sim.physics.patch import run_patch
from echidna_sim.physics.stepsize import weak_gain

BINS = ((0, 3), (3, 6), (6, 12), (12, 25), (25, 60), (60, None))  # later moves' cycles


def _field(preset, n: int, seed: int) -> FieldSim:
    rng = np.random.default_rng(seed)
    params = sample_spine_params(preset, n, rng, weak_gain=weak_gain(preset))
    return FieldSim(preset, np.stack([np.arange(n) * 30.0, np.zeros(n)], axis=1), params)


def _move(sim, pair, counts, repeats: int, rest_s: float = SETTLE_S) -> np.ndarray:
    """[N, 2] the mean displacement (um) of ``repeats`` moves ``counts`` in directions
    ``pair``, each followed by its mirror (both directions reversed) back towards the start."""
    n, out = sim.n, []
    for _ in range(repeats):
        for dirs in (pair, (pair[0] ^ 1, pair[1] ^ 1)):
            start = sim.tips_rel_mm()
            sim.move(np.tile(dirs, (n, 1)), np.tile(counts, (n, 1)), record_every=64)
            sim.rest(rest_s)
            if dirs == pair:
                out.append((sim.tips_rel_mm() - start) * 1e3)
    return np.mean(out, axis=0)


def rest_table(sim) -> None:
    for j in (0, 1):
        ref = _move(sim, (j, j), (20, 0), 3)
        unit = ref / np.maximum(np.sum(ref**2, axis=1), 1e-9)[:, None]
        cells = []
        for rest_s in (0.001, 0.005, 0.05, 0.3):
            one = _move(sim, (j, j), (1, 0), 6, rest_s)
            cells.append(f"{1e3 * rest_s:g} ms {20 * np.median(np.sum(one * unit, axis=1)):.3f}")
        print(f"direction {j}: one cycle after a rest, over a 20-cycle burst's step: "
              + ", ".join(cells), flush=True)  # fmt: skip


def interleaved_table(sim) -> None:
    steps, extra = {}, {}
    for j in (0, 2):
        d40, d10 = _move(sim, (j, j), (40, 0), 2), _move(sim, (j, j), (10, 0), 3)
        u = d40 / np.maximum(np.linalg.norm(d40, axis=1), 1e-9)[:, None]
        a40, a10 = np.sum(d40 * u, axis=1), np.sum(d10 * u, axis=1)
        s = (a40 - a10) / 30  # the step of a long run: the settled extra cancels
        steps[j] = s[:, None] * u
        extra[j] = float(np.median(a10 / s - 10))
    print(f"settled extra from 10- against 40-cycle bursts: direction 0 {extra[0]:.3f}, "
          f"direction 2 {extra[2]:.3f} steps (median)")  # fmt: skip
    basis = np.stack([steps[0], steps[2]], axis=2)
    for counts in ((1, 1), (2, 2), (1, 3), (3, 1), (5, 5), (20, 20), (15, 45)):
        d = _move(sim, (0, 2), counts, 4)
        alpha = np.linalg.solve(basis, d[:, :, None])[:, :, 0] - np.array(counts)
        print(f"move {counts[0]} : {counts[1]}: extra beyond the cycles, in steps of a long run "
              f"(median): direction 0 {np.median(alpha[:, 0]):+.3f}, direction 2 "
              f"{np.median(alpha[:, 1]):+.3f}", flush=True)  # fmt: skip


def _later_moves(run) -> np.ndarray:
    """[K, 3] golf's moves after the first: cycles, overshoot along the move (fraction), and
    the error fraction ``|actual - requested| / |requested|``."""
    r = run.result
    rows = []
    for i in range(1, r.requested_xy_mm.shape[0]):
        req = (r.requested_xy_mm[i] - r.measured_xy_mm[i]) * 1e3
        act = (r.true_xy_mm[i + 1] - r.true_xy_mm[i]) * 1e3
        ok = np.isfinite(req).all(axis=1) & (r.cycles[i] > 0)
        length = np.linalg.norm(req[ok], axis=1)
        along = np.sum(act[ok] * req[ok], axis=1) / length**2 - 1
        frac = np.linalg.norm(act[ok] - req[ok], axis=1) / length
        rows.append(np.stack([r.cycles[i][ok], along, frac], axis=1))
    return np.concatenate(rows)


def patch_table(preset, seeds: list[int], n_fast: int) -> None:
    moves = {
        "MuJoCo": np.concatenate([_later_moves(run_patch(preset, 19, s)) for s in seeds]),
        "fast": np.concatenate(
            [_later_moves(run_patch(preset, 19, 1000 + k, backend="fast")) for k in range(n_fast)]
        ),  # fmt: skip
    }
    for lo, hi in BINS:
        cells = []
        for name, m in moves.items():
            b = (m[:, 0] >= lo) & (m[:, 0] < (hi or np.inf))
            cells.append(f"{name} {b.sum():5d} moves, overshoot {np.median(m[b, 1]):+.3f}, "
                         f"error {np.median(m[b, 2]):.3f}")  # fmt: skip
        label = f"{lo}-{hi - 1}" if hi else f"{lo}+"
        print(f"later moves of {label:>5} cycles: " + "; ".join(cells), flush=True)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--spines", type=int, default=12)
    ap.add_argument("--seed", type=int, default=11)
    ap.add_argument("--patches", type=int, nargs="*", default=[], help="MuJoCo patch seeds")
    ap.add_argument("--fast-patches", type=int, default=100)
    args = ap.parse_args(argv)
    if args.spines < 1 or args.fast_patches < 1:
        ap.error(f"--spines {args.spines} and --fast-patches {args.fast_patches}: at least 1")
    preset = load_spine_preset("aesop").replace("realism", level="hardware")
    rest_table(_field(preset, args.spines, args.seed))
    interleaved_table(_field(preset, args.spines + 4, args.seed))
    if args.patches:
        patch_table(preset, args.patches, args.fast_patches)
    return 0


if __name__ == "__main__":
    sys.exit(main())
