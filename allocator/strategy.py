"""Survey strategy: passes allocated together, re-allocated when observations change the plan.

The paper (sections 3 and 4): all passes are annealed together; for DESI, after pass 1 the
Ly-alpha candidates it observed are known good (37.5%, they need every later pass) or not (they
need nothing more), and "the complete allocation was redone for the remaining 4 passes",
assuming until observed that every candidate is good.  ``run_survey`` does this for any list of
passes after which outcomes are revealed (``reveal_after``; the paper's is (1,)): stage by stage it
anneals the remaining passes over what every target still needs, keeps the passes up to the next
reveal, counts their observations and reveals the newly observed candidates.  The merit keeps
0.9^pass with the survey's own pass numbers (``MeritModel.first_pass``) and 0.75^(need - n_obs).
Yields are measured against the true desired observations.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass

import numpy as np

from .anneal import AnnealSettings, make_problem
from .candidates import Candidates, build_candidates
from .catalog import Catalog
from .conflicts import Conflicts, build_conflicts
from .errors import InputError
from .lattice import Homes
from .merit import MeritModel
from .mock_catalogs import MockCatalog
from .polish import PolishSettings
from .positioner import Positioner
from .search import search
from .yields import yield_table

__all__ = ["SurveyResult", "run_survey"]


@dataclass
class SurveyResult:
    pass_index: np.ndarray  # (A,) 0-based pass of every kept allocation
    spine: np.ndarray  # (A,)
    target: np.ndarray  # (A,) row in the mock's catalogue
    tilt: np.ndarray  # (A,)
    nobs: np.ndarray  # (T,) observations made
    desired: np.ndarray  # (T,) true observations wanted
    yields: dict
    stages: list  # per stage: passes annealed and kept, targets, candidates, trials, seconds
    candidates: Candidates  # the first stage's (every pass, every target)
    conflicts: Conflicts  # the first stage's
    choice: np.ndarray  # (F,) every fibre's node among the first stage's candidates
    trials: int
    anneal_seconds: float
    counts: dict  # assignments, de-assignments, reassignments over all stages
    quenched: int


def _subset(cat: Catalog, sel: np.ndarray, numobs: np.ndarray) -> Catalog:
    return dataclasses.replace(
        cat,
        targetid=cat.targetid[sel],
        x_mm=cat.x_mm[sel],
        y_mm=cat.y_mm[sel],
        priority=cat.priority[sel],
        numobs=numobs[sel].astype(np.int32),
        cls=cat.cls[sel],
        target_type=cat.target_type[sel],
        allowed_types=None if cat.allowed_types is None else cat.allowed_types[sel],
    )


def _passes(homes: Homes, first: int) -> Homes:
    return dataclasses.replace(
        homes, home_xy_mm=homes.home_xy_mm[first:], offset_xy_mm=homes.offset_xy_mm[first:]
    )


def _stage_seed(seed: int, stage: int) -> int:
    return int(np.random.SeedSequence([seed, stage]).generate_state(1, np.uint32)[0])


def run_survey(
    pos: Positioner,
    homes: Homes,
    mock: MockCatalog,
    merit: MeritModel,
    settings: AnnealSettings,
    seed: int,
    reveal_after: tuple[int, ...] = (1,),
    exclusion_reading: str = "separation",
    polish: PolishSettings | None = None,
    workers: int = 1,
) -> SurveyResult:
    """Allocate the survey stage by stage (module docstring)."""
    n_p = homes.n_passes
    if any(not 1 <= k < n_p for k in reveal_after):
        raise InputError(f"reveal_after passes must lie in 1..{n_p - 1}, got {reveal_after}")
    cat = mock.catalog
    bounds = sorted({0, n_p, *reveal_after})
    nobs = np.zeros(cat.n_targets, np.int64)
    assumed = cat.numobs.astype(np.int64).copy()
    revealed = np.zeros(cat.n_targets, bool)
    reachable = np.zeros(cat.n_targets, bool)
    kept = []
    stages = []
    first = None  # the first stage's candidates and conflicts
    trials, anneal_s, quenched = 0, 0.0, 0
    counts = {"assignments": 0, "deassignments": 0, "reassignments": 0}
    for stage, (k0, k1) in enumerate(zip(bounds[:-1], bounds[1:], strict=True)):
        t0 = time.perf_counter()
        need = np.minimum(assumed - nobs, n_p - k0)
        sel = np.flatnonzero(need > 0)
        sub = _subset(cat, sel, need)
        sub_homes = _passes(homes, k0)
        m = dataclasses.replace(merit, first_pass=k0 + 1)
        cands = build_candidates(pos, sub_homes, sub, m, workers)
        if stage == 0:
            reachable[sel[cands.target]] = True
        conf = build_conflicts(
            pos,
            sub_homes,
            sub,
            cands,
            pos.min_separation_mm(exclusion_reading),
            pos.move_error_fraction,
            workers,
        )
        if first is None:
            first = (cands, conf)
        prob = make_problem(cands, conf, sub.numobs, sub_homes.disabled, m)
        res = search(
            prob, cands, conf, sub.numobs, sub_homes.disabled, prob.reobs, settings,
            PolishSettings() if polish is None else polish, _stage_seed(seed, stage),
            sub_homes.base_xy_mm, pos.pitch_mm, workers,
        )  # fmt: skip
        trials += res.n_trials
        anneal_s += res.seconds
        quenched += res.quenched
        for k in counts:
            counts[k] += res.counts[k]
        ch = res.assigned(cands.n)
        ch = ch[cands.pass_index[ch] < k1 - k0]
        target = sel[cands.target[ch]]
        kept.append((cands.pass_index[ch] + k0, cands.spine[ch], target, cands.tilt[ch]))
        np.add.at(nobs, target, 1)
        newly = mock.lya & (nobs > 0) & ~revealed
        assumed[newly] = mock.desired[newly]
        revealed |= newly
        stages.append(
            {
                "passes_annealed": [k0 + 1, n_p],
                "passes_kept": [k0 + 1, k1],
                "targets": int(sel.size),
                "observations_needed": int(need[sel].sum()),
                "candidates": int(cands.n),
                "conflict_pairs": int(conf.a.size),
                "trials": int(res.n_trials),
                "revealed_after": int(np.count_nonzero(newly)),
                "search": res.search,
                "seconds": time.perf_counter() - t0,
            }
        )
    pidx, spine, target, tilt = (np.concatenate(x) for x in zip(*kept, strict=True))
    choice = _first_stage_choice(first[0], pidx, spine, target, cat.n_targets)
    n_types = len(homes.type_names)
    enabled = ~homes.disabled
    fibres = np.array(
        [np.count_nonzero(enabled & (homes.spine_type == t)) * n_p for t in range(n_types)]
    )
    alloc = np.bincount(homes.spine_type[spine], minlength=n_types)
    yields = yield_table(
        cat.cls,
        mock.desired,
        nobs,
        reachable,
        cat.target_type,
        homes.type_names,
        fibres,
        alloc,
    )
    return SurveyResult(
        pidx,
        spine,
        target,
        tilt,
        nobs,
        mock.desired,
        yields,
        stages,
        first[0],
        first[1],
        choice,
        trials,
        anneal_s,
        counts,
        quenched,
    )


def _first_stage_choice(cands: Candidates, pidx, spine, target, n_targets) -> np.ndarray:
    """Every fibre's node among the first stage's candidates (which hold every pass and target,
    so every later stage's choice is one of them); unallocated fibres are parked (C + f)."""
    n_s = cands.n_spines
    key = (cands.pass_index.astype(np.int64) * n_s + cands.spine) * n_targets + cands.target
    order = np.argsort(key)
    want = (pidx.astype(np.int64) * n_s + spine) * n_targets + target
    pos = order[np.searchsorted(key, want, sorter=order)]
    assert np.array_equal(key[pos], want), "a later stage chose a pair the first did not offer"
    fibres = cands.n_spines * cands.n_passes
    choice = cands.n + np.arange(fibres, dtype=np.int64)
    choice[pidx.astype(np.int64) * n_s + spine] = pos
    return choice
