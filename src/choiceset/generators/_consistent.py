"""Consistent inputs, Eq. 6: min_U ||xi - g(U)||^2 + lambda sum_t ||u_t - u_{t-1}||^2 (private).

For affine g this is linear least squares on the stacked system [G; sqrt(lambda) D] u = [b; 0]
(D the first-difference operator over time, per input dimension). Without active bounds it is
solved exactly from the normal equations (Cholesky); when the unconstrained solution leaves the
input box, by bounded-variable least squares (``scipy.optimize.lsq_linear``, BVLS, exact
active set). The residual returned is the KKT residual max_i |u_i - clip(u_i - grad_i)|.
Many lambdas of one problem share one generalised eigendecomposition (O(n^2) per lambda, O(n)
per change evaluation); active bounds are handled by exact block principal pivoting on the
normal equations, with BVLS as the fallback.
"""

from __future__ import annotations

from typing import Any, Literal

import numpy as np

from .._errors import ConfigError, NumericalError, ShapeError
from .._threads import single_blas_thread
from .._validation import check_positive_int
from ._basis import difference_matrix
from ._sparse import _affine_problem


def _linalg() -> Any:
    """``scipy.linalg``, imported on first use (discrete interfaces never need SciPy here)."""
    import scipy.linalg

    return scipy.linalg


def brentq(*args: Any, **kwargs: Any) -> Any:
    """``scipy.optimize.brentq``, imported on first use."""
    from scipy.optimize import brentq as _brentq

    return _brentq(*args, **kwargs)


def lsq_linear(*args: Any, **kwargs: Any) -> Any:
    """``scipy.optimize.lsq_linear``, imported on first use."""
    from scipy.optimize import lsq_linear as _lsq

    return _lsq(*args, **kwargs)


def change_operator(T: int, m: int) -> np.ndarray:
    """``((T - 1) m, T m)`` matrix D with (D vec(U)) = vec(u_t - u_{t-1}, t = 1..T-1)."""
    return np.kron(difference_matrix(T, 1, pad=False), np.eye(m))


def total_change(U: np.ndarray) -> np.ndarray:
    """sum_t ||u_t - u_{t-1}||^2 of ``(..., T, m)`` inputs -> ``(...)``."""
    d = np.diff(np.asarray(U, dtype=np.float64), axis=-2)
    return np.sum(d * d, axis=(-2, -1))


def box_qp(
    M: np.ndarray,
    q: np.ndarray,
    low: np.ndarray,
    high: np.ndarray,
    u_free: np.ndarray,
    max_iter: int = 100,
) -> np.ndarray | None:
    """min u^T M u - 2 q^T u over low <= u <= high, M positive definite (block pivoting).

    Starts with the bounds that the unconstrained minimiser ``u_free`` violates fixed, solves
    the free block exactly (Cholesky of M_FF), then frees bounds whose multiplier has the wrong
    sign and fixes free variables outside the box, until the KKT conditions hold exactly.
    Returns ``None`` if that does not happen within ``max_iter`` exchanges (cycling, a
    singular block): the caller then uses BVLS on the stacked system.
    """
    at_hi = u_free > high
    at_lo = u_free < low
    for _ in range(max_iter):
        fixed = at_hi | at_lo
        u = np.where(at_hi, high, np.where(at_lo, low, 0.0))
        F = np.flatnonzero(~fixed)
        if F.size:
            Fx = np.flatnonzero(fixed)
            rhs = q[F] - M[np.ix_(F, Fx)] @ u[Fx]
            try:
                cf = _linalg().cho_factor(M[np.ix_(F, F)], check_finite=False)
            except (np.linalg.LinAlgError, ValueError):
                return None
            u[F] = _linalg().cho_solve(cf, rhs, check_finite=False)
        if not np.all(np.isfinite(u)):
            return None
        g = M @ u - q  # half the gradient; at an upper bound the optimum needs g <= 0
        tol_g = 1e-12 * max(1.0, float(np.max(np.abs(q), initial=0.0)))
        rel = at_hi & (g > tol_g) | at_lo & (g < -tol_g)
        up = ~fixed & (u > high)
        dn = ~fixed & (u < low)
        if not (np.any(rel) or np.any(up) or np.any(dn)):
            return np.clip(u, low, high)
        at_hi = (at_hi & ~rel) | up
        at_lo = (at_lo & ~rel) | dn
    return None


class _Consistent:
    """Eq. 6 for one affine problem; solves many lambdas cheaply (shared products)."""

    @single_blas_thread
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
        # None: not computed yet; False: tried and unusable
        self._eig: tuple[np.ndarray, np.ndarray, np.ndarray, float] | Literal[False] | None = None
        self._memo: dict[tuple[float, float], np.ndarray] = {}  # (lam, tol) -> solution

    def _spectral(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, float] | None:
        """Generalised eigendecomposition of the pencil (P, M0), M0 = Q + lam0 P (once).

        With P V = M0 V diag(theta), V^T M0 V = I: (Q + lam P)^{-1} q =
        V diag(1 / (1 + (lam - lam0) theta)) V^T q, so every lambda costs one O(n^2) product
        instead of a new factorisation. lam0 = tr(Q) / tr(P) makes M0 positive definite even
        when G is rank-deficient (then lambda = 0 uses the direct solve). ``None`` when M0 is
        not positive definite or the decomposition fails its check against a direct solve.
        """
        if self._eig is None:
            self._eig = False
            tq, tp = float(np.trace(self.Q)), float(np.trace(self.P))
            lam0 = tq / tp if tp > 0 and tq > 0 else 1.0
            try:
                M0 = self.Q + lam0 * self.P
                theta, V = _linalg().eigh(self.P, M0, check_finite=False)
                theta = np.maximum(theta, 0.0)
                z = V.T @ self.q
                u0 = V @ z  # check against a direct solve at lambda = lam0
                ref = _linalg().solve(M0, self.q, assume_a="pos", check_finite=False)
                tol = 1e-10 * max(1.0, float(np.max(np.abs(ref), initial=0.0)))
                if np.all(np.isfinite(u0)) and np.max(np.abs(u0 - ref), initial=0.0) <= tol:
                    self._eig = (theta, V, z, lam0)
            except (np.linalg.LinAlgError, ValueError):
                pass
        return self._eig or None

    def _direct(self, lam: float) -> np.ndarray:
        M = self.Q + lam * self.P
        try:
            return _linalg().solve(M, self.q, assume_a="pos", check_finite=False)
        except (np.linalg.LinAlgError, ValueError):
            A = np.vstack([self.G, np.sqrt(lam) * self.D])
            rhs = np.concatenate([self.b, np.zeros(self.D.shape[0])])
            return np.linalg.lstsq(A, rhs, rcond=None)[0]

    @single_blas_thread
    def solve(self, lam: float, tol: float = 1e-10) -> np.ndarray:
        """The Eq. 6 solution at ``lam`` (memoised: the fraction searches revisit lambdas)."""
        key = (float(lam), float(tol))
        if (hit := self._memo.get(key)) is None:
            hit = self._memo[key] = self._solve(float(lam), tol)
        return hit.copy()

    def _solve(self, lam: float, tol: float) -> np.ndarray:
        spec = self._spectral() if lam > 0 else None
        u = None
        if spec is not None:
            theta, V, z, lam0 = spec
            den = 1.0 + (lam - lam0) * theta
            if np.min(den) >= 1e-6:  # well conditioned relative to M0
                u = V @ (z / den)
        if u is None:
            u = self._direct(lam)
        scale = 1e-12 * max(1.0, float(np.max(np.abs(u))))
        if self.bounded and (np.any(u < self.low - scale) or np.any(u > self.high + scale)):
            v = box_qp(self.Q + lam * self.P, self.q, self.low, self.high, u)
            if v is not None:
                return v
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

    @single_blas_thread
    def certified(self, u: np.ndarray, lam: float, tol: float = 1e-10) -> tuple[np.ndarray, float]:
        """``(u, KKT residual)``, re-solved directly (no spectral shortcut) when the residual of
        ``u`` exceeds ``1e-8 * max(1, ||2 q||_inf)``."""
        res = self.residual(u, lam)
        if res > 1e-8 * max(1.0, 2.0 * float(np.max(np.abs(self.q), initial=0.0))):
            u = self._direct(lam)
            if self.bounded and (np.any(u < self.low) or np.any(u > self.high)):
                A = np.vstack([self.G, np.sqrt(lam) * self.D])
                rhs = np.concatenate([self.b, np.zeros(self.D.shape[0])])
                u = lsq_linear(
                    A,
                    rhs,
                    bounds=(self.low, self.high),
                    method="bvls",
                    tol=tol,
                    lsq_solver="exact",
                ).x
            u = np.clip(u, self.low, self.high)
            res = self.residual(u, lam)
        return u, res

    def _spectral_change(self, lam: float) -> float | None:
        """change(u(lam)) of the *unconstrained* solution in O(n): sum theta z^2 / den^2."""
        spec = self._spectral() if lam > 0 else None
        if spec is None:
            return None
        theta, _V, z, lam0 = spec
        den = 1.0 + (lam - lam0) * theta
        if np.min(den) < 1e-6:
            return None
        return float(np.sum(theta * (z / den) ** 2))

    def _for_change_spectral(self, target_change: float) -> tuple[np.ndarray, float] | None:
        """The change-fraction root on the O(n) spectral formula; ``None`` unless the solution
        at the root lies inside the box (then it is the root of the box-constrained problem
        too, the map lambda -> change being monotone) and matches the target to 1e-9."""
        if self._spectral() is None:
            return None
        tq, tp = float(np.trace(self.Q)), float(np.trace(self.P))
        hi = tq / tp if tp > 0 and tq > 0 else 1.0
        for _ in range(80):
            ch = self._spectral_change(hi)
            if ch is None:
                return None
            if ch <= target_change:
                break
            hi *= 10.0
        else:
            return None
        lo = hi / 10.0
        for _ in range(80):
            ch = self._spectral_change(lo)
            if ch is None:
                return None
            if ch > target_change:
                break
            lo /= 10.0
        else:
            return None

        def fn(z: float) -> float:
            ch = self._spectral_change(float(np.exp(z)))
            assert ch is not None  # lo <= lam <= hi: both checked above, den grows with lam
            return ch / target_change - 1.0

        z = brentq(
            fn, np.log(lo), np.log(hi), xtol=1e-13, rtol=4 * np.finfo(float).eps, maxiter=300
        )
        lam = float(np.exp(z))
        spec = self._spectral()
        assert spec is not None  # cached, and not None (checked above)
        theta, V, zz, lam0 = spec
        u = V @ (zz / (1.0 + (lam - lam0) * theta))
        if np.any(u < self.low) or np.any(u > self.high):
            return None
        if abs(self.change(u) / target_change - 1.0) > 1e-9:
            return None
        return u, lam

    @single_blas_thread
    def for_change(self, target_change: float, tol: float = 1e-10) -> tuple[np.ndarray, float]:
        """u and lambda with change(u) = target_change (lambda = 0 if the fit is already below)."""
        u0 = self.solve(0.0, tol)
        c0 = self.change(u0)
        if c0 <= target_change * (1.0 + tol) or (target_change <= 0 and c0 <= 0):
            return u0, 0.0
        if target_change <= 0:
            raise ConfigError("the change budget must be > 0")
        fast = self._for_change_spectral(target_change)
        if fast is not None:
            return fast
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


@single_blas_thread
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
    u, resid = prob.certified(prob.solve(lam, tol), lam, tol)
    obj = prob.objective(u, lam)
    if not (np.all(np.isfinite(u)) and np.isfinite(obj)):
        raise NumericalError("solve_consistent produced a non-finite solution")
    return u, obj, resid
