"""Sky to focal plane and back: the field centre, the pointings of a tiles file, the projection.

A target at angular distance theta from the pointing centre, at position angle pa (east of
north) about it, lands on the focal plane at radius r(theta) and angle pa from +y, so x grows with
RA (east) and y with Dec (north); a pointing's PA turns the focal plane by PA deg, east of north.
The offsets theta and pa come from astropy: the target's direction in the pointing's
``SkyOffsetFrame`` (centred on the pointing, rotated by its PA). r(theta) is

* the ideal gnomonic (TAN) projection, ``r = scale * tan(theta)`` with ``scale`` the design's
  central plate scale, when the design gives no radial polynomial, or
* the design's radial plate-scale polynomial ``r_mm = sum_k c_k theta_deg**k`` (k = 1..n), as
  optical designs tabulate radius against field angle; its inverse is found by Newton's method.

The field centre is taken from, in this order: the one given (``--ra-cen/--dec-cen``); a tiles
file (one pointing per pass); the catalogue's header (RA_CEN/DEC_CEN, else TILERA/TILEDEC); the
mean direction of the targets. Which one was used is recorded (``Sky.to_dict``) in summary.json
and the FITS headers.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .errors import InputError
from .params import ParameterError
from .table_files import read_table_file

__all__ = ["Pointing", "Sky", "read_tiles", "field_centre", "check_polynomial", "sky_to_mm",
           "mm_to_sky"]  # fmt: skip

PROJECTION_TAN = "TAN"  # gnomonic, the central plate scale
PROJECTION_POLY = "RADIAL-POLYNOMIAL"  # the design's r(theta)
NEWTON_TOL_DEG = 1e-13
MAX_THETA_DEG = 60.0  # farther from the axis than any focal plane sees


@dataclass(frozen=True)
class Pointing:
    """One telescope pointing: the centre of a pass, and the focal plane's position angle."""

    ra_deg: float
    dec_deg: float
    pa_deg: float = 0.0
    tileid: int = -1
    pass_number: int = 1


@dataclass(frozen=True)
class Sky:
    """The sky frame of an allocation: one pointing per pass, how the centre was chosen."""

    pointings: tuple[Pointing, ...]
    centre_from: str  # "given", "tiles", "header KEY/KEY", "mean direction" (+ " and tiles")
    projection: str  # PROJECTION_TAN or PROJECTION_POLY

    @property
    def ra_cen_deg(self) -> float:
        return self.pointings[0].ra_deg

    @property
    def dec_cen_deg(self) -> float:
        return self.pointings[0].dec_deg

    def to_dict(self) -> dict:
        out = {
            "ra_cen_deg": self.ra_cen_deg,
            "dec_cen_deg": self.dec_cen_deg,
            "pa_deg": self.pointings[0].pa_deg,
            "projection": self.projection,
            "frame": "icrs",
            "centre_from": self.centre_from,
        }
        if len(self.pointings) > 1 or self.pointings[0].tileid >= 0:
            out["tiles"] = [
                {
                    "tileid": p.tileid,
                    "pass": p.pass_number,
                    "ra_deg": p.ra_deg,
                    "dec_deg": p.dec_deg,
                    "pa_deg": p.pa_deg,
                }  # fmt: skip
                for p in self.pointings
            ]
        return out


def check_polynomial(coeffs, where: str, max_radius_mm: float | None = None) -> tuple:
    """A radial plate-scale polynomial ``(c1, c2, ...)``: numbers, increasing with theta."""
    if not isinstance(coeffs, list | tuple) or not coeffs:
        raise InputError(f"{where}: must be a non-empty array of numbers (c1, c2, ... mm/deg^k)")
    if any(isinstance(c, bool) or not isinstance(c, int | float) for c in coeffs):
        raise InputError(f"{where}: must hold numbers only")
    c = tuple(float(x) for x in coeffs)
    if not all(np.isfinite(c)) or c[0] <= 0:
        raise InputError(f"{where}: the linear term c1 must be a positive number, got {c[0]}")
    theta = np.linspace(0.0, MAX_THETA_DEG, 6001)
    slope = _poly_slope(c, theta)
    radius = _poly(c, theta)
    # r(theta) must increase wherever the focal plane is: up to the largest radius asked for
    upto = theta if max_radius_mm is None else theta[radius <= 2.0 * max_radius_mm]
    if np.any(slope[: upto.size] <= 0):
        raise InputError(f"{where}: r(theta) must increase with theta over the field")
    return c


def _poly(c, theta_deg):
    theta = np.asarray(theta_deg, float)
    return sum(ck * theta ** (k + 1) for k, ck in enumerate(c))


def _poly_slope(c, theta_deg):
    theta = np.asarray(theta_deg, float)
    return sum((k + 1) * ck * theta**k for k, ck in enumerate(c))


def _radius_mm(theta_rad, mm_per_arcsec: float, poly: tuple | None):
    if poly is None:
        return np.tan(theta_rad) * np.degrees(1.0) * 3600.0 * mm_per_arcsec
    return _poly(poly, np.degrees(theta_rad))


def _theta_rad(radius_mm, mm_per_arcsec: float, poly: tuple | None):
    r = np.asarray(radius_mm, float)
    if poly is None:
        return np.arctan(r / (np.degrees(1.0) * 3600.0 * mm_per_arcsec))
    theta = r / poly[0]  # Newton from the linear term
    for _ in range(50):
        step = (_poly(poly, theta) - r) / _poly_slope(poly, theta)
        theta = theta - step
        if np.all(np.abs(step) < NEWTON_TOL_DEG):
            break
    else:
        raise InputError("the plate-scale polynomial cannot be inverted at these radii")
    return np.radians(theta)


def _frame(p: Pointing):
    from astropy import units as u
    from astropy.coordinates import SkyCoord

    centre = SkyCoord(p.ra_deg * u.deg, p.dec_deg * u.deg, frame="icrs")
    return centre.skyoffset_frame(rotation=p.pa_deg * u.deg)


def sky_to_mm(ra_deg, dec_deg, p: Pointing, mm_per_arcsec: float, poly: tuple | None = None):
    """Focal-plane (x_mm, y_mm) of sky positions seen through pointing ``p``."""
    from astropy import units as u
    from astropy.coordinates import SkyCoord

    coords = SkyCoord(np.asarray(ra_deg, float) * u.deg, np.asarray(dec_deg, float) * u.deg,
                      frame="icrs")  # fmt: skip
    offset = coords.transform_to(_frame(p)).cartesian
    # in the offset frame +x is the pointing, +y east (lon), +z north (lat)
    x, east, north = (np.asarray(v.value, float) for v in (offset.x, offset.y, offset.z))
    if not np.all(x > 1e-6):
        raise InputError("RA/DEC: a target lies 90 deg or more from the field centre")
    theta = np.arctan2(np.hypot(east, north), x)
    if poly is not None and np.any(np.degrees(theta) > MAX_THETA_DEG):
        raise InputError(f"RA/DEC: a target lies over {MAX_THETA_DEG:g} deg from the field centre")
    pa = np.arctan2(east, north)
    r = _radius_mm(theta, mm_per_arcsec, poly)
    return r * np.sin(pa), r * np.cos(pa)


def mm_to_sky(x_mm, y_mm, p: Pointing, mm_per_arcsec: float, poly: tuple | None = None):
    """The inverse of ``sky_to_mm``: (ra_deg, dec_deg) of focal-plane positions."""
    from astropy.coordinates import SkyCoord

    x, y = np.asarray(x_mm, float), np.asarray(y_mm, float)
    theta = _theta_rad(np.hypot(x, y), mm_per_arcsec, poly)
    pa = np.arctan2(x, y)
    frame = _frame(p)
    coords = SkyCoord(
        x=np.cos(theta), y=np.sin(theta) * np.sin(pa), z=np.sin(theta) * np.cos(pa),
        representation_type="cartesian", frame=frame,
    )  # fmt: skip
    icrs = coords.transform_to("icrs")
    return np.asarray(icrs.ra.deg) % 360.0, np.asarray(icrs.dec.deg)


def _angle(value, where: str, lo: float, hi: float) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise InputError(f"{where} must be a number (deg), got {value!r}") from None
    if not (np.isfinite(v) and lo <= v <= hi):
        raise InputError(f"{where} must be from {lo:g} to {hi:g} deg, got {value!r}")
    return v


def _given_angle(name: str, value, lo: float, hi: float) -> float:
    try:
        return _angle(value, name, lo, hi)
    except InputError as exc:
        raise ParameterError(name, str(exc).removeprefix(name + " ")) from None


def field_centre(meta, ra_deg, dec_deg, ra_cen=None, dec_cen=None) -> tuple[Pointing, str]:
    """The field centre by precedence: given, the header, the targets' mean direction."""
    if (ra_cen is None) != (dec_cen is None):
        raise ParameterError("ra_cen_deg", text="{name} and the centre's Dec go together: give "
                             "both or neither")  # fmt: skip
    if ra_cen is not None:
        ra = _given_angle("ra_cen_deg", ra_cen, -360.0, 360.0) % 360.0
        return Pointing(ra, _given_angle("dec_cen_deg", dec_cen, -90.0, 90.0)), "given"
    keys = {str(k).upper(): k for k in meta}
    for kra, kdec in (("RA_CEN", "DEC_CEN"), ("TILERA", "TILEDEC")):
        if kra in keys and kdec in keys:
            ra = _angle(meta[keys[kra]], f"header {kra}", -360.0, 360.0) % 360.0
            dec = _angle(meta[keys[kdec]], f"header {kdec}", -90.0, 90.0)
            return Pointing(ra, dec), f"header {kra}/{kdec}"
    r, d = np.radians(ra_deg), np.radians(dec_deg)
    v = np.array([np.sum(np.cos(d) * np.cos(r)), np.sum(np.cos(d) * np.sin(r)), np.sum(np.sin(d))])
    norm = np.linalg.norm(v)
    if not norm > 1e-9 * np.size(ra_deg):
        raise InputError("RA/DEC: targets have no mean direction; give the field centre")
    ra0 = float(np.degrees(np.arctan2(v[1], v[0]))) % 360.0
    return Pointing(ra0, float(np.degrees(np.arcsin(v[2] / norm)))), "mean direction"


def read_tiles(path: str | Path) -> tuple[Pointing, ...]:
    """A survey tiling file: TILEID, RA, DEC, PASS, optional PA (deg); one row per pass.

    Passes are ordered by PASS (any numbering, e.g. DESI's from 0); the first is pass 1.
    """
    where = str(path)
    tab = read_table_file(path, "tiles")
    cols = {c.upper(): c for c in tab.colnames}
    missing = [c for c in ("TILEID", "RA", "DEC", "PASS") if c not in cols]
    if missing:
        raise InputError(f"{where}: missing column {missing[0]}")
    if not 1 <= len(tab) <= 100:
        raise InputError(f"{where}: needs 1 to 100 tiles (one per pass), has {len(tab)}")

    def values(name, cast):
        col = tab[cols[name]]
        if np.any(np.ma.getmaskarray(col)):
            raise InputError(f"{where}: column {name} has empty rows")
        try:
            out = np.asarray(col).astype(cast)
        except (TypeError, ValueError):
            raise InputError(f"{where}: column {name} must be numbers") from None
        if cast is float and not np.all(np.isfinite(out)):
            raise InputError(f"{where}: column {name} must be finite")
        return out

    ra, dec = values("RA", float), values("DEC", float)
    pa = values("PA", float) if "PA" in cols else np.zeros(len(tab))
    tileid, passes = values("TILEID", np.int64), values("PASS", np.int64)
    if np.unique(passes).size != passes.size:
        dup = passes[np.flatnonzero(np.bincount(np.unique(passes, return_inverse=True)[1]) > 1)]
        raise InputError(f"{where}: PASS {int(dup[0])} has more than one tile (one per pass)")
    if np.any(np.abs(dec) > 90):
        raise InputError(f"{where}: DEC row {int(np.argmax(np.abs(dec) > 90))} beyond +-90")
    order = np.argsort(passes)
    return tuple(
        Pointing(float(ra[i] % 360.0), float(dec[i]), float(pa[i]), int(tileid[i]), k + 1)
        for k, i in enumerate(order)
    )
