"""The three scenes of the user study: joystick mappings, contexts and features (private).

A scene says, for the person's joystick (the *interface*) and for the robot's own controller
(the *capability*), which end-effector twist an input asks for; the shared engine
(:mod:`._model`) turns that twist into joint motion through the damped pseudo-inverse. A scene
also draws the episode contexts and computes the features (k = 3, higher is better) from the
states ``[q (7), tool position (3), tool z axis (3)]``.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from ..._errors import ShapeError

#: State layout: joint angles, tool position, tool z axis (unit vector).
Q, P, Z = slice(0, 7), slice(7, 10), slice(10, 13)
STATE_DIM = 13


def _smooth_norm(v: np.ndarray, eps: float = 1e-3) -> np.ndarray:
    """``sqrt(|v|^2 + eps^2) - eps``: a distance with a finite gradient at 0."""
    return np.sqrt(np.sum(v * v, axis=-1) + eps * eps) - eps


@dataclass(frozen=True)
class Scene:
    """What distinguishes one arm task. Subclasses set the class attributes and methods.

    Attributes (class level):
        name: ``"constraint"``, ``"precision"`` or ``"coupling"``.
        feature_names: the k = 3 feature names.
        hypothesis_axis: the feature whose weight the hypotheses vary.
        hypothesis_values: that weight in each hypothesis (the other two fixed at ``base``).
        base: the unnormalised weights of the true reward.
        start: the tool's start position (m, base frame); the tool points straight down.
        joystick: ``(2, 3)`` the world direction each joystick axis moves the tool along.
        speed: the tool's speed at full joystick deflection (m/s).
        robot_input_dim: inputs of the robot's own controller.
    """

    name: ClassVar[str] = ""
    feature_names: ClassVar[tuple[str, str, str]] = ("", "", "")
    hypothesis_axis: ClassVar[int] = 1
    hypothesis_values: ClassVar[tuple[float, ...]] = ()
    base: ClassVar[tuple[float, float, float]] = (1.0, 1.0, 0.2)
    start: ClassVar[tuple[float, float, float]] = (0.45, -0.2, 0.4)
    joystick: ClassVar[tuple[tuple[float, ...], ...]] = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0))
    speed: ClassVar[float] = 0.35
    robot_input_dim: ClassVar[int] = 2
    robot_bound: ClassVar[float] = 1.0
    #: where :meth:`draw` puts its legend (clear of the scene's objects).
    legend_loc: ClassVar[str] = "best"
    #: default feature scale (nats per feature unit at beta = 1), see ArmParams.
    feature_scale: ClassVar[float] = 10.0
    #: unit of the effort feature: the straight start-to-goal path's energy is ``1 / T``.
    effort_unit: ClassVar[float] = 0.25

    @functools.cached_property
    def _start(self) -> np.ndarray:
        return np.asarray(self.start, dtype=np.float64)

    @functools.cached_property
    def _axes(self) -> np.ndarray:
        """``(2, 3)`` tool velocity at full deflection of each joystick axis."""
        return self.speed * np.asarray(self.joystick, dtype=np.float64)

    @functools.cached_property
    def _free(self) -> np.ndarray:
        """``(3,)`` 1 on the world axes the joystick does not drive."""
        return 1.0 - np.abs(np.asarray(self.joystick, dtype=np.float64)).sum(axis=0)

    def hypotheses(self) -> np.ndarray:
        """``(H, 3)`` unit-norm weights: ``base`` with ``hypothesis_axis`` set to each value."""
        h = np.tile(np.asarray(self.base, dtype=np.float64), (len(self.hypothesis_values), 1))
        h[:, self.hypothesis_axis] = self.hypothesis_values
        return h / np.linalg.norm(h, axis=1, keepdims=True)

    def true_index(self) -> int:
        return self.hypothesis_values.index(self.base[self.hypothesis_axis])

    # ---- contexts
    def context_dim(self, horizon: int) -> int:
        raise NotImplementedError

    def sample_contexts(self, n: int, rng: np.random.Generator, params: Any) -> np.ndarray:
        raise NotImplementedError

    def check_context(self, ctx: np.ndarray, horizon: int) -> None:
        if ctx.shape != (self.context_dim(horizon),):
            raise ShapeError(
                f"the {self.name} context has shape ({self.context_dim(horizon)},), got {ctx.shape}"
            )

    def noise_free(self, ctx: np.ndarray) -> np.ndarray:
        """The context without injected motion noise (what the person plans with)."""
        return ctx

    # ---- commands: (B, m) inputs -> linear velocity (B, 3), commanded angular velocity (B, 3)
    def hold(self, p: np.ndarray, t: int, horizon: int, dt: float) -> np.ndarray:
        """``(B, 3)`` velocity that holds the axes the joystick does not drive."""
        return self._free * (self._start - p) * (0.5 / dt)

    def interface_command(
        self, u: np.ndarray, p: np.ndarray, ctx: np.ndarray, t: int, horizon: int, dt: float
    ) -> tuple[np.ndarray, np.ndarray]:
        v = u @ self._axes + self.hold(p, t, horizon, dt)
        return v, np.zeros_like(v)

    def robot_command(
        self, u: np.ndarray, p: np.ndarray, ctx: np.ndarray, t: int, horizon: int, dt: float
    ) -> tuple[np.ndarray, np.ndarray]:
        v = u[:, :2] @ self._axes + self.hold(p, t, horizon, dt)
        return v, np.zeros_like(v)

    def embed(self, u: np.ndarray, ctx: np.ndarray) -> np.ndarray:
        """Robot inputs ``(..., T, m_r)`` that reproduce interface inputs ``(..., T, 2)``."""
        out = np.zeros((*u.shape[:-1], self.robot_input_dim))
        out[..., :2] = u
        return out

    # ---- features
    def features(self, x: np.ndarray, ctx: np.ndarray, horizon: int, dt: float) -> np.ndarray:
        raise NotImplementedError

    def effort(self, x: np.ndarray) -> np.ndarray:
        """Minus the tool path's energy ``sum_t |dp_t|^2`` in units of ``effort_unit^2 / T``."""
        d = np.diff(x[..., P], axis=-2)
        t_len = x.shape[-2] - 1
        return -np.sum(d * d, axis=(-2, -1)) * t_len / self.effort_unit**2

    def goal_of(self, ctx: np.ndarray) -> np.ndarray:
        """``(3,)`` where the tool should end (for drawing and the person's aim)."""
        raise NotImplementedError

    def draw(self, ax: Any, ctx: np.ndarray, trajectories: dict[str, np.ndarray]) -> None:
        """Top-down (x, y) view of the tool paths with the scene."""
        self._scene(ax, ctx)
        for i, (kind, x) in enumerate(trajectories.items()):
            x = np.asarray(x)
            for j, traj in enumerate(x[:, :, P]):
                ax.plot(
                    traj[:, 0],
                    traj[:, 1],
                    color=f"C{i}",
                    alpha=0.6,
                    lw=1,
                    label=kind if j == 0 else None,
                )
        s = self.start
        ax.plot([s[0]], [s[1]], "k^", ms=6)
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        ax.set_aspect("equal", adjustable="datalim")
        ax.legend(fontsize=7, loc=self.legend_loc)

    def _scene(self, ax: Any, ctx: np.ndarray) -> None:
        g = self.goal_of(ctx)
        ax.plot([g[0]], [g[1]], "k*", ms=10)


@dataclass(frozen=True)
class Constraint(Scene):
    """Drop trash in a bin standing right behind a post.

    Context ``(bin_x, bin_y, post_x, post_y)``: the bin is uniform in a 10 x 10 cm square around
    (0.55, 0.3); the post stands ``post_offset`` = 12 cm in front of it, toward the start, its
    bearing jittered by up to 0.3 rad. The gripper holds the trash ``trash_length`` = 25 cm out
    along its z axis (pointing down at the start). Interface: the joystick moves the tool in the
    horizontal plane (x, y); height and orientation are held (position-only control). Robot:
    also tilts the tool about the world x and y axes (inputs 3, 4, at up to 1 rad/s), so it can
    swing the trash beside the post into the bin while its hand stays clear.

    Features:
        drop: minus the squared horizontal distance from the trash tip to the bin centre at
            the last step, in units of (10 cm)^2.
        clearance: minus the mean over the T + 1 steps of ``exp(-d^2 / (2 r^2))`` with ``d`` the
            hand's horizontal distance to the post and r = 8 cm (0: far from the post,
            -1: touching it).
        effort: minus the tool path energy (see :meth:`Scene.effort`).

    True reward (1, 1, 0.2), normalised: drop it in the bin, keep the hand away from the
    post, do not wander. Hypotheses vary the clearance weight over (0, 0.5, 1, 2).
    """

    name: ClassVar[str] = "constraint"
    legend_loc: ClassVar[str] = "lower right"
    feature_scale: ClassVar[float] = 330.0
    feature_names: ClassVar[tuple[str, str, str]] = ("drop", "clearance", "effort")
    hypothesis_axis: ClassVar[int] = 1
    hypothesis_values: ClassVar[tuple[float, ...]] = (0.0, 0.5, 1.0, 2.0)
    base: ClassVar[tuple[float, float, float]] = (1.0, 1.0, 0.2)
    start: ClassVar[tuple[float, float, float]] = (0.45, -0.2, 0.4)
    robot_input_dim: ClassVar[int] = 4
    effort_unit: ClassVar[float] = 0.5
    trash_length: ClassVar[float] = 0.25
    post_radius: ClassVar[float] = 0.08
    post_offset: ClassVar[float] = 0.12
    tilt_speed: ClassVar[float] = 1.0

    def context_dim(self, horizon: int) -> int:
        return 4

    def sample_contexts(self, n: int, rng: np.random.Generator, params: Any) -> np.ndarray:
        b = np.array([0.55, 0.3]) + rng.uniform(-0.05, 0.05, size=(n, 2))
        to_start = np.asarray(self.start[:2]) - b
        ang = np.arctan2(to_start[:, 1], to_start[:, 0]) + rng.uniform(-0.3, 0.3, size=n)
        post = b + self.post_offset * np.stack([np.cos(ang), np.sin(ang)], axis=-1)
        return np.concatenate([b, post], axis=-1)

    def robot_command(
        self, u: np.ndarray, p: np.ndarray, ctx: np.ndarray, t: int, horizon: int, dt: float
    ) -> tuple[np.ndarray, np.ndarray]:
        v, w = super().robot_command(u, p, ctx, t, horizon, dt)
        w = np.zeros_like(v)
        w[:, :2] = self.tilt_speed * u[:, 2:4]
        return v, w

    def goal_of(self, ctx: np.ndarray) -> np.ndarray:
        return np.array([ctx[0], ctx[1], 0.0])

    def features(self, x: np.ndarray, ctx: np.ndarray, horizon: int, dt: float) -> np.ndarray:
        tip = x[..., -1, P] + self.trash_length * x[..., -1, Z]
        drop = -np.sum((tip[..., :2] - ctx[:2]) ** 2, axis=-1) / 0.1**2
        d2 = np.sum((x[..., P][..., :2] - ctx[2:4]) ** 2, axis=-1)
        clearance = -np.mean(np.exp(-d2 / (2 * self.post_radius**2)), axis=-1)
        return np.stack([drop, clearance, self.effort(x)], axis=-1)

    def _scene(self, ax: Any, ctx: np.ndarray) -> None:
        import matplotlib.patches as mpatches

        ax.add_patch(mpatches.Circle((ctx[2], ctx[3]), 0.03, color="0.3"))
        ax.add_patch(mpatches.Circle((ctx[2], ctx[3]), self.post_radius, color="0.3", alpha=0.15))
        ax.add_patch(
            mpatches.Rectangle((ctx[0] - 0.04, ctx[1] - 0.04), 0.08, 0.08, fill=False, color="g")
        )


@dataclass(frozen=True)
class Precision(Scene):
    """Stack a marker on a tower while noise is injected into the robot's motion.

    Context ``(stack_x, stack_y, n_0x, n_0y, ..., n_{T-1}x, n_{T-1}y)``: the tower is uniform
    in a 10 x 10 cm square around (0.5, 0.1); ``n_t`` is the motion noise the teleoperation
    stack injects at step t, in joystick units (independent normal, standard deviation
    ``motion_noise`` = 0.25, clipped to +-0.5), recorded by the robot since it injects it.
    Interface: the joystick moves the tool in the horizontal plane at up to 0.35 m/s plus
    the injected noise; the marker is lowered automatically from 40 cm to the tower's top
    (20 cm) over the T steps. Robot: the same mapping without the noise (its own controller is
    exact; inputs up to 1.5 so that it can reproduce any noisy interface motion).

    Features:
        placement: minus the squared horizontal distance of the marker to the tower's axis at
            the last step, in units of (5 cm)^2.
        gentle: minus the mean horizontal speed over the last 5 steps (the final descent),
            in units of the top speed.
        effort: minus the tool path energy.

    True reward (2, 0.5, 0.2), normalised: above all put the marker exactly on the tower,
    come down gently, do not wander. Hypotheses vary the placement weight over
    (0.25, 0.5, 1, 2).
    """

    name: ClassVar[str] = "precision"
    feature_scale: ClassVar[float] = 50.0
    feature_names: ClassVar[tuple[str, str, str]] = ("placement", "gentle", "effort")
    hypothesis_axis: ClassVar[int] = 0
    hypothesis_values: ClassVar[tuple[float, ...]] = (0.25, 0.5, 1.0, 2.0)
    base: ClassVar[tuple[float, float, float]] = (2.0, 0.5, 0.2)
    start: ClassVar[tuple[float, float, float]] = (0.45, -0.15, 0.4)
    robot_input_dim: ClassVar[int] = 2
    robot_bound: ClassVar[float] = 1.5
    effort_unit: ClassVar[float] = 0.35
    place_height: ClassVar[float] = 0.2
    noise_clip: ClassVar[float] = 0.5
    descent_steps: ClassVar[int] = 5

    def context_dim(self, horizon: int) -> int:
        return 2 + 2 * horizon

    def sample_contexts(self, n: int, rng: np.random.Generator, params: Any) -> np.ndarray:
        t_len = int(params.horizon)
        stack = np.array([0.5, 0.1]) + rng.uniform(-0.05, 0.05, size=(n, 2))
        noise = params.motion_noise * rng.standard_normal((n, 2 * t_len))
        return np.concatenate([stack, np.clip(noise, -self.noise_clip, self.noise_clip)], -1)

    def noise_free(self, ctx: np.ndarray) -> np.ndarray:
        out = np.array(ctx, dtype=np.float64)
        out[2:] = 0.0
        return out

    def hold(self, p: np.ndarray, t: int, horizon: int, dt: float) -> np.ndarray:
        s = self._start
        z_next = s[2] + (self.place_height - s[2]) * (t + 1) / horizon
        v = np.zeros_like(p)
        v[:, 2] = (z_next - p[:, 2]) / dt
        return v

    def interface_command(
        self, u: np.ndarray, p: np.ndarray, ctx: np.ndarray, t: int, horizon: int, dt: float
    ) -> tuple[np.ndarray, np.ndarray]:
        noisy = u + ctx[2 + 2 * t : 4 + 2 * t]
        return super().interface_command(noisy, p, ctx, t, horizon, dt)

    def embed(self, u: np.ndarray, ctx: np.ndarray) -> np.ndarray:
        t_len = u.shape[-2]
        return np.clip(u + ctx[2:].reshape(t_len, 2), -self.robot_bound, self.robot_bound)

    def goal_of(self, ctx: np.ndarray) -> np.ndarray:
        return np.array([ctx[0], ctx[1], self.place_height])

    def features(self, x: np.ndarray, ctx: np.ndarray, horizon: int, dt: float) -> np.ndarray:
        p = x[..., P]
        placement = -np.sum((p[..., -1, :2] - ctx[:2]) ** 2, axis=-1) / 0.05**2
        step = _smooth_norm(np.diff(p[..., -self.descent_steps - 1 :, :2], axis=-2))
        gentle = -np.mean(step, axis=-1) / (self.speed * dt)
        return np.stack([placement, gentle, self.effort(x)], axis=-1)

    def _scene(self, ax: Any, ctx: np.ndarray) -> None:
        import matplotlib.patches as mpatches

        ax.add_patch(mpatches.Circle((ctx[0], ctx[1]), 0.02, color="0.3", alpha=0.5))
        ax.plot([ctx[0]], [ctx[1]], "k+", ms=10)


@dataclass(frozen=True)
class Coupling(Scene):
    """Carry a cup of coffee upright across the table.

    Context ``(goal_y, goal_z)``: where to put the cup, uniform in [0.2, 0.3] x [0.25, 0.35] m
    (x stays 0.45). The cup is held with its axis along minus the tool's z axis (upright at the
    start). Interface: joystick axis 1 moves the cup across the table (y), axis 2 up and down
    (z), at up to 0.35 m/s; the mapping couples translation to rotation: moving across at
    ``v_y`` also rolls the tool about the world x axis at ``-coupling_gain * v_y`` (default
    1.2 rad/m, so crossing 50 cm tilts the cup by about 34 degrees). Robot: the same two axes
    uncoupled plus a third input, the roll rate about x (up to 1 rad/s).

    Features:
        goal: minus the squared distance of the cup to the goal at the last step, in units of
            (10 cm)^2.
        upright: minus the mean over the T + 1 steps of ``(1 - cos tilt) / (1 - cos 30 deg)``
            (0: upright throughout; -1: tilted 30 degrees throughout).
        effort: minus the tool path energy.

    True reward (1, 1, 0.2), normalised: get the coffee there, keep it upright, do not wander.
    Hypotheses vary the upright weight over (0, 0.5, 1, 2).
    """

    name: ClassVar[str] = "coupling"
    feature_scale: ClassVar[float] = 500.0
    feature_names: ClassVar[tuple[str, str, str]] = ("goal", "upright", "effort")
    hypothesis_axis: ClassVar[int] = 1
    hypothesis_values: ClassVar[tuple[float, ...]] = (0.0, 0.5, 1.0, 2.0)
    base: ClassVar[tuple[float, float, float]] = (1.0, 1.0, 0.2)
    start: ClassVar[tuple[float, float, float]] = (0.45, -0.25, 0.3)
    joystick: ClassVar[tuple[tuple[float, ...], ...]] = ((0.0, 1.0, 0.0), (0.0, 0.0, 1.0))
    robot_input_dim: ClassVar[int] = 3
    effort_unit: ClassVar[float] = 0.5
    roll_speed: ClassVar[float] = 1.0

    def context_dim(self, horizon: int) -> int:
        return 2

    def sample_contexts(self, n: int, rng: np.random.Generator, params: Any) -> np.ndarray:
        return np.stack([rng.uniform(0.2, 0.3, n), rng.uniform(0.25, 0.35, n)], axis=-1)

    def interface_command(
        self, u: np.ndarray, p: np.ndarray, ctx: np.ndarray, t: int, horizon: int, dt: float
    ) -> tuple[np.ndarray, np.ndarray]:
        v, w = super().interface_command(u, p, ctx, t, horizon, dt)
        w[:, 0] = -self.gain * self.speed * u[:, 0]
        return v, w

    def robot_command(
        self, u: np.ndarray, p: np.ndarray, ctx: np.ndarray, t: int, horizon: int, dt: float
    ) -> tuple[np.ndarray, np.ndarray]:
        v, w = super().robot_command(u, p, ctx, t, horizon, dt)
        w[:, 0] = self.roll_speed * u[:, 2]
        return v, w

    gain: float = 1.2

    def embed(self, u: np.ndarray, ctx: np.ndarray) -> np.ndarray:
        out = super().embed(u, ctx)
        out[..., 2] = -self.gain * self.speed * u[..., 0] / self.roll_speed
        return out

    def goal_of(self, ctx: np.ndarray) -> np.ndarray:
        return np.array([self.start[0], ctx[0], ctx[1]])

    def features(self, x: np.ndarray, ctx: np.ndarray, horizon: int, dt: float) -> np.ndarray:
        p = x[..., P]
        goal = -np.sum((p[..., -1, 1:] - ctx) ** 2, axis=-1) / 0.1**2
        cos_tilt = -x[..., Z][..., 2]
        upright = -np.mean(1.0 - cos_tilt, axis=-1) / (1.0 - np.cos(np.pi / 6))
        return np.stack([goal, upright, self.effort(x)], axis=-1)

    def draw(self, ax: Any, ctx: np.ndarray, trajectories: dict[str, np.ndarray]) -> None:
        """Side view (y, z) of the cup paths, with the cup's axis drawn every few steps."""
        g = self.goal_of(ctx)
        ax.plot([g[1]], [g[2]], "k*", ms=10)
        for i, (kind, x) in enumerate(trajectories.items()):
            x = np.asarray(x)
            for j, traj in enumerate(x):
                p, z = traj[:, P], -traj[:, Z]
                ax.plot(
                    p[:, 1],
                    p[:, 2],
                    color=f"C{i}",
                    alpha=0.6,
                    lw=1,
                    label=kind if j == 0 else None,
                )
                for t in range(0, len(p), 5):
                    ax.plot(
                        [p[t, 1], p[t, 1] + 0.05 * z[t, 1]],
                        [p[t, 2], p[t, 2] + 0.05 * z[t, 2]],
                        color=f"C{i}",
                        alpha=0.4,
                        lw=0.8,
                    )
        s = self.start
        ax.plot([s[1]], [s[2]], "k^", ms=6)
        ax.set_xlabel("y (m)")
        ax.set_ylabel("z (m)")
        ax.set_aspect("equal", adjustable="datalim")
        ax.legend(fontsize=7, loc="best")


SCENES: dict[str, type[Scene]] = {
    "constraint": Constraint,
    "precision": Precision,
    "coupling": Coupling,
}
