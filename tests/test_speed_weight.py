"""The tilt weight 'speed' (the optics' survey-speed factor against tilt) and the tilt strength L
that blends any tilt term with pure yield: w = 1 - L (1 - s(t))."""

import dataclasses

import numpy as np
import pytest

from allocator import AllocationConfig, AnnealSettings, InputError, MeritModel, run_allocation
from echidna_sim.cli import main
from echidna_sim.design import load_design, optics_of
from echidna_sim.optics.model import OpticsModel, optics_table
from echidna_sim.optics.speed import (
    SPEED_TABLE_NODES,
    design_speed_table,
    speed_factor_table,
    with_speed_table,
)

TILTS = np.linspace(0.0, 1.0, 11)


@pytest.fixture(scope="module")
def desi_table():
    return design_speed_table("desi-echidna")


def _tilts(run) -> np.ndarray:
    return run.candidates.tilt[run.result.assigned(run.candidates.n)]


def _rms(tilt) -> float:
    return float(np.sqrt(np.mean(np.asarray(tilt) ** 2)))


def test_table_spans_the_reach_and_falls_with_tilt(desi_table):
    nodes = np.asarray(desi_table)
    assert nodes.shape == (SPEED_TABLE_NODES, 2)
    assert nodes[0, 0] == 0.0 and nodes[-1, 0] == 1.0
    assert np.all(np.diff(nodes[:, 0]) > 0)
    assert np.all(np.diff(nodes[:, 1]) <= 0)
    assert np.all((nodes[:, 1] > 0) & (nodes[:, 1] <= 1))


def test_table_is_one_minus_the_optics_speed_loss(desi_table):
    preset = optics_of(load_design("desi-echidna"))[0]
    model = OpticsModel(preset)
    nodes = dict(desi_table)
    for t in (0.0, 0.25, 0.5, 0.75, 1.0):
        row = optics_table(preset, model.tilt_rad(np.array([t])))["tilts"][0]
        assert nodes[t] == pytest.approx(1.0 - row["speed_loss"], rel=1e-12)
    assert speed_factor_table(preset) == desi_table  # the design's spine is the optics' spine


def test_table_uses_the_design_spine_not_the_optics_file():
    preset = optics_of(load_design("desi-echidna"))[0]
    shorter = dataclasses.replace(preset, length_mm=200.0)
    assert speed_factor_table(shorter)[-1][1] != design_speed_table("desi-echidna")[-1][1]


def test_full_strength_is_the_old_weight_bit_for_bit():
    old = 1.0 - TILTS**2  # the quadratic term as it was computed before tilt_strength
    for model in (MeritModel(tilt_weight="quadratic"),
                  MeritModel(tilt_weight="quadratic", tilt_strength=1.0)):  # fmt: skip
        assert np.array_equal(model.tilt_factor(TILTS), np.ones_like(TILTS) * old)
    half = MeritModel(tilt_weight="half-quadratic").tilt_factor(TILTS)
    assert np.array_equal(half, np.ones_like(TILTS) * (1.0 - 0.5 * TILTS**2))
    assert np.array_equal(MeritModel().tilt_factor(TILTS), np.ones_like(TILTS))


def test_zero_strength_is_pure_yield_and_half_the_midpoint(desi_table):
    for weight, table in (("quadratic", None), ("half-quadratic", None), ("speed", desi_table)):
        full = MeritModel(tilt_weight=weight, speed_table=table).tilt_factor(TILTS)
        zero = MeritModel(tilt_weight=weight, speed_table=table, tilt_strength=0.0)
        half = MeritModel(tilt_weight=weight, speed_table=table, tilt_strength=0.5)
        assert np.array_equal(zero.tilt_factor(TILTS), np.ones_like(TILTS))
        np.testing.assert_allclose(half.tilt_factor(TILTS), 0.5 * (1.0 + full), rtol=1e-15)


def test_speed_weight_interpolates_the_table(desi_table):
    nodes = np.asarray(desi_table)
    model = MeritModel(tilt_weight="speed", speed_table=desi_table)
    np.testing.assert_array_equal(model.tilt_factor(nodes[:, 0]), nodes[:, 1])
    mid = 0.5 * (nodes[3, 0] + nodes[4, 0])
    assert model.tilt_factor(mid) == pytest.approx(0.5 * (nodes[3, 1] + nodes[4, 1]), rel=1e-14)
    # a parked fibre's choice carries no tilt term in the 'dwell' reading
    pick = model.pick_weight(np.ones(3), np.zeros(3, int), np.array([0.0, 0.5, 1.0]))
    assert np.array_equal(pick, MeritModel().pick_weight(np.ones(3), np.zeros(3, int), np.ones(3)))


def test_to_dict_records_strength_and_table(desi_table):
    d = MeritModel(tilt_weight="speed", speed_table=desi_table, tilt_strength=0.5).to_dict()
    assert d["tilt_strength"] == 0.5 and d["speed_table"][-1] == list(desi_table[-1])
    assert MeritModel().to_dict()["speed_table"] is None


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"tilt_weight": "speed"}, "tilt_weight 'speed' needs a speed_table"),
        ({"tilt_weight": "quadratic", "speed_table": ((0, 1), (1, 0.5))}, "used only with"),
        ({"tilt_weight": "speed", "speed_table": ((0, 1), (0.9, 0.5))}, "from 0 to 1"),
        ({"tilt_weight": "speed", "speed_table": ((0, 1), (1, 0))}, "(0, 1]"),
        ({"tilt_weight": "speed", "speed_table": ((0, 1, 2),)}, "pairs"),
        ({"tilt_strength": 1.5}, "tilt_strength must be >= 0 and <= 1"),
    ],
)
def test_bad_merit_is_one_line(kwargs, message):
    with pytest.raises(InputError) as exc:
        MeritModel(**kwargs)
    assert message in str(exc.value) and "\n" not in str(exc.value)


def test_a_design_without_optics_is_refused():
    with pytest.raises(InputError, match="'desi-thetaphi' has no \\[optics\\]"):
        with_speed_table({"tilt_weight": "speed"}, "desi-thetaphi", "--tilt-weight speed")
    assert with_speed_table({"tilt_weight": "none"}, "desi-thetaphi") == {"tilt_weight": "none"}


def _small_allocation(merit, seed):
    cfg = AllocationConfig(geometry="desi-echidna", catalog="poisson", field_deg=0.3, passes=2,
                           seed=seed, merit=merit,
                           anneal=AnnealSettings(moves="paper", trials_per_sp=2000))  # fmt: skip
    return run_allocation(cfg)


def test_speed_weight_lowers_the_rms_tilt(desi_table):
    """desi's s(t) falls only from 0.98 to 0.78, so in the 'dwell' reading the rms tilt falls by
    a few hundredths, less than one small field's scatter: the tilts of three fields are pooled.
    In the 'greedy' reading a parked fibre takes its least tilted target, a large fall."""
    speed = MeritModel(tilt_weight="speed", speed_table=desi_table)
    tilts = {"none": [], "speed": []}
    for seed in (1, 2, 3):
        for name, merit in (("none", MeritModel()), ("speed", speed)):
            run = _small_allocation(merit, seed)
            assert run.yields["total"]["observations_made"] > 0
            tilts[name].append(_tilts(run))
    assert _rms(np.concatenate(tilts["speed"])) < _rms(np.concatenate(tilts["none"]))
    greedy = _small_allocation(dataclasses.replace(speed, tilt_reading="greedy"), 1)
    assert _rms(_tilts(greedy)) + 0.05 < _rms(tilts["none"][0])


def _allocate(out, *extra):
    return main(["allocate", "--geometry", "desi-echidna", "--catalog", "poisson",
                 "--field-deg", "0.3", "--passes", "2", "--trials-per-sp", "2000",
                 "--no-progress", "--out", str(out), *extra])  # fmt: skip


def test_cli_speed_weight_runs(tmp_path):
    import json

    out = tmp_path / "alloc"
    assert _allocate(out, "--tilt-weight", "speed", "--tilt-strength", "0.5") == 0
    merit = json.loads((out / "summary.json").read_text())["parameters"]["merit"]
    assert merit["tilt_weight"] == "speed" and merit["tilt_strength"] == 0.5
    assert len(merit["speed_table"]) == SPEED_TABLE_NODES


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--tilt-weight", "speed", "--tilt-strength", "2"], "--tilt-strength must be"),
        (["--tilt-weight", "speed", "--geometry", "desi-thetaphi"], "has no [optics]"),
    ],
)
def test_cli_bad_speed_weight_is_one_line_exit_2(tmp_path, capsys, extra, message):
    out = tmp_path / "alloc"
    assert _allocate(out, *extra) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("echidna-sim: error: ") and "\n" not in err and message in err
    assert not out.exists()
