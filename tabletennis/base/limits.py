"""The ranges every count and every written number must keep, checked before any work.

A count is refused up front when its run cannot finish or cannot fit in memory: ``MAX_COUNT``
bounds every count (episodes, iterations, batch sizes), and ``check_memory`` compares what the
episodes held in memory need with what the machine has. A number the project writes must be one it
can read back: ``check_finite_weights`` refuses weights that are not finite or beyond
``MAX_WEIGHT``, and ``strict_json`` writes strict JSON only (NaN and infinities become null).
``display_path`` spells a file name that is not valid UTF-8 so that it can be printed.
"""

from __future__ import annotations

import json
import math
import os
from typing import Any

from tabletennis.base.errors import UsageError

#: The largest count (episodes, iterations, a batch) a run accepts. At the simulator's few
#: thousand episodes a second on one machine, 10¹¹ episodes take more than a year: a larger
#: count is a typo, refused up front. (The memory the episodes need is checked too.)
MAX_COUNT = 10**11
#: The largest magnitude of a gating weight that is written: the largest a policy file may hold
#: (``GatingPolicy`` refuses more), so a learner never writes weights the project cannot read.
MAX_WEIGHT = 1e100
#: Bytes held in memory per played episode per feature (features, primitive, log π, reward,
#: outcome): an evaluation or a training iteration keeps these for all of its episodes.
BYTES_PER_EPISODE_FEATURE = 8
BYTES_PER_EPISODE = 64


def check_count(value: Any, label: str, *, low: int = 1, high: int = MAX_COUNT) -> int:
    """``value`` as an ``int`` in [low, high], else ``UsageError`` naming ``label``."""
    if isinstance(value, bool) or not isinstance(value, int) or not low <= value <= high:
        raise UsageError(f"{label} must be an integer from {low} to {high}, got {value!r}")
    return value


def check_range(value: Any, label: str, low: float, high: float, *, open_low: bool = True) -> float:
    """``value`` as a finite ``float`` in (low, high] (or [low, high]), else ``UsageError``."""
    try:
        number = float(value)
    except (TypeError, ValueError):
        raise UsageError(f"{label} must be a number, got {value!r}") from None
    above = number > low if open_low else number >= low
    if not (math.isfinite(number) and above and number <= high):
        bracket = "(" if open_low else "["
        raise UsageError(f"{label} must be in {bracket}{low:g}, {high:g}], got {value!r}")
    return number


def available_memory() -> float | None:
    """The bytes of physical memory available now (None where the system does not say)."""
    try:
        return float(os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE"))
    except (ValueError, OSError, AttributeError):
        return None


def check_memory(needed: float, what: str, limit_hint: str) -> None:
    """Raise ``UsageError`` before allocating when ``needed`` bytes exceed the available memory.

    Args:
        needed: estimated bytes.
        what: what needs it (e.g. ``"--episodes 1000000"``).
        limit_hint: what sets the need, for the message (e.g. the memory per episode).
    """
    available = available_memory()
    if available is not None and needed > available:
        raise UsageError(
            f"{what} needs about {needed / 1e9:.3g} GB of memory, {available / 1e9:.3g} GB are "
            f"available ({limit_hint})"
        )


def episode_bytes(feature_dim: int) -> int:
    """Bytes held in memory per played episode of a gating with ``feature_dim`` features."""
    return BYTES_PER_EPISODE + BYTES_PER_EPISODE_FEATURE * int(feature_dim)


def check_episodes(episodes: int, feature_dim: int, what: str) -> None:
    """Refuse, before any work, a count of episodes over ``MAX_COUNT`` or the available memory.

    Args:
        episodes: the episodes whose records are held at once.
        feature_dim: the gating's feature dimension D.
        what: what sets the count, for the message (e.g. ``"--episodes 10000"``).
    """
    if episodes > MAX_COUNT:
        raise UsageError(f"{what}: at most {MAX_COUNT} episodes are held at once, got {episodes}")
    per = episode_bytes(feature_dim)
    check_memory(per * float(episodes), what, f"about {per} bytes per episode")


def check_finite_weights(weights: Any, what: str) -> None:
    """Raise ``UsageError`` unless every weight is finite and at most ``MAX_WEIGHT`` in magnitude.

    A learner whose meta-parameters make it diverge must stop with this message, never write a
    policy that ``evaluate`` refuses.
    """
    import numpy as np

    array = np.asarray(weights, dtype=float)
    if not np.all(np.isfinite(array)):
        raise UsageError(f"{what} diverged: its weights are not finite (lower the step size)")
    largest = float(np.max(np.abs(array))) if array.size else 0.0
    if largest > MAX_WEIGHT:
        raise UsageError(
            f"{what} diverged: a weight of magnitude {largest:.3g} exceeds {MAX_WEIGHT:g} "
            "(lower the step size or raise the temperature)"
        )


def json_safe(value: Any) -> Any:
    """``value`` with every NaN or infinite float (also in NumPy scalars and arrays) as None."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: json_safe(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [json_safe(v) for v in value]
    tolist = getattr(value, "tolist", None)  # NumPy scalars and arrays
    if tolist is not None and not isinstance(value, str | bytes):
        return json_safe(tolist())
    return value


def strict_json(value: Any, **kwargs: Any) -> str:
    """``json.dumps`` that writes strict JSON: NaN and infinities become null, never ``NaN``."""
    return json.dumps(json_safe(value), allow_nan=False, **kwargs)


def display_path(path: str | os.PathLike) -> str:
    """A path as printable text: bytes that are not UTF-8 shown as backslash escapes."""
    text = os.fspath(path)
    try:
        text.encode("utf-8")
    except UnicodeEncodeError:
        return os.fsencode(text).decode("utf-8", "backslashreplace")
    return text


def check_utf8_path(path: str | os.PathLike, option: str) -> None:
    """Raise ``UsageError`` when a file name is not valid UTF-8 (a viewer could not name it)."""
    try:
        os.fspath(path).encode("utf-8")
    except UnicodeEncodeError:
        raise UsageError(
            f"{option} {display_path(path)}: the name is not valid UTF-8; choose another name"
        ) from None
