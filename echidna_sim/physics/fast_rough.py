"""The fast move model at a rough realism level: the fit on MuJoCo's rough physics, and the
spines the fast backend draws from it (``fast_model.FastBackend`` uses them).

At a rough level a spine's step is no longer a log-normal scatter about one design vector: the
seat's threshold makes it depend on the friction the ball meets (a map over the ball), gravity
can all but stall it uphill at a large zenith distance, and a burst of cycles scatters from
cycle to cycle.  So the fit (``fit_rough``) keeps, per fitted MuJoCo spine (``n_spines`` drawn
with the design's spreads, balance and seat):

* ``step_vectors_um`` [M, 2, D]: its mean step vector per drive direction at home, averaged
  over ``bursts`` bursts of ``burst_cycles`` cycles;
* ``friction_slope_um`` [M, D]: how the step length changes per unit of ``ln mu`` (measured
  again with every friction 10% higher): the threshold makes it negative and large where the
  margin is small;
* ``burst_jitter_um``: the scatter of one cycle's step, pooled over spines and directions from
  the burst-to-burst scatter (so a burst of ``n`` cycles scatters by ``jitter sqrt(n)``);
* ``position_gain_per_patrol`` [k, 2]: the gain gradients over the patrol area of the first
  ``n_gradient`` spines, as in the ideal fit but with the friction map off (the map has its
  own term below; measured with it on, its patches would be counted twice);
* ``direction_gain_per_patrol`` [k, D, 2]: the same spines' gradient of each direction's
  step: in AESOP's MuJoCo spines a step outwards shortens as the tip goes out and one inwards
  lengthens (at 0.6 of the patrol radius out along +x the -x step grows some 4 points more
  than the +x step); the backend adds the fitted spines' mean of its difference from the
  spine's own gradient (a spine's own would carry its bursts' noise);
* ``rest_extra_cycles`` [M, D]: the settled extra ``r`` of each direction: once a move of
  ``c`` cycles has rested for golf's settling time (``SETTLE_S``; every rest of the fit is
  that long), it has moved ``s (c + r)`` with ``s`` the step of a long run, as the seat's
  compliance lets the ball on after the drive stops (AESOP: r 0.26 in the median, so a 2-cycle
  move goes 13% further than two steps; ``burst_cycles`` is ``b``, the bursts' length);
* ``mixing_pairs`` [P, 2] and ``mixing_gain`` [M, P, 2, 3]: how a move that interleaves two
  directions (golf's moves do) steps beyond the sum of their pure bursts.  Near the threshold
  a cycle that follows cycles on the other axis steps further (at ``ideal``, no threshold, it
  does not): in AESOP's fit a direction in the minority of its move steps 17% further in the
  median (5-95%: 9-52%), strictly alternating cycles 9% (-2 to 52%), the majority 1% less
  (-6 to +14%); the minority's gain is full once two cycles of the other axis come between.
  Per spine, pair of ``_mirrored_pairs`` and member, the fractional gains (A, M, B):
  alternating cycles (20 : 20), the member as the minority (15 : 45) and as the majority
  (45 : 15), each resolved on the two pure steps at home, in steps of a long run and net of
  the settled extra (``docs/model.md``).

The backend draws whole spines from the fitted ones (a bootstrap, so stalls and the
correlation of a spine's directions stay as MuJoCo gave them), a friction map per spine in tip
coordinates (the realism's map, its correlation length scaled by the lever ``L / r``), and each
direction's step at the path's midpoint is
``(|s_j| (1 + g_j . x) + b_j ln(1 + sigma F(x))) e^d_j - b_j d_j``, never below zero, times
its cycles once settled, ``effective_cycles`` (the mixing factor ``1 + m`` of its move,
``mixing``, and the settled extra), where
``d_j`` is the log drift of the piezo's gain in instrument time, a random walk as in MuJoCo
(``wait``).  MuJoCo's drift scales the seat's amplitude ``A``; for a step linear above its
threshold, ``k (A - c mu)``, that is the factor ``e^d`` and the threshold's share ``-b_j d``
(``b_j = -k c mu``), so near the threshold the step drifts more than the gain: over a day
15.5% (MuJoCo) and 15.6% (fast) for AESOP's spine, 7.7% and 8.3% for FMOS's (a factor on the
step alone gave 10.6% and 2.9%).
"""

from __future__ import annotations

import time

import numpy as np

from echidna_sim.hardware.realism import GaussianField
from echidna_sim.physics.calibration import direction_pairs
from echidna_sim.physics.golf import GolfSettings

__all__ = ["fit_rough", "RoughSpines"]

FRICTION_STEP = 1.1  # the friction factor of the second measurement (the slope's)
CHUNK = 50  # spines per MuJoCo field of the fit
GRADIENT_CHUNK = 10  # spines per MuJoCo field of the gradients' open-loop moves
MIX_COUNTS = ((20, 20), (15, 45), (45, 15))  # alternating, first minority, second minority
MIX_ROLES = ((0, 0), (1, 2), (2, 1))  # which gain (A, M, B) each move gives each member
SETTLE_S = GolfSettings().settle_ms * 1e-3  # the fit's rests: golf's after each move
REST_CYCLES, REST_BURSTS = 2, 6  # the short bursts that give a move's settled extra


def _call(job):
    """``job[0](*job[1:])``: one chunk of the fit, in this process or a worker."""
    return job[0](*job[1:])


def _bursts(sim, n_dir: int, bursts: int, cycles: int) -> tuple[np.ndarray, np.ndarray]:
    """Per spine and direction: the mean step vector over ``bursts`` bursts of ``cycles``
    cycles [N, 2, D], and the burst-to-burst std of the burst's length [N, D] (um)."""
    n = sim.n
    mean = np.zeros((n, 2, n_dir))
    spread = np.zeros((n, n_dir))
    for j in range(n_dir):
        ends = [sim.tips_rel_mm()]
        for _ in range(bursts):
            sim.run([np.full(cycles, j)] * n, record_every=cycles)
            sim.rest(SETTLE_S)
            ends.append(sim.tips_rel_mm())
        d = np.diff(np.array(ends), axis=0) * 1e3  # [B, N, 2]
        mean[:, :, j] = d.mean(axis=0) / cycles
        spread[:, j] = np.linalg.norm(d, axis=2).std(axis=0, ddof=1)
    return mean, spread


def _home_chunk(preset, params, pivots, zenith_deg, bursts, burst_cycles):
    """Steps at home of one chunk of spines, at their friction and 10% above it."""
    import dataclasses

    from echidna_sim.physics.field import FieldSim

    nd = 2 * preset.drive.axes
    sim = FieldSim(preset, pivots, params, zenith_deg=zenith_deg)
    home, spread = _bursts(sim, nd, bursts, burst_cycles)
    rougher = dataclasses.replace(params, friction=params.friction * FRICTION_STEP)
    sim_mu = FieldSim(preset, pivots, rougher, zenith_deg=zenith_deg)
    home_mu, _ = _bursts(sim_mu, nd, bursts, burst_cycles)
    extra = _rest_extra(sim, home, burst_cycles)
    mix = _mixing(sim, home, extra, burst_cycles, preset.drive.axes)
    return home, spread, home_mu, extra, mix, len(sim.events) + len(sim_mu.events)


def _rest_extra(sim, home: np.ndarray, burst_cycles: int) -> np.ndarray:
    """[N, D] each direction's settled extra ``r``: a move of ``c`` cycles, once it has
    settled for golf's rest, has moved ``s (c + r)`` (``s`` the step of a long run), since the
    seat's compliance lets the ball on after the drive stops.  From ``REST_BURSTS`` bursts of
    ``REST_CYCLES`` cycles against the ``burst_cycles`` bursts of ``home`` [N, 2, D]: with
    ``q`` the short burst's length in home steps, ``r = b (q - c) / (b - q)``."""
    c, b = REST_CYCLES, burst_cycles
    short, _ = _bursts(sim, home.shape[2], REST_BURSTS, c)
    sq = np.sum(home**2, axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        q = np.where(sq > 1e-6, c * np.sum(short * home, axis=1) / sq, float(c))
        r = np.where(sq > 1e-6, b * (q - c) / (b - q), 0.0)
    return np.clip(np.nan_to_num(r), -0.5, 3.0)  # a stalled direction: none


def _mirrored_pairs(axes: int) -> list[tuple[int, int]]:
    """``direction_pairs`` ordered so that each pair is followed by its mirror (both
    directions reversed), which brings the tip back near where the pair's move began."""
    out: list[tuple[int, int]] = []
    for j1, j2 in direction_pairs(axes):
        for pair in ((int(j1), int(j2)), (int(j1) ^ 1, int(j2) ^ 1)):
            if pair not in out:
                out.append(pair)
    return out


def _mixing(sim, home: np.ndarray, extra: np.ndarray, burst_cycles: int, axes: int) -> np.ndarray:
    """[N, P, 2, 3] the mixing gains (A, M, B) of every pair of ``_mirrored_pairs`` and member:
    each move of ``MIX_COUNTS`` resolved on the two pure steps at home ``home`` [N, 2, D]
    (bursts of ``burst_cycles``), in steps of a long run and net of the settled extra ``extra``
    [N, D]: a member's ``c`` cycles moved ``s (c (1 + m) + r)``."""
    pairs = _mirrored_pairs(axes)
    n = sim.n
    gains = np.zeros((n, len(pairs), 2, 3))
    bases = [np.stack([home[:, :, j1], home[:, :, j2]], axis=2) for j1, j2 in pairs]
    solvable = [np.abs(np.linalg.det(b)) > 1e-3 for b in bases]  # a stalled direction: no gain
    for p in range(0, len(pairs), 2):
        for counts, role in zip(MIX_COUNTS, MIX_ROLES, strict=True):
            for q in (p, p + 1):  # out, and back by the mirror
                start = sim.tips_rel_mm()
                sim.move(np.tile(pairs[q], (n, 1)), np.tile(counts, (n, 1)), record_every=64)
                sim.rest(SETTLE_S)
                moved = (sim.tips_rel_mm() - start) * 1e3
                ok = solvable[q]
                alpha = np.zeros((n, 2))
                alpha[ok] = np.linalg.solve(bases[q][ok], moved[ok][:, :, None])[:, :, 0]
                r = extra[:, list(pairs[q])]
                long_run = alpha * (burst_cycles + r) / burst_cycles - r
                ratio = np.where(ok[:, None], long_run / np.asarray(counts) - 1.0, 0.0)
                for member in (0, 1):
                    gains[:, q, member, role[member]] = ratio[:, member]
    return np.clip(gains, -0.9, 3.0)  # a stalled spine's ratio is meaningless


def fit_rough(preset, params, pivots: np.ndarray, zenith_deg: float, n_gradient: int,
              offset_fraction: float, bursts: int = 3, burst_cycles: int = 10,
              workers: int = 1) -> dict:  # fmt: skip
    """The rough part of ``fast_model.fit_from_mujoco``: spines ``params`` at ``pivots``,
    measured in chunks of ``CHUNK`` spines (the same chunks for any number of ``workers``
    processes, and every spine's scatter is its own: the same fit for any number)."""
    t0 = time.perf_counter()
    chunks = [np.arange(a, min(a + CHUNK, len(pivots))) for a in range(0, len(pivots), CHUNK)]
    k = min(n_gradient, len(pivots))
    g_chunks = [np.arange(a, min(a + GRADIENT_CHUNK, k)) for a in range(0, k, GRADIENT_CHUNK)]
    # the gradients' long open-loop moves first, so that the pool stays busy to the end
    jobs = [(_gradients, preset, params.subset(c), pivots[c], zenith_deg, offset_fraction)
            for c in g_chunks]  # fmt: skip
    jobs += [(_home_chunk, preset, params.subset(c), pivots[c], zenith_deg, bursts,
              burst_cycles) for c in chunks]  # fmt: skip
    if workers > 1 and len(jobs) > 1:
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor

        ctx = multiprocessing.get_context("spawn")
        with ProcessPoolExecutor(min(workers, len(jobs)), mp_context=ctx) as pool:
            done = list(pool.map(_call, jobs))
    else:
        done = [_call(job) for job in jobs]
    if g_chunks:
        grads, by_dir = (np.concatenate([d[k] for d in done[: len(g_chunks)]]) for k in range(2))
    else:
        grads, by_dir = np.zeros((0, 2)), np.zeros((0, 2 * preset.drive.axes, 2))
    parts = done[len(g_chunks) :]
    home, spread, home_mu, extra, mix = (np.concatenate([p[k] for p in parts]) for k in range(5))
    events = sum(p[5] for p in parts)
    length = np.linalg.norm(home, axis=1)
    slope = (np.linalg.norm(home_mu, axis=1) - length) / np.log(FRICTION_STEP)
    return {
        "model": "rough",
        "step_vectors_um": home.tolist(),
        "friction_slope_um": slope.tolist(),
        "burst_jitter_um": float(np.sqrt(np.mean(spread**2) / burst_cycles)),
        "position_gain_per_patrol": grads.tolist(),
        "direction_gain_per_patrol": by_dir.tolist(),
        "burst_cycles": int(burst_cycles),
        "rest_extra_cycles": extra.tolist(),
        "mixing_pairs": [list(p) for p in _mirrored_pairs(preset.drive.axes)],
        "mixing_gain": mix.tolist(),
        "contact_events": events,
        "fit_wall_s": time.perf_counter() - t0,
    }


def _gradients(preset, params, pivots, zenith_deg, offset_fraction):
    """Gain gradients over the patrol area of spines ``params`` at ``pivots``: each moved
    open-loop to ``offset_fraction`` of the patrol radius along its first two + directions and
    measured there.  [N, 2] the gradient of the median over directions, and [N, D, 2] each
    direction's: a step outwards shortens as the tip goes out, one inwards lengthens.

    The friction map is switched off here, and the steps at home are measured on the same
    map-free spines: the backend adds the map's own term (``b_j ln(1 + sigma F)``), so a
    gradient measured with it on would count the map twice (its patch at the offset read as a
    gain gradient)."""
    from echidna_sim.physics.field import FieldSim

    smooth = preset.replace("realism", friction_map_sigma=0.0)
    sub = FieldSim(smooth, pivots, params, zenith_deg=zenith_deg)
    patrol = preset.geometry.patrol_radius_mm
    nd = 2 * preset.drive.axes
    home, _ = _bursts(sub, nd, 2, 10)
    offsets, changes = [], []
    for direction in (0, 2):
        out_len = np.maximum(np.linalg.norm(home[:, :, direction], axis=1), 0.05)
        n_go = np.rint(offset_fraction * patrol * 1e3 / out_len).astype(int)
        n_go = np.minimum(n_go, int(3 * patrol * 1e3 / np.median(out_len)))
        start = sub.tips_rel_mm()
        sub.run([np.full(c, direction) for c in n_go], record_every=64)
        here = sub.tips_rel_mm()
        there, _ = _bursts(sub, nd, 2, 10)
        ratio = np.linalg.norm(there, axis=1) / np.maximum(np.linalg.norm(home, axis=1), 0.05)
        offsets.append(here / patrol)
        changes.append(ratio - 1.0)
        back_len = np.maximum(np.linalg.norm(there[:, :, direction + 1], axis=1), 0.05)
        gone = np.linalg.norm(sub.tips_rel_mm() - start, axis=1)
        n_back = np.rint(gone * 1e3 / back_len).astype(int)
        sub.run([np.full(int(c), direction + 1) for c in np.minimum(n_back, n_go * 3)],
                record_every=64)  # fmt: skip
    basis = np.stack(offsets, axis=1)
    each = np.stack(changes, axis=1)  # [N, 2 offsets, D]
    rhs = np.median(each, axis=2)  # the median over directions
    solvable = np.abs(np.linalg.det(basis)) > 1e-3
    grads = np.zeros((len(pivots), 2))
    grads[solvable] = np.linalg.solve(basis[solvable], rhs[solvable][:, :, None])[:, :, 0]
    dirs = np.zeros((len(pivots), nd, 2))
    dirs[solvable] = np.linalg.solve(basis[solvable], each[solvable]).transpose(0, 2, 1)
    return np.clip(grads, -2.0, 2.0), np.clip(dirs, -2.0, 2.0)  # a stall's ratio: meaningless


class RoughSpines:
    """``n`` spines drawn from a rough fit (see the module docstring) with ``rng``."""

    def __init__(self, fit: dict, preset, n: int, rng: np.random.Generator, spread_scale=1.0):
        steps = np.asarray(fit["step_vectors_um"], float)
        slope = np.asarray(fit["friction_slope_um"], float)
        pick = rng.integers(0, len(steps), n)
        mean = steps.mean(axis=0)
        self.S = mean + spread_scale * (steps[pick] - mean)
        self.slope_um = spread_scale * slope[pick]
        g = np.asarray(fit["position_gain_per_patrol"], float).reshape(-1, 2)
        self.grad = spread_scale * (g[rng.integers(0, len(g), n)] if len(g) else np.zeros((n, 2)))
        nd = steps.shape[2]
        # each direction's gradient beyond the spine's own: the fitted spines' mean (one per
        # direction; a spine's own would carry its bursts' noise), none in a fit of before
        self.dir_grad = np.zeros((nd, 2))
        by_dir = np.asarray(fit.get("direction_gain_per_patrol", []), float).reshape(-1, nd, 2)
        if len(by_dir) == len(g) and len(g):
            self.dir_grad = spread_scale * np.mean(by_dir - g[:, None, :], axis=0)
        self.burst_cycles = int(fit.get("burst_cycles", 10))
        extra = np.asarray(fit.get("rest_extra_cycles", np.zeros((len(steps), nd))), float)
        self.extra = extra.mean(axis=0) + spread_scale * (extra[pick] - extra.mean(axis=0))
        self.jitter_um = spread_scale * float(fit["burst_jitter_um"])
        r = preset.realism.applied()
        self.sigma = r.friction_map_sigma
        lever = preset.geometry.spine_length_mm / preset.geometry.ball_radius_mm
        self.map = GaussianField(rng, n, r.friction_map_length_um * 1e-3 * lever)
        self.drift_sigma = r.gain_drift_per_sqrt_hour
        self.log_gain_drift = np.zeros(self.S.shape[0::2])
        self.rng = rng
        self.pair_of = np.full((nd, nd), -1)  # [D, D] a pair's index in the fit (-1: none)
        self.mix = np.zeros((n, 0, 2, 3))
        if "mixing_gain" in fit:  # a rough fit of before has none: refit it
            for p, (j1, j2) in enumerate(fit["mixing_pairs"]):
                self.pair_of[j1, j2] = p
            m = np.asarray(fit["mixing_gain"], float)
            self.mix = m.mean(axis=0) + spread_scale * (m[pick] - m.mean(axis=0))

    def factors(self, mid_mm: np.ndarray, patrol_mm: float) -> np.ndarray:
        """Each direction's step length at tip offsets ``mid_mm`` [N, 2] over its length at
        home [N, D], never below zero."""
        length = np.linalg.norm(self.S, axis=1)
        n = len(mid_mm)
        grad = self.grad[:, None, :] + self.dir_grad[None]  # [N, D, 2]
        gain = 1 + np.sum(mid_mm[:, None, :] / patrol_mm * grad, axis=2)
        mu = np.log(np.maximum(1 + self.sigma * self.map.values(np.arange(n), mid_mm), 0.2))
        # the piezo's drift d scales the seat's amplitude A: above the threshold c mu the step
        # k (A - c mu) grows by the factor e^d and by the threshold's share, -b d
        d = self.log_gain_drift
        new = (length * gain + self.slope_um * mu[:, None]) * np.exp(d) - self.slope_um * d
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.where(length > 0, np.maximum(new, 0.0) / length, 0.0)

    def mixing(self, dirs: np.ndarray, counts: np.ndarray) -> np.ndarray:
        """[N, 2] each member's factor in moves of ``counts`` [N, 2] cycles interleaved in
        directions ``dirs`` [N, 2]: ``1 + m``, with the fitted gains (A, M, B) of the pair
        taken as they were measured and joined by the minority's share ``f`` of the cycles:
        at ``f`` = 1/2 both are A; from 1/3 down the minority's is M, the majority's B (B in
        proportion to its cycles that follow a minority one, all of them at ``f`` = 1/4), and
        linear in ``f`` between 1/3 and 1/2."""
        n = len(dirs)
        out = np.ones((n, 2))
        if self.mix.shape[1] == 0:
            return out
        p = self.pair_of[dirs[:, 0], dirs[:, 1]]
        swap = p < 0  # the pair given the other way round
        p = np.where(swap, self.pair_of[dirs[:, 1], dirs[:, 0]], p)
        c = np.where(swap[:, None], counts[:, ::-1], counts).astype(float)
        total = c.sum(axis=1)
        mixed = (p >= 0) & (c.min(axis=1) > 0)
        if not mixed.any():
            return out
        rows = np.nonzero(mixed)[0]
        g = self.mix[rows, p[rows]]  # [k, 2, 3]
        f = c[rows].min(axis=1) / total[rows]
        w = np.clip(6 * f - 2, 0.0, 1.0)
        share = np.minimum(1.0, 3 * f / (1 - f))
        minor = np.argmin(c[rows], axis=1)  # equal counts: f = 1/2 and both are A
        k = np.arange(len(rows))
        gain = np.empty((len(rows), 2))
        gain[k, minor] = g[k, minor, 1] + (g[k, minor, 0] - g[k, minor, 1]) * w
        major = 1 - minor
        gain[k, major] = g[k, major, 2] * share * (1 - w) + g[k, major, 0] * w
        gain = np.where(swap[rows, None], gain[:, ::-1], gain)
        out[rows] = 1 + gain
        return out

    def effective_cycles(self, dirs: np.ndarray, counts: np.ndarray) -> np.ndarray:
        """[N, 2] each member of moves ``counts`` [N, 2] in directions ``dirs`` [N, 2] in
        cycles of the fitted bursts once settled: ``(c (1 + m) + r) b / (b + r)`` for ``c`` > 0
        (``mixing``'s ``1 + m``, the settled extra ``r`` of its direction, bursts of ``b``)."""
        r = np.take_along_axis(self.extra, dirs, axis=1)
        once = r.copy()
        once[:, 1] *= dirs[:, 1] != dirs[:, 0]  # one direction given twice settles once
        b = self.burst_cycles
        moved = np.where(counts > 0, self.mixing(dirs, counts) * counts + once, 0.0)
        return moved * b / (b + r)

    def wait(self, duration_s: float) -> None:
        if self.drift_sigma > 0 and duration_s > 0:
            step = self.drift_sigma * np.sqrt(duration_s / 3600.0)
            self.log_gain_drift += step * self.rng.standard_normal(self.log_gain_drift.shape)
