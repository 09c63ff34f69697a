"""``animus3d formats``: the format table."""

from __future__ import annotations

import argparse
import importlib.util

from ..registry import FORMATS


def add_arguments(parser: argparse.ArgumentParser) -> None:
    del parser


def run(args: argparse.Namespace) -> int:
    del args
    for e in FORMATS:
        missing = [lib for lib in e.requires if importlib.util.find_spec(lib) is None]
        state = "ok" if not missing else f"missing {', '.join(missing)} (pip install 'animus3d[{e.extra}]')"
        suffixes = ", ".join(s for s in e.suffixes if s) + (" or a folder" if e.directory else "")
        print(f"{e.name:<13} {suffixes:<32} {state:<10} {e.description}")
    return 0
