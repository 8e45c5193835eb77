"""The light summary of an allocation (``optics.allocation_light``): its values against the
optics functions and ``losses``, the designs without optics, and ``allocate``'s summary.json,
printed lines and report rows."""

import dataclasses
import json
from types import SimpleNamespace

import numpy as np
import pytest

from allocator import AllocationConfig, AnnealSettings, load_positioner, run_allocation
from allocator.outputs import summary_dict, write_allocation
from echidna_sim.artifacts import read_allocation
from echidna_sim.cli import main
from echidna_sim.cli.allocator import format_yields
from echidna_sim.optics.allocation_light import (
    allocation_light,
    allocation_optics,
    fibre_losses,
    light_summary,
)
from echidna_sim.optics.losses import LossesConfig, run_losses
from echidna_sim.optics.model import optics_table
from echidna_sim.pipeline.report import _yield_section

KEYS = {"fibres", "tilt_mean", "tilt_rms", "tilt_deg_mean", "tilt_deg_rms", "mean_sn_loss_pct",
        "mean_speed_loss_pct", "target_yield_pct", "yield_times_speed_pct", "optics",
        "focus_mode", "noise_regime", "focus_um_by_pass", "tilts"}  # fmt: skip


def _config(geometry="desi-echidna", passes=2) -> AllocationConfig:
    return AllocationConfig(geometry=geometry, field_deg=0.3, passes=passes, seed=1,
                            anneal=AnnealSettings(trials_per_sp=500))  # fmt: skip


@pytest.fixture(scope="module")
def run():
    return run_allocation(_config())


@pytest.fixture(scope="module")
def light(run):
    return allocation_light(run)


def test_keys_and_ranges(run, light):
    assert set(light) == KEYS
    assert light["fibres"] == int(run.chosen.size) > 0
    assert 0.0 < light["tilt_mean"] <= light["tilt_rms"] <= 1.0
    assert 0.0 < light["tilt_deg_mean"] <= light["tilt_deg_rms"] < 5.0
    assert 0.0 < light["mean_sn_loss_pct"] < light["mean_speed_loss_pct"] < 30.0
    assert light["target_yield_pct"] == run.yields["total"]["target_yield_pct"]
    expect = light["target_yield_pct"] * (1 - light["mean_speed_loss_pct"] / 100)
    assert light["yield_times_speed_pct"] == pytest.approx(expect, rel=1e-12)
    assert (light["optics"], light["focus_mode"], light["noise_regime"]) == ("desi", "best", "sky")
    assert set(light["focus_um_by_pass"]) == {"1", "2"}
    json.dumps(light, allow_nan=False)  # plain JSON


def test_same_as_losses_command_defaults(run, light, tmp_path):
    """``losses`` of the written folder with its defaults (no positioning) gives the same."""
    write_allocation(run, tmp_path / "a")
    rep = run_losses(LossesConfig(str(tmp_path / "a")))["report"]
    o = rep["summary"]["overall"]
    assert o["fibres"] == light["fibres"]
    assert light["tilt_rms"] == pytest.approx(o["tilt_rms"], rel=1e-12)
    assert light["tilt_deg_mean"] == pytest.approx(o["tilt_deg_mean"], rel=1e-12)
    assert light["mean_sn_loss_pct"] == pytest.approx(100 * o["mean_sn_loss"], rel=1e-9)
    assert light["mean_speed_loss_pct"] == pytest.approx(100 * o["mean_speed_loss"], rel=1e-9)
    focus = {str(k): v for k, v in rep["focus_um_by_pass"].items()}
    assert light["focus_um_by_pass"] == pytest.approx(focus, rel=1e-12)
    p = rep["parameters"]
    assert (p["focus_mode"], p["noise_regime"]) == (light["focus_mode"], light["noise_regime"])


def test_fibre_losses_match_direct_optics(run):
    """At a focus that does not depend on the field ('home'), each fibre's loss is the direct
    one of ``optics_table`` (no interpolation tables) to within the tables' 1e-5."""
    preset = dataclasses.replace(allocation_optics(run), mode="home")
    tilt = run.candidates.tilt[run.chosen]
    got = fibre_losses(preset, tilt, np.ones(tilt.size, int))
    rows = optics_table(preset, got["tilt_rad"], "home")["tilts"]
    np.testing.assert_allclose(got["sn_loss"], [r["sn_loss"] for r in rows], atol=1e-5)
    np.testing.assert_allclose(got["speed_loss"], [r["speed_loss"] for r in rows], atol=2e-5)
    assert got["focus_um_by_pass"] == {1: 0.0}


def test_no_fibres_gives_none_means(run):
    got = light_summary(allocation_optics(run), np.zeros(0), np.zeros(0, int), 0.0)
    assert got["fibres"] == 0 and got["focus_um_by_pass"] == {}
    for key in ("tilt_rms", "tilt_deg_mean", "mean_speed_loss_pct", "yield_times_speed_pct"):
        assert got[key] is None


def test_theta_phi_has_no_light():
    assert allocation_light(run_allocation(_config("desi-thetaphi", passes=1))) is None


def test_spine_design_without_optics_has_no_light():
    stub = SimpleNamespace(positioner=load_positioner("fmos"), config=SimpleNamespace(
        geometry="fmos"))  # fmt: skip
    assert allocation_optics(stub) is None and allocation_light(stub) is None


def test_extra_sections_cannot_replace_the_runs_own(run):
    assert summary_dict(run, {"light": None})["light"] is None
    with pytest.raises(ValueError, match="yields"):
        summary_dict(run, {"yields": {}})


def test_format_yields_lines(run, light):
    text = format_yields(run)
    assert "certified bound: " in text and "light:" not in text
    c = run.bounds["certified"]
    assert f"certified bound: {c['target_yield_pct']:.2f}% (the allocation is within " in text
    line = format_yields(run, light).splitlines()
    light_line = next(s for s in line if s.startswith("light: "))
    assert f"rms tilt {light['tilt_rms']:.3f}, " in light_line
    assert f"yield x (1 - speed loss) {light['yield_times_speed_pct']:.2f}%" in light_line


@pytest.fixture(scope="module")
def cli_out(tmp_path_factory):
    out = tmp_path_factory.mktemp("light") / "alloc"
    argv = ["allocate", "--geometry", "desi-echidna", "--catalog", "poisson", "--field-deg",
            "0.3", "--passes", "2", "--no-progress", "--out", str(out)]  # fmt: skip
    return out, argv


def test_cli_writes_light_and_prints_certified_bound(cli_out, capsys):
    out, argv = cli_out
    assert main(argv) == 0
    printed = capsys.readouterr().out
    assert "certified bound: " in printed and "\nlight: rms tilt " in printed
    s = json.loads((out / "summary.json").read_text())
    assert set(s["light"]) == KEYS and s["light"]["fibres"] > 0
    folder = read_allocation(out, full=True)  # the reader accepts the new section
    assert folder.summary["light"] == s["light"]
    html = _yield_section(s)
    assert "certified bound (Lagrangian / max-flow / LP, least)" in html
    assert "Light lost to tilt as allocated" in html


def test_cli_theta_phi_light_is_null(tmp_path, capsys):
    out = tmp_path / "tp"
    argv = ["allocate", "--geometry", "desi-thetaphi", "--catalog", "poisson", "--field-deg",
            "0.3", "--passes", "1", "--trials-per-sp", "500", "--no-progress",
            "--out", str(out)]  # fmt: skip
    assert main(argv) == 0
    assert "light:" not in capsys.readouterr().out
    s = json.loads((out / "summary.json").read_text())
    assert "light" in s and s["light"] is None
    assert "Light lost" not in _yield_section(s)
    read_allocation(out, full=True)
