"""Resource guards: what an allocation will cost, estimated before anything large is built.

The allocation's memory is dominated by two arrays whose sizes are known before they are built
from the counts alone:

* candidates (fibre-target pairs): every target is reachable by the fibres whose patrol disc
  covers it, ``pi R^2 / A_cell`` of them on a hexagonal lattice of cell ``A_cell = sqrt(3)/2
  pitch^2`` in each pass, so ``candidates ~ targets x passes x pi R^2 / A_cell``;
* conflict pairs: pairs of candidates of neighbouring fibres that may not be chosen together;
  for ``c`` candidates per fibre there are ``kappa c`` such partners per candidate, so ``pairs ~
  kappa x candidates x c``.  ``kappa`` is measured: 0.35 for tilting spines (3-D envelopes plus
  exclusion), 0.08 for theta-phi robots (exclusion only) on Poisson fields of 1.5-3 deg
  (``scripts/bench_memory.py``); it is smaller on denser fields, so the estimate errs high.

Bytes per candidate and per pair are the peak bytes measured in the driver (the candidate table,
the envelope regions, the pair list and its symmetric CSR, the annealer's state), and the LP
bound, computed on fields of at most ``LP_MAX_CANDIDATES`` candidates, costs HiGHS about 1.5 kB
per pair.  ``BASE_BYTES`` is the interpreter with numpy, scipy, numba's compiled kernels and
astropy.  ``scripts/bench_memory.py`` prints the estimate beside the measured peak RSS.
"""

from __future__ import annotations

import math
import os
from dataclasses import asdict, dataclass

from .params import ParameterError, check_fields, param

__all__ = [
    "MemoryLimit",
    "MAX_FIELD_DEG",
    "ResourceEstimate",
    "estimate_allocation",
    "check_memory",
    "available_memory_gb",
]


@dataclass(frozen=True)
class MemoryLimit:
    """The memory an allocation may be estimated to need before it is refused."""

    max_memory_gb: float | None = param(None, "refuse an allocation estimated above this "
                                        "memory (default: the memory available at start)",
                                        unit="GiB", gt=0, le=1e6)  # fmt: skip

    def __post_init__(self):
        check_fields(self)


MAX_FIELD_DEG = 20.0  # the largest square field side any command accepts, degrees
BASE_BYTES = 300e6
BYTES_PER_CANDIDATE = 300.0
BYTES_PER_PAIR = 130.0
LP_BYTES_PER_PAIR = 1500.0
KAPPA = {"spine": 0.35, "thetaphi": 0.08}
GIB = 2.0**30


@dataclass(frozen=True)
class ResourceEstimate:
    spines: int
    passes: int
    targets: int
    candidates: float
    conflict_pairs: float
    trials: float
    memory_gb: float

    def to_dict(self) -> dict:
        return asdict(self)

    def describe(self) -> str:
        return (
            f"{self.targets} targets on {self.spines} spines x {self.passes} passes: about "
            f"{self.candidates:.3g} candidates, {self.conflict_pairs:.3g} conflict pairs, "
            f"{self.trials:.3g} annealing trials, {self.memory_gb:.3g} GiB"
        )


def estimate_allocation(
    kind: str,
    pitch_mm: float,
    patrol_radius_mm: float,
    spines: int,
    passes: int,
    targets: int,
    trials_per_sp: float,
    lp: bool,
) -> ResourceEstimate:
    """The estimate for ``targets`` on ``spines`` x ``passes`` fibres of a hexagonal lattice."""
    cell_mm2 = 0.5 * math.sqrt(3.0) * pitch_mm**2
    reach = math.pi * patrol_radius_mm**2 / cell_mm2
    fibres = max(spines * passes, 1)
    candidates = float(targets) * passes * reach
    pairs = KAPPA.get(kind, KAPPA["spine"]) * candidates * (candidates / fibres)
    per_pair = BYTES_PER_PAIR + (LP_BYTES_PER_PAIR if lp else 0.0)
    memory = BASE_BYTES + BYTES_PER_CANDIDATE * candidates + per_pair * pairs
    trials = float(trials_per_sp) * spines * passes
    return ResourceEstimate(spines, passes, int(targets), candidates, pairs, trials, memory / GIB)


def _cgroup_headroom_bytes() -> float:
    """What this process's memory cgroup still allows (limit less usage), or inf without one."""
    for limit_path, usage_path in (
        ("/sys/fs/cgroup/memory.max", "/sys/fs/cgroup/memory.current"),  # cgroup v2
        ("/sys/fs/cgroup/memory/memory.limit_in_bytes",
         "/sys/fs/cgroup/memory/memory.usage_in_bytes"),  # v1
    ):  # fmt: skip
        try:
            with open(limit_path) as fh:
                text = fh.read().strip()
            with open(usage_path) as fh:
                usage = float(fh.read().strip())
        except (OSError, ValueError):
            continue
        if text == "max" or float(text) >= 2.0**60:  # no limit set
            return math.inf
        return max(float(text) - usage, 0.0)
    return math.inf


def available_memory_gb() -> float:
    """The memory available now, GiB: ``MemAvailable`` (else free pages), and no more than the
    memory cgroup (a container's or a batch job's limit) still allows."""
    free = math.inf
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    free = float(line.split()[1]) * 1024
                    break
    except OSError:
        pass
    if free == math.inf:
        try:
            free = float(os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE"))
        except (ValueError, OSError, AttributeError):  # pragma: no cover - not a POSIX system
            pass
    return min(free, _cgroup_headroom_bytes()) / GIB


def check_memory(estimate: ResourceEstimate, max_memory_gb: float | None) -> None:
    """One-line ``InputError`` when the estimate exceeds the limit (default: what is available)."""
    limit = available_memory_gb() if max_memory_gb is None else float(max_memory_gb)
    if not (math.isfinite(estimate.memory_gb) and estimate.memory_gb <= limit):
        source = "the memory available" if max_memory_gb is None else "{name}"
        raise ParameterError("max_memory_gb", text=(
            f"the allocation would need about {estimate.memory_gb:.3g} GiB, above {source} "
            f"({limit:.3g} GiB): {estimate.describe()}; use a smaller field or a sparser "
            "catalogue, or raise {name}"
        ))  # fmt: skip
