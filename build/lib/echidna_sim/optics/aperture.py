"""Aperture (fibre-entrance) throughput of a defocused, seeing-blurred star (paper section 6).

The image on the fibre face is the seeing disc, a Moffat profile
``I(r) ~ (1 + r^2 / alpha^2)^-beta`` with ``FWHM = 2 alpha sqrt(2^(1/beta) - 1)``, convolved with
the geometric defocus blur: a converging beam of working focal ratio N cut by a plane ``defocus``
from its focus fills an annulus: the ray at polar angle u lands ``|defocus| tan(u)`` from the
centre, and the rays are uniform in sin(u)^2 over ``[(obstruction NA)^2, NA^2]``, NA = 1/(2N) (the
aplanatic pupil of ``frd``), so the annulus is not quite uniformly lit (the paraxial disc of
diameter defocus/N is the small-NA limit).  A fibre core of diameter D centred ``offset`` from the
star collects the fraction of that image inside it.

Lengths in micrometres here (the natural unit of the focal plane).
"""

from __future__ import annotations

import numpy as np
from scipy.interpolate import CubicSpline

__all__ = [
    "moffat_alpha",
    "moffat_enclosed",
    "moffat_offset_enclosed",
    "blur_radii_um",
    "aperture_throughput",
]

N_TAU = 64
N_BLUR = 32
S_TABLE = 4097  # nodes of the offset-Moffat spline (tests: within 1e-9 of the direct kernel)


def moffat_alpha(fwhm: float, beta: float) -> float:
    """Moffat core width alpha for a FWHM and beta (> 1)."""
    return fwhm / (2.0 * np.sqrt(2.0 ** (1.0 / beta) - 1.0))


def moffat_enclosed(r, alpha, beta):
    """Fraction of a centred Moffat inside radius r: 1 - (1 + r^2/alpha^2)^(1 - beta)."""
    r = np.asarray(r, float)
    return 1.0 - (1.0 + (r / alpha) ** 2) ** (1.0 - beta)


def moffat_offset_enclosed(s, radius, alpha, beta, n=N_TAU):
    """Fraction of a Moffat centred at distance s from the centre of a disc of ``radius`` inside it.

    In polar coordinates about the star the disc covers, at radius r, the arc fraction
    ``acos((r^2 + s^2 - R^2) / (2 r s)) / pi`` for |R - s| < r < R + s and all of the circle for
    r < R - s.  The first part is the closed-form enclosed fraction; the second a Gauss-Legendre
    integral in tau, r = c - h cos(tau), which absorbs the square-root ends.
    """
    s = np.asarray(s, float)
    flat = s.ravel()
    out = np.where(flat < radius, moffat_enclosed(np.abs(radius - flat), alpha, beta), 0.0)
    x, w = np.polynomial.legendre.leggauss(n)
    tau = 0.5 * np.pi * (x + 1.0)
    wt = 0.5 * np.pi * w
    pos = flat > 1e-9 * radius
    if np.any(pos):
        sp = flat[pos][:, None]
        r1, r2 = np.abs(radius - sp), radius + sp
        c, h = 0.5 * (r1 + r2), 0.5 * (r2 - r1)
        r = c - h * np.cos(tau)[None, :]
        arc = np.arccos(np.clip((r * r + sp * sp - radius * radius) / (2.0 * r * sp), -1, 1))
        pdf = 2.0 * (beta - 1.0) * r / alpha**2 * (1.0 + (r / alpha) ** 2) ** (-beta)
        out[pos] += np.sum(arc / np.pi * pdf * h * np.sin(tau)[None, :] * wt[None, :], axis=1)
    return out.reshape(s.shape)


def blur_radii_um(defocus_um, focal_ratio, obstruction):
    """(inner, outer) radii of the geometric defocus blur, um: |defocus| tan(u) at the edges."""
    na = 1.0 / (2.0 * focal_ratio)
    d = np.abs(np.asarray(defocus_um, float))
    s_in = obstruction * na
    return d * s_in / np.sqrt(1.0 - s_in * s_in), d * na / np.sqrt(1.0 - na * na)


def aperture_throughput(
    defocus_um,
    *,
    focal_ratio,
    obstruction,
    core_diameter_um,
    seeing_fwhm_um,
    moffat_beta,
    offset_um=0.0,
    n=N_BLUR,
):
    """Fraction of the star's light entering the fibre core, per element of defocus/offset.

    The blur is integrated with Gauss-Legendre nodes in sin(u)^2 (the pupil's uniform measure)
    and, when the fibre is off centre, in the azimuth; each node's image centre is a Moffat at
    that distance.
    """
    defocus_um, offset_um = np.broadcast_arrays(
        np.asarray(defocus_um, float), np.asarray(offset_um, float)
    )
    shape = defocus_um.shape
    d, o = defocus_um.ravel(), offset_um.ravel()
    alpha = moffat_alpha(seeing_fwhm_um, moffat_beta)
    radius = 0.5 * core_diameter_um
    _, r_out = blur_radii_um(d, focal_ratio, obstruction)
    x, w = np.polynomial.legendre.leggauss(n)
    na = 1.0 / (2.0 * focal_ratio)
    s2 = (obstruction * na) ** 2 + (na * na - (obstruction * na) ** 2) * 0.5 * (x + 1.0)
    rho = np.abs(d)[:, None] * np.sqrt(s2 / (1.0 - s2))[None, :]  # (F, n): |d| tan(u)
    wq = 0.5 * w
    if not np.any(o):
        ee = moffat_offset_enclosed(rho, radius, alpha, moffat_beta)
        return (ee @ wq).reshape(shape)
    # off centre: the offset Moffat fraction is tabulated once in s (a smooth function) and
    # splined, so each fibre costs n x n spline evaluations, not n x n x N_TAU kernel ones
    psi = 0.5 * np.pi * (x + 1.0)
    wp = 0.5 * w
    s_max = float(np.max(o + r_out)) * (1.0 + 1e-9) + 1e-9
    s_nodes = np.linspace(0.0, s_max, S_TABLE)
    ee_of_s = CubicSpline(s_nodes, moffat_offset_enclosed(s_nodes, radius, alpha, moffat_beta))
    out = np.empty(d.size)
    for k0 in range(0, d.size, 4096):
        sl = slice(k0, k0 + 4096)
        dx = o[sl, None, None] + rho[sl, :, None] * np.cos(psi)[None, None, :]
        dy = rho[sl, :, None] * np.sin(psi)[None, None, :]
        out[sl] = np.einsum("fij,i,j->f", ee_of_s(np.hypot(dx, dy)), wq, wp)
    return out.reshape(shape)
