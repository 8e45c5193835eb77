"""One validating reader per artifact: every command and every stage reads its files through here.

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

Digests recorded by the stages (``stages.py``) are a second line of defence; these readers are the
first.
"""

from __future__ import annotations

import contextlib
import json
import math
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from allocator.errors import InputError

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
    "read_positioning",
    "match_positioning",
    "read_check",
    "read_losses",
    "read_report",
    "read_run_record",
    "TRAJECTORY_KEYS",
]

TRAJECTORY_KEYS = ("t", "tip_xyz_mm", "pivot_xyz_mm", "spine", "target_xy_mm", "iteration_end_s")
LENGTH_TOLERANCE = 1e-3  # relative: every tip must lie at the spine length from its pivot
ROLES = ("allocated", "parked", "disabled")
TILT_SLACK = 1e-9  # the normalised tilt of a candidate lies in [0, 1 + slack]
HOME_TOLERANCE_MM = 1e-6


@contextlib.contextmanager
def quiet():
    """Silence library warnings (astropy's FITS and unit warnings, numpy's) around a read."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        with np.errstate(all="ignore"):
            yield


@dataclass(frozen=True)
class Column:
    """A column of a table artifact: its kind ('int', 'float', 'number', 'bool', 'str'),
    whether NaN is allowed, and an inclusive range."""

    name: str
    kind: str
    lo: float | None = None
    hi: float | None = None
    nan_ok: bool = False
    required: bool = True


def _fail(path: Path, what: str):
    raise InputError(f"{path}: {what}")


def read_json(path: Path, keys: tuple[str, ...] = ()) -> dict:
    """A JSON object with the given top-level keys (each a non-null value)."""
    path = Path(path)
    if not path.is_file():
        _fail(path, "missing")
    try:
        obj = json.loads(path.read_text())
    except (ValueError, OSError, UnicodeDecodeError) as exc:
        _fail(path, f"unreadable JSON ({exc})".splitlines()[0])
    if not isinstance(obj, dict):
        _fail(path, "not a JSON object")
    missing = [k for k in keys if obj.get(k) is None]
    if missing:
        _fail(path, f"missing key(s) {', '.join(missing)}")
    return obj


def _kind_ok(kind: str, dtype: np.dtype) -> bool:
    if kind == "int":
        return np.issubdtype(dtype, np.integer) and dtype != np.bool_
    if kind == "float":
        return np.issubdtype(dtype, np.floating)
    if kind == "number":
        return (np.issubdtype(dtype, np.number)) and dtype != np.bool_
    if kind == "bool":
        return dtype == np.bool_
    return dtype.kind in "SU"


def read_table(path: Path, columns: tuple[Column, ...], rows: int | None = None):
    """A FITS or ECSV table with ``columns`` checked (kind, finite, range) and, when given, its
    row count; returns the astropy Table with string columns decoded."""
    from astropy.table import Table

    path = Path(path)
    if not path.is_file():
        _fail(path, "missing")
    fmt = "ascii.ecsv" if path.suffix == ".ecsv" else "fits"
    try:
        with quiet():
            table = Table.read(path, format=fmt)
    except Exception as exc:  # astropy raises many types for a file that is not a table
        _fail(path, f"unreadable {fmt.split('.')[-1].upper()} table ({exc})".splitlines()[0])
    if rows is not None and len(table) != rows:
        _fail(path, f"{len(table)} rows, expected {rows}")
    for col in columns:
        if col.name not in table.colnames:
            if col.required:
                _fail(path, f"missing column {col.name}")
            continue
        c = table[col.name]
        if np.ma.isMaskedArray(c) and col.kind == "float":
            data = np.asarray(np.ma.filled(c.astype(float), np.nan))  # a FITS null is NaN
        else:
            data = np.asarray(np.ma.getdata(c))
        if data.ndim != 1:
            _fail(path, f"column {col.name} must be one value per row, has shape {data.shape}")
        if not _kind_ok(col.kind, data.dtype):
            _fail(path, f"column {col.name} must hold {col.kind} values, has {data.dtype}")
        if col.kind == "str":
            table[col.name] = np.char.strip(data.astype(str))
            continue
        if col.kind in ("float", "number"):
            data = data.astype(float)
            bad = ~np.isfinite(data) & ~(col.nan_ok & np.isnan(data))
            if bad.any():
                k = int(np.flatnonzero(bad)[0])
                _fail(path, f"column {col.name} holds a non-finite value ({data[k]}) at row {k}")
        values = data[~np.isnan(data)] if col.kind in ("float", "number") else data
        if values.size and col.lo is not None and values.min() < col.lo:
            _fail(path, f"column {col.name} holds {values.min()}, below {col.lo:g}")
        if values.size and col.hi is not None and values.max() > col.hi:
            _fail(path, f"column {col.name} holds {values.max()}, above {col.hi:g}")
        if np.ma.isMaskedArray(c) and col.kind == "float":
            table[col.name] = data  # NaN where FITS had a null
    return table


def _read_npz(path: Path, keys: tuple[str, ...]) -> dict[str, np.ndarray]:
    path = Path(path)
    if not path.is_file():
        _fail(path, "missing")
    try:
        with np.load(path, allow_pickle=False) as z:
            missing = [k for k in keys if k not in z.files]
            if missing:
                _fail(path, f"missing array(s) {', '.join(missing)}")
            return {k: np.asarray(z[k]) for k in z.files}
    except InputError:
        raise
    except Exception as exc:  # zip, pickle and format errors: any unreadable file is bad input
        _fail(path, f"unreadable ({exc})".splitlines()[0])


# --- allocation -----------------------------------------------------------------------------


@dataclass
class AllocationFolder:
    folder: Path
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


def _number(path, obj, *keys, positive=False, optional=False):
    """The finite number at ``obj[k1][k2]...`` (``optional``: None allowed)."""
    v = obj
    for k in keys:
        v = v.get(k) if isinstance(v, dict) else None
    if v is None and optional:
        return None
    if (
        isinstance(v, bool)
        or not isinstance(v, int | float)
        or not math.isfinite(v)
        or (positive and v <= 0)
    ):
        kind = "a positive number" if positive else "a finite number"
        _fail(path, f"{'.'.join(keys)} must be {kind}, got {v!r}")
    return v


def _int(summary_path, obj, *keys, lo=0):
    v = obj
    for k in keys:
        v = v.get(k) if isinstance(v, dict) else None
    if isinstance(v, bool) or not isinstance(v, int) or v < lo:
        _fail(summary_path, f"{'.'.join(keys)} must be an integer >= {lo}, got {v!r}")
    return v


def _summary(folder: Path) -> tuple[dict, int, int, int, int, int]:
    path = folder / "summary.json"
    s = read_json(path, ("positioner", "parameters", "counts", "yields"))
    if not isinstance(s["positioner"], dict) or not isinstance(s["counts"], dict):
        _fail(path, "positioner and counts must be tables")
    n_spines = _int(path, s, "counts", "spines", lo=1)
    n_targets = _int(path, s, "counts", "targets")
    n_cands = _int(path, s, "counts", "candidates")
    n_passes = _int(path, s, "parameters", "passes", lo=1)
    by_type = s["yields"].get("by_spine_type") if isinstance(s["yields"], dict) else None
    if not isinstance(by_type, dict) or not by_type:
        _fail(path, "yields.by_spine_type must be a non-empty table")
    made = sum(_int(path, s, "yields", "by_spine_type", k, "fibres_allocated") for k in by_type)
    types = s["positioner"].get("spine_types")
    if not isinstance(types, list) or not types:
        _fail(path, "positioner.spine_types must be a non-empty list")
    for key in ("pitch_mm", "patrol_radius_mm", "spine_length_mm", "move_error_fraction"):
        _number(path, s, "positioner", key, positive=True)
    if not isinstance(s["positioner"].get("name"), str) or not isinstance(
        s["positioner"].get("kind"), str
    ):
        _fail(path, "positioner.name and positioner.kind must be strings")
    _number(path, s, "yields", "total", "target_yield_pct", optional=True)
    _number(path, s, "bounds", "upper_bound_target_yield_pct", optional=True)
    for name in s["yields"].get("by_spine_type", {}):
        _number(path, s, "yields", "by_spine_type", name, "fibre_yield_pct", optional=True)
    return s, n_spines, n_passes, n_targets, n_cands, made


def _type_names(path: Path, summary: dict) -> tuple[str, ...]:
    names = []
    for t in summary["positioner"]["spine_types"]:
        name = t.get("name") if isinstance(t, dict) else None
        if not isinstance(name, str):
            _fail(path, "positioner.spine_types entries need a name")
        names.append(name)
    return tuple(names)


def _keys_in(path: Path, col: str, values: np.ndarray, allowed: np.ndarray, what: str):
    """Every one of ``values`` is among ``allowed`` (sorted unique)."""
    if values.size == 0:
        return
    pos = np.clip(np.searchsorted(allowed, values), 0, max(allowed.size - 1, 0))
    bad = (allowed.size == 0) | (allowed[pos] != values) if allowed.size else np.ones_like(values)
    if np.any(bad):
        k = int(np.flatnonzero(bad)[0])
        _fail(path, f"column {col}: {values[k]} at row {k} is not {what}")


def read_allocation(folder: str | Path, full: bool = False) -> AllocationFolder:
    """An allocation folder (``allocate``'s output, ``run``'s ``allocation`` stage), checked.

    ``full`` also checks ``candidates.fits`` and ``conflicts.npz`` (read by no command; checked
    before a ``run`` trusts the stage)."""
    folder = Path(folder)
    if not folder.is_dir():
        raise InputError(f"--allocation {folder}: no such folder")
    for name in ("summary.json", "homes.fits", "allocation.fits", "targets.fits"):
        if not (folder / name).is_file():
            raise InputError(f"--allocation {folder}: missing {name} (not an allocation folder?)")
    summary, n_s, n_p, n_t, n_c, made = _summary(folder)
    types = _type_names(folder / "summary.json", summary)
    homes_path, alloc_path, tpath = (folder / n for n in ("homes.fits", "allocation.fits",
                                                          "targets.fits"))  # fmt: skip
    homes = read_table(
        homes_path,
        (Column("PASS", "int", 1, n_p), Column("SPINE", "int", 0, n_s - 1),
         Column("SPINE_TYPE", "str"), Column("HOME_X_MM", "float"), Column("HOME_Y_MM", "float"),
         Column("DISABLED", "bool")),
        rows=n_s * n_p,
    )  # fmt: skip
    expect_pass = np.repeat(np.arange(1, n_p + 1), n_s)
    expect_spine = np.tile(np.arange(n_s), n_p)
    if np.any(np.asarray(homes["PASS"]) != expect_pass):
        _fail(homes_path, "column PASS: rows must run over passes 1.. in order, every spine once")
    if np.any(np.asarray(homes["SPINE"]) != expect_spine):
        _fail(homes_path, "column SPINE: every pass must list spines 0.. once, in order")
    bad_type = ~np.isin(np.asarray(homes["SPINE_TYPE"]), types)
    if bad_type.any():
        k = int(np.flatnonzero(bad_type)[0])
        _fail(homes_path, f"column SPINE_TYPE: {homes['SPINE_TYPE'][k]!r} is not a spine type")
    targets = read_table(
        tpath,
        (Column("TARGETID", "int"), Column("CLASS", "str"), Column("PRIORITY", "float"),
         Column("NUMOBS", "int", 0), Column("NOBS", "int", 0), Column("X_MM", "float"),
         Column("Y_MM", "float")),
        rows=n_t,
    )  # fmt: skip
    tid = np.asarray(targets["TARGETID"], np.int64)
    order = np.argsort(tid, kind="stable")
    sorted_tid = tid[order]
    if sorted_tid.size > 1 and np.any(sorted_tid[1:] == sorted_tid[:-1]):
        _fail(tpath, "column TARGETID: duplicate ids")
    alloc = read_table(
        alloc_path,
        (Column("PASS", "int", 1, n_p), Column("SPINE", "int", 0, n_s - 1),
         Column("SPINE_TYPE", "str"), Column("TARGETID", "int"), Column("X_MM", "float"),
         Column("Y_MM", "float"), Column("HOME_X_MM", "float"), Column("HOME_Y_MM", "float"),
         Column("TILT", "float", 0.0, 1.0 + TILT_SLACK), Column("TILT_DEG", "float", 0.0, 90.0)),
        rows=made,
    )  # fmt: skip
    a_pass = np.asarray(alloc["PASS"], np.int64)
    a_spine = np.asarray(alloc["SPINE"], np.int64)
    fibre = (a_pass - 1) * n_s + a_spine
    if np.unique(fibre).size != fibre.size:
        _fail(alloc_path, "columns PASS, SPINE: a fibre is allocated twice in one pass")
    a_tid = np.asarray(alloc["TARGETID"], np.int64)
    _keys_in(alloc_path, "TARGETID", a_tid, sorted_tid, "a TARGETID of targets.fits")
    rows = order[np.searchsorted(sorted_tid, a_tid)] if a_tid.size else np.zeros(0, int)
    for col in ("X_MM", "Y_MM"):
        if np.any(np.abs(np.asarray(alloc[col]) - np.asarray(targets[col])[rows]) > 1e-9):
            _fail(alloc_path, f"column {col}: differs from the target's position in targets.fits")
    for col in ("HOME_X_MM", "HOME_Y_MM"):
        home = np.asarray(homes[col])[fibre]
        if np.any(np.abs(np.asarray(alloc[col]) - home) > HOME_TOLERANCE_MM):
            _fail(alloc_path, f"column {col}: differs from the spine's home in homes.fits")
    if np.any(np.asarray(homes["DISABLED"])[fibre]):
        _fail(alloc_path, "columns PASS, SPINE: a disabled spine is allocated")
    if np.any(np.asarray(alloc["SPINE_TYPE"]) != np.asarray(homes["SPINE_TYPE"])[fibre]):
        _fail(alloc_path, "column SPINE_TYPE: differs from the spine's type in homes.fits")
    nobs = np.bincount(rows, minlength=n_t) if n_t else np.zeros(0, int)
    if np.any(nobs != np.asarray(targets["NOBS"])):
        _fail(tpath, "column NOBS: differs from the observations in allocation.fits")
    out = AllocationFolder(folder, summary, homes, alloc, targets, n_s, n_p, types)
    if full:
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
    _keys_in(path, "TARGETID", np.asarray(cands["TARGETID"], np.int64), sorted_tid,
             "a TARGETID of targets.fits")  # fmt: skip
    cpath = a.folder / "conflicts.npz"
    z = _read_npz(cpath, ("a", "b", "park_candidate", "park_fibre"))
    n_fibres = a.n_spines * a.n_passes
    for key, hi in (("a", n_cands), ("b", n_cands), ("park_candidate", n_cands),
                    ("park_fibre", n_fibres)):  # fmt: skip
        v = z[key]
        if v.ndim != 1 or not np.issubdtype(v.dtype, np.integer):
            _fail(cpath, f"{key} must be a 1-D integer array")
        if v.size and (v.min() < 0 or v.max() >= hi):
            _fail(cpath, f"{key} holds an index outside [0, {hi})")
    if z["a"].size != z["b"].size or z["park_candidate"].size != z["park_fibre"].size:
        _fail(cpath, "pair arrays differ in length")


# --- positioning ----------------------------------------------------------------------------


@dataclass
class Positioning:
    t: np.ndarray
    tip: np.ndarray
    pivot: np.ndarray
    spine: np.ndarray
    target: np.ndarray
    iteration_end_s: np.ndarray
    report: dict
    cycles: np.ndarray | None  # [I, N] cycles each spine drove per iteration, when recorded
    role: np.ndarray | None = None  # [N] "allocated", "parked", "disabled"
    folder: Path | None = None
    arrays: dict = field(default_factory=dict)  # every array of trajectories.npz


def read_positioning(folder: str | Path) -> Positioning:
    """A positioning folder (``position``'s output, ``run``'s position stages), checked."""
    from .shapes import SpineParts

    folder = Path(folder)
    if not folder.is_dir():
        raise InputError(f"--positioning {folder}: no such folder")
    for name in ("trajectories.npz", "positioning.json"):
        if not (folder / name).is_file():
            raise InputError(f"--positioning {folder}: missing {name}")
    jpath = folder / "positioning.json"
    report = read_json(jpath, ("spine_geometry", "parameters", "spines", "totals"))
    if not isinstance(report["spine_geometry"], dict):
        _fail(jpath, "spine_geometry must be a table (not a positioning?)")
    try:
        SpineParts.from_shape(report["spine_geometry"])
        length = float(report["spine_geometry"]["length_mm"])
    except (KeyError, TypeError, ValueError):
        _fail(jpath, "malformed spine_geometry")
    _number(jpath, report, "spine_geometry", "length_mm", positive=True)
    params = report["parameters"]
    if not isinstance(params, dict):
        _fail(jpath, "parameters must be a table")
    p = params.get("pass")
    if isinstance(p, bool) or not isinstance(p, int) or p < 1:
        _fail(jpath, f"parameters.pass must be a positive integer, got {p!r}")
    if params.get("backend") not in ("mujoco", "fast"):
        _fail(jpath, f"parameters.backend must be mujoco or fast, got {params.get('backend')!r}")
    _number(jpath, report, "parameters", "golf", "tolerance_um", positive=True)
    totals = report["totals"]
    for key in ("allocated", "within_tolerance", "iterations_max"):
        _int(jpath, report, "totals", key)
    _number(jpath, report, "totals", "instrument_seconds")
    if not isinstance(totals.get("final_error_um"), dict):
        _fail(jpath, "totals.final_error_um must be a table")
    _number(jpath, report, "totals", "final_error_um", "median", optional=True)
    spines = report["spines"]
    if not isinstance(spines, list) or not all(isinstance(x, dict) for x in spines):
        _fail(jpath, "spines must be a list of tables")
    where = folder / "trajectories.npz"
    arrays = _read_npz(where, TRAJECTORY_KEYS)
    t, tip, pivot = arrays["t"], arrays["tip_xyz_mm"], arrays["pivot_xyz_mm"]
    n = len(pivot) if pivot.ndim == 2 else -1
    shapes = {
        "t": (len(t),),
        "tip_xyz_mm": (len(t), n, 3),
        "pivot_xyz_mm": (n, 3),
        "spine": (n,),
        "target_xy_mm": (n, 2),
    }
    for key, shape in shapes.items():
        if arrays[key].shape != shape:
            _fail(where, f"{key} has shape {arrays[key].shape}, expected {shape}")
    for key in ("t", "tip_xyz_mm", "pivot_xyz_mm", "target_xy_mm", "iteration_end_s"):
        if not np.issubdtype(arrays[key].dtype, np.floating):
            _fail(where, f"{key} must hold floating-point numbers, has {arrays[key].dtype}")
    if not np.issubdtype(arrays["spine"].dtype, np.integer):
        _fail(where, f"spine must hold integers, has {arrays['spine'].dtype}")
    if arrays["iteration_end_s"].ndim != 1 or not np.isfinite(arrays["iteration_end_s"]).all():
        _fail(where, "iteration_end_s must be a finite 1-D array")
    for key in ("t", "tip_xyz_mm", "pivot_xyz_mm"):
        if not np.isfinite(arrays[key]).all():
            _fail(where, f"{key} holds NaN or infinite values")
    if len(t) == 0 or n == 0:
        _fail(where, "no samples or no spines")
    if len(t) > 1 and np.any(np.diff(t) < 0):
        _fail(where, "t is not non-decreasing")
    if np.ptp(pivot[:, 2]) > 1e-9:
        _fail(where, "pivot_xyz_mm: the pivots must share one height (a flat focal plane)")
    if np.unique(arrays["spine"]).size != n or arrays["spine"].min() < 0:
        _fail(where, "spine must list distinct non-negative spine ids")
    arm = tip - pivot[None]
    if np.abs(np.linalg.norm(arm, axis=2) / length - 1).max() > LENGTH_TOLERANCE or np.any(
        arm[..., 2] <= 0
    ):
        _fail(where, f"tip_xyz_mm: tips must lie at the spine length ({length:g} mm) above "
                     "their pivots")  # fmt: skip
    if len(spines) != n:
        _fail(jpath, f"spines lists {len(spines)} spines, trajectories.npz has {n}")
    ids = [s.get("spine") for s in spines]
    if any(isinstance(i, bool) or not isinstance(i, int) for i in ids) or np.any(
        np.asarray(ids, dtype=np.int64) != arrays["spine"]
    ):
        _fail(jpath, "spines: the spine ids differ from trajectories.npz")
    role = np.array([s.get("role") for s in spines], dtype=object)
    if not np.all(np.isin(role, ROLES)):
        _fail(jpath, f"spines: a role is not one of {', '.join(ROLES)}")
    target = arrays["target_xy_mm"]
    allocated = role == "allocated"
    if not np.isfinite(target[allocated]).all() or not np.isnan(target[~allocated]).all():
        _fail(where, "target_xy_mm must be finite for allocated spines and NaN for the others")
    for k in np.flatnonzero(allocated):
        tid = spines[k].get("targetid")
        if isinstance(tid, bool) or not isinstance(tid, int):
            _fail(jpath, f"spines: allocated spine {ids[k]} has no integer targetid")
    n_iter = len(arrays["iteration_end_s"])
    for key, rows in (("requested_xy_mm", n_iter), ("measured_xy_mm", n_iter + 1),
                      ("true_xy_mm", n_iter + 1)):  # fmt: skip
        v = arrays.get(key)
        if v is None:
            continue
        if v.shape != (rows, n, 2) or not np.issubdtype(v.dtype, np.floating):
            _fail(where, f"{key} has shape {v.shape}, expected {(rows, n, 2)} floats")
        if np.isinf(v).any():  # NaN: no request or no measurement in that iteration
            _fail(where, f"{key} holds infinite values")
    if "role" in arrays and not np.array_equal(arrays["role"].astype(str), role.astype(str)):
        _fail(where, "role differs from positioning.json's spines")
    cycles = arrays.get("cycles")
    if cycles is not None and cycles.shape != (n_iter, n):
        cycles = None
    return Positioning(
        t, tip, pivot, arrays["spine"].astype(int), target, arrays["iteration_end_s"], report,
        cycles, role.astype(str), folder, arrays,
    )  # fmt: skip


def match_positioning(alloc: AllocationFolder, pos: Positioning) -> int:
    """Check that ``pos`` positions ``alloc``: its pass, spines, pivots (the homes of that pass)
    and targets; returns the pass."""
    p = int(pos.report["parameters"]["pass"])
    folder = alloc.folder
    jpath = (pos.folder or Path(".")) / "positioning.json"
    if p > alloc.n_passes:
        _fail(jpath, f"parameters.pass {p} is beyond the {alloc.n_passes} passes of allocation "
                     f"{folder}")  # fmt: skip
    bad = (pos.spine < 0) | (pos.spine >= alloc.n_spines)
    if bad.any():
        _fail(jpath, f"spines {pos.spine[bad][:5].tolist()} are not spines of allocation "
                     f"{folder} (trajectories.npz spine)")  # fmt: skip
    home = alloc.home_of(p, pos.spine)
    if np.abs(home - pos.pivot[:, :2]).max() > HOME_TOLERANCE_MM:
        raise InputError(
            f"the positioning does not match allocation {folder}: its pivots are not the homes "
            f"of pass {p}"
        )
    a = alloc.allocation
    sel = np.asarray(a["PASS"]) == p
    spines = np.asarray(a["SPINE"], np.int64)[sel]
    xy = np.stack([np.asarray(a["X_MM"])[sel], np.asarray(a["Y_MM"])[sel]], 1)
    n = pos.spine.size
    allocated, want = np.zeros(n, bool), np.full((n, 2), np.nan)
    if spines.size:  # each positioned spine's allocated target in this pass, if any
        order = np.argsort(spines)
        k = np.clip(np.searchsorted(spines[order], pos.spine), 0, spines.size - 1)
        allocated = spines[order][k] == pos.spine
        want[allocated] = xy[order][k][allocated]
    got = pos.target
    has_target = ~np.isnan(got).all(axis=1)
    off = np.hypot(*np.nan_to_num(want - got, nan=np.inf).T)
    differs = (allocated != has_target) | (allocated & ~(off <= 1e-6))
    if differs.any():
        s = int(pos.spine[np.flatnonzero(differs)[0]])
        raise InputError(
            f"the positioning does not match allocation {folder}: spine {s}'s target differs"
        )
    return p


# --- collision check ------------------------------------------------------------------------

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
        _int(jpath, rep, "counts", key)
    for key in ("collided_allowed_missed", "collided_forbidden", "safe_forbidden_conservative",
                "safe_allowed"):  # fmt: skip
        _int(jpath, rep, "confusion", key)
    if not isinstance(rep["min_clearance_mm"].get("all_pairs"), dict):
        _fail(jpath, "min_clearance_mm.all_pairs must be a table")
    _number(jpath, rep, "min_clearance_mm", "all_pairs", "min", optional=True)
    ppath = folder / "pairs.fits"
    pairs = read_table(ppath, PAIR_COLUMNS + (Column("COLLIDED", "bool"),),
                       rows=counts["neighbour_pairs"])  # fmt: skip
    cpath = folder / "collisions.fits"
    hits = read_table(cpath, PAIR_COLUMNS, rows=counts["collisions"])
    collided = np.asarray(pairs["COLLIDED"])
    if int(collided.sum()) != counts["collisions"]:
        _fail(ppath, f"column COLLIDED: {int(collided.sum())} collisions, check.json says "
                     f"{counts['collisions']}")  # fmt: skip
    conf = rep["confusion"]
    env = np.asarray(pairs["ENVELOPE_CONFLICT"])
    if int(np.sum(collided & ~env)) != conf["collided_allowed_missed"]:
        _fail(ppath, "column ENVELOPE_CONFLICT: the missed collisions differ from check.json")
    if np.any(np.isnan(np.asarray(pairs["T_FIRST"]))[collided]):
        _fail(ppath, "column T_FIRST: a collided pair has no time of first contact")
    if positioning is not None:
        if counts["spines"] != len(positioning.spine):
            _fail(jpath, f"counts.spines is {counts['spines']}, the positioning has "
                         f"{len(positioning.spine)}")  # fmt: skip
        known = np.sort(positioning.spine)
        for table, path in ((pairs, ppath), (hits, cpath)):
            for col in ("SPINE_A", "SPINE_B"):
                _keys_in(path, col, np.asarray(table[col], np.int64), known,
                         "a spine of the positioning")  # fmt: skip
    return CheckFolder(folder, rep, pairs, hits)


# --- losses ---------------------------------------------------------------------------------

LOSS_COLUMNS = (
    Column("PASS", "int", 1), Column("SPINE", "int", 0), Column("SPINE_TYPE", "str"),
    Column("TARGETID", "int"), Column("CLASS", "str"), Column("TILT", "float", 0.0),
    Column("TILT_DEG", "float", 0.0, 90.0), Column("FOCUS_UM", "float"),
    Column("DEFOCUS_UM", "float"), Column("OFFSET_UM", "float", 0.0),
    Column("FRD_THROUGHPUT", "float", 0.0, 1.0), Column("DEFOCUS_THROUGHPUT", "float", 0.0, 1.0),
    Column("RELATIVE_THROUGHPUT", "float", 0.0, 1.0 + 1e-9), Column("SN_LOSS", "float", -1e-9, 1),
    Column("SPEED_LOSS", "float", -1e-9, 1.0), Column("SOURCE", "str"),
)  # fmt: skip


@dataclass
class LossesFolder:
    folder: Path
    report: dict
    table: object
    summary: object


def read_losses(folder: str | Path, allocation: AllocationFolder | None = None) -> LossesFolder:
    """A losses folder: its per-fibre table against ``losses.json`` and, when given, against the
    allocation's fibres (same pass, spine and target, row for row)."""
    folder = Path(folder)
    jpath = folder / "losses.json"
    rep = read_json(jpath, ("summary", "parameters", "reference"))
    overall = rep["summary"].get("overall") if isinstance(rep["summary"], dict) else None
    if not isinstance(overall, dict):
        _fail(jpath, "summary.overall must be a table")
    n = _int(jpath, rep, "summary", "overall", "fibres")
    fpath = folder / "losses.fits"
    table = read_table(fpath, LOSS_COLUMNS, rows=n)
    if n:
        for key in ("mean_sn_loss", "mean_speed_loss", "tilt_rms", "tilt_deg_mean"):
            v = overall.get(key)
            if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
                _fail(jpath, f"summary.overall.{key} must be a finite number, got {v!r}")
        mean = float(np.mean(np.asarray(table["SN_LOSS"])))
        if abs(mean - overall["mean_sn_loss"]) > 1e-9 * max(1.0, abs(mean)):
            _fail(fpath, "column SN_LOSS: its mean differs from losses.json")
    summary = read_table(folder / "losses_summary.ecsv",
                         (Column("GROUP", "str"), Column("KIND", "str"),
                          Column("FIBRES", "number", 0)))  # fmt: skip
    if allocation is not None:
        a = allocation.allocation
        if n != len(a):
            _fail(fpath, f"{n} rows, the allocation has {len(a)} fibres")
        for col in ("PASS", "SPINE", "TARGETID"):
            if np.any(np.asarray(table[col]) != np.asarray(a[col])):
                _fail(fpath, f"column {col}: differs from the allocation's fibres")
    return LossesFolder(folder, rep, table, summary)


# --- report and run record ------------------------------------------------------------------


def read_report(folder: str | Path) -> str:
    """``report.html`` of a report stage: one complete HTML document."""
    path = Path(folder) / "report.html"
    if not path.is_file():
        _fail(path, "missing")
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as exc:
        _fail(path, f"unreadable ({exc})".splitlines()[0])
    if not text.startswith("<!DOCTYPE html>") or not text.rstrip().endswith("</html>"):
        _fail(path, "not a complete HTML report")
    return text


def read_run_record(out: str | Path) -> dict:
    """``run.json``: the configuration as run and its planned stages."""
    path = Path(out) / "run.json"
    rec = read_json(path, ("config", "stages"))
    if not isinstance(rec["config"], dict) or not isinstance(rec["stages"], list):
        _fail(path, "config must be a table and stages a list")
    return rec
