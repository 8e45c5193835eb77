"""The ``echidna-sim`` command line; ``main(argv)`` takes its arguments, so tests drive it.

Bad input of any kind prints one line ``echidna-sim: error: ...`` and exits with code 2; a
simulation that blows up prints ``echidna-sim: simulation failed: ...`` and exits with code 3, as
does an internal error (one line; ``ECHIDNA_SIM_TRACEBACK=1`` shows the traceback).  Exit code 1
means a collision was found, and nothing else.
"""

from __future__ import annotations

import argparse
import fcntl
import os
import sys
from pathlib import Path

from allocator import InputError

from .cli_optics import (
    add_losses_parser,
    add_optics_parser,
    run_losses_command,
    run_optics_command,
)
from .cli_physics import (
    add_calibrate_parser,
    add_check_parser,
    add_position_parser,
    add_stepsize_parser,
    run_calibrate_command,
    run_check_command,
    run_position_command,
    run_stepsize,
)
from .cli_run import add_run_parser, add_sweep_parser, run_run_command, run_sweep_command
from .errors import SimulationError
from .run_folder import LOCK, SWEEP_LOCK

__all__ = ["main", "build_parser"]


class _Parser(argparse.ArgumentParser):
    def error(self, message):
        raise InputError(message)


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="echidna-sim", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

    a = sub.add_parser("allocate", help="allocate fibres to targets by simulated annealing")
    a.add_argument("--geometry", required=True, help="preset name or positioner TOML file")
    a.add_argument(
        "--catalog",
        required=True,
        help="'poisson', a built-in mock ('desi-mock', '4most-high', '4most-low') or a "
        "FITS/ECSV/CSV catalogue",
    )
    a.add_argument(
        "--field-deg", type=float, help="side of the square field, degrees (default: the preset's)"
    )
    a.add_argument("--passes", type=int, help="number of passes (default: the preset's)")
    a.add_argument("--seed", type=int, required=True, help="random seed (non-negative integer)")
    a.add_argument(
        "--trials-per-sp",
        type=float,
        default=1e5,
        help="annealing trials per spine x pass (default 1e5, the paper's)",
    )
    a.add_argument(
        "--beta-end",
        type=float,
        help="final 1/T of the linear schedule (default 10, or 20 with --reassign; "
        "see allocator.anneal)",
    )
    a.add_argument(
        "--reassign", action="store_true", help="allow direct reassignment moves (paper footnote 2)"
    )
    a.add_argument(
        "--no-quench",
        action="store_true",
        help="skip the final fill of fibres left parked by the schedule",
    )
    a.add_argument(
        "--exact",
        action="store_true",
        help="also solve the exact optimum by MILP (small fields) and write the gap",
    )
    a.add_argument(
        "--exact-time-limit-s",
        type=float,
        default=300.0,
        help="time limit of the MILP, seconds (default 300)",
    )
    a.add_argument("--disabled", help="file listing disabled spine indices (text, one per line)")
    a.add_argument(
        "--exclusion-reading",
        choices=("separation", "radius"),
        default="separation",
        help="the paper's exclusion radius as min separation, or as keep-out radius",
    )
    a.add_argument(
        "--error-fraction",
        type=float,
        help="maximum move error e as a fraction of the move (default: the preset's)",
    )
    a.add_argument(
        "--dither",
        choices=("none", "r2", "random"),
        help="home dither scheme between passes (default: the preset's)",
    )
    a.add_argument(
        "--tilt-weight",
        choices=("none", "quadratic", "half-quadratic"),
        default="none",
        help="tilt term of the merit (paper section 6)",
    )
    a.add_argument(
        "--tilt-reading",
        choices=("dwell", "greedy"),
        default="dwell",
        help="how the tilt term acts: on the merit a fibre holds only (dwell, default), or also on "
        "the choice of target (greedy)",
    )
    a.add_argument(
        "--max-memory-gb",
        type=float,
        help="refuse an allocation estimated above this memory, GiB (default: the memory "
        "available at start)",
    )
    a.add_argument("--no-progress", action="store_true", help="no progress bar")
    a.add_argument("--out", required=True, help="output folder")

    sub.add_parser("presets", help="list the positioner presets with their parameters")
    mk = sub.add_parser("mock", help="write a built-in mock catalogue as a FITS target table")
    mk.add_argument("--catalog", required=True, choices=("desi-mock", "4most-high", "4most-low"))
    mk.add_argument("--geometry", required=True, help="preset name or positioner TOML file")
    mk.add_argument("--field-deg", type=float, help="square field side (default: the preset's)")
    mk.add_argument("--passes", type=int, help="passes (default: the preset's)")
    mk.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    mk.add_argument("--ra-cen", type=float, default=150.0, help="field centre RA, deg")
    mk.add_argument("--dec-cen", type=float, default=2.0, help="field centre Dec, deg")
    mk.add_argument("--out", required=True, help="output FITS file")
    add_stepsize_parser(sub)
    add_position_parser(sub)
    add_check_parser(sub)
    add_calibrate_parser(sub)
    add_losses_parser(sub)
    add_optics_parser(sub)
    add_run_parser(sub)
    add_sweep_parser(sub)
    return parser


def _read_disabled(path: str) -> tuple[int, ...]:
    p = Path(path)
    if not p.is_file():
        raise InputError(f"{path}: no such disabled-spines file")
    out = []
    for n, line in enumerate(p.read_text().splitlines(), start=1):
        text = line.split("#", 1)[0].strip()
        if not text:
            continue
        for token in text.replace(",", " ").split():
            try:
                value = int(token)
            except ValueError:
                raise InputError(f"{path}: line {n}: {token!r} is not a spine index") from None
            if not 0 <= value < 10**7:
                raise InputError(f"{path}: line {n}: spine index {value} is out of range")
            out.append(value)
    return tuple(out)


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


def _allocate(args) -> int:
    from allocator import AllocationConfig, AnnealSettings, MeritModel, run_allocation
    from allocator.outputs import write_allocation

    from .cli_run import check_memory_limit

    limit = check_memory_limit(args.max_memory_gb)
    for name in ("field_deg", "error_fraction", "exact_time_limit_s"):
        value = getattr(args, name)
        if value is not None and not (value == value and value > 0 and value != float("inf")):
            raise InputError(f"--{name.replace('_', '-')} must be a positive number, got {value}")
    if args.error_fraction is not None and not args.error_fraction < 1:
        raise InputError("--error-fraction must be below 1")
    out = check_out_dir(args.out)
    cfg = AllocationConfig(
        geometry=args.geometry,
        catalog=args.catalog,
        field_deg=args.field_deg,
        passes=args.passes,
        seed=args.seed,
        anneal=AnnealSettings(
            trials_per_sp=args.trials_per_sp,
            beta_end=args.beta_end,
            reassign=args.reassign,
            quench=not args.no_quench,
        ),
        merit=MeritModel(tilt_weight=args.tilt_weight, tilt_reading=args.tilt_reading),
        exact=args.exact,
        exact_time_limit_s=args.exact_time_limit_s,
        disabled=_read_disabled(args.disabled) if args.disabled else (),
        exclusion_reading=args.exclusion_reading,
        error_fraction=args.error_fraction,
        dither=args.dither,
    )
    run = run_allocation(cfg, progress=not args.no_progress, max_memory_gb=limit)
    write_allocation(run, out)
    print(format_yields(run))
    return 0


def format_yields(run) -> str:
    """The yield table printed after an allocation."""
    y, b = run.yields, run.bounds
    lines = [
        f"{run.config.geometry}: {run.homes.n_spines} spines x {run.homes.n_passes} passes, "
        f"{run.catalog.n_targets} targets, {run.candidates.n} candidates, "
        f"{run.conflicts.a.size} conflict pairs",
        f"{'class':<16}{'targets':>9}{'obs wanted':>12}{'obs made':>10}{'yield %':>9}",
    ]
    rows = list(y["by_class"].items()) + [("TOTAL", y["total"])]
    for name, r in rows:
        lines.append(
            f"{name:<16}{r['targets']:>9}{r['observations_desired']:>12}"
            f"{r['observations_made']:>10}{r['target_yield_pct']:>9.2f}"
        )
    for name, r in y["by_spine_type"].items():
        lines.append(f"fibre yield {name}: {r['fibre_yield_pct']:.2f}% of {r['fibres']} fibres")
    lines.append(f"unreachable targets: {y['total']['unreachable_targets']}")
    lines.append(
        f"upper bound (max-flow{', LP' if 'lp' in b else ''}): "
        f"{b['upper_bound_target_yield_pct']:.2f}%"
    )
    if "exact" in b:
        ex = b["exact"]
        state = "optimal" if ex["optimal"] else f"not proven optimal ({ex['status']})"
        lines.append(
            f"exact optimum (MILP, {state}): {ex['target_yield_pct']:.2f}%; annealing "
            f"is {ex['gap_relative_pct']:.2f}% below it"
        )
    r = run.result
    lines.append(f"annealing: {r.n_trials:.3g} trials, {r.trials_per_second / 1e6:.1f} M trials/s")
    return "\n".join(lines)


def _mock(args) -> int:
    import os

    import numpy as np

    from allocator import AllocationConfig, build_homes
    from allocator.mock_catalogs import mock_table
    from allocator.pipeline import make_mock, resolve_positioner

    if not (-90 < args.dec_cen < 90 and np.isfinite(args.ra_cen)):
        raise InputError("--dec-cen must lie in (-90, 90) and --ra-cen be finite")
    if args.seed < 0:
        raise InputError(f"--seed must be a non-negative integer, got {args.seed}")
    out = Path(args.out)
    if out.suffix.lower() not in (".fits", ".fit"):
        raise InputError(f"--out {out}: give a .fits file name")
    cfg = AllocationConfig(geometry=args.geometry, catalog=args.catalog, seed=args.seed)
    pos = resolve_positioner(cfg)
    field = pos.field_deg if args.field_deg is None else args.field_deg
    passes = pos.passes if args.passes is None else args.passes
    homes = build_homes(pos, field, passes, np.random.default_rng(args.seed))
    mock = make_mock(args.catalog, pos, homes, args.seed)
    table = mock_table(
        mock, pos.type_names, pos.plate_scale_mm_per_arcsec, args.ra_cen, args.dec_cen
    )
    tmp = out.with_name(f".{out.name}.tmp-{os.getpid()}")
    try:
        table.write(tmp, format="fits", overwrite=True)
        tmp.replace(out)
    finally:
        tmp.unlink(missing_ok=True)
    print(
        f"{args.catalog}: {len(table)} targets, {int(table['NUMOBS_TRUE'].sum())} observations "
        f"wanted, written to {out}"
    )
    return 0


def _presets(args) -> int:
    from allocator import load_positioner, preset_names

    keys = (
        "kind",
        "pitch_mm",
        "patrol_radius_mm",
        "exclusion_mm",
        "spine_length_mm",
        "passes",
        "field_deg",
        "move_error_fraction",
        "dither",
    )
    print(f"{'preset':<16}" + "".join(f"{k:>20}" for k in keys) + f"{'spine types':>22}")
    for name in preset_names():
        pos = load_positioner(name)
        types = (
            ":".join(f"{t.name}" for t in pos.spine_types)
            + " = "
            + ":".join(f"{t.weight:g}" for t in pos.spine_types)
        )
        print(f"{name:<16}" + "".join(f"{getattr(pos, k)!s:>20}" for k in keys) + f"{types:>22}")
        print(f"{'':<16}{pos.description}")
    return 0


def _dispatch(argv: list[str]) -> int:
    args = build_parser().parse_args(argv)
    if args.command == "allocate":
        return _allocate(args)
    if args.command == "stepsize":
        return run_stepsize(args)
    if args.command == "position":
        return run_position_command(args)
    if args.command == "check":
        return run_check_command(args)
    if args.command == "calibrate":
        return run_calibrate_command(args)
    if args.command == "mock":
        return _mock(args)
    if args.command == "losses":
        return run_losses_command(args)
    if args.command == "optics":
        return run_optics_command(args)
    if args.command == "run":
        return run_run_command(args)
    if args.command == "sweep":
        return run_sweep_command(args)
    return _presets(args)


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    try:
        rc = _dispatch(argv)
        sys.stdout.flush()  # a closed pipe shows here, inside the handlers below
        return rc
    except BrokenPipeError:  # the reader went away (`| head`): not an error of ours
        _silence_stdout()
        return 0
    except InputError as exc:
        print(f"echidna-sim: error: {_one_line(exc)}", file=sys.stderr)
        return 2
    except (OSError, UnicodeDecodeError) as exc:
        print(f"echidna-sim: error: {exc}".splitlines()[0], file=sys.stderr)
        return 2
    except SimulationError as exc:
        print(f"echidna-sim: simulation failed: {_one_line(exc)}", file=sys.stderr)
        return 3
    except KeyboardInterrupt as exc:
        print(f"echidna-sim: interrupted{'; ' + str(exc) if str(exc) else ''}", file=sys.stderr)
        return 130
    except MemoryError:
        print(
            "echidna-sim: simulation failed: out of memory (lower --max-memory-gb so that the "
            "estimate refuses such inputs, or use a smaller field)",
            file=sys.stderr,
        )
        return 3
    except Exception as exc:  # a bug of ours: one line, and never 1 (the collision code)
        if os.environ.get("ECHIDNA_SIM_TRACEBACK"):
            raise
        print(
            f"echidna-sim: internal error: {type(exc).__name__}: {_one_line(exc)} (set "
            "ECHIDNA_SIM_TRACEBACK=1 for the traceback, and please report it)",
            file=sys.stderr,
        )
        return 3


def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split())


def _silence_stdout() -> None:
    """Point stdout at /dev/null so that the interpreter's final flush does not complain."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    except (OSError, ValueError):  # pragma: no cover - no real stdout
        pass


if __name__ == "__main__":
    sys.exit(main())
