"""A complete custom task in 100 lines: a 1-D reach with a person who holds inputs steady.

Run it:  python docs/examples/custom_task.py
Learn on it with every learner:  choiceset run docs/examples/custom_task_spec.toml
(the spec names this file as a plugin; importing it registers the task "reach-v0").
The robot moves along a line, x_{t+1} = x_t + u_t with |u_t| <= 1, from 0 toward a target c (the
context). Reward features: (-effort, -miss) = (-sum u_t^2, -(x_T - c)^2); hypotheses weigh the
miss by w in {0.1, 1, 10}. The person can only hold one constant input (a limitation the robot
does not know), so their choice set is the constant sequences, plus a little noise.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import minimize

from choiceset.tasks import Task, make, register, resolve_truth


class ReachModel:  # implements choiceset.tasks.TaskModel: what the robot knows
    def __init__(self, horizon: int = 5) -> None:
        self.horizon, self.input_dim, self.state_dim, self.context_dim = horizon, 1, 1, 1
        self.feature_names = ("effort", "miss")
        self.hypotheses = np.array([[1.0, 0.1], [1.0, 1.0], [1.0, 10.0]])  # (H, k)
        self.hypothesis_names = ("w=0.1", "w=1", "w=10")  # optional: make(id, truth="w=1")
        self.input_low, self.input_high = np.array([-1.0]), np.array([1.0])  # (m,) bounds
        self.discrete_inputs = None  # continuous inputs

    def rollout(self, inputs, context):  # (B, T, 1) -> (B, T + 1, 1)
        u = np.asarray(inputs, dtype=np.float64)
        return np.concatenate([np.zeros_like(u[:, :1]), np.cumsum(u, axis=1)], axis=1)

    def features(self, states, context):  # (B, T + 1, 1) -> (B, 2)
        x = np.asarray(states, dtype=np.float64)[..., 0]
        effort = np.sum(np.diff(x, axis=-1) ** 2, axis=-1)
        return np.stack([-effort, -((x[:, -1] - context[0]) ** 2)], axis=-1)

    def linear_dynamics(self, context):  # vec(states) = G @ vec(inputs) + c0
        g = np.tril(np.ones((self.horizon + 1, self.horizon)), k=-1)
        return g, np.zeros(self.horizon + 1)

    def plan(self, weights, context):  # best (T, 1) inputs for weights (k,)
        def loss(v):
            x = self.rollout(v.reshape(1, -1, 1), context)
            return -float(self.features(x, context)[0] @ weights)

        bounds = [(self.input_low[0], self.input_high[0])] * self.horizon
        res = minimize(loss, np.zeros(self.horizon), method="L-BFGS-B", bounds=bounds)
        return res.x.reshape(self.horizon, 1)

    def random_inputs(self, n, context, rng):  # (n, T, 1) broad, within bounds
        return rng.uniform(self.input_low[0], self.input_high[0], size=(n, self.horizon, 1))


@dataclass(frozen=True, eq=False)
class SteadyHuman:  # implements choiceset.tasks.SimulatedHuman; the robot never sees it
    model: ReachModel
    true_weights: np.ndarray
    levels: int = 11  # constant inputs in [-1, 1] this person can hold
    noise: float = 0.01

    def choice_set(self, context, rng):  # (M, T, 1)
        steady = np.linspace(-1.0, 1.0, self.levels)[:, None, None]
        u = steady + self.noise * rng.standard_normal((self.levels, self.model.horizon, 1))
        return np.clip(u, self.model.input_low, self.model.input_high)

    def demonstrate(self, context, rationality, rng):  # (T, 1), Boltzmann-rational pick
        xi_h = self.choice_set(context, rng)
        r = self.model.features(self.model.rollout(xi_h, context), context) @ self.true_weights
        z = rationality * (r - r.max())
        return xi_h[rng.choice(len(r), p=np.exp(z) / np.exp(z).sum())]


def make_reach(true_index: int = 2, truth: int | str | None = None) -> Task:
    model = ReachModel()
    if truth is not None:  # make("reach-v0", truth=h): by index or hypothesis name
        true_index = resolve_truth(model, truth)
    params = {"true_index": true_index, **({} if truth is None else {"truth": truth})}
    human = SteadyHuman(model, model.hypotheses[true_index])

    def sample_contexts(n, rng):  # (n, c): the target position
        return rng.uniform(1.0, 3.0, size=(n, 1))

    return Task("reach-v0", model, human, true_index, sample_contexts, params)


# Register the factory itself. Idempotent: a spec plugin is imported again by every worker
# process, and importing it twice is not an error. (An import path works too, and defers the
# import until the task is made: register("reach-v0", "mypkg.tasks:make_reach").)
register("reach-v0", make_reach)

if __name__ == "__main__":
    task = make("reach-v0")
    rng = np.random.default_rng(0)
    ctx = task.sample_contexts(1, rng)[0]
    demo = task.human.demonstrate(ctx, 5.0, rng)
    print("target", ctx, "demo ends at", task.model.rollout(demo[None], ctx)[0, -1])
    print("robot's plan for the true reward", task.model.plan(task.true_weights, ctx).ravel())
