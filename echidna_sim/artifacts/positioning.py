"""A positioning folder (``position``'s output, ``run``'s position stages): positioning.json
and trajectories.npz, and its match against the allocation it positions."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from allocator.errors import InputError
from allocator.outputs import atomic_dir
from echidna_sim.artifacts._io import (
    HOME_TOLERANCE_MM,
    check_json,
    copy_folder,
    fail,
    integer,
    number,
    read_json,
    read_npz,
)
from echidna_sim.artifacts.allocation import AllocationFolder

TRAJECTORY_KEYS = ("t", "tip_xyz_mm", "pivot_xyz_mm", "spine", "target_xy_mm", "iteration_end_s")
LENGTH_TOLERANCE = 1e-3  # relative: every tip must lie at the spine length from its pivot
ROLES = ("allocated", "parked", "disabled")
_REPORT_KEYS = ("spine_geometry", "parameters", "spines", "totals")


FILES = ("trajectories.npz", "positioning.json")
# the per-spine table of ``Positioning.tables()``: positioning.json's spines -> column, unit
SPINE_COLUMNS = (("spine", "SPINE", None), ("role", "ROLE", None),
                 ("targetid", "TARGETID", None), ("iterations", "ITERATIONS", None),
                 ("final_error_um", "FINAL_ERROR_UM", "um"),
                 ("final_measured_error_um", "FINAL_MEASURED_ERROR_UM", "um"),
                 ("converged", "CONVERGED", None), ("overshoot_um", "OVERSHOOT_UM", "um"),
                 ("creep_um_per_s", "CREEP_UM_PER_S", "um / s"))  # fmt: skip


@dataclass
class Positioning:
    """One pass positioned, read from its folder or made in memory (``positioning_of``):
    the trajectories' arrays, ``report`` (positioning.json, also ``summary``); ``tables()``
    (the spines, one row each) and ``save(folder)``."""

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
    allocation: object = None  # the AllocationFolder it positions, when known in memory

    @property
    def summary(self) -> dict:
        return self.report

    def tables(self) -> dict:
        """{"spines": one row per spine of positioning.json (role, target, iterations,
        errors; None as NaN or -1)}: a positioning has no table file of its own."""
        from astropy.table import Column, Table

        rows = self.report["spines"]
        out = Table()
        for key, name, unit in SPINE_COLUMNS:
            values = [s.get(key) for s in rows]
            if unit is not None:
                values = np.array([np.nan if v is None else float(v) for v in values])
            out[name] = Column(values, unit=unit)
        return {"spines": out}

    def save(self, folder: str | Path) -> Path:
        """Write the positioning folder atomically, as ``position`` writes it (a folder read
        from disk: a copy of its files)."""
        if self.folder is not None:
            return copy_folder(self.folder, FILES, folder)
        save_positioning(self, folder)
        return Path(folder)


def read_positioning(folder: str | Path) -> Positioning:
    """A positioning folder (``position``'s output, ``run``'s position stages), checked."""
    folder = Path(folder)
    if not folder.is_dir():
        raise InputError(f"{folder}: no such positioning folder")
    for name in ("trajectories.npz", "positioning.json"):
        if not (folder / name).is_file():
            raise InputError(f"{folder}: missing {name} (not a positioning folder?)")
    report = read_json(folder / "positioning.json", _REPORT_KEYS)
    arrays = read_npz(folder / "trajectories.npz", TRAJECTORY_KEYS)
    return check_positioning(report, arrays, folder)


def save_positioning(pos: Positioning, folder: str | Path) -> None:
    """Write ``pos`` as a positioning folder (atomically): ``trajectories.npz`` holds its
    arrays, ``positioning.json`` its report."""

    with atomic_dir(folder) as tmp:
        np.savez_compressed(tmp / "trajectories.npz", **pos.arrays)
        text = json.dumps(pos.report, indent=2, allow_nan=False)
        (tmp / "positioning.json").write_text(text + "\n")


def check_positioning(report: dict, arrays: dict, folder: Path | None) -> Positioning:
    """Check a positioning's report and arrays against each other (``folder``: where they were
    read from, None for one in memory)."""
    from echidna_sim.collide.shapes import SpineParts

    base = folder if folder is not None else Path("(positioning in memory)")
    jpath = base / "positioning.json"
    check_json(report, jpath, _REPORT_KEYS)
    missing = [k for k in TRAJECTORY_KEYS if k not in arrays]
    if missing:
        fail(base / "trajectories.npz", f"missing array(s) {', '.join(missing)}")
    if not isinstance(report["spine_geometry"], dict):
        fail(jpath, "spine_geometry must be a table (not a positioning?)")
    try:
        SpineParts.from_shape(report["spine_geometry"])
        length = float(report["spine_geometry"]["length_mm"])
    except (KeyError, TypeError, ValueError):
        fail(jpath, "malformed spine_geometry")
    number(jpath, report, "spine_geometry", "length_mm", positive=True)
    params = report["parameters"]
    if not isinstance(params, dict):
        fail(jpath, "parameters must be a table")
    p = params.get("pass")
    if isinstance(p, bool) or not isinstance(p, int) or p < 1:
        fail(jpath, f"parameters.pass must be a positive integer, got {p!r}")
    if params.get("backend") not in ("mujoco", "fast"):
        fail(jpath, f"parameters.backend must be mujoco or fast, got {params.get('backend')!r}")
    number(jpath, report, "parameters", "golf", "tolerance_um", positive=True)
    totals = report["totals"]
    for key in ("allocated", "within_tolerance", "iterations_max"):
        integer(jpath, report, "totals", key)
    number(jpath, report, "totals", "instrument_seconds")
    if not isinstance(totals.get("final_error_um"), dict):
        fail(jpath, "totals.final_error_um must be a table")
    number(jpath, report, "totals", "final_error_um", "median", optional=True)
    spines = report["spines"]
    if not isinstance(spines, list) or not all(isinstance(x, dict) for x in spines):
        fail(jpath, "spines must be a list of tables")
    where = base / "trajectories.npz"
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
            fail(where, f"{key} has shape {arrays[key].shape}, expected {shape}")
    for key in ("t", "tip_xyz_mm", "pivot_xyz_mm", "target_xy_mm", "iteration_end_s"):
        if not np.issubdtype(arrays[key].dtype, np.floating):
            fail(where, f"{key} must hold floating-point numbers, has {arrays[key].dtype}")
    if not np.issubdtype(arrays["spine"].dtype, np.integer):
        fail(where, f"spine must hold integers, has {arrays['spine'].dtype}")
    if arrays["iteration_end_s"].ndim != 1 or not np.isfinite(arrays["iteration_end_s"]).all():
        fail(where, "iteration_end_s must be a finite 1-D array")
    for key in ("t", "tip_xyz_mm", "pivot_xyz_mm"):
        if not np.isfinite(arrays[key]).all():
            fail(where, f"{key} holds NaN or infinite values")
    if len(t) == 0 or n == 0:
        fail(where, "no samples or no spines")
    if len(t) > 1 and np.any(np.diff(t) < 0):
        fail(where, "t is not non-decreasing")
    if np.ptp(pivot[:, 2]) > 1e-9:
        fail(where, "pivot_xyz_mm: the pivots must share one height (a flat focal plane)")
    if np.unique(arrays["spine"]).size != n or arrays["spine"].min() < 0:
        fail(where, "spine must list distinct non-negative spine ids")
    arm = tip - pivot[None]
    if np.abs(np.linalg.norm(arm, axis=2) / length - 1).max() > LENGTH_TOLERANCE or np.any(
        arm[..., 2] <= 0
    ):
        fail(where, f"tip_xyz_mm: tips must lie at the spine length ({length:g} mm) above "
                     "their pivots")  # fmt: skip
    if len(spines) != n:
        fail(jpath, f"spines lists {len(spines)} spines, trajectories.npz has {n}")
    ids = [s.get("spine") for s in spines]
    if any(isinstance(i, bool) or not isinstance(i, int) for i in ids) or np.any(
        np.asarray(ids, dtype=np.int64) != arrays["spine"]
    ):
        fail(jpath, "spines: the spine ids differ from trajectories.npz")
    role = np.array([s.get("role") for s in spines], dtype=object)
    if not np.all(np.isin(role, ROLES)):
        fail(jpath, f"spines: a role is not one of {', '.join(ROLES)}")
    target = arrays["target_xy_mm"]
    allocated = role == "allocated"
    if not np.isfinite(target[allocated]).all() or not np.isnan(target[~allocated]).all():
        fail(where, "target_xy_mm must be finite for allocated spines and NaN for the others")
    for k in np.flatnonzero(allocated):
        tid = spines[k].get("targetid")
        if isinstance(tid, bool) or not isinstance(tid, int):
            fail(jpath, f"spines: allocated spine {ids[k]} has no integer targetid")
    n_iter = len(arrays["iteration_end_s"])
    for key, rows in (("requested_xy_mm", n_iter), ("measured_xy_mm", n_iter + 1),
                      ("true_xy_mm", n_iter + 1)):  # fmt: skip
        v = arrays.get(key)
        if v is None:
            continue
        if v.shape != (rows, n, 2) or not np.issubdtype(v.dtype, np.floating):
            fail(where, f"{key} has shape {v.shape}, expected {(rows, n, 2)} floats")
        if np.isinf(v).any():  # NaN: no request or no measurement in that iteration
            fail(where, f"{key} holds infinite values")
    if "role" in arrays and not np.array_equal(arrays["role"].astype(str), role.astype(str)):
        fail(where, "role differs from positioning.json's spines")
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
        fail(jpath, f"parameters.pass {p} is beyond the {alloc.n_passes} passes of allocation "
                     f"{folder}")  # fmt: skip
    bad = (pos.spine < 0) | (pos.spine >= alloc.n_spines)
    if bad.any():
        fail(jpath, f"spines {pos.spine[bad][:5].tolist()} are not spines of allocation "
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
