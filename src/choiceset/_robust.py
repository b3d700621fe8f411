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
from ._discrete import DiscretePosterior, _log_prior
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


def _grid(rho: float, m: int) -> np.ndarray:
    """Quadrature nodes s (t = e^s) for M alternatives at inclusion probability rho.

    The integrand exp(s - e^s) prod_j (...) is analytic in the strip |Im s| < d with
    d = min(pi/2, atan2(pi, log(rho / (1 - rho)))) (the nearest zeros of the factors), so the
    trapezoidal error is ~exp(-2 pi d' / h) for d' < d: h = 2 pi (0.8 d) / _DIGITS. Above
    s = log(_DIGITS + 10) exp(s - e^s) < exp(-_DIGITS); below s_lo = M log(1 - rho) - _DIGITS the
    tail (at most e^{s_lo}) is below exp(-_DIGITS) times the integral's lower bound (1 - rho)^M.
    """
    logit = math.log(rho) - math.log1p(-rho)
    d = min(math.pi / 2, math.atan2(math.pi, logit))
    h = 2 * math.pi * 0.8 * d / _DIGITS
    s_hi = math.log(_DIGITS + 10.0)
    s_lo = m * math.log1p(-rho) - _DIGITS
    n = math.ceil((s_hi - s_lo) / h) + 1
    return s_lo + h * np.arange(n)


def _log_p_one(z: np.ndarray, rho: float) -> np.ndarray:
    """``(H,)`` log P(xi | theta_h) for ``z`` ``(M, H)`` = beta (r_j - r_xi) per alternative."""
    m = z.shape[0]
    if m == 0:
        return np.zeros(z.shape[1])
    s = _grid(rho, m)
    h = s[1] - s[0]
    out = np.empty(z.shape[1])
    # blocks of hypotheses keep the (Q, M, Hb) temporary small
    hb = max(1, int(2_000_000 // max(1, s.size * m)))
    for a in range(0, z.shape[1], hb):
        zb = z[:, a : a + hb]
        y = np.exp(np.minimum(s[:, None, None] + zb[None], 700.0))  # t * b_j, (Q, M, Hb)
        # log(1 - rho + rho exp(-y)) = log1p(-rho * (1 - exp(-y))), exact for tiny and huge y
        logf = np.log1p(rho * np.expm1(-y)).sum(axis=1)  # (Q, Hb)
        g = (s - np.exp(s))[:, None] + logf
        top = g.max(axis=0)
        out[a : a + hb] = top + np.log(np.exp(g - top).sum(axis=0) * h)
    return np.minimum(out, 0.0)  # a probability: rounding above 0 is clipped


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
    from scipy.special import logsumexp

    unnorm = ll + lp
    log_probs = check_finite_result(unnorm - logsumexp(unnorm), "robust log posterior")
    return DiscretePosterior(w, log_probs, ll)
