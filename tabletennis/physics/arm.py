"""Facts about the robot arm: joint names, joint and velocity limits, the home posture.

The arm is defined in ``assets/tabletennis/arm.xml`` (a Barrett-WAM-like 7-DoF arm with a paddle);
this module mirrors the numbers that the Python side needs, and a test checks that they agree
with the compiled model.
"""

from __future__ import annotations

import functools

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

#: Joint velocity limits (rad/s): a WAM-like arm; shoulder and elbow (5 rad/s, DESIGN.md §2)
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
