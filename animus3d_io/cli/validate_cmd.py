"""``animus3d validate FILE``: exit 0 when valid, 1 with located messages otherwise."""

from __future__ import annotations

import argparse
from pathlib import Path

from ..api import load
from ..errors import FormatError, Problem
from ..isolation import contain
from ..registry import by_name, detect_for_reading
from ..validate import validate


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("file", type=Path, help="a file or PLY-sequence folder")
    parser.add_argument("--format", help="skip detection and read as this format")
    parser.add_argument("--warnings-as-errors", action="store_true", help="fail on warnings too")


def _problem(exc: FormatError) -> Problem:
    return Problem(exc.attribute or exc.element or "file", exc.index, exc.value, exc.reason)


def check_file(path: Path, format: str | None = None) -> list[Problem]:
    """Every problem in a file: the format's own checks, then the asset's semantic checks.

    A file the format's checks or its reader cannot get through gives a located problem, never an
    exception; only a missing file raises.
    """
    entry = by_name(format) if format else detect_for_reading(path)
    module = entry.load_module()
    problems: list[Problem] = []
    file_check = getattr(module, "validate_file", None)
    if file_check is not None:
        try:
            problems += list(file_check(path))
        except FormatError as exc:
            return [_problem(exc)]
        except RuntimeError as exc:  # a library's own error (pxr.Tf.ErrorException) or a RecursionError
            return [
                Problem(
                    "file",
                    None,
                    None,
                    f"the {entry.name} checks failed: {type(exc).__name__}: {' '.join(str(exc).split())[:300]}",
                )
            ]
    if any(p.severity == "error" for p in problems):
        return problems
    try:
        asset = load(path, format=entry.name)
    except FormatError as exc:
        return problems + [_problem(exc)]
    return problems + validate(asset)


def run(args: argparse.Namespace) -> int:
    entry = by_name(args.format) if args.format else detect_for_reading(args.file)
    problems = contain(entry.name, args.file, check_file, args.file, entry.name)
    errors = [p for p in problems if p.severity == "error"]
    warnings = [p for p in problems if p.severity != "error"]
    for p in problems:
        print(f"{args.file}: {p}")
    failed = bool(errors) or (args.warnings_as_errors and bool(warnings))
    verdict = "INVALID" if failed else "valid"
    print(f"{args.file}: {verdict} ({len(errors)} error(s), {len(warnings)} warning(s))")
    return 1 if failed else 0
