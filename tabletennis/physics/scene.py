"""Find and compile the MJCF models of the table-tennis scene, from a checkout or a wheel.

The models live in ``assets/tabletennis`` at the repository root; the package reaches them as
``tabletennis/assets`` (a symlink in a checkout, real files in an installed wheel, shipped as
package data). Scenes: ``scene`` (table, net, floor, ball, arm), ``ball_scene`` (ball only, for
predictions), ``paddle_scene`` (a free-floating paddle instead of the arm, for tests) and the
part ``arm``. ``load_model(name, profile=...)`` compiles a scene under a physics profile
(``tabletennis.physics.profiles``: the ball's air and the ball-table contact), written into the
MJCF spec before it compiles.
"""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np

from tabletennis.physics.profiles import (
    BALL_GEOM,
    PROFILES,
    TABLE_PAIRS,
    PhysicsProfile,
    get_profile,
)

_PACKAGE_ASSETS = Path(__file__).resolve().parents[1] / "assets" / "tabletennis"
_CHECKOUT_ASSETS = Path(__file__).resolve().parents[2] / "assets" / "tabletennis"

#: The scenes that ``load_model`` knows (file stem in ``assets/tabletennis``).
SCENES = ("scene", "ball_scene", "paddle_scene", "arm")


def assets_dir() -> Path:
    """The directory that holds the MJCF files (package data first, then the checkout)."""
    for candidate in (_PACKAGE_ASSETS, _CHECKOUT_ASSETS):
        if (candidate / "scene.xml").is_file():
            return candidate
    raise FileNotFoundError(
        f"table-tennis models not found in {_PACKAGE_ASSETS} or {_CHECKOUT_ASSETS}"
    )


def scene_path(name: str = "scene") -> Path:
    """The path of the MJCF file of a scene.

    Args:
        name: One of ``SCENES`` (the file stem in ``assets/tabletennis``).

    Returns:
        The absolute path of ``<name>.xml``.

    Raises:
        ValueError: For an unknown scene name.
    """
    if name not in SCENES:
        raise ValueError(f"unknown scene {name!r}; expected one of {', '.join(SCENES)}")
    return assets_dir() / f"{name}.xml"


def load_model(
    name: str = "scene", profile: str | PhysicsProfile | None = None, *, visuals: bool = True
) -> mujoco.MjModel:
    """Compile a scene into a fresh ``mujoco.MjModel`` (each call returns a new model).

    Args:
        name: One of ``SCENES``.
        profile: the physics profile (a name in ``profiles.PROFILES`` or a profile; default
            ``profiles.DEFAULT_PROFILE``): its ball fluid coefficients and ball-table contact
            replace those of the MJCF files before compiling.
        visuals: keep the fixed bodies' visual-only geoms (table lines and legs, net posts).
            Without them a model simulates exactly the same (they collide with nothing and
            their bodies never move) and each step is cheaper: for rollouts nobody renders.

    Returns:
        The compiled model.

    Raises:
        UsageError: an unknown profile name.
    """
    chosen = get_profile(profile)
    spec = mujoco.MjSpec.from_file(str(scene_path(name)))
    chosen.apply(spec)
    if not visuals:
        for geom in _fixed_visual_geoms(spec):
            spec.delete(geom)
    return spec.compile()


def load_ball_rollout_model(profile: str | PhysicsProfile | None = None) -> mujoco.MjModel:
    """The ball-only scene as the prediction and the decisive simulation roll it out.

    Without its visual-only geoms (``load_model(..., visuals=False)``): the same flight, bit for
    bit, and about a tenth less time per step.
    """
    return load_model("ball_scene", profile, visuals=False)


def _fixed_visual_geoms(spec: mujoco.MjSpec) -> list:
    """Unnamed geoms that collide with nothing, on bodies welded to the world (no joint above).

    (A named geom may be in an explicit contact pair or a sensor, which contype ignores.)
    """

    def fixed(body) -> bool:
        while body.name != "world":
            if body.first_joint() is not None:
                return False
            body = body.parent
        return True

    return [
        geom
        for geom in spec.geoms
        if not geom.name and geom.contype == 0 and geom.conaffinity == 0 and fixed(geom.parent)
    ]


def model_profile_values(model: mujoco.MjModel) -> dict[str, tuple[float, ...]]:
    """The profile-controlled values of a compiled scene, as a profile names them.

    Returns ``fluidcoef`` (the ball's five fluid coefficients) and the ball-table pair's
    ``table_solref``, ``table_solimp``, ``table_friction`` and ``table_solreffriction`` (of the
    pair with the robot's half), for checks that a model is under a given profile.
    """
    pair = model.pair(TABLE_PAIRS[0]).id
    return {
        "fluidcoef": tuple(float(x) for x in model.geom_fluid[model.geom(BALL_GEOM).id, 1:6]),
        "table_solref": tuple(float(x) for x in model.pair_solref[pair]),
        "table_solimp": tuple(float(x) for x in model.pair_solimp[pair]),
        "table_friction": tuple(float(x) for x in model.pair_friction[pair]),
        "table_solreffriction": tuple(float(x) for x in model.pair_solreffriction[pair]),
    }


def model_profile(model: mujoco.MjModel) -> str | None:
    """The name of the profile a compiled scene is under, or None if it matches none."""
    values = model_profile_values(model)
    for name, profile in PROFILES.items():
        if all(values[key] == tuple(getattr(profile, key)) for key in values):
            return name
    return None


def home_state(model: mujoco.MjModel) -> np.ndarray:
    """The full physics state (``mjSTATE_FULLPHYSICS``) of the keyframe ``home`` at time 0."""
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key("home").id)
    data.time = 0.0
    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
    state = np.empty(mujoco.mj_stateSize(model, spec))
    mujoco.mj_getState(model, data, state, spec)
    return state


def home_ctrl(model: mujoco.MjModel) -> np.ndarray:
    """The actuator targets of the keyframe ``home`` (holding the arm still), shape (nu,)."""
    return model.key("home").ctrl.copy()


def ball_state_indices(model: mujoco.MjModel) -> tuple[np.ndarray, np.ndarray]:
    """Indices into the full physics state of the ball's free joint.

    Returns:
        ``(qpos_idx, qvel_idx)``: 7 indices (position, quaternion w x y z) and 6 indices (linear
        velocity in the world frame, angular velocity in the ball's frame).
    """
    joint = model.joint("ball_free")
    qpos_offset = mujoco.mj_stateSize(model, mujoco.mjtState.mjSTATE_TIME)
    qvel_offset = qpos_offset + model.nq
    qpos_idx = qpos_offset + joint.qposadr[0] + np.arange(7)
    qvel_idx = qvel_offset + joint.dofadr[0] + np.arange(6)
    return qpos_idx, qvel_idx
