"""Every option of every subcommand explains itself: help text, and its default (shown by the
formatter or named in the text) unless it is required, a flag or has none; every subcommand has an
example in its epilog; ``--version`` prints the package version."""

from __future__ import annotations

import argparse

import pytest

import flutterlab
from flutterlab.cli import build_parser, main


def _subparsers(parser):
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            return dict(action.choices)
    return {}


def test_no_option_lacks_help():
    subs = _subparsers(build_parser())
    assert {"continue", "convergence", "simulate", "identify", "select", "pseudo", "plot", "flutter",
            "models", "serve", "datasets"} <= set(subs)
    missing, no_default = [], []
    for name, sp in subs.items():
        for a in sp._actions:
            if isinstance(a, argparse._HelpAction):
                continue
            label = f"{name} {'/'.join(a.option_strings) or a.dest}"
            if not (a.help or "").strip():
                missing.append(label)
                continue
            shows_default = "%(default)" in sp.formatter_class("x")._get_help_string(a) or "default" in a.help
            flag = isinstance(a, (argparse._StoreTrueAction, argparse._StoreFalseAction))
            if a.option_strings and not (a.required or flag or shows_default):
                no_default.append(label)
        assert sp.epilog and "example" in sp.epilog and f"flutterlab {name}" in sp.epilog, name
    assert not missing, f"options without help: {missing}"
    assert not no_default, f"options whose default is not said: {no_default}"


def test_help_shows_defaults_and_units(capsys):
    with pytest.raises(SystemExit):
        main(["continue", "--help"])
    text = capsys.readouterr().out
    assert "(default: hill)" in text and "m/s" in text and "example:" in text


def test_version(capsys):
    with pytest.raises(SystemExit) as e:
        main(["--version"])
    assert e.value.code == 0 and capsys.readouterr().out.strip() == f"flutterlab {flutterlab.__version__}"
