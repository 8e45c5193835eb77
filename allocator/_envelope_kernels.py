"""Numba kernels of the envelope conflict test (no I/O, no globals).

A tip region is the convex hull of two discs ``(cx, cy, r)``. A spine is the segment from its pivot
(below its home) to its tip, so at height fraction u the horizontal offset between spines i and j is
(1 - u)(H_i - H_j) + u (tip_i - tip_j). Over all u and all tips in the two regions these offsets
fill the convex hull of the point H_i - H_j and the Minkowski difference of the regions, itself the
hull of the four pairwise disc differences. Two envelopes conflict when that hull comes closer to
the origin than the clearance. The distance from the origin to a hull of discs is
``max over unit u of min_k (c_k . u - r_k)``; the maximum of this lower envelope of sinusoids lies
at the peak of one of them or where two cross, so evaluating it at those angles is exact.
"""

import numpy as np

from ._jit import njit


@njit
def hull_of_discs_distance(cx, cy, r, n):
    """Signed distance from the origin to the convex hull of discs 0..n-1 (negative inside)."""
    return _hull_max(cx, cy, r, n, np.inf)


@njit
def _hull_max(cx, cy, r, n, stop):
    """max over the candidate angles of the lower envelope; returns early once it reaches stop."""
    best = -np.inf
    for k in range(n):
        # candidate 1: the peak of sinusoid k
        nk = np.hypot(cx[k], cy[k])
        if nk > 0.0:
            best = max(best, _lower_envelope(cx, cy, r, n, cx[k] / nk, cy[k] / nk))
            if best >= stop:
                return best
        for m in range(k + 1, n):
            # candidates 2 and 3: the two unit vectors u where sinusoids k and m cross,
            # (c_k - c_m) . u = r_k - r_m, found without trigonometry
            wx, wy = cx[k] - cx[m], cy[k] - cy[m]
            w = np.hypot(wx, wy)
            dr = r[k] - r[m]
            if w > 0.0 and abs(dr) <= w:
                ex, ey = wx / w, wy / w
                along = dr / w
                across = np.sqrt(max(0.0, 1.0 - along * along))
                for sgn in (-1.0, 1.0):
                    ux = ex * along - sgn * ey * across
                    uy = ey * along + sgn * ex * across
                    best = max(best, _lower_envelope(cx, cy, r, n, ux, uy))
                    if best >= stop:
                        return best
    if best == -np.inf:
        # every disc centred on the origin
        best = -r[:n].max()
    return best


@njit
def _lower_envelope(cx, cy, r, n, ux, uy):
    g = np.inf
    for k in range(n):
        g = min(g, cx[k] * ux + cy[k] * uy - r[k])
    return g


@njit
def _segment_closest_to_origin(ax, ay, bx, by):
    dx, dy = bx - ax, by - ay
    dd = dx * dx + dy * dy
    s = 0.0 if dd == 0.0 else min(1.0, max(0.0, -(ax * dx + ay * dy) / dd))
    return ax + s * dx, ay + s * dy


@njit
def regions_conflict(regions, bounds, a, b, ph, dhx, dhy, clearance, buf_x, buf_y, buf_r):
    """True when the phase-``ph`` envelopes of nodes ``a`` and ``b`` conflict.

    ``regions`` (N, 2, 2, 3) and ``bounds`` (N, 2, 3) as in ``envelope_conflict_pairs``;
    ``dhx, dhy`` is pivot_a - pivot_b (horizontal), ``clearance`` the distance that must be kept.
    Indexing the big arrays directly (no slices) keeps this inner test free of array views.
    """
    # prefilter: the regions lie in their bounding discs, so the hull lies in the segment
    # [dh, centre difference] swept by a disc of the summed bounding radii
    px, py = _segment_closest_to_origin(
        dhx, dhy, bounds[a, ph, 0] - bounds[b, ph, 0], bounds[a, ph, 1] - bounds[b, ph, 1]
    )
    lo = np.hypot(px, py)
    if lo - (bounds[a, ph, 2] + bounds[b, ph, 2]) >= clearance:
        return False
    return _exact_conflict(regions, a, b, ph, dhx, dhy, clearance, px, py, lo, buf_x, buf_y, buf_r)


@njit
def _exact_conflict(regions, a, b, ph, dhx, dhy, clearance, px, py, lo, buf_x, buf_y, buf_r):
    """The exact test once the prefilter has passed; (px, py) is the prefilter's closest point
    and ``lo`` its distance from the origin."""
    n = 0
    for k in range(2):
        for m in range(2):
            buf_x[n] = regions[a, ph, k, 0] - regions[b, ph, m, 0]
            buf_y[n] = regions[a, ph, k, 1] - regions[b, ph, m, 1]
            buf_r[n] = regions[a, ph, k, 2] + regions[b, ph, m, 2]
            n += 1
    if buf_x[0] != dhx or buf_y[0] != dhy or buf_r[0] != 0.0:
        buf_x[n], buf_y[n], buf_r[n] = dhx, dhy, 0.0  # in phase 1 it is disc 0 already
        n += 1
    for k in range(n):
        # the hull holds each disc, so a disc nearer than the clearance settles a conflict
        if np.hypot(buf_x[k], buf_y[k]) - buf_r[k] < clearance:
            return True
    if lo > 0.0:
        # a likely separating direction first: towards the prefilter's closest point
        if _lower_envelope(buf_x, buf_y, buf_r, n, px / lo, py / lo) >= clearance:
            return False
    return _hull_max(buf_x, buf_y, buf_r, n, clearance) < clearance


@njit
def envelope_conflict_pairs(
    regions, bounds, union, fibre_ptr, n_cand, spine_pairs, pair_dh, n_spines, n_passes, clearance
):
    """All conflicting node pairs between neighbouring spines, phase by phase.

    Nodes are candidates ``0..n_cand-1`` (grouped by fibre f = pass * n_spines + spine through
    ``fibre_ptr``) and parked pseudo-nodes ``n_cand + f``. ``regions`` (N, 2 phases, 2 discs, 3),
    ``bounds`` (N, 2 phases, 3), ``union`` (N, 3) a disc holding both phases' bounding discs (one
    prefilter rules out both phases of most pairs). Returns arrays (a, b) with a < b.
    """
    cap = 1 << 20
    out_a = np.empty(cap, dtype=np.int64)
    out_b = np.empty(cap, dtype=np.int64)
    n_out = 0
    bx = np.empty(5)
    by = np.empty(5)
    br = np.empty(5)
    max_nodes = 1
    for f in range(fibre_ptr.size - 1):
        max_nodes = max(max_nodes, fibre_ptr[f + 1] - fibre_ptr[f] + 1)
    nodes_i = np.empty(max_nodes, dtype=np.int64)
    nodes_j = np.empty(max_nodes, dtype=np.int64)
    for p in range(n_passes):
        for q in range(spine_pairs.shape[0]):
            fi = p * n_spines + spine_pairs[q, 0]
            fj = p * n_spines + spine_pairs[q, 1]
            ni = _fibre_nodes(fi, fibre_ptr, n_cand, nodes_i)
            nj = _fibre_nodes(fj, fibre_ptr, n_cand, nodes_j)
            dhx, dhy = pair_dh[q, 0], pair_dh[q, 1]
            for x in range(ni):
                a = nodes_i[x]
                for y in range(nj):
                    b = nodes_j[y]
                    if a >= n_cand and b >= n_cand:
                        continue  # two parked spines never collide
                    # both phases at once: a disc holding both phases' bounding discs
                    ux, uy = _segment_closest_to_origin(
                        dhx, dhy, union[a, 0] - union[b, 0], union[a, 1] - union[b, 1]
                    )
                    if np.hypot(ux, uy) - (union[a, 2] + union[b, 2]) >= clearance:
                        continue
                    hit = False
                    for ph in range(2):
                        # the prefilter of ``regions_conflict``, inline: a call per pair costs
                        # more than the test (array arguments are reference counted)
                        sx, sy = _segment_closest_to_origin(
                            dhx,
                            dhy,
                            bounds[a, ph, 0] - bounds[b, ph, 0],
                            bounds[a, ph, 1] - bounds[b, ph, 1],
                        )
                        lo = np.hypot(sx, sy)
                        if lo - (bounds[a, ph, 2] + bounds[b, ph, 2]) >= clearance:
                            continue
                        if _exact_conflict(
                            regions, a, b, ph, dhx, dhy, clearance, sx, sy, lo, bx, by, br
                        ):
                            hit = True
                            break
                    if hit:
                        if n_out == out_a.size:
                            out_a = _grow(out_a)
                            out_b = _grow(out_b)
                        out_a[n_out] = min(a, b)
                        out_b[n_out] = max(a, b)
                        n_out += 1
    return out_a[:n_out].copy(), out_b[:n_out].copy()


@njit
def _fibre_nodes(f, fibre_ptr, n_cand, buf):
    n = 0
    for c in range(fibre_ptr[f], fibre_ptr[f + 1]):
        buf[n] = c
        n += 1
    buf[n] = n_cand + f
    return n + 1


@njit
def _grow(arr):
    out = np.empty(2 * arr.size, dtype=arr.dtype)
    out[: arr.size] = arr
    return out
