"""Owning a ``run`` output folder safely: an exclusive lock taken before anything is decided.

    with RunFolder(path) as out:
        run_pipeline(cfg, out, ...)

On entry: the path is checked (not a root, not a file), the folder made if it does not exist
(remembering that this run made it), ``OUT/.run.lock`` locked exclusively (``flock``; a second
``run`` into the folder exits with "folder in use"), and only then is the folder judged: empty, or
an earlier run's (``run.json``), else refused.  On a failure: a folder this run made and in which
no stage finished is removed; a finished stage is never removed.  The lock goes with the process,
so a killed run leaves nothing that blocks the next.
"""

from __future__ import annotations

import fcntl
import json
import os
import shutil
from pathlib import Path

from allocator.errors import InputError
from echidna_sim.artifacts import read_run_record
from echidna_sim.pipeline.stages import RECORD, STAGES

__all__ = ["RunFolder", "LOCK", "SWEEP_LOCK", "MARKER"]

LOCK = ".run.lock"
SWEEP_LOCK = ".sweep.lock"  # ``sweep``'s, held for a whole study
MARKER = "run.json"


def _holds_a_run(out: Path) -> bool:
    """An earlier run's folder: a valid ``run.json``, or (``run.json`` damaged) a stage folder
    with its own record."""

    try:
        read_run_record(out)
        return True
    except InputError:
        if not (out / MARKER).exists():
            return False
    for name in STAGES:
        try:
            rec = json.loads((out / name / RECORD).read_text())
        except (OSError, ValueError, UnicodeDecodeError):
            continue
        if isinstance(rec, dict) and rec.get("stage") == name:
            return True
    return False


class RunFolder:
    def __init__(self, path: str | Path, flag: str = "--out"):
        self.given = str(path)
        self.flag = flag
        self.path = Path(path).resolve()
        self.created = False
        self._lock = None

    def __enter__(self) -> Path:
        out, given = self.path, self.given
        if out == out.parent or not out.name:
            raise InputError(f"{self.flag} {given}: give a folder of its own, not a root")
        if out.exists() and not out.is_dir():
            raise InputError(f"{self.flag} {given} exists and is not a folder")
        try:
            out.mkdir(parents=True)
            self.created = True
        except FileExistsError:
            pass
        self._lock_made = not (out / LOCK).exists()
        try:
            self._lock = open(out / LOCK, "a")
            fcntl.flock(self._lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            self._unlock()  # the other run owns the folder, even one we just made
            raise InputError(
                f"{self.flag} {given}: folder in use by another run (its lock {LOCK} is held)"
            ) from None
        except OSError as exc:
            self._unlock()
            raise InputError(f"{self.flag} {given}: cannot lock the folder ({exc})") from None
        entries = [p for p in out.iterdir() if p.name != LOCK]
        if entries and not _holds_a_run(out):
            self._unlock()
            if self._lock_made:  # bad input leaves the user's folder as it was
                (out / LOCK).unlink(missing_ok=True)
            raise InputError(
                f"{self.flag} {given} is a non-empty folder that holds no earlier run; "
                "refusing to replace it"
            )
        return out

    def finished_stages(self) -> list[str]:
        """The stages with a record in the folder (those a failure must keep)."""
        if not self.path.is_dir():
            return []
        return sorted(p.name for p in self.path.iterdir() if (p / RECORD).is_file())

    def _unlock(self) -> None:
        if self._lock is not None:
            try:
                fcntl.flock(self._lock, fcntl.LOCK_UN)
            finally:
                self._lock.close()
                self._lock = None

    def __exit__(self, exc_type, exc, tb):
        try:
            if exc_type is not None and self.created and not self.finished_stages():
                # a new folder, nothing finished: moved aside first, so that a run starting now
                # makes a fresh folder rather than locking one that is being deleted
                aside = self.path.with_name(f".{self.path.name}.removed-{os.getpid()}")
                try:
                    self.path.rename(aside)
                except OSError:
                    aside = self.path
                shutil.rmtree(aside, ignore_errors=True)
        finally:
            self._unlock()
        return False
