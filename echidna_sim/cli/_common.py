"""What the command groups share: the parser that raises instead of exiting, the output-folder
check, and one-line messages."""

from __future__ import annotations

import argparse
import fcntl
from pathlib import Path

from allocator import InputError
from allocator.params import ParameterError, add_options
from allocator.resources import MemoryLimit
from echidna_sim.pipeline.run_folder import LOCK, SWEEP_LOCK

__all__ = ["Parser", "check_out_dir", "add_memory_option", "check_memory_limit", "one_line"]


class Parser(argparse.ArgumentParser):
    """An argparse parser whose errors are ``InputError`` (one line, exit code 2)."""

    def error(self, message):
        raise InputError(message)


def check_out_dir(path: str, marker: str = "summary.json") -> Path:
    """An output folder that may be (re)written: new, empty, or holding an earlier run (a folder
    with the ``marker`` file that run writes)."""
    out = Path(path).resolve()
    if out == out.parent or not out.name:
        raise InputError(f"--out {path}: give a folder of its own, not a root")
    if out.exists():
        if not out.is_dir():
            raise InputError(f"--out {path} exists and is not a folder")
        locks = {LOCK: "run", SWEEP_LOCK: "sweep"}  # a lock file alone is an empty folder,
        for name in locks.keys() & {p.name for p in out.iterdir()}:  # unless it is held
            with open(out / name, "a") as fh:
                try:
                    fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
                except BlockingIOError:
                    raise InputError(
                        f"--out {path}: folder in use by another {locks[name]}"
                    ) from None
                fcntl.flock(fh, fcntl.LOCK_UN)
        if any(p.name not in locks for p in out.iterdir()) and not (out / marker).is_file():
            raise InputError(
                f"--out {path} is a non-empty folder that holds no earlier run; "
                "refusing to replace it"
            )
    return out


def one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split())


def add_memory_option(parser) -> None:
    """``--max-memory-gb``, defined once (``allocator.resources.MemoryLimit``)."""
    add_options(parser, MemoryLimit)


def check_memory_limit(value: float | None) -> float | None:
    try:
        return MemoryLimit(value).max_memory_gb
    except ParameterError as exc:
        raise InputError(exc.named("--max-memory-gb")) from None
