"""Optics presets: the telescope beam, fibre, spectrograph, seeing and spine that set tilt losses.

A design's ``[optics]`` (``echidna_sim.design``; the names ``desi`` and ``4most`` of before, or an
optics TOML file of the old layout, still work), every value with its source in the file, parsed
into a frozen dataclass that validates itself.  Degrees and arcsec only here, at the boundary;
the properties give radians and um.
"""

from __future__ import annotations

import math
from dataclasses import MISSING, asdict, dataclass, fields

from allocator.errors import InputError
from allocator.params import check_fields, param, read_section
from echidna_sim.optics.reach import check_reach

__all__ = [
    "OpticsPreset",
    "FOCUS_MODES",
    "NOISE_REGIMES",
    "optics_from_dict",
]

# 'best': the focus that maximises the mean aperture throughput over the field's fibres;
# 'rms': in focus at the rms tilt (which minimises the rms defocus, since defocus ~ tilt^2);
# 'home': in focus for an untilted spine.
FOCUS_MODES = ("best", "rms", "home")
# See optics.py (sn_factor): which noise the lost light is measured against.
NOISE_REGIMES = ("sky", "background", "source")

_SECTIONS = {
    "telescope": ("focal_ratio", "obstruction", "plate_scale_um_per_arcsec"),
    "fibre": ("core_diameter_um", "frd_sigma_deg"),
    "spectrograph": ("collimator_focal_ratio",),
    "seeing": ("fwhm_arcsec", "moffat_beta"),
    "spine": ("length_mm", "patrol_radius_mm"),
    "focus": ("mode",),
    "noise": ("regime",),
}


@dataclass(frozen=True)
class OpticsPreset:
    name: str
    focal_ratio: float = param(MISSING, "telescope beam focal ratio", gt=0)
    obstruction: float = param(MISSING, "central obstruction, linear", ge=0, lt=1)
    plate_scale_um_per_arcsec: float = param(MISSING, "plate scale", unit="um/arcsec", gt=0)
    core_diameter_um: float = param(MISSING, "fibre core diameter", unit="um", gt=0)
    frd_sigma_deg: float = param(MISSING, "intrinsic FRD sigma", unit="deg", ge=0, lt=10)
    collimator_focal_ratio: float = param(MISSING, "spectrograph collimator's focal ratio", gt=0)
    fwhm_arcsec: float = param(MISSING, "seeing FWHM", unit="arcsec", gt=0)
    moffat_beta: float = param(MISSING, "seeing profile's Moffat beta", gt=1)
    length_mm: float = param(MISSING, "spine length (the design's spine)", unit="mm", gt=0)
    patrol_radius_mm: float = param(MISSING, "patrol radius (the design's lattice)", unit="mm",
                                    gt=0)  # fmt: skip
    mode: str = "best"
    regime: str = "sky"
    description: str = ""
    source: str = ""

    def __post_init__(self):
        where = f"optics preset {self.source or self.name!r}"
        check_fields(self, where)
        if self.focal_ratio < 0.6 or self.collimator_focal_ratio < 0.6:
            raise InputError(f"{where}: focal ratios below f/0.6 have no real cone (NA > 0.83)")
        names = ("length_mm", "patrol_radius_mm")
        check_reach(self.length_mm, self.patrol_radius_mm, where, names)
        if self.mode not in FOCUS_MODES:
            raise InputError(f"{where}: focus.mode must be one of {FOCUS_MODES}, got {self.mode!r}")
        if self.regime not in NOISE_REGIMES:
            raise InputError(
                f"{where}: noise.regime must be one of {NOISE_REGIMES}, got {self.regime!r}"
            )

    @property
    def frd_sigma_rad(self) -> float:
        return math.radians(self.frd_sigma_deg)

    @property
    def seeing_fwhm_um(self) -> float:
        return self.fwhm_arcsec * self.plate_scale_um_per_arcsec

    @property
    def max_tilt_rad(self) -> float:
        """The spine's reach: the tip on a sphere of radius L, r = L sin(theta)."""
        return math.asin(self.patrol_radius_mm / self.length_mm)

    def to_dict(self) -> dict:
        return asdict(self)


def optics_from_dict(raw: dict, name: str, source: str) -> OpticsPreset:
    unknown = sorted(set(raw) - set(_SECTIONS) - {"description"})
    if unknown:
        raise InputError(f"{source}: unknown key(s) {', '.join(unknown)}")
    values = {}
    for section, keys in _SECTIONS.items():
        values.update(read_section(raw, section, keys, source))
    required = {f.name for f in fields(OpticsPreset)} - {
        "name",
        "mode",
        "regime",
        "description",
        "source",
    }
    missing = sorted(required - set(values))
    if missing:
        raise InputError(f"{source}: missing key(s) {', '.join(missing)}")
    return OpticsPreset(
        name=name, description=str(raw.get("description", "")), source=source, **values
    )
