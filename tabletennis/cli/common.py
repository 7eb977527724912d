"""Arguments and helpers shared by sub-commands: counts, ball sources, physics, progress bars.

Building the parser (``--help`` included) must stay fast: this module and every command module
import at their top only what ``add_arguments`` needs; the simulator, the backends, the
libraries and the progress bars are imported by the functions that use them, when a command runs.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any

from tabletennis.base.errors import StdoutError, UsageError
from tabletennis.base.files import check_writable_folder, write_target
from tabletennis.base.limits import MAX_COUNT, check_utf8_path, strict_json
from tabletennis.base.limits import check_memory as check_memory  # re-exported
from tabletennis.base.options import OPTION
from tabletennis.physics.profiles import DEFAULT_PROFILE, PROFILES

if TYPE_CHECKING:
    from tabletennis.primitives.library import PrimitiveLibrary
    from tabletennis.runs.backends import Backend
    from tabletennis.runs.options import EpisodeOptions
    from tabletennis.stimulus.source import BallSource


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
    """An argparse type: a count, an integer from 1 to ``MAX_COUNT`` (larger: years of work)."""
    message = "expected a positive integer"
    too_many = f"expected a positive integer of at most {MAX_COUNT} (more would run for years)"
    value = _number(text, int, lambda v: v > 0, message, message + ", got {value}")
    if value > MAX_COUNT:
        raise argparse.ArgumentTypeError(f"{too_many}, got {value}")
    return value


def non_negative_int(text: str) -> int:
    """An argparse type: an integer >= 0."""
    message = "expected an integer >= 0"
    return _number(text, int, lambda v: v >= 0, message, message + ", got {value}")


def bounded_int(low: int, high: int, why: str = ""):
    """An argparse type: an integer in [low, high]; the message names the limit (and ``why``)."""

    def parse(text: str) -> int:
        message = (
            f"expected a positive integer of at most {high}{why}"
            if low == 1
            else f"expected an integer from {low} to {high}{why}"
        )
        return _number(text, int, lambda v: low <= v <= high, message, message + ", got {value}")

    return parse


def bounded_float(low: float, high: float, why: str = ""):
    """An argparse type: a finite number in (low, high]; the message names the limit."""

    def parse(text: str) -> float:
        message = f"expected a number > {low:g} and at most {high:g}{why}"
        return _number(text, float, lambda v: low < v <= high, message, message + ", got {text}")

    return parse


#: Most simulation threads (MuJoCo's thread pool holds at most 128).
MAX_THREADS = 128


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


def _config_options(config: type) -> list[tuple[str, dataclasses.Field, dict]]:
    """(name, field, option) of every field of the dataclass ``config`` that declares an option.

    A config that nests others names its options, theirs included, by its ``flat_fields()``
    (``TrainingConfig``: the learners' settings); any other by its own fields.
    """
    flat = getattr(config, "flat_fields", None)
    named = flat() if flat else {f.name: f for f in dataclasses.fields(config)}
    return [(name, f, f.metadata[OPTION]) for name, f in named.items() if OPTION in f.metadata]


def add_config_arguments(parser: argparse.ArgumentParser, config: type) -> None:
    """Add a ``--flag`` for every field of the dataclass ``config`` that declares an option.

    The flag is the field's (flat) name with dashes; its default, type and help come from the
    field (``tabletennis.base.options.option``), so they are stated once. Booleans become
    switches. An option not given parses as None (the help still names the field's default), so
    ``config_kwargs`` can tell the options given explicitly from the defaults.
    """
    for name, f, spec in _config_options(config):
        kind = spec["kind"] or _SIMPLE_TYPES[str(f.type)]
        flag = "--" + name.replace("_", "-")
        if kind is bool:
            parser.add_argument(
                flag, action="store_true", dest=name, default=None, help=spec["help"]
            )
            continue
        default = f.default
        default_text = "none" if default is None else f"{default:g}" if kind is float else default
        parser.add_argument(
            flag,
            dest=name,
            type=_CHECKED.get((kind, spec["check"]), kind),
            default=None,
            metavar=spec["metavar"],
            choices=spec.get("choices"),
            help=f"{spec['help']} (default {default_text})",
        )


def config_kwargs(config: type, args: argparse.Namespace) -> dict[str, Any]:
    """The options ``add_config_arguments(parser, config)`` added that were given, by (flat) name.

    An option not given is left out (the config then takes the field's default).
    """
    values = {name: getattr(args, name) for name, _, _ in _config_options(config)}
    return {name: value for name, value in values.items() if value is not None}


def add_ball_source_arguments(parser: argparse.ArgumentParser) -> None:
    """Add ``--launcher PRESET`` and ``--balls FILE.json`` (mutually exclusive)."""
    group = parser.add_mutually_exclusive_group()
    group.add_argument(
        "--launcher",
        default="default",
        metavar="PRESET",
        help="launcher preset for the incoming balls (default: default; "
        "see tabletennis.stimulus.launcher.PRESETS, 'rally' replays real rally balls)",
    )
    group.add_argument(
        "--balls",
        type=Path,
        metavar="FILE.json",
        help="ball states in the format and frame of the packaged rally balls "
        "(tabletennis/data/README.md), used in file order",
    )


def add_physics_argument(parser: argparse.ArgumentParser) -> None:
    """Add ``--physics NAME``: the physics profile of every simulated ball (one place for all)."""
    parser.add_argument(
        "--physics",
        choices=tuple(PROFILES),
        default=DEFAULT_PROFILE,
        metavar="NAME",
        help="physics profile of the ball's air and table contact: "
        + "; ".join(f"{name}: {p.description}" for name, p in PROFILES.items())
        + f" (default: {DEFAULT_PROFILE})",
    )


def ball_source_from_args(args: argparse.Namespace) -> BallSource:
    """The ``BallSource`` of ``--launcher``/``--balls`` under ``--physics``."""
    from tabletennis.stimulus.source import BallSource

    return BallSource(
        args.launcher,
        str(args.balls) if getattr(args, "balls", None) else None,
        getattr(args, "physics", DEFAULT_PROFILE),
    )


def library_from_args(args: argparse.Namespace) -> PrimitiveLibrary:
    """``--library FILE``, else the packaged library of ``--physics``."""
    from tabletennis.primitives.library import default_library, load_library

    if getattr(args, "library", None):
        return load_library(args.library)
    return default_library(getattr(args, "physics", DEFAULT_PROFILE))


def episode_options_from_args(args: argparse.Namespace, **fields: Any) -> EpisodeOptions:
    """The ``EpisodeOptions`` of the episode flags a command offers, with ``fields`` on top.

    The flags are ``--no-generalize``, ``--full-horizon``, ``--batch-size`` and ``--greedy``.
    """
    from tabletennis.runs.options import EpisodeOptions

    given: dict[str, Any] = {"generalize": not getattr(args, "no_generalize", False)}
    if getattr(args, "full_horizon", False):
        given["full_horizon"] = True
    if getattr(args, "greedy", False):
        given["greedy"] = True
    if getattr(args, "batch_size", None):
        given["batch_size"] = args.batch_size
    return EpisodeOptions(**{**given, **fields})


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
    """Add ``--library FILE``, ``--no-generalize``, ``--full-horizon`` and ``--physics NAME``."""
    parser.add_argument(
        "--library",
        type=Path,
        metavar="FILE",
        help="primitive library (default: the packaged one of the physics profile)",
    )
    add_physics_argument(parser)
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
        type=bounded_int(1, MAX_THREADS),
        default=None,
        help="simulation threads (default: one per core)",
    )


def output_path(text: str) -> Path:
    """An argparse type: a path to write (not empty: ``--out ""`` would mean this folder)."""
    if not text.strip():
        raise argparse.ArgumentTypeError("expected a path, got an empty one")
    try:
        check_utf8_path(text, "the file name")
    except UsageError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    return Path(text)


def check_output_file(path: Path, option: str = "--out", suffixes: tuple[str, ...] = ()) -> None:
    """Raise ``UsageError``, before any work, unless ``path`` can be written as a file.

    A folder at ``path``, a file where one of its parent folders should be, a wrong suffix, or a
    folder where no file can be created (read-only, no permission, a symlink loop) is an error.

    Args:
        path: the output file.
        option: the option that named it, for the message.
        suffixes: the accepted suffixes (lower case, e.g. ``(".png",)``); empty: any.
    """
    if suffixes and path.suffix.lower() not in suffixes:
        raise UsageError(f"{option} must be a {' or '.join(suffixes)} file, got {path}")
    try:
        is_dir = path.is_dir()
        path.lstat()
    except (FileNotFoundError, NotADirectoryError):
        pass  # a file in the way of a parent folder is found below
    except OSError as exc:  # a symlink loop, a name too long
        raise UsageError(f"cannot write {option} {path}: {exc.strerror}") from None
    if is_dir:
        raise UsageError(f"{option} {path} is a folder, not a file")
    if path.exists() and not path.is_file():  # a device, a pipe: a rename would replace it
        raise UsageError(f"{option} {path} is not a regular file (it would be replaced)")
    for ancestor in path.parents:
        if ancestor.exists():
            if not ancestor.is_dir():
                raise UsageError(f"cannot write {option} {path}: {ancestor} is not a folder")
            break
    check_writable_folder(write_target(path).parent, f"{option} {path}")  # a link's target


def check_video_output(path: Path, option: str = "--video") -> None:
    """Raise UsageError, before any work, unless ``path`` is a writable ``.mp4`` file.

    Also unless the video encoder (the ``[video]`` extra: imageio with imageio-ffmpeg) is
    installed.
    """
    if path.suffix.lower() != ".mp4":
        raise UsageError(f"{option} must be an .mp4 file, got {path}")
    check_output_file(path, option)
    try:
        import imageio  # noqa: F401
        import imageio_ffmpeg  # noqa: F401
    except ModuleNotFoundError as exc:
        raise UsageError(
            f"{option} needs the video extra ({exc.name} is missing): "
            "pip install 'reps-tabletennis[video]'"
        ) from None


def print_json(obj: Any) -> None:
    """Print one JSON object on stdout (and nothing else).

    Raises:
        BrokenPipeError: the reader went away (the command line ends quietly).
        StdoutError: stdout is closed or its device is full.
    """
    if sys.stdout is None:
        raise StdoutError("standard output is closed")
    try:
        sys.stdout.write(strict_json(obj, sort_keys=False) + "\n")
        sys.stdout.flush()
    except BrokenPipeError:
        raise
    except (OSError, ValueError) as exc:  # ValueError: the stream was closed
        raise StdoutError(getattr(exc, "strerror", None) or str(exc)) from exc


def progress_bar(total: int, desc: str, unit: str = "episode", disable: bool = False):
    """A tqdm progress bar on stderr; returns a callback ``progress(done, total, info)``.

    The returned callable also has ``.close()``. ``info`` entries are shown as the postfix.
    """
    from tqdm import tqdm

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
    """Add ``--backend {local,processes,ray}``, ``--workers N`` and ``--address ADDR``."""
    parser.add_argument(
        "--backend",
        choices=("local", "processes", "ray"),
        default="local",
        help="where batches of episodes run: this process, its rollouts on one thread per core "
        "(default); worker processes on this machine, fastest on several cores for long runs "
        "(a few seconds to start them); or Ray workers (needs the ray extra: pip install "
        "'.[ray]'); same seed, same results",
    )
    parser.add_argument(
        "--workers",
        type=bounded_int(1, MAX_THREADS),
        default=None,
        metavar="N",
        help="with --backend processes: worker processes (default: one per core)",
    )
    parser.add_argument(
        "--address",
        default=None,
        metavar="ADDR",
        help="with --backend ray: the cluster to join (HOST:PORT printed by 'ray start --head', "
        "ray://HOST:PORT or auto; default: start a local Ray instance on this machine)",
    )


def backend_from_args(args: argparse.Namespace) -> Backend:
    """The backend that ``--backend``/``--workers``/``--address`` (and ``--threads``) name.

    With ``--backend processes`` or ``ray``, ``--threads`` is the number of simulation threads
    of each worker (default 1: one single-threaded simulator per worker, a worker per core).
    Call ``close()`` when done.

    Raises:
        UsageError: ``--address`` without ``--backend ray``, ``--workers`` without ``--backend
            processes``.
    """
    backend = getattr(args, "backend", "local") or "local"
    address = getattr(args, "address", None)
    threads = getattr(args, "threads", None)
    workers = getattr(args, "workers", None)
    if address is not None and backend != "ray":
        raise UsageError("--address needs --backend ray")
    if workers is not None and backend != "processes":
        raise UsageError("--workers needs --backend processes")
    if backend == "local":
        from tabletennis.runs.backends import LocalBackend

        return LocalBackend(threads)
    if backend == "processes":
        from tabletennis.runs.backends import ProcessBackend

        return ProcessBackend(workers, threads_per_worker=threads or 1)
    from tabletennis.runs.ray_backend import RayBackend

    return RayBackend(address, threads_per_task=threads or 1)
