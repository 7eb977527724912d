"""Checks of the JSON files the project reads (policy, library, balls, checkpoint), in one place.

A hand-edited file must fail with one line naming the file and the field at fault, never with a
traceback deep in NumPy: ``parse_json`` turns nesting too deep to parse into a usage error (no
``RecursionError``; fields are then checked level by level to the depth they must have), and the
``require_*`` helpers check one field's type, shape and finiteness (JSON numbers only: a string
``"1.0"`` or ``true`` is not a number). Every failure is a ``tabletennis.base.errors.UsageError``.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from tabletennis.base.errors import UsageError


def parse_json(text: str, source: str) -> Any:
    """Parse JSON text; nesting deeper than the interpreter's recursion limit is bad input.

    Raises:
        json.JSONDecodeError: not JSON (the caller words its own message for that).
        UsageError: nested too deeply to parse (instead of ``RecursionError``).
    """
    try:
        return json.loads(text)
    except RecursionError:
        raise UsageError(f"{source} is malformed: nested too deeply") from None


def is_json_number(value: Any) -> bool:
    """Whether ``value`` is a parsed JSON number (not a bool, not a string)."""
    return isinstance(value, int | float) and not isinstance(value, bool)


def require_number(
    value: Any,
    field: str,
    source: str,
    *,
    low: float | None = None,
    positive: bool = False,
    integer: bool = False,
) -> float:
    """A finite JSON number (an ``int`` if ``integer``), optionally ``> 0`` or ``>= low``."""
    kind = "an integer" if integer else "a finite number"
    if not is_json_number(value) or (integer and not isinstance(value, int)):
        raise UsageError(f"{source} is malformed: field {field!r} must be {kind}, got {value!r}")
    if not math.isfinite(value):
        raise UsageError(f"{source} is malformed: field {field!r} must be finite, got {value!r}")
    if positive and not value > 0:
        raise UsageError(f"{source} is malformed: field {field!r} must be > 0, got {value!r}")
    if low is not None and value < low:
        raise UsageError(f"{source} is malformed: field {field!r} must be >= {low}, got {value!r}")
    return value


def require_array(
    value: Any,
    field: str,
    source: str,
    shape: Sequence[int | None],
    *,
    max_abs: float | None = None,
    integer: bool = False,
) -> np.ndarray:
    """A nested list of finite JSON numbers of ``shape`` (``None``: any length) as an array.

    Args:
        value: the parsed JSON value.
        field: the field's name, for the message.
        source: the file, for the message.
        shape: the expected shape; its length is the nesting depth.
        max_abs: the largest magnitude allowed (e.g. weights whose logits must stay finite).
        integer: the entries must be integers.
    """

    def bad(why: str) -> UsageError:
        return UsageError(f"{source} is malformed: field {field!r} {why}")

    def walk(node: Any, level: int) -> None:
        if level == len(shape):
            if not is_json_number(node) or (integer and not isinstance(node, int)):
                raise bad(f"must hold {'integers' if integer else 'numbers'}, found {node!r:.40}")
            return
        if not isinstance(node, list):
            raise bad(f"must be a {len(shape) - level}-level list of numbers, found {node!r:.40}")
        want = shape[level]
        if want is not None and len(node) != want:
            raise bad(f"must have {want} entries at level {level + 1}, found {len(node)}")
        for child in node:
            walk(child, level + 1)

    walk(value, 0)
    try:
        array = np.asarray(value, dtype=np.int64 if integer else float)
    except (ValueError, OverflowError):
        array = None
    if array is None or array.ndim != len(shape):
        raise bad(f"must be a rectangular array of shape {tuple(shape)}")
    if not np.all(np.isfinite(array)):
        raise bad("contains NaN or infinity")
    if max_abs is not None and array.size and float(np.max(np.abs(array))) > max_abs:
        raise bad(f"has entries of magnitude over {max_abs:g}")
    return array


def require_mapping(value: Any, field: str, source: str) -> dict[str, Any]:
    """A JSON object."""
    if not isinstance(value, dict):
        raise UsageError(
            f"{source} is malformed: field {field!r} must be an object, got {type(value).__name__}"
        )
    return value


def require_list(value: Any, field: str, source: str) -> list[Any]:
    """A JSON list."""
    if not isinstance(value, list):
        raise UsageError(
            f"{source} is malformed: field {field!r} must be a list, got {type(value).__name__}"
        )
    return value
