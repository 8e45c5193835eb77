"""A losses folder (``losses``' output, ``run``'s losses stage): losses.json, losses.fits and
losses_summary.ecsv, row for row against its allocation."""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from allocator.outputs import atomic_dir
from echidna_sim.artifacts._io import (
    Column,
    fail,
    integer,
    read_json,
    read_table,
)
from echidna_sim.artifacts.allocation import AllocationFolder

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
        fail(jpath, "summary.overall must be a table")
    n = integer(jpath, rep, "summary", "overall", "fibres")
    fpath = folder / "losses.fits"
    table = read_table(fpath, LOSS_COLUMNS, rows=n)
    if n:
        for key in ("mean_sn_loss", "mean_speed_loss", "tilt_rms", "tilt_deg_mean"):
            v = overall.get(key)
            if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
                fail(jpath, f"summary.overall.{key} must be a finite number, got {v!r}")
        mean = float(np.mean(np.asarray(table["SN_LOSS"])))
        if abs(mean - overall["mean_sn_loss"]) > 1e-9 * max(1.0, abs(mean)):
            fail(fpath, "column SN_LOSS: its mean differs from losses.json")
    summary = read_table(folder / "losses_summary.ecsv",
                         (Column("GROUP", "str"), Column("KIND", "str"),
                          Column("FIBRES", "number", 0)))  # fmt: skip
    if allocation is not None:
        a = allocation.allocation
        if n != len(a):
            fail(fpath, f"{n} rows, the allocation has {len(a)} fibres")
        for col in ("PASS", "SPINE", "TARGETID"):
            if np.any(np.asarray(table[col]) != np.asarray(a[col])):
                fail(fpath, f"column {col}: differs from the allocation's fibres")
    return LossesFolder(folder, rep, table, summary)


def save_losses(report: dict, table, summary, folder: str | Path) -> None:
    """Write a losses folder (atomically): ``losses.fits`` (``table``: one row per allocated
    fibre), ``losses_summary.ecsv`` (``summary``: by class and spine type) and ``losses.json``
    (``report``)."""
    with atomic_dir(folder) as tmp:
        table.write(tmp / "losses.fits", format="fits")
        summary.write(tmp / "losses_summary.ecsv", format="ascii.ecsv", overwrite=True)
        text = json.dumps(report, indent=2, allow_nan=False, default=_json)
        (tmp / "losses.json").write_text(text + "\n")


def _json(x):
    if isinstance(x, np.generic):
        return x.item()
    raise TypeError(f"not JSON serialisable: {type(x)}")
