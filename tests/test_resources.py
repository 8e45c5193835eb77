"""The allocation's resource estimate (``allocator.resources``): its counts against a real
allocation, and the guard's one-line refusal.  ``scripts/bench_memory.py`` checks the memory
against measured peak RSS on larger fields."""

import math

import pytest

from allocator import AllocationConfig, AnnealSettings, InputError, run_allocation
from allocator.pipeline import estimate_resources
from allocator.resources import MAX_FIELD_DEG, available_memory_gb, check_memory


@pytest.mark.parametrize("geometry", ["desi-echidna", "desi-thetaphi"])
def test_estimated_counts_are_within_2x_of_the_real_ones(geometry):
    cfg = AllocationConfig(geometry=geometry, catalog="poisson", field_deg=0.5, passes=2, seed=1,
                           anneal=AnnealSettings(trials_per_sp=1e3))  # fmt: skip
    run = run_allocation(cfg)
    est = estimate_resources(cfg)
    assert est == run.resources  # the same estimate the driver checked
    assert est.spines == run.homes.n_spines and est.targets == run.catalog.n_targets
    # counts to within -20% / +100% (the pair count's kappa is measured on larger fields; the
    # memory, which adds the interpreter's share, is checked against peak RSS by the benchmark)
    assert 0.8 <= est.candidates / run.candidates.n <= 2.0
    assert 0.8 <= est.conflict_pairs / run.conflicts.a.size <= 2.0
    assert est.trials == pytest.approx(1e3 * run.homes.n_spines * 2)


def test_memory_grows_with_density():
    sparse = estimate_resources(AllocationConfig(field_deg=0.3, passes=2), n_targets=100)
    dense = estimate_resources(AllocationConfig(field_deg=0.3, passes=2), n_targets=10_000)
    assert dense.memory_gb > sparse.memory_gb
    assert dense.conflict_pairs / sparse.conflict_pairs == pytest.approx(100**2)


def test_the_guard_is_one_line_naming_the_limit():
    est = estimate_resources(AllocationConfig(field_deg=0.3, passes=2), n_targets=10**6)
    with pytest.raises(InputError) as exc:
        check_memory(est, 1.0)
    text = str(exc.value)
    assert "\n" not in text and "above max_memory_gb (1 GiB)" in text and "conflict pairs" in text
    check_memory(est, 1e9)  # a raised limit lets it through
    assert 0 < available_memory_gb() < math.inf


@pytest.mark.parametrize("field", [0.0, -1.0, MAX_FIELD_DEG * 1.01, 1e9, float("nan")])
def test_the_field_limit_holds_for_every_entry_point(field):
    with pytest.raises(InputError, match="field_deg must be"):
        AllocationConfig(field_deg=field)
