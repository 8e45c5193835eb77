"""Numba kernel of the Lagrangian bound's blocks (no I/O, no globals).

A block is the fibres of a few neighbouring spines in one pass (at most ``MAX_BLOCK``). Each fibre
takes one of its options (its live candidates, then its parked node when it may park) so that no
two chosen nodes of the block conflict; the block's value is the best sum of option values
(a parked node is worth 0). ``best_blocks`` solves every block exactly by enumeration with the
compatibility of option pairs precomputed by ``block_compatibility``.
"""

import numpy as np
from numba import prange

from ._conflict_kernels import adjacent
from ._jit import njit, njit_parallel

MAX_BLOCK = 3


@njit
def block_compatibility(block_ptr, opt_node, pair_ptr, conf_ptr, conf_idx):
    """(P,) bool: for every block, every pair of its fibres (i < j) and every option pair, True
    when the two nodes do not conflict; laid out per block from ``pair_ptr``.

    ``block_ptr`` (B + 1, MAX_BLOCK + 1): ``opt_node[block_ptr[b, i]:block_ptr[b, i + 1]]`` are
    the option nodes of the block's i-th fibre (fibres with no options end the block).
    """
    out = np.ones(pair_ptr[-1], dtype=np.bool_)
    for b in range(block_ptr.shape[0]):
        k = pair_ptr[b]
        for i in range(MAX_BLOCK):
            for j in range(i + 1, MAX_BLOCK):
                for x in range(block_ptr[b, i], block_ptr[b, i + 1]):
                    for y in range(block_ptr[b, j], block_ptr[b, j + 1]):
                        out[k] = not adjacent(opt_node[x], opt_node[y], conf_ptr, conf_idx)
                        k += 1
    return out


@njit_parallel
def best_blocks(block_ptr, opt_value, pair_ptr, compat, choice_out, value_out):
    """Solve every block: ``value_out[b]`` its best value, ``choice_out[b, i]`` the option index
    (into ``opt_value``) each fibre takes. Blocks are independent (``prange``)."""
    for b in prange(block_ptr.shape[0]):
        value_out[b], choice_out[b, 0], choice_out[b, 1], choice_out[b, 2] = _solve(
            b, block_ptr, opt_value, pair_ptr, compat
        )


@njit
def _solve(b, block_ptr, opt_value, pair_ptr, compat):
    s0, e0 = block_ptr[b, 0], block_ptr[b, 1]
    s1, e1 = block_ptr[b, 1], block_ptr[b, 2]
    s2, e2 = block_ptr[b, 2], block_ptr[b, 3]
    n0, n1, n2 = e0 - s0, e1 - s1, e2 - s2
    base = pair_ptr[b]
    off12 = base + n0 * n1  # compat of fibres (0, 2) starts here, then (1, 2)
    off_12 = off12 + n0 * n2
    best = -np.inf
    c0 = c1 = c2 = -1
    for x in range(n0):
        vx = opt_value[s0 + x]
        if n1 == 0:
            if vx > best:
                best, c0 = vx, s0 + x
            continue
        for y in range(n1):
            if not compat[base + x * n1 + y]:
                continue
            vxy = vx + opt_value[s1 + y]
            if n2 == 0:
                if vxy > best:
                    best, c0, c1 = vxy, s0 + x, s1 + y
                continue
            for z in range(n2):
                if compat[off12 + x * n2 + z] and compat[off_12 + y * n2 + z]:
                    v = vxy + opt_value[s2 + z]
                    if v > best:
                        best, c0, c1, c2 = v, s0 + x, s1 + y, s2 + z
    return best, c0, c1, c2
