"""Episode videos: written headlessly, decoded back (skipped without GL or the [video] extra)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from tabletennis.io.rendering import VIDEO_FPS, VIDEO_HOLD, frame_indices, rendering_unavailable
from tabletennis.physics.constants import EPISODE_HORIZON

imageio = pytest.importorskip("imageio.v2")
pytest.importorskip("imageio_ffmpeg")
#: Real-time frames of a whole episode: 0, 1/30, ..., EPISODE_HORIZON s.
EPISODE_FRAMES = round(EPISODE_HORIZON * VIDEO_FPS) + 1
needs_gl = pytest.mark.skipif(
    rendering_unavailable() is not None, reason=str(rendering_unavailable())
)


def _decode(path):
    reader = imageio.get_reader(path)
    try:
        return [frame for frame in reader], reader.get_meta_data()["fps"]
    finally:
        reader.close()


def test_frames_are_real_time():
    times = np.arange(0, 321) * 0.005  # 1.6 s kept every 5 ms (any length)
    idx = frame_indices(times, VIDEO_FPS)
    assert len(idx) == 49 + round(VIDEO_HOLD * VIDEO_FPS)  # 0, 1/30, ..., 1.6 s, then the hold
    np.testing.assert_allclose(times[idx[:49]], np.arange(49) / VIDEO_FPS, atol=0.0026)
    assert (idx[49:] == 320).all()


@needs_gl
def test_video_of_an_episode_decodes_back(tmp_path):
    from tabletennis.policy.gating import initial_policy
    from tabletennis.primitives.library import default_library
    from tabletennis.runs.episodes import video_episodes
    from tabletennis.stimulus.source import BallSource

    library = default_library()
    incoming = BallSource().draw(0, 1, np.random.default_rng([0, 0]))
    indices = initial_policy("distance", library).greedy(incoming.stimulus)
    path = tmp_path / "one.mp4"
    outcomes, written = video_episodes(
        path, library, incoming.balls, indices, stimulus=incoming.stimulus, size=(160, 96)
    )
    frames, fps = _decode(path)
    assert written == len(frames) == EPISODE_FRAMES + round(VIDEO_HOLD * VIDEO_FPS)
    assert fps == VIDEO_FPS
    assert frames[0].shape == (96, 160, 3)
    assert not np.array_equal(frames[0], frames[40])  # the ball and the arm moved
    band = frames[5][:8].astype(int)  # the caption band: dark, with coloured text
    assert band.mean() < 80 and band.max() > 150
    assert not list(tmp_path.glob(".*.tmp*"))  # written atomically, no temporary left


@needs_gl
def test_record_cli_writes_a_video(tmp_path, capsys):
    from tabletennis.cli import main

    out, video = tmp_path / "r.rrd", tmp_path / "r.mp4"
    args = ["record", "--episodes", "1", "--out", str(out), "--video", str(video), "--json"]
    assert main(args) == 0
    printed = json.loads(capsys.readouterr().out)
    assert printed["video"] == str(video)
    frames, _ = _decode(video)
    assert len(frames) == EPISODE_FRAMES + round(VIDEO_HOLD * VIDEO_FPS)
    assert frames[0].shape == (360, 640, 3)


def test_bad_video_paths_are_usage_errors(tmp_path, capsys):
    from tabletennis.cli import main

    assert main(["render", "--video", str(tmp_path / "v.avi")]) == 2
    assert ".mp4" in capsys.readouterr().err
    assert main(["render"]) == 2
    assert "--video" in capsys.readouterr().err
