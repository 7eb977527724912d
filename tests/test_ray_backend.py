"""Ray backend: a local Ray instance (2 CPUs) gives the local backend's results for the same seed.

The Ray tests are skipped, with the reason, when ray is not importable (it is the ``[ray]``
extra; CI installs it). The address and error-message tests need no Ray.
"""

import socket  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402
import pytest  # noqa: E402

from tabletennis.base.errors import UsageError  # noqa: E402
from tabletennis.physics.outcomes import EpisodeOutcomes  # noqa: E402
from tabletennis.runs.backends import EpisodeBatch, LocalBackend, play_split, split_batch  # noqa: E402
from tabletennis.runs.options import EpisodeOptions  # noqa: E402
from tabletennis.runs.ray_backend import (  # noqa: E402
    RAY_MISSING,
    RayBackend,
    check_reachable,
    import_ray,
    parse_address,
)

try:
    import ray  # noqa: F401

    HAVE_RAY = True
except ImportError:
    HAVE_RAY = False
needs_ray = pytest.mark.skipif(
    not HAVE_RAY, reason="ray is not installed (optional extra: pip install '.[ray]')"
)


@pytest.fixture(scope="module")
def ray_session():
    import ray

    ray.init(address="local", num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        yield ray
    finally:
        ray.shutdown()


@pytest.fixture(scope="module")
def library():
    from tabletennis.primitives.library import default_library

    return default_library()


def _outcome_arrays(outcomes):
    return [
        np.asarray(outcomes.label),
        np.asarray(outcomes.landing_point),
        np.asarray(outcomes.hit_time),
        np.asarray(outcomes.min_paddle_distance),
    ]


def _assert_same_outcomes(a, b):
    assert len(a) == len(b)
    for x, y in zip(_outcome_arrays(a), _outcome_arrays(b), strict=True):
        np.testing.assert_array_equal(x, y)  # bit for bit (NaN equals NaN here)


@needs_ray
def test_evaluation_through_ray_equals_local(ray_session, library):
    from tabletennis.policy.gating import initial_policy
    from tabletennis.runs.evaluation import evaluate

    policy = initial_policy("uniform", library)  # varied outcomes
    kw = dict(episodes=20, library=library, seed=11, options=EpisodeOptions(batch_size=8))
    local = evaluate(policy, backend=LocalBackend(threads=1), **kw)
    backend = RayBackend()
    calls = []
    remote = evaluate(policy, backend=backend, progress=lambda *a: calls.append(a), **kw)
    drop = {"seconds": 0, "episodes_per_second": 0}
    assert remote.to_dict() | drop == local.to_dict() | drop
    assert remote.episodes == 20 and sum(remote.outcomes.values()) == 20
    assert calls and calls[-1][0] == 20
    # the comparison is not vacuous: a uniform choice returns some balls, not all
    assert 0 < remote.successes < 20
    assert backend.cluster_cpus() == 2 and backend.batches_per_round == 4
    backend.close()
    assert ray_session.is_initialized()  # it joined this process's instance, so left it running


@needs_ray
def test_split_tasks_and_different_seeds(ray_session, library):
    from tabletennis.stimulus.launcher import launch_balls
    from tabletennis.stimulus.prediction import predict_hitting_plane

    rng = np.random.default_rng([5, 0])
    balls = launch_balls("default", 8, rng)
    stimulus = predict_hitting_plane(balls)
    indices = rng.integers(0, len(library), 8)
    batches = [
        EpisodeBatch(balls.subset(slice(0, 5)), indices[:5], stimulus.subset(slice(0, 5))),
        EpisodeBatch(balls.subset(slice(5, 8)), indices[5:], None),  # stimulus computed there
    ]
    local = LocalBackend(threads=1).play_batches(library, batches)
    done = []
    split = RayBackend(task_episodes=2).play_batches(
        library, batches, progress=lambda d, t, i: done.append((d, t))
    )
    assert [len(r) for r in split] == [5, 3]
    for a, b in zip(local, split, strict=True):
        _assert_same_outcomes(a, b)
    assert sorted(done) == [(1, 2), (2, 2)]
    # one long list in batches (the oracle's way), locally and on Ray: the same outcomes
    whole = EpisodeOutcomes.concatenate(local)
    seen = []
    for backend, size in ((LocalBackend(threads=1), 3), (RayBackend(), 4)):
        out = play_split(
            backend,
            library,
            balls,
            indices,
            stimulus=stimulus,
            progress=lambda d, t, i: seen.append((d, t)),
            options=EpisodeOptions(batch_size=size),
        )
        _assert_same_outcomes(out, whole)
    assert (8, 8) in seen
    # other primitives give other outcomes: the comparison is not vacuous
    other = RayBackend().play_batches(
        library, [EpisodeBatch(balls, (indices + 7) % len(library), stimulus)]
    )[0]
    assert not np.array_equal(
        np.nan_to_num(other.min_paddle_distance),
        np.nan_to_num(np.concatenate([r.min_paddle_distance for r in local])),
    )


def test_split_batch_slices_in_order():
    from tabletennis.stimulus.launcher import launch_balls
    from tabletennis.stimulus.prediction import predict_hitting_plane

    balls = launch_balls("default", 10, np.random.default_rng(0))
    batch = EpisodeBatch(balls, np.arange(10), predict_hitting_plane(balls))
    parts = split_batch(batch, 4)
    assert [len(p.indices) for p in parts] == [4, 4, 2]
    np.testing.assert_array_equal(np.concatenate([p.indices for p in parts]), np.arange(10))
    np.testing.assert_array_equal(np.concatenate([p.balls.position for p in parts]), balls.position)
    np.testing.assert_array_equal(
        np.concatenate([p.stimulus.time for p in parts]), batch.stimulus.time
    )
    assert split_batch(batch, None) == [batch] and split_batch(batch, 10) == [batch]


def test_parse_address():
    assert parse_address("10.0.0.5:6379") == ("10.0.0.5", 6379)
    assert parse_address("ray://head.example:10001") == ("head.example", 10001)
    assert parse_address("[::1]:6379") == ("::1", 6379)
    assert parse_address("auto") is None
    for bad in ("head", "head:", ":6379", "head:port"):
        with pytest.raises(UsageError, match="HOST:PORT"):
            parse_address(bad)


def test_unreachable_address_is_one_quick_line():
    with socket.socket() as s:  # a port that was just free: nothing listens there
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    t0 = time.perf_counter()
    with pytest.raises(UsageError) as info:
        check_reachable(f"127.0.0.1:{port}", timeout=2.0)
    assert time.perf_counter() - t0 < 5.0
    message = str(info.value)
    assert f"127.0.0.1:{port}" in message and "ray start --head" in message
    assert "\n" not in message
    with socket.socket() as server:  # and a listening port passes
        server.bind(("127.0.0.1", 0))
        server.listen()
        check_reachable(f"127.0.0.1:{server.getsockname()[1]}")


def test_missing_ray_is_a_usage_error(monkeypatch):
    monkeypatch.setitem(sys.modules, "ray", None)  # import ray now raises ImportError
    with pytest.raises(UsageError) as info:
        import_ray()
    assert str(info.value) == RAY_MISSING and "pip install" in RAY_MISSING
    with pytest.raises(UsageError, match="ray"):
        RayBackend().play_batches(None, [])


def test_bad_options_are_usage_errors():
    with pytest.raises(UsageError):
        RayBackend(threads_per_task=0)
    with pytest.raises(UsageError):
        RayBackend(task_episodes=0)


@needs_ray
def test_evaluate_command_with_ray_backend_equals_local(ray_session, capsys):
    import json

    from tabletennis import cli

    common = ["evaluate", "--episodes", "6", "--batch-size", "3", "--init", "uniform", "--json"]
    outputs = []
    for extra in (["--threads", "1"], ["--backend", "ray"]):
        assert cli.main(common + ["--seed", "4"] + extra) == 0
        out = capsys.readouterr().out
        outputs.append(json.loads(out))  # stdout is exactly one JSON object
    drop = {"seconds": 0, "episodes_per_second": 0}
    assert outputs[0] | drop == outputs[1] | drop
    assert outputs[0]["episodes"] == 6


def test_backend_options_errors_are_one_line(capsys, monkeypatch):
    from tabletennis import cli

    assert cli.main(["evaluate", "--episodes", "2", "--address", "127.0.0.1:1"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "--address needs --backend ray" in err
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    args = ["evaluate", "--episodes", "2", "--backend", "ray", "--address", f"127.0.0.1:{port}"]
    if not HAVE_RAY:
        assert cli.main(args) == 2
        assert "pip install" in capsys.readouterr().err
        return
    import ray

    # as in a fresh process (the module's Ray instance may still run): the address is probed
    monkeypatch.setattr(ray, "is_initialized", lambda: False)
    t0 = time.perf_counter()
    assert cli.main(args) == 2
    err = capsys.readouterr().err.strip()
    assert time.perf_counter() - t0 < 30 and err.count("\n") == 0
    assert f"cannot reach the Ray cluster at 127.0.0.1:{port}" in err


@needs_ray
def test_oracle_through_ray_equals_the_simulator(ray_session, library):
    from tabletennis.runs.oracle import oracle
    from tabletennis.stimulus.launcher import launch_balls

    balls = launch_balls("default", 1, np.random.default_rng([2, 0]))
    local = oracle(library, balls, backend=LocalBackend(1), options=EpisodeOptions(generalize=True))
    remote = oracle(
        library, balls, backend=RayBackend(), options=EpisodeOptions(generalize=True, batch_size=10)
    )
    np.testing.assert_array_equal(remote.labels, local.labels)
    assert remote.labels.shape == (1, len(library))
    assert remote.success_rate == local.success_rate and remote.random_rate == local.random_rate
