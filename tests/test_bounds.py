import numpy as np
import pytest

from allocator.bounds import exact_optimum, lp_bound, max_flow_bound
from allocator.candidates import Candidates
from allocator.conflicts import Conflicts


def _tiny():
    """Two spines, one pass, two targets: f0 -> T0 | T1, f1 -> T0; (f0 -> T1) and (f1 -> T0)
    conflict. Max-flow ignores the conflict (2), the LP halves it (1.5), the optimum is 1."""
    cands = Candidates(
        pass_index=np.zeros(3, np.int16),
        spine=np.array([0, 0, 1], np.int32),
        target=np.array([0, 1, 0], np.int32),
        tilt=np.zeros(3),
        weight=np.ones(3),
        fibre_ptr=np.array([0, 2, 3]),
        n_spines=2,
        n_passes=1,
    )
    a, b = np.array([1]), np.array([2])
    n_nodes = 3 + 2
    ptr = np.zeros(n_nodes + 1, np.int64)
    ptr[2:] = 1
    ptr[3:] = 2
    idx = np.array([2, 1], np.int32)
    conf = Conflicts(ptr, idx, a, b, 0, 1, None, 0.6)
    return cands, conf, np.ones(2, np.int32)


def test_tiny_case_known_answers():
    cands, conf, numobs = _tiny()
    assert max_flow_bound(cands, numobs) == 2
    assert lp_bound(cands, conf, numobs)["observations"] == pytest.approx(1.5)
    ex = exact_optimum(cands, conf, numobs)
    assert ex["optimal"] and ex["observations"] == 1


def test_bounds_bracket_the_annealing(small_run):
    run = small_run
    made = run.yields["total"]["observations_made"]
    b = run.bounds
    assert b["max_flow"]["observations"] >= made
    assert "lp" in b and b["lp"]["observations"] >= made - 1e-6
    ex = exact_optimum(run.candidates, run.conflicts, run.catalog.numobs, time_limit_s=120)
    assert ex["optimal"]
    assert made <= ex["observations"] <= b["lp"]["observations"] + 1e-6
    assert ex["observations"] <= b["max_flow"]["observations"]
    # the MILP's allocation obeys every constraint
    x = ex["x"]
    on = np.zeros(run.conflicts.n_nodes, bool)
    on[np.flatnonzero(x)] = True
    fib = run.candidates.fibre[x]
    assert np.unique(fib).size == fib.size
    parked = np.setdiff1d(np.arange(run.homes.n_spines * run.homes.n_passes), fib)
    on[run.candidates.n + parked] = True
    assert not np.any(on[run.conflicts.a] & on[run.conflicts.b])
    assert np.all(
        np.bincount(run.candidates.target[x], minlength=run.catalog.n_targets) <= run.catalog.numobs
    )


def test_reassign_annealing_within_one_percent_of_the_optimum():
    """The issue's promise on small fields, with direct reassignment (footnote 2)."""
    from allocator import AllocationConfig, AnnealSettings, run_allocation

    for seed in (7, 8):
        run = run_allocation(
            AllocationConfig(
                geometry="desi-echidna",
                catalog="poisson",
                field_deg=0.35,
                passes=3,
                seed=seed,
                anneal=AnnealSettings(trials_per_sp=1e5, reassign=True),
                exact=True,
            )
        )
        ex = run.bounds["exact"]
        assert ex["optimal"]
        assert ex["gap_relative_pct"] <= 1.0


def test_class_and_type_bounds_hold_each_group():
    """Each class's and spine type's own max-flow bound is at least what it got, at most what it
    wanted, and the groups' bounds add up to at least the joint one (competition only lowers)."""
    from allocator import AllocationConfig, AnnealSettings, run_allocation

    for geometry, catalog in (("desi-echidna", "desi-mock"), ("4most-echidna", "4most-high")):
        run = run_allocation(
            AllocationConfig(
                geometry=geometry,
                catalog=catalog,
                field_deg=0.4,
                passes=5 if geometry == "desi-echidna" else 6,
                seed=2,
                anneal=AnnealSettings(trials_per_sp=2e3),
            )
        )
        b, y = run.bounds, run.yields
        for kind in ("by_class", "by_spine_type"):
            assert set(b[kind]) == set(y[kind])
            total = 0
            for name, g in b[kind].items():
                made = y[kind][name]["observations_made"]
                wanted = y[kind][name]["observations_desired"]
                assert made <= g["max_flow_observations"] <= wanted
                total += g["max_flow_observations"]
            assert total >= b["max_flow"]["observations"]
