"""``echidna-sim check``: the collision check of one positioning run against the allocator's
envelopes.

Every neighbour pair of the positioned spines is checked at every sample (``collisions.py``),
and for every pair the allocator's envelope test is evaluated for the two spines' choices in that
pass (a target, or parked): ``allocator.envelopes.envelopes_conflict`` with the allocation's error
fraction and clearance (or ``--error-fraction`` to judge other envelopes).  The confusion matrix
of physics against envelopes is the verdict: a collision the envelopes allowed is *missed*
(must be zero); a safe pair they forbade is *conservatism* (yield given away).
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from allocator import InputError
from allocator.envelopes import envelopes_conflict
from allocator.outputs import header_cards, package_versions
from allocator.params import check_fields, param
from echidna_sim.artifacts import (
    AllocationFolder,
    CheckFolder,
    Positioning,
    match_positioning,
    read_allocation,
    read_positioning,
)
from echidna_sim.artifacts.check import check_check
from echidna_sim.collide.collisions import CheckResult, check_trajectories
from echidna_sim.collide.shapes import SpineParts

__all__ = ["CheckConfig", "load_positioning", "run_check", "check_of", "write_check"]


@dataclass(frozen=True)
class CheckConfig:
    positioning: str
    allocation: str
    move_error_fraction: float | None = param(None, "the envelopes' e judged against (default: "
                                              "the allocation's)", gt=0, lt=1,
                                              aliases=("error_fraction",))  # fmt: skip
    path_slack_um: float | None = param(None, "slack of the swept path between samples "
                                        "(default: two design steps of the spine)", unit="um",
                                        ge=0, le=1e4)  # fmt: skip
    resolution_um: float = param(1.0, "bisection limit of the first contact time", unit="um",
                                 gt=0, le=1e3)  # fmt: skip

    def __post_init__(self):
        check_fields(self)


load_positioning = read_positioning  # the name this module's callers have used


def _allocation_envelopes(alloc: AllocationFolder, pos: Positioning) -> tuple[dict, int]:
    """The allocation's envelope parameters and the pass, after checking it matches."""
    folder = alloc.folder if alloc.folder is not None else Path("(allocation in memory)")
    try:
        env = alloc.summary["constraints"]["envelopes"]
        float(env["error_fraction"]), float(env["clearance_at_equal_height_mm"])
    except (KeyError, TypeError, ValueError):
        raise InputError(
            f"{folder / 'summary.json'}: no envelope constraints (error_fraction, clearance); "
            "a design without tilting spines has no collision check"
        ) from None
    return env, match_positioning(alloc, pos)


def _path_slack_mm(cfg: CheckConfig, pos: Positioning) -> float:
    """How far a path may stray from the chord between samples: given, or by backend (the fast
    model moves on chords; a MuJoCo move is a staircase of single steps, one step off at most)."""
    if cfg.path_slack_um is not None:
        return cfg.path_slack_um * 1e-3
    backend = pos.report["parameters"].get("backend")
    if backend == "fast":
        return 0.0
    try:
        preset = pos.report["spine_preset"]
        realism = preset.get("realism") or {}
        ideal = realism.get("level", "ideal") == "ideal"
        scale = 1.0 if ideal else float(realism.get("full_drive_scale", 1.0))
        geometry = preset["geometry"]
        lever = float(geometry["spine_length_mm"]) / float(geometry["ball_radius_mm"])
        step_um = float(preset["drive"]["amplitude_um"]) * scale * lever
    except (AttributeError, KeyError, TypeError, ValueError):
        raise InputError(
            "positioning.json: no spine_preset drive and geometry to bound the path between "
            "samples; give --path-slack-um"
        ) from None
    return step_um * 1e-3


def contact_iterations(collided, t_first_s, iteration_end_s) -> np.ndarray:
    """1-based iteration of each first contact (0: none).  Iteration k's move and metrology end
    at ``iteration_end_s[k - 1]``; a contact at exactly that time belongs to iteration k."""
    ends = np.asarray(iteration_end_s, float)
    k = np.searchsorted(ends, np.nan_to_num(np.asarray(t_first_s, float)), side="left") + 1
    return np.where(collided, np.minimum(k, max(len(ends), 1)), 0).astype(np.int64)


def envelope_conflicts(pos: Positioning, pairs: np.ndarray, e: float, clearance: float):

    out = np.zeros(len(pairs), bool)
    for k, (i, j) in enumerate(pairs):
        ti = None if np.isnan(pos.target[i]).any() else pos.target[i]
        tj = None if np.isnan(pos.target[j]).any() else pos.target[j]
        out[k] = envelopes_conflict(pos.pivot[i, :2], ti, pos.pivot[j, :2], tj, e, clearance)
    return out


@dataclass
class CheckRun:
    config: CheckConfig
    positioning: Positioning
    result: CheckResult
    envelope_conflict: np.ndarray
    iteration: np.ndarray
    error_fraction: float
    clearance_mm: float
    pass_number: int
    seconds: dict
    path_slack_mm: float
    sky: dict | None = None  # the allocation's sky frame (summary.json), for the FITS cards

    def pair_moves(self, mask=None) -> int:
        """Pair-iterations in which at least one spine of the pair moved (``mask``: of pairs)."""
        pairs = self.result.pairs if mask is None else self.result.pairs[mask]
        cyc = self.positioning.cycles
        if cyc is None:
            return int(len(pairs) * max(len(self.positioning.iteration_end_s), 1))
        moving = cyc > 0
        return int(np.sum(moving[:, pairs[:, 0]] | moving[:, pairs[:, 1]]))

    def pairs_driven(self, mask=None) -> int:
        """Pairs with at least one spine that moved in the run."""
        pairs = self.result.pairs if mask is None else self.result.pairs[mask]
        cyc = self.positioning.cycles
        if cyc is None:
            return int(len(pairs))
        moved = (cyc > 0).any(axis=0)
        return int(np.sum(moved[pairs[:, 0]] | moved[pairs[:, 1]]))


def run_check(
    cfg: CheckConfig,
    positioning: Positioning | None = None,
    allocation: AllocationFolder | None = None,
) -> CheckRun:
    """Check ``positioning`` against ``allocation`` (``artifacts`` objects; read from the
    config's folders when not given)."""
    pos = positioning if positioning is not None else load_positioning(cfg.positioning)
    alloc = allocation if allocation is not None else read_allocation(cfg.allocation)
    env, p = _allocation_envelopes(alloc, pos)
    e = float(env["error_fraction"]) if cfg.move_error_fraction is None else cfg.move_error_fraction
    clearance = float(env["clearance_at_equal_height_mm"])
    parts = SpineParts.from_shape(pos.report["spine_geometry"])
    slack_mm = _path_slack_mm(cfg, pos)
    t0 = time.perf_counter()
    result = check_trajectories(
        pos.t, pos.tip, pos.pivot, parts, path_slack_mm=slack_mm,
        resolution_mm=cfg.resolution_um * 1e-3,
    )  # fmt: skip
    t1 = time.perf_counter()
    conflict = envelope_conflicts(pos, result.pairs, e, clearance)
    t2 = time.perf_counter()
    iteration = contact_iterations(result.collided, result.t_first_s, pos.iteration_end_s)
    seconds = {"collision_check": t1 - t0, "envelopes": t2 - t1}
    sky = alloc.summary.get("sky")
    return CheckRun(cfg, pos, result, conflict, iteration, e, clearance, p, seconds, slack_mm,
                    sky if isinstance(sky, dict) else None)  # fmt: skip


def confusion(run: CheckRun) -> dict:
    c, f = run.result.collided, run.envelope_conflict
    return {
        "collided_allowed_missed": int(np.sum(c & ~f)),
        "collided_forbidden": int(np.sum(c & f)),
        "safe_forbidden_conservative": int(np.sum(~c & f)),
        "safe_allowed": int(np.sum(~c & ~f)),
    }


def check_dict(run: CheckRun) -> dict:
    r = run.result
    d = r.min_distance_mm
    n_iter = len(run.positioning.iteration_end_s)

    def dist(values):
        if values.size == 0:
            return {"n": 0}
        q = np.percentile(values, [0, 1, 5, 50])
        return {"n": int(values.size), "min": float(q[0]), "p1": float(q[1]),
                "p5": float(q[2]), "median": float(q[3])}  # fmt: skip

    secs = run.seconds["collision_check"]
    return {
        "command": "check",
        "design": run.positioning.report.get("design"),
        "parameters": {
            "positioning": str(Path(run.config.positioning).resolve()),
            "allocation": str(Path(run.config.allocation).resolve()),
            "pass": run.pass_number,
            "error_fraction": run.error_fraction,
            "clearance_at_equal_height_mm": run.clearance_mm,
            "path_slack_um": run.path_slack_mm * 1e3,
            "resolution_um": run.config.resolution_um,
        },
        "counts": {
            "spines": int(len(run.positioning.spine)),
            "neighbour_pairs": int(len(r.pairs)),
            "samples": int(len(run.positioning.t)),
            "iterations": n_iter,
            "pair_moves": run.pair_moves(),
            "collisions": int(r.collided.sum()),
            "unresolved_contacts": r.unresolved_contacts,
            "undecided_intervals": r.undecided_intervals,
            "fcl_distance_calls": r.fcl_calls,
            "prefilter_evaluations": r.prefilter_evaluations,
        },
        "confusion": confusion(run),
        "min_clearance_mm": {
            "all_pairs": dist(d),
            "envelopes_allowed": dist(d[~run.envelope_conflict]),
            "envelopes_forbidden": dist(d[run.envelope_conflict]),
        },
        "seconds": run.seconds,
        "rates": {
            "pair_samples_per_second": float(r.pairs.shape[0] * len(run.positioning.t) / secs)
            if secs > 0
            else None,
        },
        "versions": package_versions(),
    }


def check_of(run: CheckRun) -> CheckFolder:
    """The check of ``run`` in memory, as ``read_check`` would give it after ``write_check``:
    the same tables (with their units and cards) and report, the same checks."""
    from astropy.table import Table

    r, pos = run.result, run.positioning
    spine = pos.spine
    a, b = (spine[r.pairs[:, 0]], spine[r.pairs[:, 1]]) if len(r.pairs) else ([], [])
    pairs = Table(
        {
            "SPINE_A": np.asarray(a, np.int64),
            "SPINE_B": np.asarray(b, np.int64),
            "COLLIDED": r.collided,
            "ITERATION": run.iteration.astype(np.int64),
            "T_FIRST": r.t_first_s,
            "MIN_DISTANCE_MM": r.min_distance_mm,
            "ENVELOPE_CONFLICT": run.envelope_conflict,
        }
    )
    design = run.positioning.report.get("design") or {}
    seed = pos.report["parameters"].get("seed")
    seed = seed if isinstance(seed, int) and not isinstance(seed, bool) else None
    pairs.meta.update(header_cards(design.get("name"), design.get("digest"), seed, run.sky))
    hits = pairs[np.asarray(pairs["COLLIDED"], bool)]
    hits.remove_column("COLLIDED")
    report = json.loads(json.dumps(check_dict(run), allow_nan=False))
    return check_check(report, pairs, hits, None, pos)


def write_check(run: CheckRun, out: str | Path) -> None:
    check_of(run).save(out)
