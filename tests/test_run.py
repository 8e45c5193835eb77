"""``echidna-sim run``: the end-to-end stages, the report, resuming, Ctrl-C, bad configurations."""

import json
import re

import pytest
from conftest import stage_lines

from echidna_sim.cli import main

SMALL = """
[positioner]
geometry = "desi-echidna"
field_deg = 0.2
passes = 2

[allocate]
seed = 3
trials_per_sp = 3e3
tilt_weight = "quadratic"

[position]
patch_spines = 4
seed = 2
"""

STAGES = [
    "allocation",
    "position-patch",
    "position-field",
    "check-patch",
    "check-field",
    "losses",
    "report",
]


@pytest.fixture(scope="module")
def finished(tmp_path_factory):
    """One small run, shared: the folder and what the first run printed."""
    root = tmp_path_factory.mktemp("run")
    config = root / "run.toml"
    config.write_text(SMALL)
    out = root / "out"
    import contextlib
    import io

    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        rc = main(["run", str(config), "--out", str(out), "--no-progress"])
    return config, out, rc, buf.getvalue()


def test_run_writes_every_stage_and_a_verdict(finished):
    config, out, rc, text = finished
    assert rc == 0, text
    lines = stage_lines(text)
    assert list(lines) == STAGES
    assert all(v.startswith("done in") for v in lines.values())
    for name in STAGES:
        rec = json.loads((out / name / "stage.json").read_text())
        assert rec["stage"] == name and len(rec["hash"]) == 64
    assert "yield:" in text and "check-field: 0 collisions" in text
    assert "light lost to tilt: S/N" in text
    # the numbers printed are the stage files' numbers
    summary = json.loads((out / "allocation" / "summary.json").read_text())
    assert f"{summary['yields']['total']['target_yield_pct']:.2f}%" in text


def test_report_is_one_self_contained_file(finished):
    config, out, rc, text = finished
    html = (out / "report.html").read_text()
    assert html == (out / "report" / "report.html").read_text()
    assert html.count('src="data:image/png;base64,') == 5  # maps, golf, cones, confusion, tilts
    assert not re.search(r"""(src|href)=["'](?!data:)""", html)  # nothing to fetch
    assert "<script" not in html
    for heading in (
        "Yield by class, with bounds",
        "Allocated and unallocated targets",
        "Golf positioning",
        "Move envelopes",
        "Collisions: physics (FCL) against the envelopes",
        "Tilt distribution",
        "Light lost to tilting",
        "Configuration",
        "Versions",
    ):
        assert heading in html
    assert "trials_per_sp = 3e3" in html  # the configuration exactly as given
    summary = json.loads((out / "allocation" / "summary.json").read_text())
    assert f"{summary['bounds']['max_flow']['target_yield_pct']:.2f}" in html


def test_rerun_skips_finished_stages_and_redoes_changed_ones(finished, capsys):
    config, out, rc, _ = finished
    before = (out / "allocation" / "allocation.fits").read_bytes()
    assert main(["run", str(config), "--out", str(out), "--no-progress"]) == 0
    lines = stage_lines(capsys.readouterr().out)
    assert all(v == "up to date, skipped" for v in lines.values()), lines
    # a losses parameter changes: losses and the report run again, nothing upstream
    changed = out.parent / "changed.toml"
    changed.write_text(SMALL + '\n[losses]\nnoise = "source"\n')
    assert main(["run", str(changed), "--out", str(out), "--no-progress"]) == 0
    lines = stage_lines(capsys.readouterr().out)
    redone = [k for k, v in lines.items() if v.startswith("done in")]
    assert redone == ["losses", "report"]
    assert (out / "allocation" / "allocation.fits").read_bytes() == before
    rep = json.loads((out / "losses" / "losses.json").read_text())
    assert rep["parameters"]["noise_regime"] == "source"


def test_ctrl_c_keeps_finished_stages(tmp_path, monkeypatch, capsys):
    config = tmp_path / "run.toml"
    config.write_text(SMALL.replace("patch_spines = 4", "patch_spines = 0"))
    out = tmp_path / "out"
    import echidna_sim.collide.check as check

    def interrupted(cfg, *artifacts):
        raise KeyboardInterrupt

    monkeypatch.setattr(check, "run_check", interrupted)
    assert main(["run", str(config), "--out", str(out), "--no-progress"]) == 130
    err = capsys.readouterr().err.strip()
    assert "interrupted" in err and "rerun to resume" in err and len(err.splitlines()) == 1
    for name in ("allocation", "position-field"):
        assert (out / name / "stage.json").is_file()
    assert not (out / "check-field").exists()
    hidden = [p.name for p in out.iterdir() if p.name.startswith(".")]
    assert hidden == [".run.lock"]  # the lock file, and no half-written stage
    monkeypatch.undo()
    assert main(["run", str(config), "--out", str(out), "--no-progress"]) == 0
    lines = stage_lines(capsys.readouterr().out)
    assert lines["allocation"] == "up to date, skipped"
    assert lines["position-field"] == "up to date, skipped"
    assert lines["check-field"].startswith("done in")


@pytest.mark.parametrize(
    "text, message",
    [
        ("[allocat]\nseed = 1\n", "unknown section [allocat]"),
        ("[allocate]\nsed = 1\n", "[allocate] unknown key 'sed'"),
        ("[positioner]\nfield_deg = -1\n", "[positioner] field_deg must be > 0"),
        ("[positioner]\npasses = 2\n[position]\npass = 3\n", "pass 3 beyond the 2 passes"),
        ('[catalog]\nsource = "nowhere.fits"\n', "no such catalogue file"),
        ('[allocate]\ntilt_weight = "cubic"\n', "tilt_weight must be one of"),
        ("[allocate]\nseed = 1.5\n", "seed must be an integer"),
        ('[position]\nfield = "yes"\n', "field must be true or false"),
        ("[position]\nfield = false\npatch_spines = 0\n", "nothing to position"),
        ('[positioner]\ngeometry = "no-such-preset"\n', "no-such-preset"),
        ('[losses]\noptics = "hubble"\n', "hubble"),
        ("[positioner\n", "not valid TOML"),
        ("[positioner]\nerror_fraction = 1.0\n", "error_fraction must be > 0 and < 1"),
        ("[position]\ndropout = 1.0\n", "dropout must be >= 0 and < 1"),
        ('[catalog]\nsource = "4most-high"\n', "needs a design with LR and HR spine types"),
        (
            '[catalog]\nsource = "desi-mock"\n[positioner]\ngeometry = "4most-echidna"\n',
            "needs a design with one spine type",
        ),  # fmt: skip
        (
            "[positioner]\nfield_deg = 0.2\n[position]\npatch_spines = 5000\n",
            "patch_spines 5000: the field has only",
        ),  # fmt: skip
        ('[positioner]\ngeometry = "nope"\n', "[positioner] geometry:"),
    ],
)
def test_bad_config_one_line_exit_2_nothing_written(tmp_path, capsys, text, message):
    """Every bad configuration is caught before any stage runs."""
    config = tmp_path / "bad.toml"
    config.write_text(text)
    out = tmp_path / "out"
    assert main(["run", str(config), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and err.startswith("echidna-sim: error:")
    assert message in err
    assert not out.exists()


def test_missing_config_file(tmp_path, capsys):
    assert main(["run", str(tmp_path / "none.toml"), "--out", str(tmp_path / "o")]) == 2
    assert "no such configuration file" in capsys.readouterr().err


def test_real_ctrl_c_mid_stage(tmp_path):
    """SIGINT to the command while MuJoCo positions the patch: exit 130, the allocation kept,
    nothing half-written; the rerun resumes after the allocation."""
    import os
    import signal
    import subprocess
    import sys
    import time

    config = tmp_path / "run.toml"
    config.write_text(SMALL.replace("patch_spines = 4", "patch_spines = 7"))
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "echidna_sim.cli", "run", str(config), "--out", str(out)]

    # a shell that started the suite in the background ignores SIGINT, and a child inherits
    # that: give the command the default disposition, as a terminal's Ctrl-C finds it
    def default_sigint():
        signal.signal(signal.SIGINT, signal.SIG_DFL)

    pipes = {"stdout": subprocess.PIPE, "stderr": subprocess.PIPE, "text": True}
    proc = subprocess.Popen([*cmd, "--no-progress"], preexec_fn=default_sigint, **pipes)
    deadline = time.monotonic() + 300
    while not (out / "allocation" / "stage.json").is_file() and time.monotonic() < deadline:
        assert proc.poll() is None, proc.communicate()
        time.sleep(0.05)
    time.sleep(1.0)  # into the MuJoCo stage
    proc.send_signal(signal.SIGINT)
    stdout, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 130, (stdout, stderr)
    assert "interrupted" in stderr.strip().splitlines()[-1]
    assert (out / "allocation" / "stage.json").is_file()
    assert not (out / "position-patch").exists()
    assert [p.name for p in out.iterdir() if p.name.startswith(".")] == [".run.lock"]
    rerun = subprocess.run([*cmd, "--no-progress"], capture_output=True, text=True,
                           env=os.environ, timeout=600)  # fmt: skip
    assert rerun.returncode == 0, rerun.stderr
    assert "stage allocation: up to date, skipped" in rerun.stdout


def test_stale_or_missing_outputs_are_not_trusted(finished, capsys):
    """A stage whose listed output is gone runs again; stages no longer planned are not read."""
    config, out, rc, _ = finished
    (out / "losses" / "losses.fits").unlink()
    assert main(["run", str(config), "--out", str(out), "--no-progress"]) == 0
    lines = stage_lines(capsys.readouterr().out)
    assert lines["losses"].startswith("done in") and lines["allocation"].startswith("up to")
    assert (out / "losses" / "losses.fits").is_file()
    # without the field run, the old check-field folder must not count in the verdict
    patch_only = out.parent / "patch_only.toml"
    patch_only.write_text(SMALL + "field = false\n")
    assert main(["run", str(patch_only), "--out", str(out), "--no-progress"]) == 0
    text = capsys.readouterr().out
    assert "check-patch:" in text and "check-field:" not in text
    assert "position-patch: up to date, skipped" in text  # field = false did not touch it
