"""Large-neighbourhood polish after the annealing: windows of the focal plane re-solved exactly.

A window is every fibre (all passes) of the enabled spines within ``polish_radius_pitch`` pitches
of a centre spine; with every other fibre held at its current choice, the window's merit MILP
(``objective.merit_milp``, the annealing's own merit) is solved by HiGHS and the window takes the
solution when it raises the merit. The current choice is always feasible for the window, so no
window can lower the merit, and the polish never makes a conflict (the MILP holds every
constraint of the annealing).

Budget and determinism. Each round centres windows on the defects of the current allocation (the
spines of parked fibres that have candidates, and the least tilted spine of every reachable target
still short of its observations) or, when the merit tells a fibre's candidates apart (a tilt or
PRIORITY term, so that a window without a defect may still gain), on every spine; in an order
drawn from the seed and the round, skipping a centre already inside a window of the round.
Windows are grouped, in that order, into batches of windows that cannot see each other (no target
in common, no conflict between their fibres' choices), so a batch solved all at once from one
state is the same as solved one by one, and the batches run on any number of worker threads with
the same result. The work is bounded by rounds, windows and a HiGHS node limit, never by the
clock: the per-window time cap is a safety net whose hits are counted and reported (a window
that hits it keeps the best solution found, which may then depend on the machine).

``ejection_chains`` (the driver of ``_chain_kernel``) lives here too: the other exact-move stage.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from .candidates import Candidates
from .conflicts import Conflicts
from .objective import allocation_merit, merit_milp, solve_merit_milp, state_counts
from .params import check_fields, param
from .workers import map_threads

__all__ = ["PolishSettings", "PolishResult", "polish", "solve_window", "ejection_chains"]


@dataclass(frozen=True)
class PolishSettings:
    """The budget of the stages after the annealing of ``--moves chains``: ejection chains
    (``ejection_chains``) and the exact window polish (module docstring). Every limit counts
    work, not seconds, except the safety cap."""

    chain_depth: int = param(40, "longest ejection chain, in moves", ge=1, le=10**4)
    chain_steps: int = param(200_000, "most steps one ejection-chain search expands", ge=1,
                             le=10**8)  # fmt: skip
    chain_sweeps: int = param(20, "most sweeps of ejection chains over the short targets",
                              ge=0, le=1000)  # fmt: skip
    polish_rounds: int = param(3, "rounds of exact window re-solves (0: none)", ge=0,
                               le=100)  # fmt: skip
    polish_radius_pitch: float = param(1.5, "polish window radius, in lattice pitches",
                                       gt=0, le=20)  # fmt: skip
    polish_node_limit: int = param(500, "branch-and-bound nodes per polish window (HiGHS)", ge=1,
                            le=10**9)  # fmt: skip
    polish_time_cap_s: float = param(20.0, "safety cap on one polish window's solve (hits are "
                                     "reported)", unit="s", gt=0, le=1e5)  # fmt: skip

    def __post_init__(self):
        check_fields(self)

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


@dataclass
class PolishResult:
    choice: np.ndarray  # (F,) node per fibre after the polish
    nobs: np.ndarray  # (T,) observations per target
    merit_before: float
    merit_after: float
    rounds: int
    windows: int  # windows solved
    improved: int  # windows that raised the merit
    batches: int
    time_cap_hits: int  # windows stopped by the safety cap instead of finishing
    seconds: float
    observations_before: int
    observations_after: int

    def to_dict(self) -> dict:
        return {
            "merit_before": self.merit_before,
            "merit_after": self.merit_after,
            "merit_gain": self.merit_after - self.merit_before,
            "observations_before": self.observations_before,
            "observations_after": self.observations_after,
            "rounds": self.rounds,
            "windows": self.windows,
            "windows_improved": self.improved,
            "batches": self.batches,
            "time_cap_hits": self.time_cap_hits,
            "seconds": self.seconds,
        }


def polish(
    cands: Candidates,
    conf: Conflicts,
    numobs: np.ndarray,
    reobs: np.ndarray,
    disabled_fibre: np.ndarray,
    spine_xy_mm: np.ndarray,
    pitch_mm: float,
    choice: np.ndarray,
    settings: PolishSettings,
    seed: int,
    workers: int = 1,
    runner=None,
) -> PolishResult:
    """Polish ``choice`` (node per fibre) by exact window re-solves (module docstring).

    ``runner(problem, state, fibres_list, settings)``, when given, solves a batch's windows
    elsewhere (``echidna_sim``'s Dask runner) and returns ``solve_window``'s results in order;
    by default they run on ``workers`` threads. Either way the result is the same."""
    t0 = time.perf_counter()
    choice = np.asarray(choice, np.int64).copy()
    n_c, n_s = cands.n, cands.n_spines
    n_f = n_s * cands.n_passes
    has_cands = np.diff(cands.fibre_ptr) > 0
    movable = ~disabled_fibre & has_cands
    merit0 = allocation_merit(cands, numobs, reobs, choice[choice < n_c])
    obs0 = int(np.count_nonzero(choice < n_c))
    spread = _weights_differ_within_fibres(cands)
    tree = cKDTree(spine_xy_mm)
    radius = settings.polish_radius_pitch * pitch_mm
    fibre_of_node = np.concatenate([cands.fibre, np.arange(n_f)])
    problem = (cands, conf, numobs, reobs)
    windows = improved = batches = hits = 0
    for rnd in range(settings.polish_rounds):
        blocked, nobs = state_counts(cands, conf, choice, numobs.size)
        centres = _defect_spines(cands, numobs, nobs, choice, movable)
        if spread:  # the merit ranks a fibre's candidates: every window may gain
            centres = np.arange(n_s)
        if centres.size == 0:
            break
        rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0x9011, rnd]))
        centres = centres[rng.permutation(centres.size)]
        covered = np.zeros(n_s, bool)
        wins = []
        for s in centres:
            if covered[s]:
                continue
            spines = np.asarray(sorted(tree.query_ball_point(spine_xy_mm[s], radius)), np.int64)
            covered[spines] = True
            fib = (np.arange(cands.n_passes)[:, None] * n_s + spines[None, :]).ravel()
            fib = np.sort(fib[movable[fib]])
            if fib.size:
                wins.append(_window(cands, conf, fib, fibre_of_node, n_c))
        for batch in _batches(wins, numobs.size, n_f):
            batches += 1
            state = (choice, blocked, nobs)
            fibres = [w["fibres"] for w in batch]
            if runner is None:
                out = map_threads(
                    lambda f, state=state: solve_window(problem, state, f, settings),
                    fibres,
                    workers,
                )
            else:
                out = runner(problem, state, fibres, settings)
            for win, (new, hit) in zip(batch, out, strict=True):
                windows += 1
                hits += int(hit)
                if new is not None:
                    choice[win["fibres"]] = new
                    improved += 1
            blocked, nobs = state_counts(cands, conf, choice, numobs.size)
    _, nobs = state_counts(cands, conf, choice, numobs.size)
    merit1 = allocation_merit(cands, numobs, reobs, choice[choice < n_c])
    return PolishResult(
        choice, nobs, merit0, merit1, settings.polish_rounds, windows, improved, batches, hits,
        time.perf_counter() - t0, obs0, int(np.count_nonzero(choice < n_c)),
    )  # fmt: skip


def solve_window(problem: tuple, state: tuple, fibres: np.ndarray, settings: PolishSettings):
    """Re-solve the window of ``fibres`` (sorted) exactly with the rest of ``state`` (choice,
    blocked, nobs) held; (new nodes of those fibres or None when the merit does not rise,
    whether the safety cap was hit). ``problem`` is (candidates, conflicts, numobs, reobs)."""
    cands, conf, numobs, reobs = problem
    choice, blocked, nobs = state
    n_c = cands.n
    free = np.zeros(choice.size, bool)
    free[fibres] = True
    prob = merit_milp(cands, conf, numobs, reobs, free, choice, blocked, nobs)
    cur = choice[fibres]
    before = prob.objective(prob.start(cur[cur < n_c]))
    sol = solve_merit_milp(prob, settings.polish_time_cap_s, settings.polish_node_limit)
    hit = "time limit" in sol["status"].lower()
    if sol["y"] is None or not sol["merit"] > before + 1e-9 * max(1.0, abs(before)):
        return None, hit
    pick = prob.cands_free[sol["y"][: prob.n_x] > 0.5]
    new = n_c + fibres  # parked unless a candidate is chosen
    new[np.searchsorted(fibres, cands.fibre[pick])] = pick
    return new, hit


def _weights_differ_within_fibres(cands) -> bool:
    """Whether some fibre's candidates weigh differently (a tilt or PRIORITY term): then a
    window without a defect may still raise the merit."""
    counts = np.diff(cands.fibre_ptr)
    if cands.n == 0:
        return False
    starts = cands.fibre_ptr[:-1][counts > 0]
    lo = np.minimum.reduceat(cands.weight, starts)
    hi = np.maximum.reduceat(cands.weight, starts)
    return bool(np.any(hi - lo > 1e-12 * np.maximum(np.abs(hi), 1.0)))


def _defect_spines(cands, numobs, nobs, choice, movable) -> np.ndarray:
    """Spines of parked fibres with candidates, and the least tilted spine of each reachable
    target short of its observations, in spine order."""
    n_c, n_s = cands.n, cands.n_spines
    f = np.flatnonzero(movable & (choice == n_c + np.arange(choice.size)))
    spines = [f % n_s]
    short = nobs[cands.target] < numobs[cands.target]
    if np.any(short):
        c = np.flatnonzero(short)
        order = np.lexsort((cands.tilt[c], cands.target[c]))
        c = c[order]
        first = np.concatenate([[True], cands.target[c][1:] != cands.target[c][:-1]])
        spines.append(cands.spine[c[first]].astype(np.int64))
    return np.unique(np.concatenate(spines))


def _window(cands, conf, fibres, fibre_of_node, n_c) -> dict:
    """A window's fibres, the targets its candidates reach, and every fibre whose choice its
    nodes conflict with (its own included)."""
    lo, hi = cands.fibre_ptr[fibres], cands.fibre_ptr[fibres + 1]
    cand = np.concatenate([np.arange(a, b) for a, b in zip(lo, hi, strict=True)])
    nodes = np.concatenate([cand, n_c + fibres])
    nbr = np.concatenate([conf.idx[conf.ptr[n] : conf.ptr[n + 1]] for n in nodes])
    touch = np.union1d(fibres, fibre_of_node[nbr])
    return {"fibres": fibres, "targets": np.unique(cands.target[cand]), "touch": touch}


def _batches(wins: list, n_targets: int, n_fibres: int) -> list[list]:
    """Windows in order, grouped so that no two in a batch share a target or touch each other's
    fibres (conflict neighbours): each batch is solved from one state."""
    left = list(wins)
    out = []
    while left:
        used_t = np.zeros(n_targets, bool)
        used_f = np.zeros(n_fibres, bool)
        batch, rest = [], []
        for w in left:
            if used_t[w["targets"]].any() or used_f[w["touch"]].any():
                rest.append(w)
                continue
            used_t[w["targets"]] = True
            used_f[w["touch"]] = True
            batch.append(w)
        out.append(batch)
        left = rest
    return out


def ejection_chains(
    cands: Candidates,
    conf: Conflicts,
    numobs: np.ndarray,
    reobs: np.ndarray,
    movable: np.ndarray,
    choice: np.ndarray,
    seed: int,
    depth: int,
    max_nodes: int,
    sweeps: int,
) -> tuple[np.ndarray, dict]:
    """Augmenting chains (``_chain_kernel``) for the targets short of observations, in an order
    drawn from the seed, sweep after sweep until one adds nothing."""
    from ._chain_kernel import find_chains

    t0 = time.perf_counter()
    choice = np.asarray(choice, np.int64).copy()
    blocked, nobs = state_counts(cands, conf, choice, numobs.size)
    order = np.argsort(cands.target, kind="stable")
    tgt_ptr = np.concatenate([[0], np.cumsum(np.bincount(cands.target, minlength=numobs.size))])
    real = choice[choice < cands.n]
    wsum = np.bincount(cands.target[real], weights=cands.weight[real], minlength=numobs.size)
    applied = expanded = done = 0
    for sweep in range(sweeps):
        short = np.flatnonzero((nobs < numobs) & (np.diff(tgt_ptr) > 0))
        if short.size == 0:
            break
        rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0xC4A1, sweep]))
        short = short[rng.permutation(short.size)]
        seen = np.full(choice.size, -1, np.int64)
        a, e = find_chains(
            short, depth, max_nodes, tgt_ptr.astype(np.int64), order.astype(np.int64),
            cands.fibre, cands.target, cands.weight, numobs.astype(np.int64), reobs,
            movable, conf.ptr, conf.idx, choice, blocked, nobs, wsum, seen,
        )  # fmt: skip
        done += 1
        applied += int(a)
        expanded += int(e)
        if a == 0:
            break
    return choice, {
        "chains": applied,
        "steps_expanded": expanded,
        "sweeps": done,
        "seconds": time.perf_counter() - t0,
    }
