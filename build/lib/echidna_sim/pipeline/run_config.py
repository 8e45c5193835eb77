"""The configuration of ``echidna-sim run``: a TOML file of seven sections, every key checked.

    [catalog]     source = "poisson" | "desi-mock" | "4most-high" | "4most-low" | a catalogue file
    [positioner]  geometry, field_deg, passes, error_fraction, dither, type_layout
    [allocate]    seed, trials_per_sp, tilt_weight, tilt_reading, reassign, exact, ...,
                  max_memory_gb (a limit, not part of the allocation's key)
    [position]    pass, patch_spines (MuJoCo), field (fast model on every spine), golf settings
    [check]       resolution_um, path_slack_um
    [losses]      optics, focus, noise
    [report]      trajectories

Every key has a default (``DEFAULTS``), so an empty file is a valid configuration.  An unknown
section or key, a value of the wrong type or out of range, or a catalogue file that does not exist
raises ``InputError`` with one line naming the file, the key and what is wrong.  A relative
catalogue path is read relative to the configuration file.
"""

from __future__ import annotations

import copy
import math
import tomllib
from pathlib import Path

from allocator.errors import InputError
from allocator.pipeline import MOCK_CATALOGS
from allocator.resources import MAX_FIELD_DEG

__all__ = ["DEFAULTS", "load_run_config", "validate_run_config", "read_toml", "MOCK_SOURCES"]

# the built-in catalogues: Poisson and the allocator's mocks
MOCK_SOURCES = ("poisson", *MOCK_CATALOGS)

# section -> key -> default (None: the preset's or the tool's own default)
DEFAULTS: dict[str, dict] = {
    "catalog": {"source": "poisson"},
    "positioner": {
        "geometry": "desi-echidna",
        "field_deg": None,
        "passes": None,
        "error_fraction": None,
        "dither": None,
        "type_layout": None,
    },
    "allocate": {
        "seed": 1,
        "trials_per_sp": 1e5,
        "tilt_weight": "none",
        "tilt_reading": "dwell",
        "reassign": False,
        "exact": False,
        "exact_time_limit_s": 300.0,
        "exclusion_reading": "separation",
        "max_memory_gb": None,
    },
    "position": {
        "pass": 1,
        "patch_spines": 19,
        "field": True,
        "seed": 1,
        "scheme": "golf",
        "tolerance_um": 10.0,
        "error_fraction": 0.25,
        "max_iterations": 12,
        "metrology_noise_um": 2.0,
        "dropout": 0.01,
        "golf_moves": 0,
        "spread_scale": 1.0,
        "spine": None,
    },
    "check": {"resolution_um": 1.0, "path_slack_um": None},
    "losses": {"optics": None, "focus": None, "noise": None},
    "report": {"trajectories": 6},
}

_CHOICES = {
    ("positioner", "dither"): ("none", "r2", "random"),
    ("positioner", "type_layout"): ("stripes", "sublattice", "random"),
    ("allocate", "tilt_weight"): ("none", "quadratic", "half-quadratic"),
    ("allocate", "tilt_reading"): ("dwell", "greedy"),
    ("allocate", "exclusion_reading"): ("separation", "radius"),
    ("position", "scheme"): ("golf", "naive"),
    ("losses", "focus"): ("best", "rms", "home"),
    ("losses", "noise"): ("sky", "background", "source"),
}
# (section, key) -> (type, lower, upper, lower inclusive); the upper bound is inclusive, except
# for the fractions in _BELOW_ONE, which must stay below it
_NUMBERS = {
    ("positioner", "field_deg"): (float, 0.0, MAX_FIELD_DEG, False),
    ("positioner", "passes"): (int, 1, 100, True),
    ("positioner", "error_fraction"): (float, 0.0, 1.0, False),
    ("allocate", "seed"): (int, 0, 2**63 - 1, True),
    ("allocate", "trials_per_sp"): (float, 0.0, 1e9, False),
    ("allocate", "exact_time_limit_s"): (float, 0.0, 1e6, False),
    ("allocate", "max_memory_gb"): (float, 0.0, 1e6, False),
    ("position", "pass"): (int, 1, 100, True),
    ("position", "patch_spines"): (int, 0, 10_000, True),
    ("position", "seed"): (int, 0, 2**63 - 1, True),
    ("position", "tolerance_um"): (float, 0.0, 1e4, False),
    ("position", "error_fraction"): (float, 0.0, 1.0, False),
    ("position", "max_iterations"): (int, 1, 1000, True),
    ("position", "metrology_noise_um"): (float, 0.0, 1e3, True),
    ("position", "dropout"): (float, 0.0, 1.0, True),
    ("position", "golf_moves"): (int, 0, 1000, True),
    ("position", "spread_scale"): (float, 0.0, 100.0, True),
    ("check", "resolution_um"): (float, 0.0, 1e3, False),
    ("check", "path_slack_um"): (float, 0.0, 1e4, True),
    ("report", "trajectories"): (int, 0, 100, True),
}
_BELOW_ONE = {
    ("positioner", "error_fraction"),
    ("position", "error_fraction"),
    ("position", "dropout"),
}
_BOOLS = {("allocate", "reassign"), ("allocate", "exact"), ("position", "field")}
_STRINGS = {
    ("catalog", "source"),
    ("positioner", "geometry"),
    ("losses", "optics"),
    ("position", "spine"),
}


def _check_value(where: str, section: str, key: str, value):
    name = f"{where}: [{section}] {key}"
    if value is None:
        if DEFAULTS[section][key] is None:
            return None
        raise InputError(f"{name} must be given a value")
    sk = (section, key)
    if sk in _BOOLS:
        if not isinstance(value, bool):
            raise InputError(f"{name} must be true or false, got {value!r}")
        return value
    if sk in _NUMBERS:
        kind, lo, hi, lo_in = _NUMBERS[sk]
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise InputError(f"{name} must be a number, got {value!r}")
        if kind is int and not (isinstance(value, int) or float(value).is_integer()):
            raise InputError(f"{name} must be an integer, got {value!r}")
        hi_in = sk not in _BELOW_ONE
        if (
            not math.isfinite(value)
            or value > hi
            or value < lo
            or (value == lo and not lo_in)
            or (value == hi and not hi_in)
        ):
            lower = f"{'>=' if lo_in else '>'} {lo:g}"
            upper = f"{'<=' if hi_in else '<'} {hi:g}"
            raise InputError(f"{name} must be {lower} and {upper}, got {value!r}")
        return int(value) if kind is int else float(value)
    if not isinstance(value, str) or not value.strip():
        raise InputError(f"{name} must be a non-empty string, got {value!r}")
    if sk in _CHOICES and value not in _CHOICES[sk]:
        raise InputError(f"{name} must be one of {', '.join(_CHOICES[sk])}, got {value!r}")
    return value


def validate_run_config(raw: dict, where: str = "config", base_dir: Path | None = None) -> dict:
    """Every section with every key (defaults filled in), checked; raises ``InputError``."""
    if not isinstance(raw, dict):
        raise InputError(f"{where}: expected a table of sections")
    cfg = copy.deepcopy(DEFAULTS)
    for section, body in raw.items():
        if section not in DEFAULTS:
            raise InputError(f"{where}: unknown section [{section}] (known: {', '.join(DEFAULTS)})")
        if not isinstance(body, dict):
            raise InputError(f"{where}: [{section}] must be a table of keys")
        for key, value in body.items():
            if key not in DEFAULTS[section]:
                raise InputError(
                    f"{where}: [{section}] unknown key {key!r} "
                    f"(known: {', '.join(DEFAULTS[section])})"
                )
            cfg[section][key] = _check_value(where, section, key, value)
    source = cfg["catalog"]["source"]
    if source not in MOCK_SOURCES:
        path = Path(source)
        if not path.is_absolute() and base_dir is not None:
            path = base_dir / path
        if not path.is_file():
            raise InputError(f"{where}: [catalog] source {source!r}: no such catalogue file")
        cfg["catalog"]["source"] = str(path.resolve())
    from allocator import load_positioner
    from echidna_sim.design import load_optics_preset, load_spine_preset

    geometry = cfg["positioner"]["geometry"]
    if geometry.endswith(".toml") and not Path(geometry).is_absolute() and base_dir is not None:
        cfg["positioner"]["geometry"] = geometry = str((base_dir / geometry).resolve())
    try:
        pos = load_positioner(geometry)
    except InputError as exc:
        raise InputError(f"{where}: [positioner] geometry: {exc}") from None
    for section, key, load in (("losses", "optics", load_optics_preset),
                               ("position", "spine", load_spine_preset)):  # fmt: skip
        value = cfg[section][key]  # None: the design's own
        if value is None:
            continue
        if value.endswith(".toml") and not Path(value).is_absolute() and base_dir is not None:
            cfg[section][key] = value = str((base_dir / value).resolve())
        try:
            load(value)
        except InputError as exc:
            raise InputError(f"{where}: [{section}] {key}: {exc}") from None
    types = set(pos.type_names)
    if (source == "desi-mock" and len(types) != 1) or (
        source.startswith("4most-") and types != {"LR", "HR"}
    ):
        need = "one spine type" if source == "desi-mock" else "LR and HR spine types"
        raise InputError(
            f"{where}: [catalog] source {source!r} needs a design with {need}; "
            f"{pos.name} has {', '.join(pos.type_names)}"
        )
    p = cfg["position"]
    if not p["field"] and p["patch_spines"] == 0:
        raise InputError(
            f"{where}: [position] nothing to position: field = false and patch_spines = 0"
        )
    passes = cfg["positioner"]["passes"] or pos.passes
    if p["pass"] > passes:
        raise InputError(f"{where}: [position] pass {p['pass']} beyond the {passes} passes")
    if p["patch_spines"]:
        import numpy as np

        from allocator import build_homes

        field_deg = cfg["positioner"]["field_deg"] or pos.field_deg
        n = build_homes(pos, field_deg, 1, np.random.default_rng(0)).n_spines
        if p["patch_spines"] > n:
            raise InputError(
                f"{where}: [position] patch_spines {p['patch_spines']}: the field has only "
                f"{n} spines"
            )
    return cfg


def read_toml(path: Path, what: str) -> dict:
    """The tables of a TOML file; a missing file or bad TOML is one ``InputError`` line."""
    if not path.is_file():
        raise InputError(f"{path}: no such {what} file")
    try:
        return tomllib.loads(path.read_text())
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise InputError(f"{path}: not valid TOML ({exc})".splitlines()[0]) from None


def load_run_config(path: str | Path) -> dict:
    """Read and check a run configuration file."""
    path = Path(path)
    raw = read_toml(path, "configuration")
    return validate_run_config(raw, str(path), path.resolve().parent)
