"""Every on-disk artifact's load (a validating reader) and save, and its form in memory: every
command and every stage reads its files through here.

A reader checks content, not only presence: the columns and their dtypes, finite values, ranges,
row counts against the folder's own ``summary.json``, and consistency across the files of a
folder (spine ids and passes of ``allocation.fits`` against ``homes.fits``, TARGETIDs against
``targets.fits``, the homes an allocation row carries against its spine's home).  Anything wrong
raises ``InputError`` with one line naming the file and the column or key; library warnings
(astropy's on a truncated FITS file) are silenced around the reads, so the error is the only line.

    read_allocation(folder)         summary.json, homes.fits, allocation.fits, targets.fits
                                    (``full=True``: also candidates.fits and conflicts.npz)
    read_positioning(folder)        positioning.json and trajectories.npz
    match_positioning(alloc, pos)   a positioning against the allocation it says it positions
    read_check(folder, pos)         check.json, pairs.fits, collisions.fits
    read_losses(folder, alloc)      losses.json, losses.fits, losses_summary.ecsv
    read_report(folder)             report.html
    read_run_record(out)            run.json

    allocation_of(run)              an allocator run's allocation, in memory, checked alike
    check_allocation, check_positioning, check.check_check, losses.check_losses
                                    the checks of tables and reports made in memory
    save_positioning, save_check, save_losses   write a folder atomically (an allocation folder
                                    is written by ``allocator.outputs.write_allocation``)

Every artifact has ``.summary`` (its JSON record), ``.tables()`` (astropy Tables by file name)
and ``.save(folder)`` (the folder its command writes; one read from disk is copied).  An
allocation folder of format 1 (no ``format_version``: assigned fibres only, no units) is read
as one of format 2: ``.allocation`` is always the assigned fibres, ``.fibres`` the file's rows.

Digests recorded by the stages (``pipeline.stages``) are a second line of defence; these
readers are the first.
"""

from echidna_sim.artifacts._io import Column, quiet, read_json, read_table
from echidna_sim.artifacts.allocation import AllocationFolder, allocation_of, read_allocation
from echidna_sim.artifacts.check import CheckFolder, read_check, save_check
from echidna_sim.artifacts.losses import LossesFolder, read_losses, save_losses
from echidna_sim.artifacts.positioning import (
    TRAJECTORY_KEYS,
    Positioning,
    check_positioning,
    match_positioning,
    read_positioning,
    save_positioning,
)
from echidna_sim.artifacts.run import read_report, read_run_record

__all__ = [
    "Column",
    "AllocationFolder",
    "Positioning",
    "CheckFolder",
    "LossesFolder",
    "quiet",
    "read_json",
    "read_table",
    "read_allocation",
    "allocation_of",
    "read_positioning",
    "check_positioning",
    "save_positioning",
    "match_positioning",
    "read_check",
    "save_check",
    "read_losses",
    "save_losses",
    "read_report",
    "read_run_record",
    "TRAJECTORY_KEYS",
]
