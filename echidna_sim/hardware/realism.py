"""How rough the simulated hardware is: a design's ``[realism]`` (its spines as built) and the
level at which it applies, ``ideal``, ``nominal`` or ``hardware`` (the default).

A design's ``[realism]`` describes its spines as hardware has them; the level chooses how much
of that the simulation applies:

* ``ideal``: none of it; the rigid seat, no scatter, no drift, no failures, the controller's own
  Gaussian metrology.  Results are those of the simulator before realism levels (byte for byte).
* ``nominal``: the same mechanism (the seat's Mindlin compliance, its threshold), with every
  spread, scatter, drift and failure rate at half the design's value: hardware as specified.
* ``hardware``: the design's values.

The physical causes (``echidna_sim/physics/field.py`` applies them in the MuJoCo contact):

* the seat's tangential (Mindlin) compliance: a steel ball pressed on a ceramic pad by ``N`` has
  a contact radius ``a = (3 N R / 4 E*)^(1/3)`` and slides as a whole once sheared by
  ``3 mu N / (16 G* a)``; the model is the linear spring ``k = 16/3 G* a`` reaching ``mu N``
  there.  In
  the fast return the seat first shears the contact elastically; the ball slips only once the
  shear force reaches ``mu N``, i.e. past a seat travel of ``mu N / k``, and springs back
  otherwise.  This is the drive's threshold (no motion below ~40% of full drive) and why the
  step grows roughly linearly above it;
* the driver's full drive as commissioned (``full_drive_scale`` times the design's amplitude):
  set, as an instrument's is, so that a nominal spine on its compliant seat steps the design's
  step (the threshold takes part of the design amplitude; ``stepsize.commissioned_drive_scale``
  derives it);
* the ball's rocking on that compliance is damped by the pivot (``rocking_damping_ratio`` of the
  mode ``k R^2`` against the spine's inertia): the ball's magnetic seat and the fibre;
* a friction coefficient that varies over the ball's surface (a seeded Gaussian random field in
  ball coordinates, ``friction_map_sigma`` rms, correlation length ``friction_map_length_um``
  on the ball) and from cycle to cycle (``friction_cycle_sigma``), piezo amplitude jitter per
  cycle (``amplitude_jitter_sigma``);
* per-axis piezo gains with a wider tail (``axis_gain_sigma``, log-normal, on top of the design's
  ``[spine.nonideal]`` spreads) and a slow drift of every direction's gain in time
  (``gain_drift_per_sqrt_hour``: a random walk of the log gain);
* the spines' balance: the counterweight's effective mass (with the fibre's pull) varies so that
  the centre of mass height scatters by ``balance_sigma_mm`` between spines, about a mean
  ``balance_offset_mm`` above the design's (at a large zenith distance gravity then takes part
  of the friction's hold and of the drive's reach uphill).

Failures (``failures.py``): weak spines (steps far too small), stuck spines and broken mounts
that lock ``mount_lock_spines`` neighbouring spines together, at rates per spine.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from allocator.params import check_fields, param

__all__ = [
    "LEVELS",
    "SHEAR_JOINTS",
    "WEAK_STEP_FRACTION",
    "RealismParams",
    "GaussianField",
    "mindlin_stiffness_n_per_m",
]

LEVELS = ("ideal", "nominal", "hardware")
NOMINAL_SCALE = 0.5  # nominal: every spread, scatter, drift and rate at half the design's
SEAT_MODELS = ("mindlin", "rigid")
SHEAR_JOINTS = ("shear_x", "shear_y")  # the seat pad's tangential slides in the MJCF
# a weak spine of a rough level steps this fraction of its design step (FMOS's "too small
# steps": such a spine does not reach its target in FMOS's 7 iterations)
WEAK_STEP_FRACTION = 0.1
# the values a level scales (spreads, scatters, drift, failure rates); the rest are materials
_SCALED = (
    "friction_map_sigma",
    "friction_cycle_sigma",
    "amplitude_jitter_sigma",
    "axis_gain_sigma",
    "gain_drift_per_sqrt_hour",
    "balance_sigma_mm",
    "balance_offset_mm",
    "weak_rate",
    "stuck_rate",
    "mount_lock_rate",
)


def _frac(default, help):
    return param(default, help, ge=0, lt=1)


@dataclass(frozen=True)
class RealismParams:
    """A design's spines as hardware has them, and the level the simulation applies them at."""

    level: str = param("hardware", "how much of the design's hardware roughness is simulated",
                       choices=LEVELS, flag="--realism")  # fmt: skip
    seat: str = param("mindlin", "the seat's tangential contact: Mindlin compliance (a drive "
                      "threshold) or rigid", choices=SEAT_MODELS)  # fmt: skip
    effective_modulus_gpa: float = param(146.0, "contact modulus E* of ball and pad (steel on "
                                         "alumina)", unit="GPa", gt=0)  # fmt: skip
    effective_shear_modulus_gpa: float = param(30.2, "contact shear modulus G* of ball and pad",
                                               unit="GPa", gt=0)  # fmt: skip
    full_drive_scale: float = param(1.0, "the piezo driver's full drive as commissioned, a "
                                    "multiple of the design's [drive] amplitude (derived: "
                                    "stepsize.commissioned_drive_scale; ideal: 1)", gt=0,
                                    le=3)  # fmt: skip
    rocking_damping_ratio: float = param(0.15, "damping ratio of the ball rocking on the seat's "
                                         "compliance", ge=0, le=2)  # fmt: skip
    friction_map_sigma: float = _frac(0.10, "fractional rms of friction over the ball's surface")
    friction_map_length_um: float = param(60.0, "correlation length of the friction map on the "
                                          "ball", unit="um", gt=0)  # fmt: skip
    friction_cycle_sigma: float = _frac(0.10, "fractional rms of friction from cycle to cycle")
    amplitude_jitter_sigma: float = _frac(0.02, "fractional rms of the piezo amplitude per cycle")
    axis_gain_sigma: float = _frac(0.10, "log-normal spread of each axis's gain (the tail)")
    gain_drift_per_sqrt_hour: float = _frac(0.012, "random walk of each direction's log piezo "
                                            "gain (the step's drift is larger near the "
                                            "threshold)")  # fmt: skip
    balance_sigma_mm: float = param(0.5, "spread of the centre of mass height between spines",
                                    unit="mm", ge=0)  # fmt: skip
    balance_offset_mm: float = param(0.0, "mean rise of the spines' centre of mass as built over "
                                     "the design (fibre, glue, cable pull)", unit="mm",
                                     ge=-50, le=50)  # fmt: skip
    weak_rate: float = _frac(0.004, "fraction of spines whose steps are far too small")
    stuck_rate: float = _frac(0.001, "fraction of spines stuck in their mounts")
    mount_lock_rate: float = _frac(0.0013, "broken mounts per spine, each locking neighbours")
    mount_lock_spines: int = param(3, "spines one broken mount locks together", ge=1, le=7)

    def validate(self, where: str) -> None:
        check_fields(self, where)

    def at(self, level: str | None) -> RealismParams:
        """The same design at ``level`` (None: unchanged)."""
        return self if level is None else dataclasses.replace(self, level=level)

    def applied(self) -> RealismParams:
        """The values the simulation uses at this level: ``ideal`` zeroes every spread, rate and
        the seat's compliance; ``nominal`` halves the spreads and rates."""
        if self.level == "hardware":
            return self
        if self.level == "nominal":
            return dataclasses.replace(
                self, **{k: NOMINAL_SCALE * getattr(self, k) for k in _SCALED}
            )
        return dataclasses.replace(
            self,
            seat="rigid",
            rocking_damping_ratio=0.0,
            full_drive_scale=1.0,
            **{k: 0.0 for k in _SCALED},
        )

    @property
    def is_ideal(self) -> bool:
        return self.level == "ideal"


def mindlin_stiffness_n_per_m(preload_n, ball_radius_m: float, r: RealismParams):
    """The contact's secant tangential stiffness ``16/3 G* a`` (Hertz radius ``a``): the
    linear spring that reaches the friction limit ``mu N`` at Mindlin's gross-slip displacement
    ``3 mu N / (16 G* a)``, whatever ``mu N`` (the initial stiffness is ``8 G* a``; the real
    contact softens by microslip on the way)."""
    e_star = r.effective_modulus_gpa * 1e9
    a = np.cbrt(3.0 * np.asarray(preload_n, float) * ball_radius_m / (4.0 * e_star))
    return 16.0 / 3.0 * r.effective_shear_modulus_gpa * 1e9 * a


class GaussianField:
    """A seeded, smooth Gaussian random field on the plane: unit variance, squared-exponential
    correlation of length ``length`` (random Fourier features with ``modes`` terms), one
    independent field per row of ``count``.  ``values(k, xy)`` evaluates field(s) ``k`` at
    points ``xy`` [..., 2] in the units of ``length``."""

    def __init__(self, rng: np.random.Generator, count: int, length: float, modes: int = 32):
        self.k = rng.standard_normal((count, modes, 2)) / length
        self.phase = 2 * np.pi * rng.random((count, modes))
        self.scale = np.sqrt(2.0 / modes)

    def values(self, which: np.ndarray, xy: np.ndarray) -> np.ndarray:
        arg = np.einsum("nmc,nc->nm", self.k[which], xy) + self.phase[which]
        return self.scale * np.cos(arg).sum(axis=1)
