"""Iterative positioning with metrology: the paper's golf scheme (Figure 1b) and the naive one
(Figure 1a), as a controller over any move backend (MuJoCo field or the fast move model).

Golf: from the measured tip ``P`` towards the target ``T`` (distance ``D``) the request is
``R = (T - P) / (1 + e)``, so that the target lies on the edge of the uncertainty circle of
radius ``e |R|`` centred on the requested position, on the line ``PT``: the spine cannot overshoot.
Naive: ``R = T - P``.  ``golf_moves = k > 0`` shortens only the first k moves and aims later ones
straight at the target (the paper's text: "the first two moves ... are deliberately made
shorter"); the default 0 shortens every move, as Figure 1b's caption and the allocator's
envelopes (``allocator/envelopes.py``) assume.

Every iteration all spines that still need it move at once, then the metrology measures every
tip (Gaussian noise per axis, random dropouts: a spine not seen is not moved that iteration),
and the step calibration learns from what it saw (on rough hardware where the spine is: a
Kalman filter over the patrol area, ``calibration.StepCalibration``, which there starts from
the steps an instrument measured before the night, drifted since: ``measured_steps``).  A
spine stops when its measured error is within the tolerance less a noise margin (``stop_um``),
or at the iteration limit.

Faults are detected from the metrology, as an instrument would:

* ``stuck``: commanded motion of over 30 um gives none, twice, and the spine was never seen to
  move;
* ``dead_axis:k``: a spine that does move achieves under ``DEAD_RATIO`` of the commanded cycles
  in a direction of axis k;
* ``weak``: the median achievement over directions lies from ``DEAD_RATIO`` to ``WEAK_RATIO``;
* ``no_progress``: the error is not reduced in three iterations and is above the tolerance (a
  spine held just inside the tolerance by step quantisation counts as converged);
* ``creep``: drift while resting, extrapolated over a metrology exposure, above
  ``creep_tol_um``, after up to ``SETTLE_RESTS`` more half-settles for tips still ringing on
  the seat's compliance (rough realism levels; a creeping tip still drifts after them all);
* ``not_converged``: the iteration limit came first; contact faults come from the backend.

A direction's achievement is the measured displacement solved in the basis of the move's two
design step vectors, summed over the moves where that direction carried at least
``EVIDENCE_SHARE`` of the cycles (so a non-orthogonal other axis's cross-talk stays small).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
from tqdm import tqdm

from allocator.params import check_fields, param
from echidna_sim.hardware.metrology import Metrology
from echidna_sim.physics.calibration import StepCalibration, capped_counts, measured_steps

__all__ = ["GolfSettings", "GolfResult", "run_golf", "Metrology"]

SCHEMES = ("golf", "naive")
EVIDENCE_SHARE = 0.3
DEAD_RATIO = 0.1  # a direction achieving under this fraction of its commanded cycles is dead
WEAK_RATIO = 0.5  # a spine whose median achievement is under this is weak
SETTLE_RESTS = 8  # further half-settles at most while a tip still drifts (rings)


@dataclass(frozen=True)
class GolfSettings:
    """The controller and its metrology; every field is a parameter (``allocator.params``)."""

    scheme: str = param("golf", "golf shortens each move by the error fraction; naive does not",
                        choices=SCHEMES)  # fmt: skip
    error_fraction: float = param(0.25, "golf's e: each move is shortened by this fraction of it "
                                  "(the controller's, not the envelopes')", gt=0, lt=1)  # fmt: skip
    tolerance_um: float = param(10.0, "a spine is done when its tip is this close to its target",
                                unit="um", gt=0)  # fmt: skip
    max_iterations: int = param(12, "metrology-and-move iterations at most", ge=1)
    metrology_noise_um: float = param(2.0, "rms per axis of one tip measurement", unit="um", ge=0)
    dropout: float = param(0.01, "chance a tip is not measured in one exposure", ge=0, lt=1)
    metrology_s: float = param(3.0, "exposure, centroiding and planning per iteration",
                               unit="s", ge=0)  # fmt: skip
    settle_ms: float = param(10.0, "simulated rest after each move (the creep check)",
                             unit="ms", gt=0)  # fmt: skip
    creep_tol_um: float = param(1.0, "tip drift during the rest that counts as creep",
                                unit="um", gt=0)  # fmt: skip
    record_every: int = param(4, "trajectory sample every this many drive cycles", ge=1)
    stop_margin_sigma: float = param(2.0, "stop at a measured error <= tolerance - this x noise",
                                     ge=0)  # fmt: skip
    golf_moves: int = param(0, "shorten only the first K moves (the paper's text: 2); 0 = every "
                            "move, as the allocator's envelopes assume", ge=0)  # fmt: skip
    cycle_cap_factor: float = param(2.0, "a move runs at most this many times the cycles the "
                                    "design steps need, so that a weak or stalled spine does "
                                    "not hold the whole field's move", gt=1)  # fmt: skip
    field_cap_factor: float = param(1.0, "on rough hardware, an iteration's move lasts at most "
                                    "this many times the longest move the design steps plan in "
                                    "it; a slower spine goes on in the next iteration",
                                    gt=0)  # fmt: skip
    rough_cycle_cap_factor: float = param(4.0, "the same cap on rough hardware, where healthy "
                                          "steps spread further below the design's (AESOP: 5% "
                                          "of directions under 36% of it)", gt=1)  # fmt: skip
    step_variation: float = param(0.10, "on rough hardware, how much a step differs (rms, of "
                                  "itself) between far places in the patrol area, as the "
                                  "calibration believes; 0: one average, as ideal", ge=0,
                                  lt=1)  # fmt: skip
    step_correlation_mm: float = param(2.0, "on rough hardware, the tip travel over which a "
                                       "step changes by that much", unit="mm", gt=0)  # fmt: skip
    calibration_cycles: int = param(200, "on rough hardware, each direction's burst in the "
                                    "step calibration before the field (0: the design's "
                                    "steps)", ge=0)  # fmt: skip
    calibration_age_h: float = param(12.0, "on rough hardware, the gains' drift time from that "
                                     "calibration to the field", unit="h", ge=0)  # fmt: skip

    def __post_init__(self):
        check_fields(self)

    @property
    def stop_um(self) -> float:
        """The measured error at which a spine stops: the tolerance less the noise margin, so
        that the true error is within tolerance with ~98% confidence per axis."""
        return self.stop_for(self.metrology_noise_um)

    def stop_for(self, noise_um: float) -> float:
        """``stop_um`` for a metrology of ``noise_um`` rms per axis."""
        return max(self.tolerance_um - self.stop_margin_sigma * noise_um,
                   0.25 * self.tolerance_um)  # fmt: skip


@dataclass
class GolfResult:
    settings: GolfSettings
    requested_xy_mm: np.ndarray  # [I, N, 2] requested tip positions, offsets from home (NaN: idle)
    measured_xy_mm: np.ndarray  # [I + 1, N, 2] metrology after each iteration (0: start)
    true_xy_mm: np.ndarray  # [I + 1, N, 2]
    cycles: np.ndarray  # [I, N] cycles driven
    move_error_fraction: list  # per spine: |actual - requested| / |requested| of each move
    move_length_um: list  # per spine: |requested| of each move
    iterations_used: np.ndarray  # [N]
    converged: np.ndarray  # [N] measured error within tolerance
    faults: list  # per spine: detected faults
    creep_um_per_s: np.ndarray  # [N] largest drift rate seen at rest
    in_first_circle: np.ndarray  # [N] later positions stayed in the first error circle (+ tol)
    overshoot_um: np.ndarray  # [N] furthest travel beyond the target along home -> target
    t_s: np.ndarray  # [T] instrument time of each trajectory sample
    tip_xyz_mm: np.ndarray  # [T, N, 3]
    iteration_end_s: np.ndarray  # [I] instrument time at the end of each iteration's metrology
    instrument_s: float
    sim_s: float
    wall_s: float
    events: list = field(default_factory=list)
    metrology_s_per_step: float = 0.0  # instrument time of one metrology step


def _requests(
    settings: GolfSettings, meas: np.ndarray, target: np.ndarray, moves_made: np.ndarray
) -> np.ndarray:
    delta = target - meas
    if settings.scheme == "naive":
        return delta
    short = np.ones(len(delta), bool)
    if settings.golf_moves > 0:
        short = moves_made < settings.golf_moves
    return np.where(short[:, None], delta / (1.0 + settings.error_fraction), delta)


def run_golf(
    backend,
    targets_mm: np.ndarray,
    nominal_steps_um: np.ndarray,
    settings: GolfSettings,
    rng: np.random.Generator,
    progress: bool = False,
    metrology=None,
) -> GolfResult:
    """Position ``backend``'s spines on ``targets_mm`` [N, 2] (offsets from home; NaN: stay).

    ``nominal_steps_um`` [N, 2, D] is the design step matrix the calibration starts from.
    ``metrology`` (``metrology.InstrumentMetrology``) is the instrument's; without it the
    settings' Gaussian metrology (``metrology_noise_um``, ``dropout``, ``metrology_s``) measures,
    drawing from ``rng``.  The controller assumes the metrology's ``noise_um``.  A backend with
    a ``wait(seconds)`` lives through the metrology's time (its gains drift).
    """
    t_wall = time.perf_counter()
    n = backend.n
    drive = np.isfinite(targets_mm).all(axis=1)
    metro = metrology or Metrology(
        settings.metrology_noise_um, settings.dropout, rng, settings.metrology_s
    )
    noise_um = metro.noise_um
    rough = getattr(backend, "rough", None) is not None  # ideal: the controller of before
    # rough steps differ over the patrol area: learn them where the spine is (Kalman)
    local = rough and settings.step_variation > 0  # else one average step (RLS)
    start = nominal_steps_um  # rough: the steps as calibrated before the field, then drifted
    if rough and settings.calibration_cycles > 0:
        start = measured_steps(backend, metro, nominal_steps_um, drive,
                               settings.calibration_cycles, settings.settle_ms * 1e-3)  # fmt: skip
        metro.reset_clock()
        backend.wait(settings.calibration_age_h * 3600.0)
    cal = StepCalibration(nominal_steps_um, noise_um, start_um=start, **({
        "forgetting": 1.0, "variation": settings.step_variation,
        "correlation_mm": settings.step_correlation_mm} if local else {}))  # fmt: skip
    design = StepCalibration(nominal_steps_um, noise_um)  # never learns: the design's plan
    step_nominal = np.linalg.norm(nominal_steps_um, axis=1)  # [N, D]
    # the longest useful move is under the patrol radius; a weak spine must not stall the field
    max_cycles = int(1.5 * backend.patrol_mm * 1e3 / max(step_nominal.min(), 1e-3))
    tol_mm = settings.stop_for(noise_um) * 1e-3
    field_cap = settings.field_cap_factor if rough else None  # the field's time box
    cycle_cap = settings.rough_cycle_cap_factor if rough else settings.cycle_cap_factor
    wait = getattr(backend, "wait", None)
    n_measured = int(drive.sum())

    def measure(true_xy):
        out = metro.measure(true_xy)
        if wait is not None:
            wait(metro.elapsed_s - elapsed[0])
        elapsed[0] = metro.elapsed_s
        return out

    elapsed = [0.0]
    metro.set_fibres(n_measured)
    creep_limit = settings.creep_tol_um / max(metro.seconds_per_step, 1e-3)  # um/s

    true = [backend.tips_rel_mm()]
    meas = [measure(true[0])]
    samples_t, samples_xyz = [], []
    t_sim0 = backend.time_s

    def keep(rec, skip_first=False):
        k = 1 if skip_first else 0  # a rest's first sample repeats the move's last
        samples_t.append(rec.t[k:] - t_sim0 + metro.elapsed_s)
        samples_xyz.append(rec.tip_xyz_mm[k:])

    requested, cycles_hist, iter_end = [], [], []
    fractions, lengths, faults = ([[] for _ in range(n)] for _ in range(3))
    stopped = ~drive.copy()  # spines no longer driven (done, faulted, or never)
    converged = np.zeros(n, bool)
    iterations = np.zeros(n, int)
    strikes = np.zeros(n, int)
    n_dirs = nominal_steps_um.shape[2]
    achieved, commanded = np.zeros((n, n_dirs)), np.zeros((n, n_dirs))
    moved_ever = np.zeros(n, bool)
    best_err = np.full(n, np.inf)
    stale = np.zeros(n, int)
    creep = np.zeros(n)
    first_circle = np.full((n, 3), np.nan)  # centre x, y and radius of each spine's first circle
    in_circle = np.ones(n, bool)
    last = meas[0].copy()  # last valid measurement of each spine
    reach = np.linalg.norm(np.nan_to_num(targets_mm - true[0]), axis=1)
    approach = np.nan_to_num(targets_mm - true[0]) / np.maximum(reach, 1e-12)[:, None]
    overshoot = np.full(n, -np.inf)  # furthest travel beyond the target along home -> target
    bar = tqdm(total=settings.max_iterations, desc="positioning", unit="iter", disable=not progress)
    for _ in range(settings.max_iterations):
        err = np.linalg.norm(targets_mm - last, axis=1)
        newly = drive & ~stopped & (err <= tol_mm)
        converged |= newly
        stopped |= newly
        seen = np.isfinite(meas[-1]).all(axis=1)
        go = ~stopped & seen & np.isfinite(last).all(axis=1) & ~backend.halted
        if not go.any() and not (~stopped & ~backend.halted).any():
            break
        req = np.full((n, 2), np.nan)
        req[go] = _requests(settings, last[go], targets_mm[go], iterations[go])
        dirs, counts = cal.plan(np.nan_to_num(req) * 1e3, max_cycles)
        planned = design.plan(np.nan_to_num(req) * 1e3, max_cycles)[1]  # idle: no request
        counts = capped_counts(counts, planned, cycle_cap, field_cap)
        counts[~go] = 0
        starts = true[-1]
        rec = backend.move(dirs, counts, record_every=settings.record_every)
        keep(rec)
        mid = backend.rest(0.5 * settings.settle_ms * 1e-3)
        end = backend.rest(0.5 * settings.settle_ms * 1e-3)
        keep(mid, skip_first=True)
        keep(end, skip_first=True)
        rate = _drift_rate(end)
        # a tip ringing on the seat's compliance settles: rest on while any drifts (a creeping
        # one still drifts after them all; the rigid seat does not ring)
        for _ in range(SETTLE_RESTS if rough else 0):
            if not (rate > creep_limit).any():
                break
            more = backend.rest(0.5 * settings.settle_ms * 1e-3)
            keep(more, skip_first=True)
            rate = _drift_rate(more)
        creep = np.maximum(creep, rate)
        now_true = backend.tips_rel_mm()
        now = measure(now_true)
        true.append(now_true)
        meas.append(now)
        requested.append(last + req)  # requested positions (offsets from home); NaN: not moved
        cyc = np.zeros(n, int)
        cyc[go] = counts[go].sum(axis=1)
        cycles_hist.append(cyc)
        iter_end.append(backend.time_s - t_sim0 + metro.elapsed_s)
        iterations[go] += 1
        moved_true = now_true - starts
        for i in np.nonzero(go)[0]:
            length = float(np.linalg.norm(req[i]) * 1e3)
            lengths[i].append(length)
            miss = float(np.linalg.norm(moved_true[i] - req[i]) * 1e3)
            fractions[i].append(miss / length if length > 0 else 0.0)
        # the first error circle (Figure 1b) and whether later positions stay in it
        first = go & np.isnan(first_circle[:, 0])
        centre = last + np.nan_to_num(req)  # the requested position (Figure 1b)
        first_circle[first, :2] = centre[first]
        first_circle[first, 2] = settings.error_fraction * np.linalg.norm(req[first], axis=1)
        has = np.isfinite(first_circle[:, 0])
        dist = np.linalg.norm(now_true - first_circle[:, :2], axis=1)
        in_circle &= ~has | (dist <= first_circle[:, 2] + settings.tolerance_um * 1e-3)
        along = np.sum((now_true - true[0]) * approach, axis=1)
        overshoot = np.maximum(overshoot, np.where(drive, along - reach, -np.inf))
        # learn the steps from what the metrology saw
        ok = go & np.isfinite(now).all(axis=1) & ~backend.halted
        idx = np.nonzero(ok)[0]
        full = np.zeros((len(idx), cal.S.shape[2]))
        full[np.arange(len(idx)), dirs[idx, 0]] += counts[idx, 0]
        full[np.arange(len(idx)), dirs[idx, 1]] += counts[idx, 1]
        moved_meas = (now[idx] - last[idx]) * 1e3
        expected = np.einsum("kij,kj->ki", cal.nominal[idx], full)
        cal.update(idx, full, moved_meas)
        rows = np.arange(len(idx))
        basis = np.stack([cal.nominal[idx, :, dirs[idx, 0]], cal.nominal[idx, :, dirs[idx, 1]]],
                         axis=2)  # fmt: skip
        alpha = np.linalg.solve(basis, moved_meas[:, :, None])[:, :, 0]
        # evidence on a direction only from moves where it carried at least EVIDENCE_SHARE of
        # the cycles: the cross-talk of a non-orthogonal other axis then stays a few percent
        share = counts[idx] / np.maximum(counts[idx].sum(axis=1), 1)[:, None]
        for c in range(2):
            w = share[:, c] >= EVIDENCE_SHARE
            np.add.at(achieved, (idx[w], dirs[idx[w], c]), alpha[rows[w], c])
            np.add.at(commanded, (idx[w], dirs[idx[w], c]), counts[idx[w], c])
        _detect(
            settings, idx, moved_meas, expected, achieved, commanded, strikes, moved_ever,
            faults, stopped,
        )  # fmt: skip
        valid = np.isfinite(now).all(axis=1)
        last[valid] = now[valid]
        new_err = np.linalg.norm(targets_mm - last, axis=1)
        improving = new_err < best_err - 0.5 * tol_mm
        stale = np.where(ok & ~improving, stale + 1, np.where(improving, 0, stale))
        best_err = np.minimum(best_err, new_err)
        for i in np.nonzero(ok & (stale >= 3) & ~stopped)[0]:
            stopped[i] = True  # quantisation and noise can hold a spine just above the margin
            if new_err[i] <= settings.tolerance_um * 1e-3:
                converged[i] = True
            else:
                faults[i].append("no_progress")
        bar.update(1)
    bar.close()
    err = np.linalg.norm(targets_mm - last, axis=1)
    newly = drive & ~stopped & (err <= tol_mm)
    converged |= newly
    for i in np.nonzero(drive & ~converged)[0]:
        if not faults[i]:
            faults[i].append("not_converged")
    for e in backend.events:
        faults[e["spine"]].append(e["kind"])
    for i in np.nonzero(creep > creep_limit)[0]:
        faults[i].append("creep")
    instrument_s = (backend.time_s - t_sim0) + metro.elapsed_s
    return GolfResult(
        settings=settings,
        requested_xy_mm=np.array(requested).reshape(-1, n, 2),
        measured_xy_mm=np.array(meas),
        true_xy_mm=np.array(true),
        cycles=np.array(cycles_hist).reshape(-1, n),
        move_error_fraction=fractions,
        move_length_um=lengths,
        iterations_used=iterations,
        converged=converged,
        faults=faults,
        creep_um_per_s=creep,
        in_first_circle=in_circle,
        overshoot_um=np.where(np.isfinite(overshoot), np.maximum(overshoot, 0.0) * 1e3, 0.0),
        t_s=np.concatenate(samples_t) if samples_t else np.zeros(0),
        tip_xyz_mm=np.concatenate(samples_xyz) if samples_xyz else np.zeros((0, n, 3)),
        iteration_end_s=np.array(iter_end),
        instrument_s=float(instrument_s),
        sim_s=float(backend.time_s - t_sim0),
        wall_s=time.perf_counter() - t_wall,
        events=list(backend.events),
        metrology_s_per_step=float(metro.seconds_per_step),
    )


def _drift_rate(rec) -> np.ndarray:
    """Each tip's drift rate over a rest (um/s)."""
    drift = np.linalg.norm(rec.tip_xyz_mm[-1, :, :2] - rec.tip_xyz_mm[0, :, :2], axis=1)
    return drift * 1e3 / max(rec.sim_s, 1e-12)


def _detect(
    settings, idx, moved, expected, achieved, commanded, strikes, moved_ever, faults, stopped
):
    """Fault detection from the metrology (see the module docstring).

    ``achieved / commanded`` [N, D] are, per drive direction, the cycles' worth of nominal step
    the spine really moved (the measured displacement solved in the basis of the two nominal
    step vectors of each move) over the cycles commanded, summed over its moves.
    """
    sigma = max(settings.metrology_noise_um, 0.1) * np.sqrt(2.0)
    exp_len = np.linalg.norm(expected, axis=1)
    got = np.linalg.norm(moved, axis=1)
    frozen = (exp_len > 30.0) & (got < np.maximum(4 * sigma, 0.1 * exp_len))
    strikes[idx] = np.where(frozen, strikes[idx] + 1, 0)
    moved_ever[idx] |= (exp_len > 30.0) & ~frozen
    axes = commanded.shape[1] // 2
    for i in idx:
        if stopped[i]:
            continue
        used = commanded[i] >= 20
        ratio = achieved[i] / np.maximum(commanded[i], 1)
        if strikes[i] >= 2 and not moved_ever[i]:
            faults[i].append("stuck")  # frozen twice, and never seen to move
            stopped[i] = True
            continue
        if not used.any():
            continue
        for a in range(axes):
            mine = used[2 * a : 2 * a + 2]
            dead = (ratio[2 * a : 2 * a + 2][mine] < DEAD_RATIO).any()
            if dead and moved_ever[i] and f"dead_axis:{a}" not in faults[i]:
                faults[i].append(f"dead_axis:{a}")
                stopped[i] = True
        median = float(np.median(ratio[used]))
        weak = DEAD_RATIO <= median < WEAK_RATIO
        if weak and not any(f.startswith(("dead_axis", "weak")) for f in faults[i]):
            faults[i].append("weak")
