"""The learning-only task contract: what learners other than Ideal need of a model (private).

:func:`check_learning_task` checks a :class:`~choiceset.tasks.TaskModel` alone: no simulated
person, true reward index or context sampler. ``choiceset check-task`` runs it.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from .._errors import ConfigError
from ..tasks._protocol import Demonstration, TaskModel


def _fail(what: str) -> ConfigError:
    return ConfigError(f"learning-only contract: {what}")


def _inside(u: np.ndarray, low: np.ndarray, high: np.ndarray, tol: float = 1e-9) -> bool:
    return bool(np.all(u >= low - tol) and np.all(u <= high + tol))


def check_learning_task(
    model: Any, context: Any = None, *, seed: int = 0, generators: bool = True
) -> list[str]:
    """Check ``model`` as the learners use it; return one line per check that passed.

    ``context`` defaults to ``model.origin`` (a :class:`TrajectoryModel`'s start) or zeros.
    Raises :class:`~choiceset.ConfigError` naming the first broken rule: protocol members,
    shapes, finiteness, random inputs and plans inside the input bounds, ``rollout`` agreeing
    with ``linear_dynamics``, and (``generators=True``) every counterfactual of the shipped
    generators inside the input bounds.
    """
    if not isinstance(model, TaskModel):
        raise _fail(f"a {type(model).__name__} does not implement the TaskModel protocol")
    lines = []
    try:
        T, m, d, c = (int(v) for v in (model.horizon, model.input_dim, model.state_dim,
                                       model.context_dim))  # fmt: skip
    except (TypeError, ValueError) as exc:
        raise _fail(f"horizon, input_dim, state_dim, context_dim: not integers ({exc})") from None
    if min(T, m, d) < 1 or c < 0:
        raise _fail(f"sizes must be positive: horizon {T}, input_dim {m}, state_dim {d}")
    names = tuple(model.feature_names)
    hyps = np.asarray(model.hypotheses, dtype=np.float64)
    k = len(names)
    if hyps.ndim != 2 or hyps.shape[0] < 1 or hyps.shape[1] != k:
        raise _fail(f"hypotheses must be (H >= 1, {k}), got {hyps.shape}")
    if not np.all(np.isfinite(hyps)):
        raise _fail("hypotheses must be finite")
    low = np.broadcast_to(np.asarray(model.input_low, dtype=np.float64), (m,))
    high = np.broadcast_to(np.asarray(model.input_high, dtype=np.float64), (m,))
    if np.any(low > high):
        raise _fail("input_low must not exceed input_high")
    lines.append(f"protocol: T={T}, m={m}, d={d}, c={c}, {k} features, {hyps.shape[0]} hypotheses")
    if context is None:
        context = getattr(model, "origin", None) if c == d else None
        context = np.zeros(c) if context is None else context
    ctx = np.asarray(context, dtype=np.float64)
    if ctx.shape != (c,):
        raise _fail(f"context must have shape ({c},), got {ctx.shape}")
    rng = np.random.default_rng(seed)
    u = np.asarray(model.random_inputs(4, ctx, rng), dtype=np.float64)
    if u.shape != (4, T, m) or not np.all(np.isfinite(u)):
        raise _fail(f"random_inputs(4) must be finite (4, {T}, {m}), got {u.shape}")
    if not _inside(u, low, high):
        raise _fail("random_inputs leave the input bounds")
    again = np.asarray(model.random_inputs(4, ctx, np.random.default_rng(seed)))
    if not np.array_equal(u, again):
        raise _fail("random_inputs is not reproducible for the same Generator seed")
    x = np.asarray(model.rollout(u, ctx), dtype=np.float64)
    if x.shape != (4, T + 1, d) or not np.all(np.isfinite(x)):
        raise _fail(f"rollout must give finite (4, {T + 1}, {d}) states, got {x.shape}")
    f = np.asarray(model.features(x, ctx), dtype=np.float64)
    if f.shape != (4, k) or not np.all(np.isfinite(f)):
        raise _fail(f"features must give finite (4, {k}) values, got {f.shape}")
    lines.append("random_inputs, rollout, features: shapes, finiteness, bounds, reproducible")
    lin = model.linear_dynamics(ctx)
    if lin is not None:
        G, c0 = (np.asarray(a, dtype=np.float64) for a in lin)
        if G.shape != ((T + 1) * d, T * m) or c0.shape != ((T + 1) * d,):
            raise _fail(f"linear_dynamics shapes {G.shape}, {c0.shape}")
        pred = u.reshape(4, -1) @ G.T + c0
        if not np.allclose(pred, x.reshape(4, -1), atol=1e-9, rtol=1e-9):
            raise _fail("linear_dynamics disagrees with rollout")
        lines.append("linear_dynamics: agrees with rollout")
    for i, w in enumerate(hyps):
        p = np.asarray(model.plan(w, ctx), dtype=np.float64)
        if p.shape != (T, m) or not np.all(np.isfinite(p)):
            raise _fail(f"plan(hypothesis {i}) must be finite ({T}, {m}), got {p.shape}")
        if not _inside(p, low, high):
            raise _fail(f"plan(hypothesis {i}) leaves the input bounds")
    lines.append(f"plan: {hyps.shape[0]} plans inside the input bounds")
    if generators:
        from ..generators import KINDS, generate_counterfactuals

        demo = Demonstration(ctx, u[0], x[0])
        r = generate_counterfactuals(demo, model, np.random.default_rng(seed), kinds=KINDS)
        if not _inside(r.inputs, low, high):
            raise _fail("a counterfactual leaves the input bounds")
        lines.append(f"generators {', '.join(KINDS)}: {len(r)} counterfactuals inside the bounds")
    return lines
