"""Resumable stages whose outputs are verified before they are trusted.

Each stage writes one folder ``OUT/<name>/`` with ``stage.json``, its record: the key (a SHA-256
over the stage's parameters, the digests of the upstream outputs it read and the code's
version), and for every output file its size and SHA-256.  A stage is skipped only when its key
matches, every output has the recorded size and digest, and the stage's own reader
(``artifacts``) accepts the content; anything else is rebuilt, with one line saying why.

A stage is built aside, in ``OUT/.<name>.new-<pid>/``, its outputs read back by the reader, its
record written there, and only then swapped into place (the old folder renamed away and
removed).  So a stage record is never replaced before its new outputs are complete, a failure
or an interrupt at any moment leaves the finished stage as it was (or, in the instant between the
two renames, the complete new stage beside it, which the next start moves into place), and a
later failure never removes a finished stage.  A stage that resumes work of its own inside the
stage may keep it in ``OUT/<name>/.partial/`` (``PARTIAL``), which the sweep of stale
temporaries leaves alone and a completed swap removes.

The key holds the digests of the upstream stages' outputs, not only their parameters: a rebuilt
upstream stage whose outputs differ rebuilds everything that read it.
"""

from __future__ import annotations

import functools
import hashlib
import json
import os
import re
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from importlib import metadata
from pathlib import Path

from allocator.errors import InputError
from allocator.outputs import remove_path
from echidna_sim.data import designs_dir, models_dir
from echidna_sim.errors import SimulationError

__all__ = [
    "STAGES",
    "StageRecord",
    "StageRunner",
    "digest",
    "file_digest",
    "write_text_atomic",
    "sweep_temporaries",
    "PARTIAL",
]

RECORD = "stage.json"
# the stages of ``run``, in order (``run.py`` says what each does)
STAGES = (
    "allocation",
    "position-patch",
    "position-field",
    "check-patch",
    "check-field",
    "losses",
    "report",
)
PARTIAL = ".partial"
_TEMP = re.compile(r"^\.(?P<name>.+?)\.(?P<kind>new|old|tmp)-(?P<pid>\d+)")


@functools.cache
def _version() -> str:
    """The package version and a digest of its source (both packages, the designs and the
    ``models/`` folder), so that a stage made by other code or data is never taken for up to
    date."""
    try:
        version = metadata.version("echidna-sim")
    except metadata.PackageNotFoundError:  # running from a source tree
        version = "source"
    from importlib import resources

    h = hashlib.sha256()
    trees = [("allocator", Path(str(resources.files("allocator"))), "*.py"),
             ("echidna_sim", Path(str(resources.files("echidna_sim"))), "*.py"),
             ("designs", designs_dir(), "*.toml")]  # fmt: skip
    try:
        trees.append(("models", models_dir(), "*"))  # spine MJCF, fast-model fits
    except InputError:  # no models folder: the stages that need it will say so
        pass
    for top, base, pattern in trees:
        for path in sorted(base.rglob(pattern)):
            rel = path.relative_to(base).parts
            if rel[:1] == ("run",) or "__pycache__" in rel or not path.is_file():
                continue  # run configurations are the stages' parameters, hashed already
            h.update("/".join((top,) + rel).encode())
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


def _outputs(folder: Path) -> dict[str, dict]:
    return {
        p.name: {"bytes": p.stat().st_size, "sha256": file_digest(p)}
        for p in sorted(folder.iterdir())
        if p.is_file() and p.name != RECORD
    }


def sweep_temporaries(out: Path, names: list[str], log=None) -> None:
    """Remove the stale temporaries of earlier runs in ``out`` (the caller holds its lock): the
    ``.<name>.new-PID`` / ``.old-PID`` / ``.tmp-PID`` entries of the stages, ``run.json`` and
    ``report.html``, and the writers' own ``..<name>...`` folders.  A swap that was interrupted
    (no ``<name>`` folder) is completed instead: the complete new stage (a record in
    ``.<name>.new-PID``) is moved into place, else the old one (``.<name>.old-PID``) is kept.
    ``<stage>/.partial/`` folders are kept."""
    own = set(names) | {"run.json", "report.html"}
    entries = []
    for entry in sorted(out.iterdir()):
        m = _TEMP.match(entry.name)
        if m is not None and m.group("name").lstrip(".").split(".new-")[0] in own:
            entries.append((entry, m.group("name").lstrip(".").split(".new-")[0], m.group("kind")))
    # an interrupted swap: the complete new stage goes in, else the old one comes back
    for wanted in ("new", "old"):
        for entry, base, kind in entries:
            final = out / base
            if (
                kind == wanted
                and not entry.name.startswith("..")
                and base in names
                and entry.exists()
                and not (final.exists() or final.is_symlink())
                and (entry / RECORD).is_file()
            ):
                entry.rename(final)
                if log is not None:
                    state = "completed by" if kind == "new" else "kept from before"
                    log(f"stage {base}: {state} an interrupted run, moved into place")
    for entry, _, _ in entries:
        if entry.exists() or entry.is_symlink():
            remove_path(entry)


@dataclass
class StageRecord:
    name: str
    hash: str
    folder: Path
    skipped: bool
    seconds: float
    outputs_digest: str = ""
    artifact: object = None  # what the stage's reader returned


@dataclass
class StageRunner:
    """Runs named stages under ``out``; ``on_done(record)`` is called after each and ``log``
    receives the one-line reasons for rebuilding."""

    out: Path
    on_done: Callable[[StageRecord], None] | None = None
    log: Callable[[str], None] | None = None
    records: dict[str, StageRecord] = field(default_factory=dict)
    _checked: dict = field(default_factory=dict, repr=False)

    def _verify(self, folder: Path, h: str, read: Callable[[Path], object]):
        """(artifact, None) when the stage at ``folder`` is up to date and verifies, else
        (None, reason) -- reason None when there is simply nothing (or another key) there."""
        rec_path = folder / RECORD
        if not rec_path.is_file():
            exists = folder.exists() or folder.is_symlink()
            return None, (f"{RECORD} is missing" if exists else None)
        try:
            old = json.loads(rec_path.read_text())
        except (OSError, ValueError, UnicodeDecodeError):
            return None, f"{RECORD} is unreadable"
        if not isinstance(old, dict) or old.get("hash") != h:
            return None, None
        outputs = old.get("outputs")
        if not isinstance(outputs, dict) or not outputs:
            return None, f"{RECORD} lists no output digests"
        seconds = old.get("seconds")
        if isinstance(seconds, bool) or not isinstance(seconds, int | float):
            return None, f"{RECORD} has no run time"
        present = {p.name for p in folder.iterdir() if p.is_file() and p.name != RECORD
                   and not p.name.startswith(".")}  # fmt: skip
        if present - set(outputs):
            return None, f"{sorted(present - set(outputs))[0]} is not in {RECORD}"
        for fname, want in outputs.items():
            path = folder / fname
            if not path.is_file():
                return None, f"{fname} is missing"
            if not isinstance(want, dict) or path.stat().st_size != want.get("bytes"):
                return None, f"{fname} does not verify (size differs from its record)"
            if file_digest(path) != want.get("sha256"):
                return None, f"{fname} does not verify (SHA-256 differs from its record)"
        try:
            artifact = read(folder)
        except InputError as exc:
            return None, f"its outputs do not verify ({exc})"
        return artifact, None

    @staticmethod
    def key(name: str, parameters: dict, inputs: dict[str, str]) -> str:
        return digest(
            {"stage": name, "parameters": parameters, "inputs": inputs, "version": _version()}
        )

    def up_to_date(self, name, parameters, inputs, read) -> bool:
        """Whether the stage would be skipped (its verification is kept for ``run``)."""
        h = self.key(name, parameters, inputs)
        result = self._verify(Path(self.out) / name, h, read)
        self._checked[name] = (h, result)
        return result[0] is not None

    def run(
        self,
        name: str,
        parameters: dict,
        inputs: dict[str, str],
        write: Callable[[Path], None],
        read: Callable[[Path], object],
    ) -> StageRecord:
        """``write(folder)`` creates ``folder`` with the stage's outputs; ``read(folder)`` is the
        stage's validating reader (``artifacts``), which must accept them."""
        out = Path(self.out)
        folder = out / name
        h = self.key(name, parameters, inputs)
        checked = self._checked.pop(name, None)
        if checked is not None and checked[0] == h:
            artifact, reason = checked[1]
        else:
            artifact, reason = self._verify(folder, h, read)
        if artifact is not None:
            old = json.loads((folder / RECORD).read_text())
            rec = StageRecord(name, h, folder, True, float(old.get("seconds", 0.0)),
                              digest(old["outputs"]), artifact)  # fmt: skip
            return self._done(rec)
        if reason is not None and self.log is not None:
            self.log(f"stage {name}: {reason}; rebuilding")
        new = out / f".{name}.new-{os.getpid()}"
        remove_path(new)
        t0 = time.perf_counter()
        swapping = False
        try:
            write(new)
            seconds = time.perf_counter() - t0
            outputs = _outputs(new)
            try:  # a writer's bug is caught here, before anything is replaced
                artifact = read(new)
            except InputError as exc:
                text = str(exc).replace(str(new), f"{name} (as written)")
                raise SimulationError(
                    f"stage {name} wrote outputs that do not verify: {text}"
                ) from None
            record = {
                "stage": name,
                "hash": h,
                "outputs": outputs,
                "parameters": parameters,
                "inputs": inputs,
                "seconds": seconds,
                "version": _version(),
            }
            write_text_atomic(new / RECORD, json.dumps(record, indent=2, default=str) + "\n")
            swapping = True
            self._swap(new, folder)
        finally:
            if not swapping or folder.exists():  # mid-swap: the next start completes it
                remove_path(new)
        rec = StageRecord(name, h, folder, False, seconds, digest(outputs), artifact)
        return self._done(rec)

    @staticmethod
    def _swap(new: Path, folder: Path) -> None:
        partial = folder / PARTIAL
        if folder.is_symlink() or folder.exists():
            old = folder.with_name(f".{folder.name}.old-{os.getpid()}")
            remove_path(old)
            folder.rename(old)
            new.rename(folder)
            remove_path(old)  # a symlinked stage: the link goes, what it pointed to stays
        else:
            new.rename(folder)
        remove_path(partial)  # the stage is complete: its partial results are spent

    def _done(self, rec: StageRecord) -> StageRecord:
        self.records[rec.name] = rec
        if self.on_done is not None:
            self.on_done(rec)
        return rec
