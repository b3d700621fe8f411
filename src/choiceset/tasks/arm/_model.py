"""The arm tasks' robot model (interface and capability) and simulated participants (private).

Engine. Each of the T control steps (``control_hz`` = 10 Hz by default) the scene turns the
``(B, m)`` inputs into a desired tool twist ``[v, w]``; ``w`` adds to the commanded angular
velocity a proportional hold of the reference orientation (the reference integrates the
commanded angular velocity, so uncommanded rotation is held, as a teleoperation stack does).
The joint velocities are the damped pseudo-inverse ``J^T (J J^T + lambda^2 I)^-1 [v, w]``
(``damping`` lambda = 0.05), scaled down uniformly where they would exceed the Panda's joint
speed limits, integrated for one step and clipped to the joint limits. Everything is batched
over the B trajectories; the loop is over the T steps.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np

from ..._errors import ConfigError, ShapeError
from ..._threads import single_blas_thread
from ..._validation import as_float_array, as_rng, check_finite_result, check_real
from .._human import HypothesisMajorHuman
from .._params import TaskParams, readonly
from .._prefix import shared_prefix_rollout
from .._registry import Task
from . import _panda
from ._scenes import SCENES, STATE_DIM, P, Scene

__all__ = [
    "ArmHuman",
    "ArmModel",
    "ArmParams",
    "Participant",
    "make_arm",
    "participant_traits",
]

DEMONSTRATORS = ("boltzmann", "intended")
_ORIENTATION_GAIN = 5.0  # 1/s: the orientation hold closes half an error in 0.1 s
_LIMIT_MARGIN = 1e-3  # rad kept from each joint limit


@dataclass(frozen=True)
class ArmParams(TaskParams):
    """Configuration of an arm task; every field has a documented default.

    Attributes:
        task: ``"constraint"``, ``"precision"`` or ``"coupling"``.
        horizon: T control steps. Default 20 (2 s at 10 Hz).
        control_hz: control rate. Default 10.
        damping: lambda of the damped pseudo-inverse. Default 0.05.
        feature_scale: common multiplier of the features (nats per feature unit at beta = 1);
            ``None`` is the task's calibrated default (Constraint 330, Precision 50, Coupling
            500: the best run of the nominal person's choice set then beats its median one by
            about 5 nats under the true reward, Lavaworld's rule; see docs/tasks.md).
        true_index: row of the hypotheses that is the person's reward; ``None`` is the task's
            documented true reward.
        participant: ``None`` (a nominal person) or an integer p: person p of the study, with
            speed, tremor, reaction time and tracking gain drawn deterministically from p
            (:func:`participant_traits`).
        demonstrator: ``"boltzmann"`` (a Boltzmann-rational pick from the person's choice set)
            or ``"intended"`` (the paper's demonstrator: always aims at the true reward).
        draws_per_hypothesis: runs of the person's limited policy per hypothesis in Xi_H.
            Default 6.
        motion_noise: Precision's injected motion noise (joystick units, per step). Default
            0.25.
        coupling_gain: Coupling's roll per metre moved across the table (rad/m). Default 1.2.
        planner_population, planner_iterations, planner_basis: the cross-entropy planner's
            population (48), iterations (6) and number of hat functions per input (5).
        planner_polish: rounds of finite-difference gradient ascent after it (5).
    """

    _task: ClassVar[str] = "arm"

    task: str = "constraint"
    horizon: int = 20
    control_hz: float = 10.0
    damping: float = 0.05
    feature_scale: float | None = None
    true_index: int | None = None
    participant: int | None = None
    demonstrator: str = "boltzmann"
    draws_per_hypothesis: int = 6
    motion_noise: float = 0.25
    coupling_gain: float = 1.2
    planner_population: int = 48
    planner_iterations: int = 6
    planner_basis: int = 5
    planner_polish: int = 5

    def __post_init__(self) -> None:
        def integer(name: str, minimum: int, none: bool = False) -> None:
            v = getattr(self, name)
            if none and v is None:
                return
            if isinstance(v, bool) or not isinstance(v, int | np.integer) or int(v) < minimum:
                raise ConfigError(f"{name} must be an integer >= {minimum}, got {v!r}")
            object.__setattr__(self, name, int(v))

        if self.task not in SCENES:
            raise ConfigError(f"task must be one of {', '.join(SCENES)}, got {self.task!r}")
        if self.demonstrator not in DEMONSTRATORS:
            raise ConfigError(
                f"demonstrator must be one of {', '.join(DEMONSTRATORS)}, got {self.demonstrator!r}"
            )
        integer("horizon", 6)
        integer("true_index", 0, none=True)
        integer("participant", 0, none=True)
        integer("draws_per_hypothesis", 1)
        integer("planner_population", 8)
        integer("planner_iterations", 1)
        integer("planner_basis", 2)
        integer("planner_polish", 0)
        if self.feature_scale is None:
            object.__setattr__(self, "feature_scale", SCENES[self.task].feature_scale)
        for name in ("control_hz", "damping", "feature_scale", "motion_noise", "coupling_gain"):
            v = check_real(getattr(self, name), name, nonfinite=ConfigError)
            object.__setattr__(self, name, v)
        for name in ("control_hz", "damping", "feature_scale"):
            if getattr(self, name) <= 0:
                raise ConfigError(f"{name} must be > 0, got {getattr(self, name)}")
        if not 10 <= self.control_hz <= 20:
            raise ConfigError(f"control_hz must be in [10, 20], got {self.control_hz}")
        if self.motion_noise < 0 or self.coupling_gain < 0:
            raise ConfigError("motion_noise and coupling_gain must be >= 0")
        n_h = len(SCENES[self.task].hypothesis_values)
        if self.true_index is not None and self.true_index >= n_h:
            raise ConfigError(f"true_index must be < {n_h}, got {self.true_index}")

    @property
    def dt(self) -> float:
        return 1.0 / self.control_hz


# ---------------------------------------------------------------------------- kinematics


def _rodrigues(w: np.ndarray) -> np.ndarray:
    """``(B, 3, 3)`` rotation matrices ``exp([w]x)`` of ``(B, 3)`` rotation vectors:
    ``cos(th) I + sinc(th) [w]x + (1 - cos th) / th^2 w w^T``."""
    th2 = np.sum(w * w, axis=-1)
    th = np.sqrt(th2)
    small = th < 1e-6
    ths = np.where(small, 1.0, th)
    a = np.where(small, 1.0 - th2 / 6.0, np.sin(ths) / ths)
    b = np.where(small, 0.5 - th2 / 24.0, (1.0 - np.cos(ths)) / ths**2)
    out = (b[:, None, None] * w[:, :, None]) * w[:, None, :]
    aw = a[:, None] * w
    out[:, 0, 1] -= aw[:, 2]
    out[:, 0, 2] += aw[:, 1]
    out[:, 1, 2] -= aw[:, 0]
    out[:, 1, 0] += aw[:, 2]
    out[:, 2, 0] -= aw[:, 1]
    out[:, 2, 1] += aw[:, 0]
    out += np.cos(th)[:, None, None] * np.eye(3)
    return out


def _start_configuration(target: np.ndarray) -> np.ndarray:
    """Joint angles putting the tool at ``target`` pointing straight down (DLS from HOME)."""
    ch = _panda.panda()
    q = _panda.HOME[None].copy()
    down = np.array([[1.0, 0, 0], [0, -1.0, 0], [0, 0, -1.0]])
    for _ in range(200):
        p, rot, jac = ch.jacobian(q)
        e_rot = 0.5 * np.sum(np.cross(rot, down[None], axis=1), axis=-1)
        err = np.concatenate([target - p[0], e_rot[0]])
        if np.max(np.abs(err)) < 1e-12:
            break
        q = np.clip(q + _panda.damped_pinv_step(jac, err[None], 1e-3), ch.lower, ch.upper)
    return q[0]


@dataclass(frozen=True, eq=False)
class _Engine:
    """Integrates a joystick mapping through the Panda's damped pseudo-inverse (batched)."""

    scene: Scene
    params: ArmParams
    robot: bool
    q0: np.ndarray

    def init(self, b: int) -> tuple[np.ndarray, np.ndarray]:
        ch = _panda.panda()
        q = np.tile(self.q0, (b, 1))
        _, rot, _, _ = ch.forward(q[:1])
        return q, np.tile(rot, (b, 1, 1))

    def state(self, q: np.ndarray) -> np.ndarray:
        p, rot, _, _ = _panda.panda().forward(q)
        return np.concatenate([q, p, rot[:, :, 2]], axis=-1)

    def step(
        self, q: np.ndarray, ref: np.ndarray, u: np.ndarray, ctx: np.ndarray, t: int
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """One control step of ``(B, 7)`` joints with ``(B, m)`` inputs: ``(q', ref', state)``
        where ``state`` is the ``(B, 13)`` state *before* the step."""
        ch, p_ = _panda.panda(), self.params
        dt, t_len = p_.dt, p_.horizon
        pos, rot, jac = ch.jacobian(q)
        cmd = self.scene.robot_command if self.robot else self.scene.interface_command
        v, w = cmd(u, pos, ctx, t, t_len, dt)
        e_rot = 0.5 * np.sum(_panda.cross(rot.transpose(0, 2, 1), ref.transpose(0, 2, 1)), axis=1)
        if np.any(w):
            ref = _rodrigues(w * dt) @ ref
        twist = np.concatenate([v, w + _ORIENTATION_GAIN * e_rot], axis=-1)
        qd = _panda.damped_pinv_step(jac, twist, p_.damping)
        over = np.max(np.abs(qd) / ch.velocity, axis=-1, keepdims=True)
        qd = qd / np.maximum(over, 1.0)
        q_new = np.clip(q + dt * qd, ch.lower + _LIMIT_MARGIN, ch.upper - _LIMIT_MARGIN)
        return q_new, ref, np.concatenate([q, pos, rot[:, :, 2]], axis=-1)

    def rollout(self, u: np.ndarray, ctx: np.ndarray) -> np.ndarray:
        """``(B, T, m)`` inputs -> ``(B, T + 1, 13)`` states.

        Rows that share their first t inputs share their first t + 1 states, so each step is
        integrated once per distinct input prefix: a central-
        difference batch (a point and its one-input perturbations) costs about half the
        integrations of its rows (:func:`~choiceset.tasks._prefix.shared_prefix_rollout`).
        Every operation of a step is row by row, so the states are bit for bit those of
        integrating every row on its own.
        """
        b, t_len = u.shape[0], u.shape[1]

        def step(
            state: tuple[np.ndarray, ...], u_t: np.ndarray, t: int
        ) -> tuple[tuple[np.ndarray, ...], np.ndarray]:
            q, ref, row = self.step(state[0], state[1], u_t, ctx, t)
            return (q, ref), row

        return shared_prefix_rollout(
            u, self.init, step, lambda s: self.state(s[0]), np.empty((b, t_len + 1, STATE_DIM))
        )


# ---------------------------------------------------------------------------- the model


def _hat_basis(t_len: int, k: int) -> np.ndarray:
    """``(T, K)`` piecewise-linear hat functions on K evenly spaced knots (a partition of 1)."""
    knots = np.linspace(0.0, t_len - 1.0, k)
    t = np.arange(t_len, dtype=np.float64)[:, None]
    width = knots[1] - knots[0]
    return np.maximum(0.0, 1.0 - np.abs(t - knots[None]) / width)


@dataclass(frozen=True, eq=False)
class ArmModel:
    """What the robot knows about an arm task (implements :class:`~choiceset.tasks.TaskModel`).

    The instance the task hands out (``task.model``) is the person's teleoperation interface:
    m = 2 joystick inputs in [-1, 1]. Its ``robot`` attribute is another :class:`ArmModel`
    (``capability=True``) with the robot's own inputs (``scene.robot_input_dim``) and the same
    features, hypotheses and contexts: BIRL's "any trajectory" set, the planner optima and
    Regret use it (:func:`~choiceset.tasks.robot_model`).

    Shapes: T = ``horizon``, d = 13 (joint angles, tool position, tool z axis), k = 3,
    c = the scene's context size, H = 4.
    """

    params: ArmParams = field(default_factory=ArmParams)
    capability: bool = False
    scene: Scene = field(init=False, repr=False)
    horizon: int = field(init=False)
    input_dim: int = field(init=False)
    state_dim: int = field(init=False, default=STATE_DIM)
    context_dim: int = field(init=False)
    feature_names: tuple[str, ...] = field(init=False)
    hypotheses: np.ndarray = field(init=False, repr=False)
    input_low: np.ndarray = field(init=False, repr=False)
    input_high: np.ndarray = field(init=False, repr=False)
    discrete_inputs: np.ndarray | None = field(init=False, default=None)
    robot: ArmModel | None = field(init=False, default=None, repr=False)
    _interface: ArmModel | None = field(init=False, default=None, repr=False)
    _engine: _Engine = field(init=False, repr=False)
    _basis: np.ndarray = field(init=False, repr=False)
    # _plan_batch's plans by (weights, context, library seeds): deterministic, and asked for
    # again in one participant (the library, BIRL's optima, the response rows, Regret's plans)
    _batches: dict[bytes, np.ndarray] = field(default_factory=dict, init=False, repr=False)

    def __post_init__(self) -> None:
        p = self.params
        if not isinstance(p, ArmParams):
            raise ConfigError("params must be an ArmParams")
        cls = SCENES[p.task]
        scene = cls(gain=p.coupling_gain) if p.task == "coupling" else cls()  # type: ignore[call-arg]
        fix = object.__setattr__
        fix(self, "scene", scene)
        fix(self, "horizon", p.horizon)
        m = scene.robot_input_dim if self.capability else 2
        bound = scene.robot_bound if self.capability else 1.0
        fix(self, "input_dim", m)
        fix(self, "context_dim", scene.context_dim(p.horizon))
        fix(self, "feature_names", tuple(scene.feature_names))
        fix(self, "hypotheses", readonly(scene.hypotheses()))
        fix(self, "input_low", readonly(np.full(m, -bound)))
        fix(self, "input_high", readonly(np.full(m, bound)))
        q0 = readonly(_start_configuration(np.asarray(scene.start)))
        fix(self, "_engine", _Engine(scene, p, self.capability, q0))
        fix(self, "_basis", readonly(_hat_basis(p.horizon, p.planner_basis)))
        if not self.capability:
            robot = ArmModel(p, capability=True)
            fix(robot, "_interface", self)  # the robot knows its own joystick's planner
            fix(self, "robot", robot)

    @property
    def scale(self) -> float:
        """The feature scale in use (``params.feature_scale``)."""
        return float(self.params.feature_scale)  # type: ignore[arg-type]

    # ---------------------------------------------------------------- checks
    def _context(self, context: Any) -> np.ndarray:
        ctx = as_float_array(context, "context", ndim=1)
        self.scene.check_context(ctx, self.horizon)
        return ctx

    def _inputs(self, inputs: Any) -> np.ndarray:
        u = as_float_array(inputs, "inputs")
        if u.ndim != 3 or u.shape[1:] != (self.horizon, self.input_dim):
            raise ShapeError(
                f"inputs must have shape (B, {self.horizon}, {self.input_dim}), got {u.shape}"
            )
        return u

    @property
    def hypothesis_names(self) -> tuple[str, ...]:
        """One name per hypothesis, ``"<feature>=<weight>"`` of the varied feature before
        normalisation (e.g. ``"clearance=0.5"``), for ``truth=``."""
        s = self.scene
        axis = s.feature_names[s.hypothesis_axis]
        return tuple(f"{axis}={float(v)!r}" for v in s.hypothesis_values)

    def sample_contexts(self, n: int, rng: Any) -> np.ndarray:
        """``(n, c)`` episode contexts (see the scene's documentation)."""
        if isinstance(n, bool) or not isinstance(n, int | np.integer) or n < 0:
            raise ConfigError(f"n must be an integer >= 0, got {n!r}")
        return self.scene.sample_contexts(int(n), as_rng(rng), self.params)

    # ---------------------------------------------------------------- dynamics and features
    @single_blas_thread
    def rollout(self, inputs: Any, context: Any) -> np.ndarray:
        """``(B, T, m)`` inputs -> ``(B, T + 1, 13)`` states (joints, tool position, tool z)."""
        ctx = self._context(context)
        u = np.clip(self._inputs(inputs), self.input_low, self.input_high)
        return check_finite_result(self._engine.rollout(u, ctx), "arm rollout")

    def features(self, states: Any, context: Any) -> np.ndarray:
        """``(B, T + 1, 13)`` states -> ``(B, 3)`` features times ``feature_scale``."""
        ctx = self._context(context)
        x = as_float_array(states, "states")
        if x.ndim != 3 or x.shape[1:] != (self.horizon + 1, STATE_DIM):
            raise ShapeError(
                f"states must have shape (B, {self.horizon + 1}, {STATE_DIM}), got {x.shape}"
            )
        phi = self.scene.features(x, ctx, self.horizon, self.params.dt)
        return check_finite_result(self.scale * phi, "arm features")

    def linear_dynamics(self, context: Any) -> None:
        """The arm's dynamics are nonlinear: ``None``."""
        self._context(context)
        return None

    # ---------------------------------------------------------------- planning
    def _smooth(self, coef: np.ndarray) -> np.ndarray:
        """``(N, K, m)`` hat-function coefficients -> ``(N, T, m)`` inputs within the bounds."""
        u = np.einsum("tk,nkm->ntm", self._basis, coef)
        return np.clip(u, self.input_low, self.input_high)

    def _rewards(self, u: np.ndarray, ctx: np.ndarray, thetas: np.ndarray) -> np.ndarray:
        """``(H, N)`` rewards of ``(H, N, T, m)`` inputs, group h under ``thetas[h]``, in one
        batched rollout."""
        h, n = u.shape[:2]
        x = self._engine.rollout(u.reshape(h * n, *u.shape[2:]), ctx)
        phi = self.scene.features(x, ctx, self.horizon, self.params.dt).reshape(h, n, -1)
        return self.scale * np.einsum("hnk,hk->hn", phi, thetas)

    def _cem(
        self, thetas: np.ndarray, ctx: np.ndarray, seeds: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """Cross-entropy search over the hat-function coefficients for H weight vectors at once
        (one batched rollout per round for all of them); ``seeds`` ``(H, S, T, m)`` join the
        first population. Deterministic (a fixed internal seed). Returns the best ``(H, T, m)``
        inputs and their ``(H,)`` rewards."""
        p = self.params
        g = np.random.default_rng(20240601)
        n_h, k, m = thetas.shape[0], p.planner_basis, self.input_dim
        half = float(self.input_high[0])
        mean, std = np.zeros((n_h, k, m)), np.full((n_h, k, m), 0.6 * half)
        n_elite = max(2, p.planner_population // 6)
        best_u, best_r = seeds[:, 0].copy(), np.full(n_h, -np.inf)
        rows = np.arange(n_h)[:, None]
        pinv = np.linalg.pinv(self._basis)  # (K, T): least-squares coefficients of inputs
        for it in range(p.planner_iterations):
            z = g.standard_normal((p.planner_population, k, m))
            coef = mean[:, None] + std[:, None] * z[None]  # (H, P, K, m)
            u = self._smooth(coef.reshape(-1, k, m)).reshape(n_h, -1, self.horizon, m)
            if it == 0:
                u = np.concatenate([seeds, u], axis=1)
                coef = np.concatenate([np.einsum("kt,hstm->hskm", pinv, seeds), coef], axis=1)
            r = self._rewards(u, ctx, thetas)
            i = np.argmax(r, axis=1)
            better = r[np.arange(n_h), i] > best_r
            best_u[better] = u[np.arange(n_h), i][better]
            best_r[better] = r[np.arange(n_h), i][better]
            elite = np.argsort(-r, axis=1, kind="stable")[:, :n_elite]
            ecoef = coef[rows, elite]  # (H, E, K, m)
            mean = ecoef.mean(axis=1)
            std = np.maximum(ecoef.std(axis=1), 0.05 * half)
        return best_u, best_r

    def _polish(
        self, u: np.ndarray, r: np.ndarray, ctx: np.ndarray, thetas: np.ndarray
    ) -> np.ndarray:
        """``planner_polish`` rounds of projected gradient ascent on the full ``(T, m)`` inputs
        of each of the H plans: a central finite-difference gradient (one batched rollout of
        ``2 H T m`` trajectories), then the best of 8 step sizes (one batched
        rollout); a plan whose round does not improve keeps its inputs."""
        n_h, n = u.shape[0], u[0].size
        lo, hi = self.input_low, self.input_high
        h = 1e-4 * float(hi[0])
        e = (h * np.eye(n)).reshape(n, *u.shape[1:])
        steps = float(hi[0]) * 0.5 ** np.arange(1, 9)
        u, r = u.copy(), r.copy()
        for _ in range(self.params.planner_polish):
            plus = np.clip(u[:, None] + e, lo, hi)
            minus = np.clip(u[:, None] - e, lo, hi)
            rr = self._rewards(np.concatenate([plus, minus], axis=1), ctx, thetas)
            delta = (plus - minus).reshape(n_h, n, n).diagonal(axis1=1, axis2=2)
            g = (rr[:, :n] - rr[:, n:]) / np.where(delta > 0, delta, 1.0)
            scale = np.max(np.abs(g), axis=1)
            if not np.any(scale > 0):
                break
            d = (g / np.where(scale > 0, scale, 1.0)[:, None]).reshape(u.shape)
            cand = np.clip(u[:, None] + steps[None, :, None, None] * d[:, None], lo, hi)
            rc = self._rewards(cand, ctx, thetas)
            i = np.argmax(rc, axis=1)
            better = rc[np.arange(n_h), i] > r
            if not np.any(better):
                break
            u[better] = cand[np.arange(n_h), i][better]
            r[better] = rc[np.arange(n_h), i][better]
        return u

    def plan_many(self, weights: Any, context: Any) -> np.ndarray:
        """``(H, T, m)`` plans for ``(H, 3)`` weight vectors, searched together at a fraction
        of the cost of H :meth:`plan` calls (each row at least as good as the other rows'
        plans under its weights)."""
        ctx = self._context(context)
        thetas = as_float_array(weights, "weights", ndim=2)
        if thetas.shape[1] != 3 or thetas.shape[0] == 0:
            raise ShapeError(f"weights must have shape (H, 3) with H >= 1, got {thetas.shape}")
        return self._plan_batch(thetas, ctx)

    def library(self, context: Any) -> np.ndarray:
        """``(H, T, m)`` the plans of the task's hypotheses in this context (cached per
        context): seeds of every later plan, so that a plan for any weights is at least as
        good under them as each hypothesis' plan."""
        ctx = self._context(context)
        return self._plan_batch(np.asarray(self.hypotheses), ctx, use_library=False)

    def _plan_batch(
        self, thetas: np.ndarray, ctx: np.ndarray, use_library: bool = True
    ) -> np.ndarray:
        thetas = np.ascontiguousarray(thetas, dtype=np.float64)
        key = thetas.tobytes() + b"|" + np.ascontiguousarray(ctx).tobytes() + bytes([use_library])
        hit = self._batches.get(key)
        if hit is None:
            hit = self._search_batch(thetas, ctx, use_library)
            hit.setflags(write=False)
            if len(self._batches) >= 1024:
                self._batches.clear()
            self._batches[key] = hit
        return hit.copy()

    @single_blas_thread
    def _search_batch(self, thetas: np.ndarray, ctx: np.ndarray, use_library: bool) -> np.ndarray:
        seeds = [np.zeros((self.horizon, self.input_dim))]
        for axis in range(min(2, self.input_dim)):
            for sign in (-1.0, 1.0):
                s = np.zeros((self.horizon, self.input_dim))
                s[:, axis] = sign
                seeds.append(s)
        if use_library:
            seeds.extend(self.library(ctx))
        seed_arr = np.broadcast_to(np.stack(seeds), (len(thetas), len(seeds), *seeds[0].shape))
        if self._interface is not None:
            iface = self._interface
            plans = iface._plan_batch(thetas, ctx) if use_library else iface.library(ctx)
            joystick = self.scene.embed(plans, ctx)
            seed_arr = np.concatenate([seed_arr, joystick[:, None]], axis=1)
        u, r = self._cem(thetas, ctx, np.ascontiguousarray(seed_arr))
        u = self._polish(u, r, ctx, thetas)
        # every row's plan competes for every row's weights (one rollout of the H plans)
        x = self._engine.rollout(np.clip(u, self.input_low, self.input_high), ctx)
        phi = self.scene.features(x, ctx, self.horizon, self.params.dt)
        best = np.argmax(phi @ thetas.T, axis=0)  # first on ties: a row keeps its own if equal
        own = (phi @ thetas.T)[np.arange(len(thetas)), np.arange(len(thetas))]
        better = (phi @ thetas.T)[best, np.arange(len(thetas))] > own
        u = np.where(better[:, None, None], u[best], u)
        return check_finite_result(np.clip(u, self.input_low, self.input_high), "arm plan")

    def plan(self, weights: Any, context: Any) -> np.ndarray:
        """Best ``(T, m)`` inputs for any reward weights ``(3,)``.

        Cross-entropy search over ``planner_basis`` hat functions per input (population
        ``planner_population``, ``planner_iterations`` rounds, a fixed internal seed), seeded
        with standing still, straight full-deflection pushes and the plans of the task's
        hypotheses in this context (:meth:`library`), then ``planner_polish`` rounds of
        finite-difference gradient ascent on the full inputs. The robot's capability is also
        seeded with its embedding of the interface's plan, so it is never worse than what the
        joystick can do. Deterministic: the same weights and context give the same plan.
        """
        ctx = self._context(context)
        theta = as_float_array(weights, "weights", ndim=1)
        if theta.shape != (3,):
            raise ShapeError(f"weights must have shape (3,), got {theta.shape}")
        return self._plan_batch(theta[None], ctx)[0]

    def random_inputs(self, n: int, context: Any, rng: Any) -> np.ndarray:
        """``(n, T, m)`` broad feasible inputs: random hat-function coefficients, uniform
        within the bounds times a log-uniform amplitude in [0.1, 1], plus white jitter of a
        tenth of that amplitude."""
        self._context(context)
        if isinstance(n, bool) or not isinstance(n, int | np.integer) or n < 0:
            raise ConfigError(f"n must be an integer >= 0, got {n!r}")
        g = as_rng(rng)
        k, m, half = self.params.planner_basis, self.input_dim, float(self.input_high[0])
        amp = np.exp(g.uniform(np.log(0.1), 0.0, size=(int(n), 1, 1))) * half
        coef = amp * g.uniform(-1.0, 1.0, size=(int(n), k, m))
        jitter = 0.1 * amp * g.standard_normal((int(n), self.horizon, m))
        return np.clip(self._smooth(coef) + jitter, self.input_low, self.input_high)

    # ---------------------------------------------------------------- helpers
    def embed(self, inputs: Any, context: Any) -> np.ndarray:
        """The robot-capability inputs reproducing interface inputs ``(..., T, 2)``."""
        if self.capability:
            raise ConfigError("embed maps interface inputs; call it on the interface model")
        return self.scene.embed(as_float_array(inputs, "inputs"), self._context(context))

    def draw(self, ax: Any, context: Any, trajectories: dict[str, Any]) -> None:
        """Report hook: the scene and the tool paths of ``trajectories`` (kind ->
        ``(B, T + 1, 13)`` states); top-down for Constraint and Precision, side view for
        Coupling."""
        self.scene.draw(ax, self._context(context), dict(trajectories))


# ---------------------------------------------------------------------------- participants


@dataclass(frozen=True)
class Participant:
    """How one simulated person teleoperates (drawn from the participant number).

    Attributes:
        speed: how fast they move through their intended path (1 = the planner's pace).
        tremor: standard deviation of their per-step joystick noise (joystick units).
        reaction_steps: how many control steps old the position they react to is.
        gain: fraction of the tracking error they correct per step.
    """

    speed: float
    tremor: float
    reaction_steps: int
    gain: float


NOMINAL = Participant(speed=1.0, tremor=0.05, reaction_steps=2, gain=0.3)


def participant_traits(participant: int | None, task: str) -> Participant:
    """The traits of participant p (``None``: :data:`NOMINAL`), deterministic in ``(p, task)``:
    speed uniform in [0.75, 1.15], tremor uniform in [0.02, 0.12], reaction time 1-3 steps
    (100-300 ms at 10 Hz), tracking gain uniform in [0.2, 0.45]."""
    if participant is None:
        return NOMINAL
    salt = sum(ord(c) * 31**i for i, c in enumerate(task)) % (2**31)
    g = np.random.default_rng([int(participant), salt])
    return Participant(
        speed=float(g.uniform(0.75, 1.15)),
        tremor=float(g.uniform(0.02, 0.12)),
        reaction_steps=int(g.integers(1, 4)),
        gain=float(g.uniform(0.2, 0.45)),
    )


@dataclass(frozen=True, eq=False)
class ArmHuman(HypothesisMajorHuman):
    """A simulated participant (implements :class:`~choiceset.tasks.SimulatedHuman`).

    For each hypothesis the person intends the interface planner's best joystick motion in
    the noise-free context (what they would do with perfect control of *their* joystick),
    and tracks its tool path closed-loop: feedforward of the intended input at their own
    ``speed`` plus ``gain`` times the tracking error they saw ``reaction_steps`` ago (the
    tool's position then against where the intended path was then), plus tremor, clipped
    to the joystick range. The limitation of the task lives in the interface (position only,
    injected noise, coupling), so every run of the person shows it.
    """

    model: ArmModel
    true_weights: np.ndarray
    traits: Participant = NOMINAL
    _plans: dict[bytes, np.ndarray] = field(default_factory=dict, init=False, repr=False)

    def __post_init__(self) -> None:
        w = as_float_array(self.true_weights, "true_weights", ndim=1)
        if w.shape != (3,):
            raise ShapeError(f"true_weights must have shape (3,), got {w.shape}")
        object.__setattr__(self, "true_weights", readonly(w))

    @property
    def params(self) -> ArmParams:
        return self.model.params

    @property
    def true_index(self) -> int:
        p = self.params
        return self.model.scene.true_index() if p.true_index is None else int(p.true_index)

    def intended(self, context: Any) -> tuple[np.ndarray, np.ndarray]:
        """``(H, T, 2)`` intended inputs and ``(H, T + 1, 13)`` their states (cached)."""
        ctx = self.model._context(context)
        key = ctx.tobytes()
        if key not in self._plans:
            if len(self._plans) >= 1024:
                self._plans.clear()
            free = self.model.scene.noise_free(ctx)
            u = self.model.plan_many(self.model.hypotheses, free)
            self._plans[key] = np.concatenate(
                [u.reshape(len(u), -1), self.model.rollout(u, free).reshape(len(u), -1)], -1
            )
        flat = self._plans[key]
        n_u = self.model.horizon * 2
        t1 = self.model.horizon + 1
        return flat[:, :n_u].reshape(-1, self.model.horizon, 2), flat[:, n_u:].reshape(-1, t1, 13)

    @single_blas_thread
    def trajectories(self, context: Any, hypothesis: Any, rng: Any) -> np.ndarray:
        """``(B, T, 2)`` joystick inputs of the person's runs aimed at hypotheses ``(B,)``."""
        g = as_rng(rng)
        ctx = self.model._context(context)
        h = np.asarray(hypothesis, dtype=np.int64).reshape(-1)
        u_int, x_int = self.intended(ctx)
        tr, m = self.traits, self.model
        t_len, b = m.horizon, h.size
        axes = np.asarray(m.scene.joystick)  # (2, 3)
        step_len = m.scene.speed * m.params.dt
        tremor = tr.tremor * g.standard_normal((b, t_len, 2))
        eng = m._engine
        q, ref = eng.init(b)
        seen = np.empty((b, t_len + 1, 3))
        u = np.zeros((b, t_len, 2))
        for t in range(t_len):
            seen[:, t] = _panda.panda().forward(q)[0]
            phase = min(tr.speed * t, t_len - 1.0)
            i0 = int(np.floor(phase))
            i1 = min(i0 + 1, t_len - 1)
            a = phase - i0
            ff = tr.speed * ((1 - a) * u_int[h, i0] + a * u_int[h, i1])
            t_seen = max(t - tr.reaction_steps, 0)
            target = x_int[h, min(round(tr.speed * t_seen), t_len), P]
            fb = tr.gain * ((target - seen[:, t_seen]) @ axes.T) / step_len
            u[:, t] = np.clip(ff + fb + tremor[:, t], -1.0, 1.0)
            q, ref, _ = eng.step(q, ref, u[:, t], ctx, t)
        return u


# ---------------------------------------------------------------------------- factories


def make_arm(task_id: str, **params: Any) -> Task:
    """Build an arm task: validated :class:`ArmParams`, the model (with ``robot``), the person."""
    from .._truth import apply_truth

    p, model, truth = apply_truth(ArmParams, ArmModel, params)
    true = model.scene.true_index() if p.true_index is None else int(p.true_index)
    human = ArmHuman(
        model, readonly(model.hypotheses[true]), participant_traits(p.participant, p.task)
    )
    return Task(
        id=task_id,
        model=model,
        human=human,
        true_index=true,
        sample_contexts=model.sample_contexts,
        params=p.to_dict() if truth is None else {**p.to_dict(), "truth": truth},
    )
