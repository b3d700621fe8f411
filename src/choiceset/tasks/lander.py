"""Lander: Gymnasium's LunarLander-v3 through the real Box2D simulator, a reaction-limited pilot.

The task model wraps ``gymnasium.make("LunarLander-v3")`` (discrete actions: 0 no-op, 1 left
orientation engine, 2 main engine, 3 right orientation engine). The person's interface is a
2-D input ``u = (main, side)`` with ``discrete_inputs`` ``[[0, 0], [0, -1], [1, 0], [0, 1]]``
(actions 0..3), so generic counterfactual generators that snap to ``discrete_inputs`` apply; a
continuous ``u`` is snapped to the nearest of the four (Euclidean, first on ties).

**Rollouts replay from reset.** Box2D cannot be vectorised and a deep copy of its world is
silently broken, so ``rollout(U, context)`` resets the environment with the context's seed and
steps the actions; ``reset(seed=...)`` plus the same actions is bit-identical (tested), and the
environment's own random numbers (engine dispersion) are drawn from the generator that reset
seeded, so a rollout is a pure function of (seed, actions). The context is that seed (the
terrain and the initial push), as a ``(1,)`` float. Episodes have a fixed length ``horizon``:
after the episode ends (the lander comes to rest, crashes or leaves the screen) the state is
absorbing and further inputs have no effect.

**Cost.** Box2D's own step (180 velocity and 60 position iterations) is what a replay costs:
the model steps the world itself (``_Flight``: LunarLander's step line for line, without
Gymnasium's per-step checks, reward shaping and scalar random draws, a whole episode in one
loop; tested bit for bit against ``env.step``), resets it itself (``_reset_world``: the
bodies, fixtures and joints of ``env.reset`` from definitions made once, about 2x faster
than pybox2d's keyword path; tested bit for bit against ``env.reset``), and it remembers its
replays (up to 64 MiB): a row whose actions equal an earlier replay's until that episode
ended, in the same context, is that replay's states, the same numbers, not flown again.
Within an experiment cell about half of the rows are such repeats (counterfactuals that
differ from the demonstration only after it ended, the person's and the planner's runs
replayed by ``rollouts``).

States (``d = 11``): the 8 observations of LunarLander (x, y, vx, vy, angle, angular velocity,
left leg contact, right leg contact; x is the horizontal offset from the pad centre, in units
of half the screen width), two flags that become 1 once the episode ended by a crash (the
body touched the ground or ``|x| >= 1``) or by coming to rest, and the fuel used so far
(main-engine steps + 0.1 x side-engine steps).

Features (``k = 5``; each "higher is better", then times ``feature_scale``), defined once on the
trajectory (no shaping terms, nothing counted twice):

* ``on_pad`` = ``-|x_T| / 0.2``: the final horizontal distance from the pad centre in units of
  the pad's half-width (0 at the centre, -1 at the pad's edge);
* ``landed`` = 1 if the lander came to rest, or stands on both legs at the end, without a
  crash; else 0;
* ``crashed`` = 1 if the episode ended in a crash; else 0;
* ``soft`` = ``-speed`` at the first ground contact of a leg or the body (at the end if it never
  touched down), in LunarLander's velocity units;
* ``fuel`` = ``-(main-engine steps + 0.1 x side-engine steps) / horizon``.

Hypotheses (``H = 3``): land on the pad centre (true), land anywhere, crash::

    pad      = ( 1,  1, -1, 0.5, 0.2)
    anywhere = ( 0,  1, -1, 0.5, 0.2)
    crash    = ( 0, -1,  1, 0,   0.2)

The simulated person flies a competent controller for their hypothesis (Gymnasium's heuristic
lander controller, with its pad-centring terms for "pad", without them for "anywhere", engines
off for "crash") limited by reaction time: the action is re-decided only every ``t_delay``
steps (default 5 = 100 ms at 50 Hz) and held in between, from a random phase, and with
probability ``slip`` a decision is a random action. Xi_H is that limited policy for every
hypothesis, ``draws_per_hypothesis`` draws each; the demonstrators are Lavaworld's
(``"boltzmann"`` picks, or ``"intended"``: always the true hypothesis' controller).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np

from .._errors import ConfigError, ShapeError
from .._validation import as_float_array, as_rng, check_finite_result
from ._human import HypothesisMajorHuman
from ._params import TaskParams, build_task, readonly
from ._registry import MissingExtraError, Task

__all__ = [
    "LANDER_ACTIONS",
    "LanderHuman",
    "LanderModel",
    "LanderParams",
    "make_gym_env",
    "make_lander",
    "make_lander_intended",
]

#: The interface's inputs ``(main, side)`` of the four discrete actions, in action order.
LANDER_ACTIONS = np.array([[0.0, 0.0], [0.0, -1.0], [1.0, 0.0], [0.0, 1.0]])
CONTROLLERS = ("pad", "anywhere", "crash")
_PAD_HALF_WIDTH = 0.2  # helipad half-width in LunarLander's x units (2 of 10 half-screen units)


class _NoParticle:
    """Stands in for an exhaust particle: the impulse it would receive is dropped."""

    def ApplyLinearImpulse(self, *args: Any, **kwargs: Any) -> None:
        return None


_MEMO_BYTES = 64 * 2**20  # the replays a model keeps for :meth:`LanderModel.rollout`


class _Constants:
    """LunarLander's constants, and the sub-expressions of its step that involve only them
    (computed as LunarLander computes them, so they are the same doubles)."""

    scale = fps = dt = main_y = main_power = side_power = side_away = side_height = 0.0
    half_w = half_h = leg_down = 0.0

    def load(self) -> None:
        from gymnasium.envs.box2d import lunar_lander as ll

        self.scale, self.fps = ll.SCALE, ll.FPS
        self.dt = 1.0 / ll.FPS
        self.main_y = ll.MAIN_ENGINE_Y_LOCATION / ll.SCALE
        self.main_power, self.side_power = ll.MAIN_ENGINE_POWER, ll.SIDE_ENGINE_POWER
        self.side_away, self.side_height = ll.SIDE_ENGINE_AWAY, ll.SIDE_ENGINE_HEIGHT
        self.half_w = ll.VIEWPORT_W / ll.SCALE / 2
        self.half_h = ll.VIEWPORT_H / ll.SCALE / 2
        self.leg_down = ll.LEG_DOWN / ll.SCALE


_LL = _Constants()


class _Flight:
    """One episode of LunarLander-v3 (discrete actions, no wind, no rendering) after
    ``env.reset(seed=...)``, stepped without Gymnasium's per-step checks and reward shaping.

    :meth:`step` is ``LunarLander.step`` line for line (the same expressions in the same order,
    so the same floating-point numbers): the engines' impulses, ``world.Step(1/50, 180, 60)``
    and the 8 observations (before LunarLander's cast to float32). The engines' dispersion,
    two draws of ``np_random.uniform(-1, 1)`` per step, is drawn for the whole episode at the
    start: ``-1 + 2 * np_random.random(2 T)``, which is how NumPy computes those draws from the
    same stream (the stream is reseeded by every reset, so the unused draws affect nothing).
    Tested bit for bit against ``env.step``."""

    __slots__ = ("disp", "env", "lander", "legs", "t", "world")

    def __init__(self, env: Any, horizon: int) -> None:
        if _LL.scale == 0.0:
            _LL.load()
        if env.continuous or env.enable_wind or env.render_mode is not None:
            raise ConfigError("the lander replay needs discrete actions, no wind, no rendering")
        self.env, self.world, self.lander, self.legs = env, env.world, env.lander, env.legs
        self.disp = ((-1.0 + 2.0 * env.np_random.random(2 * horizon)) / _LL.scale).tolist()
        self.t = 0

    def fly(self, acts: list[int]) -> tuple[list[list[float]], list[float], bool, bool]:
        """:meth:`step` for each of ``acts`` until the episode ends (a crash: the body touched
        the ground or ``|x| >= 1`` as LunarLander's float32 observation reads it; or at rest):
        the observations after each step, the fuel used after each step, and whether it
        crashed or came to rest. The same expressions as :meth:`step`, in one loop with the
        constants and bound methods held in locals (no call, list or tuple per step) and the
        position and angle read once per step."""
        c = _LL
        lander, world, env = self.lander, self.world, self.env
        leg0, leg1 = self.legs
        apply, world_step = lander.ApplyLinearImpulse, world.Step
        sin, cos = math.sin, math.cos
        dt, scale, fps = c.dt, c.scale, c.fps
        main_y, main_power, side_power = c.main_y, c.main_power, c.side_power
        side_height, half_w, half_h = c.side_height, c.half_w, c.half_h
        away = {1: -1 * c.side_away / c.scale, 3: 1 * c.side_away / c.scale}  # direction 1, 3
        y0 = env.helipad_y + c.leg_down
        disp = self.disp
        rows: list[list[float]] = []
        fuels: list[float] = []
        fuel, crashed, rested = 0.0, False, False
        k = 2 * self.t
        # the lander's position and angle as the last step left them (an impulse changes
        # velocities only), read once per step
        pos = lander.position
        px, py, angle = pos.x, pos.y, lander.angle
        for action in acts:
            d0, d1 = disp[k], disp[k + 1]
            k += 2
            if action == 2:  # main engine
                tip0, tip1 = sin(angle), cos(angle)
                side0, side1 = -tip1, tip0
                ox = tip0 * (main_y + 2 * d0) + side0 * d1
                oy = -tip1 * (main_y + 2 * d0) - side1 * d1
                apply(
                    (-ox * main_power * 1.0, -oy * main_power * 1.0),
                    (px + ox, py + oy),
                    True,
                )
                fuel += 1.0
            elif action == 1 or action == 3:  # orientation engines: 1 left, 3 right
                tip0, tip1 = sin(angle), cos(angle)
                side0, side1 = -tip1, tip0
                off = away[action]
                ox = tip0 * d0 + side0 * (3 * d1 + off)
                oy = -tip1 * d0 - side1 * (3 * d1 + off)
                apply(
                    (-ox * side_power * 1.0, -oy * side_power * 1.0),
                    (px + ox - tip0 * 17 / scale, py + oy + tip1 * side_height / scale),
                    True,
                )
                fuel += 0.1
            world_step(dt, 6 * 30, 2 * 30)
            pos = lander.position
            px, py, angle = pos.x, pos.y, lander.angle
            vel = lander.linearVelocity
            o0 = (px - half_w) / half_w
            rows.append(
                [
                    o0,
                    (py - y0) / half_h,
                    vel.x * half_w / fps,
                    vel.y * half_h / fps,
                    angle,
                    20.0 * lander.angularVelocity / fps,
                    1.0 if leg0.ground_contact else 0.0,
                    1.0 if leg1.ground_contact else 0.0,
                ]
            )
            fuels.append(fuel)
            crashed = bool(env.game_over or (abs(o0) > 0.9999 and abs(np.float32(o0)) >= 1.0))
            rested = not lander.awake
            if crashed or rested:
                break
        self.t = k // 2
        return rows, fuels, crashed, rested

    def step(self, action: int) -> list[float]:
        """Fire the engines of ``action`` (0..3), step the world: the 8 observations."""
        c = _LL
        lander = self.lander
        angle = lander.angle
        tip = (math.sin(angle), math.cos(angle))
        side = (-tip[1], tip[0])
        dispersion = self.disp[2 * self.t : 2 * self.t + 2]
        self.t += 1
        if action == 2:  # main engine
            m_power = 1.0
            ox = tip[0] * (c.main_y + 2 * dispersion[0]) + side[0] * dispersion[1]
            oy = -tip[1] * (c.main_y + 2 * dispersion[0]) - side[1] * dispersion[1]
            impulse_pos = (lander.position[0] + ox, lander.position[1] + oy)
            lander.ApplyLinearImpulse(
                (-ox * c.main_power * m_power, -oy * c.main_power * m_power),
                impulse_pos,
                True,
            )
        if action in (1, 3):  # orientation engines: 1 left, 3 right
            direction = action - 2
            s_power = 1.0
            ox = tip[0] * dispersion[0] + side[0] * (
                3 * dispersion[1] + direction * c.side_away / c.scale
            )
            oy = -tip[1] * dispersion[0] - side[1] * (
                3 * dispersion[1] + direction * c.side_away / c.scale
            )
            impulse_pos = (
                lander.position[0] + ox - tip[0] * 17 / c.scale,
                lander.position[1] + oy + tip[1] * c.side_height / c.scale,
            )
            lander.ApplyLinearImpulse(
                (-ox * c.side_power * s_power, -oy * c.side_power * s_power),
                impulse_pos,
                True,
            )
        self.world.Step(c.dt, 6 * 30, 2 * 30)
        pos = lander.position
        vel = lander.linearVelocity
        return [
            (pos.x - c.half_w) / c.half_w,
            (pos.y - (self.env.helipad_y + c.leg_down)) / c.half_h,
            vel.x * c.half_w / c.fps,
            vel.y * c.half_h / c.fps,
            lander.angle,
            20.0 * lander.angularVelocity / c.fps,
            1.0 if self.legs[0].ground_contact else 0.0,
            1.0 if self.legs[1].ground_contact else 0.0,
        ]


class _Scene:
    """The Box2D definitions of LunarLander-v3's bodies, fixtures and leg joints, made once
    (Box2D copies a definition into what it creates, so one can be reused: pybox2d's own
    advice) for :func:`_reset_world`. Holds the shapes the definitions point to."""

    def __init__(self) -> None:
        import Box2D
        from gymnasium.envs.box2d import lunar_lander as ll

        b2 = Box2D.b2
        W, H = ll.VIEWPORT_W / ll.SCALE, ll.VIEWPORT_H / ll.SCALE
        self.W, self.H = W, H
        self.moon = b2.bodyDef(type=b2.staticBody)
        self.bottom_shape = b2.edgeShape(vertices=[(0, 0), (W, 0)])
        self.bottom = b2.fixtureDef(shape=self.bottom_shape)  # the defaults, as CreateBody's
        self.edge_shape = b2.edgeShape()
        self.edge = b2.fixtureDef(density=0, friction=0.1)
        initial_y = ll.VIEWPORT_H / ll.SCALE
        initial_x = ll.VIEWPORT_W / ll.SCALE / 2
        self.initial_random = ll.INITIAL_RANDOM
        self.lander = b2.bodyDef(type=b2.dynamicBody, position=(initial_x, initial_y), angle=0.0)
        self.lander_shape = b2.polygonShape(
            vertices=[(x / ll.SCALE, y / ll.SCALE) for x, y in ll.LANDER_POLY]
        )
        self.lander_fixture = b2.fixtureDef(
            shape=self.lander_shape,
            density=5.0,
            friction=0.1,
            categoryBits=0x0010,
            maskBits=0x001,
            restitution=0.0,
        )
        self.legs, self.leg_shapes, self.leg_fixtures, self.joints = [], [], [], []
        for i in [-1, +1]:
            self.legs.append(
                b2.bodyDef(
                    type=b2.dynamicBody,
                    position=(initial_x - i * ll.LEG_AWAY / ll.SCALE, initial_y),
                    angle=(i * 0.05),
                )
            )
            shape = b2.polygonShape(box=(ll.LEG_W / ll.SCALE, ll.LEG_H / ll.SCALE))
            self.leg_shapes.append(shape)
            self.leg_fixtures.append(
                b2.fixtureDef(
                    shape=shape, density=1.0, restitution=0.0, categoryBits=0x0020, maskBits=0x001
                )
            )
            rjd = b2.revoluteJointDef(
                localAnchorA=(0, 0),
                localAnchorB=(i * ll.LEG_AWAY / ll.SCALE, ll.LEG_DOWN / ll.SCALE),
                enableMotor=True,
                enableLimit=True,
                maxMotorTorque=ll.LEG_SPRING_TORQUE,
                motorSpeed=+0.3 * i,
            )
            if i == -1:
                rjd.lowerAngle = +0.9 - 0.5
                rjd.upperAngle = +0.9
            else:
                rjd.lowerAngle = -0.9
                rjd.upperAngle = -0.9 + 0.5
            self.joints.append(rjd)


def _reset_world(env: Any, scene: _Scene, seed: int) -> None:
    """``LunarLander.reset(seed=seed)`` up to its last line (``self.step(0)``), for discrete
    actions, no wind, no rendering: the same world, bodies, fixtures and joints created in the
    same order from the same numbers (and the same draws from the seeded generator), from the
    definitions of ``scene`` instead of pybox2d's keyword-argument path; the colours and sky
    polygons (rendering only) are not set. Tested bit for bit against ``env.reset``."""
    import Box2D
    import gymnasium
    from gymnasium.envs.box2d import lunar_lander as ll

    gymnasium.Env.reset(env, seed=seed)
    env._destroy()
    world = env.world = Box2D.b2World(gravity=(0, env.gravity))
    world.contactListener_keepref = ll.ContactDetector(env)
    world.contactListener = world.contactListener_keepref
    env.game_over = False
    env.prev_shaping = None
    W, H = scene.W, scene.H
    CHUNKS = 11
    height = env.np_random.uniform(0, H / 2, size=(CHUNKS + 1,))
    chunk_x = [W / (CHUNKS - 1) * i for i in range(CHUNKS)]
    env.helipad_x1 = chunk_x[CHUNKS // 2 - 1]
    env.helipad_x2 = chunk_x[CHUNKS // 2 + 1]
    env.helipad_y = H / 4
    height[CHUNKS // 2 - 2 : CHUNKS // 2 + 3] = env.helipad_y
    smooth_y = [0.33 * (height[i - 1] + height[i + 0] + height[i + 1]) for i in range(CHUNKS)]
    moon = env.moon = world.CreateBody(scene.moon)
    moon.CreateFixture(scene.bottom)
    edge, edge_shape = scene.edge, scene.edge_shape
    for i in range(CHUNKS - 1):
        edge_shape.vertices = [(chunk_x[i], smooth_y[i]), (chunk_x[i + 1], smooth_y[i + 1])]
        edge.shape = edge_shape
        moon.CreateFixture(edge)
    lander = env.lander = world.CreateBody(scene.lander)
    lander.CreateFixture(scene.lander_fixture)
    r = scene.initial_random
    lander.ApplyForceToCenter(
        (env.np_random.uniform(-r, r), env.np_random.uniform(-r, r)),
        True,
    )
    env.legs = []
    for body, fixture, rjd in zip(scene.legs, scene.leg_fixtures, scene.joints, strict=True):
        leg = world.CreateBody(body)
        leg.CreateFixture(fixture)
        leg.ground_contact = False
        rjd.bodyA, rjd.bodyB = lander, leg
        rjd.referenceAngle = leg.angle - lander.angle  # as pybox2d's revoluteJointDef(bodyA=..)
        leg.joint = world.CreateJoint(rjd)
        env.legs.append(leg)
    env.drawlist = [lander, *env.legs]


def _gym() -> Any:
    try:
        import Box2D  # noqa: F401  (LunarLander needs it)
        import gymnasium
    except ImportError:
        raise MissingExtraError(
            "the lander task needs Gymnasium with Box2D: pip install 'choiceset[gym]'"
        ) from None
    return gymnasium


@dataclass(frozen=True)
class LanderParams(TaskParams):
    """Lander configuration; every field has a documented default.

    Attributes:
        horizon: T, steps per episode (fixed length; absorbing after the episode ends).
            Default 300.
        feature_scale: common multiplier of the features. Default 2 (by the rule of
            ``docs/tasks.md``: the best run of the person's choice set beats its median one by
            about 5 nats under the true reward at beta = 1).
        t_delay: the person re-decides the action every ``t_delay`` steps. Default 5.
        slip: probability that a decision is a uniformly random action. Default 0.05.
        draws_per_hypothesis: runs per hypothesis in Xi_H. Default 6.
        true_index: index of the person's true hypothesis (0 = pad). Default 0.
        demonstrator: ``"boltzmann"`` or ``"intended"`` (see the module docstring).
        random_hold_max: longest hold (steps) of the random feasible input patterns. Default 20.
    """

    _task: ClassVar[str] = "lander"

    horizon: int = 300
    feature_scale: float = 2.0
    t_delay: int = 5
    slip: float = 0.05
    draws_per_hypothesis: int = 6
    true_index: int = 0
    demonstrator: str = "boltzmann"
    random_hold_max: int = 20

    def __post_init__(self) -> None:
        def integer(name: str, lo: int, hi: int) -> None:
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int | np.integer) or not lo <= v <= hi:
                raise ConfigError(f"{name} must be an integer in [{lo}, {hi}], got {v!r}")
            object.__setattr__(self, name, int(v))

        integer("horizon", 2, 5000)
        integer("t_delay", 1, 1000)
        integer("draws_per_hypothesis", 1, 10_000)
        integer("true_index", 0, len(CONTROLLERS) - 1)
        integer("random_hold_max", 1, 10_000)
        for name in ("feature_scale", "slip"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int | float) or not np.isfinite(v):
                raise ConfigError(f"{name} must be a finite number, got {v!r}")
            object.__setattr__(self, name, float(v))
        if self.feature_scale <= 0:
            raise ConfigError(f"feature_scale must be > 0, got {self.feature_scale}")
        if not 0 <= self.slip <= 1:
            raise ConfigError(f"slip must be in [0, 1], got {self.slip}")
        if self.demonstrator not in ("boltzmann", "intended"):
            raise ConfigError(
                f"demonstrator must be one of boltzmann, intended, got {self.demonstrator!r}"
            )


def controller_action(s: np.ndarray, mode: str) -> int:
    """The competent, unlimited action of controller ``mode`` at observation ``s`` (8,)."""
    if mode == "crash":
        return 0
    if mode == "pad":  # Gymnasium's heuristic: point towards the centre, hover proportionally
        angle_targ = s[0] * 0.5 + s[2] * 1.0
        hover_targ = 0.55 * abs(s[0])
    else:  # "anywhere": kill the drift and descend where it is
        angle_targ = s[2] * 1.0
        hover_targ = 0.0
    angle_targ = min(0.4, max(-0.4, angle_targ))
    angle_todo = (angle_targ - s[4]) * 0.5 - s[5] * 1.0
    hover_todo = (hover_targ - s[1]) * 0.5 - s[3] * 0.5
    if s[6] or s[7]:
        angle_todo = 0.0
        hover_todo = -s[3] * 0.5
    if hover_todo > abs(angle_todo) and hover_todo > 0.05:
        return 2
    if angle_todo < -0.05:
        return 3
    if angle_todo > 0.05:
        return 1
    return 0


@dataclass(frozen=True, eq=False)
class LanderModel:
    """What the robot knows about Lander (a :class:`~choiceset.tasks.TaskModel`)."""

    params: LanderParams = field(default_factory=LanderParams)
    horizon: int = field(init=False)
    input_dim: int = field(init=False, default=2)
    state_dim: int = field(init=False, default=11)
    context_dim: int = field(init=False, default=1)
    feature_names: tuple[str, ...] = field(
        init=False, default=("on_pad", "landed", "crashed", "soft", "fuel")
    )
    hypotheses: np.ndarray = field(init=False, repr=False)
    input_low: np.ndarray = field(init=False, repr=False)
    input_high: np.ndarray = field(init=False, repr=False)
    discrete_inputs: np.ndarray = field(init=False, repr=False)
    _env: list[Any] = field(default_factory=list, init=False, repr=False)
    _memo: tuple[dict[tuple[int, int, bytes], np.ndarray], dict[int, set[int]]] = field(
        default_factory=lambda: ({}, {}), init=False, repr=False
    )
    _memo_bytes: list[int] = field(default_factory=lambda: [0], init=False, repr=False)
    _scene: list[_Scene] = field(default_factory=list, init=False, repr=False)

    def __post_init__(self) -> None:
        if not isinstance(self.params, LanderParams):
            raise ConfigError("params must be a LanderParams")
        fix = object.__setattr__
        fix(self, "horizon", self.params.horizon)
        fix(
            self,
            "hypotheses",
            readonly(
                [[1.0, 1.0, -1.0, 0.5, 0.2], [0.0, 1.0, -1.0, 0.5, 0.2], [0.0, -1.0, 1.0, 0.0, 0.2]]
            ),
        )
        fix(self, "input_low", readonly([0.0, -1.0]))
        fix(self, "input_high", readonly([1.0, 1.0]))
        fix(self, "discrete_inputs", readonly(LANDER_ACTIONS))
        _gym()  # fail early, naming the extra

    # -- the simulator -------------------------------------------------------------------------
    def env(self) -> Any:
        """The model's LunarLander-v3 instance (created on first use, one per model).

        Its exhaust particles (rendering only: they collide with the ground, never with the
        lander, and draw no random numbers) are not created; the lander's trajectory is
        bit-identical with and without them (tested) and a rollout is ~1.35x faster."""
        if not self._env:
            env = _gym().make("LunarLander-v3").unwrapped
            env._create_particle = lambda *args, **kwargs: _NoParticle()
            self._env.append(env)
        return self._env[0]

    def _seed(self, context: Any) -> int:
        ctx = as_float_array(context, "context", ndim=1)
        if ctx.shape != (1,) or ctx[0] != np.round(ctx[0]) or not 0 <= ctx[0] < 2**32:
            raise ShapeError(f"lander context is the (1,) integer reset seed, got {ctx}")
        return int(ctx[0])

    @property
    def hypothesis_names(self) -> tuple[str, ...]:
        """One name per hypothesis (the controller it prefers: pad, anywhere, crash)."""
        return CONTROLLERS

    def sample_contexts(self, n: int, rng: Any) -> np.ndarray:
        """``(n, 1)`` reset seeds (the terrain and the initial push), uniform in [0, 2^31)."""
        if isinstance(n, bool) or not isinstance(n, int | np.integer) or n < 0:
            raise ConfigError(f"n must be an integer >= 0, got {n!r}")
        return as_rng(rng).integers(0, 2**31, size=(int(n), 1)).astype(np.float64)

    def actions(self, inputs: Any) -> np.ndarray:
        """``(..., T)`` action indices of ``(..., T, 2)`` inputs (nearest discrete input)."""
        u = as_float_array(inputs, "inputs")
        if u.shape[-1] != 2:
            raise ShapeError(f"lander inputs have 2 columns (main, side), got shape {u.shape}")
        d = np.sum((u[..., None, :] - LANDER_ACTIONS) ** 2, axis=-1)
        return np.argmin(d, axis=-1)

    def _reset(self, seed: int) -> tuple[_Flight, np.ndarray]:
        """Reset the simulator with ``seed``: the episode to step and its ``(11,)`` first state.

        ``env.reset(seed=seed)`` as :func:`_reset_world` and its closing ``step(0)`` as the
        episode's first :meth:`_Flight.step` (its dispersion draws are the first two)."""
        env = self.env()
        if not self._scene:
            self._scene.append(_Scene())
        _reset_world(env, self._scene[0], seed)
        flight = _Flight(env, self.horizon + 1)
        obs = np.array(flight.step(0), dtype=np.float32)  # LunarLander's observation
        return flight, np.concatenate([obs.astype(np.float64), [0.0, 0.0, 0.0]])

    def _step(self, flight: _Flight, x: np.ndarray, a: int) -> tuple[np.ndarray, bool]:
        """One step of action ``a`` from state ``x``: the next ``(11,)`` state and whether the
        episode ended (a crash, at rest, or off the screen)."""
        out = np.empty(self.state_dim)
        out[:8] = np.array(flight.step(int(a)), dtype=np.float32)  # LunarLander's observation
        crashed = bool(flight.env.game_over or abs(out[0]) >= 1.0)
        rested = not flight.lander.awake
        out[8], out[9] = float(crashed), float(rested and not crashed)
        out[10] = x[10] + (1.0 if a == 2 else 0.1 if a in (1, 3) else 0.0)
        return out, bool(crashed or rested)

    def _fly(self, seed: int, acts: np.ndarray) -> tuple[np.ndarray, int]:
        """Replay action indices ``(T,)`` from reset: ``(T + 1, 11)`` states and the number of
        steps flown before the episode ended (``T`` if it never did)."""
        T = self.horizon
        flight, x = self._reset(seed)
        flown, fuel, crashed, rested = flight.fly(acts.tolist())
        rows, fuels = [x[:8].tolist(), *flown], [0.0, *fuel]
        steps = len(flown) if crashed or rested else T
        out = np.empty((T + 1, self.state_dim))
        out[: steps + 1, :8] = np.array(rows, dtype=np.float32)  # LunarLander's observations
        out[: steps + 1, 10] = fuels
        out[:, 8:10] = 0.0
        out[steps, 8:10] = (float(crashed), float(rested and not crashed))
        out[steps + 1 :] = out[steps]
        return out, steps

    def _remember(self, seed: int, acts: np.ndarray, states: np.ndarray, steps: int) -> None:
        """Keep a replay for :meth:`rollout` (keyed by the seed and the actions it flew)."""
        memo, ends = self._memo
        key = (seed, steps, np.asarray(acts[:steps], dtype=np.int8).tobytes())
        if key in memo:
            return
        memo[key] = states[: steps + 1].copy()
        ends.setdefault(seed, set()).add(steps)
        self._memo_bytes[0] += memo[key].nbytes
        while self._memo_bytes[0] > _MEMO_BYTES and len(memo) > 1:  # the oldest go first
            self._memo_bytes[0] -= memo.pop(next(iter(memo))).nbytes

    def _recall(self, seed: int, acts: np.ndarray) -> np.ndarray | None:
        """The ``(T + 1, 11)`` states of an earlier replay that flew the same actions until its
        episode ended (what comes after has no effect), else None."""
        memo, ends = self._memo
        code = np.asarray(acts, dtype=np.int8).tobytes()
        for steps in ends.get(seed, ()):
            hit = memo.get((seed, steps, code[:steps]))
            if hit is not None:
                out = np.empty((self.horizon + 1, self.state_dim))
                out[: steps + 1] = hit
                out[steps + 1 :] = hit[-1]
                return out
        return None

    def rollout(self, inputs: Any, context: Any) -> np.ndarray:
        """``(B, T, 2)`` inputs -> ``(B, T + 1, 11)`` states, one replay from reset per row
        (a row whose actions an earlier replay of this model already flew, until its episode
        ended, is that replay's states: the same numbers, not flown again)."""
        u = as_float_array(inputs, "inputs")
        if u.ndim != 3 or u.shape[1:] != (self.horizon, 2):
            raise ShapeError(f"inputs must have shape (B, {self.horizon}, 2), got {u.shape}")
        seed = self._seed(context)
        acts = self.actions(u)
        out = np.empty((u.shape[0], self.horizon + 1, self.state_dim))
        for b in range(u.shape[0]):  # Box2D: one episode at a time
            hit = self._recall(seed, acts[b])
            if hit is None:
                hit, steps = self._fly(seed, acts[b])
                self._remember(seed, acts[b], hit, steps)
            out[b] = hit
        return out

    def run_policy(self, context: Any, policy: Any) -> tuple[np.ndarray, np.ndarray]:
        """Fly ``policy(t, state) -> action`` closed-loop: ``(T, 2)`` inputs, ``(T+1, 11)`` states.

        The policy is called at every step until the episode ends; the inputs after that are
        no-ops (they have no effect)."""
        seed = self._seed(context)
        flight, x = self._reset(seed)
        states = np.empty((self.horizon + 1, self.state_dim))
        acts = np.zeros(self.horizon, dtype=np.int64)
        states[0] = x
        done, steps = False, self.horizon
        for t in range(self.horizon):
            if not done:
                acts[t] = int(policy(t, x))
                x, done = self._step(flight, x, acts[t])
                if done:
                    steps = t + 1
            states[t + 1] = x
        self._remember(seed, acts, states, steps)
        return LANDER_ACTIONS[acts], states

    # -- features ------------------------------------------------------------------------------
    def features(self, states: Any, context: Any) -> np.ndarray:
        """``(B, T + 1, 11)`` states -> ``(B, 5)`` features (see the module docstring)."""
        x = as_float_array(states, "states")
        if x.ndim != 3 or x.shape[1:] != (self.horizon + 1, self.state_dim):
            raise ShapeError(
                f"states must have shape (B, {self.horizon + 1}, {self.state_dim}), got {x.shape}"
            )
        self._seed(context)
        final = x[:, -1]
        crashed = final[:, 8]
        landed = np.where(crashed > 0, 0.0, np.maximum(final[:, 9], final[:, 6] * final[:, 7]))
        contact = (x[:, 1:, 6] + x[:, 1:, 7] + x[:, 1:, 8]) > 0  # (B, T)
        first = np.where(contact.any(axis=1), contact.argmax(axis=1) + 1, self.horizon)
        at = x[np.arange(x.shape[0]), first]
        speed = np.hypot(at[:, 2], at[:, 3])
        on_pad = -np.abs(final[:, 0]) / _PAD_HALF_WIDTH
        fuel = -final[:, 10] / self.horizon
        f = np.stack([on_pad, landed, crashed, -speed, fuel], axis=1)
        return check_finite_result(self.params.feature_scale * f, "lander features")

    # -- what the robot can do -----------------------------------------------------------------
    def linear_dynamics(self, context: Any) -> None:
        """Box2D is not affine: ``None``."""
        self._seed(context)
        return None

    def plan(self, weights: Any, context: Any) -> np.ndarray:
        """The robot's best ``(T, 2)`` inputs for ``weights``: every controller flown without
        the person's limits (no delay, no slips), the best under the weights wins."""
        w = as_float_array(weights, "weights", ndim=1)
        if w.shape != (5,):
            raise ShapeError(f"weights must have shape (5,), got {w.shape}")
        best, best_r = None, -np.inf
        for mode in CONTROLLERS:
            u, x = self.run_policy(context, lambda t, s, mode=mode: controller_action(s, mode))
            r = float(self.features(x[None], context)[0] @ w)
            if best is None or r > best_r:
                best, best_r = u, r
        assert best is not None
        return best

    def _modes(self, weights: Any, context: Any) -> list[str]:
        """The controller :meth:`plan` picks for each of ``(H, 5)`` weights (first on ties)."""
        W = as_float_array(weights, "weights", ndim=2)
        if W.shape[1] != 5:
            raise ShapeError(f"weights must have shape (H, 5), got {W.shape}")
        feats = []
        for mode in CONTROLLERS:
            _, x = self.run_policy(context, lambda t, s, mode=mode: controller_action(s, mode))
            feats.append(self.features(x[None], context)[0])
        r = W @ np.asarray(feats).T  # (H, modes)
        return [CONTROLLERS[int(i)] for i in np.argmax(r, axis=1)]

    def decisions(
        self, weights: Any, context: Any, states: Any, steps: Any, inputs: Any = None
    ) -> np.ndarray:
        """``(H, N, 2)`` the robot's closed-loop action for each of ``(H, 5)`` weights (the
        controller :meth:`plan` picks) at ``(N, 11)`` states."""
        x = as_float_array(states, "states", ndim=2)
        if x.shape[1] != self.state_dim:
            raise ShapeError(f"states must have shape (N, {self.state_dim}), got {x.shape}")
        modes = self._modes(weights, context)
        acts = [[controller_action(s, mode) for s in x] for mode in modes]
        return LANDER_ACTIONS[np.asarray(acts, dtype=np.int64).reshape(len(modes), x.shape[0])]

    def run_decisions(
        self, weights: Any, context: Any, due: Any, sent: Any, inputs: Any = None
    ) -> np.ndarray:
        """``(H, T, 2)`` closed-loop flights of the robot's controller for each of ``(H, 5)``
        weights, re-deciding only at the ``(T,)`` steps ``due`` and holding in between, with
        the input ``sent[t]`` (``(T, 2)``, NaN where none) sent instead at those steps."""
        d = np.asarray(due, dtype=bool).reshape(self.horizon)
        s_in = np.asarray(sent, dtype=np.float64)
        if s_in.shape != (self.horizon, self.input_dim):
            raise ShapeError(f"sent must have shape ({self.horizon}, 2), got {s_in.shape}")
        forced = np.where(np.isnan(s_in[:, 0]), -1, self.actions(np.nan_to_num(s_in)))
        out = []
        for mode in self._modes(weights, context):
            held = {"a": 0}

            def policy(t: int, s: np.ndarray, mode: str = mode, held: dict = held) -> int:
                if d[t] or t == 0:
                    f = int(forced[t])
                    held["a"] = f if f >= 0 else controller_action(s, mode)
                return held["a"]

            out.append(self.run_policy(context, policy)[0])
        return np.stack(out)

    def random_inputs(self, n: int, context: Any, rng: Any) -> np.ndarray:
        """``(n, T, 2)`` random hold patterns: actions held for 1..``random_hold_max`` steps, the
        main engine on with probability 1/2 and a side engine or none otherwise."""
        self._seed(context)
        if isinstance(n, bool) or not isinstance(n, int | np.integer) or n < 0:
            raise ConfigError(f"n must be an integer >= 0, got {n!r}")
        g = as_rng(rng)
        T = self.horizon
        out = np.empty((int(n), T), dtype=np.int64)
        for i in range(int(n)):
            holds = g.integers(1, self.params.random_hold_max + 1, size=T)
            acts = np.where(g.random(T) < 0.5, 2, g.choice([0, 1, 3], size=T))
            out[i] = np.repeat(acts, holds)[:T]
        return LANDER_ACTIONS[out]


@dataclass(frozen=True, eq=False)
class LanderHuman(HypothesisMajorHuman):
    """The reaction-limited pilot (a :class:`~choiceset.tasks.SimulatedHuman`)."""

    model: LanderModel
    true_weights: np.ndarray

    @property
    def params(self) -> LanderParams:
        return self.model.params

    def limited_run(self, context: Any, mode: str, rng: np.random.Generator) -> np.ndarray:
        """``(T, 2)`` inputs of one limited run of controller ``mode``: decisions every
        ``t_delay`` steps from a random phase, held in between, each a slip with prob. ``slip``."""
        p = self.params
        phase = int(rng.integers(0, p.t_delay))
        held = {"a": 0}

        def policy(t: int, s: np.ndarray) -> int:
            if (t + phase) % p.t_delay == 0 or t == 0:
                if rng.random() < p.slip:
                    held["a"] = int(rng.integers(0, 4))
                else:
                    held["a"] = controller_action(s, mode)
            return held["a"]

        return self.model.run_policy(context, policy)[0]

    def trajectories(self, context: Any, hypothesis: Any, rng: Any) -> np.ndarray:
        """``(B, T, 2)`` limited runs of the controllers of hypothesis indices ``(B,)``."""
        g = as_rng(rng)
        h = np.asarray(hypothesis, dtype=np.int64).reshape(-1)
        return np.stack([self.limited_run(context, CONTROLLERS[int(i)], g) for i in h])

    @property
    def true_index(self) -> int:
        return self.params.true_index


def make_lander(**params: Any) -> Task:
    """Make the Lander task; keyword arguments override :class:`LanderParams` defaults."""
    return _make(params, "lander-v0")


def make_lander_intended(**params: Any) -> Task:
    """Lander with the paper's demonstrator: always the true hypothesis' (limited) controller."""
    return _make({"demonstrator": "intended", **params}, "lander-intended-v0")


def _make(params: dict[str, Any], task_id: str) -> Task:
    return build_task(task_id, LanderParams, LanderModel, LanderHuman, params)


def make_gym_env(task: Task | None = None, hypothesis: int | None = None) -> Any:
    """The Lander task as a Gymnasium environment over the person's interface.

    Observations are the task's ``(11,)`` states, actions ``Discrete(4)`` (LunarLander's), and
    the reward is ``theta_h . Phi(xi)`` of the whole episode, given when it ends (landed,
    crashed, left the screen, or ``horizon`` steps), for hypothesis ``h`` (default: the true
    one); 0 at the other steps. ``reset(seed=s)`` flies context ``s`` (a fresh seed from the
    environment's generator when ``s`` is None). Passes ``gymnasium.utils.env_checker``.
    """
    gym = _gym()
    tk = task if task is not None else make_lander()
    if not isinstance(tk.model, LanderModel):
        raise ConfigError("make_gym_env needs a Lander task")
    h = tk.true_index if hypothesis is None else int(hypothesis)
    if not 0 <= h < tk.model.hypotheses.shape[0]:
        raise ConfigError(f"hypothesis must be in [0, {tk.model.hypotheses.shape[0]}), got {h}")
    model: LanderModel = tk.model
    weights = np.asarray(model.hypotheses[h])

    class LanderEnv(gym.Env):  # type: ignore[name-defined]
        metadata: ClassVar[dict[str, Any]] = {"render_modes": []}

        def __init__(self) -> None:
            self.observation_space = gym.spaces.Box(-np.inf, np.inf, (11,), np.float64)
            self.action_space = gym.spaces.Discrete(4)
            self._states: list[np.ndarray] = []
            self._ctx = np.zeros(1)

        def reset(self, *, seed: int | None = None, options: dict | None = None) -> Any:
            super().reset(seed=seed)
            s = int(seed) if seed is not None else int(self.np_random.integers(0, 2**31))
            self._ctx = np.array([float(s)])
            self._env, x = model._reset(s)
            self._states = [x]
            return x.copy(), {"context": self._ctx.copy()}

        def step(self, action: Any) -> Any:
            x, done = model._step(self._env, self._states[-1], int(action))
            self._states.append(x)
            end = done or len(self._states) > model.horizon
            reward = 0.0
            if end:
                pad = [x] * (model.horizon + 1 - len(self._states))
                xs = np.stack(self._states + pad)[None]
                reward = float(model.features(xs, self._ctx)[0] @ weights)
            return x.copy(), reward, bool(done), bool(end and not done), {}

    return LanderEnv()
