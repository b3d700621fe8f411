"""Priors over the rationality beta > 0, for inferring beta jointly with theta (private).

Samplers work on the unconstrained coordinate s = log beta, so every prior offers its log
density *in s*, Jacobian included (``log p_beta(e^s) + s``), with its first and second
derivatives in s (the analytic gradient that HMC needs):

* :class:`GammaPrior` ``(shape a, rate b)``: ``a log b - log Gamma(a) + a s - b e^s``.
* :class:`LogNormalPrior` ``(mu, sigma)``: log beta ~ N(mu, sigma^2), i.e. s is Gaussian.

The joint density is supported on ``|s| <= LOG_BETA_BOUND`` (beta in about
[4e-44, 3e43]); outside it the density is 0 (log density -inf), which keeps ``beta theta . Phi``
finite for any representable features and is no restriction for any sensible prior.
"""

from __future__ import annotations

import numbers
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.special import gammaln

from .._errors import ConfigError, NonFiniteError
from .._validation import as_float_array, as_rng, check_positive_int

#: |log beta| beyond this has zero joint density (see the module docstring).
LOG_BETA_BOUND = 100.0
_HALF_LOG_2PI = 0.5 * float(np.log(2.0 * np.pi))


def _param(x: Any, name: str, positive: bool) -> float:
    if isinstance(x, bool) or not isinstance(x, numbers.Real | np.floating | np.integer):
        raise ConfigError(f"{name} must be a real number, got {x!r}")
    v = float(x)
    if not np.isfinite(v):
        raise NonFiniteError(f"{name} must be finite, got {v}")
    if positive and not v > 0:
        raise ConfigError(f"{name} must be > 0, got {v}")
    return v


def _s(s: Any) -> np.ndarray:
    return as_float_array(s, "log rationality")


@dataclass(frozen=True)
class GammaPrior:
    """Gamma prior on beta: ``p(beta) = b^a beta^(a-1) exp(-b beta) / Gamma(a)`` (mean a / b).

    Args:
        shape: a > 0.
        rate: b > 0 (inverse scale), default 1.
    """

    shape: float
    rate: float = 1.0
    # Derived in __post_init__ (not a constructor argument, not compared or shown).
    _norm: float = field(init=False, repr=False, compare=False)
    kind = "gamma"

    def __post_init__(self) -> None:
        object.__setattr__(self, "shape", _param(self.shape, "gamma shape", True))
        object.__setattr__(self, "rate", _param(self.rate, "gamma rate", True))
        norm = self.shape * np.log(self.rate) - gammaln(self.shape)
        object.__setattr__(self, "_norm", float(norm))

    @property
    def mean(self) -> float:
        return self.shape / self.rate

    @property
    def log_mode(self) -> float:
        """The mode of the density of s = log beta: ``log(a / b)``."""
        return float(np.log(self.shape / self.rate))

    def log_prob(self, beta: Any) -> np.ndarray:
        """Log density of beta (same shape as ``beta``; ``-inf`` for beta <= 0)."""
        b = as_float_array(beta, "rationality")
        with np.errstate(divide="ignore", invalid="ignore"):
            out = self._norm + (self.shape - 1) * np.log(np.where(b > 0, b, 1.0)) - self.rate * b
        return np.where(b > 0, out, -np.inf)

    def log_prob_log_beta(self, s: Any) -> np.ndarray:
        """Log density of s = log beta (Jacobian e^s included)."""
        s = _s(s)
        return self._norm + self.shape * s - self.rate * np.exp(s)

    def grad_log_beta(self, s: Any) -> np.ndarray:
        """d/ds of :meth:`log_prob_log_beta`: ``a - b e^s``."""
        return self.shape - self.rate * np.exp(_s(s))

    def hess_log_beta(self, s: Any) -> np.ndarray:
        """d^2/ds^2 of :meth:`log_prob_log_beta`: ``-b e^s``."""
        return -self.rate * np.exp(_s(s))

    def sample_log_beta(self, n: int, rng: Any) -> np.ndarray:
        """``(n,)`` draws of log beta (clipped to the support bound)."""
        n = check_positive_int(n, "n")
        g = as_rng(rng).gamma(self.shape, 1.0 / self.rate, size=n)
        with np.errstate(divide="ignore"):
            return np.clip(np.log(g), -LOG_BETA_BOUND, LOG_BETA_BOUND)

    def sample(self, n: int, rng: Any) -> np.ndarray:
        """``(n,)`` draws of beta."""
        return np.exp(self.sample_log_beta(n, rng))


@dataclass(frozen=True)
class LogNormalPrior:
    """Log-normal prior on beta: ``log beta ~ N(mu, sigma^2)`` (median e^mu).

    Args:
        mu: location of log beta, default 0.
        sigma: scale of log beta > 0, default 1.
    """

    mu: float = 0.0
    sigma: float = 1.0
    # Derived in __post_init__ (not a constructor argument, not compared or shown).
    _norm: float = field(init=False, repr=False, compare=False)
    kind = "lognormal"

    def __post_init__(self) -> None:
        object.__setattr__(self, "mu", _param(self.mu, "lognormal mu", False))
        object.__setattr__(self, "sigma", _param(self.sigma, "lognormal sigma", True))
        object.__setattr__(self, "_norm", -float(np.log(self.sigma)) - _HALF_LOG_2PI)

    @property
    def mean(self) -> float:
        return float(np.exp(self.mu + 0.5 * self.sigma**2))

    @property
    def log_mode(self) -> float:
        """The mode of the density of s = log beta: ``mu``."""
        return self.mu

    def log_prob(self, beta: Any) -> np.ndarray:
        """Log density of beta (same shape as ``beta``; ``-inf`` for beta <= 0)."""
        b = as_float_array(beta, "rationality")
        with np.errstate(divide="ignore", invalid="ignore"):
            s = np.log(np.where(b > 0, b, 1.0))
            out = self.log_prob_log_beta(s) - s
        return np.where(b > 0, out, -np.inf)

    def log_prob_log_beta(self, s: Any) -> np.ndarray:
        """Log density of s = log beta: the N(mu, sigma^2) log density."""
        d = (_s(s) - self.mu) / self.sigma
        return self._norm - 0.5 * d * d

    def grad_log_beta(self, s: Any) -> np.ndarray:
        return -(_s(s) - self.mu) / self.sigma**2

    def hess_log_beta(self, s: Any) -> np.ndarray:
        return np.full(np.shape(_s(s)), -1.0 / self.sigma**2)

    def sample_log_beta(self, n: int, rng: Any) -> np.ndarray:
        """``(n,)`` draws of log beta (clipped to the support bound)."""
        n = check_positive_int(n, "n")
        s = self.mu + self.sigma * as_rng(rng).standard_normal(n)
        return np.clip(s, -LOG_BETA_BOUND, LOG_BETA_BOUND)

    def sample(self, n: int, rng: Any) -> np.ndarray:
        """``(n,)`` draws of beta."""
        return np.exp(self.sample_log_beta(n, rng))


RationalityPrior = GammaPrior | LogNormalPrior


def check_rationality_prior(prior: Any) -> RationalityPrior:
    if not isinstance(prior, GammaPrior | LogNormalPrior):
        raise ConfigError(
            f"rationality_prior must be a GammaPrior or LogNormalPrior, got {type(prior).__name__}"
        )
    return prior
