"""Numba kernel of exclusion (b): pairs of candidates whose targets are too close in one pass."""

import numpy as np

from ._jit import njit


@njit
def exclusion_pairs(key_ptr, key_cands, cand_spine, close_pairs, n_targets, n_passes):
    """Candidate pairs (a < b) on different spines, same pass, same or close targets.

    ``key_cands[key_ptr[k]:key_ptr[k + 1]]`` are the candidates of key k = pass * T + target;
    ``close_pairs`` (M, 2) are target pairs closer than the minimum separation.
    """
    total = 0
    for p in range(n_passes):
        for t in range(n_targets):
            n = key_ptr[p * n_targets + t + 1] - key_ptr[p * n_targets + t]
            total += n * (n - 1) // 2
        for q in range(close_pairs.shape[0]):
            k1 = p * n_targets + close_pairs[q, 0]
            k2 = p * n_targets + close_pairs[q, 1]
            total += (key_ptr[k1 + 1] - key_ptr[k1]) * (key_ptr[k2 + 1] - key_ptr[k2])
    out_a = np.empty(total, dtype=np.int64)
    out_b = np.empty(total, dtype=np.int64)
    n_out = 0
    for p in range(n_passes):
        for t in range(n_targets):
            k = p * n_targets + t
            for x in range(key_ptr[k], key_ptr[k + 1]):
                for y in range(x + 1, key_ptr[k + 1]):
                    a, b = key_cands[x], key_cands[y]
                    out_a[n_out], out_b[n_out] = min(a, b), max(a, b)
                    n_out += 1
        for q in range(close_pairs.shape[0]):
            k1 = p * n_targets + close_pairs[q, 0]
            k2 = p * n_targets + close_pairs[q, 1]
            for x in range(key_ptr[k1], key_ptr[k1 + 1]):
                for y in range(key_ptr[k2], key_ptr[k2 + 1]):
                    a, b = key_cands[x], key_cands[y]
                    if cand_spine[a] != cand_spine[b]:
                        out_a[n_out], out_b[n_out] = min(a, b), max(a, b)
                        n_out += 1
    return out_a[:n_out].copy(), out_b[:n_out].copy()


@njit
def adjacent(n, m, conf_ptr, conf_idx):
    """Whether nodes n and m conflict, in the conflicts' CSR (each row's neighbours are sorted:
    ``conflicts._symmetric_csr``), by binary search."""
    lo, hi = conf_ptr[n], conf_ptr[n + 1]
    while lo < hi:
        mid = (lo + hi) // 2
        v = conf_idx[mid]
        if v == m:
            return True
        if v < m:
            lo = mid + 1
        else:
            hi = mid
    return False
