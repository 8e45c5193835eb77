"""A collision-check folder (``check``'s output, ``run``'s check stages): check.json, pairs.fits
and collisions.fits, against the positioning it checked."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from allocator.outputs import atomic_dir
from echidna_sim.artifacts._io import (
    Column,
    check_json,
    check_table,
    copy_folder,
    fail,
    integer,
    keys_in,
    load_table,
    number,
    read_json,
)
from echidna_sim.artifacts.positioning import Positioning

# every column of collisions.fits; pairs.fits adds COLLIDED (their one declaration, units too)
PAIR_COLUMNS = (
    Column("SPINE_A", "int", 0), Column("SPINE_B", "int", 0), Column("ITERATION", "int", 0),
    Column("T_FIRST", "float", nan_ok=True, unit="s"),
    Column("MIN_DISTANCE_MM", "float", 0.0, unit="mm"), Column("ENVELOPE_CONFLICT", "bool"),
)  # fmt: skip
COLLIDED = Column("COLLIDED", "bool")
FILES = ("check.json", "pairs.fits", "collisions.fits")


@dataclass
class CheckFolder:
    """A collision check, read from its folder or made in memory (``collide.check.check_of``):
    ``report`` (check.json, also ``summary``), ``pairs`` and ``collisions``."""

    folder: Path | None
    report: dict
    pairs: object
    collisions: object

    @property
    def summary(self) -> dict:
        return self.report

    def tables(self) -> dict:
        """Copies of its tables by file name."""
        return {"pairs.fits": self.pairs.copy(), "collisions.fits": self.collisions.copy()}

    def save(self, folder: str | Path) -> Path:
        """Write the check folder atomically, as ``check`` writes it (a folder read from disk:
        a copy of its files)."""
        if self.folder is not None:
            return copy_folder(self.folder, FILES, folder)
        save_check(self.report, self.pairs, folder)
        return Path(folder)


def read_check(folder: str | Path, positioning: Positioning | None = None) -> CheckFolder:
    """A check folder: the counts of ``check.json`` against its tables, and (when given) the
    pairs' spines against the positioning's."""
    folder = Path(folder)
    rep = read_json(folder / "check.json", ("counts", "confusion", "min_clearance_mm",
                                            "parameters"))  # fmt: skip
    tables = {n: load_table(folder / n) for n in ("pairs.fits", "collisions.fits")}
    return check_check(rep, tables["pairs.fits"], tables["collisions.fits"], folder, positioning)


def check_check(rep: dict, pairs, hits, folder: Path | None,
                positioning: Positioning | None = None) -> CheckFolder:  # fmt: skip
    """Check a check's report and tables against each other (``folder``: where they were read
    from, None for one in memory) and, when given, against the positioning's spines."""
    base = folder if folder is not None else Path("(check in memory)")
    jpath = base / "check.json"
    check_json(rep, jpath, ("counts", "confusion", "min_clearance_mm", "parameters"))
    counts = rep["counts"]
    for key in ("spines", "neighbour_pairs", "pair_moves", "collisions"):
        integer(jpath, rep, "counts", key)
    for key in ("collided_allowed_missed", "collided_forbidden", "safe_forbidden_conservative",
                "safe_allowed"):  # fmt: skip
        integer(jpath, rep, "confusion", key)
    if not isinstance(rep["min_clearance_mm"].get("all_pairs"), dict):
        fail(jpath, "min_clearance_mm.all_pairs must be a table")
    number(jpath, rep, "min_clearance_mm", "all_pairs", "min", optional=True)
    ppath = base / "pairs.fits"
    pairs = check_table(pairs, PAIR_COLUMNS + (COLLIDED,), ppath, rows=counts["neighbour_pairs"])
    cpath = base / "collisions.fits"
    hits = check_table(hits, PAIR_COLUMNS, cpath, rows=counts["collisions"])
    collided = np.asarray(pairs["COLLIDED"])
    if int(collided.sum()) != counts["collisions"]:
        fail(ppath, f"column COLLIDED: {int(collided.sum())} collisions, check.json says "
                     f"{counts['collisions']}")  # fmt: skip
    conf = rep["confusion"]
    env = np.asarray(pairs["ENVELOPE_CONFLICT"])
    if int(np.sum(collided & ~env)) != conf["collided_allowed_missed"]:
        fail(ppath, "column ENVELOPE_CONFLICT: the missed collisions differ from check.json")
    if np.any(np.isnan(np.asarray(pairs["T_FIRST"]))[collided]):
        fail(ppath, "column T_FIRST: a collided pair has no time of first contact")
    if positioning is not None:
        if counts["spines"] != len(positioning.spine):
            fail(jpath, f"counts.spines is {counts['spines']}, the positioning has "
                         f"{len(positioning.spine)}")  # fmt: skip
        known = np.sort(positioning.spine)
        for table, path in ((pairs, ppath), (hits, cpath)):
            for col in ("SPINE_A", "SPINE_B"):
                keys_in(path, col, np.asarray(table[col], np.int64), known,
                         "a spine of the positioning")  # fmt: skip
    return CheckFolder(folder, rep, pairs, hits)


def save_check(report: dict, pairs, folder: str | Path) -> None:
    """Write a check folder (atomically): ``pairs.fits`` (every neighbour pair and iteration),
    ``collisions.fits`` (the pairs that collided, without the COLLIDED column) and
    ``check.json`` (``report``)."""
    with atomic_dir(folder) as tmp:
        hits = pairs[np.asarray(pairs["COLLIDED"], bool)]
        hits.remove_column("COLLIDED")
        hits.write(tmp / "collisions.fits", format="fits")
        pairs.write(tmp / "pairs.fits", format="fits")
        text = json.dumps(report, indent=2, allow_nan=False)
        (tmp / "check.json").write_text(text + "\n")
