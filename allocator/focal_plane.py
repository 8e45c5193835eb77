"""Focal planes from files: field shapes, homes tables, fiducials and class rules.

Field shapes (a design's ``[lattice] field_shape``) bound where Poisson targets are drawn and
where a generated lattice is laid: ``SquareField`` (side ``field_deg``; today's field, its samples
are the draws of before), ``CircleField`` (radius ``field_radius_mm``, else half of
``field_deg``) and ``HullField`` (the convex hull of the spine homes).  Each samples uniformly
inside itself from the generator it is given and reports its area.

A homes table (``[lattice] homes = "FILE"``: FITS, ECSV or CSV) lists the spines of a real focal
plane: X_MM, Y_MM (required), Z_MM (read and checked, not used: the allocator works on the flat
focal plane), SPINE (an id; default the row number), SPINE_TYPE (a type of
``[[lattice.spine_types]]``, or ``Fiducial``: a fixed obstacle, not a spine; optional with one
spine type) and DISABLED (optional, default false).  A column with a unit (ECSV, FITS) is
converted to mm; one without a unit is in mm.

Class rules (``[[lattice.spine_types]] classes = [...]``): the target CLASS values each spine
type may observe; a target goes to every type its class allows.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from .errors import InputError
from .table_files import TABLE_FORMATS, read_table_file

__all__ = [
    "FIDUCIAL",
    "FIELD_SHAPES",
    "HOMES_FORMATS",
    "SquareField",
    "CircleField",
    "HullField",
    "HomesTable",
    "field_shape_of",
    "read_homes_table",
    "types_from_classes",
    "fiducial_blocked",
]

FIDUCIAL = "Fiducial"  # the SPINE_TYPE of a fixed fiducial in a homes table (a reserved name)
FIELD_SHAPES = ("square", "circle", "hull")
HOMES_FORMATS = TABLE_FORMATS  # a homes table is read as any table the user gives
_TOL = 1e-9  # mm: a point on the boundary is inside


@dataclass(frozen=True)
class SquareField:
    """The centred square of side ``side_mm``."""

    side_mm: float
    kind = "square"

    @property
    def area_mm2(self) -> float:
        return self.side_mm**2

    def sample(self, rng: np.random.Generator, n: int) -> np.ndarray:
        half = 0.5 * self.side_mm
        return rng.uniform(-half, half, size=(n, 2))  # the draws of before: golden data hold

    def contains(self, xy: np.ndarray) -> np.ndarray:
        return np.all(np.abs(np.asarray(xy)) <= 0.5 * self.side_mm + _TOL, axis=-1)


@dataclass(frozen=True)
class CircleField:
    """The centred disc of radius ``radius_mm``."""

    radius_mm: float
    kind = "circle"

    @property
    def side_mm(self) -> float:
        return 2.0 * self.radius_mm

    @property
    def area_mm2(self) -> float:
        return np.pi * self.radius_mm**2

    def sample(self, rng: np.random.Generator, n: int) -> np.ndarray:
        u = rng.uniform(size=(n, 2))
        r = self.radius_mm * np.sqrt(u[:, 0])
        phi = 2.0 * np.pi * u[:, 1]
        return np.column_stack([r * np.cos(phi), r * np.sin(phi)])

    def contains(self, xy: np.ndarray) -> np.ndarray:
        xy = np.asarray(xy)
        return np.hypot(xy[..., 0], xy[..., 1]) <= self.radius_mm + _TOL


@dataclass(frozen=True, eq=False)
class HullField:
    """The convex hull of a set of points (``of``): its vertices, facet equations and a
    triangulation for sampling."""

    vertices_mm: np.ndarray  # (V, 2) counter-clockwise
    equations: np.ndarray  # (E, 3): inside where a x + b y + c <= 0
    triangles_mm: np.ndarray  # (K, 3, 2)
    kind = "hull"

    @classmethod
    def of(cls, points_mm: np.ndarray) -> HullField:
        from scipy.spatial import ConvexHull, Delaunay, QhullError

        try:
            hull = ConvexHull(points_mm)
            tri = Delaunay(points_mm[hull.vertices])
        except (QhullError, ValueError):
            msg = "field_shape 'hull' needs at least three homes spanning an area"
            raise InputError(msg) from None
        verts = points_mm[hull.vertices]
        return cls(verts, hull.equations, verts[tri.simplices])

    @property
    def area_mm2(self) -> float:
        return float(self._areas().sum())

    @property
    def side_mm(self) -> float:
        return 2.0 * float(np.abs(self.vertices_mm).max())

    def _areas(self) -> np.ndarray:
        a, b, c = self.triangles_mm[:, 0], self.triangles_mm[:, 1], self.triangles_mm[:, 2]
        u, v = b - a, c - a
        return 0.5 * np.abs(u[:, 0] * v[:, 1] - u[:, 1] * v[:, 0])

    def sample(self, rng: np.random.Generator, n: int) -> np.ndarray:
        w = self._areas()
        k = rng.choice(w.size, size=n, p=w / w.sum())
        u = rng.uniform(size=(n, 2))
        flip = u.sum(axis=1) > 1.0  # fold the unit square onto the triangle
        u[flip] = 1.0 - u[flip]
        a, b, c = (self.triangles_mm[k, i] for i in range(3))
        return a + u[:, :1] * (b - a) + u[:, 1:] * (c - a)

    def contains(self, xy: np.ndarray) -> np.ndarray:
        xy = np.asarray(xy)
        side = xy @ self.equations[:, :2].T + self.equations[:, 2]
        return np.all(side <= _TOL, axis=-1)


def field_shape_of(pos, field_deg: float, homes_xy_mm: np.ndarray | None = None):
    """The field shape of design ``pos`` for a field of ``field_deg`` (the square's side, the
    circle's diameter unless ``field_radius_mm`` fixes it); ``homes_xy_mm`` for a hull."""
    if pos.field_shape == "square":
        return SquareField(pos.field_mm(field_deg))
    if pos.field_shape == "circle":
        r = pos.field_radius_mm
        return CircleField(0.5 * pos.field_mm(field_deg) if r is None else r)
    return HullField.of(homes_xy_mm)


@dataclass(frozen=True, eq=False)
class HomesTable:
    """A homes table, checked: spines (S rows) and fiducials (F rows), lengths in mm."""

    xy_mm: np.ndarray  # (S, 2)
    z_mm: np.ndarray  # (S,) (0 without a Z_MM column)
    spine_id: np.ndarray  # (S,) str
    spine_type: np.ndarray  # (S,) int16 index into the design's spine types
    disabled: np.ndarray  # (S,) bool
    fiducial_xy_mm: np.ndarray  # (F, 2)
    fiducial_id: np.ndarray  # (F,) str
    source: str


def read_homes_table(data: bytes, source: str, type_names: tuple[str, ...]) -> HomesTable:
    """Read and check a homes table from its bytes; ``source`` names it in every error (one
    line each)."""
    return _read(bytes(data), source, tuple(type_names))


@functools.lru_cache(maxsize=16)
def _read(data: bytes, source: str, type_names: tuple[str, ...]) -> HomesTable:
    tab = read_table_file(source, "homes table", data=data)
    if len(tab) == 0:
        raise InputError(f"{source}: homes table has no rows")
    tab.convert_bytestring_to_unicode()  # FITS strings are bytes
    cols = {c.upper(): c for c in tab.colnames}
    for name in ("X_MM", "Y_MM"):
        if name not in cols:
            raise InputError(f"{source}: homes table is missing column {name}")
    x, y = (_length(source, tab[cols[n]], n) for n in ("X_MM", "Y_MM"))
    z = _length(source, tab[cols["Z_MM"]], "Z_MM") if "Z_MM" in cols else np.zeros(len(tab))
    ids = np.array([str(v) for v in _plain(source, tab, cols, "SPINE")] if "SPINE" in cols
                   else [str(i) for i in range(len(tab))])  # fmt: skip
    uniq, counts = np.unique(ids, return_counts=True)
    if np.any(counts > 1):
        raise InputError(f"{source}: duplicate SPINE {str(uniq[counts > 1][0])!r}")
    if "SPINE_TYPE" in cols:
        kinds = np.array([str(v).strip() for v in _plain(source, tab, cols, "SPINE_TYPE")])
    elif len(type_names) == 1:
        kinds = np.full(len(tab), type_names[0], dtype=object).astype(str)
    else:
        raise InputError(f"{source}: homes table is missing column SPINE_TYPE (the design has "
                         f"types {', '.join(type_names)})")  # fmt: skip
    known = set(type_names) | {FIDUCIAL}
    bad = [i for i, k in enumerate(kinds) if k not in known]
    if bad:
        types = ", ".join(type_names)
        raise InputError(f"{source}: SPINE_TYPE row {bad[0]} is {str(kinds[bad[0]])!r}, not a "
                         f"spine type of the design ({types}) or {FIDUCIAL}")  # fmt: skip
    disabled = _disabled(source, tab, cols)
    fid = kinds == FIDUCIAL
    if not np.any(~fid):
        raise InputError(f"{source}: homes table has no spines (only fiducials)")
    lookup = {n: i for i, n in enumerate(type_names)}
    types = np.array([lookup[k] for k in kinds[~fid]], dtype=np.int16)
    xy = np.column_stack([x, y])
    out = HomesTable(xy[~fid], z[~fid], ids[~fid], types, disabled[~fid], xy[fid], ids[fid],
                     source)  # fmt: skip
    for a in (out.xy_mm, out.z_mm, out.spine_type, out.disabled, out.fiducial_xy_mm):
        a.setflags(write=False)  # shared by the cache
    return out


def _plain(source, tab, cols, name):
    col = tab[cols[name]]
    if hasattr(col, "mask") and np.any(np.ma.getmaskarray(col)):
        row = int(np.flatnonzero(np.ma.getmaskarray(col))[0])
        raise InputError(f"{source}: column {name} row {row} is empty")
    return np.asarray(col)


def _length(source, col, name) -> np.ndarray:
    """A length column in mm: its unit honoured when it has one (no unit: mm)."""
    import astropy.units as u

    values = np.ma.filled(col, np.nan) if hasattr(col, "mask") else col
    try:
        values = np.asarray(values, dtype=np.float64)
    except (TypeError, ValueError):
        raise InputError(f"{source}: column {name} is not numeric") from None
    if col.unit is not None:
        if not u.Unit(col.unit).is_equivalent(u.mm):
            raise InputError(f"{source}: column {name} has unit {str(col.unit)!r}, not a length")
        values = (values * u.Unit(col.unit)).to_value(u.mm)
    bad = ~np.isfinite(values)
    if np.any(bad):
        raise InputError(f"{source}: column {name} row {int(np.argmax(bad))} is not finite")
    return values


def _disabled(source, tab, cols) -> np.ndarray:
    if "DISABLED" not in cols:
        return np.zeros(len(tab), bool)
    values = _plain(source, tab, cols, "DISABLED")
    if values.dtype == bool:
        return values.astype(bool)
    text = np.char.lower(values.astype(str))
    truth = {"true": True, "1": True, "false": False, "0": False}
    bad = [i for i, v in enumerate(text) if v not in truth]
    if bad:
        raise InputError(f"{source}: DISABLED row {bad[0]} must be true or false, got "
                         f"{str(values[bad[0]])!r}")  # fmt: skip
    return np.array([truth[v] for v in text], bool)


def types_from_classes(cls: np.ndarray, spine_types, where: str) -> np.ndarray:
    """(T, n_types) bool: which spine types each target's CLASS allows, by the design's class
    rules.  A class that no rule allows is a one-line error (a misspelt class would otherwise
    lower the yield in silence)."""
    cls = np.asarray(cls).astype(str)
    names, inverse = np.unique(cls, return_inverse=True)
    table = np.array([[c in t.classes for t in spine_types] for c in names], bool)
    table = table.reshape(len(names), len(spine_types))
    none = ~table.any(axis=1)
    if np.any(none):
        rules = "; ".join(f"{t.name}: {', '.join(t.classes)}" for t in spine_types)
        raise InputError(f"{where}: CLASS {str(names[none][0])!r} is allowed on no spine type "
                         f"(the design's class rules: {rules})")  # fmt: skip
    return table[inverse.reshape(-1)]


def fiducial_blocked(fiducial_xy_mm: np.ndarray, target_xy_mm: np.ndarray, radius_mm: float):
    """(T,) bool: targets nearer than ``radius_mm`` to a fiducial (None without fiducials)."""
    if fiducial_xy_mm is None or len(fiducial_xy_mm) == 0 or len(target_xy_mm) == 0:
        return None
    from scipy.spatial import cKDTree

    dist, _ = cKDTree(fiducial_xy_mm).query(target_xy_mm, k=1)
    return dist < radius_mm
