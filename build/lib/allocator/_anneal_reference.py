"""Slow, obvious pure-Python twin of ``_anneal_kernel``, for tests only.

It follows the paper's rules in plain loops over Python lists, with the same random sequence, so
for the same seed it must reach exactly the kernel's state.
"""

import math

_MASK = (1 << 64) - 1
BETA_BLOCK = 1024


class XorShift64Star:
    def __init__(self, state: int):
        self.x = int(state) & _MASK

    def next(self) -> int:
        x = self.x
        x ^= x >> 12
        x ^= (x << 25) & _MASK
        x ^= x >> 27
        self.x = x
        return (x * 2685821657736338717) & _MASK

    def uniform(self) -> float:
        return float(self.next() >> 11) * (1.0 / 9007199254740992.0)

    def below(self, n: int) -> int:
        return ((self.next() >> 32) * n) >> 32


def anneal_reference(
    n_total,
    beta0,
    beta1,
    reassign,
    active,
    fibre_ptr,
    cand_target,
    cand_weight,
    numobs,
    conf_ptr,
    conf_idx,
    reobs,
    rng_state,
    do_quench=True,
    cand_pick=None,
):
    """Run the whole schedule; returns (choice, nobs, counts) as lists.

    ``cand_pick`` ranks candidates when a parked fibre takes its best one (default ``cand_weight``).
    """
    if cand_pick is None:
        cand_pick = cand_weight
    n_cand = len(cand_target)
    n_fibres = len(fibre_ptr) - 1
    neighbours = [list(conf_idx[conf_ptr[n] : conf_ptr[n + 1]]) for n in range(len(conf_ptr) - 1)]
    choice = [n_cand + f for f in range(n_fibres)]
    blocked = [0] * (len(conf_ptr) - 1)
    nobs = [0] * len(numobs)
    for f in range(n_fibres):
        for n in neighbours[n_cand + f]:
            blocked[n] += 1
    rng = XorShift64Star(rng_state)
    counts = [0, 0, 0]

    def available(c):
        t = cand_target[c]
        return blocked[c] == 0 and nobs[t] < numobs[t]

    def merit(c, extra):
        t = cand_target[c]
        return cand_weight[c] * reobs[numobs[t] - nobs[t] - extra]

    def best(f):
        chosen, chosen_w, ties = -1, -1.0, 0
        for c in range(fibre_ptr[f], fibre_ptr[f + 1]):
            if available(c):
                t = cand_target[c]
                w = cand_pick[c] * reobs[numobs[t] - nobs[t] - 1]
                if w > chosen_w:
                    chosen, chosen_w, ties = c, w, 1
                elif w == chosen_w:
                    ties += 1
                    if rng.below(ties) == 0:
                        chosen = c
        return chosen

    def switch(f, new):
        old = choice[f]
        for n in neighbours[old]:
            blocked[n] -= 1
        if old < n_cand:
            nobs[cand_target[old]] -= 1
        for n in neighbours[new]:
            blocked[n] += 1
        if new < n_cand:
            nobs[cand_target[new]] += 1
        choice[f] = new

    ebeta = 0.0
    for k in range(n_total):
        if k % BETA_BLOCK == 0:
            ebeta = math.exp(-(beta0 + (beta1 - beta0) * (k / n_total)))
        f = int(active[rng.below(len(active))])
        cur, parked = choice[f], n_cand + f
        if cur == parked:
            c = best(f)
            if c >= 0:
                switch(f, c)
                counts[0] += 1
            continue
        m = merit(cur, 0)
        if reassign:
            c, seen = -1, 0
            for alt in range(fibre_ptr[f], fibre_ptr[f + 1]):
                if alt != cur and available(alt):
                    seen += 1
                    if rng.below(seen) == 0:
                        c = alt
            if c >= 0:
                if merit(c, 1) >= m or rng.uniform() * m < ebeta:
                    switch(f, c)
                    counts[2] += 1
                continue
        if rng.uniform() * m < ebeta and blocked[parked] == 0:
            switch(f, parked)
            counts[1] += 1
    if do_quench:
        for f in active:
            f = int(f)
            if choice[f] == n_cand + f:
                c = best(f)
                if c >= 0:
                    switch(f, c)
    return choice, nobs, counts
