"""Reliability of outputs: kills while writing, one writer per run folder, safe resume, stdout.

The command lines run in processes forked from one preloaded interpreter
(``test_bad_input.ForkedCli``). Kill tests stop a writer at seeded random moments (SIGKILL, SIGINT,
SIGTERM) and at the rename of its atomic write, then check that the file under the final name is
either the previous one, byte for byte, or complete, and that only our own temporary files
(``.NAME.tabletennis-PID-XXXX.tmp``) are left beside it. The training cases run on the synthetic
bandit of ``test_kill_resume`` (real training loop, checkpoints and locks; no MuJoCo).
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from test_bad_input import ForkedCli
from test_kill_resume import _BANDIT, assert_same_run, train_argv

from tabletennis.base.files import (
    LOCK_NAME,
    FolderLock,
    atomic_output,
    is_our_temporary,
    remove_stale_temporaries,
)

_RECORD = ["record", "--episodes", "2", "--threads", "1", "--init", "uniform"]


def _strays(folder: Path, keep: set[str]) -> list[str]:
    """Files in ``folder`` other than ``keep`` that are not our temporaries."""
    return sorted(
        p.name for p in folder.iterdir() if p.name not in keep and not is_our_temporary(p)
    )


@pytest.fixture(scope="module")
def real(tmp_path_factory):
    """A fork server on the real simulator and its folder."""
    root = tmp_path_factory.mktemp("reliability")
    cli = ForkedCli(root)
    yield cli, root
    cli.close()


@pytest.fixture(scope="module")
def bandit(tmp_path_factory):
    """Two fork servers on the synthetic bandit (for concurrent runs) and their folder."""
    root = tmp_path_factory.mktemp("reliability_bandit")
    one, two = ForkedCli(root, setup=_BANDIT), ForkedCli(root, setup=_BANDIT)
    assert one(["train", "--help"])[0] == 0 and two(["train", "--help"])[0] == 0
    rc, _, err = one(train_argv("reference"))
    assert rc == 0, err
    yield one, two, root
    one.close()
    two.close()


def _summary(path: Path) -> dict:
    from tabletennis.io.recording.reader import summarize_recording

    return summarize_recording(path).to_dict()


#: Kills of ``record``: (signal, None: at a seeded random moment | [k, "before"|"after"]: at the
#: k-th rename). The fast set kills at the rename (the moment a non-atomic writer tears the
#: file) and once with Ctrl-C; the slow set adds seeded random moments of every signal.
_RECORD_KILLS_FAST = [("SIGKILL", [1, "before"]), ("SIGKILL", [1, "after"]), ("SIGINT", None)]
_RECORD_KILLS_SLOW = [("SIGKILL", None)] * 4 + [("SIGINT", None)] * 2 + [("SIGTERM", None)] * 2


@pytest.mark.parametrize(
    "kills",
    [
        pytest.param(_RECORD_KILLS_FAST, id="at-rename"),
        pytest.param(_RECORD_KILLS_SLOW + _RECORD_KILLS_FAST, id="random", marks=pytest.mark.slow),
    ],
)
def test_record_killed_while_writing_leaves_the_previous_file_or_a_complete_one(real, kills):
    """``record --out victim.rrd`` killed while writing: old file intact or the new one whole."""
    cli, root = real
    folder = root / f"record_kills_{len(kills)}"
    folder.mkdir()
    rc, _, err = cli([*_RECORD, "--seed", "1", "--out", f"{folder.name}/victim.rrd"])
    assert rc == 0, err
    victim = folder / "victim.rrd"
    old = victim.read_bytes()
    argv = [*_RECORD, "--seed", "2", "--out", f"{folder.name}/victim.rrd", "--json"]
    t0 = time.perf_counter()
    rc, out, err = cli(argv)
    seconds = time.perf_counter() - t0
    assert rc == 0, err
    new_seed = json.loads(out)["metadata"]["seed"]
    shutil.copy(folder / "victim.rrd", root / "new.rrd")
    new = (root / "new.rrd").read_bytes()
    rng = np.random.default_rng(18)
    results = []
    for signal_name, at_replace in kills:
        victim.write_bytes(old)
        remove_stale_temporaries(folder)  # those of the killed runs before
        if at_replace:
            rc, _, err = cli(argv, kill_at_replace=at_replace)
        else:
            delay = float(rng.uniform(0.1, 1.0) * seconds)
            rc, _, err = cli(argv, kill_after=delay, signal=signal_name)
        data = victim.read_bytes()
        if data != old:  # only a complete new recording may replace the old one
            assert data == new or _summary(victim)["metadata"]["seed"] == new_seed
        assert _strays(folder, {"victim.rrd"}) == []
        if signal_name == "SIGINT" and rc != 0:
            assert rc == 130 and "Traceback" not in err, err
            assert not any(is_our_temporary(p) for p in folder.iterdir())  # cleaned up
        results.append((signal_name, rc, "old" if data == old else "new"))
    print(results)
    assert {r[2] for r in results} >= {"old"}
    assert ("SIGKILL", -9, "old") in results  # killed before its rename: the old file stays
    assert _summary(victim)["episodes"] == 2


def _gl_available() -> bool:
    code = (
        "import os; os.environ.setdefault('MUJOCO_GL', 'egl')\n"
        "from tabletennis.io.rendering import _gl_context\n"
        "c = _gl_context(8, 8); c.make_current(); c.free()\n"
    )
    return subprocess.run([sys.executable, "-c", code], capture_output=True).returncode == 0


@pytest.mark.slow
def test_render_killed_while_writing_leaves_the_previous_picture(real):
    """``render --out x.png`` killed at random moments: the old PNG, or a complete new one."""
    if not _gl_available():
        pytest.skip("no EGL OpenGL context")
    import matplotlib.image

    cli, root = real
    folder = root / "render_kills"
    folder.mkdir()
    argv = ["render", "--width", "96", "--height", "64", "--out", "render_kills/x.png"]
    rc, _, err = cli([*argv, "--seed", "1"])
    assert rc == 0, err
    old = (folder / "x.png").read_bytes()
    t0 = time.perf_counter()
    assert cli([*argv, "--seed", "2"])[0] == 0
    seconds = time.perf_counter() - t0
    new = (folder / "x.png").read_bytes()
    assert new != old
    rng = np.random.default_rng(5)
    outcomes = []
    for signal_name in ("SIGKILL", "SIGKILL", "SIGKILL", "SIGINT", "SIGTERM", "replace"):
        (folder / "x.png").write_bytes(old)
        if signal_name == "replace":
            rc, _, err = cli([*argv, "--seed", "2"], kill_at_replace=[1, "before"])
        else:
            delay = float(rng.uniform(0.2, 1.0) * seconds)
            rc, _, err = cli([*argv, "--seed", "2"], kill_after=delay, signal=signal_name)
        data = (folder / "x.png").read_bytes()
        assert data in (old, new)
        assert matplotlib.image.imread(folder / "x.png").shape[:2] == (64, 96)
        assert _strays(folder, {"x.png"}) == []
        outcomes.append((signal_name, rc, "old" if data == old else "new"))
    print(outcomes)
    assert ("replace", -9, "old") in outcomes


@pytest.mark.slow
def test_train_record_every_killed_while_recording_resumes_and_records_again(real):
    """``train --record-every 1`` killed at the rename of its first recording, then resumed."""
    cli, root = real
    args = ["train", "--init", "uniform", "--iterations", "2", "--episodes-per-iteration", "2",
            "--batch-size", "2", "--threads", "1", "--record-every", "1",
            "--out", "rec_run"]  # fmt: skip
    # renames: 1 the first checkpoint, 2 recordings/iteration_0000.rrd, 3 policy, 4 metrics, ...
    rc, _, err = cli(args, kill_at_replace=[2, "before"])
    assert rc == -9, err
    recordings = root / "rec_run" / "recordings"
    assert not (recordings / "iteration_0000.rrd").exists()  # never torn under its name
    assert any(is_our_temporary(p) for p in recordings.iterdir())
    # the resumed run's renames: 1 iteration_0000.rrd, 2-4 its checkpoint, 5 iteration_0001.rrd
    rc, _, err = cli(["train", "--out", "rec_run", "--resume"], kill_at_replace=[5, "after"])
    assert rc == -9, err  # killed after the second recording's rename, before its checkpoint
    rc, _, err = cli(["train", "--out", "rec_run", "--resume", "--json"])
    assert rc == 0, err
    names = sorted(p.name for p in recordings.iterdir())
    assert names == ["iteration_0000.rrd", "iteration_0001.rrd"]  # temporaries cleared
    for name in names:
        assert _summary(recordings / name)["episodes"] == 4


def test_two_records_to_one_file_leave_a_complete_recording(tmp_path):
    """Two concurrent ``record --out same.rrd``: the file is one of the two, whole."""
    one, two = ForkedCli(tmp_path), ForkedCli(tmp_path)
    try:
        one.submit([*_RECORD, "--seed", "1", "--out", "same.rrd"])
        two.submit([*_RECORD, "--seed", "2", "--out", "same.rrd"])
        (rc1, _, err1), (rc2, _, err2) = one.result(), two.result()
    finally:
        one.close()
        two.close()
    assert (rc1, rc2) == (0, 0), (err1, err2)
    assert _summary(tmp_path / "same.rrd")["metadata"]["seed"] in (1, 2)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["same.rrd"]


def test_two_trainings_on_one_folder_only_one_proceeds(bandit):
    """Two ``train`` on one ``--out`` at once: one runs, the other gets one line and exit 2."""
    one, two, root = bandit
    one.submit(train_argv("shared"))
    two.submit([*train_argv("shared")[:-1], "--seed", "12", "--json"])
    results = [one.result(), two.result()]
    codes = sorted(rc for rc, _, _ in results)
    assert codes == [0, 2], results
    refused = next(err for rc, _, err in results if rc == 2)
    assert len(refused.strip().splitlines()) == 1 and "Traceback" not in refused
    assert "being written by process" in refused or "already holds a training run" in refused
    winner = 11 if results[0][0] == 0 else 12
    checkpoint = json.loads((root / "shared" / "checkpoint.json").read_text())
    assert checkpoint["config"]["seed"] == winner and checkpoint["iteration"] == 8
    if winner == 11:
        assert_same_run(root / "shared", root / "reference")  # the winner's run alone


def test_a_live_lock_refuses_and_a_stale_one_is_taken_over(bandit):
    """A lock held by a live process refuses ``train`` naming its pid; a dead owner's does not."""
    one, _, root = bandit
    out = root / "locked"
    out.mkdir()
    with FolderLock(out):
        rc, _, err = one(train_argv(out))
    assert rc == 2 and f"being written by process {os.getpid()}" in err, err
    assert not (out / LOCK_NAME).exists()
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    (out / LOCK_NAME).write_text(f"{dead.pid}\n")  # left by a process that is gone
    rc, _, err = one(train_argv(out))
    assert rc == 0, err
    assert not (out / LOCK_NAME).exists()
    assert_same_run(out, root / "reference")


def test_resume_takes_the_runs_options_from_its_checkpoint(bandit):
    """``train --out DIR --resume`` alone continues the run with its own options."""
    one, _, root = bandit
    out = root / "bare_resume"
    rc, _, _ = one(train_argv(out), kill_at_replace=[10, "after"])  # 3 iterations checkpointed
    assert rc == -9
    rc, stdout, err = one(["train", "--out", str(out), "--resume", "--json"])
    assert rc == 0, err
    assert json.loads(stdout)["iterations"] == 8
    assert_same_run(out, root / "reference")
    # the same option given again is fine; a different one is refused, naming the difference
    rc, _, err = one(["train", "--out", str(out), "--resume", "--epsilon", "0.4", "--json"])
    assert rc == 0, err
    refused = [
        ("--epsilon", "0.3", "epsilon (run: 0.4, now: 0.3)"),
        ("--seed", "3", "seed (run: 11, now: 3)"),
        ("--init", "distance", "init (run: 'uniform', now: 'distance')"),
    ]
    for flag, value, named in refused:
        rc, _, err = one(["train", "--out", str(out), "--resume", flag, value])
        assert rc == 2 and named in err and len(err.strip().splitlines()) == 1, err


def test_resume_refuses_a_folder_without_a_run_and_keeps_the_users_files(bandit):
    one, _, root = bandit
    rc, _, err = one(["train", "--out", "no_such_run", "--resume"])
    assert rc == 2 and "no such folder" in err, err
    assert not (root / "no_such_run").exists()  # a typo creates nothing
    mine = root / "my_folder"
    mine.mkdir()
    (mine / "notes.tmp").write_text("mine")
    (mine / ".draft.json.tmp").write_text("mine too")
    (mine / ".x.json.tabletennis-1-abc.tmp").write_text("looks like ours, pid 1 is alive")
    rc, _, err = one(["train", "--out", "my_folder", "--resume"])
    assert rc == 2 and "holds no training run" in err, err
    rc, _, err = one(train_argv(mine))  # a fresh run there keeps them too
    assert rc == 0, err
    assert (mine / "notes.tmp").read_text() == "mine"
    assert (mine / ".draft.json.tmp").read_text() == "mine too"
    assert (mine / ".x.json.tabletennis-1-abc.tmp").exists()


def test_resume_refuses_input_files_whose_content_changed(bandit):
    """The checkpoint holds the sha256 of the balls and library files: a change is refused."""
    one, _, root = bandit
    for option, name in (("--balls", "balls_file"), ("--library", "library_file")):
        path = root / f"{name}.json"
        path.write_text("[1]\n")
        out = root / f"fingerprint_{name}"
        argv = [*train_argv(out)[:-1], option, str(path)]
        rc, _, err = one(argv, kill_at_replace=[1, "after"])  # after the first checkpoint
        assert rc == -9, err
        path.write_text("[2]\n")  # same path, other content
        rc, _, err = one(["train", "--out", str(out), "--resume"])
        assert rc == 2 and "changed since the run started" in err and str(path) in err, err
        path.write_text("[1]\n")
    rc, _, err = one(["train", "--out", str(out), "--resume", "--json"])  # restored: resumes
    assert rc == 0, err


@pytest.mark.parametrize(
    ("mode", "json_flag", "code", "message"),
    [
        ("broken", True, 0, ""),
        ("broken", False, 0, ""),
        ("full", True, 2, "cannot write to standard output: No space left on device"),
        ("full", False, 2, "cannot write to standard output: No space left on device"),
        ("closed", True, 2, "cannot write to standard output: Bad file descriptor"),
    ],
)
def test_stdout_that_cannot_be_written(real, mode, json_flag, code, message):
    """A broken pipe ends quietly (exit 0); a full or closed stdout is one line and exit 2."""
    cli, _ = real
    rc, _, err = cli(["library", *(["--json"] if json_flag else [])], stdout=mode)
    assert rc == code, err
    assert "Traceback" not in err
    assert (err.strip() == "") if not message else (message in err and err.count("\n") == 1), err


def test_stdout_closed_in_a_fresh_interpreter(tmp_path):
    """``tabletennis library --json >&-``: Python starts with no stdout at all."""
    proc = subprocess.run(
        f"{sys.executable} -m tabletennis.cli library --json >&-",
        shell=True,
        capture_output=True,
        text=True,
        cwd=tmp_path,
    )
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.strip().endswith("error: standard output is closed"), proc.stderr


def test_atomic_output_names_the_file_and_cleans_up_on_a_write_error(tmp_path):
    """An OSError without a file name (a full disk while writing) is given the final name."""
    import errno

    path = tmp_path / "out.bin"
    path.write_bytes(b"old")
    with pytest.raises(OSError) as info, atomic_output(path):
        raise OSError(errno.ENOSPC, "No space left on device")
    assert info.value.filename == str(path) and info.value.errno == errno.ENOSPC
    assert path.read_bytes() == b"old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.bin"]


def test_remove_stale_temporaries_only_removes_ours_of_dead_writers(tmp_path):
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    ours_dead = tmp_path / f".a.json.tabletennis-{dead.pid}-x1y2.tmp"
    ours_live = tmp_path / f".a.json.tabletennis-{os.getpid()}-x1y2.tmp.png"
    users = [tmp_path / n for n in ("a.tmp", ".a.tmp", ".a.json.tmp", ".a.tabletennis.tmp")]
    for p in (ours_dead, ours_live, *users):
        p.write_text("x")
    assert remove_stale_temporaries(tmp_path) == [ours_dead]
    assert all(p.exists() for p in (ours_live, *users))


def test_replay_with_an_unreachable_display_prints_the_summary(real):
    """``DISPLAY`` names no X server: a warning and the summary, not 'opened the viewer'."""
    cli, root = real
    rc, _, err = cli([*_RECORD, "--episodes", "1", "--out", "for_replay.rrd"])
    assert rc == 0, err
    rc, out, err = cli(["replay", "for_replay.rrd"], env={"DISPLAY": ":97"})
    assert rc == 0, err
    assert "opened" not in out and "1 episodes" in out
    assert err.count("\n") == 1 and "the display ':97' cannot be reached" in err


def _ball(vel_y: float) -> dict:
    fields = ("pos_x", "pos_y", "pos_z", "vel_x", "vel_y", "vel_z", "w_vel_x", "w_vel_y", "w_vel_z")
    return dict.fromkeys(fields, 0.0) | {"pos_y": 1.2, "pos_z": 0.3, "vel_y": vel_y, "vel_z": 1.0}


def test_balls_flying_away_from_the_robot_are_reported(real):
    """A ``--balls`` file with a ball flying away: one warning line, counted, then the run."""
    cli, root = real
    (root / "away.json").write_text(json.dumps([_ball(-4.0), _ball(4.0), _ball(3.0)]))
    rc, out, err = cli(["evaluate", "--balls", "away.json", "--episodes", "1", "--threads", "1",
                        "--json"])  # fmt: skip
    assert rc == 0, err
    lines = [x for x in err.splitlines() if "warning" in x]
    assert lines == [
        "tabletennis: warning: 2 of 3 balls in away.json fly away from the robot "
        "(they count as misses)"
    ]


def test_a_read_only_cache_is_reported_once(tmp_path, monkeypatch, caplog):
    """The rally cache cannot be written: one warning naming it (the run goes on)."""
    from tabletennis.stimulus import rally

    balls = tmp_path / "three.json"
    balls.write_text(json.dumps([_ball(-4.0), _ball(-5.0), _ball(4.0)]))
    (tmp_path / "cache_file").write_text("a file where the cache folder should be\n")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache_file"))
    with caplog.at_level("WARNING", logger="tabletennis.warnings"):
        try:
            rally.rally_pool(str(balls))
        except ValueError:
            pass  # whether these balls arrive does not matter here
    warnings = [r.getMessage() for r in caplog.records if "rally cache" in r.getMessage()]
    assert len(warnings) == 1 and "cache_file" in warnings[0], warnings
