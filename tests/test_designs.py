"""Designs: one TOML file per instrument, found again by name and digest, never by numbers."""

import json
import re
from pathlib import Path

import pytest
from astropy.io import fits

from allocator import InputError, load_positioner, preset_names
from echidna_sim.cli import main
from echidna_sim.data import designs_dir
from echidna_sim.design import (
    design_names,
    load_design,
    load_optics_preset,
    load_spine_preset,
    optics_preset_names,
    spine_preset_names,
)

TINY = ["--field-deg", "0.2", "--passes", "1", "--trials-per-sp", "1e3", "--no-progress"]


def test_every_design_loads_with_the_sections_it_needs():
    assert set(design_names()) == {"desi-echidna", "4most-echidna", "4most-aesop",
                                   "4most-aesop-circle", "desi-thetaphi", "despec-mohawk", "fmos",
                                   "sdss-v-wok"}  # fmt: skip
    for name in design_names():
        d = load_design(name)
        assert d.positioner.name == name and len(d.digest) == 64 and not d.legacy
        if d.spine is not None:  # one number, one place: the spine's lattice is the design's
            assert d.spine.geometry.pitch_mm == d.positioner.pitch_mm
            assert d.spine.geometry.patrol_radius_mm == d.positioner.patrol_radius_mm
            assert d.spine.geometry.spine_length_mm == d.positioner.spine_length_mm
        if d.optics is not None:
            assert (d.optics.length_mm, d.optics.patrol_radius_mm) == (
                d.positioner.spine_length_mm, d.positioner.patrol_radius_mm)  # fmt: skip
    thetaphi = load_design("desi-thetaphi")
    assert thetaphi.spine is None and thetaphi.optics is None
    mohawk = load_design("despec-mohawk").spine
    assert mohawk.name == "mohawk" and mohawk.geometry.pitch_mm == 6.0
    assert mohawk.geometry.ferrule_radius_mm == 0.3
    assert load_design("fmos").positioner.pitch_mm == 7.2


def test_a_name_names_one_section_however_many_designs_share_it():
    """A spine or optics name shared by designs means one and the same section."""
    for names, attr in ((spine_preset_names(), "spine"), (optics_preset_names(), "optics")):
        for name in names:
            found = [getattr(load_design(d), attr) for d in design_names()]
            same = [p for p in found if p is not None and p.name == name]
            assert all(p.to_dict() | {"source": ""} == same[0].to_dict() | {"source": ""}
                       for p in same), name  # fmt: skip
    assert {"desi", "aesop", "fmos", "mohawk"} <= set(spine_preset_names())
    assert {"desi", "4most"} <= set(optics_preset_names())
    assert load_spine_preset("aesop").geometry.pitch_mm == 9.542
    assert load_optics_preset("4most").patrol_radius_mm == 11.5
    assert load_spine_preset("4most-aesop") == load_spine_preset("aesop")


def test_a_design_file_is_checked_key_by_key(tmp_path):
    text = (designs_dir() / "desi-echidna.toml").read_text()
    for old, new, needle in (
        ("[spine]\n", "[spine]\npitch_mm = 10.4\n", "pitch_mm is the lattice's"),
        ("[lattice]\n", "[lattice]\ncolour = 3\n", "unknown key(s) in [lattice]: colour"),
        ("ball_radius_mm = 4.0", "ball_radius_mm = -4.0", "ball_radius_mm must be > 0"),
        ("[optics.seeing]\n", "[optics.seeing]\nairmass = 1\n", "airmass"),
    ):
        path = tmp_path / "bad.toml"
        path.write_text(text.replace(old, new, 1))
        with pytest.raises(InputError, match=re.escape(needle)):
            load_design(path)


def test_outputs_record_the_design_and_find_it_again(tmp_path, capsys):
    own = tmp_path / "mine.toml"
    own.write_text((designs_dir() / "desi-echidna.toml").read_text())
    alloc = tmp_path / "alloc"
    assert main(["allocate", "--geometry", str(own), "--catalog", "poisson", *TINY,
                 "--out", str(alloc)]) == 0  # fmt: skip
    summary = json.loads((alloc / "summary.json").read_text())
    digest = load_positioner(own).digest
    assert summary["positioner"]["digest"] == digest
    assert summary["positioner"]["source"] == str(own.resolve())
    header = fits.getheader(alloc / "allocation.fits", 1)
    assert header["DESIGN"] == "mine" and header["DESIGNSH"] == digest
    pos = tmp_path / "pos"
    assert main(["position", "--allocation", str(alloc), "--pass", "1", "--backend", "fast",
                 "--no-progress", "--out", str(pos)]) == 0  # fmt: skip
    record = json.loads((pos / "positioning.json").read_text())["design"]
    assert record == {"name": "mine", "digest": digest, "source": str(own.resolve()),
                      "spine": "desi", "spine_override": None}  # fmt: skip
    over = tmp_path / "over"
    assert main(["position", "--allocation", str(alloc), "--pass", "1", "--backend", "fast",
                 "--spine", "desi", "--no-progress", "--out", str(over)]) == 0  # fmt: skip
    assert json.loads((over / "positioning.json").read_text())["design"]["spine_override"] == "desi"
    losses = tmp_path / "losses"
    assert main(["losses", "--allocation", str(alloc), "--out", str(losses)]) == 0
    lrec = json.loads((losses / "losses.json").read_text())["design"]
    assert lrec["optics"] == "desi" and lrec["digest"] == digest
    assert fits.getheader(losses / "losses.fits", 1)["DESIGNSH"] == digest
    capsys.readouterr()
    own.write_text(own.read_text() + "\n# edited\n")  # the design changed since the allocation
    assert main(["position", "--allocation", str(alloc), "--pass", "1", "--backend", "fast",
                 "--no-progress", "--out", str(tmp_path / "pos2")]) == 2  # fmt: skip
    assert "changed since the allocation" in capsys.readouterr().err
    assert not (tmp_path / "pos2").exists()


def test_a_folder_from_before_designs_is_matched_as_then_with_a_notice(tmp_path, capsys):
    alloc = tmp_path / "alloc"
    assert main(["allocate", "--geometry", "desi-echidna", "--catalog", "poisson", *TINY,
                 "--out", str(alloc)]) == 0  # fmt: skip
    summary = json.loads((alloc / "summary.json").read_text())
    for key in ("digest", "source"):
        del summary["positioner"][key]  # as written before designs
    (alloc / "summary.json").write_text(json.dumps(summary))
    capsys.readouterr()
    pos = tmp_path / "pos"
    assert main(["position", "--allocation", str(alloc), "--pass", "1", "--backend", "fast",
                 "--no-progress", "--out", str(pos)]) == 0  # fmt: skip
    report = json.loads((pos / "positioning.json").read_text())
    assert report["design"]["name"] is None and report["design"]["spine"] == "desi"
    assert any("written before designs" in w for w in report["warnings"])


def test_the_design_files_are_the_shipped_ones():
    assert sorted(p.stem for p in Path(designs_dir()).glob("*.toml")) == preset_names()


def test_every_spine_fits_its_lattice_at_rest():
    """Neighbouring spines at rest must not overlap: the widest part (ball, counterweight or
    tube) of each design's spine is narrower than its pitch.  (despec-mohawk on the DESI spine,
    8 mm ball on a 6 mm pitch, did not.)"""
    for name in design_names():
        spine = load_design(name).spine
        if spine is None:
            continue
        g = spine.geometry
        widest = 2 * max(g.ball_radius_mm, g.counterweight_radius_mm, g.tube_base_radius_mm)
        assert widest < g.pitch_mm, (name, widest, g.pitch_mm)
