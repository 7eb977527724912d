"""Command-line options declared on the config dataclasses themselves: one place for defaults.

A config field that the command line offers carries ``metadata=option(help, ...)``; the CLI
builds its ``--flag`` from the field (name, type, default, help) with
``tabletennis.cli.common.add_config_arguments`` and reads it back with
``config_kwargs``, so a default or a help text is written once, on the field.
"""

from __future__ import annotations

from typing import Any

#: Key of the option description in a dataclass field's metadata.
OPTION = "cli_option"


def option(
    help: str,  # noqa: A002 - the argparse name
    *,
    check: str | None = None,
    metavar: str | None = None,
    kind: type | None = None,
    choices: tuple[str, ...] | None = None,
) -> dict[str, Any]:
    """Field metadata that offers the field as a command-line option.

    Args:
        help: one line for ``--help`` (the default is appended).
        check: ``"positive"`` or ``"non-negative"``: the parser's range check (a bad value is
            a one-line usage error naming the flag).
        metavar: the value's name in ``--help``.
        kind: the value's type when the annotation does not say it simply (``float | None``).
        choices: the values the option accepts (argparse ``choices``), if restricted.

    Returns:
        The metadata mapping for ``dataclasses.field(metadata=...)``.
    """
    if check not in (None, "positive", "non-negative"):
        raise ValueError(f"unknown check {check!r}")
    return {
        OPTION: {"help": help, "check": check, "metavar": metavar, "kind": kind, "choices": choices}
    }
