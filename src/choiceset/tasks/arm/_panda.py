"""Franka Panda kinematics in plain NumPy, read from PyBullet's bundled URDF (private).

The chain ``panda_link0 -> ... -> panda_link7 -> panda_link8 -> panda_hand ->
panda_grasptarget`` is parsed from ``pybullet_data/franka_panda/panda.urdf`` (the text file;
PyBullet itself is not imported). The seven arm joints are revolute about their frame's z axis;
the two finger joints are prismatic and do not move the grasp target, so the tool point
(``panda_grasptarget``, 0.105 m beyond the hand flange, between the fingertips) depends on the
seven arm joints only.

Everything is batched over a leading axis of B configurations: forward kinematics and the
geometric Jacobian cost a handful of ``(B, 3, 3)`` products per joint, and
:func:`damped_pinv_step` solves the ``(B, 6, 6)`` damped least-squares systems at once.
"""

from __future__ import annotations

import functools
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..._errors import ConfigError

__all__ = [
    "HOME",
    "PandaChain",
    "cross",
    "damped_pinv_step",
    "panda",
    "urdf_path",
]

#: A comfortable configuration: the tool points straight down 0.49 m in front of the base.
HOME = np.array([0.0, -0.3, 0.0, -2.2, 0.0, 1.9, 0.785398163397])


def urdf_path() -> Path:
    """The bundled ``franka_panda/panda.urdf`` of the ``pybullet_data`` package."""
    try:
        import pybullet_data
    except ImportError:  # pragma: no cover - the task registry checks the extra first
        raise ConfigError("the arm tasks need pybullet: pip install 'choiceset[bullet]'") from None
    return Path(pybullet_data.getDataPath()) / "franka_panda" / "panda.urdf"


def _rpy(rpy: np.ndarray) -> np.ndarray:
    """URDF roll-pitch-yaw to a rotation matrix, ``Rz(yaw) Ry(pitch) Rx(roll)``."""
    r, p, y = rpy
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    return rz @ ry @ rx


def _attr(element: ET.Element, child: str, name: str) -> str:
    """Attribute ``name`` of the first ``child`` of a URDF element (a clear error if absent)."""
    node = element.find(child)
    value = None if node is None else node.get(name)
    if value is None:
        raise ConfigError(f"URDF joint {element.get('name')!r} lacks <{child} {name}=...>")
    return value


def _vec(text: str | None) -> np.ndarray:
    return np.array([float(v) for v in (text or "0 0 0").split()], dtype=np.float64)


@dataclass(frozen=True, eq=False)
class PandaChain:
    """The arm's kinematic chain (seven revolute joints about their local z axes).

    Attributes:
        origin_rot: ``(7, 3, 3)`` fixed rotation of each joint frame in its parent link.
        origin_pos: ``(7, 3)`` fixed offset of each joint frame in its parent link.
        tool_rot, tool_pos: fixed transform from ``panda_link7`` to the grasp target.
        lower, upper: ``(7,)`` joint limits (rad).
        velocity: ``(7,)`` joint speed limits (rad/s).
        names: the joint names.
    """

    origin_rot: np.ndarray
    origin_pos: np.ndarray
    tool_rot: np.ndarray
    tool_pos: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    velocity: np.ndarray
    names: tuple[str, ...]

    @classmethod
    def from_urdf(cls, path: str | Path, tool_link: str = "panda_grasptarget") -> PandaChain:
        """Parse the serial chain from ``panda_link0`` to ``tool_link``."""
        root = ET.parse(str(path)).getroot()
        by_child = {_attr(j, "child", "link"): j for j in root.iter("joint")}
        chain = []
        link = tool_link
        while link in by_child:
            j = by_child[link]
            chain.append(j)
            link = _attr(j, "parent", "link")
        chain.reverse()
        rots, poss, lows, ups, vels, names = [], [], [], [], [], []
        tool_r, tool_p = np.eye(3), np.zeros(3)
        fixed_seen = False
        for j in chain:
            o = j.find("origin")
            r = _rpy(_vec(o.get("rpy") if o is not None else None))
            t = _vec(o.get("xyz") if o is not None else None)
            if j.get("type") == "revolute":
                if fixed_seen:
                    raise ConfigError("fixed joints between revolute joints are not supported")
                axis = _vec(_attr(j, "axis", "xyz"))
                if not np.allclose(axis, [0, 0, 1]):
                    raise ConfigError(f"joint {j.get('name')} does not turn about z")
                rots.append(r)
                poss.append(t)
                lows.append(float(_attr(j, "limit", "lower")))
                ups.append(float(_attr(j, "limit", "upper")))
                vels.append(float(_attr(j, "limit", "velocity")))
                names.append(str(j.get("name")))
            elif j.get("type") == "fixed":
                fixed_seen = True
                tool_p = tool_p + tool_r @ t
                tool_r = tool_r @ r
            else:
                raise ConfigError(f"unsupported joint type {j.get('type')!r} in the arm chain")
        if len(names) != 7:
            raise ConfigError(f"expected 7 revolute joints, found {len(names)}")
        ro = lambda a: _ro(np.asarray(a, dtype=np.float64))  # noqa: E731
        return cls(
            ro(rots), ro(poss), ro(tool_r), ro(tool_p), ro(lows), ro(ups), ro(vels), tuple(names)
        )

    def forward(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Forward kinematics of ``(B, 7)`` joint angles.

        Returns:
            ``(p, R, z, o)``: tool position ``(B, 3)``, tool rotation ``(B, 3, 3)``, the joint
            axes ``(B, 7, 3)`` and joint origins ``(B, 7, 3)`` in the base frame (views of the
            batch-last arrays of :meth:`forward_last`).
        """
        p, rot, z, o = self.forward_last(q)
        return p.T, rot.transpose(2, 1, 0), z.transpose(2, 0, 1), o.transpose(2, 0, 1)

    def forward_last(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """:meth:`forward` with the batch axis last: ``p`` ``(3, B)``, the rotation's columns
        ``(3, 3, B)`` (``[c, r]`` is row r of column c), axes and origins ``(7, 3, B)``.

        Frame layout: rows 0-2 of ``m`` are the rotation's columns, row 3 the origin, each
        ``(3, B)``, so a joint's fixed offset is one ``(4, 4) @ (4, 3B)`` product and its turn
        about z mixes rows 0 and 1 only; with the batch last every elementwise operation runs
        over contiguous memory.
        """
        b = q.shape[0]
        m = np.zeros((4, 3, b))
        m[0, 0] = m[1, 1] = m[2, 2] = 1.0
        axes = np.empty((7, 3, b))
        origins = np.empty((7, 3, b))
        qt = q.T
        c, s = np.cos(qt), np.sin(qt)  # (7, B)
        offsets = _offsets(self)
        for i in range(7):
            a = (offsets[i] @ m.reshape(4, -1)).reshape(4, 3, b)
            axes[i] = a[2]
            origins[i] = a[3]
            # turn about z: [x, y] <- [x c + y s, y c - x s]
            x = a[0] * c[i]
            x += a[1] * s[i]
            y = a[1] * c[i]
            y -= a[0] * s[i]
            a[0] = x
            a[1] = y
            m = a
        a = (offsets[7] @ m.reshape(4, -1)).reshape(4, 3, b)
        return a[3], a[:3], axes, origins

    def jacobian(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(p, R, J)``: tool pose and the ``(B, 6, 7)`` geometric Jacobian (linear rows first,
        then angular, in the base frame) of ``(B, 7)`` joint angles."""
        p, rot, z, o = self.forward_last(q)
        lin = cross_first(z, p[None] - o)  # (7, 3, B)
        # stored (B, 7, 6), as the products downstream expect their operand's memory order
        jac = np.ascontiguousarray(np.concatenate([lin, z], axis=1).transpose(2, 0, 1))
        jac = jac.transpose(0, 2, 1)  # (B, 6, 7)
        return p.T, rot.transpose(2, 1, 0), jac


_OFFSETS: dict[int, np.ndarray] = {}


def _offsets(chain: PandaChain) -> np.ndarray:
    """``(8, 4, 4)`` per joint (and the tool): ``[[O^T, 0], [t^T, 1]]``, which maps the rows
    ``[R e_0, R e_1, R e_2, p]`` of a frame to those of the frame offset by ``(O, t)``."""
    key = id(chain)
    if key not in _OFFSETS:
        rots = [*chain.origin_rot, chain.tool_rot]
        poss = [*chain.origin_pos, chain.tool_pos]
        k = np.zeros((8, 4, 4))
        for i, (o, t) in enumerate(zip(rots, poss, strict=True)):
            k[i, :3, :3] = o.T
            k[i, 3, :3] = t
            k[i, 3, 3] = 1.0
        k.setflags(write=False)
        _OFFSETS[key] = k
    return _OFFSETS[key]


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``a x b`` over the last axis (of size 3), faster than ``np.cross`` on small batches."""
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    return np.stack([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0], axis=-1)


def cross_first(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``a x b`` over axis -2 (of size 3) of batch-last arrays ``(..., 3, B)``."""
    a0, a1, a2 = a[..., 0, :], a[..., 1, :], a[..., 2, :]
    b0, b1, b2 = b[..., 0, :], b[..., 1, :], b[..., 2, :]
    return np.stack([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0], axis=-2)


def _ro(a: np.ndarray) -> np.ndarray:
    a = np.array(a, dtype=np.float64)
    a.setflags(write=False)
    return a


@functools.lru_cache(maxsize=1)
def panda() -> PandaChain:
    """The bundled Panda's chain (parsed once per process)."""
    return PandaChain.from_urdf(urdf_path())


def damped_pinv_step(jac: np.ndarray, twist: np.ndarray, damping: float) -> np.ndarray:
    """Joint velocities ``J^T (J J^T + damping^2 I)^-1 v`` for ``(B, 6, 7)`` Jacobians and
    ``(B, 6)`` twists: the damped least-squares (Levenberg-Marquardt) inverse of real
    teleoperation stacks, well behaved near singularities."""
    jjt = jac @ jac.transpose(0, 2, 1)
    jjt = jjt + (damping * damping) * np.eye(jac.shape[1])
    y = np.linalg.solve(jjt, twist[..., None])
    return (jac.transpose(0, 2, 1) @ y)[..., 0]
