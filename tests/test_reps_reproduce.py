import json
import subprocess
import sys
from pathlib import Path

import pytest

SCRIPT = Path(__file__).resolve().parents[1] / "scripts" / "reproduce_toy.py"


def _run(out, *extra):
    args = [sys.executable, str(SCRIPT), "--runs", "3", "--updates", "3", "--steps", "50"]
    return subprocess.run(
        [*args, "--workers", "1", "--out", str(out), *extra],
        check=False,
        capture_output=True,
        text=True,
    )


def test_reproduce_toy_writes_results_and_is_seeded(tmp_path):
    first = _run(tmp_path / "a")
    assert first.returncode == 0, first.stderr
    data = json.loads((tmp_path / "a" / "results.json").read_text())
    for problem, optimum in (("two_state", 2.0), ("single_chain", 10.0), ("double_chain", 10.0)):
        for method in ("reps", "nac", "vanilla_pg"):
            entry = data[problem][method]
            assert len(entry["curve"]) == 4
            assert entry["optimum"] == pytest.approx(optimum)
            assert entry["final"] == pytest.approx(entry["curve"][-1])
            assert 0.0 <= entry["final"] <= optimum + 1e-9
        # Same initial policies for every method: identical curves before the first update.
        starts = [data[problem][m]["curve"][0] for m in ("reps", "nac", "vanilla_pg")]
        assert max(starts) - min(starts) < 1e-9
        assert (tmp_path / "a" / f"toy_{problem}.png").stat().st_size > 1000
    second = _run(tmp_path / "b")
    assert second.returncode == 0, second.stderr
    again = json.loads((tmp_path / "b" / "results.json").read_text())
    for problem in ("two_state", "single_chain", "double_chain"):
        assert again[problem] == data[problem]


def test_reproduce_toy_rejects_bad_arguments(tmp_path):
    result = _run(tmp_path, "--epsilon", "-1")
    assert result.returncode == 2
    assert "epsilon" in result.stderr


def test_reproduce_toy_entropy_bound_is_optional(tmp_path):
    default = _run(tmp_path / "a")
    slack = _run(tmp_path / "b", "--entropy-loss", "100")
    assert default.returncode == 0 and slack.returncode == 0, slack.stderr
    a = json.loads((tmp_path / "a" / "results.json").read_text())
    b = json.loads((tmp_path / "b" / "results.json").read_text())
    for problem in ("two_state", "single_chain", "double_chain"):
        assert "entropy_loss" not in a[problem]["reps"]["config"]
        assert b[problem]["reps"]["config"]["entropy_loss"] == 100.0
        # A bound that never binds leaves every curve as it is without one.
        assert b[problem]["reps"]["curve"] == a[problem]["reps"]["curve"]
    bad = _run(tmp_path / "c", "--entropy-loss", "-1")
    assert bad.returncode == 2
    assert "entropy-loss" in bad.stderr
