"""``tabletennis replay FILE.rrd``: open a recording in the viewer, or print what it holds.

With a display (``DISPLAY``/``WAYLAND_DISPLAY``) the file opens in the Rerun viewer; without one,
or with ``--summary``/``--json``, the episodes, outcomes, hit times and landing points are read
back from the file itself and printed. ``--png`` draws the top and side views of the episodes.
``--web`` serves the file to a browser with ``rerun --serve-web`` (bound to 127.0.0.1, ports
``--web-port`` and ``--grpc-port``), prints the address to open and serves until Ctrl-C.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
from pathlib import Path

from tabletennis.base.defaults import GRPC_PORT, WEB_VIEWER_PORT
from tabletennis.base.errors import UsageError
from tabletennis.cli.common import check_output_file, output_path, positive_int, print_json

NAME = "replay"
HELP = "open a recording in the Rerun viewer, or print what it holds (episodes, outcomes)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the replay arguments."""
    parser.add_argument("file", type=Path, metavar="FILE.rrd", help="a recording from `record`")
    parser.add_argument(
        "--summary",
        action="store_true",
        help="print what the file holds instead of opening the viewer",
    )
    parser.add_argument(
        "--web",
        action="store_true",
        help="serve the recording to a browser (rerun --serve-web on 127.0.0.1) until Ctrl-C",
    )
    parser.add_argument(
        "--web-port",
        type=positive_int,
        default=WEB_VIEWER_PORT,
        help="HTTP port of the web viewer (default %(default)s)",
    )
    parser.add_argument(
        "--grpc-port",
        type=positive_int,
        default=GRPC_PORT,
        help="port of the gRPC server that holds the recording (default %(default)s)",
    )
    parser.add_argument(
        "--png",
        type=output_path,
        metavar="FILE.png",
        help="also draw the episodes from above and the side",
    )


def _fmt(value: float, spec: str = ".3f") -> str:
    return format(value, spec) if math.isfinite(value) else "-"


def format_summary(summary) -> str:
    """The human-readable summary of a recording: one line per episode."""
    lines = [
        f"{summary.path}: {summary.episodes} episodes, success rate "
        f"{_fmt(summary.success_rate)}; "
        + ", ".join(f"{name} {count}" for name, count in summary.outcomes.items())
    ]
    if summary.metadata:
        lines.append("  " + ", ".join(f"{k}: {v}" for k, v in sorted(summary.metadata.items())))
    lines.append(f"{'episode':>7}  {'outcome':<13} {'primitive':>9} {'hit [s]':>8}  landing point")
    for k in range(summary.episodes):
        landing = summary.landing_points[k]
        where = (
            "(" + ", ".join(f"{v:.3f}" for v in landing) + ")"
            if all(math.isfinite(v) for v in landing)
            else "-"
        )
        lines.append(
            f"{k:>7}  {summary.labels[k]:<13} {int(summary.primitives[k]):>9} "
            f"{_fmt(summary.hit_times[k]):>8}  {where}"
        )
    return "\n".join(lines)


def serve(args: argparse.Namespace) -> int:
    """Serve the recording to a browser until the server ends or Ctrl-C; exit code 0."""
    from tabletennis.io.recording.viewer import serve_web, stop_server, web_viewer_url

    server = serve_web(args.file, args.web_port, args.grpc_port)
    print(f"serving {args.file}; open {web_viewer_url(args.web_port, args.grpc_port)}")
    print(
        "(add &renderer=webgl to the address in a browser without WebGPU; Ctrl-C stops)",
        flush=True,
    )
    try:
        code = server.wait()
    except KeyboardInterrupt:
        stop_server(server)
        return 0
    if code != 0:
        raise UsageError(f"rerun --serve-web exited with status {code} (its messages above)")
    return 0


def run(args: argparse.Namespace) -> int:
    """Open or summarise the recording; exit code 0, or 2 (via the CLI) for a bad file."""
    if args.web:
        return serve(args)
    from tabletennis.io.episode_plot import save_episode_figure
    from tabletennis.io.recording import reader, viewer

    if args.png is not None:
        check_output_file(args.png, "--png", suffixes=(".png",))
        paths = reader.read_episode_paths(args.file)
        summary = paths.summary
        save_episode_figure(
            args.png,
            paths.ball,
            paths.paddle,
            summary.labels,
            summary.landing_points,
            title=f"{args.file.name}: {summary.episodes} episodes",
        )
    else:
        summary = reader.summarize_recording(args.file)
    if args.json:
        out = summary.to_dict()
        out["viewer"] = False
        if args.png is not None:
            out["png"] = str(args.png)
        print_json(out)
        return 0
    if not args.summary and viewer.has_display():
        if viewer.display_reachable():
            viewer.open_in_viewer(args.file)
            print(f"opened {args.file} in the Rerun viewer")
            return 0
        display = os.environ.get("WAYLAND_DISPLAY") or os.environ.get("DISPLAY")
        print(
            f"tabletennis replay: warning: the display {display!r} cannot be reached; "
            "printing the summary instead",
            file=sys.stderr,
        )
    print(format_summary(summary))
    if args.png is not None:
        print(f"wrote {args.png}")
    return 0
