"""The strict priority rule: a higher PRIORITY always wins over any number of lower ones.

Under ``--priority weight`` (the paper's merit, ``merit.MeritModel``) PRIORITY is a factor of the
weight, so enough low-priority targets outweigh a high one. Survey planners using fiberassign's
semantics expect the opposite: a fibre that can observe a PRIORITY 3400 target without a
conflict never observes a 3000 one instead, and SUBPRIORITY breaks ties within a PRIORITY.

That is a lexicographic objective, and it is annealed level by level, from the highest PRIORITY
down (``anneal_strict``):

1. the level's problem holds the candidates of its targets on the fibres still free that no kept
   assignment conflicts with; a fibre kept by a higher level is not parked, so its parked-spine
   conflicts do not apply; each candidate weighs ``(1 + SUBPRIORITY_WEIGHT * SUBPRIORITY)``
   times the merit's pass and tilt factors: of order 1, as the annealing schedule assumes;
2. it is annealed (with its own quench) on the fibres that have candidates in it, from a seed
   derived from the run's seed and the level's rank, and its assignments are kept;
3. after each level, the local moves of ``reroute`` (promote, and reroute: a kept target moves
   to another fibre to free its fibre or clear a conflict) raise this level's count and those
   above it where they can: a level's annealing keeps the assignments above it, and a spine
   parked while a higher level was annealed may have moved since.

A higher level's count therefore never falls when a lower one is annealed. The counts per level
are compared with the level-by-level MILP optimum (``bounds.lexicographic_optimum``) in the tests.
"""

from __future__ import annotations

import numpy as np

from .anneal import AnnealResult, AnnealSettings, Problem, anneal
from .candidates import Candidates
from .catalog import Catalog
from .conflicts import Conflicts
from .merit import MeritModel
from .reroute import MoveState, improve_level

__all__ = ["PRIORITY_RULES", "SUBPRIORITY_WEIGHT", "priority_levels", "anneal_strict"]

PRIORITY_RULES = ("weight", "strict")
SUBPRIORITY_WEIGHT = 0.05  # SUBPRIORITY's share of a candidate's weight within its level


def priority_levels(priority: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(values, level)``: the distinct PRIORITY values, highest first, and each target's rank
    among them (0: the highest)."""
    values, inverse = np.unique(np.asarray(priority, float), return_inverse=True)
    return values[::-1], (values.size - 1 - inverse).astype(np.int32)


def _level_seed(seed: int, level: int) -> int:
    state = np.random.SeedSequence([int(seed), int(level)]).generate_state(1, np.uint64)[0]
    return int(state >> np.uint64(1))


def _sub_problem(cands, conf, keep, free, disabled_fibre, weight, pick, numobs, merit):
    """The kernel's problem over candidates ``keep`` (sorted), with fibres not ``free`` left out
    of the parked-spine conflicts (they hold a kept target)."""
    n_c, n_f = cands.n, cands.n_spines * cands.n_passes
    sel = np.flatnonzero(keep)
    fib = cands.fibre[sel]
    order = np.lexsort((cands.target[sel], cands.tilt[sel], -weight[sel], fib))
    sel = sel[order]
    new = np.full(n_c, -1, np.int64)
    new[sel] = np.arange(sel.size)
    real = conf.b < n_c
    a, b = conf.a[real], conf.b[real]
    both = (new[a] >= 0) & (new[b] >= 0)
    pa, pb = new[a[both]], new[b[both]]
    pc, pg = conf.a[~real], conf.b[~real] - n_c
    park = (new[pc] >= 0) & free[pg]
    a2 = np.concatenate([np.minimum(pa, pb), new[pc[park]]])
    b2 = np.concatenate([np.maximum(pa, pb), sel.size + pg[park]])
    n_nodes = sel.size + n_f
    src, dst = np.concatenate([a2, b2]), np.concatenate([b2, a2])
    o = np.lexsort((dst, src))
    ptr = np.concatenate([[0], np.cumsum(np.bincount(src, minlength=n_nodes))]).astype(np.int64)
    counts = np.bincount(cands.fibre[sel], minlength=n_f)
    fptr = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
    active = np.flatnonzero(free & ~disabled_fibre & (counts > 0)).astype(np.int32)
    prob = Problem(
        active=active,
        fibre_ptr=fptr,
        cand_target=cands.target[sel].astype(np.int32),
        cand_weight=weight[sel].astype(np.float64),
        cand_pick=pick[sel].astype(np.float64),
        numobs=numobs.astype(np.int32),
        conf_ptr=ptr,
        conf_idx=dst[o].astype(np.int32),
        reobs=merit.reobs_table(int(numobs.max()) if numobs.size else 1),
    )
    return prob, sel


def _neighbours_of(conf: Conflicts, chosen: np.ndarray, n_c: int) -> np.ndarray:
    """Candidates that conflict with a chosen candidate."""
    real = conf.b < n_c
    a, b = conf.a[real], conf.b[real]
    out = np.zeros(n_c, bool)
    out[b[chosen[a]]] = True
    out[a[chosen[b]]] = True
    return out


def anneal_strict(
    cands: Candidates,
    conf: Conflicts,
    cat: Catalog,
    disabled: np.ndarray,
    merit: MeritModel,
    settings: AnnealSettings,
    seed: int,
    progress: bool = False,
) -> tuple[AnnealResult, list[dict]]:
    """Anneal level by level (module docstring); returns the result over the whole problem and
    one record per PRIORITY level."""
    n_c, n_f = cands.n, cands.n_spines * cands.n_passes
    values, level = priority_levels(cat.priority)
    sub = cat.subpriority_or_zero
    base = 1.0 + SUBPRIORITY_WEIGHT * sub[cands.target]
    weight = merit.static_weight(base, cands.pass_index, cands.tilt)
    pick = merit.pick_weight(base, cands.pass_index, cands.tilt)
    disabled_fibre = np.tile(disabled, cands.n_passes)
    chosen = np.zeros(n_c, bool)
    free = np.ones(n_f, bool)
    cand_level = level[cands.target]
    totals = {"assignments": 0, "deassignments": 0, "reassignments": 0}
    trials, seconds, quenched, betas, records = 0, 0.0, 0, None, []
    promoted = rerouted = 0
    for k, value in enumerate(values):
        keep = (cand_level == k) & free[cands.fibre] & ~_neighbours_of(conf, chosen, n_c)
        member = level == k
        record = {"priority": float(value), "targets": int(member.sum()),
                  "observations_desired": int(cat.numobs[member].sum())}  # fmt: skip
        prob, sel = _sub_problem(cands, conf, keep, free, disabled_fibre, weight, pick,
                                 cat.numobs, merit)  # fmt: skip
        if prob.active.size:
            r = anneal(prob, settings, _level_seed(seed, k), progress=progress)
            taken = r.choice < sel.size
            chosen[sel[r.choice[taken]]] = True
            free[np.flatnonzero(taken)] = False
            for key in totals:
                totals[key] += r.counts[key]
            trials, seconds = trials + r.n_trials, seconds + r.seconds
            quenched += r.quenched
            betas = betas or (r.beta_start, r.beta_end)
            record |= {"fibres": int(prob.active.size), "trials": r.n_trials,
                       "seconds": r.seconds}  # fmt: skip
        else:
            record |= {"fibres": 0, "trials": 0, "seconds": 0.0}
        # the moves that the kept assignments make possible, for this level and those above
        state = MoveState(cands, conf, cat.numobs, level, chosen, disabled_fibre)
        for j in range(k + 1):
            p, r_ = improve_level(state, j)
            promoted, rerouted = promoted + p, rerouted + r_
        if k > 0:  # the same level again, with the targets above free to change fibres
            other = _rearranged(cands, conf, cat, level, k, state, disabled_fibre, weight, pick,
                                merit, settings, seed)  # fmt: skip
            if other is not None and _better(other, state, level, k):
                state = other
                record["rearranged"] = True
        chosen = state.chosen_mask()
        free = state.node >= n_c
        records.append(record)
    choice = np.arange(n_c, n_c + n_f, dtype=np.int64)
    idx = np.flatnonzero(chosen)
    choice[cands.fibre[idx]] = idx
    nobs = np.bincount(cands.target[idx], minlength=cat.n_targets).astype(np.int32)
    for record, k in zip(records, range(values.size), strict=True):
        record["observations_made"] = int(nobs[level == k].sum())
    totals["promotions"], totals["reroutes"] = promoted, rerouted
    beta0, beta1 = betas or (0.0, settings.final_beta)
    result = AnnealResult(choice, nobs, trials, totals, quenched, seconds, beta0, beta1)
    return result, records


def _counts(state: MoveState, level: np.ndarray, k: int) -> list[int]:
    made = np.minimum(state.nobs, state.numobs)
    return [int(made[level == j].sum()) for j in range(k + 1)]


def _better(a: MoveState, b: MoveState, level, k) -> bool:
    """``a``'s counts of levels 0..k beat ``b``'s lexicographically."""
    return _counts(a, level, k) > _counts(b, level, k)


def _rearranged(cands, conf, cat, level, k, state, disabled_fibre, weight, pick, merit, settings,
                seed):  # fmt: skip
    """Level ``k`` annealed together with the targets the levels above observe (each wanting
    the observations it has, and weighing twice a level-``k`` candidate), every fibre free; then
    the local moves.  Another way to the same objective: the kept assignments are one optimum of
    the levels above, and another may leave more room."""
    n_c, n_f = cands.n, cands.n_spines * cands.n_passes
    observed = (state.nobs > 0) & (level < k)
    cand_level = level[cands.target]
    keep = (cand_level == k) | observed[cands.target]
    if not np.any(keep):
        return None
    numobs = np.where(observed, state.nobs, cat.numobs)
    boost = np.where(cand_level < k, 2.0, 1.0)
    free = np.ones(n_f, bool)
    prob, sel = _sub_problem(cands, conf, keep, free, disabled_fibre, weight * boost,
                             pick * boost, numobs, merit)  # fmt: skip
    if not prob.active.size:
        return None
    r = anneal(prob, settings, _level_seed(seed, 1000 + k))
    chosen = np.zeros(n_c, bool)
    chosen[sel[r.choice[r.choice < sel.size]]] = True
    other = MoveState(cands, conf, cat.numobs, level, chosen, disabled_fibre)
    for j in range(k + 1):
        improve_level(other, j)
    return other
