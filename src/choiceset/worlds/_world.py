"""Procedurally generated worlds: random affine dynamics, features, hypotheses and a limited person.

A world is drawn from ``SeedSequence(seed, spawn_key=(world,))`` and nothing else, so
``make_world(world=i, seed=s)`` is the same task on every machine. Its parts:

* **Dynamics** (affine, stable): ``x_{t+1} = A x_t + B u_t + c`` with ``d`` in 2..4 state and
  ``m`` in 2..3 input dimensions (``m <= d``), ``|u| <= 1`` per axis, horizon ``T`` in 8..12.
  ``A`` has spectral radius in [0.75, 0.98]. The model's state is ``s_t = (x_t, u_{t-1})``
  (``D = d + m``; the input part of ``s_0`` is 0), so the input effort is a feature of states.
* **Features** (k = 4 or 5, standardised): ``effort`` (always) and a random draw from
  ``goal`` (minus the final distance to a random point), ``clearance`` (time away from a random
  point, a Gaussian bump), ``region`` (time near a random point), ``speed`` (minus the mean
  squared step) and ``progress`` (mean position along a random direction). Each is divided by
  its standard deviation over :meth:`WorldModel.random_inputs` rollouts of calibration contexts
  and multiplied by ``feature_scale``, set so that the robot's plans beat its median random
  trajectory by :data:`PLAN_MARGIN` = 1 nat at beta = 1 (robot-side only).
* **Hypotheses**: H in 4..8 random unit directions in R^k, at least 35 degrees apart
  (rejection sampling): not a one-parameter family. The truth is a random one of them.
* **Context**: the start ``x_0 ~ N(0, I_d)``.
* **The person** (:class:`WorldHuman`, hidden from the robot): one limitation of
  :data:`LIMITATIONS`, drawn per world, with its parameters:

  - ``narrowed``: uses only a random subset of the input axes (the others stay 0);
  - ``coupled``: one joystick of ``m - 1`` axes drives all ``m`` inputs through a random
    mixing matrix (rows of L1 norm 1);
  - ``noise``: execution noise of standard deviation 0.2-0.4 on every input;
  - ``delay``: decides every ``h`` (2 or 3) steps and holds the input in between;
  - ``lookahead``: optimises only the next ``L`` (2 or 3) steps, replanning every ``L - 1``;
  - ``effort``: can push each input only to ``cap`` (0.25-0.5) of its range;
  - ``vision``: does not see a random point (goal, clearance, region) until within a radius of
    it (0.5-1.0), planning without its feature until then, replanning every 3 steps.

  Every person also has a small execution noise (0.03), so their runs of one hypothesis
  differ. Their choice set Xi_H is the limited policy run for every hypothesis,
  ``draws_per_hypothesis`` draws each, hypothesis-major (as the shipped tasks); the
  demonstrator is ``"boltzmann"`` (a Boltzmann-rational pick from Xi_H) or ``"intended"``
  (the paper's person: a draw aimed at the truth whatever beta).

The robot's :class:`WorldModel` holds only the dynamics, features, hypotheses and bounds; the
limitation and the truth live in the person (the honesty rule of :mod:`choiceset.tasks`).
"""

from __future__ import annotations

import functools
import numbers
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .._errors import ConfigError, ShapeError
from .._threads import single_blas_thread
from .._validation import as_float_array, as_rng, check_finite_result
from ..tasks._human import HypothesisMajorHuman
from ..tasks._params import readonly
from ..tasks._registry import Task
from ..tasks._truth import recorded_truth, resolve_truth

__all__ = [
    "FEATURES",
    "LIMITATIONS",
    "Limitation",
    "WorldHuman",
    "WorldModel",
    "make_world",
    "make_world_intended",
    "world_sequence",
]

#: The person's limitations a world draws from (one per world, uniformly).
LIMITATIONS = ("narrowed", "coupled", "noise", "delay", "lookahead", "effort", "vision")
#: The feature kinds; ``effort`` is in every world, 3 or 4 of the others are drawn.
FEATURES = ("effort", "goal", "clearance", "region", "speed", "progress")
_POINT_FEATURES = ("goal", "clearance", "region")
_DEMONSTRATORS = ("boltzmann", "intended")
_BASE_NOISE = 0.03
_MIN_ANGLE = np.deg2rad(35.0)
_GOAL_EPS = 0.01  # smoothing of the goal distance, sqrt(|x - p|^2 + eps)


def world_sequence(world: int, seed: int) -> np.random.SeedSequence:
    """The SeedSequence everything of world ``world`` of benchmark seed ``seed`` comes from."""
    return np.random.SeedSequence(_nonneg(seed, "seed"), spawn_key=(_nonneg(world, "world"),))


def _nonneg(v: Any, name: str) -> int:
    if isinstance(v, bool) or not isinstance(v, numbers.Integral) or v < 0:
        raise ConfigError(f"{name} must be an integer >= 0, got {v!r}")
    return int(v)


# ---------------------------------------------------------------------------- the robot's model
@dataclass(frozen=True, eq=False)
class WorldModel:
    """What the robot knows about a generated world (a :class:`~choiceset.tasks.TaskModel`).

    Attributes:
        a, b, c: ``(d, d)``, ``(d, m)``, ``(d,)`` the affine dynamics of the position part.
        kinds: ``(k,)`` feature kinds (:data:`FEATURES`).
        points: ``(k, d)`` each feature's point (goal / clearance / region) or unit direction
            (progress); zeros for effort and speed.
        widths: ``(k,)`` widths of the clearance / region bumps (1 for the others).
        offsets, scales: ``(k,)`` standardisation of the raw features.
        hypotheses: ``(H, k)`` unit reward directions.
        horizon: T.
        feature_scale: nats per standardised feature unit at beta = 1.
    """

    a: np.ndarray
    b: np.ndarray
    c: np.ndarray
    kinds: tuple[str, ...]
    points: np.ndarray
    widths: np.ndarray
    hypotheses: np.ndarray
    horizon: int
    feature_scale: float = 1.0
    offsets: np.ndarray = field(default_factory=lambda: np.zeros(0))
    scales: np.ndarray = field(default_factory=lambda: np.zeros(0))
    planner_starts: np.ndarray = field(default_factory=lambda: np.zeros((0, 0, 0)))
    discrete_inputs: None = field(init=False, default=None)
    input_low: np.ndarray = field(init=False, repr=False)
    input_high: np.ndarray = field(init=False, repr=False)
    _pow: np.ndarray = field(init=False, repr=False)  # (T+1, D, D) powers of the state matrix
    _imp: np.ndarray = field(init=False, repr=False)  # (T+1, T, D, m) impulse responses
    _drift: np.ndarray = field(init=False, repr=False)  # (T+1, D) response to c
    # plan_many's plans by (weights, context): deterministic, and asked for again by the
    # response generator and BIRL's planner optima in the same context
    _plans: dict[bytes, np.ndarray] = field(init=False, repr=False, default_factory=dict)
    # _roll's matrices per prefix length n (see _matrices)
    _mats: dict[int, tuple[np.ndarray, ...]] = field(init=False, repr=False, default_factory=dict)

    def __post_init__(self) -> None:
        fix = object.__setattr__
        a = as_float_array(self.a, "a", ndim=2)
        b = as_float_array(self.b, "b", ndim=2)
        c = as_float_array(self.c, "c", ndim=1)
        d, m = b.shape
        if a.shape != (d, d) or c.shape != (d,) or m > d:
            raise ShapeError(f"a {a.shape}, b {b.shape}, c {c.shape} do not fit d={d}, m={m}")
        k = len(self.kinds)
        if any(kind not in FEATURES for kind in self.kinds):
            raise ConfigError(f"feature kinds must be in {FEATURES}, got {self.kinds}")
        hyp = as_float_array(self.hypotheses, "hypotheses", ndim=2)
        if hyp.shape[1] != k or as_float_array(self.points, "points", ndim=2).shape != (k, d):
            raise ShapeError("hypotheses must be (H, k) and points (k, d)")
        for name, arr in (("a", a), ("b", b), ("c", c), ("hypotheses", hyp)):
            fix(self, name, readonly(arr))
        fix(self, "points", readonly(self.points))
        fix(self, "widths", readonly(self.widths))
        for name in ("offsets", "scales"):
            v = np.asarray(getattr(self, name), dtype=np.float64)
            fix(
                self,
                name,
                readonly(v if v.size else (np.zeros(k) if name == "offsets" else np.ones(k))),
            )
        fix(self, "kinds", tuple(self.kinds))
        fix(self, "input_low", readonly(-np.ones(m)))
        fix(self, "input_high", readonly(np.ones(m)))
        t_len, dd = int(self.horizon), d + m
        a_aug = np.zeros((dd, dd))
        a_aug[:d, :d] = a
        b_aug = np.vstack([b, np.eye(m)])
        c_aug = np.concatenate([c, np.zeros(m)])
        pw = np.empty((t_len + 1, dd, dd))
        pw[0] = np.eye(dd)
        for t in range(t_len):  # T matrix products, once per world
            pw[t + 1] = a_aug @ pw[t]
        lag = np.arange(t_len + 1)[:, None] - 1 - np.arange(t_len)[None, :]  # t - 1 - s
        resp = np.einsum("lij,jm->lim", pw[: max(t_len, 1)], b_aug)  # (T, D, m): A^l B
        imp = np.where((lag >= 0)[..., None, None], resp[np.clip(lag, 0, t_len - 1)], 0.0)
        drift = np.concatenate([np.zeros((1, dd)), np.cumsum(pw[:t_len] @ c_aug, axis=0)])
        fix(self, "_pow", readonly(pw))
        fix(self, "_imp", readonly(imp))
        fix(self, "_drift", readonly(drift))

    # ---- sizes
    @property
    def input_dim(self) -> int:
        return int(self.b.shape[1])

    @property
    def position_dim(self) -> int:
        return int(self.b.shape[0])

    @property
    def state_dim(self) -> int:
        return self.position_dim + self.input_dim

    @property
    def context_dim(self) -> int:
        return self.position_dim

    @property
    def feature_names(self) -> tuple[str, ...]:
        return tuple(f"{kind}{i}" for i, kind in enumerate(self.kinds))

    def sample_contexts(self, n: int, rng: Any) -> np.ndarray:
        """``(n, d)`` start positions ``x_0 ~ N(0, I)``."""
        n = _nonneg(n, "n")
        return as_rng(rng).standard_normal((n, self.position_dim))

    def _context(self, context: Any) -> np.ndarray:
        ctx = as_float_array(context, "context", ndim=1)
        if ctx.shape != (self.position_dim,):
            raise ShapeError(f"context must be the ({self.position_dim},) start, got {ctx.shape}")
        return np.concatenate([ctx, np.zeros(self.input_dim)])

    # ---- dynamics
    def _matrices(self, n: int) -> tuple[np.ndarray, ...]:
        """``(P, M, M^T)`` of an ``n``-step prefix: ``vec x = P s_0 + M vec u + drift`` with
        ``P`` ``((n + 1) D, D)`` and ``M`` ``((n + 1) D, n m)`` (rows ``(t, i)``, columns
        ``(s, j)``), contiguous and cached per n."""
        hit = self._mats.get(n)
        if hit is None:
            dd, m = self.state_dim, self.input_dim
            p = self._pow[: n + 1].reshape((n + 1) * dd, dd)
            imp = self._imp[: n + 1, :n].transpose(0, 2, 1, 3).reshape((n + 1) * dd, n * m)
            hit = tuple(readonly(np.ascontiguousarray(a)) for a in (p, imp, imp.T))
            self._mats[n] = hit
        return hit

    def _roll(self, s0: np.ndarray, u: np.ndarray) -> np.ndarray:
        """``(B, L + 1, D)`` states of ``(B, L, m)`` inputs from ``(B, D)`` starts (L <= T).

        One matrix-vector product per row (a stacked ``matmul``: each row's states are those
        of rolling it out alone, whatever the batch), about 30x faster than the equivalent
        ``einsum`` at the planner's batch sizes."""
        b, n = u.shape[0], u.shape[1]
        p, imp, _ = self._matrices(n)
        x = (p @ s0[:, :, None]) + (imp @ u.reshape(b, imp.shape[1], 1))  # b may be 0
        return x.reshape(b, n + 1, self.state_dim) + self._drift[: n + 1]

    def rollout(self, inputs: Any, context: Any) -> np.ndarray:
        """``(B, T, m)`` inputs -> ``(B, T + 1, D)`` states ``(x_t, u_{t-1})``."""
        u = as_float_array(inputs, "inputs", ndim=3)
        if u.shape[1:] != (self.horizon, self.input_dim):
            raise ShapeError(
                f"inputs must have shape (B, {self.horizon}, {self.input_dim}), got {u.shape}"
            )
        s0 = self._context(context)
        return self._roll(np.broadcast_to(s0, (u.shape[0], s0.size)), u)

    def linear_dynamics(self, context: Any) -> tuple[np.ndarray, np.ndarray]:
        """``(G, c0)``: vec(states) = G @ vec(inputs) + c0 (row-major)."""
        s0 = self._context(context)
        t1, t_len, dd, m = self.horizon + 1, self.horizon, self.state_dim, self.input_dim
        g = self._imp.transpose(0, 2, 1, 3).reshape(t1 * dd, t_len * m)
        c0 = (np.einsum("tij,j->ti", self._pow, s0) + self._drift).reshape(-1)
        return g.copy(), c0

    # ---- features
    def _raw_and_grad(
        self, s: np.ndarray, weights: np.ndarray | None
    ) -> tuple[np.ndarray, np.ndarray | None]:
        """Raw features ``(B, k)`` of ``(B, n + 1, D)`` states, and when ``weights`` ``(B, k)``
        (already divided by the scales) is given the gradient of ``weights . raw`` w.r.t. the
        states ``(B, n + 1, D)``."""
        d = self.position_dim
        x, u = s[..., :d], s[..., 1:, d:]
        n1 = x.shape[1]
        cols, grad = [], None if weights is None else np.zeros_like(s)
        for i, kind in enumerate(self.kinds):
            p, w = self.points[i], float(self.widths[i])
            wi = np.zeros((1, 1, 1)) if weights is None else weights[:, i][:, None, None]
            if kind == "effort":
                cols.append(-(u * u).sum(axis=-1).sum(axis=-1) / u.shape[1])
                if grad is not None:
                    grad[:, 1:, d:] += wi * (-2.0 * u / u.shape[1])
            elif kind == "goal":
                diff = x[:, -1] - p
                r = np.sqrt((diff * diff).sum(axis=-1) + _GOAL_EPS)
                cols.append(-r)
                if grad is not None:
                    grad[:, -1, :d] += wi[:, 0] * (-diff / r[:, None])
            elif kind in ("clearance", "region"):
                diff = x - p
                bump = np.exp(-(diff * diff).sum(axis=-1) / (2 * w * w))
                sign = -1.0 if kind == "clearance" else 1.0
                cols.append((1.0 if kind == "clearance" else 0.0) + sign * (bump.sum(axis=-1) / n1))
                if grad is not None:
                    grad[..., :d] += wi * (sign * bump[..., None] * (-diff / (w * w)) / n1)
            elif kind == "speed":
                step = x[:, 1:] - x[:, :-1]  # np.diff's own subtraction, without its call
                cols.append(-(step * step).sum(axis=-1).sum(axis=-1) / step.shape[1])
                if grad is not None:
                    g = -2.0 * step / step.shape[1]
                    grad[:, 1:, :d] += wi * g
                    grad[:, :-1, :d] -= wi * g
            else:  # progress
                cols.append((x @ p).sum(axis=-1) / n1)
                if grad is not None:
                    grad[..., :d] += wi * (p / n1)  # broadcast over the steps by +=
        return np.stack(cols, axis=-1), grad

    def features(self, states: Any, context: Any) -> np.ndarray:
        """``(B, T + 1, D)`` states -> ``(B, k)`` standardised features."""
        self._context(context)
        s = as_float_array(states, "states", ndim=3)
        if s.shape[1:] != (self.horizon + 1, self.state_dim):
            raise ShapeError(
                f"states must have shape (B, {self.horizon + 1}, {self.state_dim}), got {s.shape}"
            )
        raw, _ = self._raw_and_grad(s, None)
        out = self.feature_scale * (raw - self.offsets) / self.scales
        return check_finite_result(out, "world features")

    # ---- planning (shared with the person's limited planner)
    def solve(
        self,
        weights: np.ndarray,
        s0: np.ndarray,
        steps: int,
        basis: np.ndarray,
        bound: float,
        starts: np.ndarray,
    ) -> np.ndarray:
        """Best ``(B, steps, m)`` inputs ``u = basis @ v``, ``|v| <= bound``, for B problems.

        Problem b maximises ``weights[b] . Phi`` of the ``steps``-step trajectory from
        ``s0[b]`` (the features evaluated on that partial trajectory). ``basis`` is
        ``(steps * m, n_v)``. The B problems are separable and solved together by L-BFGS-B
        from each of ``starts`` ``(S, n_v)`` (scaled into the bounds); the best start wins per
        problem. Deterministic.
        """
        w = np.asarray(weights, dtype=np.float64) * (self.feature_scale / self.scales)
        n_b, n_v, m = w.shape[0], basis.shape[1], self.input_dim
        imp_t = self._matrices(steps)[2]  # (steps m, (steps + 1) D)

        def unpack(v: np.ndarray) -> np.ndarray:
            return (v.reshape(n_b, n_v) @ basis.T).reshape(n_b, steps, m)

        def objective(v: np.ndarray) -> tuple[float, np.ndarray]:
            u = unpack(v)
            s = self._roll(s0, u)
            raw, gs = self._raw_and_grad(s, w)
            assert gs is not None
            gu = (imp_t @ gs.reshape(n_b, imp_t.shape[1], 1)).reshape(n_b, steps * m)
            return -float(np.sum(raw * w)), -(gu @ basis).reshape(-1)

        best_v, best_r = np.zeros((n_b, n_v)), np.full(n_b, -np.inf)
        for st in starts:
            v0 = np.broadcast_to(np.clip(st, -1, 1) * bound, (n_b, n_v)).reshape(-1)
            res = _minimize()(
                objective,
                v0,
                jac=True,
                method="L-BFGS-B",
                bounds=[(-bound, bound)] * v0.size,
                options={"maxiter": 200, "gtol": 1e-8},
            )
            v = np.clip(res.x.reshape(n_b, n_v), -bound, bound)
            raw, _ = self._raw_and_grad(self._roll(s0, unpack(v.reshape(-1))), None)
            r = np.sum(raw * w, axis=-1)
            with np.errstate(invalid="ignore"):
                thr = best_r + 1e-12 * np.maximum(1.0, np.abs(best_r))
            better = ~np.isfinite(best_r) | (r > thr)
            best_v[better], best_r[better] = v[better], r[better]
        return np.clip(unpack(best_v.reshape(-1)), -1.0, 1.0)

    def _starts(self, n_v: int) -> np.ndarray:
        """Planner starts: zero, then the world's fixed random starts (first ``n_v`` entries)."""
        fixed = self.planner_starts.reshape(self.planner_starts.shape[0], -1)
        if fixed.shape[1] < n_v:
            fixed = np.zeros((0, n_v))
        return np.vstack([np.zeros((1, n_v)), fixed[:, :n_v]])

    @single_blas_thread
    def plan_many(self, weights: Any, context: Any) -> np.ndarray:
        """``(H, T, m)`` the robot's best inputs for each row of ``(H, k)`` weights."""
        w = as_float_array(weights, "weights", ndim=2)
        if w.shape[1] != len(self.kinds):
            raise ShapeError(f"weights must be (H, {len(self.kinds)}), got {w.shape}")
        ctx = self._context(context)
        key = np.ascontiguousarray(w).tobytes() + b"|" + np.ascontiguousarray(ctx).tobytes()
        hit = self._plans.get(key)
        if hit is not None:
            return hit.copy()
        s0 = np.broadcast_to(ctx, (w.shape[0], self.state_dim))
        n = self.horizon * self.input_dim
        u = self.solve(w, s0, self.horizon, np.eye(n), 1.0, self._starts(n))
        u = check_finite_result(u, "world plan")
        if len(self._plans) >= 1024:
            self._plans.clear()
        self._plans[key] = readonly(u.copy())
        return u

    def plan(self, weights: Any, context: Any) -> np.ndarray:
        """Best ``(T, m)`` inputs within ``|u| <= 1`` for reward weights ``(k,)``."""
        w = as_float_array(weights, "weights", ndim=1)
        return self.plan_many(w[None], context)[0]

    def random_inputs(self, n: int, context: Any, rng: Any) -> np.ndarray:
        """``(n, T, m)`` smooth random inputs of many sizes: a random series of 3 harmonics per
        axis, peak log-uniform in [0.05, 1], clipped to the bounds."""
        self._context(context)
        n, g = _nonneg(n, "n"), as_rng(rng)
        t = (np.arange(self.horizon) + 0.5) / self.horizon
        j = np.arange(3)
        basis = np.cos(np.pi * np.outer(t, j))  # (T, 3)
        coef = g.standard_normal((n, 3, self.input_dim)) / (1.0 + j)[None, :, None]
        u = np.einsum("tj,njm->ntm", basis, coef)
        peak = np.max(np.abs(u), axis=(1, 2))
        amp = np.exp(g.uniform(np.log(0.05), 0.0, size=n))
        return np.clip(u * (amp / np.maximum(peak, 1e-12))[:, None, None], -1.0, 1.0)


# ---------------------------------------------------------------------------- the person
@dataclass(frozen=True)
class Limitation:
    """What limits a world's person (hidden from the robot).

    Attributes:
        kind: one of :data:`LIMITATIONS`.
        mixing: ``(m, m_eff)`` the person's joystick -> inputs map (identity, a subset of the
            axes, or a random coupling).
        cap: bound on the joystick axes (1, or 0.25-0.5 for ``effort``).
        hold: the person decides every ``hold`` steps.
        lookahead: steps the person optimises at once (T for a full plan).
        replan: steps executed between two plans (T for one plan).
        noise: standard deviation of the execution noise on every input.
        hidden: index of the feature the person does not see until near its point, or -1.
        radius: the vision radius (``vision`` only).
    """

    kind: str
    mixing: np.ndarray
    cap: float = 1.0
    hold: int = 1
    lookahead: int = 0
    replan: int = 0
    noise: float = _BASE_NOISE
    hidden: int = -1
    radius: float = 0.0

    def to_dict(self) -> dict[str, Any]:
        return {
            "kind": self.kind,
            "mixing": np.asarray(self.mixing).tolist(),
            "cap": self.cap,
            "hold": self.hold,
            "lookahead": self.lookahead,
            "replan": self.replan,
            "noise": self.noise,
            "hidden": self.hidden,
            "radius": self.radius,
        }


@dataclass(frozen=True)
class _HumanParams:
    demonstrator: str
    draws_per_hypothesis: int


@dataclass(frozen=True, eq=False)
class WorldHuman(HypothesisMajorHuman):
    """A world's limited person (a :class:`~choiceset.tasks.SimulatedHuman`)."""

    model: WorldModel
    true_weights: np.ndarray
    limitation: Limitation
    index: int
    human_params: _HumanParams

    @property
    def params(self) -> _HumanParams:
        return self.human_params

    @property
    def true_index(self) -> int:
        return self.index

    def _basis(self, steps: int) -> np.ndarray:
        """``(steps * m, n_v)``: held joystick decisions mapped through the mixing."""
        lim = self.limitation
        n_dec = -(-steps // lim.hold)
        hold = np.zeros((steps, n_dec))
        hold[np.arange(steps), np.arange(steps) // lim.hold] = 1.0
        return np.kron(hold, np.asarray(lim.mixing))  # (steps*m, n_dec*m_eff)

    def trajectories(self, context: Any, hypothesis: Any, rng: Any) -> np.ndarray:
        """``(B, T, m)`` limited runs for hypothesis indices ``(B,)`` (fresh noise)."""
        model, lim = self.model, self.limitation
        g = as_rng(rng)
        h = np.asarray(hypothesis, dtype=np.int64).reshape(-1)
        t_len, m = model.horizon, model.input_dim
        s_start = model._context(context)
        eps = lim.noise * g.standard_normal((h.size, t_len, m))
        w_all = np.asarray(model.hypotheses)[h]
        if lim.lookahead >= t_len and lim.replan >= t_len and lim.hidden < 0:
            # one open-loop plan per distinct hypothesis, executed with noise
            uniq, inv = np.unique(h, return_inverse=True)
            basis = self._basis(t_len)
            s0 = np.broadcast_to(s_start, (uniq.size, s_start.size))
            plan = model.solve(
                np.asarray(model.hypotheses)[uniq],
                s0,
                t_len,
                basis,
                lim.cap,
                self._starts(basis.shape[1]),
            )
            return np.clip(plan[inv] + eps, -1.0, 1.0)
        # closed loop: replan every `replan` steps from the state reached
        u = np.zeros((h.size, t_len, m))
        s = np.broadcast_to(s_start, (h.size, s_start.size)).copy()
        seen = np.zeros(h.size, dtype=bool)
        d = model.position_dim
        t0 = 0
        while t0 < t_len:  # one iteration per replanning time, not per waypoint
            steps = min(lim.lookahead, t_len - t0)
            run = min(lim.replan, t_len - t0)
            w = w_all.copy()
            if lim.hidden >= 0:
                near = np.linalg.norm(s[:, :d] - model.points[lim.hidden], axis=-1)
                seen |= near <= lim.radius
                w[~seen, lim.hidden] = 0.0
            basis = self._basis(steps)
            plan = model.solve(w, s, steps, basis, lim.cap, self._starts(basis.shape[1]))
            u[:, t0 : t0 + run] = np.clip(plan[:, :run] + eps[:, t0 : t0 + run], -1.0, 1.0)
            s = model._roll(s, u[:, t0 : t0 + run])[:, -1]
            t0 += run
        return u

    def _starts(self, n_v: int) -> np.ndarray:
        return self.model._starts(n_v)


# ---------------------------------------------------------------------------- generation
def _hypotheses(g: np.random.Generator, k: int, n_h: int) -> np.ndarray:
    """``(n_h, k)`` unit directions at least :data:`_MIN_ANGLE` apart (rejection sampling)."""
    out: list[np.ndarray] = []
    for _ in range(10_000):
        v = g.standard_normal(k)
        v /= np.linalg.norm(v)
        if all(np.arccos(np.clip(v @ o, -1, 1)) >= _MIN_ANGLE for o in out):
            out.append(v)
            if len(out) == n_h:
                return np.array(out)
    raise ConfigError(f"could not draw {n_h} directions {np.rad2deg(_MIN_ANGLE)} deg apart")


def _dynamics(g: np.random.Generator, d: int, m: int) -> tuple[np.ndarray, ...]:
    q, _ = np.linalg.qr(g.standard_normal((d, d)))
    a = q @ np.diag(g.uniform(0.5, 1.0, d)) @ q.T + 0.3 * g.standard_normal((d, d)) / np.sqrt(d)
    rho = g.uniform(0.75, 0.98)
    a *= rho / max(np.max(np.abs(np.linalg.eigvals(a))), 1e-12)
    b = g.standard_normal((d, m))
    b *= g.uniform(0.25, 0.45) / np.linalg.norm(b, axis=0, keepdims=True)
    c = 0.05 * g.standard_normal(d)
    return a, b, c


def _limitation(g: np.random.Generator, kind: str, model: WorldModel) -> Limitation:
    m, t_len = model.input_dim, model.horizon
    eye = np.eye(m)
    full = dict(lookahead=t_len, replan=t_len)
    if kind == "narrowed":
        keep = np.sort(g.choice(m, size=int(g.integers(1, m)), replace=False))
        return Limitation(kind, eye[:, keep], **full)
    if kind == "coupled":
        mix = g.standard_normal((m, m - 1))
        mix /= np.sum(np.abs(mix), axis=1, keepdims=True)
        return Limitation(kind, mix, **full)
    if kind == "noise":
        return Limitation(kind, eye, noise=float(g.uniform(0.2, 0.4)), **full)
    if kind == "delay":
        return Limitation(kind, eye, hold=int(g.integers(2, 4)), **full)
    if kind == "lookahead":
        look = int(g.integers(2, 4))
        return Limitation(kind, eye, lookahead=look, replan=look - 1)
    if kind == "effort":
        return Limitation(kind, eye, cap=float(g.uniform(0.25, 0.5)), **full)
    pts = [i for i, kd in enumerate(model.kinds) if kd in _POINT_FEATURES]
    if not pts:  # no point to hide: the person sees everything, but replans like one who doesn't
        return Limitation(kind, eye, lookahead=t_len, replan=3)
    return Limitation(
        kind,
        eye,
        lookahead=t_len,
        replan=3,
        hidden=int(g.choice(pts)),
        radius=float(g.uniform(0.5, 1.0)),
    )


def _calibrate(model: WorldModel, g: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Means and standard deviations of the raw features over random rollouts."""
    ctx = model.sample_contexts(32, g)
    raws = []
    for c in ctx:
        u = model.random_inputs(16, c, g)
        s = model.rollout(u, c)
        raws.append(model._raw_and_grad(s, None)[0])
    raw = np.concatenate(raws)
    sd = raw.std(axis=0)
    return raw.mean(axis=0), np.where(sd > 1e-9, sd, 1.0)


#: What the robot's best plan beats a typical random trajectory by, in nats at beta = 1,
#: in the median over hypotheses and calibration contexts (sets ``feature_scale``).
PLAN_MARGIN = 1.0


def _feature_scale(model: WorldModel, g: np.random.Generator) -> float:
    """The ``feature_scale`` at which the robot's plans beat the median random trajectory by
    :data:`PLAN_MARGIN` nats (median over hypotheses and 3 contexts): robot-side only (the
    planner and the random inputs), so beta means the same in every world."""
    gaps = []
    for ctx in model.sample_contexts(3, g):
        rnd = model.features(model.rollout(model.random_inputs(64, ctx, g), ctx), ctx)
        plans = model.plan_many(model.hypotheses, ctx)
        best = model.features(model.rollout(plans, ctx), ctx)
        h = np.asarray(model.hypotheses)
        gaps.append(np.sum(best * h, axis=1) - np.median(rnd @ h.T, axis=0))
    gap = float(np.median(np.concatenate(gaps)))
    return PLAN_MARGIN / gap if gap > 1e-9 else 1.0


@dataclass(frozen=True)
class _Draw:
    model: WorldModel
    limitation: Limitation
    true_index: int


@functools.lru_cache(maxsize=32)
def _draw(world: int, seed: int, limitation: str | None) -> _Draw:
    """Everything random about a world, from :func:`world_sequence` alone (a pure function of
    its arguments with immutable results, so it is cached)."""
    dyn, feat, hyp, lim_ss, cal, starts, truth = world_sequence(world, seed).spawn(7)
    gd = np.random.default_rng(dyn)
    d = int(gd.integers(2, 5))
    m = int(gd.integers(2, min(d, 3) + 1))
    t_len = int(gd.integers(8, 13))
    a, b, c = _dynamics(gd, d, m)
    gf = np.random.default_rng(feat)
    k = int(gf.integers(4, 6))
    others = [f for f in FEATURES if f != "effort"]
    kinds = ("effort", *(others[i] for i in sorted(gf.choice(len(others), k - 1, replace=False))))
    points = np.zeros((k, d))
    widths = np.ones(k)
    for i, kind in enumerate(kinds):
        if kind in _POINT_FEATURES:
            points[i] = gf.normal(0.0, 1.0, d)
            widths[i] = gf.uniform(0.4, 0.8) if kind != "goal" else 1.0
        elif kind == "progress":
            v = gf.standard_normal(d)
            points[i] = v / np.linalg.norm(v)
    gh = np.random.default_rng(hyp)
    hypotheses = _hypotheses(gh, k, int(gh.integers(4, 9)))
    gs = np.random.default_rng(starts)
    n_max = t_len * m
    plan_starts = gs.uniform(-1.0, 1.0, (2, n_max))
    base = WorldModel(
        a, b, c, kinds, points, widths, hypotheses, t_len, 1.0, planner_starts=plan_starts
    )
    g_cal = np.random.default_rng(cal)
    offsets, scales = _calibrate(base, g_cal)
    unit = WorldModel(
        a, b, c, kinds, points, widths, hypotheses, t_len, 1.0, offsets, scales, plan_starts
    )
    model = WorldModel(
        a,
        b,
        c,
        kinds,
        points,
        widths,
        hypotheses,
        t_len,
        _feature_scale(unit, g_cal),
        offsets,
        scales,
        plan_starts,
    )
    gl = np.random.default_rng(lim_ss)
    kind = LIMITATIONS[int(gl.integers(len(LIMITATIONS)))]
    if limitation is not None:
        if limitation not in LIMITATIONS:
            raise ConfigError(
                f"limitation must be one of {', '.join(LIMITATIONS)}, got {limitation!r}"
            )
        kind = limitation
    lim = _limitation(gl, kind, model)
    true = int(np.random.default_rng(truth).integers(hypotheses.shape[0]))
    return _Draw(model, lim, true)


def make_world(
    world: int = 0,
    seed: int = 0,
    demonstrator: str = "boltzmann",
    truth: int | str | None = None,
    limitation: str | None = None,
    draws_per_hypothesis: int = 6,
) -> Task:
    """World ``world`` of benchmark seed ``seed`` as a :class:`~choiceset.tasks.Task`.

    Args:
        world, seed: which world (integers >= 0); the world depends on nothing else.
        demonstrator: ``"boltzmann"`` or ``"intended"`` (the paper's person).
        truth: the true hypothesis (index); ``None`` is the world's random truth.
        limitation: force one of :data:`LIMITATIONS`; ``None`` is the world's random one.
        draws_per_hypothesis: runs of the limited policy per hypothesis in Xi_H.
    """
    if demonstrator not in _DEMONSTRATORS:
        raise ConfigError(
            f"demonstrator must be one of {', '.join(_DEMONSTRATORS)}, got {demonstrator!r}"
        )
    draws = _nonneg(draws_per_hypothesis, "draws_per_hypothesis")
    if draws < 1:
        raise ConfigError("draws_per_hypothesis must be >= 1")
    w = _draw(_nonneg(world, "world"), _nonneg(seed, "seed"), limitation)
    true = w.true_index if truth is None else resolve_truth(w.model, truth)
    human = WorldHuman(
        w.model,
        readonly(w.model.hypotheses[true]),
        w.limitation,
        true,
        _HumanParams(demonstrator, draws),
    )
    params: dict[str, Any] = {"world": int(world), "seed": int(seed), "demonstrator": demonstrator}
    if draws != 6:
        params["draws_per_hypothesis"] = draws
    if limitation is not None:
        params["limitation"] = limitation
    if truth is not None:
        params["truth"] = recorded_truth(truth)
    task_id = "world-intended-v0" if demonstrator == "intended" else "world-v0"
    return Task(task_id, w.model, human, true, w.model.sample_contexts, params)


def make_world_intended(**params: Any) -> Task:
    """:func:`make_world` with the paper's person (``demonstrator="intended"``)."""
    if params.get("demonstrator", "intended") != "intended":
        raise ConfigError("world-intended-v0 has demonstrator='intended'")
    return make_world(**{**params, "demonstrator": "intended"})


def _minimize():  # scipy.optimize costs ~0.5 s to import: only the planners pay for it
    from scipy.optimize import minimize

    return minimize
