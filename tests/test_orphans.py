"""Worker processes die with their parent, whatever kills it (SIGKILL, SIGTERM).

A middle process starts a ``ProcessPoolExecutor`` the way ``ProcessBackend`` does (spawn,
``die_with_parent``) and hands its worker a task that sleeps for a minute; the middle process is
killed, and the worker must be gone within seconds, not when its task ends. Without the
initializer the same worker outlives its parent (the control case), so the test can fail.
"""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytestmark = pytest.mark.skipif(not Path("/proc").is_dir(), reason="needs /proc")

MIDDLE = r"""
import multiprocessing, os, sys, time
from concurrent.futures import ProcessPoolExecutor
from tabletennis.base.processes import die_with_parent

if __name__ == "__main__":
    guard = sys.argv[1] == "guarded"
    pool = ProcessPoolExecutor(
        1,
        mp_context=multiprocessing.get_context("spawn"),
        initializer=die_with_parent if guard else None,
        initargs=(os.getpid(),) if guard else (),
    )
    pid = pool.submit(os.getpid).result()
    pool.submit(time.sleep, 60)
    print(pid, flush=True)
    time.sleep(60)
"""


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


def _worker_after_killing_its_parent(tmp_path: Path, mode: str, sig: int) -> bool:
    script = tmp_path / "middle.py"
    script.write_text(MIDDLE)
    middle = subprocess.Popen([sys.executable, str(script), mode], stdout=subprocess.PIPE)
    worker = int(middle.stdout.readline())
    try:
        time.sleep(0.5)  # the worker is inside its minute-long task
        os.kill(middle.pid, sig)
        middle.wait(timeout=30)
        deadline = time.monotonic() + 5
        while time.monotonic() < deadline and _alive(worker):
            time.sleep(0.1)
        return _alive(worker)
    finally:
        for pid in (middle.pid, worker):
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass


@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGTERM])
def test_a_guarded_worker_dies_with_its_killed_parent(tmp_path, sig):
    assert not _worker_after_killing_its_parent(tmp_path, "guarded", sig)


def test_an_unguarded_worker_outlives_its_parent(tmp_path):
    assert _worker_after_killing_its_parent(tmp_path, "unguarded", signal.SIGKILL)


def test_the_process_backend_guards_its_workers():
    from tabletennis.runs.backends import ProcessBackend

    pool = ProcessBackend(workers=1).pool()
    try:
        assert pool._initializer.__name__ == "die_with_parent"
        assert pool._initargs == (os.getpid(),)
    finally:
        pool.shutdown()
