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


# --- format 2: units, header cards, every fibre, and folders of format 1 -----------------------


@pytest.fixture(scope="module")
def folders(made):
    """An allocation, a positioning of its pass 2, its check and its losses, as folders."""
    from echidna_sim.collide.check import write_check
    from echidna_sim.optics.losses import write_losses

    root, _, _ = made
    alloc, pos = root / "alloc", root / "pos"
    write_check(run_check(CheckConfig(str(pos), str(alloc))), root / "check")
    write_losses(run_losses(LossesConfig(str(alloc), positioning=str(pos))), root / "losses")
    return root


def _declared() -> dict:
    from allocator.outputs import SCHEMAS
    from echidna_sim.artifacts.check import COLLIDED, PAIR_COLUMNS
    from echidna_sim.artifacts.losses import LOSS_COLUMNS, SUMMARY_COLUMNS

    out = {f"alloc/{name}": {c.name: c.unit for c in cols} for name, cols in SCHEMAS.items()}
    out["check/pairs.fits"] = {c.name: c.unit for c in PAIR_COLUMNS + (COLLIDED,)}
    out["check/collisions.fits"] = {c.name: c.unit for c in PAIR_COLUMNS}
    out["losses/losses.fits"] = {c.name: c.unit for c in LOSS_COLUMNS}
    out["losses/losses_summary.ecsv"] = {c.name: c.unit for c in SUMMARY_COLUMNS}
    return out


def test_every_output_column_has_its_declared_unit_and_every_table_its_cards(folders):
    from astropy import units as u
    from astropy.io import fits
    from astropy.table import Table

    from allocator.outputs import FORMAT_VERSION, package_version

    for rel, units in _declared().items():
        t = Table.read(folders / rel)
        assert set(t.colnames) <= set(units), (rel, set(t.colnames) - set(units))
        for name in t.colnames:
            want = units[name]
            got = t[name].unit
            assert got is None if want is None else got == u.Unit(want), (rel, name, got)
        if rel.endswith(".fits"):
            header = fits.getheader(folders / rel, 1)
            assert header["DESIGN"] == "desi-echidna" and len(header["DESIGNSH"]) == 64, rel
            assert header["FORMATV"] == FORMAT_VERSION and header["VERSION"] == package_version()
            assert isinstance(header["SEED"], int), rel
            assert "DATE" not in header and "RA_CEN" not in header, rel  # Poisson: no sky


def test_allocation_fits_lists_every_fibre_of_every_pass(made):
    from astropy.table import Table

    root, run, _ = made
    t = Table.read(root / "alloc" / "allocation.fits")
    homes = run.homes
    assert len(t) == homes.n_passes * homes.n_spines
    assert np.array_equal(t["PASS"], np.repeat(np.arange(1, homes.n_passes + 1), homes.n_spines))
    assigned = np.asarray(t["ASSIGNED"])
    assert 0 < assigned.sum() < len(t)
    assert np.array_equal(np.ma.getmaskarray(t["TARGETID"]), ~assigned)
    for col in ("X_MM", "Y_MM", "TILT", "TILT_DEG"):
        values = np.ma.filled(t[col].astype(float), np.nan)
        assert np.isnan(values[~assigned]).all() and np.isfinite(values[assigned]).all(), col
    assert np.isnan(np.ma.filled(t["RA"].astype(float), np.nan)).all()  # no sky: NaN
    alloc = read_allocation(root / "alloc")
    assert len(alloc.fibres) == len(t) and len(alloc.allocation) == assigned.sum()
    assert alloc.format_version == 2 and alloc.summary["format_version"] == 2


def _to_format_1(src, dest):
    """``src`` rewritten as a folder of format 1: assigned fibres only, no units, no new
    columns, cards or summary keys."""
    import json
    import shutil

    from astropy.table import Table

    shutil.copytree(src, dest)
    new = {"allocation.fits": ("TILT_DEG", "ASSIGNED", "RA", "DEC"), "targets.fits": ("RA", "DEC")}
    for name in ("allocation.fits", "targets.fits", "homes.fits", "candidates.fits"):
        t = Table.read(dest / name)
        if name == "allocation.fits":
            t = t[np.asarray(t["ASSIGNED"])]
            t["TARGETID"] = np.asarray(np.ma.getdata(t["TARGETID"]))
        t.remove_columns([c for c in new.get(name, ()) if c != "TILT_DEG"])
        for c in t.colnames:
            t[c] = np.ma.getdata(t[c]) if name != "allocation.fits" else np.asarray(t[c])
            t[c].unit = None
        t.meta = {k: v for k, v in t.meta.items() if k in ("DESIGN", "DESIGNSH")}
        t.write(dest / name, overwrite=True)
    s = json.loads((dest / "summary.json").read_text())
    s.pop("format_version")
    s.pop("sky")
    (dest / "summary.json").write_text(json.dumps(s))


def test_a_folder_of_format_1_is_read_the_same(made, tmp_path):
    from echidna_sim.physics.position import load_pass

    root, _, _ = made
    _to_format_1(root / "alloc", tmp_path / "old")
    old, new = read_allocation(tmp_path / "old", full=True), read_allocation(root / "alloc")
    assert old.format_version == 1 and "ASSIGNED" not in old.fibres.colnames
    _same_table(old.allocation[new.allocation.colnames[:10]],
                new.allocation[new.allocation.colnames[:10]])  # fmt: skip
    assert old.allocation["X_MM"].unit == "mm"  # the declared unit, given on reading
    for p in (1, 2):
        a, b = (load_pass(PositionConfig("x", pass_number=p), f) for f in (old, new))
        for key in ("spine", "pivot_xy_mm", "target_xy_mm", "target_id", "role"):
            x, y = getattr(a, key), getattr(b, key)
            assert np.array_equal(x, y, equal_nan=x.dtype.kind == "f"), (p, key)
    lo = run_losses(LossesConfig(str(tmp_path / "old"), positioning=str(root / "pos")))
    ln = run_losses(LossesConfig(str(root / "alloc"), positioning=str(root / "pos")))
    _same_table(lo["table"], ln["table"])


@pytest.mark.parametrize(
    "row, edit, needle",
    [
        ("unassigned", lambda t, k: t["TARGETID"].__setitem__(k, 1), "must be null"),
        ("assigned", lambda t, k: t["TARGETID"].mask.__setitem__(k, True), "TARGETID is null"),
        ("assigned", lambda t, k: t["ASSIGNED"].__setitem__(k, False), "must be null"),
        ("unassigned", lambda t, k: t["X_MM"].__setitem__(k, 1.0), "must be NaN"),
    ],
)
def test_a_fibre_half_assigned_is_one_line(made, tmp_path, row, edit, needle):
    import shutil

    from astropy.table import Table

    from allocator import InputError

    root, _, _ = made
    shutil.copytree(root / "alloc", tmp_path / "a")
    path = tmp_path / "a" / "allocation.fits"
    t = Table.read(path)
    t["X_MM"] = np.ma.filled(t["X_MM"].astype(float), np.nan)
    assigned = np.asarray(t["ASSIGNED"])
    edit(t, int(np.argmax(assigned if row == "assigned" else ~assigned)))
    t.write(path, overwrite=True)
    with pytest.raises(InputError) as info:
        read_allocation(tmp_path / "a")
    text = str(info.value)
    assert "allocation.fits" in text and needle in text and len(text.splitlines()) == 1


def test_a_focal_plane_catalogue_under_a_sky_frame_gets_ra_dec(made):
    import dataclasses

    from allocator.outputs import allocation_tables
    from allocator.sky import Pointing, Sky, sky_to_mm

    _, run, _ = made
    sky = Sky((Pointing(210.0, -30.0),), "given", "TAN")
    tables = allocation_tables(
        dataclasses.replace(run, catalog=dataclasses.replace(run.catalog, sky=sky))
    )
    t = tables["targets.fits"]
    scale = run.positioner.plate_scale_mm_per_arcsec
    x, y = sky_to_mm(np.asarray(t["RA"]), np.asarray(t["DEC"]), Pointing(210.0, -30.0), scale)
    assert np.allclose(np.c_[x, y], run.catalog.xy_mm, rtol=0, atol=1e-9)
    assert tables["allocation.fits"].meta["RA_CEN"] == 210.0
