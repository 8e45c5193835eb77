"""Array helpers the allocator's hot paths share.

``numpy.unique`` on millions of int64 keys is a hundred times slower than a sort in numpy 2.4
(5.7 s against 0.08 s for 3.9 M keys on this project's machine), so large key sets go through
these sort-based equivalents, which return the same arrays.
"""

from __future__ import annotations

import numpy as np

__all__ = ["unique_sorted", "unique_inverse"]


def unique_sorted(keys: np.ndarray) -> np.ndarray:
    """``np.unique(keys)``: the distinct values, ascending."""
    k = np.sort(np.asarray(keys), kind="stable")
    if k.size == 0:
        return k
    keep = np.empty(k.size, bool)
    keep[0] = True
    np.not_equal(k[1:], k[:-1], out=keep[1:])
    return k[keep]


def unique_inverse(keys: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``np.unique(keys, return_inverse=True)``."""
    keys = np.asarray(keys)
    order = np.argsort(keys, kind="stable")
    k = keys[order]
    if k.size == 0:
        return k, np.zeros(0, np.int64)
    new = np.empty(k.size, bool)
    new[0] = True
    np.not_equal(k[1:], k[:-1], out=new[1:])
    rank = np.cumsum(new) - 1
    inverse = np.empty(keys.size, np.int64)
    inverse[order] = rank
    return k[new], inverse
