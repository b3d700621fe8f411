"""Sparse inputs, Eq. 5: min_U ||xi - g(U)||^2 + lambda ||U||_1^2 for affine g (private).

With vec(g(U)) = G u + c0 the problem is convex. It is solved by FISTA (accelerated proximal
gradient with adaptive restart) using the closed-form prox of lambda ||u||_1^2 + box, followed
by an active-set polish (the exact solution on the identified support and sign pattern). The
certificate is the Fenchel duality gap

    gap(u) = h(u) + h*(w) - <w, u>,   w = -grad f(u),   h = lambda ||.||_1^2 + indicator(box),

an upper bound on objective(u) - min objective, computed in closed form (h* is a greedy
fractional-knapsack maximisation). The effort-budget variant min f s.t. ||u||_1 <= s is the
same problem in constrained form; its KKT multiplier mu gives the equivalent
lambda = mu / (2 s). The budget form is solved exactly for all budgets of a demonstration by
one homotopy path (``_sparse_path.py``); every such solution is certified by the Eq. 5 gap, and
the FISTA-based iterative solver remains as the fallback.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from .._errors import ConfigError, NumericalError, ShapeError
from .._threads import single_blas_thread
from .._validation import as_float_array
from ._sparse_path import PathFailure, sparse_budget_path


def lsq_linear(*args: Any, **kwargs: Any) -> Any:
    """``scipy.optimize.lsq_linear``, imported on first use (discrete interfaces never need
    SciPy here)."""
    from scipy.optimize import lsq_linear as _lsq

    return _lsq(*args, **kwargs)


def _affine_problem(
    G: Any, c0: Any, target: Any, low: Any, high: Any
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Validate ``(G, c0, target, low, high)``; return ``G, b = target - c0, low, high``."""
    G = as_float_array(G, "G", ndim=2)
    c0 = as_float_array(c0, "c0").reshape(-1)
    target = as_float_array(target, "target").reshape(-1)
    N, n = G.shape
    if c0.size != N or target.size != N:
        raise ShapeError(
            f"c0 and target must have G.shape[0]={N} entries, got {c0.size}, {target.size}"
        )
    lo = np.broadcast_to(np.asarray(low, dtype=np.float64), (n,)).astype(np.float64)
    hi = np.broadcast_to(np.asarray(high, dtype=np.float64), (n,)).astype(np.float64)
    if np.any(np.isnan(lo)) or np.any(np.isnan(hi)):
        raise ShapeError("input bounds contain NaN")
    if np.any(lo > hi):
        raise ConfigError("input bounds must satisfy low <= high")
    return G, target - c0, lo, hi


def _caps(v: np.ndarray, low: np.ndarray, high: np.ndarray) -> np.ndarray:
    """Room from 0 to the box in the direction of sign(v) (0 where v == 0)."""
    return np.where(v > 0, high, np.where(v < 0, -low, 0.0))


def _psi_knots(a: np.ndarray, cap: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Knots, values and right-slopes of psi(tau) = sum_i clip(a_i - tau, 0, cap_i), tau >= 0."""
    ev = np.concatenate([a - cap, a])
    dl = np.concatenate([-np.ones_like(a), np.ones_like(a)])
    keep = ev > 0
    order = np.argsort(ev[keep], kind="stable")
    knots = np.concatenate([[0.0], ev[keep][order]])
    slope0 = -float(np.count_nonzero((a - cap <= 0) & (a > 0)))
    slopes = slope0 + np.concatenate([[0.0], np.cumsum(dl[keep][order])])
    psi0 = float(np.sum(np.minimum(a, cap)))
    vals = psi0 + np.concatenate([[0.0], np.cumsum(slopes[:-1] * np.diff(knots))])
    return knots, vals, slopes


def _prox_threshold(a: np.ndarray, cap: np.ndarray, c: float) -> float:
    """tau >= 0 with tau = c * psi(tau) (prox of the squared L1 norm)."""
    knots, vals, slopes = _psi_knots(a, cap)
    h = knots - c * vals
    if h[0] >= 0:
        return 0.0
    j = int(np.argmax(h >= 0)) if np.any(h >= 0) else len(h)
    k = j - 1
    return float(knots[k] - h[k] / (1.0 - c * slopes[k]))


def _budget_threshold(a: np.ndarray, cap: np.ndarray, s: float) -> float:
    """Smallest tau >= 0 with psi(tau) <= s (projection onto the L1 ball, in the box)."""
    knots, vals, slopes = _psi_knots(a, cap)
    if vals[0] <= s:
        return 0.0
    j = int(np.argmax(vals <= s))
    k = j - 1
    return float(knots[k] + (s - vals[k]) / slopes[k])


def prox_sq_l1(v: np.ndarray, c: float, low: np.ndarray, high: np.ndarray) -> np.ndarray:
    """argmin_u ||u - v||^2 / 2 + (c / 2) ||u||_1^2 over low <= u <= high (0 in the box)."""
    a = np.abs(v)
    cap = _caps(v, low, high)
    tau = _prox_threshold(a, cap, c)
    return np.sign(v) * np.clip(a - tau, 0.0, cap)


def project_l1_box(v: np.ndarray, s: float, low: np.ndarray, high: np.ndarray) -> np.ndarray:
    """Euclidean projection onto {||u||_1 <= s} intersected with the box (0 in the box)."""
    a = np.abs(v)
    cap = _caps(v, low, high)
    tau = _budget_threshold(a, cap, s)
    return np.sign(v) * np.clip(a - tau, 0.0, cap)


def _conj_sq_l1(w: np.ndarray, lam: float, low: np.ndarray, high: np.ndarray) -> float:
    """h*(w) = max_{u in box} <w, u> - lam ||u||_1^2 (greedy knapsack, exact)."""
    a = np.abs(w)
    cap = _caps(w, low, high)
    order = np.argsort(-a, kind="stable")
    a, cap = a[order], cap[order]
    with np.errstate(invalid="ignore"):
        cap = np.where(a > 0, cap, 0.0)
        S = np.concatenate([[0.0], np.cumsum(cap)])
        Lpre = np.concatenate([[0.0], np.cumsum(np.where(cap > 0, a * cap, 0.0))])
        s_prev = S[:-1]
        valid = np.isfinite(s_prev)
        cand = np.clip(a / (2.0 * lam), s_prev, S[1:])
        vals = Lpre[:-1] + a * (cand - s_prev) - lam * cand**2
    vals = np.where(valid, vals, -np.inf)
    return float(max(0.0, np.max(vals))) if vals.size else 0.0


def _support_linear(w: np.ndarray, s: float, low: np.ndarray, high: np.ndarray) -> float:
    """max_{||u||_1 <= s, u in box} <w, u> (greedy fractional knapsack)."""
    a = np.abs(w)
    cap = _caps(w, low, high)
    order = np.argsort(-a, kind="stable")
    a, cap = a[order], np.minimum(cap[order], s)
    S = np.concatenate([[0.0], np.cumsum(cap)])
    take = np.clip(s - S[:-1], 0.0, cap)
    return float(np.sum(a * take))


def sparse_gap(
    Q: np.ndarray, q: np.ndarray, u: np.ndarray, lam: float, low: np.ndarray, high: np.ndarray
) -> float:
    """Duality gap of min u^T Q u - 2 q^T u + lam ||u||_1^2 (box) at u."""
    w = -2.0 * (Q @ u - q)
    l1 = float(np.sum(np.abs(u)))
    return max(0.0, lam * l1 * l1 + _conj_sq_l1(w, lam, low, high) - float(w @ u))


def budget_gap(
    Q: np.ndarray, q: np.ndarray, u: np.ndarray, s: float, low: np.ndarray, high: np.ndarray
) -> float:
    """Frank-Wolfe gap of min u^T Q u - 2 q^T u s.t. ||u||_1 <= s, box, at feasible u."""
    w = -2.0 * (Q @ u - q)
    return max(0.0, _support_linear(w, s, low, high) - float(w @ u))


def _fista(
    Q: np.ndarray,
    q: np.ndarray,
    x0: np.ndarray,
    prox: Any,
    gap: Any,
    tol_abs: float,
    max_iter: int,
    polish: Any = None,
) -> tuple[np.ndarray, float]:
    """FISTA with gradient-based adaptive restart; stops when ``gap(x) <= tol_abs``.

    Every 10 iterations the gap is checked and, if ``polish`` is given, the exact solution on
    the current support/sign pattern is tried; it is returned as soon as its gap certifies it.
    """
    L = 2.0 * float(np.linalg.eigvalsh(Q)[-1])
    t = 1.0 / L if L > 0 else 0.0
    x = x0  # feasible start (the caller projects it)
    g_val = gap(x)
    if g_val <= tol_abs or L <= 0:
        return x, g_val
    if polish is not None:
        p = polish(x)
        if p is not None and (gp := gap(p)) <= tol_abs:
            return p, gp
    y = x.copy()
    theta = 1.0
    for it in range(1, max_iter + 1):
        x_new = prox(y - t * 2.0 * (Q @ y - q), t)
        if float((y - x_new) @ (x_new - x)) > 0:
            theta, y = 1.0, x_new.copy()
        else:
            theta_new = 0.5 * (1.0 + np.sqrt(1.0 + 4.0 * theta * theta))
            y = x_new + ((theta - 1.0) / theta_new) * (x_new - x)
            theta = theta_new
        x = x_new
        if it % 10 == 0 or it == max_iter:
            g_val = gap(x)
            if g_val <= tol_abs:
                break
            if polish is not None:
                p = polish(x)
                if p is not None and (gp := gap(p)) <= tol_abs:
                    return p, gp
    return x, g_val


def _partition(u: np.ndarray, low: np.ndarray, high: np.ndarray) -> tuple[np.ndarray, ...]:
    eps = 1e-10 * max(1.0, float(np.max(np.abs(u))) if u.size else 1.0)
    zero = np.abs(u) <= eps
    capped = ~zero & ((u >= high - eps) | (u <= low + eps))
    free = ~zero & ~capped
    uc = np.where(u > 0, high, low)
    return zero, capped, free, uc


def _polish_penalized(
    Q: np.ndarray, q: np.ndarray, u: np.ndarray, lam: float, low: np.ndarray, high: np.ndarray
) -> np.ndarray | None:
    """Exact minimiser on the support/sign pattern of u (None if it leaves the pattern)."""
    _zero, capped, free, ucap = _partition(u, low, high)
    if not np.any(free):
        return None
    sig = np.sign(u[free])
    u_c = ucap[capped]
    l1c = float(np.sum(np.abs(u_c)))
    A = Q[np.ix_(free, free)] + lam * np.outer(sig, sig)
    rhs = q[free] - Q[np.ix_(free, capped)] @ u_c - lam * sig * l1c
    try:
        uf = np.linalg.solve(A, rhs)
    except np.linalg.LinAlgError:
        return None
    if np.any(np.sign(uf) != sig) or np.any(uf < low[free]) or np.any(uf > high[free]):
        return None
    out = np.zeros_like(u)
    out[capped] = u_c
    out[free] = uf
    return out


def _polish_budget(
    Q: np.ndarray, q: np.ndarray, u: np.ndarray, s: float, low: np.ndarray, high: np.ndarray
) -> tuple[np.ndarray, float] | None:
    """Exact minimiser of the budget problem on u's pattern with ||u||_1 = s, and its mu."""
    _zero, capped, free, ucap = _partition(u, low, high)
    if not np.any(free):
        return None
    sig = np.sign(u[free])
    u_c = ucap[capped]
    nf = int(np.count_nonzero(free))
    K = np.zeros((nf + 1, nf + 1))
    K[:nf, :nf] = 2.0 * Q[np.ix_(free, free)]
    K[:nf, nf] = sig
    K[nf, :nf] = sig
    rhs = np.concatenate(
        [2.0 * (q[free] - Q[np.ix_(free, capped)] @ u_c), [s - float(np.sum(np.abs(u_c)))]]
    )
    try:
        sol = np.linalg.solve(K, rhs)
    except np.linalg.LinAlgError:
        return None
    uf, mu = sol[:nf], float(sol[nf])
    if not (np.all(np.sign(uf) == sig) and np.isfinite(mu)):
        return None
    if np.any(uf < low[free]) or np.any(uf > high[free]):
        return None
    out = np.zeros_like(u)
    out[capped] = u_c
    out[free] = uf
    return out, mu


def _bvls_split(
    G: np.ndarray, b: np.ndarray, lam: float, low: np.ndarray, high: np.ndarray
) -> np.ndarray:
    """Eq. 5 as bounded least squares in (p, q) >= 0, u = p - q (BVLS, exact active set).

    ||G u - b||^2 + lam ||u||_1^2 = ||[G, -G; sqrt(lam) 1^T, sqrt(lam) 1^T] z - [b; 0]||^2 at
    every z with min(p_i, q_i) = 0, which holds at the optimum.
    """
    n = G.shape[1]
    A = np.vstack([np.hstack([G, -G]), np.full((1, 2 * n), np.sqrt(lam))])
    y = np.concatenate([b, [0.0]])
    ub = np.concatenate([high, -low])
    try:
        res = lsq_linear(
            A, y, bounds=(np.zeros(2 * n), ub), method="bvls", tol=1e-14, lsq_solver="exact"
        )
        u = res.x[:n] - res.x[n:]
    except (ValueError, np.linalg.LinAlgError):
        u = np.zeros(n)
    return np.clip(u, low, high) if np.all(np.isfinite(u)) else np.zeros(n)


def _check_zero_in_box(low: np.ndarray, high: np.ndarray) -> None:
    if np.any(low > 0) or np.any(high < 0):
        raise ConfigError(
            "sparse inputs need the zero input inside the input bounds (low <= 0 <= high)"
        )


@single_blas_thread
def solve_sparse(
    G: Any,
    c0: Any,
    target: Any,
    lam: float,
    low: Any = -np.inf,
    high: Any = np.inf,
    *,
    tol: float = 1e-10,
    max_iter: int = 20000,
    x0: Any = None,
) -> tuple[np.ndarray, float, float]:
    """Solve Eq. 5 for affine dynamics: min_u ||target - (G u + c0)||^2 + lam ||u||_1^2.

    Args:
        G: ``(N, n)`` with N = (T + 1) d states and n = T m inputs (row-major vec).
        c0: ``(N,)`` affine offset (the rollout of zero inputs).
        target: ``(N,)`` or ``(T + 1, d)`` the demonstrated trajectory xi.
        lam: lambda > 0.
        low, high: input bounds, scalars or broadcastable to ``(n,)``; must contain 0.
        tol: stop when the duality gap is <= ``tol * ||target - c0||^2``.
        max_iter: FISTA iteration cap.
        x0: optional ``(n,)`` warm start.

    Returns:
        ``(u, objective, certificate)``: ``u`` ``(n,)`` (reshape to ``(T, m)``), the objective
        value reached and the duality gap (a bound on objective - optimum).
    """
    G, b, low, high = _affine_problem(G, c0, target, low, high)
    _check_zero_in_box(low, high)
    lam = float(lam)
    if not np.isfinite(lam) or lam <= 0:
        raise ConfigError(f"lam must be a finite number > 0, got {lam}")
    n = G.shape[1]
    Q, q = G.T @ G, G.T @ b
    scale = max(float(b @ b), 1e-300)

    def prox(v: np.ndarray, t: float) -> np.ndarray:
        return prox_sq_l1(v, 2.0 * t * lam, low, high)

    def gap(u: np.ndarray) -> float:
        return sparse_gap(Q, q, u, lam, low, high)

    def polish(u: np.ndarray) -> np.ndarray | None:
        return _polish_penalized(Q, q, u, lam, low, high)

    if x0 is not None:
        x = np.clip(as_float_array(x0, "x0").reshape(n), low, high)
        if (g_val := gap(x)) <= tol * scale:
            u = x
        else:
            u, g_val = _fista(Q, q, x, prox, gap, tol * scale, max_iter, polish)
    else:
        u = _bvls_split(G, b, lam, low, high)
        if (g_val := gap(u)) > tol * scale:
            u, g_val = _fista(Q, q, u, prox, gap, tol * scale, max_iter, polish)
    r = G @ u - b
    obj = float(r @ r + lam * np.sum(np.abs(u)) ** 2)
    if not (np.all(np.isfinite(u)) and np.isfinite(obj)):
        raise NumericalError("solve_sparse produced a non-finite solution")
    return u, obj, float(g_val)


def _accept_path(
    Q: np.ndarray,
    q: np.ndarray,
    got: tuple[np.ndarray, float, bool],
    s: float,
    low: np.ndarray,
    high: np.ndarray,
    tol_abs: float,
) -> tuple[np.ndarray, float, float] | None:
    """A path solution ``(u, lam, certificate)`` if its certificate holds, else ``None``.

    Binding budgets: clipped to the box (rounding), ||u||_1 = s to 1e-9 relative and the Eq. 5
    duality gap at lambda = nu / s <= ``tol_abs``. Non-binding (lambda = 0): the Frank-Wolfe
    gap of the constrained form <= ``tol_abs``.
    """
    u, nu, binding = got
    if not np.all(np.isfinite(u)):
        return None
    u = np.clip(u, low, high)
    if binding and nu > 0:
        if abs(float(np.sum(np.abs(u))) - s) > 1e-9 * s:
            return None
        lam = nu / s
        cert = sparse_gap(Q, q, u, lam, low, high)
        return (u, float(lam), float(cert)) if cert <= tol_abs else None
    cert = budget_gap(Q, q, u, s, low, high)
    return (u, 0.0, float(cert)) if cert <= tol_abs else None


@single_blas_thread
def solve_sparse_budgets(
    G: Any,
    c0: Any,
    target: Any,
    budgets: Any,
    low: Any = -np.inf,
    high: Any = np.inf,
    *,
    tol: float = 1e-10,
    max_iter: int = 20000,
) -> list[tuple[np.ndarray, float, float]]:
    """Eq. 5 at the lambdas for which ||u*||_1 = each budget, from one exact homotopy path.

    All budgets of one problem are read off a single piecewise-linear solution path of the
    constrained form (:func:`._sparse_path.sparse_budget_path`), each re-solved exactly on its
    pattern; lambda = nu / s from the multiplier. Every binding solution is certified by the
    Eq. 5 duality gap (<= ``tol * ||target - c0||^2``); a non-binding one (lambda = 0) by the
    Frank-Wolfe gap of the constrained form. A budget whose certificate is not met, or a path
    that cannot be followed, falls back to :func:`_solve_sparse_budget_iterative` (the same
    problem by projected FISTA, secant steps on lambda and exact solves).

    Args:
        G, c0, target, low, high: as :func:`solve_sparse`.
        budgets: ``(K,)`` L1 budgets s.

    Returns:
        per budget ``(u (n,), lam, certificate)``, in the order of ``budgets``.
    """
    G, b, low, high = _affine_problem(G, c0, target, low, high)
    _check_zero_in_box(low, high)
    n = G.shape[1]
    bs = np.atleast_1d(np.asarray(budgets, dtype=np.float64)).reshape(-1)
    Q, q = G.T @ G, G.T @ b
    scale = max(float(b @ b), 1e-300)
    pos = np.flatnonzero(bs > 0)
    res: list[tuple[np.ndarray, float, float] | None] = [None] * bs.size
    for i in np.flatnonzero(~(bs > 0)):
        res[i] = (np.zeros(n), 0.0, 0.0)
    path: list[Any] = [None] * pos.size
    if pos.size:
        try:
            path = sparse_budget_path(Q, q, bs[pos], low, high)
        except PathFailure:
            pass
    for j, i in enumerate(pos):
        s = float(bs[i])
        if path[j] is not None:
            ok = _accept_path(Q, q, path[j], s, low, high, tol * scale)
            if ok is not None:
                res[i] = ok
                continue
        res[i] = _solve_sparse_budget_iterative(
            G, np.zeros_like(b), b, s, low, high, tol=tol, max_iter=max_iter
        )
    return res  # type: ignore[return-value]  # every slot is filled: bs <= 0 or in pos


@single_blas_thread
def solve_sparse_budget(
    G: np.ndarray,
    c0: np.ndarray,
    target: np.ndarray,
    budget: float,
    low: Any = -np.inf,
    high: Any = np.inf,
    *,
    tol: float = 1e-10,
    max_iter: int = 20000,
    x0: np.ndarray | None = None,
) -> tuple[np.ndarray, float, float]:
    """Eq. 5 at the lambda for which ||u*||_1 = budget (constrained form).

    With a warm start ``x0`` (the Levenberg-Marquardt iterate of a nonlinear g), first the
    exact solution on x0's support/sign pattern is tried and kept if its Eq. 5 duality gap
    certifies it; otherwise the exact homotopy of :func:`solve_sparse_budgets`; if that cannot
    be certified either, :func:`_solve_sparse_budget_iterative`.

    Returns:
        ``(u, lam, certificate)`` as :func:`_solve_sparse_budget_iterative`.
    """
    G, b, low, high = _affine_problem(G, c0, target, low, high)
    s = float(budget)
    if s <= 0:
        _check_zero_in_box(low, high)
        return np.zeros(G.shape[1]), 0.0, 0.0
    zeros = np.zeros_like(b)
    Q, q = G.T @ G, G.T @ b
    if x0 is not None:  # exact solve on the warm start's pattern, kept only if certified
        _check_zero_in_box(low, high)
        xw = project_l1_box(as_float_array(x0, "x0").reshape(-1), s, low, high)
        pol = _polish_budget(Q, q, xw, s, low, high)
        if pol is not None and pol[1] > 0:
            uw = np.clip(pol[0], low, high)
            cert = sparse_gap(Q, q, uw, pol[1] / (2.0 * s), low, high)
            if cert <= tol * max(float(b @ b), 1e-300):
                return uw, float(pol[1] / (2.0 * s)), float(cert)
    _check_zero_in_box(low, high)
    try:
        (got,) = sparse_budget_path(Q, q, np.array([s]), low, high)
        ok = _accept_path(Q, q, got, s, low, high, tol * max(float(b @ b), 1e-300))
        if ok is not None:
            return ok
    except PathFailure:
        pass
    return _solve_sparse_budget_iterative(
        G, zeros, b, s, low, high, tol=tol, max_iter=max_iter, x0=x0
    )


def _solve_sparse_budget_iterative(
    G: np.ndarray,
    c0: np.ndarray,
    target: np.ndarray,
    budget: float,
    low: Any = -np.inf,
    high: Any = np.inf,
    *,
    tol: float = 1e-10,
    max_iter: int = 20000,
    x0: np.ndarray | None = None,
) -> tuple[np.ndarray, float, float]:
    """Eq. 5 at the lambda for which ||u*||_1 = budget (constrained form; iterative fallback).

    Solves min ||target - G u - c0||^2 s.t. ||u||_1 <= budget (box), reads lambda = mu/(2 s)
    off the KKT multiplier, then re-solves Eq. 5 at that lambda (warm start) so the returned
    ``u`` carries the Eq. 5 duality-gap certificate.

    Returns:
        ``(u, lam, certificate)``; ``lam = 0`` when the budget is not binding (the
        unregularised fit already has ||u||_1 <= budget); then the certificate is the
        Frank-Wolfe gap of the constrained problem.
    """
    G, b, low, high = _affine_problem(G, c0, target, low, high)
    _check_zero_in_box(low, high)
    n = G.shape[1]
    s = float(budget)
    if s <= 0:
        return np.zeros(n), 0.0, 0.0
    Q, q = G.T @ G, G.T @ b
    scale = max(float(b @ b), 1e-300)
    x = np.zeros(n) if x0 is None else np.asarray(x0, dtype=np.float64).reshape(n)
    x = project_l1_box(x, s, low, high)

    def prox(v: np.ndarray, t: float) -> np.ndarray:
        return project_l1_box(v, s, low, high)

    def gap(u: np.ndarray) -> float:
        return budget_gap(Q, q, u, s, low, high)

    def polish(u: np.ndarray) -> np.ndarray | None:
        out = _polish_budget(Q, q, u, s, low, high)
        return None if out is None else out[0]

    # 1) identify the solution of the constrained form (loose tolerance + exact polish)
    u, g_val = _fista(Q, q, x, prox, gap, max(tol, 1e-7) * scale, max_iter, polish)
    if float(np.sum(np.abs(u))) < s * (1.0 - 1e-9):
        return u, 0.0, float(g_val)
    pol = _polish_budget(Q, q, u, s, low, high)
    if pol is not None:
        u, mu = pol
    else:
        grad = 2.0 * (Q @ u - q)
        nz = np.abs(u) > 0
        mu = float(np.median(-grad[nz] * np.sign(u[nz]))) if np.any(nz) else 0.0
    if mu <= 0:
        return u, 0.0, float(budget_gap(Q, q, u, s, low, high))
    # 2) lambda = mu / (2 s); refine by secant steps on log lambda -> log ||u*(lambda)||_1
    zeros = np.zeros_like(b)
    log_lam = np.log(mu / (2.0 * s))
    u2, _, cert = solve_sparse(
        G, zeros, b, np.exp(log_lam), low, high, tol=tol, max_iter=max_iter, x0=u
    )
    hist = [(log_lam, np.log(max(np.sum(np.abs(u2)), 1e-300)), u2, cert)]
    target_log = np.log(s)
    for _ in range(12):
        ll, le, u2, cert = hist[-1]
        if abs(le - target_log) <= 1e-10:
            break
        if len(hist) == 1:
            slope = -1.0
        else:
            ll0, le0 = hist[-2][0], hist[-2][1]
            slope = (le - le0) / (ll - ll0) if ll != ll0 else -1.0
            if not slope < 0:
                slope = -1.0
        step = float(np.clip((target_log - le) / slope, -2.0, 2.0))
        ll_new = ll + step
        u_new, _, c_new = solve_sparse(
            G, zeros, b, np.exp(ll_new), low, high, tol=tol, max_iter=max_iter
        )
        hist.append((ll_new, np.log(max(np.sum(np.abs(u_new)), 1e-300)), u_new, c_new))
    best = min(hist, key=lambda h: abs(h[1] - target_log))
    return best[2], float(np.exp(best[0])), float(best[3])
