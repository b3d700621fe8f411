"""Posterior mode (MAP) and the Laplace approximation (private).

* Gaussian prior: damped Newton on the log posterior in theta (with an inferred beta: in
  (theta, log beta)).
* Box prior: the MAP is a bound-constrained maximum of the likelihood: L-BFGS-B identifies the
  active bounds, Newton steps on the free coordinates (analytic Hessian) polish it. The Laplace
  Gaussian is fitted in the logit coordinates z of the sampler (mode of the z density,
  Jacobian included), where the box boundary is at infinity, and mapped back through the
  logistic transform.
* Sphere prior: Riemannian Newton on the unit sphere (projected gradient, Riemannian Hessian
  ``P H P - (u . g) P``, retraction by normalisation) gives the MAP *direction* (with an
  inferred beta: on S^(k-1) x R). The Laplace Gaussian lives on the tangent plane at that
  direction (rank k - 1, plus the log beta axis) and draws are mapped to the sphere by the
  gnomonic (central) projection u = (m + t) / |m + t|.

Fixed and inferred beta share every routine: the problems differ only in the theta-space
callables of :class:`_ThetaProblem` (value, gradient and Hessian of ``log L(theta)`` or of
``log L(e^s theta) + log p(s)``) and in ``j``, the number of log beta coordinates (0 or 1)
appended to theta. Two solvers, :func:`_riemannian_newton` (on S^(k-1) x R^j; with no sphere
factor it is the plain damped Newton :func:`_newton` of the unconstrained coordinates) and
:func:`_bounded_newton`, and one Laplace assembly, :func:`_assemble_laplace`, serve both.

Diagnostic: :func:`laplace` draws ``check_draws`` points from the Gaussian, computes the
importance log-weights log p - log q against the exact (unnormalised) posterior, and reports
their PSIS Pareto k (``Laplace.pareto_k``). k > 0.7 means the Gaussian misses the posterior's
shape (skew, heavy tail) and a warning is issued.
"""

from __future__ import annotations

import numbers
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np

from .._errors import ConfigError, NumericalError, ShapeError
from .._validation import as_rng, check_positive_int
from ._density import JointLogDensity, LogDensity, make_log_density
from ._diagnostics import PARETO_K_MAX, pareto_k
from ._priors import BoxPrior, GaussianPrior, Prior, SpherePrior
from ._rationality import LOG_BETA_BOUND, RationalityPrior
from ._samplers import safe_cholesky


# -- linear algebra and line search shared by the solvers --------------------------------------
def _levenberg_cholesky(neg: np.ndarray, damp: np.ndarray) -> np.ndarray:
    """Cholesky factor of ``neg + lam * damp`` for the smallest lam >= 0 of a growing sequence
    (0, then 1e-6 (1 + max |diag neg|) times powers of 10) that makes it positive definite."""
    lam = 0.0
    for _ in range(30):
        try:
            return np.linalg.cholesky(neg + lam * damp)
        except np.linalg.LinAlgError:
            lam = max(1e-8, 10 * lam) if lam else 1e-6 * (1 + np.abs(np.diag(neg)).max())
    raise NumericalError("the log-density Hessian is not finite or not usable")


def _check_tol(tol: Any) -> None:
    """The gradient tolerance of the mode search: a finite real number > 0."""
    if isinstance(tol, bool) or not isinstance(tol, numbers.Real) or not 0 < float(tol) < np.inf:
        raise ConfigError(f"tol must be a finite real number > 0, got {tol!r}")


def _sphere_cholesky(hr: np.ndarray, e_u: np.ndarray, pf: np.ndarray) -> np.ndarray:
    """Levenberg Cholesky factor of ``-hr`` on the tangent space, the normal direction ``e_u``
    made harmless by adding ``c e_u e_u^T`` (the step is projected by ``pf`` afterwards, so
    ``c`` does not change it). ``c = 1`` unless that is lost to rounding next to a Hessian of
    a huge scale (large beta * features), then ``c`` is the Hessian's largest diagonal entry.
    """
    try:
        return _levenberg_cholesky(-hr + np.outer(e_u, e_u), pf)
    except NumericalError:
        if not np.all(np.isfinite(hr)):
            raise
        c = max(1.0, float(np.abs(np.diag(hr)).max()))
        return _levenberg_cholesky(-hr + c * np.outer(e_u, e_u), pf)


def _cho_solve(c: np.ndarray, g: np.ndarray) -> np.ndarray:
    """``(c c^T)^-1 g`` for a lower Cholesky factor ``c``."""
    return np.linalg.solve(c.T, np.linalg.solve(c, g))


def _levenberg_solve(neg: np.ndarray, g: np.ndarray) -> np.ndarray:
    """Newton step ``(neg + lam I)^-1 g`` with Levenberg damping (any symmetric ``neg``)."""
    return _cho_solve(_levenberg_cholesky(neg, np.eye(g.size)), g)


def _ridge_solve(neg: np.ndarray, g: np.ndarray) -> np.ndarray:
    """Newton step ``(neg + eps I)^-1 g`` (``neg`` positive semi-definite: concave case).

    The ridge is relative (1e-12 of the largest diagonal entry, at least 1e-12), so it also
    regularises a singular Hessian at a huge feature scale; if the system is still singular
    (or loses definiteness to rounding) the Levenberg-damped step is used instead.
    """
    if not (np.all(np.isfinite(neg)) and np.all(np.isfinite(g))):
        raise NumericalError("the log-density Hessian or gradient is not finite")
    eps = 1e-12 * max(1.0, float(np.abs(np.diag(neg)).max(initial=0.0)))
    try:
        step = np.linalg.solve(neg + eps * np.eye(g.size), g)
        if np.all(np.isfinite(step)):
            return step
    except np.linalg.LinAlgError:
        pass
    return _levenberg_solve(neg, g)


def _backtrack(
    trial: Callable[[float], tuple[np.ndarray, float]],
    accept: Callable[[float, float], bool],
    t_min: float,
) -> tuple[np.ndarray, float, bool]:
    """Halve the step length t from 1 until ``accept(t, f(trial point))``, while t > t_min.

    ``trial(t) -> (point, value)``. Returns the last trial point, its value and whether it
    was accepted.
    """
    t = 1.0
    while True:
        xn, fn = trial(t)
        if accept(t, fn):
            return xn, fn, True
        t *= 0.5
        if not t > t_min:
            return xn, fn, False


# -- the solvers -----------------------------------------------------------------------------
def _riemannian_newton(
    value: Callable[[np.ndarray], float],
    derivs: Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]],
    x0: np.ndarray,
    k: int,
    max_iter: int,
    tol: float,
) -> tuple[np.ndarray, bool]:
    """Maximise ``value`` on S^(k-1) x R^j by damped (Levenberg) Newton with Armijo backtracking.

    ``x = (u, s)``: u ``(k,)`` a unit vector, s ``(j,)`` free; ``k = 0`` is plain Newton on R^j.
    ``derivs(x) -> (gradient (k+j,), Hessian (k+j, k+j))`` of the ambient (Euclidean) function.
    On the sphere factor the step uses the Riemannian gradient ``P g`` and Hessian
    ``P H P - (u . g) P`` (``P = I - u u^T`` on the u block, identity on s) and the retraction
    u <- (u + t du) / |u + t du|. Converged when the max-norm of the (Riemannian) gradient is
    below ``tol`` or the Newton decrement below ``tol^2``; a failed line search counts as
    converged if the gradient is below ``1e3 tol``.

    Returns:
        ``x (k+j,)`` and whether it converged.
    """
    x = x0.astype(float).copy()
    f = value(x)
    for _ in range(max_iter):
        g, h = derivs(x)
        if k:
            pf, gr, hr = _riemannian_parts(x, k, g, h)
            if np.max(np.abs(gr)) < tol:
                return x, True
            e_u = np.zeros(x.size)
            e_u[:k] = x[:k]
            step = pf @ _cho_solve(_sphere_cholesky(hr, e_u, pf), gr)
        else:
            gr = g
            if np.max(np.abs(g)) < tol:
                return x, True
            step = _levenberg_solve(-h, g)
        dec = float(gr @ step)
        if dec < tol**2:
            return x, True

        def trial(t: float, x: np.ndarray = x, step: np.ndarray = step) -> tuple[np.ndarray, float]:
            if not k:
                xn = x + t * step
            else:
                un = x[:k] + t * step[:k]
                un /= np.linalg.norm(un)
                xn = np.concatenate([un, x[k:] + t * step[k:]])
            return xn, value(xn)

        def armijo(t: float, fn: float, f: float = f, dec: float = dec) -> bool:
            return fn >= f + 1e-4 * t * dec

        xn, fn, ok = _backtrack(trial, armijo, 1e-12)
        if not ok:
            return x, bool(np.max(np.abs(gr)) < 1e3 * tol)
        x, f = xn, fn
    return x, False


def _riemannian_parts(
    x: np.ndarray, k: int, g: np.ndarray, h: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Projector ``P``, Riemannian gradient ``P g`` and Hessian ``P H P - (u . g) P_uu`` at
    ``x = (u, s)`` on S^(k-1) x R^j (``P = I - u u^T`` on the u block, identity on s)."""
    u = x[:k]
    pf = np.eye(x.size)
    pf[:k, :k] -= np.outer(u, u)
    hr = pf @ h @ pf
    hr[:k, :k] -= float(u @ g[:k]) * pf[:k, :k]
    return pf, pf @ g, hr


def _newton(ld: Any, z0: np.ndarray, max_iter: int, tol: float) -> tuple[np.ndarray, bool]:
    """Maximise the log density ``ld`` (fixed or joint) over its unconstrained coordinates."""
    return _riemannian_newton(
        lambda z: float(ld(z[None])[0]),
        lambda z: (ld.value_and_grad(z[None])[1][0], ld.hessian(z)),
        z0,
        0,
        max_iter,
        tol,
    )


def _bounded_newton(
    derivs: Callable[[np.ndarray], tuple[float, np.ndarray, np.ndarray]],
    x0: np.ndarray,
    low: np.ndarray,
    high: np.ndarray,
    solve: Callable[[np.ndarray, np.ndarray], np.ndarray],
    max_iter: int,
    tol: float,
) -> tuple[np.ndarray, bool]:
    """Maximise a smooth function on the box ``[low, high]`` (all ``(n,)``).

    L-BFGS-B (gradient from ``derivs``) finds the active bounds; projected Newton steps on the
    free coordinates (those not at a bound with the gradient pushing outwards) then polish it:
    ``solve(-H_free, g_free)`` gives the step, backtracking halves it (down to 1e-10) until the
    value does not drop by more than 1e-12, and the clipped point is taken. Converged when the
    free gradient's max-norm is below ``tol`` (or no coordinate is free).
    """

    def fun(y: np.ndarray) -> tuple[float, np.ndarray]:
        v, g, _ = derivs(y)
        return -v, -g

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = _minimize()(
            fun,
            x0,
            jac=True,
            method="L-BFGS-B",
            bounds=list(zip(low, high, strict=True)),
            options={"maxiter": 50 * max_iter, "gtol": tol * 1e-2, "ftol": 1e-15},
        )
    x = np.clip(res.x, low, high)
    span = high - low
    for _ in range(max_iter):
        f0, g, h = derivs(x)
        at_low = (x - low <= 1e-9 * span) & (g <= 0)
        at_high = (high - x <= 1e-9 * span) & (g >= 0)
        free = ~(at_low | at_high)
        if not free.any() or np.max(np.abs(g[free])) < tol:
            return x, True
        step = np.zeros_like(x)
        step[free] = solve(-h[np.ix_(free, free)], g[free])

        def trial(t: float, x: np.ndarray = x, step: np.ndarray = step) -> tuple[np.ndarray, float]:
            xn = np.clip(x + t * step, low, high)
            return xn, derivs(xn)[0]

        def no_worse(t: float, fn: float, f0: float = f0) -> bool:
            return fn >= f0 - 1e-12

        x, _, _ = _backtrack(trial, no_worse, 1e-10)
    return x, False


# -- the two problems: fixed beta (j = 0) and (theta, log beta) (j = 1) ------------------------
class _ThetaProblem(NamedTuple):
    """Theta-space view of a posterior for the MAP searches and the Laplace assembly.

    Points are ``y = (theta, s) (k + j,)``; s = log beta is there (j = 1) only when beta is
    inferred. ``derivs(y) -> (value, (k + j,) gradient, Hessian)`` and the batched
    ``value(theta (C, k), s (C, j)) -> (C,)`` are of ``log L(theta)`` (fixed beta, concave) or
    ``log L(e^s theta) + log p(s)``; ``s0 (j,)`` starts log beta; ``start_grad()`` is the
    ``(k,)`` likelihood gradient at theta = 0, whose direction starts the sphere search.
    """

    ld: Any  # LogDensity | JointLogDensity
    k: int
    j: int
    s0: np.ndarray
    derivs: Callable[[np.ndarray], tuple[float, np.ndarray, np.ndarray]]
    value: Callable[[np.ndarray, np.ndarray], np.ndarray]
    start_grad: Callable[[], np.ndarray]
    rationality_prior: RationalityPrior | None


def _problem(ld: LogDensity | JointLogDensity) -> _ThetaProblem:
    if not isinstance(ld, JointLogDensity):
        k = ld.dim
        value = lambda theta, s: ld.log_likelihood(theta)  # noqa: E731
        grad0 = lambda: ld.loglik_grad_hess(np.zeros(k))[1]  # noqa: E731
        return _ThetaProblem(ld, k, 0, np.zeros(0), ld.loglik_grad_hess, value, grad0, None)
    k, rp = ld.theta_dim, ld.rationality_prior
    s0 = np.array([float(rp.log_mode)])
    derivs = lambda y: _theta_s_derivs(ld, y[:k], float(y[k]))  # noqa: E731
    value = lambda theta, s: _theta_s_value(ld, theta, s[:, 0])  # noqa: E731
    grad0 = lambda: ld._kernel.loglik_grad_hess(np.zeros(k))[1]  # noqa: E731
    return _ThetaProblem(ld, k, 1, s0, derivs, value, grad0, rp)


def _theta_s_derivs(
    ld: JointLogDensity, theta: np.ndarray, s: float
) -> tuple[float, np.ndarray, np.ndarray]:
    """Value, ``(k + 1,)`` gradient and Hessian of ``L(e^s theta) + log p(s)`` in (theta, s)."""
    k, rp = ld.theta_dim, ld.rationality_prior
    if abs(s) > LOG_BETA_BOUND:
        return -np.inf, np.zeros(k + 1), np.zeros((k + 1, k + 1))
    beta = float(np.exp(s))
    w = beta * theta
    v, g1, h1 = ld._kernel.loglik_grad_hess(w)
    grad = np.append(beta * g1, w @ g1 + float(rp.grad_log_beta(s)))
    hess = np.zeros((k + 1, k + 1))
    hess[:k, :k] = beta**2 * h1
    hess[:k, k] = hess[k, :k] = beta * (g1 + h1 @ w)
    hess[k, k] = w @ g1 + w @ h1 @ w + float(rp.hess_log_beta(s))
    return float(v + rp.log_prob_log_beta(s)), grad, hess


def _theta_s_value(ld: JointLogDensity, theta: np.ndarray, s: np.ndarray) -> np.ndarray:
    """``(C,)`` ``L(e^s theta) + log p(s)`` (``-inf`` outside the log beta bound)."""
    ok = np.abs(s) <= LOG_BETA_BOUND
    se = np.where(ok, s, 0.0)
    val = ld.log_likelihood(theta, np.exp(se)) + ld.rationality_prior.log_prob_log_beta(se)
    return np.where(ok, val, -np.inf)


def _map(p: _ThetaProblem, max_iter: int, tol: float) -> tuple[np.ndarray, bool]:
    """Mode ``(theta, s) (k + j,)`` (the MAP direction on the sphere) and whether it converged."""
    prior, k = p.ld.prior, p.k
    if isinstance(prior, GaussianPrior):
        return _newton(p.ld, np.append(prior.mean, p.s0), max_iter, tol)
    if isinstance(prior, BoxPrior):
        bound = np.full(p.j, LOG_BETA_BOUND)
        low, high = np.append(prior.low, -bound), np.append(prior.high, bound)
        solve = _levenberg_solve if p.j else _ridge_solve  # fixed beta: concave, a tiny ridge
        x0 = np.append(0.5 * (prior.low + prior.high), p.s0)
        return _bounded_newton(p.derivs, x0, low, high, solve, max_iter, tol)
    g0 = p.start_grad()
    u = g0 / np.linalg.norm(g0) if np.linalg.norm(g0) > 0 else np.eye(k)[0]
    return _riemannian_newton(
        lambda y: float(p.value(y[None, :k], y[None, k:])[0]),
        lambda y: p.derivs(y)[1:],
        np.append(u, p.s0),
        k,
        max_iter,
        tol,
    )


def map_from_density(
    ld: LogDensity, max_iter: int = 100, tol: float = 1e-8
) -> tuple[np.ndarray, bool]:
    """MAP theta ``(k,)`` (the MAP direction on the sphere) and whether Newton converged."""
    return _map(_problem(ld), max_iter, tol)


def map_joint(
    ld: JointLogDensity, max_iter: int = 100, tol: float = 1e-8
) -> tuple[np.ndarray, float, bool]:
    """Joint mode in (theta, log beta): ``(theta (k,), log beta, converged)``."""
    x, ok = _map(_problem(ld), max_iter, tol)
    k = ld.theta_dim
    return x[:k].copy(), float(x[k]), ok


class JointMode(NamedTuple):
    """Mode of the joint posterior of theta and beta (:func:`find_map` with a rationality prior).

    The mode is that of the density in (theta, log beta) -- the sampler's coordinate for beta,
    Jacobian included -- so it is not the mode of the density in (theta, beta).

    Attributes:
        theta: ``(k,)`` reward weights (unit norm for a sphere prior).
        rationality: beta > 0.
        converged: whether the optimiser converged.
    """

    theta: np.ndarray
    rationality: float
    converged: bool


def find_map(
    demo_features: Any,
    choice_sets: Any,
    rationality: float | None = None,
    *,
    prior: Prior,
    rationality_prior: RationalityPrior | None = None,
    max_iter: int = 100,
    tol: float = 1e-8,
) -> np.ndarray | JointMode:
    """Maximum a posteriori reward weights.

    Newton's method with the analytic gradient and Hessian (Levenberg damping, backtracking);
    for a :class:`BoxPrior` L-BFGS-B for the active bounds, then Newton on the free
    coordinates; for a :class:`SpherePrior` Riemannian Newton, returning the MAP direction
    (unit norm).

    Args:
        demo_features: ``(N, k)``; choice_sets: see :func:`make_log_density`.
        rationality: beta >= 0 (``None`` with ``rationality_prior``). prior: the prior
            (dimension k).
        rationality_prior: :class:`GammaPrior` / :class:`LogNormalPrior`: maximise jointly
            over theta and log beta.
        max_iter: Newton iterations; tol: gradient tolerance (max-norm).

    Returns:
        ``(k,)`` float64, or a :class:`JointMode` with ``rationality_prior``. Warns
        (``RuntimeWarning``) if the optimiser did not converge.
    """
    check_positive_int(max_iter, "max_iter")
    _check_tol(tol)
    ld = make_log_density(
        demo_features, choice_sets, rationality, prior, rationality_prior=rationality_prior
    )
    if isinstance(ld, JointLogDensity):
        theta, s, ok = map_joint(ld, max_iter, tol)
        out: np.ndarray | JointMode = JointMode(theta, float(np.exp(s)), bool(ok))
    else:
        out, ok = map_from_density(ld, max_iter, tol)
    if not ok:
        warnings.warn(
            "find_map: Newton did not converge; increase max_iter", RuntimeWarning, stacklevel=2
        )
    return out


# -- Laplace -----------------------------------------------------------------------------------
def _sphere_tangent_basis(u: np.ndarray, j: int) -> np.ndarray:
    """``(k + j, k - 1 + j)`` orthonormal basis of the tangent space of S^(k-1) x R^j at u."""
    k = u.size
    q, _ = np.linalg.qr(np.column_stack([u, np.eye(k)]))
    b = q[:, 1:k]
    if not j:
        return b
    out = np.zeros((k + j, k - 1 + j))
    out[:k, : k - 1] = b
    out[k:, k - 1 :] = np.eye(j)
    return out


@dataclass(frozen=True)
class Laplace:
    """Gaussian approximation of the posterior at its mode.

    Attributes:
        mode: ``(k,)`` MAP theta (MAP direction for a sphere prior).
        mean: ``(k,)`` centre of the Gaussian in ``space`` coordinates.
        cov: ``(k, k)`` covariance in ``space`` coordinates (rank k - 1 for ``"tangent"``).
        space: ``"theta"`` (Gaussian prior), ``"logit"`` (box prior: logit coordinates z,
            theta = low + (high - low) sigmoid(z)) or ``"tangent"`` (sphere prior: tangent plane
            at ``mode``, mapped to the sphere by central projection).
        pareto_k: PSIS Pareto k of the importance weights posterior / Gaussian (NaN if no check
            was run); > 0.7 means the Gaussian is a poor fit.
        converged: whether the mode search converged.
        warnings: messages of the diagnostics that failed.
        ess_fraction: relative effective sample size ``(sum w)^2 / (n sum w^2)`` of the
            check's importance weights (NaN if no check was run); near 1 when the Gaussian is
            close to the posterior.
        rationality_prior: the prior of beta when it is inferred (then ``mode``, ``mean`` and
            ``cov`` have log beta as their last coordinate, width k + 1), else None.
    """

    mode: np.ndarray
    mean: np.ndarray
    cov: np.ndarray
    space: str
    pareto_k: float
    converged: bool
    warnings: tuple[str, ...] = ()
    prior: Prior | None = None
    ess_fraction: float = float("nan")
    rationality_prior: RationalityPrior | None = None

    def __post_init__(self) -> None:
        k = np.asarray(self.mode).shape[0]
        for name, shape in (("mode", (k,)), ("mean", (k,)), ("cov", (k, k))):
            val = np.array(getattr(self, name), dtype=float, copy=True)
            if val.shape != shape:
                raise ShapeError(f"Laplace.{name} must have shape {shape}, got {val.shape}")
            val.setflags(write=False)
            object.__setattr__(self, name, val)
        if self.space not in ("theta", "logit", "tangent"):
            raise ShapeError(f"unknown Laplace space {self.space!r}")

    @property
    def joint(self) -> bool:
        """Whether log beta is the last coordinate of ``mode``, ``mean`` and ``cov``."""
        return self.rationality_prior is not None

    @property
    def dim(self) -> int:
        """k, the width of theta."""
        return int(self.mode.size) - int(self.joint)

    @property
    def rationality_mode(self) -> float:
        """beta at the mode of the joint density in (theta, log beta) (NaN if beta is fixed)."""
        return float(np.exp(self.mode[-1])) if self.joint else float("nan")

    def _tangent_basis(self) -> np.ndarray:
        """``(k, k - 1)`` orthonormal basis of the tangent plane at ``mode`` (with log beta:
        ``(k + 1, k)``, the basis plus the log beta axis)."""
        return _sphere_tangent_basis(self.mode[: self.dim], int(self.joint))

    def _chol(self) -> np.ndarray:
        if self.space == "tangent":
            b = self._tangent_basis()
            return b @ safe_cholesky(b.T @ self.cov @ b)
        return safe_cholesky(self.cov)

    def sample_coords(self, n: int, rng: Any) -> np.ndarray:
        """``(n, k)`` draws of the Gaussian in its own ``space`` (tangent vectors for sphere)."""
        n = check_positive_int(n, "n")
        chol = self._chol()
        xi = as_rng(rng).standard_normal((n, chol.shape[1]))
        return self.mean + xi @ chol.T

    def _theta_of(self, x: np.ndarray) -> np.ndarray:
        k = self.dim
        x = x[:, :k]
        if self.space == "theta":
            return x
        if self.space == "logit":
            assert isinstance(self.prior, BoxPrior)
            return self.prior.to_theta(x)
        u = self.mode[:k] + x
        return u / np.linalg.norm(u, axis=1, keepdims=True)

    def sample(self, n: int, rng: Any) -> np.ndarray:
        """``(n, k)`` draws of theta from the Laplace approximation."""
        return self._theta_of(self.sample_coords(n, rng))

    def sample_joint(self, n: int, rng: Any) -> tuple[np.ndarray, np.ndarray]:
        """``(n, k)`` theta and ``(n,)`` beta drawn jointly (only with a rationality prior)."""
        if not self.joint:
            raise ConfigError("this Laplace approximation has a fixed rationality")
        x = self.sample_coords(n, rng)
        return self._theta_of(x), np.exp(x[:, self.dim])

    def log_q_coords(self, x: np.ndarray) -> np.ndarray:
        """Log density of the Gaussian at ``x (n, k)`` in its space (tangent: on the plane)."""
        chol = self._chol()
        if self.space == "tangent":
            b = self._tangent_basis()
            c = safe_cholesky(b.T @ self.cov @ b)
            y = np.linalg.solve(c, ((x - self.mean) @ b).T).T
            logdet = float(np.sum(np.log(np.diag(c))))
            d = self.dim - 1 + int(self.joint)
        else:
            y = np.linalg.solve(chol, (x - self.mean).T).T
            logdet = float(np.sum(np.log(np.diag(chol))))
            d = self.dim + int(self.joint)
        return -0.5 * np.einsum("ck,ck->c", y, y) - logdet - 0.5 * d * np.log(2 * np.pi)


def _is_check(lw: np.ndarray) -> tuple[float, float]:
    """PSIS Pareto k and relative IS ESS of log importance weights ``lw`` (n,)."""
    khat = pareto_k(lw)
    w = np.exp(lw - np.max(lw))
    return khat, float(w.sum() ** 2 / (w.size * (w @ w)))


def _inverse(neg: np.ndarray) -> np.ndarray:
    """The covariance ``neg^-1`` of a Laplace fit; NumericalError if float64 cannot give it."""
    try:
        cov = np.linalg.inv(neg)
    except np.linalg.LinAlgError:
        cov = None
    if cov is None or not np.all(np.isfinite(cov)):
        raise NumericalError(
            "the posterior curvature at the mode is singular or not finite in float64 (the "
            "posterior is too concentrated or too flat at this rationality and feature scale)"
        )
    return cov


def _assemble_laplace(
    p: _ThetaProblem, rng: Any, check_draws: int, max_iter: int, tol: float
) -> Laplace:
    """Mode, Gaussian and importance-sampling check for a fixed (j = 0) or joint (j = 1) problem.

    Warns (``RuntimeWarning``, attributed to the caller of the caller of
    :func:`laplace_from_density`) when the mode search did not converge or Pareto k > 0.7.
    """
    ld, prior, k, j = p.ld, p.ld.prior, p.k, p.j
    mode, ok = _map(p, max_iter, tol)
    if isinstance(prior, GaussianPrior):
        mean, space = mode, "theta"
        cov = _inverse(-ld.hessian(mode))
    elif isinstance(prior, BoxPrior):  # the Gaussian of the logit coordinates, at their mode
        zc, ok_z = _newton(ld, np.append(np.zeros(k), mode[k:]), max_iter, tol)
        ok = ok and ok_z
        mean, space = zc, "logit"
        cov = _inverse(-ld.hessian(zc))
    else:
        assert isinstance(prior, SpherePrior)
        _, g, h = p.derivs(mode)
        _, _, hr = _riemannian_parts(mode, k, g, h)
        b = _sphere_tangent_basis(mode[:k], j)
        neg = -(b.T @ hr @ b)
        if not np.all(np.isfinite(neg)):
            raise NumericalError("the log-density Hessian at the mode is not finite")
        w, v = np.linalg.eigh(neg)
        inv: np.ndarray | None = None
        if w.min() > 0:
            try:
                inv = _inverse(neg)
            except NumericalError:  # numerically singular: shifted below like an indefinite one
                pass
        if inv is None:  # shift the spectrum to positive, in eigen space (no cancellation)
            w = (w - w.min()) + 1e-6 * max(1.0, float(w.max()))
            inv = (v / w) @ v.T
        cov = b @ inv @ b.T
        mean, space = np.append(np.zeros(k), mode[k:]), "tangent"
    cov = 0.5 * (cov + cov.T)
    rp = p.rationality_prior
    msgs: list[str] = []
    if not ok:
        msgs.append("laplace: the mode search did not converge")
    khat = ess_frac = float("nan")
    if check_draws:
        check_positive_int(check_draws, "check_draws", minimum=20)
        lap = Laplace(mode, mean, cov, space, float("nan"), ok, (), prior, float("nan"), rp)
        x = lap.sample_coords(check_draws, rng)
        lq = lap.log_q_coords(x)
        if space == "tangent":
            u = mode[:k] + x[:, :k]
            nrm = np.linalg.norm(u, axis=1)
            lp = p.value(u / nrm[:, None], x[:, k:])
            lq = lq + k * np.log(nrm)  # gnomonic Jacobian (1 + |t|^2)^(k/2); log beta unchanged
        else:
            lp = ld(x)
        khat, ess_frac = _is_check(lp - lq)
        if not khat <= PARETO_K_MAX:
            msgs.append(
                f"laplace: the Gaussian is a poor fit to the posterior (PSIS Pareto k = "
                f"{khat:.2f} > {PARETO_K_MAX}); use sample_posterior"
            )
    for m in msgs:
        warnings.warn(m, RuntimeWarning, stacklevel=4)
    return Laplace(mode, mean, cov, space, khat, ok, tuple(msgs), prior, ess_frac, rp)


def laplace_from_density(
    ld: LogDensity | JointLogDensity,
    rng: Any,
    check_draws: int = 1000,
    max_iter: int = 100,
    tol: float = 1e-8,
) -> Laplace:
    """:func:`laplace` on a prepared :class:`LogDensity` (``check_draws=0`` skips the check)."""
    return _assemble_laplace(_problem(ld), rng, check_draws, max_iter, tol)


def laplace(
    demo_features: Any,
    choice_sets: Any,
    rationality: float | None = None,
    *,
    prior: Prior,
    rng: Any,
    rationality_prior: RationalityPrior | None = None,
    check_draws: int = 1000,
    max_iter: int = 100,
    tol: float = 1e-8,
) -> Laplace:
    """Laplace approximation of the posterior over reward weights.

    Args:
        demo_features, choice_sets, rationality, prior: as in :func:`make_log_density`.
        rng: numpy Generator or int seed, for the importance-sampling check.
        check_draws: draws of the PSIS Pareto-k check (0 to skip it).
        rationality_prior: :class:`GammaPrior` / :class:`LogNormalPrior` to approximate the
            joint posterior of theta and log beta (then ``rationality`` must be ``None``; the
            record's ``mode``, ``mean`` and ``cov`` get log beta as their last coordinate).
        max_iter, tol: Newton settings.

    Returns:
        :class:`Laplace`; a ``RuntimeWarning`` is issued when the Pareto k exceeds 0.7 or the
        mode search did not converge.
    """
    rng = as_rng(rng)
    if check_draws != 0:
        check_positive_int(check_draws, "check_draws", minimum=20)
    check_positive_int(max_iter, "max_iter")
    _check_tol(tol)
    ld = make_log_density(
        demo_features, choice_sets, rationality, prior, rationality_prior=rationality_prior
    )
    return laplace_from_density(ld, rng, check_draws, max_iter, tol)


def _minimize():  # scipy.optimize costs ~0.5 s to import: only the planners pay for it
    from scipy.optimize import minimize

    return minimize
