import re

import numpy as np
import pytest

from allocator import AllocationConfig, AnnealSettings, run_allocation


def segment_distance(p1, q1, p2, q2):
    """Closest distance between 3-D segments [p1, q1] and [p2, q2], vectorised over rows.

    Independent reference (Ericson, Real-Time Collision Detection, 5.1.9), clamped properly.
    """
    d1, d2, r = q1 - p1, q2 - p2, p1 - p2
    a = np.einsum("ij,ij->i", d1, d1)
    e = np.einsum("ij,ij->i", d2, d2)
    f = np.einsum("ij,ij->i", d2, r)
    c = np.einsum("ij,ij->i", d1, r)
    b = np.einsum("ij,ij->i", d1, d2)
    denom = a * e - b * b
    s = np.where(
        denom > 1e-18, np.clip((b * f - c * e) / np.where(denom > 1e-18, denom, 1), 0, 1), 0.0
    )
    t = (b * s + f) / e
    s = np.where(t < 0, np.clip(-c / a, 0, 1), np.where(t > 1, np.clip((b - c) / a, 0, 1), s))
    t = np.clip(t, 0, 1)
    c1 = p1 + d1 * s[:, None]
    c2 = p2 + d2 * t[:, None]
    return np.linalg.norm(c1 - c2, axis=1)


@pytest.fixture(scope="session")
def small_run():
    """A small DESI Echidna Poisson allocation shared by several tests."""
    cfg = AllocationConfig(
        geometry="desi-echidna",
        catalog="poisson",
        field_deg=0.35,
        passes=3,
        seed=7,
        anneal=AnnealSettings(trials_per_sp=2e4),
    )
    return run_allocation(cfg)


def stage_lines(text: str) -> dict:
    """``run``'s ``stage NAME: STATE`` lines -> {NAME: STATE} (the last line of each stage)."""
    return dict(re.findall(r"^stage (\S+): (.*)$", text, re.M))
