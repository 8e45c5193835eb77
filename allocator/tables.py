"""The tables of an allocation folder: every column declared once (``SCHEMAS``: name, unit,
whether optional), the header cards of every FITS table the tool writes, and the tables built
from an ``AllocationRun``.

allocation.fits lists every fibre of every pass (PASS, then SPINE): an unassigned fibre has a
null TARGETID (FITS TNULL; astropy reads it as masked), NaN positions and tilts, ASSIGNED false.
"""

from __future__ import annotations

from importlib import metadata
from typing import NamedTuple

import numpy as np

from .errors import InputError
from .pipeline import AllocationRun

__all__ = [
    "FORMAT_VERSION",
    "NULL_TARGETID",
    "Col",
    "SCHEMAS",
    "unit_of",
    "package_version",
    "design_cards",
    "header_cards",
    "target_sky_deg",
    "allocation_tables",
]

FORMAT_VERSION = 2  # of the allocation folder (and every FITS table): 2 lists every fibre
NULL_TARGETID = np.iinfo(np.int64).min  # TARGETID's FITS null (TNULL): an unassigned fibre


class Col(NamedTuple):
    """A column of an output table: its name, its unit (astropy's spelling; None: an
    identifier, count, flag or dimensionless fraction) and whether it is written only when the
    catalogue has it."""

    name: str
    unit: str | None = None
    optional: bool = False


# every column of every table of the allocation folder, in the order written; the first nine of
# allocation.fits are those of format 1, which users' scripts read
SCHEMAS = {
    "allocation.fits": (
        Col("PASS"), Col("SPINE"), Col("SPINE_TYPE"), Col("TARGETID"), Col("X_MM", "mm"),
        Col("Y_MM", "mm"), Col("HOME_X_MM", "mm"), Col("HOME_Y_MM", "mm"), Col("TILT"),
        Col("TILT_DEG", "deg"), Col("ASSIGNED"), Col("RA", "deg"), Col("DEC", "deg"),
    ),
    "targets.fits": (
        Col("TARGETID"), Col("CLASS"), Col("PRIORITY"), Col("NUMOBS"), Col("NOBS"),
        Col("X_MM", "mm"), Col("Y_MM", "mm"), Col("SPINE_TYPE"), Col("RA", "deg"),
        Col("DEC", "deg"), Col("SUBPRIORITY", optional=True),
        Col("OBSCONDITIONS", optional=True),
    ),
    "homes.fits": (
        Col("PASS"), Col("SPINE"), Col("SPINE_TYPE"), Col("HOME_X_MM", "mm"),
        Col("HOME_Y_MM", "mm"), Col("DISABLED"), Col("SPINE_ID", optional=True),
    ),
    "candidates.fits": (Col("PASS"), Col("SPINE"), Col("TARGETID"), Col("TILT"), Col("WEIGHT")),
}  # fmt: skip


def unit_of(table: str, column: str) -> str | None:
    """The declared unit of ``column`` of the allocation folder's ``table`` (None: none)."""
    return next((c.unit for c in SCHEMAS[table] if c.name == column), None)


def package_version() -> str:
    """echidna-sim's version (the VERSION card of every FITS table)."""
    try:
        return metadata.version("echidna-sim")
    except metadata.PackageNotFoundError:
        return "unknown"


def design_cards(name: str | None, digest: str | None) -> dict:
    """FITS header cards naming the design a file was made with (``DESIGN``) and the SHA-256
    of its file (``DESIGNSH``)."""
    return {"DESIGN": str(name or "")[:68], "DESIGNSH": str(digest or "")}


def target_sky_deg(run: AllocationRun) -> tuple[np.ndarray, np.ndarray]:
    """(RA, Dec) of every target, deg: the catalogue's, else derived from the focal plane through
    its sky frame's first pointing, else NaN (a catalogue on the focal plane, Poisson, mocks)."""
    cat = run.catalog
    if cat.ra_deg is not None:
        return np.asarray(cat.ra_deg, float), np.asarray(cat.dec_deg, float)
    if cat.sky is None:
        return np.full(cat.n_targets, np.nan), np.full(cat.n_targets, np.nan)
    from .sky import PROJECTION_POLY, mm_to_sky

    pos = run.positioner
    poly = (pos.radial_polynomial_mm or None) if cat.sky.projection == PROJECTION_POLY else None
    return mm_to_sky(cat.x_mm, cat.y_mm, cat.sky.pointings[0], pos.plate_scale_mm_per_arcsec,
                     poly)  # fmt: skip


def header_cards(design: str | None, digest: str | None, seed: int | None = None,
                 sky: dict | None = None) -> dict:  # fmt: skip
    """The cards of every FITS table the tool writes: the design (``design_cards``), the field
    centre when on the sky (RA_CEN, DEC_CEN deg, PROJ), the seed, echidna-sim's VERSION and the
    output format (FORMATV).  No dates: same inputs, same bytes."""
    cards = design_cards(design, digest)
    if sky and sky.get("ra_cen_deg") is not None and sky.get("dec_cen_deg") is not None:
        cards["RA_CEN"] = float(sky["ra_cen_deg"])
        cards["DEC_CEN"] = float(sky["dec_cen_deg"])
        if sky.get("projection"):
            cards["PROJ"] = str(sky["projection"])[:68]
    if seed is not None:
        cards["SEED"] = int(seed)
    cards["VERSION"] = package_version()[:68]
    cards["FORMATV"] = FORMAT_VERSION
    return cards


def _with_units(name: str, table):
    """``table`` with the declared units of ``SCHEMAS[name]``, its columns in declared order."""
    for col in SCHEMAS[name]:
        if col.unit is not None and col.name in table.colnames:
            table[col.name].unit = col.unit
    order = [c.name for c in SCHEMAS[name] if c.name in table.colnames]
    missing = [c.name for c in SCHEMAS[name] if not c.optional and c.name not in table.colnames]
    assert not missing and order == table.colnames, (name, missing, table.colnames)
    return table


def _fibre_table(run: AllocationRun, ra: np.ndarray, dec: np.ndarray):
    """allocation.fits: every fibre of every pass (PASS, then SPINE), assigned or not."""
    from astropy.table import MaskedColumn, Table

    cands, cat, homes, pos = run.candidates, run.catalog, run.homes, run.positioner
    n_s, n_p = homes.n_spines, homes.n_passes
    ch = run.chosen
    fibre = cands.pass_index[ch].astype(np.int64) * n_s + cands.spine[ch]
    t = cands.target[ch]
    assigned = np.zeros(n_s * n_p, bool)
    assigned[fibre] = True
    spine = np.tile(np.arange(n_s), n_p)
    if np.any(cat.targetid == NULL_TARGETID):
        raise InputError(f"TARGETID {NULL_TARGETID} is reserved for unassigned fibres")
    tid = np.full(n_s * n_p, NULL_TARGETID, np.int64)
    tid[fibre] = cat.targetid[t]

    def per_fibre(values):
        out = np.full(n_s * n_p, np.nan)
        out[fibre] = values
        return out

    xy = cat.xy_of(cands.pass_index[ch], t).reshape(-1, 2)
    tilt = per_fibre(cands.tilt[ch])
    home = homes.home_xy_mm.reshape(-1, 2)
    # the tip moves on a sphere of radius L about the pivot: r = L sin(theta)
    with np.errstate(invalid="ignore"):
        ratio = np.minimum(tilt * pos.patrol_radius_mm / pos.spine_length_mm, 1.0)
        tilt_deg = np.degrees(np.arcsin(ratio))
    return Table(
        {
            "PASS": np.repeat(np.arange(1, n_p + 1), n_s).astype(np.int16),
            "SPINE": spine.astype(np.int32),
            "SPINE_TYPE": np.array(homes.type_names)[homes.spine_type[spine]],
            "TARGETID": MaskedColumn(tid, mask=~assigned, fill_value=NULL_TARGETID),
            "X_MM": per_fibre(xy[:, 0]),
            "Y_MM": per_fibre(xy[:, 1]),
            "HOME_X_MM": home[:, 0],
            "HOME_Y_MM": home[:, 1],
            "TILT": tilt,
            "TILT_DEG": tilt_deg,
            "ASSIGNED": assigned,
            "RA": per_fibre(ra[t]),
            "DEC": per_fibre(dec[t]),
        }
    )


def allocation_tables(run: AllocationRun) -> dict:
    """The tables of an allocation folder, by file name, as ``write_allocation`` writes them
    (with their units and header cards)."""
    from astropy.table import Table

    cands, cat, homes = run.candidates, run.catalog, run.homes
    tnames = np.array(homes.type_names)
    ra, dec = target_sky_deg(run)
    targets = Table(
        {
            "TARGETID": cat.targetid,
            "CLASS": cat.cls,
            "PRIORITY": cat.priority,
            "NUMOBS": cat.numobs.astype(np.int32),
            "NOBS": run.result.nobs.astype(np.int32),
            "X_MM": cat.x_mm,
            "Y_MM": cat.y_mm,
            "SPINE_TYPE": tnames[cat.target_type],
            "RA": ra,
            "DEC": dec,
        }
    )
    if cat.subpriority is not None:
        targets["SUBPRIORITY"] = np.asarray(cat.subpriority, float)
    if cat.obsconditions is not None:
        targets["OBSCONDITIONS"] = np.asarray(cat.obsconditions, np.int64)
    n_s, n_p = homes.n_spines, homes.n_passes
    homes_t = Table(
        {
            "PASS": np.repeat(np.arange(1, n_p + 1), n_s).astype(np.int16),
            "SPINE": np.tile(np.arange(n_s), n_p).astype(np.int32),
            "SPINE_TYPE": np.tile(tnames[homes.spine_type], n_p),
            "HOME_X_MM": homes.home_xy_mm[:, :, 0].ravel(),
            "HOME_Y_MM": homes.home_xy_mm[:, :, 1].ravel(),
            "DISABLED": np.tile(homes.disabled, n_p),
        }
    )
    if homes.spine_id is not None:  # a homes table's own names of its spines (holes)
        homes_t["SPINE_ID"] = np.tile(np.asarray(homes.spine_id).astype(str), n_p)
    cand_t = Table(
        {
            "PASS": (cands.pass_index + 1).astype(np.int16),
            "SPINE": cands.spine.astype(np.int32),
            "TARGETID": cat.targetid[cands.target],
            "TILT": cands.tilt,
            "WEIGHT": cands.weight,
        }
    )
    tables = {
        "allocation.fits": _fibre_table(run, ra, dec),
        "targets.fits": targets,
        "homes.fits": homes_t,
        "candidates.fits": cand_t,
    }
    cards = header_cards(run.positioner.name, run.positioner.digest, run.config.seed, run.sky)
    for name, table in tables.items():
        _with_units(name, table).meta.update(cards)
    return tables
