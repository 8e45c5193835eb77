"""Mock target catalogues with the paper's counts (section 3), generated with no data download.

``desi_mock``: a 3 x 3 deg DESI field (the paper's piece of the ADDGALS/LasDamas light cone) with
21800 ELGs (1 observation), 3249 LRGs (2), 1440 Ly-alpha QSO candidates (one observation on every
pass until observed; 540 = 37.5% are good and need every pass, the rest need nothing after the
first) and 900 tracer QSOs (1): 32798 desired observations in 5 passes, as the paper counts.

Clustering and priorities are our choice, as the paper's mock cannot be downloaded and it gives
neither.  ELGs and LRGs trace one log-normal field, w_ELG(theta) = 0.001 (theta / 1 deg)^-0.8
(0.026 at 1 arcmin: weak in projection, as for a sample spread over 0.6 < z < 1.6) with LRG bias
1.6 (w_LRG ~ 2.6 w_ELG); QSOs are Poisson, as the paper places them.  PRIORITY (a merit factor):
ELG 1, LRG 1.4, Ly-alpha 1.9, tracer QSO 1.5, in the paper's order (QSOs, LRGs, ELGs).
The amplitude and the priorities were picked by a small scan on a 1.5 deg field that looked at
both geometries' class yields (README, "Mock catalogues"), so the agreement with the paper's
Table 1 is partly by construction: five numbers were tuned against its ten.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .catalog import Catalog
from .mocks import gaussian_field, points_from_field, power_law_w, thomas_points, uniform_points
from .sky import Pointing, mm_to_sky

__all__ = [
    "MockCatalog",
    "mock_table",
    "DESI_MOCK",
    "desi_mock",
    "FOURMOST_HIGH",
    "FOURMOST_LOW",
    "fourmost_mock",
]

# Measured on the full 3 x 3 deg field, 1e5 trials (README, "Measured: Table 1"); (LRG, Ly-alpha)
# -> Echidna - theta-phi gains in total / Ly-alpha, theta-phi LRG yield: (1.3, 2.0) +5.91 / +9.25,
# 84.3; (4/3, 1.9) +5.86 / +11.06, 95.7; (1.4, 1.9) +5.90 / +11.75, 97.3; (1.5, 1.8) +5.71 /
# +14.50, 98.4 (paper: +5.11 / +13.48, 89.1).  Kept: (1.4, 1.9), the one with both gains within
# 2 points; no choice puts the LRG yields within 3 points together with the Ly-alpha gain.
PRIO_ELG, PRIO_LRG, PRIO_LYA, PRIO_QSO = 1.0, 1.4, 1.9, 1.5
# class: (targets, NUMOBS, PRIORITY)
DESI_MOCK = {
    "ELG": (21800, 1, PRIO_ELG),
    "LRG": (3249, 2, PRIO_LRG),
    "LYA": (1440, None, PRIO_LYA),  # NUMOBS = passes until the first observation tells
    "QSO": (900, 1, PRIO_QSO),
}
LYA_GOOD_FRACTION = 0.375  # 540 of 1440
DESI_FIELD_DEG = 3.0
ELG_W_AT_1DEG = 0.001
LRG_BIAS = 1.6


@dataclass(frozen=True)
class MockCatalog:
    """A catalogue plus what the survey learns only by observing (its strategy's outcomes).

    ``lya_good``: (T,) True for Ly-alpha candidates that turn out good (they need every pass);
    ``lya``: (T,) True for all Ly-alpha candidates.  ``desired`` is the true number of
    observations wanted (good Ly-alpha: every pass; bad: 1), which the yields are measured
    against; ``catalog.numobs`` is what the survey assumes before observing.
    """

    catalog: Catalog
    lya: np.ndarray
    lya_good: np.ndarray
    desired: np.ndarray


def desi_mock(field_mm: float, mm_per_deg: float, passes: int, seed: int) -> MockCatalog:
    """The DESI mock for a square field of side ``field_mm`` (same seed, same catalogue).

    The counts are the paper's on a 3 x 3 deg field; another field scales them by its area.
    """
    rng = np.random.default_rng(np.random.SeedSequence([seed, 6]))
    area = (field_mm / (DESI_FIELD_DEG * mm_per_deg)) ** 2
    count = {k: int(round(v[0] * area)) for k, v in DESI_MOCK.items()}
    g = gaussian_field(rng, field_mm, power_law_w(ELG_W_AT_1DEG), mm_per_deg, grid=256)
    parts = {
        "ELG": points_from_field(rng, count["ELG"], field_mm, g, 1.0),
        "LRG": points_from_field(rng, count["LRG"], field_mm, g, LRG_BIAS),
        "LYA": uniform_points(rng, count["LYA"], field_mm),
        "QSO": uniform_points(rng, count["QSO"], field_mm),
    }
    xy = np.concatenate(list(parts.values()))
    cls = np.concatenate([np.full(len(v), k) for k, v in parts.items()]).astype(str)
    numobs = np.concatenate(
        [
            np.full(len(v), passes if DESI_MOCK[k][1] is None else DESI_MOCK[k][1], np.int32)
            for k, v in parts.items()
        ]
    )
    priority = np.concatenate([np.full(len(v), DESI_MOCK[k][2]) for k, v in parts.items()])
    n = len(xy)
    lya = cls == "LYA"
    good = np.zeros(n, bool)
    n_good = int(round(LYA_GOOD_FRACTION * count["LYA"]))
    good[rng.choice(np.flatnonzero(lya), size=n_good, replace=False)] = True
    desired = np.where(lya & ~good, 1, numobs).astype(np.int32)
    cat = Catalog(
        targetid=np.arange(1, n + 1, dtype=np.int64),
        x_mm=xy[:, 0].copy(),
        y_mm=xy[:, 1].copy(),
        priority=priority,
        numobs=numobs,
        cls=cls,
        target_type=np.zeros(n, np.int16),
        source="desi-mock",
    )
    return MockCatalog(cat, lya, good, desired)


# 4MOST (section 3): the paper gives only the totals and the samples' names; the breakdown below
# is ours, every count and NUMOBS chosen so the totals are exact.  High latitude: 21551 LR targets
# needing 35289 observations, 2189 HR needing 13937; low latitude: 48633 LR needing one each,
# 2567 HR needing 15669.  HR targets need re-observation on (almost) every tile: with 6 tiles the
# HR totals need 7 for some targets (13937 > 6 x 2189), which can never be completed, as the
# paper's HR yields (78.9%, 71.2%) allow.
# The sample sizes follow from Table 2 itself: a type's yield is the observation-weighted mean of
# its samples' yields.  HR: 78.9 = f 86.7 + (1 - f) 78.7 puts f = 2.5% (1-4% with the rounding) of
# the HR observations in Halo HR.  LR: 85.3 against samples at 94.5-97.3 needs the cluster galaxies
# (46.6%) and the disc sample (82.0%) to carry about a third of the observations; with our yields
# (clusters 46%, disc 91%) that is 6000 cluster galaxies and 6600 disc observations, measured on a
# 2.5 deg field (README).  Priorities follow the paper's account: AGN and the halo samples first,
# the bulk samples last, and HR before LR.  HR and LR targets never compete for a spine, only
# through collisions between neighbours, and an HR target's first observation carries
# 0.75^5 of its weight: at PRIORITY 1.5 the LR neighbours win and the HR yield is 72.5% on a
# 2.5 deg field (77.2% with no LR targets at all; bound 78.9%), at 30 (an HR first observation
# outweighs any LR one about five times) 76.2%, at 100 76.9%.  The paper's HR yields, at its
# bound, need HR to come first (README).
HR_PRIORITY = 30.0
# sample: (spine type, [(targets, NUMOBS), ...], PRIORITY, spatial model)
FOURMOST_HIGH = {
    "AGN": ("LR", [(4000, 2)], 1.5, "poisson"),
    "BAO": ("LR", [(8000, 1)], 1.0, "lognormal"),
    "Clusters": ("LR", [(6000, 1)], 1.0, "thomas"),
    "Halo LR": ("LR", [(2000, 3)], 1.2, "poisson"),
    "Disk LR": ("LR", [(1000, 6), (200, 3)], 1.0, "gradient"),
    "Other LR": ("LR", [(13, 1), (338, 2)], 1.0, "poisson"),
    "Halo HR": ("HR", [(56, 6)], HR_PRIORITY, "poisson"),
    "Disk HR": ("HR", [(1330, 6), (803, 7)], HR_PRIORITY, "gradient"),
}
FOURMOST_LOW = {
    "Disk LR": ("LR", [(48633, 1)], 1.0, "gradient"),
    "Disk HR": ("HR", [(2300, 6), (267, 7)], HR_PRIORITY, "gradient"),
}
FOURMOST_FIELD_DEG = 5.0
# rich X-ray clusters of ~64 members, 1' wide: 3.75 per deg^2 for 6000 members on 5 x 5 deg
CLUSTER_MEMBERS = 64
CLUSTER_SIGMA_ARCMIN = 1.0
# low latitude: density rising towards the plane, LR e-folding per 4 deg (a factor 3.5 across
# 5 deg; 2 deg, a factor 12, left the LR yield at 78% against the paper's 92.9%), HR per 2 deg
# (the one number fitted to the table: with 4 deg the HR yield is 6 points above the paper's
# 71.2%, README); high latitude: a gentle 1.5 per 5 deg for the disc samples
GRADIENT_EFOLD_DEG = {
    "low": {"Disk LR": 4.0, "Disk HR": 2.0},
    "high": {"Disk LR": 12.0, "Disk HR": 12.0},
}


def fourmost_mock(
    field_mm: float, mm_per_deg: float, latitude: str, seed: int, type_names=("LR", "HR")
) -> MockCatalog:
    """A 4MOST test catalogue: ``latitude`` 'high' or 'low' (counts exact on 5 x 5 deg)."""
    table = {"high": FOURMOST_HIGH, "low": FOURMOST_LOW}[latitude]
    rng = np.random.default_rng(np.random.SeedSequence([seed, 4, 0 if latitude == "high" else 1]))
    area = (field_mm / (FOURMOST_FIELD_DEG * mm_per_deg)) ** 2
    half = 0.5 * field_mm

    def ramp(efold_deg):  # density in (0, 1], rising with y (towards the Galactic plane)
        efold_mm = efold_deg * mm_per_deg
        return lambda x, y: np.exp((np.asarray(y) - half) / efold_mm) + 0.0 * np.asarray(x)

    g = gaussian_field(rng, field_mm, power_law_w(ELG_W_AT_1DEG), mm_per_deg, grid=256)
    xy, cls, numobs, prio, ttype = [], [], [], [], []
    for name, (stype, groups, priority, model) in table.items():
        n_obs = np.concatenate([np.full(int(round(n * area)), k, np.int32) for n, k in groups])
        n = n_obs.size
        if model == "poisson":
            pts = uniform_points(rng, n, field_mm)
        elif model == "gradient":
            pts = uniform_points(rng, n, field_mm, ramp(GRADIENT_EFOLD_DEG[latitude][name]))
        elif model == "lognormal":
            pts = points_from_field(rng, n, field_mm, g, 1.0)
        else:  # thomas: a very clustered sample
            n_parents = max(int(round(n / CLUSTER_MEMBERS)), 1)
            sigma = CLUSTER_SIGMA_ARCMIN / 60.0 * mm_per_deg
            pts = thomas_points(rng, n, field_mm, n_parents, sigma)
        xy.append(pts)
        cls.append(np.full(n, name))
        numobs.append(n_obs)
        prio.append(np.full(n, priority))
        ttype.append(np.full(n, type_names.index(stype), np.int16))
    xy = np.concatenate(xy)
    n = len(xy)
    numobs = np.concatenate(numobs)
    cat = Catalog(
        targetid=np.arange(1, n + 1, dtype=np.int64),
        x_mm=xy[:, 0].copy(),
        y_mm=xy[:, 1].copy(),
        priority=np.concatenate(prio),
        numobs=numobs,
        cls=np.concatenate(cls).astype(str),
        target_type=np.concatenate(ttype),
        source=f"4most-{latitude}",
    )
    none = np.zeros(n, bool)
    return MockCatalog(cat, none, none, numobs.copy())


def mock_table(
    mock: MockCatalog, type_names, plate_scale_mm_per_arcsec, ra0_deg, dec0_deg,
    radial_polynomial_mm=None,
):  # fmt: skip
    """The mock as a survey target table (astropy): TARGETID, RA, DEC (``allocator.sky``'s
    projection about RA_CEN/DEC_CEN, kept in the metadata so ``read_catalog`` projects it back
    exactly), PRIORITY, NUMOBS (what a survey plans with), CLASS, SPINE_TYPE, and NUMOBS_TRUE
    (what it turns out to
    need; for Ly-alpha candidates known only after their first observation)."""
    from astropy.table import Table

    c = mock.catalog
    centre = Pointing(float(ra0_deg) % 360.0, float(dec0_deg))
    ra, dec = mm_to_sky(
        c.x_mm, c.y_mm, centre, plate_scale_mm_per_arcsec, radial_polynomial_mm or None
    )
    t = Table(
        {
            "TARGETID": c.targetid,
            "RA": ra,
            "DEC": dec,
            "PRIORITY": c.priority,
            "NUMOBS": c.numobs.astype(np.int32),
            "CLASS": c.cls,
            "SPINE_TYPE": np.asarray(type_names)[c.target_type],
            "NUMOBS_TRUE": mock.desired.astype(np.int32),
        }
    )
    t["RA"].unit = t["DEC"].unit = "deg"
    t.meta["RA_CEN"] = float(ra0_deg)
    t.meta["DEC_CEN"] = float(dec0_deg)
    t.meta["SOURCE"] = c.source
    return t
