"""The real spine shapes for collision checks: parts along the spine axis, posed from trajectories.

A spine is the chain of parts of ``spine_model.spine_shape``: the pivot ball (a sphere), the
tube sections and the tip ferrule (cylinders) and the counterweight (a cylinder below the ball),
all on the axis from the pivot through the tip.  The same parts serve twice: as capsules for the
numba prefilter (a capsule contains its cylinder, so capsule distances are lower bounds) and as
FCL spheres and cylinders for the narrow phase, one geometry instance per spine and part.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["SpineParts", "spine_axes", "rotation_z_to", "FclSpine"]


@dataclass(frozen=True)
class SpineParts:
    """Parts along the axis (mm): ``z0 <= z1`` from the pivot, radius, kind and name."""

    names: tuple[str, ...]
    kind: tuple[str, ...]  # "sphere" or "cylinder"
    z0_mm: np.ndarray
    z1_mm: np.ndarray
    radius_mm: np.ndarray
    length_mm: float

    @classmethod
    def from_shape(cls, shape: dict) -> SpineParts:
        """From ``spine_model.spine_shape`` (also stored in ``positioning.json``)."""
        names, kind, z0, z1, r = [], [], [], [], []
        ball = shape["ball"]
        names.append("ball")
        kind.append("sphere")
        z0.append(ball["z_mm"])
        z1.append(ball["z_mm"])
        r.append(ball["radius_mm"])
        parts = [(f"tube_{k + 1}", p) for k, p in enumerate(shape["tube"])]
        parts += [("ferrule", shape["ferrule"]), ("counterweight", shape["counterweight"])]
        for name, p in parts:
            names.append(name)
            kind.append("cylinder")
            z0.append(min(p["z0_mm"], p["z1_mm"]))
            z1.append(max(p["z0_mm"], p["z1_mm"]))
            r.append(p["radius_mm"])
        return cls(
            tuple(names), tuple(kind), np.array(z0), np.array(z1), np.array(r),
            float(shape["length_mm"]),
        )  # fmt: skip

    @property
    def n(self) -> int:
        return len(self.names)

    @property
    def reach_mm(self) -> float:
        """The farthest point of any part from the pivot."""
        ends = np.maximum(np.abs(self.z0_mm), np.abs(self.z1_mm))
        return float(np.max(np.hypot(ends, self.radius_mm)))

    def close_pairs(self, max_tilt_rad: float) -> np.ndarray:
        """Part pairs (p, q) that can come near each other on two spines tilted by at most
        ``max_tilt_rad``: their height ranges, widened by what tilt and radius can shift, meet."""
        grow = self.radius_mm + np.maximum(np.abs(self.z0_mm), np.abs(self.z1_mm)) * (
            1 - np.cos(max_tilt_rad)
        )
        lo, hi = self.z0_mm - grow, self.z1_mm + grow
        p, q = np.meshgrid(np.arange(self.n), np.arange(self.n), indexing="ij")
        meet = (lo[p] <= hi[q]) & (lo[q] <= hi[p])
        return np.stack([p[meet], q[meet]], axis=1)


def spine_axes(pivot_xyz_mm: np.ndarray, tip_xyz_mm: np.ndarray) -> np.ndarray:
    """Unit vectors from pivots to tips, broadcasting over leading axes."""
    v = tip_xyz_mm - pivot_xyz_mm
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def rotation_z_to(u: np.ndarray) -> np.ndarray:
    """The rotation taking +z to the unit vector ``u`` (which points upwards, u_z > 0)."""
    c = u[2]
    v = np.array([-u[1], u[0], 0.0])  # z x u
    vx = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
    return np.eye(3) + vx + vx @ vx / (1.0 + c)


class FclSpine:
    """One spine's parts as FCL objects (its own geometry instances), re-posed on demand."""

    def __init__(self, parts: SpineParts):
        import fcl

        self._fcl = fcl
        self.parts = parts
        self.objects = []
        for kind, z0, z1, r in zip(
            parts.kind, parts.z0_mm, parts.z1_mm, parts.radius_mm, strict=True
        ):
            geom = fcl.Sphere(float(r)) if kind == "sphere" else fcl.Cylinder(float(r), z1 - z0)
            self.objects.append(fcl.CollisionObject(geom, fcl.Transform()))

    def pose(self, pivot_xyz_mm: np.ndarray, axis: np.ndarray, which=None) -> None:
        """Place the parts (all, or the indices ``which``) for a spine at ``pivot``/``axis``."""
        rot = rotation_z_to(axis)
        for k in range(self.parts.n) if which is None else which:
            mid = 0.5 * (self.parts.z0_mm[k] + self.parts.z1_mm[k])
            obj = self.objects[k]
            obj.setRotation(rot)
            obj.setTranslation(pivot_xyz_mm + axis * mid)

    def distance(self, other: FclSpine, pairs) -> tuple[float, bool]:
        """Smallest FCL distance over part ``pairs`` (p of self, q of other), and whether any
        pair intersects (FCL ``collide``; a distance query reports overlap inconsistently)."""
        fcl = self._fcl
        best = np.inf
        hit = False
        for p, q in pairs:
            a, b = self.objects[p], other.objects[q]
            res = fcl.DistanceResult()
            d = fcl.distance(a, b, fcl.DistanceRequest(), res)
            if d <= 1e-9:
                hit |= fcl.collide(a, b, fcl.CollisionRequest(), fcl.CollisionResult()) > 0
                d = min(d, 0.0) if hit else max(d, 0.0)
            best = min(best, d)
        return float(best), bool(hit)
