"""The command-line parser as the CLI reference shows it (sphinx-argparse reads :func:`parser`).

It is :func:`flutterlab.cli.build_parser` with each epilog (the examples, formatted for a terminal
by ``RawDescriptionHelpFormatter``) turned into a literal block, so it reads in the page as it does
in ``--help``; options, defaults and help texts are untouched.
"""

from __future__ import annotations

import argparse


def _literal(text: str | None) -> str | None:
    if not text or not text.strip():
        return text
    return "::\n\n" + "\n".join(("    " + ln) if ln.strip() else "" for ln in text.splitlines()) + "\n"


def parser() -> argparse.ArgumentParser:
    from flutterlab.cli import build_parser

    top = build_parser()
    todo, seen = [top], set()
    while todo:
        p = todo.pop()
        if id(p) in seen:
            continue
        seen.add(id(p))
        p.epilog = _literal(p.epilog)
        for action in p._actions:
            if isinstance(action, argparse._SubParsersAction):
                todo.extend(action.choices.values())
    return top
