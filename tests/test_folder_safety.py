"""Nothing lost, nothing half-believed: ``run``'s folder, its stage records, and every reader.

The reproductions of the faults found by trying the tool as a new user would, each a test; a
table of content faults through every command that reads each artifact; corruption of every
output of a finished run; two runs into one folder.  All in-process on a tiny configuration.
"""

import hashlib
import json
import os
import shutil
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from astropy.table import Table
from conftest import stage_lines

from allocator import InputError
from echidna_sim.cli import main
from echidna_sim.pipeline.run import STAGES
from echidna_sim.pipeline.run_folder import LOCK, RunFolder

TINY = """
[positioner]
geometry = "desi-echidna"
field_deg = 0.2
passes = 2

[allocate]
seed = 3
trials_per_sp = 1e3

[position]
patch_spines = 1
seed = 2
max_iterations = 6
"""


def _cli(argv, capsys):
    capsys.readouterr()
    rc = main([str(a) for a in argv])
    cap = capsys.readouterr()
    return rc, cap.out, cap.err


def _one_error_line(err: str) -> str:
    lines = [s for s in err.splitlines() if s.strip()]
    assert len(lines) == 1, err
    assert lines[0].startswith("echidna-sim: error: "), err
    return lines[0]


def _snapshot(folder: Path) -> dict:
    """Every file under ``folder`` (hidden ones too) -> SHA-256 of its bytes."""
    return {
        str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(folder.rglob("*"))
        if p.is_file()
    }


@pytest.fixture(scope="module")
def base(tmp_path_factory):
    """A finished tiny run: (config path, folder)."""
    root = tmp_path_factory.mktemp("safety")
    config = root / "base.toml"
    config.write_text(TINY)
    out = root / "run_base"
    assert main(["run", str(config), "--out", str(out), "--no-progress"]) == 0
    return config, out


def _copy(base, tmp_path, name="run"):
    config, out = base
    dest = tmp_path / name
    shutil.copytree(out, dest, symlinks=True)
    return config, dest


def test_a_copied_finished_run_is_up_to_date(base, tmp_path, capsys):
    config, out = _copy(base, tmp_path)
    before = _snapshot(out)
    rc, text, _ = _cli(["run", config, "--out", out, "--no-progress"], capsys)
    assert rc == 0
    assert set(stage_lines(text).values()) == {"up to date, skipped"}
    assert _snapshot(out) == before


# --- 1. two runs into one folder; a failing stage never removes finished work -----------------


def test_second_run_into_a_busy_folder_is_refused_and_the_first_completes(tmp_path, capsys):
    config = tmp_path / "base.toml"
    config.write_text(TINY)
    seed2 = tmp_path / "seed2.toml"
    seed2.write_text(TINY.replace("seed = 3", "seed = 4"))
    out = tmp_path / "cm"
    first: dict = {}

    def run_first():
        first["rc"] = main(["run", str(config), "--out", str(out), "--no-progress"])

    thread = threading.Thread(target=run_first)
    thread.start()
    deadline = time.monotonic() + 60
    while not (out / "run.json").is_file() and time.monotonic() < deadline:
        time.sleep(0.02)  # the first run holds the lock once run.json is written
    assert (out / "run.json").is_file()
    rc, _, err = _cli(["run", seed2, "--out", out, "--no-progress"], capsys)
    thread.join()
    assert rc == 2
    assert "folder in use" in _one_error_line(err)
    assert first["rc"] == 0
    for name in STAGES:
        assert (out / name / "stage.json").is_file(), name
    rc, text, _ = _cli(["run", config, "--out", out, "--no-progress"], capsys)
    assert rc == 0 and set(stage_lines(text).values()) == {"up to date, skipped"}


def test_a_held_lock_refuses_before_anything_is_touched(base, tmp_path, capsys):
    config, out = _copy(base, tmp_path)
    before = _snapshot(out)
    with RunFolder(out):
        rc, _, err = _cli(["run", config, "--out", out, "--no-progress"], capsys)
    assert rc == 2 and "folder in use" in _one_error_line(err)
    assert _snapshot(out) == before


def test_thetaphi_design_runs_what_applies(tmp_path, capsys):
    config = tmp_path / "tp.toml"
    config.write_text(TINY.replace("desi-echidna", "desi-thetaphi"))
    out = tmp_path / "tp"
    rc, text, _ = _cli(["run", config, "--out", out, "--no-progress"], capsys)
    assert rc == 0, text
    lines = stage_lines(text)
    assert lines["allocation"].startswith("done in") and lines["report"].startswith("done in")
    for name in ("position-patch", "position-field", "check-patch", "check-field", "losses"):
        assert lines[name].startswith("not run, "), (name, lines[name])
        assert not (out / name).exists()
    assert "verdict: allocation only, no collision check" in text
    assert (out / "allocation" / "stage.json").is_file() and (out / "report.html").is_file()
    rc, text, _ = _cli(["run", config, "--out", out, "--no-progress"], capsys)
    assert rc == 0 and stage_lines(text)["allocation"] == "up to date, skipped"


def test_a_later_failure_keeps_finished_stages(base, tmp_path, capsys, monkeypatch):
    """A stage that fails (here the check, by a simulated fault) leaves every finished stage."""
    config, out = _copy(base, tmp_path)
    changed = tmp_path / "changed.toml"
    changed.write_text(TINY + "\n[check]\nresolution_um = 2.0\n")
    before = _snapshot(out / "allocation")
    import echidna_sim.collide.check as check

    def broken(cfg, *artifacts):
        raise check.InputError("no envelope constraints (simulated)")

    monkeypatch.setattr(check, "run_check", broken)
    rc, _, err = _cli(["run", changed, "--out", out, "--no-progress"], capsys)
    assert rc == 2 and "simulated" in _one_error_line(err)
    assert _snapshot(out / "allocation") == before
    for name in ("position-patch", "position-field", "check-patch", "check-field", "losses"):
        assert (out / name / "stage.json").is_file(), name


def test_a_new_folder_whose_first_stage_fails_is_removed(tmp_path, capsys, monkeypatch):
    config = tmp_path / "base.toml"
    config.write_text(TINY)
    import echidna_sim.pipeline.run as run

    def broken(*a, **k):
        raise InputError("allocation failed (simulated)")

    monkeypatch.setattr(run, "run_allocation", broken)
    out = tmp_path / "new"
    rc, _, err = _cli(["run", config, "--out", out, "--no-progress"], capsys)
    assert rc == 2 and "simulated" in _one_error_line(err)
    assert not out.exists()


# --- 2. bad input into a finished run leaves it byte-unchanged --------------------------------


def _nan_catalogue(tmp_path) -> Path:
    n = 40
    rng = np.random.default_rng(0)
    x = rng.uniform(-20, 20, n)
    x[7] = np.nan
    path = tmp_path / "nanx.fits"
    Table({"TARGETID": np.arange(1, n + 1), "X_MM": x, "Y_MM": rng.uniform(-20, 20, n),
           "PRIORITY": np.ones(n), "NUMOBS": np.ones(n, int)}).write(path)  # fmt: skip
    return path


def test_bad_catalogue_into_a_finished_run_changes_nothing(base, tmp_path, capsys):
    config, out = _copy(base, tmp_path)
    cat = _nan_catalogue(tmp_path)
    bad = tmp_path / "nanx.toml"
    bad.write_text(TINY + f'\n[catalog]\nsource = "{cat}"\n')
    before = _snapshot(out)
    rc, _, err = _cli(["run", bad, "--out", out, "--no-progress"], capsys)
    assert rc == 2 and "X_MM" in _one_error_line(err)
    assert _snapshot(out) == before
    rc, text, _ = _cli(["run", config, "--out", out, "--no-progress"], capsys)
    assert rc == 0 and set(stage_lines(text).values()) == {"up to date, skipped"}


def test_bad_catalogue_into_a_new_folder_writes_nothing(tmp_path, capsys):
    cat = _nan_catalogue(tmp_path)
    bad = tmp_path / "nanx.toml"
    bad.write_text(TINY + f'\n[catalog]\nsource = "{cat}"\n')
    rc, _, err = _cli(["run", bad, "--out", tmp_path / "o", "--no-progress"], capsys)
    assert rc == 2 and not (tmp_path / "o").exists()


# --- 3. corrupt outputs are rebuilt, never believed -------------------------------------------


def test_emptied_allocation_is_rebuilt(base, tmp_path, capsys):
    config, out = _copy(base, tmp_path)
    (out / "allocation" / "allocation.fits").write_bytes(b"")
    rc, text, _ = _cli(["run", config, "--out", out, "--no-progress"], capsys)
    assert rc == 0
    assert "stage allocation: allocation.fits does not verify" in text
    assert stage_lines(text)["allocation"].startswith("done in")
    Table.read(out / "allocation" / "allocation.fits")  # a real table again


def test_half_length_trajectories_are_rebuilt(base, tmp_path, capsys):
    config, out = _copy(base, tmp_path)
    path = out / "position-field" / "trajectories.npz"
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    rc, text, _ = _cli(["run", config, "--out", out, "--no-progress"], capsys)
    assert rc == 0
    assert "stage position-field: trajectories.npz does not verify" in text
    with np.load(path) as z:
        assert "tip_xyz_mm" in z.files
    rc, text, _ = _cli(["run", config, "--out", out, "--no-progress"], capsys)
    assert rc == 0 and set(stage_lines(text).values()) == {"up to date, skipped"}, text


# --- 4-6. tracebacks, inconsistent folders, size guards ---------------------------------------


@pytest.fixture(scope="module")
def alloc_dir(tmp_path_factory):
    """A small allocation folder (``allocate``) and a fast positioning of its pass 1."""
    root = tmp_path_factory.mktemp("alloc")
    a = root / "a"
    argv = ["allocate", "--geometry", "desi-echidna", "--catalog", "poisson", "--field-deg", "0.2",
            "--passes", "2", "--seed", "1", "--trials-per-sp", "1e3", "--no-progress",
            "--out", str(a)]  # fmt: skip
    assert main(argv) == 0
    p = root / "p"
    assert main(["position", "--allocation", str(a), "--pass", "1", "--backend", "fast",
                 "--no-progress", "--out", str(p)]) == 0  # fmt: skip
    return a, p


def _edit_fits(path: Path, edit) -> None:
    t = Table.read(path)
    t = edit(t) or t
    t.write(path, overwrite=True)


def _set(col, row, value):
    def edit(t):
        data = np.array(t[col])
        data[row] = value
        t[col] = data

    return edit


def _set_assigned(col, value):
    """Set ``col`` of allocation.fits's first assigned fibre (the file lists every fibre)."""

    def edit(t):
        _set(col, int(np.argmax(np.asarray(t["ASSIGNED"]))), value)(t)

    return edit


def test_allocate_huge_field_is_one_line(tmp_path, capsys):
    for field in ("1e9", "25", "200"):
        rc, _, err = _cli(["allocate", "--geometry", "desi-echidna", "--catalog", "poisson",
                           "--field-deg", field, "--seed", "1", "--out", tmp_path / "x"],
                          capsys)  # fmt: skip
        assert rc == 2 and "--field-deg" in _one_error_line(err)
        assert not (tmp_path / "x").exists()


def test_dense_catalogue_is_refused_by_the_memory_estimate(tmp_path, capsys):
    n = 1_000_000
    rng = np.random.default_rng(0)
    cat = tmp_path / "dense.fits"
    Table({"TARGETID": np.arange(1, n + 1), "X_MM": rng.uniform(-40, 40, n),
           "Y_MM": rng.uniform(-40, 40, n), "PRIORITY": np.ones(n),
           "NUMOBS": np.ones(n, np.int32)}).write(cat)  # fmt: skip
    t0 = time.perf_counter()
    rc, _, err = _cli(["allocate", "--geometry", "desi-echidna", "--catalog", cat, "--field-deg",
                       "0.3", "--seed", "1", "--out", tmp_path / "x"], capsys)  # fmt: skip
    assert rc == 2 and "GiB" in _one_error_line(err) and "--max-memory-gb" in err
    assert time.perf_counter() - t0 < 30 and not (tmp_path / "x").exists()
    config = tmp_path / "dense.toml"
    config.write_text(TINY.replace("field_deg = 0.2", "field_deg = 0.3")
                      + f'\n[catalog]\nsource = "{cat}"\n')  # fmt: skip
    rc, _, err = _cli(["run", config, "--out", tmp_path / "o", "--no-progress"], capsys)
    assert rc == 2 and "GiB" in _one_error_line(err) and not (tmp_path / "o").exists()


def test_max_memory_gb_is_the_users_limit(tmp_path, capsys):
    argv = ["allocate", "--geometry", "desi-echidna", "--catalog", "poisson", "--field-deg", "0.2",
            "--seed", "1", "--trials-per-sp", "1e3", "--no-progress"]  # fmt: skip
    rc, _, err = _cli(argv + ["--max-memory-gb", "0.01", "--out", tmp_path / "x"], capsys)
    assert rc == 2 and "above --max-memory-gb (0.01 GiB)" in _one_error_line(err)
    for bad in ("0", "-1", "nan", "inf"):
        rc, _, err = _cli(argv + ["--max-memory-gb", bad, "--out", tmp_path / "x"], capsys)
        assert rc == 2 and "--max-memory-gb" in _one_error_line(err)
    config = tmp_path / "c.toml"
    config.write_text(TINY.replace("1e3", "1e3\nmax_memory_gb = 0.01"))
    rc, _, err = _cli(["run", config, "--out", tmp_path / "o", "--no-progress"], capsys)
    assert rc == 2 and "above [allocate] max_memory_gb (0.01 GiB)" in _one_error_line(err)


def test_max_memory_gb_is_not_part_of_the_allocation_key(base, tmp_path, capsys):
    config, out = _copy(base, tmp_path)
    raised = tmp_path / "raised.toml"
    raised.write_text(TINY.replace("1e3", "1e3\nmax_memory_gb = 64"))
    rc, text, _ = _cli(["run", raised, "--out", out, "--no-progress", "--max-memory-gb", "32"],
                       capsys)  # fmt: skip
    assert rc == 0 and set(stage_lines(text).values()) == {"up to date, skipped"}


def _alloc_copy(alloc_dir, tmp_path):
    a, p = alloc_dir
    dest = tmp_path / "a"
    shutil.copytree(a, dest)
    return dest, p


@pytest.mark.parametrize(
    "fname, edit, column",
    [
        ("allocation.fits", _set_assigned("X_MM", np.nan), "X_MM"),
        ("allocation.fits", _set("HOME_X_MM", 0, np.inf), "HOME_X_MM"),
        ("allocation.fits", _set("SPINE", 0, 99999), "SPINE"),
        ("homes.fits", lambda t: t[:10], "rows"),
    ],
)
def test_position_and_losses_refuse_an_inconsistent_allocation(
    alloc_dir, tmp_path, capsys, fname, edit, column
):
    a, _ = _alloc_copy(alloc_dir, tmp_path)
    _edit_fits(a / fname, edit)
    for argv in (
        ["position", "--allocation", a, "--pass", "1", "--backend", "fast", "--no-progress",
         "--out", tmp_path / "p"],
        ["losses", "--allocation", a, "--out", tmp_path / "l"],
    ):  # fmt: skip
        rc, _, err = _cli(argv, capsys)
        line = _one_error_line(err)
        assert rc == 2 and fname in line and column in line, line
        assert not (tmp_path / "p").exists() and not (tmp_path / "l").exists()


@pytest.mark.parametrize("value", [np.nan, np.inf])
def test_losses_refuses_non_finite_positions(alloc_dir, tmp_path, capsys, value):
    a, p0 = alloc_dir
    p = tmp_path / "p"
    shutil.copytree(p0, p)
    path = p / "trajectories.npz"
    with np.load(path) as z:
        arrays = dict(z)
    arrays["tip_xyz_mm"][-1, 0, 0] = value
    np.savez_compressed(path, **arrays)
    rc, _, err = _cli(["losses", "--allocation", a, "--positioning", p, "--out", tmp_path / "l"],
                      capsys)  # fmt: skip
    line = _one_error_line(err)
    assert rc == 2 and "trajectories.npz" in line and "tip_xyz_mm" in line
    assert not (tmp_path / "l").exists()


# --- 7. the minor ones ------------------------------------------------------------------------


def test_truncated_fits_is_exactly_one_line(alloc_dir, tmp_path, capsys):
    a, _ = _alloc_copy(alloc_dir, tmp_path)
    path = a / "allocation.fits"
    path.write_bytes(path.read_bytes()[:4000])
    rc, _, err = _cli(["position", "--allocation", a, "--pass", "1", "--backend", "fast",
                       "--no-progress", "--out", tmp_path / "p"], capsys)  # fmt: skip
    assert rc == 2 and "allocation.fits" in _one_error_line(err)


def test_stale_temporaries_are_swept_on_start(base, tmp_path, capsys):
    config, out = _copy(base, tmp_path)
    stale = [out / ".allocation.new-999999", out / "..allocation.new-999999.tmp-999999-abc",
             out / ".losses.old-999999", out / ".run.json.tmp-999999"]  # fmt: skip
    for path in stale[:3]:
        path.mkdir()
        (path / "junk").write_text("x")
    stale[3].write_text("{")
    partial = out / "position-field" / ".partial"
    partial.mkdir()
    (partial / "work").write_text("resumable")
    rc, text, _ = _cli(["run", config, "--out", out, "--no-progress"], capsys)
    assert rc == 0 and set(stage_lines(text).values()) == {"up to date, skipped"}
    for path in stale:
        assert not path.exists(), path
    assert (partial / "work").read_text() == "resumable"


def test_an_interrupted_swap_is_completed(base, tmp_path, capsys):
    """A complete new stage beside a missing one (killed between the two renames) goes in."""
    config, out = _copy(base, tmp_path)
    (out / "losses").rename(out / ".losses.new-999999")
    rc, text, _ = _cli(["run", config, "--out", out, "--no-progress"], capsys)
    assert rc == 0 and "stage losses: completed by an interrupted run" in text
    assert stage_lines(text)["losses"] == "up to date, skipped"


def test_a_symlinked_stage_is_replaced_without_leftovers(base, tmp_path, capsys):
    config, out = _copy(base, tmp_path)
    elsewhere = tmp_path / "elsewhere"
    (out / "losses").rename(elsewhere)
    (out / "losses").symlink_to(elsewhere)
    before = _snapshot(elsewhere)
    changed = tmp_path / "focus.toml"
    changed.write_text(TINY + '\n[losses]\nfocus = "home"\n')
    rc, text, _ = _cli(["run", changed, "--out", out, "--no-progress"], capsys)
    assert rc == 0 and stage_lines(text)["losses"].startswith("done in")
    assert (out / "losses").is_dir() and not (out / "losses").is_symlink()
    assert not [p for p in out.iterdir() if p.name.startswith(".losses")]
    assert _snapshot(elsewhere) == before


def test_a_failing_calibrate_leaves_no_temporary_and_does_not_name_it(tmp_path, capsys):
    import tempfile

    before = {p.name for p in Path(tempfile.gettempdir()).glob("calibrate-*")}
    rc, _, err = _cli(["calibrate", "--geometry", "desi-thetaphi", "--catalog", "poisson",
                       "--field-deg", "0.2",
                       "--passes", "1", "--seed", "1", "--trials-per-sp", "1e3",
                       "--error-fractions", "0.25", "--no-progress", "--out", tmp_path / "c"],
                      capsys)  # fmt: skip
    line = _one_error_line(err)
    assert rc == 2 and "calibrate-" not in line
    after = {p.name for p in Path(tempfile.gettempdir()).glob("calibrate-*")}
    assert after == before


def test_a_second_sweep_errs_on_its_first_line(tmp_path):
    import fcntl

    study = tmp_path / "study.toml"
    study.write_text(
        '[study]\nname = "t"\nworkers = 1\n[base.positioner]\nfield_deg = 0.2\npasses = 1\n'
        "[base.position]\npatch_spines = 0\n[grid]\nseed = [1]\n"
    )
    out = tmp_path / "s"
    out.mkdir()
    with open(out / ".sweep.lock", "a") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        proc = subprocess.run(
            [sys.executable, "-m", "echidna_sim.cli", "sweep", str(study), "--out", str(out),
             "--no-progress"], capture_output=True, text=True, timeout=120,
        )  # fmt: skip
    assert proc.returncode == 2, proc.stderr
    lines = [s for s in proc.stderr.splitlines() if s.strip()]
    assert len(lines) == 1 and "folder in use by another sweep" in lines[0], proc.stderr


def test_stepsize_into_a_closed_pipe_is_quiet():
    """The reader goes away before the first line (``| head -n 0``): no error, exit 0."""
    exe = Path(sys.executable).with_name("echidna-sim")
    proc = subprocess.run(
        f"'{exe}' stepsize --spine aesop --cycles 4 | head -n 0; exit ${{PIPESTATUS[0]}}",
        shell=True, executable="/bin/bash", capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert proc.returncode == 0 and proc.stderr == "", proc.stderr


def test_truncated_catalogue_is_exactly_one_line(tmp_path, capsys):
    cat = tmp_path / "m.fits"
    assert main(["mock", "--catalog", "desi-mock", "--geometry", "desi-echidna", "--field-deg",
                 "0.3", "--out", str(cat)]) == 0  # fmt: skip
    data = cat.read_bytes()
    cat.write_bytes(data[: len(data) // 2])
    rc, _, err = _cli(["allocate", "--geometry", "desi-echidna", "--catalog", cat, "--field-deg",
                       "0.3", "--seed", "1", "--out", tmp_path / "x"], capsys)  # fmt: skip
    assert rc == 2 and "m.fits" in _one_error_line(err) and "WARNING" not in err
    assert not (tmp_path / "x").exists()


# --- the content table: every artifact x every fault x every command that reads it ------------


def _col(col, value):
    return ("fits", _set(col, 0, value))


def _dtype(col, dtype):
    def edit(t):
        t[col] = np.asarray(t[col]).astype(dtype)

    return ("fits", edit)


def _drop(col):
    return ("fits", lambda t: t.remove_column(col))


def _npz(edit):
    return ("npz", edit)


def _js(edit):
    return ("json", edit)


def _npz_set(key, index, value):
    def edit(z):
        z[key] = z[key].copy()
        z[key][index] = value

    return edit


def _first_allocated_tid(t):
    data = np.array(t["TARGETID"])
    t["TARGETID"] = data + data.max() + 1000  # every allocated target no longer in targets.fits


def _npz_pop(key):
    return lambda z: z.pop(key)


# artifact -> fault -> (how to edit, what the one error line must name besides the file)
CONTENT_FAULTS = {
    "allocation.fits": {
        "nan": (("fits", _set_assigned("X_MM", np.nan)), "X_MM"),
        "inf": (_col("TILT", np.inf), "TILT"),
        "dtype": (_dtype("SPINE", float), "SPINE"),
        "missing": (_drop("TARGETID"), "TARGETID"),
        "rows": (("fits", lambda t: t[:-1]), "rows"),
        "foreign id": (_col("SPINE", 99999), "SPINE"),
    },
    "homes.fits": {
        "nan": (_col("HOME_X_MM", np.nan), "HOME_X_MM"),
        "inf": (_col("HOME_Y_MM", np.inf), "HOME_Y_MM"),
        "dtype": (_dtype("SPINE", float), "SPINE"),
        "missing": (_drop("DISABLED"), "DISABLED"),
        "rows": (("fits", lambda t: t[:10]), "rows"),
        "foreign id": (_col("PASS", 9), "PASS"),
    },
    "targets.fits": {
        "nan": (_col("X_MM", np.nan), "X_MM"),
        "inf": (_col("PRIORITY", np.inf), "PRIORITY"),
        "dtype": (_dtype("NUMOBS", float), "NUMOBS"),
        "missing": (_drop("CLASS"), "CLASS"),
        "rows": (("fits", lambda t: t[:-1]), "rows"),
        "foreign id": (("fits", _first_allocated_tid), "TARGETID"),
    },
    "trajectories.npz": {
        "nan": (_npz(_npz_set("tip_xyz_mm", (-1, 0, 0), np.nan)), "tip_xyz_mm"),
        "inf": (_npz(_npz_set("pivot_xyz_mm", (0, 0), np.inf)), "pivot_xyz_mm"),
        "dtype": (_npz(lambda z: z.__setitem__("spine", z["spine"].astype(float))), "spine"),
        "missing": (_npz(_npz_pop("t")), "t"),
        "rows": (_npz(lambda z: z.__setitem__("target_xy_mm", z["target_xy_mm"][:-1])),
                 "target_xy_mm"),
        "foreign id": (_npz(_npz_set("spine", 0, 99999)), "spine"),
    },
    "positioning.json": {
        "nan": (_js(lambda j: j["spine_geometry"].__setitem__("length_mm", float("nan"))),
                "length_mm"),
        "inf": (_js(lambda j: j["parameters"].__setitem__("pass", float("inf"))), "pass"),
        "dtype": (_js(lambda j: j["spines"][0].__setitem__("spine", "x")), "spines"),
        "missing": (_js(lambda j: j.pop("parameters")), "parameters"),
        "rows": (_js(lambda j: j["spines"].pop()), "spines"),
        "foreign id": (_js(lambda j: j["parameters"].__setitem__("pass", 9)), "pass"),
    },
}  # fmt: skip


def _apply(path: Path, how) -> None:
    kind, edit = how
    if kind == "fits":
        _edit_fits(path, edit)
    elif kind == "npz":
        with np.load(path) as z:
            arrays = dict(z)
        edit(arrays)
        np.savez_compressed(path, **arrays)
    else:
        data = json.loads(path.read_text())
        edit(data)
        path.write_text(json.dumps(data))


@pytest.mark.parametrize(
    "fname, fault", [(f, k) for f, faults in CONTENT_FAULTS.items() for k in faults]
)
def test_content_faults_through_every_reader(alloc_dir, tmp_path, capsys, fname, fault):
    a0, p0 = alloc_dir
    a, p = tmp_path / "a", tmp_path / "p"
    shutil.copytree(a0, a)
    shutil.copytree(p0, p)
    how, column = CONTENT_FAULTS[fname][fault]
    in_alloc = fname.endswith(".fits")
    _apply((a if in_alloc else p) / fname, how)
    commands = [
        ["check", "--positioning", p, "--allocation", a, "--out", tmp_path / "o"],
        ["losses", "--allocation", a, "--positioning", p, "--out", tmp_path / "o"],
    ]
    if in_alloc:
        commands.append(["position", "--allocation", a, "--pass", "1", "--backend", "fast",
                         "--no-progress", "--out", tmp_path / "o"])  # fmt: skip
    for argv in commands:
        rc, _, err = _cli(argv, capsys)
        line = _one_error_line(err)
        assert rc == 2, (argv[0], line)
        assert fname in line and column in line, (argv[0], line)
        assert not (tmp_path / "o").exists(), argv[0]


# --- fault injection: every output of a finished run, corrupted three ways --------------------


def _corrupt(path: Path, mode: str) -> bytes:
    data = path.read_bytes()
    if mode == "truncate":
        new = data[: len(data) // 2]
    elif mode == "zero":
        new = bytes(len(data))
    else:  # flip 16 bytes in the middle
        mid = len(data) // 2
        new = data[:mid] + bytes(b ^ 0xFF for b in data[mid : mid + 16]) + data[mid + 16 :]
    path.write_bytes(new)
    return new


def _outputs(out: Path) -> list[str]:
    files = [str(p.relative_to(out)) for p in sorted(out.rglob("*")) if p.is_file()]
    return [f for f in files if not Path(f).name.startswith(".")]


FAULT_MODES = ("truncate", "zero", "flip")
# every output in every mode takes three times as long: ECHIDNA_SIM_EXHAUSTIVE=1 runs that
EXHAUSTIVE = os.environ.get("ECHIDNA_SIM_EXHAUSTIVE") == "1"


@pytest.mark.parametrize("mode", FAULT_MODES)
def test_fault_injection_every_output_is_rebuilt_or_refused(base, tmp_path, capsys, mode):
    """Each output is corrupted and the run must rebuild it or refuse with one line.  In the
    suite each file meets one of the three modes in turn (file k: mode k mod 3), so every file and
    every mode is covered; ``ECHIDNA_SIM_EXHAUSTIVE=1`` tries every file in every mode."""
    config, out0 = base
    files = _outputs(out0)
    assert len(files) >= 25, files  # seven stages' outputs and records, run.json, report.html
    outcome = {"rebuilt": 0, "refused": 0}
    for k, rel in enumerate(files):
        if not EXHAUSTIVE and FAULT_MODES[k % len(FAULT_MODES)] != mode:
            continue
        out = tmp_path / f"f{k}"
        shutil.copytree(out0, out)
        bad = _corrupt(out / rel, mode)
        rc, text, err = _cli(["run", config, "--out", out, "--no-progress"], capsys)
        where = f"{rel} ({mode})"
        if rc == 2:
            _one_error_line(err)
            outcome["refused"] += 1
            continue
        assert rc == 0, (where, err)
        assert (out / rel).read_bytes() != bad, f"{where}: the corrupt file was believed"
        stage = rel.split("/")[0]
        if stage in STAGES:
            assert stage_lines(text)[stage] != "up to date, skipped", where
        elif rel == "report.html":
            assert "report.html does not verify" in text, where
        outcome["rebuilt"] += 1
        shutil.rmtree(out)
    with capsys.disabled():
        print(f"\n{mode}: {sum(outcome.values())} of {len(files)} files, {outcome}")


# the artifacts only `run` reads: a content fault with its digest re-recorded (so that only the
# reader can catch it) is still rebuilt, and the reader names the file and column
RUN_FAULTS = {
    ("allocation", "candidates.fits"): {
        "nan": (_col("TILT", np.nan), "TILT"),
        "inf": (_col("TILT", np.inf), "TILT"),
        "dtype": (_dtype("SPINE", float), "SPINE"),
        "missing": (_drop("TARGETID"), "TARGETID"),
        "rows": (("fits", lambda t: t[:-1]), "rows"),
        "foreign id": (_col("PASS", 9), "PASS"),
    },
    ("check-field", "pairs.fits"): {
        "nan": (_col("MIN_DISTANCE_MM", np.nan), "MIN_DISTANCE_MM"),
        "inf": (_col("MIN_DISTANCE_MM", np.inf), "MIN_DISTANCE_MM"),
        "dtype": (_dtype("SPINE_A", float), "SPINE_A"),
        "missing": (_drop("ENVELOPE_CONFLICT"), "ENVELOPE_CONFLICT"),
        "rows": (("fits", lambda t: t[:-1]), "rows"),
        "foreign id": (_col("SPINE_B", 99999), "SPINE_B"),
    },
    ("losses", "losses.fits"): {
        "nan": (_col("SN_LOSS", np.nan), "SN_LOSS"),
        "inf": (_col("TILT_DEG", np.inf), "TILT_DEG"),
        "dtype": (_dtype("PASS", float), "PASS"),
        "missing": (_drop("SPEED_LOSS"), "SPEED_LOSS"),
        "rows": (("fits", lambda t: t[:-1]), "rows"),
        "foreign id": (_col("SPINE", 99999), "SPINE"),
    },
}  # fmt: skip


def _rerecord(folder: Path) -> None:
    """Make ``stage.json`` agree with the files as they are now (size and SHA-256)."""
    rec_path = folder / "stage.json"
    rec = json.loads(rec_path.read_text())
    for name in rec["outputs"]:
        data = (folder / name).read_bytes()
        rec["outputs"][name] = {"bytes": len(data), "sha256": hashlib.sha256(data).hexdigest()}
    rec_path.write_text(json.dumps(rec))


@pytest.mark.parametrize(
    "stage, fname, fault", [(*k, f) for k, faults in RUN_FAULTS.items() for f in faults]
)
def test_run_readers_catch_what_digests_cannot(base, tmp_path, capsys, stage, fname, fault):
    from echidna_sim import artifacts

    config, out = _copy(base, tmp_path)
    how, column = RUN_FAULTS[(stage, fname)][fault]
    _apply(out / stage / fname, how)
    _rerecord(out / stage)
    alloc = artifacts.read_allocation(out / "allocation") if stage != "allocation" else None
    with pytest.raises(InputError) as exc:
        if stage == "allocation":
            artifacts.read_allocation(out / stage, full=True)
        elif stage == "losses":
            artifacts.read_losses(out / stage, alloc)
        else:
            artifacts.read_check(out / stage, artifacts.read_positioning(out / "position-field"))
    assert fname in str(exc.value) and column in str(exc.value), str(exc.value)
    assert "\n" not in str(exc.value)
    if fault != next(iter(RUN_FAULTS[(stage, fname)])) and not EXHAUSTIVE:
        return  # the rebuild is the same for any fault the reader catches: once per stage
    rc, text, _ = _cli(["run", config, "--out", out, "--no-progress"], capsys)
    assert rc == 0
    assert f"stage {stage}: its outputs do not verify" in text, text
    assert stage_lines(text)[stage].startswith("done in")


# --- found by review: the edges of the promises above -----------------------------------------


def test_an_interrupted_swap_keeps_the_old_stage(base, tmp_path, capsys):
    """Killed after the old folder was moved aside and before the new one went in."""
    config, out = _copy(base, tmp_path)
    (out / "losses").rename(out / ".losses.old-999999")
    rc, text, _ = _cli(["run", config, "--out", out, "--no-progress"], capsys)
    assert rc == 0 and "stage losses: kept from before an interrupted run" in text
    assert stage_lines(text)["losses"] == "up to date, skipped"


FLAT_DESI = """description = "DESI Echidna, in the flat positioner layout of before designs"
kind = "spine"
pitch_mm = 10.4
patrol_radius_mm = 10.4
exclusion_mm = 0.625
spine_length_mm = 250.0
plate_scale_mm_per_arcsec = 0.0722222
passes = 5
field_deg = 3.0
move_error_fraction = 0.25
dither = "r2"
"""


def test_a_design_beyond_the_optics_model_skips_losses(tmp_path, capsys):
    wide = tmp_path / "wide.toml"  # a flat positioner file of before designs: spine matched
    wide.write_text(FLAT_DESI.replace("patrol_radius_mm = 10.4", "patrol_radius_mm = 52.0"))
    config = tmp_path / "wide_run.toml"
    config.write_text(TINY.replace('"desi-echidna"', f'"{wide}"'))
    rc, text, _ = _cli(["run", config, "--out", tmp_path / "o", "--no-progress"], capsys)
    assert rc == 0, text
    line = stage_lines(text)["losses"]
    assert line.startswith("not run, no tilt losses") and "20%" in line
    assert not (tmp_path / "o" / "losses").exists()


def test_resuming_needs_no_memory(base, tmp_path, capsys):
    config, out = _copy(base, tmp_path)
    rc, text, _ = _cli(["run", config, "--out", out, "--no-progress", "--max-memory-gb", "0.01"],
                       capsys)  # fmt: skip
    assert rc == 0 and set(stage_lines(text).values()) == {"up to date, skipped"}


def test_a_folder_with_a_foreign_run_json_is_refused_untouched(base, tmp_path, capsys):
    config, _ = base
    out = tmp_path / "notes"
    (out / "report").mkdir(parents=True)
    (out / "run.json").write_text("my notes")
    (out / "report" / "thesis.tex").write_text("\\documentclass{article}")
    before = _snapshot(out)
    rc, _, err = _cli(["run", config, "--out", out, "--no-progress"], capsys)
    assert rc == 2 and "holds no earlier run" in _one_error_line(err)
    assert _snapshot(out) == before and not (out / LOCK).exists()


def test_a_record_without_run_time_is_rebuilt(base, tmp_path, capsys):
    config, out = _copy(base, tmp_path)
    rec = json.loads((out / "losses" / "stage.json").read_text())
    rec["seconds"] = None
    (out / "losses" / "stage.json").write_text(json.dumps(rec))
    rc, text, _ = _cli(["run", config, "--out", out, "--no-progress"], capsys)
    assert rc == 0 and "stage losses: stage.json has no run time; rebuilding" in text


def test_an_unrecorded_file_in_a_stage_is_rebuilt(base, tmp_path, capsys):
    config, out = _copy(base, tmp_path)
    (out / "check-field" / "extra.fits").write_bytes(b"x")
    rc, text, _ = _cli(["run", config, "--out", out, "--no-progress"], capsys)
    assert rc == 0 and "stage check-field: extra.fits is not in stage.json" in text
    assert not (out / "check-field" / "extra.fits").exists()


def test_an_internal_error_is_one_line_and_exit_3(base, tmp_path, capsys, monkeypatch):
    import echidna_sim.pipeline.run as run

    def bug(*a, **k):
        raise TypeError("a bug")

    monkeypatch.setattr(run, "verdict", bug)
    config, out = _copy(base, tmp_path)
    rc, _, err = _cli(["run", config, "--out", out, "--no-progress"], capsys)
    lines = [s for s in err.splitlines() if s.strip()]
    assert rc == 3 and len(lines) == 1 and "internal error: TypeError: a bug" in lines[0]


def test_other_commands_refuse_a_locked_run_folder(tmp_path, capsys):
    out = tmp_path / "busy"
    out.mkdir()
    with RunFolder(out):
        rc, _, err = _cli(["allocate", "--geometry", "desi-echidna", "--catalog", "poisson",
                           "--field-deg", "0.2", "--seed", "1", "--trials-per-sp", "1e3",
                           "--no-progress", "--out", out], capsys)  # fmt: skip
    assert rc == 2 and "folder in use by another run" in _one_error_line(err)
    assert [p.name for p in out.iterdir()] == [LOCK]
