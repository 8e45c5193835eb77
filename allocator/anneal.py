"""Driver of the simulated annealing (paper section 4): schedule, progress, result.

All fibres start de-assigned (parked). Each trial picks a random enabled fibre (spine, pass): a
parked fibre is assigned to its best available target; an assigned one is de-assigned with
probability exp(-1/T) / m_i, m_i its current merit. 1/T rises linearly over the run. With
``reassign`` (the paper's footnote 2) a trial on an assigned fibre first picks, uniformly, one of
the other currently available candidates of that fibre and moves there directly (always when the
merit does not fall, else with the de-assignment probability); only when there is none does it
try a de-assignment. All passes are annealed together.

Schedule reading. The paper prints "1/T was linearly increased, from 1/(1000sp) to 1/10". Read
literally, exp(-1/T) stays above 0.905 and de-assignment stays likely to the end: nothing freezes
and the final state is a random half-filled one (50.1% on a 1 x 1 deg DESI Echidna field, 92.4%
on the full field after the quench; README). We read the end point as T = 1/10, i.e. 1/T rises
from 1/(1000 s p) to 10, which freezes in the last few per cent of the trials and reproduces the
paper's Table 1; ``beta_end`` is settable (default 20 with ``reassign``, see ``AnnealSettings``).
Ties in merit (all Poisson targets weigh the same) are broken uniformly at random.

After the schedule, parked fibres are given their best available targets once, in fibre order (the
quench): a fibre left parked by a late de-assignment would otherwise be wasted.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from ._anneal_kernel import anneal_trials, park_all, quench
from .candidates import Candidates
from .conflicts import Conflicts
from .merit import MeritModel
from .params import ParameterError, check_fields, param

__all__ = [
    "AnnealSettings",
    "AnnealResult",
    "MOVE_SETS",
    "anneal",
    "Problem",
    "make_problem",
    "rng_state",
]

CHUNK_TRIALS = 1 << 24


BETA_END_PLAIN = 10.0
BETA_END_REASSIGN = 20.0


# the move sets: 'paper' the paper's assign/de-assign trials and schedule (footnote 2's
# reassignment only with ``reassign``); 'reassign' adds direct reassignment; 'chains' (the default)
# is 'reassign' at a short schedule followed by ejection chains and the exact window polish
# (``polish``), which measured nearest the optimum in the least time (docs/performance.md)
MOVE_SETS = ("chains", "reassign", "paper")
TRIALS_PER_SP = {"paper": 1e5, "reassign": 1e5, "chains": 300.0}


@dataclass(frozen=True)
class AnnealSettings:
    """moves: the move set (``MOVE_SETS``); trials_per_sp: trials per fibre (None: the move
    set's default, the paper's 10^5 for 'paper' and 'reassign'); beta_end: final 1/T.

    ``beta_end`` None means 10 for the paper's moves and 20 with reassignment: neutral
    reassignments keep the state mobile after de-assignments have frozen out, so a colder end
    still gains (measured by scripts/study_reassign.py).
    """

    trials_per_sp: float | None = param(None, "annealing trials per spine x pass (default: "
                                        "1e5, the paper's, for --moves paper and reassign; "
                                        "300 for chains)", gt=0, le=1e9)  # fmt: skip
    beta_end: float | None = param(None, "final 1/T of the linear schedule (default 10, or 20 "
                                   "with reassignment)", gt=0)  # fmt: skip
    reassign: bool = param(False, "allow direct reassignment moves (paper footnote 2); "
                           "implied by --moves reassign and chains")  # fmt: skip
    moves: str = param("chains", "move set: chains (reassignment, then ejection chains and the "
                       "exact window polish), reassign, or paper (the paper's moves and "
                       "schedule)", choices=MOVE_SETS)  # fmt: skip
    quench: bool = True  # the final fill of fibres the schedule left parked

    def __post_init__(self):
        check_fields(self)

    @property
    def trials(self) -> float:
        """Trials per spine x pass, the default of the move set resolved."""
        if self.trials_per_sp is not None:
            return float(self.trials_per_sp)
        return TRIALS_PER_SP[self.moves]

    @property
    def reassigns(self) -> bool:
        """Whether the annealing makes reassignment moves."""
        return self.reassign or self.moves != "paper"

    @property
    def final_beta(self) -> float:
        if self.beta_end is not None:
            return float(self.beta_end)
        return BETA_END_REASSIGN if self.reassigns else BETA_END_PLAIN


@dataclass(frozen=True)
class Problem:
    """Flat arrays the kernel works on."""

    active: np.ndarray  # int32 fibres that may be trialled (enabled spines)
    fibre_ptr: np.ndarray  # int64 (F + 1)
    cand_target: np.ndarray  # int32 (C,)
    cand_weight: np.ndarray  # float64 (C,) merit held by a chosen candidate
    cand_pick: np.ndarray  # float64 (C,) ranks candidates when a fibre picks its best one
    numobs: np.ndarray  # int32 (T,)
    conf_ptr: np.ndarray  # int64 (C + F + 1)
    conf_idx: np.ndarray  # int32
    reobs: np.ndarray  # float64 reobs_factor ** k


@dataclass
class AnnealResult:
    choice: np.ndarray  # (F,) node chosen by each fibre
    nobs: np.ndarray  # (T,) observations per target
    n_trials: int
    counts: dict
    quenched: int
    seconds: float
    beta_start: float
    beta_end: float
    search: dict | None = None  # what the stages after the schedule did (``search.search``)

    def assigned(self, n_cand: int) -> np.ndarray:
        """Indices of the chosen candidates."""
        return self.choice[self.choice < n_cand]

    @property
    def trials_per_second(self) -> float:
        return self.n_trials / self.seconds if self.seconds > 0 else float("nan")


def make_problem(
    cands: Candidates, conf: Conflicts, numobs: np.ndarray, disabled: np.ndarray, merit: MeritModel
) -> Problem:
    fibres = np.arange(cands.n_spines * cands.n_passes)
    enabled = ~np.tile(disabled, cands.n_passes)
    return Problem(
        active=fibres[enabled].astype(np.int32),
        fibre_ptr=cands.fibre_ptr.astype(np.int64),
        cand_target=cands.target.astype(np.int32),
        cand_weight=cands.weight.astype(np.float64),
        cand_pick=cands.pick.astype(np.float64),
        numobs=numobs.astype(np.int32),
        conf_ptr=conf.ptr.astype(np.int64),
        conf_idx=conf.idx.astype(np.int32),
        reobs=merit.reobs_table(int(numobs.max()) if numobs.size else 1),
    )


def rng_state(seed: int) -> int:
    """The kernel's 64-bit generator state for an integer seed (never zero)."""
    return int(np.random.SeedSequence(int(seed)).generate_state(1, np.uint64)[0]) | 1


def anneal(
    prob: Problem, settings: AnnealSettings, seed: int, progress: bool = False
) -> AnnealResult:
    """Run the schedule; same problem, settings and seed give the same result."""
    n_fibres = prob.fibre_ptr.size - 1
    n_cand = prob.cand_target.size
    sp = max(int(prob.active.size), 1)
    n_total = max(int(round(settings.trials * sp)), 1)
    if n_total >= 2**62:
        raise ParameterError("trials_per_sp", f"{settings.trials:g} gives too many trials")
    beta0, beta1 = 1.0 / (1000.0 * sp), settings.final_beta
    choice = np.empty(n_fibres, dtype=np.int64)
    blocked = np.zeros(prob.conf_ptr.size - 1, dtype=np.int32)
    nobs = np.zeros(prob.numobs.size, dtype=np.int32)
    park_all(n_fibres, n_cand, prob.conf_ptr, prob.conf_idx, choice, blocked)
    rng = np.array([rng_state(seed)], dtype=np.uint64)
    counts = np.zeros(3, dtype=np.int64)
    bar = _progress(n_total, progress)
    t0 = time.perf_counter()
    done = 0
    if prob.active.size:
        while done < n_total:
            stop = min(done + CHUNK_TRIALS, n_total)
            anneal_trials(
                done,
                stop,
                n_total,
                beta0,
                beta1,
                settings.reassigns,
                prob.active,
                prob.fibre_ptr,
                prob.cand_target,
                prob.cand_weight,
                prob.cand_pick,
                prob.numobs,
                prob.conf_ptr,
                prob.conf_idx,
                prob.reobs,
                choice,
                blocked,
                nobs,
                rng,
                counts,
            )
            if bar is not None:
                bar.update(stop - done)
            done = stop
    seconds = time.perf_counter() - t0
    if bar is not None:
        bar.close()
    quenched = 0
    if settings.quench:
        quenched = quench(
            prob.active,
            prob.fibre_ptr,
            prob.cand_target,
            prob.cand_pick,
            prob.numobs,
            prob.conf_ptr,
            prob.conf_idx,
            prob.reobs,
            choice,
            blocked,
            nobs,
            rng,
        )
    return AnnealResult(
        choice,
        nobs,
        n_total,
        {
            "assignments": int(counts[0]),
            "deassignments": int(counts[1]),
            "reassignments": int(counts[2]),
        },
        int(quenched),
        seconds,
        beta0,
        beta1,
    )


def _progress(total: int, enabled: bool):
    if not enabled:
        return None
    from tqdm import tqdm

    return tqdm(total=total, unit="trial", unit_scale=True, desc="annealing", leave=False)
