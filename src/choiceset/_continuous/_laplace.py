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
from typing import Any, NamedTuple

import numpy as np
from scipy.optimize import minimize

from .._errors import ConfigError, NumericalError, ShapeError
from .._validation import as_rng, check_positive_int
from ._density import JointLogDensity, LogDensity, make_log_density
from ._diagnostics import PARETO_K_MAX, pareto_k
from ._priors import BoxPrior, GaussianPrior, Prior, SpherePrior
from ._rationality import LOG_BETA_BOUND, RationalityPrior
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
    for a :class:`BoxPrior` SciPy's bound-constrained trust region; for a :class:`SpherePrior`
    Riemannian Newton, returning the MAP direction (unit norm).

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


# -- joint (theta, log beta) -----------------------------------------------------------------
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


def _map_joint_box(ld: JointLogDensity, max_iter: int, tol: float) -> tuple[np.ndarray, bool]:
    prior = ld.prior
    assert isinstance(prior, BoxPrior)
    k = ld.theta_dim
    low = np.append(prior.low, -LOG_BETA_BOUND)
    high = np.append(prior.high, LOG_BETA_BOUND)

    def fun(y: np.ndarray) -> tuple[float, np.ndarray]:
        v, g, _ = _theta_s_derivs(ld, y[:k], float(y[k]))
        return -v, -g

    y0 = np.append(0.5 * (prior.low + prior.high), ld.rationality_prior.log_mode)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = minimize(
            fun,
            y0,
            jac=True,
            method="L-BFGS-B",
            bounds=list(zip(low, high, strict=True)),
            options={"maxiter": 50 * max_iter, "gtol": tol * 1e-2, "ftol": 1e-15},
        )
    y = np.clip(res.x, low, high)
    span = high - low
    ok = False
    for _ in range(max_iter):  # Newton polish on the free coordinates
        f0, g, h = _theta_s_derivs(ld, y[:k], float(y[k]))
        free = ~(((y - low <= 1e-9 * span) & (g <= 0)) | ((high - y <= 1e-9 * span) & (g >= 0)))
        if not free.any() or np.max(np.abs(g[free])) < tol:
            ok = True
            break
        hf = -h[np.ix_(free, free)]
        lam = 0.0
        for _ in range(30):
            try:
                c = np.linalg.cholesky(hf + lam * np.eye(int(free.sum())))
                break
            except np.linalg.LinAlgError:
                lam = max(1e-8, 10 * lam) if lam else 1e-6 * (1 + np.abs(np.diag(hf)).max())
        step = np.zeros_like(y)
        step[free] = np.linalg.solve(c.T, np.linalg.solve(c, g[free]))
        t = 1.0
        while t > 1e-10:
            yn = np.clip(y + t * step, low, high)
            if -fun(yn)[0] >= f0 - 1e-12:
                break
            t *= 0.5
        y = yn
    return y, ok


def _map_joint_sphere(ld: JointLogDensity, max_iter: int, tol: float) -> tuple[np.ndarray, bool]:
    """Riemannian Newton on the product manifold S^(k-1) x R of (direction u, log beta)."""
    k = ld.theta_dim
    _, g0, _ = ld._kernel.loglik_grad_hess(np.zeros(k))
    u = g0 / np.linalg.norm(g0) if np.linalg.norm(g0) > 0 else np.eye(k)[0]
    s = float(ld.rationality_prior.log_mode)
    f = float(_theta_s_value(ld, u[None], np.array([s]))[0])
    e_u = np.append(u, 0.0)
    for _ in range(max_iter):
        _, g, h = _theta_s_derivs(ld, u, s)
        pf = np.eye(k + 1)
        pf[:k, :k] -= np.outer(u, u)
        gr = pf @ g
        if np.max(np.abs(gr)) < tol:
            return np.append(u, s), True
        hr = pf @ h @ pf
        hr[:k, :k] -= float(u @ g[:k]) * pf[:k, :k]
        e_u = np.append(u, 0.0)
        neg = -hr + np.outer(e_u, e_u)
        lam = 0.0
        for _ in range(30):
            try:
                c = np.linalg.cholesky(neg + lam * pf)
                break
            except np.linalg.LinAlgError:
                lam = max(1e-8, 10 * lam) if lam else 1e-6 * (1 + np.abs(np.diag(neg)).max())
        step = pf @ np.linalg.solve(c.T, np.linalg.solve(c, gr))
        dec = float(gr @ step)
        if dec < tol**2:
            return np.append(u, s), True
        t = 1.0
        while t > 1e-12:
            un = u + t * step[:k]
            un /= np.linalg.norm(un)
            sn = s + t * float(step[k])
            fn = float(_theta_s_value(ld, un[None], np.array([sn]))[0])
            if fn >= f + 1e-4 * t * dec:
                break
            t *= 0.5
        else:
            return np.append(u, s), bool(np.max(np.abs(gr)) < 1e3 * tol)
        u, s, f = un, sn, fn
    return np.append(u, s), False


def map_joint(
    ld: JointLogDensity, max_iter: int = 100, tol: float = 1e-8
) -> tuple[np.ndarray, float, bool]:
    """Joint mode in (theta, log beta): ``(theta (k,), log beta, converged)``."""
    prior, k = ld.prior, ld.theta_dim
    if isinstance(prior, GaussianPrior):
        x, ok = _newton(ld, np.append(prior.mean, ld.rationality_prior.log_mode), max_iter, tol)
    elif isinstance(prior, BoxPrior):
        x, ok = _map_joint_box(ld, max_iter, tol)
    else:
        x, ok = _map_joint_sphere(ld, max_iter, tol)
    return x[:k].copy(), float(x[k]), ok


def _joint_laplace(
    ld: JointLogDensity, rng: Any, check_draws: int, max_iter: int, tol: float
) -> Laplace:
    """Laplace approximation over (sampler coordinates of theta, log beta)."""
    prior, rp, k = ld.prior, ld.rationality_prior, ld.theta_dim
    theta, s, ok = map_joint(ld, max_iter, tol)
    mode = np.append(theta, s)
    if isinstance(prior, GaussianPrior):
        mean, space = mode, "theta"
        cov = np.linalg.inv(-ld.hessian(mode))
    elif isinstance(prior, BoxPrior):
        xc, ok_z = _newton(ld, np.append(np.zeros(k), s), max_iter, tol)
        ok = ok and ok_z
        mean, space = xc, "logit"
        cov = np.linalg.inv(-ld.hessian(xc))
    else:
        _, g, h = _theta_s_derivs(ld, theta, s)
        pf = np.eye(k + 1)
        pf[:k, :k] -= np.outer(theta, theta)
        hr = pf @ h @ pf
        hr[:k, :k] -= float(theta @ g[:k]) * pf[:k, :k]
        basis = Laplace(mode, mode, np.eye(k + 1), "tangent", np.nan, ok, (), prior, np.nan, rp)
        b = basis._tangent_basis()  # (k + 1, k)
        neg = -(b.T @ hr @ b)
        w = np.linalg.eigvalsh(neg)
        if w.min() <= 0:
            neg += (abs(w.min()) + 1e-6 * max(1.0, w.max())) * np.eye(k)
        cov = b @ np.linalg.inv(neg) @ b.T
        mean, space = np.append(np.zeros(k), s), "tangent"
    cov = 0.5 * (cov + cov.T)
    msgs: list[str] = []
    if not ok:
        msgs.append("laplace: the mode search did not converge")
    lap = Laplace(mode, mean, cov, space, float("nan"), ok, (), prior, float("nan"), rp)
    khat = ess_frac = float("nan")
    if check_draws:
        check_positive_int(check_draws, "check_draws", minimum=20)
        x = lap.sample_coords(check_draws, rng)
        lq = lap.log_q_coords(x)
        if space == "tangent":
            u = theta + x[:, :k]
            nrm = np.linalg.norm(u, axis=1)
            lp = _theta_s_value(ld, u / nrm[:, None], x[:, k])
            lq = lq + k * np.log(nrm)  # gnomonic Jacobian, log beta unchanged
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


def _is_check(lw: np.ndarray) -> tuple[float, float]:
    """PSIS Pareto k and relative IS ESS of log importance weights ``lw`` (n,)."""
    khat = pareto_k(lw)
    w = np.exp(lw - np.max(lw))
    return khat, float(w.sum() ** 2 / (w.size * (w @ w)))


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
        k = self.dim
        q, _ = np.linalg.qr(np.column_stack([self.mode[:k], np.eye(k)]))
        b = q[:, 1:k]
        if not self.joint:
            return b
        out = np.zeros((k + 1, k))
        out[:k, : k - 1] = b
        out[k, k - 1] = 1.0
        return out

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


def laplace_from_density(
    ld: LogDensity, rng: Any, check_draws: int = 1000, max_iter: int = 100, tol: float = 1e-8
) -> Laplace:
    """:func:`laplace` on a prepared :class:`LogDensity` (``check_draws=0`` skips the check)."""
    if isinstance(ld, JointLogDensity):
        return _joint_laplace(ld, rng, check_draws, max_iter, tol)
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
    ld = make_log_density(
        demo_features, choice_sets, rationality, prior, rationality_prior=rationality_prior
    )
    return laplace_from_density(ld, rng, check_draws, max_iter, tol)
