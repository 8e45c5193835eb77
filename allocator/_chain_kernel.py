"""Numba kernel of ejection chains: augmenting paths that add an observation (no I/O, globals).

State as in ``_anneal_kernel``: ``choice[f]`` a candidate or the parked node C + f, ``blocked[n]``
the chosen nodes conflicting with node n, ``nobs[t]`` observations. A chain for a target t0 short
of its observations is a path

    fibre f1 leaves its node o1 for candidate c1 of t0, fibre f2 leaves o2 for a candidate c2 of
    the target of o1, ... until a fibre f_k that was parked

found breadth-first from t0 (each fibre and target at most once on a path, at most ``depth``
moves). Every target on it keeps its count except t0, which gains one. A step is taken only when
its new candidate conflicts with no node that stays chosen once the path up to it is applied (the
current choices, less the nodes the path leaves, plus those it takes), so the finished chain is a
valid state. The first complete chain that raises the merit (``objective``) strictly is applied
(a complete one that does not is dropped and the search goes on); then the next target.
Everything is in fixed orders: no random numbers.

``find_chains`` is compiled by numba; ``find_chains.py_func`` is the same algorithm in Python,
the reference the tests compare it with.
"""

import numpy as np

from ._anneal_kernel import switch
from ._conflict_kernels import adjacent
from ._jit import njit


@njit
def _step_ok(c, node, parent, took, left, conf_ptr, conf_idx, blocked, count):
    """Whether candidate c may be taken after the path ending at BFS node ``node``: ``count``
    (its conflicts with the current choices, less its own fibre's) corrected for the nodes the
    path leaves and takes must be zero."""
    q = node
    while q >= 0:
        if adjacent(c, left[q], conf_ptr, conf_idx):
            count -= 1
        if adjacent(c, took[q], conf_ptr, conf_idx):
            count += 1
        q = parent[q]
    return count == 0


@njit
def _on_path(f, t, node, parent, fib, tgt):
    """Whether fibre f, or target t, is already on the path ending at BFS node ``node``."""
    q = node
    while q >= 0:
        if fib[q] == f or tgt[q] == t:
            return True
        q = parent[q]
    return False


@njit
def _merit(wsum, n, need, reobs):
    if n <= 0:
        return 0.0
    return wsum * reobs[need - n]


@njit
def _gain(found, t0, parent, took, left, tgt, cand_target, cand_weight, numobs, nobs, wsum,
          reobs, n_cand):  # fmt: skip
    """The merit change of the chain ending at BFS node ``found``: t0 gains its root step's
    candidate; every other target on it swaps one candidate for another."""
    gain = 0.0
    q = found
    while q >= 0:
        t = tgt[q]
        w_new = cand_weight[took[q]]
        if t == t0:
            gain += _merit(wsum[t] + w_new, nobs[t] + 1, numobs[t], reobs)
            gain -= _merit(wsum[t], nobs[t], numobs[t], reobs)
        else:
            gain += reobs[numobs[t] - nobs[t]] * w_new
        o = left[q]
        if o < n_cand:
            t_o = cand_target[o]
            gain -= reobs[numobs[t_o] - nobs[t_o]] * cand_weight[o]
        q = parent[q]
    return gain


@njit
def find_chains(
    targets,
    depth,
    max_nodes,
    tgt_ptr,
    tgt_cands,
    cand_fibre,
    cand_target,
    cand_weight,
    numobs,
    reobs,
    movable,
    conf_ptr,
    conf_idx,
    choice,
    blocked,
    nobs,
    wsum,
    seen,
):
    """Search a chain for each of ``targets`` in turn and apply it when it raises the merit.

    ``tgt_cands[tgt_ptr[t]:tgt_ptr[t + 1]]`` are the candidates of target t; ``movable[f]`` marks
    fibres that may move; ``wsum[t]`` is the summed weight of the chosen candidates on t (kept up
    to date); ``seen`` (F,) int64 scratch, all -1 at the start. Each search expands a fibre at
    most once and at most ``max_nodes`` steps. Returns (chains applied, steps expanded).
    """
    n_cand = cand_target.size
    parent = np.empty(max_nodes, np.int64)
    took = np.empty(max_nodes, np.int64)
    left = np.empty(max_nodes, np.int64)
    fib = np.empty(max_nodes, np.int64)
    tgt = np.empty(max_nodes, np.int64)  # the target whose observation this step supplies
    level = np.empty(max_nodes, np.int64)
    applied = 0
    expanded = 0
    for i in range(targets.size):
        t0 = targets[i]
        if nobs[t0] >= numobs[t0]:
            continue
        tail = 0
        head = 0
        found = -1
        need_t, at, lev = t0, -1, 0
        while True:
            # push every step that supplies need_t after the path ending at ``at``
            for k in range(tgt_ptr[need_t], tgt_ptr[need_t + 1]):
                if tail >= max_nodes:
                    break
                c = tgt_cands[k]
                f = cand_fibre[c]
                if not movable[f] or seen[f] == i:
                    continue
                o = choice[f]
                t_o = cand_target[o] if o < n_cand else -1
                if t_o == need_t or t_o == t0:
                    continue
                if at >= 0 and (_on_path(f, t_o, at, parent, fib, tgt)):
                    continue
                # c against the nodes chosen once the path and this step's leaving are applied
                count = blocked[c]
                if adjacent(c, o, conf_ptr, conf_idx):
                    count -= 1
                if count > 0 or at >= 0:
                    if not _step_ok(c, at, parent, took, left, conf_ptr, conf_idx, blocked, count):
                        continue
                seen[f] = i
                parent[tail] = at
                took[tail] = c
                left[tail] = o
                fib[tail] = f
                tgt[tail] = need_t
                level[tail] = lev + 1
                tail += 1
                expanded += 1
                if o >= n_cand:  # a parked fibre: the chain is complete
                    if _gain(tail - 1, t0, parent, took, left, tgt, cand_target, cand_weight,
                             numobs, nobs, wsum, reobs, n_cand) > 1e-12:  # fmt: skip
                        found = tail - 1
                        break
                    level[tail - 1] = depth  # complete but not better: never extended
            if found >= 0 or head >= tail:
                break
            at = head
            head += 1
            while level[at] >= depth and head < tail:
                at = head
                head += 1
            if level[at] >= depth:
                break
            need_t = cand_target[left[at]]
            lev = level[at]
        if found < 0:
            continue
        q = found
        while q >= 0:
            c = took[q]
            o = choice[fib[q]]
            if o < n_cand:
                wsum[cand_target[o]] -= cand_weight[o]
            wsum[cand_target[c]] += cand_weight[c]
            switch(fib[q], c, choice, conf_ptr, conf_idx, blocked, cand_target, nobs, n_cand)
            q = parent[q]
        applied += 1
    return applied, expanded
