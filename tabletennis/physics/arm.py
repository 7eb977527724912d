"""Facts about the robot arm: joint names, joint and velocity limits, the home posture.

The arm is defined in ``assets/tabletennis/arm.xml`` (a Barrett-WAM-like 7-DoF arm with a paddle);
this module mirrors the numbers that the Python side needs, and a test checks that they agree
with the compiled model.
"""

from __future__ import annotations

import functools
from collections.abc import Callable

import mujoco
import numpy as np

from tabletennis.physics.constants import TIMESTEP
from tabletennis.physics.scene import load_model

N_JOINTS = 7
JOINT_NAMES = tuple(f"joint{i}" for i in range(1, N_JOINTS + 1))
ACTUATOR_NAMES = tuple(f"actuator{i}" for i in range(1, N_JOINTS + 1))
LINK_NAMES = tuple(f"link{i}" for i in range(1, N_JOINTS + 1))
PADDLE_BODY = "paddle"
PADDLE_GEOM = "paddle_blade"
PADDLE_SITE = "paddle_center"
PADDLE_RADIUS = 0.075  # m, blade radius
#: The geom group of the robot's collision geoms (classes arm_collision and arm_static, arm.xml).
COLLISION_GROUP = 3

#: Joint position limits (rad), rows (low, high) per joint, as in arm.xml.
JOINT_LIMITS = np.array(
    [
        [-2.6, 2.6],
        [-2.0, 2.0],
        [-2.8, 2.8],
        [-0.9, 3.1],
        [-2.8, 2.8],
        [-2.0, 2.0],
        [-3.0, 3.0],
    ]
)
JOINT_LIMITS.setflags(write=False)

#: Joint velocity limits (rad/s): a WAM-like arm; shoulder and elbow (5 rad/s)
#: slower than the light wrist (10 rad/s).
VELOCITY_LIMITS = np.array([5.0, 5.0, 5.0, 5.0, 10.0, 10.0, 10.0])
VELOCITY_LIMITS.setflags(write=False)

#: Home posture (rad), at rest at the start of every episode (the scene's keyframe ``home``).
HOME_QPOS = np.array([0.0, -1.0, 0.0, 2.0, 0.0, 0.57, 0.0])
HOME_QPOS.setflags(write=False)


@functools.cache
def arm_model() -> mujoco.MjModel:
    """The arm alone (``arm.xml``), compiled once, at the scene's timestep.

    Used for kinematics (inverse kinematics, Jacobians, mass matrices); the arm's joints are the
    model's only joints, so ``qpos`` is the 7 joint angles. Do not modify the returned model.
    """
    model = load_model("arm")
    model.opt.timestep = TIMESTEP
    return model


def joint_qpos_indices(model: mujoco.MjModel) -> np.ndarray:
    """Addresses in ``qpos`` of ``joint1`` … ``joint7`` in any model that contains the arm."""
    return np.array([model.joint(name).qposadr[0] for name in JOINT_NAMES])


def joint_dof_indices(model: mujoco.MjModel) -> np.ndarray:
    """Addresses in ``qvel`` of ``joint1`` … ``joint7`` in any model that contains the arm."""
    return np.array([model.joint(name).dofadr[0] for name in JOINT_NAMES])


def actuator_indices(model: mujoco.MjModel) -> np.ndarray:
    """Indices of ``actuator1`` … ``actuator7`` in any model that contains the arm."""
    return np.array([model.actuator(name).id for name in ACTUATOR_NAMES])


@functools.cache
def _collision_chain() -> tuple:
    """The arm's serial chain and collision geoms, read from ``arm.xml``.

    Returns ``(base, links, geoms)``: the base position; per body of the chain its offset in
    the parent frame and the index (0, 1, 2) of its joint's axis (every body of the arm has its
    parent's orientation at q = 0 and a hinge at its origin about x, y or z, which this
    checks); per collision geom its body's index in the chain (-1: the static base, its
    pedestal and mount), centre offset, local axis, half-length (0: not a capsule) and radius
    (a capsule's, or the bounding sphere's). The collision geoms are those of group
    ``COLLISION_GROUP``: they cover every visual geom of the robot.
    """
    model = arm_model()
    chain = [model.body(name).id for name in LINK_NAMES]
    paddle = model.body(PADDLE_BODY).id
    base = model.body_pos[model.body_parentid[chain[0]]].copy()
    links = []
    for body in chain + [paddle]:
        if not np.allclose(model.body_quat[body], (1, 0, 0, 0)):
            raise ValueError("arm bodies must keep their parent's orientation at q = 0")
        axis = None
        if model.body_jntnum[body]:
            jnt = model.body_jntadr[body]
            if np.any(model.jnt_pos[jnt] != 0):
                raise ValueError("arm joints must sit at their body's origin")
            axes = np.flatnonzero(model.jnt_axis[jnt])
            if len(axes) != 1 or model.jnt_axis[jnt][axes[0]] != 1.0:
                raise ValueError("arm joints must turn about x, y or z")
            axis = int(axes[0])
        links.append((model.body_pos[body].copy(), axis))
    order = chain + [paddle]
    geoms = []
    for g in _collision_geoms():
        body = int(model.geom_bodyid[g])
        k = order.index(body) if body in order else -1
        mat = np.empty(9)
        mujoco.mju_quat2Mat(mat, model.geom_quat[g])
        local_z = mat.reshape(3, 3)[:, 2]
        if model.geom_type[g] == mujoco.mjtGeom.mjGEOM_CAPSULE:
            geoms.append((k, model.geom_pos[g].copy(), local_z, model.geom_size[g][1],
                          model.geom_size[g][0]))  # fmt: skip
        else:
            geoms.append((k, model.geom_pos[g].copy(), local_z, 0.0, model.geom_rbound[g]))
    return base, links, geoms


def arm_reach() -> float:
    """An upper bound (m) on the distance from the arm's base to any point of its collision geoms.

    The triangle inequality along the serial chain: the sum of the body offsets down to each
    geom's body, its centre offset and its bounding radius; no configuration gets further.
    """
    _, links, geoms = _collision_chain()
    offsets = np.cumsum([np.linalg.norm(pos) for pos, _ in links])
    return float(max((offsets[k] if k >= 0 else 0.0) + np.linalg.norm(pos) + half + radius
                     for k, pos, _, half, radius in geoms))  # fmt: skip


def arm_base_position() -> np.ndarray:
    """The world position (3,) of the arm's base (the origin of ``link1``)."""
    return _collision_chain()[0].copy()


def _frames(q: np.ndarray) -> list[tuple[np.ndarray, list[np.ndarray]]]:
    """World frames of the chain's bodies for joint angles q (M, 7), as columns of samples.

    Each is (position (3, M), the three columns of its rotation matrix, each (3, M)); every
    joint turns about a principal axis of its body, so a rotation is a few array operations.
    """
    base, links, _ = _collision_chain()
    flat = q.T  # (7, M)
    m = flat.shape[1]
    rot = [np.repeat(np.eye(3)[:, k : k + 1], m, axis=1) for k in range(3)]
    pos = np.repeat(base[:, None], m, axis=1)
    frames = []
    j = 0
    for offset, axis in links:
        pos = pos + sum(rot[k] * offset[k] for k in range(3) if offset[k] != 0)
        if axis is not None:
            c, s = np.cos(flat[j]), np.sin(flat[j])
            u, v = [(1, 2), (2, 0), (0, 1)][axis]  # the plane the joint turns in
            rot = list(rot)
            rot[u], rot[v] = c * rot[u] + s * rot[v], c * rot[v] - s * rot[u]
            j += 1
        frames.append((pos, rot))
    return frames


def blade_centre(q: np.ndarray) -> tuple[np.ndarray, float]:
    """The paddle blade's centre (..., 3) at joint angles q (..., 7) and its bounding radius.

    The blade is the one part of the robot that may touch the ball (with its face).
    """
    _, _, geoms = _collision_chain()
    q = np.asarray(q, dtype=float)
    k, offset, _, _, radius = geoms[_blade_index()]
    p, r = _frames(q.reshape(-1, q.shape[-1]))[k]
    centre = p + sum(r[i] * offset[i] for i in range(3) if offset[i] != 0)
    return centre.T.reshape(q.shape[:-1] + (3,)), float(radius)


@functools.cache
def _collision_geoms() -> tuple[int, ...]:
    """The ids of the robot's collision geoms (group ``COLLISION_GROUP``) in ``arm_model()``."""
    model = arm_model()
    return tuple(g for g in range(model.ngeom) if model.geom_group[g] == COLLISION_GROUP)


@functools.cache
def _blade_index() -> int:
    return _collision_geoms().index(arm_model().geom(PADDLE_GEOM).id)


def _sphere_columns(
    q: np.ndarray, per_capsule: int, skip: Callable[[float], bool] | None = None
) -> list[tuple[np.ndarray, float, float]]:
    """The covering spheres of ``collision_spheres`` as (centre (3, M), radius, reach), q (M, 7).

    ``reach`` bounds the distance of the sphere's points from the base in any configuration;
    spheres for which ``skip(reach)`` is true are left out (their centre is None). The static
    geoms of the base (pedestal, mount) are not among them (``static_capsules``).
    """
    _, links, geoms = _collision_chain()
    frames = _frames(q)
    chain = np.cumsum([np.linalg.norm(offset) for offset, _ in links])
    spheres = []
    for k, offset, local_z, half, radius in geoms:
        if k < 0:
            continue
        p, r = frames[k]
        centre = p + sum(r[i] * offset[i] for i in range(3) if offset[i] != 0)
        if half > 0:
            spacing = 2.0 * half / (per_capsule - 1)
            direction = sum(r[i] * local_z[i] for i in range(3) if local_z[i] != 0)
            for s in np.linspace(-half, half, per_capsule):
                big = radius + 0.5 * spacing
                reach = chain[k] + np.linalg.norm(offset) + abs(s) + big
                out = None if skip is not None and skip(reach) else centre + s * direction
                spheres.append((out, big, reach))
        else:
            reach = chain[k] + np.linalg.norm(offset) + radius
            spheres.append((None if skip is not None and skip(reach) else centre, radius, reach))
    return spheres


@functools.cache
def static_capsules() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The robot's static collision geoms (pedestal, mount) as world capsules.

    Returns:
        ``(a, b, radii)``: (C, 3) and (C, 3) the ends of each capsule's segment (equal for a
        sphere; any other geom by its bounding sphere) and (C,) their radii.
    """
    base, _, geoms = _collision_chain()
    ends, radii = [], []
    for k, offset, local_z, half, radius in geoms:
        if k >= 0:
            continue
        ends.append((base + offset - half * local_z, base + offset + half * local_z))
        radii.append(radius)
    a, b = (np.array([e[i] for e in ends]).reshape(-1, 3) for i in (0, 1))
    for arr in (a, b):
        arr.setflags(write=False)
    return a, b, np.array(radii)


def robot_gap(points: np.ndarray, q: np.ndarray) -> np.ndarray:
    """A lower bound (m) of the distance from ``points`` (..., 3) to the robot at ``q`` (..., 7).

    The moving links by their covering spheres (``collision_spheres``), the static pedestal and
    mount by their capsules (``static_capsules``); negative inside. ``points`` and ``q`` have
    the same leading shape.
    """
    points = np.asarray(points, dtype=float)
    centres, radii = collision_spheres(q)
    gap = np.min(np.linalg.norm(points[..., None, :] - centres, axis=-1) - radii, axis=-1)
    a, b, rs = static_capsules()
    for i in range(len(rs)):
        seg = b[i] - a[i]
        length2 = float(seg @ seg)
        along = 0.0 if length2 == 0 else np.clip(((points - a[i]) @ seg) / length2, 0.0, 1.0)
        nearest = a[i] + np.asarray(along)[..., None] * seg
        gap = np.minimum(gap, np.linalg.norm(points - nearest, axis=-1) - rs[i])
    return gap


def collision_spheres(q: np.ndarray, per_capsule: int = 5) -> tuple[np.ndarray, np.ndarray]:
    """Spheres that cover the arm's moving collision geoms at joint angles ``q`` (..., 7).

    A capsule is covered by ``per_capsule`` spheres along its segment (radius enlarged by half
    their spacing), any other geom by its bounding sphere.

    Returns:
        ``(centres, radii)``: (..., S, 3) world positions and (S,) radii.
    """
    q = np.asarray(q, dtype=float)
    spheres = _sphere_columns(q.reshape(-1, q.shape[-1]), per_capsule)
    centres = np.stack([c for c, _, _ in spheres], axis=0).transpose(2, 0, 1)  # (M, S, 3)
    radii = np.array([r for _, r, _ in spheres])
    return centres.reshape(q.shape[:-1] + centres.shape[1:]), radii


def obstacle_boxes(model: mujoco.MjModel) -> np.ndarray:
    """The table halves and the net of a scene as axis-aligned boxes (B, 2, 3): centre, half-size.

    The arm-collision sensors watch these (``arm_table``, ``arm_net``).
    """
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    boxes = []
    for name in ("table_own", "table_opponent", "net"):
        geom = model.geom(name)
        if not np.allclose(np.abs(data.geom(name).xmat.reshape(3, 3)), np.eye(3)):
            raise ValueError(f"geom {name} is not axis-aligned")
        boxes.append((data.geom(name).xpos.copy(), geom.size.copy()))
    return np.array(boxes)


def clearance(
    q: np.ndarray, boxes: np.ndarray, floor_z: float = 0.0, far: float = 0.1
) -> np.ndarray:
    """A lower bound (m) of the gap between the arm at ``q`` (..., 7) and the boxes or the floor.

    Computed on the covering spheres of ``collision_spheres``; a sphere that cannot come within
    ``far`` of an obstacle in any configuration (its reach from the base is too short) counts
    with that reach bound instead of its position. A positive value means no contact.
    """
    base = arm_base_position()
    q = np.asarray(q, dtype=float)
    flat = q.reshape(-1, q.shape[-1])
    distances = [base[2] - floor_z]  # from the base to each obstacle
    for middle, half in boxes:
        distances.append(float(np.linalg.norm(np.maximum(np.abs(base - middle) - half, 0.0))))
    nearest = min(distances)
    gap = np.full(flat.shape[0], np.inf)
    for centre, radius, reach in _sphere_columns(flat, 5, skip=lambda r: nearest - r > far):
        for o, d in enumerate(distances):
            if d - reach > far:
                np.minimum(gap, d - reach, out=gap)
            elif o == 0:
                np.minimum(gap, centre[2] - floor_z - radius, out=gap)
            else:
                middle, half = boxes[o - 1]
                sq = sum(np.maximum(np.abs(centre[i] - middle[i]) - half[i], 0.0) ** 2
                         for i in range(3))  # fmt: skip
                np.minimum(gap, np.sqrt(sq) - radius, out=gap)
    return gap.reshape(q.shape[:-1])
