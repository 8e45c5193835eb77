"""Short moves and moves off home at the rough levels, on MuJoCo and on the fast model.

Once a move has settled for golf's rest, the seat's compliance has let the ball on beyond its
cycles' steps (``fast_rough._rest_extra`` measures that extra, ``RoughSpines.effective_cycles``
applies it), and away from home a step outwards is shorter than one inwards (the fit's
``direction_gain_per_patrol``).  MuJoCo's spines here are seed 31's; the fit used seed 7."""

import numpy as np
import pytest

from echidna_sim.design import load_spine_preset
from echidna_sim.physics.calibration import measured_steps
from echidna_sim.physics.fast_model import FastBackend, load_fast_model, nominal_from_fit
from echidna_sim.physics.fast_rough import SETTLE_S
from echidna_sim.physics.field import FieldSim
from echidna_sim.physics.golf import Metrology
from echidna_sim.physics.nonideal import sample_spine_params
from echidna_sim.physics.stepsize import weak_gain

EXACT = Metrology(0.0, 0.0, np.random.default_rng(0))


@pytest.fixture(scope="module")
def aesop_hw():
    return load_spine_preset("aesop").replace("realism", level="hardware")


def _mujoco(preset, n: int) -> FieldSim:
    rng = np.random.default_rng(31)
    params = sample_spine_params(preset, n, rng, weak_gain=weak_gain(preset))
    return FieldSim(preset, np.stack([np.arange(n) * 30.0, np.zeros(n)], axis=1), params)


def _fast(preset, n: int) -> FastBackend:
    fit = load_fast_model(preset, 0.0)
    return FastBackend(preset, np.zeros((n, 2)), fit, np.random.default_rng(5))


def _steps(sim, preset, cycles: int, repeats: int = 1) -> np.ndarray:
    """[N, 2, D] every direction's step (um per cycle) where the spines are, over ``repeats``
    rounds of ``cycles``-cycle moves through the directions, each settled for golf's rest."""
    start = nominal_from_fit(preset, load_fast_model(preset, 0.0), sim.n)
    drive = np.ones(sim.n, bool)
    rounds = [measured_steps(sim, EXACT, start, drive, cycles, SETTLE_S) for _ in range(repeats)]
    return np.mean(rounds, axis=0)


def _short_over_long(sim, preset) -> float:
    """The median over spines and directions of a settled 2-cycle move's length per cycle over
    a 30-cycle one's."""
    long = _steps(sim, preset, 30)
    short = _steps(sim, preset, 2, repeats=4)
    q = np.sum(short * long, axis=1) / np.maximum(np.sum(long**2, axis=1), 1e-9)
    return float(np.median(q[np.linalg.norm(long, axis=1) > 0.5]))


def test_a_settled_short_move_goes_further_and_the_fast_model_follows(aesop_hw):
    """MuJoCo: a 2-cycle move, settled, goes about 10% further per cycle than a 30-cycle one
    (the extra r is about a quarter of a step a move); the fast model's spines drawn from the
    committed fit agree within 0.04 (1.12; the fits of before, without the extra, gave 1.00).
    The rigid seat of ``ideal`` has no such extra."""
    mujoco = _short_over_long(_mujoco(aesop_hw, 10), aesop_hw)
    fast = _short_over_long(_fast(aesop_hw, 300), aesop_hw)
    assert mujoco > 1.06, mujoco
    assert abs(fast - mujoco) < 0.04, (fast, mujoco)
    ideal = load_spine_preset("aesop").replace("realism", level="ideal")
    assert abs(_short_over_long(_mujoco(ideal, 4), ideal) - 1.0) < 0.02


def _inward_minus_outward(sim, preset) -> float:
    """Spines moved open-loop out along +x to 0.6 of the patrol radius: the median over spines
    of the -x step's change from home minus the +x step's (each as a fraction of its length at
    home).  Both directions meet the same friction there, so the map's patch cancels."""
    home = _steps(sim, preset, 30)
    length = np.linalg.norm(home, axis=1)
    n_go = np.rint(0.6 * preset.geometry.patrol_radius_mm * 1e3 / np.maximum(length[:, 0], 0.5))
    counts = np.zeros((sim.n, 2), int)
    counts[:, 0] = np.minimum(n_go, 3000)
    sim.move(np.zeros((sim.n, 2), int), counts, record_every=256)
    sim.rest(SETTLE_S)
    there = np.linalg.norm(_steps(sim, preset, 30), axis=1) / np.maximum(length, 0.5)
    ok = length[:, :2].min(axis=1) > 0.5
    return float(np.median(there[ok, 1] - there[ok, 0]))


def test_off_home_a_step_outwards_is_shorter_than_one_inwards(aesop_hw):
    """MuJoCo: out along +x at 0.6 of the patrol radius the -x step has grown about 4 points
    more than the +x step; the fast model gives the same within 0.03 (the fits of before, with
    one gradient per spine, gave -0.3), and its committed fit has each direction's gradient
    pointing that way (outwards shorter)."""
    mujoco = _inward_minus_outward(_mujoco(aesop_hw, 10), aesop_hw)
    fast = _inward_minus_outward(_fast(aesop_hw, 300), aesop_hw)
    assert mujoco > 0.02, mujoco
    assert abs(fast - mujoco) < 0.03, (fast, mujoco)
    fit = load_fast_model(aesop_hw, 0.0)
    by_dir = np.asarray(fit["direction_gain_per_patrol"])
    dev = np.mean(by_dir - np.asarray(fit["position_gain_per_patrol"])[:, None, :], axis=0)
    assert dev[0, 0] < 0 < dev[1, 0] and dev[2, 1] < 0 < dev[3, 1], dev
