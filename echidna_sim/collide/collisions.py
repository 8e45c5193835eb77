"""Collision check of positioning trajectories: the numba capsule prefilter, then FCL on the real
shapes wherever the prefilter cannot decide.

Pairs.  Fixed neighbour lists from the pivots: two spines can touch only if their pivots are
closer than the sum of their largest tip offsets plus twice the largest part radius (every part
lies within the tip's lateral offset of its pivot's vertical line, scaled by its height).

Sampling.  Between two trajectory samples a spine's points move by at most the chord of its tip
times ``reach / length``, and stray from the chord by at most ``path_slack_mm`` (0 for the fast
model, whose paths are chords; a MuJoCo move is a staircase of steps).  An interval is safe when
the capsule distance at one of its ends exceeds both spines' chord bounds plus their slack;
otherwise FCL measures the real shapes, bisecting the interval (poses on the chord) with the
slack kept whole at every depth, until each piece is proven safe or a contact is found.  A piece
narrower than ``resolution_mm`` that FCL cannot prove clear by the slack counts as a contact
(``unresolved`` among them): discrete sampling stays conservative.  A single sample is checked
by FCL wherever its capsules overlap.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from allocator._jit import njit
from echidna_sim.collide._segment_kernel import segment_distance_xyz
from echidna_sim.collide.shapes import FclSpine, SpineParts, spine_axes

__all__ = ["neighbour_pairs", "CheckResult", "check_trajectories", "capsule_clearance"]


def neighbour_pairs(pivot_xy_mm: np.ndarray, reach_mm: np.ndarray, radius_mm: float) -> np.ndarray:
    """Pairs (i < j) whose spines can meet: pivot distance < reach_i + reach_j + 2 radius."""
    from scipy.spatial import cKDTree

    tree = cKDTree(pivot_xy_mm)
    limit = 2 * float(np.max(reach_mm)) + 2 * radius_mm
    cand = tree.query_pairs(limit, output_type="ndarray")
    if len(cand) == 0:
        return np.zeros((0, 2), int)
    d = np.hypot(*(pivot_xy_mm[cand[:, 0]] - pivot_xy_mm[cand[:, 1]]).T)
    keep = d < reach_mm[cand[:, 0]] + reach_mm[cand[:, 1]] + 2 * radius_mm
    out = np.sort(cand[keep], axis=1)
    return out[np.lexsort((out[:, 1], out[:, 0]))]


@njit
def _capsule_clearance(pivots, axes, z0, z1, radius, pairs, part_pairs, out):
    """out[k, s] = min over part pairs of the capsule distance of pair k at sample s.

    ``pivots`` [N, 3], ``axes`` [S, N, 3] unit axes; part m spans z0[m]..z1[m] on the axis.
    """
    n_s = axes.shape[0]
    for k in range(pairs.shape[0]):
        i, j = pairs[k, 0], pairs[k, 1]
        pix, piy, piz = pivots[i, 0], pivots[i, 1], pivots[i, 2]
        pjx, pjy, pjz = pivots[j, 0], pivots[j, 1], pivots[j, 2]
        for s in range(n_s):
            aix, aiy, aiz = axes[s, i, 0], axes[s, i, 1], axes[s, i, 2]
            ajx, ajy, ajz = axes[s, j, 0], axes[s, j, 1], axes[s, j, 2]
            best = np.inf
            for m in range(part_pairs.shape[0]):
                p, q = part_pairs[m, 0], part_pairs[m, 1]
                lp, lq = z1[p] - z0[p], z1[q] - z0[q]
                d = segment_distance_xyz(
                    pix + aix * z0[p], piy + aiy * z0[p], piz + aiz * z0[p],
                    aix * lp, aiy * lp, aiz * lp,
                    pjx + ajx * z0[q], pjy + ajy * z0[q], pjz + ajz * z0[q],
                    ajx * lq, ajy * lq, ajz * lq,
                )  # fmt: skip
                d -= radius[p] + radius[q]
                if d < best:
                    best = d
            out[k, s] = best


def capsule_clearance(parts, pivots, axes, pairs, part_pairs) -> np.ndarray:
    """Capsule clearance [K, S] (mm, negative: capsules overlap) of ``pairs`` at every sample.

    ``axes`` [S, N, 3] unit spine axes, ``pivots`` [N, 3].
    """
    out = np.empty((len(pairs), axes.shape[0]))
    _capsule_clearance(
        np.ascontiguousarray(pivots, float), np.ascontiguousarray(axes, float),
        parts.z0_mm, parts.z1_mm, parts.radius_mm, np.ascontiguousarray(pairs, np.int64),
        np.ascontiguousarray(part_pairs, np.int64), out,
    )  # fmt: skip
    return out


@dataclass
class CheckResult:
    pairs: np.ndarray  # [K, 2] spine positions (indices into the trajectories' spines)
    min_distance_mm: np.ndarray  # [K] smallest distance: FCL's on the real shapes where it
    # looked, else the capsules' lower bound at the samples; 0 for a contact
    collided: np.ndarray  # [K] bool
    t_first_s: np.ndarray  # [K] time of the first contact (NaN: none)
    sample_first: np.ndarray  # [K] interval index of the first contact (-1: none)
    fcl_calls: int
    prefilter_evaluations: int
    undecided_intervals: int
    unresolved_contacts: int  # contacts counted because FCL could not prove them clear by the
    # path slack at the resolution (a conservative verdict, not a measured overlap)


def check_trajectories(
    t_s: np.ndarray,
    tip_xyz_mm: np.ndarray,
    pivot_xyz_mm: np.ndarray,
    parts: SpineParts,
    path_slack_mm: float = 0.0,
    resolution_mm: float = 1e-3,
    pairs: np.ndarray | None = None,
) -> CheckResult:
    """Check every neighbour pair over every sample interval of the trajectories."""
    n_s, n = tip_xyz_mm.shape[:2]
    axes = spine_axes(pivot_xyz_mm[None], tip_xyz_mm)  # [S, N, 3]
    if n_s == 0 or n == 0:
        raise ValueError("trajectories need at least one sample and one spine")
    offsets = np.hypot(*(tip_xyz_mm[..., :2] - pivot_xyz_mm[None, :, :2]).transpose(2, 0, 1))
    reach = offsets.max(axis=0) * parts.reach_mm / parts.length_mm
    if pairs is None:
        pairs = neighbour_pairs(pivot_xyz_mm[:, :2], reach, float(parts.radius_mm.max()))
    max_tilt = float(np.arcsin(min(offsets.max() / parts.length_mm, 1.0)))
    part_pairs = parts.close_pairs(max_tilt)
    clear = capsule_clearance(parts, pivot_xyz_mm, axes, pairs, part_pairs)  # [K, S]
    # motion bound of each spine over each interval: chord of the tip, scaled to the reach
    chord = np.linalg.norm(np.diff(tip_xyz_mm, axis=0), axis=2) if n_s > 1 else np.zeros((0, n))
    bound = chord * parts.reach_mm / parts.length_mm  # [S-1, N]
    slack = path_slack_mm * (chord > 0)  # a spine at rest does not stray
    k_n = len(pairs)
    min_d = clear.min(axis=1) if n_s else np.full(k_n, np.inf)
    collided = np.zeros(k_n, bool)
    t_first = np.full(k_n, np.nan)
    s_first = np.full(k_n, -1)
    fcl_calls = 0
    undecided = 0
    unresolved = 0
    spines: dict[int, FclSpine] = {}

    def fcl_pair(i, j):
        for spine in (i, j):
            if spine not in spines:
                spines[spine] = FclSpine(parts)
        return spines[i], spines[j]

    if n_s == 1 and k_n:  # one sample: FCL wherever the capsules touch
        for k in np.nonzero(clear[:, 0] <= 0)[0]:
            i, j = pairs[k]
            fa, fb = fcl_pair(i, j)
            fa.pose(pivot_xyz_mm[i], axes[0, i])
            fb.pose(pivot_xyz_mm[j], axes[0, j])
            d, hit = fa.distance(fb, part_pairs)
            fcl_calls += len(part_pairs)
            min_d[k] = 0.0 if hit else d
            if hit:
                collided[k], t_first[k], s_first[k] = True, t_s[0], 0
    if n_s > 1 and k_n:
        pad = bound[:, pairs[:, 0]].T + bound[:, pairs[:, 1]].T  # [K, S-1]
        strays = slack[:, pairs[:, 0]].T + slack[:, pairs[:, 1]].T
        unsafe = clear[:, :-1] - pad - strays <= 0  # interval s -> s+1 not proven safe by its start
        unsafe &= clear[:, 1:] - pad - strays <= 0  # ... nor by its end
        for k in np.nonzero(unsafe.any(axis=1))[0]:
            i, j = pairs[k]
            fa, fb = fcl_pair(i, j)
            intervals = np.nonzero(unsafe[k])[0]
            undecided += len(intervals)
            seen = []
            for s in intervals:
                hit, dmin, t_hit, calls, open_ = _resolve(
                    fa, fb, part_pairs, pivot_xyz_mm[i], pivot_xyz_mm[j],
                    tip_xyz_mm[s, i], tip_xyz_mm[s + 1, i], tip_xyz_mm[s, j], tip_xyz_mm[s + 1, j],
                    t_s[s], t_s[s + 1], pad[k, s], strays[k, s], resolution_mm,
                )  # fmt: skip
                fcl_calls += calls
                seen.append(dmin)
                if hit:
                    collided[k] = True
                    unresolved += open_
                    t_first[k], s_first[k] = t_hit, s
                    break
            # where FCL looked, its real-shape distance replaces the capsule bound
            min_d[k] = 0.0 if collided[k] else min(seen)
    return CheckResult(
        pairs=np.asarray(pairs),
        min_distance_mm=min_d,
        collided=collided,
        t_first_s=t_first,
        sample_first=s_first,
        fcl_calls=fcl_calls,
        prefilter_evaluations=int(clear.size * len(part_pairs)),
        undecided_intervals=undecided,
        unresolved_contacts=unresolved,
    )


def _pose_at(fa, pivot, tip0, tip1, f):
    tip = tip0 + f * (tip1 - tip0)
    axis = spine_axes(pivot, tip)
    fa.pose(pivot, axis)


def _resolve(fa, fb, part_pairs, pa, pb, a0, a1, b0, b1, t0, t1, pad, slack, resolution):
    """FCL over one interval, bisecting: each piece is safe when the real-shape distance at one
    end exceeds the chord bound of the piece plus the whole path slack.

    Returns (hit, smallest distance seen, time of first contact, FCL calls, unresolved): a piece
    whose chord bound is under ``resolution`` and that is still not proven safe is a contact,
    ``unresolved`` unless FCL saw the shapes overlap.
    """
    calls = 0
    best = np.inf
    stack = [(0.0, 1.0)]
    cache: dict[float, float] = {}

    def dist(f):
        nonlocal calls
        if f not in cache:
            _pose_at(fa, pa, a0, a1, f)
            _pose_at(fb, pb, b0, b1, f)
            d, hit = fa.distance(fb, part_pairs)
            calls += len(part_pairs)
            cache[f] = -1.0 if hit else d
        return cache[f]

    while stack:
        lo, hi = stack.pop()  # depth-first from the interval's start: the first contact first
        chord = pad * (hi - lo)
        d_lo, d_hi = dist(lo), dist(hi)
        best = min(best, max(d_lo, 0.0), max(d_hi, 0.0))
        if d_lo < 0:
            return True, 0.0, t0 + lo * (t1 - t0), calls, 0
        if d_lo - chord - slack > 0 or d_hi - chord - slack > 0:
            continue
        if chord <= resolution:
            if d_hi < 0:
                return True, 0.0, t0 + hi * (t1 - t0), calls, 0
            return True, 0.0, t0 + lo * (t1 - t0), calls, 1  # not provably clear: conservative
        mid = 0.5 * (lo + hi)
        stack.append((mid, hi))
        stack.append((lo, mid))
    return False, float(best), np.nan, calls, 0
