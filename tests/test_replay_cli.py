"""`tabletennis replay`: summary from the file itself, JSON, picture, viewer, clear errors."""

import json
import os
import subprocess
import sys
from dataclasses import dataclass

import mujoco
import numpy as np
import pytest
from mujoco import rollout

from tabletennis import cli
from tabletennis.io.recording import viewer
from tabletennis.io.recording.writer import PrimitiveChoices, RecordingOptions, write_recording
from tabletennis.physics.scene import ball_state_indices, home_ctrl, home_state, load_model

NAMES = {0: "RETURNED", 1: "MISS"}


@dataclass(frozen=True)
class Outcomes:
    label: np.ndarray
    hit_time: np.ndarray
    landing_point: np.ndarray


@pytest.fixture(scope="module")
def rrd(tmp_path_factory):
    """Two serves in the project's scene, the arm holding its home pose."""
    model = load_model("scene")
    qpos, qvel = ball_state_indices(model)
    initial = np.tile(home_state(model), (2, 1))
    initial[:, qpos[:3]] = [[-1.3, 0.1, 1.0], [-1.3, -0.2, 1.0]]
    initial[:, qvel[:3]] = [[5.0, 0.0, 1.5], [5.5, 0.2, 1.5]]
    control = np.tile(home_ctrl(model), (2, 600, 1))
    states, _ = rollout.rollout(model, mujoco.MjData(model), initial, control)
    kept = states[:, 9::10]
    outcomes = Outcomes(
        label=np.array([0, 1]),
        hit_time=np.array([0.42, np.nan]),
        landing_point=np.array([[-0.9, 0.3, 0.78], [np.nan] * 3]),
    )
    path = tmp_path_factory.mktemp("replay") / "two.rrd"
    write_recording(
        path,
        model,
        kept,
        kept[0, :, 0],
        outcomes,
        choices=PrimitiveChoices(primitives=np.array([3, 5])),
        options=RecordingOptions(label_names=NAMES),
    )
    return path


def _run(*argv, display=None):
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    if display:
        env["DISPLAY"] = display
    return subprocess.run(
        [sys.executable, "-m", "tabletennis.cli", "replay", *map(str, argv)],
        capture_output=True,
        text=True,
        env=env,
    )


def test_headless_replay_prints_what_the_file_holds(rrd):
    proc = _run(rrd)
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.strip().splitlines()
    assert "2 episodes" in lines[0] and "RETURNED 1" in lines[0] and "MISS 1" in lines[0]
    assert lines[1].split()[0] == "episode"
    assert lines[2].split()[:4] == ["0", "RETURNED", "3", "0.420"]
    assert "(-0.900, 0.300, 0.780)" in lines[2]
    assert lines[3].split() == ["1", "MISS", "5", "-", "-"]


def test_json_is_one_object_read_from_the_file(rrd):
    proc = _run(rrd, "--json", display=":99")  # --json never opens a viewer
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout)
    assert proc.stdout.count("\n") == 1
    assert out["episodes"] == 2 and out["outcomes"] == {"RETURNED": 1, "MISS": 1}
    assert out["viewer"] is False
    first, second = out["per_episode"]
    assert first["hit_time"] == pytest.approx(0.42) and second["hit_time"] is None
    assert first["landing_point"] == pytest.approx([-0.9, 0.3, 0.78])
    assert [first["primitive"], second["primitive"]] == [3, 5]


def test_png_draws_the_episodes(rrd, tmp_path):
    png = tmp_path / "episodes.png"
    assert cli.main(["replay", str(rrd), "--summary", "--png", str(png)]) == 0
    data = png.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    width, height = int.from_bytes(data[16:20], "big"), int.from_bytes(data[20:24], "big")
    assert width > height > 300


def test_corrupted_file_is_one_line_exit_2_in_a_fresh_process(rrd, tmp_path):
    path = tmp_path / "bad.rrd"
    path.write_bytes(rrd.read_bytes()[:3000])
    proc = _run(path)
    assert proc.returncode == 2
    assert proc.stdout == ""
    assert "Traceback" not in proc.stderr
    assert proc.stderr.count("\n") == 1 and str(path) in proc.stderr


@pytest.mark.parametrize("kind", ["missing", "garbage", "truncated", "empty", "folder"])
def test_bad_file_is_one_line_exit_2(rrd, tmp_path, kind, monkeypatch, capsys):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    path = tmp_path / "bad.rrd"
    if kind == "garbage":
        path.write_bytes(np.random.default_rng(0).bytes(5000))
    elif kind == "truncated":
        path.write_bytes(rrd.read_bytes()[:3000])
    elif kind == "empty":
        path.write_bytes(b"")
    elif kind == "folder":
        path.mkdir()
    assert cli.main(["replay", str(path), "--json"]) == 2
    out, err = capsys.readouterr()
    assert out == ""
    assert err.count("\n") == 1 and err.startswith("tabletennis replay: error: ")
    assert str(path) in err


def test_viewer_opens_where_there_is_a_display(rrd, monkeypatch, capsys):
    launched = []
    monkeypatch.setenv("DISPLAY", ":0")
    monkeypatch.setattr(viewer, "display_reachable", lambda *args, **kwargs: True)
    monkeypatch.setattr(subprocess, "Popen", lambda cmd, **kw: launched.append(cmd))
    assert cli.main(["replay", str(rrd)]) == 0
    assert launched == [viewer.viewer_command(rrd)]
    assert launched[0][-1] == str(rrd)
    assert "viewer" in capsys.readouterr().out
    # --summary prints instead, even with a display.
    assert cli.main(["replay", str(rrd), "--summary"]) == 0
    assert len(launched) == 1 and "2 episodes" in capsys.readouterr().out


def test_viewer_is_not_started_for_a_bad_file(tmp_path, monkeypatch):
    launched = []
    monkeypatch.setenv("DISPLAY", ":0")
    monkeypatch.setattr(subprocess, "Popen", lambda cmd, **kw: launched.append(cmd))
    bad = tmp_path / "bad.rrd"
    bad.write_bytes(b"RRF2 but not really")
    assert cli.main(["replay", str(bad)]) == 2
    assert launched == []


def test_display_detection():
    assert viewer.has_display({"DISPLAY": ":0"})
    assert viewer.has_display({"WAYLAND_DISPLAY": "wayland-0"})
    assert not viewer.has_display({"DISPLAY": ""})
    assert not viewer.has_display({})


def test_display_reachability():
    """A display counts only where something accepts a connection."""
    import socket

    assert not viewer.display_reachable({"DISPLAY": ":97"})  # no X server
    assert not viewer.display_reachable({"DISPLAY": "nonsense"})
    with socket.socket() as server:
        server.bind(("127.0.0.1", 0))
        server.listen()
        port = server.getsockname()[1]
        if port < 6000:
            pytest.skip("the free port is below X11's 6000")
        assert viewer.display_reachable({"DISPLAY": f"127.0.0.1:{port - 6000}"})
