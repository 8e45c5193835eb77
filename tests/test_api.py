"""The Python API: the README's example runs as written; each function returns the artifact its
command's folder is read as, whose ``save`` writes what the command writes."""

import re
from pathlib import Path

import numpy as np
import pytest

import echidna_sim as es
from allocator import InputError
from echidna_sim.artifacts import (
    AllocationFolder,
    CheckFolder,
    LossesFolder,
    Positioning,
    read_allocation,
    read_check,
    read_losses,
    read_positioning,
)
from echidna_sim.cli import main

ROOT = Path(__file__).resolve().parent.parent
SMALL = {"field_deg": 0.25, "trials_per_sp": 300}


@pytest.fixture(scope="module")
def alloc():
    return es.allocate("poisson", passes=2, seed=3, **SMALL)


def test_the_readme_example_runs(tmp_path, monkeypatch, capsys):
    text = (ROOT / "README.md").read_text()
    section = text.split("## Python API", 1)[1].split("\n## ", 1)[0]
    (code,) = re.findall(r"```python\n(.*?)```", section, re.S)
    assert len(code.splitlines()) <= 12
    monkeypatch.chdir(tmp_path)
    exec(compile(code, "README.md", "exec"), {})
    out = capsys.readouterr().out
    assert re.search(r"yield \d+\.\d%", out) and "TARGETID" in out
    assert (tmp_path / "my-allocation" / "allocation.fits").is_file()


def test_allocate_saves_what_the_command_writes(alloc, tmp_path):
    assert isinstance(alloc, AllocationFolder) and alloc.folder is None
    api = alloc.save(tmp_path / "api")
    argv = ["allocate", "--geometry", "desi-echidna", "--catalog", "poisson", "--passes", "2",
            "--seed", "3", "--field-deg", "0.25", "--trials-per-sp", "300", "--no-progress",
            "--out", str(tmp_path / "cli")]  # fmt: skip
    assert main(argv) == 0
    for name in ("allocation.fits", "targets.fits", "homes.fits", "candidates.fits",
                 "conflicts.npz"):  # fmt: skip
        assert (api / name).read_bytes() == (tmp_path / "cli" / name).read_bytes(), name
    back = read_allocation(api, full=True)
    mem, disk = alloc.tables(), back.tables()
    assert sorted(mem) == sorted(disk) == sorted(
        ["allocation.fits", "targets.fits", "homes.fits", "candidates.fits"])  # fmt: skip
    for name in mem:
        assert mem[name].colnames == disk[name].colnames, name
        for c in mem[name].colnames:
            x, y = np.asarray(mem[name][c]), np.asarray(disk[name][c])
            assert np.array_equal(x, y, equal_nan=x.dtype.kind == "f"), (name, c)
            assert mem[name][c].unit == disk[name][c].unit, (name, c)
    assert back.summary["yields"] == alloc.summary["yields"]
    copy = back.save(tmp_path / "copy")  # a folder read from disk saves as a copy
    assert (copy / "allocation.fits").read_bytes() == (api / "allocation.fits").read_bytes()


def test_position_check_losses_in_memory_are_their_folders(alloc, tmp_path):
    pos = es.position(alloc, pass_number=2, backend="fast", spines=12, seed=5)
    assert isinstance(pos, Positioning) and pos.allocation is alloc
    assert pos.summary["parameters"]["pass"] == 2 and len(pos.tables()["spines"]) == 12
    chk = es.check(pos)
    assert isinstance(chk, CheckFolder) and chk.summary["counts"]["spines"] == 12
    loss = es.losses(alloc, pos, focus="rms")
    assert isinstance(loss, LossesFolder) and loss.summary["parameters"]["focus_mode"] == "rms"
    assert len(loss.tables()["losses.fits"]) == len(alloc.allocation)
    a = alloc.save(tmp_path / "a")
    p = read_positioning(pos.save(tmp_path / "p"))
    assert np.array_equal(p.tip, pos.tip) and p.report == pos.report
    c = read_check(chk.save(tmp_path / "c"), p)
    for name, table in chk.tables().items():
        assert np.array_equal(np.asarray(c.tables()[name]["MIN_DISTANCE_MM"]),
                              np.asarray(table["MIN_DISTANCE_MM"])), name  # fmt: skip
    lf = read_losses(loss.save(tmp_path / "l"), read_allocation(a))
    assert np.array_equal(np.asarray(lf.table["SN_LOSS"]), np.asarray(loss.table["SN_LOSS"]))
    # folders in, the same numbers out
    again = es.losses(tmp_path / "a", tmp_path / "p", focus="rms")
    assert np.array_equal(np.asarray(again.table["SN_LOSS"]), np.asarray(loss.table["SN_LOSS"]))
    assert es.check(tmp_path / "p", a).summary["counts"] == chk.summary["counts"]
    with pytest.raises(InputError, match="give allocation="):  # made from one in memory
        es.check(tmp_path / "p")


@pytest.mark.parametrize(
    "call, needle",
    [
        (lambda a: es.allocate("poisson", field_dge=0.3), "field_dge"),
        (lambda a: es.allocate("poisson", trials_per_sp=-1, field_deg=0.2), "trials_per_sp"),
        (lambda a: es.allocate(42), "catalog must be"),
        (lambda a: es.position(a, backend="fast", tolerence_um=3), "tolerence_um"),
        (lambda a: es.position(a, backend="fast", pass_number=9), "pass_number"),
        (lambda a: es.check(42), "positioning must be"),
        (lambda a: es.losses("no-such-folder"), "no-such-folder"),
        (lambda a: es.losses(a, nois="sky"), "nois"),
    ],
)
def test_bad_options_are_one_line_errors(alloc, call, needle):
    with pytest.raises(InputError) as info:
        call(alloc)
    assert needle in str(info.value) and len(str(info.value).splitlines()) == 1


def test_allocate_takes_an_astropy_table(tmp_path):
    from astropy.table import Table

    xy = np.random.default_rng(0).uniform(-20, 20, size=(60, 2))
    cat = Table({"TARGETID": np.arange(100, 160), "X_MM": xy[:, 0], "Y_MM": xy[:, 1],
                 "NUMOBS": np.ones(60, int)})  # fmt: skip
    cat.write(tmp_path / "c.ecsv")
    from_file = es.allocate(tmp_path / "c.ecsv", passes=1, **SMALL)
    assert from_file.summary["parameters"]["catalog"] == str(tmp_path / "c.ecsv")
    from_table = es.allocate(cat, passes=1, **SMALL)
    assert from_table.summary["parameters"]["catalog"] == "<table>"
    assert np.array_equal(np.asarray(from_table.fibres["TARGETID"]),
                          np.asarray(from_file.fibres["TARGETID"]))  # fmt: skip


def test_a_sky_catalogue_carries_its_centre_and_positions(tmp_path):
    from astropy.io import fits
    from astropy.table import Table

    rng = np.random.default_rng(1)
    n = 60
    cat = Table({"TARGETID": np.arange(1, n + 1), "RA": 150 + rng.uniform(-0.1, 0.1, n),
                 "DEC": 2 + rng.uniform(-0.1, 0.1, n), "NUMOBS": np.ones(n, int),
                 "OBSCONDITIONS": np.full(n, 3)})  # fmt: skip
    cat.meta.update({"RA_CEN": 150.0, "DEC_CEN": 2.0})
    cat.write(tmp_path / "sky.ecsv")
    alloc = es.allocate(tmp_path / "sky.ecsv", passes=2, **SMALL)
    assert alloc.summary["sky"]["ra_cen_deg"] == 150.0
    out = read_allocation(alloc.save(tmp_path / "a"))
    for name in ("allocation.fits", "targets.fits", "homes.fits", "candidates.fits"):
        header = fits.getheader(tmp_path / "a" / name, 1)
        assert (header["RA_CEN"], header["DEC_CEN"], header["PROJ"]) == (150.0, 2.0, "TAN")
    t = out.targets
    order = np.argsort(np.asarray(t["TARGETID"]))
    assert np.allclose(np.asarray(t["RA"])[order], cat["RA"], rtol=0, atol=1e-12)
    assert np.array_equal(np.asarray(t["OBSCONDITIONS"])[order], cat["OBSCONDITIONS"])
    a = out.allocation
    rows = np.searchsorted(np.asarray(cat["TARGETID"]), np.asarray(a["TARGETID"]))
    got = np.c_[np.asarray(cat["RA"])[rows], np.asarray(cat["DEC"])[rows]]
    assert len(a) > 0 and np.allclose(np.c_[a["RA"], a["DEC"]], got, rtol=0, atol=1e-12)
