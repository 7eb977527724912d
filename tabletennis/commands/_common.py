"""Arguments and helpers shared by several sub-commands: counts, ball sources, progress bars."""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path
from typing import Any

from tqdm import tqdm

from tabletennis.backends import Backend, LocalBackend
from tabletennis.config import OPTION
from tabletennis.errors import UsageError
from tabletennis.ray_backend import RayBackend


def _number(text: str, cast, accept, unparsable: str, out_of_range: str):
    """Parse ``text`` with ``cast`` and check ``accept(value)``; argparse errors name the problem.

    ``out_of_range`` may use ``{value}`` (the parsed number) and ``{text}`` (as typed).
    """
    try:
        value = cast(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{unparsable}, got {text!r}") from None
    if not accept(value):
        raise argparse.ArgumentTypeError(out_of_range.format(value=value, text=text))
    return value


def positive_int(text: str) -> int:
    """An argparse type: an integer > 0."""
    message = "expected a positive integer"
    return _number(text, int, lambda v: v > 0, message, message + ", got {value}")


def non_negative_int(text: str) -> int:
    """An argparse type: an integer >= 0."""
    message = "expected an integer >= 0"
    return _number(text, int, lambda v: v >= 0, message, message + ", got {value}")


def non_negative_float(text: str) -> float:
    """An argparse type: a finite float >= 0."""
    return _number(
        text,
        float,
        lambda v: v >= 0 and v != float("inf"),
        "expected a number >= 0",
        "expected a finite number >= 0, got {text}",
    )


def positive_float(text: str) -> float:
    """An argparse type: a finite float > 0."""
    return _number(
        text,
        float,
        lambda v: v > 0 and v != float("inf"),
        "expected a positive number",
        "expected a positive finite number, got {text}",
    )


_SIMPLE_TYPES = {"int": int, "float": float, "str": str, "bool": bool}
_CHECKED = {
    (int, "positive"): positive_int,
    (int, "non-negative"): non_negative_int,
    (float, "positive"): positive_float,
    (float, "non-negative"): non_negative_float,
}


def _config_options(config: type) -> list[tuple[dataclasses.Field, dict]]:
    return [(f, f.metadata[OPTION]) for f in dataclasses.fields(config) if OPTION in f.metadata]


def add_config_arguments(parser: argparse.ArgumentParser, config: type) -> None:
    """Add a ``--flag`` for every field of the dataclass ``config`` that declares an option.

    The flag is the field's name with dashes; its default, type and help come from the field
    (``tabletennis.config.option``), so they are stated once. Booleans become switches.
    """
    for f, spec in _config_options(config):
        kind = spec["kind"] or _SIMPLE_TYPES[str(f.type)]
        flag = "--" + f.name.replace("_", "-")
        if kind is bool:
            parser.add_argument(flag, action="store_true", dest=f.name, help=spec["help"])
            continue
        default = f.default
        default_text = "none" if default is None else f"{default:g}" if kind is float else default
        parser.add_argument(
            flag,
            dest=f.name,
            type=_CHECKED.get((kind, spec["check"]), kind),
            default=f.default,
            metavar=spec["metavar"],
            help=f"{spec['help']} (default {default_text})",
        )


def config_kwargs(config: type, args: argparse.Namespace) -> dict[str, Any]:
    """The values of the options ``add_config_arguments(parser, config)`` added, by field name."""
    return {f.name: getattr(args, f.name) for f, _ in _config_options(config)}


def add_ball_source_arguments(parser: argparse.ArgumentParser) -> None:
    """Add ``--launcher PRESET`` and ``--balls FILE.json`` (mutually exclusive)."""
    group = parser.add_mutually_exclusive_group()
    group.add_argument(
        "--launcher",
        default="default",
        metavar="PRESET",
        help="launcher preset for the incoming balls (default: %(default)s; "
        "see tabletennis.stimulus.launcher.PRESETS, 'rally' replays real rally balls)",
    )
    group.add_argument(
        "--balls",
        type=Path,
        metavar="FILE.json",
        help="ball states in the format and frame of shared/data/ball-states, used in file order",
    )


def add_policy_arguments(parser: argparse.ArgumentParser) -> None:
    """Add ``--policy FILE | --init NAME`` and ``--temperature`` (the gating to play)."""
    which = parser.add_mutually_exclusive_group()
    which.add_argument("--policy", type=Path, metavar="FILE", help="a saved gating policy")
    which.add_argument(
        "--init",
        metavar="NAME",
        default=None,
        help="an initial gating: uniform, distance (or a policy file); default distance",
    )
    parser.add_argument(
        "--temperature",
        type=positive_float,
        default=None,
        help="temperature T (m^2) of the distance prior (default 0.01)",
    )


def add_library_arguments(parser: argparse.ArgumentParser) -> None:
    """Add ``--library FILE``, ``--no-generalize`` and ``--full-horizon``."""
    parser.add_argument(
        "--library", type=Path, metavar="FILE", help="primitive library (default: the packaged one)"
    )
    parser.add_argument(
        "--no-generalize",
        action="store_true",
        help="play the primitives as stored, without adapting them to the ball",
    )
    parser.add_argument(
        "--full-horizon",
        action="store_true",
        help="simulate every episode's whole horizon in the full scene (the reference; slower) "
        "instead of only the steps that decide its outcome (recordings always keep whole "
        "episodes)",
    )


class LazyBar:
    """A progress callback that opens its bar on the first report.

    Errors found before any work starts then stay one line on stderr.
    """

    def __init__(self, make) -> None:
        self._make = make
        self._bar = None

    def __call__(self, done: int, total: int, info: dict | None = None) -> None:  # noqa: D102
        if self._bar is None:
            self._bar = self._make()
        self._bar(done, total, info)

    def close(self) -> None:
        """Close the bar if it was opened."""
        if self._bar is not None:
            self._bar.close()


def add_threads_argument(parser: argparse.ArgumentParser) -> None:
    """Add ``--threads N`` (default: one per core)."""
    parser.add_argument(
        "--threads",
        type=positive_int,
        default=None,
        help="simulation threads (default: one per core)",
    )


def check_output_file(path: Path, option: str = "--out") -> None:
    """Raise ValueError, before any work, unless ``path`` can be written as a file.

    A folder at ``path``, or a file where one of its parent folders should be, is an error.
    """
    if path.is_dir():
        raise UsageError(f"{option} {path} is a folder, not a file")
    for ancestor in path.parents:
        if ancestor.exists():
            if not ancestor.is_dir():
                raise UsageError(f"cannot write {option} {path}: {ancestor} is not a folder")
            return


def print_json(obj: Any) -> None:
    """Print one JSON object on stdout (and nothing else)."""
    json.dump(obj, sys.stdout, sort_keys=False)
    sys.stdout.write("\n")
    sys.stdout.flush()


def progress_bar(total: int, desc: str, unit: str = "episode", disable: bool = False):
    """A tqdm progress bar on stderr; returns a callback ``progress(done, total, info)``.

    The returned callable also has ``.close()``. ``info`` entries are shown as the postfix.
    """
    bar = tqdm(total=total, desc=desc, unit=unit, file=sys.stderr, disable=disable, leave=False)

    def progress(done: int, total_: int, info: dict | None = None) -> None:
        if bar.total != total_:
            bar.total = total_
        bar.n = done
        if info:
            bar.set_postfix(
                {k: (f"{v:.3f}" if isinstance(v, float) else v) for k, v in info.items()},
                refresh=False,
            )
        bar.refresh()

    progress.close = bar.close  # type: ignore[attr-defined]
    return progress


def add_backend_arguments(parser: argparse.ArgumentParser) -> None:
    """Add ``--backend {local,ray}`` and ``--address ADDR`` (where batches of episodes run)."""
    parser.add_argument(
        "--backend",
        choices=("local", "ray"),
        default="local",
        help="where batches of episodes run: this process, one thread per core (default), or "
        "Ray workers (needs the ray extra: pip install '.[ray]'); same seed, same results",
    )
    parser.add_argument(
        "--address",
        default=None,
        metavar="ADDR",
        help="with --backend ray: the cluster to join (HOST:PORT printed by 'ray start --head', "
        "ray://HOST:PORT or auto; default: start a local Ray instance on this machine)",
    )


def backend_from_args(args: argparse.Namespace) -> Backend:
    """The backend that ``--backend``/``--address`` (and ``--threads``) name; call ``close()``.

    With ``--backend ray``, ``--threads`` is the number of simulation threads (and CPUs) of each
    Ray task (default 1: one single-threaded simulator per worker, a worker per CPU).

    Raises:
        UsageError: ``--address`` without ``--backend ray``.
    """
    backend = getattr(args, "backend", "local") or "local"
    address = getattr(args, "address", None)
    threads = getattr(args, "threads", None)
    if backend == "local":
        if address is not None:
            raise UsageError("--address needs --backend ray")
        return LocalBackend(threads)
    return RayBackend(address, threads_per_task=threads or 1)
