"""MCMC kernels on a :class:`LogDensity`, vectorised over chains (private).

BlackJAX style: each method is an ``init`` + ``step`` pair of pure functions over small
NamedTuple states; a state holds ``C`` chains at once (``position`` is ``(C, k)``), and one step
evaluates the log density of all chains in a single batched call. The step functions take the
random generator explicitly and return ``(new_state, info)``; nothing is stored between calls.

Kernels:

* random-walk Metropolis-Hastings (``rwmh_*``), optionally with a Cholesky-factor proposal
  shape (``chol``); the paper's baseline is this kernel with one chain and step 0.05;
* Hamiltonian Monte Carlo with a dense mass matrix (``hmc_*``), given as the lower Cholesky
  factor ``chol`` of the *inverse* mass matrix (the posterior-covariance estimate); one
  leapfrog step is preconditioned MALA;
* independence Metropolis-Hastings (``imh_*``) with a multivariate Student-t proposal
  (:class:`TProposal`).

Adaptation helpers (dual averaging of the step size, pooled cross-chain covariance) live here
too; the warm-up schedules that use them are in :mod:`._api`.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple, Protocol

import numpy as np
from scipy.linalg import solve_triangular
from scipy.special import gammaln

from .._errors import NumericalError

LogDensityFn = Callable[[np.ndarray], np.ndarray]
ValueGradFn = Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]]


def _accept(rng: np.random.Generator, log_ratio: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Metropolis acceptance for each chain: ``(is_accepted (C,), acceptance_rate (C,))``."""
    log_ratio = np.where(np.isnan(log_ratio), -np.inf, log_ratio)
    rate = np.exp(np.minimum(log_ratio, 0.0))
    return np.log(rng.random(log_ratio.shape)) < log_ratio, rate


# -- random-walk MH --------------------------------------------------------------------------
class RWMHState(NamedTuple):
    position: np.ndarray  # (C, k)
    logdensity: np.ndarray  # (C,)


class RWMHInfo(NamedTuple):
    acceptance_rate: np.ndarray  # (C,)
    is_accepted: np.ndarray  # (C,) bool


def rwmh_init(position: np.ndarray, logdensity_fn: LogDensityFn) -> RWMHState:
    position = np.array(position, dtype=np.float64, ndmin=2)
    return RWMHState(position, logdensity_fn(position))


def rwmh_step(
    rng: np.random.Generator,
    state: RWMHState,
    logdensity_fn: LogDensityFn,
    step_size: float,
    chol: np.ndarray | None = None,
) -> tuple[RWMHState, RWMHInfo]:
    """Propose ``x + step_size * chol @ xi`` (xi ~ N(0, I)) for every chain."""
    xi = rng.standard_normal(state.position.shape)
    if chol is not None:
        xi = xi @ chol.T
    prop = state.position + step_size * xi
    lp = logdensity_fn(prop)
    ok, rate = _accept(rng, lp - state.logdensity)
    pos = np.where(ok[:, None], prop, state.position)
    return RWMHState(pos, np.where(ok, lp, state.logdensity)), RWMHInfo(rate, ok)


# -- HMC / MALA ------------------------------------------------------------------------------
class HMCState(NamedTuple):
    position: np.ndarray  # (C, k)
    logdensity: np.ndarray  # (C,)
    grad: np.ndarray  # (C, k)


class HMCInfo(NamedTuple):
    acceptance_rate: np.ndarray  # (C,)
    is_accepted: np.ndarray  # (C,)
    energy_error: np.ndarray  # (C,)


def hmc_init(position: np.ndarray, value_and_grad_fn: ValueGradFn) -> HMCState:
    position = np.array(position, dtype=np.float64, ndmin=2)
    val, grad = value_and_grad_fn(position)
    return HMCState(position, val, grad)


def hmc_step(
    rng: np.random.Generator,
    state: HMCState,
    value_and_grad_fn: ValueGradFn,
    step_size: float,
    num_steps: int,
    chol: np.ndarray,
) -> tuple[HMCState, HMCInfo]:
    """One HMC transition (``num_steps`` leapfrog steps) for every chain.

    Works with the whitened momentum v = L^T p ~ N(0, I), where L = ``chol`` is the Cholesky
    factor of the inverse mass matrix; position updates are ``x += eps * v @ L^T``.
    """
    x = state.position
    g = state.grad
    v0 = rng.standard_normal(x.shape)
    v = v0 + 0.5 * step_size * (g @ chol)
    val = state.logdensity
    with np.errstate(over="ignore", invalid="ignore"):
        for i in range(num_steps):
            x = x + step_size * (v @ chol.T)
            try:
                val, g = value_and_grad_fn(x)
            except ValueError:  # diverged far into the tails: reject these chains below
                val, g = np.full(x.shape[0], -np.inf), np.zeros_like(x)
            bad = ~np.isfinite(val)
            if bad.any():
                g = np.where(bad[:, None], 0.0, g)
            v = v + (step_size if i < num_steps - 1 else 0.5 * step_size) * (g @ chol)
        h0 = state.logdensity - 0.5 * np.einsum("ck,ck->c", v0, v0)
        h1 = val - 0.5 * np.einsum("ck,ck->c", v, v)
        err = h1 - h0
    ok, rate = _accept(rng, err)
    ok &= np.isfinite(val)
    new = HMCState(
        np.where(ok[:, None], x, state.position),
        np.where(ok, val, state.logdensity),
        np.where(ok[:, None], g, state.grad),
    )
    return new, HMCInfo(np.where(np.isfinite(err), rate, 0.0), ok, err)


# -- independence MH with a Student-t proposal -----------------------------------------------
class TProposal(NamedTuple):
    """Multivariate Student-t ``t_df(mean, chol chol^T)``; ``df = inf`` is the Gaussian."""

    mean: np.ndarray  # (k,)
    chol: np.ndarray  # (k, k) lower triangular
    df: float

    def sample(self, rng: np.random.Generator, n: int) -> np.ndarray:
        return self.sample_and_log_prob(rng, n)[0]

    def _norm(self) -> float:
        k = self.mean.size
        logdet = float(np.sum(np.log(np.diag(self.chol))))
        if not np.isfinite(self.df):
            return -logdet - 0.5 * k * np.log(2 * np.pi)
        nu = self.df
        return gammaln(0.5 * (nu + k)) - gammaln(0.5 * nu) - 0.5 * k * np.log(nu * np.pi) - logdet

    def _log_kernel(self, q: np.ndarray) -> np.ndarray:
        """Log density from the squared whitened radius ``q`` (n,)."""
        if not np.isfinite(self.df):
            return self._norm() - 0.5 * q
        return self._norm() - 0.5 * (self.df + self.mean.size) * np.log1p(q / self.df)

    def sample_and_log_prob(
        self, rng: np.random.Generator, n: int
    ) -> tuple[np.ndarray, np.ndarray]:
        """``(n, k)`` draws and their ``(n,)`` log density (no triangular solve needed)."""
        k = self.mean.size
        y = rng.standard_normal((n, k))
        if np.isfinite(self.df):
            y *= np.sqrt(self.df / rng.chisquare(self.df, size=n))[:, None]
        q = np.einsum("ck,ck->c", y, y)
        return self.mean + y @ self.chol.T, self._log_kernel(q)

    def log_prob(self, x: np.ndarray) -> np.ndarray:
        y = solve_triangular(self.chol, (x - self.mean).T, lower=True).T
        return self._log_kernel(np.einsum("ck,ck->c", y, y))


class Proposal(Protocol):
    """What the independence sampler needs of a proposal (:class:`TProposal`, the grid's)."""

    def sample_and_log_prob(
        self, rng: np.random.Generator, n: int
    ) -> tuple[np.ndarray, np.ndarray]: ...

    def log_prob(self, x: np.ndarray) -> np.ndarray: ...


class IMHState(NamedTuple):
    position: np.ndarray  # (C, k)
    logdensity: np.ndarray  # (C,)
    logq: np.ndarray  # (C,) proposal log density at the position


class IMHInfo(NamedTuple):
    acceptance_rate: np.ndarray  # (C,)
    is_accepted: np.ndarray  # (C,)
    proposal: np.ndarray  # (C, k) the proposed points (accepted or not)
    log_weight: np.ndarray  # (C,) their importance log-weights log p - log q


def fit_proposal_weighted(
    x: np.ndarray,
    log_w: np.ndarray,
    df: float,
    inflate: float = 1.0,
    base: tuple[np.ndarray, np.ndarray] | None = None,
    base_weight: float = 0.0,
) -> TProposal:
    """t proposal moment-matched to the importance-weighted points ``x`` (n, k).

    The self-normalised weights ``exp(log_w)`` (log p - log q of draws from the proposals
    they were drawn from) are truncated at ``mean * sqrt(n)`` (truncated IS, Ionides 2008),
    which bounds the variance of the moment estimates; every proposal counts, accepted or not.
    With ``base = (mean, cov)`` (the Laplace fit) the estimates are shrunk towards it as if it
    were ``base_weight`` extra effective draws, so a few hundred draws in 16-D cannot make
    the proposal worse than the Laplace start.
    """
    lw = np.where(np.isfinite(log_w), log_w, -np.inf)
    if not np.any(np.isfinite(lw)):  # no proposal landed where the posterior is positive
        if base is None:
            raise NumericalError("every proposal has zero posterior density; cannot refit")
        bm, bc = base
        cov0 = bc * (df - 2) / df if np.isfinite(df) and df > 2 else bc
        return TProposal(np.array(bm, dtype=float), safe_cholesky(cov0 * inflate**2), df)
    w = np.exp(lw - lw.max())
    w = np.minimum(w, w.mean() * np.sqrt(w.size))
    w /= w.sum()
    mean = w @ x
    d = x - mean
    cov = (d * w[:, None]).T @ d
    ess = 1.0 / float(w @ w)
    if base is not None and base_weight > 0:
        a = ess / (ess + base_weight)
        bm, bc = base
        mean_new = a * mean + (1 - a) * bm
        cov = a * (cov + np.outer(mean - mean_new, mean - mean_new)) + (1 - a) * (
            bc + np.outer(bm - mean_new, bm - mean_new)
        )
        mean = mean_new
    else:
        ridge = 1e-3 * float(np.mean(np.diag(cov))) * np.eye(x.shape[1])
        cov = (ess / (ess + 5.0)) * cov + (5.0 / (ess + 5.0)) * ridge
    if np.isfinite(df) and df > 2:
        cov = cov * (df - 2) / df
    return TProposal(mean, safe_cholesky(cov * inflate**2), df)


def imh_init(position: np.ndarray, logdensity_fn: LogDensityFn, proposal: Proposal) -> IMHState:
    position = np.array(position, dtype=np.float64, ndmin=2)
    return IMHState(position, logdensity_fn(position), proposal.log_prob(position))


def imh_step(
    rng: np.random.Generator,
    state: IMHState,
    logdensity_fn: LogDensityFn,
    proposal: Proposal,
) -> tuple[IMHState, IMHInfo]:
    """Propose a fresh independent draw for every chain; accept with the weight ratio."""
    prop, lq = proposal.sample_and_log_prob(rng, state.position.shape[0])
    lp = logdensity_fn(prop)
    ok, rate = _accept(rng, (lp - lq) - (state.logdensity - state.logq))
    new = IMHState(
        np.where(ok[:, None], prop, state.position),
        np.where(ok, lp, state.logdensity),
        np.where(ok, lq, state.logq),
    )
    return new, IMHInfo(rate, ok, prop, lp - lq)


# -- adaptation helpers ----------------------------------------------------------------------
class DualAveraging:
    """Nesterov dual averaging of log step size towards a target acceptance (Hoffman & Gelman).

    One scalar step size shared by all chains; it is fed the mean acceptance over chains.
    """

    def __init__(
        self,
        step_size: float,
        target: float,
        t0: float = 10.0,
        gamma: float = 0.05,
        kappa: float = 0.75,
    ) -> None:
        self.reset(step_size)
        self.target, self.t0, self.gamma, self.kappa = target, t0, gamma, kappa

    def reset(self, step_size: float) -> None:
        self.mu = float(np.log(10.0 * step_size))
        self.log_eps = float(np.log(step_size))
        self.log_eps_bar = 0.0
        self.h_bar = 0.0
        self.t = 0

    def update(self, acceptance: float) -> float:
        self.t += 1
        eta = 1.0 / (self.t + self.t0)
        self.h_bar = (1 - eta) * self.h_bar + eta * (self.target - acceptance)
        self.log_eps = self.mu - np.sqrt(self.t) / self.gamma * self.h_bar
        w = self.t ** (-self.kappa)
        self.log_eps_bar = w * self.log_eps + (1 - w) * self.log_eps_bar
        return float(np.exp(self.log_eps))

    @property
    def final(self) -> float:
        return float(np.exp(self.log_eps_bar))


def pooled_cov(x: np.ndarray, shrink: float = 5.0) -> np.ndarray:
    """Sample covariance of ``x`` (n, k), shrunk towards a small diagonal as in Stan."""
    n = x.shape[0]
    c = np.cov(x, rowvar=False).reshape(x.shape[1], x.shape[1])
    scale = float(np.mean(np.diag(c))) if np.all(np.isfinite(c)) else 1.0
    return (n / (n + shrink)) * c + (shrink / (n + shrink)) * 1e-3 * scale * np.eye(x.shape[1])


def safe_cholesky(cov: np.ndarray) -> np.ndarray:
    """Cholesky factor, adding jitter until the matrix is positive definite."""
    if not np.all(np.isfinite(cov)):
        raise NumericalError(
            "a proposal covariance is not finite (the posterior is too wide or too narrow for "
            "float64 at this feature scale)"
        )
    cov = 0.5 * (cov + cov.T)
    jitter = 0.0
    base = float(np.mean(np.abs(np.diag(cov)))) or 1.0
    for _ in range(12):
        try:
            return np.linalg.cholesky(cov + jitter * np.eye(cov.shape[0]))
        except np.linalg.LinAlgError:
            jitter = base * 1e-10 if jitter == 0 else 10.0 * jitter
    w, v = np.linalg.eigh(cov)
    return np.linalg.cholesky((v * np.maximum(w, base * 1e-8)) @ v.T)
