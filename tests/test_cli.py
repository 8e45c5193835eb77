"""The command line end to end: outputs, determinism, and one-line errors with exit code 2."""

import json

import numpy as np
import pytest
from astropy.table import Table

from allocator.outputs import SCHEMAS
from echidna_sim.cli import main

SMALL = [
    "allocate",
    "--geometry",
    "desi-echidna",
    "--catalog",
    "poisson",
    "--field-deg",
    "0.3",
    "--passes",
    "2",
    "--seed",
    "3",
    "--trials-per-sp",
    "3000",
    "--no-progress",
]


@pytest.fixture(scope="module")
def out_dirs(tmp_path_factory):
    base = tmp_path_factory.mktemp("cli")
    a, b = base / "a", base / "b"
    assert main(SMALL + ["--out", str(a)]) == 0
    assert main(SMALL + ["--out", str(b)]) == 0
    return a, b


def test_outputs_and_columns(out_dirs):
    a, _ = out_dirs
    for name, cols in SCHEMAS.items():
        t = Table.read(a / name)
        assert t.colnames == [c.name for c in cols if c.name in t.colnames], name
        assert all(c.name in t.colnames for c in cols if not c.optional), name
    alloc = Table.read(a / "allocation.fits")
    targets = Table.read(a / "targets.fits")
    homes = Table.read(a / "homes.fits")
    assert len(alloc) == len(homes)  # every fibre of every pass, assigned or not
    assigned = np.asarray(alloc["ASSIGNED"])
    assert np.array_equal(np.ma.getmaskarray(alloc["TARGETID"]), ~assigned)
    assert assigned.sum() == targets["NOBS"].sum() > 0
    assert set(alloc["PASS"]) <= {1, 2}
    assert np.all(alloc["TILT"][assigned] <= 1)
    conf = np.load(a / "conflicts.npz")
    assert conf["a"].size == conf["b"].size > 0 and np.all(conf["a"] < conf["b"])
    s = json.loads((a / "summary.json").read_text())
    for key in (
        "parameters",
        "constraints",
        "yields",
        "bounds",
        "annealing",
        "timings_s",
        "versions",
    ):
        assert key in s
    assert s["parameters"]["seed"] == 3
    assert s["constraints"]["min_target_separation_mm"] == 0.625
    assert s["constraints"]["envelopes"]["error_fraction"] == 0.25
    y = s["yields"]["total"]
    assert y["target_yield_pct"] == pytest.approx(100 * assigned.sum() / len(targets))


def test_same_seed_same_bytes(out_dirs):
    a, b = out_dirs
    for name in list(SCHEMAS) + ["conflicts.npz"]:
        assert (a / name).read_bytes() == (b / name).read_bytes(), name


def test_unreachable_targets_are_counted_not_errors(tmp_path):
    t = Table(
        {
            "TARGETID": [1, 2, 3],
            "X_MM": [0.0, 1.0, 5000.0],
            "Y_MM": [0.0, 0.0, 0.0],
            "NUMOBS": [1, 1, 1],
        }
    )
    t.write(tmp_path / "c.ecsv")
    out = tmp_path / "o"
    args = [
        "allocate",
        "--geometry",
        "desi-echidna",
        "--catalog",
        str(tmp_path / "c.ecsv"),
        "--field-deg",
        "0.2",
        "--passes",
        "1",
        "--seed",
        "0",
        "--trials-per-sp",
        "100",
        "--no-progress",
        "--out",
        str(out),
    ]
    assert main(args) == 0
    s = json.loads((out / "summary.json").read_text())
    assert s["yields"]["total"]["unreachable_targets"] == 1
    assert s["yields"]["total"]["observations_desired"] == 3


def _bad_toml(tmp_path, text):
    p = tmp_path / "bad.toml"
    p.write_text(text)
    return str(p)


BASE_TOML = (
    'kind = "spine"\npitch_mm = 8.0\npatrol_radius_mm = 8.0\nplate_scale_mm_per_arcsec = 0.06\n'
)


@pytest.mark.parametrize(
    "case",
    [
        "unknown-preset",
        "malformed-toml",
        "negative-pitch",
        "exclusion-too-big",
        "unknown-key",
        "missing-columns",
        "nan-coordinates",
        "duplicate-id",
        "numobs-zero",
        "no-file",
        "bad-field",
        "bad-seed",
        "bad-disabled",
        "disabled-out-of-range",
    ],
)
def test_bad_input_one_line_exit_2_nothing_written(tmp_path, capsys, case):
    geometry, catalog, extra = "desi-echidna", "poisson", []
    tab = {"TARGETID": [1, 2], "X_MM": [0.0, 1.0], "Y_MM": [0.0, 1.0], "NUMOBS": [1, 1]}
    if case == "unknown-preset":
        geometry = "desi-hexapod"
    elif case == "malformed-toml":
        geometry = _bad_toml(tmp_path, "pitch_mm = = 1\n")
    elif case == "negative-pitch":
        geometry = _bad_toml(
            tmp_path, BASE_TOML.replace("8.0\npatrol", "-8.0\npatrol") + "exclusion_mm = 0.5\n"
        )
    elif case == "exclusion-too-big":
        geometry = _bad_toml(tmp_path, BASE_TOML + "exclusion_mm = 8.0\n")
    elif case == "unknown-key":
        geometry = _bad_toml(tmp_path, BASE_TOML + "exclusion_mm = 0.5\nspeed = 3\n")
    elif case in ("missing-columns", "nan-coordinates", "duplicate-id", "numobs-zero"):
        if case == "missing-columns":
            del tab["NUMOBS"]
        elif case == "nan-coordinates":
            tab["X_MM"] = [0.0, float("nan")]
        elif case == "duplicate-id":
            tab["TARGETID"] = [4, 4]
        else:
            tab["NUMOBS"] = [1, 0]
        Table(tab).write(tmp_path / "cat.fits")
        catalog = str(tmp_path / "cat.fits")
    elif case == "no-file":
        catalog = str(tmp_path / "missing.fits")
    elif case == "bad-field":
        extra = ["--field-deg", "-1"]
    elif case == "bad-seed":
        extra = ["--seed", "x"]
    elif case in ("bad-disabled", "disabled-out-of-range"):
        (tmp_path / "dis.txt").write_text("3\nfive\n" if case == "bad-disabled" else "99999\n")
        extra = ["--disabled", str(tmp_path / "dis.txt")]
    out = tmp_path / "out"
    argv = [
        "allocate",
        "--geometry",
        geometry,
        "--catalog",
        catalog,
        "--field-deg",
        "0.2",
        "--passes",
        "1",
        "--seed",
        "1",
        "--trials-per-sp",
        "10",
        "--no-progress",
        "--out",
        str(out),
    ] + extra
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("echidna-sim: error: ") and "\n" not in err
    assert not out.exists()
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".out")]


def test_out_never_replaces_a_foreign_folder(tmp_path, capsys):
    mine = tmp_path / "documents"
    mine.mkdir()
    (mine / "thesis.tex").write_text("precious")
    argv = SMALL[:-1] + ["--trials-per-sp", "10", "--no-progress", "--out", str(mine)]
    assert main(argv) == 2
    assert "refusing to replace it" in capsys.readouterr().err
    assert (mine / "thesis.tex").read_text() == "precious"


def test_presets_lists_every_preset(capsys):
    assert main(["presets"]) == 0
    text = capsys.readouterr().out
    for name in ("desi-thetaphi", "desi-echidna", "despec-mohawk", "4most-echidna", "4most-aesop"):
        assert name in text


def test_version_and_help_return_zero(capsys):
    from importlib import metadata

    assert main(["--version"]) == 0
    assert capsys.readouterr().out.strip() == f"echidna-sim {metadata.version('echidna-sim')}"
    assert main(["allocate", "--help"]) == 0
    assert "--move-error-fraction" in capsys.readouterr().out
