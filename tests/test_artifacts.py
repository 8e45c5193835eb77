"""Artifacts in memory are the artifacts on disk: a stage handed the objects computes what it
computes from the folders, and calibrate works without a folder."""

import numpy as np
import pytest

from allocator import AllocationConfig, AnnealSettings, run_allocation
from allocator.outputs import write_allocation
from echidna_sim.artifacts import allocation_of, read_allocation, read_positioning
from echidna_sim.collide.calibrate import CalibrationConfig, run_calibration
from echidna_sim.collide.check import CheckConfig, run_check
from echidna_sim.optics.losses import LossesConfig, run_losses
from echidna_sim.physics.position import (
    PositionConfig,
    positioning_of,
    run_position,
    write_position,
)


@pytest.fixture(scope="module")
def made(tmp_path_factory):
    root = tmp_path_factory.mktemp("artifacts")
    run = run_allocation(
        AllocationConfig(field_deg=0.25, passes=2, anneal=AnnealSettings(trials_per_sp=1e3))
    )
    write_allocation(run, root / "alloc")
    pos_run = run_position(
        PositionConfig(str(root / "alloc"), pass_number=2, backend="fast", seed=4)
    )
    write_position(pos_run, root / "pos")
    return root, run, pos_run


def _same_table(a, b):
    assert a.colnames == b.colnames
    for c in a.colnames:
        x, y = np.asarray(a[c]), np.asarray(b[c])
        assert x.dtype == y.dtype and np.array_equal(x, y, equal_nan=x.dtype.kind == "f"), c


def test_an_allocation_in_memory_is_the_one_read_back(made):
    root, run, _ = made
    mem, disk = allocation_of(run), read_allocation(root / "alloc")
    assert mem.folder is None and mem.summary == disk.summary
    assert (mem.n_spines, mem.n_passes, mem.type_names) == (
        disk.n_spines, disk.n_passes, disk.type_names)  # fmt: skip
    for name in ("homes", "allocation", "targets"):
        _same_table(getattr(mem, name), getattr(disk, name))


def test_a_positioning_in_memory_is_the_one_read_back(made):
    root, _, pos_run = made
    mem, disk = positioning_of(pos_run), read_positioning(root / "pos")
    assert mem.report == disk.report and mem.folder is None
    assert sorted(mem.arrays) == sorted(disk.arrays)
    for key in mem.arrays:
        x, y = mem.arrays[key], disk.arrays[key]
        assert x.dtype == y.dtype and np.array_equal(x, y, equal_nan=x.dtype.kind == "f"), key
    assert np.array_equal(mem.role, disk.role) and np.array_equal(mem.spine, disk.spine)


def test_stages_given_objects_compute_what_they_compute_from_folders(made):
    root, run, pos_run = made
    alloc, pos = allocation_of(run), positioning_of(pos_run)
    cfg = CheckConfig(str(root / "pos"), str(root / "alloc"))
    a, b = run_check(cfg), run_check(cfg, pos, alloc)
    assert np.array_equal(a.result.min_distance_mm, b.result.min_distance_mm)
    assert np.array_equal(a.result.collided, b.result.collided)
    assert np.array_equal(a.envelope_conflict, b.envelope_conflict)
    lc = LossesConfig(str(root / "alloc"), positioning=str(root / "pos"))
    la, lb = run_losses(lc), run_losses(lc, alloc, pos)
    _same_table(la["table"], lb["table"])
    again = run_position(PositionConfig("x", pass_number=2, backend="fast", seed=4),
                         allocation=alloc)  # fmt: skip
    assert np.array_equal(again.result.tip_xyz_mm, pos_run.result.tip_xyz_mm)


def test_calibrate_writes_no_folder(tmp_path, monkeypatch):
    import tempfile

    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    out = run_calibration(
        CalibrationConfig(
            "desi-echidna",
            "poisson",
            0.2,
            1,
            error_fractions=(0.25,),
            schemes=("golf",),
            trials_per_sp=1e3,
        ),  # fmt: skip
        progress=False,
    )
    assert list(tmp_path.iterdir()) == []
    assert len(out["rows"]) == 1 and out["rows"][0]["pair_moves"] > 0
