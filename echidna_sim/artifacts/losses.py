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
    check_json,
    check_table,
    copy_folder,
    fail,
    integer,
    load_table,
    read_json,
)
from echidna_sim.artifacts.allocation import AllocationFolder

# every column of losses.fits and of losses_summary.ecsv (their one declaration, units too)
LOSS_COLUMNS = (
    Column("PASS", "int", 1), Column("SPINE", "int", 0), Column("SPINE_TYPE", "str"),
    Column("TARGETID", "int"), Column("CLASS", "str"), Column("TILT", "float", 0.0),
    Column("TILT_DEG", "float", 0.0, 90.0, unit="deg"), Column("FOCUS_UM", "float", unit="um"),
    Column("DEFOCUS_UM", "float", unit="um"), Column("OFFSET_UM", "float", 0.0, unit="um"),
    Column("FRD_THROUGHPUT", "float", 0.0, 1.0), Column("DEFOCUS_THROUGHPUT", "float", 0.0, 1.0),
    Column("RELATIVE_THROUGHPUT", "float", 0.0, 1.0 + 1e-9), Column("SN_LOSS", "float", -1e-9, 1),
    Column("SPEED_LOSS", "float", -1e-9, 1.0), Column("SOURCE", "str"),
)  # fmt: skip
SUMMARY_COLUMNS = (
    Column("GROUP", "str"), Column("KIND", "str"), Column("FIBRES", "number", 0),
    *(Column(name, "float", nan_ok=True) for name in ("TILT_MEAN", "TILT_RMS", "TILT_MEDIAN")),
    Column("TILT_DEG_RMS", "float", nan_ok=True, unit="deg"),
    Column("RMS_DEFOCUS_UM", "float", nan_ok=True, unit="um"),
    *(Column(name, "float", nan_ok=True) for name in (
        "MEAN_FRD_THROUGHPUT", "MEAN_DEFOCUS_THROUGHPUT", "MEAN_SN_LOSS", "MEAN_SPEED_LOSS",
        "SN_LOSS_AT_RMS_TILT", "CUBIC_CHI2_PER_DOF", "CUBIC_K_FIT")),
)  # fmt: skip
FILES = ("losses.json", "losses.fits", "losses_summary.ecsv")


@dataclass
class LossesFolder:
    """Tilt losses, read from their folder or made in memory (``optics.losses.losses_of``):
    ``report`` (losses.json, also ``summary``), ``table`` (losses.fits: one row per allocated
    fibre) and ``summary_table`` (losses_summary.ecsv)."""

    folder: Path | None
    report: dict
    table: object
    summary_table: object

    @property
    def summary(self) -> dict:
        return self.report

    def tables(self) -> dict:
        """Copies of its tables by file name."""
        return {"losses.fits": self.table.copy(),
                "losses_summary.ecsv": self.summary_table.copy()}  # fmt: skip

    def save(self, folder: str | Path) -> Path:
        """Write the losses folder atomically, as ``losses`` writes it (a folder read from
        disk: a copy of its files)."""
        if self.folder is not None:
            return copy_folder(self.folder, FILES, folder)
        save_losses(self.report, self.table, self.summary_table, folder)
        return Path(folder)


def read_losses(folder: str | Path, allocation: AllocationFolder | None = None) -> LossesFolder:
    """A losses folder: its per-fibre table against ``losses.json`` and, when given, against the
    allocation's fibres (same pass, spine and target, row for row)."""
    folder = Path(folder)
    rep = read_json(folder / "losses.json", ("summary", "parameters", "reference"))
    table = load_table(folder / "losses.fits")
    return check_losses(rep, table, load_table(folder / "losses_summary.ecsv"), folder,
                        allocation)  # fmt: skip


def check_losses(rep: dict, table, summary, folder: Path | None,
                 allocation: AllocationFolder | None = None) -> LossesFolder:  # fmt: skip
    """Check losses' report and tables against each other (``folder``: where they were read
    from, None for those in memory) and, when given, against the allocation's fibres."""
    base = folder if folder is not None else Path("(losses in memory)")
    jpath = base / "losses.json"
    check_json(rep, jpath, ("summary", "parameters", "reference"))
    overall = rep["summary"].get("overall") if isinstance(rep["summary"], dict) else None
    if not isinstance(overall, dict):
        fail(jpath, "summary.overall must be a table")
    n = integer(jpath, rep, "summary", "overall", "fibres")
    fpath = base / "losses.fits"
    table = check_table(table, LOSS_COLUMNS, fpath, rows=n)
    if n:
        for key in ("mean_sn_loss", "mean_speed_loss", "tilt_rms", "tilt_deg_mean"):
            v = overall.get(key)
            if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
                fail(jpath, f"summary.overall.{key} must be a finite number, got {v!r}")
        mean = float(np.mean(np.asarray(table["SN_LOSS"])))
        if abs(mean - overall["mean_sn_loss"]) > 1e-9 * max(1.0, abs(mean)):
            fail(fpath, "column SN_LOSS: its mean differs from losses.json")
    summary = check_table(summary, SUMMARY_COLUMNS, base / "losses_summary.ecsv")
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
