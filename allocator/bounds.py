"""Upper bounds on the number of observations, and the exact optimum on small fields.

All three count observations (the yield's numerator), the quantity a design is compared by:

* max-flow ignoring conflicts: source -> fibre (1) -> (target, pass) (1) -> target (NUMOBS) -> sink;
  keeps one target per fibre, one fibre per target and pass, and NUMOBS; drops (b) and (c).
* LP relaxation of the full problem (HiGHS through scipy): x_c in [0, 1] per candidate,
  sum over a fibre <= 1, sum over a target <= NUMOBS, x_a + x_b <= 1 for every conflicting pair,
  and x_c <= sum of the candidates of fibre g when c conflicts with g parked at home (g must move
  away; a disabled g forbids c).
* the same as a MILP with binary x: the exact optimum, for fields small enough to solve.
"""

from __future__ import annotations

import time

import numpy as np
from scipy import sparse
from scipy.optimize import Bounds, LinearConstraint, linprog, milp
from scipy.sparse.csgraph import maximum_flow

from .arrays import unique_inverse
from .candidates import Candidates
from .conflicts import Conflicts

__all__ = [
    "max_flow_bound",
    "lp_bound",
    "exact_optimum",
    "lexicographic_optimum",
    "level_optimum_given",
    "constraint_matrix",
]


def max_flow_bound(cands: Candidates, numobs: np.ndarray, allowed: np.ndarray | None = None) -> int:
    """Most observations possible when conflicts are ignored (integer).

    source -> fibre (1) -> (pass, target) key (1) -> target (NUMOBS) -> sink. A target wanting
    one observation needs no key layer (its own capacity of 1 holds every pass), so its fibres
    link to it directly: the same flow on a smaller graph."""
    sel = np.ones(cands.n, bool) if allowed is None else allowed
    fib = cands.fibre[sel]
    tgt = cands.target[sel].astype(np.int64)
    multi = numobs[tgt] > 1
    key = cands.pass_index[sel][multi].astype(np.int64) * numobs.size + tgt[multi]
    ukey, kinv = unique_inverse(key)
    n_f = cands.n_spines * cands.n_passes
    n_k, n_t = ukey.size, numobs.size
    src, sink = 0, 1 + n_f + n_k + n_t
    f_node = 1 + np.arange(n_f)
    k_node = 1 + n_f + np.arange(n_k)
    t_node = 1 + n_f + n_k + np.arange(n_t)
    rows = np.concatenate([np.zeros(n_f, np.int64), f_node[fib[multi]], f_node[fib[~multi]],
                           k_node, t_node])  # fmt: skip
    cols = np.concatenate([f_node, k_node[kinv], t_node[tgt[~multi]], t_node[ukey % n_t],
                           np.full(n_t, sink)])  # fmt: skip
    cap = np.concatenate([np.ones(n_f), np.ones(fib.size), np.ones(n_k), numobs]).astype(np.int32)
    graph = sparse.csr_matrix((cap, (rows, cols)), shape=(sink + 1, sink + 1))
    graph.sum_duplicates()
    return int(maximum_flow(graph, src, sink).flow_value)


def group_max_flow_bound(
    cands: Candidates, numobs: np.ndarray, member: np.ndarray, allowed: np.ndarray | None = None
) -> int:
    """The most observations the targets with ``member`` could get alone, with every fibre that
    reaches them and conflicts ignored: an upper bound for that group (class, spine type)."""
    sel = member[cands.target] if allowed is None else allowed & member[cands.target]
    return max_flow_bound(cands, np.where(member, numobs, 0), sel)


def constraint_matrix(cands: Candidates, conf: Conflicts, numobs: np.ndarray):
    """(A, upper, x_upper): A x <= upper with 0 <= x <= x_upper describes every allocation."""
    n = cands.n
    rows, cols, vals, upper = [], [], [], []
    r0 = 0
    fib = cands.fibre
    rows.append(r0 + fib)
    cols.append(np.arange(n))
    vals.append(np.ones(n))
    n_f = cands.n_spines * cands.n_passes
    upper.append(np.ones(n_f))
    r0 += n_f
    rows.append(r0 + cands.target.astype(np.int64))
    cols.append(np.arange(n))
    vals.append(np.ones(n))
    upper.append(numobs.astype(float))
    r0 += numobs.size
    real = conf.b < n
    pa, pb = conf.a[real], conf.b[real]
    k = np.arange(pa.size)
    rows += [r0 + k, r0 + k]
    cols += [pa, pb]
    vals += [np.ones(pa.size), np.ones(pa.size)]
    upper.append(np.ones(pa.size))
    r0 += pa.size
    # candidate c against parked fibre g (node n + g): x_c - sum_{c' of g} x_c' <= 0
    pc, pg = conf.a[~real], conf.b[~real] - n
    counts = np.diff(cands.fibre_ptr)
    x_upper = np.ones(n)
    x_upper[pc[counts[pg] == 0]] = 0.0  # blocked for good by a spine that never moves
    keep = counts[pg] > 0
    pc, pg = pc[keep], pg[keep]
    k = np.arange(pc.size)
    rows.append(r0 + k)
    cols.append(pc)
    vals.append(np.ones(pc.size))
    rep = np.repeat(k, counts[pg])
    members = (
        np.concatenate([np.arange(cands.fibre_ptr[g], cands.fibre_ptr[g + 1]) for g in pg])
        if pg.size
        else np.zeros(0, np.int64)
    )
    rows.append(r0 + rep)
    cols.append(members)
    vals.append(-np.ones(members.size))
    upper.append(np.zeros(pc.size))
    r0 += pc.size
    a = sparse.csr_matrix(
        (np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(r0, n)
    )
    return a, np.concatenate(upper), x_upper


def lp_bound(cands: Candidates, conf: Conflicts, numobs: np.ndarray) -> dict:
    """LP relaxation of the allocation (an upper bound on observations)."""
    t0 = time.perf_counter()
    a, ub, xu = constraint_matrix(cands, conf, numobs)
    if cands.n == 0:
        return {"observations": 0.0, "status": "empty", "seconds": 0.0}
    res = linprog(
        -np.ones(cands.n),
        A_ub=a,
        b_ub=ub,
        bounds=np.column_stack([np.zeros_like(xu), xu]),
        method="highs",
    )
    return {
        "observations": float(-res.fun) if res.status == 0 else float("nan"),
        "status": res.message,
        "seconds": time.perf_counter() - t0,
    }


def exact_optimum(
    cands: Candidates, conf: Conflicts, numobs: np.ndarray, time_limit_s: float = 300.0
) -> dict:
    """Exact maximum number of observations by MILP (HiGHS), with the solver's proven bound."""
    t0 = time.perf_counter()
    if cands.n == 0:
        return {
            "observations": 0,
            "dual_bound": 0.0,
            "optimal": True,
            "seconds": 0.0,
            "status": "empty",
            "x": np.zeros(0, bool),
        }
    a, ub, xu = constraint_matrix(cands, conf, numobs)
    res = milp(
        -np.ones(cands.n),
        constraints=LinearConstraint(a, -np.inf, ub),
        integrality=np.ones(cands.n),
        bounds=Bounds(np.zeros(cands.n), xu),
        options={"time_limit": float(time_limit_s), "mip_rel_gap": 0.0},
    )
    x = np.zeros(cands.n, bool) if res.x is None else res.x > 0.5
    dual = getattr(res, "mip_dual_bound", None)
    return {
        "observations": int(x.sum()),
        "dual_bound": float(-dual) if dual is not None else float("nan"),
        "optimal": bool(res.status == 0),
        "status": str(res.message),
        "seconds": time.perf_counter() - t0,
        "x": x,
    }


def lexicographic_optimum(
    cands: Candidates,
    conf: Conflicts,
    numobs: np.ndarray,
    level: np.ndarray,
    time_limit_s: float = 300.0,
) -> dict:
    """The level-by-level optimum of the strict priority rule by MILP (HiGHS): the most
    observations of level 0 (the highest PRIORITY); then, holding that count, the most of level
    1; and so on.  ``level`` is each target's rank (``priority.priority_levels``)."""
    t0 = time.perf_counter()
    a, ub, xu = constraint_matrix(cands, conf, numobs)
    cand_level = np.asarray(level)[cands.target]
    rows, lows, out, optimal = [a], [np.full(ub.size, -np.inf)], [], True
    highs = [ub]
    for k in range(int(level.max()) + 1 if np.size(level) else 0):
        cost = -(cand_level == k).astype(float)
        if not np.any(cost):
            out.append(0)
            continue
        res = milp(
            cost,
            constraints=LinearConstraint(
                sparse.vstack(rows).tocsr(), np.concatenate(lows), np.concatenate(highs)
            ),  # fmt: skip
            integrality=np.ones(cands.n),
            bounds=Bounds(np.zeros(cands.n), xu),
            options={"time_limit": float(time_limit_s), "mip_rel_gap": 0.0},
        )
        optimal &= bool(res.status == 0)
        best = 0 if res.x is None else int(round(-res.fun))
        out.append(best)
        rows.append(sparse.csr_matrix(-cost[None, :]))  # hold this level's count
        lows.append(np.array([best - 0.5]))
        highs.append(np.array([np.inf]))
    return {"observations_by_level": out, "optimal": optimal,
            "seconds": time.perf_counter() - t0}  # fmt: skip


def level_optimum_given(
    cands: Candidates,
    conf: Conflicts,
    numobs: np.ndarray,
    level: np.ndarray,
    k: int,
    chosen: np.ndarray,
    time_limit_s: float = 300.0,
) -> int:
    """By MILP: the most observations of level ``k`` with the ``chosen`` candidates (indices) of
    the levels above it kept: the problem the strict rule's annealing of level ``k`` faces."""
    cand_level = np.asarray(level)[cands.target]
    a, ub, xu = constraint_matrix(cands, conf, numobs)
    lo = np.zeros(cands.n)
    kept = np.zeros(cands.n, bool)
    kept[np.asarray(chosen, np.int64)] = True
    lo[kept & (cand_level < k)] = 1.0
    res = milp(
        -(cand_level == k).astype(float),
        constraints=LinearConstraint(a, -np.inf, ub),
        integrality=np.ones(cands.n),
        bounds=Bounds(lo, xu),
        options={"time_limit": float(time_limit_s), "mip_rel_gap": 0.0},
    )
    return 0 if res.x is None else int(round(-res.fun))


def spine_blocks(spine_xy_mm: np.ndarray, pitch_mm: float, usable: np.ndarray) -> np.ndarray:
    """(G, 3) groups of up to three mutually neighbouring usable spines (-1 pads), greedily in
    spine order: a triangle where one is free, else a pair, else the spine alone."""
    from scipy.spatial import cKDTree

    tree = cKDTree(spine_xy_mm)
    near = tree.query_ball_point(spine_xy_mm, 1.05 * pitch_mm)
    taken = ~np.asarray(usable, bool).copy()
    groups = []
    for s in range(spine_xy_mm.shape[0]):
        if taken[s]:
            continue
        nb = [j for j in sorted(near[s]) if j != s and not taken[j]]
        group = [s]
        for a in nb:
            common = [b for b in nb if b > a and b in set(near[a])]
            if common:
                group = [s, a, common[0]]
                break
        if len(group) == 1 and nb:
            group = [s, nb[0]]
        taken[group] = True
        groups.append(group + [-1] * (3 - len(group)))
    return np.asarray(groups, np.int64).reshape(-1, 3)


def lagrangian_bound(
    cands: Candidates,
    conf: Conflicts,
    numobs: np.ndarray,
    weight: np.ndarray,
    allowed: np.ndarray,
    disabled: np.ndarray,
    spine_xy_mm: np.ndarray,
    pitch_mm: float,
    lower_bound: float,
    iterations: int = 60,
    patience: int = 15,
) -> dict:
    """A certified upper bound on ``sum weight[c] x_c`` over every allocation (the merit, or the
    observations with unit weights), from Lagrangian relaxation (module docstring of
    ``_lagrange_kernel``).

    The targets' capacities are priced by multipliers lambda_t >= 0; what is left splits into
    blocks: the fibres of up to three mutually neighbouring spines in one pass (``spine_blocks``),
    with every conflict inside a block kept and those between blocks dropped. For any lambda,
    sum_t lambda_t N_t + sum_b (the block's best value of sum (w_c - lambda_t) x_c) bounds the
    optimum from above (weak duality), so every iterate is a certified bound; lambda follows
    Polyak subgradient steps towards ``lower_bound`` (the allocation found), and the least bound
    met is returned, after ``iterations`` or ``patience`` iterations without a better one.
    Conflicts across blocks are what the bound gives away.
    """
    from ._lagrange_kernel import best_blocks, block_compatibility

    t0 = time.perf_counter()
    n_c, n_s, n_p = cands.n, cands.n_spines, cands.n_passes
    usable = ~np.asarray(disabled, bool)
    groups = spine_blocks(spine_xy_mm, pitch_mm, usable)
    # options: each fibre's live candidates, then its parked node
    live = np.asarray(allowed, bool)
    fibres = (np.arange(n_p)[:, None, None] * n_s + groups[None, :, :]).reshape(-1, 3)
    fibres[np.repeat(groups[None], n_p, 0).reshape(-1, 3) < 0] = -1
    # a flat list: block by block, fibre by fibre, live candidates then the parked node
    parts = []
    sizes = np.zeros((fibres.shape[0], 3), np.int64)
    for b in range(fibres.shape[0]):
        for i in range(3):
            f = fibres[b, i]
            if f < 0:
                continue
            c = np.arange(cands.fibre_ptr[f], cands.fibre_ptr[f + 1])
            c = c[live[c]]
            node = np.concatenate([c, [n_c + f]])
            parts.append(node)
            sizes[b, i] = node.size
    opt_node = np.concatenate(parts).astype(np.int64) if parts else np.zeros(0, np.int64)
    block_ptr = np.zeros((fibres.shape[0], 4), np.int64)
    block_ptr[:, 1:] = np.cumsum(sizes, 1)
    starts = np.concatenate([[0], np.cumsum(sizes.sum(1))[:-1]])
    block_ptr += starts[:, None]
    n0, n1, n2 = sizes[:, 0], sizes[:, 1], sizes[:, 2]
    pair_ptr = np.concatenate([[0], np.cumsum(n0 * n1 + n0 * n2 + n1 * n2)]).astype(np.int64)
    compat = block_compatibility(block_ptr, opt_node, pair_ptr, conf.ptr, conf.idx)
    is_cand = opt_node < n_c
    opt_target = np.where(is_cand, cands.target[np.minimum(opt_node, max(n_c - 1, 0))], -1)
    opt_w = np.where(is_cand, np.asarray(weight, float)[np.minimum(opt_node, max(n_c - 1, 0))],
                     0.0)  # fmt: skip
    lam = np.zeros(numobs.size)
    need = numobs.astype(float)
    choice = np.empty((fibres.shape[0], 3), np.int64)
    value = np.empty(fibres.shape[0])
    best, best_it = np.inf, 0
    theta, stall = 1.0, 0
    history = []
    for it in range(int(iterations)):
        val = opt_w - np.where(is_cand, lam[np.maximum(opt_target, 0)], 0.0)
        best_blocks(block_ptr, val, pair_ptr, compat, choice, value)
        ub = float(lam @ need + value.sum())
        history.append(ub)
        if ub < best - 1e-12:
            best, best_it, stall = ub, it, 0
        else:
            stall += 1
            if stall % 5 == 0:
                theta /= 2.0
            if it - best_it >= patience:
                break
        picked = choice[choice >= 0]
        picked = picked[is_cand[picked]]
        g = need - np.bincount(opt_target[picked], minlength=numobs.size)
        g = np.where((lam <= 0) & (g > 0), 0.0, g)  # the multiplier cannot go below zero
        norm = float(g @ g)
        if norm == 0.0 or best - lower_bound <= 1e-9 * max(1.0, abs(lower_bound)):
            break
        step = theta * max(ub - lower_bound, 1e-9) / norm
        lam = np.maximum(lam - step * g, 0.0)
    return {
        "bound": best,
        "iterations": len(history),
        "best_iteration": best_it,
        "blocks": int(fibres.shape[0]),
        "seconds": time.perf_counter() - t0,
    }
