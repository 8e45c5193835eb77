"""An allocation folder (``allocate``'s output, ``run``'s allocation stage): summary.json,
homes.fits, allocation.fits, targets.fits, and with ``full=True`` candidates.fits and
conflicts.npz, checked against each other."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from allocator.errors import InputError
from allocator.outputs import allocation_tables, summary_json
from echidna_sim.artifacts._io import (
    HOME_TOLERANCE_MM,
    TILT_SLACK,
    Column,
    check_json,
    check_table,
    fail,
    integer,
    keys_in,
    load_table,
    number,
    read_json,
    read_npz,
    read_table,
)


@dataclass
class AllocationFolder:
    folder: Path | None  # None: made in memory (``allocation_of``)
    summary: dict
    homes: object  # astropy Table, one row per (pass, spine)
    allocation: object  # one row per allocated fibre
    targets: object
    n_spines: int
    n_passes: int
    type_names: tuple[str, ...]

    def home_of(self, pass_number: int, spine: np.ndarray) -> np.ndarray:
        """[N, 2] homes of ``spine`` in ``pass_number`` (every spine is in every pass)."""
        h = self.homes
        rows = (pass_number - 1) * self.n_spines + np.asarray(spine, int)
        return np.stack([np.asarray(h["HOME_X_MM"])[rows], np.asarray(h["HOME_Y_MM"])[rows]], 1)


_SUMMARY_KEYS = ("positioner", "parameters", "counts", "yields")
_MEMORY = Path("(allocation in memory)")


def _summary(s: dict, path: Path) -> tuple[dict, int, int, int, int, int]:
    check_json(s, path, _SUMMARY_KEYS)
    if not isinstance(s["positioner"], dict) or not isinstance(s["counts"], dict):
        fail(path, "positioner and counts must be tables")
    n_spines = integer(path, s, "counts", "spines", lo=1)
    n_targets = integer(path, s, "counts", "targets")
    n_cands = integer(path, s, "counts", "candidates")
    n_passes = integer(path, s, "parameters", "passes", lo=1)
    by_type = s["yields"].get("by_spine_type") if isinstance(s["yields"], dict) else None
    if not isinstance(by_type, dict) or not by_type:
        fail(path, "yields.by_spine_type must be a non-empty table")
    made = sum(integer(path, s, "yields", "by_spine_type", k, "fibres_allocated") for k in by_type)
    types = s["positioner"].get("spine_types")
    if not isinstance(types, list) or not types:
        fail(path, "positioner.spine_types must be a non-empty list")
    for key in ("pitch_mm", "patrol_radius_mm", "spine_length_mm", "move_error_fraction"):
        number(path, s, "positioner", key, positive=True)
    if not isinstance(s["positioner"].get("name"), str) or not isinstance(
        s["positioner"].get("kind"), str
    ):
        fail(path, "positioner.name and positioner.kind must be strings")
    number(path, s, "yields", "total", "target_yield_pct", optional=True)
    number(path, s, "bounds", "upper_bound_target_yield_pct", optional=True)
    for name in s["yields"].get("by_spine_type", {}):
        number(path, s, "yields", "by_spine_type", name, "fibre_yield_pct", optional=True)
    return s, n_spines, n_passes, n_targets, n_cands, made


def _type_names(path: Path, summary: dict) -> tuple[str, ...]:
    names = []
    for t in summary["positioner"]["spine_types"]:
        name = t.get("name") if isinstance(t, dict) else None
        if not isinstance(name, str):
            fail(path, "positioner.spine_types entries need a name")
        names.append(name)
    return tuple(names)


def read_allocation(folder: str | Path, full: bool = False) -> AllocationFolder:
    """An allocation folder (``allocate``'s output, ``run``'s ``allocation`` stage), checked.

    ``full`` also checks ``candidates.fits`` and ``conflicts.npz`` (read by no command; checked
    before a ``run`` trusts the stage)."""
    folder = Path(folder)
    if not folder.is_dir():
        raise InputError(f"{folder}: no such allocation folder")
    for name in ("summary.json", "homes.fits", "allocation.fits", "targets.fits"):
        if not (folder / name).is_file():
            raise InputError(f"{folder}: missing {name} (not an allocation folder?)")
    summary = read_json(folder / "summary.json", _SUMMARY_KEYS)
    tables = {n: load_table(folder / n) for n in ("homes.fits", "allocation.fits",
                                                      "targets.fits")}  # fmt: skip
    return check_allocation(summary, tables, folder, full)


def allocation_of(run) -> AllocationFolder:
    """The allocation of an ``allocator`` run, in memory, as ``read_allocation`` would give it
    after ``allocator.outputs.write_allocation``: the same tables and summary, the same checks."""

    tables = {n: t for n, t in allocation_tables(run).items() if n != "candidates.fits"}
    return check_allocation(json.loads(summary_json(run)), tables, None)


def check_allocation(summary: dict, tables: dict, folder: Path | None, full: bool = False):
    """Check an allocation's summary and tables against each other (``folder``: where they were
    read from, None for one in memory)."""
    base = folder if folder is not None else _MEMORY
    summary, n_s, n_p, n_t, n_c, made = _summary(summary, base / "summary.json")
    types = _type_names(base / "summary.json", summary)
    homes_path, alloc_path, tpath = (base / n for n in ("homes.fits", "allocation.fits",
                                                        "targets.fits"))  # fmt: skip
    homes = check_table(
        tables["homes.fits"],
        (Column("PASS", "int", 1, n_p), Column("SPINE", "int", 0, n_s - 1),
         Column("SPINE_TYPE", "str"), Column("HOME_X_MM", "float"), Column("HOME_Y_MM", "float"),
         Column("DISABLED", "bool")),
        homes_path,
        rows=n_s * n_p,
    )  # fmt: skip
    expect_pass = np.repeat(np.arange(1, n_p + 1), n_s)
    expect_spine = np.tile(np.arange(n_s), n_p)
    if np.any(np.asarray(homes["PASS"]) != expect_pass):
        fail(homes_path, "column PASS: rows must run over passes 1.. in order, every spine once")
    if np.any(np.asarray(homes["SPINE"]) != expect_spine):
        fail(homes_path, "column SPINE: every pass must list spines 0.. once, in order")
    bad_type = ~np.isin(np.asarray(homes["SPINE_TYPE"]), types)
    if bad_type.any():
        k = int(np.flatnonzero(bad_type)[0])
        fail(homes_path, f"column SPINE_TYPE: {homes['SPINE_TYPE'][k]!r} is not a spine type")
    targets = check_table(
        tables["targets.fits"],
        (Column("TARGETID", "int"), Column("CLASS", "str"), Column("PRIORITY", "float"),
         Column("NUMOBS", "int", 0), Column("NOBS", "int", 0), Column("X_MM", "float"),
         Column("Y_MM", "float")),
        tpath,
        rows=n_t,
    )  # fmt: skip
    tid = np.asarray(targets["TARGETID"], np.int64)
    order = np.argsort(tid, kind="stable")
    sorted_tid = tid[order]
    if sorted_tid.size > 1 and np.any(sorted_tid[1:] == sorted_tid[:-1]):
        fail(tpath, "column TARGETID: duplicate ids")
    alloc = check_table(
        tables["allocation.fits"],
        (Column("PASS", "int", 1, n_p), Column("SPINE", "int", 0, n_s - 1),
         Column("SPINE_TYPE", "str"), Column("TARGETID", "int"), Column("X_MM", "float"),
         Column("Y_MM", "float"), Column("HOME_X_MM", "float"), Column("HOME_Y_MM", "float"),
         Column("TILT", "float", 0.0, 1.0 + TILT_SLACK), Column("TILT_DEG", "float", 0.0, 90.0)),
        alloc_path,
        rows=made,
    )  # fmt: skip
    a_pass = np.asarray(alloc["PASS"], np.int64)
    a_spine = np.asarray(alloc["SPINE"], np.int64)
    fibre = (a_pass - 1) * n_s + a_spine
    if np.unique(fibre).size != fibre.size:
        fail(alloc_path, "columns PASS, SPINE: a fibre is allocated twice in one pass")
    a_tid = np.asarray(alloc["TARGETID"], np.int64)
    keys_in(alloc_path, "TARGETID", a_tid, sorted_tid, "a TARGETID of targets.fits")
    rows = order[np.searchsorted(sorted_tid, a_tid)] if a_tid.size else np.zeros(0, int)
    for col in ("X_MM", "Y_MM"):
        if np.any(np.abs(np.asarray(alloc[col]) - np.asarray(targets[col])[rows]) > 1e-9):
            fail(alloc_path, f"column {col}: differs from the target's position in targets.fits")
    for col in ("HOME_X_MM", "HOME_Y_MM"):
        home = np.asarray(homes[col])[fibre]
        if np.any(np.abs(np.asarray(alloc[col]) - home) > HOME_TOLERANCE_MM):
            fail(alloc_path, f"column {col}: differs from the spine's home in homes.fits")
    if np.any(np.asarray(homes["DISABLED"])[fibre]):
        fail(alloc_path, "columns PASS, SPINE: a disabled spine is allocated")
    if np.any(np.asarray(alloc["SPINE_TYPE"]) != np.asarray(homes["SPINE_TYPE"])[fibre]):
        fail(alloc_path, "column SPINE_TYPE: differs from the spine's type in homes.fits")
    nobs = np.bincount(rows, minlength=n_t) if n_t else np.zeros(0, int)
    if np.any(nobs != np.asarray(targets["NOBS"])):
        fail(tpath, "column NOBS: differs from the observations in allocation.fits")
    out = AllocationFolder(folder, summary, homes, alloc, targets, n_s, n_p, types)
    if full and folder is not None:
        _check_candidates(out, n_c, sorted_tid)
    return out


def _check_candidates(a: AllocationFolder, n_cands: int, sorted_tid: np.ndarray) -> None:
    path = a.folder / "candidates.fits"
    cands = read_table(
        path,
        (Column("PASS", "int", 1, a.n_passes), Column("SPINE", "int", 0, a.n_spines - 1),
         Column("TARGETID", "int"), Column("TILT", "float", 0.0, 1.0 + TILT_SLACK),
         Column("WEIGHT", "float", required=False)),
        rows=n_cands,
    )  # fmt: skip
    keys_in(path, "TARGETID", np.asarray(cands["TARGETID"], np.int64), sorted_tid,
             "a TARGETID of targets.fits")  # fmt: skip
    cpath = a.folder / "conflicts.npz"
    z = read_npz(cpath, ("a", "b", "park_candidate", "park_fibre"))
    n_fibres = a.n_spines * a.n_passes
    for key, hi in (("a", n_cands), ("b", n_cands), ("park_candidate", n_cands),
                    ("park_fibre", n_fibres)):  # fmt: skip
        v = z[key]
        if v.ndim != 1 or not np.issubdtype(v.dtype, np.integer):
            fail(cpath, f"{key} must be a 1-D integer array")
        if v.size and (v.min() < 0 or v.max() >= hi):
            fail(cpath, f"{key} holds an index outside [0, {hi})")
    if z["a"].size != z["b"].size or z["park_candidate"].size != z["park_fibre"].size:
        fail(cpath, "pair arrays differ in length")
