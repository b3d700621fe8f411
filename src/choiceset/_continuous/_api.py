"""``sample_posterior``: the common driver of the samplers, warm-up schedules and the
:class:`PosteriorSamples` record (private).

Methods (``method=``):

``"mh"``
    The paper's baseline: one random-walk Metropolis-Hastings chain, isotropic Gaussian
    proposal of fixed ``step_size`` (default 0.05), no adaptation, started from a prior draw;
    ``warmup`` draws are discarded as burn-in.
``"rwmh"``
    Many-chain (default 64) vectorised random-walk MH, started from prior draws; during warm-up
    one shared isotropic step size is tuned by dual averaging to acceptance 0.234
    (``adapt_cov=True`` also learns a pooled proposal covariance).
``"hmc"``
    Many-chain HMC with a dense mass matrix. Chains start from draws of the Laplace
    approximation, whose covariance is the first mass matrix; warm-up re-estimates the
    covariance from all chains pooled (two windows, at 40 % and 85 % of warm-up) and tunes
    one shared step size by dual averaging to acceptance 0.75; nothing adapts after warm-up.
    Each transition integrates for a random length ``t ~ U((1 - jitter) L, (1 + jitter) L)``
    with ``L = trajectory_length`` (default pi/2 in whitened units: a quarter period of the
    Gaussian part, so successive draws are nearly uncorrelated; ``jitter`` 0.25) using
    ``ceil(t / step)`` leapfrog steps. At the end of every warm-up window, chains whose
    acceptance is below a tenth of the pooled mean move onto healthy chains (``reset_stuck``,
    default on), and the truncated log-partition is switched on or off from the chains'
    positions (:func:`choose_truncation`).
``"mala"``
    The same as ``"hmc"`` with one leapfrog step (preconditioned Langevin), target 0.574,
    step size jittered by +-25 %.
``"imh"``
    Many-chain independence MH with a multivariate Student-t proposal (``df`` default 20:
    polynomial tails, so the weights p/q stay bounded under the Gaussian-tailed posteriors
    of all three priors, yet close enough to a Gaussian to accept ~90 % near-Gaussian moves)
    centred at the Laplace approximation. During warm-up the proposal is refitted twice (at
    half and at the end of warm-up) to the importance-weighted moments of all the proposals
    made so far (truncated IS weights p/q), shrunk towards the Laplace fit as if it were
    ``laplace_weight * k`` (default 10 k) effective draws, then frozen.
``"grid"``
    For a :class:`SpherePrior` with fixed beta and k <= 4 (:mod:`._grid`): a deterministic
    branch-and-bound refinement of the cube-sphere into cells, each with a rigorous upper
    bound of the log-likelihood (concavity of Eq. 4 in theta), then many-chain independence
    MH whose proposal draws a cell with probability proportional to area x exp(bound), a
    direction uniformly in the cell's face box and a chi_k radius: the weights p/q are bounded,
    so the chain is uniformly ergodic and its acceptance is about the proposal's efficiency.
    Options: ``initial_level`` (default 2: 4^(k-1) boxes per face), ``efficiency`` (0.7: the
    refinement's target of the estimated efficiency), ``margin`` (40 nats: cells whose bound is
    that far below the best value are never split), ``max_cells`` (200,000 leaves) and
    ``max_depth`` (24 levels for k <= 3, 18 for k = 4); warm-up 20. The record's ``grid``
    says what the refinement did; a warning says when a budget stopped it before the target.
``"auto"``
    A :class:`SpherePrior` with fixed beta and k <= 3 uses ``"grid"`` (no Laplace fit).
    Otherwise fits the Laplace approximation and runs its importance-sampling check (256
    draws): if the relative IS effective sample size is at least 0.5 and the PSIS Pareto k at
    most 0.7, the posterior is close to Gaussian and ``"imh"`` is used; otherwise ``"hmc"``.

With ``rationality_prior`` (and ``rationality=None``) every method samples x = (z, log beta)
in R^(k+1) from :class:`~._density.JointLogDensity` (Jacobian of log beta included, analytic
gradient in log beta), with the same options and defaults; the record then carries
``rationality_samples``.
"""

from __future__ import annotations

import numbers
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from .._errors import ConfigError, NumericalError, UnknownNameError
from .._validation import as_matrix, as_rng, check_positive_int
from ._density import JointLogDensity, LogDensity, make_log_density, with_truncation
from ._diagnostics import ESS_MIN, MIN_DIAGNOSTIC_DRAWS, RHAT_MAX, summarize
from ._grid import (
    AUTO_MAX_DIM,
    GRID_DEFAULTS,
    GridInfo,
    GridProposal,
    build_grid,
    check_grid_target,
)
from ._laplace import Laplace, laplace_from_density
from ._priors import Prior, SpherePrior
from ._rationality import LOG_BETA_BOUND, RationalityPrior
from ._samplers import (
    DualAveraging,
    TProposal,
    fit_proposal_weighted,
    hmc_init,
    hmc_step,
    imh_init,
    imh_step,
    pooled_cov,
    rwmh_init,
    rwmh_step,
    safe_cholesky,
)

#: ``"auto"`` uses the Laplace-based independence sampler when the relative importance-sampling
#: ESS of the Laplace check is at least this (the independence sampler's draws are then nearly
#: independent) ...
AUTO_ESS_FRACTION = 0.5
#: ... and the PSIS Pareto k is at most this (the usual PSIS reliability bound; with nearly
#: constant weights k-hat itself is noisy, so the ESS fraction is the main criterion).
AUTO_PARETO_K = 0.7


@dataclass(frozen=True)
class PosteriorSamples:
    """Posterior draws of the reward weights and their diagnostics.

    Attributes:
        samples: ``(chains, draws, k)`` theta after warm-up (unit vectors for a sphere prior).
        ess: ``(k,)`` bulk effective sample size (ArviZ).
        rhat: ``(k,)`` rank-normalised split R-hat (ArviZ).
        mean: ``(k,)`` posterior mean estimate.
        mcse: ``(k,)`` Monte Carlo standard error of ``mean`` (ArviZ).
        acceptance: mean acceptance rate after warm-up.
        method: the sampler that ran (``"auto"`` is resolved).
        seconds: wall time of set-up, warm-up and sampling (diagnostics excluded).
        ess_per_second: ``min(ess) / seconds``.
        warnings: messages of failed checks (R-hat > 1.01, min ESS < 100, ...).
        rationality_samples: ``(chains, draws)`` beta when it was inferred
            (``rationality_prior``), else ``None``.
        rationality_ess, rationality_rhat, rationality_mcse: bulk ESS, R-hat and the MCSE of
            the mean of beta (NaN when beta was fixed); they enter ``ess_per_second`` and the
            warnings like any coordinate of theta.
        target_reached: with ``target_ess``: whether min bulk ESS >= target and R-hat <= 1.01
            were reached (``None`` without a target).
        stopped_by: what ended the sampling: ``"num_samples"``, ``"target"`` or
            ``"max_seconds"``.
        grid: for ``method="grid"``, what its refinement did (:class:`GridInfo`: cells,
            depth, efficiency, evaluations, rounds, stopped_by, seconds), else ``None``.
    """

    samples: np.ndarray
    ess: np.ndarray
    rhat: np.ndarray
    mean: np.ndarray
    mcse: np.ndarray
    acceptance: float
    method: str
    seconds: float
    ess_per_second: float
    warnings: tuple[str, ...] = ()
    rationality_samples: np.ndarray | None = None
    rationality_ess: float = float("nan")
    rationality_rhat: float = float("nan")
    rationality_mcse: float = float("nan")
    target_reached: bool | None = None
    stopped_by: str = "num_samples"
    grid: GridInfo | None = None

    def __post_init__(self) -> None:
        s = np.array(self.samples, dtype=float, copy=True)
        if s.ndim != 3:
            raise ConfigError(f"samples must be (chains, draws, k), got shape {s.shape}")
        k = s.shape[2]
        s.setflags(write=False)
        object.__setattr__(self, "samples", s)
        for name in ("ess", "rhat", "mean", "mcse"):
            v = np.array(getattr(self, name), dtype=float, copy=True).reshape(-1)
            if v.shape != (k,):
                raise ConfigError(f"{name} must have shape ({k},), got {v.shape}")
            v.setflags(write=False)
            object.__setattr__(self, name, v)
        if self.rationality_samples is not None:
            b = np.array(self.rationality_samples, dtype=float, copy=True)
            if b.shape != s.shape[:2]:
                raise ConfigError(
                    f"rationality_samples must have shape {s.shape[:2]}, got {b.shape}"
                )
            if not np.all(np.isfinite(b) & (b > 0)):
                raise ConfigError("rationality_samples must be finite and > 0")
            b.setflags(write=False)
            object.__setattr__(self, "rationality_samples", b)

    @property
    def infers_rationality(self) -> bool:
        return self.rationality_samples is not None

    @property
    def rationality_mean(self) -> float:
        """Posterior mean of beta (NaN when beta was fixed)."""
        if self.rationality_samples is None:
            return float("nan")
        return float(self.rationality_samples.mean())

    @property
    def rationality_sd(self) -> float:
        """Posterior standard deviation of beta (NaN when beta was fixed)."""
        if self.rationality_samples is None:
            return float("nan")
        return float(self.rationality_samples.std(ddof=1))

    @property
    def num_chains(self) -> int:
        return int(self.samples.shape[0])

    @property
    def num_draws(self) -> int:
        return int(self.samples.shape[1])

    @property
    def dim(self) -> int:
        return int(self.samples.shape[2])

    @property
    def flat(self) -> np.ndarray:
        """``(chains * draws, k)`` all draws."""
        return self.samples.reshape(-1, self.dim)

    @property
    def sd(self) -> np.ndarray:
        """``(k,)`` posterior standard deviation estimate."""
        return self.flat.std(axis=0, ddof=1)


# -- common loop ---------------------------------------------------------------------------
class _Budget:
    """Stop rule of :func:`_collect` for ``target_ess`` / ``max_seconds``.

    The wall-clock deadline is checked after every transition; the target (min bulk ESS >=
    ``target_ess`` and max R-hat <= :data:`RHAT_MAX`, beta included when it is inferred) is
    checked in rounds fixed by the draw count alone: first at 50 draws per chain, then after
    25 % more draws (at least 25), so the diagnostics cost a bounded fraction of the sampling
    and a run with ``target_ess`` and no ``max_seconds`` stops at the same draw on any machine
    (same seed, same numbers). Only ``max_seconds`` depends on the machine's speed.
    """

    def __init__(
        self, ld: LogDensity | JointLogDensity, target_ess: float | None, deadline: float | None
    ) -> None:
        self.ld, self.target_ess, self.deadline = ld, target_ess, deadline
        self.next_check = 50
        self.reason = "num_samples"

    def __call__(self, z: np.ndarray, n: int) -> bool:
        if self.deadline is not None and n >= 2 * MIN_DIAGNOSTIC_DRAWS:
            if time.perf_counter() >= self.deadline:
                self.reason = "max_seconds"
                return True
        if self.target_ess is None or n < self.next_check:
            return False
        ess, rhat, _ = _diagnostics(self.ld, z[:, :n])
        if float(np.min(ess)) >= self.target_ess and float(np.max(rhat)) <= RHAT_MAX:
            self.reason = "target"
            return True
        self.next_check = n + max(25, int(np.ceil(0.25 * n)))
        return False


def _diagnostics(
    ld: LogDensity | JointLogDensity, z: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Bulk ESS, R-hat and MCSE of theta (and beta, last, when it is inferred) of draws z."""
    theta = ld.to_theta(z)
    if isinstance(ld, JointLogDensity):
        return summarize(np.concatenate([theta, ld.to_rationality(z)[:, :, None]], axis=2))
    return summarize(theta)


def _collect(
    step: Callable[[np.random.Generator, Any], tuple[Any, Any]],
    state: Any,
    rng: np.random.Generator,
    num_samples: int,
    stop: Callable[[np.ndarray, int], bool] | None = None,
) -> tuple[Any, np.ndarray, float]:
    """Run ``num_samples`` transitions (fewer when ``stop(draws, n)`` says so); return final
    state, ``(C, draws, k)`` z, acceptance."""
    c, k = state.position.shape
    out = np.empty((c, num_samples, k))
    acc = 0.0
    outside = np.zeros(c, dtype=bool)
    for i in range(num_samples):
        state, info = step(rng, state)
        out[:, i] = state.position
        outside |= ~np.isfinite(state.logdensity)
        acc += float(info.acceptance_rate.mean())
        if stop is not None and i + 1 < num_samples and stop(out, i + 1):
            out = out[:, : i + 1]
            num_samples = i + 1
            break
    if outside.any():  # a draw of zero posterior density is no posterior draw
        raise NumericalError(
            f"{int(outside.sum())} of {c} chains kept draws of zero posterior density (they "
            "never reached the posterior's support during warm-up); the posterior is too "
            "concentrated for this sampler at this feature scale: use more warm-up, another "
            "method, or find_map / laplace"
        )
    return state, out, acc / num_samples


def _options(method: str, given: dict[str, Any], defaults: dict[str, Any]) -> dict[str, Any]:
    unknown = sorted(set(given) - set(defaults))
    if unknown:
        raise ConfigError(
            f"unknown option(s) {unknown} for method {method!r}; known: {sorted(defaults)}"
        )
    for name, value in given.items():
        _check_option(method, name, value)
    return {**defaults, **given}


#: The accepted values of each method option: (kind, lower, upper (exclusive), lower bound
#: inclusive, None allowed). Kinds: "real" (finite), "df" (a real, +inf allowed), "int", "bool".
_OPTION_RULES: dict[str, tuple[str, float, float, bool, bool]] = {
    "step_size": ("real", 0.0, np.inf, False, True),
    "target_accept": ("real", 0.0, 1.0, False, False),
    "adapt_cov": ("bool", 0.0, 0.0, True, False),
    "trajectory_length": ("real", 0.0, np.inf, False, False),
    "num_steps": ("int", 1, np.inf, True, True),
    "max_steps": ("int", 1, np.inf, True, False),
    "jitter": ("real", 0.0, 1.0, True, False),
    "reset_stuck": ("bool", 0.0, 0.0, True, True),
    "df": ("df", 0.0, np.inf, False, False),
    "scale": ("real", 0.0, np.inf, False, False),
    "refit": ("bool", 0.0, 0.0, True, False),
    "laplace_weight": ("real", 0.0, np.inf, True, False),
    "initial_level": ("int", 0, np.inf, True, False),
    "efficiency": ("real", 0.0, 1.0, False, False),
    "margin": ("real", 0.0, np.inf, False, False),
    "max_cells": ("int", 1, np.inf, True, False),
    "max_depth": ("int", 1, np.inf, True, True),
}


def _check_option(method: str, name: str, value: Any) -> None:
    """Refuse a method option of the wrong type or range with a ConfigError naming it."""
    kind, lo, hi, lo_incl, none_ok = _OPTION_RULES[name]
    none_ok = none_ok and not (name == "step_size" and method in ("mh", "rwmh"))  # no auto
    where = f"option {name!r} of method {method!r}"
    if value is None:
        if none_ok:
            return
        raise ConfigError(f"{where} must be given, got None")
    if kind == "bool":
        if not isinstance(value, bool | np.bool_):
            raise ConfigError(f"{where} must be True or False, got {value!r}")
        return
    if kind == "int":
        if isinstance(value, bool) or not isinstance(value, numbers.Integral):
            raise ConfigError(f"{where} must be an integer >= {lo}, got {value!r}")
        if value < lo:
            raise ConfigError(f"{where} must be >= {lo}, got {value}")
        return
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise ConfigError(f"{where} must be a real number, got {value!r}")
    v = float(value)
    if np.isnan(v) or (kind == "real" and not np.isfinite(v)):
        raise ConfigError(f"{where} must be finite, got {v}")
    above = v >= lo if lo_incl else v > lo
    below = v < hi or (kind == "df" and v == np.inf)  # upper bounds are exclusive
    if not (above and below):
        low = "[" if lo_incl else "("
        raise ConfigError(f"{where} must lie in {low}{lo:g}, {hi:g}), got {v:g}")


def _prior_init(ld: LogDensity | JointLogDensity, n: int, rng: np.random.Generator) -> np.ndarray:
    prior = ld.prior
    if isinstance(ld, JointLogDensity):
        k = ld.theta_dim
        z = rng.standard_normal((n, k)) if isinstance(prior, SpherePrior) else None
        z = prior.from_theta(prior.sample(n, rng)) if z is None else z
        return np.column_stack([z, ld.rationality_prior.sample_log_beta(n, rng)])
    if isinstance(prior, SpherePrior):
        return rng.standard_normal((n, ld.dim))
    return ld.from_theta(prior.sample(n, rng))


def chi_draws(k: int, n: int, rng: np.random.Generator) -> np.ndarray:
    """``(n,)`` draws of the chi distribution with ``k`` degrees of freedom: the square root of
    ``rng.chisquare(k, n)``, which is what ``scipy.stats.chi.rvs(k, size=n, random_state=rng)``
    computes (the same numbers, the same draws from ``rng``; tested), without importing
    ``scipy.stats`` (about half a second)."""
    return np.sqrt(rng.chisquare(k, n))


def _gaussian_in_z(
    lap: Laplace, ld: LogDensity | JointLogDensity, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    """Mean and covariance of the Laplace approximation in the sampler's z coordinates."""
    if lap.space != "tangent":
        return np.array(lap.mean), np.array(lap.cov)
    if lap.joint:  # z = r u with r ~ chi_k; log beta as drawn
        n, k = 4096, lap.dim
        x = lap.sample_coords(n, rng)
        r = chi_draws(k, n, rng)
        z = np.column_stack([lap._theta_of(x) * r[:, None], x[:, k]])
        return z.mean(axis=0), pooled_cov(z)
    # sphere: z = r u with u ~ Laplace on the sphere and r ~ chi_k, moment matched
    n = 4096
    u = lap.sample(n, rng)
    r = chi_draws(ld.dim, n, rng)
    z = u * r[:, None]
    return z.mean(axis=0), pooled_cov(z)


#: The truncated log-partition is on for the next phase of a run when it keeps at most this
#: fraction of the terms (median over the points it is decided at): 2 % where the features
#: fill at least 1 MiB (2^17 float64 entries: the dense products are then bound by packing the
#: features, not by arithmetic), 1 % below. Measured (k 16, beta 10, one core): at M 1e4 the
#: truncated form is 1.5-1.6x faster than the dense one with 1.2 % kept; at M 1e3 and 3e3 it
#: is 0.65-0.82x with 2.5-2.9 % kept and 1.4-2.8x with 0.3 % kept.
TRUNCATE_MAX_KEPT = (0.01, 0.02)
TRUNCATE_LARGE_FEATURES = 1 << 17


def choose_truncation(
    ld: LogDensity | JointLogDensity, points: np.ndarray
) -> LogDensity | JointLogDensity:
    """The density with the truncated log-partition on when, at the ``points`` (n, dim), it
    would keep at most :data:`TRUNCATE_MAX_KEPT` of the terms (median over the points).

    The samplers decide at the start (the Gaussian fit's mean and the points one standard
    deviation out along its Cholesky axes, see :func:`_sigma_points`) and again at the chains'
    positions at the end of every warm-up window (the fit can sit far from the bulk of a skewed
    posterior). The choice, like the truncation itself, changes numbers only at rounding, and
    it depends on the chains' states only, so the same seed gives the same numbers.
    """
    large = ld.rows * ld.dim >= TRUNCATE_LARGE_FEATURES
    limit = TRUNCATE_MAX_KEPT[int(large)]
    return with_truncation(ld, bool(np.median(ld.kept_fraction(points)) <= limit))


def _sigma_points(mean_z: np.ndarray, chol: np.ndarray) -> np.ndarray:
    return np.vstack([mean_z, mean_z + chol.T, mean_z - chol.T])


def _enough(points: list[np.ndarray], dim: int) -> bool:
    """Whether pooled warm-up points ``[(C, dim), ...]`` can estimate a covariance (more points
    than dimensions; with fewer the current metric is kept)."""
    return sum(p.shape[0] for p in points) > dim


def _in_support(ld: LogDensity | JointLogDensity, z0: np.ndarray, centre: np.ndarray) -> np.ndarray:
    """Starting points drawn from a Gaussian fit, with those of zero posterior density (e.g. a
    log beta beyond its bound) moved to the fit's centre when that has positive density."""
    bad = ~np.isfinite(ld.value_unchecked(z0))
    if bad.any() and np.isfinite(ld.value_unchecked(centre[None])[0]):
        z0 = z0.copy()
        z0[bad] = centre
    return z0


# -- the methods -----------------------------------------------------------------------------
def _run_rw(
    ld: LogDensity | JointLogDensity,
    rng: np.random.Generator,
    num_samples: int,
    num_chains: int,
    warmup: int,
    init: np.ndarray | None,
    opts: dict[str, Any],
    single: bool,
    stop: Callable[[np.ndarray, int], bool] | None = None,
) -> tuple[Any, np.ndarray, float]:
    z0 = _prior_init(ld, num_chains, rng) if init is None else init
    state = rwmh_init(z0, ld.value_unchecked)
    eps = float(opts["step_size"])
    if eps <= 0:
        raise ConfigError("step_size must be > 0")
    chol = None
    if not single and warmup:
        da = DualAveraging(eps, float(opts["target_accept"]))
        keep = []
        for i in range(warmup):
            state, info = rwmh_step(rng, state, ld.value_unchecked, eps, chol)
            eps = da.update(float(info.acceptance_rate.mean()))
            if opts["adapt_cov"]:
                keep.append(state.position)
                pts = keep[len(keep) // 2 :]
                if i + 1 in (warmup // 2, (3 * warmup) // 4) and _enough(pts, ld.dim):
                    chol = safe_cholesky(pooled_cov(np.concatenate(pts)))
                    da.reset(eps)
        eps = da.final
    else:
        for _ in range(warmup):
            state, _ = rwmh_step(rng, state, ld.value_unchecked, eps, None)
    step = lambda g, s: rwmh_step(g, s, ld.value_unchecked, eps, chol)  # noqa: E731
    return _collect(step, state, rng, num_samples, stop)


def _run_hmc(
    ld: LogDensity | JointLogDensity,
    rng: np.random.Generator,
    num_samples: int,
    num_chains: int,
    warmup: int,
    init: np.ndarray | None,
    opts: dict[str, Any],
    lap_z: tuple[np.ndarray, np.ndarray],
    stop: Callable[[np.ndarray, int], bool] | None = None,
) -> tuple[Any, np.ndarray, float]:
    """HMC (or MALA with ``num_steps=1``) with a randomised trajectory length.

    Every transition draws one trajectory length ``t ~ U((1 - j) L, (1 + j) L)`` (shared by the
    chains, independent of the state, so each transition is a valid mixture of HMC kernels) and
    integrates it with ``n = ceil(t / eps)`` steps of size ``t / n``. With the dense mass matrix
    the posterior is whitened, so ``L = pi / 2`` is a quarter period of its Gaussian part:
    successive draws are nearly uncorrelated in both theta and |theta - median| (a fixed
    length near a half period makes the draws antithetic, x -> -x, which correlates the
    folded draws and inflates ArviZ's folded R-hat on short chains).
    """
    mean_z, cov_z = lap_z
    chol = safe_cholesky(cov_z)
    ld = choose_truncation(ld, _sigma_points(mean_z, chol))
    if init is None:
        init = _in_support(ld, mean_z + rng.standard_normal((num_chains, ld.dim)) @ chol.T, mean_z)
    vg = ld.value_and_grad_unchecked
    state = hmc_init(init, vg)
    length = float(opts["trajectory_length"])
    max_steps = int(opts["max_steps"])
    fixed_steps = opts["num_steps"]
    jitter = float(opts["jitter"])
    if not (length > 0 and 0 <= jitter < 1):
        raise ConfigError("trajectory_length must be > 0 and jitter in [0, 1)")
    eps = float(opts["step_size"]) if opts["step_size"] else min(1.0, length)

    def transition(g: np.random.Generator, s: Any, e: float) -> tuple[Any, Any]:
        u = 1 + jitter * (2 * g.random() - 1)
        if fixed_steps is not None:  # MALA / fixed-step HMC: jitter the step size
            return hmc_step(g, s, vg, e * u, int(fixed_steps), chol)
        t = length * u
        n = int(min(max_steps, max(1, np.ceil(t / e))))
        return hmc_step(g, s, vg, min(e, t / n), n, chol)

    da = DualAveraging(eps, float(opts["target_accept"]))
    # windows: [0, w1) fast start (step size only); [w1, w2) and [w2, w3) pooled covariance
    # windows (dense mass matrix from all chains); [w3, warmup) step size with the final metric
    w1, w2, w3 = int(0.15 * warmup), int(0.4 * warmup), int(0.85 * warmup)
    keep: list[np.ndarray] = []
    reset = bool(opts["reset_stuck"])
    window_acc = np.zeros(state.position.shape[0])
    window_len = 0
    for i in range(warmup):
        state, info = transition(rng, state, eps)
        eps = da.update(float(info.acceptance_rate.mean()))
        if reset:
            window_acc += info.acceptance_rate
            window_len += 1
            if i + 1 in (w1, w2, w3, warmup):
                state = _reset_stuck(state, window_acc / window_len, rng)
                window_acc[:] = 0.0
                window_len = 0
        if w1 <= i < w3:
            keep.append(state.position)
        if i + 1 in (w1, w2, w3, warmup):
            ld = choose_truncation(ld, state.position)
            vg = ld.value_and_grad_unchecked
        if i + 1 in (w2, w3) and _enough(keep, ld.dim):
            chol = safe_cholesky(pooled_cov(np.concatenate(keep)))
            state = hmc_init(state.position, vg)
            keep = []
            eps = max(eps, 0.3 * length) if fixed_steps is None else eps
            da.reset(eps)
    if warmup:
        eps = da.final
    step = lambda g, s: transition(g, s, eps)  # noqa: E731
    return _collect(step, state, rng, num_samples, stop)


def _reset_stuck(state: Any, acc: np.ndarray, rng: np.random.Generator) -> Any:
    """Warm-up only: move chains whose mean acceptance over the last window is below a tenth of
    the pooled mean (stuck where the shared step size is far too large for the local curvature,
    e.g. a funnel neck) onto the current state of randomly chosen healthy chains."""
    stuck = acc < 0.1 * acc.mean()
    if not stuck.any() or stuck.all():
        return state
    donors = rng.choice(np.flatnonzero(~stuck), size=int(stuck.sum()))
    idx = np.arange(acc.size)
    idx[stuck] = donors
    return type(state)(*(a[idx] for a in state))


def _run_imh(
    ld: LogDensity | JointLogDensity,
    rng: np.random.Generator,
    num_samples: int,
    num_chains: int,
    warmup: int,
    init: np.ndarray | None,
    opts: dict[str, Any],
    lap_z: tuple[np.ndarray, np.ndarray],
    stop: Callable[[np.ndarray, int], bool] | None = None,
) -> tuple[Any, np.ndarray, float]:
    """Independence MH; warm-up refits the t proposal to importance-weighted proposals."""
    mean_z, cov_z = lap_z
    df = float(opts["df"])
    if not df > 0:
        raise ConfigError("df must be > 0 (inf for a Gaussian proposal)")
    scale = float(opts["scale"])
    cov = cov_z * (df - 2) / df if np.isfinite(df) and df > 2 else cov_z
    prop = TProposal(mean_z, safe_cholesky(cov * scale**2), df)
    ld = choose_truncation(ld, _sigma_points(mean_z, safe_cholesky(cov_z)))
    z0 = _in_support(ld, prop.sample(rng, num_chains), mean_z) if init is None else init
    state = imh_init(z0, ld.value_unchecked, prop)
    refits = (warmup // 2, warmup) if opts["refit"] else ()
    xs: list[np.ndarray] = []
    lws: list[np.ndarray] = []
    for i in range(warmup):
        state, info = imh_step(rng, state, ld.value_unchecked, prop)
        xs.append(info.proposal)
        lws.append(info.log_weight)
        if i + 1 in (warmup // 2, warmup):  # at the points it evaluates: the proposals
            ld = choose_truncation(ld, np.concatenate(xs[-4:]))
        if i + 1 in refits:  # all warm-up proposals so far, each weighted against its own q
            prop = fit_proposal_weighted(
                np.concatenate(xs),
                np.concatenate(lws),
                df,
                scale,
                base=(mean_z, cov_z),
                base_weight=float(opts["laplace_weight"]) * ld.dim,
            )
            state = state._replace(logq=prop.log_prob(state.position))
    step = lambda g, s: imh_step(g, s, ld.value_unchecked, prop)  # noqa: E731
    return _collect(step, state, rng, num_samples, stop)


def _run_grid(
    ld: LogDensity,
    rng: np.random.Generator,
    num_samples: int,
    num_chains: int,
    warmup: int,
    init: np.ndarray | None,
    prop: GridProposal,
    stop: Callable[[np.ndarray, int], bool] | None = None,
) -> tuple[Any, np.ndarray, float]:
    """Independence MH with the grid's fixed proposal; chains start from proposal draws."""
    z0 = prop.sample(rng, num_chains) if init is None else init
    state = imh_init(z0, ld.value_unchecked, prop)
    for _ in range(warmup):  # burn-in only: the proposal is fixed
        state, _ = imh_step(rng, state, ld.value_unchecked, prop)
    step = lambda g, s: imh_step(g, s, ld.value_unchecked, prop)  # noqa: E731
    return _collect(step, state, rng, num_samples, stop)


_DEFAULTS: dict[str, dict[str, Any]] = {
    "mh": {"step_size": 0.05},
    "rwmh": {"step_size": 0.1, "target_accept": 0.234, "adapt_cov": False},
    "hmc": {
        "trajectory_length": float(np.pi / 2),
        "step_size": None,
        "num_steps": None,
        "target_accept": 0.75,
        "max_steps": 64,
        "jitter": 0.25,
        "reset_stuck": True,
    },
    "mala": {"step_size": None, "target_accept": 0.574, "jitter": 0.2, "reset_stuck": True},
    "imh": {"df": 20.0, "scale": 1.0, "refit": True, "laplace_weight": 10.0},
    "grid": dict(GRID_DEFAULTS),
}


#: Default chains: as many as make one batched evaluation touch about this many
#: ``chains x rows x k`` feature entries (see :func:`default_chains`).
CHAIN_WORK = 1 << 20


def default_chains(method: str, rows: int, dim: int = 1) -> int:
    """Chains run together when ``num_chains`` is not given, by the cost of an evaluation.

    ``"mh"`` is one chain. The many-chain methods run the largest power of two of chains, from
    8 to 256, for which one batched evaluation touches at most :data:`CHAIN_WORK` (about a
    million) ``chains x rows x k`` feature entries. Small problems get 256 chains (an evaluation
    is then mostly Python overhead, so more chains are nearly free); above about a million
    entries an evaluation's time grows in proportion to the chains (memory bandwidth), so more
    chains only multiply the draws and the wall time of ``num_samples`` per chain without
    raising ESS per second, and the default falls to 8 (still enough chains for R-hat).
    Measured at k 16, M 1e4, beta 10 (HMC, 1000 draws per chain, one core): 4 / 8 / 16 / 32
    chains take 10.0 / 10.3 / 17.2 / 28.1 s for 126 / 291 / 369 / 444 ESS/s; the default
    there is 8, the shortest wait for the draws asked for.
    """
    if method == "mh":
        return 1
    work = max(1, int(rows)) * max(1, int(dim))
    chains = 256
    while chains > 8 and chains * work > CHAIN_WORK:
        chains //= 2
    return chains


_WARMUP = {"mh": 1000, "rwmh": 1000, "hmc": 300, "mala": 500, "imh": 100, "grid": 20}
METHODS = ("auto", *_DEFAULTS)


def sample_posterior(
    demo_features: Any,
    choice_sets: Any,
    rationality: float | None = None,
    *,
    prior: Prior,
    method: str = "auto",
    rng: Any,
    num_samples: int = 1000,
    num_chains: int | None = None,
    warmup: int | None = None,
    init: Any = None,
    rationality_prior: RationalityPrior | None = None,
    target_ess: float | None = None,
    max_seconds: float | None = None,
    **method_options: Any,
) -> PosteriorSamples:
    """Draw reward weights theta from the posterior of Eq. 4 by MCMC.

    Args:
        demo_features: ``(N, k)`` demonstration features.
        choice_sets: a :class:`~choiceset.ChoiceSets`, a shared ``(M, k)`` array, or a list of N
            arrays.
        rationality: beta >= 0 (fixed, as in the paper); ``None`` with ``rationality_prior``.
        prior: :class:`GaussianPrior`, :class:`SpherePrior` or :class:`BoxPrior`.
        method: ``"auto"``, ``"mh"``, ``"rwmh"``, ``"hmc"``, ``"mala"``, ``"imh"`` or
            ``"grid"`` (see the module documentation for what each does and its options).
        rng: numpy Generator, SeedSequence or int seed (required; same seed, same draws).
        num_samples: draws kept per chain after warm-up.
        num_chains: chains run together (default: :func:`default_chains`, i.e. 1 for
            ``"mh"``, else 8 to 256 by the cost of one evaluation: 256 for small problems,
            8 from about 10^6 / 16 choice-set rows x k entries per chain on).
        warmup: warm-up (adaptation/burn-in) iterations per chain (default: per method).
        init: optional ``(num_chains, k)`` starting theta (with ``rationality_prior``:
            ``(num_chains, k + 1)``, starting theta and beta > 0 in the last column).
        rationality_prior: :class:`GammaPrior` or :class:`LogNormalPrior`: infer beta jointly
            with theta (sampled as log beta; ``rationality`` must then be ``None``).
        target_ess: stop sampling once the smallest bulk ESS is at least this and the largest
            R-hat at most 1.01 (beta included), checked in rounds from 50 draws per chain on
            (each round at least 25 % more draws, and the checks at most a quarter of the
            sampling time); ``num_samples`` is then the most draws per chain.
        max_seconds: stop sampling when this much wall time has passed since the call began
            (checked after every transition; set-up, Laplace and warm-up are not interrupted).
            When ``target_ess`` is given and not reached, a ``RuntimeWarning`` says so and
            ``target_reached`` is ``False``; ``stopped_by`` says what ended the sampling.
        **method_options: options of the method (e.g. ``step_size`` for ``"mh"``).

    Returns:
        :class:`PosteriorSamples` (with ``rationality_samples`` when beta is inferred); a
        ``RuntimeWarning`` is issued (and recorded in ``.warnings``) when R-hat > 1.01 or the
        smallest bulk ESS < 100 (beta included).
    """
    if not isinstance(method, str) or method not in METHODS:
        raise UnknownNameError(f"unknown sampling method {method!r}; known: {', '.join(METHODS)}")
    rng = as_rng(rng)
    num_samples = check_positive_int(num_samples, "num_samples")
    t0 = time.perf_counter()
    for name, val in (("target_ess", target_ess), ("max_seconds", max_seconds)):
        if val is not None and (
            isinstance(val, bool) or not isinstance(val, int | float) or not val > 0
        ):
            raise ConfigError(f"{name} must be a positive number or None, got {val!r}")
    deadline = None if max_seconds is None else t0 + float(max_seconds)
    ld = make_log_density(
        demo_features, choice_sets, rationality, prior, rationality_prior=rationality_prior
    )
    budget = None
    if target_ess is not None or deadline is not None:
        budget = _Budget(ld, None if target_ess is None else float(target_ess), deadline)
    msgs: list[str] = []
    lap: Laplace | None = None
    if method == "auto":
        if method_options:
            raise ConfigError("method='auto' takes no method options; name the method instead")
        if (
            isinstance(ld, LogDensity)
            and isinstance(ld.prior, SpherePrior)
            and ld.dim <= AUTO_MAX_DIM
        ):
            method = "grid"
        else:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", RuntimeWarning)
                lap = laplace_from_density(ld, rng, check_draws=256)
            near_gaussian = lap.pareto_k <= AUTO_PARETO_K and lap.ess_fraction >= AUTO_ESS_FRACTION
            method = "imh" if near_gaussian else "hmc"
    if method == "grid":
        check_grid_target(ld, ld.prior)
    opts = _options(method, method_options, _DEFAULTS[method])
    grid_prop: GridProposal | None = None
    if method == "grid":
        assert isinstance(ld, LogDensity)
        grid_prop = build_grid(ld, opts)
    if "reset_stuck" in opts and opts["reset_stuck"] is None:  # None: the default, on
        opts["reset_stuck"] = True
    chains = (
        default_chains(method, ld.rows, ld.dim)
        if num_chains is None
        else check_positive_int(num_chains, "num_chains")
    )
    nwarm = _WARMUP[method] if warmup is None else check_positive_int(warmup, "warmup", minimum=0)
    z_init = None
    if init is not None:
        theta0 = as_matrix(init, "init", width=ld.dim)
        if theta0.shape[0] != chains:
            raise ConfigError(f"init has {theta0.shape[0]} rows, expected num_chains={chains}")
        if isinstance(ld, JointLogDensity):  # i.e. joint
            k = ld.theta_dim
            b0 = theta0[:, k]
            if not np.all((b0 > 0) & (np.abs(np.log(np.where(b0 > 0, b0, 1.0))) <= LOG_BETA_BOUND)):
                raise ConfigError("the last column of init (starting beta) must be > 0")
            z_init = ld.from_theta(theta0[:, :k], b0)
            if isinstance(prior, SpherePrior):
                z_init[:, :k] *= np.sqrt(k)
        else:
            z_init = ld.from_theta(theta0)
            if isinstance(prior, SpherePrior):
                z_init = z_init * np.sqrt(ld.dim)

    if grid_prop is not None:
        assert isinstance(ld, LogDensity)  # check_grid_target refused the joint density
        _, z, acc = _run_grid(ld, rng, num_samples, chains, nwarm, z_init, grid_prop, budget)
        info = grid_prop.info
        if info.stopped_by != "efficiency":
            msgs.append(
                f"the grid refinement stopped ({info.stopped_by}: {info.cells} cells, depth "
                f"{info.depth}) at estimated efficiency {info.efficiency:.2f} < target "
                f"{float(opts['efficiency']):g}; the draws are exact but mix more slowly"
            )
    elif method in ("mh", "rwmh"):
        if method == "mh":
            opts = {**opts, "target_accept": None, "adapt_cov": False}
        _, z, acc = _run_rw(
            ld, rng, num_samples, chains, nwarm, z_init, opts, method == "mh", budget
        )
    else:
        if lap is None:
            lap = laplace_from_density(ld, rng, check_draws=0)
        lap_z = _gaussian_in_z(lap, ld, rng)
        if method == "imh":
            _, z, acc = _run_imh(ld, rng, num_samples, chains, nwarm, z_init, opts, lap_z, budget)
        else:
            if method == "mala":
                opts = {**_DEFAULTS["hmc"], **opts, "num_steps": 1, "trajectory_length": 1.0}
            _, z, acc = _run_hmc(ld, rng, num_samples, chains, nwarm, z_init, opts, lap_z, budget)
        if not lap.converged:
            msgs.append("the Laplace mode search did not converge (the sampler start may be poor)")
    theta = ld.to_theta(z)
    beta = ld.to_rationality(z) if isinstance(ld, JointLogDensity) else None
    seconds = time.perf_counter() - t0

    k = theta.shape[2]
    if beta is None:
        ess, rhat, mcse = summarize(theta)
        extra: dict[str, Any] = {}
    else:
        ess, rhat, mcse = summarize(np.concatenate([theta, beta[:, :, None]], axis=2))
        extra = {
            "rationality_samples": beta,
            "rationality_ess": float(ess[k]),
            "rationality_rhat": float(rhat[k]),
            "rationality_mcse": float(mcse[k]),
        }
    mean = theta.reshape(-1, k).mean(axis=0)
    min_ess = float(np.min(ess))
    rhat_max = float(np.max(rhat))
    worst_r = " (beta)" if beta is not None and not rhat[k] < rhat_max else ""
    worst_e = " (beta)" if beta is not None and not ess[k] > min_ess else ""
    draws = theta.shape[1]
    few = draws < MIN_DIAGNOSTIC_DRAWS or (
        theta.shape[0] == 1 and draws // 2 < MIN_DIAGNOSTIC_DRAWS
    )
    if few:  # summarize returns NaN for what the draws cannot support
        msgs.append(
            f"{draws} draw(s) per chain are too few for the convergence diagnostics (ESS needs "
            f">= {MIN_DIAGNOSTIC_DRAWS} per chain, R-hat on one chain twice that; they are "
            "NaN): draw more samples"
        )
    elif not rhat_max <= RHAT_MAX:
        msgs.append(f"R-hat {rhat_max:.3f}{worst_r} > {RHAT_MAX}: the chains have not mixed")
    if not few and not min_ess >= ESS_MIN:
        msgs.append(f"minimum bulk ESS {min_ess:.0f}{worst_e} < {ESS_MIN:.0f}: draw more samples")
    stopped_by = "num_samples" if budget is None else budget.reason
    target_reached = None
    if target_ess is not None:
        target_reached = bool(min_ess >= target_ess and rhat_max <= RHAT_MAX)
        if not target_reached:
            why = (
                f"the time budget max_seconds={max_seconds:g} was spent"
                if stopped_by == "max_seconds"
                else f"all num_samples={num_samples} draws per chain were drawn"
            )
            msgs.append(
                f"target not reached: min bulk ESS {min_ess:.0f} (target {target_ess:g}), "
                f"R-hat {rhat_max:.3f} (target <= {RHAT_MAX}) after {draws} draws per chain; "
                f"{why}"
            )
    for m in msgs:
        warnings.warn(f"sample_posterior ({method}): {m}", RuntimeWarning, stacklevel=2)
    return PosteriorSamples(
        samples=theta,
        ess=ess[:k],
        rhat=rhat[:k],
        mean=mean,
        mcse=mcse[:k],
        acceptance=float(acc),
        method=method,
        seconds=float(seconds),
        ess_per_second=float(min_ess / seconds) if seconds > 0 else float("inf"),
        warnings=tuple(msgs),
        target_reached=target_reached,
        stopped_by=stopped_by,
        grid=None if grid_prop is None else grid_prop.info,
        **extra,
    )
