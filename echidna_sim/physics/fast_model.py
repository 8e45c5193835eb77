"""The fast move model: a statistical model of each spine's steps, fitted from MuJoCo runs.

What MuJoCo shows (``fit_from_mujoco``): a spine's step per cycle in drive direction j is, to a
few nanometres from cycle to cycle (the largest scatter of any spine and coordinate is stored
as ``jitter_um``), a fixed vector ``s_j`` whose length and angle differ
from the design by the piezo gain, the +/- asymmetry, the axis angle error and the friction and
preload of that spine (which change how much the ball lags and slips), and whose length changes
linearly with the tip's offset in the patrol area.  The fit measures, on a MuJoCo field with the
preset's non-idealities, every spine's ``s_j`` at home and at two offsets, and stores:

* ``log_gain_mean`` [D] and ``log_gain_cov`` [D, D]: the log of |s_j| / nominal step, jointly
  (the directions of one axis share its piezo gain, so they are correlated);
* ``angle_sigma_rad`` [axes]: the spread of each axis's direction;
* ``position_gain_per_patrol``: the spread of the gradient of the gain over the patrol area
  (gain change per patrol radius of offset, as a 2-vector per spine);
* ``jitter_um``: the cycle-to-cycle scatter of a step.

The fast backend draws spines from that distribution and moves them analytically: a move of
``n1`` cycles in ``j1`` and ``n2`` in ``j2`` displaces the tip by ``n1 s_j1 + n2 s_j2`` with the
gains evaluated at the path's midpoint, plus jitter growing as sqrt(cycles); the path is the
straight line, sampled like the MuJoCo trajectories.  Faults are applied as in ``nonideal``.
``tests/test_positioning.py`` checks it against held-out MuJoCo runs (two-sample KS).
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

from allocator import InputError
from echidna_sim.data import models_dir
from echidna_sim.hardware.realism import WEAK_STEP_FRACTION
from echidna_sim.physics.calibration import design_step_matrix
from echidna_sim.physics.fast_rough import RoughSpines
from echidna_sim.physics.field import MoveRecord
from echidna_sim.physics.nonideal import WEAK_GAIN, nominal_axis_angles
from echidna_sim.physics.spine_model import SpinePreset

__all__ = [
    "FastBackend",
    "load_fast_model",
    "fast_model_path",
    "fit_from_mujoco",
    "nominal_from_fit",
    "same_fit",
]

FORMAT = "echidna-sim fast move model 1"


def fast_model_path(preset_name: str) -> Path:
    return models_dir() / "echidna_spine" / "fast" / f"{preset_name}.json"


def load_fast_model(preset: SpinePreset, zenith_deg: float) -> dict:
    """The fitted model of ``preset`` at ``zenith_deg`` (an error names the refit command)."""
    path = fast_model_path(preset.name)
    refit = (
        f"python scripts/fit_fast_model.py --spine {preset.name} (or its TOML file) "
        f"--zenith-deg {zenith_deg:g}"
    )
    if not path.is_file():
        raise InputError(f"no fast move model for spine {preset.name!r} ({path}); run: {refit}")
    try:
        data = json.loads(path.read_text())
    except ValueError as exc:
        raise InputError(f"{path}: unreadable fast move model ({exc}); run: {refit}") from None
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        raise InputError(f"{path}: not a fast move model of format {FORMAT!r}")
    fits = data.get("fits")
    if not isinstance(fits, list) or not all(_is_fit(f) for f in fits):
        raise InputError(f"{path}: malformed fits; run: {refit}")
    at_zenith = [f for f in fits if abs(f["zenith_deg"] - zenith_deg) < 1e-9]
    want = _without_zenith(preset.to_dict())
    for fit in at_zenith:
        if _without_zenith(fit["preset"]) == want:
            return fit
    if at_zenith:
        raise InputError(
            f"{path}: fitted for different values of spine preset {preset.name!r}; run: {refit}"
        )
    raise InputError(f"{path}: no fit at zenith {zenith_deg:g} deg; run: {refit}")


def nominal_from_fit(preset: SpinePreset, fit: dict, n: int) -> np.ndarray:
    """[n, 2, D] design step vectors (the calibration's start) from the fit's nominal step."""
    return design_step_matrix(fit["nominal_step_um"], preset.drive.axes, n)


_FIT_KEYS = ("preset", "zenith_deg", "nominal_step_um", "log_gain_mean", "log_gain_cov",
             "angle_sigma_rad", "position_gain_per_patrol", "jitter_um")  # fmt: skip


_ROUGH_KEYS = ("preset", "zenith_deg", "nominal_step_um", "step_vectors_um",
               "friction_slope_um", "burst_jitter_um", "position_gain_per_patrol")  # fmt: skip


def _is_fit(fit) -> bool:
    keys = _ROUGH_KEYS if isinstance(fit, dict) and fit.get("model") == "rough" else _FIT_KEYS
    return isinstance(fit, dict) and all(k in fit for k in keys)


def same_fit(a: dict, b: dict) -> bool:
    """Whether fits ``a`` and ``b`` are of the same physics: ``load_fast_model`` takes either
    for the other (the same zenith distance and preset, less what a fit does not depend on)."""
    return abs(a["zenith_deg"] - b["zenith_deg"]) < 1e-9 and _without_zenith(
        a["preset"]
    ) == _without_zenith(b["preset"])


def _without_zenith(d: dict) -> dict:
    """What a fit depends on: the preset less its zenith distance, its metrology (a fit of
    before realism levels has none: it is the ``ideal`` level's) and its gains' drift in time
    (the fit's bursts take no instrument time; the backend drifts at the preset's rate)."""
    out = {k: v for k, v in d.items() if k != "metrology"}
    if "realism" in out:
        out["realism"] = {k: v for k, v in out["realism"].items()
                          if k != "gain_drift_per_sqrt_hour"}  # fmt: skip
    out["nonideal"] = {k: v for k, v in d["nonideal"].items() if k != "zenith_deg"}
    if out.get("realism", {}).get("level", "ideal") == "ideal":
        out.pop("realism", None)  # every ideal level is the same physics
    return out


class FastBackend:
    """The move backend of ``golf.run_golf`` without physics: spines drawn from a fitted model."""

    def __init__(
        self,
        preset: SpinePreset,
        pivots_mm: np.ndarray,
        fit: dict,
        rng: np.random.Generator,
        faults: dict[str, list[int]] | None = None,
        ideal: bool = False,
        spread_scale: float = 1.0,
    ):
        """``spread_scale`` scales every fitted spread (gains, angles, gradients, jitter) about
        the fitted means: a named simplification for sensitivity studies, not a refit."""
        self.preset = preset
        self.pivots_mm = np.asarray(pivots_mm, float).reshape(-1, 2)
        self.n = n = len(self.pivots_mm)
        axes = preset.drive.axes
        self.patrol_mm = preset.geometry.patrol_radius_mm
        self.length_mm = preset.geometry.spine_length_mm
        self.rng = rng
        self.rough = None
        if fit.get("model") == "rough":
            self._init_rough(preset, fit, rng, faults, 0.0 if ideal else spread_scale)
            return
        step = fit["nominal_step_um"]
        mean = np.asarray(fit["log_gain_mean"])
        cov = np.asarray(fit["log_gain_cov"])
        if ideal:
            gains = np.ones((n, 2 * axes))
            angles = np.tile(nominal_axis_angles(axes), (n, 1))
            self.grad = np.zeros((n, 2))
            self.jitter_um = 0.0
        else:
            draw = rng.multivariate_normal(np.zeros(len(mean)), cov, size=n, method="cholesky")
            gains = np.exp(mean + spread_scale * draw)
            ang_sigma = spread_scale * np.asarray(fit["angle_sigma_rad"])
            angles = nominal_axis_angles(axes) + ang_sigma * rng.standard_normal((n, axes))
            g = np.asarray(fit["position_gain_per_patrol"])  # [M, 2] fitted spines' gradients
            self.grad = spread_scale * (
                g[rng.integers(0, len(g), n)] if len(g) else np.zeros((n, 2))
            )
            self.jitter_um = spread_scale * float(fit["jitter_um"])
        self.stuck = np.zeros(n, bool)
        for name, idx in (faults or {}).items():
            idx = np.asarray(idx, int)
            if name == "stuck":
                self.stuck[idx] = True
            elif name == "dead_axis":
                gains[idx, 0:2] = 0.0
            elif name == "weak":
                gains[idx] *= WEAK_GAIN
            else:
                raise InputError(f"unknown fault {name!r}")
        # step vectors at home [N, 2, D] (um per cycle)
        self.S = np.zeros((n, 2, 2 * axes))
        for a in range(axes):
            t = np.stack([np.cos(angles[:, a]), np.sin(angles[:, a])], axis=1)
            self.S[:, :, 2 * a] = step * gains[:, 2 * a, None] * t
            self.S[:, :, 2 * a + 1] = -step * gains[:, 2 * a + 1, None] * t
        self.S[self.stuck] = 0.0
        self._init_state(preset)

    def _init_state(self, preset: SpinePreset) -> None:
        self.tip_rel = np.zeros((self.n, 2))
        self.time_s = 0.0
        self.cycle_s = preset.drive.period_s
        self.halted = np.zeros(self.n, bool)
        self.events: list[dict] = []

    def _init_rough(self, preset, fit, rng, faults, spread_scale) -> None:
        """Spines drawn from a rough fit (``fast_rough.RoughSpines``); a weak spine's steps are
        ``WEAK_STEP_FRACTION`` of its own (``stepsize.weak_gain`` gives that in MuJoCo)."""
        self.rough = RoughSpines(fit, preset, self.n, rng, spread_scale)
        self.S = self.rough.S.copy()
        self.grad, self.jitter_um = self.rough.grad, self.rough.jitter_um
        self.stuck = np.zeros(self.n, bool)
        for name, idx in (faults or {}).items():
            idx = np.asarray(idx, int)
            if name == "stuck":
                self.stuck[idx] = True
            elif name == "dead_axis":
                self.S[idx, :, 0:2] = 0.0
            elif name == "weak":
                self.S[idx] *= WEAK_STEP_FRACTION
            else:
                raise InputError(f"unknown fault {name!r}")
        self.S[self.stuck] = 0.0
        self.rough.S = self.S
        self._init_state(preset)

    def wait(self, duration_s: float) -> None:
        """Instrument time without drive: at a rough level the gains drift."""
        if self.rough is not None:
            self.rough.wait(duration_s)

    def _xyz(self, rel: np.ndarray) -> np.ndarray:
        """Tip positions [..., N, 3] (mm) on the sphere of the spine length about the pivots."""
        r2 = np.sum(rel**2, axis=-1)
        z = np.sqrt(np.maximum(self.length_mm**2 - r2, 0.0))
        return np.concatenate([rel + self.pivots_mm, z[..., None]], axis=-1)

    def tips_rel_mm(self) -> np.ndarray:
        return self.tip_rel.copy()

    def tips_mm(self) -> np.ndarray:
        return self._xyz(self.tip_rel)

    def _displacement(self, dirs, counts, start) -> np.ndarray:
        rows = np.arange(self.n)
        disp = np.zeros((self.n, 2))
        # the rough steps of an interleaved move: each direction's own factor, the pair's, and
        # the settled extra
        effective = self.rough.effective_cycles(dirs, counts) if self.rough is not None else None
        for _ in range(2):  # gains at the path's midpoint, from the first estimate of the end
            mid = start + 0.5 * disp * 1e-3
            if effective is not None:
                f = self.rough.factors(mid, self.patrol_mm)
                d0, d1 = dirs[:, 0], dirs[:, 1]
                disp = (f[rows, d0] * effective[:, 0])[:, None] * self.S[rows, :, d0]
                disp += (f[rows, d1] * effective[:, 1])[:, None] * self.S[rows, :, d1]
                continue
            factor = np.clip(1 + np.sum(mid / self.patrol_mm * self.grad, axis=1), 0.0, None)
            disp = factor[:, None] * (
                counts[:, 0, None] * self.S[rows, :, dirs[:, 0]]
                + counts[:, 1, None] * self.S[rows, :, dirs[:, 1]]
            )
        total = counts.sum(axis=1)
        disp += self.jitter_um * np.sqrt(total)[:, None] * self.rng.standard_normal((self.n, 2))
        disp[self.stuck] = 0.0
        return disp * 1e-3

    def move(self, dirs: np.ndarray, counts: np.ndarray, record_every: int = 4) -> MoveRecord:
        t0 = time.perf_counter()
        counts = np.asarray(counts, int)
        start = self.tip_rel.copy()
        disp = self._displacement(np.asarray(dirs, int), counts, start)
        total = counts.sum(axis=1)
        n_cycles = int(total.max()) if self.n else 0
        marks = np.unique(np.r_[0, np.arange(record_every, n_cycles, record_every), n_cycles])
        frac = np.clip(marks[:, None] / np.maximum(total, 1)[None, :], 0.0, 1.0)  # [K, N]
        rel = start[None] + frac[:, :, None] * disp[None]
        self.tip_rel = start + disp
        self.time_s += n_cycles * self.cycle_s
        t = self.time_s - (n_cycles - marks) * self.cycle_s
        return MoveRecord(
            t=t,
            tip_xyz_mm=self._xyz(rel),
            cycles=total,
            wall_s=time.perf_counter() - t0,
            sim_s=n_cycles * self.cycle_s,
        )

    def rest(self, duration_s: float) -> MoveRecord:
        t0 = self.time_s
        self.time_s += duration_s
        xyz = self.tips_mm()
        return MoveRecord(
            t=np.array([t0, self.time_s]),
            tip_xyz_mm=np.stack([xyz, xyz]),
            cycles=np.zeros(self.n, int),
            wall_s=0.0,
            sim_s=duration_s,
        )


# -- fitting -------------------------------------------------------------------------------


def _measure_steps(sim, n_cycles: int) -> np.ndarray:
    """Mean step vector (um) of every spine in every direction at its present place [N, 2, D],
    and the per-cycle scatter; the spine ends near where it started (+ then - of each axis)."""
    n, nd = sim.n, 2 * sim.params.axes
    steps = np.zeros((n, 2, nd))
    jitter = []
    for j in range(nd):
        rec = sim.run([np.full(n_cycles, j)] * n, record_every=1)
        per = np.diff(rec.tip_xyz_mm[:, :, :2], axis=0) * 1e3  # [C, N, 2]
        steps[:, :, j] = per[1:].mean(axis=0)
        jitter.append(per[1:].std(axis=0).max())
    return steps, float(np.max(jitter))


def fit_from_mujoco(
    preset: SpinePreset,
    n_spines: int,
    seed: int,
    zenith_deg: float,
    n_gradient: int = 19,
    n_cycles: int = 12,
    offset_fraction: float = 0.6,
    workers: int = 1,
) -> dict:
    """Fit the fast model from MuJoCo fields with the preset's sampled non-idealities.

    The step vectors at home of ``n_spines`` spines give the gain and angle distributions; the
    first ``n_gradient`` of them are also moved open-loop to ``offset_fraction`` of the patrol
    radius along +x and +y and measured there, which gives their gain gradients.  At a rough
    realism level the fit is ``fast_rough.fit_rough``'s (on ``workers`` processes).
    """
    from echidna_sim.physics.field import FieldSim
    from echidna_sim.physics.nonideal import sample_spine_params
    from echidna_sim.physics.stepsize import nominal_step_matrix, nominal_step_um

    t0 = time.perf_counter()
    rng = np.random.default_rng(seed)
    pitch = preset.geometry.pitch_mm
    pivots = np.stack([np.arange(n_spines) * pitch, np.zeros(n_spines)], axis=1)
    if not preset.realism.applied().is_ideal:
        from echidna_sim.physics.fast_rough import fit_rough
        from echidna_sim.physics.stepsize import threshold_fraction, weak_gain

        params = sample_spine_params(preset, n_spines, rng, weak_gain=weak_gain(preset))
        rough = fit_rough(preset, params, pivots, zenith_deg, n_gradient, offset_fraction,
                          workers=workers)  # fmt: skip
        return rough | {
            "preset": preset.to_dict(),
            "zenith_deg": float(zenith_deg),
            "seed": int(seed),
            "n_spines": int(n_spines),
            "n_gradient": int(min(n_gradient, n_spines)),
            "nominal_step_um": nominal_step_um(preset),
            "threshold_fraction": threshold_fraction(preset),
            "weak_gain": weak_gain(preset),
            "wall_s": time.perf_counter() - t0,
        }
    params = sample_spine_params(preset, n_spines, rng)
    sim = FieldSim(preset, pivots, params, zenith_deg=zenith_deg)
    step = nominal_step_um(preset)
    nominal = nominal_step_matrix(preset, n_spines)
    home, jitter = _measure_steps(sim, n_cycles)
    events = len(sim.events)
    k = min(n_gradient, n_spines)
    sub = FieldSim(preset, pivots[:k], params.subset(np.arange(k)), zenith_deg=zenith_deg)
    home_sub = home[:k]
    offset_mm = offset_fraction * preset.geometry.patrol_radius_mm
    patrol = preset.geometry.patrol_radius_mm
    offsets, changes = [], []
    for direction in (0, 2):  # the + directions of axes 0 and 1 (90 or 120 deg apart)
        out_len = np.linalg.norm(home_sub[:, :, direction], axis=1)
        n_go = np.rint(offset_mm * 1e3 / np.maximum(out_len, 1e-3)).astype(int)
        sub.run([np.full(c, direction) for c in n_go], record_every=64)
        here = sub.tips_rel_mm()
        there, _ = _measure_steps(sub, n_cycles)
        ratio = np.linalg.norm(there, axis=1) / np.linalg.norm(home_sub, axis=1)
        offsets.append(here / patrol)
        changes.append(np.median(ratio, axis=1) - 1.0)  # the gain change at this offset
        back = direction + 1
        back_len = np.linalg.norm(there[:, :, back], axis=1)
        n_back = np.rint(np.linalg.norm(here, axis=1) * 1e3 / np.maximum(back_len, 1e-3))
        sub.run([np.full(int(c), back) for c in n_back], record_every=64)
    # gain change = offset . gradient at both offsets: a 2 x 2 system per spine
    basis = np.stack(offsets, axis=1)  # [k, 2 offsets, 2 coords]
    rhs = np.stack(changes, axis=1)  # [k, 2]
    solvable = np.abs(np.linalg.det(basis)) > 1e-3
    grads = np.zeros((k, 2))
    grads[solvable] = np.linalg.solve(basis[solvable], rhs[solvable][:, :, None])[:, :, 0]
    events += len(sub.events)
    log_gain = np.log(np.linalg.norm(home, axis=1) / step)
    angles = []
    for a in range(preset.drive.axes):
        nominal_angle = np.arctan2(nominal[:, 1, 2 * a], nominal[:, 0, 2 * a])
        got = np.arctan2(home[:, 1, 2 * a] - home[:, 1, 2 * a + 1],
                         home[:, 0, 2 * a] - home[:, 0, 2 * a + 1])  # fmt: skip
        angles.append(np.angle(np.exp(1j * (got - nominal_angle))))
    return {
        "preset": preset.to_dict(),
        "zenith_deg": float(zenith_deg),
        "seed": int(seed),
        "n_spines": int(n_spines),
        "n_gradient": int(k),
        "nominal_step_um": step,
        "log_gain_mean": log_gain.mean(axis=0).tolist(),
        "log_gain_cov": np.cov(log_gain, rowvar=False).tolist(),
        "angle_sigma_rad": [float(np.std(a)) for a in angles],
        "position_gain_per_patrol": grads.tolist(),
        "jitter_um": jitter,
        "contact_events": events,
        "wall_s": time.perf_counter() - t0,
    }
