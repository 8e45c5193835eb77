"""The conflict index against brute-force enumeration on tiny fields."""

import numpy as np

from allocator import (
    MeritModel,
    build_candidates,
    build_conflicts,
    build_homes,
    load_positioner,
    poisson_catalog,
)
from allocator.envelopes import envelopes_conflict


def _field(geometry, field_deg=0.15, passes=2, seed=0, disabled=()):
    pos = load_positioner(geometry)
    rng = np.random.default_rng(seed)
    homes = build_homes(pos, field_deg, passes, rng, disabled=list(disabled))
    cat = poisson_catalog(homes, rng)
    cands = build_candidates(pos, homes, cat, MeritModel())
    conf = build_conflicts(pos, homes, cat, cands, pos.min_separation_mm(), 0.25)
    return pos, homes, cat, cands, conf


def test_candidates_are_every_reachable_pair():
    pos, homes, cat, cands, _ = _field("desi-echidna")
    got = set(
        zip(cands.pass_index.tolist(), cands.spine.tolist(), cands.target.tolist(), strict=True)
    )
    want = set()
    for p in range(homes.n_passes):
        for s in range(homes.n_spines):
            d = np.linalg.norm(cat.xy_mm - homes.home_xy_mm[p, s], axis=1)
            want |= {(p, s, int(t)) for t in np.flatnonzero(d <= pos.patrol_radius_mm)}
    assert got == want
    # grouped by fibre, best static weight first
    for f in range(homes.n_spines * homes.n_passes):
        w = cands.weight[cands.fibre_ptr[f] : cands.fibre_ptr[f + 1]]
        assert np.all(np.diff(w) <= 0)


def test_thetaphi_conflicts_are_exactly_the_exclusions():
    pos, homes, cat, cands, conf = _field("desi-thetaphi", field_deg=0.3)
    want = set()
    for a in range(cands.n):
        for b in range(a + 1, cands.n):
            if cands.pass_index[a] != cands.pass_index[b] or cands.spine[a] == cands.spine[b]:
                continue
            if np.linalg.norm(cat.xy_mm[cands.target[a]] - cat.xy_mm[cands.target[b]]) < 2.25:
                want.add((a, b))
    assert set(zip(conf.a.tolist(), conf.b.tolist(), strict=True)) == want
    assert conf.n_envelope == 0 and len(want) > 0


def test_envelope_conflicts_match_pairwise_recomputation():
    pos, homes, cat, cands, conf = _field("desi-echidna", disabled=[2])
    n = cands.n
    clearance = conf.envelope.clearance_mm
    got = set(zip(conf.a.tolist(), conf.b.tolist(), strict=True))
    want = set()
    nodes = [
        (int(c), int(cands.pass_index[c]), int(cands.spine[c]), cat.xy_mm[cands.target[c]])
        for c in range(n)
    ]
    nodes += [
        (n + p * homes.n_spines + s, p, s, None)
        for p in range(homes.n_passes)
        for s in range(homes.n_spines)
    ]
    for i, (a, pa, sa, ta) in enumerate(nodes):
        for b, pb, sb, tb in nodes[i + 1 :]:
            if pa != pb or sa == sb or (ta is None and tb is None):
                continue
            same_target = ta is not None and tb is not None and np.linalg.norm(ta - tb) < 0.625
            if same_target or envelopes_conflict(
                homes.home_xy_mm[pa, sa], ta, homes.home_xy_mm[pb, sb], tb, 0.25, clearance
            ):
                want.add((min(a, b), max(a, b)))
    assert got == want
    assert any(b >= n for _, b in want)  # parked obstacles are in the index
