"""Clamped segment-segment distance in 3-D (numba), vectorised over pairs: the collision prefilter.

The closest points of segments P0 P1 and Q0 Q1 (Ericson, Real-Time Collision Detection, 5.1.9),
with the parallel and degenerate (point) cases handled, so that a sphere is a segment of zero
length.  Distances between capsules are these minus the two radii.
"""

from __future__ import annotations

import numpy as np

from allocator._jit import njit

__all__ = ["segment_distance", "segment_distance_xyz", "segment_distances"]

_EPS = 1e-15


@njit
def segment_distance_xyz(px, py, pz, ux, uy, uz, qx, qy, qz, vx, vy, vz) -> float:
    """Distance between segments p + s u and q + t v (s, t in [0, 1]), from scalars."""
    rx, ry, rz = px - qx, py - qy, pz - qz
    a = ux * ux + uy * uy + uz * uz
    e = vx * vx + vy * vy + vz * vz
    f = vx * rx + vy * ry + vz * rz
    if a <= _EPS and e <= _EPS:
        s, t = 0.0, 0.0
    elif a <= _EPS:
        s = 0.0
        t = min(max(f / e, 0.0), 1.0)
    else:
        c = ux * rx + uy * ry + uz * rz
        if e <= _EPS:
            t = 0.0
            s = min(max(-c / a, 0.0), 1.0)
        else:
            b = ux * vx + uy * vy + uz * vz
            denom = a * e - b * b
            s = min(max((b * f - c * e) / denom, 0.0), 1.0) if denom > _EPS * a * e else 0.0
            t = (b * s + f) / e
            if t < 0.0:
                t = 0.0
                s = min(max(-c / a, 0.0), 1.0)
            elif t > 1.0:
                t = 1.0
                s = min(max((b - c) / a, 0.0), 1.0)
    dx = rx + ux * s - vx * t
    dy = ry + uy * s - vy * t
    dz = rz + uz * s - vz * t
    return np.sqrt(dx * dx + dy * dy + dz * dz)


@njit
def segment_distance(p0, p1, q0, q1) -> float:
    """Distance between segments p0-p1 and q0-q1 (3-vectors)."""
    return segment_distance_xyz(
        p0[0], p0[1], p0[2], p1[0] - p0[0], p1[1] - p0[1], p1[2] - p0[2],
        q0[0], q0[1], q0[2], q1[0] - q0[0], q1[1] - q0[1], q1[2] - q0[2],
    )  # fmt: skip


@njit
def segment_distances(p0, p1, q0, q1) -> np.ndarray:
    """Distances of K segment pairs; arrays [K, 3]."""
    k = p0.shape[0]
    out = np.empty(k)
    for i in range(k):
        out[i] = segment_distance(p0[i], p1[i], q0[i], q1[i])
    return out
