"""Collision checks: the segment prefilter, FCL on the real shapes, the checker, its command."""

import json

import fcl
import numpy as np
import pytest
from conftest import segment_distance as reference_distance

from echidna_sim.cli import main
from echidna_sim.collide._segment_kernel import segment_distance, segment_distances
from echidna_sim.collide.collisions import check_trajectories, neighbour_pairs
from echidna_sim.collide.shapes import FclSpine, SpineParts, rotation_z_to, spine_axes
from echidna_sim.design import load_spine_preset
from echidna_sim.physics.spine_model import spine_shape


@pytest.fixture(scope="module")
def parts():
    return SpineParts.from_shape(spine_shape(load_spine_preset("aesop")))


def _random_segments(rng, n):
    c0, c1 = rng.uniform(-3, 3, (n, 3)), rng.uniform(-3, 3, (n, 3))
    u0, u1 = rng.normal(size=(n, 3)), rng.normal(size=(n, 3))
    u0 /= np.linalg.norm(u0, axis=1, keepdims=True)
    u1 /= np.linalg.norm(u1, axis=1, keepdims=True)
    l0, l1 = rng.uniform(0, 4, n), rng.uniform(0, 4, n)
    return c0, u0, l0, c1, u1, l1


def test_segment_kernel_matches_the_independent_reference():
    rng = np.random.default_rng(1)
    c0, u0, l0, c1, u1, l1 = _random_segments(rng, 200000)
    p0, p1 = c0 - u0 * l0[:, None] / 2, c0 + u0 * l0[:, None] / 2
    q0, q1 = c1 - u1 * l1[:, None] / 2, c1 + u1 * l1[:, None] / 2
    got = segment_distances(p0, p1, q0, q1)
    keep = (l0 > 1e-3) & (l1 > 1e-3)  # the reference does not handle points
    assert np.allclose(got[keep], reference_distance(p0, p1, q0, q1)[keep], atol=1e-9)


@pytest.mark.parametrize(
    "p0, p1, q0, q1, want",
    [
        ([0, 0, 0], [0, 0, 10], [3, 0, 0], [3, 0, 10], 3.0),  # parallel
        ([0, 0, 0], [0, 0, 10], [3, 0, 12], [3, 0, 20], np.hypot(3, 2)),  # parallel, offset
        ([-1, 0, 0], [1, 0, 0], [0, -1, 2], [0, 1, 2], 2.0),  # crossed
        ([-1, 0, 0], [1, 0, 0], [0, -1, 0], [0, 1, 0], 0.0),  # touching, crossing
        ([0, 0, 0], [0, 0, 0], [0, 0, 5], [0, 3, 5], 5.0),  # a point (sphere) and a segment
        ([0, 0, 0], [1, 0, 0], [3, 0, 0], [5, 0, 0], 2.0),  # collinear
    ],
)
def test_segment_kernel_analytic_cases(p0, p1, q0, q1, want):
    args = [np.array(v, float) for v in (p0, p1, q0, q1)]
    assert segment_distance(*args) == pytest.approx(want, abs=1e-12)


def test_fcl_and_the_prefilter_agree_within_1um_on_a_million_poses():
    rng = np.random.default_rng(2)
    n = 1_000_000
    c0, u0, l0, c1, u1, l1 = _random_segments(rng, n)
    u0[u0[:, 2] < 0] *= -1  # a capsule is symmetric; keep the axes upward for the rotation
    u1[u1[:, 2] < 0] *= -1
    r0, r1 = rng.uniform(0.1, 1.0, n), rng.uniform(0.1, 1.0, n)
    p0, p1 = c0 - u0 * l0[:, None] / 2, c0 + u0 * l0[:, None] / 2
    q0, q1 = c1 - u1 * l1[:, None] / 2, c1 + u1 * l1[:, None] / 2
    pre = segment_distances(p0, p1, q0, q1) - r0 - r1
    req = fcl.DistanceRequest()
    worst, separated = 0.0, 0
    for k in range(n):
        a = fcl.CollisionObject(
            fcl.Capsule(r0[k], l0[k]), fcl.Transform(rotation_z_to(u0[k]), c0[k])
        )
        b = fcl.CollisionObject(
            fcl.Capsule(r1[k], l1[k]), fcl.Transform(rotation_z_to(u1[k]), c1[k])
        )
        if pre[k] > 1e-6:
            d = fcl.distance(a, b, req, fcl.DistanceResult())
            worst = max(worst, abs(d - pre[k]))
            separated += 1
        elif pre[k] < -1e-6:
            assert fcl.collide(a, b, fcl.CollisionRequest(), fcl.CollisionResult()) > 0
    assert separated > 0.3 * n
    assert worst < 1e-3  # mm: 1 um


def test_real_shapes_parallel_spines_distance_is_analytic(parts):
    a, b = FclSpine(parts), FclSpine(parts)
    up = np.array([0.0, 0.0, 1.0])
    a.pose(np.zeros(3), up)
    b.pose(np.array([9.542, 0.0, 0.0]), up)
    all_pairs = [(p, q) for p in range(parts.n) for q in range(parts.n)]
    d, hit = a.distance(b, all_pairs)
    assert not hit
    assert d == pytest.approx(9.542 - 2 * parts.radius_mm.max(), abs=1e-6)  # the balls


def test_real_shapes_detect_touching_tips(parts):
    a, b = FclSpine(parts), FclSpine(parts)
    pa, pb = np.zeros(3), np.array([9.542, 0.0, 0.0])
    r_tip = parts.radius_mm[parts.names.index("ferrule")]
    gap = 2 * r_tip
    for target, expect_hit in ((gap + 0.01, False), (gap - 0.01, True)):
        # tips meet symmetrically in the middle, target apart
        ta = np.array([4.771 - target / 2, 0.0, 0.0])
        tb = np.array([4.771 + target / 2, 0.0, 0.0])
        L = parts.length_mm
        tip_a = pa + np.array([ta[0], 0, np.sqrt(L**2 - ta[0] ** 2)])
        tip_b = pb + np.array([tb[0] - 9.542, 0, np.sqrt(L**2 - (tb[0] - 9.542) ** 2)])
        a.pose(pa, spine_axes(pa, tip_a))
        b.pose(pb, spine_axes(pb, tip_b))
        d, hit = a.distance(b, parts.close_pairs(0.05))
        assert hit == expect_hit
        if not expect_hit:
            assert 0 < d < 0.011


def _crossing_trajectory(parts, fast: bool):
    """Two spines whose tips move towards each other, through contact if ``fast`` is False."""
    L = parts.length_mm
    pivots = np.array([[0.0, 0.0, 0.0], [9.542, 0.0, 0.0], [40.0, 0.0, 0.0]])
    n_s = 3 if fast else 200
    x = np.linspace(0.0, 5.0, n_s)  # each tip travels 5 mm towards the other
    tips = np.zeros((n_s, 3, 3))
    tips[:, 0] = np.stack([x, 0 * x, np.sqrt(L**2 - x**2)], 1)
    tips[:, 1] = np.stack([9.542 - x, 0 * x, np.sqrt(L**2 - x**2)], 1)
    tips[:, 2] = pivots[2] + [0, 0, L]
    return np.linspace(0.0, 1.0, n_s), tips, pivots


@pytest.mark.parametrize("fast", [False, True])
def test_checker_finds_a_collision_even_between_coarse_samples(parts, fast):
    t, tips, pivots = _crossing_trajectory(parts, fast)
    r = check_trajectories(t, tips, pivots, parts)
    k = [tuple(p) for p in r.pairs].index((0, 1))
    assert r.collided[k]
    # the ferrules (0.45 mm) touch when the tips are 0.9 mm apart: each moved (9.542-0.9)/2
    x_hit = (9.542 - 2 * parts.radius_mm[parts.names.index("ferrule")]) / 2
    assert r.t_first_s[k] == pytest.approx(x_hit / 5.0, abs=0.01)
    assert (0, 2) not in [tuple(p) for p in r.pairs]  # too far to ever meet


def test_checker_reports_clearance_of_a_near_miss(parts):
    t, tips, pivots = _crossing_trajectory(parts, False)
    stop = 4.0  # tips end 9.542 - 8 = 1.542 mm apart
    keep = tips[:, 0, 0] <= stop
    r = check_trajectories(t[keep], tips[keep], pivots, parts)
    k = [tuple(p) for p in r.pairs].index((0, 1))
    assert not r.collided[k]
    assert r.min_distance_mm[k] > 0.5


def test_neighbour_pairs_use_the_reach():
    pivots = np.array([[0.0, 0.0], [9.5, 0.0], [19.0, 0.0], [30.0, 0.0]])
    pairs = neighbour_pairs(pivots, np.full(4, 5.0), 0.5)
    assert [tuple(p) for p in pairs] == [(0, 1), (1, 2)]


# -- the command -------------------------------------------------------------------------


@pytest.fixture(scope="module")
def positioned(tmp_path_factory):
    root = tmp_path_factory.mktemp("chk")
    alloc, pos = root / "alloc", root / "pos"
    args = ["allocate", "--geometry", "4most-aesop", "--catalog", "poisson", "--field-deg", "0.3"]
    assert main([*args, "--seed", "2", "--no-progress", "--out", str(alloc)]) == 0
    args = ["position", "--allocation", str(alloc), "--pass", "1", "--backend", "fast"]
    assert main([*args, "--seed", "2", "--no-progress", "--out", str(pos)]) == 0
    return alloc, pos


def test_check_command_writes_its_files(positioned, tmp_path):
    alloc, pos = positioned
    out = tmp_path / "check"
    rc = main(["check", "--positioning", str(pos), "--allocation", str(alloc), "--out", str(out)])
    report = json.loads((out / "check.json").read_text())
    assert rc == (1 if report["counts"]["collisions"] else 0)
    c = report["confusion"]
    assert sum(c.values()) == report["counts"]["neighbour_pairs"] > 0
    assert c["collided_allowed_missed"] == 0
    from astropy.table import Table

    hits = Table.read(out / "collisions.fits")
    want = ["SPINE_A", "SPINE_B", "ITERATION", "T_FIRST", "MIN_DISTANCE_MM", "ENVELOPE_CONFLICT"]
    assert hits.colnames == want
    assert len(Table.read(out / "pairs.fits")) == report["counts"]["neighbour_pairs"]


def _copy(src, dst):
    dst.mkdir()
    for f in src.iterdir():
        (dst / f.name).write_bytes(f.read_bytes())


@pytest.mark.parametrize("problem", ["nan", "shape", "missing", "mismatch"])
def test_check_bad_input_exit_2(positioned, tmp_path, capsys, problem):
    alloc, pos = positioned
    bad = tmp_path / "pos"
    _copy(pos, bad)
    data = dict(np.load(bad / "trajectories.npz"))
    if problem == "nan":
        data["tip_xyz_mm"][3, 0, 0] = np.nan
    elif problem == "shape":
        data["pivot_xyz_mm"] = data["pivot_xyz_mm"][:-1]
    elif problem == "mismatch":
        data["pivot_xyz_mm"][0, 0] += 1.0
        data["tip_xyz_mm"][:, 0, 0] += 1.0
    if problem == "missing":
        (bad / "positioning.json").unlink()
    else:
        np.savez(bad / "trajectories.npz", **data)
    out = tmp_path / "out"
    rc = main(["check", "--positioning", str(bad), "--allocation", str(alloc), "--out", str(out)])
    assert rc == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and err.startswith("echidna-sim: error:")
    assert not out.exists()


def test_calibrate_command_writes_table_plot_and_verdict(tmp_path, capsys):
    out = tmp_path / "cal"
    args = ["calibrate", "--geometry", "desi-echidna", "--catalog", "poisson"]
    args += ["--field-deg", "0.25", "--passes", "1", "--seed", "2"]
    args += ["--error-fractions", "0.11,0.25", "--schemes", "golf", "--no-progress"]
    assert main([*args, "--out", str(out)]) == 0
    report = json.loads((out / "calibration.json").read_text())
    assert {r["error_fraction"] for r in report["rows"]} == {0.11, 0.25}
    for r in report["rows"]:
        assert r["pairs"] > 0 and r["pair_moves"] >= r["pairs"]
        counted = r.get("collided_allowed_missed", 0) + r.get("collided_forbidden", 0)
        counted += r.get("safe_forbidden_conservative", 0) + r.get("safe_allowed", 0)
        assert counted == r["pairs"]
    assert (out / "calibration.png").stat().st_size > 1000
    assert (out / "calibration.ecsv").is_file()
    assert "smallest safe e" in capsys.readouterr().out


def test_calibrate_bad_input_exit_2(tmp_path, capsys):
    args = ["calibrate", "--geometry", "desi-echidna", "--catalog", "poisson", "--field-deg", "0.2"]
    args += ["--passes", "1", "--seed", "1", "--error-fractions", "0.2,x"]
    assert main([*args, "--out", str(tmp_path / "o")]) == 2
    assert "--error-fractions" in capsys.readouterr().err


def test_path_slack_is_kept_whole_when_bisecting(parts):
    """Ferrules ending 5 um apart: clear on the chord, but not provably clear of a staircase."""
    t, tips, pivots = _crossing_trajectory(parts, False)
    r_tip = parts.radius_mm[parts.names.index("ferrule")]
    stop = (9.542 - 2 * r_tip - 0.005) / 2
    keep = tips[:, 0, 0] <= stop
    t, tips = t[keep], tips[keep].copy()
    for spine, sign in ((0, 1.0), (1, -1.0)):
        x = pivots[spine, 0] + sign * stop
        tips[-1, spine] = [x, 0.0, np.sqrt(parts.length_mm**2 - (x - pivots[spine, 0]) ** 2)]
    chord = check_trajectories(t, tips, pivots, parts, path_slack_mm=0.0)
    k = [tuple(p) for p in chord.pairs].index((0, 1))
    assert not chord.collided[k] and 0.004 < chord.min_distance_mm[k] < 0.006
    stairs = check_trajectories(t, tips, pivots, parts, path_slack_mm=0.0125)
    assert stairs.collided[k] and stairs.unresolved_contacts == 1


def test_a_single_sample_is_checked(parts):
    _, tips, pivots = _crossing_trajectory(parts, False)
    r = check_trajectories(np.zeros(1), tips[-1:], pivots, parts)  # tips overlapping
    k = [tuple(p) for p in r.pairs].index((0, 1))
    assert r.collided[k] and r.min_distance_mm[k] == 0.0


def test_pruned_part_pairs_cannot_meet(parts):
    """Part pairs left out by close_pairs stay apart even for two spines on one pivot."""
    max_tilt = np.arcsin(12.0 / parts.length_mm)
    kept = {tuple(p) for p in parts.close_pairs(max_tilt)}
    left = [(p, q) for p in range(parts.n) for q in range(parts.n) if (p, q) not in kept]
    assert left
    rng = np.random.default_rng(4)
    for _ in range(2000):
        axes = []
        for _ in range(2):
            tilt, az = max_tilt * np.sqrt(rng.random()), 2 * np.pi * rng.random()
            axes.append([np.sin(tilt) * np.cos(az), np.sin(tilt) * np.sin(az), np.cos(tilt)])
        ua, ub = np.array(axes)
        for p, q in left:
            a0, a1 = ua * parts.z0_mm[p], ua * parts.z1_mm[p]
            b0, b1 = ub * parts.z0_mm[q], ub * parts.z1_mm[q]
            gap = segment_distance(a0, a1, b0, b1) - parts.radius_mm[p] - parts.radius_mm[q]
            assert gap > 0


def test_contact_iterations_map_times_to_moves():
    from echidna_sim.collide.check import contact_iterations

    ends = np.array([10.0, 20.0, 30.0])
    got = contact_iterations(
        np.array([True, True, True, False, True]),
        np.array([0.5, 10.0, 10.5, np.nan, 29.0]),
        ends,
    )
    assert list(got) == [1, 1, 2, 0, 3]
