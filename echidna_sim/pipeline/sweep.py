"""``echidna-sim sweep``: a study, a grid of run configurations, on Dask distributed.

A study TOML has three tables:

    [study]   name, report (write each point's report.html; default false), workers (LocalCluster
              workers when no scheduler is given; default 2)
    [base]    a run configuration (the sections and keys of ``echidna-sim run``)
    [grid]    "section.key" = [values, ...] over the run configuration; ``seed`` sets the
              allocation's and the positioning's seeds together

Every combination of the grid is a point; its id is the hash of its full configuration, so a
point is the same point whatever the order of the grid.  Each point runs the resumable pipeline
of ``echidna-sim run`` in ``OUT/points/<id>/`` on a Dask worker and returns one row; the client
appends it to ``OUT/results.csv`` with a single ``write`` of one whole line on a file opened for
appending, then ``fsync``: a row is there whole or not at all.  Rerunning skips every point whose
row is there.  A worker dying mid-point loses only that point's unfinished stage (Dask re-runs
the point on another worker, resuming from its finished stages); a point that fails outright is
written to ``OUT/failures.jsonl`` and not to the results, so a rerun tries it again.
"""

from __future__ import annotations

import copy
import csv
import fcntl
import io
import itertools
import json
import os
import shutil
import socket
import time
from pathlib import Path

from allocator.errors import InputError
from allocator.params import ParameterError
from echidna_sim.artifacts import read_allocation
from echidna_sim.pipeline.run import run_pipeline
from echidna_sim.pipeline.run_config import (
    DEFAULTS,
    canonical_key,
    read_toml,
    validate_run_config,
)
from echidna_sim.pipeline.run_folder import SWEEP_LOCK
from echidna_sim.pipeline.stages import digest

__all__ = ["load_study", "run_point", "run_sweep", "RESULT_COLUMNS"]

STUDY_KEYS = {"name": "study", "report": False, "workers": 2}
RESULT_COLUMNS = (
    "TARGET_YIELD_PCT",
    "UPPER_BOUND_PCT",
    "FIBRE_YIELD_PCT",
    "SPINES_PATCH",
    "COLLISIONS_PATCH",
    "MISSED_PATCH",
    "SPINES_FIELD",
    "PAIR_MOVES_FIELD",
    "COLLISIONS_FIELD",
    "MISSED_FIELD",
    "MIN_CLEARANCE_MM",
    "TILT_RMS",
    "SN_LOSS_PCT",
    "SPEED_LOSS_PCT",
    "SECONDS",
    "WORKER",
)


def _grid_key(where: str, key: str) -> list[tuple[str, str]]:
    if key == "seed":
        return [("allocate", "seed"), ("position", "seed")]
    section, dot, name = key.partition(".")
    name = canonical_key(section, name)
    if not dot or section not in DEFAULTS or name not in DEFAULTS[section]:
        raise InputError(
            f"{where}: [grid] unknown key {key!r} (give 'section.key' of the run configuration, "
            "e.g. 'positioner.move_error_fraction', or 'seed')"
        )
    return [(section, name)]


def load_study(path: str | Path) -> dict:
    """Read and check a study: every point's configuration is validated here, up front."""
    path = Path(path)
    raw = read_toml(path, "study")
    for table, body in raw.items():
        if table not in ("study", "base", "grid"):
            raise InputError(f"{path}: unknown table [{table}] (known: study, base, grid)")
        if not isinstance(body, dict):
            raise InputError(f"{path}: {table} must be a table [{table}]")
    for section, body in raw.get("base", {}).items():
        if not isinstance(body, dict):
            raise InputError(f"{path}: base.{section} must be a table [base.{section}]")
    study = dict(STUDY_KEYS)
    for key, value in raw.get("study", {}).items():
        if key not in STUDY_KEYS:
            raise InputError(
                f"{path}: [study] unknown key {key!r} (known: {', '.join(STUDY_KEYS)})"
            )
        if type(value) is not type(STUDY_KEYS[key]):
            raise InputError(f"{path}: [study] {key} must be a {type(STUDY_KEYS[key]).__name__}")
        study[key] = value
    if study["workers"] < 1:
        raise InputError(f"{path}: [study] workers must be a positive integer")
    base = raw.get("base", {})
    grid = raw.get("grid", {})
    if not grid:
        raise InputError(f"{path}: [grid] is empty: a study needs at least one key with values")
    axes = []
    for key, values in grid.items():
        targets = _grid_key(str(path), key)
        if not isinstance(values, list) or not values:
            raise InputError(f"{path}: [grid] {key} must be a non-empty list of values")
        for v in values:
            if not isinstance(v, str | int | float):  # bool is an int; no dates, tables, lists
                raise InputError(f"{path}: [grid] {key}: {v!r} is not a string, number or boolean")
        if len({json.dumps(v, sort_keys=True) for v in values}) != len(values):
            raise InputError(f"{path}: [grid] {key} repeats a value")
        axes.append((key, targets, values))
    points = []
    for combo in itertools.product(*(values for _, _, values in axes)):
        rawp = copy.deepcopy(base)
        label = {}
        for (key, targets, _), value in zip(axes, combo, strict=True):
            label[key] = value
            for section, name in targets:
                rawp.setdefault(section, {})[name] = value
        where = f"{path}: point {json.dumps(label, sort_keys=True)}"
        cfg = validate_run_config(rawp, where, path.resolve().parent)
        pid = digest(cfg)[:12]
        if any(q["id"] == pid for q in points):
            raise InputError(f"{where} is the same configuration as an earlier point")
        points.append({"id": pid, "grid": label, "config": cfg})
    return {"path": str(path.resolve()), "study": study, "axes": [k for k, _, _ in axes],
            "points": points, "text": path.read_text()}  # fmt: skip


def run_point(cfg: dict, folder: str, report: bool) -> dict:
    """One point (on a worker): the resumable pipeline, then its row of results."""

    t0 = time.perf_counter()
    if cfg["allocate"].get("workers") is None:  # the cluster already spreads the points
        cfg = {**cfg, "allocate": {**cfg["allocate"], "workers": 1}}
    v = run_pipeline(cfg, folder, progress=False, report=report, log=None)
    summary = read_allocation(Path(folder) / "allocation").summary
    fib = summary["yields"]["by_spine_type"]
    fibres = sum(t["fibres"] for t in fib.values())
    made = sum(t["fibres_allocated"] for t in fib.values())
    row = {
        "TARGET_YIELD_PCT": v["target_yield_pct"],
        "UPPER_BOUND_PCT": v["upper_bound_pct"],
        "FIBRE_YIELD_PCT": 100.0 * made / fibres if fibres else float("nan"),
    }
    for name, tag in (("check-patch", "PATCH"), ("check-field", "FIELD")):
        c = v["checks"].get(name)
        row[f"SPINES_{tag}"] = c["spines"] if c else ""
        row[f"COLLISIONS_{tag}"] = c["collisions"] if c else ""
        row[f"MISSED_{tag}"] = c["missed_by_envelopes"] if c else ""
        if tag == "FIELD":
            row["PAIR_MOVES_FIELD"] = c["pair_moves"] if c else ""
    clearances = [c["min_clearance_mm"] for c in v["checks"].values()]
    clearances = [c for c in clearances if c is not None]
    row["MIN_CLEARANCE_MM"] = min(clearances) if clearances else ""
    ls = v.get("losses", {})
    row["TILT_RMS"] = ls.get("tilt_rms", "")
    row["SN_LOSS_PCT"] = ls.get("sn_loss_pct", "")
    row["SPEED_LOSS_PCT"] = ls.get("speed_loss_pct", "")
    row["SECONDS"] = time.perf_counter() - t0
    row["WORKER"] = f"{socket.gethostname()}:{os.getpid()}"
    return row


class ResultsTable:
    """``results.csv``: a header, then one line per finished point, appended whole."""

    def __init__(self, path: Path, axes: list[str]):
        self.path = path
        self.columns = ["POINT", *axes, *RESULT_COLUMNS]
        if path.is_file():
            self._repair()
        if not path.is_file() or path.stat().st_size == 0:
            self._write_header()
        else:
            with open(path, newline="") as fh:
                header = next(csv.reader(fh), None)
            if header != self.columns:
                raise InputError(
                    f"{path}: holds the results of a different study (columns {header}); "
                    "give another --out"
                )

    def _repair(self) -> None:
        """Drop a torn last line (no newline), which only a crash inside ``write`` could leave."""
        data = self.path.read_bytes()
        if data and not data.endswith(b"\n"):
            keep = data[: data.rfind(b"\n") + 1]
            tmp = self.path.with_name(f".{self.path.name}.repair")
            tmp.write_bytes(keep)
            os.replace(tmp, self.path)

    def done(self) -> set[str]:
        with open(self.path, newline="") as fh:
            return {row["POINT"] for row in csv.DictReader(fh) if row.get("POINT")}

    @staticmethod
    def _line(values: list) -> bytes:
        buf = io.StringIO()
        csv.writer(buf, lineterminator="\n").writerow(values)
        return buf.getvalue().encode()

    def _write_header(self) -> None:
        tmp = self.path.with_name(f".{self.path.name}.new")
        tmp.write_bytes(self._line(self.columns))
        os.replace(tmp, self.path)

    def _append(self, values: list) -> None:
        line = self._line(values)
        fd = os.open(self.path, os.O_WRONLY | os.O_APPEND)
        try:
            if os.write(fd, line) != len(line):
                raise OSError(f"{self.path}: short write")
            os.fsync(fd)
        finally:
            os.close(fd)

    def append(self, point: dict, row: dict) -> None:
        values = [
            point["id"],
            *(_cell(point["grid"][k]) for k in self.columns[1 : -len(RESULT_COLUMNS)]),
        ]
        values += [_cell(row.get(c, "")) for c in RESULT_COLUMNS]
        self._append(values)


def _cell(v):
    if isinstance(v, float):
        return repr(v)
    if isinstance(v, bool):
        return "true" if v else "false"
    return v


def run_sweep(
    study: dict,
    out: str | Path,
    scheduler: str | None = None,
    workers: int | None = None,
    progress: bool = True,
    log=print,
) -> dict:
    """Run every point not yet in ``OUT/results.csv``; returns counts."""
    from dask.distributed import Client, LocalCluster, as_completed
    from tqdm import tqdm

    out = Path(out)
    results = out / "results.csv"
    done = ResultsTable(results, study["axes"]).done() if results.is_file() else set()
    todo = [p for p in study["points"] if p["id"] not in done]
    counts = {"points": len(study["points"]), "already_done": len(study["points"]) - len(todo),
              "ran": 0, "failed": 0}  # fmt: skip
    if log:
        log(f"{counts['points']} points, {counts['already_done']} already in {results}")
    if not todo:
        return counts
    created = not out.exists()
    out.mkdir(parents=True, exist_ok=True)
    lock = open(out / SWEEP_LOCK, "a")  # held for the whole sweep, taken before Dask starts
    try:
        fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        lock.close()
        raise ParameterError("out", f"{out}: folder in use by another sweep") from None
    cluster = client = None
    try:
        if scheduler:
            try:
                client = Client(scheduler, timeout="30s")
            except (ValueError, OSError, TimeoutError) as exc:
                msg = f"{scheduler}: cannot connect ({type(exc).__name__}: {exc})"
                if created:  # a bad address writes nothing
                    shutil.rmtree(out, ignore_errors=True)
                raise ParameterError("scheduler", msg.splitlines()[0]) from None
        else:
            import logging

            n = workers or study["study"]["workers"]
            cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                                   dashboard_address=None, silence_logs=logging.ERROR)  # fmt: skip
            client = Client(cluster)
        report = bool(study["study"]["report"])
        (out / "points").mkdir(exist_ok=True)
        table = ResultsTable(out / "results.csv", study["axes"])
        (out / "study.toml").write_text(study["text"])
        done = table.done()
        todo = [p for p in todo if p["id"] not in done]
        counts["already_done"] = counts["points"] - len(todo)
        futures = {}
        for p in todo:
            fut = client.submit(run_point, p["config"], str(out / "points" / p["id"]), report,
                                key=f"echidna-point-{p['id']}", retries=1, pure=False)  # fmt: skip
            futures[fut.key] = (fut, p)
        bar = tqdm(total=len(todo), desc="sweep", unit="point", disable=not progress)
        for fut in as_completed([f for f, _ in futures.values()]):
            _, p = futures[fut.key]
            try:
                row = fut.result()
            except Exception as exc:  # a point's own failure: recorded, retried on a rerun
                counts["failed"] += 1
                error = f"{type(exc).__name__}: {exc}"
                with open(out / "failures.jsonl", "a") as fh:
                    fh.write(json.dumps({"point": p["id"], "grid": p["grid"], "error": error}))
                    fh.write("\n")
                if log:
                    bar.write(f"point {p['id']} {p['grid']} failed: {error}")
            else:
                table.append(p, row)
                counts["ran"] += 1
            bar.update(1)
        bar.close()
    finally:
        if client is not None:
            client.close()
        if cluster is not None:
            cluster.close()
        lock.close()
    return counts
