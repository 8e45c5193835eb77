"""The allocator's search, as ``--moves`` chooses it: the annealing schedule, then for 'chains'
ejection chains and the exact window polish (``polish``), all on the one merit (``objective``).

'paper' and 'reassign' are the annealing alone (``anneal``), byte for byte. 'chains' anneals with
reassignment at a short schedule, then
1. ejection chains: augmenting paths that move fibres along a chain of targets until a parked
   fibre takes the last one, adding an observation (what the annealing's single moves cannot
   find once most fibres are busy);
2. the window polish: windows of the focal plane around the remaining defects, re-solved exactly
   by HiGHS with the rest held (the merit's pass and tilt terms, which chains do not optimise);
3. ejection chains again, from the polished state.
No stage can lower the merit. The summary's ``search`` records each stage's gain and seconds.
"""

from __future__ import annotations

import time

import numpy as np

from .anneal import AnnealResult, AnnealSettings, Problem, anneal
from .candidates import Candidates
from .conflicts import Conflicts
from .objective import allocation_merit, state_counts
from .polish import PolishSettings, ejection_chains, polish

__all__ = ["search"]


def search(
    prob: Problem,
    cands: Candidates,
    conf: Conflicts,
    numobs: np.ndarray,
    disabled: np.ndarray,
    reobs: np.ndarray,
    settings: AnnealSettings,
    polish_settings: PolishSettings,
    seed: int,
    spine_xy_mm: np.ndarray,
    pitch_mm: float,
    workers: int = 1,
    progress: bool = False,
    window_runner=None,
) -> AnnealResult:
    """Anneal ``prob`` and, for ``--moves chains``, improve the result (module docstring)."""
    res = anneal(prob, settings, seed, progress=progress)
    if settings.moves != "chains":
        return res
    t0 = time.perf_counter()
    disabled_fibre = np.tile(np.asarray(disabled, bool), cands.n_passes)
    movable = ~disabled_fibre & (np.diff(cands.fibre_ptr) > 0)
    ps = polish_settings

    def merit(choice):
        return allocation_merit(cands, numobs, reobs, choice[choice < cands.n])

    stages = {"anneal": {"merit": merit(res.choice), "observations": _obs(res.choice, cands),
                         "seconds": res.seconds}}  # fmt: skip

    def chains(choice, name):
        choice, info = ejection_chains(
            cands, conf, numobs, reobs, movable, choice, seed, ps.chain_depth, ps.chain_steps,
            ps.chain_sweeps,
        )  # fmt: skip
        stages[name] = {"merit": merit(choice), "observations": _obs(choice, cands), **info}
        return choice

    choice = chains(res.choice, "chains")
    if ps.polish_rounds > 0:
        pol = polish(
            cands, conf, numobs, reobs, disabled_fibre, spine_xy_mm, pitch_mm, choice, ps, seed,
            workers, window_runner,
        )  # fmt: skip
        choice = pol.choice
        stages["polish"] = {"merit": pol.merit_after, "observations": pol.observations_after,
                            **pol.to_dict()}  # fmt: skip
        if pol.improved:
            choice = chains(choice, "chains_after_polish")
    _, nobs = state_counts(cands, conf, choice, numobs.size)
    res.choice = choice
    res.nobs = nobs
    res.search = {"moves": settings.moves, "stages": stages,
                  "seconds_after_anneal": time.perf_counter() - t0}  # fmt: skip
    return res


def _obs(choice: np.ndarray, cands: Candidates) -> int:
    return int(np.count_nonzero(choice < cands.n))
