"""ProcessBackend: worker processes on this machine play the local outcomes, bit for bit."""

from __future__ import annotations

import numpy as np
import pytest

from tabletennis.base.errors import UsageError
from tabletennis.cli.common import backend_from_args
from tabletennis.runs.backends import EpisodeBatch, LocalBackend, ProcessBackend
from tabletennis.runs.options import EpisodeOptions


@pytest.fixture(scope="module")
def library():
    from tabletennis.primitives.library import default_library

    return default_library()


@pytest.fixture(scope="module")
def workers():
    backend = ProcessBackend(workers=2)
    try:
        yield backend
    finally:
        backend.close()


def _assert_same(a, b):
    assert len(a) == len(b)
    for name in ("label", "landing_point", "hit_time", "min_paddle_distance"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))  # NaN equals NaN


def test_workers_play_the_local_outcomes_whole_batches_or_split(library, workers):
    from tabletennis.policy.gating import initial_policy
    from tabletennis.runs.evaluation import evaluate
    from tabletennis.stimulus.launcher import launch

    rng = np.random.default_rng([7, 0])
    incoming = launch("default", 9, rng)
    indices = rng.integers(0, len(library), 9)
    head, tail = slice(0, 5), slice(5, 9)
    batches = [
        EpisodeBatch(incoming.balls.subset(head), indices[head], incoming.stimulus.subset(head)),
        EpisodeBatch(incoming.balls.subset(tail), indices[tail], None),  # predicted there
    ]
    local = LocalBackend(threads=1).play_batches(library, batches)
    done = []
    remote = workers.play_batches(library, batches, progress=lambda d, t, i: done.append((d, t)))
    for a, b in zip(local, remote, strict=True):
        _assert_same(a, b)
    assert sorted(done) == [(1, 2), (2, 2)]
    # one batch, fewer batches than workers: split between them, reassembled in order
    whole = EpisodeBatch(incoming.balls, indices, incoming.stimulus)
    (split,) = workers.play_batches(library, [whole])
    _assert_same(split, LocalBackend(threads=1).play_batches(library, [whole])[0])
    # a whole evaluation: the same report (only the timings differ)
    policy = initial_policy("uniform", library)  # varied outcomes
    kw = dict(episodes=12, library=library, seed=3, options=EpisodeOptions(batch_size=5))
    drop = {"seconds": 0, "episodes_per_second": 0}
    ours = evaluate(policy, backend=workers, **kw).to_dict() | drop
    assert ours == evaluate(policy, backend=LocalBackend(threads=1), **kw).to_dict() | drop
    assert 0 < ours["successes"] < 12  # not vacuous: a uniform choice returns some, not all


def test_a_worker_error_reaches_the_caller(library, workers):
    from tabletennis.stimulus.launcher import launch

    incoming = launch("default", 2, np.random.default_rng(1))
    bad = EpisodeBatch(incoming.balls, np.array([0, len(library) + 5]), incoming.stimulus)
    with pytest.raises(ValueError, match="primitive index out of range"):
        workers.play_batches(library, [bad, bad])


def test_the_cli_names_the_process_backend():
    import argparse

    args = argparse.Namespace(backend="processes", workers=3, threads=2, address=None)
    backend = backend_from_args(args)
    assert isinstance(backend, ProcessBackend)
    assert (backend.workers, backend.threads_per_worker, backend.batches_per_round) == (3, 2, 6)
    backend.close()  # never started: nothing to stop
    with pytest.raises(UsageError, match="--workers needs --backend processes"):
        backend_from_args(argparse.Namespace(backend="local", workers=2, threads=None))
    with pytest.raises(ValueError):
        ProcessBackend(workers=0)


def test_peak_memory_counts_the_child_processes(tmp_path):
    import json
    import subprocess
    import sys
    from pathlib import Path

    script = Path(__file__).resolve().parents[1] / "scripts" / "peak_memory.py"
    # a parent holding ~40 MB whose child holds ~80 MB: the tree's peak holds both
    child = "x = bytearray(80_000_000); import time; time.sleep(1.5)"
    parent = (
        f"import subprocess, sys; y = bytearray(40_000_000); "
        f"subprocess.run([sys.executable, '-c', {child!r}], check=True)"
    )
    done = subprocess.run(
        [sys.executable, str(script), "--interval", "0.1", "--", sys.executable, "-c", parent],
        capture_output=True,
        text=True,
        check=True,
    )
    report = json.loads(done.stderr.strip().splitlines()[-1])
    assert report["returncode"] == 0 and report["most_processes"] >= 2
    assert report["peak_rss_mb_tree"] > 110 and 35 < report["peak_rss_mb_main"] < 100
