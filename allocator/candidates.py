"""Every reachable (pass, spine, target) with its tilt, grouped by fibre for the annealer.

A fibre is one spine in one pass, numbered f = pass * n_spines + spine (pass 0-based inside the
code). Candidates of a fibre are contiguous, ordered by static weight (descending), then tilt, then
TARGETID, so the annealer's "best available target" is the first maximum it meets.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from scipy.spatial import cKDTree

from .catalog import Catalog
from .focal_plane import fiducial_blocked
from .lattice import Homes
from .merit import MeritModel
from .positioner import Positioner
from .workers import map_threads

__all__ = ["Candidates", "build_candidates"]


class Candidates(NamedTuple):
    """Candidates, sorted by fibre; arrays of shape (C,) unless noted."""

    pass_index: np.ndarray  # int16, 0-based
    spine: np.ndarray  # int32
    target: np.ndarray  # int32 row in the catalogue
    tilt: np.ndarray  # float64, distance from home / patrol radius, 0..1
    weight: np.ndarray  # float64 static part of the merit
    fibre_ptr: np.ndarray  # (F + 1,) int64
    n_spines: int
    n_passes: int
    pick_weight: np.ndarray | None = None  # ranks a parked fibre's choices; None: ``weight``

    @property
    def pick(self) -> np.ndarray:
        return self.weight if self.pick_weight is None else self.pick_weight

    @property
    def n(self) -> int:
        return self.target.size

    @property
    def fibre(self) -> np.ndarray:
        return self.pass_index.astype(np.int64) * self.n_spines + self.spine


def build_candidates(
    pos: Positioner, homes: Homes, cat: Catalog, merit: MeritModel, workers: int = 1
) -> Candidates:
    """Find every target within the reach of every enabled spine of a type it may go to, per
    pass: within the patrol radius and, for a theta-phi robot with an inner reach, not nearer
    than ``reach_inner_mm`` to its home; never nearer a fiducial than its exclusion.

    Each (spine type, pass) is searched on its own, on ``workers`` threads; the pieces are
    joined in that order, so the result does not depend on the number of workers."""
    s, p = homes.n_spines, homes.n_passes
    inner = pos.reach_inner_mm
    # pass -> (T,) bool, targets inside a fiducial's exclusion (None: no fiducials)
    blocked = [
        fiducial_blocked(homes.fiducials_in_pass(k), cat.xy_in_pass(k), pos.fiducial_radius_mm)
        for k in range(p)
    ]
    jobs = []
    for t in range(len(homes.type_names)):
        allowed = cat.target_type == t if cat.allowed_types is None else cat.allowed_types[:, t]
        tsel = np.flatnonzero(allowed)
        ssel = np.flatnonzero((homes.spine_type == t) & ~homes.disabled)
        if tsel.size == 0 or ssel.size == 0:
            continue
        trees = {}  # the targets' tree per pass (one for all passes without a tiles file)
        for k in range(p):
            key = 0 if cat.pass_xy_mm is None else k
            if key not in trees:
                trees[key] = cKDTree(cat.xy_in_pass(k)[tsel])
            jobs.append((k, tsel, ssel, trees[key]))

    def search(job):
        k, tsel, ssel, tree_t = job
        tree_s = cKDTree(homes.home_xy_mm[k, ssel])
        hits = tree_s.sparse_distance_matrix(tree_t, pos.patrol_radius_mm, output_type="ndarray")
        if inner > 0:  # the annulus of a theta-phi robot
            hits = hits[hits["v"] >= inner]
        if blocked[k] is not None:
            hits = hits[~blocked[k][tsel[hits["j"]]]]
        return (
            np.full(hits.size, k, np.int16),
            ssel[hits["i"]].astype(np.int32),
            tsel[hits["j"]].astype(np.int32),
            hits["v"] / pos.patrol_radius_mm,
        )

    parts = map_threads(search, jobs, workers)
    if parts:
        pidx, spine, target, tilt = (np.concatenate(x) for x in zip(*parts, strict=True))
    else:
        pidx, spine = np.zeros(0, np.int16), np.zeros(0, np.int32)
        target, tilt = np.zeros(0, np.int32), np.zeros(0)
    tilt = np.minimum(tilt, 1.0)
    weight = merit.static_weight(cat.priority[target], pidx, tilt)
    pick = merit.pick_weight(cat.priority[target], pidx, tilt)
    fibre = pidx.astype(np.int64) * s + spine
    order = np.lexsort((cat.targetid[target], tilt, -weight, fibre))
    pidx, spine, target, tilt, weight, pick = (
        a[order] for a in (pidx, spine, target, tilt, weight, pick)
    )
    counts = np.bincount(fibre[order], minlength=s * p)
    ptr = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
    return Candidates(pidx, spine, target, tilt, weight, ptr, s, p, pick)
