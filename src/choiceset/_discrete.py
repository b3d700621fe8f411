"""Exact posterior over a discrete set of reward hypotheses (Eq. 1-4)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from ._errors import ConfigError, NumericalError, ShapeError
from ._likelihood import as_float_array_weights, combine_parts, loglik_parts, prepare
from ._validation import as_float_array, check_finite_result, check_rationality

#: Largest accepted ``|sum(probs) - 1|`` of a returned posterior; a larger error raises.
PROB_SUM_TOL = 1e-12


@dataclass(frozen=True)
class DiscretePosterior:
    """Normalised belief b over H reward hypotheses.

    Attributes:
        hypotheses: ``(H, k)`` reward weights.
        log_probs: ``(H,)`` normalised log posterior (``logsumexp(log_probs) == 0``).
        log_likelihood: ``(H,)`` log P(D | theta_h, Xi_R), without the prior.
    """

    hypotheses: np.ndarray
    log_probs: np.ndarray
    log_likelihood: np.ndarray

    def __post_init__(self) -> None:
        hyp = np.asarray(self.hypotheses, dtype=np.float64)
        if hyp.ndim != 2:
            raise ShapeError(f"hypotheses must be (H, k), got shape {hyp.shape}")
        h = hyp.shape[0]
        for name in ("hypotheses", "log_probs", "log_likelihood"):
            # private read-only copies: never freeze the caller's arrays
            val = np.array(getattr(self, name), dtype=np.float64, copy=True)
            if name != "hypotheses" and val.shape != (h,):
                raise ShapeError(f"{name} must have shape (H,) = ({h},), got {val.shape}")
            val.setflags(write=False)
            object.__setattr__(self, name, val)

    @property
    def probs(self) -> np.ndarray:
        """``(H,)`` posterior probabilities."""
        return np.exp(self.log_probs)

    @property
    def entropy(self) -> float:
        """Shannon entropy of the belief, in nats (0 log 0 = 0)."""
        p = self.probs
        nz = p > 0
        return float(-(p[nz] * self.log_probs[nz]).sum())

    def belief(self, index: int) -> float:
        """Posterior probability of hypothesis ``index`` (e.g. the true reward)."""
        return float(self.probs[int(index)])

    @property
    def mean(self) -> np.ndarray:
        """``(k,)`` posterior mean of the reward weights."""
        return self.probs @ self.hypotheses

    @property
    def map_index(self) -> int:
        return int(np.argmax(self.log_probs))


def _log_prior(prior: Any, h: int) -> np.ndarray:
    if prior is None:
        return np.full(h, -np.log(h))
    p = as_float_array(prior, "prior", ndim=1)
    if p.shape != (h,):
        raise ShapeError(f"prior has {p.shape[0]} entries for {h} hypotheses")
    if np.any(p < 0):
        raise ConfigError("prior must be non-negative")
    if p.max() <= 0:
        raise ConfigError("prior must have a positive sum (it is all zeros)")
    # normalised in log space: a tiny weight beside a huge one (1e-320 and 1e10) keeps its
    # exact log instead of underflowing to zero in p / p.sum(); SciPy is imported here only
    # (scipy.special costs about a third of a second, most of ``import choiceset``)
    from scipy.special import logsumexp

    with np.errstate(divide="ignore"):
        logp = np.log(p)
    return logp - logsumexp(logp)


def discrete_posterior(
    demo_features: Any,
    choice_sets: Any,
    hypotheses: Any,
    rationality: float,
    prior: Any = None,
) -> DiscretePosterior:
    """The robot's belief over discrete hypotheses (the learning rule, Eq. 4).

    Args:
        demo_features: ``(N, k)`` features Phi(xi) of the N demonstrations.
        choice_sets: Xi_R. One ``(M, k)`` array shared by all demonstrations (Eq. 4), a list of
            N arrays (one per demonstration, e.g. per context), or a :class:`ChoiceSets`.
            A demonstration missing from its own set is added to it.
        hypotheses: ``(H, k)`` reward weights theta_h.
        rationality: beta >= 0.
        prior: ``(H,)`` non-negative prior weights (normalised here); uniform if ``None``.
    """
    beta = check_rationality(rationality)
    demos, cs = prepare(demo_features, choice_sets)
    w = as_float_array_weights(hypotheses, demos.shape[1])
    lp = _log_prior(prior, w.shape[0])
    gap, spread = loglik_parts(w, demos, cs, beta)
    ll = check_finite_result(combine_parts(gap, spread, beta), "log-likelihood")
    return DiscretePosterior(w, _normalise(gap, lp - spread, beta), ll)


def _normalise(gap: np.ndarray, small: np.ndarray, beta: float) -> np.ndarray:
    """Normalised ``log b_h`` for ``log b_h = beta * gap_h + small_h + const``.

    The huge part ``beta * gap`` is only used through differences to its best value, taken
    before multiplying by beta, so ties at any beta keep their exact small terms (prior and
    log-partition spread) instead of being absorbed into a ~beta-sized number.
    """
    alive = np.isfinite(small)  # a zero prior (small = -inf) never wins
    if not np.any(alive):  # pragma: no cover - the prior check refuses this
        raise NumericalError("the prior gives zero mass to every hypothesis")
    best = float(gap[alive].max())
    if not np.isfinite(best):
        raise NumericalError(
            "every hypothesis gives the demonstrations zero likelihood (rewards overflow)"
        )
    with np.errstate(over="ignore", invalid="ignore"):
        d = small if beta == 0.0 else beta * (gap - best) + small
    d = d - d[alive].max()
    log_probs = d - np.log(np.exp(d).sum())
    check_finite_result(log_probs, "log posterior")
    total = float(np.exp(log_probs).sum())
    if not abs(total - 1.0) <= PROB_SUM_TOL:
        raise NumericalError(
            f"the posterior is not normalised (its probabilities sum to {total!r})"
        )
    return log_probs
