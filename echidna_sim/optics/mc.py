"""Monte Carlo rays: the independent check of ``frd`` and ``aperture`` (they agree within 0.5%).

Nothing here shares code with the quadratures.  FRD: rays drawn uniformly over the pupil annulus
(sine condition) are 3-D unit vectors about the chief ray, rotated explicitly into the frame of the
tilted fibre; their angle to the fibre axis is given a random azimuth (scrambling), a 2-D Gaussian
kick (intrinsic FRD) and tested against the collimator's cone.  Aperture: each photon is a Moffat
draw (inverse CDF) plus the exact intercept of its pupil ray with the defocused plane
(``defocus * tan(u)``, not the uniform annulus of the quadrature), plus the fibre's offset, and is
collected when it lands inside the core.
"""

from __future__ import annotations

import numpy as np

__all__ = ["mc_frd_throughput", "mc_aperture_throughput"]


def _pupil_directions(rng, n, focal_ratio, obstruction):
    """Unit ray vectors about the chief ray (+z): uniform in sin(u)^2 and azimuth."""
    na = 1.0 / (2.0 * focal_ratio)
    s = np.sqrt(rng.uniform((obstruction * na) ** 2, na * na, n))
    psi = rng.uniform(0.0, 2.0 * np.pi, n)
    c = np.sqrt(1.0 - s * s)
    return np.stack([s * np.cos(psi), s * np.sin(psi), c], axis=1), s


def mc_frd_throughput(
    theta, focal_ratio, obstruction, collimator_focal_ratio, sigma, n_rays, rng, chunk=500_000
):
    """(throughput, standard error) for one tilt theta (rad) from ``n_rays`` rays."""
    beta = np.arcsin(1.0 / (2.0 * collimator_focal_ratio))
    # fibre axis tilted by theta about y; the rotation takes the axis to +z
    ct, st = np.cos(theta), np.sin(theta)
    rot = np.array([[ct, 0.0, -st], [0.0, 1.0, 0.0], [st, 0.0, ct]])
    hits, done = 0, 0
    while done < n_rays:
        m = min(chunk, n_rays - done)
        d, _ = _pupil_directions(rng, m, focal_ratio, obstruction)
        local = d @ rot.T
        phi = np.arccos(np.clip(local[:, 2], -1.0, 1.0))
        chi = rng.uniform(0.0, 2.0 * np.pi, m)
        vx = phi * np.cos(chi) + sigma * rng.standard_normal(m)
        vy = phi * np.sin(chi) + sigma * rng.standard_normal(m)
        hits += int(np.count_nonzero(vx * vx + vy * vy < beta * beta))
        done += m
    p = hits / n_rays
    return p, float(np.sqrt(p * (1.0 - p) / n_rays))


def mc_aperture_throughput(
    defocus_um,
    *,
    focal_ratio,
    obstruction,
    core_diameter_um,
    seeing_fwhm_um,
    moffat_beta,
    offset_um=0.0,
    n_rays,
    rng,
    chunk=500_000,
):
    """(throughput, standard error) for one defocus (um) and fibre offset (um)."""
    alpha = seeing_fwhm_um / (2.0 * np.sqrt(2.0 ** (1.0 / moffat_beta) - 1.0))
    radius = 0.5 * core_diameter_um
    hits, done = 0, 0
    while done < n_rays:
        m = min(chunk, n_rays - done)
        q = rng.uniform(0.0, 1.0, m)
        r = alpha * np.sqrt((1.0 - q) ** (1.0 / (1.0 - moffat_beta)) - 1.0)
        a = rng.uniform(0.0, 2.0 * np.pi, m)
        d, _ = _pupil_directions(rng, m, focal_ratio, obstruction)
        x = r * np.cos(a) + defocus_um * d[:, 0] / d[:, 2] + offset_um
        y = r * np.sin(a) + defocus_um * d[:, 1] / d[:, 2]
        hits += int(np.count_nonzero(x * x + y * y < radius * radius))
        done += m
    p = hits / n_rays
    return p, float(np.sqrt(p * (1.0 - p) / n_rays))
