"""Helpers shared by simulated humans: Boltzmann-rational choice from a finite choice set.

The paper's human model (Eq. 3) picks trajectory ``xi`` from its choice set with probability
``exp(beta * r(xi)) / sum_xi' exp(beta * r(xi'))``. :func:`boltzmann_choice` draws that choice by
inverting the cumulative distribution at given uniforms, so a caller can sample many
rationalities with *common random numbers* (one uniform, a whole sweep of betas), which makes
curves over beta far less noisy than independent draws.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from .._errors import ConfigError, EmptyError, NonFiniteError
from .._validation import as_float_array


def boltzmann_log_probs(rewards: Any, rationality: Any) -> np.ndarray:
    """Log choice probabilities ``beta * r - logsumexp(beta * r)``.

    Args:
        rewards: ``(M,)`` finite rewards of the M trajectories of a choice set.
        rationality: scalar or array of shape ``S`` of betas >= 0.

    Returns:
        ``S + (M,)`` log probabilities (each row sums to one in probability).
    """
    r = as_float_array(rewards, "rewards", ndim=1)
    if r.size == 0:
        raise EmptyError("the choice set is empty (no rewards)")
    beta = _as_betas(rationality)
    z = beta[..., None] * r
    m = z.max(axis=-1, keepdims=True)
    return z - (m + np.log(np.exp(z - m).sum(axis=-1, keepdims=True)))


def boltzmann_choice(rewards: Any, rationality: Any, uniforms: Any) -> np.ndarray:
    """Index of a Boltzmann-rational choice, by inverse-CDF sampling at given uniforms.

    ``P(i) = exp(beta * r_i) / sum_j exp(beta * r_j)``; ``beta = 0`` is a uniformly random choice
    and large ``beta`` picks ``argmax r``. The same ``uniforms`` for several betas give coupled
    (common-random-number) draws.

    Args:
        rewards: ``(M,)`` rewards (e.g. ``theta_true . Phi(xi)``), or log-weights: only
            differences matter.
        rationality: scalar or array of shape ``S`` of betas >= 0 (finite).
        uniforms: numbers in ``[0, 1)`` broadcastable with ``rationality`` (e.g.
            ``rng.random()`` or ``rng.random(S)``).

    Returns:
        ``int64`` indices into the choice set with the broadcast shape of ``rationality`` and
        ``uniforms`` (a 0-d array when both are scalars; use ``int(...)``).
    """
    logp = boltzmann_log_probs(rewards, rationality)
    try:
        u = np.asarray(uniforms, dtype=np.float64)
    except (TypeError, ValueError):
        raise ConfigError(f"uniforms must be numbers in [0, 1), got {uniforms!r}") from None
    if not np.all((u >= 0) & (u < 1)):
        raise ConfigError("uniforms must lie in [0, 1)")
    shape = np.broadcast_shapes(logp.shape[:-1], u.shape)
    logp = np.broadcast_to(logp, (*shape, logp.shape[-1]))
    u = np.broadcast_to(u, shape)
    # cumulative probabilities, shifted by the row maximum so they never underflow to all-zero
    p = np.exp(logp - logp.max(axis=-1, keepdims=True))
    cdf = np.cumsum(p, axis=-1)
    target = u[..., None] * cdf[..., -1:]
    idx = np.sum(cdf <= target, axis=-1)
    return np.minimum(idx, logp.shape[-1] - 1).astype(np.int64)


def _as_betas(rationality: Any) -> np.ndarray:
    try:
        beta = np.asarray(rationality, dtype=np.float64)
    except (TypeError, ValueError):
        raise ConfigError(f"rationality must be a real number >= 0, got {rationality!r}") from None
    if not np.all(np.isfinite(beta)):
        raise NonFiniteError("rationality must be finite")
    if np.any(beta < 0):
        raise ConfigError("rationality must be >= 0")
    return beta
