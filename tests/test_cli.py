import subprocess
import sys

from tabletennis import cli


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
    from tabletennis.errors import UsageError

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
