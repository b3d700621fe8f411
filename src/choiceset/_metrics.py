"""Evaluation metrics of the paper: belief in the true reward, entropy, risk, weight error, regret;
and proper scores of a belief: the log belief in the truth, the MAP hit and the error of the
posterior mean.

All functions validate their inputs (raising :class:`~choiceset.ChoiceSetError` subclasses) and
return plain Python floats.
"""

from __future__ import annotations

import numbers
from collections.abc import Callable
from typing import Any

import numpy as np

from ._discrete import DiscretePosterior
from ._errors import ConfigError, NumericalError, ShapeError
from ._validation import as_float_array, check_real

#: Tolerance on ``|sum(probs) - 1|`` accepted for a probability vector.
_PROB_SUM_TOL = 1e-8


def _as_probs(posterior_or_probs: Any) -> tuple[np.ndarray, np.ndarray | None]:
    """``(probs (H,), log_probs (H,) or None)`` from a DiscretePosterior or a probability vector."""
    if isinstance(posterior_or_probs, DiscretePosterior):
        return posterior_or_probs.probs, np.asarray(posterior_or_probs.log_probs)
    p = as_float_array(posterior_or_probs, "probabilities", ndim=1)
    if p.size == 0:
        raise ShapeError("probabilities are empty")
    if np.any(p < 0):
        raise ConfigError("probabilities must be non-negative")
    if abs(p.sum() - 1.0) > _PROB_SUM_TOL:
        raise ConfigError(f"probabilities must sum to 1, they sum to {p.sum():.12g}")
    return p, None


def belief_in_true(posterior_or_probs: Any, true_index: int) -> float:
    """b(theta*): the belief the robot puts on the true reward hypothesis.

    Args:
        posterior_or_probs: a :class:`DiscretePosterior` or an ``(H,)`` probability vector.
        true_index: index of the true hypothesis in ``[0, H)``.
    """
    p, _ = _as_probs(posterior_or_probs)
    return float(p[_check_index(true_index, p.size)])


def _check_index(true_index: Any, n: int) -> int:
    if isinstance(true_index, bool) or not isinstance(true_index, numbers.Integral):
        raise ConfigError(f"true_index must be an integer, got {true_index!r}")
    if not 0 <= int(true_index) < n:
        raise ShapeError(f"true_index {true_index} is out of range for {n} hypotheses")
    return int(true_index)


def _as_log_probs(posterior_or_probs: Any) -> np.ndarray:
    """``(H,)`` normalised log probabilities: a DiscretePosterior's own (exact in log space,
    finite where the probability underflows) or the log of a probability vector."""
    p, logp = _as_probs(posterior_or_probs)
    if logp is not None:
        return logp
    with np.errstate(divide="ignore"):
        return np.log(p)


def log_belief_in_true(posterior_or_probs: Any, true_index: int) -> float:
    """log b(theta*), the logarithmic score of a belief (a strictly proper scoring rule).

    For a :class:`DiscretePosterior` it is read from the log posterior, so it stays finite (and
    exact) when the belief itself underflows to 0, e.g. a confidently wrong learner at high
    beta scores ``-1e4`` rather than ``-inf``. For a probability vector it is ``log p[i]``
    (``-inf`` only for an exact zero). The flat prior scores ``-log H``.

    Args:
        posterior_or_probs: a :class:`DiscretePosterior` or an ``(H,)`` probability vector.
        true_index: index of the true hypothesis in ``[0, H)``.
    """
    logp = _as_log_probs(posterior_or_probs)
    return float(logp[_check_index(true_index, logp.size)])


def map_hit(posterior_or_probs: Any, true_index: int, tol: float = 1e-12) -> float:
    """Whether the MAP hypothesis is the truth, with ties counted fractionally.

    The MAP set is every hypothesis whose log probability is within ``tol`` nats of the
    largest; the hit is ``1 / |MAP set|`` when the truth is in it, else 0. So a flat belief
    scores exactly chance (``1 / H``) and an argmax that breaks ties by position cannot favour
    any hypothesis. In [0, 1].
    """
    logp = _as_log_probs(posterior_or_probs)
    i = _check_index(true_index, logp.size)
    t = check_real(tol, "tol")
    if t < 0:
        raise ConfigError(f"tol must be >= 0, got {t}")
    top = logp >= logp.max() - t
    return float(1.0 / np.count_nonzero(top)) if top[i] else 0.0


def posterior_mean_error(true_weights: Any, estimate: Any) -> float:
    """The angle (radians, in ``[0, pi]``) between theta* and the posterior mean.

    ``estimate`` is the ``(k,)`` posterior mean, ``(..., k)`` posterior samples (averaged
    before normalising, as in :func:`weight_error`) or a :class:`DiscretePosterior` (its
    mean). Only directions matter. Computed as ``2 atan2(|u - v|, |u + v|)`` for the unit
    vectors ``u, v``, exact near 0 and near pi (no ``arccos`` of a rounded cosine); it is
    related to :func:`weight_error` by ``weight_error = 2 sin(angle / 2)``.

    Raises:
        ConfigError: the true weights are the zero vector.
        NumericalError: the posterior mean is the zero vector.
    """
    t = as_float_array(true_weights, "true_weights", ndim=1)
    if t.size == 0:
        raise ShapeError("true_weights is empty")
    if isinstance(estimate, DiscretePosterior):
        estimate = estimate.mean
    e = _weights(estimate, "estimate", k=t.size)
    tu = _unit(t, "true_weights", ConfigError)
    eu = _unit(e, "the posterior mean", NumericalError)
    return float(2.0 * np.arctan2(_norm(tu - eu), _norm(tu + eu)))


def entropy(posterior_or_probs: Any) -> float:
    """Shannon entropy of a belief in nats, with 0 log 0 = 0.

    Args:
        posterior_or_probs: a :class:`DiscretePosterior` (its log-probabilities are used, which
            is exact for tiny probabilities) or an ``(H,)`` probability vector summing to 1.
    """
    p, logp = _as_probs(posterior_or_probs)
    nz = p > 0
    if logp is None:
        logp = np.zeros_like(p)
        logp[nz] = np.log(p[nz])
    h = float(-(p[nz] * logp[nz]).sum())
    return max(h, 0.0)  # -0.0 and rounding below zero for a point mass


def risk(entropy_learner: float, entropy_ideal: float) -> float:
    """Risk = H(b_learner) - H(b_Ideal) (the paper's definition, Sec. "Risk-Sensitivity").

    Negative: the learner is more confident than the gold standard (risk-seeking); positive:
    less confident (risk-averse). Both entropies must be finite and >= 0.
    """
    a = check_real(entropy_learner, "entropy_learner")
    b = check_real(entropy_ideal, "entropy_ideal")
    if a < 0 or b < 0:
        raise ConfigError(f"entropies must be >= 0, got learner={a}, ideal={b}")
    return a - b


def _weights(x: Any, name: str, k: int | None = None) -> np.ndarray:
    """A ``(k,)`` vector; ``(..., k)`` samples are averaged over all leading axes.

    The mean is taken on samples scaled by their largest magnitude, so finite samples near
    the float64 limit give a finite mean (a plain sum would overflow).
    """
    arr = as_float_array(x, name)
    if arr.ndim == 0:
        raise ShapeError(f"{name} must be a (k,) vector or (..., k) samples, got a scalar")
    if arr.size == 0:
        raise ShapeError(f"{name} is empty (shape {arr.shape})")
    if k is not None and arr.shape[-1] != k:
        raise ShapeError(f"{name} has {arr.shape[-1]} features, expected {k}")
    if arr.ndim == 1:
        return arr
    flat = arr.reshape(-1, arr.shape[-1])
    with np.errstate(over="ignore"):
        mean = flat.mean(axis=0)
    if np.all(np.isfinite(mean)):
        return mean
    top = float(np.abs(flat).max())  # only reached when the plain sum overflowed
    return (flat / top).mean(axis=0) * top


def _norm(v: np.ndarray) -> float:
    """Euclidean norm without overflow or underflow: finite for every finite ``v``."""
    top = float(np.abs(v).max()) if v.size else 0.0
    if top == 0.0:
        return 0.0
    return top * float(np.linalg.norm(v / top))


def _unit(v: np.ndarray, name: str, error: type[Exception]) -> np.ndarray:
    top = float(np.abs(v).max())
    if top == 0.0:
        raise error(f"{name} has norm 0.0; its direction is undefined")
    u = v / top  # scaled first: the norm of a finite vector never overflows
    return u / float(np.linalg.norm(u))


def weight_error(true_weights: Any, estimate: Any) -> float:
    """|| theta*/|theta*| - theta_hat/|theta_hat| ||, the error between reward directions.

    ``theta_hat`` is the posterior mean: ``estimate`` is either the ``(k,)`` mean itself or
    ``(..., k)`` posterior samples (e.g. ``(chains, draws, k)``), which are averaged *before*
    normalising (we do not normalise each sample: the mean of unit vectors is what the robot
    would plan with). Only directions matter because a reward scaled by c > 0 induces the same
    behaviour. The result lies in [0, 2].

    Raises:
        ConfigError: the true weights are the zero vector.
        NumericalError: the posterior mean is the zero vector.
    """
    t = as_float_array(true_weights, "true_weights", ndim=1)
    if t.size == 0:
        raise ShapeError("true_weights is empty")
    e = _weights(estimate, "estimate", k=t.size)
    tu = _unit(t, "true_weights", ConfigError)
    eu = _unit(e, "the posterior mean", NumericalError)
    return _norm(tu - eu)


def regret(
    true_weights: Any,
    learned_weights: Any,
    plan_features: Callable[[np.ndarray], Any],
) -> float:
    """r_theta*(xi*) - r_theta*(xi_R): reward lost by optimising the learned reward.

    Args:
        true_weights: ``(k,)`` theta*.
        learned_weights: ``(k,)`` theta_hat, or ``(..., k)`` posterior samples (averaged).
        plan_features: ``plan(weights (k,)) -> (k,)`` features Phi of the trajectory a planner
            returns for the reward ``weights . Phi``. Called once with theta* (giving xi*) and
            once with theta_hat (giving xi_R).

    Returns:
        ``theta* . Phi(xi*) - theta* . Phi(xi_R)``. It is >= 0 for an exact planner; with an
        approximate planner it can be slightly negative (it is not clipped). Pass unit-norm
        ``true_weights`` to make regrets comparable across rewards.
    """
    t = as_float_array(true_weights, "true_weights", ndim=1)
    if t.size == 0:
        raise ShapeError("true_weights is empty")
    learned = _weights(learned_weights, "learned_weights", k=t.size)
    if not callable(plan_features):
        raise ConfigError("plan_features must be a callable plan(weights) -> features (k,)")
    out = []
    for which, w in (("true", t), ("learned", learned)):
        phi = as_float_array(plan_features(w.copy()), f"planned features ({which} reward)")
        if phi.shape != (t.size,):
            raise ShapeError(
                f"plan_features returned shape {phi.shape} for the {which} reward, "
                f"expected ({t.size},)"
            )
        out.append(phi)
    with np.errstate(over="ignore", invalid="ignore"):
        value = float(t @ out[0]) - float(t @ out[1])
        if not np.isfinite(value):  # a reward overflowed: use the scaled reward difference
            diff = out[0] - out[1]
            a, b = float(np.abs(t).max()), float(np.abs(diff).max())
            value = float(((t / a) @ (diff / b)) * a * b) if a > 0 and b > 0 else 0.0
    if not np.isfinite(value):
        raise NumericalError("regret is not finite: the reward lost overflows float64")
    return value
