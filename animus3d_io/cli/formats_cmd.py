"""``animus3d formats``: the format table, with each format's reader and writer options."""

from __future__ import annotations

import argparse
import importlib.util
import textwrap

from ..registry import FORMATS, FormatEntry


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """``animus3d formats`` takes no arguments."""
    del parser


def option_lines(entry: FormatEntry) -> list[str]:
    """Indented lines listing ``entry``'s writer options (``--option``) and reader options (``load()``).

    One line per option: ``name (type, default value): description``, from the options dataclass.
    """
    lines = []
    for role, label in (
        ("write", "write options (convert --option KEY=VALUE, save(..., KEY=VALUE))"),
        ("read", "read options (load(..., KEY=VALUE); every format also takes to_frame=CODE|source)"),
    ):
        cls = entry.options_class(role)
        specs = [] if cls is None else cls.specs()
        lines.append(f"    {label}:" + ("" if specs else " none"))
        for spec in specs:
            text = f"{spec}" + (f": {spec.doc}" if spec.doc else "")
            lines += textwrap.wrap(
                text, width=100, initial_indent=" " * 6, subsequent_indent=" " * 10, break_on_hyphens=False
            )
    return lines


def run(args: argparse.Namespace) -> int:
    """Print one line per format (name, suffixes, whether its libraries import, description), then its options."""
    del args
    for e in FORMATS:
        missing = [lib for lib in e.requires if importlib.util.find_spec(lib) is None]
        state = "ok" if not missing else f"missing {', '.join(missing)} (pip install 'animus3d[{e.extra}]')"
        suffixes = ", ".join(s for s in e.suffixes if s) + (" or a folder" if e.directory else "")
        print(f"{e.name:<13} {suffixes:<32} {state:<10} {e.description}")
        for line in option_lines(e):
            print(line)
    return 0
