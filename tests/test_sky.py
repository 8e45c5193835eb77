"""Sky to focal plane: the projection against formulas written out here, a published plate scale,
the round trip through a radial plate-scale polynomial, tiles files and the field centre's order
of precedence, and survey catalogues' columns."""

import dataclasses

import numpy as np
import pytest
from astropy import units as u
from astropy.table import Table

from allocator import InputError, load_positioner, read_catalog
from allocator.sky import Pointing, mm_to_sky, read_tiles, sky_to_mm

MAS_DEG = 1.0 / 3.6e6


def _gnomonic_mm(ra_deg, dec_deg, ra0_deg, dec0_deg, mm_per_arcsec):
    """The gnomonic projection as textbooks write it (Calabretta & Greisen 2002, TAN), with x
    growing with RA: an independent reference for astropy's offset frames."""
    ra, dec = np.radians(ra_deg), np.radians(dec_deg)
    ra0, dec0 = np.radians(ra0_deg), np.radians(dec0_deg)
    cos_c = np.sin(dec0) * np.sin(dec) + np.cos(dec0) * np.cos(dec) * np.cos(ra - ra0)
    xi = np.cos(dec) * np.sin(ra - ra0) / cos_c
    eta = (np.cos(dec0) * np.sin(dec) - np.sin(dec0) * np.cos(dec) * np.cos(ra - ra0)) / cos_c
    scale = np.degrees(1.0) * 3600.0 * mm_per_arcsec
    return xi * scale, eta * scale


@pytest.mark.parametrize("dec0", [-60.0, 2.0, 85.0])
def test_projection_matches_the_gnomonic_formulas(dec0):
    rng = np.random.default_rng(4)
    ra0 = 150.0
    ra = ra0 + rng.uniform(-1.5, 1.5, 300) / np.cos(np.radians(dec0))
    dec = np.clip(dec0 + rng.uniform(-1.5, 1.5, 300), -89.9, 89.9)
    x, y = sky_to_mm(ra, dec, Pointing(ra0, dec0), 0.0722222)
    xr, yr = _gnomonic_mm(ra, dec, ra0, dec0, 0.0722222)
    assert np.max(np.hypot(x - xr, y - yr)) < 1e-9  # mm: 1 pm


def test_published_plate_scale():
    """The paper's DESI Echidna lattice: a 10.4 mm pitch is 2.4 arcmin on the sky."""
    pos = load_positioner("desi-echidna")
    ra0, dec0 = 30.0, 0.0
    x, y = sky_to_mm([ra0 + 2.4 / 60.0, ra0], [dec0, dec0 + 2.4 / 60.0], Pointing(ra0, dec0),
                     pos.plate_scale_mm_per_arcsec)  # fmt: skip
    assert x[0] == pytest.approx(10.4, rel=1e-5) and y[0] == pytest.approx(0.0, abs=1e-9)
    assert y[1] == pytest.approx(10.4, rel=1e-5) and x[1] == pytest.approx(0.0, abs=1e-9)


def test_round_trip_through_a_radial_polynomial_is_within_a_milliarcsecond():
    poly = (217.7358, 0.0, -0.35, 0.0, 0.02)  # mm per deg^k: a distorting corrector
    p = Pointing(250.0, 62.0, pa_deg=17.0)
    rng = np.random.default_rng(5)
    r = np.sqrt(rng.uniform(0, 1.5**2, 500))
    t = rng.uniform(0, 2 * np.pi, 500)
    ra, dec = mm_to_sky(r * 217.7358 * np.sin(t), r * 217.7358 * np.cos(t), p, 0.0605, poly)
    x, y = sky_to_mm(ra, dec, p, 0.0605, poly)
    ra2, dec2 = mm_to_sky(x, y, p, 0.0605, poly)
    dra = (ra2 - ra + 180.0) % 360.0 - 180.0
    sep = np.hypot(dra * np.cos(np.radians(dec)), dec2 - dec)
    assert np.max(sep) < 1.0 * MAS_DEG


def test_the_polynomial_sets_the_radius():
    poly = (200.0, 0.0, 5.0)
    x, y = sky_to_mm([0.0], [1.0], Pointing(0.0, 0.0), 0.06, poly)
    assert y[0] == pytest.approx(200.0 * 1.0 + 5.0 * 1.0**3, rel=1e-9)
    with pytest.raises(InputError, match="must increase"):
        from allocator.sky import check_polynomial

        check_polynomial([1.0, 0.0, -1.0], "poly")


def test_position_angle_turns_the_focal_plane():
    """With PA 90 the focal plane's +y points east: a target due east lands on +y."""
    x, y = sky_to_mm([10.1], [0.0], Pointing(10.0, 0.0, pa_deg=90.0), 0.06)
    assert y[0] > 0 and abs(x[0]) < 1e-9


def _tiles(tmp_path, rows, name="tiles.ecsv"):
    t = Table(rows=rows, names=("TILEID", "RA", "DEC", "PASS", "PA"))
    t.write(tmp_path / name)
    return tmp_path / name


def test_tiles_file_orders_passes(tmp_path):
    path = _tiles(tmp_path, [(11, 10.0, 1.0, 2, 0.0), (10, 10.1, 1.0, 0, 5.0)])
    tiles = read_tiles(path)
    assert [p.tileid for p in tiles] == [10, 11] and [p.pass_number for p in tiles] == [1, 2]
    assert tiles[0].pa_deg == 5.0


@pytest.mark.parametrize(
    "rows, message",
    [
        ([(1, 10.0, 1.0, 0, 0.0), (2, 10.0, 1.0, 0, 0.0)], "PASS 0 has more than one tile"),
        ([(1, 10.0, 95.0, 0, 0.0)], "DEC row 0 beyond"),
        ([(1, np.nan, 1.0, 0, 0.0)], "column RA must be finite"),
    ],
)
def test_bad_tiles_are_named(tmp_path, rows, message):
    with pytest.raises(InputError, match=message):
        read_tiles(_tiles(tmp_path, rows))


def _survey(n=6, **over):
    cols = {
        "targetid": np.arange(1, n + 1) + 2**60,
        "ra": 150.0 + np.linspace(-0.2, 0.2, n),
        "dec": np.full(n, 2.0),
        "priority": np.full(n, 3000),
        "subpriority": np.linspace(0, 1, n),
        "numobs_init": np.full(n, 2),
        "numobs_more": np.array([1, 0, 2, 1, 1, 0])[:n],
        "obsconditions": np.full(n, 7),
        "desi_target": np.full(n, 2**40),
    }
    cols.update(over)
    return Table({k: v for k, v in cols.items() if v is not None})


def test_survey_columns_in_any_case(tmp_path):
    _survey().write(tmp_path / "t.fits")
    cat = read_catalog(tmp_path / "t.fits", load_positioner("desi-echidna"))
    assert cat.n_targets == 4 and cat.numobs.tolist() == [1, 2, 1, 1]  # NUMOBS_MORE = 0 dropped
    assert any("2 rows with NUMOBS_MORE = 0 are done: dropped" in n for n in cat.notes)
    assert cat.targetid[0] == 2**60 + 1 and cat.obsconditions.tolist() == [7] * 4
    assert cat.subpriority is not None and cat.ra_deg is not None
    assert cat.sky.centre_from == "mean direction"
    init = _survey(numobs_more=None)
    cat = read_catalog(init, load_positioner("desi-echidna"))
    assert cat.numobs.tolist() == [2] * 6  # NUMOBS_INIT when there is no NUMOBS_MORE


def test_field_centre_precedence(tmp_path):
    pos = load_positioner("desi-echidna")
    t = _survey()
    t.meta["TILERA"], t.meta["TILEDEC"] = 150.1, 2.0
    assert read_catalog(t, pos).sky.centre_from == "header TILERA/TILEDEC"
    t.meta["RA_CEN"], t.meta["DEC_CEN"] = 150.05, 2.0
    assert read_catalog(t, pos).sky.centre_from == "header RA_CEN/DEC_CEN"
    tiles = read_tiles(_tiles(tmp_path, [(1, 150.0, 2.0, 1, 0.0), (2, 150.02, 2.0, 2, 0.0)]))
    cat = read_catalog(t, pos, tiles=tiles)
    assert cat.sky.centre_from == "tiles" and cat.pass_xy_mm.shape == (2, 4, 2)
    # the second pointing is 0.02 deg east: the targets sit that much west of it
    shift = (cat.pass_xy_mm[0, :, 0] - cat.pass_xy_mm[1, :, 0]).mean()
    assert shift == pytest.approx(0.02 * np.cos(np.radians(2)) * 3600 * 0.0722222, rel=1e-3)
    cat = read_catalog(t, pos, centre=(150.0, 2.0))
    assert cat.sky.centre_from == "given" and cat.sky.ra_cen_deg == 150.0


def test_units_of_ra_dec_are_honoured():
    t = _survey()
    t["RA_RAD"] = np.radians(t["ra"]) * u.rad
    t["DEC_RAD"] = np.radians(t["dec"]) * u.rad
    pos = load_positioner("desi-echidna")
    a = read_catalog(t, pos, centre=(150.0, 2.0))
    t.remove_columns(["ra", "dec"])
    t.rename_columns(["RA_RAD", "DEC_RAD"], ["RA", "DEC"])
    b = read_catalog(t, pos, centre=(150.0, 2.0))
    assert np.allclose(a.x_mm, b.x_mm, atol=1e-9) and np.allclose(a.y_mm, b.y_mm, atol=1e-9)
    t["DEC"] = t["DEC"].value * u.mm
    with pytest.raises(InputError, match="not an angle"):
        read_catalog(t, pos)


@pytest.mark.parametrize(
    "over, message",
    [
        ({"subpriority": np.array([0, 0.5, 2, 0, 0, 0])}, "SUBPRIORITY row 2 must be from 0 to 1"),
        ({"numobs_more": np.zeros(6, int)}, "nothing left to observe"),
        ({"numobs_more": np.array([1, -1, 1, 1, 1, 1])}, "NUMOBS_MORE row 1 must be an integer"),
    ],
)
def test_bad_survey_columns(over, message):
    with pytest.raises(InputError, match=message):
        read_catalog(_survey(**over), load_positioner("desi-echidna"))


def test_a_design_polynomial_reaches_the_catalogue():
    pos = load_positioner("desi-echidna")
    scale = 3600 * pos.plate_scale_mm_per_arcsec
    poly = dataclasses.replace(pos, radial_polynomial_mm=(scale, 0.0, 0.1 * scale))
    t = _survey()
    a = read_catalog(t, pos, centre=(150.0, 2.0))
    b = read_catalog(t, poly, centre=(150.0, 2.0))
    assert b.sky.projection == "RADIAL-POLYNOMIAL" and a.sky.projection == "TAN"
    r_a, r_b = np.hypot(a.x_mm, a.y_mm), np.hypot(b.x_mm, b.y_mm)
    assert np.all(r_b[r_a > 1] > r_a[r_a > 1])


def test_a_tiles_file_of_five_dithered_pointings(tmp_path, capsys):
    """Five pointings dithered by a fraction of the pitch: each pass sees the targets through its
    own pointing; every allocated fibre's X_MM/Y_MM maps back to its target's RA/DEC."""
    from echidna_sim.cli import main

    pos = load_positioner("desi-echidna")
    rng = np.random.default_rng(8)
    n, ra0, dec0 = 400, 150.0, 2.0
    cat = Table({
        "TARGETID": np.arange(n) + 10**16,
        "RA": ra0 + rng.uniform(-0.12, 0.12, n) / np.cos(np.radians(dec0)),
        "DEC": dec0 + rng.uniform(-0.12, 0.12, n),
        "NUMOBS_MORE": rng.integers(1, 3, n),
    })  # fmt: skip
    cat.write(tmp_path / "targets.fits")
    step = 0.3 * 144.0 / 3600.0  # deg: 0.3 of the 2.4 arcmin pitch
    rows = [(1000 + k, ra0 + step * np.cos(a) * (k > 0), dec0 + step * np.sin(a) * (k > 0), k,
             0.0) for k, a in enumerate(np.linspace(0, 2 * np.pi, 5, endpoint=False))]  # fmt: skip
    tiles = _tiles(tmp_path, rows)
    out = tmp_path / "alloc"
    catalogue = str(tmp_path / "targets.fits")
    rc = main(["allocate", "--geometry", "desi-echidna", "--catalog", catalogue,
               "--tiles", str(tiles), "--field-deg", "0.3", "--trials-per-sp", "500",
               "--no-progress", "--out", str(out)])  # fmt: skip
    assert rc == 0, capsys.readouterr().err
    alloc = Table.read(out / "allocation.fits")
    assert sorted(set(alloc["PASS"].tolist())) == [1, 2, 3, 4, 5]
    done = alloc[np.asarray(alloc["ASSIGNED"], bool)]
    assert len(set(done["PASS"].tolist())) == 5
    targets = Table.read(out / "targets.fits")
    row = {int(t): i for i, t in enumerate(targets["TARGETID"])}
    pointings = read_tiles(tiles)
    for r in done:
        p = pointings[int(r["PASS"]) - 1]
        ra, dec = mm_to_sky([r["X_MM"]], [r["Y_MM"]], p, pos.plate_scale_mm_per_arcsec)
        i = row[int(r["TARGETID"])]
        dra = (ra[0] - targets["RA"][i] + 180) % 360 - 180
        assert abs(dra * np.cos(np.radians(dec0))) < MAS_DEG
        assert abs(dec[0] - targets["DEC"][i]) < MAS_DEG
    import json

    summary = json.loads((out / "summary.json").read_text())
    assert summary["sky"]["centre_from"] == "tiles" and len(summary["sky"]["tiles"]) == 5
    assert summary["parameters"]["passes"] == 5
    assert main(["allocate", "--geometry", "desi-echidna", "--catalog",
                 str(tmp_path / "targets.fits"), "--tiles", str(tiles), "--passes", "3",
                 "--out", str(tmp_path / "x")]) == 2  # fmt: skip
    assert "--passes is 3 but the tiles file" in capsys.readouterr().err


def test_run_configuration_takes_the_centre_and_a_tiles_file(tmp_path):
    from echidna_sim.pipeline.plan import allocation_config
    from echidna_sim.pipeline.run_config import load_run_config

    _survey().write(tmp_path / "targets.fits")
    _tiles(tmp_path, [(1, 150.0, 2.0, 0, 0.0), (2, 150.01, 2.0, 1, 0.0)])
    text = '[catalog]\nsource = "targets.fits"\ntiles = "tiles.ecsv"\npriority = "strict"\n'
    (tmp_path / "run.toml").write_text(text)
    cfg = load_run_config(tmp_path / "run.toml")
    assert cfg["catalog"]["tiles"] == str((tmp_path / "tiles.ecsv").resolve())
    acfg = allocation_config(cfg)
    assert acfg.priority == "strict" and acfg.tiles == cfg["catalog"]["tiles"]
    for extra, message in (
        ("[positioner]\npasses = 3\n", r"passes = 3 but \[catalog\] tiles has 2 pointings"),
        ("ra_cen = 150.0\n", "ra_cen and dec_cen go together"),
    ):
        (tmp_path / "bad.toml").write_text(text + extra)
        with pytest.raises(InputError, match=message):
            load_run_config(tmp_path / "bad.toml")
    (tmp_path / "mock.toml").write_text('[catalog]\nsource = "desi-mock"\ntiles = "tiles.ecsv"\n')
    with pytest.raises(InputError, match="tiles needs a catalogue file on the sky"):
        load_run_config(tmp_path / "mock.toml")
