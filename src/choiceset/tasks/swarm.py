"""Swarm: three race cars through an obstacle course, the person steers one car at a time.

The paper's fourth simulation ("the human navigates an obstacle course with three race cars
(developed in Pybullet). All three cars move simultaneously, but we limit the user to only
control one car at a time").

**World.** Three of PyBullet's bundled race cars (``racecar/racecar.urdf``) start at
``(-1, -4), (0, -4), (1, -4)`` facing the goal, a disc of radius ``goal_radius`` at the origin.
The context is the course: ``n_obstacles`` cubes (half-side ``obstacle_half``) whose centres
are uniform in ``[-1.8, 1.8] x [-3.2, -0.9]`` (c = 2 n). A car that comes within
``car_radius`` of a cube has crashed and one inside the goal disc has parked; either stops
there for the rest of the episode. Time is simulation time: ``horizon`` commands of ``dt``
seconds each (default 32 x 0.25 s = 8 s).

**Dynamics** (``physics``): ``"twin"`` (default) is the kinematic bicycle model of
:mod:`._swarm_physics`, whose constants were measured on PyBullet's racecar, vectorised over
trajectories and cars; ``"bullet"`` steps the same commands in PyBullet itself (``p.DIRECT``,
60 Hz, one world rebuilt per trajectory), about 3 orders of magnitude slower. Whichever is
chosen *is* the task's dynamics (``model.rollout``), deterministic in its inputs; the measured
agreement of the two is in ``docs/tasks.md``.

**The person's interface** (``task.model``, m = 5): per step the person sends ``u_t =
(e_car, speed, steering)``, a one-hot choice of the car (3 numbers) and its command (speed in
``{0, 0.5, 1}``, steering in ``{-1, -0.5, 0, 0.5, 1}``); ``discrete_inputs`` holds the 45
combinations and a continuous ``u`` is snapped to the nearest. The chosen car takes the command,
the other two keep their last one (every car starts holding ``initial_command`` = half speed,
straight). So generic generators apply: a hold segment lowered inside the dominated box keeps
its car and stops it (speed 0, straight), timing slips move the demo's switches, and the causal
filter switches car or command later. The interface model's ``decisions`` / ``run_decisions``
(the discrete response counterfactuals' closed loop) give the robot's command search for the
car a demonstration steers at each step, so those rows keep the person's choice of car.

**The robot** (``task.model.robot``, m = 6): it commands all three cars at once, each
``(speed, steering)`` continuous within the same bounds. BIRL's random set and the planner
optima come from it (``choiceset.tasks.robot_model``).

**Features** (k = 3, each "higher is better", times ``feature_scale``), means over the cars
with ``D0`` each car's initial distance to the goal:

* ``goal`` = ``-mean_c |p_c(T)| / D0``: how close the cars end to the goal (0 = all there);
* ``clearance`` = ``mean_{c, t >= 1} min(1, gap_ct / clearance_unit)`` with ``gap`` the
  distance of the car's centre to the nearest cube surface minus ``car_radius`` (0 once
  crashed): higher is *farther* from the obstacles;
* ``progress`` = ``-mean_{c, t >= 1} |p_c(t)| / D0``: getting there sooner.

Hypotheses: reach the goal while avoiding the obstacles ``(1, 1, 1)`` (true), reach the goal
ignoring the obstacles ``(1, 0, 1)``, avoid the obstacles only ``(0, 1, 0)``.

**The simulated person** (:class:`SwarmHuman`): a competent short-horizon planner for the
reward it pursues, limited to one car at a time. Every ``reselect_every`` steps (1.5 s, from a
random phase) it re-selects the car to control by its own rule: the car closest to an obstacle
among those that have neither parked nor crashed. At every step it searches the 15 commands of
that car, each held for ``lookahead`` steps while the other cars keep theirs (all candidates of
all runs in one batched twin rollout), and sends the best under the hypothesis' weights on the
window's features; with probability ``slip`` it sends a random command instead. Xi_H is that
person for each hypothesis, ``draws_per_hypothesis`` runs each; demonstrators as for the other
tasks (``"boltzmann"`` or the paper's ``"intended"``).

**The robot's planner** (``robot.plan``): the same search for every car at every step, all three
at once (the features are sums over cars and the twin's cars do not interact, so the search
separates per car), or the interface's plan where that scores better (the robot can execute it
too). The interface's ``plan`` searches the 45 (car, command) pairs per step.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np

from .._errors import ConfigError, ShapeError
from .._validation import as_float_array, as_rng, check_finite_result
from . import _swarm_physics as phys
from ._human import HypothesisMajorHuman
from ._params import TaskParams, build_task, readonly
from ._registry import Task

__all__ = [
    "SWARM_COMMANDS",
    "SWARM_INPUTS",
    "SwarmHuman",
    "SwarmModel",
    "SwarmParams",
    "SwarmRobotModel",
    "make_gym_env",
    "make_swarm",
    "make_swarm_intended",
]

N_CARS = phys.N_CARS
#: The 15 commands (speed, steering) of one car, speed-major.
SWARM_COMMANDS = np.array([[s, w] for s in (0.0, 0.5, 1.0) for w in (-1.0, -0.5, 0.0, 0.5, 1.0)])
#: The interface's 45 inputs (one-hot car, speed, steering), car-major.
SWARM_INPUTS = np.array(
    [[*np.eye(N_CARS)[c], s, w] for c in range(N_CARS) for s, w in SWARM_COMMANDS]
)
_STARTS = np.array([[-1.0, -4.0, np.pi / 2], [0.0, -4.0, np.pi / 2], [1.0, -4.0, np.pi / 2]])
_OBSTACLE_BOX = ((-1.8, 1.8), (-3.2, -0.9))
_INITIAL_COMMAND = (0.5, 0.0)
HYPOTHESES = ((1.0, 1.0, 1.0), (1.0, 0.0, 1.0), (0.0, 1.0, 0.0))
HYPOTHESIS_NAMES = ("goal-and-avoid", "goal-only", "avoid-only")


@dataclass(frozen=True)
class SwarmParams(TaskParams):
    """Swarm configuration; every field has a documented default.

    Attributes:
        horizon: T, commands per episode. Default 32.
        dt: seconds of simulation time per command. Default 0.25.
        n_obstacles: cubes per course. Default 6.
        obstacle_half: half-side of a cube (m). Default 0.2.
        car_radius: a car crashes when its centre is this close to a cube (m). Default 0.25.
        goal_radius: radius of the goal disc at the origin (m). Default 0.5.
        clearance_unit: gap (m) at which the clearance feature saturates at 1. Default 0.5.
        feature_scale: common multiplier of the features. Default 15 (``docs/tasks.md``).
        reselect_every: the person re-selects the car every this many steps. Default 6.
        lookahead: steps a candidate command is held in the person's (and planners') search.
            Default 8.
        slip: probability that a decision of the person is a random command. Default 0.1.
        draws_per_hypothesis: runs per hypothesis in Xi_H. Default 8.
        true_index: the person's true hypothesis (0 = goal and avoid). Default 0.
        demonstrator: ``"boltzmann"`` or ``"intended"``.
        physics: ``"twin"`` (the NumPy kinematic twin) or ``"bullet"`` (PyBullet). Default twin.
        random_hold_max: longest hold (steps) of the random feasible commands. Default 8.
        twin_substeps: integration substeps of the twin per command. Default 5.
        physics_hz: PyBullet's fixed physics rate (Hz). Default 60.
    """

    _task: ClassVar[str] = "swarm"

    horizon: int = 32
    dt: float = 0.25
    n_obstacles: int = 6
    obstacle_half: float = 0.2
    car_radius: float = 0.25
    goal_radius: float = 0.5
    clearance_unit: float = 0.5
    feature_scale: float = 15.0
    reselect_every: int = 6
    lookahead: int = 8
    slip: float = 0.1
    draws_per_hypothesis: int = 8
    true_index: int = 0
    demonstrator: str = "boltzmann"
    physics: str = "twin"
    random_hold_max: int = 8
    twin_substeps: int = 5
    physics_hz: int = 60

    def __post_init__(self) -> None:
        def integer(name: str, lo: int, hi: int) -> None:
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int | np.integer) or not lo <= v <= hi:
                raise ConfigError(f"{name} must be an integer in [{lo}, {hi}], got {v!r}")
            object.__setattr__(self, name, int(v))

        integer("horizon", 2, 2000)
        integer("n_obstacles", 0, 100)
        integer("reselect_every", 1, 10_000)
        integer("lookahead", 1, 1000)
        integer("draws_per_hypothesis", 1, 10_000)
        integer("true_index", 0, len(HYPOTHESES) - 1)
        integer("random_hold_max", 1, 10_000)
        integer("twin_substeps", 1, 100)
        integer("physics_hz", 10, 10_000)
        for name in (
            "dt",
            "obstacle_half",
            "car_radius",
            "goal_radius",
            "clearance_unit",
            "feature_scale",
            "slip",
        ):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int | float) or not np.isfinite(v):
                raise ConfigError(f"{name} must be a finite number, got {v!r}")
            object.__setattr__(self, name, float(v))
            if name != "slip" and getattr(self, name) <= 0:
                raise ConfigError(f"{name} must be > 0, got {v!r}")
        if not 0 <= self.slip <= 1:
            raise ConfigError(f"slip must be in [0, 1], got {self.slip}")
        if self.demonstrator not in ("boltzmann", "intended"):
            raise ConfigError(
                f"demonstrator must be one of boltzmann, intended, got {self.demonstrator!r}"
            )
        if self.physics not in ("twin", "bullet"):
            raise ConfigError(f"physics must be one of twin, bullet, got {self.physics!r}")
        sub = self.dt * self.physics_hz
        if abs(sub - round(sub)) > 1e-9 or round(sub) < 1:
            raise ConfigError(f"dt * physics_hz must be a whole number of steps, got {sub}")


# -- shared by the interface and the robot ----------------------------------------------------


@dataclass(frozen=True, eq=False)
class _SwarmBase:
    """Geometry, features, the search and the drawing, shared by both models."""

    params: SwarmParams = field(default_factory=SwarmParams)
    horizon: int = field(init=False)
    state_dim: int = field(init=False, default=N_CARS * phys.CAR_DIM)
    context_dim: int = field(init=False)
    feature_names: tuple[str, ...] = field(init=False, default=("goal", "clearance", "progress"))
    hypotheses: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        if not isinstance(self.params, SwarmParams):
            raise ConfigError("params must be a SwarmParams")
        fix = object.__setattr__
        fix(self, "horizon", self.params.horizon)
        fix(self, "context_dim", 2 * self.params.n_obstacles)
        fix(self, "hypotheses", readonly(HYPOTHESES))
        if self.params.physics == "bullet":
            phys._pybullet()  # fail early, naming the extra

    # -- the course ------------------------------------------------------------------------------
    def obstacles(self, context: Any) -> np.ndarray:
        """``(n, 2)`` obstacle centres of a ``(2 n,)`` context."""
        ctx = as_float_array(context, "context", ndim=1)
        if ctx.shape != (self.context_dim,):
            raise ShapeError(
                f"swarm context is ({self.context_dim},) obstacle coordinates, got {ctx.shape}"
            )
        return ctx.reshape(-1, 2)

    def world(self, context: Any) -> phys.World:
        p = self.params
        return phys.World(
            starts=_STARTS,
            obstacles=self.obstacles(context),
            obstacle_half=p.obstacle_half,
            car_radius=p.car_radius,
            goal_radius=p.goal_radius,
            initial_command=_INITIAL_COMMAND,
            dt=p.dt,
            twin_substeps=p.twin_substeps,
            physics_hz=p.physics_hz,
        )

    @property
    def hypothesis_names(self) -> tuple[str, ...]:
        """One name per hypothesis (``HYPOTHESIS_NAMES``), for ``truth=``."""
        return HYPOTHESIS_NAMES

    def sample_contexts(self, n: int, rng: Any) -> np.ndarray:
        """``(n, 2 n_obstacles)`` courses: cube centres uniform in [-1.8, 1.8] x [-3.2, -0.9]."""
        if isinstance(n, bool) or not isinstance(n, int | np.integer) or n < 0:
            raise ConfigError(f"n must be an integer >= 0, got {n!r}")
        g = as_rng(rng)
        (x0, x1), (y0, y1) = _OBSTACLE_BOX
        k = self.params.n_obstacles
        xy = np.stack([g.uniform(x0, x1, (int(n), k)), g.uniform(y0, y1, (int(n), k))], axis=2)
        return xy.reshape(int(n), 2 * k)

    def _simulate(self, commands: np.ndarray, world: phys.World) -> np.ndarray:
        """``(B, T, 3, 2)`` held commands -> ``(B, T + 1, 18)`` states (the chosen physics)."""
        if self.params.physics == "bullet":
            x = phys.bullet_rollout(commands, world)
        else:
            x = phys.twin_rollout(commands, world)
        return x.reshape(x.shape[0], x.shape[1], -1)

    # -- features --------------------------------------------------------------------------------
    def _terms(
        self, xy: np.ndarray, world: phys.World, d0: np.ndarray | None = None
    ) -> tuple[np.ndarray, ...]:
        """Per-car feature terms of positions ``(..., W, n, 2)``: final distance, mean
        clearance and mean distance over the W steps, each ``(..., n)`` (unscaled); ``d0``
        the cars' initial distances (broadcast with ``(..., n)``; default the three starts)."""
        if d0 is None:
            d0 = np.hypot(world.starts[:, 0], world.starts[:, 1])
        else:
            d0 = d0[..., None, :]
        dist = np.hypot(xy[..., 0], xy[..., 1]) / d0
        gap = phys.obstacle_gap(xy, world.obstacles, world.obstacle_half) - world.car_radius
        clear = np.clip(gap / self.params.clearance_unit, 0.0, 1.0)
        return -dist[..., -1, :], clear.mean(axis=-2), -dist.mean(axis=-2)

    def features(self, states: Any, context: Any) -> np.ndarray:
        """``(B, T + 1, 18)`` states -> ``(B, 3)`` features (see the module docstring)."""
        x = as_float_array(states, "states")
        if x.ndim != 3 or x.shape[1:] != (self.horizon + 1, self.state_dim):
            raise ShapeError(
                f"states must have shape (B, {self.horizon + 1}, {self.state_dim}), got {x.shape}"
            )
        world = self.world(context)
        xy = x[:, 1:].reshape(x.shape[0], self.horizon, N_CARS, phys.CAR_DIM)[..., 0:2]
        goal, clear, prog = self._terms(xy, world)
        f = np.stack([goal.mean(-1), clear.mean(-1), prog.mean(-1)], axis=1)
        return check_finite_result(self.params.feature_scale * f, "swarm features")

    def linear_dynamics(self, context: Any) -> None:
        """Cars are not affine: ``None``."""
        self.obstacles(context)
        return None

    # -- the search shared by the person and the planners -----------------------------------------
    def window_scores(
        self,
        cars: np.ndarray,
        commands: np.ndarray,
        weights: np.ndarray,
        world: phys.World,
        d0: np.ndarray | None = None,
    ) -> np.ndarray:
        """Per-car scores of holding candidate commands for ``lookahead`` steps.

        Args:
            cars: ``(B, n, 6)`` current states of n cars (the three, or one per row).
            commands: ``(B, K, n, 2)`` candidate held commands.
            weights: ``(B, 3)`` reward weights per row.
            d0: ``(B, n)`` those cars' initial distances to the goal (default: the three).

        Returns:
            ``(B, K, n)`` each car's ``weights . terms`` over the window (twin, batched; the
            twin's cars do not interact, so each car's score depends on its own command only).
        """
        B, K = commands.shape[:2]
        s = np.repeat(cars[:, None], K, axis=1)
        s[..., 4:6] = commands
        L = self.params.lookahead
        xy = np.empty((B, K, L, cars.shape[1], 2))
        live = np.repeat(~world.stopped(cars[..., 0:2])[:, None], K, axis=1)
        for t in range(L):
            s, live = phys.twin_step_live(s, live, world)
            xy[:, :, t] = s[..., 0:2]
        goal, clear, prog = self._terms(xy, world, None if d0 is None else d0[:, None])
        w = weights[:, None, None, :]
        return w[..., 0] * goal + w[..., 1] * clear + w[..., 2] * prog

    # -- the picture ------------------------------------------------------------------------------
    def draw(self, ax: Any, context: Any, trajectories: dict[str, np.ndarray]) -> None:
        """Top-down view: cubes, the goal disc and the three cars' paths of every trajectory.

        ``trajectories``: kind -> ``(B, T + 1, 18)`` states (e.g. ``"demo"``, ``"noisy"``,
        ``"sparse"``, ``"consistent"``, ``"birl"``); the demonstration is drawn bold on top."""
        import matplotlib.patches as mpatches

        world = self.world(context)
        h = world.obstacle_half
        for ox, oy in world.obstacles:
            ax.add_patch(mpatches.Rectangle((ox - h, oy - h), 2 * h, 2 * h, color="0.35"))
        ax.add_patch(mpatches.Circle((0, 0), world.goal_radius, color="tab:green", alpha=0.25))
        colors = {
            "demo": "black",
            "noisy": "tab:orange",
            "sparse": "tab:blue",
            "consistent": "tab:purple",
            "birl": "tab:red",
            "optimum": "tab:green",
        }
        order = sorted(trajectories, key=lambda k: k == "demo")
        palette = iter(("tab:brown", "tab:pink", "tab:olive", "tab:cyan", "tab:gray"))
        for kind in order:
            x = np.asarray(trajectories[kind], dtype=np.float64)
            if x.ndim != 3 or x.shape[-1] != self.state_dim:
                raise ShapeError(f"trajectories[{kind!r}] must be (B, T + 1, {self.state_dim})")
            col = colors.get(kind) or next(palette, "0.5")
            demo = kind == "demo"
            for b in range(x.shape[0]):
                for c in range(N_CARS):
                    ax.plot(
                        x[b, :, 6 * c],
                        x[b, :, 6 * c + 1],
                        color=col,
                        lw=2.0 if demo else 0.8,
                        alpha=1.0 if demo else 0.5,
                        label=kind if (b == 0 and c == 0) else None,
                        zorder=3 if demo else 2,
                        ls="--" if kind == "optimum" else "-",
                    )
        ax.plot(world.starts[:, 0], world.starts[:, 1], "k^", ms=6)
        ax.set_aspect("equal")
        ax.set_xlim(-3.0, 3.0)
        ax.set_ylim(-4.6, 1.2)
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        ax.legend(loc="upper right", fontsize=7)


# -- the person's interface (one car at a time) -------------------------------------------------


def held_from_indices(idx: np.ndarray) -> np.ndarray:
    """``(B, T, 3, 2)`` commands every car holds, from ``(B, T)`` indices into
    :data:`SWARM_INPUTS`: the chosen car takes the command, the others keep their last one (all
    start with the initial command, half speed and straight)."""
    K = SWARM_COMMANDS.shape[0]
    car = idx // K
    cmd = SWARM_COMMANDS[idx % K]  # (B, T, 2)
    B, T = idx.shape
    steps = np.arange(T)
    out = np.empty((B, T, N_CARS, 2))
    for c in range(N_CARS):  # forward fill of each car's last command, vectorised over time
        last = np.maximum.accumulate(np.where(car == c, steps, -1), axis=1)  # (B, T)
        got = np.take_along_axis(cmd, np.maximum(last, 0)[..., None], axis=1)
        out[:, :, c] = np.where(last[..., None] >= 0, got, np.array(_INITIAL_COMMAND))
    return out


def _one_car_plans(base: _SwarmBase, W: np.ndarray, world: phys.World) -> np.ndarray:
    """``(H, T)`` indices into :data:`SWARM_INPUTS`: per step the best of the 45 (car, command)
    pairs, held for ``lookahead`` steps while the other cars keep theirs; one batch over the
    ``(H, 3)`` weights."""
    H, K = W.shape[0], SWARM_COMMANDS.shape[0]
    s = world.initial_state(H)
    cand = np.broadcast_to(SWARM_COMMANDS[None, :, None, :], (H, K, N_CARS, 2))
    rows = np.arange(H)
    out = np.empty((H, base.horizon), dtype=np.int64)
    for t in range(base.horizon):
        sc = base.window_scores(s, cand, W, world)  # (H, K, 3)
        hold = base.window_scores(s, s[:, None, :, 4:6], W, world)[:, 0]  # (H, 3)
        gain = np.swapaxes(sc - hold[:, None], 1, 2).reshape(H, -1)  # car-major
        i = np.argmax(gain, axis=1)  # first on ties
        out[:, t] = i
        s[rows, i // K, 4:6] = SWARM_COMMANDS[i % K]
        s = phys.twin_step(s, world)
    return out


def _all_car_plans(base: _SwarmBase, W: np.ndarray, world: phys.World) -> np.ndarray:
    """``(H, T, 3, 2)``: per step every car takes the best of its 15 commands (the search
    separates per car); one batch over the ``(H, 3)`` weights."""
    H, K = W.shape[0], SWARM_COMMANDS.shape[0]
    s = world.initial_state(H)
    cand = np.broadcast_to(SWARM_COMMANDS[None, :, None, :], (H, K, N_CARS, 2))
    out = np.empty((H, base.horizon, N_CARS, 2))
    for t in range(base.horizon):
        sc = base.window_scores(s, cand, W, world)  # (H, K, 3)
        best = SWARM_COMMANDS[np.argmax(sc, axis=1)]  # (H, 3, 2), first on ties
        out[:, t] = best
        s[:, :, 4:6] = best
        s = phys.twin_step(s, world)
    return out


def _cached(cache: dict[bytes, np.ndarray], key: bytes, make: Any) -> np.ndarray:
    if key not in cache:
        if len(cache) >= 64:
            cache.pop(next(iter(cache)))
        cache[key] = make()
    return cache[key]


@dataclass(frozen=True, eq=False)
class SwarmRobotModel(_SwarmBase):
    """What the robot can execute: all three cars commanded at once (m = 6)."""

    input_dim: int = field(init=False, default=2 * N_CARS)
    input_low: np.ndarray = field(init=False, repr=False)
    input_high: np.ndarray = field(init=False, repr=False)
    discrete_inputs: None = field(init=False, default=None)
    _plans: dict[bytes, np.ndarray] = field(default_factory=dict, init=False, repr=False)

    def __post_init__(self) -> None:
        super().__post_init__()
        object.__setattr__(self, "input_low", readonly([0.0, -1.0] * N_CARS))
        object.__setattr__(self, "input_high", readonly([1.0, 1.0] * N_CARS))

    def _check_inputs(self, inputs: Any) -> np.ndarray:
        u = as_float_array(inputs, "inputs")
        if u.ndim != 3 or u.shape[1:] != (self.horizon, self.input_dim):
            raise ShapeError(
                f"inputs must have shape (B, {self.horizon}, {self.input_dim}), got {u.shape}"
            )
        return np.clip(u, self.input_low, self.input_high)

    def rollout(self, inputs: Any, context: Any) -> np.ndarray:
        """``(B, T, 6)`` commands of the three cars -> ``(B, T + 1, 18)`` states."""
        u = self._check_inputs(inputs)
        cmd = u.reshape(u.shape[0], self.horizon, N_CARS, 2)
        return self._simulate(cmd, self.world(context))

    def plan(self, weights: Any, context: Any) -> np.ndarray:
        """``(T, 6)``: the better (under the weights) of two searches, each command held for
        ``lookahead`` steps: every car takes the best of its 15 commands at every step (the
        search separates per car), or the interface's one-car-per-step plan (which the robot
        can execute too). The plans of all hypotheses of a context are computed in one batch
        and kept (the last 64 contexts)."""
        w = as_float_array(weights, "weights", ndim=1)
        if w.shape != (3,):
            raise ShapeError(f"weights must have shape (3,), got {w.shape}")
        ctx = as_float_array(context, "context", ndim=1)
        hyp = np.flatnonzero(np.all(self.hypotheses == w, axis=1))
        if hyp.size == 0:
            return self.plan_batch(w[None], ctx)[0]
        plans = _cached(self._plans, ctx.tobytes(), lambda: self.plan_batch(self.hypotheses, ctx))
        return plans[int(hyp[0])].copy()

    def plan_batch(self, weights: Any, context: Any) -> np.ndarray:
        """``(H, T, 6)`` plans of ``(H, 3)`` weights, all in one batch (see :meth:`plan`)."""
        W = as_float_array(weights, "weights", ndim=2)
        if W.shape[1] != 3:
            raise ShapeError(f"weights must have shape (H, 3), got {W.shape}")
        world = self.world(context)
        H = W.shape[0]
        both = np.concatenate(
            [_all_car_plans(self, W, world), held_from_indices(_one_car_plans(self, W, world))]
        ).reshape(2 * H, self.horizon, -1)
        r = np.einsum(
            "bk,bk->b", self.features(self.rollout(both, context), context), np.tile(W, (2, 1))
        )
        pick = np.where(r[H:] > r[:H], np.arange(H) + H, np.arange(H))
        return both[pick]

    def random_inputs(self, n: int, context: Any, rng: Any) -> np.ndarray:
        """``(n, T, 6)``: every car holds uniform random commands for 1..``random_hold_max``
        steps at a time (independently per car)."""
        self.obstacles(context)
        if isinstance(n, bool) or not isinstance(n, int | np.integer) or n < 0:
            raise ConfigError(f"n must be an integer >= 0, got {n!r}")
        g = as_rng(rng)
        T = self.horizon
        out = np.empty((int(n), T, N_CARS, 2))
        for i in range(int(n)):
            for c in range(N_CARS):
                holds = g.integers(1, self.params.random_hold_max + 1, size=T)
                cmd = np.stack([g.uniform(0, 1, T), g.uniform(-1, 1, T)], axis=1)
                out[i, :, c] = np.repeat(cmd, holds, axis=0)[:T]
        return out.reshape(int(n), T, -1)


@dataclass(frozen=True, eq=False)
class SwarmModel(_SwarmBase):
    """The person's interface (a :class:`~choiceset.tasks.TaskModel`): one car per step."""

    input_dim: int = field(init=False, default=N_CARS + 2)
    input_low: np.ndarray = field(init=False, repr=False)
    input_high: np.ndarray = field(init=False, repr=False)
    discrete_inputs: np.ndarray = field(init=False, repr=False)
    robot: SwarmRobotModel = field(init=False, repr=False)
    _plans: dict[bytes, np.ndarray] = field(default_factory=dict, init=False, repr=False)

    def __post_init__(self) -> None:
        super().__post_init__()
        fix = object.__setattr__
        fix(self, "input_low", readonly([0.0] * N_CARS + [0.0, -1.0]))
        fix(self, "input_high", readonly([1.0] * N_CARS + [1.0, 1.0]))
        fix(self, "discrete_inputs", readonly(SWARM_INPUTS))
        fix(self, "robot", SwarmRobotModel(self.params))

    def snap(self, inputs: Any) -> np.ndarray:
        """``(..., T)`` indices into :data:`SWARM_INPUTS` of ``(..., T, 5)`` inputs (nearest)."""
        u = as_float_array(inputs, "inputs")
        if u.shape[-1] != self.input_dim:
            raise ShapeError(f"swarm inputs have {self.input_dim} columns, got shape {u.shape}")
        u = np.clip(u, self.input_low, self.input_high)
        return np.argmin(np.sum((u[..., None, :] - SWARM_INPUTS) ** 2, axis=-1), axis=-1)

    def held_commands(self, inputs: Any) -> np.ndarray:
        """``(B, T, 3, 2)``: what every car holds at each step (:func:`held_from_indices` of
        the snapped inputs)."""
        u = as_float_array(inputs, "inputs")
        if u.ndim != 3 or u.shape[1:] != (self.horizon, self.input_dim):
            raise ShapeError(
                f"inputs must have shape (B, {self.horizon}, {self.input_dim}), got {u.shape}"
            )
        return held_from_indices(self.snap(u))

    def rollout(self, inputs: Any, context: Any) -> np.ndarray:
        """``(B, T, 5)`` interface inputs -> ``(B, T + 1, 18)`` states."""
        return self._simulate(self.held_commands(inputs), self.world(context))

    def plan(self, weights: Any, context: Any) -> np.ndarray:
        """``(T, 5)``: at every step the best of the 45 (car, command) pairs, held for
        ``lookahead`` steps while the other cars keep theirs (all hypotheses of a context in
        one batch, kept for the last 64 contexts)."""
        w = as_float_array(weights, "weights", ndim=1)
        if w.shape != (3,):
            raise ShapeError(f"weights must have shape (3,), got {w.shape}")
        ctx = as_float_array(context, "context", ndim=1)
        hyp = np.flatnonzero(np.all(self.hypotheses == w, axis=1))
        if hyp.size == 0:
            return SWARM_INPUTS[_one_car_plans(self, w[None], self.world(ctx))[0]]
        idx = _cached(
            self._plans,
            ctx.tobytes(),
            lambda: _one_car_plans(self, self.hypotheses, self.world(ctx)),
        )
        return SWARM_INPUTS[idx[int(hyp[0])]]

    def _commands_for(
        self, cars: np.ndarray, which: np.ndarray, W: np.ndarray, world: phys.World
    ) -> np.ndarray:
        """``(B,)`` indices into :data:`SWARM_INPUTS`: for each row of ``(B, 3, 6)`` car
        states, the best command (held for ``lookahead`` steps) under ``(B, 3)`` weights for
        the car ``which`` ``(B,)``."""
        B, K = W.shape[0], SWARM_COMMANDS.shape[0]
        cand = np.broadcast_to(SWARM_COMMANDS[None, :, None, :], (B, K, 1, 2))
        d0 = np.hypot(world.starts[:, 0], world.starts[:, 1])
        sel = cars[np.arange(B), which][:, None]  # (B, 1, 6)
        sc = self.window_scores(sel, cand, W, world, d0[which][:, None])[:, :, 0]  # (B, K)
        return which * K + np.argmax(sc, axis=1)

    def decisions(
        self, weights: Any, context: Any, states: Any, steps: Any, inputs: Any = None
    ) -> np.ndarray:
        """``(H, N, 5)`` the robot's decision for each of ``(H, 3)`` weights at ``(N, 18)``
        states: for the car the demonstrated ``inputs`` ``(N, 5)`` steer at those steps (the
        interface lets the person steer one car; which one is theirs to choose), the best
        command held for ``lookahead`` steps (twin dynamics); without ``inputs``, the best
        (car, command) pair of :meth:`plan`'s search."""
        W = as_float_array(weights, "weights", ndim=2)
        x = as_float_array(states, "states", ndim=2)
        if W.shape[1] != 3 or x.shape[1] != N_CARS * 6:
            raise ShapeError(f"weights (H, 3) and states (N, 18), got {W.shape}, {x.shape}")
        world = self.world(context)
        H, N = W.shape[0], x.shape[0]
        cars = np.tile(x.reshape(N, N_CARS, 6), (H, 1, 1))
        Wb = np.repeat(W, N, axis=0)
        if inputs is None:
            K = SWARM_COMMANDS.shape[0]
            cand = np.broadcast_to(SWARM_COMMANDS[None, :, None, :], (H * N, K, N_CARS, 2))
            sc = self.window_scores(cars, cand, Wb, world)
            hold = self.window_scores(cars, cars[:, None, :, 4:6], Wb, world)[:, 0]
            idx = np.argmax(np.swapaxes(sc - hold[:, None], 1, 2).reshape(H * N, -1), axis=1)
        else:
            which = np.tile(self.snap(inputs) // SWARM_COMMANDS.shape[0], H)
            idx = self._commands_for(cars, which, Wb, world)
        return SWARM_INPUTS[idx].reshape(H, N, self.input_dim)

    def run_decisions(
        self, weights: Any, context: Any, due: Any, sent: Any, inputs: Any = None
    ) -> np.ndarray:
        """``(H, T, 5)`` closed-loop runs (twin dynamics) of :meth:`decisions` for each of
        ``(H, 3)`` weights on the car schedule of the demonstrated ``inputs`` ``(T, 5)``,
        re-deciding only at the ``(T,)`` steps ``due`` and holding in between, with the input
        ``sent[t]`` (``(T, 5)``, NaN where none) sent instead at those steps."""
        W = as_float_array(weights, "weights", ndim=2)
        T, K = self.horizon, SWARM_COMMANDS.shape[0]
        d = np.asarray(due, dtype=bool).reshape(T)
        s_in = np.asarray(sent, dtype=np.float64)
        if s_in.shape != (T, self.input_dim) or inputs is None:
            raise ShapeError(f"sent must be ({T}, 5) and inputs given, got {s_in.shape}")
        forced = np.where(np.isnan(s_in[:, 0]), -1, self.snap(np.nan_to_num(s_in)))
        car = self.snap(inputs) // K
        world = self.world(context)
        H = W.shape[0]
        rows = np.arange(H)
        s = world.initial_state(H)
        out = np.zeros((H, T), dtype=np.int64)
        i = np.zeros(H, dtype=np.int64)
        for t in range(T):
            if t == 0 or d[t]:
                if forced[t] >= 0:
                    i = np.full(H, forced[t])
                else:
                    i = self._commands_for(s, np.full(H, car[t]), W, world)
            out[:, t] = i
            s[rows, i // K, 4:6] = SWARM_COMMANDS[i % K]
            s = phys.twin_step(s, world)
        return SWARM_INPUTS[out]

    def random_inputs(self, n: int, context: Any, rng: Any) -> np.ndarray:
        """``(n, T, 5)``: random interface inputs held for 1..``random_hold_max`` steps."""
        self.obstacles(context)
        if isinstance(n, bool) or not isinstance(n, int | np.integer) or n < 0:
            raise ConfigError(f"n must be an integer >= 0, got {n!r}")
        g = as_rng(rng)
        T = self.horizon
        out = np.empty((int(n), T), dtype=np.int64)
        for i in range(int(n)):
            holds = g.integers(1, self.params.random_hold_max + 1, size=T)
            out[i] = np.repeat(g.integers(0, SWARM_INPUTS.shape[0], size=T), holds)[:T]
        return SWARM_INPUTS[out]


# -- the simulated person ---------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class SwarmHuman(HypothesisMajorHuman):
    """The one-car-at-a-time planner (a :class:`~choiceset.tasks.SimulatedHuman`)."""

    model: SwarmModel
    true_weights: np.ndarray

    @property
    def params(self) -> SwarmParams:
        return self.model.params

    @property
    def true_index(self) -> int:
        return self.params.true_index

    def trajectories(self, context: Any, hypothesis: Any, rng: Any) -> np.ndarray:
        """``(B, T, 5)`` limited runs for hypothesis indices ``(B,)``, all runs in one batch."""
        g = as_rng(rng)
        h = np.asarray(hypothesis, dtype=np.int64).reshape(-1)
        p, model = self.params, self.model
        world = model.world(context)
        B, T, K = h.size, p.horizon, SWARM_COMMANDS.shape[0]
        w = np.asarray(model.hypotheses)[h]  # (B, 3)
        phase = g.integers(0, p.reselect_every, size=B)
        slips = g.random((B, T)) < p.slip
        random_cmd = g.integers(0, K, size=(B, T))
        s = world.initial_state(B)
        car = np.zeros(B, dtype=np.int64)
        out = np.empty((B, T), dtype=np.int64)
        cand = np.broadcast_to(SWARM_COMMANDS[None, :, None, :], (B, K, 1, 2))
        d0 = np.hypot(world.starts[:, 0], world.starts[:, 1])
        rows = np.arange(B)
        for t in range(T):
            pick = (t + phase) % p.reselect_every == 0
            if t == 0 or pick.any():
                gap = phys.obstacle_gap(s[..., 0:2], world.obstacles, world.obstacle_half)
                gap = np.where(world.stopped(s[..., 0:2]), np.inf, gap)  # (B, 3)
                new = np.where(np.isfinite(gap).any(axis=1), np.argmin(gap, axis=1), car)
                car = np.where(pick | (t == 0), new, car)
            sel = s[rows, car][:, None]  # (B, 1, 6): only the chosen car's command varies
            sc = model.window_scores(sel, cand, w, world, d0[car][:, None])[:, :, 0]  # (B, K)
            k = np.where(slips[:, t], random_cmd[:, t], np.argmax(sc, axis=1))
            out[:, t] = car * K + k
            s[rows, car, 4:6] = SWARM_COMMANDS[k]
            s = phys.twin_step(s, world)
        return SWARM_INPUTS[out]


def make_swarm(**params: Any) -> Task:
    """Make the Swarm task; keyword arguments override :class:`SwarmParams` defaults."""
    return build_task("swarm-v0", SwarmParams, SwarmModel, SwarmHuman, params)


def make_swarm_intended(**params: Any) -> Task:
    """Swarm with the paper's demonstrator: always the true hypothesis' (limited) planner."""
    return build_task(
        "swarm-intended-v0",
        SwarmParams,
        SwarmModel,
        SwarmHuman,
        {"demonstrator": "intended", **params},
    )


def make_gym_env(task: Task | None = None, hypothesis: int | None = None) -> Any:
    """The Swarm task as a Gymnasium environment over the person's interface.

    Actions ``Discrete(45)`` (rows of :data:`SWARM_INPUTS`: car-major, then the 15 commands),
    observations the ``(18,)`` state, and the reward ``theta_h . Phi(xi)`` of the whole
    episode, given at its last step (``horizon`` steps, truncated), for hypothesis ``h``
    (default the true one); 0 before. ``reset`` draws the course from the environment's own
    generator (``reset(seed=...)`` seeds it). The state after step t is the model's rollout of
    the inputs so far (the dynamics are causal), so the env is exactly the task's dynamics,
    twin or PyBullet. Needs the ``gym`` extra.
    """
    try:
        import gymnasium

        gym: Any = gymnasium
    except ImportError:
        from ._registry import MissingExtraError

        raise MissingExtraError(
            "the Swarm Gymnasium env needs Gymnasium: pip install 'choiceset[gym]'"
        ) from None
    tk = task if task is not None else make_swarm()
    if not isinstance(tk.model, SwarmModel):
        raise ConfigError("make_gym_env needs a Swarm task")
    h = tk.true_index if hypothesis is None else int(hypothesis)
    if not 0 <= h < tk.model.hypotheses.shape[0]:
        raise ConfigError(f"hypothesis must be in [0, {tk.model.hypotheses.shape[0]}), got {h}")
    model: SwarmModel = tk.model
    weights = np.asarray(model.hypotheses[h])

    class SwarmEnv(gym.Env):
        metadata: ClassVar[dict[str, Any]] = {"render_modes": []}

        def __init__(self) -> None:
            self.observation_space = gym.spaces.Box(-np.inf, np.inf, (model.state_dim,), np.float64)
            self.action_space = gym.spaces.Discrete(SWARM_INPUTS.shape[0])
            self._ctx = np.zeros(model.context_dim)
            self._acts: list[int] = []

        def _states(self) -> np.ndarray:
            u = np.zeros((1, model.horizon, model.input_dim))
            u[0, :] = SWARM_INPUTS[0]
            if self._acts:
                u[0, : len(self._acts)] = SWARM_INPUTS[np.asarray(self._acts)]
            return model.rollout(u, self._ctx)

        def reset(self, *, seed: int | None = None, options: dict | None = None) -> Any:
            super().reset(seed=seed)
            self._ctx = model.sample_contexts(1, self.np_random)[0]
            self._acts = []
            x0 = model.world(self._ctx).initial_state(1).reshape(-1)
            return x0, {"context": self._ctx.copy()}

        def step(self, action: Any) -> Any:
            a = int(action)
            if not 0 <= a < SWARM_INPUTS.shape[0]:
                raise ConfigError(f"action must be in [0, {SWARM_INPUTS.shape[0]}), got {a}")
            self._acts.append(a)
            x = self._states()
            t = len(self._acts)
            end = t >= model.horizon
            reward = float(model.features(x, self._ctx)[0] @ weights) if end else 0.0
            return x[0, t].copy(), reward, False, end, {}

    return SwarmEnv()
