"""Fibre metrology as instruments have it: what the positioning loop sees of its tips.

Each fibre is back-illuminated and its end imaged by a camera, either several cameras on the
telescope's spider that see the whole focal plane in one exposure, or one camera on a gantry that
visits every fibre in turn.  The centroid of a fibre's image is its measured position.  Lengths
on the focal plane are mm (positions, correlation lengths); error amplitudes are um (parameters,
``fibre_noise_um``, ``distortion_um_at``).  A measurement ``measure(true)`` takes the tips as
offsets from their homes (``pivots_mm``) and returns measured offsets from home:

    measured = true + distortion(p) + turbulence_e(p) + sigma_i * n,   p = pivot + true

where the terms are:

* **centroid noise** ``sigma_i * n`` (``n`` standard normal per axis, fresh every exposure): the
  photon statistics of the fibre's image on top of a floor (pixel response, flat field, read
  noise).  The photon term of a centroid scales as ``flux^(-1/2)``, so
  ``sigma_i = sqrt(centroid_floor_um^2 + centroid_photon_um^2 / flux_i)`` with ``flux_i`` the
  fibre's brightness relative to the median fibre.  Fibres are not equally bright (throughput,
  the back-illumination's coupling): ``flux_i = 10^(-0.4 brightness_sigma_mag z_i)``, log-normal,
  ``z_i`` standard normal, drawn once.  The controller knows only ``noise_um``, that of the
  median fibre;
* **residual field distortion** ``distortion(p)``: what is left of the camera's optical
  distortion after its calibration, a smooth random field (``distortion_um`` rms per axis,
  correlation length ``distortion_scale_mm``).  It is static, the same in every exposure, so no
  averaging removes it: the loop converges onto the position the camera believes is the target
  and the true tip ends off by the distortion there;
* **turbulence** ``turbulence_e(p)``: air and dome seeing in front of the camera displace the
  images of neighbouring fibres together; a fresh smooth random field every exposure
  (``turbulence_um`` rms per axis, correlation length ``turbulence_scale_mm``, tens of mm), so it
  averages out over exposures but not over neighbouring fibres within one;
* **dropouts**: a fibre not measured in one exposure (occulted, blended, lost by the centroider)
  with chance ``dropout``; its row is NaN.

Random fields are ``realism.GaussianField`` (squared-exponential correlation).  Every draw comes
from the generator given, in a fixed order (brightness, distortion, then per exposure the
turbulence, centroid noise and dropouts), each drawn even at zero amplitude so that the stream
of later draws does not depend on the parameters' values: the same seed gives the same bytes.
``seconds(n)`` is the instrument time of one metrology step.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from allocator import InputError
from allocator.params import check_fields, param
from echidna_sim.hardware.realism import GaussianField

__all__ = ["CAMERAS", "MetrologyParams", "InstrumentMetrology", "Metrology", "metrology_for"]

CAMERAS = ("spider", "gantry")


@dataclass(frozen=True)
class MetrologyParams:
    camera: str = param(
        "spider",
        "spider: cameras on the spider image the whole plate at once; gantry: one camera "
        "carried over the plate visits each fibre",
        choices=CAMERAS,
    )
    exposure_s: float = param(
        3.0, "exposure, centroiding and planning per iteration", unit="s", ge=0
    )
    fibre_s: float = param(
        0.0, "gantry only: time per fibre measured (moving and settling the camera)", unit="s", ge=0
    )
    centroid_floor_um: float = param(
        1.0,
        "centroid noise per axis of a very bright fibre (pixel, flat-field and read-noise floor)",
        unit="um",
        ge=0,
    )
    centroid_photon_um: float = param(
        1.5,
        "photon-noise term per axis for a fibre of median brightness; scales as brightness^-1/2",
        unit="um",
        ge=0,
    )
    brightness_sigma_mag: float = param(
        0.3,
        "spread of the fibres' back-illumination brightness (log-normal in flux)",
        unit="mag",
        ge=0,
    )
    distortion_um: float = param(
        0.0,
        "rms per axis of the residual field distortion the calibration leaves (static)",
        unit="um",
        ge=0,
    )
    distortion_scale_mm: float = param(
        100.0, "correlation length of the residual distortion", unit="mm", gt=0
    )
    turbulence_um: float = param(
        0.0,
        "rms per axis of the correlated, seeing-like error of one exposure",
        unit="um",
        ge=0,
    )
    turbulence_scale_mm: float = param(
        30.0, "correlation length of the turbulence", unit="mm", gt=0
    )
    dropout: float = param(0.01, "chance a fibre is not measured in one exposure", ge=0, lt=1)

    def validate(self, where: str) -> None:
        check_fields(self, where)
        if self.camera == "spider" and self.fibre_s > 0:
            raise InputError(
                f"{where}: fibre_s ({self.fibre_s}) must be 0 for a spider camera, which images "
                "every fibre in one exposure; use camera = 'gantry' for a per-fibre time"
            )

    def scaled(self, factor: float) -> MetrologyParams:
        """A copy with the distortion, turbulence and brightness spread times ``factor`` (the
        centroid terms and the times unchanged)."""
        return dataclasses.replace(
            self,
            distortion_um=self.distortion_um * factor,
            turbulence_um=self.turbulence_um * factor,
            brightness_sigma_mag=self.brightness_sigma_mag * factor,
        )

    def seconds(self, n_fibres: int) -> float:
        """Instrument time of one metrology step measuring ``n_fibres`` fibres."""
        if self.camera == "gantry":
            return self.exposure_s + self.fibre_s * n_fibres
        return self.exposure_s


class InstrumentMetrology:
    """Measurements of the tips of spines whose homes are ``pivots_mm`` [N, 2] (mm).

    The same interface as ``golf.Metrology``: ``measure(true_xy_mm)`` (offsets from home, mm)
    and ``exposures``.  ``fibre_noise_um`` [N] is each fibre's centroid rms per axis.
    """

    def __init__(self, params: MetrologyParams, pivots_mm: np.ndarray, rng: np.random.Generator):
        self.params = params
        self.pivots_mm = np.asarray(pivots_mm, float).reshape(-1, 2)
        self.rng = rng
        self.exposures = 0
        n = len(self.pivots_mm)
        p = params
        self.flux = 10.0 ** (-0.4 * p.brightness_sigma_mag * rng.standard_normal(n))
        self.distortion = GaussianField(rng, 2, p.distortion_scale_mm)
        self.fibre_noise_um = np.sqrt(p.centroid_floor_um**2 + p.centroid_photon_um**2 / self.flux)
        self.fibres = n  # measured per step (a gantry's time counts them)
        self.elapsed_s = 0.0

    def set_fibres(self, n: int) -> None:
        """The number of fibres each step measures (the positioned ones)."""
        self.fibres = int(n)

    @property
    def seconds_per_step(self) -> float:
        return self.params.seconds(self.fibres)

    def reset_clock(self) -> None:
        """A field begins: its exposures and time count from zero (a calibration before it
        took the instrument's time, not the field's)."""
        self.exposures, self.elapsed_s = 0, 0.0

    @property
    def noise_um(self) -> float:
        """Centroid rms per axis of the median fibre: what the controller assumes."""
        p = self.params
        return float(np.hypot(p.centroid_floor_um, p.centroid_photon_um))

    def _absolute(self, true_xy_mm: np.ndarray) -> np.ndarray:
        xy = np.asarray(true_xy_mm, float).reshape(-1, 2)
        if len(xy) != len(self.pivots_mm):
            raise ValueError(f"{len(xy)} tips given for {len(self.pivots_mm)} fibres")
        return self.pivots_mm + xy

    @staticmethod
    def _field(field: GaussianField, xy: np.ndarray) -> np.ndarray:
        """Both components (x, y) of a unit-variance ``field`` at points ``xy`` [N, 2]."""
        n = len(xy)
        return np.stack([field.values(np.full(n, k), xy) for k in (0, 1)], axis=1)

    def distortion_um_at(self, true_xy_mm: np.ndarray) -> np.ndarray:
        """The static distortion (um) [N, 2] at the tips ``true_xy_mm`` (offsets from home)."""
        return self.params.distortion_um * self._field(self.distortion, self._absolute(true_xy_mm))

    def frame_xy_mm(self, true_xy_mm: np.ndarray) -> np.ndarray:
        """Where the camera's calibration puts the tips ``true_xy_mm`` (offsets from home, mm):
        the true position plus the static distortion, without an exposure's noise (what golf
        converges in)."""
        true = np.asarray(true_xy_mm, float).reshape(-1, 2)
        return true + 1e-3 * self.distortion_um_at(true)

    def measure(self, true_xy_mm: np.ndarray) -> np.ndarray:
        """One exposure: measured offsets from home [N, 2] (mm), NaN rows for dropouts."""
        p = self.params
        xy = self._absolute(true_xy_mm)
        n = len(xy)
        turbulence = GaussianField(self.rng, 2, p.turbulence_scale_mm)
        error_um = (
            p.distortion_um * self._field(self.distortion, xy)
            + p.turbulence_um * self._field(turbulence, xy)
            + self.fibre_noise_um[:, None] * self.rng.standard_normal((n, 2))
        )
        out = np.asarray(true_xy_mm, float).reshape(-1, 2) + 1e-3 * error_um
        out[self.rng.random(n) < p.dropout] = np.nan
        self.exposures += 1
        self.elapsed_s += self.seconds_per_step
        return out


class Metrology:
    """Tip measurements with Gaussian noise (um rms per axis) and dropouts (NaN), each taking
    ``seconds_per_step``: the golf settings' own model (``ideal``; ``InstrumentMetrology`` is the
    instrument's)."""

    def __init__(
        self,
        noise_um: float,
        dropout: float,
        rng: np.random.Generator,
        seconds_per_step: float = 0.0,
    ):
        self.noise_um = noise_um
        self.noise_mm = noise_um * 1e-3
        self.dropout = dropout
        self.rng = rng
        self.exposures = 0
        self.seconds_per_step = seconds_per_step

    @property
    def elapsed_s(self) -> float:
        """Instrument time spent measuring so far."""
        return self.exposures * self.seconds_per_step

    def reset_clock(self) -> None:
        """A field begins: its exposures and time count from zero."""
        self.exposures = 0

    def set_fibres(self, n: int) -> None:
        """How many fibres a step measures (no effect on this model's time)."""

    def measure(self, true_xy_mm: np.ndarray) -> np.ndarray:
        self.exposures += 1
        n = len(true_xy_mm)
        out = true_xy_mm + self.noise_mm * self.rng.standard_normal((n, 2))
        out[self.rng.random(n) < self.dropout] = np.nan
        return out


def metrology_for(preset, pivots_mm: np.ndarray, rng: np.random.Generator):
    """The metrology of a spine preset's design at its realism level: None at ``ideal`` (the
    golf settings' Gaussian metrology, as before realism levels), the design's ``[metrology]``
    at ``hardware``, its systematic terms halved at ``nominal``."""
    from echidna_sim.hardware.realism import NOMINAL_SCALE

    r = preset.realism.applied()
    if r.is_ideal:
        return None
    params = preset.metrology if r.level == "hardware" else preset.metrology.scaled(NOMINAL_SCALE)
    return InstrumentMetrology(params, pivots_mm, rng)
