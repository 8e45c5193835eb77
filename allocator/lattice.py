"""The spine homes of a field: a hexagonal lattice filling the design's field shape (a square,
a circle, a hull), or a design's homes table (``allocator.focal_plane``); spine types; dither.

Dither scheme ("r2", the default for multi-pass presets): pass k (0-based) offsets every home by
``u_k a1 + v_k a2``, where a1 = (pitch, 0) and a2 = (pitch/2, pitch*sqrt(3)/2) span the lattice's
primitive cell and (u_k, v_k) = frac(1/2 + k (alpha1, alpha2)) - 1/2 is the R2 low-discrepancy
sequence (alpha = 1/g, 1/g^2 with g the plastic number 1.3247...). Pass 1 is undithered; the
offsets of any number of passes are spread evenly over one cell, as a telescope offset between
passes would move them. "random" draws the offsets uniformly in the cell from the run's generator.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import InputError
from .focal_plane import CircleField, HullField, SquareField, field_shape_of, read_homes_table
from .params import ParameterError
from .positioner import Positioner

__all__ = ["Homes", "build_homes", "dither_offsets_mm"]

_PLASTIC = 1.324717957244746
_R2_ALPHA = np.array([1.0 / _PLASTIC, 1.0 / _PLASTIC**2])


@dataclass(frozen=True)
class Homes:
    """Spine homes of a field.

    Attributes
    ----------
    base_xy_mm : (S, 2) undithered home positions.
    home_xy_mm : (P, S, 2) home positions in each pass.
    offset_xy_mm : (P, 2) dither offset of each pass.
    spine_type : (S,) index into ``type_names``.
    type_names : names of the spine types.
    disabled : (S,) bool, spines that stay parked and observe nothing.
    field_mm : side of the square field (of the square holding the field, for other shapes).
    field_shape : the field (``SquareField``, ``CircleField``, ``HullField``); None: the square
        of side field_mm.
    fiducial_xy_mm : (F, 2) undithered fiducials of a homes table (fixed obstacles).
    spine_id : (S,) the homes table's SPINE ids (None for a generated lattice).
    """

    base_xy_mm: np.ndarray
    home_xy_mm: np.ndarray
    offset_xy_mm: np.ndarray
    spine_type: np.ndarray
    type_names: tuple[str, ...]
    disabled: np.ndarray
    field_mm: float
    field_shape: SquareField | CircleField | HullField | None = None
    fiducial_xy_mm: np.ndarray | None = None
    spine_id: np.ndarray | None = None

    @property
    def field(self) -> SquareField | CircleField | HullField:
        """The field's shape: where Poisson targets are drawn."""
        return SquareField(self.field_mm) if self.field_shape is None else self.field_shape

    def fiducials_in_pass(self, pass_index0: int) -> np.ndarray:
        """(F, 2) fiducials in pass ``pass_index0`` (0-based): they move with the homes."""
        if self.fiducial_xy_mm is None:
            return np.zeros((0, 2))
        return self.fiducial_xy_mm + self.offset_xy_mm[pass_index0]

    @property
    def n_spines(self) -> int:
        return self.base_xy_mm.shape[0]

    @property
    def n_passes(self) -> int:
        return self.home_xy_mm.shape[0]


def _lattice(pitch_mm: float, field_mm: float) -> tuple[np.ndarray, np.ndarray]:
    """Hexagonal lattice points inside the centred square.

    Returns xy (S, 2) and colour (S, 2): column 0 the three-colouring (q - r) mod 3 of the
    triangular lattice (no two neighbours share a colour), column 1 the stripe index q mod 3
    (lines of neighbouring points along a2, three pitches apart along a1).
    """
    half = 0.5 * field_mm
    row_mm = pitch_mm * np.sqrt(3.0) / 2.0
    r_max = int(np.floor(half / row_mm + 1e-9))
    xy, colour = [], []
    for r in range(-r_max, r_max + 1):
        shift = 0.5 * r * pitch_mm
        q = np.arange(
            np.ceil((-half - shift) / pitch_mm - 1e-9),
            np.floor((half - shift) / pitch_mm + 1e-9) + 1,
        ).astype(np.int64)
        x = q * pitch_mm + shift
        xy.append(np.column_stack([x, np.full_like(x, r * row_mm, dtype=float)]))
        colour.append(np.column_stack([np.mod(q - r, 3), np.mod(q, 3)]))
    return np.concatenate(xy), np.concatenate(colour)


def _lattice_in(pitch_mm: float, shape, centre: str) -> tuple[np.ndarray, np.ndarray]:
    """Hexagonal lattice points inside ``shape`` (as ``_lattice``: xy, colour, row by row), with
    a spine at the centre or (``centre == "triangle"``) the centroid of three spines there."""
    half = 0.5 * shape.side_mm
    row_mm = pitch_mm * np.sqrt(3.0) / 2.0
    cx, cy = (0.0, 0.0) if centre == "spine" else (0.5 * pitch_mm, pitch_mm / (2 * np.sqrt(3.0)))
    r_max = int(np.ceil(half / row_mm)) + 1
    xy, colour = [], []
    for r in range(-r_max, r_max + 1):
        shift = 0.5 * r * pitch_mm - cx
        q = np.arange(np.floor((-half - shift) / pitch_mm) - 1,
                      np.ceil((half - shift) / pitch_mm) + 2).astype(np.int64)  # fmt: skip
        pts = np.column_stack([q * pitch_mm + shift, np.full(q.size, r * row_mm - cy)])
        keep = shape.contains(pts)
        xy.append(pts[keep])
        colour.append(np.column_stack([np.mod(q - r, 3), np.mod(q, 3)])[keep])
    return np.concatenate(xy), np.concatenate(colour)


def dither_offsets_mm(
    scheme: str, passes: int, pitch_mm: float, rng: np.random.Generator | None = None
) -> np.ndarray:
    """Offsets (P, 2) in mm of the homes in each pass, for the given dither scheme."""
    a = np.array([[pitch_mm, 0.0], [0.5 * pitch_mm, pitch_mm * np.sqrt(3.0) / 2.0]])
    k = np.arange(passes)[:, None]
    if scheme == "none":
        uv = np.zeros((passes, 2))
    elif scheme == "r2":
        uv = np.mod(0.5 + k * _R2_ALPHA[None, :], 1.0) - 0.5
    elif scheme == "random":
        if rng is None:
            raise ValueError("random dither needs a generator")
        uv = rng.uniform(-0.5, 0.5, size=(passes, 2))
        uv[0] = 0.0
    else:
        raise InputError(f"unknown dither scheme {scheme!r}")
    return uv @ a


def build_homes(
    pos: Positioner,
    field_deg: float,
    passes: int,
    rng: np.random.Generator,
    disabled: np.ndarray | list[int] | None = None,
) -> Homes:
    """The homes of ``pos`` for ``passes`` passes: its lattice laid on its field shape (a square
    of side ``field_deg`` degrees, a circle, the lattice's hull), or its homes table (whose field
    shape bounds only the targets).

    ``disabled`` adds to the positioner's own list of disabled spines.
    """
    if not (np.isfinite(field_deg) and field_deg > 0):
        raise ParameterError("field_deg", f"must be a positive number, got {field_deg}")
    if not (isinstance(passes, int | np.integer) and 1 <= passes <= 100):
        raise ParameterError("passes", f"must be an integer from 1 to 100, got {passes}")
    fiducials = spine_id = None
    if pos.homes is not None:
        if not pos.homes_data:
            raise InputError(f"positioner {pos.name!r}: its homes table was not read "
                             "(load the design with load_positioner)")  # fmt: skip
        table = read_homes_table(pos.homes_data, pos.homes_source, pos.type_names)
        xy, types = np.array(table.xy_mm), np.array(table.spine_type)
        fiducials, spine_id = np.array(table.fiducial_xy_mm), table.spine_id
        shape = field_shape_of(pos, field_deg, xy)
        table_disabled = table.disabled
    else:
        table_disabled = None
        if pos.field_shape == "circle" or pos.lattice_centre != "spine":
            shape = field_shape_of(pos, field_deg) if pos.field_shape == "circle" else None
            shape = shape or SquareField(pos.field_mm(field_deg))
            xy, colour = _lattice_in(pos.pitch_mm, shape, pos.lattice_centre)
        else:  # the square about a spine: the lattice of before, point for point
            xy, colour = _lattice(pos.pitch_mm, pos.field_mm(field_deg))
            shape = SquareField(pos.field_mm(field_deg))
        if xy.shape[0] == 0:
            raise InputError(f"a {field_deg} deg field holds no spine at pitch {pos.pitch_mm} mm")
        if pos.field_shape == "hull":
            shape = HullField.of(xy)
        types = _spine_types(pos, colour, rng)
    n = xy.shape[0]
    field_mm = shape.side_mm
    off = dither_offsets_mm(pos.dither, int(passes), pos.pitch_mm, rng)
    mask = np.zeros(n, dtype=bool) if table_disabled is None else np.array(table_disabled)
    for source in (pos.disabled, [] if disabled is None else disabled):
        idx = np.asarray(list(source), dtype=np.int64)
        if idx.size and (idx.min() < 0 or idx.max() >= n):
            bad = idx[(idx < 0) | (idx >= n)][0]
            raise InputError(f"disabled spine {bad} does not exist (field has {n} spines)")
        mask[idx] = True
    homes = xy[None, :, :] + off[:, None, :]
    return Homes(xy, homes, off, types, pos.type_names, mask, field_mm, shape, fiducials, spine_id)


def _spine_types(pos: Positioner, colour: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    n = colour.shape[0]
    if len(pos.spine_types) == 1:
        return np.zeros(n, dtype=np.int16)
    if pos.type_layout in ("sublattice", "stripes"):
        # 'sublattice': one of the three hexagonal sub-lattices carries the minority type, so each
        # minority spine has six majority neighbours and no two minority spines are adjacent.
        # 'stripes': every third line of spines carries the minority type.
        minority = int(np.argmin([t.weight for t in pos.spine_types]))
        majority = 1 - minority
        col = colour[:, 0] if pos.type_layout == "sublattice" else colour[:, 1]
        return np.where(col == 0, minority, majority).astype(np.int16)
    w = np.array([t.weight for t in pos.spine_types], dtype=float)
    counts = np.floor(n * w / w.sum()).astype(int)
    counts[0] += n - counts.sum()
    types = np.repeat(np.arange(len(w)), counts).astype(np.int16)
    return rng.permutation(types)
