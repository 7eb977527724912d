"""The library of striking primitives: generation, feasibility, save/load, fingerprint.

Each primitive is made for one hitting point on the hitting plane and one stroke type
(forehand on the robot's right, y > 0; backhand on its left, y < 0): the mirror law
(:mod:`tabletennis.primitives.aiming`) gives the paddle normal and velocity that return the
ball typically arriving there, inverse kinematics (:mod:`tabletennis.primitives.kinematics`) the
hitting configuration ``q_hit`` and joint velocities ``qd_hit``, and the striking DMP
(:mod:`tabletennis.primitives.dmp`) the
movement from the home posture through the hit and back. Primitives that violate joint or
velocity limits, or whose inverse kinematics fails, are dropped and the reason is logged and
kept in ``PrimitiveLibrary.rejected``.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from tabletennis.base.errors import UsageError
from tabletennis.base.files import atomic_write_text
from tabletennis.base.limits import strict_json
from tabletennis.base.schema import parse_json, require_array, require_list, require_number
from tabletennis.physics.arm import HOME_QPOS, JOINT_LIMITS, VELOCITY_LIMITS
from tabletennis.physics.constants import BALL_RADIUS, HITTING_PLANE_X, TIMESTEP
from tabletennis.physics.flight import AimingModel
from tabletennis.physics.paddle_contact import aiming_model
from tabletennis.physics.profiles import (
    DEFAULT_PROFILE,
    LEGACY_AIMING,
    LEGACY_PROFILE,
    get_profile,
)
from tabletennis.primitives.aiming import aim_return, default_target
from tabletennis.primitives.dmp import StrikingDMP
from tabletennis.primitives.kinematics import IKSettings, joint_velocity, solve_ik
from tabletennis.stimulus.launcher import PRESETS, launch

LOG = logging.getLogger(__name__)

LIBRARY_VERSION = 1
FORMAT = "tabletennis-primitive-library"
STROKES = ("forehand", "backhand")
BLADE_HALF_THICKNESS = 0.005  # m
#: Distance from the ball's centre to the paddle centre at contact, along the face normal.
CONTACT_OFFSET = BALL_RADIUS + BLADE_HALF_THICKNESS
JOINT_MARGIN = 0.02  # rad kept from the joint limits along a stroke
HITTING_TIMES = (0.45, 0.5, 0.6, 0.7)  # s, candidate movement durations (shortest feasible wins)
RETURN_TIME = 0.7  # s, follow-through and return to home
#: Inverse kinematics of a primitive's hitting configuration: 12 restarts of 600 iterations.
LIBRARY_IK = IKSettings(restarts=12, max_iterations=600)


@dataclass(frozen=True, eq=False)
class Primitive:
    """One striking movement, made for one hitting point.

    Attributes:
        name: Unique name, e.g. ``"forehand_y+0.40_z1.00"``.
        stroke: ``"forehand"`` (site z axis faces the opponent) or ``"backhand"``.
        hitting_point: Ball centre (3,) at the hit, on the hitting plane.
        hitting_time: Duration (s) of the movement from its start to the hit.
        q_hit: Joint angles (7,) at the hit.
        qd_hit: Joint velocities (7,) at the hit.
        ball_velocity: The nominal incoming ball velocity (3,) it was aimed for.
        normal: Unit normal (3,) of the hitting face at the hit (towards the opponent).
        paddle_velocity: Paddle centre velocity (3,) at the hit.
        target: Landing target (3,) on the opponent's half.
        return_time: Duration (s) of follow-through and return to home.
    """

    name: str
    stroke: str
    hitting_point: np.ndarray
    hitting_time: float
    q_hit: np.ndarray
    qd_hit: np.ndarray
    ball_velocity: np.ndarray
    normal: np.ndarray
    paddle_velocity: np.ndarray
    target: np.ndarray
    return_time: float = RETURN_TIME

    def __post_init__(self) -> None:
        for key, value in self.__dict__.items():
            if isinstance(value, np.ndarray):
                frozen = np.array(value, dtype=float)
                frozen.setflags(write=False)
                object.__setattr__(self, key, frozen)

    def to_dict(self) -> dict:
        """A JSON-serialisable dict (floats as Python floats)."""
        out = {}
        for key, value in self.__dict__.items():
            out[key] = value.tolist() if isinstance(value, np.ndarray) else value
        return out

    @classmethod
    def from_dict(cls, data: dict, source: str = "library") -> Primitive:
        """Inverse of :meth:`to_dict`; ``UsageError`` naming a missing or malformed field."""
        shapes = {"hitting_point": 3, "q_hit": 7, "qd_hit": 7, "ball_velocity": 3, "normal": 3,
                  "paddle_velocity": 3, "target": None}  # fmt: skip
        required = ("name", "stroke", "hitting_time", "return_time", *shapes)
        if not isinstance(data, dict):
            raise UsageError(f"malformed primitive entry in {source}: not an object")
        missing = [key for key in required if key not in data]
        if missing:
            raise UsageError(f"malformed primitive entry in {source}: missing field {missing[0]!r}")
        where = f"{source} (primitive {data['name']!r:.40})"
        arrays = {key: require_array(data[key], key, where, (n,)) for key, n in shapes.items()}
        times = {key: float(require_number(data[key], key, where, positive=True))
                 for key in ("hitting_time", "return_time")}  # fmt: skip
        prim = cls(name=str(data["name"]), stroke=str(data["stroke"]), **times, **arrays)
        if prim.stroke not in STROKES:
            raise UsageError(f"primitive {prim.name!r}: unknown stroke {prim.stroke!r}")
        if prim.q_hit.shape != (7,) or prim.qd_hit.shape != (7,):
            raise UsageError(f"primitive {prim.name!r}: q_hit and qd_hit must have 7 entries")
        return prim


@dataclass(frozen=True)
class LibraryConfig:
    """How to generate a library.

    Attributes:
        y: Lateral hitting-point grid (m); y > 0 forehand, y < 0 backhand, y = 0 both.
        z: Height grid (m).
        flight_time: Flight time of the returned ball (s).
        restarts: Random restarts of inverse kinematics.
    """

    y: tuple[float, ...] = (-0.8, -0.6, -0.4, -0.2, 0.0, 0.2, 0.4, 0.6, 0.8)
    z: tuple[float, ...] = (0.78, 0.88, 0.98, 1.1, 1.24)
    flight_time: float = 0.55
    restarts: int = 12


@dataclass(frozen=True, eq=False)
class PrimitiveLibrary:
    """An ordered, immutable collection of primitives.

    Attributes:
        primitives: The primitives, in a fixed order (the gating network's action indices).
        rejected: ``(name, reason)`` of the candidates dropped as infeasible.
        config: Generation parameters (for the record).
        seed: The generation seed.
    """

    primitives: tuple[Primitive, ...]
    rejected: tuple[tuple[str, str], ...] = ()
    config: dict = field(default_factory=dict)
    seed: int = 0

    def __len__(self) -> int:
        return len(self.primitives)

    def __getitem__(self, index: int) -> Primitive:
        return self.primitives[index]

    @property
    def hitting_points(self) -> np.ndarray:
        """Hitting points (K, 3) of the primitives, in order."""
        return np.array([p.hitting_point for p in self.primitives]).reshape(-1, 3)

    @property
    def strokes(self) -> tuple[str, ...]:
        """Stroke type of each primitive."""
        return tuple(p.stroke for p in self.primitives)

    @property
    def physics(self) -> str:
        """The physics profile it was generated under (files without one: ``LEGACY_PROFILE``)."""
        return str(self.config.get("physics", LEGACY_PROFILE))

    def stacked(self, name: str) -> np.ndarray:
        """One attribute of every primitive stacked into an array (K, ...)."""
        return np.array([getattr(p, name) for p in self.primitives])

    def to_dict(self) -> dict:
        """The file content (a JSON-serialisable dict)."""
        return {
            "format": FORMAT,
            "version": LIBRARY_VERSION,
            "seed": self.seed,
            "config": self.config,
            "primitives": [p.to_dict() for p in self.primitives],
            "rejected": [list(r) for r in self.rejected],
        }

    @property
    def fingerprint(self) -> str:
        """A content hash (16 hex digits) of the primitives, independent of the file layout."""
        content = json.dumps([p.to_dict() for p in self.primitives], sort_keys=True)
        return hashlib.sha256(content.encode()).hexdigest()[:16]

    def save(self, path: str | os.PathLike) -> Path:
        """Write the library as JSON, atomically (write to a temporary file, then rename)."""
        path = Path(path)
        atomic_write_text(path, strict_json(self.to_dict(), indent=1))
        return path


def load_library(path: str | os.PathLike) -> PrimitiveLibrary:
    """Read a library written by :meth:`PrimitiveLibrary.save`.

    Raises:
        FileNotFoundError: If the file does not exist.
        UsageError: If it is truncated, not a library, or of another version.
    """
    path = Path(path)
    try:
        text = path.read_text()
    except UnicodeDecodeError:
        raise UsageError(f"{path}: not a library file (not JSON text)") from None
    try:
        data = parse_json(text, str(path))
    except json.JSONDecodeError as exc:
        raise UsageError(
            f"{path}: not a valid library file (truncated or corrupted: {exc})"
        ) from None
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        raise UsageError(f"{path}: not a primitive library file")
    if data.get("version") != LIBRARY_VERSION:
        raise UsageError(
            f"{path}: library version {data.get('version')!r}, expected {LIBRARY_VERSION}"
        )
    entries = require_list(data.get("primitives", []), "primitives", str(path))
    prims = tuple(Primitive.from_dict(p, str(path)) for p in entries)
    if not prims:
        raise UsageError(f"{path}: library has no primitives")
    rejected = tuple((str(a), str(b)) for a, b in data.get("rejected", []))
    return PrimitiveLibrary(
        primitives=prims, rejected=rejected, config=data.get("config", {}), seed=data.get("seed", 0)
    )


DEFAULT_LIBRARY_PATH = Path(__file__).resolve().parents[1] / "data" / "default_library.json"
#: The packaged library of each physics profile (generated under it with seed 0).
LIBRARY_PATHS = {
    LEGACY_PROFILE: DEFAULT_LIBRARY_PATH,
    "sysid": DEFAULT_LIBRARY_PATH.with_name("default_library-sysid.json"),
}


def default_library_path(physics: str = DEFAULT_PROFILE) -> Path:
    """The packaged library file of a physics profile (the ``ittf`` one where none is shipped)."""
    name = get_profile(physics).name
    path = LIBRARY_PATHS.get(name, DEFAULT_LIBRARY_PATH)
    return path if path.is_file() else DEFAULT_LIBRARY_PATH


def default_library(physics: str = DEFAULT_PROFILE) -> PrimitiveLibrary:
    """The library shipped with the package for a physics profile (``default_library_path``)."""
    return load_library(default_library_path(physics))


def stroke_check(
    q_hit: np.ndarray, qd_hit: np.ndarray, hitting_time: float, return_time: float = RETURN_TIME
) -> str | None:
    """Why a stroke from home through ``(q_hit, qd_hit)`` is infeasible, or ``None`` if it is.

    Samples the whole DMP trajectory (approach, follow-through, return) at the physics timestep
    and checks joint limits (with a margin) and velocity limits.
    """
    t = np.arange(0.0, hitting_time + return_time + TIMESTEP, TIMESTEP)
    q, qd, _ = StrikingDMP().trajectory(t, HOME_QPOS, q_hit, qd_hit, hitting_time, HOME_QPOS,
                                        return_time)  # fmt: skip
    low, high = JOINT_LIMITS[:, 0] + JOINT_MARGIN, JOINT_LIMITS[:, 1] - JOINT_MARGIN
    bad_q = (q[0] < low) | (q[0] > high)
    if bad_q.any():
        j = int(np.argmax(bad_q.any(axis=0)))
        return f"joint{j + 1} leaves its limits"
    over = np.abs(qd[0]) / VELOCITY_LIMITS
    if over.max() > 1.0:
        j = int(np.argmax(over.max(axis=0)))
        return f"joint{j + 1} speed {np.abs(qd[0][:, j]).max():.2f} rad/s over its limit"
    return None


def nominal_incoming_velocity(
    points: np.ndarray, seed: int = 0, n: int = 1500, physics: str = DEFAULT_PROFILE
) -> np.ndarray:
    """The typical incoming ball velocity at hitting points (K, 3) under the default launcher.

    A Gaussian-kernel average (bandwidth 0.12 m in y and z) of the predicted hitting-plane
    velocities of ``n`` serves of the default launcher preset under the physics profile.
    """
    stim = launch(PRESETS["default"], n, seed, physics).stimulus
    pos, vel = stim.position[stim.valid], stim.velocity[stim.valid]
    d2 = ((points[:, None, 1:] - pos[None, :, 1:]) ** 2).sum(-1)
    w = np.exp(-0.5 * d2 / 0.12**2) + 1e-300
    return (w @ vel) / w.sum(axis=1, keepdims=True)


def make_primitive(
    name: str,
    stroke: str,
    hitting_point: np.ndarray,
    ball_velocity: np.ndarray,
    flight_time: float,
    *,
    q_seed: np.ndarray | None = None,
    ik: IKSettings = LIBRARY_IK,
    aiming: AimingModel = LEGACY_AIMING,
) -> Primitive | str:
    """Build one primitive (the return aimed with ``aiming``), or the reason it is infeasible.

    Args:
        name: The primitive's name.
        stroke: ``"forehand"`` or ``"backhand"``.
        hitting_point: Ball centre (3,) at the hit.
        ball_velocity: The nominal incoming ball velocity (3,).
        flight_time: Flight time (s) of the aimed return.
        q_seed: Initial guess (7,) of inverse kinematics; default the home posture.
        ik: Inverse kinematics' restarts, their seed, iterations and tolerances.
        aiming: The contact model the return is aimed with.

    Returns:
        The primitive, or why it is infeasible.
    """
    hp = np.asarray(hitting_point, dtype=float)
    v_in = np.asarray(ball_velocity, dtype=float)
    aim = aim_return(hp[None], v_in[None], default_target(hp[None]), flight_time, model=aiming)
    normal = aim.normal[0]
    face = normal if stroke == "forehand" else -normal
    paddle_centre = hp - CONTACT_OFFSET * normal
    solution = solve_ik(paddle_centre, face, q_seed, settings=ik)
    if not solution.success:
        return (
            f"inverse kinematics failed (position error {solution.position_error * 100:.1f} cm, "
            f"normal error {np.degrees(solution.normal_error):.1f} deg)"
        )
    qd = joint_velocity(solution.q, aim.paddle_velocity[0])
    reason = None
    for hitting_time in HITTING_TIMES:
        reason = stroke_check(solution.q, qd, hitting_time)
        if reason is None:
            return Primitive(
                name=name,
                stroke=stroke,
                hitting_point=hp,
                hitting_time=hitting_time,
                q_hit=solution.q,
                qd_hit=qd,
                ball_velocity=v_in,
                normal=normal,
                paddle_velocity=aim.paddle_velocity[0],
                target=default_target(hp[None])[0],
            )
    return str(reason)


def generate_library(
    config: LibraryConfig = LibraryConfig(),
    *,
    seed: int = 0,
    incoming: Callable[[np.ndarray], np.ndarray] | None = None,
    physics: str = DEFAULT_PROFILE,
    progress: Callable[[int, int, dict], None] | None = None,
) -> PrimitiveLibrary:
    """Generate a library over a grid of hitting points and both stroke types.

    Args:
        config: The grid and aiming parameters.
        seed: Seed of the launcher sample (nominal incoming velocities) and the IK restarts.
        incoming: Maps hitting points (K, 3) to nominal incoming velocities (K, 3); default
            :func:`nominal_incoming_velocity` of the default launcher.
        physics: The physics profile: the incoming balls' flight and the returns' aiming
            (recorded in the library's ``config``).
        progress: Optional callback ``progress(done, total, info)``.

    Returns:
        The library; infeasible candidates are in ``rejected`` with their reasons.
    """
    cands = []
    for y in config.y:
        for stroke in STROKES:
            if (stroke == "forehand" and y < 0) or (stroke == "backhand" and y > 0):
                continue
            for z in config.z:
                cands.append((stroke, np.array([HITTING_PLANE_X, y, z])))
    points = np.array([c[1] for c in cands])
    if incoming is None:
        velocities = nominal_incoming_velocity(points, seed=seed, physics=physics)
    else:
        velocities = np.asarray(incoming(points), dtype=float)
    # continuation: each stroke's grid is solved from the outside in, every IK seeded with the
    # solution of its outer neighbour at the same height, so the configurations vary smoothly
    aiming = aiming_model(physics)
    order = sorted(range(len(cands)), key=lambda k: (cands[k][0], -abs(cands[k][1][1])))
    solved: dict[tuple[str, float], np.ndarray] = {}
    results: dict[int, Primitive | str] = {}
    for done, k in enumerate(order):
        stroke, hp = cands[k]
        name = f"{stroke}_y{hp[1]:+.2f}_z{hp[2]:.2f}"
        ik = replace(
            LIBRARY_IK,
            restarts=config.restarts,
            seed=int(np.random.default_rng([seed, k]).integers(2**31)),
        )
        q_seed = solved.get((stroke, float(hp[2])))
        result = make_primitive(
            name, stroke, hp, velocities[k], config.flight_time, q_seed=q_seed, ik=ik, aiming=aiming
        )
        if isinstance(result, str):
            LOG.warning("dropping primitive %s: %s", name, result)
        else:
            solved[(stroke, float(hp[2]))] = result.q_hit
        results[k] = result
        if progress is not None:
            progress(done + 1, len(cands), {"kept": len(solved)})
    prims = [r for k, r in sorted(results.items()) if not isinstance(r, str)]
    rejected = [
        (f"{cands[k][0]}_y{cands[k][1][1]:+.2f}_z{cands[k][1][2]:.2f}", r)
        for k, r in sorted(results.items())
        if isinstance(r, str)
    ]
    cfg = {
        "y": list(config.y),
        "z": list(config.z),
        "flight_time": config.flight_time,
        "restarts": config.restarts,
        "physics": get_profile(physics).name,
    }
    return PrimitiveLibrary(
        primitives=tuple(prims), rejected=tuple(rejected), config=cfg, seed=seed
    )
