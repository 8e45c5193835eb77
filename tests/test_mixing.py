"""Interleaved moves at the rough levels: a cycle that follows cycles on the other axis steps
further near the seat's threshold (MuJoCo), and the fast model carries the fitted gains
(``fast_rough._mixing`` measures them, ``RoughSpines.mixing`` applies them)."""

import numpy as np
import pytest

from echidna_sim.design import load_spine_preset
from echidna_sim.physics.calibration import measured_steps
from echidna_sim.physics.fast_model import FastBackend, load_fast_model, nominal_from_fit
from echidna_sim.physics.fast_rough import SETTLE_S, RoughSpines, _mirrored_pairs, _mixing
from echidna_sim.physics.field import FieldSim
from echidna_sim.physics.golf import Metrology
from echidna_sim.physics.nonideal import sample_spine_params
from echidna_sim.physics.stepsize import weak_gain


def _gains(sim, preset) -> np.ndarray:
    """[N, P, 2, 3] the mixing gains (A, M, B) of ``sim``'s spines, against pure steps
    measured from home by noise-free 30-cycle bursts (no settled extra taken off: on both
    backends alike)."""
    exact = Metrology(0.0, 0.0, np.random.default_rng(0))
    fit = load_fast_model(preset.replace("realism", level="hardware"), 0.0)
    home = measured_steps(sim, exact, nominal_from_fit(preset, fit, sim.n),
                          np.ones(sim.n, bool), 30, SETTLE_S)  # fmt: skip
    return _mixing(sim, home, np.zeros(home.shape[0::2]), 30, preset.drive.axes)


def _mujoco(preset, n: int, seed: int) -> FieldSim:
    rng = np.random.default_rng(seed)
    params = sample_spine_params(preset, n, rng, weak_gain=weak_gain(preset))
    return FieldSim(preset, np.stack([np.arange(n) * 30.0, np.zeros(n)], axis=1), params)


@pytest.fixture(scope="module")
def aesop_hw():
    return load_spine_preset("aesop").replace("realism", level="hardware")


def test_interleaved_moves_step_further_at_the_threshold_and_the_fast_model_follows(aesop_hw):
    """MuJoCo's spines (seed 31; the fit used seed 7): the minority direction of a 15 : 45
    move steps about 15-20% further than its pure step, strictly alternating cycles about
    10%, the majority within a few percent.  The fast model's spines, drawn from the
    committed fit, measured the same way, give the same medians (within 0.05)."""
    mujoco = np.median(_gains(_mujoco(aesop_hw, 10, 31), aesop_hw), axis=(0, 1, 2))
    fit = load_fast_model(aesop_hw, 0.0)
    fast_sim = FastBackend(aesop_hw, np.zeros((400, 2)), fit, np.random.default_rng(3))
    fast = np.median(_gains(fast_sim, aesop_hw), axis=(0, 1, 2))
    a, m, b = mujoco
    assert 0.05 < a < m and m > 0.1 and abs(b) < 0.05
    assert np.all(np.abs(fast - mujoco) < 0.05), (fast, mujoco)


def test_ideal_spines_step_alike_however_their_moves_interleave():
    """The rigid seat of the ``ideal`` level has no threshold, and no mixing gain."""
    ideal = load_spine_preset("aesop").replace("realism", level="ideal")
    gains = _gains(_mujoco(ideal, 4, 31), ideal)
    assert np.all(np.abs(np.median(gains, axis=(0, 1, 2))) < 0.02)


def _spines(a: float, m: float, b: float, extra: float | None = None) -> RoughSpines:
    """Two AESOP spines of a synthetic rough fit whose every pair has the gains (a, m, b) and
    every direction the settled extra ``extra`` (bursts of 10; None: a fit without it)."""
    preset = load_spine_preset("aesop").replace("realism", level="hardware")
    pairs = _mirrored_pairs(2)
    steps = np.zeros((1, 2, 4))
    steps[0, 0, 0], steps[0, 0, 1], steps[0, 1, 2], steps[0, 1, 3] = 4.0, -4.0, 4.0, -4.0
    fit = {
        "step_vectors_um": steps.tolist(),
        "friction_slope_um": np.zeros((1, 4)).tolist(),
        "position_gain_per_patrol": [[0.0, 0.0]],
        "burst_jitter_um": 0.0,
        "mixing_pairs": [list(p) for p in pairs],
        "mixing_gain": np.tile([[a, m, b]], (1, len(pairs), 2, 1)).tolist(),
    }
    if extra is not None:
        fit |= {"burst_cycles": 10, "rest_extra_cycles": np.full((1, 4), extra).tolist()}
    return RoughSpines(fit, preset, 2, np.random.default_rng(0))


def test_the_mixing_factor_joins_the_measured_gains():
    """At the measured mixes it returns the measured gains; a pure move, or a pair given the
    other way round, as it should; between 1/3 and 1/2 it is linear in the minority's share."""
    rough = _spines(0.1, 0.2, -0.02)
    dirs = np.array([[0, 2], [3, 1]])
    assert np.allclose(rough.mixing(dirs, np.array([[20, 20], [20, 20]])), 1.1)
    assert np.allclose(rough.mixing(dirs, np.array([[15, 45], [45, 15]])),
                       [[1.2, 0.98], [0.98, 1.2]])  # fmt: skip
    assert np.allclose(rough.mixing(dirs, np.array([[30, 0], [0, 7]])), 1.0)
    # a quarter of the majority's cycles follow a minority one at 1 : 3; a tenth at 1 : 30
    assert np.allclose(rough.mixing(dirs[:1], np.array([[2, 60]])), [[1.2, 1 - 0.02 * 0.1]])
    # 5 : 7 has share 5/12, halfway from 1/3 to 1/2
    assert np.allclose(rough.mixing(dirs[:1], np.array([[5, 7]])), [[1.15, 1.04]])
    # a fit of before the mixing was measured has none
    preset = load_spine_preset("aesop").replace("realism", level="hardware")
    fit = load_fast_model(preset, 0.0)
    old = {k: v for k, v in fit.items() if not k.startswith("mixing_")}
    plain = RoughSpines(old, preset, 3, np.random.default_rng(0))
    assert np.all(plain.mixing(np.tile([0, 2], (3, 1)), np.full((3, 2), 10)) == 1.0)


def test_effective_cycles_join_the_mixing_and_the_settled_extra():
    """``(c (1 + m) + r) b / (b + r)`` in cycles of the fitted bursts: a burst of the fit's
    length is itself, a short move goes further, a member with no cycles stays, a direction
    given twice settles once, and a fit without the extra keeps the mixing alone."""
    rough = _spines(0.1, 0.2, -0.02, extra=0.3)
    dirs = np.array([[0, 2], [1, 1]])
    got = rough.effective_cycles(dirs, np.array([[10, 0], [2, 3]]))
    assert np.allclose(got, [[10.0, 0.0], [2.3 * 10 / 10.3, 3 * 10 / 10.3]])
    got = rough.effective_cycles(dirs[:1], np.array([[20, 20]]))
    assert np.allclose(got, (20 * 1.1 + 0.3) * 10 / 10.3)
    plain = _spines(0.1, 0.2, -0.02)
    assert np.allclose(plain.effective_cycles(dirs[:1], np.array([[20, 20]])), 22.0)
