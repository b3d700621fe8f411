"""Lavaworld: a 2-D point mass teleoperated to a goal past a lava point the person sees late.

Dynamics (shared autonomy, affine in the inputs). The robot's autopilot drives the point from
``start`` to ``goal`` so that it arrives after exactly T steps; the joystick input ``u_t`` (m = 2)
adds a steering displacement on top of it::

    x_0 = start,   x_{t+1} = x_t + (goal - x_t) / (T - t) + u_t   (t = 0 .. T-2),   x_T = goal.

So ``U = 0`` is the straight line, every input sequence reaches the goal, and the last input
``u_{T-1}`` has no effect (the autopilot lands on the goal; planners and the human send 0). In
closed form, with the straight line ``s_t = start + (t / T)(goal - start)``::

    x_t = s_t + (T - t) * sum_{s < t, s <= T-2} u_s / (T - 1 - s),

i.e. an input displaces the next waypoint by ``u_s`` and the autopilot steers that displacement
back linearly to zero at the goal. Inputs saturate at ``|u| <= input_max`` per axis.

Features (k = 2, higher is better, both times ``feature_scale``):

* ``smoothness`` = ``-sum_t |x_{t+1} - x_t|^2 / (|goal - start|^2 / T)``: minus the path energy
  in units of the straight line's (the straight line scores ``-feature_scale``);
* ``lava_distance`` = ``mean_t |x_t - lava| / lava_distance_unit`` over the T + 1 waypoints.

Hypotheses ``theta_h = (1, w_h)`` for ``w_h`` in ``lava_weights``; the person's true reward is
``w = true_lava_weight`` (1.0). The context is the lava position, uniform in
``[lava_low, lava_high]^2``.

The simulated person (:class:`LavaworldHuman`) sees the lava only within ``visibility_radius``
of it. Until then they leave the autopilot alone (u = 0, plus input noise); from the first step
at which they have seen it they steer toward the planner's optimal path for their reward,
closing a fraction ``correction_rate`` of the gap to its next waypoint per step::

    u_t = clip(seen_t * correction_rate * (x*_{t+1} - (x_t + (goal - x_t)/(T - t))) + noise_t).

Their choice set Xi_H is that limited policy run for every hypothesis, ``draws_per_hypothesis``
noise draws each. Two demonstrators are built in (``demonstrator``):

* ``"boltzmann"`` (``lavaworld-v0``): a demonstration is a Boltzmann-rational pick from Xi_H
  under the true reward, so beta is the person's rationality and their demonstrations improve
  with it;
* ``"intended"`` (``lavaworld-intended-v0``, the paper's simulated person): the person always
  aims at the true reward (one noise draw of the limited policy for the true hypothesis, a
  member of Xi_H), with ``correction_rate = 0.1``; the demonstrations do not depend on beta,
  which enters only the learner's model of the person.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np

from .._errors import ConfigError, ShapeError
from .._threads import single_blas_thread
from .._validation import (
    as_float_array,
    as_rng,
    check_finite_result,
    check_real,
)
from ._human import HypothesisMajorHuman
from ._params import TaskParams, build_task, readonly
from ._registry import Task

__all__ = [
    "DEMONSTRATORS",
    "LavaworldHuman",
    "LavaworldModel",
    "LavaworldParams",
    "make_lavaworld",
    "make_lavaworld_intended",
]

#: How a Lavaworld demonstration is drawn from the person's choice set (see the module doc).
DEMONSTRATORS = ("boltzmann", "intended")


@dataclass(frozen=True)
class LavaworldParams(TaskParams):
    """Lavaworld configuration; every field has a documented default.

    Attributes:
        horizon: T, number of inputs (T + 1 waypoints). Default 20.
        start: start position. Default (0, 0).
        goal: goal position. Default (1, 1).
        lava_low, lava_high: the lava point is uniform in ``[lava_low, lava_high]^2``.
            Defaults 0.25, 0.75.
        input_max: joystick saturation ``|u| <= input_max`` per axis per step. Default 0.2
            (four times the nominal per-axis speed 0.05 of the straight line).
        lava_weights: the hypotheses' lava weights ``w_h``; ``theta_h = (1, w_h)``.
            Default (0, 0.2, 0.4, 0.6, 0.8, 1.0).
        true_lava_weight: the person's true ``w`` (must be one of ``lava_weights``). Default 1.
        feature_scale: common multiplier of both features, in nats per feature unit at
            ``beta = 1``. Default 100: the best trajectory of the person's choice set then beats
            its median one by about 5 nats under the true reward, so beta = 0.1 is close to
            random and beta = 3 close to rational (see docs/tasks.md).
        lava_distance_unit: length unit of the lava-distance feature. Default 0.3, the scale
            of the lava's sphere of influence (the default visibility radius).
        visibility_radius: the person sees the lava once within this distance. Default 0.3.
        correction_rate: fraction of the gap to the optimal path closed per step once the lava
            has been seen, in (0, 1]. Default 0.3.
        noise_std: standard deviation of the person's per-axis input noise. Default 0.005.
        draws_per_hypothesis: noise draws per hypothesis in the choice set (M = H * draws).
            Default 20.
        planner_detours: amplitudes of the left/right detour starts of the planner (in
            addition to the straight line). Default (0.3,).
        planner_maxiter: L-BFGS-B iteration cap per start. Default 500.
        planner_gtol: L-BFGS-B projected-gradient tolerance. Default 1e-9.
        demonstrator: how a demonstration is drawn from Xi_H: ``"boltzmann"`` (default; a
            Boltzmann-rational pick under the true reward at the experiment's beta) or
            ``"intended"`` (a noise draw of the limited policy aimed at the true reward,
            whatever beta; the paper's simulated person).
    """

    _task: ClassVar[str] = "lavaworld"
    _truth_field: ClassVar[str] = "true_lava_weight"

    horizon: int = 20
    start: tuple[float, float] = (0.0, 0.0)
    goal: tuple[float, float] = (1.0, 1.0)
    lava_low: float = 0.25
    lava_high: float = 0.75
    input_max: float = 0.2
    lava_weights: tuple[float, ...] = (0.0, 0.2, 0.4, 0.6, 0.8, 1.0)
    true_lava_weight: float = 1.0
    feature_scale: float = 100.0
    lava_distance_unit: float = 0.3
    visibility_radius: float = 0.3
    correction_rate: float = 0.3
    noise_std: float = 0.005
    draws_per_hypothesis: int = 20
    planner_detours: tuple[float, ...] = (0.3,)
    planner_maxiter: int = 500
    planner_gtol: float = 1e-9
    demonstrator: str = "boltzmann"

    def __post_init__(self) -> None:
        def real(name: str, value: Any) -> float:
            return check_real(value, name, nonfinite=ConfigError)

        def reals(name: str, value: Any, size: int | None = None) -> tuple[float, ...]:
            if isinstance(value, str | bytes) or not hasattr(value, "__iter__"):
                raise ConfigError(f"{name} must be a sequence of numbers, got {value!r}")
            out = tuple(real(name, v) for v in value)
            if size is not None and len(out) != size:
                raise ConfigError(f"{name} must have {size} entries, got {len(out)}")
            return out

        def integer(name: str, value: Any, minimum: int) -> int:
            if isinstance(value, bool) or not isinstance(value, int | np.integer):
                raise ConfigError(f"{name} must be an integer >= {minimum}, got {value!r}")
            if int(value) < minimum:
                raise ConfigError(f"{name} must be >= {minimum}, got {value}")
            return int(value)

        fix = object.__setattr__
        fix(self, "horizon", integer("horizon", self.horizon, 2))
        fix(self, "start", reals("start", self.start, 2))
        fix(self, "goal", reals("goal", self.goal, 2))
        for name in (
            "lava_low",
            "lava_high",
            "input_max",
            "true_lava_weight",
            "feature_scale",
            "lava_distance_unit",
            "visibility_radius",
            "correction_rate",
            "noise_std",
            "planner_gtol",
        ):
            fix(self, name, real(name, getattr(self, name)))
        fix(self, "lava_weights", reals("lava_weights", self.lava_weights))
        fix(self, "planner_detours", reals("planner_detours", self.planner_detours))
        fix(
            self,
            "draws_per_hypothesis",
            integer("draws_per_hypothesis", self.draws_per_hypothesis, 1),
        )
        fix(self, "planner_maxiter", integer("planner_maxiter", self.planner_maxiter, 1))
        if not isinstance(self.demonstrator, str):
            raise ConfigError(f"demonstrator must be a string, got {self.demonstrator!r}")
        if np.allclose(self.start, self.goal):
            raise ConfigError("start and goal must differ")
        if not self.lava_low < self.lava_high:
            raise ConfigError(f"lava_low ({self.lava_low}) must be < lava_high ({self.lava_high})")
        for name in ("input_max", "feature_scale", "lava_distance_unit", "planner_gtol"):
            if getattr(self, name) <= 0:
                raise ConfigError(f"{name} must be > 0, got {getattr(self, name)}")
        for name in ("visibility_radius", "noise_std"):
            if getattr(self, name) < 0:
                raise ConfigError(f"{name} must be >= 0, got {getattr(self, name)}")
        if not 0 < self.correction_rate <= 1:
            raise ConfigError(f"correction_rate must be in (0, 1], got {self.correction_rate}")
        if not self.lava_weights:
            raise ConfigError("lava_weights must not be empty")
        if len(set(self.lava_weights)) != len(self.lava_weights):
            raise ConfigError(f"lava_weights must be distinct, got {self.lava_weights}")
        if self.true_lava_weight not in self.lava_weights:
            raise ConfigError(
                f"true_lava_weight {self.true_lava_weight} is not one of lava_weights "
                f"{self.lava_weights}"
            )
        if any(a <= 0 for a in self.planner_detours):
            raise ConfigError("planner_detours must be > 0")
        if self.demonstrator not in DEMONSTRATORS:
            raise ConfigError(
                f"demonstrator must be one of {', '.join(DEMONSTRATORS)}, got {self.demonstrator!r}"
            )

    @property
    def true_index(self) -> int:
        return self.lava_weights.index(self.true_lava_weight)

    def truth_value(self, index: int) -> float:
        """``true_lava_weight`` of hypothesis ``index``: ``lava_weights[index]``."""
        return self.lava_weights[int(index)]


@dataclass(frozen=True, eq=False)
class LavaworldModel:
    """What the robot knows about Lavaworld (implements :class:`~choiceset.tasks.TaskModel`).

    Shapes: T = ``horizon`` inputs, m = d = 2, k = 2 features, c = 2 (the lava position),
    H = ``len(lava_weights)`` hypotheses.
    """

    params: LavaworldParams = field(default_factory=LavaworldParams)
    horizon: int = field(init=False)
    input_dim: int = field(init=False, default=2)
    state_dim: int = field(init=False, default=2)
    context_dim: int = field(init=False, default=2)
    feature_names: tuple[str, ...] = field(init=False, default=("smoothness", "lava_distance"))
    hypotheses: np.ndarray = field(init=False, repr=False)
    input_low: np.ndarray = field(init=False, repr=False)
    input_high: np.ndarray = field(init=False, repr=False)
    discrete_inputs: np.ndarray | None = field(init=False, default=None)
    _straight: np.ndarray = field(init=False, repr=False)  # (T+1, 2) the U = 0 trajectory
    _gain: np.ndarray = field(init=False, repr=False)  # (T,) w_s = 1/(T-1-s), 0 for s = T-1
    _decay: np.ndarray = field(init=False, repr=False)  # (T+1,) T - t
    _plan_memo: dict[bytes, np.ndarray] = field(default_factory=dict, init=False, repr=False)

    def __post_init__(self) -> None:
        p = self.params
        if not isinstance(p, LavaworldParams):
            raise ConfigError("params must be a LavaworldParams")
        t_len = p.horizon
        fix = object.__setattr__
        fix(self, "horizon", t_len)
        w = np.asarray(p.lava_weights, dtype=np.float64)
        fix(self, "hypotheses", readonly(np.stack([np.ones_like(w), w], axis=1)))
        fix(self, "input_low", readonly(np.full(2, -p.input_max)))
        fix(self, "input_high", readonly(np.full(2, p.input_max)))
        start, goal = np.asarray(p.start), np.asarray(p.goal)
        frac = np.arange(t_len + 1, dtype=np.float64)[:, None] / t_len
        fix(self, "_straight", readonly(start + frac * (goal - start)))
        gain = np.zeros(t_len)
        gain[:-1] = 1.0 / (t_len - 1 - np.arange(t_len - 1))
        fix(self, "_gain", readonly(gain))
        fix(self, "_decay", readonly(t_len - np.arange(t_len + 1, dtype=np.float64)))

    # ------------------------------------------------------------------ geometry
    @property
    def start(self) -> np.ndarray:
        return self._straight[0]

    @property
    def goal(self) -> np.ndarray:
        return self._straight[-1]

    @property
    def straight_line(self) -> np.ndarray:
        """``(T + 1, 2)`` the trajectory of ``U = 0``."""
        return self._straight

    def _smooth_unit(self) -> float:
        return float(np.sum((self.goal - self.start) ** 2) / self.horizon)

    def _context(self, context: Any) -> np.ndarray:
        ctx = as_float_array(context, "context", ndim=1)
        if ctx.shape != (2,):
            raise ShapeError(f"lavaworld context is the (2,) lava position, got shape {ctx.shape}")
        return ctx

    @property
    def hypothesis_names(self) -> tuple[str, ...]:
        """One name per hypothesis, ``"lava=<w>"`` (e.g. ``"lava=0.4"``), for ``truth=``."""
        return tuple(f"lava={float(w)!r}" for w in self.params.lava_weights)

    def sample_contexts(self, n: int, rng: Any) -> np.ndarray:
        """``(n, 2)`` lava positions, uniform in ``[lava_low, lava_high]^2``."""
        if isinstance(n, bool) or not isinstance(n, int | np.integer) or n < 0:
            raise ConfigError(f"n must be an integer >= 0, got {n!r}")
        g = as_rng(rng)
        return g.uniform(self.params.lava_low, self.params.lava_high, size=(int(n), 2))

    # ------------------------------------------------------------------ dynamics
    def _inputs(self, inputs: Any) -> np.ndarray:
        u = as_float_array(inputs, "inputs")
        if u.ndim not in (2, 3) or u.shape[-2:] != (self.horizon, 2):
            raise ShapeError(f"inputs must have shape (B, {self.horizon}, 2), got {u.shape}")
        return u

    def rollout(self, inputs: Any, context: Any) -> np.ndarray:
        """Dynamics g: ``(B, T, 2)`` inputs -> ``(B, T + 1, 2)`` waypoints (2-D in, 2-D out)."""
        self._context(context)
        return self._rollout(self._inputs(inputs))

    def linear_dynamics(self, context: Any) -> tuple[np.ndarray, np.ndarray]:
        """``(G, c0)``: vec(states) = G @ vec(inputs) + c0, row-major; G is ``(2(T+1), 2T)``."""
        self._context(context)
        t = np.arange(self.horizon + 1)[:, None]
        s = np.arange(self.horizon)[None, :]
        lower = np.where(s < t, self._decay[:, None] * self._gain[None, :], 0.0)
        return np.kron(lower, np.eye(2)), self._straight.reshape(-1).copy()

    def inputs_for(self, states: Any) -> np.ndarray:
        """Inverse dynamics: the ``(..., T, 2)`` inputs whose rollout best matches the waypoints.

        Exact (before saturation) for waypoints that start at ``start`` and end at ``goal``;
        the result is clipped to the input bounds and its last input is 0.
        """
        x = as_float_array(states, "states")
        if x.ndim not in (2, 3) or x.shape[-2:] != (self.horizon + 1, 2):
            raise ShapeError(f"states must have shape (B, {self.horizon + 1}, 2), got {x.shape}")
        e = x - self._straight
        ratio = (self._decay[1:-1] / self._decay[:-2])[:, None]  # (T-t-1)/(T-t), t = 0..T-2
        u = np.zeros((*x.shape[:-2], self.horizon, 2))
        u[..., :-1, :] = e[..., 1:-1, :] - ratio * e[..., :-2, :]
        return np.clip(u, self.input_low, self.input_high)

    # ------------------------------------------------------------------ features
    def _states(self, states: Any) -> np.ndarray:
        x = as_float_array(states, "states")
        if x.ndim not in (2, 3) or x.shape[-1] != 2 or x.shape[-2] != self.horizon + 1:
            raise ShapeError(f"states must have shape (B, {self.horizon + 1}, 2), got {x.shape}")
        return x

    def features(self, states: Any, context: Any) -> np.ndarray:
        """Phi: ``(B, T + 1, 2)`` waypoints -> ``(B, 2)`` (smoothness, lava_distance)."""
        lava = self._context(context)
        x = self._states(states)
        p = self.params
        energy = np.sum(np.diff(x, axis=-2) ** 2, axis=(-2, -1)) / self._smooth_unit()
        dist = np.mean(np.linalg.norm(x - lava, axis=-1), axis=-1) / p.lava_distance_unit
        return check_finite_result(
            p.feature_scale * np.stack([-energy, dist], axis=-1), "lavaworld features"
        )

    def _weights(self, weights: Any) -> np.ndarray:
        theta = as_float_array(weights, "weights", ndim=1)
        if theta.shape != (2,):
            raise ShapeError(f"weights must have shape (2,), got {theta.shape}")
        return theta

    def features_and_grad(
        self, states: Any, context: Any, weights: Any
    ) -> tuple[np.ndarray, np.ndarray]:
        """Reward ``theta . Phi`` ``(B,)`` and its gradient w.r.t. the waypoints ``(B, T+1, 2)``."""
        return self._state_grad(
            self._states(states), self._context(context), self._weights(weights)
        )

    def reward_and_input_grad(
        self, inputs: Any, context: Any, weights: Any
    ) -> tuple[np.ndarray, np.ndarray]:
        """Reward of ``(B, T, 2)`` inputs and its analytic gradient w.r.t. them (``G^T dr/dx``)."""
        u = self._inputs(inputs)
        return self._input_grad(u, self._context(context), self._weights(weights))

    # unchecked kernels (inputs already validated), used in the planner's inner loop
    def _rollout(self, u: np.ndarray) -> np.ndarray:
        z = np.cumsum(u * self._gain[:, None], axis=-2)
        z = np.concatenate([np.zeros_like(z[..., :1, :]), z], axis=-2)
        return self._straight + self._decay[:, None] * z

    def _state_grad(
        self, x: np.ndarray, lava: np.ndarray, theta: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        p = self.params
        a = p.feature_scale * theta[0] / self._smooth_unit()
        b = p.feature_scale * theta[1] / (p.lava_distance_unit * (self.horizon + 1))
        step = np.diff(x, axis=-2)
        rel = x - lava
        norm = np.sqrt(np.sum(rel * rel, axis=-1))
        reward = -a * np.sum(step * step, axis=(-2, -1)) + b * np.sum(norm, axis=-1)
        grad = rel * (b / np.maximum(norm, 1e-12))[..., None]
        grad[..., 1:, :] -= 2 * a * step
        grad[..., :-1, :] += 2 * a * step
        return reward, grad

    def _input_grad(
        self, u: np.ndarray, lava: np.ndarray, theta: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        r, gx = self._state_grad(self._rollout(u), lava, theta)
        # du_s = w_s * sum_{t > s} (T - t) dx_t  (reverse cumulative sum)
        wx = self._decay[:, None] * gx
        tail = np.flip(np.cumsum(np.flip(wx, axis=-2), axis=-2), axis=-2)  # sum_{t' >= t}
        return r, self._gain[:, None] * tail[..., 1:, :]

    # ------------------------------------------------------------------ planning
    def _detour_inputs(self) -> np.ndarray:
        """``(S, T, 2)`` planner starts: straight, and left/right sine detours."""
        d = self.goal - self.start
        normal = np.array([-d[1], d[0]]) / np.linalg.norm(d)
        bump = np.sin(np.pi * np.arange(self.horizon + 1) / self.horizon)[:, None] * normal
        amps = np.asarray(self.params.planner_detours)
        amps = np.concatenate([amps, -amps])
        states = self._straight + amps[:, None, None] * bump
        return np.concatenate([np.zeros((1, self.horizon, 2)), self.inputs_for(states)])

    def plan(self, weights: Any, context: Any) -> np.ndarray:
        """Best ``(T, 2)`` inputs for reward weights ``(2,)`` within the joystick bounds.

        L-BFGS-B on the T - 1 effective inputs with the analytic gradient, from the straight
        line and left/right detours of each ``planner_detours`` amplitude; the best local
        optimum wins (ties keep the earlier start, so the straight line wins when optimal).
        The search is deterministic, so the model keeps its plans by (weights, context): the
        person's planner and BIRL's optima ask for the same ones.
        """
        ctx, theta = self._context(context), self._weights(weights)
        key = theta.tobytes() + ctx.tobytes()
        if key not in self._plan_memo:
            if len(self._plan_memo) >= 4096:
                self._plan_memo.clear()
            self._plan_memo[key] = readonly(self._plan_search(theta, ctx))
        return self._plan_memo[key].copy()

    @single_blas_thread
    def _plan_search(self, theta: np.ndarray, ctx: np.ndarray) -> np.ndarray:
        t_len, p = self.horizon, self.params
        n_free = 2 * (t_len - 1)
        bounds = [(-p.input_max, p.input_max)] * n_free

        def unpack(v: np.ndarray) -> np.ndarray:
            u = np.zeros((t_len, 2))
            u[:-1] = v.reshape(t_len - 1, 2)
            return u

        def objective(v: np.ndarray) -> tuple[float, np.ndarray]:
            r, g = self._input_grad(unpack(v), ctx, theta)
            return -float(r), -g[:-1].reshape(-1)

        best_u: np.ndarray | None = None
        best_r = -np.inf
        for u0 in self._detour_inputs():
            res = _minimize()(
                objective,
                u0[:-1].reshape(-1),
                jac=True,
                method="L-BFGS-B",
                bounds=bounds,
                options={"maxiter": p.planner_maxiter, "gtol": p.planner_gtol, "ftol": 1e-15},
            )
            u = np.clip(unpack(res.x), self.input_low, self.input_high)
            r = float(self._input_grad(u, ctx, theta)[0])
            if best_u is None or r > best_r + 1e-12 * max(1.0, abs(best_r)):
                best_u, best_r = u, r
        assert best_u is not None  # the straight-line start is always tried first
        return check_finite_result(best_u, "lavaworld plan")

    def random_inputs(self, n: int, context: Any, rng: Any) -> np.ndarray:
        """``(n, T, 2)`` broad feasible inputs: smooth random detours of many shapes and sizes.

        Each trajectory is the straight line plus a random 2-D sine series (up to 4 harmonics
        with random decay) whose peak displacement is log-uniform in [0.01, 0.8]; its inputs
        come from :meth:`inputs_for` (clipped to the bounds, so every one reaches the goal).
        """
        self._context(context)
        if isinstance(n, bool) or not isinstance(n, int | np.integer) or n < 0:
            raise ConfigError(f"n must be an integer >= 0, got {n!r}")
        g = as_rng(rng)
        n, t_len, harmonics = int(n), self.horizon, 4
        j = np.arange(1, harmonics + 1, dtype=np.float64)
        decay = g.uniform(0.0, 2.0, size=(n, 1, 1))
        coef = g.standard_normal((n, harmonics, 2)) / j[None, :, None] ** decay
        basis = np.sin(np.pi * np.outer(np.arange(t_len + 1), j) / t_len)  # (T+1, J)
        dev = np.einsum("tj,njd->ntd", basis, coef)
        peak = np.max(np.linalg.norm(dev, axis=-1), axis=-1)
        amp = np.exp(g.uniform(np.log(0.01), np.log(0.8), size=n))
        dev *= (amp / np.maximum(peak, 1e-12))[:, None, None]
        return self.inputs_for(self._straight + dev)


@dataclass(frozen=True, eq=False)
class LavaworldHuman(HypothesisMajorHuman):
    """The limited simulated person (implements :class:`~choiceset.tasks.SimulatedHuman`).

    Holds the true weights and a reference to the model (to plan what they would do if they
    saw everything); the model never references the human. Optimal plans are cached per
    context (they are deterministic).

    Attributes:
        model: the task model.
        true_weights: ``(2,)`` the person's reward weights theta*.
    """

    model: LavaworldModel
    true_weights: np.ndarray
    _plans: dict[bytes, np.ndarray] = field(default_factory=dict, init=False, repr=False)

    def __post_init__(self) -> None:
        w = as_float_array(self.true_weights, "true_weights", ndim=1)
        if w.shape != (2,):
            raise ShapeError(f"true_weights must have shape (2,), got {w.shape}")
        object.__setattr__(self, "true_weights", readonly(w))

    @property
    def params(self) -> LavaworldParams:
        return self.model.params

    def optimal_states(self, context: Any) -> np.ndarray:
        """``(H, T + 1, 2)`` the planner's optimal trajectory for every hypothesis (cached)."""
        ctx = self.model._context(context)
        key = ctx.tobytes()
        if key not in self._plans:
            if len(self._plans) >= 4096:
                self._plans.clear()
            u = np.stack([self.model.plan(w, ctx) for w in self.model.hypotheses])
            self._plans[key] = readonly(self.model.rollout(u, ctx))
        return self._plans[key]

    def policy(self, context: Any, targets: Any, noise: Any) -> np.ndarray:
        """The limited policy, vectorised over B trajectories.

        Args:
            context: ``(2,)`` lava position.
            targets: ``(B, T + 1, 2)`` the optimal path each run would steer toward.
            noise: ``(B, T, 2)`` input noise (already scaled).

        Returns:
            ``(B, T, 2)`` inputs (the loop is over the T time steps, the closed-loop
            visibility rule being sequential; trajectories are processed together).
        """
        lava = self.model._context(context)
        p, m = self.params, self.model
        tgt = as_float_array(targets, "targets", ndim=3)
        eps = as_float_array(noise, "noise", ndim=3)
        b, t_len = tgt.shape[0], m.horizon
        if tgt.shape != (b, t_len + 1, 2) or eps.shape != (b, t_len, 2):
            raise ShapeError("targets must be (B, T+1, 2) and noise (B, T, 2)")
        u = np.zeros((b, t_len, 2))
        x = np.broadcast_to(m.start, (b, 2)).copy()
        seen = np.zeros(b, dtype=bool)
        goal = m.goal
        for t in range(t_len - 1):
            seen |= np.linalg.norm(x - lava, axis=-1) <= p.visibility_radius
            auto = x + (goal - x) / (t_len - t)
            steer = np.where(seen[:, None], p.correction_rate * (tgt[:, t + 1] - auto), 0.0)
            u[:, t] = np.clip(steer + eps[:, t], m.input_low, m.input_high)
            x = auto + u[:, t]
        return u

    def trajectories(self, context: Any, hypothesis: Any, rng: Any) -> np.ndarray:
        """``(B, T, 2)`` limited-policy inputs for hypothesis indices ``(B,)``, fresh noise."""
        g = as_rng(rng)
        h = np.asarray(hypothesis, dtype=np.int64).reshape(-1)
        targets = self.optimal_states(context)[h]
        noise = self.params.noise_std * g.standard_normal((h.size, self.model.horizon, 2))
        return self.policy(context, targets, noise)

    @property
    def true_index(self) -> int:
        return self.params.true_index


def make_lavaworld(**params: Any) -> Task:
    """Make the Lavaworld task; keyword arguments override :class:`LavaworldParams` defaults."""
    return _make(params, "lavaworld-v0")


#: Defaults of ``lavaworld-intended-v0`` that differ from :class:`LavaworldParams`'.
INTENDED_DEFAULTS: dict[str, Any] = {"demonstrator": "intended", "correction_rate": 0.1}


def make_lavaworld_intended(**params: Any) -> Task:
    """Lavaworld with the paper's simulated person: aims at the true reward whatever beta,
    blends toward the optimum by 0.1 per step once the lava is seen (``INTENDED_DEFAULTS``;
    keyword arguments override them)."""
    return _make({**INTENDED_DEFAULTS, **params}, "lavaworld-intended-v0")


def _make(params: dict[str, Any], task_id: str) -> Task:
    return build_task(task_id, LavaworldParams, LavaworldModel, LavaworldHuman, params)


def _minimize():  # scipy.optimize costs ~0.5 s to import: only the planners pay for it
    from scipy.optimize import minimize

    return minimize
