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
    fail,
    integer,
    keys_in,
    number,
    read_json,
    read_table,
)
from echidna_sim.artifacts.positioning import Positioning

PAIR_COLUMNS = (
    Column("SPINE_A", "int", 0), Column("SPINE_B", "int", 0), Column("ITERATION", "int", 0),
    Column("T_FIRST", "float", nan_ok=True), Column("MIN_DISTANCE_MM", "float", 0.0),
    Column("ENVELOPE_CONFLICT", "bool"),
)  # fmt: skip


@dataclass
class CheckFolder:
    folder: Path
    report: dict
    pairs: object
    collisions: object


def read_check(folder: str | Path, positioning: Positioning | None = None) -> CheckFolder:
    """A check folder: the counts of ``check.json`` against its tables, and (when given) the
    pairs' spines against the positioning's."""
    folder = Path(folder)
    jpath = folder / "check.json"
    rep = read_json(jpath, ("counts", "confusion", "min_clearance_mm", "parameters"))
    counts = rep["counts"]
    for key in ("spines", "neighbour_pairs", "pair_moves", "collisions"):
        integer(jpath, rep, "counts", key)
    for key in ("collided_allowed_missed", "collided_forbidden", "safe_forbidden_conservative",
                "safe_allowed"):  # fmt: skip
        integer(jpath, rep, "confusion", key)
    if not isinstance(rep["min_clearance_mm"].get("all_pairs"), dict):
        fail(jpath, "min_clearance_mm.all_pairs must be a table")
    number(jpath, rep, "min_clearance_mm", "all_pairs", "min", optional=True)
    ppath = folder / "pairs.fits"
    pairs = read_table(ppath, PAIR_COLUMNS + (Column("COLLIDED", "bool"),),
                       rows=counts["neighbour_pairs"])  # fmt: skip
    cpath = folder / "collisions.fits"
    hits = read_table(cpath, PAIR_COLUMNS, rows=counts["collisions"])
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
