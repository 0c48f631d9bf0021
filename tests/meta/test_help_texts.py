"""Every option of every ``shad-blocks`` command has a help line, and no reST markup leaks into ``--help``."""

from __future__ import annotations

import argparse
import re

import pytest
from shad_diagrams import cli
from shad_diagrams.commands import display, export, live, study

#: reST that must not reach a terminal: ``literal``, :role:`target`, *emphasis* markers around words
MARKUP = re.compile(r"``|:[a-z]+:`|`[^`\s]+`_")


def _all_parsers() -> list[tuple[str, argparse.ArgumentParser]]:
    """The top-level parser, each front end's, and every sub-command of them (reproduce, study run/...)."""
    roots = [
        ("shad-blocks", cli.build_parser()),
        ("shad-blocks export", export.build_parser()),
        ("shad-blocks live", live.build_live_parser()),
        ("shad-blocks display", display.build_display_parser()),
        ("shad-blocks study", study.build_study_parser()),
    ]
    out: list[tuple[str, argparse.ArgumentParser]] = []
    todo = list(roots)
    while todo:
        name, p = todo.pop(0)
        out.append((name, p))
        for action in p._actions:
            if isinstance(action, argparse._SubParsersAction):
                for word, child in action.choices.items():
                    if child.add_help:  # those listed only for --help are parsed (and checked) as their own roots
                        todo.append((f"{name} {word}", child))
    return out


PARSERS = _all_parsers()


def test_every_command_is_covered():
    names = {n for n, _ in PARSERS}
    assert {"shad-blocks reproduce", "shad-blocks study run", "shad-blocks study simulate"} <= names
    assert {"shad-blocks study report", "shad-blocks export", "shad-blocks live", "shad-blocks display"} <= names


@pytest.mark.parametrize(("name", "parser"), PARSERS, ids=[n for n, _ in PARSERS])
def test_every_option_has_a_help_line(name, parser):
    missing = [
        "/".join(a.option_strings) or a.dest
        for a in parser._actions
        if not isinstance(a, argparse._SubParsersAction) and not (a.help and a.help.strip())
    ]
    assert not missing, f"{name}: options without a help line: {missing}"


@pytest.mark.parametrize(("name", "parser"), PARSERS, ids=[n for n, _ in PARSERS])
def test_no_markup_leaks_into_help(name, parser):
    text = parser.format_help()
    assert parser.description, f"{name}: no description"
    leaks = MARKUP.findall(text)
    assert not leaks, f"{name} --help shows reST markup {leaks}:\n{text}"
