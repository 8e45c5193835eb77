"""The ``losses`` and ``optics`` commands end to end, and their bad input."""

import json
import math

import numpy as np
import pytest
from astropy.table import Table

from echidna_sim.cli import main
from echidna_sim.design import load_optics_preset
from echidna_sim.optics.frd import frd_throughput


@pytest.fixture(scope="module")
def allocated(tmp_path_factory):
    root = tmp_path_factory.mktemp("loss")
    alloc, pos = root / "alloc", root / "pos"
    args = ["allocate", "--geometry", "desi-echidna", "--catalog", "poisson", "--field-deg", "0.4"]
    args += ["--tilt-weight", "quadratic", "--trials-per-sp", "2e4"]
    assert main([*args, "--seed", "3", "--no-progress", "--out", str(alloc)]) == 0
    args = ["position", "--allocation", str(alloc), "--pass", "2", "--backend", "fast"]
    args += ["--spines", "19"]
    assert main([*args, "--seed", "3", "--no-progress", "--out", str(pos)]) == 0
    return alloc, pos


COLUMNS = [
    "PASS",
    "SPINE",
    "SPINE_TYPE",
    "TARGETID",
    "CLASS",
    "TILT",
    "TILT_DEG",
    "FOCUS_UM",
    "DEFOCUS_UM",
    "OFFSET_UM",
    "FRD_THROUGHPUT",
    "DEFOCUS_THROUGHPUT",
    "RELATIVE_THROUGHPUT",
    "SN_LOSS",
    "SPEED_LOSS",
    "SOURCE",
]


def test_losses_command_writes_its_files_and_they_agree(allocated, tmp_path, capsys):
    alloc, _ = allocated
    out = tmp_path / "l"
    assert main(["losses", "--allocation", str(alloc), "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "n(t) = 4t(1-t^2)" in text and "S/N / speed loss by noise regime" in text
    t = Table.read(out / "losses.fits")
    assert t.colnames == COLUMNS
    a = Table.read(alloc / "allocation.fits")
    a = a[a["ASSIGNED"]]  # the file lists every fibre; losses, the assigned ones
    assert len(t) == len(a) and np.array_equal(t["TARGETID"], a["TARGETID"])
    assert np.allclose(t["TILT"], a["TILT"])
    rep = json.loads((out / "losses.json").read_text())
    o = rep["summary"]["overall"]
    assert o["fibres"] == len(t)
    assert o["tilt_rms"] == pytest.approx(float(np.sqrt(np.mean(np.asarray(t["TILT"]) ** 2))))
    assert o["mean_sn_loss"] == pytest.approx(float(np.mean(t["SN_LOSS"])))
    # sky-limited: S/N factor = sqrt(eta_frd) eta_ap; speed = S/N^2
    frd0, ap0 = (
        rep["reference"]["frd_throughput_untilted"],
        rep["reference"]["aperture_throughput_in_focus"],
    )
    sn = np.sqrt(t["FRD_THROUGHPUT"] / frd0) * t["DEFOCUS_THROUGHPUT"] / ap0
    assert np.allclose(1 - sn, t["SN_LOSS"], atol=1e-12)
    assert np.allclose(1 - sn**2, t["SPEED_LOSS"], atol=1e-12)
    # the FRD column is the kernel's value at each fibre's tilt (through the table)
    p = load_optics_preset("desi")
    th = np.radians(np.asarray(t["TILT_DEG"][:20]))
    direct = frd_throughput(
        th, p.focal_ratio, p.obstruction, p.collimator_focal_ratio, p.frd_sigma_rad
    )
    assert np.abs(direct - np.asarray(t["FRD_THROUGHPUT"][:20])).max() < 1e-6
    # losses grow with tilt: the most tilted tenth loses more S/N than the least tilted tenth
    order = np.argsort(t["TILT"])
    n10 = len(t) // 10
    assert np.mean(t["SN_LOSS"][order[-n10:]]) > np.mean(t["SN_LOSS"][order[:n10]])
    s = Table.read(out / "losses_summary.ecsv")
    assert s["GROUP"][0] == "ALL" and s["TILT_RMS"][0] == pytest.approx(o["tilt_rms"])
    # same inputs, same bytes
    out2 = tmp_path / "l2"
    assert main(["losses", "--allocation", str(alloc), "--out", str(out2)]) == 0
    assert (out / "losses.fits").read_bytes() == (out2 / "losses.fits").read_bytes()


def test_losses_use_the_physical_final_tips(allocated, tmp_path):
    alloc, pos = allocated
    out = tmp_path / "lp"
    rc = main(["losses", "--allocation", str(alloc), "--positioning", str(pos), "--out", str(out)])
    assert rc == 0
    t = Table.read(out / "losses.fits")
    report = json.loads((pos / "positioning.json").read_text())
    driven = [s for s in report["spines"] if s["role"] == "allocated"]
    phys = t[t["SOURCE"] == "positioning"]
    assert len(phys) == len(driven) > 0
    assert set(phys["PASS"]) == {2}
    errors = {s["spine"]: s["final_error_um"] for s in driven}
    for row in phys:
        assert row["OFFSET_UM"] == pytest.approx(errors[int(row["SPINE"])], abs=1e-6)
    a = Table.read(alloc / "allocation.fits")
    a = a[a["ASSIGNED"]]
    key = {(int(r["PASS"]), int(r["SPINE"])): float(r["TILT_DEG"]) for r in a}
    # the tilt angle changes by at most the final offset over the spine's length (a weak spine
    # may end 100 um off; a positioned one, within tens of um, barely changes it)
    length_mm = report["spine_geometry"]["length_mm"]
    for row in phys:
        bound_deg = 0.002 + np.degrees(1.2 * row["OFFSET_UM"] * 1e-3 / length_mm)
        assert abs(row["TILT_DEG"] - key[int(row["PASS"]), int(row["SPINE"])]) < bound_deg
    assert np.median(phys["OFFSET_UM"]) < 20.0
    assert np.all(t["OFFSET_UM"][t["SOURCE"] == "allocation"] == 0)
    rep = json.loads((out / "losses.json").read_text())
    assert rep["parameters"]["positioned_pass"] == 2
    # the positioned rows' defocus is the real drop of the final tip, |arm| - arm_z, less focus
    with np.load(pos / "trajectories.npz") as z:
        arm = z["tip_xyz_mm"][-1] - z["pivot_xyz_mm"]
        spines = z["spine"]
    for row in phys:
        k = int(np.flatnonzero(spines == row["SPINE"])[0])
        drop_um = 1e3 * (np.linalg.norm(arm[k]) - arm[k, 2])
        assert row["DEFOCUS_UM"] == pytest.approx(drop_um - row["FOCUS_UM"], abs=1e-9)


def test_losses_other_regimes_and_focus(allocated, tmp_path):
    alloc, _ = allocated
    res = {}
    for noise in ("sky", "background", "source"):
        out = tmp_path / noise
        argv = ["losses", "--allocation", str(alloc), "--noise", noise, "--focus", "rms"]
        assert main([*argv, "--out", str(out)]) == 0
        res[noise] = json.loads((out / "losses.json").read_text())
    o = {k: v["summary"]["overall"]["mean_sn_loss"] for k, v in res.items()}
    assert o["background"] > o["sky"] > 0 and o["background"] > o["source"] > 0
    for k, v in res.items():
        assert v["noise_regimes"][k]["mean_sn_loss"] == pytest.approx(o[k])
    # 'rms': each pass in focus at the rms tilt angle of its own fibres
    t = Table.read(tmp_path / "sky" / "losses.fits")
    rep = res["sky"]
    assert set(rep["focus_um_by_pass"]) == {str(p) for p in set(t["PASS"])}
    for p, focus in rep["focus_um_by_pass"].items():
        theta = np.radians(np.asarray(t["TILT_DEG"][t["PASS"] == int(p)]))
        want = 250e3 * (1 - math.cos(math.sqrt(np.mean(theta**2))))
        assert focus == pytest.approx(want, rel=1e-6)
        assert np.all(t["FOCUS_UM"][t["PASS"] == int(p)] == focus)


def test_optics_command_text_and_json(capsys):
    assert main(["optics", "--optics", "desi", "--tilt-deg", "0,1.38,2.3", "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    rows = d["tilts"]
    assert [r["tilt_deg"] for r in rows] == pytest.approx([0, 1.38, 2.3])
    assert rows[0]["frd_throughput"] > rows[1]["frd_throughput"] > rows[2]["frd_throughput"]
    assert rows[1]["defocus_um"] == pytest.approx(
        250e3 * (1 - math.cos(math.radians(1.38))) - d["focus_um"]
    )
    assert (
        main(
            [
                "optics",
                "--optics",
                "desi",
                "--tilt-deg",
                "0,1",
                "--frd-sigma-deg",
                "0",
                "--obstruction",
                "0",
            ]
        )
        == 0
    )
    text = capsys.readouterr().out
    assert "FRD sigma 0 deg" in text and "obstruction 0" in text
    # the untilted row of a beam inside the acceptance loses nothing
    line = [x for x in text.splitlines() if x.strip().startswith("0.000")][0]
    assert float(line.split()[2]) == pytest.approx(1.0, abs=1e-5)


def _bad_optics(tmp_path, old, new):
    src = load_optics_preset("desi").source
    with open(src) as fh:
        text = fh.read()
    f = tmp_path / "bad.toml"
    f.write_text(text.replace(old, new))
    return str(f)


@pytest.mark.parametrize(
    "argv,needle",
    [
        (["optics", "--optics", "desi", "--tilt-deg", "3.0"], "beyond the spine's reach"),
        (["optics", "--optics", "desi", "--tilt-deg", "-1"], "negative"),
        (["optics", "--optics", "desi", "--tilt-deg", "a,b"], "--tilt-deg"),
        (["optics", "--optics", "desi", "--tilt-deg", "1", "--obstruction", "1"], "obstruction"),
        (["optics", "--optics", "desi", "--tilt-deg", "1", "--obstruction", "-0.1"], "obstruction"),
        (["optics", "--optics", "desi", "--tilt-deg", "1", "--frd-sigma-deg", "-1"], "frd-sigma"),
        (["optics", "--optics", "nosuch", "--tilt-deg", "1"], "unknown optics preset"),
        (["optics", "--optics", "FOCAL", "--tilt-deg", "1"], "focal_ratio must be"),
    ],
)
def test_optics_bad_input_exit_2(tmp_path, capsys, argv, needle):
    argv = [
        _bad_optics(tmp_path, "focal_ratio = 3.86", "focal_ratio = -3.86") if a == "FOCAL" else a
        for a in argv
    ]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and needle in err


@pytest.mark.parametrize("missing", ["allocation.fits", "targets.fits", "summary.json"])
def test_losses_bad_allocation_folder_exit_2_and_no_output(allocated, tmp_path, capsys, missing):
    alloc, _ = allocated
    bad = tmp_path / "alloc"
    bad.mkdir()
    for f in alloc.iterdir():
        if f.name != missing:
            (bad / f.name).write_bytes(f.read_bytes())
    out = tmp_path / "out"
    assert main(["losses", "--allocation", str(bad), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and missing in err
    assert not out.exists()


def test_losses_bad_optics_and_positioning_exit_2(allocated, tmp_path, capsys):
    alloc, pos = allocated
    out = tmp_path / "out"
    bad = _bad_optics(tmp_path, "obstruction = 0.474", "obstruction = 1.5")
    assert main(["losses", "--allocation", str(alloc), "--optics", bad, "--out", str(out)]) == 2
    assert "obstruction" in capsys.readouterr().err and not out.exists()
    assert (
        main(
            [
                "losses",
                "--allocation",
                str(alloc),
                "--positioning",
                str(tmp_path),
                "--out",
                str(out),
            ]
        )
        == 2
    )
    assert "missing" in capsys.readouterr().err and not out.exists()
