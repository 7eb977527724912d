"""Real incoming balls: ball-state files, and the shipped rally balls that reach the robot.

``load_ball_states`` reads files in the format and frame of the shipped rally balls
(``tabletennis/data/README.md``);
``rally_pool`` keeps the balls of such a file that bounce on the robot's half and reach the
hitting plane in time (the ``rally`` launcher preset draws from it). The shipped file
``tabletennis/data/rallies-even.json`` holds ball states measured just after real human and robot
hits (CC-BY 4.0 Google LLC, see ``tabletennis/data/README.md``).
"""

from __future__ import annotations

import functools
import hashlib
import io
import json
import os
from pathlib import Path

import numpy as np

from tabletennis.base.errors import UsageError, warn
from tabletennis.base.files import atomic_write_bytes
from tabletennis.base.schema import is_json_number, parse_json
from tabletennis.physics import scene
from tabletennis.physics.balls import BallStates
from tabletennis.physics.constants import MAX_ARRIVAL_TIME, TABLE_HEIGHT
from tabletennis.physics.profiles import DEFAULT_PROFILE, get_profile
from tabletennis.stimulus.prediction import predict_hitting_plane

#: The real rally ball states shipped with the package.
RALLY_DATA = Path(__file__).resolve().parents[1] / "data" / "rallies-even.json"
_RALLY_FIELDS = (
    "pos_x",
    "pos_y",
    "pos_z",
    "vel_x",
    "vel_y",
    "vel_z",
    "w_vel_x",
    "w_vel_y",
    "w_vel_z",
)


def resolve_source(source: str) -> Path:
    """The path of a preset's ball file: as given, else in the package's data folder."""
    path = Path(source)
    if not path.is_absolute() and not path.exists():
        path = RALLY_DATA.parent / source
    return path


def load_ball_states(path: str | os.PathLike) -> BallStates:
    """Read ball states in the format and frame of the shipped rally balls (``data/README.md``).

    The file is a JSON list of objects with ``pos_x|y|z`` (m), ``vel_x|y|z`` (m/s) and
    ``w_vel_x|y|z`` (rad/s) in the data set's frame (origin at the table-top centre, x across,
    y along the table, z up); they are converted to the world frame: x = -pos_y, y = pos_x,
    z = pos_z + TABLE_HEIGHT, and velocities and spins rotate the same way.

    Raises:
        FileNotFoundError: no such file.
        UsageError: not JSON, not a non-empty list of such objects, or non-finite values.
    """
    path = Path(path)
    try:
        records = parse_json(path.read_text(), str(path))
    except json.JSONDecodeError as exc:
        raise UsageError(f"{path}: not a JSON file ({exc.msg} at line {exc.lineno})") from None
    except UnicodeDecodeError:
        raise UsageError(f"{path}: not a JSON text file") from None
    if not isinstance(records, list) or not records:
        raise UsageError(f"{path}: expected a non-empty JSON list of ball states")
    for i, record in enumerate(records):
        bad = (
            "not an object"
            if not isinstance(record, dict)
            else next(
                (f"field {f!r} is {record.get(f)!r:.40}" for f in _RALLY_FIELDS
                 if not is_json_number(record.get(f))),
                None,
            )
        )  # fmt: skip
        if bad:
            raise UsageError(
                f"{path}: ball state {i}: {bad}; every ball state needs the numeric fields "
                f"{', '.join(_RALLY_FIELDS)} (JSON numbers)"
            )
    values = np.array([[float(r[f]) for f in _RALLY_FIELDS] for r in records])
    if not np.isfinite(values).all():
        raise UsageError(f"{path}: ball states contain non-finite values")
    pos, vel, spin = values[:, 0:3], values[:, 3:6], values[:, 6:9]

    def rotate(v: np.ndarray) -> np.ndarray:
        return np.stack([-v[:, 1], v[:, 0], v[:, 2]], axis=1)

    return BallStates(rotate(pos) + np.array([0.0, 0.0, TABLE_HEIGHT]), rotate(vel), rotate(spin))


def _fingerprint(*arrays: np.ndarray) -> str:
    digest = hashlib.sha1()
    for a in arrays:
        digest.update(np.ascontiguousarray(a, dtype=float).tobytes())
    return digest.hexdigest()


def _models_fingerprint() -> str:
    digest = hashlib.sha1()
    for path in sorted(scene.assets_dir().glob("*.xml")):
        digest.update(path.read_bytes())
    return digest.hexdigest()[:16]


def _cache_dir() -> Path:
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base) / "tabletennis"


@functools.cache
def rally_pool(path: str, physics: str = DEFAULT_PROFILE) -> BallStates:
    """The balls of a ball-states file that bounce on the robot's half and reach the plane.

    Which balls do depends on the physics profile (``physics``). Simulating all 6,544 real
    balls takes tens of seconds, so the kept indices are cached on disk
    (``$XDG_CACHE_HOME/tabletennis``), keyed by the file's contents, every model file and the
    profile's values: any change to the physics recomputes them.
    """
    profile = get_profile(physics)
    balls = load_ball_states(path)
    key = _fingerprint(balls.position, balls.velocity, balls.spin)[:16] + _models_fingerprint()
    key += hashlib.sha1(repr(profile).encode()).hexdigest()[:8]
    cache = _cache_dir() / f"rally-keep-{profile.name}-{key}.npy"
    try:
        keep = np.load(cache)
    except (OSError, ValueError):
        keep = None
    if keep is None or keep.shape != (len(balls),) or keep.dtype != bool:
        keep = np.zeros(len(balls), dtype=bool)
        towards = balls.velocity[:, 0] > 0  # balls flying away from the robot never arrive
        stimulus = predict_hitting_plane(
            balls.subset(towards), physics=profile.name, keep_flight=False
        )
        keep[towards] = stimulus.valid & (stimulus.time <= MAX_ARRIVAL_TIME)
        try:
            buffer = io.BytesIO()
            np.save(buffer, keep)
            atomic_write_bytes(cache, buffer.getvalue())
        except OSError as exc:
            warn(
                f"cannot write the rally cache {exc.filename or cache} ({exc.strerror}): every "
                "run with these balls simulates them all again (tens of seconds)"
            )
    if not keep.any():
        raise UsageError(f"{path}: no ball bounces on the robot's half and reaches the plane")
    return balls.subset(keep)
