"""The bounds section of an allocation's summary: how far its yield and merit can be from the
optimum (max-flow, the LP, the Lagrangian block bound, and with ``exact`` the MILP optima)."""

from __future__ import annotations

import math
import time

import numpy as np

from .bounds import (
    exact_optimum,
    group_max_flow_bound,
    lagrangian_bound,
    lexicographic_optimum,
    lp_bound,
    max_flow_bound,
)
from .objective import allocation_merit, merit_milp, solve_merit_milp
from .priority import priority_levels

__all__ = ["LP_MAX_CANDIDATES", "run_bounds"]

LP_MAX_CANDIDATES = 50_000  # beyond this the LP bound is computed only when asked (--exact)


def run_bounds(cfg, cands, conf, cat, yields, homes, pitch_mm, result) -> dict:
    """Every bound of the allocation ``result`` (the summary's ``bounds``)."""
    type_names = homes.type_names
    desired = yields["total"]["observations_desired"]
    made = yields["total"]["observations_made"]

    def pct(obs):
        return 100.0 * obs / desired if desired else float("nan")

    # candidates permanently blocked by a disabled (never moving) spine cannot be taken
    counts = np.diff(cands.fibre_ptr)
    parked = conf.b >= cands.n
    dead = conf.a[parked][counts[conf.b[parked] - cands.n] == 0]
    allowed = np.ones(cands.n, bool)
    allowed[dead] = False
    flow = max_flow_bound(cands, cat.numobs, allowed)
    out = {"max_flow": {"observations": flow, "target_yield_pct": pct(flow)}}
    # each class (and spine type) alone, with every fibre it can reach: its own upper bound
    for key, labels in (("by_class", cat.cls), ("by_spine_type", None)):
        groups = {}
        names = np.unique(labels) if labels is not None else range(len(type_names))
        for g in names:
            member = labels == g if labels is not None else cat.target_type == g
            want = int(cat.numobs[member].sum())
            if member.all():  # the group is the whole catalogue: its bound is the total's
                obs = flow
            else:
                obs = group_max_flow_bound(cands, cat.numobs, member, allowed)
            name = str(g) if labels is not None else type_names[g]
            groups[name] = {
                "max_flow_observations": obs,
                "max_flow_target_yield_pct": 100.0 * obs / want if want else float("nan"),
            }
        out[key] = groups
    want_lp = cfg.lp if cfg.lp is not None else (cfg.exact or cands.n <= LP_MAX_CANDIDATES)
    if want_lp:
        lp = lp_bound(cands, conf, cat.numobs)
        lp["target_yield_pct"] = pct(lp["observations"])
        out["lp"] = lp
    best = min([flow] + ([out["lp"]["observations"]] if "lp" in out else []))
    out["upper_bound_target_yield_pct"] = pct(best)
    out["certified"] = _certified(
        cands, conf, cat, homes, pitch_mm, result, allowed, made, best, cfg.merit
    )
    out["certified"]["target_yield_pct"] = pct(out["certified"]["observations"])
    if cfg.exact:
        ex = exact_optimum(cands, conf, cat.numobs, cfg.exact_time_limit_s)
        ex.pop("x")
        ex["target_yield_pct"] = pct(ex["observations"])
        ex["gap_pct"] = pct(ex["observations"] - made)
        ex["gap_relative_pct"] = (
            100.0 * (ex["observations"] - made) / ex["observations"] if ex["observations"] else 0.0
        )
        out["exact"] = ex
        out["exact_merit"] = _exact_merit(cfg, cands, conf, cat, homes, result)
        if cfg.priority == "strict":
            values, level = priority_levels(cat.priority)
            lex = lexicographic_optimum(cands, conf, cat.numobs, level, cfg.exact_time_limit_s)
            lex["priority"] = [float(v) for v in values]
            out["exact_by_priority"] = lex
    return out


def _exact_merit(cfg, cands, conf, cat, homes, result) -> dict:
    """The merit optimum by MILP (``objective.merit_milp`` with every fibre free): the objective
    the annealing and the polish maximise, with the allocation's gap to it."""
    t0 = time.perf_counter()
    reobs = cfg.merit.reobs_table(int(cat.numobs.max()) if cat.n_targets else 1)
    free = ~np.tile(homes.disabled, cands.n_passes)
    parked = cands.n + np.arange(free.size)
    sol = solve_merit_milp(
        merit_milp(cands, conf, cat.numobs, reobs, free, parked), cfg.exact_time_limit_s
    )
    merit = allocation_merit(cands, cat.numobs, reobs, result.assigned(cands.n))
    best = sol["merit"]
    return {
        "merit": best,
        "dual_bound": sol["dual_bound"],
        "optimal": sol["optimal"],
        "status": sol["status"],
        "allocation_merit": merit,
        "gap_relative_pct": 100.0 * (best - merit) / best if best else 0.0,
        "seconds": time.perf_counter() - t0,
    }


def _certified(cands, conf, cat, homes, pitch_mm, result, allowed, made, best,
               merit_model) -> dict:  # fmt: skip
    """The certified bounds printed beside the yield: on the observations, the least of
    max-flow, the LP (when computed) and the Lagrangian block bound; on the merit, the
    Lagrangian block bound with the merit's weights (``bounds.lagrangian_bound``)."""
    chosen = result.assigned(cands.n)
    reobs = merit_model.reobs_table(int(cat.numobs.max()) if cat.n_targets else 1)
    merit = allocation_merit(cands, cat.numobs, reobs, chosen)
    args = (cands, conf, cat.numobs)
    geo = (allowed, homes.disabled, homes.base_xy_mm, pitch_mm)
    obs = lagrangian_bound(*args, np.ones(cands.n), *geo, float(made))
    mer = lagrangian_bound(*args, cands.weight, *geo, merit)
    # an integer count is at most the floor of a bound; rounding must not put a bound below a
    # value found (which would be a bug, not rounding)
    bound = float(math.floor(min(float(best), obs["bound"]) + 1e-6))
    mer_bound = mer["bound"]
    if bound < made or mer_bound < merit - 1e-9 * max(1.0, abs(merit)):
        raise RuntimeError(f"a bound ({bound}, merit {mer_bound}) below the allocation found "
                           f"({made}, merit {merit})")  # fmt: skip
    mer_bound = max(mer_bound, merit)
    mer["bound"] = mer_bound
    return {
        "observations": bound,
        "within_pct": 100.0 * (bound - made) / bound if bound > 0 else 0.0,
        "source": "lagrangian" if obs["bound"] < best else "max-flow/LP",
        "lagrangian_observations": obs,
        "merit": merit,
        "merit_bound": mer_bound,
        "merit_within_pct": 100.0 * (mer_bound - merit) / mer_bound if mer_bound else 0.0,
        "lagrangian_merit": mer,
    }
