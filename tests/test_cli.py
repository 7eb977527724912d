import json
import subprocess
import sys

import pytest

from tabletennis import cli

#: Modules that a start-up or ``--help`` must not load: each costs seconds on a busy machine.
HEAVY = ("mujoco", "rerun", "matplotlib", "ray", "scipy")


def _heavy_modules_loaded(code: str) -> list[str]:
    """The ``HEAVY`` modules loaded by a fresh interpreter that runs ``code``."""
    loaded = f"sorted(m for m in {HEAVY!r} if m in sys.modules)"
    report = f"import json, sys; print(json.dumps({loaded}))"
    proc = subprocess.run(
        [sys.executable, "-c", code + "\n" + report],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout.strip().splitlines()[-1])


def test_importing_the_cli_loads_no_heavy_module():
    assert _heavy_modules_loaded("import tabletennis.cli") == []


def test_every_help_loads_no_heavy_module():
    """``tabletennis --help`` and ``tabletennis CMD --help`` build every option without them."""
    code = (
        "import contextlib, io\n"
        "from tabletennis import cli\n"
        "for argv in [['--help']] + [[m.NAME, '--help'] for m in cli.COMMANDS]:\n"
        "    with contextlib.redirect_stdout(io.StringIO()) as out:\n"
        "        try:\n"
        "            cli.main(argv)\n"
        "        except SystemExit as exc:\n"
        "            assert exc.code == 0, (argv, exc.code)\n"
        "    assert 'usage:' in out.getvalue(), argv\n"
    )
    assert _heavy_modules_loaded(code) == []


def test_the_light_defaults_are_the_ones_the_library_uses():
    """One source of truth: the modules that use a default re-export the light module's."""
    from tabletennis.base import defaults
    from tabletennis.io.recording import viewer
    from tabletennis.learning import config as training_config
    from tabletennis.learning import training
    from tabletennis.policy import gating, learners
    from tabletennis.runs import evaluation

    assert training.TrainingConfig is training_config.TrainingConfig
    assert gating.DEFAULT_TEMPERATURE == training.TrainingConfig().temperature
    assert evaluation.DEFAULT_BATCH_SIZE == training.TrainingConfig().batch_size
    assert learners.tuned_default is defaults.tuned_default and learners.METHODS is defaults.METHODS
    assert (viewer.WEB_VIEWER_PORT, viewer.GRPC_PORT) == (
        defaults.WEB_VIEWER_PORT,
        defaults.GRPC_PORT,
    )


def test_help_exits_zero(capsys):
    try:
        cli.main(["--help"])
    except SystemExit as exc:
        assert exc.code == 0
    assert "tabletennis" in capsys.readouterr().out


def test_unknown_command_is_one_line_exit_2():
    proc = subprocess.run(
        [sys.executable, "-m", "tabletennis.cli", "no-such-command"],
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr
    assert proc.stderr.strip().count("\n") <= 1 or "usage" in proc.stderr


def _run_with(monkeypatch, capsys, error: BaseException) -> tuple[int, str]:
    def fail(args):
        raise error

    monkeypatch.setattr(cli.replay, "run", fail)
    rc = cli.main(["replay", "whatever.rrd"])
    return rc, capsys.readouterr().err


def test_a_usage_error_is_one_line_and_exit_2(monkeypatch, capsys):
    from tabletennis.base.errors import UsageError

    rc, err = _run_with(monkeypatch, capsys, UsageError("no such preset 'x'\nsecond line"))
    assert rc == 2
    assert err == "tabletennis replay: error: no such preset 'x'\n"


def test_a_missing_file_is_one_line_and_exit_2(monkeypatch, capsys):
    rc, err = _run_with(monkeypatch, capsys, FileNotFoundError(2, "No such file", "gone.json"))
    assert rc == 2
    assert err == "tabletennis replay: error: gone.json: No such file\n"


def test_an_internal_error_is_not_disguised_as_bad_input(monkeypatch, capsys):
    rc, err = _run_with(monkeypatch, capsys, ValueError("operands could not be broadcast"))
    assert rc == 1
    assert "Traceback (most recent call last)" in err
    assert "ValueError: operands could not be broadcast" in err
    assert "internal error" in err.splitlines()[-1]


def test_bare_command_prints_the_commands_and_version_prints_the_version(capsys):
    assert cli.main([]) == 2
    err = capsys.readouterr().err
    assert "usage: tabletennis" in err and "evaluate" in err and "COMMAND --help" in err
    with pytest.raises(SystemExit) as exit_info:
        cli.main(["--version"])
    assert exit_info.value.code == 0
    from tabletennis import __version__

    assert capsys.readouterr().out.strip() == f"tabletennis {__version__}"
