"""Measure the stick-slip step of one spine in MuJoCo, beside the rigid-Coulomb reference.

The step is what the tip moves per sawtooth cycle along the driven axis, measured from the
simulated tip; the first cycle (the ball catching up with the first ramp) is reported apart and
left out of the mean and scatter.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from allocator import InputError
from allocator.params import ParameterError
from echidna_sim.hardware.realism import WEAK_STEP_FRACTION
from echidna_sim.physics.calibration import design_step_matrix
from echidna_sim.physics.coulomb import compliant_reference_steps_um, reference_steps_um
from echidna_sim.physics.field import FieldSim
from echidna_sim.physics.nonideal import WEAK_GAIN, ideal_spine_params
from echidna_sim.physics.spine_model import SpinePreset

__all__ = [
    "StepMeasurement",
    "measure_step",
    "reference_for",
    "spine_constants",
    "drive_response",
    "threshold_fraction",
    "ONSET_STEP_FRACTION",
    "commissioned_drive_scale",
    "weak_gain",
    "burst_scatter",
]


@dataclass
class StepMeasurement:
    preset: str
    axis: str
    reverse: bool
    cycles: int
    friction: float
    preload_n: float
    amplitude_um: float
    ramp_ms: float
    return_ms: float
    rate_hz: float
    timestep_s: float
    step_um: float  # mean tip step per cycle after the first, signed along the axis
    step_urad: float
    scatter_um: float  # standard deviation over cycles
    first_step_um: float
    steps_um: np.ndarray
    reference_step_um: float  # rigid-Coulomb reference, same geometry and waveform
    seat_velocity_error: float
    events: list
    wall_s: float
    sim_s: float

    def to_dict(self) -> dict:
        out = dict(self.__dict__)
        out["steps_um"] = [float(v) for v in self.steps_um]
        rel = (
            abs(self.step_um - self.reference_step_um) / abs(self.reference_step_um)
            if self.reference_step_um
            else None
        )
        out["relative_difference_to_reference"] = rel
        out["real_time_factor"] = self.sim_s / self.wall_s if self.wall_s > 0 else None
        out["valid"] = not self.events
        return out


def spine_constants(sim: FieldSim, spine: int = 0, axis: int = 0) -> dict:
    """Inertia about the pivot (drive-normal axis), mass and centre-of-mass height, from MuJoCo."""
    import mujoco

    m, d = sim.model, sim.data
    full = np.zeros((m.nv, m.nv))
    mujoco.mj_fullM(m, d, full)
    dof = sim.pivot_dof[spine] + (1 if axis == 0 else 0)  # x drive rotates about y
    body = m.body(f"s{spine}_spine").id
    mass = float(m.body_subtreemass[body])
    com_z = float(d.subtree_com[body][2] - d.xpos[body][2])
    g = np.asarray(m.opt.gravity, float)
    g_along = g[0] if axis == 0 else g[1]
    return {
        "inertia_kgm2": float(full[dof, dof]),
        "mass_kg": mass,
        "com_height_m": com_z,
        "gravity_k_sin_nm": -mass * com_z * g[2],
        "gravity_k_cos_nm": mass * com_z * g_along,
    }


def reference_for(
    sim: FieldSim, amplitude_um: float, n_cycles: int, reverse: bool, axis: int = 0
) -> np.ndarray:
    """Reference steps (um) for spine 0 of ``sim`` driven along ``axis`` (0 = x, 1 = y) with its
    friction, preload and waveform: the rigid seat's, or the compliant seat's at a rough
    realism level (its per-cycle scatter left out)."""
    c = spine_constants(sim, axis=axis)
    dt = sim.model.opt.timestep
    p = sim.params
    a_um = sim.realism.full_drive_scale * amplitude_um
    a_um = max(a_um - p.dead_zone_um[0], 0.0) * p.gain[0, 2 * axis]
    if sim.rough is not None and np.isfinite(sim.rough.shear_stiffness_n_per_m[0]):
        m = sim.model
        return compliant_reference_steps_um(
            c["inertia_kgm2"], sim.radius_mm * 1e-3, float(p.friction[0]),
            float(p.preload_n[0]), float(sim.rough.shear_stiffness_n_per_m[0]),
            float(m.body_subtreemass[m.body("s0_seat").id]),
            float(m.dof_damping[sim.pivot_dof[0]]), c["gravity_k_sin_nm"],
            c["gravity_k_cos_nm"], sim.length_mm * 1e-3, a_um * 1e-6, sim.n_slow * dt,
            sim.n_fast * dt, sim.n_dwell * dt, n_cycles, reverse=reverse,
        )  # fmt: skip
    return reference_steps_um(
        c["inertia_kgm2"],
        sim.radius_mm * 1e-3,
        float(p.friction[0]),
        float(p.preload_n[0]),
        c["gravity_k_sin_nm"],
        c["gravity_k_cos_nm"],
        sim.length_mm * 1e-3,
        a_um * 1e-6,
        sim.n_slow * dt,
        sim.n_fast * dt,
        sim.n_dwell * dt,
        n_cycles,
        reverse=reverse,
    )


def measure_step(
    preset: SpinePreset,
    *,
    axis: str = "x",
    reverse: bool = False,
    cycles: int = 20,
    prescribe: str = "phase",
    with_reference: bool = True,
    pad_velocity: str = "continuous",
) -> StepMeasurement:
    """Drive one ideal spine (no spreads) of ``preset`` for ``cycles`` cycles along ``axis``
    (``pad_velocity``: ``FieldSim``'s)."""
    if axis not in ("x", "y"):
        raise ParameterError("axis", f"must be x or y, got {axis!r}")
    if not (isinstance(cycles, int) and 2 <= cycles <= 100000):
        raise ParameterError("cycles", f"must be an integer from 2 to 100000, got {cycles!r}")
    params = ideal_spine_params(preset, 1)
    params.dead_zone_um[:] = preset.nonideal.dead_zone_um
    sim = FieldSim(preset, np.zeros((1, 2)), params, prescribe=prescribe,
                   pad_velocity=pad_velocity)  # fmt: skip
    if preset.drive.axes == 3 and axis == "y":
        raise ParameterError(
            "axis", "y needs a two-axis drive; this preset has three axes at 120 deg"
        )
    direction = np.array([0 if axis == "x" else 2])
    k = 0 if axis == "x" else 1
    rec = sim.run([np.full(cycles, direction[0])], record_every=1, reverse=reverse)
    along = rec.tip_xyz_mm[:, 0, k] * 1e3
    steps = np.diff(along)
    if with_reference:
        ref = reference_for(sim, preset.drive.amplitude_um, cycles, reverse, axis=k)
        ref_step = float(np.mean(ref[1:]))
    else:
        ref_step = float("nan")
    d, c = preset.drive, preset.contact
    return StepMeasurement(
        preset=preset.name,
        axis=axis,
        reverse=reverse,
        cycles=cycles,
        friction=c.friction,
        preload_n=c.preload_n,
        amplitude_um=preset.full_drive_um,
        ramp_ms=d.ramp_ms,
        return_ms=d.return_ms,
        rate_hz=d.rate_hz,
        timestep_s=c.timestep_s,
        step_um=float(np.mean(steps[1:])),
        step_urad=float(np.mean(steps[1:]) / (preset.geometry.spine_length_mm * 1e-3)),
        scatter_um=float(np.std(steps[1:])),
        first_step_um=float(steps[0]),
        steps_um=steps,
        reference_step_um=ref_step,
        seat_velocity_error=sim.max_seat_velocity_error,
        events=rec.events,
        wall_s=rec.wall_s,
        sim_s=rec.sim_s,
    )


def nominal_step_um(preset: SpinePreset) -> float:
    """The design step (um per cycle at the tip) of an ideal spine of ``preset``: the
    rigid-Coulomb reference for its geometry, friction, preload, waveform and dead zone; with
    the seat's Mindlin compliance, its MuJoCo mean step at full drive."""
    key = repr(preset)
    if key not in _NOMINAL_CACHE and preset.realism.applied().seat == "mindlin":
        # no closed form with the seat's compliance: the mean step of its mechanism, as a
        # bench would measure it (``drive_response``, no scatter or spreads)
        _NOMINAL_CACHE[key] = float(drive_response(preset, [1.0])[0])
    if key not in _NOMINAL_CACHE:
        params = ideal_spine_params(preset, 1)
        params.dead_zone_um[:] = preset.nonideal.dead_zone_um
        sim = FieldSim(preset, np.zeros((1, 2)), params, zenith_deg=0.0)
        steps = reference_for(sim, preset.drive.amplitude_um, 12, reverse=False)
        _NOMINAL_CACHE[key] = float(np.mean(steps[2:]))
    return _NOMINAL_CACHE[key]


_NOMINAL_CACHE: dict[str, float] = {}


def nominal_step_matrix(preset: SpinePreset, n: int) -> np.ndarray:
    """[n, 2, D] design step vectors per drive direction, the calibration's starting point."""

    return design_step_matrix(nominal_step_um(preset), preset.drive.axes, n)


def _quiet(preset: SpinePreset) -> SpinePreset:
    """``preset`` at its realism level with no scatter: the mean response of its mechanism."""
    return preset.replace("realism", friction_map_sigma=0.0, friction_cycle_sigma=0.0,
                          amplitude_jitter_sigma=0.0, gain_drift_per_sqrt_hour=0.0)  # fmt: skip


def drive_response(preset: SpinePreset, fractions, cycles: int = 12) -> np.ndarray:
    """Mean tip step per cycle (um, +x, after the first cycle) of one spine of ``preset`` with
    no spreads or scatter, at each fraction of the full drive amplitude (all in one field)."""
    quiet = _quiet(preset)
    fractions = np.asarray(fractions, float)
    n = len(fractions)
    pivots = np.stack([np.arange(n) * 100.0, np.zeros(n)], axis=1)  # far apart: independent
    sim = FieldSim(quiet, pivots, ideal_spine_params(quiet, n), zenith_deg=0.0)
    amp = fractions * quiet.drive.amplitude_um
    rec = sim.run([np.zeros(cycles, int)] * n, amplitude_um=amp, record_every=1)
    steps = np.diff(rec.tip_xyz_mm[:, :, 0], axis=0) * 1e3
    return steps[2:].mean(axis=0)


# the share of the full drive's step that counts as motion (the bench's "no motion below")
ONSET_STEP_FRACTION = 0.02


def _response_curve(preset: SpinePreset) -> tuple[np.ndarray, np.ndarray]:
    """The measured response on a grid of 0.01 of full drive (steps made monotonic: the seat's
    response is slightly bumpy), cached per quiet preset."""
    key = repr(_quiet(preset))
    if key not in _CURVE_CACHE:
        gains = np.linspace(0.0, 1.0, 101)
        _CURVE_CACHE[key] = gains, np.maximum.accumulate(drive_response(preset, gains))
    return _CURVE_CACHE[key]


_CURVE_CACHE: dict[str, tuple[np.ndarray, np.ndarray]] = {}


def _first_reaching(gains: np.ndarray, steps: np.ndarray, want: float) -> float:
    """The drive at which the monotonic ``steps`` first reach ``want`` (linear interpolation)."""
    first = int(np.argmax(steps >= want))
    if first == 0:
        return float(gains[0])
    lo, hi, s_lo, s_hi = gains[first - 1], gains[first], steps[first - 1], steps[first]
    return float(lo + (want - s_lo) / max(s_hi - s_lo, 1e-12) * (hi - lo))


def threshold_fraction(preset: SpinePreset) -> float:
    """The fraction of full drive below which the spine does not step: the lowest at which its
    step reaches ``ONSET_STEP_FRACTION`` of the full drive's, in its measured response (the
    rigid seat: its dead zone).  Above it the compliant seat's response is roughly linear and
    slightly convex.  1 for a spine that does not step at full drive."""
    gains, steps = _response_curve(preset)
    if steps[-1] <= 0:
        return 1.0
    return _first_reaching(gains, steps, ONSET_STEP_FRACTION * steps[-1])


def commissioned_drive_scale(preset: SpinePreset, rtol: float = 1e-3) -> float:
    """The full drive, as a multiple of the design's ``[drive]`` amplitude, at which a nominal
    spine of ``preset`` on its compliant seat steps the design's step (the rigid seat's
    ``nominal_step_um``): how an instrument's driver is set at commissioning, since the seat's
    threshold takes part of the design amplitude.  Secant iterations on the measured response
    (linear above the threshold); 1 for the rigid seat."""
    base = preset.replace("realism", full_drive_scale=1.0)
    if base.realism.applied().seat == "rigid":
        return 1.0
    want = nominal_step_um(base.replace("realism", level="ideal"))
    f = [1.0, 1.3]
    s = list(drive_response(base, f))
    for _ in range(8):
        if abs(s[-1] - want) <= rtol * want or s[-1] == s[-2]:
            break
        f.append(f[-1] + (want - s[-1]) * (f[-1] - f[-2]) / (s[-1] - s[-2]))
        s.append(float(drive_response(base, [f[-1]])[0]))
    if abs(s[-1] - want) > 0.01 * want:
        raise InputError(f"spine preset {preset.name!r}: no full drive steps the design's "
                         f"{want:.3g} um (last {s[-1]:.3g} um at {f[-1]:.3g})")  # fmt: skip
    return float(f[-1])


def weak_gain(preset: SpinePreset) -> float:
    """The piezo gain of a weak spine.  With the rigid seat, ``WEAK_GAIN`` (its steps are that
    fraction of the design's, as before realism levels); with the seat's compliance, the gain
    whose steps are ``realism.WEAK_STEP_FRACTION`` of the design's, interpolated in its
    measured response (soft just above the threshold)."""
    if preset.realism.applied().seat == "rigid":
        return WEAK_GAIN
    gains, steps = _response_curve(preset)
    return _first_reaching(gains, steps, WEAK_STEP_FRACTION * steps[-1])


def burst_scatter(preset: SpinePreset, fraction: float, bursts: int = 8, seed: int = 5,
                  rest_s: float = 0.02) -> float:  # fmt: skip
    """Relative scatter (std / mean) of the tip travel of ``bursts`` 10-cycle bursts at
    ``fraction`` of full drive, one spine drawn with the preset's spreads (``seed``), at rest
    for ``rest_s`` between bursts: the bench's repeatability, without metrology noise."""
    from echidna_sim.physics.nonideal import sample_spine_params

    p = sample_spine_params(preset.replace("nonideal", zenith_deg=0.0), 1,
                            np.random.default_rng(seed))  # fmt: skip
    sim = FieldSim(preset, np.zeros((1, 2)), p)
    amp = fraction * preset.drive.amplitude_um
    lengths = []
    for _ in range(bursts):
        start = sim.tips_rel_mm()[0]
        sim.run([np.zeros(10, int)], amplitude_um=amp, record_every=10)
        sim.rest(rest_s)
        lengths.append(np.hypot(*(sim.tips_rel_mm()[0] - start)) * 1e3)
    return float(np.std(lengths, ddof=1) / np.mean(lengths))
