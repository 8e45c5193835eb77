"""The conflict index: pairs of choices that may not coexist in one pass, as CSR arrays.

Nodes are the candidates 0..C-1 and one parked pseudo-node C + f per fibre f (the spine left at
home in that pass). The paper's exclusions (section 4): (a) a target observed NUMOBS times is
checked by the annealer from its counts; (b) two targets closer than the minimum separation in one
pass (including one target taken twice) and (c) spine/target choices whose envelopes conflict
(tilting spines only) are pairs here. For tilting spines a parked or disabled spine is an obstacle:
its pseudo-node conflicts with the candidates whose envelopes reach its home segment.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from scipy.spatial import cKDTree

from ._conflict_kernels import exclusion_pairs
from ._envelope_kernels import envelope_conflict_pairs
from .arrays import unique_sorted
from .candidates import Candidates
from .catalog import Catalog
from .envelopes import EnvelopeModel, candidate_regions, enclosing_discs, parked_regions
from .errors import InputError
from .lattice import Homes
from .positioner import Positioner
from .workers import map_threads

__all__ = ["Conflicts", "build_conflicts"]


class Conflicts(NamedTuple):
    """Symmetric adjacency over nodes (C candidates, then F parked pseudo-nodes)."""

    ptr: np.ndarray  # (N + 1,) int64
    idx: np.ndarray  # (2 * pairs,) int32
    a: np.ndarray  # (pairs,) int64, a < b, unique
    b: np.ndarray
    n_exclusion: int  # pairs from (b), before merging
    n_envelope: int  # pairs from (c), before merging
    envelope: EnvelopeModel | None
    min_separation_mm: float

    @property
    def n_nodes(self) -> int:
        return self.ptr.size - 1


def build_conflicts(
    pos: Positioner,
    homes: Homes,
    cat: Catalog,
    cands: Candidates,
    min_separation_mm: float,
    error_fraction: float,
    workers: int = 1,
) -> Conflicts:
    """Build exclusion (b) and, for tilting spines, envelope (c) conflicts.

    ``workers`` threads share the envelope test (its kernel releases the GIL); the pairs are
    merged and sorted, so the result does not depend on their number."""
    s, p, c = homes.n_spines, homes.n_passes, cands.n
    n_nodes = c + s * p
    ea, eb = _exclusion(cat, cands, min_separation_mm)
    envelope = None
    va = vb = np.zeros(0, np.int64)
    if pos.is_spine and c:
        va, vb, envelope = _envelope(
            pos, homes, cat, cands, min_separation_mm, error_fraction, workers
        )
    a = np.concatenate([ea, va])
    b = np.concatenate([eb, vb])
    key = unique_sorted(a * n_nodes + b)
    a, b = key // n_nodes, key % n_nodes
    ptr, idx = _symmetric_csr(a, b, n_nodes)
    return Conflicts(ptr, idx, a, b, ea.size, va.size, envelope, min_separation_mm)


def _exclusion(cat: Catalog, cands: Candidates, min_sep: float):
    """(b): candidates in one pass, on different spines, whose targets are closer than min_sep."""
    t = cat.n_targets
    key = cands.pass_index.astype(np.int64) * t + cands.target
    order = np.argsort(key, kind="stable")
    counts = np.bincount(key, minlength=t * cands.n_passes)
    key_ptr = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
    order = order.astype(np.int64)
    if cat.pass_xy_mm is None:  # one set of close pairs serves every pass
        close = _close_pairs(cat.xy_mm, min_sep)
        return exclusion_pairs(key_ptr, order, cands.spine, close, t, cands.n_passes)
    # a tiles file: each pass sees the targets through its own pointing
    parts = []
    for k in range(cands.n_passes):
        close = _close_pairs(cat.xy_in_pass(k), min_sep)
        # the kernel walks every pass; give it this pass's slots only
        ptr_k = key_ptr.copy()
        ptr_k[: k * t + 1] = key_ptr[k * t]
        ptr_k[(k + 1) * t :] = key_ptr[(k + 1) * t]
        parts.append(exclusion_pairs(ptr_k, order, cands.spine, close, t, cands.n_passes))
    return tuple(np.concatenate(x) for x in zip(*parts, strict=True))


def _close_pairs(xy_mm: np.ndarray, min_sep: float) -> np.ndarray:
    tree = cKDTree(xy_mm)
    return tree.query_pairs(np.nextafter(min_sep, 0.0), output_type="ndarray").astype(np.int64)


def _envelope(
    pos: Positioner,
    homes: Homes,
    cat: Catalog,
    cands: Candidates,
    min_sep: float,
    e: float,
    workers: int = 1,
):
    home = homes.home_xy_mm[cands.pass_index, cands.spine]
    creg, cbnd = candidate_regions(home, cat.xy_of(cands.pass_index, cands.target), e)
    preg, pbnd = parked_regions(homes.home_xy_mm.reshape(-1, 2))
    regions = np.concatenate([creg, preg])
    bounds = np.concatenate([cbnd, pbnd])
    union = enclosing_discs(bounds[:, 0], bounds[:, 1])
    reach = np.hypot(*(cbnd[:, :, :2] - home[:, None, :]).transpose(2, 0, 1)) + cbnd[:, :, 2]
    offset = max(pos.patrol_radius_mm, float(reach.max()))
    model = EnvelopeModel(e, pos.spine_length_mm, 0.5 * min_sep, pos.body_clearance_mm, offset)
    if model.clearance_mm >= pos.pitch_mm:
        raise InputError(
            f"positioner {pos.name!r}: spine clearance {model.clearance_mm:.3f} mm is not smaller "
            f"than the pitch {pos.pitch_mm} mm: parked neighbours would overlap"
        )
    tree = cKDTree(homes.base_xy_mm)
    pairs = tree.query_pairs(2.0 * offset + model.clearance_mm, output_type="ndarray")
    pairs = pairs.astype(np.int64)
    dh = homes.base_xy_mm[pairs[:, 0]] - homes.base_xy_mm[pairs[:, 1]]

    def chunk(sel):
        return envelope_conflict_pairs(
            regions,
            bounds,
            union,
            cands.fibre_ptr,
            cands.n,
            pairs[sel],
            dh[sel],
            homes.n_spines,
            homes.n_passes,
            model.clearance_mm,
        )

    # contiguous chunks of spine pairs, several per worker so that uneven ones even out
    n_chunks = 1 if workers <= 1 else 4 * workers
    parts = map_threads(chunk, np.array_split(np.arange(pairs.shape[0]), n_chunks), workers)
    a = np.concatenate([x[0] for x in parts])
    b = np.concatenate([x[1] for x in parts])
    return a, b, model


def _symmetric_csr(a: np.ndarray, b: np.ndarray, n_nodes: int):
    src = np.concatenate([a, b])
    dst = np.concatenate([b, a])
    order = np.argsort(src * n_nodes + dst)  # keys are unique: the order is the lexsort's
    counts = np.bincount(src, minlength=n_nodes)
    ptr = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
    return ptr, dst[order].astype(np.int32)
