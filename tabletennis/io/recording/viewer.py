"""The viewer process: open a recording in the Rerun viewer, or serve it to a browser.

``open_in_viewer`` starts the desktop viewer shipped with ``rerun-sdk`` where there is a
display (``has_display``, ``display_reachable``); ``serve_web`` runs ``rerun --serve-web`` with
both servers bound to 127.0.0.1, ``web_viewer_url`` is the address to open and ``stop_server``
ends it.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

from tabletennis.base.defaults import GRPC_PORT, WEB_VIEWER_PORT
from tabletennis.io.recording.reader import summarize_recording


def has_display(environ: Mapping[str, str] | None = None) -> bool:
    """Whether a graphical display is available (``DISPLAY`` or ``WAYLAND_DISPLAY`` is set)."""
    import os

    env = os.environ if environ is None else environ
    return bool(env.get("DISPLAY") or env.get("WAYLAND_DISPLAY"))


def display_reachable(environ: Mapping[str, str] | None = None, timeout: float = 1.0) -> bool:
    """Whether the display that ``DISPLAY`` / ``WAYLAND_DISPLAY`` names accepts a connection.

    X11: the socket ``/tmp/.X11-unix/X<n>`` for a local display (``:n``), TCP port 6000 + n of
    ``host:n``. Wayland: the socket ``$XDG_RUNTIME_DIR/$WAYLAND_DISPLAY``.
    """
    import os
    import socket

    env = os.environ if environ is None else environ
    wayland = env.get("WAYLAND_DISPLAY")
    if wayland:
        runtime = env.get("XDG_RUNTIME_DIR", "")
        if os.path.exists(wayland if wayland.startswith("/") else os.path.join(runtime, wayland)):
            return True
    display = env.get("DISPLAY", "")
    host, _, rest = display.rpartition(":")
    number = rest.split(".")[0]
    if not number.isdigit():
        return False
    try:
        if host in ("", "unix"):
            with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as sock:
                sock.settimeout(timeout)
                sock.connect(f"/tmp/.X11-unix/X{number}")
        else:
            socket.create_connection((host, 6000 + int(number)), timeout=timeout).close()
    except OSError:
        return False
    return True


def viewer_command(path: str | Path) -> list[str]:
    """The command that opens ``path`` in the Rerun viewer shipped with ``rerun-sdk``."""
    import sys

    return [sys.executable, "-m", "rerun_cli", str(path)]


#: Both servers listen here only: the recording is not shown to the network.
WEB_BIND = "127.0.0.1"


def web_viewer_command(
    path: str | Path, web_port: int = WEB_VIEWER_PORT, grpc_port: int = GRPC_PORT
) -> list[str]:
    """``rerun --serve-web`` for ``path``, both servers bound to 127.0.0.1."""
    import sys

    return [
        sys.executable, "-m", "rerun_cli", "--serve-web", "--bind", WEB_BIND,
        "--web-viewer-port", str(web_port), "--port", str(grpc_port), str(path),
    ]  # fmt: skip


def web_viewer_url(
    web_port: int = WEB_VIEWER_PORT, grpc_port: int = GRPC_PORT, renderer: str | None = None
) -> str:
    """The address that opens the served recording in a browser.

    Args:
        web_port: port of the web viewer.
        grpc_port: port of the gRPC proxy holding the recording.
        renderer: ``"webgl"`` for browsers without WebGPU (e.g. software GL), or None.
    """
    from urllib.parse import quote

    data = quote(f"rerun+http://{WEB_BIND}:{grpc_port}/proxy", safe="")
    url = f"http://{WEB_BIND}:{web_port}/?url={data}"
    return url + (f"&renderer={renderer}" if renderer else "")


def serve_web(
    path: str | Path, web_port: int = WEB_VIEWER_PORT, grpc_port: int = GRPC_PORT, log: Any = None
):
    """Start ``rerun --serve-web`` for a recording; returns the ``subprocess.Popen``.

    The server runs in a session of its own (``python -m rerun_cli`` starts the ``rerun`` binary
    as a child); stop both with ``stop_server``. ``log`` receives the server's output (a file
    object; None: this process's stderr).

    Raises:
        ValueError: The file is not a readable table-tennis recording.
    """
    import subprocess

    summarize_recording(path)
    return subprocess.Popen(  # noqa: S603
        web_viewer_command(path, web_port, grpc_port),
        stdout=subprocess.DEVNULL,
        stderr=log,
        start_new_session=True,
    )


def stop_server(server, timeout: float = 30.0) -> None:
    """Stop a ``serve_web`` server and the ``rerun`` process it started (its process group)."""
    import os
    import signal
    import subprocess

    try:
        os.killpg(server.pid, signal.SIGTERM)
    except ProcessLookupError:
        pass
    try:
        server.wait(timeout=timeout)
    except subprocess.TimeoutExpired:
        os.killpg(server.pid, signal.SIGKILL)
        server.wait()


def open_in_viewer(path: str | Path) -> None:
    """Open a recording in the Rerun viewer, detached (returns at once).

    Raises:
        ValueError: The file is not a readable table-tennis recording.
    """
    import subprocess

    summarize_recording(path)  # a clear error before a viewer window opens on a bad file
    subprocess.Popen(viewer_command(path), start_new_session=True)  # noqa: S603
