"""A compact patch of spines with a target for every one: the set-up of the positioning
validations (19-spine golf, golf versus naive, fast model versus MuJoCo) and the benchmark;
and ``step_drift``, the steps' drift in time on spines of either backend.

Targets are uniform over the patrol disc, from one seeded generator; non-idealities are the
preset's.  This bypasses the allocator on purpose: an allocation leaves some spines parked, and a
validation wants every spine to move.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from echidna_sim.hardware.metrology import Metrology, metrology_for
from echidna_sim.physics.calibration import measured_steps
from echidna_sim.physics.golf import GolfResult, GolfSettings, run_golf
from echidna_sim.physics.nonideal import sample_spine_params
from echidna_sim.physics.spine_model import SpinePreset

__all__ = ["hex_patch_mm", "patch_targets_mm", "PatchRun", "run_patch", "step_drift", "at_seconds",
           "measured_within"]  # fmt: skip


def hex_patch_mm(pitch_mm: float, n: int) -> np.ndarray:
    """The ``n`` hexagonal-lattice points nearest the origin (1, 7, 19, 61: full rings)."""
    rings = int(np.ceil(np.sqrt(n))) + 2
    i, j = np.meshgrid(np.arange(-rings, rings + 1), np.arange(-rings, rings + 1))
    x = pitch_mm * (i + 0.5 * j).ravel()
    y = pitch_mm * (np.sqrt(3) / 2 * j).ravel()
    r = np.round(np.hypot(x, y), 9)
    order = np.lexsort((np.arctan2(y, x), r))[:n]
    return np.stack([x[order], y[order]], axis=1)


def patch_targets_mm(n: int, patrol_mm: float, rng: np.random.Generator) -> np.ndarray:
    """Targets uniform over each spine's patrol disc, as offsets from home [n, 2]."""
    r = patrol_mm * np.sqrt(rng.random(n))
    phi = 2 * np.pi * rng.random(n)
    return np.stack([r * np.cos(phi), r * np.sin(phi)], axis=1)


@dataclass
class PatchRun:
    pivots_mm: np.ndarray
    targets_mm: np.ndarray
    result: GolfResult
    backend: object
    metrology: object = None  # the instrument's (None: the golf settings' Gaussian one)

    @property
    def final_error_um(self) -> np.ndarray:
        return np.hypot(*(self.result.true_xy_mm[-1] - self.targets_mm).T) * 1e3

    @property
    def frame_error_um(self) -> np.ndarray:
        """The final error in the metrology's frame, what golf controls: the true error plus
        the camera's static distortion at the tip (the true error without an instrument's
        metrology).  Patches of different sizes see different samples of the distortion, so
        move models are compared on this, not on ``final_error_um``."""
        end = self.result.true_xy_mm[-1]
        if self.metrology is not None:
            end = self.metrology.frame_xy_mm(end)
        return np.hypot(*(end - self.targets_mm).T) * 1e3

    def move_fractions(self) -> np.ndarray:
        return np.array([f for fs in self.result.move_error_fraction for f in fs])


def run_patch(
    preset: SpinePreset,
    n: int,
    seed: int,
    backend: str = "mujoco",
    settings: GolfSettings | None = None,
    faults: dict | None = None,
    ideal: bool = False,
) -> PatchRun:
    """Golf-position ``n`` spines of ``preset`` on random targets with ``backend``."""
    settings = settings or GolfSettings()
    seq = np.random.SeedSequence(seed)
    rng_targets, rng_params, rng_metro, rng_fast = (np.random.default_rng(s) for s in seq.spawn(4))
    pivots = hex_patch_mm(preset.geometry.pitch_mm, n)
    targets = patch_targets_mm(n, preset.geometry.patrol_radius_mm, rng_targets)
    if backend == "mujoco":
        from echidna_sim.physics.field import FieldSim
        from echidna_sim.physics.nonideal import apply_faults, ideal_spine_params
        from echidna_sim.physics.stepsize import nominal_step_matrix, weak_gain

        if ideal:
            params = apply_faults(ideal_spine_params(preset, n), faults, weak_gain(preset))
        else:
            params = sample_spine_params(preset, n, rng_params, faults, weak_gain(preset))
        sim = FieldSim(preset, pivots, params)
        nominal = nominal_step_matrix(preset, n)
    else:
        from echidna_sim.physics.fast_model import FastBackend, load_fast_model, nominal_from_fit

        fit = load_fast_model(preset, preset.nonideal.zenith_deg)
        sim = FastBackend(preset, pivots, fit, rng_fast, faults, ideal)
        nominal = nominal_from_fit(preset, fit, n)
    metrology = metrology_for(preset, pivots, rng_metro)
    result = run_golf(sim, targets, nominal, settings, rng_metro, metrology=metrology)
    return PatchRun(pivots, targets, result, sim, metrology)


def measured_within(result: GolfResult, targets_mm: np.ndarray, driven: np.ndarray,
                    tol_um: float, k: int) -> float:  # fmt: skip
    """Share of the ``driven`` spines whose last measurement up to iteration ``k`` is within
    ``tol_um`` of the target (a spine never measured is not)."""
    last = np.full((len(targets_mm), 2), np.nan)
    for m in result.measured_xy_mm[: k + 1]:
        ok = np.isfinite(m).all(axis=1)
        last[ok] = m[ok]
    err = np.nan_to_num(np.hypot(*(last - targets_mm).T) * 1e3, nan=np.inf)
    return float(np.mean(err[driven] <= tol_um))


def at_seconds(result: GolfResult, targets_mm: np.ndarray, driven: np.ndarray, tol_um: float,
               t_s: float, metrology=None) -> dict:  # fmt: skip
    """Where golf stood ``t_s`` seconds into the field (AESOP's "10 um in under 60 s"), as
    shares (%) of the ``driven`` spines [N] within ``tol_um`` of ``targets_mm`` [N, 2]:
    ``within``, as the last exposure up to then read them; ``frame``, in the metrology's
    frame then (the true position plus the camera's static distortion: the positioning error
    without an exposure's noise); ``converged``, stopped by golf as converged by then."""
    r = result
    k = int(np.sum(r.iteration_end_s <= t_s))  # iterations measured by then
    at = r.true_xy_mm[k] if metrology is None else metrology.frame_xy_mm(r.true_xy_mm[k])
    used = r.iterations_used
    moved_end = np.where(used > 0, r.iteration_end_s[np.maximum(used - 1, 0)], 0.0)
    return {
        "within": 100 * measured_within(r, targets_mm, driven, tol_um, k),
        "frame": 100 * float(np.mean(np.hypot(*(at - targets_mm).T)[driven] * 1e3 <= tol_um)),
        "converged": 100 * float(np.mean((r.converged & (moved_end <= t_s))[driven])),
    }


def step_drift(preset: SpinePreset, backend: str, n: int, hours: float = 24.0) -> float:
    """How much the steps drift in ``hours``: the std of the log change of each direction's
    step, each measured by a 200-cycle burst without metrology noise
    (``calibration.measured_steps``), on ``n`` spines of ``backend`` ("mujoco": drawn with
    the preset's spreads, seed 1; "fast": the preset's fitted fast model, seed 2)."""
    from echidna_sim.physics.fast_model import FastBackend, load_fast_model, nominal_from_fit
    from echidna_sim.physics.field import FieldSim
    from echidna_sim.physics.stepsize import weak_gain

    fit = load_fast_model(preset, 0.0)
    pivots = np.stack([np.arange(n) * 30.0, np.zeros(n)], axis=1)
    if backend == "mujoco":
        params = sample_spine_params(
            preset, n, np.random.default_rng(1), weak_gain=weak_gain(preset)
        )
        sim = FieldSim(preset, pivots, params)
    else:
        sim = FastBackend(preset, pivots, fit, np.random.default_rng(2))
    exact, nominal = Metrology(0.0, 0.0, np.random.default_rng(0)), nominal_from_fit(preset, fit, n)
    sizes = []
    for k in range(2):
        if k:
            sim.wait(hours * 3600.0)
        steps = measured_steps(sim, exact, nominal, np.ones(n, bool), 200, 0.02)
        sizes.append(np.linalg.norm(steps, axis=1))
    ok = (sizes[0] > 1.0) & (sizes[1] > 1.0)
    return float(np.std(np.log(sizes[1][ok] / sizes[0][ok])))
