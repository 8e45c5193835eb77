"""Clamped segment-segment distance in 3-D (numba), vectorised over pairs: the collision prefilter.

The closest points of segments P0 P1 and Q0 Q1 (Ericson, Real-Time Collision Detection, 5.1.9),
with the parallel and degenerate (point) cases handled, so that a sphere is a segment of zero
length.  Distances between capsules are these minus the two radii.
"""

from __future__ import annotations

import numpy as np

from allocator._jit import njit

__all__ = ["segment_distance", "segment_distances"]

_EPS = 1e-15


@njit
def segment_distance(p0, p1, q0, q1) -> float:
    """Distance between segments p0-p1 and q0-q1 (3-vectors)."""
    d1 = p1 - p0
    d2 = q1 - q0
    r = p0 - q0
    a = d1[0] * d1[0] + d1[1] * d1[1] + d1[2] * d1[2]
    e = d2[0] * d2[0] + d2[1] * d2[1] + d2[2] * d2[2]
    f = d2[0] * r[0] + d2[1] * r[1] + d2[2] * r[2]
    if a <= _EPS and e <= _EPS:
        s, t = 0.0, 0.0
    elif a <= _EPS:
        s = 0.0
        t = min(max(f / e, 0.0), 1.0)
    else:
        c = d1[0] * r[0] + d1[1] * r[1] + d1[2] * r[2]
        if e <= _EPS:
            t = 0.0
            s = min(max(-c / a, 0.0), 1.0)
        else:
            b = d1[0] * d2[0] + d1[1] * d2[1] + d1[2] * d2[2]
            denom = a * e - b * b
            s = min(max((b * f - c * e) / denom, 0.0), 1.0) if denom > _EPS * a * e else 0.0
            t = (b * s + f) / e
            if t < 0.0:
                t = 0.0
                s = min(max(-c / a, 0.0), 1.0)
            elif t > 1.0:
                t = 1.0
                s = min(max((b - c) / a, 0.0), 1.0)
    dx = p0[0] + d1[0] * s - q0[0] - d2[0] * t
    dy = p0[1] + d1[1] * s - q0[1] - d2[1] * t
    dz = p0[2] + d1[2] * s - q0[2] - d2[2] * t
    return np.sqrt(dx * dx + dy * dy + dz * dz)


@njit
def segment_distances(p0, p1, q0, q1) -> np.ndarray:
    """Distances of K segment pairs; arrays [K, 3]."""
    k = p0.shape[0]
    out = np.empty(k)
    for i in range(k):
        out[i] = segment_distance(p0[i], p1[i], q0[i], q1[i])
    return out
