"""How this process runs MuJoCo: one thread per core, and MuJoCo's warnings caught, not printed."""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator

import mujoco


def default_threads() -> int:
    """One thread per core this process may run on."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


@contextlib.contextmanager
def capture_mujoco_warnings() -> Iterator[list[str]]:
    """Collect MuJoCo's warnings in a list instead of printing and logging them.

    MuJoCo reports an unstable simulation (NaN, Inf or huge qpos, qvel or qacc, after which it
    resets the data) through ``mju_warning``, which by default prints to stderr and appends to
    ``MUJOCO_LOG.TXT`` in the working directory. Inside this context the messages (also those
    from rollout threads) go to the yielded list; the handler is process-wide and the previous
    one is restored on exit.
    """
    messages: list[str] = []
    previous = mujoco.get_mju_user_warning()
    mujoco.set_mju_user_warning(messages.append)
    try:
        yield messages
    finally:
        mujoco.set_mju_user_warning(previous)
