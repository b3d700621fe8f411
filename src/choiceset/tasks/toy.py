"""Small reference models implementing :class:`~choiceset.tasks.TaskModel` (no human).

Used by the test suite and the benchmarks, and useful to check a new generator or learner on
problems of any horizon before wiring up a real robot:

- :class:`PointMass`: a 2-D single integrator x_{t+1} = x_t + u_t with box bounds (affine, so
  ``linear_dynamics`` returns ``(G, c0)``); optionally a 3x3 grid of discrete inputs.
- :class:`TanhMass`: the nonlinear x_{t+1} = x_t + tanh(u_t) (``linear_dynamics`` is None).

The context is the start position ``(2,)``; features are the final position and the input
effort (sum of squared steps); hypotheses are the 3x3 identity.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass
class PointMass:
    """2-D single integrator x_{t+1} = x_t + u_t, |u| <= ``bound``; context = start (2,)."""

    horizon: int = 12
    bound: float = 1.0
    discrete: bool = False
    input_dim: int = 2
    state_dim: int = 2
    context_dim: int = 2
    feature_names: tuple[str, ...] = ("x_final", "y_final", "effort")
    hypotheses: np.ndarray = field(default_factory=lambda: np.eye(3))

    @property
    def input_low(self) -> np.ndarray:
        return np.full(2, -self.bound)

    @property
    def input_high(self) -> np.ndarray:
        return np.full(2, self.bound)

    @property
    def discrete_inputs(self) -> np.ndarray | None:
        if not self.discrete:
            return None
        g = np.array([-self.bound, 0.0, self.bound])
        return np.array([[a, b] for a in g for b in g])

    def rollout(self, inputs: np.ndarray, context: np.ndarray) -> np.ndarray:
        u = np.asarray(inputs, dtype=float)
        start = np.broadcast_to(np.asarray(context, float), (u.shape[0], 1, 2))
        return np.concatenate([start, start + np.cumsum(u, axis=1)], axis=1)

    def features(self, states: np.ndarray, context: np.ndarray) -> np.ndarray:
        steps = np.diff(states, axis=1)
        return np.column_stack([states[:, -1, 0], states[:, -1, 1], np.sum(steps**2, (1, 2))])

    def linear_dynamics(self, context: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
        T = self.horizon
        L = np.vstack([np.zeros((1, T)), np.tril(np.ones((T, T)))])
        return np.kron(L, np.eye(2)), np.tile(np.asarray(context, float), T + 1)

    def plan(self, weights: np.ndarray, context: np.ndarray) -> np.ndarray:
        return np.zeros((self.horizon, 2))

    def random_inputs(self, n: int, context: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        return rng.uniform(-self.bound, self.bound, (n, self.horizon, 2))


@dataclass
class TanhMass(PointMass):
    """Nonlinear: x_{t+1} = x_t + tanh(u_t), |u| <= ``bound`` (2); linear_dynamics is None."""

    bound: float = 2.0

    def rollout(self, inputs: np.ndarray, context: np.ndarray) -> np.ndarray:
        return super().rollout(np.tanh(np.asarray(inputs, float)), context)

    def linear_dynamics(self, context: np.ndarray) -> None:
        return None
