import json
import subprocess
import sys
import textwrap

import numpy as np
import pytest
from test_evaluation import FakeBackend, FakeLibrary, FakeSource

from tabletennis.learning.training import TrainingConfig, strip_timings, train
from tabletennis.policy.gating import GatingPolicy


def run(tmp_path=None, name="run", **kw):
    # the sample-based REPS of the paper unless a test asks for the reward model
    cfg = dict(
        init="uniform",
        iterations=4,
        episodes_per_iteration=200,
        epsilon=0.5,
        seed=7,
        reps_model="none",
    )
    cfg.update(kw)
    if tmp_path is not None:
        cfg["out"] = str(tmp_path / name)
    return train(
        TrainingConfig.from_flat(cfg),
        library=FakeLibrary(),
        backend=FakeBackend(),
        source=FakeSource(),
    )


def test_training_is_deterministic_for_a_seed_and_differs_across_seeds():
    a, b, c = run(), run(), run(seed=8)
    assert strip_timings(a.metrics) == strip_timings(b.metrics)
    assert np.array_equal(a.policy.weights, b.policy.weights)
    assert not np.array_equal(a.policy.weights, c.policy.weights)


def test_training_improves_success_and_respects_the_kl_bound():
    res = run(iterations=8, episodes_per_iteration=300, epsilon=0.3)
    m = res.metrics
    assert all(x["gating_kl"] <= 0.3 and x["kl"] <= 0.3 * 1.001 for x in m)
    assert np.mean([x["success_rate"] for x in m[-2:]]) > m[0]["success_rate"] + 0.1
    assert m[-1]["entropy"] < m[0]["entropy"]


def test_remedies_run_and_bound_entropy_loss():
    res = run(iterations=5, entropy_loss=0.05, reuse=2)
    for x in res.metrics:
        assert x["entropy"] - x["entropy_after"] <= 0.05 + 1e-12
    assert [x["update_samples"] for x in res.metrics] == [200, 400, 600, 600, 600]


def test_outputs_and_resume_give_the_same_run(tmp_path):
    full = run(tmp_path, "full", iterations=5, reuse=1)
    out = tmp_path / "full"
    lines = (out / "metrics.jsonl").read_text().splitlines()
    assert [json.loads(x)["iteration"] for x in lines] == [0, 1, 2, 3, 4]
    assert {"iteration", "success_rate", "kl", "eta", "entropy"} <= set(json.loads(lines[0]))
    assert len(list((out / "checkpoints").glob("policy_*.json"))) == 5
    assert (out / "learning_curve.png").stat().st_size > 1000
    final = GatingPolicy.load(out / "policy.json")
    assert np.array_equal(final.weights, full.policy.weights)

    run(tmp_path, "part", iterations=2, reuse=1)
    with pytest.raises(ValueError, match="resume"):
        run(tmp_path, "part", iterations=5, reuse=1)
    with pytest.raises(ValueError, match="different"):
        run(tmp_path, "part", iterations=5, reuse=1, epsilon=0.2, resume=True)
    resumed = run(tmp_path, "part", iterations=5, reuse=1, resume=True)
    assert strip_timings(resumed.metrics) == strip_timings(full.metrics)
    assert np.array_equal(resumed.policy.weights, full.policy.weights)


def test_resume_after_sigkill_mid_run(tmp_path):
    """Kill a training process with SIGKILL after its 2nd checkpoint; resume matches a full run."""
    script = textwrap.dedent(
        f"""
        import os, signal, sys
        sys.path.insert(0, {str(__import__("pathlib").Path(__file__).parent)!r})
        from test_training import run
        import tabletennis.learning.training as t
        real = t.write_checkpoint
        def write(out, config, state, inputs):
            real(out, config, state, inputs)
            if state.iteration == 2:
                os.kill(os.getpid(), signal.SIGKILL)
        t.write_checkpoint = write
        import pathlib
        run(pathlib.Path({str(tmp_path)!r}), "killed", iterations=4)
        """
    )
    proc = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True)
    assert proc.returncode == -9, proc.stderr
    out = tmp_path / "killed"
    assert len((out / "metrics.jsonl").read_text().splitlines()) == 2
    assert not (out / "policy.json").exists()
    resumed = run(tmp_path, "killed", iterations=4, resume=True)
    full = run(iterations=4)
    assert strip_timings(resumed.metrics) == strip_timings(full.metrics)


def test_config_validation():
    for bad in (dict(epsilon=0.0), dict(epsilon=-1), dict(iterations=0), dict(reuse=-1)):
        with pytest.raises(ValueError):
            TrainingConfig.from_flat(bad)


@pytest.mark.slow
def test_remedy_beats_plain_reps_on_the_bandit():
    """Null-corrected fit + re-use vs plain REPS, 6 seeds, 25 iterations of 300 episodes."""

    def final(**kw):
        out = []
        for seed in range(6):
            res = run(iterations=25, episodes_per_iteration=300, seed=100 + seed, **kw)
            out.append(np.mean([m["success_rate"] for m in res.metrics[-3:]]))
        return np.array(out)

    plain = final()
    remedy = final(null_correction=True, reuse=2)
    assert remedy.mean() > plain.mean() + 0.02
    assert remedy.std() < plain.std()
