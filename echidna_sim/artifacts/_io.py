"""What every reader shares: one-line failures, checked JSON, FITS/ECSV tables checked column by
column, npz archives, and warnings silenced around reads."""

from __future__ import annotations

import contextlib
import json
import math
import shutil
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from allocator.errors import InputError
from allocator.outputs import atomic_dir

TILT_SLACK = 1e-9  # the normalised tilt of a candidate lies in [0, 1 + slack]
HOME_TOLERANCE_MM = 1e-6


@contextlib.contextmanager
def quiet():
    """Silence library warnings (astropy's FITS and unit warnings, numpy's) around a read."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        with np.errstate(all="ignore"):
            yield


@dataclass(frozen=True)
class Column:
    """A column of a table artifact: its kind ('int', 'float', 'number', 'bool', 'str'),
    whether NaN is allowed, an inclusive range, and its unit (astropy's spelling; None: none).
    A column read without a unit (a folder of format 1) is given the declared one; a different
    unit is refused."""

    name: str
    kind: str
    lo: float | None = None
    hi: float | None = None
    nan_ok: bool = False
    required: bool = True
    unit: str | None = None


def fail(path: Path, what: str):
    raise InputError(f"{path}: {what}")


def read_json(path: Path, keys: tuple[str, ...] = ()) -> dict:
    """A JSON object with the given top-level keys (each a non-null value)."""
    path = Path(path)
    if not path.is_file():
        fail(path, "missing")
    try:
        obj = json.loads(path.read_text())
    except (ValueError, OSError, UnicodeDecodeError) as exc:
        fail(path, f"unreadable JSON ({exc})".splitlines()[0])
    return check_json(obj, path, keys)


def check_json(obj, path: Path, keys: tuple[str, ...] = ()) -> dict:
    """``obj`` is a JSON object with the given top-level keys (each a non-null value)."""
    if not isinstance(obj, dict):
        fail(path, "not a JSON object")
    missing = [k for k in keys if obj.get(k) is None]
    if missing:
        fail(path, f"missing key(s) {', '.join(missing)}")
    return obj


def _kind_ok(kind: str, dtype: np.dtype) -> bool:
    if kind == "int":
        return np.issubdtype(dtype, np.integer) and dtype != np.bool_
    if kind == "float":
        return np.issubdtype(dtype, np.floating)
    if kind == "number":
        return (np.issubdtype(dtype, np.number)) and dtype != np.bool_
    if kind == "bool":
        return dtype == np.bool_
    return dtype.kind in "SU"


def read_table(path: Path, columns: tuple[Column, ...], rows: int | None = None):
    """A FITS or ECSV table with ``columns`` checked (kind, finite, range) and, when given, its
    row count; returns the astropy Table with string columns decoded."""
    return check_table(load_table(path), columns, path, rows)


def load_table(path: Path):
    """A FITS or ECSV table as it is on disk (unchecked: ``check_table`` checks it)."""
    from astropy.table import Table

    path = Path(path)
    if not path.is_file():
        fail(path, "missing")
    fmt = "ascii.ecsv" if path.suffix == ".ecsv" else "fits"
    try:
        with quiet():
            return Table.read(path, format=fmt)
    except Exception as exc:  # astropy raises many types for a file that is not a table
        fail(path, f"unreadable {fmt.split('.')[-1].upper()} table ({exc})".splitlines()[0])


def _put(table, name: str, data: np.ndarray, mask=None, unit=None) -> None:
    """Replace column ``name`` by ``data`` (masked where ``mask``), keeping its unit."""
    from astropy.table import Column, MaskedColumn

    old = table[name]
    unit = old.unit if unit is None else unit
    if mask is not None and np.any(mask):
        fill = getattr(old, "fill_value", None)  # the FITS null it was read with
        table[name] = MaskedColumn(data, mask=mask, unit=unit, fill_value=fill)
    else:
        table[name] = Column(data, unit=unit)


def _check_unit(table, col: Column, path: Path) -> None:
    from astropy import units as u

    have = table[col.name].unit
    if col.unit is None:
        if have is not None and have != u.dimensionless_unscaled:
            fail(path, f"column {col.name} has unit {have}, expected none")
        return
    if have is None:  # format 1 wrote no units: the declared one
        table[col.name].unit = col.unit
    elif have != u.Unit(col.unit):
        fail(path, f"column {col.name} has unit {have}, expected {col.unit}")


def check_table(table, columns: tuple[Column, ...], path: Path, rows: int | None = None):
    """``table`` (read from ``path``, or made in memory) with ``columns`` checked as
    ``read_table`` checks them, string columns decoded alike, and the declared units.  An
    integer column keeps its mask (a FITS null); a float column's null becomes NaN."""
    if rows is not None and len(table) != rows:
        fail(path, f"{len(table)} rows, expected {rows}")
    for col in columns:
        if col.name not in table.colnames:
            if col.required:
                fail(path, f"missing column {col.name}")
            continue
        c = table[col.name]
        mask = np.ma.getmaskarray(c) if np.ma.isMaskedArray(c) else None
        if mask is not None and col.kind == "float":
            data = np.asarray(np.ma.filled(c.astype(float), np.nan))  # a FITS null is NaN
        else:
            data = np.asarray(np.ma.getdata(c))
        if data.ndim != 1:
            fail(path, f"column {col.name} must be one value per row, has shape {data.shape}")
        if not _kind_ok(col.kind, data.dtype):
            fail(path, f"column {col.name} must hold {col.kind} values, has {data.dtype}")
        if col.kind == "str":
            _put(table, col.name, np.char.strip(data.astype(str)))
            continue
        if col.kind in ("float", "number"):
            data = data.astype(float)
            bad = ~np.isfinite(data) & ~(col.nan_ok & np.isnan(data))
            if bad.any():
                k = int(np.flatnonzero(bad)[0])
                fail(path, f"column {col.name} holds a non-finite value ({data[k]}) at row {k}")
        values = data[~np.isnan(data)] if col.kind in ("float", "number") else data
        if mask is not None and col.kind not in ("float", "number"):
            values = data[~mask]  # a null is no value
        if values.size and col.lo is not None and values.min() < col.lo:
            fail(path, f"column {col.name} holds {values.min()}, below {col.lo:g}")
        if values.size and col.hi is not None and values.max() > col.hi:
            fail(path, f"column {col.name} holds {values.max()}, above {col.hi:g}")
        if mask is not None and col.kind == "float":
            _put(table, col.name, data)  # NaN where FITS had a null
        elif not np.asarray(c).dtype.isnative or mask is not None:
            raw = np.asarray(np.ma.getdata(c))  # FITS is big-endian: same values, native order
            _put(table, col.name, raw.astype(raw.dtype.newbyteorder("=")), mask)
        _check_unit(table, col, path)
    for name in table.colnames:  # the columns not checked: decoded and native all the same
        data = np.asarray(np.ma.getdata(table[name]))
        if data.dtype.kind == "S":
            _put(table, name, np.char.strip(data.astype(str)))
        elif data.dtype.kind in "biuf" and not data.dtype.isnative:
            mask = np.ma.getmaskarray(table[name]) if np.ma.isMaskedArray(table[name]) else None
            _put(table, name, data.astype(data.dtype.newbyteorder("=")), mask)
    return table


def read_npz(path: Path, keys: tuple[str, ...]) -> dict[str, np.ndarray]:
    path = Path(path)
    if not path.is_file():
        fail(path, "missing")
    try:
        with np.load(path, allow_pickle=False) as z:
            missing = [k for k in keys if k not in z.files]
            if missing:
                fail(path, f"missing array(s) {', '.join(missing)}")
            return {k: np.asarray(z[k]) for k in z.files}
    except InputError:
        raise
    except Exception as exc:  # zip, pickle and format errors: any unreadable file is bad input
        fail(path, f"unreadable ({exc})".splitlines()[0])


def keys_in(path: Path, col: str, values: np.ndarray, allowed: np.ndarray, what: str):
    """Every one of ``values`` is among ``allowed`` (sorted unique)."""
    if values.size == 0:
        return
    pos = np.clip(np.searchsorted(allowed, values), 0, max(allowed.size - 1, 0))
    bad = (allowed.size == 0) | (allowed[pos] != values) if allowed.size else np.ones_like(values)
    if np.any(bad):
        k = int(np.flatnonzero(bad)[0])
        fail(path, f"column {col}: {values[k]} at row {k} is not {what}")


def number(path, obj, *keys, positive=False, optional=False):
    """The finite number at ``obj[k1][k2]...`` (``optional``: None allowed)."""
    v = obj
    for k in keys:
        v = v.get(k) if isinstance(v, dict) else None
    if v is None and optional:
        return None
    if (
        isinstance(v, bool)
        or not isinstance(v, int | float)
        or not math.isfinite(v)
        or (positive and v <= 0)
    ):
        kind = "a positive number" if positive else "a finite number"
        fail(path, f"{'.'.join(keys)} must be {kind}, got {v!r}")
    return v


def integer(summary_path, obj, *keys, lo=0):
    v = obj
    for k in keys:
        v = v.get(k) if isinstance(v, dict) else None
    if isinstance(v, bool) or not isinstance(v, int) or v < lo:
        fail(summary_path, f"{'.'.join(keys)} must be an integer >= {lo}, got {v!r}")
    return v


def copy_folder(source: Path, names: tuple[str, ...], dest: str | Path) -> Path:
    """Copy the files ``names`` of ``source`` that exist into ``dest``, atomically."""
    with atomic_dir(dest) as tmp:
        for name in names:
            if (Path(source) / name).is_file():
                shutil.copyfile(Path(source) / name, tmp / name)
    return Path(dest)
