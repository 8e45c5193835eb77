"""Yields: target completeness per class and in total, and fibre yield.

Target yield is observations made over observations desired, sum(min(NOBS, NUMOBS)) /
sum(NUMOBS), as the paper counts completeness; targets beyond every spine's reach stay in the
denominator. Fibre yield is allocated fibres over enabled fibres (spines x passes).
"""

from __future__ import annotations

import numpy as np

__all__ = ["yield_table"]


def yield_table(
    cls: np.ndarray,
    numobs: np.ndarray,
    nobs: np.ndarray,
    reachable: np.ndarray,
    target_type: np.ndarray,
    type_names,
    n_fibres_by_type: np.ndarray,
    n_alloc_by_type: np.ndarray,
) -> dict:
    """Per-class, per-spine-type and total yields (percent) with the counts behind them."""
    done = np.minimum(nobs, numobs)

    def row(sel):
        want = int(numobs[sel].sum())
        got = int(done[sel].sum())
        return {
            "targets": int(np.count_nonzero(sel)),
            "observations_desired": want,
            "observations_made": got,
            "target_yield_pct": 100.0 * got / want if want else float("nan"),
            "completed_targets": int(np.count_nonzero(sel & (nobs >= numobs))),
            "unreachable_targets": int(np.count_nonzero(sel & ~reachable)),
        }

    out = {"total": row(np.ones(cls.size, dtype=bool))}
    out["by_class"] = {str(c): row(cls == c) for c in np.unique(cls)}
    by_type = {}
    for t, name in enumerate(type_names):
        r = row(target_type == t)
        nf = int(n_fibres_by_type[t])
        r["fibres"] = nf
        r["fibres_allocated"] = int(n_alloc_by_type[t])
        r["fibre_yield_pct"] = 100.0 * n_alloc_by_type[t] / nf if nf else float("nan")
        by_type[name] = r
    out["by_spine_type"] = by_type
    nf = int(n_fibres_by_type.sum())
    out["total"]["fibres"] = nf
    out["total"]["fibres_allocated"] = int(n_alloc_by_type.sum())
    out["total"]["fibre_yield_pct"] = 100.0 * n_alloc_by_type.sum() / nf if nf else float("nan")
    return out
