"""Killed training runs: SIGKILL at seeded random moments, resume with ``--resume``, same result.

A run of ``tabletennis train`` is killed with SIGKILL again and again, each time resumed with
``--resume``, until it finishes; its ``metrics.jsonl`` (timings aside), ``policy.json`` and
per-iteration policies must then be identical, byte for byte, to those of an uninterrupted run
with the same seed. After every kill each checkpoint file present must load (``checkpoint.json``
as the resume reads it, ``metrics.jsonl`` line by line and consistent with it, every policy
file): none may ever be half-written.

The kills come at seeded random moments of two kinds: at a random time after the start, and at a
random one of the run's atomic writes, just before or just after its final rename (the moments a
non-atomic writer would leave a torn file). The fast tests run the real command line in
processes forked from a preloaded interpreter (``test_bad_input.ForkedCli``), on the synthetic
contextual bandit of ``test_evaluation`` instead of MuJoCo (the training loop, checkpoints and
REPS are the real ones); the slow test kills the real command line on the real simulator.
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from test_bad_input import ForkedCli

from tabletennis.cli.train import config_from_args
from tabletennis.learning.checkpoints import read_checkpoint
from tabletennis.learning.training import TIMING_KEYS
from tabletennis.policy.gating import GatingPolicy

#: Run in the fork server: children train on the synthetic bandit instead of the simulator.
_BANDIT = f"""
sys.path.insert(0, {str(Path(__file__).parent)!r})
from test_evaluation import FakeBackend, FakeLibrary, FakeSource
import tabletennis.runs.backends, tabletennis.learning.training
class _Backend(FakeBackend):
    def __init__(self, *args, **kwargs):
        super().__init__()
    def close(self):
        pass
tabletennis.runs.backends.LocalBackend = _Backend  # the commands import it from there when they run
tabletennis.learning.training._load_library = lambda config: FakeLibrary()
tabletennis.learning.training.BallSource = lambda *args, **kwargs: FakeSource()
"""

#: A tiny run: 8 iterations of 300 bandit episodes, re-using the previous iteration's samples
#: (so the checkpoint must carry the sample buffer too).
_ARGS = ["--init", "uniform", "--iterations", "8", "--episodes-per-iteration", "300",
         "--batch-size", "100", "--reuse", "1", "--reps-model", "none", "--epsilon", "0.4",
         "--seed", "11"]  # fmt: skip


def train_argv(out: str | Path, resume: bool = False) -> list[str]:
    """The command line of the test run writing to ``out``."""
    return ["train", *_ARGS, "--out", str(out), "--json"] + (["--resume"] if resume else [])


def _without_timings(path: Path) -> list[dict]:
    return [
        {k: v for k, v in json.loads(line).items() if k not in TIMING_KEYS}
        for line in path.read_text().splitlines()
    ]


def check_checkpoint_files(out: Path, argv: list[str]) -> int:
    """Every checkpoint file in ``out`` loads and they agree; returns the checkpointed iteration.

    Raises AssertionError (or the loader's ValueError) for a torn or inconsistent file.
    """
    from tabletennis.cli import build_parser

    done = 0
    if (out / "checkpoint.json").exists():
        config = config_from_args(build_parser().parse_args(argv))
        state = read_checkpoint(out, config)  # what --resume reads
        done = state.iteration
        assert [m["iteration"] for m in state.metrics] == list(range(done))
        if done:  # the checkpoint written before the first iteration only marks the run
            saved = GatingPolicy.load(out / "checkpoints" / f"policy_{done:04d}.json")
            assert np.array_equal(saved.weights, state.policy.weights)
    if (out / "metrics.jsonl").exists():
        lines = [json.loads(x) for x in (out / "metrics.jsonl").read_text().splitlines()]
        # metrics.jsonl is renamed into place just before checkpoint.json: one line ahead at most
        assert len(lines) in (done, done + 1)
        assert [m["iteration"] for m in lines] == list(range(len(lines)))
    for path in sorted((out / "checkpoints").glob("policy_*.json")):
        GatingPolicy.load(path)
    if (out / "policy.json").exists():
        GatingPolicy.load(out / "policy.json")
    return done


def assert_same_run(out: Path, reference: Path) -> None:
    """Final metrics (timings aside), final policy and per-iteration policies are identical."""
    assert _without_timings(out / "metrics.jsonl") == _without_timings(reference / "metrics.jsonl")
    assert (out / "policy.json").read_bytes() == (reference / "policy.json").read_bytes()
    names = sorted(p.name for p in (reference / "checkpoints").glob("policy_*.json"))
    assert sorted(p.name for p in (out / "checkpoints").glob("policy_*.json")) == names
    for name in names:
        a, b = out / "checkpoints" / name, reference / "checkpoints" / name
        assert a.read_bytes() == b.read_bytes(), name
    assert (out / "learning_curve.png").stat().st_size > 1000
    # the resumes removed the temporary files that kills left before a rename
    assert not list(out.rglob("*.tmp"))
    assert not (out / ".tabletennis.lock").exists()  # the lock is cleared on exit
    assert all(p.stat().st_mode & 0o044 == 0o044 for p in out.rglob("*.json"))  # readable


@pytest.fixture(scope="module")
def bandit(tmp_path_factory):
    """(fork server on the bandit, its folder, an uninterrupted run, (iterations', run's s))."""
    root = tmp_path_factory.mktemp("kill_resume")
    cli = ForkedCli(root, setup=_BANDIT)
    assert cli(["train", "--help"])[0] == 0  # waits for the server's imports
    t0 = time.perf_counter()
    rc, out, err = cli(train_argv("reference"))
    seconds = time.perf_counter() - t0
    assert rc == 0, err
    assert json.loads(out)["iterations"] == 8
    # the time spent in the iterations (the rest is start-up and the learning-curve figure)
    span = sum(m["seconds"] for m in map(json.loads, (root / "reference" / "metrics.jsonl").open()))
    yield cli, root, root / "reference", (span, seconds)
    cli.close()


def test_sigkill_at_random_atomic_writes_then_resume(bandit):
    """Kill before/after the k-th rename of a write (k seeded), resume each time: same run."""
    cli, root, reference, _ = bandit
    rng = np.random.default_rng(20261212)
    out = root / "killed_at_writes"
    kills = left_temporaries = 0
    for cycle in range(40):
        # each iteration renames 3 files (its policy, metrics.jsonl, checkpoint.json)
        k = int(rng.integers(1, 9))
        when = str(rng.choice(["before", "after"]))
        # a run killed before its first checkpoint holds no run yet: start it again
        argv = train_argv(out, resume=cycle > 0 and (out / "checkpoint.json").exists())
        rc, _, err = cli(argv, kill_at_replace=[k, when])
        if rc == 0:
            break
        assert rc == -9, err
        kills += 1
        check_checkpoint_files(out, argv)
        left_temporaries += len(list(out.rglob("*.tmp")))
    print(f"{kills} kills at atomic writes, {left_temporaries} temporary files left by them")
    assert kills >= 5 and left_temporaries > 0  # some kills came between a write and its rename
    assert_same_run(out, reference)


def test_sigkill_at_random_times_then_resume(bandit):
    """Kill at seeded random times during the run, resume each time: same run, files whole."""
    cli, root, reference, (span, seconds) = bandit
    rng = np.random.default_rng(7)
    out = root / "killed_at_times"
    kills, progress = 0, []
    for cycle in range(40):
        # a run killed before its first checkpoint holds no run yet: start it again
        argv = train_argv(out, resume=cycle > 0 and (out / "checkpoint.json").exists())
        # 6 kills, each at a random moment of the start-up or of the iterations still to play
        # with their checkpoint writes (about 60% of a run; the figure at the end takes most of
        # the rest)
        remaining = 0.6 * seconds * (1 - (progress[-1] if progress else 0) / 8)
        delay = float(rng.uniform(0.0, 1.0) * remaining) if kills < 6 else None
        rc, _, err = cli(argv, kill_after=delay)
        if rc == 0:
            break
        assert rc == -9, err
        kills += 1
        progress.append(check_checkpoint_files(out, argv))
    print(
        f"run {seconds:.2f} s (iterations {span:.2f} s), checkpointed after each kill: {progress}"
    )
    assert kills == 6 and progress == sorted(progress)
    assert_same_run(out, reference)


def test_resume_of_a_finished_run_changes_nothing(bandit):
    """``--resume`` on a finished run plays no iteration and rewrites the same files."""
    cli, root, reference, _ = bandit
    out = root / "finished"
    shutil.copytree(reference, out)
    before = (out / "checkpoint.json").read_bytes()
    rc, stdout, err = cli(train_argv(out, resume=True))
    assert rc == 0, err
    assert json.loads(stdout)["iterations"] == 8
    assert (out / "checkpoint.json").read_bytes() == before
    assert_same_run(out, reference)


@pytest.mark.slow
def test_sigkill_real_simulator_cli_then_resume(tmp_path):
    """The real command line on the real simulator, killed up to 3 times at random, resumed."""
    args = ["train", "--init", "distance", "--iterations", "4", "--episodes-per-iteration", "8",
            "--batch-size", "4", "--seed", "5", "--threads", "1", "--json"]  # fmt: skip

    def start(out: Path, resume: bool) -> subprocess.Popen:
        argv = [*args, "--out", str(out)] + (["--resume"] if resume else [])
        return subprocess.Popen([sys.executable, "-m", "tabletennis.cli", *argv],
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE)  # fmt: skip

    t0 = time.perf_counter()
    proc = start(tmp_path / "reference", False)
    assert proc.wait() == 0, proc.stderr.read()
    seconds = time.perf_counter() - t0
    rng = np.random.default_rng(3)
    out, kills = tmp_path / "killed", 0
    for cycle in range(20):
        proc = start(out, cycle > 0 and (out / "checkpoint.json").exists())
        if kills < 3:
            try:
                proc.wait(timeout=float(rng.uniform(0.2, 0.6) * seconds))
            except subprocess.TimeoutExpired:
                proc.kill()
        rc = proc.wait()
        if rc == 0:
            break
        assert rc == -9, proc.stderr.read()
        kills += 1
        check_checkpoint_files(out, [*args, "--out", str(out), "--resume"])
    assert kills >= 2  # the third kill may come after a short resumed run has finished
    assert_same_run(out, tmp_path / "reference")
