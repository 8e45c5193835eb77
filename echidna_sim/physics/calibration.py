"""Online step calibration: each spine's tip step per cycle for every drive direction, learned
from the metrology by recursive least squares, and the inverse that turns a requested move into
cycle counts.

Model: a move of ``n`` cycles (vector over the drive directions) displaces the tip by
``S @ n`` (um), with ``S`` the 2 x D matrix of step vectors (column j: the tip step of one cycle
in direction j).  Learning ``S`` (not just a gain) captures non-orthogonal axes and the + / -
asymmetry.  Both rows of ``S`` share the regressor ``n``, so one covariance ``P`` (D x D) per
spine serves both; the prior is the nominal design step with a fractional uncertainty
``prior_sigma`` relative to the metrology noise of a displacement.

Two ways of forgetting:

* ``forgetting`` < 1 (the exponential forgetting of RLS): every move discounts what came
  before by the same factor, however far the tip went;
* ``variation`` > 0 (a Kalman filter with the steps as a random field over the patrol area):
  a step is believed to differ by ``variation`` of itself (rms) between places more than
  ``correlation_mm`` apart, so each move learns (with ``forgetting`` 1), then widens ``P``
  by ``(variation step / sigma_d)^2 (1 - exp(-d / correlation_mm))`` for its measured travel
  ``d``: the step where it ended is not its path's average.  A long move thus teaches the
  average step along its path, the first short move near the target replaces it by the local
  step, and short moves among themselves keep their evidence.  On rough hardware (a friction
  map over the ball, position gains) that is what a spine's step does.
"""

from __future__ import annotations

import numpy as np

from echidna_sim.physics.nonideal import nominal_axis_angles

__all__ = ["StepCalibration", "capped_counts", "direction_pairs", "design_step_matrix",
           "measured_steps"]  # fmt: skip


def design_step_matrix(step_um: float, axes: int, n: int) -> np.ndarray:
    """[n, 2, D] design step vectors: ``step_um`` along each nominal axis, + and - directions
    (direction j drives axis j // 2, + for even j); the calibration's starting point."""

    cols = []
    for a in nominal_axis_angles(axes):
        t = np.array([np.cos(a), np.sin(a)])
        cols += [step_um * t, -step_um * t]
    return np.tile(np.stack(cols, axis=1), (n, 1, 1))


def direction_pairs(axes: int) -> np.ndarray:
    """Pairs (j1, j2) of drive directions on different axes, [K, 2]."""
    out = []
    for j1 in range(2 * axes):
        for j2 in range(j1 + 1, 2 * axes):
            if j1 // 2 != j2 // 2:
                out.append((j1, j2))
    return np.array(out)


class StepCalibration:
    """Per-spine RLS estimate of the step matrix; arrays over N spines.  ``nominal`` stays the
    design's steps (the plan of a dead drive, the fallback when the estimate no longer spans a
    request); the estimate ``S`` starts from ``start_um``, else from them."""

    def __init__(
        self,
        nominal_um: np.ndarray,  # [N, 2, D]
        noise_um: float,
        prior_sigma: float = 0.2,
        forgetting: float = 0.98,
        variation: float = 0.0,
        correlation_mm: float = 1.0,
        start_um: np.ndarray | None = None,  # [N, 2, D] the first estimate (None: the design's)
    ):
        self.nominal = np.array(nominal_um, float)
        self.S = self.nominal.copy() if start_um is None else np.array(start_um, float)
        n, _, nd = self.S.shape
        step = np.linalg.norm(self.nominal, axis=1).mean()
        sigma_d = max(noise_um, 1e-3) * np.sqrt(2.0)  # a displacement is two measurements
        p0 = (prior_sigma * step / sigma_d) ** 2
        self.P = np.tile(np.eye(nd) * p0, (n, 1, 1))
        self.forgetting = forgetting
        self.q_full = (variation * step / sigma_d) ** 2  # P's widening between far places
        self.correlation_mm = correlation_mm
        self.cycles_used = np.zeros((n, nd))
        self.axes = nd // 2

    def update(self, idx: np.ndarray, counts: np.ndarray, moved_um: np.ndarray) -> None:
        """Learn from spines ``idx`` that ran ``counts`` [k, D] cycles and moved ``moved_um``."""
        moved = counts.sum(axis=1) > 0  # a spine that ran no cycle teaches nothing
        idx, counts, moved_um = idx[moved], counts[moved], moved_um[moved]
        if len(idx) == 0:
            return
        S, P, lam = self.S[idx], self.P[idx], self.forgetting
        x = counts.astype(float)
        px = np.einsum("kij,kj->ki", P, x)
        denom = lam + np.einsum("ki,ki->k", x, px)
        gain = px / denom[:, None]
        resid = moved_um - np.einsum("kij,kj->ki", S, x)
        self.S[idx] = S + resid[:, :, None] * gain[:, None, :]
        P = (P - gain[:, :, None] * px[:, None, :]) / lam
        if self.q_full > 0:  # the steps where the move ended are not its path's average
            travel_mm = np.linalg.norm(moved_um, axis=1) * 1e-3
            widen = self.q_full * -np.expm1(-travel_mm / self.correlation_mm)
            P = P + widen[:, None, None] * np.eye(P.shape[1])
        self.P[idx] = P
        self.cycles_used[idx] += x

    def plan(self, request_um: np.ndarray, max_cycles: int) -> tuple[np.ndarray, np.ndarray]:
        """Cycle counts for each spine's request [N, 2] (um) with its current estimate.

        Returns ``dirs`` [N, 2] (the two directions used) and ``counts`` [N, 2] (non-negative
        integers, at most ``max_cycles`` together, scaled down in proportion beyond that): the
        bracketing pair of step vectors with the fewest cycles.
        """
        n = len(request_um)
        # a direction learned at under a tenth of its design step (a stuck or dead drive) is
        # planned with the design step, so the spine keeps being commanded and the fault shows
        sizes = np.linalg.norm(self.S, axis=1)
        design = np.linalg.norm(self.nominal, axis=1)
        S = np.where((sizes < 0.1 * design)[:, None, :], self.nominal, self.S)
        best = np.full(n, np.inf)
        dirs = np.tile(direction_pairs(self.axes)[0], (n, 1))  # any valid pair when idle
        counts = np.zeros((n, 2))
        for j1, j2 in direction_pairs(self.axes):
            a, b = S[:, :, j1], S[:, :, j2]
            det = a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]
            with np.errstate(divide="ignore", invalid="ignore"):
                n1 = (request_um[:, 0] * b[:, 1] - request_um[:, 1] * b[:, 0]) / det
                n2 = (a[:, 0] * request_um[:, 1] - a[:, 1] * request_um[:, 0]) / det
            slack = 1e-9 * (np.abs(n1) + np.abs(n2) + 1.0)
            ok = (np.abs(det) > 1e-12) & (n1 >= -slack) & (n2 >= -slack) & (n1 + n2 < best)
            best = np.where(ok, n1 + n2, best)
            dirs[ok] = (j1, j2)
            counts[ok, 0], counts[ok, 1] = n1[ok], n2[ok]
        lost = ~np.isfinite(best) & (np.abs(request_um).sum(axis=1) > 0)
        if lost.any():  # the learned vectors no longer span the request: plan with the design
            design_plan = StepCalibration(self.nominal[lost], 1.0)
            dirs[lost], counts[lost] = design_plan.plan(request_um[lost], max_cycles)
        counts = np.maximum(np.nan_to_num(counts), 0.0)
        total = counts.sum(axis=1)
        scale = np.where(total > max_cycles, max_cycles / np.maximum(total, 1e-12), 1.0)
        scaled = counts * scale[:, None]
        rounded = np.rint(scaled)
        over = rounded.sum(axis=1) > max_cycles
        rounded[over] = np.floor(scaled[over])  # rounding must not push past the cap
        return dirs, rounded.astype(int)

    def step_sizes_um(self) -> np.ndarray:
        """Estimated step length per direction [N, D]."""
        return np.linalg.norm(self.S, axis=1)


def capped_counts(
    counts: np.ndarray, design_counts: np.ndarray, factor: float, field: float | None = None
) -> np.ndarray:
    """``counts`` [N, 2] scaled down where their total exceeds ``factor`` times the design
    plan's (plus two cycles of rounding), or ``field`` times the longest design plan of the
    field (``None``: no field cap); the first never binds while the learned steps stay within
    a factor of the design's."""
    total = counts.sum(axis=1)
    design = design_counts.sum(axis=1)
    cap = np.floor(factor * design) + 2
    if field is not None and len(design):
        cap = np.minimum(cap, np.floor(field * design.max()) + 2)
    over = total > cap
    if not over.any():
        return counts
    out = counts.copy()
    out[over] = np.floor(counts[over] * (cap[over] / total[over])[:, None]).astype(counts.dtype)
    return out


def measured_steps(backend, metrology, start_um: np.ndarray, drive: np.ndarray, cycles: int,
                   settle_s: float) -> np.ndarray:  # fmt: skip
    """[N, 2, D] every drive direction's step (um per cycle) as ``metrology`` measures it.

    The commissioning sequence of an instrument's step calibration: from where they rest, the
    spines ``drive`` [N] run ``cycles`` cycles in direction 0, rest ``settle_s``, are
    measured; then as many cycles in direction 1 (the same axis's -, back near where they
    began), and so through every direction.  Each step is the measured displacement over the
    cycles.  A direction some spine was not measured on (a dropout) keeps ``start_um``'s.
    """
    steps = np.array(start_um, float)
    n, _, n_dir = steps.shape
    last = metrology.measure(backend.tips_rel_mm())
    for j in range(n_dir):
        counts = np.zeros((n, 2), int)
        counts[drive, 0] = cycles
        backend.move(np.full((n, 2), j), counts, record_every=max(cycles, 1))
        backend.rest(settle_s)
        now = metrology.measure(backend.tips_rel_mm())
        ok = drive & np.isfinite(now).all(axis=1) & np.isfinite(last).all(axis=1)
        steps[ok, :, j] = (now[ok] - last[ok]) * 1e3 / cycles
        last = now
    return steps
