"""Focal planes from files: homes tables (units, bad tables), field shapes, the reach annulus,
class rules and fiducials, the shipped SDSS-V wok and the AESOP circle."""

import contextlib
import io
import re

import astropy.units as u
import numpy as np
import pytest
from astropy.table import Table

from allocator import InputError, build_homes, load_positioner, poisson_catalog
from allocator.focal_plane import CircleField, HullField, SquareField
from echidna_sim import artifacts
from echidna_sim.cli import main
from echidna_sim.design import load_design

DESIGN = """kind = "thetaphi"
[lattice]
homes = "{homes}"
pitch_mm = 20.0
patrol_radius_mm = 20.0
reach_inner_mm = 5.0
plate_scale_mm_per_arcsec = 0.06
field_shape = "hull"
dither = "none"
[[lattice.spine_types]]
name = "A"
classes = ["X"]
[[lattice.spine_types]]
name = "B"
classes = ["X", "Y"]
[allocator]
exclusion_mm = 2.0
"""


def _table(**cols):
    base = {"SPINE": ["s1", "s2", "s3", "f1"], "SPINE_TYPE": ["A", "B", "B", "Fiducial"],
            "X_MM": [0.0, 20.0, 10.0, 10.0], "Y_MM": [0.0, 0.0, 17.0, 6.0]}  # fmt: skip
    base.update(cols)
    return Table({k: v for k, v in base.items() if v is not None})


def _design(tmp_path, table, name="h.ecsv"):
    path = tmp_path / name
    table.write(path, format={"ecsv": "ascii.ecsv", "csv": "ascii.csv",
                              "fits": "fits"}[name.rsplit(".", 1)[1]], overwrite=True)  # fmt: skip
    design = tmp_path / "mine.toml"
    design.write_text(DESIGN.format(homes=name))
    return design


def _homes(design):
    pos = load_positioner(design)
    return pos, build_homes(pos, 1.0, 1, np.random.default_rng(0))


def test_a_homes_table_is_read_with_its_units(tmp_path):
    t = _table(X_MM=[0.0, 2.0, 1.0, 1.0] * u.cm, Y_MM=[0.0, 0.0, 17000.0, 6000.0] * u.um,
               Z_MM=[0.0, 0.0, 0.0, 0.0] * u.m, DISABLED=[False, True, False, False])  # fmt: skip
    pos, homes = _homes(_design(tmp_path, t))
    np.testing.assert_allclose(homes.base_xy_mm, [[0, 0], [20, 0], [10, 17]])
    np.testing.assert_allclose(homes.fiducial_xy_mm, [[10, 6]])
    assert list(homes.spine_type) == [0, 1, 1] and list(homes.disabled) == [False, True, False]
    assert list(homes.spine_id) == ["s1", "s2", "s3"] and homes.field.kind == "hull"
    assert homes.field.area_mm2 == pytest.approx(0.5 * 20 * 17)
    for fmt in ("csv", "fits"):  # no units in the CSV: mm
        _, again = _homes(_design(tmp_path, _table(), f"h.{fmt}"))
        np.testing.assert_allclose(again.base_xy_mm, [[0, 0], [20, 0], [10, 17]])


@pytest.mark.parametrize("cols, needle", [
    ({"X_MM": None}, "missing column X_MM"),
    ({"Y_MM": [0.0, np.nan, 1.0, 2.0]}, "column Y_MM row 1 is not finite"),
    ({"SPINE": ["s1", "s1", "s3", "f1"]}, "duplicate SPINE 's1'"),
    ({"SPINE_TYPE": ["A", "C", "B", "Fiducial"]}, "SPINE_TYPE row 1 is 'C', not a spine type"),
    ({"SPINE_TYPE": None}, "missing column SPINE_TYPE"),
    ({"X_MM": [0.0, 1.0, 2.0, 3.0] * u.s}, "column X_MM has unit 's', not a length"),
    ({"DISABLED": ["yes", "no", "no", "no"]}, "DISABLED row 0 must be true or false"),
])  # fmt: skip
def test_a_bad_homes_table_is_one_line_naming_the_file(tmp_path, cols, needle):
    with pytest.raises(InputError) as err:
        _homes(_design(tmp_path, _table(**cols)))
    msg = str(err.value)
    assert needle in msg and "h.ecsv" in msg and "\n" not in msg, msg


def test_a_missing_homes_table_and_bad_keys_are_named(tmp_path):
    design = tmp_path / "mine.toml"
    design.write_text(DESIGN.format(homes="none.ecsv"))
    with pytest.raises(InputError, match=r"mine\.toml: homes table .*none\.ecsv not found"):
        load_positioner(design)
    for old, new, needle in (
        ('homes = "none.ecsv"', 'homes = "h.txt"', "must be a .fits, .ecsv or .csv file"),
        ("reach_inner_mm = 5.0", "reach_inner_mm = 25.0", "reach_inner_mm must be smaller"),
        ('field_shape = "hull"', 'field_shape = "oval"', "field_shape must be one of"),
        ('classes = ["X"]\n', "", "every spine type needs classes, or none"),
    ):
        design.write_text(DESIGN.format(homes="none.ecsv").replace(old, new))
        with pytest.raises(InputError, match=re.escape(needle)):
            load_positioner(design)


def test_the_digest_covers_the_homes_table(tmp_path):
    design = _design(tmp_path, _table())
    before = load_positioner(design).digest
    _design(tmp_path, _table(X_MM=[0.0, 20.0, 10.5, 10.0]))
    assert load_positioner(design).digest != before


def test_field_shapes_sample_inside_themselves_and_the_square_as_before():
    rng = np.random.default_rng(7)
    want = np.random.default_rng(7).uniform(-1.5, 1.5, size=(500, 2))
    np.testing.assert_array_equal(SquareField(3.0).sample(rng, 500), want)
    circle = CircleField(2.0)
    xy = circle.sample(np.random.default_rng(1), 20_000)
    assert circle.contains(xy).all() and np.hypot(*xy.T).max() > 1.99
    assert np.mean(np.hypot(*xy.T) < 1.0) == pytest.approx(0.25, abs=0.02)  # uniform in area
    pts = np.random.default_rng(2).normal(size=(40, 2))
    hull = HullField.of(pts)
    xy = hull.sample(np.random.default_rng(3), 20_000)
    assert hull.contains(xy).all()
    box = np.ptp(pts, axis=0).prod()
    inside = hull.contains(np.random.default_rng(4).uniform(pts.min(0), pts.max(0), (40_000, 2)))
    assert hull.area_mm2 == pytest.approx(box * inside.mean(), rel=0.03)
    pos = load_positioner("desi-echidna")  # the square's Poisson targets are the draws of before
    homes = build_homes(pos, 0.3, 2, np.random.default_rng(0))
    cat = poisson_catalog(homes, np.random.default_rng(5))
    half = 0.5 * homes.field_mm
    np.testing.assert_array_equal(cat.xy_mm, np.random.default_rng(5).uniform(
        -half, half, size=(cat.n_targets, 2)))  # fmt: skip


def test_the_aesop_circle_holds_its_2436_spines():
    pos = load_positioner("4most-aesop-circle")
    homes = build_homes(pos, pos.field_deg, 1, np.random.default_rng(0))
    assert homes.n_spines == 2436
    assert np.bincount(homes.spine_type).tolist() == [1624, 812]  # 4MOST's LR and HR fibres
    assert np.hypot(*homes.base_xy_mm.T).max() <= pos.field_radius_mm
    cat = poisson_catalog(homes, np.random.default_rng(1))
    assert np.hypot(cat.x_mm, cat.y_mm).max() <= pos.field_radius_mm
    design = load_design("4most-aesop-circle")
    assert design.spine == load_design("4most-aesop").spine


def _wok_catalogue(path, rng):
    """BOSS and APOGEE targets over the wok, some on the fiducials and some on the homes."""
    pos = load_positioner("sdss-v-wok")
    homes = build_homes(pos, pos.field_deg, 1, np.random.default_rng(0))
    xy = np.concatenate([homes.field.sample(rng, 700), homes.fiducial_xy_mm + 1.0,
                         homes.base_xy_mm[:60] + 2.0])  # fmt: skip
    n = len(xy)
    cls = np.where(rng.uniform(size=n) < 0.4, "APOGEE", "BOSS")
    Table({"TARGETID": np.arange(1, n + 1), "X_MM": xy[:, 0], "Y_MM": xy[:, 1], "CLASS": cls,
           "NUMOBS": np.ones(n, int)}).write(path, format="ascii.csv")  # fmt: skip
    return pos, homes


def _check_wok(folder, pos, homes):
    alloc = artifacts.read_allocation(folder)
    a, t = alloc.allocation, alloc.targets
    assert len(a) > 400  # of the 500 robots
    xy = np.column_stack([np.asarray(a["X_MM"]), np.asarray(a["Y_MM"])])
    reach = np.hypot(*(xy - np.column_stack([a["HOME_X_MM"], a["HOME_Y_MM"]])).T)
    assert reach.min() >= pos.reach_inner_mm and reach.max() <= pos.patrol_radius_mm
    to_fid = np.hypot(*(xy[:, None, :] - homes.fiducial_xy_mm[None]).transpose(2, 0, 1))
    assert to_fid.min() >= pos.fiducial_exclusion_mm == 5.0
    gaps = np.hypot(*(xy[:, None, :] - xy[None]).transpose(2, 0, 1))
    assert gaps[np.triu_indices(len(xy), 1)].min() >= pos.exclusion_mm  # one pass
    cls = dict(zip(np.asarray(t["TARGETID"]), np.asarray(t["CLASS"]), strict=True))
    rules = {s.name: s.classes for s in pos.spine_types}
    assert all(cls[i] in rules[s] for i, s in zip(a["TARGETID"], a["SPINE_TYPE"], strict=True))
    assert {"APOGEE", "BOSS"} <= {cls[i] for i in a["TARGETID"]}
    ids = np.asarray(alloc.homes["SPINE_ID"])  # the wok's own hole names
    assert ids[0] == "R-13C1" and len(set(ids[: homes.n_spines])) == homes.n_spines


def test_the_sdss_v_wok_allocates_from_the_command_line(tmp_path):
    rng = np.random.default_rng(11)
    pos, homes = _wok_catalogue(tmp_path / "cat.csv", rng)
    assert (homes.n_spines, int(homes.disabled.sum()), len(homes.fiducial_xy_mm)) == (501, 1, 60)
    assert (pos.patrol_radius_mm, pos.reach_inner_mm) == (22.37, 7.57)
    assert load_design("sdss-v-wok").spine is None
    argv = ["allocate", "--geometry", "sdss-v-wok", "--catalog", str(tmp_path / "cat.csv"),
            "--trials-per-sp", "200", "--no-progress", "--out", str(tmp_path / "a")]  # fmt: skip
    with contextlib.redirect_stdout(io.StringIO()):
        rc = main(argv)
    assert rc == 0
    _check_wok(tmp_path / "a", pos, homes)


def test_the_sdss_v_wok_runs_and_skips_the_physics_stages(tmp_path):
    pos, homes = _wok_catalogue(tmp_path / "cat.csv", np.random.default_rng(12))
    config = tmp_path / "wok.toml"
    config.write_text('[catalog]\nsource = "cat.csv"\n[positioner]\ngeometry = "sdss-v-wok"\n'
                      "[allocate]\ntrials_per_sp = 200\n")  # fmt: skip
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        rc = main(["run", str(config), "--out", str(tmp_path / "run"), "--no-progress"])
    assert rc == 0
    lines = out.getvalue().splitlines()
    for stage in ("position-patch", "position-field", "check-patch", "check-field", "losses"):
        said = [ln for ln in lines if ln.startswith(f"stage {stage}: not run")]
        assert len(said) == 1 and "thetaphi" in said[0], lines
    _check_wok(tmp_path / "run" / "allocation", pos, homes)


def test_class_rules_decide_the_spine_types_of_a_catalogue(tmp_path):
    from allocator import read_catalog

    pos = load_positioner("sdss-v-wok")
    path = tmp_path / "c.csv"
    good = Table({"TARGETID": [1, 2], "X_MM": [0.0, 30.0], "Y_MM": [0.0, 0.0],
                  "CLASS": ["BOSS", "APOGEE"], "NUMOBS": [1, 1]})  # fmt: skip
    good.write(path)
    cat = read_catalog(path, pos)
    assert cat.allowed_types.tolist() == [[True, True], [False, True]]
    assert cat.target_type.tolist() == [0, 1]
    for cols, needle in (({"CLASS": ["BOSS", "ELG"]}, "CLASS 'ELG' is allowed on no spine type"),
                         ({"SPINE_TYPE": ["Boss", "Boss"]}, "SPINE_TYPE row 1 is 'Boss', which "
                          "the class rules do not allow for CLASS 'APOGEE'")):  # fmt: skip
        t = good.copy()
        for k, v in cols.items():
            t[k] = v
        t.write(path, overwrite=True)
        with pytest.raises(InputError, match=re.escape(needle)):
            read_catalog(path, pos)
