import numpy as np
import pytest
from astropy.table import Table
from astropy.wcs import WCS

from allocator import InputError, build_homes, load_positioner, poisson_catalog, read_catalog
from allocator.sky import Pointing, sky_to_mm


def test_poisson_numbers_match_fibres_per_type():
    pos = load_positioner("4most-echidna")
    homes = build_homes(pos, 1.0, 6, np.random.default_rng(0), disabled=[3])
    cat = poisson_catalog(homes, np.random.default_rng(1))
    for t in range(2):
        fibres = np.count_nonzero((homes.spine_type == t) & ~homes.disabled) * 6
        assert np.count_nonzero(cat.target_type == t) == fibres
    assert np.all(np.abs(cat.xy_mm) <= homes.field_mm / 2)
    assert len(np.unique(cat.targetid)) == cat.n_targets


def test_gnomonic_against_astropy_wcs():
    rng = np.random.default_rng(3)
    ra0, dec0 = 150.0, -30.0
    ra = ra0 + rng.uniform(-2, 2, 200)
    dec = dec0 + rng.uniform(-2, 2, 200)
    x, y = sky_to_mm(ra, dec, Pointing(ra0, dec0), 0.06)
    w = WCS(naxis=2)
    w.wcs.ctype = ["RA---TAN", "DEC--TAN"]
    w.wcs.crval = [ra0, dec0]
    w.wcs.crpix = [0.0, 0.0]
    w.wcs.cdelt = [1.0 / 3600.0, 1.0 / 3600.0]  # one pixel per arcsec
    px, py = w.wcs_world2pix(ra, dec, 1)  # FITS pixels: crpix 0 is the tangent point
    assert np.allclose(x, px * 0.06, atol=1e-6)
    assert np.allclose(y, py * 0.06, atol=1e-6)


def _table(n=5, **over):
    cols = {
        "TARGETID": np.arange(1, n + 1),
        "X_MM": np.linspace(-5, 5, n),
        "Y_MM": np.zeros(n),
        "PRIORITY": np.ones(n),
        "NUMOBS": np.ones(n, int),
        "CLASS": np.array(["ELG"] * n),
    }
    cols.update(over)
    return Table({k: v for k, v in cols.items() if v is not None})


@pytest.mark.parametrize(
    "suffix, fmt", [(".fits", "fits"), (".ecsv", "ascii.ecsv"), (".csv", "ascii.csv")]
)
def test_read_each_format(tmp_path, suffix, fmt):
    path = tmp_path / f"cat{suffix}"
    _table().write(path, format=fmt)
    cat = read_catalog(path, load_positioner("desi-echidna"))
    assert cat.n_targets == 5 and list(cat.cls) == ["ELG"] * 5
    assert np.allclose(cat.x_mm, np.linspace(-5, 5, 5))


def test_read_radec(tmp_path):
    t = Table({"TARGETID": [1, 2], "RA": [10.0, 10.0], "DEC": [0.0, 0.1], "NUMOBS": [1, 2]})
    t.meta["RA_CEN"], t.meta["DEC_CEN"] = 10.0, 0.0
    t.write(tmp_path / "c.fits")
    pos = load_positioner("desi-echidna")
    cat = read_catalog(tmp_path / "c.fits", pos)
    assert cat.x_mm[0] == pytest.approx(0) and cat.y_mm[0] == pytest.approx(0)
    expect = np.tan(np.radians(0.1)) * 206264.806 * pos.plate_scale_mm_per_arcsec
    assert cat.y_mm[1] == pytest.approx(expect, rel=1e-6)


@pytest.mark.parametrize(
    "over, message",
    [
        ({"NUMOBS": None}, "missing column NUMOBS"),
        ({"X_MM": None, "Y_MM": None}, "missing columns X_MM/Y_MM or RA/DEC"),
        ({"X_MM": np.array([0, np.nan, 1, 2, 3.0])}, "column X_MM row 1 is not finite"),
        ({"Y_MM": np.array([0, 1, np.inf, 2, 3.0])}, "column Y_MM row 2 is not finite"),
        ({"TARGETID": np.array([1, 2, 2, 3, 4])}, "duplicate TARGETID 2"),
        ({"NUMOBS": np.array([1, 0, 1, 1, 1])}, "NUMOBS row 1 must be an integer from 1 to"),
        ({"PRIORITY": np.array([1, 1, -1, 1, 1.0])}, "PRIORITY row 2 must be > 0"),
    ],
)
def test_bad_catalogues_are_named(tmp_path, over, message):
    path = tmp_path / "bad.fits"
    _table(**over).write(path)
    with pytest.raises(InputError) as err:
        read_catalog(path, load_positioner("desi-echidna"))
    assert message in str(err.value) and "bad.fits" in str(err.value)


def test_multitype_needs_spine_type(tmp_path):
    _table().write(tmp_path / "c.fits")
    with pytest.raises(InputError, match="missing column SPINE_TYPE"):
        read_catalog(tmp_path / "c.fits", load_positioner("4most-echidna"))
    _table(SPINE_TYPE=np.array(["LR", "HR", "LR", "XX", "LR"])).write(tmp_path / "d.fits")
    with pytest.raises(InputError, match="SPINE_TYPE row 3 is 'XX'"):
        read_catalog(tmp_path / "d.fits", load_positioner("4most-echidna"))


def test_large_targetids_survive_exactly(tmp_path):
    ids = np.array([39627745724400001, 39627745724400002], dtype=np.int64)
    _table(
        2,
        TARGETID=ids,
        X_MM=np.zeros(2),
        Y_MM=np.zeros(2),
        PRIORITY=np.ones(2),
        NUMOBS=np.ones(2, int),
        CLASS=np.array(["A", "B"]),
    ).write(tmp_path / "c.fits")
    cat = read_catalog(tmp_path / "c.fits", load_positioner("desi-echidna"))
    assert cat.targetid.tolist() == ids.tolist()


@pytest.mark.parametrize(
    "over, message",
    [
        (
            {"CLASS": np.array(["ELG", "QSO\u2013z", "ELG", "ELG", "ELG"])},
            "CLASS row 1 is not plain",
        ),
        ({"NUMOBS": np.array([1, 1, 1, 10**9, 1])}, "NUMOBS row 3 must be an integer from 1 to"),
        ({"TARGETID": np.array([1.0, 2.5, 3, 4, 5])}, "TARGETID row 1 must be an integer"),
    ],
)
def test_more_bad_columns(tmp_path, over, message):
    path = tmp_path / "bad.ecsv"
    _table(**over).write(path)
    with pytest.raises(InputError, match=message):
        read_catalog(path, load_positioner("desi-echidna"))


def test_radec_without_a_mean_direction(tmp_path):
    Table({"TARGETID": [1, 2], "RA": [0.0, 180.0], "DEC": [0.0, 0.0], "NUMOBS": [1, 1]}).write(
        tmp_path / "c.ecsv"
    )
    with pytest.raises(InputError, match="no mean direction"):
        read_catalog(tmp_path / "c.ecsv", load_positioner("desi-echidna"))


def test_a_catalogue_without_class_keeps_the_whole_default_name(tmp_path):
    """No CLASS column: every target's class is "TARGET" (it was cut to "T", a 1-char array)."""
    path = tmp_path / "cat.fits"
    _table(CLASS=None).write(path, format="fits")
    cat = read_catalog(path, load_positioner("desi-echidna"))
    assert list(cat.cls) == ["TARGET"] * 5
