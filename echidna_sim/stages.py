"""Resumable stages: a stage is skipped when its outputs exist and its inputs and parameters hash
the same (``stage.json`` lists the outputs; a missing one re-runs the stage).

Each stage writes one folder ``OUT/<name>/`` (atomically: the stage's writer builds it aside and
renames it into place) and then ``OUT/<name>/stage.json``, its record: the hash, the parameters,
the hashes of the stages it read, the code's version and its run time.  The record is written
last, by rename, so a stage interrupted at any point (Ctrl-C, a crash, a killed worker) leaves
either its finished outputs with their record, or no record at all, and is then simply run
again.  Downstream stages hash their inputs' hashes, so changing a stage's parameters re-runs it
and everything after it.
"""

from __future__ import annotations

import functools
import hashlib
import json
import os
import time
from collections.abc import Callable
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path

from allocator.errors import InputError

__all__ = ["StageRecord", "StageRunner", "digest", "file_digest", "write_text_atomic"]

RECORD = "stage.json"


@functools.cache
def _version() -> str:
    """The package version and a digest of its source (both packages, the positioner presets and
    the ``models/`` folder), so that a stage made by other code or data is never taken for up to
    date."""
    try:
        version = metadata.version("echidna-sim")
    except metadata.PackageNotFoundError:  # running from a source tree
        version = "source"
    h = hashlib.sha256()
    root = Path(__file__).resolve().parent.parent
    trees = [(root, "allocator", "*.py"), (root, "echidna_sim", "*.py")]
    trees.append((root, "allocator", "*.toml"))  # the positioner presets
    try:
        from .spine_model import models_dir

        models = models_dir()
    except InputError:  # no models folder: the stages that need it will say so
        models = None
    if models is not None:
        trees += [(models.parent, models.name, "*")]  # spine and optics presets, fast-model fits
    for base, top, pattern in trees:
        for path in sorted((base / top).rglob(pattern)):
            rel = path.relative_to(base).parts
            if rel[1:2] == ("run",) or "__pycache__" in rel or not path.is_file():
                continue  # run configurations are the stages' parameters, hashed already
            h.update("/".join(rel).encode())
            h.update(path.read_bytes())
    return f"{version}+{h.hexdigest()[:16]}"


def digest(obj) -> str:
    """SHA-256 of the canonical JSON of ``obj``."""
    text = json.dumps(obj, sort_keys=True, separators=(",", ":"), default=str)
    return hashlib.sha256(text.encode()).hexdigest()


def file_digest(path: str | Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def write_text_atomic(path: Path, text: str) -> None:
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    try:
        tmp.write_text(text)
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


@dataclass
class StageRecord:
    name: str
    hash: str
    folder: Path
    skipped: bool
    seconds: float


class StageRunner:
    """Runs named stages under ``out``; ``on_done(record)`` is called after each."""

    def __init__(self, out: Path, on_done: Callable[[StageRecord], None] | None = None):
        self.out = Path(out)
        self.on_done = on_done
        self.records: dict[str, StageRecord] = {}

    def run(
        self, name: str, parameters: dict, inputs: dict[str, str], write: Callable[[Path], None]
    ) -> StageRecord:
        """``write(folder)`` must create ``folder`` with the stage's outputs (atomically)."""
        folder = self.out / name
        h = digest(
            {"stage": name, "parameters": parameters, "inputs": inputs, "version": _version()}
        )
        rec_path = folder / RECORD
        if rec_path.is_file():
            try:
                old = json.loads(rec_path.read_text())
            except (OSError, json.JSONDecodeError):
                old = {}
            outputs = old.get("outputs") or []
            intact = bool(outputs) and all((folder / f).is_file() for f in outputs)
            if old.get("hash") == h and intact:
                rec = StageRecord(name, h, folder, True, float(old.get("seconds", 0.0)))
                return self._done(rec)
            rec_path.unlink()
        t0 = time.perf_counter()
        write(folder)
        seconds = time.perf_counter() - t0
        outputs = sorted(p.name for p in folder.iterdir() if p.is_file() and p.name != RECORD)
        record = {
            "stage": name,
            "hash": h,
            "outputs": outputs,
            "parameters": parameters,
            "inputs": inputs,
            "seconds": seconds,
            "version": _version(),
        }
        write_text_atomic(rec_path, json.dumps(record, indent=2, default=str) + "\n")
        return self._done(StageRecord(name, h, folder, False, seconds))

    def _done(self, rec: StageRecord) -> StageRecord:
        self.records[rec.name] = rec
        if self.on_done is not None:
            self.on_done(rec)
        return rec
