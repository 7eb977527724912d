"""``scripts/reproduce_table_tennis.py``: its calibrated initial gatings and summaries (fast), and
a tiny run of both studies on the simulator that resumes without redoing work (slow)."""

import importlib.util
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy import stats
from test_evaluation import FakeBalls, FakeLibrary, FakeSource, success_probability

from tabletennis.policy.gating import initial_policy

SCRIPT = Path(__file__).resolve().parents[1] / "scripts" / "reproduce_table_tennis.py"


@pytest.fixture(scope="module")
def script():
    spec = importlib.util.spec_from_file_location("reproduce_table_tennis", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _bandit(n=400):
    lib = FakeLibrary()
    balls = FakeSource().draw(0, n, np.random.default_rng(5)).balls
    stimulus = FakeBalls(balls.position, balls.velocity, balls.valid, balls.luck)
    return lib, stimulus, success_probability(lib, balls.position) > 0.5  # the nearest returns


def test_the_unshifted_poor_prior_is_the_distance_prior(script):
    lib, stimulus, _ = _bandit()
    np.testing.assert_allclose(
        script.shifted_prior(lib, 0.0).probabilities(stimulus),
        initial_policy("distance", lib).probabilities(stimulus),
    )


def test_calibration_picks_the_grid_value_closest_to_the_target(script):
    lib, stimulus, returned = _bandit()
    grid = np.linspace(-1.0, 1.0, 41)
    shift, rate = script.calibrate(
        lambda d: script.shifted_prior(lib, d), grid, 0.24, stimulus, returned
    )
    rates = [
        script.expected_success(script.shifted_prior(lib, d), stimulus, returned) for d in grid
    ]
    assert rate == pytest.approx(rates[list(grid).index(shift)])
    assert abs(rate - 0.24) == pytest.approx(min(abs(r - 0.24) for r in rates))
    # the exact expectation: the unshifted prior mostly plays the returning primitive
    assert script.expected_success(script.shifted_prior(lib, 0.0), stimulus, returned) > 0.8
    assert rate < 0.5


def test_summaries_give_t_intervals_over_seeds_and_pooled_wilson(script):
    runs = [
        {"config": {"seed": s}, "curve": [0.2, r], "entropy": [3.0, 1.0], "final_entropy": 1.0,
         "final": {"success_rate": r, "successes": int(r * 100), "episodes": 100},
         "train_seconds": 1.0}
        for s, r in enumerate([0.5, 0.6, 0.7])
    ]  # fmt: skip
    s = script.summarize_runs(runs)
    half = stats.t.ppf(0.975, 2) * np.std([0.5, 0.6, 0.7], ddof=1) / np.sqrt(3)
    np.testing.assert_allclose(s["final_ci95_over_seeds"], [0.6 - half, 0.6 + half])
    assert s["final_pooled"] == pytest.approx(0.6)
    assert s["final_ci95_pooled"][0] < 0.6 < s["final_ci95_pooled"][1]


TINY = ["--launchers", "default", "--seeds", "2", "--iterations", "1",
        "--episodes-per-iteration", "10", "--eval-episodes", "10", "--oracle-balls", "4",
        "--methods", "plain", "linucb", "--map-epsilons", "0.5", "--map-episodes", "5", "10",
        "--map-budget", "10", "--map-inits", "uniform", "poor@0.24", "--map-eval-episodes",
        "10"]  # fmt: skip


def _run(out, *extra):
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "1"}
    return subprocess.run([sys.executable, str(SCRIPT), "--out", str(out), *TINY, *extra],
                          check=False, capture_output=True, text=True, env=env)  # fmt: skip


@pytest.mark.slow
def test_both_studies_run_and_a_second_run_redoes_nothing(tmp_path):
    first = _run(tmp_path)
    assert first.returncode == 0, first.stderr
    doc = json.loads((tmp_path / "results.json").read_text())
    assert doc["jobs_done"] == doc["jobs"] == 1 + 2 + 2 * 2 + 2 * 2 * 2
    assert set(doc["curves"]["default"]) == {"plain", "linucb"}
    assert len(doc["curves"]["default"]["plain"]["final_per_seed"]) == 2
    cells = doc["map"]["default"]["remedy"]["poor@0.24"]
    assert sorted(c["episodes_per_iteration"] for c in cells) == [5, 10]
    assert [len(c["curves"][0]) for c in cells] == [2, 1]  # the same budget per cell
    poor = doc["inits"]["default"]["poor@0.24"]
    assert poor["parameter"] is not None and 0.0 <= poor["start"] <= 1.0
    for name in ("curves", "convergence_map_default_plain", "convergence_map_default_remedy"):
        assert (tmp_path / f"{name}.png").stat().st_size > 1000
    stamps = {p: p.stat().st_mtime_ns for p in (tmp_path / "jobs").iterdir()}
    second = _run(tmp_path)
    assert second.returncode == 0, second.stderr
    assert {p: p.stat().st_mtime_ns for p in (tmp_path / "jobs").iterdir()} == stamps
    assert json.loads((tmp_path / "results.json").read_text())["curves"] == doc["curves"]
