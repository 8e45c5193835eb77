"""The one objective every optimiser of the allocator maximises: the merit of an allocation.

The annealing (``anneal``), the large-neighbourhood polish (``polish``), the exact MILP and the
bounds (``bounds``) all score an allocation by

    M = sum over targets t of  r(N_t - n_t) * (sum of w_c over the candidates c chosen on t)

with ``w_c`` a candidate's static weight (PRIORITY, the pass factor, the tilt or speed term:
``Candidates.weight``), N_t the observations wanted, n_t those made (never above N_t) and
r(k) = reobs_factor ** k (``MeritModel.reobs_table``): the merit a chosen candidate holds in the
annealing kernel (``weight_now``), summed. It is not linear in the choices where N_t > 1, and
``merit_milp`` linearises it exactly: per target, one-hot observation-count binaries v_{t,k} give
R_t = sum_k r(N_t - k) v_{t,k}, and a continuous z_c <= x_c, z_c <= R_t stands for x_c R_t
(exact, because R_t <= 1 and the objective rewards z_c).

``merit_milp`` builds the problem over any set of free fibres with every other fibre held at its
current choice: the whole field (``bounds.exact_optimum``) or a window of the polish.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import sparse

from .arrays import unique_inverse
from .candidates import Candidates
from .conflicts import Conflicts

__all__ = [
    "allocation_merit",
    "merit_by_target",
    "MeritMilp",
    "merit_milp",
    "solve_merit_milp",
    "state_counts",
]


def merit_by_target(
    cands: Candidates, numobs: np.ndarray, reobs: np.ndarray, chosen: np.ndarray
) -> np.ndarray:
    """(T,) each target's share of the merit for the chosen candidates (indices)."""
    chosen = np.asarray(chosen, np.int64)
    t = cands.target[chosen]
    n = np.bincount(t, minlength=numobs.size)
    w = np.bincount(t, weights=cands.weight[chosen], minlength=numobs.size)
    missing = np.maximum(numobs - n, 0)
    return w * reobs[np.minimum(missing, reobs.size - 1)]


def allocation_merit(
    cands: Candidates, numobs: np.ndarray, reobs: np.ndarray, chosen: np.ndarray
) -> float:
    """The merit M of the chosen candidates (module docstring)."""
    return float(merit_by_target(cands, numobs, reobs, chosen).sum())


def state_counts(cands: Candidates, conf: Conflicts, choice: np.ndarray, n_targets: int):
    """(blocked, nobs): how many chosen nodes conflict with each node, and each target's
    observations, for a choice of node per fibre (the annealing kernel's state)."""
    n_nodes = conf.ptr.size - 1
    deg = np.diff(conf.ptr)[choice]
    nbrs = conf.idx[_gather(conf.ptr, choice, deg)]
    blocked = np.bincount(nbrs, minlength=n_nodes).astype(np.int32)
    real = choice[choice < cands.n]
    nobs = np.bincount(cands.target[real], minlength=n_targets).astype(np.int32)
    return blocked, nobs


def _gather(ptr: np.ndarray, rows: np.ndarray, lengths: np.ndarray) -> np.ndarray:
    """Positions ptr[r] .. ptr[r + 1] - 1 of every row r in ``rows``, concatenated."""
    total = int(lengths.sum())
    if total == 0:
        return np.zeros(0, np.int64)
    starts = np.repeat(ptr[rows] - np.concatenate([[0], np.cumsum(lengths)[:-1]]), lengths)
    return starts + np.arange(total)


@dataclass
class MeritMilp:
    """A merit MILP over free fibres: maximise ``-cost @ y`` subject to ``lo <= a @ y <= hi``.

    ``y`` = (x for ``cands_free``, v count binaries, z products); ``constant`` is the merit of
    the targets touched that the free fibres cannot change (fixed observations' weight is in the
    objective through R_t), so ``-cost @ y + constant`` is the merit of the touched targets.
    """

    cands_free: np.ndarray  # (n,) candidate indices, the x variables
    cost: np.ndarray
    a: sparse.csr_matrix
    lo: np.ndarray
    hi: np.ndarray
    integrality: np.ndarray
    upper: np.ndarray  # variable upper bounds (x of a forbidden candidate is 0)
    targets: np.ndarray  # targets whose merit the problem decides
    constant: float
    fill: object  # y with only x set -> the v and z that x implies

    @property
    def n_x(self) -> int:
        return self.cands_free.size

    def start(self, chosen_free: np.ndarray) -> np.ndarray:
        """The variables of the current choice (``chosen_free``: chosen candidates among the
        free ones), a feasible point whose objective is the current merit."""
        y = np.zeros(self.cost.size)
        y[np.searchsorted(self.cands_free, chosen_free)] = 1.0
        return self.fill(y)

    def objective(self, y: np.ndarray) -> float:
        return float(-self.cost @ y) + self.constant


def merit_milp(
    cands: Candidates,
    conf: Conflicts,
    numobs: np.ndarray,
    reobs: np.ndarray,
    free_fibre: np.ndarray,
    choice: np.ndarray,
    blocked: np.ndarray | None = None,
    nobs: np.ndarray | None = None,
) -> MeritMilp:
    """The merit MILP with the fibres ``free_fibre`` (bool (F,), enabled ones) free and every
    other fibre held at ``choice`` (its node: a candidate, or C + f when parked).

    ``blocked`` and ``nobs`` are the full state's counts (``state_counts``); they are computed
    when not given. Constraints: one candidate per free fibre; no free candidate that a held
    choice conflicts with; no two conflicting free candidates; a free candidate that conflicts
    with a free fibre's parked spine needs that fibre to move; a free fibre whose parked spine a
    held choice conflicts with must move; each target at most its remaining observations.
    """
    n_c = cands.n
    choice = np.asarray(choice, np.int64)
    if blocked is None or nobs is None:
        blocked, nobs = state_counts(cands, conf, choice, numobs.size)
    free_f = np.flatnonzero(free_fibre)
    # the held world: the full counts less the free fibres' own current choices
    own = choice[free_f]
    deg = np.diff(conf.ptr)[own]
    held_blocked = blocked.astype(np.int64).copy()
    np.subtract.at(held_blocked, conf.idx[_gather(conf.ptr, own, deg)], 1)
    own_real = own[own < n_c]
    held_nobs = nobs.astype(np.int64).copy()
    np.subtract.at(held_nobs, cands.target[own_real], 1)
    # free candidates, in index order (fibres are contiguous)
    lengths = cands.fibre_ptr[free_f + 1] - cands.fibre_ptr[free_f]
    cf = _gather(cands.fibre_ptr, free_f, lengths)
    n = cf.size
    local = np.full(n_c + free_fibre.size, -1, np.int64)
    local[cf] = np.arange(n)
    fib_local = np.repeat(np.arange(free_f.size), lengths)
    tgt = cands.target[cf]
    cap = np.maximum(numobs[tgt] - held_nobs[tgt], 0)
    upper = ((held_blocked[cf] == 0) & (cap > 0)).astype(float)
    rows, cols, vals, lo, hi = [], [], [], [], []
    r0 = 0

    def add(r, c, v, lo_r, hi_r):
        nonlocal r0
        rows.append(r0 + np.asarray(r, np.int64))
        cols.append(np.asarray(c, np.int64))
        vals.append(np.asarray(v, float))
        lo.append(np.asarray(lo_r, float))
        hi.append(np.asarray(hi_r, float))
        r0 += np.asarray(lo_r).size

    # one candidate per free fibre; a fibre whose parked spine a held choice blocks must move
    must_move = held_blocked[n_c + free_f] > 0
    add(fib_local, np.arange(n), np.ones(n), must_move.astype(float), np.ones(free_f.size))
    # conflicts of free candidates with free nodes
    cdeg = np.diff(conf.ptr)[cf]
    nb = conf.idx[_gather(conf.ptr, cf, cdeg)].astype(np.int64)
    src = np.repeat(np.arange(n), cdeg)
    nb_local = local[nb]
    cand_pair = (nb < n_c) & (nb_local >= 0) & (nb_local > src)
    pa, pb = src[cand_pair], nb_local[cand_pair]
    k = np.arange(pa.size)
    add(np.concatenate([k, k]), np.concatenate([pa, pb]), np.ones(2 * pa.size),
        np.full(pa.size, -np.inf), np.ones(pa.size))  # fmt: skip
    # x_c <= sum of the candidates of fibre g, when c conflicts with g's parked spine
    g_pos = np.searchsorted(free_f, nb - n_c)
    g_ok = (nb >= n_c) & (g_pos < free_f.size)
    g_ok[g_ok] = free_f[g_pos[g_ok]] == nb[g_ok] - n_c
    pc, pg = src[g_ok], g_pos[g_ok]
    if pc.size:
        k = np.arange(pc.size)
        members = _gather(
            np.concatenate([[0], np.cumsum(lengths)]), pg, lengths[pg]
        )  # local x indices of fibre g's candidates
        rep = np.repeat(k, lengths[pg])
        add(np.concatenate([k, rep]), np.concatenate([pc, members]),
            np.concatenate([np.ones(pc.size), -np.ones(members.size)]),
            np.full(pc.size, -np.inf), np.zeros(pc.size))  # fmt: skip
    # targets: capacity, and the observation-count linearisation where N_t > 1
    ut, t_inv = unique_inverse(tgt)
    w = cands.weight[cf]
    need = numobs[ut].astype(np.int64)
    held = held_nobs[ut]
    held_w = _held_weight(cands, choice, free_fibre, ut, numobs.size)
    multi = need > 1
    n_v_per = np.where(multi, np.maximum(need - held, 0) + 1, 0)
    v_ptr = np.concatenate([[0], np.cumsum(n_v_per)])
    n_v = int(v_ptr[-1])
    single = ~multi
    # single-observation targets: at most their remaining one; merit linear in x
    cap_t = np.maximum(need - held, 0)
    add(t_inv, np.arange(n), np.ones(n), np.full(ut.size, -np.inf), cap_t.astype(float))
    cost = np.zeros(n + n_v + n)
    is_single = single[t_inv]
    cost[:n][is_single] = -w[is_single] * reobs[0]
    constant = float(held_w[single & (held > 0)].sum() * reobs[0])
    # multi-observation targets: sum_k v = 1, sum_k k v - sum x = held, z <= x, z <= R_t
    mt = np.flatnonzero(multi)
    if mt.size:
        vk = np.concatenate([held[i] + np.arange(n_v_per[i]) for i in mt])
        vt = np.repeat(np.arange(mt.size), n_v_per[mt])
        vcol = n + np.arange(n_v)
        rfac = reobs[np.minimum(np.repeat(need[mt], n_v_per[mt]) - vk, reobs.size - 1)]
        rfac = np.where(vk > 0, rfac, 0.0)  # no observation, no merit
        add(vt, vcol, np.ones(n_v), np.ones(mt.size), np.ones(mt.size))
        row_of = np.full(ut.size, -1, np.int64)
        row_of[mt] = np.arange(mt.size)
        xm = np.flatnonzero(multi[t_inv])
        add(np.concatenate([vt, row_of[t_inv[xm]]]), np.concatenate([vcol, xm]),
            np.concatenate([vk.astype(float), -np.ones(xm.size)]),
            held[mt].astype(float), held[mt].astype(float))  # fmt: skip
        # z_c - x_c <= 0 and z_c - R_t <= 0 for the candidates of multi targets
        zc = n + n_v + xm
        kk = np.arange(xm.size)
        add(np.concatenate([kk, kk]), np.concatenate([zc, xm]),
            np.concatenate([np.ones(xm.size), -np.ones(xm.size)]),
            np.full(xm.size, -np.inf), np.zeros(xm.size))  # fmt: skip
        # z_c - sum_k r_k v_{t,k} <= 0
        ti = t_inv[xm]
        vidx = _gather(v_ptr, ti, n_v_per[ti])
        kk2 = np.repeat(kk, n_v_per[ti])
        add(np.concatenate([kk, kk2]), np.concatenate([zc, n + vidx]),
            np.concatenate([np.ones(xm.size), -rfac[vidx]]),
            np.full(xm.size, -np.inf), np.zeros(xm.size))  # fmt: skip
        cost[n + n_v + xm] = -w[xm]
        # the held observations' weight earns R_t too
        cost[vcol] -= np.repeat(held_w[mt], n_v_per[mt]) * rfac
    integrality = np.concatenate([np.ones(n + n_v), np.zeros(n)])
    var_upper = np.concatenate([upper, np.ones(n_v), upper])
    a = sparse.csr_matrix(
        (np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
        shape=(r0, n + n_v + n),
    )

    def fill(y):
        x = y[:n]
        if mt.size:
            counts = np.rint(np.bincount(t_inv, weights=x, minlength=ut.size)).astype(np.int64)
            counts = counts[mt] + held[mt]
            v = np.zeros(n_v)
            v[v_ptr[mt] + counts - held[mt]] = 1.0
            y[n : n + n_v] = v
            rt = np.zeros(ut.size)
            miss = np.minimum(need[mt] - counts, reobs.size - 1)
            rt[mt] = np.where(counts > 0, reobs[miss], 0.0)
            y[n + n_v :] = np.where(multi[t_inv], x * rt[t_inv], 0.0)
        return y

    return MeritMilp(
        cf, cost, a, np.concatenate(lo), np.concatenate(hi), integrality, var_upper, ut, constant,
        fill,
    )  # fmt: skip


def _held_weight(cands, choice, free_fibre, targets, n_targets) -> np.ndarray:
    """Summed weight of the held (not free) fibres' chosen candidates on each of ``targets``."""
    f = np.arange(choice.size)
    held = choice[(~free_fibre[f]) & (choice < cands.n)]
    w = np.bincount(cands.target[held], weights=cands.weight[held], minlength=n_targets)
    return w[targets]


def solve_merit_milp(prob: MeritMilp, time_limit_s: float, node_limit: int | None = None) -> dict:
    """Solve by HiGHS: ``y`` (None when none found), ``merit`` (with the constant), the proven
    ``dual_bound`` on the merit, ``optimal`` and the solver's ``status``."""
    from scipy.optimize import Bounds, LinearConstraint, milp

    if prob.cost.size == 0:
        return {"y": np.zeros(0), "merit": prob.constant, "dual_bound": prob.constant,
                "optimal": True, "status": "empty"}  # fmt: skip
    options = {"time_limit": float(time_limit_s), "mip_rel_gap": 0.0}
    if node_limit is not None:
        options["node_limit"] = int(node_limit)
    res = milp(
        prob.cost,
        constraints=LinearConstraint(prob.a, prob.lo, prob.hi),
        integrality=prob.integrality,
        bounds=Bounds(np.zeros(prob.cost.size), prob.upper),
        options=options,
    )
    y = None
    if res.x is not None:
        y = np.where(prob.integrality > 0, np.rint(res.x), res.x)
        y = prob.fill(np.where(np.arange(y.size) < prob.n_x, y, 0.0))
    dual = getattr(res, "mip_dual_bound", None)
    return {
        "y": y,
        "merit": prob.objective(y) if y is not None else float("nan"),
        "dual_bound": (-float(dual) + prob.constant) if dual is not None else float("inf"),
        "optimal": bool(res.status == 0),
        "status": str(res.message),
    }
