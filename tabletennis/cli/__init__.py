"""The ``tabletennis`` command line: a thin dispatcher over ``tabletennis.cli``.

Every sub-command has ``--help``, ``--seed`` and ``--json``. Bad input (a
``tabletennis.base.errors.UsageError``, or a file the system cannot open) is reported as one line on
stderr with exit code 2. Anything else is a bug: it exits with code 1 and its traceback on
stderr (never disguised as a usage error).

Standard output that cannot take the output ends quietly: a broken pipe (``tabletennis evaluate
--json | head -c 0``) exits with 0, as Unix tools do; a closed or unwritable one (``>&-``,
``>/dev/full``) is one line on stderr and exit 2.
"""

from __future__ import annotations

import argparse
import logging
import os
import sys
import traceback
from collections.abc import Sequence

from tabletennis import __version__
from tabletennis.base.errors import WARNINGS_LOGGER, StdoutError, UsageError
from tabletennis.cli import evaluate, library, oracle, record, render, replay, train
from tabletennis.cli.common import non_negative_int

#: The sub-command modules, in the order ``--help`` lists them.
COMMANDS = (library, oracle, evaluate, train, record, replay, render)
#: Exit codes: success, an internal error (a bug), bad input, interrupted (as a shell reports it).
EXIT_OK, EXIT_INTERNAL, EXIT_USAGE, EXIT_INTERRUPTED = 0, 1, 2, 130


class _Parser(argparse.ArgumentParser):
    """An argument parser whose errors are one line and exit code 2."""

    def error(self, message: str) -> None:  # noqa: D102
        self.exit(EXIT_USAGE, f"{self.prog}: error: {message}\n")


def build_parser() -> argparse.ArgumentParser:
    """Build the top-level parser with one sub-parser per command."""
    parser = _Parser(
        prog="tabletennis",
        description="Robot table tennis in MuJoCo: primitives, a gating network and REPS.",
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    subparsers = parser.add_subparsers(
        dest="command", required=True, parser_class=_Parser, metavar="COMMAND"
    )
    for module in COMMANDS:
        sub = subparsers.add_parser(module.NAME, help=module.HELP, description=module.HELP)
        sub.add_argument("--seed", type=non_negative_int, default=0, help="random seed (default 0)")
        sub.add_argument(
            "--json", action="store_true", help="print one JSON object on stdout and nothing else"
        )
        module.add_arguments(sub)
        sub.set_defaults(_run=module.run)
    return parser


def _input_error(exc: BaseException) -> str | None:
    """The one-line message of an error caused by the user's input, or None for a bug."""
    if isinstance(exc, UsageError):
        return str(exc).splitlines()[0] if str(exc) else "bad input"
    if isinstance(exc, OSError) and exc.filename is not None:  # a file the system refused
        return f"{exc.filename}: {exc.strerror or type(exc).__name__}"
    return None


class _GuardedStdout:
    """Standard output whose failed writes raise ``StdoutError`` (a broken pipe stays itself)."""

    def __init__(self, stream) -> None:
        self._stream = stream

    def _guard(self, method: str, *args):
        try:
            return getattr(self._stream, method)(*args)
        except BrokenPipeError:
            raise
        except (OSError, ValueError) as exc:  # ValueError: the stream was closed
            raise StdoutError(getattr(exc, "strerror", None) or str(exc)) from exc

    def write(self, text: str) -> int:  # noqa: D102
        return self._guard("write", text)

    def flush(self) -> None:  # noqa: D102
        self._guard("flush")

    def __getattr__(self, name: str):
        return getattr(self._stream, name)


def _flush_stdout() -> None:
    """Flush standard output; a failure becomes ``BrokenPipeError`` or ``StdoutError``."""
    if sys.stdout is None:
        return
    try:
        sys.stdout.flush()
    except BrokenPipeError:
        raise
    except (OSError, ValueError) as exc:  # ValueError: the stream was closed
        raise StdoutError(getattr(exc, "strerror", None) or str(exc)) from exc


def _silence_stdout() -> None:
    """Point stdout at /dev/null so that the interpreter's exit flush cannot fail again."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)
    except (OSError, ValueError, AttributeError):
        pass
    sys.stdout = open(os.devnull, "w")  # noqa: SIM115 - lives until the exit


def _show_warnings() -> None:
    """Print ``tabletennis.base.errors.warn`` messages as one line each on stderr."""
    logger = logging.getLogger(WARNINGS_LOGGER)
    if not logger.handlers:
        handler = logging.StreamHandler()  # sys.stderr at the time of each message
        handler.setFormatter(logging.Formatter("tabletennis: warning: %(message)s"))
        logger.addHandler(handler)
        logger.propagate = False


def _printable_names(stream) -> None:
    """Let ``stream`` print any file name: bytes that are not UTF-8 become backslash escapes."""
    try:
        stream.reconfigure(errors="backslashreplace")
    except (AttributeError, ValueError, OSError):  # not a text file of the io module
        pass


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; returns the process exit code."""
    _show_warnings()
    parser = build_parser()
    given = sys.argv[1:] if argv is None else list(argv)
    if not given:  # a bare ``tabletennis``: the usage and the commands, as a usage error
        parser.print_help(sys.stderr)
        print("\nrun 'tabletennis COMMAND --help' for a command's options", file=sys.stderr)
        return EXIT_USAGE
    args = parser.parse_args(given)
    if sys.stdout is None:  # started with stdout closed (``>&-``): found before any work
        print(f"{parser.prog} {args.command}: error: standard output is closed", file=sys.stderr)
        return EXIT_USAGE
    real_stdout = sys.stdout
    _printable_names(real_stdout)
    sys.stdout = _GuardedStdout(real_stdout)
    try:
        code = int(args._run(args) or EXIT_OK)
        _flush_stdout()
        return code
    except BrokenPipeError:  # the reader went away: end quietly, as Unix tools do
        _silence_stdout()
        return EXIT_OK
    except StdoutError as exc:
        _silence_stdout()
        print(
            f"{parser.prog} {args.command}: error: cannot write to standard output: {exc}",
            file=sys.stderr,
        )
        return EXIT_USAGE
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except Exception as exc:
        message = _input_error(exc)
        if message is None:
            traceback.print_exc()
            print(
                f"{parser.prog} {args.command}: internal error (a bug, please report it with the "
                "traceback above)",
                file=sys.stderr,
            )
            return EXIT_INTERNAL
        print(f"{parser.prog} {args.command}: error: {message}", file=sys.stderr)
        return EXIT_USAGE
    finally:
        if isinstance(sys.stdout, _GuardedStdout):
            sys.stdout = real_stdout
