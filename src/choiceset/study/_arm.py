"""The study kit's scene of the Franka Panda arm tasks (``arm-*``; private).

The arm's states are ``[q (7), tool position (3), tool z axis (3)]`` (the task's own NumPy
kinematics, :mod:`choiceset.tasks.arm`), so the browser cannot draw them as they are. The
scene builder sends the view (top-down ``x, y`` for Constraint and Precision, side ``y, z``
for Coupling, the plane the joystick moves the tool in), the objects of the context (bin and
post, tower, cup goal) in that plane, the joystick's mapping (which world axis each stick
axis moves, at what speed), the start state and the path the tool takes with the stick at
rest (Precision: without the injected motion noise, which the participant cannot foresee).
The trace adds, to every rolled-out state sequence the server sends (previews, recorded
demonstrations, replays), the tool path, the trash tip (Constraint) and the cup's tilt in
degrees (Coupling), all computed from ``task.model.rollout``'s states on the server.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from .._errors import ConfigError
from ..tasks import TaskModel
from ._runtime import register_scene

__all__ = ["arm_scene", "arm_trace"]

_POSITION, _AXIS = slice(7, 10), slice(10, 13)
#: The drawn plane (indices into the tool position) and its axis names, per arm task.
_VIEWS = {
    "constraint": ("top", (0, 1)),
    "precision": ("top", (0, 1)),
    "coupling": ("side", (1, 2)),
}
_NAMES = "xyz"
#: The cup's height in the views (m): its rim is drawn this far along the cup's axis.
CUP_HEIGHT = 0.09


def _arm_parts(model: TaskModel) -> tuple[Any, Any]:
    scene, params = getattr(model, "scene", None), getattr(model, "params", None)
    name = getattr(scene, "name", None)
    if name not in _VIEWS:
        raise ConfigError(
            f"the arm scene builder draws the arm tasks ({', '.join(_VIEWS)}), got a model "
            f"of type {type(model).__name__}"
        )
    return scene, params


def arm_trace(model: TaskModel, states: np.ndarray) -> dict[str, Any]:
    """What the renderer draws of ``(n, 13)`` states: ``path`` (n, 3) the tool position,
    ``tip`` (n, 3) the trash tip (Constraint), ``tilt_deg`` (n,) the cup's tilt from upright
    and ``cup_top`` (n, 3) the cup's rim (Coupling: the cup's axis is minus the tool's z
    axis)."""
    scene, _ = _arm_parts(model)
    x = np.asarray(states, dtype=np.float64)
    out: dict[str, Any] = {"path": x[:, _POSITION].tolist()}
    if scene.name == "constraint":
        out["tip"] = (x[:, _POSITION] + scene.trash_length * x[:, _AXIS]).tolist()
    if scene.name == "coupling":
        cos_tilt = np.clip(-x[:, _AXIS][:, 2], -1.0, 1.0)
        out["tilt_deg"] = np.degrees(np.arccos(cos_tilt)).tolist()
        # the cup's rim, CUP_HEIGHT along the cup's axis (minus the tool's z axis)
        out["cup_top"] = (x[:, _POSITION] - CUP_HEIGHT * x[:, _AXIS]).tolist()
    return out


def _objects(scene: Any, ctx: np.ndarray) -> list[dict[str, Any]]:
    """The context's objects in the drawn plane (metres)."""
    if scene.name == "constraint":
        return [
            {"shape": "rect", "at": [ctx[0] - 0.04, ctx[1] - 0.04], "size": [0.08, 0.08],
             "stroke": "#2ca02c", "fill": "rgba(44, 160, 44, 0.12)", "label": "bin"},
            {"shape": "circle", "at": [ctx[2], ctx[3]], "r": float(scene.post_radius),
             "fill": "rgba(80, 80, 80, 0.15)"},
            {"shape": "circle", "at": [ctx[2], ctx[3]], "r": 0.03, "fill": "#555",
             "label": "post"},
        ]  # fmt: skip
    if scene.name == "precision":
        return [
            {"shape": "circle", "at": [ctx[0], ctx[1]], "r": 0.02,
             "fill": "rgba(80, 80, 80, 0.5)", "label": "tower"},
            {"shape": "cross", "at": [ctx[0], ctx[1]], "r": 0.015, "stroke": "#000"},
        ]  # fmt: skip
    goal = scene.goal_of(ctx)
    return [
        {"shape": "line", "points": [[-1.0, 0.0], [1.0, 0.0]], "stroke": "#8c6d46",
         "label": "table"},
        {"shape": "circle", "at": [goal[1], goal[2]], "r": 0.03, "fill": "rgba(44, 160, 44, 0.2)",
         "stroke": "#2ca02c", "label": "goal"},
    ]  # fmt: skip


def _objects3d(scene: Any, ctx: np.ndarray) -> list[dict[str, Any]]:
    """The context's objects in the world frame (metres, z up; the table top is z = 0) for
    the 3-D view: boxes (centre, size), upright cylinders (centre, radius, height), spheres."""
    if scene.name == "constraint":
        return [
            {"shape": "box", "at": [ctx[0], ctx[1], 0.03], "size": [0.08, 0.08, 0.06],
             "color": "#2ca02c", "label": "bin"},
            {"shape": "cylinder", "at": [ctx[2], ctx[3], 0.2], "r": 0.03, "h": 0.4,
             "color": "#555555", "label": "post"},
            {"shape": "cylinder", "at": [ctx[2], ctx[3], 0.2], "r": float(scene.post_radius),
             "h": 0.4, "color": "#999999", "opacity": 0.2},
        ]  # fmt: skip
    if scene.name == "precision":
        top = float(scene.place_height)
        return [
            {"shape": "cylinder", "at": [ctx[0], ctx[1], top / 2], "r": 0.02, "h": top,
             "color": "#888888", "label": "tower"},
        ]  # fmt: skip
    goal = np.asarray(scene.goal_of(ctx), dtype=np.float64)
    return [
        {"shape": "sphere", "at": goal.tolist(), "r": 0.03, "color": "#2ca02c",
         "opacity": 0.5, "label": "goal"},
    ]  # fmt: skip


def arm_scene(model: TaskModel, context: np.ndarray) -> dict[str, Any]:
    """The scene fields of an arm task in ``context`` (see the module doc)."""
    scene, params = _arm_parts(model)
    ctx = np.asarray(context, dtype=np.float64)
    view, plane = _VIEWS[scene.name]
    t_len = int(model.horizon)
    lo, hi = np.asarray(model.input_low), np.asarray(model.input_high)
    # the stick at rest, in the context the participant can know (Precision: without the
    # injected motion noise, which they cannot foresee)
    rest_u = np.broadcast_to((lo + hi) / 2, (1, t_len, model.input_dim))
    rest = np.asarray(model.rollout(rest_u, scene.noise_free(ctx)))[0]
    goal = np.asarray(scene.goal_of(ctx), dtype=np.float64)
    objects = _objects(scene, ctx)
    # the view: the rest path, the goal and the objects, 15 cm around them
    pts = [rest[:, _POSITION][:, list(plane)], goal[None, list(plane)]]
    for o in objects:
        if o["shape"] in ("circle", "cross"):
            pts.append(np.array(o["at"]) + np.array([[-o["r"], -o["r"]], [o["r"], o["r"]]]))
        elif o["shape"] == "rect":
            pts.append(np.array([o["at"], np.add(o["at"], o["size"])]))
        elif o["shape"] == "line":  # the table's edge: in view, below the start
            pts.append(np.array([[rest[0, 7 + plane[0]], o["points"][0][1]]]))
    xy = np.concatenate(pts)
    centre, half = (xy.min(axis=0) + xy.max(axis=0)) / 2, float(np.max(np.ptp(xy, axis=0))) / 2
    half += 0.15
    joystick = np.asarray(scene.joystick, dtype=np.float64)
    return {
        "view": view,
        "plane": list(plane),
        "axis_names": [_NAMES[plane[0]], _NAMES[plane[1]]],
        "bounds": [[float(centre[k] - half), float(centre[k] + half)] for k in range(2)],
        "layout": {"position": [7, 10], "axis": [10, 13]},
        "arm": scene.name,
        "objects": objects,
        "objects3d": _objects3d(scene, ctx),
        "start": rest[0].tolist(),
        "rest": {"states": rest.tolist(), **arm_trace(model, rest)},
        "goal": goal.tolist(),
        "control_hz": float(params.control_hz),
        # stick axis i moves the tool along joystick[i] (world frame) at up to speed m/s
        "joystick": {
            "directions": joystick.tolist(),
            "speed": float(scene.speed),
            "labels": [
                ("+" if joystick[i][np.argmax(np.abs(joystick[i]))] > 0 else "-")
                + _NAMES[int(np.argmax(np.abs(joystick[i])))]
                for i in range(2)
            ],
        },
        "trash_length": float(getattr(scene, "trash_length", 0.0)),
    }


register_scene("arm-", arm_scene, trace=arm_trace)
