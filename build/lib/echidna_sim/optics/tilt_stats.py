"""Tilt distributions against the paper's cubic n(t) = 4 t (1 - t^2) (section 6, Figure 6).

For the cubic: mean 8/15 = 0.533, rms 1/sqrt(3) = 0.577, median sqrt(1 - 1/sqrt(2)) = 0.541 (the
paper says the median is 0.577 too; it is not), CDF 2 t^2 - t^4.  The goodness of fit is a
chi-square over equal-width bins (no free parameter) and a Kolmogorov-Smirnov test; the family
n(t) = 2 (k + 1) t (1 - t^2)^k, which is the cubic at k = 1, is fitted by maximum likelihood
(k + 1 = -n / sum(log(1 - t^2)), standard error (k + 1) / sqrt(n)).
"""

from __future__ import annotations

import math

import numpy as np
from scipy import stats

__all__ = ["CUBIC", "cubic_cdf", "cubic_pdf", "tilt_summary", "cubic_fit"]

CUBIC = {
    "mean": 8.0 / 15.0,
    "rms": 1.0 / math.sqrt(3.0),
    "median": math.sqrt(1.0 - 1.0 / math.sqrt(2.0)),
    # rms of t^2 about its mean: defocus ~ t^2, so this is the rms defocus over the maximum drop
    "rms_t2": math.sqrt(1.0 / 6.0 - 1.0 / 9.0),
}


def cubic_pdf(t):
    t = np.asarray(t, float)
    return 4.0 * t * (1.0 - t * t)


def cubic_cdf(t):
    t = np.clip(np.asarray(t, float), 0.0, 1.0)
    return 2.0 * t * t - t**4


def tilt_summary(t) -> dict:
    t = np.asarray(t, float)
    if t.size == 0:
        return {"n": 0, "mean": None, "rms": None, "median": None, "max": None}
    return {
        "n": int(t.size),
        "mean": float(t.mean()),
        "rms": float(np.sqrt(np.mean(t * t))),
        "median": float(np.median(t)),
        "max": float(t.max()),
    }


def cubic_fit(t, bins: int = 20) -> dict:
    """Goodness of fit of the cubic to tilts t in [0, 1], and the fitted exponent k."""
    t = np.asarray(t, float)
    n = t.size
    if n < 10:
        return {"n": int(n), "note": "fewer than 10 fibres: no fit"}
    edges = np.linspace(0.0, 1.0, bins + 1)
    observed = np.histogram(np.clip(t, 0.0, 1.0), edges)[0].astype(float)
    expected = n * np.diff(cubic_cdf(edges))
    # merge bins with fewer than 5 expected into their neighbour (the usual chi-square rule)
    o_m, e_m, o_acc, e_acc = [], [], 0.0, 0.0
    for o, e in zip(observed, expected, strict=True):
        o_acc, e_acc = o_acc + o, e_acc + e
        if e_acc >= 5:
            o_m.append(o_acc)
            e_m.append(e_acc)
            o_acc = e_acc = 0.0
    if e_acc > 0 and e_m:
        o_m[-1] += o_acc
        e_m[-1] += e_acc
    o_m, e_m = np.array(o_m), np.array(e_m)
    chi2 = float(np.sum((o_m - e_m) ** 2 / e_m))
    dof = max(len(o_m) - 1, 1)
    ks = stats.kstest(np.clip(t, 0.0, 1.0), cubic_cdf)
    log1m = float(np.sum(np.log1p(-(np.clip(t, 0.0, 1.0 - 1e-12) ** 2))))
    k1 = -n / log1m if log1m < 0 else math.inf  # all tilts zero: no finite exponent
    finite = math.isfinite(k1)
    return {
        "n": int(n),
        "bins": int(len(o_m)),
        "chi2": chi2,
        "dof": int(dof),
        "chi2_per_dof": chi2 / dof,
        "chi2_p_value": float(stats.chi2.sf(chi2, dof)),
        "ks_statistic": float(ks.statistic),
        "ks_p_value": float(ks.pvalue),
        "k_fit": k1 - 1.0 if finite else None,
        "k_fit_error": k1 / math.sqrt(n) if finite else None,
    }
