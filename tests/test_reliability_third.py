"""Reliability, third pass: bounded counts, usable results, checked checkpoints, scripts, reps.

Each test states one class of defect and checks it where it can arise: every bad value is refused
before any work with one line (exit code 2 on the command line, ``ValueError`` in ``reps``), and
nothing the project writes is a file it refuses to read.
"""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import tabletennis.cli as cli
from tabletennis.base.errors import UsageError
from tabletennis.base.files import LOCK_NAME, FolderLock, atomic_write_text
from tabletennis.base.limits import (
    MAX_COUNT,
    check_episodes,
    check_finite_weights,
    display_path,
    strict_json,
)
from tabletennis.policy.learner_settings import (
    EnacSettings,
    LinUcbSettings,
    ReinforceSettings,
    RepsSettings,
    ThompsonSettings,
)

ROOT = Path(__file__).resolve().parents[1]


def _strict_loads(text: str):
    """``json.loads`` that refuses the non-JSON literals NaN, Infinity and -Infinity."""

    def refuse(name: str):
        raise ValueError(f"not strict JSON: {name}")

    return json.loads(text, parse_constant=refuse)


def _one_line_exit_2(argv: list[str], capsys, pattern: str) -> None:
    """``tabletennis ARGV`` exits with 2 and one error line matching ``pattern``."""
    try:
        code = cli.main(argv)
    except SystemExit as exc:  # argparse's errors
        code = exc.code
    err = capsys.readouterr().err
    assert "Traceback" not in err, err
    assert code == 2, (code, err)
    lines = err.strip().splitlines()
    assert len(lines) == 1 and re.search(pattern, lines[0]), err


# --- class 2: the run lock and outputs never follow a symbolic link ------------------------------


def test_a_symlinked_lock_is_refused_and_its_target_kept(tmp_path):
    target = tmp_path / "precious.txt"
    target.write_text("keep me\n")
    run = tmp_path / "run"
    run.mkdir()
    (run / LOCK_NAME).symlink_to(target)
    with pytest.raises(UsageError, match="symbolic link"):
        FolderLock(run).acquire()
    assert target.read_text() == "keep me\n"


def test_a_hard_linked_lock_is_refused_and_a_stale_lock_taken_over(tmp_path):
    other = tmp_path / "other.txt"
    other.write_text("other\n")
    run = tmp_path / "run"
    run.mkdir()
    os.link(other, run / LOCK_NAME)
    with pytest.raises(UsageError, match="not a lock file"):
        FolderLock(run).acquire()
    assert other.read_text() == "other\n"
    (run / LOCK_NAME).unlink()
    (run / LOCK_NAME).write_text("999999999\n")  # a dead owner's lock
    with FolderLock(run) as lock:
        assert (run / LOCK_NAME).read_text() == f"{os.getpid()}\n"
    assert lock._fd is None and not (run / LOCK_NAME).exists()


def test_writing_through_a_symlink_replaces_its_target_and_keeps_the_link(tmp_path):
    target = tmp_path / "real" / "policy.json"
    target.parent.mkdir()
    target.write_text("old\n")
    link = tmp_path / "policy.json"
    link.symlink_to(target)
    atomic_write_text(link, "new\n")
    assert link.is_symlink() and target.read_text() == "new\n"


# --- class 5: counts whose work cannot finish or whose records cannot fit are refused -------------


def test_huge_episode_counts_are_refused_before_any_work(capsys):
    _one_line_exit_2(
        ["evaluate", "--episodes", "1000000000000"], capsys, r"--episodes: .*at most 100000000000"
    )
    _one_line_exit_2(
        ["train", "--out", "never", "--episodes-per-iteration", str(MAX_COUNT + 1)],
        capsys,
        r"--episodes-per-iteration: .*at most",
    )
    assert not Path("never").exists()


def test_episode_counts_beyond_the_memory_are_refused(monkeypatch):
    import tabletennis.base.limits as limits

    monkeypatch.setattr(limits, "available_memory", lambda: 1e6)
    with pytest.raises(UsageError, match=r"--episodes 100000 needs about .* GB of memory"):
        check_episodes(100_000, 31, "--episodes 100000")
    check_episodes(1000, 31, "--episodes 1000")


# --- class 6 and 7: meta-parameters keep the result usable and the linear algebra sound ----------


@pytest.mark.parametrize(
    "make",
    [
        lambda: ReinforceSettings(learning_rate=1e300),
        lambda: EnacSettings(step_size=1e300),
        lambda: ThompsonSettings(temperature=1e-300),
        lambda: LinUcbSettings(temperature=1e-300),
        lambda: ThompsonSettings(prior_precision=1e-300),
        lambda: ThompsonSettings(noise_variance=1e-300),
        lambda: LinUcbSettings(ridge=1e-300),
        lambda: RepsSettings(epsilon=1e300),
        lambda: RepsSettings(model_ridge=1e-300),
        lambda: RepsSettings(reuse=10**9),
        lambda: LinUcbSettings(alpha=float("nan")),
    ],
    ids=[
        "learning-rate",
        "natural-step",
        "thompson-temperature",
        "linucb-temperature",
        "prior-precision",
        "noise-variance",
        "linucb-ridge",
        "epsilon",
        "model-ridge",
        "reuse",
        "alpha-nan",
    ],
)
def test_meta_parameters_out_of_their_range_are_refused(make):
    with pytest.raises(UsageError, match=r"must be (in|an integer from)"):
        make()


@pytest.mark.parametrize(
    "flags",
    [
        ["--method", "reinforce", "--learning-rate", "1e300"],
        ["--method", "enac", "--natural-step", "1e300"],
        ["--method", "thompson", "--thompson-temperature", "1e-300"],
        ["--method", "linucb", "--linucb-temperature", "1e-300"],
        ["--method", "thompson", "--prior-precision", "1e-300"],
        ["--method", "thompson", "--noise-variance", "1e-300"],
        ["--method", "linucb", "--linucb-ridge", "1e-300"],
    ],
)
def test_train_refuses_diverging_and_degenerate_options_up_front(flags, capsys, tmp_path):
    out = tmp_path / "run"
    _one_line_exit_2(["train", "--out", str(out), *flags], capsys, r"must be in")
    assert not out.exists()


def _batch(n: int = 40, k: int = 3, d: int = 5, seed: int = 0):
    from tabletennis.policy.learners import Batch

    rng = np.random.default_rng(seed)
    phi = rng.normal(size=(n, d))
    return Batch(
        phi=phi,
        actions=rng.integers(0, k, n),
        rewards=rng.integers(0, 2, n).astype(float),
        log_prob=np.full(n, -np.log(k)),
    )


def test_the_edges_of_the_ranges_stay_sound():
    from tabletennis.policy.learners import LinUcbLearner, ThompsonLearner

    rng = np.random.default_rng(1)
    batch = _batch()
    for learner in (
        ThompsonLearner(
            ThompsonSettings(temperature=1e-4, prior_precision=1e-4, noise_variance=1e-4)
        ),  # fmt: skip
        ThompsonLearner(ThompsonSettings(temperature=1e4, prior_precision=1e4, noise_variance=1e4)),
        LinUcbLearner(LinUcbSettings(alpha=1e4, temperature=1e-4, ridge=1e-4)),
    ):
        weights = np.zeros((3, 5))
        state = learner.initial_state(weights)
        for _ in range(3):
            step = learner.update(weights, state, batch, rng)
            weights, state = step.weights, step.state
            assert np.all(np.isfinite(weights))
            assert json.loads(strict_json(step.diagnostics)) is not None


def test_a_diverging_update_is_refused_not_written():
    from tabletennis.policy.learners import ReinforceLearner

    learner = ReinforceLearner(ReinforceSettings(learning_rate=1.0, momentum=0.9))
    weights = np.full((3, 5), 9e99)
    state = {"velocity": np.full((3, 5), 9e99)}
    with pytest.raises(UsageError, match="reinforce update diverged"):
        learner.update(weights, state, _batch(), np.random.default_rng(0))
    with pytest.raises(UsageError, match="not finite"):
        check_finite_weights([[np.nan]], "x")


def test_every_json_written_is_strict():
    value = {"a": float("nan"), "b": np.float64("inf"), "c": np.array([1.0, np.nan]), "d": (1,)}
    assert _strict_loads(strict_json(value)) == {"a": None, "b": None, "c": [1.0, None], "d": [1]}


def test_no_writer_of_ours_writes_non_strict_json():
    """Every JSON writer in scripts/ and in the modules below goes via ``strict_json``."""
    files = [
        *sorted((ROOT / "scripts").glob("*.py")),
        *sorted((ROOT / "tabletennis" / "cli").glob("*.py")),
    ]
    files += [ROOT / "tabletennis" / "learning" / "checkpoints.py"]
    for path in files:
        for line in path.read_text().splitlines():
            if "json.dumps(" in line or "json.dump(" in line:
                assert "json.loads(json.dumps(" in line, f"{path.name}: {line.strip()}"


def test_checkpoint_and_metrics_are_strict_json(tmp_path):
    out, config, state = _checkpoint(tmp_path)
    from tabletennis.learning.checkpoints import write_checkpoint

    state.iteration = 1
    state.metrics = [{"iteration": 0, "eta": float("nan"), "success_rate": 0.5}]
    write_checkpoint(out, config, state, {})
    _strict_loads((out / "checkpoint.json").read_text())
    assert _strict_loads((out / "metrics.jsonl").read_text())["eta"] is None


# --- class 8: hand-edited checkpoints are refused with one line --------------------------------


def _checkpoint(tmp_path, method: str = "thompson"):
    from tabletennis.learning.checkpoints import RunState, write_checkpoint
    from tabletennis.learning.config import TrainingConfig
    from tabletennis.policy.gating import initial_policy
    from tabletennis.primitives.library import default_library

    out = tmp_path / "run"
    (out / "checkpoints").mkdir(parents=True)
    config = TrainingConfig(method=method, out=str(out), iterations=2, episodes_per_iteration=10)
    policy = initial_policy("uniform", default_library())
    state = RunState(0, policy, policy, [], [], config.learner().initial_state(policy.weights))
    write_checkpoint(out, config, state, {})
    return out, config, state


def _edit(out: Path, change) -> None:
    path = out / "checkpoint.json"
    doc = json.loads(path.read_text())
    change(doc)
    path.write_text(json.dumps(doc))


def _buffer(doc, actions):
    n, d = len(actions), len(doc["policy"]["weights"][0])
    doc["buffer"] = [
        {"phi": [[0.0] * d] * n, "actions": actions, "reward": [0.0] * n, "log_prob": [-1.0] * n}
    ]


@pytest.mark.parametrize(
    ("change", "pattern"),
    [
        (lambda doc: _buffer(doc, [0, 99]), r"buffer\[0\]\.actions' must be primitives"),
        (lambda doc: _buffer(doc, [0, -1]), r"buffer\[0\]\.actions' must be primitives"),
        (
            lambda doc: doc["learner_state"].update(shift=[[1.0], [2.0, 3.0]]),
            r"learner_state\.shift",
        ),
        (lambda doc: doc["learner_state"].update(shift="abc"), r"learner_state\.shift"),
        (lambda doc: doc.update(learner_state="abc"), r"learner state has fields"),
        (
            lambda doc: doc["learner_state"].update(
                precision=np.zeros_like(doc["learner_state"]["precision"]).tolist()
            ),
            r"'precision' must hold symmetric positive definite",
        ),
    ],
    ids=[
        "action-too-large",
        "action-negative",
        "ragged-state",
        "string-state",
        "state-not-object",
        "zero-precision",
    ],  # fmt: skip
)
def test_hand_edited_checkpoints_are_refused(tmp_path, change, pattern):
    from tabletennis.learning.checkpoints import read_checkpoint

    out, config, _ = _checkpoint(tmp_path)
    _edit(out, change)
    with pytest.raises(UsageError, match=pattern) as info:
        read_checkpoint(out, config)
    assert "\n" not in str(info.value)


def test_a_checkpoint_with_a_huge_count_is_refused(tmp_path):
    from tabletennis.learning.checkpoints import read_checkpoint, resume_config

    out, _, _ = _checkpoint(tmp_path)
    _edit(out, lambda doc: doc["config"].update(episodes_per_iteration=10**12))
    config = resume_config(out, {})
    with pytest.raises(UsageError, match="episodes_per_iteration must be at most"):
        read_checkpoint(out, config)


# --- class 9: the scripts check their input before the work, exit 2 with one line ---------------

_SCRIPT_CASES = [
    ("reproduce_toy.py", ["--out", "{file}"], r"is a file, not a folder"),
    ("reproduce_toy.py", ["--out", "{dir}", "--workers", "0"], r"--workers: expected a positive"),
    ("reproduce_toy.py", ["--out", "{dir}", "--epsilon", "-1"], r"--epsilon: expected a positive"),
    ("reproduce_toy.py", ["--out", "{dir}", "--tuned", "{nested}"], r"nested too deeply"),
    ("reproduce_mountain_car.py", ["--out", "{dir}", "--cars", "0"], r"--cars: expected"),
    ("reproduce_mountain_car.py", ["--out", "{dir}", "--epsilon", "-1"], r"--epsilon: expected"),
    ("reproduce_table_tennis.py", ["--out", "{dir}", "--launchers", "moon"], r"invalid choice"),
    ("reproduce_table_tennis.py", ["--out", "{file}"], r"is a file, not a folder"),
    ("tune_baselines.py", ["--out", "{dir}", "--workers", "0"], r"--workers: expected"),
    ("tune_learners.py", ["--out", "{tmp}"], r"is a folder, not a file"),
    ("bench_reps_toy.py", ["--epsilon", "-1"], r"--epsilon: expected a positive"),
    ("bench_sim.py", ["--episodes", "0"], r"--episodes: expected a positive integer"),
]


_SCRIPT_IDS = [f"{c[0]}:{' '.join(c[1][2:]) or c[1][1]}" for c in _SCRIPT_CASES]


@pytest.mark.parametrize(("script", "argv", "pattern"), _SCRIPT_CASES, ids=_SCRIPT_IDS)
def test_scripts_refuse_bad_input_before_the_work(tmp_path, script, argv, pattern):
    (tmp_path / "a_file").write_text("x")
    (tmp_path / "nested.json").write_text("[" * 100_000 + "]" * 100_000)
    names = {
        "file": tmp_path / "a_file",
        "dir": tmp_path / "out",
        "nested": tmp_path / "nested.json",
        "tmp": tmp_path,
    }
    argv = [a.format(**names) for a in argv]
    proc = subprocess.run(
        [sys.executable, str(ROOT / "scripts" / script), *argv],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=tmp_path,
    )
    assert "Traceback" not in proc.stderr, proc.stderr
    assert proc.returncode == 2, (proc.returncode, proc.stderr)
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and re.search(pattern, lines[0]), proc.stderr
    assert not (tmp_path / "out").exists()


@pytest.mark.skipif(os.geteuid() == 0, reason="root may write anywhere")
def test_a_script_refuses_an_unwritable_out(tmp_path):
    ro = tmp_path / "ro"
    ro.mkdir(mode=0o500)
    proc = subprocess.run(
        [sys.executable, str(ROOT / "scripts" / "reproduce_toy.py"), "--out", str(ro / "x")],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 2 and "Permission denied" in proc.stderr, proc.stderr


def test_run_script_reports_usage_errors_as_one_line(capsys):
    from tabletennis.cli.scripting import run_script

    def bad(argv):
        raise UsageError("no such launcher 'moon'\nsecond line")

    def missing(argv):
        raise FileNotFoundError(2, "No such file or directory", "absent.json")

    assert run_script(bad, []) == 2 and run_script(missing, []) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[0].endswith("error: no such launcher 'moon'")
    assert err[1].endswith("absent.json: No such file or directory")


# --- class 10: the reps library validates its inputs ---------------------------------------------


def test_reps_public_functions_refuse_bad_input():
    from reps.bandits import LinearPosterior
    from reps.dual import actor_update, dual_weights, kl_divergence, reps_dual, solve_dual
    from reps.policy_gradient import natural_step
    from reps.softmax import (
        gumbel_max_sample,
        inverse_cdf_sample,
        mean_entropy,
        mean_kl,
        sample_categorical,
    )

    rng = np.random.default_rng(0)
    base, diff, log_q = np.array([0.0, 1.0]), np.ones((2, 1)), np.log([0.5, 0.5])
    cases = [
        (lambda: reps_dual(np.array([0.0, -1.0]), base, diff, log_q, 0.5), "eta must be"),
        (lambda: reps_dual(np.array([0.0, 1.0]), base, diff, log_q, -0.5), "epsilon"),
        (lambda: reps_dual(np.array([0.0, 1.0]), base, diff, [np.nan, 0.0], 0.5), "log_q"),
        (lambda: reps_dual(np.array([0.0, 1.0]), [np.nan, 1.0], diff, log_q, 0.5), "base"),
        (lambda: sample_categorical(np.array([[np.nan, 1.0]]), rng), "NaN"),
        (lambda: sample_categorical(np.array([[-0.5, 1.0]]), rng), "negative"),
        (lambda: sample_categorical(np.array([[0.0, 0.0]]), rng), "row of zeros"),
        (lambda: inverse_cdf_sample(np.array([[0.5, 1.0]]), np.array([1.5])), r"\[0, 1\)"),
        (lambda: gumbel_max_sample(np.array([[np.nan, 0.0]]), rng), "NaN"),
        (lambda: actor_update(np.full((2, 2), 0.5), np.zeros((2, 2)), 0.0), "eta must be"),
        (lambda: dual_weights(np.zeros(2), -1.0, log_q), "eta must be"),
        (lambda: kl_divergence(np.array([np.nan, 1.0]), np.array([0.5, 0.5])), "NaN"),
        (lambda: solve_dual(base, diff, 0.5, np.array([0.7, 0.7])), "sums to"),
        (lambda: mean_kl(np.zeros((2, 2)), np.zeros((3, 2))), "one shape"),
        (lambda: mean_entropy(np.full((1, 2), np.nan)), "NaN"),
        (lambda: natural_step(np.ones(2), 1.0, -1.0), "step_size"),
        (lambda: LinearPosterior.prior(np.zeros((2, 2)), float("nan")), "prior precision"),
        (
            lambda: LinearPosterior.prior(np.zeros((2, 2)), 1.0).update(
                np.ones((1, 2)), np.array([5]), np.ones(1), 1.0
            ),
            r"arms must be integers in \[0, 2\)",
        ),
    ]
    for call, pattern in cases:
        with pytest.raises(ValueError, match=pattern):
            call()
    value, grad = reps_dual(np.array([0.0, 1.0]), base, diff, log_q, 0.5)  # valid input works
    assert np.isfinite(value) and np.all(np.isfinite(grad))


# --- class 11: file names that are not UTF-8 -----------------------------------------------------


def test_a_file_name_that_is_not_utf8_is_one_usage_line(capsys, tmp_path):
    bad = os.fsdecode(b"bad\xff.rrd")
    _one_line_exit_2(["record", "--out", str(tmp_path / bad)], capsys, r"not valid UTF-8")
    _one_line_exit_2(["train", "--out", str(tmp_path / bad)], capsys, r"not valid UTF-8")
    assert display_path(bad) == "bad\\xff.rrd"
