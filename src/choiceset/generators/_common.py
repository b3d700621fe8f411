"""What every generator shares: input checks, feasibility, linearisation, meta (private).

Generators see only a :class:`Demonstration` and a :class:`TaskModel`; this module touches no
attribute outside the TaskModel protocol.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from .._errors import ConfigError, NumericalError, ShapeError
from .._threads import single_blas_thread
from ..tasks._protocol import Demonstration, Rollouts, TaskModel, rollouts

META_COLUMNS = (
    "generator",
    "param_name",
    "param",
    "lam",
    "objective",
    "source_demo",
    "achieved",
    "certificate",
)


def check_demo(demo: Any, model: TaskModel) -> Demonstration:
    if not isinstance(demo, Demonstration):
        raise ConfigError(f"demo must be a choiceset.tasks.Demonstration, got {type(demo)}")
    T, m, d = int(model.horizon), int(model.input_dim), int(model.state_dim)
    if demo.inputs.shape != (T, m):
        raise ShapeError(f"demo inputs have shape {demo.inputs.shape}, the model needs ({T}, {m})")
    if demo.states.shape != (T + 1, d):
        raise ShapeError(
            f"demo states have shape {demo.states.shape}, the model needs ({T + 1}, {d})"
        )
    return demo


def check_source(source: Any) -> int:
    if isinstance(source, bool) or not isinstance(source, int | np.integer):
        raise ConfigError(f"source must be an integer demo index, got {source!r}")
    return int(source)


def bounds(model: TaskModel) -> tuple[np.ndarray, np.ndarray]:
    """Per-step bounds ``(m,)`` of the model, as float arrays."""
    m = int(model.input_dim)
    low = np.broadcast_to(np.asarray(model.input_low, dtype=np.float64), (m,)).copy()
    high = np.broadcast_to(np.asarray(model.input_high, dtype=np.float64), (m,)).copy()
    return low, high


def flat_bounds(model: TaskModel) -> tuple[np.ndarray, np.ndarray]:
    """Bounds tiled to the ``(T m,)`` vec of the inputs."""
    low, high = bounds(model)
    T = int(model.horizon)
    return np.tile(low, T), np.tile(high, T)


def make_feasible(model: TaskModel, U: np.ndarray) -> np.ndarray:
    """Clip ``(B, T, m)`` inputs to the box; snap each u_t to the nearest allowed discrete input.

    Nearest is Euclidean over the rows of ``model.discrete_inputs`` (ties: the first row).
    """
    low, high = bounds(model)
    U = np.clip(np.asarray(U, dtype=np.float64), low, high)
    allowed = model.discrete_inputs
    if allowed is not None:
        A = np.asarray(allowed, dtype=np.float64)
        if A.ndim != 2 or A.shape[1] != U.shape[-1] or A.shape[0] == 0:
            raise ShapeError(f"discrete_inputs must be (A, {U.shape[-1]}), got {A.shape}")
        dist = np.sum((U[..., None, :] - A) ** 2, axis=-1)  # (B, T, A)
        U = A[np.argmin(dist, axis=-1)]
    return U


def linear(model: TaskModel, context: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """The model's affine dynamics ``(G, c0)`` (checked) or ``None`` when g is nonlinear."""
    lin = model.linear_dynamics(context)
    if lin is None:
        return None
    G, c0 = (np.asarray(a, dtype=np.float64) for a in lin)
    T, m, d = int(model.horizon), int(model.input_dim), int(model.state_dim)
    if G.shape != ((T + 1) * d, T * m) or c0.shape != ((T + 1) * d,):
        raise ShapeError(
            f"linear_dynamics must return G ({(T + 1) * d}, {T * m}) and c0 ({(T + 1) * d},), "
            f"got {G.shape} and {c0.shape}"
        )
    if not (np.all(np.isfinite(G)) and np.all(np.isfinite(c0))):
        raise NumericalError("linear_dynamics returned non-finite values")
    return G, c0


def rollout_flat(model: TaskModel, u: np.ndarray, context: np.ndarray) -> np.ndarray:
    """``(B, T m)`` flat inputs -> ``(B, (T + 1) d)`` flat states, one batched call."""
    T, m = int(model.horizon), int(model.input_dim)
    X = model.rollout(u.reshape(-1, T, m), context)
    return np.asarray(X, dtype=np.float64).reshape(u.shape[0], -1)


def jacobian(
    model: TaskModel, u: np.ndarray, context: np.ndarray, step: float
) -> tuple[np.ndarray, np.ndarray]:
    """Central finite-difference Jacobian of vec(g) at flat inputs ``u`` (one batched rollout).

    Returns ``(J, x)``: ``J`` ``((T + 1) d, T m)`` and ``x = vec(g(u))``.
    """
    n = u.size
    h = step * np.maximum(1.0, np.abs(u))
    E = np.diag(h)
    batch = np.concatenate([u[None], u + E, u - E])
    X = rollout_flat(model, batch, context)
    J = (X[1 : n + 1] - X[n + 1 :]).T / (2.0 * h)
    return J, X[0]


@single_blas_thread
def gauss_newton(
    model: TaskModel,
    context: np.ndarray,
    target: np.ndarray,
    u0: np.ndarray,
    subsolve: Callable[[np.ndarray, np.ndarray, np.ndarray, np.ndarray], np.ndarray],
    merit: Callable[[np.ndarray, np.ndarray], np.ndarray],
    iters: int,
    fd_step: float,
) -> tuple[np.ndarray, float]:
    """Minimise a merit over inputs by iterated linearisation of g (Levenberg-Marquardt).

    At each iteration g is linearised around ``u`` (``vec g(v) ~ J v + c0``) and the convex
    subproblem with a proximal term, ``subsolve(G_aug, c0_aug, target_aug, u)`` with
    ``G_aug = [J; sqrt(mu) I]``, ``target_aug = [target; sqrt(mu) u]`` (the same Eq. 5/6 form),
    is solved exactly; the step towards its solution is chosen among 1, 1/2, ..., 1/2^11 by
    evaluating ``merit(states (S, N), inputs (S, n))`` on all of them in one batched rollout.
    mu shrinks after full steps and grows after short ones. Stops when no step improves the
    merit by a relative 1e-12.
    """
    u = u0.copy()
    n = u.size
    cur = float(merit(rollout_flat(model, u[None], context), u[None])[0])
    steps = 0.5 ** np.arange(12)
    mu = None
    eye = np.eye(n)
    for _ in range(iters):
        J, x = jacobian(model, u, context, fd_step)
        if mu is None:
            mu = 1e-4 * max(float(np.sum(J * J)) / n, 1e-12)
        r = np.sqrt(mu)
        u_sub = subsolve(
            np.vstack([J, r * eye]),
            np.concatenate([x - J @ u, np.zeros(n)]),
            np.concatenate([target, r * u]),
            u,
        )
        cand = u + steps[:, None] * (u_sub - u)[None]
        vals = merit(rollout_flat(model, cand, context), cand)
        k = int(np.argmin(vals))
        if not vals[k] < cur - 1e-12 * max(1.0, abs(cur)):
            if mu > 1e12:
                break
            mu *= 16.0
            continue
        u, cur = cand[k], float(vals[k])
        mu = mu / 4.0 if k == 0 else mu * 2.0**k
    return u, cur


def gauss_newton_many(
    model: TaskModel,
    context: np.ndarray,
    target: np.ndarray,
    u0: np.ndarray,
    subsolves: Sequence[Callable[[np.ndarray, np.ndarray, np.ndarray, np.ndarray], np.ndarray]],
    merits: Sequence[Callable[[np.ndarray, np.ndarray], np.ndarray]],
    iters: int,
    fd_step: float,
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`gauss_newton` for P independent problems in lockstep: ``u0`` ``(P, n)``, one
    subproblem solver and one merit per problem; returns ``(U (P, n), merits (P,))``.

    Each problem follows exactly the iterations :func:`gauss_newton` would take on its own (its
    own damping, steps and stopping rule); only the rollouts are shared: per iteration one
    batched rollout evaluates the finite-difference Jacobians of every problem still running
    and one evaluates all their step candidates, so a nonlinear task pays 2 rollout calls per
    iteration instead of 2 P.
    """
    U = np.array(u0, dtype=np.float64, copy=True)
    P, n = U.shape
    if len(subsolves) != P or len(merits) != P:
        raise ShapeError(f"need one subsolve and one merit per problem ({P})")
    X0 = rollout_flat(model, U, context)
    cur = np.array([float(merits[i](X0[i : i + 1], U[i : i + 1])[0]) for i in range(P)])
    steps = 0.5 ** np.arange(12)
    mu: list[float | None] = [None] * P
    running = np.ones(P, dtype=bool)
    eye = np.eye(n)
    for _ in range(iters):
        act = [int(i) for i in np.flatnonzero(running)]
        if not act:
            break
        # one rollout: every running problem's point and its 2n central-difference neighbours
        H = fd_step * np.maximum(1.0, np.abs(U[act]))  # (a, n)
        pts = np.concatenate(
            [
                np.concatenate([U[i][None], U[i] + np.diag(h), U[i] - np.diag(h)])
                for i, h in zip(act, H, strict=True)
            ]
        )
        X = rollout_flat(model, pts, context).reshape(len(act), 2 * n + 1, -1)
        cands = []
        for j, i in enumerate(act):
            J = (X[j, 1 : n + 1] - X[j, n + 1 :]).T / (2.0 * H[j])
            u = U[i]
            if mu[i] is None:
                mu[i] = 1e-4 * max(float(np.sum(J * J)) / n, 1e-12)
            r = np.sqrt(float(mu[i]))  # type: ignore[arg-type]
            u_sub = subsolves[i](
                np.vstack([J, r * eye]),
                np.concatenate([X[j, 0] - J @ u, np.zeros(n)]),
                np.concatenate([target, r * u]),
                u,
            )
            cands.append(u + steps[:, None] * (u_sub - u)[None])
        C = np.concatenate(cands)
        XC = rollout_flat(model, C, context).reshape(len(act), steps.size, -1)
        for j, i in enumerate(act):
            vals = merits[i](XC[j], cands[j])
            k = int(np.argmin(vals))
            m_i = float(mu[i])  # type: ignore[arg-type]
            if not vals[k] < cur[i] - 1e-12 * max(1.0, abs(cur[i])):
                if m_i > 1e12:
                    running[i] = False
                    continue
                mu[i] = m_i * 16.0
                continue
            U[i], cur[i] = cands[j][k], float(vals[k])
            mu[i] = m_i / 4.0 if k == 0 else m_i * 2.0**k
    return U, cur


def build(
    model: TaskModel, demo: Demonstration, U: np.ndarray, columns: dict[str, list[Any]]
) -> Rollouts:
    """The Rollouts of counterfactual inputs ``(B, T, m)`` with their meta columns."""
    meta = {
        "generator": np.asarray(columns["generator"], dtype=object),
        "param_name": np.asarray(columns["param_name"], dtype=object),
        "param": np.asarray(columns["param"], dtype=np.float64),
        "lam": np.asarray(columns["lam"], dtype=np.float64),
        "objective": np.asarray(columns["objective"], dtype=np.float64),
        "source_demo": np.asarray(columns["source_demo"], dtype=np.int64),
        "achieved": np.asarray(columns["achieved"], dtype=np.float64),
        "certificate": np.asarray(columns["certificate"], dtype=np.float64),
    }
    T, m = int(model.horizon), int(model.input_dim)
    U = np.asarray(U, dtype=np.float64).reshape(-1, T, m)
    out = rollouts(model, U, demo.context, **meta)
    if not np.all(np.isfinite(out.features)):
        raise NumericalError("counterfactual features are not finite")
    return out


def empty_columns() -> dict[str, list[Any]]:
    return {k: [] for k in META_COLUMNS}
