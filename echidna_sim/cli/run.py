"""The end-to-end subcommands of ``echidna-sim``: ``run`` (one configuration, catalogue to verdict
and report) and ``sweep`` (a study: a grid of configurations on Dask)."""

from __future__ import annotations

import json
import sys

from allocator import InputError
from echidna_sim.cli._common import (
    add_command,
    add_memory_option,
    check_memory_limit,
    check_out_dir,
)

__all__ = ["add_run_parser", "run_run_command", "add_sweep_parser", "run_sweep_command"]


def add_run_parser(sub) -> None:
    r = add_command(
        sub,
        "run",
        help="catalogue -> allocate -> position -> check -> losses -> report, resumable",
        description="Run one configuration end to end (allocate, position, check, losses, "
        "report); rerun to resume.",
        examples=[
            "# the built-in tiny configuration (seconds): checks an installation",
            "echidna-sim run tiny --out tiny-out",
            "# the demonstration (`make demo`, about two minutes)",
            "echidna-sim run models/run/demo.toml --out demo-out",
        ],
        note="Exit code 1 means a collision was found.",
    )
    r.add_argument(
        "config", help="run configuration TOML, or a built-in one by name (demo, tiny, desi_full)"
    )
    r.add_argument("--out", required=True, help="output folder (an earlier run's is resumed)")
    r.add_argument("--no-progress", action="store_true", help="no progress bars")
    r.add_argument("--json", action="store_true", help="print the verdict as JSON")
    add_memory_option(r)
    r.set_defaults(func=run_run_command)


def run_run_command(args) -> int:
    from pathlib import Path

    from echidna_sim.pipeline.plan import preflight
    from echidna_sim.pipeline.run import run_pipeline
    from echidna_sim.pipeline.run_config import load_run_config
    from echidna_sim.pipeline.verdict import format_verdict

    limit = check_memory_limit(args.max_memory_gb)
    config = Path(args.config)
    if not config.exists() and not config.suffix:  # a built-in configuration: demo, tiny, ...
        from echidna_sim.data import run_config_path

        config = run_config_path(args.config)
    cfg = load_run_config(config)
    text = config.read_text()
    plan = preflight(cfg)  # the catalogue, the design, the estimate: before any folder
    log = (lambda line: print(line, file=sys.stderr)) if args.json else print
    try:
        v = run_pipeline(cfg, args.out, progress=not args.no_progress, config_text=text,
                         log=log, plan=plan, max_memory_gb=limit)  # fmt: skip
    except KeyboardInterrupt:
        where = Path(args.out).resolve()
        raise KeyboardInterrupt(f"finished stages are kept in {where}; rerun to resume") from None
    print(json.dumps(v, indent=2) if args.json else format_verdict(v))
    return 0 if v["collision_free"] else 1


def add_sweep_parser(sub) -> None:
    s = add_command(
        sub,
        "sweep",
        help="a study: a grid of run configurations on Dask distributed",
        description="Run a study: a grid of run configurations on Dask, each point resumable; "
        "write results.csv.",
        examples=[
            "echidna-sim sweep models/run/study_envelopes.toml --workers 2 --out study-out",
        ],
    )
    s.add_argument("study", help="study TOML: [study], [base] run configuration, [grid]")
    s.add_argument(
        "--scheduler", help="address of a running Dask scheduler (default: a LocalCluster here)"
    )
    s.add_argument("--workers", type=int, help="LocalCluster workers (default: the study's, 2)")
    s.add_argument("--out", required=True, help="output folder (an earlier sweep's is resumed)")
    s.add_argument("--no-progress", action="store_true", help="no progress bar")
    s.set_defaults(func=run_sweep_command)


def run_sweep_command(args) -> int:
    import csv

    from echidna_sim.pipeline.sweep import load_study, run_sweep

    if args.workers is not None and args.workers < 1:
        raise InputError(f"--workers must be a positive integer, got {args.workers}")
    study = load_study(args.study)
    out = check_out_dir(args.out, marker="results.csv")
    counts = run_sweep(study, out, args.scheduler, args.workers, progress=not args.no_progress)
    with open(out / "results.csv", newline="") as fh:
        rows = {r["POINT"]: r for r in csv.DictReader(fh)}
    axes = study["axes"]
    width = {a: 2 + max(len(a), *(len(str(p["grid"][a])) for p in study["points"])) for a in axes}
    print(
        f"{'point':<13}" + "".join(f"{a:>{width[a]}}" for a in axes)
        + f"{'yield %':>9}{'collisions':>11}{'missed':>7}{'S/N loss %':>11}"
    )  # fmt: skip
    for p in study["points"]:
        r = rows.get(p["id"])
        if r is None:
            continue
        coll = r["COLLISIONS_FIELD"] or r["COLLISIONS_PATCH"]
        missed = r["MISSED_FIELD"] or r["MISSED_PATCH"]
        sn = f"{float(r['SN_LOSS_PCT']):.2f}" if r["SN_LOSS_PCT"] else "-"
        print(
            f"{p['id']:<13}" + "".join(f"{str(p['grid'][a]):>{width[a]}}" for a in axes)
            + f"{float(r['TARGET_YIELD_PCT']):>9.2f}{coll:>11}{missed:>7}{sn:>11}"
        )  # fmt: skip
    print(
        f"{counts['points']} points: {counts['already_done']} already done, {counts['ran']} run, "
        f"{counts['failed']} failed; results in {out / 'results.csv'}"
    )
    return 3 if counts["failed"] else 0
