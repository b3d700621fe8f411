"""Batched rollouts that integrate each distinct input prefix once (private).

Rows of a batch that share their first t inputs share their first t + 1 states. A central-
difference batch (a point and its one-input perturbations), timing slips of a demonstration
and sparse or late changes of it share long prefixes, so stepping only the distinct prefixes
saves about half of such a batch's integrations; a batch without shared prefixes costs what it
did (one lexicographic sort of its inputs more).

The saving is exact when the step is row by row (no operation mixes rows: elementwise
arithmetic, per-row products and solves), as the shipped NumPy engines are: every row's states
are then bit for bit those of integrating it on its own.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

__all__ = ["prefix_starts", "shared_prefix_rollout"]

#: ``step(state, u_t (n, m), t) -> (new_state, row)``: ``row`` ``(n, d)`` is the output row of
#: time t (the state before the step); ``state`` is a tuple of arrays with a leading axis n.
Step = Callable[[tuple[np.ndarray, ...], np.ndarray, int], tuple[tuple[np.ndarray, ...], Any]]


def prefix_starts(u: np.ndarray) -> tuple[np.ndarray | None, np.ndarray]:
    """Lexicographic order of the ``(B, T, ...)`` input rows and, per sorted row, the first step
    whose input differs from the previous sorted row (0 for the first row, T for a duplicate).

    Rows with equal first t inputs are contiguous in that order, and a row shares its longest
    prefix with its predecessor. ``(None, zeros)`` when no two rows share their first input.
    """
    b, t_len = u.shape[0], u.shape[1]
    if b < 2:
        return None, np.zeros(b, dtype=np.int64)
    flat = u.reshape(b, t_len, -1)
    order = np.lexsort(flat.reshape(b, -1).T[::-1])
    us = flat[order]
    same = np.all(us[1:] == us[:-1], axis=2)  # (B - 1, T)
    if not np.any(same[:, 0]):
        return None, np.zeros(b, dtype=np.int64)
    first = np.where(same.all(axis=1), t_len, np.argmin(same, axis=1))
    return order, np.concatenate([[0], first]).astype(np.int64)


def shared_prefix_rollout(
    u: np.ndarray,
    init: Callable[[int], tuple[np.ndarray, ...]],
    step: Step,
    last: Callable[[tuple[np.ndarray, ...]], np.ndarray],
    out: np.ndarray,
) -> np.ndarray:
    """Fill ``out`` ``(B, T + 1, ...)`` with the rollouts of inputs ``u`` ``(B, T, ...)``.

    ``init(n)`` is the start state of n rows, ``step`` one control step (see :data:`Step`) and
    ``last(state)`` the output row of time T. Each step is taken once per distinct input
    prefix; a row follows the last row at or before it (in lexicographic order) that is
    integrated on its own.
    """
    b, t_len = u.shape[0], u.shape[1]
    order, start = prefix_starts(u)
    if order is None:  # no two rows share their first input: integrate every row
        state = init(b)
        for t in range(t_len):
            state, out[:, t] = step(state, u[:, t], t)
        out[:, t_len] = last(state)
        return out
    us = u[order]
    ranks = np.arange(b)
    act = np.flatnonzero(start == 0)  # the sorted rows integrated on their own so far
    state = init(act.size)
    sorted_out = np.empty_like(out)
    follow = np.zeros(b, dtype=np.int64)
    for t in range(t_len):
        new = np.flatnonzero(start == t) if t > 0 else act[:0]
        if new.size:  # these rows' input t differs from the row they followed
            parent = np.searchsorted(act, new) - 1
            act = np.concatenate([act, new])
            keep = np.argsort(act, kind="stable")
            act = act[keep]
            state = tuple(np.concatenate([s, s[parent]])[keep] for s in state)
        if t == 0 or new.size:
            follow = np.searchsorted(act, ranks, side="right") - 1
        state, row = step(state, us[act, t], t)
        sorted_out[:, t] = row[follow]
    sorted_out[:, t_len] = last(state)[follow]
    out[order] = sorted_out
    return out
