"""``tabletennis render``: a headless picture of the scene (skipped without an EGL/OSMesa GL)."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

from tabletennis.cli import main


def _gl_available() -> tuple[bool, str]:
    backend = os.environ.get("MUJOCO_GL", "egl") or "egl"
    code = (
        "import os; os.environ.setdefault('MUJOCO_GL', 'egl')\n"
        "from tabletennis.io.rendering import _gl_context\n"
        "c = _gl_context(8, 8); c.make_current(); c.free()\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    reason = (proc.stderr.strip().splitlines() or ["?"])[-1]
    return (
        proc.returncode == 0,
        f"no {backend} OpenGL context ({reason}); on Debian install libegl1",
    )


@pytest.fixture(scope="module")
def gl():
    ok, reason = _gl_available()
    if not ok:
        pytest.skip(reason)


def test_render_writes_a_png_of_the_scene(gl, tmp_path, capsys):
    import matplotlib.image

    out = tmp_path / "scene.png"
    code = main(["render", "--out", str(out), "--width", "320", "--height", "180", "--json"])
    assert code == 0
    printed = json.loads(capsys.readouterr().out)
    assert printed == {"out": str(out), "width": 320, "height": 180}
    image = matplotlib.image.imread(out)
    assert image.shape[:2] == (180, 320)
    rgb = image[..., :3]
    assert rgb.std() > 0.05  # not a blank frame
    blue = (rgb[..., 2] > rgb[..., 0] + 0.3).mean()  # the table top
    assert blue > 0.02


def test_render_rejects_a_bad_output(tmp_path, capsys):
    assert main(["render", "--out", str(tmp_path / "scene.jpg")]) == 2
    assert "png" in capsys.readouterr().err
    assert main(["render", "--out", str(tmp_path / "missing" / "scene.png")]) == 2
