"""The search after the schedule (ejection chains, the window polish), the one merit, and the
certified bound: validity, determinism, agreement with exact solves on tiny fields."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from astropy.table import Table

from allocator import AllocationConfig, AnnealSettings, MeritModel, anneal, run_allocation
from allocator._chain_kernel import find_chains
from allocator.anneal import make_problem
from allocator.bounds import exact_optimum, lagrangian_bound, lp_bound, max_flow_bound
from allocator.objective import allocation_merit, merit_milp, solve_merit_milp, state_counts
from allocator.polish import PolishSettings, ejection_chains, polish


def _run(moves="chains", seed=1, field=0.3, passes=3, tilt="none", workers=1, **kw):
    cfg = AllocationConfig(field_deg=field, passes=passes, seed=seed, lp=False,
                           anneal=AnnealSettings(moves=moves), merit=MeritModel(tilt_weight=tilt),
                           **kw)  # fmt: skip
    return run_allocation(cfg, workers=workers)


def _valid(run_or_parts, choice):
    cands, conf, numobs = run_or_parts
    blocked, nobs = state_counts(cands, conf, choice, numobs.size)
    assert np.all(blocked[choice] == 0), "a chosen node conflicts with another chosen node"
    assert np.all(nobs <= numobs)
    fib = np.arange(choice.size)
    real = choice < cands.n
    assert np.array_equal(cands.fibre[choice[real]], fib[real]), "a fibre holds another's node"


def _reobs(run):
    return run.config.merit.reobs_table(int(run.catalog.numobs.max()))


def _merit(run):
    return allocation_merit(run.candidates, run.catalog.numobs, _reobs(run), run.chosen)


def _optimum(run):
    c = run.candidates
    free = ~np.tile(run.homes.disabled, c.n_passes)
    prob = merit_milp(
        c, run.conflicts, run.catalog.numobs, _reobs(run), free, c.n + np.arange(free.size)
    )
    sol = solve_merit_milp(prob, 120.0)
    assert sol["optimal"]
    return sol


@pytest.mark.parametrize("tilt", ["none", "quadratic"])
def test_default_is_valid_and_near_the_merit_optimum(tilt):
    run = _run(tilt=tilt)
    _valid((run.candidates, run.conflicts, run.catalog.numobs), run.result.choice)
    best = _optimum(run)["merit"]
    got = _merit(run)
    assert got <= best + 1e-9
    assert (best - got) / best < 0.008  # the benchmark's worst case (median goal 0.3%)
    paper = _merit(_run(moves="paper", tilt=tilt))
    assert got >= paper - 1e-9


def test_stages_never_lower_the_merit_and_are_recorded():
    run = _run(tilt="quadratic", seed=2)
    stages = run.result.search["stages"]
    merits = [s["merit"] for s in stages.values()]
    assert all(b >= a - 1e-9 for a, b in zip(merits, merits[1:], strict=False))
    assert abs(merits[-1] - _merit(run)) < 1e-9
    assert stages["polish"]["time_cap_hits"] == 0


def test_paper_moves_are_the_annealing_alone_byte_for_byte():
    run = _run(moves="paper", seed=3)
    prob = make_problem(run.candidates, run.conflicts, run.catalog.numobs, run.homes.disabled,
                        run.config.merit)  # fmt: skip
    ref = anneal(prob, AnnealSettings(moves="paper"), 3)
    assert np.array_equal(ref.choice, run.result.choice)
    assert run.result.search is None
    assert run.config.anneal.trials == 1e5


def test_same_seed_same_allocation_for_any_number_of_workers():
    a = _run(tilt="quadratic", seed=4, workers=1)
    b = _run(tilt="quadratic", seed=4, workers=2)
    assert np.array_equal(a.result.choice, b.result.choice)
    assert np.array_equal(a.conflicts.idx, b.conflicts.idx)


def test_polish_batches_do_not_depend_on_the_workers():
    run = _run(moves="reassign", tilt="quadratic", seed=5)
    c = run.candidates
    reobs = _reobs(run)
    dis = np.tile(run.homes.disabled, c.n_passes)
    out = [
        polish(c, run.conflicts, run.catalog.numobs, reobs, dis, run.homes.base_xy_mm,
               run.positioner.pitch_mm, run.result.choice, PolishSettings(polish_rounds=2), 7, w)
        for w in (1, 2)
    ]  # fmt: skip
    assert np.array_equal(out[0].choice, out[1].choice)
    assert out[0].merit_after >= out[0].merit_before
    _valid((c, run.conflicts, run.catalog.numobs), out[0].choice)


def test_chain_kernel_equals_its_python_reference():
    run = _run(moves="paper", seed=6, field=0.25, passes=2)
    c, conf, num = run.candidates, run.conflicts, run.catalog.numobs
    reobs = _reobs(run)
    movable = ~np.tile(run.homes.disabled, c.n_passes) & (np.diff(c.fibre_ptr) > 0)
    order = np.argsort(c.target, kind="stable").astype(np.int64)
    ptr = np.concatenate([[0], np.cumsum(np.bincount(c.target, minlength=num.size))]).astype(
        np.int64
    )
    results = []
    for fn in (find_chains, find_chains.py_func):
        choice = run.result.choice.copy()
        blocked, nobs = state_counts(c, conf, choice, num.size)
        real = choice[choice < c.n]
        wsum = np.bincount(c.target[real], weights=c.weight[real], minlength=num.size)
        short = np.flatnonzero(nobs < num)
        out = fn(short, 12, 5000, ptr, order, c.fibre, c.target, c.weight, num.astype(np.int64),
                 reobs, movable, conf.ptr, conf.idx, choice, blocked, nobs, wsum,
                 np.full(choice.size, -1, np.int64))  # fmt: skip
        results.append((tuple(int(x) for x in out), choice))
    assert results[0][0] == results[1][0]
    assert np.array_equal(results[0][1], results[1][1])
    assert results[0][0][0] > 0  # the paper's annealing leaves chains to find
    _valid((c, conf, num), results[0][1])


def _multi_obs_run(seed, moves, trials, field_deg=0.3, passes=5, n=400):
    """A catalogue file's targets wanting 1 to 4 observations (no survey strategy)."""
    rng = np.random.default_rng(seed)
    half = 0.5 * field_deg * 3600 * 0.0722222
    table = Table({"TARGETID": np.arange(1, n + 1), "X_MM": rng.uniform(-half, half, n),
                   "Y_MM": rng.uniform(-half, half, n), "PRIORITY": rng.choice([1.0, 2.0], n),
                   "NUMOBS": rng.integers(1, 5, n)})  # fmt: skip
    cfg = AllocationConfig(
        catalog="<table>",
        field_deg=field_deg,
        passes=passes,
        seed=seed,
        lp=False,
        anneal=AnnealSettings(moves=moves, trials_per_sp=trials),
    )
    return run_allocation(cfg, catalog_table=table)


def test_chains_add_observations_and_stay_valid_with_several_observations_per_target():
    run = _multi_obs_run(2, "paper", 200)
    c, conf, num = run.candidates, run.conflicts, run.catalog.numobs
    reobs = _reobs(run)
    movable = ~np.tile(run.homes.disabled, c.n_passes) & (np.diff(c.fibre_ptr) > 0)
    before = allocation_merit(c, num, reobs, run.chosen)
    choice, info = ejection_chains(c, conf, num, reobs, movable, run.result.choice, 1, 40, 10**5, 5)
    _valid((c, conf, num), choice)
    assert allocation_merit(c, num, reobs, choice[choice < c.n]) >= before


def test_merit_milp_starts_at_the_allocation_and_linearises_reobservations_exactly():
    run = _multi_obs_run(3, "chains", 300, field_deg=0.12, passes=2, n=30)
    c, num = run.candidates, run.catalog.numobs
    assert num.max() > 1
    reobs = _reobs(run)
    free = ~np.tile(run.homes.disabled, c.n_passes)
    prob = merit_milp(c, run.conflicts, num, reobs, free, run.result.choice)
    y = prob.start(run.chosen)
    assert np.all(prob.a @ y <= prob.hi + 1e-9) and np.all(prob.a @ y >= prob.lo - 1e-9)
    assert prob.objective(y) == pytest.approx(allocation_merit(c, num, reobs, run.chosen))
    sol = solve_merit_milp(prob, 120.0)
    assert sol["optimal"]
    x = prob.cands_free[sol["y"][: prob.n_x] > 0.5]
    assert sol["merit"] == pytest.approx(allocation_merit(c, num, reobs, x))
    assert sol["merit"] >= prob.objective(y) - 1e-9


def test_window_milp_holds_the_rest():
    run = _run(moves="paper", seed=8)
    c = run.candidates
    n_f = c.n_spines * c.n_passes
    free = np.zeros(n_f, bool)
    free[: n_f // 4] = True
    prob = merit_milp(c, run.conflicts, run.catalog.numobs, _reobs(run), free, run.result.choice)
    sol = solve_merit_milp(prob, 60.0)
    new = run.result.choice.copy()
    new[free] = c.n + np.flatnonzero(free)
    x = prob.cands_free[sol["y"][: prob.n_x] > 0.5]
    new[c.fibre[x]] = x
    _valid((c, run.conflicts, run.catalog.numobs), new)


def test_certified_bound_is_at_least_every_optimum():
    for seed in (1, 2):
        run = _run(seed=seed, tilt="quadratic", exact=True)
        b = run.bounds
        assert b["certified"]["observations"] >= b["exact"]["observations"]
        assert b["certified"]["merit_bound"] >= b["exact_merit"]["merit"] - 1e-9
        assert b["certified"]["observations"] <= b["max_flow"]["observations"]


def _clustered_table(rng, n_clumps=30, per=4, half_mm=60.0, spread_mm=0.15):
    centres = rng.uniform(-half_mm, half_mm, (n_clumps, 2))
    xy = np.repeat(centres, per, 0) + rng.normal(0, spread_mm, (n_clumps * per, 2))
    n = xy.shape[0]
    return Table({"TARGETID": np.arange(1, n + 1), "X_MM": xy[:, 0], "Y_MM": xy[:, 1],
                  "PRIORITY": np.ones(n), "NUMOBS": np.ones(n, int)})  # fmt: skip


def test_certified_bound_beats_max_flow_and_the_lp_where_conflicts_bind():
    table = _clustered_table(np.random.default_rng(0))
    cfg = AllocationConfig(catalog="<table>", field_deg=0.5, passes=1, seed=1, lp=True,
                           exact=True)  # fmt: skip
    run = run_allocation(cfg, catalog_table=table)
    b = run.bounds
    c, conf, num = run.candidates, run.conflicts, run.catalog.numobs
    flow = max_flow_bound(c, num)
    lp = lp_bound(c, conf, num)["observations"]
    lag = lagrangian_bound(c, conf, num, np.ones(c.n), np.ones(c.n, bool), run.homes.disabled,
                           run.homes.base_xy_mm, run.positioner.pitch_mm,
                           float(run.yields["total"]["observations_made"]))["bound"]  # fmt: skip
    opt = exact_optimum(c, conf, num)["observations"]
    assert opt <= lag + 1e-9
    assert lag < flow and lag < lp
    assert b["certified"]["observations"] <= np.floor(lag + 1e-6)
    assert b["certified"]["source"] == "lagrangian"


def test_lagrangian_bound_with_merit_weights_is_at_least_the_merit_optimum():
    run = _run(seed=9, tilt="quadratic")
    c = run.candidates
    best = _optimum(run)["merit"]
    lag = lagrangian_bound(c, run.conflicts, run.catalog.numobs, c.weight, np.ones(c.n, bool),
                           run.homes.disabled, run.homes.base_xy_mm, run.positioner.pitch_mm,
                           _merit(run))["bound"]  # fmt: skip
    assert lag >= best - 1e-9


def test_bad_polish_settings_are_one_line_errors():
    from allocator.params import ParameterError

    with pytest.raises(ParameterError, match="polish_rounds"):
        PolishSettings(polish_rounds=-1)
    with pytest.raises(ParameterError, match="moves"):
        AnnealSettings(moves="best")
    assert dataclasses.replace(AnnealSettings(), moves="paper").trials == 1e5


def test_window_polish_on_dask_equals_local_threads():
    from dask.distributed import LocalCluster

    from echidna_sim.pipeline.dask_windows import WindowRunner

    cfg = AllocationConfig(field_deg=0.25, passes=2, seed=10, lp=False,
                           merit=MeritModel(tilt_weight="quadratic"))  # fmt: skip
    local = run_allocation(cfg, workers=2)
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=False,
                      dashboard_address=":0") as cluster:  # fmt: skip
        runner = WindowRunner(cluster.scheduler_address)
        try:
            remote = run_allocation(cfg, workers=1, window_runner=runner)
        finally:
            runner.close()
    assert remote.result.search["stages"]["polish"]["windows"] > 0
    assert np.array_equal(local.result.choice, remote.result.choice)
