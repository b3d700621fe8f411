"""A Boltzmann likelihood that stays sound when some alternatives are not the person's (private).

Generated alternatives estimate the person's choice set; some of them will be trajectories the
person could not have produced. Under Eq. 3 a single such alternative that beats the
demonstration by Delta under theta multiplies P(xi | theta) by about exp(-beta Delta), so at
high beta one bad alternative decides the posterior. The *uncertain-membership* model makes
each alternative j (every member of the set except the demonstration itself, which the robot
saw the person produce) an element of the person's true choice set with probability rho,
independently, and marginalises over the 2^M possible sets:

    P(xi | theta) = E_S[ 1 / (1 + sum_{j in S} b_j) ],   b_j = exp(beta (r_j - r_xi)),

with S containing each j with probability rho. The expectation has an exact one-dimensional
form (1/a = int_0^inf exp(-t a) dt, and independence factorises the expectation):

    P(xi | theta) = int_0^inf exp(-t) prod_j (1 - rho + rho exp(-t b_j)) dt,

evaluated in log space after t = e^s by the trapezoidal rule on s, which converges
geometrically for this analytic, doubly-exponentially decaying integrand (step and range are
chosen from rho and M for a relative error below ~1e-12; see :func:`_grid`). Properties:

* rho -> 1 recovers Eq. 3 exactly; rho -> 0 gives P = 1 (Prop. 3's "learn nothing");
* every alternative can lower P(xi | theta) by at most a factor (1 - rho), so
  P >= (1 - rho)^M: as beta -> inf the log-likelihood tends to ``#{j: r_j > r_xi} log(1 - rho)``
  (an exact tie contributes a factor between 1 - rho and 1), a count of the alternatives that
  beat the demonstration instead of their margin.

Demonstrations are independent given theta; each one's set membership is drawn independently
(a person's choice set may vary between episodes). With several rho values and prior weights
the likelihood of all demonstrations is the mixture sum_rho w_rho prod_i P_i(theta, rho), so the
data can also weigh how trustworthy the alternatives are.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from ._choicesets import ChoiceSets
from ._discrete import DiscretePosterior, _log_prior, _normalise
from ._errors import ConfigError
from ._likelihood import as_float_array_weights, prepare
from ._validation import as_float_array, check_finite_result, check_rationality

__all__ = ["robust_discrete_posterior", "robust_log_likelihood"]

#: Target relative accuracy exponent of the quadrature: errors ~ exp(-_DIGITS).
_DIGITS = 40.0


def _check_inclusion(inclusion: Any, weights: Any) -> tuple[np.ndarray, np.ndarray]:
    rho = np.atleast_1d(as_float_array(inclusion, "inclusion probability"))
    if rho.ndim != 1 or rho.size == 0:
        raise ConfigError("inclusion probability must be a number or a non-empty list in (0, 1)")
    if np.any(rho <= 0) or np.any(rho >= 1):
        raise ConfigError(
            f"inclusion probabilities must lie strictly between 0 and 1, got {rho.tolist()} "
            "(1 is the plain Boltzmann likelihood: use discrete_posterior)"
        )
    if weights is None:
        log_w = np.full(rho.size, -math.log(rho.size))
    else:
        w = np.atleast_1d(as_float_array(weights, "inclusion weights"))
        if w.shape != rho.shape:
            raise ConfigError(
                f"inclusion weights need one entry per inclusion probability ({rho.size}), "
                f"got {w.size}"
            )
        if np.any(w < 0) or not np.any(w > 0):
            raise ConfigError("inclusion weights must be >= 0 with a positive sum")
        with np.errstate(divide="ignore"):
            log_w = np.log(w / w.sum())
    return rho, log_w


#: Where a factor's exact value is needed: u = s + z_j in [-_LOW, _HIGH). Below, log f =
#: -rho e^u to a relative error e^u / 2 < 1e-10 of a term that is itself < 4e-11; above,
#: log f = log(1 - rho) up to log1p(rho e^{-e^u} / (1 - rho)) with e^{-e^u} < 1e-23.
_LOW, _HIGH = 24.0, 4.0


def _step(rho: float) -> float:
    """Trapezoid step on s (t = e^s) for inclusion probability rho.

    The integrand exp(s - e^s) prod_j (...) is analytic in the strip |Im s| < d with
    d = min(pi/2, atan2(pi, log(rho / (1 - rho)))) (the nearest zeros of the factors), so the
    trapezoidal error is ~exp(-2 pi d' / h) for d' < d: h = 2 pi (0.8 d) / _DIGITS.
    """
    logit = math.log(rho) - math.log1p(-rho)
    d = min(math.pi / 2, math.atan2(math.pi, logit))
    return 2 * math.pi * 0.8 * d / _DIGITS


def _log_p_one(z: np.ndarray, rho: float) -> np.ndarray:
    """``(H,)`` log P(xi | theta_h) for ``z`` ``(M, H)`` = beta (r_j - r_xi) per alternative.

    Trapezoidal rule on s in [s_lo, s_hi]: above s_hi = log(_DIGITS + 10) the integrand is
    below exp(-_DIGITS); below s_lo the tail is at most e^{s_lo}, and s_lo lies _DIGITS below
    a lower bound of P (the larger of (1 - rho)^M and Jensen's 1 / (1 + rho sum_j b_j)). The
    sum over alternatives at each node costs O(1) per alternative and node in its window
    u = s + z_j in [-_LOW, _HIGH) (a fixed number K of nodes, since the grid is uniform); outside
    it a factor is exactly log(1 - rho) (counted) or -rho e^u (summed by a backward recurrence),
    so one call is O(M K + Q) instead of O(M Q).
    """
    m, n_h = z.shape
    if m == 0:
        return np.zeros(n_h)
    h = _step(rho)
    if m * (m * -math.log1p(-rho) + _DIGITS + 4.0) / h <= 5e3:  # small sets: every node
        return _log_p_one_direct(z, rho)
    from scipy.special import logsumexp

    log1m = math.log1p(-rho)
    jensen = -np.logaddexp(0.0, math.log(rho) + logsumexp(z, axis=0))  # (H,)
    bound = float(np.min(np.maximum(m * log1m, jensen)))
    s_lo = bound - _DIGITS
    s_hi = math.log(_DIGITS + 10.0)
    q_n = math.ceil((s_hi - s_lo) / h) + 1
    s = s_lo + h * np.arange(q_n)
    k_n = math.ceil((_LOW + _HIGH) / h) + 1
    # first node at which alternative j enters its window (u >= -_LOW)
    qlo = np.ceil((-_LOW - z - s_lo) / h).astype(np.int64)  # (M, H)
    cols = np.arange(n_h)
    logf = np.zeros((q_n, n_h))
    ks = np.arange(k_n)
    # 1. exact factors inside each window, in blocks of alternatives
    block = max(1, int(4_000_000 // max(1, n_h * k_n)))
    for a in range(0, m, block):
        qb = qlo[a : a + block, :, None] + ks  # (b, H, K)
        u = s_lo + qb * h + z[a : a + block, :, None]
        val = np.log1p(rho * np.expm1(-np.exp(u)))
        ok = (qb >= 0) & (qb < q_n)
        flat = (qb * n_h + cols[None, :, None])[ok]
        logf += np.bincount(flat, weights=val[ok], minlength=q_n * n_h).reshape(q_n, n_h)
    # 2. past the window (u >= -_LOW + K h >= _HIGH): log(1 - rho) each
    past = np.clip(qlo + k_n, 0, q_n)
    counts = np.bincount((past * n_h + cols).ravel(), minlength=(q_n + 1) * n_h)
    logf += log1m * np.cumsum(counts.reshape(q_n + 1, n_h), axis=0)[:q_n]
    # 3. before the window (u < -_LOW): -rho e^u, summed by D(q) = e^{-h} (D(q + 1) + W(q + 1))
    v = np.exp(s_lo + qlo * h + z)  # e^u at the node where j enters, in [e^{-_LOW}, e^{-_LOW+h})
    inside = np.clip(qlo, 0, q_n)
    w = np.bincount(
        (inside * n_h + cols).ravel(),
        weights=np.where(qlo >= q_n, 0.0, v).ravel(),
        minlength=(q_n + 1) * n_h,
    ).reshape(q_n + 1, n_h)
    far = qlo >= q_n  # before the window at every node: their value at the last node
    tail = np.where(far, v * np.exp(np.where(far, -(qlo - (q_n - 1)) * h, 0.0)), 0.0).sum(axis=0)
    x = w[1:][::-1].copy()  # W(q + 1) for q = Q-1 .. 0
    x[0] += tail * math.exp(h)  # so that D(Q - 1) = tail
    d_rev = _decaying_sums(x, h)
    logf -= rho * d_rev[::-1]
    g = (s - np.exp(s))[:, None] + logf
    out = logsumexp(g, axis=0) + math.log(h)
    return np.asarray(np.minimum(out, 0.0))  # a probability: rounding above 0 is clipped


#: Length of the blocks of :func:`_decaying_sums`, in units of the decay: within a block the
#: weights e^{h j} grow to at most e^30, so the positive partial sums lose nothing to range.
_DECAY_BLOCK = 30.0


def _decaying_sums(x: np.ndarray, h: float) -> np.ndarray:
    """``y[q] = e^{-h} (x[q] + y[q - 1])`` along axis 0 (``y[-1] = 0``), for ``x >= 0``.

    The first-order recurrence in closed form, block by block: ``y[a + i] = e^{-h (i + 1)}
    (y[a - 1] + sum_{j <= i} e^{h j} x[a + j])``; one cumulative sum per block of ``30 / h``
    nodes (all terms positive, so no cancellation; the same values as a sequential filter to
    a few ulps). NumPy only: ``scipy.signal.lfilter`` would cost a 0.35 s import per process.
    """
    q = x.shape[0]
    y = np.empty_like(x)
    span = max(1, int(_DECAY_BLOCK / h))
    grow = np.exp(h * np.arange(span))[:, None]
    decay = np.exp(-h * np.arange(1, span + 1))[:, None]
    carry = np.zeros(x.shape[1:])
    for a in range(0, q, span):
        b = min(q, a + span)
        part = np.cumsum(x[a:b] * grow[: b - a], axis=0)
        part += carry
        part *= decay[: b - a]
        y[a:b] = part
        carry = part[-1]
    return y


def _log_p_one_direct(z: np.ndarray, rho: float) -> np.ndarray:
    """Reference: the same quadrature with every factor evaluated at every node (O(M Q))."""
    m, n_h = z.shape
    if m == 0:
        return np.zeros(n_h)
    h = _step(rho)
    s = math.log(_DIGITS + 10.0) - h * np.arange(
        math.ceil((math.log(_DIGITS + 10.0) - (m * math.log1p(-rho) - _DIGITS)) / h) + 1
    )
    y = np.exp(np.minimum(s[:, None, None] + z[None], 700.0))
    logf = np.log1p(rho * np.expm1(-y)).sum(axis=1)
    g = (s - np.exp(s))[:, None] + logf
    top = g.max(axis=0)
    return np.minimum(top + np.log(np.exp(g - top).sum(axis=0) * h), 0.0)


def robust_log_likelihood(
    weights: Any,
    demo_features: Any,
    choice_sets: Any,
    rationality: float,
    inclusion: Any = 0.9,
    inclusion_weights: Any = None,
) -> np.ndarray:
    """Log-likelihood of the demonstrations under the uncertain-membership Boltzmann model.

    Args:
        weights: ``(H, k)`` reward weights (or one ``(k,)`` vector).
        demo_features: ``(N, k)`` features of the demonstrations.
        choice_sets: as for :func:`~choiceset.log_likelihood`; the first row equal to a
            demonstration is that demonstration (always in the set), every other row is an
            alternative in the person's set with probability ``inclusion``.
        rationality: beta >= 0.
        inclusion: rho in (0, 1), or several rho values to marginalise over.
        inclusion_weights: prior weights of the rho values (uniform if ``None``).

    Returns:
        ``(H,)`` float64 (a scalar array for a single weight vector).
    """
    beta = check_rationality(rationality)
    rho, log_w = _check_inclusion(inclusion, inclusion_weights)
    demos, cs = prepare(demo_features, choice_sets)
    w = as_float_array_weights(weights, demos.shape[1])
    ll = _loglik(w, demos, cs, beta, rho, log_w)
    return ll[0] if np.ndim(weights) == 1 else ll


def _loglik(
    w: np.ndarray,
    demos: np.ndarray,
    cs: ChoiceSets,
    beta: float,
    rho: np.ndarray,
    log_w: np.ndarray,
) -> np.ndarray:
    per_rho = np.zeros((rho.size, w.shape[0]))
    for i, g in enumerate(cs.demo_set):
        feats = cs.set_features(int(g))
        match = np.flatnonzero(np.all(feats == demos[i], axis=1))
        others = np.delete(feats, match[:1], axis=0)  # the demonstration itself is certain
        z = beta * ((others - demos[i]) @ w.T)  # (M, H) reward differences, no cancellation
        for r, p in enumerate(rho):
            per_rho[r] += _log_p_one(z, float(p))
    from scipy.special import logsumexp

    ll = logsumexp(per_rho + log_w[:, None], axis=0)
    return check_finite_result(np.asarray(ll, dtype=np.float64), "robust log-likelihood")


def robust_discrete_posterior(
    demo_features: Any,
    choice_sets: Any,
    hypotheses: Any,
    rationality: float,
    inclusion: Any = 0.9,
    inclusion_weights: Any = None,
    prior: Any = None,
) -> DiscretePosterior:
    """The belief over discrete hypotheses under :func:`robust_log_likelihood` (Eq. 2 with the
    uncertain-membership likelihood); arguments as for :func:`~choiceset.discrete_posterior`."""
    beta = check_rationality(rationality)
    rho, log_w = _check_inclusion(inclusion, inclusion_weights)
    demos, cs = prepare(demo_features, choice_sets)
    w = as_float_array_weights(hypotheses, demos.shape[1])
    lp = _log_prior(prior, w.shape[0])
    ll = _loglik(w, demos, cs, beta, rho, log_w)
    # the robust log-likelihood is bounded (>= M log(1 - rho) per demo): no beta-sized part
    return DiscretePosterior(w, _normalise(np.zeros_like(ll), lp + ll, 0.0), ll)
