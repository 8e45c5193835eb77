"""Realism levels: the seat's Mindlin threshold, burst scatter, gravity, drift, the failure
population and the instrument's metrology in golf (``echidna_sim/hardware``)."""

import dataclasses

import numpy as np
import pytest

from allocator import AllocationConfig
from echidna_sim.design import load_design, load_spine_preset
from echidna_sim.hardware.failures import draw_failures, on_hardware
from echidna_sim.hardware.realism import LEVELS, WEAK_STEP_FRACTION, mindlin_stiffness_n_per_m
from echidna_sim.physics.field import FieldSim
from echidna_sim.physics.nonideal import ideal_spine_params, sample_spine_params
from echidna_sim.physics.stepsize import (
    burst_scatter,
    commissioned_drive_scale,
    drive_response,
    measure_step,
    nominal_step_um,
    threshold_fraction,
    weak_gain,
)


def at(name: str, level: str, **values):
    return load_spine_preset(name).replace("realism", level=level, **values)


@pytest.fixture(scope="module")
def aesop_hw():
    return at("aesop", "hardware")


def test_levels_apply_their_share_of_the_design():
    r = load_design("fmos").spine.realism
    assert r.level == "hardware" and set(LEVELS) == {"ideal", "nominal", "hardware"}
    assert r.applied() == r
    nominal = r.at("nominal").applied()
    assert nominal.weak_rate == pytest.approx(0.5 * r.weak_rate)
    assert nominal.friction_cycle_sigma == pytest.approx(0.5 * r.friction_cycle_sigma)
    assert nominal.seat == "mindlin" and nominal.effective_modulus_gpa == r.effective_modulus_gpa
    ideal = r.at("ideal").applied()
    assert ideal.seat == "rigid" and ideal.weak_rate == 0 and ideal.friction_map_sigma == 0


def test_mindlin_stiffness_reaches_the_friction_limit_at_gross_slip():
    r = load_design("4most-aesop").spine.realism
    n, radius, mu = 0.5, 4e-3, 0.25
    a = (3 * n * radius / (4 * r.effective_modulus_gpa * 1e9)) ** (1 / 3)  # Hertz
    assert 15e-6 < a < 30e-6  # a steel ball on a ceramic pad at 0.5 N: ~20 um
    k = mindlin_stiffness_n_per_m(n, radius, r)
    gross_slip_m = 3 * mu * n / (16 * r.effective_shear_modulus_gpa * 1e9 * a)  # Mindlin
    assert mu * n / k == pytest.approx(gross_slip_m, rel=1e-12)


def test_ideal_level_is_the_rigid_seat_of_before():
    ideal = at("aesop", "ideal")
    m = measure_step(ideal, cycles=12)
    assert m.step_um == pytest.approx(5.6243, abs=2e-4)  # docs/validation.md, before levels
    assert abs(m.step_um - m.reference_step_um) / m.reference_step_um < 2e-3
    rough = FieldSim(at("aesop", "hardware"), np.zeros((1, 2)), ideal_spine_params(ideal, 1))
    plain = FieldSim(ideal, np.zeros((1, 2)), ideal_spine_params(ideal, 1))
    assert rough.model.nv == plain.model.nv + 2 and plain.rough is None  # the pad's two slides


def test_no_step_below_the_threshold_and_linear_above(aesop_hw):
    full = drive_response(aesop_hw, [1.0])[0]
    low = drive_response(aesop_hw, [0.2, 0.3, 0.4])
    assert np.all(np.abs(low) < 0.03 * full)
    f = np.array([0.7, 0.8, 0.9, 1.0, 1.1])
    steps = drive_response(aesop_hw, f)
    slope, icpt = np.polyfit(f, steps, 1)
    assert slope > 0 and np.max(np.abs(steps - (slope * f + icpt))) < 0.08 * full  # 5.0%
    t = threshold_fraction(aesop_hw)
    assert 0.4 < t < 0.55  # the bench: no motion below ~40-47% of full drive
    assert -icpt / slope - 0.1 < t < -icpt / slope + 0.01  # slightly convex above it
    assert threshold_fraction(at("aesop", "ideal")) < 0.05  # the rigid seat: its dead zone only


@pytest.mark.parametrize("design", ["4most-aesop", "desi-echidna", "despec-mohawk", "fmos"])
def test_the_drive_is_commissioned_to_the_design_step(design):
    """The design's full drive is the one at which its nominal spine steps the design's step on
    the compliant seat (within the value's 3 digits), and nothing at ``ideal``."""
    p = load_spine_preset(design)
    hardware = p.replace("realism", level="hardware")
    scale = commissioned_drive_scale(hardware)
    assert p.realism.full_drive_scale == pytest.approx(scale, abs=6e-4)
    design_step = nominal_step_um(p.replace("realism", level="ideal"))
    assert drive_response(hardware, [1.0])[0] == pytest.approx(design_step, rel=0.01)
    ideal = p.replace("realism", level="ideal")
    assert ideal.realism.applied().full_drive_scale == 1.0
    assert ideal.full_drive_um == ideal.drive.amplitude_um
    assert 0.2 < threshold_fraction(hardware) < 0.75


def test_a_drive_that_cannot_reach_its_design_step_is_a_bad_input(monkeypatch):
    import echidna_sim.physics.stepsize as stepsize
    from allocator import InputError

    monkeypatch.setattr(stepsize, "drive_response", lambda p, f: np.zeros(len(f)))  # no step
    with pytest.raises(InputError, match="no full drive steps the design"):
        stepsize.commissioned_drive_scale(at("aesop", "hardware"))
    assert stepsize.commissioned_drive_scale(at("aesop", "ideal")) == 1.0  # the rigid seat


def test_bursts_repeat_to_percent_at_full_drive_and_worse_near_threshold(aesop_hw):
    full = burst_scatter(aesop_hw, 1.0)
    near = burst_scatter(aesop_hw, threshold_fraction(aesop_hw) + 0.12)
    assert 0.005 < full < 0.07  # the bench: 1-3% intrinsic, 2-7% as measured
    assert near > 3 * full


def test_gravity_takes_more_of_the_uphill_step_on_the_compliant_seat():
    def ratio(level):
        p = at("aesop", level, friction_cycle_sigma=0.0, friction_map_sigma=0.0,
               amplitude_jitter_sigma=0.0)  # fmt: skip
        p = p.replace("nonideal", zenith_deg=60.0)
        sim = FieldSim(p, np.array([[0.0, 0.0], [100.0, 0.0]]), ideal_spine_params(p, 2))
        x0 = sim.tips_rel_mm()[:, 0]
        sim.run([np.zeros(20, int), np.ones(20, int)], record_every=20)  # +x and -x
        sim.rest(0.03)
        up, down = (sim.tips_rel_mm()[:, 0] - x0) * np.array([1, -1])
        return up / down

    ideal, hardware = ratio("ideal"), ratio("hardware")
    assert 0.5 < ideal < 1.0  # gravity along +x: the uphill step is smaller
    assert hardware < 0.5 * ideal


def test_gains_drift_as_a_random_walk(aesop_hw):
    p = sample_spine_params(aesop_hw, 400, np.random.default_rng(2))
    sim = FieldSim(aesop_hw, np.stack([np.arange(400) * 20.0, np.zeros(400)], 1), p)
    for _ in range(4):
        sim.wait(6 * 3600.0)
    sd = np.std(sim.rough.log_gain_drift)
    assert sd == pytest.approx(aesop_hw.realism.gain_drift_per_sqrt_hour * np.sqrt(24), rel=0.1)
    again = FieldSim(aesop_hw, sim.pivots_mm[:10], p.subset(np.arange(10)))
    for _ in range(4):
        again.wait(6 * 3600.0)
    assert np.array_equal(again.rough.log_gain_drift, sim.rough.log_gain_drift[:10])


def test_failure_population_rates_over_many_seeds():
    r = load_design("fmos").spine.realism
    xy = np.stack(np.meshgrid(np.arange(40.0), np.arange(50.0)), -1).reshape(-1, 2) * 7.2
    counts = {"weak": 0, "stuck": 0, "mounts": 0}
    seeds = 200
    for seed in range(seeds):
        pop = draw_failures(r, xy, np.random.default_rng(seed))
        counts["weak"] += len(pop.weak)
        counts["stuck"] += len(pop.stuck)
        counts["mounts"] += len(pop.locked)
        for g in pop.locked:
            assert len(g) == r.mount_lock_spines
            assert np.max(np.hypot(*(xy[g] - xy[g[0]]).T)) < 2.01 * 7.2  # neighbours
        assert not set(pop.weak) & set(pop.known_dead)
    n = seeds * len(xy)
    for key, rate in (("weak", r.weak_rate), ("mounts", r.mount_lock_rate)):
        expected = rate * n
        assert abs(counts[key] - expected) < 4 * np.sqrt(expected) + 0.01 * expected, key
    assert counts["stuck"] == 0  # FMOS: none stuck on its own
    more = dataclasses.replace(r, weak_rate=2 * r.weak_rate)
    a = draw_failures(r, xy, np.random.default_rng(9))
    b = draw_failures(more, xy, np.random.default_rng(9))
    assert set(a.weak) <= set(b.weak)  # nested
    ideal = draw_failures(r.at("ideal"), xy, np.random.default_rng(9))
    assert len(ideal.weak) == len(ideal.known_dead) == 0


def test_known_dead_spines_reach_the_allocator_as_disabled():
    base = AllocationConfig(geometry="fmos", catalog="poisson", field_deg=0.5, seed=3)
    dead = set()
    for seed in range(1, 30):
        cfg, hw = on_hardware(dataclasses.replace(base, seed=seed))
        assert set(hw["known_dead"]) <= set(cfg.disabled)
        assert set(cfg.disabled) == set(hw["known_dead"])
        dead |= set(hw["known_dead"])
    assert dead  # some seed breaks a mount
    cfg, hw = on_hardware(base, "ideal")
    assert cfg.disabled == () and hw["known_dead"] == [] and hw["realism"] == "ideal"
    assert on_hardware(dataclasses.replace(base, geometry="desi-thetaphi"))[1] is None


def test_a_weak_spine_steps_a_tenth_of_its_design_step(aesop_hw):
    g = weak_gain(aesop_hw)
    assert threshold_fraction(aesop_hw) < g < 1
    weak = drive_response(aesop_hw, [g])[0] / drive_response(aesop_hw, [1.0])[0]
    assert weak == pytest.approx(WEAK_STEP_FRACTION, abs=0.04)


def test_mujoco_seat_against_its_independent_coulomb_mindlin_reference(aesop_hw):
    """The compliant seat has no closed form: MuJoCo is checked against the 1-D model of
    ``coulomb.compliant_reference_steps_um`` (pad on the Mindlin spring, Coulomb friction,
    fixed-step integration).  At the design's 10 us they agree through the threshold and
    within 10% at full drive, where MuJoCo's step converges on the reference as the time step
    shrinks (docs/model.md).  The seat travels the amplitudes given (the driver's scale at
    1)."""
    quiet = aesop_hw.replace("realism", friction_map_sigma=0.0, friction_cycle_sigma=0.0,
                             amplitude_jitter_sigma=0.0, full_drive_scale=1.0)  # fmt: skip
    for amplitude in (0.06, 0.07, 0.08, 0.1):
        m = measure_step(quiet.replace("drive", amplitude_um=amplitude), cycles=10)
        assert not m.events
        rel = abs(m.step_um - m.reference_step_um) / m.reference_step_um
        if amplitude < 0.09:
            assert abs(m.step_um - m.reference_step_um) < 0.1, amplitude
        else:
            assert rel < 0.10
            full = rel
    fine = measure_step(quiet.replace("contact", timestep_s=2.5e-6), cycles=10)
    rel_fine = abs(fine.step_um - fine.reference_step_um) / fine.reference_step_um
    assert rel_fine < 0.04 and rel_fine < 0.5 * full


def test_a_pad_carried_by_the_carriage_falls_short_of_the_reference(aesop_hw):
    """The modelling error the seat had (docs/model.md), kept for
    ``scripts/study_seat_reference.py``: a pad jerked with the carriage's prescribed velocity
    jumps steps 15-20% short of the reference at full drive, whatever the time step."""
    quiet = aesop_hw.replace("realism", friction_map_sigma=0.0, friction_cycle_sigma=0.0,
                             amplitude_jitter_sigma=0.0, full_drive_scale=1.0)  # fmt: skip
    for dt in (1e-5, 2.5e-6):
        m = measure_step(quiet.replace("contact", timestep_s=dt), cycles=10,
                         pad_velocity="carried")  # fmt: skip
        assert m.step_um < 0.9 * m.reference_step_um
    with pytest.raises(ValueError, match="pad_velocity"):
        FieldSim(quiet, np.zeros((1, 2)), ideal_spine_params(quiet, 1), pad_velocity="jerked")


def test_fast_model_follows_mujoco_at_the_hardware_level(aesop_hw):
    """The fast model refitted on the rough physics against held-out MuJoCo spines (seed
    202; the fit used seed 7): the same golf, metrology and realism, on 30 fast patches of the
    same size (golf's field time box follows the field's longest plan); two-sample KS, final
    errors in the metrology's frame, as the patches see different samples of its distortion."""
    from scipy.stats import ks_2samp

    from echidna_sim.physics.patch import run_patch

    mujoco = run_patch(aesop_hw, 7, 202, backend="mujoco")
    fast = [run_patch(aesop_hw, 7, 1000 + k, backend="fast") for k in range(30)]
    assert mujoco.result.metrology_s_per_step == fast[0].result.metrology_s_per_step == 5.0
    fast_moves = np.concatenate([f.move_fractions() for f in fast])
    fast_frame = np.concatenate([f.frame_error_um for f in fast])
    for a, b in ((mujoco.move_fractions(), fast_moves), (mujoco.frame_error_um, fast_frame)):
        assert ks_2samp(a, b).pvalue > 1e-3
    assert np.median(mujoco.move_fractions()) > 0.05  # rougher than the rigid seat's 0.037


def test_the_failure_population_reaches_positioning():
    from allocator import run_allocation
    from echidna_sim.artifacts import allocation_of
    from echidna_sim.physics.golf import GolfSettings
    from echidna_sim.physics.position import PositionConfig, positioning_dict, run_position

    for seed in range(1, 200):
        base = AllocationConfig(geometry="fmos", catalog="poisson", field_deg=0.3, seed=seed)
        cfg, hw = on_hardware(base)
        if hw["failures"]["weak"] and hw["known_dead"]:
            break
    run = run_allocation(cfg)
    alloc = allocation_of(run, {"hardware": hw})
    assert alloc.summary["hardware"] == hw
    golf = GolfSettings(max_iterations=7, tolerance_um=12.0, metrology_noise_um=3.0)
    pcfg = PositionConfig(allocation="(memory)", backend="fast", seed=1, golf=golf)
    pos = run_position(pcfg, allocation=alloc)
    assert any("metrology_noise_um given" in w for w in pos.warnings)  # the design's measures
    sel = pos.selection
    dead = np.isin(sel.spine, hw["known_dead"])
    assert dead.any() and np.all(sel.role[dead] == "disabled")
    weak = np.flatnonzero(np.isin(sel.spine, hw["failures"]["weak"]))
    report = positioning_dict(pos)
    assert report["hardware"]["failures"]["weak"] == weak.tolist()
    for i in weak:
        assert "weak" in report["spines"][i]["faults_injected"]
        if sel.role[i] == "allocated":
            assert not pos.result.converged[i] or report["spines"][i]["faults"]
    m = report["hardware"]["metrology"]
    assert m["camera"] == "gantry" and m["seconds_per_step"] == pytest.approx(
        m["exposure_s"] + m["fibre_s"] * int(np.sum(sel.role == "allocated"))
    )


def test_a_stalled_spine_cannot_hold_the_field():
    """Golf's cap: a move runs at most ``cycle_cap_factor`` times the cycles the design plan
    needs (two cycles of rounding allowed); a plan within it is untouched."""
    from echidna_sim.physics.calibration import capped_counts as _capped

    design = np.array([[100, 50], [10, 0], [40, 40]])
    learned = np.array([[120, 60], [900, 0], [400, 100]])  # the last two learned a tiny step
    out = _capped(learned, design, 2.0)
    assert out[0].tolist() == [120, 60]
    assert out[1].sum() <= 22 and out[2].sum() <= 162 and out[2, 0] > out[2, 1]
    # the field's time box: no move outlasts the longest design plan of the field
    boxed = _capped(learned, design, 2.0, field=1.0)
    assert boxed.sum(axis=1).max() <= 152 and boxed[1].sum() == out[1].sum()
    assert boxed[0].sum() > 145 and boxed[2].sum() > 145  # both still move, for the whole box


def test_the_rough_calibration_learns_the_step_where_the_spine_is():
    """A spine whose step is 40% smaller near its target than on the long way there: after one
    short move there the Kalman filter plans with the local step (within 10%), while RLS with
    exponential forgetting still believes the average of the long moves (over 20% off)."""
    from echidna_sim.physics.calibration import StepCalibration, design_step_matrix

    nominal = design_step_matrix(5.0, 2, 1)
    far = nominal * 1.1  # the step along the way out
    near = nominal * 0.6  # the step where the target is
    kalman = StepCalibration(nominal, 2.0, forgetting=1.0, variation=0.1, correlation_mm=2.0)
    rls = StepCalibration(nominal, 2.0)
    idx = np.array([0])
    rng = np.random.default_rng(3)
    for cal in (kalman, rls):
        for n, steps in ((1200, far), (300, far), (20, near)):
            counts = np.array([[n, 0, 0, 0]], float)
            moved = np.einsum("kij,kj->ki", steps, counts) + 2.0 * rng.standard_normal((1, 2))
            cal.update(idx, counts, moved)
    local = np.linalg.norm(near[0, :, 0])
    assert abs(kalman.step_sizes_um()[0, 0] / local - 1) < 0.1
    assert abs(rls.step_sizes_um()[0, 0] / local - 1) > 0.2
    # an unused direction keeps its prior: the filter widens, it does not invent
    assert kalman.step_sizes_um()[0, 2] == pytest.approx(5.0)


def test_golf_on_rough_hardware_learns_locally_and_lets_slow_spines_move():
    """A whole AESOP field on the fast backend at the hardware level: with the local (Kalman)
    calibration and the rough cycle cap, the later moves err less and more spines are within
    10 um after six iterations than with one average step and the ideal cap."""
    from allocator import AnnealSettings, run_allocation
    from echidna_sim.artifacts import allocation_of
    from echidna_sim.physics.golf import GolfSettings
    from echidna_sim.physics.position import PositionConfig, run_position

    base = AllocationConfig(geometry="4most-aesop", catalog="poisson", field_deg=0.6, seed=2,
                            anneal=AnnealSettings(trials_per_sp=100))  # fmt: skip
    cfg, hw = on_hardware(base)
    alloc = allocation_of(run_allocation(cfg), {"hardware": hw})
    out = {}
    for name, golf in (("local", GolfSettings(max_iterations=6)),
                       ("average", GolfSettings(max_iterations=6, step_variation=0.0,
                                                rough_cycle_cap_factor=2.0))):  # fmt: skip
        pcfg = PositionConfig(allocation="(memory)", backend="fast", seed=2, golf=golf)
        pos = run_position(pcfg, allocation=alloc)
        driven = pos.selection.role == "allocated"
        later = [f[k] for f, d in zip(pos.result.move_error_fraction, driven, strict=True)
                 if d for k in range(2, len(f))]  # fmt: skip
        out[name] = (np.median(later), np.mean(pos.result.converged[driven]))
    assert out["local"][0] < 0.9 * out["average"][0]  # 0.76 here (0.69-0.82 over seeds 2-4)
    assert out["local"][1] > out["average"][1] + 0.03


def test_golf_starts_from_the_steps_measured_before_the_field(aesop_hw):
    """On rough hardware golf's calibration starts from the steps measured before the field (a
    burst per direction, seen by the instrument's metrology), drifted since: the measurement
    agrees with a noise-free one of the same bursts, its exposures are not the field's, and the
    first moves err far less than moves planned with the design's steps."""
    from echidna_sim.hardware.metrology import Metrology, metrology_for
    from echidna_sim.physics.calibration import measured_steps
    from echidna_sim.physics.fast_model import FastBackend, load_fast_model, nominal_from_fit
    from echidna_sim.physics.golf import GolfSettings, run_golf

    n = 60
    fit = load_fast_model(aesop_hw, 0.0)
    pivots = np.stack([np.arange(n) * aesop_hw.geometry.pitch_mm, np.zeros(n)], axis=1)
    nominal = nominal_from_fit(aesop_hw, fit, n)
    drive = np.ones(n, bool)
    steps = {}
    for name, metro in (("instrument", metrology_for(aesop_hw, pivots, np.random.default_rng(4))),
                        ("exact", Metrology(0.0, 0.0, np.random.default_rng(4)))):  # fmt: skip
        backend = FastBackend(aesop_hw, pivots, fit, np.random.default_rng(3))
        steps[name] = measured_steps(backend, metro, nominal, drive, 200, 0.01)
    size = {k: np.linalg.norm(v, axis=1) for k, v in steps.items()}
    ok = np.isfinite(size["instrument"]) & (size["exact"] > 0.5)
    assert ok.mean() > 0.9  # dropouts keep the design's vector
    assert np.percentile(np.abs(size["instrument"][ok] / size["exact"][ok] - 1), 95) < 0.03  # 1.4%
    assert np.percentile(size["exact"] / 5.6, 5) < 0.6  # slow directions the design misses (0.35)

    rng = np.random.default_rng(5)
    radius = aesop_hw.geometry.patrol_radius_mm * np.sqrt(rng.uniform(0.1, 0.6, n))
    angle = rng.uniform(0, 2 * np.pi, n)
    targets = np.stack([radius * np.cos(angle), radius * np.sin(angle)], axis=1)
    first = {}
    for cycles in (200, 0):
        backend = FastBackend(aesop_hw, pivots, fit, np.random.default_rng(3))
        metro = metrology_for(aesop_hw, pivots, np.random.default_rng(4))
        settings = GolfSettings(max_iterations=2, calibration_cycles=cycles)
        r = run_golf(backend, targets, nominal, settings, np.random.default_rng(6), metrology=metro)
        assert metro.exposures == len(r.measured_xy_mm) == 3  # the calibration's are not counted
        assert r.iteration_end_s[0] > 2 * metro.seconds_per_step == 10.0
        first[cycles] = np.median([f[0] for f in r.move_error_fraction if f])
    assert first[200] < 0.75 * first[0]  # 0.14 against 0.20 here (MuJoCo's patch: 0.13, 0.19)


def test_the_fast_model_drifts_as_mujoco(aesop_hw):
    """The piezo's gain drift scales the seat's amplitude; near the threshold the step drifts
    more than the gain (AESOP's about 2.5 times). The fast model's steps drift as MuJoCo's over
    a day (std of the log change of each direction's step; 15.5% and 15.6% on 24 and 400
    spines; a factor on the step alone gave 10.6%)."""
    from echidna_sim.physics.patch import step_drift

    mujoco, fast = step_drift(aesop_hw, "mujoco", 12), step_drift(aesop_hw, "fast", 400)
    gain = aesop_hw.realism.gain_drift_per_sqrt_hour * np.sqrt(24.0)
    assert mujoco > 1.8 * gain and fast > 1.8 * gain  # the threshold amplifies the gain's drift
    assert 0.75 < fast / mujoco < 1.33
