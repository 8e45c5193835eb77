"""Spine presets (a design's ``[spine]`` and ``[drive]``) and the one-spine MuJoCo model built
from ``models/echidna_spine``.

A preset overrides the values of ``spine.xml`` through ``MjSpec`` before compiling, so the MJCF
file stays the single description of the mechanism and the TOML the single description of a
design.  Inside this module lengths are mm and masses g (as in the TOML); the MuJoCo model is SI
(m, kg, s), converted here and nowhere else.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

from allocator import InputError
from allocator.params import check_fields, param, read_section
from echidna_sim.data import models_dir
from echidna_sim.hardware.metrology import MetrologyParams
from echidna_sim.hardware.realism import SHEAR_JOINTS, RealismParams, mindlin_stiffness_n_per_m
from echidna_sim.optics.reach import check_reach

__all__ = [
    "SpineGeometry",
    "ContactParams",
    "DriveParams",
    "NonIdealParams",
    "SpinePreset",
    "preset_from_dict",
    "spine_spec",
    "spine_shape",
    "mass_and_com_height",
    "SHEAR_JOINTS",
]

N_TUBE_SECTIONS = 4  # spine.xml's tube_1..tube_4
# Contact time constant 2 x timestep with damping ratio 5.  MuJoCo's contact stiffness
# falls as 1/dampratio^2, so 5 sets the ball's equilibrium indentation to ~0.18 um at 0.5 N, close
# to the Hertz deflection of an 8 mm steel ball on ceramic (~0.12 um).  Critically damped (1),
# the indentation is 7 nm and the seat bounces off the ball at the velocity jump of every fast
# return (normal force 0..2.2 x preload, contact open); 5 keeps it closed up to 0.4 um amplitude
# on both presets and changes the step by under 0.01% (README, "contact settings").
CONTACT_DAMPRATIO = 5.0


def _mm(default, help, **kw):
    return param(default, help, unit="mm", gt=0, **kw)


def _g(default, help):
    return param(default, help, unit="g", gt=0)


@dataclass(frozen=True)
class SpineGeometry:
    """Lengths in mm, masses in g; the spine frame has the pivot at 0 and the tip at +z."""

    spine_length_mm: float = _mm(250.0, "pivot to tip")
    pitch_mm: float = _mm(9.542, "lattice pitch (the design's [lattice])")
    patrol_radius_mm: float = _mm(11.5, "reach of a tip from its home (the design's [lattice])")
    ball_radius_mm: float = _mm(4.0, "pivot ball")
    tube_base_radius_mm: float = _mm(1.5, "carbon tube at the ball")
    tube_tip_radius_mm: float = _mm(0.45, "carbon tube at the ferrule")
    tube_mass_g: float = _g(0.73, "carbon tube")
    ferrule_radius_mm: float = _mm(0.45, "tip ferrule")
    ferrule_length_mm: float = _mm(10.0, "tip ferrule")
    ferrule_mass_g: float = _g(0.1, "ferrule with fibre and glue")
    counterweight_mass_g: float = _g(5.0, "counterweight below the ball")
    counterweight_radius_mm: float = _mm(3.0, "counterweight")
    counterweight_length_mm: float = _mm(21.0, "counterweight")
    counterweight_offset_mm: float = _mm(25.0, "centre of the counterweight below the pivot")

    def validate(self, where: str) -> None:
        check_fields(self, where)
        if self.tube_tip_radius_mm > self.tube_base_radius_mm:
            raise InputError(f"{where}: tube_tip_radius_mm must not exceed tube_base_radius_mm")
        if self.ferrule_length_mm + self.ball_radius_mm >= self.spine_length_mm:
            raise InputError(f"{where}: ferrule and ball do not fit in spine_length_mm")
        check_reach(self.spine_length_mm, self.patrol_radius_mm, where)
        if self.counterweight_offset_mm - self.counterweight_length_mm / 2 < self.ball_radius_mm:
            raise InputError(f"{where}: the counterweight overlaps the ball; increase its offset")

    @property
    def lever_ratio(self) -> float:
        """Tip travel per unit of seat travel when the ball sticks: length / ball radius."""
        return self.spine_length_mm / self.ball_radius_mm


@dataclass(frozen=True)
class ContactParams:
    friction: float = param(0.25, "ball-seat friction coefficient", ge=0)
    preload_n: float = param(0.5, "magnet preload", unit="N", gt=0, flag="--preload")
    torsional_friction_mm: float = param(0.7, "torsional friction length", unit="mm", ge=0)
    timestep_s: float = param(1e-5, "MuJoCo time step", unit="s", gt=0)

    def validate(self, where: str) -> None:
        check_fields(self, where)
        if self.timestep_s > 1e-4:
            raise InputError(f"{where}: timestep_s above 1e-4 s cannot resolve the fast return")


@dataclass(frozen=True)
class DriveParams:
    """Sawtooth drive: the seat ramps slowly by ``amplitude_um`` and returns fast."""

    axes: int = param(2, "piezo axes: 2 orthogonal, or 3 at 120 deg", ge=2, le=3)
    amplitude_um: float = param(0.1, "seat travel per ramp", unit="um", gt=0)
    ramp_ms: float = param(2.0, "slow ramp time", unit="ms", gt=0)
    return_ms: float = param(0.05, "fast return time", unit="ms", gt=0)
    rate_hz: float = param(400.0, "repetition rate", unit="Hz", gt=0)

    def validate(self, where: str) -> None:
        check_fields(self, where)
        if self.return_ms > self.ramp_ms:
            raise InputError(
                f"{where}: return_ms ({self.return_ms}) is slower than ramp_ms ({self.ramp_ms}); "
                "a sawtooth returns at most as slowly as it ramps"
            )
        if (self.ramp_ms + self.return_ms) * 1e-3 * self.rate_hz > 1 + 1e-9:
            raise InputError(
                f"{where}: rate_hz ({self.rate_hz}) leaves no time for ramp plus return "
                f"({self.ramp_ms + self.return_ms} ms)"
            )

    @property
    def period_s(self) -> float:
        return 1.0 / self.rate_hz

    @property
    def dwell_ms(self) -> float:
        return max(0.0, 1e3 * self.period_s - self.ramp_ms - self.return_ms)


def _spread(default, help):
    return param(default, help, ge=0, lt=0.5)


@dataclass(frozen=True)
class NonIdealParams:
    """Spreads between spines and environment; every draw is seeded (see ``nonideal.py``)."""

    friction_sigma: float = _spread(0.10, "fractional spread of friction between spines")
    preload_sigma: float = _spread(0.10, "fractional spread of the magnet preload")
    gain_sigma: float = _spread(0.05, "fractional spread of piezo gain per axis")
    asymmetry_sigma: float = _spread(0.05, "spread of the (+ minus -) / mean gain per axis")
    axis_angle_sigma_deg: float = param(1.0, "each axis's direction error", unit="deg", ge=0)
    dead_zone_um: float = param(0.01, "amplitude the piezo swallows", unit="um", ge=0)
    position_gain_sigma: float = param(0.05, "gain change per patrol radius of tip offset", ge=0)
    zenith_deg: float = param(0.0, "zenith distance of the focal plane", unit="deg", ge=0, le=90)

    def validate(self, where: str) -> None:
        check_fields(self, where)


_SECTIONS = {
    "geometry": SpineGeometry,
    "contact": ContactParams,
    "drive": DriveParams,
    "nonideal": NonIdealParams,
    "realism": RealismParams,
    "metrology": MetrologyParams,
}


@dataclass(frozen=True)
class SpinePreset:
    name: str
    description: str = ""
    geometry: SpineGeometry = field(default_factory=SpineGeometry)
    contact: ContactParams = field(default_factory=ContactParams)
    drive: DriveParams = field(default_factory=DriveParams)
    nonideal: NonIdealParams = field(default_factory=NonIdealParams)
    realism: RealismParams = field(default_factory=RealismParams)
    metrology: MetrologyParams = field(default_factory=MetrologyParams)

    def __post_init__(self):
        where = f"spine preset {self.name!r}"
        for section in _SECTIONS:
            getattr(self, section).validate(where)

    def replace(self, section: str, **values) -> SpinePreset:
        """A copy with some values of one section changed (validated)."""
        import dataclasses

        current = getattr(self, section)
        for key in values:
            if key not in current.__dataclass_fields__:
                raise InputError(f"spine preset {self.name!r}: unknown key {section}.{key}")
        return dataclasses.replace(self, **{section: dataclasses.replace(current, **values)})

    @property
    def full_drive_um(self) -> float:
        """The seat travel of a full-drive ramp as simulated: the design's amplitude times the
        driver's commissioned ``full_drive_scale`` (1 at ``ideal``)."""
        return self.drive.amplitude_um * self.realism.applied().full_drive_scale

    def to_dict(self) -> dict:
        return {"name": self.name, "description": self.description} | {
            s: asdict(getattr(self, s)) for s in _SECTIONS
        }


def preset_from_dict(raw: dict, name: str, source: str = "<dict>") -> SpinePreset:
    unknown = sorted(set(raw) - set(_SECTIONS) - {"description"})
    if unknown:
        raise InputError(f"{source}: unknown key(s) {', '.join(unknown)}")
    kwargs = {}
    for section, cls in _SECTIONS.items():
        kwargs[section] = cls(**read_section(raw, section, cls.__dataclass_fields__, source))
    description = raw.get("description", "")
    if not isinstance(description, str):
        raise InputError(f"{source}: description must be a string")
    try:
        return SpinePreset(name=name, description=description, **kwargs)
    except InputError as exc:
        raise InputError(f"{source}: {exc}") from None


def tube_sections_mm(g: SpineGeometry) -> list[tuple[float, float, float]]:
    """The tapered tube as (z0, z1, radius) sections in mm, base to ferrule."""
    z0 = 0.75 * g.ball_radius_mm  # the tube is glued into the ball
    z1 = g.spine_length_mm - g.ferrule_length_mm
    edges = [z0 + (z1 - z0) * k / N_TUBE_SECTIONS for k in range(N_TUBE_SECTIONS + 1)]
    radii = [
        g.tube_base_radius_mm
        + (g.tube_tip_radius_mm - g.tube_base_radius_mm) * k / (N_TUBE_SECTIONS - 1)
        for k in range(N_TUBE_SECTIONS)
    ]
    return [(edges[k], edges[k + 1], radii[k]) for k in range(N_TUBE_SECTIONS)]


BALL_DENSITY_KG_M3 = 7850.0  # spine.xml's steel ball


def mass_and_com_height(preset: SpinePreset) -> tuple[float, float]:
    """The spine's mass (g) and its centre of mass height above the pivot (mm), from the same
    parts and mass split as ``spine_spec`` (the compiled model agrees; ``test_stepsize``)."""
    g = preset.geometry
    sections = tube_sections_mm(g)
    weights = [(b - a) * r for a, b, r in sections]
    parts = [(g.tube_mass_g * w / sum(weights), 0.5 * (a + b))
             for w, (a, b, _) in zip(weights, sections, strict=True)]  # fmt: skip
    parts.append((g.ferrule_mass_g, g.spine_length_mm - 0.5 * g.ferrule_length_mm))
    parts.append((g.counterweight_mass_g, -g.counterweight_offset_mm))
    parts.append((BALL_DENSITY_KG_M3 * 4 / 3 * 3.141592653589793 * g.ball_radius_mm**3 * 1e-6, 0.0))
    mass = sum(m for m, _ in parts)
    return mass, sum(m * z for m, z in parts) / mass


def spine_shape(preset: SpinePreset) -> dict:
    """Every part of the spine in its own frame (mm; pivot at 0, tip at +z) for collision checks.

    Parts are spheres and cylinders along the axis: ``{"ball": {...}, "tube": [...], ...}``.
    """
    g = preset.geometry
    cw_z = -g.counterweight_offset_mm
    return {
        "length_mm": g.spine_length_mm,
        "ball": {"radius_mm": g.ball_radius_mm, "z_mm": 0.0},
        "tube": [{"z0_mm": a, "z1_mm": b, "radius_mm": r} for a, b, r in tube_sections_mm(g)],
        "ferrule": {
            "z0_mm": g.spine_length_mm - g.ferrule_length_mm,
            "z1_mm": g.spine_length_mm,
            "radius_mm": g.ferrule_radius_mm,
        },
        "counterweight": {
            "z0_mm": cw_z - g.counterweight_length_mm / 2,
            "z1_mm": cw_z + g.counterweight_length_mm / 2,
            "radius_mm": g.counterweight_radius_mm,
        },
    }


def spine_spec(preset: SpinePreset):
    """``MjSpec`` of one spine with the preset's values written into ``spine.xml``."""
    import mujoco

    spec = mujoco.MjSpec.from_file(str(models_dir() / "echidna_spine" / "spine.xml"))
    g, c = preset.geometry, preset.contact
    mm, gram = 1e-3, 1e-3
    spec.option.timestep = c.timestep_s
    rb = g.ball_radius_mm * mm
    spec.geom("ball").size[0] = rb
    spec.body("carriage").pos = [0.0, 0.0, -rb]
    sections = tube_sections_mm(g)
    weights = [(b - a) * r for a, b, r in sections]  # constant wall: mass ~ radius x length
    for k, (a, b, r) in enumerate(sections, start=1):
        geom = spec.geom(f"tube_{k}")
        geom.fromto = [0, 0, a * mm, 0, 0, b * mm]
        geom.size[0] = r * mm
        geom.mass = g.tube_mass_g * gram * weights[k - 1] / sum(weights)
    ferrule = spec.geom("ferrule")
    ferrule.fromto = [0, 0, (g.spine_length_mm - g.ferrule_length_mm) * mm,
                      0, 0, g.spine_length_mm * mm]  # fmt: skip
    ferrule.size[0] = g.ferrule_radius_mm * mm
    ferrule.mass = g.ferrule_mass_g * gram
    cw = spec.geom("counterweight")
    zc = -g.counterweight_offset_mm
    cw.fromto = [0, 0, (zc + g.counterweight_length_mm / 2) * mm,
                 0, 0, (zc - g.counterweight_length_mm / 2) * mm]  # fmt: skip
    cw.size[0] = g.counterweight_radius_mm * mm
    cw.mass = g.counterweight_mass_g * gram
    spec.site("tip").pos = [0, 0, g.spine_length_mm * mm]
    pair = spec.pair("drive")
    pair.friction = [c.friction, c.friction, c.torsional_friction_mm * mm, 0.0, 0.0]
    pair.condim = 4 if c.friction > 0 else 1
    pair.solref = [2.0 * c.timestep_s, CONTACT_DAMPRATIO]
    if preset.realism.applied().seat == "mindlin":
        _add_seat_shear(spec, preset)
    return spec


def _add_seat_shear(spec, preset: SpinePreset) -> None:
    """The pad on two tangential slides of the contact's Mindlin stiffness at the preset's
    preload (``FieldSim`` sets each spine's own from its preload)."""
    import mujoco

    k = float(
        mindlin_stiffness_n_per_m(
            preset.contact.preload_n, preset.geometry.ball_radius_mm * 1e-3, preset.realism
        )
    )
    seat = spec.body("seat")
    for name, axis in zip(SHEAR_JOINTS, ([1, 0, 0], [0, 1, 0]), strict=True):
        joint = seat.add_joint()
        joint.name = name
        joint.type = mujoco.mjtJoint.mjJNT_SLIDE
        joint.axis = axis
        joint.stiffness = [k, 0.0, 0.0]
