"""The strict priority rule: level by level, a higher PRIORITY always wins; checked against the
MILP on small fields, and run from the command line on a DESI-style target file."""

import json

import numpy as np
import pytest
from astropy.table import Table

from allocator import AllocationConfig, AnnealSettings, run_allocation
from allocator.bounds import level_optimum_given, lexicographic_optimum
from allocator.priority import priority_levels

RA0, DEC0 = 150.0, 2.0


def desi_style(n=260, seed=0, half_deg=0.13, numobs_more=(0, 1)):
    """A target file as DESI writes them: TARGETID ~4e16, RA/DEC, PRIORITY 3000/3200/3400,
    SUBPRIORITY, NUMOBS_INIT, NUMOBS_MORE, DESI_TARGET, OBSCONDITIONS."""
    rng = np.random.default_rng(seed)
    return Table(
        {
            "TARGETID": (39627745724400000 + np.arange(n)).astype(np.int64),
            "RA": RA0 + rng.uniform(-half_deg, half_deg, n) / np.cos(np.radians(DEC0)),
            "DEC": DEC0 + rng.uniform(-half_deg, half_deg, n),
            "PRIORITY": rng.choice([3000, 3200, 3400], n).astype(np.int64),
            "SUBPRIORITY": rng.uniform(0, 1, n),
            "NUMOBS_INIT": np.ones(n, np.int64),
            "NUMOBS_MORE": rng.integers(numobs_more[0], numobs_more[1] + 1, n),
            "DESI_TARGET": rng.integers(1, 2**40, n),
            "OBSCONDITIONS": rng.integers(1, 8, n),
        }
    )


def _strict(table, seed=0, trials=20000, geometry="desi-echidna"):
    cfg = AllocationConfig(geometry=geometry, catalog="<table>", field_deg=0.3, passes=2,
                           seed=seed, anneal=AnnealSettings(trials_per_sp=trials),
                           priority="strict", ra_cen_deg=RA0, dec_cen_deg=DEC0,
                           lp=False)  # fmt: skip
    return run_allocation(cfg, catalog_table=table)


def _counts(run, level):
    made = np.minimum(run.result.nobs, run.catalog.numobs)
    return [int(made[level == k].sum()) for k in range(level.max() + 1)]


def _optimum_given_above(run, level, k):
    """The most observations of level k with the run's own assignments of the levels above it
    kept (the level-by-level optimum that the annealer's level k faces)."""
    return level_optimum_given(run.candidates, run.conflicts, run.catalog.numobs, level, k,
                               run.chosen)  # fmt: skip


def test_each_level_reaches_its_level_by_level_optimum():
    run = _strict(desi_style())
    values, level = priority_levels(run.catalog.priority)
    assert values.tolist() == [3400.0, 3200.0, 3000.0]
    got = _counts(run, level)
    lex = lexicographic_optimum(run.candidates, run.conflicts, run.catalog.numobs, level)
    assert lex["optimal"]
    # the highest PRIORITY gets the most any allocation can give it
    assert got[0] == lex["observations_by_level"][0]
    for k in range(len(got)):  # each level: the optimum given the levels above it
        assert got[k] == _optimum_given_above(run, level, k), k
    # and never more than the unconditional level-by-level optimum allows
    assert got <= lex["observations_by_level"]  # lexicographically


def test_no_lower_priority_target_displaces_an_available_higher_one():
    run = _strict(desi_style(seed=3, numobs_more=(0, 2)), seed=3, trials=3000)
    c, conf = run.candidates, run.conflicts
    _, level = priority_levels(run.catalog.priority)
    n_c, n_f = c.n, c.n_spines * c.n_passes
    node = np.arange(n_c, n_c + n_f)
    node[c.fibre[run.chosen]] = run.chosen
    chosen = np.zeros(n_c + n_f, bool)
    chosen[node] = True
    nobs = run.result.nobs
    held = np.where(node < n_c, level[c.target[np.minimum(node, n_c - 1)]], 99)
    for cand in range(n_c):
        t, f = c.target[cand], c.fibre[cand]
        if chosen[cand] or nobs[t] >= run.catalog.numobs[t] or held[f] <= level[t]:
            continue
        # fibre f is parked or holds a lower PRIORITY: something else must block the target
        blockers = conf.idx[conf.ptr[cand] : conf.ptr[cand + 1]]
        assert np.any(chosen[blockers] & (blockers != node[f])), cand


def test_strict_serves_the_highest_priority_first_where_weight_does_not():
    table = desi_style(n=600, seed=1, half_deg=0.14, numobs_more=(1, 4))
    strict = _strict(table, trials=1000)
    weight = run_allocation(
        AllocationConfig(
            geometry="desi-echidna",
            catalog="<table>",
            field_deg=0.3,
            passes=2,
            anneal=AnnealSettings(trials_per_sp=1000),
            ra_cen_deg=RA0,
            dec_cen_deg=DEC0,
            lp=False,
        ),  # fmt: skip
        catalog_table=table,
    )
    s, w = strict.yields["by_priority"], weight.yields["by_priority"]
    assert s["3400"]["observations_made"] > w["3400"]["observations_made"]
    assert any("SUBPRIORITY is not used" in n for n in weight.notes)
    assert not any("SUBPRIORITY" in n for n in strict.notes)
    # each level's record: the counts add up to the yields
    made = [r["observations_made"] for r in strict.priority_levels]
    assert made == [s[k]["observations_made"] for k in ("3400", "3200", "3000")]


def test_subpriority_breaks_ties_within_a_level():
    """Two targets on top of each other compete for one fibre: the higher SUBPRIORITY wins."""
    table = Table(
        {
            "TARGETID": [1, 2],
            "X_MM": [0.0, 0.1],
            "Y_MM": [0.0, 0.0],
            "PRIORITY": [3000, 3000],
            "SUBPRIORITY": [0.2, 0.9],
            "NUMOBS": [1, 1],
        }
    )
    wins = []
    for seed in range(5):
        cfg = AllocationConfig(geometry="desi-thetaphi", catalog="<table>", field_deg=0.05,
                               passes=1, seed=seed, anneal=AnnealSettings(trials_per_sp=500),
                               priority="strict")  # fmt: skip
        run = run_allocation(cfg, catalog_table=table)
        wins.append(run.result.nobs.tolist())
    assert all(w == [0, 1] for w in wins)


def test_desi_style_file_from_the_command_line(tmp_path, capsys):
    from echidna_sim.cli import main

    path = tmp_path / "targets.fits"
    desi_style(numobs_more=(0, 3)).write(path)
    out = tmp_path / "alloc"
    rc = main(["allocate", "--geometry", "desi-echidna", "--catalog", str(path),
               "--priority", "strict", "--ra-cen", str(RA0), "--dec-cen", str(DEC0),
               "--field-deg", "0.3", "--passes", "2", "--trials-per-sp", "2000",
               "--no-progress", "--out", str(out)])  # fmt: skip
    captured = capsys.readouterr()
    assert rc == 0, captured.err
    assert "NUMOBS_MORE = 0 are done: dropped" in captured.err
    assert "PRIORITY 3400" in captured.out and "(given)" in captured.out
    summary = json.loads((out / "summary.json").read_text())
    assert summary["parameters"]["priority"] == "strict"
    assert summary["sky"]["ra_cen_deg"] == RA0
    assert summary["sky"]["centre_from"] == "given"
    assert set(summary["yields"]["by_priority"]) == {"3400", "3200", "3000"}
    targets = Table.read(out / "targets.fits")
    assert targets["TARGETID"].dtype.kind == "i" and targets["TARGETID"].min() > 3e16
    assert "RA" in targets.colnames and "OBSCONDITIONS" in targets.colnames
    assert float(Table.read(out / "allocation.fits").meta["RA_CEN"]) == RA0


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--priority", "strict", "--catalog", "desi-mock"], "--priority"),
        (["--ra-cen", "10"], "--ra-cen"),
        (["--catalog", "poisson", "--ra-cen", "10", "--dec-cen", "0"], "--ra-cen"),
        (["--tiles", "nothere.ecsv", "--catalog", "CAT"], "no such tiles file"),
    ],
)
def test_bad_sky_options(tmp_path, capsys, argv, message):
    from echidna_sim.cli import main

    path = tmp_path / "targets.fits"
    desi_style(n=20).write(path)
    argv = [str(path) if a == "CAT" else a for a in argv]
    base = ["allocate", "--geometry", "desi-echidna", "--field-deg", "0.3", "--out",
            str(tmp_path / "out")]  # fmt: skip
    if "--catalog" not in argv:
        base += ["--catalog", str(path)]
    assert main(base + argv) == 2
    err = capsys.readouterr().err
    assert message in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "out").exists()
