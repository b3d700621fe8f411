"""Exact regularisation path of the effort-budget form of Eq. 5 (private).

For affine g the budget problem

    min_u ||G u - b||^2   s.t.  ||u||_1 <= s,  low <= u <= high

is a parametric QP whose solution u*(s) is piecewise linear in s (a LARS/homotopy path with
box constraints). With c = G^T (b - G u) ("correlations") and nu = mu / 2 (mu the multiplier
of the L1 constraint) its KKT conditions are, for free i (0 < |u_i| < cap_i): c_i = nu sign u_i;
for zero i: c_i <= nu where u_i may grow (high_i > 0) and -c_i <= nu where it may shrink
(low_i < 0); for capped i (at the bound in direction sigma_i): sigma_i c_i >= nu. Starting at
u = 0, nu = max directional correlation, the path lowers nu; on each segment
u_F = Q_FF^{-1}(q_F - Q_FC u_C - nu sigma_F) is linear in nu and the next event (a variable
enters, reaches 0, reaches its bound or leaves its bound) is found in closed form. Q_FF^{-1} is
kept by O(n^2) block updates. All budgets of one demonstration are read off a single path.

At each requested budget the solution is recomputed exactly on the pattern found (Cholesky of
Q_FF) and the Eq. 5 lambda = nu / s is read off the multiplier. The caller certifies the
result with the Eq. 5 Fenchel duality gap and falls back to the iterative solver when the path
cannot be followed (a singular Q_FF, degenerate cycling) or its certificate is not met.
"""

from __future__ import annotations

from typing import Any

import numpy as np

_ZERO, _FREE, _CAP = 0, 1, 2


def _linalg() -> Any:
    """``scipy.linalg``, imported on first use (discrete interfaces never need SciPy here)."""
    import scipy.linalg

    return scipy.linalg


class PathFailure(Exception):
    """The homotopy could not be followed (singular active block, cycling); use a fallback."""


def _exact_on_pattern(
    Q: np.ndarray,
    q: np.ndarray,
    F: np.ndarray,
    C: np.ndarray,
    sig: np.ndarray,
    ucap: np.ndarray,
    s: float,
) -> tuple[np.ndarray, float]:
    """Exact budget solution on the pattern (free F with signs, capped C): ``(u, nu)``."""
    n = q.size
    u = np.zeros(n)
    u[C] = ucap[C]
    sC = float(np.sum(np.abs(ucap[C])))
    if F.size == 0:
        return u, np.nan
    rhs = q[F] - Q[np.ix_(F, C)] @ ucap[C]
    try:
        cf = _linalg().cho_factor(Q[np.ix_(F, F)], check_finite=False)
        x0 = _linalg().cho_solve(cf, rhs, check_finite=False)
        y0 = _linalg().cho_solve(cf, sig[F], check_finite=False)
    except (np.linalg.LinAlgError, ValueError) as exc:
        raise PathFailure("singular active block") from exc
    den = float(sig[F] @ y0)
    if not den > 0:
        raise PathFailure("non-positive path slope")
    nu = (float(sig[F] @ x0) - (s - sC)) / den
    u[F] = x0 - nu * y0
    return u, nu


def _exact_at_zero(
    Q: np.ndarray, q: np.ndarray, F: np.ndarray, C: np.ndarray, ucap: np.ndarray
) -> np.ndarray:
    """The end of the path (nu = 0): the box-constrained least-squares fit on its pattern."""
    u = np.zeros(q.size)
    u[C] = ucap[C]
    if F.size:
        try:
            cf = _linalg().cho_factor(Q[np.ix_(F, F)], check_finite=False)
        except (np.linalg.LinAlgError, ValueError) as exc:
            raise PathFailure("singular active block") from exc
        u[F] = _linalg().cho_solve(cf, q[F] - Q[np.ix_(F, C)] @ ucap[C], check_finite=False)
    return u


def sparse_budget_path(
    Q: np.ndarray,
    q: np.ndarray,
    budgets: np.ndarray,
    low: np.ndarray,
    high: np.ndarray,
    max_events: int | None = None,
) -> list[tuple[np.ndarray, float, bool]]:
    """Solutions of the budget problem at every budget (any order), from one homotopy path.

    Args:
        Q: ``(n, n)`` G^T G (positive semidefinite; the path needs the active blocks PD).
        q: ``(n,)`` G^T b.
        budgets: ``(K,)`` budgets s > 0.
        low, high: ``(n,)`` bounds with low <= 0 <= high.
        max_events: cap on path events (default 20 n + 100); exceeding it raises PathFailure.

    Returns:
        per budget ``(u, nu, binding)``: the solution, nu = mu / 2 (so Eq. 5's lambda = nu / s)
        and whether the budget binds (False: the box-constrained least-squares fit already has
        ||u||_1 <= s, then nu = 0).

    Raises:
        PathFailure: when the path cannot be followed reliably.
    """
    n = q.size
    budgets = np.asarray(budgets, dtype=np.float64)
    order = np.argsort(budgets, kind="stable")
    out: list[tuple[np.ndarray, float, bool] | None] = [None] * budgets.size
    can_up, can_dn = high > 0, low < 0
    status = np.zeros(n, dtype=np.int8)
    sig = np.zeros(n)
    ucap = np.zeros(n)
    u = np.zeros(n)
    c = q.copy()
    dirc = np.where(can_up, c, -np.inf)
    dirc = np.maximum(dirc, np.where(can_dn, -c, -np.inf))
    nu = float(np.max(dirc, initial=-np.inf))
    if not nu > 0:  # u = 0 is optimal for every budget
        return [(np.zeros(n), 0.0, False) for _ in budgets]
    F: list[int] = []
    Hinv = np.zeros((0, 0))
    s_cur = 0.0
    k = 0  # next budget (in sorted order)
    last_out, last_kind, last_sign = -1, "", 0.0
    max_events = 20 * n + 100 if max_events is None else max_events
    scale_q = max(float(np.max(np.abs(q))), 1e-300)
    eps = 1e-12
    for _event in range(max_events):
        Fa = np.asarray(F, dtype=np.int64)
        if Fa.size:
            a = Hinv @ sig[Fa]
            w = Q[:, Fa] @ a
            slope = float(sig[Fa] @ a)
            if not slope > 0:
                raise PathFailure("non-positive path slope")
        else:
            a = np.zeros(0)
            w = np.zeros(n)
            slope = 0.0
        best, kind, idx, sgn = nu, "end", -1, 0.0
        if Fa.size:
            uf, sf = u[Fa], sig[Fa]
            with np.errstate(divide="ignore", invalid="ignore"):
                d0 = np.where(a * sf < 0, -uf / a, np.inf)  # free -> zero
                bnd = np.where(sf > 0, high[Fa], low[Fa])
                d1 = np.where((a * sf > 0) & np.isfinite(bnd), (bnd - uf) / a, np.inf)
            j0, j1 = int(np.argmin(d0)), int(np.argmin(d1))
            if d0[j0] < best:
                best, kind, idx = float(d0[j0]), "drop", j0
            if d1[j1] < best:
                best, kind, idx = float(d1[j1]), "cap", j1
        zero = status == _ZERO
        with np.errstate(divide="ignore", invalid="ignore"):
            dup = np.where(zero & can_up & (1.0 - w > eps), (nu - c) / (1.0 - w), np.inf)
            ddn = np.where(zero & can_dn & (1.0 + w > eps), (nu + c) / (1.0 + w), np.inf)
            capd = status == _CAP
            dcf = np.where(capd & (sig * w - 1.0 > eps), (sig * c - nu) / (sig * w - 1.0), np.inf)
        if last_out >= 0:  # no immediate return of the variable that just left (cycling)
            if last_kind == "cap":
                dcf[last_out] = np.inf
            elif last_sign > 0:  # dropped at 0: it may come back with the other sign only
                dup[last_out] = np.inf
            else:
                ddn[last_out] = np.inf
        for arr, kd, sg in ((dup, "enter", 1.0), (ddn, "enter", -1.0), (dcf, "uncap", 0.0)):
            j = int(np.argmin(arr))
            if arr[j] < best:
                best, kind, idx, sgn = float(max(arr[j], 0.0)), kd, j, sg
        delta = max(best, 0.0)
        # budgets reached on this segment
        while k < order.size and (
            budgets[order[k]] <= s_cur + delta * slope * (1 + 1e-14) or kind == "end"
        ):
            s_t = float(budgets[order[k]])
            if kind == "end" and s_t > s_cur + delta * slope:
                # path ends (nu -> 0) below the budget: not binding, u = box LS fit
                out[order[k]] = (_exact_at_zero(Q, q, Fa, np.flatnonzero(capd), ucap), 0.0, False)
            else:
                u_t, nu_t = _exact_on_pattern(Q, q, Fa, np.flatnonzero(capd), sig, ucap, s_t)
                if not np.isfinite(nu_t) or nu_t < -1e-9 * scale_q:
                    raise PathFailure("budget on a flat piece of the path")
                out[order[k]] = (u_t, max(nu_t, 0.0), True)
            k += 1
        if k >= order.size:
            return out  # type: ignore[return-value]  # every budget's slot is filled by now
        # move along the segment
        if Fa.size:
            u[Fa] += delta * a
            s_cur += delta * slope
        c -= delta * w
        nu -= delta
        last_out = -1
        if kind == "end":
            break
        if kind == "enter":
            status[idx], sig[idx] = _FREE, sgn
            Hinv = _insert(Hinv, Q, Fa, idx)
            F.append(idx)
        elif kind == "uncap":
            status[idx] = _FREE
            Hinv = _insert(Hinv, Q, Fa, idx)
            F.append(idx)
        else:
            i = F[idx]
            Hinv = _remove(Hinv, idx)
            del F[idx]
            last_kind, last_sign = kind, float(sig[i])
            if kind == "drop":
                status[i], sig[i], u[i] = _ZERO, 0.0, 0.0
            else:
                status[i], u[i] = _CAP, high[i] if sig[i] > 0 else low[i]
                ucap[i] = u[i]
            last_out = i
        # re-anchor to avoid drift: exact u_F, c on the new pattern at this nu
        Fa = np.asarray(F, dtype=np.int64)
        capi = np.flatnonzero(status == _CAP)
        if Fa.size:
            u[Fa] = Hinv @ (q[Fa] - Q[np.ix_(Fa, capi)] @ u[capi] - nu * sig[Fa])
        c = q - Q @ u
        s_cur = float(np.sum(np.abs(u)))
        if not (np.all(np.isfinite(u)) and np.isfinite(nu)):
            raise PathFailure("non-finite path state")
    if k < order.size:
        raise PathFailure("event cap reached")
    return out  # type: ignore[return-value]  # every budget's slot is filled by now


def _insert(Hinv: np.ndarray, Q: np.ndarray, Fa: np.ndarray, j: int) -> np.ndarray:
    """Inverse of Q[F + j, F + j] from the inverse of Q[F, F] (block / Schur update)."""
    d = float(Q[j, j])
    if Fa.size == 0:
        if not d > 0:
            raise PathFailure("singular active block")
        return np.array([[1.0 / d]])
    b = Q[Fa, j]
    v = Hinv @ b
    schur = d - float(b @ v)
    if not schur > 1e-13 * max(d, 1e-300):
        raise PathFailure("singular active block")
    m = Fa.size
    out = np.empty((m + 1, m + 1))
    out[:m, :m] = Hinv + np.outer(v, v) / schur
    out[:m, m] = out[m, :m] = -v / schur
    out[m, m] = 1.0 / schur
    return out


def _remove(Hinv: np.ndarray, k: int) -> np.ndarray:
    """Inverse of the block with row/column k deleted, from the full inverse."""
    g = float(Hinv[k, k])
    e = np.delete(Hinv[:, k], k)
    A = np.delete(np.delete(Hinv, k, axis=0), k, axis=1)
    if not g > 0:
        raise PathFailure("indefinite inverse")
    return A - np.outer(e, e) / g
