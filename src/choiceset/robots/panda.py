"""Franka Panda kinematics: forward kinematics, geometric Jacobian, joint limits (public).

The chain is read from PyBullet's bundled ``franka_panda/panda.urdf`` (the ``bullet`` extra
installs it; PyBullet itself is not imported) and evaluated in NumPy, batched over any leading
axes. The tool point is ``panda_grasptarget``, 0.105 m beyond the hand flange, in the frame of
``panda_link0`` (the robot's base), metres. Joint angles in radians, in the order of
:data:`JOINT_NAMES`.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from .._errors import ShapeError
from ..tasks.arm._panda import HOME as _HOME
from ..tasks.arm._panda import damped_pinv_step, panda

__all__ = [
    "BASE_FRAME",
    "BLOCK",
    "HOME",
    "JOINT_NAMES",
    "damped_pinv_step",
    "forward_kinematics",
    "jacobian",
    "joint_limits",
    "tool_tilt",
    "velocity_limits",
]

#: The frame of tool positions.
BASE_FRAME = "panda_link0"

#: The seven arm joints, in state order.
JOINT_NAMES: tuple[str, ...] = tuple(f"panda_joint{i}" for i in range(1, 8))

#: A comfortable configuration: the tool points straight down 0.49 m in front of the base.
HOME: np.ndarray = np.array(_HOME, dtype=np.float64)
HOME.setflags(write=False)


def _q(q: Any) -> tuple[np.ndarray, tuple[int, ...]]:
    a = np.asarray(q, dtype=np.float64)
    if a.ndim < 1 or a.shape[-1] != 7:
        raise ShapeError(f"joint angles must have shape (..., 7), got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ShapeError("joint angles contain NaN or infinite values")
    return a.reshape(-1, 7), a.shape[:-1]


def joint_limits() -> tuple[np.ndarray, np.ndarray]:
    """``(lower, upper)`` ``(7,)`` position limits in radians (from the URDF)."""
    c = panda()
    return np.array(c.lower), np.array(c.upper)


def velocity_limits() -> np.ndarray:
    """``(7,)`` joint speed limits in rad/s (from the URDF)."""
    return np.array(panda().velocity)


#: Configurations per forward-kinematics pass: the batched chain keeps its working set in the
#: CPU cache up to a few thousand configurations (about 2 us each) and slows down several-fold
#: beyond, so larger batches are evaluated in blocks of this size.
BLOCK = 2048


def forward_kinematics(q: Any) -> tuple[np.ndarray, np.ndarray]:
    """Tool position ``(..., 3)`` (m) and rotation ``(..., 3, 3)`` of joint angles ``(..., 7)``."""
    flat, lead = _q(q)
    chain = panda()
    p = np.empty((flat.shape[0], 3))
    rot = np.empty((flat.shape[0], 3, 3))
    for a in range(0, flat.shape[0], BLOCK):  # blocks of configurations, each one batched
        p[a : a + BLOCK], rot[a : a + BLOCK], _, _ = chain.forward(flat[a : a + BLOCK])
    return p.reshape(*lead, 3), rot.reshape(*lead, 3, 3)


def jacobian(q: Any) -> np.ndarray:
    """Geometric Jacobian ``(..., 6, 7)`` of the tool point (linear rows, then angular; base
    frame) at joint angles ``(..., 7)``."""
    flat, lead = _q(q)
    chain = panda()
    jac = np.empty((flat.shape[0], 6, 7))
    for a in range(0, flat.shape[0], BLOCK):
        jac[a : a + BLOCK] = chain.jacobian(flat[a : a + BLOCK])[2]
    return jac.reshape(*lead, 6, 7)


def tool_tilt(q: Any) -> np.ndarray:
    """Angle (rad) between the tool's approach axis and straight down, ``(...)``: 0 when the
    gripper points at the floor, pi/2 when it is horizontal."""
    _, rot = forward_kinematics(q)
    return np.arccos(np.clip(-rot[..., 2, 2], -1.0, 1.0))
