"""Clustered mocks, the DESI mock's counts, and the survey strategy."""

import json

import numpy as np
import pytest

from allocator import AnnealSettings, MeritModel, build_homes, load_positioner
from allocator.mock_catalogs import desi_mock, fourmost_mock
from allocator.mocks import (
    lognormal_points,
    measured_w,
    power_law_w,
    thomas_points,
    thomas_w,
    uniform_points,
)
from allocator.strategy import run_survey

FIELD_MM, MM_PER_DEG = 780.0, 260.0  # 3 x 3 deg at DESI's plate scale


def integral_constraint(w, rng):
    """Mean of w over random pairs in the field: what a field-normalised estimator subtracts."""
    r = uniform_points(rng, 3000, FIELD_MM)
    i, j = np.triu_indices(len(r), 1)
    d = np.hypot(*(r[i] - r[j]).T)
    return float(np.mean(w(np.maximum(d, 1.0) / MM_PER_DEG)))


def test_lognormal_points_have_the_requested_correlation():
    w = power_law_w(0.02)
    edges = np.array([4.0, 7.0, 12.0, 20.0])  # 1 to 5 arcmin
    mid = np.sqrt(edges[1:] * edges[:-1])
    ic = integral_constraint(w, np.random.default_rng(0))
    want = (w(mid / MM_PER_DEG) - ic) / (1 + ic)
    got = np.mean(
        [
            measured_w(
                lognormal_points(np.random.default_rng(s), 20000, FIELD_MM, w, MM_PER_DEG),
                FIELD_MM,
                edges,
                np.random.default_rng(100 + s),
            )
            for s in range(3)
        ],
        axis=0,
    )
    assert np.all(np.abs(got / want - 1) < 0.15), (got, want)
    # and a Poisson field shows none
    flat = measured_w(
        uniform_points(np.random.default_rng(9), 20000, FIELD_MM),
        FIELD_MM,
        edges,
        np.random.default_rng(10),
    )
    assert np.all(np.abs(flat) < 0.1 * want)


def test_thomas_points_have_the_analytic_correlation():
    edges = np.array([1.0, 2.0, 4.0, 6.0])
    mid = np.sqrt(edges[1:] * edges[:-1])
    xy = thomas_points(np.random.default_rng(3), 20000, FIELD_MM, 300, 2.5)
    got = measured_w(xy, FIELD_MM, edges, np.random.default_rng(4))
    want = thomas_w(mid, 300, 2.5, FIELD_MM)
    assert np.all(np.abs(got / want - 1) < 0.15), (got, want)


def test_desi_mock_has_the_papers_counts():
    m = desi_mock(FIELD_MM, MM_PER_DEG, 5, seed=1)
    c = m.catalog
    counts = {k: int(np.count_nonzero(c.cls == k)) for k in ("ELG", "LRG", "LYA", "QSO")}
    assert counts == {"ELG": 21800, "LRG": 3249, "LYA": 1440, "QSO": 900}
    assert int(m.desired.sum()) == 32798  # the paper's total desired observations
    assert int(np.count_nonzero(m.lya_good)) == 540
    assert np.all(c.numobs[c.cls == "LYA"] == 5) and np.all(c.numobs[c.cls == "LRG"] == 2)
    assert np.all(np.abs(c.x_mm) <= FIELD_MM / 2) and np.all(np.abs(c.y_mm) <= FIELD_MM / 2)
    again = desi_mock(FIELD_MM, MM_PER_DEG, 5, seed=1).catalog
    assert np.array_equal(again.x_mm, c.x_mm) and np.array_equal(again.cls, c.cls)
    other = desi_mock(FIELD_MM, MM_PER_DEG, 5, seed=2).catalog
    assert not np.array_equal(other.x_mm, c.x_mm)


def test_elgs_and_lrgs_are_clustered_and_lrgs_more():
    """Counts in 14' cells: ELGs and LRGs vary beyond Poisson (LRGs more per object, bias 1.6),
    the QSOs do not."""
    c = desi_mock(FIELD_MM, MM_PER_DEG, 5, seed=1).catalog
    excess, fano = {}, {}
    for k in ("ELG", "LRG", "QSO"):
        s = c.cls == k
        h = np.histogram2d(c.x_mm[s], c.y_mm[s], bins=13, range=[[-390, 390]] * 2)[0]
        fano[k] = h.var() / h.mean()
        excess[k] = (h.var() - h.mean()) / h.mean() ** 2
    assert fano["ELG"] > 1.2 and fano["QSO"] < 1.3
    assert excess["LRG"] > excess["ELG"] > 0


@pytest.fixture(scope="module")
def survey():
    pos = load_positioner("desi-echidna")
    homes = build_homes(pos, 0.5, 5, np.random.default_rng(1))
    mock = desi_mock(homes.field_mm, 3600 * pos.plate_scale_mm_per_arcsec, 5, seed=3)
    res = run_survey(pos, homes, mock, MeritModel(), AnnealSettings(trials_per_sp=5000), seed=3)
    return mock, res


def test_lya_outcomes_reallocate_the_later_passes(survey):
    mock, res = survey
    assert [s["passes_kept"] for s in res.stages] == [[1, 1], [2, 5]]
    lya_rows = np.flatnonzero(mock.lya)
    seen_p1 = set(res.target[(res.pass_index == 0)]) & set(lya_rows)
    assert res.stages[0]["revealed_after"] == len(seen_p1) > 0
    later = res.pass_index > 0
    bad_seen = [t for t in seen_p1 if not mock.lya_good[t]]
    good_seen = [t for t in seen_p1 if mock.lya_good[t]]
    # a candidate shown bad by pass 1 is never observed again; good ones are, on later passes
    assert not set(res.target[later]) & set(bad_seen)
    assert set(res.target[later]) & set(good_seen)
    # the second stage annealed fewer observations than the first assumed for those candidates
    assert res.stages[1]["observations_needed"] < res.stages[0]["observations_needed"]


def test_survey_allocations_are_consistent(survey):
    mock, res = survey
    key = res.pass_index.astype(np.int64) * mock.catalog.n_targets + res.target
    assert np.unique(key).size == key.size  # a target at most once per pass
    fibre = res.pass_index.astype(np.int64) * 100000 + res.spine
    assert np.unique(fibre).size == fibre.size  # a spine at most once per pass
    assert np.array_equal(np.bincount(res.target, minlength=mock.catalog.n_targets), res.nobs)
    y = res.yields["total"]
    assert y["observations_desired"] == int(mock.desired.sum())
    assert y["observations_made"] == int(np.minimum(res.nobs, mock.desired).sum())


def test_first_pass_shifts_the_pass_factor():
    a = MeritModel().static_weight(np.ones(3), np.array([0, 1, 2]), np.zeros(3))
    b = MeritModel(first_pass=2).static_weight(np.ones(3), np.array([0, 1, 2]), np.zeros(3))
    assert np.allclose(b, a * 0.9)


def test_4most_mocks_have_the_papers_totals():
    pos = load_positioner("4most-echidna")
    mmd = 3600 * pos.plate_scale_mm_per_arcsec
    want = {"high": ((21551, 35289), (2189, 13937)), "low": ((48633, 48633), (2567, 15669))}
    for lat, (lr, hr) in want.items():
        c = fourmost_mock(pos.field_mm(5.0), mmd, lat, 1, pos.type_names).catalog
        for t, (n, obs) in enumerate((lr, hr)):
            s = c.target_type == t
            assert (int(s.sum()), int(c.numobs[s].sum())) == (n, obs)
    high = fourmost_mock(pos.field_mm(5.0), mmd, "high", 1, pos.type_names).catalog
    assert len(set(high.cls[high.target_type == 0])) == 6
    assert len(set(high.cls[high.target_type == 1])) == 2
    # the cluster sample is far more clustered than the BAO galaxies (counts in 2.4' cells)
    fano = {}
    for k in ("Clusters", "BAO"):
        s = high.cls == k
        h = np.histogram2d(high.x_mm[s], high.y_mm[s], bins=50, range=[[-163, 163]] * 2)[0]
        fano[k] = h.var() / h.mean()
    assert fano["Clusters"] > 3 * fano["BAO"]
    # low latitude: a strong gradient towards the plane (+y)
    low = fourmost_mock(pos.field_mm(5.0), mmd, "low", 1, pos.type_names).catalog
    assert np.count_nonzero(low.y_mm > 0) > 1.6 * np.count_nonzero(low.y_mm < 0)  # e^(2.5/4)


def test_allocate_and_mock_commands(tmp_path, capsys):
    from astropy.table import Table

    from echidna_sim.cli import main

    out = tmp_path / "a"
    argv = ["allocate", "--geometry", "desi-echidna", "--catalog", "desi-mock", "--field-deg"]
    argv += ["0.4", "--trials-per-sp", "5000", "--seed", "2", "--no-progress", "--out", str(out)]
    assert main(argv) == 0
    s = json.loads((out / "summary.json").read_text())
    assert [st["passes_kept"] for st in s["strategy"]] == [[1, 1], [2, 5]]
    t = Table.read(out / "targets.fits")
    a = Table.read(out / "allocation.fits")
    a = a[a["ASSIGNED"]]
    assert int(t["NUMOBS"].sum()) == s["yields"]["total"]["observations_desired"]
    nobs = np.bincount(np.searchsorted(t["TARGETID"], a["TARGETID"]), minlength=len(t))
    assert np.array_equal(nobs, t["NOBS"])
    f = tmp_path / "m.fits"
    argv = ["mock", "--catalog", "4most-high", "--geometry", "4most-echidna", "--field-deg", "1"]
    assert main([*argv, "--out", str(f)]) == 0
    m = Table.read(f)
    assert {"RA", "DEC", "NUMOBS", "CLASS", "SPINE_TYPE", "NUMOBS_TRUE"} <= set(m.colnames)
    capsys.readouterr()
    bad = [
        "allocate",
        "--geometry",
        "desi-echidna",
        "--catalog",
        "4most-low",
        "--seed",
        "1",
        "--out",
    ]
    assert main([*bad, str(tmp_path / "b")]) == 2
    assert "LR and HR" in capsys.readouterr().err
    assert not (tmp_path / "b").exists()
