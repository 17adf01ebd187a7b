"""Every command-line option explains itself, and one flag silences progress everywhere."""

from __future__ import annotations

import argparse

import pytest

from tracksense.pipeline import demo
from tracksense.pipeline.cli import build_parser

# subcommands that print a progress bar or a live status line
PROGRESS_COMMANDS = ("simulate", "extract", "import-csv", "record")


def _subparsers(parser: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    """Every subcommand's parser, by name."""
    found: dict[str, argparse.ArgumentParser] = {}
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            found.update(action.choices)
    return found


def _parsers() -> dict[str, argparse.ArgumentParser]:
    top = build_parser()
    return {"tracksense": top, **_subparsers(top), "demo": demo.build_parser()}


def test_every_subcommand_is_walked() -> None:
    names = set(_parsers())
    assert {"simulate", "inspect", "extract", "train", "evaluate", "live", "replay"} <= names
    assert {"import-csv", "record", "report", "demo"} <= names
    # and each has its line in ``tracksense --help``
    (sub,) = [a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction)]
    listed = {a.dest: a.help for a in sub._choices_actions}
    assert set(listed) == set(sub.choices)
    assert all(h and h.strip() for h in listed.values()), listed


@pytest.mark.parametrize("name", sorted(_parsers()))
def test_every_option_has_help(name: str) -> None:
    parser = _parsers()[name]
    visible = {a.dest for a in parser._actions if a.help != argparse.SUPPRESS}
    for action in parser._actions:
        if isinstance(action, argparse._HelpAction | argparse._SubParsersAction):
            continue  # argparse's own -h; each subcommand's help is checked as a parser
        label = "/".join(action.option_strings) or action.dest
        assert action.help is not None and action.help.strip(), f"{name} {label}: no help text"
        if action.help == argparse.SUPPRESS:
            # a hidden option is only ever an old alias of a documented one
            assert action.dest in visible, f"{name} {label}: hidden and not an alias"


@pytest.mark.parametrize("name", PROGRESS_COMMANDS)
def test_quiet_on_every_command_with_progress(name: str) -> None:
    quiet = [a for a in _parsers()[name]._actions if "--quiet" in a.option_strings]
    assert len(quiet) == 1 and quiet[0].dest == "quiet"
    assert quiet[0].help and quiet[0].help != argparse.SUPPRESS


def test_no_progress_is_a_hidden_alias_of_quiet(tmp_path) -> None:
    parser = build_parser()
    base = ["import-csv", str(tmp_path), "-o", str(tmp_path / "out")]
    assert parser.parse_args([*base, "--no-progress"]).quiet is True
    assert parser.parse_args([*base, "--quiet"]).quiet is True
    assert parser.parse_args(base).quiet is False
    assert "--no-progress" not in _parsers()["import-csv"].format_help()
