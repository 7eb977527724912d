"""The command line's input checks for the scripts in ``scripts/``: the same types and exit codes.

A script builds its parser with ``ScriptParser`` (a bad option is one line and exit 2), takes
its counts, numbers and outputs with the types below (each refuses a bad value while parsing,
before any work: a count of 0, an ``--out`` that is a file or unwritable, a JSON file nested too
deeply), and runs its ``main`` with ``run_script``, which reports a ``UsageError`` or a file the
system refused as one line and exit 2, as ``tabletennis`` does.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable, Sequence
from pathlib import Path

from tabletennis.base.errors import UsageError
from tabletennis.base.files import check_writable_folder
from tabletennis.base.limits import check_utf8_path, display_path
from tabletennis.base.schema import parse_json
from tabletennis.cli.common import (
    MAX_THREADS,
    bounded_float,
    bounded_int,
    check_output_file,
    non_negative_float,
    non_negative_int,
    output_path,
    positive_float,
    positive_int,
)

__all__ = [
    "ScriptParser",
    "bounded_float",
    "bounded_int",
    "json_file",
    "non_negative_float",
    "non_negative_int",
    "output_file",
    "output_folder",
    "positive_float",
    "positive_int",
    "run_script",
    "workers",
]

#: Exit code of bad input (as ``tabletennis``).
EXIT_USAGE = 2

#: ``--workers N``: worker processes, 1 to ``MAX_THREADS``.
workers = bounded_int(1, MAX_THREADS)


class ScriptParser(argparse.ArgumentParser):
    """An argument parser whose errors are one line on stderr and exit code 2."""

    def error(self, message: str) -> None:  # noqa: D102
        self.exit(EXIT_USAGE, f"{self.prog}: error: {message}\n")


def _usage(check: Callable[[], None]) -> None:
    """Run ``check``; its ``UsageError`` becomes argparse's (one line naming the option)."""
    try:
        check()
    except UsageError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def output_folder(text: str) -> Path:
    """An argparse type: a folder to write into (created later); not a file, writable now."""
    path = output_path(text)
    if path.exists() and not path.is_dir():
        raise argparse.ArgumentTypeError(f"{display_path(path)} is a file, not a folder")
    blocking = next((p for p in path.parents if p.exists() and not p.is_dir()), None)
    if blocking is not None:
        raise argparse.ArgumentTypeError(f"cannot create {path}: {blocking} is a file")
    _usage(lambda: check_writable_folder(path, str(path)))
    return path


def output_file(text: str) -> Path:
    """An argparse type: a file to write (a writable folder, not a folder itself)."""
    path = output_path(text)
    _usage(lambda: check_output_file(path, "the file"))
    return path


def json_file(text: str) -> Path:
    """An argparse type: a readable JSON file holding an object (nesting checked)."""
    path = Path(text)
    _usage(lambda: check_utf8_path(path, "the file"))
    try:
        doc = parse_json(path.read_text(), str(path))
    except UsageError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    except OSError as exc:
        raise argparse.ArgumentTypeError(f"{path}: {exc.strerror or exc}") from None
    except (json.JSONDecodeError, UnicodeDecodeError):
        raise argparse.ArgumentTypeError(f"{path} is not JSON") from None
    if not isinstance(doc, dict):
        raise argparse.ArgumentTypeError(f"{path} must hold a JSON object")
    return path


def add_entropy_loss_argument(parser: argparse.ArgumentParser) -> None:
    """Add ``--entropy-loss NATS``: the entropy bound of REPS policy iteration (default none)."""
    parser.add_argument(
        "--entropy-loss",
        type=non_negative_float,
        default=None,
        metavar="NATS",
        help="REPS entropy bound: the largest drop of the policy's mean entropy per update "
        "(default: none)",
    )


def run_script(main: Callable[..., int | None], argv: Sequence[str] | None = None) -> int:
    """Run a script's ``main`` (with ``argv`` if given); bad input is one line and exit 2.

    A ``UsageError``, or an ``OSError`` naming a file, is printed as ``NAME: error: ...`` on
    stderr; any other exception is a bug and keeps its traceback.
    """
    name = Path(sys.argv[0]).name or "script"
    try:
        code = main() if argv is None else main(list(argv))
    except UsageError as exc:
        print(f"{name}: error: {str(exc).splitlines()[0]}", file=sys.stderr)
        return EXIT_USAGE
    except OSError as exc:
        if exc.filename is None:
            raise
        print(f"{name}: error: {display_path(exc.filename)}: {exc.strerror}", file=sys.stderr)
        return EXIT_USAGE
    return int(code or 0)
