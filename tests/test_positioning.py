"""Field assembly, golf positioning, faults, the fast move model and the position command."""

import json

import mujoco
import numpy as np
import pytest
from scipy.stats import ks_2samp

from echidna_sim.cli import main
from echidna_sim.design import load_spine_preset
from echidna_sim.physics.field import FieldSim, SimulationError, interleave
from echidna_sim.physics.golf import GolfSettings, run_golf
from echidna_sim.physics.nonideal import sample_spine_params
from echidna_sim.physics.patch import hex_patch_mm, run_patch
from echidna_sim.physics.stepsize import nominal_step_matrix

HELD_OUT_SEED = 202  # the fast model was fitted with seed 7 (scripts/fit_fast_model.py)


@pytest.fixture(scope="module")
def aesop():
    """The rigid seat of before realism levels (``test_realism`` has the hardware's)."""
    return load_spine_preset("aesop").replace("realism", level="ideal")


@pytest.fixture(scope="module")
def mujoco_patch(aesop):
    """19 AESOP-like spines, default non-idealities, golf to random targets (held-out seed)."""
    return run_patch(aesop, 19, HELD_OUT_SEED, backend="mujoco")


def test_field_is_composed_of_prefixed_spines_without_cross_contacts(aesop):
    pivots = hex_patch_mm(aesop.geometry.pitch_mm, 7)
    sim = FieldSim(aesop, pivots, sample_spine_params(aesop, 7, np.random.default_rng(0)))
    m = sim.model
    assert m.nbody == 1 + 7 * 4 and m.npair == 7
    names = {m.body(i).name for i in range(1, m.nbody)}
    assert {f"s{i}_spine" for i in range(7)} <= names
    assert sim.data.ncon == 7  # one ball-seat contact per spine, nothing between spines
    assert np.allclose(sim.tips_mm()[:, :2], pivots, atol=1e-6)
    assert np.allclose(sim.tips_mm()[:, 2], aesop.geometry.spine_length_mm, atol=1e-6)


def test_hex_patch_gives_full_rings():
    for n, rings in ((1, 0), (7, 1), (19, 2), (61, 4)):
        p = hex_patch_mm(1.0, n)
        assert len(p) == n and np.hypot(*p.T).max() == pytest.approx(rings, abs=1e-9)


def test_interleave_spreads_the_two_directions():
    seq = interleave(np.array([[0, 2]]), np.array([[6, 3]]))[0]
    assert list(seq) == [0, 2, 0, 0, 2, 0, 0, 2, 0]


def test_same_seed_same_trajectories(aesop):
    once = GolfSettings(max_iterations=1)
    runs = [run_patch(aesop, 2, 5, settings=once) for _ in range(2)]
    a, b = (r.result for r in runs)
    assert np.array_equal(a.tip_xyz_mm, b.tip_xyz_mm) and np.array_equal(a.t_s, b.t_s)
    assert np.array_equal(a.measured_xy_mm, b.measured_xy_mm, equal_nan=True)
    other = run_patch(aesop, 2, 6, settings=once).result
    assert not np.array_equal(a.tip_xyz_mm, other.tip_xyz_mm)


def test_golf_on_19_spine_patch_reaches_10um(mujoco_patch):
    r = mujoco_patch.result
    err = mujoco_patch.final_error_um
    assert np.mean(err <= 10.0) >= 0.95
    assert r.instrument_s < 60.0  # AESOP: 10 um in under a minute
    assert not r.events and not any(r.faults[i] for i in range(19) if r.converged[i])
    fractions = mujoco_patch.move_fractions()
    first = np.array([f[0] for f in r.move_error_fraction])
    assert np.median(first) < 0.25  # the allocator's assumption holds for typical first moves
    assert fractions.size >= 19 * 3


def test_fast_model_matches_held_out_mujoco_runs(aesop, mujoco_patch):
    fast = run_patch(aesop, 400, 11, backend="fast")
    for stat in (
        lambda p: p.move_fractions(),
        lambda p: p.final_error_um,
        lambda p: np.array([f[0] for f in p.result.move_error_fraction]),
    ):
        assert ks_2samp(stat(fast), stat(mujoco_patch)).pvalue > 0.01


def test_fast_backend_positions_a_full_aesop_field(aesop):
    r = run_patch(aesop, 2436, 3, backend="fast")
    assert np.mean(r.final_error_um <= 10.0) > 0.95
    assert r.result.tip_xyz_mm.shape[1] == 2436


def test_golf_never_overshoots_where_naive_does(aesop):
    golf = run_patch(aesop, 300, 4, backend="fast")
    naive = run_patch(aesop, 300, 4, backend="fast", settings=GolfSettings(scheme="naive"))
    assert np.mean(golf.result.overshoot_um > 10.0) < 0.02
    assert np.mean(naive.result.overshoot_um > 10.0) > 0.3
    assert golf.result.in_first_circle.mean() > 0.95
    assert np.median(golf.result.iterations_used) >= np.median(naive.result.iterations_used)
    assert np.mean(naive.final_error_um <= 10) > 0.9


@pytest.mark.parametrize("backend", ["mujoco", "fast"])
def test_each_fault_is_detected_and_reported(aesop, backend):
    faults = {"stuck": [0], "dead_axis": [1], "weak": [2]}
    once = GolfSettings(max_iterations=3)
    found = run_patch(aesop, 3, 8, backend=backend, faults=faults, settings=once).result.faults
    assert found[0] == ["stuck"]
    assert found[1] == ["dead_axis:0"]
    assert found[2][0] == "weak"


def test_creep_is_detected_when_static_friction_is_soft(aesop):
    tilted = aesop.replace("nonideal", zenith_deg=60.0)
    params = sample_spine_params(tilted, 2, np.random.default_rng(1))
    sim = FieldSim(tilted, hex_patch_mm(tilted.geometry.pitch_mm, 2), params)
    sim.model.opt.noslip_iterations = 0  # plain soft friction: a held spine creeps
    targets = np.array([[3.0, 0.0], [0.0, -3.0]])
    r = run_golf(
        sim,
        targets,
        nominal_step_matrix(tilted, 2),
        GolfSettings(max_iterations=2),
        np.random.default_rng(2),
    )
    assert all("creep" in f for f in r.faults)
    assert r.creep_um_per_s.min() > 1.0


def test_nan_state_raises(aesop):
    sim = FieldSim(aesop, np.zeros((1, 2)), sample_spine_params(aesop, 1, np.random.default_rng(0)))
    sim.data.qvel[sim.pivot_dof[0]] = np.nan
    with pytest.raises(SimulationError, match="NaN|BADQVEL"):
        sim.step(10)


# -- the command line ---------------------------------------------------------------------


@pytest.fixture(scope="module")
def aesop_allocation(tmp_path_factory):
    out = tmp_path_factory.mktemp("alloc") / "allocation"
    args = ["allocate", "--geometry", "4most-aesop", "--catalog", "poisson", "--field-deg", "0.3"]
    assert main([*args, "--seed", "1", "--no-progress", "--out", str(out)]) == 0
    return out


@pytest.mark.parametrize("backend, n", [("fast", 19), ("mujoco", 3)])
def test_position_command_writes_trajectories_and_report(aesop_allocation, tmp_path, backend, n):
    out = tmp_path / "pos"
    args = ["position", "--allocation", str(aesop_allocation), "--pass", "1", "--spines", str(n)]
    assert (
        main([*args, "--backend", backend, "--seed", "3", "--no-progress", "--out", str(out)]) == 0
    )
    t = np.load(out / "trajectories.npz")
    T = len(t["t"])
    assert t["tip_xyz_mm"].shape == (T, n, 3) and np.all(np.diff(t["t"]) > 0)
    assert t["pivot_xyz_mm"].shape == (n, 3) and t["spine"].shape == (n,)
    assert t["target_xy_mm"].shape == (n, 2)
    iters = t["requested_xy_mm"].shape[0]
    assert t["measured_xy_mm"].shape == (iters + 1, n, 2)
    report = json.loads((out / "positioning.json").read_text())
    tot = report["totals"]
    for key in ("instrument_seconds", "wall_seconds", "real_time_factor", "within_tolerance_pct"):
        assert key in tot
    assert report["spine_geometry"]["length_mm"] == 250.0
    assert len(report["spines"]) == n
    still = [i for i, s in enumerate(report["spines"]) if s["role"] != "allocated"]
    for i in still:  # parked spines are in the trajectories, standing still
        assert np.ptp(t["tip_xyz_mm"][:, i, :2], axis=0).max() < 1e-3
    moved = [i for i, s in enumerate(report["spines"]) if s["role"] == "allocated"]
    assert moved
    pivot = t["pivot_xyz_mm"][:, :2]
    for i in moved:
        s = report["spines"][i]
        assert s["iterations"] == len(s["move_error_fraction"]) >= 1
        assert s["overshoot_um"] >= 0.0
        # the first request is the golf point: on the line start -> target, D / (1 + e) out
        # (on rough hardware the step calibration before the field leaves a spine near home)
        start = t["measured_xy_mm"][0, i]
        want = start + (t["target_xy_mm"][i] - start) / 1.25
        assert np.hypot(*(t["requested_xy_mm"][0, i] - want)) < 1e-6
        assert np.hypot(*(start - pivot[i])) < 0.5  # the + and - bursts of 1.1 mm differ


def test_position_region_and_naive(aesop_allocation, tmp_path):
    out = tmp_path / "pos"
    args = ["position", "--allocation", str(aesop_allocation), "--pass", "1"]
    args += ["--region", "0", "0", "15", "--backend", "fast", "--scheme", "naive"]
    assert main([*args, "--no-progress", "--out", str(out)]) == 0
    report = json.loads((out / "positioning.json").read_text())
    assert report["parameters"]["scheme"] == "naive"
    pivots = np.load(out / "trajectories.npz")["pivot_xyz_mm"]
    assert np.hypot(pivots[:, 0], pivots[:, 1]).max() <= 15.0 + 1e-9


@pytest.mark.parametrize(
    "extra, match",
    [
        (["--pass", "9"], "--pass 9"),
        (["--pass", "1", "--spines", "0"], "--spines"),
        (["--pass", "1", "--region", "900", "900", "1"], "holds no spine"),
        (["--pass", "1", "--spine", "nope"], "unknown spine preset"),
        (["--pass", "1", "--fault", "broken:1"], "--fault"),
        (["--pass", "1", "--spines", "3", "--fault", "stuck:7"], "outside"),
        (["--pass", "1", "--tolerance-um", "-1"], "--tolerance-um"),
        (["--pass", "1", "--backend", "gpu"], "invalid choice"),
    ],
)
def test_position_bad_input_exit_2_and_no_output(aesop_allocation, tmp_path, capsys, extra, match):
    out = tmp_path / "pos"
    args = ["position", "--allocation", str(aesop_allocation), *extra, "--out", str(out)]
    assert main([*args, "--no-progress"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and match in err
    assert not out.exists()


@pytest.mark.parametrize(
    "name, text, match",
    [
        ("summary.json", "[1, 2]", "not a JSON object"),
        ("summary.json", "{not json", "unreadable"),
        ("allocation.fits", "not a FITS file", "unreadable FITS"),
    ],
)
def test_position_corrupt_allocation_files(aesop_allocation, tmp_path, capsys, name, text, match):
    broken = tmp_path / "broken"
    broken.mkdir()
    for f in ("summary.json", "homes.fits", "allocation.fits", "targets.fits"):
        (broken / f).write_bytes((aesop_allocation / f).read_bytes())
    (broken / name).write_text(text)
    args = ["position", "--allocation", str(broken), "--pass", "1", "--out", str(tmp_path / "o")]
    assert main([*args, "--backend", "fast", "--no-progress"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and match in err


def test_position_allocation_folder_with_missing_file(aesop_allocation, tmp_path, capsys):
    broken = tmp_path / "broken"
    broken.mkdir()
    for name in ("summary.json", "homes.fits"):
        (broken / name).write_bytes((aesop_allocation / name).read_bytes())
    args = ["position", "--allocation", str(broken), "--pass", "1", "--out", str(tmp_path / "o")]
    assert main(args) == 2
    assert "missing allocation.fits" in capsys.readouterr().err


def test_model_warnings_are_absent_in_a_field(aesop):
    sim = FieldSim(
        aesop, hex_patch_mm(9.542, 7), sample_spine_params(aesop, 7, np.random.default_rng(3))
    )
    sim.run([np.zeros(20, int)] * 7)
    assert all(w.number == 0 for w in sim.data.warning)
    assert isinstance(sim.model, mujoco.MjModel)


def test_three_axis_drive_positions(aesop):
    three = aesop.replace("drive", axes=3)
    run = run_patch(three, 2, 12, settings=GolfSettings(max_iterations=3))
    r = run.result
    start = np.hypot(*run.targets_mm.T) * 1e3
    assert np.all(run.final_error_um < 0.01 * start)
    assert not any(r.faults[i] for i in range(2) if r.converged[i])


def test_fast_model_refuses_a_preset_it_was_not_fitted_for(aesop):
    from allocator import InputError
    from echidna_sim.physics.fast_model import load_fast_model

    with pytest.raises(InputError, match="fit_fast_model.py"):
        load_fast_model(aesop.replace("contact", friction=0.3), 0.0)
    with pytest.raises(InputError, match="no fit at zenith 30"):
        load_fast_model(aesop, 30.0)
    assert load_fast_model(aesop.replace("nonideal", zenith_deg=60.0), 60.0)["zenith_deg"] == 60
