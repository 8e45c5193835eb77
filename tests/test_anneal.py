"""The annealing kernel against its pure-Python twin, and allocation invariants on random fields."""

import dataclasses

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.spatial import cKDTree

from allocator import (
    AnnealSettings,
    MeritModel,
    build_candidates,
    build_conflicts,
    build_homes,
    load_positioner,
    poisson_catalog,
)
from allocator._anneal_reference import anneal_reference
from allocator.anneal import anneal, make_problem, rng_state
from allocator.envelopes import envelopes_conflict


def _problem(
    geometry, field_deg, passes, seed, numobs_max=1, n_disabled=0, priority=False, merit=None
):
    pos = load_positioner(geometry)
    rng = np.random.default_rng(seed)
    # the smallest field drawn (0.12 deg) holds 7 spines in every preset
    disabled = rng.choice(7, size=n_disabled, replace=False) if n_disabled else []
    homes = build_homes(pos, field_deg, passes, rng, disabled=disabled)
    cat = poisson_catalog(homes, rng)
    numobs = rng.integers(1, numobs_max + 1, cat.n_targets).astype(np.int32)
    prio = rng.choice([1.0, 2.0, 3.0], cat.n_targets) if priority else cat.priority
    cat = dataclasses.replace(cat, numobs=numobs, priority=prio)
    merit = merit or MeritModel()
    cands = build_candidates(pos, homes, cat, merit)
    conf = build_conflicts(pos, homes, cat, cands, pos.min_separation_mm(), pos.move_error_fraction)
    return (
        pos,
        homes,
        cat,
        cands,
        conf,
        make_problem(cands, conf, cat.numobs, homes.disabled, merit),
    )


def _reference(prob, settings, seed):
    n_total = int(round(settings.trials * prob.active.size))
    beta0 = 1.0 / (1000.0 * prob.active.size)
    return anneal_reference(
        n_total,
        beta0,
        settings.final_beta,
        settings.reassigns,
        prob.active.tolist(),
        prob.fibre_ptr.tolist(),
        prob.cand_target.tolist(),
        prob.cand_weight.tolist(),
        prob.numobs.tolist(),
        prob.conf_ptr.tolist(),
        prob.conf_idx.tolist(),
        prob.reobs.tolist(),
        rng_state(seed),
        cand_pick=prob.cand_pick.tolist(),
    )


def test_kernel_equals_reference_plain_and_reassign():
    *_, prob = _problem("desi-echidna", 0.2, 2, seed=4, numobs_max=2, n_disabled=2, priority=True)
    for reassign in (False, True):
        s = AnnealSettings(trials_per_sp=400, reassign=reassign, moves="paper")
        res = anneal(prob, s, seed=11)
        choice, nobs, counts = _reference(prob, s, seed=11)
        assert res.choice.tolist() == choice
        assert res.nobs.tolist() == nobs
        assert [
            res.counts["assignments"],
            res.counts["deassignments"],
            res.counts["reassignments"],
        ] == counts
        assert sum(counts) > 1000  # the comparison exercised the schedule, not an empty run


def test_kernel_equals_reference_with_tilt_weights_in_both_readings():
    for reading in ("dwell", "greedy"):
        merit = MeritModel(tilt_weight="quadratic", tilt_reading=reading)
        *_, cands, _, prob = _problem("desi-echidna", 0.2, 2, seed=6, merit=merit)
        same = np.array_equal(prob.cand_pick, prob.cand_weight)
        assert same == (reading == "greedy")
        s = AnnealSettings(trials_per_sp=400, moves="paper")
        res = anneal(prob, s, seed=3)
        choice, nobs, _ = _reference(prob, s, seed=3)
        assert res.choice.tolist() == choice and res.nobs.tolist() == nobs


def test_tilt_readings_order_the_tilts_as_measured():
    """'greedy' always takes the least tilted target; 'dwell' keeps the area factor 2t, so its
    tilts lie between greedy's and no weight's (scripts/reproduce_tilt.py measures the field)."""
    rms = {}
    for weight, reading in (("none", "dwell"), ("quadratic", "dwell"), ("quadratic", "greedy")):
        merit = MeritModel(tilt_weight=weight, tilt_reading=reading)
        *_, cands, _, prob = _problem("desi-echidna", 0.5, 3, seed=8, merit=merit)
        res = anneal(prob, AnnealSettings(trials_per_sp=5000, moves="paper"), seed=1)
        tilt = cands.tilt[res.assigned(cands.n)]
        rms[weight, reading] = float(np.sqrt(np.mean(tilt**2)))
    assert rms["quadratic", "greedy"] + 0.03 < rms["quadratic", "dwell"]
    assert rms["quadratic", "dwell"] + 0.03 < rms["none", "dwell"]


def test_same_seed_same_result_other_seed_other_result():
    *_, prob = _problem("desi-echidna", 0.25, 2, seed=5)
    s = AnnealSettings(trials_per_sp=2000, moves="paper")
    a, b, c = anneal(prob, s, 1), anneal(prob, s, 1), anneal(prob, s, 2)
    assert np.array_equal(a.choice, b.choice)
    assert not np.array_equal(a.choice, c.choice)


def check_invariants(pos, homes, cat, cands, conf, res):
    n = cands.n
    chosen = res.choice[res.choice < n]
    fib = cands.fibre[chosen]
    # a fibre (spine, pass) chose its own candidate, so no spine is used twice in a pass
    assert np.array_equal(np.sort(fib), np.flatnonzero(res.choice < n))
    p, s, t = cands.pass_index[chosen], cands.spine[chosen], cands.target[chosen]
    assert not np.any(homes.disabled[s])
    # observations counted right and never beyond NUMOBS; one fibre per target and pass
    assert np.array_equal(np.bincount(t, minlength=cat.n_targets), res.nobs)
    assert np.all(res.nobs <= cat.numobs)
    key = p.astype(np.int64) * cat.n_targets + t
    assert np.unique(key).size == key.size
    # every target within patrol of its dithered home
    d = np.linalg.norm(cat.xy_mm[t] - homes.home_xy_mm[p, s], axis=1)
    assert np.all(d <= pos.patrol_radius_mm + 1e-9)
    # no chosen conflicting pair, no chosen candidate against a parked spine
    on = np.zeros(conf.n_nodes, bool)
    on[res.choice] = True
    assert not np.any(on[conf.a] & on[conf.b])
    # independent of the conflict index: the minimum separation, pass by pass
    for k in range(homes.n_passes):
        xy = cat.xy_mm[t[p == k]]
        if len(xy) > 1:
            close = cKDTree(xy).query_pairs(np.nextafter(conf.min_separation_mm, 0))
            assert not close
    # and the envelopes of chosen neighbours, recomputed pair by pair
    if pos.is_spine:
        clearance = conf.envelope.clearance_mm
        for k in range(homes.n_passes):
            target_of = {
                int(sp): cat.xy_mm[tt] for sp, tt in zip(s[p == k], t[p == k], strict=True)
            }
            pairs = cKDTree(homes.base_xy_mm).query_pairs(2.2 * pos.patrol_radius_mm + 2)
            for i, j in pairs:
                if homes.disabled[i] and homes.disabled[j]:
                    continue
                ti, tj = target_of.get(i), target_of.get(j)
                if ti is None and tj is None:
                    continue
                assert not envelopes_conflict(
                    homes.home_xy_mm[k, i],
                    ti,
                    homes.home_xy_mm[k, j],
                    tj,
                    pos.move_error_fraction,
                    clearance,
                )


@settings(
    max_examples=25, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow]
)
@given(
    geometry=st.sampled_from(["desi-echidna", "desi-thetaphi", "4most-echidna", "despec-mohawk"]),
    field=st.floats(0.12, 0.3),
    passes=st.integers(1, 3),
    seed=st.integers(0, 10_000),
    numobs_max=st.integers(1, 3),
    n_disabled=st.integers(0, 3),
    reassign=st.booleans(),
)
def test_allocation_invariants(geometry, field, passes, seed, numobs_max, n_disabled, reassign):
    pos, homes, cat, cands, conf, prob = _problem(
        geometry, field, passes, seed, numobs_max, n_disabled, priority=True
    )
    res = anneal(prob, AnnealSettings(trials_per_sp=300, reassign=reassign, moves="paper"), seed)
    check_invariants(pos, homes, cat, cands, conf, res)


def test_invariant_check_can_fail():
    """Forcing two conflicting candidates on must trip the invariant check."""
    pos, homes, cat, cands, conf, prob = _problem("desi-echidna", 0.25, 1, seed=9)
    res = anneal(prob, AnnealSettings(trials_per_sp=500, moves="paper"), 9)
    check_invariants(pos, homes, cat, cands, conf, res)
    real = conf.b < cands.n
    a, b = conf.a[real][0], conf.b[real][0]
    res.choice[cands.fibre[a]] = a
    res.choice[cands.fibre[b]] = b
    res.nobs[:] = np.bincount(
        cands.target[res.choice[res.choice < cands.n]], minlength=cat.n_targets
    )
    try:
        check_invariants(pos, homes, cat, cands, conf, res)
    except AssertionError:
        return
    raise AssertionError("a conflicting pair passed the invariant check")


def test_dwell_reading_gives_the_papers_tilt_distribution():
    """(1 - t^2) weights, 'dwell': rms tilt near the paper's 0.577 and n(t) near 4t(1 - t^2)
    (the full 3 x 3 deg field: 0.560, scripts/reproduce_tilt.py)."""
    from echidna_sim.optics.tilt_stats import cubic_fit

    merit = MeritModel(tilt_weight="quadratic", tilt_reading="dwell")
    *_, cands, _, prob = _problem("desi-echidna", 0.7, 5, seed=2, merit=merit)
    res = anneal(prob, AnnealSettings(trials_per_sp=2e4, moves="paper"), seed=2)
    tilt = cands.tilt[res.assigned(cands.n)]
    assert abs(float(np.sqrt(np.mean(tilt**2))) - 0.577) < 0.03
    fit = cubic_fit(tilt)
    assert abs(fit["k_fit"] - 1.0) < 0.35
