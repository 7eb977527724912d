"""Worker processes that die with the process that started them, whatever kills it.

A pool's workers outlive a parent that is killed (SIGKILL) or terminated (SIGTERM, which
Python does not turn into an exception): they keep running, and keep the parent's standard
output open, so ``tabletennis evaluate --backend processes ... | cat`` would never end.
``die_with_parent`` is a pool initializer: on Linux it asks the kernel to send the worker
SIGKILL when its parent dies (``prctl(PR_SET_PDEATHSIG)``); everywhere, a daemon thread polls
the parent's pid and exits the worker once it has changed (the parent is gone).
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os
import signal
import sys
import threading
import time

#: ``PR_SET_PDEATHSIG`` of <linux/prctl.h>.
_PR_SET_PDEATHSIG = 1
#: Seconds between two looks at the parent's pid.
POLL_SECONDS = 0.5


def _parent_death_signal() -> bool:
    """Ask Linux to SIGKILL this process when its parent dies; False where that is not there."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
        return libc.prctl(_PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0) == 0
    except (OSError, AttributeError):
        return False


def _watch(parent: int) -> None:
    while os.getppid() == parent:
        time.sleep(POLL_SECONDS)
    os._exit(1)


def die_with_parent(parent: int) -> None:
    """Pool initializer: end this worker when the process ``parent`` (its starter) dies.

    Args:
        parent: the starting process's pid (``os.getpid()`` there, passed as ``initargs``).
    """
    _parent_death_signal()
    if os.getppid() != parent:  # the parent died before the signal was armed
        os._exit(1)
    threading.Thread(target=_watch, args=(parent,), daemon=True, name="parent-watch").start()
