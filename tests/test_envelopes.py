"""The envelope test against brute force: hull distances by sampled convex hulls, and envelopes by
simulated golf moves of spine pairs checked as 3-D segments."""

import numpy as np
import pytest
from conftest import segment_distance
from scipy.spatial import ConvexHull

from allocator._envelope_kernels import hull_of_discs_distance
from allocator.envelopes import candidate_regions, cardioid_cover, envelopes_conflict

L_MM = 250.0
E = 0.25


def _polygon_signed_distance(points):
    hull = ConvexHull(points)
    eq = hull.equations  # n . x + d <= 0 inside
    inside = np.all(eq[:, 2] <= 1e-12)
    verts = points[hull.vertices]
    nxt = np.roll(verts, -1, axis=0)
    d = nxt - verts
    s = np.clip(-(verts * d).sum(1) / (d * d).sum(1), 0, 1)
    dist = np.linalg.norm(verts + s[:, None] * d, axis=1).min()
    return -dist if inside else dist


def test_hull_distance_matches_sampled_hulls():
    rng = np.random.default_rng(0)
    ang = np.linspace(0, 2 * np.pi, 4000, endpoint=False)
    for _ in range(300):
        n = rng.integers(1, 6)
        cx, cy = rng.uniform(-6, 6, n), rng.uniform(-6, 6, n)
        r = rng.uniform(0, 3, n) * (rng.random(n) < 0.8)
        r[0] = max(r[0], 0.1)  # keep the sampled hull two-dimensional
        pts = np.concatenate(
            [
                np.column_stack([x + rr * np.cos(ang), y + rr * np.sin(ang)])
                for x, y, rr in zip(cx, cy, r, strict=True)
            ]
        )
        exact = hull_of_discs_distance(cx, cy, r, n)
        assert exact == pytest.approx(_polygon_signed_distance(pts), abs=3e-6 * (1 + r.max()))


def _golf_tips(home, target, e, rng, moves=6, fractions=(0.25, 0.5, 0.75, 1.0), n_paths=40):
    """Tip positions of simulated golf moves: phase 1 (move 1) and phase 2 (moves 2+)."""
    phase1, phase2 = [], []
    for _ in range(n_paths):
        a = np.array(home, float)
        for m in range(moves):
            req = a + (target - a) / (1 + e)
            u = rng.normal(size=2)
            u /= np.linalg.norm(u)
            # worst case half of the time: the error on the edge of its circle
            u *= 1.0 if rng.random() < 0.5 else np.sqrt(rng.random())
            err = e * np.linalg.norm(req - a) * u
            pts = [a + f * (req - a) + f * err for f in fractions]
            (phase1 if m == 0 else phase2).extend(pts)
            a = pts[-1]
    return np.array(phase1), np.array(phase2)


def _segments(home, tips):
    n = tips.shape[0]
    p = np.column_stack([np.tile(home, (n, 1)), np.full(n, -L_MM)])
    q = np.column_stack([tips, np.zeros(n)])
    return p, q


def _min_pair_distance(ha, ta, hb, tb):
    pa, qa = _segments(ha, ta)
    pb, qb = _segments(hb, tb)
    ia, ib = np.meshgrid(np.arange(len(pa)), np.arange(len(pb)), indexing="ij")
    ia, ib = ia.ravel(), ib.ravel()
    return segment_distance(pa[ia], qa[ia], pb[ib], qb[ib]).min()


def test_golf_positions_stay_inside_the_phase_regions():
    rng = np.random.default_rng(1)
    for _ in range(200):
        home = rng.uniform(-5, 5, 2)
        target = home + rng.uniform(-10, 10, 2)
        p1, p2 = _golf_tips(home, target, E, rng, n_paths=10)
        reg, _ = candidate_regions(home[None], target[None], E)
        for pts, ph in ((p1, 0), (p2, 1)):
            d = reg[0, ph]
            for x in pts:
                dist = hull_of_discs_distance(d[:, 0] - x[0], d[:, 1] - x[1], d[:, 2], 2)
                assert dist <= 1e-9


def _close_pair_cases(rng, n):
    """Neighbouring spines with targets placed so that many pairs come close."""
    pitch = 10.4
    cases = []
    for _ in range(n):
        ang = rng.uniform(0, 2 * np.pi)
        ha, hb = np.zeros(2), pitch * np.array([np.cos(ang), np.sin(ang)])
        mid = rng.uniform(0.0, 1.0) * hb + rng.normal(scale=2.0, size=2)
        ta = mid + rng.normal(scale=1.0, size=2)
        tb = mid + rng.normal(scale=1.0, size=2)
        if np.linalg.norm(ta - ha) <= pitch and np.linalg.norm(tb - hb) <= pitch:
            cases.append((ha, ta, hb, tb))
    return cases


@pytest.mark.parametrize("clearance_mm", [0.625, 1.25])
def test_non_conflicting_envelopes_never_touch_in_3d(clearance_mm):
    rng = np.random.default_rng(2)
    margin = 1.0 / np.cos(np.arctan2(11.1, L_MM))
    tested = 0
    for ha, ta, hb, tb in _close_pair_cases(rng, 2000):
        if envelopes_conflict(ha, ta, hb, tb, E, clearance_mm * margin):
            continue
        tested += 1
        a1, a2 = _golf_tips(ha, ta, E, rng, n_paths=8)
        b1, b2 = _golf_tips(hb, tb, E, rng, n_paths=8)
        assert _min_pair_distance(ha, a1, hb, b1) >= clearance_mm
        assert _min_pair_distance(ha, a2, hb, b2) >= clearance_mm
        # parked neighbour: the segment from its pivot to its home
        if not envelopes_conflict(ha, ta, hb, None, E, clearance_mm * margin):
            assert _min_pair_distance(ha, np.vstack([a1, a2]), hb, hb[None]) >= clearance_mm
    assert tested > 150


def test_brute_force_check_can_fail_with_undersized_envelopes():
    """Envelopes drawn for e/3 while the moves err by e: the brute force must find contacts."""
    rng = np.random.default_rng(3)
    found = 0
    for ha, ta, hb, tb in _close_pair_cases(rng, 300):
        if envelopes_conflict(ha, ta, hb, tb, E / 3, 0.625):
            continue
        a1, a2 = _golf_tips(ha, ta, E, rng, n_paths=8)
        b1, b2 = _golf_tips(hb, tb, E, rng, n_paths=8)
        found += _min_pair_distance(ha, a1, hb, b1) < 0.625
    assert found > 0


def test_cardioid_cover_holds_the_cardioid():
    for e in (0.11, 0.25, 0.43):
        a, b = cardioid_cover(e)
        psi = np.linspace(-np.pi, np.pi, 100_001)
        r = 1 + np.cos(psi)
        assert np.all(np.hypot(r * np.cos(psi) - a, r * np.sin(psi)) <= b)
        assert a + 4 * e / (1 + e) <= b
