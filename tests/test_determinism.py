"""Determinism: the same seed gives identical metrics and policies, bit for bit, whatever the
number of simulation threads, the chunking of a batch into rollout calls, or the BLAS threads.

Batch b of a run draws all its randomness from ``default_rng([seed, ..., b])`` in the calling
process; backends only simulate. So the simulation threads (``--threads``) and the simulator's
``chunk_size`` must not change a single bit, and neither may the BLAS threads of the REPS update
(``OPENBLAS_NUM_THREADS``, which a user may set). The batch size, by contrast, is part of a run's
identity (it decides which generator draws which episode; ``TrainingConfig.identity``).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from tabletennis.learning.training import TrainingConfig, strip_timings, train
from tabletennis.physics.simulator import BatchSimulator
from tabletennis.policy.gating import initial_policy
from tabletennis.policy.learner_settings import RepsSettings
from tabletennis.primitives.library import default_library
from tabletennis.runs.backends import LocalBackend
from tabletennis.runs.evaluation import BallSource, evaluate
from tabletennis.runs.options import EpisodeOptions


def backend(threads: int, chunk_size: int) -> LocalBackend:
    """A local backend whose simulator has ``threads`` threads and rollout chunks of
    ``chunk_size`` episodes."""
    local = LocalBackend(threads)
    local._simulator = BatchSimulator(nthread=threads, chunk_size=chunk_size)
    return local


#: (threads, chunk size): one thread and the whole batch in one rollout; two threads, odd chunks.
LAYOUTS = [(1, 256), (2, 3)]


@pytest.fixture(scope="module")
def library():
    return default_library()


def test_training_on_the_simulator_is_identical_for_threads_and_chunks(library):
    config = TrainingConfig(
        init="distance",
        temperature=0.1,
        iterations=2,
        episodes_per_iteration=8,
        batch_size=4,
        seed=3,
        reps=RepsSettings(model="none", reuse=1),
    )
    runs = []
    for threads, chunk in LAYOUTS:
        local = backend(threads, chunk)
        try:
            runs.append(train(config, library=library, backend=local))
        finally:
            local.close()
    first, second = runs
    assert strip_timings(first.metrics) == strip_timings(second.metrics)
    assert np.array_equal(first.policy.weights, second.policy.weights)
    # the run is not trivial: the policy moved and the outcomes vary
    assert not np.array_equal(first.policy.weights, first.initial_policy.weights)
    assert sum(v > 0 for v in first.metrics[0]["outcomes"].values()) >= 2


def test_evaluation_is_identical_for_threads_and_chunks_and_differs_across_seeds(library):
    policy = initial_policy("distance", library)
    results = []
    for seed, (threads, chunk) in ((5, LAYOUTS[0]), (5, LAYOUTS[1]), (6, LAYOUTS[1])):
        local = backend(threads, chunk)
        try:
            result = evaluate(
                policy,
                episodes=10,
                library=library,
                source=BallSource(),
                seed=seed,
                backend=local,
                options=EpisodeOptions(batch_size=5),
            )
        finally:
            local.close()
        d = result.to_dict()
        results.append({k: v for k, v in d.items() if k not in ("seconds", "episodes_per_second")})
    assert results[0] == results[1]
    assert results[0] != results[2]


_BANDIT_RUN = """
import json, sys
sys.path.insert(0, sys.argv[1])
from test_evaluation import FakeBackend, FakeLibrary, FakeSource
from tabletennis.learning.training import TrainingConfig, strip_timings, train
config = TrainingConfig.from_flat(dict(init="uniform", iterations=3, episodes_per_iteration=400,
                                        seed=9, batch_size=200, reuse=1, reps_model="none"))
result = train(config, library=FakeLibrary(), backend=FakeBackend(), source=FakeSource())
print(json.dumps({"metrics": strip_timings(result.metrics),
                  "weights": result.policy.weights.tolist()}))
"""


def test_reps_updates_are_identical_for_any_number_of_blas_threads():
    """The same training (synthetic bandit, real REPS) with 1 and 4 BLAS threads, two processes."""
    procs = []
    for threads in ("1", "4"):
        env = dict(os.environ, OPENBLAS_NUM_THREADS=threads, OMP_NUM_THREADS=threads)
        procs.append(
            subprocess.Popen(
                [sys.executable, "-c", _BANDIT_RUN, str(Path(__file__).parent)],
                stdout=subprocess.PIPE,
                stderr=subprocess.PIPE,
                text=True,
                env=env,
            )
        )
    outputs = []
    for proc in procs:
        out, err = proc.communicate(timeout=300)
        assert proc.returncode == 0, err
        outputs.append(json.loads(out))
    assert outputs[0] == outputs[1]  # floats compared exactly (JSON round-trips doubles)
    assert outputs[0]["metrics"][-1]["success_rate"] > outputs[0]["metrics"][0]["success_rate"]
