"""The Boltzmann likelihood over a choice set (Eq. 3) and the learning rule (Eq. 4), log space.

For weights theta, demonstrations D (features phi_i) and choice sets C_g:

    log P(D | theta) = beta * sum_i theta . phi_i - sum_g n_g * LSE_{xi' in C_g}(beta * theta . Phi(xi'))

with n_g the number of demonstrations drawn from set g. Everything is float64 and computed
with log-sum-exp, so it is finite for any finite beta * reward.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ._choicesets import ChoiceSets, as_choice_sets
from ._errors import ShapeError
from ._validation import as_matrix, check_finite_result, check_rationality

#: Largest number of float64 entries materialised at once for the (M, H) reward matrix.
_BLOCK_ENTRIES = 1 << 22


def prepare(
    demo_features: Any, choice_sets: Any, include_demos: bool = True
) -> tuple[np.ndarray, ChoiceSets]:
    """Validate demos and choice sets together; make every demo a member of its own set."""
    demos = as_matrix(demo_features, "demo features")
    if demos.shape[0] == 0:  # pragma: no cover - as_matrix already refuses
        raise ShapeError("the demonstration set is empty")
    cs = as_choice_sets(choice_sets, demos.shape[0])
    if cs.num_features != demos.shape[1]:
        raise ShapeError(
            f"demo features have {demos.shape[1]} columns but choice-set features have "
            f"{cs.num_features}"
        )
    if include_demos:
        cs = cs.including_demos(demos)
    return demos, cs


def _segment_logsumexp(x: np.ndarray, cs: ChoiceSets) -> np.ndarray:
    """Row-segment log-sum-exp of ``x`` (M, H) over the sets of ``cs`` -> (G, H)."""
    if cs.num_sets == 1:
        m = x.max(axis=0, keepdims=True)
        return m + np.log(np.exp(x - m).sum(axis=0, keepdims=True))
    starts = cs.offsets[:-1]
    m = np.maximum.reduceat(x, starts, axis=0)
    e = np.exp(x - np.repeat(m, cs.sizes, axis=0))
    return m + np.log(np.add.reduceat(e, starts, axis=0))


def log_partition(weights: np.ndarray, cs: ChoiceSets, beta: float) -> np.ndarray:
    """``(H, G)``: log sum_{xi' in C_g} exp(beta * w_h . Phi(xi')) for each hypothesis and set."""
    h = weights.shape[0]
    m = cs.features.shape[0]
    out = np.empty((h, cs.num_sets))
    step = max(1, _BLOCK_ENTRIES // max(m, 1))
    for lo in range(0, h, step):
        w = weights[lo : lo + step]
        r = cs.features @ (beta * w.T)  # (M, h_block)
        out[lo : lo + step] = _segment_logsumexp(r, cs).T
    return out


def log_likelihood(
    weights: Any, demo_features: Any, choice_sets: Any, rationality: float
) -> np.ndarray:
    """Log-likelihood of all demonstrations (Eq. 4 without the prior) for each weight vector.

    Args:
        weights: ``(H, k)`` reward weights (or one ``(k,)`` vector).
        demo_features: ``(N, k)`` features of the demonstrations.
        choice_sets: a :class:`ChoiceSets`, one shared ``(M, k)`` array, or a list of N arrays.
        rationality: beta >= 0.

    Returns:
        ``(H,)`` float64 (a scalar array for a single weight vector).
    """
    beta = check_rationality(rationality)
    demos, cs = prepare(demo_features, choice_sets)
    w = as_float_array_weights(weights, demos.shape[1])
    ll = loglik_prepared(w, demos, cs, beta)
    return ll[0] if np.ndim(weights) == 1 else ll


def as_float_array_weights(weights: Any, k: int) -> np.ndarray:
    w = as_matrix(weights, "reward weights")
    if w.shape[1] != k:
        raise ShapeError(f"reward weights have width {w.shape[1]}, but the features have {k}")
    return w


def loglik_prepared(w: np.ndarray, demos: np.ndarray, cs: ChoiceSets, beta: float) -> np.ndarray:
    """Fast path for already validated inputs: ``(H,)`` log-likelihoods."""
    fit = beta * (w @ demos.sum(axis=0))
    logz = log_partition(w, cs, beta) @ cs.demos_per_set
    return check_finite_result(fit - logz, "log-likelihood")


def loglik_and_grad_prepared(
    w: np.ndarray, demos: np.ndarray, cs: ChoiceSets, beta: float
) -> tuple[np.ndarray, np.ndarray]:
    """Log-likelihood ``(C,)`` and its gradient ``(C, k)`` with respect to the weights.

    d/dw log P = beta * (sum_i phi_i - sum_g n_g E_{softmax_g}[Phi]).
    """
    sum_phi = demos.sum(axis=0)
    r = cs.features @ (beta * w.T)  # (M, C)
    lse = _segment_logsumexp(r, cs)  # (G, C)
    p = np.exp(r - np.repeat(lse, cs.sizes, axis=0))  # (M, C) within-set softmax
    n = np.repeat(cs.demos_per_set.astype(float), cs.sizes)  # (M,)
    expected = (p * n[:, None]).T @ cs.features  # (C, k)
    ll = beta * (w @ sum_phi) - lse.T @ cs.demos_per_set
    grad = beta * (sum_phi[None, :] - expected)
    return check_finite_result(ll, "log-likelihood"), grad
