"""One definition per parameter: the typed classes' fields generate the checks, the command
line's options, the run configuration's keys and the README's table."""

import ast
import re
from pathlib import Path

import pytest

from allocator import AllocationConfig, AnnealSettings, InputError
from allocator.params import (
    DEFAULT_SEED,
    ParameterError,
    check_value,
    fields_of,
    options_from,
)
from echidna_sim.cli import build_parser, main
from echidna_sim.physics.golf import GolfSettings
from echidna_sim.physics.position import PositionConfig
from echidna_sim.pipeline.run_config import DEFAULTS, SCHEMA, config_table, validate_run_config

ROOT = Path(__file__).resolve().parent.parent


def test_the_readme_table_is_generated_from_the_fields():
    text = (ROOT / "README.md").read_text()
    begin, end = "<!-- config-table:begin -->\n", "<!-- config-table:end -->"
    assert begin in text and end in text
    shown = text.split(begin, 1)[1].split(end, 1)[0]
    assert shown == config_table(), "run: python scripts/config_table.py --write"


def test_every_run_key_is_a_field_with_its_default():
    for section, keys in SCHEMA.items():
        for key, (cls, name) in keys.items():
            assert DEFAULTS[section][key] == fields_of(cls)[name].default, (section, key)


def test_one_seed_default_everywhere():
    parser = build_parser()
    sub = next(a for a in parser._actions if a.dest == "command").choices
    seeds = {
        "AllocationConfig": AllocationConfig().seed,
        "PositionConfig": PositionConfig("x").seed,
        "[allocate] seed": DEFAULTS["allocate"]["seed"],
        "[position] seed": DEFAULTS["position"]["seed"],
    }
    for command in ("allocate", "position", "mock", "calibrate"):
        (action,) = [a for a in sub[command]._actions if a.dest == "seed"]
        assert not action.required
        seeds[f"{command} --seed"] = action.default
    assert set(seeds.values()) == {DEFAULT_SEED}, seeds


def test_command_line_defaults_are_the_fields():
    args = build_parser().parse_args(["position", "--allocation", "a", "--pass", "1", "--out", "o"])
    assert GolfSettings(**options_from(GolfSettings, args, [
        "scheme", "tolerance_um", "error_fraction", "golf_moves", "max_iterations",
        "metrology_noise_um", "dropout", "metrology_s", "record_every",
    ])) == GolfSettings()  # fmt: skip


@pytest.mark.parametrize(
    "cls,kw,needle",
    [
        (GolfSettings, {"tolerance_um": -1.0}, "tolerance_um must be > 0, got -1.0"),
        (GolfSettings, {"error_fraction": 1.0}, "error_fraction must be > 0 and < 1"),
        (GolfSettings, {"max_iterations": 2.5}, "max_iterations must be an integer"),
        (GolfSettings, {"scheme": "putt"}, "scheme must be one of golf, naive"),
        (AnnealSettings, {"trials_per_sp": float("nan")}, "trials_per_sp must be a finite"),
        (AllocationConfig, {"seed": -1}, "seed must be >= 0"),
        (AllocationConfig, {"field_deg": 30.0}, "field_deg must be > 0 and <= 20"),
        (AllocationConfig, {"move_error_fraction": True}, "move_error_fraction must be a number"),
    ],
)
def test_library_errors_name_the_parameter(cls, kw, needle):
    with pytest.raises(ParameterError) as info:
        cls(**kw)
    assert str(info.value).startswith(needle), str(info.value)
    assert info.value.name == next(iter(kw))


def test_an_int_is_taken_for_a_float_and_kept_typed():
    assert GolfSettings(tolerance_um=5).tolerance_um == 5.0
    assert isinstance(GolfSettings(tolerance_um=5).tolerance_um, float)
    f = fields_of(GolfSettings)["max_iterations"]
    assert check_value(f, 3.0) == 3 and isinstance(check_value(f, 3.0), int)


@pytest.mark.parametrize(
    "argv,needle",
    [
        (
            [
                "allocate",
                "--geometry",
                "desi-echidna",
                "--catalog",
                "poisson",
                "--trials-per-sp",
                "-1",
                "--out",
                "x",
            ],
            "--trials-per-sp must be > 0 and <= 1000000000, got -1.0",
        ),  # fmt: skip
        (
            [
                "allocate",
                "--geometry",
                "desi-echidna",
                "--catalog",
                "poisson",
                "--error-fraction",
                "1.5",
                "--out",
                "x",
            ],
            "--move-error-fraction must be > 0 and < 1",
        ),  # fmt: skip
        (
            ["position", "--allocation", "a", "--pass", "1", "--tolerance-um", "0", "--out", "x"],
            "--tolerance-um must be > 0",
        ),  # fmt: skip
        (["position", "--allocation", "a", "--pass", "0", "--out", "x"], "--pass must be >= 1"),
        (
            [
                "check",
                "--positioning",
                "p",
                "--allocation",
                "a",
                "--resolution-um",
                "0",
                "--out",
                "x",
            ],
            "--resolution-um must be > 0",
        ),  # fmt: skip
        (["run", "demo", "--max-memory-gb", "-2", "--out", "x"], "--max-memory-gb must be > 0"),
    ],
)
def test_the_command_line_names_the_flag(tmp_path, monkeypatch, capsys, argv, needle):
    monkeypatch.chdir(tmp_path)
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert needle in err and err.count("\n") == 1, err
    assert not (tmp_path / "x").exists()


def test_a_name_of_before_is_still_accepted():
    cfg = validate_run_config({"positioner": {"error_fraction": 0.2}}, "c.toml")
    assert cfg["positioner"]["move_error_fraction"] == 0.2
    with pytest.raises(InputError, match="error_fraction and move_error_fraction are one key"):
        validate_run_config(
            {"positioner": {"move_error_fraction": 0.2, "error_fraction": 0.2}}, "c.toml"
        )
    with pytest.raises(InputError, match=r"c.toml: \[position\] tolerance_um must be > 0"):
        validate_run_config({"position": {"tolerance_um": 0}}, "c.toml")


def test_no_library_module_names_a_flag():
    """Messages of the library name parameters; only the command line (``echidna_sim/cli``)
    and the scripts speak of flags."""
    found = []
    for top in ("allocator", "echidna_sim"):
        for path in sorted((ROOT / top).rglob("*.py")):
            if "cli" in path.relative_to(ROOT).parts:
                continue
            for node in ast.walk(ast.parse(path.read_text())):
                if not isinstance(node, ast.Raise) or node.exc is None:
                    continue
                for s in ast.walk(node.exc):
                    if isinstance(s, ast.Constant) and isinstance(s.value, str):
                        if re.match(r"--[a-z]", s.value):
                            found.append(f"{path.relative_to(ROOT)}:{node.lineno} {s.value!r}")
    assert found == []
