"""Tilt losses of a fibre: FRD, defocus, and what they cost in S/N and survey speed (section 6).

``OpticsModel`` ties an ``OpticsPreset`` to the kernels: the FRD throughput of ``frd``, the tip's
drop ``L (1 - cos theta)`` below the untilted focal surface (the tip moves on a sphere of radius
L about the pivot, r = L sin theta), the focus chosen for the whole field, and the aperture
throughput of ``aperture``.  Losses are relative to an untilted fibre in focus and centred.

Noise regimes (the S/N of a fibre at fixed exposure, relative to that reference):

* ``sky`` (default): sky-limited; the uniform sky fills the core whatever the defocus but loses the
  FRD light like the object, so S/N ~ eta_frd^(1/2) eta_ap.  The paper's ~3.2% S/N and ~6.5%
  survey-speed losses fit this regime (README, "Optics losses").
* ``background``: the noise does not depend on the fibre's losses (detector or scattered light),
  S/N ~ eta_frd eta_ap.
* ``source``: the object's own photon noise, S/N ~ (eta_frd eta_ap)^(1/2).

In all three the exposure time to a fixed S/N goes as 1 / (S/N factor)^2, so the survey-speed
factor is the square of the S/N factor.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.interpolate import PchipInterpolator
from scipy.optimize import minimize_scalar

from allocator.errors import InputError
from echidna_sim.optics.aperture import aperture_throughput
from echidna_sim.optics.frd import frd_throughput
from echidna_sim.optics.preset import NOISE_REGIMES, OpticsPreset

__all__ = ["OpticsModel", "sn_factor", "cubic_tilt_nodes", "optics_table"]

TABLE_NODES = 257  # tilt and defocus tables for whole fields (tests: within 1e-5 of direct)
FOCUS_SCAN = 65  # grid nodes of the global focus search


def sn_factor(eta_frd, eta_ap, regime: str):
    """S/N at fixed exposure relative to the lossless fibre, for relative throughputs."""
    eta_frd, eta_ap = np.asarray(eta_frd, float), np.asarray(eta_ap, float)
    if regime == "sky":
        return np.sqrt(eta_frd) * eta_ap
    if regime == "background":
        return eta_frd * eta_ap
    if regime == "source":
        return np.sqrt(eta_frd * eta_ap)
    raise InputError(f"noise regime must be one of {NOISE_REGIMES}, got {regime!r}")


def cubic_tilt_nodes(n: int = 64):
    """Gauss-Legendre nodes t in (0, 1) and weights of n(t) = 4 t (1 - t^2) (summing to 1)."""
    x, w = np.polynomial.legendre.leggauss(n)
    t = 0.5 * (x + 1.0)
    wt = 0.5 * w * 4.0 * t * (1.0 - t * t)
    return t, wt / wt.sum()


@dataclass(frozen=True)
class OpticsModel:
    preset: OpticsPreset

    # -- geometry ------------------------------------------------------------------------------
    def tilt_rad(self, tilt_fraction):
        """Angle of a spine whose tip is ``tilt_fraction`` of the patrol radius from home."""
        x = np.asarray(tilt_fraction, float) * self.preset.patrol_radius_mm / self.preset.length_mm
        if np.any(x > 1) or np.any(x < 0):
            raise InputError("tilt beyond the spine's reach")
        return np.arcsin(x)

    def drop_um(self, theta):
        """The tip's drop below the untilted focal surface, L (1 - cos theta), in um."""
        theta = np.asarray(theta, float)
        # 2 sin^2(theta / 2) = 1 - cos(theta), without the cancellation
        return 1e3 * self.preset.length_mm * 2.0 * np.sin(0.5 * theta) ** 2

    def check_reach(self, theta, what="tilt"):
        theta = np.asarray(theta, float)
        limit = self.preset.max_tilt_rad
        if np.any(~np.isfinite(theta)) or np.any(theta < 0):
            raise InputError(f"{what} must be finite and non-negative")
        if np.any(theta > limit * (1 + 1e-9)):
            worst = math.degrees(float(np.max(theta)))
            raise InputError(
                f"{what} {worst:.4g} deg is beyond the spine's reach "
                f"({math.degrees(limit):.4g} deg = asin({self.preset.patrol_radius_mm:g} / "
                f"{self.preset.length_mm:g}))"
            )

    # -- throughputs ---------------------------------------------------------------------------
    def frd(self, theta, sigma_rad=None, obstruction=None):
        p = self.preset
        return frd_throughput(
            theta,
            p.focal_ratio,
            p.obstruction if obstruction is None else obstruction,
            p.collimator_focal_ratio,
            p.frd_sigma_rad if sigma_rad is None else sigma_rad,
        )

    def aperture(self, defocus_um, offset_um=0.0, obstruction=None):
        p = self.preset
        return aperture_throughput(
            defocus_um,
            focal_ratio=p.focal_ratio,
            obstruction=p.obstruction if obstruction is None else obstruction,
            core_diameter_um=p.core_diameter_um,
            seeing_fwhm_um=p.seeing_fwhm_um,
            moffat_beta=p.moffat_beta,
            offset_um=offset_um,
        )

    def frd_table(self, theta_max, **kw):
        """A monotone interpolant of frd() on [0, theta_max] (for whole fields)."""
        p = self.preset
        na = 1.0 / (2.0 * p.focal_ratio)
        beta = math.asin(1.0 / (2.0 * p.collimator_focal_ratio))
        u0, u1 = math.asin(p.obstruction * na), math.asin(na)
        # without the FRD kernel the curve has kinks where the ring's edges cross the acceptance
        edges = (beta - u1, beta - u0, u1 - beta, u0 - beta, beta + u0, beta + u1)
        kinks = [k for k in edges if 0 < k < theta_max]
        nodes = np.unique(np.concatenate([np.linspace(0.0, theta_max, TABLE_NODES), kinks]))
        return PchipInterpolator(nodes, self.frd(nodes, **kw))

    def aperture_table(self, defocus_max_um, **kw):
        """A monotone interpolant of aperture() at zero offset on [0, defocus_max_um]."""
        nodes = np.linspace(0.0, max(defocus_max_um, 1e-6), TABLE_NODES)
        return PchipInterpolator(nodes, self.aperture(nodes, **kw))

    # -- focus ---------------------------------------------------------------------------------
    def focus_um(self, drop_um, mode=None, weights=None, aperture_table=None):
        """The focus (um below the untilted surface) for fibres whose tips drop by ``drop_um``.

        ``weights`` (default equal) are normalised here.  'home': 0; 'rms': the drop at the rms
        tilt angle (to first order the mean drop, which minimises the rms defocus); 'best': the
        focus that maximises the weighted mean aperture throughput, found by a grid scan over
        [0, max drop] refined by bounded Brent search around the best node (so it is global).
        """
        mode = self.preset.mode if mode is None else mode
        drop = np.asarray(drop_um, float)
        if mode == "home" or drop.size == 0:
            return 0.0
        w = np.ones(drop.shape) if weights is None else np.asarray(weights, float)
        w = w / w.sum()
        length_um = 1e3 * self.preset.length_mm
        # drop = 2 L sin^2(theta/2): invert to angles for the rms tilt
        theta = 2.0 * np.arcsin(np.sqrt(np.clip(drop / (2.0 * length_um), 0.0, 1.0)))
        theta_rms = math.sqrt(float(np.sum(w * theta * theta)))
        rms_focus = float(self.drop_um(theta_rms))
        if mode == "rms":
            return rms_focus
        top = float(drop.max())
        if top <= 0:
            return 0.0
        table = aperture_table or self.aperture_table(top)

        def neg_mean(z):
            return -float(np.sum(w * table(np.abs(drop - z))))

        grid = np.linspace(0.0, top, FOCUS_SCAN)
        k = int(np.argmin([neg_mean(z) for z in grid]))
        lo, hi = grid[max(k - 1, 0)], grid[min(k + 1, FOCUS_SCAN - 1)]
        res = minimize_scalar(neg_mean, bounds=(lo, hi), method="bounded", options={"xatol": 1e-3})
        return float(res.x) if res.fun <= neg_mean(grid[k]) else float(grid[k])


def optics_table(preset, theta, focus_mode=None) -> dict:
    """FRD, defocus and aperture throughput for tilts theta (rad), focus set for a cubic field."""
    model = OpticsModel(preset)
    model.check_reach(theta, "tilt_deg")
    t_nodes, w_nodes = cubic_tilt_nodes()
    field_drop = model.drop_um(model.tilt_rad(t_nodes))
    ap_tab = model.aperture_table(float(model.drop_um(preset.max_tilt_rad)))
    mode = focus_mode or preset.mode
    focus = model.focus_um(field_drop, mode=mode, weights=w_nodes, aperture_table=ap_tab)
    frd = np.atleast_1d(model.frd(theta))
    frd0 = float(model.frd(0.0))
    defocus = np.atleast_1d(model.drop_um(theta)) - focus
    ap = np.atleast_1d(model.aperture(np.abs(defocus)))
    ap0 = float(model.aperture(0.0))
    sn = sn_factor(frd / frd0, ap / ap0, preset.regime)
    rows = [
        {
            "tilt_deg": float(math.degrees(th)),
            "tilt_fraction": float(preset.length_mm * math.sin(th) / preset.patrol_radius_mm),
            "frd_throughput": float(frd[i]),
            "defocus_um": float(defocus[i]),
            "defocus_throughput": float(ap[i]),
            "relative_throughput": float(frd[i] / frd0 * ap[i] / ap0),
            "sn_loss": float(1.0 - sn[i]),
            "speed_loss": float(1.0 - sn[i] ** 2),
        }
        for i, th in enumerate(np.atleast_1d(theta))
    ]
    return {
        "optics": preset.to_dict(),
        "focus_mode": mode,
        "focus_um": focus,
        "focus_note": "focus set for a field of tilts n(t) = 4t(1-t^2) over the spine's reach",
        "max_tilt_deg": math.degrees(preset.max_tilt_rad),
        "frd_throughput_untilted": frd0,
        "aperture_throughput_in_focus": ap0,
        "noise_regime": preset.regime,
        "tilts": rows,
    }
