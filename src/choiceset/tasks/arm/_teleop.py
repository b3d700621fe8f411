"""Teleoperate an arm task yourself and record demonstrations (``choiceset teleop``; private).

The scene is shown in PyBullet (``p.GUI``, or ``p.DIRECT`` when headless) but driven by the
task's own NumPy kinematics: every control step the joystick values go through the task's
interface (``model._engine.step``, exactly what ``model.rollout`` integrates) and the
resulting joint angles are written into the PyBullet arm for display. The recorded inputs are
therefore re-rolled out by ``model.rollout`` to the same states, and the file is the library's
demonstration format (:func:`choiceset.save_demonstrations`).

Input sources (``--input``):

* ``gamepad``: the first game controller, through pygame-ce (extra ``teleop``); the left stick's
  x axis is joystick axis 1 and its y axis (pushed forward) is axis 2; dead zone 0.1;
* ``keyboard``: the arrow keys in the PyBullet window (needs the GUI): left/right is axis 1,
  up/down axis 2, full deflection while a key is held;
* ``script:PATH``: recorded joystick values, a JSON list of ``[a1, a2]`` pairs (or a list of
  such lists, one per demonstration), or a CSV file with two columns (an optional header
  line); rows are consumed in order, T per demonstration. Used by the tests (headless).
"""

from __future__ import annotations

import csv
import json
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from ..._errors import ConfigError, EmptyError
from .._protocol import Demonstration
from .._registry import MissingExtraError, Task, make

__all__ = [
    "GamepadInput",
    "KeyboardInput",
    "ScriptInput",
    "TeleopResult",
    "parse_input",
    "record",
]

DEAD_ZONE = 0.1


class InputSource(Protocol):
    """Where joystick values come from: ``read(t)`` returns the ``(2,)`` values for step t."""

    name: str

    def start(self, demo: int) -> None: ...
    def read(self, t: int) -> np.ndarray: ...
    def close(self) -> None: ...


def _check_values(a: np.ndarray, where: str) -> np.ndarray:
    if a.ndim != 2 or a.shape[1] != 2:
        raise ConfigError(f"{where}: joystick values must be pairs [a1, a2], got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ConfigError(f"{where}: joystick values must be finite numbers")
    if np.any(np.abs(a) > 1.0):
        raise ConfigError(f"{where}: joystick values must lie in [-1, 1]")
    return a


class ScriptInput:
    """Scripted joystick values from a JSON or CSV file (see the module doc)."""

    name = "script"

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        if not self.path.is_file():
            raise ConfigError(f"{self.path}: no such input script")
        text = self.path.read_text(encoding="utf-8")
        rows: list[np.ndarray] = []
        try:
            if self.path.suffix.lower() == ".json":
                data = json.loads(text)
                if not isinstance(data, list) or not data:
                    raise ConfigError(f"{self.path}: expected a non-empty JSON list")
                parts = (
                    data
                    if isinstance(data[0], list) and data[0] and isinstance(data[0][0], list)
                    else [data]
                )
                rows = [np.asarray(p, dtype=np.float64) for p in parts]
            else:
                lines = [
                    r for r in csv.reader(text.splitlines()) if r and any(c.strip() for c in r)
                ]
                if lines and not _is_number(lines[0][0]):
                    lines = lines[1:]
                rows = [np.asarray([[float(c) for c in r] for r in lines], dtype=np.float64)]
        except (ValueError, TypeError) as exc:
            raise ConfigError(f"{self.path}: malformed input script ({exc})") from None
        if not rows or any(r.size == 0 for r in rows):
            raise EmptyError(f"{self.path}: the input script holds no joystick values")
        self._values = np.concatenate([_check_values(r, str(self.path)) for r in rows])
        self._next = 0

    def start(self, demo: int) -> None:
        pass

    def read(self, t: int) -> np.ndarray:
        if self._next >= len(self._values):
            raise EmptyError(
                f"{self.path}: the input script ran out after {len(self._values)} steps"
            )
        v = self._values[self._next]
        self._next += 1
        return v

    def close(self) -> None:
        pass


def _is_number(s: str) -> bool:
    try:
        float(s)
    except ValueError:
        return False
    return True


class GamepadInput:
    """The first game controller through pygame-ce (its left stick)."""

    name = "gamepad"

    def __init__(self) -> None:
        try:
            import pygame
        except ImportError:
            raise MissingExtraError(
                "--input gamepad needs pygame-ce: pip install 'choiceset[teleop]'"
            ) from None
        self._pg = pygame
        pygame.init()
        pygame.joystick.init()
        if pygame.joystick.get_count() == 0:
            pygame.quit()
            raise ConfigError("no gamepad found; plug one in or use --input keyboard")
        self._stick = pygame.joystick.Joystick(0)
        self._stick.init()

    def start(self, demo: int) -> None:
        self._pg.event.pump()

    def read(self, t: int) -> np.ndarray:
        self._pg.event.pump()
        raw = np.array([self._stick.get_axis(0), -self._stick.get_axis(1)], dtype=np.float64)
        raw[np.abs(raw) < DEAD_ZONE] = 0.0
        return np.clip(raw, -1.0, 1.0)

    def close(self) -> None:
        self._pg.quit()


class KeyboardInput:
    """Arrow keys held in the PyBullet GUI window."""

    name = "keyboard"

    def __init__(self, bullet: Any, client: int) -> None:
        self._p, self._client = bullet, client
        self._keys = {
            bullet.B3G_LEFT_ARROW: (0, -1.0),
            bullet.B3G_RIGHT_ARROW: (0, 1.0),
            bullet.B3G_UP_ARROW: (1, 1.0),
            bullet.B3G_DOWN_ARROW: (1, -1.0),
        }

    def start(self, demo: int) -> None:
        pass

    def read(self, t: int) -> np.ndarray:
        events = self._p.getKeyboardEvents(physicsClientId=self._client)
        u = np.zeros(2)
        for key, state in events.items():
            if key in self._keys and state & self._p.KEY_IS_DOWN:
                axis, sign = self._keys[key]
                u[axis] += sign
        return np.clip(u, -1.0, 1.0)

    def close(self) -> None:
        pass


def parse_input(spec: str) -> tuple[str, Path | None]:
    """``"keyboard"``, ``"gamepad"`` or ``"script:PATH"`` -> ``(kind, path)``."""
    if spec in ("keyboard", "gamepad"):
        return spec, None
    if spec.startswith("script:") and len(spec) > len("script:"):
        return "script", Path(spec[len("script:") :])
    raise ConfigError(f"--input must be keyboard, gamepad or script:PATH, got {spec!r}")


# ---------------------------------------------------------------------------- the viewer


class _Viewer:
    """The PyBullet scene: the bundled Panda driven by the task's joint angles."""

    def __init__(self, task: Task, gui: bool) -> None:
        import pybullet as p
        import pybullet_data

        self.p = p
        self.client = p.connect(p.GUI if gui else p.DIRECT)
        if self.client < 0:
            raise ConfigError(
                "cannot open the PyBullet window (no display?); record headless with "
                "--headless --input script:PATH"
            )
        p.setAdditionalSearchPath(pybullet_data.getDataPath(), physicsClientId=self.client)
        self.arm = p.loadURDF(
            "franka_panda/panda.urdf", useFixedBase=True, physicsClientId=self.client
        )
        p.loadURDF("plane.urdf", [0, 0, 0], physicsClientId=self.client)
        self.task = task
        self._bodies: list[int] = []
        self._cup: int | None = None
        if gui:
            p.resetDebugVisualizerCamera(
                1.2, 60, -35, [0.45, 0.05, 0.2], physicsClientId=self.client
            )

    def _box(self, half: list[float], pos: list[float], rgba: list[float]) -> int:
        p, c = self.p, self.client
        shape = p.createVisualShape(p.GEOM_BOX, halfExtents=half, rgbaColor=rgba, physicsClientId=c)
        return int(p.createMultiBody(0, -1, shape, basePosition=pos, physicsClientId=c))

    def _cylinder(self, r: float, h: float, pos: list[float], rgba: list[float]) -> int:
        p, c = self.p, self.client
        shape = p.createVisualShape(
            p.GEOM_CYLINDER, radius=r, length=h, rgbaColor=rgba, physicsClientId=c
        )
        return int(p.createMultiBody(0, -1, shape, basePosition=pos, physicsClientId=c))

    def scene(self, context: np.ndarray) -> None:
        """Place the task's objects for this episode."""
        p, c = self.p, self.client
        for b in self._bodies:
            p.removeBody(b, physicsClientId=c)
        self._bodies = []
        name = self.task.model.scene.name  # type: ignore[attr-defined]
        ctx = [float(v) for v in context]
        if name == "constraint":
            self._bodies.append(
                self._box([0.05, 0.05, 0.06], [ctx[0], ctx[1], 0.06], [0, 0.6, 0, 1])
            )
            self._bodies.append(
                self._cylinder(0.03, 0.5, [ctx[2], ctx[3], 0.25], [0.4, 0.4, 0.4, 1])
            )
        elif name == "precision":
            self._bodies.append(
                self._cylinder(0.02, 0.2, [ctx[0], ctx[1], 0.1], [0.8, 0.5, 0.2, 1])
            )
        else:
            goal = self.task.model.scene.goal_of(context)  # type: ignore[attr-defined]
            self._bodies.append(
                self._box([0.04, 0.04, 0.005], [goal[0], goal[1], goal[2] - 0.06], [0, 0.6, 0, 1])
            )
            if self._cup is None:
                self._cup = int(p.loadURDF("objects/mug.urdf", [0.45, 0, 0.1], physicsClientId=c))

    def show(self, state: np.ndarray) -> None:
        """Write the 7 joint angles of a ``(13,)`` state into the arm (fingers closed)."""
        p, c = self.p, self.client
        for i in range(7):
            p.resetJointState(self.arm, i, float(state[i]), physicsClientId=c)
        for i in (9, 10):
            p.resetJointState(self.arm, i, 0.01, physicsClientId=c)
        if self._cup is not None:
            # the cup hangs below the grasp point with its axis along minus the tool's z
            pos, z = state[7:10], -state[10:13]
            axis = np.cross([0.0, 0.0, 1.0], z)
            s, cth = np.linalg.norm(axis), float(np.dot([0.0, 0.0, 1.0], z))
            ang = float(np.arctan2(s, cth))
            quat = p.getQuaternionFromAxisAngle(
                (axis / s).tolist() if s > 1e-12 else [1.0, 0.0, 0.0], ang
            )
            p.resetBasePositionAndOrientation(
                self._cup, (pos - 0.05 * z).tolist(), quat, physicsClientId=c
            )

    def close(self) -> None:
        self.p.disconnect(physicsClientId=self.client)


# ---------------------------------------------------------------------------- recording


@dataclass(frozen=True)
class TeleopResult:
    """What :func:`record` wrote: the file, the demonstrations and the recording info."""

    path: Path
    demos: tuple[Demonstration, ...]
    info: dict[str, Any]


def _episodes(task: Task, n: int, seed: int) -> Iterator[np.ndarray]:
    yield from task.sample_contexts(n, np.random.default_rng(seed))


def record(
    task_id: str,
    out: str | Path,
    *,
    participant: int | None = None,
    demos: int = 3,
    source: str = "keyboard",
    headless: bool = False,
    seed: int = 0,
    overwrite: bool = False,
    realtime: bool | None = None,
) -> TeleopResult:
    """Teleoperate ``task_id`` for ``demos`` episodes and save them to ``out`` (``.npz``).

    Args:
        task_id: a registered arm task (its model must be an arm model).
        out: the demonstration file to write (refused if it exists, unless ``overwrite``).
        participant: recorded in the file's ``task_params`` and ``info``.
        demos: how many demonstrations (episodes, contexts drawn from ``seed``).
        source: ``"keyboard"``, ``"gamepad"`` or ``"script:PATH"``.
        headless: PyBullet ``DIRECT`` instead of the GUI (keyboard input needs the GUI).
        seed: seed of the episode contexts.
        overwrite: replace an existing file.
        realtime: pace the steps at the control rate (default: with the GUI only).
    """
    from ..._demofile import save_demonstrations
    from ._model import ArmModel

    if isinstance(demos, bool) or not isinstance(demos, int) or demos < 1:
        raise ConfigError(f"--demos must be an integer >= 1, got {demos!r}")
    kind, script = parse_input(source)
    if kind == "keyboard" and headless:
        raise ConfigError("--input keyboard needs the PyBullet window; drop --headless")
    target = Path(out)
    if target.suffix != ".npz":
        target = target.with_name(target.name + ".npz")
    if target.exists() and not overwrite:
        raise ConfigError(f"{target}: exists (pass --overwrite to replace it)")
    params = {} if participant is None else {"participant": int(participant)}
    task = make(task_id, **params)
    model = task.model
    if not isinstance(model, ArmModel):
        raise ConfigError(f"choiceset teleop drives the arm tasks; {task_id!r} is not one")
    try:
        import pybullet  # noqa: F401
    except ImportError:
        raise MissingExtraError(
            "choiceset teleop needs pybullet: pip install 'choiceset[teleop]'"
        ) from None
    reader: InputSource
    if kind == "script":
        assert script is not None
        reader = ScriptInput(script)
    elif kind == "gamepad":
        reader = GamepadInput()
    viewer = _Viewer(task, gui=not headless)
    if kind == "keyboard":
        reader = KeyboardInput(viewer.p, viewer.client)
    pace = (not headless) if realtime is None else bool(realtime)
    dt = model.params.dt
    recorded: list[Demonstration] = []
    try:
        for i, ctx in enumerate(_episodes(task, demos, seed)):
            viewer.scene(ctx)
            reader.start(i)
            eng = model._engine
            q, ref = eng.init(1)
            viewer.show(eng.state(q)[0])
            u = np.zeros((model.horizon, 2))
            for t in range(model.horizon):
                tick = time.monotonic()
                u[t] = np.clip(reader.read(t), -1.0, 1.0)
                q, ref, _ = eng.step(q, ref, u[t][None], ctx, t)
                viewer.show(eng.state(q)[0])
                if pace:
                    time.sleep(max(0.0, dt - (time.monotonic() - tick)))
            states = model.rollout(u[None], ctx)[0]
            recorded.append(Demonstration(ctx, u, states))
    finally:
        reader.close()
        viewer.close()
    info = {
        "participant": participant,
        "input_device": reader.name if kind != "script" else f"script:{script}",
        "recorded_with": "choiceset teleop",
        "control_hz": model.params.control_hz,
        "context_seed": int(seed),
        "headless": bool(headless),
    }
    path = save_demonstrations(
        target, recorded, task_id=task_id, task_params=task.params, info=info, overwrite=overwrite
    )
    return TeleopResult(path, tuple(recorded), info)
