"""Swarm's two simulators of the same three race cars (private).

* :func:`twin_rollout`: a kinematic bicycle model in NumPy, vectorised over trajectories and
  cars, with a first-order speed lag; its constants (:data:`TWIN`) were measured on PyBullet's
  bundled ``racecar/racecar.urdf`` stepped by this module's :func:`bullet_rollout` (steady
  speed and turn rates; the agreement is checked by a test, measured by
  ``benchmarks/bench_swarm.py`` and reported in ``docs/tasks.md``).
* :func:`bullet_rollout`: the same commands through PyBullet (``p.DIRECT``, one physics client
  per process, created lazily and closed at exit or by :func:`close_client`), the world rebuilt
  from scratch for every trajectory (``resetSimulation``), so a rollout depends only on its
  inputs, never on what ran before.

Both advance in simulation time with a fixed step (``dt`` per command, PyBullet at a fixed
``1 / physics_hz``), never wall-clock. Both share the geometric events: a car whose centre comes
within ``car_radius`` of an obstacle (box distance) has *crashed*, one within ``goal_radius`` of
the goal has *parked*; either way it stops there for the rest of the episode.

Per-car state (6 numbers, cars in order, so a state has 18): ``x, y, yaw, v, speed_cmd,
steer_cmd`` (the command the car is holding, each in the interface's units: speed in [0, 1],
steering in [-1, 1]).
"""

from __future__ import annotations

import atexit
from dataclasses import dataclass
from typing import Any

import numpy as np

from .._safeio import import_quietly
from ._registry import MissingExtraError

N_CARS = 3
CAR_DIM = 6


@dataclass(frozen=True)
class TwinConstants:
    """The kinematic twin's constants (measured on PyBullet's racecar, see ``docs/tasks.md``).

    Attributes:
        v_max: speed (m/s) at speed command 1 (PyBullet: wheel target velocity ``wheel_omega``).
        tau: time constant (s) of the first-order speed response.
        steer_max: front-wheel angle (rad) at steering command 1.
        wheelbase: effective wheelbase (m) of the bicycle model.
        wheel_omega: PyBullet's wheel target velocity (rad/s) at speed command 1.
        wheel_force: PyBullet's wheel motor force.
    """

    v_max: float = 1.018
    tau: float = 0.08
    steer_max: float = 0.35
    wheelbase: float = 0.42
    wheel_omega: float = 20.0
    wheel_force: float = 10.0


TWIN = TwinConstants()


def _outside(xy: np.ndarray, obstacles: np.ndarray, half: float) -> tuple[np.ndarray, ...]:
    """Per obstacle ``(..., n)``: how far outside the square a point is along x and along y
    (negative inside), broadcast over the few obstacles (one ufunc call per operation)."""
    dx = np.abs(xy[..., 0:1] - obstacles[:, 0]) - half
    dy = np.abs(xy[..., 1:2] - obstacles[:, 1]) - half
    return dx, dy


def obstacle_gap(xy: np.ndarray, obstacles: np.ndarray, half: float) -> np.ndarray:
    """``(...,)`` distance from points ``(..., 2)`` to the nearest square obstacle's surface
    (squares of half-side ``half`` centred at ``(n, 2)`` ``obstacles``; box distance, negative
    inside)."""
    if obstacles.shape[0] == 0:
        return np.full(xy.shape[:-1], np.inf)
    dx, dy = _outside(xy, obstacles, half)
    inside = np.maximum(dx, dy)
    out = np.hypot(np.maximum(dx, 0.0), np.maximum(dy, 0.0))
    return np.min(np.where(inside < 0, inside, out), axis=-1)


def within(xy: np.ndarray, obstacles: np.ndarray, half: float, radius: float) -> np.ndarray:
    """``(...,)`` whether points ``(..., 2)`` lie within ``radius`` of some square obstacle
    (``obstacle_gap(...) <= radius``, cheaper: squared distances only)."""
    if obstacles.shape[0] == 0:
        return np.zeros(xy.shape[:-1], dtype=bool)
    dx, dy = _outside(xy, obstacles, half)
    np.maximum(dx, 0.0, out=dx)
    np.maximum(dy, 0.0, out=dy)
    return np.any(dx * dx + dy * dy <= radius * radius, axis=-1)


@dataclass(frozen=True)
class World:
    """What both simulators need: the course and the event radii."""

    starts: np.ndarray  # (3, 3) x, y, yaw
    obstacles: np.ndarray  # (n, 2)
    obstacle_half: float
    car_radius: float
    goal_radius: float
    initial_command: tuple[float, float]
    dt: float
    twin_substeps: int
    physics_hz: int

    def stopped(self, xy: np.ndarray) -> np.ndarray:
        """``(...,)`` True where a car at ``(..., 2)`` has crashed or parked."""
        crash = within(xy, self.obstacles, self.obstacle_half, self.car_radius)
        return crash | (xy[..., 0] ** 2 + xy[..., 1] ** 2 <= self.goal_radius**2)

    def initial_state(self, batch: int) -> np.ndarray:
        """``(batch, 3, 6)`` cars at their starts, at rest, holding the initial command."""
        s = np.zeros((batch, N_CARS, CAR_DIM))
        s[:, :, 0:3] = self.starts
        s[:, :, 4] = self.initial_command[0]
        s[:, :, 5] = self.initial_command[1]
        return s


def twin_step(state: np.ndarray, world: World, c: TwinConstants = TWIN) -> np.ndarray:
    """Advance ``(..., 3, 6)`` car states by one command period ``world.dt`` (a new array).

    Each car follows its held command (``state[..., 4:6]``) through ``twin_substeps`` fixed
    integration substeps; a stopped car (crashed or parked) keeps its pose with zero speed.
    The events are checked once per command period, at its end, as in :func:`bullet_rollout`."""
    return twin_step_live(state, ~world.stopped(state[..., 0:2]), world, c)[0]


def twin_step_live(
    state: np.ndarray, live: np.ndarray, world: World, c: TwinConstants = TWIN
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`twin_step` given which cars are still moving (``~world.stopped`` of the state's
    positions, e.g. carried from the previous step); returns the new state and its mask."""
    s = np.array(state, dtype=np.float64, copy=True)
    h = world.dt / world.twin_substeps
    keep = np.exp(-h / c.tau)
    v_cmd = np.where(live, np.clip(s[..., 4], 0.0, 1.0) * c.v_max, 0.0)
    turn = np.tan(np.clip(s[..., 5], -1.0, 1.0) * c.steer_max) / c.wheelbase
    x, y, yaw, v = s[..., 0], s[..., 1], s[..., 2], np.where(live, s[..., 3], 0.0)
    for _ in range(world.twin_substeps):  # fixed substeps of simulation time
        v = v_cmd + (v - v_cmd) * keep
        yaw = yaw + v * turn * h
        x = x + v * np.cos(yaw) * h
        y = y + v * np.sin(yaw) * h
    s[..., 0], s[..., 1], s[..., 2] = x, y, yaw
    stopped = world.stopped(s[..., 0:2])
    s[..., 3] = np.where(stopped, 0.0, v)
    return s, ~stopped


def twin_rollout(commands: np.ndarray, world: World) -> np.ndarray:
    """``(B, T, 3, 2)`` per-step held commands of every car -> ``(B, T + 1, 3, 6)`` states.

    ``commands[:, t]`` is what each car holds during step t (the interface has already applied
    "the others keep their last command")."""
    B, T = commands.shape[:2]
    out = np.empty((B, T + 1, N_CARS, CAR_DIM))
    s = world.initial_state(B)
    live = ~world.stopped(s[..., 0:2])
    out[:, 0] = s
    for t in range(T):  # time is sequential; everything else is batched
        s[..., 4:6] = commands[:, t]
        s, live = twin_step_live(s, live, world)
        out[:, t + 1] = s
    return out


# -- PyBullet -----------------------------------------------------------------------------------

_CLIENT: list[int] = []
_WHEELS = (2, 3, 5, 7)
_STEERING = (4, 6)


def _pybullet() -> Any:
    try:
        pybullet = import_quietly("pybullet")  # its C banner never reaches the terminal
        import pybullet_data  # noqa: F401
    except ImportError:
        raise MissingExtraError(
            "the swarm task needs PyBullet: pip install 'choiceset[bullet]'"
        ) from None
    return pybullet


def client() -> int:
    """This process' PyBullet physics client (``p.DIRECT``, created on first use)."""
    p = _pybullet()
    if _CLIENT and p.isConnected(_CLIENT[0]):
        return _CLIENT[0]
    _CLIENT.clear()
    _CLIENT.append(int(p.connect(p.DIRECT)))
    return _CLIENT[0]


def close_client() -> bool:
    """Disconnect this process' physics client; ``True`` if one was open."""
    if not _CLIENT:
        return False
    p = _pybullet()
    cid = _CLIENT.pop()
    if p.isConnected(cid):
        p.disconnect(cid)
        return True
    return False


def client_open() -> bool:
    """Whether this process holds a connected physics client."""
    if not _CLIENT:
        return False
    return bool(_pybullet().isConnected(_CLIENT[0]))


atexit.register(close_client)


def _build(p: Any, cid: int, world: World) -> list[int]:
    import pybullet_data

    p.resetSimulation(physicsClientId=cid)
    p.setAdditionalSearchPath(pybullet_data.getDataPath(), physicsClientId=cid)
    p.setGravity(0, 0, -10, physicsClientId=cid)
    p.setTimeStep(1.0 / world.physics_hz, physicsClientId=cid)
    p.setPhysicsEngineParameter(numSubSteps=0, deterministicOverlappingPairs=1, physicsClientId=cid)
    p.loadURDF("plane.urdf", physicsClientId=cid)
    h = world.obstacle_half
    box = p.createCollisionShape(p.GEOM_BOX, halfExtents=[h, h, h], physicsClientId=cid)
    for ox, oy in world.obstacles:
        p.createMultiBody(0, box, basePosition=[float(ox), float(oy), h], physicsClientId=cid)
    cars = []
    for x, y, yaw in world.starts:
        q = p.getQuaternionFromEuler([0.0, 0.0, float(yaw)])
        car = p.loadURDF("racecar/racecar.urdf", [float(x), float(y), 0.2], q, physicsClientId=cid)
        for j in range(p.getNumJoints(car, physicsClientId=cid)):
            p.setJointMotorControl2(
                car, j, p.VELOCITY_CONTROL, targetVelocity=0, force=0, physicsClientId=cid
            )
        cars.append(car)
    # let the cars settle on their wheels before the clock starts
    for _ in range(world.physics_hz // 4):
        p.stepSimulation(physicsClientId=cid)
    return cars


def _read(p: Any, cid: int, car: int) -> tuple[float, float, float, float]:
    pos, q = p.getBasePositionAndOrientation(car, physicsClientId=cid)
    vel, _ = p.getBaseVelocity(car, physicsClientId=cid)
    yaw = p.getEulerFromQuaternion(q)[2]
    return float(pos[0]), float(pos[1]), float(yaw), float(np.hypot(vel[0], vel[1]))


def bullet_rollout(
    commands: np.ndarray, world: World, c: TwinConstants = TWIN, settle: bool = True
) -> np.ndarray:
    """The same contract as :func:`twin_rollout`, stepped in PyBullet (one world per row).

    The start poses are the world's (the cars are placed there after settling, so both
    simulators start from the same state). Crashes and parking are the shared geometric
    events: from the first step at which a car is stopped, its recorded state is frozen there
    with zero speed (in PyBullet the body may still slide; it no longer counts)."""
    p = _pybullet()
    cid = client()
    B, T = commands.shape[:2]
    sub = round(world.dt * world.physics_hz)
    out = np.empty((B, T + 1, N_CARS, CAR_DIM))
    for b in range(B):  # PyBullet: one episode at a time
        cars = _build(p, cid, world)
        s = world.initial_state(1)[0]
        for i, car in enumerate(cars):  # place exactly at the start pose, at rest
            q = p.getQuaternionFromEuler([0.0, 0.0, float(world.starts[i, 2])])
            pos, _ = p.getBasePositionAndOrientation(car, physicsClientId=cid)
            p.resetBasePositionAndOrientation(
                car,
                [float(world.starts[i, 0]), float(world.starts[i, 1]), pos[2]],
                q,
                physicsClientId=cid,
            )
            p.resetBaseVelocity(car, [0, 0, 0], [0, 0, 0], physicsClientId=cid)
        out[b, 0] = s
        stopped = np.zeros(N_CARS, dtype=bool)
        for t in range(T):
            for i, car in enumerate(cars):
                speed = float(np.clip(commands[b, t, i, 0], 0.0, 1.0))
                steer = float(np.clip(commands[b, t, i, 1], -1.0, 1.0))
                for w in _WHEELS:
                    p.setJointMotorControl2(
                        car,
                        w,
                        p.VELOCITY_CONTROL,
                        targetVelocity=speed * c.wheel_omega,
                        force=c.wheel_force,
                        physicsClientId=cid,
                    )
                for j in _STEERING:
                    p.setJointMotorControl2(
                        car,
                        j,
                        p.POSITION_CONTROL,
                        targetPosition=steer * c.steer_max,
                        physicsClientId=cid,
                    )
            for _ in range(sub):
                p.stepSimulation(physicsClientId=cid)
            nxt = out[b, t].copy()
            for i, car in enumerate(cars):
                nxt[i, 4:6] = commands[b, t, i]
                if stopped[i]:
                    continue
                nxt[i, 0:4] = _read(p, cid, car)
                if world.stopped(nxt[i, 0:2]):
                    stopped[i] = True
                    nxt[i, 3] = 0.0
            out[b, t + 1] = nxt
    return out
