import json
import subprocess
import sys

import pytest

from tabletennis import cli


def run_cli(*argv):
    proc = subprocess.run(
        [sys.executable, "-m", "tabletennis.cli", *argv], capture_output=True, text=True
    )
    return proc.returncode, proc.stdout, proc.stderr


@pytest.mark.parametrize(
    "argv",
    [
        ["train", "--epsilon", "0", "--out", "x"],
        ["train", "--epsilon", "-0.5", "--out", "x"],
        ["train", "--iterations", "0", "--out", "x"],
        ["train", "--episodes-per-iteration", "-3", "--out", "x"],
        ["train", "--method", "sarsa", "--out", "x"],
        ["evaluate", "--episodes", "0"],
        ["evaluate", "--policy", "a.json", "--init", "uniform"],
    ],
)
def test_bad_arguments_exit_2_in_one_line(argv, capsys):
    with pytest.raises(SystemExit) as exc:
        cli.main(argv)
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "Traceback" not in err


def test_missing_and_corrupt_policy_files_exit_2(tmp_path):
    rc, out, err = run_cli("evaluate", "--policy", str(tmp_path / "nope.json"), "--episodes", "5")
    assert rc == 2 and "does not exist" in err and err.strip().count("\n") == 0 and out == ""
    bad = tmp_path / "bad.json"
    bad.write_text('{"format": "tabletennis-gating-policy", "vers')
    rc, out, err = run_cli("evaluate", "--policy", str(bad), "--episodes", "5", "--json")
    assert rc == 2 and "truncated" in err and out == ""


def test_policy_of_another_library_exit_2(tmp_path):
    from tabletennis.policy.gating import initial_policy
    from tabletennis.primitives.library import default_library

    lib = default_library()
    pol = initial_policy("uniform", lib)
    other = type(pol)(pol.weights, pol.features, "0" * 64, "other")
    path = tmp_path / "other.json"
    other.save(path)
    rc, out, err = run_cli("train", "--init", str(path), "--out", str(tmp_path / "o"))
    assert rc == 2 and "library" in err and err.strip().count("\n") == 0
    rc, out, err = run_cli("evaluate", "--policy", str(path), "--episodes", "5", "--json")
    assert rc == 2 and "library" in err and out == ""
    assert json.loads(json.dumps({"ok": 1}))


def test_train_then_evaluate_end_to_end(tmp_path):
    out = tmp_path / "run"
    rc, stdout, err = run_cli(
        "train",
        "--init",
        "distance",
        "--iterations",
        "2",
        "--episodes-per-iteration",
        "8",
        "--batch-size",
        "4",
        "--epsilon",
        "0.5",
        "--seed",
        "3",
        "--out",
        str(out),
        "--json",
        "--record-every",
        "2",
    )
    assert rc == 0, err
    summary = json.loads(stdout)
    assert summary["iterations"] == 2 and 0 <= summary["final_success_rate"] <= 1
    lines = [json.loads(x) for x in (out / "metrics.jsonl").read_text().splitlines()]
    assert [m["iteration"] for m in lines] == [0, 1]
    assert all(m["episodes"] == 8 and sum(m["outcomes"].values()) == 8 for m in lines)
    assert (out / "learning_curve.png").exists() and (out / "checkpoints").is_dir()
    assert [p.name for p in (out / "recordings").iterdir()] == ["iteration_0000.rrd"]
    rc, stdout, err = run_cli(
        "evaluate", "--policy", str(out / "policy.json"), "--episodes", "8", "--json"
    )
    assert rc == 0, err
    res = json.loads(stdout)
    assert set(res) >= {"episodes", "success_rate", "ci95", "outcomes", "episodes_per_second"}
    assert res["episodes"] == 8 and sum(res["outcomes"].values()) == 8
    assert res["ci95"][0] <= res["success_rate"] <= res["ci95"][1]
    assert sum(res["primitive_usage"]) == 8
    rc, stdout, err = run_cli(
        "train",
        "--init",
        "distance",
        "--iterations",
        "2",
        "--episodes-per-iteration",
        "12",
        "--out",
        str(out),
        "--epsilon",
        "0.2",
        "--resume",
    )
    assert rc == 2 and "different" in err and err.strip().count("\n") == 0


@pytest.mark.parametrize(
    "argv",
    [
        ["train", "--method", "enac", "--reuse", "1", "--out", "x"],
        ["train", "--method", "reinforce", "--momentum", "1", "--out", "x"],
    ],
)
def test_bad_learner_settings_exit_2_in_one_line(argv, capsys):
    assert cli.main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "Traceback" not in err


def test_method_and_its_meta_parameters_come_from_the_config_fields():
    from tabletennis.cli import train as train_command
    from tabletennis.learning.training import TrainingConfig

    parser = cli.build_parser()
    args = parser.parse_args(["train", "--out", "x", "--method", "enac", "--natural-step", "0.3"])
    config = train_command.config_from_args(args)
    assert config.method == "enac" and config.enac.step_size == 0.3 and config.title == "enac"
    default = train_command.config_from_args(parser.parse_args(["train", "--out", "x"]))
    assert default.method == "reps" and default.reinforce == TrainingConfig().reinforce


def test_every_shared_option_reaches_the_training_config(tmp_path):
    """--physics, --full-horizon, --seed, --launcher, --library, --no-generalize are not dropped."""
    from tabletennis.cli.train import config_from_args

    parser = cli.build_parser()
    argv = ["train", "--out", str(tmp_path / "run"), "--physics", "sysid", "--full-horizon"]
    argv += ["--seed", "3", "--launcher", "rally", "--no-generalize", "--epsilon", "0.3"]
    config = config_from_args(parser.parse_args(argv))
    assert (config.physics, config.full_horizon, config.seed) == ("sysid", True, 3)
    assert (config.launcher, config.generalize, config.reps.epsilon) == ("rally", False, 0.3)
    default = config_from_args(parser.parse_args(["train", "--out", str(tmp_path / "b")]))
    assert (default.physics, default.full_horizon, default.generalize) == ("ittf", False, True)
