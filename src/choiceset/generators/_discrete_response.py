"""Response counterfactuals on a discrete interface: the demonstration as this person would
have made it for each other hypothesis, at their own decision times, with their own slips
(private).

A person with a few buttons reacts at the speed they can: they re-decide only now and then
and hold the button in between, and now and then a decision is not the one they meant. An
alternative that presses the right button at every step is done faster than the person can
and beats the demonstration under their own reward. Instead, from the demonstration alone:

1. **The decision clock.** Every change of the demonstrated input is a decision, so the
   decision steps contain every switching step (before the states stop moving: an ended
   episode is absorbing and its inputs do nothing). The clock is the *slowest* one that
   explains them: the largest period ``k <= T`` such that every switching step has the same
   residue ``r`` modulo k; decisions are then taken at ``t = 0`` and at every ``t`` with
   ``t % k == r``. A slower clock could not have produced the demonstration; a faster one
   would credit the person with reactions they never showed.
2. **The aim.** The robot's own closed-loop decision for every hypothesis, evaluated at the
   states the demonstration reached at its decision steps (``model.decisions`` when the
   model offers it, else the open-loop plan's input at that step; the model is given the
   demonstrated inputs too, so that it can keep a choice the interface makes the person take,
   such as Swarm's car). The aim ``h_hat`` is the
   hypothesis whose decisions agree with the demonstrated inputs at the most decision steps;
   every hypothesis tied with it explains the demonstration as well and gets no row, and
   with ``min_evidence`` > 0 only hypotheses the decisions reject as the aim by that many
   nats get one (:func:`aim_evidence`).
3. **The slips.** The decision steps at which the demonstration differs from ``h_hat``'s
   decision are the person's slips; they are kept: at those steps every counterfactual sends
   the demonstrated input.
4. **Counterfactuals.** For every other hypothesis ``h``: the robot's decisions for h, taken
   only on the person's clock and held in between, with the demonstration's slips, run closed
   loop (``model.run_decisions`` when the model offers it, else the plan's inputs on the
   clock, rolled out). Rows equal to the demonstration and repeated rows are dropped.

Only the demonstration and the robot's model are used (its planner, or its optional
``decisions`` / ``run_decisions``), never the simulated person.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np

from .._errors import NonFiniteError, ShapeError
from ..tasks._protocol import Demonstration, TaskModel
from . import _common as C
from ._config import ResponseConfig


class DecisionClock(NamedTuple):
    """The slowest decision clock that explains a demonstration's switches.

    Attributes:
        hold: the period k (steps between decisions).
        phase: the residue r: decisions at ``t = 0`` and every ``t`` with ``t % k == r``.
        due: ``(T,)`` bool, the decision steps.
    """

    hold: int
    phase: int
    due: np.ndarray


def decision_clock(inputs: Any, until: int | None = None) -> DecisionClock:
    """The largest period ``k <= T`` at which all switching steps of ``(T, m)`` inputs before
    step ``until`` (default T) share one residue; a demonstration without a switch there is
    one decision (at ``t = 0``)."""
    u = np.asarray(inputs)
    if u.ndim != 2:
        raise ShapeError(f"inputs must have shape (T, m), got {u.shape}")
    T = u.shape[0]
    end = T if until is None else int(until)
    switches = np.flatnonzero(np.any(u[1:end] != u[: max(0, end - 1)], axis=1)) + 1
    t = np.arange(T)
    if switches.size == 0:
        return DecisionClock(T, 0, t == 0)
    for k in range(T, 0, -1):
        r = switches % k
        if np.all(r == r[0]):
            return DecisionClock(k, int(r[0]), (t % k == r[0]) | (t == 0))
    raise AssertionError("k = 1 explains every demonstration")  # pragma: no cover


def _decisions(
    model: TaskModel, demo: Demonstration, u: np.ndarray, steps: np.ndarray, plans: Any
) -> np.ndarray:
    """``(H, N, m)`` the robot's decision for every hypothesis at the demonstration's states
    of ``steps`` (``model.decisions`` when offered, else the plans' inputs at those steps)."""
    hyps = np.asarray(model.hypotheses, dtype=np.float64)
    fn = getattr(model, "decisions", None)
    if callable(fn):
        x = demo.states[steps]
        out = np.asarray(fn(hyps, demo.context, x, steps, u[steps]), dtype=np.float64)
    else:
        out = np.asarray(plans(), dtype=np.float64)[:, steps]
    want = (hyps.shape[0], steps.size, int(model.input_dim))
    if out.shape != want:
        raise ShapeError(f"decisions must have shape {want}, got {out.shape}")
    if not np.all(np.isfinite(out)):
        raise NonFiniteError("the model's decisions contain NaN or infinite inputs")
    return C.make_feasible(model, out) if out.size else out


def _run(
    model: TaskModel,
    demo: Demonstration,
    u: np.ndarray,
    others: np.ndarray,
    due: np.ndarray,
    sent: np.ndarray,
    plans: Any,
) -> np.ndarray:
    """``(B, T, m)`` the held decisions of hypotheses ``others`` with the slips ``sent``."""
    hyps = np.asarray(model.hypotheses, dtype=np.float64)[others]
    fn = getattr(model, "run_decisions", None)
    T, m = int(model.horizon), int(model.input_dim)
    if callable(fn) and callable(getattr(model, "decisions", None)):
        U = np.asarray(fn(hyps, demo.context, due, sent, u), dtype=np.float64)
    else:  # open loop: the plan's input at each decision step, held
        P = np.asarray(plans(), dtype=np.float64)[others]
        last = np.maximum.accumulate(np.where(due, np.arange(T), 0))
        U = P[:, last]
        slip = ~np.isnan(sent[:, 0])
        U[:, slip] = sent[slip]
        U = U[:, last]  # a slip is held until the next decision too
    if U.shape != (others.size, T, m):
        raise ShapeError(f"run_decisions must return {(others.size, T, m)}, got {U.shape}")
    if not np.all(np.isfinite(U)):
        raise NonFiniteError("the model's run_decisions returned NaN or infinite inputs")
    return C.make_feasible(model, U)


def _n_inputs(model: TaskModel) -> int:
    allowed = model.discrete_inputs
    return 0 if allowed is None else int(np.shape(allowed)[0])


def aim_evidence(agree: np.ndarray, n: int, n_inputs: int) -> np.ndarray:
    """``(H,)`` nats by which the decisions reject each hypothesis as the aim, against the
    best: each of the ``n`` decision steps is the aim's decision, or with probability eps a
    slip to one of the other ``n_inputs - 1`` inputs; eps is estimated from the best aim's
    disagreements (``(n - a + 1/2) / (n + 1)``), so ``(a - b) log((1 - eps)(A - 1) / eps)``
    for agreements ``a`` (best) and ``b``."""
    a = np.asarray(agree, dtype=np.float64)
    best = float(a.max()) if a.size else 0.0
    eps = (n - best + 0.5) / (n + 1.0)
    per = np.log1p(-eps) - np.log(eps / max(1, n_inputs - 1))
    return (best - a) * max(per, 0.0)


def discrete_response_rows(
    demo: Demonstration, model: TaskModel, cfg: ResponseConfig, source: int
) -> tuple[np.ndarray, dict[str, list[Any]]]:
    """The discrete response counterfactuals of one demonstration and their provenance columns
    (``param``: the hypothesis; ``lam``: the clock's period; ``achieved``: the share of
    decision steps at which the aim's decisions agree with the demonstration)."""
    from ._response import hypothesis_plans

    T, m = int(model.horizon), int(model.input_dim)
    u = C.make_feasible(model, demo.inputs[None])[0]
    # inputs matter only while the states still move (an ended episode is absorbing)
    X = demo.states
    moving = np.flatnonzero(np.any(X[:-1] != X[-1][None], axis=1))
    t_end = int(moving[-1]) + 1 if moving.size else 0
    clock = decision_clock(u, t_end)
    steps = np.flatnonzero(clock.due[:t_end]) if t_end else np.zeros(0, dtype=np.int64)
    if steps.size == 0:
        return np.zeros((0, T, m)), C.empty_columns()

    def plans() -> np.ndarray:  # planned only where the model has no closed-loop decisions
        return hypothesis_plans(model, demo.context)

    D = _decisions(model, demo, u, steps, plans)  # (H, N, m)
    agree = np.all(D == u[steps][None], axis=2)  # (H, N)
    score = agree.sum(axis=1)
    h_hat = int(np.argmax(score))
    evidence = aim_evidence(score, steps.size, _n_inputs(model))
    others = np.flatnonzero((score < score[h_hat]) & (evidence >= cfg.min_evidence))
    if others.size == 0:
        return np.zeros((0, T, m)), C.empty_columns()
    sent = np.full((T, m), np.nan)
    slip = steps[~agree[h_hat]]
    sent[slip] = u[slip]
    K = _run(model, demo, u, others, clock.due, sent, plans)
    _, first = np.unique(K.reshape(K.shape[0], -1), axis=0, return_index=True)
    keep = np.sort(first)
    keep = keep[np.any(K[keep] != u[None], axis=(1, 2))]
    K, others = K[keep], others[keep]
    b = int(keep.size)
    if b == 0:
        return np.zeros((0, T, m)), C.empty_columns()
    X = np.asarray(model.rollout(K, demo.context))
    share = float(score[h_hat]) / max(1, steps.size)
    cols: dict[str, list[Any]] = {
        "generator": ["response"] * b,
        "param_name": ["hypothesis"] * b,
        "param": [float(h) for h in others],
        "lam": [float(clock.hold)] * b,
        "objective": list(np.sum((X - demo.states[None]) ** 2, axis=(1, 2))),
        "source_demo": [source] * b,
        "achieved": [share] * b,
        "certificate": [float("nan")] * b,
    }
    return K, cols


__all__ = ["DecisionClock", "aim_evidence", "decision_clock", "discrete_response_rows"]
