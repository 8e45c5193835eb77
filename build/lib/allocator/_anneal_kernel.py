"""Numba kernel of the simulated annealing of paper section 4 (no I/O, no globals).

State: ``choice[f]`` is the node chosen by fibre f: a candidate c < C, or its parked pseudo-node
C + f. ``blocked[n]`` counts the chosen nodes that conflict with node n; ``nobs[t]`` counts the
observations of target t. A candidate is available when it is unblocked and its target still needs
observations. A parked fibre may only be parked if its home is not blocked.

Random numbers come from xorshift64* with the state in a one-element uint64 array, so the kernel
and the pure-Python reference (``_anneal_reference``) draw exactly the same sequence.
"""

import numpy as np

from ._jit import njit

BETA_BLOCK = 1024  # 1/T is constant over blocks of this many trials


@njit
def rng_next(state):
    x = state[0]
    x ^= x >> np.uint64(12)
    x ^= x << np.uint64(25)
    x ^= x >> np.uint64(27)
    state[0] = x
    return x * np.uint64(2685821657736338717)


@njit
def rng_uniform(state):
    return float(rng_next(state) >> np.uint64(11)) * (1.0 / 9007199254740992.0)


@njit
def rng_below(state, n):
    return int(((rng_next(state) >> np.uint64(32)) * np.uint64(n)) >> np.uint64(32))


@njit
def weight_now(c, cand_target, cand_weight, numobs, nobs, reobs, extra):
    """Merit of candidate c if the target had ``nobs + extra`` observations after it."""
    t = cand_target[c]
    return cand_weight[c] * reobs[numobs[t] - nobs[t] - extra]


@njit
def best_available(f, fibre_ptr, cand_target, cand_weight, numobs, nobs, blocked, reobs, rng):
    """Highest-merit available candidate of fibre f, or -1.

    Equal merits are common (every Poisson target weighs the same), so ties are broken uniformly
    at random (reservoir sampling: the i-th tied candidate replaces the pick with chance 1/i).
    """
    best = -1
    best_w = -1.0
    ties = 0
    for c in range(fibre_ptr[f], fibre_ptr[f + 1]):
        t = cand_target[c]
        if blocked[c] == 0 and nobs[t] < numobs[t]:
            w = cand_weight[c] * reobs[numobs[t] - nobs[t] - 1]
            if w > best_w:
                best = c
                best_w = w
                ties = 1
            elif w == best_w:
                ties += 1
                if rng_below(rng, ties) == 0:
                    best = c
    return best


@njit
def random_available(f, cur, fibre_ptr, cand_target, numobs, nobs, blocked, rng):
    """A uniformly chosen available candidate of fibre f other than ``cur``, or -1."""
    pick = -1
    seen = 0
    for c in range(fibre_ptr[f], fibre_ptr[f + 1]):
        t = cand_target[c]
        if c != cur and blocked[c] == 0 and nobs[t] < numobs[t]:
            seen += 1
            if rng_below(rng, seen) == 0:
                pick = c
    return pick


@njit
def _add_node(n, sign, conf_ptr, conf_idx, blocked):
    for k in range(conf_ptr[n], conf_ptr[n + 1]):
        blocked[conf_idx[k]] += sign


@njit
def switch(f, new, choice, conf_ptr, conf_idx, blocked, cand_target, nobs, n_cand):
    """Fibre f leaves its chosen node for ``new`` (a candidate or its parked node)."""
    old = choice[f]
    _add_node(old, -1, conf_ptr, conf_idx, blocked)
    if old < n_cand:
        nobs[cand_target[old]] -= 1
    _add_node(new, 1, conf_ptr, conf_idx, blocked)
    if new < n_cand:
        nobs[cand_target[new]] += 1
    choice[f] = new


@njit
def anneal_trials(
    k_start,
    k_end,
    n_total,
    beta0,
    beta1,
    reassign,
    active,
    fibre_ptr,
    cand_target,
    cand_weight,
    cand_pick,
    numobs,
    conf_ptr,
    conf_idx,
    reobs,
    choice,
    blocked,
    nobs,
    rng,
    counts,
):
    """Trials k_start..k_end-1 of n_total; 1/T rises linearly from beta0 to beta1.

    ``cand_weight`` is the merit a chosen candidate holds (de-assignment and reassignment);
    ``cand_pick`` ranks the candidates when a parked fibre takes its best available one (equal to
    ``cand_weight`` unless the tilt term is read as acting on the merit held only).
    ``counts`` accumulates [assignments, de-assignments, reassignments].
    """
    n_cand = cand_target.size
    n_active = active.size
    ebeta = 0.0
    for k in range(k_start, k_end):
        if k == k_start or k % BETA_BLOCK == 0:
            kb = k - k % BETA_BLOCK
            ebeta = np.exp(-(beta0 + (beta1 - beta0) * (kb / n_total)))
        f = active[rng_below(rng, n_active)]
        cur = choice[f]
        parked = n_cand + f
        if cur == parked:
            c = best_available(
                f, fibre_ptr, cand_target, cand_pick, numobs, nobs, blocked, reobs, rng
            )
            if c >= 0:
                switch(f, c, choice, conf_ptr, conf_idx, blocked, cand_target, nobs, n_cand)
                counts[0] += 1
            continue
        m = weight_now(cur, cand_target, cand_weight, numobs, nobs, reobs, 0)
        if reassign:
            c = random_available(f, cur, fibre_ptr, cand_target, numobs, nobs, blocked, rng)
            if c >= 0:
                w = weight_now(c, cand_target, cand_weight, numobs, nobs, reobs, 1)
                if w >= m or rng_uniform(rng) * m < ebeta:
                    switch(f, c, choice, conf_ptr, conf_idx, blocked, cand_target, nobs, n_cand)
                    counts[2] += 1
                continue
        if rng_uniform(rng) * m < ebeta and blocked[parked] == 0:
            switch(f, parked, choice, conf_ptr, conf_idx, blocked, cand_target, nobs, n_cand)
            counts[1] += 1


@njit
def quench(
    active,
    fibre_ptr,
    cand_target,
    cand_pick,
    numobs,
    conf_ptr,
    conf_idx,
    reobs,
    choice,
    blocked,
    nobs,
    rng,
):
    """Give every parked fibre, in order, its best available candidate; returns how many."""
    n_cand = cand_target.size
    done = 0
    for i in range(active.size):
        f = active[i]
        if choice[f] == n_cand + f:
            c = best_available(
                f, fibre_ptr, cand_target, cand_pick, numobs, nobs, blocked, reobs, rng
            )
            if c >= 0:
                switch(f, c, choice, conf_ptr, conf_idx, blocked, cand_target, nobs, n_cand)
                done += 1
    return done


@njit
def park_all(n_fibres, n_cand, conf_ptr, conf_idx, choice, blocked):
    """The start state: every fibre parked at home."""
    for f in range(n_fibres):
        choice[f] = n_cand + f
        _add_node(n_cand + f, 1, conf_ptr, conf_idx, blocked)
