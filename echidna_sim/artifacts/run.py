"""A run folder's own files: the report and the run record."""

from __future__ import annotations

from pathlib import Path

from echidna_sim.artifacts._io import (
    fail,
    read_json,
)


def read_report(folder: str | Path) -> str:
    """``report.html`` of a report stage: one complete HTML document."""
    path = Path(folder) / "report.html"
    if not path.is_file():
        fail(path, "missing")
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as exc:
        fail(path, f"unreadable ({exc})".splitlines()[0])
    if not text.startswith("<!DOCTYPE html>") or not text.rstrip().endswith("</html>"):
        fail(path, "not a complete HTML report")
    return text


def read_run_record(out: str | Path) -> dict:
    """``run.json``: the configuration as run and its planned stages."""
    path = Path(out) / "run.json"
    rec = read_json(path, ("config", "stages"))
    if not isinstance(rec["config"], dict) or not isinstance(rec["stages"], list):
        fail(path, "config must be a table and stages a list")
    return rec
