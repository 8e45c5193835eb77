"""Clustered point sets for mock catalogues, generated with no data download.

* ``lognormal_points``: a log-normal density field whose points have a requested angular
  correlation w(theta) (a power law for galaxies).  The Gaussian field G has correlation
  ln(1 + w) (so that exp(G) has w), drawn by FFT on a periodic grid twice the field's side (so the
  field sees no wrap-around), and N points are placed exactly in proportion to exp(G) (a binomial
  process: the counts are exact, the clustering that of the field).
* ``thomas_points``: Neyman-Scott clusters with Gaussian profiles (a Thomas process): parents
  uniform, each of the N points given a random parent and a Gaussian offset of ``sigma``; its
  w(theta) is ``exp(-theta^2 / (4 sigma^2)) / (4 pi sigma^2 n_parents / area)``.
* ``density_gradient``: a multiplicative density ramp (low-latitude fields), applied by thinning.
* ``measured_w``: the Landy-Szalay estimator with pair counts from a k-d tree, for the tests.

All lengths in mm on the focal plane (the field is the square [-L/2, L/2]^2); angles enter only
through the caller's ``mm_per_deg``.  Every function takes the caller's ``numpy`` Generator.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

__all__ = [
    "power_law_w",
    "gaussian_field",
    "points_from_field",
    "lognormal_points",
    "thomas_points",
    "thomas_w",
    "uniform_points",
    "measured_w",
]


def power_law_w(amplitude_at_1deg: float, slope: float = 0.8):
    """w(theta) = A (theta / 1 deg)^-slope, theta in degrees."""

    def w(theta_deg):
        return amplitude_at_1deg * np.asarray(theta_deg, float) ** (-slope)

    return w


def uniform_points(rng, n, field_mm, weight=None):
    """n points uniform in the square, or with density proportional to ``weight(x, y)`` (<= 1)."""
    half = 0.5 * field_mm
    if weight is None:
        return rng.uniform(-half, half, size=(n, 2))
    out = np.empty((0, 2))
    while len(out) < n:
        xy = rng.uniform(-half, half, size=(2 * (n - len(out)) + 64, 2))
        keep = rng.uniform(size=len(xy)) < weight(xy[:, 0], xy[:, 1])
        out = np.concatenate([out, xy[keep]])
    return out[:n]


def gaussian_field(rng, field_mm, w_of_deg, mm_per_deg, grid=256):
    """A Gaussian field G on ``grid`` x ``grid`` cells of the square whose exp(G) has correlation
    w: G's correlation is ln(1 + w), its power the FFT of that on a periodic box twice the side
    (negative modes, a few of a power law's log, are clipped)."""
    m = 2 * grid
    cell = field_mm / grid
    k = np.fft.fftfreq(m) * m  # integer lags
    dx = np.minimum(np.abs(k), m - np.abs(k)) * cell
    r = np.hypot(dx[:, None], dx[None, :])
    r_deg = np.maximum(r, 0.5 * cell) / mm_per_deg
    power = np.clip(np.fft.fft2(np.log1p(w_of_deg(r_deg))).real, 0.0, None)
    noise = np.fft.fft2(rng.standard_normal((m, m)))
    return np.fft.ifft2(noise * np.sqrt(power)).real[:grid, :grid]


def points_from_field(rng, n, field_mm, g, bias=1.0, weight=None):
    """n points placed in proportion to exp(bias G) (times ``weight(x, y)``), uniform in cells.

    A bias b gives correlation exp(b^2 ln(1 + w)) - 1 ~ b^2 w: tracers of one field with
    different clustering strengths, as ELGs and LRGs are."""
    grid = g.shape[0]
    cell = field_mm / grid
    dens = np.exp(bias * (g - g.mean()))
    if weight is not None:
        centres = (np.arange(grid) + 0.5) * cell - 0.5 * field_mm
        dens = dens * weight(centres[:, None], centres[None, :])
    p = (dens / dens.sum()).ravel()
    cells = rng.choice(p.size, size=n, p=p)
    ix, iy = np.divmod(cells, grid)
    x = (ix + rng.uniform(size=n)) * cell - 0.5 * field_mm
    y = (iy + rng.uniform(size=n)) * cell - 0.5 * field_mm
    return np.column_stack([x, y])


def lognormal_points(rng, n, field_mm, w_of_deg, mm_per_deg, grid=256, weight=None):
    """n points in the square whose angular correlation is ``w_of_deg(theta_deg)``.

    ``grid`` cells per field side (the smallest scale resolved); ``weight(x, y)`` an optional
    extra density factor (a gradient).
    """
    g = gaussian_field(rng, field_mm, w_of_deg, mm_per_deg, grid)
    return points_from_field(rng, n, field_mm, g, 1.0, weight)


def thomas_points(rng, n, field_mm, n_parents, sigma_mm, weight=None):
    """n points in ``n_parents`` Gaussian clusters of width ``sigma_mm`` (periodic in the field)."""
    parents = uniform_points(rng, n_parents, field_mm, weight)
    which = rng.integers(0, n_parents, size=n)
    xy = parents[which] + sigma_mm * rng.standard_normal((n, 2))
    half = 0.5 * field_mm
    return (xy + half) % field_mm - half


def thomas_w(theta_mm, n_parents, sigma_mm, field_mm):
    """The Thomas process's pair correlation at separation ``theta_mm`` (excess over random)."""
    density = n_parents / field_mm**2
    return np.exp(-(np.asarray(theta_mm, float) ** 2) / (4 * sigma_mm**2)) / (
        4 * np.pi * sigma_mm**2 * density
    )


def measured_w(xy, field_mm, edges_mm, rng, n_random=None):
    """Landy-Szalay w in separation bins ``edges_mm`` for points in the square field."""
    n = len(xy)
    n_random = n_random or 2 * n
    rand = uniform_points(rng, n_random, field_mm)
    td, tr = cKDTree(xy), cKDTree(rand)
    dd = np.diff(td.count_neighbors(td, edges_mm)).astype(float)
    rr = np.diff(tr.count_neighbors(tr, edges_mm)).astype(float)
    dr = np.diff(td.count_neighbors(tr, edges_mm)).astype(float)
    dd /= n * (n - 1)
    rr /= n_random * (n_random - 1)
    dr /= n * n_random
    return (dd - 2 * dr + rr) / rr
