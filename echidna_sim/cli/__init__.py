"""The ``echidna-sim`` command line; ``main(argv)`` takes its arguments, so tests drive it.

Bad input of any kind prints one line ``echidna-sim: error: ...`` and exits with code 2; a
simulation that blows up prints ``echidna-sim: simulation failed: ...`` and exits with code 3, as
does an internal error (one line; ``ECHIDNA_SIM_TRACEBACK=1`` shows the traceback).  Exit code 1
means a collision was found, and nothing else.  Each command group is a module that adds its
sub-parsers and sets ``func`` on them.
"""

from __future__ import annotations

import argparse
import os
import sys
from importlib import metadata

from allocator import InputError
from allocator.params import ParameterError
from echidna_sim.cli import allocator as _allocator
from echidna_sim.cli import calibrate as _calibrate
from echidna_sim.cli import optics as _optics
from echidna_sim.cli import physics as _physics
from echidna_sim.cli import run as _run
from echidna_sim.cli._common import Parser, examples_epilog, one_line
from echidna_sim.errors import SimulationError

__all__ = ["main", "build_parser"]

DESCRIPTION = (
    "Simulate Echidna tilting-spine fibre positioners: allocation, positioning, collisions, "
    "tilt losses."
)
SEQUENCE = """\
The typical sequence, each command reading the folders that the ones before wrote:
  allocate -> position -> check -> losses
or `run`, which does them all from one configuration, with a report, and resumes.
`echidna-sim COMMAND --help` shows a command's options and examples.
Exit codes: 0 done, 1 a collision was found, 2 bad input, 3 a failed simulation or an internal
error, 130 interrupted."""
EXAMPLES = (
    "echidna-sim presets",
    "echidna-sim allocate --geometry desi-echidna --catalog poisson --field-deg 0.4 --passes 5 "
    "--out demo-alloc",
    "echidna-sim position --allocation demo-alloc --pass 1 --spines 19 --out demo-position",
    "echidna-sim check --positioning demo-position --allocation demo-alloc --out demo-check",
    "echidna-sim losses --allocation demo-alloc --positioning demo-position --out demo-losses",
    "# or all of it, from a run configuration",
    "echidna-sim run tiny --out tiny-out",
)


def build_parser() -> argparse.ArgumentParser:
    parser = Parser(
        prog="echidna-sim",
        description=DESCRIPTION,
        epilog=examples_epilog(EXAMPLES, intro=SEQUENCE),
    )
    parser.add_argument("--version", action="version", version=f"echidna-sim {_version()}")
    sub = parser.add_subparsers(
        dest="command",
        required=True,
        parser_class=Parser,
        metavar="COMMAND",
        help="one of the commands below; `echidna-sim COMMAND --help` for its options",
    )
    _allocator.add_allocate_parser(sub)
    _allocator.add_presets_parser(sub)
    _allocator.add_mock_parser(sub)
    _physics.add_stepsize_parser(sub)
    _physics.add_position_parser(sub)
    _physics.add_check_parser(sub)
    _calibrate.add_calibrate_parser(sub)
    _optics.add_losses_parser(sub)
    _optics.add_optics_parser(sub)
    _run.add_run_parser(sub)
    _run.add_sweep_parser(sub)
    return parser


def _dispatch(argv: list[str]) -> int:
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # --help and --version print and stop (errors are InputError)
        return int(exc.code or 0)
    try:
        return args.func(args)
    except ParameterError as exc:  # the library names the parameter; the user typed a flag
        flag = _flag_of(parser, args.command, exc.name)
        if flag is None:
            raise
        raise InputError(exc.named(flag)) from None


def _version() -> str:
    try:
        return metadata.version("echidna-sim")
    except metadata.PackageNotFoundError:  # running from a source tree that is not installed
        return "(not installed)"


def _flag_of(parser: argparse.ArgumentParser, command: str, name: str) -> str | None:
    """The option of ``command`` whose destination is the parameter ``name``."""
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    for action in sub.choices[command]._actions:
        if action.dest == name and action.option_strings:
            return action.option_strings[0]
    return None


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
        print(f"echidna-sim: error: {one_line(exc)}", file=sys.stderr)
        return 2
    except (OSError, UnicodeDecodeError) as exc:
        print(f"echidna-sim: error: {exc}".splitlines()[0], file=sys.stderr)
        return 2
    except SimulationError as exc:
        print(f"echidna-sim: simulation failed: {one_line(exc)}", file=sys.stderr)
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
            f"echidna-sim: internal error: {type(exc).__name__}: {one_line(exc)} (set "
            "ECHIDNA_SIM_TRACEBACK=1 for the traceback, and please report it)",
            file=sys.stderr,
        )
        return 3


def _silence_stdout() -> None:
    """Point stdout at /dev/null so that the interpreter's final flush does not complain."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    except (OSError, ValueError):  # pragma: no cover - no real stdout
        pass
