"""Priors over continuous reward weights theta in R^k (private).

Every prior offers ``log_prob`` (batched, ``(C, k) -> (C,)``), ``grad_log_prob``
(``(C, k) -> (C, k)``), ``hessian_log_prob`` (``(k,) -> (k, k)``) and ``sample(n, rng)``, plus
the change of variables its samplers use (:meth:`to_theta`, :meth:`from_theta` and the
log-Jacobian terms). Samplers always work on an unconstrained space z in R^k:

* :class:`GaussianPrior`: z = theta.
* :class:`BoxPrior`: logistic transform theta = low + (high - low) * sigmoid(z); the density
  of z includes the log-Jacobian ``sum_j log((high_j - low_j) s_j (1 - s_j))``, so the box
  boundary is never crossed and needs no reflection.
* :class:`SpherePrior`: z in R^k with target ``N(z; 0, I) * L(z / |z|)`` and theta = z / |z|.
  In polar coordinates this density factorises into ``r^(k-1) exp(-r^2/2)`` (a chi_k radius)
  times ``L(u)`` on the sphere, so the direction of z is distributed exactly as the posterior
  under a uniform prior on the unit sphere.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.special import expit, gammaln

from .._errors import ConfigError, ShapeError
from .._validation import as_float_array, as_matrix, as_rng, check_positive_int

_LOG_2PI = float(np.log(2.0 * np.pi))


def _as_batch(theta: Any, k: int, name: str = "theta") -> np.ndarray:
    return as_matrix(theta, name, width=k)


@dataclass(frozen=True)
class GaussianPrior:
    """Multivariate normal prior N(mean, cov) on theta.

    Args:
        mean: ``(k,)`` prior mean.
        scale: scalar or ``(k,)`` standard deviations (diagonal covariance); default 1.
        cov: ``(k, k)`` symmetric positive-definite covariance (instead of ``scale``).
    """

    mean: np.ndarray
    scale: Any = None
    cov: Any = None
    # Derived in __post_init__ (not constructor arguments, not compared or shown).
    _chol: np.ndarray = field(init=False, repr=False, compare=False)
    _prec: np.ndarray = field(init=False, repr=False, compare=False)
    _diag: np.ndarray | None = field(init=False, repr=False, compare=False)
    _norm: float = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        mean = as_float_array(self.mean, "prior mean", ndim=1)
        k = mean.size
        if k == 0:
            raise ShapeError("prior mean must have at least one entry")
        if self.scale is not None and self.cov is not None:
            raise ConfigError("GaussianPrior takes either scale or cov, not both")
        if self.cov is not None:
            cov = as_float_array(self.cov, "prior cov", ndim=2)
            if cov.shape != (k, k):
                raise ShapeError(f"prior cov must have shape ({k}, {k}), got {cov.shape}")
            if not np.allclose(cov, cov.T, rtol=1e-10, atol=1e-12):
                raise ConfigError("prior cov must be symmetric")
            try:
                chol = np.linalg.cholesky(cov)
            except np.linalg.LinAlgError:
                raise ConfigError("prior cov must be positive definite") from None
            scale = np.sqrt(np.diag(cov))
        else:
            s = 1.0 if self.scale is None else self.scale
            scale = np.broadcast_to(as_float_array(s, "prior scale"), (k,)).copy()
            if np.any(scale <= 0):
                raise ConfigError("prior scale must be > 0")
            with np.errstate(over="ignore", under="ignore"):  # refused just below
                cov = np.diag(scale**2)
            chol = np.diag(scale)
        try:
            prec = np.linalg.inv(cov)
        except np.linalg.LinAlgError:
            prec = np.full_like(cov, np.nan)
        prec = 0.5 * (prec + prec.T)
        logdet = 2.0 * float(np.sum(np.log(np.diag(chol))))
        if not (np.all(np.isfinite(cov)) and np.all(np.isfinite(prec)) and np.isfinite(logdet)):
            raise ConfigError(
                "prior covariance (scale**2 or cov) must be positive definite with a finite "
                "inverse in float64; the given scale is too small or too large"
            )
        for name, val in (("mean", mean), ("scale", scale), ("cov", cov)):
            val = np.array(val, copy=True)
            val.setflags(write=False)
            object.__setattr__(self, name, val)
        object.__setattr__(self, "_chol", chol)
        object.__setattr__(self, "_prec", prec)
        is_diag = np.count_nonzero(cov - np.diag(np.diag(cov))) == 0
        object.__setattr__(self, "_diag", 1.0 / np.diag(cov) if is_diag else None)
        object.__setattr__(self, "_norm", -0.5 * (k * _LOG_2PI + logdet))

    @classmethod
    def standard(cls, k: int) -> GaussianPrior:
        """The standard-normal prior N(0, I_k)."""
        k = check_positive_int(k, "k")
        return cls(np.zeros(k))

    @property
    def dim(self) -> int:
        return int(self.mean.size)

    kind = "gaussian"

    def log_prob(self, theta: Any) -> np.ndarray:
        """``(C, k) -> (C,)`` normalised log density."""
        d = _as_batch(theta, self.dim) - self.mean
        return self._norm - 0.5 * np.einsum("ci,ij,cj->c", d, self._prec, d)

    def grad_log_prob(self, theta: Any) -> np.ndarray:
        """``(C, k) -> (C, k)``."""
        return -(_as_batch(theta, self.dim) - self.mean) @ self._prec

    def hessian_log_prob(self, theta: Any) -> np.ndarray:
        """``(k,) -> (k, k)`` (constant: minus the precision)."""
        return -self._prec.copy()

    def sample(self, n: int, rng: Any) -> np.ndarray:
        """``(n, k)`` independent draws."""
        n = check_positive_int(n, "n")
        z = as_rng(rng).standard_normal((n, self.dim))
        return self.mean + z @ self._chol.T

    # -- sampler coordinates (identity) -----------------------------------------------------
    def to_theta(self, z: np.ndarray) -> np.ndarray:
        return z

    def from_theta(self, theta: np.ndarray) -> np.ndarray:
        return np.asarray(theta, dtype=float)


@dataclass(frozen=True)
class BoxPrior:
    """Uniform prior on the box ``[low, high]`` (per coordinate; scalar bounds broadcast to the
    feature width k).

    Samplers work on z = logit((theta - low) / (high - low)); see the module docstring.
    """

    low: Any
    high: Any
    # Derived in __post_init__ (not constructor arguments, not compared or shown).
    _width: np.ndarray = field(init=False, repr=False, compare=False)
    _norm: float = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        low = as_float_array(self.low, "box low")
        high = as_float_array(self.high, "box high")
        low, high = np.broadcast_arrays(np.atleast_1d(low), np.atleast_1d(high))
        if low.ndim != 1 or low.size == 0:
            raise ShapeError("box bounds must be scalars or 1-D arrays")
        if np.any(high <= low):
            raise ConfigError("box bounds need high > low in every coordinate")
        for name, val in (("low", low), ("high", high)):
            val = np.array(val, dtype=float, copy=True)
            val.setflags(write=False)
            object.__setattr__(self, name, val)
        object.__setattr__(self, "_width", self.high - self.low)
        object.__setattr__(self, "_norm", -float(np.sum(np.log(self.high - self.low))))

    kind = "box"

    @property
    def dim(self) -> int:
        return int(self.low.size)

    def log_prob(self, theta: Any) -> np.ndarray:
        """``(C,)``: ``-sum log(high - low)`` inside the (closed) box, ``-inf`` outside."""
        t = _as_batch(theta, self.dim)
        inside = np.all((t >= self.low) & (t <= self.high), axis=1)
        return np.where(inside, self._norm, -np.inf)

    def grad_log_prob(self, theta: Any) -> np.ndarray:
        return np.zeros_like(_as_batch(theta, self.dim))

    def hessian_log_prob(self, theta: Any) -> np.ndarray:
        return np.zeros((self.dim, self.dim))

    def sample(self, n: int, rng: Any) -> np.ndarray:
        n = check_positive_int(n, "n")
        return self.low + self._width * as_rng(rng).random((n, self.dim))

    # -- sampler coordinates: logistic transform --------------------------------------------
    def to_theta(self, z: np.ndarray) -> np.ndarray:
        return self.low + self._width * expit(z)

    def from_theta(self, theta: np.ndarray) -> np.ndarray:
        u = (np.asarray(theta, dtype=float) - self.low) / self._width
        u = np.clip(u, 1e-12, 1 - 1e-12)
        return np.log(u) - np.log1p(-u)


@dataclass(frozen=True)
class SpherePrior:
    """Uniform prior on the unit sphere S^(k-1) in R^k.

    beta and |theta| are confounded in Eq. 3, so only the direction of theta is identified.
    Samplers target ``N(z; 0, I) L(z / |z|)`` on z in R^k and report theta = z / |z|.
    """

    k: int
    # Derived in __post_init__ (not a constructor argument, not compared or shown).
    _norm: float = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        k = check_positive_int(self.k, "k", minimum=2)
        object.__setattr__(self, "k", k)
        log_area = np.log(2.0) + 0.5 * k * np.log(np.pi) - gammaln(0.5 * k)
        object.__setattr__(self, "_norm", -float(log_area))

    kind = "sphere"

    @property
    def dim(self) -> int:
        return self.k

    def log_prob(self, theta: Any, atol: float = 1e-6) -> np.ndarray:
        """``(C,)``: minus the log surface area on the sphere (|theta| = 1 within ``atol``)."""
        t = _as_batch(theta, self.k)
        on = np.abs(np.linalg.norm(t, axis=1) - 1.0) <= atol
        return np.where(on, self._norm, -np.inf)

    def grad_log_prob(self, theta: Any) -> np.ndarray:
        """Zero: the density is constant on the sphere (the Riemannian gradient vanishes)."""
        return np.zeros_like(_as_batch(theta, self.k))

    def hessian_log_prob(self, theta: Any) -> np.ndarray:
        return np.zeros((self.k, self.k))

    def sample(self, n: int, rng: Any) -> np.ndarray:
        n = check_positive_int(n, "n")
        z = as_rng(rng).standard_normal((n, self.k))
        return z / np.linalg.norm(z, axis=1, keepdims=True)

    def to_theta(self, z: np.ndarray) -> np.ndarray:
        return z / np.linalg.norm(z, axis=-1, keepdims=True)

    def from_theta(self, theta: np.ndarray) -> np.ndarray:
        t = np.asarray(theta, dtype=float)
        return t / np.linalg.norm(t, axis=-1, keepdims=True)


Prior = GaussianPrior | BoxPrior | SpherePrior


def check_prior(prior: Any, k: int) -> Prior:
    """The prior must be one of ours and match the feature width ``k``."""
    if not isinstance(prior, GaussianPrior | BoxPrior | SpherePrior):
        raise ConfigError(
            f"prior must be a GaussianPrior, SpherePrior or BoxPrior, got {type(prior).__name__}"
        )
    if isinstance(prior, BoxPrior) and prior.dim == 1 and k > 1:  # scalar bounds broadcast
        prior = BoxPrior(np.full(k, prior.low[0]), np.full(k, prior.high[0]))
    if prior.dim != k:
        raise ShapeError(f"prior has dimension {prior.dim}, but the features have {k} columns")
    return prior
