"""A recording opened in Rerun's web viewer in a real browser (a slow test; Debian's chromium).

``rerun --serve-web`` (``tabletennis.io.recording.viewer.serve_web``, both servers on
127.0.0.1) serves a fresh recording; Playwright drives the system's chromium, headless with
software GL (SwiftShader), to the viewer's address; the test waits until the 3D view shows the
table (its blue top fills part of the view region: the welcome page that shows first has none)
and keeps the screenshot (``TABLETENNIS_SCREENSHOT=FILE.png`` copies it there).

Skips without Playwright (the ``[browser]`` extra) or without chromium (``apt-get install
chromium``; or name a binary in ``TABLETENNIS_CHROMIUM``). Playwright's own browser download
(``playwright install``) is not needed.
"""

from __future__ import annotations

import io
import os
import shutil
import socket
import time

import numpy as np
import pytest

#: Seconds the viewer may take to show the recording (about 20 s on an idle 2-core machine).
LOAD_TIMEOUT = 300.0
#: Fractions of the 3D view region that must be the table's blue, and of the gating view that
#: must be its coloured bars, for the recording to count as loaded.
MIN_TABLE_FRACTION = 0.02
MIN_BARS_FRACTION = 0.005
CHROMIUM_FLAGS = ["--use-angle=swiftshader", "--enable-unsafe-swiftshader", "--no-sandbox"]


def _chromium() -> str | None:
    named = os.environ.get("TABLETENNIS_CHROMIUM")
    if named:
        return named if os.access(named, os.X_OK) else None
    return shutil.which("chromium") or shutil.which("chromium-browser")


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _wait_for_port(port: int, timeout: float) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        with socket.socket() as s:
            if s.connect_ex(("127.0.0.1", port)) == 0:
                return
        time.sleep(0.2)
    raise TimeoutError(f"nothing listens on 127.0.0.1:{port} after {timeout} s")


def _pixels(png: bytes) -> np.ndarray:
    from PIL import Image

    return np.asarray(Image.open(io.BytesIO(png)).convert("RGB")).astype(int)


def table_fraction(png: bytes) -> float:
    """Fraction of the 3D view's region (left 3/5 right of the side panel) that is table blue."""
    rgb = _pixels(png)
    h, w, _ = rgb.shape
    view = rgb[int(0.1 * h) : int(0.7 * h), int(0.2 * w) : int(0.5 * w)]
    r, g, b = view[..., 0], view[..., 1], view[..., 2]
    blue = (b > 60) & (b > r + 50) & (b > g + 30)
    return float(blue.mean())


def bars_fraction(png: bytes) -> float:
    """Fraction of the gating view's region (top of the right-hand column) in saturated colour.

    The bars of π(i | s) appear there once the episodes' data (not only the static scene
    logged first) has streamed into the viewer; before that the view is empty grey and white.
    """
    rgb = _pixels(png)
    h, w, _ = rgb.shape
    view = rgb[int(0.08 * h) : int(0.28 * h), int(0.54 * w) : int(0.76 * w)]
    return float((view.max(axis=2) - view.min(axis=2) > 60).mean())


def test_table_fraction_tells_the_scene_from_the_welcome_page():
    from PIL import Image

    def png(colour):
        image = np.full((100, 200, 3), 245, dtype=np.uint8)
        image[30:60, 50:110] = colour
        out = io.BytesIO()
        Image.fromarray(image).save(out, format="PNG")
        return out.getvalue()

    assert table_fraction(png((245, 245, 245))) == 0.0
    assert table_fraction(png((20, 70, 150))) > MIN_TABLE_FRACTION
    assert bars_fraction(png((200, 200, 200))) == 0.0


@pytest.mark.slow
def test_recording_shows_in_the_web_viewer(tmp_path):
    sync_api = pytest.importorskip("playwright.sync_api", reason="needs the [browser] extra")
    chromium = _chromium()
    if chromium is None:
        pytest.skip("no chromium: apt-get install chromium (or set TABLETENNIS_CHROMIUM)")
    from tabletennis.cli import main
    from tabletennis.io.recording import viewer

    rrd = tmp_path / "episodes.rrd"
    assert main(["record", "--episodes", "2", "--out", str(rrd)]) == 0
    web, grpc = _free_port(), _free_port()
    with open(tmp_path / "rerun.log", "w") as log:
        server = viewer.serve_web(rrd, web, grpc, log=log)
    try:
        _wait_for_port(web, 60)
        _wait_for_port(grpc, 60)
        shot, fraction, bars = None, 0.0, 0.0
        with sync_api.sync_playwright() as p:
            browser = p.chromium.launch(
                executable_path=chromium, headless=True, args=CHROMIUM_FLAGS
            )
            try:
                page = browser.new_page(viewport={"width": 1280, "height": 800})
                page.goto(viewer.web_viewer_url(web, grpc, renderer="webgl"))
                start = time.monotonic()
                while time.monotonic() - start < LOAD_TIMEOUT:
                    page.wait_for_timeout(5000)
                    shot = page.screenshot(timeout=120_000)
                    fraction, bars = table_fraction(shot), bars_fraction(shot)
                    if fraction > MIN_TABLE_FRACTION and bars > MIN_BARS_FRACTION:
                        break
                waited = time.monotonic() - start
            finally:
                browser.close()
    finally:
        viewer.stop_server(server)
    assert shot is not None
    (tmp_path / "viewer.png").write_bytes(shot)
    if os.environ.get("TABLETENNIS_SCREENSHOT"):
        with open(os.environ["TABLETENNIS_SCREENSHOT"], "wb") as out:
            out.write(shot)
    assert fraction > MIN_TABLE_FRACTION and bars > MIN_BARS_FRACTION, (
        f"after {waited:.0f} s the 3D view region is {fraction:.1%} table blue and the gating "
        f"view {bars:.1%} bars (screenshot {tmp_path / 'viewer.png'})"
    )
    print(f"recording shown after {waited:.0f} s")


def test_web_viewer_address_and_command_stay_on_localhost():
    from tabletennis.io.recording import viewer

    assert viewer.web_viewer_url(9090, 9876, renderer="webgl") == (
        "http://127.0.0.1:9090/?url=rerun%2Bhttp%3A%2F%2F127.0.0.1%3A9876%2Fproxy&renderer=webgl"
    )
    command = viewer.web_viewer_command("x.rrd", 9091, 9877)
    assert command[command.index("--bind") + 1] == "127.0.0.1"
    assert command[command.index("--web-viewer-port") + 1] == "9091"
    assert command[command.index("--port") + 1] == "9877"
    assert "--serve-web" in command and command[-1] == "x.rrd"


def test_replay_web_refuses_a_file_that_is_not_a_recording(tmp_path, capsys):
    from tabletennis.cli import main

    bad = tmp_path / "bad.rrd"
    bad.write_bytes(b"not a recording")
    assert main(["replay", str(bad), "--web"]) == 2
    assert capsys.readouterr().err.strip()
