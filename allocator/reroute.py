"""Local moves that raise the strict priority rule's lexicographic objective (pure Python).

The state is each fibre's chosen node (a candidate, or its parked pseudo-node) and, per node, how
many chosen nodes it conflicts with (``blocked``); a candidate can be taken when that count is 0
and its target is incomplete.  Two moves, for a candidate ``c`` of an incomplete target at level
``k`` (0: the highest PRIORITY) on fibre ``f``:

* **promote**: ``f`` is parked or holds a lower level's target, and only that stands in the way:
  ``f`` takes ``c`` (the old target loses an observation of a lower level);
* **reroute** (an ejection chain of depth one, like fiberassign's redistribution of targets
  between fibres): every chosen node in ``c``'s way is cleared, each by one of: a lower level's
  candidate is dropped; a candidate of level ``<= k`` moves its target to another fibre (or pass)
  that can take it directly; a parked spine takes a candidate it can take directly. If all clear,
  ``f`` takes ``c``; else every change is undone.

No move lowers the count of a level above ``k``, and each raises level ``k``'s count by one, so
the sweeps stop.
"""

from __future__ import annotations

import numpy as np

from .candidates import Candidates
from .conflicts import Conflicts

__all__ = ["MoveState", "improve_level"]

NONE_LEVEL = np.iinfo(np.int32).max  # the level of a parked fibre: below every target's
# beyond this many candidates to try in a sweep, only those that one link can clear are tried
MAX_FULL_SEARCH = 2_000


class MoveState:
    """Fibres' chosen nodes, conflict counts and observations, with an undo log."""

    def __init__(self, cands: Candidates, conf: Conflicts, numobs, level, chosen, disabled_fibre):
        self.n_c = cands.n
        self.ptr, self.idx = conf.ptr, conf.idx.astype(np.int64)
        self.fibre, self.target = cands.fibre.astype(np.int64), cands.target.astype(np.int64)
        self.fibre_ptr = cands.fibre_ptr
        self.numobs = np.asarray(numobs, np.int64)
        self.cand_level = np.asarray(level, np.int64)[self.target]
        self.disabled = disabled_fibre
        n_f = cands.n_spines * cands.n_passes
        self.node = np.arange(self.n_c, self.n_c + n_f, dtype=np.int64)
        self.node[self.fibre[chosen]] = np.flatnonzero(chosen)
        self.blocked = np.zeros(self.n_c + n_f, np.int64)
        for v in self.node:  # a parked (or disabled) spine is an obstacle like any chosen node
            self.blocked[self.idx[self.ptr[v] : self.ptr[v + 1]]] += 1
        self.nobs = np.bincount(self.target[chosen], minlength=self.numobs.size)
        self.log: list[tuple[int, int]] = []
        # the candidates of each target, contiguous: by_target[target_ptr[t]:target_ptr[t + 1]]
        self.by_target = np.argsort(self.target, kind="stable")
        counts = np.bincount(self.target, minlength=self.numobs.size)
        self.target_ptr = np.concatenate([[0], np.cumsum(counts)])

    def neighbours(self, v: int) -> np.ndarray:
        return self.idx[self.ptr[v] : self.ptr[v + 1]]

    def held_level(self, f: int) -> int:
        v = self.node[f]
        return int(self.cand_level[v]) if v < self.n_c else NONE_LEVEL

    def is_chosen(self, v: int) -> bool:
        if v < self.n_c:
            return self.node[self.fibre[v]] == v
        return self.node[v - self.n_c] == v

    def set(self, f: int, v: int) -> None:
        """Fibre ``f`` takes node ``v`` (a candidate of it, or its parked node)."""
        old = int(self.node[f])
        self.log.append((f, old))
        self._swap(f, old, v)

    def _swap(self, f: int, old: int, new: int) -> None:
        self.blocked[self.neighbours(old)] -= 1
        if old < self.n_c:
            self.nobs[self.target[old]] -= 1
        self.blocked[self.neighbours(new)] += 1
        if new < self.n_c:
            self.nobs[self.target[new]] += 1
        self.node[f] = new

    def undo(self, mark: int) -> None:
        while len(self.log) > mark:
            f, old = self.log.pop()
            self._swap(f, int(self.node[f]), old)

    def free_to_take(self, c: int) -> bool:
        """``c`` can be taken by its fibre now (its fibre's own node aside)."""
        own = self.node[self.fibre[c]]
        nb = self.neighbours(c)
        hits = self.blocked[c] - int(np.count_nonzero(nb == own))
        return hits == 0 and self.nobs[self.target[c]] < self.numobs[self.target[c]]

    def chosen_mask(self) -> np.ndarray:
        out = np.zeros(self.n_c, bool)
        held = self.node[self.node < self.n_c]
        out[held] = True
        return out


def _take(s: MoveState, g: int, c: int, k: int, depth: int, keep: set) -> bool:
    """Fibre ``g`` takes candidate ``c``, clearing what is in its way to ``depth`` more links."""
    if s.free_to_take(c) and s.held_level(g) > k:
        s.set(g, c)
        keep.add(c)
        return True
    if depth <= 0 or s.nobs[s.target[c]] >= s.numobs[s.target[c]]:
        return False
    mark = len(s.log)
    keep.add(c)
    own = int(s.node[g])
    if own < s.n_c and s.held_level(g) <= k and not _relocate(s, own, k, depth - 1, keep):
        keep.discard(c)
        return False  # g's own target could not move away
    for v in s.neighbours(c):
        v = int(v)
        if v != s.node[g] and s.is_chosen(v) and not _relocate(s, v, k, depth - 1, keep):
            s.undo(mark)
            keep.discard(c)
            return False
    if s.free_to_take(c) and s.held_level(g) > k:  # nothing of level <= k moved onto g
        s.set(g, c)
        return True
    s.undo(mark)
    keep.discard(c)
    return False


def _relocate(s: MoveState, v: int, k: int, depth: int, keep: set) -> bool:
    """Clear chosen node ``v`` out of the way of a level-``k`` candidate (module docstring);
    nodes in ``keep`` were placed by this move and stay."""
    if v in keep:
        return False
    if v >= s.n_c:  # a parked spine: it takes something it can take
        g = v - s.n_c
        if s.disabled[g]:
            return False
        for c in range(s.fibre_ptr[g], s.fibre_ptr[g + 1]):
            if c not in keep and _take(s, g, c, k, depth, keep):
                return True
        return False
    f = int(s.fibre[v])
    if s.cand_level[v] > k:  # a lower level's target: drop it
        s.set(f, s.n_c + f)
        return True
    t = s.target[v]  # a target of level <= k: move it to another fibre (or pass)
    mark = len(s.log)
    s.set(f, s.n_c + f)
    for c in _candidates_of_target(s, t):
        g = int(s.fibre[c])
        if g == f or c in keep or s.disabled[g] or (s.held_level(g) <= k and depth <= 0):
            continue
        if _take(s, g, int(c), k, depth, keep):
            return True
    s.undo(mark)
    return False


def _candidates_of_target(s: MoveState, t: int) -> np.ndarray:
    return s.by_target[s.target_ptr[t] : s.target_ptr[t + 1]]


def _promising(s: MoveState, k: int) -> np.ndarray:
    """Candidates of level ``k``'s incomplete targets that a move of one link could place:
    everything in their way (their fibre's target of level <= k, the chosen nodes they conflict
    with) can be cleared directly; checked over all candidates at once (numpy)."""
    n_c, n_f = s.n_c, s.node.size
    held = np.full(n_f, NONE_LEVEL, np.int64)
    on = s.node < n_c
    held[on] = s.cand_level[s.node[on]]
    sink = (held > k) & ~s.disabled  # fibres that can take a target without losing one of <= k
    free_cand = sink[s.fibre] & (s.nobs[s.target] < s.numobs[s.target])
    chosen = np.zeros(n_c + n_f, bool)
    chosen[s.node] = True
    # a chosen candidate clears if it is of a lower level, or its target has a sink to go to
    movable_t = np.bincount(s.target[free_cand], minlength=s.numobs.size) > 0
    clear = np.zeros(n_c + n_f, bool)
    clear[:n_c] = (s.cand_level > k) | movable_t[s.target]
    # a parked spine clears if it has a candidate at all
    counts = np.diff(s.fibre_ptr)
    clear[n_c:] = (counts > 0) & ~s.disabled
    stuck = chosen & ~clear
    src = np.repeat(np.arange(n_c + n_f), np.diff(s.ptr))
    hard = np.bincount(src, weights=stuck[s.idx], minlength=n_c + n_f)[:n_c] > 0
    own = s.node[s.fibre]
    own_stuck = (own < n_c) & (held[s.fibre] <= k) & ~clear[own]
    want = (s.cand_level == k) & (s.nobs[s.target] < s.numobs[s.target]) & ~chosen[:n_c]
    return want & ~hard & ~own_stuck & ~s.disabled[s.fibre]


def improve_level(s: MoveState, k: int, depth: int = 1, max_sweeps: int = 3) -> tuple[int, int]:
    """Promote and reroute level ``k``'s incomplete targets until no move helps; returns
    ``(promotions, reroutes)``."""
    promotions = reroutes = 0
    for _ in range(max_sweeps):
        moved = False
        wanted = _wanted(s, k)
        if np.count_nonzero(wanted) > MAX_FULL_SEARCH:  # a large field: the cheap filter first
            wanted &= _promising(s, k)
        for c in np.flatnonzero(wanted):
            if s.nobs[s.target[c]] >= s.numobs[s.target[c]] or s.is_chosen(c):
                continue
            f = int(s.fibre[c])
            if s.held_level(f) > k and s.free_to_take(c):
                s.set(f, c)
                s.log.clear()
                promotions += 1
                moved = True
                continue
            mark = len(s.log)
            keep = {int(c)}
            ok = True
            if s.node[f] < s.n_c and s.held_level(f) <= k:  # f's own target must move away
                ok = _relocate(s, int(s.node[f]), k, depth, keep)
            if ok:
                for v in s.neighbours(c):
                    if s.is_chosen(int(v)) and not _relocate(s, int(v), k, depth, keep):
                        ok = False
                        break
            if ok and s.free_to_take(c) and s.held_level(f) > k:
                s.set(f, c)
                s.log.clear()
                reroutes += 1
                moved = True
            else:
                s.undo(mark)
        if not moved:
            break
    return promotions, reroutes


def _wanted(s: MoveState, k: int) -> np.ndarray:
    chosen = np.zeros(s.n_c, bool)
    chosen[s.node[s.node < s.n_c]] = True
    want = (s.cand_level == k) & (s.nobs[s.target] < s.numobs[s.target]) & ~chosen
    return want & ~s.disabled[s.fibre]
