"""Geometric focal ratio degradation of a tilted fibre (paper section 6; docs/model.md, "Optics").

The beam.  The telescope pupil is uniformly illuminated, with a central obstruction of linear
ratio ``obstruction``, and focused aplanatically (sine condition), so the ray directions are
uniform in direction-cosine space over the annulus ``obstruction * NA <= sin(u) <= NA`` about the
chief ray, with ``NA = 1 / (2 N)`` (the working focal ratio N).

The fibre.  Its axis is tilted by theta from the chief ray.  A ray at polar angle u and azimuth psi
about the chief ray meets the fibre at angle phi to the axis,
``cos(phi) = cos(u) cos(theta) + sin(u) sin(theta) cos(psi)`` (exact, spherical law of cosines).
The fibre keeps phi and scrambles the azimuth, so the tilted cone leaves as a ring of angles
from |theta - u| to theta + u; its intrinsic FRD then blurs every output direction by a 2-D
Gaussian of ``sigma`` per axis in the plane of angles about the axis (phi as a vector), so a ray
that entered at phi leaves inside the angle beta with the Rice probability
``P(phi) = P(|phi e + g| < beta) = 1 - Q1(phi / sigma, beta / sigma)``, g ~ N(0, sigma^2 I).

The collimator accepts angles below beta, ``sin(beta) = 1 / (2 N_c)``.  The FRD throughput is the
pupil average of P.  With F(phi) the fraction of the pupil within phi of the fibre axis (the
sigma = 0 throughput for an acceptance phi), integration by parts gives
``T = integral of F(phi) p(phi) dphi`` with ``p = -dP/dphi =
(beta / sigma^2) exp(-(phi - beta)^2 / (2 sigma^2)) ive(1, phi beta / sigma^2)`` (the derivative
of Marcum's Q; ``ive`` the scaled Bessel function), a smooth bump of width sigma about beta that
stays finite for any sigma.  Everything is in radians.
"""

from __future__ import annotations

import functools

import numpy as np
from scipy.special import ive

__all__ = ["numerical_aperture", "frd_throughput", "ring_fraction_within"]

N_GAUSS = 64  # Gauss-Legendre nodes per piece (tests: converged to 1e-9)
SIGMA_SPAN = 12.0  # p(phi) is integrated over beta +- 12 sigma (the rest is below 1e-30)


def numerical_aperture(focal_ratio: float) -> float:
    """NA = sin(u_max) = 1 / (2 N)."""
    return 1.0 / (2.0 * focal_ratio)


@functools.cache
def _cos_nodes(n: int):
    """Nodes and weights in tau on [0, pi] for x = c - h cos(tau): absorbs sqrt-type ends.
    Cached (read-only): the nodes are an eigenvalue problem, and a loss table needs hundreds."""
    x, w = np.polynomial.legendre.leggauss(n)
    tau = 0.5 * np.pi * (x + 1.0)
    nodes, weights = np.cos(tau), np.sin(tau) * 0.5 * np.pi * w
    nodes.flags.writeable = weights.flags.writeable = False
    return nodes, weights


def _cap_fraction(theta: float, phi, s0: float, s1: float, n: int = N_GAUSS):
    """Fraction of the pupil (sin u in [s0, s1], uniform in sin^2) within angle phi of the axis.

    phi is an array.  The azimuth integral is closed form: a ring at polar angle u lies inside the
    cap for the azimuths with cos(psi) > (cos(phi) - cos(u) cos(theta)) / (sin(u) sin(theta)).
    The integral over s = sin(u) is split where the ring starts or stops crossing the cap's rim
    (u = |phi - theta|, phi + theta), each piece on cos-substituted Gauss-Legendre nodes.
    """
    phi = np.atleast_1d(np.asarray(phi, float))
    cosn, wn = _cos_nodes(n)
    cuts = [np.full(phi.shape, s0), np.full(phi.shape, s1)]
    for u in (phi - theta, theta - phi, phi + theta):
        cuts.append(np.clip(np.sin(np.clip(u, 0.0, 0.5 * np.pi)), s0, s1))
    cuts = np.sort(np.stack(cuts, axis=-1), axis=-1)  # (P, 5)
    a, b = cuts[:, :-1, None], cuts[:, 1:, None]  # (P, 4, 1)
    c, h = 0.5 * (a + b), 0.5 * (b - a)
    s = c - h * cosn  # (P, 4, n)
    u = np.arcsin(s)
    ph = phi[:, None, None]
    if theta > 0:
        with np.errstate(divide="ignore", invalid="ignore"):
            arg = (np.cos(ph) - np.cos(u) * np.cos(theta)) / (s * np.sin(theta))
        frac = np.arccos(np.clip(np.nan_to_num(arg, nan=1.0), -1.0, 1.0)) / np.pi
    else:
        frac = (u < ph).astype(float)
    total = np.sum(frac * 2.0 * s * h * wn, axis=(1, 2))
    return total / (s1 * s1 - s0 * s0)


def ring_fraction_within(theta, beta, na, obstruction=0.0, n=N_GAUSS):
    """Fraction of the pupil's rays whose angle to a fibre axis tilted by theta is below beta.

    The intrinsic-FRD-free throughput; as a function of beta, the output angle CDF F.  theta may
    be an array (beta a scalar).
    """
    theta = np.abs(np.atleast_1d(np.asarray(theta, float)))
    out = np.array([_cap_fraction(float(th), beta, obstruction * na, na, n)[0] for th in theta])
    return out.reshape(theta.shape)


def _acceptance_density(phi, beta, sigma):
    """p(phi) = -dP/dphi for the Rice acceptance P (module docstring), stable for any sigma."""
    z = phi * beta / (sigma * sigma)
    # scipy's ive gives NaN beyond z ~ 1e9: there the asymptotic series is exact to 1e-27
    big = z > 1e6
    zb = np.where(big, z, 1.0)
    bessel = np.where(
        big, (1.0 - 3.0 / (8.0 * zb) - 15.0 / (128.0 * zb * zb)) / np.sqrt(2.0 * np.pi * zb), 0.0
    )
    bessel = np.where(big, bessel, ive(1, np.where(big, 0.0, z)))
    return beta / sigma**2 * np.exp(-((phi - beta) ** 2) / (2.0 * sigma * sigma)) * bessel


def frd_throughput(theta, focal_ratio, obstruction, collimator_focal_ratio, sigma, n=N_GAUSS):
    """Fraction of the fibre's light inside the collimator's acceptance, for tilts theta (rad).

    sigma (rad) is the intrinsic FRD kernel; 0 gives the pure geometric ring.  Otherwise
    ``integral F(phi) p(phi) dphi`` over beta +- 12 sigma, split where F has kinks (the ring's
    tangencies phi = |theta -+ u_in|, |theta -+ u_out|).
    """
    na = numerical_aperture(focal_ratio)
    s0, s1 = obstruction * na, na
    beta = float(np.arcsin(numerical_aperture(collimator_focal_ratio)))
    theta = np.asarray(theta, float)
    if sigma == 0:
        return ring_fraction_within(theta, beta, na, obstruction, n).reshape(theta.shape)
    lo, hi = max(0.0, beta - SIGMA_SPAN * sigma), beta + SIGMA_SPAN * sigma
    cosn, wn = _cos_nodes(n)
    u0, u1 = float(np.arcsin(s0)), float(np.arcsin(s1))
    out = np.empty(theta.size)
    for i, th in enumerate(np.abs(theta.ravel())):
        kinks = [abs(th - u0), th + u0, abs(th - u1), th + u1]
        edges = np.unique([lo, hi] + [k for k in kinks if lo < k < hi])
        a, b = edges[:-1, None], edges[1:, None]
        c, h = 0.5 * (a + b), 0.5 * (b - a)
        phi = (c - h * cosn).ravel()
        weight = (h * wn).ravel()
        f = _cap_fraction(float(th), phi, s0, s1, n)
        out[i] = np.sum(f * _acceptance_density(phi, beta, sigma) * weight)
        # p below lo is negligible; above hi F = 1 contributes P(hi) ~ 0 as well
    return out.reshape(theta.shape)
