"""The 3-D move envelopes of tilting spines (paper section 2 and Figure 1b).

Golf positioning with a maximum error e of the requested move: every request is shortened so that
the target T lies on the edge of the error circle, whose centre is on the line from the current
position to T. From a start at distance d from T the request is d / (1 + e) long and the landing
disc has radius e d / (1 + e) with T on its boundary.

Phase 1 (move 1, from the home H): the tip lands in D1 = disc(R1, rho1), R1 = H + (T - H)/(1 + e),
rho1 = e d / (1 + e). Bounding any partial move by the same error law (at fraction f of the move the
tip is within e f |R - A| of A + f (R - A)), the tip sweeps hull(H, D1).

Phase 2 (moves 2, 3, ...): move 2 starts anywhere in D1. Its landing disc passes through T with a
diameter 2 e |A1 - T| / (1 + e) along T -> A1; since |A1 - T| <= 2 rho1 cos(phi) for a start at
angle phi off the axis, the union of landing discs is the cardioid r(psi) <= k (1 + cos psi) about
T, k = 2 e rho1 / (1 + e). Later moves land within 4 e k / (1 + e) of T. Both lie in the disc Dg of
centre T + a k (H - T)/d and radius b k, with (a, b) the smallest such disc (``cardioid_cover``).
The tip then sweeps hull(D1, Dg). Positions never pass T by more than the sliver of Dg.

All spines make move 1 together, then move 2 together, and so on; envelopes of the same phase may
not overlap between spines. A parked (unallocated or disabled) spine is the segment from its pivot
to its home in both phases. The spine is a segment from its pivot (directly below its home, at
depth L) to its tip on the focal plane; its radius is half the minimum target separation, so that
two tips at final positions conflict exactly at the exclusion distance.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

__all__ = [
    "EnvelopeModel",
    "cardioid_cover",
    "candidate_regions",
    "parked_regions",
    "enclosing_discs",
    "envelopes_conflict",
]


@lru_cache(maxsize=64)
def cardioid_cover(error_fraction: float) -> tuple[float, float]:
    """(a, b): disc of centre T + a k toward H and radius b k holding every phase-2 landing.

    The cardioid r = k (1 + cos psi) and the disc of radius 4 e k / (1 + e) about T are sampled
    finely; the centre offset is optimised by golden section. A relative margin of 1e-6 covers the
    sampling.
    """
    e = float(error_fraction)
    psi = np.linspace(-np.pi, np.pi, 40001)
    rad = 1.0 + np.cos(psi)
    x, y = rad * np.cos(psi), rad * np.sin(psi)
    later = 4.0 * e / (1.0 + e)

    def radius(a):
        return max(float(np.hypot(x - a, y).max()), a + later)

    lo, hi = 0.0, 2.0
    g = (math.sqrt(5.0) - 1.0) / 2.0
    for _ in range(80):
        m1, m2 = hi - g * (hi - lo), lo + g * (hi - lo)
        if radius(m1) <= radius(m2):
            hi = m2
        else:
            lo = m1
    a = 0.5 * (lo + hi)
    return a, radius(a) * (1.0 + 1e-6) + 1e-9


@dataclass(frozen=True)
class EnvelopeModel:
    """Parameters of the envelope test; every value goes into summary.json."""

    error_fraction: float
    spine_length_mm: float
    spine_radius_mm: float
    body_clearance_mm: float
    max_tip_offset_mm: float

    @property
    def max_tilt_rad(self) -> float:
        return math.atan2(self.max_tip_offset_mm, self.spine_length_mm)

    @property
    def clearance_mm(self) -> float:
        """Distance to keep between spine axes at equal height.

        Two segments whose distance in 3-D is D are at most D / cos(theta_max) apart at some
        common height (theta_max the largest tilt), so testing equal heights against the 3-D
        clearance divided by cos(theta_max) never misses a 3-D contact.
        """
        return (2.0 * self.spine_radius_mm + self.body_clearance_mm) / math.cos(self.max_tilt_rad)

    def to_dict(self) -> dict:
        a, b = cardioid_cover(self.error_fraction)
        return {
            "error_fraction": self.error_fraction,
            "spine_length_mm": self.spine_length_mm,
            "spine_radius_mm": self.spine_radius_mm,
            "body_clearance_mm": self.body_clearance_mm,
            "max_tip_offset_mm": self.max_tip_offset_mm,
            "clearance_at_equal_height_mm": self.clearance_mm,
            "phase2_cover_offset_k": a,
            "phase2_cover_radius_k": b,
            "phases": ["hull(home, D1)", "hull(D1, Dg)"],
        }


def candidate_regions(home_xy_mm: np.ndarray, target_xy_mm: np.ndarray, e: float):
    """Tip regions of candidates in both phases.

    Parameters
    ----------
    home_xy_mm, target_xy_mm : (N, 2)
    e : maximum error fraction of a requested move.

    Returns
    -------
    regions : (N, 2, 2, 3) for each phase two discs (x_mm, y_mm, r_mm) whose hull is the region.
    bounds : (N, 2, 3) a disc holding each phase's region.
    """
    h = np.asarray(home_xy_mm, dtype=float)
    t = np.asarray(target_xy_mm, dtype=float)
    v = t - h
    d = np.hypot(v[:, 0], v[:, 1])
    r1 = h + v / (1.0 + e)
    rho1 = e * d / (1.0 + e)
    k = 2.0 * e * rho1 / (1.0 + e)
    a, b = cardioid_cover(e)
    g = t - a * k[:, None] * v / np.where(d > 0, d, 1.0)[:, None]
    rho_g = b * k
    n = h.shape[0]
    regions = np.empty((n, 2, 2, 3))
    regions[:, 0, 0, :2], regions[:, 0, 0, 2] = h, 0.0
    regions[:, 0, 1, :2], regions[:, 0, 1, 2] = r1, rho1
    regions[:, 1, 0, :2], regions[:, 1, 0, 2] = r1, rho1
    regions[:, 1, 1, :2], regions[:, 1, 1, 2] = g, rho_g
    return regions, _bounding_discs(regions)


def parked_regions(home_xy_mm: np.ndarray):
    """Regions of parked spines: the home point in both phases."""
    h = np.asarray(home_xy_mm, dtype=float)
    regions = np.zeros((h.shape[0], 2, 2, 3))
    regions[:, :, :, :2] = h[:, None, None, :]
    return regions, _bounding_discs(regions)


def _bounding_discs(regions: np.ndarray) -> np.ndarray:
    """Smallest disc holding two discs, per region (exact for two discs)."""
    return enclosing_discs(regions[..., 0, :], regions[..., 1, :])


def enclosing_discs(d0: np.ndarray, d1: np.ndarray) -> np.ndarray:
    """(..., 3) the smallest disc holding discs ``d0`` and ``d1`` (each (..., 3): x, y, r), with
    a relative margin of 1e-12 against rounding."""
    c0, r0 = d0[..., :2], d0[..., 2]
    c1, r1 = d1[..., :2], d1[..., 2]
    sep = np.linalg.norm(c1 - c0, axis=-1)
    out = np.empty(d0.shape[:-1] + (3,))
    big = np.maximum(r0, r1)
    contains = sep + np.minimum(r0, r1) <= big
    rad = np.where(contains, big, 0.5 * (sep + r0 + r1))
    # centre: from c0 move toward c1 by (rad - r0)
    frac = np.where(sep > 0, (rad - r0) / np.where(sep > 0, sep, 1.0), 0.0)
    centre = c0 + frac[..., None] * (c1 - c0)
    centre = np.where(contains[..., None], np.where((r0 >= r1)[..., None], c0, c1), centre)
    out[..., :2], out[..., 2] = centre, rad * (1.0 + 1e-12) + 1e-12
    return out


def envelopes_conflict(
    home_a, target_a, home_b, target_b, error_fraction: float, clearance_mm: float
) -> bool:
    """Whether two spines' envelopes conflict in either phase (None as target: parked).

    ``home_*`` are the pivots' (x, y) in mm; ``clearance_mm`` is the equal-height clearance
    (``EnvelopeModel.clearance_mm``). A convenience over the kernel for checks and studies.
    """
    from ._envelope_kernels import regions_conflict

    regs, bnds = [], []
    for home, target in ((home_a, target_a), (home_b, target_b)):
        h = np.asarray(home, float).reshape(1, 2)
        if target is None:
            reg, bnd = parked_regions(h)
        else:
            reg, bnd = candidate_regions(h, np.asarray(target, float).reshape(1, 2), error_fraction)
        regs.append(reg)
        bnds.append(bnd)
    regions = np.concatenate(regs)
    bounds = np.concatenate(bnds)
    dh = np.asarray(home_a, float) - np.asarray(home_b, float)
    buf = [np.empty(5) for _ in range(3)]
    return any(
        regions_conflict(regions, bounds, 0, 1, ph, dh[0], dh[1], clearance_mm, *buf)
        for ph in range(2)
    )
