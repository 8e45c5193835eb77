"""Target catalogues: Poisson fields matched to the fibre supply, and users' FITS/ECSV/CSV files.

Columns follow survey target files: TARGETID (int64), X_MM/Y_MM or RA/DEC (deg), PRIORITY (a
positive weight factor, default 1), NUMOBS (observations required, >= 1), CLASS (free text, default
TARGET) and, for designs with several spine types, SPINE_TYPE (which spines may observe it).
RA/DEC are projected gnomonically about the field centre: the table's RA_CEN/DEC_CEN metadata when
present, else the direction of the mean of the targets' unit vectors. x grows with RA (east), y
with Dec (north).
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .errors import InputError
from .lattice import Homes
from .positioner import Positioner

__all__ = ["Catalog", "poisson_catalog", "read_catalog", "gnomonic_mm", "inverse_gnomonic_deg"]

MAX_NUMOBS = 10_000
_FORMATS = {
    ".fits": "fits",
    ".fit": "fits",
    ".fz": "fits",
    ".ecsv": "ascii.ecsv",
    ".csv": "ascii.csv",
}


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

    @property
    def n_targets(self) -> int:
        return self.targetid.size

    @property
    def xy_mm(self) -> np.ndarray:
        return np.column_stack([self.x_mm, self.y_mm])


def poisson_catalog(homes: Homes, rng: np.random.Generator) -> Catalog:
    """Uniform random targets in the square field, as many per spine type as fibres x passes.

    Disabled spines are not counted in the fibre supply.
    """
    half = 0.5 * homes.field_mm
    parts = []
    for t, name in enumerate(homes.type_names):
        n = int(np.count_nonzero((homes.spine_type == t) & ~homes.disabled)) * homes.n_passes
        xy = rng.uniform(-half, half, size=(n, 2))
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


def gnomonic_mm(ra_deg, dec_deg, ra0_deg, dec0_deg, plate_scale_mm_per_arcsec):
    """Gnomonic (tangent-plane) projection about (ra0, dec0); returns x_mm, y_mm."""
    ra, dec = np.radians(ra_deg), np.radians(dec_deg)
    ra0, dec0 = np.radians(ra0_deg), np.radians(dec0_deg)
    cos_c = np.sin(dec0) * np.sin(dec) + np.cos(dec0) * np.cos(dec) * np.cos(ra - ra0)
    if not np.all(cos_c > 1e-6):  # NaN too (an undefined centre)
        raise InputError("RA/DEC: a target lies 90 deg or more from the field centre")
    xi = np.cos(dec) * np.sin(ra - ra0) / cos_c
    eta = (np.cos(dec0) * np.sin(dec) - np.sin(dec0) * np.cos(dec) * np.cos(ra - ra0)) / cos_c
    scale = np.degrees(1.0) * 3600.0 * plate_scale_mm_per_arcsec
    return xi * scale, eta * scale


def inverse_gnomonic_deg(x_mm, y_mm, ra0_deg, dec0_deg, plate_scale_mm_per_arcsec):
    """The inverse of ``gnomonic_mm``: focal-plane mm about (ra0, dec0) -> (ra_deg, dec_deg)."""
    scale = np.degrees(1.0) * 3600.0 * plate_scale_mm_per_arcsec
    xi, eta = np.asarray(x_mm, float) / scale, np.asarray(y_mm, float) / scale
    ra0, dec0 = np.radians(ra0_deg), np.radians(dec0_deg)
    rho = np.hypot(xi, eta)
    c = np.arctan(rho)
    sin_c, cos_c = np.sin(c), np.cos(c)
    with np.errstate(invalid="ignore", divide="ignore"):
        ratio = np.where(rho > 0, eta * sin_c / np.where(rho > 0, rho, 1.0), 0.0)
    dec = np.arcsin(cos_c * np.sin(dec0) + ratio * np.cos(dec0))
    ra = ra0 + np.arctan2(xi * sin_c, rho * np.cos(dec0) * cos_c - eta * np.sin(dec0) * sin_c)
    return np.degrees(ra) % 360.0, np.degrees(dec)


def read_catalog(path: str | Path, pos: Positioner) -> Catalog:
    """Read and validate a user catalogue (FITS, ECSV or CSV)."""
    from astropy.table import Table  # astropy is heavy: import only when a file is read

    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: no such catalogue file")
    fmt = _FORMATS.get(path.suffix.lower())
    if fmt is None:
        raise InputError(f"{path}: unknown catalogue format (use .fits, .ecsv or .csv)")
    try:
        with warnings.catch_warnings():  # a truncated file: the error below is the one line
            warnings.simplefilter("ignore")
            tab = Table.read(path, format=fmt)
    except Exception as exc:  # astropy raises many kinds; the user needs one line
        raise InputError(f"{path}: cannot read catalogue: {str(exc).splitlines()[0]}") from None
    cols = {c.upper(): c for c in tab.colnames}
    where = str(path)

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

    if len(tab) == 0:
        raise InputError(f"{where}: catalogue has no rows")
    tid = _integer_column(where, "TARGETID", column("TARGETID", None))
    uniq, counts = np.unique(tid, return_counts=True)
    if np.any(counts > 1):
        raise InputError(f"{where}: duplicate TARGETID {uniq[counts > 1][0]}")
    if "X_MM" in cols or "Y_MM" in cols:
        x, y = column("X_MM", np.float64), column("Y_MM", np.float64)
        _finite(where, "X_MM", x)
        _finite(where, "Y_MM", y)
    elif "RA" in cols or "DEC" in cols:
        ra, dec = column("RA", np.float64), column("DEC", np.float64)
        _finite(where, "RA", ra)
        _finite(where, "DEC", dec)
        if np.any(np.abs(dec) > 90):
            raise InputError(f"{where}: DEC row {int(np.argmax(np.abs(dec) > 90))} beyond +-90")
        ra0, dec0 = _field_centre(tab.meta, ra, dec)
        x, y = gnomonic_mm(ra, dec, ra0, dec0, pos.plate_scale_mm_per_arcsec)
    else:
        raise InputError(f"{where}: missing columns X_MM/Y_MM or RA/DEC")
    numobs = _integer_column(where, "NUMOBS", column("NUMOBS", None))
    bad = (numobs < 1) | (numobs > MAX_NUMOBS)
    if np.any(bad):
        row = int(np.argmax(bad))
        raise InputError(
            f"{where}: NUMOBS row {row} must be an integer from 1 to {MAX_NUMOBS}, "
            f"got {numobs[row]}"
        )
    priority = column("PRIORITY", np.float64, default=1.0)
    _finite(where, "PRIORITY", priority)
    if np.any(priority <= 0):
        raise InputError(f"{where}: PRIORITY row {int(np.argmax(priority <= 0))} must be > 0")
    cls = column("CLASS", str, default="TARGET").astype(str)
    _ascii(where, "CLASS", cls)
    ttype = _target_types(where, cols, tab, pos)
    return Catalog(
        tid,
        x.astype(float),
        y.astype(float),
        priority,
        numobs.astype(np.int32),
        cls,
        ttype,
        source=str(path),
    )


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


def _field_centre(meta, ra, dec):
    keys = {k.upper(): k for k in meta}
    if "RA_CEN" in keys and "DEC_CEN" in keys:
        try:
            ra0, dec0 = float(meta[keys["RA_CEN"]]), float(meta[keys["DEC_CEN"]])
        except (TypeError, ValueError):
            raise InputError("RA_CEN/DEC_CEN metadata must be numbers (degrees)") from None
        if not (np.isfinite(ra0) and np.isfinite(dec0) and abs(dec0) <= 90):
            raise InputError("RA_CEN/DEC_CEN metadata must be finite, |DEC_CEN| <= 90")
        return ra0, dec0
    r, d = np.radians(ra), np.radians(dec)
    v = np.array([np.sum(np.cos(d) * np.cos(r)), np.sum(np.cos(d) * np.sin(r)), np.sum(np.sin(d))])
    norm = np.linalg.norm(v)
    if not norm > 1e-9 * ra.size:
        raise InputError("RA/DEC: targets have no mean direction; give RA_CEN/DEC_CEN metadata")
    return float(np.degrees(np.arctan2(v[1], v[0]))), float(np.degrees(np.arcsin(v[2] / norm)))


def _target_types(where, cols, tab, pos: Positioner) -> np.ndarray:
    n = len(tab)
    names = pos.type_names
    if "SPINE_TYPE" not in cols:
        if len(names) > 1:
            raise InputError(
                f"{where}: missing column SPINE_TYPE (positioner has types {', '.join(names)})"
            )
        return np.zeros(n, dtype=np.int16)
    values = np.asarray(tab[cols["SPINE_TYPE"]]).astype(str)
    lookup = {name: i for i, name in enumerate(names)}
    out = np.empty(n, dtype=np.int16)
    for i, v in enumerate(values):
        if v not in lookup:
            raise InputError(
                f"{where}: SPINE_TYPE row {i} is {str(v)!r}; known: {', '.join(names)}"
            )
        out[i] = lookup[v]
    return out
