"""Posterior mode (MAP) and the Laplace approximation (private).

* Gaussian prior: damped Newton on the (strictly concave) log posterior in theta.
* Box prior: the MAP is a bound-constrained maximum of the likelihood, found with SciPy's
  ``trust-constr`` (analytic gradient and Hessian). The Laplace Gaussian is fitted in the
  logit coordinates z of the sampler (mode of the z density, Jacobian included), where the
  box boundary is at infinity, and mapped back through the logistic transform.
* Sphere prior: Riemannian Newton on the unit sphere (projected gradient, Riemannian Hessian
  ``P H P - (u . g) P``, retraction by normalisation) gives the MAP *direction*. The Laplace
  Gaussian lives on the tangent plane at that direction (rank k - 1) and draws are mapped to
  the sphere by the gnomonic (central) projection u = (m + t) / |m + t|.

Diagnostic: :func:`laplace` draws ``check_draws`` points from the Gaussian, computes the
importance log-weights log p - log q against the exact (unnormalised) posterior, and reports
their PSIS Pareto k (``Laplace.pareto_k``). k > 0.7 means the Gaussian misses the posterior's
shape (skew, heavy tail) and a warning is issued.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.optimize import minimize

from .._errors import NumericalError, ShapeError
from .._validation import as_rng, check_positive_int
from ._density import LogDensity, make_log_density
from ._diagnostics import PARETO_K_MAX, pareto_k
from ._priors import BoxPrior, GaussianPrior, Prior, SpherePrior
from ._samplers import safe_cholesky


# -- Newton in unconstrained coordinates -----------------------------------------------------
def _newton(ld: LogDensity, z0: np.ndarray, max_iter: int, tol: float) -> tuple[np.ndarray, bool]:
    """Maximise ``ld`` over z in R^k with damped (Levenberg) Newton and backtracking."""
    z = z0.astype(float).copy()
    f = float(ld(z[None])[0])
    for _ in range(max_iter):
        _, g = ld.value_and_grad(z[None])
        g = g[0]
        h = ld.hessian(z)
        neg = -h
        lam = 0.0
        for _ in range(30):
            try:
                c = np.linalg.cholesky(neg + lam * np.eye(z.size))
                break
            except np.linalg.LinAlgError:
                lam = max(1e-8, 10 * lam) if lam else 1e-6 * (1 + np.abs(np.diag(neg)).max())
        else:  # pragma: no cover
            raise NumericalError("the log-density Hessian is not finite")
        step = np.linalg.solve(c.T, np.linalg.solve(c, g))
        decrement = float(g @ step)
        if decrement < tol**2 or np.max(np.abs(g)) < tol:
            return z, True
        t = 1.0
        while t > 1e-12:
            zn = z + t * step
            fn = float(ld(zn[None])[0])
            if fn >= f + 1e-4 * t * decrement:
                break
            t *= 0.5
        else:
            return z, bool(np.max(np.abs(g)) < 1e3 * tol)
        z, f = zn, fn
    return z, False


def _map_box(ld: LogDensity, prior: BoxPrior, max_iter: int, tol: float) -> tuple[np.ndarray, bool]:
    """Bound-constrained MAP in theta (uniform prior inside the box).

    L-BFGS-B identifies the active bounds; Newton steps on the free coordinates (analytic
    Hessian) then polish the solution.
    """

    def fun(t: np.ndarray) -> tuple[float, np.ndarray]:
        v, g, _ = ld.loglik_grad_hess(t)
        return -v, -g

    x0 = 0.5 * (prior.low + prior.high)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = minimize(
            fun,
            x0,
            jac=True,
            method="L-BFGS-B",
            bounds=list(zip(prior.low, prior.high, strict=True)),
            options={"maxiter": 50 * max_iter, "gtol": tol * 1e-2, "ftol": 1e-15},
        )
    x = np.clip(res.x, prior.low, prior.high)
    span = prior.high - prior.low
    ok = False
    for _ in range(max_iter):
        _, g, h = ld.loglik_grad_hess(x)
        at_low = (x - prior.low <= 1e-9 * span) & (g <= 0)
        at_high = (prior.high - x <= 1e-9 * span) & (g >= 0)
        free = ~(at_low | at_high)
        if not free.any() or np.max(np.abs(g[free])) < tol:
            ok = True
            break
        hf = -h[np.ix_(free, free)] + 1e-12 * np.eye(int(free.sum()))
        step = np.zeros_like(x)
        step[free] = np.linalg.solve(hf, g[free])
        f0 = -fun(x)[0]
        t = 1.0
        while t > 1e-10:
            xn = np.clip(x + t * step, prior.low, prior.high)
            if -fun(xn)[0] >= f0 - 1e-12:
                break
            t *= 0.5
        x = xn
    return x, ok


def _map_sphere(ld: LogDensity, max_iter: int, tol: float) -> tuple[np.ndarray, bool]:
    """Riemannian Newton for the most likely unit direction."""
    k = ld.dim
    _, g0, _ = ld.loglik_grad_hess(np.zeros(k))
    u = g0 / np.linalg.norm(g0) if np.linalg.norm(g0) > 0 else np.eye(k)[0]
    f = float(ld.log_likelihood(u[None])[0])
    for _ in range(max_iter):
        _, g, h = ld.loglik_grad_hess(u)
        proj = np.eye(k) - np.outer(u, u)
        gr = proj @ g
        if np.max(np.abs(gr)) < tol:
            return u, True
        hr = proj @ h @ proj - float(u @ g) * proj
        neg = -hr + np.outer(u, u)  # the normal direction made harmless
        lam = 0.0
        for _ in range(30):
            try:
                c = np.linalg.cholesky(neg + lam * proj)
                break
            except np.linalg.LinAlgError:
                lam = max(1e-8, 10 * lam) if lam else 1e-6 * (1 + np.abs(np.diag(neg)).max())
        step = proj @ np.linalg.solve(c.T, np.linalg.solve(c, gr))
        dec = float(gr @ step)
        if dec < tol**2:
            return u, True
        t = 1.0
        while t > 1e-12:
            un = u + t * step
            un /= np.linalg.norm(un)
            fn = float(ld.log_likelihood(un[None])[0])
            if fn >= f + 1e-4 * t * dec:
                break
            t *= 0.5
        else:
            return u, bool(np.max(np.abs(gr)) < 1e3 * tol)
        u, f = un, fn
    return u, False


def map_from_density(
    ld: LogDensity, max_iter: int = 100, tol: float = 1e-8
) -> tuple[np.ndarray, bool]:
    """MAP theta ``(k,)`` (the MAP direction on the sphere) and whether Newton converged."""
    prior = ld.prior
    if isinstance(prior, GaussianPrior):
        return _newton(ld, prior.mean.copy(), max_iter, tol)
    if isinstance(prior, BoxPrior):
        return _map_box(ld, prior, max_iter, tol)
    return _map_sphere(ld, max_iter, tol)


def find_map(
    demo_features: Any,
    choice_sets: Any,
    rationality: float,
    *,
    prior: Prior,
    max_iter: int = 100,
    tol: float = 1e-8,
) -> np.ndarray:
    """Maximum a posteriori reward weights.

    Newton's method with the analytic gradient and Hessian (Levenberg damping, backtracking);
    for a :class:`BoxPrior` SciPy's bound-constrained trust region; for a :class:`SpherePrior`
    Riemannian Newton, returning the MAP direction (unit norm).

    Args:
        demo_features: ``(N, k)``; choice_sets: see :func:`make_log_density`.
        rationality: beta >= 0. prior: the prior (dimension k).
        max_iter: Newton iterations; tol: gradient tolerance (max-norm).

    Returns:
        ``(k,)`` float64. Warns (``RuntimeWarning``) if the optimiser did not converge.
    """
    check_positive_int(max_iter, "max_iter")
    ld = make_log_density(demo_features, choice_sets, rationality, prior)
    theta, ok = map_from_density(ld, max_iter, tol)
    if not ok:
        warnings.warn(
            "find_map: Newton did not converge; increase max_iter", RuntimeWarning, stacklevel=2
        )
    return theta


# -- Laplace -----------------------------------------------------------------------------------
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
    def dim(self) -> int:
        return int(self.mode.size)

    def _tangent_basis(self) -> np.ndarray:
        """``(k, k - 1)`` orthonormal basis of the tangent plane at ``mode``."""
        q, _ = np.linalg.qr(np.column_stack([self.mode, np.eye(self.dim)]))
        return q[:, 1 : self.dim]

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

    def sample(self, n: int, rng: Any) -> np.ndarray:
        """``(n, k)`` draws of theta from the Laplace approximation."""
        x = self.sample_coords(n, rng)
        if self.space == "theta":
            return x
        if self.space == "logit":
            assert isinstance(self.prior, BoxPrior)
            return self.prior.to_theta(x)
        u = self.mode + x
        return u / np.linalg.norm(u, axis=1, keepdims=True)

    def log_q_coords(self, x: np.ndarray) -> np.ndarray:
        """Log density of the Gaussian at ``x (n, k)`` in its space (tangent: on the plane)."""
        chol = self._chol()
        if self.space == "tangent":
            b = self._tangent_basis()
            c = safe_cholesky(b.T @ self.cov @ b)
            y = np.linalg.solve(c, ((x - self.mean) @ b).T).T
            logdet = float(np.sum(np.log(np.diag(c))))
            d = self.dim - 1
        else:
            y = np.linalg.solve(chol, (x - self.mean).T).T
            logdet = float(np.sum(np.log(np.diag(chol))))
            d = self.dim
        return -0.5 * np.einsum("ck,ck->c", y, y) - logdet - 0.5 * d * np.log(2 * np.pi)


def laplace_from_density(
    ld: LogDensity, rng: Any, check_draws: int = 1000, max_iter: int = 100, tol: float = 1e-8
) -> Laplace:
    """:func:`laplace` on a prepared :class:`LogDensity` (``check_draws=0`` skips the check)."""
    prior = ld.prior
    k = ld.dim
    if isinstance(prior, GaussianPrior):
        mode, ok = _newton(ld, prior.mean.copy(), max_iter, tol)
        mean, space = mode, "theta"
        cov = np.linalg.inv(-ld.hessian(mode))
    elif isinstance(prior, BoxPrior):
        mode, ok = _map_box(ld, prior, max_iter, tol)
        zc, ok_z = _newton(ld, np.zeros(k), max_iter, tol)
        ok = ok and ok_z
        mean, space = zc, "logit"
        cov = np.linalg.inv(-ld.hessian(zc))
    else:
        assert isinstance(prior, SpherePrior)
        mode, ok = _map_sphere(ld, max_iter, tol)
        _, g, h = ld.loglik_grad_hess(mode)
        proj = np.eye(k) - np.outer(mode, mode)
        hr = proj @ h @ proj - float(mode @ g) * proj
        q, _ = np.linalg.qr(np.column_stack([mode, np.eye(k)]))
        b = q[:, 1:k]
        neg = -(b.T @ hr @ b)
        w = np.linalg.eigvalsh(neg)
        if w.min() <= 0:
            neg += (abs(w.min()) + 1e-6 * max(1.0, w.max())) * np.eye(k - 1)
        cov = b @ np.linalg.inv(neg) @ b.T
        mean, space = np.zeros(k), "tangent"
    cov = 0.5 * (cov + cov.T)
    msgs: list[str] = []
    if not ok:
        msgs.append("laplace: the mode search did not converge")
    lap = Laplace(mode, mean, cov, space, float("nan"), ok, (), prior)
    khat = ess_frac = float("nan")
    if check_draws:
        check_positive_int(check_draws, "check_draws", minimum=20)
        x = lap.sample_coords(check_draws, rng)
        lq = lap.log_q_coords(x)
        if space == "tangent":
            u = mode + x
            nrm = np.linalg.norm(u, axis=1)
            lp = ld.log_likelihood(u / nrm[:, None])
            lq = lq + k * np.log(nrm)  # gnomonic Jacobian: (1 + |t|^2)^(k/2)
        else:
            lp = ld(x)
        lw = lp - lq
        khat = pareto_k(lw)
        w = np.exp(lw - np.max(lw))
        ess_frac = float(w.sum() ** 2 / (w.size * (w @ w)))
        if not khat <= PARETO_K_MAX:
            msgs.append(
                f"laplace: the Gaussian is a poor fit to the posterior (PSIS Pareto k = "
                f"{khat:.2f} > {PARETO_K_MAX}); use sample_posterior"
            )
    for m in msgs:
        warnings.warn(m, RuntimeWarning, stacklevel=3)
    return Laplace(mode, mean, cov, space, khat, ok, tuple(msgs), prior, ess_frac)


def laplace(
    demo_features: Any,
    choice_sets: Any,
    rationality: float,
    *,
    prior: Prior,
    rng: Any,
    check_draws: int = 1000,
    max_iter: int = 100,
    tol: float = 1e-8,
) -> Laplace:
    """Laplace approximation of the posterior over reward weights.

    Args:
        demo_features, choice_sets, rationality, prior: as in :func:`make_log_density`.
        rng: numpy Generator or int seed, for the importance-sampling check.
        check_draws: draws of the PSIS Pareto-k check (0 to skip it).
        max_iter, tol: Newton settings.

    Returns:
        :class:`Laplace`; a ``RuntimeWarning`` is issued when the Pareto k exceeds 0.7 or the
        mode search did not converge.
    """
    rng = as_rng(rng)
    if check_draws != 0:
        check_positive_int(check_draws, "check_draws", minimum=20)
    ld = make_log_density(demo_features, choice_sets, rationality, prior)
    return laplace_from_density(ld, rng, check_draws, max_iter, tol)
