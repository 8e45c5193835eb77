"""The files of an allocation run, written atomically (their tables and column schemas:
``allocator.tables``).

Everything goes to a temporary folder beside DIR that is renamed to DIR at the end, so a failure
leaves no half-written output.
"""

from __future__ import annotations

import json
import os
import platform
import re
import shutil
import tempfile
from importlib import metadata
from pathlib import Path

import numpy as np

from .pipeline import AllocationRun
from .tables import (
    FORMAT_VERSION,
    SCHEMAS,
    Col,
    allocation_tables,
    design_cards,
    header_cards,
    package_version,
    unit_of,
)

__all__ = [
    "write_allocation",
    "summary_dict",
    "SCHEMAS",
    "Col",
    "FORMAT_VERSION",
    "unit_of",
    "atomic_dir",
    "design_cards",
    "header_cards",
    "package_version",
    "allocation_tables",
    "summary_json",
    "remove_path",
    "package_versions",
]


def package_versions() -> dict:
    out = {"python": platform.python_version()}
    for name in ("echidna-sim", "numpy", "scipy", "numba", "astropy"):
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = "not installed"
    return out


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # another user's process
        return True
    return True


def remove_path(path: Path) -> None:
    """Remove a file, a folder, or a symbolic link (never what the link points to)."""
    if path.is_symlink() or path.is_file():
        path.unlink(missing_ok=True)
    elif path.is_dir():
        shutil.rmtree(path, ignore_errors=True)


class atomic_dir:
    """Context manager: yields a temporary folder ``.NAME.tmp-PID-XXXX`` beside ``final`` that
    replaces ``final`` on success.  Temporaries of the same name left by dead processes (a killed
    run) are removed on entry; a ``final`` that is a symbolic link is replaced by the new folder,
    and what the link pointed to is left alone."""

    def __init__(self, final: str | Path):
        self.final = Path(final)

    def _sweep(self) -> None:
        pattern = re.compile(rf"^\.{re.escape(self.final.name)}\.(tmp|old)-(\d+)")
        for entry in self.final.parent.iterdir():
            m = pattern.match(entry.name)
            if m and int(m.group(2)) != os.getpid() and not _pid_alive(int(m.group(2))):
                remove_path(entry)

    def __enter__(self) -> Path:
        self.final.parent.mkdir(parents=True, exist_ok=True)
        self._sweep()
        prefix = f".{self.final.name}.tmp-{os.getpid()}-"
        self.tmp = Path(tempfile.mkdtemp(prefix=prefix, dir=self.final.parent))
        return self.tmp

    def __exit__(self, exc_type, exc, tb):
        if exc_type is not None:
            shutil.rmtree(self.tmp, ignore_errors=True)
            return False
        if self.final.is_symlink() or self.final.exists():
            old = self.final.with_name(f".{self.final.name}.old-{os.getpid()}")
            remove_path(old)
            self.final.rename(old)
            self.tmp.rename(self.final)
            remove_path(old)
        else:
            self.tmp.rename(self.final)
        return False


def summary_dict(run: AllocationRun, extra: dict | None = None) -> dict:
    """``summary.json``'s content; ``extra``: further top-level sections (for example the
    ``light`` of ``echidna_sim``, which this package does not import), none replacing one of
    the run's own."""
    cfg, pos, conf = run.config, run.positioner, run.conflicts
    r = run.result
    summary = {
        "command": "allocate",
        "format_version": FORMAT_VERSION,
        "parameters": {
            "geometry": cfg.geometry,
            "catalog": cfg.catalog,
            "field_deg": run.homes.field_mm / (3600.0 * pos.plate_scale_mm_per_arcsec),
            "passes": run.homes.n_passes,
            "seed": cfg.seed,
            "trials_per_sp": cfg.anneal.trials,
            "moves": cfg.anneal.moves,
            "beta_start": r.beta_start,
            "beta_end": r.beta_end,
            "reassign": cfg.anneal.reassigns,
            "polish": cfg.polish.to_dict(),
            "quench": cfg.anneal.quench,
            "exact": cfg.exact,
            "disabled": sorted(int(i) for i in np.flatnonzero(run.homes.disabled)),
            "exclusion_reading": cfg.exclusion_reading,
            "priority": cfg.priority,
            "ra_cen_deg": cfg.ra_cen_deg,
            "dec_cen_deg": cfg.dec_cen_deg,
            "tiles": cfg.tiles,
            "merit": cfg.merit.to_dict(),
        },
        "positioner": pos.to_dict(),
        "constraints": {
            "kind": pos.kind,
            "min_target_separation_mm": conf.min_separation_mm,
            "patrol_radius_mm": pos.patrol_radius_mm,
            "envelopes": None if conf.envelope is None else conf.envelope.to_dict(),
            "exclusion_pairs": conf.n_exclusion,
            "envelope_pairs": conf.n_envelope,
            "conflict_pairs": int(conf.a.size),
            "parked_obstacle_pairs": int(np.count_nonzero(conf.b >= run.candidates.n)),
        },
        "counts": {
            "spines": run.homes.n_spines,
            "disabled_spines": int(run.homes.disabled.sum()),
            "targets": run.catalog.n_targets,
            "candidates": run.candidates.n,
        },
        "yields": run.yields,
        "bounds": run.bounds,
        "annealing": {
            "trials": r.n_trials,
            "trials_per_second": r.trials_per_second,
            **r.counts,
            "quenched": r.quenched,
        },
        "search": r.search,
        "timings_s": run.timings_s,
        "strategy": run.strategy,
        "priority_levels": run.priority_levels,
        "notes": list(run.notes),
        "sky": run.sky,
        "resources_estimated": None if run.resources is None else run.resources.to_dict(),
        "versions": package_versions(),
    }
    clash = sorted(set(extra or {}) & set(summary))
    if clash:
        raise ValueError(f"extra summary sections replace the run's own: {', '.join(clash)}")
    return summary | (extra or {})


def write_allocation(run: AllocationRun, out_dir: str | Path, extra: dict | None = None) -> Path:
    """Write every output of ``run`` into ``out_dir`` atomically; returns the folder.
    ``extra``: further top-level sections of ``summary.json`` (``summary_dict``)."""
    with atomic_dir(out_dir) as tmp:
        for name, table in allocation_tables(run).items():
            table.write(tmp / name, format="fits")
        real = run.conflicts.b < run.candidates.n
        np.savez_compressed(
            tmp / "conflicts.npz",
            a=run.conflicts.a[real],
            b=run.conflicts.b[real],
            park_candidate=run.conflicts.a[~real],
            park_fibre=run.conflicts.b[~real] - run.candidates.n,
        )
        (tmp / "summary.json").write_text(summary_json(run, extra))
    return Path(out_dir)


def summary_json(run: AllocationRun, extra: dict | None = None) -> str:
    """``summary.json``'s text: strict JSON (NaN and infinities are null)."""
    text = json.dumps(_finite_json(summary_dict(run, extra)), indent=2, default=_json_default,
                      allow_nan=False)  # fmt: skip
    return text + "\n"


def _finite_json(obj):
    """NaN and infinities become null: strict JSON readers reject them."""
    if isinstance(obj, dict):
        return {k: _finite_json(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_finite_json(v) for v in obj]
    if isinstance(obj, float | np.floating) and not np.isfinite(obj):
        return None
    return obj


def _json_default(obj):
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, np.floating):
        return float(obj)
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    raise TypeError(f"not JSON serialisable: {type(obj)}")
