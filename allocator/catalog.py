"""Target catalogues: Poisson fields matched to the fibre supply, and users' FITS/ECSV/CSV files
or astropy Tables, with the columns survey target files have (names in any case).

* TARGETID (int64, exact beyond 2**53);
* X_MM/Y_MM on the focal plane, or RA/DEC (deg; a column's angle unit is honoured), placed on the
  focal plane through the pointing(s) of ``allocator.sky``;
* the observations still wanted: NUMOBS_MORE, else NUMOBS_INIT, else NUMOBS (``NUMOBS_COLUMNS``);
  rows with NUMOBS_MORE (or NUMOBS_INIT) = 0 are done and dropped, with a one-line note;
* PRIORITY (> 0, default 1): a weight factor of the paper's merit, or, with the strict priority
  rule (``allocator.priority``), a rank that a higher value always wins;
* SUBPRIORITY (0 to 1, optional): breaks ties within a PRIORITY under the strict rule;
* OBSCONDITIONS (optional integer bit mask): passed through to targets.fits;
* CLASS (free text, default TARGET) and, for designs with several spine types, SPINE_TYPE.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from .errors import InputError
from .focal_plane import types_from_classes
from .lattice import Homes
from .positioner import Positioner
from .sky import (
    PROJECTION_POLY,
    PROJECTION_TAN,
    Pointing,
    Sky,
    field_centre,
    sky_to_mm,
)
from .table_files import read_table_file

__all__ = ["Catalog", "poisson_catalog", "read_catalog", "NUMOBS_COLUMNS"]

MAX_NUMOBS = 10_000
# the observations still wanted, by the first of these columns present: surveys' target files
# carry NUMOBS_MORE (what is left) and NUMOBS_INIT (what was wanted at the start)
NUMOBS_COLUMNS = ("NUMOBS_MORE", "NUMOBS_INIT", "NUMOBS")


@dataclass(frozen=True)
class Catalog:
    """Targets on the focal plane (all arrays of shape (T,))."""

    targetid: np.ndarray  # int64
    x_mm: np.ndarray
    y_mm: np.ndarray
    priority: np.ndarray  # float64 > 0
    numobs: np.ndarray  # int32 >= 1
    cls: np.ndarray  # str
    target_type: np.ndarray  # int16 index into the positioner's spine types
    source: str = "poisson"
    subpriority: np.ndarray | None = None  # float64 in [0, 1); None: all 0
    ra_deg: np.ndarray | None = None  # sky position, when the catalogue gave one
    dec_deg: np.ndarray | None = None
    obsconditions: np.ndarray | None = None  # passed through to targets.fits
    # (P, T, 2) focal-plane position in each pass (a tiles file: one pointing per pass);
    # None: every pass sees the targets at (x_mm, y_mm)
    pass_xy_mm: np.ndarray | None = None
    sky: Sky | None = None  # the pointings that put a sky catalogue on the focal plane
    notes: tuple[str, ...] = ()  # one-line notices for the user (rows dropped, ...)
    # (T, n_types) bool: the spine types each target may go to (a design's class rules);
    # None: its own target_type only
    allowed_types: np.ndarray | None = None

    @property
    def n_targets(self) -> int:
        return self.targetid.size

    @property
    def xy_mm(self) -> np.ndarray:
        """(T, 2) position in the first pass (the only one without a tiles file)."""
        return np.column_stack([self.x_mm, self.y_mm])

    def xy_in_pass(self, pass_index0: int) -> np.ndarray:
        """(T, 2) focal-plane positions in pass ``pass_index0`` (0-based)."""
        if self.pass_xy_mm is None:
            return self.xy_mm
        return self.pass_xy_mm[pass_index0]

    def xy_of(self, pass_index0: np.ndarray, target: np.ndarray) -> np.ndarray:
        """(N, 2) positions of ``target`` rows in the passes ``pass_index0`` (0-based)."""
        if self.pass_xy_mm is None:
            return np.column_stack([self.x_mm[target], self.y_mm[target]])
        return self.pass_xy_mm[pass_index0, target]

    @property
    def subpriority_or_zero(self) -> np.ndarray:
        return np.zeros(self.n_targets) if self.subpriority is None else self.subpriority


def poisson_catalog(homes: Homes, rng: np.random.Generator) -> Catalog:
    """Uniform random targets in the field (``homes.field``: the square, a circle, the hull), as
    many per spine type as fibres x passes.

    Disabled spines are not counted in the fibre supply.
    """
    field = homes.field
    parts = []
    for t, name in enumerate(homes.type_names):
        n = int(np.count_nonzero((homes.spine_type == t) & ~homes.disabled)) * homes.n_passes
        xy = field.sample(rng, n)
        parts.append((xy, np.full(n, t, dtype=np.int16), name))
    xy = np.concatenate([p[0] for p in parts])
    ttype = np.concatenate([p[1] for p in parts])
    single = len(homes.type_names) == 1
    cls = np.concatenate([np.full(p[0].shape[0], "POISSON" if single else p[2]) for p in parts])
    n = xy.shape[0]
    return Catalog(
        targetid=np.arange(1, n + 1, dtype=np.int64),
        x_mm=xy[:, 0].copy(),
        y_mm=xy[:, 1].copy(),
        priority=np.ones(n),
        numobs=np.ones(n, dtype=np.int32),
        cls=cls.astype(str),
        target_type=ttype,
        source="poisson",
    )


def read_catalog(
    source,
    pos: Positioner,
    centre: tuple[float, float] | None = None,
    tiles: tuple[Pointing, ...] | None = None,
) -> Catalog:
    """Read and validate a target catalogue: a FITS/ECSV/CSV file, or an astropy Table.

    ``centre`` (RA, Dec deg) and ``tiles`` (one pointing per pass, ``sky.read_tiles``) place a
    sky catalogue on the focal plane; see ``allocator.sky`` for the order of precedence.
    """
    tab, where = _table(source)
    cols = {c.upper(): c for c in tab.colnames}
    column = _column_reader(tab, cols, where)
    if len(tab) == 0:
        raise InputError(f"{where}: catalogue has no rows")
    notes = []
    numobs_name = next((n for n in NUMOBS_COLUMNS if n in cols), None)
    if numobs_name is None:
        raise InputError(f"{where}: missing column NUMOBS_MORE (or NUMOBS_INIT, or NUMOBS)")
    numobs = _integer_column(where, numobs_name, column(numobs_name, None))
    bad = (numobs < 0) | (numobs > MAX_NUMOBS)
    if numobs_name == "NUMOBS":
        bad |= numobs == 0
    if np.any(bad):
        row = int(np.argmax(bad))
        low = 1 if numobs_name == "NUMOBS" else 0
        raise InputError(
            f"{where}: {numobs_name} row {row} must be an integer from {low} to {MAX_NUMOBS}, "
            f"got {numobs[row]}"
        )
    keep = numobs > 0
    if not np.all(keep):
        if not np.any(keep):
            raise InputError(f"{where}: every row has {numobs_name} = 0: nothing left to observe")
        notes.append(f"{where}: {int(np.count_nonzero(~keep))} rows with {numobs_name} = 0 are "
                     "done: dropped")  # fmt: skip
    tid = _integer_column(where, "TARGETID", column("TARGETID", None))
    uniq, counts = np.unique(tid, return_counts=True)
    if np.any(counts > 1):
        raise InputError(f"{where}: duplicate TARGETID {uniq[counts > 1][0]}")
    ra = dec = pass_xy = sky = None
    if "X_MM" in cols or "Y_MM" in cols:
        if tiles is not None or centre is not None:
            raise InputError(f"{where}: a field centre or tiles file needs RA/DEC, not X_MM/Y_MM")
        x, y = column("X_MM", np.float64), column("Y_MM", np.float64)
        _finite(where, "X_MM", x)
        _finite(where, "Y_MM", y)
    elif "RA" in cols or "DEC" in cols:
        ra, dec = (
            _degrees(where, tab, cols, column, "RA"),
            _degrees(where, tab, cols, column, "DEC"),
        )
        if np.any(np.abs(dec) > 90):
            raise InputError(f"{where}: DEC row {int(np.argmax(np.abs(dec) > 90))} beyond +-90")
        ra = ra % 360.0
        poly = pos.radial_polynomial_mm or None
        projection = PROJECTION_POLY if poly else PROJECTION_TAN
        if tiles is not None and centre is None:
            pointings, centre_from = tuple(tiles), "tiles"
        else:
            first, centre_from = field_centre(tab.meta, ra[keep], dec[keep],
                                              *(centre or (None, None)))  # fmt: skip
            if tiles is not None:  # the given centre moves every pointing with the first
                pointings = tuple(_shifted(p, tiles[0], first) for p in tiles)
                centre_from += " and tiles"
            else:
                pointings = (first,)
        sky = Sky(pointings, centre_from, projection)
        scale = pos.plate_scale_mm_per_arcsec
        xy = np.stack([np.column_stack(sky_to_mm(ra, dec, p, scale, poly)) for p in pointings])
        x, y = xy[0, :, 0].copy(), xy[0, :, 1].copy()
        pass_xy = xy if len(pointings) > 1 else None
    else:
        raise InputError(f"{where}: missing columns X_MM/Y_MM or RA/DEC")
    priority = column("PRIORITY", np.float64, default=1.0)
    _finite(where, "PRIORITY", priority)
    if np.any(priority <= 0):
        raise InputError(f"{where}: PRIORITY row {int(np.argmax(priority <= 0))} must be > 0")
    subpriority = None
    if "SUBPRIORITY" in cols:
        subpriority = column("SUBPRIORITY", np.float64)
        _finite(where, "SUBPRIORITY", subpriority)
        outside = (subpriority < 0) | (subpriority > 1)
        if np.any(outside):
            row = int(np.argmax(outside))
            raise InputError(f"{where}: SUBPRIORITY row {row} must be from 0 to 1, "
                             f"got {subpriority[row]}")  # fmt: skip
    obscond = None
    if "OBSCONDITIONS" in cols:
        obscond = _integer_column(where, "OBSCONDITIONS", column("OBSCONDITIONS", None))
    cls = column("CLASS", str, default="TARGET").astype(str)
    _ascii(where, "CLASS", cls)
    ttype, allowed = _target_types(where, cols, tab, pos, cls)
    cat = Catalog(
        tid,
        x.astype(float),
        y.astype(float),
        priority,
        numobs.astype(np.int32),
        cls,
        ttype,
        source=where,
        subpriority=subpriority,
        ra_deg=ra,
        dec_deg=dec,
        obsconditions=obscond,
        pass_xy_mm=pass_xy,
        sky=sky,
        notes=tuple(notes),
        allowed_types=allowed,
    )
    return cat if np.all(keep) else _rows(cat, keep)


def _rows(cat: Catalog, keep: np.ndarray) -> Catalog:
    """The catalogue's rows ``keep`` (every per-target array cut alike)."""
    changes = {}
    for f in dataclasses.fields(cat):
        value = getattr(cat, f.name)
        if f.name == "pass_xy_mm" and value is not None:
            changes[f.name] = value[:, keep]
        elif isinstance(value, np.ndarray) and value.shape[:1] == keep.shape:
            changes[f.name] = value[keep]
    return dataclasses.replace(cat, **changes)


def _table(source):
    """``(table, where)`` of a catalogue file or an astropy Table."""
    from astropy.table import Table  # astropy is heavy: import only when a file is read

    if isinstance(source, Table):
        return source, "catalogue table"
    return read_table_file(source, "catalogue"), str(source)


def _column_reader(tab, cols, where):
    def column(name, dtype, default=None):
        if name not in cols:
            if default is None:
                raise InputError(f"{where}: missing column {name}")
            # a str default keeps its length (np.full with dtype=str would cut it to one char)
            return np.full(len(tab), default, dtype=None if dtype is str else dtype)
        col = tab[cols[name]]
        if (
            hasattr(col, "mask")
            and (dtype is None or np.issubdtype(np.dtype(dtype), np.floating))
            and col.dtype.kind == "f"
        ):
            col = np.ma.filled(col, np.nan)  # FITS readers mask NaN: report it as not finite
        if hasattr(col, "mask") and np.any(np.ma.getmaskarray(col)):
            row = int(np.flatnonzero(np.ma.getmaskarray(col))[0])
            raise InputError(f"{where}: column {name} row {row} is empty")
        if dtype is None:
            return np.asarray(col)
        try:
            return np.asarray(col, dtype=dtype)
        except (ValueError, TypeError):
            raise InputError(
                f"{where}: column {name} is not of type {np.dtype(dtype).name}"
            ) from None

    return column


def _degrees(where, tab, cols, column, name):
    """RA or DEC in degrees: a column's unit is honoured (deg when it has none)."""
    from astropy import units as u

    values = column(name, np.float64)
    _finite(where, name, values)
    unit = getattr(tab[cols[name]], "unit", None)
    if unit is not None:
        try:
            values = (values * u.Unit(unit)).to_value(u.deg)
        except (u.UnitConversionError, ValueError, TypeError):
            raise InputError(f"{where}: column {name} has unit {unit}, not an angle") from None
    return values


def _shifted(p: Pointing, first: Pointing, centre: Pointing) -> Pointing:
    """Pointing ``p`` moved as the first tile is moved onto ``centre`` (offsets kept)."""
    from astropy import units as u
    from astropy.coordinates import SkyCoord

    a = SkyCoord(first.ra_deg * u.deg, first.dec_deg * u.deg)
    b = SkyCoord(p.ra_deg * u.deg, p.dec_deg * u.deg)
    moved = SkyCoord(centre.ra_deg * u.deg, centre.dec_deg * u.deg).directional_offset_by(
        a.position_angle(b), a.separation(b)
    )
    return Pointing(float(moved.ra.deg), float(moved.dec.deg), p.pa_deg, p.tileid, p.pass_number)


def _integer_column(where, name, values):
    """An integer column as int64, exactly (survey TARGETIDs exceed 2**53)."""
    values = np.asarray(values)
    if values.dtype.kind in "iu":
        if values.dtype.kind == "u" and values.size and values.max() > np.iinfo(np.int64).max:
            raise InputError(f"{where}: {name} exceeds the int64 range")
        return values.astype(np.int64)
    try:
        as_float = values.astype(np.float64)
    except (ValueError, TypeError):
        raise InputError(f"{where}: column {name} must hold integers") from None
    _finite(where, name, as_float)
    bad = (as_float != np.round(as_float)) | (np.abs(as_float) > 2.0**53)
    if np.any(bad):
        row = int(np.argmax(bad))
        raise InputError(f"{where}: {name} row {row} must be an integer, got {values[row]}")
    return as_float.astype(np.int64)


def _ascii(where, name, values):
    for i, v in enumerate(values):
        if not str(v).isascii():
            raise InputError(f"{where}: {name} row {i} is not plain ASCII (FITS needs it)")


def _finite(where, name, values):
    bad = ~np.isfinite(values)
    if np.any(bad):
        raise InputError(f"{where}: column {name} row {int(np.argmax(bad))} is not finite")


def _target_types(where, cols, tab, pos: Positioner, cls) -> tuple[np.ndarray, np.ndarray | None]:
    """``(target_type, allowed_types)``.  A SPINE_TYPE column names each target's one type
    (which its class must allow, under class rules); without it, a design's class rules give
    every type the CLASS allows (``focal_plane.types_from_classes``), and target_type is the
    first of them, in the design's order (it groups the per-type yields)."""
    n = len(tab)
    names = pos.type_names
    allowed = types_from_classes(cls, pos.spine_types, where) if pos.has_class_rules else None
    if "SPINE_TYPE" not in cols:
        if allowed is not None:
            return np.argmax(allowed, axis=1).astype(np.int16), allowed
        if len(names) > 1:
            raise InputError(
                f"{where}: missing column SPINE_TYPE (positioner has types {', '.join(names)})"
            )
        return np.zeros(n, dtype=np.int16), None
    values = np.asarray(tab[cols["SPINE_TYPE"]]).astype(str)
    lookup = {name: i for i, name in enumerate(names)}
    out = np.empty(n, dtype=np.int16)
    for i, v in enumerate(values):
        if v not in lookup:
            raise InputError(
                f"{where}: SPINE_TYPE row {i} is {str(v)!r}; known: {', '.join(names)}"
            )
        out[i] = lookup[v]
    if allowed is not None and not np.all(allowed[np.arange(n), out]):
        i = int(np.argmin(allowed[np.arange(n), out]))
        raise InputError(f"{where}: SPINE_TYPE row {i} is {names[out[i]]!r}, which the class "
                         f"rules do not allow for CLASS {str(cls[i])!r}")  # fmt: skip
    return out, None
