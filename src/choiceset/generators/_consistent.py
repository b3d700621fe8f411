"""Consistent inputs, Eq. 6: min_U ||xi - g(U)||^2 + lambda sum_t ||u_t - u_{t-1}||^2 (private).

For affine g this is linear least squares on the stacked system [G; sqrt(lambda) D] u = [b; 0]
(D the first-difference operator over time, per input dimension). Without active bounds it is
solved exactly from the normal equations (Cholesky); when the unconstrained solution leaves the
input box, by bounded-variable least squares (``scipy.optimize.lsq_linear``, BVLS, exact
active set). The residual returned is the KKT residual max_i |u_i - clip(u_i - grad_i)|.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import scipy.linalg
from scipy.optimize import brentq, lsq_linear

from .._errors import ConfigError, NumericalError, ShapeError
from .._validation import check_positive_int
from ._basis import difference_matrix
from ._sparse import _affine_problem


def change_operator(T: int, m: int) -> np.ndarray:
    """``((T - 1) m, T m)`` matrix D with (D vec(U)) = vec(u_t - u_{t-1}, t = 1..T-1)."""
    return np.kron(difference_matrix(T, 1, pad=False), np.eye(m))


def total_change(U: np.ndarray) -> np.ndarray:
    """sum_t ||u_t - u_{t-1}||^2 of ``(..., T, m)`` inputs -> ``(...)``."""
    d = np.diff(np.asarray(U, dtype=np.float64), axis=-2)
    return np.sum(d * d, axis=(-2, -1))


class _Consistent:
    """Eq. 6 for one affine problem; solves many lambdas cheaply (shared products)."""

    def __init__(self, G: Any, c0: Any, target: Any, low: Any, high: Any, m: int) -> None:
        self.G, self.b, self.low, self.high = _affine_problem(G, c0, target, low, high)
        n = self.G.shape[1]
        m = check_positive_int(m, "input_dim")
        if n % m:
            raise ShapeError(f"G has {n} input columns, not a multiple of input_dim={m}")
        self.D = change_operator(n // m, m)
        self.Q = self.G.T @ self.G
        self.q = self.G.T @ self.b
        self.P = self.D.T @ self.D
        self.bounded = bool(np.any(np.isfinite(self.low)) or np.any(np.isfinite(self.high)))

    def solve(self, lam: float, tol: float = 1e-10) -> np.ndarray:
        M = self.Q + lam * self.P
        try:
            u = scipy.linalg.solve(M, self.q, assume_a="pos", check_finite=False)
        except (np.linalg.LinAlgError, ValueError):
            A = np.vstack([self.G, np.sqrt(lam) * self.D])
            rhs = np.concatenate([self.b, np.zeros(self.D.shape[0])])
            u = np.linalg.lstsq(A, rhs, rcond=None)[0]
        scale = 1e-12 * max(1.0, float(np.max(np.abs(u))))
        if self.bounded and (np.any(u < self.low - scale) or np.any(u > self.high + scale)):
            A = np.vstack([self.G, np.sqrt(lam) * self.D])
            rhs = np.concatenate([self.b, np.zeros(self.D.shape[0])])
            res = lsq_linear(
                A, rhs, bounds=(self.low, self.high), method="bvls", tol=tol, lsq_solver="exact"
            )
            u = res.x
        return np.clip(u, self.low, self.high)

    def change(self, u: np.ndarray) -> float:
        d = self.D @ u
        return float(d @ d)

    def objective(self, u: np.ndarray, lam: float) -> float:
        r = self.G @ u - self.b
        return float(r @ r) + lam * self.change(u)

    def residual(self, u: np.ndarray, lam: float) -> float:
        grad = 2.0 * ((self.Q + lam * self.P) @ u - self.q)
        return float(np.max(np.abs(u - np.clip(u - grad, self.low, self.high)), initial=0.0))

    def for_change(self, target_change: float, tol: float = 1e-10) -> tuple[np.ndarray, float]:
        """u and lambda with change(u) = target_change (lambda = 0 if the fit is already below)."""
        u0 = self.solve(0.0, tol)
        c0 = self.change(u0)
        if c0 <= target_change * (1.0 + tol) or (target_change <= 0 and c0 <= 0):
            return u0, 0.0
        if target_change <= 0:
            raise ConfigError("the change budget must be > 0")
        tq = float(np.trace(self.Q))
        tp = float(np.trace(self.P))
        hi = tq / tp if tp > 0 and tq > 0 else 1.0
        for _ in range(80):
            if self.change(self.solve(hi, tol)) <= target_change:
                break
            hi *= 10.0
        else:
            raise NumericalError("could not bracket lambda for the requested input change")
        lo = hi / 10.0
        for _ in range(80):
            if self.change(self.solve(lo, tol)) > target_change:
                break
            lo /= 10.0
        else:
            return self.solve(lo, tol), lo

        def fn(z: float) -> float:
            return self.change(self.solve(float(np.exp(z)), tol)) / target_change - 1.0

        z = brentq(
            fn, np.log(lo), np.log(hi), xtol=1e-13, rtol=4 * np.finfo(float).eps, maxiter=300
        )
        lam = float(np.exp(z))
        return self.solve(lam, tol), lam


def solve_consistent(
    G: Any,
    c0: Any,
    target: Any,
    lam: float,
    low: Any = -np.inf,
    high: Any = np.inf,
    *,
    input_dim: int = 1,
    tol: float = 1e-10,
) -> tuple[np.ndarray, float, float]:
    """Solve Eq. 6 for affine dynamics: min_u ||target - (G u + c0)||^2 + lam ||D u||^2.

    Args:
        G: ``(N, n)`` with n = T m (row-major vec of the ``(T, m)`` inputs).
        c0: ``(N,)`` affine offset.
        target: ``(N,)`` or ``(T + 1, d)`` demonstrated trajectory.
        lam: lambda >= 0.
        low, high: input bounds broadcastable to ``(n,)``.
        input_dim: m, the input dimension (the differences are u_t - u_{t-1}, t = 1..T-1).
        tol: tolerance of the bounded least-squares solver (when bounds are active).

    Returns:
        ``(u, objective, residual)``: ``u`` ``(n,)``, the objective value and the KKT residual
        max_i |u_i - clip(u_i - grad_i, low_i, high_i)| (0 at the exact optimum).
    """
    lam = float(lam)
    if not np.isfinite(lam) or lam < 0:
        raise ConfigError(f"lam must be a finite number >= 0, got {lam}")
    prob = _Consistent(G, c0, target, low, high, input_dim)
    u = prob.solve(lam, tol)
    obj = prob.objective(u, lam)
    if not (np.all(np.isfinite(u)) and np.isfinite(obj)):
        raise NumericalError("solve_consistent produced a non-finite solution")
    return u, obj, prob.residual(u, lam)
