"""The help of every command: a one-line description, examples that parse, and a help string for
every option, so that an option added later without one fails here.  Parsers only: fast."""

import argparse
import shlex

import pytest

from echidna_sim.cli import build_parser, main

PARSER = build_parser()
SUBPARSERS = next(a for a in PARSER._actions if isinstance(a, argparse._SubParsersAction))
COMMANDS = sorted(SUBPARSERS.choices)
HIDDEN: set[tuple[str, str]] = set()  # (command, dest) of options hidden from help on purpose


def example_commands(epilog: str) -> list[str]:
    """The commands of an epilog: its lines that start with "echidna-sim", each joined with the
    lines it goes on to after a trailing backslash."""
    commands, current = [], None
    for raw in epilog.splitlines():
        line = raw.strip()
        if current is None:
            if not line.startswith("echidna-sim"):
                continue
            current = ""
        current += " " + line.removesuffix("\\").strip()
        if not line.endswith("\\"):
            commands.append(current.strip())
            current = None
    assert current is None, f"an example ends in a line continuation: {current}"
    return commands


def test_every_command_is_listed_with_a_one_line_help():
    listed = {a.dest: a.help for a in SUBPARSERS._choices_actions}
    assert sorted(listed) == COMMANDS
    for name, text in listed.items():
        assert text and text.strip() and "\n" not in text, name


@pytest.mark.parametrize("command", COMMANDS)
def test_description_is_one_line(command):
    text = SUBPARSERS.choices[command].description
    assert text and text.strip() == text and "\n" not in text, command


@pytest.mark.parametrize("command", COMMANDS)
def test_epilog_has_an_example_of_the_command(command):
    epilog = SUBPARSERS.choices[command].epilog
    assert epilog and "Example" in epilog, command
    commands = example_commands(epilog)
    assert any(c.split()[:2] == ["echidna-sim", command] for c in commands), epilog


@pytest.mark.parametrize("command", COMMANDS)
def test_every_option_has_a_help(command):
    for action in SUBPARSERS.choices[command]._actions:
        if isinstance(action, argparse._HelpAction):
            continue
        name = "/".join(action.option_strings) or action.dest
        if (command, action.dest) in HIDDEN:
            assert action.help == argparse.SUPPRESS, name
            continue
        assert action.help and action.help.strip(), f"{command} {name}: no help"
        assert action.help != argparse.SUPPRESS, f"{command} {name}: hidden from help"


def test_top_level_help_names_the_sequence_and_its_options_have_help():
    assert PARSER.description and "\n" not in PARSER.description
    epilog = PARSER.epilog
    assert "allocate -> position -> check -> losses" in epilog and "run" in epilog
    assert "Example" in epilog and example_commands(epilog)
    for action in PARSER._actions:
        assert action.help and action.help != argparse.SUPPRESS, action.dest


def all_examples():
    epilogs = [PARSER.epilog] + [SUBPARSERS.choices[c].epilog for c in COMMANDS]
    return [c for epilog in epilogs for c in example_commands(epilog)]


@pytest.mark.parametrize("example", all_examples(), ids=lambda e: "-".join(e.split()[1:2]))
def test_examples_parse(example):
    tokens = shlex.split(example)
    assert tokens[0] == "echidna-sim"
    args = PARSER.parse_args(tokens[1:])  # files need not exist: parsing only
    assert args.command == tokens[1] and callable(args.func)


@pytest.mark.parametrize("command", [None] + COMMANDS)
def test_help_returns_zero_and_shows_the_examples(command, capsys):
    argv = ["--help"] if command is None else [command, "--help"]
    assert main(argv) == 0
    out = capsys.readouterr().out
    assert out.startswith("usage: echidna-sim")
    assert "Example" in out
    # the epilog keeps its line breaks: every example line is printed as it is written
    parser = PARSER if command is None else SUBPARSERS.choices[command]
    for line in parser.epilog.splitlines():
        assert line in out.splitlines(), line
