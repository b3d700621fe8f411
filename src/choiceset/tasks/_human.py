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
from .._validation import MAX_RATIONALITY, as_float_array


def _scaled_gaps(rewards: Any, rationality: Any) -> np.ndarray:
    """``S + (M,)`` values ``beta * (r - max r)`` (<= 0, max exactly 0), exact for any beta.

    Beta multiplies reward *differences* only: ``beta * r`` itself may overflow (huge beta or
    huge rewards), a difference to the maximum can only underflow to ``-inf``, an exact zero
    probability. ``beta = 0`` gives all zeros (a uniform choice) even for infinite gaps.
    """
    r = as_float_array(rewards, "rewards", ndim=1)
    if r.size == 0:
        raise EmptyError("the choice set is empty (no rewards)")
    beta = _as_betas(rationality)
    with np.errstate(over="ignore"):
        gaps = r - r.max()  # may overflow to -inf for rewards ~1e308 apart: exact here
    b = beta[..., None]
    with np.errstate(over="ignore", invalid="ignore"):
        z = np.where(b == 0, 0.0, b * gaps)
    return z


def boltzmann_log_probs(rewards: Any, rationality: Any) -> np.ndarray:
    """Log choice probabilities ``beta * r - logsumexp(beta * r)``.

    Computed as ``z - log(sum(exp(z)))`` with ``z = beta * (r - max r)``, so the result is exact
    for any finite beta (the best trajectories keep their share ``1 / #ties`` in the limit).

    Args:
        rewards: ``(M,)`` finite rewards of the M trajectories of a choice set.
        rationality: scalar or array of shape ``S`` of betas in ``[0, MAX_RATIONALITY]``.

    Returns:
        ``S + (M,)`` log probabilities (each row sums to one in probability).
    """
    z = _scaled_gaps(rewards, rationality)
    return z - np.log(np.exp(z).sum(axis=-1, keepdims=True))


def boltzmann_choice(rewards: Any, rationality: Any, uniforms: Any) -> np.ndarray:
    """Index of a Boltzmann-rational choice, by inverse-CDF sampling at given uniforms.

    ``P(i) = exp(beta * r_i) / sum_j exp(beta * r_j)``; ``beta = 0`` is a uniformly random choice
    and large ``beta`` picks ``argmax r`` (ties uniformly, by the same uniform). The same
    ``uniforms`` for several betas give coupled (common-random-number) draws. A trajectory of
    probability 0 is never returned.

    Args:
        rewards: ``(M,)`` rewards (e.g. ``theta_true . Phi(xi)``), or log-weights: only
            differences matter.
        rationality: scalar or array of shape ``S`` of betas in ``[0, MAX_RATIONALITY]``.
        uniforms: numbers in ``[0, 1)`` broadcastable with ``rationality`` (e.g.
            ``rng.random()`` or ``rng.random(S)``).

    Returns:
        ``int64`` indices into the choice set with the broadcast shape of ``rationality`` and
        ``uniforms`` (a 0-d array when both are scalars; use ``int(...)``).
    """
    z = _scaled_gaps(rewards, rationality)
    try:
        if np.iscomplexobj(uniforms):
            raise TypeError("complex")
        u = np.asarray(uniforms, dtype=np.float64)
    except (TypeError, ValueError):
        raise ConfigError(f"uniforms must be numbers in [0, 1), got {uniforms!r}") from None
    if not np.all((u >= 0) & (u < 1)):
        raise ConfigError("uniforms must lie in [0, 1)")
    shape = np.broadcast_shapes(z.shape[:-1], u.shape)
    z = np.broadcast_to(z, (*shape, z.shape[-1]))
    u = np.broadcast_to(u, shape)
    # unnormalised probabilities with maximum exactly 1: the cumulative sum never underflows
    p = np.exp(z)
    cdf = np.cumsum(p, axis=-1)
    target = u[..., None] * cdf[..., -1:]
    # u < 1 makes target < cdf[-1], and the first cdf entry above the target has p > 0
    idx = np.sum(cdf <= target, axis=-1)
    return np.minimum(idx, p.shape[-1] - 1).astype(np.int64)


def _as_betas(rationality: Any) -> np.ndarray:
    if np.iscomplexobj(rationality):
        raise ConfigError(f"rationality must be a real number >= 0, got {rationality!r}")
    try:
        beta = np.asarray(rationality, dtype=np.float64)
    except (TypeError, ValueError):
        raise ConfigError(f"rationality must be a real number >= 0, got {rationality!r}") from None
    if not np.all(np.isfinite(beta)):
        raise NonFiniteError("rationality must be finite")
    if np.any(beta < 0):
        raise ConfigError("rationality must be >= 0")
    if np.any(beta > MAX_RATIONALITY):
        raise ConfigError(
            f"rationality must be <= MAX_RATIONALITY = {MAX_RATIONALITY:g}, got "
            f"{float(np.max(beta)):g} (larger values are numerically the argmax limit)"
        )
    return beta


def demonstrator_indices(
    demonstrator: str,
    rewards: Any,
    rationalities: Any,
    uniform: float,
    true_index: int,
    draws_per_hypothesis: int,
) -> np.ndarray:
    """Which members of a hypothesis-major Xi_H a simulated person demonstrates, per beta.

    ``"boltzmann"``: Boltzmann-rational picks under the true ``rewards`` with common random
    numbers (one ``uniform`` through each beta's inverse CDF over Xi_H sorted by reward);
    ``"intended"``: the same run aimed at the true hypothesis at every beta (draw
    ``floor(uniform * draws_per_hypothesis)`` of hypothesis ``true_index``).
    """
    betas = np.atleast_1d(np.asarray(rationalities, dtype=np.float64))
    if demonstrator == "intended":
        d = int(draws_per_hypothesis)
        idx = int(true_index) * d + min(int(float(uniform) * d), d - 1)
        return np.full(betas.shape, idx, dtype=np.int64)
    if demonstrator != "boltzmann":
        raise ConfigError(f"demonstrator must be boltzmann or intended, got {demonstrator!r}")
    return boltzmann_indices(as_float_array(rewards, "rewards", ndim=1), betas, uniform)


def boltzmann_indices(rewards: Any, betas: Any, uniform: float) -> np.ndarray:
    """Common-random-number Boltzmann draws from one choice set for a sweep of betas.

    Trajectories are ordered by reward (stable sort) and one uniform is pushed through each
    beta's inverse CDF (:func:`boltzmann_choice`). This is the quantile coupling: each draw has
    exactly the Boltzmann law at its beta, and the drawn reward is non-decreasing in beta, so
    curves over beta are smooth.

    Args:
        rewards: ``(M,)`` true rewards of Xi_H.
        betas: ``(B,)`` rationalities >= 0.
        uniform: one number in ``[0, 1)`` shared by all betas.

    Returns:
        ``(B,)`` int64 indices into the (unsorted) choice set.
    """
    r = np.asarray(rewards, dtype=np.float64)
    order = np.argsort(r, kind="stable")
    idx = boltzmann_choice(r[order], np.asarray(betas, dtype=np.float64), uniform)
    return order[np.asarray(idx, dtype=np.int64)]


class HypothesisMajorHuman:
    """What the built-in simulated people share (a mixin for frozen dataclasses).

    Xi_H is the person's limited policy run for every hypothesis of ``model.hypotheses``,
    ``params.draws_per_hypothesis`` draws each, in hypothesis-major order; the demonstration
    is picked by ``params.demonstrator`` (:func:`demonstrator_indices`). A subclass provides
    ``model``, ``true_weights``, ``params`` (with ``draws_per_hypothesis`` and
    ``demonstrator``), ``true_index`` and ``trajectories(context, hypotheses, rng) -> (B, T, m)``
    (one limited run per entry of the ``(B,)`` hypothesis indices, fresh randomness).
    """

    model: Any
    true_weights: np.ndarray

    @property
    def params(self) -> Any:  # pragma: no cover - every subclass overrides it
        raise NotImplementedError

    @property
    def true_index(self) -> int:  # pragma: no cover - every subclass overrides it
        raise NotImplementedError

    def trajectories(
        self, context: Any, hypothesis: Any, rng: Any
    ) -> np.ndarray:  # pragma: no cover - every subclass overrides it
        raise NotImplementedError

    def choice_set(self, context: Any, rng: Any) -> np.ndarray:
        """Xi_H: ``(H * draws_per_hypothesis, T, m)``, hypothesis-major order."""
        n_h = np.asarray(self.model.hypotheses).shape[0]
        h = np.repeat(np.arange(n_h), self.params.draws_per_hypothesis)
        return self.trajectories(context, h, rng)

    def rewards(self, inputs: Any, context: Any) -> np.ndarray:
        """``(B,)`` true reward ``theta* . Phi`` of ``(B, T, m)`` inputs."""
        x = self.model.rollout(inputs, context)
        return np.asarray(self.model.features(x, context)) @ self.true_weights

    def demonstration_indices(self, rewards: Any, rationalities: Any, uniform: float) -> np.ndarray:
        """Which members of Xi_H this person demonstrates, for a sweep of betas
        (:func:`demonstrator_indices` with this person's demonstrator)."""
        p = self.params
        return demonstrator_indices(
            p.demonstrator, rewards, rationalities, uniform, self.true_index, p.draws_per_hypothesis
        )

    def demonstrate(self, context: Any, rationality: Any, rng: Any) -> np.ndarray:
        """``(T, m)`` one demonstration from a fresh Xi_H: ``choice_set(context, rng)``, then one
        uniform from the same ``rng`` (see :meth:`demonstration_indices`)."""
        from .._validation import as_rng, check_rationality

        beta = check_rationality(rationality)
        g = as_rng(rng)
        xi_h = self.choice_set(context, g)
        u = g.random()
        rewards = self.rewards(xi_h, context) if self.params.demonstrator == "boltzmann" else None
        return xi_h[int(self.demonstration_indices(rewards, [beta], u)[0])]
