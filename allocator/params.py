"""One definition per parameter: a dataclass field whose metadata holds its help, unit, bounds,
choices and the old names it is still accepted by.

    @dataclass(frozen=True)
    class GolfSettings:
        tolerance_um: float = param(10.0, "stop when the tip is this close", unit="um", gt=0)

        def __post_init__(self):
            check_fields(self)

Everything else is generated from the fields: the checks of a value from any source
(``check_value``: a TOML file, a JSON record, the command line), the argparse options
(``add_options``), the configuration table of the docs (``markdown_rows``).  A bad value raises
``ParameterError``, which names the parameter; whoever reads it maps the name to what the user
wrote (the CLI to its ``--flag``, a TOML reader to its ``[section] key``).
"""

from __future__ import annotations

import argparse
import dataclasses
import math
from dataclasses import MISSING, dataclass, field

from .errors import InputError

__all__ = [
    "DEFAULT_SEED",
    "Meta",
    "ParameterError",
    "param",
    "fields_of",
    "check_fields",
    "check_value",
    "read_section",
    "add_options",
    "options_from",
    "describe",
]

DEFAULT_SEED = 1  # the one default seed of every command, configuration and API call
_TYPES = {"float": float, "int": int, "bool": bool, "str": str}


@dataclass(frozen=True)
class Meta:
    """What a parameter is, beside its name, type and default (the dataclass field's)."""

    help: str
    unit: str = ""
    ge: float | None = None  # value >= ge
    gt: float | None = None  # value > gt
    le: float | None = None
    lt: float | None = None
    choices: tuple = ()
    aliases: tuple[str, ...] = ()  # names of before, still accepted
    flag: str | None = None  # the command-line flag, if not --name-with-dashes


class ParameterError(InputError):
    """A bad value of one parameter: ``name`` and ``problem`` ("must be > 0, got -1"), or a
    whole ``text`` in which ``{name}`` stands for however the reader names the parameter."""

    def __init__(self, name: str, problem: str = "", text: str | None = None):
        self.name, self.problem = name, problem
        self.text = text if text is not None else "{name} " + problem
        super().__init__(self.named(name))

    def named(self, label: str) -> str:
        """The message with the parameter called ``label`` (a flag, a TOML key)."""
        return self.text.replace("{name}", label)


def param(default, help: str, **meta):
    """A dataclass field with its parameter metadata (``Meta``'s keys); ``default=MISSING``
    for a parameter that must always be given."""
    if default is MISSING:
        return field(metadata={"param": Meta(help=help, **meta)})
    kw = {"default_factory": default} if callable(default) else {"default": default}
    return field(metadata={"param": Meta(help=help, **meta)}, **kw)


@dataclass(frozen=True)
class Field:
    name: str
    kind: type
    nullable: bool
    default: object
    meta: Meta

    @property
    def flag(self) -> str:
        return self.meta.flag or "--" + self.name.replace("_", "-")


def fields_of(cls) -> dict[str, Field]:
    """The parameter fields of a dataclass (or instance), by name, in order."""
    out = {}
    for f in dataclasses.fields(cls):
        meta = f.metadata.get("param")
        if meta is None:
            continue
        text = f.type if isinstance(f.type, str) else getattr(f.type, "__name__", str(f.type))
        parts = [p.strip() for p in text.split("|")]
        kinds = [p for p in parts if p != "None"]
        if len(kinds) != 1 or kinds[0] not in _TYPES:
            raise TypeError(f"{cls.__name__}.{f.name}: parameter type {text!r} is not supported")
        if f.default is not MISSING:
            default = f.default
        elif f.default_factory is not MISSING:
            default = f.default_factory()
        else:
            default = None  # always given
        out[f.name] = Field(f.name, _TYPES[kinds[0]], "None" in parts, default, meta)
    return out


def _num(value) -> str:
    return str(int(value)) if float(value).is_integer() and abs(value) < 1e20 else f"{value:g}"


def _bounds(meta: Meta) -> str:
    parts = []
    for op, value in ((">=", meta.ge), (">", meta.gt), ("<=", meta.le), ("<", meta.lt)):
        if value is not None:
            parts.append(f"{op} {_num(value)}")
    return " and ".join(parts)


def check_value(f: Field, value):
    """``value`` for the parameter ``f``, checked and of its type (an int where a float is
    expected is taken as the float); raises ``ParameterError``."""
    if value is None:
        if f.nullable:
            return None
        raise ParameterError(f.name, "must be given a value")
    m = f.meta
    if f.kind is bool:
        if not isinstance(value, bool):
            raise ParameterError(f.name, f"must be true or false, got {value!r}")
        return value
    if f.kind in (int, float):
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ParameterError(f.name, f"must be a number, got {value!r}")
        if f.kind is int:
            if not (isinstance(value, int) or (math.isfinite(value) and float(value).is_integer())):
                raise ParameterError(f.name, f"must be an integer, got {value!r}")
            value = int(value)
        else:
            value = float(value)
        if not math.isfinite(value):
            raise ParameterError(f.name, f"must be a finite number, got {value!r}")
        bad = (
            (m.ge is not None and not value >= m.ge)
            or (m.gt is not None and not value > m.gt)
            or (m.le is not None and not value <= m.le)
            or (m.lt is not None and not value < m.lt)
        )
        if bad:
            raise ParameterError(f.name, f"must be {_bounds(m)}, got {value!r}")
        return value
    if not isinstance(value, str) or not value.strip():
        raise ParameterError(f.name, f"must be a non-empty string, got {value!r}")
    if m.choices and value not in m.choices:
        raise ParameterError(f.name, f"must be one of {', '.join(m.choices)}, got {value!r}")
    return value


def check_fields(obj, where: str | None = None) -> None:
    """Check every parameter field of a dataclass instance (in ``__post_init__``); a frozen
    instance gets the checked values (an int given for a float becomes the float).  ``where``
    (a file, a preset) prefixes the message of a bad value, which is then a plain
    ``InputError``: the value came from there, not from a flag the command line could name."""
    for name, f in fields_of(obj).items():
        try:
            value = check_value(f, getattr(obj, name))
        except ParameterError as exc:
            if where is None:
                raise
            raise InputError(f"{where}: {exc}") from None
        if value is not getattr(obj, name):
            object.__setattr__(obj, name, value)


def read_section(raw: dict, section: str, keys, source: str) -> dict:
    """The table ``[section]`` of parsed TOML (empty if absent), with no key outside ``keys``."""
    got = raw.get(section, {})
    if not isinstance(got, dict):
        raise InputError(f"{source}: [{section}] must be a table")
    bad = sorted(set(got) - set(keys))
    if bad:
        raise InputError(f"{source}: unknown key(s) in [{section}]: {', '.join(bad)}")
    return got


def describe(f: Field) -> str:
    """One line: the help, unit, bounds or choices, and the default."""
    m = f.meta
    extra = []
    if m.unit:
        extra.append(m.unit)
    if m.choices:
        extra.append("one of " + ", ".join(m.choices))
    elif _bounds(m):
        extra.append(_bounds(m))
    if f.default is not None and f.kind is not bool:
        extra.append(f"default {_num(f.default) if f.kind is float else f.default}")
    return m.help + (f" ({'; '.join(extra)})" if extra else "")


def _parse(kind: type):
    if kind is int:
        return int
    if kind is float:
        return float
    return str


def add_options(
    parser: argparse.ArgumentParser, cls, names=None, defaults=None, required=()
) -> None:
    """Add ``--flag`` options (and the flags of the names of before) for the parameters
    ``names`` of ``cls`` (all if None).  A bool parameter with default False is a switch.
    ``defaults`` replaces a field's default for this parser; ``required`` names options
    that must be given."""
    fields = fields_of(cls)
    defaults = defaults or {}
    for name in names if names is not None else list(fields):
        f = fields[name]
        flags = [f.flag] + ["--" + a.replace("_", "-") for a in f.meta.aliases]
        default = defaults.get(name, f.default)
        if f.kind is bool:
            if default:
                raise TypeError(f"{name}: a switch must default to False")
            parser.add_argument(*flags, dest=name, action="store_true", help=f.meta.help)
            continue
        kw = {"choices": f.meta.choices} if f.meta.choices else {}
        if name in required:
            kw["required"] = True
            default = None
        shown = describe(dataclasses.replace(f, default=default))
        kw["metavar"] = kw.get("metavar", f.flag.lstrip("-").replace("-", "_").upper())
        if f.meta.choices:
            del kw["metavar"]
        kind = _parse(f.kind)
        parser.add_argument(*flags, dest=name, type=kind, default=default, help=shown, **kw)


def options_from(cls, args: argparse.Namespace, names=None) -> dict:
    """The values of ``cls``'s parameters ``names`` from parsed arguments, checked, as keyword
    arguments; a bad value is an ``InputError`` naming the flag the user typed."""
    fields = fields_of(cls)
    out = {}
    for name in names if names is not None else list(fields):
        f = fields[name]
        try:
            out[name] = check_value(f, getattr(args, name))
        except ParameterError as exc:
            raise InputError(exc.named(f.flag)) from None
    return out
