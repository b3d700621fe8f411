"""A study plugin: registers a nonlinear toy task (no affine dynamics, no scene builder), so the
study kit's generic renderer and server-side preview are exercised."""

import numpy as np

from choiceset.tasks import Task, register, registered
from choiceset.tasks.toy import TanhMass


def make_toy(horizon: int = 8) -> Task:
    model = TanhMass(horizon=horizon, bound=1.0)

    def contexts(n, rng):
        return np.asarray(rng.uniform(-0.5, 0.5, size=(n, 2)))

    return Task("toy-tanh-v0", model, None, 0, contexts, {"horizon": horizon})  # type: ignore[arg-type]


if "toy-tanh-v0" not in registered():
    register("toy-tanh-v0", make_toy, description="x_{t+1} = x_t + tanh(u_t) (tests)")
