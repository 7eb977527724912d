"""Run a command and report the peak resident memory of it and of all its child processes.

``/usr/bin/time -v`` reports the largest single process; a run on worker processes
(``--backend processes``) needs the sum over the whole process tree, sampled from ``/proc``
(Linux) every ``--interval`` seconds while the command runs.

    python scripts/peak_memory.py [--interval 0.5] -- tabletennis evaluate --episodes 100000 ...

Prints one JSON line on standard error after the command's own output: the peak of the tree's
summed resident memory, the peak of the command's own process, the wall time and the exit code
(also this script's exit code).
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import time
from pathlib import Path

from tabletennis.base.limits import strict_json


def children(pid: int) -> list[int]:
    """The direct children of ``pid`` (from ``/proc/PID/task/*/children``)."""
    kids = []
    for task in Path(f"/proc/{pid}/task").glob("*"):
        try:
            kids += [int(x) for x in (task / "children").read_text().split()]
        except OSError:
            continue
    return kids


def resident_mb(pid: int) -> float:
    """Resident memory of one process in MB (0 once it has exited)."""
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    except OSError:
        pass
    return 0.0


def tree(pid: int) -> list[int]:
    """``pid`` and all its descendants."""
    found, todo = [], [pid]
    while todo:
        p = todo.pop()
        found.append(p)
        todo += children(p)
    return found


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--interval", type=float, default=0.5, help="seconds between samples")
    parser.add_argument("command", nargs=argparse.REMAINDER, help="the command, after --")
    args = parser.parse_args()
    command = args.command[1:] if args.command[:1] == ["--"] else args.command
    if not command:
        parser.error("no command given")
    start = time.perf_counter()
    proc = subprocess.Popen(command)
    peak_tree = peak_main = 0.0
    most_processes = 1
    while proc.poll() is None:
        pids = tree(proc.pid)
        sizes = [resident_mb(p) for p in pids]
        peak_tree = max(peak_tree, sum(sizes))
        peak_main = max(peak_main, sizes[0])
        most_processes = max(most_processes, len(pids))
        time.sleep(args.interval)
    report = {
        "peak_rss_mb_tree": round(peak_tree, 1),
        "peak_rss_mb_main": round(peak_main, 1),
        "most_processes": most_processes,
        "wall_s": round(time.perf_counter() - start, 1),
        "returncode": proc.returncode,
        "command": command,
    }
    print(strict_json(report), file=sys.stderr)
    return proc.returncode


if __name__ == "__main__":
    sys.exit(main())
