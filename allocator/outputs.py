"""The files of an allocation run, their column schemas declared once, written atomically.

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

__all__ = [
    "write_allocation",
    "summary_dict",
    "SCHEMAS",
    "atomic_dir",
    "design_cards",
    "allocation_tables",
    "summary_json",
    "remove_path",
    "package_versions",
]

SCHEMAS = {
    "allocation.fits": [
        "PASS",
        "SPINE",
        "SPINE_TYPE",
        "TARGETID",
        "X_MM",
        "Y_MM",
        "HOME_X_MM",
        "HOME_Y_MM",
        "TILT",
    ],
    "targets.fits": ["TARGETID", "CLASS", "PRIORITY", "NUMOBS", "NOBS", "X_MM", "Y_MM"],
    "homes.fits": ["PASS", "SPINE", "SPINE_TYPE", "HOME_X_MM", "HOME_Y_MM", "DISABLED"],
    "candidates.fits": ["PASS", "SPINE", "TARGETID", "TILT"],
}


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


def allocation_tables(run: AllocationRun) -> dict:
    """The tables of an allocation folder, by file name, as ``write_allocation`` writes them."""
    from astropy.table import Table

    cands, cat, homes = run.candidates, run.catalog, run.homes
    ch = run.chosen
    tnames = np.array(homes.type_names)
    p, s = cands.pass_index[ch], cands.spine[ch]
    t = cands.target[ch]
    home = homes.home_xy_mm[p, s]
    alloc = Table(
        {
            "PASS": (p + 1).astype(np.int16),
            "SPINE": s.astype(np.int32),
            "SPINE_TYPE": tnames[homes.spine_type[s]],
            "TARGETID": cat.targetid[t],
            "X_MM": cat.x_mm[t],
            "Y_MM": cat.y_mm[t],
            "HOME_X_MM": home[:, 0],
            "HOME_Y_MM": home[:, 1],
            "TILT": cands.tilt[ch],
        }
    )
    # the tip moves on a sphere of radius L about the pivot: r = L sin(theta)
    alloc["TILT_DEG"] = np.degrees(
        np.arcsin(
            np.minimum(
                cands.tilt[ch] * run.positioner.patrol_radius_mm / run.positioner.spine_length_mm,
                1.0,
            )
        )
    )
    targets = Table(
        {
            "TARGETID": cat.targetid,
            "CLASS": cat.cls,
            "PRIORITY": cat.priority,
            "NUMOBS": cat.numobs.astype(np.int32),
            "NOBS": run.result.nobs.astype(np.int32),
            "X_MM": cat.x_mm,
            "Y_MM": cat.y_mm,
        }
    )
    targets["SPINE_TYPE"] = tnames[cat.target_type]
    n_s, n_p = homes.n_spines, homes.n_passes
    homes_t = Table(
        {
            "PASS": np.repeat(np.arange(1, n_p + 1), n_s).astype(np.int16),
            "SPINE": np.tile(np.arange(n_s), n_p).astype(np.int32),
            "SPINE_TYPE": np.tile(tnames[homes.spine_type], n_p),
            "HOME_X_MM": homes.home_xy_mm[:, :, 0].ravel(),
            "HOME_Y_MM": homes.home_xy_mm[:, :, 1].ravel(),
            "DISABLED": np.tile(homes.disabled, n_p),
        }
    )
    cand_t = Table(
        {
            "PASS": (cands.pass_index + 1).astype(np.int16),
            "SPINE": cands.spine.astype(np.int32),
            "TARGETID": cat.targetid[cands.target],
            "TILT": cands.tilt,
        }
    )
    cand_t["WEIGHT"] = cands.weight
    return {
        "allocation.fits": alloc,
        "targets.fits": targets,
        "homes.fits": homes_t,
        "candidates.fits": cand_t,
    }


def summary_dict(run: AllocationRun) -> dict:
    cfg, pos, conf = run.config, run.positioner, run.conflicts
    r = run.result
    return {
        "command": "allocate",
        "parameters": {
            "geometry": cfg.geometry,
            "catalog": cfg.catalog,
            "field_deg": run.homes.field_mm / (3600.0 * pos.plate_scale_mm_per_arcsec),
            "passes": run.homes.n_passes,
            "seed": cfg.seed,
            "trials_per_sp": cfg.anneal.trials_per_sp,
            "beta_start": r.beta_start,
            "beta_end": r.beta_end,
            "reassign": cfg.anneal.reassign,
            "quench": cfg.anneal.quench,
            "exact": cfg.exact,
            "disabled": sorted(int(i) for i in np.flatnonzero(run.homes.disabled)),
            "exclusion_reading": cfg.exclusion_reading,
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
        "timings_s": run.timings_s,
        "strategy": run.strategy,
        "resources_estimated": None if run.resources is None else run.resources.to_dict(),
        "versions": package_versions(),
    }


def design_cards(name: str | None, digest: str | None) -> dict:
    """FITS header cards naming the design a file was made with (``DESIGN``) and the SHA-256
    of its file (``DESIGNSH``)."""
    return {"DESIGN": str(name or "")[:68], "DESIGNSH": str(digest or "")}


def write_allocation(run: AllocationRun, out_dir: str | Path) -> Path:
    """Write every output of ``run`` into ``out_dir`` atomically; returns the folder."""
    with atomic_dir(out_dir) as tmp:
        for name, table in allocation_tables(run).items():
            assert table.colnames[: len(SCHEMAS[name])] == SCHEMAS[name], name
            table.meta.update(design_cards(run.positioner.name, run.positioner.digest))
            table.write(tmp / name, format="fits")
        real = run.conflicts.b < run.candidates.n
        np.savez_compressed(
            tmp / "conflicts.npz",
            a=run.conflicts.a[real],
            b=run.conflicts.b[real],
            park_candidate=run.conflicts.a[~real],
            park_fibre=run.conflicts.b[~real] - run.candidates.n,
        )
        (tmp / "summary.json").write_text(summary_json(run))
    return Path(out_dir)


def summary_json(run: AllocationRun) -> str:
    """``summary.json``'s text: strict JSON (NaN and infinities are null)."""
    text = json.dumps(_finite_json(summary_dict(run)), indent=2, default=_json_default,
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
