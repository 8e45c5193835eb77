import pytest

from allocator import InputError, load_positioner, preset_names

PRESETS = ["desi-thetaphi", "desi-echidna", "despec-mohawk", "4most-echidna", "4most-aesop"]


def test_every_named_preset_is_shipped():
    assert set(PRESETS) <= set(preset_names())


@pytest.mark.parametrize("name", PRESETS)
def test_presets_load_and_validate(name):
    pos = load_positioner(name)
    assert pos.exclusion_mm < pos.pitch_mm
    assert pos.name == name


def test_paper_values():
    desi = load_positioner("desi-echidna")
    assert (desi.pitch_mm, desi.patrol_radius_mm, desi.exclusion_mm, desi.passes) == (
        10.4,
        10.4,
        0.625,
        5,
    )
    tp = load_positioner("desi-thetaphi")
    assert (tp.kind, tp.patrol_radius_mm, tp.exclusion_mm) == ("thetaphi", 6.0, 2.25)
    four = load_positioner("4most-echidna")
    assert [t.weight for t in four.spine_types] == [2.0, 1.0]
    aesop = load_positioner("4most-aesop")
    assert (aesop.pitch_mm, aesop.patrol_radius_mm, aesop.plate_scale_mm_per_arcsec) == (
        9.542,
        11.5,
        0.0594,
    )


def _write(tmp_path, text):
    path = tmp_path / "mine.toml"
    path.write_text(text)
    return path


GOOD = """kind = "spine"
pitch_mm = 8.0
patrol_radius_mm = 8.0
exclusion_mm = 0.5
plate_scale_mm_per_arcsec = 0.06
passes = 2
"""


def test_user_toml_works_like_a_preset(tmp_path):
    pos = load_positioner(_write(tmp_path, GOOD))
    assert pos.pitch_mm == 8.0 and pos.passes == 2 and pos.name == "mine"


@pytest.mark.parametrize(
    "change, message",
    [
        ("pitch_mm = -8.0", "pitch_mm must be > 0, got -8.0"),
        ("exclusion_mm = 9.0", "exclusion_mm (9.0) must be smaller than pitch_mm"),
        ("colour = 3", "unknown key(s) colour"),
        ('kind = "hexapod"', "kind must be one of"),
        ('pitch_mm = "eight"', "pitch_mm must be a number"),
        ("passes = 0", "passes must be >= 1 and <= 100"),
    ],
)
def test_bad_toml_is_named(tmp_path, change, message):
    key = change.split("=")[0].strip()
    lines = [ln for ln in GOOD.splitlines() if not ln.startswith(key + " ")]
    with pytest.raises(InputError) as err:
        load_positioner(_write(tmp_path, "\n".join(lines + [change]) + "\n"))
    assert message in str(err.value)
    assert "mine.toml" in str(err.value)
    assert "\n" not in str(err.value)


def test_malformed_toml(tmp_path):
    with pytest.raises(InputError, match="malformed TOML"):
        load_positioner(_write(tmp_path, "pitch_mm = = 3\n"))


def test_unknown_preset():
    with pytest.raises(InputError, match="unknown positioner preset 'nope'"):
        load_positioner("nope")


@pytest.mark.parametrize(
    "extra, message",
    [
        ("disabled = [true]\n", "disabled must be an array of spine indices"),
        ('[[spine_types]]\nname = "LR"\nweight = "x"\n', "weight must be a number"),
    ],
)
def test_more_bad_toml(tmp_path, extra, message):
    with pytest.raises(InputError, match=message):
        load_positioner(_write(tmp_path, GOOD + extra))
