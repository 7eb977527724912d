"""Bad input on every command: one line on stderr naming the problem, exit code 2, no traceback.

Every case of ``CASES`` runs the real command line (``tabletennis.cli.main``) in its own
process. Starting a fresh interpreter costs about 2 s of imports per case on a busy 2-core
machine, so the cases run in processes forked from one interpreter that has imported the package
once (``_FORK_SERVER``): each child redirects its stdout and stderr to files, runs
``cli.main(argv)`` and exits with its code (an uncaught exception prints its traceback and exits
with 1, as the interpreter does). ``test_fork_server_agrees_with_a_fresh_interpreter`` checks on a
few cases that ``python -m tabletennis.cli`` gives the same exit code and message.
"""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

#: Runs ``cli.main`` in a forked child per request: a JSON object per line on stdin (``argv``,
#: ``cwd``; optionally ``kill_after`` seconds (with ``signal``, default SIGKILL), or
#: ``kill_at_replace`` [k, "before" | "after"]: the child SIGKILLs itself at its k-th
#: ``os.replace``, the last step of every atomic write; ``stdout``: "closed", "full" (/dev/full)
#: or "broken" (a pipe whose reader is gone) instead of a file; ``env``: variables to set), a
#: JSON object {rc, out, err} per line on stdout (rc -9: killed). ``sys.argv[1]`` is code run
#: first (e.g. to swap the simulator for a synthetic one in the children).
_FORK_SERVER = r"""
import json, os, signal, sys, tempfile, time, traceback
import tabletennis.cli as cli
# The commands import their heavy modules when they run: import them once, here, for all children.
import tabletennis.runs.evaluation, tabletennis.policy.gating, tabletennis.primitives.library
import tabletennis.learning.training, tabletennis.runs.oracle, tabletennis.runs.ray_backend
import tabletennis.runs.episodes
import tabletennis.io.rendering, tabletennis.stimulus.source, tqdm
import tabletennis.io.recording.writer, tabletennis.io.recording.viewer
import tabletennis.io.episode_plot, tabletennis.io.plots
import matplotlib
matplotlib.use("Agg")
import matplotlib.pyplot
exec(sys.argv[1])

def hook_replace(k, when):
    real, calls = os.replace, [0]
    def replace(src, dst):
        calls[0] += 1
        if calls[0] == k and when == "before":
            os.kill(os.getpid(), signal.SIGKILL)
        real(src, dst)
        if calls[0] == k and when == "after":
            os.kill(os.getpid(), signal.SIGKILL)
    os.replace = replace

for line in sys.stdin:
    request = json.loads(line)
    # Create both files before forking: a child killed before it opens them still leaves them.
    (out_fd, out_path), (err_fd, err_path) = tempfile.mkstemp(), tempfile.mkstemp()
    os.close(out_fd); os.close(err_fd)
    sys.stdout.flush(); sys.stderr.flush()
    pid = os.fork()
    if pid == 0:
        os.chdir(request["cwd"])
        for fd, path in ((1, out_path), (2, err_path)):
            handle = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
            os.dup2(handle, fd); os.close(handle)
        os.environ.update(request.get("env", {}))
        mode = request.get("stdout")
        if mode == "closed":
            os.close(1)
        elif mode == "full":
            handle = os.open("/dev/full", os.O_WRONLY); os.dup2(handle, 1); os.close(handle)
        elif mode == "broken":
            r, w = os.pipe(); os.close(r); os.dup2(w, 1); os.close(w)
        if request.get("kill_at_replace"):
            hook_replace(*request["kill_at_replace"])
        try:
            code = cli.main(request["argv"])
        except SystemExit as exc:
            code = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
        except BaseException:
            traceback.print_exc(); code = 1
        sys.stdout.flush(); sys.stderr.flush()
        os._exit(int(code or 0))
    delay = request.get("kill_after")
    deadline = None if delay is None else time.monotonic() + delay
    while True:
        done, status = os.waitpid(pid, 0 if deadline is None else os.WNOHANG)
        if done:
            break
        if time.monotonic() >= deadline:
            os.kill(pid, getattr(signal, request.get("signal", "SIGKILL")))
            deadline = None
        else:
            time.sleep(0.002)
    reply = {"rc": os.waitstatus_to_exitcode(status)}
    for key, path in (("out", out_path), ("err", err_path)):
        with open(path, errors="replace") as handle:
            reply[key] = handle.read()
        os.unlink(path)
    print(json.dumps(reply), flush=True)
"""


class ForkedCli:
    """A long-lived interpreter that runs each command line in a forked child.

    Args:
        cwd: the children's working directory.
        setup: Python code the server runs once before forking any child.
    """

    def __init__(self, cwd: Path, setup: str = "") -> None:
        env = dict(os.environ, OPENBLAS_NUM_THREADS="1")
        env.pop("TABLETENNIS_DEBUG", None)
        self.cwd = cwd
        self.proc = subprocess.Popen(
            [sys.executable, "-c", _FORK_SERVER, setup],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            text=True,
            env=env,
        )

    def __call__(self, argv: list[str], **options) -> tuple[int, str, str]:
        """Run ``tabletennis <argv>`` in a child; returns (exit code, stdout, stderr).

        ``options``: ``kill_after`` (seconds, with ``signal``: a name, default "SIGKILL"),
        ``kill_at_replace`` ([k, "before"|"after"]), ``stdout`` ("closed"|"full"|"broken").
        """
        self.submit(argv, **options)
        return self.result()

    def submit(self, argv: list[str], **options) -> None:
        """Start ``tabletennis <argv>`` in a child without waiting (then call ``result``)."""
        request = {"argv": argv, "cwd": str(self.cwd), **options}
        self.proc.stdin.write(json.dumps(request) + "\n")
        self.proc.stdin.flush()

    def result(self) -> tuple[int, str, str]:
        """Wait for the child that ``submit`` started: (exit code, stdout, stderr)."""
        reply = json.loads(self.proc.stdout.readline())
        return reply["rc"], reply["out"], reply["err"]

    def close(self) -> None:
        """Stop the server."""
        self.proc.stdin.close()
        self.proc.wait(timeout=30)


def _policy_files(root: Path) -> None:
    """Policy files: good, truncated, empty, binary, wrong version, of another library."""
    from tabletennis.policy.gating import initial_policy
    from tabletennis.primitives.library import default_library

    policy = initial_policy("uniform", default_library())
    policy.save(root / "policy.json")
    text = (root / "policy.json").read_text()
    (root / "truncated.json").write_text(text[: len(text) // 2])
    (root / "empty.json").write_text("")
    (root / "binary.json").write_bytes(bytes(range(128, 256)) * 3)
    doc = json.loads(text)
    (root / "v99.json").write_text(json.dumps(doc | {"version": 99}))
    no_weights = {k: v for k, v in doc.items() if k != "weights"}
    (root / "no_weights.json").write_text(json.dumps(no_weights))
    other = type(policy)(policy.weights, policy.features, "0123456789abcdef", "other")
    other.save(root / "other_library.json")


def _library_files(root: Path) -> None:
    """Library files: truncated, wrong version, a smaller (other) library, bad entries."""
    from tabletennis.primitives.library import DEFAULT_LIBRARY_PATH

    text = DEFAULT_LIBRARY_PATH.read_text()
    (root / "lib_truncated.json").write_text(text[: len(text) // 2])
    doc = json.loads(text)
    (root / "lib_v99.json").write_text(json.dumps(doc | {"version": 99}))
    (root / "lib_small.json").write_text(json.dumps(doc | {"primitives": doc["primitives"][:5]}))
    (root / "lib_bad_entry.json").write_text(json.dumps(doc | {"primitives": [{"name": "x"}]}))
    (root / "lib_empty.json").write_text(json.dumps(doc | {"primitives": []}))


def _hand_edited_files(root: Path) -> None:
    """Hand-edited policy, ball, library and checkpoint files."""
    from tabletennis.primitives.library import DEFAULT_LIBRARY_PATH

    doc = json.loads((root / "policy.json").read_text())
    deep = "[" * 5000 + "]" * 5000
    feats = doc["features"]
    row, rows = len(doc["weights"][0]), len(doc["weights"])
    edits = {
        "pol_features_null": doc | {"features": None},
        "pol_features_list": doc | {"features": [1, 2]},
        "pol_grid_floats": doc | {"features": feats | {"grid": [5.0, 4.0]}},
        "pol_y_range_short": doc | {"features": feats | {"y_range": [0.1]}},
        "pol_centre_nan": doc | {"features": feats | {"velocity_centre": [float("nan"), 0, 0]}},
        "pol_scale_inf": doc | {"features": feats | {"velocity_scale": [float("inf"), 1, 1]}},
        "pol_weights_huge": doc | {"weights": [[1e308] * row] * rows},
        "pol_weights_strings": doc | {"weights": [["1"] * row] * rows},
    }  # fmt: skip
    for name, edited in edits.items():
        (root / f"{name}.json").write_text(json.dumps(edited))
    (root / "pol_deep.json").write_text(json.dumps(doc)[:-1] + ', "x": ' + deep + "}")
    fields = ("pos_x", "pos_y", "pos_z", "vel_x", "vel_y", "vel_z", "w_vel_x", "w_vel_y", "w_vel_z")
    ball = dict.fromkeys(fields, 0.5)
    (root / "balls_strings.json").write_text(json.dumps([ball | {"vel_x": "-3.0"}]))
    (root / "balls_bool.json").write_text(json.dumps([ball | {"pos_z": True}]))
    (root / "balls_deep.json").write_text(deep)
    lib = json.loads(DEFAULT_LIBRARY_PATH.read_text())
    (root / "lib_deep.json").write_text(json.dumps(lib)[:-1] + ', "x": ' + deep + "}")
    bad_q = lib["primitives"][0] | {"q_hit": [0.0] * 6}
    (root / "lib_short_q.json").write_text(json.dumps(lib | {"primitives": [bad_q]}))
    nan_t = lib["primitives"][0] | {"hitting_time": float("nan")}
    (root / "lib_nan_time.json").write_text(json.dumps(lib | {"primitives": [nan_t]}))
    checkpoint = {"format": "tabletennis-training-checkpoint", "version": 1,
                  "config": {}, "iteration": 1, "policy": doc, "initial_policy": doc,
                  "metrics": {"iteration": 0}, "buffer": []}  # fmt: skip
    for name, edited in (
        ("ckpt_metrics_type", checkpoint),
        ("ckpt_buffer_type", checkpoint | {"metrics": [{"iteration": 0}], "buffer": "x"}),
        ("ckpt_iteration_text", checkpoint | {"iteration": "1"}),
    ):
        (root / name).mkdir()
        (root / name / "checkpoint.json").write_text(json.dumps(edited))
    (root / "ckpt_deep").mkdir()
    (root / "ckpt_deep" / "checkpoint.json").write_text(deep)
    (root / "not_a_run").mkdir()
    (root / "not_a_run" / "notes.tmp").write_text("the user's\n")
    (root / "loop").symlink_to("loop")  # a symlink loop
    # a folder nobody may write: a read-only one for a user, /proc (not writable) for root
    if os.geteuid() == 0:
        (root / "ro_dir").symlink_to("/proc")
    else:
        (root / "ro_dir").mkdir()
        (root / "ro_dir").chmod(0o555)


def _ball_files(root: Path) -> None:
    fields = ("pos_x", "pos_y", "pos_z", "vel_x", "vel_y", "vel_z", "w_vel_x", "w_vel_y", "w_vel_z")
    ball = dict.fromkeys(fields, 0.5)
    (root / "balls_nan.json").write_text(json.dumps([ball | {"vel_x": float("nan")}]))
    (root / "balls_missing_field.json").write_text(json.dumps([{"pos_x": 1.0}]))
    (root / "balls_empty.json").write_text("[]")
    (root / "balls_not_json.json").write_text("pos_x, pos_y\n1, 2\n")


def _recording_files(root: Path, cli) -> None:
    """A real recording (one episode), truncated copies, a foreign Rerun file, a text file."""
    rc, _, err = cli(["record", "--episodes", "1", "--threads", "1", "--out", "real.rrd"])
    assert rc == 0, err
    data = (root / "real.rrd").read_bytes()
    (root / "half.rrd").write_bytes(data[: len(data) // 2])
    (root / "header_only.rrd").write_bytes(data[:64])
    (root / "empty.rrd").write_bytes(b"")
    (root / "text.rrd").write_text("not a recording\n")
    import rerun as rr

    rec = rr.RecordingStream("another-application")
    rec.save(str(root / "foreign.rrd"))
    rec.log("points", rr.Points3D([[0.0, 0.0, 0.0]]))
    rec.flush()
    del rec


@pytest.fixture(scope="module")
def workdir(tmp_path_factory):
    root = tmp_path_factory.mktemp("bad_input")
    (root / "a_file").write_text("I am a file, not a folder\n")
    (root / "a_dir").mkdir()
    (root / "a_dir.rrd").mkdir()
    (root / "a_dir.json").mkdir()
    (root / "a_dir.png").mkdir()
    _policy_files(root)
    _library_files(root)
    _ball_files(root)
    _hand_edited_files(root)
    for name, text in (
        ("ckpt_truncated", '{"format": "tabletennis-training-checkpoint", "vers'),
        ("ckpt_v9", '{"format": "tabletennis-training-checkpoint", "version": 9}'),
        ("ckpt_not_ours", '{"format": "something-else", "version": 1}'),
        ("ckpt_fields", '{"format": "tabletennis-training-checkpoint", "version": 1}'),
        ("ckpt_list", "[1, 2, 3]"),
    ):
        (root / name).mkdir()
        (root / name / "checkpoint.json").write_text(text)
    return root


@pytest.fixture(scope="module")
def cli(workdir):
    runner = ForkedCli(workdir)
    _recording_files(workdir, runner)
    yield runner
    runner.close()


_TRAIN = ["--iterations", "1", "--episodes-per-iteration", "2", "--batch-size", "2"]
_EVAL = ["--episodes", "2", "--threads", "1"]
#: (id, argv, pattern the one-line message must match[, marks]).
CASES = [
    # unknown preset, on every command that takes one
    ("train-unknown-preset", ["train", "--launcher", "nope", "--out", "t1", *_TRAIN],
     r"unknown launcher preset 'nope'"),
    ("evaluate-unknown-preset", ["evaluate", "--launcher", "nope", *_EVAL],
     r"unknown launcher preset 'nope'"),
    ("oracle-unknown-preset", ["oracle", "--launcher", "nope", *_EVAL],
     r"unknown launcher preset 'nope'"),
    ("record-unknown-preset", ["record", "--launcher", "nope", "--out", "r1.rrd"],
     r"unknown launcher preset 'nope'"),
    ("train-unknown-init", ["train", "--init", "nope", "--out", "t2", *_TRAIN],
     r"unknown initial policy 'nope'"),
    ("evaluate-unknown-init", ["evaluate", "--init", "nope", *_EVAL],
     r"unknown initial policy 'nope'"),
    ("record-unknown-init", ["record", "--init", "nope", "--out", "r2.rrd"],
     r"unknown initial policy 'nope'"),
    # epsilon and other numbers
    ("epsilon-zero", ["train", "--epsilon", "0", "--out", "t3"], r"--epsilon.*positive"),
    ("epsilon-negative", ["train", "--epsilon", "-0.5", "--out", "t3"], r"--epsilon.*positive"),
    ("epsilon-nan", ["train", "--epsilon", "nan", "--out", "t3"], r"--epsilon.*finite"),
    ("epsilon-inf", ["train", "--epsilon", "inf", "--out", "t3"], r"--epsilon.*finite"),
    ("epsilon-text", ["train", "--epsilon", "half", "--out", "t3"], r"--epsilon.*'half'"),
    ("temperature-zero", ["train", "--temperature", "0", "--out", "t3"], r"--temperature"),
    ("l2-negative", ["train", "--l2", "-1", "--out", "t3"], r"--l2"),
    ("entropy-loss-negative", ["train", "--entropy-loss", "-0.1", "--out", "t3"],
     r"--entropy-loss"),
    ("reuse-negative", ["train", "--reuse", "-1", "--out", "t3"], r"--reuse"),
    ("threads-zero", ["evaluate", "--threads", "0"], r"--threads.*positive"),
    ("seed-negative", ["evaluate", "--seed", "-1", *_EVAL], r"--seed: expected an integer >= 0"),
    ("seed-text", ["evaluate", "--seed", "one", *_EVAL], r"--seed"),
    # non-positive episode counts
    ("train-iterations-zero", ["train", "--iterations", "0", "--out", "t3"],
     r"--iterations.*positive"),
    ("train-episodes-zero", ["train", "--episodes-per-iteration", "0", "--out", "t3"],
     r"--episodes-per-iteration.*positive"),
    ("train-episodes-negative", ["train", "--episodes-per-iteration", "-3", "--out", "t3"],
     r"--episodes-per-iteration.*positive"),
    ("train-batch-zero", ["train", "--batch-size", "0", "--out", "t3"], r"--batch-size"),
    ("evaluate-episodes-zero", ["evaluate", "--episodes", "0"], r"--episodes.*positive"),
    ("evaluate-episodes-negative", ["evaluate", "--episodes", "-5"], r"--episodes.*positive"),
    ("evaluate-episodes-text", ["evaluate", "--episodes", "many"], r"--episodes"),
    ("oracle-episodes-zero", ["oracle", "--episodes", "0"], r"--episodes.*positive"),
    ("record-episodes-zero", ["record", "--episodes", "0", "--out", "r3.rrd"],
     r"--episodes.*positive"),
    ("record-first-failures-zero", ["record", "--first-failures", "0", "--out", "r3.rrd"],
     r"--first-failures.*positive"),
    ("render-width-zero", ["render", "--width", "0", "--out", "x.png"], r"--width"),
    # policy files: missing, truncated, wrong version, not a policy, another library
    ("policy-missing", ["evaluate", "--policy", "nope.json", *_EVAL],
     r"nope\.json does not exist"),
    ("policy-truncated", ["evaluate", "--policy", "truncated.json", *_EVAL],
     r"truncated\.json is truncated"),
    ("policy-empty", ["evaluate", "--policy", "empty.json", *_EVAL], r"empty\.json is truncated"),
    ("policy-binary", ["evaluate", "--policy", "binary.json", *_EVAL],
     r"binary\.json is not a text"),
    ("policy-wrong-version", ["evaluate", "--policy", "v99.json", *_EVAL],
     r"v99\.json.*version 99"),
    ("policy-missing-field", ["evaluate", "--policy", "no_weights.json", *_EVAL],
     r"no_weights\.json is malformed"),
    ("policy-is-a-folder", ["evaluate", "--policy", "a_dir.json", *_EVAL],
     r"a_dir\.json is a folder"),
    ("policy-is-a-library", ["evaluate", "--policy", "lib_small.json", *_EVAL],
     r"lib_small\.json is not a gating policy"),
    ("policy-other-library", ["evaluate", "--policy", "other_library.json", *_EVAL],
     r"belongs to library '0123456789ab'"),
    ("policy-vs-given-library", ["evaluate", "--policy", "policy.json", "--library",
                                 "lib_small.json", *_EVAL], r"belongs to library"),
    ("record-policy-truncated", ["record", "--policy", "truncated.json", "--out", "r4.rrd"],
     r"truncated\.json is truncated"),
    ("record-policy-other-library", ["record", "--policy", "other_library.json", "--out",
                                     "r4.rrd"], r"belongs to library"),
    ("train-init-truncated", ["train", "--init", "truncated.json", "--out", "t4", *_TRAIN],
     r"truncated\.json is truncated"),
    ("train-init-wrong-version", ["train", "--init", "v99.json", "--out", "t4", *_TRAIN],
     r"version 99"),
    ("train-init-other-library", ["train", "--init", "other_library.json", "--out", "t4",
                                  *_TRAIN], r"belongs to library"),
    ("train-init-binary", ["train", "--init", "binary.json", "--out", "t4", *_TRAIN],
     r"binary\.json is not a text"),
    # library files
    ("library-missing", ["evaluate", "--library", "nolib.json", *_EVAL], r"nolib\.json"),
    ("library-truncated", ["evaluate", "--library", "lib_truncated.json", *_EVAL],
     r"lib_truncated\.json.*truncated"),
    ("library-wrong-version", ["evaluate", "--library", "lib_v99.json", *_EVAL],
     r"lib_v99\.json.*version 99"),
    ("library-is-a-policy", ["evaluate", "--library", "policy.json", *_EVAL],
     r"policy\.json.*not a primitive library"),
    ("library-bad-entry", ["evaluate", "--library", "lib_bad_entry.json", *_EVAL],
     r"malformed primitive"),
    ("library-no-primitives", ["evaluate", "--library", "lib_empty.json", *_EVAL],
     r"no primitives"),
    ("library-binary", ["evaluate", "--library", "binary.json", *_EVAL],
     r"binary\.json: not a library file"),
    ("library-is-a-folder", ["evaluate", "--library", "a_dir.json", *_EVAL], r"a_dir\.json"),
    ("inspect-library-truncated", ["library", "--library", "lib_truncated.json"],
     r"lib_truncated\.json.*truncated"),
    ("inspect-library-missing", ["library", "--library", "nolib.json"], r"nolib\.json"),
    ("oracle-library-truncated", ["oracle", "--library", "lib_truncated.json", *_EVAL],
     r"truncated"),
    ("train-library-truncated", ["train", "--library", "lib_truncated.json", "--out", "t5",
                                 *_TRAIN], r"truncated"),
    ("record-library-wrong-version", ["record", "--library", "lib_v99.json", "--out", "r5.rrd"],
     r"version 99"),
    ("library-build-and-inspect", ["library", "--library", "policy.json", "--out", "l.json"],
     r"either --out .* or --library"),
    # ball files
    ("balls-missing", ["evaluate", "--balls", "nob.json", *_EVAL], r"nob\.json does not exist"),
    ("balls-nan", ["evaluate", "--balls", "balls_nan.json", *_EVAL], r"non-finite"),
    ("balls-missing-field", ["oracle", "--balls", "balls_missing_field.json", *_EVAL],
     r"numeric fields"),
    ("balls-empty", ["record", "--balls", "balls_empty.json", "--out", "r6.rrd"], r"non-empty"),
    ("balls-not-json", ["train", "--balls", "balls_not_json.json", "--out", "t6", *_TRAIN],
     r"not a JSON"),
    ("balls-and-launcher", ["evaluate", "--balls", "x.json", "--launcher", "slow"],
     r"not allowed with"),
    # output folders and files that cannot be written
    ("train-out-is-a-file", ["train", "--out", "a_file", *_TRAIN],
     r"output folder a_file is a file"),
    ("train-out-under-a-file", ["train", "--out", "a_file/run", *_TRAIN],
     r"cannot create output folder a_file/run: a_file is a file"),
    ("record-out-is-a-folder", ["record", "--out", "a_dir.rrd", "--episodes", "1"],
     r"a_dir\.rrd is a folder"),
    ("record-out-under-a-file", ["record", "--out", "a_file/x.rrd", "--episodes", "1"],
     r"a_file is not a folder"),
    ("render-out-is-a-folder", ["render", "--out", "a_dir"], r"a_dir"),
    ("render-out-under-a-file", ["render", "--out", "a_file/x.png"],
     r"a_file/x\.png: a_file is not a folder"),
    ("render-out-is-a-png-folder", ["render", "--out", "a_dir.png"], r"a_dir\.png is a folder"),
    ("library-out-is-a-folder", ["library", "--out", "a_dir.json"], r"a_dir\.json is a folder"),
    ("library-out-under-a-file", ["library", "--out", "a_file/l.json"],
     r"a_file/l\.json: a_file is not a folder"),
    # resuming from a damaged or foreign training folder
    ("resume-truncated-checkpoint", ["train", "--resume", "--out", "ckpt_truncated", *_TRAIN],
     r"checkpoint\.json is truncated"),
    ("resume-wrong-version", ["train", "--resume", "--out", "ckpt_v9", *_TRAIN], r"version 9"),
    ("resume-foreign-checkpoint", ["train", "--resume", "--out", "ckpt_not_ours", *_TRAIN],
     r"not a training checkpoint"),
    ("resume-checkpoint-missing-fields", ["train", "--resume", "--out", "ckpt_fields", *_TRAIN],
     r"checkpoint\.json is malformed: missing or bad field 'config'"),
    ("resume-checkpoint-not-an-object", ["train", "--resume", "--out", "ckpt_list", *_TRAIN],
     r"ckpt_list/checkpoint\.json is not a training checkpoint"),
    # recordings that are not recordings
    ("replay-missing", ["replay", "nope.rrd", "--summary"], r"not found: nope\.rrd"),
    ("replay-folder", ["replay", "a_dir.rrd", "--summary"], r"not a recording file"),
    ("replay-text-file", ["replay", "text.rrd", "--summary"], r"text\.rrd is not a readable"),
    ("replay-empty-file", ["replay", "empty.rrd", "--json"], r"empty\.rrd is not a readable"),
    ("replay-policy-file", ["replay", "policy.json", "--summary"], r"not a readable Rerun"),
    ("replay-truncated", ["replay", "half.rrd", "--summary"], r"half\.rrd is not a readable"),
    ("replay-header-only", ["replay", "header_only.rrd", "--json"], r"header_only\.rrd"),
    ("replay-truncated-png", ["replay", "half.rrd", "--png", "h.png"], r"half\.rrd"),
    ("record-png-under-a-file", ["record", "--out", "r7.rrd", "--png", "a_file/x.png"],
     r"--png a_file/x\.png: a_file is not a folder"),
    ("replay-foreign-rerun-file", ["replay", "foreign.rrd", "--summary"],
     r"not a table-tennis recording"),
    # hand-edited files (the field at fault named), bounded nesting, finite values
    ("policy-features-null", ["evaluate", "--policy", "pol_features_null.json", *_EVAL],
     r"pol_features_null\.json is malformed: field 'features' must be an object"),
    ("policy-features-list", ["evaluate", "--policy", "pol_features_list.json", *_EVAL],
     r"field 'features' must be an object"),
    ("policy-grid-floats", ["evaluate", "--policy", "pol_grid_floats.json", *_EVAL],
     r"field 'features\.grid' must hold integers"),
    ("policy-y-range-short", ["evaluate", "--policy", "pol_y_range_short.json", *_EVAL],
     r"field 'features\.y_range' must have 2 entries"),
    ("policy-centre-nan", ["evaluate", "--policy", "pol_centre_nan.json", *_EVAL],
     r"field 'features\.velocity_centre' contains NaN"),
    ("policy-scale-inf", ["record", "--policy", "pol_scale_inf.json", "--out", "r8.rrd"],
     r"field 'features\.velocity_scale' contains NaN or infinity"),
    ("policy-weights-huge", ["evaluate", "--policy", "pol_weights_huge.json", *_EVAL],
     r"field 'weights' has entries of magnitude over 1e\+100"),
    ("policy-weights-strings", ["evaluate", "--policy", "pol_weights_strings.json", *_EVAL],
     r"field 'weights' must hold numbers"),
    ("policy-deeply-nested", ["evaluate", "--policy", "pol_deep.json", *_EVAL],
     r"pol_deep\.json is malformed: nested too deeply"),
    ("train-init-deeply-nested", ["train", "--init", "pol_deep.json", "--out", "t7", *_TRAIN],
     r"nested too deeply"),
    ("balls-number-as-string", ["evaluate", "--balls", "balls_strings.json", *_EVAL],
     r"ball state 0: field 'vel_x' is '-3\.0'.*numeric fields"),
    ("balls-boolean", ["oracle", "--balls", "balls_bool.json", *_EVAL],
     r"ball state 0: field 'pos_z' is True"),
    ("balls-deeply-nested", ["evaluate", "--balls", "balls_deep.json", *_EVAL],
     r"nested too deeply"),
    ("library-deeply-nested", ["evaluate", "--library", "lib_deep.json", *_EVAL],
     r"lib_deep\.json is malformed: nested too deeply"),
    ("library-short-q-hit", ["library", "--library", "lib_short_q.json"],
     r"field 'q_hit' must have 7 entries"),
    ("library-nan-time", ["evaluate", "--library", "lib_nan_time.json", *_EVAL],
     r"field 'hitting_time' must be finite"),
    ("resume-metrics-wrong-type", ["train", "--resume", "--out", "ckpt_metrics_type"],
     r"field 'metrics' must be a list"),
    ("resume-buffer-wrong-type", ["train", "--resume", "--out", "ckpt_buffer_type"],
     r"field 'buffer' must be a list"),
    ("resume-iteration-text", ["train", "--resume", "--out", "ckpt_iteration_text"],
     r"field 'iteration' must be an integer"),
    ("resume-deeply-nested", ["train", "--resume", "--out", "ckpt_deep"], r"nested too deeply"),
    # --resume of a folder with no run
    ("resume-no-such-folder", ["train", "--resume", "--out", "no_such_run_dir"],
     r"cannot resume no_such_run_dir: no such folder"),
    ("resume-not-a-run", ["train", "--resume", "--out", "not_a_run"],
     r"cannot resume not_a_run: it holds no training run"),
    # outputs that cannot be written, found before the work
    ("train-out-empty", ["train", "--out", "", *_TRAIN], r"--out: expected a path"),
    ("record-out-empty", ["record", "--out", ""], r"--out: expected a path"),
    ("render-out-empty", ["render", "--out", ""], r"--out: expected a path"),
    ("library-out-empty", ["library", "--out", ""], r"--out: expected a path"),
    ("record-png-not-png", ["record", "--out", "r9.rrd", "--png", "pic.txt"],
     r"--png must be a \.png file, got pic\.txt"),
    ("replay-png-not-png", ["replay", "real.rrd", "--png", "pic.txt"], r"--png must be a \.png"),
    ("library-out-read-only", ["library", "--out", "ro_dir/l.json"],
     r"cannot write --out ro_dir/l\.json: ro_dir: (Permission denied|Read-only|No such file)"),
    ("train-out-read-only", ["train", "--out", "ro_dir/run", *_TRAIN],
     r"cannot write output folder ro_dir/run: ro_dir"),
    ("record-out-read-only", ["record", "--out", "ro_dir/x.rrd"], r"cannot write --out ro_dir"),
    ("render-out-read-only", ["render", "--out", "ro_dir/x.png"], r"cannot write --out ro_dir"),
    ("record-png-read-only", ["record", "--out", "r9.rrd", "--png", "ro_dir/x.png"],
     r"cannot write --png ro_dir/x\.png"),
    ("record-out-symlink-loop", ["record", "--out", "loop/x.rrd"],
     r"cannot write --out loop/x\.rrd: Too many levels of symbolic links"),
    ("train-out-symlink-loop", ["train", "--out", "loop/run", *_TRAIN], r"loop"),
    ("record-out-device", ["record", "--out", "/dev/null"], r"/dev/null is not a regular file"),
    # sizes bounded before allocating, the limit in the message
    ("record-episodes-huge", ["record", "--episodes", "10000000000", "--out", "r10.rrd"],
     r"--episodes 10000000000 needs about .* GB of memory"),
    ("render-huge", ["render", "--width", "100000", "--height", "100000", "--out", "h.png"],
     r"--width: expected a positive integer of at most 8192"),
    ("render-wide", ["render", "--width", "20000", "--height", "1", "--out", "h.png"],
     r"--width: expected a positive integer of at most 8192"),
    ("render-time-huge", ["render", "--time", "1e9", "--out", "h.png"],
     r"--time: expected a number > 0 and at most 10"),
    ("evaluate-threads-huge", ["evaluate", "--threads", "1000", "--episodes", "2"],
     r"--threads: expected a positive integer of at most 128"),
    # options without effect in a combination
    ("temperature-with-policy", ["evaluate", "--policy", "policy.json", "--temperature", "0.1",
                                 *_EVAL], r"--temperature has no effect"),
    ("with-success-alone", ["record", "--with-success", "--out", "r11.rrd"],
     r"--with-success needs --first-failures"),
    # unknown command and options
    ("unknown-command", ["serve"], r"invalid choice: 'serve'"),
    ("unknown-option", ["evaluate", "--episodez", "3"], r"unrecognized arguments: --episodez"),
    ("missing-required-out", ["train"], r"--out"),
]  # fmt: skip


#: Cases whose failure shows only without ``--json`` (a progress bar opened before the error).
_WITHOUT_JSON = {"train-out-is-a-file", "train-out-under-a-file"}


def _params():
    """Every second case also asks for ``--json`` (which must keep stdout empty too)."""
    for i, case in enumerate(CASES):
        marks = case[3:] if len(case) > 3 else ()
        argv = [*case[1], "--json"] if i % 2 and case[0] not in _WITHOUT_JSON else case[1]
        yield pytest.param(argv, case[2], id=case[0], marks=marks)


def _check_one_line_exit_2(rc: int, out: str, err: str, pattern: str) -> None:
    assert "Traceback" not in err, err
    assert rc == 2, (rc, err)
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert "error" in lines[0] and re.search(pattern, lines[0]), lines[0]
    assert out == ""


@pytest.mark.parametrize(("argv", "pattern"), list(_params()))
def test_bad_input_is_one_line_and_exit_code_2(cli, argv, pattern):
    rc, out, err = cli(argv)
    _check_one_line_exit_2(rc, out, err, pattern)


def test_table_covers_every_command():
    from tabletennis.cli import COMMANDS

    used = {case[1][0] for case in CASES}
    assert {module.NAME for module in COMMANDS} <= used
    assert len({case[0] for case in CASES}) == len(CASES)


@pytest.mark.parametrize("case", ["policy-truncated", "epsilon-zero", "replay-foreign-rerun-file"])
def test_fork_server_agrees_with_a_fresh_interpreter(cli, workdir, case):
    argv, pattern = next((c[1], c[2]) for c in CASES if c[0] == case)
    proc = subprocess.run(
        [sys.executable, "-m", "tabletennis.cli", *argv],
        capture_output=True,
        text=True,
        cwd=workdir,
    )
    _check_one_line_exit_2(proc.returncode, proc.stdout, proc.stderr, pattern)
    assert (proc.returncode, proc.stderr) == cli(argv)[::2]


def test_a_good_command_still_succeeds(cli):
    """The harness itself: a valid command exits 0 and prints one JSON object."""
    rc, out, err = cli(["replay", "real.rrd", "--json"])
    assert rc == 0, err
    assert json.loads(out)["episodes"] == 1
