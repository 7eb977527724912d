"""A recording's scene: the model's geometry and body poses as Rerun entities, and its layout.

Static geoms go under ``world/table``, ``world/net``, ``world/arm/<base>`` or ``world/scene``;
each moving body (an arm link, the paddle) is one entity whose geoms are drawn in its own frame,
posed per kept frame from the physics states (``mj_setState`` + ``mj_kinematics``). The ball is
a point, not its geom. :func:`default_blueprint` arranges the 3D view, the gating bars and the
event log.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import mujoco
import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from tabletennis.io.recording.spec import (
    ENTITY_ARM,
    ENTITY_EVENTS,
    ENTITY_GATING,
    ENTITY_PADDLE,
    SIM_TIME,
)

#: Geom groups drawn (MuJoCo's viewer shows groups 0-2 by default; 3 holds collision shapes).
VISIBLE_GEOM_GROUPS = (0, 1, 2)

#: Full physics state: what ``BatchSimulator.run(..., keep_states=True)`` keeps.
STATE_SPEC = mujoco.mjtState.mjSTATE_FULLPHYSICS


def wxyz_to_xyzw(quaternion: np.ndarray) -> np.ndarray:
    """Reorder quaternions from MuJoCo's (w, x, y, z) to Rerun's (x, y, z, w) (last axis)."""
    q = np.asarray(quaternion)
    return q[..., [1, 2, 3, 0]]


def xyzw_to_wxyz(quaternion: np.ndarray) -> np.ndarray:
    """Reorder quaternions from Rerun's (x, y, z, w) to MuJoCo's (w, x, y, z) (last axis)."""
    q = np.asarray(quaternion)
    return q[..., [3, 0, 1, 2]]


def body_trajectories(
    model: mujoco.MjModel,
    states: np.ndarray,
    body_ids: Sequence[int],
    *,
    state_spec: int = STATE_SPEC,
) -> tuple[np.ndarray, np.ndarray]:
    """World poses of bodies at every kept state (``mj_setState`` + ``mj_kinematics`` per frame).

    Args:
        model: The model the states belong to.
        states: (N, T, nstate) or (T, nstate) physics states of the kind ``state_spec``.
        body_ids: Bodies whose poses to return.
        state_spec: The ``mjtState`` signature of ``states``.

    Returns:
        ``(position, quaternion_wxyz)`` of shapes (..., T, B, 3) and (..., T, B, 4).
    """
    states = np.asarray(states, dtype=np.float64)
    nstate = mujoco.mj_stateSize(model, state_spec)
    if states.shape[-1] != nstate:
        raise ValueError(
            f"states have {states.shape[-1]} values per frame, the model's state has {nstate}"
        )
    flat = states.reshape(-1, nstate)
    ids = np.asarray(body_ids, dtype=int)
    position = np.empty((flat.shape[0], ids.size, 3))
    quaternion = np.empty((flat.shape[0], ids.size, 4))
    data = mujoco.MjData(model)
    for i, state in enumerate(flat):
        mujoco.mj_setState(model, data, state, state_spec)
        mujoco.mj_kinematics(model, data)
        position[i] = data.xpos[ids]
        quaternion[i] = data.xquat[ids]
    lead = states.shape[:-1]
    return position.reshape(*lead, ids.size, 3), quaternion.reshape(*lead, ids.size, 4)


def _name(model: mujoco.MjModel, obj: mujoco.mjtObj, index: int, prefix: str) -> str:
    name = mujoco.mj_id2name(model, obj, index)
    return name if name else f"{prefix}{index}"


@dataclass(frozen=True)
class SceneLayout:
    """Which body of the model goes to which entity."""

    ball_body: int
    moving_bodies: tuple[int, ...]
    moving_paths: tuple[str, ...]
    paddle_index: int  # index into moving_bodies, -1 without a paddle


def scene_layout(model: mujoco.MjModel, ball_body: str, paddle_body: str) -> SceneLayout:
    """The entity of each moving body of ``model`` (the bodies not welded to the world).

    Raises:
        ValueError: ``ball_body`` is missing or has no single free joint.
    """
    ball = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, ball_body)
    if ball < 0:
        raise ValueError(f"the model has no body named {ball_body!r}")
    if model.body_jntnum[ball] != 1 or model.jnt_type[model.body_jntadr[ball]] != 0:
        raise ValueError(f"body {ball_body!r} must have exactly one free joint")
    moving, paths = [], []
    paddle_index = -1
    for b in range(1, model.nbody):
        if b == ball or model.body_weldid[b] == 0 or model.body_geomnum[b] == 0:
            continue
        name = _name(model, mujoco.mjtObj.mjOBJ_BODY, b, "body")
        if name == paddle_body:
            paddle_index = len(moving)
            paths.append(ENTITY_PADDLE)
        else:
            paths.append(f"{ENTITY_ARM}/{name}")
        moving.append(b)
    return SceneLayout(
        ball_body=ball,
        moving_bodies=tuple(moving),
        moving_paths=tuple(paths),
        paddle_index=paddle_index,
    )


def _geom_rgba(model: mujoco.MjModel, g: int) -> np.ndarray:
    mat = model.geom_matid[g]
    rgba = model.mat_rgba[mat] if mat >= 0 else model.geom_rgba[g]
    return np.round(np.clip(rgba, 0.0, 1.0) * 255).astype(np.uint8)


def _geom_archetype(model: mujoco.MjModel, g: int) -> Any | None:
    """A Rerun archetype drawing geom ``g`` in its own frame (None for planes, hfields)."""
    kind = model.geom_type[g]
    size = model.geom_size[g]
    color = [_geom_rgba(model, g)]
    if kind == mujoco.mjtGeom.mjGEOM_BOX:
        return rr.Boxes3D(half_sizes=[size], colors=color, fill_mode="solid")
    if kind == mujoco.mjtGeom.mjGEOM_SPHERE:
        return rr.Ellipsoids3D(half_sizes=[[size[0]] * 3], colors=color, fill_mode="solid")
    if kind == mujoco.mjtGeom.mjGEOM_ELLIPSOID:
        return rr.Ellipsoids3D(half_sizes=[size], colors=color, fill_mode="solid")
    if kind == mujoco.mjtGeom.mjGEOM_CAPSULE:
        # Rerun's capsule runs from (0, 0, 0) to (0, 0, length); MuJoCo's is centred.
        return rr.Capsules3D(
            lengths=[2 * size[1]], radii=[size[0]], translations=[[0, 0, -size[1]]], colors=color
        )
    if kind == mujoco.mjtGeom.mjGEOM_CYLINDER:
        return rr.Cylinders3D(
            lengths=[2 * size[1]], radii=[size[0]], colors=color, fill_mode="solid"
        )
    if kind == mujoco.mjtGeom.mjGEOM_MESH:
        mesh = model.geom_dataid[g]
        v0, nv = model.mesh_vertadr[mesh], model.mesh_vertnum[mesh]
        f0, nf = model.mesh_faceadr[mesh], model.mesh_facenum[mesh]
        return rr.Mesh3D(
            vertex_positions=model.mesh_vert[v0 : v0 + nv],
            triangle_indices=model.mesh_face[f0 : f0 + nf],
            albedo_factor=color[0],
        )
    return None


def _static_group(geom_name: str, body_name: str) -> str:
    """The entity folder of a static geom: table, net, the arm's base, or the rest of the scene."""
    for name in (geom_name.lower(), body_name.lower()):
        if name.startswith("table"):
            return "world/table"
        if name.startswith("net"):
            return "world/net"
    if body_name.lower().startswith("arm"):
        return f"{ENTITY_ARM}/{body_name}"
    return "world/scene"


def log_scene(
    rec: rr.RecordingStream,
    model: mujoco.MjModel,
    layout: SceneLayout,
    geom_groups: Sequence[int] = VISIBLE_GEOM_GROUPS,
) -> None:
    """Log the static geometry and the moving bodies' shapes (in their body frames)."""
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    moving = set(layout.moving_bodies)
    body_path = dict(zip(layout.moving_bodies, layout.moving_paths, strict=True))
    for g in range(model.ngeom):
        if model.geom_group[g] not in geom_groups:
            continue
        if model.geom_rgba[g][3] == 0 and model.geom_matid[g] < 0:
            continue
        shape = _geom_archetype(model, g)
        if shape is None:
            continue
        b = int(model.geom_bodyid[g])
        name = _name(model, mujoco.mjtObj.mjOBJ_GEOM, g, "geom")
        if b in moving:
            path = f"{body_path[b]}/{name}"
            pose = rr.Transform3D(
                translation=model.geom_pos[g], quaternion=wxyz_to_xyzw(model.geom_quat[g])
            )
        elif model.body_weldid[b] == 0:
            body_name = _name(model, mujoco.mjtObj.mjOBJ_BODY, b, "body")
            path = f"{_static_group(name, body_name)}/{name}"
            quat = np.empty(4)
            mujoco.mju_mat2Quat(quat, data.geom_xmat[g])
            pose = rr.Transform3D(translation=data.geom_xpos[g], quaternion=wxyz_to_xyzw(quat))
        else:
            continue  # the ball's own geom: drawn as a point
        rec.log(path, pose, static=True, strict=True)
        rec.log(path, shape, static=True, strict=True)


def default_blueprint() -> rrb.Blueprint:
    """The default layout: the 3D scene, the gating bars and the event log."""
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Spatial3DView(
                origin="world",
                name="Table",
                # behind and above the robot's end, looking down the table at the opponent
                eye_controls=rrb.archetypes.EyeControls3D(
                    position=[3.6, -1.6, 2.2], look_target=[0.0, 0.0, 0.8], eye_up=[0, 0, 1]
                ),
                line_grid=rrb.archetypes.LineGrid3D(visible=True, spacing=0.5),
            ),
            rrb.Vertical(
                rrb.BarChartView(origin=ENTITY_GATING, name="Gating π(i | s)"),
                rrb.TextLogView(origin=ENTITY_EVENTS, name="Events"),
                row_shares=[1, 2],
            ),
            column_shares=[3, 2],
        ),
        rrb.TimePanel(timeline=SIM_TIME),
        collapse_panels=False,
    )
