"""A task model over waypoint paths: no simulator, no inputs the person never sent (private).

:class:`TrajectoryModel` implements :class:`~choiceset.tasks.TaskModel` for recorded state
trajectories. Every demonstration is resampled to the same ``waypoints`` (a fixed
representation, independent of the recording rate); the *inputs* the generators deform are the
waypoints themselves (after the start), measured from ``origin``::

    context  = x_0                       the start, where the person started (kept)
    inputs   = x_1 .. x_T  -  origin     (T = waypoints - 1 rows of the state dimension d)
    states   = [x_0, origin + inputs]    an affine map: linear_dynamics returns (G, c0)

``input_low`` / ``input_high`` are the state bounds (the Panda's joint limits) minus ``origin``,
so the generators' projection onto the input box keeps every counterfactual inside the limits,
and the affine dynamics give them their exact, fast solvers. Noisy counterfactuals are
waypoint jitter sized by the person's own (waypoint-scale) noise, sparse ones move less far
from ``origin``, consistent ones change less between waypoints (shorter, straighter paths).
"""

from __future__ import annotations

import zlib
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from .._errors import ChoiceSetError, ConfigError, EmptyError, ShapeError
from .._validation import as_matrix
from ..tasks._protocol import Demonstration
from ._features import Feature, shared_kinematics
from ._resample import resample_arc_length, resample_time
from ._trajectory import Trajectory

#: How recordings become the model's fixed number of waypoints.
RESAMPLING: tuple[str, ...] = ("time", "arc_length")


def _vec(x: Any, what: str, d: int | None = None) -> np.ndarray:
    a = np.asarray(x, dtype=np.float64)
    if a.ndim != 1 or (d is not None and a.shape != (d,)):
        raise ShapeError(f"{what} must have shape ({d if d is not None else 'd'},), got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ConfigError(f"{what} must be finite (a trajectory model needs bounded states)")
    a = a.copy()
    a.setflags(write=False)
    return a


@dataclass(frozen=True, eq=False)
class TrajectoryModel:
    """The robot's model of a task whose demonstrations are recorded state paths.

    Attributes:
        waypoints: number of waypoints every path is resampled to (``horizon + 1``, >= 3).
        feature_set: the features Phi (:class:`~choiceset.trajectories.Feature`).
        hypotheses: ``(H, k)`` reward weights to compare.
        lower, upper: ``(d,)`` finite state bounds (joint limits); no counterfactual leaves them.
        origin: ``(d,)`` what an input is measured from (default: the middle of the bounds);
            it must lie inside the bounds.
        state_names: names of the d state columns (checked against recordings when given).
        resample: ``"time"`` (equal time steps, default) or ``"arc_length"`` (equal path
            length) to bring a recording to ``waypoints``.
        tolerance: how far (state units) a recording may lie outside the bounds before it is an
            error; within it, it is clipped onto them.
        upsample: accept recordings with fewer samples than ``waypoints`` (default: refused,
            since interpolated waypoints carry no noise and change the noise level).
        plan_population, plan_iterations, plan_refine, seed: the planner's budget (samples
            per round and rounds of the cross-entropy method, refinement steps) and its seed.
    """

    waypoints: int
    feature_set: tuple[Feature, ...]
    hypotheses: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    origin: np.ndarray | None = None
    state_names: tuple[str, ...] = ()
    resample: str = "time"
    tolerance: float = 1e-3
    upsample: bool = False
    plan_population: int = 64
    plan_iterations: int = 8
    plan_refine: int = 40
    seed: int = 0

    def __post_init__(self) -> None:
        n = self.waypoints
        if isinstance(n, bool) or not isinstance(n, int | np.integer) or int(n) < 3:
            raise ConfigError(f"waypoints must be an integer >= 3, got {n!r}")
        object.__setattr__(self, "waypoints", int(n))
        feats = tuple(self.feature_set)
        if not feats:
            raise EmptyError("a trajectory model needs at least one feature")
        for f in feats:
            if not isinstance(f, Feature):
                raise ConfigError(f"features must be Feature objects, got {type(f).__name__}")
        names = [f.name for f in feats]
        if len(set(names)) != len(names):
            raise ConfigError(f"feature names must be distinct, got {names}")
        object.__setattr__(self, "feature_set", feats)
        low = _vec(self.lower, "lower")
        d = low.shape[0]
        high = _vec(self.upper, "upper", d)
        if np.any(high <= low):
            raise ConfigError("every upper bound must exceed its lower bound")
        origin = 0.5 * (low + high) if self.origin is None else _vec(self.origin, "origin", d)
        if np.any(origin < low) or np.any(origin > high):
            raise ConfigError("origin must lie inside the bounds [lower, upper]")
        origin = np.array(origin)
        origin.setflags(write=False)
        object.__setattr__(self, "lower", low)
        object.__setattr__(self, "upper", high)
        object.__setattr__(self, "origin", origin)
        hyp = as_matrix(self.hypotheses, "hypotheses", width=len(feats))
        hyp = hyp.copy()
        hyp.setflags(write=False)
        object.__setattr__(self, "hypotheses", hyp)
        sn = tuple(self.state_names)
        if sn and len(sn) != d:
            raise ShapeError(f"state_names must name {d} columns, got {len(sn)}")
        object.__setattr__(self, "state_names", sn)
        if self.resample not in RESAMPLING:
            raise ConfigError(f"resample must be one of {RESAMPLING}, got {self.resample!r}")
        if not (np.isfinite(self.tolerance) and self.tolerance >= 0):
            raise ConfigError(f"tolerance must be a finite number >= 0, got {self.tolerance!r}")
        for key, least in (("plan_population", 2), ("plan_iterations", 0), ("plan_refine", 0)):
            v = getattr(self, key)
            if isinstance(v, bool) or not isinstance(v, int) or v < least:
                raise ConfigError(f"{key} must be an integer >= {least}, got {v!r}")

    # -- the TaskModel protocol ---------------------------------------------------------------

    @property
    def offset(self) -> np.ndarray:
        """``origin`` as an array (always set after construction)."""
        assert self.origin is not None
        return self.origin

    @property
    def horizon(self) -> int:
        return self.waypoints - 1

    @property
    def input_dim(self) -> int:
        return int(self.lower.shape[0])

    @property
    def state_dim(self) -> int:
        return int(self.lower.shape[0])

    @property
    def context_dim(self) -> int:
        return int(self.lower.shape[0])

    @property
    def feature_names(self) -> tuple[str, ...]:
        return tuple(f.name for f in self.feature_set)

    @property
    def input_low(self) -> np.ndarray:
        return self.lower - self.offset

    @property
    def input_high(self) -> np.ndarray:
        return self.upper - self.offset

    @property
    def discrete_inputs(self) -> None:
        return None

    def _ctx(self, context: Any) -> np.ndarray:
        c = np.asarray(context, dtype=np.float64)
        if c.shape != (self.state_dim,):
            raise ShapeError(
                f"context (the start) must have shape ({self.state_dim},), got {c.shape}"
            )
        return c

    def rollout(self, inputs: np.ndarray, context: np.ndarray) -> np.ndarray:
        u = np.asarray(inputs, dtype=np.float64)
        T, d = self.horizon, self.state_dim
        if u.ndim != 3 or u.shape[1:] != (T, d):
            raise ShapeError(f"inputs must have shape (B, {T}, {d}), got {u.shape}")
        x = np.empty((u.shape[0], T + 1, d))
        x[:, 0] = self._ctx(context)
        x[:, 1:] = u + self.offset
        return x

    def features(self, states: np.ndarray, context: np.ndarray) -> np.ndarray:
        x = np.asarray(states, dtype=np.float64)
        if x.ndim != 3 or x.shape[1:] != (self.waypoints, self.state_dim):
            raise ShapeError(
                f"states must have shape (B, {self.waypoints}, {self.state_dim}), got {x.shape}"
            )
        with shared_kinematics():  # one forward-kinematics pass for all Panda features
            return np.stack([f(x) for f in self.feature_set], axis=1)

    def linear_dynamics(self, context: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        T, d = self.horizon, self.state_dim
        G = np.zeros(((T + 1) * d, T * d))
        G[d:] = np.eye(T * d)
        c0 = np.concatenate([self._ctx(context), np.tile(self.offset, T)])
        return G, c0

    # -- planning and BIRL's broad set --------------------------------------------------------

    def _basis(self) -> np.ndarray:
        """``(T, K)`` smooth deformations that vanish at the start: sin((k + 1/2) pi s)."""
        T = self.horizon
        s = np.arange(1, T + 1) / T
        k = np.arange(min(5, T))
        return np.sin((k[None, :] + 0.5) * np.pi * s[:, None])

    def _paths(self, coef: np.ndarray, start: np.ndarray) -> np.ndarray:
        """``(P, K, d)`` coefficients -> ``(P, T, d)`` inputs inside the bounds."""
        x = start + np.einsum("tk,pkd->ptd", self._basis(), coef)
        return np.clip(x, self.lower, self.upper) - self.offset

    def plan(self, weights: np.ndarray, context: np.ndarray) -> np.ndarray:
        """Best ``(T, d)`` inputs for reward weights ``(k,)``: the cross-entropy method over
        smooth deformations of the standing-still path (derivative-free, so indicator and count
        features work), deterministic for given weights and start."""
        w = np.asarray(weights, dtype=np.float64)
        if w.shape != (len(self.feature_set),):
            raise ShapeError(f"weights must be {len(self.feature_set)} finite values")
        return self.plan_many(w[None], context)[0]

    def plan_many(self, weights: np.ndarray, context: np.ndarray) -> np.ndarray:
        """:meth:`plan` for ``(H, k)`` weights at once, ``(H, T, d)``: the H searches run in
        lockstep (one feature evaluation per step for all of them); each gives exactly what
        :meth:`plan` gives for its weights.

        Two stages over the coefficients of smooth deformations of standing still: the
        cross-entropy method (``plan_iterations`` rounds of ``plan_population`` samples, the
        best so far always kept), then ``plan_refine`` steps of a local random search around
        the best (``plan_population // 2`` perturbations per step, taken only when one
        improves the reward; the step grows after a success and shrinks after a failure).
        Derivative-free throughout: kinks (a maximum over the path), indicators and counts
        are fine.
        """
        W = np.asarray(weights, dtype=np.float64)
        k = len(self.feature_set)
        if W.ndim != 2 or W.shape[1] != k or not np.all(np.isfinite(W)):
            raise ShapeError(f"weights must be finite (H, {k}), got shape {W.shape}")
        start = self._ctx(context)
        H, P = W.shape[0], self.plan_population
        rngs = [
            np.random.default_rng([int(self.seed), zlib.crc32(w.tobytes() + start.tobytes())])
            for w in W
        ]
        K, d = self._basis().shape[1], self.state_dim
        span = self.upper - self.lower
        best_c = np.zeros((H, K, d))  # standing still
        best_r = self._score(best_c[:, None], start, W)[:, 0]
        mean, sd = best_c.copy(), np.broadcast_to(0.1 * span, (H, K, d)).copy()
        n_elite = max(4, P // 8)
        rows = np.arange(H)
        for _ in range(self.plan_iterations):
            z = np.stack([g.standard_normal((P, K, d)) for g in rngs])  # (H, P, K, d)
            coef = np.concatenate([best_c[:, None], mean[:, None] + sd[:, None] * z], axis=1)
            r = self._score(coef, start, W)  # (H, P + 1)
            order = np.argsort(-r, axis=1, kind="stable")[:, :n_elite]
            best_r, best_c = r[rows, order[:, 0]], coef[rows, order[:, 0]]
            elite = coef[rows[:, None], order]  # (H, E, K, d)
            mean = elite.mean(axis=1)
            sd = elite.std(axis=1) + 1e-3 * span
        scale = np.full(H, 0.05)  # local search: a step size per search, in units of span
        for _ in range(self.plan_refine):
            z = np.stack([g.standard_normal((P // 2, K, d)) for g in rngs])  # (H, L, K, d)
            trial = best_c[:, None] + (scale[:, None, None, None] * span) * z
            r_t = self._score(trial, start, W)
            j = np.argmax(r_t, axis=1)
            better = r_t[rows, j] > best_r + 1e-12 * np.maximum(1.0, np.abs(best_r))
            best_c = np.where(better[:, None, None], trial[rows, j], best_c)
            best_r = np.where(better, r_t[rows, j], best_r)
            scale = np.where(better, scale * 1.5, scale * 0.6)
        return self._paths(best_c, start)

    def _score(self, coef: np.ndarray, start: np.ndarray, W: np.ndarray) -> np.ndarray:
        """``(H, P)`` rewards of ``(H, P, K, d)`` deformation coefficients (row h with W[h])."""
        H, P = coef.shape[:2]
        u = self._paths(coef.reshape(H * P, *coef.shape[2:]), start)
        f = self.features(self.rollout(u, start), start)
        return np.einsum("hpk,hk->hp", f.reshape(H, P, -1), W)

    def random_inputs(self, n: int, context: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """``(n, T, d)`` broad feasible paths from the start: towards a goal drawn uniformly
        inside the bounds, with a random smooth detour, clipped to the bounds."""
        start = self._ctx(context)
        n = int(n)
        T, d = self.horizon, self.state_dim
        goal = rng.uniform(self.lower, self.upper, size=(n, d))
        s = (np.arange(1, T + 1) / T)[None, :, None]
        detour = np.einsum(
            "tk,pkd->ptd",
            self._basis() * np.sin(np.pi * s[0]),
            0.1 * (self.upper - self.lower) * rng.standard_normal((n, self._basis().shape[1], d)),
        )
        x = start + s * (goal - start)[:, None, :] + detour
        return np.clip(x, self.lower, self.upper) - self.offset

    # -- recordings -> demonstrations --------------------------------------------------------

    def demonstration(self, trajectory: Trajectory) -> Demonstration:
        """One recording as a :class:`~choiceset.tasks.Demonstration` of this model: resampled
        to ``waypoints`` (by ``resample``; never up unless ``upsample``), checked against the
        bounds (clipped within ``tolerance``, else a :class:`ConfigError` naming the column)."""
        if not isinstance(trajectory, Trajectory):
            raise ConfigError(f"expected a Trajectory, got {type(trajectory).__name__}")
        if trajectory.state_dim != self.state_dim:
            raise ShapeError(
                f"the recording has {trajectory.state_dim} state columns, the model "
                f"{self.state_dim}"
            )
        default = tuple(f"x{i}" for i in range(trajectory.state_dim))
        if self.state_names and tuple(trajectory.state_names) != default:
            if tuple(trajectory.state_names) != self.state_names:
                raise ConfigError(
                    f"the recording's state columns {list(trajectory.state_names)} are not the "
                    f"model's {list(self.state_names)}"
                )
        if len(trajectory) < self.waypoints and not self.upsample:
            raise ConfigError(
                f"the recording has {len(trajectory)} samples, fewer than the model's "
                f"{self.waypoints} waypoints: resampling up invents straight segments (and the "
                "noise level the generators size their deformations by collapses); use at most "
                f"{len(trajectory)} waypoints, or upsample=True"
            )
        if self.resample == "time":
            r = resample_time(trajectory, self.waypoints)
        else:
            r = resample_arc_length(trajectory, self.waypoints)
        x = r.states
        out = (x < self.lower - self.tolerance) | (x > self.upper + self.tolerance)
        if np.any(out):
            t, j = (int(v[0]) for v in np.nonzero(out))
            name = self.state_names[j] if self.state_names else trajectory.state_names[j]
            raise ConfigError(
                f"the recording leaves the bounds: {name} = {x[t, j]:.6g} at waypoint {t} "
                f"(bounds [{self.lower[j]:.6g}, {self.upper[j]:.6g}], tolerance "
                f"{self.tolerance:g})"
            )
        x = np.clip(x, self.lower, self.upper)
        return Demonstration(x[0], x[1:] - self.offset, x)

    def demonstrations(self, trajectories: Sequence[Trajectory]) -> list[Demonstration]:
        """:meth:`demonstration` of each recording, in order (errors name the recording)."""
        trajs = list(trajectories)
        if not trajs:
            raise EmptyError("no recordings given")
        out = []
        for i, t in enumerate(trajs):
            try:
                out.append(self.demonstration(t))
            except ChoiceSetError as exc:
                src = t.info.get("source", f"recording {i}") if isinstance(t, Trajectory) else i
                raise type(exc)(f"{src}: {exc}") from None
        return out
